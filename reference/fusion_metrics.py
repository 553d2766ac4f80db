#!/usr/bin/env python3
"""Reference fusion-quality metrics: a NumPy/SciPy transcription of VIFB's MATLAB.

Part of vistir's reference harness (see reference/README.md). Reads one JSON
object on stdin, writes one JSON object on stdout; any problem goes to stderr
with a non-zero exit status.

Transcribed line by line from the VIFB benchmark (github.com/xingchenzhang/VIFB,
folder metrics/, commit 5d29ee72):

    metricsEntropy.m            EN    256-bin histogram entropy, log2 (bits)
    metricsCross_entropy.m      CE    sum P_src log2(P_src/P_fused) over bins
                                      where both are non-zero, mean of VI, IR
    metricsMutinf.m             MI    MI(VI,F) + MI(IR,F), natural log, each
                                      image min-max normalised and rounded
                                      (int16) to 256 levels
    metricsPsnr.m               PSNR  20 log10(255 / sqrt((m(VI,F)+m(IR,F))/2))
    metricsRmse.m               RMSE  (m(VI,F) + m(IR,F)) / 2
                                      with m(a,b) = sqrt(sum (a-b)^2) / (M N)
    metricsSsim.m               SSIM  ssim(VI,F) + ssim(IR,F); 11x11 Gaussian,
                                      sigma 1.5, K = 0.01/0.03, L = 255, 'valid'
    metricsVariance.m           SD    population standard deviation of F
    metricsAvg_gradient.m       AG    MATLAB gradient(), sum / ((r-1)(c-1))
    metricsEdge_intensity.m     EI    imfilter Sobel, 'replicate'
    metricsSpatial_frequency.m  SF    sqrt(RF + CF), both divided by M N
    metricsQabf.m               Qabf  Xydeas-Petrovic, conv2 'same'
    metricsQcb.m                Qcb   Chen-Blum (from Z. Liu's metricChenBlum.m)
    metricsQcv.m                Qcv   Chen-Varshney (from Z. Liu's metricChen.m)

MATLAB built-ins are reproduced as follows (from MATLAB's documentation):
round / int16 round half away from zero (never NumPy's half-to-even);
filter2(h, x, 'same'|'valid') is correlation with zero padding;
conv2(x, h, 'same') is convolution with zero padding; imfilter(x, h,
'replicate') is correlation with edge replication; fspecial('gaussian', 11,
1.5) is the normalised sampled Gaussian; freqspace(n) gives
(k - floor(n/2)) * 2/n; fftshift / ifftshift are NumPy's; blkproc pads the
last partial blocks with zeros, so every block of mean2 has 16 x 16 samples.
The complex results of MATLAB's ifft2 are kept complex exactly as in MATLAB
(abs() in Qcb; x.^2 in Qcv, of which the real part is reported).

Input:

    {"cases": [{"name": "noise_64x48", "width": 64, "height": 48,
                "vis": [u8, ...], "tir": [u8, ...], "fused": [u8, ...]}, ...]}

Images are row-major (row 0 first), width * height samples in 0..255.
Unknown keys are rejected.

Output:

    {"tool": "numpy", "version": "<numpy>", "scipy_version": "<scipy>",
     "results": [{"name": ..., "en": ..., "ce": ..., "mi": ..., "psnr": ...,
                  "rmse": ..., "ssim": ..., "sd": ..., "ag": ..., "ei": ...,
                  "sf": ..., "qabf": ..., "qcb": ..., "qcv": ...}, ...]}

A value that is not finite (PSNR of identical images, a 0/0 in VIFB's code)
is written as the string "inf", "-inf" or "nan", since JSON has no such
numbers.
"""

from __future__ import annotations

import json
import math
import sys

CASE_KEYS = ("name", "width", "height", "vis", "tir", "fused")
METRICS = ("en", "ce", "mi", "psnr", "rmse", "ssim", "sd", "ag", "ei", "sf",
           "qabf", "qcb", "qcv")


class InputError(ValueError):
    """Bad input: reported on stderr, exit status 2."""


def _int(case: dict, key: str, where: str) -> int:
    value = case[key]
    if isinstance(value, bool) or not isinstance(value, int):
        raise InputError(f"{where}: '{key}' must be an integer, got {json.dumps(value)}")
    return value


