//! The plausibility gate: what a side checks in every received sample before its node
//! may use it. A sample that passed the wire checks (version, length, finite numbers,
//! the run's id) can still be impossible: a forged packet, a faulty or misconfigured
//! peer, a bit error the transport did not catch. The gate drops, and counts, every
//! sample that says something no genuine sample of the run can say:
//!
//! 1. **Limits** ([`SideLimits`], the scenario's `[limits]`): `|x|`, `|v|` and `|force|`
//!    of the sender's plant beyond its physical limits ([`Verdict::Implausible`]).
//! 2. **Time**: a stamp ahead of the receiver's clock by more than the clock offset bound
//!    plus a margin ([`Verdict::Future`]). Stamps and receive times are on the master's
//!    clock, so a genuine sample's stamp is never later than its arrival, up to the
//!    clocks' errors: the receiver's own bound (known at every step) and the sender's
//!    (within the margin). A stamp before the run's start, or older than the history
//!    horizon, is [`Verdict::Old`].
//! 3. **Freshness**: not fresher than the freshest sample accepted ([`Verdict::Stale`]):
//!    late, duplicated or reordered. This comes after the time check, so a forged future
//!    stamp never becomes the freshest and never makes later genuine samples stale.
//! 4. **Continuity**: the previous accepted sample, advanced by its velocity over the
//!    stamp gap `dt`, must agree with the position within what the acceleration limit
//!    allows, `|x - x0 - v0 dt| <= a_max dt^2 / 2 + tol_x`, and the velocity within
//!    `|v - v0| <= a_max dt + tol_v` ([`Verdict::Jump`]). For any trajectory whose
//!    acceleration stays within `a_max` both hold exactly (Taylor with the integral
//!    remainder), so a genuine sample passes whatever the gap.
//!
//! **Peer fault.** `fault_after` limit, time or continuity rejections in a row, with no
//! accepted sample between, mean that the peer (or whatever speaks for it) is not to be
//! trusted: [`Gate::peer_fault`] turns on and the shell tells the node, which treats it
//! exactly like a stale link (safe mode; under the proposed scheme latched until the
//! copies are re-aligned, [`crate::align`]). It turns off after `fault_after` accepted
//! samples in a row. Stale and old samples count for neither: reordering and late
//! arrivals are a channel's normal behaviour.
//!
//! What the gate cannot see: a forged sample that is plausible in every respect (within
//! the limits, continuous with the last accepted one over its stamp gap, not ahead of
//! the clock). After a gap `dt` any state within `a_max dt^2 / 2` is reachable, so a
//! consistent lie is physically indistinguishable from the truth, and an accepted
//! forgery with a fresh stamp makes the genuine samples stamped before it stale;
//! authentication and access control keep such senders off the links.
//!
//! The gate is sans-IO: [`Gate::judge`] takes the sample, its receive time and the
//! receiver's clock offset bound, and the real-time side, the simulator and replay all
//! run this one function in arrival order, so a run with forgeries replays exactly. The
//! scenario's `[limits]` section ([`LimitsSection`]) is read and checked here too.

use crate::error::FieldError;
use crate::role::Role;
use crate::sample::{PerJoint, Sample};
use serde::Deserialize;

/// The physical limits of one side's plant and of the force it reports (`Fhext` from
/// the master, `Fe` from the slave).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SideLimits {
    /// Largest `|x|` (rad).
    pub position_rad: f64,
    /// Largest `|v|` (rad/s).
    pub velocity_rad_s: f64,
    /// Largest `|force|` (N m).
    pub force_n: f64,
    /// Largest `|dv/dt|` (rad/s²), for the continuity check.
    pub acceleration_rad_s2: f64,
}

impl SideLimits {
    /// The default limits, for the paper's plants: 10 rad, 20 rad/s, 50 N m and
    /// 1000 rad/s², well beyond anything a genuine run of the paper's plants reaches,
    /// so that they reject only impossible samples (the margins are in the book,
    /// reliability).
    pub const PAPER: SideLimits =
        SideLimits { position_rad: 10.0, velocity_rad_s: 20.0, force_n: 50.0, acceleration_rad_s2: 1000.0 };
}

