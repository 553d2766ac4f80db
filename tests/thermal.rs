//! The lumped-node thermal model against closed forms (a flat plate, pure conduction), its own
//! invariants (energy, periodicity, step convergence), the time constants of a CloudSat-like
//! bus and arrays through the 15 m scenario's eclipses, the emission texture's statistics, and
//! its input validation.
//!
//! Measured values are printed (`--nocapture`) and each tolerance is a named constant just
//! above what was measured, with the measurement in its comment.

use std::sync::OnceLock;

use nalgebra::Vector3;
use proptest::prelude::*;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use vistir::frames::{Target, Vector3 as TypedVector3};
use vistir::orbit::orbital_period;
use vistir::render::earth::{DEFAULT_RINGS, EarthLight, EarthParams};
use vistir::render::{
    EmissionTexture, Link, Material, Mesh, Part, TargetModel, ThermalOptics, VisOptics,
};
use vistir::report::plots::{SecondaryAxis, Series, plot_series};
use vistir::scenario::{Scenario, TruthSeries, generate_truth};
use vistir::thermal::{
    EmissionField, HeatInputs, STEFAN_BOLTZMANN_W_M2_K4, T_SPACE_K, ThermalEnv, ThermalError,
    ThermalHistory, ThermalModel, ThermalParams, scenario_heat_inputs, scenario_temperatures,
};

// ---------------------------------------------------------------------------------------------
// Building test targets.

fn material(name: &str, absorptivity: f64, emissivity: f64) -> Material {
    Material {
        name: name.into(),
        vis: VisOptics {
            diffuse: 0.5,
            specular: 0.0,
            roughness: 0.5,
        },
        thermal: ThermalOptics {
            absorptivity,
            emissivity,
        },
    }
}

fn part(name: &str, heat_capacity_j_per_k: f64, internal_power_w: f64) -> Part {
    Part {
        name: name.into(),
        heat_capacity_j_per_k,
        internal_power_w,
    }
}

/// A closed box: `centre`, right-handed orthonormal `axes`, half sizes along them, and one
/// material per face in the order +a₀, −a₀, +a₁, −a₁, +a₂, −a₂. Every face is one quad wound
/// counter-clockwise seen from outside.
fn push_box(
    mesh: &mut Mesh,
    centre: Vector3<f64>,
    axes: [Vector3<f64>; 3],
    half: [f64; 3],
    materials: [u16; 6],
    part: u16,
) {
    for (face, &m) in materials.iter().enumerate() {
        let i = face / 2;
        let sign = if face % 2 == 0 { 1.0 } else { -1.0 };
        // Tangents (u, v) with u × v along the face's outward normal.
        let (j, k) = if sign > 0.0 {
            ((i + 1) % 3, (i + 2) % 3)
        } else {
            ((i + 2) % 3, (i + 1) % 3)
        };
        let c = centre + sign * half[i] * axes[i];
        let (u, v) = (half[j] * axes[j], half[k] * axes[k]);
        let q = [c - u - v, c + u - v, c + u + v, c - u + v].map(|p| mesh.push_vertex(p));
        mesh.push_quad(q, m, part);
    }
}

fn identity_axes() -> [Vector3<f64>; 3] {
    [Vector3::x(), Vector3::y(), Vector3::z()]
}

fn no_texture() -> EmissionTexture {
    EmissionTexture {
        amplitude_k: 0.0,
        scale_m: 1.0,
    }
}

/// A 1 m² plate of 2 mm facing +x, radiating and absorbing only from its front.
fn single_sided_plate(absorptivity: f64, emissivity: f64, heat_capacity: f64) -> TargetModel {
    let mut mesh = Mesh::default();
    push_box(
        &mut mesh,
        Vector3::zeros(),
        identity_axes(),
        [0.001, 0.5, 0.5],
        [0, 1, 1, 1, 1, 1],
        0,
    );
    TargetModel {
        name: "plate".into(),
        mesh,
        materials: vec![
            material("front", absorptivity, emissivity),
            material("inert", 0.0, 0.0),
        ],
        parts: vec![part("plate", heat_capacity, 0.0)],
        links: vec![],
        emission_texture: no_texture(),
    }
}

fn sun_env(sun: Vector3<f64>, earth: Option<EarthLight>) -> ThermalEnv {
    ThermalEnv {
        sun_target: TypedVector3::<Target>::from_raw(sun.normalize()),
        solar_w_m2: EarthParams::default().solar_constant_w_m2,
        lit_fraction: 1.0,
        earth,
    }
}

/// Constant inputs from `env` over `[0, span_s]`, one sample every `every_s`.
fn constant_inputs(
    model: &ThermalModel,
    env: &ThermalEnv,
    span_s: f64,
    every_s: f64,
) -> HeatInputs {
    let mut q = vec![0.0; model.nodes().len()];
    model.external_heat_w(env, &mut q);
    let mut inputs = HeatInputs::new(q.len());
    let n = (span_s / every_s).round() as usize;
    for k in 0..=n {
        inputs.push(k as f64 * every_s, &q).unwrap();
    }
    inputs
}

fn last(history: &ThermalHistory, node: usize) -> f64 {
    history.temperature(history.len() - 1, node)
}

// ---------------------------------------------------------------------------------------------
// 1. Flat plate.

/// The requirement on the flat plate's steady state, K.
const PLATE_REQUIREMENT_K: f64 = 0.1;
/// What the integrator and the Newton steady state actually reach, K (measured 3.5e-12 K after
/// 40 time constants at 80°, 0 for Newton).
const PLATE_TOL_K: f64 = 1e-10;

