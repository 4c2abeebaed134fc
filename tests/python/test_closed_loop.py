"""The FMU stepped by fmpy against a Python ball and beam: the default experiment, the
local LQR with the set-point limit, and the assisted controller with the real MPC
function on loopback."""

import numpy as np

from conftest import U_MAX, X_MAX, closed_loop, reference, settle_time

SECONDS = 12.0


def test_simulate_fmu_runs_the_default_experiment(fmu_path):
    from fmpy import simulate_fmu

    result = simulate_fmu(fmu_path, start_values={"setpoint_limit": 0.4})
    assert len(result) == 241
    assert result["time"][-1] == 12.0
    assert np.all(np.isfinite(result["u[1]"]))
    assert np.all(np.abs(result["u[1]"]) <= U_MAX)
    assert np.all(result["mode"] == 0)


def test_simulate_fmu_with_input_signals(fmu_path, make_fmu):
    """fmpy's input table reaches the FMU at the sample it is given for: the measurements
    of a closed loop on the Python ball and beam (stepped sample by sample), replayed by
    simulate_fmu, give that loop's inputs, and the estimate is the true state."""
    from fmpy import simulate_fmu

    fmu = make_fmu("recorded")
    fmu.init(reals={"setpoint_limit": 0.4})
    trace = closed_loop(fmu, 2.0)
    t, x = trace["t"], trace["x"]
    signals = np.array(
        [(ti, xi[0], xi[2], reference(ti)) for ti, xi in zip(t, x)]
        + [(2.0, x[-1][0], x[-1][2], reference(2.0))],
        dtype=[("time", np.float64), ("y[1]", np.float64), ("y[2]", np.float64),
               ("r", np.float64)],
    )
    result = simulate_fmu(fmu_path, stop_time=2.0, input=signals,
                          start_values={"setpoint_limit": 0.4})
    k = len(t)
    assert np.allclose(result["time"][:k], t, rtol=0.0, atol=1e-12)
    assert np.all(np.abs(result["u[1]"]) <= U_MAX)
    # Tolerance 1e-9: replayed, the FMU is the same deterministic controller fed the same
    # measurements, so its inputs agree to rounding (4e-14 measured; the margin is for
    # fmpy interpolating the table at computed step times). Its estimate x_hat[1] at t_k
    # (the prediction of the state at t_k from the measurements before it) starts at the
    # true state (both 0) with the plant's model (one zero-order hold, closed form here,
    # the project's there), so its error is rounding too (3e-16 measured). A one-sample
    # shift of the table or of the comparison is off by up to 0.045 m (the ball's largest
    # move in one sample here) and 10 V (the input's largest change).
    assert np.max(np.abs(result["u[1]"][:k] - trace["u"])) <= 1e-9
    assert np.max(np.abs(result["x_hat[1]"][:k] - x[:, 0])) <= 1e-9
    assert np.max(np.abs(x[:, 0])) >= 0.1  # the ball does move


def test_local_mode_keeps_the_ball_on_the_beam(make_fmu):
    fmu = make_fmu("local")
    fmu.init(reals={"setpoint_limit": 0.4})
    trace = closed_loop(fmu, SECONDS)
    assert np.max(np.abs(trace["x"][:, 0])) <= X_MAX[0]
    assert np.all(np.abs(trace["u"]) <= U_MAX)
    assert np.all(trace["mode"] == 0)
    assert np.all(trace["beta"] == 1.0)
    # It tracks every set-point change of the schedule.
    for at, target in [(0.5, 0.52), (4.0, -0.52), (6.5, 0.52), (9.0, -0.52)]:
        assert settle_time(trace, at, target, 0.03) < 2.5, (at, target)


def test_assisted_mode_with_the_real_function(make_fmu, mpc_function):
    local = make_fmu("local")
    local.init(reals={"setpoint_limit": 0.4})
    local_trace = closed_loop(local, SECONDS)

    fmu = make_fmu("assisted")
    fmu.init(strings={"cloud_url": mpc_function}, reals={"setpoint_limit": 0.4})
    trace = closed_loop(fmu, SECONDS)

    assisted = np.mean(trace["mode"] == 1)
    assert assisted >= 0.9, f"only {assisted:.0%} of the samples assisted"
    assert np.all(np.abs(trace["x"]) <= X_MAX + 1e-6), np.max(np.abs(trace["x"]), axis=0)
    assert np.all(np.abs(trace["u"]) <= U_MAX + 1e-9)
    for at, target in [(0.5, 0.52), (4.0, -0.52), (6.5, 0.52), (9.0, -0.52)]:
        t_assisted = settle_time(trace, at, target, 0.03)
        t_local = settle_time(local_trace, at, target, 0.03)
        assert t_assisted < t_local, (at, target, t_assisted, t_local)
    # The horizon in use is one of those asked (6-22).
    assert 6 <= fmu.integer("horizon") <= 22


