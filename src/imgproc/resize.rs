//! Bicubic resize with OpenCV 4.6's `cv::resize(…, INTER_CUBIC)` semantics, and padding.
//!
//! # Semantics (OpenCV 4.6 `modules/imgproc/src/resize.cpp`, `hal::resize` + `resizeGeneric_`)
//!
//! * Scale: `inv_scale = dst_len as f64 / src_len as f64`, `scale = 1.0 / inv_scale` (both in
//!   `f64`, exactly as `cv::resize` derives them from `dsize`; *not* `src_len / dst_len`).
//! * Pixel-centre alignment per destination index `d`:
//!   `f = ((d + 0.5)·scale − 0.5) as f32`, `s = ⌊f⌋`, `t = f − s` (the fraction in `f32`).
//! * Kernel: Keys' cubic with `A = −0.75`, evaluated in `f32` in OpenCV's `interpolateCubic`
//!   operation order (the fourth weight is `1 − w0 − w1 − w2`). Taps `s − 1 … s + 2`; indices
//!   outside the image are clamped (replicate border), both horizontally and vertically.
//! * `u8`: weights become `i16` by `round_half_even(w · 2048)` (`INTER_RESIZE_COEF_BITS = 11`,
//!   not renormalised). The horizontal pass sums `u8 · i16` in `i32` (exact). The vertical pass
//!   is OpenCV's SSE path `VResizeCubicVec_32s8u` for every full group of 8 output columns:
//!   `f32` arithmetic `S0·b0 + (S1·b1 + (S2·b2 + S3·b3))` with `b = β / 2²²`, rounded half to even
//!   (`cvtps2dq`) and saturated; the last `width mod 8` columns take the scalar fixed-point tail,
//!   `(Σ S·β + 2²¹) >> 22`, saturated. The two differ on ties and on `f32` rounding, so both are
//!   reproduced as they are.
//! * `f32`: `f32` weights, horizontal sum left to right; vertical
//!   `S0·b0 + (S1·b1 + (S2·b2 + S3·b3))` for every full group of 4 columns
//!   (`VResizeCubicVec_32f`) and `((S0·b0 + S1·b1) + S2·b2) + S3·b3` for the tail.
//! * The group widths (8 and 4) are those of a 128-bit SIMD baseline, which the x86-64 builds of
//!   OpenCV use for `resize.cpp`; a build with a 256-bit baseline would move the split.
//! * `dst` of the same size as `src` is a copy (as in `cv::resize`; the kernel gives the same).
//!
//! No fused multiply-add anywhere: OpenCV's x86-64 build (baseline SSE2) does not contract, and a
//! fused operation changes the rounding.
//!
//! Hot path as in OpenCV: per-column source indices (already clamped) and weights, and per-row
//! weights, are computed once; each source row is filtered horizontally once into an `i32`
//! (`f32`) row kept while the output needs it; the vertical pass is written to vectorise.
//!
//! # Measured parity
//! `tests/resize_warp_opencv.rs` compares against OpenCV 4.6.0 (Ubuntu build, baseline SSE2)
//! through the `opencv` crate on 600 random `u8` cases (1×1…400×400, factors 0.1…4, integer and
//! non-integer, ≈ 31 M pixels), the paper's 640×512 → 1024×819 on four kinds of content
//! (3.4 M pixels) and 150 `f32` cases (6.6 M pixels): bit-exact, 0 differing pixels.
//! The split between OpenCV's two `u8` vertical paths matters: doing every column in fixed point
//! (the "textbook" `(Σ + 2²¹) >> 22`) puts 2,900 of those 31 M pixels off by one (7 of the
//! paper case's 3.4 M): the two roundings disagree on values within `f32` rounding error of a
//! half, ties included (half up in fixed point, half to even in `cvtps2dq`).

use super::image::{Gray, GrayF32, GrayU8, ImageError};

/// Fixed-point scale of the `u8` resize weights (`INTER_RESIZE_COEF_SCALE = 1 << 11`).
const COEF_SCALE: f32 = 2048.0;
/// `1 / (2048 · 2048)`: turns a product of two fixed-point weights back into a plain value.
const COEF_SCALE2_INV: f32 = 1.0 / (2048.0 * 2048.0);
/// OpenCV's `u8` vertical pass runs its `f32` SIMD path on groups of this many columns.
const U8_VECTOR_GROUP: usize = 8;
/// OpenCV's `f32` vertical pass runs its SIMD path on groups of this many columns.
const F32_VECTOR_GROUP: usize = 4;