/// Everything the gate is built from (the scenario's `[limits]`).
#[derive(Debug, Clone, PartialEq)]
pub struct Limits {
    /// The limits of the master's signals (checked by the slave) and of the slave's
    /// (checked by the master), one per joint in joint order.
    pub master: PerJoint<SideLimits>,
    pub slave: PerJoint<SideLimits>,
    /// Added to `a_max dt^2 / 2` in the position continuity check (rad).
    pub jump_tolerance_rad: f64,
    /// Added to `a_max dt` in the velocity continuity check (rad/s).
    pub jump_tolerance_rad_s: f64,
    /// How far a stamp may be ahead of the receiver's clock beyond the receiver's clock
    /// offset bound: the sender's offset bound, the slew of the applied offset, and
    /// rounding.
    pub stamp_margin_ns: i64,
    /// Rejections in a row that make a peer fault, and accepted samples in a row that
    /// end it.
    pub fault_after: u32,
}

impl Default for Limits {
    /// [`SideLimits::PAPER`] for both sides; continuity tolerances of 10 mrad and
    /// 0.1 rad/s (a genuine sample needs none: they only absorb rounding), a stamp
    /// margin of 5 ms, a peer fault after 10 in a row.
    fn default() -> Self {
        Self {
            master: smallvec::smallvec![SideLimits::PAPER],
            slave: smallvec::smallvec![SideLimits::PAPER],
            jump_tolerance_rad: 0.01,
            jump_tolerance_rad_s: 0.1,
            stamp_margin_ns: 5_000_000,
            fault_after: 10,
        }
    }
}

/// Per-side overrides in `[limits]` (`master = { .. }`, `slave = { .. }`): any of the
/// four physical limits, the others taken from the shared ones.
#[derive(Debug, Clone, Copy, Deserialize, PartialEq, Default)]
#[serde(deny_unknown_fields)]
pub struct SideLimitsSpec {
    pub position_rad: Option<f64>,
    pub velocity_rad_s: Option<f64>,
    pub force_n: Option<f64>,
    pub acceleration_rad_s2: Option<f64>,
}

/// The scenario's `[limits]` as written: the shared physical limits apply to both
/// sides unless `master` or `slave` override them; the defaults are [`Limits::default`].
#[derive(Debug, Clone, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct LimitsSection {
    /// Largest `|x|` (rad), `|v|` (rad/s), `|force|` (N m, `Fhext` or `Fe`) a sample may
    /// carry, and largest `|dv/dt|` (rad/s²) for the continuity check.
    pub position_rad: f64,
    pub velocity_rad_s: f64,
    pub force_n: f64,
    pub acceleration_rad_s2: f64,
    /// Added to what the acceleration limit allows over a stamp gap (rad, rad/s).
    pub jump_tolerance_rad: f64,
    pub jump_tolerance_rad_s: f64,
    /// How far a stamp may be ahead of the receiver's clock beyond its offset bound (s).
    pub stamp_margin_s: f64,
    /// Implausible samples in a row that make a peer fault (safe mode), and accepted
    /// ones in a row that end it.
    pub fault_after: u32,
    pub master: SideLimitsSpec,
    pub slave: SideLimitsSpec,
}

impl Default for LimitsSection {
    fn default() -> Self {
        let l = Limits::default();
        Self {
            position_rad: SideLimits::PAPER.position_rad,
            velocity_rad_s: SideLimits::PAPER.velocity_rad_s,
            force_n: SideLimits::PAPER.force_n,
            acceleration_rad_s2: SideLimits::PAPER.acceleration_rad_s2,
            jump_tolerance_rad: l.jump_tolerance_rad,
            jump_tolerance_rad_s: l.jump_tolerance_rad_s,
            stamp_margin_s: l.stamp_margin_ns as f64 * 1e-9,
            fault_after: l.fault_after,
            master: SideLimitsSpec::default(),
            slave: SideLimitsSpec::default(),
        }
    }
}

