//! The predictor pair of Sec. III.C (docs/model.md, section 4): one predictor of the master's
//! closed loop (7) and one of the slave's (9). Each side integrates one copy of the pair;
//! both copies run this same function, so that identical inputs give bit-identical states.

use crate::model::Models;
use nalgebra::{Vector2, Vector4};

/// What a predictor pair needs from outside its own state, held over one step.
/// `*_d` are the received-or-own signals standing for `x(t - T)`, `*_h` the pair's own
/// predictions looked up at `t - That`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PredictorInputs {
    /// `xs(t - T)`.
    pub xs_d: f64,
    /// `xm(t - T)`.
    pub xm_d: f64,
    /// `Fhext(t - T)`.
    pub fhext_d: f64,
    /// `xshat(t - That)`.
    pub xshat_h: f64,
    /// `xmhat(t - That)`.
    pub xmhat_h: f64,
    /// `atan(vs(t-T)/delta) - atan(vshat(t-That)/delta)`: the held part of `Fnm`,
    /// computed once per step rather than in every RK4 stage.
    pub fnm_held: f64,
    /// `atan(vshat(t-That)/delta)`, the second term of `fnm_held`: also the master's
    /// `Fehat(t - That)`.
    pub atan_vshat_h: f64,
}

/// The delayed signals of both sides as one side sees them: received ones from the
/// freshest sample, own ones from its history (the table of docs/model.md, section 4).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DelayedSignals {
    pub xs: f64,
    pub vs: f64,
    pub xm: f64,
    pub fhext: f64,
}

/// The pair's own predictions at `t - That`, from the side's history.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DelayedPredictions {
    pub xshat: f64,
    pub vshat: f64,
    pub xmhat: f64,
}

impl PredictorInputs {
    /// Collects the held inputs of one step.
    pub fn new(models: &Models, d: DelayedSignals, p: DelayedPredictions) -> Self {
        let delta = models.params.delta;
        let atan_vshat_h = (p.vshat / delta).atan();
        Self {
            xs_d: d.xs,
            xm_d: d.xm,
            fhext_d: d.fhext,
            xshat_h: p.xshat,
            xmhat_h: p.xmhat,
            fnm_held: (d.vs / delta).atan() - atan_vshat_h,
            atan_vshat_h,
        }
    }
}

/// The right-hand sides of both predictors and the predicted velocities read from them.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PredictorRates {
    pub dzm: Vector4<f64>,
    pub dzs: Vector2<f64>,
    /// `vmhat = d/dt zmhat4`, the 4th row of `dzm`.
    pub vmhat: f64,
    /// `vshat = d/dt zshat2`, the 2nd row of `dzs`.
    pub vshat: f64,
    /// `Fehat = friction(vshat)` (eq. 3 at the predicted velocity), from the same `atan`.
    pub fehat: f64,
}

/// `zmhat' = Am zmhat + bm usm + bf Fhext(t-T) + bnm Fnm` and
/// `zshat' = As zshat + bs uss + bns atan(vshat/delta)`.
#[inline(always)]
pub fn predictor_rates(m: &Models, zm: &Vector4<f64>, zs: &Vector2<f64>, u: &PredictorInputs) -> PredictorRates {
    let delta = m.params.delta;
    let xmhat = zm[3];
    let xshat = zs[1];
    let uss = xmhat + u.xm_d - u.xmhat_h;
    let as_zs = m.a_s * zs;
    // bns[1] = 0 by construction (constant numerator), so vshat does not depend on itself.
    let vshat = as_zs[1] + m.b_s[1] * uss;
    let atan_vshat = (vshat / delta).atan();
    let dzs = Vector2::new(as_zs[0] + m.b_s[0] * uss + m.bns[0] * atan_vshat, vshat);
    let usm = xshat + u.xs_d - u.xshat_h;
    let fnm = atan_vshat + u.fnm_held;
    let dzm = m.am * zm + m.bm * usm + m.bf * u.fhext_d + m.bnm * fnm;
    let fehat = m.params.sigma1 * vshat + m.params.f_n * atan_vshat;
    PredictorRates { dzm, dzs, vmhat: dzm[3], vshat, fehat }
}
