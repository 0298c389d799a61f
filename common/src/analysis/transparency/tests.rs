use super::*;
use proptest::prelude::*;
use std::f64::consts::PI;

const STEP_S: f64 = 1e-3;

/// A logarithmic chirp from `f0` to `f1` Hz over `duration_s`, as its phase and the
/// phase's first two derivatives at `t`: the frequency is `f0 r^(t/T)`, `r = f1/f0`.
fn chirp(f0: f64, f1: f64, duration_s: f64, t: f64) -> (f64, f64, f64) {
    let c = (f1 / f0).ln() / duration_s;
    let phase = 2.0 * PI * f0 * ((c * t).exp() - 1.0) / c;
    let rate = 2.0 * PI * f0 * (c * t).exp();
    (phase, rate, c * rate)
}

/// The sample times of a run of `duration_s` at [`STEP_S`].
fn times(duration_s: f64) -> impl Iterator<Item = f64> {
    (0..(duration_s / STEP_S).round() as usize).map(|i| i as f64 * STEP_S)
}

/// The test's sweep: a 60 s logarithmic chirp from 0.05 to 10 Hz, a factor 2 beyond the
/// band 0.1-5 Hz at each end (a frequency the chirp passes only at a segment's edge is
/// estimated with the window's slope; see docs/model.md).
const SWEEP: (f64, f64, f64) = (0.05, 10.0, 60.0);

/// The band the recovered impedances are checked over: from two bins of
/// [`DEFAULT_SEGMENT`] at 1 ms (0.244 Hz) to 5 Hz.
const BAND_HZ: (f64, f64) = (0.2, 5.0);

/// `(force, velocity)` of the mass-spring-damper `Z(s) = m s + b + k/s` moved along
/// `x(t) = 0.1 sin(phase(t))` of [`SWEEP`]: `v = x'`, `F = m x'' + b x' + k x`, each
/// from the chirp's analytic derivatives.
fn mass_spring_damper(m: f64, b: f64, k: f64) -> (Vec<f64>, Vec<f64>) {
    let (f0, f1, duration) = SWEEP;
    times(duration)
        .map(|t| {
            let (p, p1, p2) = chirp(f0, f1, duration, t);
            let (x, v, a) = (0.1 * p.sin(), 0.1 * p1 * p.cos(), 0.1 * (p2 * p.cos() - p1 * p1 * p.sin()));
            (m * a + b * v + k * x, v)
        })
        .unzip()
}

/// The bins of `e` inside `band`.
fn inside(e: &ImpedanceEstimate, (low, high): (f64, f64)) -> Vec<usize> {
    (0..e.freq_hz.len()).filter(|&k| (low..=high).contains(&e.freq_hz[k])).collect()
}

/// The (magnitude in dB, phase in degrees) of `got / want`.
fn error(got: Complex<f64>, want: Complex<f64>) -> (f64, f64) {
    let r = got / want;
    (20.0 * r.norm().log10(), r.arg().to_degrees())
}

#[test]
fn a_mass_spring_damper_is_recovered_within_half_a_decibel_and_three_degrees() {
    let (m, b, k) = (0.03, 0.5, 2.0);
    let (force, velocity) = mass_spring_damper(m, b, k);
    let e = impedance(&force, &velocity, STEP_S, DEFAULT_SEGMENT).unwrap();
    assert_eq!((e.segments, e.freq_hz.len()), (13, DEFAULT_SEGMENT / 2));
    assert_eq!(e.resolution_hz(), 1.0 / 8.192);
    let bins = inside(&e, BAND_HZ);
    assert_eq!(bins.len(), 39, "bins 2 to 40");
    for &i in &bins {
        let s = Complex::new(0.0, 2.0 * PI * e.freq_hz[i]);
        let (db, deg) = error(e.z[i], s * m + b + k / s);
        assert!(db.abs() <= 0.5 && deg.abs() <= 3.0, "{} Hz: {db} dB, {deg} deg", e.freq_hz[i]);
        assert!(e.coherence[i] >= COHERENCE_THRESHOLD, "{} Hz: coherence {}", e.freq_hz[i], e.coherence[i]);
    }
}

