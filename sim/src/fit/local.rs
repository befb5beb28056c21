//! The fit near its optimum: the residuals' Jacobian, a Levenberg–Marquardt polish of where
//! CMA-ES stopped, and each parameter's standard error.

use nalgebra::{DMatrix, DVector};

use super::{Fitter, problem};
use crate::SimError;

/// The central differences' step, in optimiser coordinates.
const H: f64 = 0.1;

impl Fitter {
    /// The residuals at `x` and their Jacobian by central differences (2 replays per
    /// coordinate, in parallel).
    fn jacobian(&self, x: &[f64]) -> Result<(Vec<f64>, DMatrix<f64>), SimError> {
        let n = x.len();
        let residuals = |x: &[f64]| -> Result<Vec<f64>, SimError> {
            let (windows, predicted) = self.predict(x, false)?;
            let total = problem::total(&windows, &predicted);
            Ok(problem::residuals(&windows, &predicted, &total))
        };
        let r0 = residuals(x)?;
        let shifted: Vec<Result<(Vec<f64>, Vec<f64>), SimError>> = std::thread::scope(|s| {
            let handles: Vec<_> = (0..n)
                .map(|j| {
                    let residuals = &residuals;
                    s.spawn(move || {
                        let mut up = x.to_vec();
                        let mut down = x.to_vec();
                        up[j] += H;
                        down[j] -= H;
                        Ok((residuals(&up)?, residuals(&down)?))
                    })
                })
                .collect();
            handles.into_iter().map(|h| h.join().unwrap_or_else(|_| Err(SimError::Snapshot("a fit thread panicked".into())))).collect()
        });
        let mut jac = DMatrix::<f64>::zeros(r0.len(), n);
        for (j, pair) in shifted.into_iter().enumerate() {
            let (up, down) = pair?;
            for k in 0..r0.len() {
                jac[(k, j)] = (up[k] - down[k]) / (2.0 * H);
            }
        }
        Ok((r0, jac))
    }

    /// Up to `steps` Levenberg–Marquardt steps from `x` (each kept only if it lowers the
    /// objective); the point reached and the replays made. CMA-ES's step shrinks slowly along
    /// the valleys of ten parameters; the residuals' Gauss–Newton model walks down them.
    pub(super) fn polish(&self, x: &[f64], steps: usize) -> Result<(Vec<f64>, usize), SimError> {
        let (mut x, mut f) = (x.to_vec(), self.objective(x));
        let (mut lambda, mut replays) = (1e-2, 1);
        for _ in 0..steps {
            let (r, jac) = self.jacobian(&x)?;
            replays += 1 + 2 * x.len();
            let (jtj, g) = (jac.transpose() * &jac, jac.transpose() * DVector::from_column_slice(&r));
            let mut improved = false;
            for _ in 0..4 {
                let mut a = jtj.clone();
                for k in 0..a.nrows() {
                    a[(k, k)] += lambda * jtj[(k, k)].max(1e-9);
                }
                let Some(delta) = a.lu().solve(&-&g) else { break };
                let candidate: Vec<f64> = x.iter().zip(delta.iter()).map(|(xi, d)| xi + d.clamp(-0.3, 0.3)).collect();
                let fc = self.objective(&candidate);
                replays += 1;
                if fc < f {
                    (x, f, improved) = (candidate, fc, true);
                    lambda /= 3.0;
                    break;
                }
                lambda *= 10.0;
            }
            if !improved {
                break;
            }
        }
        Ok((x, replays))
    }

    /// One standard error per coordinate at `x`, from the residuals' Jacobian by central
    /// differences (a parameter that changes no residual has none: infinite).
    pub(super) fn standard_errors(&self, x: &[f64]) -> Result<Vec<f64>, SimError> {
        let n = x.len();
        let (r0, jac) = self.jacobian(x)?;
        // Window-clustered (sandwich) covariance H⁻¹ (Σ_w g_w g_wᵀ) H⁻¹, g_w = J_wᵀ r_w: errors
        // within a window are correlated in any way (the gait's contacts, the jitter's
        // transients), windows are independent.
        let informative: Vec<usize> = (0..n).filter(|&j| jac.column(j).norm() > 1e-9).collect();
        let sub = jac.select_columns(&informative);
        let mut meat = DMatrix::<f64>::zeros(informative.len(), informative.len());
        let mut row = 0;
        for w in self.selected(false) {
            let len = w.rows.len().saturating_sub(problem::SETTLE_STEPS) * problem::RESIDUALS_PER_ROW;
            let g = sub.rows(row, len).transpose() * DVector::from_column_slice(&r0[row..row + len]);
            meat += &g * g.transpose();
            row += len;
        }
        let mut out = vec![f64::INFINITY; n];
        if let Some(inverse) = (sub.transpose() * &sub).try_inverse() {
            let cov = &inverse * meat * &inverse;
            for (k, &j) in informative.iter().enumerate() {
                let s = cov[(k, k)].max(0.0).sqrt();
                out[j] = if s.is_finite() { s } else { f64::INFINITY };
            }
        }
        Ok(out)
    }
}
