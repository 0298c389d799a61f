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
mod environment;

pub use coupled::{ArmSetup, Coupling};
pub use dynamics::{MasterPlant, Motion, OperatorDrive, Plant, SlavePlant};
pub use environment::Environment;

use crate::law::Integrable;
use crate::model::Models;
use crate::role::Role;
use crate::sample::PerJoint;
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
/// `teleop/<run>/<side>/plant/state`: every joint's [`JointMeasurement`], in joint order.
/// On the wire `stamp_ns` is when it was measured, Unix time (ns) on the clock of the
/// host the side runs on; the side turns it into run time before its node takes the
/// state in. A state whose joint count is not the side's is not this plant's: the side
/// drops it.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct PlantState {
    pub run_id: u64,
    pub seq: u64,
    pub stamp_ns: i64,
    pub joints: PerJoint<JointMeasurement>,
}

/// One joint of a [`PlantState`]: `x`, `v` the position (rad) and velocity (rad/s),
/// `force_n` the measured force from outside (the operator's `Fh` on the master, the
/// environment's `Fe` on the slave, N·m).
#[derive(Debug, Clone, Copy, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct JointMeasurement {
    pub x: f64,
    pub v: f64,
    pub force_n: f64,
}

impl PlantState {
    /// A state of one joint, of no run and no sequence number, as a node takes it in.
    pub fn at(stamp_ns: i64, x: f64, v: f64, force_n: f64) -> Self {
        Self::of(stamp_ns, [JointMeasurement { x, v, force_n }].into_iter().collect())
    }

    /// A state of `joints`, of no run and no sequence number, as a node takes it in.
    pub fn of(stamp_ns: i64, joints: PerJoint<JointMeasurement>) -> Self {
        Self { run_id: 0, seq: 0, stamp_ns, joints }
    }
}

/// The force's rate is measured over at least this much of the device's time (and at
/// most three times it): long enough that a sensor's noise is not amplified much (a
/// 1.5 ms prediction over a 5 ms baseline scales it by 0.4), short enough to follow an
/// operator.
pub const RATE_WINDOW_NS: i64 = 5_000_000;

/// What a node knows of its external device: the freshest state, whether it is in
/// time, and each joint's measured force's rate.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Device {
    pub freshest: Option<PlantState>,
    /// The base of the forces' rates (between one and two windows before the freshest
    /// state once there are enough states) and the state that becomes the next base.
    base: Option<PlantState>,
    next_base: Option<PlantState>,
}

impl Device {
    /// Only a fresher stamp replaces the held state.
    pub fn receive(&mut self, s: PlantState) {
        if self.freshest.as_ref().is_some_and(|f| s.stamp_ns <= f.stamp_ns) {
            return;
        }
        match &self.next_base {
            // After a gap of more than the window (a fault, a restart) the rate starts over.
            Some(n) if s.stamp_ns - n.stamp_ns > 2 * RATE_WINDOW_NS => {
                (self.base, self.next_base) = (Some(s.clone()), Some(s.clone()))
            }
            Some(n) if s.stamp_ns - n.stamp_ns >= RATE_WINDOW_NS => {
                self.base = self.next_base.take();
                self.next_base = Some(s.clone());
            }
            Some(_) => {}
            None => (self.base, self.next_base) = (Some(s.clone()), Some(s.clone())),
        }
        self.freshest = Some(s);
    }

    /// Joint `j`'s measured force's rate (per s) over the last one to three windows,
    /// zero until a window's worth of states has come.
    pub fn force_rate(&self, j: usize) -> f64 {
        match (&self.base, &self.freshest) {
            (Some(b), Some(f)) if f.stamp_ns - b.stamp_ns >= RATE_WINDOW_NS => {
                (f.joints[j].force_n - b.joints[j].force_n) / ((f.stamp_ns - b.stamp_ns) as f64 * 1e-9)
            }
            _ => 0.0,
        }
    }

    /// The age of the freshest state at `t_ns`, and whether the device is at fault
    /// (no state, or one older than the timeout).
    pub fn judge(&self, t_ns: i64, setup: &PlantSetup) -> (Option<i64>, bool) {
        let age = self.freshest.as_ref().map(|s| (t_ns - s.stamp_ns).max(0));
        (age, age.is_none_or(|a| a > setup.state_timeout_ns))
    }
}

/// An external plant as its node knows it: the plant's setup, its joint count and what
/// has come of its device. It stands beside the integrated [`Plant`]s: the node
/// integrates the plant's equations only where the device does not measure them.
#[derive(Debug, Clone, PartialEq)]
pub struct ExternalPlant {
    setup: PlantSetup,
    joints: usize,
    device: Device,
}

