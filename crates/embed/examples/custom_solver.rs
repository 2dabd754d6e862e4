//! A solver written outside magtrack, in one file: its options (a serde type with a `typetag`
//! name), an instance that owns its buffers and solves any [`Problem`], and its catalog entry. A
//! rig's `[solver]` names it like the built-in ones (`type = "backtracking-newton"`). Here the
//! repository's two-sensor rig tracks a magnet moving along a short arc twice, once with its own
//! Levenberg-Marquardt and once with this solver, and the example prints, per frame,
//! `t_ns,x_mm,y_mm,z_mm,status` of this solver's pose and how far it is from the other's (um).
//!
//! `cargo run --release -p magtrack-embed --example custom_solver [RIG.toml]` (default:
//! `configs/seed-two-sensors.toml`; its `[solver]` section is replaced by this one).

use magtrack_embed::crates::core::catalog::{KeyInfo, PluginKind};
use magtrack_embed::crates::core::linalg::{spd_inverse, spd_solve};
use magtrack_embed::crates::core::solver_kit::ZERO_COST;
use magtrack_embed::crates::core::{Invalid, Problem, SolveReport, Solver, SolverInstance};
use magtrack_embed::{Assembly, Frame, MagnetState, Pose, Rig, Sample, Session, Termination};
use serde::{Deserialize, Serialize};
use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::Arc;

/// Gauss-Newton steps, each halved until the cost falls: the simplest solver that converges from
/// a warm start. Its options: the iteration limit.
#[derive(Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct BacktrackingNewton {
    #[serde(default = "BacktrackingNewton::default_iterations")]
    max_iterations: u32,
}

impl BacktrackingNewton {
    fn default_iterations() -> u32 {
        50
    }
}

#[typetag::serde(name = "backtracking-newton")]
impl Solver for BacktrackingNewton {
    fn instance(&self, n: usize, m_max: usize) -> Box<dyn SolverInstance> {
        Box::new(Instance {
            max_iterations: self.max_iterations,
            r: vec![0.0; m_max],
            jac: vec![0.0; m_max * n],
            normal: vec![0.0; n * n],
            gradient: vec![0.0; n],
            step: vec![0.0; n],
            trial: vec![0.0; n],
            factor: vec![0.0; n * n],
            covariance: vec![0.0; n * n],
            has_covariance: false,
        })
    }

    fn validate(&self) -> Result<(), Invalid> {
        if self.max_iterations == 0 {
            return Err(Invalid::new("max_iterations", 0, "must be at least 1"));
        }
        Ok(())
    }
}

magtrack_embed::crates::core::register_plugin! {
    kind: PluginKind::Solver,
    name: "backtracking-newton",
    summary: "Gauss-Newton steps halved until the cost falls (an example's)",
    keys: &[KeyInfo { name: "max_iterations", kind: "integer", default: "50", doc: "iteration limit" }],
    example: "max_iterations = 50",
}

/// One solver at work: every buffer its solves need, sized once (a solve allocates nothing), and
/// the covariance of its last solve.
struct Instance {
    max_iterations: u32,
    /// Residuals (m) and Jacobian (m x n), the problem's scratch.
    r: Vec<f64>,
    jac: Vec<f64>,
    /// J^T J (row-major n x n) and J^T r at the estimate.
    normal: Vec<f64>,
    gradient: Vec<f64>,
    step: Vec<f64>,
    trial: Vec<f64>,
    /// Where the Cholesky factor of J^T J is formed.
    factor: Vec<f64>,
    covariance: Vec<f64>,
    has_covariance: bool,
}

/// A step that gains less than this fraction of the cost ends the solve...
const FTOL: f64 = 1e-12;
/// ...or, when the problem's residuals are whitened (its cost is a chi-square), less than this
/// much of it: within 1e-3 standard deviations of the minimum.
const CHI_SQUARE_TOL: f64 = 1e-6;

