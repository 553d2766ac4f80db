//! Rendering the target as the VIS and TIR cameras see it: the target as data ([`mesh`]), the
//! procedural CloudSat-like target ([`target`]) and targets read from OBJ files ([`obj`]), the
//! light of the Earth ([`earth`]), the ray tracer ([`bvh`], [`raster`] for camera visibility,
//! [`trace`]), what each band sees ([`vis`], [`tir`]) and a scenario's frames ([`frame`]).
//!
//! **Speed** (`benches/render.rs`, VIS 1024² of `15m-range` frame 0, ≈ 229k target pixels, 2 shared
//! cores): 42.1 ms a frame at 1 spp and 121 ms at 4 spp, 10.9× and 11.1× faster than Blender 3.4
//! Cycles on the same job in the same run (load ≈ 3.7, where the other jobs hold about a core;
//! 7–12× in other runs at loads 3–4; main at 1213ef2 took 75 / 180 ms in the same run, timed by a
//! harness rendering the same frame). Per frame at 1 spp, measured as single-thread CPU time (38–40
//! ms in all): rasterising ≈ 11.5 ms (the rows' spans, the samples' draws and the edge and depth
//! tests about 1 : 1 : 2), the shadow queries ≈ 12 ms (Sun and Earth albedo; a point above its
//! cell's highest blocker is lit without a test, most shadowed points are stopped by the thread's
//! last blocker), the rest of the shading ≈ 10 ms (hit setup, the per-triangle light, GGX, the disc
//! sample where a shadow ray is needed), the two shadow grids and the triangles' light ≈ 3 ms,
//! projecting the mesh ≈ 1 ms, the images' memory ≈ 2 ms.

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
