//! `teleop bench`: everything that decides whether this runtime is fast and steady,
//! measured in one invocation on this machine, each figure next to a baseline measured
//! in the same invocation:
//! 1. simulation: simulated seconds per wall second of the nominal scenario (both
//!    schemes and the target), the cost of one 1 ms step against a floor estimated from
//!    its operation count and this machine's measured arithmetic and `atan` speed, and a
//!    50 x 50 sweep in simulations per second;
//! 2. real time: loop lateness and overruns of master and slave at 1 kHz and 5 kHz with
//!    the emulator on the same machine, against a plain tokio-sleep loop; CPU per process;
//! 3. transport: measured minus injected delay through the emulator at zero injected
//!    delay, against a raw Zenoh publisher/subscriber pair between two processes;
//! 4. the emulator's capacity: release error against offered sample rate, and ten
//!    master/slave pairs at 1 kHz through one emulator.

use crate::run::{free_port, run_scheme, sibling, Proc};
use crate::sweep::{execute, Axis};
use crate::Failure;
use anyhow::{anyhow, Context};
use common::output::{Record, SideRow};
use common::scenario::Scenario;
use common::scheme::Scheme;
use common::sim::{simulate, simulate_target};
use runtime::clock::now_unix_ns;
use runtime::report::{read_json, EmulatorSummary};
use std::hint::black_box;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};
use zenoh::Wait;

#[derive(Debug, clap::Args)]
pub struct BenchArgs {
    /// Seconds of each real-time measurement.
    #[arg(long, default_value_t = 10.0)]
    pub seconds: f64,
    /// Output folder for the runs and bench.json.
    #[arg(long, default_value = "runs/bench")]
    pub out: PathBuf,
}

fn stats(mut v: Vec<f64>) -> [f64; 3] {
    v.retain(|x| x.is_finite());
    v.sort_by(f64::total_cmp);
    if v.is_empty() {
        return [f64::NAN; 3];
    }
    let q = |p: f64| v[((v.len() - 1) as f64 * p).round() as usize];
    [q(0.5), q(0.99), v[v.len() - 1]]
}

fn median_time(reps: usize, mut f: impl FnMut()) -> f64 {
    let mut t: Vec<f64> = (0..reps)
        .map(|_| {
            let t0 = Instant::now();
            f();
            t0.elapsed().as_secs_f64()
        })
        .collect();
    t.sort_by(f64::total_cmp);
    t[reps / 2]
}

/// Floating-point operations and transcendental calls per 1 ms step of one scheme
/// (both nodes, four RK4 stages each), counted by hand from `common::node` and
/// `common::predictor`: per stage the master does about 120 flops (the 4x4 and 2x2
/// model products, the input vectors, the control law, the operator filter, the stage
/// update) with 2 atan and 1 sin, the slave about 110 flops with 2 atan; plus the final
/// RK4 combination and the held atans. No prediction drops the predictors.
const FLOPS_PROPOSED: f64 = 4.0 * (120.0 + 110.0) + 60.0 + 50.0;
const ATAN_PROPOSED: f64 = 4.0 * 4.0 + 2.0;
const SIN_PROPOSED: f64 = 4.0;
const FLOPS_NO_PREDICTION: f64 = 4.0 * (30.0 + 20.0) + 15.0 + 10.0;
const ATAN_NO_PREDICTION: f64 = 4.0;

/// Seconds per flop with independent multiply-adds (what the step's code can overlap).
fn seconds_per_flop() -> f64 {
    let n = 20_000_000usize;
    let t = median_time(5, || {
        let mut a = [1.0f64, 1.1, 1.2, 1.3, 1.4, 1.5, 1.6, 1.7];
        let m = black_box(0.999_999_9);
        let c = black_box(1e-9);
        for _ in 0..n / 16 {
            for x in a.iter_mut() {
                *x = *x * m + c;
            }
        }
        black_box(a);
    });
    t / n as f64
}

