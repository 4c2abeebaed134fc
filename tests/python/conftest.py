"""Shared fixtures of the FMU checks: the packaged FMU, FMUs of other specs packaged
by the real `fmu-package`, the real MPC function on a loopback port, and the
ball-and-beam plant.

Paths come from the environment, as the repository's test command sets them:
FMU_PATH (default target/fmu/AssistedController.fmu), MPC_FUNCTION_BIN (default
target/release/mpc-function) and FMU_PACKAGE_BIN (default target/release/fmu-package,
next to libcontroller_fmu.so) and HARNESS_BIN (default target/release/harness), relative
to the repository root. A missing file is a failure with the command that builds it
(`require_file`), never a silent skip.
"""

import json
import math
import os
import pathlib
import shutil
import socket
import subprocess
import tempfile
import time
import urllib.request

import numpy as np
import pytest

REPO_ROOT = pathlib.Path(__file__).resolve().parents[2]

DT = 0.05
GRAVITY = 9.80665
X_MAX = np.array([0.55, 10.0, np.pi / 4])
U_MAX = 10.0


def _path_from_env(var, default):
    value = os.environ.get(var)
    path = pathlib.Path(value) if value else REPO_ROOT / default
    return path if path.is_absolute() else REPO_ROOT / path


def require_file(var, default, what, build):
    """The file at $var (else `default`), relative to the repository root; a test
    failure naming `what` and the command `build` that makes it when it is missing."""
    path = _path_from_env(var, default)
    if not path.is_file():
        pytest.fail(f"{what} not found at {path} ({var}); build it with `{build}`",
                    pytrace=False)
    return path


