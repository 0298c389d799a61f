//! Scenario files: one TOML file holds everything a run needs. Defaults are the paper's
//! Section V values; unknown fields are refused; validation happens once, here, and a
//! refusal names the field ([`FieldError`]). `scenarios/paper-nominal.toml` has every
//! key; the book's scenario reference describes them.

use crate::delay::{ChannelDelay, DelayConvention, DelayProfile, DelayShape, Jitter};
use crate::model::{Models, Params};
use crate::node::{DelayEstimate, NodeSetup};
use crate::plant::{ArmSetup, PlantKind, PlantSetup};
use crate::pwl::PiecewiseLinear;
use crate::scheme::Scheme;
use crate::setup::JointSetup;
use crate::signal::Signal;
use crate::target::TargetPoint;
use std::path::Path;

/// A scenario that could not be loaded: the file, the field, and what is wrong.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum ScenarioError {
    /// The file could not be read.
    #[error("{file}: {message}")]
    Read { file: String, message: String },
    /// The file is not TOML, or not of the scenario's shape (an unknown key, a wrong
    /// type), at `line`:`column`.
    #[error("{file}:{line}:{column}: {message}")]
    Syntax { file: String, line: usize, column: usize, message: String },
    /// A value is refused.
    #[error("{file}: `{}`: {}", .error.field, .error.problem)]
    Field { file: String, error: FieldError },
}

mod check;
mod environment;
mod resolve;
mod spec;
#[cfg(test)]
mod tests;

use crate::error::FieldError;
use check::{check_stable, Checker};
pub use check::{differing_fields, fnv1a};
pub use environment::{EnvironmentJointSpec, EnvironmentKind, EnvironmentSpec};
pub use spec::*;

/// A validated scenario, ready to build nodes and simulations from.
#[derive(Debug, Clone, PartialEq)]
pub struct Scenario {
    pub name: String,
    /// Every joint's models, initial state and signals, in joint order (at least one).
    pub joints: Vec<JointSetup>,
    /// A side whose two joints are the links of one arm (`[<side>.arm]`).
    pub master_arm: Option<ArmSetup>,
    pub slave_arm: Option<ArmSetup>,
    pub delay_m2s: ChannelDelay,
    pub delay_s2m: ChannelDelay,
    pub estimate: DelayEstimate,
    pub delay_bound_s: f64,
    pub schemes: Vec<Scheme>,
    pub duration_s: f64,
    pub step_ns: i64,
    /// What the plausibility gate lets through (`[limits]`, and each joint's).
    pub limits: crate::gate::Limits,
    /// What each direction drops (`[channel]`): m2s, s2m, and the loss seed.
    pub impairments: [crate::channel::Impairment; 2],
    pub loss_seed: u64,
    /// Where each side's plant is (`[master.plant]`, `[slave.plant]`).
    pub master_plant: PlantSetup,
    pub slave_plant: PlantSetup,
    /// The file as written, for hashing and for reporting.
    pub spec: ScenarioSpec,
}

impl Scenario {
    /// Reads and validates a scenario file; relative trace paths are resolved against
    /// the file's folder.
    pub fn load(path: &Path) -> Result<Self, ScenarioError> {
        let file = path.display().to_string();
        let text = std::fs::read_to_string(path)
            .map_err(|e| ScenarioError::Read { file: file.clone(), message: e.to_string() })?;
        let name = path.file_stem().map_or_else(|| "scenario".to_string(), |s| s.to_string_lossy().into_owned());
        Self::from_toml(&text, &file, path.parent().unwrap_or(Path::new(".")), &name)
    }

    /// Parses and validates scenario text; `file` names it in errors.
    pub fn from_toml(text: &str, file: &str, base: &Path, name: &str) -> Result<Self, ScenarioError> {
        let spec: ScenarioSpec = toml::from_str(text).map_err(|e| {
            let (line, column) = e.span().map_or((0, 0), |span| {
                let before = &text[..span.start.min(text.len())];
                (before.matches('\n').count() + 1, before.len() - before.rfind('\n').map_or(0, |i| i + 1) + 1)
            });
            ScenarioError::Syntax { file: file.to_string(), line, column, message: e.message().replace('\n', " ") }
        })?;
        Self::from_spec(spec, file, base, name)
    }

