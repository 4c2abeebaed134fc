#!/usr/bin/env python3
"""A closed loop of the controller FMU and a simulated plant, from Python.

    python closed_loop.py AssistedController.fmu [my-plant.toml | CATALOG-NAME] [--function-url URL]
    python closed_loop.py AssistedController.fmu --plant-fmu Plant.fmu [--function-url URL]

Steps the controller FMU with fmpy against a numpy simulation of the spec's plant (the
zero-order hold of its model; for a spec with nonlinear `dynamics`, its expressions
integrated by RK4 at ten times the spec's sub-steps, in deviations from the operating
point as the spec's bounds and the FMU's signals are), with a square-wave set-point for
the first state, and
plots the first state, the inputs and the mode to a PNG. Without --function-url the FMU
runs its local LQR alone; with the URL of an MPC function (`mpc-function --listen
127.0.0.1:8080`) it is assisted. The FMU is made for the spec with
`fmu-package --problem my-plant.toml --out MyPlant.fmu`; this script packages nothing.

The plant's spec is by default the FMU's own (`resources/problem.json` inside it), else
the spec file given, else the catalog name given: the FMU's own spec when it has that
name, any other through `harness design NAME --json` ($HARNESS_BIN, else
target/release/harness of this repository, else `harness` on the PATH).

With --plant-fmu the plant is an FMU too (`fmu-package --plant --problem SPEC --out
Plant.fmu` makes the spec's own; any FMI 2.0 Co-Simulation FMU with inputs u[j],
outputs y[i] and x[i] and parameters x0[i] will do): two FMUs stepped by fmpy in one
process, wired y -> y and u -> u. Its spec (for the bounds and names) is the plant
FMU's resources/plant.json, else the controller's.

Timing, as the FMU's documentation says: `doStep(t, h)` reads y(t) and r(t) and sets
the output for the next interval, so the input the FMU gives after doStep(t, h) is
applied to the plant over [t + h, t + 2h). Before the first step it is the FMU's start
value (0).
"""

import argparse
import json
import math
import os
import pathlib
import shutil
import subprocess
import sys
import tempfile
import tomllib
import zipfile

import numpy as np


def load_spec(path):
    """The spec document (JSON or TOML) as a dict."""
    text = pathlib.Path(path).read_text()
    if str(path).endswith(".toml"):
        return tomllib.loads(text)
    return json.loads(text)


FMU_SPEC = "resources/problem.json"


def fmu_spec(fmu_path):
    """The spec the FMU carries (`resources/problem.json`)."""
    with zipfile.ZipFile(fmu_path) as z:
        return json.loads(z.read(FMU_SPEC))


def harness_binary():
    """The harness program that prints catalog specs."""
    if os.environ.get("HARNESS_BIN"):
        return os.environ["HARNESS_BIN"]
    built = pathlib.Path(__file__).resolve().parents[2] / "target/release/harness"
    if built.is_file():
        return str(built)
    return shutil.which("harness")


def catalog_spec(name):
    """A catalog spec, as `harness design NAME --json` prints it."""
    harness = harness_binary()
    if not harness:
        raise SystemExit(
            f"{name!r} is neither a spec file nor the FMU's own spec, and no harness "
            "program prints catalog specs: build it (`cargo build --release -p harness`) "
            "or set HARNESS_BIN"
        )
    done = subprocess.run([harness, "design", name, "--json"], capture_output=True,
                          text=True)
    if done.returncode != 0:
        raise SystemExit(f"{name!r} is not a spec file: {done.stderr.strip()}")
    return json.loads(done.stdout)["spec"]


def resolve_spec(fmu_path, spec=None):
    """The plant's spec: the FMU's own when `spec` is None, else a spec file or a
    catalog name (the FMU's own spec when it has that name). Returns (spec, where)."""
    if spec is None:
        return fmu_spec(fmu_path), f"{fmu_path}:{FMU_SPEC}"
    if pathlib.Path(spec).is_file():
        return load_spec(spec), str(spec)
    own = fmu_spec(fmu_path)
    if own.get("name") == spec:
        return own, f"{fmu_path}:{FMU_SPEC}"
    return catalog_spec(spec), f"catalog {spec}"


