//! The Hill (LVLH) frame of the target and the inspector's state relative to it.
//!
//! Hill axes: `x̂ = r/|r|` (radial out), `ẑ = h/|h|` with `h = r × v` (orbit normal),
//! `ŷ = ẑ × x̂` (along-track). The frame's angular velocity, in Hill axes, is
//! `ω = (r·a_n/|h|, 0, |h|/r²)` where `a_n` is the acceleration along `ẑ` (non-zero under J2:
//! about 5e-4 of the orbit rate in LEO, kept so that velocities convert exactly).

use nalgebra::{Matrix3, Vector3};

use super::twobody::EciState;

/// Rotation taking ECI vectors into Hill axes of `target` (rows are x̂, ŷ, ẑ).
pub fn hill_from_eci(target: &EciState) -> Matrix3<f64> {
    let x = target.r.normalize();
    let z = target.r.cross(&target.v).normalize();
    let y = z.cross(&x);
    Matrix3::from_rows(&[x.transpose(), y.transpose(), z.transpose()])
}

/// Angular velocity of the Hill frame relative to ECI, in Hill axes, given the target's
/// acceleration `accel` (ECI).
pub fn hill_rate(target: &EciState, accel: &Vector3<f64>) -> Vector3<f64> {
    let h = target.r.cross(&target.v);
    let hn = h.norm();
    let r = target.r.norm();
    Vector3::new(r * accel.dot(&h) / (hn * hn), 0.0, hn / (r * r))
}

/// Inspector position and velocity relative to the target, in Hill axes, with the velocity as
/// seen in the rotating Hill frame.
pub fn relative_state_hill(
    target: &EciState,
    target_accel: &Vector3<f64>,
    inspector: &EciState,
) -> (Vector3<f64>, Vector3<f64>) {
    let c = hill_from_eci(target);
    let rho = c * (inspector.r - target.r);
    let rho_dot = c * (inspector.v - target.v) - hill_rate(target, target_accel).cross(&rho);
    (rho, rho_dot)
}

/// The inspector's ECI state that has relative state (`rho`, `rho_dot`) in the target's Hill
/// frame; the inverse of [`relative_state_hill`].
pub fn inspector_state_from_hill(
    target: &EciState,
    target_accel: &Vector3<f64>,
    rho: &Vector3<f64>,
    rho_dot: &Vector3<f64>,
) -> EciState {
    let c = hill_from_eci(target).transpose();
    let omega = hill_rate(target, target_accel);
    EciState {
        r: target.r + c * rho,
        v: target.v + c * (rho_dot + omega.cross(rho)),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::orbit::ForceModel;

    #[test]
    fn hill_round_trip_and_axes() {
        let target = EciState::circular(6_778_000.0, 51.6f64.to_radians(), 0.4, 1.3);
        let accel = ForceModel::TwoBodyJ2.acceleration(&target.r);
        let rho = Vector3::new(7.5, -3.0, 12.99);
        let rho_dot = Vector3::new(0.001, -0.017, 0.002);
        let insp = inspector_state_from_hill(&target, &accel, &rho, &rho_dot);
        let (r2, v2) = relative_state_hill(&target, &accel, &insp);
        assert!((r2 - rho).norm() < 1e-8);
        assert!((v2 - rho_dot).norm() < 1e-11);
        let c = hill_from_eci(&target);
        assert!((c * c.transpose() - Matrix3::identity()).abs().max() < 1e-15);
        assert!((c.determinant() - 1.0).abs() < 1e-15);
        assert!(
            (c * target.v).x.abs() < 1e-6,
            "circular: no radial velocity"
        );
    }
}
