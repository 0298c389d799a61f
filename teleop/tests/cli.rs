//! The `teleop` binary as a user runs it: outputs, exit codes, one-line errors.

use common::output::{Record, TraceRow};
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn teleop(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_teleop")).args(args).output().expect("teleop runs")
}

fn scenario(name: &str) -> String {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../scenarios").join(name).display().to_string()
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

/// Bad input: exit code 2, exactly one line on stderr containing `want`, no panic.
fn assert_input_error(o: &Output, want: &str) {
    let err = stderr(o);
    assert_eq!(o.status.code(), Some(2), "stderr: {err}");
    assert_eq!(err.trim_end().lines().count(), 1, "one line, got: {err}");
    assert!(err.contains(want), "want {want:?} in: {err}");
    assert!(!err.contains("panicked") && !err.contains("backtrace"), "{err}");
}

#[test]
fn sim_writes_trace_summary_and_figure() {
    let dir = tempfile::tempdir().unwrap();
    let out: PathBuf = dir.path().join("nominal");
    let o = teleop(&["sim", &scenario("paper-nominal.toml"), "--duration", "2", "--out", out.to_str().unwrap()]);
    assert!(o.status.success(), "{}", stderr(&o));
    let table = String::from_utf8(o.stdout).unwrap();
    assert!(table.contains("proposed") && table.contains("no-prediction") && table.contains("rms exm"), "{table}");

    let trace = std::fs::read_to_string(out.join("trace.csv")).unwrap();
    assert_eq!(trace.lines().next().unwrap(), TraceRow::columns().join(","));
    let rows = TraceRow::read(&trace).unwrap();
    let schemes = common::scheme::Scheme::all().len();
    assert_eq!(rows.len(), schemes * 2001, "every scheme x 2001 grid points");

    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    for scheme in ["proposed", "no-prediction"] {
        for field in ["rms_exm", "max_exm", "rms_exs", "max_exs"] {
            assert!(summary[scheme][field].as_f64().unwrap() > 0.0, "{scheme}.{field} in {summary}");
        }
    }
    // The file's numbers are the library's, not a second computation.
    let mut s = common::scenario::Scenario::load(Path::new(&scenario("paper-nominal.toml"))).unwrap();
    s.set_timing(2.0, 0.001).unwrap();
    let sim = common::sim::simulate(&s, &[common::scheme::Scheme::PROPOSED]);
    assert_eq!(summary["proposed"]["rms_exm"].as_f64().unwrap(), sim.runs[0].errors().rms_exm);
    let lines = |rows: Vec<String>| rows.join("\n");
    assert_eq!(
        lines(rows[..2001].iter().map(|r| r.line()).collect()),
        lines(sim.runs[0].rows().iter().map(|r| TraceRow::new("proposed", r).line()).collect())
    );

    let svg = std::fs::read_to_string(out.join("figure.svg")).unwrap();
    assert!(svg.starts_with("<svg") || svg.contains("<svg"), "an SVG");
    for label in ["desired", "proposed", "no-prediction", "exm", "exs"] {
        assert!(svg.contains(label), "figure lacks {label}");
    }
}

#[test]
fn sim_runs_only_the_chosen_scheme() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().to_str().unwrap();
    let o =
        teleop(&["sim", &scenario("paper-asymmetric.toml"), "--scheme", "proposed", "--duration", "1", "--out", out]);
    assert!(o.status.success(), "{}", stderr(&o));
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.path().join("summary.json")).unwrap()).unwrap();
    assert_eq!(summary.as_object().unwrap().keys().collect::<Vec<_>>(), vec!["proposed"]);
}

