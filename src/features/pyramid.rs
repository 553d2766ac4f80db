//! The Lucas–Kanade image pyramid, as OpenCV 4.6's `cv::buildOpticalFlowPyramid` builds it inside
//! `cv::calcOpticalFlowPyrLK` (modules/video/src/lkpyramid.cpp), and the Scharr derivatives LK
//! differentiates each level with.
//!
//! * Level 0 is the image; level k + 1 is `cv::pyrDown` of level k: the 5×5 Gaussian
//!   [1 4 6 4 1]ᵀ[1 4 6 4 1] / 256 at the even pixels, rounded ((s + 128) >> 8), borders
//!   `BORDER_REFLECT_101`, size ((w + 1) / 2, (h + 1) / 2).
//! * Levels stop early, as OpenCV's do, when the next level would be no larger than the window
//!   (`(w + 1) / 2 <= window` or `(h + 1) / 2 <= window`), so [`Pyramid::levels`] can be fewer
//!   than `max_level + 1`.
//! * Every level is stored with a border of `window` pixels on each side, reflected
//!   (`BORDER_REFLECT_101`), in one row-major buffer of stride `width + 2·window`, exactly
//!   OpenCV's padded `Mat`: the tracker reads a window that may start `window` pixels outside
//!   the image, and its bilinear tap one past the right border wraps to the next padded row as
//!   OpenCV's does (one extra row of zeros closes the buffer, where OpenCV reads past its end).
//! * The derivatives are OpenCV's 16-bit fixed-point Scharr pair per pixel: a vertical pass
//!   `3·(r₋₁ + r₊₁) + 10·r₀` and `r₊₁ − r₋₁`, then the horizontal pass giving
//!   `Ix = v(x+1) − v(x−1)` and `Iy = 3·(d(x−1) + d(x+1)) + 10·d(x)` (integer, no scaling;
//!   borders reflected), stored interleaved (Ix, Iy) with a zero border of `window` pixels
//!   (`BORDER_CONSTANT`), computed on first use ([`Level::deriv`]) because only the image being
//!   tracked from needs them.
//!
//! Agreement with OpenCV: the levels and derivatives are integer arithmetic and bit-exact by
//! construction; `tests/klt_opencv.rs` checks the tracker that reads them.
//!
//! Storage: [`Pyramid::rebuild`] makes a pyramid that of a new image in the buffers it already
//! has (the levels' images and, once [`Level::deriv`] is next called, the derivatives' buffers),
//! bit for bit what [`Pyramid::build`] gives; a tracker that recycles the pyramid it no longer
//! needs (as `slam::frontend` does) allocates nothing per frame once its pyramids exist.
//!
//! Speed: each level k + 1 is written straight into its padded buffer from level k's padded
//! rows (the vertical [1 4 6 4 1] first, then the even columns in SSE2 — the 5×5 sum is exact,
//! so the order of the passes changes nothing); a fresh buffer is built row by row with each row
//! zeroed in cache just before it is written, a rebuilt one is overwritten in place; the
//! horizontal Scharr pass is SSE2. Both pyramids of a 1024×1024 pair plus every level of the
//! first one differentiated take 1.83 ms of CPU (median of 3 runs, 1.43–2.14 ms, load 7–8;
//! `benches/klt.rs`, `vistir_1thread_pyramids_only`). Rebuilding in place did not measure
//! faster than building afresh there (the allocator returns the blocks just freed, without
//! page faults); it spares the allocations, not measurable time.

use std::mem::MaybeUninit;
use std::sync::{Mutex, OnceLock};

use rayon::prelude::*;

use super::FeatureError;
use crate::imgproc::GrayU8;

/// Declares `$any`, which calls the `#[inline(always)]` row kernel `$kernel` through the
/// `#[target_feature(enable = "avx2")]` function `$avx2` when the CPU has AVX2 (so the kernel is
/// inlined into, and compiled 16–32 bytes wide in, an AVX2 context), else directly. The kernels
/// are integer arithmetic: the same bits either way.
macro_rules! avx2_variant {
    ($any:ident, $avx2:ident, $kernel:ident, ($($arg:ident: $ty:ty),*)) => {
        #[cfg(target_arch = "x86_64")]
        #[target_feature(enable = "avx2")]
        unsafe fn $avx2($($arg: $ty),*) {
            $kernel($($arg),*)
        }

        fn $any($($arg: $ty),*) {
            #[cfg(target_arch = "x86_64")]
            {
                if std::arch::is_x86_feature_detected!("avx2") {
                    // SAFETY: the CPU supports AVX2 (checked just above).
                    return unsafe { $avx2($($arg),*) };
                }
            }
            $kernel($($arg),*)
        }
    };
}

