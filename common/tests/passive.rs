//! Passivity control on the simulator: TDPA's drift compensation on the paper's nominal
//! run, the predictive scheme with passivity control (`proposed-passive`) against the
//! paper's (`proposed`) on the paper's run, and every passive scheme on a stiff wall
//! pressed by the operator under the delays and losses of `teleop compare` and two more
//! (a delay step and delay spikes). docs/model.md, sections 14 and 18, states the figures.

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

/// On the paper's nominal run the scheme with passivity control tracks the delay-free
/// target about as well as the paper's scheme, and its channel never generates energy
/// where the paper's does; under the other conditions of the wall test below (on the
/// paper's friction) its channel stays passive too, and the errors are printed.
#[test]
fn proposed_passive_tracks_the_paper_run_about_as_well_as_proposed() {
    for (name, condition) in conditions() {
        let all = runs(&from_toml(&condition), &[Scheme::PROPOSED, Scheme::PROPOSED_PASSIVE]);
        let [p, q] = [&all[0], &all[1]].map(|r| (*r.errors(), EnergySummary::of(r.rows())));
        eprintln!(
            "{name}:
  proposed: {:?} {:?}
  proposed-passive: {:?} {:?}",
            p.0, p.1, q.0, q.1
        );
        assert!(q.1.channel_energy_min >= -1e-9, "{name}: {:?}", q.1);
        if name == "nominal" {
            assert!(q.0.rms_exm < 1.25 * p.0.rms_exm && q.0.rms_exs < 1.25 * p.0.rms_exs, "{:?} vs {:?}", q.0, p.0);
            assert!(p.1.channel_energy_min < -0.1, "{:?}", p.1);
        }
    }
}

/// With its controllers off, the scheme with passivity control is the paper's scheme:
/// the same motion bit for bit, through a blackout and the re-alignment after it
/// (where its samples carry the copies instead of its counters).
#[test]
fn proposed_passive_without_its_controllers_moves_as_proposed() {
    let s = from_toml(
        "duration_s = 12.0\n[channel]\nblackout_m2s = [[4.0, 5.5]]\nblackout_s2m = [[4.0, 5.5]]\n\
         [schemes.proposed-passive]\ncontroller = false\n",
    );
    let all = runs(&s, &[Scheme::PROPOSED, Scheme::PROPOSED_PASSIVE]);
    let (p, q) = (all[0].rows(), all[1].rows());
    assert!(p.iter().any(|r| r.master.safe) && !p.last().unwrap().master.safe, "safe mode and back");
    for (k, (a, b)) in p.iter().zip(q).enumerate() {
        let same = [(a.master.x, b.master.x), (a.slave.x, b.slave.x), (a.master.u, b.master.u), (a.slave.u, b.slave.u)];
        assert!(same.iter().all(|(x, y)| x == y), "row {k}: {a:?} vs {b:?}");
        assert_eq!(a.master.safe, b.master.safe, "row {k}");
    }
}

/// The stiff wall the slave meets: its surface `WALL_AT` above the slave's start, where
/// the paper's slave (which follows a fraction `Kw/Ks` of the master's position) arrives
/// when the operator presses with 4 N m, from 3.5 s to 15.5 s.
const WALL_AT: f64 = 0.12;
const WALL: &str = "[environment]\nkind = \"wall\"\nposition = 0.12\nk = 2000.0\nb = 2.0\n\
    [operator]\nforce = { kind = \"press\", approach_n = 1.0, press_at_s = 3.0, press_n = 4.0, hold_s = 12.0, release_n = -1.0 }\n\
    [schemes.wave]\ndelay_correction = true\n";
const PRESSING_S: std::ops::Range<f64> = 3.5..15.5;

