//! The plausibility gate on the simulator: it lets every genuine sample of
//! the paper's scenarios through (the outputs are bit-identical to a simulation without
//! it), it drops every forged sample that is outside it whatever the forgery, dropped
//! forgeries leave no trace in the trajectory, and a sustained forgery is a peer fault:
//! safe mode, then the re-alignment once genuine samples return.

use common::forge::{Direction, Forged, Forgery, Mode};
use common::gate::{Limits, Verdict};
use common::node::Telemetry;
use common::role::Role;
use common::scenario::Scenario;
use common::scheme::Scheme;
use common::sim::{Simulator, VirtualChannel};
use proptest::prelude::*;
use std::path::Path;

const S: i64 = 1_000_000_000;
const H: i64 = 1_000_000;

const PAPER: [&str; 6] = [
    "paper-nominal",
    "paper-wrong-estimate",
    "paper-asymmetric",
    "paper-asymmetric-per-direction",
    "paper-asymmetric-trend",
    "paper-uncertainty",
];

fn load(name: &str) -> Scenario {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../scenarios").join(format!("{name}.toml"));
    Scenario::load(&path).unwrap_or_else(|e| panic!("{e}"))
}

fn from_toml(text: &str) -> Scenario {
    Scenario::from_toml(text, "test.toml", Path::new("."), "test").unwrap_or_else(|e| panic!("{e}"))
}

/// The simulator as it was before the gate: nodes joined by the bare virtual channel.
fn ungated(s: &Scenario, scheme: Scheme) -> Vec<(Telemetry, Telemetry)> {
    let setup = s.node_setup(scheme);
    let (mut master, mut slave) =
        (scheme.node(Role::Master, setup.clone(), None), scheme.node(Role::Slave, setup, None));
    let (mut m2s, mut s2m) = (VirtualChannel::new(s.delay_m2s.clone()), VirtualChannel::new(s.delay_s2m.clone()));
    let (mut to_m, mut to_s) = (Vec::new(), Vec::new());
    (0..=s.steps())
        .map(|k| {
            s2m.deliver(k * s.step_ns, &mut to_m);
            m2s.deliver(k * s.step_ns, &mut to_s);
            let ms = master.step(k * s.step_ns, &to_m);
            let ss = slave.step(k * s.step_ns, &to_s);
            m2s.send(ms.stamp_ns, ms);
            s2m.send(ss.stamp_ns, ss);
            (master.telemetry()[0], slave.telemetry()[0])
        })
        .collect()
}

/// Runs `forgeries` through the simulator; the rows and the simulator at the end.
fn run(s: &Scenario, scheme: Scheme, forgeries: &[Forgery]) -> (Vec<(Telemetry, Telemetry)>, Simulator) {
    let mut sim = Simulator::with_forgeries(s, scheme, forgeries);
    let rows = (0..=s.steps())
        .map(|_| {
            let r = sim.step();
            (r.master, r.slave)
        })
        .collect();
    (rows, sim)
}

/// Telemetry compared bit for bit (NaN equal to NaN).
fn same(a: &Telemetry, b: &Telemetry) -> bool {
    let bits = |t: &Telemetry| {
        [t.x, t.v, t.force, t.u, t.xmhat, t.vmhat, t.xshat, t.vshat].map(f64::to_bits).to_vec()
            == [b.x, b.v, b.force, b.u, b.xmhat, b.vmhat, b.xshat, b.vshat].map(f64::to_bits).to_vec()
    };
    bits(a) && (a.t_ns, a.age_ns, a.used, a.safe, a.epoch) == (b.t_ns, b.age_ns, b.used, b.safe, b.epoch)
}

