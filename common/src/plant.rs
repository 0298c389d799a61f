//! Where a side's plant lives: integrated by the node itself (`simulated`, the default),
//! or outside the process (`external`: a device driver over Zenoh; `ros2`: a ROS 2
//! robot through rmw_zenoh). For an external plant the node takes the device's measured
//! state as an explicit input ([`crate::node::Node::set_plant_state`]) and gives its
//! command as an output (the telemetry's `u`), judged here sans IO: the freshest state
//! by the step's time, its age, the device fault when it is older than the timeout, the
//! command's saturation. The node carries the freshest state's position forward to the
//! step's time by its velocity (`x + v age`, the age at most the timeout), so that what
//! it sends is continuous in its stamps whether or not a new state came in since the
//! last step. [`SimulatedDevice`] is the plant and operator (or environment) a
//! reference device process integrates between its own steps.

pub mod arm;
mod coupled;
pub mod dynamics;

pub use coupled::{ArmSetup, Coupling};
pub use dynamics::{MasterPlant, Motion, OperatorDrive, Plant, SlavePlant};

use crate::law::Integrable;
use crate::model::Models;
use crate::role::Role;
use crate::signal::Signal;

/// Where the plant of a side is.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Deserialize, serde::Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum PlantKind {
    /// Integrated by the node (eq. 1), with the operator (2) or the environment (3).
    #[default]
    Simulated,
    /// A device process on `teleop/<run>/<side>/plant/{state,command}`.
    External,
    /// A ROS 2 robot (slave only): `sensor_msgs/msg/JointState` in,
    /// `std_msgs/msg/Float64MultiArray` out, over rmw_zenoh's keys.
    Ros2,
}

impl PlantKind {
    pub fn name(self) -> &'static str {
        match self {
            PlantKind::Simulated => "simulated",
            PlantKind::External => "external",
            PlantKind::Ros2 => "ros2",
        }
    }
}

/// One side's plant as the node needs it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PlantSetup {
    pub kind: PlantKind,
    /// A measured state older than this (or none) is a device fault.
    pub state_timeout_ns: i64,
    /// Commands are saturated to `[-limit, limit]` (N·m).
    pub command_limit_n: f64,
    /// The measured force is predicted this far beyond the state's age (ns): to the
    /// middle of the step over which the command acts on the device.
    pub lead_ns: i64,
}

impl Default for PlantSetup {
    fn default() -> Self {
        Self { kind: PlantKind::Simulated, state_timeout_ns: 50_000_000, command_limit_n: 100.0, lead_ns: 1_000_000 }
    }
}

impl PlantSetup {
    pub fn external(&self) -> bool {
        self.kind != PlantKind::Simulated
    }

    /// `u` saturated to the command limit.
    pub fn saturate(&self, u: f64) -> f64 {
        u.clamp(-self.command_limit_n, self.command_limit_n)
    }
}

/// A measured state of a side's external plant, from its device driver on
/// `teleop/<run>/<side>/plant/state`: `x`, `v` the position (rad) and velocity (rad/s),
/// `force_n` the measured force from outside (the operator's `Fh` on the master, the
/// environment's `Fe` on the slave, N·m). On the wire `stamp_ns` is when it was
/// measured, Unix time (ns) on the clock of the host the side runs on; the side turns it
/// into run time before its node takes the state in.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct PlantState {
    pub run_id: u64,
    pub seq: u64,
    pub stamp_ns: i64,
    pub x: f64,
    pub v: f64,
    pub force_n: f64,
}

impl PlantState {
    /// A state of no run and no sequence number, as a node takes it in.
    pub fn at(stamp_ns: i64, x: f64, v: f64, force_n: f64) -> Self {
        Self { run_id: 0, seq: 0, stamp_ns, x, v, force_n }
    }
}

/// The force's rate is measured over at least this much of the device's time (and at
/// most three times it): long enough that a sensor's noise is not amplified much (a
/// 1.5 ms prediction over a 5 ms baseline scales it by 0.4), short enough to follow an
/// operator.
pub const RATE_WINDOW_NS: i64 = 5_000_000;

