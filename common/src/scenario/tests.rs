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
    assert_eq!(
        s.schemes,
        vec![Scheme::PROPOSED, Scheme::NO_PREDICTION, Scheme::WAVE, Scheme::TDPA, Scheme::PROPOSED_PASSIVE]
    );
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
            "s.toml: `scheme`: unknown scheme `best` (known: proposed, no-prediction, wave, tdpa, proposed-passive), or `all`",
        ),
        (
            "[schemes.best]\n",
            "s.toml: `schemes.best`: unknown scheme `best` (known: proposed, no-prediction, wave, tdpa, proposed-passive)",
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
        ("[schemes.tdpa]\ndrift = \"position\"\n", "s.toml: `schemes.tdpa`: unknown variant `position`"),
        (
            "[schemes.tdpa]\ndrift_limit = 0.0\n",
            "s.toml: `schemes.tdpa.drift_limit`: must be a finite positive number, got 0",
        ),
        (
            "[schemes.proposed-passive]\ndrift_gain = -1.0\n",
            "s.toml: `schemes.proposed-passive.drift_gain`: must be a finite number, not negative, got -1",
        ),
        ("[schemes.proposed-passive]\nkp = 1.0\n", "s.toml: `schemes.proposed-passive`: unknown field `kp`"),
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

#[test]
fn environments_are_read_per_joint_with_their_own_keys() {
    use crate::plant::Environment;
    let s = load("joints = 3\n[environment]\nkind = \"wall\"\nk = 800.0\n[joint.2.environment]\nposition = 0.2\n[joint.3.environment]\nkind = \"hunt-crossley\"\n").unwrap();
    let kinds: Vec<Environment> = s.joints.iter().map(|j| j.environment).collect();
    assert_eq!(kinds[0], Environment::Wall { position: 0.5, k: 800.0, b: 5.0 });
    assert_eq!(kinds[1], Environment::Wall { position: 0.2, k: 800.0, b: 5.0 });
    // A joint of another kind starts from that kind's defaults, not joint 1's `k`.
    assert_eq!(kinds[2], Environment::HuntCrossley { position: 0.5, k: 200.0, lambda: 5.0, n: 1.5 });
    // The predictors keep the paper's friction model whatever the environment.
    assert_eq!(s.joints[0].models, Scenario::paper().joints[0].models);
    assert_eq!(Scenario::paper().joints[0].environment, Environment::paper(&Params::default()));
    assert_eq!(load("[environment]\nkind = \"free\"\n").unwrap().joints[0].environment, Environment::Free);
    let cases = [
        (
            "[environment]\nkind = \"wall\"\nn = 2.0\n",
            "s.toml: `environment.n`: a `wall` environment has no n (it has position, k, b)",
        ),
        ("[environment]\nk = 2.0\n", "s.toml: `environment.k`: a `friction` environment has no k"),
        ("[environment]\nkind = \"wall\"\nk = 0.0\n", "s.toml: `environment.k`: must be positive, got 0"),
        ("[environment]\nkind = \"spring\"\nb = -1.0\n", "s.toml: `environment.b`: must not be negative, got -1"),
        ("[environment]\nkind = \"hunt-crossley\"\nn = 0.5\n", "s.toml: `environment.n`: must be at least 1, got 0.5"),
        ("[environment]\nkind = \"glass\"\n", "unknown variant `glass`"),
    ];
    for (text, want) in cases {
        let e = load(text).unwrap_err();
        assert!(e.contains(want), "{text}: {e}");
    }
}

#[test]
fn operator_profiles_press_and_chirp() {
    let press = "[operator]\nforce = { kind = \"press\", approach_n = 1.0, press_at_s = 3.0, press_n = 4.0, hold_s = 5.0, release_n = -1.0 }\n";
    let s = load(press).unwrap();
    let f = &s.joints[0].operator_force;
    // Ramps of 0.5 s: approach at 1 N, press from 3 s to 4 N, held to 8.5 s, down to
    // -1 N at 9 s, held a second, back to 0 at 10.5 s.
    for (t, want) in
        [(0.25, 0.5), (2.0, 1.0), (3.25, 2.5), (8.0, 4.0), (9.0, -1.0), (9.9, -1.0), (10.25, -0.5), (12.0, 0.0)]
    {
        assert!((f.at(t) - want).abs() < 1e-12, "at {t}: {}", f.at(t));
    }
    let e = load(
        "[operator]\nforce = { kind = \"press\", approach_n = 1.0, press_at_s = 0.1, press_n = 4.0, hold_s = 5.0 }\n",
    )
    .unwrap_err();
    assert!(e.contains("`operator.force.press_at_s`: must be at least ramp_s (0.5), got 0.1"), "{e}");
    let chirp =
        load("[operator]\nforce = { kind = \"chirp\", amplitude = 2.0, f0_hz = 0.1, f1_hz = 5.0, sweep_s = 30.0 }\n")
            .unwrap();
    assert!(matches!(chirp.joints[0].operator_force, Signal::Chirp(c) if c.amplitude == 2.0 && c.f1_hz == 5.0));
    let e =
        load("[operator]\nforce = { kind = \"chirp\", amplitude = 2.0, f0_hz = 0.0, f1_hz = 5.0, sweep_s = 30.0 }\n")
            .unwrap_err();
    assert!(e.contains("`operator.force.f0_hz`: must be positive, got 0"), "{e}");
    let points = load("[operator]\nforce = { kind = \"points\", points = [[0.0, 0.0], [1.0, 2.0]] }\n").unwrap();
    assert_eq!(points.joints[0].operator_force.at(0.5), 1.0);
    let e = load("[operator]\nforce = { kind = \"points\", points = [[1.0, 0.0], [1.0, 2.0]] }\n").unwrap_err();
    assert!(e.contains("`operator.force.points`: line 2: time 1 is not after the previous time 1"), "{e}");
}

#[test]
fn a_delay_step_or_spikes_is_refused_under_arrival_only_when_it_rises_as_fast_as_time() {
    let step = |ramp: f64, convention: &str| {
        load(&format!(
            "[delay]\nconvention = \"{convention}\"\nm2s = {{ kind = \"step\", before_s = 0.2, after_s = 0.6, at_s = 8.0, ramp_s = {ramp} }}\n"
        ))
    };
    let s = step(0.5, "arrival").unwrap();
    assert!((s.delay_m2s.profile.shape_at_s(8.25) - 0.4).abs() < 1e-12);
    assert_eq!(s.delay_m2s.profile.shape_at_s(20.0), 0.6);
    let e = step(0.0, "arrival").unwrap_err();
    assert!(
        e.contains(
            "`delay.m2s.ramp_s`: a rise of 0.39999999999999997 s over ramp_s = 0 s: under convention = \"arrival\""
        ),
        "{e}"
    );
    assert!(step(0.0, "departure").is_ok());
    // A step down is a gap, under either convention.
    let down = load("[delay]\nm2s = { kind = \"step\", before_s = 0.6, after_s = 0.2, at_s = 8.0 }\n").unwrap();
    assert_eq!(down.delay_m2s.profile.shape_at_s(9.0), 0.2);
    let spikes = "[delay]\nm2s = { kind = \"spikes\", base_s = 0.1, height_s = 0.3, first_s = 2.0, every_s = 4.0, count = 3, rise_s = 0.5, hold_s = 0.1, fall_s = 0.0 }\n";
    let s = load(spikes).unwrap();
    let p = &s.delay_m2s.profile;
    for (t, want) in [(1.0, 0.1), (2.25, 0.25), (6.55, 0.4), (10.6, 0.4), (10.7, 0.1), (20.0, 0.1)] {
        assert!((p.shape_at_s(t) - want).abs() < 1e-6, "at {t}: {}", p.shape_at_s(t));
    }
    let e = load(&spikes.replace("rise_s = 0.5", "rise_s = 0.2")).unwrap_err();
    assert!(e.contains("`delay.m2s.rise_s`: a rise of height_s = 0.3 s over rise_s = 0.2 s"), "{e}");
    let e = load(&spikes.replace("every_s = 4.0", "every_s = 0.5")).unwrap_err();
    assert!(e.contains("`delay.m2s.every_s`: must be longer than a spike"), "{e}");
}
