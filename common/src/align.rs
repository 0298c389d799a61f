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
//!   (carried in the slave's samples): state transfer. A law whose samples carry its
//!   copies only in safe mode (other words outside it) has them taken only from a slave
//!   sample sent in safe mode; from another, the restarted master proposes its own.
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

use crate::sample::{PerJoint, Sample};
use serde::{Deserialize, Serialize};

/// What every sample says about its sender's predictor copies.
/// Each joint's words (the sender's own copies `(zmhat1..4, zshat1..2)` at the stamp,
/// or from the master with a proposal, the state both copies restart from) are the
/// sample's ([`crate::sample::JointSample::words`]).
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
}

/// A re-alignment: at `resume_ns` both copies of every joint become its `state` under
/// epoch `epoch`.
#[derive(Debug, Clone, PartialEq)]
pub struct Proposal {
    pub epoch: u32,
    pub resume_ns: i64,
    pub state: PerJoint<[f64; 6]>,
}

/// How far ahead of the proposal its resume time lies: three delay bounds (proposal,
/// acceptance, confirmation) and a margin.
fn resume_lead_ns(delay_bound_ns: i64) -> i64 {
    3 * delay_bound_ns + 50_000_000
}

/// One side's part of the scheme (see the module documentation).
#[derive(Debug, Clone, Default, PartialEq)]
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
    /// The slave's words are its copies only in the samples it sends in safe mode
    /// ([`crate::law::Aligning::COPIES_OUTSIDE_SAFE_MODE`] false).
    copies_in_safe_mode_only: bool,
}

impl Alignment {
    /// A side's part from the start, for a law whose samples carry its copies outside
    /// safe mode too (`copies_outside_safe_mode`) or only in it.
    pub fn new(copies_outside_safe_mode: bool) -> Self {
        Self { copies_in_safe_mode_only: !copies_outside_safe_mode, ..Self::default() }
    }

    /// A side that has just restarted mid-run: latched, nothing aligned.
    pub fn rejoined(copies_outside_safe_mode: bool) -> Self {
        Self { latched: true, rejoined: true, ..Self::new(copies_outside_safe_mode) }
    }

    /// The proposal this side sends (master) or has accepted (slave).
    pub fn proposal(&self) -> Option<&Proposal> {
        self.proposal.as_ref().map(|(p, _)| p)
    }

    /// What this side's samples carry besides the words.
    pub fn info(&self, safe: bool) -> SyncInfo {
        let (proposal, resume_ns, confirmed) =
            self.proposal.as_ref().map_or((0, 0, false), |(p, c)| (p.epoch, p.resume_ns, *c));
        SyncInfo { epoch: self.epoch, safe, confirmed, proposal, resume_ns }
    }

    fn apply(&mut self, p: Proposal, stale: bool) -> Proposal {
        self.epoch = p.epoch;
        self.latched = stale;
        self.aligned_at_ns = p.resume_ns;
        self.rejoined = false;
        p
    }

