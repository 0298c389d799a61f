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
//!    [`tdpa`] the two that exchange other words than the plant's, [`proposed_passive`]
//!    one that wraps another scheme's laws (with [`passivity`], the observer and
//!    controllers it shares with [`tdpa`]). Each law also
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

use crate::error::FieldError;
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
    type Err = UnknownScheme;
    fn from_str(name: &str) -> Result<Self, UnknownScheme> {
        Scheme::named(name).ok_or_else(|| UnknownScheme { name: name.to_string(), all_allowed: false })
    }
}

/// A word that names no registered scheme; its message lists the registered names.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub struct UnknownScheme {
    /// The word given.
    pub name: String,
    /// `all` would have been accepted too ([`Scheme::select`]).
    pub all_allowed: bool,
}

impl std::fmt::Display for UnknownScheme {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "unknown scheme `{}` (known: {})", self.name, Scheme::names().join(", "))?;
        if self.all_allowed {
            f.write_str(", or `all`")?;
        }
        Ok(())
    }
}

/// Builds one side's node: new, or rejoining with each joint at rest at its position.
type Build = fn(Role, NodeSetup, Option<&[f64]>) -> Box<dyn Node>;

/// What the registry keeps of a scheme.
struct Entry {
    name: &'static str,
    build: Build,
    pair: fn(NodeSetup) -> Box<dyn Pair>,
    check: fn(&str, &toml::Table) -> Result<(), FieldError>,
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

/// The parameters of `L` in the scenario's table `[schemes.<scheme>]`; the error names
/// the parameter when its check does, else the table.
fn params<L: Law>(scheme: &str, table: &toml::Table) -> Result<L::Params, FieldError> {
    toml::Value::Table(table.clone())
        .try_into()
        .map_err(|e: toml::de::Error| FieldError::in_table(&format!("schemes.{scheme}"), e.message()))
}

/// The parameters of `L` in a table the scenario checked when it was loaded.
fn checked_params<L: Law>(table: &toml::Table) -> L::Params {
    toml::Value::Table(table.clone()).try_into().unwrap_or_default()
}

fn check<M: Law, S: Law>(scheme: &str, table: &toml::Table) -> Result<(), FieldError> {
    params::<M>(scheme, table).map(drop)?;
    params::<S>(scheme, table).map(drop)
}

fn build<M: SideLaw, S: SideLaw>(role: Role, setup: NodeSetup, rejoin_x: Option<&[f64]>) -> Box<dyn Node> {
    let table = setup.scheme_params.clone();
    match role {
        Role::Master => {
            let p = checked_params::<M>(&table);
            Box::new(match rejoin_x {
                Some(x) => node::MasterNode::<M>::rejoin(setup, p, x),
                None => node::MasterNode::<M>::new(setup, p),
            })
        }
        Role::Slave => {
            let p = checked_params::<S>(&table);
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
    let table = setup.scheme_params.clone();
    let master = node::MasterNode::<M>::new(setup.clone(), checked_params::<M>(&table));
    let slave = node::SlaveNode::<S>::new(setup, checked_params::<S>(&table));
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
    PROPOSED_PASSIVE = "proposed-passive": proposed_passive twinned,
}

/// The time-domain passivity observer, controllers and drift compensation that
/// [`tdpa`] and [`proposed_passive`] share.
pub mod passivity;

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

    /// Checks a `[schemes.<name>]` table against both of its laws' parameters; the
    /// error's field is `schemes.<name>.<parameter>`, or `schemes.<name>` for a key
    /// the table may not have.
    pub fn check_params(self, table: &toml::Table) -> Result<(), FieldError> {
        (REGISTRY[self.0].check)(self.name(), table)
    }

    /// The node of one side ([`Role::Master`] or [`Role::Slave`]; the emulator has
    /// none) running this scheme; `rejoin_x` restarts it mid-run with each joint's
    /// plant at rest there ([`crate::node::MasterNode::rejoin`]).
    pub fn node(self, role: Role, setup: NodeSetup, rejoin_x: Option<&[f64]>) -> Box<dyn Node> {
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
    pub fn select(word: &str) -> Result<Vec<Scheme>, UnknownScheme> {
        if word == "all" {
            return Ok(Scheme::all());
        }
        word.parse().map(|s| vec![s]).map_err(|e: UnknownScheme| UnknownScheme { all_allowed: true, ..e })
    }
}
