//! Starting and watching the three processes of a networked run on this machine
//! (`teleop run`, `teleop soak`, `teleop bench`): the emulator, the slave and the master
//! on free localhost ports with explicit endpoints, each with its log; when each one
//! ended and how, so that a run can name a process that ended before the others. Each
//! process is a [`Proc`] (`crate::child`).

pub use crate::child::Proc;
use anyhow::anyhow;
use common::scenario::Scenario;
use common::scheme::Scheme;
use std::path::{Path, PathBuf};

/// A binary of this workspace: next to the running `teleop`.
pub fn sibling(name: &str) -> anyhow::Result<PathBuf> {
    let me = std::env::current_exe()?;
    let dir = me.parent().ok_or_else(|| anyhow!("no folder for {}", me.display()))?;
    let path = dir.join(name);
    if path.exists() {
        Ok(path)
    } else {
        Err(anyhow!(
            "cannot find `{name}` next to {} (build everything: cargo build --release --workspace)",
            me.display()
        ))
    }
}

/// The first file `name` in a folder of `PATH` (an installed tool such as `zenohd`).
pub fn on_path(name: &str) -> Option<PathBuf> {
    let path = std::env::var_os("PATH")?;
    std::env::split_paths(&path).map(|d| d.join(name)).find(|p| p.is_file())
}

/// A free TCP port on 127.0.0.1 for a process to listen on: [`free_port_where`] a TCP
/// listener binds.
pub fn free_port() -> anyhow::Result<u16> {
    free_port_where(|port| std::net::TcpListener::bind(("127.0.0.1", port)).is_ok())
}

/// A free UDP port on 127.0.0.1 (for QUIC): [`free_port_where`] a UDP socket binds.
pub fn free_udp_port() -> anyhow::Result<u16> {
    free_port_where(|port| std::net::UdpSocket::bind(("127.0.0.1", port)).is_ok())
}

/// A port that `binds` (bound and released), taken outside the kernel's ephemeral range
/// (`/proc/sys/net/ipv4/ip_local_port_range`): the local ports of outgoing connections
/// come from that range, so a port released there can be taken by some process's
/// connection before the process meant to listen on it does. Each call of a process walks
/// on from the last (from a start that differs between processes), so one process never
/// hands out one port twice until it has gone round the range.
pub fn free_port_where(binds: impl Fn(u16) -> bool) -> anyhow::Result<u16> {
    use std::sync::atomic::{AtomicU32, Ordering};
    use std::sync::OnceLock;
    static START: OnceLock<u32> = OnceLock::new();
    static NEXT: AtomicU32 = AtomicU32::new(0);
    let (low, high) = outside_ephemeral();
    let span = u32::from(high - low) + 1;
    let start = *START.get_or_init(|| {
        let nanos = std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map_or(0, |d| d.subsec_nanos());
        std::process::id().wrapping_mul(2_654_435_761) ^ nanos
    });
    for _ in 0..span.min(4096) {
        let port = low as u32 + start.wrapping_add(NEXT.fetch_add(1, Ordering::Relaxed)) % span;
        if binds(port as u16) {
            return Ok(port as u16);
        }
    }
    anyhow::bail!("no free port on 127.0.0.1 in {low}..={high}")
}

/// The ports below the ephemeral range (from 10000), or above it when it starts too low
/// to leave a thousand below.
fn outside_ephemeral() -> (u16, u16) {
    let range = std::fs::read_to_string("/proc/sys/net/ipv4/ip_local_port_range").ok().and_then(|t| {
        let mut n = t.split_whitespace().map(|w| w.parse::<u16>().ok());
        Some((n.next()??, n.next()??))
    });
    match range {
        Some((low, _)) if low > 11_000 => (10_000, low - 1),
        Some((_, high)) if high < 64_000 => (high + 1, 65_535),
        _ => (20_000, 29_999),
    }
}

