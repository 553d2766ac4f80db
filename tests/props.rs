//! Property tests (proptest, fixed seed) for the orbit kernels and the scenario format.

mod common;

use proptest::prelude::*;
use vistir::orbit::{AU, HcwOrbit, R_EARTH, ShadowModel, hcw_stm, lit_fraction};
use vistir::scenario::Scenario;

/// Any HCW orbit, propagated by the closed-form STM, equals its parametric form, and the STM
/// composes. Relative tolerance 1e-9: the STM's `6(s − nt)` terms reach ~1e2 over 3 orbits, and
/// cancellation leaves ~1e-12 relative.
#[test]
fn hcw_stm_agrees_with_the_parametric_solution() {
    let n = 1.1314e-3;
    let orbit = (
        0.0..60.0f64,
        0.0..100.0f64,
        -3.2..3.2f64,
        -3.2..3.2f64,
        -30.0..30.0f64,
        -2.0..2.0f64,
    );
    common::seeded_runner(512, 7)
        .run(
            &(orbit, 0.0..17_000.0f64, 0.0..17_000.0f64),
            |((a0, b0, alpha, beta, y_off, x_drift), t1, t2)| {
                let o = HcwOrbit {
                    a0,
                    b0,
                    alpha,
                    beta,
                    y_off,
                    x_drift,
                };
                let scale = 1.0 + o.state6(n, t1).norm();
                let via_stm = hcw_stm(n, t1) * o.state6(n, 0.0);
                prop_assert!((via_stm - o.state6(n, t1)).norm() < 1e-9 * scale);
                let composed = hcw_stm(n, t2) * hcw_stm(n, t1) * o.state6(n, 0.0);
                let scale = 1.0 + o.state6(n, t1 + t2).norm();
                prop_assert!((composed - o.state6(n, t1 + t2)).norm() < 1e-9 * scale);
                Ok(())
            },
        )
        .unwrap();
}

/// The lit fraction is in [0, 1]; the conical and cylindrical models agree except within a band
/// around the shadow cylinder's edge (the penumbra of a LEO satellite is ~30 km wide there, and
/// the conical umbra narrows by ~R_E·(R_S−R_E)/AU·… ≈ 50 km at 1,000 km altitude).
#[test]
fn shadow_models_agree_away_from_the_edge() {
    let sun = nalgebra::Vector3::new(AU, 0.0, 0.0);
    common::seeded_runner(2048, 7)
        .run(
            &(6.5e6..8.0e6f64, -3.15..3.15f64, -1.57..1.57f64),
            |(r, lon, lat)| {
                let p = nalgebra::Vector3::new(
                    r * lat.cos() * lon.cos(),
                    r * lat.cos() * lon.sin(),
                    r * lat.sin(),
                );
                let cyl = lit_fraction(ShadowModel::Cylindrical, &p, &sun);
                let con = lit_fraction(ShadowModel::Conical, &p, &sun);
                prop_assert!((0.0..=1.0).contains(&con));
                let off_axis = (p.y * p.y + p.z * p.z).sqrt();
                if p.x > 0.0 || (off_axis - R_EARTH).abs() > 100_000.0 {
                    prop_assert_eq!(cyl, con);
                }
                Ok(())
            },
        )
        .unwrap();
}

/// Any valid scenario written back as TOML reads back equal (what `scenario show` and the run
/// folder's `scenario.toml` rely on).
#[test]
fn scenarios_round_trip_through_toml() {
    let base = Scenario::builtin("15m-range").unwrap();
    let values = (
        (
            6_500.0..42_000.0f64,
            0.0..180.0f64,
            -720.0..720.0f64,
            -90.0..90.0f64,
            0.0..100.0f64,
        ),
        (
            0.0..80.0f64,
            -360.0..360.0f64,
            -40.0..40.0f64,
            prop::bool::ANY,
            1u32..5000,
            0.1..170.0f64,
        ),
        (0.0..1e-3f64, 0.0..0.99f64, 0..=i64::MAX as u64),
    );
    common::seeded_runner(256, 7)
        .run(
            &values,
            |(
                (a_km, inc, raan, beta_sun, a0),
                (b0, alpha, y_off, spin, width, fov),
                (noise, pole, seed),
            )| {
                let mut s = base.clone();
                s.target_orbit.semi_major_axis_km = a_km;
                s.target_orbit.inclination_deg = inc;
                s.target_orbit.raan_deg = raan;
                s.sun.beta_deg = beta_sun;
                s.relative_orbit.a0_m = a0;
                s.relative_orbit.b0_m = b0;
                s.relative_orbit.alpha_deg = alpha;
                s.relative_orbit.y_off_m = y_off;
                if spin {
                    s.target_attitude.mode = vistir::scenario::AttitudeMode::Spin;
                    s.target_attitude.spin_rate_rad_s = 1e-4 + noise;
                }
                s.cameras.tir.width_px = width;
                s.cameras.vis.hfov_deg = fov;
                s.imu.gyro_noise_density_rad_s_per_sqrt_hz = noise;
                s.imu.bias_instability_pole = pole;
                s.seeds.imu = seed;
                let text = toml::to_string(&s).unwrap();
                let back = Scenario::from_toml_str(&text, "roundtrip")
                    .map_err(|e| TestCaseError::fail(e.to_string()))?;
                prop_assert_eq!(back, s);
                Ok(())
            },
        )
        .unwrap();
}