#[test]
fn the_gate_passes_every_genuine_sample_of_the_paper_scenarios_and_changes_nothing() {
    let (mut x, mut v, mut fh, mut fe, mut a) = (0.0f64, 0.0f64, 0.0f64, 0.0f64, 0.0f64);
    for name in PAPER {
        let s = load(name);
        for scheme in Scheme::all() {
            let reference = ungated(&s, scheme);
            let (rows, sim) = run(&s, scheme, &[]);
            assert_eq!(rows.len(), reference.len());
            for (k, ((m, sl), (rm, rs))) in rows.iter().zip(&reference).enumerate() {
                assert!(same(m, rm) && same(sl, rs), "{name} {}: step {k} differs with the gate", scheme.name());
            }
            assert_eq!(sim.inject_m2s.genuine_dropped + sim.inject_s2m.genuine_dropped, 0, "{name}");
            assert_eq!(sim.master_gate.faults() + sim.slave_gate.faults(), 0, "{name}");
            // What the plants did under the paper's schemes, for the defaults of
            // [limits] (the wave scheme's slave drifts to 2.7 rad in the nominal case:
            // inside the limits, but not five times inside).
            if ![Scheme::PROPOSED, Scheme::NO_PREDICTION].contains(&scheme) {
                continue;
            }
            for w in rows.windows(2) {
                for (p, q) in [(w[0].0, w[1].0), (w[0].1, w[1].1)] {
                    x = x.max(p.x.abs());
                    v = v.max(p.v.abs());
                    a = a.max(((q.v - p.v) / (s.step_ns as f64 * 1e-9)).abs());
                }
                fh = fh.max(s.joints[0].operator_force.at(w[0].0.t_ns as f64 * 1e-9).abs());
                fe = fe.max(w[0].1.force.abs());
            }
        }
    }
    eprintln!("paper scenarios: |x| <= {x:.3} rad, |v| <= {v:.3} rad/s, |Fhext| <= {fh:.3}, |Fe| <= {fe:.3} N m, |a| <= {a:.2} rad/s^2");
    let l = Limits::default().master[0];
    for (what, limit, seen) in [
        ("position", l.position_rad, x),
        ("velocity", l.velocity_rad_s, v),
        ("force", l.force_n, fh.max(fe)),
        ("acceleration", l.acceleration_rad_s2, a),
    ] {
        assert!(limit >= 5.0 * seen, "the default {what} limit {limit} is not generous next to {seen}");
    }
}

fn short() -> Scenario {
    from_toml("duration_s = 2.0\n")
}

/// A forgery the gate must drop, and the verdict it must give; the test builds each one
/// outside the limits (or the clock, or the continuity envelope) with room to spare.
fn outside() -> impl Strategy<Value = (Forgery, Verdict)> {
    let (l, m) = (Limits::default(), Limits::default().master[0]);
    let sign = prop_oneof![Just(1.0), Just(-1.0)];
    let forged = prop_oneof![
        (1.001f64..1000.0, sign.clone())
            .prop_map(move |(f, s)| (Forged::Position(s * f * m.position_rad), Verdict::Implausible)),
        (1.001f64..100.0, sign.clone())
            .prop_map(move |(f, s)| (Forged::Velocity(s * f * m.velocity_rad_s), Verdict::Implausible)),
        (1.001f64..100.0, sign.clone())
            .prop_map(move |(f, s)| (Forged::Force(s * f * m.force_n), Verdict::Implausible)),
        (1i64..10 * S).prop_map(move |a| (Forged::Ahead(l.stamp_margin_ns + a), Verdict::Future)),
        // 0.05 rad or more against at most 10.5 mrad (a dt^2 / 2 + tolerance over a
        // stamp gap of at most 1 ms) plus |v| dt <= 3 mrad: a jump.
        (0.05f64..5.0, sign).prop_map(|(j, s)| (Forged::Jump(s * j), Verdict::Jump)),
    ];
    // After the first genuine samples have arrived (0.4 s), so that a jump has a reference.
    (500i64..2000, prop_oneof![Just(Direction::M2s), Just(Direction::S2m)], 1i64..=H, forged).prop_map(
        |(ms, direction, after_ns, (forged, verdict))| {
            (Forgery { joint: 0, t_ns: ms * H, direction, forged, mode: Mode::Extra { after_ns } }, verdict)
        },
    )
}

