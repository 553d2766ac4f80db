//! The two cameras' detectors: scene radiance in, digital numbers out.
//!
//! The renderer hands each camera a [`GrayF32`] of scene radiance in W/(m²·sr), 0 for deep
//! space: for VIS the solar-band radiance (a Lambertian plate of reflectance ρ facing the Sun is
//! `ρ·1361/π ≈ 433·ρ`), for TIR the in-band (7.5–13.5 µm) radiance. Each sensor returns a
//! [`SensorFrame`]: the raw ADC output (`u16`) and the 8-bit image the rest of the pipeline uses.
//!
//! # VIS ([`VisSensor`])
//!
//! A linear detector with a fixed exposure (no auto-exposure, so brightness is comparable frame
//! to frame). With `L_fs` the full-scale radiance, `M = 2^bits − 1` the top raw code, `B` the
//! black level and `g = (M − B)/255` raw counts per 8-bit DN:
//!
//! ```text
//! raw = clamp(round(B + (M − B)·L'/L_fs + g·σ₈·n), 0, M),      n ~ N(0, 1) per pixel and frame
//! dn8 = clamp(round((raw − B)/g), 0, 255)
//! ```
//!
//! where `L'` is the radiance after bloom and `σ₈` the read noise in 8-bit DN. The 8-bit image is
//! linear in radiance (no gamma: the pipeline's CLAHE does the contrast work, and a linear image
//! keeps the threshold mask's meaning fixed). Rounding is to nearest, ties to even.
//!
//! **Bloom and glare** ([`bloom`]). Light above `t·L_fs` (the threshold, `t = 1` by default:
//! what the clip would destroy) is partly redistributed: with `E = max(0, L − t·L_fs)`,
//!
//! ```text
//! L' = L − s·E + s·((1 − w)·G_core ⊗ E + w·G_halo ⊗ E)
//! ```
//!
//! `s` the strength, `w` the halo's weight, `G` normalised Gaussians truncated at 3σ, zero
//! outside the frame. **Conserved:** the total radiance·pixels (the flux on the focal plane)
//! before the clip, exactly except what falls off the frame; the bloom only moves light. With
//! `t ≥ 1` a source pixel keeps `(1 − s)L + s·t·L_fs + … ≥ L_fs`, so it still saturates. The
//! spread is computed only over the rows and columns the excess reaches, so frames without
//! saturation pay nothing and small glints little.
//!
//! # TIR ([`TirSensor`])
//!
//! An uncooled microbolometer after its factory non-uniformity correction, linear in in-band
//! radiance. With `R` the responsivity (DN per W/(m²·sr)), `S = R·dL/dT(T_ref)` (DN per K at the
//! reference scene temperature) and `D₀` the code of a zero-radiance scene:
//!
//! ```text
//! L_b  = G_σ ⊗ L                                  optics blur (BORDER_REFLECT_101)
//! dn14 = clamp(round(D₀ + (1 + gᶜ_x)(1 + gᵖ_xy)·R·L_b + S·(oᶜ_x + oʳ_y + oᵖ_xy) + S·NETD·n), 0, 2¹⁴ − 1)
//! ```
//!
//! `gᶜ, gᵖ` the column and pixel gain errors (fractions), `oᶜ, oʳ, oᵖ` the column, row and pixel
//! offsets in K-equivalent at `T_ref` (SPECS §10), all drawn once per camera seed and fixed for
//! every frame; `n` the temporal noise, new each frame. `R` puts the in-band radiance of a
//! blackbody at `full_scale_temperature_k` on the top code. The temporal noise is NETD·S, so a
//! scene at `T_ref` sees exactly the NETD in K-equivalent; colder scenes (smaller dL/dT) see
//! more kelvins of noise, as real microbolometers do.
//!
//! **The 8-bit mapping** is **fixed** (the same for every frame and scenario), by a lookup table
//! over the 2¹⁴ codes. The default, [`Map8::LinearTemperature`], is linear in *brightness
//! temperature* (the blackbody temperature of the code's nominal radiance, through
//! [`BandTable::temperature`]) over a window of 160–420 K. Why fixed: a feature tracker needs the
//! same surface at the same temperature to give the same grey level in every frame (no AGC
//! flicker when a hot array enters the field of view), and deep space (≈ 3 K, zero radiance)
//! always maps to 0, so the threshold mask keeps working. Why in temperature: the target's parts
//! span ≈ 170–400 K and in-band radiance grows ≈ 100× over that span, so a window linear in
//! radiance (0 to 420 K) would put everything below ≈ 220 K under the mask's 12 DN threshold
//! (200 K → 6 DN); linear in temperature gives 0.98 DN per K everywhere (200 K → 39 DN,
//! 300 K → 137 DN). The low end, 160 K (the first DN at 160.5 K, 1.11 W/(m²·sr)), sits 5σ of the
//! dark background's noise and FPN (0.25 K-equivalent = 0.22 W/(m²·sr)) above zero radiance,
//! so the sky stays black.
//! [`Map8::LinearRadiance`] is the radiometric alternative. The other alternative, scene-adaptive
//! gain (percentile stretch per frame, as most cameras' AGC does), gives more contrast on a
//! narrow scene but breaks photometric consistency between frames; it is not implemented.
//!
//! # Determinism
//!
//! Every random draw comes from ChaCha8 keyed by (camera seed, purpose, frame, band of 16 rows),
//! so a frame's noise depends only on its inputs, not on the order frames are exposed in nor on
//! the number of threads (the bands run in parallel with rayon). The FPN comes from the camera
//! seed alone, one key per component, and every component is drawn even when its sigma is 0, so
//! changing one sigma never reshuffles another.
//!
//! # Left out
//!
//! Photon shot noise and dark current (VIS), the microbolometer's dependence on its own
//! temperature and shutter-based NUC drift, dead pixels, lens vignetting and distortion, TIR
//! bloom (the paper's TIR glints are weak), smear and rolling shutter.
//!
//! # Speed
//!
//! Measured once in release on the 2-core development machine (shared, not a bench): a 1024²
//! VIS frame 7.7 ms on one thread (8.7 ms with a 10×10 glint, 12 ms with a 200×200 saturated
//! block), ≈ 4.5 ms on two; a 640×512 TIR frame 3.2 ms on one thread, 2.3 ms on two;
//! [`TirSensor::new`] ≈ 10 ms (the FPN and the table). The normal draws (rand_distr's `f64`
//! ziggurat on ChaCha8, ≈ 4.8 ns each) are most of it.
//!
//! Measured statistics (noise, FPN, bloom conservation, mapping) are in `tests/sensor.rs`.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::imgproc::filters::{Border, GaussianKernel, gaussian_blur};
use crate::imgproc::{Gray, GrayF32, GrayU8, GrayU16, ImageError};
use crate::num::larger;
use crate::render::planck::{BandTable, PlanckError, TIR_BAND_M};

