//! The MCAP trace of `teleop sim` and `teleop run` (`trace.mcap` beside `trace.csv`),
//! and `teleop export DIR --to mcap`, which writes it from an earlier run's CSV files:
//! the simulation trace's topics under `/<scheme>/` (with each side's
//! `sensor_msgs/msg/JointState` of every joint, `/<scheme>/<role>/joint_states`), each
//! side's own record of a networked run under `/<scheme>/sides/<role>/`, the channel emulator's releases under
//! `/<scheme>/emulator/`, the scenario and summary attached,
//! and what the run was in the `run` metadata record (docs/src/guide/looking.md).

use crate::Failure;
use anyhow::{anyhow, Context};
use common::output::{InboxRow, Record, ReleaseRow, SideRow, Topics, TraceRow};
use runtime::mcap::{Compression, JointStates, JointValue, McapFile, JOINT_STATES};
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

/// The JointState names of each side's joints, in joint order ([`runtime::mcap::joint_names`]);
/// a joint past them is `jointN`.
#[derive(Debug, Clone, Default)]
pub struct JointNames {
    pub master: Vec<String>,
    pub slave: Vec<String>,
}

impl JointNames {
    pub fn of(scenario: &common::scenario::Scenario) -> Self {
        use common::role::Role;
        Self {
            master: runtime::mcap::joint_names(scenario, Role::Master),
            slave: runtime::mcap::joint_names(scenario, Role::Slave),
        }
    }

    /// The names of the scenario at `path`, or none (`joint1`, ...) if it does not load.
    fn of_file(path: Option<&Path>) -> Self {
        path.and_then(|p| common::scenario::Scenario::load(p).ok()).map_or_else(Self::default, |s| Self::of(&s))
    }

    /// The names of side `role` (`master` or `slave`).
    fn of_role(&self, role: &str) -> Vec<String> {
        if role == "master" {
            self.master.clone()
        } else {
            self.slave.clone()
        }
    }
}

/// What goes into a run's `trace.mcap` besides its rows.
#[derive(Debug, Default)]
pub struct Extras {
    /// The JointState names of the sides' joints.
    pub joint_names: JointNames,
    /// (file name, media type, bytes): `scenario.toml`, `summary.json`, ...
    pub attachments: Vec<(String, String, Vec<u8>)>,
    /// The `run` metadata record.
    pub run: BTreeMap<String, String>,
    /// Each scheme's channel-emulator releases (a networked run's).
    pub releases: Vec<(String, Vec<ReleaseRow>)>,
}

/// Writes `path`: the trace rows of joint 1 (`joints[0]`) on their topics and each
/// step's joints (`joints[j]`, row for row alike) on the JointState topics, then each
/// side's record, then the attachments and the metadata. Returns the number of messages written.
pub fn write_trace(
    path: &Path,
    joints: &[Vec<TraceRow>],
    sides: &[SideRecord],
    extras: &Extras,
) -> anyhow::Result<u64> {
    let rows = joints.first().map_or(&[][..], Vec::as_slice);
    for (j, other) in joints.iter().enumerate().skip(1) {
        anyhow::ensure!(
            other.len() == rows.len(),
            "joint {} has {} trace rows, joint 1 has {}",
            j + 1,
            other.len(),
            rows.len()
        );
    }
    let mut f = TraceMcap::create(path, extras.joint_names.clone())?;
    for (k, row) in rows.iter().enumerate() {
        f.row(row)?;
        f.trace_joints(&row.scheme, row.log_time_ns(), joints.iter().map(|rows| &rows[k]))?;
    }
    f.finish(sides, extras)
}

/// A trace row's master and slave joint: position, velocity and the outside force.
fn trace_row_joints(r: &TraceRow) -> (JointValue, JointValue) {
    (
        JointValue { position: r.xm, velocity: r.vm, effort: r.fh },
        JointValue { position: r.xs, velocity: r.vs, effort: r.fe },
    )
}

/// A scheme's two JointState topics in a trace.mcap.
#[derive(Debug)]
struct SchemeJoints {
    scheme: String,
    master: JointStates,
    slave: JointStates,
}

/// A trace.mcap being written ([`write_trace`]): the trace rows as they come, then the
/// rest at [`TraceMcap::finish`].
#[derive(Debug)]
pub struct TraceMcap {
    path: PathBuf,
    f: McapFile<BufWriter<File>>,
    messages: u64,
    names: JointNames,
    /// Each scheme's JointState topics, declared after its first trace row.
    joints: Vec<SchemeJoints>,
    /// A step's master and slave joints, gathered.
    step: (Vec<JointValue>, Vec<JointValue>),
}

