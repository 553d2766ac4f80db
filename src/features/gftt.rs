//! Shi–Tomasi corners, as OpenCV 4.6's `cv::goodFeaturesToTrack` (modules/imgproc/src/
//! featureselect.cpp, with `cv::cornerMinEigenVal` / `cv::cornerHarris` from corner.cpp), then
//! sub-pixel refinement as `cv::cornerSubPix` ([`super::subpix`]), as Kimera-VIO's monocular
//! frontend runs them.
//!
//! 1. Gradients: 3×3 Sobel in `f32`, scaled by 1 / (4 · block · 255) (OpenCV's scale for 8-bit
//!    input), borders `BORDER_REFLECT_101`; the x derivative's smoothing [1 2 1] runs down the
//!    columns, the y derivative's along the rows.
//! 2. Structure tensor: Ix², IxIy, Iy² summed over block × block (unnormalised box filter, sums in
//!    `f64` as OpenCV's, reflected borders); the score is its smaller eigenvalue
//!    (a + c)/2 − √(((a − c)/2)² + b²), or with `harris_k`, a·c − b² − k·(a + c)².
//! 3. Selection: scores at most `quality_level` × the maximum (over the mask) are zeroed; a corner
//!    is a non-zero score equal to its 3×3 maximum, one pixel in from the border, inside the
//!    mask; corners are sorted by score (ties: the later pixel in raster order first, OpenCV's
//!    pointer order) and taken greedily, skipping any closer than `min_distance` to one already
//!    taken (OpenCV's grid of `round(min_distance)` cells), up to `max_corners`.
//! 4. Optionally [`Spread::Grid`] caps the corners per cell of a grid, so they cover the target
//!    rather than its brightest edge (off by default: OpenCV has no such step).
//!
//! Defaults are Kimera-VIO's (params/Euroc/FrontendParams.yaml: `maxFeaturesPerFrame: 300`,
//! `quality_level: 0.001`, `min_distance: 20`, `block_size: 3`, `use_harris_detector: 0`,
//! `k: 0.04`, `enable_subpixel_corner_finder: 1` with [`SubPixParams::default`]).
//!
//! Agreement with OpenCV 4.6 (`tests/gftt_opencv.rs`, 28 images — 10 synthetic textures, 18
//! rendered frames): the corners are identical — all 4911 with Kimera's parameters, all 1166
//! with Harris, a mask, block 5 and a zero zone, before and after refinement (tolerances
//! `GFTT_MATCH_PX` = 0, `GFTT_MAX_MISS_FRACTION` = 0; the issue asked for 95 % within 0.05 px).
//! The score maps are bit-identical on 95.15 % of the pixels and within 3.8e-5 relative
//! elsewhere (`SCORE_MAX_REL` = 5e-5): OpenCV's AVX2 Sobel fuses its multiply–adds, which the
//! two Sobel passes here reproduce with `mul_add`; the rest differ in the last bits.
//!
//! Speed (`benches/klt.rs`, 1024×1024 noise, Kimera's parameters with cornerSubPix; process CPU
//! time, `VISTIR_BENCH_CPU_TIME=1`, as the shared 2-core machine ran at a load of ~10): 40.6 ms
//! against OpenCV 4.6's 55.5 ms with one thread each (0.73×; issue #5 asked ≤ 1.0×, from 1.6×
//! before), 2-thread pools 41.0 against 55.1 ms of total CPU. The score map is computed in
//! strips of 32 rows (Sobel, products, box sums and score of a strip stay in the core's cache;
//! the arithmetic per pixel is unchanged), the 3×3 maximum as row maxima combined down the
//! columns, and the candidates sorted as packed u64 keys, only as far as the greedy spacing
//! reaches (a block at a time, the same order as a full sort).

use rayon::prelude::*;

use super::pyramid::reflect101;
pub use super::subpix::{SubPixParams, corner_sub_pix};
use super::{FeatureError, Keypoint};
use crate::imgproc::GrayU8;
use crate::num::larger;

/// How to spread corners over the image (after OpenCV's selection, which has none).
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, rename_all = "snake_case")]
pub enum Spread {
    /// OpenCV's selection as is.
    None,
    /// At most ⌈max_corners / (cols · rows)⌉ corners per cell of a `cols × rows` grid, strongest
    /// first (Kimera's binning with `nr_horizontal_bins` × `nr_vertical_bins`).
    Grid { cols: usize, rows: usize },
}

