//! The solvers' stop on the Newton decrement: a solve that ends because the quadratic model has
//! less than `ftol` of the cost (or, the problem whitened, less than `chi_square_tol`) left to
//! gain has in fact left no more than that, measured against the minimum a much stricter solve
//! finds from the same start. (A wrong decrement, stopping early, or late, shows here as a cost
//! excess or as the stop never firing.)

use magtrack_core::{Problem, Solver, Termination};
use magtrack_dipole::Dipole;
use magtrack_fixtures::cube::{moment, readings, sensors, truth, WARM_OFFSET};
use magtrack_gauss_newton::GaussNewton;
use magtrack_lm::LevenbergMarquardt;
use magtrack_tracker::pose_problem::{MagnetTerm, PoseProblem};
use magtrack_tracker::state::{Layout, MagnetStates};
use nalgebra::Vector3;

const FTOL: f64 = 1e-12;

/// Solves the 8-sensor cube's 5-DOF problem (position and axis, the readings carrying the
/// fixture's fixed perturbation, so the cost at the minimum is a chi-square of about 6) from the
/// fixture's warm start with `solver`; returns the final parameters and the report.
fn solve(solver: &dyn Solver) -> (Vec<f64>, magtrack_core::SolveReport) {
    solve_as(solver, true)
}

/// The pose problem, saying it is `whitened` or not (the residuals the same).
struct Whitened<'a> {
    problem: PoseProblem<'a>,
    whitened: bool,
}

impl Problem for Whitened<'_> {
    fn num_params(&self) -> usize {
        self.problem.num_params()
    }
    fn num_residuals(&self) -> usize {
        self.problem.num_residuals()
    }
    fn evaluate(&mut self, x: &[f64], r: &mut [f64], jac: Option<&mut [f64]>) -> bool {
        self.problem.evaluate(x, r, jac)
    }
    fn whitened(&self) -> bool {
        self.whitened
    }
}

/// [`solve`], the problem said to be `whitened` or not.
fn solve_as(solver: &dyn Solver, whitened: bool) -> (Vec<f64>, magtrack_core::SolveReport) {
    let model = Dipole::with_moment(moment().norm());
    let sensors = sensors(8);
    let readings = readings(&sensors);
    // The chart is centred 2 deg off the true axis, so the direction has to be solved for.
    let tilted = nalgebra::Rotation3::from_euler_angles(2f64.to_radians(), 0.0, 0.0) * moment();
    let terms = [MagnetTerm::at_moment(&model, &tilted)];
    let layout = Layout::single(
        MagnetStates {
            direction: true,
            strength: false,
        },
        false,
    );
    let problem = PoseProblem {
        layout,
        magnets: &terms,
        background: Vector3::zeros(),
        sensors: &sensors,
        readings: &readings,
    };
    let mut x = vec![0.0; layout.dim()];
    problem.set_magnet(
        0,
        &(truth() + Vector3::from(WARM_OFFSET)),
        moment().norm(),
        &mut x,
    );
    let mut problem = Whitened { problem, whitened };
    let report = solver
        .instance(problem.num_params(), problem.num_residuals())
        .solve(&mut problem, &mut x);
    (x, report)
}

fn minimum_cost() -> f64 {
    let strict = LevenbergMarquardt {
        ftol: 1e-15,
        xtol: 1e-15,
        gtol: 1e-15,
        chi_square_tol: 0.0,
        max_iterations: 200,
        ..LevenbergMarquardt::default()
    };
    let (_, report) = solve(&strict);
    assert!(report.termination.is_success(), "{report:?}");
    report.cost
}

