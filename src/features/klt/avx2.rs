//! The tracker's template and mismatch loops in AVX2, for CPUs that have it (checked at run time
//! by the caller, [`super::LevelStep::run`]). The integer parts — the bilinear taps, exact integer
//! sums — run sixteen pixels (or eight derivative pairs) per instruction instead of eight; the
//! f32 sums keep [`super::sse2`]'s (and OpenCV's) four-lane order exactly: the mismatch's two
//! four-lane accumulators of pixel pairs k | k + 4 live in the two halves of one 256-bit
//! register, each half adding its products in the same sequence, and the template's products of
//! pixels 0–3 and 4–7 are added to its 128-bit accumulators one half after the other. So the
//! bits are those of the SSE2 and scalar loops (`sse2_patch_loops_match_the_scalar_ones` checks
//! all three).

use std::arch::x86_64::*;

use super::super::pyramid::Level;
use super::sse2::{
    PREFETCH_ROWS, mismatch_result, mismatch_tail, prefetch, taps_u8, template_result,
    template_tail, weight_pairs,
};
use super::{DerivRows, Scratch, W_BITS, padded_index};

/// The 14-bit weight pairs of [`weight_pairs`] in both halves of a 256-bit register.
#[inline]
#[target_feature(enable = "avx2")]
fn weight_pairs_256(w: [i32; 4]) -> (__m256i, __m256i) {
    let (a, b) = weight_pairs(w);
    (
        _mm256_broadcastsi128_si256(a),
        _mm256_broadcastsi128_si256(b),
    )
}

/// Bilinear taps of sixteen 8-bit pixels, shift `W_BITS − 5`: sixteen i16 in pixel order.
///
/// SAFETY (caller): `r0` and `r1` each point at 17 readable bytes.
#[inline]
#[target_feature(enable = "avx2")]
unsafe fn taps_u8_16(
    r0: *const u8,
    r1: *const u8,
    qw: (__m256i, __m256i),
    delta: __m256i,
) -> __m256i {
    // SAFETY: 16-byte loads at r0, r0 + 1, r1, r1 + 1, within the caller's 17 bytes.
    let (v00, v01, v10, v11) = unsafe {
        (
            _mm256_cvtepu8_epi16(_mm_loadu_si128(r0 as *const __m128i)),
            _mm256_cvtepu8_epi16(_mm_loadu_si128(r0.add(1) as *const __m128i)),
            _mm256_cvtepu8_epi16(_mm_loadu_si128(r1 as *const __m128i)),
            _mm256_cvtepu8_epi16(_mm_loadu_si128(r1.add(1) as *const __m128i)),
        )
    };
    // Within each 128-bit half (pixels 0–7, 8–15): pixels 0–3 in `lo`, 4–7 in `hi`, so the
    // in-half pack puts them back in order.
    let lo = _mm256_add_epi32(
        _mm256_add_epi32(
            _mm256_madd_epi16(_mm256_unpacklo_epi16(v00, v01), qw.0),
            delta,
        ),
        _mm256_madd_epi16(_mm256_unpacklo_epi16(v10, v11), qw.1),
    );
    let hi = _mm256_add_epi32(
        _mm256_add_epi32(
            _mm256_madd_epi16(_mm256_unpackhi_epi16(v00, v01), qw.0),
            delta,
        ),
        _mm256_madd_epi16(_mm256_unpackhi_epi16(v10, v11), qw.1),
    );
    _mm256_packs_epi32(
        _mm256_srai_epi32::<{ W_BITS - 5 }>(lo),
        _mm256_srai_epi32::<{ W_BITS - 5 }>(hi),
    )
}

