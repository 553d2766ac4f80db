//! ORB keypoints and rBRIEF descriptors (Rublee et al., "ORB: an efficient alternative to SIFT or
//! SURF", ICCV 2011) as OpenCV 4.6's `cv::ORB::detectAndCompute` computes them
//! (`modules/features2d/src/orb.cpp`), for the loop closer's keyframe descriptions.
//!
//! Per pyramid level ([`super::orb_pyramid`]): FAST-9/16 with suppression ([`super::fast`]) at
//! `fast_threshold`; drop corners closer than `edge_threshold` to the level's edge; keep the best
//! `2·n_l` by FAST score (`n_l` = the level's budget, [`level_budgets`]) with OpenCV's
//! `retainBest` semantics (everything tied with the last kept score is kept too); Harris response
//! (7×7 block, k = 0.04, integer gradient sums, scale `1/(4·7·255)`, response · scale⁴, f32 as
//! OpenCV evaluates it); keep the best `n_l` by Harris response (same semantics); orientation by
//! the intensity centroid over a disc of radius `patch_size / 2` on the unblurred level, angle by
//! OpenCV's `fastAtan2` polynomial; then the level is smoothed (OpenCV's 7×7 σ 2 Gaussian, see
//! [`super::orb_pyramid`]) and each keypoint gets 256 tests of OpenCV's `bit_pattern_31_`
//! ([`super::orb_pattern`]) rotated by its angle, positions rounded to the nearest pixel (ties to
//! even), bit = `I(p₁) < I(p₂)`, least-significant bit first. Coordinates are scaled back to level
//! 0 by `s_l` (f32), `size = patch_size · s_l`, `octave = l`.
//!
//! **Order of the output:** OpenCV's order within a level is an artefact of `nth_element`; vistir
//! sorts by octave, then response (descending), then row, then column, and the descriptors follow
//! the keypoints.
//!
//! **Agreement with OpenCV 4.6** (`tests/orb_opencv.rs`, 28 images: 10 synthetic textures at
//! 333×517 to 1024², 18 rendered frames of the regression goldens; N = 500 and 1000, a mask, and
//! three non-default parameter sets covering FAST score, WTA_K 3 and 4, patch 25 and 41, scale
//! 1.35, 5 levels, first level 1): the keypoint sets are identical (same octave, same position
//! to the bit, same Harris response and angle, same size) and every descriptor is bit-identical
//! ([`ORB_MAX_DESCRIPTOR_BITS`] = 0). The per-level budgets match OpenCV's (N = 1000 → 217, 181,
//! 151, 126, 105, 87, 73, 60).
//!
//! **Speed** (`benches/orb.rs`, 1024² blurred noise, N = 1000, 2 cores shared with other jobs):
//! 17.7 ms against OpenCV's 21.8 ms (1 thread) / 21.8 ms (2 threads) in the same run (0.81×); a
//! run on a busier machine gave 32.6 ms against 26.2 / 30.6 ms. Levels are processed in
//! parallel (rayon) after the pyramid is built; FAST tests 32 pixels at a time with AVX2 and the
//! blur uses AVX2 + FMA when present — the output does not depend on either.

use super::fast::{FastCorner, FastParams, ImageView, fast_corners};
use super::orb_pattern::BIT_PATTERN_31;
use super::orb_pyramid::{
    OrbLevel, build_pyramid, gaussian_blur_7x7_sigma2, level_scales, level_sizes,
};
use super::{Descriptor, FeatureError, Keypoint};
use crate::imgproc::GrayU8;
use rayon::prelude::*;

/// Largest Hamming distance between vistir's and OpenCV's descriptor of the same keypoint that
/// the parity tests allow: bit-identical on every keypoint of every test image.
pub const ORB_MAX_DESCRIPTOR_BITS: u32 = 0;

/// How keypoints are ranked before the per-level cut.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum OrbScore {
    /// Harris corner response (OpenCV's `ORB::HARRIS_SCORE`).
    Harris,
    /// FAST score (`ORB::FAST_SCORE`).
    Fast,
}