/// OpenCV's `interpolateCubic` (`A = −0.75`) at fraction `x ∈ [0, 1)`, in OpenCV's `f32`
/// operation order (shared with the warp's interpolation tables).
pub(crate) fn cubic_weights(x: f32) -> [f32; 4] {
    const A: f32 = -0.75;
    let x1 = x + 1.0;
    let w0 = ((A * x1 - 5.0 * A) * x1 + 8.0 * A) * x1 - 4.0 * A;
    let w1 = ((A + 2.0) * x - (A + 3.0)) * x * x + 1.0;
    let omx = 1.0 - x;
    let w2 = ((A + 2.0) * omx - (A + 3.0)) * omx * omx + 1.0;
    let w3 = 1.0 - w0 - w1 - w2;
    [w0, w1, w2, w3]
}

/// Round half to even, as `cvRound` (`cvtss2si`) does, for `|v| < 2²²`: adding `1.5·2²³` leaves
/// an ulp of 1, so the addition itself rounds, ties to even. Vectorises, unlike `rintf`.
#[inline(always)]
fn round_half_even_small(v: f32) -> i32 {
    const MAGIC: f32 = 12_582_912.0;
    (v + MAGIC).to_bits() as i32 - MAGIC.to_bits() as i32
}

/// `saturate_cast<short>(w · 2048)` (round half to even, then clamp).
fn fixed_weight(w: f32) -> i16 {
    (w * COEF_SCALE)
        .round_ties_even()
        .clamp(i16::MIN as f32, i16::MAX as f32) as i16
}

/// The four clamped source indices and `f32` weights of every destination index along one axis.
struct AxisTaps {
    index: Vec<[u32; 4]>,
    weight: Vec<[f32; 4]>,
}

impl AxisTaps {
    fn new(src_len: usize, dst_len: usize) -> Self {
        let inv_scale = dst_len as f64 / src_len as f64;
        let scale = 1.0 / inv_scale;
        let last = src_len as i64 - 1;
        let mut index = Vec::with_capacity(dst_len);
        let mut weight = Vec::with_capacity(dst_len);
        for d in 0..dst_len {
            let f = ((d as f64 + 0.5) * scale - 0.5) as f32;
            let s = f.floor();
            let s_int = s as i64;
            index.push(std::array::from_fn(|k| {
                (s_int - 1 + k as i64).clamp(0, last) as u32
            }));
            weight.push(cubic_weights(f - s));
        }
        Self { index, weight }
    }
}

fn check_resize_args<T: Copy + Default>(
    src: &Gray<T>,
    dst_width: usize,
    dst_height: usize,
    what: &str,
) -> Result<(), ImageError> {
    src.check_not_empty(what)?;
    if dst_width == 0 || dst_height == 0 {
        return Err(ImageError::Invalid {
            what: what.into(),
            reason: format!("target size {dst_width}×{dst_height} is empty"),
        });
    }
    let limit = i32::MAX as usize;
    if src.width() > limit || src.height() > limit || dst_width > limit || dst_height > limit {
        return Err(ImageError::Invalid {
            what: what.into(),
            reason: "a size exceeds i32::MAX".into(),
        });
    }
    Ok(())
}

/// Keeps the horizontally filtered source rows that the current output row needs (at most four
/// distinct rows), computing each source row once while the output walks down the image.
struct RowCache<A> {
    rows: [Vec<A>; 4],
    held: [usize; 4],
}

impl<A: Copy + Default> RowCache<A> {
    fn new(width: usize) -> Self {
        Self {
            rows: std::array::from_fn(|_| vec![A::default(); width]),
            held: [usize::MAX; 4],
        }
    }

    /// Slots holding `needed[k]`, filling missing rows with `fill(source_row, buffer)`.
    fn slots(&mut self, needed: [u32; 4], mut fill: impl FnMut(usize, &mut [A])) -> [usize; 4] {
        let mut slot_of = [usize::MAX; 4];
        for k in 0..4 {
            if let Some(slot) = self.held.iter().position(|&h| h == needed[k] as usize) {
                slot_of[k] = slot;
            }
        }
        for k in 0..4 {
            if slot_of[k] != usize::MAX {
                continue;
            }
            let free = (0..4)
                .find(|&slot| {
                    !slot_of.contains(&slot)
                        && !needed.iter().any(|&n| n as usize == self.held[slot])
                })
                .expect("four slots always cover four rows");
            fill(needed[k] as usize, &mut self.rows[free]);
            self.held[free] = needed[k] as usize;
            for j in k..4 {
                if needed[j] == needed[k] {
                    slot_of[j] = free;
                }
            }
        }
        slot_of
    }
}

