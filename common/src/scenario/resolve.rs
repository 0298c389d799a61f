//! The phases of [`Scenario::from_spec`]: each checks one part of the file and returns
//! it resolved, or the first value it refuses.

use super::check::Checker;
use super::*;
use crate::plant::arm::TwoLinkArm;
use crate::plant::ArmSetup;
use crate::sample::MAX_JOINTS;
use crate::scheme::UnknownScheme;
use crate::setup::JointSetup;
use std::collections::BTreeMap;

/// `[delay]` resolved: the bound, each direction's channel delay and the estimate.
struct Delays {
    bound_s: f64,
    m2s: ChannelDelay,
    s2m: ChannelDelay,
    estimate: DelayEstimate,
}

impl Scenario {
    /// The phases, in the order their errors take precedence: the schemes' tables, the
    /// models and the initial state, the delays, the signals and the remaining
    /// sections, the timing, `[ros2_watch]`.
    pub(super) fn resolve(spec: ScenarioSpec, c: &Checker, name: &str) -> Result<Self, FieldError> {
        check_schemes(&spec.schemes)?;
        let count = joint_count(&spec)?;
        let mut joints = Vec::with_capacity(count);
        let mut limits = spec.limits.validate()?;
        for k in 1..=count {
            let (joint, side_limits) = c.joint(&spec, k).map_err(|e| match k {
                1 => e,
                _ => FieldError::new(format!("joint.{k}.{}", e.field), e.problem),
            })?;
            if k > 1 {
                limits.master.push(side_limits.master[0]);
                limits.slave.push(side_limits.slave[0]);
            }
            joints.push(joint);
        }
        let master_arm = c.arm("master", &spec.master.arm, count)?;
        let slave_arm = c.arm("slave", &spec.slave.arm, count)?;
        let Delays { bound_s, m2s, s2m, estimate } = c.delays(&spec.delay)?;
        let mut scenario = Self {
            name: name.to_string(),
            joints,
            master_arm,
            slave_arm,
            delay_m2s: m2s,
            delay_s2m: s2m,
            estimate,
            delay_bound_s: bound_s,
            schemes: Scheme::select(&spec.scheme).map_err(|e| FieldError::new("scheme", e.to_string()))?,
            duration_s: 0.0,
            step_ns: 0,
            limits,
            impairments: c.channel(&spec.channel)?,
            loss_seed: spec.channel.seed,
            master_plant: c.plant("master", &spec.master.plant, count)?,
            slave_plant: c.plant("slave", &spec.slave.plant, count)?,
            spec: spec.clone(),
        };
        scenario.set_timing(spec.duration_s, spec.step_s)?;
        check_ros2_watch(&spec.ros2_watch)?;
        Ok(scenario)
    }
}

/// `joints`, from 1 to [`MAX_JOINTS`], and a `[joint.<k>]` table only for a joint the
/// scenario has (`k` from 2 to `joints`).
fn joint_count(spec: &ScenarioSpec) -> Result<usize, FieldError> {
    let count = spec.joints as usize;
    if !(1..=MAX_JOINTS).contains(&count) {
        return Err(FieldError::new("joints", format!("must be 1 to {MAX_JOINTS}, got {count}")));
    }
    for key in spec.joint.keys() {
        let ok = key.parse::<usize>().is_ok_and(|k| (2..=count).contains(&k) && *key == k.to_string());
        if !ok {
            let why = match count {
                1 => "the scenario has one joint (joints = 1): there is no joint to change".to_string(),
                _ => format!(
                    "names no joint: tables go from [joint.2] to [joint.{count}] (joint 1 is [master], [slave], ...)"
                ),
            };
            return Err(FieldError::new(format!("joint.{key}"), why));
        }
    }
    Ok(count)
}

