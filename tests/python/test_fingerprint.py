"""The spec fingerprint computed here, from the byte layout documented in
plant-model/src/fingerprint.rs (module docs) with hashlib and struct only, against the
fingerprint the project reports: `harness design --json` (what a user compares by hand)
and the real MPC function's answer (what the controller compares with its own).

The layout is a promise between an FMU and a function built separately (another
version, another machine): nothing here calls the Rust code that hashes. The values
hashed are the spec as the project parses it: the discrete A and B (the zero-order hold
of a continuous spec, the discretized linearization of a nonlinear one) from
`harness design --json`, everything else from the spec that document carries. The
canonical form of the expressions is computed here from the expression grammar
(plant-model/src/expr.rs docs) and the canonical form's rules (fingerprint.rs docs).
"""

import hashlib
import json
import math
import re
import struct
import urllib.request

import pytest

from conftest import SPECS_DIR, harness_design

DOMAIN = b"cloud-assisted-control/spec-fingerprint/v1"
DYNAMICS = b"dynamics/v1"
FUNCS = {"sin", "cos", "tan", "asin", "acos", "atan", "sinh", "cosh", "tanh", "exp",
         "ln", "log10", "sqrt", "abs"}

# (problem as the harness and the function name it, its spec file for the function)
CASES = {
    "ball-and-beam": "ball-and-beam",
    "quad-tank": str(SPECS_DIR / "quad-tank.toml"),
    "ball-and-beam-nonlinear": "ball-and-beam-nonlinear",
    "quad-tank-nonlinear": str(SPECS_DIR / "quad-tank-nonlinear.toml"),
}


def f64(v):
    """An f64 as hashed: IEEE 754 bits, little endian, -0.0 as 0.0."""
    return struct.pack("<d", 0.0 if v == 0.0 else float(v))


def u64(k):
    return struct.pack("<Q", k)


def number_text(v):
    """The canonical spelling of a number: shortest round-trip digits, positional with
    a fractional digit for 1e-4 <= |v| < 1e16 (and 0), else `<mantissa>e<exponent>`."""
    text = repr(float(v))  # Python's repr: the same digits and the same thresholds
    if "e" in text:
        mantissa, exponent = text.split("e")
        text = f"{mantissa}e{int(exponent)}"
    return text


class Canonical:
    """The expression grammar, parsed into the canonical form directly."""

    TOKEN = re.compile(r"\s*(?:(\d+(?:\.\d+)?(?:[eE][+-]?\d+)?|\.\d+(?:[eE][+-]?\d+)?)"
                       r"|([A-Za-z_][A-Za-z0-9_]*)|(\*\*|[-+*/^()]))")

    def __init__(self, text, states, inputs, parameters):
        self.tokens = []
        at = 0
        while text[at:].strip():
            match = self.TOKEN.match(text, at)
            assert match, f"cannot tokenize {text[at:]!r}"
            number, name, op = match.groups()
            assert op != "**"
            self.tokens.append(("num", float(number)) if number else
                               ("name", name) if name else ("op", op))
            at = match.end()
        self.tokens.append(("end", None))
        self.at = 0
        self.states, self.inputs = states, inputs
        self.names = sorted(parameters)  # name order
        self.values = parameters

    def form(self):
        text, _ = self.expr()
        assert self.tokens[self.at][0] == "end"
        return text

    # Each rule returns (canonical text, constant value or None when it has a variable).
    def peek_op(self, *ops):
        kind, value = self.tokens[self.at]
        return kind == "op" and value in ops

    def binary(self, operand, ops):
        left, lv = operand()
        while self.peek_op(*ops):
            op = self.tokens[self.at][1]
            self.at += 1
            right, rv = operand()
            value = None
            if lv is not None and rv is not None:
                value = {"+": lambda: lv + rv, "-": lambda: lv - rv,
                         "*": lambda: lv * rv, "/": lambda: lv / rv}[op]()
            left, lv = f"({left}{op}{right})", value
        return left, lv

    def expr(self):
        return self.binary(self.term, ("+", "-"))

    def term(self):
        return self.binary(self.unary, ("*", "/"))

    def unary(self):
        if self.peek_op("-"):
            self.at += 1
            text, value = self.unary()
            return f"(-{text})", None if value is None else -value
        if self.peek_op("+"):
            self.at += 1
            return self.unary()
        return self.power()

    def power(self):
        base, bv = self.atom()
        if not self.peek_op("^"):
            return base, bv
        self.at += 1
        exponent, ev = self.unary()
        if ev is None:
            return f"({base}^{exponent})", None
        if ev == int(ev) and abs(ev) <= 64:
            return f"({base}^{int(ev)})", None if bv is None else bv ** int(ev)
        return f"({base}^{number_text(ev)})", None if bv is None else bv ** ev

    def atom(self):
        kind, value = self.tokens[self.at]
        self.at += 1
        if kind == "num":
            return number_text(value), value
        if kind == "op" and value == "(":
            inner = self.expr()
            assert self.peek_op(")")
            self.at += 1
            return inner
        assert kind == "name", (kind, value)
        if self.peek_op("("):
            assert value in FUNCS, value
            self.at += 1
            arg, av = self.expr()
            assert self.peek_op(")")
            self.at += 1
            # No constant argument occurs in the specs tested here.
            assert av is None, "a constant function argument: evaluate it as the spec's docs say"
            return f"{value}({arg})", None
        if value in self.states:
            return f"x{self.states.index(value)}", None
        if value in self.inputs:
            return f"u{self.inputs.index(value)}", None
        if value in self.values:
            return f"p{self.names.index(value)}", self.values[value]
        assert value == "pi", value
        return number_text(math.pi), math.pi


