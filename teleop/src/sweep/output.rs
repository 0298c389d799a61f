//! What a sweep writes. Its rows (sweep.csv, [`write_rows`]) are all that a shard keeps
//! of its points; [`render`] writes every file of the output from the rows, for the
//! unsharded run and for `teleop merge` alike ([`GridResults`] joins the shards' rows
//! read back, every number to the bit), so that a new output file is one more line there.

use crate::grid::{parse_axis, point_at, point_count, Axis, PointResult, SchemeErrors};
use crate::merge::Joined;
use crate::shard::{indices, interleave, ShardFolder, MANIFEST};
use anyhow::{anyhow, Context};
use common::scheme::Scheme;
use common::sim::ErrorSummary;
use serde::{Deserialize, Serialize};
use std::path::Path;

/// The rows of a sweep.
const ROWS: &str = "sweep.csv";

/// The four error columns of each scheme (and each joint), in order.
const FIELDS: [&str; 4] = ["rms_exm", "max_exm", "rms_exs", "max_exs"];

/// A shard's manifest `run` of a sweep: the flags and the scenario that make two shards
/// of one run, and what the output is made of besides the rows. Point `i` is `i` in the
/// mixed radix of the axes' lengths, the last axis varying fastest ([`point_at`]).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SweepRun {
    /// The scenario file as given on the command line.
    pub scenario: String,
    /// The CRC-32 of the scenario file's bytes ([`crate::shard::crc32`]).
    pub scenario_crc32: String,
    /// Each `--grid` axis as given, in order.
    pub grid: Vec<String>,
    /// The schemes run at each point, in order.
    pub schemes: Vec<String>,
    /// `--duration`, or null for the scenario's.
    pub duration_s: Option<f64>,
}

/// Writes every file made of a sweep's rows into `out`: sweep.csv and heatmap.svg.
pub fn render(out: &Path, axes: &[Axis], schemes: &[Scheme], results: &[PointResult]) -> anyhow::Result<()> {
    write_rows(out, axes, schemes, results)?;
    crate::heatmap::write_heatmap(&out.join("heatmap.svg"), axes, schemes, results)
}

/// Writes sweep.csv: a row per point, with its value on each axis, each scheme's errors
/// of the whole side (and their ratios with two schemes), each joint's errors when a
/// point has several joints, and whether the point was valid.
pub fn write_rows(out: &Path, axes: &[Axis], schemes: &[Scheme], results: &[PointResult]) -> anyhow::Result<()> {
    let path = out.join(ROWS);
    let values = |e: &ErrorSummary| [e.rms_exm, e.max_exm, e.rms_exs, e.max_exs];
    let joints = joint_columns(results);
    let mut w = csv::Writer::from_path(&path).with_context(|| format!("cannot create {}", path.display()))?;
    let header = header(axes, schemes, joints);
    w.write_record(&header)?;
    for r in results {
        let mut row: Vec<String> = axes.iter().zip(&r.idx).map(|(a, &i)| a.label(i)).collect();
        match &r.errors {
            Ok(errs) => {
                for e in errs {
                    row.extend(values(&e.side).iter().map(|v| v.to_string()));
                }
                if errs.len() == 2 {
                    row.push((errs[0].side.rms_exm / errs[1].side.rms_exm).to_string());
                    row.push((errs[0].side.rms_exs / errs[1].side.rms_exs).to_string());
                }
                for e in errs.iter().filter(|_| joints > 0) {
                    for k in 0..joints {
                        let v = e.joints.get(k).map_or([f64::NAN; 4], values);
                        row.extend(v.iter().map(|v| v.to_string()));
                    }
                }
                row.push("ok".into());
            }
            Err(why) => {
                let n = header.len() - axes.len() - 1;
                row.extend(std::iter::repeat_n("NaN".to_string(), n));
                row.push(format!("invalid: {why}"));
            }
        }
        w.write_record(&row)?;
    }
    w.flush()?;
    Ok(())
}

/// sweep.csv's header: each axis's key, each scheme's four errors, the two ratios with
/// two schemes, each scheme's four errors of each of `joints` joints, the status.
fn header(axes: &[Axis], schemes: &[Scheme], joints: usize) -> Vec<String> {
    let mut header: Vec<String> = axes.iter().map(|a| a.key.clone()).collect();
    for s in schemes {
        header.extend(FIELDS.iter().map(|f| format!("{}.{f}", s.name())));
    }
    if schemes.len() == 2 {
        header.extend(["ratio.rms_exm".into(), "ratio.rms_exs".into()]);
    }
    for s in schemes {
        for k in 1..=joints {
            header.extend(FIELDS.iter().map(|f| format!("{}.joint{k}.{f}", s.name())));
        }
    }
    header.push("status".into());
    header
}