/// Bilinear taps of eight interleaved (Ix, Iy) pixels (sixteen i16, pixels in order), shift 14.
///
/// SAFETY (caller): `d0` and `d1` each point at 18 readable i16.
#[inline]
#[target_feature(enable = "avx2")]
unsafe fn taps_deriv_8(
    d0: *const i16,
    d1: *const i16,
    qw: (__m256i, __m256i),
    delta: __m256i,
) -> __m256i {
    // SAFETY: 16-value loads at d0, d0 + 2, d1, d1 + 2, within the caller's 18 values.
    let (a00, a01, a10, a11) = unsafe {
        (
            _mm256_loadu_si256(d0 as *const __m256i),
            _mm256_loadu_si256(d0.add(2) as *const __m256i),
            _mm256_loadu_si256(d1 as *const __m256i),
            _mm256_loadu_si256(d1.add(2) as *const __m256i),
        )
    };
    let lo = _mm256_add_epi32(
        _mm256_add_epi32(
            _mm256_madd_epi16(_mm256_unpacklo_epi16(a00, a01), qw.0),
            delta,
        ),
        _mm256_madd_epi16(_mm256_unpacklo_epi16(a10, a11), qw.1),
    );
    let hi = _mm256_add_epi32(
        _mm256_add_epi32(
            _mm256_madd_epi16(_mm256_unpackhi_epi16(a00, a01), qw.0),
            delta,
        ),
        _mm256_madd_epi16(_mm256_unpackhi_epi16(a10, a11), qw.1),
    );
    _mm256_packs_epi32(
        _mm256_srai_epi32::<W_BITS>(lo),
        _mm256_srai_epi32::<W_BITS>(hi),
    )
}

/// [`super::template`], sixteen pixels at a time.
#[inline]
#[target_feature(enable = "avx2")]
pub(super) fn template(
    lvl: &Level,
    d: DerivRows,
    ix: i32,
    iy: i32,
    w: [i32; 4],
    win: usize,
    s: &mut Scratch,
) -> [f32; 3] {
    let (img, stride) = (lvl.padded(), lvl.stride());
    let DerivRows {
        data: der,
        base: dbase,
        stride: dstride,
    } = d;
    let base = padded_index(lvl, ix, iy);
    let vec_end = win / 8 * 8;
    let qw = weight_pairs_256(w);
    let (qw_lo, delta_i_lo) = (
        (_mm256_castsi256_si128(qw.0), _mm256_castsi256_si128(qw.1)),
        _mm_set1_epi32(1 << (W_BITS - 5 - 1)),
    );
    let delta_i = _mm256_set1_epi32(1 << (W_BITS - 5 - 1));
    let delta_d = _mm256_set1_epi32(1 << (W_BITS - 1));
    for k in 0..=PREFETCH_ROWS.min(win) {
        let ahead = base + k * stride;
        prefetch(&img[ahead..ahead + win + 1]);
        let dahead = dbase + k * dstride;
        prefetch(&der[2 * dahead..2 * (dahead + win + 1)]);
    }
    let (mut l11, mut l12, mut l22) = (_mm_setzero_ps(), _mm_setzero_ps(), _mm_setzero_ps());
    let mut t = [0f32; 3];
    for y in 0..win {
        let row = base + y * stride;
        let drow = dbase + y * dstride;
        let (r0, r1) = (
            &img[row..row + win + 1],
            &img[row + stride..row + stride + win + 1],
        );
        let (d0, d1) = (
            &der[2 * drow..2 * (drow + win + 1)],
            &der[2 * (drow + dstride)..2 * (drow + dstride + win + 1)],
        );
        let ival = &mut s.intensity[y * win..(y + 1) * win];
        let dval = &mut s.deriv[2 * y * win..2 * (y + 1) * win];
        if y + PREFETCH_ROWS < win {
            let ahead = row + PREFETCH_ROWS * stride;
            prefetch(&img[ahead + stride..ahead + stride + win + 1]);
            let dahead = drow + (PREFETCH_ROWS + 1) * dstride;
            prefetch(&der[2 * dahead..2 * (dahead + win + 1)]);
        }
        let mut x = 0;
        while x + 16 <= vec_end {
            // SAFETY: x + 16 ≤ win, so the byte loads end at x + 17 ≤ win + 1 = r0.len() =
            // r1.len(), and the store at x + 16 ≤ ival.len().
            unsafe {
                let iv = taps_u8_16(r0.as_ptr().add(x), r1.as_ptr().add(x), qw, delta_i);
                _mm256_storeu_si256(ival.as_mut_ptr().add(x) as *mut __m256i, iv);
            }
            x += 16;
        }
        if x < vec_end {
            // SAFETY: x + 8 ≤ win: the byte loads end at x + 9 ≤ win + 1, the store at
            // x + 8 ≤ ival.len().
            unsafe {
                let iv = taps_u8(
                    r0.as_ptr().add(x),
                    r1.as_ptr().add(x),
                    qw_lo,
                    delta_i_lo,
                    W_BITS - 5,
                );
                _mm_storeu_si128(ival.as_mut_ptr().add(x) as *mut __m128i, iv);
            }
        }
        for x in (0..vec_end).step_by(8) {
            // SAFETY: x + 8 ≤ win, so the derivative loads end at 2x + 18 ≤ 2·win + 2 =
            // d0.len() = d1.len(), and the store at 2x + 16 ≤ dval.len().
            let dv = unsafe {
                let o = 2 * x;
                let dv = taps_deriv_8(d0.as_ptr().add(o), d1.as_ptr().add(o), qw, delta_d);
                _mm256_storeu_si256(dval.as_mut_ptr().add(o) as *mut __m256i, dv);
                dv
            };
            let fx = _mm256_cvtepi32_ps(_mm256_srai_epi32::<16>(_mm256_slli_epi32::<16>(dv)));
            let fy = _mm256_cvtepi32_ps(_mm256_srai_epi32::<16>(dv));
            let (p22, p12, p11) = (
                _mm256_mul_ps(fy, fy),
                _mm256_mul_ps(fx, fy),
                _mm256_mul_ps(fx, fx),
            );
            // Pixels 0–3, then 4–7, as the 128-bit loop adds them.
            l22 = _mm_add_ps(l22, _mm256_castps256_ps128(p22));
            l12 = _mm_add_ps(l12, _mm256_castps256_ps128(p12));
            l11 = _mm_add_ps(l11, _mm256_castps256_ps128(p11));
            l22 = _mm_add_ps(l22, _mm256_extractf128_ps::<1>(p22));
            l12 = _mm_add_ps(l12, _mm256_extractf128_ps::<1>(p12));
            l11 = _mm_add_ps(l11, _mm256_extractf128_ps::<1>(p11));
        }
        template_tail((r0, r1), (d0, d1), w, vec_end..win, ival, dval, &mut t);
    }
    template_result(l11, l12, l22, t)
}

