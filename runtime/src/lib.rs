//! The real-time shell shared by the `master`, `slave` and `channel-emulator` binaries.
//! It adapts the sans-IO nodes of `common` to a real clock and a Zenoh session; it holds
//! no control logic of its own.
//!
//! - [`keys`]: every Zenoh key expression of a run, built in one place.
//! - [`auth`]: `--auth-key`, the run's key, and each message's code in its Zenoh
//!   attachment (the pure part is `common::auth`).
//! - [`net`]: the Zenoh flags shared by all binaries and the session they open.
//! - [`clock`]: the [`clock::Clock`] trait; this process's clock (the monotonic clock
//!   mapped to Unix time, optionally offset), absolute-deadline sleep, the `--wall-step`
//!   fault, and a manual clock for tests.
//! - [`clocksync`]: the master's clock is the reference; the others estimate their offset
//!   from it (NTP's four timestamps) and apply it to every stamp and deadline; the pure
//!   filter and slew are [`clocksync::ntp`].
//! - [`record`]: incremental CSV recording on a writer thread that never holds up the
//!   loop; the side's MCAP file on its own ([`record::tape`]).
//! - [`mcap`]: MCAP files of the typed rows, written and read back.
//! - [`health`]: safe-mode time by reason and the loop's lateness, in constant memory.
//! - [`meta`]: the side's meta.json (its space reserved at the start).
//! - [`report`]: meta.json and the emulator's emulator.json read back into their types.
//! - [`handshake`]: who is there, do the parameters agree, when do we start: a sans-IO
//!   state machine ([`handshake::Handshake`]) and the Zenoh code that drives it.
//! - [`presence`]: a process's liveliness token and the status it answers queries with,
//!   for whoever lists the live runs (`teleop ls`).
//! - [`side`]: one side's lifecycle: validate, open, declare, handshake, loop, close;
//!   the loop's body is [`side::stepper`], stepped with explicit times.
//! - [`program`]: what every binary's `main` shares: the command line, logging, the
//!   async runtime and signals, and one [`program::Failure`] with its exit codes.
//! - [`cli_doc`]: the command-line reference in Markdown, rendered from a binary's clap
//!   definition.
//! - [`scenario_args`]: the scenario file and timing flags every running command shares.
//! - [`stats`]: the one percentile rule, for every figure that reports one.
//! - [`rt`]: the opt-in real-time mode of a loop thread (`--rt`: SCHED_FIFO, locked
//!   memory, CPU affinity), checked at start-up.

pub mod auth;
pub mod cli_doc;
pub mod clock;
pub mod clocksync;
pub mod handshake;
pub mod health;
pub mod keys;
pub mod mcap;
pub mod meta;
pub mod net;
pub mod presence;
pub mod program;
pub mod record;
pub mod report;
pub mod rt;
pub mod scenario_args;
pub mod side;
pub mod stats;

/// Zenoh's own thread pools, unless the user sets `ZENOH_RUNTIME`: every pool hands its
/// work to one application thread, which lowers the delay and CPU a process adds on a
/// small machine (docs/src/results/speed.md). Call first thing in `main`, before any
/// thread exists.
pub fn default_zenoh_threads() {
    if std::env::var_os("ZENOH_RUNTIME").is_none() {
        std::env::set_var(
            "ZENOH_RUNTIME",
            "(rx:(handover:app),acc:(handover:app),net:(handover:app),tx:(handover:app),app:(worker_threads:1))",
        );
    }
}

/// User plus system CPU time of this process so far (s).
pub fn cpu_seconds() -> f64 {
    use nix::sys::resource::{getrusage, UsageWho};
    getrusage(UsageWho::RUSAGE_SELF).map_or(f64::NAN, |u| {
        let t = |tv: nix::sys::time::TimeVal| tv.tv_sec() as f64 + tv.tv_usec() as f64 * 1e-6;
        t(u.user_time()) + t(u.system_time())
    })
}