/// Parameters of [`gftt`].
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GfttParams {
    /// Most corners returned; 0 for no limit. Default 300 (Kimera `maxFeaturesPerFrame`).
    pub max_corners: usize,
    /// Minimum score as a fraction of the best score (> 0). Default 0.001 (Kimera).
    pub quality_level: f64,
    /// Minimum distance between returned corners (px, before refinement). Default 20 (Kimera).
    pub min_distance: f64,
    /// Side of the structure-tensor window (px, odd). Default 3 (Kimera `block_size`).
    pub block_size: usize,
    /// `Some(k)`: score with Harris' a·c − b² − k·(a + c)² instead of the minimum eigenvalue.
    /// Default `None` (Kimera `use_harris_detector: 0`; its k is 0.04).
    pub harris_k: Option<f64>,
    /// Sub-pixel refinement; `None` leaves integer positions. Default Kimera's
    /// [`SubPixParams::default`].
    pub sub_pix: Option<SubPixParams>,
    /// Spreading over the image. Default [`Spread::None`] (OpenCV parity).
    pub spread: Spread,
}

impl Default for GfttParams {
    fn default() -> Self {
        Self {
            max_corners: 300,
            quality_level: 0.001,
            min_distance: 20.0,
            block_size: 3,
            harris_k: None,
            sub_pix: Some(SubPixParams::default()),
            spread: Spread::None,
        }
    }
}

/// Detects corners in `img` (see the module documentation), strongest first. Each keypoint has
/// OpenCV's `GFTTDetector` fields: `size` = block size, `angle` = −1, `response` = the score at
/// the integer corner, `octave` 0. `mask` (same size; non-zero = allowed) restricts both the
/// maximum used by `quality_level` and the corners. Errors: an empty image, a mask of another
/// size, parameters out of range, or (with refinement) an image smaller than its window needs.
pub fn gftt(
    img: &GrayU8,
    mask: Option<&GrayU8>,
    params: &GfttParams,
) -> Result<Vec<Keypoint>, FeatureError> {
    let what = "gftt";
    validate(params)?;
    if img.is_empty() {
        return Err(FeatureError::EmptyImage { what });
    }
    let (w, h) = img.size();
    if (w * h) as u64 > u32::MAX as u64 {
        // The selection sorts (score, pixel index) packed in 64 bits.
        return Err(FeatureError::InvalidParams {
            field: "img",
            reason: format!("a {w}x{h} image has more than 2^32 pixels"),
        });
    }
    if let Some(m) = mask
        && m.size() != (w, h)
    {
        return Err(FeatureError::SizeMismatch {
            what: "gftt mask",
            width: w,
            height: h,
            got_width: m.width(),
            got_height: m.height(),
        });
    }
    if let Some(sp) = &params.sub_pix {
        let need = 2 * sp.half_window + 5;
        if w < need || h < need {
            return Err(FeatureError::ImageTooSmall {
                what,
                width: w,
                height: h,
                need: format!("at least {need} px on each side for sub-pixel refinement"),
            });
        }
    }
    let picked = match mask.map(|m| mask_window(m, params)) {
        // Nothing allowed: no corners (as the full-image selection would find).
        Some(None) => Vec::new(),
        Some(Some((x0, y0, cw, ch))) if (cw, ch) != (w, h) => {
            let crop = |g: &GrayU8| g.crop(x0, y0, cw, ch).expect("the window lies inside");
            let (sub, sub_mask) = (crop(img), mask.map(crop));
            let score = corner_score(&sub, params.block_size, params.harris_k);
            let mut picked = select(&score, cw, ch, sub_mask.as_ref(), params);
            for p in &mut picked {
                (p.0, p.1) = (p.0 + x0, p.1 + y0);
            }
            picked
        }
        _ => {
            let score = corner_score(img, params.block_size, params.harris_k);
            select(&score, w, h, mask, params)
        }
    };
    let mut points: Vec<[f32; 2]> = picked
        .iter()
        .map(|&(x, y, _)| [x as f32, y as f32])
        .collect();
    if let Some(sp) = &params.sub_pix {
        corner_sub_pix(img, &mut points, sp)?;
    }
    Ok(picked
        .iter()
        .zip(&points)
        .map(|(&(_, _, r), p)| Keypoint {
            x: p[0],
            y: p[1],
            size: params.block_size as f32,
            angle: -1.0,
            response: r,
            octave: 0,
        })
        .collect())
}

/// The part of the image the selection needs when `mask` allows only some pixels: the mask's
/// bounding box grown by `block / 2 + 2` px (a corner's 3×3 neighbours must have their
/// full-image scores, and a score reads `block / 2 + 1` px around it, so the crop's own reflected
/// borders touch none of them), its top-left corner moved down to a multiple of the min-distance
/// cell so the spacing grid's cells are the full image's. Every score, candidate, tie order and
/// grid test inside it is then the full image's, so the corners are identical and only the
/// work shrinks to the target's box (`(x0, y0, width, height)`; `None` when the mask allows
/// nothing). With [`Spread::Grid`], whose cells span the image, the whole image is used.
fn mask_window(mask: &GrayU8, p: &GfttParams) -> Option<(usize, usize, usize, usize)> {
    let (w, h) = mask.size();
    if p.spread != Spread::None {
        return Some((0, 0, w, h));
    }
    let (mut x_lo, mut x_hi, mut y_lo, mut y_hi) = (usize::MAX, 0, usize::MAX, 0);
    for y in 0..h {
        let row = mask.row(y);
        let Some(first) = row.iter().position(|&v| v != 0) else {
            continue;
        };
        let last = row
            .iter()
            .rposition(|&v| v != 0)
            .expect("a non-zero sample exists");
        (x_lo, x_hi) = (x_lo.min(first), x_hi.max(last + 1));
        (y_lo, y_hi) = (y_lo.min(y), y + 1);
    }
    if x_hi == 0 {
        return None;
    }
    let margin = p.block_size / 2 + 2;
    let cell = if p.min_distance >= 1.0 {
        p.min_distance.round_ties_even() as usize
    } else {
        1
    };
    let down = |v: usize| v.saturating_sub(margin) / cell * cell;
    let (x0, y0) = (down(x_lo), down(y_lo));
    let (x1, y1) = ((x_hi + margin).min(w), (y_hi + margin).min(h));
    Some((x0, y0, x1 - x0, y1 - y0))
}

