//! The paper's properties, checked on the simulator: the duplicated predictor copies,
//! the predictor error equation (11), convergence in the step, and the qualitative
//! claims of Section V for every scenario in `scenarios/`.

use common::scenario::{Scenario, ScenarioSpec};
use common::scheme::tdpa::TdpaParams;
use common::scheme::wave::WaveParams;
use common::scheme::Scheme;
use common::sim::{simulate, simulate_target, ErrorSummary, Simulator};
use std::path::{Path, PathBuf};

fn scenario_path(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../scenarios").join(format!("{name}.toml"))
}

fn load(name: &str) -> Scenario {
    Scenario::load(&scenario_path(name)).unwrap_or_else(|e| panic!("{e}"))
}

fn from_toml(text: &str) -> Scenario {
    Scenario::from_toml(text, "test.toml", Path::new("."), "test").unwrap_or_else(|e| panic!("{e}"))
}

const PAPER: [&str; 6] = [
    "paper-nominal",
    "paper-wrong-estimate",
    "paper-asymmetric",
    "paper-asymmetric-per-direction",
    "paper-asymmetric-trend",
    "paper-uncertainty",
];

/// Largest difference between the master-side and slave-side predictor states over a run.
fn copy_divergence(s: &Scenario) -> f64 {
    let mut sim = Simulator::new(s, Scheme::PROPOSED);
    let mut worst = 0.0f64;
    for _ in 0..=s.steps() {
        sim.step();
        for (a, b) in sim.master().law_state().iter().zip(sim.slave().law_state()) {
            worst = worst.max((a - b).abs());
        }
    }
    worst
}

#[test]
fn predictor_copies_stay_identical_with_symmetric_measured_delays() {
    let s = load("paper-nominal");
    assert_eq!(copy_divergence(&s), 0.0, "the two copies are fed the same numbers and must not differ at all");
    // Also with jitter, as long as it is the same in both directions.
    let jittered = from_toml(
        "duration_s = 5.0\n[delay]\nm2s = { kind = \"sine\", mean_s = 0.3, amplitude_s = 0.1, jitter = { bound_s = 0.002, seed = 9 } }\n\
         s2m = { kind = \"sine\", mean_s = 0.3, amplitude_s = 0.1, jitter = { bound_s = 0.002, seed = 9 } }\n",
    );
    assert_eq!(copy_divergence(&jittered), 0.0);
}

#[test]
fn predictor_copies_differ_when_the_sides_see_different_delays() {
    // The check above has power: with asymmetric delays the copies do diverge.
    assert!(copy_divergence(&load("paper-asymmetric")) > 1e-3);
    // And a given (wrong) profile instead of the measured age breaks the exact match.
    assert!(copy_divergence(&load("paper-wrong-estimate")) > 1e-6);
}

/// Eq. (11): with a constant delay, `zm~' = Am zm~ + bf (Fhext(t-T) - Fhext(t))`. From rest
/// at zero the physical master and the canonical model start in the same (zero) state, so
/// `xmhat - xm` must equal the 4th state of (11) integrated on its own, up to the
/// integration and sample-hold error, which must shrink with the step.
fn eq11_mismatch(step_s: f64) -> (f64, f64) {
    let s = from_toml(&format!(
        "duration_s = 10.0\nstep_s = {step_s}\n[master]\nx0 = 0.0\n[slave]\nx0 = 0.0\n\
         [delay]\nm2s = {{ kind = \"constant\", delay_s = 0.3 }}\ns2m = {{ kind = \"constant\", delay_s = 0.3 }}\n"
    ));
    let m = s.models();
    let h = s.step_ns as f64 * 1e-9;
    let delay_steps = (0.3 / h).round() as i64;
    let f = |t: f64| s.joints[0].operator_force.at(t);
    let mut sim = Simulator::new(&s, Scheme::PROPOSED);
    let mut z = nalgebra::Vector4::<f64>::zeros();
    let (mut worst, mut scale) = (0.0f64, 0.0f64);
    for k in 0..=s.steps() {
        let row = sim.step();
        let predicted = row.master.xmhat - row.master.x;
        worst = worst.max((predicted - z[3]).abs());
        scale = scale.max(z[3].abs());
        // What the master-side predictor was fed over this step: Fhext at t - T, held.
        let held = if k >= delay_steps { f(((k - delay_steps) * s.step_ns) as f64 * 1e-9) } else { 0.0 };
        let t = k as f64 * h;
        let rate = |t: f64, z: &nalgebra::Vector4<f64>| m.am * z + m.bf * (held - f(t));
        let k1 = rate(t, &z);
        let k2 = rate(t + h / 2.0, &(z + k1 * (h / 2.0)));
        let k3 = rate(t + h / 2.0, &(z + k2 * (h / 2.0)));
        let k4 = rate(t + h, &(z + k3 * h));
        z += (k1 + (k2 + k3) * 2.0 + k4) * (h / 6.0);
    }
    (worst, scale)
}

