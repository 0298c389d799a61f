//! The wave-variable, TDPA and passivity-controlled predictive schemes on the simulator:
//! passivity of the channel as the port energy shows it, the passivity observers and
//! controllers, each scheme at zero delay against its own delay-free loop, and the
//! trends of a delay and loss sweep.

use common::model::Models;
use common::role::Role;
use common::scenario::Scenario;
use common::scheme::Scheme;
use common::sim::{simulate, EnergySummary, Row, Simulator};
use std::path::Path;

fn from_toml(text: &str) -> Scenario {
    Scenario::from_toml(text, "test.toml", Path::new("."), "test").unwrap_or_else(|e| panic!("{e}"))
}

/// A scenario with the same delay profile `delay` (a TOML inline table) both ways,
/// `extra` sections after it.
fn scenario(delay: &str, extra: &str) -> Scenario {
    from_toml(&format!("[delay]\nm2s = {delay}\ns2m = {delay}\n{extra}"))
}

fn run(s: &Scenario, scheme: Scheme) -> (Vec<Row>, EnergySummary) {
    let sim = simulate(s, &[scheme]);
    let rows = sim.runs.into_iter().next().unwrap().joints.remove(0).rows;
    let e = EnergySummary::of(&rows);
    (rows, e)
}

const PAPER_DELAY: &str = "{ kind = \"sine\", mean_s = 0.4, amplitude_s = 0.2 }";
/// Faster than the paper's: `T' = 0.9 cos 3t`, up to 0.9.
const FAST_DELAY: &str = "{ kind = \"sine\", mean_s = 0.4, amplitude_s = 0.3, omega_rad_s = 3.0 }";

/// Whether the channel never generated energy: its stored energy never below
/// `-1e-9` times what flowed in.
fn passive(e: &EnergySummary) -> bool {
    e.channel_energy_min >= -1e-9 * e.exchanged()
}

#[test]
fn wave_channel_with_a_constant_delay_never_generates_energy() {
    for delay_s in [0.0, 0.05, 0.4, 0.9] {
        for options in ["", "on_gap = \"zero\"", "drift = \"position\""] {
            let s = scenario(
                &format!("{{ kind = \"constant\", delay_s = {delay_s} }}"),
                &format!("[schemes.wave]\n{options}\n"),
            );
            let (_, e) = run(&s, Scheme::WAVE);
            assert!(e.exchanged() > 1.0, "{delay_s} s {options}: {e:?}");
            assert!(passive(&e), "{delay_s} s {options}: {e:?}");
        }
    }
}

#[test]
fn wave_time_varying_delay_generates_energy_without_the_correction() {
    // The paper's delay (T' up to 0.2): holding the wave over the steps that bring no
    // new sample generates energy, but over 20 s not enough to drive the channel's
    // stored energy below zero (docs/model.md, "Wave variables": this does not
    // reproduce the claim with the paper's delay). With T' up to 0.9 it does.
    let (_, paper) = run(&scenario(PAPER_DELAY, ""), Scheme::WAVE);
    eprintln!("paper delay, held wave: {paper:?}");
    assert!(paper.channel_energy_min >= 0.0, "{paper:?}");
    let (_, fast) = run(&scenario(FAST_DELAY, ""), Scheme::WAVE);
    eprintln!("fast delay, held wave: {fast:?}");
    assert!(fast.channel_energy_min < -0.01 * fast.exchanged(), "{fast:?}");
    for options in ["delay_correction = true", "on_gap = \"zero\"", "delay_correction = true\non_gap = \"zero\""] {
        for delay in [PAPER_DELAY, FAST_DELAY] {
            let (_, e) = run(&scenario(delay, &format!("[schemes.wave]\n{options}\n")), Scheme::WAVE);
            eprintln!("{delay} {options}: {e:?}");
            assert!(passive(&e), "{delay} {options}: {e:?}");
        }
    }
}

/// The observed energy after each step at both ports: at the master, the slave's
/// `E_in` carried by the freshest slave sample minus the master's `E_out` after the
/// step; at the slave the same the other way. Recomputed here from each side's
/// counters and the age of what it used, independently of the law (`scheme` is `tdpa`
/// or `proposed-passive`, whose observers count from the start of a run without
/// re-alignment).
fn observed_min(s: &Scenario, scheme: Scheme) -> (f64, f64) {
    let mut sim = Simulator::new(s, scheme);
    let h = s.step_ns as f64 * 1e-9;
    let (mut em, mut es) = (Vec::new(), Vec::new());
    let (mut worst_m, mut worst_s) = (f64::INFINITY, f64::INFINITY);
    for k in 0..=s.steps() {
        let row = sim.step();
        let (m, sl) = (row.master, row.slave);
        em.push(m.energy);
        es.push(sl.energy);
        let at = |age: Option<i64>| age.map(|a| (k - a / s.step_ns) as usize);
        if !m.safe {
            let peer_in = at(m.age_ns).map_or(0.0, |j| es[j].e_in);
            worst_m = worst_m.min(peer_in - m.energy.after(m.power, h).e_out);
        }
        if !sl.safe {
            let peer_in = at(sl.age_ns).map_or(0.0, |j| em[j].e_in);
            worst_s = worst_s.min(peer_in - sl.energy.after(sl.power, h).e_out);
        }
    }
    (worst_m, worst_s)
}

