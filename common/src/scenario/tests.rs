use super::*;

fn load(text: &str) -> Result<Scenario, String> {
    Scenario::from_toml(text, "s.toml", Path::new("."), "s").map_err(|e| e.to_string())
}

#[test]
fn empty_file_is_the_paper() {
    let s = load("").unwrap();
    assert_eq!(Scenario { name: "paper-nominal".into(), ..s.clone() }, Scenario::paper());
    assert_eq!(s.step_ns, 1_000_000);
    assert_eq!(s.steps(), 20_000);
    assert_eq!(s.schemes, vec![Scheme::PROPOSED, Scheme::NO_PREDICTION, Scheme::WAVE, Scheme::TDPA]);
}

#[test]
fn errors_name_the_field() {
    let cases = [
        ("[master]\nMx = 1.0\n", "s.toml:2:1: unknown field `Mx`"),
        ("[master]\nMm = -1.0\n", "s.toml: `master.Mm`: must be positive, got -1"),
        ("[slave]\nMs = 0.0\n", "s.toml: `slave.Ms`: must be positive, got 0"),
        ("[environment]\ndelta = 0.0\n", "s.toml: `environment.delta`: must be positive, got 0"),
        ("[master]\nKm = -5.0\n", "s.toml: `master`: the master closed loop (7), Am, is not stable"),
        ("[slave]\nKs = -5.0\n", "s.toml: `slave`: the slave closed loop (9), As, is not stable"),
        ("[delay]\nm2s = { kind = \"constant\", delay_s = -0.1 }\n", "s.toml: `delay.m2s`: the delay goes negative"),
        (
            "[delay]\ns2m = { kind = \"sine\", mean_s = 0.1, amplitude_s = 0.2 }\n",
            "s.toml: `delay.s2m`: the delay goes negative",
        ),
        (
            "[delay]\nm2s = { kind = \"constant\", delay_s = 2.0 }\n",
            "s.toml: `delay.m2s`: the delay reaches 2 s, above the bound",
        ),
        ("[delay]\nm2s = { kind = \"constant\", delay_s = 0.1, extra = 1 }\n", "unknown field `extra`"),
        ("[delay]\nm2s = { kind = \"square\", delay_s = 0.1 }\n", "unknown variant `square`"),
        ("[delay]\nestimate = \"profile\"\n", "s.toml: `delay.estimate_profile`: is required"),
        (
            "[delay]\nm2s = { kind = \"sine\", mean_s = 0.5, amplitude_s = 0.4, omega_rad_s = 3.0 }\n",
            "s.toml: `delay.m2s`: amplitude_s * omega_rad_s = 1.2",
        ),
        ("[delay]\nconvention = \"sideways\"\n", "unknown variant `sideways`"),
        ("[delay]\ntrend_window_s = 0.1\n", "s.toml: `delay.trend_window_s`: is only used with"),
        (
            "[delay]\nestimate = \"per-direction-trend\"\ntrend_window_s = -1.0\n",
            "s.toml: `delay.trend_window_s`: must be positive",
        ),
        ("step_s = 0.0\n", "s.toml: `step_s`: must be between"),
        ("duration_s = -1.0\n", "s.toml: `duration_s`: must be a positive number"),
        (
            "[operator]\nforce = { kind = \"trace\", file = \"missing.csv\" }\n",
            "s.toml: `operator.force.file`: ./missing.csv: cannot read",
        ),
        (
            "scheme = \"best\"\n",
            "s.toml: `scheme`: unknown scheme `best` (known: proposed, no-prediction, wave, tdpa), or `all`",
        ),
        (
            "[schemes.best]\n",
            "s.toml: `schemes.best`: unknown scheme `best` (known: proposed, no-prediction, wave, tdpa)",
        ),
        ("[schemes.proposed]\ngain = 2.0\n", "s.toml: `schemes.proposed`: unknown field `gain`"),
        ("[limits]\nposition_rad = 0.0\n", "s.toml: `limits.position_rad`: must be positive, got 0"),
        ("[limits]\nslave = { force_n = -1.0 }\n", "s.toml: `limits.slave.force_n`: must be positive, got -1"),
        ("[limits]\nstamp_margin_s = -0.001\n", "s.toml: `limits.stamp_margin_s`: must not be negative"),
        ("[limits]\nfault_after = 0\n", "s.toml: `limits.fault_after`: must be at least 1"),
        ("[limits]\nmaster = { mass = 1.0 }\n", "unknown field `mass`"),
        ("[master\n", "s.toml:1:"),
        ("[schemes.wave]\nb = 0.0\n", "s.toml: `schemes.wave.b`: the wave impedance must be positive, got 0"),
        ("[schemes.wave]\non_gap = \"skip\"\n", "s.toml: `schemes.wave`: unknown variant `skip`"),
        ("[schemes.tdpa]\nkd = -1.0\n", "s.toml: `schemes.tdpa.kd`: must be a finite number, not negative, got -1"),
        (
            "[channel]\nloss_s2m = { kind = \"bernoulli\", p = 1.5 }\n",
            "s.toml: `channel.loss_s2m.p`: a probability must be in [0, 1]",
        ),
        ("[channel]\nblackout_m2s = [[2.0, 1.0]]\n", "s.toml: `channel.blackout_m2s`: a window is [from_s, to_s]"),
    ];
    for (text, want) in cases {
        let got = load(text).unwrap_err();
        assert!(got.contains(want), "for {text:?}\n got: {got}\nwant: {want}");
        assert!(!got.contains('\n'), "one line: {got}");
    }
}

