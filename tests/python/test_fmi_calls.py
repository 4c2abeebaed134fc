"""The FMI API used wrongly and in earnest: illegal call sequences, bad values, two
instances, FMU states, log messages, and a function that cannot be reached."""

import ctypes
import math
import socket
import time

import numpy as np
import pytest
from fmpy.fmi1 import FMICallException

from conftest import DT, LogCapture

ERROR = 3


def expect_error(call, *args, **kwargs):
    with pytest.raises(FMICallException) as e:
        call(*args, **kwargs)
    assert e.value.status == ERROR
    return e.value


def test_illegal_call_sequences_return_errors(make_fmu):
    log = LogCapture("sequence")
    fmu = make_fmu("sequence")
    s = fmu.slave
    expect_error(s.doStep, 0.0, DT)
    expect_error(s.exitInitializationMode)
    expect_error(s.terminate)
    expect_error(s.getReal, [fmu.vr["u[1]"]])
    assert any(m.startswith("fmi2DoStep: illegal call sequence") for m in log.errors()), log.errors()
    s.setupExperiment(startTime=0.0)
    s.enterInitializationMode()
    expect_error(s.enterInitializationMode)
    s.exitInitializationMode()
    expect_error(s.setupExperiment, startTime=0.0)
    expect_error(s.cancelStep)
    # Model Exchange and derivatives are not provided.
    enter_event_mode = s.dll.fmi2EnterEventMode
    enter_event_mode.argtypes, enter_event_mode.restype = [ctypes.c_void_p], ctypes.c_int
    assert enter_event_mode(s.component) == ERROR
    expect_error(s.getDirectionalDerivative, [fmu.vr["u[1]"]], [fmu.vr["y[1]"]], [1.0])
    # Wrong value references, types and directions.
    expect_error(s.getReal, [4242])
    expect_error(s.getReal, [fmu.vr["mode"]])
    expect_error(s.setReal, [fmu.vr["u[1]"]], [1.0])
    expect_error(s.setReal, [fmu.vr["setpoint_limit"]], [0.4])
    expect_error(s.doStep, 0.0, 2 * DT)
    expect_error(s.doStep, 1.0, DT)
    # Nothing broke: the instance still steps, terminates and reads.
    fmu.step([0.1, 0.0], 0.0)
    s.terminate()
    expect_error(s.doStep, fmu.t, DT)
    assert math.isfinite(fmu.real("u[1]"))
    s.reset()
    fmu.t = 0.0
    fmu.init()
    fmu.step([0.1, 0.0], 0.0)


def test_non_finite_inputs_are_refused_and_outputs_kept(make_fmu):
    log = LogCapture("nan")
    fmu = make_fmu("nan")
    fmu.init()
    fmu.step([0.1, 0.0], 0.0)
    before = fmu.real("u[1]", "beta", "x_hat[1]")
    expect_error(fmu.slave.setReal, [fmu.vr["y[1]"]], [float("nan")])
    expect_error(fmu.slave.setReal, [fmu.vr["r"]], [float("inf")])
    assert "y[1] = NaN is not a finite number" in " ".join(log.errors())
    assert fmu.real("u[1]", "beta", "x_hat[1]") == before
    assert fmu.real("y[1]") == 0.1
    fmu.step([0.1, 0.0], 0.0)


def test_a_measurement_that_overflows_the_estimate_is_an_error_never_a_silent_zero(make_fmu):
    # y = 1e308 is finite, so fmi2SetReal takes it; the observer's estimate overflows in
    # the step (it used to be fmi2OK with the output silently kept at u = 0).
    log = LogCapture("overflow")
    fmu = make_fmu("overflow")
    fmu.init()
    for _ in range(3):
        fmu.step([0.2, 0.01], 0.0)
    before = fmu.real("u[1]", "beta", "x_hat[1]", "x_hat[2]", "x_hat[3]")
    assert before[0] != 0.0
    fmu.slave.setReal([fmu.vr["y[1]"], fmu.vr["y[2]"]], [1e308, 1e308])
    expect_error(fmu.slave.doStep, fmu.t, DT)
    errors = log.errors()
    assert errors[-1].startswith(
        "fmi2DoStep: the state estimate is not finite after the measurement "
        "y = [1e308, 1e308]: x_hat = ["), errors
    assert errors[-1].endswith(
        "; the outputs keep their last values; the instance is now in the error state "
        "(fmi2Reset or fmi2SetFMUstate to go on)"), errors
    assert all(c == "logStatusError" for s, c, _ in log.messages if s == ERROR)
    # The outputs are the last ones decided, finite; the instance steps no more.
    after = fmu.real("u[1]", "beta", "x_hat[1]", "x_hat[2]", "x_hat[3]")
    assert after == before and all(math.isfinite(v) for v in after)
    expect_error(fmu.slave.doStep, fmu.t, DT)
    assert "illegal call sequence" in log.errors()[-1]
    fmu.slave.reset()
    fmu.t = 0.0
    fmu.init()
    fmu.step([0.2, 0.01], 0.0)
    assert math.isfinite(fmu.real("u[1]"))


def test_log_messages_are_passed_as_data_not_as_formats(make_fmu):
    log = LogCapture("log")
    fmu = make_fmu("log")
    fmu.slave.setupExperiment(startTime=0.0)
    fmu.slave.enterInitializationMode()
    # Printf conversions in a value must come back verbatim (the FMU logs with "%s").
    expect_error(fmu.slave.setString, [fmu.vr["horizons"]], ["%s%n%s%d"])
    assert any("%s%n%s%d" in m for m in log.errors()), log.errors()
    assert all(c == "logStatusError" for s, c, _ in log.messages if s == ERROR)