const JITTERED: &str = "{ kind = \"sine\", mean_s = 0.4, amplitude_s = 0.2, jitter = { bound_s = 0.02, seed = 3 } }";
const LOSSY: &str =
    "[channel]\nloss_m2s = { kind = \"bernoulli\", p = 0.05 }\nloss_s2m = { kind = \"bernoulli\", p = 0.05 }\n";

#[test]
fn tdpa_observed_energy_stays_non_negative_with_the_controller_and_not_without() {
    // With the controllers, and with the drift compensation too (it spends only what
    // the slave's observer has in hand).
    for options in ["", "drift = \"energy\"\n"] {
        let on = scenario(JITTERED, &format!("{LOSSY}[schemes.tdpa]\n{options}"));
        let (m, s) = observed_min(&on, Scheme::TDPA);
        eprintln!("controller on {options:?}: observed minimum master {m:e} J, slave {s:e} J");
        assert!(m >= -1e-12 && s >= -1e-12, "{options}: {m} {s}");
        let (_, e) = run(&on, Scheme::TDPA);
        assert!(passive(&e), "{options}: {e:?}");
    }
    let off = scenario(JITTERED, &format!("{LOSSY}[schemes.tdpa]\ncontroller = false\n"));
    let (m, s) = observed_min(&off, Scheme::TDPA);
    eprintln!("controller off: observed minimum master {m:e} J, slave {s:e} J");
    assert!(m.min(s) < -0.01, "{m} {s}");
    let (_, e) = run(&off, Scheme::TDPA);
    assert!(e.channel_energy_min < -0.01, "{e:?}");
}

/// The predictive scheme with passivity control observes the same energies at its ports
/// as TDPA does at its own (docs/model.md section 20): with its controllers they never go below zero;
/// without them (the paper's scheme's motion) they do, and so does the channel's energy.
#[test]
fn proposed_passive_observed_energy_stays_non_negative_with_the_controller_and_not_without() {
    let on = scenario(JITTERED, LOSSY);
    let (m, s) = observed_min(&on, Scheme::PROPOSED_PASSIVE);
    eprintln!("controller on: observed minimum master {m:e} J, slave {s:e} J");
    assert!(m >= -1e-12 && s >= -1e-12, "{m} {s}");
    let (_, e) = run(&on, Scheme::PROPOSED_PASSIVE);
    assert!(passive(&e), "{e:?}");
    let off = scenario(JITTERED, &format!("{LOSSY}[schemes.proposed-passive]\ncontroller = false\n"));
    let (m, s) = observed_min(&off, Scheme::PROPOSED_PASSIVE);
    eprintln!("controller off: observed minimum master {m:e} J, slave {s:e} J");
    assert!(m.min(s) < -0.01, "{m} {s}");
    let (_, e) = run(&off, Scheme::PROPOSED_PASSIVE);
    assert!(e.channel_energy_min < -0.01, "{e:?}");
}

