//! A scenario rendered frame by frame: the target traced from both cameras with the truth's
//! light and the thermal model's temperatures, then exposed by the two sensors.
//!
//! Seeds: the scenario's `seeds.render` drives the jitter (a different pattern each frame) and
//! the emission texture; `seeds.sensor` the two detectors (VIS and TIR get distinct streams,
//! and the TIR fixed pattern is drawn once per camera).

use super::earth::EarthParams;
use super::frame::{RenderSettings, camera_views, earth_light, vis_light};
use super::mesh::TargetModel;
use super::planck::{BandTable, band_fraction};
use super::tir::{TirLight, render_tir};
use super::trace::{Sampling, Scene, Traced, mix64};
use super::vis::render_vis;
use crate::scenario::{Scenario, TruthSeries};
use crate::sensor::{
    SensorError, SensorFrame, TirSensor, TirSensorParams, VisSensor, VisSensorParams,
};
use crate::thermal::{
    EmissionField, ThermalError, ThermalHistory, ThermalModel, scenario_temperatures,
};

/// The two detectors of a scenario (the `[sensors]` table of a scenario file).
#[derive(Clone, Debug, Default, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SensorSettings {
    pub vis: VisSensorParams,
    pub tir: TirSensorParams,
}

/// Which cameras to render.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum Bands {
    Vis,
    Tir,
    Both,
}

impl Bands {
    pub fn vis(self) -> bool {
        matches!(self, Bands::Vis | Bands::Both)
    }
    pub fn tir(self) -> bool {
        matches!(self, Bands::Tir | Bands::Both)
    }
}

