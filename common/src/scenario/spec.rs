//! The scenario file as written: every section with its defaults (the paper's).

use super::environment::{EnvironmentJointSpec, EnvironmentSpec};
use crate::delay::DelayConvention;
use crate::model::Params;
use serde::Deserialize;
use std::collections::BTreeMap;
use std::path::PathBuf;

fn one() -> f64 {
    1.0
}

fn half() -> f64 {
    0.5
}

/// A force signal as written in the file.
#[derive(Debug, Clone, Deserialize, PartialEq)]
#[serde(tag = "kind", rename_all = "kebab-case", deny_unknown_fields)]
pub enum SignalSpec {
    Zero,
    Sine {
        amplitude: f64,
        #[serde(default = "one")]
        omega_rad_s: f64,
        #[serde(default)]
        phase_rad: f64,
        #[serde(default)]
        offset: f64,
    },
    /// A CSV of `t_s,value` rows, relative to the scenario file.
    Trace {
        file: PathBuf,
    },
    /// `[t_s, value]` points, linear between them and held at the ends.
    Points {
        points: Vec<[f64; 2]>,
    },
    /// Approach, press and release: from 0 to `approach_n` over `ramp_s`, held until
    /// `press_at_s`; up to `press_n` over `ramp_s`, held `hold_s`; down to `release_n`
    /// (negative pulls back) over `ramp_s`, held `release_hold_s`; back to 0 over `ramp_s`.
    Press {
        approach_n: f64,
        press_at_s: f64,
        press_n: f64,
        hold_s: f64,
        #[serde(default)]
        release_n: f64,
        #[serde(default = "one")]
        release_hold_s: f64,
        #[serde(default = "half")]
        ramp_s: f64,
    },
    /// A logarithmic chirp `offset + amplitude sin(phi(t))` from `f0_hz` at `start_s` to
    /// `f1_hz` at `start_s + sweep_s` (instantaneous frequency `f0 (f1/f0)^(tau/sweep_s)`),
    /// zero before and `offset` after.
    Chirp {
        amplitude: f64,
        f0_hz: f64,
        f1_hz: f64,
        sweep_s: f64,
        #[serde(default)]
        start_s: f64,
        #[serde(default)]
        offset: f64,
    },
    /// Published by another program on the run's operator-force key (networked runs).
    External,
}

/// Jitter added to a delay profile.
#[derive(Debug, Clone, Copy, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct JitterSpec {
    /// Half-width of the uniform jitter (s).
    pub bound_s: f64,
    #[serde(default)]
    pub seed: u64,
}

/// A delay profile as written in the file.
#[derive(Debug, Clone, Deserialize, PartialEq)]
#[serde(tag = "kind", rename_all = "kebab-case", deny_unknown_fields)]
pub enum DelaySpec {
    Constant {
        delay_s: f64,
        jitter: Option<JitterSpec>,
    },
    Sine {
        mean_s: f64,
        amplitude_s: f64,
        #[serde(default = "one")]
        omega_rad_s: f64,
        #[serde(default)]
        phase_rad: f64,
        jitter: Option<JitterSpec>,
    },
    /// A CSV of `t_s,delay_s` rows, relative to the scenario file.
    Trace {
        file: PathBuf,
        jitter: Option<JitterSpec>,
    },
    /// `before_s` until `at_s`, then linearly to `after_s` over `ramp_s` (0: at once),
    /// then `after_s`.
    Step {
        before_s: f64,
        after_s: f64,
        at_s: f64,
        #[serde(default)]
        ramp_s: f64,
        jitter: Option<JitterSpec>,
    },
    /// `base_s`, and `count` spikes every `every_s` from `first_s`: each rises to
    /// `base_s + height_s` over `rise_s`, stays `hold_s` and falls back over `fall_s`.
    Spikes {
        base_s: f64,
        height_s: f64,
        first_s: f64,
        every_s: f64,
        count: u32,
        rise_s: f64,
        #[serde(default)]
        hold_s: f64,
        fall_s: f64,
        jitter: Option<JitterSpec>,
    },
}

