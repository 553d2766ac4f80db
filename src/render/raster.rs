//! Camera-ray visibility by rasterisation: for every sample ray of a frame, the nearest
//! front-facing triangle, the same answer [`super::bvh::Bvh::closest`] gives, found by scanning
//! each triangle's footprint instead of walking the hierarchy per ray.
//!
//! All camera rays start at one point, so "which triangle does this ray meet first" is a
//! z-buffer over the sample positions: project each triangle once, test the samples inside its
//! footprint with edge functions (in `f64`, on the sample's exact jittered position), and keep
//! the smallest depth (ties to the lower triangle index, so the result does not depend on the
//! order of work). The depth is solved on the triangle's plane along the sample's
//! unnormalised ray `(x, y, 1)` (one division, no square root per test); the nearest hit's
//! distance is that depth times the ray's length, the same `t` as solving along the unit ray.
//! The footprint is worked out row by row from the edges' slopes (the columns a sample within
//! half a pixel of the row can reach, with [`SPAN_SLACK_PX`] to spare), so the edge tests only
//! decide near the edges; and samples are drawn only for the columns some footprint reaches (a
//! pixel no triangle reaches sees nothing whatever its samples). Rows of the image are split into
//! bands processed in parallel; each band owns its samples. Triangles that reach behind the
//! camera make the whole frame fall back to ray casting.
//!
//! A band keeps its samples' fields in arrays of their own (position, ray, nearest hit), so that
//! on a CPU with AVX2 a triangle's row is tested four samples at a time without a branch per
//! sample (`avx2::span`), with the same operations per sample as the scalar code and so the
//! same hits, bit for bit (`tests::avx2_span_matches_the_scalar_span`). On the bench's VIS
//! frame, Sun only, 2 threads: 1 spp 16.7–18.9 → 16.1–16.4 ms, 4 spp 44.7–44.8 → 41.8–42.7 ms
//! (interleaved runs of both builds).
//!
//! The vector step reads and writes whole lanes with plain loads and stores: a band's arrays
//! end with three samples of padding, so a run's last lanes may reach past it, and the lanes
//! beyond the run are written back as they were read. The masked loads and stores it had used
//! before are slow on AMD's cores; on this machine's Zen 3 the masked store's wait alone was
//! 30 % of the step's time. The rays' directions and lengths are worked out in passes of their
//! own after the sampling (independent divisions and square roots, which the compiler takes two
//! at a time under SSE2), not one by one behind each sample's hashes. Together with the pixel mean
//! as a product for power-of-two sample counts (exact, [`super::trace`]) and the samples
//! written in place: 1 spp 14.3 → 12.7–13.2 ms, 4 spp 41.0–41.7 → 34.9–37.8 ms, all of it
//! bit-identical (interleaved runs, Sun only, 2 threads).

use nalgebra::Vector3;
use rayon::prelude::*;

use super::trace::{PixelSampler, SampleRng, Sampling, Scene};
use crate::camera::Intrinsics;
use crate::num::{larger, smaller};

/// Rows per parallel band.
pub(super) const BAND_ROWS: usize = 16;
/// Nearest depth a rasterised vertex may have, m; nearer geometry falls back to ray casting.
pub const NEAR_M: f64 = 1e-3;

/// The nearest hit of every sample: `(t, triangle)` with `t` the distance along the ray of
/// direction `((u − cx)/fx, (v − cy)/fy, 1)` normalised (metres), or `None`.
pub struct Visibility {
    rect: (usize, usize, usize, usize),
    samples: usize,
    hits: Vec<Option<(f64, u32)>>,
}

impl Visibility {
    /// The hit of sample `s` of pixel `(x, y)` (inside the rectangle it was made for).
    pub fn get(&self, x: usize, y: usize, s: usize) -> Option<(f64, u32)> {
        let (x0, y0, x1, _) = self.rect;
        self.hits[((y - y0) * (x1 - x0) + (x - x0)) * self.samples + s]
    }
}

/// A frame's front-facing triangle, projected.
#[derive(Clone, Copy)]
struct Projected {
    id: u32,
    bounds: (f64, f64, f64, f64),
    /// Plane in camera coordinates: n·X = d.
    n: Vector3<f64>,
    d: f64,
    /// The sign of the projected area (0 for a degenerate projection), orienting the edge
    /// functions so that inside is ≥ 0 for either winding on screen.
    sgn: f64,
    /// The three edge functions `a·u + b·v + c`, oriented by `sgn` (inside is ≥ 0).
    edge_fns: [(f64, f64, f64); 3],
    /// Each edge as `u` against `v` on the inside's boundary, `u = pu + slope·(v − pv)`, for a
    /// row's span: bound `k` = 0 bounds `u` from above; `k` = 1 from below, stored negated
    /// (`−u = −pu − slope·(v − pv)` bounded from above), so both take the same steps; a flat edge
    /// bounds nothing (`pu = ∞`).
    edges: [(f64, f64, f64, usize); 3],
}

/// One sample of a band: its random stream after the jitter, its ray, and its nearest hit
/// (distance `t` and triangle, [`NO_HIT`] for none). A band keeps each of these, and the jittered
/// position, in arrays of their own ([`Band`]), where the edge tests read four samples at a time.
#[derive(Clone, Copy, Debug)]
pub(super) struct BandSample {
    pub rng: SampleRng,
    /// The ray's direction in the camera, `((u − cx)/fx, (v − cy)/fy, 1)`.
    pub dir: (f64, f64),
    /// `1/|dir|`.
    pub inv_len: f64,
    /// The nearest hit's depth along `dir` (its ray distance over `|dir|`).
    t: f64,
    triangle: u32,
}

