//! The loop driven with explicit times and hand-made samples: what the gate says and
//! counts, safe mode in and out, the trace rows, the overruns of a stalled loop.

use super::*;
use crate::clock::ManualClock;
use crate::clocksync::ClockView;
use common::scenario::Scenario;
use common::scheme::Scheme;

const MS: i64 = 1_000_000;
const RUN: u64 = 99;
/// The run starts at 1 s on the master's clock.
const START: i64 = 1_000 * MS;

/// The master's node without prediction (safe mode is then the age of the freshest
/// sample alone) and a delay bound of 5 ms.
fn setup() -> NodeSetup {
    let mut setup = Scenario::paper().node_setup(Scheme::NO_PREDICTION);
    setup.delay_bound_ns = 5 * MS;
    setup
}

fn plan(first_step: i64, last_step: i64, trace_every: i64) -> LoopPlan {
    let setup = setup();
    LoopPlan {
        role: Role::Master,
        run_id: RUN,
        start_ns: START,
        step_ns: MS,
        first_step,
        last_step,
        trace_every,
        limits: Limits::default(),
        horizon_ns: setup.horizon_ns,
        delay_bound_ns: setup.delay_bound_ns,
        external_plant: false,
    }
}

fn stepper(first_step: i64, last_step: i64, trace_every: i64) -> Stepper<Vec<String>> {
    Stepper::new(
        plan(first_step, last_step, trace_every),
        node(Scheme::NO_PREDICTION, Role::Master, setup(), None),
        Vec::new(),
        Vec::new(),
    )
}

/// A slave sample stamped at `stamp_us` of run time, at rest at `x`.
fn sample(seq: u64, stamp_us: i64, x: f64) -> Sample {
    Sample {
        run_id: RUN,
        seq,
        stamp_ns: stamp_us * 1_000,
        delay_in_ns: -1,
        sync: Default::default(),
        joints: common::sample::PerJoint::from_buf([common::sample::JointSample { x, ..Default::default() }]),
    }
}

/// Received at `recv_us` of run time (this master's clock is the reference).
fn received(recv_us: i64, s: Sample) -> Inbound {
    Inbound::Sample(START + recv_us * 1_000, s)
}

/// Steps on time (woke at the deadline, done 10 µs later) with `inbound`.
fn on_time(s: &mut Stepper<Vec<String>>, inbound: Vec<Inbound>) -> Sample {
    let deadline = s.deadline_ns().unwrap();
    let sample = s.step(Woke { woke_ns: deadline, applied: Some(Estimate::REFERENCE) }, inbound);
    s.sent(deadline + 10_000);
    sample
}

/// The verdict column of an inbox row and its step.
fn verdict_and_step(row: &str) -> (String, String) {
    let cells: Vec<&str> = row.split(',').collect();
    let verdict =
        <common::output::InboxRow as common::output::Record>::columns().iter().position(|c| *c == "verdict").unwrap();
    (cells[verdict].to_string(), cells[0].to_string())
}

#[test]
fn the_gate_judges_arrivals_in_order_and_counts_each_verdict() {
    let mut s = stepper(0, 5, 1);
    on_time(&mut s, vec![]);
    on_time(&mut s, vec![]);
    // Arrived during step 1 (listed out of order: the loop sorts by arrival).
    let inbound = vec![
        received(1_900, sample(4, 50_000, 0.0)),  // stamped 48 ms ahead of its arrival
        received(1_500, sample(0, 1_000, 0.0)),   // the first: accepted
        received(1_600, sample(1, 1_000, 0.0)),   // the same stamp again
        received(1_700, sample(2, 1_500, 100.0)), // beyond the 10 rad position limit
        received(1_800, sample(3, 1_800, 0.5)),   // 0.5 rad in 0.8 ms: a jump
        Inbound::Force(START + 1_950_000, Force { seq: 0, force_n: [1_000.0].into_iter().collect() }), // beyond 50 N m
        received(2_500, sample(5, 2_000, 0.0)),   // after step 2's deadline: in step 3
    ];
    on_time(&mut s, inbound);
    let c = s.counts();
    assert_eq!((c.implausible, c.jump, c.stale, c.bad_stamp), (2, 1, 1, 1));
    assert_eq!(s.inbox.len(), 6, "everything due is in the inbox, judged or not");
    on_time(&mut s, vec![]);
    let rows: Vec<(String, String)> = s.inbox.iter().map(|r| verdict_and_step(r)).collect();
    let expected = [
        (Verdict::Accepted, "2"),
        (Verdict::Stale, "2"),
        (Verdict::Implausible, "2"),
        (Verdict::Jump, "2"),
        (Verdict::Future, "2"),
        (Verdict::Implausible, "2"),
        (Verdict::Accepted, "3"),
    ];
    let expected: Vec<(String, String)> = expected.iter().map(|(v, k)| (v.name().to_string(), k.to_string())).collect();
    assert_eq!(rows, expected);
    assert_eq!(s.counts().implausible, 2, "the late sample was genuine");
    // The measured delay of the freshest accepted sample: 2.5 ms - 2 ms.
    let trace = &s.trace[3];
    let measured: f64 = trace.split(',').nth(12).unwrap().parse().unwrap();
    assert!((measured - 0.0005).abs() < 1e-12, "{trace}");
}