avx2_variant!(pyr_h_row_any, pyr_h_row_avx2, pyr_h_row,
    (s: &[u8], out: &mut [u16], cols: &[[usize; 5]], inner: usize));
avx2_variant!(pyr_v_row_any, pyr_v_row_avx2, pyr_v_row, (r: [&[u16]; 5], out: &mut [u8]));
avx2_variant!(scharr_row_any, scharr_row_avx2, scharr_row,
    (r: [&[u8]; 3], smooth: &mut [i16], diff: &mut [i16], out: &mut [i16]));

/// How to build a [`Pyramid`].
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PyramidParams {
    /// The tracker's window side (px); also the border width stored around each level and the
    /// size below which no further level is built. Default 24 (Kimera-VIO's `klt_win_size`).
    pub window: usize,
    /// Index of the coarsest level wanted (0 = the image only). Default 4 (Kimera-VIO's
    /// `klt_max_level`, passed to OpenCV as `maxLevel`: five levels).
    pub max_level: usize,
}

impl Default for PyramidParams {
    fn default() -> Self {
        Self {
            window: 24,
            max_level: 4,
        }
    }
}

/// One pyramid level: the image with its reflected border, and (on demand) its derivatives.
#[derive(Debug)]
pub struct Level {
    width: usize,
    height: usize,
    border: usize,
    /// `(height + 2·border + 1)` rows of `width + 2·border` samples (the last row zeros).
    image: Vec<u8>,
    deriv: OnceLock<Vec<i16>>,
    /// The storage of the derivatives of the level this one was rebuilt from (empty if none),
    /// taken by the next [`Level::deriv`] so that a rebuilt pyramid allocates nothing.
    spare_deriv: Mutex<Vec<i16>>,
}

impl Level {
    /// A level holding nothing yet, to be filled by [`Level::fill_from`] or [`Level::down_into`].
    fn empty() -> Level {
        Level {
            width: 0,
            height: 0,
            border: 0,
            image: Vec::new(),
            deriv: OnceLock::new(),
            spare_deriv: Mutex::new(Vec::new()),
        }
    }

    /// Sets the geometry for new contents, keeping the storage: the old derivatives' buffer
    /// becomes the spare the next [`Level::deriv`] fills.
    fn reset(&mut self, width: usize, height: usize, border: usize) {
        (self.width, self.height, self.border) = (width, height, border);
        if let Some(d) = self.deriv.take() {
            *self
                .spare_deriv
                .get_mut()
                .unwrap_or_else(|e| e.into_inner()) = d;
        }
    }

    /// Makes this level `src` with its reflected border, in this level's storage.
    fn fill_from(&mut self, src: &GrayU8, border: usize) {
        let (w, h) = src.size();
        self.reset(w, h, border);
        let stride = w + 2 * border;
        par_rows_into(
            &mut self.image,
            h + 2 * border + 1,
            stride,
            0u8,
            || (),
            |_, py, out| {
                if (border..border + h).contains(&py) {
                    out[border..border + w].copy_from_slice(src.row(py - border));
                } else if py == h + 2 * border {
                    out.fill(0);
                }
                // The border rows and columns are `fill_border`'s.
            },
        );
        fill_border(&mut self.image, w, h, border);
    }

    /// Makes `dst` the next level: `cv::pyrDown` of this one, written straight into `dst`'s
    /// padded buffer. The five source rows and columns of each output (2x − 2 … 2x + 2,
    /// reflected) are read from this level's reflected border, which holds exactly the
    /// `BORDER_REFLECT_101` samples.
    fn down_into(&self, dst: &mut Level) {
        let (w, h, b) = (self.width, self.height, self.border);
        let (dw, dh) = (w.div_ceil(2), h.div_ceil(2));
        dst.reset(dw, dh, b);
        let (ss, ds) = (self.stride(), dw + 2 * b);
        // Source columns −2 … 2·dw (2·dw + 3 samples) of the five rows of output row y.
        let n = 2 * dw + 3;
        par_rows_into(
            &mut dst.image,
            dh + 2 * b + 1,
            ds,
            0u8,
            || vec![0u16; n],
            |vsum, py, out| {
                if py == dh + 2 * b {
                    out.fill(0);
                }
                if !(b..b + dh).contains(&py) {
                    // The border rows are `fill_border`'s.
                    return;
                }
                let y = py - b;
                let rows: [&[u8]; 5] = std::array::from_fn(|k| {
                    let start = (2 * y + k + b - 2) * ss + b - 2;
                    &self.image[start..start + n]
                });
                pyr_down_row_any(rows, vsum, &mut out[b..b + dw]);
            },
        );
        fill_border(&mut dst.image, dw, dh, b);
    }

    /// Width of the level (px, without the border).
    pub fn width(&self) -> usize {
        self.width
    }

    /// Height of the level (px, without the border).
    pub fn height(&self) -> usize {
        self.height
    }