def harness_design(problem):
    """`harness design PROBLEM --json` ($HARNESS_BIN, else target/release/harness):
    the discrete model, the spec and its fingerprint."""
    harness = require_file("HARNESS_BIN", "target/release/harness", "harness binary",
                           "cargo build --release -p harness")
    done = subprocess.run([str(harness), "design", str(problem), "--json"],
                          capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    return json.loads(done.stdout)


@pytest.fixture(scope="session")
def fmu_path():
    path = require_file("FMU_PATH", "target/fmu/AssistedController.fmu", "FMU",
                        "cargo run --release -p controller-fmu --bin fmu-package")
    return str(path)


@pytest.fixture(scope="session")
def model_description(fmu_path):
    from fmpy import read_model_description

    return read_model_description(fmu_path)


@pytest.fixture(scope="session")
def unzipped(fmu_path):
    from fmpy import extract

    directory = tempfile.mkdtemp(prefix="assisted-fmu-")
    extract(fmu_path, directory)
    yield directory
    shutil.rmtree(directory, ignore_errors=True)


class Fmu:
    """An FMU2Slave with value references by name and the usual start-up sequence."""

    def __init__(self, model_description, unzipped, name="controller", logger=None):
        from fmpy.fmi2 import FMU2Slave

        self.md = model_description
        self.vr = {v.name: v.valueReference for v in model_description.modelVariables}
        self.slave = FMU2Slave(
            guid=model_description.guid,
            unzipDirectory=unzipped,
            modelIdentifier=model_description.coSimulation.modelIdentifier,
            instanceName=name,
        )
        self.callbacks = logger
        self.slave.instantiate(callbacks=logger)
        self.t = 0.0
        self.freed = False

    def init(self, strings=None, reals=None):
        self.slave.setupExperiment(startTime=0.0)
        self.slave.enterInitializationMode()
        for name, value in (strings or {}).items():
            self.slave.setString([self.vr[name]], [value])
        for name, value in (reals or {}).items():
            self.slave.setReal([self.vr[name]], [value])
        self.slave.exitInitializationMode()

    def real(self, *names):
        values = self.slave.getReal([self.vr[n] for n in names])
        return values[0] if len(names) == 1 else values

    def integer(self, name):
        return self.slave.getInteger([self.vr[name]])[0]

    def step(self, y, r):
        self.slave.setReal([self.vr["y[1]"], self.vr["y[2]"], self.vr["r"]], [y[0], y[1], r])
        self.slave.doStep(currentCommunicationPoint=self.t, communicationStepSize=DT)
        self.t += DT

    def free(self):
        if not self.freed:
            self.freed = True
            self.slave.freeInstance()


@pytest.fixture
def make_fmu(model_description, unzipped):
    """Instances are freed at the end of the test, in reverse order."""
    made = []

    def make(name="controller"):
        fmu = Fmu(model_description, unzipped, name=name, logger=callbacks())
        made.append(fmu)
        return fmu

    yield make
    for fmu in reversed(made):
        fmu.free()


class BallAndBeam:
    """The catalog's ball and beam, discretized by zero-order hold at 0.05 s (closed
    form for the triple integrator x1' = x2, x2' = -(5/7) g x3, x3' = 0.44 u)."""

    def __init__(self, x0=(0.0, 0.0, 0.0)):
        k = -(5.0 / 7.0) * GRAVITY
        b = 0.44
        h = DT
        self.A = np.array([[1.0, h, k * h * h / 2.0], [0.0, 1.0, k * h], [0.0, 0.0, 1.0]])
        self.B = np.array([k * b * h**3 / 6.0, k * b * h * h / 2.0, b * h])
        self.C = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
        self.x = np.array(x0, dtype=float)

    def measure(self):
        return self.C @ self.x

    def step(self, u):
        self.x = self.A @ self.x + self.B * float(np.clip(u, -U_MAX, U_MAX))


def ball_and_beam_rk4(x, V, h, steps):
    """The ball and beam's physics, r' = v, v' = 5/7 (r adot^2 - g sin a),
    a' = adot = 0.44 V, integrated by `steps` classical RK4 steps of `h` with the input
    `V` held: the independent reference of the nonlinear tests."""

    def f(x):
        adot = 0.44 * V
        return np.array([x[1], 5.0 / 7.0 * (x[0] * adot * adot - GRAVITY * math.sin(x[2])),
                         adot])

    x = np.array(x, dtype=float)
    for _ in range(steps):
        k1 = f(x)
        k2 = f(x + h / 2 * k1)
        k3 = f(x + h / 2 * k2)
        k4 = f(x + h * k3)
        x = x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return x


def reference(t):
    """The paper's reference schedule (section VI)."""
    if t < 0.5 - 1e-9:
        return 0.0
    if t < 4.0 - 1e-9:
        return 0.52
    if t < 6.5 - 1e-9:
        return -0.52
    if t < 9.0 - 1e-9:
        return 0.52
    return -0.52


def closed_loop(fmu, seconds):
    """Co-simulation of the FMU and the plant; returns arrays per sample."""
    plant = BallAndBeam()
    rows = []
    for _ in range(int(round(seconds / DT))):
        u = fmu.real("u[1]")
        rows.append((fmu.t, *plant.x, u, fmu.integer("mode"), fmu.real("beta")))
        fmu.step(plant.measure(), reference(fmu.t))
        plant.step(u)
    trace = np.array(rows)
    return {
        "t": trace[:, 0],
        "x": trace[:, 1:4],
        "u": trace[:, 4],
        "mode": trace[:, 5].astype(int),
        "beta": trace[:, 6],
    }


def settle_time(trace, from_s, target, tol):
    """Seconds after from_s until the ball is first within tol of target."""
    ks = np.nonzero((trace["t"] >= from_s - 1e-9) & (np.abs(trace["x"][:, 0] - target) <= tol))[0]
    return trace["t"][ks[0]] - from_s if len(ks) else np.inf


def _free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _die_with_parent():
    """In the child: SIGTERM when pytest dies, so a crashed run leaves no server behind
    (Linux prctl PR_SET_PDEATHSIG)."""
    import ctypes
    import signal

    ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGTERM)