/// Rows per noise band: each band has its own random stream, so bands can run in parallel
/// without changing the result.
const BAND_ROWS: usize = 16;

/// Purposes in the random key (ASCII tags), so VIS, TIR and the FPN never share a stream.
const TAG_VIS_READ: u64 = u64::from_le_bytes(*b"VISREAD\0");
const TAG_TIR_TEMPORAL: u64 = u64::from_le_bytes(*b"TIRTEMP\0");
const TAG_TIR_FPN: u64 = u64::from_le_bytes(*b"TIRFPN\0\0");

/// A ChaCha8 stream keyed by the camera seed, a purpose tag and two indices.
fn keyed_rng(seed: u64, tag: u64, a: u64, b: u64) -> ChaCha8Rng {
    let mut key = [0u8; 32];
    for (chunk, v) in key.chunks_exact_mut(8).zip([seed, tag, a, b]) {
        chunk.copy_from_slice(&v.to_le_bytes());
    }
    ChaCha8Rng::from_seed(key)
}

/// Which camera an error comes from.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Camera {
    Vis,
    Tir,
}

impl std::fmt::Display for Camera {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Camera::Vis => "VIS",
            Camera::Tir => "TIR",
        })
    }
}

/// Why a sensor could not be built or could not expose a frame.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SensorError {
    #[error("{camera} sensor: parameter `{field}` = {value} is invalid: {reason}")]
    Param {
        camera: Camera,
        field: &'static str,
        value: String,
        reason: &'static str,
    },
    #[error(
        "{camera} sensor: radiance at pixel (x = {x}, y = {y}) is {value} W/(m²·sr); it must be finite and ≥ 0"
    )]
    Radiance {
        camera: Camera,
        x: usize,
        y: usize,
        value: f32,
    },
    #[error(
        "{camera} sensor: the radiance image is {width}×{height}, the detector is {detector_width}×{detector_height}"
    )]
    Size {
        camera: Camera,
        width: usize,
        height: usize,
        detector_width: usize,
        detector_height: usize,
    },
    #[error("{camera} sensor: the radiance image is empty ({width}×{height})")]
    Empty {
        camera: Camera,
        width: usize,
        height: usize,
    },
    #[error("{camera} sensor: {source}")]
    Band {
        camera: Camera,
        #[source]
        source: PlanckError,
    },
    #[error("{camera} sensor: {source}")]
    Image {
        camera: Camera,
        #[source]
        source: ImageError,
    },
}

fn param_error(
    camera: Camera,
    field: &'static str,
    value: impl ToString,
    reason: &'static str,
) -> SensorError {
    SensorError::Param {
        camera,
        field,
        value: value.to_string(),
        reason,
    }
}

/// `Ok` when `v` is finite and ≥ 0.
fn check_non_negative(camera: Camera, field: &'static str, v: f64) -> Result<(), SensorError> {
    if v >= 0.0 && v.is_finite() {
        Ok(())
    } else {
        Err(param_error(camera, field, v, "must be finite and ≥ 0"))
    }
}

fn check_positive(camera: Camera, field: &'static str, v: f64) -> Result<(), SensorError> {
    if v > 0.0 && v.is_finite() {
        Ok(())
    } else {
        Err(param_error(camera, field, v, "must be finite and > 0"))
    }
}

fn check_unit(camera: Camera, field: &'static str, v: f64) -> Result<(), SensorError> {
    if (0.0..=1.0).contains(&v) {
        Ok(())
    } else {
        Err(param_error(camera, field, v, "must be in [0, 1]"))
    }
}

