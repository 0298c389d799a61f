//! The paper's analysis of one scenario's models: what `teleop analyze` reports.

use super::{eigenvalues, hinf_norm, passivity, AnalysisError, Complex, FrequencyGrid, HinfNorm, Passivity};
use crate::model::Models;
use nalgebra::{DMatrix, DVector};

/// Everything `teleop analyze` reports for one set of models.
#[derive(Debug, Clone)]
pub struct Report {
    pub eig_am: Vec<Complex<f64>>,
    pub eig_as: Vec<Complex<f64>>,
    /// gamma_min of LMI (10): `||(sI - Am)^-1 bf||inf`, full state out (Theorem 1).
    pub gamma_master: HinfNorm,
    /// gamma_min of LMI (12): `||(sI - As)^-1 bns||inf`, full state out (Theorem 2).
    pub gamma_slave: HinfNorm,
    /// The same norms with only the position `c z` as output, for comparison.
    pub gamma_master_position: HinfNorm,
    pub gamma_slave_position: HinfNorm,
    pub passivity: Passivity,
}

fn dynamic<const R: usize, const C: usize>(m: &nalgebra::SMatrix<f64, R, C>) -> DMatrix<f64> {
    DMatrix::from_iterator(R, C, m.iter().copied())
}

fn last_row(n: usize) -> DMatrix<f64> {
    DMatrix::from_fn(1, n, |_, j| if j + 1 == n { 1.0 } else { 0.0 })
}

/// Eigenvalues, gamma_min of (10) and (12), and the passivity test on `grid`.
pub fn report(m: &Models, grid: &FrequencyGrid) -> Result<Report, AnalysisError> {
    let (am, a_s) = (dynamic(&m.am), dynamic(&m.a_s));
    let bf = DVector::from_column_slice(m.bf.as_slice());
    let bns = DVector::from_column_slice(m.bns.as_slice());
    Ok(Report {
        eig_am: eigenvalues(&am),
        eig_as: eigenvalues(&a_s),
        gamma_master: hinf_norm(&am, &bf, &DMatrix::identity(4, 4))?,
        gamma_slave: hinf_norm(&a_s, &bns, &DMatrix::identity(2, 2))?,
        gamma_master_position: hinf_norm(&am, &bf, &last_row(4))?,
        gamma_slave_position: hinf_norm(&a_s, &bns, &last_row(2))?,
        passivity: passivity(&m.params, grid),
    })
}
