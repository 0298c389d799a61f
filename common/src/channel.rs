//! The channel emulator's logic, sans IO: a delay line that schedules each sample's
//! release by the direction's [`ChannelDelay::release_ns`] (the simulator's channel uses
//! the same function), and seeded loss models. The `channel-emulator` binary drives it
//! with a clock and a Zenoh session.

use crate::delay::{ChannelDelay, Warm};
use std::cmp::Reverse;
use std::collections::BinaryHeap;

/// splitmix64: a small, seeded, reproducible generator (no global state).
#[derive(Debug, Clone)]
pub struct Rng(u64);

impl Rng {
    pub fn new(seed: u64) -> Self {
        Self(seed)
    }

    pub fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    /// Uniform in `[0, 1)`.
    pub fn unit(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
    }
}

/// Which samples the channel loses.
#[derive(Debug, Clone, PartialEq)]
pub enum Loss {
    None,
    /// Each sample independently with probability `p`.
    Bernoulli {
        p: f64,
    },
    /// Two-state Markov chain: good -> bad with `p_gb`, bad -> good with `p_bg` per
    /// sample; a sample is lost with `loss_good` or `loss_bad` in the current state.
    GilbertElliott {
        p_gb: f64,
        p_bg: f64,
        loss_good: f64,
        loss_bad: f64,
    },
}

/// A loss model with its state and generator.
#[derive(Debug, Clone)]
pub struct LossProcess {
    model: Loss,
    bad: bool,
    rng: Rng,
}

impl LossProcess {
    pub fn new(model: Loss, seed: u64) -> Self {
        Self { model, bad: false, rng: Rng::new(seed) }
    }

    /// Whether the next sample is lost.
    pub fn lose(&mut self) -> bool {
        match self.model {
            Loss::None => false,
            Loss::Bernoulli { p } => self.rng.unit() < p,
            Loss::GilbertElliott { p_gb, p_bg, loss_good, loss_bad } => {
                let flip = if self.bad { p_bg } else { p_gb };
                if self.rng.unit() < flip {
                    self.bad = !self.bad;
                }
                self.rng.unit() < if self.bad { loss_bad } else { loss_good }
            }
        }
    }
}

/// What a channel drops besides delaying, per direction: a loss model and blackout
/// windows of stamps (ns of run time, `[from, to)`). The simulator's channel applies
/// it; a networked run hands the same to the emulator (`--loss-*`, `--gilbert-*`,
/// `--blackout-*`, `--seed`).
#[derive(Debug, Clone, PartialEq)]
pub struct Impairment {
    pub loss: Loss,
    pub blackouts: Vec<(i64, i64)>,
}

impl Default for Impairment {
    fn default() -> Self {
        Self { loss: Loss::None, blackouts: Vec::new() }
    }
}

/// An [`Impairment`] with its loss process: decides, sample by sample in the order
/// they are sent, which ones are dropped, as the emulator does (a blacked-out sample
/// draws nothing from the loss process).
#[derive(Debug, Clone)]
pub struct Dropper {
    blackouts: Vec<(i64, i64)>,
    loss: LossProcess,
}

impl Dropper {
    /// `seed` as the emulator's lane of this direction: the run's seed, plus 1 for s2m.
    pub fn new(i: &Impairment, seed: u64) -> Self {
        Self { blackouts: i.blackouts.clone(), loss: LossProcess::new(i.loss.clone(), seed) }
    }

    /// Whether the sample stamped `stamp_ns` is dropped.
    pub fn drops(&mut self, stamp_ns: i64) -> bool {
        self.blackouts.iter().any(|&(a, b)| (a..b).contains(&stamp_ns)) || self.loss.lose()
    }
}

/// Samples waiting for their release time, earliest first.
#[derive(Debug)]
pub struct DelayLine<T> {
    delay: ChannelDelay,
    warm: Warm,
    preserve_order: bool,
    last_release_ns: i64,
    queue: BinaryHeap<Reverse<(i64, u64)>>,
    items: std::collections::HashMap<u64, T>,
    next_id: u64,
}

impl<T> DelayLine<T> {
    pub fn new(delay: ChannelDelay, preserve_order: bool) -> Self {
        Self {
            delay,
            warm: Warm::default(),
            preserve_order,
            last_release_ns: i64::MIN,
            queue: BinaryHeap::new(),
            items: Default::default(),
            next_id: 0,
        }
    }

    /// Schedules `item`, stamped `stamp_ns` (run time), and returns its release time:
    /// [`ChannelDelay::release_ns`] of the stamp, or, when order is preserved, no earlier
    /// than the previous release.
    pub fn push(&mut self, stamp_ns: i64, item: T) -> i64 {
        let mut release = self.delay.release_ns_warm(stamp_ns, &mut self.warm);
        if self.preserve_order {
            release = release.max(self.last_release_ns);
        }
        self.last_release_ns = self.last_release_ns.max(release);
        self.queue.push(Reverse((release, self.next_id)));
        self.items.insert(self.next_id, item);
        self.next_id += 1;
        release
    }

    /// The earliest scheduled release, if any.
    pub fn next_release_ns(&self) -> Option<i64> {
        self.queue.peek().map(|Reverse((r, _))| *r)
    }

