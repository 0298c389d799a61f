//! The paper's comparison: the same impedance controllers fed with the delayed signals
//! as they arrive, no prediction and no correction. Nothing of its own to integrate,
//! record or align.

use crate::law::{Aligning, Law, NoParams, Output, Port, Predicted, Predicting, Stage, StepInputs};
use crate::model::Models;
use crate::setup::{JointSetup, NodeSetup};
use nalgebra::SVector;

type Nothing = SVector<f64, 0>;

/// `um` of eq. (5) with the received environment force.
#[derive(Debug, Clone)]
pub struct MasterLaw;

/// `us` of eq. (5) with the received master position and velocity.
#[derive(Debug, Clone)]
pub struct SlaveLaw;

impl Law for MasterLaw {
    type Params = NoParams;
    type State = Nothing;
    /// The received environment force.
    type Held = f64;

    fn new(_: &NodeSetup, _: &JointSetup, _: NoParams) -> (Self, Nothing) {
        (Self, Nothing::zeros())
    }

    fn hold(&self, _: &Nothing, i: &StepInputs) -> f64 {
        i.received.force
    }

    /// The master displays `beta Fe(t-T)`.
    #[inline]
    fn rates(&self, m: &Models, s: &Stage, _: &Nothing, fe_r: &f64) -> Output<Nothing> {
        let p = &m.params;
        let u = -p.alpha * s.own.force - p.bm * s.own.v - p.km * s.own.x + p.beta * *fe_r;
        Output { u, dz: Nothing::zeros(), predicted: Predicted::NONE, port: Port { v: s.own.v, f: p.beta * *fe_r } }
    }
}

impl Law for SlaveLaw {
    type Params = NoParams;
    type State = Nothing;
    /// The received master position and velocity.
    type Held = (f64, f64);

    fn new(_: &NodeSetup, _: &JointSetup, _: NoParams) -> (Self, Nothing) {
        (Self, Nothing::zeros())
    }

    fn hold(&self, _: &Nothing, i: &StepInputs) -> (f64, f64) {
        (i.received.x, i.received.v)
    }

    /// The slave is commanded `vm(t-T)` and returns `Fe`.
    #[inline]
    fn rates(&self, m: &Models, s: &Stage, _: &Nothing, &(xm_r, vm_r): &(f64, f64)) -> Output<Nothing> {
        let p = &m.params;
        let u = (1.0 - p.kf) * s.own.force - p.bs * s.own.v - p.ks * s.own.x + p.bw * vm_r + p.kw * xm_r;
        Output { u, dz: Nothing::zeros(), predicted: Predicted::NONE, port: Port { v: vm_r, f: s.own.force } }
    }
}

// Nothing predicted, recorded or re-aligned.
impl Predicting for MasterLaw {}
impl Aligning for MasterLaw {}
impl Predicting for SlaveLaw {}
impl Aligning for SlaveLaw {}
