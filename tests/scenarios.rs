//! The six paper scenarios: they parse, they say what the paper says, and their truth keeps the
//! ranges the paper describes.

use vistir::imu::ImuNoiseParams;
use vistir::scenario::{
    AttitudeMode, BUILTIN, Lighting, Scenario, Seeds, SunParams, Timing, VisLighting,
    generate_truth,
};

fn truth_ranges(name: &str) -> (f64, f64) {
    let s = Scenario::builtin(name).unwrap();
    let truth = generate_truth(&s, |_| {}).unwrap();
    assert_eq!(truth.frames.len(), 1661, "{name}: the paper's 1,661 frames");
    truth
        .frames
        .iter()
        .fold((f64::INFINITY, 0.0), |(lo, hi), f| {
            (lo.min(f.range_m), hi.max(f.range_m))
        })
}

#[test]
fn builtins_parse_and_are_named_after_their_files() {
    for (name, text) in BUILTIN {
        let s = Scenario::from_toml_str(text, name).unwrap();
        assert_eq!(s.name, name);
        assert_eq!(s.frame_count(), 1661);
        assert_eq!(s.imu_sample_count(), 166_001);
        let path = format!("{}/scenarios/{name}.toml", env!("CARGO_MANIFEST_DIR"));
        assert_eq!(Scenario::load(std::path::Path::new(&path)).unwrap(), s);
    }
}

#[test]
fn shipped_sections_equal_the_defaults() {
    // Every shipped file spells out the paper's values in full; they must be exactly `Default`,
    // so that a user file that leaves a section out means the same thing.
    for (name, _) in BUILTIN {
        let s = Scenario::builtin(name).unwrap();
        assert_eq!(s.imu, ImuNoiseParams::default(), "{name}");
        assert_eq!(s.timing, Timing::default(), "{name}");
        assert_eq!(s.sun, SunParams::default(), "{name}");
        assert_eq!(s.seeds, Seeds::default(), "{name}");
        assert_eq!(s.target_orbit.semi_major_axis_km, 6778.0);
        assert_eq!(s.target_orbit.inclination_deg, 51.6);
    }
}

#[test]
fn paper_specifics() {
    let lit = Scenario::builtin("15m-range-fully-lit").unwrap();
    assert_eq!(
        lit.lighting,
        Lighting {
            vis: VisLighting::FullyLit
        }
    );
    let rot = Scenario::builtin("15m-range-rotating-target").unwrap();
    assert_eq!(rot.target_attitude.mode, AttitudeMode::Spin);
    assert_eq!(rot.target_attitude.spin_rate_rad_s, 5e-4);
    let base = Scenario::builtin("15m-range").unwrap();
    assert_eq!(base.relative_orbit, rot.relative_orbit);
    assert_eq!(base.relative_orbit, lit.relative_orbit);
    let far = Scenario::builtin("50m-range").unwrap();
    assert_eq!(
        (far.cameras.vis.hfov_deg, far.cameras.vis.vfov_deg),
        (8.0, 8.0)
    );
    assert_eq!(
        (far.cameras.tir.hfov_deg, far.cameras.tir.vfov_deg),
        (10.0, 8.0)
    );
    assert_eq!(
        (base.cameras.vis.width_px, base.cameras.vis.height_px),
        (1024, 1024)
    );
    assert_eq!(
        (base.cameras.tir.width_px, base.cameras.tir.height_px),
        (640, 512)
    );
    assert_eq!(
        (base.cameras.tir.hfov_deg, base.cameras.tir.vfov_deg),
        (31.25, 25.0)
    );
}