/// ORB settings, OpenCV's `ORB::create` parameters with its defaults.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct OrbParams {
    /// Total keypoint budget over all levels (≥ 1). Default 500.
    pub n_features: usize,
    /// Size ratio between consecutive levels (> 1, f32 as in OpenCV). Default 1.2.
    pub scale_factor: f32,
    /// Number of pyramid levels (≥ 1). Default 8.
    pub n_levels: usize,
    /// Corners closer than this to a level's edge are dropped (level px). Default 31.
    pub edge_threshold: usize,
    /// Level holding the input image (< `n_levels`; levels below it are upscaled). Default 0.
    pub first_level: usize,
    /// Points per comparison of the descriptor: 2 (binary tests), 3 or 4. Default 2.
    pub wta_k: u8,
    /// Ranking before the per-level cut. Default Harris.
    pub score_type: OrbScore,
    /// Descriptor patch diameter and orientation disc diameter (level px, ≥ 2). 31 uses OpenCV's
    /// learned pattern, other sizes its seeded random pattern. Default 31.
    pub patch_size: usize,
    /// FAST threshold (grey levels). Default 20.
    pub fast_threshold: u8,
}

impl Default for OrbParams {
    fn default() -> Self {
        Self {
            n_features: 500,
            scale_factor: 1.2,
            n_levels: 8,
            edge_threshold: 31,
            first_level: 0,
            wta_k: 2,
            score_type: OrbScore::Harris,
            patch_size: 31,
            fast_threshold: 20,
        }
    }
}

/// Keypoints in level-0 coordinates and their descriptors (same index), sorted as the module doc
/// says.
#[derive(Clone, Debug, PartialEq)]
pub struct OrbFeatures {
    pub keypoints: Vec<Keypoint>,
    pub descriptors: Vec<Descriptor>,
}

impl OrbParams {
    /// Errors unless every field is in its documented range.
    pub fn validate(&self) -> Result<(), FeatureError> {
        let bad = |field: &'static str, reason: String| {
            Err(FeatureError::InvalidParams { field, reason })
        };
        if self.n_features == 0 || self.n_features > i32::MAX as usize {
            return bad(
                "n_features",
                format!("{} is not in 1..=2^31-1", self.n_features),
            );
        }
        if !(self.scale_factor.is_finite() && self.scale_factor > 1.0) {
            return bad(
                "scale_factor",
                format!("{} is not a finite number > 1", self.scale_factor),
            );
        }
        if self.n_levels == 0 || self.n_levels > 64 {
            return bad("n_levels", format!("{} is not in 1..=64", self.n_levels));
        }
        if self.first_level >= self.n_levels {
            return bad(
                "first_level",
                format!(
                    "{} is not below n_levels = {}",
                    self.first_level, self.n_levels
                ),
            );
        }
        if !(2..=4).contains(&self.wta_k) {
            return bad("wta_k", format!("{} is not 2, 3 or 4", self.wta_k));
        }
        if !(2..=255).contains(&self.patch_size) {
            return bad(
                "patch_size",
                format!("{} is not in 2..=255", self.patch_size),
            );
        }
        if self.edge_threshold > 4096 {
            return bad(
                "edge_threshold",
                format!("{} is above 4096", self.edge_threshold),
            );
        }
        Ok(())
    }

    /// The border OpenCV pads each level with: `max(edge, ⌈(patch/2)·√2⌉, 4) + 1`.
    pub fn border(&self) -> usize {
        let desc = ((self.patch_size / 2) as f64 * 2f64.sqrt()).ceil() as usize;
        self.edge_threshold.max(desc).max(4) + 1
    }
}

/// OpenCV's per-level keypoint budgets: `n₀ = N(1 − f)/(1 − fⁿ)` with `f = 1/scale_factor`
/// (f32), level `l < n − 1` gets `round(n₀·fˡ)` (the product accumulated in f32), the last level
/// the rest.
pub fn level_budgets(n_features: usize, scale_factor: f32, n_levels: usize) -> Vec<usize> {
    let factor = (1.0 / scale_factor as f64) as f32;
    let mut per_scale =
        n_features as f32 * (1.0 - factor) / (1.0 - (factor as f64).powf(n_levels as f64) as f32);
    let mut out = Vec::with_capacity(n_levels);
    let mut sum = 0i64;
    for _ in 0..n_levels.saturating_sub(1) {
        let n = per_scale.round_ties_even() as i64;
        out.push(n.max(0) as usize);
        sum += n;
        per_scale *= factor;
    }
    if n_levels > 0 {
        out.push((n_features as i64 - sum).max(0) as usize);
    }
    out
}

/// A keypoint while it is processed on its level (level pixel coordinates).
#[derive(Clone, Copy, Debug)]
struct LevelPoint {
    x: u32,
    y: u32,
    response: f32,
    angle: f32,
}

