//! Pyramidal Lucas–Kanade tracking, as OpenCV 4.6's `cv::calcOpticalFlowPyrLK`
//! (modules/video/src/lkpyramid.cpp, `LKTrackerInvoker`), plus a forward–backward check and the
//! gyro-predicted initial flow Kimera-VIO feeds it.
//!
//! Per point, from the coarsest level L down to 0 (Bouguet's scheme, OpenCV's arithmetic):
//! * the point at level l is `p · 2⁻ˡ`; the guess starts at the initial flow (or the point) at
//!   level L and is doubled on the way down;
//! * the template is the `window × window` patch whose top-left is `p − (window − 1)/2`, read
//!   bilinearly with 14-bit integer weights (`W_BITS = 14`, each rounded, the fourth the rest of
//!   2¹⁴): intensities kept ×32 (`>> 9`), Scharr derivatives (see [`super::pyramid`]) `>> 14`;
//! * G = Σ [Ix² IxIy; IxIy Iy²] in `f32` (OpenCV's SSE lane order: four partial sums combined as
//!   (l₀ + l₂) + (l₁ + l₃), the pixels past the last multiple of 8 summed apart), scaled by 2⁻²⁰;
//!   the point is dropped at level 0 if the smaller eigenvalue of G / window² falls below
//!   `min_eig_threshold` or det G < `f32::EPSILON`;
//! * each iteration solves G δ = −Σ It ∇I for the bilinearly sampled next image, stops when
//!   |δ|² ≤ ε², or — when δ undoes most of the previous step (both components of δ + δ_prev
//!   under 0.01 px) — takes half of δ back and stops (the oscillation check);
//! * a window leaving the padded image (top-left before −window or past the last pixel) ends the
//!   point, dropped at level 0; the error is the mean absolute difference of the final patches
//!   in grey levels (OpenCV's `err` without `OPTFLOW_LK_GET_MIN_EIGENVALS`).
//!
//! The parameters default to Kimera-VIO's (params/Euroc/FrontendParams.yaml): `klt_win_size: 24`,
//! `klt_max_level: 4` (OpenCV's `maxLevel`, so five levels 0…4), `klt_max_iter: 30`,
//! `klt_eps: 0.1`, `cv::OPTFLOW_USE_INITIAL_FLOW` with the prediction of
//! `RotationalOpticalFlowPredictor` ([`predict_from_rotation`]), and OpenCV's default
//! `minEigThreshold` 1e-4 (Tracker.cpp passes none).
//!
//! Agreement with OpenCV 4.6 (`tests/klt_opencv.rs`, 28 image pairs — synthetic textures and
//! rendered frames, each against a rotated and shifted copy, half with an initial flow): the
//! integer parts are OpenCV's and the `f32` sums follow its SSE lane order, and the result is
//! bit-identical — 4514 of 4514 endpoints and every error value equal, status flags equal on all
//! 4911 points with Kimera's parameters, 2252 of 2252 with OpenCV's defaults (window 21, three
//! levels, ε 0.01). Tolerances `KLT_MEDIAN_PX` = `KLT_P95_PX` = 0, `KLT_STATUS_AGREEMENT` = 1
//! (the issue asked for 0.02 px, 0.1 px, 98 %).
//!
//! Speed (`benches/klt.rs`: 1024×1024 noise, 300 GFTT corners, window 24, maxLevel 4, both
//! pyramids built in the timed part as OpenCV's call does; process CPU time,
//! `VISTIR_BENCH_CPU_TIME=1`, on the shared 2-core machine at a load average of 4–8; medians
//! over 3–5 runs, the ratio's spread over the runs in brackets): vistir 3.18 ms against OpenCV
//! 4.6's 5.28 ms with one thread each, 0.65× [0.43–0.69] (issue #5 asked ≤ 1.0×; 4.3× before
//! the first speed work, 0.77× [0.71–0.84] before this round); 2-thread pools 3.73 against
//! 5.37 ms of total CPU, 0.69× [0.61–0.74]; in wall-clock time 0.46× and 0.50×. Keeping the
//! previous frame's pyramid as Kimera does (`vistir_*_reuse_prev`, OpenCV likewise given
//! pyramids from `buildOpticalFlowPyramid`) 0.63× and 0.58×; rebuilding both pyramids in kept
//! storage (`vistir_*_reuse_buffers`, [`Pyramid::rebuild`], OpenCV given kept vectors)
//! 0.58×–0.92×. Of vistir's time the tracking takes 2.2 ms. The tracking is fast because:
//! * the per-pixel loops are SIMD — AVX2 when the CPU has it (`klt/avx2.rs`: sixteen bilinear
//!   taps per instruction), else SSE2 (`klt/sse2.rs`: `pmaddwd` taps) — with the f32 sums in
//!   OpenCV's lane order, checked bit for bit against the scalar loops;
//! * at a level the points' windows cover well under half of (full resolution, with a few
//!   hundred points) each window's own Scharr pairs are computed from the level's padded image
//!   instead of differentiating the whole level (the same values; 300 windows of 25² pixels
//!   against 1024², and no 4.6 MB derivative buffer to write and read back);
//! * every point is tracked at one level before the next finer one, in row order, so one
//!   level's data stays cached, and the window rows are prefetched four rows ahead (each row of
//!   a full-resolution window is on its own page).

use nalgebra::{Matrix3, Vector3};
use rayon::prelude::*;

