//! Shadow rays towards one direction without walking the hierarchy: each point needs only the
//! few triangles that lie across its line towards the light and reach above it.
//!
//! Project the mesh along the light's direction `ŝ` onto a grid in the plane across it. A ray
//! from a point towards any direction in the cone climbs in `w = p·ŝ` and drifts across at most
//! the cone's tangent times its climb (plus the ray's start offset); to reach a triangle it
//! climbs at most from the scene's lowest `w` to the triangle's highest, so each triangle has
//! its own `drift` metres (a low one less than a high one: on the bench frame's Sun grid this
//! cut the entries from 136k to 102k). So each cell lists every triangle that could block a ray
//! starting in it: with back-face culling only triangles facing away from the light (`n·ŝ`
//! below `sin` of the cone's radius) can, and only those whose projection comes within their
//! `drift` of the cell (row by row of cells, the triangle's extent over the row's strip); with
//! each, the highest `w` its plane reaches over the cell widened by its `drift`, lowered by the
//! climb a ray needs to drift across from the cell to the triangle's bounds (`1/tan` metres of
//! climb per metre across: a cell that only the widening reaches lists the triangle far below
//! its top; on the bench frame this took a quarter of the lit points' list scans), and per cell
//! the highest of these. A point is shadowed exactly when one of its cell's triangles that reaches
//! above it (by more than the start offset) meets its ray, by the same `f32` Möller–Trumbore test
//! the hierarchy uses; so the answer is the hierarchy's (`tests::grid_answers_as_the_hierarchy`: no
//! disagreement in 27,149 rays), and a point above its cell's highest blocker is lit without
//! reading the list (8,882 of 15,143 lit points in
//! `tests::clear_is_never_said_of_a_shadowed_point`). Neighbouring points are mostly
//! shadowed by the same triangle, so the caller's last blocker is tried first
//! (`CellQuery::occluded`; 75.6k of a VIS frame's 99k shadowed queries ended there, counted
//! with 384 cells). A whole triangle whose lowest point lies above every cell it reaches is lit
//! without a query per point ([`ShadowGrid::clear_over`]; it spared 43 % of the bench frame's
//! Sun queries). On x86-64 a list's heights are compared with the point's four at a time, and
//! the listed triangles that reach above the point are tested four at a time in SSE
//! (`sse::hits`), lane by lane the scalar test's operations, so the same answers
//! (`tests::four_lane_test_answers_as_the_scalar_test`) without its early exits' mispredicted
//! branches. (A lit point's scan on the bench frame reads 46 heights, 5 of them above it: the
//! heights are kept apart from the triangle indices, and read four to a compare.)
//!
//! The grid is built in parallel and comes out the same for any number of threads: chunks of
//! triangles give their footprints and row runs in the mesh's order, and bands of cell rows fill
//! their own contiguous part of the lists from those runs in that order. Each of a frame's two
//! grids was built on one thread; on 2 threads the bench frame's render is 0.1–0.4 ms faster in
//! parallel (six interleaved runs against the same code with the one-thread build, all six
//! faster), and the gain grows with more threads than grids.

use nalgebra::Vector3;
use rayon::prelude::*;

use super::bvh::{Ray, Tri};
use super::mesh::Mesh;
use crate::num::{larger, smaller};

/// Cells across the larger side of the projected scene (at most). Fewer cells mean fewer
/// entries to build each frame and longer lists to read: 192 rendered the VIS bench frame
/// fastest of 96–384 (per frame, 4 ms of single-thread CPU for both grids against 10 ms at 384).
const GRID_CELLS: f64 = 192.0;
/// Smallest cell, m.
const MIN_CELL_M: f64 = 0.01;

/// The per-direction grid of possible blockers.
#[derive(Clone, Debug)]
pub struct ShadowGrid {
    dir: Vector3<f64>,
    u: Vector3<f64>,
    v: Vector3<f64>,
    origin: (f64, f64),
    /// `1 / cell` (the cell's side, m): a point's cell from a product (a point that rounds into
    /// a neighbour lies within rounding of their border, well within every list's slack).
    inv_cell: f64,
    nx: usize,
    ny: usize,
    /// Where each cell's blockers start in `heights` and `ids` (`nx·ny + 1` offsets).
    start: Vec<u32>,
    /// Per cell, every triangle a ray starting in the cell could meet, in the mesh's order
    /// (sorting them by height cost more to build than it saved: 1.7 ms of one thread's time
    /// more on the bench frame's Sun grid): its highest `w` over the cells such a ray may
    /// cross, rounded up to `f32`, then [`LIST_PAD`] entries of −∞ so that four heights can be
    /// read from any list's place; and apart from the heights (which a query reads all of),
    /// the mesh triangle indices (which it reads for the few that reach above the point).
    heights: Vec<f32>,
    ids: Vec<u32>,
    /// Per cell, the highest of its blockers' heights (−∞ for none): a point above it is clear
    /// without reading the list.
    top: Vec<f32>,
    /// A point must lie this far above a blocker's top for it to be ruled out, m.
    margin: f64,
}

/// Heights past the last list's end, so that a read of four from any list's place stays
/// within the array.
const LIST_PAD: usize = 3;

/// What the grid knows about one point: its cell's blockers and how high one must reach.
#[derive(Clone, Copy, Debug)]
pub(super) struct CellQuery<'a> {
    /// The list's heights and, after its own (as many as `ids`), up to [`LIST_PAD`] more (of
    /// the next lists, or the padding).
    heights: &'a [f32],
    ids: &'a [u32],
    top: f32,
    limit: f64,
}

