//! A bounding-volume hierarchy over a [`Mesh`] for ray queries: closest hit (camera rays) and
//! any hit (shadow rays).
//!
//! Why not the `bvh` crate: vistir needs an any-hit query that stops at the first occluder,
//! back-face culling that matches the mesh convention (closed solids, outward normals), `f32`
//! storage laid out for the traversal loop, and a build whose result depends only on the mesh
//! (no hashing, no threads), so that images are bit-identical on every machine. That is a few
//! hundred lines, tested against brute force in `tests::agrees_with_brute_force`.
//!
//! **Build.** Top-down, binned surface-area heuristic ([`SAH_BINS`] bins over the centroid
//! bounds on the longest axis), leaves of at most [`MAX_LEAF`] triangles, a median split when
//! the heuristic finds no gain or all centroids coincide. **Traversal.** Stack-based, nearer
//! child first, slab tests with the reciprocal direction. **Triangles.** Möller–Trumbore in
//! `f32`, culling back faces (a ray hits a triangle only from the side its normal points to).

use super::mesh::Mesh;

/// Bins of the surface-area heuristic along the split axis.
pub const SAH_BINS: usize = 16;
/// Most triangles in one leaf.
pub const MAX_LEAF: usize = 4;
/// Relative cost of one triangle test against one node visit in the heuristic.
const SAH_TRIANGLE_COST: f32 = 1.0;
const SAH_TRAVERSAL_COST: f32 = 1.0;

/// A ray `origin + t·dir`, `t` in `(t_min, t_max)`. `dir` need not be unit length; `t` is in
/// units of `|dir|`.
#[derive(Clone, Copy, Debug)]
pub struct Ray {
    pub origin: [f32; 3],
    pub dir: [f32; 3],
    pub t_min: f32,
    pub t_max: f32,
}

/// The closest front-facing triangle along a ray.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Hit {
    /// Index into the mesh's triangles.
    pub triangle: u32,
    pub t: f32,
    /// Barycentric coordinates of the hit on `(b − a)` and `(c − a)`.
    pub u: f32,
    pub v: f32,
}

#[derive(Clone, Copy, Debug, Default)]
struct Aabb {
    min: [f32; 3],
    max: [f32; 3],
}

impl Aabb {
    fn empty() -> Self {
        Self {
            min: [f32::INFINITY; 3],
            max: [f32::NEG_INFINITY; 3],
        }
    }
    fn grow(&mut self, p: [f32; 3]) {
        for k in 0..3 {
            self.min[k] = self.min[k].min(p[k]);
            self.max[k] = self.max[k].max(p[k]);
        }
    }
    fn merge(&mut self, o: &Aabb) {
        self.grow(o.min);
        self.grow(o.max);
    }
    fn half_area(&self) -> f32 {
        let d = [
            self.max[0] - self.min[0],
            self.max[1] - self.min[1],
            self.max[2] - self.min[2],
        ];
        if d[0] < 0.0 {
            return 0.0;
        }
        d[0] * d[1] + d[1] * d[2] + d[2] * d[0]
    }
}

/// A node: its box, then either two children (`count == 0`, left child at `index`, right at
/// `index + 1`) or a leaf of `count` triangles starting at `index` in the reordered list.
#[derive(Clone, Copy, Debug)]
struct Node {
    bounds: Aabb,
    index: u32,
    count: u32,
}

/// A triangle laid out for the intersection test: `a`, `b − a`, `c − a` (nine `f32` in this
/// order, which [`super::shadow`]'s four-lane test loads as three 16-byte rows).
#[derive(Clone, Copy, Debug)]
#[repr(C)]
pub(super) struct Tri {
    a: [f32; 3],
    e1: [f32; 3],
    e2: [f32; 3],
}

impl Tri {
    /// Triangle `i` of `mesh`.
    pub(super) fn new(mesh: &Mesh, i: usize) -> Self {
        let [a, b, c] = mesh.triangles[i].v.map(|k| mesh.positions[k as usize]);
        Self {
            a,
            e1: sub(b, a),
            e2: sub(c, a),
        }
    }

    /// `e2`'s last coordinate (the one value of the nine outside the two 16-byte rows).
    #[inline]
    pub(super) fn e2z(&self) -> f32 {
        self.e2[2]
    }

