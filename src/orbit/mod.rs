//! Orbits: the target's and inspector's absolute motion about the Earth, their relative motion in
//! the Hill frame, the Sun and the Earth's shadow.
//!
//! Everything here is SI (m, s, rad) and expressed in an Earth-centred inertial frame (`Eci`,
//! z along the Earth's pole) unless a name says otherwise. The kernels work on raw `nalgebra`
//! vectors; the typed frames of [`crate::frames`] start one layer up, in the scenario's truth.

pub mod eclipse;
pub mod hcw;
pub mod integrate;
pub mod relative;
pub mod sun;
pub mod twobody;

pub use eclipse::{ShadowModel, analytic_eclipse_fraction, lit_fraction};
pub use hcw::{HcwOrbit, hcw_stm};
pub use relative::{hill_from_eci, inspector_state_from_hill, relative_state_hill};
pub use twobody::{EciState, ForceModel, OrbitPropagator};

/// Earth's gravitational parameter, m³/s² (EGM2008 / WGS 84).
pub const MU_EARTH: f64 = 3.986_004_418e14;
/// Earth's equatorial radius, m (WGS 84); the reference radius of the J2 term and the shadow cylinder.
pub const R_EARTH: f64 = 6_378_137.0;
/// Earth's second zonal harmonic (EGM2008, unnormalised).
pub const J2_EARTH: f64 = 1.082_626_68e-3;
/// Astronomical unit, m (IAU 2012): the Sun's distance for the conical shadow.
pub const AU: f64 = 1.495_978_707e11;
/// Solar photospheric radius, m (IAU 2015 nominal).
pub const R_SUN: f64 = 6.957e8;

/// Mean motion of a circular orbit of semi-major axis `a_m`, rad/s.
pub fn mean_motion(a_m: f64) -> f64 {
    (MU_EARTH / (a_m * a_m * a_m)).sqrt()
}

/// Keplerian period of an orbit of semi-major axis `a_m`, s.
pub fn orbital_period(a_m: f64) -> f64 {
    std::f64::consts::TAU / mean_motion(a_m)
}
