"""Self-check of reference/blender_render.py: conventions, radiometry, shadows, timing.

    .venv/bin/python reference/blender_selfcheck.py            # all checks, ~1 min on 2 cores
    .venv/bin/python reference/blender_selfcheck.py --skip-timing
    .venv/bin/python reference/blender_selfcheck.py --cloudsat /tmp/cloudsat/cloudsat.obj

Runs with the project venv (numpy, scipy; cv2 if present). It writes small OBJ
scenes and job files into a temporary folder, runs Blender on them exactly as
the Rust side will:

    blender -b --factory-startup -noaudio --python reference/blender_render.py -- --job JOB.json

and measures what comes back. Every measured number is printed. Exit 0 when
every check passes, 1 otherwise. The last line is 'N passed, N failed'.

Blender is $VISTIR_BLENDER, else `blender` on PATH, else /usr/bin/blender.
"""

import argparse
import json
import math
import os
import shutil
import subprocess
import sys
import tempfile
import time

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
RENDER_SCRIPT = os.path.join(HERE, "blender_render.py")

RESULTS = []  # (name, ok, detail)


def blender_exe():
    b = os.environ.get("VISTIR_BLENDER") or shutil.which("blender") or "/usr/bin/blender"
    return b


def check(name, ok, detail):
    RESULTS.append((name, bool(ok), detail))
    print(f"{'PASS' if ok else 'FAIL'} {name}: {detail}", flush=True)


# ---------------------------------------------------------------- scene writing


class Obj:
    """Minimal OBJ writer: one `o` per part, optional `usemtl`, 0-based faces."""

    def __init__(self):
        self.lines = ["# written by blender_selfcheck.py"]
        self.nv = 0
        self.ntri = 0

    def add(self, name, verts, faces, mtl=None):
        self.lines.append(f"o {name}")
        for v in np.asarray(verts, dtype=float):
            self.lines.append("v %.9g %.9g %.9g" % tuple(v))
        if mtl is not None:
            self.lines.append(f"usemtl {mtl}")
        for f in faces:
            self.lines.append("f " + " ".join(str(self.nv + 1 + i) for i in f))
            self.ntri += len(f) - 2
        self.nv += len(verts)

    def write(self, path):
        with open(path, "w") as f:
            f.write("\n".join(self.lines) + "\n")
        return path


def quad(center, ex, ey):
    """Square/rectangle centre +- ex +- ey, counter-clockwise seen from ex x ey."""
    c, ex, ey = (np.asarray(a, float) for a in (center, ex, ey))
    v = [c - ex - ey, c + ex - ey, c + ex + ey, c - ex + ey]
    return v, [(0, 1, 2), (0, 2, 3)]


def box(lo, hi):
    (x0, y0, z0), (x1, y1, z1) = lo, hi
    v = [(x0, y0, z0), (x1, y0, z0), (x1, y1, z0), (x0, y1, z0),
         (x0, y0, z1), (x1, y0, z1), (x1, y1, z1), (x0, y1, z1)]
    f = [(0, 2, 1), (0, 3, 2), (4, 5, 6), (4, 6, 7), (0, 1, 5), (0, 5, 4),
         (1, 2, 6), (1, 6, 5), (2, 3, 7), (2, 7, 6), (3, 0, 4), (3, 4, 7)]
    return v, f


def grid(fn, nu, nv, closed_u=False):
    """Triangulated parametric surface fn(u, v) on [0,1]^2 with nu x nv cells."""
    us = np.linspace(0, 1, nu + 1)
    vs = np.linspace(0, 1, nv + 1)
    verts = [fn(u, v) for v in vs for u in us]
    faces = []
    w = nu + 1
    for j in range(nv):
        for i in range(nu):
            a, b, c, d = j * w + i, j * w + i + 1, (j + 1) * w + i + 1, (j + 1) * w + i
            faces += [(a, b, c), (a, c, d)]
    return verts, faces


def look_at(eye, target, up=(0.0, 0.0, 1.0)):
    """OpenCV target_from_cam rotation: camera z towards target, y down."""
    eye, target, up = (np.asarray(a, float) for a in (eye, target, up))
    z = target - eye
    z /= np.linalg.norm(z)
    x = np.cross(z, up)
    if np.linalg.norm(x) < 1e-9:
        x = np.cross(z, [0.0, 1.0, 0.0])
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    return np.stack([x, y, z], axis=1)


def project(R, t, K, P):
    """OpenCV projection of mesh-frame points P (N,3) for target_from_cam (R, t)."""
    Pc = (np.asarray(P, float) - t) @ R  # = R^T (P - t)
    fx, fy, cx, cy = K
    return np.stack([fx * Pc[:, 0] / Pc[:, 2] + cx, fy * Pc[:, 1] / Pc[:, 2] + cy], axis=1), Pc[:, 2]


# ---------------------------------------------------------------- running Blender