def _start_function(extra_env=None, extra_args=()):
    """Starts the real mpc-function binary on a free loopback port; returns the process
    and its base URL once /health answers."""
    binary = require_file("MPC_FUNCTION_BIN", "target/release/mpc-function",
                          "mpc-function binary", "cargo build --release -p mpc-function")
    port = _free_port()
    url = f"http://127.0.0.1:{port}"
    env = dict(os.environ, **(extra_env or {}))
    proc = subprocess.Popen(
        [str(binary), "--listen", f"127.0.0.1:{port}", *extra_args],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        env=env,
        preexec_fn=_die_with_parent,
    )
    deadline = time.monotonic() + 30.0
    while True:
        try:
            with urllib.request.urlopen(url + "/health", timeout=1.0) as r:
                if r.status == 200:
                    return proc, url
        except OSError:
            pass
        if proc.poll() is not None:
            pytest.fail(f"mpc-function exited with {proc.returncode}", pytrace=False)
        if time.monotonic() > deadline:
            proc.kill()
            pytest.fail("mpc-function did not answer /health within 30 s", pytrace=False)
        time.sleep(0.05)


def _stop(proc):
    proc.terminate()
    try:
        proc.wait(timeout=10)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait()


@pytest.fixture(scope="session")
def mpc_function():
    """The real MPC function on loopback; yields its base URL."""
    proc, url = _start_function()
    yield url
    _stop(proc)


SPECS_DIR = pathlib.Path(__file__).resolve().parent / "specs"


@pytest.fixture(scope="session")
def mpc_function_with_specs():
    """The real MPC function with the spec files of tests/python/specs loaded
    (`--problems`); yields its base URL."""
    proc, url = _start_function(extra_args=("--problems", str(SPECS_DIR)))
    yield url
    _stop(proc)


def package_fmu(problem, out, model_identifier):
    """Runs the real fmu-package for `problem` (catalog name or spec file)."""
    binary = require_file("FMU_PACKAGE_BIN", "target/release/fmu-package", "fmu-package",
                          "cargo build --release -p controller-fmu")
    done = subprocess.run(
        [str(binary), "--no-build", "--problem", str(problem), "--out", str(out),
         "--model-identifier", model_identifier],
        capture_output=True, text=True, timeout=120,
    )
    assert done.returncode == 0, done.stderr
    return str(out)


API_KEY = "test-key-0123"


@pytest.fixture(scope="session")
def mpc_function_with_key():
    """The real MPC function requiring `Authorization: Bearer API_KEY`."""
    proc, url = _start_function({"MPC_API_KEY": API_KEY})
    yield url
    _stop(proc)


_LOG = []
"""Every log message of every instance: (instance name, status, category, message)."""

_CALLBACKS = None


def callbacks():
    """The one fmi2CallbackFunctions of the test session, made on first use.

    fmpy's native logger proxy (which formats the C-variadic call) keeps a single
    process-wide pointer to the Python logger, so there must be exactly one logger for
    the whole session, alive until the end: it records into _LOG.
    """
    global _CALLBACKS
    if _CALLBACKS is None:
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
            _LOG.append((instance_name.decode(), status, category.decode(), message.decode()))

        cb = fmi2CallbackFunctions()
        cb.logger = fmi2CallbackLoggerTYPE(log)
        cb.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
        cb.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
        # Keep the ctypes function objects alive with the struct.
        cb._keep = (log, cb.logger, cb.allocateMemory, cb.freeMemory)
        addLoggerProxy(byref(cb))
        _CALLBACKS = cb
    return _CALLBACKS


class LogCapture:
    """The messages one instance (by name) logs from now on."""

    def __init__(self, instance_name):
        self.name = instance_name
        self.start = len(_LOG)

    @property
    def messages(self):
        return [(s, c, m) for n, s, c, m in _LOG[self.start:] if n == self.name]

    def errors(self):
        return [m for s, _, m in self.messages if s == 3]