def parse_input(text: str) -> list[dict]:
    if not text.strip():
        raise InputError("stdin is empty; expected a JSON object (see the docstring)")
    try:
        doc = json.loads(text)
    except json.JSONDecodeError as err:
        raise InputError(f"stdin is not valid JSON: {err}") from None
    if not isinstance(doc, dict):
        raise InputError("stdin must hold a JSON object")
    unknown = sorted(set(doc) - {"cases"})
    if unknown:
        raise InputError(f"unknown key(s): {', '.join(unknown)} (allowed: cases)")
    cases = doc.get("cases")
    if not isinstance(cases, list) or not cases:
        raise InputError("'cases' must be a non-empty list")
    out = []
    for i, case in enumerate(cases):
        where = f"cases[{i}]"
        if not isinstance(case, dict):
            raise InputError(f"{where} must be an object")
        missing = [k for k in CASE_KEYS if k not in case]
        if missing:
            raise InputError(f"{where}: missing key(s): {', '.join(missing)}")
        unknown = sorted(set(case) - set(CASE_KEYS))
        if unknown:
            raise InputError(f"{where}: unknown key(s): {', '.join(unknown)}")
        if not isinstance(case["name"], str):
            raise InputError(f"{where}: 'name' must be a string")
        w = _int(case, "width", where)
        h = _int(case, "height", where)
        if w < 11 or h < 11:
            raise InputError(f"{where}: {w}x{h} is smaller than SSIM's 11x11 window")
        for key in ("vis", "tir", "fused"):
            data = case[key]
            if not isinstance(data, list) or len(data) != w * h:
                raise InputError(f"{where}: '{key}' must be a list of {w * h} samples")
            if not all(isinstance(v, int) and not isinstance(v, bool) and 0 <= v <= 255
                       for v in data):
                raise InputError(f"{where}: '{key}' must hold integers in 0..255")
        out.append({"name": case["name"], "width": w, "height": h,
                    "vis": case["vis"], "tir": case["tir"], "fused": case["fused"]})
    return out


# ---------------------------------------------------------------------------
# MATLAB built-ins
# ---------------------------------------------------------------------------

def mround(np, x):
    """MATLAB round(): half away from zero (x - trunc(x) is exact)."""
    t = np.trunc(x)
    frac = x - t
    return t + np.where(np.abs(frac) >= 0.5, np.sign(x), 0.0)


def filter2_same(signal, h, x):
    """filter2(h, x, 'same'): correlation, zero padding, centred (odd h)."""
    return signal.correlate2d(x, h, mode="same", boundary="fill", fillvalue=0)


def filter2_valid(signal, h, x):
    return signal.correlate2d(x, h, mode="valid")


def conv2_same(signal, x, h):
    return signal.convolve2d(x, h, mode="same", boundary="fill", fillvalue=0)


def imfilter_replicate(np, signal, x, h):
    """imfilter(x, h, 'replicate'): correlation with edge replication (3x3 h)."""
    return signal.correlate2d(np.pad(x, 1, mode="edge"), h, mode="valid")


def freqspace_meshgrid(np, rows, cols):
    """[u, v] = freqspace([rows, cols], 'meshgrid')."""
    f1 = (np.arange(cols) - math.floor(cols / 2)) * (2.0 / cols)
    f2 = (np.arange(rows) - math.floor(rows / 2)) * (2.0 / rows)
    return np.meshgrid(f1, f2)