#[test]
fn flat_plate_reaches_the_radiative_equilibrium_at_normal_and_oblique_sun() {
    let (alpha, eps) = (0.9, 0.8);
    let model = ThermalModel::from_target(&single_sided_plate(alpha, eps, 2000.0)).unwrap();
    let s = EarthParams::default().solar_constant_w_m2;
    let params = ThermalParams::default();
    for angle_deg in [0.0f64, 60.0, 80.0] {
        let a = angle_deg.to_radians();
        let env = sun_env(Vector3::new(a.cos(), a.sin(), 0.0), None);
        // α S cos θ = ε σ (T⁴ − T_space⁴).
        let want =
            (alpha * s * a.cos() / (eps * STEFAN_BOLTZMANN_W_M2_K4) + T_SPACE_K.powi(4)).powf(0.25);
        let tau = 2000.0 / (4.0 * eps * STEFAN_BOLTZMANN_W_M2_K4 * want.powi(3));
        let inputs = constant_inputs(&model, &env, 40.0 * tau, 10.0);
        let history = model.propagate(&inputs, &[250.0], &params).unwrap();
        let integrated = last(&history, 0);
        let steady = model.steady_state(inputs.sample(0)).unwrap()[0];
        println!(
            "plate at {angle_deg}°: closed form {want:.6} K, integrated {:+.2e} K, Newton {:+.2e} K (τ {tau:.0} s)",
            integrated - want,
            steady - want
        );
        assert!((integrated - want).abs() < PLATE_TOL_K.min(PLATE_REQUIREMENT_K));
        assert!((steady - want).abs() < PLATE_TOL_K);
    }
}

/// Earth IR is absorbed with ε: a plate facing the Earth at night settles where
/// `ε E_IR = ε σ T⁴`, whatever ε (measured 2.8e-14 K).
const NIGHT_PLATE_TOL_K: f64 = 1e-12;

#[test]
fn night_plate_facing_the_earth_sees_only_its_ir() {
    let params = EarthParams::default();
    let r = vistir::orbit::R_EARTH + 400e3;
    // Earth along +x from the plate, the Sun behind the Earth: the plate sees only the night
    // side (no albedo) and is in umbra (no direct Sun).
    let light = EarthLight::new(&Vector3::x(), &Vector3::x(), r, &params, DEFAULT_RINGS);
    let e_ir = light.irradiance(&Vector3::x()).ir_w_m2;
    for eps in [0.2, 0.9] {
        let model = ThermalModel::from_target(&single_sided_plate(0.5, eps, 500.0)).unwrap();
        let mut env = sun_env(Vector3::x(), Some(light.clone()));
        env.lit_fraction = 0.0;
        let mut q = [0.0];
        model.external_heat_w(&env, &mut q);
        let t = model.steady_state(&q).unwrap()[0];
        let want = (e_ir / STEFAN_BOLTZMANN_W_M2_K4 + T_SPACE_K.powi(4)).powf(0.25);
        println!(
            "night plate ε = {eps}: E_IR {e_ir:.2} W/m², T {t:.4} K ({:+.1e})",
            t - want
        );
        assert!((t - want).abs() < NIGHT_PLATE_TOL_K);
    }
}

// ---------------------------------------------------------------------------------------------
// 2. Conduction and energy.

fn two_cubes(optics: (f64, f64), c: [f64; 2], g: f64, power: [f64; 2]) -> TargetModel {
    let mut mesh = Mesh::default();
    for (i, x) in [-1.0, 1.0].into_iter().enumerate() {
        push_box(
            &mut mesh,
            Vector3::new(x, 0.0, 0.0),
            identity_axes(),
            [0.25; 3],
            [0; 6],
            i as u16,
        );
    }
    TargetModel {
        name: "two cubes".into(),
        mesh,
        materials: vec![material("paint", optics.0, optics.1)],
        parts: vec![part("hot", c[0], power[0]), part("cold", c[1], power[1])],
        links: vec![Link {
            a: 0,
            b: 1,
            conductance_w_per_k: g,
        }],
        emission_texture: no_texture(),
    }
}

/// Pure conduction against `ΔT(t) = ΔT₀ exp(−G (1/C₁ + 1/C₂) t)`, ΔT₀ = 200 K over 2000 s at
/// the default 10 s step, h/τ = 0.067: RK4's truncation error (measured 1.28e-5 K).
const CONDUCTION_TOL_K: f64 = 2e-5;
/// `Σ C T` changes by exactly the integral of absorbed − emitted power, relative to the
/// integral of the emitted power (measured 1.3e-14: links cancel exactly and RK4's weights
/// integrate the linear inputs exactly, so only rounding and Simpson's error remain).
const ENERGY_TOL_REL: f64 = 1e-12;

