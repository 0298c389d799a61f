//! `teleop merge SHARD_DIR... --out DIR`: joins the output folders of the shards of one
//! `teleop compare` or `teleop sweep` run (`--shard K/N`, [`crate::shard`]) into what the
//! unsharded run writes, byte for byte. The manifests must make one whole run
//! ([`check_set`]); the command's results ([`Joined`]) read each shard's rows back,
//! check that they are its own items, and render every file from the joined rows with
//! the function the unsharded run writes them with. Every other file of a shard's folder
//! (the cells' scenario files, a networked cell's folder, any per-item file) is carried
//! over to the same place under DIR; a file that two shards both hold must be the same.

use crate::shard::{check_set, Manifest, ShardFolder, ShardedCommand, MANIFEST};
use crate::Failure;
use anyhow::{anyhow, Context};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

#[derive(Debug, clap::Args)]
pub struct MergeArgs {
    /// The shards' output folders, each with its shard.json, in any order.
    #[arg(required = true, value_name = "SHARD_DIR")]
    pub shards: Vec<PathBuf>,
    /// Output folder: gets what the unsharded run writes.
    #[arg(long)]
    pub out: PathBuf,
}

/// The results of a command that runs in shards: joined from its shards' rows, in the
/// unsharded run's order, and rendered into every file of the unsharded run's output.
pub trait Joined {
    /// The whole run's results from its shards' folders (every shard of one run, in
    /// shard order, as [`check_set`] gives them): each shard's rows read back, each
    /// checked to be the item its place says.
    fn join(folders: &[ShardFolder]) -> anyhow::Result<Self>
    where
        Self: Sized;
    /// The files, directly in a shard's folder, that hold its rows: read to join them,
    /// written again by [`Joined::render`], not carried over.
    fn row_files(&self) -> &'static [&'static str];
    /// Writes every file of the unsharded run's output that is made from the rows.
    fn render(&self, out: &Path) -> anyhow::Result<()>;
}

/// `teleop merge`.
pub fn run(args: &MergeArgs) -> Result<(), Failure> {
    let mut folders = Vec::new();
    for dir in &args.shards {
        let manifest = Manifest::read(dir).map_err(Failure::Input)?;
        folders.push(ShardFolder { dir: dir.clone(), manifest });
    }
    let folders = check_set(folders).map_err(Failure::Input)?;
    if args.out.join(MANIFEST).exists() {
        return Err(Failure::Input(anyhow!("--out {}: holds a {MANIFEST}, a shard's folder", args.out.display())));
    }
    let command = folders[0].manifest.command;
    let joined: Box<dyn Joined> = match command {
        ShardedCommand::Compare => Box::new(crate::compare::Comparison::join(&folders).map_err(Failure::Input)?),
        ShardedCommand::Sweep => Box::new(crate::sweep::output::GridResults::join(&folders).map_err(Failure::Input)?),
    };
    let carried = carried(&folders, joined.row_files()).map_err(Failure::Input)?;
    let out = &args.out;
    std::fs::create_dir_all(out).with_context(|| format!("cannot create {}", out.display()))?;
    for (to, from) in &carried {
        let to = out.join(to);
        if let Some(dir) = to.parent() {
            std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
        }
        std::fs::copy(from, &to).with_context(|| format!("cannot copy {} to {}", from.display(), to.display()))?;
    }
    joined.render(out).map_err(Failure::Run)?;
    tracing::info!("merged {} shards of {} into {}", folders.len(), command.name(), out.display());
    Ok(())
}

/// Every file in the shards' folders but their manifests and `rows`, as (its path under
/// the folder, the file to copy), in path order; a path that two shards both hold with
/// different bytes is refused, naming both.
fn carried(folders: &[ShardFolder], rows: &[&str]) -> anyhow::Result<BTreeMap<PathBuf, PathBuf>> {
    let mut carried: BTreeMap<PathBuf, PathBuf> = BTreeMap::new();
    for folder in folders {
        let mut files = Vec::new();
        walk(&folder.dir, Path::new(""), &mut files)?;
        for rel in files {
            if rel.to_str().is_some_and(|name| name == MANIFEST || rows.contains(&name)) {
                continue;
            }
            let from = folder.dir.join(&rel);
            match carried.get(&rel) {
                Some(first) => {
                    let read = |p: &Path| std::fs::read(p).with_context(|| format!("cannot read {}", p.display()));
                    if read(first)? != read(&from)? {
                        return Err(anyhow!(
                            "shards disagree on {}: {} and {}",
                            rel.display(),
                            first.display(),
                            from.display()
                        ));
                    }
                }
                None => drop(carried.insert(rel, from)),
            }
        }
    }
    Ok(carried)
}

/// Appends every file under `root/rel` to `files`, as its path under `root`.
fn walk(root: &Path, rel: &Path, files: &mut Vec<PathBuf>) -> anyhow::Result<()> {
    let dir = root.join(rel);
    let entries = std::fs::read_dir(&dir).with_context(|| format!("cannot read {}", dir.display()))?;
    for entry in entries {
        let entry = entry.with_context(|| format!("cannot read {}", dir.display()))?;
        let path = rel.join(entry.file_name());
        if std::fs::metadata(entry.path()).with_context(|| format!("cannot read {}", path.display()))?.is_dir() {
            walk(root, &path, files)?;
        } else {
            files.push(path);
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::shard::Shard;

    fn shard_dir(root: &Path, name: &str, files: &[(&str, &str)]) -> ShardFolder {
        let dir = root.join(name);
        for (path, text) in files {
            let path = dir.join(path);
            std::fs::create_dir_all(path.parent().unwrap()).unwrap();
            std::fs::write(path, text).unwrap();
        }
        let manifest = Manifest::new(ShardedCommand::Compare, Shard::WHOLE, 1, &serde_json::json!({})).unwrap();
        ShardFolder { dir, manifest }
    }

    /// The cells' files are carried over, once where two shards hold the same file; the
    /// row files and the manifest are not; different bytes at one path are refused.
    #[test]
    fn other_files_are_carried_over_and_must_agree() {
        let root = tempfile::tempdir().unwrap();
        let a = shard_dir(
            root.path(),
            "a",
            &[("compare.csv", "x"), ("shard.json", "{}"), ("cells/n.toml", "n"), ("traces/p/t.csv", "1")],
        );
        let b = shard_dir(root.path(), "b", &[("compare.csv", "y"), ("cells/n.toml", "n"), ("cells/m.toml", "m")]);
        let got = carried(&[a.clone(), b.clone()], &["compare.csv"]).unwrap();
        let want: BTreeMap<PathBuf, PathBuf> = [
            ("cells/m.toml", b.dir.join("cells/m.toml")),
            ("cells/n.toml", a.dir.join("cells/n.toml")),
            ("traces/p/t.csv", a.dir.join("traces/p/t.csv")),
        ]
        .into_iter()
        .map(|(k, v)| (PathBuf::from(k), v))
        .collect();
        assert_eq!(got, want);
        let c = shard_dir(root.path(), "c", &[("cells/n.toml", "other")]);
        let e = carried(&[a.clone(), c.clone()], &["compare.csv"]).unwrap_err().to_string();
        let (an, cn) = (a.dir.join("cells/n.toml"), c.dir.join("cells/n.toml"));
        assert_eq!(e, format!("shards disagree on cells/n.toml: {} and {}", an.display(), cn.display()));
    }
}