/// `cv::resize(src, dst, Size(dst_width, dst_height), 0, 0, INTER_CUBIC)` for 8-bit images
/// (bit-exact with OpenCV 4.6; see the module documentation).
pub fn resize_cubic_u8(
    src: &GrayU8,
    dst_width: usize,
    dst_height: usize,
) -> Result<GrayU8, ImageError> {
    check_resize_args(src, dst_width, dst_height, "resize_cubic_u8")?;
    if src.size() == (dst_width, dst_height) {
        return Ok(src.clone());
    }
    let xs = AxisTaps::new(src.width(), dst_width);
    let ys = AxisTaps::new(src.height(), dst_height);
    let x_weights: Vec<[i16; 4]> = xs.weight.iter().map(|w| w.map(fixed_weight)).collect();

    let mut dst = GrayU8::new(dst_width, dst_height);
    let mut cache = RowCache::<i32>::new(dst_width);
    let vector_end = dst_width / U8_VECTOR_GROUP * U8_VECTOR_GROUP;
    for dy in 0..dst_height {
        let beta = ys.weight[dy].map(fixed_weight);
        let slots = cache.slots(ys.index[dy], |sy, out| {
            horizontal_u8(src.row(sy), &xs.index, &x_weights, out)
        });
        let [r0, r1, r2, r3] = slots.map(|s| cache.rows[s].as_slice());
        let out = dst.row_mut(dy);
        vertical_u8_vector(
            [
                &r0[..vector_end],
                &r1[..vector_end],
                &r2[..vector_end],
                &r3[..vector_end],
            ],
            beta,
            &mut out[..vector_end],
        );
        for x in vector_end..dst_width {
            let sum = r0[x] as i64 * beta[0] as i64
                + r1[x] as i64 * beta[1] as i64
                + r2[x] as i64 * beta[2] as i64
                + r3[x] as i64 * beta[3] as i64;
            out[x] = ((sum + (1 << 21)) >> 22).clamp(0, 255) as u8;
        }
    }
    Ok(dst)
}

fn horizontal_u8(row: &[u8], index: &[[u32; 4]], weight: &[[i16; 4]], out: &mut [i32]) {
    for ((o, idx), w) in out.iter_mut().zip(index).zip(weight) {
        *o = row[idx[0] as usize] as i32 * w[0] as i32
            + row[idx[1] as usize] as i32 * w[1] as i32
            + row[idx[2] as usize] as i32 * w[2] as i32
            + row[idx[3] as usize] as i32 * w[3] as i32;
    }
}

/// OpenCV's `VResizeCubicVec_32s8u`: `f32` multiply then add (never fused), innermost first.
fn vertical_u8_vector(rows: [&[i32]; 4], beta: [i16; 4], out: &mut [u8]) {
    let b = beta.map(|v| v as f32 * COEF_SCALE2_INV);
    let [r0, r1, r2, r3] = rows;
    for ((((o, &s0), &s1), &s2), &s3) in out.iter_mut().zip(r0).zip(r1).zip(r2).zip(r3) {
        let v = s0 as f32 * b[0] + (s1 as f32 * b[1] + (s2 as f32 * b[2] + s3 as f32 * b[3]));
        *o = round_half_even_small(v).clamp(0, 255) as u8;
    }
}

/// `cv::resize(src, dst, Size(dst_width, dst_height), 0, 0, INTER_CUBIC)` for `f32` images
/// (OpenCV 4.6's operation order; see the module documentation).
pub fn resize_cubic_f32(
    src: &GrayF32,
    dst_width: usize,
    dst_height: usize,
) -> Result<GrayF32, ImageError> {
    check_resize_args(src, dst_width, dst_height, "resize_cubic_f32")?;
    if src.size() == (dst_width, dst_height) {
        return Ok(src.clone());
    }
    let xs = AxisTaps::new(src.width(), dst_width);
    let ys = AxisTaps::new(src.height(), dst_height);

    let mut dst = GrayF32::new(dst_width, dst_height);
    let mut cache = RowCache::<f32>::new(dst_width);
    let vector_end = dst_width / F32_VECTOR_GROUP * F32_VECTOR_GROUP;
    for dy in 0..dst_height {
        let b = ys.weight[dy];
        let slots = cache.slots(ys.index[dy], |sy, out| {
            horizontal_f32(src.row(sy), &xs.index, &xs.weight, out)
        });
        let [r0, r1, r2, r3] = slots.map(|s| cache.rows[s].as_slice());
        let out = dst.row_mut(dy);
        for x in 0..vector_end {
            out[x] = r0[x] * b[0] + (r1[x] * b[1] + (r2[x] * b[2] + r3[x] * b[3]));
        }
        for x in vector_end..dst_width {
            out[x] = r0[x] * b[0] + r1[x] * b[1] + r2[x] * b[2] + r3[x] * b[3];
        }
    }
    Ok(dst)
}

