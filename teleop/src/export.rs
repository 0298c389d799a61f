//! The MCAP trace of `teleop sim` and `teleop run` (`trace.mcap` beside `trace.csv`),
//! and `teleop export DIR --to mcap`, which writes it from an earlier run's CSV files:
//! the simulation trace's topics under `/<scheme>/`, each side's own record of a
//! networked run under `/<scheme>/sides/<role>/`, the channel emulator's releases under
//! `/<scheme>/emulator/`, the scenario and summary attached,
//! and what the run was in the `run` metadata record (docs/src/guide/looking.md).

use crate::Failure;
use anyhow::{anyhow, Context};
use common::output::{InboxRow, Record, ReleaseRow, SideRow, TraceRow};
use runtime::mcap::McapFile;
use std::collections::BTreeMap;
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};

/// One side's own record of a networked run, for the joined file.
#[derive(Debug, Default)]
pub struct SideRecord {
    pub scheme: String,
    pub role: String,
    pub trace: Vec<SideRow>,
    pub inbox: Vec<InboxRow>,
}

/// What goes into a run's `trace.mcap` besides its rows.
#[derive(Debug, Default)]
pub struct Extras {
    /// (file name, media type, bytes): `scenario.toml`, `summary.json`, ...
    pub attachments: Vec<(String, String, Vec<u8>)>,
    /// The `run` metadata record.
    pub run: BTreeMap<String, String>,
    /// Each scheme's channel-emulator releases (a networked run's).
    pub releases: Vec<(String, Vec<ReleaseRow>)>,
}

/// Writes `path`: the trace rows on their topics, then each side's record, then the
/// attachments and the metadata. Returns the number of messages written.
pub fn write_trace(path: &Path, rows: &[TraceRow], sides: &[SideRecord], extras: &Extras) -> anyhow::Result<u64> {
    let mut f = TraceMcap::create(path)?;
    for row in rows {
        f.row(row)?;
    }
    f.finish(sides, extras)
}

/// A trace.mcap being written ([`write_trace`]): the trace rows as they come, then the
/// rest at [`TraceMcap::finish`].
#[derive(Debug)]
pub struct TraceMcap {
    path: PathBuf,
    f: McapFile<BufWriter<File>>,
    messages: u64,
}

impl TraceMcap {
    pub fn create(path: &Path) -> anyhow::Result<Self> {
        Ok(Self { path: path.to_path_buf(), f: McapFile::create(path)?, messages: 0 })
    }

    fn cannot(&self) -> String {
        format!("cannot write {}", self.path.display())
    }

    /// One trace row on its topics.
    pub fn row(&mut self, row: &TraceRow) -> anyhow::Result<()> {
        self.f.write("", row).with_context(|| self.cannot())?;
        self.messages += TraceRow::TOPICS_LEN;
        Ok(())
    }

    /// Each side's record, the emulator's releases, the attachments and the metadata;
    /// the number of messages written.
    pub fn finish(mut self, sides: &[SideRecord], extras: &Extras) -> anyhow::Result<u64> {
        let cannot = self.cannot();
        let f = &mut self.f;
        for s in sides {
            self.messages += put_side(f, &format!("/{}/sides/{}", s.scheme, s.role), s).context(cannot.clone())?;
        }
        for (scheme, rows) in &extras.releases {
            let prefix = format!("/{scheme}/emulator");
            f.declare::<ReleaseRow>(&prefix).context(cannot.clone())?;
            for row in rows {
                f.write(&prefix, row).context(cannot.clone())?;
            }
            self.messages += rows.len() as u64;
        }
        for (name, media, data) in &extras.attachments {
            f.attach(name, media, data, 0).context(cannot.clone())?;
        }
        f.metadata("run", extras.run.clone()).context(cannot.clone())?;
        close(self.f).context(cannot)?;
        Ok(self.messages)
    }
}

/// A side's rows on its topics under `prefix`; the number of messages.
fn put_side(f: &mut McapFile<BufWriter<File>>, prefix: &str, rec: &SideRecord) -> anyhow::Result<u64> {
    f.declare::<SideRow>(prefix)?;
    f.declare::<InboxRow>(prefix)?;
    for row in &rec.trace {
        f.write(prefix, row)?;
    }
    for row in &rec.inbox {
        f.write(prefix, row)?;
    }
    Ok(rec.trace.len() as u64 * SideRow::TOPICS_LEN + rec.inbox.len() as u64)
}

/// Writes the summary and footer and flushes the file.
fn close(f: McapFile<BufWriter<File>>) -> anyhow::Result<()> {
    f.finish()?.into_inner().map_err(|e| e.into_error())?;
    Ok(())
}

/// How many topics a row type writes one message on.
trait TopicsLen {
    const TOPICS_LEN: u64;
}

impl<R: common::output::Topics> TopicsLen for R {
    const TOPICS_LEN: u64 = R::TOPICS.len() as u64;
}

/// The sides' records under `dir/<scheme>/{master,slave}/` that are there.
pub fn side_records(dir: &Path, schemes: &[String]) -> anyhow::Result<Vec<SideRecord>> {
    let mut out = Vec::new();
    for scheme in schemes {
        for role in ["master", "slave"] {
            let d = dir.join(scheme).join(role);
            if let Some(rec) = read_side(&d, scheme, role)? {
                out.push(rec);
            }
        }
    }
    Ok(out)
}

