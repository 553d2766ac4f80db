//! What the TIR camera sees: in-band (7.5–13.5 µm by default) radiance leaving the target, in
//! W/(m²·sr), before any sensor effect.
//!
//! A surface at temperature `T` (its part's node temperature plus the seeded emission texture
//! at that point) of emissivity `ε` sends `ε·B(T)` where `B` is the band-integrated Planck
//! radiance, and reflects, as a grey diffuse surface of reflectance `1 − ε`:
//! - the Earth's infrared, its in-band share of the irradiance on the surface's normal
//!   (the Earth as a 255 K blackbody: the fraction of its exitance that falls in the band);
//! - the Sun's in-band irradiance (a 5772 K blackbody's in-band fraction of `S·f`), shadowed.
//!
//! Space behind the target is 3 K and contributes nothing measurable in band.

use nalgebra::Vector3;

use super::earth::EarthIrradianceMap;
use super::shadow::ShadowGrid;
use super::trace::{Sampling, Scene, SurfaceHit, Traced, View, trace};

/// The thermal state and light of one frame.
pub struct TirLight<'a> {
    /// Temperature of each part (thermal node), K.
    pub part_temperature_k: &'a [f64],
    /// Temperature offset of the emission texture at a body-frame point, K.
    pub texture: &'a (dyn Fn(&Vector3<f64>) -> f64 + Sync),
    /// In-band radiance of a blackbody at a temperature, W/(m²·sr).
    pub band_radiance: &'a (dyn Fn(f64) -> f64 + Sync),
    /// The Earth's infrared irradiance (all wavelengths) by normal, if the Earth is on.
    pub earth: Option<&'a EarthIrradianceMap>,
    /// Share of the Earth's infrared inside the band.
    pub earth_band_fraction: f64,
    /// Unit vector towards the Sun, target frame.
    pub sun_dir: Vector3<f64>,
    /// The Sun's in-band irradiance, `S·f·fraction`, W/m².
    pub sun_band_irradiance_w_m2: f64,
}

/// In-band radiance leaving a surface point towards the camera.
pub fn radiance(
    scene: &Scene,
    light: &TirLight,
    sun_grid: Option<&ShadowGrid>,
    hit: &SurfaceHit,
) -> f32 {
    let eps = scene.target.materials[hit.material].thermal.emissivity;
    let t = light.part_temperature_k[hit.part] + (light.texture)(&hit.point);
    let mut l = eps * (light.band_radiance)(t.max(0.0));
    let rho = 1.0 - eps;
    if rho > 0.0 {
        let n = &hit.normal;
        let mut e = 0.0;
        if let Some(map) = light.earth {
            e += map.lookup(n).ir_w_m2 * light.earth_band_fraction;
        }
        let nl = n.dot(&light.sun_dir);
        if light.sun_band_irradiance_w_m2 > 0.0
            && nl > 0.0
            && !scene.shadowed_with(sun_grid, &hit.point, n, &light.sun_dir)
        {
            e += light.sun_band_irradiance_w_m2 * nl;
        }
        l += rho * e / std::f64::consts::PI;
    }
    l as f32
}

/// Renders the TIR radiance image of `view`.
pub fn render_tir(scene: &Scene, view: &View, light: &TirLight, sampling: &Sampling) -> Traced {
    let grid =
        (light.sun_band_irradiance_w_m2 > 0.0).then(|| scene.shadow_grid(&light.sun_dir, 0.0));
    trace(scene, view, sampling, |hit, _| {
        radiance(scene, light, grid.as_ref(), hit)
    })
}