/// How to start a run's processes, besides the scenario: faults to inject and
/// recording options.
#[derive(Debug, Clone, Default)]
pub struct Options {
    /// No channel emulator.
    pub direct: bool,
    /// `(role, seconds)`: `--clock-offset` of that process.
    pub clock_offsets: Vec<(String, f64)>,
    /// `(role, "SECONDS@RUN_TIME")`: `--wall-step` of that process.
    pub wall_steps: Vec<(String, String)>,
    /// The emulator's `--blackout-m2s` and `--blackout-s2m` windows (FROM:TO).
    pub blackout_m2s: Vec<String>,
    pub blackout_s2m: Vec<String>,
    /// The sides' `--trace-every`.
    pub trace_every: u64,
    /// Every process with `--rt`.
    pub rt: bool,
    /// The sides (`master`, `slave`) whose reference device (`teleop device`) is started
    /// too, connected to its side.
    pub external: Vec<String>,
    /// The sides' `--trace` (their CSV files are always wanted by `teleop run`).
    pub side_trace: runtime::mcap::TraceFormat,
    /// The sides' MCAP flags (`--mcap-compression`, `--max-file-size`, `--max-file-duration`).
    pub record: runtime::record::args::RecordArgs,
    /// The live view to feed (`teleop run --live`), if any.
    pub live: Option<crate::live::LiveView>,
    /// Every process's Zenoh mode (peer when not given).
    pub mode: Option<runtime::net::Mode>,
    /// Routers every process connects to (`--connect`); with client mode, the only
    /// endpoints: no process listens and none connects to another.
    pub routers: Vec<String>,
    /// Authenticated messages: a fresh key in each run's folder (`auth.key`), given to
    /// the emulator and both sides with `--auth-key`.
    pub auth: bool,
}

impl Options {
    /// Every process a client of the routers: no listening port, no direct link.
    pub fn clients(&self) -> bool {
        self.mode == Some(runtime::net::Mode::Client)
    }

    /// Faults the user scheduled that put a side in safe mode (the blackouts).
    pub fn scheduled_outage(&self) -> bool {
        !(self.blackout_m2s.is_empty() && self.blackout_s2m.is_empty())
    }
}

/// A run's processes, started: emulator (unless direct), slave, master, in that order.
#[derive(Debug)]
pub(crate) struct Launched {
    pub(crate) procs: Vec<Proc>,
    /// The run's name on the network.
    pub(crate) run: String,
    /// Where one more process (the live view) joins the run: every process's listening
    /// endpoint, or the routers when the processes are clients.
    pub(crate) endpoints: Vec<String>,
}

/// Starts the three processes of one scheme's run into `dir`.
pub(crate) fn launch(
    scenario_path: &Path,
    scenario: &Scenario,
    scheme: Scheme,
    dir: &Path,
    opts: &Options,
) -> anyhow::Result<Launched> {
    std::fs::create_dir_all(dir)?;
    let direct = opts.direct;
    let run = format!("run{}x{}", std::process::id(), free_port()?);
    let (pm, ps, pe) = (free_port()?, free_port()?, free_port()?);
    if opts.auth {
        // A fresh key per run: the one a former run left here is not reused.
        let _ = std::fs::remove_file(dir.join(AUTH_KEY));
        crate::key::write_new(&dir.join(AUTH_KEY))?;
    }
    let flags = Flags {
        scenario: scenario_path.display().to_string(),
        run: run.clone(),
        duration: format!("{}", scenario.duration_s),
        step: format!("{}", scenario.step_ns as f64 * 1e-9),
        scheme,
        dir,
        opts,
    };
    let mut procs = Vec::new();
    if !direct {
        let args = flags.emulator(pe);
        procs.push(Proc::spawn("channel-emulator", &sibling("channel-emulator")?, &args, dir.join("emulator.log"))?);
    }
    let peers = |v: Vec<u16>| if direct { v.into_iter().filter(|&p| p != pe).collect() } else { v };
    let slave = flags.side("slave", ps, peers(vec![pe]));
    procs.push(Proc::spawn("slave", &sibling("slave")?, &slave, dir.join("slave.log"))?);
    let master = flags.side("master", pm, peers(vec![ps, pe]));
    procs.push(Proc::spawn("master", &sibling("master")?, &master, dir.join("master.log"))?);
    for side in &opts.external {
        let port = if side == "master" { pm } else { ps };
        let a = flags.device(side, port, side == "slave" && scenario.ros2().is_some());
        let name = format!("{side}-device");
        procs.push(Proc::spawn(&name, &std::env::current_exe()?, &a, dir.join(format!("{name}.log")))?);
    }
    let endpoints = if opts.clients() {
        opts.routers.clone()
    } else if direct {
        vec![endpoint(ps), endpoint(pm)]
    } else {
        vec![endpoint(pe), endpoint(ps), endpoint(pm)]
    };
    Ok(Launched { procs, run, endpoints })
}

