//! The user's front door. `teleop sim` runs the deterministic simulation of a scenario
//! and writes its trace, summary and figure; `teleop analyze` prints the paper's
//! analysis (eigenvalues, gamma_min, passivity); `teleop run` runs it networked as
//! separate processes; `teleop replay` re-runs one side from its recording; `teleop soak`
//! watches a long networked run minute by minute; `teleop compare` runs every scheme
//! under every channel condition and `teleop sweep` a grid of scenario parameters, each
//! whole or in shards ([`shard`]) that `teleop merge` joins ([`merge`]); `teleop export`
//! writes an earlier run's MCAP trace from its CSV files ([`export`], which writes every
//! trace.mcap); `teleop ls` lists the runs live on the network ([`ls`]). Commands live
//! in their own modules; [`launch`] starts and watches a run's processes ([`child`] is
//! the one child-process helper, the tests' too), [`health`] says whether a run was
//! degraded, [`figure`] draws the paper-style figure.

pub mod analyze;
pub mod bench;
pub mod child;
pub mod compare;
pub mod device;
pub mod export;
pub mod figure;
pub mod force;
pub mod grid;
pub mod health;
pub mod heatmap;
pub mod key;
pub mod launch;
pub mod live;
pub mod ls;
pub mod merge;
pub mod pki;
pub mod replay;
pub mod ros2_device;
pub mod run;
pub mod shard;
pub mod sim;
pub mod soak;
pub mod sweep;

use clap::{Parser, Subcommand};
use std::path::{Path, PathBuf};

/// The command line of `teleop`: one subcommand per task.
#[derive(Debug, Parser)]
#[command(
    name = "teleop",
    version,
    about = "Delay-compensated bilateral teleoperation (Pan, Canudas-de-Wit, Sename): simulate, analyse, \
             run and report (see the book, docs/src/introduction.md)",
    long_about = None
)]
pub struct Cli {
    #[command(subcommand)]
    pub command: Command,
}

#[derive(Debug, Subcommand)]
pub enum Command {
    /// Simulate a scenario deterministically; print the error table and write
    /// trace.csv, summary.json and figure.svg.
    Sim(sim::SimArgs),
    /// Run every scheme under every channel condition (the scenario's delays, twice
    /// those, jitter, loss, bursts, a blackout); write compare.csv, compare.md, compare.svg
    /// (and, for several joints, compare-joints.csv).
    Compare(compare::CompareArgs),
    /// Print the closed-loop matrices, eigenvalues, gamma_min and the passivity test.
    Analyze(analyze::AnalyzeArgs),
    /// Run a scenario networked on this machine: channel emulator, slave and master as
    /// separate processes over Zenoh on localhost; same outputs as sim plus timing.
    Run(run::RunArgs),
    /// Re-run one side of a networked run from its recorded inbox and check that the
    /// recorded trajectory comes out identical.
    Replay(replay::ReplayArgs),
    /// Simulate a grid of scenario parameters in parallel; write sweep.csv and heatmap.svg.
    Sweep(sweep::SweepArgs),
    /// Join the output folders of the shards of one `teleop compare` or `teleop sweep`
    /// run (`--shard K/N`) into what the unsharded run writes.
    Merge(merge::MergeArgs),
    /// A reference device process for a side whose plant is external: simulates its
    /// plant and operator (or environment) and speaks the plant keys (a driver template).
    Device(device::DeviceArgs),
    /// Publish the operator's external force on a run's force key (a device driver's role).
    Force(force::ForceArgs),
    /// Measure speed and timing (simulation, real time, transport, emulator capacity),
    /// each against a baseline measured in the same run; write bench.json and bench.txt.
    Bench(bench::BenchArgs),
    /// A long networked run with a row of figures per minute (lateness, overruns, delay
    /// error, clock offset, RSS and CPU per process, bytes written); soak.csv, soak.json.
    Soak(soak::SoakArgs),
    /// Make a CA, one certificate per role and each role's Zenoh configuration (mutual
    /// TLS, endpoints, access control) for a secure run on named hosts.
    Pki(pki::PkiArgs),
    /// Write a fresh authentication key for a run (32 random bytes as hex, mode 0600),
    /// to give every process of the run with --auth-key.
    Key(key::KeyArgs),
    /// List the runs live on the Zenoh network (through a router, --connect): each
    /// process, its state, run time, step, safe mode and clock offset, and the roles gone.
    Ls(ls::LsArgs),
    /// Convert an earlier run's CSV files: `teleop export DIR --to mcap` writes
    /// DIR/trace.mcap (see the book, docs/src/guide/looking.md).
    Export(export::ExportArgs),
    #[command(hide = true)]
    RawSink(bench::RawSinkArgs),
}

/// `--scheme all|<name>`: the schemes a command runs, overriding the scenario's
/// `scheme` (an unknown name is refused with the list of registered ones).
#[derive(Debug, Clone, PartialEq)]
pub struct SchemeArg(pub Vec<common::scheme::Scheme>);

impl std::str::FromStr for SchemeArg {
    type Err = common::scheme::UnknownScheme;
    fn from_str(word: &str) -> Result<Self, Self::Err> {
        common::scheme::Scheme::select(word).map(SchemeArg)
    }
}

/// A command's failure: bad input (exit 2), a failure while running (exit 1), or a
/// degraded run (exit 3); the same for every binary of the workspace.
pub use runtime::program::Failure;

/// Runs one parsed command.
pub fn run(cli: Cli) -> Result<(), Failure> {
    match cli.command {
        Command::Sim(args) => sim::run(&args),
        Command::Analyze(args) => analyze::run(&args),
        Command::Compare(args) => compare::run(&args),
        Command::Run(args) => run::run(&args),
        Command::Replay(args) => replay::run(&args),
        Command::Bench(args) => bench::run(&args),
        Command::Soak(args) => soak::run(&args),
        Command::Force(args) => force::run(&args),
        Command::Device(args) => device::run(&args),
        Command::Sweep(args) => sweep::run(&args),
        Command::Merge(args) => merge::run(&args),
        Command::Pki(args) => pki::run(&args),
        Command::Key(args) => key::run(&args),
        Command::Ls(args) => ls::run(&args),
        Command::Export(args) => export::run(&args),
        Command::RawSink(args) => bench::raw_sink(&args),
    }
}

/// Loads a scenario; its errors are input errors.
pub fn load_scenario(path: &Path) -> Result<common::scenario::Scenario, Failure> {
    common::scenario::Scenario::load(path).map_err(|e| Failure::Input(e.into()))
}

/// The default output folder for a scenario: `runs/<name>`.
pub fn default_out(name: &str) -> PathBuf {
    Path::new("runs").join(name)
}