/// The triangle index of a sample that met nothing.
const NO_HIT: u32 = u32::MAX;

impl BandSample {
    /// The nearest hit `(depth, triangle)`: the depth along `dir` (the ray distance over
    /// `|dir|`).
    #[inline]
    pub fn hit_depth(&self) -> Option<(f64, u32)> {
        (self.triangle != NO_HIT).then_some((self.t, self.triangle))
    }

    /// The nearest hit `(t, triangle)`.
    #[inline]
    pub fn hit(&self) -> Option<(f64, u32)> {
        let (dx, dy) = self.dir;
        self.hit_depth()
            .map(|(depth, triangle)| (depth * (dx * dx + dy * dy + 1.0).sqrt(), triangle))
    }
}

/// How far beyond a row's span (from its edges' slopes) a sample may still pass the edge
/// tests, px: the tests' `f64` rounding moves an edge by < 1e-7 px for the slopes that bound a
/// span (`|Δy| ≥ MIN_SPAN_SLOPE`), so this is a wide margin.
const SPAN_SLACK_PX: f64 = 1e-3;
/// Footprints fewer columns wide than this (less one) are scanned whole on every row.
const NARROW_MIN_COLUMNS: f64 = 3.0;
/// Edges flatter than this (|Δy| in px between their corners) do not bound a row's span.
const MIN_SPAN_SLOPE: f64 = 1e-3;

/// The triangles of one frame, projected and sorted into bands of [`BAND_ROWS`] rows.
pub(super) struct Rasterizer<'a> {
    k: Intrinsics,
    rect: (usize, usize, usize, usize),
    sampling: &'a Sampling,
    samples: usize,
    tris: Vec<Projected>,
    /// Each band's triangles, in index order.
    band_tris: Vec<Vec<u32>>,
}

impl<'a> Rasterizer<'a> {
    /// Projects `scene` seen from a camera at `eye` with rotation `rot` (target from camera)
    /// and intrinsics `k`, for the pixels of the rows `y0..y1` and columns `x0..x1`; `None`
    /// when some triangle reaches behind the camera.
    pub(super) fn new(
        scene: &Scene,
        k: &Intrinsics,
        eye: &Vector3<f64>,
        rot: &nalgebra::Matrix3<f64>,
        rect: (usize, usize, usize, usize),
        sampling: &'a Sampling,
    ) -> Option<Self> {
        let samples = sampling.samples_per_pixel.max(1) as usize;
        let mesh = &scene.target.mesh;
        let (x0, y0, x1, y1) = rect;
        // Vertices in camera coordinates.
        let rt = rot.transpose();
        let cam: Vec<Vector3<f64>> = mesh
            .positions
            .par_iter()
            .with_min_len(4096)
            .map(|p| rt * (Vector3::new(p[0] as f64, p[1] as f64, p[2] as f64) - eye))
            .collect();
        if cam.iter().any(|c| c.z < NEAR_M) {
            return None;
        }
        // A front-facing triangle with its pixel bounds and edge data.
        let project = |i: usize, t: &super::mesh::Triangle| -> Option<Projected> {
            let [a, b, c] = t.v.map(|v| cam[v as usize]);
            let n = (b - a).cross(&(c - a));
            let d = n.dot(&a);
            // Front-facing: the camera (origin) is on the side the normal points to.
            if d >= 0.0 {
                return None;
            }
            let p = [a, b, c].map(|q| (k.fx * q.x / q.z + k.cx, k.fy * q.y / q.z + k.cy));
            let bounds = (
                p[0].0.min(p[1].0).min(p[2].0),
                p[0].1.min(p[1].1).min(p[2].1),
                p[0].0.max(p[1].0).max(p[2].0),
                p[0].1.max(p[1].1).max(p[2].1),
            );
            let [(ax, ay), (bx, by), (cx, cy)] = p;
            let area = (bx - ax) * (cy - ay) - (by - ay) * (cx - ax);
            let sgn = if area == 0.0 { 0.0 } else { area.signum() };
            let edges = [(p[0], p[1]), (p[1], p[2]), (p[2], p[0])].map(|((pu, pv), (qu, qv))| {
                let (du, dv) = (qu - pu, qv - pv);
                match (dv.abs() >= MIN_SPAN_SLOPE, sgn * dv > 0.0) {
                    (false, _) => (f64::INFINITY, 0.0, 0.0, 0),
                    (true, true) => (pu, pv, du / dv, 0),
                    (true, false) => (-pu, pv, -(du / dv), 1),
                }
            });
            // Edge p → q: (qu − pu)(v − pv) − (qv − pv)(u − pu), expanded.
            let edge_fns =
                [(p[0], p[1]), (p[1], p[2]), (p[2], p[0])].map(|((pu, pv), (qu, qv))| {
                    let (du, dv) = (qu - pu, qv - pv);
                    (-sgn * dv, sgn * du, sgn * (dv * pu - du * pv))
                });
            Some(Projected {
                id: i as u32,
                bounds,
                n,
                d,
                sgn,
                edges,
                edge_fns,
            })
        };
        // The front-facing triangles, in index order: in chunks, each into a vector of the
        // chunk's size (a filtered parallel `collect` grows its pieces by reallocation, ≈ 4 M
        // instructions of copying a frame), then joined.
        const CHUNK: usize = 2048;
        let chunks: Vec<Vec<Projected>> = mesh
            .triangles
            .par_chunks(CHUNK)
            .enumerate()
            .map(|(c, chunk)| {
                let mut out = Vec::with_capacity(chunk.len());
                out.extend(
                    chunk
                        .iter()
                        .enumerate()
                        .filter_map(|(i, t)| project(c * CHUNK + i, t)),
                );
                out
            })
            .collect();
        let tris: Vec<Projected> = chunks.concat();
        // Each band's triangles: those whose pixel bounds (widened by the half-pixel jitter)
        // reach its rows and the rectangle's columns.
        let band_count = (y1 - y0).div_ceil(BAND_ROWS);
        let mut band_tris: Vec<Vec<u32>> = vec![Vec::new(); band_count];
        for (k, t) in tris.iter().enumerate() {
            let (bx0, by0, bx1, by1t) = t.bounds;
            if bx1 < x0 as f64 - 0.5 || bx0 > x1 as f64 - 0.5 {
                continue;
            }
            // The bands the bounds reach, to within one each side; the test below decides (it
            // holds on a run of bands, so nothing outside the range can pass it).
            let band_of =
                |y: f64| ((y - y0 as f64) / BAND_ROWS as f64).clamp(0.0, band_count as f64);
            let first = (band_of(by0 + 0.5) as usize).saturating_sub(1);
            let last = (band_of(by1t + 0.5) as usize + 1).min(band_count - 1);
            for (b, list) in band_tris.iter_mut().enumerate().take(last + 1).skip(first) {
                let by = y0 + b * BAND_ROWS;
                let by1 = (by + BAND_ROWS).min(y1);
                if by1t < by as f64 - 0.5 || by0 > by1 as f64 - 0.5 {
                    continue;
                }
                list.push(k as u32);
            }
        }
        Some(Self {
            k: *k,
            rect,
            sampling,
            samples,
            tris,
            band_tris,
        })
    }

