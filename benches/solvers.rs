//! One warm-started 3-DOF position solve, as the tracker does it every frame: magtrack's
//! Levenberg-Marquardt and Gauss-Newton through the `Solver` trait with a reused `Workspace`,
//! against the `levenberg-marquardt` crate on the identical problem (same residuals, whitened by
//! the same sigma, same analytic Jacobian).
//!
//! Set-up: the cube rig of `magtrack_fixtures::cube` (a 1.04 A m^2 moment along z at
//! (0.03, -0.02, 0.15) m; 1 sensor at the origin, or 8 at the corners of a 40 cm cube; readings =
//! the exact field plus a fixed ~0.1 uT perturbation; warm start = truth + (1, -1, 0.5) mm, about
//! one 125 Hz frame of motion), as the no-allocation tests use it.

use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion};
use levenberg_marquardt::{LeastSquaresProblem, LevenbergMarquardt as CrateLm};
use magtrack_core::{FieldModel, Problem, Solver, Workspace};
use magtrack_dipole::{dipole_field, dipole_field_and_jacobian, Dipole};
use magtrack_fixtures::cube::{moment, readings, sensors, truth, warm_start, MOMENT};
use magtrack_gauss_newton::GaussNewton;
use magtrack_lm::LevenbergMarquardt;
use magtrack_tracker::{PositionProblem, SensorGeometry};
use nalgebra::{Dyn, OMatrix, OVector, Owned, Vector3, U3};
use std::hint::black_box;

/// How close the three solvers' estimates must be, m.
const AGREEMENT: f64 = 1e-9;

/// The same problem as [`PositionProblem`] for the `levenberg-marquardt` crate.
#[derive(Clone)]
struct CrateProblem<'a> {
    moment: Vector3<f64>,
    sensors: &'a [SensorGeometry],
    readings: &'a [(usize, Vector3<f64>)],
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
        for (k, (sensor, reading)) in self.readings.iter().enumerate() {
            let s = &self.sensors[*sensor];
            let predicted = s.rig_to_sensor * dipole_field(&self.moment, &(s.position - self.p));
            let residual = (predicted - reading) * s.weight;
            if !residual.iter().all(|v| v.is_finite()) {
                return None;
            }
            r.fixed_rows_mut::<3>(3 * k).copy_from(&residual);
        }
        Some(r)
    }

    fn jacobian(&self) -> Option<OMatrix<f64, Dyn, U3>> {
        let mut jac = OMatrix::<f64, Dyn, U3>::zeros(3 * self.readings.len());
        for (k, (sensor, _)) in self.readings.iter().enumerate() {
            let s = &self.sensors[*sensor];
            let (_, j) = dipole_field_and_jacobian(&self.moment, &(s.position - self.p));
            let block = s.rig_to_sensor * j.d_position * s.weight;
            jac.fixed_view_mut::<3, 3>(3 * k, 0).copy_from(&block);
        }
        Some(jac)
    }
}

fn solve_3dof(c: &mut Criterion) {
    let model = Dipole::with_moment(MOMENT);
    let lm: Box<dyn Solver> = Box::new(LevenbergMarquardt::default());
    let gn: Box<dyn Solver> = Box::new(GaussNewton::default());
    let crate_lm = CrateLm::new();
    let warm = warm_start();

    let mut group = c.benchmark_group("solve_3dof");
    for count in [1usize, 8] {
        let sensors = sensors(count);
        let readings = readings(&sensors);
        let mut problem = PositionProblem {
            model: &model as &dyn FieldModel,
            moment: moment(),
            sensors: &sensors,
            readings: &readings,
        };
        let crate_problem = CrateProblem {
            moment: moment(),
            sensors: &sensors,
            readings: &readings,
            p: Vector3::from(warm),
        };
        let mut ws = Workspace::new(problem.num_params(), problem.num_residuals());

        // Outside the timed loops: all three must reach the same estimate.
        let mut estimates = Vec::new();
        for (name, solver) in [("magtrack-lm", &lm), ("magtrack-gn", &gn)] {
            let mut x = warm;
            let report = solver.solve(&mut problem, &mut x, &mut ws);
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
            let gap = (estimate - estimates[0].1).norm();
            assert!(
                gap <= AGREEMENT,
                "{count} sensors: {name} ends {gap:e} m from {} ({estimate:?} vs {:?})",
                estimates[0].0,
                estimates[0].1
            );
        }
        eprintln!(
            "{count} sensor(s): estimate - truth = {:?} m",
            (estimates[0].1 - truth()).as_slice()
        );

        for (name, solver) in [("magtrack-lm", &lm), ("magtrack-gn", &gn)] {
            group.bench_function(BenchmarkId::new(name, count), |b| {
                let mut x = warm;
                b.iter(|| {
                    x = warm;
                    let report =
                        black_box(solver.as_ref()).solve(&mut problem, black_box(&mut x), &mut ws);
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

criterion_group!(benches, solve_3dof);
criterion_main!(benches);
