#!/usr/bin/env python3
"""Times scipy's DOP853 on the job vistir's truth propagation does: two satellites (target and
inspector, 15 m apart) under two-body + J2 for `t_end` seconds, with the state reported on a
10 Hz grid (dense output through `t_eval`). Same tolerances as twobody_j2.py.

JSON in:  {"mu", "j2", "r_earth", "states": [[6], [6]], "t_end", "rate_hz", "repeats"}
JSON out: {"tool": "scipy", "version", "method", "seconds_median", "seconds_all", "points", "nfev"}
"""

from __future__ import annotations

import json
import statistics
import sys
import time

import numpy as np
import scipy
from scipy.integrate import solve_ivp

from twobody_j2 import ATOL, METHOD, RTOL, make_rhs  # noqa: E402


def main() -> int:
    req = json.load(sys.stdin)
    rhs = make_rhs(float(req["mu"]), float(req["j2"]), float(req["r_earth"]))
    t_end = float(req["t_end"])
    t_eval = np.arange(0.0, t_end + 1e-9, 1.0 / float(req["rate_hz"]))
    times, nfev = [], 0
    for _ in range(int(req.get("repeats", 5))):
        start = time.perf_counter()
        nfev = 0
        for state in req["states"]:
            sol = solve_ivp(rhs, (0.0, t_end), state, method=METHOD, rtol=RTOL, atol=ATOL, t_eval=t_eval)
            if not sol.success:
                print(f"bench_twobody_j2.py: solver failed: {sol.message}", file=sys.stderr)
                return 1
            nfev += int(sol.nfev)
        times.append(time.perf_counter() - start)
    json.dump(
        {
            "tool": "scipy",
            "version": scipy.__version__,
            "method": METHOD,
            "seconds_median": statistics.median(times),
            "seconds_all": times,
            "points": int(len(t_eval)),
            "nfev": nfev,
        },
        sys.stdout,
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
