//! `teleop soak SCENARIO --minutes M`: one long networked run per scheme, watched as it
//! goes. Every `--every` seconds of run time (a minute by default) it reads what the
//! sides wrote since (the tails of their traces and inboxes, never the whole files) and
//! samples each process's memory and CPU from /proc, then prints one line and appends
//! one row to `soak.csv` (and `soak.json`): lateness p50/p99 and overruns per side,
//! measured minus injected delay p50/p99 per direction, the slave's clock offset
//! estimate and its bound, RSS and CPU per process, bytes written. A scenario of several
//! joints also gets each joint's tracking errors and the whole side's per row; the side's
//! figures are its steps', taken once per step (from joint 1's rows) whatever the
//! joints. It ends with the run's health (`teleop run`'s), and exits 3 if the run was
//! degraded.

use crate::launch::{launch, Options};
use crate::{load_scenario, Failure, SchemeArg};
use anyhow::{anyhow, Context};
use common::output::{InboxRow, Record, SideRow};
use common::scenario::Scenario;
use common::sim::TargetCursor;
use std::collections::BTreeMap;
use std::io::{Read, Seek, SeekFrom, Write};
use std::path::PathBuf;
use std::time::Duration;

#[derive(Debug, clap::Args)]
pub struct SoakArgs {
    /// The scenario file (TOML).
    pub scenario: PathBuf,
    /// Run time per scheme, minutes.
    #[arg(long, default_value_t = 60.0)]
    pub minutes: f64,
    /// Which schemes to run, one after the other (default: the scenario's `scheme`).
    #[arg(long)]
    pub scheme: Option<SchemeArg>,
    /// Seconds of run time per report row.
    #[arg(long, default_value_t = 60.0)]
    pub every: f64,
    /// The sides' `--trace-every` (the figures then come from every Nth step).
    #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u64).range(1..=1000))]
    pub trace_every: u64,
    /// Output folder (default: runs/<scenario name>-soak).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// The sides' MCAP recording.
    #[command(flatten)]
    pub record: runtime::record::args::RecordArgs,
}

/// The complete rows appended to a record file since the last call.
#[derive(Debug)]
struct Tail<R> {
    path: PathBuf,
    offset: u64,
    /// The next line's number (1: the header is still to come).
    line: u64,
    row: std::marker::PhantomData<R>,
}

impl<R: Record> Tail<R> {
    fn new(path: PathBuf) -> Self {
        Self { path, offset: 0, line: 1, row: std::marker::PhantomData }
    }

    /// New complete rows; a file that does not read is reported once and then ignored.
    fn rows(&mut self) -> Vec<R> {
        let Ok(mut f) = std::fs::File::open(&self.path) else { return Vec::new() };
        let mut buf = Vec::new();
        if self.line == 0 || f.seek(SeekFrom::Start(self.offset)).and_then(|_| f.read_to_end(&mut buf)).is_err() {
            return Vec::new();
        }
        let Some(end) = buf.iter().rposition(|&b| b == b'\n') else { return Vec::new() };
        self.offset += end as u64 + 1;
        let text = String::from_utf8_lossy(&buf[..=end]);
        let lines = text.matches('\n').count() as u64;
        let read = if self.line == 1 { R::read(&text) } else { R::read_rows(&text, self.line) };
        match read {
            Ok(rows) => {
                self.line += lines;
                rows
            }
            Err(e) => {
                tracing::warn!("{}: {e}: no longer watched", self.path.display());
                self.line = 0;
                Vec::new()
            }
        }
    }
}

/// One interval's raw figures, before percentiles.
#[derive(Debug, Default)]
struct Bucket {
    lateness: [Vec<f64>; 2],
    overruns: [u64; 2],
    safe_rows: [u64; 2],
    delay_err: [Vec<f64>; 2],
    offset: Option<(f64, f64)>,
    /// With several joints, each side's (master, slave) tracking error of each joint;
    /// empty for one joint.
    tracking: [Vec<Spread>; 2],
}

