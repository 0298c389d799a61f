//! `channel-emulator`: subscribes to both directions of a run, holds each sample until
//! its release time (`common::delay::ChannelDelay::release_ns`: the direction's profile
//! read at the arrival or the departure time as the scenario's `[delay] convention`
//! says, jitter on top), loses some (Bernoulli or Gilbert-Elliott, seeded; every sample stamped in
//! a blackout window), and republishes the bytes unchanged: at once from the subscriber
//! when a sample is due on arrival, else from the release thread. It measures its own release
//! error (actual minus scheduled) and writes it to `emulator.json`. The scheduling logic
//! is `common::channel`. Its clock follows each run's master (`runtime::clocksync`):
//! stamps and release times are on the master's clock.
//!
//! The library holds everything but `main`: [`args`] (the command line, its parsers and
//! the validated [`args::Plan`]), [`lane`] (one direction of one run, sans IO: what it
//! takes, loses, blacks out and counts), [`summary`] (the per-direction figures of
//! `emulator.json`) and [`serve`] (the Zenoh shell that drives the lanes).

pub mod args;
pub mod lane;
pub mod serve;
pub mod summary;

pub use args::{plan, Cli, Plan};
pub use serve::run;
