//! The paper's scheme, eq. (5): an impedance controller on each side fed by its copy of
//! the predictor pair ([`crate::predictor`]), plus the delayed correction terms
//! (docs/model.md, sections 4 and 5). Both sides integrate a copy
//! `(zmhat1..4, zshat1..2)`; the copies are re-aligned after outages ([`crate::align`]).

use crate::history::History;
use crate::law::{Aligning, Law, NoParams, Output, Port, Predicted, Predicting, Predictions, Signals, Stage, StepInputs, Twinned};
use crate::model::Models;
use crate::role::Role;
use crate::predictor::{predictor_rates, DelayedPredictions, DelayedSignals, PredictorInputs, PredictorRates};
use crate::setup::{lookup_time, JointSetup, NodeSetup};
use nalgebra::{SVector, Vector2, Vector4};

/// A copy of the predictor pair: `[zmhat1..4, zshat1..2]`.
pub type Copies = SVector<f64, 6>;
/// `zmhat4 = xmhat` and `zshat2 = xshat` in [`Copies`].
const XMHAT: usize = 3;
const XSHAT: usize = 5;

fn initial(setup: &JointSetup) -> Copies {
    let mut z = Copies::zeros();
    z[XMHAT] = setup.xm0; // zmhat(0) = [0, 0, 0, xm(0)]
    z[XSHAT] = setup.xs0; // zshat(0) = [0, xs(0)]
    z
}

#[inline(always)]
fn rates(m: &Models, z: &Copies, inputs: &PredictorInputs) -> PredictorRates {
    let zm = Vector4::new(z[0], z[1], z[2], z[3]);
    let zs = Vector2::new(z[4], z[5]);
    predictor_rates(m, &zm, &zs, inputs)
}

fn derivative(r: &PredictorRates) -> Copies {
    let mut dz = Copies::zeros();
    dz.fixed_rows_mut::<4>(0).copy_from(&r.dzm);
    dz.fixed_rows_mut::<2>(4).copy_from(&r.dzs);
    dz
}

/// Columns of each side's history of its predictions: `xmhat, vmhat` (read at the m2s
/// delay), `xshat, vshat` (at the s2m delay). The master reads no `vmhat`.
const H_XMHAT: usize = 0;
const H_VMHAT: usize = 1;
const H_XSHAT: usize = 2;
const H_VSHAT: usize = 3;

/// One side's law of the proposed scheme: its copy of the predictor pair, the history of
/// its predictions, and the controller of that side ([`Controller`]).
#[derive(Debug, Clone)]
pub struct PredictiveLaw<C> {
    history: History<4>,
    controller: std::marker::PhantomData<C>,
}

/// The master's law: `um` of eq. (5) with the predicted environment force.
pub type MasterLaw = PredictiveLaw<MasterController>;
/// The slave's law: `us` of eq. (5) tracking the predicted master.
pub type SlaveLaw = PredictiveLaw<SlaveController>;

/// What differs between the two sides of the proposed scheme: what is held over a step
/// and the control law.
pub trait Controller: Clone + std::fmt::Debug + Send + 'static {
    /// The side it controls: the master's own delayed signals are the master's.
    const ROLE: Role;
    type Held: Copy;
    /// From the step's inputs, the predictions looked up at `t - That_m2s` (`hm`) and
    /// `t - That_s2m` (`hs`) and the predictor pair's held inputs made of them.
    fn hold(i: &StepInputs, hm: [f64; 4], hs: [f64; 4], p: &PredictorInputs) -> Self::Held;
    /// The control force at a stage, with the predictors' rates `r` there.
    fn control(m: &Models, s: &Stage, z: &Copies, r: &PredictorRates, held: &Self::Held) -> f64;
    /// The side's port at a stage: the force the master displays (`beta` times the
    /// corrected predicted `Fe`), or the slave's corrected predicted `vm` and its `Fe`.
    fn port(m: &Models, s: &Stage, r: &PredictorRates, held: &Self::Held) -> Port;
}

/// The predictor pair's delayed inputs from the master's and the slave's delayed
/// signals (one of them received, the other looked up in what this side sent) and the
/// history rows `hm`, `hs` of the predictions at the delayed times.
fn predictor_inputs(i: &StepInputs, hm: [f64; 4], hs: [f64; 4], master: Signals, slave: Signals) -> PredictorInputs {
    PredictorInputs::new(
        i.models,
        DelayedSignals { xs: slave.x, vs: slave.v, xm: master.x, fhext: master.force },
        DelayedPredictions { xshat: hs[H_XSHAT], vshat: hs[H_VSHAT], xmhat: hm[H_XMHAT] },
    )
}

