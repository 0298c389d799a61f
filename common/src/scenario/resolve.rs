//! The phases of [`Scenario::from_spec`]: each checks one part of the file and returns
//! it resolved, or the first value it refuses.

use super::check::Checker;
use super::*;
use crate::scheme::UnknownScheme;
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
        let params = c.params(&spec)?;
        let initial = c.initial(&spec.master, &spec.slave)?;
        let models = stable_models(&params)?;
        let Delays { bound_s, m2s, s2m, estimate } = c.delays(&spec.delay)?;
        let (o, e) = (&spec.operator, &spec.environment);
        let mut scenario = Self {
            name: name.to_string(),
            models,
            initial,
            operator_force: c.signal("operator.force", &o.force)?,
            operator_disturbance: c.signal("operator.disturbance", &o.disturbance)?,
            environment_disturbance: c.signal("environment.disturbance", &e.disturbance)?,
            delay_m2s: m2s,
            delay_s2m: s2m,
            estimate,
            delay_bound_s: bound_s,
            schemes: Scheme::select(&spec.scheme).map_err(|e| FieldError::new("scheme", e.to_string()))?,
            duration_s: 0.0,
            step_ns: 0,
            limits: spec.limits.validate()?,
            impairments: c.channel(&spec.channel)?,
            loss_seed: spec.channel.seed,
            master_plant: c.plant("master", &spec.master.plant)?,
            slave_plant: c.plant("slave", &spec.slave.plant)?,
            spec: spec.clone(),
        };
        scenario.set_timing(spec.duration_s, spec.step_s)?;
        check_ros2_watch(&spec.ros2_watch)?;
        Ok(scenario)
    }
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