    /// Border width on each side (px).
    pub fn border(&self) -> usize {
        self.border
    }

    /// Samples per padded row: `width + 2·border`.
    pub fn stride(&self) -> usize {
        self.width + 2 * self.border
    }

    /// The padded image; pixel (x, y) of the level (x, y ≥ −border) is at
    /// `(y + border)·stride + x + border`.
    pub fn padded(&self) -> &[u8] {
        &self.image
    }

    /// The level without its border, as an image.
    pub fn to_image(&self) -> GrayU8 {
        let (b, s) = (self.border, self.stride());
        GrayU8::from_fn(self.width, self.height, |x, y| {
            self.image[(y + b) * s + x + b]
        })
    }

    /// The Scharr derivatives, interleaved (Ix, Iy) per pixel, with a zero border: pixel (x, y)'s
    /// pair starts at `2·((y + border)·stride + x + border)`. Computed on the first call.
    pub fn deriv(&self) -> &[i16] {
        self.deriv.get_or_init(|| {
            let (b, s, w, h) = (self.border, self.stride(), self.width, self.height);
            let rs = 2 * s;
            // The padded image already holds the reflected rows and columns the Scharr pair
            // needs (border ≥ 1), so it is read in place.
            let src = PaddedView {
                data: &self.image,
                stride: s,
                border: b,
                width: w,
                height: h,
            };
            let mut buf =
                std::mem::take(&mut *self.spare_deriv.lock().unwrap_or_else(|e| e.into_inner()));
            par_rows_into(
                &mut buf,
                h + 2 * b + 1,
                rs,
                0i16,
                || (vec![0i16; w + 2], vec![0i16; w + 2]),
                |(smooth, diff), py, row| {
                    if (b..b + h).contains(&py) {
                        let y = (py - b) as isize;
                        let rows = [src.row_ext(y - 1), src.row_ext(y), src.row_ext(y + 1)];
                        row[..2 * b].fill(0);
                        row[2 * (b + w)..].fill(0);
                        scharr_row_any(rows, smooth, diff, &mut row[2 * b..2 * (b + w)]);
                    } else {
                        row.fill(0);
                    }
                },
            );
            buf
        })
    }
}

/// Writes a `rows × row_len` buffer into `buf`, its rows in parallel: `fill(scratch, row index,
/// row)` must write every element of its row. When `buf` already holds `rows · row_len` elements
/// (a rebuild at the same size) they are overwritten in place, with no allocation and no
/// zeroing; otherwise `buf`'s storage is reused (grown if short) and each row is set to `zero`
/// just before `fill` — while it is in the core's cache — instead of zeroing the whole buffer
/// through memory first and writing it again.
fn par_rows_into<T, S>(
    buf: &mut Vec<T>,
    rows: usize,
    row_len: usize,
    zero: T,
    init: impl Fn() -> S + Sync + Send,
    fill: impl Fn(&mut S, usize, &mut [T]) + Sync + Send,
) where
    T: Copy + Send + Sync,
{
    let len = rows * row_len;
    if buf.len() == len {
        buf.par_chunks_mut(row_len)
            .enumerate()
            .for_each_init(init, |scratch, (i, row)| fill(scratch, i, row));
        return;
    }
    buf.clear();
    buf.reserve(len);
    buf.spare_capacity_mut()[..len]
        .par_chunks_mut(row_len)
        .enumerate()
        .for_each_init(init, |scratch, (i, row)| {
            row.fill(MaybeUninit::new(zero));
            // SAFETY: every element of `row` was initialised just above, and MaybeUninit<T> has
            // T's layout.
            let row =
                unsafe { std::slice::from_raw_parts_mut(row.as_mut_ptr() as *mut T, row.len()) };
            fill(scratch, i, row);
        });
    // SAFETY: the rows cover 0 … len (len = rows · row_len, within the capacity reserved above)
    // and each was initialised above.
    unsafe { buf.set_len(len) };
}

/// A level's image read through its reflected border: rows −1…height and columns −1…width are
/// addressable, as `BORDER_REFLECT_101` would give them.
struct PaddedView<'a> {
    data: &'a [u8],
    stride: usize,
    border: usize,
    width: usize,
    height: usize,
}

impl PaddedView<'_> {
    /// Columns −1…width of row y (−1 ≤ y ≤ height), `width + 2` samples.
    #[inline(always)]
    fn row_ext(&self, y: isize) -> &[u8] {
        let start = (y + self.border as isize) as usize * self.stride + self.border - 1;
        &self.data[start..start + self.width + 2]
    }
}

/// The LK image pyramid of one frame (see the module documentation).
#[derive(Debug)]
pub struct Pyramid {
    levels: Vec<Level>,
    window: usize,
}

