"""Blender (Cycles, CPU) reference renderer for vistir's ray tracer.

Exact command (Blender 3.4.1, Debian package):

    blender -b --factory-startup -noaudio --python reference/blender_render.py -- --job JOB.json

Optionally add `--python-exit-code 3` before `--python`: this script already
exits non-zero on every error it can see (2 = bad job, 1 = internal error), the
flag only also covers a Python error raised before the script runs.

It renders one job file (see reference/BLENDER.md for every field) and writes

    <output>            little-endian float32, row-major, top row first,
                        width*height values, linear radiance-like value per
                        pixel (pixel = RADIOMETRIC_K * radiance in W m^-2 sr^-1)
    <output stem>.json  metadata: Blender version, device, samples, threads,
                        filter, per-render wall times, scene build time,
                        radiometric scale k, camera conversion, import check

Both files are written to temporary names first and renamed at the end, so a
failed run leaves no partial output.

What is rendered: Cycles on the CPU, no denoising, no adaptive sampling, world
black with strength 0, one Sun lamp, direct light only (max_bounces 0 unless
the job asks for more), diffuse surfaces are Cycles' Diffuse BSDF with
roughness 0 (exactly Lambertian), flat shading, box pixel filter 1 px wide.
Pixels are read back through an OpenEXR file (float32, uncompressed) that is
saved from the render result and loaded again: EXR is written without any view
transform, so the values are Cycles' linear film values.

This file does not need numpy (Debian's Blender runs the system Python, which
has no numpy); it uses only the standard library and bpy. bpy is imported in
main() so the pure-Python helpers can be imported and tested without Blender.
"""

import array
import json
import math
import os
import shutil
import sys
import tempfile
import time

# Measured by reference/blender_selfcheck.py (check 2) on Blender 3.4.1: a
# Lambertian plate of albedo rho facing a Sun lamp of strength E (W/m^2)
# renders as pixel = RADIOMETRIC_K * rho * E / pi. Cycles' Sun strength is the
# irradiance on a surface facing the Sun, and its film value is radiance.
RADIOMETRIC_K = 1.0

DEFAULT_MATERIAL = {"diffuse": 0.8, "specular": 0.0, "roughness": 0.5}

# name -> (required, default). Unknown fields are rejected.
JOB_FIELDS = {
    "obj": (True, None),
    "materials": (False, {}),
    "width": (True, None),
    "height": (True, None),
    "fx": (True, None),
    "fy": (True, None),
    "cx": (True, None),
    "cy": (True, None),
    "target_from_cam": (True, None),
    "sun_dir": (True, None),
    "sun_irradiance_w_m2": (False, 1361.0),
    "sun_angle_deg": (False, 0.0),
    "samples": (False, 16),
    "seed": (False, 0),
    "threads": (False, 2),
    "pixel_filter": (False, "box"),
    "filter_width_px": (False, None),
    "max_bounces": (False, 0),
    "output": (True, None),
    "repeat": (False, 1),
    "persistent_data": (False, False),
}

# Cycles' pixel filters; the width is the filter's full support in pixels.
PIXEL_FILTERS = {
    "box": ("BOX", 1.0),
    "gaussian": ("GAUSSIAN", 1.5),
    "blackman_harris": ("BLACKMAN_HARRIS", 1.5),
}


class JobError(Exception):
    """A problem with the job file; the message names the field."""

    def __init__(self, field, message):
        super().__init__(f"job field '{field}': {message}")
        self.field = field


# ---------------------------------------------------------------- validation


def _is_number(v):
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


def _number(job, field, lo=None, hi=None, lo_open=False):
    v = job[field]
    if not _is_number(v):
        raise JobError(field, f"must be a finite number, got {v!r}")
    v = float(v)
    if lo is not None and (v < lo or (lo_open and v == lo)):
        raise JobError(field, f"must be {'>' if lo_open else '>='} {lo}, got {v}")
    if hi is not None and v > hi:
        raise JobError(field, f"must be <= {hi}, got {v}")
    return v