/// The RMS and the largest magnitude of an error over some rows.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
struct Spread {
    n: usize,
    sum_sq: f64,
    max: f64,
}

impl Spread {
    fn add(&mut self, e: f64) {
        self.n += 1;
        self.sum_sq += e * e;
        // NaN must not hide: max of NaN stays NaN.
        self.max = if e.is_nan() || self.max.is_nan() { f64::NAN } else { self.max.max(e.abs()) };
    }

    /// The spread over the rows of both.
    fn merge(self, other: Spread) -> Spread {
        let max = if self.max.is_nan() || other.max.is_nan() { f64::NAN } else { self.max.max(other.max) };
        Spread { n: self.n + other.n, sum_sq: self.sum_sq + other.sum_sq, max }
    }

    /// RMS (NaN over no rows).
    fn rms(&self) -> f64 {
        if self.n == 0 {
            f64::NAN
        } else {
            (self.sum_sq / self.n as f64).sqrt()
        }
    }

    /// The largest magnitude (NaN over no rows).
    fn largest(&self) -> f64 {
        if self.n == 0 {
            f64::NAN
        } else {
            self.max
        }
    }
}

/// Sorts `v` in place and takes its `q` quantile (`runtime::stats::percentile`).
fn pct(v: &mut [f64], q: f64) -> f64 {
    v.sort_by(f64::total_cmp);
    runtime::stats::percentile(v, q)
}

/// RSS (bytes) and CPU time (s) of a running process, from /proc.
fn proc_usage(pid: u32) -> (f64, f64) {
    let rss = std::fs::read_to_string(format!("/proc/{pid}/status"))
        .ok()
        .and_then(|s| s.lines().find(|l| l.starts_with("VmRSS:")).map(str::to_string))
        .and_then(|l| l.split_whitespace().nth(1).and_then(|k| k.parse::<f64>().ok()))
        .map_or(f64::NAN, |kb| kb * 1024.0);
    // utime and stime are the 14th and 15th fields, in clock ticks (USER_HZ, 100 on Linux).
    let cpu = std::fs::read_to_string(format!("/proc/{pid}/stat"))
        .ok()
        .and_then(|s| {
            let rest = s.rsplit_once(')')?.1.split_whitespace().collect::<Vec<_>>();
            Some((rest.get(11)?.parse::<f64>().ok()? + rest.get(12)?.parse::<f64>().ok()?) / 100.0)
        })
        .unwrap_or(f64::NAN);
    (rss, cpu)
}

const SIDES: [&str; 2] = ["master", "slave"];
const PROCS: [&str; 3] = ["master", "slave", "channel-emulator"];

/// The watcher of one run: the four tails, the open buckets, the rows written.
struct Watch<'a> {
    scenario: &'a Scenario,
    /// With several joints, each side's (master, slave) target of each joint, read
    /// forward as the traces come in; empty for one joint.
    targets: [Vec<TargetCursor>; 2],
    dir: PathBuf,
    every_s: f64,
    traces: [Tail<SideRow>; 2],
    inboxes: [Tail<InboxRow>; 2],
    buckets: BTreeMap<i64, Bucket>,
    cpu_before: BTreeMap<&'static str, f64>,
    /// The last RSS and CPU time read of each process while it ran.
    usage: BTreeMap<&'static str, (f64, f64)>,
    latest_t: f64,
    reported: i64,
    csv: std::fs::File,
    rows: Vec<serde_json::Value>,
}

