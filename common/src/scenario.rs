//! Scenario files: one TOML file holds everything a run needs. Defaults are the paper's
//! Section V values; unknown fields are refused; validation happens once, here, with a
//! message that names the field. See `scenarios/paper-nominal.toml` for every key.

use crate::delay::{ChannelDelay, DelayConvention, DelayProfile, DelayShape, Jitter};
use crate::model::{Models, Params};
use crate::node::{DelayEstimate, NodeSetup, Scheme};
use crate::pwl::PiecewiseLinear;
use crate::signal::Signal;
use crate::target::TargetPoint;
use serde::Deserialize;
use std::path::{Path, PathBuf};

/// A scenario that could not be loaded: the file, the field, and what is wrong.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum ScenarioError {
    #[error("{file}: {message}")]
    Read { file: String, message: String },
    #[error("{file}:{line}:{column}: {message}")]
    Syntax { file: String, line: usize, column: usize, message: String },
    #[error("{file}: `{field}`: {message}")]
    Field { file: String, field: String, message: String },
}

fn one() -> f64 {
    1.0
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
}

impl Default for MasterSpec {
    fn default() -> Self {
        let p = Params::default();
        Self { Mm: p.mm, Bm: p.bm, Km: p.km, alpha: p.alpha, beta: p.beta, x0: 0.1, v0: 0.0 }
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
}

impl Default for SlaveSpec {
    fn default() -> Self {
        let p = Params::default();
        Self { Ms: p.ms, Bs: p.bs, Ks: p.ks, kf: p.kf, Bw: p.bw, Kw: p.kw, x0: 0.1, v0: 0.0 }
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

/// `[environment]`: tyre friction, eq. (3).
#[derive(Debug, Clone, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct EnvironmentSpec {
    pub sigma1: f64,
    pub delta: f64,
    #[serde(rename = "fn")]
    pub f_n: f64,
    /// Added to the real environment force; unknown to the predictors (case iii).
    pub disturbance: SignalSpec,
}

impl Default for EnvironmentSpec {
    fn default() -> Self {
        let p = Params::default();
        Self { sigma1: p.sigma1, delta: p.delta, f_n: p.f_n, disturbance: SignalSpec::Zero }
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

/// Which schemes a run compares.
#[derive(Debug, Clone, Copy, Deserialize, PartialEq, Eq)]
#[serde(rename_all = "kebab-case")]
pub enum SchemeChoice {
    Proposed,
    NoPrediction,
    All,
}

impl SchemeChoice {
    pub fn schemes(self) -> Vec<Scheme> {
        match self {
            SchemeChoice::Proposed => vec![Scheme::Proposed],
            SchemeChoice::NoPrediction => vec![Scheme::NoPrediction],
            SchemeChoice::All => Scheme::ALL.to_vec(),
        }
    }
}

/// The file as written.
#[derive(Debug, Clone, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct ScenarioSpec {
    pub duration_s: f64,
    pub step_s: f64,
    pub scheme: SchemeChoice,
    pub master: MasterSpec,
    pub slave: SlaveSpec,
    pub operator: OperatorSpec,
    pub environment: EnvironmentSpec,
    pub delay: DelaySection,
    pub limits: crate::gate::LimitsSection,
}

impl Default for ScenarioSpec {
    fn default() -> Self {
        Self {
            duration_s: 20.0,
            step_s: 0.001,
            scheme: SchemeChoice::All,
            master: MasterSpec::default(),
            slave: SlaveSpec::default(),
            operator: OperatorSpec::default(),
            environment: EnvironmentSpec::default(),
            delay: DelaySection::default(),
            limits: crate::gate::LimitsSection::default(),
        }
    }
}

/// A validated scenario, ready to build nodes and simulations from.
#[derive(Debug, Clone, PartialEq)]
pub struct Scenario {
    pub name: String,
    pub models: Models,
    pub initial: TargetPoint,
    pub operator_force: Signal,
    pub operator_disturbance: Signal,
    pub environment_disturbance: Signal,
    pub delay_m2s: ChannelDelay,
    pub delay_s2m: ChannelDelay,
    pub estimate: DelayEstimate,
    pub delay_bound_s: f64,
    pub schemes: Vec<Scheme>,
    pub duration_s: f64,
    pub step_ns: i64,
    /// What the plausibility gate lets through (`[limits]`).
    pub limits: crate::gate::Limits,
    /// The file as written, for hashing and for reporting.
    pub spec: ScenarioSpec,
}

struct Checker<'a> {
    file: &'a str,
    base: &'a Path,
}

impl Checker<'_> {
    fn fail(&self, field: &str, message: impl Into<String>) -> ScenarioError {
        ScenarioError::Field { file: self.file.to_string(), field: field.to_string(), message: message.into() }
    }

