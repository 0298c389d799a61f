//! The standard two-link planar arm (Spong, Hutchinson and Vidyasagar, *Robot Modeling
//! and Control*) and the computed-torque loop that linearises it. [`TwoLinkArm`] holds
//! the link parameters and gives the terms of `M(q) q'' + C(q, q') q' + g(q) = tau`, each
//! in closed form, and the forward dynamics; [`ComputedTorque`] is the inner loop that,
//! from its own model of the arm, makes each joint follow a desired acceleration. Both
//! are pure and allocation-free.

use nalgebra::{Matrix2, Vector2};

/// Link parameters of a two-link planar arm (SI units): masses m1, m2 (kg), lengths l1,
/// l2 (m), centre-of-mass distances lc1, lc2 from each link's proximal joint (m),
/// inertias i1, i2 about each link's centre of mass (kg m^2), and gravity g (m/s^2)
/// acting in the arm's plane along -y (0: the arm moves in a horizontal plane). q1 is
/// measured from the +x axis, q2 relative to link 1.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TwoLinkArm {
    pub m1: f64,
    pub m2: f64,
    pub l1: f64,
    pub l2: f64,
    pub lc1: f64,
    pub lc2: f64,
    pub i1: f64,
    pub i2: f64,
    pub gravity: f64,
}

impl TwoLinkArm {
    /// A plausible arm: uniform rods of 2 kg, 0.45 m and 1.2 kg, 0.3 m, under 9.81 m/s^2.
    pub fn example() -> Self {
        let (m1, m2, l1, l2) = (2.0, 1.2, 0.45, 0.3);
        let (i1, i2) = (m1 * l1 * l1 / 12.0, m2 * l2 * l2 / 12.0);
        Self { m1, m2, l1, l2, lc1: l1 / 2.0, lc2: l2 / 2.0, i1, i2, gravity: 9.81 }
    }

    /// M(q), closed form (Spong): M11 = m1 lc1^2 + m2 (l1^2 + lc2^2 + 2 l1 lc2 cos q2) +
    /// i1 + i2; M12 = M21 = m2 (lc2^2 + l1 lc2 cos q2) + i2; M22 = m2 lc2^2 + i2.
    /// Symmetric by construction.
    pub fn mass(&self, q: Vector2<f64>) -> Matrix2<f64> {
        let Self { m1, m2, l1, lc1, lc2, i1, i2, .. } = *self;
        let c2 = q[1].cos();
        let m11 = m1 * lc1 * lc1 + m2 * (l1 * l1 + lc2 * lc2 + 2.0 * l1 * lc2 * c2) + i1 + i2;
        let m12 = m2 * (lc2 * lc2 + l1 * lc2 * c2) + i2;
        let m22 = m2 * lc2 * lc2 + i2;
        Matrix2::new(m11, m12, m12, m22)
    }

    /// C(q, q') with h = -m2 l1 lc2 sin q2: [[h q2', h (q1' + q2')], [-h q1', 0]] (the
    /// Christoffel choice, so that M' - 2C is skew-symmetric).
    pub fn coriolis(&self, q: Vector2<f64>, qd: Vector2<f64>) -> Matrix2<f64> {
        let h = -self.m2 * self.l1 * self.lc2 * q[1].sin();
        Matrix2::new(h * qd[1], h * (qd[0] + qd[1]), -h * qd[0], 0.0)
    }

    /// g(q): g1 = (m1 lc1 + m2 l1) g cos q1 + m2 lc2 g cos(q1 + q2), g2 = m2 lc2 g
    /// cos(q1 + q2), the gradient of the potential m1 g lc1 sin q1 + m2 g (l1 sin q1 +
    /// lc2 sin(q1 + q2)).
    pub fn gravity_torque(&self, q: Vector2<f64>) -> Vector2<f64> {
        let g2 = self.m2 * self.lc2 * self.gravity * (q[0] + q[1]).cos();
        let g1 = (self.m1 * self.lc1 + self.m2 * self.l1) * self.gravity * q[0].cos() + g2;
        Vector2::new(g1, g2)
    }

    /// dM/dt along q' (closed form): with h = -m2 l1 lc2 sin q2,
    /// [[2 h q2', h q2'], [h q2', 0]].
    pub fn mass_rate(&self, q: Vector2<f64>, qd: Vector2<f64>) -> Matrix2<f64> {
        let h = -self.m2 * self.l1 * self.lc2 * q[1].sin();
        let r = h * qd[1];
        Matrix2::new(2.0 * r, r, r, 0.0)
    }