#[test]
fn conduction_matches_its_closed_form_and_energy_is_conserved() {
    let (c1, c2, g) = (1000.0, 3000.0, 5.0);
    let model = ThermalModel::from_target(&two_cubes((0.0, 0.0), [c1, c2], g, [0.0; 2])).unwrap();
    let inputs = constant_inputs(&model, &sun_env(Vector3::x(), None), 2000.0, 10.0);
    let history = model
        .propagate(&inputs, &[400.0, 200.0], &ThermalParams::default())
        .unwrap();
    let rate = g * (1.0 / c1 + 1.0 / c2);
    let mut worst = 0.0f64;
    for k in 0..history.len() {
        let (t1, t2) = (history.temperature(k, 0), history.temperature(k, 1));
        let want = 200.0 * (-rate * history.times_s()[k]).exp();
        let mean = (c1 * t1 + c2 * t2) / (c1 + c2);
        worst = worst.max((t1 - t2 - want).abs()).max((mean - 250.0).abs());
    }
    println!(
        "conduction: worst error {worst:.2e} K (step {} s)",
        history.step_s()
    );
    assert!(worst < CONDUCTION_TOL_K);

    // Radiating, sunlit on one side with a varying Sun, dissipating, linked: Σ C ΔT against
    // ∫ (absorbed + P − emitted) dt, the inputs sampled every second (exactly linear between
    // samples, so the trapezoid rule is exact for them) and the emission by Simpson's rule.
    let model =
        ThermalModel::from_target(&two_cubes((0.6, 0.8), [4000.0, 9000.0], 2.0, [30.0, 0.0]))
            .unwrap();
    let mut inputs = HeatInputs::new(2);
    let mut q = [0.0; 2];
    let span = 6000;
    for k in 0..=span {
        let t = k as f64;
        let mut env = sun_env(Vector3::new(1.0, 0.3, 0.1), None);
        env.lit_fraction = 0.5 + 0.5 * (t / 700.0).sin();
        model.external_heat_w(&env, &mut q);
        inputs.push(t, &q).unwrap();
    }
    let history = model
        .propagate(&inputs, &[280.0, 240.0], &ThermalParams::default())
        .unwrap();
    let caps: Vec<f64> = model
        .nodes()
        .iter()
        .map(|n| n.heat_capacity_j_per_k)
        .collect();
    let power: f64 = model.nodes().iter().map(|n| n.internal_power_w).sum();
    let stored = |k: usize| -> f64 { (0..2).map(|i| caps[i] * history.temperature(k, i)).sum() };
    let emitted = |k: usize| -> f64 {
        let mut e = [0.0; 2];
        model.emitted_w(history.temperatures(k), &mut e);
        e.iter().sum()
    };
    let absorbed = |k: usize| -> f64 { inputs.sample(k).iter().sum::<f64>() + power };
    let (mut gained, mut lost) = (0.0, 0.0);
    for k in 1..=span {
        gained += 0.5 * (absorbed(k - 1) + absorbed(k));
    }
    for k in (0..span).step_by(2) {
        lost += (emitted(k) + 4.0 * emitted(k + 1) + emitted(k + 2)) / 3.0;
    }
    let change = stored(span) - stored(0);
    let rel = (change - (gained - lost)).abs() / lost;
    println!(
        "energy: Σ C ΔT {change:.6e} J, ∫ in − out {:.6e} J (emitted {lost:.3e} J), rel {rel:.1e}",
        gained - lost
    );
    assert!(rel < ENERGY_TOL_REL);
}

// ---------------------------------------------------------------------------------------------
// 3–4. A CloudSat-like target through the 15 m scenario.

/// Bus 2.54 × 2.03 × 2.29 m under MLI, which as one node radiates with the blanket's effective
/// emittance ε* = 0.02 and lets α = 0.05 of the sunlight through, with a 1.1 m² silver FEP
/// radiator on +z, C = 2e5 J/K behind the blankets and 400 W inside; two 1.3 × 3 m wings
/// (GaAs front facing the Sun along +x, white-painted back), 2.5 kg/m² × 900 J/(kg·K), each on
/// a 0.5 W/K hinge. The scenario's target is inertial with the Sun fixed along body +x.
fn cloudsat_like() -> TargetModel {
    let materials = vec![
        material("MLI blanket (effective)", 0.05, 0.02),
        material("silver FEP radiator", 0.08, 0.78),
        material("GaAs cells", 0.88, 0.80),
        material("white paint", 0.20, 0.85),
        material("inert", 0.0, 0.0),
    ];
    let mut mesh = Mesh::default();
    let axes = identity_axes();
    let bus = [1.27, 1.015, 1.145];
    push_box(&mut mesh, Vector3::zeros(), axes, bus, [0; 6], 0);
    // The radiator sits on the bus's +z blanket (same node).
    push_box(
        &mut mesh,
        Vector3::new(0.0, 0.0, bus[2] + 0.005),
        axes,
        [0.5, 0.55, 0.005],
        [4, 4, 4, 4, 1, 4],
        0,
    );
    let (w, h, thick) = (1.3, 3.0, 0.02);
    let area = w * h;
    for (wing, side) in [1.0, -1.0].into_iter().enumerate() {
        let centre = Vector3::new(0.0, side * (bus[1] + 0.3 + h / 2.0), 0.0);
        push_box(
            &mut mesh,
            centre,
            axes,
            [thick / 2.0, h / 2.0, w / 2.0],
            [2, 3, 3, 3, 3, 3],
            1 + wing as u16,
        );
    }
    let wing_c = 2.5 * 900.0 * area;
    TargetModel {
        name: "cloudsat-like".into(),
        mesh,
        materials,
        parts: vec![
            part("bus", 2e5, 400.0),
            part("wing +y", wing_c, 0.0),
            part("wing -y", wing_c, 0.0),
        ],
        links: vec![
            Link {
                a: 0,
                b: 1,
                conductance_w_per_k: 0.5,
            },
            Link {
                a: 0,
                b: 2,
                conductance_w_per_k: 0.5,
            },
        ],
        emission_texture: EmissionTexture {
            amplitude_k: 1.5,
            scale_m: 0.4,
        },
    }
}

fn scenario_truth() -> &'static (Scenario, TruthSeries) {
    static TRUTH: OnceLock<(Scenario, TruthSeries)> = OnceLock::new();
    TRUTH.get_or_init(|| {
        let s = Scenario::builtin("15m-range").unwrap();
        let truth = generate_truth(&s, |_| {}).unwrap();
        (s, truth)
    })
}

/// The last fully lit frame before the first eclipse of `truth`, and the frame 10 min later.
fn first_eclipse_window(truth: &TruthSeries) -> (usize, usize) {
    let lit = |k: usize| truth.frames[k].lit_fraction;
    let entry = (1..truth.frames.len())
        .find(|&k| lit(k - 1) >= 0.5 && lit(k) < 0.5)
        .expect("the 15 m scenario has an eclipse");
    let start = (0..entry).rev().find(|&k| lit(k) > 0.999).unwrap();
    (start, start + 60)
}

