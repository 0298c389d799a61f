//! Passivity control on the simulator: TDPA's drift compensation on the paper's nominal
//! run. docs/model.md, section 14, states the figures.

use common::scenario::Scenario;
use common::scheme::Scheme;
use common::sim::{simulate, EnergySummary, Row, SchemeRun};
use std::path::Path;

fn from_toml(text: &str) -> Scenario {
    Scenario::from_toml(text, "test.toml", Path::new("."), "test").unwrap_or_else(|e| panic!("{e}\n{text}"))
}

fn runs(s: &Scenario, schemes: &[Scheme]) -> Vec<SchemeRun> {
    simulate(s, schemes).runs
}

fn rms(values: impl Iterator<Item = f64>) -> f64 {
    let (n, sum) = values.fold((0usize, 0.0), |(n, s), v| (n + 1, s + v * v));
    (sum / n.max(1) as f64).sqrt()
}

/// How far the slave has drifted from the master at the end of a run of the paper's
/// operator (a sine of period `2 pi` s): the mean of `xm - xs` over the last period,
/// where the delay's lag averages out and an offset stays, and the rms of `xm - xs` over
/// the last 5 s.
fn drift(rows: &[Row], step_s: f64) -> (f64, f64) {
    let period = (2.0 * std::f64::consts::PI / step_s).round() as usize;
    let last = &rows[rows.len() - period..];
    let mean = last.iter().map(|r| r.master.x - r.slave.x).sum::<f64>() / last.len() as f64;
    let five = (5.0 / step_s).round() as usize;
    (mean, rms(rows[rows.len() - five..].iter().map(|r| r.master.x - r.slave.x)))
}

/// TDPA's slave accumulates its admittance controller's corrections into the offset of
/// its reference and drifts from the master; the energy-limited compensation pulls the
/// offset back whenever the slave's observer has energy in hand (the master's energy in,
/// in the slave's downward strokes), so that what is left is the correction of one
/// stroke, not the sum of every stroke's.
#[test]
fn tdpa_drift_compensation_removes_most_of_the_slaves_drift() {
    let plain = from_toml("");
    let compensated = from_toml("[schemes.tdpa]\ndrift = \"energy\"\n");
    let step_s = plain.step_ns as f64 * 1e-9;
    let [without, with] = [&plain, &compensated].map(|s| {
        let run = runs(s, &[Scheme::TDPA]).remove(0);
        let e = EnergySummary::of(run.rows());
        assert!(e.channel_energy_min >= -1e-12, "{e:?}");
        drift(run.rows(), step_s)
    });
    eprintln!("tdpa: mean(xm - xs) over the last period, rms(xm - xs) over the last 5 s: {without:?} without, {with:?} with the compensation");
    assert!(without.0 > 1.0, "{without:?}");
    assert!(with.0.abs() < 0.5 * without.0, "{with:?} vs {without:?}");
    assert!(with.1 < 0.65 * without.1, "{with:?} vs {without:?}");
}
