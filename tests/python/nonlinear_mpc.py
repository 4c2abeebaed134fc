"""The nonlinear MPC of `ball-and-beam-nonlinear` in CasADi, solved by IPOPT: the
independent reference of the function's SQP (test_nonlinear_mpc_reference.py) and the
program the side-by-side benchmark times (mpc-function/benches/casadi_ipopt.py).

Multiple shooting, the ball and beam's equations and RK4 written here, the spec's costs
and bounds, and the design's terminal set of the reference (`harness design --json`,
its tracking design); nothing is taken from the function.
"""

import json
import subprocess
import urllib.request

import casadi as ca
import numpy as np

PROBLEM = "ball-and-beam-nonlinear"
G = 9.80665
DT = 0.05
SUBSTEPS = 4


def design(binary):
    """`harness design PROBLEM --json` of the harness binary at `binary`."""
    done = subprocess.run([str(binary), "design", PROBLEM, "--json"],
                          capture_output=True, text=True, timeout=120)
    if done.returncode != 0:
        raise RuntimeError(done.stderr)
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

    def __init__(self, doc, horizon, tol=1e-12):
        """The program of `horizon` stages for the design `doc`; IPOPT's `tol` (1e-12
        for the reference test, its default 1e-8 for the benchmark)."""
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
                    {"print_level": 0, "tol": tol, "acceptable_iter": 0,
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
