//! EPnP (Lepetit, Moreno-Noguer & Fua, "EPnP: An Accurate O(n) Solution to the PnP Problem",
//! IJCV 2009; OpenCV's `SOLVEPNP_EPNP`, modules/calib3d/src/epnp.cpp): the pose from n ≥ 4
//! points, planar or not, in O(n).
//!
//! Each world point is a barycentric combination Xᵢ = Σⱼ αᵢⱼ cⱼ of 4 control points (3 for a
//! planar set): the centroid and the centroid plus each principal axis scaled by its RMS extent,
//! so the αᵢⱼ follow from dot products. Projection makes the camera-frame control points a null
//! vector of the 2n × 3K system M (rows αᵢⱼ [1, 0, −uᵢ] and αᵢⱼ [0, 1, −vᵢ]); with the N smallest
//! eigenvectors vₖ of MᵀM, cⱼᶜ = Σₖ βₖ vₖ⁽ʲ⁾ and the β follow from the control points' pairwise
//! distances being rigid. As in the paper, N = 1 (closed form), 2 and 3 (linearised in βₖβₗ)
//! are tried, plus N = 4 for non-planar sets (started from N = 3), each β polished by
//! Gauss–Newton on the distance equations; the pose of each (absolute orientation of the
//! camera-frame points onto the world points) is scored by reprojection error and the best kept.
//!
//! A set is planar when the smallest variance along a principal axis is below
//! [`PLANAR_VARIANCE_RATIO`] of the largest, collinear below [`COLLINEAR_VARIANCE_RATIO`].
//!
//! Measured (tests/geometry_pnp.rs, n ≥ 6): noise-free, EPnP alone recovers the rotation to
//! ≤ 5e-15 rad in general, planar, close and far scenes, 2e-12 at a 5° FOV and 1.8e-6 rad on thin
//! near-planar sets (bound `EPNP_NOISE_FREE_MAX_ROT` = 5e-6); against OpenCV 4.6's
//! SOLVEPNP_EPNP on the same points to ≤ 8.5e-5° (bound 2e-4°; exactly planar sets excluded).
//! With 4 or 5 points it can fail (4 non-planar points leave a 4-dimensional null space):
//! [`super::pnp::solve_pnp`] also starts from P3P.

use super::GeometryError;
use super::pnp::{CamFromWorld, absolute_orientation, check_input};
use nalgebra::{DMatrix, DVector, Matrix3, SymmetricEigen, Vector2, Vector3};

/// Smallest/largest principal variance below which a point set is treated as planar.
pub const PLANAR_VARIANCE_RATIO: f64 = 1e-10;

/// Middle/largest principal variance below which a point set is collinear (refused).
pub const COLLINEAR_VARIANCE_RATIO: f64 = 1e-14;

/// Gauss–Newton iterations on the β.
const BETA_ITERATIONS: usize = 10;

/// The principal axes of a point set: centroid, variances (descending) and unit axes.
struct Principal {
    centroid: Vector3<f64>,
    variances: [f64; 3],
    axes: [Vector3<f64>; 3],
}

fn principal(world: &[Vector3<f64>]) -> Principal {
    let n = world.len() as f64;
    let centroid = world.iter().sum::<Vector3<f64>>() / n;
    let mut cov = Matrix3::zeros();
    for p in world {
        let d = p - centroid;
        cov += d * d.transpose();
    }
    cov /= n;
    let e = SymmetricEigen::new(cov);
    let mut order = [0, 1, 2];
    order.sort_by(|&i, &j| e.eigenvalues[j].total_cmp(&e.eigenvalues[i]));
    Principal {
        centroid,
        variances: order.map(|i| e.eigenvalues[i].max(0.0)),
        axes: order.map(|i| e.eigenvectors.column(i).into_owned()),
    }
}

/// Null-space data for one β system: for each pair of control points, its world squared
/// distance and, per null vector, the difference of the pair's camera-frame coordinates.
struct Distances {
    d2: Vec<f64>,
    /// `deltas[pair][k]`.
    deltas: Vec<Vec<Vector3<f64>>>,
}