    /// The master at step `t_ns`: `stale` if its freshest sample is older than the
    /// bound, `peer` the freshest slave sample, `own` its copies of every joint (asked
    /// for only when it proposes them). Returns the proposal to apply at this step, if
    /// any.
    pub fn master_step(
        &mut self,
        t_ns: i64,
        step_ns: i64,
        delay_bound_ns: i64,
        stale: bool,
        peer: Option<&Sample>,
        own: impl FnOnce() -> PerJoint<[f64; 6]>,
    ) -> Option<Proposal> {
        if stale {
            self.latched = true;
        }
        if let Some((p, confirmed)) = self.proposal.take() {
            if t_ns >= p.resume_ns {
                if confirmed {
                    return Some(self.apply(p, stale));
                }
            } else if confirmed {
                self.proposal = Some((p, confirmed));
                return None;
            } else if t_ns + delay_bound_ns <= p.resume_ns {
                let accepted = peer.is_some_and(|s| s.sync.proposal == p.epoch);
                self.proposal = Some((p, accepted));
                return None;
            }
            // Too late for a confirmation to reach the slave: start over.
        }
        let current = peer.filter(|s| s.stamp_ns >= self.aligned_at_ns).map(|s| s.sync);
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
            (false, _) => own(),
            (true, Some(s)) if s.sync.safe || !self.copies_in_safe_mode_only => s.words(),
            // The slave's words are not its copies (it has not gone to safe mode: the
            // restart was shorter than the bound): its own copies, rather than wait for
            // a safe mode that may never come.
            (true, Some(_)) => own(),
            // Restarted, and nothing from the slave yet: wait for its copies.
            (true, None) => return None,
        };
        let seen = peer.map_or(0, |s| s.sync.epoch.max(s.sync.proposal));
        let epoch = self.epoch.max(self.last_proposed).max(seen) + 1;
        self.last_proposed = epoch;
        let at = t_ns + resume_lead_ns(delay_bound_ns);
        let resume_ns = (at + step_ns - 1).div_euclid(step_ns) * step_ns;
        self.proposal = Some((Proposal { epoch, resume_ns, state }, false));
        None
    }

    /// The slave at step `t_ns`, with `master` the freshest master sample. Returns the
    /// proposal to apply at this step, if any.
    pub fn slave_step(
        &mut self,
        t_ns: i64,
        delay_bound_ns: i64,
        stale: bool,
        master: Option<&Sample>,
    ) -> Option<Proposal> {
        if stale {
            self.latched = true;
        }
        if let Some(m) = master {
            let q = m.sync;
            let newer = self.proposal.as_ref().is_none_or(|(p, _)| q.proposal > p.epoch);
            if q.proposal > self.epoch && q.resume_ns > t_ns + 2 * delay_bound_ns && newer {
                let p = Proposal { epoch: q.proposal, resume_ns: q.resume_ns, state: m.words() };
                self.proposal = Some((p, false));
                self.latched = true;
            }
            if let Some((p, confirmed @ false)) = &mut self.proposal {
                *confirmed = q.proposal == p.epoch && q.confirmed;
            }
        }
        match self.proposal.take() {
            Some((p, confirmed)) if t_ns >= p.resume_ns => confirmed.then(|| self.apply(p, stale)),
            other => {
                self.proposal = other;
                None
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sample::JointSample;
    use smallvec::smallvec;

    const H: i64 = 1_000_000;
    const B: i64 = 1_000_000_000;

    /// A one-joint sample stamped `stamp` with these sync values, carrying `words`, or
    /// the proposal's state when there is one.
    fn sample(stamp: i64, epoch: u32, safe: bool, proposal: Option<(&Proposal, bool)>, words: [f64; 6]) -> Sample {
        let (proposal, resume_ns, words, confirmed) =
            proposal.map_or((0, 0, words, false), |(p, c)| (p.epoch, p.resume_ns, p.state[0], c));
        Sample {
            run_id: 0,
            seq: 0,
            stamp_ns: stamp,
            delay_in_ns: -1,
            sync: SyncInfo { epoch, safe, confirmed, proposal, resume_ns },
            joints: smallvec![JointSample { words, ..JointSample::default() }],
        }
    }

    /// What side `a` sends at `stamp`, carrying `own` (or its proposal's state).
    fn sent(a: &Alignment, stamp: i64, safe: bool, own: [f64; 6]) -> Sample {
        let proposal = a.proposal.as_ref().map(|(p, c)| (p, *c));
        sample(stamp, a.epoch, safe, proposal, own)
    }

    fn one(w: [f64; 6]) -> impl FnOnce() -> PerJoint<[f64; 6]> {
        move || smallvec![w]
    }

    #[test]
    fn nothing_happens_while_both_sides_are_fresh_and_aligned() {
        let (mut m, mut s) = (Alignment::default(), Alignment::default());
        for k in 0..5000 {
            let t = k * H;
            let peer = sample(t - 400 * H, 0, false, None, [0.0; 6]);
            assert_eq!(m.master_step(t, H, B, false, Some(&peer), one([1.0; 6])), None);
            assert_eq!(s.slave_step(t, B, false, Some(&sample(t, 0, false, None, [0.0; 6]))), None);
        }
        assert_eq!((m, s), (Alignment::default(), Alignment::default()));
    }

    #[test]
    fn proposal_acceptance_confirmation_then_both_apply_at_the_same_step() {
        let (mut m, mut s) = (Alignment::default(), Alignment::default());
        // The slave went stale: latched.
        assert_eq!(s.slave_step(10 * B, B, true, Some(&sample(0, 0, false, None, [0.0; 6]))), None);
        assert!(s.latched);
        // Its samples say so; the master proposes its own state.
        let own = [1.0, 2.0, 3.0, 4.0, 5.0, 6.0];
        let safe_slave = sample(11 * B - 400 * H, 0, true, None, [0.0; 6]);
        assert_eq!(m.master_step(11 * B, H, B, false, Some(&safe_slave), one(own)), None);
        let p = m.proposal().expect("a proposal").clone();
        assert_eq!((p.epoch, p.state.as_slice()), (1, [own].as_slice()));
        assert_eq!(p.resume_ns % H, 0);
        assert!(p.resume_ns >= 11 * B + resume_lead_ns(B));
        assert!(m.latched);
        // The slave accepts it ...
        let proposed = sent(&m, 11 * B, true, own);
        assert!(!proposed.sync.confirmed);
        assert_eq!(s.slave_step(11 * B + 400 * H, B, false, Some(&proposed)), None);
        let accepted = sent(&s, 11 * B + 400 * H, true, [0.0; 6]);
        assert_eq!((accepted.sync.proposal, accepted.sync.confirmed), (1, false));
        // ... the master confirms when the acceptance arrives ...
        assert_eq!(m.master_step(11 * B + 800 * H, H, B, false, Some(&accepted), one(own)), None);
        let confirmed = sent(&m, 11 * B + 800 * H, true, own);
        assert!(confirmed.sync.confirmed);
        assert_eq!(s.slave_step(12 * B + 200 * H, B, false, Some(&confirmed)), None);
        // ... and both apply at R.
        let accepted = Sample { stamp_ns: p.resume_ns - 400 * H, ..accepted };
        assert_eq!(m.master_step(p.resume_ns, H, B, false, Some(&accepted), one(own)), Some(p.clone()));
        assert_eq!(s.slave_step(p.resume_ns, B, false, Some(&confirmed)), Some(p.clone()));
        assert_eq!((m.epoch, s.epoch, m.latched, s.latched), (1, 1, false, false));
        // Slave samples stamped before R still say epoch 0 and safe: ignored.
        let old = sample(p.resume_ns - H, 0, true, Some((&p, true)), [0.0; 6]);
        assert_eq!(m.master_step(p.resume_ns + 300 * H, H, B, false, Some(&old), one(own)), None);
        assert!(m.proposal().is_none() && !m.latched);
    }

    #[test]
    fn without_the_confirmation_neither_side_applies_and_the_master_proposes_again() {
        let (mut m, mut s) = (Alignment::default(), Alignment::default());
        let own = [0.5; 6];
        // Stale: latched, but no proposal until the slave is heard.
        m.master_step(5 * B, H, B, true, None, one(own));
        assert!(m.latched && m.proposal().is_none());
        let safe_slave = sample(5 * B + H, 0, true, None, [0.0; 6]);
        m.master_step(5 * B + 100 * H, H, B, false, Some(&safe_slave), one(own));
        let p1 = m.proposal().unwrap().clone();
        // The slave accepted, but its acceptance never reached the master: at R - T* the
        // master starts over; the slave, unconfirmed, does not apply at R.
        let proposed = sent(&m, 5 * B + 100 * H, true, own);
        s.slave_step(5 * B + 200 * H, B, false, Some(&proposed));
        assert_eq!(s.proposal(), Some(&p1));
        assert_eq!(m.master_step(p1.resume_ns - B + H, H, B, false, Some(&safe_slave), one(own)), None);
        let p2 = m.proposal().unwrap().clone();
        assert!(p2.epoch > p1.epoch && p2.resume_ns > p1.resume_ns);
        assert_eq!(s.slave_step(p1.resume_ns, B, false, Some(&proposed)), None);
        assert!(m.latched && s.latched && m.epoch == 0 && s.epoch == 0);
        // An acceptance that comes later than T* before R is not confirmed either.
        let late = sample(p2.resume_ns - B, 0, true, Some((&p2, false)), [0.0; 6]);
        m.master_step(p2.resume_ns - B + H, H, B, false, Some(&late), one(own));
        assert!(!m.info(true).confirmed);
        // A slave that is at another epoch is seen, and proposed past.
        let p3 = m.proposal().unwrap().clone();
        assert!(p3.epoch > p2.epoch);
        let slave = sample(p3.resume_ns - H, 7, false, None, [0.0; 6]);
        m.master_step(p3.resume_ns, H, B, false, Some(&slave), one(own));
        assert!(m.proposal().unwrap().epoch > 7);
    }

    #[test]
    fn a_restarted_master_adopts_the_slaves_copies() {
        let mut m = Alignment::rejoined(true);
        // Nothing from the slave yet: no proposal.
        assert_eq!(m.master_step(7 * B, H, B, true, None, one([9.0; 6])), None);
        assert!(m.proposal().is_none() && m.latched);
        let slave_copies = [0.1, 0.2, 0.3, 0.4, 0.5, 0.6];
        let slave = sample(7 * B - 400 * H, 3, true, None, slave_copies);
        m.master_step(7 * B + H, H, B, false, Some(&slave), one([9.0; 6]));
        let p = m.proposal().unwrap();
        assert_eq!((p.epoch, p.state.as_slice()), (4, [slave_copies].as_slice()));
        // Copies carried outside safe mode too: a slave that is not in safe mode sends them.
        let mut m = Alignment::rejoined(true);
        m.master_step(7 * B + H, H, B, false, Some(&sample(7 * B, 3, false, None, slave_copies)), one([9.0; 6]));
        assert_eq!(m.proposal().unwrap().state.as_slice(), [slave_copies].as_slice());
    }

    /// Under a law that carries its copies in safe mode only, a restarted master adopts
    /// the slave's words from a sample sent in safe mode; from one sent outside it (other
    /// words) it proposes its own copies instead.
    #[test]
    fn a_restarted_master_adopts_only_copies_sent_in_safe_mode() {
        let slave_words = [0.1, 0.2, 0.3, 0.4, 0.5, 0.6];
        for (safe, expected) in [(true, slave_words), (false, [9.0; 6])] {
            let mut m = Alignment::rejoined(false);
            m.master_step(7 * B + H, H, B, false, Some(&sample(7 * B, 3, safe, None, slave_words)), one([9.0; 6]));
            let p = m.proposal().unwrap();
            assert_eq!((p.epoch, p.state.as_slice()), (4, [expected].as_slice()), "slave safe: {safe}");
        }
    }

    #[test]
    fn the_slave_takes_the_newest_proposal_and_ignores_late_or_old_ones() {
        let mut s = Alignment::default();
        let p1 = Proposal { epoch: 1, resume_ns: 4 * B, state: smallvec![[1.0; 6]] };
        let p2 = Proposal { epoch: 2, resume_ns: 6 * B, state: smallvec![[2.0; 6]] };
        let from = |p: &Proposal, c: bool| sample(0, 0, true, Some((p, c)), [0.0; 6]);
        s.slave_step(B, B, false, Some(&from(&p1, false)));
        s.slave_step(2 * B, B, false, Some(&from(&p2, false)));
        assert_eq!(s.proposal(), Some(&p2));
        // An older one again (reordered): kept p2.
        s.slave_step(2 * B + H, B, false, Some(&from(&p1, true)));
        assert_eq!(s.proposal(), Some(&p2));
        // A proposal whose time has passed, or that comes too late for the acceptance and
        // the confirmation to make it, is not taken.
        for t in [7 * B, 4 * B] {
            let mut late = Alignment::default();
            late.slave_step(t, B, false, Some(&from(&p2, false)));
            assert_eq!(late.proposal(), None);
        }
        s.slave_step(3 * B, B, false, Some(&from(&p2, true)));
        assert_eq!(s.slave_step(6 * B, B, false, None), Some(p2));
        assert_eq!(s.epoch, 2);
    }
}