/// The run's key in its folder, with [`Options::auth`].
pub const AUTH_KEY: &str = "auth.key";

/// The TCP endpoint of `port` on this host.
fn endpoint(port: u16) -> String {
    format!("tcp/127.0.0.1:{port}")
}

/// What the command lines of one run's processes share: the scenario file, the run's
/// name, its length and step, the scheme, the output folder and the options.
struct Flags<'a> {
    scenario: String,
    run: String,
    duration: String,
    step: String,
    scheme: Scheme,
    dir: &'a Path,
    opts: &'a Options,
}

impl Flags<'_> {
    /// The clock faults scheduled for `role`: its clock offsets and wall-clock steps.
    fn faults(&self, role: &str) -> Vec<String> {
        let opts = self.opts;
        let mut a: Vec<String> = opts
            .clock_offsets
            .iter()
            .filter(|(r, _)| r == role)
            .flat_map(|(_, s)| ["--clock-offset".into(), s.to_string()])
            .collect();
        a.extend(opts.wall_steps.iter().filter(|(r, _)| r == role).map(|(_, w)| format!("--wall-step={w}")));
        a
    }

    /// The flags of every process: `--rt` when the options ask for real-time mode, and
    /// the run's `--auth-key`.
    fn every_process(&self) -> Vec<String> {
        let mut a = if self.opts.rt { vec!["--rt".into()] } else { vec![] };
        if self.opts.auth {
            a.extend(["--auth-key".into(), self.dir.join(AUTH_KEY).display().to_string()]);
        }
        a
    }

    /// The arguments of side `role`, listening on `listen` and connecting to `connect`.
    fn side(&self, role: &str, listen: u16, connect: Vec<u16>) -> Vec<String> {
        let opts = self.opts;
        let mut a = vec![
            self.scenario.clone(),
            "--scheme".into(),
            self.scheme.name().into(),
            "--duration".into(),
            self.duration.clone(),
        ];
        a.extend(["--step".into(), self.step.clone()]);
        a.extend(["--run".into(), self.run.clone(), "--out".into(), self.dir.join(role).display().to_string()]);
        a.extend(self.network(Some(listen), connect));
        if opts.direct {
            a.push("--direct".into());
        }
        if opts.trace_every > 1 {
            a.extend(["--trace-every".into(), opts.trace_every.to_string()]);
        }
        a.extend(["--trace".into(), opts.side_trace.name().into()]);
        a.extend(opts.record.flags());
        a.extend(self.faults(role));
        a.extend(self.every_process());
        a
    }

    /// The arguments of the channel emulator, listening on `listen`, with the
    /// blackouts of the options.
    fn emulator(&self, listen: u16) -> Vec<String> {
        let opts = self.opts;
        let mut args = vec![self.scenario.clone(), "--run".into(), self.run.clone(), "--out".into()];
        args.push(self.dir.join("emulator").display().to_string());
        args.extend(self.network(Some(listen), vec![]));
        for w in &opts.blackout_m2s {
            args.extend(["--blackout-m2s".into(), w.clone()]);
        }
        for w in &opts.blackout_s2m {
            args.extend(["--blackout-s2m".into(), w.clone()]);
        }
        // It waits for its master however long the sides take to come up.
        args.extend(["--handshake-timeout".into(), "60".into()]);
        args.extend(self.faults("emulator"));
        args.extend(self.every_process());
        args
    }

    /// The arguments of `teleop device` for `side`'s plant, connecting to the side on
    /// `port` (a ROS 2 robot with `ros2`).
    fn device(&self, side: &str, port: u16, ros2: bool) -> Vec<String> {
        let mut a = vec![
            "device".into(),
            self.scenario.clone(),
            "--role".into(),
            side.into(),
            "--run".into(),
            self.run.clone(),
        ];
        if ros2 {
            a.push("--ros2".into());
        }
        a.extend(["--duration".into(), self.duration.clone(), "--step".into(), self.step.clone()]);
        a.extend(self.network(None, vec![port]));
        a
    }

    /// A process's Zenoh flags: listening on `listen` and connecting to the processes on
    /// `connect`, then to the routers; as a client, only the routers.
    fn network(&self, listen: Option<u16>, connect: Vec<u16>) -> Vec<String> {
        let opts = self.opts;
        let mut a = Vec::new();
        if let Some(mode) = opts.mode {
            a.extend(["--mode".into(), mode.name().into()]);
        }
        if !opts.clients() {
            a.extend(listen.into_iter().flat_map(|p| ["--listen".into(), endpoint(p)]));
            a.extend(connect.into_iter().flat_map(|p| ["--connect".into(), endpoint(p)]));
        }
        a.extend(opts.routers.iter().flat_map(|r| ["--connect".into(), r.clone()]));
        a
    }
}