impl Distances {
    /// Residuals ‖Σₖ βₖ Δₖ‖² − d² of every pair and their Jacobian.
    fn gauss_newton(&self, beta: &mut [f64]) {
        let n = beta.len();
        let pairs = self.d2.len();
        for _ in 0..BETA_ITERATIONS {
            let mut jac = DMatrix::<f64>::zeros(pairs, n);
            let mut res = DVector::<f64>::zeros(pairs);
            for p in 0..pairs {
                let mut s = Vector3::zeros();
                for k in 0..n {
                    s += self.deltas[p][k] * beta[k];
                }
                res[p] = s.norm_squared() - self.d2[p];
                for k in 0..n {
                    jac[(p, k)] = 2.0 * s.dot(&self.deltas[p][k]);
                }
            }
            let Ok(step) = jac.clone().svd(true, true).solve(&res, 1e-14) else {
                return;
            };
            if !step.iter().all(|v| v.is_finite()) {
                return;
            }
            for k in 0..n {
                beta[k] -= step[k];
            }
            if step.norm() <= 1e-15 * beta.iter().map(|b| b * b).sum::<f64>().sqrt() {
                return;
            }
        }
    }

    /// Least squares for the products βₖβₗ (k ≤ l < n) from the distance equations, then the
    /// βₖ from the diagonal products with the signs of β₀βₖ.
    fn linearised(&self, n: usize) -> Option<Vec<f64>> {
        let mut cols = Vec::new();
        for k in 0..n {
            for l in k..n {
                cols.push((k, l));
            }
        }
        if cols.len() > self.d2.len() {
            return None;
        }
        let a = DMatrix::from_fn(self.d2.len(), cols.len(), |p, c| {
            let (k, l) = cols[c];
            let dot = self.deltas[p][k].dot(&self.deltas[p][l]);
            if k == l { dot } else { 2.0 * dot }
        });
        let b = DVector::from_column_slice(&self.d2);
        let x = a.svd(true, true).solve(&b, 1e-14).ok()?;
        let at = |k: usize, l: usize| x[cols.iter().position(|&c| c == (k, l)).unwrap_or(0)];
        let b0 = at(0, 0).abs().sqrt();
        let mut beta = vec![b0];
        for k in 1..n {
            beta.push(at(k, k).abs().sqrt() * at(0, k).signum());
        }
        Some(beta)
    }
}

/// EPnP on all correspondences (normalised image coordinates), without refinement.
///
/// Errors: length mismatch, fewer than 4 points, non-finite input, coincident or collinear
/// world points, or no pose with every point in front ([`GeometryError::Degenerate`]).
pub fn epnp(world: &[Vector3<f64>], image: &[Vector2<f64>]) -> Result<CamFromWorld, GeometryError> {
    epnp_checked(world, image)?.ok_or(GeometryError::Degenerate {
        solver: NAME,
        reason: "no EPnP pose puts every point in front of the camera",
    })
}

const NAME: &str = "epnp";

