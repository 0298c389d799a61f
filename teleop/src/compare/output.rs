//! What a comparison writes. Its rows ([`Comparison::write_rows`]: compare.csv, with
//! several joints compare-joints.csv, in a suite contact.csv and transparency.csv) are
//! all that a shard keeps of its cells;
//! [`Comparison::render`] writes every file of the output from the rows, for the
//! unsharded run and for `teleop merge` alike ([`Comparison`]'s [`Joined::join`] reads
//! the shards' rows back), so that a new output file is one more line there.

use super::{contact, figure, heatmaps, suite, table};
use crate::merge::Joined;
use crate::shard::{indices, interleave, ShardFolder, MANIFEST};
use anyhow::{anyhow, Context};
use common::output::{CompareJointRow, CompareRow, ContactTraceRow, Record, RecordWriter, TransparencyRow};
use serde::{Deserialize, Serialize};
use std::path::Path;

/// The whole side's rows of a comparison.
const SIDE_ROWS: &str = "compare.csv";
/// Each joint's rows of a comparison of several joints.
const JOINT_ROWS: &str = "compare-joints.csv";
/// The suite's contact traces and impedance estimates.
const CONTACT_ROWS: &str = "contact.csv";
const TRANSPARENCY_ROWS: &str = "transparency.csv";

/// One scheme in one experiment under one condition: the whole side's metrics and each
/// joint's, and what the suite's figures draw of it.
#[derive(Debug, Clone, PartialEq)]
pub struct Compared {
    pub side: CompareRow,
    /// In joint order; one joint's is the whole side's.
    pub joints: Vec<CompareRow>,
    /// The contact traces of the suite's wall experiment under the nominal condition
    /// (empty in any other cell).
    pub contact: Vec<ContactTraceRow>,
    /// Joint 1's impedance estimates of the suite's chirp experiment under the nominal
    /// condition (empty in any other cell).
    pub transparency: Vec<TransparencyRow>,
}

/// A comparison's cells (of all of it or of one shard), in the order run, and what the
/// files made of them need besides.
#[derive(Debug, Clone, PartialEq)]
pub struct Comparison {
    /// The scenario's name, in the figure's title.
    pub name: String,
    /// The scenario's joint count: with several, compare-joints.csv and a `joint`
    /// column in the table.
    pub joints: usize,
    /// A suite's: the table of the field metrics, and the suite's figures.
    pub suite: bool,
    pub cells: Vec<Compared>,
}

/// A shard's manifest `run` of a comparison: the flags and the scenario that make two
/// shards of one run, and what the output is made of besides the rows. Cell `i` is
/// scheme `schemes[i mod S]` in experiment `experiments[i / (S C)]` under condition
/// `conditions[(i / S) mod C]` (S schemes, C conditions).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CompareRun {
    /// The scenario file as given on the command line.
    pub scenario: String,
    /// The CRC-32 of the scenario file's bytes ([`crate::shard::crc32`]).
    pub scenario_crc32: String,
    /// The `--conditions` file as given, or null for the default conditions.
    pub conditions_file: Option<String>,
    /// The CRC-32 of the conditions file's bytes, or null.
    pub conditions_crc32: Option<String>,
    /// The scenario's name.
    pub name: String,
    /// The scenario's joint count.
    pub joints: usize,
    /// Each cell's run time and step, as the flags made them.
    pub duration_s: f64,
    pub step_s: f64,
    pub networked: bool,
    pub schemes: Vec<String>,
    /// `--suite` given.
    pub suite: bool,
    /// The experiments' names (`["scenario"]` without a suite).
    pub experiments: Vec<String>,
    pub conditions: Vec<String>,
}

impl Comparison {
    /// Whether the scenario has several joints.
    fn several(&self) -> bool {
        self.joints > 1
    }