impl<'a> Watch<'a> {
    /// A watcher of the run in `dir`, a row every `every_s` seconds into `csv`, nothing
    /// read yet.
    fn new(scenario: &'a Scenario, dir: &std::path::Path, every_s: f64, csv: std::fs::File) -> Self {
        let file = |side: &str, f: &str| dir.join(side).join(f);
        let cursors = || match scenario.joint_count() {
            1 => Vec::new(),
            j => (0..j).map(|j| TargetCursor::new(scenario, j)).collect(),
        };
        Watch {
            scenario,
            targets: [cursors(), cursors()],
            dir: dir.to_path_buf(),
            every_s,
            traces: [Tail::new(file("master", "trace.csv")), Tail::new(file("slave", "trace.csv"))],
            inboxes: [Tail::new(file("master", "inbox.csv")), Tail::new(file("slave", "inbox.csv"))],
            buckets: BTreeMap::new(),
            cpu_before: BTreeMap::new(),
            usage: BTreeMap::new(),
            latest_t: 0.0,
            reported: -1,
            csv,
            rows: Vec::new(),
        }
    }

    /// The bucket of the interval holding `t_s`.
    fn bucket(&mut self, t_s: f64) -> &mut Bucket {
        self.buckets.entry((t_s / self.every_s).floor() as i64).or_default()
    }

