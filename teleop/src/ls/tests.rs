use super::*;
use runtime::presence::{ClockStatus, Phase, STATUS_VERSION};

const MS: i64 = 1_000_000;

fn token(run: &str, role: &str, scheme: &str) -> LiveToken {
    LiveToken { run: run.into(), role: role.into(), scheme: scheme.into() }
}

fn status(run: &str, role: &str, scheme: &str, peers: &[&str]) -> Status {
    Status {
        version: STATUS_VERSION,
        run: run.into(),
        role: role.into(),
        scheme: scheme.into(),
        zid: format!("{role}-zid"),
        pid: 100,
        started_unix_ns: 0,
        uptime_ns: 5_000 * MS,
        phase: Phase::Running,
        run_start_unix_ns: Some(1_000 * MS),
        run_time_ns: None,
        step_ns: Some(MS),
        last_step: Some(6000),
        step: None,
        safe: None,
        clock: None,
        peers: peers.iter().map(|p| p.to_string()).collect(),
    }
}

/// Run `a`: master and emulator, the slave gone; run `b`: a lone slave that did not answer.
fn two_runs() -> Vec<RunView> {
    let mut master = status("a", "master", "proposed", &["slave", "emulator"]);
    master.run_time_ns = Some(3_210 * MS);
    master.step = Some(3209);
    master.safe = Some(true);
    master.clock = Some(ClockStatus { offset_ns: 0, error_ns: 0, exchanges: 40 });
    let mut emulator = status("a", "emulator", "any", &["master", "slave"]);
    emulator.run_time_ns = Some(3_250 * MS);
    emulator.clock = Some(ClockStatus { offset_ns: -12_345, error_ns: 31_000, exchanges: 30 });
    // A status without a token (its token already withdrawn) is not a process of the run.
    let stale = status("a", "slave", "proposed", &["master", "emulator"]);
    let tokens = [token("b", "slave", "wave"), token("a", "emulator", "any"), token("a", "master", "proposed")];
    join(tokens, vec![emulator, stale, master])
}

#[test]
fn a_run_lists_its_processes_in_role_order_and_the_roles_they_expect_that_are_missing() {
    let runs = two_runs();
    assert_eq!(runs.len(), 2);
    let a = &runs[0];
    assert_eq!(a.run, "a");
    let roles: Vec<&str> = a.processes.iter().map(|p| p.role.as_str()).collect();
    assert_eq!(roles, ["master", "emulator"]);
    assert_eq!(a.missing, ["slave"]);
    assert_eq!(a.scheme.as_deref(), Some("proposed"), "the emulator's `any` is no scheme");
    assert_eq!(a.run_time_ns, Some(3_210 * MS), "the master's run time, not the longest");
    let b = &runs[1];
    assert_eq!((b.run.as_str(), b.scheme.as_deref(), b.run_time_ns), ("b", Some("wave"), None));
    assert_eq!(b.processes, [ProcessView { role: "slave".into(), scheme: "wave".into(), status: None }]);
    assert!(b.missing.is_empty(), "no status, so nothing known to be expected");
}

#[test]
fn duplicate_tokens_are_one_process_and_two_answers_for_one_role_are_two() {
    let tokens = [
        token("r", "slave", "wave"),
        token("r", "slave", "wave"),
        token("r", "master", "proposed"),
        token("r", "slave-device", "any"),
    ];
    let mut second = status("r", "master", "proposed", &["slave"]);
    second.zid = "other".into();
    let statuses = vec![status("r", "master", "proposed", &["slave"]), second.clone(), second];
    let runs = join(tokens, statuses);
    let procs: Vec<(&str, Option<&str>)> =
        runs[0].processes.iter().map(|p| (p.role.as_str(), p.status.as_ref().map(|s| s.zid.as_str()))).collect();
    assert_eq!(
        procs,
        [("master", Some("master-zid")), ("master", Some("other")), ("slave", None), ("slave-device", None)]
    );
    assert_eq!(runs[0].scheme.as_deref(), Some("proposed,wave"), "sides that disagree show both");
    assert!(runs[0].missing.is_empty());
    // Without any master, the longest run time of the others.
    let mut s1 = status("q", "slave", "wave", &[]);
    s1.run_time_ns = Some(7);
    let mut e1 = status("q", "emulator", "any", &[]);
    e1.run_time_ns = Some(9);
    let q = join([token("q", "slave", "wave"), token("q", "emulator", "any")], vec![s1, e1]);
    assert_eq!((q[0].run_time_ns, q[0].scheme.as_deref()), (Some(9), Some("wave")));
    assert!(join([], vec![status("x", "master", "proposed", &[])]).is_empty());
}

