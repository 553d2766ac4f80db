//! Perspective warp with OpenCV 4.6's `cv::warpPerspective(…, BORDER_CONSTANT, value)` semantics.
//!
//! # Semantics (OpenCV 4.6 `modules/imgproc/src/imgwarp.cpp` and `core/src/lapack.cpp`)
//!
//! * The caller gives `dst_from_src` (OpenCV's `M` without `WARP_INVERSE_MAP`). It is inverted
//!   as `cv::invert(M, DECOMP_LU)` does for 3×3 `f64`: the determinant
//!   `m00(m11m22 − m12m21) − m01(m10m22 − m12m20) + m02(m10m21 − m11m20)`, `d = 1/det`, and each
//!   entry `(cofactor) · d`. An exactly zero determinant (or a non-finite inverse) is an error
//!   here, where OpenCV would warp with an all-zero matrix.
//! * The inverse map is evaluated as `WarpPerspectiveInvoker` does, which depends on its
//!   blocking: the destination is cut into blocks `bw0` wide (`bh0 = min(16, H)`,
//!   `bw0 = min(1024 / bh0, W)`); for a block starting at column `x0` on row `y`,
//!   `X0 = M0·x0 + M1·y + M2` (likewise `Y0`, `W0`) and for the pixel `x0 + i`,
//!   `W = W0 + M6·i`, `X = (X0 + M0·i)·(32/W)` (`0` if `W = 0`), clamped to the `i32` range and
//!   rounded half to even. Accumulating `X0 += M0` instead would change the last bit.
//! * `Linear`/`Cubic`: `X`, `Y` carry `INTER_BITS = 5` fractional bits: the integer source
//!   position is `X >> 5` (saturated to `i16`), the fraction indexes a 32×32 table
//!   (`INTER_TAB_SIZE = 32`) built by `initInterTab2D`: the outer product of the 1-D weights at
//!   `k/32` (linear `1 − t, t`; cubic `A = −0.75`), in `f32`; for `u8`, scaled by
//!   `INTER_REMAP_COEF_SCALE = 32768`, rounded half to even, saturated to `i16`, and the rounding
//!   error of each entry's sum moved onto one weight exactly as OpenCV does — including its quirks:
//!   the bilinear weight of an integer position is 32767 with the leftover 1 on the bottom-right
//!   tap, and the bicubic correction looks only at the bottom-right 2×2 taps.
//!   `u8` sums are exact `i32`, then `(sum + 2¹⁴) >> 15`, saturated. `f32` sums follow OpenCV's
//!   order (`remapBilinear`: `v0w0 + v1w1 + v2w2 + v3w3`; `remapBicubic`: row sums added in turn,
//!   and at the border `c + Σ (v − c)·w` over the taps inside the image).
//! * `Nearest`: `X = round_half_even((X0 + M0·i)·(1/W))`, no fraction.
//! * `BORDER_CONSTANT`: a destination pixel whose taps all fall outside the source is the border
//!   value; one with some taps outside uses the border value for those taps (`remapBilinear`,
//!   `remapBicubic`, `remapNearest`).
//!
//! No fused multiply-add anywhere: OpenCV's x86-64 build (baseline SSE2; its SSE4.1 line kernel
//! computes the map with the same unfused operations as the scalar code) rounds every product
//! and sum, and a fused operation changes the last bit.
//!
//! The map is computed one destination row at a time (block bases per row, `M0·i`, `M3·i`,
//! `M6·i` precomputed once), written so that the division and rounding vectorise; the sampling
//! is scalar and single-threaded.
//!
//! # Measured parity
//! `tests/resize_warp_opencv.rs` compares against OpenCV 4.6.0 (Ubuntu build, baseline SSE2,
//! dispatch up to AVX-512) on 600 random `u8` cases, about 200 per interpolation, 1×1…300×300,
//! homographies near the identity, scale + shift (TIR→VIS-like), mild perspective, integer and
//! half-pixel shifts (every coordinate on a table tie) and horizons crossing the image (map
//! coordinates at OpenCV's `i32` clamp), plus 150 `f32` cases and the bench's 1024² case:
//! bit-exact, 0 differing pixels out of ≈ 10 M (`u8`) and ≈ 1 M (`f32`).