    /// Validates a parsed file, section by section in a fixed order (the schemes'
    /// tables, the models, the delays, the signals and the other sections, the timing);
    /// the first value refused is the error.
    pub fn from_spec(spec: ScenarioSpec, file: &str, base: &Path, name: &str) -> Result<Self, ScenarioError> {
        Self::resolve(spec, &Checker { base }, name)
            .map_err(|error| ScenarioError::Field { file: file.to_string(), error })
    }

    /// Sets duration and step (s), checking them; the error's field is `duration_s` or
    /// `step_s`, and nothing is set.
    pub fn set_timing(&mut self, duration_s: f64, step_s: f64) -> Result<(), FieldError> {
        if !(duration_s.is_finite() && duration_s > 0.0) {
            return Err(FieldError::new(
                "duration_s",
                format!("must be a positive number of seconds, got {duration_s}"),
            ));
        }
        if !(step_s.is_finite() && (1e-6..=0.1).contains(&step_s)) {
            return Err(FieldError::new("step_s", format!("must be between 1e-6 and 0.1 s, got {step_s}")));
        }
        if step_s > duration_s {
            return Err(FieldError::new("step_s", format!("{step_s} s is longer than duration_s = {duration_s} s")));
        }
        if duration_s / step_s > 1e8 {
            return Err(FieldError::new(
                "duration_s",
                format!("{duration_s} s at step {step_s} s is more than 1e8 steps"),
            ));
        }
        self.duration_s = duration_s;
        self.step_ns = (step_s * 1e9).round() as i64;
        self.spec.duration_s = duration_s;
        self.spec.step_s = step_s;
        Ok(())
    }

    /// Number of steps after t = 0 on the grid `[0, duration]`.
    pub fn steps(&self) -> i64 {
        (self.duration_s * 1e9 / self.step_ns as f64 + 1e-9).floor() as i64
    }

    /// The setup of both nodes for `scheme` in one process (the simulator): every plant
    /// simulated, whatever `[<side>.plant]` says. [`Scenario::side_setup`] is the
    /// networked sides'.
    pub fn node_setup(&self, scheme: Scheme) -> NodeSetup {
        let simulated = |p: &PlantSetup| PlantSetup { kind: PlantKind::Simulated, ..*p };
        NodeSetup {
            master_plant: simulated(&self.master_plant),
            slave_plant: simulated(&self.slave_plant),
            ..self.side_setup(scheme)
        }
    }

    /// The setup of a networked side for `scheme`: its plant where `[<side>.plant]`
    /// says it is.
    pub fn side_setup(&self, scheme: Scheme) -> NodeSetup {
        NodeSetup {
            scheme_params: self.spec.schemes.get(scheme.name()).cloned().unwrap_or_default(),
            estimate: self.estimate.clone(),
            step_ns: self.step_ns,
            horizon_ns: ((self.delay_bound_s + 0.25) * 1e9) as i64,
            delay_bound_ns: (self.delay_bound_s * 1e9).round() as i64,
            master_plant: self.master_plant,
            slave_plant: self.slave_plant,
            master_arm: self.master_arm,
            slave_arm: self.slave_arm,
            joints: self.joints.clone(),
        }
    }

    /// The first joint's models: all of a one-joint scenario's.
    pub fn models(&self) -> &Models {
        &self.joints[0].models
    }

    /// The first joint's initial state.
    pub fn initial(&self) -> TargetPoint {
        self.joints[0].initial()
    }

    /// How many joints each side has.
    pub fn joint_count(&self) -> usize {
        self.joints.len()
    }

    /// The plant of side `role` (the master's, or else the slave's).
    pub fn plant(&self, role: crate::role::Role) -> &PlantSetup {
        match role {
            crate::role::Role::Master => &self.master_plant,
            _ => &self.slave_plant,
        }
    }