#[test]
fn a_pure_mass_rises_twenty_decibels_a_decade_at_ninety_degrees() {
    let (m, (f0, f1, duration)) = (0.04, SWEEP);
    let (force, velocity): (Vec<f64>, Vec<f64>) = times(duration)
        .map(|t| {
            let (p, p1, _) = chirp(f0, f1, duration, t);
            (m * p1 * p.cos(), p.sin())
        })
        .unzip();
    let e = impedance(&force, &velocity, STEP_S, DEFAULT_SEGMENT).unwrap();
    let bins = inside(&e, BAND_HZ);
    let (magnitude, phase) = (e.magnitude_db(), e.phase_deg());
    // The least-squares slope of the magnitude (dB) against log10 f.
    let points: Vec<(f64, f64)> = bins.iter().map(|&i| (e.freq_hz[i].log10(), magnitude[i])).collect();
    let n = points.len() as f64;
    let (mx, my) = (points.iter().map(|p| p.0).sum::<f64>() / n, points.iter().map(|p| p.1).sum::<f64>() / n);
    let slope = points.iter().map(|p| (p.0 - mx) * (p.1 - my)).sum::<f64>()
        / points.iter().map(|p| (p.0 - mx).powi(2)).sum::<f64>();
    assert!((slope - 20.0).abs() <= 1.0, "{slope} dB/decade");
    // At 1 Hz, |Z| = 2 pi m.
    let at_1hz = my + slope * (0.0 - mx);
    assert!((at_1hz - 20.0 * (2.0 * PI * m).log10()).abs() <= 0.5, "{at_1hz} dB at 1 Hz");
    for &i in &bins {
        assert!((phase[i] - 90.0).abs() <= 3.0, "{} Hz: {} deg", e.freq_hz[i], phase[i]);
    }
}

#[test]
fn an_estimate_against_itself_is_transparent_and_against_twice_its_force_six_decibels_heavier() {
    let (force, velocity) = mass_spring_damper(0.03, 0.5, 2.0);
    let ze = impedance(&force, &velocity, STEP_S, DEFAULT_SEGMENT).unwrap();
    let same = transparency(&ze, &ze, BAND_HZ).unwrap();
    let zero =
        Transparency { bins: 39, rms_magnitude_db: 0.0, max_magnitude_db: 0.0, rms_phase_deg: 0.0, max_phase_deg: 0.0 };
    assert_eq!(same, zero);
    let double: Vec<f64> = force.iter().map(|f| 2.0 * f).collect();
    let zt = impedance(&double, &velocity, STEP_S, DEFAULT_SEGMENT).unwrap();
    let heavier = transparency(&zt, &ze, BAND_HZ).unwrap();
    let six = 20.0 * 2f64.log10();
    assert_eq!(heavier.bins, 39);
    assert!((heavier.rms_magnitude_db - six).abs() < 1e-12 && (heavier.max_magnitude_db - six).abs() < 1e-12);
    assert_eq!((heavier.rms_phase_deg, heavier.max_phase_deg), (0.0, 0.0));
    let lighter = transparency(&ze, &zt, BAND_HZ).unwrap();
    assert!((lighter.max_magnitude_db + six).abs() < 1e-12, "the sign says which is heavier");
}

/// A seeded generator of uniform noise of variance 1 (splitmix64).
fn noise(seed: u64, n: usize) -> Vec<f64> {
    let mut state = seed;
    (0..n)
        .map(|_| {
            state = state.wrapping_add(0x9e37_79b9_7f4a_7c15);
            let mut z = state;
            z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
            z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
            z ^= z >> 31;
            ((z >> 11) as f64 / (1u64 << 53) as f64 - 0.5) * 12f64.sqrt()
        })
        .collect()
}

/// Force noise uncorrelated with the velocity leaves H1 unbiased and lowers the
/// coherence to `c^2 S_vv / (c^2 S_vv + S_nn)`: with `c = 2` and both white, of
/// variances 1 and 4, to 1/2.
#[test]
fn force_noise_leaves_the_gain_and_halves_the_coherence() {
    let (c, samples, segment) = (2.0, 100_000, 256);
    let velocity = noise(1, samples);
    let force: Vec<f64> = velocity.iter().zip(noise(2, samples)).map(|(v, n)| c * v + 2.0 * n).collect();
    let e = impedance(&force, &velocity, STEP_S, segment).unwrap();
    assert_eq!(e.segments, 780);
    let bins = e.z.len() as f64;
    let gain = e.z.iter().map(|z| z.norm()).sum::<f64>() / bins;
    let coherence = e.coherence.iter().sum::<f64>() / bins;
    assert!((gain / c - 1.0).abs() < 0.02, "mean |Z| {gain}");
    assert!((coherence - 0.5).abs() < 0.03, "mean coherence {coherence}");
}