def expm(m):
    """Matrix exponential by scaling and squaring with a Taylor series (accurate to
    rounding for the small, well-scaled matrices of a ZOH)."""
    norm = np.linalg.norm(m, np.inf)
    squarings = max(0, int(math.ceil(math.log2(norm))) + 1) if norm > 0.5 else 0
    a = m / 2.0**squarings
    result = np.eye(m.shape[0])
    term = np.eye(m.shape[0])
    for k in range(1, 30):
        term = term @ a / k
        result = result + term
    for _ in range(squarings):
        result = result @ result
    return result


def matrix(value):
    """A spec matrix: rows, or a bare number for 1x1."""
    return np.atleast_2d(np.array(value, dtype=float))


FUNCTIONS = {
    "sin": np.sin, "cos": np.cos, "tan": np.tan, "asin": np.arcsin, "acos": np.arccos,
    "atan": np.arctan, "sinh": np.sinh, "cosh": np.cosh, "tanh": np.tanh, "exp": np.exp,
    "ln": np.log, "log10": np.log10, "sqrt": np.sqrt, "abs": np.abs, "pi": math.pi,
}


class Dynamics:
    """A spec's nonlinear `dynamics`: x' = f(x, u) from its expressions (the spec's
    grammar is Python's with `^` for powers), in physical variables."""

    def __init__(self, section):
        self.states = list(section["states"])
        self.inputs = list(section["inputs"])
        self.parameters = dict(section.get("parameters", {}))
        self.code = [compile(e.replace("^", "**"), f"f[{i}]", "eval")
                     for i, e in enumerate(section["f"])]
        self.x_op = np.array(section.get("x_op", [0.0] * len(self.states)), dtype=float)
        self.u_op = np.array(section.get("u_op", [0.0] * len(self.inputs)), dtype=float)
        self.substeps = int(section["integrator"].get("substeps", 1))

    def f(self, x, u):
        names = {**FUNCTIONS, **self.parameters, **dict(zip(self.states, x)),
                 **dict(zip(self.inputs, u))}
        return np.array([eval(c, {"__builtins__": {}}, names) for c in self.code], dtype=float)

    def step(self, x, u, dt, refinement=10):
        """One sample of RK4 with the input held, in deviations."""
        z, v = x + self.x_op, u + self.u_op
        h = dt / (self.substeps * refinement)
        for _ in range(self.substeps * refinement):
            k1 = self.f(z, v)
            k2 = self.f(z + h / 2 * k1, v)
            k3 = self.f(z + h / 2 * k2, v)
            k4 = self.f(z + h * k3, v)
            z = z + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        return z - self.x_op


class Plant:
    """The spec's model as the plant: x+ = A x + B sat(u), y = C x (or one sample of its
    nonlinear dynamics)."""

    def __init__(self, spec, x0=None):
        dt = float(spec["dt"])
        self.dynamics = None
        if "dynamics" in spec:
            self.dynamics = Dynamics(spec["dynamics"])
            n, m = len(self.dynamics.states), len(self.dynamics.inputs)
            self.A, self.B = None, np.zeros((n, m))
        elif "A" in spec:
            self.A, self.B = matrix(spec["A"]), matrix(spec["B"])
        else:
            ac, bc = matrix(spec["Ac"]), matrix(spec["Bc"])
            n, m = bc.shape
            aug = np.zeros((n + m, n + m))
            aug[:n, :n], aug[:n, n:] = ac, bc
            e = expm(aug * dt)
            self.A, self.B = e[:n, :n], e[:n, n:]
        n, m = self.B.shape
        self.C = matrix(spec["C"]) if "C" in spec else np.eye(n)
        inf = float("inf")
        self.x_min = np.array(spec.get("x_min", [-inf] * n), dtype=float)
        self.x_max = np.array(spec.get("x_max", [inf] * n), dtype=float)
        self.u_min = np.array(spec.get("u_min", [-inf] * m), dtype=float)
        self.u_max = np.array(spec.get("u_max", [inf] * m), dtype=float)
        self.dt = dt
        self.x = np.zeros(n) if x0 is None else np.array(x0, dtype=float)

    def measure(self):
        return self.C @ self.x

    def step(self, u):
        u = np.clip(u, self.u_min, self.u_max)
        if self.dynamics is not None:
            self.x = self.dynamics.step(self.x, u, self.dt)
        else:
            self.x = self.A @ self.x + self.B @ u