/// A second token in a role's name (another process declared it, under another
/// scheme) gets no status: the role's status says its own scheme.
#[test]
fn a_token_no_status_of_its_scheme_answers_has_none() {
    let tokens = [token("r", "slave", "proposed"), token("r", "slave", "rogue")];
    let runs = join(tokens, vec![status("r", "slave", "proposed", &[])]);
    let procs: Vec<(&str, bool)> = runs[0].processes.iter().map(|p| (p.scheme.as_str(), p.status.is_some())).collect();
    assert_eq!(procs, [("proposed", true), ("rogue", false)]);
}

#[test]
fn changes_name_what_appeared_and_what_went() {
    let before = two_runs();
    let after = join([token("a", "master", "proposed"), token("c", "master", "tdpa")], vec![]);
    let change = |run: &str, role: &str, scheme: &str, change| Change {
        run: run.into(),
        role: role.into(),
        scheme: scheme.into(),
        change,
    };
    assert_eq!(
        changes(&before, &after),
        [
            change("a", "emulator", "any", ChangeKind::Gone),
            change("b", "slave", "wave", ChangeKind::Gone),
            change("c", "master", "tdpa", ChangeKind::Appeared),
        ]
    );
    assert!(changes(&before, &before).is_empty(), "a status that changed is no change");
}

#[test]
fn the_table_has_a_row_per_process_and_per_missing_role() {
    let text = table(&two_runs());
    let want = "\
RUN  ROLE      SCHEME    STATE    RUN TIME  STEP       SAFE  CLOCK OFFSET
a    master    proposed  running  3.21 s    3209/6000  yes   reference
a    emulator  any       running  3.25 s    -          -     -0.012 ms ± 0.031 ms
a    slave     -         missing  -         -          -     -
b    slave     wave      ?        -         -          -     -
";
    assert_eq!(text, want);
    assert_eq!(table(&[]), "no live runs\n");
    assert_eq!(run_time(Some(-500 * MS)), "starts in 0.50 s");
}

#[test]
fn a_change_line_gives_the_time_of_day_in_utc() {
    let c = Change { run: "a".into(), role: "slave".into(), scheme: "wave".into(), change: ChangeKind::Gone };
    // Two days, 1 h 1 min 1 s and a half.
    let t = (2 * 86_400 + 3_661) * 1_000_000_000 + 500 * MS;
    assert_eq!(change_line(t, &c), "01:01:01 UTC  a  slave (wave)  gone");
}

#[test]
fn the_listing_is_json_with_nulls_for_what_is_unknown() {
    let listing = Listing { version: LISTING_VERSION, t_unix_ns: 42, changes: None, runs: two_runs() };
    let v: serde_json::Value = serde_json::from_str(&json_line(&listing).unwrap()).unwrap();
    assert_eq!(v["version"], 1);
    assert!(v.get("changes").is_none(), "a single look has no changes");
    assert_eq!(v["runs"][0]["missing"][0], "slave");
    assert_eq!(v["runs"][0]["processes"][0]["status"]["clock"]["exchanges"], 40);
    assert_eq!(v["runs"][1]["processes"][0]["status"], serde_json::Value::Null);
    assert_eq!(v["runs"][1]["run_time_ns"], serde_json::Value::Null);
}

#[test]
fn a_number_of_seconds_out_of_range_is_named() {
    assert_eq!(seconds("--watch", 0.5, 10.0).unwrap(), Duration::from_millis(500));
    for bad in [0.0, -1.0, f64::NAN, f64::INFINITY, 11.0] {
        let e = seconds("--watch", bad, 10.0).unwrap_err().to_string();
        assert!(e.starts_with("--watch: a number of seconds, more than 0 and at most 10, got "), "{e}");
    }
}