    /// Reads what is new: the four files' tails and each running process's usage.
    fn read(&mut self, procs: &[(&'static str, u32)]) {
        for &(name, pid) in procs {
            let (rss, cpu) = proc_usage(pid);
            if rss.is_finite() && cpu.is_finite() {
                self.usage.insert(name, (rss, cpu));
            }
        }
        let step_s = self.scenario.step_ns as f64 * 1e-9;
        for i in 0..2 {
            for r in self.traces[i].rows() {
                if !self.targets[i].is_empty() {
                    self.track(i, &r);
                }
                // The loop's figures are the side's, in every joint's row alike.
                if r.joint != 0 {
                    continue;
                }
                let (t_s, l, c) = (r.t_s, r.lateness_s, r.compute_s);
                if i == 0 {
                    self.latest_t = self.latest_t.max(t_s);
                }
                let b = self.bucket(t_s);
                b.lateness[i].push(l);
                b.overruns[i] += u64::from(l + c > step_s);
                b.safe_rows[i] += u64::from(r.safe);
                if i == 1 {
                    let (o, e) = (r.clock_offset_s, r.clock_offset_err_s);
                    if o.is_finite() {
                        b.offset = Some((o, b.offset.map_or(e, |(_, m)| m.max(e))));
                    }
                }
            }
            // The master's inbox holds s2m samples; the slave's m2s.
            let channel = if i == 0 { &self.scenario.delay_s2m } else { &self.scenario.delay_m2s };
            for r in self.inboxes[i].rows() {
                // A sample of several joints is a row per joint, one receipt.
                if r.is_force() || r.joint != 0 {
                    continue;
                }
                let (recv_ns, stamp_ns) = (r.recv_ns, r.stamp_ns);
                // Measured minus injected: the age on receipt minus what the channel gave it.
                let err = (recv_ns - channel.release_ns(stamp_ns)) as f64 * 1e-9;
                self.bucket(r.step as f64 * step_s).delay_err[i].push(err);
            }
        }
    }

    /// Adds side `i`'s (0 master, 1 slave) row `r` to its joint's tracking error: its
    /// position minus the delay-free target's at the row's step.
    fn track(&mut self, i: usize, r: &SideRow) {
        let j = r.joint as usize;
        let k = (r.t_s * 1e9 / self.scenario.step_ns as f64).round() as i64;
        let Some(target) = self.targets[i].get_mut(j).and_then(|c| c.at(k)) else { return };
        let e = r.x - if i == 0 { target.xm } else { target.xs };
        let joints = self.targets[i].len();
        let spreads = &mut self.bucket(r.t_s).tracking[i];
        spreads.resize(joints, Spread::default());
        spreads[j].add(e);
    }

    /// Reports every interval the master's trace has passed (by half a second, so that
    /// the slave and the inboxes have caught up), or all of them at the end.
    fn report(&mut self, procs: &[(&'static str, u32)], at_end: bool) -> anyhow::Result<()> {
        let ready: Vec<i64> = self
            .buckets
            .keys()
            .copied()
            .filter(|&i| at_end || self.latest_t >= (i + 1) as f64 * self.every_s + 0.5)
            .collect();
        for i in ready {
            let mut b = self.buckets.remove(&i).unwrap_or_default();
            let end_s = (i + 1) as f64 * self.every_s;
            let partial = self.latest_t < end_s - 1e-9;
            let mut row = serde_json::json!({ "interval": i, "t_s": end_s.min(self.latest_t), "partial": partial });
            for (k, side) in SIDES.iter().enumerate() {
                row[format!("{side}_lateness_p50_us")] = (pct(&mut b.lateness[k], 0.5) * 1e6).into();
                row[format!("{side}_lateness_p99_us")] = (pct(&mut b.lateness[k], 0.99) * 1e6).into();
                row[format!("{side}_overruns")] = b.overruns[k].into();
                row[format!("{side}_safe_rows")] = b.safe_rows[k].into();
            }
            for (k, dir) in ["s2m", "m2s"].iter().enumerate() {
                row[format!("{dir}_delay_err_p50_us")] = (pct(&mut b.delay_err[k], 0.5) * 1e6).into();
                row[format!("{dir}_delay_err_p99_us")] = (pct(&mut b.delay_err[k], 0.99) * 1e6).into();
            }
            let (o, e) = b.offset.unwrap_or((f64::NAN, f64::NAN));
            row["slave_clock_offset_us"] = (o * 1e6).into();
            row["slave_clock_bound_us"] = (e * 1e6).into();
            for &(name, _) in procs {
                let (rss, cpu) = self.usage.get(name).copied().unwrap_or((f64::NAN, f64::NAN));
                let before = self.cpu_before.insert(name, cpu).unwrap_or(0.0);
                row[format!("{name}_rss_mb")] = (rss / 1e6).into();
                row[format!("{name}_cpu_pct")] = ((cpu - before) / self.every_s * 100.0).into();
            }
            let mut bytes = 0u64;
            for side in SIDES {
                for file in ["trace.csv", "inbox.csv"] {
                    bytes += std::fs::metadata(self.dir.join(side).join(file)).map_or(0, |m| m.len());
                }
            }
            row["bytes_written_mb"] = (bytes as f64 / 1e6).into();
            let tracking = self.tracking_figures(&mut row, &b);
            let g = |k: &str| row[k].as_f64().unwrap_or(f64::NAN);
            tracing::info!(
                "{:>6.0} s: lateness p50/p99 master {:.0}/{:.0} us slave {:.0}/{:.0} us, overruns {}/{}; \
                 delay err p50/p99 m2s {:.0}/{:.0} us s2m {:.0}/{:.0} us; clock {:+.1} ± {:.1} us; \
                 RSS master/slave/emulator {:.1}/{:.1}/{:.1} MB, CPU {:.0}/{:.0}/{:.0} %; {:.1} MB written{tracking}",
                g("t_s"),
                g("master_lateness_p50_us"),
                g("master_lateness_p99_us"),
                g("slave_lateness_p50_us"),
                g("slave_lateness_p99_us"),
                row["master_overruns"],
                row["slave_overruns"],
                g("m2s_delay_err_p50_us"),
                g("m2s_delay_err_p99_us"),
                g("s2m_delay_err_p50_us"),
                g("s2m_delay_err_p99_us"),
                g("slave_clock_offset_us"),
                g("slave_clock_bound_us"),
                g("master_rss_mb"),
                g("slave_rss_mb"),
                g("channel-emulator_rss_mb"),
                g("master_cpu_pct"),
                g("slave_cpu_pct"),
                g("channel-emulator_cpu_pct"),
                g("bytes_written_mb"),
            );
            self.write_csv(&row)?;
            self.rows.push(row);
            self.reported = i;
        }
        Ok(())
    }

    /// With several joints, sets the interval's tracking figures in `row` (rad): the whole
    /// side's `rms_exm`, `max_exm`, `rms_exs`, `max_exs` over every joint's rows, then
    /// each joint's as `joint<k>_rms_exm` .. (from 1); returns their words for the log
    /// line (empty for one joint).
    fn tracking_figures(&self, row: &mut serde_json::Value, b: &Bucket) -> String {
        let joints = self.targets[0].len();
        if joints == 0 {
            return String::new();
        }
        let spread = |i: usize, j: usize| b.tracking[i].get(j).copied().unwrap_or_default();
        let whole = |i: usize| (0..joints).map(|j| spread(i, j)).fold(Spread::default(), Spread::merge);
        let mut set = |prefix: &str, m: Spread, s: Spread| {
            for (k, v) in
                [("rms_exm", m.rms()), ("max_exm", m.largest()), ("rms_exs", s.rms()), ("max_exs", s.largest())]
            {
                row[format!("{prefix}{k}")] = v.into();
            }
        };
        set("", whole(0), whole(1));
        for j in 0..joints {
            set(&format!("joint{}_", j + 1), spread(0, j), spread(1, j));
        }
        let worst = (0..joints).max_by(|&a, &c| spread(0, a).rms().total_cmp(&spread(0, c).rms())).unwrap_or(0);
        format!(
            "; tracking rms exm/exs {:.4}/{:.4} rad, largest rms exm joint {} {:.4} rad",
            whole(0).rms(),
            whole(1).rms(),
            worst + 1,
            spread(0, worst).rms()
        )
    }

    /// Appends `row` to soak.csv (its header first, before the first row) and flushes.
    fn write_csv(&mut self, row: &serde_json::Value) -> anyhow::Result<()> {
        let obj = row.as_object().ok_or_else(|| anyhow!("a soak row is an object"))?;
        if self.rows.is_empty() {
            writeln!(self.csv, "{}", obj.keys().cloned().collect::<Vec<_>>().join(","))?;
        }
        writeln!(self.csv, "{}", obj.values().map(|v| v.to_string()).collect::<Vec<_>>().join(","))?;
        Ok(self.csv.flush()?)
    }
}

/// `teleop soak`: runs every scheme of the scenario for `--minutes` in turn, a row of
/// figures every `--every` seconds, and writes `soak.json`; a degraded run is the exit
/// status's [`Failure::Degraded`].
pub fn run(args: &SoakArgs) -> Result<(), Failure> {
    let scenario = validate(args)?;
    let out = args.out.clone().unwrap_or_else(|| crate::default_out(&format!("{}-soak", scenario.name)));
    let opts = Options { trace_every: args.trace_every, record: args.record.clone(), ..Options::default() };
    let mut summary = serde_json::Map::new();
    let mut degraded = Vec::new();
    for &scheme in &scenario.schemes {
        let (entry, reasons) = soak_scheme(args, &scenario, &opts, scheme, &out.join(scheme.name()))?;
        degraded.extend(reasons.iter().map(|r| format!("{}: {r}", scheme.name())));
        summary.insert(scheme.name().into(), entry);
    }
    let path = out.join("soak.json");
    std::fs::write(&path, serde_json::to_string_pretty(&summary).map_err(anyhow::Error::from)? + "\n")
        .with_context(|| format!("cannot write {}", path.display()))?;
    tracing::info!("wrote {}", out.display());
    if degraded.is_empty() {
        Ok(())
    } else {
        Err(Failure::Degraded(anyhow!("the soak was degraded: {}", degraded.join("; "))))
    }
}

/// Loads the scenario with the soak's length and schemes and checks the flags and that
/// the three binaries are there; every error is an input error.
fn validate(args: &SoakArgs) -> Result<Scenario, Failure> {
    let mut scenario = load_scenario(&args.scenario)?;
    if !(args.minutes.is_finite() && args.minutes > 0.0) {
        return Err(Failure::Input(anyhow!("--minutes: must be positive, got {}", args.minutes)));
    }
    if !(args.every.is_finite() && args.every >= 1.0) {
        return Err(Failure::Input(anyhow!("--every: must be at least 1 s, got {}", args.every)));
    }
    let step = scenario.step_ns as f64 * 1e-9;
    scenario.set_timing(args.minutes * 60.0, step).map_err(|e| Failure::Input(anyhow!("--minutes: {}", e.problem)))?;
    if let Some(s) = &args.scheme {
        scenario.schemes = s.0.clone();
    }
    for bin in PROCS {
        crate::launch::sibling(bin).map_err(Failure::Input)?;
    }
    Ok(scenario)
}

/// Soaks one scheme into `dir`: launches the run, watches it while it is supervised,
/// reports the last interval and writes the scheme's `soak.json`; returns its entry and
/// the reasons it was degraded.
fn soak_scheme(
    args: &SoakArgs,
    scenario: &Scenario,
    opts: &Options,
    scheme: common::scheme::Scheme,
    dir: &std::path::Path,
) -> Result<(serde_json::Value, Vec<String>), Failure> {
    std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
    tracing::info!(
        "soak: {} scheme, {} min, a row every {} s, into {}",
        scheme.name(),
        args.minutes,
        args.every,
        dir.display()
    );
    let mut launched = launch(&args.scenario, scenario, scheme, dir, opts)?;
    let pids: Vec<(&'static str, u32)> =
        PROCS.iter().filter_map(|n| launched.procs.iter().find(|p| p.name == *n).map(|p| (*n, p.child.id()))).collect();
    let csv = std::fs::File::create(dir.join("soak.csv")).context("cannot create soak.csv")?;
    let mut watch = Watch::new(scenario, dir, args.every, csv);
    let mut failed = None;
    let limit = Duration::from_secs_f64(scenario.duration_s + 60.0);
    let endings = crate::run::supervise(&mut launched.procs, limit, || {
        watch.read(&pids);
        if let Err(e) = watch.report(&pids, false) {
            failed.get_or_insert(e);
        }
    });
    drop(launched.procs);
    watch.read(&[]);
    watch.report(&pids, true)?;
    if let Some(e) = failed {
        return Err(e.into());
    }
    let meta = |side: &str| crate::run::read_if_there::<runtime::meta::Meta>(&dir.join(side).join("meta.json"));
    let (m, s) = (meta("master"), meta("slave"));
    let emulator = dir.join("emulator").join("emulator.json").exists();
    let health = crate::health::assess(scenario, opts, &endings, m.as_ref(), s.as_ref(), emulator);
    let entry =
        serde_json::json!({ "intervals": watch.rows, "health": health.report, "last_interval": watch.reported });
    std::fs::write(dir.join("soak.json"), serde_json::to_string_pretty(&entry).map_err(anyhow::Error::from)? + "\n")
        .context("cannot write soak.json")?;
    Ok((entry, health.reasons))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_tail_reads_only_complete_new_lines() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("t.csv");
        let row = |t_s: f64| SideRow { t_s, ..SideRow::default() }.line();
        let (one, two) = (row(1.0), row(2.0));
        std::fs::write(&path, format!("{}\n{one}\n{}", SideRow::columns().join(","), &two[..3])).unwrap();
        let mut t = Tail::<SideRow>::new(path.clone());
        assert_eq!(t.rows().iter().map(|r| r.t_s).collect::<Vec<_>>(), [1.0]);
        let mut f = std::fs::OpenOptions::new().append(true).open(&path).unwrap();
        f.write_all(format!("{}\n{}\n", &two[3..], row(3.0)).as_bytes()).unwrap();
        assert_eq!(t.rows().iter().map(|r| r.t_s).collect::<Vec<_>>(), [2.0, 3.0]);
        assert!(t.rows().is_empty());
        // A bad row: reported, and the file is no longer read.
        f.write_all(b"x\n").unwrap();
        f.write_all(format!("{}\n", row(4.0)).as_bytes()).unwrap();
        assert!(t.rows().is_empty() && t.rows().is_empty());
    }

    #[test]
    fn this_process_shows_in_proc() {
        let (rss, cpu) = proc_usage(std::process::id());
        assert!(rss > 1e5 && cpu >= 0.0, "{rss} {cpu}");
    }
}