/// What a node knows of its external device: the freshest state, whether it is in
/// time, and the measured force's rate.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Device {
    pub freshest: Option<PlantState>,
    /// The base of the force's rate (between one and two windows before the freshest
    /// state once there are enough states) and the state that becomes the next base.
    base: Option<PlantState>,
    next_base: Option<PlantState>,
}

impl Device {
    /// Only a fresher stamp replaces the held state.
    pub fn receive(&mut self, s: PlantState) {
        if self.freshest.is_some_and(|f| s.stamp_ns <= f.stamp_ns) {
            return;
        }
        match self.next_base {
            // After a gap of more than the window (a fault, a restart) the rate starts over.
            Some(n) if s.stamp_ns - n.stamp_ns > 2 * RATE_WINDOW_NS => (self.base, self.next_base) = (Some(s), Some(s)),
            Some(n) if s.stamp_ns - n.stamp_ns >= RATE_WINDOW_NS => (self.base, self.next_base) = (Some(n), Some(s)),
            Some(_) => {}
            None => (self.base, self.next_base) = (Some(s), Some(s)),
        }
        self.freshest = Some(s);
    }

    /// The measured force's rate (per s) over the last one to three windows, zero until
    /// a window's worth of states has come.
    pub fn force_rate(&self) -> f64 {
        match (self.base, self.freshest) {
            (Some(b), Some(f)) if f.stamp_ns - b.stamp_ns >= RATE_WINDOW_NS => {
                (f.force_n - b.force_n) / ((f.stamp_ns - b.stamp_ns) as f64 * 1e-9)
            }
            _ => 0.0,
        }
    }

    /// The age of the freshest state at `t_ns`, and whether the device is at fault
    /// (no state, or one older than the timeout).
    pub fn judge(&self, t_ns: i64, setup: &PlantSetup) -> (Option<i64>, bool) {
        let age = self.freshest.map(|s| (t_ns - s.stamp_ns).max(0));
        (age, age.is_none_or(|a| a > setup.state_timeout_ns))
    }
}

/// An external plant as its node knows it: the plant's setup and what has come of its
/// device. It stands beside the integrated [`Plant`]s: the node integrates the plant's
/// equations only where the device does not measure them.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ExternalPlant {
    setup: PlantSetup,
    device: Device,
}

/// An external plant's device as a node reads it at a step's start.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Reading {
    /// The freshest measured state, if any.
    pub state: Option<PlantState>,
    /// Its age at the step (`None`: no state yet).
    pub age_ns: Option<i64>,
    /// No state, or one older than the timeout: the side is in safe mode.
    pub fault: bool,
    /// How far (s) the position is carried forward by the velocity: the age, at most
    /// the state timeout.
    pub forward_s: f64,
    /// The measured force predicted by its rate over `forward_s` plus the plant's lead:
    /// what the device will measure while the step's command acts on it (zero without a
    /// state).
    pub force: f64,
}

impl Reading {
    /// The measured position carried forward to the step, and the measured velocity.
    pub fn motion(&self) -> Option<Motion> {
        self.state.map(|s| Motion { x: s.x + s.v * self.forward_s, v: s.v })
    }
}

impl ExternalPlant {
    /// The external plant of `setup`, or `None` for a simulated one.
    pub fn new(setup: PlantSetup) -> Option<Self> {
        setup.external().then_some(Self { setup, device: Device::default() })
    }

    /// Takes in a measured state (only a fresher stamp replaces the held one).
    pub fn receive(&mut self, state: PlantState) {
        self.device.receive(state);
    }