impl Pyramid {
    /// Builds the pyramid of `img`. Errors: an empty image, a window of 2 px or less, or an
    /// image whose width or height is not larger than the window (OpenCV would track in it at
    /// level 0 only, with a window wider than the image).
    pub fn build(img: &GrayU8, params: &PyramidParams) -> Result<Pyramid, FeatureError> {
        let mut pyr = Pyramid {
            levels: Vec::new(),
            window: params.window,
        };
        pyr.build_levels(img, params, "Pyramid::build")?;
        Ok(pyr)
    }

    /// Makes this pyramid that of `img`, as [`Pyramid::build`] would, in the storage it already
    /// has: a tracker fed frames of one size allocates nothing once each of its pyramids has
    /// been built (and differentiated) once. The result is the same bits as a fresh build's.
    /// Errors: those of [`Pyramid::build`], which leave the pyramid as it was.
    pub fn rebuild(&mut self, img: &GrayU8, params: &PyramidParams) -> Result<(), FeatureError> {
        self.build_levels(img, params, "Pyramid::rebuild")
    }

    fn build_levels(
        &mut self,
        img: &GrayU8,
        params: &PyramidParams,
        what: &'static str,
    ) -> Result<(), FeatureError> {
        let (w, h) = img.size();
        if img.is_empty() {
            return Err(FeatureError::EmptyImage { what });
        }
        if params.window <= 2 {
            return Err(FeatureError::InvalidParams {
                field: "window",
                reason: format!("{} px; it must be at least 3", params.window),
            });
        }
        if w <= params.window || h <= params.window {
            return Err(FeatureError::ImageTooSmall {
                what,
                width: w,
                height: h,
                need: format!("both sides must exceed the {} px window", params.window),
            });
        }
        // Levels stop when the next would be no larger than the window.
        let mut count = 1;
        let (mut lw, mut lh) = (w, h);
        while count <= params.max_level {
            (lw, lh) = (lw.div_ceil(2), lh.div_ceil(2));
            if lw <= params.window || lh <= params.window {
                break;
            }
            count += 1;
        }
        self.levels.truncate(count);
        self.levels.resize_with(count, Level::empty);
        self.levels[0].fill_from(img, params.window);
        for k in 1..count {
            let (done, rest) = self.levels.split_at_mut(k);
            done[k - 1].down_into(&mut rest[0]);
        }
        self.window = params.window;
        Ok(())
    }

    /// The levels, finest (the image) first.
    pub fn levels(&self) -> &[Level] {
        &self.levels
    }

    /// The window the pyramid was built for (px): its border width.
    pub fn window(&self) -> usize {
        self.window
    }

    /// Width and height of level 0 (px).
    pub fn size(&self) -> (usize, usize) {
        (self.levels[0].width, self.levels[0].height)
    }
}

/// OpenCV's `borderInterpolate(p, len, BORDER_REFLECT_101)`: mirror about the edge pixels
/// (… 2 1 | 0 1 2 … n−1 | n−2 …), repeated for offsets beyond one image width.
pub fn reflect101(p: isize, len: usize) -> usize {
    if len == 1 {
        return 0;
    }
    let n = len as isize;
    let mut p = p;
    while p < 0 || p >= n {
        p = if p < 0 { -p } else { 2 * n - 2 - p };
    }
    p as usize
}

/// Fills the reflected border (`BORDER_REFLECT_101`) of a padded buffer whose interior (rows and
/// columns `border …`, `w × h`) is set; the extra zero row after the last padded row is left.
fn fill_border(image: &mut [u8], w: usize, h: usize, border: usize) {
    let stride = w + 2 * border;
    let xs: Vec<usize> = (0..border)
        .map(|px| border + reflect101(px as isize - border as isize, w))
        .chain((border + w..stride).map(|px| border + reflect101(px as isize - border as isize, w)))
        .collect();
    for row in image[border * stride..(border + h) * stride].chunks_exact_mut(stride) {
        if border < w {
            // One reflection: the border mirrors the `border` pixels next to each edge.
            let (left, rest) = row.split_at_mut(border);
            for (d, s) in left.iter_mut().rev().zip(&rest[1..=border]) {
                *d = *s;
            }
            let (body, right) = row.split_at_mut(border + w);
            for (d, s) in right
                .iter_mut()
                .zip(body[border + w - 1 - border..border + w - 1].iter().rev())
            {
                *d = *s;
            }
        } else {
            for (k, px) in (0..border).chain(border + w..stride).enumerate() {
                row[px] = row[xs[k]];
            }
        }
    }
    for py in (0..border).chain(border + h..h + 2 * border) {
        let src = border + reflect101(py as isize - border as isize, h);
        image.copy_within(src * stride..(src + 1) * stride, py * stride);
    }
}