/// The delay-free loop of the wave and TDPA schemes, integrated here with RK4 from the
/// plants, operator and environment: with no delay the wave channel is transparent
/// (`Fm = Fs`, `vsd = vm`) and TDPA's controllers have nothing to dissipate (`F = Fs`,
/// `xd = xm`). Returns `(xm, xs)` on the grid.
fn delay_free(s: &Scenario, scheme: Scheme) -> Vec<(f64, f64)> {
    let m: &Models = s.models();
    let p = &m.params;
    // xm, vm, w1, w2, xs, vs, xsd
    let f = |t: f64, x: &[f64; 7]| -> [f64; 7] {
        let fh = m.operator.output([x[2], x[3]], x[0]) + 5.0 * t.sin();
        let dw = m.operator.derivative([x[2], x[3]], x[0]);
        let fe = p.friction(x[5]);
        let (fs, dxsd) = if scheme == Scheme::WAVE {
            let (kd, kp) = (1.0, 4.0);
            (kd * (x[1] - x[5]) + kp * (x[6] - x[4]), x[1])
        } else {
            (4.0 * (x[0] - x[4]) - 0.5 * x[5], 0.0)
        };
        let um = -p.alpha * fh - p.bm * x[1] - p.km * x[0] - fs;
        [x[1], (um + fh) / p.mm, dw[0], dw[1], x[5], (fs - fe) / p.ms, dxsd]
    };
    let h = s.step_ns as f64 * 1e-9;
    let mut x = [0.1, 0.0, 0.0, 0.0, 0.1, 0.0, 0.1];
    let mut out = Vec::new();
    for k in 0..=s.steps() {
        out.push((x[0], x[4]));
        let t = k as f64 * h;
        let add = |a: &[f64; 7], b: &[f64; 7], c: f64| std::array::from_fn::<f64, 7, _>(|i| a[i] + c * b[i]);
        let k1 = f(t, &x);
        let k2 = f(t + h / 2.0, &add(&x, &k1, h / 2.0));
        let k3 = f(t + h / 2.0, &add(&x, &k2, h / 2.0));
        let k4 = f(t + h, &add(&x, &k3, h));
        x = std::array::from_fn(|i| x[i] + h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]));
    }
    out
}

#[test]
fn every_scheme_at_zero_delay_is_close_to_its_delay_free_loop() {
    let s = scenario("{ kind = \"constant\", delay_s = 0.0 }", "");
    for scheme in Scheme::all() {
        let (rows, _) = run(&s, scheme);
        let reference: Vec<(f64, f64)> = if scheme == Scheme::WAVE || scheme == Scheme::TDPA {
            delay_free(&s, scheme)
        } else {
            rows.iter().map(|r| (r.target.xm, r.target.xs)).collect()
        };
        let worst =
            rows.iter().zip(&reference).map(|(r, &(xm, xs))| (r.master.x - xm).abs().max((r.slave.x - xs).abs()));
        let worst = worst.fold(0.0f64, f64::max);
        let amplitude = reference.iter().map(|&(xm, xs)| xm.abs().max(xs.abs())).fold(0.0f64, f64::max);
        eprintln!("{scheme}: worst position difference {worst:.2e} rad of amplitude {amplitude:.2}");
        assert!(worst < 1e-2 * amplitude, "{scheme}: {worst} of {amplitude}");
    }
}

fn rms(values: impl Iterator<Item = f64>) -> f64 {
    let (n, sum) = values.fold((0usize, 0.0), |(n, s), v| (n + 1, s + v * v));
    (sum / n.max(1) as f64).sqrt()
}

/// How far the wave slave's reference `xsd` has drifted from the master position it
/// should follow, `xm(t - T)` (constant `T` = 0.2 s): rms over the last 5 s, with Bernoulli
/// loss `p` both ways and the zero wave on a step without a sample.
fn reference_drift(p: f64, options: &str) -> f64 {
    let channel = format!(
        "[channel]\nloss_m2s = {{ kind = \"bernoulli\", p = {p} }}\nloss_s2m = {{ kind = \"bernoulli\", p = {p} }}\n"
    );
    let s = scenario(
        "{ kind = \"constant\", delay_s = 0.2 }",
        &format!("{channel}[schemes.wave]\non_gap = \"zero\"\n{options}\n"),
    );
    let mut sim = Simulator::new(&s, Scheme::WAVE);
    let lag = (0.2e9 as i64 / s.step_ns) as usize;
    let mut xm = Vec::new();
    let mut drift = Vec::new();
    for k in 0..=s.steps() as usize {
        xm.push(sim.step().master.x);
        // The reference at the next step's start against xm one delay before it.
        if k + 1 >= lag && k + 1 - lag < xm.len() {
            drift.push(sim.slave().law_state()[0] - xm[k + 1 - lag]);
        }
    }
    rms(drift[drift.len() - 5000..].iter().copied())
}

/// The wave slave's reference drifts from the master's delayed position, with or
/// without loss; the position term reduces the drift at every loss level. Loss does not
/// make the drift grow here (the zero wave of a lost step loses about `vm h` of
/// position, which follows the master's oscillation instead of accumulating): the
/// expected trend "more drift under more loss" does not reproduce, and this pins it.
#[test]
fn wave_reference_drifts_without_drift_correction_and_the_position_term_reduces_it() {
    let loss = [0.0, 0.05, 0.2];
    let plain: Vec<f64> = loss.iter().map(|&p| reference_drift(p, "")).collect();
    let corrected: Vec<f64> = loss.iter().map(|&p| reference_drift(p, "drift = \"position\"")).collect();
    eprintln!("rms(xsd - xm(t-T)), last 5 s, loss {loss:?}: plain {plain:?}, drift-corrected {corrected:?}");
    assert!(plain.iter().all(|&d| d > 0.05), "{plain:?}");
    assert!(corrected.iter().zip(&plain).all(|(c, p)| c < &(0.8 * p)), "{corrected:?} vs {plain:?}");
    assert!(plain[2] < plain[0], "{plain:?}");
}

