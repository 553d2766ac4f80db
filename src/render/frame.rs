//! A scenario's frame as the two cameras see it: where each camera is, and the light.

use nalgebra::{Isometry3, Matrix3, UnitQuaternion};

use super::earth::EarthParams;
use super::trace::View;
use super::vis::VisLight;
use crate::frames::Pose;
use crate::scenario::{Scenario, Truth, VisLighting};

/// How a scenario's frames are rendered (the `[render]` table of a scenario file).
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RenderSettings {
    /// Camera rays per pixel, ≥ 1.
    pub samples_per_pixel: u32,
    /// Aim shadow rays at random points of the Sun's disc (soft shadow edges); off gives hard
    /// shadows from the disc's centre.
    pub soft_shadows: bool,
    /// Light from the Earth (albedo in VIS, infrared in TIR and in the thermal balance).
    pub earth_light: bool,
}

impl Default for RenderSettings {
    fn default() -> Self {
        Self {
            samples_per_pixel: 1,
            soft_shadows: true,
            earth_light: true,
        }
    }
}

/// The VIS and TIR cameras of one truth frame. The TIR camera shares the VIS camera's centre
/// and is turned by the scenario's mounting rotation.
pub fn camera_views(scenario: &Scenario, truth: &Truth) -> (View, View) {
    let vis = View {
        intrinsics: scenario.cameras.vis.intrinsics(),
        target_from_cam: truth.target_from_cam,
    };
    let iso = truth.target_from_cam.isometry();
    let vis_from_tir: Matrix3<f64> = scenario.cameras.tir_mounting.vis_from_tir();
    let rot = iso.rotation * UnitQuaternion::from_matrix(&vis_from_tir);
    let tir = View {
        intrinsics: scenario.cameras.tir.intrinsics(),
        target_from_cam: Pose::from_isometry_unchecked(Isometry3::from_parts(iso.translation, rot)),
    };
    (vis, tir)
}

/// The VIS light of one frame under the scenario's lighting mode.
pub fn vis_light(
    scenario: &Scenario,
    truth: &Truth,
    settings: &RenderSettings,
    earth: &EarthParams,
) -> VisLight {
    match scenario.lighting.vis {
        VisLighting::FullyLit => VisLight::FullyLit {
            irradiance_w_m2: earth.solar_constant_w_m2,
        },
        VisLighting::Natural => {
            let mut light = VisLight::natural(truth, scenario.semi_major_axis_m(), earth);
            if let VisLight::Natural {
                sun_angular_radius_rad,
                earth: albedo,
                ..
            } = &mut light
            {
                if !settings.soft_shadows {
                    *sun_angular_radius_rad = 0.0;
                }
                if !settings.earth_light {
                    *albedo = None;
                }
            }
            light
        }
    }
}