class Runner:
    def __init__(self, workdir):
        self.dir = workdir
        self.exe = blender_exe()
        self.n = 0

    def job(self, name, obj, width, height, K, R, t, sun_dir, **extra):
        fx, fy, cx, cy = K
        job = {"obj": obj, "width": width, "height": height,
               "fx": fx, "fy": fy, "cx": cx, "cy": cy,
               "target_from_cam": {"rotation": np.asarray(R, float).tolist(),
                                   "translation": np.asarray(t, float).tolist()},
               "sun_dir": (np.asarray(sun_dir, float) / np.linalg.norm(sun_dir)).tolist(),
               "output": os.path.join(self.dir, f"{name}.f32")}
        job.update(extra)
        return job

    def run(self, name, job, expect_ok=True):
        path = os.path.join(self.dir, f"{name}.job.json")
        with open(path, "w") as f:
            json.dump(job, f, indent=1)
        cmd = [self.exe, "-b", "--factory-startup", "-noaudio",
               "--python", RENDER_SCRIPT, "--", "--job", path]
        t0 = time.perf_counter()
        p = subprocess.run(cmd, capture_output=True, text=True)
        wall = time.perf_counter() - t0
        if not expect_ok:
            return p
        if p.returncode != 0:
            raise RuntimeError(f"blender failed on {name} (rc {p.returncode}):\n{p.stderr[-3000:]}")
        out = job["output"]
        meta = json.load(open(os.path.splitext(out)[0] + ".json"))
        img = np.fromfile(out, dtype="<f4").reshape(job["height"], job["width"])
        meta["_process_wall_s"] = wall
        ic = meta["import_check"]
        # blender_render.py itself fails if a coordinate moved by more than 1 float32 ulp
        if ic["obj_vertices"] != ic["blender_vertices"] or ic["max_abs_coord_diff"] is None:
            raise RuntimeError(f"{name}: import check failed: {ic}")
        return img, meta


# ---------------------------------------------------------------- check 0: camera math


def check_camera_math():
    """The pure-Python conversion in blender_render.py against an independent
    formulation: Blender's view plane for the chosen parameters must put every
    OpenCV pixel centre on the same ray."""
    sys.path.insert(0, HERE)
    sys.dont_write_bytecode = True  # no __pycache__ in the tree
    import blender_render as br  # noqa: E402  (no bpy needed)

    worst = 0.0
    for (w, h, fx, fy, cx, cy) in [(640, 480, 700, 760, 300.3, 261.8),
                                   (480, 640, 900, 820, 250.7, 300.1),
                                   (1024, 1024, 2309.4, 2309.4, 511.5, 511.5),
                                   (33, 17, 10.0, 31.0, -3.0, 20.0)]:
        p = br.opencv_to_blender_camera(w, h, fx, fy, cx, cy)
        # Cycles' blender_camera_viewplane (HORIZONTAL fit) re-implemented
        xr, yr = w * p["pixel_aspect_x"], h * p["pixel_aspect_y"]
        aspect = xr / yr
        left, right, bottom, top = -aspect, aspect, -1.0, 1.0
        dx, dy = 2.0 * aspect * p["shift_x"], 2.0 * aspect * p["shift_y"]
        left, right, bottom, top = left + dx, right + dx, bottom + dy, top + dy
        tan_half = 0.5 * p["sensor_width_mm"] / p["lens_mm"] / aspect  # fov = 2 atan(...)
        for u, v in [(0, 0), (w - 1, h - 1), (cx, cy), (w / 3, h / 5)]:
            rx, ry = u + 0.5, (h - 1 - v) + 0.5            # Cycles raster, y up
            sx = left + (right - left) * rx / w
            sy = bottom + (top - bottom) * ry / h
            X, Y = sx * tan_half, -sy * tan_half              # OpenCV: y down, z = 1
            worst = max(worst, abs(fx * X + cx - u), abs(fy * Y + cy - v))
    check("0 camera conversion (math)", worst < 1e-9,
          f"max |reprojection - pixel| = {worst:.2e} px over 4 cameras (Cycles view-plane formula)")


# ---------------------------------------------------------------- check 1: projection