/// An external plant's device as a node reads it at a step's start.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Reading {
    /// The freshest state's age at the step (`None`: no state yet).
    pub age_ns: Option<i64>,
    /// No state, or one older than the timeout: the side is in safe mode.
    pub fault: bool,
    /// How far (s) the positions are carried forward by the velocities: the age, at
    /// most the state timeout.
    pub forward_s: f64,
}

impl ExternalPlant {
    /// The external plant of `setup` with `joints` joints, or `None` for a simulated one.
    pub fn new(setup: PlantSetup, joints: usize) -> Option<Self> {
        setup.external().then_some(Self { setup, joints, device: Device::default() })
    }

    /// Takes in a measured state (only a fresher stamp replaces the held one; a state
    /// of another joint count is not this plant's, and is ignored).
    pub fn receive(&mut self, state: PlantState) {
        if state.joints.len() == self.joints {
            self.device.receive(state);
        }
    }

    /// The device's freshest state's age and whether it is at fault at `t_ns`.
    pub fn read(&self, t_ns: i64) -> Reading {
        let (age_ns, fault) = self.device.judge(t_ns, &self.setup);
        // Carried forward no further than the timeout: a stale state is not guessed on.
        let forward_s = age_ns.unwrap_or(0).min(self.setup.state_timeout_ns) as f64 * 1e-9;
        Reading { age_ns, fault, forward_s }
    }

    /// Joint `j`'s measured position carried forward to the step read as `r`, and its
    /// measured velocity; `None` before the first state.
    pub fn motion(&self, r: &Reading, j: usize) -> Option<Motion> {
        let s = self.device.freshest.as_ref()?.joints[j];
        Some(Motion { x: s.x + s.v * r.forward_s, v: s.v })
    }

    /// Joint `j`'s measured force predicted by its rate over the reading's `forward_s`
    /// plus the plant's lead: what the device will measure while the step's command
    /// acts on it (zero without a state).
    pub fn force(&self, r: &Reading, j: usize) -> f64 {
        let ahead_s = r.forward_s + self.setup.lead_ns as f64 * 1e-9;
        self.device.freshest.as_ref().map_or(0.0, |s| s.joints[j].force_n + self.device.force_rate(j) * ahead_s)
    }

    /// `u` saturated to the command limit.
    pub fn saturate(&self, u: f64) -> f64 {
        self.setup.saturate(u)
    }
}

/// The plant of one side with its operator (master) or environment (slave), as a
/// reference device integrates it: the node's own [`Plant`] of every joint under RK4
/// with the commands held, coupled as the side's arm is (under the arm's own
/// computed-torque inner loop, as a robot's joint controller would run it), from the
/// scenario's initial state.
#[derive(Debug, Clone)]
pub struct SimulatedDevice {
    arm: DeviceArm,
    coupling: Coupling,
    force: PerJoint<Signal>,
    disturbance: PerJoint<Signal>,
}

/// A simulated device's plants and their states.
#[derive(Debug, Clone)]
enum DeviceArm {
    Master(PerJoint<MasterPlant>, PerJoint<<MasterPlant as Plant>::State>),
    Slave(PerJoint<SlavePlant>, PerJoint<<SlavePlant as Plant>::State>),
}

/// One RK4 step of `plants` from `state` at `t_s` over `h_s` with `command_n` held, the
/// forces from outside driven by `drive(j, t)`, coupled by `coupling`.
fn device_step<P: Plant>(
    plants: &[P],
    coupling: &Coupling,
    state: &PerJoint<P::State>,
    t_s: f64,
    h_s: f64,
    command_n: &[f64],
    drive: impl Fn(usize, f64) -> P::Drive,
) -> PerJoint<P::State>
where
    P::State: Clone,
{
    let rates = |t: f64, s: &PerJoint<P::State>| -> PerJoint<P::State> {
        let outside: PerJoint<f64> = (0..s.len()).map(|j| plants[j].outside(&s[j], drive(j, t))).collect();
        let mut dx: PerJoint<P::State> =
            (0..s.len()).map(|j| plants[j].rates(&s[j], command_n[j], outside[j], false)).collect();
        coupling.couple(plants, s, &mut dx, |j| outside[j]);
        dx
    };
    let half = 0.5 * h_s;
    let k1 = rates(t_s, state);
    let k2 = rates(t_s + half, &state.stage(&k1, half));
    let k3 = rates(t_s + half, &state.stage(&k2, half));
    let k4 = rates(t_s + h_s, &state.stage(&k3, h_s));
    state.update([&k1, &k2, &k3, &k4], h_s / 6.0)
}

