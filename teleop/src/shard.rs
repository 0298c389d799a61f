//! Sharding a batch command for a batch scheduler. `--shard K/N` ([`Shard`]) makes
//! `teleop compare` or `teleop sweep` run only the items (cells, grid points) whose index
//! `i` has `i mod N == K`; the shard's folder then holds the command's row files of
//! those items, any per-item files, and a manifest, `shard.json` ([`Manifest`]), that
//! says which run and which shard it is. [`check_set`] is the rule by which
//! `teleop merge` ([`crate::merge`]) accepts a set of shards as one whole run.

use anyhow::{anyhow, Context};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// `--shard K/N`: shard `index` (K, from 0) of `count` (N, at least 1).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Shard {
    pub index: usize,
    pub count: usize,
}

impl Shard {
    /// Every item: what an unsharded run runs.
    pub const WHOLE: Shard = Shard { index: 0, count: 1 };

    /// Whether item `i` is this shard's.
    pub fn holds(self, i: usize) -> bool {
        i % self.count == self.index
    }

    /// How many of `total` items (indices 0 to `total - 1`) this shard holds.
    pub fn len_of(self, total: usize) -> usize {
        (total + self.count - 1 - self.index) / self.count
    }
}

impl std::fmt::Display for Shard {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}/{}", self.index, self.count)
    }
}

impl std::str::FromStr for Shard {
    type Err = String;

    /// Reads `K/N`: two whole numbers, N at least 1 and K from 0 to N-1.
    fn from_str(text: &str) -> Result<Self, Self::Err> {
        let (k, n) = text.split_once('/').ok_or("expected K/N, shard K (from 0) of N")?;
        let whole = |s: &str| s.trim().parse::<usize>().ok();
        let (Some(index), Some(count)) = (whole(k), whole(n)) else {
            return Err("expected K/N with K and N whole numbers".into());
        };
        if count == 0 {
            return Err("N must be at least 1".into());
        }
        if index >= count {
            return Err(format!("K must be from 0 to N-1 = {}", count - 1));
        }
        Ok(Shard { index, count })
    }
}

/// The manifest's file name in a shard's output folder.
pub const MANIFEST: &str = "shard.json";
/// The manifest's `format`.
pub const FORMAT: &str = "teleop-shard";
/// The manifest's `version`: what this build writes and reads.
pub const VERSION: u32 = 1;

/// The commands that can be sharded.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ShardedCommand {
    Compare,
    Sweep,
}

impl ShardedCommand {
    /// Its name on the command line and in the manifest.
    pub fn name(self) -> &'static str {
        match self {
            ShardedCommand::Compare => "compare",
            ShardedCommand::Sweep => "sweep",
        }
    }
}

/// `shard.json`: which run a shard's folder belongs to and which of its items it holds.
/// Two shards are of one run when everything but `shard` is equal; `run` is the
/// command's own description of the run (its scenario, flags and item list), which
/// `teleop merge` also renders the whole output from.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Manifest {
    /// Always [`FORMAT`].
    pub format: String,
    /// Always [`VERSION`] for this build.
    pub version: u32,
    pub command: ShardedCommand,
    /// K: this shard holds the items `i` with `i mod shards == shard`.
    pub shard: usize,
    /// N.
    pub shards: usize,
    /// How many items the whole run has.
    pub total: usize,
    pub run: serde_json::Value,
}

impl Manifest {
    /// The manifest of `shard` of a run of `command` with `total` items, described by `run`.
    pub fn new(command: ShardedCommand, shard: Shard, total: usize, run: &impl Serialize) -> anyhow::Result<Self> {
        Ok(Self {
            format: FORMAT.into(),
            version: VERSION,
            command,
            shard: shard.index,
            shards: shard.count,
            total,
            run: serde_json::to_value(run).context("cannot describe the run")?,
        })
    }

    /// Which shard it is.
    pub fn shard(&self) -> Shard {
        Shard { index: self.shard, count: self.shards }
    }

    /// Writes `dir/shard.json`.
    pub fn write(&self, dir: &Path) -> anyhow::Result<()> {
        let path = dir.join(MANIFEST);
        let text = serde_json::to_string_pretty(self).context("cannot write the manifest")? + "\n";
        std::fs::write(&path, text).with_context(|| format!("cannot write {}", path.display()))
    }

