//! A scenario's frame as the two cameras see it: where each camera is, and the light.

use nalgebra::{Isometry3, Matrix3, UnitQuaternion};

use std::sync::Arc;

use nalgebra::Vector3;

use super::earth::{DEFAULT_RINGS, EarthIrradianceMap, EarthLight, EarthParams};
use super::trace::View;
use super::vis::{EarthAlbedo, SUN_ANGULAR_RADIUS_RAD, VisLight};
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

/// Normal grid of the Earth-light map: 48 × 96 cells (3.75°), within 3e-4 of the direct
/// quadrature (`earth::tests`).
pub const EARTH_MAP_CELLS: (usize, usize) = (48, 96);

/// The Earth's light over all normals at one truth frame (albedo and infrared together, for
/// both bands), with the albedo-weighted direction of the sunlit Earth; `None` when the
/// scenario's `render.earth_light` is off.
pub fn earth_light(
    scenario: &Scenario,
    truth: &Truth,
    earth: &EarthParams,
) -> Option<(Arc<EarthIrradianceMap>, Option<Vector3<f64>>)> {
    if !scenario.render.earth_light {
        return None;
    }
    let light = EarthLight::new(
        &truth.earth_target.raw().normalize(),
        &truth.sun_target.raw().normalize(),
        scenario.semi_major_axis_m(),
        earth,
        DEFAULT_RINGS,
    );
    let map = EarthIrradianceMap::new(&light, EARTH_MAP_CELLS.0, EARTH_MAP_CELLS.1);
    Some((Arc::new(map), light.albedo_direction()))
}

/// The VIS light of one frame under the scenario's lighting mode, with the frame's
/// [`earth_light`].
pub fn vis_light(
    scenario: &Scenario,
    truth: &Truth,
    earth: &EarthParams,
    earth_light: Option<&(Arc<EarthIrradianceMap>, Option<Vector3<f64>>)>,
) -> VisLight {
    match scenario.lighting.vis {
        VisLighting::FullyLit => VisLight::FullyLit {
            irradiance_w_m2: earth.solar_constant_w_m2,
        },
        VisLighting::Natural => VisLight::Natural {
            sun_dir: truth.sun_target.raw().normalize(),
            sun_irradiance_w_m2: earth.solar_constant_w_m2 * truth.lit_fraction,
            sun_angular_radius_rad: if scenario.render.soft_shadows {
                SUN_ANGULAR_RADIUS_RAD
            } else {
                0.0
            },
            earth: earth_light
                .filter(|_| earth.albedo > 0.0)
                .and_then(|(map, dir)| {
                    dir.map(|direction| EarthAlbedo {
                        map: Arc::clone(map),
                        direction,
                    })
                }),
        },
    }
}
