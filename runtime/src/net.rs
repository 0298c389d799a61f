//! The Zenoh flags every binary shares, opening the session they describe, and the one
//! way a real-time publisher is declared.

use anyhow::{anyhow, Context};
use std::path::PathBuf;
use zenoh::pubsub::{Publisher, PublisherBuilder};
use zenoh::qos::{CongestionControl, Priority};

/// How a process takes part in the Zenoh network.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, clap::ValueEnum)]
pub enum Mode {
    /// Connects to the endpoints given and may listen; peers meet each other directly.
    #[default]
    Peer,
    /// Talks only to its routers (`--connect`), and opens no listening port.
    Client,
}

impl Mode {
    /// The name Zenoh's `mode` key takes.
    pub fn name(self) -> &'static str {
        match self {
            Mode::Peer => "peer",
            Mode::Client => "client",
        }
    }
}

/// Zenoh session flags: peer mode, multicast scouting off unless asked.
#[derive(Debug, Clone, Default, clap::Args)]
pub struct ZenohArgs {
    /// Zenoh mode: `peer` (the default, or the --zenoh-config file's) or `client`, which
    /// reaches the network only through the routers given with --connect.
    #[arg(long, value_enum, value_name = "MODE")]
    pub mode: Option<Mode>,
    /// Endpoint to listen on, e.g. tcp/0.0.0.0:7447, or quic/ or tls/ with a
    /// --zenoh-config that holds the certificates (repeatable).
    #[arg(long = "listen", value_name = "ENDPOINT")]
    pub listen: Vec<String>,
    /// Endpoint of a peer to connect to, e.g. tcp/192.0.2.10:7447 (repeatable).
    #[arg(long = "connect", value_name = "ENDPOINT")]
    pub connect: Vec<String>,
    /// A Zenoh configuration file (JSON5) for anything else Zenoh supports, e.g. QUIC or
    /// TLS with access control as `teleop pki` writes them; --listen and --connect are
    /// applied on top of it.
    #[arg(long = "zenoh-config", value_name = "FILE")]
    pub config: Option<PathBuf>,
    /// Find peers by multicast scouting (off by default: endpoints are explicit).
    #[arg(long)]
    pub multicast_scouting: bool,
}

fn json_list(items: &[String]) -> String {
    serde_json::to_string(items).expect("strings serialise")
}

impl ZenohArgs {
    /// The Zenoh configuration these flags describe.
    pub fn config(&self) -> anyhow::Result<zenoh::Config> {
        let mut c = match &self.config {
            Some(path) => {
                zenoh::Config::from_file(path).map_err(|e| anyhow!("--zenoh-config {}: {e}", path.display()))?
            }
            None => zenoh::Config::default(),
        };
        let set = |c: &mut zenoh::Config, key: &str, value: String| {
            c.insert_json5(key, &value).map_err(|e| anyhow!("zenoh config `{key}` = {value}: {e}"))
        };
        let mode = match (self.mode, &self.config) {
            (Some(m), _) => Some(m),
            (None, None) => Some(Mode::Peer),
            (None, Some(_)) => None,
        };
        if let Some(m) = mode {
            set(&mut c, "mode", format!("\"{}\"", m.name()))?;
        }
        if mode == Some(Mode::Client) {
            if !self.listen.is_empty() {
                anyhow::bail!("--listen: a client opens no listening port (--mode client talks only to its routers)");
            }
            if self.connect.is_empty() && self.config.is_none() {
                anyhow::bail!(
                    "--mode client needs its router: give --connect ENDPOINT (or a --zenoh-config that names it)"
                );
            }
        }
        set(&mut c, "scouting/multicast/enabled", self.multicast_scouting.to_string())?;
        if !self.listen.is_empty() {
            set(&mut c, "listen/endpoints", json_list(&self.listen))?;
        } else if self.config.is_none() || mode == Some(Mode::Client) {
            set(&mut c, "listen/endpoints", "[]".into())?;
        }
        if !self.connect.is_empty() {
            set(&mut c, "connect/endpoints", json_list(&self.connect))?;
        }
        Ok(c)
    }

    /// Opens the session.
    pub async fn open(&self) -> anyhow::Result<zenoh::Session> {
        let config = self.config()?;
        zenoh::open(config).await.map_err(|e| anyhow!("{}", tidy(&e))).context("cannot open the Zenoh session")
    }
}

/// A Zenoh error's text without the source locations it carries (` at /.../x.rs:12.`),
/// which say nothing to a user.
pub fn tidy(e: &dyn std::fmt::Display) -> String {
    let mut text = e.to_string();
    while let Some(at) = text.find(" at /") {
        let rest = &text[at..];
        let Some(rs) = rest.find(".rs:") else { break };
        let digits = rest[rs + 4..].chars().take_while(char::is_ascii_digit).count();
        let mut end = at + rs + 4 + digits;
        if text[end..].starts_with('.') {
            end += 1;
        }
        text.replace_range(at..end, "");
    }
    text.trim_end().to_string()
}

/// The publisher of a real-time stream (samples, clock exchanges, the emulator's
/// releases, an external force), to `.await` or `.wait()` on: Zenoh's highest priority,
/// dropped rather than queued when the link is congested (a late sample is worth
/// nothing), and sent at once instead of batched. The clock exchanges take the same path
/// as the samples, so that the offset error is half the paths' asymmetry.
pub fn real_time(session: &zenoh::Session, key: String) -> PublisherBuilder<'_, 'static> {
    session
        .declare_publisher(key)
        .priority(Priority::RealTime)
        .congestion_control(CongestionControl::Drop)
        .express(true)
}

/// Declares a [`real_time`] publisher on `key`; the error names the key.
pub async fn real_time_publisher(session: &zenoh::Session, key: String) -> anyhow::Result<Publisher<'static>> {
    real_time(session, key.clone()).await.map_err(|e| anyhow!("cannot declare the publisher on {key}: {e}"))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn source_locations_are_taken_out_of_zenoh_errors() {
        let raw = "Unable to connect to any of [Single(tcp/127.0.0.1:2)]!  at /root/.cargo/registry/src/x/zenoh-1.10.2/src/net/runtime/orchestrator.rs:447.";
        assert_eq!(tidy(&raw), "Unable to connect to any of [Single(tcp/127.0.0.1:2)]!");
        let nested = "a at /x/a.rs:1. b at /y/b.rs:22.";
        assert_eq!(tidy(&nested), "a b");
        assert_eq!(tidy(&"no location here"), "no location here");
    }

    #[test]
    fn a_client_needs_a_router_and_opens_no_listener() {
        let client = |listen: &[&str], connect: &[&str]| ZenohArgs {
            mode: Some(Mode::Client),
            listen: listen.iter().map(|s| s.to_string()).collect(),
            connect: connect.iter().map(|s| s.to_string()).collect(),
            ..Default::default()
        };
        let err = client(&[], &[]).config().unwrap_err().to_string();
        assert!(err.starts_with("--mode client needs its router"), "{err}");
        let err = client(&["tcp/127.0.0.1:7447"], &["tcp/127.0.0.1:7448"]).config().unwrap_err().to_string();
        assert!(err.starts_with("--listen: a client opens no listening port"), "{err}");
        let c = client(&[], &["tcp/127.0.0.1:7448"]).config().unwrap();
        assert_eq!(c.get_json("mode").unwrap(), "\"client\"");
        assert_eq!(c.get_json("listen/endpoints").unwrap().replace(' ', ""), "[]");
        assert_eq!(ZenohArgs::default().config().unwrap().get_json("mode").unwrap(), "\"peer\"");
    }
}