def blkproc(np, x, size, fun):
    """blkproc(x, [size size], [0 0], fun): zero-padded partial blocks."""
    rows, cols = x.shape
    nb_r = -(-rows // size)
    nb_c = -(-cols // size)
    padded = np.zeros((nb_r * size, nb_c * size), dtype=x.dtype)
    padded[:rows, :cols] = x
    out = np.zeros((nb_r, nb_c), dtype=np.result_type(x.dtype, np.float64))
    for i in range(nb_r):
        for j in range(nb_c):
            out[i, j] = fun(padded[i * size:(i + 1) * size, j * size:(j + 1) * size])
    return out


def normalize1(np, data):
    """Z. Liu's normalize1: min-max to 0..255, rounded (0/0 if constant != 0)."""
    da = data.max()
    xiao = data.min()
    if da == 0 and xiao == 0:
        return data.copy()
    with np.errstate(divide="ignore", invalid="ignore"):
        newdata = (data - xiao) / (da - xiao)
    return mround(np, newdata * 255)


# ---------------------------------------------------------------------------
# VIFB metrics (single-band paths)
# ---------------------------------------------------------------------------

def entropy(np, f):
    counts = np.bincount(np.floor(f).astype(np.int64).ravel(), minlength=256)
    p = counts / f.size
    p = p[p != 0]
    return float(-np.sum(p * np.log2(p)))


def cross_entropy_one(np, src, f):
    n = src.size
    p1 = np.bincount(src.astype(np.int64).ravel(), minlength=256) / n
    p2 = np.bincount(f.astype(np.int64).ravel(), minlength=256) / n
    keep = (p1 != 0) & (p2 != 0)
    return float(np.sum(p1[keep] * np.log2(p1[keep] / p2[keep])))


def cross_entropy(np, a, b, f):
    return (cross_entropy_one(np, a, f) + cross_entropy_one(np, b, f)) / 2.0


def _mi_levels(np, a):
    if a.max() != a.min():
        a = (a - a.min()) / (a.max() - a.min())
    else:
        a = np.zeros_like(a)
    return mround(np, a * 255).astype(np.int64)  # int16(a*255); +1 is MATLAB indexing


def _plogp_sum(np, h):
    p = h / h.sum()
    p = p[h != 0]
    return float(np.sum(-p * np.log(p)))


def mutinf(np, a, b):
    ia = _mi_levels(np, a).ravel()
    ib = _mi_levels(np, b).ravel()
    hab = np.zeros((256, 256))
    np.add.at(hab, (ia, ib), 1.0)
    ha = np.bincount(ia, minlength=256).astype(float)
    hb = np.bincount(ib, minlength=256).astype(float)
    return _plogp_sum(np, ha) + _plogp_sum(np, hb) - _plogp_sum(np, hab)


def mutual_information(np, a, b, f):
    return mutinf(np, a, f) + mutinf(np, b, f)


def vifb_m(np, a, b):
    m, n = a.shape
    return math.sqrt(float(np.sum((a - b) ** 2))) / (m * n)


def rmse(np, a, b, f):
    return (vifb_m(np, a, f) + vifb_m(np, b, f)) / 2.0


def psnr(np, a, b, f):
    mes = (vifb_m(np, a, f) + vifb_m(np, b, f)) / 2.0
    with np.errstate(divide="ignore"):
        return float(20 * np.log10(255.0 / np.sqrt(mes)))


def fspecial_gaussian(np, size, sigma):
    half = (size - 1) / 2
    x, y = np.meshgrid(np.arange(-half, half + 1), np.arange(-half, half + 1))
    h = np.exp(-(x * x + y * y) / (2 * sigma * sigma))
    h[h < np.finfo(float).eps * h.max()] = 0
    return h / h.sum()


def ssim_one(np, signal, a, f):
    w = fspecial_gaussian(np, 11, 1.5)
    w = w / w.sum()
    c1 = (0.01 * 255) ** 2
    c2 = (0.03 * 255) ** 2
    ua = filter2_valid(signal, w, a)
    ub = filter2_valid(signal, w, f)
    ua_sq = ua * ua
    ub_sq = ub * ub
    ua_ub = ua * ub
    siga_sq = filter2_valid(signal, w, a * a) - ua_sq
    sigb_sq = filter2_valid(signal, w, f * f) - ub_sq
    sigab = filter2_valid(signal, w, a * f) - ua_ub
    ssim_map = ((2 * ua_ub + c1) * (2 * sigab + c2)) / (
        (ua_sq + ub_sq + c1) * (siga_sq + sigb_sq + c2))
    return float(ssim_map.mean())


def ssim(np, signal, a, b, f):
    return ssim_one(np, signal, a, f) + ssim_one(np, signal, b, f)


def std_dev(np, f):
    r, c = f.shape
    mean = np.mean(np.mean(f, axis=0))
    return math.sqrt(float(np.sum((f - mean) ** 2)) / (r * c))


def matlab_gradient(np, z):
    """[dzdx, dzdy] = gradient(z, 1, 1): central inside, one-sided at edges."""
    dzdx = np.zeros_like(z)
    dzdy = np.zeros_like(z)
    r, c = z.shape
    if c > 1:
        dzdx[:, 0] = z[:, 1] - z[:, 0]
        dzdx[:, -1] = z[:, -1] - z[:, -2]
        if c > 2:
            dzdx[:, 1:-1] = (z[:, 2:] - z[:, :-2]) / 2
    if r > 1:
        dzdy[0, :] = z[1, :] - z[0, :]
        dzdy[-1, :] = z[-1, :] - z[-2, :]
        if r > 2:
            dzdy[1:-1, :] = (z[2:, :] - z[:-2, :]) / 2
    return dzdx, dzdy


def avg_gradient(np, f):
    r, c = f.shape
    dzdx, dzdy = matlab_gradient(np, f)
    s = np.sqrt((dzdx ** 2 + dzdy ** 2) / 2)
    return float(np.sum(s)) / ((r - 1) * (c - 1))


def edge_intensity(np, signal, f):
    w = np.array([[1.0, 2.0, 1.0], [0.0, 0.0, 0.0], [-1.0, -2.0, -1.0]])
    gx = imfilter_replicate(np, signal, f, w)
    gy = imfilter_replicate(np, signal, f, w.T)
    return float(np.mean(np.sqrt(gx * gx + gy * gy)))


def spatial_frequency(np, f):
    m, n = f.shape
    rf = float(np.sum((f[:, 1:] - f[:, :-1]) ** 2)) / (m * n)
    cf = float(np.sum((f[1:, :] - f[:-1, :]) ** 2)) / (m * n)
    return math.sqrt(rf + cf)


def _qabf_edges(np, signal, p):
    h1 = np.array([[1.0, 2.0, 1.0], [0.0, 0.0, 0.0], [-1.0, -2.0, -1.0]])
    h3 = np.array([[-1.0, 0.0, 1.0], [-2.0, 0.0, 2.0], [-1.0, 0.0, 1.0]])
    sx = conv2_same(signal, p, h3)
    sy = conv2_same(signal, p, h1)
    g = np.sqrt(sx ** 2 + sy ** 2)
    with np.errstate(divide="ignore", invalid="ignore"):
        a = np.where(sx == 0, math.pi / 2, np.arctan(sy / sx))
    return g, a


def _qabf_pair(np, gA, aA, gF, aF):
    Tg, kg, Dg = 0.9994, -15.0, 0.5
    Ta, ka, Da = 0.9879, -22.0, 0.8
    with np.errstate(divide="ignore", invalid="ignore"):
        GAF = np.where(gA > gF, gF / gA, np.where(gA == gF, gF, gA / gF))
    AAF = 1 - np.abs(aA - aF) / (math.pi / 2)
    QgAF = Tg / (1 + np.exp(kg * (GAF - Dg)))
    QaAF = Ta / (1 + np.exp(ka * (AAF - Da)))
    return QgAF * QaAF


def qabf(np, signal, a, b, f):
    # pA = 255*im2double(double(strA)): im2double of a double is the identity.
    gA, aA = _qabf_edges(np, signal, 255 * a)
    gB, aB = _qabf_edges(np, signal, 255 * b)
    gF, aF = _qabf_edges(np, signal, 255 * f)
    QAF = _qabf_pair(np, gA, aA, gF, aF)
    QBF = _qabf_pair(np, gB, aB, gF, aF)
    deno = np.sum(gA + gB)
    nume = np.sum(QAF * gA + QBF * gB)
    with np.errstate(divide="ignore", invalid="ignore"):
        return float(nume / deno)


def _csf_filter(np, x, H):
    return np.fft.ifft2(np.fft.ifftshift(np.fft.fftshift(np.fft.fft2(x)) * H))


def qcb(np, signal, im1, im2, fused):
    # im2double of a double image is the identity.
    im1 = normalize1(np, im1)
    im2 = normalize1(np, im2)
    fused = normalize1(np, fused)
    f0, f1, a = 15.3870, 1.3456, 0.7622
    k, h, p, q, Z = 1.0, 1.0, 3.0, 2.0, 0.0001
    hang, lie = im1.shape
    HH = hang / 30
    LL = lie / 30
    u, v = freqspace_meshgrid(np, hang, lie)
    u = LL * u
    v = HH * v
    r = np.sqrt(u ** 2 + v ** 2)
    Sd = np.exp(-(r / f0) ** 2) - a * np.exp(-(r / f1) ** 2)
    fused1 = _csf_filter(np, im1, Sd)
    fused2 = _csf_filter(np, im2, Sd)
    ffused = _csf_filter(np, fused, Sd)

    x, y = np.meshgrid(np.arange(-15.0, 16.0), np.arange(-15.0, 16.0))

    def gaussian2d(sigma):
        return np.exp(-(x * x + y * y) / (2 * sigma * sigma)) / (2 * math.pi * sigma * sigma)

    G1 = gaussian2d(2.0)
    G2 = gaussian2d(4.0)

    def contrast(im):
        buff = filter2_same(signal, G1, im)
        buff1 = filter2_same(signal, G2, im)
        with np.errstate(divide="ignore", invalid="ignore"):
            return buff / buff1 - 1

    def cp(im):
        C = np.abs(contrast(im))
        return (k * C ** p) / (h * C ** q + Z)

    C1P = cp(fused1)
    C2P = cp(fused2)
    CfP = cp(ffused)
    with np.errstate(divide="ignore", invalid="ignore"):
        mask = (C1P < CfP).astype(float)
        Q1F = (C1P / CfP) * mask + (CfP / C1P) * (1 - mask)
        mask = (C2P < CfP).astype(float)
        Q2F = (C2P / CfP) * mask + (CfP / C2P) * (1 - mask)
        ramda1 = (C1P * C1P) / (C1P * C1P + C2P * C2P)
        ramda2 = (C2P * C2P) / (C1P * C1P + C2P * C2P)
    Q = ramda1 * Q1F + ramda2 * Q2F
    return float(np.mean(Q))


def qcv(np, signal, im1, im2, fused):
    window = 16
    alpha = 5
    im1 = normalize1(np, im1)
    im2 = normalize1(np, im2)
    fused = normalize1(np, fused)
    flt1 = np.array([[-1.0, 0.0, 1.0], [-2.0, 0.0, 2.0], [-1.0, 0.0, 1.0]])
    flt2 = np.array([[-1.0, -2.0, -1.0], [0.0, 0.0, 0.0], [1.0, 2.0, 1.0]])

    def grad(im):
        gx = filter2_same(signal, flt1, im)
        gy = filter2_same(signal, flt2, im)
        return np.sqrt(gx * gx + gy * gy)
    # (VIFB also computes atan orientations here; they do not enter Q.)

    im1G = grad(im1)
    im2G = grad(im2)
    ramda1 = blkproc(np, im1G, window, lambda blk: np.sum(blk ** alpha))
    ramda2 = blkproc(np, im2G, window, lambda blk: np.sum(blk ** alpha))

    f1 = im1 - fused
    f2 = im2 - fused
    hang, lie = im1.shape
    u, v = freqspace_meshgrid(np, hang, lie)
    u = lie / 8 * u
    v = hang / 8 * v
    r = np.sqrt(u ** 2 + v ** 2)
    theta_m = 2.6 * (0.0192 + 0.144 * r) * np.exp(-(0.144 * r) ** 1.1)
    # (Daly's and Ahumada's filters are computed in VIFB but unused.)
    Df1 = _csf_filter(np, f1, theta_m)
    Df2 = _csf_filter(np, f2, theta_m)
    D1 = blkproc(np, Df1, window, lambda blk: np.mean(blk ** 2))
    D2 = blkproc(np, Df2, window, lambda blk: np.mean(blk ** 2))
    with np.errstate(divide="ignore", invalid="ignore"):
        Q = np.sum(ramda1 * D1 + ramda2 * D2) / np.sum(ramda1 + ramda2)
    return float(np.real(Q))


def all_metrics(np, signal, a, b, f) -> dict:
    return {
        "en": entropy(np, f),
        "ce": cross_entropy(np, a, b, f),
        "mi": mutual_information(np, a, b, f),
        "psnr": psnr(np, a, b, f),
        "rmse": rmse(np, a, b, f),
        "ssim": ssim(np, signal, a, b, f),
        "sd": std_dev(np, f),
        "ag": avg_gradient(np, f),
        "ei": edge_intensity(np, signal, f),
        "sf": spatial_frequency(np, f),
        "qabf": qabf(np, signal, a, b, f),
        "qcb": qcb(np, signal, a, b, f),
        "qcv": qcv(np, signal, a, b, f),
    }


def _json_number(x: float):
    if math.isfinite(x):
        return x
    return "nan" if math.isnan(x) else ("inf" if x > 0 else "-inf")


def main() -> int:
    try:
        cases = parse_input(sys.stdin.read())
    except InputError as err:
        print(f"fusion_metrics.py: bad input: {err}", file=sys.stderr)
        return 2

    import numpy as np
    import scipy
    from scipy import signal

    results = []
    for case in cases:
        shape = (case["height"], case["width"])
        imgs = [np.asarray(case[k], dtype=np.float64).reshape(shape)
                for k in ("vis", "tir", "fused")]
        values = all_metrics(np, signal, *imgs)
        row = {"name": case["name"]}
        row.update({k: _json_number(values[k]) for k in METRICS})
        results.append(row)

    out = {"tool": "numpy", "version": np.__version__,
           "scipy_version": scipy.__version__, "results": results}
    json.dump(out, sys.stdout, allow_nan=False)
    sys.stdout.write("\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
