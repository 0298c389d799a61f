//! The paper's scheme, eq. (5): an impedance controller on each side fed by its copy of
//! the predictor pair ([`crate::predictor`]), plus the delayed correction terms
//! (docs/model.md, sections 4 and 5). Both sides integrate a copy
//! `(zmhat1..4, zshat1..2)`; the copies are re-aligned after outages ([`crate::align`]).

use super::{Law, NoParams, Output, Predicted, Predictions, SchemeKind, Stage, StepInputs};
use crate::history::History;
use crate::model::Models;
use crate::node::{lookup_time, NodeSetup};
use crate::predictor::{predictor_rates, DelayedPredictions, DelayedSignals, PredictorInputs};
use nalgebra::{SVector, Vector2, Vector4};

/// The proposed scheme.
#[derive(Debug)]
pub struct Proposed;

impl SchemeKind for Proposed {
    const NAME: &'static str = "proposed";
    type Master = MasterLaw;
    type Slave = SlaveLaw;
}

/// A copy of the predictor pair: `[zmhat1..4, zshat1..2]`.
pub type Copies = SVector<f64, 6>;
/// `zmhat4 = xmhat` and `zshat2 = xshat` in [`Copies`].
const XMHAT: usize = 3;
const XSHAT: usize = 5;

fn initial(setup: &NodeSetup) -> Copies {
    let mut z = Copies::zeros();
    z[XMHAT] = setup.xm0; // zmhat(0) = [0, 0, 0, xm(0)]
    z[XSHAT] = setup.xs0; // zshat(0) = [0, xs(0)]
    z
}

#[inline]
fn rates(m: &Models, z: &Copies, inputs: &PredictorInputs) -> crate::predictor::PredictorRates {
    let zm = Vector4::new(z[0], z[1], z[2], z[3]);
    let zs = Vector2::new(z[4], z[5]);
    predictor_rates(m, &zm, &zs, inputs)
}

fn derivative(r: &crate::predictor::PredictorRates) -> Copies {
    let mut dz = Copies::zeros();
    dz.fixed_rows_mut::<4>(0).copy_from(&r.dzm);
    dz.fixed_rows_mut::<2>(4).copy_from(&r.dzs);
    dz
}

/// Columns of the master's history of its predictions: `xmhat` (read at the m2s
/// delay), `xshat, vshat` (at the s2m delay).
const M_XMHAT: usize = 0;
const M_XSHAT: usize = 1;
const M_VSHAT: usize = 2;

/// The master's law: `um` of eq. (5) with the predicted environment force.
#[derive(Debug, Clone)]
pub struct MasterLaw {
    history: History<3>,
}

#[derive(Debug, Clone, Copy)]
pub struct MasterHeld {
    fe_r: f64,
    fehat_h: f64,
    predictor: PredictorInputs,
}

impl Law for MasterLaw {
    type Params = NoParams;
    type State = Copies;
    type Held = MasterHeld;
    const ALIGNS: bool = true;

    fn new(setup: &NodeSetup, _: NoParams) -> (Self, Copies) {
        let history = History::new([setup.xm0, setup.xs0, 0.0], setup.horizon_ns);
        (Self { history }, initial(setup))
    }

    fn hold(&self, _: &Copies, i: &StepInputs) -> MasterHeld {
        let hm = self.history.at(lookup_time(i.t_ns, i.used.m2s_ns));
        let hs = if i.used.m2s_ns == i.used.s2m_ns { hm } else { self.history.at(lookup_time(i.t_ns, i.used.s2m_ns)) };
        let (r, own) = (i.received, i.sent_delayed);
        MasterHeld {
            fe_r: r.force,
            fehat_h: i.models.params.friction(hs[M_VSHAT]),
            predictor: PredictorInputs::new(
                i.models,
                DelayedSignals { xs: r.x, vs: r.v, xm: own.x, fhext: own.force },
                DelayedPredictions { xshat: hs[M_XSHAT], vshat: hs[M_VSHAT], xmhat: hm[M_XMHAT] },
            ),
        }
    }

    #[inline]
    fn rates(&self, m: &Models, s: &Stage, z: &Copies, held: &MasterHeld) -> Output<Copies> {
        let p = &m.params;
        let r = rates(m, z, &held.predictor);
        let fehat = p.friction(r.vshat);
        let (xm, vm, fh) = (s.own.x, s.own.v, s.own.force);
        let u = -p.alpha * fh - p.bm * vm - p.km * xm + p.beta * fehat + p.beta * (held.fe_r - held.fehat_h);
        Output { u, dz: derivative(&r), predicted: Predicted { vmhat: r.vmhat, vshat: r.vshat } }
    }