impl DelaySpec {
    fn paper() -> Self {
        DelaySpec::Sine { mean_s: 0.4, amplitude_s: 0.2, omega_rad_s: 1.0, phase_rad: 0.0, jitter: None }
    }
}

/// `[master]`: master actuator and controller, eqs. (1) and (5).
#[derive(Debug, Clone, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
#[allow(non_snake_case)]
pub struct MasterSpec {
    pub Mm: f64,
    pub Bm: f64,
    pub Km: f64,
    pub alpha: f64,
    pub beta: f64,
    /// Initial position (rad) and velocity (rad/s).
    pub x0: f64,
    pub v0: f64,
    /// `[master.plant]`: where the master's plant is.
    pub plant: PlantSpec,
    /// `[master.arm]`: the master's two joints are the links of this arm.
    pub arm: Option<ArmSpec>,
}

impl Default for MasterSpec {
    fn default() -> Self {
        let p = Params::default();
        Self {
            Mm: p.mm,
            Bm: p.bm,
            Km: p.km,
            alpha: p.alpha,
            beta: p.beta,
            x0: 0.1,
            v0: 0.0,
            plant: PlantSpec::default(),
            arm: None,
        }
    }
}

/// `[master.arm]`, `[slave.arm]`: a side whose two joints are the links of one planar
/// arm, `M(q) q'' + C(q, q') q' + g(q) = tau` ([`crate::plant::arm::TwoLinkArm`]),
/// driven by a computed-torque inner loop that makes each joint's closed loop the
/// joint's impedance; the defaults are [`crate::plant::arm::TwoLinkArm::example`]'s.
#[derive(Debug, Clone, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct ArmSpec {
    /// Link masses (kg), lengths (m), centres of mass from each link's proximal joint
    /// (m) and inertias about them (kg m^2).
    pub m1: f64,
    pub m2: f64,
    pub l1: f64,
    pub l2: f64,
    pub lc1: f64,
    pub lc2: f64,
    pub i1: f64,
    pub i2: f64,
    /// Gravity in the arm's plane (m/s^2): 9.81 for a vertical plane, 0 for a
    /// horizontal one.
    pub gravity_m_s2: f64,
    /// How far the inner loop's model of the masses and inertias is off (0.2: 20 %
    /// heavier than the arm); 0 is an exact model.
    pub mass_error: f64,
}

impl Default for ArmSpec {
    fn default() -> Self {
        let a = crate::plant::arm::TwoLinkArm::example();
        Self {
            m1: a.m1,
            m2: a.m2,
            l1: a.l1,
            l2: a.l2,
            lc1: a.lc1,
            lc2: a.lc2,
            i1: a.i1,
            i2: a.i2,
            gravity_m_s2: a.gravity,
            mass_error: 0.0,
        }
    }
}

/// `[joint.<k>.master]`: joint `k`'s master keys that differ from joint 1's.
#[derive(Debug, Clone, Deserialize, PartialEq, Default)]
#[serde(deny_unknown_fields)]
#[allow(non_snake_case)]
pub struct MasterJointSpec {
    pub Mm: Option<f64>,
    pub Bm: Option<f64>,
    pub Km: Option<f64>,
    pub alpha: Option<f64>,
    pub beta: Option<f64>,
    pub x0: Option<f64>,
    pub v0: Option<f64>,
}

/// `[joint.<k>.slave]`: joint `k`'s slave keys that differ from joint 1's.
#[derive(Debug, Clone, Deserialize, PartialEq, Default)]
#[serde(deny_unknown_fields)]
#[allow(non_snake_case)]
pub struct SlaveJointSpec {
    pub Ms: Option<f64>,
    pub Bs: Option<f64>,
    pub Ks: Option<f64>,
    pub kf: Option<f64>,
    pub Bw: Option<f64>,
    pub Kw: Option<f64>,
    pub x0: Option<f64>,
    pub v0: Option<f64>,
}

