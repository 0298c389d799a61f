//! 1. Simulation: simulated seconds per wall second of the nominal scenario (both
//!    schemes and the target), the cost of one 1 ms step of each scheme against a step of
//!    the delay-free target loop measured in the same run, and a 50 x 50 sweep in
//!    simulations per second.

use super::{median_time, Report};
use crate::grid::Axis;
use crate::sweep::execute;
use crate::Failure;
use common::scenario::Scenario;
use common::scheme::Scheme;
use common::sim::{simulate, simulate_target};
use std::hint::black_box;
use std::path::Path;

/// Measures and reports section 1; `nominal` is the paper's nominal scenario file.
pub(super) fn measure(report: &mut Report, nominal: &Path) -> Result<(), Failure> {
    let us = |x: f64| x * 1e6;
    let paper = Scenario::paper();
    let steps = (paper.steps() + 1) as f64;
    let t_all = median_time(15, || drop(black_box(simulate(&paper, &Scheme::all()))));
    let t_target = median_time(15, || drop(black_box(simulate_target(&paper))));
    let target = simulate_target(&paper);
    let t_prop = median_time(15, || {
        black_box(crate::sweep::scheme_errors(&paper, Scheme::PROPOSED, &target));
    });
    let t_none = median_time(15, || {
        black_box(crate::sweep::scheme_errors(&paper, Scheme::NO_PREDICTION, &target));
    });
    let step_target = t_target / steps;
    let grid = vec![
        Axis::numeric("delay.*.mean_s", (0..50).map(|i| 0.3 + 0.4 * i as f64 / 49.0).collect()),
        Axis::numeric("delay.*.amplitude_s", (0..50).map(|i| 0.25 * i as f64 / 49.0).collect()),
    ];
    let swept = execute(nominal, grid, Scheme::all(), None, None, true)?;
    report.say("1. simulation (median of 15; the paper's 20 s nominal scenario at 1 ms)".into());
    report.say(format!(
        "  every scheme + target:          {:>9.2} ms  = {:>7.0} simulated s per wall s",
        t_all * 1e3,
        20.0 / t_all
    ));
    report.say(format!(
        "  baseline, the target loop alone: {:>8.2} ms  (whole run = {:.1} x target)",
        t_target * 1e3,
        t_all / t_target
    ));
    for (name, t) in [("proposed:     ", t_prop), ("no prediction:", t_none)] {
        report.say(format!(
            "  one step, {name}         {:>8.3} us  = {:.2} x a step of the target loop ({:.3} us)",
            us(t / steps),
            t / t_target,
            us(step_target)
        ));
    }
    report.say(format!(
        "  sweep 50 x 50 of delay mean x amplitude, {} schemes a point: {} points ({} invalid), {:.1} s on {} threads = {:.0} simulations per s",
        Scheme::all().len(), swept.results.len(), swept.invalid(), swept.elapsed_s, swept.threads, swept.simulations_per_s()
    ));
    report.insert("simulation", serde_json::json!({
        "all_schemes_20s_s": t_all, "target_20s_s": t_target, "simulated_s_per_wall_s": 20.0 / t_all,
        "step_proposed_s": t_prop / steps, "step_no_prediction_s": t_none / steps, "step_target_s": step_target,
        "sweep_points": swept.results.len(), "sweep_s": swept.elapsed_s, "sweep_simulations_per_s": swept.simulations_per_s(),
    }));
    Ok(())
}
