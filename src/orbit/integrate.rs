//! Fixed-step explicit Runge–Kutta of order 4 on a fixed-size state.
//!
//! Fixed steps keep every sample of the truth on a grid node (images at 0.1 Hz, IMU at 10 Hz),
//! so no dense-output interpolation enters the ground truth. The step is chosen by the caller;
//! `twobody` documents why 0.1 s is ample for LEO.

use nalgebra::SVector;

/// One classical RK4 step of `dy/dt = f(t, y)` from `(t, y)` over `h`.
pub fn rk4_step<const N: usize>(
    f: &impl Fn(f64, &SVector<f64, N>) -> SVector<f64, N>,
    t: f64,
    y: &SVector<f64, N>,
    h: f64,
) -> SVector<f64, N> {
    let k1 = f(t, y);
    let k2 = f(t + 0.5 * h, &(y + k1 * (0.5 * h)));
    let k3 = f(t + 0.5 * h, &(y + k2 * (0.5 * h)));
    let k4 = f(t + h, &(y + k3 * h));
    y + (k1 + k2 * 2.0 + k3 * 2.0 + k4) * (h / 6.0)
}

/// Integrates from `t0` to `t0 + steps·h` and returns the final state.
pub fn rk4_integrate<const N: usize>(
    f: &impl Fn(f64, &SVector<f64, N>) -> SVector<f64, N>,
    t0: f64,
    y0: &SVector<f64, N>,
    h: f64,
    steps: usize,
) -> SVector<f64, N> {
    let mut y = *y0;
    for k in 0..steps {
        y = rk4_step(f, t0 + k as f64 * h, &y, h);
    }
    y
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Vector2;

    /// Harmonic oscillator: RK4's global error must fall as h⁴ (ratio 16 when h halves).
    #[test]
    fn rk4_is_fourth_order_on_a_harmonic_oscillator() {
        let f = |_t: f64, y: &Vector2<f64>| Vector2::new(y[1], -y[0]);
        let exact = Vector2::new(10f64.cos(), -10f64.sin());
        let err = |n: usize| {
            (rk4_integrate(&f, 0.0, &Vector2::new(1.0, 0.0), 10.0 / n as f64, n) - exact).norm()
        };
        let ratio = err(200) / err(400);
        assert!((ratio - 16.0).abs() < 0.5, "order ratio {ratio}");
    }
}
