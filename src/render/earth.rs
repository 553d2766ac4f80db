//! Light from the Earth on a small body in low orbit: reflected sunlight (albedo) and the
//! Earth's own infrared, as irradiance on a surface of any orientation.
//!
//! **Model.** The Earth is a sphere of radius [`R_EARTH`] seen from distance `r` as a cap of
//! half-angle `θ` (`sin θ = R/r`, about 70° at 400 km). Every point of it is a Lambertian
//! reflector of albedo `a` lit by the full Sun, so a point whose local zenith makes angle `ζ`
//! with the Sun has radiance `a·S·max(0, cos ζ)/π`; the night side gives no albedo. Every point
//! also emits the outgoing long-wave radiation `M` uniformly, radiance `M/π`. The irradiance on a
//! surface of unit normal `n` is the cosine-weighted integral over the cap,
//! `E(n) = ∫ L(ω) max(0, n·ω) dω`, done by the midpoint rule in `cos φ` (φ measured from the
//! Earth's centre) and azimuth. What is left out and why:
//! - uniform albedo and OLR (no clouds, oceans or latitude dependence): the paper assumes the
//!   same;
//! - the atmosphere's thickness and limb brightening (a few per cent of the total);
//! - the target's own shadowing of the Earth's light, which the renderer handles separately with
//!   one shadow ray towards [`EarthLight::albedo_direction`].

use nalgebra::Vector3;

use crate::orbit::R_EARTH;

/// The Earth's optical constants (SPECS §10).
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EarthParams {
    /// Bond albedo, 0–1.
    pub albedo: f64,
    /// Solar irradiance at 1 au, W/m².
    pub solar_constant_w_m2: f64,
    /// Outgoing long-wave radiation at the top of the atmosphere, W/m².
    pub olr_w_m2: f64,
}

impl Default for EarthParams {
    fn default() -> Self {
        Self {
            albedo: 0.30,
            solar_constant_w_m2: 1361.0,
            olr_w_m2: 237.0,
        }
    }
}

/// Irradiance from the Earth on one surface, W/m².
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct EarthIrradiance {
    /// Reflected sunlight (solar spectrum).
    pub albedo_w_m2: f64,
    /// The Earth's thermal emission (long-wave).
    pub ir_w_m2: f64,
}

/// The Earth's light at one place and time, ready to be integrated over any normal.
#[derive(Clone, Debug)]
pub struct EarthLight {
    /// Quadrature directions (unit, from the body) with `L·dω` for albedo and IR.
    samples: Vec<([f64; 3], f64, f64)>,
    sin_theta: f64,
    albedo_direction: Option<Vector3<f64>>,
}

/// Default quadrature: 24 rings in `cos φ` × 48 azimuths. Against a 96 × 192 quadrature the
/// irradiance differs by 5e-4 of its largest value (measured; bound 1e-3 in
/// `tests::quadrature_converges_and_the_map_interpolates`).
pub const DEFAULT_RINGS: usize = 24;

impl EarthLight {
    /// `earth_dir` and `sun_dir`: unit vectors from the body towards the Earth's centre and the
    /// Sun, in any one frame (the results are in the same frame); `distance_m`: from the Earth's
    /// centre, > `R_EARTH`. `rings` sets the quadrature (azimuths = 2·rings).
    pub fn new(
        earth_dir: &Vector3<f64>,
        sun_dir: &Vector3<f64>,
        distance_m: f64,
        params: &EarthParams,
        rings: usize,
    ) -> Self {
        let e = earth_dir.normalize();
        let s = sun_dir.normalize();
        let sin_theta = (R_EARTH / distance_m).clamp(0.0, 1.0);
        let cos_theta = (1.0 - sin_theta * sin_theta).sqrt();
        // An orthonormal pair perpendicular to e.
        let (u, v) = super::perpendicular_pair(&e);
        let azimuths = 2 * rings.max(1);
        let rings = rings.max(1);
        let d_mu = (1.0 - cos_theta) / rings as f64;
        let d_psi = std::f64::consts::TAU / azimuths as f64;
        let d_omega = d_mu * d_psi;
        let l_ir = params.olr_w_m2 / std::f64::consts::PI;
        let l_alb0 = params.albedo * params.solar_constant_w_m2 / std::f64::consts::PI;
        let mut samples = Vec::with_capacity(rings * azimuths);
        let mut weighted_dir = Vector3::zeros();
        for i in 0..rings {
            let mu = cos_theta + (i as f64 + 0.5) * d_mu;
            let sin_phi = (1.0 - mu * mu).max(0.0).sqrt();
            // Distance along the ray to the sphere, in units of r: the nearer root.
            let t = mu - (sin_theta * sin_theta - sin_phi * sin_phi).max(0.0).sqrt();
            for j in 0..azimuths {
                let psi = (j as f64 + 0.5) * d_psi;
                let omega = mu * e + sin_phi * (psi.cos() * u + psi.sin() * v);
                // Outward normal of the Earth at the hit point, (t·ω − e)·r / R.
                let m = (t * omega - e) / sin_theta;
                let cos_zenith = m.dot(&s).max(0.0);
                let w_alb = l_alb0 * cos_zenith * d_omega;
                weighted_dir += w_alb * omega;
                samples.push(([omega.x, omega.y, omega.z], w_alb, l_ir * d_omega));
            }
        }
        let albedo_direction = (weighted_dir.norm() > 0.0).then(|| weighted_dir.normalize());
        Self {
            samples,
            sin_theta,
            albedo_direction,
        }
    }

