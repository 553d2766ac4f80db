//! Differential test: vistir's fixed-step RK4 two-body + J2 propagation against scipy's
//! `solve_ivp` (DOP853, rtol 1e-13, atol 1e-9) from the same initial state
//! (`reference/twobody_j2.py`).
//!
//! Measured after one orbit (5,553.5 s): |Δr| = 9.4e-7 m, |Δv| = 1.2e-9 m/s (paper orbit, J2);
//! 4.4e-6 m, 4.0e-9 m/s (eccentric polar, J2); 8.3e-7 m, 8.1e-10 m/s (two-body). The issue asks
//! for ≤ 1 mm; the bounds below are set at about twice the worst measured. Most of what remains is
//! scipy's own error (rtol 1e-13 on 7e6 m is 7e-7 m per step budget); RK4 at 0.1 s contributes
//! ~1e-8 m of truncation. A failure therefore means the force models disagree, not the solvers.

mod common;

use vistir::orbit::{
    EciState, ForceModel, J2_EARTH, MU_EARTH, OrbitPropagator, R_EARTH, orbital_period,
};

const POSITION_TOL_M: f64 = 1e-5;
const VELOCITY_TOL_M_S: f64 = 1e-8;

fn compare(name: &str, start: EciState, force: ForceModel) {
    let step = 0.1;
    let steps = (orbital_period(6_778_000.0) / step).round() as usize;
    let t_end = steps as f64 * step;
    let ours = OrbitPropagator::new(force, step).propagate(&start, steps);
    let j2 = if force == ForceModel::TwoBodyJ2 {
        J2_EARTH
    } else {
        0.0
    };
    let input = serde_json::json!({
        "mu": MU_EARTH, "j2": j2, "r_earth": R_EARTH,
        "state": start.to_vector().as_slice(), "t_end": t_end, "t_eval": [t_end],
    });
    let out = common::require_reference!("twobody_j2.py", input);
    let s: Vec<f64> = out["states"][0]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_f64().unwrap())
        .collect();
    let dr = (ours.r - nalgebra::Vector3::new(s[0], s[1], s[2])).norm();
    let dv = (ours.v - nalgebra::Vector3::new(s[3], s[4], s[5])).norm();
    eprintln!(
        "{name}: |Δr| = {dr:.3e} m, |Δv| = {dv:.3e} m/s after {t_end} s (scipy {} {})",
        out["version"], out["method"]
    );
    assert!(dr < POSITION_TOL_M, "{name}: position differs by {dr} m");
    assert!(
        dv < VELOCITY_TOL_M_S,
        "{name}: velocity differs by {dv} m/s"
    );
}

#[test]
fn j2_circular_paper_orbit_matches_scipy() {
    compare(
        "paper orbit, J2",
        EciState::circular(6_778_000.0, 51.6f64.to_radians(), 0.0, 0.0),
        ForceModel::TwoBodyJ2,
    );
}

#[test]
fn j2_eccentric_orbit_matches_scipy() {
    let mut s = EciState::circular(6_778_000.0, 97.0f64.to_radians(), 1.0, 0.5);
    s.v *= 1.03;
    s.v.z += 40.0;
    compare("eccentric polar, J2", s, ForceModel::TwoBodyJ2);
}

#[test]
fn two_body_matches_scipy() {
    compare(
        "paper orbit, two-body",
        EciState::circular(6_778_000.0, 51.6f64.to_radians(), 0.0, 0.0),
        ForceModel::TwoBody,
    );
}
