//! Gauss-Newton: full steps dx = -(J^T J)^-1 J^T r, no damping. Fast near a well-conditioned
//! minimum, unreliable from a poor start; it reports divergence (the cost rising on `patience`
//! consecutive steps) rather than carrying on. All work happens in the caller's [`Workspace`].

use magtrack_core::catalog::{KeyInfo, PluginKind};
use magtrack_core::error::positive;
use magtrack_core::linalg::{normal_equations, spd_solve};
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
pub struct GaussNewton {
    #[serde(default = "defaults::max_iterations")]
    pub max_iterations: u32,
    #[serde(default = "defaults::ftol")]
    pub ftol: f64,
    #[serde(default = "defaults::xtol")]
    pub xtol: f64,
    #[serde(default = "defaults::gtol")]
    pub gtol: f64,
    /// Consecutive cost increases that count as divergence.
    #[serde(default = "defaults::patience")]
    pub patience: u32,
}

mod defaults {
    pub fn max_iterations() -> u32 {
        50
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
    pub fn patience() -> u32 {
        3
    }
}

impl Default for GaussNewton {
    fn default() -> Self {
        GaussNewton {
            max_iterations: defaults::max_iterations(),
            ftol: defaults::ftol(),
            xtol: defaults::xtol(),
            gtol: defaults::gtol(),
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
        KeyInfo { name: "ftol", kind: "number", default: "1e-12", doc: "relative cost change test" },
        KeyInfo { name: "xtol", kind: "number", default: "1e-10", doc: "relative step test" },
        KeyInfo { name: "gtol", kind: "number", default: "1e-10", doc: "gradient (cosine) test" },
        KeyInfo { name: "patience", kind: "integer", default: "3", doc: "consecutive cost increases reported as divergence" },
    ],
    example: "max_iterations = 50",
}

#[typetag::serde(name = "gauss-newton")]
impl Solver for GaussNewton {
    fn solve(&self, problem: &mut dyn Problem, x: &mut [f64], ws: &mut Workspace) -> SolveReport {
        let n = problem.num_params();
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
        let initial_cost = cost;
        let mut rising = 0;
        let mut termination = Termination::MaxIterations;
        while report.iterations < self.max_iterations {
            report.iterations += 1;
            normal_equations(&ws.jac, &ws.r, n, &mut ws.normal, &mut ws.gradient);
            if cost <= ZERO_COST {
                termination = Termination::ConvergedZeroResidual;
                break;
            }
            if gradient_converged(&ws.normal, &ws.gradient, cost, n, self.gtol) {
                termination = Termination::ConvergedGradient;
                break;
            }
            for i in 0..n {
                ws.step[i] = -ws.gradient[i];
            }
            if !spd_solve(&ws.normal, n, &mut ws.factor, &mut ws.step) {
                termination = Termination::NumericalFailure;
                break;
            }
            if decrement_converged(&ws.gradient[..n], &ws.step[..n], cost, self.ftol) {
                termination = Termination::ConvergedCost;
                break;
            }
            let small_step = step_converged(&ws.step, x, self.xtol);
            for (xi, step) in x[..n].iter_mut().zip(&ws.step[..n]) {
                *xi += step;
            }
            report.evaluations += 1;
            if !problem.evaluate(x, &mut ws.r, Some(&mut ws.jac)) {
                termination = Termination::Diverged;
                break;
            }
            let new_cost = sum_of_squares(&ws.r);
            if !new_cost.is_finite() {
                termination = Termination::Diverged;
                break;
            }
            let change = cost - new_cost;
            rising = if change < 0.0 { rising + 1 } else { 0 };
            cost = new_cost;
            if rising >= self.patience {
                termination = Termination::Diverged;
                break;
            }
            if small_step {
                termination = Termination::ConvergedStep;
                break;
            }
            if change >= 0.0 && change <= self.ftol * (cost + change) {
                termination = Termination::ConvergedCost;
                break;
            }
        }
        report.cost = cost;
        report.has_covariance = ws.compute_covariance();
        // Full steps can run off to where the field vanishes and the cost stops changing: an end
        // worse than the start, or with undetermined parameters, is a failure whatever test fired.
        report.termination = if termination.is_success() && cost > initial_cost {
            Termination::Diverged
        } else if termination.is_success() && !report.has_covariance {
            Termination::NumericalFailure
        } else {
            termination
        };
        report
    }

    fn validate(&self) -> Result<(), Invalid> {
        for (key, v) in [
            ("ftol", self.ftol),
            ("xtol", self.xtol),
            ("gtol", self.gtol),
        ] {
            positive(key, Some(v))?;
        }
        if self.max_iterations == 0 {
            return Err(Invalid::new("max_iterations", 0, "must be at least 1"));
        }
        if self.patience == 0 {
            return Err(Invalid::new("patience", 0, "must be at least 1"));
        }
        Ok(())
    }
}
