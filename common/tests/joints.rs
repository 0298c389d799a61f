//! Sides of several joints on the simulator: decoupled joints are each the one-joint
//! system (bit for bit), the coupled two-link arm under an exact computed-torque model is
//! the decoupled system (within rounding), with a mass mismatch it stays bounded, and
//! the joint table, the gate and the forgeries act per joint.

use common::forge::{Direction, Forged, Forgery, Mode};
use common::gate::{Gate, Limits, SideLimits, Verdict};
use common::output::{Record, TraceRow};
use common::role::Role;
use common::sample::{JointSample, Sample};
use common::scenario::Scenario;
use common::scheme::Scheme;
use common::sim::{simulate, Simulator};
use std::path::Path;

fn from_toml(text: &str) -> Scenario {
    Scenario::from_toml(text, "test.toml", Path::new("."), "test").unwrap_or_else(|e| panic!("{e}"))
}

fn refused(text: &str) -> String {
    Scenario::from_toml(text, "t.toml", Path::new("."), "t").err().map(|e| e.to_string()).unwrap_or_default()
}

/// The trace lines of joint `j` of every scheme's run of `s`: its values as written, bit
/// for bit.
fn lines(s: &Scenario, j: usize) -> Vec<String> {
    let sim = simulate(s, &s.schemes);
    sim.runs
        .iter()
        .flat_map(|r| r.joints[j].rows.iter().map(|row| TraceRow::new(r.scheme.name(), row).line()))
        .collect()
}

const SHORT: &str = "duration_s = 4.0\n";

#[test]
fn identical_decoupled_joints_are_copies_of_the_one_joint_run_for_every_scheme() {
    let one = from_toml(SHORT);
    let three = from_toml(&format!("{SHORT}joints = 3\n"));
    assert_eq!(three.schemes, Scheme::all());
    let want = lines(&one, 0);
    assert!(want.len() > 4 * 4000, "every scheme, every step");
    for j in 0..3 {
        assert_eq!(lines(&three, j), want, "joint {}", j + 1);
    }
}

#[test]
fn a_joint_takes_the_first_joints_values_but_what_its_table_changes() {
    let s = from_toml(
        "joints = 3\n[master]\nKm = 3.0\nx0 = 0.2\n[joint.3]\nmaster = { x0 = -0.4 }\nslave = { Ks = 6.0 }\n",
    );
    let (j1, j2, j3) = (&s.joints[0], &s.joints[1], &s.joints[2]);
    assert_eq!((j1.models.params.km, j2.models.params.km, j3.models.params.km), (3.0, 3.0, 3.0));
    assert_eq!((j1.xm0, j2.xm0, j3.xm0), (0.2, 0.2, -0.4));
    assert_eq!((j2.models.params.ks, j3.models.params.ks), (4.0, 6.0));
    assert_eq!(s.limits.master.len(), 3);
    // The joints' values are what both sides must agree on.
    let t = from_toml("joints = 3\n[master]\nKm = 3.0\nx0 = 0.2\n[joint.3]\nmaster = { x0 = -0.5 }\n");
    assert_ne!(s.predictor_hash(Scheme::PROPOSED), t.predictor_hash(Scheme::PROPOSED));
    // One joint: the fields (and so the handshake) of before.
    assert!(from_toml("").predictor_fields(Scheme::PROPOSED).iter().all(|(k, _)| !k.starts_with("joint.")));
}

