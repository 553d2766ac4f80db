//! The two per-iteration patch loops of the tracker in SSE2 (x86-64's baseline, so no runtime
//! check), eight pixels at a time the way OpenCV 4.6's universal-intrinsic loops in
//! `LKTrackerInvoker` run them: bilinear taps as `pmaddwd` pairs of 14-bit weights (exact integer
//! sums), f32 accumulation in four lanes in the same order as the scalar [`super::template`] and
//! [`super::mismatch`] (which stay the reference, and the code off x86-64), so the bits are the
//! same. The pixels past the last multiple of eight are summed apart, in scalar code, as OpenCV
//! does.

use std::arch::x86_64::*;

use super::super::pyramid::Level;
use super::{DerivRows, FLT_SCALE, Scratch, W_BITS, bilinear, padded_index};

/// Rows ahead whose samples the patch loops ask the cache for: a window's rows are a stride
/// apart (a different page each at full resolution), and the loads of a few rows ahead are what
/// the out-of-order core would otherwise wait for.
pub(super) const PREFETCH_ROWS: usize = 4;

/// Asks for the cache lines of `data` (first and last byte; the patch rows span at most three
/// lines) ahead of their use. A hint only: no effect on results.
#[inline]
#[target_feature(enable = "sse2")]
pub(super) fn prefetch<T>(data: &[T]) {
    let (first, last) = (
        data.as_ptr() as *const i8,
        data.as_ptr_range().end as *const i8,
    );
    // SAFETY: prefetching reads nothing and cannot fault; both addresses are inside `data` or
    // one past its end.
    unsafe {
        _mm_prefetch::<_MM_HINT_T0>(first);
        _mm_prefetch::<_MM_HINT_T0>(first.add(std::mem::size_of_val(data) / 2));
        _mm_prefetch::<_MM_HINT_T0>(last.sub(1));
    }
}

/// The 14-bit weights as two `pmaddwd` operands: (w00, w01) and (w10, w11) in every 32-bit lane.
#[inline]
#[target_feature(enable = "sse2")]
pub(super) fn weight_pairs(w: [i32; 4]) -> (__m128i, __m128i) {
    (
        _mm_set1_epi32((w[0] & 0xffff) | (w[1] << 16)),
        _mm_set1_epi32((w[2] & 0xffff) | (w[3] << 16)),
    )
}

/// Bilinear taps of eight 8-bit pixels: (Σ v·w + 2^(shift−1)) >> shift as eight i16.
///
/// SAFETY (caller): `r0` and `r1` each point at 9 readable bytes.
#[inline]
#[target_feature(enable = "sse2")]
pub(super) unsafe fn taps_u8(
    r0: *const u8,
    r1: *const u8,
    qw: (__m128i, __m128i),
    delta: __m128i,
    shift: i32,
) -> __m128i {
    let z = _mm_setzero_si128();
    // SAFETY: 8-byte loads at r0, r0 + 1, r1, r1 + 1, within the caller's 9 bytes.
    let (v00, v01, v10, v11) = unsafe {
        (
            _mm_unpacklo_epi8(_mm_loadl_epi64(r0 as *const __m128i), z),
            _mm_unpacklo_epi8(_mm_loadl_epi64(r0.add(1) as *const __m128i), z),
            _mm_unpacklo_epi8(_mm_loadl_epi64(r1 as *const __m128i), z),
            _mm_unpacklo_epi8(_mm_loadl_epi64(r1.add(1) as *const __m128i), z),
        )
    };
    let sh = _mm_cvtsi32_si128(shift);
    let lo = _mm_add_epi32(
        _mm_add_epi32(_mm_madd_epi16(_mm_unpacklo_epi16(v00, v01), qw.0), delta),
        _mm_madd_epi16(_mm_unpacklo_epi16(v10, v11), qw.1),
    );
    let hi = _mm_add_epi32(
        _mm_add_epi32(_mm_madd_epi16(_mm_unpackhi_epi16(v00, v01), qw.0), delta),
        _mm_madd_epi16(_mm_unpackhi_epi16(v10, v11), qw.1),
    );
    _mm_packs_epi32(_mm_sra_epi32(lo, sh), _mm_sra_epi32(hi, sh))
}