/// How many joints sweep.csv has columns for: the most any valid point has, or none
/// when no point has more than one (a sweep of one joint is written as it always was).
fn joint_columns(results: &[PointResult]) -> usize {
    let most = results
        .iter()
        .filter_map(|r| r.errors.as_ref().ok())
        .flat_map(|errs| errs.iter().map(|e| e.joints.len()))
        .max()
        .unwrap_or(1);
    if most > 1 {
        most
    } else {
        0
    }
}

/// A sweep's grid, schemes and every point's result: what its files are made of.
#[derive(Debug, Clone)]
pub struct GridResults {
    pub axes: Vec<Axis>,
    pub schemes: Vec<Scheme>,
    pub results: Vec<PointResult>,
}

impl Joined for GridResults {
    fn join(folders: &[ShardFolder]) -> anyhow::Result<Self> {
        let first = folders.first().ok_or_else(|| anyhow!("no shard folder given"))?;
        let manifest = first.dir.join(MANIFEST);
        let bad = |e: &dyn std::fmt::Display| anyhow!("{}: run: {e}", manifest.display());
        let run: SweepRun = serde_json::from_value(first.manifest.run.clone()).map_err(|e| bad(&e))?;
        let axes = run.grid.iter().map(|g| parse_axis(g)).collect::<anyhow::Result<Vec<_>>>().map_err(|e| bad(&e))?;
        let schemes = run
            .schemes
            .iter()
            .map(|name| Scheme::named(name).ok_or_else(|| bad(&format!("unknown scheme `{name}`"))))
            .collect::<anyhow::Result<Vec<_>>>()?;
        let total = point_count(&axes);
        if total != first.manifest.total {
            return Err(bad(&format!("the grid has {total} points, the total is {}", first.manifest.total)));
        }
        let mut each = Vec::new();
        for folder in folders {
            let points: Vec<usize> = indices(folder.manifest.shard(), total).collect();
            each.push(read_rows(&folder.dir.join(ROWS), &axes, &schemes, &points)?);
        }
        let results = interleave(folders, each, "points")?;
        Ok(GridResults { axes, schemes, results })
    }

    fn row_files(&self) -> &'static [&'static str] {
        &[ROWS]
    }

    fn render(&self, out: &Path) -> anyhow::Result<()> {
        render(out, &self.axes, &self.schemes, &self.results)
    }
}

/// Where a sweep.csv's columns are: its axes', then each scheme's four errors, the
/// ratios with two schemes, each scheme's four errors of each joint, the status.
struct Layout {
    axes: usize,
    schemes: usize,
    ratios: usize,
    joints: usize,
}

impl Layout {
    /// The layout of a header of `columns` columns, for `axes` and `schemes`.
    fn of(columns: usize, axes: &[Axis], schemes: &[Scheme]) -> Self {
        let ratios = if schemes.len() == 2 { 2 } else { 0 };
        let fixed = axes.len() + 4 * schemes.len() + ratios + 1;
        let joints = columns.saturating_sub(fixed) / (4 * schemes.len()).max(1);
        Self { axes: axes.len(), schemes: schemes.len(), ratios, joints }
    }

    /// The first of scheme `k`'s four errors of the whole side.
    fn side(&self, k: usize) -> usize {
        self.axes + 4 * k
    }

    /// The first of scheme `k`'s four errors of joint `j` (from 0).
    fn joint(&self, k: usize, j: usize) -> usize {
        self.axes + 4 * self.schemes + self.ratios + 4 * (self.joints * k + j)
    }
}