    fn finite(&self, field: &str, v: f64) -> Result<f64, ScenarioError> {
        if v.is_finite() {
            Ok(v)
        } else {
            Err(self.fail(field, format!("must be a finite number, got {v}")))
        }
    }

    fn positive(&self, field: &str, v: f64) -> Result<f64, ScenarioError> {
        if self.finite(field, v)? > 0.0 {
            Ok(v)
        } else {
            Err(self.fail(field, format!("must be positive, got {v}")))
        }
    }

    fn trace(&self, field: &str, file: &Path) -> Result<PiecewiseLinear, ScenarioError> {
        let path = self.base.join(file);
        PiecewiseLinear::from_csv_path(&path).map_err(|e| self.fail(field, format!("{}: {e}", path.display())))
    }

    fn signal(&self, field: &str, s: &SignalSpec) -> Result<Signal, ScenarioError> {
        Ok(match s {
            SignalSpec::Zero => Signal::Zero,
            SignalSpec::Sine { amplitude, omega_rad_s, phase_rad, offset } => Signal::Sine {
                amplitude: self.finite(&format!("{field}.amplitude"), *amplitude)?,
                omega_rad_s: self.finite(&format!("{field}.omega_rad_s"), *omega_rad_s)?,
                phase_rad: self.finite(&format!("{field}.phase_rad"), *phase_rad)?,
                offset: self.finite(&format!("{field}.offset"), *offset)?,
            },
            SignalSpec::Trace { file } => Signal::Trace(self.trace(&format!("{field}.file"), file)?),
            SignalSpec::External if field == "operator.force" => Signal::External,
            SignalSpec::External => return Err(self.fail(field, "only operator.force can be external")),
        })
    }

    /// Under arrival, `t - T(t) = s` has one solution and keeps samples in order only
    /// while `T'(t) < 1`.
    fn order_preserving(
        &self,
        field: &str,
        d: &DelaySpec,
        profile: &DelayProfile,
        convention: DelayConvention,
    ) -> Result<(), ScenarioError> {
        let (_, rise) = profile.slope_bounds();
        if convention != DelayConvention::Arrival || rise < 1.0 {
            return Ok(());
        }
        let why = "under convention = \"arrival\" the delay may not grow as fast as time (T' < 1), or later \
                   samples would overtake earlier ones; lower it or use convention = \"departure\"";
        Err(match d {
            DelaySpec::Trace { .. } => {
                self.fail(&format!("{field}.file"), format!("a segment rises with slope {rise}: {why}"))
            }
            _ => self.fail(field, format!("amplitude_s * omega_rad_s = {rise}: {why}")),
        })
    }

