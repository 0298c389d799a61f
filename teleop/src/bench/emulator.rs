//! 4. The emulator's capacity: release error against offered sample rate (from a
//!    publisher that batches, standing for many senders, and at 50 000 samples/s also
//!    from an express one), and ten master/slave pairs at 1 kHz through one emulator
//!    ([`many_pairs`], which section 6 runs through a router).

use super::{stats, zenoh_config, BenchArgs, Report};
use crate::run::{free_port, sibling, Proc};
use crate::Failure;
use anyhow::anyhow;
use common::output::{Record, SideRow};
use runtime::report::{read_json, EmulatorSummary};
use std::path::Path;
use std::time::Duration;
use zenoh::Wait;

/// Waits for the load's next stamp `due_ns`. A period longer than the sleep's spin
/// window is kept exactly ([`runtime::clock::sleep_until`]); a shorter one would spin a
/// whole core, taking it from the emulator under test on a small machine, so the
/// generator then sleeps on the system's timer and sends whatever is due when it wakes
/// (a few samples at once, each a little late: its lateness counts in the release error).
fn pace(due_ns: i64, period_ns: i64) {
    if period_ns >= runtime::clock::SPIN_NS {
        runtime::clock::sleep_until(due_ns);
        return;
    }
    let left = due_ns - runtime::clock::now_unix_ns();
    if left > 0 {
        std::thread::sleep(Duration::from_nanos(left as u64));
    }
}

/// Offers `rate` samples per second for `seconds` to an emulator (zero delay) and
/// returns its report. The load comes from one publisher standing for many senders:
/// unless `express`, Zenoh packs into one message what queues while its transmit task is
/// busy (what the links of many senders would deliver together); `express` sends each
/// sample on its own, a system call each, as one real-time side does.
fn emulator_at_rate(
    scenario: &Path,
    rate: f64,
    seconds: f64,
    express: bool,
    dir: &Path,
) -> anyhow::Result<EmulatorSummary> {
    let run = format!("cap{}x{}{}", std::process::id(), rate as u64, if express { "x" } else { "" });
    let port = free_port()?;
    let endpoint = format!("tcp/127.0.0.1:{port}");
    let name = format!("emulator-{}{}", rate as u64, if express { "-express" } else { "" });
    let out = dir.join(&name);
    let args = vec![
        scenario.display().to_string(),
        "--run".into(),
        run.clone(),
        "--out".into(),
        out.display().to_string(),
        "--listen".into(),
        endpoint.clone(),
    ];
    let mut emulator =
        Proc::spawn("channel-emulator", &sibling("channel-emulator")?, &args, dir.join(format!("{name}.log")))?;
    let rt = tokio::runtime::Builder::new_multi_thread().worker_threads(1).enable_all().build()?;
    rt.block_on(offer_load(&run, endpoint, rate, seconds, express))?;
    emulator.wait(Duration::from_secs(30))?;
    read_json(&out.join("emulator.json"))
}

/// Plays the master of `run` to the emulator on `endpoint`: leads the handshake (no
/// slave), sends `rate` samples per second for `seconds` on the master's key from its
/// start, then says goodbye for both sides so that the emulator ends.
async fn offer_load(run: &str, endpoint: String, rate: f64, seconds: f64, express: bool) -> anyhow::Result<()> {
    let session = zenoh::open(zenoh_config(None, &[endpoint])?).await.map_err(|e| anyhow!("{e}"))?;
    let keys = runtime::keys::Keys::new(run)?;
    let id = runtime::side::run_id(run);
    let (period, count) = ((1e9 / rate) as i64, (seconds * rate) as u64);
    // The emulator forwards until this length's end (plus the delay bound).
    let lead = Lead::start(&session, &keys, id, (period, count as i64)).await?;
    let publisher = session
        .declare_publisher(keys.tx(runtime::keys::Direction::M2s))
        .priority(zenoh::qos::Priority::RealTime)
        .congestion_control(zenoh::qos::CongestionControl::Drop)
        .express(express)
        .await
        .map_err(|e| anyhow!("{e}"))?;
    runtime::clock::sleep_until(lead.start_ns);
    for seq in 0..count {
        let t = seq as i64 * period;
        pace(lead.start_ns + t, period);
        let s = common::Sample {
            run_id: id,
            seq,
            stamp_ns: t,
            delay_in_ns: -1,
            sync: Default::default(),
            joints: common::sample::PerJoint::from_buf([Default::default()]),
        };
        let _ = publisher.put(common::wire::encode(&common::wire::Message::Master(s))).wait();
    }
    for role in [common::wire::Role::Master, common::wire::Role::Slave] {
        let _ = lead.ctl.publisher.put(common::wire::encode(&common::wire::Message::Bye { run_id: id, role })).wait();
    }
    let _ = session.close().await;
    Ok(())
}