    /// The rows of band `b`.
    pub(super) fn band_rows(&self, b: usize) -> std::ops::Range<usize> {
        let by = self.rect.1 + b * BAND_ROWS;
        by..(by + BAND_ROWS).min(self.rect.3)
    }

    /// Rasterises band `b` into `out`: every sample's stream, position and nearest front face,
    /// for the pixels that some triangle's footprint reaches (the others see nothing).
    pub(super) fn band(&self, b: usize, out: &mut Band) {
        #[cfg(target_arch = "x86_64")]
        if std::arch::is_x86_feature_detected!("avx2") {
            // SAFETY: the CPU supports AVX2 (checked).
            return unsafe { avx2::band(self, b, out) };
        }
        self.band_in::<false>(b, out)
    }

    /// [`Self::band`] in the build of its caller (always inlined into it). With `AVX2` (only
    /// inside [`avx2::band`], so on a CPU that has it) the floors are [`f64::floor`] (one
    /// instruction with SSE4.1) and the rays' directions and the spans are the AVX2 ones; else
    /// the floors are [`floor`] and the rest scalar: the same numbers either way.
    #[inline(always)]
    fn band_in<const AVX2: bool>(&self, b: usize, out: &mut Band) {
        let floor = |x: f64| if AVX2 { x.floor() } else { floor(x) };
        let k = &self.k;
        let samples = self.samples;
        let (x0, _, x1, _) = self.rect;
        let rows = self.band_rows(b);
        let (by, by1) = (rows.start, rows.end);
        out.clear_samples();
        out.spans.clear();
        out.rows.clear();
        out.rows.resize(by1 - by, (usize::MAX, 0, 0));
        // Each triangle's columns row by row, and the hull of them per row.
        for &ti in &self.band_tris[b] {
            let t = &self.tris[ti as usize];
            if t.sgn == 0.0 {
                continue;
            }
            // Jitter reaches half a pixel beyond a pixel's centre.
            let (bx0, by0, bx1, by1t) = t.bounds;
            // (Clamped to the band, so ≥ 0: through `i64`, one instruction.)
            let ya = (floor(by0 - 0.5).max(by as f64)) as i64 as usize;
            let yb = ((-floor(-(by1t + 0.5))).min((by1 - 1) as f64)) as i64 as usize;
            let xa = floor(bx0 - 0.5).max(x0 as f64);
            let xb = (-floor(-(bx1 + 0.5))).min((x1 - 1) as f64);
            // A footprint a few columns wide has little to leave out.
            let bounded = xb - xa >= NARROW_MIN_COLUMNS;
            // Each edge's `u` at the top of the row (the bottom of the previous one), when the
            // edges bound the span.
            let v_top = ya as f64 - 0.5;
            let mut at_top = if bounded {
                t.edges.map(|(pu, pv, slope, _)| pu + slope * (v_top - pv))
            } else {
                [0.0; 3]
            };
            for y in ya..yb + 1 {
                // The columns whose samples (within half a pixel of the centre) can pass all
                // three edge tests on this row: a superset, the tests decide.
                let v1 = y as f64 + 0.5;
                // `hi` and `−lo`.
                let mut bound = [xb, -xa];
                if bounded {
                    for (&(pu, pv, slope, k), top) in t.edges.iter().zip(&mut at_top) {
                        let e1 = pu + slope * (v1 - pv);
                        bound[k] = smaller(bound[k], floor(larger(*top, e1) + 0.5 + SPAN_SLACK_PX));
                        *top = e1;
                    }
                }
                let (lo, hi) = (-bound[1], bound[0]);
                if hi < lo {
                    continue;
                }
                // Within the rectangle's columns, so ≥ 0.
                let (lo, hi) = (lo as i64 as usize, hi as i64 as usize);
                out.spans.push((ti, y as u32, lo as u32, hi as u32));
                let row = &mut out.rows[y - by];
                row.0 = row.0.min(lo);
                row.1 = row.1.max(hi + 1);
            }
        }
        // Each row's first sample, then the samples, written in place (a push per field and
        // sample kept each array's length in memory, one load and store a push).
        let mut total = 0;
        for row in out.rows.iter_mut() {
            if row.0 >= row.1 {
                *row = (0, 0, total);
            } else {
                row.2 = total;
                total += (row.1 - row.0) * samples;
            }
        }
        let mut sampler = PixelSampler::new(self.sampling, k.width as usize);
        {
            out.rngs.reserve(total);
            out.us.reserve(total + LANES - 1);
            out.vs.reserve(total + LANES - 1);
            let rngs = &mut out.rngs.spare_capacity_mut()[..total];
            let us = &mut out.us.spare_capacity_mut()[..total];
            let vs = &mut out.vs.spare_capacity_mut()[..total];
            let mut i = 0;
            for (yy, row) in out.rows.iter().enumerate() {
                let len = (row.1 - row.0) * samples;
                let span = i..i + len;
                sampler.row(
                    (row.0, row.1, by + yy),
                    &mut rngs[span.clone()],
                    &mut us[span.clone()],
                    &mut vs[span],
                );
                i += len;
            }
            assert_eq!(i, total, "every sample of the band written");
        }
        // SAFETY: the three were empty (cleared at the band's start) and their first `total`
        // places were written just above (asserted).
        unsafe {
            out.rngs.set_len(total);
            out.us.set_len(total);
            out.vs.set_len(total);
        }
        // Room for a run's last four lanes to reach past the band's last sample.
        out.us.extend([0.0; LANES - 1]);
        out.vs.extend([0.0; LANES - 1]);
        // The rays' directions and lengths in passes of their own: their divisions and square
        // roots are independent of one another, so the compiler does them several at a time (the
        // same correctly rounded results), where in the loop above each waited on its sample's
        // hashes.
        let len = out.us.len();
        let positions = (&out.us[..], &out.vs[..]);
        let rays = (&mut out.dxs, &mut out.dys, &mut out.inv_lens);
        #[cfg(target_arch = "x86_64")]
        if AVX2 {
            // SAFETY: `AVX2` only in a build for a CPU that supports it.
            unsafe { avx2::directions(k, positions, rays) };
        } else {
            directions(k, positions, rays);
        }
        #[cfg(not(target_arch = "x86_64"))]
        directions(k, positions, rays);
        out.ts.resize(len, 0.0);
        out.tris.resize(len, NO_HIT);
        let Band {
            rows,
            us,
            vs,
            dxs,
            dys,
            ts,
            tris,
            spans,
            ..
        } = out;
        // All of the band's samples, to take each row's run from (the arrays reach on through
        // the padding).
        let mut lanes = Run {
            len: total,
            u: us,
            v: vs,
            dx: dxs,
            dy: dys,
            t: ts,
            tri: tris,
        };
        // Where a row's samples lie in the arrays: the first, and how many.
        let place = |&(_, y, lo, hi): &(u32, u32, u32, u32)| {
            let (row_lo, _, row_start) = rows[y as usize - by];
            (
                row_start + (lo as usize - row_lo) * samples,
                (hi as usize + 1 - lo as usize) * samples,
            )
        };
        // A triangle's rows are consecutive: one call for all of them, which sets up the
        // triangle's constants once (a triangle of the bench frame has ≈ 13 rows of ≈ 2 pixels).
        for rows in spans.chunk_by(|a, b| a.0 == b.0) {
            let t = &self.tris[rows[0].0 as usize];
            #[cfg(target_arch = "x86_64")]
            if AVX2 {
                // SAFETY: `AVX2` only in a build for a CPU that supports it.
                unsafe { avx2::spans(t, rows.iter().map(place), &mut lanes) };
                continue;
            }
            for row in rows {
                let (first, len) = place(row);
                span(t, lanes.part(first, len));
            }
        }
    }
}

