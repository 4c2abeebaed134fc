"""The function's nonlinear MPC (SQP on the Riccati solver) against an independent
reference: CasADi with IPOPT on the same nonlinear program (nonlinear_mpc.py: multiple
shooting, the ball and beam's equations and RK4 written there, the spec's costs and
bounds, the design's terminal set of the reference), over random states near the
constraints and random references. Where both decide, the status is the same; where both
are optimal, the cost agrees to 1e-6 relative and every input to 1e-4.
"""

import math

import numpy as np

from conftest import harness_design
from nonlinear_mpc import PROBLEM, Reference, solve_remote

HORIZONS = [6, 14, 22]


def test_the_sqp_agrees_with_casadi_and_ipopt(mpc_function):
    doc = harness_design(PROBLEM)
    references = {n: Reference(doc, n) for n in HORIZONS}
    rng = np.random.default_rng(20261221)
    x_max = np.array(doc["spec"]["x_max"])
    compared = {"optimal": 0, "infeasible": 0, "undecided": 0}
    draws = 60
    for draw in range(draws):
        # States near the constraints: the ball 0.35 to 0.5 m from the centre (every
        # other draw), moving, the beam tilted.
        x0 = rng.uniform(-1.0, 1.0, 3) * np.array([0.5, 0.3, 0.3])
        if draw % 2 == 0:
            x0[0] = math.copysign(rng.uniform(0.35, 0.5), x0[0])
        assert np.all(np.abs(x0) <= x_max)
        r = float(rng.uniform(-0.45, 0.45))
        results = solve_remote(mpc_function, x0, r, HORIZONS)
        for result in results:
            n = result["horizon"]
            status, cost, inputs = references[n].solve(x0, r)
            where = f"draw {draw}: x0 = {x0.tolist()}, r = {r}, N = {n}"
            ipopt_optimal = status == "Solve_Succeeded"
            ipopt_infeasible = status == "Infeasible_Problem_Detected"
            if result["status"] == "optimal":
                assert ipopt_optimal, f"{where}: the function is optimal, IPOPT {status}"
                assert abs(result["cost"] - cost) <= 1e-6 * abs(cost), \
                    f"{where}: cost {result['cost']} vs IPOPT {cost}"
                ours = np.array(result["inputs"]).reshape(-1)
                assert np.max(np.abs(ours - inputs)) <= 1e-4, \
                    f"{where}: inputs differ by {np.max(np.abs(ours - inputs))}"
                compared["optimal"] += 1
            elif ipopt_optimal:
                # The function decided nothing (failed) or claims infeasibility, which it
                # only does with a proof: a proof contradicts IPOPT's solution.
                assert result["status"] != "infeasible", f"{where}: {result}"
                compared["undecided"] += 1
            if ipopt_infeasible:
                assert result["status"] != "optimal", f"{where}: IPOPT infeasible"
                compared["infeasible"] += 1
    print(compared)
    # The comparison must have compared: a third of the problems are optimal for both
    # (from states near the constraints many are infeasible: the terminal set is robust
    # to the linearization error, hence small, and N = 6 is short), and the function
    # decides nearly every problem IPOPT solves (2026-12-21: 77 optimal for both, 100
    # infeasible for IPOPT and failed for the function, 0 undecided).
    assert compared["optimal"] >= draws * len(HORIZONS) / 3, compared
    assert compared["undecided"] <= 0.05 * compared["optimal"], compared
