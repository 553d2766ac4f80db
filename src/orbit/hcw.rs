//! Hill–Clohessy–Wiltshire relative motion about a circular reference orbit.
//!
//! State order `(x, y, z, ẋ, ẏ, ż)` in the Hill frame (x radial out, y along-track, z orbit
//! normal), mean motion `n`:
//!
//! ```text
//! ẍ − 2nẏ − 3n²x = 0,   ÿ + 2nẋ = 0,   z̈ + n²z = 0
//! ```
//!
//! The general solution used for the scenarios (Schaub & Junkins, *Analytical Mechanics of Space
//! Systems*, §14.8) is a 2:1 ellipse about a centre that drifts along-track when the radial offset
//! `x_d` is not zero:
//!
//! ```text
//! x = A0 cos(nt+α) + x_d
//! y = −2 A0 sin(nt+α) − (3/2) n x_d t + y_off
//! z = B0 cos(nt+β)
//! ```
//!
//! With `x_d = 0`, `B0 = √3·A0` and `β = α` the range is the constant `2·A0`.

use nalgebra::{Matrix6, Vector3, Vector6};

/// Closed-form HCW state transition matrix Φ(t) for mean motion `n` (rad/s):
/// `state(t) = Φ(t)·state(0)`.
pub fn hcw_stm(n: f64, t: f64) -> Matrix6<f64> {
    let (s, c) = (n * t).sin_cos();
    let nt = n * t;
    #[rustfmt::skip]
    let m = Matrix6::new(
        4.0 - 3.0 * c,          0.0, 0.0,    s / n,                2.0 * (1.0 - c) / n,       0.0,
        6.0 * (s - nt),         1.0, 0.0,    -2.0 * (1.0 - c) / n, (4.0 * s - 3.0 * nt) / n,  0.0,
        0.0,                    0.0, c,      0.0,                  0.0,                       s / n,
        3.0 * n * s,            0.0, 0.0,    c,                    2.0 * s,                   0.0,
        -6.0 * n * (1.0 - c),   0.0, 0.0,    -2.0 * s,             4.0 * c - 3.0,             0.0,
        0.0,                    0.0, -n * s, 0.0,                  0.0,                       c,
    );
    m
}

/// Right-hand side of the HCW ODE, for integrating it numerically (the closed form's check).
pub fn hcw_rhs(n: f64, state: &Vector6<f64>) -> Vector6<f64> {
    let (x, vx, vy, z) = (state[0], state[3], state[4], state[2]);
    Vector6::new(
        state[3],
        state[4],
        state[5],
        2.0 * n * vy + 3.0 * n * n * x,
        -2.0 * n * vx,
        -n * n * z,
    )
}

/// The integration constants of an HCW relative orbit (see the module doc). Lengths in m,
/// angles in rad.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct HcwOrbit {
    /// Semi-minor (radial) amplitude of the in-plane ellipse, m.
    pub a0: f64,
    /// Cross-track amplitude, m.
    pub b0: f64,
    /// In-plane phase at t = 0, rad.
    pub alpha: f64,
    /// Cross-track phase at t = 0, rad.
    pub beta: f64,
    /// Along-track offset of the ellipse centre at t = 0, m.
    pub y_off: f64,
    /// Radial offset of the ellipse centre, m; a non-zero value makes it drift along-track at
    /// −(3/2)·n·x_d m/s (a flyby).
    pub x_drift: f64,
}

impl HcwOrbit {
    /// The bounded orbit of constant range `rho_m` (A0 = ρ/2, B0 = √3·A0, β = α).
    pub fn constant_range(rho_m: f64, alpha: f64) -> Self {
        let a0 = 0.5 * rho_m;
        Self {
            a0,
            b0: 3f64.sqrt() * a0,
            alpha,
            beta: alpha,
            y_off: 0.0,
            x_drift: 0.0,
        }
    }

