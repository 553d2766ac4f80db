//! Scenarios: the TOML description of one inspection run, the six scenarios of the paper, and
//! the ground truth they produce.
//!
//! A scenario file holds everything that decides the truth: the target's orbit, the Sun, the
//! relative orbit (HCW constants), the target's attitude, timing, the two cameras, the VIS
//! lighting mode, the IMU error table and the seeds. Units are in the field names (`_m`, `_s`,
//! `_hz`, `_deg`, …); angles are degrees in files and radians everywhere inside. Unknown fields
//! are errors. Sections other than `target_orbit`, `relative_orbit`, `target_attitude` and
//! `cameras` may be left out, and then take the paper's values ([`Default`]).

mod error;
pub mod truth;

pub use error::ScenarioError;
pub use truth::{StateSample, Truth, TruthError, TruthSeries, generate_truth};

use std::path::Path;

use serde::{Deserialize, Serialize};

pub use crate::camera::Intrinsics;
use crate::imu::ImuNoiseParams;
use crate::orbit::{
    ForceModel, HcwOrbit, ShadowModel, analytic_eclipse_fraction, mean_motion, orbital_period,
};

/// One inspection scenario, as read from a file.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Scenario {
    /// Short name, used for folders and reports.
    pub name: String,
    /// One line for people.
    #[serde(default)]
    pub description: String,
    /// Length of the run, s. The paper's runs are 1,661 images at 0.1 Hz: 16,600 s, just under
    /// three periods (16,660 s) of its 6,778 km orbit.
    pub duration_s: f64,
    pub target_orbit: TargetOrbit,
    #[serde(default)]
    pub sun: SunParams,
    pub relative_orbit: RelativeOrbit,
    pub target_attitude: TargetAttitude,
    #[serde(default)]
    pub timing: Timing,
    pub cameras: Cameras,
    #[serde(default)]
    pub lighting: Lighting,
    #[serde(default)]
    pub imu: ImuNoiseParams,
    #[serde(default)]
    pub seeds: Seeds,
    /// How frames are rendered (samples per pixel, soft shadows, Earth light).
    #[serde(default)]
    pub render: crate::render::frame::RenderSettings,
    /// The VIS and TIR detectors (exposure, noise, bloom, fixed pattern, 8-bit mapping).
    #[serde(default)]
    pub sensors: crate::render::pipeline::SensorSettings,
    /// How the target's thermal network is integrated.
    #[serde(default)]
    pub thermal: crate::thermal::ThermalParams,
}

/// The target's orbit: circular at epoch, with the Keplerian circular speed.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TargetOrbit {
    /// Semi-major axis (= initial radius), km.
    pub semi_major_axis_km: f64,
    /// Inclination, degrees.
    pub inclination_deg: f64,
    /// Right ascension of the ascending node, degrees.
    #[serde(default)]
    pub raan_deg: f64,
    /// Argument of latitude at epoch, degrees (0: at the ascending node).
    #[serde(default)]
    pub arg_latitude_deg: f64,
    /// Forces on both satellites.
    #[serde(default)]
    pub force_model: ForceModelName,
}

/// Force model names as written in files.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ForceModelName {
    TwoBody,
    #[default]
    TwoBodyJ2,
}

impl From<ForceModelName> for ForceModel {
    fn from(m: ForceModelName) -> Self {
        match m {
            ForceModelName::TwoBody => ForceModel::TwoBody,
            ForceModelName::TwoBodyJ2 => ForceModel::TwoBodyJ2,
        }
    }
}

/// Where the (inertially fixed) Sun is.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SunParams {
    /// β angle to the target's orbit plane at epoch, degrees. The paper minimises it (0).
    pub beta_deg: f64,
    /// Argument of latitude of the Sun's projection onto the orbit plane, degrees: the target is
    /// at local noon when its own argument of latitude equals this.
    pub phase_deg: f64,
    /// Shadow model for the lit fraction.
    pub shadow: ShadowModel,
}

