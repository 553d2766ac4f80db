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
use super::trace::{FrameSetup, SampleRng, Sampling, Scene, SurfaceHit, Traced, View, Visibility};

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
    let lobe = Lobe::new(optics);
    let nl = n.dot(l);
    lobe.eval(n, l, v, nl, smith_g1(lobe.alpha2, nl))
}

/// `(√a, √b)`, both in one SSE2 instruction on x86-64 (its baseline): the same correctly
/// rounded roots as two scalar ones, for one root's wait. The shading loop's two roots per
/// sample otherwise queue on the one unit, and a 1-spp VIS frame's profile showed the most
/// time of any of its lines on the instructions just after them.
#[inline(always)]
fn sqrt_pair(a: f64, b: f64) -> (f64, f64) {
    #[cfg(target_arch = "x86_64")]
    {
        use std::arch::x86_64::{_mm_cvtsd_f64, _mm_set_pd, _mm_sqrt_pd, _mm_unpackhi_pd};
        // SAFETY: SSE2 is part of x86-64.
        unsafe {
            let r = _mm_sqrt_pd(_mm_set_pd(b, a));
            (_mm_cvtsd_f64(r), _mm_cvtsd_f64(_mm_unpackhi_pd(r, r)))
        }
    }
    #[cfg(not(target_arch = "x86_64"))]
    (a.sqrt(), b.sqrt())
}

/// A material's [`brdf`] with its constants worked out once.
#[derive(Clone, Copy, Debug)]
struct Lobe {
    /// `ρ_d/π`, 1/sr.
    diffuse: f64,
    /// Schlick's `F0`.
    specular: f64,
    /// GGX `α²`.
    alpha2: f64,
}

impl Lobe {
    fn new(optics: &VisOptics) -> Self {
        Self {
            diffuse: optics.diffuse / std::f64::consts::PI,
            specular: optics.specular,
            alpha2: (optics.roughness * optics.roughness).max(1e-8),
        }
    }

    /// The BRDF given `nl = n·l` and `g1_l`, Smith's masking towards `l` (per triangle and
    /// light, so worked out once a frame).
    #[inline]
    fn eval(
        &self,
        n: &Vector3<f64>,
        l: &Vector3<f64>,
        v: &Vector3<f64>,
        nl: f64,
        g1_l: f64,
    ) -> f64 {
        let nv = n.dot(v);
        if nl <= 0.0 || nv <= 0.0 {
            return 0.0;
        }
        if self.specular <= 0.0 {
            return self.diffuse;
        }
        // With the half vector h = (l + v)/|l + v| and |l + v|² = 2·(1 + l·v) = 2c:
        // n·h = (n·l + n·v)/√(2c) and v·h = √(c/2), so h itself is never formed, and
        // D·G/(4·(n·l)(n·v)) gathers into one quotient:
        //   D = α²/(π·q²) with q = (n·h)²(α² − 1) + 1 = m/(2c), m = (n·l + n·v)²(α² − 1) + 2c;
        //   G = G1(l)·2(n·v)/((n·v) + s), s = √(α² + (1 − α²)(n·v)²);
        //   D·G/(4(n·l)(n·v)) = 2·α²·G1(l)·c² / (π·m²·(n·l)·((n·v) + s)).
        // (c > 0 and q ≥ α² > 0 whenever n·l > 0 and n·v > 0.)
        let alpha2 = self.alpha2;
        let c = 1.0 + l.dot(v);
        let sum = nl + nv;
        let m = sum * sum * (alpha2 - 1.0) + 2.0 * c;
        let (s, vh) = sqrt_pair(alpha2 + (1.0 - alpha2) * nv * nv, 0.5 * c);
        let dg = 2.0 * alpha2 * g1_l * c * c / (std::f64::consts::PI * m * m * nl * (nv + s));
        self.diffuse + fresnel(self.specular, vh) * dg
    }
}

/// What a triangle (flat, one material) takes from a frame's natural light, per sample the same.
#[derive(Clone, Copy, Debug)]
struct TriangleLight {
    lobe: Lobe,
    /// `n·ŝ`, the Sun's cosine.
    sun_nl: f64,
    /// Smith's masking towards the Sun.
    sun_g1: f64,
    /// The Earth's albedo radiance `E·ρ_d/π`, W/(m²·sr), when its irradiance `E` is positive.
    earth: Option<f64>,
    /// Whether the surface faces the albedo direction (and so takes its shadow ray).
    faces_earth: bool,
    /// Whether the Sun's grid rules every point of the triangle lit ([`ShadowGrid::clear_over`]):
    /// its samples then skip the grid's query, which would say the same.
    sun_clear: bool,
    /// The same of the albedo direction's grid.
    earth_clear: bool,
}