use super::FeatureError;
use super::pyramid::{Level, Pyramid, scharr_row};

#[cfg(target_arch = "x86_64")]
mod avx2;
#[cfg(target_arch = "x86_64")]
mod sse2;

const W_BITS: i32 = 14;
/// 2⁻²⁰: OpenCV's `FLT_SCALE`, undoing the ×32 intensities times the 2¹⁵ derivative scale.
const FLT_SCALE: f32 = 1.0 / (1 << 20) as f32;

/// Parameters of [`track`].
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct KltParams {
    /// Window side (px, at every level). Default 24 (Kimera `klt_win_size`). The pyramids must
    /// have been built with the same window.
    pub window: usize,
    /// Coarsest level used (0 = no pyramid). Default 4 (Kimera `klt_max_level`); fewer when the
    /// pyramids have fewer levels.
    pub max_level: usize,
    /// Iterations per level, at most 100 (OpenCV's cap). Default 30 (Kimera `klt_max_iter`).
    pub max_iterations: usize,
    /// Stop when the step is at most this long (px at that level), in [0, 10] (OpenCV's range).
    /// Default 0.1 (Kimera `klt_eps`).
    pub epsilon: f64,
    /// Minimum eigenvalue of the normalised structure tensor (grey levels² per pixel² — OpenCV's
    /// `minEigThreshold`). Default 1e-4 (OpenCV's default; Kimera passes none).
    pub min_eig_threshold: f64,
    /// Forward–backward check: track each result back to the first image (no initial flow) and
    /// mark the track [`TrackStatus::RoundTrip`] if it lands further than this from where it
    /// started (px). Default `None` (off, as in Kimera and OpenCV).
    pub max_round_trip_px: Option<f32>,
}

impl Default for KltParams {
    fn default() -> Self {
        Self {
            window: 24,
            max_level: 4,
            max_iterations: 30,
            epsilon: 0.1,
            min_eig_threshold: 1e-4,
            max_round_trip_px: None,
        }
    }
}

/// Whether a point was tracked, and if not, why.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
pub enum TrackStatus {
    /// Tracked (OpenCV status 1).
    Tracked,
    /// The window left the (padded) image at full resolution (OpenCV status 0).
    LeftImage,
    /// The template's structure tensor was too weak at full resolution: smallest eigenvalue under
    /// `min_eig_threshold`, or singular (OpenCV status 0).
    Flat,
    /// Tracked, but the forward–backward round trip exceeded `max_round_trip_px`.
    RoundTrip,
}

/// One tracked point.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct Track {
    /// Position in the second image (px, OpenCV coordinates). For a lost point, where OpenCV
    /// leaves it.
    pub point: [f32; 2],
    /// Outcome.
    pub status: TrackStatus,
    /// Mean absolute difference between the two final patches (grey levels, OpenCV's `err`);
    /// NaN unless the point was tracked at full resolution.
    pub error: f32,
}

impl Track {
    /// Whether the point counts as tracked (the forward–backward check, if on, passed too).
    pub fn is_tracked(&self) -> bool {
        self.status == TrackStatus::Tracked
    }
}

/// Tracks `points` (px in `prev`'s level 0) into `next`: `cv::calcOpticalFlowPyrLK` with the
/// window, levels and criteria of `params`, `OPTFLOW_USE_INITIAL_FLOW` when `initial` is given
/// (one guess per point, px in `next`). One [`Track`] per point, in order. Points are tracked in
/// parallel (rayon); the result does not depend on the thread count.
pub fn track(
    prev: &Pyramid,
    next: &Pyramid,
    points: &[[f32; 2]],
    initial: Option<&[[f32; 2]]>,
    params: &KltParams,
) -> Result<Vec<Track>, FeatureError> {
    let what = "klt::track";
    validate(prev, next, params)?;
    check_finite(points, what)?;
    if let Some(init) = initial {
        if init.len() != points.len() {
            return Err(FeatureError::LengthMismatch {
                what: "klt::track initial flow",
                expected: points.len(),
                got: init.len(),
            });
        }
        check_finite(init, "klt::track initial flow")?;
    }
    let max_level = params
        .max_level
        .min(prev.levels().len() - 1)
        .min(next.levels().len() - 1);
    let mut tracks = run(prev, next, points, initial, max_level, params);
    if let Some(limit) = params.max_round_trip_px {
        let forward: Vec<[f32; 2]> = tracks.iter().map(|t| t.point).collect();
        let back = run(next, prev, &forward, None, max_level, params);
        for ((t, b), p) in tracks.iter_mut().zip(&back).zip(points) {
            let gap = ((b.point[0] - p[0]).powi(2) + (b.point[1] - p[1]).powi(2)).sqrt();
            if t.is_tracked() && (!b.is_tracked() || gap.is_nan() || gap > limit) {
                t.status = TrackStatus::RoundTrip;
            }
        }
    }
    Ok(tracks)
}