    /// Writes the rows: compare.csv, and with several joints compare-joints.csv.
    pub fn write_rows(&self, out: &Path) -> anyhow::Result<()> {
        let sides: Vec<CompareRow> = self.cells.iter().map(|r| r.side.clone()).collect();
        write_records(&out.join(SIDE_ROWS), &sides)?;
        if self.several() {
            let joints: Vec<CompareJointRow> = self
                .cells
                .iter()
                .flat_map(|r| r.joints.iter().enumerate().map(|(j, row)| CompareJointRow::new(row, j)))
                .collect();
            write_records(&out.join(JOINT_ROWS), &joints)?;
        }
        if self.suite {
            let contact: Vec<ContactTraceRow> = self.cells.iter().flat_map(|r| r.contact.iter().cloned()).collect();
            write_records(&out.join(CONTACT_ROWS), &contact)?;
            let transparency: Vec<TransparencyRow> =
                self.cells.iter().flat_map(|r| r.transparency.iter().cloned()).collect();
            write_records(&out.join(TRANSPARENCY_ROWS), &transparency)?;
        }
        Ok(())
    }

    /// Writes every file made of the rows into `out`: the rows, compare.md (the table)
    /// and compare.svg.
    pub fn render(&self, out: &Path) -> anyhow::Result<()> {
        self.write_rows(out)?;
        let md = out.join("compare.md");
        std::fs::write(&md, self.table()).with_context(|| format!("cannot write {}", md.display()))?;
        let sides: Vec<CompareRow> = self.cells.iter().map(|r| r.side.clone()).collect();
        let title = match self.joints {
            1 => self.name.clone(),
            j => format!("{} (whole side of {j} joints)", self.name),
        };
        figure::write(&out.join("compare.svg"), &sides, &title)?;
        if self.suite {
            let contact: Vec<ContactTraceRow> = self.cells.iter().flat_map(|r| r.contact.iter().cloned()).collect();
            if !contact.is_empty() {
                contact::write(&out.join("contact.svg"), &contact, suite::SURFACE_RAD)?;
            }
            let transparency: Vec<TransparencyRow> =
                self.cells.iter().flat_map(|r| r.transparency.iter().cloned()).collect();
            if !transparency.is_empty() {
                suite::write_bode(&out.join("bode.svg"), &transparency)?;
            }
            heatmaps::write(out, &sides)?;
        }
        Ok(())
    }

    /// The Markdown table of every cell, in the order run ([`table`]).
    pub fn table(&self) -> String {
        table::table(&self.cells, self.several(), self.suite)
    }
}

impl Joined for Comparison {
    fn join(folders: &[ShardFolder]) -> anyhow::Result<Self> {
        let first = folders.first().ok_or_else(|| anyhow!("no shard folder given"))?;
        let manifest = first.dir.join(MANIFEST);
        let run: CompareRun = serde_json::from_value(first.manifest.run.clone())
            .map_err(|e| anyhow!("{}: run: {e}", manifest.display()))?;
        let (s, c) = (run.schemes.len(), run.conditions.len());
        let total = run.experiments.len() * c * s;
        if total != first.manifest.total {
            let (e, t) = (run.experiments.len(), first.manifest.total);
            return Err(anyhow!(
                "{}: total {t}, but {e} experiments x {c} conditions x {s} schemes",
                manifest.display()
            ));
        }
        let mut each = Vec::new();
        for folder in folders {
            let cells = read_cells(&folder.dir, run.joints, run.suite)?;
            for (cell, i) in cells.iter().zip(indices(folder.manifest.shard(), total)) {
                let (experiment, condition) = (&run.experiments[i / (s * c)], &run.conditions[(i / s) % c]);
                let scheme = &run.schemes[i % s];
                let got = (&cell.side.experiment, &cell.side.condition, &cell.side.scheme);
                if got != (experiment, condition, scheme) {
                    let (got_e, got_c, got_s) = got;
                    return Err(anyhow!(
                        "{}: cell {i} is {got_s} in {got_e} under {got_c}, the run's is {scheme} in {experiment} under {condition}",
                        folder.dir.join(SIDE_ROWS).display()
                    ));
                }
            }
            each.push(cells);
        }
        let cells = interleave(folders, each, "cells")?;
        Ok(Comparison { name: run.name, joints: run.joints, suite: run.suite, cells })
    }

