//! The real Zenoh router, `zenohd`, for the tests that run through routers. `.ci/run`
//! installs it (the crate `zenohd` at the workspace's Zenoh version) into its tools
//! folder and puts that on `PATH`; `ZENOHD` names another binary. Without it a test
//! prints "skipped: ..." and passes, except under CI (`CI=true`), where a skip fails.

use crate::{spawn, Proc};
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

/// The `zenohd` binary: `$ZENOHD`, else the first on `PATH`; `None` (after printing why
/// the test is skipped) when there is none, a failure under CI.
pub fn zenohd() -> Option<PathBuf> {
    let found = std::env::var_os("ZENOHD").map(PathBuf::from).or_else(|| teleop::launch::on_path("zenohd"));
    if found.is_none() {
        let reason = "no zenohd on PATH (cargo install --locked zenohd --version 1.10.2, or set ZENOHD)";
        assert!(std::env::var("CI").as_deref() != Ok("true"), "CI=true but the router tests cannot run: {reason}");
        eprintln!("skipped: {reason}");
    }
    found
}

/// The router's log filter: warnings, and the line that says where it can be reached.
const LOG: &str = "warn,zenoh::net::runtime::orchestrator=info";

/// A running `zenohd`, stopped by its `Drop` guard (the [`Proc`]'s).
#[derive(Debug)]
pub struct Router {
    pub proc: Proc,
    /// What it was started with, to start it again after [`Router::kill`].
    exe: PathBuf,
    args: Vec<String>,
    logs: PathBuf,
    name: String,
    /// How many times it was started: the log of start k > 1 is `<name>-<k>.log`.
    starts: u32,
}

impl Router {
    /// Starts `zenohd` (with `prefix`, e.g. `ip netns exec NS`, in front) with its
    /// configuration file `config` (JSON5) written to `<logs>/<name>.json5`, and waits
    /// until it listens.
    pub fn start(name: &str, exe: &Path, prefix: &[String], config: &str, logs: &Path) -> Router {
        let file = logs.join(format!("{name}.json5"));
        std::fs::write(&file, config).expect("the router's configuration is written");
        // Its log at warnings, but for the line that says where it listens (unless the
        // prefix sets RUST_LOG after this).
        let mut args = vec!["env".into(), format!("RUST_LOG={LOG}")];
        args.extend(prefix.iter().cloned());
        args.push(exe.display().to_string());
        let exe = PathBuf::from(args.remove(0));
        args.extend(["--config".into(), file.display().to_string(), "--no-multicast-scouting".into()]);
        let proc = spawn(name, &exe, &args, logs);
        let mut router = Router { proc, exe, args, logs: logs.to_path_buf(), name: name.into(), starts: 1 };
        router.wait_ready();
        router
    }

    /// A router listening on `listen` (and connecting to `connect`), nothing else set.
    pub fn plain(name: &str, exe: &Path, prefix: &[String], listen: &str, connect: &[String], logs: &Path) -> Router {
        let connect = serde_json::to_string(connect).expect("strings serialise");
        let config = format!(
            "{{ mode: \"router\", listen: {{ endpoints: [\"{listen}\"] }}, connect: {{ endpoints: {connect} }},\n  \
             scouting: {{ multicast: {{ enabled: false }} }}, plugins_loading: {{ enabled: false }} }}\n"
        );
        Router::start(name, exe, prefix, &config, logs)
    }

    /// Waits (at most 20 s) until the log says where the router can be reached.
    fn wait_ready(&mut self) {
        let t0 = Instant::now();
        loop {
            let log = self.proc.log_text();
            if log.contains("Zenoh can be reached at") {
                return;
            }
            assert!(!self.proc.poll(), "{} exited before it listened:\n{log}", self.name);
            assert!(t0.elapsed() < Duration::from_secs(20), "{} did not listen within 20 s:\n{log}", self.name);
            std::thread::sleep(Duration::from_millis(20));
        }
    }

    /// Kills the router at once (SIGKILL: no goodbye to its clients) and waits for it.
    pub fn kill(&mut self) {
        let _ = self.proc.child.kill();
        let _ = self.proc.child.wait();
        self.proc.poll();
    }

    /// Starts it again with the same configuration, its log `<name>-<k>.log`.
    pub fn restart(&mut self) {
        self.starts += 1;
        let name = format!("{}-{}", self.name, self.starts);
        self.proc = spawn(&name, &self.exe, &self.args, &self.logs);
        self.wait_ready();
    }
}

/// One socket a process holds, from `/proc/<pid>/net/{tcp,tcp6,udp,udp6}`.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Socket {
    /// `tcp`, `tcp6`, `udp` or `udp6`.
    pub proto: &'static str,
    pub local_port: u16,
    pub remote_port: u16,
    /// The kernel's state: 0A is a listening TCP socket, 01 an established one.
    pub state: String,
}

impl Socket {
    /// A TCP socket that accepts connections, or any bound UDP socket (QUIC listens on one).
    pub fn listens(&self) -> bool {
        (self.proto.starts_with("tcp") && self.state == "0A") || self.proto.starts_with("udp")
    }
}

/// The TCP and UDP sockets process `pid` holds (its descriptors matched against its
/// network namespace's socket tables).
pub fn sockets(pid: u32) -> Vec<Socket> {
    let inodes: Vec<String> = std::fs::read_dir(format!("/proc/{pid}/fd"))
        .map(|d| d.flatten().filter_map(|e| std::fs::read_link(e.path()).ok()).collect::<Vec<_>>())
        .unwrap_or_default()
        .into_iter()
        .filter_map(|l| l.to_str()?.strip_prefix("socket:[")?.strip_suffix(']').map(String::from))
        .collect();
    let port = |addr: &str| addr.rsplit(':').next().and_then(|p| u16::from_str_radix(p, 16).ok()).unwrap_or(0);
    let mut found = Vec::new();
    for proto in ["tcp", "tcp6", "udp", "udp6"] {
        let table = std::fs::read_to_string(format!("/proc/{pid}/net/{proto}")).unwrap_or_default();
        for line in table.lines().skip(1) {
            let f: Vec<&str> = line.split_whitespace().collect();
            if f.len() > 9 && inodes.iter().any(|i| i == f[9]) {
                found.push(Socket { proto, local_port: port(f[1]), remote_port: port(f[2]), state: f[3].to_string() });
            }
        }
    }
    found
}

/// The processes whose parent is `parent`, as `(pid, name)`.
pub fn children(parent: u32) -> Vec<(u32, String)> {
    let mut found = Vec::new();
    for entry in std::fs::read_dir("/proc").into_iter().flatten().flatten() {
        let Some(pid) = entry.file_name().to_str().and_then(|n| n.parse::<u32>().ok()) else { continue };
        let Ok(stat) = std::fs::read_to_string(format!("/proc/{pid}/stat")) else { continue };
        // pid (comm) state ppid ...: comm may hold spaces, so split after its ')'.
        let (Some(open), Some(close)) = (stat.find('('), stat.rfind(')')) else { continue };
        let ppid = stat[close + 1..].split_whitespace().nth(1).and_then(|p| p.parse::<u32>().ok());
        if ppid == Some(parent) {
            found.push((pid, stat[open + 1..close].to_string()));
        }
    }
    found
}