use std::sync::LazyLock;

use nalgebra::Matrix3;

use super::image::{Gray, GrayF32, GrayU8, ImageError};
use super::resize::cubic_weights;

/// How a warp samples between source pixels (OpenCV's `INTER_NEAREST`, `INTER_LINEAR`,
/// `INTER_CUBIC`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Interpolation {
    Nearest,
    Linear,
    Cubic,
}

/// Fractional bits of the map (`INTER_BITS`).
const INTER_BITS: u32 = 5;
/// Fractions per pixel (`INTER_TAB_SIZE`).
const TAB_SIZE: usize = 1 << INTER_BITS;
/// Fixed-point scale of the `u8` interpolation weights (`INTER_REMAP_COEF_SCALE`).
const REMAP_COEF_SCALE: i32 = 1 << 15;
/// OpenCV's `WarpPerspectiveInvoker` block area (`BLOCK_SZ²`).
const BLOCK_AREA: usize = 32 * 32;
/// OpenCV's remap keeps coordinates in `i16`, so it requires sides below `SHRT_MAX`.
const MAX_SIDE: usize = i16::MAX as usize - 1;

/// The per-fraction weights of `initInterTab2D`, `K` = 4 (bilinear) or 16 (bicubic) taps.
struct Tables<const K: usize> {
    fixed: Box<[[i16; K]; TAB_ENTRIES]>,
    float: Box<[[f32; K]; TAB_ENTRIES]>,
}

/// Entries of a 2-D interpolation table (`INTER_TAB_SIZE²`).
const TAB_ENTRIES: usize = TAB_SIZE * TAB_SIZE;

fn build_tables<const K: usize>(ksize: usize, weights_1d: impl Fn(f32) -> [f32; 4]) -> Tables<K> {
    let one_d: Vec<[f32; 4]> = (0..TAB_SIZE)
        .map(|i| weights_1d(i as f32 * (1.0 / TAB_SIZE as f32)))
        .collect();
    // OpenCV writes the whole table as one flat array, and its sum correction for the bilinear
    // table reads (and may write) past the current entry; model that with one flat buffer.
    let mut fixed = vec![0i16; TAB_ENTRIES * K + 2 * K];
    let mut float = Vec::with_capacity(TAB_ENTRIES);
    for i in 0..TAB_SIZE {
        for j in 0..TAB_SIZE {
            let base = (i * TAB_SIZE + j) * K;
            let mut entry = [0f32; K];
            let mut isum = 0i32;
            for k1 in 0..ksize {
                let vy = one_d[i][k1];
                for k2 in 0..ksize {
                    let v = vy * one_d[j][k2];
                    entry[k1 * ksize + k2] = v;
                    let iv = (v * REMAP_COEF_SCALE as f32)
                        .round_ties_even()
                        .clamp(i16::MIN as f32, i16::MAX as f32)
                        as i16;
                    fixed[base + k1 * ksize + k2] = iv;
                    isum += iv as i32;
                }
            }
            if isum != REMAP_COEF_SCALE {
                let diff = isum - REMAP_COEF_SCALE;
                let k0 = ksize / 2;
                let (mut big, mut small) = ((k0, k0), (k0, k0));
                let at = |fixed: &[i16], (a, b): (usize, usize)| fixed[base + a * ksize + b];
                for k1 in k0..k0 + 2 {
                    for k2 in k0..k0 + 2 {
                        let v = at(&fixed, (k1, k2));
                        if v < at(&fixed, small) {
                            small = (k1, k2);
                        } else if v > at(&fixed, big) {
                            big = (k1, k2);
                        }
                    }
                }
                let (a, b) = if diff < 0 { big } else { small };
                let idx = base + a * ksize + b;
                fixed[idx] = (fixed[idx] as i32 - diff) as i16;
            }
            float.push(entry);
        }
    }
    let fixed: Vec<[i16; K]> = fixed
        .chunks_exact(K)
        .take(TAB_ENTRIES)
        .map(|c| c.try_into().expect("K taps"))
        .collect();
    let sized = "one entry per fraction pair";
    Tables {
        fixed: fixed.into_boxed_slice().try_into().expect(sized),
        float: float.into_boxed_slice().try_into().expect(sized),
    }
}

