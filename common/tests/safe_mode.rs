//! Safe mode and re-alignment on the simulator: blackouts of one or both
//! directions and a side that crashes and restarts, under both predictive schemes (the
//! paper's and the one with passivity control, whose samples carry the copies only in
//! safe mode). Each side enters safe mode once its freshest sample is older than the
//! delay bound T*, stays in it until the master has re-aligned the two predictor copies
//! (`common::align`), and from then on the copies are bit-identical again.

use common::node::Telemetry;
use common::role::Role;
use common::scenario::Scenario;
use common::scheme::Scheme;
use common::sim::{simulate_target, VirtualChannel};
use std::ops::Range;
use std::path::Path;

const S: i64 = 1_000_000_000;
const H: i64 = 1_000_000;
const BOUND: i64 = S;
const NONE: Range<i64> = 0..0;

/// What goes wrong, in run time (ns): directions that deliver nothing, and sides that
/// are down (not stepping, not sending) and then restart with their last position.
#[derive(Clone)]
struct Faults {
    m2s_dark: Range<i64>,
    s2m_dark: Range<i64>,
    master_down: Range<i64>,
    slave_down: Range<i64>,
}

#[derive(Debug)]
struct Outcome {
    /// Per side (master, slave): first safe step, first step out of safe mode after it.
    enter: [Option<i64>; 2],
    leave: [Option<i64>; 2],
    epochs: [u32; 2],
    /// Largest difference between the copies before the fault and from the re-alignment on.
    gap_before: f64,
    gap_after: f64,
    /// Largest |xs - x_hold| while the slave was in safe mode.
    hold_drift: f64,
    /// Largest |xm - xm_target| over the last three seconds.
    late_error: f64,
}

fn scenario() -> Scenario {
    Scenario::from_toml(
        "duration_s = 16.0\n[delay]\nbound_s = 1.0\nm2s = { kind = \"constant\", delay_s = 0.1 }\ns2m = { kind = \"constant\", delay_s = 0.1 }\n",
        "blackout.toml",
        Path::new("."),
        "blackout",
    )
    .unwrap()
}

/// The schemes whose predictor copies are re-aligned.
const ALIGNING: [Scheme; 2] = [Scheme::PROPOSED, Scheme::PROPOSED_PASSIVE];

/// The predictor copies of a side's law state (`zmhat1..4, zshat1..2` first).
const COPIES: usize = 6;

fn run(scheme: Scheme, f: &Faults) -> Outcome {
    let s = scenario();
    let setup = s.node_setup(scheme);
    let (mut master, mut slave) =
        (scheme.node(Role::Master, setup.clone(), None), scheme.node(Role::Slave, setup.clone(), None));
    let (mut m2s, mut s2m) = (VirtualChannel::new(s.delay_m2s.clone()), VirtualChannel::new(s.delay_s2m.clone()));
    let (mut to_m, mut to_s) = (Vec::new(), Vec::new());
    let target = simulate_target(&s, 0);
    let fault_start = [&f.m2s_dark, &f.s2m_dark, &f.master_down, &f.slave_down]
        .iter()
        .filter(|r| !r.is_empty())
        .map(|r| r.start)
        .min()
        .expect("a fault");
    let mut o = Outcome {
        enter: [None; 2],
        leave: [None; 2],
        epochs: [0; 2],
        gap_before: 0.0,
        gap_after: 0.0,
        hold_drift: 0.0,
        late_error: 0.0,
    };
    let mut hold = None;
    let (mut mt, mut st) = (Telemetry::default(), Telemetry::default());
    for k in 0..=s.steps() {
        let t = k * H;
        s2m.deliver(t, &mut to_m);
        m2s.deliver(t, &mut to_s);
        // A restart: a new node, at rest where the old one was last recorded.
        if t == f.master_down.end && !f.master_down.is_empty() {
            master = scheme.node(Role::Master, setup.clone(), Some(&[mt.x]));
        }
        if t == f.slave_down.end && !f.slave_down.is_empty() {
            slave = scheme.node(Role::Slave, setup.clone(), Some(&[st.x]));
        }
        let master_up = !f.master_down.contains(&t);
        let slave_up = !f.slave_down.contains(&t);
        if master_up {
            let ms = master.step(t, &to_m);
            mt = master.telemetry()[0];
            if !f.m2s_dark.contains(&t) {
                m2s.send(ms.stamp_ns, ms);
            }
        }
        if slave_up {
            let ss = slave.step(t, &to_s);
            st = slave.telemetry()[0];
            if !f.s2m_dark.contains(&t) {
                s2m.send(ss.stamp_ns, ss);
            }
        }
        for v in [mt.x, mt.v, mt.u, st.x, st.v, st.u, mt.xmhat, st.xshat] {
            assert!(v.is_finite() && v.abs() < 100.0, "t = {t}: {mt:?} {st:?}");
        }
        for (i, (safe, up)) in [(mt.safe, master_up), (st.safe, slave_up)].into_iter().enumerate() {
            if up && safe && o.enter[i].is_none() {
                o.enter[i] = Some(t);
            }
            if up && !safe && o.enter[i].is_some() && o.leave[i].is_none() {
                o.leave[i] = Some(t);
            }
        }
        if mt.safe && master_up {
            // No force reflection: um is the master's own impedance only.
            let p = s.models().params;
            let own = -p.alpha * mt.force - p.bm * mt.v - p.km * mt.x;
            assert!((mt.u - own).abs() < 1e-9, "t = {t}: um {} vs {own}", mt.u);
        }
        if st.safe && slave_up {
            let h0 = *hold.get_or_insert(st.x);
            o.hold_drift = o.hold_drift.max((st.x - h0).abs());
        } else {
            hold = None;
        }
        if master_up && slave_up {
            let (zm, zs) = (master.law_state(), slave.law_state());
            let gap = zm.iter().zip(&zs).take(COPIES).map(|(x, y)| (x - y).abs()).fold(0.0, f64::max);
            if t < fault_start {
                o.gap_before = o.gap_before.max(gap);
            }
            // `law_state()` is the state for the next step: compare from the step after R.
            if o.leave[0].is_some_and(|r| t >= r) && o.leave[1].is_some_and(|r| t >= r) {
                o.gap_after = o.gap_after.max(gap);
            }
        }
        if t >= s.steps() * H - 3 * S {
            o.late_error = o.late_error.max((mt.x - target[k as usize].xm).abs());
        }
    }
    o.epochs = [mt.epoch, st.epoch];
    eprintln!("{scheme}: {o:?}");
    o
}

