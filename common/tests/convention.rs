//! The delay convention (docs/model.md, "Reading a time-varying delay") at the level of
//! whole simulations: a constant delay is the same channel under both readings, bit for
//! bit; a time-varying one is not; and case (ii)'s per-direction estimate with and
//! without the trend forecast, against the oracle that knows both channels.

use common::scenario::Scenario;
use common::scheme::Scheme;
use common::sim::{simulate, ErrorSummary, Simulator};
use std::path::Path;

fn from_toml(text: &str) -> Scenario {
    Scenario::from_toml(text, "test.toml", Path::new("."), "test").unwrap_or_else(|e| panic!("{e}"))
}

fn rows_bits(s: &Scenario) -> Vec<u64> {
    let sim = simulate(s, &Scheme::all());
    sim.runs
        .iter()
        .flat_map(|r| r.rows())
        .flat_map(|r| [r.master.x, r.master.u, r.master.xmhat, r.slave.x, r.slave.u, r.slave.xshat])
        .map(f64::to_bits)
        .collect()
}

#[test]
fn a_constant_delay_is_the_same_channel_under_both_conventions() {
    let delays = "m2s = { kind = \"constant\", delay_s = 0.3217, jitter = { bound_s = 0.004, seed = 5 } }\n\
                  s2m = { kind = \"constant\", delay_s = 0.4, jitter = { bound_s = 0.002, seed = 6 } }\n";
    let run = |c: &str| rows_bits(&from_toml(&format!("duration_s = 8.0\n[delay]\nconvention = \"{c}\"\n{delays}")));
    let (a, d) = (run("arrival"), run("departure"));
    assert_eq!(a.len(), Scheme::all().len() * 8001 * 6);
    assert!(a == d, "a constant delay must give bit-identical runs under arrival and departure");
}

#[test]
fn a_varying_delay_is_not() {
    // The check above has power: the paper's 0.4 + 0.2 sin t moves the results.
    let run = |c: &str| rows_bits(&from_toml(&format!("duration_s = 8.0\n[delay]\nconvention = \"{c}\"\n")));
    assert!(run("arrival") != run("departure"));
}

/// Case (ii) with `estimate = MODE`: the errors, and the RMS and largest gap between the
/// master-side and slave-side copies of the predictions `xmhat` and `xshat` (the larger
/// of the two at each step).
fn case_ii(mode: &str) -> (ErrorSummary, f64, f64) {
    let s = from_toml(&format!(
        "scheme = \"proposed\"\n[delay]\nm2s = {{ kind = \"sine\", mean_s = 0.4, amplitude_s = 0.2 }}\n\
         s2m = {{ kind = \"sine\", mean_s = 0.5, amplitude_s = 0.3 }}\nestimate = \"{mode}\"\n"
    ));
    let errors = *simulate(&s, &[Scheme::PROPOSED]).runs[0].errors();
    let mut sim = Simulator::new(&s, Scheme::PROPOSED);
    let (mut worst, mut sum) = (0.0f64, 0.0);
    for _ in 0..=s.steps() {
        let row = sim.step();
        let gap = (row.master.xmhat - row.slave.xmhat).abs().max((row.master.xshat - row.slave.xshat).abs());
        worst = worst.max(gap);
        sum += gap * gap;
    }
    (errors, (sum / (s.steps() + 1) as f64).sqrt(), worst)
}

/// The peer's report is the other direction's delay one incoming delay ago; the trend
/// forecasts it to now. Measured against the oracle (each side knows both channels):
/// the printed figures are those of docs/src/results/paper.md; the assertions pin what
/// they show.
#[test]
fn the_trend_forecast_brings_case_ii_towards_the_exact_per_direction_case() {
    let reported = case_ii("per-direction");
    let trend = case_ii("per-direction-trend");
    let oracle = case_ii("oracle");
    for (what, (e, rms_gap, max_gap)) in
        [("per-direction", reported), ("per-direction-trend", trend), ("oracle", oracle)]
    {
        eprintln!(
            "case (ii) {what}: rms exm {:.5} max exm {:.5} rms exs {:.5} max exs {:.5}; copy gap rms {rms_gap:.2e} max {max_gap:.2e}",
            e.rms_exm, e.max_exm, e.rms_exs, e.max_exs
        );
    }
    // The forecast halves the copies' gap and lowers the master's error ...
    assert!(trend.1 < 0.6 * reported.1, "copy gap rms {} vs {}", trend.1, reported.1);
    assert!(trend.0.rms_exm < reported.0.rms_exm, "{:?} vs {:?}", trend.0, reported.0);
    // ... but stays far from the exact case: extrapolating the report over the
    // slave-to-master delay (0.2-0.8 s) misses the sine's curvature, and before the first
    // report arrives (about 1.2 s) the master has only its own incoming delay to go by.
    assert!(oracle.1 < 0.05 * trend.1 && oracle.0.rms_exm < 0.7 * trend.0.rms_exm, "{oracle:?} vs {trend:?}");
}