def open_slave(fmu_path, instance_name, prefix):
    """An FMU unpacked to a temporary folder and loaded by fmpy's FMU2Slave (not yet
    instantiated): its model description, value references by name, folder, slave."""
    from fmpy import extract, read_model_description
    from fmpy.fmi2 import FMU2Slave

    md = read_model_description(fmu_path)
    vr = {v.name: v.valueReference for v in md.modelVariables}
    folder = tempfile.mkdtemp(prefix=prefix)
    extract(fmu_path, folder)
    slave = FMU2Slave(guid=md.guid, unzipDirectory=folder,
                      modelIdentifier=md.coSimulation.modelIdentifier,
                      instanceName=instance_name)
    return md, vr, folder, slave


def close_slave(slave, folder, terminate=True):
    """Terminates (unless it failed: `terminate` False) and frees an instance of
    `open_slave` and removes its folder."""
    from fmpy.fmi1 import FMICallException

    if terminate:
        try:
            slave.terminate()
        except FMICallException:
            pass  # an instance in the error state refuses it; it is freed all the same
    slave.freeInstance()
    shutil.rmtree(folder, ignore_errors=True)


LOG = []
"""Every message the FMUs log through `cli_callbacks`: (instance, status, message)."""

_CLI_CALLBACKS = None


def cli_callbacks():
    """The logger of the command line: it records every message in LOG, so that an
    FMU's refusal (fmi2Error) is printed as one line. fmpy's proxy of the C-variadic
    logger keeps one process-wide Python logger, so there is one for the process."""
    global _CLI_CALLBACKS
    if _CLI_CALLBACKS is None:
        from ctypes import byref

        from fmpy import calloc, free
        from fmpy.fmi2 import (
            fmi2CallbackAllocateMemoryTYPE,
            fmi2CallbackFreeMemoryTYPE,
            fmi2CallbackFunctions,
            fmi2CallbackLoggerTYPE,
        )
        from fmpy.logging import addLoggerProxy

        def log(env, instance_name, status, category, message):
            LOG.append((instance_name.decode(errors="replace"), status,
                        message.decode(errors="replace")))

        cb = fmi2CallbackFunctions()
        cb.logger = fmi2CallbackLoggerTYPE(log)
        cb.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
        cb.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
        cb._keep = (log, cb.logger, cb.allocateMemory, cb.freeMemory)
        addLoggerProxy(byref(cb))
        _CLI_CALLBACKS = cb
    return _CLI_CALLBACKS


def refusal(error, since=0):
    """One line for an FMI call that failed: the first error message an FMU logged since
    LOG[since] (the FMU's own words, which name the call), else fmpy's."""
    logged = [f"{name}: {message}" for name, status, message in LOG[since:] if status >= 3]
    text = logged[0] if logged else str(error)
    return " ".join(text.split())