/// The image's largest sample; errors for an empty image or the first (row-major) pixel that is
/// negative or not finite. One branch-free pass (the common case), a second only to locate a
/// bad pixel.
fn check_radiance(camera: Camera, radiance: &GrayF32) -> Result<f32, SensorError> {
    let (width, height) = radiance.size();
    if radiance.is_empty() {
        return Err(SensorError::Empty {
            camera,
            width,
            height,
        });
    }
    let ok = |v: f32| (0.0..f32::INFINITY).contains(&v);
    // Eight lanes of selects (not `f32::max`, whose NaN rule does not vectorise), so the pass
    // runs at memory speed; a NaN fails `ok`.
    let (mut good, mut max) = ([true; 8], [0f32; 8]);
    let chunks = radiance.data().chunks_exact(8);
    let rest = chunks.remainder();
    for c in chunks {
        for k in 0..8 {
            good[k] &= ok(c[k]);
            max[k] = larger(max[k], c[k]);
        }
    }
    for (k, &v) in rest.iter().enumerate() {
        good[k] &= ok(v);
        max[k] = larger(max[k], v);
    }
    if good.iter().all(|&g| g) {
        return Ok(max.iter().fold(0f32, |a, &b| larger(a, b)));
    }
    let i = radiance.data().iter().position(|&v| !ok(v)).unwrap_or(0);
    Err(SensorError::Radiance {
        camera,
        x: i % width,
        y: i / width,
        value: radiance.data()[i],
    })
}

/// Fills `out` with standard normal draws (rand_distr's ziggurat, in `f64`, rounded to `f32`).
fn fill_normals(rng: &mut ChaCha8Rng, out: &mut [f32]) {
    for o in out {
        let n: f64 = rng.sample(StandardNormal);
        *o = n as f32;
    }
}

/// `round(clamp(v, 0, top))` for `top < 2²³`, to nearest with ties to even: adding 2²³ leaves
/// the rounded integer in the low mantissa bits. Unlike `round` (a library call on the default
/// x86-64 target) or a saturating cast (scalar there), this vectorises.
#[inline]
fn round_clamped(v: f32, top: f32) -> u32 {
    const TWO_23: f32 = 8_388_608.0;
    (v.clamp(0.0, top) + TWO_23).to_bits() - TWO_23.to_bits()
}

/// An ADC code: [`round_clamped`] into a `u16` (`top ≤ 65535`).
#[inline]
fn adc(v: f32, top: f32) -> u16 {
    round_clamped(v, top) as u16
}

/// What a sensor returns for one frame.
#[derive(Clone, Debug, PartialEq)]
pub struct SensorFrame {
    /// The ADC output: VIS `0..=2^raw_bits − 1`, TIR `0..=2^adc_bits − 1`.
    pub raw: GrayU16,
    /// The 8-bit image the pipeline uses.
    pub image: GrayU8,
    /// Pixels at the top raw code.
    pub saturated_pixels: usize,
}

impl SensorFrame {
    fn new(width: usize, height: usize) -> Self {
        Self {
            raw: Gray::new(width, height),
            image: Gray::new(width, height),
            saturated_pixels: 0,
        }
    }

    /// Resizes both images to `width × height` if needed (contents then unspecified).
    fn fit(&mut self, width: usize, height: usize) {
        if self.raw.size() != (width, height) {
            self.raw = Gray::new(width, height);
        }
        if self.image.size() != (width, height) {
            self.image = Gray::new(width, height);
        }
    }
}

// ---------------------------------------------------------------------------------------------
// VIS

/// Glare and bloom of over-exposed pixels (see the module doc for the equation).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct BloomParams {
    /// Radiance above `threshold_fraction · full_scale_radiance` blooms, > 0 (1: only what the
    /// clip would lose).
    pub threshold_fraction: f64,
    /// Fraction of the excess that is spread, 0–1 (0: no bloom); the rest stays in the pixel.
    pub strength: f64,
    /// σ of the narrow core of the spread (sensor blooming, lens core), px, ≥ 0.
    pub core_sigma_px: f64,
    /// σ of the wide halo (lens glare), px, ≥ 0.
    pub halo_sigma_px: f64,
    /// Fraction of the spread energy in the halo, 0–1.
    pub halo_weight: f64,
}

impl Default for BloomParams {
    /// Only light above saturation blooms; a quarter of it is spread, 70 % into a σ = 2 px core
    /// and 30 % into a σ = 12 px halo. A 7×7 glint at 10× full scale then falls from 255 to
    /// ≈ 90 DN (8-bit) 2 px outside its edge and leaves a halo of ≈ 6 DN at 10 px and ≈ 2 DN at
    /// 20 px; a 10×10 glint at 20× saturates 132 px and haloes ≈ 25 DN at 10 px. Untuned until
    /// the renderer's glints exist.
    fn default() -> Self {
        Self {
            threshold_fraction: 1.0,
            strength: 0.25,
            core_sigma_px: 2.0,
            halo_sigma_px: 12.0,
            halo_weight: 0.3,
        }
    }
}