    /// Reads `dir/shard.json`; a folder without one, a file of another format or
    /// version, or a shard index out of range is an error naming the file.
    pub fn read(dir: &Path) -> anyhow::Result<Self> {
        let path = dir.join(MANIFEST);
        if !dir.is_dir() {
            return Err(anyhow!("{}: no such folder", dir.display()));
        }
        let text = match std::fs::read_to_string(&path) {
            Ok(text) => text,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
                return Err(anyhow!("{}: no {MANIFEST}: not the output of a run with --shard", dir.display()));
            }
            Err(e) => return Err(anyhow!("cannot read {}: {e}", path.display())),
        };
        let m: Manifest = serde_json::from_str(&text).map_err(|e| anyhow!("{}: {e}", path.display()))?;
        if m.format != FORMAT {
            return Err(anyhow!("{}: format `{}`, expected `{FORMAT}`", path.display(), m.format));
        }
        if m.version != VERSION {
            return Err(anyhow!("{}: version {}, this teleop reads version {VERSION}", path.display(), m.version));
        }
        if m.shards == 0 || m.shard >= m.shards {
            return Err(anyhow!("{}: shard {}/{} is not K/N with K from 0 to N-1", path.display(), m.shard, m.shards));
        }
        Ok(m)
    }

    /// The first thing in which `self` and `other` are not of one run, or None.
    fn differs_from(&self, other: &Manifest) -> Option<String> {
        if self.command != other.command {
            return Some(format!("the command ({}, {})", self.command.name(), other.command.name()));
        }
        if self.shards != other.shards {
            return Some(format!("N ({}, {})", self.shards, other.shards));
        }
        if self.total != other.total {
            return Some(format!("the total ({}, {})", self.total, other.total));
        }
        if self.run != other.run {
            let key = match (&self.run, &other.run) {
                (serde_json::Value::Object(a), serde_json::Value::Object(b)) => {
                    let mut keys = a.keys().chain(b.keys());
                    keys.find(|k| a.get(*k) != b.get(*k)).map(|k| format!("run.{k}"))
                }
                _ => None,
            };
            return Some(key.unwrap_or_else(|| "run".into()));
        }
        None
    }
}

/// One shard's output folder and its manifest.
#[derive(Debug, Clone)]
pub struct ShardFolder {
    pub dir: PathBuf,
    pub manifest: Manifest,
}

/// Checks that `folders` are every shard of one run, each once, and gives them in shard
/// order; otherwise one line naming the folders: shards of different runs, a duplicate
/// shard, or the missing ones.
pub fn check_set(mut folders: Vec<ShardFolder>) -> anyhow::Result<Vec<ShardFolder>> {
    let Some(first) = folders.first() else {
        return Err(anyhow!("no shard folder given"));
    };
    for p in &folders[1..] {
        if let Some(what) = first.manifest.differs_from(&p.manifest) {
            return Err(anyhow!(
                "shards of different runs: {} and {} differ in {what}",
                first.dir.display(),
                p.dir.display()
            ));
        }
    }
    folders.sort_by_key(|p| p.manifest.shard);
    if let Some(w) = folders.windows(2).find(|w| w[0].manifest.shard == w[1].manifest.shard) {
        let (a, b) = (&w[0], &w[1]);
        return Err(anyhow!("duplicate shard {}: {} and {}", a.manifest.shard(), a.dir.display(), b.dir.display()));
    }
    let count = folders[0].manifest.shards;
    let missing: Vec<String> = (0..count)
        .filter(|k| folders.binary_search_by_key(k, |p| p.manifest.shard).is_err())
        .map(|k| Shard { index: k, count }.to_string())
        .collect();
    if !missing.is_empty() {
        let s = if missing.len() == 1 { "" } else { "s" };
        return Err(anyhow!("missing shard{s} {}", missing.join(", ")));
    }
    Ok(folders)
}

