//! Which process speaks: the two sides of a run and the channel emulator between them.

use serde::{Deserialize, Serialize};

/// A process of a run. Only [`Role::Master`] and [`Role::Slave`] have a side node; the
/// emulator carries their samples.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum Role {
    Master,
    Slave,
    Emulator,
}

impl Role {
    /// The name used in keys, files and on the command line.
    pub fn name(self) -> &'static str {
        match self {
            Role::Master => "master",
            Role::Slave => "slave",
            Role::Emulator => "emulator",
        }
    }

    /// The other side of the run: the master's peer is the slave and the slave's the
    /// master; the emulator has none and answers itself.
    pub fn peer(self) -> Role {
        match self {
            Role::Master => Role::Slave,
            Role::Slave => Role::Master,
            Role::Emulator => Role::Emulator,
        }
    }
}

impl std::fmt::Display for Role {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}
