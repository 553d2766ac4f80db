//! Rendering the target as the VIS and TIR cameras see it: the target as data ([`mesh`]), the
//! procedural CloudSat-like target ([`target`]) and targets read from OBJ files ([`obj`]), the
//! light of the Earth ([`earth`]).

pub mod earth;
pub mod mesh;
pub mod obj;
pub mod target;

pub use mesh::{
    EmissionTexture, Link, Material, Mesh, Part, TargetModel, ThermalOptics, Triangle, VisOptics,
};
pub use obj::{ObjError, load_obj, load_obj_with_sidecar, write_obj};
pub use target::{CloudsatOptions, TargetError, check_solids, cloudsat, cloudsat_with};