fn seconds_per_call(f: fn(f64) -> f64) -> f64 {
    let n = 2_000_000usize;
    let t = median_time(5, || {
        let mut acc = 0.0;
        for i in 0..n {
            acc += f(black_box(i as f64 * 1e-6 - 1.0));
        }
        black_box(acc);
    });
    t / n as f64
}

/// A plain-sleep loop on absolute deadlines (`std::thread::sleep` alone): lateness (s).
fn std_sleep_loop(steps: usize, period_ns: i64) -> Vec<f64> {
    let start = now_unix_ns() + 50_000_000;
    (0..steps)
        .map(|k| {
            let deadline = start + k as i64 * period_ns;
            let left = deadline - now_unix_ns();
            if left > 0 {
                std::thread::sleep(Duration::from_nanos(left as u64));
            }
            (now_unix_ns() - deadline) as f64 * 1e-9
        })
        .collect()
}

/// A plain tokio-sleep loop on absolute deadlines: lateness (s) of each step.
fn tokio_sleep_loop(steps: usize, period_ns: u64) -> anyhow::Result<Vec<f64>> {
    let rt = tokio::runtime::Builder::new_multi_thread().worker_threads(1).enable_all().build()?;
    Ok(rt.block_on(async move {
        let start = tokio::time::Instant::now() + Duration::from_millis(50);
        let mut late = Vec::with_capacity(steps);
        for k in 0..steps {
            let deadline = start + Duration::from_nanos(period_ns * k as u64);
            tokio::time::sleep_until(deadline).await;
            late.push(tokio::time::Instant::now().duration_since(deadline).as_secs_f64());
        }
        late
    }))
}

fn zenoh_config(listen: Option<&str>, connect: &[String]) -> anyhow::Result<zenoh::Config> {
    let args = runtime::net::ZenohArgs {
        listen: listen.map(String::from).into_iter().collect(),
        connect: connect.to_vec(),
        ..Default::default()
    };
    args.config()
}

/// The raw pair: this process publishes `count` stamped messages at 1 kHz; a child
/// process subscribes and records each one-way latency.
fn raw_zenoh_pair(count: usize, dir: &Path) -> anyhow::Result<Vec<f64>> {
    let port = free_port()?;
    let endpoint = format!("tcp/127.0.0.1:{port}");
    let out = dir.join("raw-pair.json");
    let mut child = std::process::Command::new(std::env::current_exe()?)
        .args(["raw-sink", "--listen", &endpoint, "--count", &count.to_string(), "--out", &out.display().to_string()])
        .stdout(std::process::Stdio::null())
        .spawn()
        .context("cannot start the raw subscriber")?;
    let session = zenoh::open(zenoh_config(None, &[endpoint])?).wait().map_err(|e| anyhow!("{e}"))?;
    let publisher = session
        .declare_publisher("teleop/bench/raw")
        .priority(zenoh::qos::Priority::RealTime)
        .congestion_control(zenoh::qos::CongestionControl::Drop)
        .express(true)
        .wait()
        .map_err(|e| anyhow!("{e}"))?;
    std::thread::sleep(Duration::from_millis(1500)); // let the subscription propagate
    let start = now_unix_ns();
    for k in 0..count {
        runtime::clock::sleep_until(start + k as i64 * 1_000_000);
        let mut payload = now_unix_ns().to_le_bytes().to_vec();
        payload.resize(61, 0); // the size of a sample
        let _ = publisher.put(payload).wait();
    }
    let status = child.wait()?;
    let _ = session.close().wait();
    if !status.success() {
        return Err(anyhow!("the raw subscriber failed: {status}"));
    }
    Ok(serde_json::from_str(&std::fs::read_to_string(&out)?)?)
}

/// The subscriber half of the raw Zenoh pair (run as a child process).
#[derive(Debug, clap::Args)]
pub struct RawSinkArgs {
    #[arg(long)]
    pub listen: String,
    #[arg(long)]
    pub count: usize,
    #[arg(long)]
    pub out: PathBuf,
}

