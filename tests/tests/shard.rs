//! `teleop compare` and `teleop sweep` in shards 0/3, 1/3 and 2/3, joined by
//! `teleop merge`: every file of the merged folder is the unsharded run's, byte for
//! byte, and nothing else is there; merge refuses an incomplete set of shards.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::Duration;
use tests::*;

/// Runs `teleop args` to its end in `dir` (its log there) and returns whether it
/// succeeded, with its log.
fn teleop(args: &[String], dir: &Path, name: &str) -> (bool, String) {
    let (status, log) = run_to_end(&bin("teleop"), args, dir, name, Duration::from_secs(300));
    (status.success(), log)
}

/// Every file under `root`, by its path under it, with its bytes.
fn files(root: &Path) -> BTreeMap<PathBuf, Vec<u8>> {
    fn walk(root: &Path, rel: &Path, out: &mut BTreeMap<PathBuf, Vec<u8>>) {
        for entry in std::fs::read_dir(root.join(rel)).unwrap() {
            let entry = entry.unwrap();
            let path = rel.join(entry.file_name());
            if entry.file_type().unwrap().is_dir() {
                walk(root, &path, out);
            } else {
                out.insert(path, std::fs::read(entry.path()).unwrap());
            }
        }
    }
    let mut out = BTreeMap::new();
    walk(root, Path::new(""), &mut out);
    out
}

/// Runs `command` (its arguments before `--out`) whole into `dir/whole`, and as shards
/// 0/3, 1/3 and 2/3 into `dir/shards/K`, merged into `dir/merged`; asserts that the
/// merged folder's files are the whole run's, byte for byte, and gives the shards'
/// folders.
fn whole_equals_merged(command: &[String], dir: &Path) -> Vec<String> {
    let out = |p: &Path| vec!["--out".to_string(), p.display().to_string()];
    let whole = dir.join("whole");
    let (ok, log) = teleop(&[command, &out(&whole)].concat(), dir, "whole");
    assert!(ok, "the whole run failed:\n{log}");
    let mut shards = Vec::new();
    for k in 0..3 {
        let shard = dir.join("shards").join(k.to_string());
        let args = [command, &["--shard".into(), format!("{k}/3")], &out(&shard)].concat();
        let (ok, log) = teleop(&args, dir, &format!("shard-{k}"));
        assert!(ok, "shard {k}/3 failed:\n{log}");
        assert!(shard.join("shard.json").exists(), "shard {k}/3 wrote no shard.json");
        shards.push(shard.display().to_string());
    }
    assert!(!whole.join("shard.json").exists(), "the whole run wrote a manifest");
    let merged = dir.join("merged");
    // The shards in another order than their numbers: merge puts them in order.
    let given = [shards[2].clone(), shards[0].clone(), shards[1].clone()];
    let (ok, log) = teleop(&[&["merge".to_string()], &given[..], &out(&merged)].concat(), dir, "merge");
    assert!(ok, "teleop merge failed:\n{log}");
    let (want, got) = (files(&whole), files(&merged));
    assert_eq!(got.keys().collect::<Vec<_>>(), want.keys().collect::<Vec<_>>(), "the merged folder's files");
    for (path, bytes) in &want {
        assert!(got[path] == *bytes, "{} differs between the whole run and the merged shards", path.display());
    }
    shards
}

fn strings(args: &[&str]) -> Vec<String> {
    args.iter().map(|a| a.to_string()).collect()
}

#[test]
fn merged_shards_of_a_comparison_are_the_whole_comparison() {
    let dir = tempfile::tempdir().unwrap();
    let nominal = scenario("paper-nominal.toml").display().to_string();
    // Two schemes under six conditions: 12 cells, 4 a shard.
    let command = strings(&["compare", &nominal, "--schemes", "proposed,tdpa", "--duration", "2"]);
    let shards = whole_equals_merged(&command, dir.path());
    let whole = files(&dir.path().join("whole"));
    for name in ["compare.csv", "compare.md", "compare.svg", "cells/nominal.toml", "cells/blackout-1.5s.toml"] {
        assert!(whole.contains_key(Path::new(name)), "the comparison wrote no {name}");
    }
    // Without shard 1/3, merge refuses and names it.
    let args = strings(&["merge", &shards[0], &shards[2], "--out", &dir.path().join("part").display().to_string()]);
    let (ok, log) = teleop(&args, dir.path(), "merge-two");
    assert!(!ok && log.contains("error: missing shard 1/3"), "{log}");
}

#[test]
fn merged_shards_of_a_comparison_of_two_joints_are_the_whole_comparison() {
    let dir = tempfile::tempdir().unwrap();
    let arm = scenario("two-link-arm.toml").display().to_string();
    let command = strings(&["compare", &arm, "--schemes", "proposed,wave", "--duration", "2"]);
    whole_equals_merged(&command, dir.path());
    assert!(dir.path().join("whole/compare-joints.csv").exists());
}

#[test]
fn merged_shards_of_a_sweep_are_the_whole_sweep() {
    let dir = tempfile::tempdir().unwrap();
    let nominal = scenario("paper-nominal.toml").display().to_string();
    // 4 x 2 points, one invalid column (a negative delay mean), two schemes for the ratio.
    let command = strings(&[
        "sweep",
        &nominal,
        "--grid",
        "delay.*.mean_s=-0.1:0.5:4",
        "--grid",
        "delay.*.amplitude_s=0,0.1",
        "--scheme",
        "all",
        "--duration",
        "2",
    ]);
    let shards = whole_equals_merged(&command, dir.path());
    let csv = std::fs::read_to_string(dir.path().join("whole/sweep.csv")).unwrap();
    assert_eq!(csv.lines().count(), 1 + 8, "{csv}");
    assert!(csv.contains("invalid: ") && csv.contains(",ok\n"), "{csv}");
    // A shard twice: merge refuses and names both folders.
    let out = dir.path().join("twice").display().to_string();
    let args = strings(&["merge", &shards[0], &shards[1], &shards[2], &shards[1], "--out", &out]);
    let (ok, log) = teleop(&args, dir.path(), "merge-twice");
    assert!(!ok && log.contains(&format!("error: duplicate shard 1/3: {} and {}", shards[1], shards[1])), "{log}");
}

/// The field suite in shards: its contact traces, impedance estimates and heat maps
/// merge into the whole suite's, byte for byte.
#[test]
fn merged_shards_of_the_field_suite_are_the_whole_suite() {
    let dir = tempfile::tempdir().unwrap();
    let nominal = scenario("paper-nominal.toml").display().to_string();
    let command = strings(&["compare", &nominal, "--suite", "field", "--schemes", "proposed,wave"]);
    whole_equals_merged(&command, dir.path());
    let whole = files(&dir.path().join("whole"));
    for name in ["contact.csv", "contact.svg", "transparency.csv", "bode.svg", "heatmap-contact-losses.svg"] {
        assert!(whole.contains_key(Path::new(name)), "the suite wrote no {name}");
    }
}