impl CellQuery<'_> {
    /// `true` when no ray from the point within the cone can meet the mesh (exact).
    pub(super) fn clear(&self) -> bool {
        (self.top as f64) < self.limit
    }

    /// Whether `ray` (from the point offset off its surface, within the cone) meets a triangle
    /// of `tris` (the mesh's, in its order), testing only those that reach above the point: the
    /// same answer as [`super::bvh::Bvh::occluded`].
    ///
    /// `last` is a triangle that stopped an earlier ray (`u32::MAX` for none), tried first:
    /// neighbouring points are mostly shadowed by the same one. Any triangle that meets the ray
    /// is among the listed ones, so trying it first changes nothing but the time. On return it
    /// holds the triangle that stopped this ray, if any did.
    pub(super) fn occluded(&self, ray: &Ray, tris: &[Tri], last: &mut u32) -> bool {
        if self.clear() {
            return false;
        }
        if tris
            .get(*last as usize)
            .is_some_and(|t| t.intersect(ray, ray.t_max).is_some())
        {
            return true;
        }
        // `h as f64 >= limit` exactly when `h >= limit` rounded up to `f32`.
        let limit = round_up_f32(self.limit);
        #[cfg(target_arch = "x86_64")]
        {
            // The triangles that reach above the point, found four heights at a time (a lit
            // point's scan of the bench frame's Sun grid reads 46 heights, of which 5 reach
            // above it) and tested four at a time, in the list's order: the first that meets the
            // ray is the one a scan one by one stops at.
            let mut batch = [0u32; 4];
            let mut n = 0;
            let len = self.ids.len();
            let mut k = 0;
            while k < len {
                let mut above = sse::at_least(&self.heights[k..k + 4], limit);
                // Only the list's own heights (the last four may reach past its end).
                if len - k < 4 {
                    above &= (1 << (len - k)) - 1;
                }
                while above != 0 {
                    batch[n] = self.ids[k + above.trailing_zeros() as usize];
                    above &= above - 1;
                    n += 1;
                    if n == 4 {
                        if let Some(j) = sse::first_hit(ray, tris, &batch) {
                            *last = batch[j];
                            return true;
                        }
                        n = 0;
                    }
                }
                k += 4;
            }
            first_meeting(ray, tris, batch[..n].iter().copied(), last)
        }
        #[cfg(not(target_arch = "x86_64"))]
        first_meeting(
            ray,
            tris,
            (self.heights.iter().zip(self.ids))
                .filter(|b| *b.0 >= limit)
                .map(|b| *b.1),
            last,
        )
    }
}

/// Whether one of the triangles `ids` (of `tris`) meets `ray`, tried one by one in order; the
/// first that does becomes `last`.
#[inline]
fn first_meeting(
    ray: &Ray,
    tris: &[Tri],
    ids: impl IntoIterator<Item = u32>,
    last: &mut u32,
) -> bool {
    match ids
        .into_iter()
        .find(|&id| tris[id as usize].intersect(ray, ray.t_max).is_some())
    {
        Some(id) => {
            *last = id;
            true
        }
        None => false,
    }
}

/// [`Tri::intersect`] of one ray against four triangles at once in SSE (x86-64's baseline, so
/// no runtime check): each lane takes the scalar test's operations in its order, and its exits
/// as they stand (so a NaN goes the same way), without the early exits whose branches
/// mispredicted often in the shadow lists. The four triangles' nine values are loaded as three
/// 16-byte rows each and transposed into lanes.
#[cfg(target_arch = "x86_64")]
mod sse {
    use std::arch::x86_64::*;

    use super::super::bvh::{Ray, Tri};

    /// Bit `k` set when `h[k] >= limit` (of the first four of `h`; ordered, false for a NaN, as
    /// the scalar comparison).
    #[inline]
    pub(super) fn at_least(h: &[f32], limit: f32) -> u32 {
        assert!(h.len() >= 4, "four heights to read");
        // SAFETY: SSE is part of x86-64; four f32 are read from a slice that holds them.
        unsafe {
            _mm_movemask_ps(_mm_cmpge_ps(_mm_loadu_ps(h.as_ptr()), _mm_set1_ps(limit))) as u32
        }
    }

    /// The lowest `k` with `tris[batch[k]]` met by `ray`, if any.
    #[inline]
    pub(super) fn first_hit(ray: &Ray, tris: &[Tri], batch: &[u32; 4]) -> Option<usize> {
        let bits = hit_bits(ray, tris, batch);
        (bits != 0).then(|| bits.trailing_zeros() as usize)
    }

    /// Bit `k` set when `ray` meets `tris[batch[k]]`.
    #[inline]
    pub(super) fn hit_bits(ray: &Ray, tris: &[Tri], batch: &[u32; 4]) -> i32 {
        let t = batch.map(|id| &tris[id as usize]);
        // SAFETY: SSE is part of x86-64; each load reads 16 bytes at offset 0 or 16 of a
        // 36-byte `#[repr(C)]` `Tri` (nine f32: a, e1, e2), within it.
        unsafe { hits(ray, t) }
    }

    /// A bit per lane: whether `ray` meets `t[k]`.
    ///
    /// SAFETY (caller): none beyond SSE, which x86-64 has.
    #[inline]
    #[target_feature(enable = "sse")]
    unsafe fn hits(ray: &Ray, t: [&Tri; 4]) -> i32 {
        let base = t.map(|t| t as *const Tri as *const f32);
        // Rows (a.x, a.y, a.z, e1.x), (e1.y, e1.z, e2.x, e2.y) and e2.z of each triangle.
        // SAFETY: within each 36-byte triangle (see the caller).
        let (mut r0, mut r1, mut r2, mut r3) = unsafe {
            (
                _mm_loadu_ps(base[0]),
                _mm_loadu_ps(base[1]),
                _mm_loadu_ps(base[2]),
                _mm_loadu_ps(base[3]),
            )
        };
        _MM_TRANSPOSE4_PS(&mut r0, &mut r1, &mut r2, &mut r3);
        let (ax, ay, az, e1x) = (r0, r1, r2, r3);
        // SAFETY: as above, at offset 16.
        let (mut r0, mut r1, mut r2, mut r3) = unsafe {
            (
                _mm_loadu_ps(base[0].add(4)),
                _mm_loadu_ps(base[1].add(4)),
                _mm_loadu_ps(base[2].add(4)),
                _mm_loadu_ps(base[3].add(4)),
            )
        };
        _MM_TRANSPOSE4_PS(&mut r0, &mut r1, &mut r2, &mut r3);
        let (e1y, e1z, e2x, e2y) = (r0, r1, r2, r3);
        let e2z = _mm_set_ps(t[3].e2z(), t[2].e2z(), t[1].e2z(), t[0].e2z());
        let [dx, dy, dz] = ray.dir.map(|x| _mm_set1_ps(x));
        let [ox, oy, oz] = ray.origin.map(|x| _mm_set1_ps(x));
        let (mul, sub, add) = (_mm_mul_ps, _mm_sub_ps, _mm_add_ps);
        // p = d × e2, det = e1·p, s = o − a, u = s·p, q = s × e1, v = d·q, t = e2·q · (1/det),
        // each sum and product in the scalar test's order.
        let px = sub(mul(dy, e2z), mul(dz, e2y));
        let py = sub(mul(dz, e2x), mul(dx, e2z));
        let pz = sub(mul(dx, e2y), mul(dy, e2x));
        let det = add(add(mul(e1x, px), mul(e1y, py)), mul(e1z, pz));
        let (sx, sy, sz) = (sub(ox, ax), sub(oy, ay), sub(oz, az));
        let u = add(add(mul(sx, px), mul(sy, py)), mul(sz, pz));
        let qx = sub(mul(sy, e1z), mul(sz, e1y));
        let qy = sub(mul(sz, e1x), mul(sx, e1z));
        let qz = sub(mul(sx, e1y), mul(sy, e1x));
        let v = add(add(mul(dx, qx), mul(dy, qy)), mul(dz, qz));
        let tt = mul(
            add(add(mul(e2x, qx), mul(e2y, qy)), mul(e2z, qz)),
            _mm_div_ps(_mm_set1_ps(1.0), det),
        );
        let zero = _mm_setzero_ps();
        // The scalar exits: det ≤ 0, u < 0, u > det, v < 0, u + v > det (ordered comparisons,
        // false for a NaN, as there).
        let missed = _mm_or_ps(
            _mm_or_ps(_mm_cmple_ps(det, zero), _mm_cmplt_ps(u, zero)),
            _mm_or_ps(
                _mm_or_ps(_mm_cmpgt_ps(u, det), _mm_cmplt_ps(v, zero)),
                _mm_cmpgt_ps(add(u, v), det),
            ),
        );
        let inside = _mm_and_ps(
            _mm_cmpgt_ps(tt, _mm_set1_ps(ray.t_min)),
            _mm_cmplt_ps(tt, _mm_set1_ps(ray.t_max)),
        );
        _mm_movemask_ps(_mm_andnot_ps(missed, inside))
    }
}