def _integer(job, field, lo):
    v = job[field]
    if isinstance(v, bool) or not isinstance(v, int):
        raise JobError(field, f"must be an integer, got {v!r}")
    if v < lo:
        raise JobError(field, f"must be >= {lo}, got {v}")
    return v


def _vec3(v, field):
    if not isinstance(v, list) or len(v) != 3 or not all(_is_number(x) for x in v):
        raise JobError(field, f"must be a list of 3 finite numbers, got {v!r}")
    return [float(x) for x in v]


def validate_job(job):
    """Check every field, fill defaults, return a new dict. Raises JobError."""
    if not isinstance(job, dict):
        raise JobError("<root>", "the job must be a JSON object")
    for k in job:
        if k not in JOB_FIELDS:
            raise JobError(k, f"unknown field (known: {', '.join(sorted(JOB_FIELDS))})")
    out = {}
    for k, (required, default) in JOB_FIELDS.items():
        if k not in job:
            if required:
                raise JobError(k, "missing (required)")
            job = dict(job)
            job[k] = default
    # obj
    obj = job["obj"]
    if not isinstance(obj, str) or not obj:
        raise JobError("obj", f"must be a path string, got {obj!r}")
    if not os.path.isabs(obj):
        raise JobError("obj", f"must be an absolute path, got {obj!r}")
    if not os.path.isfile(obj):
        raise JobError("obj", f"file not found: {obj}")
    if not os.access(obj, os.R_OK):
        raise JobError("obj", f"file not readable: {obj}")
    out["obj"] = obj
    # materials
    mats = job["materials"]
    if mats is None:
        mats = {}
    if not isinstance(mats, dict):
        raise JobError("materials", "must be an object {name: {diffuse, specular, roughness}}")
    out["materials"] = {}
    for name, m in mats.items():
        f = f"materials.{name}"
        if not isinstance(m, dict):
            raise JobError(f, "must be an object {diffuse, specular, roughness}")
        full = dict(DEFAULT_MATERIAL)
        for key, val in m.items():
            if key not in DEFAULT_MATERIAL:
                raise JobError(f"{f}.{key}", "unknown field (known: diffuse, specular, roughness)")
            if not _is_number(val) or not (0.0 <= val <= 1.0):
                raise JobError(f"{f}.{key}", f"must be a number in [0, 1], got {val!r}")
            full[key] = float(val)
        out["materials"][name] = full
    # image and intrinsics
    out["width"] = _integer(job, "width", 1)
    out["height"] = _integer(job, "height", 1)
    if out["width"] > 65536 or out["height"] > 65536:
        raise JobError("width" if out["width"] > 65536 else "height", "must be <= 65536")
    out["fx"] = _number(job, "fx", 0.0, lo_open=True)
    out["fy"] = _number(job, "fy", 0.0, lo_open=True)
    out["cx"] = _number(job, "cx")
    out["cy"] = _number(job, "cy")
    ratio = out["fx"] / out["fy"]
    if not (1.0 / 200.0 <= ratio <= 200.0):
        raise JobError("fy", f"fx/fy = {ratio} is outside Blender's pixel aspect range [1/200, 200]")
    # extrinsics
    t = job["target_from_cam"]
    if not isinstance(t, dict):
        raise JobError("target_from_cam", "must be an object {rotation, translation}")
    for k in t:
        if k not in ("rotation", "translation"):
            raise JobError(f"target_from_cam.{k}", "unknown field (known: rotation, translation)")
    if "rotation" not in t:
        raise JobError("target_from_cam.rotation", "missing (required)")
    if "translation" not in t:
        raise JobError("target_from_cam.translation", "missing (required)")
    R = t["rotation"]
    if not isinstance(R, list) or len(R) != 3:
        raise JobError("target_from_cam.rotation", "must be a 3x3 list of rows")
    R = [_vec3(row, "target_from_cam.rotation") for row in R]
    for i in range(3):
        for j in range(3):
            d = sum(R[k][i] * R[k][j] for k in range(3)) - (1.0 if i == j else 0.0)
            if abs(d) > 1e-6:
                raise JobError("target_from_cam.rotation",
                               f"not orthonormal: (R^T R - I)[{i}][{j}] = {d:.3g} (tolerance 1e-6)")
    if _det3(R) < 0:
        raise JobError("target_from_cam.rotation", "determinant is -1 (a reflection, not a rotation)")
    out["rotation"] = R
    out["translation"] = _vec3(t["translation"], "target_from_cam.translation")
    # sun
    s = _vec3(job["sun_dir"], "sun_dir")
    n = math.sqrt(sum(x * x for x in s))
    if abs(n - 1.0) > 1e-6:
        raise JobError("sun_dir", f"must be a unit vector, |sun_dir| = {n!r}")
    out["sun_dir"] = [x / n for x in s]
    out["sun_irradiance_w_m2"] = _number(job, "sun_irradiance_w_m2", 0.0)
    out["sun_angle_deg"] = _number(job, "sun_angle_deg", 0.0, 179.0)
    # sampling
    out["samples"] = _integer(job, "samples", 1)
    out["seed"] = _integer(job, "seed", 0)
    if out["seed"] > 2**31 - 1:
        raise JobError("seed", "must be <= 2147483647 (Cycles' seed is a 32-bit int)")
    out["threads"] = _integer(job, "threads", 1)
    if out["threads"] > 1024:
        raise JobError("threads", "must be <= 1024")
    pf = job["pixel_filter"]
    if pf not in PIXEL_FILTERS:
        raise JobError("pixel_filter", f"must be one of {sorted(PIXEL_FILTERS)}, got {pf!r}")
    out["pixel_filter"] = pf
    fw = job["filter_width_px"]
    if fw is None:
        fw = PIXEL_FILTERS[pf][1]
    else:
        fw = _number(job, "filter_width_px", 0.01, 10.0)
    out["filter_width_px"] = float(fw)
    out["max_bounces"] = _integer(job, "max_bounces", 0)
    if out["max_bounces"] > 1024:
        raise JobError("max_bounces", "must be <= 1024")
    out["repeat"] = _integer(job, "repeat", 1)
    pd = job["persistent_data"]
    if not isinstance(pd, bool):
        raise JobError("persistent_data", f"must be true or false, got {pd!r}")
    out["persistent_data"] = pd
    # output
    o = job["output"]
    if not isinstance(o, str) or not o or not os.path.isabs(o):
        raise JobError("output", f"must be an absolute path, got {o!r}")
    if o.endswith(".json"):
        raise JobError("output", "must not end in .json (the metadata goes to <stem>.json)")
    d = os.path.dirname(o)
    if not os.path.isdir(d):
        raise JobError("output", f"directory does not exist: {d}")
    if not os.access(d, os.W_OK):
        raise JobError("output", f"directory not writable: {d}")
    out["output"] = o
    out["output_json"] = os.path.splitext(o)[0] + ".json"
    return out