/// ORB keypoints and descriptors of `img` (see the module doc). `mask`, when given, must have the
/// image's size; keypoints fall only where it is non-zero.
pub fn orb_detect_and_compute(
    img: &GrayU8,
    mask: Option<&GrayU8>,
    params: &OrbParams,
) -> Result<OrbFeatures, FeatureError> {
    params.validate()?;
    if img.is_empty() {
        return Err(FeatureError::EmptyImage { what: "ORB" });
    }
    let (w, h) = img.size();
    if let Some(m) = mask.filter(|m| m.size() != img.size()) {
        return Err(FeatureError::SizeMismatch {
            what: "ORB mask",
            width: w,
            height: h,
            got_width: m.width(),
            got_height: m.height(),
        });
    }
    let scales = level_scales(params.n_levels, params.first_level, params.scale_factor);
    let sizes = level_sizes(w, h, &scales);
    let edge = params.edge_threshold;
    if w <= 2 * edge || h <= 2 * edge || sizes.iter().any(|&(lw, lh)| lw == 0 || lh == 0) {
        return Err(FeatureError::ImageTooSmall {
            what: "ORB",
            width: w,
            height: h,
            need: format!(
                "more than 2·edge_threshold = {} px per side, and {} non-empty levels at scale \
                 factor {}",
                2 * edge,
                params.n_levels,
                params.scale_factor
            ),
        });
    }
    let budgets = level_budgets(params.n_features, params.scale_factor, params.n_levels);
    let levels = build_pyramid(
        img,
        mask,
        &scales,
        &sizes,
        params.first_level,
        params.border(),
    );
    let pattern = descriptor_pattern(params.patch_size, params.wta_k);
    let umax = disc_row_extents(params.patch_size / 2);

    // Levels are independent once the pyramid exists: detect and describe them in parallel and
    // concatenate in level order (the result does not depend on the thread count).
    let per_level: Vec<(Vec<Keypoint>, Vec<Descriptor>)> = levels
        .par_iter()
        .enumerate()
        .map(|(l, level)| describe_level(l, level, budgets[l], params, &umax, &pattern))
        .collect();
    let mut keypoints = Vec::new();
    let mut descriptors = Vec::new();
    for (k, d) in per_level {
        keypoints.extend(k);
        descriptors.extend(d);
    }
    let mut order: Vec<usize> = (0..keypoints.len()).collect();
    order.sort_by(|&a, &b| {
        let (ka, kb) = (&keypoints[a], &keypoints[b]);
        ka.octave
            .cmp(&kb.octave)
            .then(kb.response.total_cmp(&ka.response))
            .then(ka.y.total_cmp(&kb.y))
            .then(ka.x.total_cmp(&kb.x))
    });
    Ok(OrbFeatures {
        keypoints: order.iter().map(|&i| keypoints[i]).collect(),
        descriptors: order.iter().map(|&i| descriptors[i]).collect(),
    })
}