/// Bilinear taps of four interleaved (Ix, Iy) pixels (eight i16), shift 14.
///
/// SAFETY (caller): `d0` and `d1` each point at 10 readable i16.
#[inline]
#[target_feature(enable = "sse2")]
unsafe fn taps_deriv(
    d0: *const i16,
    d1: *const i16,
    qw: (__m128i, __m128i),
    delta: __m128i,
) -> __m128i {
    // SAFETY: 8-value loads at d0, d0 + 2, d1, d1 + 2, within the caller's 10 values.
    let (a00, a01, a10, a11) = unsafe {
        (
            _mm_loadu_si128(d0 as *const __m128i),
            _mm_loadu_si128(d0.add(2) as *const __m128i),
            _mm_loadu_si128(d1 as *const __m128i),
            _mm_loadu_si128(d1.add(2) as *const __m128i),
        )
    };
    let lo = _mm_add_epi32(
        _mm_add_epi32(_mm_madd_epi16(_mm_unpacklo_epi16(a00, a01), qw.0), delta),
        _mm_madd_epi16(_mm_unpacklo_epi16(a10, a11), qw.1),
    );
    let hi = _mm_add_epi32(
        _mm_add_epi32(_mm_madd_epi16(_mm_unpackhi_epi16(a00, a01), qw.0), delta),
        _mm_madd_epi16(_mm_unpackhi_epi16(a10, a11), qw.1),
    );
    _mm_packs_epi32(_mm_srai_epi32(lo, W_BITS), _mm_srai_epi32(hi, W_BITS))
}

#[inline]
#[target_feature(enable = "sse2")]
fn lanes(v: __m128) -> [f32; 4] {
    let mut out = [0f32; 4];
    // SAFETY: `out` holds four f32.
    unsafe { _mm_storeu_ps(out.as_mut_ptr(), v) };
    out
}

/// The template's pixels past the last multiple of eight, in scalar code as OpenCV sums them:
/// fills `ival` and `dval` at `xs` and adds (Ix², IxIy, Iy²) to `t`. Shared by the SSE2 and
/// AVX2 loops.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
pub(super) fn template_tail(
    rows: (&[u8], &[u8]),
    derivs: (&[i16], &[i16]),
    w: [i32; 4],
    xs: std::ops::Range<usize>,
    ival: &mut [i16],
    dval: &mut [i16],
    t: &mut [f32; 3],
) {
    let ((r0, r1), (d0, d1)) = (rows, derivs);
    for x in xs {
        ival[x] = bilinear(r0[x], r0[x + 1], r1[x], r1[x + 1], w, W_BITS - 5) as i16;
        for c in 0..2 {
            let k = 2 * x + c;
            dval[k] = bilinear(d0[k], d0[k + 2], d1[k], d1[k + 2], w, W_BITS) as i16;
        }
        let (gx, gy) = (dval[2 * x] as i32, dval[2 * x + 1] as i32);
        t[0] += (gx * gx) as f32;
        t[1] += (gx * gy) as f32;
        t[2] += (gy * gy) as f32;
    }
}

/// (G₁₁, G₁₂, G₂₂) from the four-lane sums and the scalar tail `t`, in OpenCV's order.
#[inline]
#[target_feature(enable = "sse2")]
pub(super) fn template_result(l11: __m128, l12: __m128, l22: __m128, t: [f32; 3]) -> [f32; 3] {
    let [l11, l12, l22] = [lanes(l11), lanes(l12), lanes(l22)];
    let reduce = |l: [f32; 4]| (l[0] + l[2]) + (l[1] + l[3]);
    [
        (t[0] + reduce(l11)) * FLT_SCALE,
        (t[1] + reduce(l12)) * FLT_SCALE,
        (t[2] + reduce(l22)) * FLT_SCALE,
    ]
}

