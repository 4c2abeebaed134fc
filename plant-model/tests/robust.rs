//! The robust terminal set of a nonlinear spec (`plant_model::robust`): its error bound
//! holds where it claims to, and the local safety claim holds on the nonlinear ball and
//! beam: the governed LQR, from states on the boundary of the set, with set-points at
//! the derived limit, never leaves a bound.

use nalgebra::DVector;
use plant_model::{Design, Plant, PlantConfig, catalog};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn design() -> Design {
    Design::new(catalog::get("ball-and-beam-nonlinear").unwrap()).unwrap()
}

#[test]
fn the_design_is_robust_and_gives_a_safe_range_and_limit() {
    let d = design();
    let robust = d
        .robust
        .as_ref()
        .expect("a nonlinear spec's design is robust");
    let (lo, hi) = robust.setpoint_range;
    // Most of the beam: the paper's +-0.52 m set-points are governed to this range.
    assert!(lo < -0.45 && hi > 0.45, "range {lo}..{hi}");
    assert!(robust.setpoint_limit > 0.0 && robust.setpoint_limit <= hi - lo);
    // The linear spec's design has no robust part and keeps its set.
    let linear = Design::new(catalog::get("ball-and-beam").unwrap()).unwrap();
    assert!(linear.robust.is_none());
    assert!(linear.governed_setpoint(&DVector::zeros(3), 0.3).is_none());
}

#[test]
fn the_error_bound_holds_over_its_box() {
    let d = design();
    let robust = d.robust.as_ref().unwrap();
    let spec = &d.spec;
    let dynamics = spec.dynamics.as_ref().unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    let (n, m) = (spec.states(), spec.inputs());
    let mut largest = vec![0.0f64; n];
    for _ in 0..20_000 {
        // Corners are where the error is largest: draw them often.
        let pick = |lo: f64, hi: f64, rng: &mut ChaCha8Rng| {
            if rng.random_bool(0.3) {
                if rng.random_bool(0.5) { lo } else { hi }
            } else {
                rng.random_range(lo..=hi)
            }
        };
        let x: Vec<f64> = (0..n)
            .map(|i| {
                pick(
                    spec.x_min[i] * robust.scales[i],
                    spec.x_max[i] * robust.scales[i],
                    &mut rng,
                )
            })
            .collect();
        let u: Vec<f64> = (0..m)
            .map(|j| {
                pick(
                    spec.u_min[j] * robust.scales[n + j],
                    spec.u_max[j] * robust.scales[n + j],
                    &mut rng,
                )
            })
            .collect();
        let next = dynamics.step::<f64>(&x, &u);
        let lin =
            &spec.a * DVector::from_column_slice(&x) + &spec.b * DVector::from_column_slice(&u);
        for i in 0..n {
            let w = (next[i] - lin[i]).abs();
            assert!(
                w <= robust.error_bound[i],
                "w[{i}] = {w} > {} at x {x:?}, u {u:?}",
                robust.error_bound[i]
            );
            largest[i] = largest[i].max(w);
        }
    }
    // And it is not vacuous: within a factor 4 of the largest error sampled.
    // (The angle is linear in the input: its bound is the margin alone.)
    for (i, (bound, sampled)) in robust.error_bound.iter().zip(&largest).take(2).enumerate() {
        assert!(
            *bound < 4.0 * sampled,
            "w̄[{i}] {bound} vs sampled {sampled}"
        );
    }
}

/// A point on the boundary of the set of reference `r0`, along `dir` from its rest state.
fn boundary_point(d: &Design, r0: f64, dir: &DVector<f64>) -> DVector<f64> {
    let eq = d.equilibrium_for_first_state(r0).unwrap();
    let set = d.terminal.as_ref().unwrap();
    let inside = |t: f64| set.contains(&(dir * t), &eq.theta, 0.0);
    let (mut a, mut b) = (0.0, 1.0);
    while inside(b) {
        b *= 2.0;
    }
    for _ in 0..60 {
        let c = 0.5 * (a + b);
        if inside(c) { a = c } else { b = c }
    }
    &eq.x + dir * a
}