fn validate(p: &GfttParams) -> Result<(), FeatureError> {
    let invalid = |field, reason: String| Err(FeatureError::InvalidParams { field, reason });
    if !(p.quality_level > 0.0 && p.quality_level.is_finite()) {
        return invalid("quality_level", format!("{} is not > 0", p.quality_level));
    }
    if !(p.min_distance >= 0.0 && p.min_distance.is_finite()) {
        return invalid("min_distance", format!("{} is not ≥ 0", p.min_distance));
    }
    if p.block_size.is_multiple_of(2) {
        return invalid("block_size", format!("{} is not odd", p.block_size));
    }
    if let Some(k) = p.harris_k
        && !k.is_finite()
    {
        return invalid("harris_k", "not finite".into());
    }
    if let Spread::Grid { cols, rows } = p.spread
        && (cols == 0 || rows == 0)
    {
        return invalid("spread", format!("a {cols}×{rows} grid has no cells"));
    }
    Ok(())
}

/// The corner score of every pixel: `cv::cornerMinEigenVal(img, dst, block, 3)`, or
/// `cv::cornerHarris(img, dst, block, 3, k)` with `harris_k`.
///
/// OpenCV 4.6 runs the Sobel filter in its AVX2 code path, whose multiply–adds are fused; the
/// two Sobel passes here use `f32::mul_add` in the same places (hardware FMA when the CPU has it,
/// the correctly rounded software routine otherwise — the same result either way).
pub fn corner_score(img: &GrayU8, block: usize, harris_k: Option<f64>) -> Vec<f32> {
    let (w, h) = img.size();
    let mut score = vec![0f32; w * h];
    if w == 0 || h == 0 {
        return score;
    }
    let r = block / 2;
    let bx: Vec<usize> = (0..w + 2 * r)
        .map(|p| reflect101(p as isize - r as isize, w))
        .collect();
    score
        .par_chunks_mut(SCORE_STRIP * w)
        .enumerate()
        .for_each_init(StripScratch::default, |scratch, (i, out)| {
            let y0 = i * SCORE_STRIP;
            score_strip(img, block, harris_k, &bx, y0, out, scratch)
        });
    score
}

/// Rows of the score map computed together: the Sobel, product and box-sum rows they need (with
/// a halo of block/2 + 1 rows, recomputed by the neighbouring strip) stay in the core's cache
/// instead of going through full-image planes. The arithmetic per pixel is unchanged.
const SCORE_STRIP: usize = 32;

/// Per-thread buffers of [`score_strip`].
#[derive(Default)]
struct StripScratch {
    /// Central differences and scaled smoothings of the strip's Sobel rows.
    rdiff: Vec<f32>,
    rsmooth: Vec<f32>,
    /// Ix², IxIy, Iy² of one row.
    cov: Vec<f32>,
    /// Box row sums of the strip's rows: (row, channel, x).
    rowsum: Vec<f64>,
    /// Column sums of one output row: (channel, x).
    acc: Vec<f64>,
}