/// The camera rays of sample positions `(us, vs)`: their directions `((u − cx)/fx, (v −
/// cy)/fy, 1)` appended to `(dxs, dys)` and their inverse lengths to `inv_lens` (each
/// written once, with no clearing first).
#[inline(always)]
fn directions(
    k: &Intrinsics,
    (us, vs): (&[f64], &[f64]),
    (dxs, dys, inv_lens): (&mut Vec<f64>, &mut Vec<f64>, &mut Vec<f64>),
) {
    dxs.extend(us.iter().map(|&u| (u - k.cx) / k.fx));
    dys.extend(vs.iter().map(|&v| (v - k.cy) / k.fy));
    inv_lens.extend(
        (dxs.iter().zip(dys.iter())).map(|(&dx, &dy)| 1.0 / (dx * dx + dy * dy + 1.0).sqrt()),
    );
}

/// Samples a vector step takes at once.
const LANES: usize = 4;

/// A run of a band's samples, one array each: positions, ray directions (camera, z = 1),
/// nearest depth and triangle so far. The run is the first `len` samples; the arrays reach on
/// to a whole number of [`LANES`] (samples beyond the run, or padding), which the vector step
/// reads and writes back unchanged.
struct Run<'a> {
    len: usize,
    u: &'a [f64],
    v: &'a [f64],
    dx: &'a [f64],
    dy: &'a [f64],
    t: &'a mut [f64],
    tri: &'a mut [u32],
}

impl Run<'_> {
    /// The run of `len` of these samples from `first`, its arrays reaching on to whole
    /// [`LANES`] (for a row of a band's run, at most three past the row's last sample, within
    /// the band's padding).
    #[inline]
    fn part(&mut self, first: usize, len: usize) -> Run<'_> {
        let end = first + len.next_multiple_of(LANES);
        Run {
            len,
            u: &self.u[first..end],
            v: &self.v[first..end],
            dx: &self.dx[first..end],
            dy: &self.dy[first..end],
            t: &mut self.t[first..end],
            tri: &mut self.tri[first..end],
        }
    }
}