/// `[joint.<k>.operator]`: joint `k`'s operator keys that differ from joint 1's.
#[derive(Debug, Clone, Deserialize, PartialEq, Default)]
#[serde(deny_unknown_fields)]
#[allow(non_snake_case)]
pub struct OperatorJointSpec {
    pub Mhd: Option<f64>,
    pub Bhd: Option<f64>,
    pub Khd: Option<f64>,
    pub Mhn: Option<f64>,
    pub Bhn: Option<f64>,
    pub Khn: Option<f64>,
    pub force: Option<SignalSpec>,
    pub disturbance: Option<SignalSpec>,
}

/// `[joint.<k>.limits]`: joint `k`'s physical limits that differ from joint 1's (the
/// stamp margin, the jump tolerances and `fault_after` are the side's).
#[derive(Debug, Clone, Deserialize, PartialEq, Default)]
#[serde(deny_unknown_fields)]
pub struct LimitsJointSpec {
    pub position_rad: Option<f64>,
    pub velocity_rad_s: Option<f64>,
    pub force_n: Option<f64>,
    pub acceleration_rad_s2: Option<f64>,
    pub master: Option<crate::gate::SideLimitsSpec>,
    pub slave: Option<crate::gate::SideLimitsSpec>,
}

/// `[joint.<k>]` (`k` from 2 to `joints`): what joint `k` changes of joint 1, whose
/// values are the file's `[master]`, `[slave]`, `[operator]`, `[environment]` and
/// `[limits]`. A key left out is joint 1's.
#[derive(Debug, Clone, Deserialize, PartialEq, Default)]
#[serde(deny_unknown_fields, default)]
pub struct JointSpec {
    pub master: MasterJointSpec,
    pub slave: SlaveJointSpec,
    pub operator: OperatorJointSpec,
    pub environment: EnvironmentJointSpec,
    pub limits: LimitsJointSpec,
}

/// `[master.plant]`, `[slave.plant]`: where a side's plant is ([`crate::plant`]).
#[derive(Debug, Clone, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct PlantSpec {
    /// `"simulated"` (the node integrates it), `"external"` (a device process over
    /// Zenoh) or `"ros2"` (slave only: a ROS 2 robot through rmw_zenoh).
    pub kind: crate::plant::PlantKind,
    /// A measured state older than this (s), or none, is a device fault.
    pub state_timeout_s: f64,
    /// Commands are saturated to +-this (N·m).
    pub command_limit: f64,
    /// How far beyond the measured state's age the node predicts the measured force
    /// (s): from the step to the middle of the step over which its command acts on the
    /// device, half a step plus the command's way there ([`crate::plant`]).
    pub lead_s: f64,
    /// `[slave.plant.ros2]`: topics, joint, domain and distribution (kind = "ros2").
    pub ros2: Option<Ros2Spec>,
}

impl Default for PlantSpec {
    fn default() -> Self {
        Self {
            kind: crate::plant::PlantKind::Simulated,
            state_timeout_s: 0.05,
            command_limit: 100.0,
            lead_s: 0.001,
            ros2: None,
        }
    }
}

/// `[slave.plant.ros2]`: the robot's ROS 2 interface.
#[derive(Debug, Clone, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct Ros2Spec {
    /// The `sensor_msgs/msg/JointState` topic the robot publishes.
    pub state_topic: String,
    /// The `std_msgs/msg/Float64MultiArray` topic of its forward effort controller.
    pub command_topic: String,
    /// The one joint (by name in JointState) a side of one joint teleoperates; the
    /// same as `joints = [joint]`.
    pub joint: Option<String>,
    /// The joints (by name in JointState) the side's joints are, in joint order: as
    /// many as the scenario's `joints` (default: `joint1`, `joint2`, ...).
    pub joints: Vec<String>,
    /// `ROS_DOMAIN_ID`.
    pub domain_id: u32,
    /// The distribution whose rmw_zenoh key and token layout is used (`jazzy`).
    pub distro: String,
}