    /// The joint accelerations under joint torques `tau`: M^-1 (tau - C q' - g), by the
    /// explicit 2x2 inverse. The determinant is taken in the form
    /// (m1 lc1^2 + i1)(m2 lc2^2 + i2) + m2 l1^2 (i2 + m2 lc2^2 sin^2 q2), equal to
    /// M11 M22 - M12^2 and positive without cancellation for positive parameters. Never
    /// allocates or panics.
    pub fn acceleration(&self, q: Vector2<f64>, qd: Vector2<f64>, tau: Vector2<f64>) -> Vector2<f64> {
        let m = self.mass(q);
        let rhs = tau - self.coriolis(q, qd) * qd - self.gravity_torque(q);
        let s2 = q[1].sin();
        let m22 = self.m2 * self.lc2 * self.lc2 + self.i2;
        let det = (self.m1 * self.lc1 * self.lc1 + self.i1) * m22
            + self.m2 * self.l1 * self.l1 * (self.i2 + self.m2 * self.lc2 * self.lc2 * s2 * s2);
        Vector2::new(m[(1, 1)] * rhs[0] - m[(0, 1)] * rhs[1], m[(0, 0)] * rhs[1] - m[(1, 0)] * rhs[0]) / det
    }

    /// The arm a controller believes in when its masses and inertias are off by
    /// `mass_error` (0.2: 20 % heavier; -0.2 lighter): m1, m2, i1, i2 each times
    /// (1 + mass_error), geometry and gravity unchanged.
    pub fn with_mass_error(&self, mass_error: f64) -> Self {
        let k = 1.0 + mass_error;
        Self { m1: self.m1 * k, m2: self.m2 * k, i1: self.i1 * k, i2: self.i2 * k, ..*self }
    }

    /// Checks the parameters, returning the name of the first bad field and why:
    /// masses, lengths, inertias positive and finite; lc1 in (0, l1], lc2 in (0, l2];
    /// gravity finite and >= 0. Fields are checked in declaration order.
    pub fn check(&self) -> Result<(), (&'static str, String)> {
        let positive = |name: &'static str, v: f64| {
            if v.is_finite() && v > 0.0 {
                Ok(())
            } else {
                Err((name, format!("must be positive and finite, got {v}")))
            }
        };
        let within = |name: &'static str, v: f64, link: &str, l: f64| {
            if v > 0.0 && v <= l {
                Ok(())
            } else {
                Err((name, format!("must be in (0, {link}] = (0, {l}], got {v}")))
            }
        };
        positive("m1", self.m1)?;
        positive("m2", self.m2)?;
        positive("l1", self.l1)?;
        positive("l2", self.l2)?;
        within("lc1", self.lc1, "l1", self.l1)?;
        within("lc2", self.lc2, "l2", self.l2)?;
        positive("i1", self.i1)?;
        positive("i2", self.i2)?;
        if !(self.gravity.is_finite() && self.gravity >= 0.0) {
            return Err(("gravity", format!("must be finite and not negative, got {}", self.gravity)));
        }
        Ok(())
    }
}

/// The inner computed-torque loop: given its own model of the arm (which may differ
/// from the plant's by a mass error), the torques that make each joint follow the
/// desired acceleration `a`, with `outside` the joint torques measured from outside
/// (the operator's or the environment's, as they act on the arm:
/// M q'' + C q' + g = tau + outside):
/// tau = Mhat(q) a + Chat(q, q') q' + ghat(q) - outside.
/// With an exact model the closed loop is q'' = a exactly (up to rounding).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ComputedTorque {
    pub model: TwoLinkArm,
}

