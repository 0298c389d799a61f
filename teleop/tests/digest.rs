//! Results stay bit for bit across refactorings of the core:
//! - `teleop sim` of every scenario in `scenarios/` writes the very `trace.csv` and
//!   `summary.json` whose FNV-1a digests `digests.txt` holds (taken from the code before
//!   the scheme boundary; the figure is drawing, not a result, and is left out);
//! - `teleop replay` of networked recordings made by that older code (both sides, both
//!   schemes, 1.5 s of the per-direction scenario at 500 Hz, in `fixtures/replay`) finds
//!   the node computing every recorded row again, bit for bit.
//!
//! A deliberate change of a result must update `digests.txt` (and say why in the commit).

use common::scenario::fnv1a;
use std::path::{Path, PathBuf};
use std::process::Command;

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).to_path_buf()
}

#[test]
fn every_scenario_simulates_to_the_recorded_digests() {
    let text = std::fs::read_to_string(root().join("tests/digests.txt")).unwrap();
    let want: Vec<(&str, &str, &str)> = text
        .lines()
        .filter(|l| !l.starts_with('#') && !l.trim().is_empty())
        .map(|l| {
            let f: Vec<&str> = l.split_whitespace().collect();
            (f[0], f[1], f[2])
        })
        .collect();
    let mut scenarios: Vec<String> = std::fs::read_dir(root().join("../scenarios"))
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|x| x == "toml"))
        .map(|p| p.file_stem().unwrap().to_string_lossy().into_owned())
        .collect();
    scenarios.sort();
    let listed: Vec<&str> = want.iter().map(|w| w.0).collect();
    for name in &scenarios {
        assert!(listed.contains(&name.as_str()), "scenarios/{name}.toml has no digest in digests.txt");
    }
    let dir = tempfile::tempdir().unwrap();
    let mut wrong = Vec::new();
    for name in &scenarios {
        let out = dir.path().join(name);
        let file = root().join("../scenarios").join(format!("{name}.toml"));
        let o = Command::new(env!("CARGO_BIN_EXE_teleop"))
            .args(["sim", file.to_str().unwrap(), "--out", out.to_str().unwrap()])
            .output()
            .unwrap();
        assert!(o.status.success(), "{name}: {}", String::from_utf8_lossy(&o.stderr));
        for (_, written, digest) in want.iter().filter(|w| w.0 == name) {
            let bytes = std::fs::read(out.join(written)).unwrap();
            let got = format!("{:016x}", fnv1a([bytes.as_slice()]));
            if got != *digest {
                wrong.push(format!("{name} {written}: {got}, recorded {digest}"));
            }
        }
    }
    assert!(wrong.is_empty(), "results changed:\n{}", wrong.join("\n"));
}

#[test]
fn recordings_of_the_older_code_replay_exactly() {
    for scheme in ["proposed", "no-prediction"] {
        for side in ["master", "slave"] {
            let dir = root().join("tests/fixtures/replay").join(scheme).join(side);
            let o = Command::new(env!("CARGO_BIN_EXE_teleop")).arg("replay").arg(&dir).output().unwrap();
            let err = String::from_utf8_lossy(&o.stderr);
            assert!(o.status.success(), "{scheme} {side}: {err}");
            assert!(err.contains("replayed 751 recorded steps") && err.contains("identical to the recording"), "{err}");
        }
    }
}