/// One triangle's footprint on the grid: its cell range and the height of its plane.
struct Footprint {
    i0: usize,
    i1: usize,
    j0: usize,
    j1: usize,
    wmax: f64,
    /// How far across a ray may drift before it reaches the triangle, m: the cone's tangent
    /// times the most it can climb to get there, from the scene's lowest point to the
    /// triangle's highest, plus the ray's start offset (at most that of a ray climbing the
    /// scene's whole depth, for which the grid's border leaves room).
    drift: f64,
    /// `w = gu·a + gv·b + h` when the triangle is not seen edge-on.
    plane: Option<(f64, f64, f64)>,
    /// The projected corners `(a, b)`, and their bounds `(a0, a1, b0, b1)`.
    corners: [(f64, f64); 3],
    bounds: (f64, f64, f64, f64),
    /// Per edge `k` (from corner `k` to the next), `da/db` along it: where it crosses a row's
    /// border (a horizontal edge never crosses one, and its value is never read).
    slopes: [f64; 3],
}

/// How far off its triangle rounding may put a point computed on it, m
/// ([`ShadowGrid::clear_over`]): far above the rounding of a camera ray's hit (≈ 1e-15 m at
/// 10 m).
pub const ON_TRIANGLE_SLACK_M: f64 = 1e-6;

/// Slack on the distance from a triangle's projection within which cells list it, m: far
/// above the rounding of the projection (≈ 1e-15 m) and of `f32` ray tests (≈ 1 µm at 10 m).
const FOOTPRINT_SLACK_M: f64 = 1e-5;

/// Slack on a plane's height over a cell, m: far above the rounding of the sums that give it
/// (≈ 1e-15 m at 10 m), so the listed height is never below the plane's.
const HEIGHT_SLACK_M: f64 = 1e-9;

impl Footprint {
    /// The footprint of the triangle with projected corners `c` (`(a, b, w)` each) on grid `g`:
    /// the cells within its `drift` of its bounds (a ray from any of them may reach it).
    fn new(c: [(f64, f64, f64); 3], g: &Geometry) -> Self {
        let wmax = c[0].2.max(c[1].2).max(c[2].2);
        let drift = (wmax - g.low) * g.tan + g.margin;
        let (u0, u1) = (
            c[0].0.min(c[1].0).min(c[2].0),
            c[0].0.max(c[1].0).max(c[2].0),
        );
        let (v0, v1) = (
            c[0].1.min(c[1].1).min(c[2].1),
            c[0].1.max(c[1].1).max(c[2].1),
        );
        let (du1, dv1, dw1) = (c[1].0 - c[0].0, c[1].1 - c[0].1, c[1].2 - c[0].2);
        let (du2, dv2, dw2) = (c[2].0 - c[0].0, c[2].1 - c[0].1, c[2].2 - c[0].2);
        let det = du1 * dv2 - du2 * dv1;
        let plane = (det.abs() > 1e-12 * (du1.abs() + du2.abs() + dv1.abs() + dv2.abs()).powi(2))
            .then(|| {
                let gu = (dw1 * dv2 - dw2 * dv1) / det;
                let gv = (du1 * dw2 - du2 * dw1) / det;
                (gu, gv, c[0].2 - gu * c[0].0 - gv * c[0].1)
            });
        let (origin, cell) = (g.origin, g.cell);
        // The quotients are positive (the grid's origin lies more than `drift` beyond every
        // triangle), so truncation is the floor.
        let (i0, i1, j0, j1) = (
            ((u0 - drift - origin.0) / cell) as usize,
            (((u1 + drift - origin.0) / cell) as usize).min(g.nx - 1),
            ((v0 - drift - origin.1) / cell) as usize,
            (((v1 + drift - origin.1) / cell) as usize).min(g.ny - 1),
        );
        let corners = c.map(|(a, b, _)| (a, b));
        let mut f = Self {
            i0,
            i1,
            j0,
            j1,
            wmax,
            drift,
            plane,
            corners,
            bounds: (u0, u1, v0, v1),
            slopes: [0.0; 3],
        };
        // Only a footprint that `row` trims reads its edges' slopes.
        if !f.narrow() {
            f.slopes = std::array::from_fn(|k| {
                let (p, q) = (corners[k], corners[(k + 1) % 3]);
                (q.0 - p.0) / (q.1 - p.1)
            });
        }
        f
    }

    /// Too few cells across (fewer than three either way) for the triangle's shape to leave
    /// any of its range's cells out: [`Self::row`] takes the whole range.
    fn narrow(&self) -> bool {
        self.i1 - self.i0 < 2 || self.j1 - self.j0 < 2
    }