/// The mismatch's pixels past the last multiple of eight, in scalar code: adds (It·Ix, It·Iy)
/// to `tb`. Shared by the SSE2 and AVX2 loops.
#[inline(always)]
pub(super) fn mismatch_tail(
    rows: (&[u8], &[u8]),
    w: [i32; 4],
    xs: std::ops::Range<usize>,
    ival: &[i16],
    dval: &[i16],
    tb: &mut [f32; 2],
) {
    let (r0, r1) = rows;
    for x in xs {
        let v = bilinear(r0[x], r0[x + 1], r1[x], r1[x + 1], w, W_BITS - 5) as i16;
        let t = v.wrapping_sub(ival[x]) as i32;
        tb[0] += (t * dval[2 * x] as i32) as f32;
        tb[1] += (t * dval[2 * x + 1] as i32) as f32;
    }
}

/// (b₁, b₂) from the four-lane sum (pairs k | k + 4 already added) and the scalar tail `tb`.
#[inline]
#[target_feature(enable = "sse2")]
pub(super) fn mismatch_result(q: __m128, tb: [f32; 2]) -> [f32; 2] {
    let q = lanes(q);
    [
        (tb[0] + (q[0] + q[2])) * FLT_SCALE,
        (tb[1] + (q[1] + q[3])) * FLT_SCALE,
    ]
}

/// [`super::template`], eight pixels at a time.
#[inline]
#[target_feature(enable = "sse2")]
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
    let qw = weight_pairs(w);
    let delta_i = _mm_set1_epi32(1 << (W_BITS - 5 - 1));
    let delta_d = _mm_set1_epi32(1 << (W_BITS - 1));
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
        for x in (0..vec_end).step_by(8) {
            // SAFETY: x + 8 ≤ win, so the byte loads end at x + 9 ≤ win + 1 = r0.len() = r1.len(),
            // the derivative loads at 2x + 18 ≤ 2·win + 2 = d0.len() = d1.len(), and the stores
            // at x + 8 ≤ ival.len(), 2x + 16 ≤ dval.len().
            unsafe {
                let iv = taps_u8(
                    r0.as_ptr().add(x),
                    r1.as_ptr().add(x),
                    qw,
                    delta_i,
                    W_BITS - 5,
                );
                _mm_storeu_si128(ival.as_mut_ptr().add(x) as *mut __m128i, iv);
                for half in 0..2 {
                    let o = 2 * x + 8 * half;
                    let dv = taps_deriv(d0.as_ptr().add(o), d1.as_ptr().add(o), qw, delta_d);
                    _mm_storeu_si128(dval.as_mut_ptr().add(o) as *mut __m128i, dv);
                    let fx = _mm_cvtepi32_ps(_mm_srai_epi32(_mm_slli_epi32(dv, 16), 16));
                    let fy = _mm_cvtepi32_ps(_mm_srai_epi32(dv, 16));
                    l22 = _mm_add_ps(l22, _mm_mul_ps(fy, fy));
                    l12 = _mm_add_ps(l12, _mm_mul_ps(fx, fy));
                    l11 = _mm_add_ps(l11, _mm_mul_ps(fx, fx));
                }
            }
        }
        template_tail((r0, r1), (d0, d1), w, vec_end..win, ival, dval, &mut t);
    }
    template_result(l11, l12, l22, t)
}

