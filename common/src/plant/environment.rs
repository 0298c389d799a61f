//! What the slave touches: the environment force `Fe(xs, vs)` of `Ms xs'' = us - Fe`
//! (docs/model.md, "Environments"). The predictors' models always keep the paper's tyre
//! friction of eq. (3); an environment of another kind is the mismatch under test.

/// A joint's environment, a function of the slave's position and velocity only. Every
/// contact environment (`Wall`, `HuntCrossley`) has its surface at `position` and is
/// entered from below: the slave is in contact while `xs > position`, the penetration
/// `d = xs - position`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Environment {
    /// The paper's tyre friction, eq. (3): `Fe = sigma1 vs + fn atan(vs / delta)`.
    Friction { sigma1: f64, delta: f64, f_n: f64 },
    /// Nothing: free motion, `Fe = 0`.
    Free,
    /// A bilateral spring and damper about `position`: `Fe = k (xs - position) + b vs`.
    Spring { position: f64, k: f64, b: f64 },
    /// A unilateral stiff wall (Kelvin-Voigt): `Fe = max(0, k d + b vs)` while `d > 0`,
    /// else 0. It never pulls: on a fast release the damping cannot make the force
    /// negative.
    Wall { position: f64, k: f64, b: f64 },
    /// Soft tissue (Hunt and Crossley): `Fe = max(0, k d^n + lambda d^n vs)` while
    /// `d > 0`, else 0: zero at the surface and continuous through it.
    HuntCrossley { position: f64, k: f64, lambda: f64, n: f64 },
}

impl Environment {
    /// The paper's tyre friction with the model's own parameters.
    pub fn paper(p: &crate::model::Params) -> Self {
        Environment::Friction { sigma1: p.sigma1, delta: p.delta, f_n: p.f_n }
    }

    /// The kinds as written in `[environment] kind`.
    pub const KINDS: [&'static str; 5] = ["friction", "free", "spring", "wall", "hunt-crossley"];

    /// Its kind's name in `[environment] kind`.
    pub fn kind(&self) -> &'static str {
        match self {
            Environment::Friction { .. } => "friction",
            Environment::Free => "free",
            Environment::Spring { .. } => "spring",
            Environment::Wall { .. } => "wall",
            Environment::HuntCrossley { .. } => "hunt-crossley",
        }
    }

    /// The force on the slave at position `xs` and velocity `vs` (N m).
    #[inline(always)]
    pub fn force(&self, xs: f64, vs: f64) -> f64 {
        match *self {
            Environment::Friction { sigma1, delta, f_n } => sigma1 * vs + f_n * (vs / delta).atan(),
            Environment::Free => 0.0,
            Environment::Spring { position, k, b } => k * (xs - position) + b * vs,
            Environment::Wall { position, k, b } => {
                let d = xs - position;
                if d > 0.0 {
                    (k * d + b * vs).max(0.0)
                } else {
                    0.0
                }
            }
            Environment::HuntCrossley { position, k, lambda, n } => {
                let d = xs - position;
                if d > 0.0 {
                    let dn = d.powf(n);
                    (k * dn + lambda * dn * vs).max(0.0)
                } else {
                    0.0
                }
            }
        }
    }

    /// The surface of a contact environment (`Wall`, `HuntCrossley`), where contact
    /// begins; `None` for the others.
    pub fn surface(&self) -> Option<f64> {
        match *self {
            Environment::Wall { position, .. } | Environment::HuntCrossley { position, .. } => Some(position),
            _ => None,
        }
    }