    /// The highest `w` the triangle reaches over the cells of row `j` from column `i0` on,
    /// each widened by the footprint's `drift` (where a ray from the cell may go to reach it):
    /// `(first, step)`, the height over column `i0 + n` being at most `first + n·step` (and never
    /// above the triangle's highest corner, [`Self::height`]). The plane's maximum over a widened
    /// cell is at one of its corners; the sums' rounding (the step's included, over a row's few
    /// hundred cells at most) is far below [`HEIGHT_SLACK_M`].
    fn row_heights(&self, i0: usize, j: usize, g: &Geometry) -> (f64, f64) {
        match self.plane {
            Some((gu, gv, h)) => {
                let cu = g.origin.0 + i0 as f64 * g.cell - self.drift;
                let cv = g.origin.1 + j as f64 * g.cell - self.drift;
                let span = g.cell + 2.0 * self.drift;
                let hu = if gu > 0.0 { cu + span } else { cu };
                let hv = if gv > 0.0 { cv + span } else { cv };
                (gu * hu + gv * hv + h + HEIGHT_SLACK_M, gu * g.cell)
            }
            None => (self.wmax, 0.0),
        }
    }

    /// The height listed for column `i = i0 + n` of a row with [`Self::row_heights`] `(first,
    /// step)`, whose cells lie `gap_v` across from the triangle's bounds (0 on the rows they
    /// cover): the plane's bound, capped at the highest corner, less the climb that a ray
    /// needs to drift from the cell to the triangle ([`Geometry::climb`]), rounded up to `f32`.
    #[inline]
    fn height(
        &self,
        (first, step): (f64, f64),
        (n, i): (usize, usize),
        gap_v: f64,
        g: &Geometry,
    ) -> f32 {
        let (a0, a1, _, _) = self.bounds;
        let gap_u = g.gap(g.origin.0, i, (a0, a1));
        round_up_f32(smaller(first + n as f64 * step, self.wmax) - g.climb(larger(gap_u, gap_v)))
    }

    /// How far across the strip of cell row `j` lies from the triangle's bounds, m (0 when
    /// they overlap).
    fn gap_v(&self, j: usize, g: &Geometry) -> f64 {
        let (_, _, b0, b1) = self.bounds;
        g.gap(g.origin.1, j, (b0, b1))
    }

    /// The columns `i0..=i1` of cell row `j` within `drift` (L∞, plus the slack) of the
    /// triangle's projection, or `None`: the triangle's extent in `a` over the row's strip of
    /// `b` widened by `drift`, widened by `drift` in turn.
    fn row(&self, j: usize, g: &Geometry) -> Option<(usize, usize)> {
        if self.narrow() {
            return Some((self.i0, self.i1));
        }
        let (origin, cell) = (g.origin, g.cell);
        let pad = self.drift + FOOTPRINT_SLACK_M;
        let (lo, hi) = (
            origin.1 + j as f64 * cell - pad,
            origin.1 + (j + 1) as f64 * cell + pad,
        );
        let (mut a0, mut a1) = (f64::INFINITY, f64::NEG_INFINITY);
        let c = &self.corners;
        for k in 0..3 {
            let (p, q) = (c[k], c[(k + 1) % 3]);
            if (lo..=hi).contains(&p.1) {
                a0 = smaller(a0, p.0);
                a1 = larger(a1, p.0);
            }
            for edge in [lo, hi] {
                if (p.1 - edge) * (q.1 - edge) < 0.0 {
                    let a = p.0 + (edge - p.1) * self.slopes[k];
                    a0 = smaller(a0, a);
                    a1 = larger(a1, a);
                }
            }
        }
        if a0 > a1 {
            return None;
        }
        // Truncation is the floor here: the grid's origin lies beyond every triangle. (A
        // product by `1/cell` may round a column's border either way: far within the slack.)
        let i0 = (((a0 - pad - origin.0) * g.inv_cell).max(0.0) as usize).max(self.i0);
        let i1 = (((a1 + pad - origin.0) * g.inv_cell).max(0.0) as usize).min(self.i1);
        (i0 <= i1).then_some((i0, i1))
    }
}

/// `x` rounded up to `f32`: the least `f32` not below it (for finite `x` within `f32`'s
/// range), without the branch of a compare and `next_up`, which went either way about as
/// often in the grid's fill.
#[inline]
fn round_up_f32(x: f64) -> f32 {
    // Adding zero turns −0.0 into +0.0, so that a step up from zero goes to the positive side.
    let r = x as f32 + 0.0;
    let bits = r.to_bits();
    let below = ((r as f64) < x) as u32;
    // A step up: the magnitude grows by one unit in the last place for a positive number and
    // shrinks by one for a negative one (`1` or `−1` in two's complement).
    let step = 1u32.wrapping_sub((bits >> 31) << 1);
    f32::from_bits(bits.wrapping_add(below.wrapping_mul(step)))
}

/// Where a grid's cells lie: the corner of cell (0, 0) and the cells' side, m, and the cells
/// across and down; with what a footprint's drift comes from: the scene's lowest `w`, m, the
/// tangent of the cone's radius (and its inverse, 0 for a hard cone) and the ray's start
/// offset, m.
struct Geometry {
    origin: (f64, f64),
    cell: f64,
    inv_cell: f64,
    nx: usize,
    ny: usize,
    low: f64,
    tan: f64,
    inv_tan: f64,
    margin: f64,
}

impl Geometry {
    /// How far cell `k` along one axis (cells from `origin` on) lies from the interval
    /// `(lo, hi)` on it, m (0 when they overlap).
    #[inline]
    fn gap(&self, origin: f64, k: usize, (lo, hi): (f64, f64)) -> f64 {
        let c = origin + k as f64 * self.cell;
        larger(larger(c - hi, lo - (c + self.cell)), 0.0)
    }

    /// How far a ray from a cell must climb before it can meet a triangle whose bounds lie
    /// `gap` across from the cell (L∞, so at most their true distance), m: its start lies
    /// within the start offset of the point, across and below, and from there it drifts across
    /// at most `tan` per metre it climbs, so it meets the triangle only at heights at least
    /// `(gap − margin)/tan` above its start. A point is blocked by the triangle only if it lies
    /// this much below the triangle's highest point over its cell (the query's limit takes the
    /// offset below); so that is the triangle's height listed for the cell. Less the slack
    /// (whose 1e-5 m, at the Sun disc's `1/tan` ≈ 215, also covers the product's rounding by
    /// far), and 0 for a hard cone (whose lists hold only triangles within the offset).
    #[inline]
    fn climb(&self, gap: f64) -> f64 {
        larger(gap - self.margin - FOOTPRINT_SLACK_M, 0.0) * self.inv_tan
    }
}

/// A footprint's cells on one row: columns `i0..=i1` of row `j`, for footprint `footprint` of
/// its chunk.
struct Run {
    footprint: u32,
    j: u32,
    i0: u32,
    i1: u32,
}

