//! The Riccati interior-point solver agrees with Clarabel (the reference, with tight
//! settings): over thousands of draws of catalog problems and random stabilizable specs
//! (1-6 states, 1-3 inputs), random states, references and horizons, the statuses are the
//! same, and where both are optimal the inputs agree within 1e-5 and the costs within 1e-6
//! relative. The engine's Riccati path (which hands undecided horizons to Clarabel)
//! agrees on every draw; the Riccati solver alone decides almost every draw itself. Both
//! hold as well when the solve starts from the solution of another horizon (the engine's
//! warm chains).

use std::sync::OnceLock;

use mpc_function::SolverSettings;
use mpc_function::clarabel::HorizonSolver;
use mpc_function::qp::{Outcome, QpShape};
use mpc_function::riccati::{RiccatiSettings, RiccatiSolver, WarmStart};
use mpc_function::solvers::{SolverKind, SolverSet};
use mpc_protocol::Status;
use plant_model::spec::RawMatrix;
use plant_model::{Design, ProblemSpec, RawSpec, catalog};
use proptest::prelude::*;

/// A small deterministic generator for the pool of random specs.
struct SplitMix(u64);

impl SplitMix {
    fn next(&mut self) -> f64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^= z >> 31;
        (z >> 11) as f64 / (1u64 << 53) as f64
    }

    fn range(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * self.next()
    }
}

fn diag(values: &[f64]) -> RawMatrix {
    RawMatrix::Rows(
        (0..values.len())
            .map(|i| {
                (0..values.len())
                    .map(|j| if i == j { values[i] } else { 0.0 })
                    .collect()
            })
            .collect(),
    )
}

/// A random spec with `n` states and `m` inputs: `A` scaled to a spectral radius of
/// about 0.8-1.15, random `B`, diagonal costs, box bounds on every state and input, and a
/// terminal set for the smaller ones (`terminal: none` above three states keeps the
/// design of the pool fast).
fn random_spec(rng: &mut SplitMix, n: usize, m: usize, index: usize) -> RawSpec {
    let mut a: Vec<Vec<f64>> = (0..n)
        .map(|_| (0..n).map(|_| rng.range(-1.0, 1.0)).collect())
        .collect();
    let matrix = nalgebra::DMatrix::from_fn(n, n, |i, j| a[i][j]);
    let radius = matrix
        .complex_eigenvalues()
        .iter()
        .fold(0.0f64, |acc, z| acc.max(z.norm()))
        .max(1e-3);
    let scale = rng.range(0.8, 1.15) / radius;
    for row in &mut a {
        for x in row.iter_mut() {
            *x *= scale;
        }
    }
    let b: Vec<Vec<f64>> = (0..n)
        .map(|_| (0..m).map(|_| rng.range(-1.0, 1.0)).collect())
        .collect();
    let q: Vec<f64> = (0..n).map(|_| rng.range(0.1, 10.0)).collect();
    let r: Vec<f64> = (0..m).map(|_| rng.range(0.1, 5.0)).collect();
    let xb: Vec<f64> = (0..n).map(|_| rng.range(0.5, 5.0)).collect();
    let ub: Vec<f64> = (0..m).map(|_| rng.range(0.2, 3.0)).collect();
    RawSpec {
        name: format!("random-{index}-{n}x{m}"),
        description: None,
        dt: 0.05,
        a: Some(RawMatrix::Rows(a)),
        b: Some(RawMatrix::Rows(b)),
        ac: None,
        bc: None,
        dynamics: None,
        c: None,
        q: diag(&q),
        r: diag(&r),
        x_min: Some(xb.iter().map(|x| -x).collect()),
        x_max: Some(xb),
        u_min: Some(ub.iter().map(|x| -x).collect()),
        u_max: Some(ub),
        terminal: Some(if n <= 3 { "invariant" } else { "none" }.into()),
        plant: None,
        state_names: None,
        input_names: None,
        output_names: None,
    }
}

/// The catalog problems and random specs that have a design.
fn pool() -> &'static [(Design, QpShape)] {
    static POOL: OnceLock<Vec<(Design, QpShape)>> = OnceLock::new();
    POOL.get_or_init(|| {
        let mut designs: Vec<Design> = catalog::NAMES
            .iter()
            .map(|name| Design::new(catalog::get(name).unwrap()).unwrap())
            .collect();
        let mut rng = SplitMix(7);
        let mut index = 0;
        for n in 1..=6 {
            for m in 1..=3 {
                let mut made = 0;
                while made < 2 && index < 400 {
                    index += 1;
                    let raw = random_spec(&mut rng, n, m, index);
                    let Ok(spec) = ProblemSpec::from_raw(&raw) else {
                        continue;
                    };
                    if let Ok(design) = Design::new(spec) {
                        designs.push(design);
                        made += 1;
                    }
                }
            }
        }
        assert!(designs.len() > 30, "only {} designs", designs.len());
        designs
            .into_iter()
            .map(|d| {
                let shape = QpShape::new(&d);
                (d, shape)
            })
            .collect()
    })
}

