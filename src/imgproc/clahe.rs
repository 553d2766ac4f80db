//! Contrast-limited adaptive histogram equalisation (CLAHE), bit-exact with OpenCV 4.6's
//! `cv::createCLAHE(clipLimit, tileGridSize)->apply` (its CPU path,
//! `modules/imgproc/src/clahe.cpp`; SPECS §4), for 8-bit and 16-bit images.
//!
//! # Algorithm (as OpenCV does it)
//! 1. **Tiles.** The image is cut into `tiles_x × tiles_y` tiles. Unless *both* sizes divide by
//!    the grid, OpenCV first pads the bottom and right by `tiles − size % tiles` samples with
//!    `BORDER_REFLECT_101` (so a size that divides still gets a full extra tile; a 1-sample side
//!    repeats its sample), and the tile size is the padded size over the grid. Histograms come from
//!    the padded image; the output covers the original pixels only. vistir reads the reflected
//!    samples in place instead of building the padded copy.
//! 2. **Histogram and clip.** 256 bins for 8-bit, 65536 for 16-bit. If `clip_limit > 0`, each bin
//!    is clipped at `clip = max(1, (int)(clip_limit · tile_area / bins))`; the clipped excess is
//!    added `excess / bins` to every bin, and the remainder one by one to bins
//!    `0, step, 2·step, …` with `step = max(bins / remainder, 1)`.
//! 3. **LUT.** `lut[i] = saturate(round(cumsum[i] · s))` with `s = (bins − 1) / tile_area` in
//!    `f32`, rounding half to even (`cvRound`).
//! 4. **Interpolation**, in `f32`: per column `tf = x · (1/tile_w) − 0.5`, `t1 = ⌊tf⌋`,
//!    `xa = tf − t1`, `xa1 = 1 − xa`, then `t1 ≥ 0`, `t2 = min(t1 + 1, tiles_x − 1)`; rows alike;
//!    `res = (L[ty1][tx1]·xa1 + L[ty1][tx2]·xa)·ya1 + (L[ty2][tx1]·xa1 + L[ty2][tx2]·xa)·ya`,
//!    rounded half to even and saturated. Bit-exactness needs exactly this operation order and no
//!    fused multiply-add: vistir never uses `mul_add`, and Rust does not contract `a·b + c`.
//!
//! OpenCV corner cases reproduced (each checked against OpenCV): `clip_limit ≤ 0` or NaN means
//! no clipping; any positive limit clips at least at 1 (so a 1×1 image, or a tiny limit, still
//! "clips" at 1); a limit so large that `clip_limit · tile_area / bins ≥ 2³¹` overflows OpenCV's
//! `static_cast<int>` to `INT_MIN` on x86-64, which then becomes a clip of **1** — the strongest
//! clipping, not none; 16-bit images use 65536 bins, so the clip `⌊limit · area / 65536⌋` is
//! usually 1 for small tiles.
//!
//! # Performance
//! Single-threaded, no allocation per pixel. The LUT stage uses four partial histograms (8-bit)
//! so equal neighbours do not serialise the increments. The 8-bit interpolation precomputes the
//! per-column weights (as OpenCV does) and, for each band of rows sharing `(ty1, ty2)`, a table
//! giving every segment of columns sharing `(tx1, tx2)` the four LUT values of each sample value
//! as one `[f32; 4]`; a pixel is then one 16-byte load, and four pixels are computed at once with
//! SSE2 (the x86-64 baseline, no runtime dispatch; other targets use the scalar loop, which is
//! tested equal). Rounding uses the `1.5·2²³` trick rather than `rintf`, which the baseline
//! target would call as a library function. Bench (`benches/clahe.rs`, 1024×1024 blurred noise,
//! clip 2, 8×8, both libraries in the same process, medians of 20 samples on 2 cores shared with
//! other jobs, load average ≈ 3): vistir 1.30 ms; OpenCV 4.6 4.32 ms on 1 thread (3.3×) and
//! 3.45 ms on 2 threads. Under the lighter load of an earlier run, OpenCV on 1 thread took ≈ 3.1 ms
//! (SPECS §12: 3.40 ms) against vistir's ≈ 1.3–1.45 ms, i.e. 2.1–2.9×.
//!
//! # Parity measured
//! `tests/clahe_opencv.rs` (feature `oracle-opencv`): 600 random 8-bit cases (1×1 to 300×300,
//! grids 1–16 each way, clip ≤ 0 / 1e-3 / 1 / 2 / 40 / 1e9 / 1e300 / ∞ / random, noise, ramps,
//! constant, dark-with-blob and narrow-band content) and 150 random 16-bit cases up to 160×160:
//! **0 differing pixels**.

