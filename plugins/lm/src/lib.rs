//! Levenberg-Marquardt after Moré, "The Levenberg-Marquardt algorithm: implementation and theory"
//! (LNM 630, 1978): each step solves (J^T J + lambda D) dx = -J^T r, with D the running maximum of
//! diag(J^T J) (Moré's scaling, which makes lambda independent of parameter units). lambda adapts
//! by the gain ratio of actual to predicted cost reduction (Nielsen's rule, floored at 1/10). All work happens in the
//! caller's [`Workspace`]: a solve allocates nothing.

use magtrack_core::catalog::{KeyInfo, PluginKind};
use magtrack_core::error::positive;
use magtrack_core::linalg::{dim, normal_equations, spd_solve};
use magtrack_core::solver::{
    decrement_converged, first_evaluation, gradient_converged, step_converged, sum_of_squares,
    ZERO_COST,
};
use magtrack_core::{Invalid, Problem, SolveReport, Solver, Termination, Workspace};
use serde::{Deserialize, Serialize};

/// Link anchor: `magtrack::plugins::link` references it so that a binary keeps this crate and its
/// plugin registrations. Never inlined, so the reference reaches this crate.
#[inline(never)]
pub fn link() {}

#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LevenbergMarquardt {
    /// Initial damping relative to diag(J^T J); 0.01 as in the seed study.
    #[serde(default = "defaults::lambda0")]
    pub lambda0: f64,
    #[serde(default = "defaults::max_iterations")]
    pub max_iterations: u32,
    /// Stop when an accepted step reduces the cost by less than this fraction.
    #[serde(default = "defaults::ftol")]
    pub ftol: f64,
    /// Stop when the step is smaller than this fraction of the parameter norm.
    #[serde(default = "defaults::xtol")]
    pub xtol: f64,
    /// Stop when the cosine between the residual and every Jacobian column is below this.
    #[serde(default = "defaults::gtol")]
    pub gtol: f64,
}

mod defaults {
    pub fn lambda0() -> f64 {
        0.01
    }
    pub fn max_iterations() -> u32 {
        100
    }
    pub fn ftol() -> f64 {
        1e-12
    }
    pub fn xtol() -> f64 {
        1e-10
    }
    pub fn gtol() -> f64 {
        1e-10
    }
}

impl Default for LevenbergMarquardt {
    fn default() -> Self {
        LevenbergMarquardt {
            lambda0: defaults::lambda0(),
            max_iterations: defaults::max_iterations(),
            ftol: defaults::ftol(),
            xtol: defaults::xtol(),
            gtol: defaults::gtol(),
        }
    }
}

magtrack_core::register_plugin! {
    kind: PluginKind::Solver,
    name: "levenberg-marquardt",
    summary: "Levenberg-Marquardt after More (1978): scaled adaptive damping, allocation-free",
    keys: &[
        KeyInfo { name: "lambda0", kind: "number", default: "0.01", doc: "initial damping, relative to diag(J^T J)" },
        KeyInfo { name: "max_iterations", kind: "integer", default: "100", doc: "iteration limit" },
        KeyInfo { name: "ftol", kind: "number", default: "1e-12", doc: "relative cost reduction test" },
        KeyInfo { name: "xtol", kind: "number", default: "1e-10", doc: "relative step test" },
        KeyInfo { name: "gtol", kind: "number", default: "1e-10", doc: "gradient (cosine) test" },
    ],
    example: "lambda0 = 0.01",
}

/// Damping beyond which no descent step exists at machine precision.
const MAX_LAMBDA: f64 = 1e16;
#[typetag::serde(name = "levenberg-marquardt")]
impl Solver for LevenbergMarquardt {
    fn solve(&self, problem: &mut dyn Problem, x: &mut [f64], ws: &mut Workspace) -> SolveReport {
        // One body, specialised by the compiler for the common parameter counts.
        match problem.num_params() {
            3 => self.solve_n::<3>(problem, x, ws),
            5 => self.solve_n::<5>(problem, x, ws),
            6 => self.solve_n::<6>(problem, x, ws),
            _ => self.solve_n::<0>(problem, x, ws),
        }
    }

    fn validate(&self) -> Result<(), Invalid> {
        let positive = |key: &str, v: f64| positive(key, Some(v));
        positive("lambda0", self.lambda0)?;
        positive("ftol", self.ftol)?;
        positive("xtol", self.xtol)?;
        positive("gtol", self.gtol)?;
        if self.max_iterations == 0 {
            return Err(Invalid::new("max_iterations", 0, "must be at least 1"));
        }
        Ok(())
    }
}

