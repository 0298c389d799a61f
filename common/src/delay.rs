//! Delay profiles `T(t)`: constant, sinusoidal, a piecewise-linear trace, each with
//! optional seeded, bounded jitter; and how a channel reads them ([`DelayConvention`]).
//! [`ChannelDelay::release_ns`] is the one function that says when a sample stamped `s`
//! comes out of a channel: the simulator's virtual channel and the channel emulator's
//! delay line both call it (docs/model.md, "Reading a time-varying delay").

use crate::pwl::PiecewiseLinear;
use serde::Deserialize;

/// The deterministic part of a delay profile, in seconds.
#[derive(Debug, Clone, PartialEq)]
pub enum DelayShape {
    /// `T(t) = delay_s`.
    Constant { delay_s: f64 },
    /// `T(t) = mean_s + amplitude_s sin(omega t + phase)`.
    Sine { mean_s: f64, amplitude_s: f64, omega_rad_s: f64, phase_rad: f64 },
    /// Piecewise-linear samples of `(t_s, delay_s)`.
    Trace(PiecewiseLinear),
}

/// Seeded jitter, uniform in `[-bound_s, bound_s]`, drawn independently for every
/// nanosecond stamp from a hash of `(seed, stamp)`, so that a profile stays a pure
/// function of time: the same stamp always gets the same delay.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Jitter {
    pub bound_s: f64,
    pub seed: u64,
}

/// A delay profile: a shape plus optional jitter. Validated non-negative at load.
#[derive(Debug, Clone, PartialEq)]
pub struct DelayProfile {
    pub shape: DelayShape,
    pub jitter: Option<Jitter>,
}

impl DelayProfile {
    /// A constant delay without jitter.
    pub fn constant(delay_s: f64) -> Self {
        Self { shape: DelayShape::Constant { delay_s }, jitter: None }
    }

    /// `mean + amplitude sin(omega t)` without jitter.
    pub fn sine(mean_s: f64, amplitude_s: f64, omega_rad_s: f64) -> Self {
        Self { shape: DelayShape::Sine { mean_s, amplitude_s, omega_rad_s, phase_rad: 0.0 }, jitter: None }
    }

    /// The deterministic part `T(t)` (s) at `t_s`, without jitter.
    #[inline]
    pub fn shape_at_s(&self, t_s: f64) -> f64 {
        match &self.shape {
            DelayShape::Constant { delay_s } => *delay_s,
            DelayShape::Sine { mean_s, amplitude_s, omega_rad_s, phase_rad } => {
                mean_s + amplitude_s * (omega_rad_s * t_s + phase_rad).sin()
            }
            DelayShape::Trace(p) => p.at(t_s),
        }
    }

    /// `T(t)` and its slope `T'(t)` at `t_s`, without jitter.
    #[inline]
    fn shape_and_slope(&self, t_s: f64) -> (f64, f64) {
        match &self.shape {
            DelayShape::Constant { delay_s } => (*delay_s, 0.0),
            DelayShape::Sine { mean_s, amplitude_s, omega_rad_s, phase_rad } => {
                let (sin, cos) = (omega_rad_s * t_s + phase_rad).sin_cos();
                (mean_s + amplitude_s * sin, amplitude_s * omega_rad_s * cos)
            }
            DelayShape::Trace(p) => (p.at(t_s), p.slope_at(t_s)),
        }
    }

    /// The jitter (s) of the sample stamped `stamp_ns`; 0 without jitter.
    #[inline]
    fn jitter_s(&self, stamp_ns: i64) -> f64 {
        self.jitter.map_or(0.0, |j| j.bound_s * (2.0 * unit_hash(j.seed, stamp_ns) - 1.0))
    }

    /// The profile read at `t_ns`, jitter keyed on `t_ns` included (s): under the
    /// departure convention the delay of the sample stamped `t_ns`; under arrival, the
    /// deterministic part is the age of a sample that arrives at `t_ns`.
    pub fn at_ns(&self, t_ns: i64) -> f64 {
        let base = self.shape_at_s(t_ns as f64 * 1e-9);
        match self.jitter {
            None => base,
            Some(_) => base + self.jitter_s(t_ns),
        }
    }