/// `um` of eq. (5).
#[derive(Debug, Clone)]
pub struct MasterController;

#[derive(Debug, Clone, Copy)]
pub struct MasterHeld {
    fe_r: f64,
    fehat_h: f64,
}

impl Controller for MasterController {
    const ROLE: Role = Role::Master;
    type Held = MasterHeld;

    fn hold(i: &StepInputs, _: [f64; 4], hs: [f64; 4], pi: &PredictorInputs) -> MasterHeld {
        // `friction(hs[H_VSHAT])`, with the predictor's `atan` of the same velocity.
        let p = &i.models.params;
        MasterHeld { fe_r: i.received.force, fehat_h: p.sigma1 * hs[H_VSHAT] + p.f_n * pi.atan_vshat_h }
    }

    #[inline(always)]
    fn control(m: &Models, s: &Stage, _: &Copies, r: &PredictorRates, held: &MasterHeld) -> f64 {
        let p = &m.params;
        let (xm, vm, fh) = (s.own.x, s.own.v, s.own.force);
        -p.alpha * fh - p.bm * vm - p.km * xm + p.beta * r.fehat + p.beta * (held.fe_r - held.fehat_h)
    }

    #[inline(always)]
    fn port(m: &Models, s: &Stage, r: &PredictorRates, held: &MasterHeld) -> Port {
        let p = &m.params;
        Port { v: s.own.v, f: p.beta * r.fehat + p.beta * (held.fe_r - held.fehat_h) }
    }
}

/// `us` of eq. (5).
#[derive(Debug, Clone)]
pub struct SlaveController;

#[derive(Debug, Clone, Copy)]
pub struct SlaveHeld {
    xm_r: f64,
    vm_r: f64,
    xmhat_h: f64,
    vmhat_h: f64,
}

impl Controller for SlaveController {
    const ROLE: Role = Role::Slave;
    type Held = SlaveHeld;

    fn hold(i: &StepInputs, hm: [f64; 4], _: [f64; 4], _: &PredictorInputs) -> SlaveHeld {
        SlaveHeld {
            xm_r: i.received.x,
            vm_r: i.received.v,
            xmhat_h: hm[H_XMHAT],
            vmhat_h: hm[H_VMHAT],
        }
    }

    #[inline(always)]
    fn control(m: &Models, s: &Stage, z: &Copies, r: &PredictorRates, held: &SlaveHeld) -> f64 {
        let p = &m.params;
        let (xs, vs, fe) = (s.own.x, s.own.v, s.own.force);
        (1.0 - p.kf) * fe - p.bs * vs - p.ks * xs
            + p.bw * r.vmhat
            + p.kw * z[XMHAT]
            + p.bw * (held.vm_r - held.vmhat_h)
            + p.kw * (held.xm_r - held.xmhat_h)
    }

    #[inline(always)]
    fn port(_: &Models, s: &Stage, r: &PredictorRates, held: &SlaveHeld) -> Port {
        Port { v: r.vmhat + (held.vm_r - held.vmhat_h), f: s.own.force }
    }
}

impl<C: Controller> Law for PredictiveLaw<C> {
    type Params = NoParams;
    type State = Copies;
    type Held = (PredictorInputs, C::Held);

    fn new(setup: &NodeSetup, joint: &JointSetup, _: NoParams) -> (Self, Copies) {
        let history = History::new([joint.xm0, 0.0, joint.xs0, 0.0], setup.horizon_ns);
        (Self { history, controller: std::marker::PhantomData }, initial(joint))
    }

    fn hold(&self, _: &Copies, i: &StepInputs) -> Self::Held {
        let hm = self.history.at(lookup_time(i.t_ns, i.used.m2s_ns));
        let hs = if i.used.m2s_ns == i.used.s2m_ns { hm } else { self.history.at(lookup_time(i.t_ns, i.used.s2m_ns)) };
        let (master, slave) =
            if C::ROLE == Role::Master { (i.sent_delayed, i.received) } else { (i.received, i.sent_delayed) };
        let inputs = predictor_inputs(i, hm, hs, master, slave);
        let held = C::hold(i, hm, hs, &inputs);
        (inputs, held)
    }

    #[inline(always)]
    fn rates(&self, m: &Models, s: &Stage, z: &Copies, held: &Self::Held) -> Output<Copies> {
        self.rates_twin(m, s, z, held, None).0
    }

    fn words(&self, z: &Copies) -> [f64; 6] {
        (*z).into()
    }
}