static BILINEAR: LazyLock<Tables<4>> =
    LazyLock::new(|| build_tables::<4>(2, |t| [1.0 - t, t, 0.0, 0.0]));
static BICUBIC: LazyLock<Tables<16>> = LazyLock::new(|| build_tables::<16>(4, cubic_weights));

/// `cv::invert(M, DECOMP_LU)` for a 3×3 `f64` matrix (cofactors times `1/det`), row-major.
fn invert_like_opencv(m: &Matrix3<f64>) -> Option<[f64; 9]> {
    let s = |r: usize, c: usize| m[(r, c)];
    let det = s(0, 0) * (s(1, 1) * s(2, 2) - s(1, 2) * s(2, 1))
        - s(0, 1) * (s(1, 0) * s(2, 2) - s(1, 2) * s(2, 0))
        + s(0, 2) * (s(1, 0) * s(2, 1) - s(1, 1) * s(2, 0));
    if det == 0.0 || !det.is_finite() {
        return None;
    }
    let d = 1.0 / det;
    let t = [
        (s(1, 1) * s(2, 2) - s(1, 2) * s(2, 1)) * d,
        (s(0, 2) * s(2, 1) - s(0, 1) * s(2, 2)) * d,
        (s(0, 1) * s(1, 2) - s(0, 2) * s(1, 1)) * d,
        (s(1, 2) * s(2, 0) - s(1, 0) * s(2, 2)) * d,
        (s(0, 0) * s(2, 2) - s(0, 2) * s(2, 0)) * d,
        (s(0, 2) * s(1, 0) - s(0, 0) * s(1, 2)) * d,
        (s(1, 0) * s(2, 1) - s(1, 1) * s(2, 0)) * d,
        (s(0, 1) * s(2, 0) - s(0, 0) * s(2, 1)) * d,
        (s(0, 0) * s(1, 1) - s(0, 1) * s(1, 0)) * d,
    ];
    t.iter().all(|v| v.is_finite()).then_some(t)
}

/// `saturate_cast<int>` of an `f64` already clamped to the `i32` range: round half to even.
/// Adding `1.5·2⁵²` leaves an ulp of 1, so the addition rounds (ties to even) and the low 32 bits
/// of the result are the integer in two's complement. Vectorises, unlike `rint`.
#[inline(always)]
fn round_half_even_i32(v: f64) -> i32 {
    const MAGIC: f64 = 6_755_399_441_055_744.0;
    (v + MAGIC).to_bits() as u32 as i32
}

/// OpenCV's `std::max(INT_MIN, std::min(INT_MAX, v))` (a NaN becomes `INT_MAX`, as there).
#[inline(always)]
fn clamp_to_i32_range(v: f64) -> f64 {
    let v = if v < i32::MAX as f64 {
        v
    } else {
        i32::MAX as f64
    };
    if (i32::MIN as f64) < v {
        v
    } else {
        i32::MIN as f64
    }
}

/// The source-from-destination map of one destination row, as OpenCV computes it.
struct RowMap {
    /// `round(X)`, `round(Y)`: in 1/32 pixel (`Linear`, `Cubic`) or in pixels (`Nearest`).
    fx: Vec<i32>,
    fy: Vec<i32>,
    /// `M0·i`, `M3·i`, `M6·i` for the column offset `i` inside a block.
    m0i: Vec<f64>,
    m3i: Vec<f64>,
    m6i: Vec<f64>,
    block_width: usize,
}

impl RowMap {
    fn new(m: &[f64; 9], width: usize, height: usize) -> Self {
        let bh0 = (BLOCK_AREA / 2 / 32).min(height);
        let block_width = (BLOCK_AREA / bh0).min(width);
        let offsets = |c: f64| (0..block_width).map(|i| c * i as f64).collect::<Vec<_>>();
        Self {
            fx: vec![0; width],
            fy: vec![0; width],
            m0i: offsets(m[0]),
            m3i: offsets(m[3]),
            m6i: offsets(m[6]),
            block_width,
        }
    }