/// Orientation and rBRIEF descriptor at given level-0 pixels of `img`, for describing points
/// tracked by another detector (the VIO's map): the intensity-centroid angle on the unblurred
/// image and the 256 tests on OpenCV's 7×7 σ 2 smoothing, exactly as
/// [`orb_detect_and_compute`] describes a level-0 keypoint (position rounded to the nearest
/// pixel, ties to even; `params.patch_size` and `params.wta_k` apply, the detection fields do
/// not). Entry `i` is `None` when point `i` is not finite or lies closer than
/// [`orb_describe_margin`] to the image edge, where the rotated pattern would read the
/// reflected border instead of the scene.
///
/// Errors: bad `params`, an empty image.
pub fn orb_describe(
    img: &GrayU8,
    points: &[[f32; 2]],
    params: &OrbParams,
) -> Result<Vec<Option<Descriptor>>, FeatureError> {
    params.validate()?;
    if img.is_empty() {
        return Err(FeatureError::EmptyImage {
            what: "ORB describe",
        });
    }
    let (w, h) = img.size();
    let margin = orb_describe_margin(params) as f32;
    let inside = |p: &[f32; 2]| {
        p[0].is_finite()
            && p[1].is_finite()
            && p[0].round_ties_even() >= margin
            && p[1].round_ties_even() >= margin
            && p[0].round_ties_even() <= w as f32 - 1.0 - margin
            && p[1].round_ties_even() <= h as f32 - 1.0 - margin
    };
    let pixel = |p: &[f32; 2]| {
        (
            p[0].round_ties_even() as usize,
            p[1].round_ties_even() as usize,
        )
    };
    let Some((x_lo, y_lo, x_hi, y_hi)) = points.iter().filter(|p| inside(p)).map(pixel).fold(
        None,
        |b: Option<(usize, usize, usize, usize)>, (x, y)| {
            Some(b.map_or((x, y, x, y), |(a, b, c, d)| {
                (a.min(x), b.min(y), c.max(x), d.max(y))
            }))
        },
    ) else {
        return Ok(vec![None; points.len()]);
    };
    // Only the points' box grown by the margin is read: the orientation disc and the rotated
    // pattern stay inside it, and the blur they read is more than its 3 px from its edge, so
    // every value is the whole image's (the test against `orb_detect_and_compute` checks it).
    let m = margin as usize;
    let (x0, y0) = (x_lo - m, y_lo - m);
    let (cw, ch) = ((x_hi + m + 1).min(w) - x0, (y_hi + m + 1).min(h) - y0);
    let crop = img
        .crop(x0, y0, cw, ch)
        .expect("the box lies inside the image");
    let level = build_pyramid(&crop, None, &[1.0], &[(cw, ch)], 0, params.border())
        .pop()
        .expect("one level");
    let view = level.view();
    let umax = disc_row_extents(params.patch_size / 2);
    let half = (params.patch_size / 2) as i32;
    let angles: Vec<Option<(usize, usize, f32)>> = points
        .iter()
        .map(|p| {
            inside(p).then(|| {
                let (x, y) = pixel(p);
                let (x, y) = (x - x0, y - y0);
                (x, y, ic_angle(&view, x, y, half, &umax))
            })
        })
        .collect();
    let mut blurred = level.data.clone();
    gaussian_blur_7x7_sigma2(&level, &mut blurred);
    let smooth = ImageView {
        data: &blurred,
        ..level.view()
    };
    let pattern = descriptor_pattern(params.patch_size, params.wta_k);
    Ok(angles
        .into_iter()
        .map(|a| a.map(|(x, y, angle)| describe(&smooth, x, y, angle, &pattern, params.wta_k)))
        .collect())
}

/// Distance from the image edge (px) below which [`orb_describe`] gives no descriptor: the
/// pattern's reach once rotated, `⌈(patch_size / 2)·√2⌉`, plus the blur's 3 px.
pub fn orb_describe_margin(params: &OrbParams) -> usize {
    ((params.patch_size / 2) as f64 * 2f64.sqrt()).ceil() as usize + 3
}

/// Keypoints (level-0 coordinates) and descriptors of one level.
fn describe_level(
    l: usize,
    level: &OrbLevel,
    budget: usize,
    params: &OrbParams,
    umax: &[i32],
    pattern: &[(i32, i32)],
) -> (Vec<Keypoint>, Vec<Descriptor>) {
    let mut corners = Vec::new();
    let points = detect_level(level, budget, params, umax, &mut corners);
    if points.is_empty() {
        return (Vec::new(), Vec::new());
    }
    let mut blurred = level.data.clone();
    gaussian_blur_7x7_sigma2(level, &mut blurred);
    let view = ImageView {
        data: &blurred,
        ..level.view()
    };
    let s = level.scale;
    let inv = 1.0 / s;
    let mut keypoints = Vec::with_capacity(points.len());
    let mut descriptors = Vec::with_capacity(points.len());
    for p in &points {
        let (x, y) = (p.x as f32 * s, p.y as f32 * s);
        // OpenCV finds the descriptor centre from the level-0 position.
        let cx = (x * inv).round_ties_even() as usize;
        let cy = (y * inv).round_ties_even() as usize;
        descriptors.push(describe(&view, cx, cy, p.angle, pattern, params.wta_k));
        keypoints.push(Keypoint {
            x,
            y,
            size: params.patch_size as f32 * s,
            angle: p.angle,
            response: p.response,
            octave: l as i32,
        });
    }
    (keypoints, descriptors)
}

