//! Solvers: nonlinear least squares over a stacked residual vector (3 per sensor). A `Solver` is
//! the plugin's options; a `SolverInstance` it builds does the solving in buffers it owns.

use std::fmt::Debug;

/// A least-squares problem: minimise the sum of squared residuals r(x).
///
/// Residuals are expected whitened (divided by their noise sigma), so the solver's covariance
/// (J^T J)^-1 is the estimate's covariance and the cost is a chi-square.
pub trait Problem {
    /// Number of parameters n.
    fn num_params(&self) -> usize;
    /// Number of residuals m.
    fn num_residuals(&self) -> usize;
    /// Residuals at `x` into `r` and, when asked, the row-major `m x n` Jacobian dr/dx into `jac`
    /// (one call, so a model computes what both share once). Returns false when `x` is outside
    /// the model's domain or a value is not finite: the solver treats that step as failed.
    fn evaluate(&mut self, x: &[f64], r: &mut [f64], jac: Option<&mut [f64]>) -> bool;

    /// The cost r^T r at `x` with its normal equations, J^T J into `normal` (row-major n x n)
    /// and J^T r into `gradient`: all that a solver of the Gauss-Newton family needs of a point.
    /// None where [`Problem::evaluate`] would return false or the cost is not finite.
    ///
    /// By default formed from [`Problem::evaluate`] in `r` and `jac`, scratch of m and m x n. A
    /// problem that can form them more cheaply than through its Jacobian overrides this (and may
    /// leave the scratch untouched): rotating a block of residuals leaves J^T J, J^T r and the
    /// cost as they were, so a sensor's readings need not be turned into its frame.
    fn linearise(
        &mut self,
        x: &[f64],
        r: &mut [f64],
        jac: &mut [f64],
        normal: &mut [f64],
        gradient: &mut [f64],
    ) -> Option<f64> {
        if !self.evaluate(x, r, Some(&mut *jac)) {
            return None;
        }
        crate::linalg::normal_equations(jac, r, self.num_params(), normal, gradient);
        let cost = crate::solver_kit::sum_of_squares(r);
        cost.is_finite().then_some(cost)
    }

    /// Whether every residual is divided by its 1-sigma, so that the cost is a chi-square: a
    /// solver may then stop once the chi-square left to gain is below an absolute tolerance
    /// (`chi_square_tol`), a distance in standard deviations, whatever the cost. By default
    /// false: a cost in the problem's own units has no such scale.
    fn whitened(&self) -> bool {
        false
    }
}

/// Why a solve stopped. A termination is data: failed solves are reported, not raised.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Termination {
    /// The residual vector is orthogonal to the Jacobian's columns (gradient test).
    ConvergedGradient,
    /// The step became negligible relative to the parameters.
    ConvergedStep,
    /// What the cost had left to gain became negligible: a fraction `ftol` of the cost, or, for a
    /// whitened problem, a chi-square below `chi_square_tol`.
    ConvergedCost,
    /// The cost is (numerically) zero.
    ConvergedZeroResidual,
    /// The iteration limit was reached first.
    MaxIterations,
    /// The cost grew without bound or damping could not find a descent step.
    Diverged,
    /// Non-finite residuals at the start, or a singular system.
    NumericalFailure,
    /// Every reading of the frame was dropped (saturated, beyond range, not finite): no solve.
    NoReadings,
    /// The solve ended but the data do not support the pose (chi-square, workspace, keep-out),
    /// and acquisition found none that they do.
    Rejected,
    /// A Kalman filter's update: the frame's innovation passed the filter's chi-square gate and
    /// the posterior pose passes the tracker's (workspace, keep-out).
    Filtered,
    /// A Kalman filter refused the frame: its innovation failed the chi-square gate (an outlier,
    /// or the magnet jumped). The pose is the filter's prediction; a run of such frames
    /// re-acquires.
    Gated,
    /// The frame has fewer readings than the states have unknowns (one sensor's three for a
    /// position and an axis): it cannot determine them, so it is not solved.
    Underdetermined,
    /// The solve converged inside the tracked volume, but the frame left no degree of freedom
    /// for the chi-square test (readings dropped, or a frame of fewer sensors than the rig has)
    /// while the rig's full frame has some: the fit could not be tested, so it is not reported
    /// as good.
    Untested,
}