/// Why a scenario cannot be rendered.
#[derive(Debug, thiserror::Error)]
pub enum RenderError {
    #[error("thermal model: {0}")]
    Thermal(#[from] ThermalError),
    #[error("truth for the thermal model's orbit: {0}")]
    Truth(#[from] crate::scenario::TruthError),
    #[error("sensor: {0}")]
    Sensor(#[from] SensorError),
    #[error("render.samples_per_pixel must be at least 1")]
    NoSamples,
    #[error("frame {frame} is outside the scenario's {frames} frames")]
    Frame { frame: usize, frames: usize },
}

/// One camera's output for one frame.
#[derive(Clone, Debug)]
pub struct BandFrame {
    /// Scene radiance before the sensor, W/(m²·sr), and the coverage of the target per pixel.
    pub traced: Traced,
    pub sensor: SensorFrame,
}

/// Both cameras' output for one frame.
#[derive(Clone, Debug)]
pub struct RenderedFrame {
    pub frame: usize,
    pub vis: Option<BandFrame>,
    pub tir: Option<BandFrame>,
}

/// Everything needed to render any frame of a scenario.
pub struct ScenarioRenderer<'a> {
    scenario: &'a Scenario,
    truth: &'a TruthSeries,
    scene: Scene,
    earth: EarthParams,
    thermal: ThermalHistory,
    emission: EmissionField,
    vis_sensor: VisSensor,
    tir_sensor: TirSensor,
    earth_band_fraction: f64,
    sun_band_fraction: f64,
}

/// The Earth as a blackbody emitting its mean OLR (≈ 255 K) and the Sun's photosphere, for the
/// in-band shares of their light.
const SUN_TEMPERATURE_K: f64 = 5772.0;

impl<'a> ScenarioRenderer<'a> {
    /// Prepares the scene, runs the thermal model over the whole truth (from its orbit-periodic
    /// state) and builds both sensors.
    pub fn new(
        scenario: &'a Scenario,
        truth: &'a TruthSeries,
        target: TargetModel,
    ) -> Result<Self, RenderError> {
        let settings = &scenario.render;
        if settings.samples_per_pixel == 0 {
            return Err(RenderError::NoSamples);
        }
        let mut earth = EarthParams::default();
        if !settings.earth_light {
            earth.albedo = 0.0;
            earth.olr_w_m2 = 0.0;
        }
        let model = ThermalModel::from_target(&target)?;
        // The thermal state is periodic over an orbit: a scenario shorter than one is extended
        // to a whole orbit for the thermal model alone (its first frames are the same frames).
        let period = crate::orbit::orbital_period(scenario.semi_major_axis_m());
        let span = truth.frames.last().map_or(0.0, |f| f.t);
        let thermal = if span < period {
            let frame_s = 1.0 / scenario.timing.image_rate_hz;
            let mut longer = scenario.clone();
            longer.duration_s = (period / frame_s).ceil() * frame_s;
            let long_truth = crate::scenario::generate_truth(&longer, |_| {})?;
            scenario_temperatures(&longer, &long_truth, &model, &earth, &scenario.thermal)?
        } else {
            scenario_temperatures(scenario, truth, &model, &earth, &scenario.thermal)?
        };
        let emission = EmissionField::new(
            &target.emission_texture,
            mix64(scenario.seeds.render ^ 0xe11),
        )?;
        let tir_spec = &scenario.cameras.tir;
        let vis_sensor = VisSensor::new(
            scenario.sensors.vis.clone(),
            mix64(scenario.seeds.sensor ^ 0x715),
        )?;
        let tir_sensor = TirSensor::new(
            scenario.sensors.tir.clone(),
            tir_spec.width_px as usize,
            tir_spec.height_px as usize,
            mix64(scenario.seeds.sensor ^ 0x7e4),
        )?;
        let (lo, hi) = (
            scenario.sensors.tir.band_lo_m,
            scenario.sensors.tir.band_hi_m,
        );
        let earth_t = super::planck::effective_temperature(EarthParams::default().olr_w_m2);
        Ok(Self {
            scenario,
            truth,
            scene: Scene::new(target),
            earth,
            thermal,
            emission,
            vis_sensor,
            tir_sensor,
            earth_band_fraction: band_fraction(earth_t, lo, hi),
            sun_band_fraction: band_fraction(SUN_TEMPERATURE_K, lo, hi),
        })
    }

    pub fn scene(&self) -> &Scene {
        &self.scene
    }

    pub fn thermal(&self) -> &ThermalHistory {
        &self.thermal
    }

    fn settings(&self) -> &RenderSettings {
        &self.scenario.render
    }

    fn sampling(&self, frame: usize) -> Sampling {
        Sampling {
            samples_per_pixel: self.settings().samples_per_pixel,
            seed: mix64(self.scenario.seeds.render ^ mix64(frame as u64 + 1)),
        }
    }

    /// Renders frame `frame` in the requested bands.
    pub fn render(&self, frame: usize, bands: Bands) -> Result<RenderedFrame, RenderError> {
        let truth = self.truth.frames.get(frame).ok_or(RenderError::Frame {
            frame,
            frames: self.truth.frames.len(),
        })?;
        let (vis_view, tir_view) = camera_views(self.scenario, truth);
        let sampling = self.sampling(frame);
        // One Earth-light map per frame serves both bands.
        let earth = earth_light(self.scenario, truth, &self.earth);
        let vis = if bands.vis() {
            let light = vis_light(self.scenario, truth, &self.earth, earth.as_ref());
            let traced = render_vis(&self.scene, &vis_view, &light, &sampling);
            let sensor = self.vis_sensor.expose(&traced.radiance, frame as u64)?;
            Some(BandFrame { traced, sensor })
        } else {
            None
        };
        let tir = if bands.tir() {
            let sun_dir = truth.sun_target.raw().normalize();
            let earth_map = earth
                .as_ref()
                .filter(|_| self.earth.olr_w_m2 > 0.0)
                .map(|(m, _)| &**m);
            let table: &BandTable = self.tir_sensor.band_table();
            let band = |t: f64| table.radiance(t);
            let texture = |p: &nalgebra::Vector3<f64>| self.emission.offset_k(p);
            let light = TirLight {
                part_temperature_k: self.thermal.temperatures(frame),
                texture: &texture,
                band_radiance: &band,
                earth: earth_map,
                earth_band_fraction: self.earth_band_fraction,
                sun_dir,
                sun_band_irradiance_w_m2: self.earth.solar_constant_w_m2
                    * truth.lit_fraction
                    * self.sun_band_fraction,
            };
            let traced = render_tir(&self.scene, &tir_view, &light, &sampling);
            let sensor = self.tir_sensor.expose(&traced.radiance, frame as u64)?;
            Some(BandFrame { traced, sensor })
        } else {
            None
        };
        Ok(RenderedFrame { frame, vis, tir })
    }
}