/// The draw: state in the bounds grown by 4 % (some are outside: infeasible without a
/// solve), a reference along the first state where there is one inside the bounds.
fn draw(design: &Design, unit: &[f64], reference: f64) -> (Vec<f64>, plant_model::Equilibrium) {
    let spec = &design.spec;
    let n = spec.states();
    let x0: Vec<f64> = (0..n)
        .map(|i| {
            let (lo, hi) = (spec.x_min[i], spec.x_max[i]);
            let (lo, hi) = if lo.is_finite() && hi.is_finite() {
                (lo, hi)
            } else {
                (-3.0, 3.0)
            };
            let mid = 0.5 * (lo + hi);
            mid + 1.04 * (unit[i] - 0.5) * (hi - lo)
        })
        .collect();
    // A set-point along the first state, kept only if its equilibrium lies inside the
    // state bounds (a controller's set-point does; one far outside makes costs of 1e6
    // that no tolerance on the inputs is meant for).
    let eq = if spec.x_max[0].is_finite() {
        design
            .equilibrium_for_first_state(reference * spec.x_max[0])
            .ok()
            .filter(|eq| (0..n).all(|i| eq.x[i] >= spec.x_min[i] && eq.x[i] <= spec.x_max[i]))
            .unwrap_or_else(|| design.origin())
    } else {
        design.origin()
    };
    (x0, eq)
}

fn assert_agree(label: &str, ours: &Outcome, reference: &Outcome) -> Result<(), TestCaseError> {
    prop_assert_eq!(
        ours.status,
        reference.status,
        "{}: {:?} / {:?}",
        label,
        ours.message,
        reference.message
    );
    if let (Some(a), Some(b)) = (&ours.inputs, &reference.inputs) {
        for (ra, rb) in a.iter().zip(b) {
            for (ua, ub) in ra.iter().zip(rb) {
                prop_assert!((ua - ub).abs() <= 1e-5, "{}: input {} vs {}", label, ua, ub);
            }
        }
        let (ca, cb) = (ours.cost.unwrap(), reference.cost.unwrap());
        prop_assert!(
            (ca - cb).abs() <= 1e-6 * cb.abs().max(1.0),
            "{}: cost {} vs {}",
            label,
            ca,
            cb
        );
    }
    Ok(())
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 3000, failure_persistence: None, ..ProptestConfig::default() })]

    #[test]
    fn riccati_agrees_with_clarabel(
        which in 0usize..1000,
        unit in prop::collection::vec(0.0..1.0f64, 6),
        reference in -1.0..1.0f64,
        horizon in 1usize..=25,
        from in 1usize..=25,
    ) {
        let pool = pool();
        let (design, shape) = &pool[which % pool.len()];
        let (x0, eq) = draw(design, &unit, reference);
        let target = shape.target(&eq);
        let label = format!("{} x0 = {x0:?} r = {:?} N = {horizon}", design.spec.name, eq.x.as_slice());

        let clarabel = HorizonSolver::new(shape, horizon, &SolverSettings::tight())
            .unwrap()
            .solve(shape, &x0, &target);
        let alone = RiccatiSolver::new(shape, horizon, &RiccatiSettings::default())
            .unwrap()
            .solve(shape, &x0, &target);
        // Alone, the Riccati solver is either right or undecided (`failed`).
        if alone.status != Status::Failed {
            assert_agree(&label, &alone, &clarabel)?;
        } else {
            prop_assert_ne!(clarabel.status, Status::Failed, "{}", label);
        }
        // Started from the solution of another horizon (as the engine's warm chains do),
        // it is right or undecided all the same.
        let mut warm = WarmStart::default();
        RiccatiSolver::new(shape, from, &RiccatiSettings::default())
            .unwrap()
            .solve_warm(shape, &x0, &target, &mut warm);
        let warmed = RiccatiSolver::new(shape, horizon, &RiccatiSettings::default())
            .unwrap()
            .solve_warm(shape, &x0, &target, &mut warm);
        let warm_label = format!("{label}, warm from N = {from}");
        if warmed.status != Status::Failed {
            assert_agree(&warm_label, &warmed, &clarabel)?;
        }
        prop_assert_eq!(warm.is_empty(), warmed.status != Status::Optimal, "{}", warm_label);
        // The engine's Riccati path always agrees, cold or warm.
        let settings = (&RiccatiSettings::default(), &SolverSettings::default());
        let mut set = SolverSet::new(SolverKind::Riccati, horizon);
        let engine = set.solve(shape, &x0, &target, settings, None);
        assert_agree(&label, &engine, &clarabel)?;
        let mut warm = WarmStart::default();
        SolverSet::new(SolverKind::Riccati, from).solve(shape, &x0, &target, settings, Some(&mut warm));
        let engine = set.solve(shape, &x0, &target, settings, Some(&mut warm));
        assert_agree(&warm_label, &engine, &clarabel)?;
    }
}