    /// A profile as written; `convention` is that of the channel it drives (`None` for an
    /// estimate, read at the side's own time).
    fn delay(
        &self,
        field: &str,
        d: &DelaySpec,
        bound_s: f64,
        convention: Option<DelayConvention>,
    ) -> Result<DelayProfile, ScenarioError> {
        let jitter_of = |j: &Option<JitterSpec>| -> Result<Option<Jitter>, ScenarioError> {
            match j {
                None => Ok(None),
                Some(j) => {
                    let f = format!("{field}.jitter.bound_s");
                    if self.finite(&f, j.bound_s)? < 0.0 {
                        return Err(self.fail(&f, format!("must not be negative, got {}", j.bound_s)));
                    }
                    Ok(Some(Jitter { bound_s: j.bound_s, seed: j.seed }))
                }
            }
        };
        let profile = match d {
            DelaySpec::Constant { delay_s, jitter } => DelayProfile {
                shape: DelayShape::Constant { delay_s: self.finite(&format!("{field}.delay_s"), *delay_s)? },
                jitter: jitter_of(jitter)?,
            },
            DelaySpec::Sine { mean_s, amplitude_s, omega_rad_s, phase_rad, jitter } => DelayProfile {
                shape: DelayShape::Sine {
                    mean_s: self.finite(&format!("{field}.mean_s"), *mean_s)?,
                    amplitude_s: self.finite(&format!("{field}.amplitude_s"), *amplitude_s)?,
                    omega_rad_s: self.finite(&format!("{field}.omega_rad_s"), *omega_rad_s)?,
                    phase_rad: self.finite(&format!("{field}.phase_rad"), *phase_rad)?,
                },
                jitter: jitter_of(jitter)?,
            },
            DelaySpec::Trace { file, jitter } => DelayProfile {
                shape: DelayShape::Trace(self.trace(&format!("{field}.file"), file)?),
                jitter: jitter_of(jitter)?,
            },
        };
        if let Some(convention) = convention {
            self.order_preserving(field, d, &profile, convention)?;
        }
        let (lo, hi) = profile.bounds_s();
        if lo < 0.0 {
            return Err(self.fail(field, format!("the delay goes negative (down to {lo} s); a delay must be >= 0")));
        }
        if hi > bound_s {
            return Err(
                self.fail(field, format!("the delay reaches {hi} s, above the bound delay.bound_s = {bound_s} s"))
            );
        }
        Ok(profile)
    }
}

/// Rejects a closed-loop model with an eigenvalue in the closed right half-plane.
fn check_stable<const N: usize>(
    c: &Checker,
    field: &str,
    what: &str,
    a: &nalgebra::SMatrix<f64, N, N>,
) -> Result<(), ScenarioError> {
    let dynamic = nalgebra::DMatrix::from_iterator(N, N, a.iter().copied());
    for ev in dynamic.complex_eigenvalues().iter() {
        if ev.re >= 0.0 || ev.re.is_nan() {
            return Err(c.fail(field, format!("the {what} is not stable: eigenvalue {:.4}{:+.4}i", ev.re, ev.im)));
        }
    }
    Ok(())
}

/// FNV-1a over a sequence of byte slices: stable across builds and machines.
pub fn fnv1a<'a>(parts: impl IntoIterator<Item = &'a [u8]>) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for part in parts {
        for &b in part {
            h ^= b as u64;
            h = h.wrapping_mul(0x0100_0000_01b3);
        }
    }
    h
}

