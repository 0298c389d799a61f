//! The scheme boundary: what a teleoperation scheme supplies to the side nodes of
//! [`crate::node`], and the registry of schemes.
//!
//! A node owns everything every scheme shares: the plant and the operator or the
//! environment, RK4, the history of what it sent, the freshest received sample, the
//! delays it uses, safe mode and the re-alignment protocol ([`crate::align`]), and the
//! wire sample. A scheme supplies, for each side, a [`Law`](crate::law::Law): its control law, its own
//! state integrated with the plant, the history of that state, and the six words it
//! carries in every sample.
//!
//! # Adding a scheme
//! 1. Write `common/src/scheme/<module>.rs` with a master law `MasterLaw` and a slave
//!    law `SlaveLaw` (each a [`Law`](crate::law::Law)) and their parameters (`Params`,
//!    read from the scenario's `[schemes.<name>]` table; [`NoParams`] if there are none).
//!    [`no_prediction`] is the smallest example, [`proposed`] the paper's, [`wave`] and
//!    [`tdpa`] the two that exchange other words than the plant's; a law that predicts
//!    nothing takes its prediction methods from `without_predictions!` (with no twin
//!    part: `Law::Twin` is what both sides' laws compute alike, which the simulator then
//!    computes once, as [`proposed`] does for its predictor pair; `()` if nothing).
//! 2. Add one line to the `schemes!` registry below: `CONST = "name": module`. It
//!    declares the module and gives the scheme its constant and its name.
//!
//! `teleop sim/run/sweep/replay`, the master and slave binaries and the trace writer
//! find it by its name from then on; the scenario's `scheme = "<name>"` selects it.

/// The [`Law`] methods of a law that predicts and records nothing, shares no twin part
/// ([`Law::Twin`]) and whose words, unless [`Law::sent_words`] says otherwise, are zero.
macro_rules! without_predictions {
    () => {
        // Nothing predicted, nothing the two sides compute alike.
        type Twin = ();
        type TwinKey = ();
        fn record(&mut self, _: i64, _: &Self::State, _: $crate::law::Predicted) {}
        fn standing(&self) -> $crate::law::Predicted {
            $crate::law::Predicted::NONE
        }
        fn predictions(&self, _: &Self::State, _: $crate::law::Predicted) -> $crate::law::Predictions {
            $crate::law::Predictions::NONE
        }
        fn words(&self, _: &Self::State) -> [f64; 6] {
            [0.0; 6]
        }
    };
}

pub use crate::law::{Law, NoParams};
use crate::node::{self, Node, Pair};
use crate::setup::NodeSetup;
use std::fmt::Debug;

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
    pair: fn(NodeSetup) -> Box<dyn Pair>,
    check: fn(&toml::Table) -> Result<(), String>,
}

impl Entry {
    const fn of<M: Law, S: Law<Twin = M::Twin, TwinKey = M::TwinKey>>(name: &'static str) -> Self {
        Entry { name, build: build::<M, S>, pair: pair::<M, S>, check: check::<M, S> }
    }
}

fn params<L: Law>(table: &toml::Table) -> Result<L::Params, String> {
    toml::Value::Table(table.clone()).try_into().map_err(|e: toml::de::Error| e.message().to_string())
}

fn check<M: Law, S: Law>(table: &toml::Table) -> Result<(), String> {
    params::<M>(table).map(drop)?;
    params::<S>(table).map(drop)
}

fn build<M: Law, S: Law>(master: bool, setup: NodeSetup, rejoin_x: Option<f64>) -> Box<dyn Node> {
    // The scenario checked the table when it was loaded.
    let table = setup.scheme_params.clone();
    if master {
        let p = params::<M>(&table).unwrap_or_default();
        Box::new(match rejoin_x {
            Some(x) => node::MasterNode::<M>::rejoin(setup, p, x),
            None => node::MasterNode::<M>::new(setup, p),
        })
    } else {
        let p = params::<S>(&table).unwrap_or_default();
        Box::new(match rejoin_x {
            Some(x) => node::SlaveNode::<S>::rejoin(setup, p, x),
            None => node::SlaveNode::<S>::new(setup, p),
        })
    }
}

fn pair<M: Law, S: Law<Twin = M::Twin, TwinKey = M::TwinKey>>(setup: NodeSetup) -> Box<dyn Pair> {
    // The scenario checked the table when it was loaded.
    let table = setup.scheme_params.clone();
    let master = node::MasterNode::<M>::new(setup.clone(), params::<M>(&table).unwrap_or_default());
    let slave = node::SlaveNode::<S>::new(setup, params::<S>(&table).unwrap_or_default());
    Box::new(node::NodePair::new(master, slave))
}

/// The registry: one line per scheme, `CONST = "name": module`, in the order `all`
/// runs them; `module` holds the scheme's `MasterLaw` and `SlaveLaw`.
macro_rules! schemes {
    (@consts $i:expr;) => {};
    (@consts $i:expr; $k:ident = $name:literal : $m:ident, $($rest:tt)*) => {
        impl Scheme {
            #[doc = concat!("The `", $name, "` scheme ([`", stringify!($m), "`]).")]
            pub const $k: Scheme = Scheme($i);
        }
        schemes!(@consts $i + 1; $($rest)*);
    };
    ($($k:ident = $name:literal : $m:ident),+ $(,)?) => {
        $(pub mod $m;)+
        const REGISTRY: &[Entry] = &[$(Entry::of::<$m::MasterLaw, $m::SlaveLaw>($name)),+];
        schemes!(@consts 0; $($k = $name : $m,)+);
    };
}

schemes! {
    PROPOSED = "proposed": proposed,
    NO_PREDICTION = "no-prediction": no_prediction,
    WAVE = "wave": wave,
    TDPA = "tdpa": tdpa,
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

    /// Both sides of this scheme for one process ([`crate::node::Pair`]): the nodes
    /// [`Scheme::node`] builds, stepped together.
    pub fn pair(self, setup: NodeSetup) -> Box<dyn Pair> {
        (REGISTRY[self.0].pair)(setup)
    }
}

impl Scheme {
    /// The schemes a word selects: `all`, or one scheme's name.
    pub fn select(word: &str) -> Result<Vec<Scheme>, String> {
        if word == "all" {
            return Ok(Scheme::all());
        }
        word.parse().map(|s| vec![s]).map_err(|e: String| format!("{e}, or `all`"))
    }
}