/// A chunk of triangles' footprints (with their mesh indices) and, per band of cell rows, their
/// runs on those rows, both in the mesh's order.
struct ChunkRuns {
    footprints: Vec<(u32, Footprint)>,
    runs: Vec<Vec<Run>>,
}

/// Triangles per parallel chunk of footprints.
const BUILD_CHUNK: usize = 2048;
/// Bands of cell rows whose entries are filled in parallel: more than the threads, for the
/// bands' unequal loads.
const FILL_BANDS: usize = 8;

impl ShadowGrid {
    /// The grid of `mesh` (with its unit `normals`) for rays towards unit `dir` or anywhere
    /// within `cone_radius` (rad) of it; `margin` is how far below the point a blocker may reach
    /// and still be ignored (the shadow ray's start offset).
    pub fn new(
        mesh: &Mesh,
        normals: &[Vector3<f64>],
        dir: &Vector3<f64>,
        cone_radius: f64,
        margin: f64,
    ) -> Self {
        let dir = dir.normalize();
        let (u, v) = super::perpendicular_pair(&dir);
        let proj: Vec<(f64, f64, f64)> = mesh
            .positions
            .par_iter()
            .with_min_len(4096)
            .map(|p| {
                let p = Vector3::new(p[0] as f64, p[1] as f64, p[2] as f64);
                (p.dot(&u), p.dot(&v), p.dot(&dir))
            })
            .collect();
        let (mut lo, mut hi) = (
            (f64::INFINITY, f64::INFINITY, f64::INFINITY),
            (f64::NEG_INFINITY, f64::NEG_INFINITY, f64::NEG_INFINITY),
        );
        for &(a, b, c) in &proj {
            lo = (lo.0.min(a), lo.1.min(b), lo.2.min(c));
            hi = (hi.0.max(a), hi.1.max(b), hi.2.max(c));
        }
        if proj.is_empty() {
            lo = (0.0, 0.0, 0.0);
            hi = (0.0, 0.0, 0.0);
        }
        let extent = (hi.0 - lo.0).max(hi.1 - lo.1);
        let cell = (extent / GRID_CELLS).max(MIN_CELL_M);
        // A ray climbing the whole depth of the scene drifts at most depth·tan(radius) sideways.
        let tan = cone_radius.tan();
        let drift = (hi.2 - lo.2) * tan + margin;
        let reach = (drift / cell).ceil() as usize;
        let pad = 2 * reach + 1;
        let origin = (lo.0 - pad as f64 * cell, lo.1 - pad as f64 * cell);
        let nx = ((hi.0 - origin.0) / cell).ceil() as usize + pad + 1;
        let ny = ((hi.1 - origin.1) / cell).ceil() as usize + pad + 1;
        let blocking = cone_radius.sin() + 1e-9;
        let geometry = Geometry {
            origin,
            cell,
            inv_cell: 1.0 / cell,
            nx,
            ny,
            low: lo.2,
            tan,
            inv_tan: if tan > 0.0 { 1.0 / tan } else { 0.0 },
            margin,
        };
        // With back-face culling only triangles turned away from the light can block. Chunks of
        // triangles in parallel, each with its footprints and their row runs of cells (most
        // footprints span a few rows), kept in the mesh's order.
        let band_rows = ny.div_ceil(FILL_BANDS);
        let chunks: Vec<ChunkRuns> = mesh
            .triangles
            .par_chunks(BUILD_CHUNK)
            .zip(normals.par_chunks(BUILD_CHUNK))
            .enumerate()
            .map(|(k, (tris, normals))| {
                let mut footprints = Vec::with_capacity(tris.len());
                // Each band's runs apart (see the entries below).
                let mut runs: Vec<Vec<Run>> = (0..ny.div_ceil(band_rows))
                    .map(|_| Vec::with_capacity(tris.len()))
                    .collect();
                for (i, (t, n)) in tris.iter().zip(normals).enumerate() {
                    if n.dot(&dir) >= blocking {
                        continue;
                    }
                    let f = Footprint::new(t.v.map(|v| proj[v as usize]), &geometry);
                    for j in f.j0..f.j1 + 1 {
                        if let Some((i0, i1)) = f.row(j, &geometry) {
                            runs[j / band_rows].push(Run {
                                footprint: footprints.len() as u32,
                                j: j as u32,
                                i0: i0 as u32,
                                i1: i1 as u32,
                            });
                        }
                    }
                    footprints.push(((k * BUILD_CHUNK + i) as u32, f));
                }
                ChunkRuns { footprints, runs }
            })
            .collect();
        // The counts per cell (as steps where a row's run starts and ends, summed), then the
        // offsets: each cell lists the triangles that come within `drift` of it.
        let mut steps = vec![0i32; nx * ny + 1];
        for r in chunks.iter().flat_map(|c| c.runs.iter().flatten()) {
            let row = r.j as usize * nx;
            steps[row + r.i0 as usize] += 1;
            steps[row + r.i1 as usize + 1] -= 1;
        }
        let mut start = vec![0u32; nx * ny + 1];
        let (mut count, mut total) = (0i32, 0u32);
        for (slot, step) in start[1..].iter_mut().zip(&steps) {
            count += step;
            total += count as u32;
            *slot = total;
        }
        // The entries, in parallel over bands of cell rows: a band's cells, and their entries,
        // are contiguous, so each task owns its part of both; each takes the runs on its rows
        // in the mesh's order, so every cell's list is in the mesh's order.
        let entries = start[nx * ny] as usize;
        let mut heights = vec![f32::NEG_INFINITY; entries + LIST_PAD];
        let mut ids = vec![0u32; entries];
        let mut top = vec![f32::NEG_INFINITY; nx * ny];
        let mut parts = Vec::with_capacity(FILL_BANDS);
        let (mut rest_h, mut rest_id, mut rest_top) =
            (&mut heights[..entries], &mut ids[..], &mut top[..]);
        for j0 in (0..ny).step_by(band_rows) {
            let j1 = (j0 + band_rows).min(ny);
            let first = start[j0 * nx];
            let len = (start[j1 * nx] - first) as usize;
            let (h, tail_h) = std::mem::take(&mut rest_h).split_at_mut(len);
            let (id, tail_id) = std::mem::take(&mut rest_id).split_at_mut(len);
            let (t, tail_top) = std::mem::take(&mut rest_top).split_at_mut((j1 - j0) * nx);
            (rest_h, rest_id, rest_top) = (tail_h, tail_id, tail_top);
            parts.push((parts.len(), j0..j1, first, h, id, t));
        }
        parts
            .into_par_iter()
            .for_each(|(band, rows, first, heights, ids, top)| {
                let base = rows.start * nx;
                let mut fill: Vec<u32> = start[base..rows.end * nx]
                    .iter()
                    .map(|&s| s - first)
                    .collect();
                for chunk in &chunks {
                    for r in &chunk.runs[band] {
                        let (id, f) = &chunk.footprints[r.footprint as usize];
                        let (j, i0) = (r.j as usize, r.i0 as usize);
                        let row_h = f.row_heights(i0, j, &geometry);
                        let gap_v = f.gap_v(j, &geometry);
                        let row = j * nx - base;
                        for (n, i) in (i0..r.i1 as usize + 1).enumerate() {
                            let c = row + i;
                            let h32 = f.height(row_h, (n, i), gap_v, &geometry);
                            let slot = &mut fill[c];
                            heights[*slot as usize] = h32;
                            ids[*slot as usize] = *id;
                            *slot += 1;
                            top[c] = larger(top[c], h32);
                        }
                    }
                }
            });
        Self {
            dir,
            u,
            v,
            origin,
            inv_cell: 1.0 / cell,
            nx,
            ny,
            start,
            heights,
            ids,
            top,
            margin,
        }
    }