/// Plots the temperatures of `nodes` (label, node, colour) over the run, with the lit fraction
/// on the right axis, into `target/tmp/thermal/<stem>.{png,svg}`, and prints the path.
fn plot_nodes(
    stem: &str,
    title: &str,
    history: &ThermalHistory,
    truth: &TruthSeries,
    nodes: &[(&str, usize, plotters::style::RGBColor)],
) {
    let dir = std::path::Path::new(env!("CARGO_TARGET_TMPDIR")).join("thermal");
    std::fs::create_dir_all(&dir).unwrap();
    let points: Vec<Vec<(f64, f64)>> = nodes
        .iter()
        .map(|&(_, n, _)| {
            history
                .node_series(n)
                .into_iter()
                .map(|(t, v)| (t / 3600.0, v))
                .collect()
        })
        .collect();
    let series: Vec<Series> = nodes
        .iter()
        .zip(&points)
        .map(|(&(label, _, color), points)| Series {
            label,
            points,
            color,
        })
        .collect();
    let lit: Vec<(f64, f64)> = truth
        .frames
        .iter()
        .map(|f| (f.t / 3600.0, f.lit_fraction))
        .collect();
    let stem = dir.join(stem);
    plot_series(
        &stem,
        title,
        "time (h)",
        "temperature (K)",
        &series,
        Some(&SecondaryAxis {
            label: "lit fraction",
            range: 0.0..1.05,
            series: &[Series {
                label: "lit fraction",
                points: &lit,
                color: plotters::style::RGBColor(120, 120, 120),
            }],
        }),
    )
    .unwrap();
    println!("plot: {}.png / .svg", stem.display());
}

fn scenario_history() -> &'static ThermalHistory {
    static HISTORY: OnceLock<ThermalHistory> = OnceLock::new();
    HISTORY.get_or_init(|| {
        let (s, truth) = scenario_truth();
        let model = ThermalModel::from_target(&cloudsat_like()).unwrap();
        let start = std::time::Instant::now();
        let history = scenario_temperatures(
            s,
            truth,
            &model,
            &EarthParams::default(),
            &ThermalParams::default(),
        )
        .unwrap();
        let facets: usize = model.nodes().iter().map(|n| n.facets.len()).sum();
        println!(
            "scenario_temperatures: {} frames × {} nodes ({facets} facets) in {:.3} s (step {:.2} s, spin-up {:?})",
            history.len(),
            history.node_names().len(),
            start.elapsed().as_secs_f64(),
            history.step_s(),
            history
                .spin_up()
                .map(|s| (s.orbits, s.residual_k, s.contraction)),
        );
        history
    })
}

/// Wings cool by more than this over the first 10 min of eclipse, K (measured 107.7 K, from
/// 342.3 K).
const WING_MIN_ECLIPSE_DROP_K: f64 = 100.0;
/// The bus changes by less than this over the same 10 min, K (measured −0.90 K).
const BUS_MAX_ECLIPSE_CHANGE_K: f64 = 1.0;
/// The wings' cooling rate at eclipse entry is at least this many times the bus's (measured
/// 385×: −0.391 K/s against −1.02e-3 K/s).
const MIN_RATE_RATIO: f64 = 300.0;

#[test]
fn arrays_cool_fast_and_the_bus_slowly_across_eclipse() {
    let (_, truth) = scenario_truth();
    let history = scenario_history();
    let model = ThermalModel::from_target(&cloudsat_like()).unwrap();
    let (bus, wing) = (
        model.node_index("bus").unwrap(),
        model.node_index("wing +y").unwrap(),
    );
    let (start, later) = first_eclipse_window(truth);
    let dt = truth.frames[later].t - truth.frames[start].t;
    let change = |node: usize| history.temperature(later, node) - history.temperature(start, node);
    let rate = |node: usize| {
        (history.temperature(start + 6, node) - history.temperature(start, node))
            / (truth.frames[start + 6].t - truth.frames[start].t)
    };
    let (wing_drop, bus_change) = (-change(wing), change(bus));
    let ratio = rate(wing) / rate(bus);
    println!(
        "eclipse at t = {:.0} s: over {dt:.0} s the wing cools {wing_drop:.1} K (from {:.1} K), the bus changes {bus_change:+.2} K (from {:.2} K); \
         rates over the first minute: wing {:.3} K/s, bus {:.2e} K/s (ratio {ratio:.0})",
        truth.frames[start].t,
        history.temperature(start, wing),
        history.temperature(start, bus),
        rate(wing),
        rate(bus),
    );
    let range = |node: usize| {
        let s = history.node_series(node);
        let lo = s.iter().map(|p| p.1).fold(f64::INFINITY, f64::min);
        let hi = s.iter().map(|p| p.1).fold(f64::NEG_INFINITY, f64::max);
        (lo, hi)
    };
    println!(
        "ranges over the run: bus {:.1?} K, wing {:.1?} K",
        range(bus),
        range(wing)
    );
    assert!(wing_drop > WING_MIN_ECLIPSE_DROP_K);
    assert!(bus_change.abs() < BUS_MAX_ECLIPSE_CHANGE_K);
    assert!(ratio > MIN_RATE_RATIO);
    // Both wings see the same Sun and Earth: they agree closely (the scenario is symmetric up
    // to the Earth's small out-of-plane component).
    let other = model.node_index("wing -y").unwrap();
    let asym = (0..history.len())
        .map(|k| (history.temperature(k, wing) - history.temperature(k, other)).abs())
        .fold(0.0, f64::max);
    println!("wing asymmetry: {asym:.3} K");

    plot_nodes(
        "cloudsat_like_15m_range_temperatures",
        "CloudSat-like target, 15 m range scenario",
        history,
        truth,
        &[
            (
                "bus (C = 2e5 J/K, MLI)",
                bus,
                plotters::style::RGBColor(200, 40, 40),
            ),
            (
                "wing +y (2.5 kg/m²)",
                wing,
                plotters::style::RGBColor(30, 90, 200),
            ),
        ],
    );
}