    /// The device's freshest state, its age and whether it is at fault at `t_ns`.
    pub fn read(&self, t_ns: i64) -> Reading {
        let (age_ns, fault) = self.device.judge(t_ns, &self.setup);
        // Carried forward no further than the timeout: a stale state is not guessed on.
        let forward_s = age_ns.unwrap_or(0).min(self.setup.state_timeout_ns) as f64 * 1e-9;
        let ahead_s = forward_s + self.setup.lead_ns as f64 * 1e-9;
        let force = self.device.freshest.map_or(0.0, |s| s.force_n + self.device.force_rate() * ahead_s);
        Reading { state: self.device.freshest, age_ns, fault, forward_s, force }
    }

    /// `u` saturated to the command limit.
    pub fn saturate(&self, u: f64) -> f64 {
        self.setup.saturate(u)
    }
}

/// The plant of one side with its operator (master) or environment (slave), as a
/// reference device integrates it: the node's own [`Plant`] under RK4 with the command
/// held, from the scenario's initial state.
#[derive(Debug, Clone)]
pub struct SimulatedDevice {
    arm: DeviceArm,
    force: Signal,
    disturbance: Signal,
}

/// A simulated device's plant and its state.
#[derive(Debug, Clone)]
enum DeviceArm {
    Master(MasterPlant, <MasterPlant as Plant>::State),
    Slave(SlavePlant, <SlavePlant as Plant>::State),
}

/// One RK4 step of `plant` from `state` at `t_s` over `h_s` with `command_n` held, the
/// force from outside driven by `drive(t)`.
fn device_step<P: Plant>(
    plant: &P,
    state: &P::State,
    t_s: f64,
    h_s: f64,
    command_n: f64,
    drive: impl Fn(f64) -> P::Drive,
) -> P::State {
    let rates = |t: f64, s: &P::State| plant.rates(s, command_n, plant.outside(s, drive(t)), false);
    let half = 0.5 * h_s;
    let k1 = rates(t_s, state);
    let k2 = rates(t_s + half, &state.stage(&k1, half));
    let k3 = rates(t_s + half, &state.stage(&k2, half));
    let k4 = rates(t_s + h_s, &state.stage(&k3, h_s));
    state.update([&k1, &k2, &k3, &k4], h_s / 6.0)
}

impl SimulatedDevice {
    /// The plant of side `role` (the master's, or else the slave's), at rest at
    /// `(x0, v0)`; `force` is the operator's `Fhext(t)` (ignored on the slave),
    /// `disturbance` the additive one.
    pub fn new(role: Role, models: &Models, x0: f64, v0: f64, force: Signal, disturbance: Signal) -> Self {
        let at = Motion { x: x0, v: v0 };
        let arm = match role {
            Role::Master => {
                let plant = MasterPlant::new(models);
                DeviceArm::Master(plant, plant.start(at))
            }
            _ => {
                let plant = SlavePlant::new(models);
                DeviceArm::Slave(plant, plant.start(at))
            }
        };
        Self { arm, force, disturbance }
    }

    fn operator(&self, t: f64) -> OperatorDrive {
        OperatorDrive { fhext: self.force.at(t), disturbance: self.disturbance.at(t) }
    }

    /// Integrates from `t_s` over `h_s` with `command_n` held (one RK4 step).
    pub fn advance(&mut self, t_s: f64, h_s: f64, command_n: f64) {
        let (force, disturbance) = (&self.force, &self.disturbance);
        match &mut self.arm {
            DeviceArm::Master(plant, state) => {
                let drive = |t| OperatorDrive { fhext: force.at(t), disturbance: disturbance.at(t) };
                *state = device_step(plant, state, t_s, h_s, command_n, drive);
            }
            DeviceArm::Slave(plant, state) => {
                *state = device_step(plant, state, t_s, h_s, command_n, |t| disturbance.at(t));
            }
        }
    }