#[test]
fn a_joint_table_that_is_wrong_is_refused_in_one_line_naming_the_field() {
    for (text, want) in [
        ("joints = 17\n", "`joints`: must be 1 to 16, got 17"),
        ("joints = 0\n", "`joints`: must be 1 to 16, got 0"),
        ("joints = 3\n[joint.4]\n", "`joint.4`: names no joint"),
        ("joints = 3\n[joint.1]\n", "`joint.1`: names no joint"),
        ("[joint.2]\n", "`joint.2`: the scenario has one joint"),
        ("joints = 2\n[joint.2]\nmaster = { Mm = -1.0 }\n", "`joint.2.master.Mm`: must be positive"),
        (
            "joints = 2\n[joint.2]\nmaster = { Km = -9.0 }\n",
            "`joint.2.master`: the master closed loop (7), Am, is not stable",
        ),
        ("joints = 2\n[joint.2]\nmaster = { plant = {} }\n", "unknown field `plant`"),
        ("joints = 2\n[joint.2]\nlimits = { force_n = 0.0 }\n", "`joint.2.limits.force_n`: must be positive"),
        ("joints = 3\n[master.arm]\n", "`master.arm`: a two-link arm needs joints = 2, got 3"),
        ("joints = 2\n[slave.arm]\nlc2 = 0.5\n", "`slave.arm.lc2`"),
        ("joints = 2\n[slave.arm]\nmass_error = -1.0\n", "`slave.arm.mass_error`: must be above -1"),
        (
            "joints = 2\n[slave.plant]\nkind = \"ros2\"\n[slave.plant.ros2]\njoint = \"a\"\n",
            "`slave.plant.ros2.joint`: names one joint; the scenario has joints = 2",
        ),
        (
            "joints = 3\n[slave.plant]\nkind = \"ros2\"\n[slave.plant.ros2]\njoints = [\"a\", \"b\"]\n",
            "`slave.plant.ros2.joints`: names 2 joints; the scenario has joints = 3",
        ),
        (
            "joints = 2\n[slave.plant]\nkind = \"ros2\"\n[slave.plant.ros2]\njoints = [\"a\", \"a\"]\n",
            "`slave.plant.ros2.joints[1]`: `a` is named twice",
        ),
        (
            "[slave.plant]\nkind = \"ros2\"\n[slave.plant.ros2]\njoint = \"a\"\njoints = [\"a\"]\n",
            "`slave.plant.ros2.joint`: give `joint` or `joints`, not both",
        ),
        (
            "joints = 2\n[slave.plant]\nkind = \"ros2\"\n[slave.plant.ros2]\njoints = [\"a\", \"\"]\n",
            "`slave.plant.ros2.joints[1]`: must name a joint",
        ),
    ] {
        let got = refused(text);
        assert!(got.contains(want), "{text:?}: got {got:?}, want {want:?}");
        assert_eq!(got.lines().count(), 1, "{got}");
    }
}

#[test]
fn a_ros2_robot_of_several_joints_names_them_in_order_by_default_or_as_given() {
    let ros2 = |extra: &str| {
        let text = format!("joints = 3\n[slave.plant]\nkind = \"ros2\"\n{extra}");
        from_toml(&text).ros2().unwrap().joints
    };
    assert_eq!(ros2(""), ["joint1", "joint2", "joint3"]);
    assert_eq!(ros2("[slave.plant.ros2]\njoints = [\"c\", \"a\", \"b\"]\n"), ["c", "a", "b"]);
    let one = from_toml("[slave.plant]\nkind = \"ros2\"\n[slave.plant.ros2]\njoint = \"wrist\"\n");
    assert_eq!(one.ros2().unwrap().joints, ["wrist"]);
    // External plants of several joints load.
    assert_eq!(from_toml("joints = 4\n[master.plant]\nkind = \"external\"\n").joint_count(), 4);
}

/// `text` with both sides' arms, or (`arm = false`) without: the same joints decoupled.
fn arm_scenario(arm: bool, mass_error: f64) -> Scenario {
    let mut text = "duration_s = 20.0\njoints = 2\n".to_string();
    if arm {
        for side in ["master", "slave"] {
            text += &format!("[{side}.arm]\nmass_error = {mass_error}\n");
        }
    }
    text += "[joint.2]\nmaster = { x0 = 0.3 }\nslave = { x0 = 0.3 }\n";
    text += "operator = { force = { kind = \"sine\", amplitude = 3.0, omega_rad_s = 1.5, phase_rad = 0.5 } }\n";
    from_toml(&text)
}

