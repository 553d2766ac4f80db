//! The Earth's shadow: whether, and how much of, the Sun a satellite sees.
//!
//! * **Cylindrical**: in shadow when behind the Earth (`r·ŝ < 0`) and within one Earth radius of
//!   the Sun line. Lit fraction is 0 or 1.
//! * **Conical** (Montenbruck & Gill, *Satellite Orbits*, §3.4.2): apparent radii of the Sun
//!   `a = asin(R_S/|r_S − r|)` and Earth `b = asin(R_E/|r|)`, separation `c` of their centres.
//!   Lit if `c ≥ a + b`, umbra if `c ≤ b − a`, otherwise the Sun disc is partly covered and the
//!   lit fraction is one minus the overlap area of two discs over `π a²` (planar small-angle
//!   approximation of the spherical overlap, as in M&G).
//!
//! The Earth is a sphere of the equatorial radius; the atmosphere's refraction and absorption
//! (which thicken the real penumbra by a few seconds) are not modelled.

use nalgebra::Vector3;

use super::{R_EARTH, R_SUN};

/// Which shadow model to evaluate.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ShadowModel {
    Cylindrical,
    #[default]
    Conical,
}

/// Fraction of the solar disc visible from ECI position `r` (m) with the Sun at `sun_pos` (m):
/// 1 in sunlight, 0 in umbra.
pub fn lit_fraction(model: ShadowModel, r: &Vector3<f64>, sun_pos: &Vector3<f64>) -> f64 {
    match model {
        ShadowModel::Cylindrical => {
            let s = sun_pos.normalize();
            let along = r.dot(&s);
            if along < 0.0 && (r - s * along).norm() < R_EARTH {
                0.0
            } else {
                1.0
            }
        }
        ShadowModel::Conical => {
            let to_sun = sun_pos - r;
            let a = (R_SUN / to_sun.norm()).asin();
            let b = (R_EARTH / r.norm()).asin();
            let c = (-r).angle(&to_sun);
            if c >= a + b {
                1.0
            } else if c <= b - a {
                0.0
            } else if c <= a - b {
                // Earth disc wholly inside the Sun's (annular); impossible in LEO, kept for
                // completeness.
                1.0 - (b * b) / (a * a)
            } else {
                1.0 - disc_overlap_area(a, b, c) / (std::f64::consts::PI * a * a)
            }
        }
    }
}

/// Area of the intersection of two discs of radii `a`, `b` with centres `c` apart
/// (`|a − b| < c < a + b`).
fn disc_overlap_area(a: f64, b: f64, c: f64) -> f64 {
    let x = (c * c + a * a - b * b) / (2.0 * c);
    let y = (a * a - x * x).max(0.0).sqrt();
    a * a * (x / a).clamp(-1.0, 1.0).acos() + b * b * ((c - x) / b).clamp(-1.0, 1.0).acos() - c * y
}

/// Fraction of a circular orbit of altitude `h_m` spent in the cylindrical shadow at β angle
/// `beta` (rad): `f = (1/π)·acos(√(h² + 2Rh) / ((R + h) cos β))` while `|β| < asin(R/(R+h))`,
/// else 0 (Gilmore, *Spacecraft Thermal Control Handbook*, ch. 2).
pub fn analytic_eclipse_fraction(h_m: f64, beta: f64) -> f64 {
    let r = R_EARTH + h_m;
    let beta_star = (R_EARTH / r).asin();
    if beta.abs() >= beta_star {
        return 0.0;
    }
    ((h_m * h_m + 2.0 * R_EARTH * h_m).sqrt() / (r * beta.cos())).acos() / std::f64::consts::PI
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::orbit::AU;

    const SUN: Vector3<f64> = Vector3::new(AU, 0.0, 0.0);

    #[test]
    fn sunlit_side_umbra_and_penumbra() {
        let r = 6_778_000.0;
        let cyl = ShadowModel::Cylindrical;
        let con = ShadowModel::Conical;
        for m in [cyl, con] {
            assert_eq!(lit_fraction(m, &Vector3::new(r, 0.0, 0.0), &SUN), 1.0);
            assert_eq!(lit_fraction(m, &Vector3::new(-r, 0.0, 0.0), &SUN), 0.0);
            assert_eq!(lit_fraction(m, &Vector3::new(0.0, r, 0.0), &SUN), 1.0);
        }
        // Sweep across the shadow edge behind the Earth: the conical fraction must rise
        // monotonically from 0 to 1 over a band a few kilometres wide around the cylinder edge.
        let mut last = 0.0;
        let mut partial = 0;
        for k in 0..=400 {
            let y = R_EARTH - 40_000.0 + 200.0 * k as f64;
            let p = Vector3::new(-(r * r - y * y).sqrt(), y, 0.0);
            let f = lit_fraction(con, &p, &SUN);
            assert!(f >= last - 1e-12, "not monotonic at y = {y}");
            if f > 0.0 && f < 1.0 {
                partial += 1;
            }
            last = f;
        }
        assert_eq!(last, 1.0);
        assert!(partial > 5, "penumbra band missing ({partial} samples)");
    }

    #[test]
    fn overlap_area_limits() {
        let (a, b) = (1.0, 2.0);
        assert!((disc_overlap_area(a, b, b - a + 1e-12) - std::f64::consts::PI).abs() < 1e-5);
        assert!(disc_overlap_area(a, b, a + b - 1e-12) < 1e-5);
    }

    #[test]
    fn analytic_fraction_at_400_km() {
        let f = analytic_eclipse_fraction(400_000.0, 0.0);
        assert!((f - 0.39).abs() < 0.01, "f = {f}");
        assert_eq!(
            analytic_eclipse_fraction(400_000.0, 80f64.to_radians()),
            0.0
        );
    }
}
