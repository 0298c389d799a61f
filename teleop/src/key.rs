//! `teleop key FILE`: a fresh authentication key for a run (32 bytes from the operating
//! system's random generator, written as 64 hex digits and a newline, mode 0600), the
//! file every process of the run is given with `--auth-key` (docs/src/guide/tls.md,
//! "Authenticated samples"). `teleop run --auth` writes one per run the same way.

use crate::Failure;
use anyhow::{anyhow, Context};
use std::io::Write;
use std::os::unix::fs::OpenOptionsExt;
use std::path::{Path, PathBuf};

#[derive(Debug, clap::Args)]
pub struct KeyArgs {
    /// Where to write the key; an existing file is never overwritten.
    pub file: PathBuf,
}

/// Writes a new key to the file; an existing file is bad input.
pub fn run(args: &KeyArgs) -> Result<(), Failure> {
    if args.file.exists() {
        return Err(Failure::Input(anyhow!("{}: already exists (a key is never overwritten)", args.file.display())));
    }
    write_new(&args.file)?;
    tracing::info!("wrote {} (give it to every process of the run with --auth-key)", args.file.display());
    Ok(())
}

/// Creates `path` (it must not exist) with a fresh key, readable by its owner only.
pub fn write_new(path: &Path) -> anyhow::Result<()> {
    let mut key = [0u8; common::auth::KEY_BYTES];
    getrandom::getrandom(&mut key).map_err(|e| anyhow!("no random bytes from the operating system: {e}"))?;
    let mut f = std::fs::OpenOptions::new()
        .write(true)
        .create_new(true)
        .mode(0o600)
        .open(path)
        .with_context(|| format!("cannot create {}", path.display()))?;
    f.write_all(common::auth::key_file_text(&key).as_bytes())
        .with_context(|| format!("cannot write {}", path.display()))
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::os::unix::fs::PermissionsExt;

    #[test]
    fn a_new_key_is_private_readable_as_a_key_and_never_overwritten() {
        let dir = tempfile::tempdir().unwrap();
        let (a, b) = (dir.path().join("a.key"), dir.path().join("b.key"));
        write_new(&a).unwrap();
        write_new(&b).unwrap();
        let text = std::fs::read_to_string(&a).unwrap();
        assert!(text.len() == 65 && text.ends_with('\n'), "{text:?}");
        assert!(common::auth::MacKey::parse(text.as_bytes()).is_ok());
        assert_ne!(text, std::fs::read_to_string(&b).unwrap(), "two keys alike");
        assert_eq!(std::fs::metadata(&a).unwrap().permissions().mode() & 0o777, 0o600);
        let e = run(&KeyArgs { file: a.clone() }).unwrap_err().to_string();
        assert_eq!(e, format!("{}: already exists (a key is never overwritten)", a.display()));
        assert_eq!(std::fs::read_to_string(&a).unwrap(), text);
    }
}
