//! Camera-ray visibility by rasterisation: for every sample ray of a frame, the nearest
//! front-facing triangle, the same answer [`super::bvh::Bvh::closest`] gives, found by scanning
//! each triangle's footprint instead of walking the hierarchy per ray.
//!
//! All camera rays start at one point, so "which triangle does this ray meet first" is a
//! z-buffer over the sample positions: project each triangle once, test the samples inside its
//! pixel bounds with edge functions (in `f64`, on the sample's exact jittered position), and keep
//! the smallest ray distance `t` (ties to the lower triangle index, so the result does not depend
//! on the order of work). `t` is solved exactly on the triangle's plane along the sample's ray.
//! Rows of the image are split into bands processed in parallel; each band owns its samples.
//! Triangles that reach behind the camera make the whole frame fall back to ray casting.

use nalgebra::Vector3;
use rayon::prelude::*;

use super::trace::{PixelSampler, SampleRng, Sampling, Scene};
use crate::camera::Intrinsics;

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
struct Projected {
    id: u32,
    bounds: (f64, f64, f64, f64),
    /// Projected corners.
    p: [(f64, f64); 3],
    /// Plane in camera coordinates: n·X = d.
    n: Vector3<f64>,
    d: f64,
}

/// One sample of a band: its random stream after the jitter, its jittered position, and the
/// nearest hit `(t, triangle)`.
#[derive(Clone, Copy, Debug)]
pub(super) struct BandSample {
    pub rng: SampleRng,
    pub u: f64,
    pub v: f64,
    pub hit: Option<(f64, u32)>,
}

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
            .iter()
            .map(|p| rt * (Vector3::new(p[0] as f64, p[1] as f64, p[2] as f64) - eye))
            .collect();
        if cam.iter().any(|c| c.z < NEAR_M) {
            return None;
        }
        // Front-facing triangles with their pixel bounds and edge data.
        let tris: Vec<Projected> = mesh
            .triangles
            .iter()
            .enumerate()
            .filter_map(|(i, t)| {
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
                Some(Projected {
                    id: i as u32,
                    bounds,
                    p,
                    n,
                    d,
                })
            })
            .collect();
        // Each band's triangles: those whose pixel bounds (widened by the half-pixel jitter)
        // reach its rows and the rectangle's columns.
        let band_count = (y1 - y0).div_ceil(BAND_ROWS);
        let mut band_tris: Vec<Vec<u32>> = vec![Vec::new(); band_count];
        for (k, t) in tris.iter().enumerate() {
            let (bx0, by0, bx1, by1t) = t.bounds;
            if bx1 < x0 as f64 - 0.5 || bx0 > x1 as f64 - 0.5 {
                continue;
            }
            for (b, list) in band_tris.iter_mut().enumerate() {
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

    /// Rasterises band `b` into `out` (its rows × the rectangle's columns × samples, row-major,
    /// samples innermost): every sample's stream, position and nearest front face.
    pub(super) fn band(&self, b: usize, out: &mut Vec<BandSample>) {
        let k = &self.k;
        let samples = self.samples;
        let (x0, _, x1, _) = self.rect;
        let rows = self.band_rows(b);
        let (by, by1) = (rows.start, rows.end);
        out.clear();
        let mut sampler = PixelSampler::new(self.sampling, k.width as usize);
        for y in by..by1 {
            for x in x0..x1 {
                sampler.pixel(x, y);
                for s in 0..samples {
                    let (rng, u, v) = sampler.sample(s as u32);
                    out.push(BandSample {
                        rng,
                        u,
                        v,
                        hit: None,
                    });
                }
            }
        }
        for &ti in &self.band_tris[b] {
            let t = &self.tris[ti as usize];
            // Jitter reaches half a pixel beyond a pixel's centre.
            let (bx0, by0, bx1, by1t) = t.bounds;
            let ya = ((by0 - 0.5).floor().max(by as f64)) as usize;
            let yb = ((by1t + 0.5).ceil().min((by1 - 1) as f64)) as usize;
            let xa = ((bx0 - 0.5).floor().max(x0 as f64)) as usize;
            let xb = ((bx1 + 0.5).ceil().min((x1 - 1) as f64)) as usize;
            // Edge functions, oriented so that inside is ≥ 0 for either winding on screen.
            let [(ax, ay), (bxp, byp), (cx, cy)] = t.p;
            let area = (bxp - ax) * (cy - ay) - (byp - ay) * (cx - ax);
            if area == 0.0 {
                continue;
            }
            let sgn = area.signum();
            for y in ya..=yb {
                for x in xa..=xb {
                    let base = ((y - by) * (x1 - x0) + (x - x0)) * samples;
                    for sample in &mut out[base..base + samples] {
                        let (u, v) = (sample.u, sample.v);
                        let e0 = sgn * ((bxp - ax) * (v - ay) - (byp - ay) * (u - ax));
                        let e1 = sgn * ((cx - bxp) * (v - byp) - (cy - byp) * (u - bxp));
                        let e2 = sgn * ((ax - cx) * (v - cy) - (ay - cy) * (u - cx));
                        if e0 < 0.0 || e1 < 0.0 || e2 < 0.0 {
                            continue;
                        }
                        let dir = Vector3::new((u - k.cx) / k.fx, (v - k.cy) / k.fy, 1.0);
                        let nd = t.n.dot(&dir);
                        if nd >= 0.0 {
                            continue;
                        }
                        let dist = t.d / nd * dir.norm();
                        let better = match sample.hit {
                            None => true,
                            Some((best, id)) => dist < best || (dist == best && t.id < id),
                        };
                        if better {
                            sample.hit = Some((dist, t.id));
                        }
                    }
                }
            }
        }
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
            let mut band = Vec::new();
            raster.band(b, &mut band);
            for (slot, sample) in local.iter_mut().zip(&band) {
                *slot = sample.hit;
            }
        });
    Some(Visibility {
        rect,
        samples,
        hits,
    })
}