impl Default for Ros2Spec {
    fn default() -> Self {
        Self {
            state_topic: "/joint_states".into(),
            command_topic: "/effort_controller/commands".into(),
            joint: None,
            joints: Vec::new(),
            domain_id: 0,
            distro: "jazzy".into(),
        }
    }
}

/// `[slave]`: slave actuator and controller, eqs. (1) and (5).
#[derive(Debug, Clone, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
#[allow(non_snake_case)]
pub struct SlaveSpec {
    pub Ms: f64,
    pub Bs: f64,
    pub Ks: f64,
    pub kf: f64,
    pub Bw: f64,
    pub Kw: f64,
    pub x0: f64,
    pub v0: f64,
    /// `[slave.plant]`: where the slave's plant is.
    pub plant: PlantSpec,
    /// `[slave.arm]`: the slave's two joints are the links of this arm.
    pub arm: Option<ArmSpec>,
}

impl Default for SlaveSpec {
    fn default() -> Self {
        let p = Params::default();
        Self {
            Ms: p.ms,
            Bs: p.bs,
            Ks: p.ks,
            kf: p.kf,
            Bw: p.bw,
            Kw: p.kw,
            x0: 0.1,
            v0: 0.0,
            plant: PlantSpec::default(),
            arm: None,
        }
    }
}

/// `[operator]`: the operator impedance, eq. (2), and the external force.
#[derive(Debug, Clone, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
#[allow(non_snake_case)]
pub struct OperatorSpec {
    pub Mhd: f64,
    pub Bhd: f64,
    pub Khd: f64,
    pub Mhn: f64,
    pub Bhn: f64,
    pub Khn: f64,
    /// `Fhext(t)`; the paper's is `5 sin t`.
    pub force: SignalSpec,
    /// Added to the real operator force; unknown to the predictors (case iii).
    pub disturbance: SignalSpec,
}

impl Default for OperatorSpec {
    fn default() -> Self {
        let p = Params::default();
        Self {
            Mhd: p.mhd,
            Bhd: p.bhd,
            Khd: p.khd,
            Mhn: p.mhn,
            Bhn: p.bhn,
            Khn: p.khn,
            force: SignalSpec::Sine { amplitude: 5.0, omega_rad_s: 1.0, phase_rad: 0.0, offset: 0.0 },
            disturbance: SignalSpec::Zero,
        }
    }
}

/// How the sides obtain the delay their controllers and predictors use.
#[derive(Debug, Clone, Copy, Deserialize, PartialEq, Eq)]
#[serde(rename_all = "kebab-case")]
pub enum EstimateMode {
    Measured,
    PerDirection,
    /// Per direction, the peer's reports extrapolated to now by a linear trend.
    PerDirectionTrend,
    Profile,
    /// The channel's true profiles, read at the side's time: a reference only.
    Oracle,
}

/// The default window of the per-direction trend (s): a hundred reports at 1 kHz.
pub const DEFAULT_TREND_WINDOW_S: f64 = 0.1;

/// `[delay]`: the channel's delay per direction and how it is estimated.
#[derive(Debug, Clone, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct DelaySection {
    /// The delay bound `T*` of Assumption 1 (s): every profile must stay below it.
    pub bound_s: f64,
    /// How both directions read their profile: `"arrival"` (the paper's `x(t - T(t))`)
    /// or `"departure"` (`s + T(s)`); see docs/model.md.
    pub convention: DelayConvention,
    pub m2s: DelaySpec,
    pub s2m: DelaySpec,
    pub estimate: EstimateMode,
    /// With `estimate = "profile"`: the `That(t)` every artificial delay uses.
    pub estimate_profile: Option<DelaySpec>,
    /// With `estimate = "per-direction-trend"`: how far back (s) the peer's delay
    /// reports are fitted (default [`DEFAULT_TREND_WINDOW_S`]).
    pub trend_window_s: Option<f64>,
}

