#!/usr/bin/env python3
"""Reference propagator: two-body + J2 in an Earth-centred inertial frame.

Part of vistir's reference harness (see reference/README.md). Reads one JSON
object on stdin, writes one JSON object on stdout; any problem goes to stderr
with a non-zero exit status.

Input (SI units, ECI frame with +z along the Earth's pole, t0 = 0):

    {
      "mu":      3.986004418e14,          # m^3/s^2, > 0
      "j2":      1.08262668e-3,           # dimensionless, may be 0
      "r_earth": 6378137.0,               # m, > 0 (J2 reference radius)
      "state":   [x, y, z, vx, vy, vz],   # m, m/s at t = 0
      "t_end":   5553.6,                  # s, non-zero; negative = backwards
      "t_eval":  [0.0, 60.0, ...]         # optional; s, within [0, t_end],
                                          # monotone in the direction of t_end
    }

Unknown keys are rejected so that a typo ("tend") fails loudly instead of
silently using a default.

Output:

    {"tool": "scipy", "version": "<scipy.__version__>", "method": "DOP853",
     "rtol": 1e-13, "atol": 1e-9,
     "t": [...], "states": [[x, y, z, vx, vy, vz], ...], "nfev": <int>}

Without "t_eval", "t" holds the integrator's own accepted steps (always
starting at 0 and ending exactly at t_end). Floats are written with Python's
shortest round-trip repr, so they parse back bit-exactly in Rust.

Dynamics:

    a = -mu r / |r|^3
        + 1.5 J2 mu R^2 / |r|^5 * [x (5 z^2/|r|^2 - 1),
                                   y (5 z^2/|r|^2 - 1),
                                   z (5 z^2/|r|^2 - 3)]

Tolerances (fixed, reported in the output): DOP853 with rtol = 1e-13,
atol = 1e-9. solve_ivp weights each component's local error by
atol + rtol*|y_i|. For LEO positions (|y_i| up to ~7e6 m) rtol*|y_i| ~ 7e-7 m
dwarfs atol, so the relative tolerance governs position; for velocity
components (<= ~8e3 m/s) rtol*|v_i| <= 8e-10 m/s, so atol = 1e-9 m/s is the
bound there. Components passing through zero also fall back to atol. 1e-13 is
about 450 ulp: tight enough that the reference is far more accurate than the
Rust integrator under test, while staying clear of the floor where
round-off takes over: solve_ivp itself raises any rtol below 100*eps
(~2.2e-14) to that value with a warning.
"""

from __future__ import annotations

import json
import math
import sys

METHOD = "DOP853"
RTOL = 1e-13
ATOL = 1e-9

REQUIRED = ("mu", "j2", "r_earth", "state", "t_end")
OPTIONAL = ("t_eval",)


class InputError(ValueError):
    """Bad input: reported on stderr, exit status 2."""


def _number(doc: dict, key: str) -> float:
    value = doc[key]
    # bool is an int subclass in Python; JSON true/false is never a number here.
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise InputError(f"'{key}' must be a number, got {json.dumps(value)}")
    value = float(value)
    if not math.isfinite(value):
        raise InputError(f"'{key}' must be finite, got {value}")
    return value


def _number_list(doc: dict, key: str) -> list[float]:
    value = doc[key]
    if not isinstance(value, list):
        raise InputError(f"'{key}' must be a list of numbers, got {json.dumps(value)}")
    return [_number({f"{key}[{i}]": v}, f"{key}[{i}]") for i, v in enumerate(value)]