    /// Irradiance on a surface of unit normal `n`.
    pub fn irradiance(&self, n: &Vector3<f64>) -> EarthIrradiance {
        let mut out = EarthIrradiance::default();
        for (w, alb, ir) in &self.samples {
            let c = n.x * w[0] + n.y * w[1] + n.z * w[2];
            if c > 0.0 {
                out.albedo_w_m2 += alb * c;
                out.ir_w_m2 += ir * c;
            }
        }
        out
    }

    /// Sine of the Earth's apparent half-angle.
    pub fn sin_half_angle(&self) -> f64 {
        self.sin_theta
    }

    /// The albedo-weighted mean direction of the sunlit Earth (where its reflected light comes
    /// from on average); `None` when no sunlit Earth is in view.
    pub fn albedo_direction(&self) -> Option<Vector3<f64>> {
        self.albedo_direction
    }
}

/// [`EarthLight::irradiance`] tabulated over all normals (latitude–longitude grid in the frame
/// of the inputs), for per-pixel lookups by bilinear interpolation.
#[derive(Clone, Debug)]
pub struct EarthIrradianceMap {
    lat_cells: usize,
    lon_cells: usize,
    /// `(lat_cells + 1) × (lon_cells + 1)` nodes, row-major by latitude from −90°.
    values: Vec<EarthIrradiance>,
}

impl EarthIrradianceMap {
    /// Tabulates `light` at `lat_cells + 1` latitudes × `lon_cells + 1` longitudes.
    pub fn new(light: &EarthLight, lat_cells: usize, lon_cells: usize) -> Self {
        let (lat_cells, lon_cells) = (lat_cells.max(1), lon_cells.max(1));
        let mut values = Vec::with_capacity((lat_cells + 1) * (lon_cells + 1));
        for i in 0..=lat_cells {
            let lat =
                -std::f64::consts::FRAC_PI_2 + std::f64::consts::PI * i as f64 / lat_cells as f64;
            for j in 0..=lon_cells {
                let lon =
                    -std::f64::consts::PI + std::f64::consts::TAU * j as f64 / lon_cells as f64;
                let n = Vector3::new(lat.cos() * lon.cos(), lat.cos() * lon.sin(), lat.sin());
                values.push(light.irradiance(&n));
            }
        }
        Self {
            lat_cells,
            lon_cells,
            values,
        }
    }