/// Both sides leave safe mode together at the resume time, re-aligned, and behave.
fn assert_realigned(o: &Outcome, outage_end: i64) {
    let (m, s) = (o.leave[0].expect("master left safe mode"), o.leave[1].expect("slave left safe mode"));
    assert_eq!(m, s, "both sides resume at the same step");
    // The proposal follows the first fresh sample; it resumes 3 T* + 50 ms later.
    assert!(m > outage_end && m <= outage_end + 4 * BOUND, "resumed at {m}");
    assert!(o.epochs[0] >= 1 && o.epochs[0] == o.epochs[1], "epochs {:?}", o.epochs);
    assert_eq!(o.gap_before, 0.0, "copies before the fault");
    assert_eq!(o.gap_after, 0.0, "copies after the re-alignment are identical");
    assert!(o.hold_drift < 1e-3, "the slave held its position to {} rad", o.hold_drift);
    assert!(o.late_error < 0.05, "master error {} at the end", o.late_error);
}

#[test]
fn a_blackout_of_both_directions_enters_within_the_bound_and_recovers_realigned() {
    for scheme in ALIGNING {
        let o = run(
            scheme,
            &Faults { m2s_dark: 5 * S..8 * S, s2m_dark: 5 * S..8 * S, master_down: NONE, slave_down: NONE },
        );
        // The last fresh sample is stamped just before the blackout; safe mode starts once
        // its age passes T*: within T* plus a few steps of its stamp.
        let last_stamp = 5 * S - H;
        for (i, side) in ["master", "slave"].into_iter().enumerate() {
            let latency = o.enter[i].expect("entered") - last_stamp;
            eprintln!("{side}: safe mode {:.3} s after its freshest sample's stamp (T* = 1 s)", latency as f64 * 1e-9);
            assert!(latency > BOUND && latency <= BOUND + 3 * H, "{scheme}, {side}: latency {latency} ns");
        }
        assert_realigned(&o, 8 * S);
    }
}

#[test]
fn a_one_way_outage_puts_both_sides_in_safe_mode_and_realigns_the_copies() {
    let outages = [("m2s", 5 * S..8 * S, NONE), ("s2m", NONE, 5 * S..8 * S)];
    for (scheme, (name, m2s_dark, s2m_dark)) in ALIGNING.into_iter().flat_map(|s| outages.clone().map(|o| (s, o))) {
        eprintln!("{scheme}, outage of {name}:");
        let o = run(scheme, &Faults { m2s_dark, s2m_dark, master_down: NONE, slave_down: NONE });
        // The side whose incoming direction is dark enters within the bound; the other
        // follows when the proposal starts (at once for the master, whose slave reports
        // safe mode; or on the master's proposal for the slave).
        let blind = if name == "m2s" { 1 } else { 0 };
        let latency = o.enter[blind].expect("entered") - (5 * S - H);
        assert!(latency > BOUND && latency <= BOUND + 3 * H, "{name}: latency {latency} ns");
        assert!(o.enter[1 - blind].is_some(), "{name}: the other side stood still too");
        assert_realigned(&o, 8 * S);
    }
}

#[test]
fn a_side_that_crashes_and_restarts_is_brought_back_into_the_same_state() {
    let downs = [("slave", NONE, 5 * S..7 * S), ("master", 5 * S..7 * S, NONE)];
    for (scheme, (name, master_down, slave_down)) in ALIGNING.into_iter().flat_map(|s| downs.clone().map(|d| (s, d))) {
        eprintln!("{scheme}, {name} down from 5 s to 7 s:");
        let o = run(scheme, &Faults { m2s_dark: NONE, s2m_dark: NONE, master_down, slave_down });
        let survivor = if name == "slave" { 0 } else { 1 };
        let latency = o.enter[survivor].expect("the survivor entered safe mode") - (5 * S - H);
        assert!(latency > BOUND && latency <= BOUND + 3 * H, "{name}: latency {latency} ns");
        assert_realigned(&o, 7 * S);
    }
}
