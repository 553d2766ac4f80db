//! Orbit checks with analytic answers: numerical relative motion against HCW, and the eclipse
//! fraction against its closed form.

use vistir::orbit::{
    EciState, ForceModel, OrbitPropagator, R_EARTH, ShadowModel, analytic_eclipse_fraction,
    lit_fraction, orbital_period,
    sun::{sun_direction, sun_position},
};
use vistir::scenario::{ForceModelName, InitialState, Scenario, generate_truth};

/// Largest Hill-frame distance between the numerically propagated inspector and the HCW closed
/// form over three full orbits of the 15 m scenario.
fn hcw_vs_numerical(force: ForceModelName, start: InitialState) -> f64 {
    let mut s = Scenario::builtin("15m-range").unwrap();
    s.target_orbit.force_model = force;
    s.relative_orbit.initial_state = start;
    s.duration_s = (3.0 * orbital_period(s.semi_major_axis_m()) / 10.0).floor() * 10.0;
    let n = s.mean_motion();
    let hcw = s.relative_orbit.hcw();
    let truth = generate_truth(&s, |_| {}).unwrap();
    truth
        .frames
        .iter()
        .map(|f| (f.hill_position.raw() - hcw.state(n, f.t).0).norm())
        .fold(0.0, f64::max)
}

/// Measured (15 m scenario, three orbits, worst Hill-frame distance):
/// * 1.015 m — J2, raw HCW start: J2's differential pull drifts it 0.34 m along-track per orbit;
/// * 0.295 m — J2, fitted start: what remains is J2 shifting the in-plane and cross-track
///   frequencies apart, which no initial state removes;
/// * 4.7e-4 m — point-mass gravity, raw HCW start: HCW's linearisation error (~ρ²/a).
#[test]
fn numerical_relative_motion_stays_close_to_hcw() {
    const RAW_J2_MAX_M: f64 = 1.1;
    const FITTED_J2_MAX_M: f64 = 0.35;
    const KEPLER_MAX_M: f64 = 6e-4;
    let raw = hcw_vs_numerical(ForceModelName::TwoBodyJ2, InitialState::Hcw);
    let fitted = hcw_vs_numerical(ForceModelName::TwoBodyJ2, InitialState::Fitted);
    let kepler = hcw_vs_numerical(ForceModelName::TwoBody, InitialState::Hcw);
    eprintln!(
        "15 m scenario, 3 orbits: |numerical − HCW| max = {raw:.4} m (J2, HCW start), {fitted:.4} m (J2, fitted start), {kepler:.3e} m (two-body)"
    );
    assert!(raw < RAW_J2_MAX_M, "J2, HCW start: {raw} m");
    assert!(fitted < FITTED_J2_MAX_M, "J2, fitted start: {fitted} m");
    assert!(kepler < KEPLER_MAX_M, "two-body: {kepler} m");
    assert!(fitted < 0.5 * raw, "the fit must improve on the raw start");
    assert!(
        kepler < 0.01 * fitted,
        "J2 must dominate the difference (else J2 is not in effect)"
    );
}

/// Time fraction in shadow over one numerically propagated orbit.
fn measured_eclipse_fraction(model: ShadowModel, beta_deg: f64) -> f64 {
    let a = 6_778_000.0;
    let inc = 51.6f64.to_radians();
    let sun = sun_position(&sun_direction(inc, 0.0, beta_deg.to_radians(), 0.0));
    let step = 0.1;
    let steps = (orbital_period(a) / step).round() as usize;
    let prop = OrbitPropagator::new(ForceModel::TwoBody, step);
    let states = prop.trajectory(&EciState::circular(a, inc, 0.0, 0.0), steps - 1);
    states
        .iter()
        .map(|s| 1.0 - lit_fraction(model, &s.r, &sun))
        .sum::<f64>()
        / states.len() as f64
}

/// Measured: |Δ| ≤ 1e-5 of the period (cylindrical; the 0.1 s sampling quantises to 1.8e-5)
/// and ≤ 5e-5 (conical: a narrower umbra plus a penumbra counted by its lit fraction). The
/// issue asks for 0.5 %; the bound is set at 2e-4, four times the worst measured.
#[test]
fn eclipse_fraction_matches_the_closed_form() {
    const ECLIPSE_FRACTION_TOL: f64 = 2e-4;
    for beta in [0.0, 30.0, 60.0, 69.0, 75.0] {
        let f = analytic_eclipse_fraction(6_778_000.0 - R_EARTH, f64::to_radians(beta));
        for model in [ShadowModel::Cylindrical, ShadowModel::Conical] {
            let m = measured_eclipse_fraction(model, beta);
            eprintln!("β = {beta}°, {model:?}: measured {m:.5}, analytic {f:.5}");
            assert!(
                (m - f).abs() < ECLIPSE_FRACTION_TOL,
                "β = {beta}, {model:?}: {m} vs {f}"
            );
        }
    }
}

/// The paper: "approximately 40 % of each scenario has the Sun eclipsed by Earth".
#[test]
fn paper_scenario_is_about_forty_percent_eclipsed() {
    let s = Scenario::builtin("15m-range").unwrap();
    let truth = generate_truth(&s, |_| {}).unwrap();
    let dark =
        1.0 - truth.frames.iter().map(|f| f.lit_fraction).sum::<f64>() / truth.frames.len() as f64;
    eprintln!("15m-range: {:.1} % of frames eclipsed", 100.0 * dark);
    assert!((dark - 0.39).abs() < 0.02, "{dark}");
}