use super::image::{Gray, GrayU8, GrayU16, ImageError};

/// Parameters of [`clahe_u8`] and [`clahe_u16`], with OpenCV's meaning and defaults.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ClaheParams {
    /// Contrast limit, as a multiple of the mean bin count of a tile's histogram (dimensionless):
    /// each bin is clipped at `max(1, ⌊clip_limit · tile_area / bins⌋)` samples (bins = 256 for
    /// 8-bit, 65536 for 16-bit). `≤ 0` (or NaN) disables clipping (plain adaptive equalisation).
    pub clip_limit: f64,
    /// Number of tiles across (columns of the tile grid), ≥ 1.
    pub tiles_x: usize,
    /// Number of tiles down (rows of the tile grid), ≥ 1.
    pub tiles_y: usize,
}

impl Default for ClaheParams {
    /// OpenCV's defaults: `createCLAHE(40.0, Size(8, 8))`.
    fn default() -> Self {
        Self {
            clip_limit: 40.0,
            tiles_x: 8,
            tiles_y: 8,
        }
    }
}

/// CLAHE of an 8-bit image into `dst` (resized to `src`'s size if needed), bit-exact with
/// OpenCV 4.6.
///
/// Errors: [`ImageError::Empty`] for an empty `src`; [`ImageError::Invalid`] for a grid with 0
/// tiles either way, or one too large for OpenCV's `int` arithmetic.
pub fn clahe_u8(src: &GrayU8, params: &ClaheParams, dst: &mut GrayU8) -> Result<(), ImageError> {
    clahe_impl(src, params, dst, interpolate_u8)
}

/// CLAHE of a 16-bit image into `dst` (resized to `src`'s size if needed): 65536 bins per tile,
/// as OpenCV does for `CV_16UC1`. Errors as [`clahe_u8`].
pub fn clahe_u16(src: &GrayU16, params: &ClaheParams, dst: &mut GrayU16) -> Result<(), ImageError> {
    clahe_impl(src, params, dst, interpolate::<u16>)
}

/// The sample types OpenCV's CLAHE accepts.
trait Sample: Copy + Default {
    /// Histogram bins (OpenCV's `histSize`).
    const BINS: usize;
    /// The largest sample value, `BINS − 1`.
    const MAX: i32;
    fn bin(self) -> usize;
    fn from_i32_saturating(v: i32) -> Self;
    /// Exact (both types fit in an `f32` mantissa), as C++'s integer promotion in OpenCV.
    fn to_f32(self) -> f32;
    /// How many partial histograms [`Sample::count`] spreads its counts over.
    const HIST_LANES: usize;
    /// Counts `values` into `lanes` (`HIST_LANES` histograms of `BINS` bins, back to back).
    fn count(values: &[Self], lanes: &mut [u32]);
}

impl Sample for u8 {
    const BINS: usize = 256;
    const MAX: i32 = 255;
    #[inline(always)]
    fn bin(self) -> usize {
        self as usize
    }
    #[inline(always)]
    fn from_i32_saturating(v: i32) -> Self {
        v.clamp(0, 255) as u8
    }
    #[inline(always)]
    fn to_f32(self) -> f32 {
        f32::from(self)
    }
    const HIST_LANES: usize = 4;
    /// Four partial histograms, so that runs of equal neighbours (smooth images) do not make
    /// every increment wait for the previous one.
    #[inline]
    fn count(values: &[u8], lanes: &mut [u32]) {
        if let ([h0, h1, h2, h3], []) = lanes.as_chunks_mut::<256>() {
            let quads = values.chunks_exact(4);
            for &v in quads.remainder() {
                h0[usize::from(v)] += 1;
            }
            for q in quads {
                h0[usize::from(q[0])] += 1;
                h1[usize::from(q[1])] += 1;
                h2[usize::from(q[2])] += 1;
                h3[usize::from(q[3])] += 1;
            }
        }
    }
}

impl Sample for u16 {
    const BINS: usize = 65536;
    const MAX: i32 = 65535;
    #[inline(always)]
    fn bin(self) -> usize {
        self as usize
    }
    #[inline(always)]
    fn from_i32_saturating(v: i32) -> Self {
        v.clamp(0, 65535) as u16
    }
    #[inline(always)]
    fn to_f32(self) -> f32 {
        f32::from(self)
    }
    const HIST_LANES: usize = 1;
    #[inline]
    fn count(values: &[u16], lanes: &mut [u32]) {
        for &v in values {
            lanes[usize::from(v)] += 1;
        }
    }
}