/// One joint of a [`SimulatedDevice`] as the scenario gives it: its models, initial
/// state, the operator's `Fhext(t)` (ignored on the slave), the environment (ignored on
/// the master) and the additive disturbance.
#[derive(Debug, Clone)]
pub struct DeviceJoint<'a> {
    pub models: &'a Models,
    pub environment: Environment,
    pub x0: f64,
    pub v0: f64,
    pub force: Signal,
    pub disturbance: Signal,
}

impl SimulatedDevice {
    /// The plant of side `role` (the master's, or else the slave's) of `joints`, each at
    /// rest at its `(x0, v0)`, coupled as `arm` says (decoupled without one).
    pub fn new(role: Role, joints: &[DeviceJoint<'_>], arm: Option<&ArmSetup>) -> Self {
        let at = |j: &DeviceJoint<'_>| Motion { x: j.x0, v: j.v0 };
        let arm_state = match role {
            Role::Master => {
                let plants: PerJoint<MasterPlant> = joints.iter().map(|j| MasterPlant::new(j.models)).collect();
                let states = plants.iter().zip(joints).map(|(p, j)| p.start(at(j))).collect();
                DeviceArm::Master(plants, states)
            }
            _ => {
                let plants: PerJoint<SlavePlant> =
                    joints.iter().map(|j| SlavePlant::new(j.models, j.environment)).collect();
                let states = plants.iter().zip(joints).map(|(p, j)| p.start(at(j))).collect();
                DeviceArm::Slave(plants, states)
            }
        };
        Self {
            arm: arm_state,
            coupling: Coupling::new(arm),
            force: joints.iter().map(|j| j.force.clone()).collect(),
            disturbance: joints.iter().map(|j| j.disturbance.clone()).collect(),
        }
    }

    /// How many joints it has.
    pub fn joints(&self) -> usize {
        self.force.len()
    }

    fn operator(&self, j: usize, t: f64) -> OperatorDrive {
        OperatorDrive { fhext: self.force[j].at(t), disturbance: self.disturbance[j].at(t) }
    }

    /// Integrates from `t_s` over `h_s` with `command_n` (one per joint) held (one RK4
    /// step).
    pub fn advance(&mut self, t_s: f64, h_s: f64, command_n: &[f64]) {
        let (force, disturbance, coupling) = (&self.force, &self.disturbance, &self.coupling);
        match &mut self.arm {
            DeviceArm::Master(plants, state) => {
                let drive = |j: usize, t| OperatorDrive { fhext: force[j].at(t), disturbance: disturbance[j].at(t) };
                *state = device_step(plants, coupling, state, t_s, h_s, command_n, drive);
            }
            DeviceArm::Slave(plants, state) => {
                *state = device_step(plants, coupling, state, t_s, h_s, command_n, |j, t| disturbance[j].at(t));
            }
        }
    }

    /// What the device measures at `t_s`: every joint's position, velocity and force
    /// from outside.
    pub fn measure(&self, t_s: f64) -> PerJoint<JointMeasurement> {
        let m = |Motion { x, v }: Motion, force_n| JointMeasurement { x, v, force_n };
        match &self.arm {
            DeviceArm::Master(plants, s) => (0..s.len())
                .map(|j| m(plants[j].motion(&s[j]), plants[j].outside(&s[j], self.operator(j, t_s))))
                .collect(),
            DeviceArm::Slave(plants, s) => (0..s.len())
                .map(|j| m(plants[j].motion(&s[j]), plants[j].outside(&s[j], self.disturbance[j].at(t_s))))
                .collect(),
        }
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
        assert_eq!(d.freshest.as_ref().unwrap().joints[0].x, 1.0);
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
            assert_eq!(d.force_rate(0), 0.0, "at {k} ms");
        }
        for k in 5..40 {
            d.receive(at(k, 2e-3 * k as f64));
            assert!((d.force_rate(0) - 2.0).abs() < 1e-9, "at {k} ms: {}", d.force_rate(0));
        }
        // An older state changes nothing; after a 50 ms gap the rate starts over.
        d.receive(at(10, 99.0));
        assert!((d.force_rate(0) - 2.0).abs() < 1e-9);
        d.receive(at(90, 0.0));
        assert_eq!(d.force_rate(0), 0.0);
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
        let joint = DeviceJoint {
            models: &models,
            environment: Environment::paper(&models.params),
            x0: 0.0,
            v0: 1.0,
            force: Signal::Zero,
            disturbance: Signal::Zero,
        };
        let mut d = SimulatedDevice::new(Role::Slave, &[joint], None);
        let JointMeasurement { v: v0, force_n: f0, .. } = d.measure(0.0)[0];
        assert_eq!(f0, models.params.friction(1.0));
        for k in 0..10 {
            d.advance(k as f64 * 1e-3, 1e-3, &[0.0]);
        }
        let JointMeasurement { x, v, force_n: f } = d.measure(0.01)[0];
        assert!(v < v0 && v > 0.0 && x > 0.0 && x < 0.01, "x {x} v {v}");
        assert_eq!(f, models.params.friction(v));
    }