#[test]
fn safe_mode_is_entered_when_the_link_goes_stale_and_left_on_a_fresh_sample() {
    let mut s = stepper(0, 14, 1);
    let mut safe = Vec::new();
    for k in 0..=14 {
        // One sample only: stamped 7.5 ms, in at 7.9 ms, taken at step 8.
        let inbound = if k == 8 { vec![received(7_900, sample(0, 7_500, 0.0))] } else { vec![] };
        on_time(&mut s, inbound);
        safe.push(s.node.telemetry()[0].safe);
    }
    // Nothing by 5 ms: safe from step 6; the sample makes it 0.5 ms old at step 8;
    // 5.5 ms old, over the bound, at step 13.
    let expected: Vec<bool> = (0..=14).map(|k| (6..8).contains(&k) || k >= 13).collect();
    assert_eq!(safe, expected);
    let out = s.finish();
    assert_eq!((out.counts.safe_entries, out.counts.safe_steps), (2, 4));
    let episodes: Vec<_> = out.health.safe.episodes.iter().map(|e| (e.from_s, e.to_s, e.reason)).collect();
    let s_of = |ms: i64| (ms * MS) as f64 * 1e-9;
    assert_eq!(episodes, vec![(s_of(6), Some(s_of(8)), SafeReason::NoSample), (s_of(13), None, SafeReason::Stale)]);
    assert_eq!((out.first, out.end), (0, 15));
}

#[test]
fn trace_rows_come_every_nth_step_and_at_both_ends() {
    // The rows' times, in ms.
    let t_of = |rows: &[String]| -> Vec<i64> {
        rows.iter().map(|r| (r.split(',').next().unwrap().parse::<f64>().unwrap() * 1e3).round() as i64).collect()
    };
    let mut s = stepper(0, 10, 4);
    while s.t_ns().is_some() {
        on_time(&mut s, vec![]);
    }
    assert_eq!(t_of(&s.trace), vec![0, 4, 8, 10]);
    // A side that rejoins at step 3 starts its stretch with a row.
    let mut s = stepper(3, 10, 4);
    let mut stamps = Vec::new();
    while s.t_ns().is_some() {
        stamps.push(on_time(&mut s, vec![]).stamp_ns);
    }
    assert_eq!(t_of(&s.trace), vec![3, 4, 8, 10]);
    assert_eq!(stamps, (3..=10).map(|k| k * MS).collect::<Vec<_>>(), "one sample per step, stamped with its time");
    // Lateness and compute time are the step's own: woke 20 µs late, done 30 µs later.
    let mut s = stepper(0, 0, 1);
    s.step(Woke { woke_ns: START + 20_000, applied: None }, vec![]);
    s.sent(START + 50_000);
    let cells: Vec<f64> = s.trace[0].split(',').map(|c| c.parse().unwrap()).collect();
    assert!((cells[13] - 20e-6).abs() < 1e-12 && (cells[14] - 30e-6).abs() < 1e-12, "{:?}", &cells[13..15]);
    assert!(cells[17].is_nan() && cells[18].is_nan(), "no clock offset applied: none recorded");
}

#[test]
fn a_stalled_loop_counts_its_overruns_and_catches_up() {
    // The loop on a manual clock that starts 10 ms before the run; publishing step 3
    // takes 2.5 ms (a stall).
    let clock = ManualClock::new(START - 10 * MS);
    let mut disciplined = ClockView::reference(clock.clone()).disciplined();
    let (tx, rx) = std::sync::mpsc::channel();
    tx.send(received(1_200, sample(0, 1_000, 0.0))).unwrap();
    let mut s = stepper(0, 9, 1);
    let mut published = Vec::new();
    let stop = AtomicBool::new(false);
    run(&mut s, &mut disciplined, &rx, &mut WallSteps::default(), &stop, |sample, _, _| {
        published.push((sample.seq, sample.stamp_ns, clock.now_ns() - START));
        if sample.seq == 3 {
            clock.advance(2_500_000);
        }
    });
    // Step 3 is done 2.5 ms after its deadline, step 4 starts 1.5 ms late and is done
    // 1.5 ms after its deadline: two overruns; step 5 starts 0.5 ms late, within its step.
    let out = s.finish();
    assert_eq!(out.counts.overruns, 2);
    assert!((out.health.lateness.max_s() - 0.0015).abs() < 1e-12);
    let when: Vec<i64> = published.iter().map(|p| p.2).collect();
    assert_eq!(when, vec![0, MS, 2 * MS, 3 * MS, 5_500_000, 5_500_000, 6 * MS, 7 * MS, 8 * MS, 9 * MS]);
    assert!(published.iter().enumerate().all(|(k, p)| p.0 == k as u64 && p.1 == k as i64 * MS));
    // The sample that came in at 1.2 ms was taken at step 2.
    assert_eq!(out.inbox.len(), 1);
    assert_eq!(verdict_and_step(&out.inbox[0]), (Verdict::Accepted.name().to_string(), "2".to_string()));
    assert_eq!((out.first, out.end), (0, 10));
    // Told to stop, the loop steps no more.
    let mut s = stepper(0, 9, 1);
    stop.store(true, Ordering::Relaxed);
    run(&mut s, &mut disciplined, &rx, &mut WallSteps::default(), &stop, |_, _, _| panic!("nothing to publish"));
    assert_eq!(s.finish().end, 0);
}

#[test]
fn a_rejoining_side_starts_two_steps_after_now() {
    assert_eq!(rejoin_step(START + 5_300_000, START, MS), 7);
    assert_eq!(rejoin_step(START + 5 * MS, START, MS), 7);
}
