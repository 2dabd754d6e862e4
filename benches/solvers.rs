//! One warm-started 3-DOF position solve, as the tracker does it every frame: every registered
//! solver (Levenberg-Marquardt and Gauss-Newton in tree; a new solver plugin is benched by
//! registering, built from its catalog example) through one reused `SolverInstance` each, against the `levenberg-marquardt` crate on the identical problem (same residuals, whitened by
//! the same sigma, same analytic Jacobian).
//!
//! Set-up: the cube rig of `magtrack_fixtures::cube` (a 1.04 A m^2 moment along z at
//! (0.03, -0.02, 0.15) m; 1 sensor at the origin, or 8 at the corners of a 40 cm cube; readings =
//! the exact field plus a fixed ~0.1 uT perturbation; warm start = truth + (1, -1, 0.5) mm, about
//! one 125 Hz frame of motion), as the no-allocation tests use it.
//!
//! `solve_full_state`: the same solvers and the crate on the tracker's full-state problem
//! ([`PoseProblem`]) on the 8-sensor cube, for three layouts of estimated states: 5-DOF (position
//! and the axis's direction), 6-DOF (and strength), 9-DOF (and a uniform background). Truth: the
//! cube's magnet with its axis tilted 30 deg from z (towards x, then 20 deg about z), in a
//! (20, -10, -35) uT background in the 9-DOF case (none otherwise); readings = the exact field
//! plus the cube's fixed ~0.1 uT perturbation. Warm start: position truth + (1, -1, 0.5) mm, the
//! axis 1 deg off (the chart centred on it), strength 1 % high (when estimated; fixed at the truth
//! for 5-DOF), background truth + (0.5, -0.5, 0.25) uT (9-DOF). The crate sees the `PoseProblem`
//! itself through [`CrateAdapter`], so the residuals and Jacobian are identical by construction.
//! As in `solve_3dof` the crate runs at its default tolerances, and magtrack's solves include the
//! covariance at the estimate (the tracker reports it every frame), which the crate's do not.

use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion};
use levenberg_marquardt::{LeastSquaresProblem, LevenbergMarquardt as CrateLm};
use magtrack_core::{FieldModel, MagnetState, Problem, SensorReading, Solver};
use magtrack_dipole::{dipole_field, dipole_field_and_jacobian, Dipole};
use magtrack_fixtures::baseline::CrateAdapter;
use magtrack_fixtures::cube::{
    moment, readings, sensors, truth, warm_start, MOMENT, PERTURBATION, WARM_OFFSET,
};
// How close the solvers' estimates must be: within AGREEMENT_SIGMAS standard deviations of each
// other by the first solve's covariance (magtrack's solves stop within 1e-3 sigma of the minimum,
// the crate at its own ftol; see the fixtures' solver kit).
use magtrack_fixtures::kit::solver::{sigmas_apart, AGREEMENT_SIGMAS};
use magtrack_tracker::pose_problem::{MagnetTerm, PoseProblem};
use magtrack_tracker::state::{DirectionChart, Layout, MagnetStates};
use magtrack_tracker::WeightedSensor;
use nalgebra::{Dyn, OMatrix, OVector, Owned, Rotation3, Unit, Vector3, U3};
use std::hint::black_box;

/// The 3-DOF [`PoseProblem`] written out for the `levenberg-marquardt` crate, fixed-size (3
/// parameters) as the crate works best.
#[derive(Clone)]
struct CrateProblem<'a> {
    moment: Vector3<f64>,
    sensors: &'a [WeightedSensor],
    readings: &'a [SensorReading],
    p: Vector3<f64>,
}

impl LeastSquaresProblem<f64, Dyn, U3> for CrateProblem<'_> {
    type ResidualStorage = Owned<f64, Dyn>;
    type JacobianStorage = Owned<f64, Dyn, U3>;
    type ParameterStorage = Owned<f64, U3>;

    fn set_params(&mut self, x: &Vector3<f64>) {
        self.p = *x;
    }

    fn params(&self) -> Vector3<f64> {
        self.p
    }

    fn residuals(&self) -> Option<OVector<f64, Dyn>> {
        let mut r = OVector::<f64, Dyn>::zeros(3 * self.readings.len());
        for (k, reading) in self.readings.iter().enumerate() {
            let s = &self.sensors[reading.sensor];
            let field = dipole_field(&self.moment, &(s.position() - self.p));
            r.fixed_rows_mut::<3>(3 * k)
                .copy_from(&s.residual(&field, &reading.field)?);
        }
        Some(r)
    }

    fn jacobian(&self) -> Option<OMatrix<f64, Dyn, U3>> {
        let mut jac = OMatrix::<f64, Dyn, U3>::zeros(3 * self.readings.len());
        for (k, SensorReading { sensor, .. }) in self.readings.iter().enumerate() {
            let s = &self.sensors[*sensor];
            let (_, j) = dipole_field_and_jacobian(&self.moment, &(s.position() - self.p));
            let block = s.rig_to_sensor() * j.d_position * s.weight;
            jac.fixed_view_mut::<3, 3>(3 * k, 0).copy_from(&block);
        }
        Some(jac)
    }
}

