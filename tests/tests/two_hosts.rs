//! Takes about 10 s: each of the two tests runs the real master and slave (and channel
//! emulator) in real time, 3 s of 1 kHz control plus the 1 s start lead and the handshake.
//!
//! Master and slave on two "hosts": Linux network namespaces joined by veth pairs.
//!
//! Three namespaces, `tlp-{m,s,e}-<pid>-<tag>`, one per process, in a line:
//!
//! ```text
//!   master ns                 emulator ns                  slave ns
//!   me 10.200.1.2/24 <-veth-> em 10.200.1.1/24
//!                             es 10.200.2.1/24 <-veth-> se 10.200.2.2/24
//! ```
//!
//! The emulator namespace forwards IPv4 (`ip_forward` = 1 there only) and master and
//! slave each have a route to the other's subnet through it, so master-slave traffic
//! crosses two veth links and a router, even `--direct` with no emulator process. The
//! veth pairs are created inside the namespaces and the 10.200.x.y addresses exist only
//! there: nothing reaches the host's own network (`tests::netns`: deleted on drop, a
//! skip with a reason without the rights, a failure under CI).

use common::output::{Record, SideRow};
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};
use tests::netns::{ip, must, or_skip, Netns};
use tests::*;

const MASTER_IP: &str = "10.200.1.2";
const EMULATOR_IP_M: &str = "10.200.1.1";
const EMULATOR_IP_S: &str = "10.200.2.1";
const SLAVE_IP: &str = "10.200.2.2";
/// Every process in its own namespace, so all can use Zenoh's usual port.
const PORT: u16 = 7447;
const DURATION_S: f64 = 3.0;
/// The limit for every process to exit, from the start of the first.
const RUN_LIMIT: Duration = Duration::from_secs(60);

/// The injected delay of paper-nominal.toml, both directions, for a sample stamped t
/// (0.4 + 0.2 sin read at the arrival time).
fn nominal_delay(stamp_s: f64) -> f64 {
    nominal_injected_delay_s(stamp_s)
}

/// The three namespaces and two veth pairs; deleted on drop (their [`Netns`]).
#[derive(Debug)]
struct Hosts {
    master: String,
    slave: String,
    emulator: String,
    net: Netns,
}

impl Hosts {
    /// Creates the layout, or `Err(reason)` when this machine does not allow it.
    fn create(tag: &str) -> Result<Hosts, String> {
        let pid = std::process::id();
        let name = |role: &str| format!("tlp-{role}-{pid}-{tag}");
        let mut h = Hosts { master: name("m"), slave: name("s"), emulator: name("e"), net: Netns::default() };
        for ns in [h.master.clone(), h.slave.clone(), h.emulator.clone()] {
            h.net.add(&ns)?;
        }
        let (e, m, sl) = (h.emulator.clone(), h.master.clone(), h.slave.clone());
        let cidr = |a: &str| format!("{a}/24");
        h.net.veth((&e, "em", &cidr(EMULATOR_IP_M)), (&m, "me", &cidr(MASTER_IP)))?;
        h.net.veth((&e, "es", &cidr(EMULATOR_IP_S)), (&sl, "se", &cidr(SLAVE_IP)))?;
        // Routing: only the emulator namespace forwards; /proc/sys/net is per namespace.
        must(ip(&["netns", "exec", &h.emulator, "sh", "-c", "echo 1 > /proc/sys/net/ipv4/ip_forward"]));
        let forward = must(ip(&["netns", "exec", &h.emulator, "cat", "/proc/sys/net/ipv4/ip_forward"]));
        assert_eq!(forward.trim(), "1", "ip_forward in {}", h.emulator);
        must(ip(&["-n", &h.master, "route", "add", "10.200.2.0/24", "via", EMULATOR_IP_M]));
        must(ip(&["-n", &h.slave, "route", "add", "10.200.1.0/24", "via", EMULATOR_IP_S]));
        Ok(h)
    }

    /// Packets a device of the emulator namespace has sent.
    fn tx_packets(&self, dev: &str) -> u64 {
        Netns::tx_packets(&self.emulator, dev)
    }
}

/// Drops `hosts` and checks that its namespaces are gone.
fn clean_up(hosts: Hosts) {
    hosts.net.clean_up();
}

/// `Hosts::create`, or `None` after printing why the test is skipped.
fn hosts_or_skip(tag: &str) -> Option<Hosts> {
    or_skip("two-host test", || Hosts::create(tag))
}

fn s(v: &str) -> String {
    v.to_string()
}

fn tcp(addr: &str) -> String {
    format!("tcp/{addr}:{PORT}")
}

/// `ip netns exec <ns> <bin> <scenario> <args>`, logged to `<logs>/<name>.log`.
fn spawn_in(ns: &str, name: &str, exe: &str, args: &[String], logs: &Path) -> Proc {
    let mut full = vec![s("netns"), s("exec"), s(ns), bin(exe).display().to_string()];
    full.push(scenario("paper-nominal.toml").display().to_string());
    full.extend(args.iter().cloned());
    spawn(name, Path::new("ip"), &full, logs)
}

