//! The sans-IO core of the teleoperation runtime for the scheme of Pan, Canudas-de-Wit
//! and Sename (predictive impedance control with duplicated state predictors under
//! time-varying delays). Nothing here reads a clock or a socket: every node is stepped
//! with an explicit time, so the simulator and the real-time binaries run the same code.
//!
//! - [`model`]: parameters, operator filter, environment, canonical closed-loop models.
//! - [`predictor`]: the predictor pair, run as one copy per side.
//! - [`node`]: [`node::MasterNode`] and [`node::SlaveNode`], generic over a scheme's
//!   law, and the object-safe [`node::Node`]; [`sample`]: what they send;
//!   [`trend`]: the per-direction delay forecast they may use.
//! - [`law`]: the scheme boundary ([`law::Law`], what a scheme supplies per side);
//!   [`setup`]: what nodes are built from; [`scheme`]: the registry of schemes,
//!   [`scheme::proposed`] (the paper's) and [`scheme::no_prediction`].
//! - [`side`]: a node of any scheme driven with wire samples (the shell's and replay's).
//! - [`align`]: safe mode's latch and the re-alignment of the predictor copies after an
//!   outage or a restart.
//! - [`plant`]: where a side's plant is (simulated, external device, ROS 2 robot), the
//!   judging of a device's measured state, and the reference device's plant.
//! - [`ros2`]: ROS 2 messages in CDR, rmw_zenoh's keys, attachments and liveliness
//!   tokens (a ROS 2 robot as the slave's plant).
//! - [`history`]: own-signal histories with linear interpolation for `t - That`.
//! - [`delay`], [`signal`], [`pwl`]: delay profiles, force signals, CSV traces.
//! - [`target`]: the delay-free target loop the errors are measured against.
//! - [`gate`]: the plausibility gate every received sample passes before a node sees it.
//! - [`sim`]: the deterministic simulator joining both nodes through a virtual channel;
//!   [`forge`]: forged samples it can inject.
//! - [`scenario`]: the TOML scenario file and its validation; [`error`]: the one error
//!   of a refused field, every check's.
//! - [`analysis`]: eigenvalues, gamma_min of LMIs (10) and (12), the passivity test.
//! - [`output`]: the trace CSV and the summary JSON both runners write.
//! - [`channel`]: the emulator's delay line and loss models, sans IO.
//! - [`wire`]: the one `encode`/`decode` pair of the network protocol; [`auth`]: the
//!   message authentication code that may ride with each message.

pub mod align;
pub mod analysis;
pub mod auth;
pub mod channel;
pub mod delay;
pub mod error;
pub mod forge;
pub mod gate;
pub mod history;
pub mod law;
pub mod model;
pub mod node;
pub mod output;
pub mod plant;
mod predictor;
pub mod pwl;
pub mod role;
pub mod ros2;
pub mod sample;
pub mod scenario;
pub mod scheme;
pub mod setup;
pub mod side;
pub mod signal;
pub mod sim;
pub mod target;
mod trend;
pub mod wire;

// What users of the core call most, at the crate root.
pub use law::Law;
pub use node::{Node, NodeSetup, Telemetry};
pub use sample::Sample;
pub use scenario::Scenario;
pub use scheme::Scheme;
pub use side::Side;
pub use sim::{simulate, Simulation, Simulator};
pub use wire::{decode, encode, Message};