def check_projection(rn, samples):
    from scipy import ndimage
    from scipy.spatial.transform import Rotation

    try:
        import cv2
    except ImportError:
        cv2 = None
    cams = [("landscape fy>fx", 640, 480, (700.0, 760.0, 300.3, 261.8), 1),
            ("portrait fx>fy", 480, 640, (900.0, 820.0, 250.7, 300.1), 2),
            ("square centred", 512, 512, (600.0, 600.0, 255.5, 255.5), 3)]
    overall = 0.0
    for label, w, h, K, seed in cams:
        fx, fy, cx, cy = K
        rng = np.random.default_rng(seed)
        R = Rotation.random(random_state=seed).as_matrix()
        t = rng.normal(size=3) * 5.0
        obj = Obj()
        targets = []  # expected pixel of each plate centre
        # pixel grid incl. near the corners; depth varies per plate
        us = np.linspace(24, w - 25, 4)
        vs = np.linspace(24, h - 25, 4)
        k = 0
        for i, u in enumerate(us):
            for j, v in enumerate(vs):
                Z = 4.0 + 3.0 * ((i * 4 + j) % 5) + rng.uniform(0, 1)
                c_cam = np.array([(u - cx) * Z / fx, (v - cy) * Z / fy, Z])
                half = 5.0 * Z / fx  # ~10 px wide square, parallel to the image plane
                vq, fq = quad(c_cam, [half, 0, 0], [0, -half, 0])  # normal -z_cam: faces camera
                vq = [R @ p + t for p in vq]
                obj.add(f"plate{k}", vq, fq, mtl="white")
                targets.append(R @ c_cam + t)
                k += 1
        objp = obj.write(os.path.join(rn.dir, f"proj{seed}.obj"))
        sun = -R[:, 2]  # towards the camera side: every plate lit head-on
        job = rn.job(f"proj{seed}", objp, w, h, K, R, t, sun, samples=samples,
                     materials={"white": {"diffuse": 1.0}}, sun_irradiance_w_m2=math.pi)
        img, meta = rn.run(f"proj{seed}", job)
        expected, _ = project(R, t, K, np.array(targets))
        if cv2 is not None:  # the projection itself against OpenCV
            rvec, _ = cv2.Rodrigues(R.T)
            Kmat = np.array([[fx, 0, cx], [0, fy, cy], [0, 0, 1.0]])
            cvp, _ = cv2.projectPoints(np.array(targets), rvec, -R.T @ t, Kmat, None)
            assert np.abs(cvp.reshape(-1, 2) - expected).max() < 1e-6
        lab, n = ndimage.label(img > 0)
        if n != len(targets):
            check(f"1 projection [{label}]", False, f"found {n} blobs, expected {len(targets)}")
            continue
        cents = np.array(ndimage.center_of_mass(img, lab, range(1, n + 1)))[:, ::-1]  # (u, v)
        peaks = np.array(ndimage.maximum(img, lab, range(1, n + 1)))
        d = cents[:, None, :] - expected[None, :, :]
        match = np.argmin(np.linalg.norm(d, axis=2), axis=0)
        err = cents[match] - expected
        e = np.abs(err).max()
        overall = max(overall, e)
        peak_ok = np.allclose(peaks, 1.0, rtol=1e-5)  # rho=1, E=pi -> radiance 1
        check(f"1 projection [{label}]",
              e < 0.1 and len(set(match.tolist())) == n and peak_ok,
              f"{w}x{h} fx={fx} fy={fy} cx={cx} cy={cy}: {n} plates, "
              f"max |du|={np.abs(err[:, 0]).max():.4f} px, max |dv|={np.abs(err[:, 1]).max():.4f} px, "
              f"mean du={err[:, 0].mean():+.4f} dv={err[:, 1].mean():+.4f}, "
              f"plate radiance {peaks.min():.6f}..{peaks.max():.6f} (expect 1)"
              + (", projection == cv2.projectPoints" if cv2 is not None else ""))
    return overall


# ---------------------------------------------------------------- check 2: radiometry