/// The known trend of each scheme with a growing constant delay: the paper's schemes
/// move away from the delay-free target loop (rms exm); the wave and TDPA schemes, whose
/// own loop is not the paper's target, lose the coordination of master and slave (rms of
/// `xm - xs`: the wave channel's drift and lag, the TDPA controllers' dissipation).
#[test]
fn a_delay_sweep_shows_each_schemes_trend() {
    let delays = [0.05, 0.2, 0.4, 0.8];
    for scheme in Scheme::all() {
        let errors: Vec<f64> = delays
            .iter()
            .map(|d| {
                let (rows, _) = run(&scenario(&format!("{{ kind = \"constant\", delay_s = {d} }}"), ""), scheme);
                if scheme == Scheme::WAVE || scheme == Scheme::TDPA {
                    rms(rows.iter().map(|r| r.master.x - r.slave.x))
                } else {
                    rms(rows.iter().map(Row::exm))
                }
            })
            .collect();
        eprintln!("{scheme}: trend metric at {delays:?} s: {errors:?}");
        assert!(errors.windows(2).all(|w| w[0] < w[1]), "{scheme}: {errors:?}");
    }
}

/// Simulators that share one scenario's arrival times (a sweep point's schemes) give
/// every scheme the rows it has alone, bit for bit: through jitter, loss and a blackout,
/// under either reading of the delay.
#[test]
fn shared_arrivals_give_each_scheme_its_own_rows() {
    use common::sim::Arrivals;
    for convention in ["arrival", "departure"] {
        let s = from_toml(&format!(
            "duration_s = 4.0\n[delay]\nconvention = \"{convention}\"\n\
             m2s = {{ kind = \"sine\", mean_s = 0.3, amplitude_s = 0.1, omega_rad_s = 2.0, jitter = {{ bound_s = 0.003, seed = 4 }} }}\n\
             s2m = {{ kind = \"sine\", mean_s = 0.2, amplitude_s = 0.15, jitter = {{ bound_s = 0.002, seed = 5 }} }}\n\
             [channel]\nloss_m2s = {{ kind = \"bernoulli\", p = 0.1 }}\nblackout_s2m = [[1.0, 2.5]]\n"
        ));
        let arrivals = Arrivals::of(&s);
        for scheme in Scheme::all() {
            let (alone, _) = run(&s, scheme);
            let mut shared = Simulator::sharing(&s, scheme, &arrivals);
            let rows: Vec<Row> = alone.iter().map(|r| Row { target: r.target, ..shared.step() }).collect();
            // Debug's shortest digits tell any two values apart, and a NaN equals a NaN.
            for (k, (r, a)) in rows.iter().zip(&alone).enumerate() {
                assert_eq!(format!("{r:?}"), format!("{a:?}"), "{scheme} under {convention}, row {k}");
            }
            assert!(rows.iter().any(|r| r.master.safe), "{scheme}: the blackout shows");
        }
    }
}

/// Both directions with one delay and no loss share one release solve: the rows are bit
/// for bit those of the same channel solved per direction (a loss process that never
/// drops keeps the directions apart).
#[test]
fn one_solve_for_both_directions_gives_the_rows_of_two() {
    for convention in ["arrival", "departure"] {
        let delay = "{ kind = \"sine\", mean_s = 0.3, amplitude_s = 0.2, omega_rad_s = 2.0 }";
        let text = |channel: &str| {
            format!("duration_s = 3.0\n[delay]\nconvention = \"{convention}\"\nm2s = {delay}\ns2m = {delay}\n{channel}")
        };
        let shared = from_toml(&text(""));
        let apart = from_toml(&text("[channel]\nloss_s2m = { kind = \"bernoulli\", p = 0.0 }\n"));
        for scheme in Scheme::all() {
            let (a, b) = (run(&shared, scheme).0, run(&apart, scheme).0);
            assert_eq!(a.len(), b.len());
            for (k, (r, q)) in a.iter().zip(&b).enumerate() {
                assert_eq!(format!("{r:?}"), format!("{q:?}"), "{scheme} under {convention}, row {k}");
            }
        }
    }
}