/// `cvRound(v)` (round half to even, the SSE2 `cvtss2si` default) for `|v| < 2²²`, which covers
/// every value CLAHE rounds (`0 ≤ v ≤ 65535·(1 + ε)`). Adding `1.5·2²³` leaves a float whose unit
/// in the last place is 1, so the addition itself rounds half to even, and the integer sits in the
/// low mantissa bits. Portable, and no `rintf` library call on the baseline x86-64 target.
#[inline(always)]
fn round_half_even(v: f32) -> i32 {
    const MAGIC: f32 = 12_582_912.0; // 1.5 · 2²³
    const MAGIC_BITS: i32 = 0x4B40_0000;
    (v + MAGIC).to_bits() as i32 - MAGIC_BITS
}

/// OpenCV's `borderInterpolate(p, len, BORDER_REFLECT_101)` for `p ≥ len` (the bottom/right
/// padding): reflects about the last sample, bouncing as often as needed; `len == 1` repeats it.
fn reflect_101(p: usize, len: usize) -> usize {
    if len == 1 {
        return 0;
    }
    let len = len as i64;
    let mut p = p as i64;
    while p < 0 || p >= len {
        p = if p < 0 { -p } else { 2 * len - 2 - p };
    }
    p as usize
}

/// Where the tiles lie: OpenCV pads the image at the bottom and right (REFLECT_101) unless both
/// sizes divide by the grid, and then by `tiles − size % tiles` in each direction (a full tile
/// where that size divides).
struct Grid {
    tiles_x: usize,
    tiles_y: usize,
    tile_w: usize,
    tile_h: usize,
}

impl Grid {
    fn new(width: usize, height: usize, params: &ClaheParams) -> Result<Self, ImageError> {
        let invalid = |reason: String| ImageError::Invalid {
            what: "clahe".into(),
            reason,
        };
        let (tiles_x, tiles_y) = (params.tiles_x, params.tiles_y);
        if tiles_x == 0 || tiles_y == 0 {
            return Err(invalid(format!(
                "the tile grid must be at least 1×1, got {tiles_x}×{tiles_y}"
            )));
        }
        let (padded_w, padded_h) =
            if width.is_multiple_of(tiles_x) && height.is_multiple_of(tiles_y) {
                (width, height)
            } else {
                (
                    width + (tiles_x - width % tiles_x),
                    height + (tiles_y - height % tiles_y),
                )
            };
        let (tile_w, tile_h) = (padded_w / tiles_x, padded_h / tiles_y);
        // OpenCV keeps the tile area and the histogram counts in `int`, the grid in `int`.
        let fits = tile_w
            .checked_mul(tile_h)
            .is_some_and(|a| a <= i32::MAX as usize)
            && tiles_x <= i32::MAX as usize
            && tiles_y <= i32::MAX as usize
            && tiles_x
                .checked_mul(tiles_y)
                .and_then(|n| n.checked_mul(65536))
                .is_some();
        if !fits {
            return Err(invalid(format!(
                "a {tiles_x}×{tiles_y} grid on a {width}×{height} image is too large"
            )));
        }
        Ok(Self {
            tiles_x,
            tiles_y,
            tile_w,
            tile_h,
        })
    }

    fn tile_area(&self) -> usize {
        self.tile_w * self.tile_h
    }
}

/// OpenCV's per-bin clip: `max(1, (int)(clipLimit · tileArea / bins))` if `clipLimit > 0`, else
/// no clipping (`None`). The C++ `static_cast<int>` of a value ≥ 2³¹ is undefined; on x86-64 it
/// gives `INT_MIN` (`cvttsd2si`), so a huge clip limit ends up as a clip of 1, and so it does here.
fn bin_clip(clip_limit: f64, tile_area: usize, bins: usize) -> Option<u32> {
    if clip_limit > 0.0 {
        let c = clip_limit * tile_area as f64 / bins as f64;
        let c = if c < 2_147_483_648.0 {
            c as i32
        } else {
            i32::MIN
        };
        Some(c.max(1) as u32)
    } else {
        None
    }
}

/// The interpolation stage: source, grid, the tiles' LUTs, destination (of the source's size).
type Interpolation<T> = fn(&Gray<T>, &Grid, &[T], &mut Gray<T>);