impl Default for SunParams {
    fn default() -> Self {
        Self {
            beta_deg: 0.0,
            phase_deg: 0.0,
            shadow: ShadowModel::Conical,
        }
    }
}

/// HCW constants of the desired relative orbit (see [`crate::orbit::hcw`]). The inspector's
/// initial absolute state is set from the HCW state at t = 0; after that both satellites are
/// propagated numerically.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RelativeOrbit {
    /// Radial amplitude A0, m.
    pub a0_m: f64,
    /// Cross-track amplitude B0, m.
    pub b0_m: f64,
    /// In-plane phase α, degrees.
    #[serde(default)]
    pub alpha_deg: f64,
    /// Cross-track phase β, degrees (not the Sun's β).
    #[serde(default)]
    pub beta_deg: f64,
    /// Along-track offset of the ellipse centre at t = 0, m.
    #[serde(default)]
    pub y_off_m: f64,
    /// Radial offset of the ellipse centre, m; makes the centre drift along-track (flyby).
    #[serde(default)]
    pub x_drift_m: f64,
    /// How the inspector's initial absolute state is made from the HCW state at t = 0.
    #[serde(default)]
    pub initial_state: InitialState,
}

/// From HCW constants to the inspector's initial absolute state.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum InitialState {
    /// The HCW position and velocity, mapped to ECI as they are. Under J2 the inspector then
    /// drifts along-track by ≈ 0.34 m per orbit at 15 m (J2's differential pull).
    Hcw,
    /// The HCW position with the velocity adjusted so that the numerically propagated motion
    /// follows the HCW trajectory over the whole run as closely as it can (least squares) —
    /// the paper's "orbital parameters of the inspector adjusted to achieve the desired
    /// relative trajectory". See [`truth::fitted_initial_velocity`].
    #[default]
    Fitted,
}

impl RelativeOrbit {
    pub fn hcw(&self) -> HcwOrbit {
        HcwOrbit {
            a0: self.a0_m,
            b0: self.b0_m,
            alpha: self.alpha_deg.to_radians(),
            beta: self.beta_deg.to_radians(),
            y_off: self.y_off_m,
            x_drift: self.x_drift_m,
        }
    }
}

/// How the target's body frame moves. At epoch the body frame coincides with the target's Hill
/// frame (x radial, y along-track, z orbit normal); it then stays inertially fixed, spins about
/// its z axis (the orbit normal at epoch) at a constant rate, or stays aligned with the Hill frame.
///
/// Note on the paper: with an *inertially fixed* target the constant-range HCW ellipse, seen in
/// the body frame, is a figure-eight over one side of the target (the Hill frame turns once per
/// orbit, opposite to the inspector's circulation), not a circumnavigation. The paper's text
/// ("each orbit around Earth is coincident with each circumnavigation") matches a target held
/// in the Hill frame, which `mode = "lvlh"` gives. The shipped scenarios follow the paper's
/// stated attitude (inertial).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TargetAttitude {
    pub mode: AttitudeMode,
    /// Spin rate about the body z axis relative to ECI, rad/s, positive right-handed about +z;
    /// only for `mode = "spin"`.
    #[serde(default)]
    pub spin_rate_rad_s: f64,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum AttitudeMode {
    /// Fixed in ECI (equal to the Hill frame at epoch).
    Inertial,
    /// Spinning about the body z axis at `spin_rate_rad_s`, relative to ECI.
    Spin,
    /// Aligned with the target's Hill (local-vertical, local-horizontal) frame at all times.
    Lvlh,
}

impl TargetAttitude {}

/// Sample rates.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Timing {
    /// Image rate, Hz (the paper: 0.1).
    pub image_rate_hz: f64,
    /// Relative-IMU rate, Hz (the paper: 10). Must be an integer multiple of the image rate.
    pub imu_rate_hz: f64,
    /// Largest RK4 step of the orbit propagation, s; the step used divides the IMU period.
    pub max_propagation_step_s: f64,
}