    /// The energy the environment holds at `xs` (J): the spring's or the wall's
    /// `k d^2 / 2`, Hunt-Crossley's `k d^(n+1) / (n+1)`; friction and free motion hold none.
    /// What the slave's port put into the environment minus this is what it dissipated,
    /// never negative in continuous time (each kind is passive).
    pub fn stored(&self, xs: f64) -> f64 {
        match *self {
            Environment::Friction { .. } | Environment::Free => 0.0,
            Environment::Spring { position, k, .. } => 0.5 * k * (xs - position).powi(2),
            Environment::Wall { position, k, .. } => 0.5 * k * (xs - position).max(0.0).powi(2),
            Environment::HuntCrossley { position, k, n, .. } => k * (xs - position).max(0.0).powf(n + 1.0) / (n + 1.0),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    const WALL: Environment = Environment::Wall { position: 0.5, k: 1000.0, b: 10.0 };
    const TISSUE: Environment = Environment::HuntCrossley { position: 0.5, k: 200.0, lambda: 5.0, n: 1.5 };

    #[test]
    fn each_environment_s_force_is_the_hand_computed_one() {
        let friction = Environment::Friction { sigma1: 0.2, delta: 0.1, f_n: 0.1 };
        assert_eq!(friction.force(3.0, 0.1), 0.2 * 0.1 + 0.1 * 1.0f64.atan());
        assert_eq!(Environment::Free.force(1.0, 2.0), 0.0);
        let spring = Environment::Spring { position: 0.2, k: 10.0, b: 2.0 };
        assert!((spring.force(0.7, -1.0) - (10.0 * 0.5 - 2.0)).abs() < 1e-12);
        assert_eq!(spring.force(0.0, 0.0), -2.0);
        // In the wall by 1 cm moving in at 0.1 rad/s: 1000 * 0.01 + 10 * 0.1 = 11.
        assert!((WALL.force(0.51, 0.1) - 11.0).abs() < 1e-12);
        assert_eq!(WALL.force(0.49, 0.1), 0.0);
        // Leaving fast: the damping would pull, the wall gives nothing.
        assert_eq!(WALL.force(0.51, -2.0), 0.0);
        // 200 * 0.04^1.5 + 5 * 0.04^1.5 * 0.2 = 1.6 + 0.008
        assert!((TISSUE.force(0.54, 0.2) - 1.608).abs() < 1e-12);
        assert_eq!(TISSUE.force(0.5, 1.0), 0.0);
        assert!((WALL.stored(0.52) - 0.5 * 1000.0 * 0.02f64.powi(2)).abs() < 1e-12);
        assert_eq!(WALL.stored(0.4), 0.0);
        assert_eq!(WALL.surface(), Some(0.5));
        assert_eq!(spring.surface(), None);
        for (e, kind) in [friction, Environment::Free, spring, WALL, TISSUE].iter().zip(Environment::KINDS) {
            assert_eq!(e.kind(), kind);
        }
    }

    proptest! {
        /// The wall and the tissue never pull; both are zero out of contact.
        #[test]
        fn contact_never_pulls(x in -2.0f64..2.0, v in -50.0f64..50.0) {
            for e in [WALL, TISSUE] {
                prop_assert!(e.force(x, v) >= 0.0);
                if x <= 0.5 {
                    prop_assert_eq!(e.force(x, v), 0.0);
                }
            }
        }

        /// Hunt-Crossley is continuous at the surface: just inside, its force is as small
        /// as the penetration makes it, whatever the velocity.
        #[test]
        fn hunt_crossley_is_continuous_at_contact(d in 1e-12f64..1e-6, v in -50.0f64..50.0) {
            let inside = TISSUE.force(0.5 + d, v);
            prop_assert!(inside <= 200.0 * d.powf(1.5) * (1.0 + 5.0 * v.abs()) + 1e-15);
            prop_assert!(inside < 1e-6);
        }

        /// Each kind is passive: moving from `x` at `v` for a short `h`, the work `Fe v h`
        /// put in covers the change in what the environment stores, to first order.
        #[test]
        fn contact_is_passive(x in 0.0f64..1.0, v in -5.0f64..5.0) {
            let h = 1e-7;
            for e in [WALL, TISSUE, Environment::Spring { position: 0.3, k: 50.0, b: 1.0 }] {
                let work = e.force(x, v) * v * h;
                let stored = e.stored(x + v * h) - e.stored(x);
                prop_assert!(work - stored >= -1e-9 * h, "{e:?}: work {work} stored {stored}");
            }
        }
    }
}
