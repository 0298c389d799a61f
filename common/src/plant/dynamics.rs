//! The plant seam: what a node integrates for its side. A [`Plant`] owns its equations of
//! motion and the force on it from outside; the node supplies the control force and,
//! for a measured device, the force the device measured. [`MasterPlant`] is the master
//! arm with the operator (eqs. 1 and 2), [`SlavePlant`] the slave arm with its
//! [`Environment`] (eq. 1 and the environment's force, eq. 3 by default).

use super::Environment;
use crate::law::StateVector;
use crate::model::{Models, OperatorFilter};
use nalgebra::SVector;
use std::fmt::Debug;

/// A side's position and velocity.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Motion {
    pub x: f64,
    pub v: f64,
}

/// A side's plant as its node integrates it with RK4. The state holds the position and
/// velocity and whatever else the force from outside integrates (the operator filter).
pub trait Plant: Clone + Debug + Send + 'static {
    /// The integrated state.
    type State: StateVector;
    /// What the force from outside takes at a stage besides the state.
    type Drive: Copy;

    /// The state at `motion`, anything else at zero.
    fn start(&self, motion: Motion) -> Self::State;
    /// The position and velocity of `state`.
    fn motion(&self, state: &Self::State) -> Motion;
    /// `state` with its position and velocity replaced (by a measured device's).
    fn place(&self, state: &mut Self::State, motion: Motion);
    /// The force on the plant from outside at `state`, driven by `drive`.
    fn outside(&self, state: &Self::State, drive: Self::Drive) -> f64;
    /// The state's derivative under the control force `u` with the force from outside
    /// `f`. With `measured`, position and velocity are a device's measurement and are
    /// not integrated (their derivatives are zero).
    fn rates(&self, state: &Self::State, u: f64, f: f64, measured: bool) -> Self::State;
    /// The acceleration in a derivative of the state ([`Plant::rates`]'s).
    fn acceleration(&self, rates: &Self::State) -> f64;
    /// `rates` with its acceleration replaced (by a coupled arm's, [`super::Coupling`]).
    fn accelerate(&self, rates: &mut Self::State, acceleration: f64);
}

/// What drives the operator's force at a stage: the external force `Fhext` and the
/// additive disturbance unknown to the predictors.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OperatorDrive {
    pub fhext: f64,
    pub disturbance: f64,
}

/// The master arm `Mm xm'' = um + Fh` (eq. 1) held by the operator, whose force
/// `Fh = Gh xm + Fhext` (eq. 2) comes from the operator filter's state.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MasterPlant {
    mm: f64,
    operator: OperatorFilter,
}

const XM: usize = 0;
const VM: usize = 1;
const W1: usize = 2;
const W2: usize = 3;

impl MasterPlant {
    pub fn new(models: &Models) -> Self {
        Self { mm: models.params.mm, operator: models.operator }
    }

    /// The part of the operator's force the operator's model accounts for (`Gh xm`).
    #[inline(always)]
    pub fn modelled(&self, state: &SVector<f64, 4>) -> f64 {
        self.operator.output([state[W1], state[W2]], state[XM])
    }
}

impl Plant for MasterPlant {
    /// `[xm, vm, w1, w2]`, `w` the operator filter.
    type State = SVector<f64, 4>;
    type Drive = OperatorDrive;

    fn start(&self, m: Motion) -> Self::State {
        SVector::<f64, 4>::new(m.x, m.v, 0.0, 0.0)
    }

    #[inline(always)]
    fn motion(&self, s: &Self::State) -> Motion {
        Motion { x: s[XM], v: s[VM] }
    }

    fn place(&self, s: &mut Self::State, m: Motion) {
        s[XM] = m.x;
        s[VM] = m.v;
    }

    #[inline(always)]
    fn outside(&self, s: &Self::State, d: OperatorDrive) -> f64 {
        self.modelled(s) + d.fhext + d.disturbance
    }