/// The largest difference of either side's position between `a` and `b`, joint by joint
/// and scheme by scheme.
fn largest_difference(a: &Scenario, b: &Scenario) -> f64 {
    let (sa, sb) = (simulate(a, &a.schemes), simulate(b, &b.schemes));
    let mut worst = 0.0f64;
    for (ra, rb) in sa.runs.iter().zip(&sb.runs) {
        for (ja, jb) in ra.joints.iter().zip(&rb.joints) {
            for (p, q) in ja.rows.iter().zip(&jb.rows) {
                worst = worst.max((p.master.x - q.master.x).abs()).max((p.slave.x - q.slave.x).abs());
            }
        }
    }
    worst
}

#[test]
fn the_arm_under_an_exact_computed_torque_model_is_the_decoupled_system() {
    let (arm, decoupled) = (arm_scenario(true, 0.0), arm_scenario(false, 0.0));
    let worst = largest_difference(&arm, &decoupled);
    eprintln!("exact model: largest position difference over 20 s, every scheme: {worst:.3e} rad");
    assert!(worst < 1e-9, "{worst:e} rad");
    assert!(worst > 0.0, "the arm is integrated, not bypassed");
}

#[test]
fn the_arm_with_a_twenty_percent_mass_error_stays_bounded() {
    let decoupled = simulate(&arm_scenario(false, 0.0), &Scheme::all());
    for mass_error in [0.2, -0.2] {
        let s = arm_scenario(true, mass_error);
        let sim = simulate(&s, &s.schemes);
        for (run, reference) in sim.runs.iter().zip(&decoupled.runs) {
            for (j, (joint, ideal)) in run.joints.iter().zip(&reference.joints).enumerate() {
                let (e, r) = (joint.errors, ideal.errors);
                eprintln!(
                    "mass error {mass_error}: {} joint {}: rms exm {:.4} exs {:.4} (decoupled {:.4} {:.4})",
                    run.scheme,
                    j + 1,
                    e.rms_exm,
                    e.rms_exs,
                    r.rms_exm,
                    r.rms_exs
                );
                let bounded = joint.rows.iter().all(|r| r.master.x.abs() < 3.0 && r.slave.x.abs() < 3.0);
                assert!(bounded && e.max_exm.is_finite() && e.max_exs.is_finite(), "{} joint {j}", run.scheme);
                // The schemes that track position do not drift: the errors of the last 5 s
                // within those of 5 s to 10 s. (Wave variables and TDPA drift in position
                // whatever the plant; under TDPA the model error makes the drift grow.)
                let (middle, last) = (largest(&joint.rows, 5.0, 10.0), largest(&joint.rows, 15.0, 20.01));
                eprintln!("  {} joint {}: largest error 5-10 s {middle:.3}, 15-20 s {last:.3}", run.scheme, j + 1);
                if [Scheme::PROPOSED, Scheme::NO_PREDICTION].contains(&run.scheme) {
                    assert!(last <= 1.5 * middle, "{} joint {j}: {last} against {middle}", run.scheme);
                }
            }
        }
        assert!(largest_difference(&s, &arm_scenario(false, 0.0)) > 1e-4, "the mismatch shows");
    }
}

/// The largest error of either side over the rows of `[from, to)` s.
fn largest(rows: &[common::sim::Row], from: f64, to: f64) -> f64 {
    let within = rows.iter().filter(|r| (from..to).contains(&(r.t_ns as f64 * 1e-9)));
    within.map(|r| r.exm().abs().max(r.exs().abs())).fold(0.0, f64::max)
}

fn sample(joints: &[(f64, f64)], stamp_ns: i64) -> Sample {
    Sample {
        run_id: 0,
        seq: 0,
        stamp_ns,
        delay_in_ns: -1,
        sync: Default::default(),
        joints: joints.iter().map(|&(x, v)| JointSample { x, v, ..JointSample::default() }).collect(),
    }
}