    /// How many (cell, triangle) entries the grid holds.
    pub fn entries(&self) -> usize {
        self.ids.len()
    }

    /// The blockers of `p`'s cell and the height below which they cannot stop a ray from it;
    /// `None` when `p` lies outside the grid.
    #[inline]
    pub(super) fn query(&self, p: &Vector3<f64>) -> Option<CellQuery<'_>> {
        let (a, b, w) = self.project(p);
        let (fi, fj) = self.cell_coords(a, b);
        // Through `i64` (one instruction, where the saturating conversion to `usize` is a
        // branchy sequence): `fi` and `fj` are then ≥ 0 and far below 2⁶³.
        if !(fi >= 0.0 && fj >= 0.0 && fi < 1e18 && fj < 1e18) {
            return None;
        }
        let (i, j) = (fi as i64 as usize, fj as i64 as usize);
        if i >= self.nx || j >= self.ny {
            return None;
        }
        let c = j * self.nx + i;
        let (s, e) = (self.start[c] as usize, self.start[c + 1] as usize);
        Some(CellQuery {
            heights: &self.heights[s..e + LIST_PAD],
            ids: &self.ids[s..e],
            top: self.top[c],
            limit: w - self.margin,
        })
    }

    /// `p` across the light (`a`, `b`) and along it (`w`).
    #[inline]
    fn project(&self, p: &Vector3<f64>) -> (f64, f64, f64) {
        (p.dot(&self.u), p.dot(&self.v), p.dot(&self.dir))
    }

    /// The cell coordinates of `(a, b)` before truncation (both monotone in their argument).
    #[inline]
    fn cell_coords(&self, a: f64, b: f64) -> (f64, f64) {
        (
            (a - self.origin.0) * self.inv_cell,
            (b - self.origin.1) * self.inv_cell,
        )
    }

    /// `true` when no ray from `p` within the cone can meet the mesh (exact); `false` when the
    /// triangles must be asked.
    pub fn clear(&self, p: &Vector3<f64>) -> bool {
        self.query(p).is_some_and(|q| q.clear())
    }

    /// `true` when [`Self::clear`] holds for every point of the triangle with corners `c` and
    /// for every point within [`ON_TRIANGLE_SLACK_M`] of it (where rounding may put a point
    /// computed on it): its lowest corner, less the slack, lies above the highest blocker of
    /// every cell that its projection's bounds, widened by the slack, reach. A point's cell and
    /// limit come from the same rounded steps as in the grid's query (`project`, `cell_coords`),
    /// each monotone, so a point of the triangle falls in one of those cells with a limit no
    /// lower.
    pub fn clear_over(&self, c: &[Vector3<f64>; 3]) -> bool {
        let p = c.map(|q| self.project(&q));
        let s = ON_TRIANGLE_SLACK_M;
        let lowest = p[0].2.min(p[1].2).min(p[2].2) - s;
        let (a0, a1) = (
            p[0].0.min(p[1].0).min(p[2].0) - s,
            p[0].0.max(p[1].0).max(p[2].0) + s,
        );
        let (b0, b1) = (
            p[0].1.min(p[1].1).min(p[2].1) - s,
            p[0].1.max(p[1].1).max(p[2].1) + s,
        );
        let ((fi0, fj0), (fi1, fj1)) = (self.cell_coords(a0, b0), self.cell_coords(a1, b1));
        // Reaching off the grid, some point may go to the hierarchy: not for this test.
        if !(fi0 >= 0.0 && fj0 >= 0.0 && fi1 < self.nx as f64 && fj1 < self.ny as f64) {
            return false;
        }
        let limit = lowest - self.margin;
        let (i0, i1) = (fi0 as usize, fi1 as usize);
        (fj0 as usize..fj1 as usize + 1).all(|j| {
            self.top[j * self.nx + i0..j * self.nx + i1 + 1]
                .iter()
                .all(|&t| (t as f64) < limit)
        })
    }
}

#[cfg(test)]
mod tests {
    use nalgebra::Vector3;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    use crate::render::cloudsat;
    use crate::render::trace::Scene;

    /// A direction drawn uniformly in the cube [−1, 1]³, normalised.
    fn random_direction(rng: &mut ChaCha8Rng) -> Vector3<f64> {
        Vector3::new(
            rng.random_range(-1.0..1.0),
            rng.random_range(-1.0..1.0),
            rng.random_range(-1.0..1.0),
        )
        .normalize()
    }

    /// A uniform point of a random triangle of the target, with the triangle and its normal;
    /// `None` when that triangle faces away from `sun`.
    fn sun_facing_point(
        scene: &Scene,
        sun: &Vector3<f64>,
        rng: &mut ChaCha8Rng,
    ) -> Option<(usize, Vector3<f64>, Vector3<f64>)> {
        let mesh = &scene.target.mesh;
        let i = rng.random_range(0..mesh.triangles.len());
        let n = scene.normal(i);
        if n.dot(sun) <= 0.0 {
            return None;
        }
        Some((i, point_on(&mesh.corners(i), rng), n))
    }

    /// A cone far wider than the Sun's disc (≈ 3°), where a ray drifts across by tens of cells
    /// before it reaches a blocker at the model's far side: a footprint widened too little
    /// shows up here (the disc's own drift, ≈ 2 cm, is below a cell).
    const WIDE_CONE_RAD: f64 = 0.05;