/// Joint `k`'s sections as written: joint 1's with what `[joint.<k>]` changes.
fn joint_spec(spec: &ScenarioSpec, k: usize) -> ScenarioSpec {
    let mut out = spec.clone();
    let Some(j) = spec.joint.get(&k.to_string()) else { return out };
    fn set<T: Clone>(to: &mut T, from: &Option<T>) {
        if let Some(v) = from {
            *to = v.clone();
        }
    }
    let (m, s, o, e, l) = (&mut out.master, &mut out.slave, &mut out.operator, &mut out.environment, &mut out.limits);
    let (jm, js, jo, je, jl) = (&j.master, &j.slave, &j.operator, &j.environment, &j.limits);
    for (to, from) in [(&mut m.Mm, jm.Mm), (&mut m.Bm, jm.Bm), (&mut m.Km, jm.Km), (&mut m.alpha, jm.alpha)] {
        set(to, &from);
    }
    for (to, from) in [(&mut m.beta, jm.beta), (&mut m.x0, jm.x0), (&mut m.v0, jm.v0)] {
        set(to, &from);
    }
    for (to, from) in [(&mut s.Ms, js.Ms), (&mut s.Bs, js.Bs), (&mut s.Ks, js.Ks), (&mut s.kf, js.kf)] {
        set(to, &from);
    }
    for (to, from) in [(&mut s.Bw, js.Bw), (&mut s.Kw, js.Kw), (&mut s.x0, js.x0), (&mut s.v0, js.v0)] {
        set(to, &from);
    }
    for (to, from) in [(&mut o.Mhd, jo.Mhd), (&mut o.Bhd, jo.Bhd), (&mut o.Khd, jo.Khd), (&mut o.Mhn, jo.Mhn)] {
        set(to, &from);
    }
    for (to, from) in [(&mut o.Bhn, jo.Bhn), (&mut o.Khn, jo.Khn)] {
        set(to, &from);
    }
    set(&mut o.force, &jo.force);
    set(&mut o.disturbance, &jo.disturbance);
    *e = e.with(je);
    for (to, from) in [(&mut l.position_rad, jl.position_rad), (&mut l.velocity_rad_s, jl.velocity_rad_s)] {
        set(to, &from);
    }
    for (to, from) in [(&mut l.force_n, jl.force_n), (&mut l.acceleration_rad_s2, jl.acceleration_rad_s2)] {
        set(to, &from);
    }
    set(&mut l.master, &jl.master);
    set(&mut l.slave, &jl.slave);
    out
}

/// `[schemes.<name>]`: each names a registered scheme and holds parameters both of its
/// laws accept.
fn check_schemes(schemes: &BTreeMap<String, toml::Table>) -> Result<(), FieldError> {
    for (name, table) in schemes {
        let scheme: Scheme =
            name.parse().map_err(|e: UnknownScheme| FieldError::new(format!("schemes.{name}"), e.to_string()))?;
        scheme.check_params(table)?;
    }
    Ok(())
}

/// The closed loops of the master (7), the slave (9) and the operator's impedance
/// filter, each refused unless stable.
fn stable_models(params: &Params) -> Result<Models, FieldError> {
    let models = Models::new(params);
    check_stable("master", "master closed loop (7), Am,", &models.am)?;
    check_stable("slave", "slave closed loop (9), As,", &models.a_s)?;
    let op_char = nalgebra::Matrix2::new(0.0, 1.0, -models.operator.kh, -models.operator.bh);
    check_stable("operator", "operator impedance denominator Mhd s^2 + Bhd s + Khd", &op_char)?;
    Ok(models)
}

/// `[ros2_watch]`: a ROS 2 domain and a publishing period of at least one step.
fn check_ros2_watch(w: &Ros2WatchSpec) -> Result<(), FieldError> {
    if w.domain_id > 232 {
        return Err(FieldError::new("ros2_watch.domain_id", format!("must be 0..=232, got {}", w.domain_id)));
    }
    if w.every == 0 {
        return Err(FieldError::new("ros2_watch.every", "must be at least 1 (a message every that many steps)"));
    }
    Ok(())
}

