"""A plant FMU that this project did not make, as the harness's true plant.

The plant is `plant_c/ball_beam.c`: a nonlinear ball and beam written by hand in C
against the official FMI 2.0 headers that fmpy ships, with its own integrator (RK4,
8 sub-steps per `fmi2DoStep`) and variable names of its own (`V`; `r`, `a`; `v`).
The test compiles it with the system C compiler, packages it with a model
description written here, runs `harness run` on it (the real binary, as a user
would), and checks:

* the trajectory equals an independent simulation of the same plant (numpy, the
  same equations and integrator, fed the inputs the harness recorded);
* without state variables the run records the outputs and says so;
* every bad plant fails with one line on stderr naming the FMU and the variable or
  the call, exit code 2, and the samples before a mid-run failure are written;
* `harness sweep` reports a failed point and goes on with the others.
"""

import csv
import json
import pathlib
import shutil
import subprocess
import zipfile

import numpy as np
import pytest

import fmpy

from conftest import REPO_ROOT, ball_and_beam_rk4, require_file

GUID = "{8c4e810f-3df3-4a00-8276-176fa3c9f000}"
SOURCE = pathlib.Path(__file__).parent / "plant_c" / "ball_beam.c"
HEADERS = pathlib.Path(fmpy.__file__).parent / "c-code"
NSUB = 8


def model_description(cosim=True, fmi_version="2.0"):
    interface = ('<CoSimulation modelIdentifier="ball_beam" canHandleVariableCommunicationStepSize="true"/>'
                 if cosim else '<ModelExchange modelIdentifier="ball_beam"/>')
    return f"""<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription fmiVersion="{fmi_version}" modelName="HandWrittenBallBeam" guid="{GUID}"
    generationTool="hand-written C (test_plant_fmu.py)" numberOfEventIndicators="0">
  {interface}
  <ModelVariables>
    <ScalarVariable name="V" valueReference="0" causality="input" variability="continuous"><Real start="0"/></ScalarVariable>
    <ScalarVariable name="r" valueReference="1" causality="output" variability="continuous" initial="calculated"><Real/></ScalarVariable>
    <ScalarVariable name="a" valueReference="2" causality="output" variability="continuous" initial="calculated"><Real/></ScalarVariable>
    <ScalarVariable name="v" valueReference="3" causality="local" variability="continuous" initial="calculated"><Real/></ScalarVariable>
    <ScalarVariable name="r0" valueReference="4" causality="parameter" variability="fixed" initial="exact"><Real start="0"/></ScalarVariable>
    <ScalarVariable name="fail_at" valueReference="5" causality="parameter" variability="fixed" initial="exact"><Real start="-1"/></ScalarVariable>
    <ScalarVariable name="nan_at" valueReference="6" causality="parameter" variability="fixed" initial="exact"><Real start="-1"/></ScalarVariable>
    <ScalarVariable name="steps" valueReference="7" causality="output" variability="discrete" initial="calculated"><Integer/></ScalarVariable>
  </ModelVariables>
  <ModelStructure>
    <Outputs><Unknown index="2"/><Unknown index="3"/><Unknown index="8"/></Outputs>
    <InitialUnknowns><Unknown index="2"/><Unknown index="3"/><Unknown index="4"/><Unknown index="8"/></InitialUnknowns>
  </ModelStructure>
</fmiModelDescription>
"""


@pytest.fixture(scope="module")
def library(tmp_path_factory):
    cc = shutil.which("cc") or shutil.which("gcc")
    if cc is None:
        pytest.fail("no C compiler (cc) to build the hand-written plant FMU", pytrace=False)
    out = tmp_path_factory.mktemp("plant_c") / "ball_beam.so"
    subprocess.run([cc, "-shared", "-fPIC", "-O2", "-Wall", "-Werror", "-Wextra",
                    f"-I{HEADERS}", str(SOURCE), "-o", str(out), "-lm"], check=True)
    return out


def package(directory, library, name="bb.fmu", binary=None, **md):
    path = directory / name
    with zipfile.ZipFile(path, "w") as z:
        z.writestr("modelDescription.xml", model_description(**md))
        if binary is None:
            z.write(library, "binaries/linux64/ball_beam.so")
        else:
            z.writestr("binaries/linux64/ball_beam.so", binary)
    return path