impl TriangleLight {
    /// Triangle `t` under the Sun towards `sun_dir` and the Earth's albedo `earth`.
    fn new(scene: &Scene, t: usize, sun_dir: &Vector3<f64>, earth: Option<&EarthAlbedo>) -> Self {
        let n = scene.normal(t);
        let optics = &scene.target.materials[scene.target.mesh.triangles[t].material as usize].vis;
        let lobe = Lobe::new(optics);
        let sun_nl = n.dot(sun_dir);
        let (earth_l, faces_earth) = match earth {
            Some(earth) => {
                let e = earth.map.lookup(&n).albedo_w_m2;
                (
                    (e > 0.0).then(|| e * optics.diffuse / std::f64::consts::PI),
                    n.dot(&earth.direction) > 0.0,
                )
            }
            None => (None, false),
        };
        Self {
            lobe,
            sun_nl,
            sun_g1: smith_g1(lobe.alpha2, sun_nl),
            earth: earth_l,
            faces_earth,
            sun_clear: false,
            earth_clear: false,
        }
    }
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

    /// A direction within the cone, uniform in solid angle: a point `(x, y)` uniform in the
    /// unit disc (by rejection from the square, 8/π ≈ 2.5 numbers of the stream on average)
    /// gives both the azimuth, `(x, y)/r`, and the cosine, `1 − r²·(1 − cos_max)` (uniform in
    /// `[cos_max, 1]` since `r²` is uniform in `[0, 1]`), without a sine or cosine.
    fn sample(&self, rng: &mut SampleRng) -> Vector3<f64> {
        if self.radius <= 0.0 {
            return self.axis;
        }
        let (x, y, r2) = loop {
            let (x, y) = (2.0 * rng.uniform() - 1.0, 2.0 * rng.uniform() - 1.0);
            let r2 = x * x + y * y;
            if r2 <= 1.0 && r2 > 0.0 {
                break (x, y, r2);
            }
        };
        let one_minus_cos = r2 * (1.0 - self.cos_max);
        let cos = 1.0 - one_minus_cos;
        // sin² = (1 − cos)(1 + cos), over r² for the unit azimuth: (1 − cos)/r² is
        // `1 − cos_max` itself, so no division.
        let sin_over_r = ((1.0 - self.cos_max) * (2.0 - one_minus_cos)).sqrt();
        let (u, w) = self.frame;
        cos * self.axis + sin_over_r * (x * u + y * w)
    }
}

/// What one frame's shading works out once: shortcuts for the shadow rays
/// ([`super::shadow`]: one grid for the Sun's disc, one for the Earth's albedo direction), the
/// Sun's cone, and what each triangle takes from the light (its cosines, its material's
/// constants, the Earth's albedo irradiance from its normal's map lookup).
#[derive(Clone, Debug, Default)]
pub struct VisShadows {
    pub sun: Option<ShadowGrid>,
    pub earth: Option<ShadowGrid>,
    sun_cone: Option<Cone>,
    /// Per mesh triangle (empty under [`VisLight::FullyLit`]); `None` for a triangle turned
    /// away from the camera, which no camera ray can meet (worked out on the spot should one be
    /// shaded all the same).
    triangles: Vec<Option<TriangleLight>>,
}

impl VisShadows {
    /// The frame's shortcuts for a camera at `eye` (target frame).
    pub fn new(scene: &Scene, light: &VisLight, eye: &Vector3<f64>) -> Self {
        match light {
            VisLight::FullyLit { .. } => Self::default(),
            VisLight::Natural {
                sun_dir,
                sun_irradiance_w_m2,
                sun_angular_radius_rad,
                earth,
            } => {
                let ((sun, earth_grid), mut triangles) = rayon::join(
                    || {
                        rayon::join(
                            || {
                                (*sun_irradiance_w_m2 > 0.0)
                                    .then(|| scene.shadow_grid(sun_dir, *sun_angular_radius_rad))
                            },
                            || earth.as_ref().map(|e| scene.shadow_grid(&e.direction, 0.0)),
                        )
                    },
                    || {
                        (0..scene.target.mesh.triangles.len())
                            .into_par_iter()
                            .with_min_len(1024)
                            .map(|t| {
                                // Only camera rays meet a triangle, front faces only: one
                                // turned away from the eye (by a margin far beyond rounding)
                                // is never shaded.
                                let [a, ..] = scene.target.mesh.corners(t);
                                let seen = scene.normal(t).dot(&(eye - a)) > -1e-9;
                                seen.then(|| TriangleLight::new(scene, t, sun_dir, earth.as_ref()))
                            })
                            .collect::<Vec<_>>()
                    },
                );
                // The triangles each grid rules lit as a whole.
                if sun.is_some() || earth_grid.is_some() {
                    triangles
                        .par_iter_mut()
                        .enumerate()
                        .with_min_len(1024)
                        .for_each(|(i, t)| {
                            let Some(t) = t else { return };
                            let corners = scene.target.mesh.corners(i);
                            t.sun_clear = t.sun_nl > 0.0
                                && sun.as_ref().is_some_and(|g| g.clear_over(&corners));
                            t.earth_clear = t.faces_earth
                                && t.earth.is_some()
                                && earth_grid.as_ref().is_some_and(|g| g.clear_over(&corners));
                        });
                }
                Self {
                    sun,
                    earth: earth_grid,
                    sun_cone: Some(Cone::new(sun_dir, *sun_angular_radius_rad)),
                    triangles,
                }
            }
        }
    }
}