/// How each process of a run ended: `(name, status or None if it had to be killed,
/// when, on this process's clock)`.
pub(crate) type Endings = Vec<(String, Option<String>, i64)>;

/// Parses a process's role for a clock fault: `master`, `slave` or `emulator`.
fn parse_role(role: &str) -> Result<String, String> {
    if !["master", "slave", "emulator"].contains(&role) {
        return Err(format!("unknown role `{role}`: master, slave or emulator"));
    }
    Ok(role.to_string())
}

/// Parses `ROLE=SECONDS@RUN_TIME`, a wall-clock step of one process.
pub(crate) fn parse_wall_step(text: &str) -> Result<(String, String), String> {
    let (role, step) = text.split_once('=').ok_or("expected ROLE=SECONDS@RUN_TIME, e.g. slave=-2@3")?;
    runtime::clock::WallStep::parse(step).map_err(|e| e.to_string())?;
    Ok((parse_role(role)?, step.to_string()))
}

/// Parses `ROLE=SECONDS`, a finite clock offset of one process.
pub(crate) fn parse_clock_offset(text: &str) -> Result<(String, f64), String> {
    let (role, seconds) = text.split_once('=').ok_or("expected ROLE=SECONDS, e.g. slave=0.25")?;
    let role = parse_role(role)?;
    let seconds: f64 = seconds.parse().map_err(|_| format!("`{seconds}` is not a number of seconds"))?;
    if !seconds.is_finite() {
        return Err(format!("`{seconds}` is not a number of seconds"));
    }
    Ok((role, seconds))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn free_ports_are_outside_the_ephemeral_range_distinct_and_bindable() {
        let (low, high) = outside_ephemeral();
        let ports: Vec<u16> = (0..50).map(|_| free_port().unwrap()).collect();
        let mut distinct = ports.clone();
        distinct.sort();
        distinct.dedup();
        assert_eq!(distinct.len(), ports.len(), "{ports:?}");
        for p in ports {
            assert!((low..=high).contains(&p), "{p} outside {low}..={high}");
            std::net::TcpListener::bind(("127.0.0.1", p)).unwrap();
        }
        // A port that does not bind is passed over; none binding is an error.
        let taken = free_port().unwrap();
        assert_ne!(free_port_where(|p| p != taken).unwrap(), taken);
        assert!(free_port_where(|_| false).unwrap_err().to_string().contains("no free port"));
    }
}