    /// `body(rng, sun, cone, grid)` for each of `directions` random Sun directions and, for each,
    /// a hard, a disc-sized and a wide cone, with the grid of each; the directions and the
    /// body's draws come from `rng` in that order.
    fn for_each_grid(
        scene: &Scene,
        rng: &mut ChaCha8Rng,
        directions: usize,
        mut body: impl FnMut(&mut ChaCha8Rng, &Vector3<f64>, f64, &super::ShadowGrid),
    ) {
        for _ in 0..directions {
            let sun = random_direction(rng);
            for cone in [
                0.0,
                crate::render::vis::SUN_ANGULAR_RADIUS_RAD,
                WIDE_CONE_RAD,
            ] {
                body(rng, &sun, cone, &scene.shadow_grid(&sun, cone));
            }
        }
    }

    /// A uniform point of the triangle with corners `c`.
    fn point_on(c: &[Vector3<f64>; 3], rng: &mut ChaCha8Rng) -> Vector3<f64> {
        let (x, y): (f64, f64) = (rng.random(), rng.random());
        let (x, y) = if x + y > 1.0 {
            (1.0 - x, 1.0 - y)
        } else {
            (x, y)
        };
        c[0] + (c[1] - c[0]) * x + (c[2] - c[0]) * y
    }

    /// "Clear" must never be said of a point the hierarchy finds shadowed: random surface points
    /// of the CloudSat-like model, random Sun directions, hard, disc-sized and wide cones.
    #[test]
    fn clear_is_never_said_of_a_shadowed_point() {
        let scene = Scene::new(cloudsat());
        let mut rng = ChaCha8Rng::seed_from_u64(11);
        let (mut lit, mut cleared, mut checked) = (0usize, 0usize, 0usize);
        for_each_grid(&scene, &mut rng, 6, |rng, sun, _, grid| {
            for _ in 0..3000 {
                let Some((i, p, n)) = sun_facing_point(&scene, sun, rng) else {
                    continue;
                };
                let clear = grid.clear(&p);
                let shadowed = scene.shadowed(&p, &n, sun);
                assert!(
                    !(clear && shadowed),
                    "triangle {i}: the grid calls a shadowed point clear"
                );
                checked += 1;
                lit += !shadowed as usize;
                cleared += clear as usize;
            }
        });
        println!("{checked} sun-facing points: {lit} lit, {cleared} called clear by the grid");
        assert!(
            cleared > lit / 3,
            "the shortcut must take a fair share of the lit points"
        );
    }

    /// The grid's answer (its listed blockers, tested exactly) must be the hierarchy's for every
    /// ray within the cone: random surface points, random Sun directions, hard, disc-sized
    /// and wide cones, rays aimed anywhere in the cone (half of them at its rim). Measured: no
    /// disagreement in 27,149 rays (12,199 of them shadowed).
    #[test]
    fn grid_answers_as_the_hierarchy() {
        let scene = Scene::new(cloudsat());
        let mut rng = ChaCha8Rng::seed_from_u64(12);
        let (mut checked, mut shadowed, mut disagree) = (0usize, 0usize, 0usize);
        for_each_grid(&scene, &mut rng, 6, |rng, sun, cone, grid| {
            let (u, v) = crate::render::perpendicular_pair(sun);
            for _ in 0..3000 {
                let Some((_, p, n)) = sun_facing_point(&scene, sun, rng) else {
                    continue;
                };
                // Half of the rays at the cone's rim, where they drift farthest.
                let (off, phi) = (
                    if rng.random() {
                        0.999 * cone
                    } else {
                        rng.random_range(0.0..=0.999 * cone)
                    },
                    rng.random_range(0.0..std::f64::consts::TAU),
                );
                let aim =
                    (off.cos() * sun + off.sin() * (phi.cos() * u + phi.sin() * v)).normalize();
                let want = scene.shadowed(&p, &n, &aim);
                disagree += (scene.shadowed_with(Some(grid), &p, &n, &aim) != want) as usize;
                checked += 1;
                shadowed += want as usize;
            }
        });
        println!("{checked} rays ({shadowed} shadowed): {disagree} disagreements");
        assert!(shadowed > checked / 10, "the cases must include shadows");
        // None allowed: the same triangles meet the same f32 test.
        assert_eq!(disagree, 0, "the grid and the hierarchy disagree");
    }

    /// A triangle ruled clear as a whole must hold only points the grid calls clear one by one:
    /// random Sun directions, hard, disc-sized and wide cones, every triangle that faces the
    /// Sun, its corners (where a point's cell is decided by rounding) and points drawn on it.
    #[test]
    fn a_triangle_ruled_clear_holds_only_clear_points() {
        let scene = Scene::new(cloudsat());
        let mesh = &scene.target.mesh;
        let mut rng = ChaCha8Rng::seed_from_u64(13);
        let (mut facing, mut ruled, mut points) = (0usize, 0usize, 0usize);
        for_each_grid(&scene, &mut rng, 4, |rng, sun, _, grid| {
            for i in 0..mesh.triangles.len() {
                if scene.normal(i).dot(sun) <= 0.0 {
                    continue;
                }
                facing += 1;
                let c = mesh.corners(i);
                if !grid.clear_over(&c) {
                    continue;
                }
                ruled += 1;
                let mut check = |p: Vector3<f64>| {
                    assert!(
                        grid.clear(&p),
                        "triangle {i}: ruled clear, but not at {p:?}"
                    );
                    points += 1;
                };
                for p in c {
                    check(p);
                }
                for _ in 0..4 {
                    check(point_on(&c, rng));
                }
            }
        });
        println!("{facing} sun-facing triangles: {ruled} ruled clear ({points} points checked)");
        // Measured: 2,196 of 71,288 (3.1 %): the random directions shadow much of the model.
        // In the bench's frame the rule spares 43 % of the Sun's queries.
        assert!(
            ruled > facing / 50,
            "the rule must take a share of the triangles"
        );
    }