impl Checker<'_> {
    /// Joint `k` (from 1): its models, initial state and signals, and its limits (the
    /// error's field as for joint 1, without the `joint.<k>.` prefix).
    fn joint(&self, spec: &ScenarioSpec, k: usize) -> Result<(JointSetup, crate::gate::Limits), FieldError> {
        let spec = joint_spec(spec, k);
        let params = self.params(&spec)?;
        let initial = self.initial(&spec.master, &spec.slave)?;
        let models = stable_models(&params)?;
        let (o, e) = (&spec.operator, &spec.environment);
        let joint = JointSetup {
            environment: self.environment(e, &params)?,
            models,
            xm0: initial.xm,
            vm0: initial.vm,
            xs0: initial.xs,
            vs0: initial.vs,
            operator_force: self.signal("operator.force", &o.force)?,
            operator_disturbance: self.signal("operator.disturbance", &o.disturbance)?,
            environment_disturbance: self.signal("environment.disturbance", &e.disturbance)?,
        };
        Ok((joint, spec.limits.validate()?))
    }

    /// `[<side>.arm]`, for a side of two joints: every link parameter valid, the
    /// model's mass error above -1.
    fn arm(&self, side: &str, spec: &Option<ArmSpec>, joints: usize) -> Result<Option<ArmSetup>, FieldError> {
        let Some(a) = spec else { return Ok(None) };
        if joints != 2 {
            return Err(FieldError::new(
                format!("{side}.arm"),
                format!("a two-link arm needs joints = 2, got {joints}"),
            ));
        }
        let arm = TwoLinkArm {
            m1: a.m1,
            m2: a.m2,
            l1: a.l1,
            l2: a.l2,
            lc1: a.lc1,
            lc2: a.lc2,
            i1: a.i1,
            i2: a.i2,
            gravity: a.gravity_m_s2,
        };
        arm.check().map_err(|(field, why)| {
            let field = if field == "gravity" { "gravity_m_s2" } else { field };
            FieldError::new(format!("{side}.arm.{field}"), why)
        })?;
        let mass_error = self.finite(&format!("{side}.arm.mass_error"), a.mass_error)?;
        if mass_error <= -1.0 {
            return Err(FieldError::new(
                format!("{side}.arm.mass_error"),
                format!("must be above -1, got {mass_error}"),
            ));
        }
        Ok(Some(ArmSetup { arm, mass_error }))
    }

    /// The model's parameters from `[master]`, `[slave]`, `[operator]` and
    /// `[environment]`: masses and `delta` positive, everything finite.
    fn params(&self, spec: &ScenarioSpec) -> Result<Params, FieldError> {
        let (m, s, o, e) = (&spec.master, &spec.slave, &spec.operator, &spec.environment);
        Ok(Params {
            mm: self.positive("master.Mm", m.Mm)?,
            bm: self.finite("master.Bm", m.Bm)?,
            km: self.finite("master.Km", m.Km)?,
            alpha: self.finite("master.alpha", m.alpha)?,
            beta: self.finite("master.beta", m.beta)?,
            ms: self.positive("slave.Ms", s.Ms)?,
            bs: self.finite("slave.Bs", s.Bs)?,
            ks: self.finite("slave.Ks", s.Ks)?,
            kf: self.finite("slave.kf", s.kf)?,
            bw: self.finite("slave.Bw", s.Bw)?,
            kw: self.finite("slave.Kw", s.Kw)?,
            mhd: self.positive("operator.Mhd", o.Mhd)?,
            bhd: self.finite("operator.Bhd", o.Bhd)?,
            khd: self.finite("operator.Khd", o.Khd)?,
            mhn: self.finite("operator.Mhn", o.Mhn)?,
            bhn: self.finite("operator.Bhn", o.Bhn)?,
            khn: self.finite("operator.Khn", o.Khn)?,
            sigma1: self.finite("environment.sigma1", e.sigma1)?,
            delta: self.positive("environment.delta", e.delta)?,
            f_n: self.finite("environment.fn", e.f_n)?,
        })
    }

    /// Both plants' initial position and velocity, finite.
    fn initial(&self, m: &MasterSpec, s: &SlaveSpec) -> Result<TargetPoint, FieldError> {
        Ok(TargetPoint {
            xm: self.finite("master.x0", m.x0)?,
            vm: self.finite("master.v0", m.v0)?,
            xs: self.finite("slave.x0", s.x0)?,
            vs: self.finite("slave.v0", s.v0)?,
        })
    }

    /// `[delay]`: a positive bound, both directions' profiles within it, and the
    /// estimate.
    fn delays(&self, d: &DelaySection) -> Result<Delays, FieldError> {
        let bound_s = self.positive("delay.bound_s", d.bound_s)?;
        let m2s = ChannelDelay::new(self.delay("delay.m2s", &d.m2s, bound_s, Some(d.convention))?, d.convention);
        let s2m = ChannelDelay::new(self.delay("delay.s2m", &d.s2m, bound_s, Some(d.convention))?, d.convention);
        let estimate = self.estimate(d, bound_s, &m2s, &s2m)?;
        Ok(Delays { bound_s, m2s, s2m, estimate })
    }

    /// The delay estimate `d.estimate` names, with the keys only it uses: a trend's
    /// window no longer than the bound, a profile's profile within it.
    fn estimate(
        &self,
        d: &DelaySection,
        bound_s: f64,
        m2s: &ChannelDelay,
        s2m: &ChannelDelay,
    ) -> Result<DelayEstimate, FieldError> {
        if d.trend_window_s.is_some() && d.estimate != EstimateMode::PerDirectionTrend {
            return Err(FieldError::new(
                "delay.trend_window_s",
                "is only used with estimate = \"per-direction-trend\"",
            ));
        }
        Ok(match (d.estimate, &d.estimate_profile) {
            (EstimateMode::Measured, None) => DelayEstimate::Measured,
            (EstimateMode::PerDirection, None) => DelayEstimate::PerDirection,
            (EstimateMode::PerDirectionTrend, None) => {
                let w = self.positive("delay.trend_window_s", d.trend_window_s.unwrap_or(DEFAULT_TREND_WINDOW_S))?;
                if w > bound_s {
                    let why = format!("{w} s is longer than delay.bound_s = {bound_s} s");
                    return Err(FieldError::new("delay.trend_window_s", why));
                }
                DelayEstimate::PerDirectionTrend { window_ns: (w * 1e9).round() as i64 }
            }
            (EstimateMode::Oracle, None) => DelayEstimate::Oracle { m2s: m2s.clone(), s2m: s2m.clone() },
            (EstimateMode::Profile, Some(p)) => {
                DelayEstimate::Profile(self.delay("delay.estimate_profile", p, bound_s, None)?)
            }
            (EstimateMode::Profile, None) => {
                return Err(FieldError::new("delay.estimate_profile", "is required with estimate = \"profile\""))
            }
            (_, Some(_)) => {
                return Err(FieldError::new("delay.estimate_profile", "is only used with estimate = \"profile\""))
            }
        })
    }
}