/// Forgeries that may pass: small jumps, values within the limits, stamps within the
/// margin.
fn maybe() -> impl Strategy<Value = Forgery> {
    let forged = prop_oneof![
        (-0.02f64..0.02).prop_map(Forged::Jump),
        (-3.0f64..3.0).prop_map(Forged::Velocity),
        (-1.0f64..1.0).prop_map(Forged::Force),
        (0i64..6_000_000).prop_map(Forged::Ahead),
    ];
    (0i64..2000, prop_oneof![Just(Direction::M2s), Just(Direction::S2m)], 1i64..=H, forged).prop_map(
        |(ms, direction, after_ns, forged)| Forgery {
            joint: 0,
            t_ns: ms * H,
            direction,
            forged,
            mode: Mode::Extra { after_ns },
        },
    )
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 256, failure_persistence: None, ..ProptestConfig::default() })]

    #[test]
    fn forged_samples_outside_the_gate_are_dropped_and_dropped_ones_change_nothing(
        out in prop::collection::vec(outside(), 1..6),
        inside in prop::collection::vec(maybe(), 0..3),
        with_inside in any::<bool>(),
        proposed in any::<bool>(),
    ) {
        let s = short();
        let scheme = if proposed { Scheme::PROPOSED } else { Scheme::NO_PREDICTION };
        let clean = run(&s, scheme, &[]).0;
        // Half the cases: only forgeries outside the gate.
        let inside = if with_inside { inside } else { Vec::new() };
        let forgeries: Vec<Forgery> = out.iter().map(|(f, _)| *f).chain(inside.iter().copied()).collect();
        let (rows, sim) = run(&s, scheme, &forgeries);
        let verdicts: Vec<(usize, Verdict)> =
            sim.inject_m2s.forged.iter().chain(&sim.inject_s2m.forged).copied().collect();
        prop_assert_eq!(verdicts.len(), forgeries.len());
        // Each forgery built outside the gate gets its verdict, unless an accepted one
        // of the same direction came before it and moved the gate's reference.
        for forged in [&sim.inject_m2s.forged, &sim.inject_s2m.forged] {
            let mut clean_so_far = true;
            for &(i, verdict) in forged {
                if let (Some((f, want)), true) = (out.get(i), clean_so_far) {
                    prop_assert_eq!(verdict, *want, "forgery {:?}", f);
                }
                clean_so_far &= verdict != Verdict::Accepted;
            }
        }
        // All dropped, and fewer than fault_after: no peer fault, no genuine sample lost (a
        // dropped forgery never becomes the freshest), and not one bit changed. (An
        // accepted one may: a plausible copy of the initial state stamped before anything
        // arrived makes the first genuine samples stale, then look like jumps.)
        if verdicts.iter().all(|&(_, v)| v != Verdict::Accepted) {
            prop_assert_eq!(sim.master_gate.faults() + sim.slave_gate.faults(), 0);
            prop_assert_eq!(sim.inject_m2s.genuine_dropped + sim.inject_s2m.genuine_dropped, 0);
            for (k, ((m, sl), (cm, cs))) in rows.iter().zip(&clean).enumerate() {
                prop_assert!(same(m, cm) && same(sl, cs), "step {} differs from the clean run", k);
            }
        }
    }
}

#[test]
fn the_forgery_of_issue_15_is_dropped_on_both_sides() {
    // One sample with the run's id, stamped 30 ms ahead, x = 1000, on each direction;
    // and the same stamp with a plausible x (only the time check can catch it).
    let s = short();
    let mut forgeries = Vec::new();
    for direction in [Direction::M2s, Direction::S2m] {
        for (t_ms, forged) in [(800, Forged::Position(1000.0)), (900, Forged::Ahead(30 * H))] {
            forgeries.push(Forgery { joint: 0, t_ns: t_ms * H, direction, forged, mode: Mode::Extra { after_ns: 0 } });
        }
    }
    let clean = run(&s, Scheme::PROPOSED, &[]).0;
    let (rows, sim) = run(&s, Scheme::PROPOSED, &forgeries);
    for inj in [&sim.inject_m2s.forged, &sim.inject_s2m.forged] {
        let v: Vec<Verdict> = inj.iter().map(|&(_, v)| v).collect();
        assert_eq!(v, [Verdict::Implausible, Verdict::Future]);
    }
    assert!(rows.iter().zip(&clean).all(|((m, sl), (cm, cs))| same(m, cm) && same(sl, cs)));
}

/// T* = 1 s, 0.1 s each way (as `safe_mode.rs`), 12 s.
fn blackout_like() -> Scenario {
    from_toml(
        "duration_s = 12.0\n[delay]\nbound_s = 1.0\nm2s = { kind = \"constant\", delay_s = 0.1 }\ns2m = { kind = \"constant\", delay_s = 0.1 }\n",
    )
}

