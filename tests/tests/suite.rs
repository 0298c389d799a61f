//! `teleop compare --suite field`: every experiment under every condition for every
//! scheme; the passive schemes keep the channel passive on the stiff wall under every
//! condition, the suite shows where `proposed` does not, and its figures and data files
//! are written.

use common::output::{CompareRow, ContactTraceRow, Record, TransparencyRow};
use std::time::Duration;
use tests::*;

#[test]
fn the_field_suite_runs_every_cell_and_shows_which_schemes_stay_passive_on_the_wall() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("suite");
    let args: Vec<String> = [
        "compare",
        &scenario("paper-nominal.toml").display().to_string(),
        "--suite",
        "field",
        "--out",
        &out.display().to_string(),
    ]
    .iter()
    .map(|a| a.to_string())
    .collect();
    let (status, log) = run_to_end(&bin("teleop"), &args, dir.path(), "teleop-suite", Duration::from_secs(600));
    assert!(status.success(), "teleop compare --suite field failed:\n{log}");
    let rows = CompareRow::read(&std::fs::read_to_string(out.join("compare.csv")).unwrap()).unwrap();
    let experiments = ["free", "friction", "wall", "tissue", "chirp"];
    let conditions =
        ["nominal", "delay-x2", "jitter-20ms", "loss-5%", "bursts", "blackout-1.5s", "delay-step", "spikes"];
    let schemes = common::scheme::Scheme::names();
    assert_eq!(rows.len(), experiments.len() * conditions.len() * schemes.len());
    for (i, r) in rows.iter().enumerate() {
        let (e, rest) = (i / (conditions.len() * schemes.len()), i % (conditions.len() * schemes.len()));
        assert_eq!(
            (r.experiment.as_str(), r.condition.as_str(), r.scheme.as_str()),
            (experiments[e], conditions[rest / schemes.len()], schemes[rest % schemes.len()]),
            "row {i}"
        );
        let contact = r.experiment == "wall" || r.experiment == "tissue";
        assert_eq!(r.penetration_max_rad.is_nan(), !contact, "{r:?}");
        assert_eq!(r.transparency_db.is_nan(), r.experiment != "chirp", "{r:?}");
        assert!(r.bounded, "{r:?}");
    }
    let cell = |e: &str, c: &str, s: &str| {
        rows.iter().find(|r| r.experiment == e && r.condition == c && r.scheme == s).unwrap()
    };
    // Wave variables with their delay correction, TDPA and the predictive scheme with
    // passivity control keep the channel passive on the stiff wall whatever the channel.
    for scheme in ["wave", "tdpa", "proposed-passive"] {
        for condition in conditions {
            let r = cell("wall", condition, scheme);
            assert!(r.channel_energy_min >= -1e-9, "{scheme} under {condition}: {r:?}");
        }
    }
    // The paper's scheme alone generates energy in the channel on the wall, under every
    // condition, and its slave leaves the wall while the operator presses.
    for condition in conditions {
        let r = cell("wall", condition, "proposed");
        assert!(r.channel_energy_min < -0.01, "proposed under {condition}: {r:?}");
    }
    assert!(cell("wall", "nominal", "proposed").contact_losses > 0);
    let contact = ContactTraceRow::read(&std::fs::read_to_string(out.join("contact.csv")).unwrap()).unwrap();
    // 16 s at 1 ms from t = 0 to 16 s inclusive, every other row.
    assert_eq!(contact.len(), schemes.len() * 8001);
    assert!(contact.iter().all(|r| r.experiment == "wall" && r.condition == "nominal"));
    let bode = TransparencyRow::read(&std::fs::read_to_string(out.join("transparency.csv")).unwrap()).unwrap();
    assert_eq!(bode.len(), schemes.len() * 2 * 4096);
    for figure in ["compare.svg", "contact.svg", "bode.svg"] {
        let svg = std::fs::read_to_string(out.join(figure)).unwrap();
        assert!(svg.starts_with("<svg") && svg.contains("proposed"), "{figure}");
    }
}
