//! Transparency from a recorded run: the impedance the operator feels at the master,
//! `Zt(jw) = F_displayed(jw) / vm(jw)`, against the environment's, `Ze(jw) = Fe(jw) /
//! vs(jw)`, each estimated from a uniformly sampled force and velocity by Welch-averaged
//! spectra and the H1 estimator (docs/model.md, "Transparency").
//!
//! * [`impedance`]: `Z(f) = S_vf(f) / S_vv(f)` and the coherence
//!   `|S_vf|^2 / (S_vv S_ff)` over Hann-windowed, mean-removed segments overlapping by
//!   half.
//! * [`transparency`]: the magnitude (dB) and phase (degrees) error of `Zt / Ze` over
//!   the bins of a band where both estimates are coherent.

use rustfft::num_complex::Complex;
use rustfft::FftPlanner;
use thiserror::Error;

/// The segment length (samples) [`impedance`] is meant to be called with: 8192, whose
/// resolution `1/(segment step)` at a 1 ms step is 0.122 Hz, with three segments
/// averaged in a 20 s run and thirteen in 60 s. The first bin mixes in what the window
/// cannot resolve: a band should start at the second, 0.244 Hz at 1 ms.
pub const DEFAULT_SEGMENT: usize = 8192;

/// The shortest segment [`impedance`] takes.
pub const MIN_SEGMENT: usize = 4;

/// The coherence both estimates must reach at a bin for [`transparency`] to use it.
pub const COHERENCE_THRESHOLD: f64 = 0.5;

/// Bad input to [`impedance`] or [`transparency`].
#[derive(Debug, Clone, PartialEq, Error)]
pub enum TransparencyError {
    /// The force and the velocity have different numbers of samples.
    #[error("force has {force} samples and velocity {velocity}: they must be sampled together")]
    LengthMismatch {
        /// Samples of the force.
        force: usize,
        /// Samples of the velocity.
        velocity: usize,
    },
    /// The segment is shorter than [`MIN_SEGMENT`].
    #[error("segment of {0} samples: it must be at least {MIN_SEGMENT}")]
    SegmentTooShort(usize),
    /// The step is not a positive finite number of seconds.
    #[error("step of {0} s: it must be positive and finite")]
    BadStep(f64),
    /// The record does not fill one segment.
    #[error("{samples} samples do not fill one segment of {segment}")]
    TooShort {
        /// Samples given.
        samples: usize,
        /// The segment length.
        segment: usize,
    },
    /// A sample is NaN or infinite.
    #[error("{signal} sample {index} is {value}: every sample must be finite")]
    NonFinite {
        /// `force` or `velocity`.
        signal: &'static str,
        /// Its index (from 0).
        index: usize,
        /// Its value.
        value: f64,
    },
    /// Every segment of the velocity is constant: after the mean is removed there is
    /// nothing to divide by.
    #[error("the velocity is constant over every segment: no velocity energy to estimate an impedance from")]
    NoVelocity,
    /// The two estimates were made with different steps or segment lengths, so their
    /// bins are not the same frequencies.
    #[error("the estimates differ in step ({step_s:?} s) or segment ({segment:?} samples): their bins do not match")]
    Mismatch {
        /// The two steps (s).
        step_s: (f64, f64),
        /// The two segment lengths.
        segment: (usize, usize),
    },
    /// The band is not `0 <= low < high`, both finite.
    #[error("band {low} .. {high} Hz: it must be finite with 0 <= low < high")]
    BadBand {
        /// Its lower edge (Hz).
        low: f64,
        /// Its upper edge (Hz).
        high: f64,
    },
    /// No bin of the band has both coherences at or above [`COHERENCE_THRESHOLD`].
    #[error("no bin in {low} .. {high} Hz has a coherence of at least {COHERENCE_THRESHOLD} in both estimates")]
    NoBins {
        /// The band's lower edge (Hz).
        low: f64,
        /// The band's upper edge (Hz).
        high: f64,
    },
}

/// An impedance estimated by [`impedance`]: one entry per frequency bin
/// `f_k = k / (segment step_s)`, `k = 1 ..= segment/2` (the mean, `k = 0`, is removed and
/// left out).
#[derive(Debug, Clone, PartialEq)]
pub struct ImpedanceEstimate {
    /// The sampling step (s) it was made with.
    pub step_s: f64,
    /// The segment length (samples) it was made with.
    pub segment: usize,
    /// How many segments were averaged; with one the coherence is 1 wherever it is
    /// defined, and says nothing.
    pub segments: usize,
    /// The bins' frequencies (Hz), increasing.
    pub freq_hz: Vec<f64>,
    /// `Z(f_k) = S_vf / S_vv`, force over velocity; NaN where `S_vv = 0`.
    pub z: Vec<Complex<f64>>,
    /// `|S_vf|^2 / (S_vv S_ff)` in `[0, 1]`; 0 where `S_vv S_ff = 0`.
    pub coherence: Vec<f64>,
}

