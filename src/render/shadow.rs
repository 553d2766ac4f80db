//! A conservative shortcut for shadow rays towards one direction: most points facing the Sun
//! are the part of the target nearest the Sun along their line, and need no hierarchy walk to
//! know that.
//!
//! Project the mesh along the light's direction `ŝ` onto a grid in the plane across it, and
//! keep in each cell the largest height `w = p·ŝ` (towards the light) reached by any triangle that
//! could block a ray going that way: with back-face culling only triangles facing away from the
//! light (`n·ŝ` below `sin` of the cone's radius) can. A ray from a point towards any direction
//! in the cone climbs in `w` and drifts across at most the cone's tangent times the scene's
//! depth; if every cell it could cross tops out below the point, nothing can be hit and the point
//! is lit. Otherwise the caller asks the hierarchy. So the answer "clear" is exact; "not sure"
//! costs one ordinary shadow ray.

use nalgebra::Vector3;

use super::mesh::Mesh;

/// Cells across the larger side of the projected scene (at most).
const GRID_CELLS: f64 = 384.0;
/// Smallest cell, m.
const MIN_CELL_M: f64 = 0.01;

/// The per-direction height grid.
#[derive(Clone, Debug)]
pub struct ShadowGrid {
    dir: Vector3<f64>,
    u: Vector3<f64>,
    v: Vector3<f64>,
    origin: (f64, f64),
    cell: f64,
    nx: usize,
    ny: usize,
    /// Cells a ray may drift sideways, each way.
    reach: usize,
    top: Vec<f64>,
    /// A point must lie this far above the cells' tops to be called clear, m.
    margin: f64,
}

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
            .iter()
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
        let drift = (hi.2 - lo.2) * cone_radius.tan() + margin;
        let reach = (drift / cell).ceil() as usize;
        let pad = reach + 1;
        let origin = (lo.0 - pad as f64 * cell, lo.1 - pad as f64 * cell);
        let nx = ((hi.0 - origin.0) / cell).ceil() as usize + pad + 1;
        let ny = ((hi.1 - origin.1) / cell).ceil() as usize + pad + 1;
        let mut top = vec![f64::NEG_INFINITY; nx * ny];
        let blocking = cone_radius.sin() + 1e-9;
        for (t, n) in mesh.triangles.iter().zip(normals) {
            if n.dot(&dir) >= blocking {
                continue;
            }
            let c = t.v.map(|k| proj[k as usize]);
            let wmax = c[0].2.max(c[1].2).max(c[2].2);
            let (u0, u1) = (
                c[0].0.min(c[1].0).min(c[2].0),
                c[0].0.max(c[1].0).max(c[2].0),
            );
            let (v0, v1) = (
                c[0].1.min(c[1].1).min(c[2].1),
                c[0].1.max(c[1].1).max(c[2].1),
            );
            let (i0, i1) = (
                ((u0 - origin.0) / cell).floor() as usize,
                ((u1 - origin.0) / cell).floor() as usize,
            );
            let (j0, j1) = (
                ((v0 - origin.1) / cell).floor() as usize,
                ((v1 - origin.1) / cell).floor() as usize,
            );
            // The triangle's plane as a height over the grid, w = g·(u, v) + h, when it is not
            // seen edge-on; its highest point over a cell is at one of the cell's corners (and
            // never above the triangle's own highest corner).
            let (du1, dv1, dw1) = (c[1].0 - c[0].0, c[1].1 - c[0].1, c[1].2 - c[0].2);
            let (du2, dv2, dw2) = (c[2].0 - c[0].0, c[2].1 - c[0].1, c[2].2 - c[0].2);
            let det = du1 * dv2 - du2 * dv1;
            let plane = (det.abs()
                > 1e-12 * (du1.abs() + du2.abs() + dv1.abs() + dv2.abs()).powi(2))
            .then(|| {
                let gu = (dw1 * dv2 - dw2 * dv1) / det;
                let gv = (du1 * dw2 - du2 * dw1) / det;
                (gu, gv, c[0].2 - gu * c[0].0 - gv * c[0].1)
            });
            for j in j0..=j1.min(ny - 1) {
                for i in i0..=i1.min(nx - 1) {
                    let height = match plane {
                        Some((gu, gv, h)) => {
                            let (cu, cv) = (origin.0 + i as f64 * cell, origin.1 + j as f64 * cell);
                            let hu = if gu > 0.0 { cu + cell } else { cu };
                            let hv = if gv > 0.0 { cv + cell } else { cv };
                            // The plane's cell maximum, with a hair of slack for rounding.
                            (gu * hu + gv * hv + h + 1e-9).min(wmax)
                        }
                        None => wmax,
                    };
                    let slot = &mut top[j * nx + i];
                    if height > *slot {
                        *slot = height;
                    }
                }
            }
        }
        Self {
            dir,
            u,
            v,
            origin,
            cell,
            nx,
            ny,
            reach,
            top,
            margin,
        }
    }

    /// `true` when no ray from `p` within the cone can meet the mesh (exact); `false` when the
    /// hierarchy must be asked.
    pub fn clear(&self, p: &Vector3<f64>) -> bool {
        let (a, b, w) = (p.dot(&self.u), p.dot(&self.v), p.dot(&self.dir));
        let fi = (a - self.origin.0) / self.cell;
        let fj = (b - self.origin.1) / self.cell;
        if fi < 0.0 || fj < 0.0 {
            return false;
        }
        let (i, j) = (fi as usize, fj as usize);
        let r = self.reach;
        if i < r || j < r || i + r >= self.nx || j + r >= self.ny {
            return false;
        }
        let limit = w - self.margin;
        (j - r..=j + r).all(|jj| {
            self.top[jj * self.nx + i - r..=jj * self.nx + i + r]
                .iter()
                .all(|&t| t < limit)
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

    /// "Clear" must never be said of a point the hierarchy finds shadowed: random surface points
    /// of the CloudSat-like model, random Sun directions, hard and disc-sized cones.
    #[test]
    fn clear_is_never_said_of_a_shadowed_point() {
        let scene = Scene::new(cloudsat());
        let mesh = &scene.target.mesh;
        let mut rng = ChaCha8Rng::seed_from_u64(11);
        let (mut lit, mut cleared, mut checked) = (0usize, 0usize, 0usize);
        for _ in 0..6 {
            let sun = Vector3::new(
                rng.random_range(-1.0..1.0),
                rng.random_range(-1.0..1.0),
                rng.random_range(-1.0..1.0),
            )
            .normalize();
            for cone in [0.0, crate::render::vis::SUN_ANGULAR_RADIUS_RAD] {
                let grid = scene.shadow_grid(&sun, cone);
                for _ in 0..3000 {
                    let i = rng.random_range(0..mesh.triangles.len());
                    let n = scene.normal(i);
                    if n.dot(&sun) <= 0.0 {
                        continue;
                    }
                    let [a, b, c] = mesh.corners(i);
                    let (x, y): (f64, f64) = (rng.random(), rng.random());
                    let (x, y) = if x + y > 1.0 {
                        (1.0 - x, 1.0 - y)
                    } else {
                        (x, y)
                    };
                    let p = a + (b - a) * x + (c - a) * y;
                    let clear = grid.clear(&p);
                    let shadowed = scene.shadowed(&p, &n, &sun);
                    assert!(
                        !(clear && shadowed),
                        "triangle {i}: the grid calls a shadowed point clear"
                    );
                    checked += 1;
                    lit += !shadowed as usize;
                    cleared += clear as usize;
                }
            }
        }
        println!("{checked} sun-facing points: {lit} lit, {cleared} called clear by the grid");
        assert!(
            cleared > lit / 3,
            "the shortcut must take a fair share of the lit points"
        );
    }
}