    #[inline(always)]
    fn rates(&self, s: &Self::State, u: f64, f: f64, measured: bool) -> Self::State {
        let dw = self.operator.derivative([s[W1], s[W2]], s[XM]);
        let mut dx = Self::State::zeros();
        if !measured {
            dx[XM] = s[VM];
            dx[VM] = (u + f) / self.mm;
        }
        dx[W1] = dw[0];
        dx[W2] = dw[1];
        dx
    }

    fn acceleration(&self, d: &Self::State) -> f64 {
        d[VM]
    }

    fn accelerate(&self, d: &mut Self::State, a: f64) {
        d[VM] = a;
    }
}

/// The slave arm `Ms xs'' = us - Fe` (eq. 1) in contact with its environment, whose
/// force is the [`Environment`]'s plus an additive disturbance (the drive).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SlavePlant {
    ms: f64,
    environment: Environment,
}

impl SlavePlant {
    pub fn new(models: &Models, environment: Environment) -> Self {
        Self { ms: models.params.ms, environment }
    }
}

impl Plant for SlavePlant {
    /// `[xs, vs]`.
    type State = SVector<f64, 2>;
    /// The environment's disturbance.
    type Drive = f64;

    fn start(&self, m: Motion) -> Self::State {
        SVector::<f64, 2>::new(m.x, m.v)
    }

    #[inline(always)]
    fn motion(&self, s: &Self::State) -> Motion {
        Motion { x: s[0], v: s[1] }
    }

    fn place(&self, s: &mut Self::State, m: Motion) {
        *s = self.start(m);
    }

    #[inline(always)]
    fn outside(&self, s: &Self::State, disturbance: f64) -> f64 {
        self.environment.force(s[0], s[1]) + disturbance
    }

    #[inline(always)]
    fn rates(&self, s: &Self::State, u: f64, f: f64, measured: bool) -> Self::State {
        if measured {
            Self::State::zeros()
        } else {
            Self::State::new(s[1], (u - f) / self.ms)
        }
    }

    fn acceleration(&self, d: &Self::State) -> f64 {
        d[1]
    }

    fn accelerate(&self, d: &mut Self::State, a: f64) {
        d[1] = a;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::Params;

    #[test]
    fn the_master_arm_is_pushed_by_the_operator_and_its_filter_runs_when_measured() {
        let models = Models::new(&Params::default());
        let plant = MasterPlant::new(&models);
        let s = plant.start(Motion { x: 0.5, v: 1.0 });
        // Mm vm' = u + Fh; the filter integrates xm: w2' = xm at rest.
        let dx = plant.rates(&s, 2.0, 1.0, false);
        assert_eq!((dx[0], dx[1], dx[2], dx[3]), (1.0, 3.0 / models.params.mm, 0.0, 0.5));
        let measured = plant.rates(&s, 2.0, 1.0, true);
        assert_eq!((measured[0], measured[1], measured[3]), (0.0, 0.0, 0.5));
        let drive = OperatorDrive { fhext: 0.25, disturbance: 0.5 };
        assert_eq!(plant.outside(&s, drive), models.operator.d * 0.5 + 0.25 + 0.5);
    }

    #[test]
    fn the_slave_arm_meets_the_environment_s_friction() {
        let models = Models::new(&Params::default());
        let plant = SlavePlant::new(&models, Environment::paper(&models.params));
        let s = plant.start(Motion { x: 0.0, v: 2.0 });
        assert_eq!(plant.outside(&s, 0.5), models.params.friction(2.0) + 0.5);
        let wall = SlavePlant::new(&models, Environment::Wall { position: -0.5, k: 100.0, b: 1.0 });
        assert_eq!(wall.outside(&s, 0.5), 100.0 * 0.5 + 2.0 + 0.5);
        let dx = plant.rates(&s, 3.0, 1.0, false);
        assert_eq!((dx[0], dx[1]), (2.0, 2.0 / models.params.ms));
        assert_eq!(plant.rates(&s, 3.0, 1.0, true), SVector::<f64, 2>::zeros());
    }
}