/// The VIS detector.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct VisSensorParams {
    /// The fixed exposure: scene radiance that reaches the top raw code, W/(m²·sr), > 0.
    pub full_scale_radiance_w_m2_sr: f64,
    /// Raw ADC depth, 8–16 bits (stored in a `u16`).
    pub raw_bits: u32,
    /// Raw code of a dark pixel (zero radiance, no noise), below the top code.
    pub black_level_raw: u16,
    /// Standard deviation of the Gaussian read noise, in 8-bit DN (one DN is `(M − B)/255` raw
    /// counts), ≥ 0. In 8-bit units so it does not change meaning with `raw_bits`.
    pub read_noise_dn8: f64,
    pub bloom: BloomParams,
}

impl Default for VisSensorParams {
    /// Full scale 400 W/(m²·sr): sunlit MLI (ρ ≈ 0.6, ≈ 260 W/(m²·sr)) lands at ≈ 166 DN and
    /// white paint (ρ ≈ 0.85) at ≈ 235 DN, unsaturated; only ρ > 0.92 facing the Sun and
    /// specular glints saturate. 16-bit raw with a black level of 1024 counts (≈ 4 DN, ≫ the
    /// noise, so the raw keeps the dark sky's noise unclipped). Read noise 1 DN (≈ 0.4 % of full
    /// scale: the paper's "small amount of Gaussian noise", below the mask's 12 DN threshold by
    /// 12σ).
    fn default() -> Self {
        Self {
            full_scale_radiance_w_m2_sr: 400.0,
            raw_bits: 16,
            black_level_raw: 1024,
            read_noise_dn8: 1.0,
            bloom: BloomParams::default(),
        }
    }
}

impl VisSensorParams {
    /// Errors name the first bad field.
    pub fn validate(&self) -> Result<(), SensorError> {
        let c = Camera::Vis;
        check_positive(
            c,
            "full_scale_radiance_w_m2_sr",
            self.full_scale_radiance_w_m2_sr,
        )?;
        if !(8..=16).contains(&self.raw_bits) {
            return Err(param_error(c, "raw_bits", self.raw_bits, "must be 8–16"));
        }
        let top = (1u32 << self.raw_bits) - 1;
        if u32::from(self.black_level_raw) >= top {
            return Err(param_error(
                c,
                "black_level_raw",
                self.black_level_raw,
                "must be below the top raw code 2^raw_bits − 1",
            ));
        }
        check_non_negative(c, "read_noise_dn8", self.read_noise_dn8)?;
        self.bloom.validate()
    }
}

impl BloomParams {
    /// Errors name the first bad field (as `bloom.<field>`).
    pub fn validate(&self) -> Result<(), SensorError> {
        let c = Camera::Vis;
        check_positive(c, "bloom.threshold_fraction", self.threshold_fraction)?;
        check_unit(c, "bloom.strength", self.strength)?;
        check_non_negative(c, "bloom.core_sigma_px", self.core_sigma_px)?;
        check_non_negative(c, "bloom.halo_sigma_px", self.halo_sigma_px)?;
        check_unit(c, "bloom.halo_weight", self.halo_weight)
    }
}

/// A Gaussian truncated at 3σ and renormalised (the bloom's PSF components); `field` names σ
/// in the error.
fn bloom_kernel(sigma: f64, field: &'static str) -> Result<GaussianKernel, SensorError> {
    let radius = (3.0 * sigma).ceil() as usize;
    GaussianKernel::with_radius(sigma, radius)
        .map_err(|_| param_error(Camera::Vis, field, sigma, "must be finite and ≥ 0"))
}

/// Adds `scale · (G ⊗ excess)` into `dst` (zero outside the image), visiting only the rows and
/// columns the excess reaches. `rows` holds, per image row with excess, the sorted `(x, e)`.
fn add_spread(
    rows: &[(usize, Vec<(usize, f32)>)],
    kernel: &[f32],
    scale: f32,
    width: usize,
    height: usize,
    dst: &mut [f32],
) {
    let r = kernel.len() / 2;
    let mut line = Vec::new();
    for (y, entries) in rows {
        let (Some(first), Some(last)) = (entries.first(), entries.last()) else {
            continue;
        };
        let x0 = first.0.saturating_sub(r);
        let x1 = (last.0 + r + 1).min(width);
        line.clear();
        line.resize(x1 - x0, 0f32);
        for &(x, e) in entries {
            let e = scale * e;
            for (k, &wk) in kernel.iter().enumerate() {
                let xx = x + k;
                if xx >= r && xx - r < width {
                    line[xx - r - x0] += wk * e;
                }
            }
        }
        for (k, &wk) in kernel.iter().enumerate() {
            let yy = y + k;
            if yy < r || yy - r >= height {
                continue;
            }
            let start = (yy - r) * width + x0;
            for (o, &v) in dst[start..start + line.len()].iter_mut().zip(&line) {
                *o += wk * v;
            }
        }
    }
}

