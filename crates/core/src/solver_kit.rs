//! What a solver embeds so that its solves allocate nothing and the built-in solvers share one
//! copy of the Gauss-Newton family's mechanics: the linearisation and its normal equations
//! ([`NormalEquations`], formed by [`Problem::linearise`]), a trial point ([`TrialPoint`]), the
//! stopping tests and the covariance at the estimate. The dense algebra underneath is
//! [`crate::linalg`]; the tolerances the stopping tests take, with their defaults and check, are
//! in [`tolerances`].

use crate::linalg::{spd_inverse, spd_solve};
use crate::solver::{Problem, SolveReport, Termination};

pub mod tolerances;

/// Sum of squares.
#[inline]
pub fn sum_of_squares(r: &[f64]) -> f64 {
    r.iter().map(|v| v * v).sum()
}

/// A cost this small is zero for any whitened problem.
pub const ZERO_COST: f64 = 1e-28;

/// MINPACK's cosine test, max_j |J_j . r| / (|J_j| |r|) <= gtol, in squares (no roots or divisions
/// on the hot path); `a` = J^T J, `g` = J^T r.
#[inline]
pub fn gradient_converged(a: &[f64], g: &[f64], cost: f64, n: usize, gtol: f64) -> bool {
    (0..n).all(|i| g[i] * g[i] <= gtol * gtol * a[i * n + i] * cost)
}

/// The Newton-decrement test (Boyd and Vandenberghe, 9.5.1): the Gauss-Newton step `gn_step` =
/// -(J^T J)^-1 g would lower the cost, by the quadratic model, by g^T (J^T J)^-1 g = -g . dx; when
/// that is at most `threshold` ([`gain_threshold`]), no step can gain more worth having and the
/// solve stops without evaluating one. (For whitened residuals the decrement is a chi-square: the
/// squared distance, in standard deviations, from the model's minimum.)
#[inline]
pub fn decrement_converged(g: &[f64], gn_step: &[f64], threshold: f64) -> bool {
    let decrement: f64 = -g.iter().zip(gn_step).map(|(a, b)| a * b).sum::<f64>();
    decrement <= threshold
}

/// The gain in cost below which a solve at `cost` stops: `ftol` of the cost, or, for a whitened
/// problem ([`Problem::whitened`]), at least `chi_square_tol`, an absolute chi-square. A frame's
/// chi-square is about its degrees of freedom, so the relative test alone goes on to within
/// sqrt(ftol x dof) sigma of the minimum (3e-6 at ftol = 1e-12), one linearisation past any
/// statistical use; the absolute one stops within sqrt(chi_square_tol) sigma (1e-3 at 1e-6).
#[inline]
pub fn gain_threshold(cost: f64, ftol: f64, chi_square_floor: f64) -> f64 {
    (ftol * cost).max(chi_square_floor)
}

/// The step test, |dx| <= xtol sqrt(|x|^2 + xtol^2), in squares.
#[inline]
pub fn step_converged(step: &[f64], x: &[f64], xtol: f64) -> bool {
    let square = |v: &[f64]| v.iter().map(|a| a * a).sum::<f64>();
    square(step) <= xtol * xtol * (square(x) + xtol * xtol)
}

/// Makes `v` `len` long; allocates only beyond its capacity.
fn fit(v: &mut Vec<f64>, len: usize) {
    v.resize(len, 0.0);
}

/// The linearisation at the current estimate: its normal equations `normal` = J^T J and
/// `gradient` = J^T r (as [`Problem::linearise`] forms them), a `step`, an n x n `factor` for the
/// solves to factor in, and the covariance (J^T J)^-1 at the estimate, with the scratch the
/// default linearisation evaluates residuals and Jacobian in. Sized when built for n parameters
/// and up to `m_max` residuals; a larger problem grows it (the only time it allocates).
#[derive(Debug, Clone, Default)]
pub struct NormalEquations {
    n: usize,
    m: usize,
    /// Scratch for [`Problem::linearise`]: residuals (m) and Jacobian (m x n).
    r: Vec<f64>,
    jac: Vec<f64>,
    /// J^T J at the estimate, row-major n x n.
    pub normal: Vec<f64>,
    /// J^T r at the estimate, n long.
    pub gradient: Vec<f64>,
    /// The step dx, n long, that the step solves write.
    pub step: Vec<f64>,
    /// n x n scratch the step solves factor their matrix in.
    pub factor: Vec<f64>,
    covariance: Vec<f64>,
    has_covariance: bool,
}

impl NormalEquations {
    /// Sized for `n` parameters and up to `m_max` residuals.
    pub fn new(n: usize, m_max: usize) -> Self {
        let mut equations = NormalEquations::default();
        equations.fit(n, m_max);
        equations
    }

    /// The number of parameters n it is sized for.
    pub fn n(&self) -> usize {
        self.n
    }

    /// The number of residuals m it is sized for (the problem's, after
    /// [`NormalEquations::start`]).
    pub fn m(&self) -> usize {
        self.m
    }

    /// Sized for an `n`-parameter, `m`-residual problem.
    pub fn fit(&mut self, n: usize, m: usize) {
        self.n = n;
        self.m = m;
        fit(&mut self.r, m);
        fit(&mut self.jac, m * n);
        for v in [&mut self.normal, &mut self.factor, &mut self.covariance] {
            fit(v, n * n);
        }
        fit(&mut self.gradient, n);
        fit(&mut self.step, n);
    }