    /// A ray at the cone's rim that climbs the scene's whole depth drifts across by the most any
    /// ray can; its blocker must still be listed in its cell. A floor at the scene's lowest `w`
    /// and, 1 m above it, small blockers facing down, each where the rim ray from one probe point
    /// of the floor meets its height, drifted 5 cm along the grid's own axis (so the whole drift
    /// shows in the cells, ≈ 1 cm each); the probes' places across a cell differ, so that some
    /// lie near the far border of theirs. Every probe must be shadowed, by the hierarchy and by
    /// the grid. (Measured: a footprint drift 10 % short fails 17 of the 40 probes, 3 % short 4; a
    /// climb taken off the listed heights 3 % too large ([`super::Geometry::climb`]) fails 4.)
    #[test]
    fn the_farthest_drifting_ray_finds_its_blocker() {
        use super::super::bvh::{Bvh, Ray, Tri};
        use super::super::mesh::Mesh;

        let (height, cone, half) = (1.0, WIDE_CONE_RAD, 5e-4);
        let dir = Vector3::z();
        let (u, v) = crate::render::perpendicular_pair(&dir);
        let off = 0.999 * cone;
        let aim = off.cos() * dir + off.sin() * u;
        let mut mesh = Mesh::default();
        let floor = [(-1.0, -1.0), (1.0, -1.0), (1.0, 1.0), (-1.0, 1.0)]
            .map(|(a, b)| mesh.push_vertex(a * u + b * v));
        mesh.push_quad(floor, 0, 0);
        let probes: Vec<Vector3<f64>> = (0..40)
            .map(|k| (k as f64 * 3.7e-4 - 0.2) * u + (k as f64 * 0.02 - 0.4) * v)
            .collect();
        let margin = super::super::trace::SHADOW_OFFSET_M;
        for p in &probes {
            let o = p + dir * margin;
            let at = o + aim * ((height - o.z) / aim.z);
            // Wound to face down, away from the light.
            let c = [(-half, -half), (0.0, half), (half, -half)]
                .map(|(a, b)| mesh.push_vertex(at + a * u + b * v));
            mesh.push_triangle(c, 0, 0);
        }
        let normals: Vec<Vector3<f64>> =
            (0..mesh.triangles.len()).map(|i| mesh.normal(i)).collect();
        assert!(
            normals[2..].iter().all(|n| n.z < -0.999),
            "blockers face down"
        );
        let tris: Vec<Tri> = (0..mesh.triangles.len())
            .map(|i| Tri::new(&mesh, i))
            .collect();
        let bvh = Bvh::build(&mesh);
        let grid = super::ShadowGrid::new(&mesh, &normals, &dir, cone, margin);
        let missed: Vec<usize> = (probes.iter().enumerate())
            .filter(|(_, p)| {
                let o = *p + dir * margin;
                let ray = Ray {
                    origin: [o.x as f32, o.y as f32, o.z as f32],
                    dir: [aim.x as f32, aim.y as f32, aim.z as f32],
                    t_min: 0.0,
                    t_max: f32::INFINITY,
                };
                assert!(
                    bvh.occluded(&ray),
                    "the rim ray from {p} must meet its blocker"
                );
                let cell = grid.query(p).expect("the probe lies on the grid");
                let mut last = u32::MAX;
                !cell.occluded(&ray, &tris, &mut last)
            })
            .map(|(k, _)| k)
            .collect();
        assert!(
            missed.is_empty(),
            "the grid misses the blockers of probes {missed:?}"
        );
    }

    /// The four-lane test must say of each triangle what the scalar test says: random rays
    /// against random triangles of the model (front and back faces, near and far), batches
    /// drawn so that some lanes repeat a triangle.
    #[cfg(target_arch = "x86_64")]
    #[test]
    fn four_lane_test_answers_as_the_scalar_test() {
        use crate::render::bvh::Ray;
        let scene = Scene::new(cloudsat());
        let mesh = &scene.target.mesh;
        let tris = scene.tris();
        let mut rng = ChaCha8Rng::seed_from_u64(14);
        let (mut lanes, mut hits) = (0usize, 0usize);
        for _ in 0..20_000 {
            // A ray from near a random triangle towards near another: many hits, many near misses.
            let (i, j) = (
                rng.random_range(0..tris.len()),
                rng.random_range(0..tris.len()),
            );
            let [a, ..] = mesh.corners(i);
            let [b, c, d] = mesh.corners(j);
            let (x, y): (f64, f64) = (rng.random_range(-0.1..1.1), rng.random_range(-0.1..1.1));
            let to = b + (c - b) * x + (d - b) * y;
            let dir = (to - a).normalize();
            let ray = Ray {
                origin: [a.x as f32, a.y as f32, a.z as f32],
                dir: [dir.x as f32, dir.y as f32, dir.z as f32],
                t_min: 0.0,
                t_max: f32::INFINITY,
            };
            let batch: [u32; 4] = std::array::from_fn(|k| match k {
                0 => j as u32,
                _ if rng.random_range(0..4) == 0 => j as u32,
                _ => rng.random_range(0..tris.len() as u32),
            });
            let want = batch.map(|id| tris[id as usize].intersect(&ray, ray.t_max).is_some());
            let bits = super::sse::hit_bits(&ray, tris, &batch);
            let got: [bool; 4] = std::array::from_fn(|k| bits & (1 << k) != 0);
            assert_eq!(got, want, "batch {batch:?}, ray {ray:?}");
            let first = super::sse::first_hit(&ray, tris, &batch);
            assert_eq!(first, want.iter().position(|&h| h));
            lanes += 4;
            hits += want.iter().filter(|&&h| h).count();
        }
        println!("{lanes} lanes, {hits} hits");
        assert!(hits > lanes / 20, "the cases must include hits");
    }

    /// [`super::round_up_f32`] is the least `f32` not below its argument, as the compare and
    /// `next_up` it replaced give (equal as numbers: it says +0.0 where they said −0.0): random
    /// heights of every sign and size the grid meets, `f32` values themselves and their
    /// neighbours in `f64`, and zeros.
    #[test]
    fn rounding_up_to_f32_gives_the_least_f32_not_below() {
        let reference = |x: f64| {
            let r = x as f32;
            if (r as f64) < x { r.next_up() } else { r }
        };
        let mut rng = ChaCha8Rng::seed_from_u64(23);
        let mut xs = vec![0.0, -0.0, 1e-300, -1e-300, 1.0, -1.0, f32::MAX as f64];
        for _ in 0..200_000 {
            let x: f64 = rng.random_range(-1.0..1.0) * 10f64.powi(rng.random_range(-12..4));
            let f = x as f32 as f64;
            xs.extend([x, f, f.next_up(), f.next_down()]);
        }
        let mut stepped = 0;
        for &x in &xs {
            let (got, want) = (super::round_up_f32(x), reference(x));
            assert!(
                got == want && got as f64 >= x,
                "{x:e}: {got:e}, want {want:e}"
            );
            stepped += usize::from(got != x as f32);
        }
        // Both ways are taken many times: a step up from the nearest `f32` (half the random
        // heights and every `f32`'s upper neighbour), and none.
        assert!(
            stepped > 250_000 && xs.len() - stepped > 400_000,
            "{stepped} of {}",
            xs.len()
        );
    }
}