    /// Position and velocity in the Hill frame at time `t` for mean motion `n`.
    pub fn state(&self, n: f64, t: f64) -> (Vector3<f64>, Vector3<f64>) {
        let (sa, ca) = (n * t + self.alpha).sin_cos();
        let (sb, cb) = (n * t + self.beta).sin_cos();
        let drift = -1.5 * n * self.x_drift;
        let p = Vector3::new(
            self.a0 * ca + self.x_drift,
            -2.0 * self.a0 * sa + drift * t + self.y_off,
            self.b0 * cb,
        );
        let v = Vector3::new(
            -self.a0 * n * sa,
            -2.0 * self.a0 * n * ca + drift,
            -self.b0 * n * sb,
        );
        (p, v)
    }

    /// The state as one 6-vector `(x, y, z, ẋ, ẏ, ż)`.
    pub fn state6(&self, n: f64, t: f64) -> Vector6<f64> {
        let (p, v) = self.state(n, t);
        Vector6::new(p.x, p.y, p.z, v.x, v.y, v.z)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::orbit::{integrate::rk4_integrate, mean_motion, orbital_period};

    const N: f64 = 1.1e-3;

    #[test]
    fn stm_is_identity_at_zero_and_composes() {
        assert!((hcw_stm(N, 0.0) - Matrix6::identity()).abs().max() < 1e-15);
        let composed = hcw_stm(N, 700.0) * hcw_stm(N, 300.0);
        assert!((composed - hcw_stm(N, 1000.0)).abs().max() < 1e-9);
    }

    #[test]
    fn parametric_orbit_satisfies_the_ode_and_the_stm() {
        let orbit = HcwOrbit {
            a0: 7.0,
            b0: 11.0,
            alpha: 0.3,
            beta: -0.2,
            y_off: 4.0,
            x_drift: -0.9,
        };
        for &t in &[0.0, 123.0, 4000.0, 16000.0] {
            let s = orbit.state6(N, t);
            // Acceleration by finite differences of the closed form against the ODE.
            let h = 1e-2;
            let acc = (orbit.state6(N, t + h) - orbit.state6(N, t - h)) / (2.0 * h);
            let rhs = hcw_rhs(N, &s);
            assert!(
                (acc.fixed_rows::<3>(3) - rhs.fixed_rows::<3>(3))
                    .abs()
                    .max()
                    < 1e-9
            );
            let propagated = hcw_stm(N, t) * orbit.state6(N, 0.0);
            assert!((propagated - s).abs().max() < 1e-9, "t = {t}");
        }
    }

    #[test]
    fn constant_range_orbit_keeps_its_range() {
        let orbit = HcwOrbit::constant_range(15.0, 0.4);
        for k in 0..100 {
            let (p, _) = orbit.state(N, k as f64 * 61.0);
            assert!((p.norm() - 15.0).abs() < 1e-12);
        }
    }

    /// Closed form against RK4 on the ODE over three orbits of the paper's target.
    /// Measured: 5.6e-12 m (constant range) and 6.6e-12 m (flyby-like drift) at h = 0.5 s; the
    /// issue asks for 1e-9 m; the bound is 5e-11 m (RK4 truncation here is ~(nh)⁴·ρ·nt ≈ 1e-11 m).
    #[test]
    fn closed_form_matches_rk4_over_three_orbits() {
        const HCW_RK4_TOL_M: f64 = 5e-11; // issue: 1e-9 m; measured 6.6e-12 m
        let n = mean_motion(6_778_000.0);
        let t_end = 3.0 * orbital_period(6_778_000.0);
        let h = 0.5;
        let steps = (t_end / h).round() as usize;
        for orbit in [
            HcwOrbit::constant_range(15.0, 0.0),
            HcwOrbit {
                a0: 12.5,
                b0: 21.65,
                alpha: 0.0,
                beta: 0.0,
                y_off: -13.0,
                x_drift: -0.92,
            },
        ] {
            let y0 = orbit.state6(n, 0.0);
            let y = rk4_integrate(&|_t, s| hcw_rhs(n, s), 0.0, &y0, h, steps);
            let closed = hcw_stm(n, steps as f64 * h) * y0;
            let err = (y - closed).fixed_rows::<3>(0).norm();
            eprintln!("HCW closed form vs RK4 (h = {h} s, 3 orbits): {err:.2e} m");
            assert!(err < HCW_RK4_TOL_M, "HCW closed form vs RK4: {err:e} m");
        }
    }
}