fn validate(prev: &Pyramid, next: &Pyramid, params: &KltParams) -> Result<(), FeatureError> {
    let (w, h) = prev.size();
    let (nw, nh) = next.size();
    if (w, h) != (nw, nh) {
        return Err(FeatureError::SizeMismatch {
            what: "klt::track next image",
            width: w,
            height: h,
            got_width: nw,
            got_height: nh,
        });
    }
    let invalid = |field, reason: String| Err(FeatureError::InvalidParams { field, reason });
    if params.window != prev.window() || params.window != next.window() {
        return invalid(
            "window",
            format!(
                "{} px, but the pyramids were built for {} and {} px",
                params.window,
                prev.window(),
                next.window()
            ),
        );
    }
    if params.max_iterations > 100 {
        return invalid("max_iterations", format!("{} > 100", params.max_iterations));
    }
    if !(0.0..=10.0).contains(&params.epsilon) {
        return invalid("epsilon", format!("{} is outside [0, 10]", params.epsilon));
    }
    if !params.min_eig_threshold.is_finite() {
        return invalid("min_eig_threshold", "not finite".into());
    }
    if let Some(r) = params.max_round_trip_px
        && (r.is_nan() || r < 0.0)
    {
        return invalid("max_round_trip_px", format!("{r} is not ≥ 0"));
    }
    Ok(())
}

fn check_finite(points: &[[f32; 2]], what: &'static str) -> Result<(), FeatureError> {
    match points
        .iter()
        .position(|p| !(p[0].is_finite() && p[1].is_finite()))
    {
        Some(index) => Err(FeatureError::NonFinite { what, index }),
        None => Ok(()),
    }
}

fn run(
    prev: &Pyramid,
    next: &Pyramid,
    points: &[[f32; 2]],
    initial: Option<&[[f32; 2]]>,
    max_level: usize,
    params: &KltParams,
) -> Vec<Track> {
    let win = params.window;
    // OpenCV's loop order — every point at one level, then the next finer level — keeps one
    // level's image and derivatives in cache; within a level the points go in raster order of
    // their rows, so neighbouring windows share cache lines and pages. Each point's arithmetic
    // is its own: the order changes no result.
    let mut order: Vec<usize> = (0..points.len()).collect();
    order.sort_by(|&a, &b| {
        let (p, q) = (points[a], points[b]);
        p[1].total_cmp(&q[1]).then(p[0].total_cmp(&q[0]))
    });
    let mut states: Vec<PointState> = order
        .iter()
        .map(|&i| PointState {
            p: points[i],
            guess: initial.map(|g| g[i]),
            track: Track {
                point: [0.0; 2],
                status: TrackStatus::Tracked,
                error: f32::NAN,
            },
        })
        .collect();
    for level in (0..=max_level).rev() {
        let (li, lj) = (&prev.levels()[level], &next.levels()[level]);
        let patch = patch_derivatives(points.len(), li, win);
        if !patch {
            li.deriv();
        }
        let step = LevelStep {
            li,
            lj,
            level,
            max_level,
            params,
            patch,
        };
        states
            .par_iter_mut()
            .for_each_init(|| Scratch::new(win), |scratch, st| step.run(st, scratch));
    }
    let mut tracks = vec![None; points.len()];
    for (st, &i) in states.iter().zip(&order) {
        tracks[i] = Some(st.track);
    }
    tracks.into_iter().flatten().collect()
}

/// A point between levels: its position in the first image, its initial flow, and the track so
/// far (the guess at the level just done).
struct PointState {
    p: [f32; 2],
    guess: Option<[f32; 2]>,
    track: Track,
}

/// One level of the tracker for any point.
struct LevelStep<'a> {
    li: &'a Level,
    lj: &'a Level,
    level: usize,
    max_level: usize,
    params: &'a KltParams,
    /// Differentiate each window rather than the level ([`patch_derivatives`]).
    patch: bool,
}

impl LevelStep<'_> {
    /// [`track_level`] compiled for AVX2 when the CPU has it (the integer loops vectorise wider,
    /// and `floor`/`round` become single instructions), else as is. Integer arithmetic and
    /// unfused (no FMA), unreordered `f32` operations: the same bits either way. The kernel is
    /// called from a named `#[target_feature]` function, not a closure, so that it is inlined
    /// into (and compiled with) the AVX2 context.
    fn run(&self, st: &mut PointState, scratch: &mut Scratch) {
        #[cfg(target_arch = "x86_64")]
        {
            if std::arch::is_x86_feature_detected!("avx2") {
                // SAFETY: the CPU supports AVX2 (checked just above).
                return unsafe { track_level_avx2(self, st, scratch) };
            }
        }
        track_level::<false>(self, st, scratch)
    }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn track_level_avx2(step: &LevelStep, st: &mut PointState, scratch: &mut Scratch) {
    track_level::<true>(step, st, scratch)
}

/// The template patch of one point at one level (OpenCV's `IWinBuf`, `derivIWinBuf`).
struct Scratch {
    intensity: Vec<i16>,
    deriv: Vec<i16>,
    /// One row of It = J − I.
    diff: Vec<i32>,
    /// The level's Scharr pairs under one window, `(window + 1)²` pixels (see [`deriv_patch`]).
    patch: Vec<i16>,
    /// Vertical-pass rows for [`deriv_patch`], `window + 3` each.
    smooth: Vec<i16>,
    vdiff: Vec<i16>,
}

impl Scratch {
    fn new(win: usize) -> Scratch {
        Scratch {
            intensity: vec![0; win * win],
            deriv: vec![0; 2 * win * win],
            diff: vec![0; win],
            patch: vec![0; 2 * (win + 1) * (win + 1)],
            smooth: vec![0; win + 3],
            vdiff: vec![0; win + 3],
        }
    }
}

