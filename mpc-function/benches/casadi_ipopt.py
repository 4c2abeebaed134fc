"""The nonlinear MPC side by side: CasADi + IPOPT (the reference a Python user would
reach for) against the function's SQP, on the same 17-horizon requests, in one run.

    .venv/bin/python mpc-function/benches/casadi_ipopt.py [--requests 30] [--states nominal]

(after `tests/run`, whose environment has CasADi, and `cargo build --release -p harness
-p mpc-bench`). The requests are `mpc-bench --problem ball-and-beam-nonlinear --states
near --reference changing`'s: the states [-0.52, 0, 0], [-0.3, 0.2, 0.05] and
[0.4, 0.1, 0.02] in turn (`--states nominal`: [0.1, 0, 0], where nearly every horizon is
feasible; near the constraints most are not, and IPOPT takes long to say so), references
0.33..0.45 (a new one each request), horizons
6..22, every horizon solved. IPOPT solves each horizon's program (multiple shooting,
RK4, the spec's costs and bounds, the design's terminal set: tests/python/
nonlinear_mpc.py) from the requested state, one after another on one thread; the function
runs in process on one thread (`mpc-bench ... --threads 1 in-process`). Prints both
medians per request and their ratio. Not run by tests/run.
"""

import argparse
import pathlib
import re
import subprocess
import sys
import time

import numpy as np

ROOT = pathlib.Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "tests" / "python"))

from nonlinear_mpc import Reference, design  # noqa: E402

STATES = {"near": [[-0.52, 0.0, 0.0], [-0.3, 0.2, 0.05], [0.4, 0.1, 0.02]],
          "nominal": [[0.1, 0.0, 0.0]]}
HORIZONS = range(6, 23)
TOP, SPREAD = 0.45, 0.12
GOLDEN = 0.618_033_988_749_895


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--requests", type=int, default=30)
    parser.add_argument("--states", choices=sorted(STATES), default="near")
    parser.add_argument("--target", default=str(ROOT / "target" / "release"))
    args = parser.parse_args()
    target = pathlib.Path(args.target)
    doc = design(target / "harness")
    # IPOPT's default tolerance (1e-8), as a user would run it.
    references = {n: Reference(doc, n, tol=1e-8) for n in HORIZONS}
    times, statuses, per_horizon = [], {}, {}
    for i in range(args.requests):
        states = STATES[args.states]
        x0 = states[i % len(states)]
        r = TOP - SPREAD * ((i * GOLDEN) % 1.0)
        start = time.perf_counter()
        for n in HORIZONS:
            one = time.perf_counter()
            status, _, _ = references[n].solve(x0, r)
            per_horizon.setdefault(status, []).append(time.perf_counter() - one)
            statuses[status] = statuses.get(status, 0) + 1
        times.append(time.perf_counter() - start)
    ipopt_ms = 1e3 * float(np.median(times))
    print(f"CasADi + IPOPT: median {ipopt_ms:.1f} ms per 17-horizon request "
          f"({args.requests} requests), statuses {statuses}")
    for status, spent in sorted(per_horizon.items()):
        print(f"  {status}: median {1e3 * float(np.median(spent)):.1f} ms per horizon")
    done = subprocess.run(
        [str(target / "mpc-bench"), "--problem", "ball-and-beam-nonlinear", "--states",
         args.states, "--reference", "changing", "--solve-every-horizon", "--threads", "1",
         "in-process", "--requests", str(max(args.requests, 200))],
        capture_output=True, text=True, check=True)
    print(done.stdout.strip())
    ours_ms = float(re.search(r"median ([0-9.]+) ms", done.stdout).group(1))
    print(f"the function's SQP: median {ours_ms:.3f} ms per request, "
          f"{ipopt_ms / ours_ms:.1f}x faster than CasADi + IPOPT")


if __name__ == "__main__":
    main()