fn solve_3dof(c: &mut Criterion) {
    let model = Dipole::with_moment(MOMENT);
    let solvers = registered_solvers();
    let crate_lm = CrateLm::new();
    let warm = warm_start();

    let mut group = c.benchmark_group("solve_3dof");
    for count in [1usize, 8] {
        let sensors = sensors(count);
        let readings = readings(&sensors);
        let magnet = [MagnetTerm::at_moment(&model, &moment())];
        let mut problem = PoseProblem::position(&magnet, &sensors, &readings);
        let crate_problem = CrateProblem {
            moment: moment(),
            sensors: &sensors,
            readings: &readings,
            p: Vector3::from(warm),
        };
        let mut instances: Vec<_> = solvers
            .iter()
            .map(|(_, solver)| solver.instance(problem.num_params(), problem.num_residuals()))
            .collect();

        // Outside the timed loops: all three must reach the same estimate.
        let mut estimates = Vec::new();
        for (&(name, _), instance) in solvers.iter().zip(&mut instances) {
            let mut x = warm;
            let report = instance.solve(&mut problem, &mut x);
            assert!(
                report.termination.is_success(),
                "{name}, {count} sensors: {report:?}"
            );
            eprintln!(
                "{name:>16}, {count} sensor(s): {} iterations, {} evaluations, cost {:.6e}, {:?}",
                report.iterations, report.evaluations, report.cost, report.termination
            );
            estimates.push((name, Vector3::from(x)));
        }
        let covariance = instances[0].covariance().expect("a covariance").to_vec();
        let (solved, report) = crate_lm.minimize(crate_problem.clone());
        assert!(
            report.termination.was_successful(),
            "levenberg-marquardt crate, {count} sensors: {report:?}"
        );
        eprintln!(
            "{:>16}, {count} sensor(s): {} evaluations, cost {:.6e}, {:?}",
            "crate-lm",
            report.number_of_evaluations,
            2.0 * report.objective_function,
            report.termination
        );
        estimates.push(("crate-lm", solved.p));
        for (name, estimate) in &estimates[1..] {
            let apart = sigmas_apart(&covariance, estimate.as_slice(), estimates[0].1.as_slice());
            assert!(
                apart <= AGREEMENT_SIGMAS,
                "{count} sensors: {name} ends {apart:e} sigma from {} ({estimate:?} vs {:?})",
                estimates[0].0,
                estimates[0].1
            );
        }
        eprintln!(
            "{count} sensor(s): estimate - truth = {:?} m",
            (estimates[0].1 - truth()).as_slice()
        );

        for (&(name, _), instance) in solvers.iter().zip(&mut instances) {
            group.bench_function(BenchmarkId::new(name, count), |b| {
                let mut x = warm;
                b.iter(|| {
                    x = warm;
                    let report = black_box(&mut *instance).solve(&mut problem, black_box(&mut x));
                    black_box(report)
                })
            });
        }
        group.bench_function(BenchmarkId::new("crate-lm", count), |b| {
            b.iter(|| {
                let mut p = crate_problem.clone();
                p.p = Vector3::from(warm);
                black_box(crate_lm).minimize(black_box(p))
            })
        });
    }
    group.finish();
}

/// Every registered solver (each from its catalog example), the levenberg-marquardt plugin
/// first: the one the others' estimates are compared with.
fn registered_solvers() -> Vec<(&'static str, Box<dyn Solver>)> {
    magtrack_lm::link();
    magtrack_gauss_newton::link();
    let mut solvers = magtrack_fixtures::registered::solvers();
    solvers.sort_by_key(|(name, _)| *name != "levenberg-marquardt");
    solvers
}

