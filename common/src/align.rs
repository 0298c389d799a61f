//! Re-aligning the duplicated predictor copies after an outage or a restart.
//!
//! The two copies of the predictor pair stay identical only while both sides feed them
//! the same numbers at the same steps. An outage of one direction, or a side that
//! crashes and restarts, breaks that: one side stands still in safe mode while the other
//! runs, or a fresh process starts from nothing. The scheme that brings them back:
//!
//! - A side that enters safe mode *latches* it: its predictors stand still (zero
//!   predicted velocities) until the copies are re-aligned, even if fresh samples return.
//!   A restarted side starts latched.
//! - The master coordinates. When it is latched, or the slave's samples (stamped after
//!   the last re-alignment) say the slave is in safe mode or at another epoch, it latches
//!   too and, once its own samples are fresh, proposes in every sample it sends: a new epoch, a resume time `R` on the step
//!   grid `3 T* + 50 ms` ahead, and the predictor state both copies will restart from:
//!   its own standing copies, or, when the master itself has restarted, the slave's
//!   (carried in the slave's samples): state transfer.
//! - Three messages, each within the delay bound `T*`: the slave accepts the newest
//!   proposal that reaches it more than `2 T*` before `R`, latches and says so in its
//!   samples; the master confirms it in its samples if the acceptance reaches it at
//!   least `T*` before `R`, and otherwise starts over with a new proposal then.
//! - At the step `R` a side that holds the confirmation (the master: that has confirmed)
//!   sets its copies to the proposed state and overwrites every stored prediction with
//!   that state's standing values (positions, zero velocities): from `R` on, every lookup
//!   `t - That` within the bound reads the same numbers on both sides, so the copies run
//!   identically again. It leaves safe mode at `R` unless its own samples are stale. A
//!   side without the confirmation stays latched, and the master proposes again.
//!
//! No finite exchange makes two sides agree over links that may fail at any moment; here
//! they disagree only if a link fails within the last `T*` before `R`. Then the slave's
//! next samples show safe mode or another epoch, and the master proposes again: every
//! disagreement is seen and repaired at a later resume time.

use serde::{Deserialize, Serialize};

/// What every sample says about its sender's predictor copies.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct SyncInfo {
    /// The epoch of the copies the sender runs: 0 from the start, one more at every
    /// re-alignment.
    pub epoch: u32,
    /// The sender is in safe mode (latched or stale).
    pub safe: bool,
    /// The proposal below is confirmed: from the master, it has seen the slave's
    /// acceptance in time; from the slave, it has seen the master's confirmation.
    pub confirmed: bool,
    /// From the master: the epoch it proposes (0: none). From the slave: the proposal
    /// it has accepted and will apply at `resume_ns` (0: none).
    pub proposal: u32,
    /// The step time at which the proposal applies (0 without one).
    pub resume_ns: i64,
    /// From the master with a proposal: the state both copies restart from. Otherwise
    /// the sender's own copies `(zmhat1..4, zshat1..2)` at the stamp.
    pub state: [f64; 6],
}

/// A re-alignment: at `resume_ns` both copies become `state` under epoch `epoch`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Proposal {
    pub epoch: u32,
    pub resume_ns: i64,
    pub state: [f64; 6],
}

/// How far ahead of the proposal its resume time lies: three delay bounds (proposal,
/// acceptance, confirmation) and a margin.
fn resume_lead_ns(delay_bound_ns: i64) -> i64 {
    3 * delay_bound_ns + 50_000_000
}

/// One side's part of the scheme (see the module documentation).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Alignment {
    /// The epoch of the copies this side runs.
    pub epoch: u32,
    /// In safe mode until the next re-alignment.
    pub latched: bool,
    /// The master's open proposal, or the one the slave has accepted, and whether it
    /// is confirmed.
    proposal: Option<(Proposal, bool)>,
    /// The resume time of the last re-alignment: the peer's samples stamped before it
    /// describe the copies as they were.
    aligned_at_ns: i64,
    /// Restarted and not re-aligned yet: the master adopts the slave's copies.
    rejoined: bool,
    /// The highest epoch the master has proposed.
    last_proposed: u32,
}