def _det3(R):
    return (R[0][0] * (R[1][1] * R[2][2] - R[1][2] * R[2][1])
            - R[0][1] * (R[1][0] * R[2][2] - R[1][2] * R[2][0])
            + R[0][2] * (R[1][0] * R[2][1] - R[1][1] * R[2][0]))


# ---------------------------------------------------------------- camera


SENSOR_WIDTH_MM = 36.0


def opencv_to_blender_camera(width, height, fx, fy, cx, cy):
    """Blender camera data values that reproduce an OpenCV pinhole exactly.

    Derived from Cycles' blender_camera_viewplane() (intern/cycles/blender/
    camera.cpp, 3.4): with sensor_fit HORIZONTAL the view plane spans
    sensor_width/lens (tangent units) over the image width, so
    fx = lens/sensor_width * width; the vertical scale is fx * aspx/aspy, so
    fy/fx = pixel_aspect_x/pixel_aspect_y. shift_x/shift_y move the view
    plane by shift * (width of the view plane), both measured in the fitted
    (horizontal) dimension. Cycles' raster has pixel i spanning [i, i+1], so
    pixel i's centre is at i + 0.5 and the image centre at w/2, which is
    OpenCV's (w-1)/2. Blender's raster y grows upwards, OpenCV's v downwards.
    """
    if fy >= fx:
        aspx, aspy = fy / fx, 1.0
    else:
        aspx, aspy = 1.0, fx / fy
    lens = fx * SENSOR_WIDTH_MM / width
    shift_x = ((width - 1) / 2.0 - cx) / width
    shift_y = (cy - (height - 1) / 2.0) * aspy / (aspx * width)
    return {
        "sensor_fit": "HORIZONTAL",
        "sensor_width_mm": SENSOR_WIDTH_MM,
        "lens_mm": lens,
        "shift_x": shift_x,
        "shift_y": shift_y,
        "pixel_aspect_x": aspx,
        "pixel_aspect_y": aspy,
    }