/// FAST, border filter, the two cuts and orientation on one level.
fn detect_level(
    level: &OrbLevel,
    budget: usize,
    params: &OrbParams,
    umax: &[i32],
    corners: &mut Vec<FastCorner>,
) -> Vec<LevelPoint> {
    let view = level.view();
    let mask = level.mask_view();
    let fast = FastParams {
        threshold: params.fast_threshold,
        nonmax_suppression: true,
    };
    fast_corners(&view, mask.as_ref(), &fast, corners);
    let e = params.edge_threshold;
    if e > 0 {
        if level.width <= 2 * e || level.height <= 2 * e {
            corners.clear();
        } else {
            let (xe, ye) = ((level.width - e) as u32, (level.height - e) as u32);
            corners.retain(|c| c.x >= e as u32 && c.y >= e as u32 && c.x < xe && c.y < ye);
        }
    }
    let mut points: Vec<LevelPoint> = corners
        .iter()
        .map(|c| LevelPoint {
            x: c.x,
            y: c.y,
            response: c.score as f32,
            angle: 0.0,
        })
        .collect();
    match params.score_type {
        OrbScore::Harris => {
            retain_best(&mut points, 2 * budget);
            for p in points.iter_mut() {
                p.response = harris_response(&view, p.x as usize, p.y as usize);
            }
            retain_best(&mut points, budget);
        }
        OrbScore::Fast => retain_best(&mut points, budget),
    }
    let half = (params.patch_size / 2) as i32;
    for p in points.iter_mut() {
        p.angle = ic_angle(&view, p.x as usize, p.y as usize, half, umax);
    }
    points
}

/// OpenCV's `KeyPointsFilter::retainBest`: when there are more than `n` points, keep those whose
/// response is at least the `n`-th largest (so ties at the cut are all kept). Order is not kept.
fn retain_best(points: &mut Vec<LevelPoint>, n: usize) {
    if points.len() <= n {
        return;
    }
    if n == 0 {
        points.clear();
        return;
    }
    let mut r: Vec<f32> = points.iter().map(|p| p.response).collect();
    let (_, nth, _) = r.select_nth_unstable_by(n - 1, |a, b| b.total_cmp(a));
    let cut = *nth;
    points.retain(|p| p.response >= cut);
}

/// OpenCV's ORB Harris response at level pixel (x, y): 3×3 Sobel-like gradients summed in `i32`
/// over the 7×7 block, then `(a·b − c² − k(a + b)²)·scale⁴` in f32, `scale = 1/(4·7·255)`.
fn harris_response(img: &ImageView<'_>, x: usize, y: usize) -> f32 {
    const BLOCK: usize = 7;
    const K: f32 = 0.04;
    let scale = 1.0f32 / ((1 << 2) as f32 * BLOCK as f32 * 255.0);
    let scale_sq_sq = scale * scale * scale * scale;
    let step = img.stride as isize;
    let (mut a, mut b, mut c) = (0i32, 0i32, 0i32);
    let r = (BLOCK / 2) as isize;
    let base = img.origin as isize + (y as isize - r) * step + x as isize - r;
    let d = img.data;
    let at = |i: isize| d[i as usize] as i32;
    for i in 0..BLOCK as isize {
        for j in 0..BLOCK as isize {
            let p = base + i * step + j;
            let ix = (at(p + 1) - at(p - 1)) * 2
                + (at(p - step + 1) - at(p - step - 1))
                + (at(p + step + 1) - at(p + step - 1));
            let iy = (at(p + step) - at(p - step)) * 2
                + (at(p + step - 1) - at(p - step - 1))
                + (at(p + step + 1) - at(p - step + 1));
            a += ix * ix;
            b += iy * iy;
            c += ix * iy;
        }
    }
    let (af, bf, cf) = (a as f32, b as f32, c as f32);
    (af * bf - cf * cf - K * (af + bf) * (af + bf)) * scale_sq_sq
}

/// Half-widths of the rows of the orientation disc of radius `half` (OpenCV's `umax`, made
/// symmetric in x and y as OpenCV does).
fn disc_row_extents(half: usize) -> Vec<i32> {
    let mut umax = vec![0i32; half + 2];
    let r = half as f32 * 2f32.sqrt() / 2.0;
    let vmax = (r + 1.0).floor() as usize;
    let vmin = r.ceil() as usize;
    for (v, u) in umax.iter_mut().enumerate().take(vmax.min(half + 1) + 1) {
        let d = (half * half) as f64 - (v * v) as f64;
        *u = d.max(0.0).sqrt().round_ties_even() as i32;
    }
    let mut v0 = 0usize;
    let mut v = half;
    while v >= vmin && v > 0 {
        while umax[v0] == umax[v0 + 1] {
            v0 += 1;
        }
        umax[v] = v0 as i32;
        v0 += 1;
        v -= 1;
    }
    umax
}

