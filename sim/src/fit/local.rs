//! The fit near its optimum: the residuals' Jacobian, a Levenberg–Marquardt polish of where
//! CMA-ES stopped, and each parameter's standard error.

use nalgebra::{DMatrix, DVector};

use super::problem::{self, ErrorSums};
use super::{Fitter, in_parallel};
use crate::SimError;

/// The central differences' step, in optimiser coordinates.
const H: f64 = 0.1;

/// The residuals at a point, their Jacobian there, and the held-out windows' errors there.
pub(super) struct Jacobian {
    residuals: Vec<f64>,
    jac: DMatrix<f64>,
    pub held_out: ErrorSums,
}

impl Fitter {
    /// The residuals at `x` and their Jacobian by central differences: 1 + 2 replays per
    /// coordinate, all at once.
    fn jacobian(&self, x: &[f64]) -> Result<Jacobian, SimError> {
        let n = x.len();
        let shifted = |j: usize, by: f64| {
            let mut p = x.to_vec();
            p[j] += by;
            p
        };
        let points: Vec<Vec<f64>> = std::iter::once(x.to_vec()).chain((0..n).flat_map(|j| [shifted(j, H), shifted(j, -H)])).collect();
        let replays = in_parallel(&points, |p| -> Result<(Vec<f64>, ErrorSums), SimError> {
            let (fitted, held_out) = self.replay(p)?;
            let (windows, predicted): (Vec<_>, Vec<_>) = fitted.into_iter().unzip();
            let total = problem::total(&windows, &predicted);
            Ok((problem::residuals(&windows, &predicted, &total), held_out))
        });
        let mut replays = replays.into_iter();
        let (r0, held_out) = replays.next().expect("the centre is replayed")?;
        let mut jac = DMatrix::<f64>::zeros(r0.len(), n);
        for j in 0..n {
            let (up, _) = replays.next().expect("each coordinate is replayed up")?;
            let (down, _) = replays.next().expect("each coordinate is replayed down")?;
            for k in 0..r0.len() {
                jac[(k, j)] = (up[k] - down[k]) / (2.0 * H);
            }
        }
        Ok(Jacobian { residuals: r0, jac, held_out })
    }

    /// Up to `steps` Levenberg–Marquardt steps from `x` (its objective `f`; each step kept only
    /// if it lowers the objective). Returns the point reached, its objective, the replays made,
    /// and the Jacobian there when the last step computed it. CMA-ES's step shrinks slowly along
    /// the valleys of ten parameters; the residuals' Gauss–Newton model walks down them.
    pub(super) fn polish(&self, x: &[f64], f: f64, steps: usize) -> Result<(Vec<f64>, f64, usize, Option<Jacobian>), SimError> {
        let (mut x, mut f) = (x.to_vec(), f);
        let (mut lambda, mut replays) = (1e-2, 0);
        for _ in 0..steps {
            let at_x = self.jacobian(&x)?;
            replays += 1 + 2 * x.len();
            let (jtj, g) = (at_x.jac.transpose() * &at_x.jac, at_x.jac.transpose() * DVector::from_column_slice(&at_x.residuals));
            let step = |x: &[f64], lambda: f64| -> Option<Vec<f64>> {
                let mut a = jtj.clone();
                for k in 0..a.nrows() {
                    a[(k, k)] += lambda * jtj[(k, k)].max(1e-9);
                }
                let delta = a.lu().solve(&-&g)?;
                Some(x.iter().zip(delta.iter()).map(|(xi, d)| xi + d.clamp(-0.3, 0.3)).collect())
            };
            // Up to four damping factors, each ten times the last, the first that lowers the
            // objective kept. Two are replayed at once (both cores); the second counts only
            // where the first failed, so the steps taken are those of one try after another.
            let (mut tries, mut improved, mut solvable) = (0, false, true);
            while tries < 4 && solvable && !improved {
                let mut candidates = Vec::new();
                for k in 0..2.min(4 - tries) {
                    match step(&x, if k == 0 { lambda } else { lambda * 10.0 }) {
                        Some(c) => candidates.push(c),
                        None => break,
                    }
                }
                solvable = candidates.len() == 2.min(4 - tries);
                let values = in_parallel(&candidates, |c| self.objective(c));
                replays += candidates.len();
                for (c, fc) in candidates.into_iter().zip(values) {
                    tries += 1;
                    if fc < f {
                        (x, f, improved) = (c, fc, true);
                        lambda /= 3.0;
                        break;
                    }
                    lambda *= 10.0;
                }
            }
            if !improved {
                return Ok((x, f, replays, Some(at_x)));
            }
        }
        Ok((x, f, replays, None))
    }

    /// One standard error per coordinate at `x`, from the residuals' Jacobian there (`at_x`,
    /// or by central differences), and the held-out windows' errors at `x` (a parameter that
    /// changes no residual has no standard error: infinite).
    pub(super) fn standard_errors(&self, x: &[f64], at_x: Option<Jacobian>) -> Result<(Vec<f64>, ErrorSums), SimError> {
        let n = x.len();
        let Jacobian { residuals: r0, jac, held_out } = match at_x {
            Some(j) => j,
            None => self.jacobian(x)?,
        };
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
        Ok((out, held_out))
    }
}