def parse_input(text: str) -> dict:
    if not text.strip():
        raise InputError("stdin is empty; expected a JSON object (see the docstring)")
    try:
        doc = json.loads(text)
    except json.JSONDecodeError as err:
        raise InputError(f"stdin is not valid JSON: {err}") from None
    if not isinstance(doc, dict):
        raise InputError("stdin must hold a JSON object")

    missing = [k for k in REQUIRED if k not in doc]
    if missing:
        raise InputError(f"missing key(s): {', '.join(missing)}")
    unknown = sorted(set(doc) - set(REQUIRED) - set(OPTIONAL))
    if unknown:
        raise InputError(
            f"unknown key(s): {', '.join(unknown)} "
            f"(allowed: {', '.join(REQUIRED + OPTIONAL)})"
        )

    mu = _number(doc, "mu")
    j2 = _number(doc, "j2")
    r_earth = _number(doc, "r_earth")
    t_end = _number(doc, "t_end")
    state = _number_list(doc, "state")

    if mu <= 0.0:
        raise InputError(f"'mu' must be > 0, got {mu}")
    if r_earth <= 0.0:
        raise InputError(f"'r_earth' must be > 0, got {r_earth}")
    if len(state) != 6:
        raise InputError(f"'state' must have 6 elements [x,y,z,vx,vy,vz], got {len(state)}")
    if math.hypot(*state[:3]) == 0.0:
        raise InputError("'state' position must be non-zero")
    if t_end == 0.0:
        raise InputError("'t_end' must be non-zero")

    t_eval = None
    if doc.get("t_eval") is not None:
        t_eval = _number_list(doc, "t_eval")
        if not t_eval:
            raise InputError("'t_eval' must not be empty (omit it for solver steps)")
        lo, hi = min(0.0, t_end), max(0.0, t_end)
        for i, t in enumerate(t_eval):
            if not lo <= t <= hi:
                raise InputError(f"'t_eval[{i}]' = {t} is outside [0, t_end] = [{lo}, {hi}]")
        sign = 1.0 if t_end > 0.0 else -1.0
        for i in range(1, len(t_eval)):
            if sign * (t_eval[i] - t_eval[i - 1]) < 0.0:
                raise InputError(
                    "'t_eval' must be monotone in the direction of integration "
                    f"(t_eval[{i - 1}] = {t_eval[i - 1]}, t_eval[{i}] = {t_eval[i]})"
                )

    return {"mu": mu, "j2": j2, "r_earth": r_earth, "state": state,
            "t_end": t_end, "t_eval": t_eval}


def make_rhs(mu: float, j2: float, r_earth: float):
    k = 1.5 * j2 * mu * r_earth * r_earth

    def rhs(_t, y):
        x, yy, z, vx, vy, vz = y
        r2 = x * x + yy * yy + z * z
        r = math.sqrt(r2)
        inv_r3 = 1.0 / (r2 * r)
        kep = -mu * inv_r3
        c = k * inv_r3 / r2  # 1.5 J2 mu R^2 / r^5
        zz = 5.0 * z * z / r2
        return [
            vx,
            vy,
            vz,
            kep * x + c * x * (zz - 1.0),
            kep * yy + c * yy * (zz - 1.0),
            kep * z + c * z * (zz - 3.0),
        ]

    return rhs


def main() -> int:
    try:
        params = parse_input(sys.stdin.read())
    except InputError as err:
        print(f"twobody_j2.py: bad input: {err}", file=sys.stderr)
        return 2

    import numpy as np
    import scipy
    from scipy.integrate import solve_ivp

    sol = solve_ivp(
        make_rhs(params["mu"], params["j2"], params["r_earth"]),
        (0.0, params["t_end"]),
        np.asarray(params["state"], dtype=float),
        method=METHOD,
        t_eval=None if params["t_eval"] is None else np.asarray(params["t_eval"]),
        rtol=RTOL,
        atol=ATOL,
    )
    if not sol.success:
        print(f"twobody_j2.py: integration failed: {sol.message}", file=sys.stderr)
        return 1
    if not np.all(np.isfinite(sol.y)):
        print("twobody_j2.py: integration produced non-finite states", file=sys.stderr)
        return 1

    out = {
        "tool": "scipy",
        "version": scipy.__version__,
        "method": METHOD,
        "rtol": RTOL,
        "atol": ATOL,
        "t": [float(t) for t in sol.t],
        "states": [[float(v) for v in col] for col in sol.y.T],
        "nfev": int(sol.nfev),
    }
    json.dump(out, sys.stdout, allow_nan=False)
    sys.stdout.write("\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