/// Intensity-centroid orientation at level pixel (x, y) (degrees, [0, 360)).
fn ic_angle(img: &ImageView<'_>, x: usize, y: usize, half: i32, umax: &[i32]) -> f32 {
    let step = img.stride as isize;
    let c = (img.origin + y * img.stride + x) as isize;
    let d = img.data;
    let at = |i: isize| d[i as usize] as i32;
    let (mut m01, mut m10) = (0i32, 0i32);
    for u in -half..=half {
        m10 += u * at(c + u as isize);
    }
    for v in 1..=half {
        let mut v_sum = 0;
        let dv = umax[v as usize];
        for u in -dv..=dv {
            let (plus, minus) = (
                at(c + u as isize + v as isize * step),
                at(c + u as isize - v as isize * step),
            );
            v_sum += plus - minus;
            m10 += u * (plus + minus);
        }
        m01 += v * v_sum;
    }
    fast_atan2(m01 as f32, m10 as f32)
}

// The polynomial's coefficients are OpenCV's literals, kept digit for digit.
#[allow(clippy::excessive_precision)]
/// OpenCV's `cv::fastAtan2(y, x)`: a 7th-order polynomial in `min/max` of |x|, |y| (degrees,
/// [0, 360)), evaluated in f32 as OpenCV does.
pub fn fast_atan2(y: f32, x: f32) -> f32 {
    const R2D: f64 = 180.0 / std::f64::consts::PI;
    let p1 = 0.999_787_841_279_480_7f32 * R2D as f32;
    let p3 = -0.325_808_397_464_097_5f32 * R2D as f32;
    let p5 = 0.155_578_651_846_328_1f32 * R2D as f32;
    let p7 = -0.044_326_555_547_921_28f32 * R2D as f32;
    let eps = f64::EPSILON as f32;
    let (ax, ay) = (x.abs(), y.abs());
    let mut a = if ax >= ay {
        let c = ay / (ax + eps);
        let c2 = c * c;
        (((p7 * c2 + p5) * c2 + p3) * c2 + p1) * c
    } else {
        let c = ax / (ay + eps);
        let c2 = c * c;
        90.0 - (((p7 * c2 + p5) * c2 + p3) * c2 + p1) * c
    };
    if x < 0.0 {
        a = 180.0 - a;
    }
    if y < 0.0 {
        a = 360.0 - a;
    }
    a
}

/// OpenCV's 64-bit multiply-with-carry `cv::RNG`, for the patterns it generates.
struct CvRng(u64);

impl CvRng {
    fn next(&mut self) -> u32 {
        self.0 = (self.0 as u32 as u64).wrapping_mul(4_164_903_690) + (self.0 >> 32);
        self.0 as u32
    }

    fn uniform(&mut self, a: i32, b: i32) -> i32 {
        if a == b {
            a
        } else {
            (self.next() % (b - a) as u32) as i32 + a
        }
    }
}

/// The descriptor's sample points: 512 for `wta_k` 2 and 4, 384 for 3, as OpenCV builds them
/// (the learned pattern for patch 31, else `makeRandomPattern`; tuples for `wta_k` > 2 drawn by
/// `initializeOrbPattern`).
fn descriptor_pattern(patch_size: usize, wta_k: u8) -> Vec<(i32, i32)> {
    const NPOINTS: usize = 512;
    let base: Vec<(i32, i32)> = if patch_size == 31 {
        BIT_PATTERN_31
            .iter()
            .flat_map(|t| [(t[0] as i32, t[1] as i32), (t[2] as i32, t[3] as i32)])
            .collect()
    } else {
        let mut rng = CvRng(0x3498_5739);
        let h = (patch_size / 2) as i32;
        (0..NPOINTS)
            .map(|_| {
                let x = rng.uniform(-h, h + 1);
                let y = rng.uniform(-h, h + 1);
                (x, y)
            })
            .collect()
    };
    if wta_k == 2 {
        return base;
    }
    let (ntuples, k) = (32 * 4, wta_k as usize);
    let mut rng = CvRng(0x1234_5678);
    let mut out = vec![(0, 0); ntuples * k];
    for i in 0..ntuples {
        for j in 0..k {
            loop {
                let pt = base[rng.uniform(0, NPOINTS as i32) as usize];
                if !out[k * i..k * i + j].contains(&pt) {
                    out[k * i + j] = pt;
                    break;
                }
            }
        }
    }
    out
}