/// The emulator's releases under `dir/<scheme>/emulator/releases.csv`, for each scheme
/// that has them.
pub fn emulator_releases(dir: &Path, schemes: &[String]) -> anyhow::Result<Vec<(String, Vec<ReleaseRow>)>> {
    let mut out = Vec::new();
    for scheme in schemes {
        let path = dir.join(scheme).join("emulator").join("releases.csv");
        let Ok(text) = std::fs::read_to_string(&path) else { continue };
        out.push((scheme.clone(), ReleaseRow::read(&text).map_err(|e| anyhow!("{}: {e}", path.display()))?));
    }
    Ok(out)
}

/// A side's record from its folder's CSV files; `None` if it has no trace.csv.
fn read_side(d: &Path, scheme: &str, role: &str) -> anyhow::Result<Option<SideRecord>> {
    let Ok(text) = std::fs::read_to_string(d.join("trace.csv")) else { return Ok(None) };
    let trace = SideRow::read(&text).map_err(|e| anyhow!("{}: {e}", d.join("trace.csv").display()))?;
    let inbox = match std::fs::read_to_string(d.join("inbox.csv")) {
        Ok(text) => InboxRow::read(&text).map_err(|e| anyhow!("{}: {e}", d.join("inbox.csv").display()))?,
        Err(_) => Vec::new(),
    };
    Ok(Some(SideRecord { scheme: scheme.into(), role: role.into(), trace, inbox }))
}

/// An attachment from a file, if it is there.
pub fn attachment(path: &Path, media: &str) -> Option<(String, String, Vec<u8>)> {
    let name = path.file_name()?.to_string_lossy().into_owned();
    std::fs::read(path).ok().map(|data| (name, media.to_string(), data))
}

/// The schemes of a trace, in the order they first appear.
pub fn schemes_of(rows: &[TraceRow]) -> Vec<String> {
    let mut seen: Vec<String> = Vec::new();
    for r in rows {
        if seen.last() != Some(&r.scheme) && !seen.contains(&r.scheme) {
            seen.push(r.scheme.clone());
        }
    }
    seen
}

/// `teleop export DIR --to mcap [--out FILE]`.
#[derive(Debug, clap::Args)]
pub struct ExportArgs {
    /// The folder of an earlier run: of `teleop sim` or `teleop run` (its trace.csv and,
    /// for a networked run, each side's folder) or of one side (its trace.csv and inbox.csv).
    pub dir: PathBuf,
    /// The format to write.
    #[arg(long, value_enum)]
    pub to: ExportFormat,
    /// The file to write (default: DIR/trace.mcap).
    #[arg(long)]
    pub out: Option<PathBuf>,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum ExportFormat {
    Mcap,
}

pub fn run(args: &ExportArgs) -> Result<(), Failure> {
    let dir = &args.dir;
    let trace_path = dir.join("trace.csv");
    let text = std::fs::read_to_string(&trace_path)
        .map_err(|e| Failure::Input(anyhow!("{}: {e} (a run's folder has its trace.csv)", trace_path.display())))?;
    let out = args.out.clone().unwrap_or_else(|| dir.join("trace.mcap"));
    let header = text.lines().next().unwrap_or_default();
    let started = std::time::Instant::now();
    let messages = if header == SideRow::columns().join(",") {
        // One side's folder: its own topics under /<role>, the role from meta.json.
        let meta = runtime::report::read_json::<runtime::meta::Meta>(&dir.join("meta.json")).ok();
        let role = meta.as_ref().map_or_else(|| folder_name(dir), |m| m.role.clone());
        let rec = read_side(dir, "", &role)?.unwrap_or_default();
        write_side(&out, &rec, dir)?
    } else {
        let rows = TraceRow::read(&text).map_err(|e| Failure::Input(anyhow!("{}: {e}", trace_path.display())))?;
        let schemes = schemes_of(&rows);
        let sides = side_records(dir, &schemes)?;
        let mut extras = Extras::default();
        extras.attachments.extend(attachment(&dir.join("summary.json"), "application/json"));
        let scenario = schemes.iter().map(|s| dir.join(s).join("master").join("scenario.toml")).find(|p| p.exists());
        extras.attachments.extend(scenario.and_then(|p| attachment(&p, "application/toml")));
        extras.run.insert("schemes".into(), schemes.join(","));
        extras.run.insert("exported_from".into(), dir.display().to_string());
        extras.releases = emulator_releases(dir, &schemes)?;
        write_trace(&out, &rows, &sides, &extras)?
    };
    tracing::info!("wrote {} ({messages} messages, {:.1} ms)", out.display(), started.elapsed().as_secs_f64() * 1e3);
    Ok(())
}

/// A side's joined file: the rows of its CSV files (across a rejoin, which its
/// trace.mcap files split) on its topics under `/<role>`, its scenario and meta.json attached.
fn write_side(out: &Path, rec: &SideRecord, dir: &Path) -> anyhow::Result<u64> {
    let cannot = || format!("cannot write {}", out.display());
    let mut f = McapFile::create(out)?;
    let messages = put_side(&mut f, &format!("/{}", rec.role), rec).with_context(cannot)?;
    let files = [("scenario.toml", "application/toml"), ("meta.json", "application/json")];
    for (name, media, data) in files.iter().filter_map(|(n, m)| attachment(&dir.join(n), m)) {
        f.attach(&name, &media, &data, 0).with_context(cannot)?;
    }
    close(f).with_context(cannot)?;
    Ok(messages)
}

fn folder_name(dir: &Path) -> String {
    dir.canonicalize().ok().and_then(|p| p.file_name().map(|n| n.to_string_lossy().into_owned())).unwrap_or_default()
}