/// The score rows y0 … y0 + out.len()/w − 1 (see [`corner_score`]).
fn score_strip(
    img: &GrayU8,
    block: usize,
    harris_k: Option<f64>,
    bx: &[usize],
    y0: usize,
    out: &mut [f32],
    sc: &mut StripScratch,
) {
    let (w, h) = img.size();
    let y1 = y0 + out.len() / w;
    let r = block / 2;
    let scale = (1.0 / (4.0 * block as f64 * 255.0)) as f32;
    let (f1, f0) = (scale, 2.0 * scale);
    let refl = |y: usize, k: usize, r: usize| reflect101(y as isize + k as isize - r as isize, h);
    // Image rows whose box sums the strip reads, and the Sobel rows those need.
    let span = |ys: &mut dyn Iterator<Item = usize>| {
        ys.fold((usize::MAX, 0), |(lo, hi), y| (lo.min(y), hi.max(y + 1)))
    };
    let (blo, bhi) = span(&mut (y0..y1).flat_map(|y| (0..block).map(move |k| refl(y, k, r))));
    let (slo, shi) = span(&mut (blo..bhi).flat_map(|y| (0..3).map(move |k| refl(y, k, 1))));
    let (ns, nb) = (shi - slo, bhi - blo);
    sc.rdiff.resize(ns * w, 0.0);
    sc.rsmooth.resize(ns * w, 0.0);
    sc.cov.resize(3 * w, 0.0);
    sc.rowsum.resize(3 * nb * w, 0.0);
    sc.acc.resize(3 * w, 0.0);
    for y in slo..shi {
        let o = (y - slo) * w;
        sobel_row_any(
            img.row(y),
            f0,
            f1,
            &mut sc.rdiff[o..o + w],
            &mut sc.rsmooth[o..o + w],
        );
    }
    for y in blo..bhi {
        let o: [usize; 3] = std::array::from_fn(|k| (refl(y, k, 1) - slo) * w);
        let (rd, rs) = (&sc.rdiff, &sc.rsmooth);
        let rows = [
            &rd[o[0]..o[0] + w],
            &rd[o[1]..o[1] + w],
            &rd[o[2]..o[2] + w],
            &rs[o[0]..o[0] + w],
            &rs[o[2]..o[2] + w],
        ];
        let (xx, rest) = sc.cov.split_at_mut(w);
        let (xy, yy) = rest.split_at_mut(w);
        sobel_column_any(rows, f0, f1, [xx, xy, yy]);
        for ch in 0..3 {
            let o = ((y - blo) * 3 + ch) * w;
            box_row_any(
                &sc.cov[ch * w..(ch + 1) * w],
                bx,
                block,
                &mut sc.rowsum[o..o + w],
            );
        }
    }
    let mut ys = vec![0usize; block];
    for (y, o) in (y0..y1).zip(out.chunks_exact_mut(w)) {
        for (k, v) in ys.iter_mut().enumerate() {
            *v = refl(y, k, r) - blo;
        }
        score_row_any(&sc.rowsum, w, &ys, harris_k, &mut sc.acc, o);
    }
}

/// Declares `$any`, which calls the `#[inline(always)]` kernel `$kernel` through the
/// `#[target_feature(enable = "avx2,fma")]` function `$fma` when the CPU has AVX2 and FMA (so
/// the kernel is inlined into that context and `mul_add` is one instruction rather than a call
/// to the software routine), else directly. Both give the same bits: `mul_add` is correctly
/// rounded either way, and Rust never fuses the plain `a * b + c` operations.
macro_rules! fma_variant {
    ($any:ident, $fma:ident, $kernel:ident, ($($arg:ident: $ty:ty),*)) => {
        #[cfg(target_arch = "x86_64")]
        #[target_feature(enable = "avx2,fma")]
        unsafe fn $fma($($arg: $ty),*) {
            $kernel($($arg),*)
        }

        fn $any($($arg: $ty),*) {
            #[cfg(target_arch = "x86_64")]
            {
                if std::arch::is_x86_feature_detected!("avx2")
                    && std::arch::is_x86_feature_detected!("fma")
                {
                    // SAFETY: the CPU supports AVX2 and FMA (checked just above).
                    return unsafe { $fma($($arg),*) };
                }
            }
            $kernel($($arg),*)
        }
    };
}

fma_variant!(sobel_row_any, sobel_row_fma, sobel_row,
    (r: &[u8], f0: f32, f1: f32, d: &mut [f32], s: &mut [f32]));
fma_variant!(sobel_column_any, sobel_column_fma, sobel_column,
    (rows: [&[f32]; 5], f0: f32, f1: f32, out: [&mut [f32]; 3]));

// The selection's scans: compares and maxima only, the same bits with or without AVX2.
fma_variant!(hmax3_any, hmax3_avx2, hmax3, (src: &[f32], thresh: f32, dst: &mut [f32]));
fma_variant!(scan_row_any, scan_row_avx2, scan_row,
    (row: &[f32], around: [&[f32]; 3], ok: &[u8], thresh: f32, base: usize,
     found: &mut Vec<u64>));

fma_variant!(box_row_any, box_row_fma, box_row,
    (c: &[f32], bx: &[usize], block: usize, out: &mut [f64]));
fma_variant!(score_row_any, score_row_fma, score_row,
    (rowsum: &[f64], w: usize, ys: &[usize], harris_k: Option<f64>, acc: &mut [f64],
     out: &mut [f32]));

