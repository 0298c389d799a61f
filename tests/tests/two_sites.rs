//! Takes about 10 s: 3 s of 1 kHz control plus the handshake and two routers' start.
//!
//! Two sites, each behind its own real Zenoh router (`zenohd`), the routers joined by one
//! link: the layout of an operator's station and a robot's site (docs/src/guide/deployments.md).
//! Two network namespaces, `tls-{a,b}-<pid>`, joined by one veth pair:
//!
//! ```text
//!   site A ns: router A, master, emulator         site B ns: router B, slave
//!   clients -> tcp/127.0.0.1:7447 (router A)      client -> tcp/127.0.0.1:7447 (router B)
//!   router A listens wa 10.201.0.1:7448 <-veth-> wb 10.201.0.2, router B connects to it
//! ```
//!
//! Every process is a client of its own site's router on that namespace's loopback, so
//! the only connection between the sites is router B's to router A: checked during the
//! run with `ss` in both namespaces (every TCP connection that touches a 10.201.0.x
//! address belongs to a `zenohd`, and there is exactly one), and the samples did cross
//! (the veth counters). The run must track its simulation within the usual fidelity
//! bounds and replay exactly; the delay each side measures (from the stamps) includes
//! both routers' hops. Skips without the rights for `ip netns` or without `zenohd`
//! (`tests::netns`, `tests::router`), failing instead under CI.

use common::output::{Record, SideRow};
use std::path::Path;
use std::time::{Duration, Instant};
use tests::netns::{ip, must, or_skip, Netns};
use tests::router::{zenohd, Router};
use tests::*;

const SITE_A_IP: &str = "10.201.0.1";
const SITE_B_IP: &str = "10.201.0.2";
const DURATION_S: f64 = 3.0;
const LOCAL: &str = "tcp/127.0.0.1:7447";

fn s(v: &str) -> String {
    v.to_string()
}

/// The two namespaces and the veth pair between them.
fn sites() -> Result<(Netns, String, String), String> {
    let pid = std::process::id();
    let (a, b) = (format!("tls-a-{pid}"), format!("tls-b-{pid}"));
    let mut net = Netns::default();
    net.add(&a)?;
    net.add(&b)?;
    net.veth((&a, "wa", &format!("{SITE_A_IP}/30")), (&b, "wb", &format!("{SITE_B_IP}/30")))?;
    Ok((net, a, b))
}

fn in_ns(ns: &str) -> Vec<String> {
    vec![s("ip"), s("netns"), s("exec"), s(ns)]
}

/// Established TCP connections in `ns` that touch the sites' link, as `ss` prints them
/// (local, peer, process).
fn wan_connections(ns: &str) -> Vec<String> {
    let text = must(ip(&["netns", "exec", ns, "ss", "-tnpH", "state", "established"]));
    text.lines()
        .filter(|l| l.contains("10.201.0."))
        .map(|l| l.split_whitespace().collect::<Vec<_>>().join(" "))
        .collect()
}

/// A side's error against the simulation's target, over every step: (rms, max).
fn errors(rows: &[SideRow], target: impl Fn(usize) -> f64) -> (f64, f64) {
    let e: Vec<f64> = rows.iter().enumerate().map(|(k, r)| r.x - target(k)).collect();
    let rms = (e.iter().map(|v| v * v).sum::<f64>() / e.len() as f64).sqrt();
    (rms, e.iter().fold(0.0_f64, |m, v| m.max(v.abs())))
}

fn trace(dir: &Path) -> Vec<SideRow> {
    let text = std::fs::read_to_string(dir.join("trace.csv")).unwrap_or_default();
    SideRow::read(&text).unwrap_or_else(|e| panic!("{}: {e}", dir.display()))
}

