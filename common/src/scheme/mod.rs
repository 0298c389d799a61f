//! The scheme boundary: what a teleoperation scheme supplies to the side nodes of
//! [`crate::node`], and the registry of schemes.
//!
//! A node owns everything every scheme shares: the plant and the operator or the
//! environment, RK4, the history of what it sent, the freshest received sample, the
//! delays it uses, safe mode and the re-alignment protocol ([`crate::align`]), and the
//! wire sample. A scheme supplies, for each side, a [`Law`]: its control law, its own
//! state integrated with the plant, the history of that state, and the six words it
//! carries in every sample.
//!
//! # Adding a scheme
//! 1. Write `common/src/scheme/<name>.rs` with a master law and a slave law (each a
//!    [`Law`]), their parameters (`Params`, read from the scenario's `[schemes.<name>]`
//!    table; an empty struct with `#[serde(deny_unknown_fields)]` if there are none) and
//!    a type implementing [`SchemeKind`] that names them. [`no_prediction`] is the
//!    smallest example, [`proposed`] the paper's.
//! 2. Declare the module below and add one line to the `schemes!` registry.
//!
//! `teleop sim/run/sweep/replay`, the master and slave binaries and the trace writer
//! find it by its name from then on; the scenario's `scheme = "<name>"` selects it.

pub mod no_prediction;
pub mod proposed;

use crate::model::Models;
use crate::node::{self, Node, NodeSetup, UsedDelays};
use nalgebra::SVector;
use serde::de::DeserializeOwned;
use std::fmt::Debug;

/// A state integrated by RK4: the node's plant and a law's own state are each one.
pub trait StateVector: Copy + Debug + Send + 'static {
    fn zeros() -> Self;
    /// `self + k * s`, an intermediate RK4 stage.
    fn stage(&self, k: &Self, s: f64) -> Self;
    /// `self + (k1 + (k2 + k3) * 2 + k4) * h6`, the RK4 update.
    fn update(&self, k: [&Self; 4], h6: f64) -> Self;
    fn as_slice(&self) -> &[f64];
}

impl<const N: usize> StateVector for SVector<f64, N> {
    fn zeros() -> Self {
        SVector::zeros()
    }
    #[inline]
    fn stage(&self, k: &Self, s: f64) -> Self {
        self + k * s
    }
    #[inline]
    fn update(&self, [k1, k2, k3, k4]: [&Self; 4], h6: f64) -> Self {
        self + (k1 + (k2 + k3) * 2.0 + k4) * h6
    }
    fn as_slice(&self) -> &[f64] {
        SVector::as_slice(self)
    }
}

/// Position, velocity and force of one side.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Signals {
    pub x: f64,
    pub v: f64,
    pub force: f64,
}

/// What a law sees once per step, before RK4.
#[derive(Debug, Clone, Copy)]
pub struct StepInputs<'a> {
    pub models: &'a Models,
    pub t_ns: i64,
    /// The delays used for each direction's signals ([`crate::node::DelayEstimate`]).
    pub used: UsedDelays,
    /// The freshest received sample's `(x, v, force)`, or the peer's rest values
    /// before one has arrived.
    pub received: Signals,
    /// What this side sent, looked up at `t - That` of its own outgoing direction: the
    /// sample the peer has just received, as far as this side can tell.
    pub sent_delayed: Signals,
}

/// What a law sees at each RK4 stage: the stage time (s) and this side's plant, with
/// the force on it from outside (the operator's `Fh` at the master, `Fe` at the slave).
#[derive(Debug, Clone, Copy)]
pub struct Stage {
    pub t: f64,
    pub own: Signals,
}

/// The predicted velocities a law reports at a stage (NaN when it predicts nothing).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Predicted {
    pub vmhat: f64,
    pub vshat: f64,
}

impl Predicted {
    pub const NONE: Predicted = Predicted { vmhat: f64::NAN, vshat: f64::NAN };
}

/// A law's answer at one stage: the control force, its state's derivative, and its
/// predicted velocities.
#[derive(Debug, Clone, Copy)]
pub struct Output<Z> {
    pub u: f64,
    pub dz: Z,
    pub predicted: Predicted,
}

/// The trace's prediction columns `(xmhat, vmhat, xshat, vshat)` (NaN when none).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Predictions {
    pub xmhat: f64,
    pub vmhat: f64,
    pub xshat: f64,
    pub vshat: f64,
}

/// One side's control law within a scheme. The node calls, every step:
/// [`Law::hold`] once, [`Law::rates`] at each of the four RK4 stages (unless in safe
/// mode, where the node applies its own safe law and the law's state stands still),
/// then [`Law::record`] with the state at the step's start.
pub trait Law: Clone + Debug + Send + 'static {
    /// What it reads from the scenario's `[schemes.<name>]` table.
    type Params: DeserializeOwned + Default + Debug;
    /// Its own state, integrated with the plant in the same RK4 step.
    type State: StateVector;
    /// What it computes once per step and holds over the stages.
    type Held: Copy;
    /// Whether safe mode latches and the node re-aligns this state with the peer's
    /// after an outage or a restart ([`crate::align`]); without it a side leaves safe
    /// mode at the first fresh sample.
    const ALIGNS: bool;

    /// The law and its initial state for `setup` (with its rejoin values, if any).
    fn new(setup: &NodeSetup, params: Self::Params) -> (Self, Self::State);
    /// Once per step, before RK4.
    fn hold(&self, z: &Self::State, inputs: &StepInputs) -> Self::Held;
    /// The control, the state's derivative and the predictions at one stage.
    fn rates(&self, models: &Models, stage: &Stage, z: &Self::State, held: &Self::Held) -> Output<Self::State>;
    /// After RK4: records what later steps look up, `z` being the state at `t_ns` and
    /// `predicted` what [`Law::rates`] reported at the first stage.
    fn record(&mut self, t_ns: i64, z: &Self::State, predicted: Predicted);
    /// What the predictions are in safe mode, standing still.
    fn standing(&self) -> Predicted;
    /// The trace's prediction columns for state `z`.
    fn predictions(&self, z: &Self::State, predicted: Predicted) -> Predictions;
    /// The six words every sample carries (`SyncInfo::state`).
    fn words(&self, z: &Self::State) -> [f64; 6];
    /// Re-alignment (only when [`Law::ALIGNS`]): the state becomes `words` and every
    /// stored value of it its standing value.
    fn realign(&mut self, _z: &mut Self::State, _words: &[f64; 6]) {}
}