fn wait_for_log(p: &Proc, text: &str) {
    wait_until(|| p.log_text().contains(text), Duration::from_secs(20), &format!("`{text}` in the {} log", p.name));
}

/// Waits for `p` to exit 0 before `deadline`.
fn expect_success(p: &mut Proc, deadline: Instant) {
    let left = deadline.saturating_duration_since(Instant::now());
    match p.wait_for(left) {
        Some(st) => assert!(st.success(), "{} exited with {st}:\n{}", p.name, p.log_text()),
        None => panic!("{} still running {} s after the start:\n{}", p.name, RUN_LIMIT.as_secs(), p.log_text()),
    }
}

/// One side's results.
#[derive(Debug)]
struct Side {
    meta: Meta,
    /// (t_s, measured_delay_s) of every step.
    delays: Vec<(f64, f64)>,
}

fn read_side(dir: &Path) -> Side {
    let meta = read_meta(&dir.join("meta.json"));
    let path = dir.join("trace.csv");
    let text = std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("cannot read {}: {e}", path.display()));
    let rows = SideRow::read(&text).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    Side { meta, delays: rows.iter().map(|r| (r.t_s, r.measured_delay_s)).collect() }
}

/// How many of a sender's `steps` samples (one per ms from stamp 0) arrive no later
/// than its last step, under `delay(stamp)`.
fn due(steps: u64, delay: impl Fn(f64) -> f64) -> u64 {
    let end = (steps - 1) as f64 * 1e-3;
    (0..steps).filter(|k| *k as f64 * 1e-3 + delay(*k as f64 * 1e-3) <= end).count() as u64
}

fn check_completed_and_received(m: &Side, sl: &Side, delay: impl Fn(f64) -> f64 + Copy) {
    for (name, side, other) in [("master", m, sl), ("slave", sl, m)] {
        assert!(side.meta.completed, "{name} meta.json: {:#?}", side.meta);
        assert_eq!(side.meta.steps_run, side.meta.steps_planned, "{name} meta.json: {:#?}", side.meta);
        let sent = other.meta.steps_run as u64;
        let could = due(sent, delay);
        let got = side.meta.received;
        assert!(
            got as f64 >= 0.9 * could as f64,
            "{name} received {got} samples, fewer than 90 % of the {could} (of {sent}) that were due before the end"
        );
        eprintln!("{name}: received {got} of the other's {sent} samples ({could} due before the end)");
    }
}

/// Sorted |measured - expected| for steps at t >= 1 s, where the expected delay is the
/// profile at the freshest sample's stamp, t - measured.
fn delay_errors(name: &str, side: &Side, expected: impl Fn(f64) -> f64) -> Vec<f64> {
    let late: Vec<&(f64, f64)> = side.delays.iter().filter(|(t, _)| *t >= 1.0).collect();
    let mut errs: Vec<f64> =
        late.iter().filter(|(_, m)| m.is_finite()).map(|(t, m)| (m - expected(t - m)).abs()).collect();
    assert!(
        errs.len() as f64 >= 0.9 * late.len() as f64,
        "{name}: only {} of {} steps after 1 s had a measured delay",
        errs.len(),
        late.len()
    );
    errs.sort_by(f64::total_cmp);
    errs
}

fn quantiles(sorted: &[f64]) -> String {
    let ms = |q: f64| percentile(sorted, q) * 1e3;
    format!("p50 {:.2} ms, p90 {:.2} ms, p99 {:.2} ms, max {:.2} ms", ms(0.5), ms(0.9), ms(0.99), ms(1.0))
}

