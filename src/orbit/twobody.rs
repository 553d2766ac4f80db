//! Numerical propagation of an absolute Earth orbit: two-body gravity plus the J2 zonal term,
//! integrated with fixed-step RK4.
//!
//! J2 acceleration in ECI (z along the pole), `k = (3/2)·J2·μ·R²/r⁵`:
//!
//! ```text
//! a_J2 = k · [x(5z²/r² − 1), y(5z²/r² − 1), z(5z²/r² − 3)]
//! ```
//!
//! **Step.** The truth grid is the IMU rate (10 Hz), so the default step is 0.1 s: every IMU
//! sample and image is a node and nothing is interpolated. RK4's global error scales as
//! `(n·h)⁴·r·(n·t)`; at h = 0.1 s in LEO that is ~1e-8 m per orbit, far below the 1e-9-relative
//! round-off of a 7e6 m position, and the differential test against scipy's DOP853 measures the
//! total (see `tests/orbit_reference.rs`).

use nalgebra::{Vector3, Vector6};

use super::{J2_EARTH, MU_EARTH, R_EARTH, integrate::rk4_step};

/// Position (m) and velocity (m/s) in ECI.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct EciState {
    pub r: Vector3<f64>,
    pub v: Vector3<f64>,
}

impl EciState {
    /// The state of a circular orbit of radius `a_m`, inclination `inc`, right ascension of the
    /// ascending node `raan` and argument of latitude `u` (all rad), with the Keplerian circular
    /// speed √(μ/a).
    pub fn circular(a_m: f64, inc: f64, raan: f64, u: f64) -> Self {
        let (p, q) = orbit_plane_basis(inc, raan);
        let (su, cu) = u.sin_cos();
        let speed = (MU_EARTH / a_m).sqrt();
        Self {
            r: (p * cu + q * su) * a_m,
            v: (q * cu - p * su) * speed,
        }
    }

    pub fn to_vector(&self) -> Vector6<f64> {
        Vector6::new(self.r.x, self.r.y, self.r.z, self.v.x, self.v.y, self.v.z)
    }

    pub fn from_vector(y: &Vector6<f64>) -> Self {
        Self {
            r: y.fixed_rows::<3>(0).into(),
            v: y.fixed_rows::<3>(3).into(),
        }
    }

    /// Specific orbital energy, J/kg (two-body part only).
    pub fn keplerian_energy(&self) -> f64 {
        0.5 * self.v.norm_squared() - MU_EARTH / self.r.norm()
    }
}

/// Unit vectors of an orbit plane: `p` towards the ascending node, `q` 90° ahead in the plane.
/// Their cross product `p × q` is the orbit normal.
pub fn orbit_plane_basis(inc: f64, raan: f64) -> (Vector3<f64>, Vector3<f64>) {
    let (so, co) = raan.sin_cos();
    let (si, ci) = inc.sin_cos();
    (
        Vector3::new(co, so, 0.0),
        Vector3::new(-so * ci, co * ci, si),
    )
}

/// Which forces act on a satellite.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ForceModel {
    /// Point-mass Earth.
    TwoBody,
    /// Point mass plus the J2 oblateness term.
    TwoBodyJ2,
}

impl ForceModel {
    /// Gravitational acceleration at ECI position `r`, m/s².
    pub fn acceleration(self, r: &Vector3<f64>) -> Vector3<f64> {
        let r2 = r.norm_squared();
        let rn = r2.sqrt();
        let central = -r * (MU_EARTH / (r2 * rn));
        match self {
            ForceModel::TwoBody => central,
            ForceModel::TwoBodyJ2 => {
                let k = 1.5 * J2_EARTH * MU_EARTH * R_EARTH * R_EARTH / (r2 * r2 * rn);
                let f = 5.0 * r.z * r.z / r2;
                central + Vector3::new(r.x * (f - 1.0), r.y * (f - 1.0), r.z * (f - 3.0)) * k
            }
        }
    }

    fn rhs(self, y: &Vector6<f64>) -> Vector6<f64> {
        let a = self.acceleration(&Vector3::new(y[0], y[1], y[2]));
        Vector6::new(y[3], y[4], y[5], a.x, a.y, a.z)
    }
}

/// A fixed-step RK4 propagator.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct OrbitPropagator {
    pub force: ForceModel,
    /// Integration step, s.
    pub step_s: f64,
}

impl OrbitPropagator {
    pub fn new(force: ForceModel, step_s: f64) -> Self {
        Self { force, step_s }
    }

    /// Advances `state` by one step.
    pub fn step(&self, state: &EciState) -> EciState {
        let y = rk4_step(
            &|_t, y: &Vector6<f64>| self.force.rhs(y),
            0.0,
            &state.to_vector(),
            self.step_s,
        );
        EciState::from_vector(&y)
    }

    /// States at `t = k·step` for `k = 0..=steps` (the first is `state` itself).
    pub fn trajectory(&self, state: &EciState, steps: usize) -> Vec<EciState> {
        let mut out = Vec::with_capacity(steps + 1);
        let mut s = *state;
        out.push(s);
        for _ in 0..steps {
            s = self.step(&s);
            out.push(s);
        }
        out
    }

    /// The state after `steps` steps.
    pub fn propagate(&self, state: &EciState, steps: usize) -> EciState {
        (0..steps).fold(*state, |s, _| self.step(&s))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::orbit::orbital_period;

    /// Two-body energy and angular momentum are invariants; RK4 at 1 s keeps both to ~1e-12.
    #[test]
    fn two_body_conserves_energy_and_momentum() {
        let s0 = EciState::circular(6_778_000.0, 0.9, 0.3, 0.1);
        let mut s1 = s0;
        s1.v *= 1.02; // an eccentric orbit
        let prop = OrbitPropagator::new(ForceModel::TwoBody, 1.0);
        let end = prop.propagate(&s1, orbital_period(6_778_000.0) as usize);
        let de = ((end.keplerian_energy() - s1.keplerian_energy()) / s1.keplerian_energy()).abs();
        let h0 = s1.r.cross(&s1.v);
        let dh = (end.r.cross(&end.v) - h0).norm() / h0.norm();
        assert!(de < 1e-11, "energy drift {de:e}");
        assert!(dh < 1e-11, "momentum drift {dh:e}");
    }

    /// J2 keeps the polar component of angular momentum (the potential is axisymmetric).
    #[test]
    fn j2_conserves_polar_angular_momentum() {
        let s0 = EciState::circular(6_778_000.0, 51.6f64.to_radians(), 0.0, 0.0);
        let prop = OrbitPropagator::new(ForceModel::TwoBodyJ2, 1.0);
        let end = prop.propagate(&s0, 5_554);
        let hz0 = s0.r.cross(&s0.v).z;
        let hz1 = end.r.cross(&end.v).z;
        assert!(((hz1 - hz0) / hz0).abs() < 1e-11);
    }

    #[test]
    fn circular_state_is_circular_and_inclined() {
        let inc = 51.6f64.to_radians();
        let s = EciState::circular(6_778_000.0, inc, 1.0, 2.0);
        assert!((s.r.norm() - 6_778_000.0).abs() < 1e-6);
        assert!(s.r.dot(&s.v).abs() < 1e-14 * s.r.norm() * s.v.norm());
        let h = s.r.cross(&s.v).normalize();
        assert!((h.z.acos() - inc).abs() < 1e-12);
    }
}
