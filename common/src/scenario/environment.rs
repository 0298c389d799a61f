//! `[environment]` and `[joint.<k>.environment]`: what the slave touches
//! ([`Environment`]), and the tyre friction of eq. (3) that the predictors' models keep
//! whatever the kind.

use super::check::Checker;
use super::SignalSpec;
use crate::error::FieldError;
use crate::model::Params;
use crate::plant::Environment;
use serde::Deserialize;

/// `[environment] kind`.
#[derive(Debug, Clone, Copy, Deserialize, PartialEq, Eq, Default)]
#[serde(rename_all = "kebab-case")]
pub enum EnvironmentKind {
    /// The paper's tyre friction, eq. (3), with `sigma1`, `delta` and `fn`.
    #[default]
    Friction,
    /// No contact: free motion.
    Free,
    /// A bilateral spring and damper about `position` (`k`, `b`).
    Spring,
    /// A unilateral wall at `position` (`k`, `b`).
    Wall,
    /// Soft tissue from `position` (`k`, `lambda`, `n`).
    HuntCrossley,
}

/// `[environment]`: the slave's environment. `sigma1`, `delta` and `fn` are the tyre
/// friction of eq. (3): the environment itself when `kind = "friction"`, and always the
/// predictors' model of it. `position`, `k`, `b`, `lambda` and `n` belong to the contact
/// kinds; a key the kind does not use is refused.
#[derive(Debug, Clone, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct EnvironmentSpec {
    pub kind: EnvironmentKind,
    pub sigma1: f64,
    pub delta: f64,
    #[serde(rename = "fn")]
    pub f_n: f64,
    /// The spring's rest position, the wall's or the tissue's surface (rad).
    pub position: Option<f64>,
    /// Stiffness: N m/rad (spring, wall), N m/rad^n (Hunt-Crossley).
    pub k: Option<f64>,
    /// Damping (N m s/rad).
    pub b: Option<f64>,
    /// Hunt-Crossley's damping per unit of `k`-like force (s/rad).
    pub lambda: Option<f64>,
    /// Hunt-Crossley's exponent.
    pub n: Option<f64>,
    /// Added to the real environment force; unknown to the predictors (case iii).
    pub disturbance: SignalSpec,
}

impl Default for EnvironmentSpec {
    fn default() -> Self {
        let p = Params::default();
        Self {
            kind: EnvironmentKind::Friction,
            sigma1: p.sigma1,
            delta: p.delta,
            f_n: p.f_n,
            position: None,
            k: None,
            b: None,
            lambda: None,
            n: None,
            disturbance: SignalSpec::Zero,
        }
    }
}

/// `[joint.<k>.environment]`: joint `k`'s environment keys that differ from joint 1's.
/// A joint that changes `kind` starts from that kind's defaults, not joint 1's contact
/// keys.
#[derive(Debug, Clone, Deserialize, PartialEq, Default)]
#[serde(deny_unknown_fields)]
pub struct EnvironmentJointSpec {
    pub kind: Option<EnvironmentKind>,
    pub sigma1: Option<f64>,
    pub delta: Option<f64>,
    #[serde(rename = "fn")]
    pub f_n: Option<f64>,
    pub position: Option<f64>,
    pub k: Option<f64>,
    pub b: Option<f64>,
    pub lambda: Option<f64>,
    pub n: Option<f64>,
    pub disturbance: Option<SignalSpec>,
}

impl EnvironmentSpec {
    /// Joint 1's section with what `j` changes.
    pub(super) fn with(&self, j: &EnvironmentJointSpec) -> Self {
        let mut e = self.clone();
        if let Some(kind) = j.kind.filter(|&k| k != self.kind) {
            e = Self {
                kind,
                sigma1: e.sigma1,
                delta: e.delta,
                f_n: e.f_n,
                disturbance: e.disturbance,
                ..Self::default()
            };
        }
        let pick = |to: &mut f64, from: Option<f64>| *to = from.unwrap_or(*to);
        pick(&mut e.sigma1, j.sigma1);
        pick(&mut e.delta, j.delta);
        pick(&mut e.f_n, j.f_n);
        for (to, from) in [(&mut e.position, j.position), (&mut e.k, j.k), (&mut e.b, j.b)] {
            *to = from.or(*to);
        }
        for (to, from) in [(&mut e.lambda, j.lambda), (&mut e.n, j.n)] {
            *to = from.or(*to);
        }
        if let Some(d) = &j.disturbance {
            e.disturbance = d.clone();
        }
        e
    }
}

