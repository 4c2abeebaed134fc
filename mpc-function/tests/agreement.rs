//! The Riccati interior-point solver agrees with Clarabel (the reference, with tight
//! settings): over 4,000 draws (fixed seed) of the catalog problems and 360 random
//! stabilizable specs (20 for each of 1-6 states and 1-3 inputs), random states,
//! references and horizons, the statuses are the same, and where both are optimal the
//! inputs agree within 1e-5 and the costs within 1e-6 relative. The engine's Riccati path
//! (which hands undecided horizons to Clarabel) agrees on every draw, and the Riccati
//! solver alone decides all but at most [`HANDED_CEILING`] draws itself, so the engine's
//! agreement is the Riccati solver's, not Clarabel's with itself. Both hold as well when
//! the solve starts from the solution of another horizon (the engine's warm chains).

use std::cell::{Cell, RefCell};
use std::collections::HashSet;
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
use proptest::test_runner::{RngSeed, TestRunner};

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
        q: RawMatrix::diagonal(&q),
        r: RawMatrix::diagonal(&r),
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

/// Random specs that have a design, per number of states and inputs.
const PER_SHAPE: usize = 20;

/// The catalog problems and [`PER_SHAPE`] random specs that have a design for each of
/// 1-6 states and 1-3 inputs.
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
                while made < PER_SHAPE && index < 40 * PER_SHAPE * 18 {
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
        let least = catalog::NAMES.len() + 18 * PER_SHAPE * 9 / 10;
        assert!(designs.len() >= least, "only {} designs", designs.len());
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

/// What the draws came to.
#[derive(Default)]
struct Tally {
    draws: Cell<u32>,
    /// Draws that the Riccati solver alone (cold) left undecided: the engine hands them
    /// to Clarabel.
    handed: Cell<u32>,
    /// The same from a warm start.
    handed_warm: Cell<u32>,
    /// Draws the Riccati solver alone decided by iterating (not by the checks before a
    /// solve, which decide a state outside its bounds without a solver).
    iterated: Cell<u32>,
    /// Clarabel's statuses (the reference).
    optimal: Cell<u32>,
    infeasible: Cell<u32>,
    /// Distinct problems drawn.
    problems: RefCell<HashSet<usize>>,
}

fn bump(c: &Cell<u32>) {
    c.set(c.get() + 1);
}

/// Draws of the test.
const DRAWS: u32 = 4000;

/// The most of the [`DRAWS`] draws the Riccati solver alone may leave undecided (and so to
/// Clarabel), cold and again warm. Measured: 1 cold and 1 warm on these draws (seed 17;
/// 0 and 0 with seeds 1 and 2). Eight leaves room for a change of rounding to tip a few
/// hard draws, while a solver that fails one draw in 500 fails the test.
const HANDED_CEILING: u32 = 8;

#[test]
fn riccati_agrees_with_clarabel() {
    let config = ProptestConfig {
        cases: DRAWS,
        failure_persistence: None,
        rng_seed: RngSeed::Fixed(17),
        ..ProptestConfig::default()
    };
    let strategy = (
        0usize..100_000,
        prop::collection::vec(0.0..1.0f64, 6),
        -1.0..1.0f64,
        1usize..=25,
        1usize..=25,
    );
    let tally = Tally::default();
    let result =
        TestRunner::new(config).run(&strategy, |(which, unit, reference, horizon, from)| {
            let pool = pool();
            let (design, shape) = &pool[which % pool.len()];
            tally.problems.borrow_mut().insert(which % pool.len());
            bump(&tally.draws);
            let (x0, eq) = draw(design, &unit, reference);
            let target = shape.target(&eq);
            let label = format!(
                "{} x0 = {x0:?} r = {:?} N = {horizon}",
                design.spec.name,
                eq.x.as_slice()
            );

            let clarabel = HorizonSolver::new(shape, horizon, &SolverSettings::tight())
                .unwrap()
                .solve(shape, &x0, &target);
            match clarabel.status {
                Status::Optimal => bump(&tally.optimal),
                Status::Infeasible => bump(&tally.infeasible),
                _ => {}
            }
            let alone = RiccatiSolver::new(shape, horizon, &RiccatiSettings::default())
                .unwrap()
                .solve(shape, &x0, &target);
            // Alone, the Riccati solver is either right or undecided (`failed`).
            if alone.status != Status::Failed {
                assert_agree(&label, &alone, &clarabel)?;
                if alone.iterations > 0 {
                    bump(&tally.iterated);
                }
            } else {
                bump(&tally.handed);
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
            } else {
                bump(&tally.handed_warm);
            }
            prop_assert_eq!(
                warm.is_empty(),
                warmed.status != Status::Optimal,
                "{}",
                warm_label
            );
            // The engine's Riccati path always agrees, cold or warm.
            let settings = (&RiccatiSettings::default(), &SolverSettings::default());
            let mut set = SolverSet::new(SolverKind::Riccati, horizon);
            let engine = set.solve(shape, &x0, &target, settings, None);
            assert_agree(&label, &engine, &clarabel)?;
            let mut warm = WarmStart::default();
            SolverSet::new(SolverKind::Riccati, from).solve(
                shape,
                &x0,
                &target,
                settings,
                Some(&mut warm),
            );
            let engine = set.solve(shape, &x0, &target, settings, Some(&mut warm));
            assert_agree(&warm_label, &engine, &clarabel)?;
            Ok(())
        });
    if let Err(e) = result {
        panic!("{e}");
    }
    let (draws, problems) = (tally.draws.get(), tally.problems.borrow().len());
    let (handed, handed_warm) = (tally.handed.get(), tally.handed_warm.get());
    let (optimal, infeasible) = (tally.optimal.get(), tally.infeasible.get());
    let iterated = tally.iterated.get();
    eprintln!(
        "{draws} draws of {problems} problems (pool {}): Clarabel optimal {optimal}, infeasible {infeasible}; Riccati alone decided {iterated} by iterating; handed over cold {handed}, warm {handed_warm}",
        pool().len()
    );
    assert_eq!(draws, DRAWS);
    // The draws exercise the solver: most are decided by iterating (measured 2972; the
    // rest are states outside their bounds, decided before any solve), both statuses
    // are common (measured 2188 optimal, 1812 infeasible), and they cover the pool
    // (measured all 364 problems).
    assert!(
        iterated >= DRAWS * 2 / 3,
        "only {iterated} draws decided by iterating"
    );
    assert!(
        optimal >= DRAWS / 4 && infeasible >= DRAWS / 4,
        "{optimal} optimal, {infeasible} infeasible"
    );
    assert!(
        problems >= pool().len() * 9 / 10,
        "only {problems} problems drawn"
    );
    assert!(
        handed <= HANDED_CEILING && handed_warm <= HANDED_CEILING,
        "the Riccati solver alone left {handed} cold and {handed_warm} warm draws of {draws} to Clarabel, more than {HANDED_CEILING}"
    );
}