/// Bloom of `radiance` (W/(m²·sr)) for a sensor of full scale `full_scale_w_m2_sr`, into `dst`
/// (resized if needed): the module doc's `L'`. Returns the radiance·pixels taken from the
/// over-exposed pixels and spread (`s·ΣE`, W/(m²·sr)·px; 0 when nothing exceeds the threshold,
/// and then `dst` is an exact copy).
///
/// Errors: [`SensorError::Param`] for invalid `params` or a full scale that is not finite and
/// positive.
pub fn bloom(
    radiance: &GrayF32,
    full_scale_w_m2_sr: f64,
    params: &BloomParams,
    dst: &mut GrayF32,
) -> Result<f64, SensorError> {
    params.validate()?;
    check_positive(
        Camera::Vis,
        "full_scale_radiance_w_m2_sr",
        full_scale_w_m2_sr,
    )?;
    let (w, h) = radiance.size();
    dst.clone_from(radiance);
    let threshold = (params.threshold_fraction * full_scale_w_m2_sr) as f32;
    let s = params.strength as f32;
    if s == 0.0 {
        return Ok(0.0);
    }
    let mut rows = Vec::new();
    let mut moved = 0f64;
    for y in 0..h {
        let entries: Vec<(usize, f32)> = radiance
            .row(y)
            .iter()
            .enumerate()
            .filter(|&(_, &v)| v > threshold)
            .map(|(x, &v)| (x, v - threshold))
            .collect();
        if !entries.is_empty() {
            let out = dst.row_mut(y);
            for &(x, e) in &entries {
                out[x] -= s * e;
                moved += f64::from(s * e);
            }
            rows.push((y, entries));
        }
    }
    if rows.is_empty() {
        return Ok(0.0);
    }
    let wh = params.halo_weight as f32;
    let data = dst.data_mut();
    if wh < 1.0 {
        let k = bloom_kernel(params.core_sigma_px, "bloom.core_sigma_px")?;
        add_spread(&rows, k.weights(), s * (1.0 - wh), w, h, data);
    }
    if wh > 0.0 {
        let k = bloom_kernel(params.halo_sigma_px, "bloom.halo_sigma_px")?;
        add_spread(&rows, k.weights(), s * wh, w, h, data);
    }
    Ok(moved)
}

/// The VIS camera's detector with its noise seed.
#[derive(Clone, Debug)]
pub struct VisSensor {
    params: VisSensorParams,
    seed: u64,
}

impl VisSensor {
    /// Validates `params` (errors name the field). `seed` is the camera's (the scenario's sensor
    /// seed).
    pub fn new(params: VisSensorParams, seed: u64) -> Result<Self, SensorError> {
        params.validate()?;
        Ok(Self { params, seed })
    }

    pub fn params(&self) -> &VisSensorParams {
        &self.params
    }

    /// Raw counts per 8-bit DN, `(M − B)/255`.
    pub fn counts_per_dn8(&self) -> f64 {
        (self.top_code() - f64::from(self.params.black_level_raw)) / 255.0
    }

    fn top_code(&self) -> f64 {
        ((1u32 << self.params.raw_bits) - 1) as f64
    }

    /// Exposes frame `frame` of `radiance` (W/(m²·sr), any size). The same inputs give the same
    /// output; another `frame` gives other noise.
    ///
    /// Errors: [`SensorError::Empty`], or [`SensorError::Radiance`] naming the first pixel that
    /// is negative or not finite.
    pub fn expose(&self, radiance: &GrayF32, frame: u64) -> Result<SensorFrame, SensorError> {
        let mut out = SensorFrame::new(radiance.width(), radiance.height());
        self.expose_into(radiance, frame, &mut out)?;
        Ok(out)
    }

    /// [`VisSensor::expose`] into a caller's frame (resized if needed).
    pub fn expose_into(
        &self,
        radiance: &GrayF32,
        frame: u64,
        dst: &mut SensorFrame,
    ) -> Result<(), SensorError> {
        let max = check_radiance(Camera::Vis, radiance)?;
        let p = &self.params;
        let (w, h) = radiance.size();
        dst.fit(w, h);

        let threshold = (p.bloom.threshold_fraction * p.full_scale_radiance_w_m2_sr) as f32;
        let bloomed;
        let scene = if p.bloom.strength > 0.0 && max > threshold {
            let mut b = Gray::new(0, 0);
            bloom(radiance, p.full_scale_radiance_w_m2_sr, &p.bloom, &mut b)?;
            bloomed = b;
            &bloomed
        } else {
            radiance
        };

        let top = self.top_code() as f32;
        let top_code = top as u16;
        let black = f32::from(p.black_level_raw);
        let gain = (top - black) / p.full_scale_radiance_w_m2_sr as f32;
        let g = self.counts_per_dn8() as f32;
        let inv_g = 1.0 / g;
        let sigma = (p.read_noise_dn8 * f64::from(g)) as f32;
        let seed = self.seed;
        let band = BAND_ROWS * w;
        let saturated: usize = dst
            .raw
            .data_mut()
            .par_chunks_mut(band)
            .zip(dst.image.data_mut().par_chunks_mut(band))
            .zip(scene.data().par_chunks(band))
            .enumerate()
            .map(|(b, ((raw, img), src))| {
                let mut noise = vec![0f32; src.len()];
                if sigma > 0.0 {
                    fill_normals(
                        &mut keyed_rng(seed, TAG_VIS_READ, frame, b as u64),
                        &mut noise,
                    );
                }
                // Plain same-length loops, so that they vectorise.
                for ((r, &l), &n) in raw.iter_mut().zip(src).zip(&noise) {
                    *r = adc(black + gain * l + sigma * n, top);
                }
                for (i, &r) in img.iter_mut().zip(raw.iter()) {
                    *i = round_clamped((f32::from(r) - black) * inv_g, 255.0) as u8;
                }
                raw.iter().filter(|&&c| c == top_code).count()
            })
            .sum();
        dst.saturated_pixels = saturated;
        Ok(())
    }
}