pub fn raw_sink(args: &RawSinkArgs) -> Result<(), Failure> {
    let session = zenoh::open(zenoh_config(Some(&args.listen), &[])?).wait().map_err(|e| anyhow!("{e}"))?;
    let (tx, rx) = std::sync::mpsc::channel::<f64>();
    let _sub = session
        .declare_subscriber("teleop/bench/raw")
        .callback(move |s| {
            let now = now_unix_ns();
            let b = s.payload().to_bytes();
            if b.len() >= 8 {
                let stamp = i64::from_le_bytes(b[..8].try_into().expect("8 bytes"));
                let _ = tx.send((now - stamp) as f64 * 1e-9);
            }
        })
        .wait()
        .map_err(|e| anyhow!("{e}"))?;
    let mut v = Vec::with_capacity(args.count);
    // The publisher sends for count ms after a 1.5 s settle; wait a bounded time.
    let deadline = std::time::Instant::now() + Duration::from_millis(args.count as u64 + 10_000);
    while v.len() < args.count && std::time::Instant::now() < deadline {
        if let Ok(x) = rx.recv_timeout(Duration::from_millis(500)) {
            v.push(x);
        } else if !v.is_empty() {
            break;
        }
    }
    std::fs::write(&args.out, serde_json::to_string(&v).map_err(anyhow::Error::from)?).map_err(anyhow::Error::from)?;
    let _ = session.close().wait();
    Ok(())
}

/// Offers `rate` samples per second for `seconds` to an emulator (zero delay) and
/// returns its report.
fn emulator_at_rate(scenario: &Path, rate: f64, seconds: f64, dir: &Path) -> anyhow::Result<EmulatorSummary> {
    let run = format!("cap{}x{}", std::process::id(), rate as u64);
    let port = free_port()?;
    let endpoint = format!("tcp/127.0.0.1:{port}");
    let out = dir.join(format!("emulator-{}", rate as u64));
    let args = vec![
        scenario.display().to_string(),
        "--run".into(),
        run.clone(),
        "--out".into(),
        out.display().to_string(),
        "--listen".into(),
        endpoint.clone(),
    ];
    let mut emulator = Proc::spawn(
        "channel-emulator",
        &sibling("channel-emulator")?,
        &args,
        dir.join(format!("emulator-{}.log", rate as u64)),
    )?;
    let rt = tokio::runtime::Builder::new_multi_thread().worker_threads(1).enable_all().build()?;
    rt.block_on(async {
        let session = zenoh::open(zenoh_config(None, &[endpoint])?).await.map_err(|e| anyhow!("{e}"))?;
        let keys = runtime::keys::Keys::new(&run)?;
        let id = runtime::side::run_id(&run);
        let (ctl_tx, ctl_rx) = tokio::sync::mpsc::unbounded_channel();
        let _sub = session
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
        // The emulator takes this process's clock as the run's reference, as a master's.
        let clock = runtime::clocksync::ClockSync::start(&session, &keys, id, me.role, Default::default()).await?;
        let mut ctl = runtime::handshake::Control { publisher: control, inbox: ctl_rx, me, clock: clock.view() };
        let stop = std::sync::atomic::AtomicBool::new(false);
        let (period, count) = ((1e9 / rate) as i64, (seconds * rate) as u64);
        // The emulator forwards until this length's end (plus the delay bound).
        let length = (period, count as i64);
        let start = runtime::handshake::lead(&mut ctl, length, false, true, Duration::from_secs(20), &stop).await;
        let start = start.map_err(|e| anyhow!("{e}"))?.start_unix_ns;
        let publisher = session
            .declare_publisher(keys.tx(runtime::keys::Direction::M2s))
            .priority(zenoh::qos::Priority::RealTime)
            .congestion_control(zenoh::qos::CongestionControl::Drop)
            .express(true)
            .await
            .map_err(|e| anyhow!("{e}"))?;
        runtime::clock::sleep_until(start);
        for seq in 0..count {
            let t = seq as i64 * period;
            runtime::clock::sleep_until(start + t);
            let s = common::wire::WireSample {
                run_id: id,
                seq,
                stamp_ns: t,
                x: 0.0,
                v: 0.0,
                force: 0.0,
                delay_in_ns: -1,
                sync: Default::default(),
            };
            let _ = publisher.put(common::wire::encode(&common::wire::Message::Master(s))).wait();
        }
        for role in [common::wire::Role::Master, common::wire::Role::Slave] {
            let _ = ctl.publisher.put(common::wire::encode(&common::wire::Message::Bye { run_id: id, role })).wait();
        }
        let _ = session.close().await;
        anyhow::Ok(())
    })?;
    emulator.wait(Duration::from_secs(30))?;
    read_json(&out.join("emulator.json"))
}

