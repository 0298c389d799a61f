//! What both side nodes are built from, and the delays a side uses.

use crate::delay::{ChannelDelay, DelayProfile};
use crate::model::Models;
use crate::plant::{ArmSetup, Environment, PlantSetup};
use crate::signal::Signal;

/// How a side obtains the `That` it uses for the artificial delays.
#[derive(Debug, Clone, PartialEq)]
pub enum DelayEstimate {
    /// From the clock stamps of its incoming samples: `That = t - stamp` of the freshest
    /// one, used for every artificial delay.
    Measured,
    /// Its incoming delay for the other side's signals, and the delay the other side
    /// measured (carried in each sample) for its own signals (case ii). That report is
    /// the other direction's delay as it was one incoming delay ago.
    PerDirection,
    /// As [`DelayEstimate::PerDirection`], with the peer's reports extrapolated to the
    /// current time by a least-squares line through the reports stamped within
    /// `window_ns` of the freshest one.
    PerDirectionTrend { window_ns: i64 },
    /// A given profile `That(t)` for every artificial delay, read at the side's current
    /// time (case i).
    Profile(DelayProfile),
    /// Each direction's true channel delay read at the side's current time
    /// ([`ChannelDelay::age_on_arrival_ns`]): what no real side can know, the reference
    /// the per-direction estimates are measured against.
    Oracle { m2s: ChannelDelay, s2m: ChannelDelay },
}

/// Everything both nodes are built from; both sides must agree on it.
#[derive(Debug, Clone, PartialEq)]
pub struct NodeSetup {
    /// The scenario's `[schemes.<name>]` table for `scheme` (empty if none), checked
    /// when the scenario was loaded.
    pub scheme_params: toml::Table,
    pub estimate: DelayEstimate,
    pub step_ns: i64,
    /// How much history to keep: the delay bound plus a margin.
    pub horizon_ns: i64,
    /// The delay bound `T*` (Assumption 1): a side whose freshest sample is older than
    /// this (or that has none once `T*` has passed) is in safe mode.
    pub delay_bound_ns: i64,
    /// Where each side's plant is: integrated by the node, or measured from a device.
    pub master_plant: PlantSetup,
    pub slave_plant: PlantSetup,
    /// A side whose two joints are the links of one arm ([`crate::plant::Coupling`]).
    pub master_arm: Option<ArmSetup>,
    pub slave_arm: Option<ArmSetup>,
    /// Each joint's models, initial state and signals, in joint order (at least one).
    pub joints: Vec<JointSetup>,
}

/// One joint's part of a [`NodeSetup`]: what its law, its plant, its operator and its
/// environment are built from.
#[derive(Debug, Clone, PartialEq)]
pub struct JointSetup {
    pub models: Models,
    pub xm0: f64,
    pub vm0: f64,
    pub xs0: f64,
    pub vs0: f64,
    /// The operator's external force `Fhext(t)` on the joint (master side only).
    pub operator_force: Signal,
    /// Additive disturbance on the real operator force, unknown to the predictors.
    pub operator_disturbance: Signal,
    /// What the joint's slave touches; the predictors' models keep eq. (3) whatever it is.
    pub environment: Environment,
    /// Additive disturbance on the real environment force, unknown to the predictors.
    pub environment_disturbance: Signal,
}

impl NodeSetup {
    /// The side's first joint: all of a one-joint side.
    pub fn first(&self) -> &JointSetup {
        &self.joints[0]
    }
}

/// The delays a side uses for the signals of each direction, or `None` when nothing
/// has arrived yet (lookups then answer the rest values).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct UsedDelays {
    /// For `xm, vm, Fhext` and their predictions.
    pub m2s_ns: Option<i64>,
    /// For `xs, vs, Fe` and their predictions.
    pub s2m_ns: Option<i64>,
}

/// The time to look a history up at for `t - delay`; before any sample, just before
/// t = 0, where everything is at rest.
pub fn lookup_time(t_ns: i64, delay: Option<i64>) -> i64 {
    delay.map_or(-1, |d| t_ns - d)
}