#[test]
fn bad_input_is_one_line_and_exit_code_2() {
    let dir = tempfile::tempdir().unwrap();
    let write = |name: &str, text: &str| {
        let p = dir.path().join(name);
        std::fs::write(&p, text).unwrap();
        p.display().to_string()
    };
    let unknown = write("unknown.toml", "[master]\nMm = 0.03\nMx = 1\n");
    assert_input_error(&teleop(&["sim", &unknown]), "unknown field `Mx`");
    let negative = write("neg.toml", "[slave]\nMs = -0.04\n");
    assert_input_error(&teleop(&["sim", &negative]), "`slave.Ms`: must be positive");
    let unstable = write("unstable.toml", "[master]\nBm = -3.0\n");
    assert_input_error(&teleop(&["analyze", &unstable]), "`master`: the master closed loop (7), Am, is not stable");
    let delay = write("delay.toml", "[delay]\ns2m = { kind = \"constant\", delay_s = -0.2 }\n");
    assert_input_error(&teleop(&["sim", &delay]), "`delay.s2m`: the delay goes negative");
    assert_input_error(&teleop(&["sim", "/nonexistent/x.toml"]), "/nonexistent/x.toml");
    assert_input_error(&teleop(&["sim", &scenario("paper-nominal.toml"), "--step", "0"]), "--step");
    assert_input_error(&teleop(&["sim", &scenario("paper-nominal.toml"), "--duration", "-3"]), "--duration");
    assert_input_error(&teleop(&["sim", &scenario("paper-nominal.toml"), "--scheme", "best"]), "best");
    assert_input_error(&teleop(&["sim", &scenario("paper-nominal.toml"), "--frobnicate"]), "--frobnicate");
    assert_input_error(&teleop(&["fly"]), "fly");
    let nominal = scenario("paper-nominal.toml");
    assert_input_error(&teleop(&["run", &nominal, "--clock-offset", "pilot=1"]), "unknown role `pilot`");
    assert_input_error(&teleop(&["run", &nominal, "--clock-offset", "slave=soon"]), "`soon` is not a number");
}

/// Every subcommand run without a required argument names each missing one and shows
/// its usage line, in clap's words, on one line with exit code 2.
#[test]
fn a_missing_argument_is_named_with_the_usage() {
    use clap::CommandFactory;
    let cli = teleop::Cli::command();
    let mut checked = Vec::new();
    for sub in cli.get_subcommands().filter(|s| !s.is_hide_set()) {
        let required: Vec<String> = sub
            .get_arguments()
            .filter(|a| a.is_required_set())
            .map(|a| {
                let value = a.get_value_names().map_or(a.get_id().as_str().to_uppercase(), |v| v.join(" "));
                a.get_long().map_or(format!("<{value}>"), |long| format!("--{long} <{value}>"))
            })
            .collect();
        if required.is_empty() {
            continue;
        }
        let name = sub.get_name();
        let o = teleop(&[name]);
        assert_input_error(&o, "error: the following required arguments were not provided: ");
        let err = stderr(&o);
        for arg in &required {
            assert!(err.contains(arg), "`teleop {name}`: want {arg} named in: {err}");
        }
        assert!(err.contains(&format!("; usage: teleop {name} ")), "`teleop {name}`: want its usage in: {err}");
        checked.push(name);
    }
    for name in ["sim", "compare", "analyze", "run", "replay", "sweep", "device", "soak", "pki", "export"] {
        assert!(checked.contains(&name), "`teleop {name}` has a required argument: {checked:?}");
    }
    let o = teleop(&["export"]);
    assert_input_error(&o, "not provided: --to <TO>, <DIR>; usage: teleop export --to <TO> <DIR> (try --help)");
}

/// The other usage errors read as clap says them, on one line; a bare `teleop` prints its
/// help on stderr; `--help` and `--version` go to stdout with exit code 0.
#[test]
fn other_usage_errors_and_help() {
    let s = scenario("paper-nominal.toml");
    assert_input_error(
        &teleop(&["sim", &s, "--frobnicate"]),
        "error: unexpected argument '--frobnicate' found; tip: to pass '--frobnicate' as a value, \
         use '-- --frobnicate'; usage: teleop sim <SCENARIO> (try --help)",
    );
    assert_input_error(
        &teleop(&["sim", &s, "--trace", "foo"]),
        "error: invalid value 'foo' for '--trace <TRACE>' [possible values: csv, mcap, both] (try --help)",
    );
    assert_input_error(&teleop(&["fly"]), "error: unrecognized subcommand 'fly'; usage: teleop <COMMAND> (try --help)");
    let bare = teleop(&[]);
    assert_eq!(bare.status.code(), Some(2), "{}", stderr(&bare));
    assert!(stderr(&bare).contains("Usage: teleop <COMMAND>") && stderr(&bare).contains("  sim "), "{}", stderr(&bare));
    for flag in ["--help", "--version"] {
        let o = teleop(&[flag]);
        assert_eq!(o.status.code(), Some(0), "{flag}: {}", stderr(&o));
        assert!(o.stderr.is_empty() && !o.stdout.is_empty(), "{flag}");
    }
    let help = String::from_utf8(teleop(&["sim", "--help"]).stdout).unwrap();
    assert!(help.contains("Usage: teleop sim [OPTIONS] <SCENARIO>"), "{help}");
}