// ---------------------------------------------------------------------------------------------
// TIR

/// Fixed-pattern noise of the microbolometer after factory NUC. Offsets are in kelvin
/// equivalent at the reference temperature (one K is `R·dL/dT(T_ref)` DN); gains are fractions
/// of the signal. All ≥ 0.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct FpnParams {
    /// σ of the per-column offset (vertical streaks), K.
    pub column_offset_sigma_k: f64,
    /// σ of the per-column gain error, fraction (gain `1 + σ·n`).
    pub column_gain_sigma: f64,
    /// σ of the per-row offset (horizontal streaks), K.
    pub row_offset_sigma_k: f64,
    /// σ of the per-pixel gain error, fraction.
    pub pixel_gain_sigma: f64,
    /// σ of the per-pixel offset, K.
    pub pixel_offset_sigma_k: f64,
}

impl Default for FpnParams {
    /// Residual FPN of a FLIR Boson-class core: column offsets 4× the NETD (the streaks the
    /// paper shows), rows and pixels 2×, gains 0.2 % (≈ 0.13 K-equivalent on a 300 K scene).
    /// Untuned (the paper gives no values).
    fn default() -> Self {
        Self {
            column_offset_sigma_k: 0.2,
            column_gain_sigma: 0.002,
            row_offset_sigma_k: 0.1,
            pixel_gain_sigma: 0.002,
            pixel_offset_sigma_k: 0.1,
        }
    }
}

/// How 14-bit codes become 8-bit DN (module doc: why fixed, why temperature).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum Map8 {
    /// `255·(T_b − t_low)/(t_high − t_low)`, with `T_b` the brightness temperature of the code's
    /// nominal radiance (`(dn − D₀)/R`; 0 K at or below zero radiance), K.
    LinearTemperature { t_low_k: f64, t_high_k: f64 },
    /// `255·(L − L(t_low))/(L(t_high) − L(t_low))`, `L` the code's nominal radiance and `L(T)`
    /// a blackbody's in-band radiance (`t_low_k = 0` puts zero radiance at 0 DN), K.
    LinearRadiance { t_low_k: f64, t_high_k: f64 },
}

impl Default for Map8 {
    fn default() -> Self {
        Map8::LinearTemperature {
            t_low_k: 160.0,
            t_high_k: 420.0,
        }
    }
}

/// The TIR detector (an uncooled microbolometer, SPECS §10).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TirSensorParams {
    /// Short end of the spectral band, m (must match the renderer's band).
    pub band_lo_m: f64,
    /// Long end of the spectral band, m.
    pub band_hi_m: f64,
    /// Noise-equivalent temperature difference of the temporal noise at the reference
    /// temperature, K, ≥ 0.
    pub netd_k: f64,
    /// Scene temperature at which the NETD and the K-equivalent FPN offsets are defined, K
    /// (3–600).
    pub reference_temperature_k: f64,
    /// ADC depth, 8–16 bits.
    pub adc_bits: u32,
    /// Code of a zero-radiance (deep-space) scene before noise, ≥ 0 and below the top code; kept
    /// above 0 so that the sky's noise and FPN are not clipped.
    pub zero_radiance_dn: f64,
    /// Blackbody temperature whose in-band radiance reaches the top code, K (3–600).
    pub full_scale_temperature_k: f64,
    pub fpn: FpnParams,
    /// σ of the Gaussian optics blur, px, ≥ 0 (0: none).
    pub optics_blur_sigma_px: f64,
    pub map8: Map8,
}

impl Default for TirSensorParams {
    /// SPECS §10's microbolometer: 7.5–13.5 µm, NETD 50 mK at 300 K, 14-bit. Zero radiance at
    /// code 1024 (the sky's noise and FPN, σ ≈ 15 DN, stay far above 0); full scale at a 420 K
    /// blackbody (the hottest sunlit black paint is ≈ 400 K), which gives ≈ 60 DN/K at 300 K.
    /// Optics blur σ = 0.5 px: an f/1.1 lens at 10 µm has an Airy core of Gaussian
    /// σ ≈ 0.42·λ·N ≈ 4.6 µm, 0.39 of a 12 µm pixel, rounded up for aberrations.
    fn default() -> Self {
        Self {
            band_lo_m: TIR_BAND_M.0,
            band_hi_m: TIR_BAND_M.1,
            netd_k: 0.05,
            reference_temperature_k: 300.0,
            adc_bits: 14,
            zero_radiance_dn: 1024.0,
            full_scale_temperature_k: 420.0,
            fpn: FpnParams::default(),
            optics_blur_sigma_px: 0.5,
            map8: Map8::default(),
        }
    }
}