    /// Möller–Trumbore, front faces only: `(t, u, v)` of a hit with `t` in `(t_min, t_max)`.
    #[inline(always)]
    pub(super) fn intersect(&self, ray: &Ray, t_max: f32) -> Option<(f32, f32, f32)> {
        let p = cross(ray.dir, self.e2);
        let det = dot(self.e1, p);
        // det = −dir·(e1 × e2): positive when the ray meets the outward side.
        if det <= 0.0 {
            return None;
        }
        let s = sub(ray.origin, self.a);
        let u = dot(s, p);
        if u < 0.0 || u > det {
            return None;
        }
        let q = cross(s, self.e1);
        let v = dot(ray.dir, q);
        if v < 0.0 || u + v > det {
            return None;
        }
        let t = dot(self.e2, q);
        let inv_det = 1.0 / det;
        let t = t * inv_det;
        (t > ray.t_min && t < t_max).then_some((t, u * inv_det, v * inv_det))
    }
}

/// The hierarchy, built once per mesh.
#[derive(Clone, Debug)]
pub struct Bvh {
    nodes: Vec<Node>,
    tris: Vec<Tri>,
    /// Mesh triangle index of each entry of `tris`.
    ids: Vec<u32>,
}

fn sub(a: [f32; 3], b: [f32; 3]) -> [f32; 3] {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}
fn cross(a: [f32; 3], b: [f32; 3]) -> [f32; 3] {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}
fn dot(a: [f32; 3], b: [f32; 3]) -> f32 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

impl Bvh {
    /// Builds the hierarchy of `mesh` (degenerate triangles included; they never hit).
    pub fn build(mesh: &Mesh) -> Self {
        let n = mesh.triangles.len();
        let mut boxes = Vec::with_capacity(n);
        let mut centroids = Vec::with_capacity(n);
        for t in &mesh.triangles {
            let mut b = Aabb::empty();
            for &k in &t.v {
                b.grow(mesh.positions[k as usize]);
            }
            centroids.push([
                0.5 * (b.min[0] + b.max[0]),
                0.5 * (b.min[1] + b.max[1]),
                0.5 * (b.min[2] + b.max[2]),
            ]);
            boxes.push(b);
        }
        let mut order: Vec<u32> = (0..n as u32).collect();
        let mut nodes = Vec::with_capacity(2 * n.max(1));
        nodes.push(Node {
            bounds: Aabb::empty(),
            index: 0,
            count: 0,
        });
        if n > 0 {
            Self::split(&mut nodes, 0, &mut order, 0, &boxes, &centroids);
        }
        let tris = order.iter().map(|&i| Tri::new(mesh, i as usize)).collect();
        Self {
            nodes,
            tris,
            ids: order,
        }
    }

    /// Fills node `at` with the triangles `order[first..first + len]` and recurses.
    fn split(
        nodes: &mut Vec<Node>,
        at: usize,
        order: &mut [u32],
        first: usize,
        boxes: &[Aabb],
        centroids: &[[f32; 3]],
    ) {
        let mut bounds = Aabb::empty();
        let mut cbounds = Aabb::empty();
        for &i in order.iter() {
            bounds.merge(&boxes[i as usize]);
            cbounds.grow(centroids[i as usize]);
        }
        let leaf = Node {
            bounds,
            index: first as u32,
            count: order.len() as u32,
        };
        if order.len() <= MAX_LEAF {
            nodes[at] = leaf;
            return;
        }
        let extent = sub(cbounds.max, cbounds.min);
        let axis = if extent[0] >= extent[1] && extent[0] >= extent[2] {
            0
        } else if extent[1] >= extent[2] {
            1
        } else {
            2
        };
        let mid = if extent[axis] > 0.0 {
            Self::sah_partition(order, axis, &cbounds, &bounds, boxes, centroids)
        } else {
            None
        }
        .unwrap_or_else(|| {
            // No useful split by area: halve by centroid order (ties by index, deterministic).
            let key = |i: &u32| (centroids[*i as usize][axis], *i);
            order.sort_unstable_by(|a, b| key(a).partial_cmp(&key(b)).expect("finite mesh"));
            order.len() / 2
        });
        let left = nodes.len();
        nodes.push(leaf);
        nodes.push(leaf);
        nodes[at] = Node {
            bounds,
            index: left as u32,
            count: 0,
        };
        let (lo, hi) = order.split_at_mut(mid);
        Self::split(nodes, left, lo, first, boxes, centroids);
        Self::split(nodes, left + 1, hi, first + mid, boxes, centroids);
    }