/// The load generator as a master: its control channel, the clock it serves, and the
/// start the handshake settled; held until the session closes.
struct Lead {
    ctl: runtime::handshake::Control,
    _control_sub: zenoh::pubsub::Subscriber<()>,
    _clock: runtime::clocksync::ClockSync,
    /// The run's start, on this process's clock.
    start_ns: i64,
}

impl Lead {
    /// Declares the control key, serves this process's clock as the run's reference
    /// (as a master's) and leads the handshake for a run of `length` (step, last step).
    async fn start(
        session: &zenoh::Session,
        keys: &runtime::keys::Keys,
        id: u64,
        length: (i64, i64),
    ) -> anyhow::Result<Self> {
        let (ctl_tx, ctl_rx) = tokio::sync::mpsc::unbounded_channel();
        let control_sub = session
            .declare_subscriber(keys.control())
            .callback(move |s| {
                if let Ok(m) = common::wire::decode(&s.payload().to_bytes()) {
                    let _ = ctl_tx.send(m);
                }
            })
            .await
            .map_err(|e| anyhow!("{e}"))?;
        let control = session.declare_publisher(keys.control()).await.map_err(|e| anyhow!("{e}"))?;
        let me = common::wire::Hello {
            run_id: id,
            role: common::wire::Role::Master,
            param_hash: 0,
            params: vec![],
            running: false,
        };
        let clock = runtime::clocksync::ClockSync::start(
            session,
            keys,
            id,
            me.role,
            Default::default(),
            &runtime::auth::Auth::off(),
        )
        .await?;
        let mut ctl = runtime::handshake::Control {
            publisher: control,
            inbox: ctl_rx,
            me,
            clock: clock.view(),
            seal: common::auth::Seal::off(),
        };
        let stop = std::sync::atomic::AtomicBool::new(false);
        let start = runtime::handshake::lead(&mut ctl, length, false, true, Duration::from_secs(20), &stop).await;
        let start_ns = start.map_err(|e| anyhow!("{e}"))?.start_unix_ns;
        Ok(Self { ctl, _control_sub: control_sub, _clock: clock, start_ns })
    }
}

/// How the processes of [`many_pairs`] reach each other.
#[derive(Debug, Clone, Copy)]
pub(super) enum Net<'a> {
    /// Peers on localhost, each listening on a port of its own (the default layout).
    Peers,
    /// Every process a client of this router.
    Router(&'a str),
}

impl Net<'_> {
    /// The Zenoh flags of a process that listens on `listen` (as a peer) and connects to
    /// `connect`.
    fn flags(self, listen: u16, connect: Vec<u16>) -> Vec<String> {
        let ep = |p: u16| format!("tcp/127.0.0.1:{p}");
        match self {
            Net::Peers => std::iter::once(["--listen".to_string(), ep(listen)])
                .chain(connect.into_iter().map(|c| ["--connect".to_string(), ep(c)]))
                .flatten()
                .collect(),
            Net::Router(r) => vec!["--mode".into(), "client".into(), "--connect".into(), r.into()],
        }
    }
}

