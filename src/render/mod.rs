//! Rendering the target as the VIS and TIR cameras see it: the target as data ([`mesh`]), the
//! procedural CloudSat-like target ([`target`]) and targets read from OBJ files ([`obj`]), the
//! light of the Earth ([`earth`]), the ray tracer ([`bvh`], [`raster`] for camera visibility,
//! [`trace`]), what each band sees ([`vis`], [`tir`]) and a scenario's frames ([`frame`]).
//!
//! **Speed** (`benches/render.rs`, VIS 1024² of `15m-range` frame 0, ≈ 229k target pixels, 2 shared
//! cores): 28.8–49.1 ms a frame at 1 spp and 107–132 ms at 4 spp in three bench runs at loads
//! 2.9–4.1, against Blender 3.4 Cycles' 391 ms and 1470 ms on the same job in the same run
//! (8.0–13.6× and 11.2–13.8×; the previous commit 1876a5a, interleaved in that run, took 41.7–56.9
//! and 115–131 ms). Per frame at 1 spp the work is 315 M instructions (valgrind, single thread;
//! 326 M at 1876a5a), 38–40 ms of single-thread CPU: rasterising ≈ 10–11 ms (the rows' spans, the
//! samples' draws and the edge and depth tests), the shadow queries ≈ 12 ms (Sun and Earth albedo;
//! a point above its cell's highest blocker is lit without a test, most shadowed points are
//! stopped by the thread's last blocker), the rest of the shading ≈ 10 ms (hit setup, the
//! per-triangle light, GGX, the disc sample where a shadow ray is needed), the two shadow grids and
//! the triangles' light ≈ 3 ms, projecting the mesh ≈ 1 ms, the images' memory ≈ 2 ms.
pub mod bvh;
pub mod cycles;
pub mod earth;
pub mod frame;
pub mod mesh;
pub mod obj;
pub mod pipeline;
pub mod planck;
pub mod raster;
pub mod shadow;
pub mod target;
pub mod tir;
pub mod trace;
pub mod vis;

/// Two unit vectors that make a right-handed orthonormal frame `(u, v, axis)` with unit `axis`.
pub fn perpendicular_pair(
    axis: &nalgebra::Vector3<f64>,
) -> (nalgebra::Vector3<f64>, nalgebra::Vector3<f64>) {
    let helper = if axis.x.abs() < 0.9 {
        nalgebra::Vector3::x()
    } else {
        nalgebra::Vector3::y()
    };
    let u = axis.cross(&helper).normalize();
    (u, axis.cross(&u))
}

pub use mesh::{
    EmissionTexture, Link, Material, Mesh, Part, TargetModel, ThermalOptics, Triangle, VisOptics,
};
pub use obj::{ObjError, load_obj, load_obj_with_sidecar, write_obj};
pub use target::{CloudsatOptions, TargetError, check_solids, cloudsat, cloudsat_with};