/// Triangle `t` against a run of samples: where a sample passes its edge tests, faces it and
/// finds it nearer than its hit so far (ties to the lower index, so the order of work does not
/// matter), `t` becomes its hit. The reference for `avx2::span`.
fn span(t: &Projected, run: Run<'_>) {
    let [(a0, b0, c0), (a1, b1, c1), (a2, b2, c2)] = t.edge_fns;
    let (n, d) = (t.n, t.d);
    for k in 0..run.len {
        let (u, v) = (run.u[k], run.v[k]);
        let e0 = a0 * u + b0 * v + c0;
        let e1 = a1 * u + b1 * v + c1;
        let e2 = a2 * u + b2 * v + c2;
        if e0 < 0.0 || e1 < 0.0 || e2 < 0.0 {
            continue;
        }
        let nd = n.x * run.dx[k] + n.y * run.dy[k] + n.z;
        if nd >= 0.0 {
            continue;
        }
        // The depth along the unnormalised direction (the ray distance over |dir|, the same
        // factor for all of the sample's triangles).
        let depth = d / nd;
        let better =
            run.tri[k] == NO_HIT || depth < run.t[k] || (depth == run.t[k] && t.id < run.tri[k]);
        if better {
            run.t[k] = depth;
            run.tri[k] = t.id;
        }
    }
}

/// [`span`] four samples at a time in AVX2, without a branch per sample (the one on the edge
/// tests mispredicted about one test in four). Each lane takes the scalar code's operations in
/// its order (no fused multiply-add), its comparisons as they stand (ordered: false for a NaN),
/// and the same division, so every sample ends with the same hit, bit for bit.
#[cfg(target_arch = "x86_64")]
mod avx2 {
    use std::arch::x86_64::*;

    use super::{Intrinsics, LANES, NO_HIT, Projected, Run};

    /// [`super::directions`] compiled for AVX2: four divisions or square roots to an
    /// instruction instead of SSE2's two (each correctly rounded, so the same numbers; no
    /// fused multiply-add, which Rust never forms on its own).
    #[target_feature(enable = "avx2")]
    pub(super) fn directions(
        k: &Intrinsics,
        positions: (&[f64], &[f64]),
        rays: (&mut Vec<f64>, &mut Vec<f64>, &mut Vec<f64>),
    ) {
        super::directions(k, positions, rays);
    }

    /// A mask of four 64-bit lanes as a mask of four 32-bit lanes (for the triangle indices).
    #[inline]
    #[target_feature(enable = "avx2")]
    fn low_halves(mask: __m256i) -> __m128i {
        _mm256_castsi256_si128(_mm256_permutevar8x32_epi32(
            mask,
            _mm256_set_epi32(7, 7, 7, 7, 6, 4, 2, 0),
        ))
    }

    /// A triangle's constants in every lane.
    #[derive(Clone, Copy)]
    struct Broadcast {
        edges: [(__m256d, __m256d, __m256d); 3],
        n: (__m256d, __m256d, __m256d),
        d: __m256d,
        id: __m128i,
    }

    impl Broadcast {
        #[inline]
        #[target_feature(enable = "avx2")]
        fn new(t: &Projected) -> Self {
            Self {
                edges: t
                    .edge_fns
                    .map(|(a, b, c)| (_mm256_set1_pd(a), _mm256_set1_pd(b), _mm256_set1_pd(c))),
                n: (
                    _mm256_set1_pd(t.n.x),
                    _mm256_set1_pd(t.n.y),
                    _mm256_set1_pd(t.n.z),
                ),
                d: _mm256_set1_pd(t.d),
                id: _mm_set1_epi32(t.id as i32),
            }
        }
    }

    /// [`super::Rasterizer::band`] compiled for AVX2: the same operations, so the same numbers
    /// (no product and sum is fused, no sum reordered), in AVX's three-operand forms, with
    /// SSE4.1's `roundsd` for the floors (≈ 0.9 M a frame on the bench frame, each five
    /// instructions or so in the baseline build), and the spans' AVX2 tests inlined.
    ///
    /// SAFETY (caller): the CPU supports AVX2.
    #[target_feature(enable = "avx2")]
    pub(super) unsafe fn band(raster: &super::Rasterizer<'_>, b: usize, out: &mut super::Band) {
        raster.band_in::<true>(b, out)
    }

    /// [`super::span`] of triangle `t` over its rows' runs `(first, len)` of `lanes`, in one
    /// call: the triangle's constants are set up once, not once a row.
    ///
    /// SAFETY (caller): the CPU supports AVX2.
    #[target_feature(enable = "avx2")]
    pub(super) unsafe fn spans(
        t: &Projected,
        runs: impl Iterator<Item = (usize, usize)>,
        lanes: &mut Run<'_>,
    ) {
        let b = Broadcast::new(t);
        for (first, len) in runs {
            // SAFETY: AVX2 as the caller ensures; `Run::part` gives arrays of whole lanes.
            unsafe { run(&b, lanes.part(first, len)) };
        }
    }

    /// [`super::span`] in AVX2, for one run (the tests' entry; the band takes [`spans`]).
    ///
    /// SAFETY (caller): the CPU supports AVX2; the run's arrays have one length, at least
    /// `run.len` rounded up to whole [`LANES`].
    #[cfg(test)]
    #[target_feature(enable = "avx2")]
    pub(super) unsafe fn span(t: &Projected, run: Run<'_>) {
        // SAFETY: as the caller ensures.
        unsafe { self::run(&Broadcast::new(t), run) }
    }