    fn row_files(&self) -> &'static [&'static str] {
        &[SIDE_ROWS, JOINT_ROWS, CONTACT_ROWS, TRANSPARENCY_ROWS]
    }

    fn render(&self, out: &Path) -> anyhow::Result<()> {
        Comparison::render(self, out)
    }
}

/// The cells of one folder's rows, for a scenario of `joints` joints: compare.csv, with
/// several joints each cell's rows of compare-joints.csv, which must be its joints 1 to J
/// in order, and in a `suite` each cell's rows of contact.csv and transparency.csv.
fn read_cells(dir: &Path, joints: usize, suite: bool) -> anyhow::Result<Vec<Compared>> {
    let sides: Vec<CompareRow> = read_records(&dir.join(SIDE_ROWS))?;
    let mut cells: Vec<Compared> = if joints <= 1 {
        sides
            .into_iter()
            .map(|side| Compared { joints: vec![side.clone()], side, contact: Vec::new(), transparency: Vec::new() })
            .collect()
    } else {
        let path = dir.join(JOINT_ROWS);
        let rows: Vec<CompareJointRow> = read_records(&path)?;
        if rows.len() != sides.len() * joints {
            let (n, c) = (rows.len(), sides.len());
            return Err(anyhow!("{}: {n} rows, {c} cells of {joints} joints have {}", path.display(), c * joints));
        }
        sides
            .into_iter()
            .zip(rows.chunks(joints))
            .map(|(side, rows)| {
                for (j, row) in rows.iter().enumerate() {
                    let at = (&row.experiment, &row.condition, &row.scheme, row.joint as usize);
                    if at != (&side.experiment, &side.condition, &side.scheme, j + 1) {
                        let (c, s) = (&side.condition, &side.scheme);
                        return Err(anyhow!(
                            "{}: joint {} of {} under {} where joint {} of {s} under {c} belongs",
                            path.display(),
                            row.joint,
                            row.scheme,
                            row.condition,
                            j + 1
                        ));
                    }
                }
                let joints = rows.iter().map(CompareJointRow::metrics).collect();
                Ok(Compared { joints, side, contact: Vec::new(), transparency: Vec::new() })
            })
            .collect::<anyhow::Result<_>>()?
    };
    if suite {
        let find = |path: &Path, cells: &mut [Compared], e: &str, c: &str, s: &str| -> anyhow::Result<usize> {
            let at = cells.iter().position(|x| {
                (x.side.experiment.as_str(), x.side.condition.as_str(), x.side.scheme.as_str()) == (e, c, s)
            });
            at.ok_or_else(|| {
                anyhow!("{}: a row of {s} in {e} under {c}, a cell this shard did not run", path.display())
            })
        };
        let path = dir.join(CONTACT_ROWS);
        for row in read_records::<ContactTraceRow>(&path)? {
            let i = find(&path, &mut cells, &row.experiment, &row.condition, &row.scheme)?;
            cells[i].contact.push(row);
        }
        let path = dir.join(TRANSPARENCY_ROWS);
        for row in read_records::<TransparencyRow>(&path)? {
            let i = find(&path, &mut cells, &row.experiment, &row.condition, &row.scheme)?;
            cells[i].transparency.push(row);
        }
    }
    Ok(cells)
}

/// Writes a record file of `rows` at `path`.
fn write_records<R: Record>(path: &Path, rows: &[R]) -> anyhow::Result<()> {
    let cannot = || format!("cannot write {}", path.display());
    let file = std::fs::File::create(path).with_context(cannot)?;
    let mut w = RecordWriter::new(file).with_context(cannot)?;
    for row in rows {
        w.write(row).with_context(cannot)?;
    }
    w.finish().with_context(cannot)?;
    Ok(())
}