/// Adds one group of eight pixels to the mismatch sums `q` = [q0 | q1] of [`super::sse2`]'s
/// loop: `it` holds the eight It values (i16, in the low half), `d` points at their eight
/// (Ix, Iy) pairs. q0 gets (It·Ix, It·Iy) of pixels 0|4 and 1|5, q1 of 2|6 and 3|7.
///
/// SAFETY (caller): `d` points at 16 readable i16.
#[inline]
#[target_feature(enable = "avx2")]
unsafe fn mismatch_group(q: __m256, it: __m128i, d: *const i16) -> __m256 {
    // Words 0 4 0 4 1 5 1 5 of `it` in the low half, 2 6 2 6 3 7 3 7 in the high one.
    let t_mask = _mm256_setr_epi8(
        0, 1, 8, 9, 0, 1, 8, 9, 2, 3, 10, 11, 2, 3, 10, 11, //
        4, 5, 12, 13, 4, 5, 12, 13, 6, 7, 14, 15, 6, 7, 14, 15,
    );
    // Within each half, words 0 4 1 5 2 6 3 7: the 64-bit halves of pixels 0–3 and 4–7
    // interleaved.
    let g_mask = _mm256_setr_epi8(
        0, 1, 8, 9, 2, 3, 10, 11, 4, 5, 12, 13, 6, 7, 14, 15, //
        0, 1, 8, 9, 2, 3, 10, 11, 4, 5, 12, 13, 6, 7, 14, 15,
    );
    let t = _mm256_shuffle_epi8(_mm256_broadcastsi128_si256(it), t_mask);
    // SAFETY: 16 i16 at d (the caller's).
    let dv = unsafe { _mm256_loadu_si256(d as *const __m256i) };
    // [Ix0 Iy0 … Ix3 Iy3 | Ix4 Iy4 … Ix7 Iy7] → 64-bit pieces (0–1, 4–5 | 2–3, 6–7) → g0 | g1.
    let g = _mm256_shuffle_epi8(_mm256_permute4x64_epi64::<0b11_01_10_00>(dv), g_mask);
    _mm256_add_ps(q, _mm256_cvtepi32_ps(_mm256_madd_epi16(t, g)))
}