/// Ten master/slave pairs at 1 kHz through one emulator: overruns and lateness.
fn many_pairs(scenario: &Path, pairs: usize, seconds: f64, dir: &Path) -> anyhow::Result<serde_json::Value> {
    std::fs::create_dir_all(dir)?;
    let runs: Vec<String> = (0..pairs).map(|i| format!("pair{}x{i}", std::process::id())).collect();
    let pe = free_port()?;
    let ep = |p: u16| format!("tcp/127.0.0.1:{p}");
    let mut emu_args = vec![
        scenario.display().to_string(),
        "--out".into(),
        dir.join("emulator").display().to_string(),
        "--listen".into(),
        ep(pe),
    ];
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
            a.extend(["--out".into(), dir.join(r).join(role).display().to_string(), "--listen".into(), ep(listen)]);
            a.extend(connect.into_iter().flat_map(|c| ["--connect".to_string(), ep(c)]));
            a
        };
        procs.push(Proc::spawn(
            "slave",
            &sibling("slave")?,
            &side("slave", ps, vec![pe]),
            dir.join(format!("{r}-slave.log")),
        )?);
        procs.push(Proc::spawn(
            "master",
            &sibling("master")?,
            &side("master", pm, vec![ps, pe]),
            dir.join(format!("{r}-master.log")),
        )?);
    }
    for p in procs.iter_mut().rev() {
        p.wait(Duration::from_secs_f64(seconds + 60.0))?;
    }
    let (mut overruns, mut steps, mut worst_p99, mut cpu) = (0u64, 0i64, 0.0f64, 0.0f64);
    for r in &runs {
        for role in ["master", "slave"] {
            let d = dir.join(r).join(role);
            let meta: runtime::meta::Meta = read_json(&d.join("meta.json"))?;
            overruns += meta.overruns;
            steps += meta.steps_run;
            cpu += meta.cpu_s;
            let rows = SideRow::read(&std::fs::read_to_string(d.join("trace.csv"))?)?;
            worst_p99 = worst_p99.max(stats(rows.iter().map(|r| r.lateness_s).collect())[1]);
        }
    }
    let emu: EmulatorSummary = read_json(&dir.join("emulator").join("emulator.json"))?;
    Ok(serde_json::json!({
        "pairs": pairs, "steps": steps, "overruns": overruns, "worst_lateness_p99_s": worst_p99,
        "cpu_s_all_sides": cpu, "emulator_cpu_s": emu.cpu_s, "release_err_p99_s": emu.m2s.release_err_p99_s,
    }))
}

fn zero_delay_scenario(dir: &Path) -> anyhow::Result<PathBuf> {
    let p = dir.join("zero-delay.toml");
    std::fs::write(&p, "# The paper's scenario with no injected delay: transport overhead only.\n[delay]\nm2s = { kind = \"constant\", delay_s = 0.0 }\ns2m = { kind = \"constant\", delay_s = 0.0 }\n")?;
    Ok(p)
}