fn horizontal_f32(row: &[f32], index: &[[u32; 4]], weight: &[[f32; 4]], out: &mut [f32]) {
    for ((o, idx), w) in out.iter_mut().zip(index).zip(weight) {
        *o = row[idx[0] as usize] * w[0]
            + row[idx[1] as usize] * w[1]
            + row[idx[2] as usize] * w[2]
            + row[idx[3] as usize] * w[3];
    }
}

/// `src` placed with its top-left sample at (`left`, `top`) in a `width × height` canvas filled
/// with `value` (OpenCV's `copyMakeBorder(…, BORDER_CONSTANT)` with the canvas size given instead
/// of the right and bottom margins). Errors if `src` does not fit.
pub fn pad<T: Copy + Default>(
    src: &Gray<T>,
    width: usize,
    height: usize,
    left: usize,
    top: usize,
    value: T,
) -> Result<Gray<T>, ImageError> {
    let right = left.checked_add(src.width());
    let bottom = top.checked_add(src.height());
    match (right, bottom) {
        (Some(r), Some(b)) if r <= width && b <= height => {}
        _ => {
            return Err(ImageError::Invalid {
                what: "pad".into(),
                reason: format!(
                    "a {}×{} image at ({left}, {top}) does not fit in {width}×{height}",
                    src.width(),
                    src.height()
                ),
            });
        }
    }
    let mut dst = Gray::filled(width, height, value);
    for y in 0..src.height() {
        dst.row_mut(top + y)[left..left + src.width()].copy_from_slice(src.row(y));
    }
    Ok(dst)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cubic_weights_at_zero_are_a_unit_impulse() {
        assert_eq!(cubic_weights(0.0), [0.0, 1.0, 0.0, 0.0]);
        let w = cubic_weights(0.5);
        assert_eq!(w, [-0.09375, 0.59375, 0.59375, -0.09375]);
    }

    #[test]
    fn round_half_even_small_matches_rint() {
        for v in [
            -2.5f32, -1.5, -0.5, 0.5, 1.5, 2.5, 254.5, 255.49, -0.49, 3.7, -3.7,
        ] {
            assert_eq!(round_half_even_small(v), v.round_ties_even() as i32, "{v}");
        }
    }

    #[test]
    fn integer_upscale_of_a_constant_is_constant() {
        for value in [0u8, 1, 77, 254, 255] {
            let src = GrayU8::filled(7, 5, value);
            for (w, h) in [(14, 10), (21, 15), (28, 20)] {
                let dst = resize_cubic_u8(&src, w, h).unwrap();
                assert!(dst.data().iter().all(|&v| v == value), "{value} at {w}×{h}");
            }
            let srcf = src.map(|v| v as f32);
            let dstf = resize_cubic_f32(&srcf, 14, 10).unwrap();
            assert!(
                dstf.data()
                    .iter()
                    .all(|&v| (v - value as f32).abs() <= 1e-4 * value as f32),
                "{value}"
            );
        }
    }

    #[test]
    fn integer_downscale_of_a_constant_is_constant() {
        let src = GrayU8::filled(40, 24, 200);
        let dst = resize_cubic_u8(&src, 10, 8).unwrap();
        assert!(dst.data().iter().all(|&v| v == 200));
    }

    #[test]
    fn same_size_is_a_copy_and_bad_sizes_are_errors() {
        let src = GrayU8::from_fn(9, 4, |x, y| (x * 31 + y * 7) as u8);
        assert_eq!(resize_cubic_u8(&src, 9, 4).unwrap(), src);
        assert!(resize_cubic_u8(&src, 0, 4).is_err());
        assert!(resize_cubic_u8(&src, 4, 0).is_err());
        assert!(resize_cubic_u8(&GrayU8::new(0, 3), 4, 4).is_err());
        assert!(resize_cubic_f32(&GrayF32::new(3, 0), 4, 4).is_err());
    }

    #[test]
    fn pad_places_the_image_and_rejects_what_does_not_fit() {
        let src = GrayU8::from_fn(3, 2, |x, y| (1 + x + 10 * y) as u8);
        let dst = pad(&src, 6, 5, 2, 1, 99).unwrap();
        assert_eq!(dst.size(), (6, 5));
        assert_eq!(dst.row(0), &[99; 6]);
        assert_eq!(dst.row(1), &[99, 99, 1, 2, 3, 99]);
        assert_eq!(dst.row(2), &[99, 99, 11, 12, 13, 99]);
        assert_eq!(dst.row(4), &[99; 6]);
        assert_eq!(pad(&src, 3, 2, 0, 0, 0).unwrap(), src);
        assert!(pad(&src, 5, 5, 3, 0, 0).is_err());
        assert!(pad(&src, 6, 2, 0, 1, 0).is_err());
        assert!(pad(&src, 6, 5, usize::MAX, 0, 0).is_err());
    }
}