/// What a full-state solve is judged on: the magnet and the background (rig frame, T).
struct Estimate {
    magnet: MagnetState,
    background: Vector3<f64>,
}

/// Which states a case estimates besides position and direction.
#[derive(Clone, Copy)]
struct Case {
    name: &'static str,
    strength: bool,
    background: bool,
}

/// Reads the estimate from a [`PoseProblem`]'s parameters.
type ReadEstimate = fn(&PoseProblem<'_>, &[f64]) -> Estimate;

/// The bench's one use of the [`PoseProblem`] API (kept here alone, as it may change): calls
/// `f` with one magnet's problem for `case`, its chart centred on the warm start's axis and its
/// strength scale the warm start's, the parameters of the warm start, and a reader of the
/// estimate from a parameter vector.
fn with_pose_problem<R>(
    model: &dyn FieldModel,
    case: Case,
    warm: &Estimate,
    sensors: &[WeightedSensor],
    readings: &[SensorReading],
    f: impl FnOnce(&mut PoseProblem<'_>, &[f64], ReadEstimate) -> R,
) -> R {
    let states = MagnetStates {
        direction: true,
        strength: case.strength,
    };
    let strength = warm.magnet.moment.norm();
    let magnets = [MagnetTerm {
        model,
        chart: DirectionChart::at(&warm.magnet.moment),
        strength,
    }];
    let mut problem = PoseProblem {
        layout: Layout::single(states, case.background),
        magnets: &magnets,
        background: warm.background,
        sensors,
        readings,
    };
    let mut x = vec![0.0; problem.num_params()];
    problem.set_magnet(0, &warm.magnet.position, strength, &mut x);
    problem.set_background(&warm.background, &mut x);
    let read = |problem: &PoseProblem<'_>, x: &[f64]| Estimate {
        magnet: problem.state(x, 0),
        background: problem.background_at(x),
    };
    f(&mut problem, &x, read)
}

/// The angle between two vectors, rad, accurate when small (unlike the arc cosine).
fn angle(a: &Vector3<f64>, b: &Vector3<f64>) -> f64 {
    a.cross(b).norm().atan2(a.dot(b))
}

/// Every sensor's reading of `magnet` in `background` (rig frame): the exact field plus the
/// cube fixture's fixed perturbation (amplitude [`PERTURBATION`]).
fn full_state_readings(
    model: &dyn FieldModel,
    sensors: &[WeightedSensor],
    magnet: &MagnetState,
    background: &Vector3<f64>,
) -> Vec<SensorReading> {
    sensors
        .iter()
        .enumerate()
        .map(|(k, s)| {
            let exact = s.to_sensor(&(model.field(magnet, s.position()) + background));
            let perturbation =
                Vector3::from_fn(|i, _| PERTURBATION * (1.7 * (3 * k + i) as f64 + 0.3).sin());
            SensorReading::new(k, exact + perturbation)
        })
        .collect()
}

fn solve_full_state(c: &mut Criterion) {
    let model = Dipole::with_moment(MOMENT);
    let solvers = registered_solvers();
    let crate_lm = CrateLm::new();
    let sensors = sensors(8);

    // The truth: the axis 30 deg from z, turned 20 deg about z.
    let (tilt, azimuth) = (30f64.to_radians(), 20f64.to_radians());
    let axis = Vector3::new(
        tilt.sin() * azimuth.cos(),
        tilt.sin() * azimuth.sin(),
        tilt.cos(),
    );
    // The warm start's axis: 1 deg off, turned about a perpendicular to the true one.
    let across = Unit::new_normalize(
        axis.cross(&Vector3::z()).normalize() + axis.cross(&Vector3::x()).normalize(),
    );
    let warm_axis = Rotation3::from_axis_angle(&across, 1f64.to_radians()) * axis;

    let mut group = c.benchmark_group("solve_full_state");
    for case in [
        Case {
            name: "5dof",
            strength: false,
            background: false,
        },
        Case {
            name: "6dof",
            strength: true,
            background: false,
        },
        Case {
            name: "9dof",
            strength: true,
            background: true,
        },
    ] {
        let name = case.name;
        let truth = Estimate {
            magnet: MagnetState {
                position: truth(),
                moment: axis * MOMENT,
            },
            background: if case.background {
                Vector3::new(20e-6, -10e-6, -35e-6)
            } else {
                Vector3::zeros()
            },
        };
        // A strength not estimated is held at the truth, a background not estimated at zero.
        let warm = Estimate {
            magnet: MagnetState {
                position: truth.magnet.position + Vector3::from(WARM_OFFSET),
                moment: warm_axis * if case.strength { 1.01 * MOMENT } else { MOMENT },
            },
            background: if case.background {
                truth.background + Vector3::new(0.5e-6, -0.5e-6, 0.25e-6)
            } else {
                truth.background
            },
        };
        let readings = full_state_readings(&model, &sensors, &truth.magnet, &truth.background);
        with_pose_problem(
            &model,
            case,
            &warm,
            &sensors,
            &readings,
            |problem, warm_x, read| {
                let mut instances: Vec<_> = solvers
                    .iter()
                    .map(|(_, solver)| {
                        solver.instance(problem.num_params(), problem.num_residuals())
                    })
                    .collect();

                // Outside the timed loops: all three must reach the same estimate.
                let mut estimates = Vec::new();
                for (&(solver_name, _), instance) in solvers.iter().zip(&mut instances) {
                    let mut x = warm_x.to_vec();
                    let report = instance.solve(problem, &mut x);
                    assert!(
                        report.termination.is_success(),
                        "{solver_name}, {name}: {report:?}"
                    );
                    eprintln!(
                    "{solver_name:>16}, {name}: {} iterations, {} evaluations, cost {:.6e}, {:?}",
                    report.iterations, report.evaluations, report.cost, report.termination
                );
                    estimates.push((solver_name, read(problem, &x), x));
                }
                let covariance = instances[0].covariance().expect("a covariance").to_vec();
                let (solved, report) = crate_lm.minimize(CrateAdapter::new(problem, warm_x));
                assert!(
                    report.termination.was_successful(),
                    "levenberg-marquardt crate, {name}: {report:?}"
                );
                eprintln!(
                    "{:>16}, {name}: {} evaluations, cost {:.6e}, {:?}",
                    "crate-lm",
                    report.number_of_evaluations,
                    2.0 * report.objective_function,
                    report.termination
                );
                let crate_x = solved.params();
                estimates.push((
                    "crate-lm",
                    read(problem, crate_x.as_slice()),
                    crate_x.as_slice().to_vec(),
                ));
                let (reference, r, reference_x) = &estimates[0];
                for (solver_name, e, x) in &estimates[1..] {
                    let position = (e.magnet.position - r.magnet.position).norm();
                    let axis = angle(&e.magnet.moment, &r.magnet.moment);
                    let strength = (e.magnet.moment.norm() / r.magnet.moment.norm() - 1.0).abs();
                    let background = (e.background - r.background).norm();
                    let apart = sigmas_apart(&covariance, x, reference_x);
                    eprintln!(
                        "{name}: {solver_name} - {reference}: {apart:.1e} sigma; position \
                     {position:.1e} m, axis {axis:.1e} rad, strength {strength:.1e}, background \
                     {background:.1e} T"
                    );
                    assert!(
                        apart <= AGREEMENT_SIGMAS,
                        "{name}: {solver_name} disagrees with {reference}"
                    );
                }
                eprintln!(
                    "{name}: estimate - truth: position {:?} m, axis {:.2e} rad, strength {:.2e}, \
                 background {:?} T",
                    (r.magnet.position - truth.magnet.position).as_slice(),
                    angle(&r.magnet.moment, &truth.magnet.moment),
                    r.magnet.moment.norm() / MOMENT - 1.0,
                    (r.background - truth.background).as_slice()
                );

                for (&(solver_name, _), instance) in solvers.iter().zip(&mut instances) {
                    group.bench_function(BenchmarkId::new(solver_name, name), |b| {
                        let mut x = warm_x.to_vec();
                        b.iter(|| {
                            x.copy_from_slice(warm_x);
                            let report =
                                black_box(&mut *instance).solve(problem, black_box(&mut x));
                            black_box(report)
                        })
                    });
                }
                group.bench_function(BenchmarkId::new("crate-lm", name), |b| {
                    b.iter(|| {
                        let adapter = CrateAdapter::new(&mut *problem, black_box(warm_x));
                        black_box(black_box(crate_lm).minimize(adapter).1)
                    })
                });
            },
        );
    }
    group.finish();
}

criterion_group!(benches, solve_3dof, solve_full_state);
criterion_main!(benches);
