//! The solver kit (`magtrack_fixtures::kit::solver`) on every registered solver, each built from
//! its catalog example (so a new solver is tested by registering): on the cube's 3-DOF problems
//! (1 and 8 sensors) and its full-state ones (5, 6 and 9 parameters, 8 sensors) it converges from
//! the warm start to the estimate of the `levenberg-marquardt` crate on the identical problem,
//! allocates nothing in a solve, and with white noise its position errors reach the Cramér-Rao
//! bound.

use magtrack_core::{FieldModel, MagnetState, Problem, SensorReading, Solver};
use magtrack_dipole::Dipole;
use magtrack_fixtures::alloc::{assert_no_allocation, CountingAllocator};
use magtrack_fixtures::cube::{moment, sensors, sigma, truth, MOMENT, PERTURBATION, WARM_OFFSET};
use magtrack_fixtures::kit::solver as kit;
use magtrack_fixtures::registered;
use magtrack_tracker::pose_problem::{crlb, MagnetTerm, PoseProblem};
use magtrack_tracker::state::{Layout, MagnetStates};
use magtrack_tracker::WeightedSensor;
use nalgebra::{Rotation3, Vector3};
use rand::SeedableRng;
use rand_distr::{Distribution, Normal};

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

/// One of the cube's problems: the sensors, which states are estimated, the truth.
struct Setup {
    name: &'static str,
    sensors: Vec<WeightedSensor>,
    layout: Layout,
    axis: Vector3<f64>,
    background: Vector3<f64>,
}

fn setups() -> Vec<Setup> {
    let tilted = Rotation3::from_euler_angles(0.4, -0.3, 0.2) * Vector3::z();
    let layout = |direction, strength, background| {
        Layout::single(
            MagnetStates {
                direction,
                strength,
            },
            background,
        )
    };
    let none = Vector3::zeros();
    vec![
        Setup {
            name: "3-DOF, 1 sensor",
            sensors: sensors(1),
            layout: Layout::POSITION,
            axis: Vector3::z(),
            background: none,
        },
        Setup {
            name: "3-DOF, 8 sensors",
            sensors: sensors(8),
            layout: Layout::POSITION,
            axis: Vector3::z(),
            background: none,
        },
        Setup {
            name: "5-DOF",
            sensors: sensors(8),
            layout: layout(true, false, false),
            axis: tilted,
            background: none,
        },
        Setup {
            name: "6-DOF",
            sensors: sensors(8),
            layout: layout(true, true, false),
            axis: tilted,
            background: none,
        },
        Setup {
            name: "9-DOF",
            sensors: sensors(8),
            layout: layout(true, true, true),
            axis: tilted,
            background: Vector3::new(20e-6, -10e-6, -35e-6),
        },
    ]
}

/// The exact readings of the setup's truth plus the cube's fixed perturbation.
fn readings(setup: &Setup, model: &dyn FieldModel) -> Vec<SensorReading> {
    let magnet = MagnetState {
        position: truth(),
        moment: setup.axis * MOMENT,
    };
    setup
        .sensors
        .iter()
        .enumerate()
        .map(|(k, s)| {
            let exact = s.to_sensor(&(model.field(&magnet, s.position()) + setup.background));
            let perturbation =
                Vector3::from_fn(|i, _| PERTURBATION * (1.7 * (3 * k + i) as f64 + 0.3).sin());
            SensorReading::new(k, exact + perturbation)
        })
        .collect()
}

/// The warm start's parameters: position off by the fixture's offset, the axis and strength at
/// the truth (the chart centred there), the background zero.
fn warm_start(problem: &PoseProblem) -> Vec<f64> {
    let mut x = vec![0.0; problem.num_params()];
    problem.set_magnet(0, &(truth() + Vector3::from(WARM_OFFSET)), MOMENT, &mut x);
    x
}

#[test]
fn every_solver_converges_where_the_baseline_does_without_allocating() {
    let model = Dipole::with_moment(MOMENT);
    for setup in setups() {
        let readings = readings(&setup, &model);
        let terms = [MagnetTerm::at_moment(&model, &(setup.axis * MOMENT))];
        let mut problem = PoseProblem {
            layout: setup.layout,
            magnets: &terms,
            background: Vector3::zeros(),
            sensors: &setup.sensors,
            readings: &readings,
        };
        let start = warm_start(&problem);
        let baseline = kit::baseline(setup.name, &mut problem, &start);
        for (name, solver) in solvers() {
            let mut instance = solver.instance(problem.num_params(), problem.num_residuals());
            let mut x = start.clone();
            let report = instance.solve(&mut problem, &mut x);
            kit::check_agrees_with_baseline(
                &format!("{name}, {}", setup.name),
                &report,
                &x,
                &baseline,
            );
            assert_no_allocation(&format!("{name}, {}", setup.name), || {
                x.copy_from_slice(&start);
                instance.solve(&mut problem, &mut x)
            });
        }
    }
}

#[test]
fn every_solver_reaches_the_bound_with_white_noise() {
    // The 8-sensor cube, 3-DOF, 1000 trials of white noise at the fixture's sigma: the ratio
    // within 1 +- 4 x 4.5 %.
    const TRIALS: usize = 1000;
    let model = Dipole::with_moment(MOMENT);
    let sensors = sensors(8);
    let magnet = MagnetState {
        position: truth(),
        moment: moment(),
    };
    let bound = crlb(&model, Layout::POSITION, &magnet, &sensors).unwrap();
    let expected = bound.trace();
    let noise = Normal::new(0.0, sigma()).unwrap();
    let terms = [MagnetTerm::at_moment(&model, &moment())];
    for (name, solver) in solvers() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(12);
        let mut sum = 0.0;
        let mut instance = solver.instance(3, 3 * sensors.len());
        for _ in 0..TRIALS {
            let readings: Vec<_> = sensors
                .iter()
                .enumerate()
                .map(|(k, s)| {
                    let exact = s.to_sensor(&model.field(&magnet, s.position()));
                    SensorReading::new(k, exact + Vector3::from_fn(|_, _| noise.sample(&mut rng)))
                })
                .collect();
            let mut problem = PoseProblem::position(&terms, &sensors, &readings);
            let mut x = warm_start(&problem);
            let report = instance.solve(&mut problem, &mut x);
            assert!(report.termination.is_success(), "{name}: {report:?}");
            sum += (Vector3::new(x[0], x[1], x[2]) - truth()).norm_squared();
        }
        let ratio = kit::check_error_at_the_bound(name, sum, TRIALS, expected);
        eprintln!("{name}: mean squared error / trace of the bound = {ratio:.3}");
    }
}