/// A file whose every optional value differs from the default proves each field is read.
#[test]
fn every_field_is_read() {
    let text = r#"
name = "all-different"
description = "d"
duration_s = 100.0
[target_orbit]
semi_major_axis_km = 7000.0
inclination_deg = 97.0
raan_deg = 10.0
arg_latitude_deg = 20.0
force_model = "two-body"
[sun]
beta_deg = 30.0
phase_deg = 45.0
shadow = "cylindrical"
[relative_orbit]
a0_m = 1.0
b0_m = 2.0
alpha_deg = 3.0
beta_deg = 4.0
y_off_m = 5.0
x_drift_m = 6.0
initial_state = "hcw"
[target_attitude]
mode = "spin"
spin_rate_rad_s = -1e-3
[timing]
image_rate_hz = 0.5
imu_rate_hz = 20.0
max_propagation_step_s = 0.01
[cameras.vis]
width_px = 100
height_px = 200
hfov_deg = 10.0
vfov_deg = 20.0
[cameras.tir]
width_px = 300
height_px = 400
hfov_deg = 30.0
vfov_deg = 40.0
[cameras.tir_mounting]
vis_from_tir_rotvec_deg = [0.1, -0.2, 0.3]
[lighting]
vis = "fully-lit"
[imu]
accel_noise_density_m_s2_per_sqrt_hz = 1.0
accel_bias_instability_m_s2 = 2.0
accel_random_walk_m_s2_sqrt_hz = 3.0
gyro_noise_density_rad_s_per_sqrt_hz = 4.0
gyro_bias_instability_rad_s = 5.0
gyro_random_walk_rad_s_sqrt_hz = 6.0
bias_instability_pole = 0.7
[seeds]
imu = 11
render = 12
sensor = 13
"#;
    let s = Scenario::from_toml_str(text, "inline").unwrap();
    let d = ImuNoiseParams::default();
    let i = &s.imu;
    let pairs = [
        (
            i.accel_noise_density_m_s2_per_sqrt_hz,
            d.accel_noise_density_m_s2_per_sqrt_hz,
            1.0,
        ),
        (
            i.accel_bias_instability_m_s2,
            d.accel_bias_instability_m_s2,
            2.0,
        ),
        (
            i.accel_random_walk_m_s2_sqrt_hz,
            d.accel_random_walk_m_s2_sqrt_hz,
            3.0,
        ),
        (
            i.gyro_noise_density_rad_s_per_sqrt_hz,
            d.gyro_noise_density_rad_s_per_sqrt_hz,
            4.0,
        ),
        (
            i.gyro_bias_instability_rad_s,
            d.gyro_bias_instability_rad_s,
            5.0,
        ),
        (
            i.gyro_random_walk_rad_s_sqrt_hz,
            d.gyro_random_walk_rad_s_sqrt_hz,
            6.0,
        ),
        (i.bias_instability_pole, d.bias_instability_pole, 0.7),
        (s.timing.image_rate_hz, Timing::default().image_rate_hz, 0.5),
        (s.timing.imu_rate_hz, Timing::default().imu_rate_hz, 20.0),
        (
            s.timing.max_propagation_step_s,
            Timing::default().max_propagation_step_s,
            0.01,
        ),
        (s.sun.beta_deg, SunParams::default().beta_deg, 30.0),
        (s.sun.phase_deg, SunParams::default().phase_deg, 45.0),
    ];
    for (k, (got, default, want)) in pairs.iter().enumerate() {
        assert_ne!(
            got, default,
            "pair {k} equals its default: the test proves nothing"
        );
        assert_eq!(got, want, "pair {k}");
    }
    assert_ne!(s.sun.shadow, SunParams::default().shadow);
    assert_eq!(
        s.seeds,
        Seeds {
            imu: 11,
            render: 12,
            sensor: 13
        }
    );
    assert_eq!(s.lighting.vis, VisLighting::FullyLit);
    assert_eq!(
        s.cameras.tir_mounting.vis_from_tir_rotvec_deg,
        [0.1, -0.2, 0.3]
    );
    assert_eq!(s.timing.substeps(), 5);
    assert_eq!(s.frame_count(), 51);
    assert_eq!(s.imu_sample_count(), 2001);
    let r = &s.relative_orbit;
    assert_eq!(
        [
            r.a0_m,
            r.b0_m,
            r.alpha_deg,
            r.beta_deg,
            r.y_off_m,
            r.x_drift_m
        ],
        [1.0, 2.0, 3.0, 4.0, 5.0, 6.0]
    );
    assert_eq!(
        s.relative_orbit.initial_state,
        vistir::scenario::InitialState::Hcw
    );
    assert_ne!(
        s.relative_orbit.initial_state,
        vistir::scenario::InitialState::default()
    );
    assert_eq!(s.target_orbit.raan_deg, 10.0);
    assert_eq!(s.target_orbit.arg_latitude_deg, 20.0);
}

