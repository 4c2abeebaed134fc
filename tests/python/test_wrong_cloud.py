"""The FMU, stepped by fmpy, against a wrong cloud: a stand-in function on loopback that
forwards every request to the real MPC function and corrupts its answer in one way.
Whatever it sends, the ball stays on the beam, the controller acts on no unsafe plan,
and the FMI logger says why; against the honest function nothing is discarded."""

import copy
import json
import threading
import urllib.request
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer

import numpy as np
import pytest

from conftest import X_MAX, LogCapture, closed_loop, harness_design

SECONDS = 6.0
WARNING = 1


class WrongCloud:
    """A function that answers with the real function's results corrupted by `kind`:

    bound         every input at its upper bound, states rolled out honestly
    lying_states  the same inputs, states that claim to stay at the requested state
    no_terminal   the real MPC of the spec without its terminal constraint, claiming the
                  controller's spec
    skewed_model  the real MPC of a model with the actuator gain 30% high, answered by a
                  function too old to send a fingerprint
    fingerprint   the honest answer, with the fingerprint of another spec
    """

    def __init__(self, upstream, kind, doc, model=None):
        """`doc` is the spec's `harness design --json`; `model(x, u)` the controller's
        one-sample model for the honest roll-out of `bound` (default: the design's
        `A x + B u`). For a spec with nonlinear dynamics the skewed model is its
        linearization with the gain skewed, as a linear spec."""
        self.upstream = upstream
        self.kind = kind
        a, b = np.array(doc["A"]), np.array(doc["B"])
        self.model = model or (lambda x, u: a @ x + b @ u)
        self.u_max = doc["spec"]["u_max"]
        self.no_terminal = dict(doc["spec"], terminal="none")
        skewed = copy.deepcopy(doc["spec"])
        if "dynamics" in skewed:
            del skewed["dynamics"]
            skewed["A"], skewed["B"] = doc["A"], doc["B"]
        skewed["B"] = [[1.3 * v for v in row] for row in skewed["B"]]
        self.skewed = skewed
        self.answered = 0
        wrong = self

        class Handler(BaseHTTPRequestHandler):
            def do_POST(self):
                body = self.rfile.read(int(self.headers["Content-Length"]))
                answer = json.dumps(wrong.answer(json.loads(body))).encode()
                try:
                    self.send_response(200)
                    self.send_header("Content-Type", "application/json")
                    self.send_header("Content-Length", str(len(answer)))
                    self.end_headers()
                    self.wfile.write(answer)
                except (BrokenPipeError, ConnectionResetError):
                    # The controller stopped waiting (its deadline): as a late answer.
                    pass

            def log_message(self, *args):
                pass

        self.server = ThreadingHTTPServer(("127.0.0.1", 0), Handler)
        self.url = f"http://127.0.0.1:{self.server.server_address[1]}"
        self.thread = threading.Thread(target=self.server.serve_forever, daemon=True)
        self.thread.start()

    def close(self):
        self.server.shutdown()
        self.server.server_close()

    def forward(self, request):
        req = urllib.request.Request(
            self.upstream + "/v1/solve",
            data=json.dumps(request).encode(),
            headers={"Content-Type": "application/json"},
        )
        with urllib.request.urlopen(req, timeout=5.0) as r:
            return json.loads(r.read())

    def answer(self, request):
        self.answered += 1
        asked = dict(request)
        if self.kind in ("no_terminal", "skewed_model"):
            asked.pop("problem", None)
            asked["spec"] = self.no_terminal if self.kind == "no_terminal" else self.skewed
        response = self.forward(asked)
        if self.kind == "no_terminal":
            response["fingerprint"] = request["fingerprint"]
        elif self.kind == "skewed_model":
            response.pop("fingerprint", None)
        elif self.kind == "fingerprint":
            response["fingerprint"] = "sha256:" + "0" * 64
        elif self.kind in ("bound", "lying_states"):
            response["fingerprint"] = request["fingerprint"]
            for result in response["results"]:
                n = result["horizon"]
                x = np.array(request["state"], dtype=float)
                states = [x.tolist()]
                for _ in range(n):
                    if self.kind == "bound":
                        x = self.model(x, np.array(self.u_max))
                    states.append(x.tolist())
                result.update(
                    status="optimal",
                    cost=0.0,
                    inputs=[list(self.u_max)] * n,
                    states=states,
                )
        return response


@pytest.fixture(scope="module")
def doc():
    return harness_design("ball-and-beam")


def discards_logged(log):
    return [m for s, c, m in log.messages if c == "logStatusWarning" and "discarded a plan" in m]


# kind -> the reason the controller must name, and from when on none of its plans may be
# used (None: some may). Before the first set-point step (0.5 s) the ball rests at the
# reference and the skewed model's plan is all zeros, which is a correct plan for any
# actuator gain; a plan without terminal constraint that happens to end inside the
# terminal set is a correct plan too.
KINDS = {
    "bound": ("state_bound", 0.0),
    "lying_states": ("model", 0.0),
    "skewed_model": ("model", 0.6),
    "fingerprint": ("fingerprint", 0.0),
    "no_terminal": ("terminal", None),
}


@pytest.mark.parametrize("kind", list(KINDS))
def test_a_wrong_cloud_never_moves_the_ball_off_the_beam(make_fmu, mpc_function, doc, kind):
    reason, local_after_s = KINDS[kind]
    wrong = WrongCloud(mpc_function, kind, doc)
    try:
        log = LogCapture(f"wrong-{kind}")
        fmu = make_fmu(f"wrong-{kind}")
        fmu.slave.setDebugLogging(True, ["logStatusWarning"])
        fmu.init(
            strings={"cloud_url": wrong.url, "horizons": "6-9"},
            reals={"setpoint_limit": 0.4},
        )
        trace = closed_loop(fmu, SECONDS)
    finally:
        wrong.close()
    assert wrong.answered > 0
    assert np.max(np.abs(trace["x"][:, 0])) <= X_MAX[0], np.max(np.abs(trace["x"][:, 0]))
    assert np.all(np.abs(trace["x"]) <= X_MAX + 1e-6), np.max(np.abs(trace["x"]), axis=0)
    if local_after_s is not None:
        # No plan of this kind is used from then on (the walk of an earlier correct one
        # may go on in transition mode).
        later = trace["mode"][trace["t"] >= local_after_s]
        assert np.all(later != 1), f"assisted in {np.mean(later == 1):.0%}"
    if local_after_s == 0.0:
        assert np.all(trace["mode"] == 0)
    messages = discards_logged(log)
    assert any(f"({reason})" in m for m in messages), messages
    # Rate-limited: the first of each kind and a summary per 10 s, not one per sample.
    warnings = [m for s, c, m in log.messages if s == WARNING]
    assert 1 <= len(warnings) <= 10, warnings


def test_the_honest_function_is_never_discarded(make_fmu, mpc_function):
    log = LogCapture("honest")
    fmu = make_fmu("honest")
    fmu.slave.setDebugLogging(True, ["logStatusWarning"])
    fmu.init(strings={"cloud_url": mpc_function}, reals={"setpoint_limit": 0.4})
    trace = closed_loop(fmu, 12.0)
    assert np.mean(trace["mode"] == 1) >= 0.9
    assert discards_logged(log) == []
    assert np.all(np.abs(trace["x"]) <= X_MAX + 1e-6)