    fn record(&mut self, t_ns: i64, z: &Copies, predicted: Predicted) {
        self.history.push(t_ns, [z[XMHAT], z[XSHAT], predicted.vshat]);
    }

    fn standing(&self) -> Predicted {
        // Standing still, the predictions have zero velocity, whatever the stale inputs
        // say: both sides record the same history.
        Predicted { vmhat: 0.0, vshat: 0.0 }
    }

    fn predictions(&self, z: &Copies, p: Predicted) -> Predictions {
        Predictions { xmhat: z[XMHAT], vmhat: p.vmhat, xshat: z[XSHAT], vshat: p.vshat }
    }

    fn words(&self, z: &Copies) -> [f64; 6] {
        (*z).into()
    }

    fn realign(&mut self, z: &mut Copies, words: &[f64; 6]) {
        *z = Copies::from(*words);
        self.history.fill(M_XMHAT, words[XMHAT]);
        self.history.fill(M_XSHAT, words[XSHAT]);
        self.history.fill(M_VSHAT, 0.0);
    }
}

/// Columns of the slave's history of its predictions: `xmhat, vmhat` (read at the m2s
/// delay), `xshat, vshat` (at the s2m delay).
const S_XMHAT: usize = 0;
const S_VMHAT: usize = 1;
const S_XSHAT: usize = 2;
const S_VSHAT: usize = 3;

/// The slave's law: `us` of eq. (5) tracking the predicted master.
#[derive(Debug, Clone)]
pub struct SlaveLaw {
    history: History<4>,
}

#[derive(Debug, Clone, Copy)]
pub struct SlaveHeld {
    xm_r: f64,
    vm_r: f64,
    xmhat_h: f64,
    vmhat_h: f64,
    predictor: PredictorInputs,
}

impl Law for SlaveLaw {
    type Params = NoParams;
    type State = Copies;
    type Held = SlaveHeld;
    const ALIGNS: bool = true;

    fn new(setup: &NodeSetup, _: NoParams) -> (Self, Copies) {
        let history = History::new([setup.xm0, 0.0, setup.xs0, 0.0], setup.horizon_ns);
        (Self { history }, initial(setup))
    }

    fn hold(&self, _: &Copies, i: &StepInputs) -> SlaveHeld {
        let hm = self.history.at(lookup_time(i.t_ns, i.used.m2s_ns));
        let hs = if i.used.m2s_ns == i.used.s2m_ns { hm } else { self.history.at(lookup_time(i.t_ns, i.used.s2m_ns)) };
        let (r, own) = (i.received, i.sent_delayed);
        SlaveHeld {
            xm_r: r.x,
            vm_r: r.v,
            xmhat_h: hm[S_XMHAT],
            vmhat_h: hm[S_VMHAT],
            predictor: PredictorInputs::new(
                i.models,
                DelayedSignals { xs: own.x, vs: own.v, xm: r.x, fhext: r.force },
                DelayedPredictions { xshat: hs[S_XSHAT], vshat: hs[S_VSHAT], xmhat: hm[S_XMHAT] },
            ),
        }
    }

    #[inline]
    fn rates(&self, m: &Models, s: &Stage, z: &Copies, held: &SlaveHeld) -> Output<Copies> {
        let p = &m.params;
        let r = rates(m, z, &held.predictor);
        let (xs, vs, fe) = (s.own.x, s.own.v, s.own.force);
        let u = (1.0 - p.kf) * fe - p.bs * vs - p.ks * xs
            + p.bw * r.vmhat
            + p.kw * z[XMHAT]
            + p.bw * (held.vm_r - held.vmhat_h)
            + p.kw * (held.xm_r - held.xmhat_h);
        Output { u, dz: derivative(&r), predicted: Predicted { vmhat: r.vmhat, vshat: r.vshat } }
    }

    fn record(&mut self, t_ns: i64, z: &Copies, predicted: Predicted) {
        self.history.push(t_ns, [z[XMHAT], predicted.vmhat, z[XSHAT], predicted.vshat]);
    }

    fn standing(&self) -> Predicted {
        Predicted { vmhat: 0.0, vshat: 0.0 }
    }

    fn predictions(&self, z: &Copies, p: Predicted) -> Predictions {
        Predictions { xmhat: z[XMHAT], vmhat: p.vmhat, xshat: z[XSHAT], vshat: p.vshat }
    }

    fn words(&self, z: &Copies) -> [f64; 6] {
        (*z).into()
    }

    fn realign(&mut self, z: &mut Copies, words: &[f64; 6]) {
        *z = Copies::from(*words);
        self.history.fill(S_XMHAT, words[XMHAT]);
        self.history.fill(S_VMHAT, 0.0);
        self.history.fill(S_XSHAT, words[XSHAT]);
        self.history.fill(S_VSHAT, 0.0);
    }
}