def check_radiometry(rn, samples):
    E = 1361.0
    obj = Obj()
    plates = []  # (name, centre, theta_deg, rho, winding)
    # a plate without usemtl first (usemtl persists across `o` in OBJ)
    layout = [("nomtl", None, 0.0, 0.8), ("rho50_t0", "rho50", 0.0, 0.5),
              ("rho50_t30", "rho50", 30.0, 0.5), ("rho50_t60", "rho50", 60.0, 0.5),
              ("rho50_t75", "rho50", 75.0, 0.5), ("rho25_t0", "rho25", 0.0, 0.25),
              ("unknown_mtl", "notinjob", 0.0, 0.8), ("rho50_back", "rho50", 0.0, 0.5),
              ("rho50_t120", "rho50", 120.0, 0.5), ("rho50_t45", "rho50", 45.0, 0.5)]
    for k, (name, mtl, th, rho) in enumerate(layout):
        c = np.array([(k % 5) * 1.6 - 3.2, (k // 5) * 1.6 - 0.8, 0.0])
        a = math.radians(th)
        ey = np.array([0.0, math.cos(a), math.sin(a)]) * 0.5  # tilt about x: normal (0,-sin,cos)
        ex = np.array([0.5, 0.0, 0.0])
        v, f = quad(c, ex, ey)
        if name == "rho50_back":
            f = [tuple(reversed(t)) for t in f]  # normal points away from Sun and camera
        obj.add(name, v, f, mtl=mtl)
        plates.append((name, c, th, rho))
    objp = obj.write(os.path.join(rn.dir, "radio.obj"))
    w, h = 640, 480
    K = (500.0, 500.0, (w - 1) / 2, (h - 1) / 2)
    t = np.array([0.0, 0.0, 12.0])
    R = look_at(t, [0, 0, 0], up=(0, 1, 0))
    job = rn.job("radio", objp, w, h, K, R, t, [0, 0, 1], samples=samples,
                 materials={"rho50": {"diffuse": 0.5}, "rho25": {"diffuse": 0.25, "specular": 0.0}},
                 sun_irradiance_w_m2=E)
    img, meta = rn.run("radio", job)
    k_json = meta["radiometric_k"]
    centres, _ = project(R, t, K, np.array([p[1] for p in plates]))
    vals = {}
    for (name, c, th, rho), (u, v) in zip(plates, centres):
        win = img[int(round(v)) - 3:int(round(v)) + 4, int(round(u)) - 3:int(round(u)) + 4]
        vals[name] = (float(np.median(win)), float(win.max() - win.min()), th, rho)
    base = vals["rho50_t0"][0]
    k_meas = base / (0.5 * E / math.pi)
    check("2 radiometric scale k", abs(k_meas - k_json) < 0.005 * k_json and vals["rho50_t0"][1] == 0,
          f"plate rho=0.5 facing Sun E={E} W/m^2: pixel={base:.6f}, rho*E/pi={0.5 * E / math.pi:.6f}, "
          f"k={k_meas:.7f} (blender_render.py reports k={k_json})")
    worst_cos = 0.0
    lines = []
    for name in ("rho50_t30", "rho50_t45", "rho50_t60", "rho50_t75"):
        val, spread, th, rho = vals[name]
        ratio = val / base
        c = math.cos(math.radians(th))
        rel = ratio / c - 1.0
        worst_cos = max(worst_cos, abs(rel))
        lines.append(f"{th:.0f} deg: {ratio:.6f} vs cos={c:.6f} ({rel * 100:+.4f} %)")
    check("2 tilted plate follows cos(theta)", worst_cos < 0.01, "; ".join(lines))
    r25 = vals["rho25_t0"][0] / base
    r_def = vals["nomtl"][0] / base
    r_unk = vals["unknown_mtl"][0] / base
    check("2 materials by usemtl name", abs(r25 - 0.5) < 1e-5 and abs(r_def - 1.6) < 1e-5
          and abs(r_unk - 1.6) < 1e-5,
          f"rho 0.25/0.5 = {r25:.6f} (expect 0.5); no usemtl = {r_def:.6f} and unknown name = "
          f"{r_unk:.6f} (expect 0.8/0.5 = 1.6)")
    rb = vals["rho50_back"][0] / base
    r120 = vals["rho50_t120"][0]
    r120 = r120 / base
    check("2 two-sided faces", abs(rb - 1.0) < 1e-6 and abs(r120 - 0.5) < 1e-5,
          f"reversed winding / normal winding = {rb:.6f} (expect 1: winding is ignored); "
          f"plate tilted 120 deg, seen and lit from its back side: {r120:.6f} of facing "
          f"(expect |cos 120| = 0.5: a face is shaded with the normal turned to the viewer)")
    return k_meas, worst_cos


def ggx_brdf(rho, f0, alpha, n, l, v, fresnel=True):
    """vistir's BRDF (src/render/vis.rs): rho/pi + F D G / (4 nl nv), GGX with alpha,
    separable Smith G, Schlick's F on v.h (or F = f0 without Fresnel)."""
    nl, nv = float(n @ l), float(n @ v)
    if nl <= 0 or nv <= 0:
        return 0.0
    h = (l + v) / np.linalg.norm(l + v)
    nh = max(float(n @ h), 0.0)
    a2 = alpha * alpha
    D = a2 / (math.pi * (nh * nh * (a2 - 1) + 1) ** 2)
    g1 = lambda c: 2 * c / (c + math.sqrt(a2 + (1 - a2) * c * c))  # noqa: E731
    F = f0 + (1 - f0) * (1 - float(v @ h)) ** 5 if fresnel else f0
    return rho / math.pi + F * D * g1(nl) * g1(nv) / (4 * nl * nv)


def check_specular(rn, samples):
    """The specular lobe against vistir's GGX formula, per pixel, on tilted plates.
    Sun and camera are ~31 deg apart, so v.h > 0.96 and Schlick's Fresnel differs
    from F0 by < 1e-7: Blender's Fresnel-free Glossy lobe must match."""
    E, rho, f0 = 1000.0, 0.2, 0.5
    alphas = (0.1, 0.3, 0.6)
    tilts = (-10.0, 0.0, 8.0, 16.0, 30.0)
    obj = Obj()
    plates = []
    for i, a in enumerate(alphas):
        for j, th in enumerate(tilts):
            c = np.array([(j - 2) * 1.6, (i - 1) * 1.6, 0.0])
            r = math.radians(th)
            ex = np.array([0.5, 0.0, 0.0])
            ey = np.array([0.0, math.cos(r), math.sin(r)]) * 0.5
            v, f = quad(c, ex, ey)
            obj.add(f"p{i}{j}", v, f, mtl=f"a{i}")
            n = np.cross(ex, ey)
            plates.append((c, ex / 0.5, ey / 0.5, n / np.linalg.norm(n), a))
    objp = obj.write(os.path.join(rn.dir, "spec.obj"))
    w, h = 640, 480
    K = (500.0, 500.0, (w - 1) / 2, (h - 1) / 2)
    t = np.array([0.0, -3.0, 12.0])
    R = look_at(t, [0, 0, 0], up=(0, 1, 0))
    sun = np.array([0.0, 0.3, 1.0]) / np.linalg.norm([0.0, 0.3, 1.0])
    mats = {f"a{i}": {"diffuse": rho, "specular": f0, "roughness": a} for i, a in enumerate(alphas)}
    job = rn.job("spec", objp, w, h, K, R, t, sun, samples=samples, materials=mats,
                 sun_irradiance_w_m2=E)
    img, _ = rn.run("spec", job)
    fx, fy, cx, cy = K
    worst = {a: 0.0 for a in alphas}
    worst_fresnel = 0.0
    peak = {a: 0.0 for a in alphas}
    npx = 0
    for c, ex, ey, n, a in plates:
        # pixel-centre rays that land well inside this plate
        uc, vc = project(R, t, K, np.array([c]))[0][0]
        for vv in range(int(vc) - 30, int(vc) + 31, 3):
            for uu in range(int(uc) - 30, int(uc) + 31, 3):
                d = R @ np.array([(uu - cx) / fx, (vv - cy) / fy, 1.0])
                s_ = float((c - t) @ n) / float(d @ n)
                P = t + s_ * d
                if abs((P - c) @ ex) > 0.42 or abs((P - c) @ ey) > 0.42:
                    continue
                vdir = (t - P) / np.linalg.norm(t - P)
                expect = E * float(n @ sun) * ggx_brdf(rho, f0, a, n, sun, vdir, fresnel=False)
                schlick = E * float(n @ sun) * ggx_brdf(rho, f0, a, n, sun, vdir)
                got = float(img[vv, uu])
                worst[a] = max(worst[a], abs(got / expect - 1))
                worst_fresnel = max(worst_fresnel, abs(schlick / expect - 1))
                peak[a] = max(peak[a], got / (E * float(n @ sun) * rho / math.pi))
                npx += 1
    check("2 specular lobe = GGX(alpha = roughness), separable Smith",
          max(worst.values()) < 0.005 and npx > 1000,
          f"{npx} px on 15 plates: max relative error "
          + ", ".join(f"alpha={a}: {worst[a] * 100:.3f} % (peak {peak[a]:.1f}x diffuse)" for a in alphas)
          + f"; Schlick's Fresnel would change the reference by <= {worst_fresnel:.1e} here")
    return worst


# ---------------------------------------------------------------- check 3: shadows


def shadow_scene(rn):
    obj = Obj()
    v, f = quad([0, 0, 0], [2.0, 0, 0], [0, 2.0, 0])
    obj.add("ground", v, f, mtl="ground")
    bv, bf = box((-0.3, -0.3, 0.8), (0.3, 0.3, 1.4))
    obj.add("box", bv, bf, mtl="box")
    return obj.write(os.path.join(rn.dir, "shadow.obj")), np.array(bv)


def shadow_masks(R, t, K, w, h, sun, box_lo, box_hi):
    """Per pixel: ground point, signed distance to the box's shadow (m, <0 inside),
    and whether the camera ray hits the box first."""
    from scipy.spatial import ConvexHull

    fx, fy, cx, cy = K
    u, v = np.meshgrid(np.arange(w, dtype=float), np.arange(h, dtype=float))
    d_cam = np.stack([(u - cx) / fx, (v - cy) / fy, np.ones_like(u)], axis=-1)
    d = d_cam @ R.T  # mesh frame
    s = -t[2] / d[..., 2]
    P = t + s[..., None] * d  # on z = 0
    # camera ray vs box (slab test)
    with np.errstate(divide="ignore", invalid="ignore"):
        t0 = (np.array(box_lo) - t) / d
        t1 = (np.array(box_hi) - t) / d
    tmin = np.nanmax(np.minimum(t0, t1), axis=-1)
    tmax = np.nanmin(np.maximum(t0, t1), axis=-1)
    hits_box = tmax >= np.maximum(tmin, 0)
    # face through which the camera ray enters the box: +-(axis + 1)
    axis = np.nanargmax(np.minimum(t0, t1), axis=-1)
    sign = -np.sign(np.take_along_axis(d, axis[..., None], -1)[..., 0])
    entry = np.where(hits_box, sign * (axis + 1), 0).astype(int)
    # shadow polygon: box corners pushed along -sun onto z = 0
    corners = np.array([[x, y, z] for x in (box_lo[0], box_hi[0]) for y in (box_lo[1], box_hi[1])
                        for z in (box_lo[2], box_hi[2])])
    proj = corners[:, :2] - (corners[:, 2:3] / sun[2]) * sun[:2]
    hull = ConvexHull(proj)
    eq = hull.equations  # a x + b y + c <= 0 inside, (a, b) unit
    sd = np.max(P[..., 0:1] * eq[:, 0] + P[..., 1:2] * eq[:, 1] + eq[:, 2], axis=-1)
    on_ground = (np.abs(P[..., 0]) < 1.95) & (np.abs(P[..., 1]) < 1.95) & (s > 0)
    return P, sd, hits_box, on_ground, entry


def check_shadows(rn, samples):
    objp, _ = shadow_scene(rn)
    w, h = 480, 360
    K = (420.0, 430.0, 236.2, 183.9)
    t = np.array([1.5, -2.5, 6.0])
    R = look_at(t, [-0.6, 0.0, 0.0])
    sun = np.array([math.sin(math.radians(30)), 0.15, math.cos(math.radians(30))])
    sun /= np.linalg.norm(sun)
    E, rho = 1000.0, 0.6
    mats = {"ground": {"diffuse": rho}, "box": {"diffuse": 0.3}}
    from scipy import ndimage

    P, sd, hits_box, on_ground, entry = shadow_masks(R, t, K, w, h, sun, (-0.3, -0.3, 0.8),
                                                     (0.3, 0.3, 1.4))
    foot = np.linalg.norm(P[1:, 1:] - P[:-1, 1:], axis=-1).max()  # ground metres per pixel
    margin = 2.0 * foot
    lit_expect = rho * E * sun[2] / math.pi
    # pixels whose footprint may straddle the box's silhouette are not tested
    usable = on_ground & ~ndimage.binary_dilation(hits_box, iterations=2)
    # hard shadows
    job = rn.job("shadow_hard", objp, w, h, K, R, t, sun.tolist(), samples=samples,
                 materials=mats, sun_irradiance_w_m2=E, sun_angle_deg=0.0)
    img, meta = rn.run("shadow_hard", job)
    inside = usable & (sd < -margin)
    outside = usable & (sd > margin)
    max_in = float(img[inside].max())
    lit = img[outside]
    lit_err = float(np.abs(lit / lit_expect - 1).max())
    # classification of every usable pixel by the sign of sd at its centre
    band = usable & (np.abs(sd) <= margin)
    check("3 hard shadow", inside.sum() > 500 and max_in <= 1e-6 * lit_expect and lit_err < 1e-5,
          f"{inside.sum()} px deep in the box's shadow: max={max_in:.3g} (lit {lit_expect:.4f}); "
          f"{outside.sum()} lit px within {lit_err * 100:.2g} % of rho*E*cos/pi; "
          f"{band.sum()} px within 2 px of the analytic shadow edge not tested")
    # the box's faces: lit ones follow cos, faces turned away from the Sun are 0
    # (-y faces the camera but not the Sun: no light leaks through from behind)
    face_lines = []
    face_ok = True
    for code, normal, label in ((3, (0, 0, 1), "+z"), (1, (1, 0, 0), "+x"), (-2, (0, -1, 0), "-y")):
        m = ndimage.binary_erosion(entry == code, iterations=2)
        expect = 0.3 * E * max(float(np.dot(normal, sun)), 0.0) / math.pi
        got = img[m]
        err = float(np.abs(got - expect).max()) if m.any() else float("nan")
        face_ok &= bool(m.sum() > 50) and err <= 1e-5 * lit_expect
        face_lines.append(f"{label} face {m.sum()} px: {np.median(got):.4f} (expect {expect:.4f})")
    check("3 box faces: cos(theta), unlit side exactly 0", face_ok, "; ".join(face_lines))
    # edge position: fraction lit along the edge band ~ sub-pixel area fraction
    edge_px = usable & (np.abs(sd) < 0.5 * foot)
    frac = img[edge_px] / lit_expect
    check("3 hard shadow edge position", abs(frac.mean() - 0.5) < 0.1,
          f"{edge_px.sum()} px whose centre is < 0.5 px from the analytic edge: mean lit "
          f"fraction {frac.mean():.3f} (expect ~0.5)")

    # soft shadows, sun disc of 3 deg
    ang = 3.0
    job = rn.job("shadow_soft", objp, w, h, K, R, t, sun.tolist(), samples=max(samples, 256),
                 materials=mats, sun_irradiance_w_m2=E, sun_angle_deg=ang)
    img2, _ = rn.run("shadow_soft", job)
    # penumbra half width on the ground: distance to the occluder along the sun ray
    # is at most (1.4 / cos) and the sun's half-angle spreads it.
    hz = 1.4 / sun[2]
    half_pen = hz * math.tan(math.radians(ang / 2)) / sun[2] + 2 * foot
    umbra = usable & (sd < -half_pen)
    fully_lit = usable & (sd > half_pen)
    pen = usable & (np.abs(sd) < 0.3 * foot)
    fr = img2[pen] / lit_expect
    # a lit point sees the whole disc: irradiance = E * mean of cos over the disc,
    # cos(theta) * (1 - r^2/4) to second order (r = disc radius in radians)
    rr = math.radians(ang / 2)
    disc_factor = 1.0 - rr * rr / 4.0
    fl = img2[fully_lit] / lit_expect
    # the mid-points of straight hull edges see half the disc
    check("3 soft shadow (sun_angle_deg=3)",
          umbra.sum() > 100 and img2[umbra].max() <= 1e-6 * lit_expect
          and abs(np.median(fr) - 0.5) < 0.1
          and abs(fl.mean() - disc_factor) < 1e-4 and np.abs(fl - disc_factor).max() < 1e-3,
          f"fully lit ({fully_lit.sum()} px) / hard-sun value: mean {fl.mean():.6f} (disc average "
          f"of cos predicts {disc_factor:.6f}), std {fl.std():.2g}; "
          f"umbra ({umbra.sum()} px) max={img2[umbra].max():.3g}; at the geometric edge "
          f"({pen.sum()} px) median lit fraction {np.median(fr):.3f} (expect ~0.5); "
          f"penumbra pixels (0 < value < lit): {int(((img2 > 0.01 * lit_expect) & (img2 < 0.99 * lit_expect) & usable).sum())} "
          f"vs hard {int(((img > 0.01 * lit_expect) & (img < 0.99 * lit_expect) & usable).sum())}")
    return max_in


# ---------------------------------------------------------------- check 4: determinism


def check_determinism(rn):
    objp, _ = shadow_scene(rn)
    w, h = 160, 120
    K = (140.0, 140.0, 79.5, 59.5)
    t = np.array([1.5, -2.5, 6.0])
    R = look_at(t, [-0.6, 0.0, 0.0])
    sun = [0.5, 0.1, 0.86]
    sun = (np.array(sun) / np.linalg.norm(sun)).tolist()
    base = dict(samples=8, sun_angle_deg=5.0, materials={"ground": {"diffuse": 0.6}})
    a, _ = rn.run("det_a", rn.job("det_a", objp, w, h, K, R, t, sun, seed=0, threads=2, **base))
    b, _ = rn.run("det_b", rn.job("det_b", objp, w, h, K, R, t, sun, seed=0, threads=2, **base))
    c, _ = rn.run("det_c", rn.job("det_c", objp, w, h, K, R, t, sun, seed=0, threads=1, **base))
    d, _ = rn.run("det_d", rn.job("det_d", objp, w, h, K, R, t, sun, seed=7, threads=2, **base))
    check("4 determinism", np.array_equal(a, b) and np.array_equal(a, c) and not np.array_equal(a, d),
          f"same seed twice: {'bit-identical' if np.array_equal(a, b) else 'DIFFERENT'}; "
          f"threads 1 vs 2: {'bit-identical' if np.array_equal(a, c) else 'DIFFERENT'}; "
          f"seed 7 vs 0: {int((a != d).sum())} px differ (noisy penumbra)")


# ---------------------------------------------------------------- check 5: errors


def check_errors(rn):
    objp, _ = shadow_scene(rn)
    good = rn.job("err", objp, 32, 24, (30.0, 30.0, 15.5, 11.5), look_at([0, 0, 5], [0, 0, 0], (0, 1, 0)),
                  [0, 0, 5], [0, 0, 1], samples=1)
    cases = [
        ("missing OBJ", dict(good, obj=os.path.join(rn.dir, "nope.obj")), "'obj'"),
        ("negative fx", dict(good, fx=-1.0), "'fx'"),
        ("unknown field", dict(good, fov=25), "'fov'"),
        ("missing field", {k: v for k, v in good.items() if k != "sun_dir"}, "'sun_dir'"),
        ("non-unit sun_dir", dict(good, sun_dir=[0, 0, 2]), "'sun_dir'"),
        ("bad rotation", dict(good, target_from_cam={"rotation": [[1, 0, 0], [0, 1, 0], [0, 0, 2]],
                                                      "translation": [0, 0, 5]}),
         "'target_from_cam.rotation'"),
        ("bad material", dict(good, materials={"ground": {"diffuse": 1.5}}), "'materials.ground.diffuse'"),
        ("bad filter", dict(good, pixel_filter="mitchell"), "'pixel_filter'"),
        ("samples 0", dict(good, samples=0), "'samples'"),
        ("persistent_data not a bool", dict(good, persistent_data=1), "'persistent_data'"),
    ]
    bad = []
    for label, job, needle in cases:
        out = job["output"]
        for p in (out, os.path.splitext(out)[0] + ".json"):
            if os.path.exists(p):
                os.remove(p)
        p = rn.run("err", job, expect_ok=False)
        leftovers = [f for f in os.listdir(rn.dir) if f.startswith("err.") and not f.endswith(".job.json")]
        if p.returncode == 0 or needle not in p.stderr or leftovers:
            bad.append(f"{label}: rc={p.returncode} leftovers={leftovers} stderr={p.stderr.strip()[-200:]!r}")
    msg = p.stderr.strip().splitlines()[-1] if p.stderr.strip() else ""
    check("5 clear errors", not bad,
          f"{len(cases) - len(bad)}/{len(cases)} bad jobs exit 2 naming the field, no output left; "
          f"e.g. {msg!r}" + ("; " + " | ".join(bad) if bad else ""))


# ---------------------------------------------------------------- check 6: timing


def satellite_obj(path):
    """A ~15k-triangle satellite-like mesh: bus, two wings, dish, boom."""
    obj = Obj()
    n = 20
    L = 1.0
    faces_bus = []
    verts_bus = []
    for axis in range(3):
        for sign in (-1.0, 1.0):
            def fn(a, b, axis=axis, sign=sign):
                p = [0.0, 0.0, 0.0]
                p[axis] = sign * L
                o1, o2 = [i for i in range(3) if i != axis]
                if sign < 0:
                    a = 1 - a
                p[o1] = (2 * a - 1) * L
                p[o2] = (2 * b - 1) * L * (1.5 if o2 == 2 else 1.0)
                if axis == 2:
                    p[2] *= 1.5
                return p
            v, f = grid(fn, n, n)
            faces_bus += [tuple(len(verts_bus) + i for i in t) for t in f]
            verts_bus += v
    obj.add("bus", verts_bus, faces_bus, mtl="mli")
    for side in (-1.0, 1.0):
        v, f = grid(lambda a, b, s=side: [s * (1.2 + 4.0 * a), 0.0, (2 * b - 1) * 0.8], 40, 30)
        obj.add(f"wing{int(side > 0)}", v, f, mtl="panel")
    v, f = grid(lambda a, b: [0.9 * a * math.cos(2 * math.pi * b), 0.9 * a * math.sin(2 * math.pi * b),
                              1.5 + 0.3 + 0.25 * a * a], 40, 64)
    obj.add("dish", v, f, mtl="dish")
    v, f = grid(lambda a, b: [0.05 * math.cos(2 * math.pi * b), 0.05 * math.sin(2 * math.pi * b),
                              -1.5 - 1.0 * a], 4, 64)
    obj.add("boom", v, f, mtl="mli")
    obj.write(path)
    return obj.ntri


def fov_intrinsics(size, fov_deg):
    f = (size / 2.0) / math.tan(math.radians(fov_deg) / 2.0)
    return (f, f, (size - 1) / 2.0, (size - 1) / 2.0)


def check_timing(rn, repeat):
    path = os.path.join(rn.dir, "sat.obj")
    ntri = satellite_obj(path)
    K = fov_intrinsics(1024, 25.0)
    eye = np.array([9.0, -10.0, 6.5])
    eye *= 15.0 / np.linalg.norm(eye)
    R = look_at(eye, [0, 0, 0])
    sun = np.array([0.4, -0.3, 0.87])
    mats = {"mli": {"diffuse": 0.6}, "panel": {"diffuse": 0.2}, "dish": {"diffuse": 0.8}}
    out = {}
    for spp in (1, 4):
        job = rn.job(f"sat_{spp}spp", path, 1024, 1024, K, R, eye, sun, samples=spp, threads=2,
                     materials=mats, repeat=repeat)
        img, meta = rn.run(f"sat_{spp}spp", job)
        ts = meta["render_wall_s"]
        out[spp] = ts
        check(f"6 timing 1024x1024 {spp} spp", img.max() > 0 and (img > 0).mean() > 0.05,
              f"{ntri} triangles, 2 threads: render wall {', '.join(f'{x:.3f}' for x in ts)} s "
              f"(min {min(ts):.3f}, median {float(np.median(ts)):.3f}); scene build "
              f"{meta['scene_build_s']:.3f} s (OBJ import {meta['obj_import_s']:.3f} s); readback "
              f"{meta['readback_s']:.3f} s; whole Blender process {meta['_process_wall_s']:.2f} s; "
              f"{(img > 0).mean() * 100:.1f} % px lit; load average at start "
              f"{meta['host']['loadavg_1min_at_start']}")
    return ntri, out


def check_cloudsat(rn, path, repeat):
    """Render a real target once from 15 m, 1024^2, 25 deg FOV, and time it.
    Materials come from the vistir sidecar <stem>.toml beside the OBJ when it
    exists: once diffuse only (the differential-test setting), once with its
    specular lobes."""
    verts = []
    with open(path) as f:
        for line in f:
            if line.startswith("v "):
                verts.append([float(x) for x in line.split()[1:4]])
    verts = np.array(verts)
    centre = 0.5 * (verts.min(0) + verts.max(0))
    mats = {}
    sidecar = os.path.splitext(path)[0] + ".toml"
    if os.path.exists(sidecar):
        import tomllib
        with open(sidecar, "rb") as f:
            side = tomllib.load(f)
        for m in side.get("material", []):
            vis = m.get("vis", {})
            mats[m["name"]] = {k: float(vis[k]) for k in ("diffuse", "specular", "roughness") if k in vis}
    diffuse_only = {k: {"diffuse": v.get("diffuse", 0.8)} for k, v in mats.items()}
    K = fov_intrinsics(1024, 25.0)
    dirn = np.array([0.6, -0.7, 0.4])
    eye = centre + 15.0 * dirn / np.linalg.norm(dirn)
    R = look_at(eye, centre)
    sun = np.array([0.4, -0.3, 0.87])
    runs = [(1, diffuse_only, "diffuse only"), (4, diffuse_only, "diffuse only"),
            (16, mats, "sidecar materials with specular")]
    for spp, m, label in runs:
        name = f"cloudsat_{spp}spp" + ("_spec" if m is mats and mats else "")
        job = rn.job(name, os.path.abspath(path), 1024, 1024, K, R, eye, sun,
                     samples=spp, threads=2, repeat=repeat, materials=m)
        img, meta = rn.run(name, job)
        ts = meta["render_wall_s"]
        ic = meta["import_check"]
        check(f"7 CloudSat 15 m, 25 deg, 1024x1024, {spp} spp, {label}", img.max() > 0,
              f"{ic['blender_triangles']} triangles in {ic['objects']} objects, bbox "
              f"{np.round(verts.max(0) - verts.min(0), 2).tolist()} m, {len(mats)} materials from "
              f"{os.path.basename(sidecar) if mats else 'defaults'}: render wall "
              f"{', '.join(f'{x:.3f}' for x in ts)} s; scene build {meta['scene_build_s']:.3f} s "
              f"(import {meta['obj_import_s']:.3f} s); {(img > 0).mean() * 100:.1f} % px non-zero; "
              f"load average at start {meta['host']['loadavg_1min_at_start']}")


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--skip-timing", action="store_true", help="skip the 1024x1024 timing renders")
    ap.add_argument("--repeat", type=int, default=3, help="renders per timing job (default 3)")
    ap.add_argument("--samples", type=int, default=256, help="samples for the convention checks")
    ap.add_argument("--cloudsat", help="also render this OBJ from 15 m at 1024^2, 25 deg FOV")
    ap.add_argument("--only", help="comma-separated check numbers to run, e.g. 1,2")
    ap.add_argument("--keep", help="keep the scenes, jobs and renders in this folder")
    args = ap.parse_args()

    exe = blender_exe()
    if not os.path.exists(exe) and shutil.which(exe) is None:
        print(f"blender_selfcheck: no Blender at {exe!r} (set VISTIR_BLENDER)", file=sys.stderr)
        return 1
    ver = subprocess.run([exe, "--version"], capture_output=True, text=True).stdout.splitlines()
    print(f"Blender: {exe} ({ver[0] if ver else '?'})", flush=True)
    if args.keep:
        os.makedirs(args.keep, exist_ok=True)
        work = os.path.abspath(args.keep)
    else:
        work = tempfile.mkdtemp(prefix="vistir_blender_selfcheck_")
    rn = Runner(work)
    try:
        steps = [(0, lambda: check_camera_math()),
                 (1, lambda: check_projection(rn, args.samples)),
                 (2, lambda: (check_radiometry(rn, args.samples), check_specular(rn, args.samples))),
                 (3, lambda: check_shadows(rn, args.samples)),
                 (4, lambda: check_determinism(rn)),
                 (5, lambda: check_errors(rn))]
        if not args.skip_timing:
            steps.append((6, lambda: check_timing(rn, args.repeat)))
        if args.cloudsat:
            steps.append((7, lambda: check_cloudsat(rn, args.cloudsat, args.repeat)))
        if args.only:
            keep = {int(x) for x in args.only.split(",")}
            steps = [s for s in steps if s[0] in keep]
        for num, step in steps:
            try:
                step()
            except Exception as e:  # noqa: BLE001
                import traceback
                traceback.print_exc()
                check(f"{num} (crashed)", False, f"{type(e).__name__}: {e}")
    finally:
        if not args.keep:
            shutil.rmtree(work, ignore_errors=True)
    npass = sum(ok for _, ok, _ in RESULTS)
    nfail = len(RESULTS) - npass
    print(f"{npass} passed, {nfail} failed")
    return 0 if nfail == 0 else 1


if __name__ == "__main__":
    sys.exit(main())
