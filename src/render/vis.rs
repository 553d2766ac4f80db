//! What the VIS camera sees: band-integrated solar radiance reflected by the target, in
//! W/(m²·sr), before any sensor effect.
//!
//! **Light.** The Sun is a distant source of irradiance `S·f` (`f` the lit fraction of its disc,
//! from the truth's eclipse model) from direction `ŝ`; with a nonzero angular radius each sample
//! aims its shadow ray at a random point of the disc, so shadow edges are soft and the
//! penumbra width is right. The Earth's reflected sunlight comes from [`super::earth`] as
//! irradiance on the surface's normal, shadowed by one ray towards the albedo-weighted mean
//! direction of the sunlit Earth when the surface faces that direction (a single-direction
//! visibility for an extended source: exact on surfaces that see the whole cap, approximate in
//! concave corners; a surface facing away sees only the cap's edge on its side and counts as
//! unshadowed). The Earth is never drawn.
//! **Fully lit** replaces both with the Sun's irradiance arriving from the camera itself: no
//! shadow can be seen, and eclipse does not apply.
//!
//! **Reflection.** Lambertian `ρ_d/π` plus a GGX microfacet lobe with Schlick's Fresnel and the
//! separable Smith shadowing term: `F·D·G / (4·(n·l)(n·v))`, for the Sun only (the Earth's light
//! is treated as diffuse).

use nalgebra::Vector3;
use rayon::prelude::*;

use std::sync::Arc;

use super::earth::EarthIrradianceMap;
use super::mesh::VisOptics;
use super::shadow::ShadowGrid;
use super::trace::{SampleRng, Sampling, Scene, SurfaceHit, Traced, View, trace};

/// The Sun's angular radius seen from 1 au, rad (0.2666°).
pub const SUN_ANGULAR_RADIUS_RAD: f64 = 4.653e-3;

/// The Earth's reflected light, ready for per-pixel lookups.
#[derive(Clone, Debug)]
pub struct EarthAlbedo {
    /// The frame's Earth light by normal (shared with the TIR band, which reads its infrared).
    pub map: Arc<EarthIrradianceMap>,
    /// Where the shadow ray for it points (unit, target frame).
    pub direction: Vector3<f64>,
}

/// Where light comes from.
#[derive(Clone, Debug)]
pub enum VisLight {
    Natural {
        /// Unit vector towards the Sun, target frame.
        sun_dir: Vector3<f64>,
        /// `S·f`, W/m².
        sun_irradiance_w_m2: f64,
        /// 0 for hard shadows.
        sun_angular_radius_rad: f64,
        earth: Option<EarthAlbedo>,
    },
    /// The Sun's irradiance arriving from the camera, no shadows, no eclipse.
    FullyLit { irradiance_w_m2: f64 },
}

/// Schlick's Fresnel reflectance.
fn fresnel(f0: f64, cos: f64) -> f64 {
    f0 + (1.0 - f0) * (1.0 - cos).clamp(0.0, 1.0).powi(5)
}

/// Smith's masking for GGX, one direction.
fn smith_g1(alpha2: f64, cos: f64) -> f64 {
    2.0 * cos / (cos + (alpha2 + (1.0 - alpha2) * cos * cos).sqrt())
}

/// The BRDF (1/sr) for light from `l` seen from `v` on a surface of normal `n`, all unit.
pub fn brdf(optics: &VisOptics, n: &Vector3<f64>, l: &Vector3<f64>, v: &Vector3<f64>) -> f64 {
    let (nl, nv) = (n.dot(l), n.dot(v));
    if nl <= 0.0 || nv <= 0.0 {
        return 0.0;
    }
    let diffuse = optics.diffuse / std::f64::consts::PI;
    if optics.specular <= 0.0 {
        return diffuse;
    }
    let h = (l + v).normalize();
    let nh = n.dot(&h).max(0.0);
    let alpha2 = (optics.roughness * optics.roughness).max(1e-8);
    let denom = nh * nh * (alpha2 - 1.0) + 1.0;
    let d = alpha2 / (std::f64::consts::PI * denom * denom);
    let g = smith_g1(alpha2, nl) * smith_g1(alpha2, nv);
    diffuse + fresnel(optics.specular, v.dot(&h)) * d * g / (4.0 * nl * nv)
}

/// A cone of directions about a unit axis, with the frame its samples are built in.
#[derive(Clone, Copy, Debug)]
struct Cone {
    axis: Vector3<f64>,
    radius: f64,
    cos_max: f64,
    /// [`super::perpendicular_pair`] of `axis`.
    frame: (Vector3<f64>, Vector3<f64>),
}

impl Cone {
    fn new(axis: &Vector3<f64>, radius: f64) -> Self {
        Self {
            axis: *axis,
            radius,
            cos_max: radius.cos(),
            frame: super::perpendicular_pair(axis),
        }
    }

