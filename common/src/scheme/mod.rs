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
//!    [`tdpa`] the two that exchange other words than the plant's. Each law also
//!    implements [`Predicting`](crate::law::Predicting) and
//!    [`Aligning`](crate::law::Aligning), empty when it predicts nothing and never
//!    re-aligns.
//! 2. Add one line to the `schemes!` registry below: `CONST = "name": module`. It
//!    declares the module and gives the scheme its constant and its name. A scheme
//!    whose two laws compute a part of their rates alike (a
//!    [`Twinned`](crate::law::Twinned) law, as [`proposed`]'s predictor pair) is
//!    registered with `twinned` after the module, so that the simulator computes that
//!    part once for both sides.
//!
//! `teleop sim/run/sweep/replay`, the master and slave binaries and the trace writer
//! find it by its name from then on; the scenario's `scheme = "<name>"` selects it.

pub use crate::law::{Law, NoParams, SideLaw, Twinned};
use crate::node::{self, Node, Pair};
use crate::role::Role;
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
    build: fn(Role, NodeSetup, Option<f64>) -> Box<dyn Node>,
    pair: fn(NodeSetup) -> Box<dyn Pair>,
    check: fn(&toml::Table) -> Result<(), String>,
}

impl Entry {
    const fn of<M: SideLaw, S: SideLaw>(name: &'static str) -> Self {
        Entry { name, build: build::<M, S>, pair: pair::<M, S>, check: check::<M, S> }
    }

    const fn twinned<M: SideLaw + Twinned, S: SideLaw + Twinned<Part = M::Part, Key = M::Key>>(
        name: &'static str,
    ) -> Self {
        Entry { name, build: build::<M, S>, pair: twin_pair::<M, S>, check: check::<M, S> }
    }
}

fn params<L: Law>(table: &toml::Table) -> Result<L::Params, String> {
    toml::Value::Table(table.clone()).try_into().map_err(|e: toml::de::Error| e.message().to_string())
}

fn check<M: Law, S: Law>(table: &toml::Table) -> Result<(), String> {
    params::<M>(table).map(drop)?;
    params::<S>(table).map(drop)
}

fn build<M: SideLaw, S: SideLaw>(role: Role, setup: NodeSetup, rejoin_x: Option<f64>) -> Box<dyn Node> {
    // The scenario checked the table when it was loaded.
    let table = setup.scheme_params.clone();
    match role {
        Role::Master => {
            let p = params::<M>(&table).unwrap_or_default();
            Box::new(match rejoin_x {
                Some(x) => node::MasterNode::<M>::rejoin(setup, p, x),
                None => node::MasterNode::<M>::new(setup, p),
            })
        }
        Role::Slave => {
            let p = params::<S>(&table).unwrap_or_default();
            Box::new(match rejoin_x {
                Some(x) => node::SlaveNode::<S>::rejoin(setup, p, x),
                None => node::SlaveNode::<S>::new(setup, p),
            })
        }
        Role::Emulator => unreachable!("the emulator has no side node"),
    }
}

/// Both nodes of a scheme, from the checked table.
fn nodes<M: SideLaw, S: SideLaw>(setup: NodeSetup) -> (node::MasterNode<M>, node::SlaveNode<S>) {
    // The scenario checked the table when it was loaded.
    let table = setup.scheme_params.clone();
    let master = node::MasterNode::<M>::new(setup.clone(), params::<M>(&table).unwrap_or_default());
    let slave = node::SlaveNode::<S>::new(setup, params::<S>(&table).unwrap_or_default());
    (master, slave)
}

fn pair<M: SideLaw, S: SideLaw>(setup: NodeSetup) -> Box<dyn Pair> {
    let (master, slave) = nodes::<M, S>(setup);
    Box::new(node::NodePair::new(master, slave))
}

fn twin_pair<M: SideLaw + Twinned, S: SideLaw + Twinned<Part = M::Part, Key = M::Key>>(
    setup: NodeSetup,
) -> Box<dyn Pair> {
    let (master, slave) = nodes::<M, S>(setup);
    Box::new(node::TwinPair::new(master, slave))
}

/// The registry: one line per scheme, `CONST = "name": module` (with `twinned` for
/// [`Twinned`] laws), in the order `all` runs them; `module` holds the scheme's
/// `MasterLaw` and `SlaveLaw`.
macro_rules! schemes {
    (@consts $i:expr;) => {};
    (@consts $i:expr; $k:ident = $name:literal : $m:ident $($how:ident)?, $($rest:tt)*) => {
        impl Scheme {
            #[doc = concat!("The `", $name, "` scheme ([`", stringify!($m), "`]).")]
            pub const $k: Scheme = Scheme($i);
        }
        schemes!(@consts $i + 1; $($rest)*);
    };
    (@entry $name:literal $m:ident) => { Entry::of::<$m::MasterLaw, $m::SlaveLaw>($name) };
    (@entry $name:literal $m:ident twinned) => { Entry::twinned::<$m::MasterLaw, $m::SlaveLaw>($name) };
    ($($k:ident = $name:literal : $m:ident $($how:ident)?),+ $(,)?) => {
        $(pub mod $m;)+
        const REGISTRY: &[Entry] = &[$(schemes!(@entry $name $m $($how)?)),+];
        schemes!(@consts 0; $($k = $name : $m $($how)?,)+);
    };
}

schemes! {
    PROPOSED = "proposed": proposed twinned,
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

    /// The node of one side ([`Role::Master`] or [`Role::Slave`]; the emulator has
    /// none) running this scheme; `rejoin_x` restarts it mid-run with its plant at rest
    /// there ([`crate::node::MasterNode::rejoin`]).
    pub fn node(self, role: Role, setup: NodeSetup, rejoin_x: Option<f64>) -> Box<dyn Node> {
        (REGISTRY[self.0].build)(role, setup, rejoin_x)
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
