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
    let found = std::env::var_os("ZENOHD").map(PathBuf::from).or_else(|| {
        let path = std::env::var_os("PATH")?;
        std::env::split_paths(&path).map(|d| d.join("zenohd")).find(|p| p.is_file())
    });
    if found.is_none() {
        let reason = "no zenohd on PATH (cargo install --locked zenohd --version 1.10.2, or set ZENOHD)";
        assert!(std::env::var("CI").as_deref() != Ok("true"), "CI=true but the router tests cannot run: {reason}");
        eprintln!("skipped: {reason}");
    }
    found
}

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
        let (exe, args) = match prefix.split_first() {
            Some((first, rest)) => {
                let mut a = rest.to_vec();
                a.push(exe.display().to_string());
                (PathBuf::from(first), a)
            }
            None => (exe.to_path_buf(), vec![]),
        };
        let mut args = args;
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