impl Alignment {
    /// A side that has just restarted mid-run: latched, nothing aligned.
    pub fn rejoined() -> Self {
        Self { latched: true, rejoined: true, ..Self::default() }
    }

    /// The proposal this side sends (master) or has accepted (slave).
    pub fn proposal(&self) -> Option<Proposal> {
        self.proposal.map(|(p, _)| p)
    }

    /// What this side's samples carry, with `own` its copies at the stamp.
    pub fn info(&self, safe: bool, own: [f64; 6]) -> SyncInfo {
        let (proposal, resume_ns, confirmed) = self.proposal.map_or((0, 0, false), |(p, c)| (p.epoch, p.resume_ns, c));
        SyncInfo { epoch: self.epoch, safe, confirmed, proposal, resume_ns, state: own }
    }

    fn apply(&mut self, p: Proposal, stale: bool) -> Proposal {
        self.epoch = p.epoch;
        self.latched = stale;
        self.aligned_at_ns = p.resume_ns;
        self.rejoined = false;
        p
    }

    /// The master at step `t_ns`: `stale` if its freshest sample is older than the
    /// bound, `peer` the freshest slave sample's stamp and sync info, `own` its copies.
    /// Returns the proposal to apply at this step, if any.
    pub fn master_step(
        &mut self,
        t_ns: i64,
        step_ns: i64,
        delay_bound_ns: i64,
        stale: bool,
        peer: Option<(i64, SyncInfo)>,
        own: [f64; 6],
    ) -> Option<Proposal> {
        if stale {
            self.latched = true;
        }
        if let Some((p, confirmed)) = self.proposal {
            if t_ns >= p.resume_ns {
                self.proposal = None;
                if confirmed {
                    return Some(self.apply(p, stale));
                }
            } else if confirmed {
                return None;
            } else if t_ns + delay_bound_ns <= p.resume_ns {
                if peer.is_some_and(|(_, s)| s.proposal == p.epoch) {
                    self.proposal = Some((p, true));
                }
                return None;
            } else {
                // Too late for a confirmation to reach the slave: start over.
                self.proposal = None;
            }
        }
        let current = peer.filter(|&(stamp, _)| stamp >= self.aligned_at_ns).map(|(_, s)| s);
        let out_of_step = current.is_some_and(|s| s.safe || s.epoch != self.epoch);
        if !(self.latched || out_of_step) {
            return None;
        }
        self.latched = true;
        if stale {
            // No acceptance could come back: propose once the slave is heard again.
            return None;
        }
        let state = match (self.rejoined, peer) {
            (false, _) => own,
            (true, Some((_, s))) => s.state,
            // Restarted, and nothing from the slave yet: wait for its copies.
            (true, None) => return None,
        };
        let seen = peer.map_or(0, |(_, s)| s.epoch.max(s.proposal));
        let epoch = self.epoch.max(self.last_proposed).max(seen) + 1;
        self.last_proposed = epoch;
        let at = t_ns + resume_lead_ns(delay_bound_ns);
        let resume_ns = (at + step_ns - 1).div_euclid(step_ns) * step_ns;
        self.proposal = Some((Proposal { epoch, resume_ns, state }, false));
        None
    }

