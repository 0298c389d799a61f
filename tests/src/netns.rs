//! Network namespaces for the tests that put processes on separate "hosts": namespaces
//! and veth pairs made with iproute2, deleted by a `Drop` guard (also on panic). The
//! addresses exist only inside the namespaces: nothing reaches the host's own network.
//! Without the rights for `ip netns` (not root, no iproute2, a container without the
//! capability) a test prints "skipped: ..." and passes, except under CI (`CI=true`).

use std::io::Read;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

/// `ip args`, at most 10 s; `Err` carries why it could not run or its stderr.
pub fn ip(args: &[&str]) -> Result<String, String> {
    let mut child = Command::new("ip")
        .args(args)
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .map_err(|e| format!("cannot run `ip` ({e}); install iproute2"))?;
    let t0 = Instant::now();
    let status = loop {
        if let Some(s) = child.try_wait().map_err(|e| e.to_string())? {
            break s;
        }
        if t0.elapsed() > Duration::from_secs(10) {
            let _ = child.kill();
            let _ = child.wait();
            return Err(format!("`ip {}` did not finish within 10 s", args.join(" ")));
        }
        std::thread::sleep(Duration::from_millis(10));
    };
    let (mut out, mut err) = (String::new(), String::new());
    let _ = child.stdout.take().map(|mut o| o.read_to_string(&mut out));
    let _ = child.stderr.take().map(|mut e| e.read_to_string(&mut err));
    if status.success() {
        Ok(out)
    } else {
        Err(format!("`ip {}` failed ({status}): {}", args.join(" "), err.trim()))
    }
}

pub fn must(r: Result<String, String>) -> String {
    r.unwrap_or_else(|e| panic!("{e}"))
}

/// Namespaces and veth pairs a test made; deleted on drop, veths first.
#[derive(Debug, Default)]
pub struct Netns {
    /// Namespaces this test added, in order.
    pub namespaces: Vec<String>,
    /// (namespace, device) of each veth pair this test added; deleting one end deletes both.
    pub veths: Vec<(String, String)>,
}

impl Netns {
    /// Adds namespace `ns` with its loopback up; `Err(reason)` when this machine does not
    /// allow it. A namespace of that name left over from an earlier run fails the test.
    pub fn add(&mut self, ns: &str) -> Result<(), String> {
        match ip(&["netns", "add", ns]) {
            Ok(_) => self.namespaces.push(ns.to_string()),
            Err(e) if e.contains("File exists") => panic!("namespace {ns} exists already (left over?): {e}"),
            Err(e) => return Err(format!("cannot create a network namespace: {e}")),
        }
        must(ip(&["-n", ns, "link", "set", "lo", "up"]));
        Ok(())
    }

    /// A veth pair `dev` in `ns` and `peer` in `other`, created inside `ns` (no device
    /// ever appears in the host's namespace), each end given its address (CIDR) and up.
    pub fn veth(
        &mut self,
        (ns, dev, addr): (&str, &str, &str),
        (other, peer, peer_addr): (&str, &str, &str),
    ) -> Result<(), String> {
        ip(&["-n", ns, "link", "add", dev, "type", "veth", "peer", "name", peer, "netns", other])
            .map_err(|e| format!("cannot create a veth pair: {e}"))?;
        self.veths.push((ns.to_string(), dev.to_string()));
        for (n, d, a) in [(ns, dev, addr), (other, peer, peer_addr)] {
            must(ip(&["-n", n, "addr", "add", a, "dev", d]));
            must(ip(&["-n", n, "link", "set", d, "up"]));
        }
        Ok(())
    }

    /// Packets device `dev` of namespace `ns` has sent.
    pub fn tx_packets(ns: &str, dev: &str) -> u64 {
        let text = must(ip(&["-n", ns, "-j", "-s", "link", "show", "dev", dev]));
        let v: serde_json::Value = serde_json::from_str(&text).expect("ip -j output");
        v[0]["stats64"]["tx"]["packets"].as_u64().unwrap_or_else(|| panic!("no tx packets for {dev}: {v}"))
    }

    /// Deletes everything and checks that the namespaces are gone.
    pub fn clean_up(mut self) {
        let names = std::mem::take(&mut self.namespaces);
        self.namespaces = names.clone();
        drop(self);
        let left = leftovers(&names);
        assert!(left.is_empty(), "namespaces left after cleanup: {left:?}");
    }
}

/// Those of `names` that `ip netns list` still lists.
pub fn leftovers(names: &[String]) -> Vec<String> {
    let list = must(ip(&["netns", "list"]));
    let listed: Vec<&str> = list.lines().filter_map(|l| l.split_whitespace().next()).collect();
    names.iter().filter(|n| listed.contains(&n.as_str())).cloned().collect()
}

impl Drop for Netns {
    fn drop(&mut self) {
        for (ns, dev) in self.veths.drain(..).rev() {
            if let Err(e) = ip(&["-n", &ns, "link", "del", &dev]) {
                eprintln!("cleanup: {e}");
            }
        }
        for ns in self.namespaces.drain(..).rev() {
            if let Err(e) = ip(&["netns", "del", &ns]) {
                eprintln!("cleanup: {e}");
            }
        }
    }
}

/// `make()`, or `None` after printing why the test is skipped (a failure under CI).
pub fn or_skip<T>(what: &str, make: impl FnOnce() -> Result<T, String>) -> Option<T> {
    match make() {
        Ok(h) => Some(h),
        Err(reason) => {
            assert!(std::env::var("CI").as_deref() != Ok("true"), "CI=true but the {what} cannot run: {reason}");
            eprintln!("skipped: {reason}");
            None
        }
    }
}
