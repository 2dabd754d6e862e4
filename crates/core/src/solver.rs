//! Solvers: nonlinear least squares over a stacked residual vector (3 per sensor).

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
}

/// Why a solve stopped. A termination is data: failed solves are reported, not raised.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Termination {
    /// The residual vector is orthogonal to the Jacobian's columns (gradient test).
    ConvergedGradient,
    /// The step became negligible relative to the parameters.
    ConvergedStep,
    /// The relative cost reduction became negligible.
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
}

impl Termination {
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

    /// The number the pose payload carries: the index in [`Termination::ALL`] (0-3 the
    /// successes).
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
        }
    }

    /// Every termination, in the order the pose payload numbers them.
    pub const ALL: [Termination; 11] = [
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
    ];
}

/// What a solve returns besides the estimate (which it leaves in `x`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SolveReport {
    /// Final sum of squared residuals.
    pub cost: f64,
    pub iterations: u32,
    /// Residual evaluations, including rejected trial steps.
    pub evaluations: u32,
    pub termination: Termination,
    /// Whether the covariance in the workspace is valid (J^T J was invertible at the estimate).
    pub has_covariance: bool,
}

/// Buffers a solver works in, sized once per problem shape, so solves do not allocate.
#[derive(Debug, Default, Clone)]
pub struct Workspace {
    pub n: usize,
    pub m: usize,
    pub r: Vec<f64>,
    pub r_trial: Vec<f64>,
    pub jac: Vec<f64>,
    pub jac_trial: Vec<f64>,
    pub normal: Vec<f64>,
    pub factor: Vec<f64>,
    pub gradient: Vec<f64>,
    pub step: Vec<f64>,
    pub x_trial: Vec<f64>,
    pub scale: Vec<f64>,
    pub covariance: Vec<f64>,
}

impl Workspace {
    pub fn new(n: usize, m: usize) -> Self {
        let mut ws = Workspace::default();
        ws.resize(n, m);
        ws
    }

    /// Makes room for an `n`-parameter, `m`-residual problem (allocates only when it grows).
    pub fn resize(&mut self, n: usize, m: usize) {
        if self.n == n && self.m == m && self.r.len() == m {
            return;
        }
        self.n = n;
        self.m = m;
        self.r.resize(m, 0.0);
        self.r_trial.resize(m, 0.0);
        self.jac.resize(m * n, 0.0);
        self.jac_trial.resize(m * n, 0.0);
        self.normal.resize(n * n, 0.0);
        self.factor.resize(n * n, 0.0);
        self.gradient.resize(n, 0.0);
        self.step.resize(n, 0.0);
        self.x_trial.resize(n, 0.0);
        self.scale.resize(n, 0.0);
        self.covariance.resize(n * n, 0.0);
    }

    /// Covariance (J^T J)^-1 at the estimate, row-major n x n; valid when the report says so.
    pub fn covariance(&self) -> &[f64] {
        &self.covariance[..self.n * self.n]
    }

    /// Computes the covariance from the Jacobian in `jac`. Returns false when it is singular.
    pub fn compute_covariance(&mut self) -> bool {
        let (n, m) = (self.n, self.m);
        crate::linalg::normal_equations(
            &self.jac[..m * n],
            &self.r[..m],
            n,
            &mut self.normal,
            &mut self.gradient,
        );
        self.covariance_from_normal()
    }

    /// Computes the covariance from `normal`, which must hold J^T J at the estimate.
    pub fn covariance_from_normal(&mut self) -> bool {
        let n = self.n;
        if !crate::linalg::spd_inverse(&self.normal, n, &mut self.factor, &mut self.covariance) {
            self.covariance[..n * n].fill(f64::NAN);
            return false;
        }
        true
    }
}

/// A least-squares solver plugin. `x` holds the initial guess on entry and the estimate on return.
#[typetag::serde(tag = "type")]
pub trait Solver: Debug + Send + Sync {
    fn solve(&self, problem: &mut dyn Problem, x: &mut [f64], ws: &mut Workspace) -> SolveReport;

    /// Checks the options; the error names the key and the bad value.
    fn validate(&self) -> Result<(), crate::error::Invalid> {
        Ok(())
    }
}

/// Sum of squares.
#[inline]
pub fn sum_of_squares(r: &[f64]) -> f64 {
    r.iter().map(|v| v * v).sum()
}

/// A cost this small is zero for any whitened problem.
pub const ZERO_COST: f64 = 1e-28;

/// The start every solver shares: sizes the workspace for the problem and evaluates residuals and
/// Jacobian at `x`. Returns the cost, or the report of a solve that cannot start (the residuals at
/// the initial guess are not finite).
pub fn first_evaluation(
    problem: &mut dyn Problem,
    x: &[f64],
    ws: &mut Workspace,
) -> Result<f64, SolveReport> {
    ws.resize(problem.num_params(), problem.num_residuals());
    let failed = |cost| SolveReport {
        cost,
        iterations: 0,
        evaluations: 1,
        termination: Termination::NumericalFailure,
        has_covariance: false,
    };
    if !problem.evaluate(x, &mut ws.r, Some(&mut ws.jac)) {
        return Err(failed(f64::NAN));
    }
    let cost = sum_of_squares(&ws.r);
    if cost.is_finite() {
        Ok(cost)
    } else {
        Err(failed(cost))
    }
}

/// MINPACK's cosine test, max_j |J_j . r| / (|J_j| |r|) <= gtol, in squares (no roots or divisions
/// on the hot path); `a` = J^T J, `g` = J^T r.
#[inline]
pub fn gradient_converged(a: &[f64], g: &[f64], cost: f64, n: usize, gtol: f64) -> bool {
    (0..n).all(|i| g[i] * g[i] <= gtol * gtol * a[i * n + i] * cost)
}

/// The Newton-decrement test (Boyd and Vandenberghe, 9.5.1): the Gauss-Newton step `gn_step` =
/// -(J^T J)^-1 g would lower the cost, by the quadratic model, by g^T (J^T J)^-1 g = -g . dx; when
/// that is at most `ftol` of the cost, no step can gain more and the solve stops without
/// evaluating one. (For whitened residuals the decrement is a chi-square: the squared distance,
/// in standard deviations, from the model's minimum.)
#[inline]
pub fn decrement_converged(g: &[f64], gn_step: &[f64], cost: f64, ftol: f64) -> bool {
    let decrement: f64 = -g.iter().zip(gn_step).map(|(a, b)| a * b).sum::<f64>();
    decrement <= ftol * cost
}

/// The step test, |dx| <= xtol sqrt(|x|^2 + xtol^2), in squares.
#[inline]
pub fn step_converged(step: &[f64], x: &[f64], xtol: f64) -> bool {
    let square = |v: &[f64]| v.iter().map(|a| a * a).sum::<f64>();
    square(step) <= xtol * xtol * (square(x) + xtol * xtol)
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
