"""The FMU of a nonlinear spec (`ball-and-beam-nonlinear`): both checkers users trust,
the spec it carries, and its observer on the ball and beam's real physics, simulated
here independently (numpy, RK4 with 40 sub-steps per sample, the input held over the
sample), against the FMU of the linear `ball-and-beam` on the same plant."""

import json
import os
import shutil
import subprocess
import sys
import zipfile

import numpy as np
import pytest
from fmpy import extract, read_model_description

from conftest import (DT, U_MAX, X_MAX, Fmu, LogCapture, ball_and_beam_rk4, callbacks,
                      harness_design, package_fmu)


class NonlinearBallAndBeam:
    """r' = v, v' = 5/7 (r adot^2 - g sin a), a' = adot = 0.44 V; y = (r, a)."""

    SUBSTEPS = 40

    def __init__(self):
        self.x = np.zeros(3)

    def measure(self):
        return np.array([self.x[0], self.x[2]])

    def step(self, u):
        u = float(np.clip(u, -U_MAX, U_MAX))
        self.x = ball_and_beam_rk4(self.x, u, DT / self.SUBSTEPS, self.SUBSTEPS)


def square_wave(amplitude):
    return lambda t: 0.0 if t < 0.5 else (amplitude if int((t - 0.5) // 3.0) % 2 == 0
                                          else -amplitude)


@pytest.fixture(scope="module")
def packaged(tmp_path_factory):
    out = tmp_path_factory.mktemp("nonlinear")
    made = {}
    for ident, problem in [("BallBeamNonlinear", "ball-and-beam-nonlinear"),
                           ("BallBeamLinear", "ball-and-beam")]:
        path = package_fmu(problem, out / f"{ident}.fmu", ident)
        unzipped = out / ident
        extract(path, str(unzipped))
        made[problem] = (path, read_model_description(path), str(unzipped))
    return made


def run(packaged, problem, schedule, seconds=9.0):
    path, md, unzipped = packaged[problem]
    fmu = Fmu(md, unzipped, name=problem, logger=callbacks())
    try:
        fmu.init(reals={"setpoint_limit": 0.4})
        plant = NonlinearBallAndBeam()
        rows = []
        for _ in range(int(round(seconds / DT))):
            u = fmu.real("u[1]")
            fmu.step(plant.measure(), schedule(fmu.t))
            # After the step at t, x_hat is the prediction of the state at t + h.
            x_hat = fmu.real("x_hat[1]", "x_hat[2]", "x_hat[3]")
            plant.step(u)
            rows.append((*plant.x, *x_hat, u, fmu.integer("mode")))
    finally:
        fmu.free()
    trace = np.array(rows)
    return {"x": trace[:, 0:3], "x_hat": trace[:, 3:6], "u": trace[:, 6],
            "mode": trace[:, 7].astype(int)}


def test_both_checkers_pass(packaged):
    from fmpy.validation import validate_fmu

    path = packaged["ball-and-beam-nonlinear"][0]
    assert validate_fmu(path) == []
    fmutool = shutil.which("fmutool", path=os.path.dirname(sys.executable))
    assert fmutool, "fmutool (fmu-manipulation-toolbox) is not installed in this environment"
    done = subprocess.run([fmutool, "-input", path, "-check"], capture_output=True,
                          text=True, timeout=120)
    text = done.stdout + done.stderr
    assert done.returncode == 0, text
    assert "seems to be compliant with FMI-2.0" in text, text
    assert "No semantic error against the FMI-2 standard" in text, text
    assert not any(line.startswith(("WARNING", "ERROR")) for line in text.splitlines()), text


def test_the_fmu_carries_the_nonlinear_spec(packaged):
    path, md, _ = packaged["ball-and-beam-nonlinear"]
    with zipfile.ZipFile(path) as z:
        spec = json.loads(z.read("resources/problem.json"))
    assert spec["dynamics"]["f"][1] == "5/7*(r*(0.44*V)^2 - g*sin(a))"
    assert spec["dynamics"]["integrator"] == {"method": "rk4", "substeps": 4}
    assert "A" not in spec
    names = [v.name for v in md.modelVariables]
    for name in ["y[1]", "y[2]", "r", "u[1]", "x_hat[1]", "x_hat[2]", "x_hat[3]"]:
        assert name in names
    linear_md = packaged["ball-and-beam"][1]
    assert md.guid != linear_md.guid


def test_the_nonlinear_observer_tracks_the_real_physics_better(packaged):
    # Set-points the LQR alone handles on the real physics (+-0.30 m): both FMUs keep
    # the ball on the beam; the nonlinear one predicts with the sine of the beam angle
    # and the centripetal term, so its velocity estimate (the unmeasured state) is
    # closer to the truth (measured: 5e-8 against 0.27 m/s).
    schedule = square_wave(0.30)
    nonlinear = run(packaged, "ball-and-beam-nonlinear", schedule)
    linear = run(packaged, "ball-and-beam", schedule)
    for trace in (nonlinear, linear):
        assert np.max(np.abs(trace["x"][:, 0])) <= X_MAX[0]
        assert np.all(np.abs(trace["u"]) <= U_MAX)
        assert np.all(trace["mode"] == 0)
    error = {name: np.max(np.abs(t["x_hat"][:, 1] - t["x"][:, 1]))
             for name, t in [("nonlinear", nonlinear), ("linear", linear)]}
    # One-sample prediction of the unmeasured velocity: the FMU's RK4 (4 sub-steps)
    # against this plant's (40) differs by rounding and RK4's error; the linear model
    # misses the sine and the centripetal term by tenths of a m/s.
    assert error["nonlinear"] < 1e-5, error
    assert error["linear"] > 0.05, error


@pytest.mark.parametrize("amplitude", [0.52, 0.45])
def test_local_mode_keeps_the_ball_on_the_beam_on_the_real_physics(packaged, amplitude):
    # The FMU's default set-point limit; its reference governor (the robust terminal
    # set of plant_model::robust) keeps the governed LQR safe on the nonlinear model.
    path, md, unzipped = packaged["ball-and-beam-nonlinear"]
    fmu = Fmu(md, unzipped, name="local", logger=callbacks())
    try:
        fmu.init()
        plant = NonlinearBallAndBeam()
        schedule = square_wave(amplitude)
        positions, inputs = [], []
        for _ in range(int(round(12.0 / DT))):
            u = fmu.real("u[1]")
            fmu.step(plant.measure(), schedule(fmu.t))
            plant.step(u)
            positions.append(plant.x[0])
            inputs.append(u)
            assert fmu.integer("mode") == 0
    finally:
        fmu.free()
    positions = np.abs(np.array(positions))
    assert np.all(positions <= X_MAX[0]), f"largest |r| {positions.max():.4f}"
    assert np.all(np.abs(inputs) <= U_MAX)
    # It does track: the ball reaches most of the way to each set-point.
    assert positions.max() > 0.8 * amplitude


def test_the_example_simulates_the_nonlinear_plant(packaged, tmp_path):
    # controller-fmu/examples/closed_loop.py with the nonlinear FMU and its own spec:
    # its plant is the spec's nonlinear dynamics (the same one-sample map as this
    # test's independent plant), and its closed loop keeps every bound.
    import importlib.util

    from conftest import REPO_ROOT

    spec_loader = importlib.util.spec_from_file_location(
        "closed_loop", REPO_ROOT / "controller-fmu/examples/closed_loop.py")
    example = importlib.util.module_from_spec(spec_loader)
    spec_loader.loader.exec_module(example)
    path = packaged["ball-and-beam-nonlinear"][0]
    spec_file = tmp_path / "problem.json"
    with zipfile.ZipFile(path) as z:
        spec_file.write_bytes(z.read("resources/problem.json"))
    plant = example.Plant(example.load_spec(spec_file))
    ours = NonlinearBallAndBeam()
    plant.x = ours.x = np.array([0.3, -0.2, 0.4])
    for u in [3.0, -10.0, 7.5, 0.0, 12.0]:
        plant.step(np.array([u]))
        ours.step(u)
        assert np.max(np.abs(plant.x - ours.x)) < 1e-9, (plant.x, ours.x)
    trace, _, _, _ = example.run(path, str(spec_file), duration_s=8.0, amplitude=0.45)
    assert np.max(np.abs(trace["x"][:, 0])) <= X_MAX[0]
    assert np.all(np.abs(trace["u"]) <= U_MAX)


def closed_loop_on_the_physics(packaged, schedule, seconds=12.0, strings=None):
    """The nonlinear FMU on the plant above; the trace of position, input, mode and the
    absolute tracking error of the ball per sample."""
    path, md, unzipped = packaged["ball-and-beam-nonlinear"]
    fmu = Fmu(md, unzipped, name="assisted" if strings else "local", logger=callbacks())
    try:
        fmu.init(strings=strings)
        plant = NonlinearBallAndBeam()
        rows = []
        for _ in range(int(round(seconds / DT))):
            u = fmu.real("u[1]")
            r = schedule(fmu.t)
            fmu.step(plant.measure(), r)
            rows.append((plant.x[0], u, fmu.integer("mode"), abs(r - plant.x[0])))
            plant.step(u)
    finally:
        fmu.free()
    trace = np.array(rows)
    return {"r": trace[:, 0], "u": trace[:, 1], "mode": trace[:, 2].astype(int),
            "iae": float(np.sum(trace[:, 3]) * DT)}


@pytest.mark.parametrize("amplitude", [0.52, 0.45])
def test_the_nonlinear_mpc_assists_safely_and_tracks_better(packaged, mpc_function, amplitude):
    # The real function on loopback solves the nonlinear MPC (SQP) for the FMU's
    # requests; the FMU certifies each plan on its own nonlinear model. The MPC tracks
    # the nearest set-point of the safe range (+-0.501 m), over horizons 10-40: the
    # nonlinear spec's terminal set is robust to the linearization error, hence small,
    # and with the paper's 6-22 no plan reaches it from the other end of the beam for
    # about 0.8 s after each step (IPOPT agrees; 63 % and 79 % of the samples assisted).
    # Measured 2026-12-21: 99.2 % (+-0.52) and 100 % (+-0.45) assisted, IAE 3.11 against
    # 6.74 and 2.51 against 5.85 in local mode, the ball at most 0.509 and 0.460 m out.
    schedule = square_wave(amplitude)
    local = closed_loop_on_the_physics(packaged, schedule)
    assisted = closed_loop_on_the_physics(packaged, schedule,
                                          strings={"cloud_url": mpc_function, "horizons": "10-40"})
    assert np.all(np.abs(assisted["r"]) <= X_MAX[0]), np.max(np.abs(assisted["r"]))
    assert np.all(np.abs(assisted["u"]) <= U_MAX)
    share = np.mean(assisted["mode"] == 1)
    assert share >= 0.9, f"only {share:.0%} of the samples assisted"
    assert assisted["iae"] < local["iae"], (assisted["iae"], local["iae"])


def controllers_model(x, u):
    """One sample of the FMU's own model: the spec's RK4 with 4 sub-steps."""
    return ball_and_beam_rk4(x, float(u[0]), DT / 4, 4)


# kind -> the reason the nonlinear FMU must name (issue 8's wrong cloud, on the nonlinear
# spec; the skewed model is its linearization with the actuator gain 30 % high, which
# the controller's nonlinear roll-out tells apart from its own model).
NONLINEAR_KINDS = {
    "bound": "state_bound",
    "lying_states": "model",
    "skewed_model": "model",
    "fingerprint": "fingerprint",
    "no_terminal": "terminal",
}


@pytest.mark.parametrize("kind", list(NONLINEAR_KINDS))
def test_a_wrong_cloud_never_moves_the_ball_off_the_nonlinear_beam(packaged, mpc_function, kind):
    from test_wrong_cloud import WrongCloud, discards_logged

    wrong = WrongCloud(mpc_function, kind, harness_design("ball-and-beam-nonlinear"),
                       model=controllers_model)
    path, md, unzipped = packaged["ball-and-beam-nonlinear"]
    name = f"nonlinear-wrong-{kind}"
    log = LogCapture(name)
    fmu = Fmu(md, unzipped, name=name, logger=callbacks())
    try:
        fmu.slave.setDebugLogging(True, ["logStatusWarning"])
        fmu.init(strings={"cloud_url": wrong.url, "horizons": "6-9"})
        plant = NonlinearBallAndBeam()
        schedule = square_wave(0.45)
        positions, modes = [], []
        for _ in range(int(round(6.0 / DT))):
            u = fmu.real("u[1]")
            fmu.step(plant.measure(), schedule(fmu.t))
            plant.step(u)
            positions.append(plant.x[0])
            modes.append(fmu.integer("mode"))
    finally:
        fmu.free()
        wrong.close()
    assert wrong.answered > 0
    assert np.max(np.abs(positions)) <= X_MAX[0], np.max(np.abs(positions))
    messages = discards_logged(log)
    assert any(f"({NONLINEAR_KINDS[kind]})" in m for m in messages), messages
    if kind != "no_terminal":
        # Never assisted by a plan of these kinds (the MPC without terminal constraint
        # may end inside the set, and such a plan is correct).
        assert all(m != 1 for m in modes[20:]), modes