impl Default for DelaySection {
    fn default() -> Self {
        Self {
            bound_s: 1.0,
            convention: DelayConvention::Arrival,
            m2s: DelaySpec::paper(),
            s2m: DelaySpec::paper(),
            estimate: EstimateMode::Measured,
            estimate_profile: None,
            trend_window_s: None,
        }
    }
}

/// A loss model as written (`[channel]`).
#[derive(Debug, Clone, Deserialize, PartialEq, Default)]
#[serde(tag = "kind", rename_all = "kebab-case", deny_unknown_fields)]
pub enum LossSpec {
    #[default]
    None,
    /// Each sample independently with probability `p`.
    Bernoulli { p: f64 },
    /// Two-state Markov chain per sample ([`crate::channel::Loss::GilbertElliott`]).
    GilbertElliott { p_gb: f64, p_bg: f64, loss_good: f64, loss_bad: f64 },
}

/// `[channel]`: what the channel drops besides delaying, per direction. The simulator
/// applies it; `teleop run` hands it to the channel emulator.
#[derive(Debug, Clone, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct ChannelSection {
    pub loss_m2s: LossSpec,
    pub loss_s2m: LossSpec,
    /// The loss processes' seed (m2s draws from `seed`, s2m from `seed + 1`, as the
    /// emulator's lanes).
    pub seed: u64,
    /// Blackout windows `[from_s, to_s]` of stamps whose samples are all dropped.
    pub blackout_m2s: Vec<[f64; 2]>,
    pub blackout_s2m: Vec<[f64; 2]>,
}

impl Default for ChannelSection {
    fn default() -> Self {
        Self { loss_m2s: LossSpec::None, loss_s2m: LossSpec::None, seed: 1, blackout_m2s: vec![], blackout_s2m: vec![] }
    }
}

/// The file as written.
#[derive(Debug, Clone, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct ScenarioSpec {
    pub duration_s: f64,
    pub step_s: f64,
    /// `"all"` (every registered scheme, in registry order) or one scheme's name.
    pub scheme: String,
    /// How many joints each side has (1 to [`crate::sample::MAX_JOINTS`]).
    pub joints: u32,
    /// `[joint.<k>]`: what joint `k` (2 to `joints`) changes of joint 1.
    pub joint: BTreeMap<String, JointSpec>,
    /// `[schemes.<name>]`: each scheme's own parameters ([`crate::law::Law::Params`]).
    pub schemes: BTreeMap<String, toml::Table>,
    pub master: MasterSpec,
    pub slave: SlaveSpec,
    pub operator: OperatorSpec,
    pub environment: EnvironmentSpec,
    pub delay: DelaySection,
    pub channel: ChannelSection,
    pub limits: crate::gate::LimitsSection,
    /// `[ros2_watch]`: each side also publishes its state for ROS 2 tools (any plant).
    pub ros2_watch: Ros2WatchSpec,
}

/// `[ros2_watch]`: each side publishes its state as `sensor_msgs/msg/JointState` on
/// `/teleop/<side>/joint_state` and the master the force it reflects as
/// `geometry_msgs/msg/WrenchStamped` on `/teleop/master/reflected_force`, every
/// `every` steps, over rmw_zenoh's keys of `domain_id`.
#[derive(Debug, Clone, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct Ros2WatchSpec {
    pub enabled: bool,
    pub domain_id: u32,
    pub every: u32,
}

impl Default for Ros2WatchSpec {
    fn default() -> Self {
        Self { enabled: false, domain_id: 0, every: 10 }
    }
}

impl Default for ScenarioSpec {
    fn default() -> Self {
        Self {
            duration_s: 20.0,
            step_s: 0.001,
            scheme: "all".into(),
            joints: 1,
            joint: BTreeMap::new(),
            schemes: BTreeMap::new(),
            master: MasterSpec::default(),
            slave: SlaveSpec::default(),
            operator: OperatorSpec::default(),
            environment: EnvironmentSpec::default(),
            delay: DelaySection::default(),
            channel: ChannelSection::default(),
            limits: crate::gate::LimitsSection::default(),
            ros2_watch: Ros2WatchSpec::default(),
        }
    }
}
