//! One RK4 step of a side, and of both sides stage by stage ([`rk4_pair`]), with the
//! ways a stage's law rates are computed ([`StageRates`]).

use super::StageReport;
use crate::law::{Integrable, Law, Output, Stage, Twinned};
use crate::model::Models;
use crate::sample::PerJoint;
use std::cell::Cell;

/// A side's rates at a stage: the plants' and the laws' derivatives of every joint, and
/// each joint's report.
#[derive(Debug, Clone)]
pub(super) struct Rates<X, Z> {
    pub(super) dx: X,
    pub(super) dz: Z,
    pub(super) report: PerJoint<StageReport>,
}

/// What one RK4 step of a side gives: the plants' and the laws' next states and what the
/// rates reported at the first stage.
#[derive(Debug, Clone)]
pub(super) struct Integrated<X, Z> {
    pub(super) x: X,
    pub(super) z: Z,
    pub(super) first: PerJoint<StageReport>,
}

/// The three times an RK4 step from `t` evaluates its rates at: `t`, `t + h/2`, `t + h`.
/// Signals of time are computed once per time ([`rk4`]'s stages 2 and 3 share one).
#[inline(always)]
pub(super) fn stage_times(t: f64, h: f64) -> [f64; 3] {
    [t, t + 0.5 * h, t + h]
}

/// How a stage's law rates of joint `j` are computed: by the law alone ([`Alone`]), or,
/// in a [`super::TwinPair`], with the part both sides compute alike ([`Twinned::Part`])
/// passed from the master's stage ([`Give`]) to the slave's same stage ([`Take`]), a
/// part per joint; [`rk4_pair`] evaluates the master's stage first.
pub(super) trait StageRates<L: Law>: Copy {
    fn rates(self, j: usize, law: &L, m: &Models, stage: &Stage, z: &L::State, held: &L::Held) -> Output<L::State>;
}

/// The law computes its rates itself.
#[derive(Debug, Clone, Copy)]
pub(super) struct Alone;

impl<L: Law> StageRates<L> for Alone {
    #[inline(always)]
    fn rates(self, _: usize, law: &L, m: &Models, stage: &Stage, z: &L::State, held: &L::Held) -> Output<L::State> {
        law.rates(m, stage, z, held)
    }
}

/// The law computes its rates and leaves each joint's shared part for the other side.
#[derive(Clone, Copy)]
pub(super) struct Give<'a, P>(pub(super) &'a [Cell<Option<P>>]);

impl<L: Twinned> StageRates<L> for Give<'_, L::Part> {
    #[inline(always)]
    fn rates(self, j: usize, law: &L, m: &Models, stage: &Stage, z: &L::State, held: &L::Held) -> Output<L::State> {
        let (out, part) = law.rates_twin(m, stage, z, held, None);
        self.0[j].set(Some(part));
        out
    }
}

/// The law takes each joint's shared part the other side left.
#[derive(Clone, Copy)]
pub(super) struct Take<'a, P>(pub(super) &'a [Cell<Option<P>>]);

impl<L: Twinned> StageRates<L> for Take<'_, L::Part> {
    #[inline(always)]
    fn rates(self, j: usize, law: &L, m: &Models, stage: &Stage, z: &L::State, held: &L::Held) -> Output<L::State> {
        law.rates_twin(m, stage, z, held, self.0[j].get().as_ref()).0
    }
}

/// The right-hand side `(x, z)' = f(i, t, x, z)` of a side's step, with what it
/// reports besides the derivatives; `i` is the index of the stage's time in
/// [`stage_times`], `t` that time. A trait rather than a closure, so that its stages
/// are inlined into [`rk4`] and [`rk4_pair`].
pub(super) trait Rhs<X, Z> {
    fn at(&self, i: usize, t: f64, x: &X, z: &Z) -> Rates<X, Z>;
}

/// One RK4 step of `f` from `(x, z)` at `t`, returning the new states and what `f`
/// reported at the first stage (the values at the step's start time).
#[inline(always)]
pub(super) fn rk4<X: Integrable, Z: Integrable>(x: &X, z: &Z, t: f64, h: f64, f: &impl Rhs<X, Z>) -> Integrated<X, Z> {
    let half = 0.5 * h;
    let [t0, t1, t2] = stage_times(t, h);
    let Rates { dx: k1, dz: l1, report } = f.at(0, t0, x, z);
    let Rates { dx: k2, dz: l2, .. } = f.at(1, t1, &x.stage(&k1, half), &z.stage(&l1, half));
    let Rates { dx: k3, dz: l3, .. } = f.at(1, t1, &x.stage(&k2, half), &z.stage(&l2, half));
    let Rates { dx: k4, dz: l4, .. } = f.at(2, t2, &x.stage(&k3, h), &z.stage(&l3, h));
    let h6 = h / 6.0;
    Integrated { x: x.update([&k1, &k2, &k3, &k4], h6), z: z.update([&l1, &l2, &l3, &l4], h6), first: report }
}

/// One side of an [`rk4_pair`] step: its plant's and its law's states at the step's
/// start, its step (s) and its right-hand side.
pub(super) struct Leg<'a, X, Z, F> {
    pub(super) x: &'a X,
    pub(super) z: &'a Z,
    pub(super) h: f64,
    pub(super) f: &'a F,
}

/// [`rk4`] of two independent systems `(x, z)` and `(y, w)` from the same `t` (each with
/// its own step), stage by stage: the same arithmetic as two calls, each stage of one
/// beside the other's, so that the processor overlaps their dependency chains.
#[inline(always)]
pub(super) fn rk4_pair<X: Integrable, Z: Integrable, Y: Integrable, W: Integrable>(
    Leg { x, z, h: hx, f }: Leg<X, Z, impl Rhs<X, Z>>,
    Leg { x: y, z: w, h: hy, f: g }: Leg<Y, W, impl Rhs<Y, W>>,
    t: f64,
) -> (Integrated<X, Z>, Integrated<Y, W>) {
    let (fx, gx) = (0.5 * hx, 0.5 * hy);
    let ([t0, t1, t2], [u0, u1, u2]) = (stage_times(t, hx), stage_times(t, hy));
    let Rates { dx: k1, dz: l1, report: first_x } = f.at(0, t0, x, z);
    let Rates { dx: m1, dz: n1, report: first_y } = g.at(0, u0, y, w);
    let Rates { dx: k2, dz: l2, .. } = f.at(1, t1, &x.stage(&k1, fx), &z.stage(&l1, fx));
    let Rates { dx: m2, dz: n2, .. } = g.at(1, u1, &y.stage(&m1, gx), &w.stage(&n1, gx));
    let Rates { dx: k3, dz: l3, .. } = f.at(1, t1, &x.stage(&k2, fx), &z.stage(&l2, fx));
    let Rates { dx: m3, dz: n3, .. } = g.at(1, u1, &y.stage(&m2, gx), &w.stage(&n2, gx));
    let Rates { dx: k4, dz: l4, .. } = f.at(2, t2, &x.stage(&k3, hx), &z.stage(&l3, hx));
    let Rates { dx: m4, dz: n4, .. } = g.at(2, u2, &y.stage(&m3, hy), &w.stage(&n3, hy));
    let (hx6, hy6) = (hx / 6.0, hy / 6.0);
    (
        Integrated { x: x.update([&k1, &k2, &k3, &k4], hx6), z: z.update([&l1, &l2, &l3, &l4], hx6), first: first_x },
        Integrated { x: y.update([&m1, &m2, &m3, &m4], hy6), z: w.update([&n1, &n2, &n3, &n4], hy6), first: first_y },
    )
}
