//! The run's authentication key in a process: the `--auth-key FILE` flag, the file read
//! once at start-up, and the Zenoh side of `common::auth` (a message's code in its
//! attachment). Without the flag nothing is signed and everything is admitted, exactly
//! as without authentication (docs/src/guide/tls.md, "Authenticated samples").

use anyhow::{anyhow, Context};
use common::auth::{MacKey, Seal};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::Arc;
use zenoh::pubsub::Publisher;
use zenoh::Wait;

/// The flag every process of a run shares.
#[derive(Debug, Clone, Default, clap::Args)]
pub struct AuthArgs {
    /// The run's authentication key (64 hex digits or 32 raw bytes; `teleop key FILE`
    /// writes one): every sample, control and clock message is sent with its code, and
    /// one received without a valid code is dropped and counted. Give every process of
    /// the run the same file. Off when not given.
    #[arg(long = "auth-key", value_name = "FILE")]
    pub key: Option<PathBuf>,
}

impl AuthArgs {
    /// The key of the file, or none without the flag; an unreadable or malformed file is
    /// an error naming it.
    pub fn load(&self) -> anyhow::Result<Auth> {
        match &self.key {
            None => Ok(Auth::off()),
            Some(path) => Auth::from_file(path),
        }
    }
}

/// This process's key, if any, and the count of control and clock messages it refused.
#[derive(Debug, Clone, Default)]
pub struct Auth {
    key: Option<Arc<MacKey>>,
    refused: Arc<AtomicU64>,
    /// Set once the first refusal has been logged.
    said: Arc<AtomicBool>,
}

impl Auth {
    /// No key: nothing signed, everything admitted.
    pub fn off() -> Self {
        Self::default()
    }

    /// The key in `path` ([`MacKey::parse`]'s format).
    pub fn from_file(path: &Path) -> anyhow::Result<Self> {
        let bytes = std::fs::read(path).with_context(|| format!("--auth-key {}: cannot read it", path.display()))?;
        let key = MacKey::parse(&bytes).map_err(|e| anyhow!("--auth-key {}: {e}", path.display()))?;
        warn_if_readable(path);
        Ok(Self { key: Some(Arc::new(key)), ..Self::default() })
    }

    pub fn is_on(&self) -> bool {
        self.key.is_some()
    }

    /// The seal of `scope` under this key (off without one).
    pub fn seal(&self, scope: &str) -> Seal {
        Seal::new(self.key.clone(), scope)
    }

    /// Whether `sample` may be read under `seal`; a refused one is counted as a refused
    /// control or clock message, and the first is logged.
    pub fn admits(&self, seal: &Seal, sample: &zenoh::sample::Sample) -> bool {
        let refusal = check(seal, sample);
        if let Err(why) = &refusal {
            self.refused.fetch_add(1, Ordering::Relaxed);
            if !self.said.swap(true, Ordering::Relaxed) {
                tracing::warn!(
                    "refused a message on {} with {why} (counted; is every process of the run given the same --auth-key?)",
                    sample.key_expr()
                );
            }
        }
        refusal.is_ok()
    }

    /// Control and clock messages refused so far.
    pub fn refused(&self) -> u64 {
        self.refused.load(Ordering::Relaxed)
    }
}

/// Whether `sample`'s attachment authenticates its payload under `seal` (always without
/// a key).
pub fn check(seal: &Seal, sample: &zenoh::sample::Sample) -> Result<(), common::auth::Refusal> {
    if !seal.is_on() {
        return Ok(());
    }
    let attachment = sample.attachment().map(|a| a.to_bytes());
    seal.check(&sample.payload().to_bytes(), attachment.as_deref())
}

/// Puts `payload` on `publisher` with its code under `seal` (none when off).
pub fn put(publisher: &Publisher<'_>, seal: &Seal, payload: Vec<u8>) -> zenoh::Result<()> {
    let attachment = seal.attachment(&payload).map(|a| a.to_vec());
    publisher.put(payload).attachment(attachment).wait()
}

/// A key file others may read is worth a warning, not a refusal (a read-only mount, a
/// container's volume).
fn warn_if_readable(path: &Path) {
    use std::os::unix::fs::PermissionsExt;
    if let Ok(m) = std::fs::metadata(path) {
        if m.permissions().mode() & 0o077 != 0 {
            tracing::warn!(
                "--auth-key {}: readable by others (mode {:o}); `chmod 600` it",
                path.display(),
                m.permissions().mode() & 0o777
            );
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_key_file_is_read_and_a_bad_one_is_named() {
        let dir = tempfile::tempdir().unwrap();
        let good = dir.path().join("run.key");
        std::fs::write(&good, common::auth::key_file_text(&[3; 32])).unwrap();
        let auth = AuthArgs { key: Some(good) }.load().unwrap();
        assert!(auth.is_on() && auth.seal("s").is_on());
        assert!(!AuthArgs::default().load().unwrap().is_on());
        let short = dir.path().join("short.key");
        std::fs::write(&short, "abcd\n").unwrap();
        let e = AuthArgs { key: Some(short.clone()) }.load().unwrap_err().to_string();
        assert_eq!(
            e,
            format!(
                "--auth-key {}: expected 64 hex digits (or 32 raw bytes), got 5 bytes that are neither",
                short.display()
            )
        );
        let missing = dir.path().join("none.key");
        let e = format!("{:#}", AuthArgs { key: Some(missing.clone()) }.load().unwrap_err());
        assert!(e.starts_with(&format!("--auth-key {}: cannot read it", missing.display())), "{e}");
    }
}