def test_a_bad_problem_fails_initialization_with_a_message(make_fmu):
    log = LogCapture("dims")
    fmu = make_fmu("dims")
    fmu.slave.setupExperiment(startTime=0.0)
    fmu.slave.enterInitializationMode()
    fmu.slave.setString([fmu.vr["problem"]], ["paper-example"])
    expect_error(fmu.slave.exitInitializationMode)
    assert any("modelDescription.xml declares 3 states" in m for m in log.errors()), log.errors()
    fmu.slave.reset()
    fmu.init()


def outputs(fmu):
    return [*fmu.real("u[1]", "beta", "x_hat[1]", "x_hat[2]", "x_hat[3]"), fmu.integer("mode")]


def drive(fmu, steps, phase):
    rows = []
    for k in range(steps):
        fmu.step([0.2 * math.sin(0.3 * k + phase), 0.01], 0.1)
        rows.append(outputs(fmu))
    return rows


def test_two_instances_are_independent(make_fmu):
    a = make_fmu("a")
    b = make_fmu("b")
    alone = make_fmu("alone")
    a.init(reals={"setpoint_limit": 0.4})
    b.init(strings={"horizons": "6-8"}, reals={"deadline_ms": 10.0})
    alone.init(reals={"setpoint_limit": 0.4})
    interleaved = []
    for k in range(30):
        a.step([0.3 * math.cos(0.2 * k), 0.0], 0.5)
        b.step([-0.2, 0.05], -0.3)
        interleaved.append(outputs(a))
    reference = []
    for k in range(30):
        alone.step([0.3 * math.cos(0.2 * k), 0.0], 0.5)
        reference.append(outputs(alone))
    assert interleaved == reference
    assert outputs(a) != outputs(b)
    assert b.real("deadline_ms") == 10.0 and a.real("deadline_ms") == 45.0


def test_fmu_state_get_set_and_serialization_restore(make_fmu):
    fmu = make_fmu("state")
    fmu.init(reals={"setpoint_limit": 0.4})
    drive(fmu, 10, 0.0)
    state = fmu.slave.getFMUstate()
    t_saved = fmu.t
    ahead = drive(fmu, 20, 1.0)
    fmu.slave.setFMUstate(state)
    fmu.t = t_saved
    assert fmu.slave.getRealStatus(2) == pytest.approx(t_saved)  # fmi2LastSuccessfulTime
    assert drive(fmu, 20, 1.0) == ahead

    serialized = fmu.slave.serializeFMUstate(state)
    fmu.slave.freeFMUstate(state)
    other = make_fmu("other")
    restored = other.slave.deSerializeFMUstate(serialized)
    other.slave.setFMUstate(restored)
    other.t = t_saved
    assert other.real("setpoint_limit") == 0.4
    assert drive(other, 20, 1.0) == ahead
    expect_error(other.slave.deSerializeFMUstate, b"garbage" * 10)


def _silent_server():
    """A listener that never accepts: connections succeed, answers never come."""
    s = socket.socket()
    s.bind(("127.0.0.1", 0))
    s.listen(64)
    return s


def _refused_url():
    s = socket.socket()
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    return f"http://127.0.0.1:{port}"


@pytest.mark.parametrize("kind", ["refused", "silent"])
def test_an_unreachable_function_means_local_mode_within_one_deadline(make_fmu, kind):
    silent = _silent_server()
    url = _refused_url() if kind == "refused" else f"http://127.0.0.1:{silent.getsockname()[1]}"
    deadline_ms = 45.0
    fmu = make_fmu(kind)
    fmu.init(strings={"cloud_url": url}, reals={"setpoint_limit": 0.4})
    took = []
    for _ in range(10):
        start = time.perf_counter()
        fmu.step([0.1, 0.0], 0.3)
        took.append(time.perf_counter() - start)
        assert fmu.integer("mode") == 0
    assert max(took) <= (deadline_ms + 100.0) / 1e3, took
    if kind == "silent":
        # It did wait for the answers, up to the deadline and no longer.
        assert np.median(took) >= 0.8 * deadline_ms / 1e3, took
    assert abs(fmu.real("u[1]")) <= 10.0
    fmu.free()
    silent.close()


def test_freeing_an_instance_with_a_transport_then_going_on(make_fmu, mpc_function):
    """The HTTP transport's background runtime must not outlive the instance in a way
    that breaks the process (fmpy unloads the library after freeInstance)."""
    for k in range(3):
        fmu = make_fmu(f"transient-{k}")
        fmu.init(strings={"cloud_url": mpc_function, "horizons": "6-10"})
        for _ in range(5):
            fmu.step([0.1, 0.0], 0.2)
        assert fmu.integer("mode") in (1, 2)
        fmu.free()
        time.sleep(0.2)
    survivor = make_fmu("survivor")
    survivor.init()
    survivor.step([0.1, 0.0], 0.0)


def test_two_instances_have_their_own_connections(make_fmu, mpc_function):
    """One instance talks to the live function, the other to a dead port: each keeps
    its own mode, and freeing the assisted one leaves the other running."""
    live = make_fmu("live")
    dead = make_fmu("dead")
    live.init(strings={"cloud_url": mpc_function, "horizons": "6-10"})
    dead.init(strings={"cloud_url": _refused_url(), "horizons": "6-10"})
    for _ in range(10):
        live.step([0.1, 0.0], 0.3)
        dead.step([0.1, 0.0], 0.3)
        assert live.integer("mode") == 1
        assert dead.integer("mode") == 0
    live.free()
    for _ in range(5):
        dead.step([0.1, 0.0], 0.3)
        assert dead.integer("mode") == 0
    assert abs(dead.real("u[1]")) <= 10.0