avx2_variant!(pyr_down_row_any, pyr_down_row_avx2, pyr_down_row,
    (rows: [&[u8]; 5], vsum: &mut [u16], out: &mut [u8]));

/// One output row of `pyr_down` from its five source rows (columns −2 … 2·dw, reflected):
/// the vertical [1 4 6 4 1] into `vsum` (≤ 16·255, fits u16), then the horizontal one at the even
/// columns, rounded (+128) >> 8. The 5×5 sum is exact integer arithmetic, so the order of the
/// passes does not change it.
#[inline(always)]
fn pyr_down_row(rows: [&[u8]; 5], vsum: &mut [u16], out: &mut [u8]) {
    let n = vsum.len();
    let (r0, r1, r2, r3, r4) = (
        &rows[0][..n],
        &rows[1][..n],
        &rows[2][..n],
        &rows[3][..n],
        &rows[4][..n],
    );
    for x in 0..n {
        vsum[x] =
            r0[x] as u16 + 4 * (r1[x] as u16 + r3[x] as u16) + 6 * r2[x] as u16 + r4[x] as u16;
    }
    let dw = out.len();
    assert!(n >= 2 * dw + 3);
    #[cfg(target_arch = "x86_64")]
    // SAFETY: SSE2 is part of the x86-64 baseline.
    let x = unsafe { pyr_down_h_sse2(vsum, out) };
    #[cfg(not(target_arch = "x86_64"))]
    let x = 0;
    for (o, t) in out[x..].iter_mut().zip(vsum[2 * x..].windows(5).step_by(2)) {
        let s = t[0] as u32 + 4 * (t[1] as u32 + t[3] as u32) + 6 * t[2] as u32 + t[4] as u32;
        *o = ((s + 128) >> 8) as u8;
    }
}

/// The horizontal pass of [`pyr_down_row`], eight outputs at a time, for outputs 0 … x − 1;
/// returns x (the rest are left to the scalar loop). Lane i of a 32-bit load at `o` holds the
/// pair (vsum[o + 2i], vsum[o + 2i + 1]): the even and odd columns without a shuffle.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "sse2")]
fn pyr_down_h_sse2(vsum: &[u16], out: &mut [u8]) -> usize {
    use std::arch::x86_64::*;
    let dw = out.len();
    assert!(vsum.len() >= 2 * dw + 3);
    let mask = _mm_set1_epi32(0xffff);
    let round = _mm_set1_epi32(128);
    let p = vsum.as_ptr();
    let mut x = 0;
    while x + 8 < dw {
        let mut half = [_mm_setzero_si128(); 2];
        for (g, h) in half.iter_mut().enumerate() {
            let o = 2 * x + 8 * g;
            // SAFETY: o ≤ 2x + 8 and x + 9 ≤ dw, so the last value read, o + 11 ≤ 2x + 19 ≤
            // 2·dw + 1, is inside `vsum` (asserted ≥ 2·dw + 3 long).
            let (a, b, c) = unsafe {
                (
                    _mm_loadu_si128(p.add(o) as *const __m128i),
                    _mm_loadu_si128(p.add(o + 2) as *const __m128i),
                    _mm_loadu_si128(p.add(o + 4) as *const __m128i),
                )
            };
            let (e0, o0) = (_mm_and_si128(a, mask), _mm_srli_epi32(a, 16));
            let (e1, o1) = (_mm_and_si128(b, mask), _mm_srli_epi32(b, 16));
            let e2 = _mm_and_si128(c, mask);
            let s = _mm_add_epi32(
                _mm_add_epi32(
                    _mm_add_epi32(e0, e2),
                    _mm_slli_epi32(_mm_add_epi32(o0, o1), 2),
                ),
                _mm_add_epi32(_mm_slli_epi32(e1, 2), _mm_slli_epi32(e1, 1)),
            );
            *h = _mm_srli_epi32(_mm_add_epi32(s, round), 8);
        }
        let v = _mm_packs_epi32(half[0], half[1]);
        let v = _mm_packus_epi16(v, v);
        // SAFETY: x + 8 < dw = out.len().
        unsafe { _mm_storel_epi64(out.as_mut_ptr().add(x) as *mut __m128i, v) };
        x += 8;
    }
    x
}