/// A quarter of the default step changes no temperature by more than this, K (measured 1.26e-6 K,
/// 4.69 s against 1.17 s).
const STEP_CONVERGENCE_TOL_K: f64 = 2e-6;

#[test]
fn default_step_is_converged() {
    let (s, truth) = scenario_truth();
    let model = ThermalModel::from_target(&cloudsat_like()).unwrap();
    let params = ThermalParams::default();
    let inputs = scenario_heat_inputs(s, truth, &model, &EarthParams::default(), &params).unwrap();
    let history = scenario_history();
    let start = history.temperatures(0).to_vec();
    let fine_params = ThermalParams {
        max_step_s: params.max_step_s / 4.0,
        step_per_time_constant: params.step_per_time_constant / 4.0,
        ..params.clone()
    };
    let fine = model.propagate(&inputs, &start, &fine_params).unwrap();
    let worst = (0..fine.len())
        .flat_map(|k| (0..3).map(move |i| (k, i)))
        .map(|(k, i)| (fine.temperature(k, i) - history.temperature(k, i)).abs())
        .fold(0.0, f64::max);
    println!(
        "step {:.2} s vs {:.2} s: worst difference {worst:.2e} K",
        history.step_s(),
        fine.step_s()
    );
    assert!(worst < STEP_CONVERGENCE_TOL_K);
}

#[test]
fn spin_up_reaches_the_periodic_state() {
    let (s, truth) = scenario_truth();
    let model = ThermalModel::from_target(&cloudsat_like()).unwrap();
    let params = ThermalParams::default();
    let inputs = scenario_heat_inputs(s, truth, &model, &EarthParams::default(), &params).unwrap();
    let period = orbital_period(s.semi_major_axis_m());
    let orbit = inputs.first_period(period).unwrap();
    let spin = model.periodic_state(&orbit, &params).unwrap();
    assert_eq!(Some(&spin), scenario_history().spin_up());
    assert_eq!(spin.temperatures_k, scenario_history().temperatures(0));
    // One more orbit from the spin-up state comes back within the tolerance…
    let again = model
        .propagate(&orbit, &spin.temperatures_k, &params)
        .unwrap();
    let drift = (0..3)
        .map(|i| (last(&again, i) - spin.temperatures_k[i]).abs())
        .fold(0.0, f64::max);
    // …and so do 150 more (the truly periodic state, not just a slow drift).
    let mut long = spin.temperatures_k.clone();
    for _ in 0..150 {
        long = again_state(&model, &orbit, &long, &params);
    }
    let distance = (0..3)
        .map(|i| (long[i] - spin.temperatures_k[i]).abs())
        .fold(0.0, f64::max);
    println!(
        "spin-up: {} orbits of {period:.1} s, last residual {:.2e} K, contraction {:.3}; T(P) − T(0) next orbit {drift:.2e} K, distance to the state 150 orbits on {distance:.2e} K; T(0) = {:.2?} K",
        spin.orbits, spin.residual_k, spin.contraction, spin.temperatures_k
    );
    assert!(drift < params.spin_up_tolerance_k);
    assert!(distance < params.spin_up_tolerance_k);
    // A truth shorter than one orbit cannot be spun up.
    let short = inputs.first_period(inputs.span_s() + 1.0);
    assert!(matches!(short, Err(ThermalError::ShorterThanOrbit { .. })));
}

fn again_state(
    model: &ThermalModel,
    orbit: &HeatInputs,
    start: &[f64],
    params: &ThermalParams,
) -> Vec<f64> {
    let h = model.propagate(orbit, start, params).unwrap();
    h.temperatures(h.len() - 1).to_vec()
}

#[test]
fn scenario_temperatures_are_deterministic() {
    let (s, truth) = scenario_truth();
    let model = ThermalModel::from_target(&cloudsat_like()).unwrap();
    let again = scenario_temperatures(
        s,
        truth,
        &model,
        &EarthParams::default(),
        &ThermalParams::default(),
    )
    .unwrap();
    assert_eq!(&again, scenario_history());
}

// ---------------------------------------------------------------------------------------------
// Grouping triangles by normal.

/// A crinkled blanket (a 40 × 40 grid of 2.5 cm quads, vertices displaced by up to ±5 mm so
/// normals spread over ±20°) grouped into
/// facets absorbs what its triangles absorb one by one, relative to the total (measured 1.5e-4,
/// 3,200 triangles in 41 facets).
const FACET_TOL_REL: f64 = 2e-4;