def blender_camera_matrix(R_cv, t):
    """4x4 world matrix (rows) of a Blender camera for OpenCV target_from_cam.

    Blender's camera looks down its -Z with +Y up; OpenCV's down +Z with +Y
    down, so R_blender = R_cv * diag(1, -1, -1)."""
    return [
        [R_cv[0][0], -R_cv[0][1], -R_cv[0][2], t[0]],
        [R_cv[1][0], -R_cv[1][1], -R_cv[1][2], t[1]],
        [R_cv[2][0], -R_cv[2][1], -R_cv[2][2], t[2]],
        [0.0, 0.0, 0.0, 1.0],
    ]


def sun_matrix(sun_dir):
    """Rotation (rows) whose +Z column is sun_dir: a Blender Sun lamp emits
    along its local -Z, i.e. light travels along -sun_dir."""
    z = sun_dir
    a = [1.0, 0.0, 0.0] if abs(z[0]) < 0.9 else [0.0, 1.0, 0.0]
    x = _cross(a, z)
    nx = math.sqrt(sum(c * c for c in x))
    x = [c / nx for c in x]
    y = _cross(z, x)
    return [[x[0], y[0], z[0]], [x[1], y[1], z[1]], [x[2], y[2], z[2]]]


def _cross(a, b):
    return [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]


# ---------------------------------------------------------------- OBJ


def scan_obj(path):
    """Vertex coordinates (as written) and face/triangle counts of an OBJ."""
    verts = []
    n_faces = 0
    n_tris = 0
    usemtl = []
    with open(path, "r", encoding="utf-8", errors="replace") as f:
        for line in f:
            if line.startswith("v "):
                p = line.split()
                verts.append((float(p[1]), float(p[2]), float(p[3])))
            elif line.startswith("f "):
                k = len(line.split()) - 1
                n_faces += 1
                n_tris += max(k - 2, 0)
            elif line.startswith("usemtl"):
                p = line.split(None, 1)
                if len(p) == 2 and p[1].strip() not in usemtl:
                    usemtl.append(p[1].strip())
    return verts, n_faces, n_tris, usemtl


# ---------------------------------------------------------------- Blender