/// The horizontal Scharr pass of [`scharr_row`] for pixels 0 … x − 1, eight at a time; returns
/// x. `smooth` and `diff` hold w + 2 values, `out` 2·w.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "sse2")]
fn scharr_h_sse2(smooth: &[i16], diff: &[i16], out: &mut [i16]) -> usize {
    use std::arch::x86_64::*;
    let w = out.len() / 2;
    assert!(smooth.len() >= w + 2 && diff.len() >= w + 2);
    let (sp, dp, op) = (smooth.as_ptr(), diff.as_ptr(), out.as_mut_ptr());
    let (three, ten) = (_mm_set1_epi16(3), _mm_set1_epi16(10));
    let mut x = 0;
    while x + 8 <= w {
        // SAFETY: x + 8 ≤ w, so the loads end at x + 10 ≤ w + 2 and the stores at
        // 2x + 16 ≤ 2w = out.len().
        unsafe {
            let s0 = _mm_loadu_si128(sp.add(x) as *const __m128i);
            let s2 = _mm_loadu_si128(sp.add(x + 2) as *const __m128i);
            let d0 = _mm_loadu_si128(dp.add(x) as *const __m128i);
            let d1 = _mm_loadu_si128(dp.add(x + 1) as *const __m128i);
            let d2 = _mm_loadu_si128(dp.add(x + 2) as *const __m128i);
            let ix = _mm_sub_epi16(s2, s0);
            let iy = _mm_add_epi16(
                _mm_mullo_epi16(_mm_add_epi16(d0, d2), three),
                _mm_mullo_epi16(d1, ten),
            );
            _mm_storeu_si128(op.add(2 * x) as *mut __m128i, _mm_unpacklo_epi16(ix, iy));
            _mm_storeu_si128(
                op.add(2 * x + 8) as *mut __m128i,
                _mm_unpackhi_epi16(ix, iy),
            );
        }
        x += 8;
    }
    x
}

/// `cv::pyrDown(src, dst)` for 8-bit images: `dst` must be ((w + 1) / 2) × ((h + 1) / 2).
pub fn pyr_down(src: &GrayU8, dst: &mut GrayU8) {
    let (w, h) = src.size();
    let (dw, dh) = dst.size();
    assert_eq!(
        (dw, dh),
        (w.div_ceil(2), h.div_ceil(2)),
        "pyr_down: the destination must be half the source (rounded up)"
    );
    // Horizontal pass on every source row at the even columns: ≤ 16·255, fits u16.
    let cols: Vec<[usize; 5]> = (0..dw)
        .map(|x| std::array::from_fn(|k| reflect101(2 * x as isize + k as isize - 2, w)))
        .collect();
    let inner = if w >= 3 { ((w - 3) / 2 + 1).min(dw) } else { 0 };
    let mut rows = vec![0u16; dw * h];
    rows.par_chunks_mut(dw)
        .enumerate()
        .for_each(|(y, out)| pyr_h_row_any(src.row(y), out, &cols, inner));
    dst.data_mut()
        .par_chunks_mut(dw)
        .enumerate()
        .for_each(|(y, out)| {
            let r: [usize; 5] =
                std::array::from_fn(|k| reflect101(2 * y as isize + k as isize - 2, h));
            let row = |k: usize| &rows[r[k] * dw..(r[k] + 1) * dw];
            pyr_v_row_any([row(0), row(1), row(2), row(3), row(4)], out)
        });
}

/// `pyr_down`'s horizontal pass on one source row `s`: `out[x]` = [1 4 6 4 1] at column 2x
/// (≤ 16·255, fits u16); columns 1…inner−1 read `s` directly, the others through `cols`.
#[inline(always)]
fn pyr_h_row(s: &[u8], out: &mut [u16], cols: &[[usize; 5]], inner: usize) {
    let dw = out.len();
    if inner > 1 {
        for (x, o) in out[1..inner].iter_mut().enumerate() {
            let t = &s[2 * x..2 * x + 5];
            *o = t[0] as u16 + 4 * (t[1] as u16 + t[3] as u16) + 6 * t[2] as u16 + t[4] as u16;
        }
    }
    for x in (0..1.min(dw)).chain(inner.max(1)..dw) {
        let c = &cols[x];
        out[x] = s[c[0]] as u16
            + 4 * (s[c[1]] as u16 + s[c[3]] as u16)
            + 6 * s[c[2]] as u16
            + s[c[4]] as u16;
    }
}

/// `pyr_down`'s vertical pass: [1 4 6 4 1] over five horizontal-pass rows, rounded (+128) >> 8.
#[inline(always)]
fn pyr_v_row(r: [&[u16]; 5], out: &mut [u8]) {
    let n = out.len();
    let (r0, r1, r2, r3, r4) = (&r[0][..n], &r[1][..n], &r[2][..n], &r[3][..n], &r[4][..n]);
    for x in 0..n {
        let s = r0[x] as u32 + 4 * (r1[x] as u32 + r3[x] as u32) + 6 * r2[x] as u32 + r4[x] as u32;
        out[x] = ((s + 128) >> 8) as u8;
    }
}

/// OpenCV's `calcScharrDeriv`: the (Ix, Iy) pair of every pixel of `src`, interleaved, written to
/// `dst` with `dst_stride` i16 values between rows (≥ 2·width). Integer, unscaled (a step edge of
/// 1 gives 16); borders reflected.
pub fn scharr_deriv(src: &GrayU8, dst: &mut [i16], dst_stride: usize) {
    let (w, h) = src.size();
    assert!(dst_stride >= 2 * w && dst.len() >= (h - 1) * dst_stride + 2 * w);
    scharr_rows(&ReflectedView { img: src }, dst, dst_stride);
}

