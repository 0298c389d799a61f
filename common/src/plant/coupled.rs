//! How a side's joints are coupled: not at all (each joint its own arm, eq. 1), or as
//! the links of one two-link arm ([`super::arm::TwoLinkArm`]) under a computed-torque
//! inner loop that makes each joint's closed loop the joint's one-joint impedance
//! (docs/model.md, "Several joints").

use super::arm::{ComputedTorque, TwoLinkArm};
use super::Plant;
use nalgebra::Vector2;

/// A side's two-link arm as a scenario gives it: the arm, and how far the inner loop's
/// model of its masses and inertias is off (`0.2`: it believes them 20 % heavier).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ArmSetup {
    pub arm: TwoLinkArm,
    pub mass_error: f64,
}

/// How a side's joints are coupled.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Coupling {
    /// Each joint is its own one-joint arm: its acceleration is its plant's.
    Decoupled,
    /// The joints are the two links of `arm`, driven by `inner`: each joint's one-joint
    /// plant gives the acceleration its impedance asks for, and the inner loop's torques
    /// give the arm's.
    Arm { arm: TwoLinkArm, inner: ComputedTorque },
}

impl Coupling {
    pub fn new(arm: Option<&ArmSetup>) -> Self {
        match arm {
            None => Coupling::Decoupled,
            Some(a) => {
                Coupling::Arm { arm: a.arm, inner: ComputedTorque { model: a.arm.with_mass_error(a.mass_error) } }
            }
        }
    }

    /// Replaces the accelerations in each joint's derivative `dx` (at states `x`) by the
    /// arm's: the joints' one-joint plants asked for them, the inner loop computes the
    /// torques that would give them on its model of the arm, and the arm answers those
    /// torques with `outside(j)`, the torque on joint `j` from outside, added.
    #[inline(always)]
    pub fn couple<P: Plant>(&self, plants: &[P], x: &[P::State], dx: &mut [P::State], outside: impl Fn(usize) -> f64) {
        let Coupling::Arm { arm, inner } = self else { return };
        let m = [plants[0].motion(&x[0]), plants[1].motion(&x[1])];
        let q = Vector2::new(m[0].x, m[1].x);
        let qd = Vector2::new(m[0].v, m[1].v);
        let asked = Vector2::new(plants[0].acceleration(&dx[0]), plants[1].acceleration(&dx[1]));
        let out = Vector2::new(outside(0), outside(1));
        let tau = inner.torque(q, qd, asked, out);
        let qdd = arm.acceleration(q, qd, tau + out);
        plants[0].accelerate(&mut dx[0], qdd[0]);
        plants[1].accelerate(&mut dx[1], qdd[1]);
    }
}
