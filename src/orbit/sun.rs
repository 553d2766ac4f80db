//! The Sun, inertially fixed over a scenario (4.6 h is 0.2° of the Earth's orbit), placed by its
//! β angle to the target's orbit plane.
//!
//! β is the angle between the Sun direction and its projection onto the orbit plane,
//! `β = asin(ŝ·ĥ)`. A Sun direction of given β and in-plane phase φ (the argument of latitude of
//! its projection, measured from the ascending node like the satellite's) is
//! `ŝ = cos β (cos φ·p̂ + sin φ·q̂) + sin β·ĥ`.

use nalgebra::Vector3;

use super::{AU, twobody::orbit_plane_basis};

/// Unit vector from the Earth to the Sun, ECI.
pub fn sun_direction(inc: f64, raan: f64, beta: f64, phase: f64) -> Vector3<f64> {
    let (p, q) = orbit_plane_basis(inc, raan);
    let h = p.cross(&q);
    let (sb, cb) = beta.sin_cos();
    let (sp, cp) = phase.sin_cos();
    (p * cp + q * sp) * cb + h * sb
}

/// The Sun's ECI position at one astronomical unit along `direction`.
pub fn sun_position(direction: &Vector3<f64>) -> Vector3<f64> {
    direction.normalize() * AU
}

/// β angle (rad) of the Sun direction `sun` for an orbit with angular-momentum vector `h`.
pub fn beta_angle(sun: &Vector3<f64>, h: &Vector3<f64>) -> f64 {
    (sun.normalize().dot(&h.normalize()))
        .clamp(-1.0, 1.0)
        .asin()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn placed_sun_has_the_requested_beta() {
        let (inc, raan) = (51.6f64.to_radians(), 0.7);
        let (p, q) = orbit_plane_basis(inc, raan);
        let h = p.cross(&q);
        for beta in [-1.2, -0.3, 0.0, 0.25, 1.5] {
            let s = sun_direction(inc, raan, beta, 2.1);
            assert!((s.norm() - 1.0).abs() < 1e-15);
            assert!((beta_angle(&s, &h) - beta).abs() < 1e-12);
        }
    }
}
