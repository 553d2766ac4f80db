//! Rendering the target as the VIS and TIR cameras see it: the target as data ([`mesh`]), the
//! procedural CloudSat-like target ([`target`]) and targets read from OBJ files ([`obj`]), the
//! light of the Earth ([`earth`]), the ray tracer ([`bvh`], [`raster`] for camera visibility,
//! [`trace`]), what each band sees ([`vis`], [`tir`]) and a scenario's frames ([`frame`]).
//!
//! **Speed** (`benches/render.rs`, VIS 1024² of `15m-range` frame 0, ≈ 229k target pixels, 2
//! cores, 2026-12-14): 22.7–24.2 ms a frame at 1 spp and 54.8–59.0 ms at 4 spp in three bench
//! passes, against Blender 3.4 Cycles' 217–278 ms and 808–883 ms on the same job in the same
//! passes (9.6–11.5× and 14.6–15.3×; 063b150, benched in each pass, took 24.3–29.6 and 65–69 ms).
//! Per frame at 1 spp the user-space work is 297.5 M instructions (valgrind, single thread;
//! 321 M at 063b150), of which: shading 40 % (the Sun's and the Earth albedo's shadow queries
//! ≈ 26 %, a point above its cell's highest blocker being lit without a test and most shadowed
//! points stopped by the thread's last blocker; the rest GGX, the per-triangle light, the disc
//! sample), rasterising 30 % (the rows' spans, the samples' draws, the edge and depth tests: the
//! target's ≈ 18k triangles are small, ≈ 8 tests a sample), the two shadow grids and the
//! triangles' light 15 %, projecting the mesh and sorting it into bands 3.5 %. The renderer runs
//! best with an allocator that keeps freed pages (the `vistir` binary uses mimalloc): a frame's
//! buffers are ≈ 20 MB, and fresh pages each frame cost ≈ 12 % of its CPU time in page faults.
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