#[test]
fn the_arrival_convention_is_the_default_and_departure_lifts_the_slope_limit() {
    assert_eq!(load("").unwrap().delay_m2s.convention, DelayConvention::Arrival);
    let fast = "m2s = { kind = \"sine\", mean_s = 0.5, amplitude_s = 0.4, omega_rad_s = 3.0 }\n";
    assert!(load(&format!("[delay]\n{fast}")).is_err());
    let s = load(&format!("[delay]\nconvention = \"departure\"\n{fast}")).unwrap();
    assert_eq!(s.delay_m2s.convention, DelayConvention::Departure);
    // The estimate profile is read at the side's own time: no slope limit.
    let est = "estimate = \"profile\"\nestimate_profile = { kind = \"sine\", mean_s = 0.5, amplitude_s = 0.4, omega_rad_s = 3.0 }\n";
    assert!(load(&format!("[delay]\n{est}")).is_ok());
}

#[test]
fn a_steep_delay_trace_is_refused_under_arrival() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(dir.path().join("d.csv"), "0,0.1\n1,0.2\n1.1,0.35\n").unwrap();
    let path = dir.path().join("s.toml");
    std::fs::write(&path, "[delay]\nm2s = { kind = \"trace\", file = \"d.csv\" }\n").unwrap();
    let e = Scenario::load(&path).unwrap_err().to_string();
    assert!(e.contains("`delay.m2s.file`: a segment rises with slope 1.") && e.contains("T' < 1"), "{e}");
    assert!(!e.contains('\n'));
}

#[test]
fn traces_resolve_relative_to_the_file() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(dir.path().join("f.csv"), "t_s,f\n0,0\n10,10\n").unwrap();
    std::fs::write(dir.path().join("d.csv"), "0,0.1\n10,0.3\n").unwrap();
    let path = dir.path().join("s.toml");
    std::fs::write(
        &path,
        "[operator]\nforce = { kind = \"trace\", file = \"f.csv\" }\n[delay]\nm2s = { kind = \"trace\", file = \"d.csv\", jitter = { bound_s = 0.01, seed = 3 } }\n",
    )
    .unwrap();
    let s = Scenario::load(&path).unwrap();
    assert_eq!(s.joints[0].operator_force.at(2.5), 2.5);
    let (lo, hi) = s.delay_m2s.profile.bounds_s();
    assert!((lo - 0.09).abs() < 1e-15 && (hi - 0.31).abs() < 1e-15, "{lo} {hi}");
}

#[test]
fn a_scheme_is_chosen_by_its_name() {
    assert_eq!(load("scheme = \"no-prediction\"\n").unwrap().schemes, vec![Scheme::NO_PREDICTION]);
    let s = load("scheme = \"proposed\"\n[schemes.proposed]\n").unwrap();
    assert_eq!(s.schemes, vec![Scheme::PROPOSED]);
    assert!(s.node_setup(Scheme::PROPOSED).scheme_params.is_empty());
}