    /// Removes and returns the earliest item if it is due by `now_ns`, with its release time.
    pub fn pop_due(&mut self, now_ns: i64) -> Option<(i64, T)> {
        let &Reverse((release, id)) = self.queue.peek()?;
        if release > now_ns {
            return None;
        }
        self.queue.pop();
        self.items.remove(&id).map(|item| (release, item))
    }

    pub fn len(&self) -> usize {
        self.queue.len()
    }

    pub fn is_empty(&self) -> bool {
        self.queue.is_empty()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::delay::{DelayConvention, DelayProfile, DelayShape, Jitter};
    use proptest::prelude::*;

    #[test]
    fn releases_by_the_channel_convention() {
        let departure = ChannelDelay::new(DelayProfile::sine(0.4, 0.2, 1.0), DelayConvention::Departure);
        let mut line = DelayLine::new(departure, false);
        let r = line.push(1_000_000_000, "a");
        assert_eq!(r, 1_000_000_000 + ((0.4 + 0.2 * 1f64.sin()) * 1e9).round() as i64);
        // Arrival: out at t with t - 0.4 - 0.2 sin t = 1 s.
        let arrival = ChannelDelay::new(DelayProfile::sine(0.4, 0.2, 1.0), DelayConvention::Arrival);
        let a = DelayLine::<()>::new(arrival, false).push(1_000_000_000, ());
        let t = a as f64 * 1e-9;
        assert!((t - 0.4 - 0.2 * t.sin() - 1.0).abs() < 1e-9, "{t}");
        assert_eq!(line.pop_due(r - 1), None);
        assert_eq!(line.pop_due(r), Some((r, "a")));
        assert!(line.is_empty());
    }

    #[test]
    fn a_dropper_drops_what_is_stamped_in_a_blackout_without_drawing_from_the_loss() {
        let i = Impairment { loss: Loss::Bernoulli { p: 0.5 }, blackouts: vec![(10, 20)] };
        let mut d = Dropper::new(&i, 7);
        let mut reference = LossProcess::new(Loss::Bernoulli { p: 0.5 }, 7);
        let got: Vec<bool> = (0..30).map(|t| d.drops(t)).collect();
        let want: Vec<bool> = (0..30).map(|t| (10..20).contains(&t) || reference.lose()).collect();
        assert_eq!(got, want);
        assert!(got[10..20].iter().all(|&x| x));
        let mut none = Dropper::new(&Impairment::default(), 1);
        assert!((0..1000).all(|t| !none.drops(t)));
    }

    #[test]
    fn bernoulli_loss_rate_and_gilbert_bursts() {
        let mut b = LossProcess::new(Loss::Bernoulli { p: 0.1 }, 1);
        let lost = (0..100_000).filter(|_| b.lose()).count();
        assert!((lost as f64 / 1e5 - 0.1).abs() < 0.005, "{lost}");
        // Stationary loss of Gilbert-Elliott: pi_bad = p_gb / (p_gb + p_bg).
        let ge = Loss::GilbertElliott { p_gb: 0.01, p_bg: 0.1, loss_good: 0.0, loss_bad: 1.0 };
        let mut g = LossProcess::new(ge, 2);
        let seq: Vec<bool> = (0..200_000).map(|_| g.lose()).collect();
        let rate = seq.iter().filter(|&&l| l).count() as f64 / seq.len() as f64;
        assert!((rate - 0.01 / 0.11).abs() < 0.01, "{rate}");
        let bursts = seq.windows(2).filter(|w| !w[0] && w[1]).count() as f64;
        let mean_burst = rate * seq.len() as f64 / bursts;
        assert!((mean_burst - 10.0).abs() < 1.0, "mean burst {mean_burst}, expected 1/p_bg = 10");
        // Same seed, same losses.
        let again: Vec<bool> = {
            let mut g = LossProcess::new(ge_clone(), 2);
            (0..1000).map(|_| g.lose()).collect()
        };
        assert_eq!(&seq[..1000], &again[..]);
    }

    fn ge_clone() -> Loss {
        Loss::GilbertElliott { p_gb: 0.01, p_bg: 0.1, loss_good: 0.0, loss_bad: 1.0 }
    }

    proptest! {
        /// Releases come out in time order; with order preserved, also in push order.
        #[test]
        fn delay_line_orders_releases(seed: u64, n in 1usize..300, preserve: bool) {
            let profile = DelayProfile { shape: DelayShape::Constant { delay_s: 0.05 }, jitter: Some(Jitter { bound_s: 0.02, seed }) };
            let mut line = DelayLine::new(ChannelDelay::new(profile, DelayConvention::Arrival), preserve);
            for k in 0..n { line.push(k as i64 * 1_000_000, k); }
            let mut out = Vec::new();
            while let Some(r) = line.next_release_ns() { out.push(line.pop_due(r).unwrap()); }
            prop_assert_eq!(out.len(), n);
            prop_assert!(out.windows(2).all(|w| w[0].0 <= w[1].0));
            if preserve { prop_assert!(out.windows(2).all(|w| w[0].1 < w[1].1)); }
        }
    }
}