    /// Fills `fx`, `fy` for destination row `y`; `numerator` is 32 (`INTER_TAB_SIZE`) for the
    /// interpolating modes and 1 for `Nearest`.
    fn compute(&mut self, m: &[f64; 9], y: usize, numerator: f64) {
        let width = self.fx.len();
        let yf = y as f64;
        for x0 in (0..width).step_by(self.block_width) {
            let bw = self.block_width.min(width - x0);
            let xf = x0 as f64;
            let bx = m[0] * xf + m[1] * yf + m[2];
            let by = m[3] * xf + m[4] * yf + m[5];
            let bz = m[6] * xf + m[7] * yf + m[8];
            let fx = &mut self.fx[x0..x0 + bw];
            let fy = &mut self.fy[x0..x0 + bw];
            let (m0i, m3i, m6i) = (&self.m0i[..bw], &self.m3i[..bw], &self.m6i[..bw]);
            for i in 0..bw {
                let w = bz + m6i[i];
                let w = if w != 0.0 { numerator / w } else { 0.0 };
                fx[i] = round_half_even_i32(clamp_to_i32_range((bx + m0i[i]) * w));
                fy[i] = round_half_even_i32(clamp_to_i32_range((by + m3i[i]) * w));
            }
        }
    }
}

/// The integer source position of a 1/32-pixel map coordinate. OpenCV saturates it to `i16`
/// (`saturate_cast<short>(X >> 5)`); with both image sides below `i16::MAX` a saturated and an
/// unsaturated position fall on the same side of the image, so the comparisons that follow give
/// the same pixel either way and the saturation is left out of the hot loop.
#[inline(always)]
fn integer_part(v: i32) -> i32 {
    v >> INTER_BITS
}

/// The table index of a 1/32-pixel map position: `(Y & 31)·32 + (X & 31)`.
#[inline(always)]
fn table_index(fx: i32, fy: i32) -> usize {
    (((fy & (TAB_SIZE as i32 - 1)) << INTER_BITS) + (fx & (TAB_SIZE as i32 - 1))) as usize
}

/// A sample type the warp supports, with OpenCV's arithmetic for it.
trait WarpSample: Copy + Default + PartialEq + 'static {
    /// Interpolation weight: `i16` fixed point (2¹⁵ = 1) for `u8`, `f32` for `f32`.
    type Weight: Copy;
    fn bilinear_table() -> &'static [[Self::Weight; 4]; TAB_ENTRIES];
    fn bicubic_table() -> &'static [[Self::Weight; 16]; TAB_ENTRIES];
    fn bilinear(v: [Self; 4], w: &[Self::Weight; 4]) -> Self;
    fn bicubic_inside(rows: [&[Self]; 4], w: &[Self::Weight; 16]) -> Self;
    /// `remapBicubic`'s border formula; `taps[r][c]` is `None` outside the source.
    fn bicubic_border(taps: [[Option<Self>; 4]; 4], border: Self, w: &[Self::Weight; 16]) -> Self;
}

impl WarpSample for u8 {
    type Weight = i16;

    fn bilinear_table() -> &'static [[i16; 4]; TAB_ENTRIES] {
        &BILINEAR.fixed
    }

    fn bicubic_table() -> &'static [[i16; 16]; TAB_ENTRIES] {
        &BICUBIC.fixed
    }

    #[inline(always)]
    fn bilinear(v: [u8; 4], w: &[i16; 4]) -> u8 {
        let sum = v[0] as i32 * w[0] as i32
            + v[1] as i32 * w[1] as i32
            + v[2] as i32 * w[2] as i32
            + v[3] as i32 * w[3] as i32;
        fixed_to_u8(sum)
    }

    #[inline(always)]
    fn bicubic_inside(rows: [&[u8]; 4], w: &[i16; 16]) -> u8 {
        let mut sum = 0i32;
        for (r, row) in rows.iter().enumerate() {
            for c in 0..4 {
                sum += row[c] as i32 * w[r * 4 + c] as i32;
            }
        }
        fixed_to_u8(sum)
    }

    fn bicubic_border(taps: [[Option<u8>; 4]; 4], border: u8, w: &[i16; 16]) -> u8 {
        let cv = border as i32;
        let mut sum = cv * REMAP_COEF_SCALE;
        for (r, row) in taps.iter().enumerate() {
            for (c, tap) in row.iter().enumerate() {
                if let Some(v) = tap {
                    sum += (*v as i32 - cv) * w[r * 4 + c] as i32;
                }
            }
        }
        fixed_to_u8(sum)
    }
}