    /// The slave's ROS 2 interface, when its plant is `ros2`: the defaults filled in,
    /// `joints` the JointState names of every joint in joint order (`joint` folded in).
    pub fn ros2(&self) -> Option<Ros2Spec> {
        (self.slave_plant.kind == PlantKind::Ros2).then(|| {
            let mut r = self.spec.slave.plant.ros2.clone().unwrap_or_default();
            if let Some(one) = r.joint.take() {
                r.joints = vec![one];
            }
            if r.joints.is_empty() {
                r.joints = (1..=self.joint_count()).map(|k| format!("joint{k}")).collect();
            }
            r
        })
    }

    /// Every value the predictors and controllers depend on, as `(field, value)`: both
    /// sides of a networked run must agree on all of them.
    pub fn predictor_fields(&self, scheme: Scheme) -> Vec<(String, String)> {
        let mut f = self.joints[0].predictor_fields(self.delay_bound_s, self.step_ns);
        for (k, joint) in self.joints.iter().enumerate().skip(1) {
            let prefix = format!("joint.{}.", k + 1);
            for (field, value) in joint.predictor_fields(self.delay_bound_s, self.step_ns) {
                if field.contains('.') {
                    f.push((format!("{prefix}{field}"), value));
                }
            }
        }
        for (side, arm) in [("master", &self.master_arm), ("slave", &self.slave_arm)] {
            if let Some(a) = arm {
                f.push((format!("{side}.arm"), format!("{a:?}")));
            }
        }
        f.push(("scheme".into(), scheme.name().into()));
        for (key, value) in self.spec.schemes.get(scheme.name()).into_iter().flatten() {
            f.push((format!("schemes.{}.{key}", scheme.name()), value.to_string()));
        }
        f.push(("delay.estimate".into(), format!("{:?}", self.estimate)));
        f
    }
}

impl JointSetup {
    /// The joint's initial state.
    pub fn initial(&self) -> TargetPoint {
        TargetPoint { xm: self.xm0, vm: self.vm0, xs: self.xs0, vs: self.vs0 }
    }

    /// The joint's values its predictors and controllers depend on, with the delay
    /// bound and the step, as `(field, value)`.
    fn predictor_fields(&self, delay_bound_s: f64, step_ns: i64) -> Vec<(String, String)> {
        let p = &self.models.params;
        let initial = self.initial();
        [
            ("master.Mm", p.mm),
            ("master.Bm", p.bm),
            ("master.Km", p.km),
            ("master.alpha", p.alpha),
            ("master.beta", p.beta),
            ("master.x0", initial.xm),
            ("master.v0", initial.vm),
            ("slave.Ms", p.ms),
            ("slave.Bs", p.bs),
            ("slave.Ks", p.ks),
            ("slave.kf", p.kf),
            ("slave.Bw", p.bw),
            ("slave.Kw", p.kw),
            ("slave.x0", initial.xs),
            ("slave.v0", initial.vs),
            ("operator.Mhd", p.mhd),
            ("operator.Bhd", p.bhd),
            ("operator.Khd", p.khd),
            ("operator.Mhn", p.mhn),
            ("operator.Bhn", p.bhn),
            ("operator.Khn", p.khn),
            ("environment.sigma1", p.sigma1),
            ("environment.delta", p.delta),
            ("environment.fn", p.f_n),
            ("delay.bound_s", delay_bound_s),
            ("step_s", step_ns as f64 * 1e-9),
        ]
        .iter()
        .map(|(k, v)| (k.to_string(), format!("{v:?}")))
        .collect()
    }
}

impl Scenario {
    /// FNV-1a hash of [`Scenario::predictor_fields`].
    pub fn predictor_hash(&self, scheme: Scheme) -> u64 {
        fnv1a(self.predictor_fields(scheme).iter().flat_map(|(k, v)| [k.as_bytes(), b"=", v.as_bytes(), b"\n"]))
    }

    /// The paper's nominal scenario (all defaults).
    pub fn paper() -> Self {
        Self::from_spec(ScenarioSpec::default(), "<paper defaults>", Path::new("."), "paper-nominal")
            .expect("the paper's defaults are valid")
    }
}