/// Where the template loops read the interleaved Scharr pairs of the window whose top-left is
/// (ix, iy): window row y starts at pair `base + y·stride` of `data`. Either the level's own
/// derivatives ([`Level::deriv`], `base` the padded index of (ix, iy), `stride` the level's) or a
/// [`deriv_patch`] of just the window (`base` 0, `stride` window + 1).
#[derive(Clone, Copy)]
struct DerivRows<'a> {
    data: &'a [i16],
    base: usize,
    stride: usize,
}

/// Whether the tracker differentiates only the windows it reads ([`deriv_patch`], per point)
/// rather than the whole level ([`Level::deriv`]): when the points' windows cover well under
/// half the level — at full resolution with a few hundred points. The values are the same
/// either way (the same integer Scharr pair of the same samples), so this changes no result,
/// only the work: 300 windows of 25² pixels against a 1024² level.
fn patch_derivatives(points: usize, level: &Level, win: usize) -> bool {
    2 * points * (win + 1) * (win + 1) < level.width() * level.height()
}

/// The Scharr pairs of `lvl` at the `(win + 1)²` pixels (ix … ix + win, iy … iy + win) into
/// `s.patch` (row stride `win + 1` pairs), as [`Level::deriv`] holds them there: the pair of
/// [`super::pyramid`] for a pixel of the image (its neighbours read from the reflected border),
/// zero outside it (`BORDER_CONSTANT`).
#[inline(always)]
fn deriv_patch(lvl: &Level, ix: i32, iy: i32, win: usize, s: &mut Scratch) {
    let n = win + 1;
    let (w, h, b, stride) = (
        lvl.width() as i32,
        lvl.height() as i32,
        lvl.border() as i32,
        lvl.stride(),
    );
    let img = lvl.padded();
    // Columns of the window inside the image: x0 … x1 − 1.
    let (x0, x1) = (ix.max(0), (ix + n as i32).min(w));
    let patch = &mut s.patch[..2 * n * n];
    for (r, out) in patch.chunks_exact_mut(2 * n).enumerate() {
        let y = iy + r as i32;
        if y < 0 || y >= h || x0 >= x1 {
            out.fill(0);
            continue;
        }
        let (c0, c1) = ((x0 - ix) as usize, (x1 - ix) as usize);
        out[..2 * c0].fill(0);
        out[2 * c1..].fill(0);
        let m = c1 - c0;
        // Samples x0 − 1 … x1 of rows y − 1, y, y + 1: inside the padded image (border ≥ 1).
        let row = |yy: i32| {
            let start = (yy + b) as usize * stride + (x0 + b - 1) as usize;
            &img[start..start + m + 2]
        };
        scharr_row(
            [row(y - 1), row(y), row(y + 1)],
            &mut s.smooth[..m + 2],
            &mut s.vdiff[..m + 2],
            &mut out[2 * c0..2 * c1],
        );
    }
}

/// The four 14-bit bilinear weights of fractional offsets (a, b), as OpenCV rounds them.
#[inline(always)]
fn weights(a: f32, b: f32) -> [i32; 4] {
    let s = (1 << W_BITS) as f32;
    let w00 = ((1.0 - a) * (1.0 - b) * s).round_ties_even() as i32;
    let w01 = (a * (1.0 - b) * s).round_ties_even() as i32;
    let w10 = ((1.0 - a) * b * s).round_ties_even() as i32;
    [w00, w01, w10, (1 << W_BITS) - w00 - w01 - w10]
}

/// The top-left corner `corner` (level px) is inside OpenCV's allowed range.
fn inside(ix: i32, iy: i32, level: &Level, win: usize) -> bool {
    let win = win as i32;
    ix >= -win && ix < level.width() as i32 && iy >= -win && iy < level.height() as i32
}

/// Index of level pixel (x, y) (x, y ≥ −border) in the padded buffer.
fn padded_index(level: &Level, x: i32, y: i32) -> usize {
    let b = level.border() as i32;
    (y + b) as usize * level.stride() + (x + b) as usize
}

