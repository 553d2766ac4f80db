//! Rendering the target as the VIS and TIR cameras see it: the target as data ([`mesh`]), the
//! procedural CloudSat-like target ([`target`]) and targets read from OBJ files ([`obj`]), the
//! light of the Earth ([`earth`]), the ray tracer ([`bvh`], [`raster`] for camera visibility,
//! [`trace`]), what each band sees ([`vis`], [`tir`]) and a scenario's frames ([`frame`]).
//!
//! **Speed** (`benches/render.rs`, VIS 1024² of `15m-range` frame 0, ≈ 229k target pixels, 2
//! shared cores): 34 ms a frame at 1 spp and 116 ms at 4 spp, 9.7× and 10.7× faster than
//! Blender 3.4 Cycles on the same job in the same run (load ≈ 2.5; 6–7× at load ≈ 3). Per frame,
//! measured as CPU time: rasterising and shading band by band ≈ 24 ms at 1 spp without the
//! lights' work, the two shadow grids and the per-triangle Earth albedo ≈ 7 ms, the rest
//! (≈ 30 ms) the shading itself: per sample a GGX BRDF, a cone sample and two shadow queries
//! (Sun: 163k facing points, over 101k of them ruled clear by their grid cell without a triangle
//! test; Earth albedo: 66k facing points, most shadowed), each answered from the cell's listed
//! blockers.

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