impl LimitsSection {
    /// The limits, checked; an error names the field (`limits.slave.force_n`).
    pub fn validate(&self) -> Result<Limits, FieldError> {
        let positive = |field: String, v: f64| {
            if v.is_finite() && v > 0.0 {
                Ok(v)
            } else {
                Err(FieldError::new(field, format!("must be positive, got {v}")))
            }
        };
        let non_negative = |field: &str, v: f64| {
            if v.is_finite() && v >= 0.0 {
                Ok(v)
            } else {
                Err(FieldError::new(field, format!("must not be negative, got {v}")))
            }
        };
        let side = |name: &str, o: &SideLimitsSpec| -> Result<SideLimits, FieldError> {
            let pick = |field: &str, own: Option<f64>, shared: f64| match own {
                Some(v) => positive(format!("limits.{name}.{field}"), v),
                None => positive(format!("limits.{field}"), shared),
            };
            Ok(SideLimits {
                position_rad: pick("position_rad", o.position_rad, self.position_rad)?,
                velocity_rad_s: pick("velocity_rad_s", o.velocity_rad_s, self.velocity_rad_s)?,
                force_n: pick("force_n", o.force_n, self.force_n)?,
                acceleration_rad_s2: pick("acceleration_rad_s2", o.acceleration_rad_s2, self.acceleration_rad_s2)?,
            })
        };
        if self.fault_after == 0 {
            return Err(FieldError::new("limits.fault_after", "must be at least 1"));
        }
        let margin_s = non_negative("limits.stamp_margin_s", self.stamp_margin_s)?;
        if margin_s > 1.0 {
            return Err(FieldError::new("limits.stamp_margin_s", format!("must be at most 1 s, got {margin_s}")));
        }
        Ok(Limits {
            master: smallvec::smallvec![side("master", &self.master)?],
            slave: smallvec::smallvec![side("slave", &self.slave)?],
            jump_tolerance_rad: non_negative("limits.jump_tolerance_rad", self.jump_tolerance_rad)?,
            jump_tolerance_rad_s: non_negative("limits.jump_tolerance_rad_s", self.jump_tolerance_rad_s)?,
            stamp_margin_ns: (margin_s * 1e9).round() as i64,
            fault_after: self.fault_after,
        })
    }
}

/// The gate's decision on one sample.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Verdict {
    /// Given to the node.
    Accepted,
    /// Outside the sender's physical limits (counted in `dropped_implausible`).
    Implausible,
    /// Inconsistent with the previous accepted sample (`dropped_jump`).
    Jump,
    /// Stamped ahead of the receiver's clock beyond its bound (`dropped_bad_stamp`).
    Future,
    /// Stamped before the start or older than the history horizon (`dropped_bad_stamp`).
    Old,
    /// Not fresher than the freshest accepted sample (`dropped_stale`).
    Stale,
}

impl Verdict {
    pub const ALL: [Verdict; 6] =
        [Verdict::Accepted, Verdict::Implausible, Verdict::Jump, Verdict::Future, Verdict::Old, Verdict::Stale];

    /// The name in the inbox's `verdict` column.
    pub fn name(self) -> &'static str {
        match self {
            Verdict::Accepted => "accepted",
            Verdict::Implausible => "implausible",
            Verdict::Jump => "jump",
            Verdict::Future => "future",
            Verdict::Old => "old",
            Verdict::Stale => "stale",
        }
    }

    pub fn from_name(name: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|v| v.name() == name)
    }

    /// Impossible for a genuine sample: counts towards a peer fault.
    pub fn is_forgery(self) -> bool {
        matches!(self, Verdict::Implausible | Verdict::Jump | Verdict::Future)
    }
}

/// The verdict on an external operator force (`operator/force`, master only), one
/// force per joint: a force of another joint count, or one beyond its joint's force
/// limit, is [`Verdict::Implausible`] and not applied. Forces carry no stamp and no
/// state to be continuous with, so this is the only check.
pub fn judge_forces(limits: &Limits, force_n: &[f64]) -> Verdict {
    let within = |(l, f): (&SideLimits, &f64)| f.abs() <= l.force_n;
    if force_n.len() == limits.master.len() && limits.master.iter().zip(force_n).all(within) {
        Verdict::Accepted
    } else {
        Verdict::Implausible
    }
}

/// One receiver's gate for the samples of its peer (see the module documentation).
#[derive(Debug, Clone)]
pub struct Gate {
    /// The sender's limits, one per joint: a sample of another joint count is
    /// implausible.
    limits: PerJoint<SideLimits>,
    tolerance_rad: f64,
    tolerance_rad_s: f64,
    margin_ns: i64,
    horizon_ns: i64,
    fault_after: u32,
    /// The freshest accepted sample.
    last: Option<Sample>,
    /// The joint that made the last judged sample implausible or a jump (`None`: it was
    /// accepted, judged for something else, or had the wrong joint count).
    culprit: Option<usize>,
    rejected_in_row: u32,
    accepted_in_row: u32,
    fault: bool,
    faults: u64,
}