/// One rBRIEF descriptor at level pixel (cx, cy) of the smoothed level.
fn describe(
    img: &ImageView<'_>,
    cx: usize,
    cy: usize,
    angle_deg: f32,
    pattern: &[(i32, i32)],
    wta_k: u8,
) -> Descriptor {
    let angle = angle_deg * (std::f64::consts::PI / 180.0) as f32;
    let (a, b) = (angle.cos(), angle.sin());
    let step = img.stride as isize;
    let center = (img.origin + cy * img.stride + cx) as isize;
    let value = |p: (i32, i32)| -> i32 {
        let (px, py) = (p.0 as f32, p.1 as f32);
        let x = px * a - py * b;
        let y = px * b + py * a;
        // cvRound: adding and removing 1.5·2²³ rounds to an integer, half to even (|x| < 2²²).
        const MAGIC: f32 = 12_582_912.0;
        let (ix, iy) = (
            ((x + MAGIC) - MAGIC) as isize,
            ((y + MAGIC) - MAGIC) as isize,
        );
        img.data[(center + iy * step + ix) as usize] as i32
    };
    let mut out = [0u8; 32];
    match wta_k {
        2 => {
            for (i, byte) in out.iter_mut().enumerate() {
                let mut v = 0u8;
                for bit in 0..8 {
                    let k = 16 * i + 2 * bit;
                    v |= ((value(pattern[k]) < value(pattern[k + 1])) as u8) << bit;
                }
                *byte = v;
            }
        }
        3 => {
            for (i, byte) in out.iter_mut().enumerate() {
                let mut v = 0u8;
                for q in 0..4 {
                    let k = 12 * i + 3 * q;
                    let (t0, t1, t2) = (
                        value(pattern[k]),
                        value(pattern[k + 1]),
                        value(pattern[k + 2]),
                    );
                    let code = if t2 > t1 {
                        if t2 > t0 { 2 } else { 0 }
                    } else {
                        (t1 > t0) as u8
                    };
                    v |= code << (2 * q);
                }
                *byte = v;
            }
        }
        _ => {
            for (i, byte) in out.iter_mut().enumerate() {
                let mut v = 0u8;
                for q in 0..4 {
                    let k = 16 * i + 4 * q;
                    let (mut t0, t1, mut t2, t3) = (
                        value(pattern[k]),
                        value(pattern[k + 1]),
                        value(pattern[k + 2]),
                        value(pattern[k + 3]),
                    );
                    let (mut u, mut w) = (0u8, 2u8);
                    if t1 > t0 {
                        t0 = t1;
                        u = 1;
                    }
                    if t3 > t2 {
                        t2 = t3;
                        w = 3;
                    }
                    v |= (if t0 > t2 { u } else { w }) << (2 * q);
                }
                *byte = v;
            }
        }
    }
    Descriptor(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn budgets_match_opencv_for_1000_and_500() {
        assert_eq!(
            level_budgets(1000, 1.2, 8),
            vec![217, 181, 151, 126, 105, 87, 73, 60]
        );
        let b = level_budgets(500, 1.2, 8);
        assert_eq!(b.iter().sum::<usize>(), 500);
        assert_eq!(level_budgets(10, 2.0, 1), vec![10]);
    }

    #[test]
    fn fast_atan2_is_within_its_documented_accuracy() {
        for i in 0..360 {
            let t = (i as f64 + 0.37).to_radians();
            let got = fast_atan2(t.sin() as f32, t.cos() as f32) as f64;
            let want = (i as f64 + 0.37).rem_euclid(360.0);
            // OpenCV documents fastAtan2 as accurate to about 0.3°.
            assert!((got - want).abs() < 0.3, "{i}: {got} vs {want}");
        }
        assert_eq!(fast_atan2(0.0, 0.0), 0.0);
    }

    #[test]
    fn disc_extents_are_opencvs_for_radius_15() {
        assert_eq!(
            disc_row_extents(15),
            vec![
                15, 15, 15, 15, 14, 14, 14, 13, 13, 12, 11, 10, 9, 8, 6, 3, 0
            ]
        );
    }

    #[test]
    fn opencv_rng_first_values() {
        // cv::RNG(0x12345678): state ← (u32)state·4164903690 + state>>32.
        let mut r = CvRng(0x1234_5678);
        let first = r.next();
        assert_eq!(first as u64, (0x1234_5678u64 * 4_164_903_690) & 0xffff_ffff);
    }

    /// Seeded bright squares (5–12 px) on a dark ground: FAST corners everywhere.
    fn blocks(w: usize, h: usize, seed: u64) -> GrayU8 {
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        let mut img = GrayU8::filled(w, h, 30);
        for _ in 0..w * h / 200 {
            let s = rng.random_range(5..13);
            let (x0, y0) = (rng.random_range(0..w - s), rng.random_range(0..h - s));
            let v: u8 = rng.random_range(90..=250);
            for y in y0..y0 + s {
                for x in x0..x0 + s {
                    img.set(x, y, v);
                }
            }
        }
        img
    }

    #[test]
    fn describe_at_points_equals_detect_and_compute_on_level_0() {
        let img = blocks(320, 240, 3);
        let p = OrbParams {
            n_levels: 1,
            ..OrbParams::default()
        };
        let f = orb_detect_and_compute(&img, None, &p).unwrap();
        println!("{} keypoints", f.keypoints.len());
        let level0: Vec<usize> = (0..f.keypoints.len())
            .filter(|&i| f.keypoints[i].octave == 0)
            .collect();
        let margin = orb_describe_margin(&p) as f32;
        let pts: Vec<[f32; 2]> = level0
            .iter()
            .map(|&i| [f.keypoints[i].x, f.keypoints[i].y])
            .collect();
        let got = orb_describe(&img, &pts, &p).unwrap();
        let mut compared = 0;
        for (k, &i) in level0.iter().enumerate() {
            let [x, y] = pts[k];
            let inside = x >= margin && y >= margin && x <= 319.0 - margin && y <= 239.0 - margin;
            assert_eq!(got[k].is_some(), inside, "point {k} at ({x}, {y})");
            if let Some(d) = got[k] {
                assert_eq!(d, f.descriptors[i], "point {k}");
                compared += 1;
            }
        }
        assert!(
            compared >= 10,
            "only {compared} level-0 keypoints inside the margin"
        );
        // One point alone reads the tightest box around it: the same descriptor.
        for (k, pt) in pts.iter().enumerate() {
            assert_eq!(
                orb_describe(&img, &[*pt], &p).unwrap(),
                vec![got[k]],
                "point {k} alone"
            );
        }
        // Off-image, non-finite and empty input: no descriptor, no panic.
        let odd = orb_describe(&img, &[[f32::NAN, 5.0], [-3.0, 50.0], [80.0, 1e9]], &p).unwrap();
        assert_eq!(odd, vec![None, None, None]);
        assert!(orb_describe(&img, &[], &p).unwrap().is_empty());
        assert!(matches!(
            orb_describe(&GrayU8::new(0, 0), &[[1.0, 1.0]], &p),
            Err(FeatureError::EmptyImage { .. })
        ));
        assert!(matches!(
            orb_describe(&img, &[[80.0, 60.0]], &OrbParams { wta_k: 7, ..p }),
            Err(FeatureError::InvalidParams { .. })
        ));
    }

    #[test]
    fn bad_input_is_an_error_not_a_panic() {
        let img = GrayU8::filled(100, 100, 7);
        let p = OrbParams::default();
        assert!(matches!(
            orb_detect_and_compute(&GrayU8::new(0, 0), None, &p),
            Err(FeatureError::EmptyImage { .. })
        ));
        assert!(matches!(
            orb_detect_and_compute(&GrayU8::new(60, 200), None, &p),
            Err(FeatureError::ImageTooSmall { .. })
        ));
        assert!(matches!(
            orb_detect_and_compute(&img, Some(&GrayU8::new(99, 100)), &p),
            Err(FeatureError::SizeMismatch { .. })
        ));
        for bad in [
            OrbParams { n_features: 0, ..p },
            OrbParams {
                scale_factor: 1.0,
                ..p
            },
            OrbParams {
                scale_factor: f32::NAN,
                ..p
            },
            OrbParams { n_levels: 0, ..p },
            OrbParams {
                first_level: 8,
                ..p
            },
            OrbParams { wta_k: 5, ..p },
            OrbParams { patch_size: 1, ..p },
        ] {
            assert!(matches!(
                orb_detect_and_compute(&img, None, &bad),
                Err(FeatureError::InvalidParams { .. })
            ));
        }
        let flat = orb_detect_and_compute(&img, None, &p).expect("valid");
        assert!(flat.keypoints.is_empty() && flat.descriptors.is_empty());
    }
}
