//! The solver kit (`magtrack_fixtures::kit::solver`) on every registered solver, each built from
//! its catalog example, so a new solver is tested by registering: on the cube's 3-DOF problems
//! (1 and 8 sensors) and its full-state ones (5, 6 and 9 parameters, 8 sensors) it converges from
//! the warm start to the estimate of the `levenberg-marquardt` crate on the identical problem,
//! allocates nothing in a solve, and with white noise its position errors reach the Cramér-Rao
//! bound. docs/plugins.md's `fixed-factor-lm`, defined outside the core, runs the same kit.

use magtrack_core::Solver;
use magtrack_fixtures::alloc::CountingAllocator;
use magtrack_fixtures::kit::solver as kit;
use magtrack_fixtures::registered;

#[global_allocator]
static ALLOCATOR: CountingAllocator = CountingAllocator;

fn solvers() -> Vec<(&'static str, Box<dyn Solver>)> {
    magtrack::plugins::link();
    let solvers = registered::solvers();
    for name in ["levenberg-marquardt", "gauss-newton"] {
        assert!(solvers.iter().any(|(n, _)| *n == name), "{name} missing");
    }
    solvers
}

#[test]
fn every_solver_converges_where_the_baseline_does_without_allocating() {
    for (name, solver) in solvers() {
        kit::converges_where_the_baseline_does_without_allocating(name, solver.as_ref());
    }
}

#[test]
fn every_solver_reaches_the_bound_with_white_noise() {
    // 1000 trials: the ratio within 1 +- 4 x 4.5 %.
    for (name, solver) in solvers() {
        let ratio = kit::reaches_the_bound_with_white_noise(name, solver.as_ref());
        eprintln!("{name}: mean squared error / trace of the bound = {ratio:.3}");
    }
}

/// The kit refuses a solver that stops short: Gauss-Newton allowed one iteration does not
/// converge from the warm start.
#[test]
#[should_panic(expected = "one-step, 3-DOF, 1 sensor")]
fn the_kit_refuses_a_solver_that_stops_short() {
    magtrack::plugins::link();
    let solver: Box<dyn Solver> =
        toml::from_str("type = \"gauss-newton\"\nmax_iterations = 1").unwrap();
    kit::converges_where_the_baseline_does_without_allocating("one-step", solver.as_ref());
}