impl ImpedanceEstimate {
    /// The frequency resolution (Hz): `1 / (segment step_s)`, the spacing of the bins.
    pub fn resolution_hz(&self) -> f64 {
        1.0 / (self.segment as f64 * self.step_s)
    }

    /// `20 log10 |Z|` at each bin (dB re 1 N·m·s/rad).
    pub fn magnitude_db(&self) -> Vec<f64> {
        self.z.iter().map(|z| 20.0 * z.norm().log10()).collect()
    }

    /// `arg Z` at each bin, in degrees in `(-180, 180]`.
    pub fn phase_deg(&self) -> Vec<f64> {
        self.z.iter().map(|&z| phase_deg(z)).collect()
    }
}

/// The impedance `force / velocity` of a record sampled every `step_s` seconds, by
/// Welch's method: segments of `segment` samples starting every `segment / 2` (samples
/// past the last whole segment are left out), each with its mean removed and a periodic
/// Hann window applied, their cross- and auto-spectra averaged, then
/// `Z = S_vf / S_vv` (H1) and the coherence `|S_vf|^2 / (S_vv S_ff)`.
pub fn impedance(
    force: &[f64],
    velocity: &[f64],
    step_s: f64,
    segment: usize,
) -> Result<ImpedanceEstimate, TransparencyError> {
    check(force, velocity, step_s, segment)?;
    let spectra = Spectra::welch(force, velocity, segment);
    if spectra.vv.iter().all(|&p| p == 0.0) {
        return Err(TransparencyError::NoVelocity);
    }
    let resolution = 1.0 / (segment as f64 * step_s);
    let freq_hz = (1..=segment / 2).map(|k| k as f64 * resolution).collect();
    let z = spectra.vf.iter().zip(&spectra.vv).map(|(&vf, &vv)| vf / vv).collect();
    let coherence = spectra
        .vf
        .iter()
        .zip(spectra.vv.iter().zip(&spectra.ff))
        .map(|(vf, (&vv, &ff))| if vv * ff > 0.0 { (vf.norm_sqr() / (vv * ff)).min(1.0) } else { 0.0 })
        .collect();
    Ok(ImpedanceEstimate { step_s, segment, segments: spectra.segments, freq_hz, z, coherence })
}

/// The input checks of [`impedance`], in the order its errors are listed.
fn check(force: &[f64], velocity: &[f64], step_s: f64, segment: usize) -> Result<(), TransparencyError> {
    if force.len() != velocity.len() {
        return Err(TransparencyError::LengthMismatch { force: force.len(), velocity: velocity.len() });
    }
    if segment < MIN_SEGMENT {
        return Err(TransparencyError::SegmentTooShort(segment));
    }
    if !(step_s.is_finite() && step_s > 0.0) {
        return Err(TransparencyError::BadStep(step_s));
    }
    if force.len() < segment {
        return Err(TransparencyError::TooShort { samples: force.len(), segment });
    }
    for (signal, samples) in [("force", force), ("velocity", velocity)] {
        if let Some((index, &value)) = samples.iter().enumerate().find(|(_, x)| !x.is_finite()) {
            return Err(TransparencyError::NonFinite { signal, index, value });
        }
    }
    Ok(())
}

/// Welch sums over the segments at the bins `k = 1 ..= segment/2`: `vv = sum |V_k|^2`,
/// `ff = sum |F_k|^2`, `vf = sum conj(V_k) F_k`, unscaled (every scale cancels in `Z`
/// and the coherence).
#[derive(Debug)]
struct Spectra {
    segments: usize,
    vv: Vec<f64>,
    ff: Vec<f64>,
    vf: Vec<Complex<f64>>,
}

impl Spectra {
    fn welch(force: &[f64], velocity: &[f64], segment: usize) -> Self {
        let hop = segment / 2;
        let segments = (force.len() - segment) / hop + 1;
        let window = hann(segment);
        let fft = FftPlanner::new().plan_fft_forward(segment);
        let bins = segment / 2;
        let mut out =
            Spectra { segments, vv: vec![0.0; bins], ff: vec![0.0; bins], vf: vec![Complex::new(0.0, 0.0); bins] };
        let (mut v, mut f) = (Vec::with_capacity(segment), Vec::with_capacity(segment));
        for i in 0..segments {
            let range = i * hop..i * hop + segment;
            windowed(&velocity[range.clone()], &window, &mut v);
            windowed(&force[range], &window, &mut f);
            fft.process(&mut v);
            fft.process(&mut f);
            for k in 1..=bins {
                out.vv[k - 1] += v[k].norm_sqr();
                out.ff[k - 1] += f[k].norm_sqr();
                out.vf[k - 1] += v[k].conj() * f[k];
            }
        }
        out
    }
}