fn clahe_impl<T: Sample>(
    src: &Gray<T>,
    params: &ClaheParams,
    dst: &mut Gray<T>,
    interpolation: Interpolation<T>,
) -> Result<(), ImageError> {
    src.check_not_empty("clahe source")?;
    let (width, height) = src.size();
    let grid = Grid::new(width, height, params)?;
    let lut = tile_luts(src, &grid, params.clip_limit);
    if dst.size() != src.size() {
        *dst = Gray::new(width, height);
    }
    interpolation(src, &grid, &lut, dst);
    Ok(())
}

/// One LUT of `BINS` entries per tile, tiles row-major (OpenCV's `lut_`).
#[inline(never)]
fn tile_luts<T: Sample>(src: &Gray<T>, grid: &Grid, clip_limit: f64) -> Vec<T> {
    let (width, height) = src.size();
    let bins = T::BINS;
    let area = grid.tile_area();
    let clip = bin_clip(clip_limit, area, bins);
    let lut_scale = T::MAX as f32 / area as f32;
    // Source column of each padded column past the right edge.
    let padded_w = grid.tile_w * grid.tiles_x;
    let right: Vec<usize> = (width..padded_w).map(|x| reflect_101(x, width)).collect();
    let mut lut = vec![T::default(); grid.tiles_x * grid.tiles_y * bins];
    let mut lanes = vec![0u32; T::HIST_LANES * bins];
    for (k, tile_lut) in lut.chunks_exact_mut(bins).enumerate() {
        let (ty, tx) = (k / grid.tiles_x, k % grid.tiles_x);
        lanes.fill(0);
        let (x0, x1) = (tx * grid.tile_w, (tx + 1) * grid.tile_w);
        for yy in ty * grid.tile_h..(ty + 1) * grid.tile_h {
            let row = src.row(if yy < height {
                yy
            } else {
                reflect_101(yy, height)
            });
            if x0 < width {
                T::count(&row[x0..x1.min(width)], &mut lanes);
            }
            for &sx in &right[x0.max(width) - width..x1.max(width) - width] {
                lanes[row[sx].bin()] += 1;
            }
        }
        let (hist, others) = lanes.split_at_mut(bins);
        for lane in others.chunks_exact(bins) {
            for (h, &c) in hist.iter_mut().zip(lane) {
                *h += c;
            }
        }
        if let Some(clip) = clip {
            clip_and_redistribute(hist, clip);
        }
        let mut sum = 0u32;
        for (l, &h) in tile_lut.iter_mut().zip(hist.iter()) {
            sum += h;
            *l = T::from_i32_saturating(round_half_even(sum as f32 * lut_scale));
        }
    }
    lut
}

/// OpenCV's clip and redistribution: clip every bin at `clip`, add the excess evenly to all bins,
/// and the remainder one by one to every `max(bins / residual, 1)`-th bin from bin 0.
fn clip_and_redistribute(hist: &mut [u32], clip: u32) {
    let bins = hist.len() as u32;
    let mut clipped = 0u32;
    for h in hist.iter_mut() {
        if *h > clip {
            clipped += *h - clip;
            *h = clip;
        }
    }
    let batch = clipped / bins;
    let mut residual = clipped - batch * bins;
    for h in hist.iter_mut() {
        *h += batch;
    }
    if let Some(step) = bins.checked_div(residual) {
        let step = step.max(1) as usize;
        let mut i = 0;
        while i < hist.len() && residual > 0 {
            hist[i] += 1;
            i += step;
            residual -= 1;
        }
    }
}

/// A run of columns that interpolate between the same two tile columns.
struct Segment {
    start: usize,
    end: usize,
    tx1: usize,
    tx2: usize,
}

/// OpenCV's `tf = i · (1/tile) − 0.5`, `t1 = ⌊tf⌋`, `a = tf − t1`, `a1 = 1 − a`, then
/// `t1 ≥ 0`, `t2 = min(t1 + 1, tiles − 1)` (the weights come from the unclamped `t1`).
#[inline]
fn tile_weights(i: usize, inv_tile: f32, tiles: usize) -> (usize, usize, f32, f32) {
    let tf = i as f32 * inv_tile - 0.5;
    let t1 = tf.floor();
    let a = tf - t1;
    let t1 = t1 as i64;
    let t2 = (t1 + 1).min(tiles as i64 - 1);
    (t1.max(0) as usize, t2.max(0) as usize, a, 1.0 - a)
}

/// The per-column part of the interpolation, computed once per image as OpenCV does
/// (`ind1_p`, `ind2_p`, `xa_p`, `xa1_p`), with the columns grouped into [`Segment`]s.
struct Columns {
    /// `(xa1, xa)` of each column.
    weights: Vec<(f32, f32)>,
    segments: Vec<Segment>,
}