    /// The slave at step `t_ns`, with `master` the freshest master sample's sync info.
    /// Returns the proposal to apply at this step, if any.
    pub fn slave_step(
        &mut self,
        t_ns: i64,
        delay_bound_ns: i64,
        stale: bool,
        master: Option<SyncInfo>,
    ) -> Option<Proposal> {
        if stale {
            self.latched = true;
        }
        if let Some(q) = master {
            let newer = self.proposal.is_none_or(|(p, _)| q.proposal > p.epoch);
            if q.proposal > self.epoch && q.resume_ns > t_ns + 2 * delay_bound_ns && newer {
                self.proposal = Some((Proposal { epoch: q.proposal, resume_ns: q.resume_ns, state: q.state }, false));
                self.latched = true;
            }
            if let Some((p, false)) = self.proposal {
                if q.proposal == p.epoch && q.confirmed {
                    self.proposal = Some((p, true));
                }
            }
        }
        match self.proposal {
            Some((p, confirmed)) if t_ns >= p.resume_ns => {
                self.proposal = None;
                confirmed.then(|| self.apply(p, stale))
            }
            _ => None,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const H: i64 = 1_000_000;
    const B: i64 = 1_000_000_000;

    fn info(epoch: u32, safe: bool, proposal: Option<(Proposal, bool)>) -> SyncInfo {
        let (proposal, resume_ns, state, confirmed) =
            proposal.map_or((0, 0, [0.0; 6], false), |(p, c)| (p.epoch, p.resume_ns, p.state, c));
        SyncInfo { epoch, safe, confirmed, proposal, resume_ns, state }
    }

    #[test]
    fn nothing_happens_while_both_sides_are_fresh_and_aligned() {
        let (mut m, mut s) = (Alignment::default(), Alignment::default());
        for k in 0..5000 {
            let t = k * H;
            assert_eq!(m.master_step(t, H, B, false, Some((t - 400 * H, info(0, false, None))), [1.0; 6]), None);
            assert_eq!(s.slave_step(t, B, false, Some(info(0, false, None))), None);
        }
        assert_eq!((m, s), (Alignment::default(), Alignment::default()));
    }

    #[test]
    fn proposal_acceptance_confirmation_then_both_apply_at_the_same_step() {
        let (mut m, mut s) = (Alignment::default(), Alignment::default());
        // The slave went stale: latched.
        assert_eq!(s.slave_step(10 * B, B, true, Some(info(0, false, None))), None);
        assert!(s.latched);
        // Its samples say so; the master proposes its own state.
        let own = [1.0, 2.0, 3.0, 4.0, 5.0, 6.0];
        assert_eq!(m.master_step(11 * B, H, B, false, Some((11 * B - 400 * H, info(0, true, None))), own), None);
        let p = m.proposal().expect("a proposal");
        assert_eq!((p.epoch, p.state), (1, own));
        assert_eq!(p.resume_ns % H, 0);
        assert!(p.resume_ns >= 11 * B + resume_lead_ns(B));
        assert!(m.latched);
        // The slave accepts it ...
        let proposed = m.info(true, own);
        assert!(!proposed.confirmed);
        assert_eq!(s.slave_step(11 * B + 400 * H, B, false, Some(proposed)), None);
        let accepted = s.info(true, [0.0; 6]);
        assert_eq!((accepted.proposal, accepted.confirmed), (1, false));
        // ... the master confirms when the acceptance arrives ...
        assert_eq!(m.master_step(11 * B + 800 * H, H, B, false, Some((11 * B + 400 * H, accepted)), own), None);
        let confirmed = m.info(true, own);
        assert!(confirmed.confirmed);
        assert_eq!(s.slave_step(12 * B + 200 * H, B, false, Some(confirmed)), None);
        // ... and both apply at R.
        assert_eq!(m.master_step(p.resume_ns, H, B, false, Some((p.resume_ns - 400 * H, accepted)), own), Some(p));
        assert_eq!(s.slave_step(p.resume_ns, B, false, Some(confirmed)), Some(p));
        assert_eq!((m.epoch, s.epoch, m.latched, s.latched), (1, 1, false, false));
        // Slave samples stamped before R still say epoch 0 and safe: ignored.
        let old = info(0, true, Some((p, true)));
        assert_eq!(m.master_step(p.resume_ns + 300 * H, H, B, false, Some((p.resume_ns - H, old)), own), None);
        assert!(m.proposal().is_none() && !m.latched);
    }

    #[test]
    fn without_the_confirmation_neither_side_applies_and_the_master_proposes_again() {
        let (mut m, mut s) = (Alignment::default(), Alignment::default());
        let own = [0.5; 6];
        // Stale: latched, but no proposal until the slave is heard.
        m.master_step(5 * B, H, B, true, None, own);
        assert!(m.latched && m.proposal().is_none());
        let safe_slave = Some((5 * B + H, info(0, true, None)));
        m.master_step(5 * B + 100 * H, H, B, false, safe_slave, own);
        let p1 = m.proposal().unwrap();
        // The slave accepted, but its acceptance never reached the master: at R - T* the
        // master starts over; the slave, unconfirmed, does not apply at R.
        let sent = m.info(true, own);
        s.slave_step(5 * B + 200 * H, B, false, Some(sent));
        assert_eq!(s.proposal(), Some(p1));
        assert_eq!(m.master_step(p1.resume_ns - B + H, H, B, false, safe_slave, own), None);
        let p2 = m.proposal().unwrap();
        assert!(p2.epoch > p1.epoch && p2.resume_ns > p1.resume_ns);
        assert_eq!(s.slave_step(p1.resume_ns, B, false, Some(sent)), None);
        assert!(m.latched && s.latched && m.epoch == 0 && s.epoch == 0);
        // An acceptance that comes later than T* before R is not confirmed either.
        let late = info(0, true, Some((p2, false)));
        m.master_step(p2.resume_ns - B + H, H, B, false, Some((p2.resume_ns - B, late)), own);
        assert!(!m.info(true, own).confirmed);
        // A slave that is at another epoch is seen, and proposed past.
        let p3 = m.proposal().unwrap();
        assert!(p3.epoch > p2.epoch);
        let slave = info(7, false, None);
        m.master_step(p3.resume_ns, H, B, false, Some((p3.resume_ns - H, slave)), own);
        assert!(m.proposal().unwrap().epoch > 7);
    }

    #[test]
    fn a_restarted_master_adopts_the_slaves_copies() {
        let mut m = Alignment::rejoined();
        // Nothing from the slave yet: no proposal.
        assert_eq!(m.master_step(7 * B, H, B, true, None, [9.0; 6]), None);
        assert!(m.proposal().is_none() && m.latched);
        let slave_copies = [0.1, 0.2, 0.3, 0.4, 0.5, 0.6];
        let slave = SyncInfo { epoch: 3, safe: true, state: slave_copies, ..SyncInfo::default() };
        m.master_step(7 * B + H, H, B, false, Some((7 * B - 400 * H, slave)), [9.0; 6]);
        let p = m.proposal().unwrap();
        assert_eq!((p.epoch, p.state), (4, slave_copies));
    }

    #[test]
    fn the_slave_takes_the_newest_proposal_and_ignores_late_or_old_ones() {
        let mut s = Alignment::default();
        let p1 = Proposal { epoch: 1, resume_ns: 4 * B, state: [1.0; 6] };
        let p2 = Proposal { epoch: 2, resume_ns: 6 * B, state: [2.0; 6] };
        s.slave_step(B, B, false, Some(info(0, true, Some((p1, false)))));
        s.slave_step(2 * B, B, false, Some(info(0, true, Some((p2, false)))));
        assert_eq!(s.proposal(), Some(p2));
        // An older one again (reordered): kept p2.
        s.slave_step(2 * B + H, B, false, Some(info(0, true, Some((p1, true)))));
        assert_eq!(s.proposal(), Some(p2));
        // A proposal whose time has passed, or that comes too late for the acceptance and
        // the confirmation to make it, is not taken.
        for t in [7 * B, 4 * B] {
            let mut late = Alignment::default();
            late.slave_step(t, B, false, Some(info(0, true, Some((p2, false)))));
            assert_eq!(late.proposal(), None);
        }
        s.slave_step(3 * B, B, false, Some(info(0, true, Some((p2, true)))));
        assert_eq!(s.slave_step(6 * B, B, false, None), Some(p2));
        assert_eq!(s.epoch, 2);
    }
}