/// [`super::mismatch`], sixteen pixels at a time.
#[inline]
#[target_feature(enable = "avx2")]
pub(super) fn mismatch(
    lvl: &Level,
    jx: i32,
    jy: i32,
    w: [i32; 4],
    win: usize,
    s: &mut Scratch,
) -> [f32; 2] {
    let (img, stride) = (lvl.padded(), lvl.stride());
    let base = padded_index(lvl, jx, jy);
    let vec_end = win / 8 * 8;
    let qw = weight_pairs_256(w);
    let qw_lo = (_mm256_castsi256_si128(qw.0), _mm256_castsi256_si128(qw.1));
    let delta_i = _mm256_set1_epi32(1 << (W_BITS - 5 - 1));
    let delta_i_lo = _mm_set1_epi32(1 << (W_BITS - 5 - 1));
    for k in 0..=PREFETCH_ROWS.min(win) {
        let ahead = base + k * stride;
        prefetch(&img[ahead..ahead + win + 1]);
    }
    let mut q = _mm256_setzero_ps();
    let mut tb = [0f32; 2];
    for y in 0..win {
        let row = base + y * stride;
        let (r0, r1) = (
            &img[row..row + win + 1],
            &img[row + stride..row + stride + win + 1],
        );
        let ival = &s.intensity[y * win..(y + 1) * win];
        let dval = &s.deriv[2 * y * win..2 * (y + 1) * win];
        if y + PREFETCH_ROWS < win {
            let ahead = row + (PREFETCH_ROWS + 1) * stride;
            prefetch(&img[ahead..ahead + win + 1]);
        }
        let mut x = 0;
        while x + 16 <= vec_end {
            // SAFETY: x + 16 ≤ win: byte loads end at x + 17 ≤ r0.len() = r1.len(), the
            // template loads at x + 16 ≤ ival.len() and 2x + 32 ≤ dval.len().
            unsafe {
                let jv = taps_u8_16(r0.as_ptr().add(x), r1.as_ptr().add(x), qw, delta_i);
                let it = _mm256_subs_epi16(
                    jv,
                    _mm256_loadu_si256(ival.as_ptr().add(x) as *const __m256i),
                );
                q = mismatch_group(q, _mm256_castsi256_si128(it), dval.as_ptr().add(2 * x));
                q = mismatch_group(
                    q,
                    _mm256_extracti128_si256::<1>(it),
                    dval.as_ptr().add(2 * x + 16),
                );
            }
            x += 16;
        }
        if x < vec_end {
            // SAFETY: x + 8 ≤ win: byte loads end at x + 9 ≤ r0.len(), the template loads at
            // x + 8 ≤ ival.len() and 2x + 16 ≤ dval.len().
            unsafe {
                let jv = taps_u8(
                    r0.as_ptr().add(x),
                    r1.as_ptr().add(x),
                    qw_lo,
                    delta_i_lo,
                    W_BITS - 5,
                );
                let it =
                    _mm_subs_epi16(jv, _mm_loadu_si128(ival.as_ptr().add(x) as *const __m128i));
                q = mismatch_group(q, it, dval.as_ptr().add(2 * x));
            }
        }
        mismatch_tail((r0, r1), w, vec_end..win, ival, dval, &mut tb);
    }
    mismatch_result(
        _mm_add_ps(_mm256_castps256_ps128(q), _mm256_extractf128_ps::<1>(q)),
        tb,
    )
}