    /// [`DelayProfile::at_ns`] rounded to whole nanoseconds.
    pub fn delay_ns(&self, t_ns: i64) -> i64 {
        (self.at_ns(t_ns) * 1e9).round() as i64
    }

    /// Lower and upper bounds of the deterministic part over all time.
    fn shape_bounds_s(&self) -> (f64, f64) {
        match &self.shape {
            DelayShape::Constant { delay_s } => (*delay_s, *delay_s),
            DelayShape::Sine { mean_s, amplitude_s, .. } => (mean_s - amplitude_s.abs(), mean_s + amplitude_s.abs()),
            DelayShape::Trace(p) => p.range(),
        }
    }

    /// A bound on `|T''(t)|` over all time (1/s), where there is one: a trace's kinks
    /// have none.
    fn curvature_bound(&self) -> Option<f64> {
        match &self.shape {
            DelayShape::Constant { .. } => Some(0.0),
            DelayShape::Sine { amplitude_s, omega_rad_s, .. } => Some((amplitude_s * omega_rad_s * omega_rad_s).abs()),
            DelayShape::Trace(_) => None,
        }
    }

    /// Lower and upper bounds of the slope `T'(t)` over all time.
    pub fn slope_bounds(&self) -> (f64, f64) {
        match &self.shape {
            DelayShape::Constant { .. } => (0.0, 0.0),
            DelayShape::Sine { amplitude_s, omega_rad_s, .. } => {
                let k = (amplitude_s * omega_rad_s).abs();
                (-k, k)
            }
            DelayShape::Trace(p) => p.slope_range(),
        }
    }

    /// Lower and upper bounds of the profile over all time, jitter included.
    pub fn bounds_s(&self) -> (f64, f64) {
        let (lo, hi) = self.shape_bounds_s();
        let j = self.jitter.map_or(0.0, |j| j.bound_s);
        (lo - j, hi + j)
    }
}

/// How a channel reads its profile `T(t)`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum DelayConvention {
    /// The paper's reading: the value received at `t` was sent at `t - T(t)`, so a
    /// sample stamped `s` comes out at the `t` that solves `t - T(t) = s`. One solution,
    /// and samples stay in order, only while `T'(t) < 1` (checked at load).
    #[default]
    Arrival,
    /// The profile read when the sample leaves: it comes out at `s + T(s)`, what a
    /// queueing network path does.
    Departure,
}

impl DelayConvention {
    /// The name used in scenario files and reports.
    pub fn name(self) -> &'static str {
        match self {
            DelayConvention::Arrival => "arrival",
            DelayConvention::Departure => "departure",
        }
    }
}

/// One direction of a channel: its profile and how it is read.
#[derive(Debug, Clone, PartialEq)]
pub struct ChannelDelay {
    pub profile: DelayProfile,
    pub convention: DelayConvention,
}

/// Newton's iterations stop when the residual is below this (ns).
const SOLVE_TOLERANCE_NS: f64 = 1e-3;

impl ChannelDelay {
    pub fn new(profile: DelayProfile, convention: DelayConvention) -> Self {
        Self { profile, convention }
    }

    /// When a sample stamped `stamp_ns` comes out of the channel (ns, same time base),
    /// to the nearest nanosecond:
    /// - departure: `s + T(s) + jitter(s)`;
    /// - arrival: `t + jitter(s)` where `t - T(t) = s`, solved by safeguarded Newton
    ///   iteration (a constant delay takes the departure formula, which is the same
    ///   channel, so that both conventions agree bit for bit there).
    ///
    /// Jitter is keyed on the stamp and applied on top of either convention.
    pub fn release_ns(&self, stamp_ns: i64) -> i64 {
        self.release_ns_warm(stamp_ns, &mut Warm::default())
    }