/// One point at one level (the module documentation's steps), from the previous level's result
/// in `st.track` (or the initial flow at the coarsest level).
#[inline(always)]
fn track_level<const AVX2: bool>(step: &LevelStep, st: &mut PointState, scratch: &mut Scratch) {
    let (params, level, li, lj) = (step.params, step.level, step.li, step.lj);
    let win = params.window;
    let half = (win as f32 - 1.0) * 0.5;
    let eps2 = params.epsilon * params.epsilon;
    let min_eig = params.min_eig_threshold as f32;
    let Track {
        point: mut out,
        mut status,
        mut error,
    } = st.track;
    let p = st.p;
    let scale = (1.0 / (1u64 << level) as f64) as f32;
    let mut prev_pt = [p[0] * scale, p[1] * scale];
    let mut next_pt = if level == step.max_level {
        st.guess.map_or(prev_pt, |g| [g[0] * scale, g[1] * scale])
    } else {
        [out[0] * 2.0, out[1] * 2.0]
    };
    out = next_pt;
    // Writes the state back on every exit.
    let mut finish = |out, status, error| {
        st.track = Track {
            point: out,
            status,
            error,
        }
    };
    prev_pt = [prev_pt[0] - half, prev_pt[1] - half];
    let (ix, iy) = (prev_pt[0].floor() as i32, prev_pt[1].floor() as i32);
    if !inside(ix, iy, li, win) {
        if level == 0 {
            status = TrackStatus::LeftImage;
            error = 0.0;
        }
        return finish(out, status, error);
    }
    let w = weights(prev_pt[0] - ix as f32, prev_pt[1] - iy as f32);
    let [a11, a12, a22] = if step.patch {
        deriv_patch(li, ix, iy, win, scratch);
        let patch = std::mem::take(&mut scratch.patch);
        let d = DerivRows {
            data: &patch,
            base: 0,
            stride: win + 1,
        };
        let g = template_any::<AVX2>(li, d, ix, iy, w, win, scratch);
        scratch.patch = patch;
        g
    } else {
        let d = DerivRows {
            data: li.deriv(),
            base: padded_index(li, ix, iy),
            stride: li.stride(),
        };
        template_any::<AVX2>(li, d, ix, iy, w, win, scratch)
    };
    let d = a11 * a22 - a12 * a12;
    let eig =
        (a22 + a11 - ((a11 - a22) * (a11 - a22) + 4.0 * a12 * a12).sqrt()) / (2 * win * win) as f32;
    if eig < min_eig || d < f32::EPSILON {
        if level == 0 {
            status = TrackStatus::Flat;
        }
        return finish(out, status, error);
    }
    let d = 1.0 / d;
    next_pt = [next_pt[0] - half, next_pt[1] - half];
    let mut prev_delta = [0f32; 2];
    for j in 0..params.max_iterations {
        let (jx, jy) = (next_pt[0].floor() as i32, next_pt[1].floor() as i32);
        if !inside(jx, jy, lj, win) {
            if level == 0 {
                status = TrackStatus::LeftImage;
            }
            break;
        }
        let w = weights(next_pt[0] - jx as f32, next_pt[1] - jy as f32);
        let [b1, b2] = mismatch_any::<AVX2>(lj, jx, jy, w, win, scratch);
        let delta = [(a12 * b2 - a22 * b1) * d, (a12 * b1 - a11 * b2) * d];
        next_pt = [next_pt[0] + delta[0], next_pt[1] + delta[1]];
        out = [next_pt[0] + half, next_pt[1] + half];
        let (dx, dy) = (delta[0] as f64, delta[1] as f64);
        if dx * dx + dy * dy <= eps2 {
            break;
        }
        if j > 0
            && ((delta[0] + prev_delta[0]).abs() as f64) < 0.01
            && ((delta[1] + prev_delta[1]).abs() as f64) < 0.01
        {
            out = [out[0] - delta[0] * 0.5, out[1] - delta[1] * 0.5];
            break;
        }
        prev_delta = delta;
    }
    if level == 0 && status == TrackStatus::Tracked {
        let q = [out[0] - half, out[1] - half];
        let (jx, jy) = (q[0].floor() as i32, q[1].floor() as i32);
        if !inside(jx, jy, lj, win) {
            status = TrackStatus::LeftImage;
        } else {
            let w = weights(q[0] - jx as f32, q[1] - jy as f32);
            error = patch_error_any(lj, jx, jy, w, win, scratch);
        }
    }
    finish(out, status, error)
}

/// [`template`]: the AVX2 kernel when `AVX2` (the caller checked the CPU), else the SSE2 one on
/// x86-64 (baseline there), else the scalar one.
#[inline(always)]
fn template_any<const AVX2: bool>(
    lvl: &Level,
    d: DerivRows,
    ix: i32,
    iy: i32,
    w: [i32; 4],
    win: usize,
    s: &mut Scratch,
) -> [f32; 3] {
    #[cfg(target_arch = "x86_64")]
    {
        if AVX2 {
            // SAFETY: `AVX2` is set only in `track_level_avx2`, called once the CPU was found
            // to support AVX2.
            return unsafe { avx2::template(lvl, d, ix, iy, w, win, s) };
        }
        // SAFETY: SSE2 is part of the x86-64 baseline.
        unsafe { sse2::template(lvl, d, ix, iy, w, win, s) }
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        template(lvl, d, ix, iy, w, win, s)
    }
}

/// [`mismatch`]: the AVX2 kernel when `AVX2` (the caller checked the CPU), else the SSE2 one on
/// x86-64 (baseline there), else the scalar one.
#[inline(always)]
fn mismatch_any<const AVX2: bool>(
    lvl: &Level,
    jx: i32,
    jy: i32,
    w: [i32; 4],
    win: usize,
    s: &mut Scratch,
) -> [f32; 2] {
    #[cfg(target_arch = "x86_64")]
    {
        if AVX2 {
            // SAFETY: as in `template_any`.
            return unsafe { avx2::mismatch(lvl, jx, jy, w, win, s) };
        }
        // SAFETY: SSE2 is part of the x86-64 baseline.
        unsafe { sse2::mismatch(lvl, jx, jy, w, win, s) }
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        mismatch(lvl, jx, jy, w, win, s)
    }
}