/// The simulator computes the proposed scheme's predictor pair once for both sides
/// exactly while the two copies are alike: at every step of the paper's nominal run (the
/// same delay both ways), and at almost none of a run whose directions differ.
#[test]
fn the_two_copies_are_computed_once_while_they_are_alike() {
    let run = |s: &Scenario| {
        let mut sim = Simulator::new(s, Scheme::PROPOSED);
        for _ in 0..s.steps() {
            sim.step();
        }
        sim.twinned_steps()
    };
    let nominal = Scenario::paper();
    assert_eq!(run(&nominal), nominal.steps() as u64, "nominal");
    let asymmetric = from_toml(
        "[delay]\nm2s = { kind = \"sine\", mean_s = 0.4, amplitude_s = 0.2 }\n\
         s2m = { kind = \"sine\", mean_s = 0.5, amplitude_s = 0.3 }\n",
    );
    let twinned = run(&asymmetric);
    assert!(twinned < asymmetric.steps() as u64 / 20, "asymmetric: {twinned} of {}", asymmetric.steps());
}

/// The simulator steps both sides together ([`common::node::Pair`]), the networked
/// sides each alone ([`common::node::Node::step`]): fed the same samples, they send the
/// same samples and report the same telemetry at every step, bit for bit, through a
/// varying delay and an outage long enough for safe mode and re-alignment (the
/// proposed scheme's takes about 3 s). With the same delay both ways the proposed
/// scheme's two copies of the predictor pair stay alike and the pair computes them once
/// (`twinned_steps`); with different delays they part, and each side computes its own.
#[test]
fn a_pair_steps_as_its_two_nodes_alone() {
    use common::sample::Sample;
    /// Samples by the step they are due at.
    type Line = std::collections::VecDeque<(i64, Sample)>;
    let s = from_toml("duration_s = 8.0\n");
    let steps = s.steps();
    for (scheme, (jm, js)) in Scheme::all().into_iter().flat_map(|scheme| [(scheme, (5, 7)), (scheme, (6, 6))]) {
        let setup = s.node_setup(scheme);
        let mut pair = scheme.pair(setup.clone());
        let (mut master, mut slave) =
            (scheme.node(Role::Master, setup.clone(), None), scheme.node(Role::Slave, setup, None));
        // Each direction delivers a sample 40 to 40 + j steps after it was sent, none
        // sent in [2 s, 3.5 s) (past the 1 s bound).
        let (mut to_m, mut to_s) = (Line::new(), Line::new());
        let due = |q: &mut Line, k: i64| {
            let mut out = Vec::new();
            while q.front().is_some_and(|f| f.0 <= k) {
                out.extend(q.pop_front().map(|f| f.1));
            }
            out
        };
        let mut safe = false;
        for k in 0..steps {
            let t_ns = k * s.step_ns;
            let (am, as_) = (due(&mut to_m, k), due(&mut to_s, k));
            let (pm, ps) = pair.step(t_ns, &am, &as_);
            let (lm, ls) = (master.step(t_ns, &am), slave.step(t_ns, &as_));
            assert_eq!(format!("{pm:?}"), format!("{lm:?}"), "{scheme}: master's sample at step {k}");
            assert_eq!(format!("{ps:?}"), format!("{ls:?}"), "{scheme}: slave's sample at step {k}");
            let (pt, lt) = (
                (pair.master().telemetry()[0], pair.slave().telemetry()[0]),
                (master.telemetry()[0], slave.telemetry()[0]),
            );
            assert_eq!(format!("{pt:?}"), format!("{lt:?}"), "{scheme}: telemetry at step {k}");
            safe |= pt.0.safe;
            if !(2000..3500).contains(&k) {
                to_s.push_back((k + 40 + k % js, pm));
                to_m.push_back((k + 40 + k % jm, ps));
            }
        }
        assert!(safe, "{scheme}: the outage puts the master in safe mode");
        assert!(!pair.master().telemetry()[0].safe, "{scheme}: and it comes back");
        let twinned = pair.twinned_steps();
        match ([Scheme::PROPOSED, Scheme::PROPOSED_PASSIVE].contains(&scheme), jm == js) {
            (true, true) => assert!(twinned > steps as u64 / 2, "{scheme}: {twinned} of {steps} steps twinned"),
            (true, false) => assert!(twinned < steps as u64 / 10, "{scheme}, {jm} and {js}: {twinned} twinned"),
            (false, _) => assert_eq!(twinned, 0, "{scheme}: nothing to twin"),
        }
        eprintln!("{scheme}, delays 40 + k % {js} and 40 + k % {jm}: {twinned} of {steps} steps twinned");
    }
}