/// `FixedPtCast<int, uchar, 15>`: `(sum + 2¹⁴) >> 15`, saturated.
#[inline(always)]
fn fixed_to_u8(sum: i32) -> u8 {
    ((sum + (1 << 14)) >> 15).clamp(0, 255) as u8
}

impl WarpSample for f32 {
    type Weight = f32;

    fn bilinear_table() -> &'static [[f32; 4]; TAB_ENTRIES] {
        &BILINEAR.float
    }

    fn bicubic_table() -> &'static [[f32; 16]; TAB_ENTRIES] {
        &BICUBIC.float
    }

    #[inline(always)]
    fn bilinear(v: [f32; 4], w: &[f32; 4]) -> f32 {
        v[0] * w[0] + v[1] * w[1] + v[2] * w[2] + v[3] * w[3]
    }

    #[inline(always)]
    fn bicubic_inside(rows: [&[f32]; 4], w: &[f32; 16]) -> f32 {
        let row_sum = |r: usize| {
            rows[r][0] * w[r * 4]
                + rows[r][1] * w[r * 4 + 1]
                + rows[r][2] * w[r * 4 + 2]
                + rows[r][3] * w[r * 4 + 3]
        };
        let mut sum = row_sum(0);
        sum += row_sum(1);
        sum += row_sum(2);
        sum += row_sum(3);
        sum
    }

    fn bicubic_border(taps: [[Option<f32>; 4]; 4], border: f32, w: &[f32; 16]) -> f32 {
        let mut sum = border;
        for (r, row) in taps.iter().enumerate() {
            for (c, tap) in row.iter().enumerate() {
                if let Some(v) = tap {
                    sum += (*v - border) * w[r * 4 + c];
                }
            }
        }
        sum
    }
}

fn warp_impl<T: WarpSample>(
    src: &Gray<T>,
    dst_from_src: &Matrix3<f64>,
    dst_width: usize,
    dst_height: usize,
    interpolation: Interpolation,
    border: T,
    what: &str,
) -> Result<Gray<T>, ImageError> {
    src.check_not_empty(what)?;
    let invalid = |reason: String| ImageError::Invalid {
        what: what.into(),
        reason,
    };
    if dst_width == 0 || dst_height == 0 {
        return Err(invalid(format!(
            "target size {dst_width}×{dst_height} is empty"
        )));
    }
    if src.width() > MAX_SIDE
        || src.height() > MAX_SIDE
        || dst_width > MAX_SIDE
        || dst_height > MAX_SIDE
    {
        return Err(invalid(format!(
            "sides must be below {} (OpenCV's i16 map)",
            MAX_SIDE + 1
        )));
    }
    if dst_from_src.iter().any(|v| !v.is_finite()) {
        return Err(invalid("the homography has a non-finite entry".into()));
    }
    let m = invert_like_opencv(dst_from_src)
        .ok_or_else(|| invalid(format!("the homography is singular: {dst_from_src}")))?;

    let mut dst = Gray::new(dst_width, dst_height);
    let mut map = RowMap::new(&m, dst_width, dst_height);
    let numerator = if interpolation == Interpolation::Nearest {
        1.0
    } else {
        TAB_SIZE as f64
    };
    for y in 0..dst_height {
        map.compute(&m, y, numerator);
        let out = dst.row_mut(y);
        match interpolation {
            Interpolation::Nearest => sample_nearest(src, &map.fx, &map.fy, border, out),
            Interpolation::Linear => sample_linear(src, &map.fx, &map.fy, border, out),
            Interpolation::Cubic => sample_cubic(src, &map.fx, &map.fy, border, out),
        }
    }
    Ok(dst)
}

fn sample_nearest<T: WarpSample>(src: &Gray<T>, fx: &[i32], fy: &[i32], border: T, out: &mut [T]) {
    let (w, h) = (src.width(), src.height());
    let data = src.data();
    for ((o, &x), &y) in out.iter_mut().zip(fx).zip(fy) {
        // OpenCV saturates to `i16` first; see `integer_part` for why that can be left out.
        let (sx, sy) = (x, y);
        *o = if (sx as u32) < w as u32 && (sy as u32) < h as u32 {
            data[sy as usize * w + sx as usize]
        } else {
            border
        };
    }
}

