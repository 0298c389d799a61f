//! What a side's trace shows about a fault (a blackout, a crash, a router outage): when it
//! went safe, when both sides re-aligned, and that they are back on the fault-free
//! simulation's trajectory. Shared by the fault tests.

use common::output::SideRow;
use common::scenario::Scenario;

/// One loop step of the fault scenarios, s.
const STEP_S: f64 = 0.001;

/// The fault scenarios' delay bound T*, s: shorter than the paper's, with delays of
/// 0.2 + 0.1 sin t, so that a fault and the recovery fit in 10 s, while a stall of the
/// machine shorter than 0.45 s does not trip safe mode.
pub const BOUND_S: f64 = 0.75;

/// The fault scenarios: 10 s of the proposed scheme under that bound and those delays.
pub const SCENARIO: &str = "duration_s = 10.0
scheme = \"proposed\"
[delay]
bound_s = 0.75
m2s = { kind = \"sine\", mean_s = 0.2, amplitude_s = 0.1, omega_rad_s = 1.0 }
s2m = { kind = \"sine\", mean_s = 0.2, amplitude_s = 0.1, omega_rad_s = 1.0 }
";

/// What one side's trace shows about a fault that starts at `fault_s`.
#[derive(Debug)]
pub struct Episode {
    /// First safe step at or after the fault.
    pub enter_s: f64,
    /// The last step at which the epoch changed (the re-alignment), and the epoch.
    pub resume_s: f64,
    pub epoch: u32,
    /// Whether any step after the resume is in safe mode.
    pub safe_after: bool,
}

pub fn episode(rows: &[SideRow], fault_s: f64) -> Episode {
    for r in rows {
        for v in [r.t_s, r.x, r.v, r.force, r.u, r.xmhat, r.vmhat, r.xshat, r.vshat] {
            assert!(v.is_nan() || (v.is_finite() && v.abs() < 100.0), "t = {}: {r:?}", r.t_s);
        }
        assert!(r.x.abs() < 5.0, "bounded: {r:?}");
    }
    if let Some(r) = rows.iter().find(|r| r.t_s < fault_s && r.safe) {
        panic!("safe mode at t = {} s, before the fault: nothing arrived within T* (a stall of the machine?)", r.t_s);
    }
    let entry = rows.iter().find(|r| r.t_s >= fault_s && r.safe).expect("entered safe mode");
    let resume = rows.windows(2).rfind(|w| w[1].epoch != w[0].epoch).expect("re-aligned")[1];
    Episode {
        enter_s: entry.t_s,
        resume_s: resume.t_s,
        epoch: resume.epoch,
        safe_after: rows.iter().any(|r| r.t_s >= resume.t_s && r.safe),
    }
}

pub fn row_at(rows: &[SideRow], t_s: f64) -> SideRow {
    *rows.iter().find(|r| (r.t_s - t_s).abs() < STEP_S / 2.0).unwrap_or_else(|| panic!("no row at t = {t_s}"))
}

/// Both sides resume at the same step with bit-identical predictor copies, stay out of
/// safe mode after it, and track as the fault-free simulation does by the end.
pub fn assert_realigned(scenario: &Scenario, mr: &[SideRow], sr: &[SideRow], m: &Episode, sl: &Episode) {
    assert_eq!(m.resume_s, sl.resume_s, "both sides resume at the same step: {m:?} {sl:?}");
    assert_eq!(m.epoch, sl.epoch, "same epoch");
    assert!(!m.safe_after && !sl.safe_after, "out of safe mode after the resume: {m:?} {sl:?}");
    let (a, b) = (row_at(mr, m.resume_s), row_at(sr, sl.resume_s));
    assert_eq!((a.xmhat, a.xshat), (b.xmhat, b.xshat), "copies at the resume");
    // After the resume the copies are fed nearly the same numbers again: they differ by
    // what the two sides' measured delays differ by (jitter, and any stall of a loop),
    // as in a fault-free run. Reported, not asserted: it depends on the machine's load.
    let gap = mr
        .iter()
        .filter(|r| r.t_s >= m.resume_s)
        .filter_map(|r| sr.iter().find(|q| (q.t_s - r.t_s).abs() < STEP_S / 2.0).map(|q| (r, q)))
        .map(|(r, q)| (r.xmhat - q.xmhat).abs().max((r.xshat - q.xshat).abs()))
        .fold(0.0, f64::max);
    // Tracking against the fault-free simulation over the last second.
    let sim = common::sim::simulate(scenario, &[common::scheme::Scheme::PROPOSED]);
    let rows = sim.runs[0].rows();
    let late = |trace: &[SideRow], master: bool| {
        trace
            .iter()
            .filter(|r| r.t_s >= scenario.duration_s - 1.0)
            .map(|r| {
                let k = (r.t_s / STEP_S).round() as usize;
                (r.x - if master { rows[k].master.x } else { rows[k].slave.x }).abs()
            })
            .fold(0.0, f64::max)
    };
    let (em, es) = (late(mr, true), late(sr, false));
    eprintln!(
        "resumed at {:.3} s (epoch {}); copies identical there, largest gap after it {gap:.2e}; \
         |x - x_sim| over the last second: master {em:.4}, slave {es:.4}",
        m.resume_s, m.epoch
    );
    assert!(em < 0.05 && es < 0.05, "back on the fault-free trajectory: {em} {es}");
}