/// [`super::mismatch`], eight pixels at a time.
#[inline]
#[target_feature(enable = "sse2")]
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
    let qw = weight_pairs(w);
    let delta_i = _mm_set1_epi32(1 << (W_BITS - 5 - 1));
    for k in 0..=PREFETCH_ROWS.min(win) {
        let ahead = base + k * stride;
        prefetch(&img[ahead..ahead + win + 1]);
    }
    let (mut q0, mut q1) = (_mm_setzero_ps(), _mm_setzero_ps());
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
        for x in (0..vec_end).step_by(8) {
            // SAFETY: x + 8 ≤ win: byte loads end at x + 9 ≤ r0.len() = r1.len(), the template
            // loads at x + 8 ≤ ival.len() and 2x + 16 ≤ dval.len().
            unsafe {
                let jv = taps_u8(
                    r0.as_ptr().add(x),
                    r1.as_ptr().add(x),
                    qw,
                    delta_i,
                    W_BITS - 5,
                );
                let it =
                    _mm_subs_epi16(jv, _mm_loadu_si128(ival.as_ptr().add(x) as *const __m128i));
                let (lo, hi) = (_mm_unpacklo_epi16(it, it), _mm_unpackhi_epi16(it, it));
                let da = _mm_loadu_si128(dval.as_ptr().add(2 * x) as *const __m128i);
                let db = _mm_loadu_si128(dval.as_ptr().add(2 * x + 8) as *const __m128i);
                // Pixels k and k + 4 paired: (It·Ix, It·Iy) of 0|4, 1|5 into q0, 2|6, 3|7 into q1.
                let g0 = _mm_unpacklo_epi16(da, db);
                let g1 = _mm_unpackhi_epi16(da, db);
                let t0 = _mm_unpacklo_epi16(lo, hi);
                let t1 = _mm_unpackhi_epi16(lo, hi);
                q0 = _mm_add_ps(q0, _mm_cvtepi32_ps(_mm_madd_epi16(t0, g0)));
                q1 = _mm_add_ps(q1, _mm_cvtepi32_ps(_mm_madd_epi16(t1, g1)));
            }
        }
        mismatch_tail((r0, r1), w, vec_end..win, ival, dval, &mut tb);
    }
    mismatch_result(_mm_add_ps(q0, q1), tb)
}

/// Largest window for which [`patch_error`]'s integer sum equals the scalar f32 sum: each term
/// |J − I| is an integer ≤ 255·32 = 8160, and 45²·8160 < 2²⁴, so every partial sum is exact in
/// f32 whatever the order.
pub(super) const EXACT_ERROR_WINDOW: usize = 45;

/// [`super::patch_error`] for windows up to [`EXACT_ERROR_WINDOW`]: Σ |J − I| summed in i32,
/// eight pixels at a time.
#[inline]
#[target_feature(enable = "sse2")]
pub(super) fn patch_error(
    lvl: &Level,
    jx: i32,
    jy: i32,
    w: [i32; 4],
    win: usize,
    s: &Scratch,
) -> f32 {
    assert!(win <= EXACT_ERROR_WINDOW);
    let (img, stride) = (lvl.padded(), lvl.stride());
    let base = padded_index(lvl, jx, jy);
    let vec_end = win / 8 * 8;
    let qw = weight_pairs(w);
    let delta_i = _mm_set1_epi32(1 << (W_BITS - 5 - 1));
    let (zero, ones) = (_mm_setzero_si128(), _mm_set1_epi16(1));
    let mut acc = _mm_setzero_si128();
    let mut tail = 0i32;
    for y in 0..win {
        let row = base + y * stride;
        let (r0, r1) = (
            &img[row..row + win + 1],
            &img[row + stride..row + stride + win + 1],
        );
        let ival = &s.intensity[y * win..(y + 1) * win];
        for x in (0..vec_end).step_by(8) {
            // SAFETY: x + 8 ≤ win: byte loads end at x + 9 ≤ r0.len() = r1.len(), the template
            // load at x + 8 ≤ ival.len().
            unsafe {
                let jv = taps_u8(
                    r0.as_ptr().add(x),
                    r1.as_ptr().add(x),
                    qw,
                    delta_i,
                    W_BITS - 5,
                );
                let d = _mm_sub_epi16(jv, _mm_loadu_si128(ival.as_ptr().add(x) as *const __m128i));
                let a = _mm_max_epi16(d, _mm_sub_epi16(zero, d));
                acc = _mm_add_epi32(acc, _mm_madd_epi16(a, ones));
            }
        }
        for x in vec_end..win {
            let v = bilinear(r0[x], r0[x + 1], r1[x], r1[x + 1], w, W_BITS - 5);
            tail += (v - ival[x] as i32).abs();
        }
    }
    let mut l = [0i32; 4];
    // SAFETY: `l` holds four i32.
    unsafe { _mm_storeu_si128(l.as_mut_ptr() as *mut __m128i, acc) };
    let sum = l.iter().sum::<i32>() + tail;
    sum as f32 / (32 * win * win) as f32
}