fn sample_linear<T: WarpSample>(src: &Gray<T>, fx: &[i32], fy: &[i32], border: T, out: &mut [T]) {
    let (w, h) = (src.width(), src.height());
    let (w1, h1) = (w.saturating_sub(1) as u32, h.saturating_sub(1) as u32);
    let data = src.data();
    let table = T::bilinear_table();
    for ((o, &x), &y) in out.iter_mut().zip(fx).zip(fy) {
        let (sx, sy) = (integer_part(x), integer_part(y));
        let weights = &table[table_index(x, y)];
        if (sx as u32) < w1 && (sy as u32) < h1 {
            let i = sy as usize * w + sx as usize;
            let quad = &data[i..i + w + 2];
            *o = T::bilinear([quad[0], quad[1], quad[w], quad[w + 1]], weights);
        } else if sx >= w as i32 || sx + 1 < 0 || sy >= h as i32 || sy + 1 < 0 {
            *o = border;
        } else {
            let tap = |x: i32, y: i32| {
                if (0..w as i32).contains(&x) && (0..h as i32).contains(&y) {
                    data[y as usize * w + x as usize]
                } else {
                    border
                }
            };
            *o = T::bilinear(
                [
                    tap(sx, sy),
                    tap(sx + 1, sy),
                    tap(sx, sy + 1),
                    tap(sx + 1, sy + 1),
                ],
                weights,
            );
        }
    }
}

fn sample_cubic<T: WarpSample>(src: &Gray<T>, fx: &[i32], fy: &[i32], border: T, out: &mut [T]) {
    let (w, h) = (src.width(), src.height());
    let (w3, h3) = (w.saturating_sub(3) as u32, h.saturating_sub(3) as u32);
    let data = src.data();
    let table = T::bicubic_table();
    for ((o, &x), &y) in out.iter_mut().zip(fx).zip(fy) {
        let (sx, sy) = (integer_part(x) - 1, integer_part(y) - 1);
        let weights = &table[table_index(x, y)];
        if (sx as u32) < w3 && (sy as u32) < h3 {
            let i = sy as usize * w + sx as usize;
            let block = &data[i..i + 3 * w + 4];
            let row = |r: usize| &block[r * w..r * w + 4];
            *o = T::bicubic_inside([row(0), row(1), row(2), row(3)], weights);
        } else if sx >= w as i32 || sx + 4 <= 0 || sy >= h as i32 || sy + 4 <= 0 {
            *o = border;
        } else {
            let taps = std::array::from_fn(|r| {
                std::array::from_fn(|c| {
                    let (x, y) = (sx + c as i32, sy + r as i32);
                    ((0..w as i32).contains(&x) && (0..h as i32).contains(&y))
                        .then(|| data[y as usize * w + x as usize])
                })
            });
            *o = T::bicubic_border(taps, border, weights);
        }
    }
}

/// `cv::warpPerspective(src, dst, dst_from_src, Size(dst_width, dst_height), interpolation,
/// BORDER_CONSTANT, border_value)` for 8-bit images (bit-exact with OpenCV 4.6; see the module
/// documentation). `dst_from_src` maps source pixel coordinates to destination ones (OpenCV's
/// `M` without `WARP_INVERSE_MAP`).
pub fn warp_perspective_u8(
    src: &GrayU8,
    dst_from_src: &Matrix3<f64>,
    dst_width: usize,
    dst_height: usize,
    interpolation: Interpolation,
    border_value: u8,
) -> Result<GrayU8, ImageError> {
    warp_impl(
        src,
        dst_from_src,
        dst_width,
        dst_height,
        interpolation,
        border_value,
        "warp_perspective_u8",
    )
}