impl TraceMcap {
    /// Creates `path`; the sides' joints are named `names` on the JointState topics.
    pub fn create(path: &Path, names: JointNames) -> anyhow::Result<Self> {
        let f = McapFile::create(path)?.compressed(Compression::default());
        Ok(Self { path: path.to_path_buf(), f, messages: 0, names, joints: Vec::new(), step: Default::default() })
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

    /// One step of `scheme` at `log_time_ns`: every joint of the master and the slave
    /// (`joints`, joint order) in one message on each side's JointState topic.
    pub fn joints(
        &mut self,
        scheme: &str,
        log_time_ns: i64,
        joints: impl Iterator<Item = (JointValue, JointValue)>,
    ) -> anyhow::Result<()> {
        let cannot = self.cannot();
        let i = match self.joints.iter().rposition(|s| s.scheme == scheme) {
            Some(i) => i,
            None => {
                let topic = |role: &str| format!("/{scheme}/{role}/{JOINT_STATES}");
                let master = JointStates::declare(&mut self.f, &topic("master"), self.names.master.clone());
                let slave = JointStates::declare(&mut self.f, &topic("slave"), self.names.slave.clone());
                let (master, slave) = (master.context(cannot.clone())?, slave.context(cannot.clone())?);
                self.joints.push(SchemeJoints { scheme: scheme.to_string(), master, slave });
                self.joints.len() - 1
            }
        };
        let (m, s) = &mut self.step;
        m.clear();
        s.clear();
        joints.for_each(|(a, b)| {
            m.push(a);
            s.push(b);
        });
        let sides = &mut self.joints[i];
        sides.master.step(&mut self.f, log_time_ns, m.iter().copied()).context(cannot.clone())?;
        sides.slave.step(&mut self.f, log_time_ns, s.iter().copied()).context(cannot)?;
        self.messages += 2;
        Ok(())
    }

    /// [`TraceMcap::joints`] of a step's trace rows, one a joint.
    pub fn trace_joints<'r>(
        &mut self,
        scheme: &str,
        log_time_ns: i64,
        rows: impl Iterator<Item = &'r TraceRow>,
    ) -> anyhow::Result<()> {
        self.joints(scheme, log_time_ns, rows.map(trace_row_joints))
    }

    /// Each side's record, the emulator's releases, the attachments and the metadata;
    /// the number of messages written.
    pub fn finish(mut self, sides: &[SideRecord], extras: &Extras) -> anyhow::Result<u64> {
        let cannot = self.cannot();
        let f = &mut self.f;
        for s in sides {
            let (prefix, names) = (format!("/{}/sides/{}", s.scheme, s.role), self.names.of_role(&s.role));
            self.messages += put_side(f, &prefix, s, names).context(cannot.clone())?;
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

/// A side's rows on its topics under `prefix`, and each step's joints (named `names`)
/// on its JointState topic; the number of messages.
fn put_side(
    f: &mut McapFile<BufWriter<File>>,
    prefix: &str,
    rec: &SideRecord,
    names: Vec<String>,
) -> anyhow::Result<u64> {
    f.declare::<SideRow>(prefix)?;
    f.declare::<InboxRow>(prefix)?;
    let mut joints = JointStates::declare(f, &format!("{prefix}/{JOINT_STATES}"), names)?;
    for row in &rec.trace {
        f.write(prefix, row)?;
        let value = JointValue { position: row.x, velocity: row.v, effort: row.force };
        joints.push(f, row.log_time_ns(), row.joint as usize, value)?;
    }
    joints.flush(f)?;
    for row in &rec.inbox {
        f.write(prefix, row)?;
    }
    Ok(rec.trace.len() as u64 * SideRow::TOPICS_LEN + rec.inbox.len() as u64 + joints.messages())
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
        let names = JointNames::of_file(Some(&dir.join("scenario.toml"))).of_role(&role);
        write_side(&out, &rec, dir, names)?
    } else {
        let rows = TraceRow::read(&text).map_err(|e| Failure::Input(anyhow!("{}: {e}", trace_path.display())))?;
        let schemes = schemes_of(&rows);
        let sides = side_records(dir, &schemes)?;
        let mut extras = Extras::default();
        extras.attachments.extend(attachment(&dir.join("summary.json"), "application/json"));
        let scenario = schemes.iter().map(|s| dir.join(s).join("master").join("scenario.toml")).find(|p| p.exists());
        extras.joint_names = JointNames::of_file(scenario.as_deref());
        extras.attachments.extend(scenario.and_then(|p| attachment(&p, "application/toml")));
        extras.run.insert("schemes".into(), schemes.join(","));
        extras.run.insert("exported_from".into(), dir.display().to_string());
        extras.releases = emulator_releases(dir, &schemes)?;
        let mut joints = vec![rows];
        joints.extend(other_joint_traces(dir)?);
        write_trace(&out, &joints, &sides, &extras)?
    };
    tracing::info!("wrote {} ({messages} messages, {:.1} ms)", out.display(), started.elapsed().as_secs_f64() * 1e3);
    Ok(())
}

/// The trace rows of joints 2, 3, ... of a run's folder: `trace-2.csv`, `trace-3.csv`,
/// ... as long as there is one.
fn other_joint_traces(dir: &Path) -> anyhow::Result<Vec<Vec<TraceRow>>> {
    let mut out = Vec::new();
    for j in 1.. {
        let path = dir.join(crate::sim::trace_file(j));
        let Ok(text) = std::fs::read_to_string(&path) else { break };
        out.push(TraceRow::read(&text).map_err(|e| anyhow!("{}: {e}", path.display()))?);
    }
    Ok(out)
}

/// A side's joined file: the rows of its CSV files (across a rejoin, which its
/// trace.mcap files split) on its topics under `/<role>` (its joints named `names`),
/// its scenario and meta.json attached.
fn write_side(out: &Path, rec: &SideRecord, dir: &Path, names: Vec<String>) -> anyhow::Result<u64> {
    let cannot = || format!("cannot write {}", out.display());
    let mut f = McapFile::create(out)?.compressed(Compression::default());
    let messages = put_side(&mut f, &format!("/{}", rec.role), rec, names).with_context(cannot)?;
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
