"""FMUs made by `fmu-package --problem` for specs of other dimensions: both checkers
users trust, variables of exactly the spec's dimensions, closed loops of the example
script (controller-fmu/examples/closed_loop.py) local and assisted by the real MPC
function, the spec found inside the FMU from any working directory, two FMUs side by
side, and the errors for a problem of other dimensions and a missing or broken spec."""

import importlib.util
import json
import os
import shutil
import subprocess
import sys
import urllib.request
import zipfile

import numpy as np
import pytest

from conftest import REPO_ROOT, SPECS_DIR, LogCapture, callbacks, package_fmu

EXAMPLE = REPO_ROOT / "controller-fmu/examples/closed_loop.py"

# (model identifier, problem, (outputs, states, inputs), spec name)
SPECS = {
    "motor": ("MotorPosition", SPECS_DIR / "motor-position.toml", (1, 2, 1), "motor-position"),
    "ball-and-beam": ("BallAndBeam", "ball-and-beam", (2, 3, 1), "ball-and-beam"),
    "quad-tank": ("QuadTank", SPECS_DIR / "quad-tank.toml", (2, 4, 2), "quad-tank"),
}


def assert_ran(summary, key):
    """The closed loop ran the case `key` names: its spec, of its dimensions."""
    _, _, (p, n, m), name = SPECS[key]
    got = (summary["spec"], summary["outputs"], summary["states"], summary["inputs"])
    assert got == (name, p, n, m), (key, got)


@pytest.fixture(scope="session")
def fmus(tmp_path_factory):
    """One FMU per spec, packaged by the real fmu-package; {key: (path, spec file)}."""
    out = tmp_path_factory.mktemp("fmus")
    made = {}
    for key, (ident, problem, _, _) in SPECS.items():
        path = package_fmu(problem, out / f"{ident}.fmu", ident)
        # The spec file of the plant: the one packaged (also for a catalog problem).
        spec = out / f"{ident}.problem.json"
        with zipfile.ZipFile(path) as z:
            spec.write_bytes(z.read("resources/problem.json"))
        made[key] = (path, str(spec))
    return made


@pytest.fixture(scope="session")
def function(fmus, mpc_function_with_specs):
    """The real MPC function, warmed up: it derives the design (terminal set) of an
    inline spec on the first request that carries it (the FMU sends its spec inline),
    which takes up to a second, and meanwhile the FMU would run locally. One request
    per spec, with the spec as the FMU sends it (without `plant`), does it beforehand."""
    for path, spec_file in fmus.values():
        spec = json.loads(open(spec_file).read())
        spec.pop("plant", None)
        n = len(spec["A"])
        body = json.dumps({"spec": spec, "state": [0.0] * n, "horizons": [6]}).encode()
        request = urllib.request.Request(mpc_function_with_specs + "/v1/solve", body,
                                         {"content-type": "application/json"})
        with urllib.request.urlopen(request, timeout=60) as r:
            assert json.loads(r.read())["results"][0]["status"] == "optimal"
    return mpc_function_with_specs


@pytest.fixture(scope="session")
def example():
    spec = importlib.util.spec_from_file_location("closed_loop", EXAMPLE)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.mark.parametrize("key", SPECS)