/// The items of the whole run in index order, from each shard's in its own index order
/// (`folders` in shard order, as [`check_set`] gives them): item `i` is the `i / N`-th of
/// shard `i mod N`. A shard whose count is not [`Shard::len_of`] the total is an error
/// naming its folder and `what` its items are.
pub fn interleave<T>(folders: &[ShardFolder], items: Vec<Vec<T>>, what: &str) -> anyhow::Result<Vec<T>> {
    let total = folders.first().map_or(0, |p| p.manifest.total);
    for (p, got) in folders.iter().zip(&items) {
        let want = p.manifest.shard().len_of(total);
        if got.len() != want {
            let shard = p.manifest.shard();
            return Err(anyhow!("{}: {} {what}, shard {shard} of {total} has {want}", p.dir.display(), got.len()));
        }
    }
    if items.len() != folders.len() {
        return Err(anyhow!("{} shards, {} sets of {what}", folders.len(), items.len()));
    }
    let mut each: Vec<std::vec::IntoIter<T>> = items.into_iter().map(Vec::into_iter).collect();
    let n = each.len().max(1);
    // Every shard has its count, checked above: each `next` has an item.
    Ok((0..total).filter_map(|i| each.get_mut(i % n).and_then(Iterator::next)).collect())
}

/// Every index `i` of `total` items that `shard` holds, in order.
pub fn indices(shard: Shard, total: usize) -> impl Iterator<Item = usize> {
    (shard.index..total).step_by(shard.count)
}