/// `pairs` master/slave pairs at 1 kHz through one emulator (it carries every run):
/// overruns, lateness, and the measured delay's error (the measured delay itself on a
/// zero-delay scenario).
pub(super) fn many_pairs(
    scenario: &Path,
    pairs: usize,
    seconds: f64,
    dir: &Path,
    net: Net<'_>,
) -> anyhow::Result<serde_json::Value> {
    std::fs::create_dir_all(dir)?;
    // Names of their own in every call: a router remembers nothing of the last one's.
    let tag = free_port()?;
    let runs: Vec<String> = (0..pairs).map(|i| format!("pair{}x{tag}x{i}", std::process::id())).collect();
    let pe = free_port()?;
    let mut emu_args = vec![scenario.display().to_string(), "--out".into(), dir.join("emulator").display().to_string()];
    emu_args.extend(net.flags(pe, vec![]));
    for r in &runs {
        emu_args.extend(["--run".into(), r.clone()]);
    }
    let mut procs =
        vec![Proc::spawn("channel-emulator", &sibling("channel-emulator")?, &emu_args, dir.join("emulator.log"))?];
    for r in &runs {
        let (pm, ps) = (free_port()?, free_port()?);
        let side = |role: &str, listen: u16, connect: Vec<u16>| {
            let mut a = vec![
                scenario.display().to_string(),
                "--run".into(),
                r.clone(),
                "--duration".into(),
                seconds.to_string(),
            ];
            a.extend(["--out".into(), dir.join(r).join(role).display().to_string()]);
            a.extend(net.flags(listen, connect));
            a
        };
        let (slave, master) = (side("slave", ps, vec![pe]), side("master", pm, vec![ps, pe]));
        procs.push(Proc::spawn("slave", &sibling("slave")?, &slave, dir.join(format!("{r}-slave.log")))?);
        procs.push(Proc::spawn("master", &sibling("master")?, &master, dir.join(format!("{r}-master.log")))?);
    }
    for p in procs.iter_mut().rev() {
        p.wait(Duration::from_secs_f64(seconds + 60.0))?;
    }
    let (mut overruns, mut steps, mut worst_p99, mut cpu) = (0u64, 0i64, 0.0f64, 0.0f64);
    let mut delays = Vec::new();
    for r in &runs {
        for role in ["master", "slave"] {
            let d = dir.join(r).join(role);
            let meta: runtime::meta::Meta = read_json(&d.join("meta.json"))?;
            overruns += meta.overruns;
            steps += meta.steps_run;
            cpu += meta.cpu_s;
            let rows = SideRow::read(&std::fs::read_to_string(d.join("trace.csv"))?)?;
            worst_p99 = worst_p99.max(stats(rows.iter().map(|r| r.lateness_s).collect())[1]);
            // After the first second: the delay is measured once samples flow.
            delays.extend(rows.iter().filter(|r| r.t_s >= 1.0).map(|r| r.measured_delay_s));
        }
    }
    let [delay_p50, delay_p99, _] = stats(delays);
    let emu: EmulatorSummary = read_json(&dir.join("emulator").join("emulator.json"))?;
    Ok(serde_json::json!({
        "pairs": pairs, "steps": steps, "overruns": overruns, "worst_lateness_p99_s": worst_p99,
        "cpu_s_all_sides": cpu, "emulator_cpu_s": emu.cpu_s, "release_err_p99_s": emu.m2s.release_err_p99_s,
        "measured_delay_p50_s": delay_p50, "measured_delay_p99_s": delay_p99,
    }))
}

/// Measures and reports section 4: rates through the zero-delay scenario `zero`, the ten
/// pairs on the nominal one.
pub(super) fn measure(report: &mut Report, args: &BenchArgs, zero: &Path, nominal: &Path) -> Result<(), Failure> {
    let (out, us) = (&args.out, |x: f64| x * 1e6);
    let g = |v: &serde_json::Value| v.as_f64().unwrap_or(f64::NAN);
    report.say(
        "4. emulator capacity (zero delay, 3 s per rate; release error = actual - scheduled publish, microseconds)"
            .into(),
    );
    report.say("  offered by one publisher standing for many senders (Zenoh packs what queues while it sends):".into());
    let mut best = 0.0;
    let mut cap = Vec::new();
    let rates = [1000.0, 2000.0, 5000.0, 10000.0, 20000.0, 50000.0];
    for (rate, express) in rates.iter().map(|&r| (r, false)).chain([(50000.0, true)]) {
        if express {
            report
                .say("  offered as one real-time side sends (express: a message and a system call per sample):".into());
        }
        let r = emulator_at_rate(zero, rate, 3.0, express, out)?;
        let (p50, p99, fwd) = (r.m2s.release_err_p50_s, r.m2s.release_err_p99_s, r.m2s.forwarded);
        report.say(format!(
            "  {:>6} samples/s: forwarded {fwd:>6} of {:>6}, release error p50 {:>8.1}, p99 {:>9.1}",
            rate,
            (rate * 3.0) as u64,
            us(p50),
            us(p99)
        ));
        if !express && p99 < 1e-3 && fwd as f64 >= 0.99 * rate * 3.0 {
            best = rate;
        }
        cap.push(serde_json::json!({
            "rate": rate, "express": express, "forwarded": fwd, "release_err_p50_s": p50, "release_err_p99_s": p99,
        }));
    }
    report.say(format!("  highest rate with p99 release error under 1 ms (and 99 % forwarded): {best} samples/s"));
    let pairs = many_pairs(nominal, 10, args.seconds, &out.join("pairs"), Net::Peers)?;
    report.say(format!(
        "  10 master/slave pairs at 1 kHz through one emulator: {} overruns in {} steps, worst p99 lateness {:.1}, sides' CPU {:.0} % of a core in all, emulator {:.0} %",
        pairs["overruns"], pairs["steps"], us(g(&pairs["worst_lateness_p99_s"])),
        g(&pairs["cpu_s_all_sides"]) / args.seconds * 100.0, g(&pairs["emulator_cpu_s"]) / args.seconds * 100.0
    ));
    report.insert("emulator", serde_json::json!({ "rates": cap, "max_rate_p99_under_1ms": best, "ten_pairs": pairs }));
    Ok(())
}