#[test]
fn grouped_facets_absorb_what_the_triangles_absorb() {
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    let mut mesh = Mesh::default();
    let n = 40;
    let mut grid = vec![vec![0u32; n + 1]; n + 1];
    for (i, row) in grid.iter_mut().enumerate() {
        for (j, v) in row.iter_mut().enumerate() {
            let p = Vector3::new(
                0.01 * (rng.random::<f64>() - 0.5),
                i as f64 / n as f64 - 0.5,
                j as f64 / n as f64 - 0.5,
            );
            *v = mesh.push_vertex(p);
        }
    }
    for i in 0..n {
        for j in 0..n {
            mesh.push_quad(
                [
                    grid[i][j],
                    grid[i + 1][j],
                    grid[i + 1][j + 1],
                    grid[i][j + 1],
                ],
                0,
                0,
            );
        }
    }
    let target = TargetModel {
        name: "blanket".into(),
        mesh,
        materials: vec![material("Kapton MLI", 0.40, 0.63)],
        parts: vec![part("blanket", 100.0, 0.0)],
        links: vec![],
        emission_texture: no_texture(),
    };
    let model = ThermalModel::from_target(&target).unwrap();
    let r = vistir::orbit::R_EARTH + 400e3;
    let sun = Vector3::new(0.8, 0.5, 0.3).normalize();
    let earth_dir = Vector3::new(0.3, -0.2, -0.93).normalize();
    let light = EarthLight::new(&earth_dir, &sun, r, &EarthParams::default(), DEFAULT_RINGS);
    let env = sun_env(sun, Some(light.clone()));
    let mut q = [0.0];
    model.external_heat_w(&env, &mut q);
    let m = &target.mesh;
    let want: f64 = (0..m.triangles.len())
        .map(|i| {
            let (nrm, a) = (m.normal(i), m.area(i));
            let e = light.irradiance(&nrm);
            a * 0.40 * (env.solar_w_m2 * nrm.dot(&sun).max(0.0) + e.albedo_w_m2)
                + a * 0.63 * e.ir_w_m2
        })
        .sum();
    let rel = (q[0] - want).abs() / want;
    println!(
        "blanket: {} triangles in {} facets, absorbed {:.3} W vs {want:.3} W per triangle (rel {rel:.1e})",
        m.triangles.len(),
        model.nodes()[0].facets.len(),
        q[0]
    );
    assert!(rel < FACET_TOL_REL);
    assert!(model.nodes()[0].facets.len() * 10 < m.triangles.len());
}

// ---------------------------------------------------------------------------------------------
// 5. Emission texture.

/// Sample standard deviation within this fraction of `amplitude_k` (the issue asks for ~20 %;
/// measured 0.56 % over 40,000 points).
const TEXTURE_STD_TOL_REL: f64 = 0.02;
/// Correlation at 2 % of `scale_m` is above this (measured 0.9995).
const TEXTURE_NEAR_CORRELATION: f64 = 0.999;
/// |correlation| at 5 × `scale_m` is below this (measured 0.010; the sampling noise of 40,000
/// pairs is ≈ 0.005).
const TEXTURE_FAR_CORRELATION: f64 = 0.03;
/// Correlation at `scale_m` is 1/e within this (measured 0.356 and 0.369 with two pair sets).
const TEXTURE_SCALE_CORRELATION_TOL: f64 = 0.025;

fn correlation(field: &EmissionField, scale: f64, d: f64, seed: u64) -> f64 {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let (mut sa, mut sb, mut saa, mut sbb, mut sab) = (0.0, 0.0, 0.0, 0.0, 0.0);
    let n = 40_000;
    for _ in 0..n {
        let p = Vector3::from_fn(|_, _| (rng.random::<f64>() - 0.5) * 60.0 * scale);
        let u = Vector3::from_fn(|_, _| rng.random::<f64>() - 0.5).normalize();
        let (a, b) = (field.offset_k(&p), field.offset_k(&(p + d * u)));
        (sa, sb, saa, sbb, sab) = (sa + a, sb + b, saa + a * a, sbb + b * b, sab + a * b);
    }
    let n = n as f64;
    let cov = sab / n - sa * sb / (n * n);
    cov / ((saa / n - (sa / n).powi(2)) * (sbb / n - (sb / n).powi(2))).sqrt()
}

#[test]
fn emission_field_is_seeded_smooth_and_of_the_right_size() {
    let texture = EmissionTexture {
        amplitude_k: 1.5,
        scale_m: 0.4,
    };
    let field = EmissionField::new(&texture, 42).unwrap();
    let same = EmissionField::new(&texture, 42).unwrap();
    let other = EmissionField::new(&texture, 43).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let points: Vec<Vector3<f64>> = (0..40_000)
        .map(|_| Vector3::from_fn(|_, _| (rng.random::<f64>() - 0.5) * 24.0))
        .collect();
    let values: Vec<f64> = points.iter().map(|p| field.offset_k(p)).collect();
    assert!(
        points
            .iter()
            .zip(&values)
            .all(|(p, v)| same.offset_k(p) == *v)
    );
    let differs = points
        .iter()
        .zip(&values)
        .filter(|(p, v)| (other.offset_k(p) - **v).abs() > 1e-3)
        .count();
    let n = values.len() as f64;
    let mean = values.iter().sum::<f64>() / n;
    let std = (values.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / n).sqrt();
    let near = correlation(&field, texture.scale_m, 0.02 * texture.scale_m, 2);
    let at_scale = correlation(&field, texture.scale_m, texture.scale_m, 3);
    let far = correlation(&field, texture.scale_m, 5.0 * texture.scale_m, 4);
    println!(
        "texture: std {std:.4} K for amplitude {} K (mean {mean:+.4}), seeds 42/43 differ at {differs} of {} points; \
         correlation {near:.4} at 0.02ℓ, {at_scale:.3} at ℓ (1/e = 0.368), {far:+.4} at 5ℓ",
        texture.amplitude_k,
        points.len()
    );
    let curve: Vec<String> = [0.1, 0.25, 0.5, 0.75, 1.0, 1.5, 2.0, 3.0]
        .iter()
        .map(|&d| format!("{d}ℓ: {:.3}", correlation(&field, 0.4, d * 0.4, 5)))
        .collect();
    println!("correlation curve: {}", curve.join(", "));
    assert!(differs as f64 > 0.99 * n);
    assert!((std / texture.amplitude_k - 1.0).abs() < TEXTURE_STD_TOL_REL);
    assert!(near > TEXTURE_NEAR_CORRELATION);
    assert!(far.abs() < TEXTURE_FAR_CORRELATION);
    assert!((at_scale - (-1.0f64).exp()).abs() < TEXTURE_SCALE_CORRELATION_TOL);

    // A zero amplitude is a flat field; bad sizes are rejected.
    let flat = EmissionField::new(
        &EmissionTexture {
            amplitude_k: 0.0,
            scale_m: 1.0,
        },
        1,
    )
    .unwrap();
    assert_eq!(flat.offset_k(&Vector3::new(0.3, 0.2, 0.1)), 0.0);
    for bad in [
        EmissionTexture {
            amplitude_k: -1.0,
            scale_m: 1.0,
        },
        EmissionTexture {
            amplitude_k: 1.0,
            scale_m: 0.0,
        },
        EmissionTexture {
            amplitude_k: f64::NAN,
            scale_m: 1.0,
        },
    ] {
        assert!(EmissionField::new(&bad, 1).is_err());
    }
    fn send_sync<T: Send + Sync>() {}
    send_sync::<EmissionField>();

    // Cost per call, best of 5 passes (printed, not asserted: speed lives in benches).
    let mut acc = 0.0;
    let mut ns = f64::INFINITY;
    for _ in 0..5 {
        let start = std::time::Instant::now();
        for p in &points {
            acc += field.offset_k(p);
        }
        ns = ns.min(start.elapsed().as_secs_f64() * 1e9 / n);
    }
    println!("offset_k: {ns:.1} ns per call in this build (checksum {acc:.3})");
}

