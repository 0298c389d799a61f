//! The rows of transparency.csv: the impedance estimates of an experiment's runs
//! ([`crate::analysis::transparency`]), one row per frequency bin, enough to draw the
//! Bode figure again from the file alone.

use super::Record;
use crate::analysis::transparency::ImpedanceEstimate;
use serde::{Deserialize, Serialize};

/// Which impedance a row is a bin of.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum ImpedanceKind {
    /// The impedance the operator feels at the master: the displayed force over `vm`.
    Zt,
    /// The environment's impedance at the slave: `Fe` over `vs`.
    Ze,
}

/// One frequency bin of one impedance estimate: `experiment`, `condition` and `scheme`
/// name the run it was estimated from, `which` the impedance, `freq_hz` the bin's
/// frequency (Hz), `magnitude_db` `20 log10 |Z|` (dB re 1 N·m·s/rad), `phase_deg`
/// `arg Z` (degrees, in `(-180, 180]`) and `coherence` the bin's coherence (in `[0, 1]`).
/// NaN magnitude and phase where the velocity has no energy at the bin.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TransparencyRow {
    pub experiment: String,
    pub condition: String,
    pub scheme: String,
    pub which: ImpedanceKind,
    pub freq_hz: f64,
    pub magnitude_db: f64,
    pub phase_deg: f64,
    pub coherence: f64,
}

impl Record for TransparencyRow {
    const WHAT: &'static str = "transparency";
}

impl TransparencyRow {
    /// The rows of `estimate`, one per bin in increasing frequency, each naming the run
    /// by `experiment`, `condition` and `scheme`, and the impedance by `which`.
    pub fn of(
        experiment: &str,
        condition: &str,
        scheme: &str,
        which: ImpedanceKind,
        estimate: &ImpedanceEstimate,
    ) -> Vec<Self> {
        let (magnitude, phase) = (estimate.magnitude_db(), estimate.phase_deg());
        (0..estimate.freq_hz.len())
            .map(|k| Self {
                experiment: experiment.to_string(),
                condition: condition.to_string(),
                scheme: scheme.to_string(),
                which,
                freq_hz: estimate.freq_hz[k],
                magnitude_db: magnitude[k],
                phase_deg: phase[k],
                coherence: estimate.coherence[k],
            })
            .collect()
    }
}