/// The periodic Hann window of `n` points, `w_j = (1 - cos(2 pi j / n)) / 2`: overlapped
/// by half, its copies sum to 1.
fn hann(n: usize) -> Vec<f64> {
    (0..n).map(|j| 0.5 * (1.0 - (2.0 * std::f64::consts::PI * j as f64 / n as f64).cos())).collect()
}

/// `out := (x - mean x) w`, as complex numbers; a constant `x` gives exactly zeros.
fn windowed(x: &[f64], window: &[f64], out: &mut Vec<Complex<f64>>) {
    out.clear();
    let constant = x.iter().all(|&a| a == x[0]);
    let mean = if constant { x[0] } else { x.iter().sum::<f64>() / x.len() as f64 };
    out.extend(x.iter().zip(window).map(|(&a, &w)| Complex::new((a - mean) * w, 0.0)));
}

/// How far the operator's impedance is from the environment's over a band: the
/// magnitude error `20 log10 |Zt/Ze|` (dB) and the phase error `arg(Zt/Ze)` (degrees, in
/// `(-180, 180]`) over the bins used.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Transparency {
    /// The bins used: those in the band with both coherences at least
    /// [`COHERENCE_THRESHOLD`].
    pub bins: usize,
    /// The RMS of the magnitude error over the bins used (dB).
    pub rms_magnitude_db: f64,
    /// The magnitude error of largest absolute value, with its sign (dB; positive: the
    /// operator feels more than the environment).
    pub max_magnitude_db: f64,
    /// The RMS of the phase error (degrees).
    pub rms_phase_deg: f64,
    /// The phase error of largest absolute value, with its sign (degrees).
    pub max_phase_deg: f64,
}

/// The transparency errors of `zt` against `ze` over the bins whose frequency lies in
/// `band_hz = (low, high)` (both ends included) and where both coherences are at least
/// [`COHERENCE_THRESHOLD`]. Both estimates must have the same step and segment.
pub fn transparency(
    zt: &ImpedanceEstimate,
    ze: &ImpedanceEstimate,
    band_hz: (f64, f64),
) -> Result<Transparency, TransparencyError> {
    if zt.step_s != ze.step_s || zt.segment != ze.segment {
        return Err(TransparencyError::Mismatch { step_s: (zt.step_s, ze.step_s), segment: (zt.segment, ze.segment) });
    }
    let (low, high) = band_hz;
    if !(low.is_finite() && high.is_finite() && 0.0 <= low && low < high) {
        return Err(TransparencyError::BadBand { low, high });
    }
    let ratios: Vec<Complex<f64>> = (0..zt.freq_hz.len())
        .filter(|&k| (low..=high).contains(&zt.freq_hz[k]))
        .filter(|&k| zt.coherence[k] >= COHERENCE_THRESHOLD && ze.coherence[k] >= COHERENCE_THRESHOLD)
        .map(|k| zt.z[k] / ze.z[k])
        .filter(|r| r.is_finite() && r.norm() > 0.0)
        .collect();
    if ratios.is_empty() {
        return Err(TransparencyError::NoBins { low, high });
    }
    let magnitude: Vec<f64> = ratios.iter().map(|r| 20.0 * r.norm().log10()).collect();
    let phase: Vec<f64> = ratios.iter().map(|&r| phase_deg(r)).collect();
    Ok(Transparency {
        bins: ratios.len(),
        rms_magnitude_db: rms(&magnitude),
        max_magnitude_db: largest(&magnitude),
        rms_phase_deg: rms(&phase),
        max_phase_deg: largest(&phase),
    })
}

/// `arg z` in degrees, in `(-180, 180]`.
fn phase_deg(z: Complex<f64>) -> f64 {
    let deg = z.arg().to_degrees();
    if deg <= -180.0 {
        deg + 360.0
    } else {
        deg
    }
}

fn rms(x: &[f64]) -> f64 {
    (x.iter().map(|a| a * a).sum::<f64>() / x.len() as f64).sqrt()
}

/// The entry of largest absolute value, with its sign (the first of equals).
fn largest(x: &[f64]) -> f64 {
    x.iter().copied().fold(0.0, |m, a| if a.abs() > m.abs() { a } else { m })
}

#[cfg(test)]
mod tests;