    /// Interpolated irradiance on a surface of unit normal `n`.
    pub fn lookup(&self, n: &Vector3<f64>) -> EarthIrradiance {
        let lat = n.z.clamp(-1.0, 1.0).asin();
        let lon = n.y.atan2(n.x);
        let fi = (lat + std::f64::consts::FRAC_PI_2) / std::f64::consts::PI * self.lat_cells as f64;
        let fj = (lon + std::f64::consts::PI) / std::f64::consts::TAU * self.lon_cells as f64;
        let i0 = (fi.floor() as usize).min(self.lat_cells - 1);
        let j0 = (fj.floor() as usize).min(self.lon_cells - 1);
        let (a, b) = (fi - i0 as f64, fj - j0 as f64);
        let stride = self.lon_cells + 1;
        let at = |i: usize, j: usize| self.values[i * stride + j];
        let mix = |p: EarthIrradiance, q: EarthIrradiance, t: f64| EarthIrradiance {
            albedo_w_m2: p.albedo_w_m2 + (q.albedo_w_m2 - p.albedo_w_m2) * t,
            ir_w_m2: p.ir_w_m2 + (q.ir_w_m2 - p.ir_w_m2) * t,
        };
        let lo = mix(at(i0, j0), at(i0, j0 + 1), b);
        let hi = mix(at(i0 + 1, j0), at(i0 + 1, j0 + 1), b);
        mix(lo, hi, a)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const R_400KM: f64 = R_EARTH + 400e3;

    /// A plate facing the Earth's centre receives `M·sin²θ` of IR (the view factor of a sphere
    /// from a plate facing it); the midpoint quadrature must reproduce it closely.
    #[test]
    fn nadir_ir_matches_the_view_factor() {
        let p = EarthParams::default();
        let light = EarthLight::new(&-Vector3::z(), &Vector3::x(), R_400KM, &p, DEFAULT_RINGS);
        let e = light.irradiance(&-Vector3::z());
        let s2 = (R_EARTH / R_400KM).powi(2);
        let want = p.olr_w_m2 * s2;
        let rel = (e.ir_w_m2 - want).abs() / want;
        println!(
            "nadir IR {:.4} W/m², closed form {want:.4} (rel {rel:.2e})",
            e.ir_w_m2
        );
        assert!(rel < 1e-3, "rel {rel}");
        // A plate facing away sees nothing.
        assert_eq!(light.irradiance(&Vector3::z()).ir_w_m2, 0.0);
    }

    /// Sun at the zenith of the sub-body point and the plate facing down: the albedo irradiance
    /// is below the uniform-disc bound `a·S·sin²θ` (points away from the sub-point are lit
    /// obliquely) and well above half of it at 400 km.
    #[test]
    fn albedo_at_noon_is_bounded_by_a_uniform_disc() {
        let p = EarthParams::default();
        let light = EarthLight::new(&-Vector3::z(), &Vector3::z(), R_400KM, &p, DEFAULT_RINGS);
        let e = light.irradiance(&-Vector3::z());
        let bound = p.albedo * p.solar_constant_w_m2 * (R_EARTH / R_400KM).powi(2);
        println!(
            "noon albedo {:.2} W/m², uniform-disc bound {bound:.2}",
            e.albedo_w_m2
        );
        assert!(e.albedo_w_m2 < bound && e.albedo_w_m2 > 0.6 * bound);
        let dir = light.albedo_direction().unwrap();
        assert!((dir + Vector3::z()).norm() < 1e-9, "{dir}");
        // Over the night side there is no albedo at all.
        let night = EarthLight::new(&-Vector3::z(), &-Vector3::z(), R_400KM, &p, DEFAULT_RINGS);
        assert_eq!(night.irradiance(&-Vector3::z()).albedo_w_m2, 0.0);
        assert!(night.albedo_direction().is_none());
    }

    #[test]
    fn quadrature_converges_and_the_map_interpolates() {
        let p = EarthParams::default();
        // Sun 60° from the zenith of the sub-body point, in a skew frame.
        let e = Vector3::new(0.2, -0.3, -0.9).normalize();
        let side = e.cross(&Vector3::x()).normalize();
        let s = (-0.5 * e + 0.75f64.sqrt() * side).normalize();
        let coarse = EarthLight::new(&e, &s, R_400KM, &p, DEFAULT_RINGS);
        let fine = EarthLight::new(&e, &s, R_400KM, &p, 96);
        // Errors are relative to the largest irradiance over the normals.
        let normals: Vec<Vector3<f64>> = (0..200)
            .map(|k| {
                let a = k as f64 * 2.399_963;
                let z = 1.0 - 2.0 * (k as f64 + 0.5) / 200.0;
                Vector3::new(
                    (1.0 - z * z).sqrt() * a.cos(),
                    (1.0 - z * z).sqrt() * a.sin(),
                    z,
                )
            })
            .collect();
        let scale = normals.iter().fold(EarthIrradiance::default(), |m, n| {
            let f = fine.irradiance(n);
            EarthIrradiance {
                albedo_w_m2: m.albedo_w_m2.max(f.albedo_w_m2),
                ir_w_m2: m.ir_w_m2.max(f.ir_w_m2),
            }
        });
        assert!(
            scale.albedo_w_m2 > 1.0,
            "some sunlit Earth is in view: {scale:?}"
        );
        let map = EarthIrradianceMap::new(&coarse, 64, 128);
        let (mut worst_q, mut worst_m) = (0.0f64, 0.0f64);
        for n in &normals {
            let (c, f, m) = (coarse.irradiance(n), fine.irradiance(n), map.lookup(n));
            worst_q = worst_q
                .max((c.albedo_w_m2 - f.albedo_w_m2).abs() / scale.albedo_w_m2)
                .max((c.ir_w_m2 - f.ir_w_m2).abs() / scale.ir_w_m2);
            worst_m = worst_m
                .max((m.albedo_w_m2 - c.albedo_w_m2).abs() / scale.albedo_w_m2)
                .max((m.ir_w_m2 - c.ir_w_m2).abs() / scale.ir_w_m2);
        }
        println!("quadrature {worst_q:.2e}, map {worst_m:.2e} of the largest value");
        assert!(worst_q < 1e-3, "{worst_q}");
        assert!(worst_m < 1e-3, "{worst_m}");
    }
}