impl Default for Timing {
    fn default() -> Self {
        Self {
            image_rate_hz: 0.1,
            imu_rate_hz: 10.0,
            max_propagation_step_s: 0.1,
        }
    }
}

impl Timing {
    /// IMU samples per image period.
    pub fn imu_per_image(&self) -> usize {
        (self.imu_rate_hz / self.image_rate_hz).round() as usize
    }

    /// RK4 sub-steps per IMU period.
    pub fn substeps(&self) -> usize {
        ((1.0 / self.imu_rate_hz) / self.max_propagation_step_s - 1e-9)
            .ceil()
            .max(1.0) as usize
    }
}

/// The two cameras of the inspector, both boresighted on the target.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Cameras {
    pub vis: CameraSpec,
    pub tir: CameraSpec,
    /// How the TIR camera is mounted relative to the VIS camera.
    #[serde(default)]
    pub tir_mounting: Mounting,
}

/// The TIR camera's orientation relative to the VIS camera (whose frame is `Cam`). Both share
/// the optical centre (the truth has one camera pose), so TIR → VIS registration is an exact
/// homography: the paper's "transformation matrix found during imager calibration".
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Mounting {
    /// Rotation vector (axis × angle, degrees) of `R_vis_tir`, which turns TIR camera axes
    /// into VIS camera axes. Zero: parallel boresights.
    pub vis_from_tir_rotvec_deg: [f64; 3],
}

impl Mounting {
    /// `R_vis_tir`.
    pub fn vis_from_tir(&self) -> nalgebra::Matrix3<f64> {
        let v = nalgebra::Vector3::from(self.vis_from_tir_rotvec_deg).map(f64::to_radians);
        nalgebra::Rotation3::new(v).into_inner()
    }
}

impl Cameras {
    /// The homography taking TIR pixels to VIS pixels (`dst_from_src` for a warp of the TIR
    /// image onto the VIS grid).
    pub fn vis_from_tir_homography(&self) -> nalgebra::Matrix3<f64> {
        crate::camera::homography_between(
            &self.vis.intrinsics(),
            &self.tir.intrinsics(),
            &self.tir_mounting.vis_from_tir(),
        )
    }
}

/// A pinhole camera by resolution and full fields of view.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CameraSpec {
    pub width_px: u32,
    pub height_px: u32,
    /// Full horizontal field of view, degrees (edge to edge of the sensor).
    pub hfov_deg: f64,
    /// Full vertical field of view, degrees.
    pub vfov_deg: f64,
}

impl CameraSpec {
    pub fn intrinsics(&self) -> Intrinsics {
        Intrinsics::from_fov(
            self.width_px,
            self.height_px,
            self.hfov_deg.to_radians(),
            self.vfov_deg.to_radians(),
        )
    }
}

/// How the VIS camera sees the target.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Lighting {
    pub vis: VisLighting,
}

#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum VisLighting {
    /// Sun, Earth albedo and eclipse as they are.
    #[default]
    Natural,
    /// Lit from the inspector's position, never eclipsed (the paper's best case). TIR is
    /// unchanged.
    FullyLit,
}

/// Seeds of every random stream of a run. TOML integers are signed 64-bit, so a seed written in a
/// file is at most 2⁶³ − 1 (a property test found that larger ones cannot be written back).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Seeds {
    pub imu: u64,
    pub render: u64,
    pub sensor: u64,
}

impl Default for Seeds {
    fn default() -> Self {
        Self {
            imu: 1,
            render: 2,
            sensor: 3,
        }
    }
}

/// The paper's six scenarios, embedded in the binary.
pub const BUILTIN: [(&str, &str); 6] = [
    ("15m-range", include_str!("../../scenarios/15m-range.toml")),
    (
        "15m-range-fully-lit",
        include_str!("../../scenarios/15m-range-fully-lit.toml"),
    ),
    (
        "15m-range-rotating-target",
        include_str!("../../scenarios/15m-range-rotating-target.toml"),
    ),
    (
        "15-25m-range",
        include_str!("../../scenarios/15-25m-range.toml"),
    ),
    ("50m-range", include_str!("../../scenarios/50m-range.toml")),
    ("flyby", include_str!("../../scenarios/flyby.toml")),
];

