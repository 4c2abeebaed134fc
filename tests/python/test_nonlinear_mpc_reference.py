"""The function's nonlinear MPC (SQP on the Riccati solver) against an independent
reference: CasADi with IPOPT on the same nonlinear program (multiple shooting, the ball
and beam's equations and RK4 written here, the spec's costs and bounds, the design's
terminal set of the reference), over random states near the constraints and random
references. Where both decide, the status is the same; where both are optimal, the cost
agrees to 1e-6 relative and every input to 1e-4.

The design (P, the equilibria and the tracking terminal set) comes from `harness design
--json`; the dynamics, cost and constraints are written out here from the spec's
documented meaning, not taken from the function.
"""

import json
import math
import subprocess
import urllib.request

import casadi as ca
import numpy as np
import pytest

from conftest import _path_from_env

PROBLEM = "ball-and-beam-nonlinear"
G = 9.80665
DT = 0.05
SUBSTEPS = 4


def design():
    binary = _path_from_env("HARNESS_BIN", "target/release/harness")
    if not binary.is_file():
        pytest.fail(f"harness not found at {binary} (HARNESS_BIN); build it with "
                    "`cargo build --release -p harness`", pytrace=False)
    done = subprocess.run([str(binary), "design", PROBLEM, "--json"],
                          capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    return json.loads(done.stdout)


def step(x, u):
    """One 50 ms sample of r' = v, v' = 5/7 (r adot^2 - g sin a), a' = 0.44 V by four
    classical Runge-Kutta steps (the spec's integrator), on CasADi symbols."""
    def f(x):
        adot = 0.44 * u
        return ca.vertcat(x[1], 5.0 / 7.0 * (x[0] * adot**2 - G * ca.sin(x[2])), adot)
    h = DT / SUBSTEPS
    for _ in range(SUBSTEPS):
        k1 = f(x)
        k2 = f(x + h / 2 * k1)
        k3 = f(x + h / 2 * k2)
        k4 = f(x + h * k3)
        x = x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return x


class Reference:
    """The nonlinear MPC of one horizon in CasADi, solved by IPOPT."""

    def __init__(self, doc, horizon):
        spec = doc["spec"]
        q = np.array(spec["Q"])
        r = np.array(spec["R"])
        p = np.array(doc["P"])
        x_min, x_max = spec["x_min"], spec["x_max"]
        u_min, u_max = spec["u_min"], spec["u_max"]
        t = doc["tracking"]
        self.m_x, self.m_u = np.array(t["M_x"]), np.array(t["M_u"])
        h_e, g_t, h_v = np.array(t["H"]), np.array(t["G"]), np.array(t["h"])
        opti = ca.Opti()
        xs = opti.variable(3, horizon + 1)
        us = opti.variable(1, horizon)
        self.x0 = opti.parameter(3)
        self.x_r = opti.parameter(3)
        self.u_r = opti.parameter(1)
        self.theta = opti.parameter(self.m_x.shape[1])
        cost = 0
        opti.subject_to(xs[:, 0] == self.x0)
        for k in range(horizon):
            e = xs[:, k] - self.x_r
            v = us[:, k] - self.u_r
            cost += ca.mtimes([e.T, q, e]) + ca.mtimes([v.T, r, v])
            opti.subject_to(xs[:, k + 1] == step(xs[:, k], us[0, k]))
            opti.subject_to(opti.bounded(u_min[0], us[0, k], u_max[0]))
            if k >= 1:
                for i in range(3):
                    opti.subject_to(opti.bounded(x_min[i], xs[i, k], x_max[i]))
        e_n = xs[:, horizon] - self.x_r
        cost += ca.mtimes([e_n.T, p, e_n])
        opti.subject_to(ca.mtimes(h_e, e_n) <= h_v - ca.mtimes(g_t, self.theta))
        opti.minimize(cost)
        opti.solver("ipopt", {"print_time": False},
                    {"print_level": 0, "tol": 1e-12, "acceptable_iter": 0,
                     "max_iter": 500, "sb": "yes"})
        self.opti, self.xs, self.us, self.cost = opti, xs, us, cost

    def solve(self, x0, r):
        theta = np.linalg.lstsq(self.m_x, np.array([r, 0.0, 0.0]), rcond=None)[0]
        x_r = self.m_x @ theta
        u_r = self.m_u @ theta
        self.opti.set_value(self.x0, x0)
        self.opti.set_value(self.x_r, x_r)
        self.opti.set_value(self.u_r, u_r)
        self.opti.set_value(self.theta, theta)
        # IPOPT from the LQR-free start the function also makes no use of: zeros.
        self.opti.set_initial(self.xs, np.tile(np.array(x0).reshape(3, 1), self.xs.shape[1]))
        self.opti.set_initial(self.us, 0.0)
        try:
            sol = self.opti.solve()
        except RuntimeError:
            status = self.opti.stats()["return_status"]
            return status, None, None
        return (self.opti.stats()["return_status"], float(sol.value(self.cost)),
                np.atleast_1d(sol.value(self.us)))


def solve_remote(url, x0, r, horizons):
    body = json.dumps({"problem": PROBLEM, "state": list(x0), "reference": [r, 0.0, 0.0],
                       "horizons": horizons}).encode()
    request = urllib.request.Request(url + "/v1/solve", data=body,
                                     headers={"Content-Type": "application/json"})
    with urllib.request.urlopen(request, timeout=60) as answer:
        return json.loads(answer.read())["results"]


HORIZONS = [6, 14, 22]


def test_the_sqp_agrees_with_casadi_and_ipopt(mpc_function):
    doc = design()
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
