//! Levenberg-Marquardt after Moré, "The Levenberg-Marquardt algorithm: implementation and theory"
//! (LNM 630, 1978): each step solves (J^T J + lambda D) dx = -J^T r, with D the running maximum of
//! diag(J^T J) (Moré's scaling, which makes lambda independent of parameter units). lambda adapts
//! by the gain ratio of actual to predicted cost reduction (Nielsen's rule, floored at 1/10). Each
//! instance owns its buffers (the core's [`NormalEquations`] and [`TrialPoint`], the damped system
//! and the scaling): a solve allocates nothing.

#![warn(missing_docs)]

use magtrack_core::catalog::{KeyInfo, PluginKind};
use magtrack_core::error::positive;
use magtrack_core::linalg::{dim, spd_solve};
use magtrack_core::solver_kit::{
    decrement_converged, gain_threshold, gradient_converged, step_converged, tolerances,
    NormalEquations, TrialPoint, ZERO_COST,
};
use magtrack_core::{Invalid, Problem, SolveReport, Solver, SolverInstance, Termination};
use serde::{Deserialize, Serialize};

/// Link anchor: `magtrack::plugins::link` references it so that a binary keeps this crate and its
/// plugin registrations. Never inlined, so the reference reaches this crate.
#[inline(never)]
pub fn link() {}

/// The Levenberg-Marquardt solver's options, as a rig's `[solver]` table gives them.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LevenbergMarquardt {
    /// Initial damping relative to diag(J^T J); 0.01 as in the seed study.
    #[serde(default = "defaults::lambda0")]
    pub lambda0: f64,
    /// Iterations at most; the solve reports `max_iterations` beyond.
    #[serde(default = "defaults::max_iterations")]
    pub max_iterations: u32,
    /// Stop when an accepted step reduces the cost by less than this fraction.
    #[serde(default = "tolerances::ftol")]
    pub ftol: f64,
    /// Stop when the step is smaller than this fraction of the parameter norm.
    #[serde(default = "tolerances::xtol")]
    pub xtol: f64,
    /// Stop when the cosine between the residual and every Jacobian column is below this.
    #[serde(default = "tolerances::gtol")]
    pub gtol: f64,
    /// For a whitened problem (its cost a chi-square): stop when the quadratic model has less
    /// than this chi-square left to gain, within sqrt(chi_square_tol) sigma of the minimum.
    #[serde(default = "tolerances::chi_square_tol")]
    pub chi_square_tol: f64,
}

mod defaults {
    pub fn lambda0() -> f64 {
        0.01
    }
    pub fn max_iterations() -> u32 {
        100
    }
}

impl Default for LevenbergMarquardt {
    fn default() -> Self {
        LevenbergMarquardt {
            lambda0: defaults::lambda0(),
            max_iterations: defaults::max_iterations(),
            ftol: tolerances::ftol(),
            xtol: tolerances::xtol(),
            gtol: tolerances::gtol(),
            chi_square_tol: tolerances::chi_square_tol(),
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
        tolerances::ftol_key("relative cost reduction test"),
        tolerances::XTOL_KEY,
        tolerances::GTOL_KEY,
        tolerances::CHI_SQUARE_TOL_KEY,
    ],
    example: "lambda0 = 0.01",
}

/// Damping beyond which no descent step exists at machine precision.
const MAX_LAMBDA: f64 = 1e16;

#[typetag::serde(name = "levenberg-marquardt")]
impl Solver for LevenbergMarquardt {
    fn instance(&self, n: usize, m_max: usize) -> Box<dyn SolverInstance> {
        Box::new(LmInstance {
            options: self.clone(),
            at: NormalEquations::new(n, m_max),
            trial: TrialPoint::new(n, m_max),
            damped: vec![0.0; n * n],
            scale: vec![0.0; n],
        })
    }

    fn validate(&self) -> Result<(), Invalid> {
        positive("lambda0", Some(self.lambda0))?;
        tolerances::check(self.ftol, self.xtol, self.gtol, self.chi_square_tol)?;
        if self.max_iterations == 0 {
            return Err(Invalid::new("max_iterations", 0, "must be at least 1"));
        }
        Ok(())
    }
}

/// A Levenberg-Marquardt solver at work: its options and every buffer a solve needs.
struct LmInstance {
    options: LevenbergMarquardt,
    /// The linearisation at the estimate.
    at: NormalEquations,
    trial: TrialPoint,
    /// The damped system A + lambda D.
    damped: Vec<f64>,
    /// D: the running maximum of diag(J^T J).
    scale: Vec<f64>,
}

impl SolverInstance for LmInstance {
    fn solve(&mut self, problem: &mut dyn Problem, x: &mut [f64]) -> SolveReport {
        // One body, specialised by the compiler for the common parameter counts.
        match problem.num_params() {
            3 => self.solve_n::<3>(problem, x),
            5 => self.solve_n::<5>(problem, x),
            6 => self.solve_n::<6>(problem, x),
            _ => self.solve_n::<0>(problem, x),
        }
    }