/// Most IMU samples one run may ask for (115 days at 10 Hz): keeps sizes far from overflow and
/// memory bounded.
pub const MAX_IMU_SAMPLES: f64 = 1e8;

/// The scenario a run uses when none is named.
pub const DEFAULT_SCENARIO: &str = "15m-range";

impl Scenario {
    /// Parses and validates scenario text; `origin` names it in errors (a path or `builtin:NAME`).
    pub fn from_toml_str(text: &str, origin: &str) -> Result<Self, ScenarioError> {
        let scenario: Scenario = toml::from_str(text).map_err(|e| {
            let (line, column) = match e.span() {
                Some(span) => {
                    let before = &text[..span.start.min(text.len())];
                    let line = before.matches('\n').count() + 1;
                    let column = before.len() - before.rfind('\n').map_or(0, |i| i + 1) + 1;
                    (Some(line), Some(column))
                }
                None => (None, None),
            };
            ScenarioError::Parse {
                origin: origin.to_string(),
                line,
                column,
                field: line.and_then(|l| dotted_key_at(text, l)),
                message: e.message().trim().to_string(),
            }
        })?;
        scenario.validate(origin)?;
        Ok(scenario)
    }

    /// Reads a scenario file.
    pub fn load(path: &Path) -> Result<Self, ScenarioError> {
        let text = std::fs::read_to_string(path).map_err(|source| ScenarioError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        Self::from_toml_str(&text, &path.display().to_string())
    }

    /// One of the built-in scenarios by name.
    pub fn builtin(name: &str) -> Option<Self> {
        BUILTIN.iter().find(|(n, _)| *n == name).map(|(n, text)| {
            Self::from_toml_str(text, &format!("builtin:{n}"))
                .expect("built-in scenarios are checked by the test suite")
        })
    }

    /// A built-in name, or else a path to a file.
    pub fn resolve(name_or_path: &str) -> Result<Self, ScenarioError> {
        if let Some(s) = Self::builtin(name_or_path) {
            return Ok(s);
        }
        let path = Path::new(name_or_path);
        if path.exists() || name_or_path.ends_with(".toml") || name_or_path.contains('/') {
            return Self::load(path);
        }
        Err(ScenarioError::Unknown {
            name: name_or_path.to_string(),
            available: BUILTIN.iter().map(|(n, _)| n.to_string()).collect(),
        })
    }

    fn validate(&self, origin: &str) -> Result<(), ScenarioError> {
        let bad = |field: &str, reason: String| {
            Err(ScenarioError::Invalid {
                origin: origin.to_string(),
                field: field.into(),
                reason,
            })
        };
        let positive = |field: &str, v: f64| {
            if v.is_finite() && v > 0.0 {
                Ok(())
            } else {
                bad(field, format!("must be a positive number, got {v}"))
            }
        };
        let finite = |field: &str, v: f64| {
            if v.is_finite() {
                Ok(())
            } else {
                bad(field, format!("must be finite, got {v}"))
            }
        };
        if self.name.trim().is_empty() {
            return bad("name", "must not be empty".into());
        }
        positive("duration_s", self.duration_s)?;
        let o = &self.target_orbit;
        positive("target_orbit.semi_major_axis_km", o.semi_major_axis_km)?;
        if o.semi_major_axis_km * 1e3 <= crate::orbit::R_EARTH {
            return bad(
                "target_orbit.semi_major_axis_km",
                format!(
                    "{} km is inside the Earth (R = 6378.137 km)",
                    o.semi_major_axis_km
                ),
            );
        }
        if !(0.0..=180.0).contains(&o.inclination_deg) {
            return bad(
                "target_orbit.inclination_deg",
                format!("must be in [0, 180], got {}", o.inclination_deg),
            );
        }
        finite("target_orbit.raan_deg", o.raan_deg)?;
        finite("target_orbit.arg_latitude_deg", o.arg_latitude_deg)?;
        if !(-90.0..=90.0).contains(&self.sun.beta_deg) {
            return bad(
                "sun.beta_deg",
                format!("must be in [-90, 90], got {}", self.sun.beta_deg),
            );
        }
        finite("sun.phase_deg", self.sun.phase_deg)?;
        let r = &self.relative_orbit;
        for (field, v) in [
            ("relative_orbit.a0_m", r.a0_m),
            ("relative_orbit.b0_m", r.b0_m),
            ("relative_orbit.alpha_deg", r.alpha_deg),
            ("relative_orbit.beta_deg", r.beta_deg),
            ("relative_orbit.y_off_m", r.y_off_m),
            ("relative_orbit.x_drift_m", r.x_drift_m),
        ] {
            finite(field, v)?;
        }
        if r.a0_m < 0.0 || r.b0_m < 0.0 {
            return bad(
                "relative_orbit.a0_m",
                "amplitudes must not be negative".into(),
            );
        }
        let spin = self.target_attitude.spin_rate_rad_s;
        match self.target_attitude.mode {
            AttitudeMode::Inertial | AttitudeMode::Lvlh if spin != 0.0 => {
                return bad(
                    "target_attitude.spin_rate_rad_s",
                    "is only read with mode = \"spin\"".into(),
                );
            }
            AttitudeMode::Spin if !(spin.is_finite() && spin != 0.0) => {
                return bad(
                    "target_attitude.spin_rate_rad_s",
                    format!("must be a non-zero rate, got {spin}"),
                );
            }
            _ => {}
        }
        let t = &self.timing;
        positive("timing.image_rate_hz", t.image_rate_hz)?;
        positive("timing.imu_rate_hz", t.imu_rate_hz)?;
        positive("timing.max_propagation_step_s", t.max_propagation_step_s)?;
        let ratio = t.imu_rate_hz / t.image_rate_hz;
        if ratio > 1e6 {
            return bad(
                "timing.image_rate_hz",
                format!("at most 10⁶ IMU samples per image, got {ratio:e}"),
            );
        }
        if ratio < 1.0 - 1e-9 || (ratio - ratio.round()).abs() > 1e-9 {
            return bad(
                "timing.imu_rate_hz",
                format!(
                    "must be an integer multiple of timing.image_rate_hz ({} / {})",
                    t.imu_rate_hz, t.image_rate_hz
                ),
            );
        }
        let samples = self.duration_s * t.imu_rate_hz;
        if samples > MAX_IMU_SAMPLES {
            return bad(
                "duration_s",
                format!(
                    "{} s at {} Hz is {samples:.3e} IMU samples; at most {MAX_IMU_SAMPLES:e}",
                    self.duration_s, t.imu_rate_hz
                ),
            );
        }
        for (name, cam) in [("vis", &self.cameras.vis), ("tir", &self.cameras.tir)] {
            for (f, v) in [("width_px", cam.width_px), ("height_px", cam.height_px)] {
                if v == 0 {
                    return bad(
                        &format!("cameras.{name}.{f}"),
                        "resolution must be at least 1×1".into(),
                    );
                }
            }
            for (f, v) in [("hfov_deg", cam.hfov_deg), ("vfov_deg", cam.vfov_deg)] {
                if !(v.is_finite() && v > 0.0 && v < 180.0) {
                    return bad(
                        &format!("cameras.{name}.{f}"),
                        format!("must be in (0, 180), got {v}"),
                    );
                }
            }
        }
        for (k, v) in self
            .cameras
            .tir_mounting
            .vis_from_tir_rotvec_deg
            .iter()
            .enumerate()
        {
            if !(v.is_finite() && v.abs() <= 180.0) {
                return bad(
                    &format!("cameras.tir_mounting.vis_from_tir_rotvec_deg[{k}]"),
                    format!("must be a finite angle within ±180°, got {v}"),
                );
            }
        }
        if self.render.samples_per_pixel == 0 {
            return bad("render.samples_per_pixel", "must be at least 1".into());
        }
        for (band, result) in [
            ("vis", self.sensors.vis.validate()),
            ("tir", self.sensors.tir.validate()),
        ] {
            if let Err(e) = result {
                let field = match &e {
                    crate::sensor::SensorError::Param { field, .. } => {
                        format!("sensors.{band}.{field}")
                    }
                    _ => format!("sensors.{band}"),
                };
                return bad(&field, e.to_string());
            }
        }
        if let Err(e) = self.thermal.validate() {
            return bad("thermal", e.to_string());
        }
        self.imu
            .validate()
            .map_err(|(field, reason)| ScenarioError::Invalid {
                origin: origin.to_string(),
                field: format!("imu.{field}"),
                reason,
            })
    }

    /// Semi-major axis, m.
    pub fn semi_major_axis_m(&self) -> f64 {
        self.target_orbit.semi_major_axis_km * 1e3
    }

    /// Keplerian mean motion of the target, rad/s.
    pub fn mean_motion(&self) -> f64 {
        mean_motion(self.semi_major_axis_m())
    }

    /// Number of image frames: one at t = 0 and one every image period up to the duration.
    pub fn frame_count(&self) -> usize {
        (self.duration_s * self.timing.image_rate_hz + 1e-9).floor() as usize + 1
    }

    /// Number of IMU samples, including t = 0 and the last frame's time.
    pub fn imu_sample_count(&self) -> usize {
        (self.frame_count() - 1) * self.timing.imu_per_image() + 1
    }

    /// Derived values worth showing next to the file's (for `vistir scenario show`).
    pub fn derived(&self) -> Derived {
        let a = self.semi_major_axis_m();
        let period = orbital_period(a);
        Derived {
            orbital_period_s: period,
            mean_motion_rad_s: mean_motion(a),
            duration_orbits: self.duration_s / period,
            frames: self.frame_count(),
            imu_samples: self.imu_sample_count(),
            propagation_step_s: 1.0 / (self.timing.imu_rate_hz * self.timing.substeps() as f64),
            analytic_eclipse_fraction: analytic_eclipse_fraction(
                a - crate::orbit::R_EARTH,
                self.sun.beta_deg.to_radians(),
            ),
            vis_intrinsics: self.cameras.vis.intrinsics(),
            tir_intrinsics: self.cameras.tir.intrinsics(),
        }
    }
}

/// The dotted key (`table.key`) of a `key = value` on 1-based `line` of `text`, if that line is
/// one; the table is the nearest `[header]` above it. For error messages only: it reads lines,
/// not TOML, which is enough for the flat files scenarios are.
fn dotted_key_at(text: &str, line: usize) -> Option<String> {
    let lines: Vec<&str> = text.lines().collect();
    let here = lines.get(line.checked_sub(1)?)?.trim();
    if here.starts_with('[') || here.starts_with('#') {
        return None;
    }
    let key = here.split_once('=')?.0.trim().trim_matches('"');
    if key.is_empty() {
        return None;
    }
    let table = lines[..line - 1]
        .iter()
        .rev()
        .map(|l| l.trim())
        .find(|l| l.starts_with('['))
        .map(|h| h.trim_matches(|c| c == '[' || c == ']').trim().to_string());
    Some(match table {
        Some(t) if !t.is_empty() => format!("{t}.{key}"),
        _ => key.to_string(),
    })
}

/// Values that follow from a scenario.
#[derive(Clone, Debug, Serialize)]
pub struct Derived {
    pub orbital_period_s: f64,
    pub mean_motion_rad_s: f64,
    pub duration_orbits: f64,
    pub frames: usize,
    pub imu_samples: usize,
    pub propagation_step_s: f64,
    /// Cylindrical-shadow eclipse fraction of a circular orbit at this altitude and β.
    pub analytic_eclipse_fraction: f64,
    pub vis_intrinsics: Intrinsics,
    pub tir_intrinsics: Intrinsics,
}
