//! `mpc-bench tolerances`: iterations, solve time and input error of candidate solver
//! settings against a tight solve, on the states a controller meets.

use std::time::{Duration, Instant};

use anyhow::Context;
use mpc_function::SolverSettings;
use mpc_function::clarabel::HorizonSolver;
use mpc_function::qp::{QpShape, Target};
use plant_model::Design;

/// One candidate of the tolerance sweep.
struct Candidate {
    name: &'static str,
    settings: SolverSettings,
}

pub fn run() -> anyhow::Result<()> {
    let base = SolverSettings::default();
    let candidates = [
        Candidate {
            name: "Clarabel's defaults (gap 1e-8 abs and rel, refinement)",
            settings: SolverSettings {
                tol_gap_abs: 1e-8,
                tol_gap_rel: 1e-8,
                tol_feas: 1e-8,
                iterative_refinement: true,
                ..base.clone()
            },
        },
        Candidate {
            name: "gap 1e-7 rel 1e-7, no refinement",
            settings: SolverSettings {
                tol_gap_rel: 1e-7,
                ..base.clone()
            },
        },
        Candidate {
            name: "default (gap 1e-7 abs, 1e-10 rel, no refinement)",
            settings: base.clone(),
        },
        Candidate {
            name: "default with refinement",
            settings: SolverSettings {
                iterative_refinement: true,
                ..base.clone()
            },
        },
        Candidate {
            name: "default without equilibration",
            settings: SolverSettings {
                equilibrate: false,
                ..base.clone()
            },
        },
        Candidate {
            name: "default with gap and feasibility 1e-6",
            settings: SolverSettings {
                tol_gap_abs: 1e-6,
                tol_feas: 1e-6,
                ..base.clone()
            },
        },
        Candidate {
            name: "default with gap and feasibility 1e-8",
            settings: SolverSettings {
                tol_gap_abs: 1e-8,
                tol_feas: 1e-8,
                ..base
            },
        },
    ];
    for name in ["ball-and-beam", "paper-example"] {
        let spec = plant_model::catalog::get(name).context("catalog")?;
        let design = Design::new(spec).context("design")?;
        let cases = tolerance_cases(&design);
        let horizons: Vec<usize> = (1..=25).collect();
        println!(
            "{name}: {} (state, reference) pairs x {} horizons, against SolverSettings::tight()",
            cases.len(),
            horizons.len()
        );
        let tight = SolverSettings::tight();
        let mut reference = Vec::new();
        for &n in &horizons {
            for (x0, shape, target) in &cases {
                let mut solver = HorizonSolver::new(shape, n, &tight)?;
                reference.push(solver.solve(shape, x0, target));
            }
        }
        for candidate in &candidates {
            let mut iterations = 0u64;
            let mut solves = 0u64;
            let (mut max_u0, mut max_plan) = (0.0f64, 0.0f64);
            let mut mismatches = 0usize;
            let mut elapsed = Duration::ZERO;
            let mut k = 0;
            for &n in &horizons {
                for (x0, shape, target) in &cases {
                    let mut solver = HorizonSolver::new(shape, n, &candidate.settings)?;
                    let start = Instant::now();
                    let out = solver.solve(shape, x0, target);
                    elapsed += start.elapsed();
                    let tight = &reference[k];
                    k += 1;
                    iterations += u64::from(out.iterations);
                    solves += 1;
                    if out.status != tight.status {
                        mismatches += 1;
                        continue;
                    }
                    if let (Some(a), Some(b)) = (&out.inputs, &tight.inputs) {
                        max_u0 = max_u0.max((a[0][0] - b[0][0]).abs());
                        for (ra, rb) in a.iter().zip(b) {
                            for (ua, ub) in ra.iter().zip(rb) {
                                max_plan = max_plan.max((ua - ub).abs());
                            }
                        }
                    }
                }
            }
            println!(
                "  {:<55} iterations {:>5.2}, solve {:>6.1} us, max |u0 - tight| {:.1e}, max |u - tight| {:.1e}, status mismatches {}",
                candidate.name,
                iterations as f64 / solves as f64,
                elapsed.as_secs_f64() * 1e6 / solves as f64,
                max_u0,
                max_plan,
                mismatches
            );
        }
    }
    Ok(())
}

/// States a controller meets: a closed loop of the tight MPC (N = 12) through reference
/// steps, each state with the shape and target of its reference.
fn tolerance_cases(design: &Design) -> Vec<(Vec<f64>, QpShape, Target)> {
    let n = design.spec.states();
    let (references, start): (&[(f64, usize)], Vec<f64>) = if n == 3 {
        (&[(0.52, 60), (-0.52, 70), (0.0, 40)], vec![0.0; 3])
    } else {
        (&[(0.0, 60)], vec![3.0, 0.15])
    };
    let tight = SolverSettings::tight();
    let mut cases = Vec::new();
    let mut x = start;
    for &(r, steps) in references {
        let Ok(eq) = design.equilibrium_for_first_state(r) else {
            continue;
        };
        let shape = QpShape::for_reference(design, &eq);
        let target = shape.target(&eq);
        let Ok(mut mpc) = HorizonSolver::new(&shape, 12, &tight) else {
            continue;
        };
        for step in 0..steps {
            let out = mpc.solve(&shape, &x, &target);
            if step % 2 == 0 {
                cases.push((x.clone(), shape.clone(), target.clone()));
            }
            let u = out
                .inputs
                .map_or_else(|| vec![0.0; design.spec.inputs()], |u| u[0].to_vec());
            let next = &design.spec.a * nalgebra::DVector::from_column_slice(&x)
                + &design.spec.b * nalgebra::DVector::from_column_slice(&u);
            x = next.iter().copied().collect();
        }
    }
    cases
}