/// Fills the template patch and returns (G₁₁, G₁₂, G₂₂) scaled by 2⁻²⁰, in OpenCV's sum order.
#[cfg_attr(target_arch = "x86_64", allow(dead_code))]
#[inline(always)]
fn template(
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
    let (mut l11, mut l12, mut l22) = ([0f32; 4], [0f32; 4], [0f32; 4]);
    let (mut t11, mut t12, mut t22) = (0f32, 0f32, 0f32);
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
        for (x, v) in ival.iter_mut().enumerate() {
            *v = bilinear(r0[x], r0[x + 1], r1[x], r1[x + 1], w, W_BITS - 5) as i16;
        }
        let dval = &mut s.deriv[2 * y * win..2 * (y + 1) * win];
        for (x, v) in dval.iter_mut().enumerate() {
            *v = bilinear(d0[x], d0[x + 2], d1[x], d1[x + 2], w, W_BITS) as i16;
        }
        for x in 0..vec_end {
            let (fx, fy) = (dval[2 * x] as f32, dval[2 * x + 1] as f32);
            let k = x % 4;
            l22[k] += fy * fy;
            l12[k] += fx * fy;
            l11[k] += fx * fx;
        }
        for x in vec_end..win {
            let (gx, gy) = (dval[2 * x] as i32, dval[2 * x + 1] as i32);
            t11 += (gx * gx) as f32;
            t12 += (gx * gy) as f32;
            t22 += (gy * gy) as f32;
        }
    }
    let reduce = |l: [f32; 4]| (l[0] + l[2]) + (l[1] + l[3]);
    [
        (t11 + reduce(l11)) * FLT_SCALE,
        (t12 + reduce(l12)) * FLT_SCALE,
        (t22 + reduce(l22)) * FLT_SCALE,
    ]
}

/// OpenCV's fixed-point bilinear tap: (Σ vᵢ·wᵢ + 2^(shift−1)) >> shift.
#[inline(always)]
fn bilinear<T: Into<i32>>(v00: T, v01: T, v10: T, v11: T, w: [i32; 4], shift: i32) -> i32 {
    (v00.into() * w[0]
        + v01.into() * w[1]
        + v10.into() * w[2]
        + v11.into() * w[3]
        + (1 << (shift - 1)))
        >> shift
}

/// (Σ It·Ix, Σ It·Iy)·2⁻²⁰ for the next image's patch at (jx, jy) + fraction, OpenCV's order:
/// per 8 pixels two lane vectors of paired products (pixels k and k + 4), then the tail.
#[cfg_attr(target_arch = "x86_64", allow(dead_code))]
#[inline(always)]
fn mismatch(lvl: &Level, jx: i32, jy: i32, w: [i32; 4], win: usize, s: &mut Scratch) -> [f32; 2] {
    let (img, stride) = (lvl.padded(), lvl.stride());
    let base = padded_index(lvl, jx, jy);
    let vec_end = win / 8 * 8;
    let (mut q0, mut q1) = ([0f32; 4], [0f32; 4]);
    let (mut tb1, mut tb2) = (0f32, 0f32);
    for y in 0..win {
        let row = base + y * stride;
        let (r0, r1) = (
            &img[row..row + win + 1],
            &img[row + stride..row + stride + win + 1],
        );
        let ival = &s.intensity[y * win..(y + 1) * win];
        let dval = &s.deriv[2 * y * win..2 * (y + 1) * win];
        let it = &mut s.diff[..win];
        for (x, t) in it.iter_mut().enumerate() {
            let v = bilinear(r0[x], r0[x + 1], r1[x], r1[x + 1], w, W_BITS - 5) as i16;
            *t = v.wrapping_sub(ival[x]) as i32;
        }
        for c in 0..vec_end / 8 {
            let (t, d) = (&it[8 * c..8 * c + 8], &dval[16 * c..16 * c + 16]);
            let gx = |k: usize| d[2 * k] as i32;
            let gy = |k: usize| d[2 * k + 1] as i32;
            for lane in 0..2 {
                let (a, b) = (lane, lane + 4);
                q0[2 * lane] += (t[a] * gx(a) + t[b] * gx(b)) as f32;
                q0[2 * lane + 1] += (t[a] * gy(a) + t[b] * gy(b)) as f32;
                let (a, b) = (lane + 2, lane + 6);
                q1[2 * lane] += (t[a] * gx(a) + t[b] * gx(b)) as f32;
                q1[2 * lane + 1] += (t[a] * gy(a) + t[b] * gy(b)) as f32;
            }
        }
        for x in vec_end..win {
            tb1 += (it[x] * dval[2 * x] as i32) as f32;
            tb2 += (it[x] * dval[2 * x + 1] as i32) as f32;
        }
    }
    let q: [f32; 4] = std::array::from_fn(|k| q0[k] + q1[k]);
    [
        (tb1 + (q[0] + q[2])) * FLT_SCALE,
        (tb2 + (q[1] + q[3])) * FLT_SCALE,
    ]
}

/// [`patch_error`]: the SSE2 kernel on x86-64 for windows where it is exact, else the scalar one.
#[inline(always)]
fn patch_error_any(lvl: &Level, jx: i32, jy: i32, w: [i32; 4], win: usize, s: &Scratch) -> f32 {
    #[cfg(target_arch = "x86_64")]
    {
        if win <= sse2::EXACT_ERROR_WINDOW {
            // SAFETY: SSE2 is part of the x86-64 baseline.
            return unsafe { sse2::patch_error(lvl, jx, jy, w, win, s) };
        }
    }
    patch_error(lvl, jx, jy, w, win, s)
}

/// OpenCV's final `err`: Σ |J − I| over the patch / (32·window²), summed in raster order.
#[inline(always)]
fn patch_error(lvl: &Level, jx: i32, jy: i32, w: [i32; 4], win: usize, s: &Scratch) -> f32 {
    let (img, stride) = (lvl.padded(), lvl.stride());
    let base = padded_index(lvl, jx, jy);
    let mut err = 0f32;
    for y in 0..win {
        let row = base + y * stride;
        let (r0, r1) = (
            &img[row..row + win + 1],
            &img[row + stride..row + stride + win + 1],
        );
        for x in 0..win {
            let v = bilinear(r0[x], r0[x + 1], r1[x], r1[x + 1], w, W_BITS - 5);
            err += ((v - s.intensity[y * win + x] as i32) as f32).abs();
        }
    }
    err / (32 * win * win) as f32
}