impl Columns {
    fn new(width: usize, grid: &Grid) -> Self {
        let inv_tw = 1.0f32 / grid.tile_w as f32;
        let mut weights = Vec::with_capacity(width);
        let mut segments: Vec<Segment> = Vec::new();
        for x in 0..width {
            let (tx1, tx2, a, a1) = tile_weights(x, inv_tw, grid.tiles_x);
            weights.push((a1, a));
            match segments.last_mut() {
                Some(s) if s.tx1 == tx1 && s.tx2 == tx2 => s.end = x + 1,
                _ => segments.push(Segment {
                    start: x,
                    end: x + 1,
                    tx1,
                    tx2,
                }),
            }
        }
        Self { weights, segments }
    }
}

/// The bilinear interpolation between the four nearest tiles' LUTs, straight from OpenCV's
/// `CLAHE_Interpolation_Body` (used for 16-bit, and as the reference of the 8-bit kernel).
#[inline(never)]
fn interpolate<T: Sample>(src: &Gray<T>, grid: &Grid, lut: &[T], dst: &mut Gray<T>) {
    let (width, height) = src.size();
    let bins = T::BINS;
    let inv_th = 1.0f32 / grid.tile_h as f32;
    let columns = Columns::new(width, grid);
    let plane = grid.tiles_x * bins;
    for y in 0..height {
        let (ty1, ty2, ya, ya1) = tile_weights(y, inv_th, grid.tiles_y);
        let plane1 = &lut[ty1 * plane..(ty1 + 1) * plane];
        let plane2 = &lut[ty2 * plane..(ty2 + 1) * plane];
        let src_row = src.row(y);
        let dst_row = dst.row_mut(y);
        for s in &columns.segments {
            let l11 = &plane1[s.tx1 * bins..][..bins];
            let l12 = &plane1[s.tx2 * bins..][..bins];
            let l21 = &plane2[s.tx1 * bins..][..bins];
            let l22 = &plane2[s.tx2 * bins..][..bins];
            let pixels = src_row[s.start..s.end]
                .iter()
                .zip(&mut dst_row[s.start..s.end])
                .zip(&columns.weights[s.start..s.end]);
            for ((&v, d), &(a1, a)) in pixels {
                let i = v.bin();
                let (v11, v12) = (l11[i].to_f32(), l12[i].to_f32());
                let (v21, v22) = (l21[i].to_f32(), l22[i].to_f32());
                let res = (v11 * a1 + v12 * a) * ya1 + (v21 * a1 + v22 * a) * ya;
                *d = T::from_i32_saturating(round_half_even(res));
            }
        }
    }
}

/// For one band of rows (one `(ty1, ty2)` pair) and one column segment `(tx1, tx2)`: the four
/// LUT values of every sample value, as `[L[ty1][tx1], L[ty1][tx2], L[ty2][tx1], L[ty2][tx2]]`,
/// so that a pixel needs one 16-byte load instead of four gathers and conversions.
type BandEntries = [[f32; 4]; 256];

/// The 8-bit interpolation: the same arithmetic as [`interpolate`], in the same order, but reading
/// a per-band table of [`BandEntries`] (rebuilt when the row band changes, `tiles_y + 1` times)
/// and, on x86-64, computing four pixels at a time with SSE2 (the baseline, so no dispatch).
#[inline(never)]
fn interpolate_u8(src: &GrayU8, grid: &Grid, lut: &[u8], dst: &mut GrayU8) {
    let (width, height) = src.size();
    let inv_th = 1.0f32 / grid.tile_h as f32;
    let columns = Columns::new(width, grid);
    let weights: Vec<[f32; 4]> = columns
        .weights
        .iter()
        .map(|&(a1, a)| [a1, a, a1, a])
        .collect();
    let mut table: Vec<BandEntries> = vec![[[0.0; 4]; 256]; columns.segments.len()];
    let plane = grid.tiles_x * 256;
    let mut band = None;
    for y in 0..height {
        let (ty1, ty2, ya, ya1) = tile_weights(y, inv_th, grid.tiles_y);
        if band != Some((ty1, ty2)) {
            band = Some((ty1, ty2));
            let plane1 = &lut[ty1 * plane..(ty1 + 1) * plane];
            let plane2 = &lut[ty2 * plane..(ty2 + 1) * plane];
            for (entries, s) in table.iter_mut().zip(&columns.segments) {
                let l11 = &plane1[s.tx1 * 256..][..256];
                let l12 = &plane1[s.tx2 * 256..][..256];
                let l21 = &plane2[s.tx1 * 256..][..256];
                let l22 = &plane2[s.tx2 * 256..][..256];
                for (v, e) in entries.iter_mut().enumerate() {
                    *e = [l11[v], l12[v], l21[v], l22[v]].map(f32::from);
                }
            }
        }
        let (src_row, dst_row) = (src.row(y), dst.row_mut(y));
        for (entries, s) in table.iter().zip(&columns.segments) {
            let run = SegmentU8 {
                entries,
                weights: &weights[s.start..s.end],
                ya,
                ya1,
            };
            run.run(&src_row[s.start..s.end], &mut dst_row[s.start..s.end]);
        }
    }
}