/// The CRC-32 (IEEE 802.3, zlib's `crc32`) of the file at `path`, as eight lowercase
/// hex digits: how a manifest tells that the shards read the same file.
pub fn crc32(path: &Path) -> anyhow::Result<String> {
    let bytes = std::fs::read(path).with_context(|| format!("cannot read {}", path.display()))?;
    Ok(format!("{:08x}", crc32fast::hash(&bytes)))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_shard_reads_as_k_of_n() {
        assert_eq!("0/1".parse(), Ok(Shard::WHOLE));
        assert_eq!("2/3".parse(), Ok(Shard { index: 2, count: 3 }));
        for (bad, why) in [
            ("3/2", "K must be from 0 to N-1 = 1"),
            ("2/2", "K must be from 0 to N-1 = 1"),
            ("a/b", "expected K/N with K and N whole numbers"),
            ("-1/2", "expected K/N with K and N whole numbers"),
            ("1/", "expected K/N with K and N whole numbers"),
            ("0/0", "N must be at least 1"),
            ("1", "expected K/N, shard K (from 0) of N"),
        ] {
            assert_eq!(bad.parse::<Shard>(), Err(why.to_string()), "{bad}");
        }
    }

    /// The command line refuses a bad `--shard` of either command in one line naming it.
    #[test]
    fn a_bad_shard_flag_is_refused_naming_it() {
        use clap::Parser;
        for command in [["compare", "x.toml"], ["sweep", "x.toml"]] {
            for bad in ["3/2", "a/b", "0/0", "1"] {
                let mut args = vec!["teleop", command[0], command[1], "--shard", bad];
                if command[0] == "sweep" {
                    args.extend(["--grid", "master.Km=1,2"]);
                }
                let e = crate::Cli::try_parse_from(args).unwrap_err().to_string();
                assert!(e.contains(&format!("invalid value '{bad}' for '--shard <K/N>'")), "{e}");
            }
        }
    }

    #[test]
    fn shards_hold_every_index_once() {
        for count in 1..6 {
            for total in 0..13 {
                let mut seen = vec![0; total];
                for index in 0..count {
                    let shard = Shard { index, count };
                    let held: Vec<usize> = indices(shard, total).collect();
                    assert_eq!(held.len(), shard.len_of(total), "{shard} of {total}");
                    assert!(held.iter().all(|&i| shard.holds(i)));
                    held.iter().for_each(|&i| seen[i] += 1);
                }
                assert!(seen.iter().all(|&n| n == 1), "{count} shards of {total}: {seen:?}");
            }
        }
    }

    fn folder(dir: &str, shard: usize, shards: usize, run: serde_json::Value) -> ShardFolder {
        let manifest = Manifest::new(ShardedCommand::Sweep, Shard { index: shard, count: shards }, 7, &run).unwrap();
        ShardFolder { dir: dir.into(), manifest }
    }

    #[test]
    fn merge_takes_every_shard_of_one_run_once() {
        let run = serde_json::json!({ "grid": ["a=1,2"], "schemes": ["proposed"] });
        let set =
            vec![folder("s2", 2, 3, run.clone()), folder("s0", 0, 3, run.clone()), folder("s1", 1, 3, run.clone())];
        let sorted = check_set(set).unwrap();
        assert_eq!(sorted.iter().map(|p| p.manifest.shard).collect::<Vec<_>>(), [0, 1, 2]);
        // Items 0..7 from shards 0 (0, 3, 6), 1 (1, 4) and 2 (2, 5).
        let items = vec![vec![0, 3, 6], vec![1, 4], vec![2, 5]];
        assert_eq!(interleave(&sorted, items, "rows").unwrap(), (0..7).collect::<Vec<_>>());
        let short = vec![vec![0, 3, 6], vec![1], vec![2, 5]];
        assert_eq!(interleave(&sorted, short, "rows").unwrap_err().to_string(), "s1: 1 rows, shard 1/3 of 7 has 2");
    }

    #[test]
    fn merge_refuses_a_missing_a_duplicate_or_another_runs_shard() {
        let run = serde_json::json!({ "grid": ["a=1,2"], "schemes": ["proposed"] });
        let other = serde_json::json!({ "grid": ["a=1,3"], "schemes": ["proposed"] });
        let e = |set: Vec<ShardFolder>| check_set(set).unwrap_err().to_string();
        assert_eq!(e(vec![folder("s0", 0, 3, run.clone()), folder("s2", 2, 3, run.clone())]), "missing shard 1/3");
        assert_eq!(e(vec![folder("s1", 1, 4, run.clone())]), "missing shards 0/4, 2/4, 3/4");
        assert_eq!(
            e(vec![folder("a", 0, 2, run.clone()), folder("b", 1, 2, run.clone()), folder("c", 1, 2, run.clone())]),
            "duplicate shard 1/2: b and c"
        );
        assert_eq!(
            e(vec![folder("a", 0, 2, run.clone()), folder("b", 1, 2, other)]),
            "shards of different runs: a and b differ in run.grid"
        );
        assert_eq!(
            e(vec![folder("a", 0, 2, run.clone()), folder("b", 1, 3, run.clone())]),
            "shards of different runs: a and b differ in N (2, 3)"
        );
        let mut compare = folder("b", 1, 2, run.clone());
        compare.manifest.command = ShardedCommand::Compare;
        assert_eq!(
            e(vec![folder("a", 0, 2, run), compare]),
            "shards of different runs: a and b differ in the command (sweep, compare)"
        );
    }

    /// zlib's `crc32(b"123456789")`, the check value of CRC-32.
    #[test]
    fn the_checksum_is_zlibs_crc32() {
        let dir = tempfile::tempdir().unwrap();
        std::fs::write(dir.path().join("f"), "123456789").unwrap();
        assert_eq!(crc32(&dir.path().join("f")).unwrap(), "cbf43926");
    }

    #[test]
    fn a_manifest_is_read_back_and_checked() {
        let dir = tempfile::tempdir().unwrap();
        let run = serde_json::json!({ "grid": ["a=1,2"] });
        let m = Manifest::new(ShardedCommand::Compare, Shard { index: 1, count: 2 }, 5, &run).unwrap();
        m.write(dir.path()).unwrap();
        assert_eq!(Manifest::read(dir.path()).unwrap(), m);
        let text = std::fs::read_to_string(dir.path().join(MANIFEST)).unwrap();
        let write = |t: String| std::fs::write(dir.path().join(MANIFEST), t).unwrap();
        let read = || Manifest::read(dir.path()).unwrap_err().to_string();
        let at = dir.path().join(MANIFEST).display().to_string();
        write(text.replace("\"version\": 1", "\"version\": 2"));
        assert_eq!(read(), format!("{at}: version 2, this teleop reads version 1"));
        write(text.replace("\"shard\": 1", "\"shard\": 2"));
        assert_eq!(read(), format!("{at}: shard 2/2 is not K/N with K from 0 to N-1"));
        write(text.replace("teleop-shard", "other"));
        assert_eq!(read(), format!("{at}: format `other`, expected `teleop-shard`"));
        std::fs::remove_file(dir.path().join(MANIFEST)).unwrap();
        assert!(read().ends_with(": no shard.json: not the output of a run with --shard"), "{}", read());
    }
}