def build_scene(bpy, job, log):
    from mathutils import Matrix

    t0 = time.perf_counter()
    bpy.ops.wm.read_factory_settings(use_empty=True)
    scene = bpy.context.scene

    # --- import, mesh frame preserved (identity axis conversion)
    t_imp = time.perf_counter()
    res = bpy.ops.wm.obj_import(filepath=job["obj"], forward_axis="Y", up_axis="Z",
                                global_scale=1.0, clamp_size=0.0, validate_meshes=False)
    import_s = time.perf_counter() - t_imp
    if "FINISHED" not in res:
        raise RuntimeError(f"OBJ import failed: {res}")
    meshes = [o for o in scene.objects if o.type == "MESH"]
    if not meshes:
        raise JobError("obj", f"no mesh faces imported from {job['obj']}")

    # --- import check: the imported coordinates must be the file's
    file_verts, n_faces, n_tris_file, usemtl = scan_obj(job["obj"])
    bl_verts = []
    n_tris = 0
    for o in meshes:
        mw = o.matrix_world
        if any(abs(mw[i][j] - (1.0 if i == j else 0.0)) > 0 for i in range(4) for j in range(4)):
            raise RuntimeError(f"imported object {o.name!r} has a non-identity transform")
        me = o.data
        co = array.array("f", bytes(4 * 3 * len(me.vertices)))
        me.vertices.foreach_get("co", co)
        bl_verts.extend(zip(co[0::3], co[1::3], co[2::3]))
        me.calc_loop_triangles()
        n_tris += len(me.loop_triangles)
        # flat shading, no custom normals (the OBJ has none)
        me.polygons.foreach_set("use_smooth", [False] * len(me.polygons))
        o.cycles.shadow_terminator_geometry_offset = 0.0
        o.cycles.shadow_terminator_offset = 0.0
    import_check = {"obj_vertices": len(file_verts), "blender_vertices": len(bl_verts),
                    "obj_faces": n_faces, "obj_triangles": n_tris_file,
                    "blender_triangles": n_tris, "objects": len(meshes)}
    if len(file_verts) == len(bl_verts):
        a = sorted(tuple(float(_f32(c)) for c in v) for v in file_verts)
        b = sorted(bl_verts)
        import_check["max_abs_coord_diff"] = max(
            (abs(x - y) for p, q in zip(a, b) for x, y in zip(p, q)), default=0.0)
        scale = max((abs(c) for v in a for c in v), default=1.0)
        # Blender parses straight to float32; allow 1 ulp of double rounding
        if import_check["max_abs_coord_diff"] > 1.2e-7 * max(scale, 1e-30):
            raise RuntimeError(f"OBJ import changed coordinates: {import_check}")
    else:
        log(f"warning: OBJ has {len(file_verts)} vertices, Blender imported {len(bl_verts)} "
            "(unused vertices dropped?); coordinate check skipped")
        import_check["max_abs_coord_diff"] = None

    # --- materials: rebuild every node tree from the job
    used = {}
    default_mat = None
    job_mats = job["materials"]
    for o in meshes:
        me = o.data
        if len(me.materials) == 0:
            if default_mat is None:
                default_mat = bpy.data.materials.new("__vistir_default__")
                _set_material(default_mat, DEFAULT_MATERIAL)
                used["__vistir_default__"] = dict(DEFAULT_MATERIAL, source="default (no usemtl)")
            me.materials.append(default_mat)
        for i, m in enumerate(me.materials):
            if m is None:
                if default_mat is None:
                    default_mat = bpy.data.materials.new("__vistir_default__")
                    _set_material(default_mat, DEFAULT_MATERIAL)
                    used["__vistir_default__"] = dict(DEFAULT_MATERIAL, source="default (no usemtl)")
                me.materials[i] = default_mat
    for m in bpy.data.materials:
        if m.name == "__vistir_default__":
            continue
        if m.name in job_mats:
            spec, src = job_mats[m.name], "job"
        else:
            spec, src = DEFAULT_MATERIAL, "default (name not in job)"
        _set_material(m, spec)
        used[m.name] = dict(spec, source=src)
    unknown = [k for k in job_mats if k not in used]
    if unknown:
        log(f"warning: job materials not used by the OBJ: {unknown}")
    missing = [k for k, v in used.items() if v["source"].startswith("default (name")]
    if missing:
        log(f"warning: OBJ materials not in the job, rendered as diffuse 0.8: {missing}")

    # --- world: black, strength 0, not sampled as a light
    world = bpy.data.worlds.new("black")
    world.use_nodes = True
    bg = world.node_tree.nodes["Background"]
    bg.inputs["Color"].default_value = (0.0, 0.0, 0.0, 1.0)
    bg.inputs["Strength"].default_value = 0.0
    world.cycles.sampling_method = "NONE"
    scene.world = world

    # --- sun
    ld = bpy.data.lights.new("sun", "SUN")
    ld.energy = job["sun_irradiance_w_m2"]
    ld.angle = math.radians(job["sun_angle_deg"])
    ld.color = (1.0, 1.0, 1.0)
    ld.diffuse_factor = 1.0
    ld.specular_factor = 1.0
    ld.volume_factor = 1.0
    ld.cycles.cast_shadow = True
    ld.cycles.use_multiple_importance_sampling = True
    ld.cycles.max_bounces = 1024
    sun = bpy.data.objects.new("sun", ld)
    scene.collection.objects.link(sun)
    Rs = sun_matrix(job["sun_dir"])
    sun.matrix_world = Matrix([Rs[0] + [0.0], Rs[1] + [0.0], Rs[2] + [0.0], [0.0, 0.0, 0.0, 1.0]])

    # --- camera
    cam_params = opencv_to_blender_camera(job["width"], job["height"], job["fx"], job["fy"],
                                          job["cx"], job["cy"])
    cd = bpy.data.cameras.new("cam")
    cd.type = "PERSP"
    cd.lens_unit = "MILLIMETERS"
    cd.sensor_fit = cam_params["sensor_fit"]
    cd.sensor_width = cam_params["sensor_width_mm"]
    cd.lens = cam_params["lens_mm"]
    cd.shift_x = cam_params["shift_x"]
    cd.shift_y = cam_params["shift_y"]
    cd.dof.use_dof = False
    # clip range from the scene's extent seen from the camera
    tx, ty, tz = job["translation"]
    far = max(math.sqrt((x - tx) ** 2 + (y - ty) ** 2 + (z - tz) ** 2) for x, y, z in bl_verts)
    cd.clip_start = 1e-4
    cd.clip_end = max(2.0 * far + 1.0, 1.0)
    cam_params["clip_start_m"] = cd.clip_start
    cam_params["clip_end_m"] = cd.clip_end
    cam = bpy.data.objects.new("cam", cd)
    scene.collection.objects.link(cam)
    cam.matrix_world = Matrix(blender_camera_matrix(job["rotation"], job["translation"]))
    scene.camera = cam
    for k, v in (("shift_x", cd.shift_x), ("shift_y", cd.shift_y), ("lens_mm", cd.lens)):
        if abs(v - cam_params[k]) > 1e-6 * max(1.0, abs(cam_params[k])):
            raise RuntimeError(f"Blender clamped camera {k}: wanted {cam_params[k]}, got {v}")

    # --- render settings
    r = scene.render
    r.engine = "CYCLES"
    r.resolution_x = job["width"]
    r.resolution_y = job["height"]
    r.resolution_percentage = 100
    r.pixel_aspect_x = cam_params["pixel_aspect_x"]
    r.pixel_aspect_y = cam_params["pixel_aspect_y"]
    r.use_border = False
    r.use_crop_to_border = False
    r.use_motion_blur = False
    r.use_compositing = False
    r.use_sequencer = False
    # Off by default: every repeat syncs the scene and builds the BVH again, as Blender does
    # by default. On, repeats after the first keep the BVH (the mesh does not move), as vistir
    # keeps its own between frames: the like-for-like timing of frames of one scene.
    r.use_persistent_data = job["persistent_data"]
    r.film_transparent = False
    r.dither_intensity = 0.0
    r.threads_mode = "FIXED"
    r.threads = job["threads"]
    scene.use_nodes = False

    c = scene.cycles
    c.device = "CPU"
    c.feature_set = "SUPPORTED"
    c.shading_system = False
    c.samples = job["samples"]
    c.use_adaptive_sampling = False
    c.time_limit = 0.0
    c.use_denoising = False
    c.seed = job["seed"]
    c.use_animated_seed = False
    c.pixel_filter_type = PIXEL_FILTERS[job["pixel_filter"]][0]
    c.filter_width = job["filter_width_px"]
    nb = job["max_bounces"]
    c.max_bounces = nb
    c.diffuse_bounces = nb
    c.glossy_bounces = nb
    c.transmission_bounces = nb
    c.volume_bounces = 0
    c.transparent_max_bounces = 8
    c.min_light_bounces = 0
    c.min_transparent_bounces = 0
    c.caustics_reflective = False
    c.caustics_refractive = False
    c.blur_glossy = 0.0
    c.sample_clamp_direct = 0.0
    c.sample_clamp_indirect = 0.0
    c.light_sampling_threshold = 0.0
    c.film_exposure = 1.0
    c.use_fast_gi = False
    c.use_camera_cull = False
    c.use_distance_cull = False
    c.use_auto_tile = True
    c.tile_size = 2048

    # colour management: linear, no view transform (EXR ignores it anyway)
    scene.display_settings.display_device = "sRGB"
    vs = scene.view_settings
    vs.view_transform = "Standard"
    vs.look = "None"
    vs.exposure = 0.0
    vs.gamma = 1.0
    vs.use_curve_mapping = False
    scene.sequencer_colorspace_settings.name = "Linear"

    im = r.image_settings
    im.file_format = "OPEN_EXR"
    im.color_mode = "RGB"
    im.color_depth = "32"
    im.exr_codec = "NONE"

    build_s = time.perf_counter() - t0
    return scene, {"scene_build_s": build_s, "obj_import_s": import_s,
                   "import_check": import_check, "camera": cam_params,
                   "materials_used": used}