/// One row of the horizontal box sum (f64, left to right); `bx` maps padded columns to reflected
/// image columns for the ends.
#[inline(always)]
fn box_row(c: &[f32], bx: &[usize], block: usize, out: &mut [f64]) {
    let w = c.len();
    let r = block / 2;
    if w > 2 * r {
        if block == 3 {
            // The same sum, unrolled (Kimera's block size).
            for (o, t) in out[r..w - r].iter_mut().zip(c.windows(3)) {
                let t: &[f32; 3] = t.try_into().expect("a window of 3");
                *o = t.iter().map(|&v| v as f64).sum();
            }
        } else {
            for (o, t) in out[r..w - r].iter_mut().zip(c.windows(block)) {
                *o = t.iter().map(|&v| v as f64).sum();
            }
        }
    }
    for x in (0..r.min(w)).chain(w.saturating_sub(r).max(r.min(w))..w) {
        out[x] = (0..block).map(|k| c[bx[x + k]] as f64).sum();
    }
}

/// One row of the score from the box row sums of the strip rows `ys` (`rowsum` laid out
/// (row, channel, x)); `acc` is scratch of 3·w. Each channel is summed over `ys` in order from
/// 0, as OpenCV's column pass does, a whole row at a time.
#[inline(always)]
fn score_row(
    rowsum: &[f64],
    w: usize,
    ys: &[usize],
    harris_k: Option<f64>,
    acc: &mut [f64],
    out: &mut [f32],
) {
    for ch in 0..3 {
        let a = &mut acc[ch * w..(ch + 1) * w];
        a.fill(0.0);
        for &yy in ys {
            let src = &rowsum[(yy * 3 + ch) * w..(yy * 3 + ch + 1) * w];
            for (s, v) in a.iter_mut().zip(src) {
                *s += v;
            }
        }
    }
    let (sa, rest) = acc.split_at(w);
    let (sb, sc) = rest.split_at(w);
    let out = &mut out[..w];
    match harris_k {
        None => {
            for x in 0..w {
                let (a, b, c) = (sa[x] as f32, sb[x] as f32, sc[x] as f32);
                let (a, c) = (a * 0.5, c * 0.5);
                out[x] = (a + c) - ((a - c) * (a - c) + b * b).sqrt();
            }
        }
        Some(k) => {
            for x in 0..w {
                let (a, b, c) = (sa[x] as f32, sb[x] as f32, sc[x] as f32);
                let t = (a + c) as f64;
                out[x] = ((a * c - b * b) as f64 - k * t * t) as f32;
            }
        }
    }
}

/// One image row: `d` = the central difference, `s` = [1 2 1]·scale smoothing (OpenCV's row
/// filter order, fused: ((S₋₁·f₁) + S₀·f₀) + S₊₁·f₁), borders reflected.
#[inline(always)]
fn sobel_row(r: &[u8], f0: f32, f1: f32, d: &mut [f32], s: &mut [f32]) {
    let w = r.len();
    let one = |a: u8, b: u8, c: u8| {
        let (a, b, c) = (a as f32, b as f32, c as f32);
        (c - a, c.mul_add(f1, b.mul_add(f0, a * f1)))
    };
    if w >= 3 {
        for ((dx, sx), t) in d[1..w - 1]
            .iter_mut()
            .zip(&mut s[1..w - 1])
            .zip(r.windows(3))
        {
            (*dx, *sx) = one(t[0], t[1], t[2]);
        }
    }
    for x in [0, w - 1] {
        let (l, rr) = (reflect101(x as isize - 1, w), reflect101(x as isize + 1, w));
        (d[x], s[x]) = one(r[l], r[x], r[rr]);
    }
}

/// The column pass of one row: Ix = fused D₀·f₀ + (D₋₁ + D₊₁)·f₁, Iy = S₊₁ − S₋₁, and the
/// products. `rows` = [D₋₁, D₀, D₊₁, S₋₁, S₊₁].
#[inline(always)]
fn sobel_column(rows: [&[f32]; 5], f0: f32, f1: f32, out: [&mut [f32]; 3]) {
    let [du, dm, dd, su, sd] = rows;
    let [xx, xy, yy] = out;
    for x in 0..dm.len() {
        let gx = (du[x] + dd[x]).mul_add(f1, dm[x] * f0);
        let gy = sd[x] - su[x];
        xx[x] = gx * gx;
        xy[x] = gx * gy;
        yy[x] = gy * gy;
    }
}