/// Radiance (W/(m²·sr)) leaving a surface point towards the camera.
#[inline]
pub fn radiance(
    scene: &Scene,
    light: &VisLight,
    shadows: &VisShadows,
    hit: &SurfaceHit,
    rng: &mut SampleRng,
) -> f32 {
    let (n, v) = (&hit.normal, &hit.to_camera);
    match light {
        VisLight::FullyLit { irradiance_w_m2 } => {
            let optics = &scene.target.materials[hit.material].vis;
            (irradiance_w_m2 * n.dot(v).max(0.0) * brdf(optics, n, v, v)) as f32
        }
        VisLight::Natural {
            sun_dir,
            sun_irradiance_w_m2,
            sun_angular_radius_rad,
            earth,
        } => {
            let fallback;
            let t = match shadows.triangles.get(hit.triangle) {
                Some(Some(t)) => t,
                _ => {
                    fallback = TriangleLight::new(scene, hit.triangle, sun_dir, earth.as_ref());
                    &fallback
                }
            };
            let mut l_out = 0.0;
            if *sun_irradiance_w_m2 > 0.0 && t.sun_nl > 0.0 {
                // The disc is sampled only when the grid cannot rule the point lit on its own
                // (the sample's stream is not used after it).
                let aim = || match &shadows.sun_cone {
                    Some(cone) => cone.sample(rng),
                    None => Cone::new(sun_dir, *sun_angular_radius_rad).sample(rng),
                };
                if t.sun_clear || !scene.shadowed_aimed(shadows.sun.as_ref(), &hit.point, n, aim) {
                    l_out += sun_irradiance_w_m2
                        * t.sun_nl
                        * t.lobe.eval(n, sun_dir, v, t.sun_nl, t.sun_g1);
                }
            }
            if let (Some(earth), Some(earth_l)) = (earth, t.earth) {
                // One shadow ray towards the albedo-weighted direction, for surfaces that face
                // it; a surface facing away sees only the cap's edge on its own side, which a ray
                // through its own body cannot judge, so it counts as unshadowed.
                if !(t.faces_earth
                    && !t.earth_clear
                    && scene.shadowed_with(shadows.earth.as_ref(), &hit.point, n, &earth.direction))
                {
                    l_out += earth_l;
                }
            }
            l_out as f32
        }
    }
}