// ---------------------------------------------------------------------------------------------
// 6. Validation.

#[test]
fn bad_targets_are_rejected_with_the_part_or_link_named() {
    let good = cloudsat_like();
    assert!(ThermalModel::from_target(&good).is_ok());
    let check = |target: TargetModel, needles: &[&str]| {
        let message = ThermalModel::from_target(&target).unwrap_err().to_string();
        println!("{message}");
        for n in needles {
            assert!(message.contains(n), "`{message}` lacks `{n}`");
        }
    };
    let mut t = good.clone();
    t.parts[1].heat_capacity_j_per_k = 0.0;
    check(t, &["wing +y", "heat_capacity_j_per_k"]);
    let mut t = good.clone();
    t.parts[0].internal_power_w = -5.0;
    check(t, &["bus", "internal_power_w"]);
    let mut t = good.clone();
    t.materials[2].thermal.absorptivity = 1.2;
    check(t, &["GaAs cells", "wing +y", "absorptivity"]);
    let mut t = good.clone();
    t.materials[0].thermal.emissivity = -0.1;
    check(t, &["MLI blanket", "bus", "emissivity"]);
    let mut t = good.clone();
    t.links[1].b = 7;
    check(t, &["link #1", "bus", "#7"]);
    let mut t = good.clone();
    t.links[0].conductance_w_per_k = -1.0;
    check(t, &["link #0", "bus", "wing +y", "conductance"]);
    let mut t = good.clone();
    t.links[0].b = 0;
    check(t, &["link #0", "itself"]);
    let mut t = good.clone();
    t.parts.push(part("antenna", 1000.0, 0.0));
    check(t, &["antenna", "no triangles"]);
    let mut t = good.clone();
    t.mesh.triangles[3].part = 9;
    check(t, &["triangle 3", "part index 9"]);
    let mut t = good.clone();
    t.mesh.triangles[0].material = 5;
    check(t, &["triangle 0", "material index 5"]);

    // A node that cannot radiate, alone, has no steady state.
    let cold = ThermalModel::from_target(&single_sided_plate(0.5, 0.0, 100.0)).unwrap();
    let e = cold.steady_state(&[10.0]).unwrap_err().to_string();
    assert!(e.contains("plate"), "{e}");
    // A stiff node (capacity entered in kJ/K as J/K) is named.
    let stiff = ThermalModel::from_target(&single_sided_plate(0.5, 0.9, 1e-3)).unwrap();
    let e = stiff
        .step_bound_s(&ThermalParams::default())
        .unwrap_err()
        .to_string();
    assert!(e.contains("plate"), "{e}");
    // Wrong-length initial states and inputs.
    let model = ThermalModel::from_target(&good).unwrap();
    let inputs = constant_inputs(&model, &sun_env(Vector3::x(), None), 100.0, 10.0);
    assert!(matches!(
        model.propagate(&inputs, &[300.0], &ThermalParams::default()),
        Err(ThermalError::InitialState {
            expected: 3,
            got: 1
        })
    ));
}

#[test]
fn params_parse_every_field_and_reject_bad_values() {
    let text = "max_step_s = 2.5\nstep_per_time_constant = 0.05\nspin_up_tolerance_k = 0.002\nmax_spin_up_orbits = 50\nearth_rings = 12\n";
    let p: ThermalParams = toml::from_str(text).unwrap();
    let d = ThermalParams::default();
    assert_eq!(
        p,
        ThermalParams {
            max_step_s: 2.5,
            step_per_time_constant: 0.05,
            spin_up_tolerance_k: 0.002,
            max_spin_up_orbits: 50,
            earth_rings: 12,
        }
    );
    assert!(p.max_step_s != d.max_step_s && p.earth_rings != d.earth_rings);
    assert!(toml::from_str::<ThermalParams>(&format!("{text}typo = 1\n")).is_err());
    assert!(d.validate().is_ok());
    for bad in [
        ThermalParams {
            max_step_s: 0.0,
            ..d.clone()
        },
        ThermalParams {
            step_per_time_constant: 1.5,
            ..d.clone()
        },
        ThermalParams {
            spin_up_tolerance_k: -1.0,
            ..d.clone()
        },
        ThermalParams {
            max_spin_up_orbits: 0,
            ..d.clone()
        },
        ThermalParams {
            earth_rings: 0,
            ..d.clone()
        },
    ] {
        assert!(matches!(bad.validate(), Err(ThermalError::Params { .. })));
    }
}

// ---------------------------------------------------------------------------------------------
// 7. More sunlight never cools.

