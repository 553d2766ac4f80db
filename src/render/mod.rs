//! Rendering the target as the VIS and TIR cameras see it: the target as data ([`mesh`]), the
//! light of the Earth ([`earth`]).

pub mod bvh;
pub mod earth;
pub mod frame;
pub mod mesh;
pub mod raster;
pub mod tir;
pub mod trace;
pub mod vis;

pub use mesh::{
    EmissionTexture, Link, Material, Mesh, Part, TargetModel, ThermalOptics, Triangle, VisOptics,
};