/// Range bounds: the paper's "nearly constant 15 m" and "50 m", "between 15 and 25 m", and
/// the flyby's "minimum of 12 m and maximum of 38 m".
#[test]
fn fifteen_metre_scenarios_keep_their_range() {
    const RANGE_15_TOL_M: f64 = 0.5; // the issue's ±0.5 m
    for name in ["15m-range", "15m-range-rotating-target"] {
        let (lo, hi) = truth_ranges(name);
        eprintln!("{name}: range {lo:.4} … {hi:.4} m");
        assert!(
            lo > 15.0 - RANGE_15_TOL_M && hi < 15.0 + RANGE_15_TOL_M,
            "{name}: {lo} … {hi}"
        );
    }
}

#[test]
fn fifteen_to_twentyfive_oscillates() {
    const EXTREME_TOL_M: f64 = 0.5;
    let (lo, hi) = truth_ranges("15-25m-range");
    eprintln!("15-25m-range: range {lo:.4} … {hi:.4} m");
    assert!(
        (lo - 15.0).abs() < EXTREME_TOL_M && (hi - 25.0).abs() < EXTREME_TOL_M,
        "{lo} … {hi}"
    );
}

#[test]
fn fifty_metre_stays_near_fifty() {
    const RANGE_50_TOL_M: f64 = 1.5; // 3 % of range, the 15 m case's ±0.5 m scaled
    let (lo, hi) = truth_ranges("50m-range");
    eprintln!("50m-range: range {lo:.4} … {hi:.4} m");
    assert!(
        lo > 50.0 - RANGE_50_TOL_M && hi < 50.0 + RANGE_50_TOL_M,
        "{lo} … {hi}"
    );
}

#[test]
fn flyby_spans_twelve_to_thirtyeight() {
    const FLYBY_TOL_M: f64 = 1.0; // the paper gives the extremes to the metre
    let (lo, hi) = truth_ranges("flyby");
    eprintln!("flyby: range {lo:.4} … {hi:.4} m");
    assert!(
        (lo - 12.0).abs() < FLYBY_TOL_M && (hi - 38.0).abs() < FLYBY_TOL_M,
        "{lo} … {hi}"
    );
}

/// The rotating target has the same Hill-frame trajectory as scenario 1 but is seen from a
/// body frame that turns by 5e-4 rad/s: body positions are the inertial ones turned back.
#[test]
fn rotating_target_truth_is_in_the_spinning_body_frame() {
    let fixed = generate_truth(&Scenario::builtin("15m-range").unwrap(), |_| {}).unwrap();
    let spin = generate_truth(
        &Scenario::builtin("15m-range-rotating-target").unwrap(),
        |_| {},
    )
    .unwrap();
    for k in (0..fixed.frames.len()).step_by(97) {
        let (a, b) = (&fixed.frames[k], &spin.frames[k]);
        assert!((a.hill_position.raw() - b.hill_position.raw()).norm() < 1e-9);
        let angle = 5e-4 * a.t;
        let turned = nalgebra::Rotation3::from_axis_angle(&nalgebra::Vector3::z_axis(), -angle)
            * a.target_from_cam.translation().raw();
        assert!(
            (turned - b.target_from_cam.translation().raw()).norm() < 1e-9,
            "frame {k}"
        );
        // The boresight and the up axis (body z = spin axis) are the same inertially, so the
        // camera's inertial attitude is shared and the gyro sees the body's spin subtracted.
        let spin_in_cam = b.target_from_cam.rotation().inverse().matrix()
            * nalgebra::Vector3::new(0.0, 0.0, 5e-4);
        let expected = a.angular_velocity.raw() - spin_in_cam;
        assert!(
            (b.angular_velocity.raw() - expected).norm() < 1e-12,
            "frame {k}"
        );
    }
}