/// One segment of one row in [`interpolate_u8`]: its band entries, the per-column weights
/// `[xa1, xa, xa1, xa]`, and the row's `ya`, `ya1`.
struct SegmentU8<'a> {
    entries: &'a BandEntries,
    weights: &'a [[f32; 4]],
    ya: f32,
    ya1: f32,
}

impl SegmentU8<'_> {
    fn run(&self, src: &[u8], dst: &mut [u8]) {
        // SAFETY: SSE2 is part of the x86-64 baseline, so every x86-64 CPU has it (the cfg checks
        // that the build did not turn it off).
        #[cfg(all(target_arch = "x86_64", target_feature = "sse2"))]
        let done = unsafe { self.run_sse2(src, dst) };
        #[cfg(not(all(target_arch = "x86_64", target_feature = "sse2")))]
        let done = 0;
        self.run_scalar(done, src, dst);
    }

    /// `(e11·xa1 + e12·xa)·ya1 + (e21·xa1 + e22·xa)·ya`, rounded half to even and saturated:
    /// OpenCV's expression, operation for operation.
    fn run_scalar(&self, from: usize, src: &[u8], dst: &mut [u8]) {
        let pixels = src.iter().zip(dst.iter_mut()).zip(self.weights).skip(from);
        for ((&v, d), w) in pixels {
            let e = &self.entries[usize::from(v)];
            let t1 = e[0] * w[0] + e[1] * w[1];
            let t2 = e[2] * w[2] + e[3] * w[3];
            *d = round_half_even(t1 * self.ya1 + t2 * self.ya).clamp(0, 255) as u8;
        }
    }

    /// The same expression for four pixels A–D at once, returning how many pixels it did. Each
    /// lane operation is one IEEE single-precision operation, as in the scalar code: the products
    /// `e·w` per pixel, then the even + odd lanes of two pixels give `t1`, `t2` of both (an
    /// addition is commutative, so only the grouping matters, and it is OpenCV's), then `·ya1`,
    /// `·ya`, and the even + odd lanes again give the four results.
    #[cfg(all(target_arch = "x86_64", target_feature = "sse2"))]
    #[target_feature(enable = "sse2")]
    fn run_sse2(&self, src: &[u8], dst: &mut [u8]) -> usize {
        use std::arch::x86_64::{
            __m128, _mm_add_ps, _mm_castps_si128, _mm_cvtsi128_si32, _mm_mul_ps, _mm_packs_epi32,
            _mm_packus_epi16, _mm_set_ps, _mm_set1_epi32, _mm_set1_ps, _mm_shuffle_ps,
            _mm_sub_epi32,
        };
        const EVENS: i32 = 0b10_00_10_00; // [a0, a2, b0, b2]
        const ODDS: i32 = 0b11_01_11_01; // [a1, a3, b1, b3]
        let load = |q: &[f32; 4]| -> __m128 { _mm_set_ps(q[3], q[2], q[1], q[0]) };
        let y_weights = _mm_set_ps(self.ya, self.ya1, self.ya, self.ya1);
        let magic = _mm_set1_ps(12_582_912.0);
        let magic_bits = _mm_set1_epi32(0x4B40_0000);
        let quads = src
            .chunks_exact(4)
            .zip(dst.chunks_exact_mut(4))
            .zip(self.weights.chunks_exact(4));
        let mut done = 0;
        for ((s, d), w) in quads {
            let product = |i: usize| {
                let e = &self.entries[usize::from(s[i])];
                _mm_mul_ps(load(e), load(&w[i]))
            };
            let (pa, pb, pc, pd) = (product(0), product(1), product(2), product(3));
            let t_ab = _mm_add_ps(
                _mm_shuffle_ps::<EVENS>(pa, pb),
                _mm_shuffle_ps::<ODDS>(pa, pb),
            );
            let t_cd = _mm_add_ps(
                _mm_shuffle_ps::<EVENS>(pc, pd),
                _mm_shuffle_ps::<ODDS>(pc, pd),
            );
            let q_ab = _mm_mul_ps(t_ab, y_weights);
            let q_cd = _mm_mul_ps(t_cd, y_weights);
            let res = _mm_add_ps(
                _mm_shuffle_ps::<EVENS>(q_ab, q_cd),
                _mm_shuffle_ps::<ODDS>(q_ab, q_cd),
            );
            // round_half_even on each lane, then saturate to 0..=255 through the packs.
            let rounded = _mm_sub_epi32(_mm_castps_si128(_mm_add_ps(res, magic)), magic_bits);
            let words = _mm_packs_epi32(rounded, rounded);
            let bytes = _mm_cvtsi128_si32(_mm_packus_epi16(words, words));
            d.copy_from_slice(&bytes.to_le_bytes());
            done += 4;
        }
        done
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    fn run_u8(width: usize, height: usize, data: Vec<u8>, params: &ClaheParams) -> GrayU8 {
        let src = GrayU8::from_vec(width, height, data, "test").expect("sized");
        let mut dst = GrayU8::new(0, 0);
        clahe_u8(&src, params, &mut dst).expect("valid input");
        dst
    }

    #[test]
    fn round_half_even_matches_cv_round() {
        for (v, r) in [
            (0.5f32, 0),
            (1.5, 2),
            (2.5, 2),
            (254.5, 254),
            (255.49, 255),
            (0.49999997, 0),
            (3.0, 3),
        ] {
            assert_eq!(round_half_even(v), r, "{v}");
        }
        for i in 0..200_000 {
            let v = i as f32 * 0.3337;
            assert_eq!(round_half_even(v), v.round_ties_even() as i32, "{v}");
        }
    }

    /// Without clipping a constant tile maps its value to 255. With OpenCV's default clip 40 on
    /// 8×8 tiles of 64 pixels, the clip is ⌊40·64/256⌋ = 10: bin 100 keeps 10, the 54 clipped
    /// samples go one each to bins 0, 4, …, 212 (step ⌊256/54⌋ = 4), so the cumulative count at
    /// 100 is 26 + 10 = 36 and every pixel becomes round(36·255/64 = 143.44) = 143.
    #[test]
    fn constant_image_maps_to_the_clipped_cumulative_count() {
        let unclipped = ClaheParams {
            clip_limit: 0.0,
            ..ClaheParams::default()
        };
        assert!(
            run_u8(64, 64, vec![100; 64 * 64], &unclipped)
                .data()
                .iter()
                .all(|&v| v == 255)
        );
        let clipped = run_u8(64, 64, vec![100; 64 * 64], &ClaheParams::default());
        assert!(
            clipped.data().iter().all(|&v| v == 143),
            "{:?}",
            &clipped.data()[..8]
        );
        // 1×1 (padded to the 8×8 grid by repetition): a clip of max(1, 0) = 1 changes nothing.
        assert_eq!(
            run_u8(1, 1, vec![7], &ClaheParams::default()).data(),
            &[255]
        );
    }

    /// 4×1 image, 2×1 grid, no clipping, worked by hand. Left tile {10, 20}: LUT 0 below 10,
    /// round(127.5) = 128 from 10, 255 from 20; right tile {30, 40} likewise from 30 and 40.
    /// Columns: x = 0 sits left of the first centre (left LUT only), x = 1 on it (weight 0 on the
    /// right), x = 2 halfway ((255 + 128)/2 = 191.5 → 192), x = 3 on the last centre.
    #[test]
    fn hand_checked_two_tiles() {
        let params = ClaheParams {
            clip_limit: 0.0,
            tiles_x: 2,
            tiles_y: 1,
        };
        assert_eq!(
            run_u8(4, 1, vec![10, 20, 30, 40], &params).data(),
            &[128, 255, 192, 255]
        );
        // LUT rounding is half to even: one 0 among 101 others gives 1·255/102 = 2.5 → 2.
        let mut data = vec![200u8; 102];
        data[5] = 0;
        let params = ClaheParams {
            clip_limit: 0.0,
            tiles_x: 1,
            tiles_y: 1,
        };
        let out = run_u8(102, 1, data, &params);
        assert_eq!((out.data()[5], out.data()[0]), (2, 255));
    }

    #[test]
    fn empty_images_and_empty_grids_are_errors() {
        let mut dst = GrayU8::new(0, 0);
        let empty = GrayU8::new(0, 5);
        assert!(matches!(
            clahe_u8(&empty, &ClaheParams::default(), &mut dst),
            Err(ImageError::Empty { .. })
        ));
        let src = GrayU8::new(4, 4);
        for (tiles_x, tiles_y) in [(0, 8), (8, 0), (0, 0)] {
            let params = ClaheParams {
                tiles_x,
                tiles_y,
                ..ClaheParams::default()
            };
            assert!(matches!(
                clahe_u8(&src, &params, &mut dst),
                Err(ImageError::Invalid { .. })
            ));
            let mut dst16 = GrayU16::new(0, 0);
            let params16 = params.clone();
            assert!(clahe_u16(&GrayU16::new(4, 4), &params16, &mut dst16).is_err());
        }
        assert!(
            clahe_u16(
                &GrayU16::new(3, 0),
                &ClaheParams::default(),
                &mut GrayU16::new(0, 0)
            )
            .is_err()
        );
    }

    /// OpenCV's `static_cast<int>` of a clip past `int` gives `INT_MIN`, hence a clip of 1.
    #[test]
    fn clip_follows_opencv_including_overflow() {
        assert_eq!(bin_clip(40.0, 64, 256), Some(10));
        assert_eq!(bin_clip(1e-3, 64, 256), Some(1));
        assert_eq!(bin_clip(0.0, 64, 256), None);
        assert_eq!(bin_clip(-3.0, 64, 256), None);
        assert_eq!(bin_clip(f64::NAN, 64, 256), None);
        assert_eq!(bin_clip(1e12, 64, 256), Some(1));
        assert_eq!(bin_clip(f64::INFINITY, 64, 256), Some(1));
        assert_eq!(bin_clip(40.0, 16384, 65536), Some(10));
    }

    /// The 8-bit kernel (band table, SSE2 on x86-64) equals the straight transcription of
    /// OpenCV's loop, and its SIMD part equals its scalar part, on random images and grids.
    #[test]
    fn u8_kernel_equals_the_reference_interpolation() {
        let mut rng = ChaCha8Rng::seed_from_u64(11);
        for _ in 0..60 {
            let (width, height) = (rng.random_range(1..120), rng.random_range(1..120));
            let params = ClaheParams {
                clip_limit: rng.random_range(0.0..8.0),
                tiles_x: rng.random_range(1..12),
                tiles_y: rng.random_range(1..12),
            };
            let data = (0..width * height).map(|_| rng.random()).collect();
            let src = GrayU8::from_vec(width, height, data, "test").expect("sized");
            let grid = Grid::new(width, height, &params).expect("valid grid");
            let lut = tile_luts(&src, &grid, params.clip_limit);
            let (mut fast, mut reference) =
                (GrayU8::new(width, height), GrayU8::new(width, height));
            interpolate_u8(&src, &grid, &lut, &mut fast);
            interpolate(&src, &grid, &lut, &mut reference);
            assert_eq!(fast, reference, "{width}×{height} {params:?}");
        }
        let entries: BandEntries =
            std::array::from_fn(|v| [0, 1, 2, 3].map(|k| ((v * 7 + k * 61) % 256) as f32));
        let weights: Vec<[f32; 4]> = (0..67)
            .map(|_| {
                let a: f32 = rng.random();
                [1.0 - a, a, 1.0 - a, a]
            })
            .collect();
        let src: Vec<u8> = (0..67).map(|_| rng.random()).collect();
        let run = SegmentU8 {
            entries: &entries,
            weights: &weights,
            ya: 0.3,
            ya1: 0.7,
        };
        let (mut both, mut scalar) = (vec![0; 67], vec![0; 67]);
        run.run(&src, &mut both);
        run.run_scalar(0, &src, &mut scalar);
        assert_eq!(both, scalar);
    }

    #[test]
    fn params_default_and_serde() {
        assert_eq!(
            ClaheParams::default(),
            ClaheParams {
                clip_limit: 40.0,
                tiles_x: 8,
                tiles_y: 8
            }
        );
        let p: ClaheParams =
            serde_json::from_str(r#"{"clip_limit": 2.5, "tiles_x": 3, "tiles_y": 5}"#)
                .expect("parses");
        assert_eq!(
            p,
            ClaheParams {
                clip_limit: 2.5,
                tiles_x: 3,
                tiles_y: 5
            }
        );
        assert!(
            serde_json::from_str::<ClaheParams>(
                r#"{"clip_limit": 2, "tiles_x": 3, "tiles_y": 5, "x": 1}"#
            )
            .is_err()
        );
    }
}