    /// [`ChannelDelay::release_ns`], its arrival solve started from the last root `warm`
    /// holds and that root replaced: a channel's stamps come in order and the delay
    /// moves little between them, so one Newton step, not four, is usually enough. The
    /// result is the start-independent root ([`ChannelDelay::solve`]).
    pub fn release_ns_warm(&self, stamp_ns: i64, warm: &mut Warm) -> i64 {
        match (self.convention, &self.profile.shape) {
            (DelayConvention::Departure, _) | (DelayConvention::Arrival, DelayShape::Constant { .. }) => {
                stamp_ns + self.profile.delay_ns(stamp_ns)
            }
            (DelayConvention::Arrival, _) => {
                let u = self.solve(stamp_ns, 1.0, warm);
                stamp_ns + (u + self.profile.jitter_s(stamp_ns) * 1e9).round() as i64
            }
        }
    }

    /// The age (ns) at `t_ns` of a sample that comes out exactly then, jitter aside: under
    /// arrival `T(t)`, under departure the `u` with `u = T(t - u)`. What a side that
    /// knew the channel would use as its delay (the oracle estimate).
    pub fn age_on_arrival_ns(&self, t_ns: i64) -> i64 {
        match (self.convention, &self.profile.shape) {
            (DelayConvention::Arrival, _) | (_, DelayShape::Constant { .. }) => {
                (self.profile.shape_at_s(t_ns as f64 * 1e-9) * 1e9).round() as i64
            }
            (DelayConvention::Departure, _) => self.solve(t_ns, -1.0, &mut Warm::default()).round() as i64,
        }
    }

    /// Solves `u = T((x + c u) 1e-9) 1e9` for the delay `u` (ns) with `c = ±1`, inside
    /// the shape's bounds, where `F(u) = u - T(..)` is increasing (`c T' < 1`): Newton's
    /// method from the root `warm` predicts (else from `T(x)`), falling back to bisection
    /// whenever a step leaves the bracket. It ends where the start does not show in the
    /// result: once the residual is below a picosecond, with one more Newton step (from
    /// values already computed), which takes the root to the rounding of `F`; or, for a
    /// shape whose `|T''|` is bounded (`M`), with the Newton step whose error bound
    /// `M 1e-9 F(u)^2 / (2 (1 - max|T'|)^3)` is below 1e-6 ns, without evaluating `F`
    /// again (what a warm start usually allows).
    fn solve(&self, x_ns: i64, c: f64, warm: &mut Warm) -> f64 {
        let x = x_ns as f64;
        let f = |u: f64| {
            let (v, dv) = self.profile.shape_and_slope((x + c * u) * 1e-9);
            (u - v * 1e9, 1.0 - c * dv, dv)
        };
        let (lo, hi) = self.profile.shape_bounds_s();
        let (mut a, mut b) = (lo * 1e9, hi * 1e9);
        let (slope_lo, slope_hi) = self.profile.slope_bounds();
        let least_slope = 1.0 - slope_lo.abs().max(slope_hi.abs());
        let newton_error = match self.profile.curvature_bound() {
            Some(m) if least_slope > 0.0 => m * 1e-9 / (2.0 * least_slope.powi(3)),
            _ => f64::INFINITY,
        };
        let mut u = warm.predict(c, x).unwrap_or_else(|| self.profile.shape_at_s(x * 1e-9) * 1e9).clamp(a, b);
        for _ in 0..200 {
            let (fu, dfu, dv) = f(u);
            let next = u - fu / dfu;
            if dfu > 0.0 && (fu.abs() <= SOLVE_TOLERANCE_NS || (newton_error * fu * fu <= 1e-6 && next > a && next < b))
            {
                let root = next.clamp(a, b);
                // u = T(x + c u): du/dx = T' / F'(u).
                warm.found(Root { c, x, u: root, du_dx: dv / dfu });
                return root;
            }
            if fu.abs() <= SOLVE_TOLERANCE_NS {
                warm.forget();
                return u;
            }
            if fu < 0.0 {
                a = u;
            } else {
                b = u;
            }
            if b - a <= SOLVE_TOLERANCE_NS {
                break;
            }
            u = if dfu > 0.0 && next > a && next < b { next } else { 0.5 * (a + b) };
        }
        warm.forget();
        0.5 * (a + b)
    }
}

/// What [`ChannelDelay::release_ns_warm`] keeps of the last two roots it found, to
/// start the next solve from.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Warm {
    last: Option<Root>,
    before: Option<Root>,
}

