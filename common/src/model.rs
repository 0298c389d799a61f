//! The physical models (docs/model.md, sections 1-3): parameters, the operator filter, the
//! environment, and the closed-loop models in observable canonical form that the
//! predictors integrate. Every matrix is computed from the parameters.

use nalgebra::{Matrix2, Matrix4, Vector2, Vector4};

/// The physical and controller parameters of Section V. Field names are the paper's
/// symbols; defaults are the paper's values.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Params {
    /// Master actuator inertia `Mm` (eq. 1) and target impedance `Ym = 1/(Mm s^2 + Bm s + Km)`.
    pub mm: f64,
    /// Master damping `Bm` (eq. 5).
    pub bm: f64,
    /// Master stiffness `Km` (eq. 5; "Khm" in the paper).
    pub km: f64,
    /// Operator force scaling `alpha` (eq. 5).
    pub alpha: f64,
    /// Force reflection gain `beta = N(s)` (eq. 5).
    pub beta: f64,
    /// Slave actuator inertia `Ms` (eq. 1).
    pub ms: f64,
    /// Slave damping `Bs` (eq. 5).
    pub bs: f64,
    /// Slave stiffness `Ks` (eq. 5).
    pub ks: f64,
    /// Environment force scaling `kf` (eq. 5).
    pub kf: f64,
    /// Position coupling `W(s) = Bw s + Kw` (eq. 5).
    pub bw: f64,
    pub kw: f64,
    /// Operator impedance `Gh = (Mhn s^2 + Bhn s + Khn) / (Mhd s^2 + Bhd s + Khd)` (eq. 2).
    pub mhd: f64,
    pub bhd: f64,
    pub khd: f64,
    pub mhn: f64,
    pub bhn: f64,
    pub khn: f64,
    /// Tyre friction `Fe = sigma1 vs + fn atan(vs / delta)` (eq. 3).
    pub sigma1: f64,
    pub delta: f64,
    pub f_n: f64,
}

impl Default for Params {
    fn default() -> Self {
        Self {
            mm: 0.03,
            bm: 0.5,
            km: 2.0,
            alpha: 0.5,
            beta: 1.0,
            ms: 0.04,
            bs: 0.5,
            ks: 4.0,
            kf: 2.0,
            bw: 0.2,
            kw: 0.5,
            mhd: 1.0,
            bhd: 3.0,
            khd: 1.0,
            mhn: 0.5,
            bhn: 0.5,
            khn: 1.0,
            sigma1: 0.2,
            delta: 0.1,
            f_n: 0.1,
        }
    }
}

impl Params {
    /// The environment's friction force (eq. 3) at slave velocity `vs`.
    #[inline]
    pub fn friction(&self, vs: f64) -> f64 {
        self.sigma1 * vs + self.f_n * (vs / self.delta).atan()
    }
}

/// The operator's biproper impedance realised as `d + (n1 s + n0)/(s^2 + bh s + kh)`:
/// a 2-state filter `w1' = w2, w2' = -kh w1 - bh w2 + xm` with output `n0 w1 + n1 w2`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OperatorFilter {
    pub d: f64,
    pub bh: f64,
    pub kh: f64,
    pub n1: f64,
    pub n0: f64,
}

impl OperatorFilter {
    /// docs/model.md, section 1.
    pub fn new(p: &Params) -> Self {
        let d = p.mhn / p.mhd;
        let bh = p.bhd / p.mhd;
        let kh = p.khd / p.mhd;
        Self { d, bh, kh, n1: p.bhn / p.mhd - d * bh, n0: p.khn / p.mhd - d * kh }
    }

    /// `Gh xm` given the filter state `w` and the master position.
    #[inline]
    pub fn output(&self, w: [f64; 2], xm: f64) -> f64 {
        self.d * xm + self.n0 * w[0] + self.n1 * w[1]
    }

    /// `w'` given the filter state and the master position.
    #[inline]
    pub fn derivative(&self, w: [f64; 2], xm: f64) -> [f64; 2] {
        [w[1], -self.kh * w[0] - self.bh * w[1] + xm]
    }
}

/// A real polynomial, coefficients in ascending powers: `c[0] + c[1] s + ...`.
#[derive(Debug, Clone, PartialEq)]
pub struct Poly(pub Vec<f64>);