/// Rows −1…height and columns −1…width of an image, as the Scharr pair reads them.
trait ExtRows: Sync {
    fn size(&self) -> (usize, usize);
    /// Columns −1…width of row y (−1 ≤ y ≤ height) into `out` (`width + 2` samples), or the
    /// stored slice when there is one.
    fn row_ext<'a>(&'a self, y: isize, out: &'a mut [u8]) -> &'a [u8];
}

impl ExtRows for PaddedView<'_> {
    fn size(&self) -> (usize, usize) {
        (self.width, self.height)
    }
    #[inline(always)]
    fn row_ext<'a>(&'a self, y: isize, _out: &'a mut [u8]) -> &'a [u8] {
        PaddedView::row_ext(self, y)
    }
}

/// A bare image, its border reflected on the fly.
struct ReflectedView<'a> {
    img: &'a GrayU8,
}

impl ExtRows for ReflectedView<'_> {
    fn size(&self) -> (usize, usize) {
        self.img.size()
    }
    #[inline(always)]
    fn row_ext<'a>(&'a self, y: isize, out: &'a mut [u8]) -> &'a [u8] {
        let (w, h) = self.img.size();
        let row = self.img.row(reflect101(y, h));
        out[1..w + 1].copy_from_slice(row);
        out[0] = row[reflect101(-1, w)];
        out[w + 1] = row[reflect101(w as isize, w)];
        out
    }
}

/// The Scharr pair of every row of `src` (see [`scharr_deriv`]).
fn scharr_rows<S: ExtRows>(src: &S, dst: &mut [i16], dst_stride: usize) {
    let (w, h) = src.size();
    dst.par_chunks_mut(dst_stride)
        .take(h)
        .enumerate()
        .for_each_init(
            || (vec![0i16; w + 2], vec![0i16; w + 2], vec![0u8; 3 * (w + 2)]),
            |(smooth, diff, rows), (y, out)| {
                let (ru, rest) = rows.split_at_mut(w + 2);
                let (rm, rd) = rest.split_at_mut(w + 2);
                let y = y as isize;
                let (up, mid, down) = (
                    src.row_ext(y - 1, ru),
                    src.row_ext(y, rm),
                    src.row_ext(y + 1, rd),
                );
                scharr_row_any([up, mid, down], smooth, diff, out)
            },
        );
}