impl<C: Controller> Predicting for PredictiveLaw<C> {
    fn record(&mut self, t_ns: i64, z: &Copies, predicted: Predicted) {
        self.history.push(t_ns, [z[XMHAT], predicted.vmhat, z[XSHAT], predicted.vshat]);
    }

    fn standing(&self) -> Predicted {
        // Standing still, the predictions have zero velocity, whatever the stale inputs
        // say: both sides record the same history.
        Predicted { vmhat: 0.0, vshat: 0.0 }
    }

    fn predictions(&self, z: &Copies, p: Predicted) -> Predictions {
        Predictions { xmhat: z[XMHAT], vmhat: p.vmhat, xshat: z[XSHAT], vshat: p.vshat }
    }
}

impl<C: Controller> Aligning for PredictiveLaw<C> {
    const ALIGNS: bool = true;

    fn realign(&mut self, z: &mut Copies, words: &[f64; 6]) {
        *z = Copies::from(*words);
        self.history.fill(H_XMHAT, words[XMHAT]);
        self.history.fill(H_VMHAT, 0.0);
        self.history.fill(H_XSHAT, words[XSHAT]);
        self.history.fill(H_VSHAT, 0.0);
    }
}

impl<C: Controller> Twinned for PredictiveLaw<C> {
    /// The predictor pair's rates: a function of the copy and its held inputs alone.
    type Part = PredictorRates;
    type Key = [u64; 13];

    fn twin_key(&self, z: &Copies, (inputs, _): &Self::Held) -> [u64; 13] {
        // Every input of `rates`, so that a field added to the inputs must be added here.
        let PredictorInputs { xs_d, xm_d, fhext_d, xshat_h, xmhat_h, fnm_held, atan_vshat_h } = *inputs;
        let held = [xs_d, xm_d, fhext_d, xshat_h, xmhat_h, fnm_held, atan_vshat_h];
        let mut key = [0; 13];
        key.iter_mut().zip(z.iter().chain(&held)).for_each(|(k, v)| *k = v.to_bits());
        key
    }

    #[inline(always)]
    fn rates_twin(
        &self,
        m: &Models,
        s: &Stage,
        z: &Copies,
        (inputs, held): &Self::Held,
        part: Option<&PredictorRates>,
    ) -> (Output<Copies>, PredictorRates) {
        let r = part.copied().unwrap_or_else(|| rates(m, z, inputs));
        let u = C::control(m, s, z, &r, held);
        let port = C::port(m, s, &r, held);
        (Output { u, dz: derivative(&r), predicted: Predicted { vmhat: r.vmhat, vshat: r.vshat }, port }, r)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scenario::Scenario;
    use crate::scheme::Scheme;

    /// A change in any input of the predictor pair's rates, state or held, changes the
    /// twin key (so the two sides share the rates only when every input is the same),
    /// and a sign of zero counts (`atan(-0) = -0`).
    #[test]
    fn every_input_of_the_predictor_rates_is_in_the_twin_key() {
        let setup = Scenario::paper().node_setup(Scheme::PROPOSED);
        let (law, z) = MasterLaw::new(&setup, setup.first(), NoParams::default());
        let inputs = PredictorInputs {
            xs_d: 0.1,
            xm_d: 0.2,
            fhext_d: 0.3,
            xshat_h: 0.4,
            xmhat_h: 0.5,
            fnm_held: 0.0,
            atan_vshat_h: 0.7,
        };
        let held = (inputs, MasterHeld { fe_r: 0.0, fehat_h: 0.0 });
        let key = law.twin_key(&z, &held);
        for k in 0..6 {
            let mut other = z;
            other[k] = f64::from_bits(other[k].to_bits() + 1); // the next value up
            assert_ne!(law.twin_key(&other, &held), key, "state {k}");
        }
        let changed: [fn(&mut PredictorInputs); 8] = [
            |i| i.xs_d += 1e-9,
            |i| i.xm_d += 1e-9,
            |i| i.fhext_d += 1e-9,
            |i| i.xshat_h += 1e-9,
            |i| i.xmhat_h += 1e-9,
            |i| i.fnm_held += 1e-9,
            |i| i.fnm_held = -0.0,
            |i| i.atan_vshat_h += 1e-9,
        ];
        for (n, change) in changed.iter().enumerate() {
            let mut other = held;
            change(&mut other.0);
            assert_ne!(law.twin_key(&z, &other), key, "input change {n}");
        }
        // What only the controller reads is not in it.
        let controller_only = (inputs, MasterHeld { fe_r: 1.0, fehat_h: 2.0 });
        assert_eq!(law.twin_key(&z, &controller_only), key);
    }
}