def test_fmpy_validate_passes(fmus, key):
    path, _ = fmus[key]
    done = subprocess.run([sys.executable, "-m", "fmpy", "validate", path],
                          capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stdout + done.stderr
    from fmpy.validation import validate_fmu

    assert validate_fmu(path) == []


def test_fmu_manipulation_toolbox_check_passes(fmus):
    fmutool = shutil.which("fmutool", path=os.path.dirname(sys.executable))
    assert fmutool, "fmutool (fmu-manipulation-toolbox) is not installed in this environment"
    for key, (path, _) in fmus.items():
        done = subprocess.run([fmutool, "-input", path, "-check"],
                              capture_output=True, text=True, timeout=120)
        text = done.stdout + done.stderr
        assert done.returncode == 0, f"{key}: {text}"
        # Its verdicts of the two checks; any finding is logged as a WARNING or ERROR line.
        assert "seems to be compliant with FMI-2.0" in text, f"{key}: {text}"
        assert "No semantic error against the FMI-2 standard" in text, f"{key}: {text}"
        assert not any(line.startswith(("WARNING", "ERROR")) for line in text.splitlines()), text


@pytest.mark.parametrize("key", SPECS)
def test_variables_match_the_spec_dimensions(fmus, key):
    from fmpy import read_model_description

    path, _ = fmus[key]
    ident, _, (p, n, m), _ = SPECS[key]
    md = read_model_description(path)
    names = [v.name for v in md.modelVariables]
    indexed = [x for x in names if "[" in x]
    want = ([f"y[{i}]" for i in range(1, p + 1)] + [f"u[{j}]" for j in range(1, m + 1)]
            + [f"x_hat[{i}]" for i in range(1, n + 1)])
    assert indexed == want
    assert {"r", "mode", "horizon", "beta", "problem", "cloud_url"} <= set(names)
    assert md.coSimulation.modelIdentifier == ident
    problem = next(v for v in md.modelVariables if v.name == "problem")
    assert problem.start == "resources/problem.json"
    with zipfile.ZipFile(path) as z:
        assert f"binaries/linux64/{ident}.so" in z.namelist()
        # The header is named after the model identifier, and so is its comment.
        headers = [x for x in z.namelist() if x.endswith(".h")]
        assert headers == [f"documentation/{ident}.h"]
        assert f"binaries/linux64/{ident}.so" in z.read(headers[0]).decode()
        doc = z.read("documentation/index.html").decode()
    assert all(f"<code>{x}</code>" in doc for x in names)
    assert md.guid in doc


def test_guids_differ_and_descriptions_name_the_states(fmus):
    from fmpy import read_model_description

    mds = {k: read_model_description(p) for k, (p, _) in fmus.items()}
    assert len({md.guid for md in mds.values()}) == len(mds)
    desc = {v.name: v.description for v in mds["motor"].modelVariables}
    assert desc["x_hat[2]"].endswith("speed rad/s")
    assert desc["u[1]"].endswith("voltage (normalized)")


def test_the_fmu_is_at_most_4_mb(fmus, fmu_path):
    for path in [fmu_path, *(p for p, _ in fmus.values())]:
        assert os.path.getsize(path) <= 4_000_000, path


def test_the_readme_gives_the_size_of_the_default_fmu(fmu_path):
    import re

    readme = (REPO_ROOT / "README.md").read_text()
    said = re.search(r"The FMU is about ([0-9.]+) MB", readme)
    assert said, "README.md no longer says the FMU's size"
    size = os.path.getsize(fmu_path) / 1e6
    assert abs(float(said.group(1)) - size) <= 0.15, f"the FMU is {size:.2f} MB: update README.md"


@pytest.mark.parametrize("key", SPECS)
def test_local_closed_loop_keeps_every_input_bound(fmus, example, key):
    path, spec = fmus[key]
    trace, summary, plant, _ = example.run(path, spec, duration_s=6.0)
    assert_ran(summary, key)
    assert summary["mode_shares"]["0"] == 1.0
    assert np.all(np.isfinite(trace["u"]))
    assert np.all(trace["u"] >= plant.u_min - 1e-12) and np.all(trace["u"] <= plant.u_max + 1e-12)
    assert summary["max_input_violation"] == 0.0


@pytest.mark.parametrize("key", SPECS)
def test_assisted_closed_loop_runs_in_mode_1_and_keeps_the_state_bounds(
        fmus, example, function, key):
    path, spec = fmus[key]
    trace, summary, _, _ = example.run(path, spec, function_url=function,
                                       duration_s=6.0)
    assert_ran(summary, key)
    assert summary["mode_shares"]["1"] >= 0.8, summary
    assert summary["max_state_violation"] <= 1e-4, summary
    assert summary["max_input_violation"] == 0.0, summary
    assert summary["final_tracking_error"] <= 0.05 * max(abs(trace["r"]).max(), 1e-9) + 0.02


def test_the_motor_lqr_alone_breaks_the_speed_bound_the_assisted_loop_keeps(
        fmus, example, function):
    path, spec = fmus["motor"]
    _, local, _, _ = example.run(path, spec, duration_s=6.0)
    _, assisted, _, _ = example.run(path, spec, function_url=function,
                                    duration_s=6.0)
    # Speed bound 4 rad/s: the saturated LQR reaches far beyond it, the MPC does not.
    assert local["max_state_violation_per_state"][1] >= 1.0, local
    assert assisted["max_state_violation_per_state"][1] <= 1e-4, assisted


@pytest.mark.parametrize("key", ["ball-and-beam", "motor"])
def test_the_example_script_runs_and_plots(fmus, function, key, tmp_path):
    path, spec = fmus[key]
    png = tmp_path / "loop.png"
    summary_file = tmp_path / "summary.json"
    done = subprocess.run(
        [sys.executable, str(EXAMPLE), path, spec, "--function-url", function,
         "--png", str(png), "--summary", str(summary_file)],
        capture_output=True, text=True, timeout=300, cwd=tmp_path,
    )
    assert done.returncode == 0, done.stderr
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    summary = json.loads(summary_file.read_text())
    assert_ran(summary, key)
    assert summary["assisted"] and summary["mode_shares"]["1"] >= 0.8, summary
    assert summary["max_state_violation"] <= 1e-4, summary


@pytest.mark.parametrize("spec, name", [
    (None, "ball-and-beam"),  # the FMU's own spec, resources/problem.json
    ("ball-and-beam", "ball-and-beam"),  # its own spec by its catalog name
    ("ball-and-beam-nonlinear", "ball-and-beam-nonlinear"),  # another, from harness
])
def test_the_example_script_takes_the_fmus_own_spec_or_a_catalog_name(
        fmus, spec, name, tmp_path):
    path, _ = fmus["ball-and-beam"]
    summary_file = tmp_path / "summary.json"
    done = subprocess.run(
        [sys.executable, str(EXAMPLE), path, *([spec] if spec else []), "--duration", "1",
         "--png", str(tmp_path / "loop.png"), "--summary", str(summary_file)],
        capture_output=True, text=True, timeout=300, cwd=tmp_path,
    )
    assert done.returncode == 0, done.stderr
    summary = json.loads(summary_file.read_text())
    assert (summary["spec"], summary["samples"]) == (name, 20), summary
    assert summary["mode_shares"]["0"] == 1.0, summary


def _slave(md, directory, name):
    from fmpy.fmi2 import FMU2Slave

    return FMU2Slave(guid=md.guid, unzipDirectory=directory,
                     modelIdentifier=md.coSimulation.modelIdentifier, instanceName=name)


def _extract(path, tmp_path, name):
    from fmpy import extract, read_model_description

    directory = tmp_path / name
    extract(path, str(directory))
    return read_model_description(path), str(directory)


def test_extracted_elsewhere_and_stepped_from_another_directory(fmus, tmp_path, monkeypatch):
    md, directory = _extract(fmus["quad-tank"][0], tmp_path, "unzipped fmu")
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    monkeypatch.chdir(elsewhere)
    vr = {v.name: v.valueReference for v in md.modelVariables}
    s = _slave(md, directory, "elsewhere")
    s.instantiate(callbacks=callbacks())
    try:
        s.setupExperiment(startTime=0.0)
        s.enterInitializationMode()
        s.exitInitializationMode()
        s.setReal([vr["y[1]"], vr["y[2]"], vr["r"]], [0.3, -0.2, 0.0])
        s.doStep(currentCommunicationPoint=0.0, communicationStepSize=0.1)
        u = s.getReal([vr["u[1]"], vr["u[2]"]])
        assert all(-1.5 <= x <= 1.5 for x in u) and any(x != 0.0 for x in u)
    finally:
        s.freeInstance()


def test_two_fmus_of_different_specs_side_by_side(fmus, tmp_path):
    md_a, dir_a = _extract(fmus["motor"][0], tmp_path, "a")
    md_b, dir_b = _extract(fmus["quad-tank"][0], tmp_path, "b")
    a, b = _slave(md_a, dir_a, "motor"), _slave(md_b, dir_b, "tank")
    vr_a = {v.name: v.valueReference for v in md_a.modelVariables}
    vr_b = {v.name: v.valueReference for v in md_b.modelVariables}
    a.instantiate(callbacks=callbacks())
    b.instantiate(callbacks=callbacks())
    try:
        for s in (a, b):
            s.setupExperiment(startTime=0.0)
            s.enterInitializationMode()
            s.exitInitializationMode()
        for k in range(20):
            a.setReal([vr_a["y[1]"], vr_a["r"]], [0.5, 0.0])
            a.doStep(currentCommunicationPoint=k * 0.05, communicationStepSize=0.05)
            if k % 2 == 0:
                b.setReal([vr_b["y[1]"], vr_b["y[2]"], vr_b["r"]], [0.2, 0.1, 0.0])
                b.doStep(currentCommunicationPoint=k / 2 * 0.1, communicationStepSize=0.1)
        assert a.getReal([vr_a["u[1]"]])[0] < 0.0  # pushes the angle back to 0
        x_a = a.getReal([vr_a[f"x_hat[{i}]"] for i in (1, 2)])
        x_b = b.getReal([vr_b[f"x_hat[{i}]"] for i in (1, 2, 3, 4)])
        assert len(x_a) == 2 and len(x_b) == 4
        assert "x_hat[3]" not in vr_a and "u[2]" in vr_b
    finally:
        a.freeInstance()
        b.freeInstance()


def test_a_user_problem_of_other_dimensions_is_refused_with_the_message(fmus, tmp_path):
    md, directory = _extract(fmus["motor"][0], tmp_path, "dims")
    vr = {v.name: v.valueReference for v in md.modelVariables}
    log = LogCapture("dims")
    s = _slave(md, directory, "dims")
    s.instantiate(callbacks=callbacks())
    try:
        s.setupExperiment(startTime=0.0)
        s.enterInitializationMode()
        s.setString([vr["problem"]], ["ball-and-beam"])
        with pytest.raises(Exception):
            s.exitInitializationMode()
        errors = log.errors()
        assert any('problem "ball-and-beam" has 3 states' in e and "declares 2 states" in e
                   and "motor-position" in e for e in errors), errors
        s.reset()
        s.setupExperiment(startTime=0.0)
        s.enterInitializationMode()
        s.setString([vr["problem"]], [str(SPECS_DIR / "motor-position.toml")])
        s.exitInitializationMode()  # a spec file of the same dimensions: accepted
    finally:
        s.freeInstance()


def test_the_example_script_prints_the_fmus_refusal_in_one_line_and_exits_2(fmus, tmp_path):
    path, _ = fmus["motor"]
    done = subprocess.run(
        [sys.executable, str(EXAMPLE), path, "--problem", "ball-and-beam",
         "--png", str(tmp_path / "never.png")],
        capture_output=True, text=True, timeout=120, cwd=tmp_path,
    )
    assert done.returncode == 2, done.stdout + done.stderr
    assert "Traceback" not in done.stderr, done.stderr
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1, done.stderr
    assert lines[0].startswith("closed_loop.py: "), lines
    assert 'problem "ball-and-beam" has 3 states' in lines[0], lines
    assert not (tmp_path / "never.png").exists()


@pytest.mark.parametrize("damage", ["missing", "malformed", "not-a-spec"])
def test_a_missing_or_malformed_resource_spec_fails_instantiation_with_a_message(
        fmus, tmp_path, damage):
    md, directory = _extract(fmus["motor"][0], tmp_path, damage)
    spec = os.path.join(directory, "resources", "problem.json")
    if damage == "missing":
        os.remove(spec)
    elif damage == "malformed":
        with open(spec, "w") as f:
            f.write('{"name": "motor-position", "dt": ')
    else:
        with open(spec, "w") as f:
            f.write('{"name": "motor-position", "dt": 0.05, "A": [[1]], "B": [[1]], '
                    '"Q": [[1]], "R": [[-1]]}')
    name = f"broken-{damage}"
    log = LogCapture(name)
    s = _slave(md, directory, name)
    with pytest.raises(Exception):
        s.instantiate(callbacks=callbacks())
    errors = log.errors()
    assert any("fmi2Instantiate" in e and "problem.json" in e for e in errors), errors
