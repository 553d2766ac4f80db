//! Rendering the target as the VIS and TIR cameras see it: the target as data ([`mesh`]), the
//! light of the Earth ([`earth`]).

pub mod earth;
pub mod mesh;
pub mod planck;

pub use mesh::{
    EmissionTexture, Link, Material, Mesh, Part, TargetModel, ThermalOptics, Triangle, VisOptics,
};
