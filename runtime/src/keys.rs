//! Key expressions. A run's traffic lives under `teleop/<run>/`; a sender publishes on
//! `<dir>/tx`, the emulator forwards `tx` to `<dir>/rx`, a receiver subscribes to `rx`
//! (or to `tx` with `--direct`). Control and clock synchronisation have keys of their own;
//! every process announces itself with a liveliness token and answers a status query
//! (`crate::presence`). Each key's authentication scope (`crate::auth`) is the key itself,
//! except the samples' ([`Keys::sample_scope`]).

/// One direction of the channel.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Direction {
    M2s,
    S2m,
}

impl Direction {
    pub fn name(self) -> &'static str {
        match self {
            Direction::M2s => "m2s",
            Direction::S2m => "s2m",
        }
    }
}

/// The keys of one run.
#[derive(Debug, Clone)]
pub struct Keys {
    run: String,
}

impl Keys {
    /// `run` must be a valid single key chunk: letters, digits, `-` and `_`.
    pub fn new(run: &str) -> anyhow::Result<Self> {
        if !chunk(run) {
            anyhow::bail!("--run `{run}`: use letters, digits, '-' and '_' only");
        }
        Ok(Self { run: run.to_string() })
    }

    /// The keys of run `run` or, with `*`, of every run: for access-control rules, whose
    /// key expressions may hold a wildcard chunk. Never to publish or subscribe on.
    pub fn pattern(run: &str) -> anyhow::Result<Self> {
        if run == "*" {
            return Ok(Self { run: run.to_string() });
        }
        Self::new(run)
    }

    /// Every key of the run: `teleop/<run>/**`.
    pub fn all(&self) -> String {
        format!("teleop/{}/**", self.run)
    }

    pub fn run(&self) -> &str {
        &self.run
    }

    /// Where the sender of `dir` publishes.
    pub fn tx(&self, dir: Direction) -> String {
        format!("teleop/{}/{}/tx", self.run, dir.name())
    }

    /// Where the receiver of `dir` listens when an emulator is in between.
    pub fn rx(&self, dir: Direction) -> String {
        format!("teleop/{}/{}/rx", self.run, dir.name())
    }

    /// The authentication scope of a direction's samples (`common::auth`): both hops,
    /// `tx` and `rx`, share it, so the emulator forwards a sample's code unchanged.
    pub fn sample_scope(&self, dir: Direction) -> String {
        format!("teleop/{}/{}", self.run, dir.name())
    }

    /// Hello, Start, Ack and Bye of every process of the run.
    pub fn control(&self) -> String {
        format!("teleop/{}/control", self.run)
    }

    /// Clock synchronisation: the clients' requests to the master ...
    pub fn clock_request(&self) -> String {
        format!("teleop/{}/clock/request", self.run)
    }

    /// ... and the master's replies (each names the client it answers).
    pub fn clock_reply(&self) -> String {
        format!("teleop/{}/clock/reply", self.run)
    }

    /// An external plant's measured state, published by its device driver
    /// (docs/src/guide/devices.md); `side` is `master` or `slave`.
    pub fn plant_state(&self, side: &str) -> String {
        format!("teleop/{}/{side}/plant/state", self.run)
    }

    /// The side's command to its external plant.
    pub fn plant_command(&self, side: &str) -> String {
        format!("teleop/{}/{side}/plant/command", self.run)
    }

    /// The operator's external force, published by a device driver
    /// (docs/src/guide/devices.md).
    pub fn operator_force(&self) -> String {
        format!("teleop/{}/operator/force", self.run)
    }

    /// The liveliness token of the run's process `role` running `scheme`:
    /// `teleop/<run>/live/<role>/<scheme>`. Both must be [`chunk`]s.
    pub fn live_token(&self, role: &str, scheme: &str) -> String {
        format!("teleop/{}/live/{role}/{scheme}", self.run)
    }

    /// Every liveliness token of the run (of every run, for [`Keys::pattern`]`("*")`).
    pub fn live_tokens(&self) -> String {
        format!("teleop/{}/live/**", self.run)
    }

    /// Where the run's process `role` answers status queries: `teleop/<run>/status/<role>`.
    pub fn status(&self, role: &str) -> String {
        format!("teleop/{}/status/{role}", self.run)
    }

    /// Every status key of the run (of every run, for [`Keys::pattern`]`("*")`).
    pub fn statuses(&self) -> String {
        format!("teleop/{}/status/*", self.run)
    }
}

/// Whether `word` may be a run, role or scheme chunk of a key: non-empty ASCII
/// letters, digits, `-` and `_`.
pub fn chunk(word: &str) -> bool {
    !word.is_empty() && word.chars().all(|c| c.is_ascii_alphanumeric() || c == '-' || c == '_')
}

/// A liveliness token's key, read back: `teleop/<run>/live/<role>/<scheme>`.
#[derive(Debug, Clone, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub struct LiveToken {
    pub run: String,
    pub role: String,
    pub scheme: String,
}

impl LiveToken {
    /// The token `key` names; `None` for a key of any other shape (another layout, a
    /// wildcard, a chunk that is not a [`chunk`]).
    pub fn parse(key: &str) -> Option<LiveToken> {
        match key.split('/').collect::<Vec<_>>()[..] {
            ["teleop", run, "live", role, scheme] if [run, role, scheme].into_iter().all(chunk) => {
                Some(LiveToken { run: run.into(), role: role.into(), scheme: scheme.into() })
            }
            _ => None,
        }
    }
}

/// A status key read back, `teleop/<run>/status/<role>`: `(run, role)`, or `None` for a
/// key of any other shape.
pub fn parse_status_key(key: &str) -> Option<(String, String)> {
    match key.split('/').collect::<Vec<_>>()[..] {
        ["teleop", run, "status", role] if chunk(run) && chunk(role) => Some((run.into(), role.into())),
        _ => None,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_token_key_is_read_back_and_keys_of_other_shapes_are_not() {
        let keys = Keys::new("r-1").unwrap();
        let key = keys.live_token("master", "no-prediction");
        assert_eq!(key, "teleop/r-1/live/master/no-prediction");
        let want = LiveToken { run: "r-1".into(), role: "master".into(), scheme: "no-prediction".into() };
        assert_eq!(LiveToken::parse(&key), Some(want));
        for foreign in [
            "teleop/r/live/master",
            "teleop/r/live/master/proposed/extra",
            "teleop/r/alive/master/proposed",
            "teleops/r/live/master/proposed",
            "teleop/*/live/master/proposed",
            "teleop/r/live/**",
            "teleop//live/master/proposed",
            "teleop/r/live/ma ster/proposed",
            "teleop/r/live/master/pro$posed",
            "",
            "/",
        ] {
            assert_eq!(LiveToken::parse(foreign), None, "{foreign}");
        }
        assert_eq!(parse_status_key(&keys.status("slave")), Some(("r-1".into(), "slave".into())));
        for foreign in ["teleop/r/status", "teleop/r/status/slave/x", "teleop/*/status/slave", "teleop/r/state/slave"] {
            assert_eq!(parse_status_key(foreign), None, "{foreign}");
        }
        let all = Keys::pattern("*").unwrap();
        assert_eq!((all.live_tokens(), all.statuses()), ("teleop/*/live/**".into(), "teleop/*/status/*".into()));
    }
}
