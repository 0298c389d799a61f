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

use crate::model::{Models, OperatorFilter};
use crate::signal::Signal;
use nalgebra::Vector4;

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

/// A device's measured state, stamped in run time (ns): position, velocity, and the
/// measured force from outside (the operator's `Fh` on the master, the environment's
/// `Fe` on the slave).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PlantState {
    pub stamp_ns: i64,
    pub x: f64,
    pub v: f64,
    pub force: f64,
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
                (f.force - b.force) / ((f.stamp_ns - b.stamp_ns) as f64 * 1e-9)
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

/// The plant of one side with its operator (master) or environment (slave), as a
/// reference device integrates it: RK4 with the command held, from the scenario's
/// initial state. State `[x, v, w1, w2]` (`w` the operator filter, zero on the slave).
#[derive(Debug, Clone)]
pub struct SimulatedDevice {
    master: bool,
    models: Models,
    filter: OperatorFilter,
    force: Signal,
    disturbance: Signal,
    state: Vector4<f64>,
}

impl SimulatedDevice {
    /// The plant of the master (`master`) or the slave, at rest at `(x0, v0)`; `force` is
    /// the operator's `Fhext(t)` (ignored on the slave), `disturbance` the additive one.
    pub fn new(master: bool, models: &Models, x0: f64, v0: f64, force: Signal, disturbance: Signal) -> Self {
        Self {
            master,
            filter: OperatorFilter::new(&models.params),
            models: models.clone(),
            force,
            disturbance,
            state: Vector4::new(x0, v0, 0.0, 0.0),
        }
    }

    /// The force from outside at `(t, state)`: `Fh` on the master, `Fe` on the slave.
    fn outside(&self, t: f64, s: &Vector4<f64>) -> f64 {
        if self.master {
            self.filter.output([s[2], s[3]], s[0]) + self.force.at(t) + self.disturbance.at(t)
        } else {
            self.models.params.friction(s[1]) + self.disturbance.at(t)
        }
    }

    fn rates(&self, t: f64, s: &Vector4<f64>, command_n: f64) -> Vector4<f64> {
        let p = &self.models.params;
        let f = self.outside(t, s);
        if self.master {
            let dw = self.filter.derivative([s[2], s[3]], s[0]);
            Vector4::new(s[1], (command_n + f) / p.mm, dw[0], dw[1])
        } else {
            Vector4::new(s[1], (command_n - f) / p.ms, 0.0, 0.0)
        }
    }

    /// Integrates from `t_s` over `h_s` with `command_n` held (one RK4 step).
    pub fn advance(&mut self, t_s: f64, h_s: f64, command_n: f64) {
        let s = self.state;
        let k1 = self.rates(t_s, &s, command_n);
        let k2 = self.rates(t_s + h_s / 2.0, &(s + k1 * (h_s / 2.0)), command_n);
        let k3 = self.rates(t_s + h_s / 2.0, &(s + k2 * (h_s / 2.0)), command_n);
        let k4 = self.rates(t_s + h_s, &(s + k3 * h_s), command_n);
        self.state = s + (k1 + (k2 + k3) * 2.0 + k4) * (h_s / 6.0);
    }

    /// What the device measures at `t_s`: position, velocity, force from outside.
    pub fn measure(&self, t_s: f64) -> (f64, f64, f64) {
        (self.state[0], self.state[1], self.outside(t_s, &self.state))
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
        d.receive(PlantState { stamp_ns: 100, x: 1.0, v: 0.0, force: 0.0 });
        d.receive(PlantState { stamp_ns: 90, x: 2.0, v: 0.0, force: 0.0 });
        assert_eq!(d.freshest.unwrap().x, 1.0);
        assert_eq!(d.judge(110, &setup), (Some(10), false));
        assert_eq!(d.judge(111, &setup), (Some(11), true));
        // A state stamped after the step (the device's clock a little ahead) is age 0.
        assert_eq!(d.judge(95, &setup), (Some(0), false));
    }

    #[test]
    fn the_force_rate_is_measured_over_a_window_and_starts_over_after_a_gap() {
        let mut d = Device::default();
        let at = |t_ms: i64, force: f64| PlantState { stamp_ns: t_ms * 1_000_000, x: 0.0, v: 0.0, force };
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
        let mut d = SimulatedDevice::new(false, &models, 0.0, 1.0, Signal::Zero, Signal::Zero);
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
        let mut d = SimulatedDevice::new(true, &models, 0.0, 0.0, one, Signal::Zero);
        assert_eq!(d.measure(0.0), (0.0, 0.0, 1.0));
        let h = 1e-4;
        d.advance(0.0, h, 0.0);
        let (_, v, _) = d.measure(h);
        let want = h / models.params.mm;
        assert!((v - want).abs() < 1e-3 * want, "v {v} want {want}");
    }
}
