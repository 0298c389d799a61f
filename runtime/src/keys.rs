//! Key expressions. A run's traffic lives under `teleop/<run>/`; a sender publishes on
//! `<dir>/tx`, the emulator forwards `tx` to `<dir>/rx`, a receiver subscribes to `rx`
//! (or to `tx` with `--direct`). Control and clock synchronisation have keys of their own.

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
        if run.is_empty() || !run.chars().all(|c| c.is_ascii_alphanumeric() || c == '-' || c == '_') {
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

    /// The liveliness tokens of `who` (a role's name, or `*` for every process of the
    /// run): `teleop/<run>/live/<who>/**`. A key expression for access-control rules.
    pub fn live(&self, who: &str) -> String {
        format!("teleop/{}/live/{who}/**", self.run)
    }
}