def matrix(value):
    """Rows of numbers, or a bare number for a 1x1 matrix."""
    return [[value]] if isinstance(value, (int, float)) else value


def canonical_bytes(design):
    """The byte string of the documented layout, for a `harness design --json` document."""
    spec = design["spec"]
    a, b = design["A"], design["B"]
    n, m = len(a), len(b[0])
    c = matrix(spec["C"]) if "C" in spec else [[float(i == j) for j in range(n)]
                                                for i in range(n)]
    out = bytearray(DOMAIN)
    out += u64(n) + u64(m) + u64(len(c))
    out += f64(spec["dt"])
    for rows in (a, b, c, matrix(spec["Q"]), matrix(spec["R"])):
        for row in rows:
            for v in row:
                out += f64(v)
    for key, size, absent in (("x_min", n, -math.inf), ("x_max", n, math.inf),
                              ("u_min", m, -math.inf), ("u_max", m, math.inf)):
        values = spec.get(key) or [None] * size
        assert len(values) == size, key
        for v in values:
            out += f64(absent if v is None else v)
    out += bytes([{"invariant": 0, "none": 1}[spec.get("terminal", "invariant")]])
    d = spec.get("dynamics")
    if d is not None:
        out += DYNAMICS
        integrator = d.get("integrator", {})
        out += bytes([{"rk4": 0, "euler": 1}[integrator["method"]]])
        out += u64(integrator.get("substeps", 1))
        parameters = d.get("parameters", {})
        out += u64(len(parameters))
        for name in sorted(parameters):
            out += f64(parameters[name])
        for v in d.get("x_op", [0.0] * n) + d.get("u_op", [0.0] * m):
            out += f64(v)
        for text in d["f"]:
            form = Canonical(text, d["states"], d["inputs"], parameters).form().encode()
            out += u64(len(form)) + form
    return bytes(out)


def fingerprint(design):
    return "sha256:" + hashlib.sha256(canonical_bytes(design)).hexdigest()


def test_the_canonical_form_of_the_ball_and_beam_expression():
    # Written out by hand from the grammar and the rules: the known answer for the
    # canonical form itself (the grammar's precedence, numbers, slots, powi).
    parameters = {"g": 9.80665}
    form = Canonical("5/7*(r*(0.44*V)^2 - g*sin(a))", ["r", "v", "a"], ["V"],
                     parameters).form()
    assert form == "((5.0/7.0)*((x0*((0.44*u0)^2))-(p0*sin(x2))))"
    assert Canonical("-k*x^-0.5 + 1e-5*pi", ["x"], [], {"k": 1.0}).form() == \
        "(((-p0)*(x0^-0.5))+(1e-5*3.141592653589793))"
    assert Canonical("-x^2 - 2^3^2/x", ["x"], [], {}).form() == "((-(x0^2))-((2.0^9)/x0))"
    assert Canonical("x^g", ["x"], [], {"g": 2.0}).form() == "(x0^2)"


@pytest.mark.parametrize("key", CASES)
def test_the_documented_layout_gives_the_fingerprint_harness_design_reports(key):
    design = harness_design(CASES[key])
    assert ("dynamics" in design["spec"]) == key.endswith("nonlinear")
    assert fingerprint(design) == design["fingerprint"], (
        f"{key}: the fingerprint computed from the layout documented in "
        "plant-model/src/fingerprint.rs differs from the project's: either the layout "
        "changed (then FMUs and functions built before and after no longer accept each "
        "other's plans: version it) or its docs no longer say what is hashed")


@pytest.mark.parametrize("key", CASES)
def test_the_function_answers_with_the_fingerprint_of_the_documented_layout(
        key, mpc_function_with_specs):
    design = harness_design(CASES[key])
    n = len(design["A"])
    body = json.dumps({"problem": design["spec"]["name"], "state": [0.0] * n,
                       "horizons": [4]}).encode()
    request = urllib.request.Request(mpc_function_with_specs + "/v1/solve", body,
                                     {"content-type": "application/json"})
    with urllib.request.urlopen(request, timeout=60) as r:
        answer = json.loads(r.read())
    assert answer["problem"] == design["spec"]["name"]
    assert answer["fingerprint"] == fingerprint(design), key