#[test]
fn predictor_error_obeys_equation_11() {
    let (coarse, scale) = eq11_mismatch(0.002);
    let (fine, _) = eq11_mismatch(0.001);
    eprintln!("eq. (11) mismatch: {coarse:e} at 2 ms, {fine:e} at 1 ms, error scale {scale}");
    assert!(scale > 0.1, "the error itself is not small ({scale}), so the comparison means something");
    assert!(fine < 1e-3 * scale, "mismatch {fine} against an error of size {scale}");
    assert!(
        fine < 0.7 * coarse,
        "the mismatch is a discretisation effect and shrinks with the step: {coarse} -> {fine}"
    );
}

#[test]
fn five_millisecond_delay_stays_on_the_target() {
    let s = from_toml(
        "[delay]\nm2s = { kind = \"constant\", delay_s = 0.005 }\ns2m = { kind = \"constant\", delay_s = 0.005 }\n",
    );
    let sim = simulate(&s, &[Scheme::PROPOSED]);
    let e = *sim.runs[0].errors();
    eprintln!("5 ms delay: {e:?}");
    assert!(e.max_exm < 3e-3 && e.max_exs < 3e-3, "{e:?}");
}

/// The received sample and the history lookups are held over each step (docs/model.md,
/// "One step of a side"), as the real-time loop does. That zero-order hold adds an
/// average lag of h/2 to every delayed signal, so results converge in the step at first
/// order. Halving the step from 1 ms must change every RMS by less than 0.5 %, except the
/// proposed scheme's master error (rms exm, the smallest of all): less than 1.5 %; and the
/// next halving must move it about half as much (first order), so the 1 ms results are
/// close to the step-free limit.
#[test]
fn halving_the_step_changes_the_rms_errors_little_and_at_first_order() {
    let mut problems = Vec::new();
    for name in PAPER {
        let at = |step_s: f64| {
            let mut s = load(name);
            s.set_timing(s.duration_s, step_s).unwrap();
            // The paper's schemes only: the TDPA controllers act per step by design, so
            // they do not converge at first order in the step.
            simulate(&s, &[Scheme::PROPOSED, Scheme::NO_PREDICTION])
        };
        let (a, b, c) = (at(0.001), at(0.0005), at(0.00025));
        for ((ra, rb), rc) in a.runs.iter().zip(&b.runs).zip(&c.runs) {
            let triples = [
                ("rms exm", ra.errors().rms_exm, rb.errors().rms_exm, rc.errors().rms_exm),
                ("rms exs", ra.errors().rms_exs, rb.errors().rms_exs, rc.errors().rms_exs),
            ];
            for (what, x, y, z) in triples {
                let change = (x - y).abs() / y;
                let ratio = (x - y) / (y - z);
                eprintln!(
                    "{name} {} {what}: {x:.6} (1 ms) -> {y:.6} (0.5 ms): {:.3} %, next halving ratio {ratio:.2}",
                    ra.scheme.name(),
                    change * 100.0
                );
                let bound = if ra.scheme == Scheme::PROPOSED && what == "rms exm" { 0.015 } else { 0.005 };
                if change >= bound {
                    problems.push(format!("{name} {:?} {what}: {x} at 1 ms vs {y} at 0.5 ms", ra.scheme));
                }
                if !(1.5..2.6).contains(&ratio) {
                    problems.push(format!("{name} {:?} {what}: not first order, ratio {ratio}", ra.scheme));
                }
            }
        }
    }
    assert!(problems.is_empty(), "{problems:#?}");
}