/// The Scharr pair of one row from its rows above, at and below (columns −1…w, `w + 2` samples
/// each), `smooth` and `diff` scratch of `w + 2`, into `out` (2·w values, interleaved).
#[inline(always)]
pub(super) fn scharr_row(r: [&[u8]; 3], smooth: &mut [i16], diff: &mut [i16], out: &mut [i16]) {
    let n = smooth.len();
    let w = n - 2;
    let (up, mid, down) = (&r[0][..n], &r[1][..n], &r[2][..n]);
    let diff = &mut diff[..n];
    for x in 0..n {
        let (a, b, c) = (up[x] as i16, mid[x] as i16, down[x] as i16);
        smooth[x] = 3 * (a + c) + 10 * b;
        diff[x] = c - a;
    }
    let out = &mut out[..2 * w];
    #[cfg(target_arch = "x86_64")]
    // SAFETY: SSE2 is part of the x86-64 baseline.
    let start = unsafe { scharr_h_sse2(smooth, diff, out) };
    #[cfg(not(target_arch = "x86_64"))]
    let start = 0;
    for (x, o) in out.chunks_exact_mut(2).enumerate().skip(start) {
        o[0] = smooth[x + 2] - smooth[x];
        o[1] = 3 * (diff[x] + diff[x + 2]) + 10 * diff[x + 1];
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reflect101_mirrors_about_edge_pixels() {
        let got: Vec<usize> = (-4..9).map(|p| reflect101(p, 5)).collect();
        assert_eq!(got, vec![4, 3, 2, 1, 0, 1, 2, 3, 4, 3, 2, 1, 0]);
        assert_eq!(reflect101(-7, 3), 1);
        assert_eq!(reflect101(5, 1), 0);
    }

    #[test]
    fn pyr_down_of_a_constant_is_constant_and_halves_rounding_up() {
        let src = GrayU8::filled(7, 5, 200);
        let mut dst = GrayU8::new(4, 3);
        pyr_down(&src, &mut dst);
        assert!(dst.data().iter().all(|&v| v == 200));
    }

    #[test]
    fn pyr_down_matches_the_direct_5x5_sum() {
        let src = GrayU8::from_fn(13, 9, |x, y| ((x * 37 + y * 91 + x * y) % 256) as u8);
        let mut dst = GrayU8::new(7, 5);
        pyr_down(&src, &mut dst);
        let k = [1u32, 4, 6, 4, 1];
        for y in 0..5 {
            for x in 0..7 {
                let mut s = 0;
                for (i, ki) in k.iter().enumerate() {
                    for (j, kj) in k.iter().enumerate() {
                        let sx = reflect101(2 * x as isize + j as isize - 2, 13);
                        let sy = reflect101(2 * y as isize + i as isize - 2, 9);
                        s += ki * kj * src.get(sx, sy) as u32;
                    }
                }
                assert_eq!(dst.get(x, y) as u32, (s + 128) >> 8, "({x}, {y})");
            }
        }
    }

    #[test]
    fn scharr_of_a_ramp_is_16_per_grey_level() {
        let src = GrayU8::from_fn(6, 5, |x, _| (10 * x) as u8);
        let mut d = vec![0i16; 2 * 6 * 5];
        scharr_deriv(&src, &mut d, 12);
        // Interior: Ix = 16·2·10 over two pixels = 320, Iy = 0.
        assert_eq!(d[2 * (2 * 6 + 3)], 320);
        assert_eq!(d[2 * (2 * 6 + 3) + 1], 0);
        // Reflected border: x = 0 mirrors x = 1, so Ix = 0 there.
        assert_eq!(d[2 * (2 * 6)], 0);
    }

    /// A rebuilt pyramid — from one of the same size, a larger and a smaller one, each with its
    /// derivatives computed — is bit for bit a fresh build, derivatives included; a failed
    /// rebuild leaves it as it was.
    #[test]
    fn rebuild_in_place_equals_a_fresh_build() {
        let img = |w: usize, h: usize, k: usize| {
            GrayU8::from_fn(w, h, |x, y| ((x * 37 + y * 91 + k * x * y) % 256) as u8)
        };
        let pp = PyramidParams::default();
        let same = |a: &Pyramid, b: &Pyramid| {
            assert_eq!(a.levels().len(), b.levels().len());
            assert_eq!(a.window(), b.window());
            for (la, lb) in a.levels().iter().zip(b.levels()) {
                assert_eq!(
                    (la.width(), la.height(), la.border()),
                    (lb.width(), lb.height(), lb.border())
                );
                assert!(la.padded() == lb.padded());
                assert!(la.deriv() == lb.deriv());
            }
        };
        let mut p = Pyramid::build(&img(300, 200, 1), &pp).unwrap();
        p.levels().iter().for_each(|l| {
            l.deriv();
        });
        for (w, h, k) in [(300, 200, 2), (411, 333, 3), (100, 90, 4), (300, 200, 5)] {
            p.rebuild(&img(w, h, k), &pp).unwrap();
            same(&p, &Pyramid::build(&img(w, h, k), &pp).unwrap());
        }
        assert!(matches!(
            p.rebuild(&GrayU8::new(20, 20), &pp),
            Err(FeatureError::ImageTooSmall { .. })
        ));
        same(&p, &Pyramid::build(&img(300, 200, 5), &pp).unwrap());
    }

    #[test]
    fn build_counts_levels_like_opencv_and_rejects_bad_input() {
        let img = GrayU8::from_fn(200, 120, |x, y| ((x ^ y) & 0xff) as u8);
        let p = Pyramid::build(&img, &PyramidParams::default()).unwrap();
        // 200×120 → 100×60 → 50×30; the next (25×15) is not larger than 24 px.
        assert_eq!(p.levels().len(), 3);
        assert_eq!(p.levels()[2].width(), 50);
        assert_eq!(p.levels()[0].to_image(), img);
        let lvl = &p.levels()[0];
        // Reflected border: pixel (−1, 0) is pixel (1, 0).
        let at = |x: isize, y: isize| {
            let i = (y + 24) as usize * lvl.stride() + (x + 24) as usize;
            lvl.padded()[i]
        };
        assert_eq!(at(-1, 0), img.get(1, 0));
        assert_eq!(at(0, -3), img.get(0, 3));
        assert_eq!(at(199 + 2, 119), img.get(197, 119));
        assert!(matches!(
            Pyramid::build(&GrayU8::new(0, 0), &PyramidParams::default()),
            Err(FeatureError::EmptyImage { .. })
        ));
        assert!(matches!(
            Pyramid::build(&GrayU8::new(24, 100), &PyramidParams::default()),
            Err(FeatureError::ImageTooSmall { .. })
        ));
        let bad = PyramidParams {
            window: 2,
            max_level: 1,
        };
        assert!(matches!(
            Pyramid::build(&img, &bad),
            Err(FeatureError::InvalidParams { .. })
        ));
    }
}
