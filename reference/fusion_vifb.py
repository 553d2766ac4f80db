#!/usr/bin/env python3
"""Reference pixel-level fusion: TSIFSD ("TIF") and ADF as the authors' MATLAB computes them.

Part of vistir's reference harness (see reference/README.md). Reads one JSON object on stdin,
writes one JSON object on stdout; any problem goes to stderr with a non-zero exit status.

Provenance
----------
A transcription into NumPy/SciPy of the MATLAB shipped with the VIFB benchmark
(github.com/xingchenzhang/VIFB, read at commit 5d29ee72176551bca1e7823598f4a1f7f5f2467f):

* ``methods/TIF/run_TIF.m`` -- function ``TIF(I1, I2)``, called as ``TIF(VI, IR)``
  (Bavirisetti & Dhuli, Infrared Physics & Technology 76, 2016);
* ``methods/ADF/run_ADF.m`` -- function ``ADF(I1, I2)``, called as ``ADF(IR, VI)``
  (Bavirisetti & Dhuli, IEEE Sensors Journal 16(1), 2016);
* ``methods/ADF/anisodiff2D.m`` -- Perona-Malik diffusion, 8 neighbours (D. S. Lopes, after
  P. Kovesi), called with option 1.

MATLAB -> NumPy/SciPy
---------------------
* ``medfilt2(I, [N N])`` on uint8 (zero padding, result uint8) ->
  ``scipy.ndimage.median_filter(I, N, mode='constant', cval=0)``; odd N only (for even N
  medfilt2 averages the two middle ranks, median_filter does not).
* ``imfilter(double(I), ones(M)/M^2, 'circular')`` -> ``scipy.ndimage.uniform_filter(I, M,
  mode='wrap', origin=o)`` with o = 0 for odd M and o = -1 for even M: imfilter puts the kernel
  centre at floor((M+1)/2) (1-based), i.e. offsets -(ceil(M/2)-1) .. floor(M/2), and
  uniform_filter with origin -1 covers the same window. Periodic for windows larger than the
  image (padarray 'circular' indexes modulo the size, as 'wrap' does). uniform_filter is a
  running sum (scipy 1.17: sum of the window, then ``sum += new - old``, each output
  ``sum / M``), axis 0 then axis 1; it differs from imfilter's direct sum by ~1e-13.
* ``imfilter(X, h, 'conv')`` with the 3x3 difference masks (zero padding) -> explicit
  differences of a zero-padded copy. 'conv' rotates the mask by 180 degrees, so the mask named
  hN samples the pixel *below*, hW the pixel to the *right*, and so on; the sum keeps MATLAB's
  term order N, S, W, E, NE, SE, SW, NW.
* ``1/(dd^2)`` with ``dd = sqrt(2)`` is 0.49999999999999989 in double, not 0.5; kept as written.
* ``cov([D1(:) D2(:)])`` -> ``np.cov(np.vstack([D1.ravel(), D2.ravel()]))`` (mean-subtracted,
  N-1). For a single pixel MATLAB's cov sees a 1x2 row, returns a scalar, and ``D11(2,2)``
  fails: reported here as an error.
* ``[V, D] = eig(C)`` -> ``np.linalg.eigh(C)`` (ascending eigenvalues, unit eigenvectors);
  ``if D(1,1) >= D(2,2)`` picks column 1 only on a tie, otherwise column 2.
* ``uint8(x)`` -> round half away from zero, saturate to [0, 255], NaN -> 0 (``to_uint8``).
  Both functions return double; run_TIF/run_ADF apply uint8 at the end.

Input
-----
One case, or ``{"cases": [case, ...]}`` to batch many (one interpreter start). A case is::

    {"method": "tsifsd" | "adf", "width": W, "height": H,
     "vis": [u8 * W*H], "tir": [u8 * W*H],       # row-major
     # tsifsd, optional: "median_size": 3 (odd), "mean_size": 35
     # adf, optional:    "iterations": 10, "delta_t": 0.15, "kappa": 30.0
    }

A third method exposes the diffusion alone (for checking the intermediate images)::

    {"method": "anisodiff", "width": W, "height": H, "image": [u8 * W*H],
     "iterations": 10, "delta_t": 0.15, "kappa": 30.0}      # -> {"diffused": [float...]}

Unknown keys are rejected.

Output
------
For one case ``{"tool", "numpy", "scipy", "fused": [u8...], ...diagnostics}``; for a batch
``{"tool", "numpy", "scipy", "results": [ {...} per case ]}``. A case the authors' code cannot
run gives ``{"error": "..."}`` instead of ``fused``. Diagnostics: TSIFSD ``nan_pixels`` (pixels
where S1 = S2 = 0, i.e. 0/0 weights); ADF ``weights`` ([p1, p2] for IR, VIS, or null when not
finite) and ``eigvec``.
"""