def _f32(x):
    return array.array("f", [x])[0]


def _set_material(m, spec):
    m.use_nodes = True
    nt = m.node_tree
    nt.nodes.clear()
    out = nt.nodes.new("ShaderNodeOutputMaterial")
    out.target = "ALL"
    d = nt.nodes.new("ShaderNodeBsdfDiffuse")
    rho = spec["diffuse"]
    d.inputs["Color"].default_value = (rho, rho, rho, 1.0)
    d.inputs["Roughness"].default_value = 0.0  # 0 = Lambertian (Oren-Nayar off)
    shader = d.outputs["BSDF"]
    if spec["specular"] > 0.0:
        g = nt.nodes.new("ShaderNodeBsdfGlossy")
        g.distribution = "GGX"
        s = spec["specular"]
        g.inputs["Color"].default_value = (s, s, s, 1.0)
        # vistir's `roughness` is the GGX alpha; Blender's roughness r has alpha = r^2
        g.inputs["Roughness"].default_value = math.sqrt(spec["roughness"])
        add = nt.nodes.new("ShaderNodeAddShader")
        nt.links.new(d.outputs["BSDF"], add.inputs[0])
        nt.links.new(g.outputs["BSDF"], add.inputs[1])
        shader = add.outputs["Shader"]
    nt.links.new(shader, out.inputs["Surface"])
    m.cycles.displacement_method = "BUMP"


