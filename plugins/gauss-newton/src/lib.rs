//! Gauss-Newton: full steps dx = -(J^T J)^-1 J^T r, no damping. Fast near a well-conditioned
//! minimum, unreliable from a poor start; it reports divergence (the cost rising on `patience`
//! consecutive steps) rather than carrying on. Each instance steps from its own
//! [`NormalEquations`]: a solve allocates nothing.

#![warn(missing_docs)]

use magtrack_core::catalog::{KeyInfo, PluginKind};
use magtrack_core::solver_kit::{
    decrement_converged, gain_threshold, step_converged, tolerances, NormalEquations, ZERO_COST,
};
use magtrack_core::{Invalid, Problem, SolveReport, Solver, SolverInstance, Termination};
use serde::{Deserialize, Serialize};

/// Link anchor: `magtrack::plugins::link` references it so that a binary keeps this crate and its
/// plugin registrations. Never inlined, so the reference reaches this crate.
#[inline(never)]
pub fn link() {}

/// The Gauss-Newton solver's options, as a rig's `[solver]` table gives them.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GaussNewton {
    /// Iterations at most; the solve reports `max_iterations` beyond.
    #[serde(default = "defaults::max_iterations")]
    pub max_iterations: u32,
    /// Stop when a step changes the cost by less than this fraction, or the Newton decrement
    /// is below it.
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
    /// Consecutive cost increases that count as divergence.
    #[serde(default = "defaults::patience")]
    pub patience: u32,
}

mod defaults {
    pub fn max_iterations() -> u32 {
        50
    }
    pub fn patience() -> u32 {
        3
    }
}

impl Default for GaussNewton {
    fn default() -> Self {
        GaussNewton {
            max_iterations: defaults::max_iterations(),
            ftol: tolerances::ftol(),
            xtol: tolerances::xtol(),
            gtol: tolerances::gtol(),
            chi_square_tol: tolerances::chi_square_tol(),
            patience: defaults::patience(),
        }
    }
}

magtrack_core::register_plugin! {
    kind: PluginKind::Solver,
    name: "gauss-newton",
    summary: "undamped Gauss-Newton: fastest near the minimum, reports divergence from a poor start",
    keys: &[
        KeyInfo { name: "max_iterations", kind: "integer", default: "50", doc: "iteration limit" },
        tolerances::ftol_key("relative cost change test"),
        tolerances::XTOL_KEY,
        tolerances::GTOL_KEY,
        tolerances::CHI_SQUARE_TOL_KEY,
        KeyInfo { name: "patience", kind: "integer", default: "3", doc: "consecutive cost increases reported as divergence" },
    ],
    example: "max_iterations = 50",
}

#[typetag::serde(name = "gauss-newton")]
impl Solver for GaussNewton {
    fn instance(&self, n: usize, m_max: usize) -> Box<dyn SolverInstance> {
        Box::new(GaussNewtonInstance {
            options: self.clone(),
            at: NormalEquations::new(n, m_max),
        })
    }

    fn validate(&self) -> Result<(), Invalid> {
        tolerances::check(self.ftol, self.xtol, self.gtol, self.chi_square_tol)?;
        if self.max_iterations == 0 {
            return Err(Invalid::new("max_iterations", 0, "must be at least 1"));
        }
        if self.patience == 0 {
            return Err(Invalid::new("patience", 0, "must be at least 1"));
        }
        Ok(())
    }
}

/// A Gauss-Newton solver at work: its options and the linearisation it steps from.
struct GaussNewtonInstance {
    options: GaussNewton,
    at: NormalEquations,
}

impl SolverInstance for GaussNewtonInstance {
    fn solve(&mut self, problem: &mut dyn Problem, x: &mut [f64]) -> SolveReport {
        let GaussNewtonInstance { options, at } = self;
        let mut report = match at.start(problem, x) {
            Ok(report) => report,
            Err(failed) => return failed,
        };
        let n = at.n();
        let floor = tolerances::chi_square_floor(problem, options.chi_square_tol);
        let mut cost = report.cost;
        let initial_cost = cost;
        let mut rising = 0;
        let mut termination = Termination::MaxIterations;
        while report.iterations < options.max_iterations {
            report.iterations += 1;
            if cost <= ZERO_COST {
                termination = Termination::ConvergedZeroResidual;
                break;
            }
            if at.gradient_converged(cost, options.gtol) {
                termination = Termination::ConvergedGradient;
                break;
            }
            if !at.gauss_newton_step() {
                termination = Termination::NumericalFailure;
                break;
            }
            let threshold = gain_threshold(cost, options.ftol, floor);
            if decrement_converged(&at.gradient[..n], &at.step[..n], threshold) {
                termination = Termination::ConvergedCost;
                break;
            }
            let small_step = step_converged(&at.step, x, options.xtol);
            for (xi, step) in x[..n].iter_mut().zip(&at.step[..n]) {
                *xi += step;
            }
            report.evaluations += 1;
            let Some(new_cost) = at.linearise(problem, x) else {
                termination = Termination::Diverged;
                break;
            };
            let change = cost - new_cost;
            rising = if change < 0.0 { rising + 1 } else { 0 };
            cost = new_cost;
            if rising >= options.patience {
                termination = Termination::Diverged;
                break;
            }
            if small_step {
                termination = Termination::ConvergedStep;
                break;
            }
            if change >= 0.0 && change <= options.ftol * (cost + change) {
                termination = Termination::ConvergedCost;
                break;
            }
        }
        // Full steps can run off to where the field vanishes and the cost stops changing: an end
        // worse than the start is a failure whatever test fired (as is one with undetermined
        // parameters, which `finish` reports).
        if termination.is_success() && cost > initial_cost {
            termination = Termination::Diverged;
        }
        at.finish(&mut report, cost, termination);
        report
    }

    fn covariance(&self) -> Option<&[f64]> {
        self.at.covariance()
    }
}