fn errors(name: &str) -> (ErrorSummary, ErrorSummary, f64) {
    let s = load(name);
    let sim = simulate(&s, &Scheme::all());
    let bound =
        sim.runs.iter().flat_map(|r| r.rows()).map(|r| r.master.x.abs().max(r.slave.x.abs())).fold(0.0, f64::max);
    (*sim.runs[0].errors(), *sim.runs[1].errors(), bound)
}

/// Section V's claims, per scenario. What holds and what does not is pinned here and
/// reported in docs/src/results/paper.md; a change in either direction fails this test.
#[test]
fn the_papers_qualitative_claims() {
    for name in PAPER {
        let (proposed, none, bound) = errors(name);
        // All cases stay bounded (and finite).
        assert!(bound.is_finite() && bound < 5.0, "{name}: |x| reached {bound}");
        // The proposed scheme tracks better than no prediction, on every measure.
        assert!(proposed.rms_exm < none.rms_exm && proposed.rms_exs < none.rms_exs, "{name}: {proposed:?} vs {none:?}");
        assert!(proposed.max_exm < none.max_exm && proposed.max_exs < none.max_exs, "{name}: {proposed:?} vs {none:?}");
        // The master error is smaller than the slave error (proposed scheme), under the
        // paper's arrival reading of the delay: the RMS holds in every case but (iii),
        // where the operator disturbance makes the master's RMS slightly larger; the
        // maximum holds in every case but (ii), where the slower slave-to-master delay
        // gives the master a larger peak (with either estimate).
        let rms_smaller = proposed.rms_exm < proposed.rms_exs;
        let max_smaller = proposed.max_exm < proposed.max_exs;
        assert_eq!(rms_smaller, name != "paper-uncertainty", "{name}: {proposed:?}");
        assert_eq!(max_smaller, !name.starts_with("paper-asymmetric"), "{name}: {proposed:?}");
    }
}

/// Case (ii): using the per-direction delays beats one measured delay for everything.
#[test]
fn per_direction_estimates_help_under_asymmetric_delay() {
    let (single, _, _) = errors("paper-asymmetric");
    let (per_direction, _, _) = errors("paper-asymmetric-per-direction");
    assert!(per_direction.rms_exm < single.rms_exm, "{per_direction:?} vs {single:?}");
    assert!(per_direction.rms_exs < single.rms_exs, "{per_direction:?} vs {single:?}");
}

#[test]
fn the_scenario_files_are_the_papers_values() {
    // The nominal file spells out every default; it must equal the built-in paper values.
    let file = load("paper-nominal");
    assert_eq!(ScenarioSpec { schemes: Default::default(), ..file.spec.clone() }, ScenarioSpec::default());
    // Its [schemes.*] tables spell out each scheme's defaults.
    let table = |name: &str| toml::Value::Table(file.spec.schemes[name].clone());
    assert_eq!(table("wave").try_into::<WaveParams>().unwrap(), WaveParams::default());
    assert_eq!(table("tdpa").try_into::<TdpaParams>().unwrap(), TdpaParams::default());
    assert_eq!(simulate_target(&file, 0).len(), 20_001);
}