    /// A direction within the cone, uniform in solid angle.
    fn sample(&self, rng: &mut SampleRng) -> Vector3<f64> {
        if self.radius <= 0.0 {
            return self.axis;
        }
        let cos = 1.0 - rng.uniform() * (1.0 - self.cos_max);
        let sin = (1.0 - cos * cos).max(0.0).sqrt();
        let phi = std::f64::consts::TAU * rng.uniform();
        let (u, w) = self.frame;
        cos * self.axis + sin * (phi.cos() * u + phi.sin() * w)
    }
}

/// What one frame's shading works out once: shortcuts for the shadow rays
/// ([`super::shadow`]: one grid for the Sun's disc, one for the Earth's albedo direction), the
/// Sun's cone, and the Earth's albedo irradiance on each triangle (its normal's map lookup).
#[derive(Clone, Debug, Default)]
pub struct VisShadows {
    pub sun: Option<ShadowGrid>,
    pub earth: Option<ShadowGrid>,
    sun_cone: Option<Cone>,
    /// W/m² per mesh triangle (empty without Earth light).
    earth_albedo_w_m2: Vec<f64>,
}

impl VisShadows {
    pub fn new(scene: &Scene, light: &VisLight) -> Self {
        match light {
            VisLight::FullyLit { .. } => Self::default(),
            VisLight::Natural {
                sun_dir,
                sun_irradiance_w_m2,
                sun_angular_radius_rad,
                earth,
            } => {
                let ((sun, earth_grid), earth_albedo_w_m2) = rayon::join(
                    || {
                        rayon::join(
                            || {
                                (*sun_irradiance_w_m2 > 0.0)
                                    .then(|| scene.shadow_grid(sun_dir, *sun_angular_radius_rad))
                            },
                            || earth.as_ref().map(|e| scene.shadow_grid(&e.direction, 0.0)),
                        )
                    },
                    || match earth {
                        Some(e) => (0..scene.target.mesh.triangles.len())
                            .into_par_iter()
                            .with_min_len(1024)
                            .map(|t| e.map.lookup(&scene.normal(t)).albedo_w_m2)
                            .collect(),
                        None => Vec::new(),
                    },
                );
                Self {
                    sun,
                    earth: earth_grid,
                    sun_cone: Some(Cone::new(sun_dir, *sun_angular_radius_rad)),
                    earth_albedo_w_m2,
                }
            }
        }
    }
}

/// Radiance (W/(m²·sr)) leaving a surface point towards the camera.
pub fn radiance(
    scene: &Scene,
    light: &VisLight,
    shadows: &VisShadows,
    hit: &SurfaceHit,
    rng: &mut SampleRng,
) -> f32 {
    let optics = &scene.target.materials[hit.material].vis;
    let (n, v) = (&hit.normal, &hit.to_camera);
    match light {
        VisLight::FullyLit { irradiance_w_m2 } => {
            (irradiance_w_m2 * n.dot(v).max(0.0) * brdf(optics, n, v, v)) as f32
        }
        VisLight::Natural {
            sun_dir,
            sun_irradiance_w_m2,
            sun_angular_radius_rad,
            earth,
        } => {
            let mut l_out = 0.0;
            let nl = n.dot(sun_dir);
            if *sun_irradiance_w_m2 > 0.0 && nl > 0.0 {
                let aim = match &shadows.sun_cone {
                    Some(cone) => cone.sample(rng),
                    None => Cone::new(sun_dir, *sun_angular_radius_rad).sample(rng),
                };
                if !scene.shadowed_with(shadows.sun.as_ref(), &hit.point, n, &aim) {
                    l_out += sun_irradiance_w_m2 * nl * brdf(optics, n, sun_dir, v);
                }
            }
            if let Some(earth) = earth {
                let e = match shadows.earth_albedo_w_m2.get(hit.triangle) {
                    Some(&e) => e,
                    None => earth.map.lookup(n).albedo_w_m2,
                };
                // One shadow ray towards the albedo-weighted direction, for surfaces that face
                // it; a surface facing away sees only the cap's edge on its own side, which a ray
                // through its own body cannot judge, so it counts as unshadowed.
                let faces = n.dot(&earth.direction) > 0.0;
                if e > 0.0
                    && !(faces
                        && scene.shadowed_with(
                            shadows.earth.as_ref(),
                            &hit.point,
                            n,
                            &earth.direction,
                        ))
                {
                    l_out += e * optics.diffuse / std::f64::consts::PI;
                }
            }
            l_out as f32
        }
    }
}

/// Renders the VIS radiance image of `view`.
pub fn render_vis(scene: &Scene, view: &View, light: &VisLight, sampling: &Sampling) -> Traced {
    let shadows = VisShadows::new(scene, light);
    trace(scene, view, sampling, |hit, rng| {
        radiance(scene, light, &shadows, hit, rng)
    })
}