/// Kimera-VIO's `RotationalOpticalFlowPredictor::predictSparseFlow`: where each point of the
/// previous frame should appear after the camera rotated by `next_from_prev` (a rotation taking
/// previous-camera vectors to next-camera ones), through the infinite homography
/// H = K · R · K⁻¹. A point mapped behind the camera or outside `[0, width) × [0, height)` keeps
/// its previous position, as Kimera does. Errors: a singular or non-finite K, a non-finite
/// rotation or point.
pub fn predict_from_rotation(
    k: &Matrix3<f64>,
    next_from_prev: &Matrix3<f64>,
    points: &[[f32; 2]],
    image_size: (usize, usize),
) -> Result<Vec<[f32; 2]>, FeatureError> {
    check_finite(points, "predict_from_rotation")?;
    if !k.iter().chain(next_from_prev.iter()).all(|v| v.is_finite()) {
        return Err(FeatureError::InvalidParams {
            field: "k / next_from_prev",
            reason: "not finite".into(),
        });
    }
    let k_inv = k.try_inverse().ok_or_else(|| FeatureError::InvalidParams {
        field: "k",
        reason: "singular".into(),
    })?;
    let h = k * next_from_prev * k_inv;
    let (w, hgt) = (image_size.0 as f64, image_size.1 as f64);
    Ok(points
        .iter()
        .map(|p| {
            let q = h * Vector3::new(p[0] as f64, p[1] as f64, 1.0);
            if q.z <= 0.0 {
                return *p;
            }
            let (x, y) = (q.x / q.z, q.y / q.z);
            if (0.0..w).contains(&x) && (0.0..hgt).contains(&y) {
                [x as f32, y as f32]
            } else {
                *p
            }
        })
        .collect())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::features::pyramid::PyramidParams;
    use crate::imgproc::GrayU8;

    fn texture(w: usize, h: usize, dx: f64, dy: f64) -> GrayU8 {
        GrayU8::from_fn(w, h, |x, y| {
            let (x, y) = (x as f64 - dx, y as f64 - dy);
            let v = 128.0
                + 60.0 * (x * 0.21).sin() * (y * 0.17).cos()
                + 40.0 * (x * 0.05 + y * 0.07).sin();
            v.round().clamp(0.0, 255.0) as u8
        })
    }

    #[test]
    fn recovers_a_pure_shift() {
        let a = texture(160, 120, 0.0, 0.0);
        let b = texture(160, 120, 3.0, -2.0);
        let pp = PyramidParams {
            window: 21,
            max_level: 2,
        };
        let (pa, pb) = (
            Pyramid::build(&a, &pp).unwrap(),
            Pyramid::build(&b, &pp).unwrap(),
        );
        let params = KltParams {
            window: 21,
            max_level: 2,
            epsilon: 0.01,
            ..KltParams::default()
        };
        let pts = [[80.0, 60.0], [50.0, 40.0], [110.0, 70.0]];
        let t = track(&pa, &pb, &pts, None, &params).unwrap();
        for (p, t) in pts.iter().zip(&t) {
            assert!(t.is_tracked());
            assert!(
                (t.point[0] - p[0] - 3.0).abs() < 0.1 && (t.point[1] - p[1] + 2.0).abs() < 0.1,
                "{t:?}"
            );
        }
    }

    /// The SSE2 patch loops, and the AVX2 ones when the CPU has AVX2, give the scalar loops' bits
    /// (template sums, patches, mismatch and error) for windows with and without a tail past the
    /// last multiple of eight or sixteen; a window's own derivatives ([`deriv_patch`]) are the
    /// level's, and give the same template sums, for windows inside, across and outside the
    /// image's edges.
    #[cfg(target_arch = "x86_64")]
    #[test]
    fn sse2_patch_loops_match_the_scalar_ones() {
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
        let img = GrayU8::from_fn(97, 83, |_, _| rng.random::<u8>());
        let avx2 = std::arch::is_x86_feature_detected!("avx2");
        let mut checked_avx2 = 0;
        for win in [8usize, 13, 16, 21, 24, 31, 40] {
            let pyr = Pyramid::build(
                &img,
                &PyramidParams {
                    window: win,
                    max_level: 0,
                },
            )
            .unwrap();
            let lvl = &pyr.levels()[0];
            let (mut a, mut b, mut c) = (Scratch::new(win), Scratch::new(win), Scratch::new(win));
            for _ in 0..50 {
                let w = weights(rng.random::<f32>(), rng.random::<f32>());
                let (ix, iy) = (
                    rng.random_range(-(win as i32)..97),
                    rng.random_range(-(win as i32)..83),
                );
                let d = DerivRows {
                    data: lvl.deriv(),
                    base: padded_index(lvl, ix, iy),
                    stride: lvl.stride(),
                };
                let ga = template(lvl, d, ix, iy, w, win, &mut a);
                // SAFETY: SSE2 is part of the x86-64 baseline.
                let gb = unsafe { sse2::template(lvl, d, ix, iy, w, win, &mut b) };
                assert_eq!(ga.map(f32::to_bits), gb.map(f32::to_bits), "win {win}");
                assert_eq!((&a.intensity, &a.deriv), (&b.intensity, &b.deriv));
                // The window's own derivatives are the level's, so the sums are the same.
                deriv_patch(lvl, ix, iy, win, &mut b);
                for r in 0..=win {
                    let at = 2 * padded_index(lvl, ix, iy + r as i32);
                    let want = &lvl.deriv()[at..at + 2 * (win + 1)];
                    let got = &b.patch[2 * r * (win + 1)..2 * (r + 1) * (win + 1)];
                    assert_eq!(got, want, "win {win}, ({ix}, {iy}), row {r}");
                }
                let patch = std::mem::take(&mut b.patch);
                let dp = DerivRows {
                    data: &patch,
                    base: 0,
                    stride: win + 1,
                };
                // SAFETY: as above.
                let gp = unsafe { sse2::template(lvl, dp, ix, iy, w, win, &mut b) };
                assert_eq!(
                    ga.map(f32::to_bits),
                    gp.map(f32::to_bits),
                    "patch, win {win}"
                );
                b.patch = patch;
                let w = weights(rng.random::<f32>(), rng.random::<f32>());
                let (jx, jy) = (
                    rng.random_range(-(win as i32)..97),
                    rng.random_range(-(win as i32)..83),
                );
                let ma = mismatch(lvl, jx, jy, w, win, &mut a);
                // SAFETY: as above.
                let mb = unsafe { sse2::mismatch(lvl, jx, jy, w, win, &mut b) };
                assert_eq!(ma.map(f32::to_bits), mb.map(f32::to_bits), "win {win}");
                let ea = patch_error(lvl, jx, jy, w, win, &a);
                // SAFETY: as above.
                let eb = unsafe { sse2::patch_error(lvl, jx, jy, w, win, &b) };
                assert_eq!(ea.to_bits(), eb.to_bits(), "win {win}");
                if avx2 {
                    let ga = template(lvl, d, ix, iy, w, win, &mut a);
                    // SAFETY: the CPU supports AVX2 (checked above).
                    let gc = unsafe { avx2::template(lvl, d, ix, iy, w, win, &mut c) };
                    assert_eq!(ga.map(f32::to_bits), gc.map(f32::to_bits), "avx2 win {win}");
                    assert_eq!((&a.intensity, &a.deriv), (&c.intensity, &c.deriv));
                    let ma = mismatch(lvl, jx, jy, w, win, &mut a);
                    // SAFETY: as above.
                    let mc = unsafe { avx2::mismatch(lvl, jx, jy, w, win, &mut c) };
                    assert_eq!(ma.map(f32::to_bits), mc.map(f32::to_bits), "avx2 win {win}");
                    checked_avx2 += 1;
                }
            }
        }
        if avx2 {
            println!("AVX2 loops checked at {checked_avx2} windows");
        } else {
            println!("no AVX2 on this CPU: the AVX2 loops were not checked");
        }
    }

    #[test]
    fn rejects_bad_input() {
        let a = texture(100, 80, 0.0, 0.0);
        let pa = Pyramid::build(&a, &PyramidParams::default()).unwrap();
        let pb = Pyramid::build(&texture(90, 80, 0.0, 0.0), &PyramidParams::default()).unwrap();
        let p = KltParams::default();
        assert!(matches!(
            track(&pa, &pb, &[[1.0, 1.0]], None, &p),
            Err(FeatureError::SizeMismatch { .. })
        ));
        assert!(matches!(
            track(&pa, &pa, &[[f32::NAN, 1.0]], None, &p),
            Err(FeatureError::NonFinite { index: 0, .. })
        ));
        assert!(matches!(
            track(&pa, &pa, &[[1.0, 1.0]], Some(&[]), &p),
            Err(FeatureError::LengthMismatch { .. })
        ));
        let q = KltParams { window: 21, ..p };
        assert!(matches!(
            track(&pa, &pa, &[[1.0, 1.0]], None, &q),
            Err(FeatureError::InvalidParams { .. })
        ));
        assert_eq!(track(&pa, &pa, &[], None, &p).unwrap(), vec![]);
        let far = track(&pa, &pa, &[[1e6, 5.0]], None, &p).unwrap();
        assert_eq!(far[0].status, TrackStatus::LeftImage);
    }

    #[test]
    fn rotation_prediction_is_the_infinite_homography() {
        let k = Matrix3::new(500.0, 0.0, 320.0, 0.0, 500.0, 256.0, 0.0, 0.0, 1.0);
        // A small yaw about the camera's y axis moves the principal point sideways by f·tan θ.
        let th: f64 = 0.01;
        let r = Matrix3::new(
            th.cos(),
            0.0,
            th.sin(),
            0.0,
            1.0,
            0.0,
            -th.sin(),
            0.0,
            th.cos(),
        );
        let out =
            predict_from_rotation(&k, &r, &[[320.0, 256.0], [639.0, 0.0]], (640, 512)).unwrap();
        assert!((out[0][0] - (320.0 + 500.0 * th.tan()) as f32).abs() < 1e-3);
        assert!((out[0][1] - 256.0).abs() < 1e-3);
        assert_eq!(out[1], [639.0, 0.0]); // would leave the image
        assert!(predict_from_rotation(&Matrix3::zeros(), &r, &[], (1, 1)).is_err());
        assert!(predict_from_rotation(&k, &r, &[[f32::INFINITY, 0.0]], (1, 1)).is_err());
    }
}