    /// [`super::span`] with the triangle's constants set up.
    ///
    /// SAFETY (caller): the CPU supports AVX2; the run's arrays have one length, at least
    /// `run.len` rounded up to whole [`LANES`].
    #[inline]
    #[target_feature(enable = "avx2")]
    unsafe fn run(b: &Broadcast, run: Run<'_>) {
        let len = run.len;
        let whole = len.next_multiple_of(LANES);
        assert!(
            [
                run.u.len(),
                run.v.len(),
                run.dx.len(),
                run.dy.len(),
                run.t.len(),
                run.tri.len()
            ]
            .iter()
            .all(|&l| l >= whole),
            "a run's arrays must hold its whole lanes"
        );
        let Broadcast {
            edges,
            n: (nx, ny, nz),
            d,
            id,
        } = *b;
        let no_hit = _mm_set1_epi32(NO_HIT as i32);
        let zero = _mm256_setzero_pd();
        let lanes = _mm256_set_epi64x(3, 2, 1, 0);
        let mut k = 0;
        while k < len {
            // The lanes of the run: all four, or those of a short tail. The others are read
            // and written back as they were (plain loads and stores: masked ones are slow on
            // some cores, AMD's among them).
            let in_run = _mm256_cmpgt_epi64(_mm256_set1_epi64x((len - k) as i64), lanes);
            // SAFETY: `k + 4 <= whole`, within every array (asserted above).
            unsafe {
                let u = _mm256_loadu_pd(run.u.as_ptr().add(k));
                let v = _mm256_loadu_pd(run.v.as_ptr().add(k));
                let dx = _mm256_loadu_pd(run.dx.as_ptr().add(k));
                let dy = _mm256_loadu_pd(run.dy.as_ptr().add(k));
                let best = _mm256_loadu_pd(run.t.as_ptr().add(k));
                let tri = _mm_loadu_si128(run.tri.as_ptr().add(k) as *const __m128i);
                // Outside when some edge function is below 0, or the triangle faces away.
                let mut outside = zero;
                for &(a, b, c) in &edges {
                    let e =
                        _mm256_add_pd(_mm256_add_pd(_mm256_mul_pd(a, u), _mm256_mul_pd(b, v)), c);
                    outside = _mm256_or_pd(outside, _mm256_cmp_pd::<_CMP_LT_OQ>(e, zero));
                }
                let nd = _mm256_add_pd(
                    _mm256_add_pd(_mm256_mul_pd(nx, dx), _mm256_mul_pd(ny, dy)),
                    nz,
                );
                outside = _mm256_or_pd(outside, _mm256_cmp_pd::<_CMP_GE_OQ>(nd, zero));
                let depth = _mm256_div_pd(d, nd);
                // Nearer: no hit yet, or a smaller depth, or the same depth and a lower index
                // (signed comparison: every index is below 2³¹, and "no hit" is taken apart).
                let unhit =
                    _mm256_castsi256_pd(_mm256_cvtepi32_epi64(_mm_cmpeq_epi32(tri, no_hit)));
                let lower = _mm256_castsi256_pd(_mm256_cvtepi32_epi64(_mm_cmpgt_epi32(tri, id)));
                let nearer = _mm256_or_pd(
                    _mm256_or_pd(unhit, _mm256_cmp_pd::<_CMP_LT_OQ>(depth, best)),
                    _mm256_and_pd(_mm256_cmp_pd::<_CMP_EQ_OQ>(depth, best), lower),
                );
                let better = _mm256_andnot_pd(outside, nearer);
                let better = _mm256_and_pd(better, _mm256_castsi256_pd(in_run));
                // `best` through an empty `asm!`: LLVM otherwise sees a store of a blend with
                // what was loaded from the same place and emits a masked store again, whose
                // wait was 30 % of this function's time on this machine (AMD Zen 3).
                let mut kept = best;
                std::arch::asm!(
                    "/* {0} */",
                    inout(ymm_reg) kept,
                    options(pure, nomem, nostack, preserves_flags)
                );
                _mm256_storeu_pd(
                    run.t.as_mut_ptr().add(k),
                    _mm256_blendv_pd(kept, depth, better),
                );
                _mm_storeu_si128(
                    run.tri.as_mut_ptr().add(k) as *mut __m128i,
                    _mm_blendv_epi8(tri, id, low_halves(_mm256_castpd_si256(better))),
                );
            }
            k += LANES;
        }
    }
}

/// `x.floor()` for the pixel coordinates here (|x| < 2⁶²), without a library call.
#[inline(always)]
fn floor(x: f64) -> f64 {
    let f = x as i64 as f64;
    if f > x { f - 1.0 } else { f }
}

/// One band's rasterised samples, with the buffers reused from band to band.
#[derive(Default)]
pub(super) struct Band {
    /// Per row of the band: its first and one-past-last column that holds samples, and where
    /// its samples start in the arrays below.
    rows: Vec<(usize, usize, usize)>,
    /// The samples of each row's columns in order, `samples_per_pixel` each, samples innermost:
    /// each one's random stream, jittered position, ray direction `((u − cx)/fx, (v − cy)/fy)`,
    /// and nearest hit (its depth along that direction, and its triangle).
    rngs: Vec<SampleRng>,
    us: Vec<f64>,
    vs: Vec<f64>,
    dxs: Vec<f64>,
    dys: Vec<f64>,
    /// `1/|(dx, dy, 1)|` of each sample's ray.
    inv_lens: Vec<f64>,
    ts: Vec<f64>,
    tris: Vec<u32>,
    /// (triangle, row, first and last column) of every triangle's row.
    spans: Vec<(u32, u32, u32, u32)>,
}

/// The samples of one row of a band, in order.
#[derive(Clone, Copy)]
pub(super) struct RowSamples<'a> {
    rng: &'a [SampleRng],
    dx: &'a [f64],
    dy: &'a [f64],
    inv_len: &'a [f64],
    t: &'a [f64],
    tri: &'a [u32],
}