#[test]
fn bad_input_is_a_one_line_error() {
    let v = noise(3, 64);
    let err = |f: &[f64], v: &[f64], step: f64, segment: usize| impedance(f, v, step, segment).unwrap_err();
    assert_eq!(err(&v[..63], &v, STEP_S, 16), TransparencyError::LengthMismatch { force: 63, velocity: 64 });
    assert_eq!(err(&v, &v, STEP_S, 3), TransparencyError::SegmentTooShort(3));
    assert_eq!(err(&v, &v, 0.0, 16), TransparencyError::BadStep(0.0));
    assert!(matches!(err(&v, &v, f64::NAN, 16), TransparencyError::BadStep(s) if s.is_nan()));
    assert_eq!(err(&v, &v, STEP_S, 65), TransparencyError::TooShort { samples: 64, segment: 65 });
    let mut bad = v.clone();
    bad[40] = f64::INFINITY;
    let e = err(&v, &bad, STEP_S, 16);
    assert_eq!(e, TransparencyError::NonFinite { signal: "velocity", index: 40, value: f64::INFINITY });
    assert_eq!(e.to_string(), "velocity sample 40 is inf: every sample must be finite");
    assert_eq!(err(&v, &[0.25; 64], STEP_S, 16), TransparencyError::NoVelocity);
    // Nor does a velocity that moves only past the last whole segment (64 of 70 samples
    // fill segments of 16 every 8): those samples are left out.
    let late: Vec<f64> = (0..70).map(|i| if i < 64 { 0.25 } else { i as f64 }).collect();
    assert_eq!(err(&noise(4, 70), &late, STEP_S, 16), TransparencyError::NoVelocity);

    let a = impedance(&v, &v, STEP_S, 16).unwrap();
    let b = impedance(&v, &v, STEP_S, 32).unwrap();
    let c = impedance(&v, &v, 2.0 * STEP_S, 16).unwrap();
    assert!(matches!(transparency(&a, &b, (0.0, 100.0)), Err(TransparencyError::Mismatch { .. })));
    assert!(matches!(transparency(&a, &c, (0.0, 100.0)), Err(TransparencyError::Mismatch { .. })));
    for band in [(5.0, 5.0), (-1.0, 5.0), (0.0, f64::INFINITY), (f64::NAN, 5.0)] {
        assert!(matches!(transparency(&a, &a, band), Err(TransparencyError::BadBand { .. })), "{band:?}");
    }
    // Bins are 62.5 Hz apart: none lies in 1 .. 2 Hz.
    assert_eq!(transparency(&a, &a, (1.0, 2.0)), Err(TransparencyError::NoBins { low: 1.0, high: 2.0 }));
    // Where the force is zero the coherence is 0, and no bin is used.
    let z = impedance(&[0.0; 64], &v, STEP_S, 16).unwrap();
    assert!(z.coherence.iter().all(|&c| c == 0.0));
    assert!(matches!(transparency(&z, &a, (0.0, 500.0)), Err(TransparencyError::NoBins { .. })));
}

#[test]
fn the_phase_is_wrapped_to_minus_180_exclusive_180_inclusive() {
    assert_eq!(phase_deg(Complex::new(-1.0, -0.0)), 180.0);
    assert_eq!(phase_deg(Complex::new(-1.0, 0.0)), 180.0);
    assert_eq!(phase_deg(Complex::new(0.0, -1.0)), -90.0);
    assert_eq!(largest(&[1.0, -3.0, 2.0]), -3.0);
}

proptest! {
    /// A pure gain `F = c v`, of either sign, is recovered at every bin: `|Z| = |c|`,
    /// phase 0 or 180 degrees, coherence 1.
    #[test]
    fn a_pure_gain_is_recovered_at_every_bin(c in prop_oneof![1e-3..1e3f64, -1e3..-1e-3f64], seed in any::<u64>()) {
        let velocity = noise(seed, 2048);
        let force: Vec<f64> = velocity.iter().map(|v| c * v).collect();
        let e = impedance(&force, &velocity, STEP_S, 256).unwrap();
        let want = if c > 0.0 { 0.0 } else { 180.0 };
        for (k, (z, phase)) in e.z.iter().zip(e.phase_deg()).enumerate() {
            prop_assert!((z.norm() / c.abs() - 1.0).abs() < 1e-9, "bin {}: {}", k, z);
            let off = (phase - want + 180.0).rem_euclid(360.0) - 180.0;
            prop_assert!(off.abs() < 1e-7, "bin {}: {} deg", k, phase);
            prop_assert!((e.coherence[k] - 1.0).abs() < 1e-9, "bin {}: {}", k, e.coherence[k]);
        }
    }
}