#[test]
fn a_solve_stopped_by_the_decrement_leaves_at_most_ftol_of_the_cost() {
    let minimum = minimum_cost();
    let lm = LevenbergMarquardt {
        ftol: FTOL,
        chi_square_tol: 0.0,
        ..LevenbergMarquardt::default()
    };
    let gn = GaussNewton {
        ftol: FTOL,
        chi_square_tol: 0.0,
        ..GaussNewton::default()
    };
    for (name, solver) in [("lm", &lm as &dyn Solver), ("gauss-newton", &gn)] {
        let (_, report) = solve(solver);
        eprintln!("{name}: {report:?}, cost at the minimum {minimum:.15e}");
        // The decrement, not a trial step's actual reduction, ended it: no evaluation after the
        // last accepted step.
        assert_eq!(report.termination, Termination::ConvergedCost, "{name}");
        assert_eq!(report.evaluations, report.iterations, "{name}: {report:?}");
        let excess = report.cost - minimum;
        // Rounding of a cost near 6 is ~1e-15 of it; the model's prediction near the minimum is
        // exact to second order.
        assert!(
            excess >= -1e-14 * minimum && excess <= FTOL * report.cost,
            "{name}: cost {:.15e} is {excess:e} above the minimum",
            report.cost
        );
    }
}

#[test]
fn a_looser_ftol_stops_sooner_and_still_within_it() {
    let minimum = minimum_cost();
    let relative_only = LevenbergMarquardt {
        chi_square_tol: 0.0,
        ..LevenbergMarquardt::default()
    };
    let (_, strict) = solve(&relative_only);
    let loose = LevenbergMarquardt {
        ftol: 1e-4,
        ..relative_only
    };
    let (_, report) = solve(&loose);
    eprintln!("ftol 1e-4: {report:?}; default: {strict:?}");
    assert!(report.termination.is_success(), "{report:?}");
    assert!(report.evaluations < strict.evaluations);
    assert!(report.cost - minimum <= 1e-4 * report.cost);
}

#[test]
fn a_whitened_solve_stops_once_less_than_the_chi_square_tolerance_is_left_and_sooner() {
    let minimum = minimum_cost();
    for tolerance in [1e-6, 1e-3] {
        let lm = LevenbergMarquardt {
            chi_square_tol: tolerance,
            ..LevenbergMarquardt::default()
        };
        let gn = GaussNewton {
            chi_square_tol: tolerance,
            ..GaussNewton::default()
        };
        let relative_lm = LevenbergMarquardt {
            chi_square_tol: 0.0,
            ..lm.clone()
        };
        let relative_gn = GaussNewton {
            chi_square_tol: 0.0,
            ..gn.clone()
        };
        for (name, solver, relative) in [
            ("lm", &lm as &dyn Solver, &relative_lm as &dyn Solver),
            ("gauss-newton", &gn, &relative_gn),
        ] {
            let (_, report) = solve(solver);
            let (_, strict) = solve(relative);
            eprintln!("{name} at {tolerance:e}: {report:?}; relative only: {strict:?}");
            assert_eq!(report.termination, Termination::ConvergedCost, "{name}");
            // Far above the relative test's 1e-12 x 6: the absolute floor ended it, and what it
            // left is below the floor (the quadratic model exact to second order this close).
            let excess = report.cost - minimum;
            assert!(
                excess >= -1e-14 * minimum && excess <= tolerance,
                "{name}: {excess:e} left at {tolerance:e}"
            );
            assert!(
                report.evaluations < strict.evaluations,
                "{name}: {report:?} against {strict:?}"
            );
        }
    }
}

#[test]
fn a_problem_not_whitened_ignores_the_chi_square_tolerance() {
    // A cost in the problem's own units has no scale for an absolute test: even one that would
    // stop the whitened solve at once leaves the relative test alone to stop it.
    let lm = LevenbergMarquardt {
        chi_square_tol: 1e3,
        ..LevenbergMarquardt::default()
    };
    let relative = LevenbergMarquardt {
        chi_square_tol: 0.0,
        ..LevenbergMarquardt::default()
    };
    let (x, report) = solve_as(&lm, false);
    let (x_relative, strict) = solve_as(&relative, false);
    assert_eq!(x, x_relative);
    assert_eq!(report.evaluations, strict.evaluations, "{report:?}");
    let (_, whitened) = solve_as(&lm, true);
    assert!(whitened.evaluations < strict.evaluations, "{whitened:?}");
}