/// Steps 3–4: the selected (x, y, score), strongest first.
fn select(
    score: &[f32],
    w: usize,
    h: usize,
    mask: Option<&GrayU8>,
    p: &GfttParams,
) -> Vec<(usize, usize, f32)> {
    // f32::max ignores NaN and is otherwise exact, so any grouping gives the same maximum.
    let max_of = |a: Option<f32>, b: Option<f32>| match (a, b) {
        (Some(a), Some(b)) => Some(a.max(b)),
        (a, None) => a,
        (None, b) => b,
    };
    let max = match mask {
        None => score
            .par_chunks(1 << 16)
            .map(|c| c.iter().copied().reduce(f32::max))
            .reduce(|| None, max_of),
        // Disallowed pixels count as −∞, which only matters when nothing is allowed. Eight
        // running maxima (a vectorisable loop); the maximum is the same in any grouping.
        Some(m) => score
            .par_chunks(1 << 16)
            .zip(m.data().par_chunks(1 << 16))
            .map(|(c, a)| {
                let mut best = [f32::NEG_INFINITY; 8];
                let mut any = 0u8;
                for (c8, a8) in c.chunks(8).zip(a.chunks(8)) {
                    for ((b, &v), &ok) in best.iter_mut().zip(c8).zip(a8) {
                        let v = if ok != 0 { v } else { f32::NEG_INFINITY };
                        *b = larger(*b, v);
                        any |= ok;
                    }
                }
                (any != 0).then(|| best.into_iter().fold(f32::NEG_INFINITY, larger))
            })
            .reduce(|| None, max_of),
    }
    .unwrap_or(0.0);
    let thresh = (max as f64 * p.quality_level) as f32;
    // Local maxima of the thresholded map: a pixel is a candidate when it is above the
    // threshold, allowed, and no smaller than the maximum of its 3×3 neighbourhood. The
    // neighbourhood maximum is the maximum of three horizontal 3-maxima, kept for the strip's
    // rows as they roll past (the same values whatever the strip boundaries).
    const STRIP: usize = 32;
    let interior = 1..h.saturating_sub(1);
    let rows: Vec<Vec<u64>> = interior
        .clone()
        .step_by(STRIP)
        .collect::<Vec<_>>()
        .into_par_iter()
        .map(|y0| {
            let y1 = (y0 + STRIP).min(interior.end);
            let hmax = |r: usize, dst: &mut [f32]| {
                hmax3_any(&score[r * w..(r + 1) * w], thresh, dst);
            };
            // Row r's maxima live at slot r mod 3.
            let slot = |r: usize| (r % 3) * w;
            let mut ring = vec![0f32; 3 * w];
            for r in [y0 - 1, y0] {
                hmax(r, &mut ring[slot(r)..slot(r) + w]);
            }
            let everywhere = vec![1u8; if mask.is_none() { w } else { 0 }];
            let mut found = Vec::new();
            for y in y0..y1 {
                let (su, sm, sd) = (slot(y - 1), slot(y), slot(y + 1));
                hmax(y + 1, &mut ring[sd..sd + w]);
                let row = &score[y * w..(y + 1) * w];
                let ok = mask.map_or(&everywhere[..], |m| m.row(y));
                let (up, mid, down) = (&ring[su..su + w], &ring[sm..sm + w], &ring[sd..sd + w]);
                scan_row_any(row, [up, mid, down], ok, thresh, y * w, &mut found);
            }
            found
        })
        .collect();
    let mut cand: Vec<u64> = rows.into_iter().flatten().collect();
    let max_corners = if p.max_corners == 0 {
        usize::MAX
    } else {
        p.max_corners
    };
    // With spreading, take every spaced corner first and cap the cells afterwards.
    let limit = match p.spread {
        Spread::None => max_corners,
        Spread::Grid { .. } => usize::MAX,
    };
    let mut out = Vec::new();
    if p.min_distance >= 1.0 {
        let cell = p.min_distance.round_ties_even() as usize;
        let (gw, gh) = (w.div_ceil(cell), h.div_ceil(cell));
        let mut grid: Vec<Vec<[f32; 2]>> = vec![Vec::new(); gw * gh];
        let md2 = p.min_distance * p.min_distance;
        for_each_strongest(&mut cand, limit, |key| {
            let (v, i) = decode_key(key);
            let (x, y) = (i % w, i / w);
            let (cx, cy) = (x / cell, y / cell);
            let near = (cy.saturating_sub(1)..=(cy + 1).min(gh - 1)).any(|gy| {
                (cx.saturating_sub(1)..=(cx + 1).min(gw - 1)).any(|gx| {
                    grid[gy * gw + gx].iter().any(|q| {
                        let (dx, dy) = (x as f32 - q[0], y as f32 - q[1]);
                        ((dx * dx + dy * dy) as f64) < md2
                    })
                })
            });
            if !near {
                grid[cy * gw + cx].push([x as f32, y as f32]);
                out.push((x, y, v));
            }
            out.len() < limit
        });
    } else {
        for_each_strongest(&mut cand, limit, |key| {
            let (v, i) = decode_key(key);
            out.push((i % w, i / w, v));
            out.len() < limit
        });
    }
    if let Spread::Grid { cols, rows } = p.spread {
        let quota = if p.max_corners == 0 {
            usize::MAX
        } else {
            p.max_corners.div_ceil(cols * rows)
        };
        let mut count = vec![0usize; cols * rows];
        out.retain(|&(x, y, _)| {
            let c = (y * rows / h) * cols + x * cols / w;
            count[c] += 1;
            count[c] <= quota
        });
        out.truncate(max_corners);
    }
    out
}

/// A score above the quality threshold, else 0.
#[inline(always)]
fn kept(v: f32, thresh: f32) -> f32 {
    if v > thresh { v } else { 0.0 }
}