impl LevenbergMarquardt {
    #[inline(always)]
    fn solve_n<const N: usize>(
        &self,
        problem: &mut dyn Problem,
        x: &mut [f64],
        ws: &mut Workspace,
    ) -> SolveReport {
        let n = dim::<N>(problem.num_params());
        let mut cost = match first_evaluation(problem, x, ws) {
            Ok(cost) => cost,
            Err(failed) => return failed,
        };
        let mut report = SolveReport {
            cost,
            iterations: 0,
            evaluations: 1,
            termination: Termination::MaxIterations,
            has_covariance: false,
        };
        ws.scale.fill(0.0);
        let mut lambda = self.lambda0;
        let mut nu = 2.0;
        let mut termination = Termination::MaxIterations;
        // Whether ws.normal holds J^T J at the final x (it then serves the covariance).
        let mut normal_current = false;

        'outer: while report.iterations < self.max_iterations {
            report.iterations += 1;
            normal_equations(&ws.jac, &ws.r, n, &mut ws.normal, &mut ws.gradient);
            for i in 0..n {
                let d = ws.normal[i * n + i];
                if !d.is_finite() {
                    termination = Termination::NumericalFailure;
                    break 'outer;
                }
                ws.scale[i] = ws.scale[i].max(d);
            }
            if cost <= ZERO_COST {
                termination = Termination::ConvergedZeroResidual;
                normal_current = true;
                break;
            }
            if gradient_converged(&ws.normal, &ws.gradient, cost, n, self.gtol) {
                termination = Termination::ConvergedGradient;
                normal_current = true;
                break;
            }
            loop {
                // The damped system (A + lambda D) dx = -g, A + lambda D formed in ws.factor.
                ws.factor.copy_from_slice(&ws.normal);
                for i in 0..n {
                    ws.factor[i * n + i] += lambda * ws.scale[i].max(f64::MIN_POSITIVE);
                }
                for i in 0..n {
                    ws.step[i] = -ws.gradient[i];
                }
                if !spd_solve(&ws.factor, n, &mut ws.covariance, &mut ws.step) {
                    lambda *= nu;
                    nu *= 2.0;
                    if lambda > MAX_LAMBDA {
                        termination = Termination::NumericalFailure;
                        break 'outer;
                    }
                    continue;
                }
                if step_converged(&ws.step, x, self.xtol) {
                    // No step this small can change the estimate: stop without evaluating it.
                    termination = Termination::ConvergedStep;
                    normal_current = true;
                    break 'outer;
                }
                // Reduction predicted by the linear model: -(2 g.dx + dx^T A dx).
                let mut predicted = 0.0;
                for i in 0..n {
                    let mut a_dx = 0.0;
                    for k in 0..n {
                        a_dx += ws.normal[i * n + k] * ws.step[k];
                    }
                    predicted -= ws.step[i] * (2.0 * ws.gradient[i] + a_dx);
                }
                // A damped step predicts less than the undamped one: only when even it predicts
                // almost nothing is the Gauss-Newton step worth solving for, to stop here.
                if predicted <= self.ftol * cost {
                    for i in 0..n {
                        ws.x_trial[i] = -ws.gradient[i];
                    }
                    if spd_solve(&ws.normal, n, &mut ws.covariance, &mut ws.x_trial)
                        && decrement_converged(&ws.gradient[..n], &ws.x_trial[..n], cost, self.ftol)
                    {
                        termination = Termination::ConvergedCost;
                        normal_current = true;
                        break 'outer;
                    }
                }
                // Slices of length n keep the compile-time N of the specialised bodies.
                for ((trial, xi), step) in
                    ws.x_trial[..n].iter_mut().zip(&x[..n]).zip(&ws.step[..n])
                {
                    *trial = xi + step;
                }
                report.evaluations += 1;
                let ok = problem.evaluate(&ws.x_trial, &mut ws.r_trial, Some(&mut ws.jac_trial));
                let trial_cost = if ok {
                    sum_of_squares(&ws.r_trial)
                } else {
                    f64::INFINITY
                };
                let actual = cost - trial_cost;
                if trial_cost.is_finite() && actual > 0.0 {
                    let rho = if predicted > 0.0 {
                        actual / predicted
                    } else {
                        1.0
                    };
                    x.copy_from_slice(&ws.x_trial);
                    std::mem::swap(&mut ws.r, &mut ws.r_trial);
                    std::mem::swap(&mut ws.jac, &mut ws.jac_trial);
                    let previous = cost;
                    cost = trial_cost;
                    // Nielsen's rule, floored at Marquardt's factor 1/10 so that near-quadratic
                    // steps shed the damping quickly.
                    lambda *= (1.0 - (2.0 * rho - 1.0).powi(3)).max(0.1);
                    nu = 2.0;
                    if actual <= self.ftol * previous {
                        termination = Termination::ConvergedCost;
                        break 'outer;
                    }
                    break;
                }
                lambda *= nu;
                nu *= 2.0;
                if lambda > MAX_LAMBDA {
                    termination = Termination::Diverged;
                    break 'outer;
                }
            }
        }
        report.cost = cost;
        report.has_covariance = if normal_current {
            ws.covariance_from_normal()
        } else {
            ws.compute_covariance()
        };
        // A minimum where J^T J is singular does not determine the parameters.
        report.termination = if termination.is_success() && !report.has_covariance {
            Termination::NumericalFailure
        } else {
            termination
        };
        report
    }
}