#[test]
fn the_gate_judges_every_joint_against_its_own_limits_and_names_the_one_that_fails() {
    let s = from_toml("joints = 3\n[joint.3]\nlimits = { position_rad = 1.0 }\n");
    assert_eq!(s.limits.master[2], SideLimits { position_rad: 1.0, ..SideLimits::PAPER });
    let mut gate = Gate::new(&s.limits, Role::Master, 1_000_000_000);
    assert_eq!(gate.judge(&sample(&[(0.1, 0.0), (0.2, 0.0), (0.3, 0.0)], 0), 1_000_000, 0), Verdict::Accepted);
    // 2 rad is within joints 1 and 2's limits, not joint 3's.
    assert_eq!(gate.judge(&sample(&[(2.0, 0.0), (2.0, 0.0), (0.3, 0.0)], 10_000_000), 11_000_000, 0), Verdict::Jump);
    assert_eq!(gate.culprit(), Some(0));
    assert_eq!(
        gate.judge(&sample(&[(0.1, 0.0), (0.2, 0.0), (2.0, 0.0)], 1_000_000_000), 1_001_000_000, 0),
        Verdict::Implausible
    );
    assert_eq!(gate.culprit(), Some(2));
    assert_eq!(
        gate.judge(&sample(&[(0.1, 0.0), (0.2, 0.0), (f64::NAN, 0.0)], 1_000_000_000), 1_001_000_000, 0),
        Verdict::Implausible
    );
    assert_eq!(gate.culprit(), Some(2));
    // Another joint count than the run's is never read.
    assert_eq!(gate.judge(&sample(&[(0.1, 0.0), (0.2, 0.0)], 1_000_000_000), 1_001_000_000, 0), Verdict::Implausible);
    assert_eq!(gate.culprit(), None);
    assert_eq!(gate.freshest().map(|s| s.stamp_ns), Some(0));
    let one = Gate::new(&Limits::default(), Role::Master, 1_000_000_000).judge(&sample(&[(0.0, 0.0); 2], 0), 0, 0);
    assert_eq!(one, Verdict::Implausible);
}

#[test]
fn one_forged_joint_is_dropped_and_counted_and_nothing_else_is_lost() {
    let s = from_toml(&format!("{SHORT}joints = 3\n[joint.2]\nmaster = {{ Km = 3.0 }}\n"));
    let forged = [Forged::Position(50.0), Forged::Jump(0.5), Forged::Velocity(100.0), Forged::Force(1e3)];
    let forgeries: Vec<Forgery> = forged
        .iter()
        .enumerate()
        .map(|(i, &forged)| Forgery {
            t_ns: (1000 + 100 * i as i64) * 1_000_000,
            direction: if i % 2 == 0 { Direction::M2s } else { Direction::S2m },
            forged,
            mode: Mode::Extra { after_ns: 1_000_000 },
            joint: 1,
        })
        .collect();
    let steps = s.steps();
    let (mut clean, mut dirty) =
        (Simulator::new(&s, Scheme::PROPOSED), Simulator::with_forgeries(&s, Scheme::PROPOSED, &forgeries));
    for _ in 0..=steps {
        let t = clean.advance();
        assert_eq!(dirty.advance(), t);
        for j in 0..3 {
            let (a, b) = (clean.row(t, j), dirty.row(t, j));
            assert_eq!(TraceRow::new("p", &a).line(), TraceRow::new("p", &b).line(), "t = {t} ns joint {}", j + 1);
        }
    }
    let verdicts: Vec<Verdict> =
        [&dirty.inject_m2s, &dirty.inject_s2m].iter().flat_map(|i| i.forged.iter().map(|v| v.1)).collect();
    assert_eq!(verdicts.len(), 4);
    assert!(verdicts.iter().all(|v| matches!(v, Verdict::Implausible | Verdict::Jump)), "{verdicts:?}");
    assert_eq!(dirty.inject_m2s.genuine_dropped + dirty.inject_s2m.genuine_dropped, 0);
    assert_eq!(dirty.master_gate.culprit().or(dirty.slave_gate.culprit()), None, "the last judged were genuine");
}