impl ComputedTorque {
    /// The joint torques that, on the model arm, give q'' = `a` at (`q`, `qd`) with
    /// `outside` acting on it.
    pub fn torque(&self, q: Vector2<f64>, qd: Vector2<f64>, a: Vector2<f64>, outside: Vector2<f64>) -> Vector2<f64> {
        let m = &self.model;
        m.mass(q) * a + m.coriolis(q, qd) * qd + m.gravity_torque(q) - outside
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;
    use std::f64::consts::PI;

    /// Arms with positive parameters in plausible ranges, lc a fraction of its link.
    fn arm() -> impl Strategy<Value = TwoLinkArm> {
        let link = || (0.1f64..10.0, 0.1f64..1.0, 0.01f64..=1.0, 0.001f64..1.0);
        (link(), link(), 0.0f64..20.0).prop_map(|((m1, l1, f1, i1), (m2, l2, f2, i2), gravity)| TwoLinkArm {
            m1,
            m2,
            l1,
            l2,
            lc1: f1 * l1,
            lc2: f2 * l2,
            i1,
            i2,
            gravity,
        })
    }

    fn angles() -> impl Strategy<Value = Vector2<f64>> {
        (-PI..=PI, -PI..=PI).prop_map(|(a, b)| Vector2::new(a, b))
    }

    fn rates(bound: f64) -> impl Strategy<Value = Vector2<f64>> {
        (-bound..bound, -bound..bound).prop_map(|(a, b)| Vector2::new(a, b))
    }

    fn max_abs(m: &Matrix2<f64>) -> f64 {
        m.iter().fold(0.0, |acc, x| acc.max(x.abs()))
    }

    /// Total energy: 0.5 q'^T M q' plus the potential m1 g lc1 sin q1 + m2 g (l1 sin q1
    /// + lc2 sin(q1 + q2)).
    fn energy(arm: &TwoLinkArm, q: Vector2<f64>, qd: Vector2<f64>) -> f64 {
        let kinetic = 0.5 * qd.dot(&(arm.mass(q) * qd));
        let g = arm.gravity;
        kinetic + arm.m1 * g * arm.lc1 * q[0].sin() + arm.m2 * g * (arm.l1 * q[0].sin() + arm.lc2 * (q[0] + q[1]).sin())
    }

    #[test]
    fn the_example_arm_is_valid_and_its_mass_matrix_at_zero_is_the_hand_computed_one() {
        // i1 = 2 0.45^2 / 12 = 0.03375, i2 = 1.2 0.3^2 / 12 = 0.009; at q2 = 0:
        // M11 = 2 0.225^2 + 1.2 (0.45 + 0.15)^2 + 0.03375 + 0.009 = 0.576,
        // M12 = 1.2 (0.0225 + 0.0675) + 0.009 = 0.117, M22 = 1.2 0.0225 + 0.009 = 0.036.
        let arm = TwoLinkArm::example();
        assert_eq!(arm.check(), Ok(()));
        let m = arm.mass(Vector2::zeros());
        let want = Matrix2::new(0.576, 0.117, 0.117, 0.036);
        assert!(max_abs(&(m - want)) < 1e-12, "{m}");
        // g1 = (2 0.225 + 1.2 0.45 + 1.2 0.15) 9.81 = 1.17 9.81, g2 = 0.18 9.81.
        let g = arm.gravity_torque(Vector2::zeros());
        assert!((g - Vector2::new(1.17 * 9.81, 0.18 * 9.81)).norm() < 1e-12, "{g}");
    }

    #[test]
    fn gravity_off_gives_zero_gravity_torque() {
        let arm = TwoLinkArm { gravity: 0.0, ..TwoLinkArm::example() };
        for q in [Vector2::zeros(), Vector2::new(0.3, -1.2), Vector2::new(-2.0, 3.0)] {
            assert_eq!(arm.gravity_torque(q), Vector2::zeros());
        }
    }

    #[test]
    fn a_mass_error_changes_the_acceleration_by_a_bounded_amount() {
        // The model's M, C and g are each (1 + e) times the plant's, so the closed loop is
        // M q'' = (1 + e) M a + e (C q' + g): q'' - a = e (a - q''_free), with q''_free the
        // free arm's acceleration, whatever the outside torque.
        let arm = TwoLinkArm::example();
        let control = ComputedTorque { model: arm.with_mass_error(0.2) };
        let (q, qd, a) = (Vector2::new(0.3, 0.5), Vector2::new(1.0, -2.0), Vector2::new(2.0, -1.0));
        let free = arm.acceleration(q, qd, Vector2::zeros());
        for outside in [Vector2::zeros(), Vector2::new(5.0, -3.0)] {
            let got = arm.acceleration(q, qd, control.torque(q, qd, a, outside) + outside);
            let error = got - a;
            assert!(error.norm() > 0.1 * a.norm(), "{error}");
            assert!(error.norm() <= 0.2 * (a.norm() + free.norm()) + 1e-9, "{error}");
            assert!((error - 0.2 * (a - free)).norm() < 1e-9, "{error}");
        }
    }

    #[test]
    fn check_names_the_first_bad_field() {
        let ok = TwoLinkArm::example();
        assert_eq!(TwoLinkArm { m1: 0.0, ..ok }.check().unwrap_err().0, "m1");
        assert_eq!(TwoLinkArm { lc2: ok.l2 * 1.01, ..ok }.check().unwrap_err().0, "lc2");
        assert_eq!(TwoLinkArm { gravity: f64::NAN, ..ok }.check().unwrap_err().0, "gravity");
        assert_eq!(TwoLinkArm { gravity: -1.0, ..ok }.check().unwrap_err().0, "gravity");
        assert_eq!(TwoLinkArm { i2: f64::INFINITY, ..ok }.check().unwrap_err().0, "i2");
        assert_eq!(TwoLinkArm { lc1: ok.l1, lc2: ok.l2, gravity: 0.0, ..ok }.check(), Ok(()));
        let (field, why) = TwoLinkArm { m1: 0.0, l1: -1.0, ..ok }.check().unwrap_err();
        assert_eq!((field, why.as_str()), ("m1", "must be positive and finite, got 0"));
    }

    #[test]
    fn the_free_arm_conserves_energy_under_rk4() {
        // 2 s at 1e-4 s: RK4's energy drift is far below the bound at this step.
        let arm = TwoLinkArm::example();
        let f = |x: (Vector2<f64>, Vector2<f64>)| (x.1, arm.acceleration(x.0, x.1, Vector2::zeros()));
        let stage =
            |x: (Vector2<f64>, Vector2<f64>), k: (Vector2<f64>, Vector2<f64>), h: f64| (x.0 + k.0 * h, x.1 + k.1 * h);
        let h = 1e-4;
        let mut x = (Vector2::new(0.3, 0.5), Vector2::zeros());
        let e0 = energy(&arm, x.0, x.1);
        let mut swing: f64 = 0.0;
        for _ in 0..20_000 {
            let k1 = f(x);
            let k2 = f(stage(x, k1, h / 2.0));
            let k3 = f(stage(x, k2, h / 2.0));
            let k4 = f(stage(x, k3, h));
            x = (
                x.0 + (k1.0 + 2.0 * k2.0 + 2.0 * k3.0 + k4.0) * (h / 6.0),
                x.1 + (k1.1 + 2.0 * k2.1 + 2.0 * k3.1 + k4.1) * (h / 6.0),
            );
            let e = energy(&arm, x.0, x.1);
            assert!((e - e0).abs() <= 1e-6 * e0.abs(), "energy {e} from {e0}");
            swing = swing.max(0.5 * x.1.dot(&(arm.mass(x.0) * x.1)));
        }
        // The arm did swing: the conservation is not that of an arm at rest.
        assert!(swing > 0.1 * e0, "largest kinetic energy {swing} of {e0}");
    }

    proptest! {
        /// M is symmetric positive definite everywhere: M12 = M21 exactly, M11 > 0 and
        /// det M > 0 (the determinant taken from the entries).
        #[test]
        fn the_mass_matrix_is_symmetric_positive_definite(arm in arm(), q in angles()) {
            let m = arm.mass(q);
            prop_assert_eq!(m[(0, 1)], m[(1, 0)]);
            prop_assert!(m[(0, 0)] > 0.0, "{}", m);
            prop_assert!(m[(0, 0)] * m[(1, 1)] - m[(0, 1)] * m[(1, 0)] > 0.0, "{}", m);
        }

        /// M' - 2C is skew-symmetric, and `mass_rate` is M's derivative along q' (a central
        /// difference).
        #[test]
        fn mass_rate_minus_twice_coriolis_is_skew_symmetric(arm in arm(), q in angles(), qd in rates(5.0)) {
            let (mdot, c) = (arm.mass_rate(q, qd), arm.coriolis(q, qd));
            let n = mdot - 2.0 * c;
            let scale = 1.0 + max_abs(&mdot).max(max_abs(&c));
            prop_assert!(max_abs(&(n + n.transpose())) <= 1e-9 * scale, "{}", n);
            let eps = 1e-6;
            let fd = (arm.mass(q + qd * eps) - arm.mass(q - qd * eps)) / (2.0 * eps);
            let scale = 1.0 + max_abs(&arm.mass(q)) * qd.amax();
            prop_assert!(max_abs(&(fd - mdot)) <= 1e-6 * scale, "{} vs {}", fd, mdot);
        }

        /// With an exact model the plant, given tau + outside, accelerates by `a`.
        #[test]
        fn computed_torque_with_an_exact_model_gives_the_desired_acceleration(
            arm in arm(), q in angles(), qd in rates(5.0), a in rates(20.0), outside in rates(50.0),
        ) {
            let tau = ComputedTorque { model: arm }.torque(q, qd, a, outside);
            let got = arm.acceleration(q, qd, tau + outside);
            prop_assert!((got - a).amax() <= 1e-9 * (1.0 + a.amax()), "{} vs {}", got, a);
        }
    }
}