/// As [`warp_perspective_u8`] for `f32` images, in OpenCV 4.6's `f32` operation order.
pub fn warp_perspective_f32(
    src: &GrayF32,
    dst_from_src: &Matrix3<f64>,
    dst_width: usize,
    dst_height: usize,
    interpolation: Interpolation,
    border_value: f32,
) -> Result<GrayF32, ImageError> {
    warp_impl(
        src,
        dst_from_src,
        dst_width,
        dst_height,
        interpolation,
        border_value,
        "warp_perspective_f32",
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ramp(w: usize, h: usize) -> GrayU8 {
        Gray::from_fn(w, h, |x, y| ((x * 37 + y * 91) % 256) as u8)
    }

    #[test]
    fn identity_warp_is_a_copy() {
        let src = ramp(37, 21);
        for interpolation in [
            Interpolation::Nearest,
            Interpolation::Linear,
            Interpolation::Cubic,
        ] {
            let dst =
                warp_perspective_u8(&src, &Matrix3::identity(), 37, 21, interpolation, 7).unwrap();
            assert_eq!(dst, src, "{interpolation:?}");
            let srcf = src.map(|v| v as f32);
            let dstf =
                warp_perspective_f32(&srcf, &Matrix3::identity(), 37, 21, interpolation, 7.0)
                    .unwrap();
            assert_eq!(dstf, srcf, "{interpolation:?}");
        }
    }

    #[test]
    fn integer_shift_moves_pixels_and_fills_the_border() {
        let src = ramp(10, 8);
        let shift = Matrix3::new(1.0, 0.0, 3.0, 0.0, 1.0, -2.0, 0.0, 0.0, 1.0);
        let dst = warp_perspective_u8(&src, &shift, 10, 8, Interpolation::Linear, 200).unwrap();
        for y in 0..8 {
            for x in 0..10 {
                let expected = if x >= 3 && y + 2 < 8 {
                    src.get(x - 3, y + 2)
                } else {
                    200
                };
                assert_eq!(dst.get(x, y), expected, "({x}, {y})");
            }
        }
    }

    #[test]
    fn tables_sum_to_one() {
        for (k, w) in BILINEAR.fixed.iter().enumerate() {
            let sum: i32 = w.iter().map(|&v| v as i32).sum();
            assert_eq!(sum, REMAP_COEF_SCALE, "bilinear {k}");
        }
        assert_eq!(BILINEAR.fixed[0], [32767, 0, 0, 1]);
        for w in BICUBIC.fixed.iter() {
            assert_eq!(w.iter().map(|&v| v as i32).sum::<i32>(), REMAP_COEF_SCALE);
        }
    }

    #[test]
    fn bad_arguments_are_errors() {
        let src = ramp(4, 4);
        let id = Matrix3::identity();
        assert!(
            warp_perspective_u8(&src, &Matrix3::zeros(), 4, 4, Interpolation::Linear, 0).is_err()
        );
        let rank2 = Matrix3::new(1.0, 2.0, 0.0, 2.0, 4.0, 0.0, 0.0, 0.0, 1.0);
        assert!(warp_perspective_u8(&src, &rank2, 4, 4, Interpolation::Linear, 0).is_err());
        assert!(warp_perspective_u8(&src, &id, 0, 4, Interpolation::Linear, 0).is_err());
        assert!(
            warp_perspective_u8(&GrayU8::new(0, 0), &id, 4, 4, Interpolation::Linear, 0).is_err()
        );
        let mut nan = id;
        nan[(0, 2)] = f64::NAN;
        assert!(
            warp_perspective_f32(
                &src.map(|v| v as f32),
                &nan,
                4,
                4,
                Interpolation::Cubic,
                0.0
            )
            .is_err()
        );
    }

    #[test]
    fn interpolation_names_are_kebab_case() {
        let names: Vec<String> = [
            Interpolation::Nearest,
            Interpolation::Linear,
            Interpolation::Cubic,
        ]
        .iter()
        .map(|i| serde_json::to_string(i).unwrap())
        .collect();
        assert_eq!(names, ["\"nearest\"", "\"linear\"", "\"cubic\""]);
    }

    #[test]
    fn rounding_helpers_match_std() {
        for v in [
            -2.5,
            -1.5,
            -0.5,
            0.5,
            1.5,
            2.5,
            1e9 + 0.5,
            -2147483648.0,
            2147483647.0,
            3.3,
            -3.7,
        ] {
            assert_eq!(round_half_even_i32(v), v.round_ties_even() as i32, "{v}");
        }
        assert_eq!(clamp_to_i32_range(f64::NAN), i32::MAX as f64);
        assert_eq!(clamp_to_i32_range(-1e300), i32::MIN as f64);
    }
}