    fn covariance(&self) -> Option<&[f64]> {
        self.at.covariance()
    }
}

impl LmInstance {
    #[inline(always)]
    fn solve_n<const N: usize>(&mut self, problem: &mut dyn Problem, x: &mut [f64]) -> SolveReport {
        let n = dim::<N>(problem.num_params());
        let LmInstance {
            options,
            at,
            trial,
            damped,
            scale,
        } = self;
        let mut report = match at.start(problem, x) {
            Ok(report) => report,
            Err(failed) => return failed,
        };
        trial.fit(n, at.m());
        damped.resize(n * n, 0.0);
        scale.resize(n, 0.0);
        scale.fill(0.0);
        let floor = tolerances::chi_square_floor(problem, options.chi_square_tol);
        let mut cost = report.cost;
        let mut lambda = options.lambda0;
        let mut nu = 2.0;
        let mut termination = Termination::MaxIterations;

        // at.normal and at.gradient hold the normal equations at x throughout (formed with the
        // cost at every evaluation), so the covariance at the end comes from them.
        'outer: while report.iterations < options.max_iterations {
            report.iterations += 1;
            for i in 0..n {
                let d = at.normal[i * n + i];
                if !d.is_finite() {
                    termination = Termination::NumericalFailure;
                    break 'outer;
                }
                scale[i] = scale[i].max(d);
            }
            if cost <= ZERO_COST {
                termination = Termination::ConvergedZeroResidual;
                break;
            }
            if gradient_converged(&at.normal, &at.gradient, cost, n, options.gtol) {
                termination = Termination::ConvergedGradient;
                break;
            }
            loop {
                // The damped system (A + lambda D) dx = -g.
                damped.copy_from_slice(&at.normal[..n * n]);
                for i in 0..n {
                    damped[i * n + i] += lambda * scale[i].max(f64::MIN_POSITIVE);
                }
                for i in 0..n {
                    at.step[i] = -at.gradient[i];
                }
                if !spd_solve(&damped[..], n, &mut at.factor, &mut at.step) {
                    lambda *= nu;
                    nu *= 2.0;
                    if lambda > MAX_LAMBDA {
                        termination = Termination::NumericalFailure;
                        break 'outer;
                    }
                    continue;
                }
                if step_converged(&at.step, x, options.xtol) {
                    // No step this small can change the estimate: stop without evaluating it.
                    termination = Termination::ConvergedStep;
                    break 'outer;
                }
                // Reduction predicted by the linear model: -(2 g.dx + dx^T A dx).
                let mut predicted = 0.0;
                for i in 0..n {
                    let mut a_dx = 0.0;
                    for k in 0..n {
                        a_dx += at.normal[i * n + k] * at.step[k];
                    }
                    predicted -= at.step[i] * (2.0 * at.gradient[i] + a_dx);
                }
                // A damped step predicts less than the undamped one: only when even it predicts
                // almost nothing is the Gauss-Newton step worth solving for, to stop here.
                let threshold = gain_threshold(cost, options.ftol, floor);
                if predicted <= threshold {
                    for i in 0..n {
                        trial.x[i] = -at.gradient[i];
                    }
                    if spd_solve(&at.normal, n, &mut at.factor, &mut trial.x)
                        && decrement_converged(&at.gradient[..n], &trial.x[..n], threshold)
                    {
                        termination = Termination::ConvergedCost;
                        break 'outer;
                    }
                }
                // Slices of length n keep the compile-time N of the specialised bodies.
                report.evaluations += 1;
                let trial_cost = trial.evaluate(problem, &x[..n], &at.step[..n]);
                let actual = cost - trial_cost;
                if trial_cost.is_finite() && actual > 0.0 {
                    let rho = if predicted > 0.0 {
                        actual / predicted
                    } else {
                        1.0
                    };
                    trial.accept(&mut x[..n], at);
                    let previous = cost;
                    cost = trial_cost;
                    // Nielsen's rule, floored at Marquardt's factor 1/10 so that near-quadratic
                    // steps shed the damping quickly.
                    lambda *= (1.0 - (2.0 * rho - 1.0).powi(3)).max(0.1);
                    nu = 2.0;
                    if actual <= options.ftol * previous {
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
        at.finish(&mut report, cost, termination);
        report
    }
}