from __future__ import annotations

import json
import math
import sys

TSIFSD_KEYS = {"method", "width", "height", "vis", "tir", "median_size", "mean_size"}
ADF_KEYS = {"method", "width", "height", "vis", "tir", "iterations", "delta_t", "kappa"}
DIFF_KEYS = {"method", "width", "height", "image", "iterations", "delta_t", "kappa"}


def bad(msg: str) -> None:
    print(f"fusion_vifb.py: bad input: {msg}", file=sys.stderr)
    sys.exit(2)


def check_case(case: dict) -> None:
    if not isinstance(case, dict):
        bad("a case must be an object")
    method = case.get("method")
    keys = {"tsifsd": TSIFSD_KEYS, "adf": ADF_KEYS, "anisodiff": DIFF_KEYS}.get(method)
    if keys is None:
        bad(f"method must be 'tsifsd', 'adf' or 'anisodiff', got {method!r}")
    unknown = set(case) - keys
    if unknown:
        bad(f"unknown keys {sorted(unknown)}")
    w, h = case.get("width"), case.get("height")
    if not (isinstance(w, int) and isinstance(h, int) and w > 0 and h > 0):
        bad("width and height must be positive integers")
    for name in ("image",) if method == "anisodiff" else ("vis", "tir"):
        px = case.get(name)
        if not isinstance(px, list) or len(px) != w * h:
            bad(f"{name} must be a list of width*height = {w * h} samples")
    if method == "tsifsd":
        n = case.get("median_size", 3)
        m = case.get("mean_size", 35)
        if not (isinstance(n, int) and n > 0 and n % 2 == 1):
            bad("median_size must be a positive odd integer")
        if not (isinstance(m, int) and m > 0):
            bad("mean_size must be a positive integer")


def to_uint8(x):
    """MATLAB's uint8(): round half away from zero, saturate, NaN -> 0."""
    import numpy as np

    with np.errstate(invalid="ignore"):
        fl = np.floor(x)
        r = fl + ((x - fl) >= 0.5)  # x - floor(x) is exact, so no x + 0.5 rounding trap
        r = np.where(np.isnan(x), 0.0, np.clip(r, 0.0, 255.0))
    return r.astype(np.uint8)


def tif(I1, I2, n: int, m: int):
    """TIF(I1 = VI, I2 = IR) as in run_TIF.m; returns (double image, count of 0/0 pixels)."""
    import numpy as np
    from scipy import ndimage

    origin = 0 if m % 2 == 1 else -1

    def two_scale(I):
        med = ndimage.median_filter(I, size=n, mode="constant", cval=0)  # uint8 stays uint8
        b = ndimage.uniform_filter(I.astype(np.float64), size=m, mode="wrap", origin=origin)
        d = I.astype(np.float64) - b
        s = (b - med.astype(np.float64)) ** 2
        return b, d, s

    b1, d1, S1 = two_scale(I1)
    b2, d2, S2 = two_scale(I2)
    with np.errstate(invalid="ignore", divide="ignore"):
        w1 = S1 / (S1 + S2)
        w2 = S2 / (S1 + S2)
    F1 = w1 * d1 + w2 * d2
    F2 = 0.5 * b1 + 0.5 * b2
    return F1 + F2, int(np.count_nonzero((S1 + S2) == 0))


def anisodiff2d(im, num_iter: int, delta_t: float, kappa: float):
    """anisodiff2D(im, num_iter, delta_t, kappa, option = 1)."""
    import numpy as np

    diff = im.astype(np.float64)
    dx = 1.0
    dy = 1.0
    dd = math.sqrt(2.0)
    h, w = diff.shape
    for _ in range(num_iter):
        p = np.pad(diff, 1)  # imfilter's default: zeros outside

        def nb(oy, ox):  # neighbour at (y + oy, x + ox) minus the pixel
            return p[1 + oy : 1 + oy + h, 1 + ox : 1 + ox + w] - diff

        # 'conv' flips each mask: hN reads the row below, hW the column to the right.
        nN, nS, nW, nE = nb(1, 0), nb(-1, 0), nb(0, 1), nb(0, -1)
        nNE, nSE, nSW, nNW = nb(1, -1), nb(-1, -1), nb(-1, 1), nb(1, 1)
        c = [np.exp(-((g / kappa) ** 2)) for g in (nN, nS, nW, nE, nNE, nSE, nSW, nNW)]
        cN, cS, cW, cE, cNE, cSE, cSW, cNW = c
        diff = diff + delta_t * (
            (1 / (dy**2)) * cN * nN
            + (1 / (dy**2)) * cS * nS
            + (1 / (dx**2)) * cW * nW
            + (1 / (dx**2)) * cE * nE
            + (1 / (dd**2)) * cNE * nNE
            + (1 / (dd**2)) * cSE * nSE
            + (1 / (dd**2)) * cSW * nSW
            + (1 / (dd**2)) * cNW * nNW
        )
    return diff


