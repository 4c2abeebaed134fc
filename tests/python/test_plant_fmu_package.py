"""The spec's model as a plant FMU (`fmu-package --plant`).

* fmpy validate and fmutool -check accept it;
* alone in fmpy, an input step gives the spec's own model: the zero-order hold
  `x+ = A x + B u` of `harness design --json` for a linear spec, an independent RK4
  of the physics at the plant's refinement for `ball-and-beam-nonlinear`;
* as the harness's true plant (`[plant] fmu`), it gives the same run as the built-in
  plant of the spec, bit for bit (same CSV, same metrics to the last bit of their JSON
  floats), for ball-and-beam, the two-input quad-tank and ball-and-beam-nonlinear,
  with noise and an assisting cloud: the FMU runs the very code of the built-in plant.
"""

import json
import pathlib
import subprocess
import sys
import zipfile

import numpy as np
import pytest
from fmpy import read_model_description, simulate_fmu

from conftest import GRAVITY, REPO_ROOT, ball_and_beam_rk4, harness_design, require_file

SPECS = REPO_ROOT / "tests" / "python" / "specs"


def package_plant(problem, out):
    binary = require_file("FMU_PACKAGE_BIN", "target/release/fmu-package", "fmu-package",
                          "cargo build --release -p controller-fmu")
    done = subprocess.run([str(binary), "--no-build", "--plant", "--problem", str(problem),
                           "--out", str(out)], capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    return out


@pytest.fixture(scope="module")
def plants(tmp_path_factory):
    d = tmp_path_factory.mktemp("plants")
    return {name: package_plant(problem, d / f"{name}.fmu") for name, problem in [
        ("ball-and-beam", "ball-and-beam"),
        ("quad-tank", SPECS / "quad-tank.toml"),
        ("ball-and-beam-nonlinear", "ball-and-beam-nonlinear"),
    ]}


def test_the_plant_fmu_passes_fmpy_validate_and_fmutool_check(plants):
    for path in plants.values():
        done = subprocess.run([sys.executable, "-m", "fmpy", "validate", str(path)],
                              capture_output=True, text=True, timeout=120)
        assert done.returncode == 0 and "No problems found" in done.stdout, done.stdout + done.stderr
        check = subprocess.run([str(pathlib.Path(sys.executable).parent / "fmutool"), "-input", str(path), "-check"], capture_output=True,
                               text=True, timeout=120)
        text = check.stdout + check.stderr
        assert check.returncode == 0, text
        assert "compliant with FMI-2.0" in text and "No semantic error" in text, text


def test_its_variables_carry_the_specs_names(plants):
    md = read_model_description(str(plants["quad-tank"]))
    by_name = {v.name: v for v in md.modelVariables}
    assert set(by_name) == {"u[1]", "u[2]", "y[1]", "y[2]", *(f"x[{i}]" for i in range(1, 5)),
                            *(f"x0[{i}]" for i in range(1, 5))}
    assert by_name["u[2]"].causality == "input" and "pump v2" in by_name["u[2]"].description
    assert by_name["x[3]"].causality == "output" and "level h3" in by_name["x[3]"].description
    assert by_name["x0[1]"].causality == "parameter" and by_name["x0[1]"].variability == "fixed"
    assert md.coSimulation.modelIdentifier == "Plant"
    assert md.defaultExperiment.stepSize == "0.1"
    with zipfile.ZipFile(plants["quad-tank"]) as z:
        assert "resources/plant.json" in z.namelist()
        assert "resources/problem.json" not in z.namelist()


def step_response(path, x0, u, seconds, dt):
    names = [f"x0[{i + 1}]" for i in range(len(x0))]
    start = dict(zip(names, x0))
    start.update({f"u[{j + 1}]": v for j, v in enumerate(u)})
    n = len(x0)
    result = simulate_fmu(str(path), start_values=start, stop_time=seconds, output_interval=dt,
                          output=[f"x[{i + 1}]" for i in range(n)] + ["y[1]"])
    return np.array([[row[f"x[{i + 1}]"] for i in range(n)] for row in result]), result


def test_alone_an_input_step_follows_the_specs_linear_model(plants):
    for name, problem in [("ball-and-beam", "ball-and-beam"), ("quad-tank", SPECS / "quad-tank.toml")]:
        design = harness_design(problem)
        a, b = np.array(design["A"]), np.array(design["B"])
        c = np.array(design["spec"]["C"])
        dt = design["dt"]
        n, m = b.shape
        x0 = np.linspace(0.1, -0.1, n)
        u = np.linspace(0.5, -0.3, m)
        xs, result = step_response(plants[name], x0, u, 20 * dt, dt)
        x = x0.copy()
        want = [x.copy()]
        for _ in range(20):
            x = a @ x + b @ u
            want.append(x.copy())
        assert np.max(np.abs(xs - np.array(want))) < 1e-12, name
        assert np.allclose(result["y[1]"], np.array(want) @ c[0], atol=1e-12)


def test_alone_the_nonlinear_plant_is_the_ball_and_beams_physics(plants):
    # r'' = 5/7 (r a'^2 - g sin a), a' = 0.44 V: RK4 with 4 x 10 steps per sample.
    x0, V = np.array([0.1, 0.0, 0.0]), 1.0
    xs, _ = step_response(plants["ball-and-beam-nonlinear"], x0, [V], 1.0, 0.05)
    x = x0.copy()
    want = [x.copy()]
    for _ in range(20):
        x = ball_and_beam_rk4(x, V, 0.05 / 40, 40)
        want.append(x.copy())
    assert np.max(np.abs(xs - np.array(want))) < 1e-12
    # It is not the linear model: the triple integrator r = 0.1 - 5/7 g 0.44 V t^3 / 6
    # is 8 mm further after a second.
    linear = 0.1 - 5 / 7 * GRAVITY * 0.44 * V / 6
    assert abs(xs[-1, 0] - linear) > 5e-3, (xs[-1, 0], linear)


def run(tmp_path, name, problem, plant, cloud):
    # One scenario name for both runs: the noise's seed derives from it.
    text = f"""name = "same-scenario"
problem = "{problem}"
duration_s = 4.0

[plant]
{plant}
noise_std = [0.001, 0.001]
input_noise_std = [0.01{", 0.01" if "quad" in str(problem) else ""}]

[reference]
initial = 0.0
steps = [{{ t_s = 0.5, value = 0.3 }}, {{ t_s = 2.5, value = -0.2 }}]
{cloud}
"""
    (tmp_path / name).mkdir()
    path = tmp_path / name / "scenario.toml"
    path.write_text(text)
    out = tmp_path / name / "out"
    harness = require_file("HARNESS_BIN", "target/release/harness", "harness binary",
                           "cargo build --release -p harness")
    done = subprocess.run([str(harness), "run", str(path), "--out", str(out), "--seed", "3"],
                          capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr
    summary = json.loads((out / "summary.json").read_text())
    return (out / "same-scenario.csv").read_text(), summary


CLOUD = """[cloud]
latency = { kind = "lognormal", offset_ms = 14.0, mu = 2.5, sigma = 0.4 }
"""


@pytest.mark.parametrize("name,problem,cloud", [
    ("ball-and-beam", "ball-and-beam", CLOUD),
    ("quad-tank", SPECS / "quad-tank.toml", ""),
    ("ball-and-beam-nonlinear", "ball-and-beam-nonlinear", CLOUD),
])
def test_the_harness_run_with_the_plant_fmu_is_the_built_in_plants_bit_for_bit(
        tmp_path, plants, name, problem, cloud):
    n = 4 if "quad" in name else 3
    x0 = [0.1] + [0.0] * (n - 1)
    built_in_csv, built_in = run(tmp_path, "builtin", problem, f"x0 = {x0}", cloud)
    start = ", ".join(f'"x0[{i + 1}]" = {v}' for i, v in enumerate(x0))
    fmu_csv, fmu = run(tmp_path, "fmu", problem,
                       f'fmu = "{plants[name]}"\nstart = {{ {start} }}', cloud)
    assert fmu["plant_source"]["kind"] == "fmu"
    assert fmu["plant_source"]["model_name"] == "Plant"
    assert fmu["plant_source"]["generation_tool"].startswith("controller-fmu ")
    assert fmu["plant_source"]["states_recorded"] is True
    assert built_in["plant_source"]["kind"] == "model"
    assert fmu_csv == built_in_csv
    assert fmu["metrics"] == built_in["metrics"]
    if cloud:
        assert fmu["controller_stats"]["assisted"] > 0


EXAMPLE = REPO_ROOT / "controller-fmu" / "examples" / "closed_loop.py"


def example(*args):
    done = subprocess.run([sys.executable, str(EXAMPLE), *map(str, args)], capture_output=True,
                          text=True, timeout=600)
    assert done.returncode == 0, done.stderr
    return json.loads(done.stdout)


@pytest.fixture(scope="module")
def nonlinear_controller(tmp_path_factory):
    from conftest import package_fmu

    out = tmp_path_factory.mktemp("controller") / "AssistedController.fmu"
    return package_fmu("ball-and-beam-nonlinear", out, "AssistedController")


def test_two_fmus_in_one_loop_from_python_local_and_assisted(tmp_path, plants,
                                                             nonlinear_controller, mpc_function):
    """The example steps the controller FMU and the plant FMU of ball-and-beam-nonlinear
    with fmpy, both libraries loaded in one process, and plots to a PNG. Locally the loop
    is the example's numpy plant's (the same physics) to rounding; assisted by the real
    function on loopback it keeps the ball on the beam and tracks at least as well."""
    plant = plants["ball-and-beam-nonlinear"]
    common = ["--duration", "8", "--amplitude", "0.45"]
    numpy_local = example(nonlinear_controller, *common, "--png", tmp_path / "numpy.png")
    local = example(nonlinear_controller, "--plant-fmu", plant, *common,
                    "--png", tmp_path / "local.png")
    assisted = example(nonlinear_controller, "--plant-fmu", plant, *common,
                       "--horizons", "10-40", "--function-url", mpc_function,
                       "--png", tmp_path / "assisted.png")
    assert local["plant"] == assisted["plant"] == "fmu" and numpy_local["plant"] == "numpy"
    for key in ("max_abs_state", "max_state_violation"):
        assert np.allclose(local[key], numpy_local[key], rtol=0, atol=1e-9), key
    for run in (local, assisted):
        assert run["max_state_violation"] == 0.0 and run["max_input_violation"] == 0.0
        assert run["max_abs_state"][0] <= 0.55
    assert local["mode_shares"]["0"] == 1.0
    assert assisted["mode_shares"]["1"] >= 0.9
    for png in ("local.png", "assisted.png"):
        assert (tmp_path / png).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