def scenario(directory, plant, duration=3.0, name="byo-plant"):
    text = f"""name = "{name}"
problem = "ball-and-beam-nonlinear"
duration_s = {duration}

[plant]
{plant}

[reference]
initial = 0.0
steps = [{{ t_s = 0.25, value = 0.3 }}]
"""
    path = directory / f"{name}.toml"
    path.write_text(text)
    return path


def harness(*args):
    binary = require_file("HARNESS_BIN", "target/release/harness", "harness binary",
                          "cargo build --release -p harness")
    return subprocess.run([str(binary), *map(str, args)], capture_output=True, text=True,
                          timeout=600, cwd=REPO_ROOT)


def trajectory(out, name="byo-plant"):
    with open(out / f"{name}.csv") as f:
        rows = list(csv.DictReader(f))
    return rows


GOOD = """fmu = "bb.fmu"
step_s = 0.01
inputs = ["V"]
outputs = ["r", "a"]
start = { r0 = 0.1 }"""


def simulate(u, r0, dt=0.05, step=0.01):
    """The hand-written plant again, independently: RK4 with NSUB sub-steps per
    communication step, the input held over each sample (saturated at 10 V)."""
    x = np.array([r0, 0.0, 0.0])
    xs = [x.copy()]
    for V in u[:-1]:
        V = min(max(V, -10.0), 10.0)
        x = ball_and_beam_rk4(x, V, step / NSUB, round(dt / step) * NSUB)
        xs.append(x.copy())
    return np.array(xs)


def test_the_harness_runs_a_plant_fmu_it_did_not_make(tmp_path, library):
    package(tmp_path, library)
    path = scenario(tmp_path, GOOD + '\nstates = ["r", "v", "a"]')
    done = harness("run", path, "--out", tmp_path / "out")
    assert done.returncode == 0, done.stderr
    rows = trajectory(tmp_path / "out")
    assert len(rows) == 61
    x = np.array([[float(r["x1"]), float(r["x2"]), float(r["x3"])] for r in rows])
    u = np.array([float(r["u"]) for r in rows])
    # The controller moved the ball to the set-point: the run is not trivial.
    assert abs(x[-1, 0] - 0.3) < 0.05 and np.max(np.abs(u)) > 0.5
    # The CSV keeps 9 decimals of u; the open-loop replay of those inputs stays
    # within 1e-7 of what the harness recorded over the 3 s.
    replay = simulate(u, 0.1)
    assert np.max(np.abs(replay - x)) < 1e-7, np.max(np.abs(replay - x))
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert "HandWrittenBallBeam" in json.dumps(summary)
    assert GUID in json.dumps(summary)


def test_without_state_variables_the_outputs_stand_in_and_the_run_says_so(tmp_path, library):
    package(tmp_path, library)
    path = scenario(tmp_path, GOOD, duration=1.0)
    done = harness("run", path, "--out", tmp_path / "out")
    assert done.returncode == 0, done.stderr
    rows = trajectory(tmp_path / "out")
    # The columns say what they are: the measured outputs r and a.
    assert list(rows[0].keys())[:5] == ["t", "r", "y1", "y2", "u"]
    summary = json.dumps(json.loads((tmp_path / "out" / "summary.json").read_text()))
    assert "no state variables: the states shown are the measured outputs" in summary


BAD = [
    ("missing variable", GOOD.replace('["V"]', '["nope"]'),
     'plant FMU bb.fmu: no variable "nope" for inputs 1'),
    ("wrong type", GOOD.replace('["r", "a"]', '["r", "steps"]'),
     'variable "steps" (outputs 2) is Integer, not Real'),
    ("wrong causality", GOOD.replace('["V"]', '["r"]'),
     'variable "r" (inputs 1) has causality output, expected input'),
    ("start of an unknown variable", GOOD + '\nstart = { mass = 1.0 }',
     None),
    ("a step that does not divide dt", GOOD.replace("0.01", "0.03"),
     "step_s = 0.03 s does not divide the sample period dt = 0.05 s"),
]


@pytest.mark.parametrize("case,plant,message", BAD, ids=[b[0] for b in BAD])
def test_a_bad_plant_fails_in_one_line_naming_the_fmu_and_the_variable(tmp_path, library,
                                                                      case, plant, message):
    package(tmp_path, library)
    if case == "start of an unknown variable":
        plant = GOOD.replace("start = { r0 = 0.1 }", "start = { r0 = 0.1, mass = 1.0 }")
        message = 'plant FMU bb.fmu: [plant] start names "mass", which the FMU does not have'
    done = harness("run", scenario(tmp_path, plant), "--out", tmp_path / "out")
    assert done.returncode == 2, done.stderr
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 and message in lines[0], done.stderr