impl Gate {
    /// The gate of the side that receives the samples of side `from` (the master's, or
    /// else the slave's); `horizon_ns` is how old a sample may be
    /// (`NodeSetup::horizon_ns`).
    pub fn new(limits: &Limits, from: Role, horizon_ns: i64) -> Self {
        Self {
            limits: if from == Role::Master { limits.master.clone() } else { limits.slave.clone() },
            tolerance_rad: limits.jump_tolerance_rad,
            tolerance_rad_s: limits.jump_tolerance_rad_s,
            margin_ns: limits.stamp_margin_ns,
            horizon_ns,
            fault_after: limits.fault_after.max(1),
            last: None,
            culprit: None,
            rejected_in_row: 0,
            accepted_in_row: 0,
            fault: false,
            faults: 0,
        }
    }

    /// Judges one sample received at `recv_ns` (run time on the master's clock) by a
    /// receiver whose clock offset bound is `clock_err_ns` (0 on the master). Samples
    /// must be judged in arrival order; an accepted one becomes the reference for the
    /// next.
    pub fn judge(&mut self, r: &Sample, recv_ns: i64, clock_err_ns: i64) -> Verdict {
        let (verdict, culprit) = self.verdict(r, recv_ns, clock_err_ns);
        self.culprit = culprit;
        match verdict {
            Verdict::Accepted => {
                self.last = Some(r.clone());
                self.rejected_in_row = 0;
                self.accepted_in_row = self.accepted_in_row.saturating_add(1);
                if self.fault && self.accepted_in_row >= self.fault_after {
                    self.fault = false;
                }
            }
            v if v.is_forgery() => {
                self.accepted_in_row = 0;
                self.rejected_in_row = self.rejected_in_row.saturating_add(1);
                if !self.fault && self.rejected_in_row >= self.fault_after {
                    self.fault = true;
                    self.faults += 1;
                }
            }
            _ => {}
        }
        verdict
    }

    /// The verdict on `r`, and the joint that decided it when one did.
    fn verdict(&self, r: &Sample, recv_ns: i64, clock_err_ns: i64) -> (Verdict, Option<usize>) {
        if r.joints.len() != self.limits.len() {
            return (Verdict::Implausible, None);
        }
        // Written so that NaN fails too.
        let within = |value: f64, limit: f64| value.abs() <= limit;
        for (j, (q, l)) in r.joints.iter().zip(&self.limits).enumerate() {
            if !(within(q.x, l.position_rad) && within(q.v, l.velocity_rad_s) && within(q.force, l.force_n)) {
                return (Verdict::Implausible, Some(j));
            }
        }
        if r.stamp_ns > recv_ns.saturating_add(clock_err_ns.max(0)).saturating_add(self.margin_ns) {
            return (Verdict::Future, None);
        }
        if r.stamp_ns < 0 || r.stamp_ns < recv_ns.saturating_sub(self.horizon_ns) {
            return (Verdict::Old, None);
        }
        let Some(p) = &self.last else { return (Verdict::Accepted, None) };
        if r.stamp_ns <= p.stamp_ns {
            return (Verdict::Stale, None);
        }
        let dt = (r.stamp_ns - p.stamp_ns) as f64 * 1e-9;
        for (j, ((q, p), l)) in r.joints.iter().zip(&p.joints).zip(&self.limits).enumerate() {
            let a = l.acceleration_rad_s2;
            let position_ok = within(q.x - p.x - p.v * dt, 0.5 * a * dt * dt + self.tolerance_rad);
            let velocity_ok = within(q.v - p.v, a * dt + self.tolerance_rad_s);
            if !(position_ok && velocity_ok) {
                return (Verdict::Jump, Some(j));
            }
        }
        (Verdict::Accepted, None)
    }

    /// The joint (from 0) whose values made the last judged sample implausible or a
    /// jump; `None` when it was accepted, rejected for its stamp, or carried another
    /// joint count than the run's.
    pub fn culprit(&self) -> Option<usize> {
        self.culprit
    }

    /// The peer is at fault: the node must treat its link as stale (safe mode).
    pub fn peer_fault(&self) -> bool {
        self.fault
    }

    /// How often a peer fault began.
    pub fn faults(&self) -> u64 {
        self.faults
    }