#[derive(Debug, Clone, Copy, PartialEq)]
struct Root {
    /// The sign of the solve (`+1` arrival release, `-1` departure age).
    c: f64,
    x: f64,
    u: f64,
    du_dx: f64,
}

impl Warm {
    /// The root at `x` extrapolated from the last one by its slope, and by the change of
    /// slope since the one before when there is one.
    fn predict(&self, c: f64, x: f64) -> Option<f64> {
        let last = self.last.filter(|r| r.c == c)?;
        let dx = x - last.x;
        let curvature = match self.before {
            Some(b) if b.c == c && b.x != last.x => (last.du_dx - b.du_dx) / (last.x - b.x),
            _ => 0.0,
        };
        Some(last.u + dx * last.du_dx + 0.5 * curvature * dx * dx)
    }

    fn found(&mut self, root: Root) {
        self.before = self.last;
        self.last = Some(root);
    }

    fn forget(&mut self) {
        *self = Warm::default();
    }
}

/// splitmix64 of `(seed, t)` mapped to `[0, 1)`: cheap, stateless, well mixed.
fn unit_hash(seed: u64, t_ns: i64) -> f64 {
    let mut z = seed ^ (t_ns as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15);
    z = z.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^= z >> 31;
    (z >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    #[test]
    fn sine_profile_matches_formula() {
        let p = DelayProfile::sine(0.4, 0.2, 1.0);
        let t_ns = 1_234_000_000;
        assert!((p.at_ns(t_ns) - (0.4 + 0.2 * 1.234f64.sin())).abs() < 1e-15);
        assert_eq!(p.bounds_s(), (0.2, 0.6000000000000001));
    }

    #[test]
    fn jitter_is_seeded_and_spread() {
        let p = DelayProfile {
            shape: DelayShape::Constant { delay_s: 0.1 },
            jitter: Some(Jitter { bound_s: 0.01, seed: 7 }),
        };
        let q = DelayProfile { jitter: Some(Jitter { bound_s: 0.01, seed: 8 }), ..p.clone() };
        let xs: Vec<f64> = (0..10_000).map(|k| p.at_ns(k * 1_000_000)).collect();
        let again: Vec<f64> = (0..10_000).map(|k| p.at_ns(k * 1_000_000)).collect();
        assert_eq!(xs, again);
        assert_ne!(xs[5], q.at_ns(5_000_000));
        let mean = xs.iter().sum::<f64>() / xs.len() as f64;
        assert!((mean - 0.1).abs() < 3e-4, "mean {mean}");
        // Uniform on [-b, b]: variance b^2 / 3.
        let var = xs.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / xs.len() as f64;
        assert!((var / (0.01f64.powi(2) / 3.0) - 1.0).abs() < 0.05, "var {var}");
    }

    fn arrival(shape: DelayShape) -> ChannelDelay {
        ChannelDelay::new(DelayProfile { shape, jitter: None }, DelayConvention::Arrival)
    }

    #[test]
    fn arrival_release_solves_the_paper_delay() {
        // T(t) = 0.4 + 0.2 sin t: a sample stamped 1 s leaves the channel at t with
        // t - 0.4 - 0.2 sin t = 1: the fixed point of t = 1.4 + 0.2 sin t, 1.599915 s
        // (by hand, four iterations from 1.568).
        let c = arrival(DelayShape::Sine { mean_s: 0.4, amplitude_s: 0.2, omega_rad_s: 1.0, phase_rad: 0.0 });
        let r = c.release_ns(1_000_000_000);
        let t = r as f64 * 1e-9;
        assert!((t - 0.4 - 0.2 * t.sin() - 1.0).abs() < 1e-9, "{t}");
        // Departure reads the profile at the stamp instead: 1 + 0.4 + 0.2 sin 1.
        let d = ChannelDelay { convention: DelayConvention::Departure, ..c.clone() };
        assert_eq!(d.release_ns(1_000_000_000), 1_000_000_000 + ((0.4 + 0.2 * 1f64.sin()) * 1e9).round() as i64);
        assert!((t - 1.599915).abs() < 1e-6, "{t}");
        // The two readings differ by T(t) - T(s) = 0.2 (sin 1.599915 - sin 1) = 31.62 ms.
        let gap_ms = (r - d.release_ns(1_000_000_000)) as f64 * 1e-6;
        assert!((gap_ms - 31.62).abs() < 0.01, "{gap_ms}");
        // The age of a sample arriving at t: T(t) under arrival ...
        assert_eq!(c.age_on_arrival_ns(r), ((0.4 + 0.2 * t.sin()) * 1e9).round() as i64);
        // ... and under departure the delay of the sample that left at t - age.
        let age = d.age_on_arrival_ns(d.release_ns(1_000_000_000));
        assert!((age - ((0.4 + 0.2 * 1f64.sin()) * 1e9).round() as i64).abs() <= 1, "{age}");
    }

    #[test]
    fn a_trace_is_solved_segment_by_segment() {
        // Rises 0.1 -> 0.6 s over [0, 1] (slope 0.5), then constant: a sample stamped
        // 0.2 s solves t - (0.1 + 0.5 t) = 0.2, t = 0.6 s.
        let p = PiecewiseLinear::new(&[(0.0, 0.1), (1.0, 0.6), (5.0, 0.6)]).unwrap();
        let c = arrival(DelayShape::Trace(p));
        assert_eq!(c.release_ns(200_000_000), 600_000_000);
        // On the flat part: stamp 2 s, out at 2.6 s.
        assert_eq!(c.release_ns(2_000_000_000), 2_600_000_000);
    }

    /// `release(s) - T(release(s)) = s` to within 1 ns, and a stamp `gap` later is
    /// released strictly later.
    fn inverts(c: &ChannelDelay, s: i64, gap: i64) -> Result<(), TestCaseError> {
        let r = c.release_ns(s);
        let residual = r as f64 - c.profile.shape_at_s(r as f64 * 1e-9) * 1e9 - s as f64;
        prop_assert!(residual.abs() <= 1.0, "release {r} of {s}: residual {residual} ns");
        prop_assert!(c.release_ns(s + gap) > r);
        Ok(())
    }

    proptest! {
        /// Under arrival, `release(s) - T(release(s)) = s` to within 1 ns, and releases of
        /// stamps at least 2 ns apart strictly increase (the release map's slope is
        /// `1/(1 - T')`, above 1/2 for |T'| < 1; 1 ns apart two stamps may share a
        /// nanosecond where the delay falls).
        #[test]
        fn arrival_release_inverts_the_profile(
            mean in 0.5f64..2.0, rise in -0.99f64..0.99, omega in 0.01f64..50.0, phase in 0.0f64..6.3,
            s in 0i64..10_000_000_000_000, gap in 2i64..5_000_000,
        ) {
            // |T'| <= |amp omega| = |rise| < 1, and |amp| <= 0.5 keeps the delay positive.
            let amp = (rise / omega).clamp(-0.5, 0.5);
            let c = arrival(DelayShape::Sine { mean_s: mean, amplitude_s: amp, omega_rad_s: omega, phase_rad: phase });
            inverts(&c, s, gap)?;
        }

        #[test]
        fn arrival_release_inverts_a_trace(
            steps in proptest::collection::vec((0.01f64..2.0, 0.0f64..0.99), 1..20),
            s in 0i64..20_000_000_000, gap in 2i64..5_000_000,
        ) {
            // Segments rising with slope below 1 or falling with any slope above -1.
            let (mut t, mut v) = (0.0, 0.3);
            let mut pts = vec![(t, v)];
            for (i, &(dt, k)) in steps.iter().enumerate() {
                let k = if i % 2 == 0 { k } else { -k };
                t += dt;
                v = (v + k * dt).clamp(0.0, 2.0);
                pts.push((t, v));
            }
            let p = PiecewiseLinear::new(&pts).unwrap();
            prop_assume!(p.slope_range().1 < 1.0);
            let c = arrival(DelayShape::Trace(p));
            inverts(&c, s, gap)?;
        }

        /// A solve started from the last root ends where one from `T(x)` does: the
        /// roots agree to the rounding of `F` (1e-5 ns, plus the resolution of the time,
        /// an ulp of the stamp over `1 - |T'|`) and the releases to the nanosecond, for
        /// stamps in order 1 ms apart, with gaps, and going back.
        #[test]
        fn a_warm_start_finds_the_cold_root(
            mean in 0.5f64..2.0, rise in -0.99f64..0.99, omega in 0.01f64..50.0, phase in 0.0f64..6.3,
            s in 0i64..10_000_000_000_000, moves in proptest::collection::vec(-50_000_000i64..200_000_000, 1..50),
            jitter in proptest::option::of(0.0f64..0.01),
        ) {
            let amp = (rise / omega).clamp(-0.5, 0.5);
            let mut c = arrival(DelayShape::Sine { mean_s: mean, amplitude_s: amp, omega_rad_s: omega, phase_rad: phase });
            c.profile.jitter = jitter.map(|bound_s| Jitter { bound_s, seed: 3 });
            let (mut warm, mut warm_age) = (Warm::default(), Warm::default());
            let departure = ChannelDelay { convention: DelayConvention::Departure, ..c.clone() };
            let mut stamp = s;
            for m in moves.iter().flat_map(|&m| [1_000_000, 1_000_000, m]) {
                stamp = (stamp + m).max(0);
                let close = 1e-5 + 4.0 * f64::EPSILON * stamp as f64 / (1.0 - rise.abs());
                let (hot, cold) = (c.solve(stamp, 1.0, &mut warm), c.solve(stamp, 1.0, &mut Warm::default()));
                prop_assert!((hot - cold).abs() <= close, "{} {} at {}", hot, cold, stamp);
                let (hot, cold) = (departure.solve(stamp, -1.0, &mut warm_age), departure.solve(stamp, -1.0, &mut Warm::default()));
                prop_assert!((hot - cold).abs() <= close, "{} {} at {}", hot, cold, stamp);
                let (hot, cold) = (c.release_ns_warm(stamp, &mut warm), c.release_ns(stamp));
                prop_assert!((hot - cold).abs() <= 1, "{} {} at {}", hot, cold, stamp);
            }
        }

        /// Under departure the profile is read at the stamp; a constant delay is the same
        /// channel under both conventions, bit for bit, jitter included.
        #[test]
        fn departure_reads_at_the_stamp_and_constants_agree(
            mean in 0.3f64..1.0, amp in -0.3f64..0.3, omega in 0.0f64..3.0, d in 0.0f64..1.0,
            jit in 0.0f64..0.01, seed: u64, s in 0i64..1_000_000_000_000,
        ) {
            let jitter = Some(Jitter { bound_s: jit, seed });
            let sine = DelayProfile { shape: DelayShape::Sine { mean_s: mean, amplitude_s: amp, omega_rad_s: omega, phase_rad: 0.0 }, jitter };
            let dep = ChannelDelay::new(sine.clone(), DelayConvention::Departure);
            prop_assert_eq!(dep.release_ns(s), s + ((sine.shape_at_s(s as f64 * 1e-9) + sine.jitter_s(s)) * 1e9).round() as i64);
            let constant = DelayProfile { shape: DelayShape::Constant { delay_s: d }, jitter };
            let (a, b) = (ChannelDelay::new(constant.clone(), DelayConvention::Arrival), ChannelDelay::new(constant, DelayConvention::Departure));
            prop_assert_eq!(a.release_ns(s), b.release_ns(s));
        }

        #[test]
        fn profiles_stay_within_their_bounds(
            mean in 0.0f64..2.0, amp in -1.0f64..1.0, omega in 0.0f64..50.0,
            jit in 0.0f64..0.1, seed: u64, t_ns in 0i64..1_000_000_000_000,
        ) {
            let p = DelayProfile {
                shape: DelayShape::Sine { mean_s: mean, amplitude_s: amp, omega_rad_s: omega, phase_rad: 0.3 },
                jitter: Some(Jitter { bound_s: jit, seed }),
            };
            let (lo, hi) = p.bounds_s();
            let d = p.at_ns(t_ns);
            prop_assert!(d >= lo - 1e-12 && d <= hi + 1e-12, "{d} not in [{lo}, {hi}]");
        }
    }
}