/// The fields on which two parameter lists differ, as `field (ours X, theirs Y)`.
pub fn differing_fields(ours: &[(String, String)], theirs: &[(String, String)]) -> Vec<String> {
    let find = |list: &[(String, String)], k: &str| list.iter().find(|(f, _)| f == k).map(|(_, v)| v.clone());
    let mut keys: Vec<&String> = ours.iter().chain(theirs).map(|(k, _)| k).collect();
    keys.sort();
    keys.dedup();
    keys.into_iter()
        .filter_map(|k| {
            let (a, b) = (find(ours, k), find(theirs, k));
            (a != b).then(|| format!("{k} (ours {}, theirs {})", a.unwrap_or("-".into()), b.unwrap_or("-".into())))
        })
        .collect()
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

    /// Validates a parsed file.
    pub fn from_spec(spec: ScenarioSpec, file: &str, base: &Path, name: &str) -> Result<Self, ScenarioError> {
        let c = Checker { file, base };
        let (m, s, o, e) = (&spec.master, &spec.slave, &spec.operator, &spec.environment);
        let params = Params {
            mm: c.positive("master.Mm", m.Mm)?,
            bm: c.finite("master.Bm", m.Bm)?,
            km: c.finite("master.Km", m.Km)?,
            alpha: c.finite("master.alpha", m.alpha)?,
            beta: c.finite("master.beta", m.beta)?,
            ms: c.positive("slave.Ms", s.Ms)?,
            bs: c.finite("slave.Bs", s.Bs)?,
            ks: c.finite("slave.Ks", s.Ks)?,
            kf: c.finite("slave.kf", s.kf)?,
            bw: c.finite("slave.Bw", s.Bw)?,
            kw: c.finite("slave.Kw", s.Kw)?,
            mhd: c.positive("operator.Mhd", o.Mhd)?,
            bhd: c.finite("operator.Bhd", o.Bhd)?,
            khd: c.finite("operator.Khd", o.Khd)?,
            mhn: c.finite("operator.Mhn", o.Mhn)?,
            bhn: c.finite("operator.Bhn", o.Bhn)?,
            khn: c.finite("operator.Khn", o.Khn)?,
            sigma1: c.finite("environment.sigma1", e.sigma1)?,
            delta: c.positive("environment.delta", e.delta)?,
            f_n: c.finite("environment.fn", e.f_n)?,
        };
        let initial = TargetPoint {
            xm: c.finite("master.x0", m.x0)?,
            vm: c.finite("master.v0", m.v0)?,
            xs: c.finite("slave.x0", s.x0)?,
            vs: c.finite("slave.v0", s.v0)?,
        };
        let models = Models::new(&params);
        check_stable(&c, "master", "master closed loop (7), Am,", &models.am)?;
        check_stable(&c, "slave", "slave closed loop (9), As,", &models.a_s)?;
        let op_char = nalgebra::Matrix2::new(0.0, 1.0, -models.operator.kh, -models.operator.bh);
        check_stable(&c, "operator", "operator impedance denominator Mhd s^2 + Bhd s + Khd", &op_char)?;

        let d = &spec.delay;
        let bound_s = c.positive("delay.bound_s", d.bound_s)?;
        let delay_m2s = ChannelDelay::new(c.delay("delay.m2s", &d.m2s, bound_s, Some(d.convention))?, d.convention);
        let delay_s2m = ChannelDelay::new(c.delay("delay.s2m", &d.s2m, bound_s, Some(d.convention))?, d.convention);
        if d.trend_window_s.is_some() && d.estimate != EstimateMode::PerDirectionTrend {
            return Err(c.fail("delay.trend_window_s", "is only used with estimate = \"per-direction-trend\""));
        }
        let estimate = match (d.estimate, &d.estimate_profile) {
            (EstimateMode::Measured, None) => DelayEstimate::Measured,
            (EstimateMode::PerDirection, None) => DelayEstimate::PerDirection,
            (EstimateMode::PerDirectionTrend, None) => {
                let w = c.positive("delay.trend_window_s", d.trend_window_s.unwrap_or(DEFAULT_TREND_WINDOW_S))?;
                if w > bound_s {
                    return Err(
                        c.fail("delay.trend_window_s", format!("{w} s is longer than delay.bound_s = {bound_s} s"))
                    );
                }
                DelayEstimate::PerDirectionTrend { window_ns: (w * 1e9).round() as i64 }
            }
            (EstimateMode::Oracle, None) => DelayEstimate::Oracle { m2s: delay_m2s.clone(), s2m: delay_s2m.clone() },
            (EstimateMode::Profile, Some(p)) => {
                DelayEstimate::Profile(c.delay("delay.estimate_profile", p, bound_s, None)?)
            }
            (EstimateMode::Profile, None) => {
                return Err(c.fail("delay.estimate_profile", "is required with estimate = \"profile\""))
            }
            (_, Some(_)) => return Err(c.fail("delay.estimate_profile", "is only used with estimate = \"profile\"")),
        };
        let mut scenario = Self {
            name: name.to_string(),
            models,
            initial,
            operator_force: c.signal("operator.force", &o.force)?,
            operator_disturbance: c.signal("operator.disturbance", &o.disturbance)?,
            environment_disturbance: c.signal("environment.disturbance", &e.disturbance)?,
            delay_m2s,
            delay_s2m,
            estimate,
            delay_bound_s: bound_s,
            schemes: spec.scheme.schemes(),
            duration_s: 0.0,
            step_ns: 0,
            limits: spec.limits.validate().map_err(|(field, message)| c.fail(&field, message))?,
            spec: spec.clone(),
        };
        scenario.set_timing(spec.duration_s, spec.step_s).map_err(|(field, message)| c.fail(field, message))?;
        Ok(scenario)
    }

    /// Sets duration and step (s), checking them; on error returns the field and why.
    pub fn set_timing(&mut self, duration_s: f64, step_s: f64) -> Result<(), (&'static str, String)> {
        if !(duration_s.is_finite() && duration_s > 0.0) {
            return Err(("duration_s", format!("must be a positive number of seconds, got {duration_s}")));
        }
        if !(step_s.is_finite() && (1e-6..=0.1).contains(&step_s)) {
            return Err(("step_s", format!("must be between 1e-6 and 0.1 s, got {step_s}")));
        }
        if step_s > duration_s {
            return Err(("step_s", format!("{step_s} s is longer than duration_s = {duration_s} s")));
        }
        if duration_s / step_s > 1e8 {
            return Err(("duration_s", format!("{duration_s} s at step {step_s} s is more than 1e8 steps")));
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

    /// The setup of both nodes for `scheme`.
    pub fn node_setup(&self, scheme: Scheme) -> NodeSetup {
        NodeSetup {
            models: self.models.clone(),
            scheme,
            estimate: self.estimate.clone(),
            step_ns: self.step_ns,
            horizon_ns: ((self.delay_bound_s + 0.25) * 1e9) as i64,
            delay_bound_ns: (self.delay_bound_s * 1e9).round() as i64,
            xm0: self.initial.xm,
            vm0: self.initial.vm,
            xs0: self.initial.xs,
            vs0: self.initial.vs,
            operator_force: self.operator_force.clone(),
            operator_disturbance: self.operator_disturbance.clone(),
            environment_disturbance: self.environment_disturbance.clone(),
        }
    }

    /// Every value the predictors and controllers depend on, as `(field, value)`: both
    /// sides of a networked run must agree on all of them.
    pub fn predictor_fields(&self, scheme: Scheme) -> Vec<(String, String)> {
        let p = &self.models.params;
        let mut f: Vec<(String, String)> = [
            ("master.Mm", p.mm),
            ("master.Bm", p.bm),
            ("master.Km", p.km),
            ("master.alpha", p.alpha),
            ("master.beta", p.beta),
            ("master.x0", self.initial.xm),
            ("master.v0", self.initial.vm),
            ("slave.Ms", p.ms),
            ("slave.Bs", p.bs),
            ("slave.Ks", p.ks),
            ("slave.kf", p.kf),
            ("slave.Bw", p.bw),
            ("slave.Kw", p.kw),
            ("slave.x0", self.initial.xs),
            ("slave.v0", self.initial.vs),
            ("operator.Mhd", p.mhd),
            ("operator.Bhd", p.bhd),
            ("operator.Khd", p.khd),
            ("operator.Mhn", p.mhn),
            ("operator.Bhn", p.bhn),
            ("operator.Khn", p.khn),
            ("environment.sigma1", p.sigma1),
            ("environment.delta", p.delta),
            ("environment.fn", p.f_n),
            ("delay.bound_s", self.delay_bound_s),
            ("step_s", self.step_ns as f64 * 1e-9),
        ]
        .iter()
        .map(|(k, v)| (k.to_string(), format!("{v:?}")))
        .collect();
        f.push(("scheme".into(), scheme.name().into()));
        f.push(("delay.estimate".into(), format!("{:?}", self.estimate)));
        f
    }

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

#[cfg(test)]
mod tests {
    use super::*;

    fn load(text: &str) -> Result<Scenario, String> {
        Scenario::from_toml(text, "s.toml", Path::new("."), "s").map_err(|e| e.to_string())
    }

    #[test]
    fn empty_file_is_the_paper() {
        let s = load("").unwrap();
        assert_eq!(Scenario { name: "paper-nominal".into(), ..s.clone() }, Scenario::paper());
        assert_eq!(s.step_ns, 1_000_000);
        assert_eq!(s.steps(), 20_000);
        assert_eq!(s.schemes, vec![Scheme::Proposed, Scheme::NoPrediction]);
    }

    #[test]
    fn errors_name_the_field() {
        let cases = [
            ("[master]\nMx = 1.0\n", "s.toml:2:1: unknown field `Mx`"),
            ("[master]\nMm = -1.0\n", "s.toml: `master.Mm`: must be positive, got -1"),
            ("[slave]\nMs = 0.0\n", "s.toml: `slave.Ms`: must be positive, got 0"),
            ("[environment]\ndelta = 0.0\n", "s.toml: `environment.delta`: must be positive, got 0"),
            ("[master]\nKm = -5.0\n", "s.toml: `master`: the master closed loop (7), Am, is not stable"),
            ("[slave]\nKs = -5.0\n", "s.toml: `slave`: the slave closed loop (9), As, is not stable"),
            (
                "[delay]\nm2s = { kind = \"constant\", delay_s = -0.1 }\n",
                "s.toml: `delay.m2s`: the delay goes negative",
            ),
            (
                "[delay]\ns2m = { kind = \"sine\", mean_s = 0.1, amplitude_s = 0.2 }\n",
                "s.toml: `delay.s2m`: the delay goes negative",
            ),
            (
                "[delay]\nm2s = { kind = \"constant\", delay_s = 2.0 }\n",
                "s.toml: `delay.m2s`: the delay reaches 2 s, above the bound",
            ),
            ("[delay]\nm2s = { kind = \"constant\", delay_s = 0.1, extra = 1 }\n", "unknown field `extra`"),
            ("[delay]\nm2s = { kind = \"square\", delay_s = 0.1 }\n", "unknown variant `square`"),
            ("[delay]\nestimate = \"profile\"\n", "s.toml: `delay.estimate_profile`: is required"),
            (
                "[delay]\nm2s = { kind = \"sine\", mean_s = 0.5, amplitude_s = 0.4, omega_rad_s = 3.0 }\n",
                "s.toml: `delay.m2s`: amplitude_s * omega_rad_s = 1.2",
            ),
            ("[delay]\nconvention = \"sideways\"\n", "unknown variant `sideways`"),
            ("[delay]\ntrend_window_s = 0.1\n", "s.toml: `delay.trend_window_s`: is only used with"),
            (
                "[delay]\nestimate = \"per-direction-trend\"\ntrend_window_s = -1.0\n",
                "s.toml: `delay.trend_window_s`: must be positive",
            ),
            ("step_s = 0.0\n", "s.toml: `step_s`: must be between"),
            ("duration_s = -1.0\n", "s.toml: `duration_s`: must be a positive number"),
            (
                "[operator]\nforce = { kind = \"trace\", file = \"missing.csv\" }\n",
                "s.toml: `operator.force.file`: ./missing.csv: cannot read",
            ),
            ("scheme = \"best\"\n", "unknown variant `best`"),
            ("[limits]\nposition_rad = 0.0\n", "s.toml: `limits.position_rad`: must be positive, got 0"),
            ("[limits]\nslave = { force_n = -1.0 }\n", "s.toml: `limits.slave.force_n`: must be positive, got -1"),
            ("[limits]\nstamp_margin_s = -0.001\n", "s.toml: `limits.stamp_margin_s`: must not be negative"),
            ("[limits]\nfault_after = 0\n", "s.toml: `limits.fault_after`: must be at least 1"),
            ("[limits]\nmaster = { mass = 1.0 }\n", "unknown field `mass`"),
            ("[master\n", "s.toml:1:"),
        ];
        for (text, want) in cases {
            let got = load(text).unwrap_err();
            assert!(got.contains(want), "for {text:?}\n got: {got}\nwant: {want}");
            assert!(!got.contains('\n'), "one line: {got}");
        }
    }

    #[test]
    fn the_arrival_convention_is_the_default_and_departure_lifts_the_slope_limit() {
        assert_eq!(load("").unwrap().delay_m2s.convention, DelayConvention::Arrival);
        let fast = "m2s = { kind = \"sine\", mean_s = 0.5, amplitude_s = 0.4, omega_rad_s = 3.0 }\n";
        assert!(load(&format!("[delay]\n{fast}")).is_err());
        let s = load(&format!("[delay]\nconvention = \"departure\"\n{fast}")).unwrap();
        assert_eq!(s.delay_m2s.convention, DelayConvention::Departure);
        // The estimate profile is read at the side's own time: no slope limit.
        let est = "estimate = \"profile\"\nestimate_profile = { kind = \"sine\", mean_s = 0.5, amplitude_s = 0.4, omega_rad_s = 3.0 }\n";
        assert!(load(&format!("[delay]\n{est}")).is_ok());
    }

    #[test]
    fn a_steep_delay_trace_is_refused_under_arrival() {
        let dir = tempfile::tempdir().unwrap();
        std::fs::write(dir.path().join("d.csv"), "0,0.1\n1,0.2\n1.1,0.35\n").unwrap();
        let path = dir.path().join("s.toml");
        std::fs::write(&path, "[delay]\nm2s = { kind = \"trace\", file = \"d.csv\" }\n").unwrap();
        let e = Scenario::load(&path).unwrap_err().to_string();
        assert!(e.contains("`delay.m2s.file`: a segment rises with slope 1.") && e.contains("T' < 1"), "{e}");
        assert!(!e.contains('\n'));
    }

    #[test]
    fn traces_resolve_relative_to_the_file() {
        let dir = tempfile::tempdir().unwrap();
        std::fs::write(dir.path().join("f.csv"), "t_s,f\n0,0\n10,10\n").unwrap();
        std::fs::write(dir.path().join("d.csv"), "0,0.1\n10,0.3\n").unwrap();
        let path = dir.path().join("s.toml");
        std::fs::write(
            &path,
            "[operator]\nforce = { kind = \"trace\", file = \"f.csv\" }\n[delay]\nm2s = { kind = \"trace\", file = \"d.csv\", jitter = { bound_s = 0.01, seed = 3 } }\n",
        )
        .unwrap();
        let s = Scenario::load(&path).unwrap();
        assert_eq!(s.operator_force.at(2.5), 2.5);
        let (lo, hi) = s.delay_m2s.profile.bounds_s();
        assert!((lo - 0.09).abs() < 1e-15 && (hi - 0.31).abs() < 1e-15, "{lo} {hi}");
    }
}