impl TirSensorParams {
    /// Errors name the first bad field.
    pub fn validate(&self) -> Result<(), SensorError> {
        let c = Camera::Tir;
        check_positive(c, "band_lo_m", self.band_lo_m)?;
        if !(self.band_hi_m > self.band_lo_m && self.band_hi_m.is_finite()) {
            return Err(param_error(
                c,
                "band_hi_m",
                self.band_hi_m,
                "must be finite and > band_lo_m",
            ));
        }
        check_non_negative(c, "netd_k", self.netd_k)?;
        let (t_min, t_max) = BandTable::DEFAULT_RANGE_K;
        for (field, t) in [
            ("reference_temperature_k", self.reference_temperature_k),
            ("full_scale_temperature_k", self.full_scale_temperature_k),
        ] {
            if !(t_min..=t_max).contains(&t) {
                return Err(param_error(c, field, t, "must be within 3–600 K"));
            }
        }
        if !(8..=16).contains(&self.adc_bits) {
            return Err(param_error(c, "adc_bits", self.adc_bits, "must be 8–16"));
        }
        let top = ((1u32 << self.adc_bits) - 1) as f64;
        if !(self.zero_radiance_dn >= 0.0 && self.zero_radiance_dn < top) {
            return Err(param_error(
                c,
                "zero_radiance_dn",
                self.zero_radiance_dn,
                "must be ≥ 0 and below the top code 2^adc_bits − 1",
            ));
        }
        let f = &self.fpn;
        check_non_negative(c, "fpn.column_offset_sigma_k", f.column_offset_sigma_k)?;
        check_non_negative(c, "fpn.column_gain_sigma", f.column_gain_sigma)?;
        check_non_negative(c, "fpn.row_offset_sigma_k", f.row_offset_sigma_k)?;
        check_non_negative(c, "fpn.pixel_gain_sigma", f.pixel_gain_sigma)?;
        check_non_negative(c, "fpn.pixel_offset_sigma_k", f.pixel_offset_sigma_k)?;
        check_non_negative(c, "optics_blur_sigma_px", self.optics_blur_sigma_px)?;
        let (Map8::LinearTemperature { t_low_k, t_high_k }
        | Map8::LinearRadiance { t_low_k, t_high_k }) = self.map8;
        check_non_negative(c, "map8.t_low_k", t_low_k)?;
        if !(t_high_k > t_low_k && t_high_k.is_finite()) {
            return Err(param_error(
                c,
                "map8.t_high_k",
                t_high_k,
                "must be finite and > map8.t_low_k",
            ));
        }
        Ok(())
    }
}

/// The TIR camera's detector: its parameters, its fixed pattern (drawn once from the camera
/// seed) and its 14-bit → 8-bit table.
#[derive(Clone, Debug)]
pub struct TirSensor {
    params: TirSensorParams,
    seed: u64,
    width: usize,
    height: usize,
    table: BandTable,
    /// R, DN per W/(m²·sr).
    responsivity: f64,
    /// S = R·dL/dT(T_ref), DN per K.
    dn_per_k: f64,
    /// Per pixel `(1 + gᶜ)(1 + gᵖ)·R`, DN per W/(m²·sr).
    gain: Vec<f32>,
    /// Per pixel `D₀ + S·(oᶜ + oʳ + oᵖ)`, DN.
    offset: Vec<f32>,
    /// 8-bit DN of every ADC code.
    lut: Vec<u8>,
}

impl TirSensor {
    /// A `width × height` detector. Validates `params` (errors name the field) and draws the
    /// fixed pattern from `seed`.
    pub fn new(
        params: TirSensorParams,
        width: usize,
        height: usize,
        seed: u64,
    ) -> Result<Self, SensorError> {
        params.validate()?;
        if width == 0 || height == 0 {
            return Err(SensorError::Empty {
                camera: Camera::Tir,
                width,
                height,
            });
        }
        let table = BandTable::new(params.band_lo_m, params.band_hi_m).map_err(|source| {
            SensorError::Band {
                camera: Camera::Tir,
                source,
            }
        })?;
        let top = ((1u32 << params.adc_bits) - 1) as f64;
        let l_full = table.radiance(params.full_scale_temperature_k);
        let responsivity = (top - params.zero_radiance_dn) / l_full;
        let dn_per_k = responsivity * table.d_radiance_dt(params.reference_temperature_k);

        // The fixed pattern: one stream per component, each drawn whole whatever its sigma.
        let f = &params.fpn;
        let normals = |component: u64, n: usize, sigma: f64| -> Vec<f64> {
            let mut rng = keyed_rng(seed, TAG_TIR_FPN, component, 0);
            (0..n)
                .map(|_| sigma * rng.sample::<f64, _>(StandardNormal))
                .collect()
        };
        let col_off = normals(0, width, f.column_offset_sigma_k);
        let col_gain = normals(1, width, f.column_gain_sigma);
        let row_off = normals(2, height, f.row_offset_sigma_k);
        let pix_off = normals(3, width * height, f.pixel_offset_sigma_k);
        let pix_gain = normals(4, width * height, f.pixel_gain_sigma);
        let mut gain = Vec::with_capacity(width * height);
        let mut offset = Vec::with_capacity(width * height);
        for (y, &ro) in row_off.iter().enumerate() {
            for (x, (&co, &cg)) in col_off.iter().zip(&col_gain).enumerate() {
                let i = y * width + x;
                gain.push(((1.0 + cg) * (1.0 + pix_gain[i]) * responsivity) as f32);
                offset.push((params.zero_radiance_dn + dn_per_k * (co + ro + pix_off[i])) as f32);
            }
        }

        let lut = (0..=top as u32)
            .map(|code| {
                let l = (f64::from(code) - params.zero_radiance_dn) / responsivity;
                let v = match params.map8 {
                    Map8::LinearTemperature { t_low_k, t_high_k } => {
                        255.0 * (table.temperature(l) - t_low_k) / (t_high_k - t_low_k)
                    }
                    Map8::LinearRadiance { t_low_k, t_high_k } => {
                        let (a, b) = (table.radiance(t_low_k), table.radiance(t_high_k));
                        255.0 * (l - a) / (b - a)
                    }
                };
                round_clamped(v as f32, 255.0) as u8
            })
            .collect();

        Ok(Self {
            params,
            seed,
            width,
            height,
            table,
            responsivity,
            dn_per_k,
            gain,
            offset,
            lut,
        })
    }