def test_an_edge_node_alone_assists(make_fmu, mpc_function):
    """With only an edge node (one horizon per sample), the controller is assisted too."""
    fmu = make_fmu("edge")
    fmu.init(strings={"edge_url": mpc_function}, reals={"setpoint_limit": 0.4})
    trace = closed_loop(fmu, 4.0)
    # The function derives the design of a spec it sees for the first time on the first
    # requests (the 17 concurrent ones of the first sample each do), which can take most
    # of a second on a loaded machine; meanwhile the FMU is local. From 1 s on it helps.
    warm = trace["t"] >= 1.0
    assert np.mean(trace["mode"][warm] == 1) >= 0.9
    assert np.all(np.abs(trace["x"]) <= X_MAX + 1e-6)


def test_the_api_key_is_sent(make_fmu, mpc_function_with_key):
    from conftest import API_KEY

    good = make_fmu("good-key")
    good.init(strings={"cloud_url": mpc_function_with_key, "api_key": API_KEY,
                       "horizons": "6-10"})
    bad = make_fmu("bad-key")
    bad.init(strings={"cloud_url": mpc_function_with_key, "api_key": "wrong",
                      "horizons": "6-10"})
    for _ in range(10):
        good.step([0.1, 0.0], 0.3)
        bad.step([0.1, 0.0], 0.3)
    assert good.integer("mode") == 1
    # Refused requests (401) mean local mode, not an error.
    assert bad.integer("mode") == 0


def test_batch_fanout_and_longest_selection(make_fmu, mpc_function):
    fmu = make_fmu("batch")
    fmu.init(strings={"cloud_url": mpc_function, "fanout": "batch", "selection": "longest",
                      "horizons": "6-12"})
    trace = closed_loop(fmu, 2.0)
    assert np.mean(trace["mode"] == 1) >= 0.9
    assert fmu.integer("horizon") == 12


def test_a_spec_file_problem_is_assisted_by_a_function_that_has_not_loaded_it(
        make_fmu, mpc_function, tmp_path):
    """`problem` as a path: the FMU sends the spec inline, so the function (started
    with the catalog only) solves it; the result is the catalog problem's."""
    spec = tmp_path / "my-beam.toml"
    spec.write_text(
        'name = "my-beam"\n'
        "dt = 0.05\n"
        "Ac = [[0.0, 1.0, 0.0], [0.0, 0.0, -7.00475], [0.0, 0.0, 0.0]]\n"
        "Bc = [[0.0], [0.0], [0.44]]\n"
        "C = [[1.0, 0.0, 0.0], [0.0, 0.0, 1.0]]\n"
        "Q = [[400.0, 0.0, 0.0], [0.0, 5.0, 0.0], [0.0, 0.0, 0.0]]\n"
        "R = [[0.25]]\n"
        "x_min = [-0.55, -10.0, -0.7853981633974483]\n"
        "x_max = [0.55, 10.0, 0.7853981633974483]\n"
        "u_min = [-10.0]\n"
        "u_max = [10.0]\n"
    )
    fmu = make_fmu("spec-file")
    fmu.init(strings={"problem": str(spec), "cloud_url": mpc_function},
             reals={"setpoint_limit": 0.4})
    trace = closed_loop(fmu, 4.0)
    # The function derives the design of a spec it sees for the first time on the first
    # requests (the 17 concurrent ones of the first sample each do), which can take most
    # of a second on a loaded machine; meanwhile the FMU is local. From 1 s on it helps.
    warm = trace["t"] >= 1.0
    assert np.mean(trace["mode"][warm] == 1) >= 0.9
    assert np.all(np.abs(trace["x"]) <= X_MAX + 1e-6)
    assert np.all(np.abs(trace["u"]) <= U_MAX + 1e-9)