/// The keys each kind uses, besides the friction's (always read as the model's).
fn keys(kind: EnvironmentKind) -> &'static [&'static str] {
    match kind {
        EnvironmentKind::Friction | EnvironmentKind::Free => &[],
        EnvironmentKind::Spring | EnvironmentKind::Wall => &["position", "k", "b"],
        EnvironmentKind::HuntCrossley => &["position", "k", "lambda", "n"],
    }
}

fn kind_name(kind: EnvironmentKind) -> &'static str {
    match kind {
        EnvironmentKind::Friction => "friction",
        EnvironmentKind::Free => "free",
        EnvironmentKind::Spring => "spring",
        EnvironmentKind::Wall => "wall",
        EnvironmentKind::HuntCrossley => "hunt-crossley",
    }
}

impl Checker<'_> {
    /// The environment `e` describes, the friction's parameters being the model's `p`
    /// (checked with them). Defaults: spring at 0 with `k = 5`, `b = 0.5`; wall at 0.5
    /// with `k = 500`, `b = 5`; tissue at 0.5 with `k = 200`, `lambda = 5`, `n = 1.5`.
    pub(super) fn environment(&self, e: &EnvironmentSpec, p: &Params) -> Result<Environment, FieldError> {
        let given = [("position", e.position), ("k", e.k), ("b", e.b), ("lambda", e.lambda), ("n", e.n)];
        let used = keys(e.kind);
        if let Some((key, _)) = given.iter().find(|(key, v)| v.is_some() && !used.contains(key)) {
            let why = match used {
                [] => format!("a `{}` environment has no {key}", kind_name(e.kind)),
                _ => format!("a `{}` environment has no {key} (it has {})", kind_name(e.kind), used.join(", ")),
            };
            return Err(FieldError::new(format!("environment.{key}"), why));
        }
        let not_negative = |key: &str, v: Option<f64>, default: f64| {
            let v = self.finite(&format!("environment.{key}"), v.unwrap_or(default))?;
            if v < 0.0 {
                return Err(FieldError::new(format!("environment.{key}"), format!("must not be negative, got {v}")));
            }
            Ok(v)
        };
        let positive = |key: &str, v: Option<f64>, default: f64| {
            self.positive(&format!("environment.{key}"), v.unwrap_or(default))
        };
        let position = |default: f64| self.finite("environment.position", e.position.unwrap_or(default));
        Ok(match e.kind {
            EnvironmentKind::Friction => Environment::paper(p),
            EnvironmentKind::Free => Environment::Free,
            EnvironmentKind::Spring => Environment::Spring {
                position: position(0.0)?,
                k: not_negative("k", e.k, 5.0)?,
                b: not_negative("b", e.b, 0.5)?,
            },
            EnvironmentKind::Wall => Environment::Wall {
                position: position(0.5)?,
                k: positive("k", e.k, 500.0)?,
                b: not_negative("b", e.b, 5.0)?,
            },
            EnvironmentKind::HuntCrossley => {
                let n = self.finite("environment.n", e.n.unwrap_or(1.5))?;
                if n < 1.0 {
                    return Err(FieldError::new("environment.n", format!("must be at least 1, got {n}")));
                }
                Environment::HuntCrossley {
                    position: position(0.5)?,
                    k: positive("k", e.k, 200.0)?,
                    lambda: not_negative("lambda", e.lambda, 5.0)?,
                    n,
                }
            }
        })
    }
}