    /// Partitions `order` at the cheapest of the binned planes; `None` if no plane beats a leaf.
    fn sah_partition(
        order: &mut [u32],
        axis: usize,
        cbounds: &Aabb,
        bounds: &Aabb,
        boxes: &[Aabb],
        centroids: &[[f32; 3]],
    ) -> Option<usize> {
        let lo = cbounds.min[axis];
        let scale = SAH_BINS as f32 / (cbounds.max[axis] - lo);
        let bin_of =
            |i: u32| (((centroids[i as usize][axis] - lo) * scale) as usize).min(SAH_BINS - 1);
        let mut bins = [(Aabb::empty(), 0usize); SAH_BINS];
        for &i in order.iter() {
            let b = &mut bins[bin_of(i)];
            b.0.merge(&boxes[i as usize]);
            b.1 += 1;
        }
        // Sweep from the right for the right-hand areas, then from the left for the costs.
        let mut right = [(0.0f32, 0usize); SAH_BINS];
        let (mut acc, mut cnt) = (Aabb::empty(), 0);
        for k in (1..SAH_BINS).rev() {
            acc.merge(&bins[k].0);
            cnt += bins[k].1;
            right[k] = (acc.half_area(), cnt);
        }
        let (mut acc, mut cnt) = (Aabb::empty(), 0);
        let mut best = (f32::INFINITY, 0);
        for k in 0..SAH_BINS - 1 {
            acc.merge(&bins[k].0);
            cnt += bins[k].1;
            let (ra, rc) = right[k + 1];
            if cnt == 0 || rc == 0 {
                continue;
            }
            let cost = acc.half_area() * cnt as f32 + ra * rc as f32;
            if cost < best.0 {
                best = (cost, k);
            }
        }
        let leaf_cost = SAH_TRIANGLE_COST * order.len() as f32;
        let split_cost = SAH_TRAVERSAL_COST
            + SAH_TRIANGLE_COST * best.0 / bounds.half_area().max(f32::MIN_POSITIVE);
        if !best.0.is_finite() || (split_cost >= leaf_cost && order.len() <= 4 * MAX_LEAF) {
            return None;
        }
        // Stable partition: bins ≤ best go left, in their original relative order.
        let (left, right): (Vec<u32>, Vec<u32>) = order.iter().partition(|&&i| bin_of(i) <= best.1);
        let mid = left.len();
        order[..mid].copy_from_slice(&left);
        order[mid..].copy_from_slice(&right);
        Some(mid)
    }

    /// Number of nodes (for statistics).
    pub fn node_count(&self) -> usize {
        self.nodes.len()
    }

    /// The closest front-facing hit, if any.
    pub fn closest(&self, ray: &Ray) -> Option<Hit> {
        let mut best: Option<Hit> = None;
        self.traverse(ray, |s, k, t_max| {
            if let Some((t, u, v)) = s.intersect(k, ray, *t_max) {
                *t_max = t;
                best = Some(Hit {
                    triangle: s.ids[k],
                    t,
                    u,
                    v,
                });
            }
            false
        });
        best
    }

    /// Whether any front-facing triangle lies along the ray (shadow query).
    pub fn occluded(&self, ray: &Ray) -> bool {
        let mut hit = false;
        self.traverse(ray, |s, k, tmax| {
            hit = s.intersect(k, ray, *tmax).is_some();
            hit
        });
        hit
    }

    /// Visits the leaves' triangles along `ray`; `visit(self, k, &mut t_max)` returns `true`
    /// to stop.
    fn traverse(&self, ray: &Ray, mut visit: impl FnMut(&Self, usize, &mut f32) -> bool) {
        if self.tris.is_empty() {
            return;
        }
        let inv = ray.dir.map(|d| 1.0 / d);
        let mut t_max = ray.t_max;
        // Far children waiting, with their entry distances: one that is entered beyond the
        // closest hit found since it was pushed is skipped.
        let mut stack = [(0u32, 0f32); 64];
        let mut top = 0usize;
        let mut node = 0usize;
        if self.slab(node, ray, &inv, t_max).is_none() {
            return;
        }
        loop {
            let n = &self.nodes[node];
            if n.count > 0 {
                for k in n.index as usize..(n.index + n.count) as usize {
                    if visit(self, k, &mut t_max) {
                        return;
                    }
                }
            } else {
                let (l, r) = (n.index as usize, n.index as usize + 1);
                let (tl, tr) = (
                    self.slab(l, ray, &inv, t_max),
                    self.slab(r, ray, &inv, t_max),
                );
                match (tl, tr) {
                    (Some(a), Some(b)) => {
                        let ((near, _), far) = if a <= b {
                            ((l, a), (r, b))
                        } else {
                            ((r, b), (l, a))
                        };
                        stack[top] = (far.0 as u32, far.1);
                        top += 1;
                        node = near;
                        continue;
                    }
                    (Some(_), None) => {
                        node = l;
                        continue;
                    }
                    (None, Some(_)) => {
                        node = r;
                        continue;
                    }
                    (None, None) => {}
                }
            }
            loop {
                if top == 0 {
                    return;
                }
                top -= 1;
                let (next, entry) = stack[top];
                if entry <= t_max {
                    node = next as usize;
                    break;
                }
            }
        }
    }