#[test]
fn analyze_reports_gamma_and_passivity() {
    let o = teleop(&["analyze", &scenario("paper-nominal.toml"), "--json"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    // Hand derivation (DC state of the canonical models): sqrt(65799)/9 and sqrt(1.268125).
    assert!((v["gamma_master"].as_f64().unwrap() - 65799f64.sqrt() / 9.0).abs() < 1e-6, "{v}");
    assert!((v["gamma_slave"].as_f64().unwrap() - 1.268125f64.sqrt()).abs() < 1e-6, "{v}");
    assert!((v["gamma_slave_position_only"]["bisection"].as_f64().unwrap() - 0.05).abs() < 1e-6);
    assert!(v["passivity_min"].as_f64().unwrap() < 0.0);
    assert!(v["passivity_min_w"].as_f64().unwrap() > 0.0);
    let text = teleop(&["analyze", &scenario("paper-nominal.toml")]);
    let text = String::from_utf8(text.stdout).unwrap();
    assert!(text.contains("gamma_min master") && text.contains("negative on"), "{text}");
}

#[test]
fn sweep_writes_a_grid_that_matches_single_simulations() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().to_str().unwrap();
    let o = teleop(&[
        "sweep",
        &scenario("paper-nominal.toml"),
        "--grid",
        "delay.*.mean_s=0.1,0.4",
        "--grid",
        "delay.*.amplitude_s=0:0.2:2",
        "--duration",
        "2",
        "--out",
        out,
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let csv = std::fs::read_to_string(dir.path().join("sweep.csv")).unwrap();
    let rows: Vec<&str> = csv.lines().collect();
    assert_eq!(rows.len(), 1 + 4, "{csv}");
    assert!(rows[0].starts_with("delay.*.mean_s,delay.*.amplitude_s,proposed.rms_exm"), "{}", rows[0]);
    // mean 0.1 with amplitude 0.2 goes negative: marked invalid, not silently dropped.
    assert!(
        rows[2].starts_with("0.1,0.2,NaN") && rows[2].contains("invalid: ") && rows[2].contains("goes negative"),
        "{}",
        rows[2]
    );
    // The point (0.4, 0.2) is the nominal scenario: same numbers as the simulator's.
    let nominal: Vec<&str> = rows[4].split(',').collect();
    let mut s = common::scenario::Scenario::load(Path::new(&scenario("paper-nominal.toml"))).unwrap();
    s.set_timing(2.0, 0.001).unwrap();
    let sim = common::sim::simulate(&s, &common::scheme::Scheme::all());
    assert_eq!(nominal[2].parse::<f64>().unwrap(), sim.runs[0].errors().rms_exm);
    assert_eq!(nominal[6].parse::<f64>().unwrap(), sim.runs[1].errors().rms_exm);
    let svg = std::fs::read_to_string(dir.path().join("heatmap.svg")).unwrap();
    assert!(svg.contains("<svg") && svg.contains("ratio rms exm"), "heat map");
    assert_input_error(
        &teleop(&["sweep", &scenario("paper-nominal.toml"), "--grid", "master.Kx=1,2"]),
        "--grid master.Kx: unknown field `Kx`",
    );
    assert_input_error(
        &teleop(&["sweep", &scenario("paper-nominal.toml"), "--grid", "master.Km=1:2"]),
        "expected START:STOP:N",
    );
}

/// Three decoupled joints under the paper's delays (written out, for a sweep to set):
/// joint 2 a copy of joint 1 (the file's defaults), joint 3 with an operator of its own;
/// written into `dir` as `three.toml`.
fn three_joints(dir: &Path) -> PathBuf {
    let path = dir.join("three.toml");
    let text = "joints = 3\n\
                [delay]\n\
                m2s = { kind = \"sine\", mean_s = 0.4, amplitude_s = 0.2 }\n\
                s2m = { kind = \"sine\", mean_s = 0.4, amplitude_s = 0.2 }\n\
                [joint.3]\n\
                operator = { force = { kind = \"sine\", amplitude = 3.0, omega_rad_s = 1.5 } }\n";
    std::fs::write(&path, text).unwrap();
    path
}

/// A scenario file simulated for `duration_s`, every scheme.
fn simulated(path: &Path, duration_s: f64) -> common::sim::Simulation {
    let mut s = common::scenario::Scenario::load(path).unwrap();
    s.set_timing(duration_s, 0.001).unwrap();
    common::sim::simulate(&s, &common::scheme::Scheme::all())
}

/// sweep.csv of three joints: the whole side's columns as for one joint, then each
/// joint's; at the point that is the file itself they are the simulation's, bit for bit
/// (the whole side as summary.json's); the copied joint has the first joint's numbers,
/// the other joint not.
#[test]
fn sweep_of_three_joints_has_each_joints_errors_and_the_whole_sides() {
    let dir = tempfile::tempdir().unwrap();
    let file = three_joints(dir.path());
    let out = dir.path().join("sweep");
    let o = teleop(&[
        "sweep",
        file.to_str().unwrap(),
        "--grid",
        "delay.*.mean_s=0.3,0.4",
        "--duration",
        "1",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let csv = std::fs::read_to_string(out.join("sweep.csv")).unwrap();
    let lines: Vec<&str> = csv.lines().collect();
    assert_eq!(lines.len(), 1 + 2, "{csv}");
    let header: Vec<&str> = lines[0].split(',').collect();
    let schemes = common::scheme::Scheme::all();
    let fields = ["rms_exm", "max_exm", "rms_exs", "max_exs"];
    let mut want = vec!["delay.*.mean_s".to_string()];
    for s in &schemes {
        want.extend(fields.iter().map(|f| format!("{}.{f}", s.name())));
    }
    for s in &schemes {
        for k in 1..=3 {
            want.extend(fields.iter().map(|f| format!("{}.joint{k}.{f}", s.name())));
        }
    }
    want.push("status".into());
    assert_eq!(header, want);
    // Mean 0.4 s is the file's own delay (the paper's).
    let row: Vec<&str> = lines[2].split(',').collect();
    assert!(row[0] == "0.4" && *row.last().unwrap() == "ok", "{}", lines[2]);
    let at = |name: &str| row[header.iter().position(|h| *h == name).unwrap()];
    let value = |name: &str| at(name).parse::<f64>().unwrap();
    let sim = simulated(&file, 1.0);
    for run in &sim.runs {
        let name = run.scheme.name();
        let side = run.side_errors();
        let whole = [side.rms_exm, side.max_exm, side.rms_exs, side.max_exs];
        for (f, w) in fields.iter().zip(whole) {
            assert_eq!(value(&format!("{name}.{f}")), w, "{name}.{f}");
        }
        for (j, joint) in run.joints.iter().enumerate() {
            let e = joint.errors;
            for (f, w) in fields.iter().zip([e.rms_exm, e.max_exm, e.rms_exs, e.max_exs]) {
                assert_eq!(value(&format!("{name}.joint{}.{f}", j + 1)), w, "{name} joint {} {f}", j + 1);
            }
        }
        for f in fields {
            assert_eq!(at(&format!("{name}.joint1.{f}")), at(&format!("{name}.joint2.{f}")), "{name} {f}");
            assert_ne!(at(&format!("{name}.joint1.{f}")), at(&format!("{name}.joint3.{f}")), "{name} {f}");
        }
    }
    let svg = std::fs::read_to_string(out.join("heatmap.svg")).unwrap();
    assert!(svg.contains("<svg") && svg.contains("ratio rms exm"), "heat map");
}

/// A sweep of one joint has no joint columns: its header is as it always was.
#[test]
fn sweep_of_one_joint_keeps_its_columns() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().to_str().unwrap();
    let nominal = scenario("paper-nominal.toml");
    let args = ["sweep", &nominal, "--grid", "slave.Ks=4,6", "--scheme", "proposed", "--duration", "0.5", "--out", out];
    let o = teleop(&args);
    assert!(o.status.success(), "{}", stderr(&o));
    let csv = std::fs::read_to_string(dir.path().join("sweep.csv")).unwrap();
    let header = csv.lines().next().unwrap();
    assert_eq!(header, "slave.Ks,proposed.rms_exm,proposed.max_exm,proposed.rms_exs,proposed.max_exs,status");
}

/// `teleop compare` with `conditions` (a conditions file's text) into `out`.
fn compare(file: &str, conditions: &str, extra: &[&str], out: &Path) -> Output {
    std::fs::create_dir_all(out).unwrap();
    let path = out.join("conditions.toml");
    std::fs::write(&path, conditions).unwrap();
    let mut args = vec!["compare", file, "--conditions", path.to_str().unwrap(), "--out", out.to_str().unwrap()];
    args.extend(extra);
    teleop(&args)
}

/// compare of three joints: compare.csv has the whole side of each cell (summary.json's
/// errors of the cell's scenario, bit for bit; `rms_xm_xs` the RMS over every joint's
/// rows), compare-joints.csv each joint's (the simulation's joints, the copied joint
/// equal to the first, the other not), compare.md a row per joint and one `all` per cell.
#[test]
fn compare_of_three_joints_reports_every_joint_and_the_whole_side() {
    use common::output::{CompareJointRow, CompareRow};
    let dir = tempfile::tempdir().unwrap();
    let file = three_joints(dir.path());
    let out = dir.path().join("compare");
    let conditions = "[[condition]]\nname = \"nominal\"\n[[condition]]\nname = \"lossy\"\nloss = { kind = \"bernoulli\", p = 0.05 }\n";
    let o = compare(file.to_str().unwrap(), conditions, &["--schemes", "proposed,tdpa", "--duration", "1"], &out);
    assert!(o.status.success(), "{}", stderr(&o));
    let sides = CompareRow::read(&std::fs::read_to_string(out.join("compare.csv")).unwrap()).unwrap();
    let joints = CompareJointRow::read(&std::fs::read_to_string(out.join("compare-joints.csv")).unwrap()).unwrap();
    assert_eq!((sides.len(), joints.len()), (4, 12));
    for c in ["nominal", "lossy"] {
        let sim = simulated(&out.join("cells").join(format!("{c}.toml")), 1.0);
        for run in sim.runs.iter().filter(|r| ["proposed", "tdpa"].contains(&r.scheme.name())) {
            let name = run.scheme.name();
            let side = sides.iter().find(|r| r.condition == c && r.scheme == name).unwrap();
            let e = run.side_errors();
            assert_eq!(
                (side.rms_exm, side.max_exm, side.rms_exs, side.max_exs),
                (e.rms_exm, e.max_exm, e.rms_exs, e.max_exs)
            );
            let rows: Vec<&common::sim::Row> = run.joints.iter().flat_map(|j| &j.rows).collect();
            let gap = (rows.iter().map(|r| (r.master.x - r.slave.x).powi(2)).sum::<f64>() / rows.len() as f64).sqrt();
            assert!((side.rms_xm_xs - gap).abs() <= 1e-12 * gap, "{c} {name}: {} vs {gap}", side.rms_xm_xs);
            assert!(side.bounded && !side.networked);
            let of: Vec<&CompareJointRow> = joints.iter().filter(|r| r.condition == c && r.scheme == name).collect();
            assert_eq!(of.iter().map(|r| r.joint).collect::<Vec<_>>(), [1, 2, 3]);
            for (r, j) in of.iter().zip(&run.joints) {
                let e = j.errors;
                assert_eq!((r.rms_exm, r.max_exm, r.rms_exs, r.max_exs), (e.rms_exm, e.max_exm, e.rms_exs, e.max_exs));
            }
            let metrics = |r: &CompareJointRow| CompareJointRow { joint: 0, ..r.clone() };
            // NaN (the metrics that do not apply) is not equal to itself: compare the lines.
            let line = |r: &CompareJointRow| metrics(r).line();
            assert_eq!(line(of[0]), line(of[1]), "{c} {name}: joint 2 is joint 1's copy");
            assert_ne!(line(of[0]), line(of[2]), "{c} {name}");
        }
    }
    let md = std::fs::read_to_string(out.join("compare.md")).unwrap();
    let lines: Vec<&str> = md.lines().collect();
    assert!(lines[0].starts_with("| condition | scheme | joint | rms exm |"), "{md}");
    assert_eq!(lines.len(), 2 + 4 * 4, "{md}");
    assert!(lines[2].starts_with("| nominal | proposed | 1 |") && lines[5].starts_with("| nominal | proposed | all |"));
    assert_eq!(String::from_utf8(o.stdout).unwrap(), md);
    let svg = std::fs::read_to_string(out.join("compare.svg")).unwrap();
    assert!(svg.contains("whole side of 3 joints"), "the figure says what it shows");
}

/// compare of one joint: no compare-joints.csv, the table as it always was.
#[test]
fn compare_of_one_joint_keeps_its_files() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("compare");
    let o = compare(
        &scenario("paper-nominal.toml"),
        "[[condition]]\nname = \"nominal\"\n",
        &["--schemes", "proposed", "--duration", "0.5"],
        &out,
    );
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(!out.join("compare-joints.csv").exists());
    let md = std::fs::read_to_string(out.join("compare.md")).unwrap();
    let head = "| condition | scheme | rms exm | max exm | rms exs | max exs | rms xm-xs | rms force err | min channel energy (J) | bounded |\n\
                |---|---|---:|---:|---:|---:|---:|---:|---:|---|\n";
    assert!(md.starts_with(head) && md.lines().count() == 3, "{md}");
    assert!(md.lines().nth(2).unwrap().starts_with("| nominal | proposed | 0."), "{md}");
}