impl SolverInstance for Instance {
    fn solve(&mut self, problem: &mut dyn Problem, x: &mut [f64]) -> SolveReport {
        let (n, m) = (problem.num_params(), problem.num_residuals());
        // A larger problem than the instance was built for: grow (the tracker never asks).
        self.r.resize(self.r.len().max(m), 0.0);
        self.jac.resize(self.jac.len().max(m * n), 0.0);
        let mut report = SolveReport {
            cost: f64::NAN,
            iterations: 0,
            evaluations: 0,
            termination: Termination::NumericalFailure,
            has_covariance: false,
        };
        self.has_covariance = false;
        let (r, jac) = (&mut self.r[..m], &mut self.jac[..m * n]);
        let Some(mut cost) = problem.linearise(x, r, jac, &mut self.normal, &mut self.gradient)
        else {
            return report;
        };
        report.evaluations = 1;
        report.termination = Termination::MaxIterations;
        while report.iterations < self.max_iterations {
            report.iterations += 1;
            // The Gauss-Newton step: J^T J dx = -J^T r.
            for (s, g) in self.step.iter_mut().zip(&self.gradient) {
                *s = -g;
            }
            if !spd_solve(&self.normal, n, &mut self.factor, &mut self.step) {
                report.termination = Termination::NumericalFailure;
                break;
            }
            // Halve the step until the cost falls; a step that cannot lower it ends the solve.
            let mut length = 1.0;
            let mut improved = None;
            while length > 1e-6 {
                for (t, (xi, si)) in self.trial.iter_mut().zip(x.iter().zip(&self.step)) {
                    *t = xi + length * si;
                }
                report.evaluations += 1;
                if problem.evaluate(&self.trial, &mut self.r[..m], None) {
                    let trial_cost: f64 = self.r[..m].iter().map(|v| v * v).sum();
                    if trial_cost < cost {
                        improved = Some(trial_cost);
                        break;
                    }
                }
                length *= 0.5;
            }
            let Some(new_cost) = improved else {
                report.termination = Termination::ConvergedStep;
                break;
            };
            x.copy_from_slice(&self.trial);
            let gain = cost - new_cost;
            let (r, jac) = (&mut self.r[..m], &mut self.jac[..m * n]);
            report.evaluations += 1;
            match problem.linearise(x, r, jac, &mut self.normal, &mut self.gradient) {
                Some(c) => cost = c,
                None => {
                    report.termination = Termination::NumericalFailure;
                    break;
                }
            }
            if cost < ZERO_COST {
                report.termination = Termination::ConvergedZeroResidual;
                break;
            }
            if gain <= FTOL * cost || (problem.whitened() && gain < CHI_SQUARE_TOL) {
                report.termination = Termination::ConvergedCost;
                break;
            }
        }
        report.cost = cost;
        // The covariance of the estimate: (J^T J)^-1 at it.
        self.has_covariance = spd_inverse(&self.normal, n, &mut self.factor, &mut self.covariance);
        report.has_covariance = self.has_covariance;
        report
    }

    fn covariance(&self) -> Option<&[f64]> {
        self.has_covariance.then_some(self.covariance.as_slice())
    }
}

/// The rig file's text with its `[solver]` section replaced by this solver's.
fn with_this_solver(text: &str) -> Result<String, String> {
    let start = text
        .find("\n[solver]")
        .ok_or("the rig has no [solver] section to replace")?;
    let end = text[start + 1..]
        .find("\n[")
        .map_or(text.len(), |e| start + 1 + e);
    Ok(format!(
        "{}\n[solver]\ntype = \"backtracking-newton\"\n{}",
        &text[..start],
        &text[end..]
    ))
}

/// The poses of a session of `rig` on the magnet's arc.
fn track(rig: &Arc<Rig>) -> Result<Vec<Pose>, String> {
    let mut session =
        Session::new(rig.clone(), Assembly::same_time()).map_err(|e| e.to_string())?;
    let mut poses = Vec::new();
    let mut keep = |pose: &Pose, _: &Frame| poses.push(*pose);
    let magnet = &rig.magnets[0];
    for i in 0..30u64 {
        let angle = i as f64 * 0.05;
        let at = MagnetState {
            position: magnet.position
                + 0.02 * nalgebra::Vector3::new(angle.cos(), angle.sin(), 0.0),
            moment: magnet.direction * magnet.strength,
        };
        for (k, sensor) in rig.sensors.iter().enumerate() {
            let field = sensor
                .pose
                .to_sensor(&magnet.model.field(&at, &sensor.pose.position));
            let sample = Sample {
                sensor: k,
                sequence: None,
                t_ns: i * 8_000_000,
                field,
            };
            session.push(&sample, i * 8_000_000, &mut keep);
        }
    }
    session.finish(&mut keep);
    Ok(poses)
}

fn main() -> ExitCode {
    let path = std::env::args_os().nth(1).map_or_else(
        || PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../configs/seed-two-sensors.toml"),
        PathBuf::from,
    );
    let run = || -> Result<(), String> {
        let text =
            std::fs::read_to_string(&path).map_err(|e| format!("{}: {e}", path.display()))?;
        let theirs = magtrack_embed::parse_rig(&text, &path).map_err(|e| e.to_string())?;
        let ours = magtrack_embed::parse_rig(&with_this_solver(&text)?, &path)
            .map_err(|e| e.to_string())?;
        for (pose, other) in track(&ours)?.iter().zip(&track(&theirs)?) {
            let p = pose.position * 1e3;
            println!(
                "{},{:.4},{:.4},{:.4},{},{:.3}",
                pose.t_ns,
                p.x,
                p.y,
                p.z,
                pose.status.as_str(),
                (pose.position - other.position).norm() * 1e6
            );
        }
        Ok(())
    };
    match run() {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("custom_solver: {e}");
            ExitCode::from(2)
        }
    }
}