impl<'a> RowSamples<'a> {
    /// The row's samples in order.
    #[inline]
    pub(super) fn iter(self) -> impl Iterator<Item = BandSample> + 'a {
        self.rng
            .iter()
            .zip(self.dx.iter().zip(self.dy).zip(self.inv_len))
            .zip(self.t.iter().zip(self.tri))
            .map(
                |((&rng, ((&dx, &dy), &inv_len)), (&t, &triangle))| BandSample {
                    rng,
                    dir: (dx, dy),
                    inv_len,
                    t,
                    triangle,
                },
            )
    }
}

impl Band {
    fn clear_samples(&mut self) {
        for v in [
            &mut self.us,
            &mut self.vs,
            &mut self.dxs,
            &mut self.dys,
            &mut self.inv_lens,
            &mut self.ts,
        ] {
            v.clear();
        }
        self.rngs.clear();
        self.tris.clear();
    }

    /// Row `yy` of the band (from its first): its columns `x0..x1` and their samples.
    pub(super) fn row(&self, yy: usize) -> (std::ops::Range<usize>, RowSamples<'_>) {
        let (x0, x1, start) = self.rows[yy];
        let end = self.rows.get(yy + 1).map_or(self.rngs.len(), |r| r.2);
        let samples = RowSamples {
            rng: &self.rngs[start..end],
            dx: &self.dxs[start..end],
            dy: &self.dys[start..end],
            inv_len: &self.inv_lens[start..end],
            t: &self.ts[start..end],
            tri: &self.tris[start..end],
        };
        (x0..x1, samples)
    }
}