    pub fn params(&self) -> &TirSensorParams {
        &self.params
    }

    /// `(width, height)` of the detector.
    pub fn size(&self) -> (usize, usize) {
        (self.width, self.height)
    }

    /// The band's blackbody table the sensor uses.
    pub fn band_table(&self) -> &BandTable {
        &self.table
    }

    /// Nominal responsivity R, DN per W/(m²·sr) (without the FPN gains).
    pub fn responsivity(&self) -> f64 {
        self.responsivity
    }

    /// DN per K at the reference temperature, `R·dL/dT(T_ref)`.
    pub fn dn_per_kelvin(&self) -> f64 {
        self.dn_per_k
    }

    /// σ of the temporal noise, DN: NETD × DN/K.
    pub fn temporal_noise_dn(&self) -> f64 {
        self.params.netd_k * self.dn_per_k
    }

    /// The 8-bit DN of ADC code `code` (saturating above the top code).
    pub fn map8(&self, code: u16) -> u8 {
        self.lut[usize::from(code).min(self.lut.len() - 1)]
    }

    /// Exposes frame `frame` of `radiance` (in-band W/(m²·sr), the detector's size): blur,
    /// responsivity and FPN, temporal noise, ADC, 8-bit table.
    ///
    /// Errors: [`SensorError::Size`], [`SensorError::Radiance`] naming the first bad pixel.
    pub fn expose(&self, radiance: &GrayF32, frame: u64) -> Result<SensorFrame, SensorError> {
        let mut out = SensorFrame::new(self.width, self.height);
        self.expose_into(radiance, frame, &mut out)?;
        Ok(out)
    }

    /// [`TirSensor::expose`] into a caller's frame (resized if needed).
    pub fn expose_into(
        &self,
        radiance: &GrayF32,
        frame: u64,
        dst: &mut SensorFrame,
    ) -> Result<(), SensorError> {
        if radiance.size() != (self.width, self.height) {
            return Err(SensorError::Size {
                camera: Camera::Tir,
                width: radiance.width(),
                height: radiance.height(),
                detector_width: self.width,
                detector_height: self.height,
            });
        }
        check_radiance(Camera::Tir, radiance)?;
        let (w, h) = (self.width, self.height);
        dst.fit(w, h);

        let blurred;
        let scene = if self.params.optics_blur_sigma_px > 0.0 {
            let mut b = Gray::new(0, 0);
            gaussian_blur(
                radiance,
                self.params.optics_blur_sigma_px,
                Border::Reflect101,
                &mut b,
            )
            .map_err(|source| SensorError::Image {
                camera: Camera::Tir,
                source,
            })?;
            blurred = b;
            &blurred
        } else {
            radiance
        };

        let top_code = (self.lut.len() - 1) as u16;
        let top = f32::from(top_code);
        let sigma = self.temporal_noise_dn() as f32;
        let seed = self.seed;
        let band = BAND_ROWS * w;
        let lut = &self.lut;
        let saturated: usize = dst
            .raw
            .data_mut()
            .par_chunks_mut(band)
            .zip(dst.image.data_mut().par_chunks_mut(band))
            .zip(scene.data().par_chunks(band))
            .zip(self.gain.par_chunks(band).zip(self.offset.par_chunks(band)))
            .enumerate()
            .map(|(b, (((raw, img), src), (gain, offset)))| {
                let mut noise = vec![0f32; src.len()];
                if sigma > 0.0 {
                    let mut rng = keyed_rng(seed, TAG_TIR_TEMPORAL, frame, b as u64);
                    fill_normals(&mut rng, &mut noise);
                }
                for ((r, &l), ((&g, &o), &n)) in raw
                    .iter_mut()
                    .zip(src)
                    .zip(gain.iter().zip(offset).zip(&noise))
                {
                    *r = adc(o + g * l + sigma * n, top);
                }
                for (i, &r) in img.iter_mut().zip(raw.iter()) {
                    *i = lut[usize::from(r)];
                }
                raw.iter().filter(|&&c| c == top_code).count()
            })
            .sum();
        dst.saturated_pixels = saturated;
        Ok(())
    }
}