proptest! {
    // Seeded, so a run is reproducible; no failure files written into the repository.
    #![proptest_config(ProptestConfig {
        cases: 64,
        rng_algorithm: proptest::test_runner::RngAlgorithm::ChaCha,
        rng_seed: proptest::test_runner::RngSeed::Fixed(11),
        failure_persistence: None,
        ..ProptestConfig::default()
    })]
    #[test]
    fn more_sunlight_never_lowers_the_steady_state(
        alpha in 0.05f64..1.0,
        eps in 0.05f64..1.0,
        g in 0.0f64..20.0,
        power in 0.0f64..200.0,
        lit in 0.0f64..1.0,
        more in 0.0f64..1.0,
        angle in 0.0f64..1.5,
    ) {
        let model =
            ThermalModel::from_target(&two_cubes((alpha, eps), [1000.0, 2000.0], g, [power, 0.0]))
                .unwrap();
        let sun = Vector3::new(angle.cos(), angle.sin(), 0.2);
        let steady = |lit: f64| {
            let mut env = sun_env(sun, None);
            env.lit_fraction = lit;
            let mut q = [0.0; 2];
            model.external_heat_w(&env, &mut q);
            model.steady_state(&q).unwrap()
        };
        let (low, high) = (steady(lit * (1.0 - more)), steady(lit));
        for i in 0..2 {
            prop_assert!(high[i] >= low[i] - 1e-9, "node {i}: {} < {}", high[i], low[i]);
        }
    }
}

/// A heavy core on a weak link (the `two_boxes` fixture with its core at 2e4 J/K behind 0.2 W/K:
/// a time constant of ≈ 18 orbits) contracts by only ρ ≈ 0.95 per orbit; the spin-up's
/// extrapolation of the slow tail must land on the periodic state that brute force reaches after
/// hundreds of orbits. (With the fixture's 1e5 J/K the plain iteration ran out of its 400
/// orbits.)
#[test]
fn slow_nodes_spin_up_to_the_brute_force_periodic_state() {
    let obj =
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/targets/two_boxes.obj");
    let mut target = vistir::render::load_obj(&obj).unwrap();
    target.parts[0].heat_capacity_j_per_k = 2e4;
    let model = ThermalModel::from_target(&target).unwrap();
    let (s, truth) = scenario_truth();
    let params = ThermalParams::default();
    let inputs = scenario_heat_inputs(s, truth, &model, &EarthParams::default(), &params).unwrap();
    let orbit = inputs
        .first_period(orbital_period(s.semi_major_axis_m()))
        .unwrap();
    let spun = model.periodic_state(&orbit, &params).unwrap();
    // Brute force: the orbit repeated from the same start until nothing moves.
    let mut temps = model.steady_state(&orbit.mean()).unwrap();
    for _ in 0..BRUTE_FORCE_ORBITS {
        let h = model.propagate(&orbit, &temps, &params).unwrap();
        temps = h.temperatures(h.len() - 1).to_vec();
    }
    let worst = spun
        .temperatures_k
        .iter()
        .zip(&temps)
        .map(|(a, b)| (a - b).abs())
        .fold(0.0, f64::max);
    println!(
        "slow core: spin-up {} orbits (contraction {:.4}), brute force {BRUTE_FORCE_ORBITS}; worst difference {worst:.2e} K",
        spun.orbits, spun.contraction
    );
    assert!(worst < SLOW_SPIN_UP_TOL_K, "{worst}");
}

/// Measured 2.2e-5 K (the spin-up's own tolerance is 0.01 K).
const SLOW_SPIN_UP_TOL_K: f64 = 1e-4;

/// ≈ 30 time constants of the slow core: e^-30 of the start-up error is left.
const BRUTE_FORCE_ORBITS: usize = 540;

/// The shipped CloudSat-like model (`render::cloudsat`) in the 15m-range scenario: its wings
/// cool fast after the first eclipse entry and its bus core slowly, and the MLI blankets, which
/// hold little heat, cool fast too. Plotted beside the test model's figure.
#[test]
fn the_shipped_model_cools_its_wings_fast_and_its_core_slowly_in_eclipse() {
    let (s, truth) = scenario_truth();
    let model = ThermalModel::from_target(&vistir::render::cloudsat()).unwrap();
    let history = scenario_temperatures(
        s,
        truth,
        &model,
        &EarthParams::default(),
        &ThermalParams::default(),
    )
    .unwrap();
    let node = |name: &str| model.node_index(name).unwrap();
    let (core, wing, mli) = (node("bus_core"), node("wing_py"), node("mli_px"));
    let (start, later) = first_eclipse_window(truth);
    let change = |n: usize| history.temperature(later, n) - history.temperature(start, n);
    println!(
        "shipped model, 10 min into eclipse: wing {:+.1} K (from {:.1}), MLI +x {:+.1} K (from {:.1}), bus core {:+.3} K (from {:.2})",
        change(wing),
        history.temperature(start, wing),
        change(mli),
        history.temperature(start, mli),
        change(core),
        history.temperature(start, core)
    );
    assert!(-change(wing) > SHIPPED_WING_MIN_DROP_K);
    assert!(change(core).abs() < SHIPPED_CORE_MAX_CHANGE_K);
    plot_nodes(
        "cloudsat_15m_range_temperatures",
        "vistir's CloudSat-like model, 15 m range scenario",
        &history,
        truth,
        &[
            ("bus core", core, plotters::style::RGBColor(200, 40, 40)),
            ("wing +y", wing, plotters::style::RGBColor(30, 90, 200)),
            ("MLI +x", mli, plotters::style::RGBColor(40, 150, 60)),
        ],
    );
}

/// Measured on the shipped model: the wing drops 101.0 K and the core 0.204 K in the first
/// 10 min of eclipse; bounds just inside.
const SHIPPED_WING_MIN_DROP_K: f64 = 95.0;
const SHIPPED_CORE_MAX_CHANGE_K: f64 = 0.25;
