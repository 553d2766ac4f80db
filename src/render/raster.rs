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

/// One sample of a band: its random stream after the jitter, its jittered position, and the
/// nearest hit so far (distance `t` and triangle, [`NO_HIT`] for none).
#[derive(Clone, Copy, Debug)]
pub(super) struct BandSample {
    pub rng: SampleRng,
    pub u: f64,
    pub v: f64,
    /// The ray's direction in the camera, `((u − cx)/fx, (v − cy)/fy, 1)`.
    pub dir: (f64, f64),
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
        let k = &self.k;
        let samples = self.samples;
        let (x0, _, x1, _) = self.rect;
        let rows = self.band_rows(b);
        let (by, by1) = (rows.start, rows.end);
        out.samples.clear();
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
        let mut sampler = PixelSampler::new(self.sampling, k.width as usize);
        for (yy, row) in out.rows.iter_mut().enumerate() {
            if row.0 >= row.1 {
                *row = (0, 0, out.samples.len());
                continue;
            }
            row.2 = out.samples.len();
            for x in row.0..row.1 {
                sampler.pixel(x, by + yy);
                for s in 0..samples {
                    let (rng, u, v) = sampler.sample(s as u32);
                    out.samples.push(BandSample {
                        rng,
                        u,
                        v,
                        dir: ((u - k.cx) / k.fx, (v - k.cy) / k.fy),
                        t: 0.0,
                        triangle: NO_HIT,
                    });
                }
            }
        }
        for &(ti, y, lo, hi) in &out.spans {
            let t = &self.tris[ti as usize];
            let [(a0, b0, c0), (a1, b1, c1), (a2, b2, c2)] = t.edge_fns;
            let (row_lo, _, row_start) = out.rows[y as usize - by];
            let first = row_start + (lo as usize - row_lo) * samples;
            let last = row_start + (hi as usize + 1 - row_lo) * samples;
            let (n, d) = (t.n, t.d);
            for sample in &mut out.samples[first..last] {
                let (u, v) = (sample.u, sample.v);
                let e0 = a0 * u + b0 * v + c0;
                let e1 = a1 * u + b1 * v + c1;
                let e2 = a2 * u + b2 * v + c2;
                if e0 < 0.0 || e1 < 0.0 || e2 < 0.0 {
                    continue;
                }
                let nd = n.x * sample.dir.0 + n.y * sample.dir.1 + n.z;
                if nd >= 0.0 {
                    continue;
                }
                // The depth along the unnormalised direction (the ray distance over |dir|, the
                // same factor for all of the sample's triangles).
                let depth = d / nd;
                let better = sample.triangle == NO_HIT
                    || depth < sample.t
                    || (depth == sample.t && t.id < sample.triangle);
                if better {
                    sample.t = depth;
                    sample.triangle = t.id;
                }
            }
        }
    }
}

/// `x.floor()` for the pixel coordinates here (|x| < 2⁶²), without a library call.
#[inline]
fn floor(x: f64) -> f64 {
    let f = x as i64 as f64;
    if f > x { f - 1.0 } else { f }
}

/// One band's rasterised samples, with the buffers reused from band to band.
#[derive(Default)]
pub(super) struct Band {
    /// Per row of the band: its first and one-past-last column that holds samples, and where
    /// its samples start in `samples`.
    rows: Vec<(usize, usize, usize)>,
    /// The samples of each row's columns in order, `samples_per_pixel` each, samples innermost.
    samples: Vec<BandSample>,
    /// (triangle, row, first and last column) of every triangle's row.
    spans: Vec<(u32, u32, u32, u32)>,
}

impl Band {
    /// Row `yy` of the band (from its first): its columns `x0..x1` and their samples.
    pub(super) fn row(&self, yy: usize) -> (std::ops::Range<usize>, &[BandSample]) {
        let (x0, x1, start) = self.rows[yy];
        let n = self.samples.len();
        let end = self.rows.get(yy + 1).map_or(n, |r| r.2);
        (x0..x1, &self.samples[start..end])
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
                for (slot, sample) in slots[first..].iter_mut().zip(band_row) {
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