    /// The start every solver shares: sized for `problem`, linearised at `x`. Returns the report
    /// of a solve under way (the cost at `x`, one evaluation, no iteration yet, stopping at the
    /// iteration limit unless a test says otherwise), or that of one that cannot start (residuals
    /// not finite at `x`).
    pub fn start(
        &mut self,
        problem: &mut dyn Problem,
        x: &[f64],
    ) -> Result<SolveReport, SolveReport> {
        self.fit(problem.num_params(), problem.num_residuals());
        self.has_covariance = false;
        let mut report = SolveReport {
            cost: f64::NAN,
            iterations: 0,
            evaluations: 1,
            termination: Termination::MaxIterations,
            has_covariance: false,
        };
        match self.linearise(problem, x) {
            Some(cost) => {
                report.cost = cost;
                Ok(report)
            }
            None => {
                report.termination = Termination::NumericalFailure;
                Err(report)
            }
        }
    }

    /// Makes `x` the estimate: the normal equations formed there. The cost there, None when the
    /// problem refuses the point (then the equations are not the estimate's).
    #[inline]
    pub fn linearise(&mut self, problem: &mut dyn Problem, x: &[f64]) -> Option<f64> {
        let n = self.n;
        problem.linearise(
            &x[..n],
            &mut self.r,
            &mut self.jac,
            &mut self.normal,
            &mut self.gradient,
        )
    }

    /// MINPACK's gradient test on the formed equations.
    #[inline]
    pub fn gradient_converged(&self, cost: f64, gtol: f64) -> bool {
        gradient_converged(&self.normal, &self.gradient, cost, self.n, gtol)
    }

    /// Solves `a` (n x n, symmetric positive definite) dx = -g into `step`, factoring in `factor`;
    /// false when `a` is not positive definite.
    #[inline]
    pub fn solve_step(&mut self, a: &[f64]) -> bool {
        let n = self.n;
        for (s, g) in self.step[..n].iter_mut().zip(&self.gradient[..n]) {
            *s = -g;
        }
        spd_solve(a, n, &mut self.factor, &mut self.step)
    }

    /// The Gauss-Newton step -(J^T J)^-1 g into `step`; false when J^T J is singular.
    #[inline]
    pub fn gauss_newton_step(&mut self) -> bool {
        let n = self.n;
        for (s, g) in self.step[..n].iter_mut().zip(&self.gradient[..n]) {
            *s = -g;
        }
        spd_solve(&self.normal, n, &mut self.factor, &mut self.step)
    }

    /// Ends a solve at `cost` with `termination`: computes the covariance from `normal` (J^T J
    /// at the estimate) and reports a success whose J^T J is singular as a numerical failure:
    /// such a minimum does not determine the parameters.
    pub fn finish(&mut self, report: &mut SolveReport, cost: f64, termination: Termination) {
        let n = self.n;
        self.has_covariance = spd_inverse(&self.normal, n, &mut self.factor, &mut self.covariance);
        if !self.has_covariance {
            self.covariance[..n * n].fill(f64::NAN);
        }
        report.cost = cost;
        report.has_covariance = self.has_covariance;
        report.termination = if termination.is_success() && !self.has_covariance {
            Termination::NumericalFailure
        } else {
            termination
        };
    }

    /// The covariance (J^T J)^-1 at the last solve's estimate, row-major n x n, if it had one.
    pub fn covariance(&self) -> Option<&[f64]> {
        self.has_covariance
            .then(|| &self.covariance[..self.n * self.n])
    }
}

/// A trial point x + dx with its normal equations, which a step that lowers the cost makes the
/// estimate.
#[derive(Debug, Clone, Default)]
pub struct TrialPoint {
    /// The trial parameters x + dx, n of them.
    pub x: Vec<f64>,
    /// J^T J at the trial point, row-major n x n.
    pub normal: Vec<f64>,
    /// J^T r at the trial point, n long.
    pub gradient: Vec<f64>,
    /// Scratch for [`Problem::linearise`]: residuals (m) and Jacobian (m x n).
    r: Vec<f64>,
    jac: Vec<f64>,
}

impl TrialPoint {
    /// Sized for `n` parameters and up to `m_max` residuals.
    pub fn new(n: usize, m_max: usize) -> Self {
        let mut trial = TrialPoint::default();
        trial.fit(n, m_max);
        trial
    }

    /// Sized for an `n`-parameter, `m`-residual problem.
    pub fn fit(&mut self, n: usize, m: usize) {
        fit(&mut self.x, n);
        fit(&mut self.normal, n * n);
        fit(&mut self.gradient, n);
        fit(&mut self.r, m);
        fit(&mut self.jac, m * n);
    }

    /// Linearises `problem` at `x` + `step` (both of length n); the cost there, infinite when
    /// the problem refuses the point.
    #[inline]
    pub fn evaluate(&mut self, problem: &mut dyn Problem, x: &[f64], step: &[f64]) -> f64 {
        let n = x.len();
        for ((trial, xi), s) in self.x[..n].iter_mut().zip(x).zip(&step[..n]) {
            *trial = xi + s;
        }
        problem
            .linearise(
                &self.x[..n],
                &mut self.r,
                &mut self.jac,
                &mut self.normal,
                &mut self.gradient,
            )
            .unwrap_or(f64::INFINITY)
    }

    /// Makes the trial point the estimate: `x` and the linearisation's normal equations become
    /// the trial's (swapped, not copied).
    #[inline]
    pub fn accept(&mut self, x: &mut [f64], at: &mut NormalEquations) {
        x.copy_from_slice(&self.x[..x.len()]);
        std::mem::swap(&mut at.normal, &mut self.normal);
        std::mem::swap(&mut at.gradient, &mut self.gradient);
    }
}