class PlantFmu(Plant):
    """A plant FMU as the plant, through fmpy's FMU2Slave: u[j] in, y[i] and x[i] out,
    one fmi2DoStep per sample. The master saturates u at the spec's bounds, as the
    built-in plant does (a plant FMU applies its input as given)."""

    def __init__(self, fmu_path, spec, x0=None, instance_name="plant", callbacks=None):
        super().__init__(spec, x0)
        _, self.vr, self.dir, self.slave = open_slave(fmu_path, instance_name, "plant-fmu-")
        n, m = self.B.shape
        self.refs_u = [self.vr[f"u[{j + 1}]"] for j in range(m)]
        self.refs_y = [self.vr[f"y[{i + 1}]"] for i in range(self.C.shape[0])]
        self.refs_x = [self.vr[f"x[{i + 1}]"] for i in range(n)]
        self.slave.instantiate(callbacks=callbacks)
        try:
            self.slave.setupExperiment(startTime=0.0)
            self.slave.enterInitializationMode()
            self.slave.setReal([self.vr[f"x0[{i + 1}]"] for i in range(n)],
                               list(map(float, self.x)))
            self.slave.exitInitializationMode()
        except Exception:
            self.close(terminate=False)
            raise
        self.t = 0.0
        self.x = np.array(self.slave.getReal(self.refs_x))

    def measure(self):
        return np.array(self.slave.getReal(self.refs_y))

    def step(self, u):
        u = np.clip(u, self.u_min, self.u_max)
        self.slave.setReal(self.refs_u, list(map(float, u)))
        self.slave.doStep(currentCommunicationPoint=self.t, communicationStepSize=self.dt)
        self.t += self.dt
        self.x = np.array(self.slave.getReal(self.refs_x))

    def close(self, terminate=True):
        close_slave(self.slave, self.dir, terminate)


def plant_fmu_spec(plant_fmu_path, fallback):
    """The spec inside a plant FMU (`resources/plant.json`), else `fallback`."""
    with zipfile.ZipFile(plant_fmu_path) as z:
        if "resources/plant.json" in z.namelist():
            return json.loads(z.read("resources/plant.json"))
    return fallback