impl Poly {
    fn mul(&self, other: &Poly) -> Poly {
        let mut c = vec![0.0; self.0.len() + other.0.len() - 1];
        for (i, a) in self.0.iter().enumerate() {
            for (j, b) in other.0.iter().enumerate() {
                c[i + j] += a * b;
            }
        }
        Poly(c)
    }

    fn add_scaled(&self, k: f64, other: &Poly) -> Poly {
        let n = self.0.len().max(other.0.len());
        Poly((0..n).map(|i| self.0.get(i).unwrap_or(&0.0) + k * other.0.get(i).unwrap_or(&0.0)).collect())
    }

    fn scale(&self, k: f64) -> Poly {
        Poly(self.0.iter().map(|c| k * c).collect())
    }

    /// The coefficient of `s^i` (0 beyond the stored degree).
    fn coef(&self, i: usize) -> f64 {
        self.0.get(i).copied().unwrap_or(0.0)
    }
}

/// Observable canonical form (docs/model.md, section 3) of `num(s)/den(s)` with `deg den = N`:
/// monic `A` with the negated denominator in the last column, `b` = the numerator's
/// coefficients divided by the leading one, output = the last state.
fn canonical_a<const N: usize>(den: &Poly) -> nalgebra::SMatrix<f64, N, N> {
    let lead = den.coef(N);
    let mut a = nalgebra::SMatrix::<f64, N, N>::zeros();
    for i in 0..N {
        a[(i, N - 1)] = -den.coef(i) / lead;
        if i > 0 {
            a[(i, i - 1)] = 1.0;
        }
    }
    a
}

fn canonical_b<const N: usize>(den: &Poly, num: &Poly) -> nalgebra::SVector<f64, N> {
    debug_assert!(num.0.len() <= N, "numerator must be strictly proper");
    let lead = den.coef(N);
    nalgebra::SVector::<f64, N>::from_fn(|i, _| num.coef(i) / lead)
}

/// The closed-loop models of eqs. (6)-(9) used by the four predictors.
#[derive(Debug, Clone, PartialEq)]
pub struct Models {
    pub params: Params,
    pub operator: OperatorFilter,
    /// Master closed loop (7): `zm' = Am zm + bm usm + bf Fhext + bnm Fnm`, `xm = zm4`.
    pub am: Matrix4<f64>,
    pub bm: Vector4<f64>,
    pub bf: Vector4<f64>,
    pub bnm: Vector4<f64>,
    /// Slave closed loop (9): `zs' = As zs + bs uss + bns Fns`, `xs = zs2`.
    pub a_s: Matrix2<f64>,
    pub b_s: Vector2<f64>,
    pub bns: Vector2<f64>,
    /// Denominators before normalisation, ascending powers.
    pub master_den: Poly,
    pub slave_den: Poly,
}