/// Rasterises `scene` seen from a camera at `eye` with rotation `rot` (target from camera)
/// and intrinsics `k`, for the jittered sample positions of `sampling` (the same ones
/// [`super::trace`] shades) of each pixel of the rows `y0..y1` and columns `x0..x1`. Returns
/// `None` when some triangle reaches behind the camera.
pub fn visibility(
    scene: &Scene,
    k: &Intrinsics,
    eye: &Vector3<f64>,
    rot: &nalgebra::Matrix3<f64>,
    rect: (usize, usize, usize, usize),
    sampling: &Sampling,
) -> Option<Visibility> {
    let raster = Rasterizer::new(scene, k, eye, rot, rect, sampling)?;
    let samples = raster.samples;
    let (x0, y0, x1, y1) = rect;
    let row = (x1 - x0) * samples;
    let mut hits = vec![None; (y1 - y0) * row];
    hits.par_chunks_mut(BAND_ROWS * row)
        .enumerate()
        .for_each(|(b, local)| {
            let mut band = Band::default();
            raster.band(b, &mut band);
            for (yy, slots) in local.chunks_mut(row).enumerate() {
                let (cols, band_row) = band.row(yy);
                let first = (cols.start.max(x0) - x0) * samples;
                for (slot, sample) in slots[first..].iter_mut().zip(band_row.iter()) {
                    *slot = sample.hit();
                }
            }
        });
    Some(Visibility {
        rect,
        samples,
        hits,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    /// A triangle with random edge functions across the samples' area (so that about half of
    /// them pass each), a random plane that faces most rays, and a random index.
    fn random_triangle(rng: &mut ChaCha8Rng) -> Projected {
        let edge = |rng: &mut ChaCha8Rng| {
            let (a, b): (f64, f64) = (rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0));
            (
                a,
                b,
                -(a * rng.random_range(0.0..8.0) + b * rng.random_range(0.0..8.0)),
            )
        };
        Projected {
            id: rng.random_range(0..1000),
            bounds: (0.0, 0.0, 8.0, 8.0),
            n: Vector3::new(
                rng.random_range(-1.0..1.0),
                rng.random_range(-1.0..1.0),
                rng.random_range(-1.0..0.2),
            ),
            d: -rng.random_range(0.5..20.0),
            sgn: 1.0,
            edge_fns: [edge(rng), edge(rng), edge(rng)],
            edges: [(f64::INFINITY, 0.0, 0.0, 0); 3],
        }
    }

    /// The AVX build of the rays' directions must give the SSE2 build's numbers bit for bit:
    /// random sample positions over a 1024² image and beyond, every length from 0 to 40 (the
    /// vector loops' tails), and a camera whose focal lengths are not powers of two.
    #[test]
    fn avx_directions_match_the_baseline_build() {
        if !crate::render::avx2_to_test("the AVX2 directions") {
            return;
        }
        let mut rng = ChaCha8Rng::seed_from_u64(22);
        let k = Intrinsics {
            fx: 2309.4827538749732,
            fy: 2291.25,
            cx: 511.5,
            cy: 507.3,
            width: 1024,
            height: 1024,
        };
        let mut checked = 0;
        for len in (0..=40).cycle().take(4100) {
            let us: Vec<f64> = (0..len).map(|_| rng.random_range(-600.0..1600.0)).collect();
            let vs: Vec<f64> = (0..len).map(|_| rng.random_range(-600.0..1600.0)).collect();
            let run = |avx: bool| {
                let (mut dx, mut dy, mut l) = (vec![], vec![], vec![]);
                let rays = (&mut dx, &mut dy, &mut l);
                if avx {
                    // SAFETY: AVX2 was checked above.
                    unsafe { avx2::directions(&k, (&us, &vs), rays) };
                } else {
                    directions(&k, (&us, &vs), rays);
                }
                [dx, dy, l].map(|v| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>())
            };
            assert_eq!(run(true), run(false), "{len} samples");
            checked += len;
        }
        assert!(checked > 80_000);
    }

    /// The AVX2 build of a band must give the baseline build's samples bit for bit (its floors
    /// `roundsd`, its rays' directions and spans the AVX2 ones; the baseline's floors a
    /// conversion and a compare, the rest scalar): every band of the target seen from three
    /// sides at 1 and 4 samples per pixel, with a camera whose centre and focal lengths put the
    /// edges off the pixel grid.
    #[test]
    fn avx2_band_matches_the_baseline_build() {
        if !crate::render::avx2_to_test("the AVX2 band") {
            return;
        }
        let scene = Scene::new(crate::render::cloudsat());
        let k = Intrinsics {
            fx: 701.37,
            fy: 698.9,
            cx: 255.7,
            cy: 250.2,
            width: 512,
            height: 512,
        };
        let (mut bands, mut samples) = (0, 0);
        for (eye, spp) in [
            (Vector3::new(9.0, 2.0, 1.5), 1),
            (Vector3::new(-4.0, 7.5, -3.0), 4),
            (Vector3::new(0.5, -3.0, 8.0), 1),
        ] {
            let view = crate::render::trace::View::look_at(
                k,
                eye,
                Vector3::zeros(),
                Vector3::new(0.0, 0.0, -1.0),
            );
            let iso = view.target_from_cam.isometry();
            let rot = iso.rotation.to_rotation_matrix().into_inner();
            let sampling = Sampling {
                samples_per_pixel: spp,
                seed: 9,
            };
            let rect = (0, 0, 512, 512);
            let raster =
                Rasterizer::new(&scene, &k, &iso.translation.vector, &rot, rect, &sampling)
                    .expect("the target lies before the camera");
            let (mut baseline, mut avx) = (Band::default(), Band::default());
            for b in 0..raster.band_tris.len() {
                raster.band_in::<false>(b, &mut baseline);
                // SAFETY: AVX2 was checked above.
                unsafe { avx2::band(&raster, b, &mut avx) };
                assert_eq!(baseline.rows, avx.rows, "band {b}'s rows");
                for yy in 0..raster.band_rows(b).len() {
                    let (cols, row) = baseline.row(yy);
                    let (avx_cols, avx_row) = avx.row(yy);
                    assert_eq!(cols, avx_cols);
                    for (p, q) in row.iter().zip(avx_row.iter()) {
                        assert_eq!(format!("{p:?}"), format!("{q:?}"), "band {b}, row {yy}");
                        samples += 1;
                    }
                }
                bands += 1;
            }
        }
        println!("{bands} bands, {samples} samples alike");
        assert!(samples > 100_000, "{samples} samples");
    }

    /// The AVX2 run must leave every sample with the scalar run's hit, bit for bit: random
    /// triangles, runs of 0 to 11 samples (every length of a short tail), and hits so far of
    /// none, nearer, farther and exactly as near (where the lower index wins). The lanes past
    /// the run, which the vector step reads and writes back, hold samples the triangle would
    /// take: they must come back as they were.
    #[test]
    fn avx2_span_matches_the_scalar_span() {
        if !crate::render::avx2_to_test("the AVX2 spans") {
            return;
        }
        let mut rng = ChaCha8Rng::seed_from_u64(21);
        let (mut samples, mut taken, mut ties) = (0usize, 0usize, 0usize);
        for _ in 0..20_000 {
            let t = random_triangle(&mut rng);
            let len = rng.random_range(0..12);
            let whole = usize::next_multiple_of(len, LANES);
            let mut pos = |lo: f64, hi: f64| -> Vec<f64> {
                (0..whole).map(|_| rng.random_range(lo..hi)).collect()
            };
            let (u, v, dx, dy) = (pos(0.0, 8.0), pos(0.0, 8.0), pos(-0.3, 0.3), pos(-0.3, 0.3));
            let (mut depth, mut tri) = (vec![0.0; whole], vec![NO_HIT; whole]);
            for k in 0..whole {
                let own = t.d / (t.n.x * dx[k] + t.n.y * dy[k] + t.n.z);
                match rng.random_range(0..4) {
                    0 => {}
                    1 => {
                        (depth[k], tri[k]) =
                            (rng.random_range(0.1..30.0), rng.random_range(0..1000))
                    }
                    // Exactly as near, from another triangle of lower or higher index.
                    _ => (depth[k], tri[k]) = (own, rng.random_range(0..1000)),
                }
            }
            // The hits after the scalar run or after the AVX2 run, from the same start.
            let after = |vector: bool| -> (Vec<f64>, Vec<u32>) {
                let (mut t_out, mut tri_out) = (depth.clone(), tri.clone());
                let run = Run {
                    len,
                    u: &u,
                    v: &v,
                    dx: &dx,
                    dy: &dy,
                    t: &mut t_out,
                    tri: &mut tri_out,
                };
                if vector {
                    // SAFETY: the CPU supports AVX2 (checked above); the arrays have one length,
                    // whole lanes.
                    unsafe { avx2::span(&t, run) }
                } else {
                    span(&t, run)
                }
                (t_out, tri_out)
            };
            let (want, got) = (after(false), after(true));
            let bits = |x: &[f64]| x.iter().map(|d| d.to_bits()).collect::<Vec<_>>();
            assert_eq!(
                (bits(&got.0), &got.1),
                (bits(&want.0), &want.1),
                "triangle {}",
                t.id
            );
            samples += len;
            taken += want.1[..len].iter().filter(|&&i| i == t.id).count();
            ties += (0..len)
                .filter(|&k| {
                    tri[k] != NO_HIT && depth[k] == want.0[k] && want.1[k] == t.id && tri[k] != t.id
                })
                .count();
        }
        println!("{samples} samples: {taken} took the triangle, {ties} of them on a tie");
        assert!(
            taken > samples / 20 && ties > 100,
            "the cases must include hits and ties"
        );
    }
}
