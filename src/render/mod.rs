//! Rendering the target as the VIS and TIR cameras see it: the target as data ([`mesh`]), the
//! procedural CloudSat-like target ([`target`]) and targets read from OBJ files ([`obj`]), the
//! light of the Earth ([`earth`]), the ray tracer ([`bvh`], [`raster`] for camera visibility,
//! [`trace`]), what each band sees ([`vis`], [`tir`]) and a scenario's frames ([`frame`]).
//!
//! **Speed**: `benches/render.rs` holds the measured frame times and the ratios against Blender
//! Cycles on the same jobs (VIS 1024² of `15m-range` frame 0, ≈ 229k target pixels, 2 cores).
//! Where a 1-spp frame's work goes (valgrind, one thread, Sun only, ≈ 184 M instructions):
//! shading ≈ 54 % (the shadow queries ≈ 14 %, a point above its cell's highest blocker being lit
//! without a test and most shadowed points stopped by the thread's last blocker; the Sun-disc
//! samples ≈ 4 %; the rest GGX, the per-triangle light, the writes), rasterising ≈ 28 % (the
//! rows' spans, the samples' streams, the edge and depth tests of the target's ≈ 18k small
//! triangles), the Sun's shadow grid ≈ 10.5 % and the triangles' light ≈ 3 %, projecting the
//! mesh and sorting it into bands ≈ 4.5 %. The renderer runs best with an allocator that keeps
//! freed pages (the `vistir` binary uses mimalloc): a frame's buffers are ≈ 20 MB, and fresh
//! pages each frame cost ≈ 12 % of its CPU time in page faults.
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

/// Whether this CPU runs the AVX2 paths, for a test of them to go on: on a CPU without, it
/// prints that `what` goes untested, and fails under `CI=true` (where the vector code must be
/// checked).
#[cfg(all(test, target_arch = "x86_64"))]
pub(crate) fn avx2_to_test(what: &str) -> bool {
    let avx2 = std::arch::is_x86_feature_detected!("avx2");
    if !avx2 {
        assert!(
            !std::env::var("CI").is_ok_and(|v| v == "true"),
            "CI=true and this machine has no AVX2: {what} went untested"
        );
        println!("skipped: this CPU has no AVX2, so {what} goes untested");
    }
    avx2
}

pub use mesh::{
    EmissionTexture, Link, Material, Mesh, Part, TargetModel, ThermalOptics, Triangle, VisOptics,
};
pub use obj::{ObjError, load_obj, load_obj_with_sidecar, write_obj};
pub use target::{CloudsatOptions, TargetError, check_solids, cloudsat, cloudsat_with};