impl Models {
    /// Builds the canonical models from the parameters (eqs. 6 and 8).
    pub fn new(p: &Params) -> Self {
        let dh = Poly(vec![p.khd, p.bhd, p.mhd]);
        let nh = Poly(vec![p.khn, p.bhn, p.mhn]);
        let pm = Poly(vec![p.km, p.bm, p.mm]);
        let master_den = pm.mul(&dh).add_scaled(-(1.0 - p.alpha), &nh);
        let num_usm = Poly(vec![0.0, 1.0]).mul(&dh).scale(p.beta * p.sigma1);
        let num_f = dh.scale(1.0 - p.alpha);
        let num_nm = dh.scale(p.beta * p.f_n);
        let slave_den = Poly(vec![p.ks, p.bs + p.kf * p.sigma1, p.ms]);
        let num_uss = Poly(vec![p.kw, p.bw]);
        let num_ns = Poly(vec![-p.kf * p.f_n]);
        Self {
            params: *p,
            operator: OperatorFilter::new(p),
            am: canonical_a::<4>(&master_den),
            bm: canonical_b::<4>(&master_den, &num_usm),
            bf: canonical_b::<4>(&master_den, &num_f),
            bnm: canonical_b::<4>(&master_den, &num_nm),
            a_s: canonical_a::<2>(&slave_den),
            b_s: canonical_b::<2>(&slave_den, &num_uss),
            bns: canonical_b::<2>(&slave_den, &num_ns),
            master_den,
            slave_den,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Complex, SMatrix, SVector};

    fn transfer<const N: usize>(a: &SMatrix<f64, N, N>, b: &SVector<f64, N>, s: Complex<f64>) -> Complex<f64> {
        let m = nalgebra::DMatrix::<Complex<f64>>::from_fn(
            N,
            N,
            |i, j| if i == j { s } else { Complex::new(0.0, 0.0) } - a[(i, j)],
        );
        let rhs = nalgebra::DVector::<Complex<f64>>::from_fn(N, |i, _| Complex::new(b[i], 0.0));
        m.lu().solve(&rhs).unwrap()[N - 1]
    }

    #[test]
    fn master_denominator_is_the_papers() {
        let m = Models::new(&Params::default());
        let want = [1.5, 6.25, 3.28, 0.59, 0.03];
        assert_eq!(m.master_den.0.len(), 5);
        for (got, want) in m.master_den.0.iter().zip(want) {
            assert!((got - want).abs() < 1e-12, "{:?}", m.master_den);
        }
        let s = &m.slave_den.0;
        assert!((s[0] - 4.0).abs() < 1e-15 && (s[1] - 0.9).abs() < 1e-15 && (s[2] - 0.04).abs() < 1e-15);
    }

    #[test]
    fn operator_filter_realises_gh() {
        let p = Params::default();
        let f = OperatorFilter::new(&p);
        // By hand: d = 0.5, bh = 3, kh = 1, n1 = 0.5 - 1.5 = -1, n0 = 1 - 0.5 = 0.5.
        assert_eq!((f.d, f.bh, f.kh, f.n1, f.n0), (0.5, 3.0, 1.0, -1.0, 0.5));
        for w in [0.1, 1.0, 7.0] {
            let s = Complex::new(0.0, w);
            let gh = (s * s * p.mhn + s * p.bhn + p.khn) / (s * s * p.mhd + s * p.bhd + p.khd);
            let realised = f.d + (s * f.n1 + f.n0) / (s * s + s * f.bh + f.kh);
            assert!((gh - realised).norm() < 1e-14);
        }
    }

    /// The physical loops, written from eqs. (1)-(3) and (5) directly with rational
    /// functions evaluated at s, against c (sI - A)^-1 b of the canonical models.
    #[test]
    fn canonical_models_match_physical_loops() {
        let p = Params { alpha: 0.3, sigma1: 0.35, kf: 1.5, ..Params::default() };
        let m = Models::new(&p);
        for w in [0.05, 0.7, 1.0, 3.0, 20.0, 150.0] {
            let s = Complex::new(0.0, w);
            let gh = (s * s * p.mhn + s * p.bhn + p.khn) / (s * s * p.mhd + s * p.bhd + p.khd);
            // Mm s^2 xm = um + Fh, um = -alpha Fh - Bm s xm - Km xm + beta (sigma1 s usm + fn Fnm)
            let master = s * s * p.mm + s * p.bm + p.km - gh * (1.0 - p.alpha);
            let cases = [
                (&m.bf, (1.0 - p.alpha) / master),
                (&m.bm, s * p.beta * p.sigma1 / master),
                (&m.bnm, p.beta * p.f_n / master),
            ];
            for (b, physical) in cases {
                let canonical = transfer(&m.am, b, s);
                assert!((canonical - physical).norm() < 1e-9 * physical.norm(), "w={w}: {canonical} vs {physical}");
            }
            // Ms s^2 xs = us - Fe, us = (1-kf) Fe - Bs s xs - Ks xs + W uss, Fe = sigma1 s xs + fn Fns
            let slave = s * s * p.ms + s * p.bs + p.ks + s * p.kf * p.sigma1;
            let cases = [(&m.b_s, (s * p.bw + p.kw) / slave), (&m.bns, -p.kf * p.f_n / slave)];
            for (b, physical) in cases {
                let canonical = transfer(&m.a_s, b, s);
                assert!((canonical - physical).norm() < 1e-9 * physical.norm(), "w={w}: {canonical} vs {physical}");
            }
        }
    }

    #[test]
    fn structural_zeros_that_remove_the_algebraic_loop() {
        let m = Models::new(&Params::default());
        assert_eq!(m.bf[3], 0.0);
        assert_eq!(m.bnm[3], 0.0);
        assert_eq!(m.bns[1], 0.0);
    }
}