/// Reads the record file at `path`; its errors name it.
fn read_records<R: Record>(path: &Path) -> anyhow::Result<Vec<R>> {
    let text = std::fs::read_to_string(path).with_context(|| format!("cannot read {}", path.display()))?;
    R::read(&text).map_err(|e| anyhow!("{}: {e}", path.display()))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::shard::{Manifest, Shard, ShardedCommand};

    fn row(condition: &str, scheme: &str, v: f64) -> CompareRow {
        let (condition, scheme) = (condition.to_string(), scheme.to_string());
        let experiment = "scenario".to_string();
        CompareRow {
            experiment,
            condition,
            scheme,
            rms_exm: v,
            max_exm: v / 3.0,
            bounded: true,
            ..CompareRow::default()
        }
    }

    /// A comparison of two conditions and two schemes of two joints, in shards 0/3, 1/3
    /// and 2/3 written and joined again, is the comparison, every number to the bit.
    #[test]
    fn shards_of_a_comparison_join_into_it() {
        let (conditions, schemes) = (["nominal", "loss-5%"], ["proposed", "wave"]);
        let mut cells = Vec::new();
        for c in conditions {
            for s in schemes {
                let v = 0.1 + cells.len() as f64 / 7.0;
                let joints = vec![row(c, s, v * 1e-9), row(c, s, f64::NAN)];
                cells.push(Compared { side: row(c, s, v), joints, contact: Vec::new(), transparency: Vec::new() });
            }
        }
        let whole = Comparison { name: "two".into(), joints: 2, suite: false, cells };
        let run = CompareRun {
            scenario: "two.toml".into(),
            scenario_crc32: "00000000".into(),
            conditions_file: None,
            conditions_crc32: None,
            name: "two".into(),
            joints: 2,
            duration_s: 1.0,
            step_s: 0.001,
            networked: false,
            schemes: schemes.map(String::from).to_vec(),
            suite: false,
            experiments: vec!["scenario".into()],
            conditions: conditions.map(String::from).to_vec(),
        };
        let root = tempfile::tempdir().unwrap();
        let mut folders = Vec::new();
        for index in 0..3 {
            let shard = Shard { index, count: 3 };
            let dir = root.path().join(index.to_string());
            std::fs::create_dir_all(&dir).unwrap();
            let cells = indices(shard, 4).map(|i| whole.cells[i].clone()).collect();
            Comparison { cells, ..whole.clone() }.write_rows(&dir).unwrap();
            folders
                .push(ShardFolder { dir, manifest: Manifest::new(ShardedCommand::Compare, shard, 4, &run).unwrap() });
        }
        let joined = Comparison::join(&folders).unwrap();
        // NaN is not equal to itself: compare the rows' lines.
        let lines = |c: &Comparison| -> Vec<String> {
            c.cells.iter().flat_map(|r| r.joints.iter().chain([&r.side]).map(|x| x.line())).collect()
        };
        assert_eq!(lines(&joined), lines(&whole));
        assert_eq!(joined.cells[1].side.rms_exm.to_bits(), whole.cells[1].side.rms_exm.to_bits());
        // Shard 1 with its rows swapped for another cell's.
        for file in [SIDE_ROWS, JOINT_ROWS] {
            std::fs::copy(folders[0].dir.join(file), folders[1].dir.join(file)).unwrap();
        }
        let e = Comparison::join(&folders).unwrap_err().to_string();
        let at = folders[1].dir.join(SIDE_ROWS);
        assert_eq!(
            e,
            format!(
                "{}: cell 1 is proposed in scenario under nominal, the run's is wave in scenario under nominal",
                at.display()
            )
        );
    }
}