def read_exr_grey(bpy, path, width, height):
    """Load the saved EXR and return (grey values top row first, channels_equal)."""
    img = bpy.data.images.load(path, check_existing=False)
    try:
        if (img.size[0], img.size[1]) != (width, height):
            raise RuntimeError(f"EXR size {tuple(img.size)} != job {(width, height)}")
        if not img.is_float:
            raise RuntimeError("EXR was not loaded as a float image")
        n = width * height
        ch = img.channels
        buf = array.array("f", bytes(4 * ch * n))
        img.pixels.foreach_get(buf)
    finally:
        bpy.data.images.remove(img)
    R = buf[0::ch]
    G = buf[1::ch]
    B = buf[2::ch]
    equal = (R == G) and (R == B)
    if equal:
        grey = R
    else:
        grey = array.array("f", ((r + g + b) / 3.0 for r, g, b in zip(R, G, B)))
    # Blender images are bottom row first; the contract is top row first.
    out = array.array("f")
    for row in range(height - 1, -1, -1):
        out.extend(grey[row * width:(row + 1) * width])
    if sys.byteorder != "little":
        out.byteswap()
    return out, equal


def render(job, log):
    import bpy

    load_at_start = os.getloadavg()[0] if hasattr(os, "getloadavg") else None
    scene, meta = build_scene(bpy, job, log)
    times = []
    for i in range(job["repeat"]):
        t0 = time.perf_counter()
        bpy.ops.render.render(write_still=False)
        times.append(time.perf_counter() - t0)
        log(f"render {i + 1}/{job['repeat']}: {times[-1]:.3f} s")
    tmpdir = tempfile.mkdtemp(prefix="vistir_blender_")
    try:
        exr = os.path.join(tmpdir, "render.exr")
        t0 = time.perf_counter()
        bpy.data.images["Render Result"].save_render(exr, scene=scene)
        grey, equal = read_exr_grey(bpy, exr, job["width"], job["height"])
        readback_s = time.perf_counter() - t0
    finally:
        shutil.rmtree(tmpdir, ignore_errors=True)
    if not equal:
        log("warning: R, G, B differ; the output is their mean")

    meta_out = {
        "blender_version": bpy.app.version_string,
        "blender_build_hash": bpy.app.build_hash.decode() if isinstance(bpy.app.build_hash, bytes)
        else str(bpy.app.build_hash),
        "engine": "CYCLES",
        "cycles_device": scene.cycles.device,
        "samples": scene.cycles.samples,
        "adaptive_sampling": scene.cycles.use_adaptive_sampling,
        "denoising": scene.cycles.use_denoising,
        "sampling_pattern": scene.cycles.sampling_pattern,
        "seed": scene.cycles.seed,
        "threads": scene.render.threads,
        "pixel_filter": job["pixel_filter"],
        "cycles_filter_type": scene.cycles.pixel_filter_type,
        "filter_width_px": scene.cycles.filter_width,
        "max_bounces": scene.cycles.max_bounces,
        "sun_irradiance_w_m2": job["sun_irradiance_w_m2"],
        "sun_angle_deg": job["sun_angle_deg"],
        "width": job["width"],
        "height": job["height"],
        "repeat": job["repeat"],
        "persistent_data": scene.render.use_persistent_data,
        "render_wall_s": times,
        "scene_build_s": meta["scene_build_s"],
        "obj_import_s": meta["obj_import_s"],
        "readback_s": readback_s,
        "radiometric_k": RADIOMETRIC_K,
        "radiometric_note": "pixel = k * radiance [W m^-2 sr^-1]; a Lambertian surface of albedo rho "
                            "lit at incidence theta renders as k * rho * E * cos(theta) / pi",
        "rgb_channels_equal": equal,
        "color_management": {"display_device": scene.display_settings.display_device,
                             "view_transform": scene.view_settings.view_transform,
                             "look": scene.view_settings.look,
                             "exposure": scene.view_settings.exposure,
                             "gamma": scene.view_settings.gamma,
                             "film_exposure": scene.cycles.film_exposure},
        "host": {"cpu_count": os.cpu_count(), "loadavg_1min_at_start": load_at_start},
        "camera": meta["camera"],
        "import_check": meta["import_check"],
        "materials_used": meta["materials_used"],
        "output": job["output"],
        "readback": "render result saved as OpenEXR float32 (no view transform), loaded with "
                    "bpy.data.images.load, R channel, rows flipped to top-first",
    }
    return grey, meta_out