/// EPnP: `Err` for bad input (as [`epnp`]), `Ok(None)` when no β gives a pose with every point
/// in front.
pub(crate) fn epnp_checked(
    world: &[Vector3<f64>],
    image: &[Vector2<f64>],
) -> Result<Option<CamFromWorld>, GeometryError> {
    check_input(NAME, 4, world, image)?;
    let pc = principal(world);
    let [v0, v1, v2] = pc.variances;
    if !(v0 > 0.0) || v1 <= COLLINEAR_VARIANCE_RATIO * v0 {
        return Err(GeometryError::Degenerate {
            solver: NAME,
            reason: "the world points are collinear",
        });
    }
    let planar = v2 <= PLANAR_VARIANCE_RATIO * v0;
    let axes = if planar { 2 } else { 3 };
    let controls = axes + 1;
    let mut control_world = vec![pc.centroid];
    let mut scales = Vec::with_capacity(axes);
    for j in 0..axes {
        let s = pc.variances[j].sqrt();
        scales.push(s);
        control_world.push(pc.centroid + pc.axes[j] * s);
    }
    // Barycentric coordinates.
    let alphas: Vec<Vec<f64>> = world
        .iter()
        .map(|p| {
            let d = p - pc.centroid;
            let mut a = vec![0.0; controls];
            for j in 0..axes {
                a[j + 1] = pc.axes[j].dot(&d) / scales[j];
            }
            a[0] = 1.0 - a[1..].iter().sum::<f64>();
            a
        })
        .collect();
    // MᵀM.
    let dim = 3 * controls;
    let mut mtm = DMatrix::<f64>::zeros(dim, dim);
    let mut r1 = vec![0.0; dim];
    let mut r2 = vec![0.0; dim];
    for (a, m) in alphas.iter().zip(image) {
        for j in 0..controls {
            r1[3 * j] = a[j];
            r1[3 * j + 1] = 0.0;
            r1[3 * j + 2] = -a[j] * m.x;
            r2[3 * j] = 0.0;
            r2[3 * j + 1] = a[j];
            r2[3 * j + 2] = -a[j] * m.y;
        }
        for r in 0..dim {
            for c in r..dim {
                mtm[(r, c)] += r1[r] * r1[c] + r2[r] * r2[c];
            }
        }
    }
    for r in 0..dim {
        for c in 0..r {
            mtm[(r, c)] = mtm[(c, r)];
        }
    }
    let eig = SymmetricEigen::new(mtm);
    let mut order: Vec<usize> = (0..dim).collect();
    order.sort_by(|&i, &j| eig.eigenvalues[i].total_cmp(&eig.eigenvalues[j]));
    let max_n = if planar { 3 } else { 4 };
    let null: Vec<DVector<f64>> = order[..max_n]
        .iter()
        .map(|&i| eig.eigenvectors.column(i).into_owned())
        .collect();
    let control_of =
        |v: &DVector<f64>, j: usize| Vector3::new(v[3 * j], v[3 * j + 1], v[3 * j + 2]);
    let mut dist = Distances {
        d2: Vec::new(),
        deltas: Vec::new(),
    };
    for i in 0..controls {
        for j in i + 1..controls {
            dist.d2
                .push((control_world[i] - control_world[j]).norm_squared());
            dist.deltas.push(
                null.iter()
                    .map(|v| control_of(v, i) - control_of(v, j))
                    .collect(),
            );
        }
    }
    let pose_of = |beta: &[f64]| -> Option<(CamFromWorld, f64)> {
        let cams: Vec<Vector3<f64>> = (0..controls)
            .map(|j| {
                let mut c = Vector3::zeros();
                for (k, b) in beta.iter().enumerate() {
                    c += control_of(&null[k], j) * *b;
                }
                c
            })
            .collect();
        let mut points: Vec<Vector3<f64>> = alphas
            .iter()
            .map(|a| {
                a.iter()
                    .zip(&cams)
                    .map(|(w, c)| c * *w)
                    .sum::<Vector3<f64>>()
            })
            .collect();
        if points.iter().map(|p| p.z).sum::<f64>() < 0.0 {
            for p in &mut points {
                *p = -*p;
            }
        }
        let pose = absolute_orientation(world, &points)?;
        let mut err = 0.0;
        for (w, m) in world.iter().zip(image) {
            let c = pose.transform(w);
            if !(c.z > 0.0) {
                return None;
            }
            err += (Vector2::new(c.x / c.z, c.y / c.z) - m).norm_squared();
        }
        err.is_finite().then_some((pose, err))
    };
    let mut best: Option<(CamFromWorld, f64)> = None;
    let consider = |beta: &[f64], best: &mut Option<(CamFromWorld, f64)>| {
        if let Some((pose, err)) = pose_of(beta)
            && best.as_ref().is_none_or(|(_, e)| err < *e)
        {
            *best = Some((pose, err));
        }
    };
    // N = 1: β from the ratio of distances.
    let (num, den) = dist
        .deltas
        .iter()
        .zip(&dist.d2)
        .fold((0.0, 0.0), |(n, d), (delta, d2)| {
            (n + delta[0].norm() * d2.sqrt(), d + delta[0].norm_squared())
        });
    let mut previous = vec![if den > 0.0 { num / den } else { 0.0 }];
    dist.gauss_newton(&mut previous);
    consider(&previous, &mut best);
    for n in 2..=max_n {
        let mut beta = match dist.linearised(n) {
            Some(b) => b,
            None => {
                let mut b = previous.clone();
                b.push(0.0);
                b
            }
        };
        dist.gauss_newton(&mut beta);
        consider(&beta, &mut best);
        previous = beta;
    }
    Ok(best.map(|(p, _)| p))
}