#[test]
fn the_governed_lqr_keeps_every_bound_on_the_nonlinear_plant_from_the_boundary() {
    let d = design();
    let robust = d.robust.clone().unwrap();
    let spec = &d.spec;
    let (lo, hi) = robust.setpoint_range;
    let limit = robust.setpoint_limit;
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let mut fallbacks = 0usize;
    for case in 0..300 {
        let r0 = rng.random_range(lo..=hi);
        let dir = DVector::from_fn(3, |_, _| rng.random_range(-1.0..=1.0)).normalize();
        let x0 = boundary_point(&d, r0, &dir);
        let mut plant = Plant::new(spec, &PlantConfig::at(x0.iter().copied().collect())).unwrap();
        for k in 0..200 {
            let x = plant.state().clone();
            // A set-point at the limit from the ball, to either side, changing at random.
            let target = if rng.random_bool(0.5) {
                x[0] + limit
            } else {
                x[0] - limit
            };
            if d.setpoint_interval(&x).is_none() {
                fallbacks += 1;
            }
            let reference = d.governed_setpoint(&x, target).unwrap();
            let eq = d.equilibrium_for_first_state(reference).unwrap();
            let u = d.saturate(&d.lqr_input(&x, &eq));
            plant.step(&u).unwrap();
            let next = plant.state();
            assert!(
                d.state_admissible(next, 1e-9),
                "case {case}, step {k}: {next} leaves the bounds (from {x0}, reference {reference})"
            );
            // Inside the set the LQR input is never saturated.
            let unsat = d.lqr_input(&x, &eq);
            assert!(
                d.input_admissible(&unsat, 1e-9),
                "case {case}, step {k}: input {unsat}"
            );
        }
    }
    // The state never left the set of the reference it was governed to.
    assert_eq!(fallbacks, 0, "samples outside every set");
}

/// The ball and beam's nonlinear spec with `substeps` integrator steps per sample.
fn with_substeps(substeps: u32) -> plant_model::ProblemSpec {
    let mut raw = catalog::raw("ball-and-beam-nonlinear").unwrap();
    raw.dynamics.as_mut().unwrap().integrator.substeps = Some(substeps);
    plant_model::ProblemSpec::from_raw(&raw).unwrap()
}

#[test]
fn the_work_floor_stays_below_the_design_time_and_refuses_what_takes_minutes() {
    // A floor: never above what the design takes (or a spec that designs in time
    // would be refused), measured here on a design of about a second.
    let spec = with_substeps(40);
    let floor = Design::work_floor(&spec);
    let started = std::time::Instant::now();
    Design::new(spec).unwrap();
    let took = started.elapsed();
    eprintln!("substeps 40: floor {:?}, design {took:?}", floor.time);
    assert!(
        floor.time <= took,
        "floor {floor:?} above the design's {took:?}"
    );
    // And it refuses what would take hours: a 16-state nonlinear chain has 2^17 boxes.
    let costly = Design::work_floor(&nonlinear_chain(16));
    eprintln!("16-state chain: floor {:?}", costly.time);
    assert!(
        costly.time > std::time::Duration::from_secs(60),
        "{costly:?}"
    );
    assert!(costly.what.contains("4 sub-steps"), "{}", costly.what);
}

/// A chain of `n` states, `x_i' = x_(i+1) - x_i + 0.1 sin(x_i)`, the last driven by `u`,
/// every state within +-1.
fn nonlinear_chain(n: usize) -> plant_model::ProblemSpec {
    let eye: Vec<String> = (0..n)
        .map(|i| {
            let row: Vec<&str> = (0..n).map(|j| if i == j { "1.0" } else { "0.0" }).collect();
            format!("[{}]", row.join(", "))
        })
        .collect();
    let ones = |v: &str| vec![v; n].join(", ");
    let states: Vec<String> = (1..=n).map(|i| format!("\"x{i}\"")).collect();
    let f: Vec<String> = (1..=n)
        .map(|i| {
            if i < n {
                format!("\"x{} - x{i} + 0.1*sin(x{i})\"", i + 1)
            } else {
                format!("\"u - x{i}\"")
            }
        })
        .collect();
    let toml = format!(
        "name = \"chain\"\ndt = 0.05\nQ = [{}]\nR = [[1.0]]\nx_min = [{}]\nx_max = [{}]\n\
         u_min = [-1.0]\nu_max = [1.0]\n[dynamics]\nstates = [{}]\ninputs = [\"u\"]\nf = [{}]\n\
         [dynamics.integrator]\nmethod = \"rk4\"\nsubsteps = 4\n",
        eye.join(", "),
        ones("-1.0"),
        ones("1.0"),
        states.join(", "),
        f.join(", ")
    );
    plant_model::ProblemSpec::from_toml(&toml).unwrap()
}