def main(argv):
    def log(msg):
        print(f"blender_render.py: {msg}", file=sys.stderr, flush=True)

    args = argv[argv.index("--") + 1:] if "--" in argv else []
    if len(args) != 2 or args[0] != "--job":
        log("usage: blender -b --factory-startup -noaudio --python reference/blender_render.py "
            "-- --job JOB.json")
        return 2
    job_path = args[1]
    try:
        with open(job_path, "r", encoding="utf-8") as f:
            raw = json.load(f)
    except OSError as e:
        log(f"error: cannot read job file {job_path}: {e}")
        return 2
    except json.JSONDecodeError as e:
        log(f"error: job file {job_path} is not valid JSON: {e}")
        return 2
    tmp_out = tmp_json = None
    try:
        job = validate_job(raw)
        grey, meta = render(job, log)
        meta["job"] = os.path.abspath(job_path)
        tag = f".tmp{os.getpid()}"
        tmp_out = job["output"] + tag
        tmp_json = job["output_json"] + tag
        with open(tmp_out, "wb") as f:
            grey.tofile(f)
        with open(tmp_json, "w", encoding="utf-8") as f:
            json.dump(meta, f, indent=1)
            f.write("\n")
        os.replace(tmp_out, job["output"])
        tmp_out = None
        os.replace(tmp_json, job["output_json"])
        tmp_json = None
        log(f"wrote {job['output']} and {job['output_json']}")
        return 0
    except JobError as e:
        log(f"error: {job_path}: {e}")
        return 2
    except Exception as e:  # noqa: BLE001 - report anything and exit non-zero
        import traceback
        traceback.print_exc()
        log(f"error: {type(e).__name__}: {e}")
        return 1
    finally:
        for p in (tmp_out, tmp_json):
            if p and os.path.exists(p):
                os.remove(p)


if __name__ == "__main__":
    sys.exit(main(sys.argv))