    /// Entry distance of `ray` into node `k`'s box, if it enters before `t_max`.
    #[inline(always)]
    fn slab(&self, k: usize, ray: &Ray, inv: &[f32; 3], t_max: f32) -> Option<f32> {
        let b = &self.nodes[k].bounds;
        let mut t0 = ray.t_min;
        let mut t1 = t_max;
        for a in 0..3 {
            let ta = (b.min[a] - ray.origin[a]) * inv[a];
            let tb = (b.max[a] - ray.origin[a]) * inv[a];
            // NaN (0·∞ on a slab face) compares false and leaves the interval as it was.
            let (near, far) = if ta <= tb { (ta, tb) } else { (tb, ta) };
            if near > t0 {
                t0 = near;
            }
            if far < t1 {
                t1 = far;
            }
        }
        (t0 <= t1).then_some(t0)
    }

    /// Möller–Trumbore against reordered triangle `k`, front faces only.
    #[inline(always)]
    fn intersect(&self, k: usize, ray: &Ray, t_max: f32) -> Option<(f32, f32, f32)> {
        self.tris[k].intersect(ray, t_max)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Vector3;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    fn random_boxes(seed: u64, n: usize) -> Mesh {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let mut mesh = Mesh::default();
        for _ in 0..n {
            let c: [f64; 3] = std::array::from_fn(|_| rng.random_range(-3.0..3.0));
            let h: [f64; 3] = std::array::from_fn(|_| rng.random_range(0.02..0.5));
            let (c, h) = (Vector3::from(c), Vector3::from(h));
            mesh.push_box(c - h, c + h, 0, 0);
        }
        mesh
    }

    fn brute_closest(bvh: &Bvh, ray: &Ray) -> Option<(u32, f32)> {
        let mut best: Option<(u32, f32)> = None;
        for k in 0..bvh.tris.len() {
            let tmax = best.map_or(ray.t_max, |b| b.1);
            if let Some((t, _, _)) = bvh.intersect(k, ray, tmax) {
                best = Some((bvh.ids[k], t));
            }
        }
        best
    }

    #[test]
    fn agrees_with_brute_force() {
        let mesh = random_boxes(7, 300);
        let bvh = Bvh::build(&mesh);
        let mut rng = ChaCha8Rng::seed_from_u64(8);
        let (mut hits, mut occl_checked) = (0, 0);
        for _ in 0..20_000 {
            let o: [f32; 3] = std::array::from_fn(|_| rng.random_range(-6.0..6.0));
            let d: [f32; 3] = std::array::from_fn(|_| rng.random_range(-1.0..1.0));
            let ray = Ray {
                origin: o,
                dir: d,
                t_min: 0.0,
                t_max: f32::INFINITY,
            };
            let fast = bvh.closest(&ray).map(|h| (h.triangle, h.t));
            let slow = brute_closest(&bvh, &ray);
            assert_eq!(fast.map(|h| h.1), slow.map(|h| h.1), "ray {ray:?}");
            hits += fast.is_some() as usize;
            let short = Ray { t_max: 2.0, ..ray };
            assert_eq!(bvh.occluded(&short), brute_closest(&bvh, &short).is_some());
            occl_checked += 1;
        }
        println!(
            "{hits} of 20000 rays hit; {occl_checked} shadow queries agree; {} nodes",
            bvh.node_count()
        );
        assert!(
            hits > 2000,
            "the test scene must be hit often enough to mean something"
        );
    }

    #[test]
    fn back_faces_are_culled_and_a_box_shadows_from_inside_out_only() {
        let mut mesh = Mesh::default();
        mesh.push_box(Vector3::repeat(-1.0), Vector3::repeat(1.0), 0, 0);
        let bvh = Bvh::build(&mesh);
        let from_outside = Ray {
            origin: [0.0, 0.0, -5.0],
            dir: [0.0, 0.0, 1.0],
            t_min: 0.0,
            t_max: f32::INFINITY,
        };
        let h = bvh.closest(&from_outside).expect("front face");
        assert!((h.t - 4.0).abs() < 1e-6);
        let from_inside = Ray {
            origin: [0.0, 0.0, 0.0],
            ..from_outside
        };
        assert!(
            bvh.closest(&from_inside).is_none(),
            "the inner side of a face is a back face"
        );
        assert!(
            Bvh::build(&Mesh::default())
                .closest(&from_outside)
                .is_none()
        );
    }

    #[test]
    fn build_is_deterministic() {
        let mesh = random_boxes(3, 100);
        let (a, b) = (Bvh::build(&mesh), Bvh::build(&mesh));
        assert_eq!(a.ids, b.ids);
        assert_eq!(a.nodes.len(), b.nodes.len());
    }
}
