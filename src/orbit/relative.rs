//! The Hill (LVLH) frame of the target and the inspector's state relative to it.
//!
//! Hill axes: `x̂ = r/|r|` (radial out), `ẑ = h/|h|` with `h = r × v` (orbit normal),
//! `ŷ = ẑ × x̂` (along-track). The frame's angular velocity, in Hill axes, is
//! `ω = (r·a_n/|h|, 0, |h|/r²)` where `a_n` is the acceleration along `ẑ` (non-zero under J2:
//! about 5e-4 of the orbit rate in LEO, kept so that velocities convert exactly).

use nalgebra::{Matrix3, Vector3};

use super::twobody::{EciState, ForceModel};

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

/// Time derivative of [`hill_rate`]'s components, rad/s², for `target` under `force`.
///
/// With `h = r × v`, `ḣ = r × a`, `ω_z = |h|/r²` and `ω_x = r·(a·ĥ)/|h|`, differentiate each. The
/// acceleration's rate `ȧ = ∇a·v` is a central difference of the force model along the velocity
/// (±0.01 s of flight, 150 m: truncation ~(150 m / 7e6 m)² relative, far below round-off here).
pub fn hill_rate_derivative(target: &EciState, force: ForceModel) -> Vector3<f64> {
    const EPS_S: f64 = 0.01;
    let (r, v) = (target.r, target.v);
    let a = force.acceleration(&r);
    let a_dot = (force.acceleration(&(r + v * EPS_S)) - force.acceleration(&(r - v * EPS_S)))
        / (2.0 * EPS_S);
    let h = r.cross(&v);
    let hn = h.norm();
    let h_hat = h / hn;
    let h_dot = r.cross(&a);
    let hn_dot = h_hat.dot(&h_dot);
    let h_hat_dot = (h_dot - h_hat * hn_dot) / hn;
    let rn = r.norm();
    let rn_dot = r.dot(&v) / rn;
    let a_h = a.dot(&h_hat);
    let a_h_dot = a_dot.dot(&h_hat) + a.dot(&h_hat_dot);
    let wx_dot = (rn_dot * a_h + rn * a_h_dot) / hn - rn * a_h * hn_dot / (hn * hn);
    let wz_dot = hn_dot / (rn * rn) - 2.0 * hn * rn_dot / (rn * rn * rn);
    Vector3::new(wx_dot, 0.0, wz_dot)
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
    use crate::orbit::OrbitPropagator;

    /// The analytic rate of the Hill frame's angular velocity against a central difference of
    /// `hill_rate` along the propagated orbit (h = 1 s). Measured: ≤ 8.5e-16 rad/s² of ~3e-9, the
    /// difference's own O(h²) error.
    #[test]
    fn hill_rate_derivative_matches_finite_difference() {
        let force = ForceModel::TwoBodyJ2;
        let prop = OrbitPropagator::new(force, 1.0);
        let mut s = EciState::circular(6_778_000.0, 51.6f64.to_radians(), 0.2, 0.0);
        s.v *= 1.001;
        for _ in 0..6 {
            let before = prop.propagate(&s, 1);
            let after = prop.propagate(&before, 2);
            let rate = |x: &EciState| hill_rate(x, &force.acceleration(&x.r));
            let middle = prop.propagate(&before, 1);
            let fd = (rate(&after) - rate(&before)) / 2.0;
            let analytic = hill_rate_derivative(&middle, force);
            eprintln!(
                "ω̇: analytic {:.3e}, |analytic − fd| {:.2e}",
                analytic.norm(),
                (fd - analytic).norm()
            );
            assert!((fd - analytic).norm() < 5e-15, "{fd} vs {analytic}");
            assert!(
                analytic.norm() > 1e-10,
                "J2 and eccentricity make the rate vary"
            );
            s = prop.propagate(&s, 900);
        }
    }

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