/// The conditions: `teleop compare`'s six, a delay step and delay spikes.
fn conditions() -> Vec<(&'static str, String)> {
    let both = |key: &str, value: &str| format!("{key}_m2s = {value}\n{key}_s2m = {value}\n");
    let delay = |value: &str| format!("[delay]\nm2s = {value}\ns2m = {value}\n");
    let ge = "{ kind = \"gilbert-elliott\", p_gb = 0.01, p_bg = 0.1, loss_good = 0.0, loss_bad = 1.0 }";
    vec![
        ("nominal", String::new()),
        (
            "delay-x2",
            "[delay]\nbound_s = 2.0\nm2s = { kind = \"sine\", mean_s = 0.8, amplitude_s = 0.4 }\n\
             s2m = { kind = \"sine\", mean_s = 0.8, amplitude_s = 0.4 }\n"
                .to_string(),
        ),
        (
            "jitter-20ms",
            "[delay]\nm2s = { kind = \"sine\", mean_s = 0.4, amplitude_s = 0.2, jitter = { bound_s = 0.02, seed = 3 } }\n\
             s2m = { kind = \"sine\", mean_s = 0.4, amplitude_s = 0.2, jitter = { bound_s = 0.02, seed = 4 } }\n"
                .to_string(),
        ),
        ("loss-5%", format!("[channel]\n{}", both("loss", "{ kind = \"bernoulli\", p = 0.05 }"))),
        ("bursts", format!("[channel]\n{}", both("loss", ge))),
        ("blackout-1.5s", format!("[channel]\n{}", both("blackout", "[[9.25, 10.75]]"))),
        ("step-0.2-0.6s", delay("{ kind = \"step\", before_s = 0.2, after_s = 0.6, at_s = 8.0, ramp_s = 0.5 }")),
        (
            "spikes",
            delay(
                "{ kind = \"spikes\", base_s = 0.2, height_s = 0.4, first_s = 5.0, every_s = 3.0, count = 4, \
                 rise_s = 0.5, hold_s = 0.2, fall_s = 0.1 }",
            ),
        ),
    ]
}

/// What a run on the wall shows: the least channel energy, the largest position, how
/// often the slave left the wall while the operator pressed and when it last did (s).
#[derive(Debug, Clone, Copy)]
struct OnTheWall {
    channel_energy_min: f64,
    max_position: f64,
    contact_losses: usize,
    last_loss_s: Option<f64>,
}

impl OnTheWall {
    fn of(rows: &[Row]) -> Self {
        let e = EnergySummary::of(rows);
        let max_position = rows.iter().map(|r| r.master.x.abs().max(r.slave.x.abs())).fold(0.0, f64::max);
        let in_contact: Vec<(f64, bool)> = rows.iter().map(|r| (r.t_ns as f64 * 1e-9, r.slave.x > WALL_AT)).collect();
        let losses: Vec<f64> = in_contact
            .windows(2)
            .filter(|w| w[0].1 && !w[1].1 && PRESSING_S.contains(&w[1].0))
            .map(|w| w[1].0)
            .collect();
        let (contact_losses, last_loss_s) = (losses.len(), losses.last().copied());
        Self { channel_energy_min: e.channel_energy_min, max_position, contact_losses, last_loss_s }
    }
}

/// On a stiff wall under every condition, the wave variables (with the delay
/// correction), TDPA and the predictive scheme with passivity control keep the channel
/// passive; every scheme stays bounded. The paper's scheme alone lets the channel
/// generate energy in each condition; its slave reaches the wall and, after bouncing
/// at the impact, stays on it from 8 s to the end of the press, as the passive
/// one's does.
#[test]
fn on_a_stiff_wall_every_passive_scheme_keeps_its_channel_passive() {
    let schemes = [Scheme::PROPOSED, Scheme::PROPOSED_PASSIVE, Scheme::TDPA, Scheme::WAVE];
    for (name, condition) in conditions() {
        let s = from_toml(&format!("{WALL}{condition}"));
        for run in runs(&s, &schemes) {
            let w = OnTheWall::of(run.rows());
            let e = run.errors();
            eprintln!("{name:>14} {:>16}: rms exm {:.4} exs {:.4} {w:?}", run.scheme.name(), e.rms_exm, e.rms_exs);
            assert!(w.max_position.is_finite() && w.max_position < 2.0, "{name}, {}: {w:?}", run.scheme);
            if run.scheme == Scheme::PROPOSED {
                assert!(w.channel_energy_min < -1e-3, "{name}: {w:?}");
            } else {
                assert!(w.channel_energy_min >= -1e-9, "{name}, {}: {w:?}", run.scheme);
            }
            if [Scheme::PROPOSED, Scheme::PROPOSED_PASSIVE].contains(&run.scheme) {
                let reached = run.rows().iter().any(|r| r.slave.x > WALL_AT);
                let on_it_at_the_end_of_the_press = run.rows()[14_000].slave.x > WALL_AT;
                assert!(reached && on_it_at_the_end_of_the_press, "{name}, {}", run.scheme);
                assert!(w.contact_losses <= 15, "{name}, {}: {w:?}", run.scheme);
                assert!(w.last_loss_s.is_none_or(|t| t < 8.0), "{name}, {}: {w:?}", run.scheme);
            }
        }
    }
}