#[allow(clippy::print_stdout)]
pub fn run(args: &BenchArgs) -> Result<(), Failure> {
    if !(args.seconds.is_finite() && args.seconds >= 1.0) {
        return Err(Failure::Input(anyhow!("--seconds: at least 1, got {}", args.seconds)));
    }
    for bin in ["master", "slave", "channel-emulator"] {
        sibling(bin).map_err(Failure::Input)?;
    }
    std::fs::create_dir_all(&args.out).map_err(anyhow::Error::from)?;
    let out = &args.out;
    let us = |x: f64| x * 1e6;
    let mut report = serde_json::Map::new();
    let mut lines: Vec<String> = Vec::new();
    let mut say = |l: String| {
        println!("{l}");
        lines.push(l);
    };

    // 1. Simulation.
    tracing::info!("1/4 simulation");
    let paper = Scenario::paper();
    let steps = (paper.steps() + 1) as f64;
    let t_all = median_time(15, || drop(black_box(simulate(&paper, &Scheme::all()))));
    let t_target = median_time(15, || drop(black_box(simulate_target(&paper))));
    let target = simulate_target(&paper);
    let t_prop = median_time(15, || {
        black_box(crate::sweep::scheme_errors(&paper, Scheme::PROPOSED, &target));
    });
    let t_none = median_time(15, || {
        black_box(crate::sweep::scheme_errors(&paper, Scheme::NO_PREDICTION, &target));
    });
    let (flop, atan, sin) = (seconds_per_flop(), seconds_per_call(f64::atan), seconds_per_call(f64::sin));
    let floor_prop = FLOPS_PROPOSED * flop + ATAN_PROPOSED * atan + SIN_PROPOSED * sin;
    let floor_none = FLOPS_NO_PREDICTION * flop + ATAN_NO_PREDICTION * atan + SIN_PROPOSED * sin;
    let grid = vec![
        Axis::numeric("delay.*.mean_s", (0..50).map(|i| 0.3 + 0.4 * i as f64 / 49.0).collect()),
        Axis::numeric("delay.*.amplitude_s", (0..50).map(|i| 0.25 * i as f64 / 49.0).collect()),
    ];
    let nominal = PathBuf::from("scenarios/paper-nominal.toml");
    let swept = execute(&nominal, grid, Scheme::all(), None, None, true)?;
    say(format!(
        "teleop bench on this machine ({} cores)",
        std::thread::available_parallelism().map_or(1, |n| n.get())
    ));
    say(String::new());
    say("1. simulation (median of 15; the paper's 20 s nominal scenario at 1 ms)".into());
    say(format!(
        "  both schemes + target:          {:>9.2} ms  = {:>7.0} simulated s per wall s",
        t_all * 1e3,
        20.0 / t_all
    ));
    say(format!(
        "  baseline, the target loop alone: {:>8.2} ms  (whole run = {:.1} x target)",
        t_target * 1e3,
        t_all / t_target
    ));
    say(format!("  one step, proposed:              {:>8.3} us  floor {:.3} us ({:.0} flops, {:.0} atan, {:.0} sin) -> {:.2} x floor", us(t_prop / steps), us(floor_prop), FLOPS_PROPOSED, ATAN_PROPOSED, SIN_PROPOSED, t_prop / steps / floor_prop));
    say(format!(
        "  one step, no prediction:         {:>8.3} us  floor {:.3} us -> {:.2} x floor",
        us(t_none / steps),
        us(floor_none),
        t_none / steps / floor_none
    ));
    say(format!(
        "  measured here: {:.3} ns per flop (independent multiply-adds), atan {:.1} ns, sin {:.1} ns",
        flop * 1e9,
        atan * 1e9,
        sin * 1e9
    ));
    say(format!(
        "  sweep 50 x 50 of delay mean x amplitude: {} points ({} invalid), {:.1} s on {} threads = {:.0} simulations per s",
        swept.results.len(), swept.invalid(), swept.elapsed_s, swept.threads, swept.simulations_per_s()
    ));
    report.insert("simulation".into(), serde_json::json!({
        "all_schemes_20s_s": t_all, "target_20s_s": t_target, "simulated_s_per_wall_s": 20.0 / t_all,
        "step_proposed_s": t_prop / steps, "step_no_prediction_s": t_none / steps,
        "floor_proposed_s": floor_prop, "floor_no_prediction_s": floor_none,
        "flop_s": flop, "atan_s": atan, "sin_s": sin,
        "sweep_points": swept.results.len(), "sweep_s": swept.elapsed_s, "sweep_simulations_per_s": swept.simulations_per_s(),
    }));

    // 2 and 3. Real time and transport, at zero injected delay.
    let zero = zero_delay_scenario(out)?;
    let mut scenario = crate::load_scenario(&zero)?;
    say(String::new());
    say(format!("2. real time ({} s each; lateness = start of a step after its deadline; microseconds)", args.seconds));
    say(format!(
        "  {:<34} {:>8} {:>8} {:>9} {:>10} {:>22}",
        "loop", "p50", "p99", "max", "overruns", "CPU master/slave/emu"
    ));
    let mut rt = serde_json::Map::new();
    let mut transport = None;
    for (rate, step) in [(1000u32, 0.001), (5000, 0.0002)] {
        tracing::info!("2/4 real time at {rate} Hz");
        let n = (args.seconds * rate as f64) as usize;
        let base = stats(tokio_sleep_loop(n, (step * 1e9) as u64)?);
        let plain = stats(std_sleep_loop(n, (step * 1e9) as i64));
        scenario.set_timing(args.seconds, step).map_err(|(_, w)| Failure::Input(anyhow!(w)))?;
        let net = run_scheme(&zero, &scenario, Scheme::PROPOSED, &out.join(format!("rt-{rate}")), &Default::default())?;
        let side = |s: &str| -> anyhow::Result<[f64; 3]> {
            let p = out.join(format!("rt-{rate}")).join(s).join("trace.csv");
            let rows = SideRow::read(&std::fs::read_to_string(&p)?)?;
            Ok(stats(rows.iter().map(|r| r.lateness_s).collect()))
        };
        let (m, s) = (side("master")?, side("slave")?);
        let l = &net.loop_timing;
        let emu_cpu = net.emulator.as_ref().map_or(f64::NAN, |e| e.cpu_s) / args.seconds;
        let frac = |v: &serde_json::Value| v["cpu_fraction"].as_f64().unwrap_or(f64::NAN);
        say(format!(
            "  {:<34} {:>8.1} {:>8.1} {:>9.1} {:>10}",
            format!("{rate} Hz baseline: plain tokio sleep"),
            us(base[0]),
            us(base[1]),
            us(base[2]),
            "-"
        ));
        say(format!(
            "  {:<34} {:>8.1} {:>8.1} {:>9.1} {:>10}",
            format!("{rate} Hz baseline: std::thread::sleep"),
            us(plain[0]),
            us(plain[1]),
            us(plain[2]),
            "-"
        ));
        say(format!(
            "  {:<34} {:>8.1} {:>8.1} {:>9.1} {:>10} {:>8.0}% {:>5.0}% {:>5.0}%",
            format!("{rate} Hz master"),
            us(m[0]),
            us(m[1]),
            us(m[2]),
            l["master"]["overruns"],
            frac(&l["master"]) * 100.0,
            frac(&l["slave"]) * 100.0,
            emu_cpu * 100.0
        ));
        say(format!(
            "  {:<34} {:>8.1} {:>8.1} {:>9.1} {:>10}",
            format!("{rate} Hz slave"),
            us(s[0]),
            us(s[1]),
            us(s[2]),
            l["slave"]["overruns"]
        ));
        rt.insert(format!("{rate}hz"), serde_json::json!({ "tokio_sleep_lateness_s": base, "std_sleep_lateness_s": plain, "master_lateness_s": m, "slave_lateness_s": s, "loop": l, "emulator_cpu_fraction": emu_cpu }));
        if rate == 1000 {
            transport = Some(net.delay.clone());
        }
    }
    report.insert("real_time".into(), serde_json::Value::Object(rt));

    tracing::info!("3/4 transport");
    let n = (args.seconds * 1000.0) as usize;
    let raw_all = raw_zenoh_pair(n, out)?;
    let raw_n = raw_all.len();
    let raw = stats(raw_all);
    let d = transport.unwrap_or_default();
    let g = |v: &serde_json::Value| v.as_f64().unwrap_or(f64::NAN);
    say(String::new());
    say("3. transport at zero injected delay, 1 kHz (one way, microseconds)".into());
    say(format!(
        "  baseline: raw Zenoh pair, 2 processes ({raw_n}/{n} received): p50 {:.1}, p99 {:.1}",
        us(raw[0]),
        us(raw[1])
    ));
    for dir in ["m2s", "s2m"] {
        let (p50, p99) = (g(&d[dir]["err_p50_s"]), g(&d[dir]["err_p99_s"]));
        say(format!(
            "  {dir} through the emulator: p50 {:.1} ({:.2} x raw), p99 {:.1} ({:.2} x raw)",
            us(p50),
            p50 / raw[0],
            us(p99),
            p99 / raw[1]
        ));
    }
    report.insert(
        "transport".into(),
        serde_json::json!({ "raw_one_way_s": raw, "raw_received": raw_n, "through_emulator": d }),
    );

    // 4. Emulator capacity.
    tracing::info!("4/4 emulator capacity");
    say(String::new());
    say("4. emulator capacity (zero delay, 3 s per rate; release error = actual - scheduled publish, microseconds)"
        .into());
    let mut best = 0.0;
    let mut cap = Vec::new();
    for rate in [1000.0, 2000.0, 5000.0, 10000.0, 20000.0, 50000.0] {
        let r = emulator_at_rate(&zero, rate, 3.0, out)?;
        let (p50, p99, fwd) = (r.m2s.release_err_p50_s, r.m2s.release_err_p99_s, r.m2s.forwarded);
        say(format!(
            "  {:>6} samples/s: forwarded {fwd:>6} of {:>6}, release error p50 {:>8.1}, p99 {:>9.1}",
            rate,
            (rate * 3.0) as u64,
            us(p50),
            us(p99)
        ));
        if p99 < 1e-3 && fwd as f64 >= 0.99 * rate * 3.0 {
            best = rate;
        }
        cap.push(
            serde_json::json!({ "rate": rate, "forwarded": fwd, "release_err_p50_s": p50, "release_err_p99_s": p99 }),
        );
    }
    say(format!("  highest rate with p99 release error under 1 ms (and 99 % forwarded): {best} samples/s"));
    let pairs = many_pairs(&nominal, 10, args.seconds, &out.join("pairs"))?;
    say(format!(
        "  10 master/slave pairs at 1 kHz through one emulator: {} overruns in {} steps, worst p99 lateness {:.1}, sides' CPU {:.0} % of a core in all, emulator {:.0} %",
        pairs["overruns"], pairs["steps"], us(g(&pairs["worst_lateness_p99_s"])),
        g(&pairs["cpu_s_all_sides"]) / args.seconds * 100.0, g(&pairs["emulator_cpu_s"]) / args.seconds * 100.0
    ));
    report.insert(
        "emulator".into(),
        serde_json::json!({ "rates": cap, "max_rate_p99_under_1ms": best, "ten_pairs": pairs }),
    );
    std::fs::write(out.join("bench.json"), serde_json::to_string_pretty(&report).map_err(anyhow::Error::from)? + "\n")
        .map_err(anyhow::Error::from)?;
    std::fs::write(out.join("bench.txt"), lines.join("\n") + "\n").map_err(anyhow::Error::from)?;
    Ok(())
}