    /// The freshest accepted sample.
    pub fn freshest(&self) -> Option<&Sample> {
        self.last.as_ref()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const MS: i64 = 1_000_000;
    const HORIZON: i64 = 1_250 * MS;

    fn gate() -> Gate {
        Gate::new(&Limits::default(), Role::Master, HORIZON)
    }

    fn at(stamp_ns: i64, x: f64, v: f64) -> Sample {
        reading(stamp_ns, x, v, 0.0)
    }

    fn reading(stamp_ns: i64, x: f64, v: f64, force: f64) -> Sample {
        let joint = crate::sample::JointSample { x, v, force, words: [0.0; 6] };
        Sample {
            run_id: 0,
            seq: 0,
            stamp_ns,
            delay_in_ns: -1,
            sync: Default::default(),
            joints: smallvec::smallvec![joint],
        }
    }

    #[test]
    fn values_beyond_the_limits_are_implausible_and_the_limits_themselves_pass() {
        for (r, want) in [
            (reading(0, 10.0, -20.0, 50.0), Verdict::Accepted),
            (reading(0, 10.000001, 0.0, 0.0), Verdict::Implausible),
            (reading(0, 0.0, -20.000001, 0.0), Verdict::Implausible),
            (reading(0, 0.0, 0.0, 50.000001), Verdict::Implausible),
            (reading(0, f64::NAN, 0.0, 0.0), Verdict::Implausible),
            (reading(0, 0.0, f64::INFINITY, 0.0), Verdict::Implausible),
        ] {
            assert_eq!(gate().judge(&r, 400 * MS, 0), want, "{r:?}");
        }
        // Per side: the slave's gate reads the master's limits, the master's the slave's.
        let l = Limits {
            slave: smallvec::smallvec![SideLimits { position_rad: 1.0, ..SideLimits::PAPER }],
            ..Limits::default()
        };
        assert_eq!(Gate::new(&l, Role::Master, HORIZON).judge(&at(0, 2.0, 0.0), 0, 0), Verdict::Accepted);
        assert_eq!(Gate::new(&l, Role::Slave, HORIZON).judge(&at(0, 2.0, 0.0), 0, 0), Verdict::Implausible);
        assert_eq!(judge_forces(&l, &[-50.0]), Verdict::Accepted);
        assert_eq!(judge_forces(&l, &[50.5]), Verdict::Implausible);
        assert_eq!(judge_forces(&l, &[1.0, 1.0]), Verdict::Implausible, "another joint count");
    }

    #[test]
    fn a_stamp_ahead_of_the_clock_beyond_its_bound_and_the_margin_is_impossible() {
        // Received at 1 s by a side whose offset bound is 0.2 ms: up to 1.0052 s is fine.
        let recv = 1_000 * MS;
        assert_eq!(gate().judge(&at(recv + 5_200_000, 0.1, 0.0), recv, 200_000), Verdict::Accepted);
        assert_eq!(gate().judge(&at(recv + 5_200_001, 0.1, 0.0), recv, 200_000), Verdict::Future);
        // A forgery 30 ms ahead, on the master (bound 0).
        assert_eq!(gate().judge(&at(recv + 30 * MS, 0.1, 0.0), recv, 0), Verdict::Future);
        // Before the start, or older than the horizon.
        assert_eq!(gate().judge(&at(-1, 0.1, 0.0), recv, 0), Verdict::Old);
        assert_eq!(gate().judge(&at(5_000 * MS - HORIZON - 1, 0.1, 0.0), 5_000 * MS, 0), Verdict::Old);
        assert_eq!(gate().judge(&at(5_000 * MS - HORIZON, 0.1, 0.0), 5_000 * MS, 0), Verdict::Accepted);
    }

    #[test]
    fn a_rejected_future_stamp_never_makes_genuine_samples_stale() {
        let mut g = gate();
        assert_eq!(g.judge(&at(600 * MS, 0.1, 0.0), 1_000 * MS, 0), Verdict::Accepted);
        assert_eq!(g.judge(&at(1_030 * MS, 0.1, 0.0), 1_000 * MS, 0), Verdict::Future);
        // The genuine samples that follow, stamped before the forgery, still pass.
        for k in 1..=30 {
            assert_eq!(g.judge(&at(600 * MS + k * MS, 0.1, 0.0), 1_000 * MS + k * MS, 0), Verdict::Accepted);
        }
        // Duplicates and reordered samples are stale; they do not count as forgeries.
        assert_eq!(g.judge(&at(630 * MS, 0.1, 0.0), 1_031 * MS, 0), Verdict::Stale);
        assert_eq!(g.judge(&at(629 * MS, 0.1, 0.0), 1_031 * MS, 0), Verdict::Stale);
        assert_eq!(g.freshest().map(|r| r.stamp_ns), Some(630 * MS));
    }

    #[test]
    fn continuity_allows_what_the_acceleration_limit_allows_over_the_stamp_gap() {
        // Previous: x = 0.1 rad, v = 2 rad/s. After 1 ms the prediction is 0.102 rad and
        // the envelope a dt^2 / 2 + tol = 1000 * 1e-6 / 2 + 0.01 = 0.0105 rad; the
        // velocity may move by a dt + tol = 1 + 0.1 = 1.1 rad/s.
        let next = |x: f64, v: f64| {
            let mut g = gate();
            assert_eq!(g.judge(&at(0, 0.1, 2.0), 500 * MS, 0), Verdict::Accepted);
            g.judge(&at(MS, x, v), 501 * MS, 0)
        };
        assert_eq!(next(0.102 + 0.0104, 2.0), Verdict::Accepted);
        assert_eq!(next(0.102 - 0.0104, 2.0), Verdict::Accepted);
        assert_eq!(next(0.102 + 0.0106, 2.0), Verdict::Jump);
        assert_eq!(next(0.102, 3.09), Verdict::Accepted);
        assert_eq!(next(0.102, 0.91), Verdict::Accepted);
        assert_eq!(next(0.102, 3.11), Verdict::Jump);
        // A forged jump: 0.5 rad against a real 0.1.
        assert_eq!(next(0.5, 2.0), Verdict::Jump);
        // After a gap of 1 s anything within the limits is reachable.
        let mut g = gate();
        g.judge(&at(0, 0.1, 2.0), 500 * MS, 0);
        assert_eq!(g.judge(&at(1_000 * MS, -9.0, 19.0), 1_500 * MS, 0), Verdict::Accepted);
    }

    #[test]
    fn ten_forgeries_in_a_row_are_a_peer_fault_until_ten_genuine_samples_in_a_row() {
        let mut g = gate();
        let mut k = 0i64;
        let mut genuine = |g: &mut Gate| {
            k += 1;
            g.judge(&at(k * MS, 0.1, 0.0), 400 * MS + k * MS, 0)
        };
        assert_eq!(genuine(&mut g), Verdict::Accepted);
        let forged = at(0, 1e4, 0.0);
        // Nine, a genuine one, nine more: no fault (not in a row); stale ones are neutral.
        for _ in 0..9 {
            g.judge(&forged, 500 * MS, 0);
        }
        genuine(&mut g);
        for _ in 0..9 {
            g.judge(&forged, 500 * MS, 0);
            g.judge(&at(0, 0.1, 0.0), 500 * MS, 0); // stale
        }
        assert!(!g.peer_fault());
        g.judge(&forged, 500 * MS, 0);
        assert!(g.peer_fault() && g.faults() == 1);
        // Nine genuine, a forgery: still at fault; then ten genuine end it.
        for _ in 0..9 {
            assert_eq!(genuine(&mut g), Verdict::Accepted);
        }
        g.judge(&forged, 500 * MS, 0);
        for i in 0..10 {
            assert!(g.peer_fault(), "after {i} genuine");
            genuine(&mut g);
        }
        assert!(!g.peer_fault() && g.faults() == 1);
    }

    #[test]
    fn the_limits_section_fills_each_side_from_the_shared_values() {
        let spec = LimitsSection {
            position_rad: 3.0,
            slave: SideLimitsSpec { position_rad: Some(2.0), force_n: Some(4.0), ..SideLimitsSpec::default() },
            ..LimitsSection::default()
        };
        let l = spec.validate().unwrap();
        assert_eq!(l.master.as_slice(), [SideLimits { position_rad: 3.0, ..SideLimits::PAPER }]);
        assert_eq!(l.slave.as_slice(), [SideLimits { position_rad: 2.0, force_n: 4.0, ..SideLimits::PAPER }]);
        assert_eq!(LimitsSection::default().validate(), Ok(Limits::default()));
    }

    #[test]
    fn verdict_names_round_trip() {
        for v in Verdict::ALL {
            assert_eq!(Verdict::from_name(v.name()), Some(v));
        }
        assert_eq!(Verdict::from_name("maybe"), None);
    }
}