    /// What the device measures at `t_s`: position, velocity, force from outside.
    pub fn measure(&self, t_s: f64) -> (f64, f64, f64) {
        let (Motion { x, v }, f) = match &self.arm {
            DeviceArm::Master(plant, s) => (plant.motion(s), plant.outside(s, self.operator(t_s))),
            DeviceArm::Slave(plant, s) => (plant.motion(s), plant.outside(s, self.disturbance.at(t_s))),
        };
        (x, v, f)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::Params;

    #[test]
    fn the_freshest_state_is_held_and_judged_against_the_timeout() {
        let setup = PlantSetup { state_timeout_ns: 10, ..PlantSetup::default() };
        let mut d = Device::default();
        assert_eq!(d.judge(0, &setup), (None, true));
        d.receive(PlantState::at(100, 1.0, 0.0, 0.0));
        d.receive(PlantState::at(90, 2.0, 0.0, 0.0));
        assert_eq!(d.freshest.unwrap().x, 1.0);
        assert_eq!(d.judge(110, &setup), (Some(10), false));
        assert_eq!(d.judge(111, &setup), (Some(11), true));
        // A state stamped after the step (the device's clock a little ahead) is age 0.
        assert_eq!(d.judge(95, &setup), (Some(0), false));
    }

    #[test]
    fn the_force_rate_is_measured_over_a_window_and_starts_over_after_a_gap() {
        let mut d = Device::default();
        let at = |t_ms: i64, force: f64| PlantState::at(t_ms * 1_000_000, 0.0, 0.0, force);
        // F = 2 t (N m, t in s): a rate of 2 once 5 ms of states have come, not before.
        for k in 0..5 {
            d.receive(at(k, 2e-3 * k as f64));
            assert_eq!(d.force_rate(), 0.0, "at {k} ms");
        }
        for k in 5..40 {
            d.receive(at(k, 2e-3 * k as f64));
            assert!((d.force_rate() - 2.0).abs() < 1e-9, "at {k} ms: {}", d.force_rate());
        }
        // An older state changes nothing; after a 50 ms gap the rate starts over.
        d.receive(at(10, 99.0));
        assert!((d.force_rate() - 2.0).abs() < 1e-9);
        d.receive(at(90, 0.0));
        assert_eq!(d.force_rate(), 0.0);
    }

    #[test]
    fn commands_are_saturated() {
        let setup = PlantSetup { command_limit_n: 2.0, ..PlantSetup::default() };
        assert_eq!(setup.saturate(3.0), 2.0);
        assert_eq!(setup.saturate(-3.0), -2.0);
        assert_eq!(setup.saturate(1.5), 1.5);
    }

    #[test]
    fn the_slave_device_decelerates_under_friction_alone() {
        // Ms vs' = -Fe, Fe = sigma1 vs + fn atan(vs/delta): from vs = 1 with no command the
        // velocity decays, and the measured force is the friction at that velocity.
        let models = Models::new(&Params::default());
        let mut d = SimulatedDevice::new(Role::Slave, &models, 0.0, 1.0, Signal::Zero, Signal::Zero);
        let (_, v0, f0) = d.measure(0.0);
        assert_eq!(f0, models.params.friction(1.0));
        for k in 0..10 {
            d.advance(k as f64 * 1e-3, 1e-3, 0.0);
        }
        let (x, v, f) = d.measure(0.01);
        assert!(v < v0 && v > 0.0 && x > 0.0 && x < 0.01, "x {x} v {v}");
        assert_eq!(f, models.params.friction(v));
    }

    #[test]
    fn the_master_device_is_pushed_by_the_operator() {
        // At rest at 0 with Fhext = 1: Mm vm' = Fh = Gh xm + 1 = 1 at the start.
        let models = Models::new(&Params::default());
        let one = Signal::Sine { amplitude: 0.0, omega_rad_s: 1.0, phase_rad: 0.0, offset: 1.0 };
        let mut d = SimulatedDevice::new(Role::Master, &models, 0.0, 0.0, one, Signal::Zero);
        assert_eq!(d.measure(0.0), (0.0, 0.0, 1.0));
        let h = 1e-4;
        d.advance(0.0, h, 0.0);
        let (_, v, _) = d.measure(h);
        let want = h / models.params.mm;
        assert!((v - want).abs() < 1e-3 * want, "v {v} want {want}");
    }
}