/// `dst[x]` = the largest kept score among `src[x − 1 ..= x + 1]`, for the interior columns.
#[inline(always)]
fn hmax3(src: &[f32], thresh: f32, dst: &mut [f32]) {
    let w = src.len();
    for (d, t) in dst[1..w - 1].iter_mut().zip(src.windows(3)) {
        *d = larger(
            larger(kept(t[0], thresh), kept(t[1], thresh)),
            kept(t[2], thresh),
        );
    }
}

/// Appends the candidates of one score row (pixel index `base + x`): kept, allowed by `ok`,
/// and no smaller than the 3×3 maximum (`around`: the horizontal maxima of the rows above, at
/// and below). Eight pixels at a time into a bit mask (vectorisable), then the hits in order.
#[inline(always)]
fn scan_row(
    row: &[f32],
    around: [&[f32]; 3],
    ok: &[u8],
    thresh: f32,
    base: usize,
    found: &mut Vec<u64>,
) {
    let w = row.len();
    let [up, mid, down] = around;
    let mut x0 = 1;
    while x0 < w - 1 {
        let n = 8.min(w - 1 - x0);
        let mut hits = 0u32;
        for i in 0..n {
            let x = x0 + i;
            let v = kept(row[x], thresh);
            let top = larger(larger(up[x], mid[x]), down[x]);
            let hit = (v != 0.0) & (top <= v) & (ok[x] != 0);
            hits |= u32::from(hit) << i;
        }
        while hits != 0 {
            let x = x0 + hits.trailing_zeros() as usize;
            found.push(order_key(kept(row[x], thresh), base + x));
            hits &= hits - 1;
        }
        x0 += n;
    }
}

/// A candidate as one sortable word: the score mapped monotonically to u32 (the order of
/// `f32::total_cmp`) above the pixel index, so that descending keys are OpenCV's order —
/// strongest first, ties the later pixel first.
fn order_key(v: f32, i: usize) -> u64 {
    let b = v.to_bits();
    let k = if b >> 31 == 1 { !b } else { b | 0x8000_0000 };
    ((k as u64) << 32) | i as u64
}

/// The score and pixel index of an [`order_key`].
fn decode_key(key: u64) -> (f32, usize) {
    let k = (key >> 32) as u32;
    let b = if k >> 31 == 1 { k & 0x7fff_ffff } else { !k };
    (f32::from_bits(b), (key & 0xffff_ffff) as usize)
}

