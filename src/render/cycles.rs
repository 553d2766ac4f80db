//! The job file of the Blender reference renderer (`reference/blender_render.py`, see
//! `reference/BLENDER.md`) for a vistir view: the differential test and the render bench hand
//! Cycles exactly the camera, Sun and materials vistir renders.

use std::path::Path;

use nalgebra::Vector3;

use super::mesh::Material;
use super::trace::View;

/// What Cycles is asked to render besides the view.
#[derive(Clone, Copy, Debug)]
pub struct CyclesJob<'a> {
    /// The target as OBJ (written by [`super::write_obj`]).
    pub obj: &'a Path,
    /// Unit vector towards the Sun, target frame.
    pub sun_dir: Vector3<f64>,
    pub sun_irradiance_w_m2: f64,
    /// Angular radius of the Sun's disc, rad (0 for hard shadows).
    pub sun_angular_radius_rad: f64,
    pub samples: u32,
    /// Renders to time (the first included).
    pub repeat: u32,
    /// Whether Cycles keeps its BVH between the repeats (`use_persistent_data`; off is
    /// Blender's default, where every repeat syncs the scene and builds the BVH again).
    pub persistent_data: bool,
    /// Where the float32 image goes (its `.json` metadata beside it).
    pub output: &'a Path,
}

/// The job as JSON: OpenCV intrinsics and `target_from_cam` of `view`, each material's VIS
/// optics (the diffuse and GGX lobes), direct light, a one-pixel box filter, two threads.
pub fn cycles_job(view: &View, materials: &[Material], job: &CyclesJob) -> serde_json::Value {
    let k = view.intrinsics;
    let iso = view.target_from_cam.isometry();
    let r = iso.rotation.to_rotation_matrix().into_inner();
    let rows: Vec<[f64; 3]> = (0..3).map(|i| [r[(i, 0)], r[(i, 1)], r[(i, 2)]]).collect();
    let optics: serde_json::Map<String, serde_json::Value> = materials
        .iter()
        .map(|m| {
            let v = m.vis;
            (m.name.clone(), serde_json::json!({"diffuse": v.diffuse, "specular": v.specular, "roughness": v.roughness}))
        })
        .collect();
    let s = job.sun_dir.normalize();
    serde_json::json!({
        "obj": job.obj,
        "materials": optics,
        "width": k.width, "height": k.height,
        "fx": k.fx, "fy": k.fy, "cx": k.cx, "cy": k.cy,
        "target_from_cam": {
            "rotation": rows,
            "translation": [iso.translation.x, iso.translation.y, iso.translation.z],
        },
        "sun_dir": [s.x, s.y, s.z],
        "sun_irradiance_w_m2": job.sun_irradiance_w_m2,
        // The script takes the disc's angular diameter in degrees.
        "sun_angle_deg": 2.0 * job.sun_angular_radius_rad.to_degrees(),
        "samples": job.samples, "seed": 0, "threads": 2,
        "pixel_filter": "box",
        "output": job.output,
        "repeat": job.repeat,
        "persistent_data": job.persistent_data,
    })
}