#[test]
fn two_sites_two_routers_only_the_routers_cross() {
    let _one = exclusive();
    let Some(exe) = zenohd() else { return };
    let Some((net, a, b)) = or_skip("two-site test", sites) else { return };
    let dir = tempfile::tempdir().unwrap();
    let logs = dir.path();
    let wan = format!("tcp/{SITE_A_IP}:7448");
    let config = |listen: &[String], connect: &[String]| {
        let list = |v: &[String]| serde_json::to_string(v).unwrap();
        format!(
            "{{ mode: \"router\", listen: {{ endpoints: {} }}, connect: {{ endpoints: {} }},\n  \
             scouting: {{ multicast: {{ enabled: false }}, gossip: {{ enabled: false }} }} }}\n",
            list(listen),
            list(connect)
        )
    };
    let router_a = Router::start("router-a", &exe, &in_ns(&a), &config(&[s(LOCAL), wan.clone()], &[]), logs);
    let router_b = Router::start("router-b", &exe, &in_ns(&b), &config(&[s(LOCAL)], &[wan]), logs);
    let (tx_a0, tx_b0) = (Netns::tx_packets(&a, "wa"), Netns::tx_packets(&b, "wb"));
    let file = scenario("paper-nominal.toml");
    let side = |ns: &str, role: &str| -> Proc {
        let exe = bin(if role == "emulator" { "channel-emulator" } else { role });
        let mut args = in_ns(ns);
        args.extend([exe.display().to_string(), file.display().to_string(), s("--run"), s("two-sites")]);
        args.extend([s("--out"), logs.join(role).display().to_string(), s("--handshake-timeout"), s("20")]);
        if role != "emulator" {
            args.extend([s("--duration"), DURATION_S.to_string()]);
        }
        args.extend([s("--mode"), s("client"), s("--connect"), s(LOCAL)]);
        let prog = args.remove(0);
        spawn(role, Path::new(&prog), &args, logs)
    };
    let t0 = Instant::now();
    let mut procs = [side(&a, "emulator"), side(&b, "slave"), side(&a, "master")];
    let started = || ["master", "slave"].iter().all(|r| logs.join(r).join("trace.csv").exists());
    wait_until(started, Duration::from_secs(40), "both sides to start recording");
    std::thread::sleep(Duration::from_millis(500));
    let (cross_a, cross_b) = (wan_connections(&a), wan_connections(&b));
    eprintln!("site A's connections over the link: {cross_a:?}\nsite B's: {cross_b:?}");
    for (site, conns) in [("A", &cross_a), ("B", &cross_b)] {
        assert_eq!(conns.len(), 1, "site {site}: one connection between the sites: {conns:?}");
        assert!(conns.iter().all(|c| c.contains("\"zenohd\"")), "site {site}: only routers cross: {conns:?}");
    }
    for p in procs.iter_mut() {
        let status = p.wait_for(Duration::from_secs(60)).unwrap_or_else(|| panic!("{} kept running", p.name));
        assert!(status.success(), "{} exited with {status}:\n{}", p.name, p.log_text());
    }
    eprintln!("all three exited 0 after {:.1} s", t0.elapsed().as_secs_f64());
    let (tx_a, tx_b) = (Netns::tx_packets(&a, "wa") - tx_a0, Netns::tx_packets(&b, "wb") - tx_b0);
    eprintln!("over the link: {tx_a} packets from site A, {tx_b} from site B");
    assert!(tx_a >= 1000 && tx_b >= 1000, "the samples did not cross: {tx_a} / {tx_b} packets");

    // Fidelity against the simulation of the same scenario and length, as `teleop run`
    // computes it: each side's error to the simulated target, over the simulation's.
    let mut scen = common::scenario::Scenario::load(&file).unwrap();
    scen.duration_s = DURATION_S;
    let sim = common::sim::simulate(&scen, &[common::scheme::Scheme::PROPOSED]);
    let rows = sim.runs[0].rows();
    let (mr, sr) = (trace(&logs.join("master")), trace(&logs.join("slave")));
    assert_eq!((mr.len(), sr.len()), (rows.len(), rows.len()), "one row per step");
    let (net_m, net_s) = (errors(&mr, |k| rows[k].target.xm), errors(&sr, |k| rows[k].target.xs));
    let (sim_m, sim_s) = (errors(&mr, |k| mr[k].x - rows[k].exm()), errors(&sr, |k| sr[k].x - rows[k].exs()));
    let ratios = [net_m.0 / sim_m.0, net_m.1 / sim_m.1, net_s.0 / sim_s.0, net_s.1 / sim_s.1];
    eprintln!("networked/simulated rms exm, max exm, rms exs, max exs: {ratios:?}");
    assert!(ratios.iter().all(|r| (0.9..=1.1).contains(r)), "fidelity: {ratios:?}");
    for role in ["master", "slave"] {
        let meta = read_meta(&logs.join(role).join("meta.json"));
        assert!(meta.completed && meta.dropped_other_run == 0, "{meta:?}");
        tests::replays_identically(&logs.join(role), logs);
    }
    drop(procs);
    drop((router_a, router_b));
    net.clean_up();
}