/// Calls `f` on the keys in descending order until it returns false. The greedy selection
/// usually stops long before the end, so the keys are sorted a leading block at a time (the
/// strongest `block` split off in linear time, then sorted), the block growing ×8 when more are
/// needed: the same sequence as a full sort.
fn for_each_strongest(keys: &mut [u64], wanted: usize, mut f: impl FnMut(u64) -> bool) {
    let mut block = wanted.saturating_mul(16).max(4096);
    let mut rest = keys;
    while !rest.is_empty() {
        let take = block.min(rest.len());
        if take < rest.len() {
            rest.select_nth_unstable_by(take - 1, |a, b| b.cmp(a));
        }
        let (head, tail) = rest.split_at_mut(take);
        head.sort_unstable_by(|a, b| b.cmp(a));
        for &k in head.iter() {
            if !f(k) {
                return;
            }
        }
        rest = tail;
        block = block.saturating_mul(8);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn squares() -> GrayU8 {
        // Four bright squares on a dark field; two touch the border: 12 corners inside.
        GrayU8::from_fn(120, 100, |x, y| {
            let inside =
                |c: usize, r: usize| (x / 30 == c) && (y / 25 == r) && x % 30 > 8 && y % 25 > 6;
            if inside(1, 1) || inside(2, 2) || inside(0, 3) || inside(3, 0) {
                200
            } else {
                30
            }
        })
    }

    #[test]
    fn finds_square_corners_and_honours_limits() {
        let img = squares();
        let params = GfttParams {
            sub_pix: None,
            min_distance: 5.0,
            ..GfttParams::default()
        };
        let kp = gftt(&img, None, &params).unwrap();
        assert_eq!(kp.len(), 12, "{kp:?}");
        assert!(kp.windows(2).all(|p| p[0].response >= p[1].response));
        let few = gftt(
            &img,
            None,
            &GfttParams {
                max_corners: 3,
                ..params
            },
        )
        .unwrap();
        assert_eq!(few.len(), 3);
        // A mask keeping only the left half keeps only corners there.
        let mask = GrayU8::from_fn(120, 100, |x, _| (x < 60) as u8);
        let left = gftt(&img, Some(&mask), &params).unwrap();
        assert!(!left.is_empty() && left.iter().all(|k| k.x < 60.0));
        let harris = gftt(
            &img,
            None,
            &GfttParams {
                harris_k: Some(0.04),
                ..params
            },
        )
        .unwrap();
        assert_eq!(harris.len(), 12);
        let spread = GfttParams {
            spread: Spread::Grid { cols: 2, rows: 2 },
            max_corners: 8,
            ..params
        };
        let kp = gftt(&img, None, &spread).unwrap();
        assert!(kp.len() <= 8 && !kp.is_empty());
    }

    /// A seeded texture: box-blurred uniform noise with a few bright rectangles.
    fn texture(w: usize, h: usize, seed: u64) -> GrayU8 {
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        let noise: Vec<u8> = (0..w * h).map(|_| rng.random()).collect();
        GrayU8::from_fn(w, h, |x, y| {
            let mut s = 0u32;
            for dy in 0..3 {
                for dx in 0..3 {
                    let (xx, yy) = ((x + dx).min(w - 1), (y + dy).min(h - 1));
                    s += noise[yy * w + xx] as u32;
                }
            }
            let bright = (x / 23 + y / 17) % 5 == 0;
            (s / 9 / 2 + if bright { 120 } else { 0 }) as u8
        })
    }

    /// The selection on the whole image, as `gftt` ran it before it cropped to the mask.
    fn full_image_selection(img: &GrayU8, mask: &GrayU8, p: &GfttParams) -> Vec<[f32; 2]> {
        let (w, h) = img.size();
        let score = corner_score(img, p.block_size, p.harris_k);
        let picked = select(&score, w, h, Some(mask), p);
        let mut pts: Vec<[f32; 2]> = picked
            .iter()
            .map(|&(x, y, _)| [x as f32, y as f32])
            .collect();
        if let Some(sp) = &p.sub_pix {
            corner_sub_pix(img, &mut pts, sp).unwrap();
        }
        pts
    }

    #[test]
    fn cropping_to_the_mask_changes_no_corner() {
        let (w, h) = (160, 120);
        let img = texture(w, h, 11);
        // Windows inside, touching each border, a corner blob, one pixel, and nothing.
        let masks: Vec<GrayU8> = vec![
            GrayU8::from_fn(w, h, |x, y| {
                u8::from((37..101).contains(&x) && (29..77).contains(&y))
            }),
            GrayU8::from_fn(w, h, |x, y| u8::from(x < 40 && y > 20)),
            GrayU8::from_fn(w, h, |x, y| u8::from(x > 131 && y < 9)),
            GrayU8::from_fn(w, h, |x, y| {
                u8::from((x as f64 - 90.0).hypot(y as f64 - 100.0) < 30.0)
            }),
            GrayU8::from_fn(w, h, |x, y| u8::from((x, y) == (80, 60))),
            GrayU8::from_fn(w, h, |_, _| 0),
        ];
        let base = GfttParams {
            max_corners: 60,
            ..GfttParams::default()
        };
        let variants = [
            base,
            GfttParams {
                min_distance: 7.4,
                ..base
            },
            GfttParams {
                min_distance: 0.0,
                sub_pix: None,
                ..base
            },
            GfttParams {
                block_size: 5,
                harris_k: Some(0.04),
                ..base
            },
            GfttParams {
                max_corners: 0,
                min_distance: 3.0,
                ..base
            },
        ];
        let mut compared = 0;
        for (mi, m) in masks.iter().enumerate() {
            for (vi, p) in variants.iter().enumerate() {
                let got: Vec<[f32; 2]> = gftt(&img, Some(m), p)
                    .unwrap()
                    .iter()
                    .map(|k| [k.x, k.y])
                    .collect();
                let want = full_image_selection(&img, m, p);
                assert_eq!(got, want, "mask {mi}, parameters {vi}");
                compared += got.len();
            }
        }
        assert!(compared > 200, "too few corners compared: {compared}");
    }

    #[test]
    fn rejects_bad_input() {
        let img = squares();
        let p = GfttParams::default();
        assert!(matches!(
            gftt(&GrayU8::new(0, 5), None, &p),
            Err(FeatureError::EmptyImage { .. })
        ));
        assert!(matches!(
            gftt(&img, Some(&GrayU8::new(10, 10)), &p),
            Err(FeatureError::SizeMismatch { .. })
        ));
        assert!(matches!(
            gftt(&GrayU8::new(20, 20), None, &p),
            Err(FeatureError::ImageTooSmall { .. })
        ));
        for bad in [
            GfttParams {
                quality_level: 0.0,
                ..p
            },
            GfttParams {
                min_distance: f64::NAN,
                ..p
            },
            GfttParams { block_size: 4, ..p },
            GfttParams {
                spread: Spread::Grid { cols: 0, rows: 1 },
                ..p
            },
        ] {
            assert!(matches!(
                gftt(&img, None, &bad),
                Err(FeatureError::InvalidParams { .. })
            ));
        }
        // Tiny images without refinement work (no interior pixel: no corner).
        let tiny = GfttParams { sub_pix: None, ..p };
        assert_eq!(gftt(&GrayU8::filled(1, 1, 3), None, &tiny).unwrap(), vec![]);
    }
}