@pytest.mark.parametrize("case,md,message", [
    ("model exchange only", {"cosim": False}, "plant FMU bb.fmu: is not a Co-Simulation FMU"),
    ("FMI 3.0", {"fmi_version": "3.0"},
     "plant FMU bb.fmu: is an FMI 3.0 FMU; the harness imports FMI 2.0 Co-Simulation FMUs"),
])
def test_an_fmu_of_another_kind_is_refused(tmp_path, library, case, md, message):
    package(tmp_path, library, **md)
    done = harness("run", scenario(tmp_path, GOOD), "--out", tmp_path / "out")
    assert done.returncode == 2 and message in done.stderr, done.stderr
    assert len(done.stderr.strip().splitlines()) == 1


def test_a_library_that_cannot_load_names_the_call(tmp_path, library):
    package(tmp_path, library, binary=b"\x7fELF not really a library")
    done = harness("run", scenario(tmp_path, GOOD), "--out", tmp_path / "out")
    assert done.returncode == 2, done.stderr
    line = done.stderr.strip()
    assert "plant FMU bb.fmu: fmi2Instantiate: Failed to load platform binary" in line, line
    assert len(line.splitlines()) == 1


@pytest.mark.parametrize("start,samples,message", [
    ("fail_at = 1.0", 21,
     "plant FMU bb.fmu: fmi2DoStep(t = 1 s, h = 0.01 s) returned fmi2Error; the FMU logged: "),
    # NaN from t = 0.5 s: read after sample 9's step, so the samples at 0 .. 0.45 s.
    ("nan_at = 0.5", 10, 'plant FMU bb.fmu: output "r" is NaN at t = 0.5 s'),
])
def test_a_plant_that_fails_mid_run_stops_it_and_keeps_the_samples_before(
        tmp_path, library, start, samples, message):
    package(tmp_path, library)
    plant = GOOD.replace("start = { r0 = 0.1 }", f"start = {{ r0 = 0.1, {start} }}")
    out = tmp_path / "out"
    done = harness("run", scenario(tmp_path, plant), "--out", out)
    assert done.returncode == 2, done.stderr
    line = done.stderr.strip()
    assert len(line.splitlines()) == 1 and message in line, line
    if "fail_at" in start:
        assert "the beam motor tripped" in line
    assert f"wrote its {samples} samples before the failure to {out}" in line
    rows = trajectory(out)
    assert len(rows) == samples
    # What was written is the run up to the failure: the replay agrees.
    x = np.array([[float(r["y1"]), float(r["y2"])] for r in rows])
    u = np.array([float(r["u"]) for r in rows])
    replay = simulate(u, 0.1)
    assert np.max(np.abs(replay[:, [0, 2]] - x)) < 1e-7


def test_a_sweep_reports_the_failed_point_and_runs_the_others(tmp_path, library):
    package(tmp_path, library)
    plant = GOOD.replace("start = { r0 = 0.1 }", "start = { r0 = 0.1, fail_at = -1.0 }")
    out = tmp_path / "sweep"
    done = harness("sweep", scenario(tmp_path, plant, duration=1.0), "--seeds", "1",
                   "--param", "plant.start.fail_at=-1,0.5,-2", "--out", out, "--quiet")
    assert done.returncode == 0, done.stderr
    assert "plant.start.fail_at=0.5 seed 1 failed: " in done.stderr, done.stderr
    assert "fmi2DoStep(t = 0.5 s" in done.stderr
    with open(out / "sweep.csv") as f:
        ran = [r["value"] for r in csv.DictReader(f)]
    assert ran == ["-1", "-2"]
    with open(out / "sweep_failed.csv") as f:
        failed = list(csv.DictReader(f))
    assert [r["value"] for r in failed] == ["0.5"] and "beam motor tripped" in failed[0]["error"]
    # When no run finishes, the sweep fails with the first one's error, as bad input.
    done = harness("sweep", scenario(tmp_path, plant, duration=1.0), "--seeds", "1",
                   "--param", "plant.start.fail_at=0.5,0.6", "--out", tmp_path / "none",
                   "--quiet")
    assert done.returncode == 2, done.stderr
    assert "every run of the sweep failed" in done.stderr and "beam motor tripped" in done.stderr