#[test]
fn a_sustained_forgery_is_a_peer_fault_and_the_run_recovers() {
    let s = blackout_like();
    // Every master sample delivered to the slave from 3 s to 4 s says x = 10000 rad,
    // then, in another run, every slave sample to the master has v = 100 rad/s.
    for (direction, forged) in [(Direction::M2s, Forged::Position(1e4)), (Direction::S2m, Forged::Velocity(100.0))] {
        let forgeries: Vec<Forgery> =
            (3000..4000).map(|ms| Forgery { joint: 0, t_ns: ms * H, direction, forged, mode: Mode::Replace }).collect();
        let clean = run(&s, Scheme::PROPOSED, &[]).0;
        let mut sim = Simulator::with_forgeries(&s, Scheme::PROPOSED, &forgeries);
        let (mut enter, mut leave) = ([None; 2], [None; 2]);
        let (mut gap_after, mut hold) = (0.0f64, (0.0f64, None));
        for k in 0..=s.steps() {
            let r = sim.step();
            let t = k * H;
            for (i, tel) in [r.master, r.slave].iter().enumerate() {
                assert!(tel.x.is_finite() && tel.x.abs() < 2.0, "t = {t}: {tel:?}");
                if tel.safe && enter[i].is_none() {
                    enter[i] = Some(t);
                }
                if !tel.safe && enter[i].is_some() && leave[i].is_none() {
                    leave[i] = Some(t);
                }
            }
            // A slave in safe mode holds its position.
            if r.slave.safe && leave[1].is_none() {
                let h = *hold.1.get_or_insert(r.slave.x);
                hold.0 = hold.0.max((r.slave.x - h).abs());
            }
            if leave.iter().all(Option::is_some) {
                for (a, b) in sim.master().law_state().iter().zip(sim.slave().law_state()) {
                    gap_after = gap_after.max((a - b).abs());
                }
            }
        }
        let (receiver_gate, other_gate, forged, genuine_dropped) = match direction {
            Direction::M2s => {
                (&sim.slave_gate, &sim.master_gate, &sim.inject_m2s.forged, sim.inject_m2s.genuine_dropped)
            }
            Direction::S2m => {
                (&sim.master_gate, &sim.slave_gate, &sim.inject_s2m.forged, sim.inject_s2m.genuine_dropped)
            }
        };
        let r = if direction == Direction::M2s { 1 } else { 0 };
        eprintln!(
            "{direction:?} forged 3-4 s: {} samples forged; enter {:?} s, leave {:?} s, copies after {gap_after:e}, hold drift {:e}",
            forged.len(),
            enter.map(|e| e.map(|t| t as f64 * 1e-9)),
            leave.map(|e| e.map(|t| t as f64 * 1e-9)),
            hold.0
        );
        assert_eq!(forged.len(), 1000);
        assert!(forged.iter().all(|&(_, v)| v == Verdict::Implausible));
        assert_eq!((receiver_gate.faults(), other_gate.faults()), (1, 0));
        assert_eq!(genuine_dropped, 0, "no genuine sample was dropped");
        // Safe mode from the tenth forged sample on (fault_after = 10): 3.009 s.
        assert_eq!(enter[r], Some(3 * S + 9 * H), "the receiver enters safe mode at the tenth forgery");
        // Both resume together after the forgery ends, copies identical from then on.
        assert!(leave[0].is_some() && leave[0] == leave[1], "resume {leave:?}");
        let resume = leave[0].unwrap();
        assert!(resume > 4 * S && resume < 8 * S, "resumed at {resume}");
        assert_eq!(gap_after, 0.0);
        // (A spring-damper around the position at entry: it stops within millimetres.)
        assert!(hold.0 < 0.02, "the slave held within {} rad", hold.0);
        // And the run comes back to the clean one.
        let (end, last) = (clean.last().unwrap(), (sim.master().telemetry()[0], sim.slave().telemetry()[0]));
        for (what, got, want) in [("master", last.0.x, end.0.x), ("slave", last.1.x, end.1.x)] {
            assert!((got - want).abs() < 0.05, "{what} at the end {got} vs {want} in the clean run");
        }
    }
}
