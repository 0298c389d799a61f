//! `teleop compare`: every cell of the default comparison of the nominal scenario, each
//! equal to what `teleop sim` gives for the same scheme and condition; and one networked
//! cell against its simulated cell (real processes: about 10 s, bounded waits).

use common::output::{CompareRow, Record, TraceRow};
use std::path::Path;
use std::time::Duration;
use tests::*;

fn s(v: &str) -> String {
    v.to_string()
}

fn compare(args: &[&str], out: &Path) -> Vec<CompareRow> {
    let mut full = vec![s("compare"), scenario("paper-nominal.toml").display().to_string()];
    full.extend(args.iter().map(|a| a.to_string()));
    full.extend([s("--out"), out.display().to_string()]);
    let (status, log) =
        run_to_end(&bin("teleop"), &full, out.parent().unwrap(), "teleop-compare", Duration::from_secs(600));
    assert!(status.success(), "teleop compare failed:\n{log}");
    CompareRow::read(&std::fs::read_to_string(out.join("compare.csv")).unwrap()).unwrap()
}

fn rms(v: impl Iterator<Item = f64>) -> f64 {
    let (n, sum) = v.fold((0usize, 0.0), |(n, s), x| (n + 1, s + x * x));
    (sum / n as f64).sqrt()
}

fn close(a: f64, b: f64) -> bool {
    a == b || (a - b).abs() <= 1e-12 * b.abs().max(1e-12)
}

#[test]
fn the_default_comparison_has_every_cell_with_the_numbers_of_teleop_sim() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("compare");
    let rows = compare(&[], &out);
    let conditions = ["nominal", "delay-x2", "jitter-20ms", "loss-5%", "bursts", "blackout-1.5s"];
    let schemes = ["proposed", "no-prediction", "wave", "tdpa", "proposed-passive"];
    assert_eq!(rows.len(), conditions.len() * schemes.len());
    for c in conditions {
        let cell = out.join("cells").join(format!("{c}.toml"));
        let sim_out = dir.path().join(format!("sim-{c}"));
        let args = [s("sim"), cell.display().to_string(), s("--out"), sim_out.display().to_string()];
        let (status, log) = run_to_end(&bin("teleop"), &args, dir.path(), "teleop-sim", Duration::from_secs(300));
        assert!(status.success(), "teleop sim {c} failed:\n{log}");
        let summary = json(&sim_out.join("summary.json"));
        let trace = TraceRow::read(&std::fs::read_to_string(sim_out.join("trace.csv")).unwrap()).unwrap();
        for scheme in schemes {
            let row = rows.iter().find(|r| r.condition == c && r.scheme == scheme);
            let row = row.unwrap_or_else(|| panic!("no cell {c} {scheme}"));
            assert!(!row.networked);
            let e = &summary[scheme];
            let field = |k: &str| e[k].as_f64().unwrap_or(f64::NAN);
            let pairs = [
                ("rms_exm", row.rms_exm, field("rms_exm")),
                ("max_exm", row.max_exm, field("max_exm")),
                ("rms_exs", row.rms_exs, field("rms_exs")),
                ("max_exs", row.max_exs, field("max_exs")),
                ("channel_energy_min", row.channel_energy_min, field("channel_energy_min")),
            ];
            // The same numbers: compare.csv has them to the last bit, and serde_json's
            // reading of summary.json may round the last bit the other way.
            for (k, got, want) in pairs {
                assert!((got - want).abs() <= 2.0 * f64::EPSILON * want.abs(), "{c} {scheme} {k}: {got} vs {want}");
            }
            let t: Vec<&TraceRow> = trace.iter().filter(|r| r.scheme == scheme).collect();
            let gap = rms(t.iter().map(|r| r.xm - r.xs));
            let force = rms(t.iter().map(|r| r.port_f_m - r.fe));
            assert!(close(row.rms_xm_xs, gap), "{c} {scheme}: {} vs {gap}", row.rms_xm_xs);
            assert!(close(row.rms_force_error, force), "{c} {scheme}: {} vs {force}", row.rms_force_error);
            let bounded = t.iter().all(|r| r.xm.abs() <= 10.0 && r.xs.abs() <= 10.0);
            assert_eq!(row.bounded, bounded, "{c} {scheme}");
        }
    }
    let md = std::fs::read_to_string(out.join("compare.md")).unwrap();
    assert_eq!(md.lines().count(), 2 + rows.len());
    let svg = std::fs::read_to_string(out.join("compare.svg")).unwrap();
    assert!(svg.starts_with("<svg") && svg.contains("min channel energy"), "{}", &svg[..200.min(svg.len())]);
}

/// A networked cell (the proposed scheme under 5 % loss, 4 s) against the same cell
/// simulated: every error within 10 % (the fidelity bound of tests/networked.rs); a
/// machine stall can spoil a 4 s run, so a spoilt first attempt gets one more.
#[test]
fn a_networked_cell_matches_its_simulated_cell() {
    let _one = exclusive();
    let dir = tempfile::tempdir().unwrap();
    let conditions = dir.path().join("conditions.toml");
    std::fs::write(&conditions, "[[condition]]\nname = \"loss-5%\"\nloss = { kind = \"bernoulli\", p = 0.05 }\n")
        .unwrap();
    let args = ["--conditions", conditions.to_str().unwrap(), "--schemes", "proposed", "--duration", "4"];
    let simulated = compare(&args, &dir.path().join("sim"));
    assert_eq!(simulated.len(), 1);
    let attempt = |k: u32| {
        let net = compare(&[&args[..], &["--networked"]].concat(), &dir.path().join(format!("net-{k}")));
        assert_eq!(net.len(), 1);
        assert!(net[0].networked && net[0].bounded, "{:?}", net[0]);
        let (n, s) = (&net[0], &simulated[0]);
        let ratios = [
            ("rms_exm", n.rms_exm / s.rms_exm),
            ("max_exm", n.max_exm / s.max_exm),
            ("rms_exs", n.rms_exs / s.rms_exs),
            ("max_exs", n.max_exs / s.max_exs),
            ("rms_xm_xs", n.rms_xm_xs / s.rms_xm_xs),
            ("rms_force_error", n.rms_force_error / s.rms_force_error),
            ("channel_energy_min", n.channel_energy_min / s.channel_energy_min),
        ];
        let problems: Vec<String> =
            ratios.iter().filter(|(_, r)| !(0.9..=1.1).contains(r)).map(|(k, r)| format!("{k}: {r}")).collect();
        (problems, net[0].clone())
    };
    let (first, net) = attempt(1);
    if !first.is_empty() {
        eprintln!("first attempt spoilt ({first:?}, {net:?}); trying once more");
        let (second, net) = attempt(2);
        assert!(second.is_empty(), "{first:?} then {second:?}: {net:?} vs {:?}", simulated[0]);
    }
}