#[test]
fn master_and_slave_in_two_namespaces_through_the_emulator() {
    let _one = exclusive();
    let Some(hosts) = hosts_or_skip("emu") else { return };
    let dir = tempfile::tempdir().unwrap();
    let (logs, out) = (dir.path(), |side: &str| -> PathBuf { dir.path().join(side) });
    let common = |side: &str| -> Vec<String> {
        vec![s("--run"), s("two-hosts"), s("--out"), out(side).display().to_string(), s("--handshake-timeout"), s("20")]
    };
    let t0 = Instant::now();
    let deadline = t0 + RUN_LIMIT;
    let mut emu_args = common("emulator");
    emu_args.extend([s("--listen"), tcp(EMULATOR_IP_M), s("--listen"), tcp(EMULATOR_IP_S)]);
    let mut emulator = spawn_in(&hosts.emulator, "emulator", "channel-emulator", &emu_args, logs);
    wait_for_log(&emulator, "channel emulator waiting");
    let mut slave_args = common("slave");
    slave_args.extend([s("--duration"), DURATION_S.to_string(), s("--listen"), tcp(SLAVE_IP)]);
    slave_args.extend([s("--connect"), tcp(EMULATOR_IP_S)]);
    let mut slave = spawn_in(&hosts.slave, "slave", "slave", &slave_args, logs);
    wait_for_log(&slave, "slave waiting for its peers");
    let mut master_args = common("master");
    master_args.extend([s("--duration"), DURATION_S.to_string(), s("--listen"), tcp(MASTER_IP)]);
    master_args.extend([s("--connect"), tcp(SLAVE_IP), s("--connect"), tcp(EMULATOR_IP_M)]);
    let mut master = spawn_in(&hosts.master, "master", "master", &master_args, logs);

    expect_success(&mut master, deadline);
    expect_success(&mut slave, deadline);
    expect_success(&mut emulator, deadline);
    eprintln!("all three exited 0 after {:.1} s", t0.elapsed().as_secs_f64());

    let (m, sl) = (read_side(&out("master")), read_side(&out("slave")));
    check_completed_and_received(&m, &sl, nominal_delay);
    let emu = read_emulator(&out("emulator").join("emulator.json"));
    for (dir, lane, sender) in [("m2s", &emu.m2s, &m), ("s2m", &emu.s2m, &sl)] {
        let (fwd, sent) = (lane.forwarded, sender.meta.steps_run as u64);
        assert!(fwd as f64 >= 0.9 * sent as f64, "emulator {dir} forwarded {fwd} of {sent}: {emu:#?}");
    }
    // The master measures the slave-to-master delay, the slave the master-to-slave one:
    // both follow the injected 0.4 + 0.2 sin(t), to a step and the emulator's release error.
    // p90, not the max: a scheduling stall on a busy machine (a 100 ms stall touches 5 % of
    // the 2 s checked) delays some samples for real.
    for (name, side) in [("master", &m), ("slave", &sl)] {
        let errs = delay_errors(name, side, nominal_delay);
        eprintln!("{name}: |measured - profile| over {} steps: {}", errs.len(), quantiles(&errs));
        let (p50, p90) = (percentile(&errs, 0.5), percentile(&errs, 0.9));
        assert!(p50 <= 0.003 && p90 <= 0.010, "{name}: measured delay off the profile: {}", quantiles(&errs));
    }
    drop((master, slave, emulator));
    clean_up(hosts);
}

#[test]
fn master_and_slave_in_two_namespaces_direct_through_a_router() {
    let _one = exclusive();
    let Some(hosts) = hosts_or_skip("direct") else { return };
    let dir = tempfile::tempdir().unwrap();
    let (logs, out) = (dir.path(), |side: &str| -> PathBuf { dir.path().join(side) });
    let common = |side: &str| -> Vec<String> {
        vec![
            s("--run"),
            s("two-hosts-direct"),
            s("--out"),
            out(side).display().to_string(),
            s("--handshake-timeout"),
            s("20"),
            s("--direct"),
            s("--duration"),
            DURATION_S.to_string(),
        ]
    };
    let (tx_em0, tx_es0) = (hosts.tx_packets("em"), hosts.tx_packets("es"));
    let t0 = Instant::now();
    let deadline = t0 + RUN_LIMIT;
    let mut slave_args = common("slave");
    slave_args.extend([s("--listen"), tcp(SLAVE_IP)]);
    let mut slave = spawn_in(&hosts.slave, "slave", "slave", &slave_args, logs);
    wait_for_log(&slave, "slave waiting for its peers");
    let mut master_args = common("master");
    master_args.extend([s("--listen"), tcp(MASTER_IP), s("--connect"), tcp(SLAVE_IP)]);
    let mut master = spawn_in(&hosts.master, "master", "master", &master_args, logs);
    expect_success(&mut master, deadline);
    expect_success(&mut slave, deadline);
    eprintln!("both exited 0 after {:.1} s", t0.elapsed().as_secs_f64());

    let (m, sl) = (read_side(&out("master")), read_side(&out("slave")));
    check_completed_and_received(&m, &sl, |_| 0.0);
    // No emulator process: the delay is the real one over two veth links and a router, a
    // millisecond or so, not the scenario's 0.2-0.6 s (bounds as loose as above for stalls).
    for (name, side) in [("master", &m), ("slave", &sl)] {
        let errs = delay_errors(name, side, |_| 0.0);
        eprintln!("{name}: measured delay: {}", quantiles(&errs));
        let (p50, p90) = (percentile(&errs, 0.5), percentile(&errs, 0.9));
        assert!(p50 <= 0.003 && p90 <= 0.010, "{name}: direct delay not small: {}", quantiles(&errs));
    }
    // And the samples did cross the emulator namespace's forwarding, both ways.
    let (tx_em, tx_es) = (hosts.tx_packets("em") - tx_em0, hosts.tx_packets("es") - tx_es0);
    eprintln!("forwarded by the router namespace: {tx_es} packets towards the slave, {tx_em} towards the master");
    assert!(tx_em >= 100 && tx_es >= 100, "the router namespace forwarded only {tx_em} / {tx_es} packets");
    drop((master, slave));
    clean_up(hosts);
}