/// A scheme: a name and a law for each side. See the module documentation.
pub trait SchemeKind: 'static {
    /// The name in scenario files, on the command line and in `meta.json`.
    const NAME: &'static str;
    type Master: Law;
    type Slave: Law;
}

/// A registered scheme, by its place in the registry.
#[derive(Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct Scheme(usize);

impl Debug for Scheme {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

impl std::fmt::Display for Scheme {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

impl std::str::FromStr for Scheme {
    type Err = String;
    fn from_str(name: &str) -> Result<Self, String> {
        Scheme::named(name).ok_or_else(|| format!("unknown scheme `{name}` (known: {})", Scheme::names().join(", ")))
    }
}

/// What the registry keeps of a scheme.
struct Entry {
    name: &'static str,
    build: fn(bool, NodeSetup, Option<f64>) -> Box<dyn Node>,
    check: fn(&toml::Table) -> Result<(), String>,
}

impl Entry {
    const fn of<K: SchemeKind>() -> Self {
        Entry { name: K::NAME, build: build::<K>, check: check::<K> }
    }
}

fn params<L: Law>(table: &toml::Table) -> Result<L::Params, String> {
    toml::Value::Table(table.clone()).try_into().map_err(|e: toml::de::Error| e.message().to_string())
}

fn check<K: SchemeKind>(table: &toml::Table) -> Result<(), String> {
    params::<K::Master>(table).map(drop)?;
    params::<K::Slave>(table).map(drop)
}

fn build<K: SchemeKind>(master: bool, setup: NodeSetup, rejoin_x: Option<f64>) -> Box<dyn Node> {
    // The scenario checked the table when it was loaded.
    let table = setup.scheme_params.clone();
    if master {
        let p = params::<K::Master>(&table).unwrap_or_default();
        Box::new(match rejoin_x {
            Some(x) => node::MasterNode::<K::Master>::rejoin(setup, p, x),
            None => node::MasterNode::<K::Master>::new(setup, p),
        })
    } else {
        let p = params::<K::Slave>(&table).unwrap_or_default();
        Box::new(match rejoin_x {
            Some(x) => node::SlaveNode::<K::Slave>::rejoin(setup, p, x),
            None => node::SlaveNode::<K::Slave>::new(setup, p),
        })
    }
}

/// The registry: one line per scheme, `CONST: module::Kind`, in the order `all` runs
/// them.
macro_rules! schemes {
    (@consts $i:expr;) => {};
    (@consts $i:expr; $k:ident : $t:ty, $($rest:tt)*) => {
        impl Scheme {
            #[doc = concat!("The `", stringify!($t), "` scheme.")]
            pub const $k: Scheme = Scheme($i);
        }
        schemes!(@consts $i + 1; $($rest)*);
    };
    ($($k:ident : $t:ty),+ $(,)?) => {
        const REGISTRY: &[Entry] = &[$(Entry::of::<$t>()),+];
        schemes!(@consts 0; $($k : $t,)+);
    };
}

schemes! {
    PROPOSED: proposed::Proposed,
    NO_PREDICTION: no_prediction::NoPrediction,
}

impl Scheme {
    /// Every registered scheme, in registry order.
    pub fn all() -> Vec<Scheme> {
        (0..REGISTRY.len()).map(Scheme).collect()
    }

    /// The registered names.
    pub fn names() -> Vec<&'static str> {
        REGISTRY.iter().map(|e| e.name).collect()
    }

    /// The scheme called `name`.
    pub fn named(name: &str) -> Option<Scheme> {
        REGISTRY.iter().position(|e| e.name == name).map(Scheme)
    }

    /// The name used in files and on the command line.
    pub fn name(self) -> &'static str {
        REGISTRY[self.0].name
    }

    /// Checks a `[schemes.<name>]` table against both of its laws' parameters.
    pub fn check_params(self, table: &toml::Table) -> Result<(), String> {
        (REGISTRY[self.0].check)(table)
    }

    /// The node of one side (`master` or not) running this scheme; `rejoin_x` restarts
    /// it mid-run with its plant at rest there ([`crate::node::MasterNode::rejoin`]).
    pub fn node(self, master: bool, setup: NodeSetup, rejoin_x: Option<f64>) -> Box<dyn Node> {
        (REGISTRY[self.0].build)(master, setup, rejoin_x)
    }
}

/// The parameters of a law that has none: an empty `[schemes.<name>]` table, or none.
#[derive(Debug, Clone, Copy, Default, PartialEq, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct NoParams {}

impl Scheme {
    /// The schemes a word selects: `all`, or one scheme's name.
    pub fn select(word: &str) -> Result<Vec<Scheme>, String> {
        if word == "all" {
            return Ok(Scheme::all());
        }
        word.parse().map(|s| vec![s]).map_err(|e: String| format!("{e}, or `all`"))
    }
}