def adf(I1, I2, num_iter: int, delta_t: float, kappa: float):
    """ADF(I1 = IR, I2 = VI) as in run_ADF.m; returns (double image, weights, eigenvector)."""
    import numpy as np

    A1 = anisodiff2d(I1, num_iter, delta_t, kappa)
    A2 = anisodiff2d(I2, num_iter, delta_t, kappa)
    D1 = I1.astype(np.float64) - A1
    D2 = I2.astype(np.float64) - A2
    if D1.size == 1:
        raise ValueError(
            "single pixel: MATLAB's cov([D1(:) D2(:)]) of a 1x2 row is a scalar and "
            "D11(2,2) is out of range"
        )
    C = np.cov(np.vstack([D1.ravel(), D2.ravel()]))
    evals, evecs = np.linalg.eigh(C)
    v = evecs[:, 0] if evals[0] >= evals[1] else evecs[:, 1]
    with np.errstate(invalid="ignore", divide="ignore"):
        pca = v / np.sum(v)
        F = pca[0] * D1 + pca[1] * D2 + (0.5 * A1 + 0.5 * A2)
    weights = [float(x) for x in pca] if np.all(np.isfinite(pca)) else None
    return F, weights, [float(x) for x in v]


def run_case(case: dict) -> dict:
    import numpy as np

    w, h = case["width"], case["height"]
    diff_args = (
        int(case.get("iterations", 10)),
        float(case.get("delta_t", 0.15)),
        float(case.get("kappa", 30.0)),
    )
    if case["method"] == "anisodiff":
        im = np.asarray(case["image"], dtype=np.int64)
        if im.min() < 0 or im.max() > 255:
            bad("image samples must be in 0..=255")
        A = anisodiff2d(im.astype(np.uint8).reshape(h, w), *diff_args)
        return {"diffused": A.ravel().tolist()}
    vis = np.asarray(case["vis"], dtype=np.int64)
    tir = np.asarray(case["tir"], dtype=np.int64)
    for name, a in (("vis", vis), ("tir", tir)):
        if a.size and (a.min() < 0 or a.max() > 255):
            bad(f"{name} samples must be in 0..=255")
    vis = vis.astype(np.uint8).reshape(h, w)
    tir = tir.astype(np.uint8).reshape(h, w)
    if case["method"] == "tsifsd":
        F, nan_pixels = tif(vis, tir, case.get("median_size", 3), case.get("mean_size", 35))
        return {"fused": to_uint8(F).ravel().tolist(), "nan_pixels": nan_pixels}
    try:
        F, weights, v = adf(tir, vis, *diff_args)  # the authors' order: IR first
    except ValueError as e:
        return {"error": str(e)}
    return {"fused": to_uint8(F).ravel().tolist(), "weights": weights, "eigvec": v}


def main() -> None:
    try:
        req = json.load(sys.stdin)
    except json.JSONDecodeError as e:
        bad(f"not JSON: {e}")
    if not isinstance(req, dict):
        bad("expected a JSON object")
    batch = "cases" in req
    if batch:
        if set(req) != {"cases"} or not isinstance(req["cases"], list):
            bad("a batch is exactly {\"cases\": [...]}")
        cases = req["cases"]
    else:
        cases = [req]
    for case in cases:
        check_case(case)

    import numpy as np
    import scipy

    results = [run_case(c) for c in cases]
    head = {"tool": "numpy+scipy", "numpy": np.__version__, "scipy": scipy.__version__}
    out = {**head, "results": results} if batch else {**head, **results[0]}
    json.dump(out, sys.stdout, allow_nan=False)
    sys.stdout.write("\n")


if __name__ == "__main__":
    main()