/// Held in the Hill frame, the body frame *is* the Hill frame: the camera's body-frame position
/// equals its Hill-frame position, and the trajectory circles the target once per orbit.
#[test]
fn lvlh_target_sees_the_hill_trajectory() {
    let mut s = Scenario::builtin("15m-range").unwrap();
    s.target_attitude.mode = AttitudeMode::Lvlh;
    let truth = generate_truth(&s, |_| {}).unwrap();
    let mut turned = 0.0;
    for pair in truth.frames.windows(2) {
        let p = pair[1].target_from_cam.translation().raw();
        assert!((p - pair[1].hill_position.raw()).norm() < 1e-9);
        let q = pair[0].target_from_cam.translation().raw();
        turned += (q.x * p.y - q.y * p.x).atan2(q.x * p.x + q.y * p.y);
    }
    let orbits = truth.frames.last().unwrap().t * s.mean_motion() / std::f64::consts::TAU;
    let laps = turned / std::f64::consts::TAU;
    eprintln!("lvlh: {laps:.3} laps about the body z axis in {orbits:.3} orbits");
    assert!(
        (laps.abs() - orbits).abs() < 0.01,
        "{laps} laps in {orbits} orbits"
    );
    // Inertially fixed, the same orbit never goes round the target: its body-frame azimuth
    // swings back and forth (the figure-eight of the module doc).
    let fixed = generate_truth(&Scenario::builtin("15m-range").unwrap(), |_| {}).unwrap();
    let azimuths: Vec<f64> = fixed
        .frames
        .iter()
        .map(|f| {
            f.target_from_cam
                .translation()
                .y()
                .atan2(f.target_from_cam.translation().x())
        })
        .collect();
    let spread = azimuths.iter().cloned().fold(f64::NEG_INFINITY, f64::max)
        - azimuths.iter().cloned().fold(f64::INFINITY, f64::min);
    eprintln!(
        "inertial: body-frame azimuth spans {:.1}°",
        spread.to_degrees()
    );
    assert!(spread < std::f64::consts::PI, "stays on one side");
}

/// Each validation rule names the field it guards (what the CLI prints and tools can match on).
#[test]
fn validation_errors_name_their_field() {
    let base = BUILTIN[0].1;
    let cases = [
        ("duration_s = 16600.0", "duration_s = 0.0", "duration_s"),
        (
            "inclination_deg = 51.6",
            "inclination_deg = 181.0",
            "target_orbit.inclination_deg",
        ),
        (
            "semi_major_axis_km = 6778.0",
            "semi_major_axis_km = 6000.0",
            "target_orbit.semi_major_axis_km",
        ),
        (
            "beta_deg = 0.0\n# Local",
            "beta_deg = 91.0\n# Local",
            "sun.beta_deg",
        ),
        (
            "imu_rate_hz = 10.0",
            "imu_rate_hz = 0.05",
            "timing.imu_rate_hz",
        ),
        (
            "vfov_deg = 25.0",
            "vfov_deg = 180.0",
            "cameras.vis.vfov_deg",
        ),
        (
            "gyro_random_walk_rad_s_sqrt_hz = 1e-6",
            "gyro_random_walk_rad_s_sqrt_hz = -1e-6",
            "imu.gyro_random_walk_rad_s_sqrt_hz",
        ),
        (
            "bias_instability_pole = 0.5",
            "bias_instability_pole = 1.0",
            "imu.bias_instability_pole",
        ),
        (
            "mode = \"inertial\"",
            "mode = \"spin\"",
            "target_attitude.spin_rate_rad_s",
        ),
        (
            "image_rate_hz = 0.1",
            "image_rate_hz = \"fast\"",
            "timing.image_rate_hz",
        ),
    ];
    for (from, to, field) in cases {
        assert!(base.contains(from), "{from}");
        let e = Scenario::from_toml_str(&base.replacen(from, to, 1), "case.toml").unwrap_err();
        assert_eq!(e.field(), Some(field), "{to}: {e}");
        assert!(e.to_string().starts_with("case.toml"), "{e}");
    }
}