    /// Two decoupled joints are two one-joint devices, bit for bit; the two-link arm
    /// under an exact inner model moves each joint as its one-joint impedance does
    /// (within integration error), and under a 20 % mass error it does not.
    #[test]
    fn a_device_of_several_joints_is_its_joints_or_the_arm_under_its_inner_loop() {
        let models = Models::new(&Params::default());
        let push = |amplitude| Signal::Sine { amplitude, omega_rad_s: 2.0, phase_rad: 0.0, offset: 0.0 };
        let joint = |x0, amplitude| DeviceJoint {
            models: &models,
            environment: Environment::paper(&models.params),
            x0,
            v0: 0.0,
            force: push(amplitude),
            disturbance: Signal::Zero,
        };
        let run = |joints: &[DeviceJoint<'_>], arm: Option<&ArmSetup>| {
            let mut d = SimulatedDevice::new(Role::Master, joints, arm);
            let mut out = Vec::new();
            for k in 0..2000 {
                let t = k as f64 * 5e-4;
                let u: Vec<f64> = (0..joints.len()).map(|j| 0.3 * (t + j as f64).sin()).collect();
                d.advance(t, 5e-4, &u);
                out.push(d.measure(t + 5e-4));
            }
            out
        };
        let both = run(&[joint(0.1, 1.0), joint(0.3, 2.0)], None);
        let (first, second) = (run(&[joint(0.1, 1.0)], None), run(&[joint(0.3, 2.0)], None));
        for k in 0..both.len() {
            // The one-joint runs' commands are joint 0's: compare the first joint alone.
            assert_eq!(both[k][0], first[k][0], "step {k}");
        }
        assert_ne!(both.last().unwrap()[1], second.last().unwrap()[0], "joint 2 had joint 2's command");
        let exact = ArmSetup { arm: arm::TwoLinkArm::example(), mass_error: 0.0 };
        let arm = run(&[joint(0.1, 1.0), joint(0.3, 2.0)], Some(&exact));
        let worst =
            (0..arm.len()).flat_map(|k| (0..2).map(move |j| (k, j))).map(|(k, j)| (arm[k][j].x - both[k][j].x).abs());
        let worst = worst.fold(0.0, f64::max);
        assert!(worst < 1e-9, "the arm under an exact inner loop is off by {worst:e} rad");
        let heavy = ArmSetup { arm: arm::TwoLinkArm::example(), mass_error: 0.2 };
        let off = run(&[joint(0.1, 1.0), joint(0.3, 2.0)], Some(&heavy));
        let gap = (off.last().unwrap()[0].x - both.last().unwrap()[0].x).abs();
        // (Open loop, without the law's impedance, the miscompensated gravity drives it off.)
        assert!(gap > 1e-3, "a 20 % mass error: {gap}");
    }

    #[test]
    fn the_master_device_is_pushed_by_the_operator() {
        // At rest at 0 with Fhext = 1: Mm vm' = Fh = Gh xm + 1 = 1 at the start.
        let models = Models::new(&Params::default());
        let one = Signal::Sine { amplitude: 0.0, omega_rad_s: 1.0, phase_rad: 0.0, offset: 1.0 };
        let joint = DeviceJoint {
            models: &models,
            environment: Environment::paper(&models.params),
            x0: 0.0,
            v0: 0.0,
            force: one,
            disturbance: Signal::Zero,
        };
        let mut d = SimulatedDevice::new(Role::Master, &[joint], None);
        assert_eq!(d.measure(0.0)[0], JointMeasurement { x: 0.0, v: 0.0, force_n: 1.0 });
        let h = 1e-4;
        d.advance(0.0, h, &[0.0]);
        let v = d.measure(h)[0].v;
        let want = h / models.params.mm;
        assert!((v - want).abs() < 1e-3 * want, "v {v} want {want}");
    }
}