impl Termination {
    /// Whether the solve found an estimate: one of the four convergences, or a Kalman filter's
    /// update ([`Termination::Filtered`]).
    pub fn is_success(self) -> bool {
        matches!(
            self,
            Termination::ConvergedGradient
                | Termination::ConvergedStep
                | Termination::ConvergedCost
                | Termination::ConvergedZeroResidual
                | Termination::Filtered
        )
    }

    /// The number the pose payload carries: the index in [`Termination::ALL`] (the successes:
    /// 0-3, the convergences, and [`Termination::Filtered`]).
    pub fn code(self) -> u32 {
        Termination::ALL
            .iter()
            .position(|t| *t == self)
            .unwrap_or(0) as u32
    }

    /// The termination a payload number stands for; None for a number no termination has.
    pub fn from_code(code: u32) -> Option<Termination> {
        Termination::ALL.get(code as usize).copied()
    }

    /// The name used in CSV and JSON output.
    pub fn as_str(self) -> &'static str {
        match self {
            Termination::ConvergedGradient => "converged_gradient",
            Termination::ConvergedStep => "converged_step",
            Termination::ConvergedCost => "converged_cost",
            Termination::ConvergedZeroResidual => "converged_zero_residual",
            Termination::MaxIterations => "max_iterations",
            Termination::Diverged => "diverged",
            Termination::NumericalFailure => "numerical_failure",
            Termination::NoReadings => "no_readings",
            Termination::Rejected => "rejected",
            Termination::Filtered => "filtered",
            Termination::Gated => "gated",
            Termination::Underdetermined => "underdetermined",
            Termination::Untested => "untested",
        }
    }

    /// Every termination, in the order the pose payload numbers them.
    pub const ALL: [Termination; 13] = [
        Termination::ConvergedGradient,
        Termination::ConvergedStep,
        Termination::ConvergedCost,
        Termination::ConvergedZeroResidual,
        Termination::MaxIterations,
        Termination::Diverged,
        Termination::NumericalFailure,
        Termination::NoReadings,
        Termination::Rejected,
        Termination::Filtered,
        Termination::Gated,
        Termination::Underdetermined,
        Termination::Untested,
    ];
}

/// What a solve returns besides the estimate (which it leaves in `x`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SolveReport {
    /// Final sum of squared residuals.
    pub cost: f64,
    /// Iterations taken, each counting against the solver's iteration limit (0 when it stopped
    /// at the start).
    pub iterations: u32,
    /// Residual evaluations, including rejected trial steps.
    pub evaluations: u32,
    /// Why the solve stopped.
    pub termination: Termination,
    /// Whether the instance has the covariance at the estimate (J^T J was invertible there).
    pub has_covariance: bool,
}

/// A least-squares solver plugin: its options, as a rig's `[solver]` gives them. Solves run in an
/// instance built for a problem shape, which owns its scratch. Two written outside the core, run
/// by `cargo test`: `crates/embed/examples/custom_solver.rs` (a backtracking Gauss-Newton, with
/// the front door alone) and the one in docs/plugins.md (checked by the shared solver kit).
#[typetag::serde(tag = "type")]
pub trait Solver: Debug + Send + Sync {
    /// A solver at work on problems of `n` parameters and up to `m_max` residuals, with every
    /// buffer its solves need, so that they allocate nothing. (A larger problem may make it grow.)
    fn instance(&self, n: usize, m_max: usize) -> Box<dyn SolverInstance>;

    /// Checks the options; the error names the key and the bad value.
    fn validate(&self) -> Result<(), crate::error::Invalid> {
        Ok(())
    }
}

/// A solver at work, owning its scratch: one per problem shape, reused from solve to solve.
pub trait SolverInstance: Send {
    /// Solves `problem` from the initial guess in `x`, leaving the estimate there.
    fn solve(&mut self, problem: &mut dyn Problem, x: &mut [f64]) -> SolveReport;

    /// The covariance (J^T J)^-1 at the last solve's estimate, row-major n x n; None when that
    /// solve had none.
    fn covariance(&self) -> Option<&[f64]>;
}

#[cfg(test)]
mod tests {
    use super::Termination;

    #[test]
    fn every_termination_has_its_payload_number() {
        for (code, t) in Termination::ALL.iter().enumerate() {
            assert_eq!(t.code(), code as u32, "{t:?}");
            assert_eq!(Termination::from_code(code as u32), Some(*t));
            let success = code <= 3 || *t == Termination::Filtered;
            assert_eq!(
                t.is_success(),
                success,
                "0-3 and filtered are the successes"
            );
        }
        assert_eq!(Termination::from_code(Termination::ALL.len() as u32), None);
    }
}