/// Reads the sweep.csv at `path` of a sweep over `axes` running `schemes`, whose rows
/// are meant to be the grid's points numbered `points` (or fewer: the caller counts);
/// a row whose grid values are not its point's is an error.
fn read_rows(path: &Path, axes: &[Axis], schemes: &[Scheme], points: &[usize]) -> anyhow::Result<Vec<PointResult>> {
    let at = |line: u64, e: &dyn std::fmt::Display| anyhow!("{} line {line}: {e}", path.display());
    let mut reader = csv::Reader::from_path(path).with_context(|| format!("cannot read {}", path.display()))?;
    let columns: Vec<String> = reader.headers().map_err(|e| at(1, &e))?.iter().map(String::from).collect();
    let layout = Layout::of(columns.len(), axes, schemes);
    if columns != header(axes, schemes, layout.joints) {
        return Err(at(1, &"not the header of this run's grid and schemes"));
    }
    let mut results = Vec::new();
    for (record, &flat) in reader.records().zip(points) {
        let record = record.map_err(|e| at(results.len() as u64 + 2, &e))?;
        let line = record.position().map_or(0, |p| p.line());
        let idx = point_at(axes, flat);
        let labels: Vec<String> = axes.iter().zip(&idx).map(|(a, &i)| a.label(i)).collect();
        if record.iter().take(axes.len()).ne(labels.iter().map(String::as_str)) {
            let have: Vec<&str> = record.iter().take(axes.len()).collect();
            return Err(at(line, &format!("grid values {}, point {flat} is {}", have.join(","), labels.join(","))));
        }
        let status = record.get(columns.len() - 1).unwrap_or("");
        let errors = if status == "ok" {
            let number = |i: usize| {
                let v = record.get(i).unwrap_or("");
                v.parse::<f64>().map_err(|_| at(line, &format!("column `{}` is `{v}`, not a number", columns[i])))
            };
            let summary = |col: usize| -> anyhow::Result<ErrorSummary> {
                let (rms_exm, max_exm) = (number(col)?, number(col + 1)?);
                Ok(ErrorSummary { rms_exm, max_exm, rms_exs: number(col + 2)?, max_exs: number(col + 3)? })
            };
            let scheme = |k: usize| -> anyhow::Result<SchemeErrors> {
                let side = summary(layout.side(k))?;
                let joints = match layout.joints {
                    // A sweep of one joint has no joint columns: the joint is the side.
                    0 => vec![side],
                    j => (0..j).map(|j| summary(layout.joint(k, j))).collect::<anyhow::Result<_>>()?,
                };
                Ok(SchemeErrors { side, joints })
            };
            Ok((0..schemes.len()).map(scheme).collect::<anyhow::Result<Vec<_>>>()?)
        } else if let Some(why) = status.strip_prefix("invalid: ") {
            Err(why.to_string())
        } else {
            return Err(at(line, &format!("status `{status}`, neither `ok` nor `invalid: ...`")));
        };
        results.push(PointResult { idx, errors });
    }
    Ok(results)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Rows of every kind (awkward numbers, NaN, infinities, an invalid point whose
    /// reason has commas and quotes, several joints) are read back as written, every
    /// number to the bit; a row of another point is refused.
    #[test]
    fn rows_read_back_as_written() {
        let axes = vec![parse_axis("delay.*.mean_s=0.1:0.7:3").unwrap(), parse_axis("master.Km=a,b").unwrap()];
        let schemes = vec![Scheme::PROPOSED, Scheme::WAVE];
        let e = |v: f64| ErrorSummary { rms_exm: v, max_exm: -v, rms_exs: v / 3.0, max_exs: f64::NAN };
        let point = |flat: usize, errors| PointResult { idx: point_at(&axes, flat), errors };
        let results = vec![
            point(0, Ok(vec![SchemeErrors::of(vec![e(0.1), e(1e-300)]), SchemeErrors::of(vec![e(f64::INFINITY)])])),
            point(1, Err("delay.m2s: \"x\", y".to_string())),
            point(2, Ok(vec![SchemeErrors::of(vec![e(-0.0)]), SchemeErrors::of(vec![e(5e-324), e(2.0 / 3.0)])])),
        ];
        let dir = tempfile::tempdir().unwrap();
        write_rows(dir.path(), &axes, &schemes, &results).unwrap();
        let back = read_rows(&dir.path().join(ROWS), &axes, &schemes, &[0, 1, 2]).unwrap();
        let sides = |r: &[PointResult]| -> Vec<u64> {
            let ok = r.iter().filter_map(|p| p.errors.as_ref().ok());
            ok.flatten().flat_map(|s| [s.side.rms_exm, s.side.max_exm, s.side.rms_exs]).map(f64::to_bits).collect()
        };
        assert_eq!(sides(&back), sides(&results));
        assert_eq!(back[1].errors, Err("delay.m2s: \"x\", y".to_string()));
        assert_eq!(back.iter().map(|p| p.idx.clone()).collect::<Vec<_>>(), [[0, 0], [0, 1], [1, 0]]);
        // Written again, the same bytes: the joints too.
        let again = tempfile::tempdir().unwrap();
        write_rows(again.path(), &axes, &schemes, &back).unwrap();
        let text = |d: &Path| std::fs::read_to_string(d.join(ROWS)).unwrap();
        assert_eq!(text(again.path()), text(dir.path()));
        let e = read_rows(&dir.path().join(ROWS), &axes, &schemes, &[1]).unwrap_err().to_string();
        assert!(e.ends_with("line 2: grid values 0.1,a, point 1 is 0.1,b"), "{e}");
    }
}
