//! The paper's comparison: the same impedance controllers fed with the delayed signals
//! as they arrive, no prediction and no correction. Nothing of its own to integrate,
//! record or align.

use crate::law::{Law, NoParams, Output, Port, Predicted, Stage, StepInputs};
use crate::model::Models;
use crate::setup::NodeSetup;
use nalgebra::SVector;

type Nothing = SVector<f64, 0>;

/// `um` of eq. (5) with the received environment force.
#[derive(Debug, Clone)]
pub struct MasterLaw;

/// `us` of eq. (5) with the received master position and velocity.
#[derive(Debug, Clone)]
pub struct SlaveLaw;

macro_rules! stateless {
    ($law:ty, $held:ty, |$i:ident| $hold:expr, |$p:ident, $s:ident, $h:ident| $u:expr, $port:expr) => {
        impl Law for $law {
            type Params = NoParams;
            type State = Nothing;
            type Held = $held;
            const ALIGNS: bool = false;

            fn new(_: &NodeSetup, _: NoParams) -> (Self, Nothing) {
                (Self, Nothing::zeros())
            }
            fn hold(&self, _: &Nothing, $i: &StepInputs) -> $held {
                $hold
            }
            #[inline]
            fn rates(&self, m: &Models, $s: &Stage, _: &Nothing, $h: &$held) -> Output<Nothing> {
                let $p = &m.params;
                Output { u: $u, dz: Nothing::zeros(), predicted: Predicted::NONE, port: $port }
            }
            without_predictions!();
        }
    };
}

// The master displays `beta Fe(t-T)`; the slave is commanded `vm(t-T)` and returns `Fe`.
stateless!(
    MasterLaw,
    f64,
    |i| i.received.force,
    |p, s, fe_r| { -p.alpha * s.own.force - p.bm * s.own.v - p.km * s.own.x + p.beta * *fe_r },
    Port { v: s.own.v, f: p.beta * *fe_r }
);

stateless!(
    SlaveLaw,
    (f64, f64),
    |i| (i.received.x, i.received.v),
    |p, s, r| { (1.0 - p.kf) * s.own.force - p.bs * s.own.v - p.ks * s.own.x + p.bw * r.1 + p.kw * r.0 },
    Port { v: r.1, f: s.own.force }
);