/// Renders the VIS radiance image of `view`.
pub fn render_vis(scene: &Scene, view: &View, light: &VisLight, sampling: &Sampling) -> Traced {
    // The lights' set-up and the camera's (projection, bands) are independent: build them at once.
    let eye = view.target_from_cam.isometry().translation.vector;
    let (shadows, setup) = rayon::join(
        || VisShadows::new(scene, light, &eye),
        || FrameSetup::new(scene, view, sampling, Visibility::Raster),
    );
    setup.trace(|hit, rng| radiance(scene, light, &shadows, hit, rng))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Both roots of the packed pair are the scalar roots, bit for bit: random magnitudes over
    /// the whole range, and zeros, subnormals, infinity and negative inputs (NaN both ways).
    #[test]
    fn a_pair_of_roots_is_two_roots() {
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
        let special = [
            0.0,
            -0.0,
            5e-324,
            2.2e-308,
            1.0,
            f64::INFINITY,
            -1.0,
            f64::NAN,
        ];
        let mut values: Vec<f64> = (0..20_000)
            .map(|_| rng.random::<f64>() * 10f64.powi(rng.random_range(-300..300)))
            .collect();
        values.extend(special);
        let same = |x: f64, y: f64| x.to_bits() == y.to_bits() || (x.is_nan() && y.is_nan());
        for (k, &a) in values.iter().enumerate() {
            let b = values[(k * 7919 + 13) % values.len()];
            let (ra, rb) = sqrt_pair(a, b);
            assert!(
                same(ra, a.sqrt()) && same(rb, b.sqrt()),
                "roots of {a:e}, {b:e}"
            );
        }
    }

    /// The BRDF's gathered quotient (no half vector formed) equals the textbook form with the
    /// half vector, `ρ_d/π + F(v·h)·D(n·h)·G1(l)·G1(v)/(4(n·l)(n·v))`, to rounding: random
    /// directions on both sides, rough and sharp lobes.
    #[test]
    fn brdf_matches_the_half_vector_form() {
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        let unit = |rng: &mut rand_chacha::ChaCha8Rng| {
            Vector3::new(
                rng.random_range(-1.0..1.0),
                rng.random_range(-1.0..1.0),
                rng.random_range(-1.0..1.0),
            )
            .normalize()
        };
        // Near the lobe's peak both forms take `q ≈ α²` as a difference of terms of order one,
        // so each loses about log10(1/α²) digits: rounding of a few 1e-15 over α², plus 1e-13
        // for the rest. Measured worst (this seed): 6.4e-12 at α = 0.02, 2.0e-13 at 0.15,
        // 9.5e-14 at 0.6, 3.7e-15 at 1.
        let tolerance = |a2: f64| 1e-13 + 4e-15 / a2;
        let (mut compared, mut worst) = (0, 0f64);
        for roughness in [0.02, 0.15, 0.6, 1.0] {
            let optics = VisOptics {
                diffuse: 0.3,
                specular: 0.05,
                roughness,
            };
            let a2 = roughness * roughness;
            for _ in 0..20_000 {
                let (n, l, v) = (unit(&mut rng), unit(&mut rng), unit(&mut rng));
                let (nl, nv) = (n.dot(&l), n.dot(&v));
                let want = if nl <= 0.0 || nv <= 0.0 {
                    0.0
                } else {
                    let h = (l + v).normalize();
                    let nh = n.dot(&h);
                    let q = nh * nh * (a2 - 1.0) + 1.0;
                    let d = a2 / (std::f64::consts::PI * q * q);
                    let g = smith_g1(a2, nl) * smith_g1(a2, nv);
                    0.3 / std::f64::consts::PI + fresnel(0.05, v.dot(&h)) * d * g / (4.0 * nl * nv)
                };
                let got = brdf(&optics, &n, &l, &v);
                let rel = (got - want).abs() / want.max(1e-300);
                assert!(
                    (want == 0.0 && got == 0.0) || rel < tolerance(a2),
                    "n {n:?} l {l:?} v {v:?} α {roughness}: {got} against {want}"
                );
                compared += (want > 0.0) as usize;
                worst = worst.max(if want > 0.0 { rel } else { 0.0 });
            }
            println!("α {roughness}: worst relative difference {worst:.2e}");
            worst = 0.0;
        }
        assert!(compared > 10_000, "{compared} lit pairs");
    }

    /// The Sun's cone is sampled uniformly in solid angle: every direction is unit and within
    /// the cone; `1 − cos` (uniform in `[0, 1 − cos_max]`) has the right mean and quartiles; the
    /// azimuth is uniform (each quadrant a quarter, no mean drift). 200,000 draws; the bounds are
    /// about five standard errors.
    #[test]
    fn cone_samples_are_uniform_in_solid_angle() {
        let axis = Vector3::new(0.3, -0.5, 0.8).normalize();
        let cone = Cone::new(&axis, 0.05);
        let (u, w) = cone.frame;
        let n = 200_000;
        let (mut sum, mut below_quartile, mut quadrants) = (0.0, 0usize, [0usize; 4]);
        let mut drift = Vector3::zeros();
        let span = 1.0 - cone.cos_max;
        for i in 0..n {
            let mut rng = SampleRng::new(7, i, 0);
            let d = cone.sample(&mut rng);
            assert!((d.norm() - 1.0).abs() < 1e-12, "not unit: {}", d.norm());
            let x = (1.0 - d.dot(&axis)) / span;
            assert!((-1e-9..=1.0 + 1e-9).contains(&x), "outside the cone: {x}");
            sum += x;
            below_quartile += (x < 0.25) as usize;
            let (a, b) = (d.dot(&u), d.dot(&w));
            quadrants[(a >= 0.0) as usize * 2 + (b >= 0.0) as usize] += 1;
            drift += d - axis * d.dot(&axis);
        }
        let n = n as f64;
        // Uniform on [0, 1]: mean ½ (σ/√n = 6.5e-4), P(x < ¼) = ¼ (σ/√n ≈ 9.7e-4).
        assert!(
            (sum / n - 0.5).abs() < 3.5e-3,
            "mean of (1 − cos)/span {}",
            sum / n
        );
        assert!((below_quartile as f64 / n - 0.25).abs() < 5e-3);
        for q in quadrants {
            assert!(
                (q as f64 / n - 0.25).abs() < 5e-3,
                "quadrants {quadrants:?}"
            );
        }
        // The mean sideways component is zero (σ ≈ 0.05·0.5/√n ≈ 8e-5 per axis).
        assert!(
            drift.norm() / n < 4e-4,
            "azimuth drift {}",
            drift.norm() / n
        );
    }
}