def square_wave(amplitude, period_s, start_s=0.5):
    """0 until start_s, then +amplitude and -amplitude for half a period each."""

    def r(t):
        if t < start_s - 1e-9:
            return 0.0
        half = int((t - start_s + 1e-9) // (period_s / 2.0))
        return amplitude if half % 2 == 0 else -amplitude

    return r


class ControllerFmu:
    """The controller FMU through fmpy's FMU2Slave, value references by name."""

    def __init__(self, fmu_path, instance_name="controller"):
        self.md, self.vr, self.dir, self.slave = open_slave(fmu_path, instance_name,
                                                            "controller-fmu-")
        self.p = sum(1 for n in self.vr if n.startswith("y["))
        self.m = sum(1 for n in self.vr if n.startswith("u["))
        self.n = sum(1 for n in self.vr if n.startswith("x_hat["))

    def start(self, strings=None, reals=None, callbacks=None):
        """Instantiates and initializes the FMU with these parameters; an instance that
        refuses them (fmi2Error, say a `problem` of other dimensions) is freed and the
        error raised."""
        self.slave.instantiate(callbacks=callbacks)
        try:
            self.slave.setupExperiment(startTime=0.0)
            self.slave.enterInitializationMode()
            for name, value in (strings or {}).items():
                self.slave.setString([self.vr[name]], [value])
            for name, value in (reals or {}).items():
                self.slave.setReal([self.vr[name]], [value])
            self.slave.exitInitializationMode()
        except Exception:
            self.close(terminate=False)
            raise

    def u(self):
        return np.array(self.slave.getReal([self.vr[f"u[{j + 1}]"] for j in range(self.m)]))

    def mode(self):
        return self.slave.getInteger([self.vr["mode"]])[0]

    def step(self, t, h, y, r):
        refs = [self.vr[f"y[{i + 1}]"] for i in range(self.p)] + [self.vr["r"]]
        self.slave.setReal(refs, [*map(float, y), float(r)])
        self.slave.doStep(currentCommunicationPoint=t, communicationStepSize=h)

    def close(self, terminate=True):
        close_slave(self.slave, self.dir, terminate)


def run(fmu_path, spec_path=None, function_url=None, duration_s=8.0, amplitude=None,
        period_s=4.0, setpoint_limit=0.0, problem=None, plant_fmu=None, horizons=None,
        callbacks=None):
    """The closed loop of the plant of `spec_path` (None: the FMU's own spec; else a
    spec file or a catalog name), or of the plant FMU `plant_fmu`; returns the trace as
    arrays per sample and a summary. `callbacks`: the FMUs' fmi2CallbackFunctions
    (None: fmpy's). A refused FMI call raises fmpy's FMICallException."""
    spec, spec_path = resolve_spec(fmu_path, spec_path)
    if plant_fmu:
        spec = plant_fmu_spec(plant_fmu, spec)
        spec_path = f"{plant_fmu}:resources/plant.json"
        plant = PlantFmu(plant_fmu, spec, callbacks=callbacks)
    else:
        plant = Plant(spec)
    fmu = ControllerFmu(fmu_path)
    n, m = plant.B.shape
    if (fmu.n, fmu.m, fmu.p) != (n, m, plant.C.shape[0]):
        if plant_fmu:
            plant.close()
        raise SystemExit(
            f"{fmu_path} is made for {fmu.n} states, {fmu.m} inputs, {fmu.p} outputs; "
            f"{spec_path} has {n}, {m}, {plant.C.shape[0]}: package the FMU for this spec "
            "with `fmu-package --problem SPEC --out FMU`"
        )
    if amplitude is None:
        # Half the way to the nearer bound of the first state (1 when unbounded).
        reach = min(abs(plant.x_min[0]), abs(plant.x_max[0]))
        amplitude = 0.5 * reach if math.isfinite(reach) else 1.0
    reference = square_wave(amplitude, period_s)
    strings = {}
    if function_url:
        strings["cloud_url"] = function_url
    if problem:
        strings["problem"] = problem
    if horizons:
        strings["horizons"] = horizons
    try:
        fmu.start(strings=strings, reals={"setpoint_limit": setpoint_limit},
                  callbacks=callbacks)
    except Exception:
        if plant_fmu:
            plant.close()
        raise
    h = plant.dt
    t_s, x, u, mode, r = [], [], [], [], []
    try:
        for k in range(int(round(duration_s / h))):
            t = k * h
            u_now = fmu.u()  # decided by the previous doStep, applied over [t, t + h)
            t_s.append(t)
            x.append(plant.x.copy())
            u.append(u_now)
            mode.append(fmu.mode())
            r.append(reference(t))
            fmu.step(t, h, plant.measure(), reference(t))
            plant.step(u_now)
    finally:
        fmu.close()
        if plant_fmu:
            plant.close()
    trace = {
        "t": np.array(t_s),
        "x": np.array(x),
        "u": np.array(u),
        "mode": np.array(mode),
        "r": np.array(r),
    }
    over = np.maximum(trace["x"] - plant.x_max, plant.x_min - trace["x"])
    u_over = np.maximum(trace["u"] - plant.u_max, plant.u_min - trace["u"])
    stepped = trace["mode"][1:]  # the first sample is the start value
    summary = {
        "spec": spec["name"],
        "states": n,
        "inputs": m,
        "outputs": int(plant.C.shape[0]),
        "samples": len(t_s),
        "assisted": bool(function_url),
        "plant": "fmu" if plant_fmu else "numpy",
        "mode_shares": {str(k): float(np.mean(stepped == k)) for k in (0, 1, 2)},
        "max_state_violation": float(max(0.0, over.max())),
        "max_state_violation_per_state": [float(max(0.0, v)) for v in over.max(axis=0)],
        "max_input_violation": float(max(0.0, u_over.max())),
        "max_abs_state": [float(v) for v in np.abs(trace["x"]).max(axis=0)],
        "final_tracking_error": float(abs(trace["x"][-1, 0] - trace["r"][-1])),
    }
    return trace, summary, plant, spec


def plot(trace, plant, spec, path, title=None):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(4, 1, figsize=(8, 9), sharex=True,
                             gridspec_kw={"height_ratios": [3, 2, 2, 1]})
    t = trace["t"]
    names = spec.get("state_names") or [f"x{i + 1}" for i in range(plant.B.shape[0])]
    inputs = spec.get("input_names") or [f"u{j + 1}" for j in range(plant.B.shape[1])]
    ax = axes[0]
    ax.plot(t, trace["x"][:, 0], label=names[0])
    ax.step(t, trace["r"], where="post", color="gray", linestyle="--", label="set-point")
    for bound in (plant.x_min[0], plant.x_max[0]):
        if math.isfinite(bound):
            ax.axhline(bound, color="red", linewidth=0.8)
    ax.set_ylabel(names[0])
    ax.legend(loc="upper right")
    # Every state as a share of its bound on the side it is on (|share| > 1: outside).
    ax = axes[1]
    for i in range(trace["x"].shape[1]):
        x = trace["x"][:, i]
        bound = np.where(x >= 0, plant.x_max[i], -plant.x_min[i])
        if np.all(np.isfinite(bound)) and np.all(bound > 0):
            ax.plot(t, x / bound, label=names[i])
    for level in (-1.0, 1.0):
        ax.axhline(level, color="red", linewidth=0.8)
    ax.set_ylabel("state / bound")
    ax.legend(loc="upper right", fontsize="small")
    ax = axes[2]
    for j in range(trace["u"].shape[1]):
        ax.step(t, trace["u"][:, j], where="post", label=inputs[j])
    for bound in np.concatenate([plant.u_min, plant.u_max]):
        if math.isfinite(bound):
            ax.axhline(bound, color="red", linewidth=0.8, linestyle=":")
    ax.set_ylabel("input")
    ax.legend(loc="upper right")
    ax = axes[3]
    ax.step(t, trace["mode"], where="post", color="black")
    ax.set_yticks([0, 1, 2], ["local", "assisted", "transition"])
    ax.set_ylim(-0.3, 2.3)
    ax.set_xlabel("time (s)")
    fig.suptitle(title or spec["name"])
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("fmu", help="the controller FMU (made with fmu-package for this spec)")
    ap.add_argument("spec", nargs="?",
                    help="the plant's problem spec: a JSON/TOML file or a catalog name "
                    "(default: the FMU's own, resources/problem.json)")
    ap.add_argument("--function-url", help="base URL of the MPC function; none: local LQR only")
    ap.add_argument("--duration", type=float, default=8.0, help="simulated seconds (8)")
    ap.add_argument("--amplitude", type=float,
                    help="set-point amplitude of the first state (half its nearer bound)")
    ap.add_argument("--period", type=float, default=4.0, help="set-point period, s (4)")
    ap.add_argument("--setpoint-limit", type=float, default=0.0,
                    help="the FMU's setpoint_limit parameter (0: none)")
    ap.add_argument("--problem", help="the FMU's problem parameter (default: its own spec)")
    ap.add_argument("--horizons", help="the FMU's horizons parameter, e.g. 10-40 (default: its own)")
    ap.add_argument("--plant-fmu", help="a plant FMU (fmu-package --plant) as the plant, "
                    "instead of the numpy simulation of the spec")
    ap.add_argument("--png", default="closed_loop.png", help="where to write the plot")
    ap.add_argument("--summary", help="also write the summary as JSON to this file")
    args = ap.parse_args(argv)
    from fmpy.fmi1 import FMICallException

    since = len(LOG)
    try:
        trace, summary, plant, spec = run(
            args.fmu, args.spec, args.function_url, args.duration, args.amplitude,
            args.period, args.setpoint_limit, args.problem, args.plant_fmu, args.horizons,
            callbacks=cli_callbacks(),
        )
    except FMICallException as e:
        # The FMU refused (a `problem` of other dimensions, a bad parameter): its own
        # message, on one line, and exit status 2.
        print(f"closed_loop.py: {refusal(e, since)}", file=sys.stderr)
        return 2
    how = "assisted" if args.function_url else "local LQR"
    plot(trace, plant, spec, args.png, title=f"{spec['name']} ({how})")
    text = json.dumps(summary, indent=2)
    if args.summary:
        pathlib.Path(args.summary).write_text(text + "\n")
    print(text)
    print(f"wrote {args.png}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
