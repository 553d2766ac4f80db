//! The essential matrix inside RANSAC, its refinement, and the recovery of R, t from it.
//!
//! - [`EssentialEstimator`]: the [`five_point`](super::five_point) minimal solver as a RANSAC
//!   [`Estimator`]. Its residual is the **Sampson distance in normalised coordinates**,
//!   |x₂ᵀEx₁| / √((Ex₁)₀² + (Ex₁)₁² + (Eᵀx₂)₀² + (Eᵀx₂)₁²). OpenCV's `findEssentialMat`
//!   (calib3d/src/five-point.cpp, `EMEstimatorCallback::computeError`) computes the square of
//!   the same quantity and compares it with the square of `threshold / ((fx + fy) / 2)`, so a
//!   pixel threshold τ there is the threshold τ / f here.
//! - Refinement (optional, on by default; OpenCV 4.6 does none): Levenberg–Marquardt on the sum
//!   of squared Sampson distances of the inliers over the 5-dof manifold of essential matrices,
//!   E = [t]ₓR with R ← R exp([ω]ₓ) and t moved in its tangent plane and renormalised; analytic
//!   Jacobians.
//! - [`recover_pose`]: the four (R, ±t) of [`decompose_essential`] (E = U diag(1,1,0) Vᵀ with
//!   det U = det V = +1, R = U W Vᵀ or U Wᵀ Vᵀ, t = ±u₃, as `cv::decomposeEssentialMat`) and the
//!   cheirality vote of `cv::recoverPose`: each point is triangulated by DLT and counts for a
//!   candidate when it lies in front of both cameras and nearer than `distance_threshold`
//!   (50 baselines, OpenCV's default); the first candidate with the most such points wins, in
//!   OpenCV's order (R₁, t), (R₂, t), (R₁, −t), (R₂, −t).
//!
//! Measured (tests/geometry_two_view.rs, `--nocapture` prints every figure): noise-free, over
//! random general, forward-motion, near-planar, tiny-baseline and far-point scenes, RANSAC +
//! refinement + `recover_pose` recovers R to ≤ 9.5e-15 rad and t to ≤ 3.6e-11 rad (worst: tiny
//! baseline); with 1 px noise (f = 500 px), 50 % outliers and a 3 px threshold RANSAC keeps
//! ≥ 95 % of the true inliers (worst case 0.95). Against OpenCV 4.6's `findEssentialMat` +
//! `recoverPose` on the same noise-free correspondences (30 % outliers, 1e-4 px threshold) the
//! rotations agree to 1.3e-7° and the translations to 3.0e-6° (`ROTATION_VS_OPENCV_DEG` 1e-6°,
//! `TRANSLATION_VS_OPENCV_DEG` 1e-5°; the brief asks 0.01°) — the difference is OpenCV's own
//! error, vistir's against the truth being ≤ 1e-13°. With the 1 px threshold on noise-free data
//! both land anywhere within a pixel of the truth (OpenCV up to 0.4° off here), so parity is
//! measured with a tight threshold.
//!
//! `recover_pose` keeps OpenCV's 50-baseline distance limit by default; a scene entirely farther
//! than that (a tiny baseline) leaves no voter and the first candidate wins, as in OpenCV: pass
//! `distance_threshold: f64::INFINITY` there.

use super::five_point;
use super::ransac::{Estimator, RansacParams, RansacResult, ransac};
use super::triangulation::{RelativePose, triangulate_dlt};
use super::{GeometryError, check_finite, check_same_len};
use nalgebra::{Matrix3, Matrix3x4, Matrix5, Rotation3, Unit, Vector2, Vector3, Vector5};

/// Knobs of [`EssentialEstimator`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct EssentialParams {
    /// Refine the best minimal model on its inliers by Levenberg–Marquardt on the Sampson
    /// distance. Default true.
    pub refine: bool,
    /// Most Levenberg–Marquardt iterations of one refinement. Default 10.
    pub refine_iterations: usize,
}

impl Default for EssentialParams {
    fn default() -> Self {
        Self {
            refine: true,
            refine_iterations: 10,
        }
    }
}

/// The 5-point solver over a set of correspondences (normalised coordinates x/z, y/z).
#[derive(Clone, Debug)]
pub struct EssentialEstimator {
    x1: Vec<Vector3<f64>>,
    x2: Vec<Vector3<f64>>,
    params: EssentialParams,
}

const NAME: &str = "five_point";

impl EssentialEstimator {
    /// Errors: lists of different lengths, a non-finite coordinate. (Too few points is
    /// reported by [`ransac`].)
    pub fn new(
        x1: &[Vector2<f64>],
        x2: &[Vector2<f64>],
        params: EssentialParams,
    ) -> Result<Self, GeometryError> {
        check_same_len(NAME, ("x1", x1.len()), ("x2", x2.len()))?;
        check_finite(NAME, "x1 point", x1)?;
        check_finite(NAME, "x2 point", x2)?;
        Ok(Self {
            x1: x1.iter().map(|p| p.push(1.0)).collect(),
            x2: x2.iter().map(|p| p.push(1.0)).collect(),
            params,
        })
    }
}

/// The signed Sampson distance of one correspondence (homogeneous, z = 1) under `e`.
pub fn sampson_distance(e: &Matrix3<f64>, x1: &Vector3<f64>, x2: &Vector3<f64>) -> f64 {
    let ex1 = e * x1;
    let etx2 = e.tr_mul(x2);
    let s = x2.dot(&ex1);
    let d = ex1.x * ex1.x + ex1.y * ex1.y + etx2.x * etx2.x + etx2.y * etx2.y;
    s / d.sqrt()
}

impl Estimator for EssentialEstimator {
    type Model = Matrix3<f64>;
    const NAME: &'static str = NAME;

    fn sample_size(&self) -> usize {
        5
    }

    fn len(&self) -> usize {
        self.x1.len()
    }

    fn fit(&self, sample: &[usize], models: &mut Vec<Matrix3<f64>>) {
        let h1: [Vector3<f64>; 5] = core::array::from_fn(|k| self.x1[sample[k]]);
        let h2: [Vector3<f64>; 5] = core::array::from_fn(|k| self.x2[sample[k]]);
        five_point::solve(&h1, &h2, models);
    }

    fn residual(&self, e: &Matrix3<f64>, index: usize) -> f64 {
        sampson_distance(e, &self.x1[index], &self.x2[index])
    }

    fn refine(&self, e: &Matrix3<f64>, inliers: &[usize]) -> Option<Matrix3<f64>> {
        if !self.params.refine || inliers.len() <= 5 {
            return None;
        }
        refine_sampson(
            e,
            &self.x1,
            &self.x2,
            inliers,
            self.params.refine_iterations,
        )
    }
}

/// Orthonormal u, v spanning the plane perpendicular to unit `t`.
fn tangent_basis(t: &Vector3<f64>) -> (Vector3<f64>, Vector3<f64>) {
    let helper = if t.x.abs() < 0.9 {
        Vector3::x()
    } else {
        Vector3::y()
    };
    let u = t.cross(&helper).normalize();
    (u, t.cross(&u))
}

/// One correspondence's Sampson distance and its gradient with respect to the nine entries of
/// E (row-major).
fn sampson_with_gradient(
    e: &Matrix3<f64>,
    x1: &Vector3<f64>,
    x2: &Vector3<f64>,
) -> (f64, Matrix3<f64>) {
    let u = e * x1;
    let v = e.tr_mul(x2);
    let s = x2.dot(&u);
    let d = u.x * u.x + u.y * u.y + v.x * v.x + v.y * v.y;
    let sd = d.sqrt();
    // dr/dE = (x₂x₁ᵀ)/√d − s/(2 d^{3/2}) · dd/dE, dd/dEᵢⱼ = 2uᵢx₁ⱼ[i<2] + 2vⱼx₂ᵢ[j<2].
    let g = Matrix3::from_fn(|i, j| {
        let mut dd = 0.0;
        if i < 2 {
            dd += 2.0 * u[i] * x1[j];
        }
        if j < 2 {
            dd += 2.0 * v[j] * x2[i];
        }
        x2[i] * x1[j] / sd - s * dd / (2.0 * d * sd)
    });
    (s / sd, g)
}

fn sampson_cost(
    e: &Matrix3<f64>,
    x1: &[Vector3<f64>],
    x2: &[Vector3<f64>],
    inliers: &[usize],
) -> f64 {
    inliers
        .iter()
        .map(|&i| sampson_distance(e, &x1[i], &x2[i]).powi(2))
        .sum()
}

/// Levenberg–Marquardt on Σ Sampson² over the essential manifold, from `e`. `None` when it
/// cannot start (a non-finite or rank-deficient start) or does not improve the cost.
pub(crate) fn refine_sampson(
    e: &Matrix3<f64>,
    x1: &[Vector3<f64>],
    x2: &[Vector3<f64>],
    inliers: &[usize],
    iterations: usize,
) -> Option<Matrix3<f64>> {
    let (r1, _, t) = decompose_essential_unchecked(e)?;
    let mut rot = r1;
    let mut t = t;
    let essential = |r: &Rotation3<f64>, t: &Vector3<f64>| {
        let m = t.cross_matrix() * r.matrix();
        m / m.norm()
    };
    let mut current = essential(&rot, &t);
    let start_cost = sampson_cost(&current, x1, x2, inliers);
    let mut cost = start_cost;
    let mut lambda = 1e-3;
    for _ in 0..iterations {
        let (bu, bv) = tangent_basis(&t);
        let tx_r = t.cross_matrix() * rot.matrix();
        // dE/dp for p = (ω₁, ω₂, ω₃, a, b): [t]ₓR[eₖ]ₓ, [u]ₓR, [v]ₓR; E is normalised
        // afterwards, which only rescales residuals by a constant near the optimum (‖[t]ₓR‖ = √2).
        let basis_e: [Matrix3<f64>; 5] = [
            tx_r * Vector3::x().cross_matrix(),
            tx_r * Vector3::y().cross_matrix(),
            tx_r * Vector3::z().cross_matrix(),
            bu.cross_matrix() * rot.matrix(),
            bv.cross_matrix() * rot.matrix(),
        ];
        let scale = 1.0 / tx_r.norm();
        let e_now = tx_r * scale;
        let mut jtj = Matrix5::<f64>::zeros();
        let mut jtr = Vector5::<f64>::zeros();
        for &i in inliers {
            let (r, g) = sampson_with_gradient(&e_now, &x1[i], &x2[i]);
            let j = Vector5::from_fn(|k, _| g.dot(&basis_e[k]) * scale);
            jtj += j * j.transpose();
            jtr += j * r;
        }
        let mut improved = false;
        for _ in 0..6 {
            let mut a = jtj;
            for k in 0..5 {
                a[(k, k)] += lambda * jtj[(k, k)].max(1e-12);
            }
            let Some(step) = a.cholesky().map(|c| c.solve(&(-jtr))) else {
                lambda *= 10.0;
                continue;
            };
            let omega = Vector3::new(step[0], step[1], step[2]);
            let rot_new = rot * Rotation3::new(omega);
            let t_new = (t + bu * step[3] + bv * step[4]).normalize();
            let e_new = essential(&rot_new, &t_new);
            let c = sampson_cost(&e_new, x1, x2, inliers);
            if c < cost {
                let rel = (cost - c) / cost.max(f64::MIN_POSITIVE);
                rot = rot_new;
                t = t_new;
                current = e_new;
                cost = c;
                lambda = (lambda * 0.1).max(1e-12);
                improved = rel > 1e-12;
                break;
            }
            lambda *= 10.0;
        }
        if !improved {
            break;
        }
    }
    (cost < start_cost || cost == 0.0).then_some(current)
}

/// RANSAC over the 5-point solver with the default [`EssentialParams`] (refinement on).
///
/// `params.threshold` is a Sampson distance in normalised coordinates: a pixel threshold divided
/// by the focal length. Errors: those of [`EssentialEstimator::new`] and [`ransac`].
pub fn find_essential(
    x1: &[Vector2<f64>],
    x2: &[Vector2<f64>],
    params: &RansacParams,
) -> Result<RansacResult<Matrix3<f64>>, GeometryError> {
    let est = EssentialEstimator::new(x1, x2, EssentialParams::default())?;
    ransac(&est, params)
}

/// An essential matrix's two rotations and its translation direction: (R₁, R₂, t).
pub type EssentialDecomposition = (Rotation3<f64>, Rotation3<f64>, Unit<Vector3<f64>>);

/// The two rotations and the translation direction of an essential matrix, as
/// `cv::decomposeEssentialMat`: the four poses are (R₁, ±t), (R₂, ±t).
///
/// Errors: a non-finite entry.
pub fn decompose_essential(e: &Matrix3<f64>) -> Result<EssentialDecomposition, GeometryError> {
    check_essential_finite("decompose_essential", e)?;
    let (r1, r2, t) = decompose_essential_unchecked(e).ok_or(GeometryError::Degenerate {
        solver: "decompose_essential",
        reason: "the SVD of E failed",
    })?;
    Ok((r1, r2, Unit::new_normalize(t)))
}

fn check_essential_finite(solver: &'static str, e: &Matrix3<f64>) -> Result<(), GeometryError> {
    match e.iter().position(|v| !v.is_finite()) {
        Some(index) => Err(GeometryError::NonFinite {
            solver,
            what: "E entry (column-major)",
            index,
        }),
        None => Ok(()),
    }
}

fn decompose_essential_unchecked(
    e: &Matrix3<f64>,
) -> Option<(Rotation3<f64>, Rotation3<f64>, Vector3<f64>)> {
    let svd = e.svd(true, true);
    let (mut u, mut v_t) = (svd.u?, svd.v_t?);
    // Order the singular triplets by decreasing value, so that u₃ spans the left null space.
    let s = svd.singular_values;
    let mut order = [0, 1, 2];
    order.sort_by(|&a, &b| s[b].total_cmp(&s[a]));
    let u_sorted =
        Matrix3::from_columns(&[u.column(order[0]), u.column(order[1]), u.column(order[2])]);
    let v_sorted = Matrix3::from_rows(&[v_t.row(order[0]), v_t.row(order[1]), v_t.row(order[2])]);
    u = u_sorted;
    v_t = v_sorted;
    if u.determinant() < 0.0 {
        u = -u;
    }
    if v_t.determinant() < 0.0 {
        v_t = -v_t;
    }
    let w = Matrix3::new(0.0, 1.0, 0.0, -1.0, 0.0, 0.0, 0.0, 0.0, 1.0);
    let r1 = Rotation3::from_matrix_unchecked(u * w * v_t);
    let r2 = Rotation3::from_matrix_unchecked(u * w.transpose() * v_t);
    let t = u.column(2).into_owned();
    t.iter().all(|x| x.is_finite()).then_some((r1, r2, t))
}

/// Knobs of [`recover_pose`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RecoverPoseParams {
    /// Points at or beyond this depth in either camera (units of the baseline, |t| = 1) do not
    /// vote: far points' depth signs are unreliable. Default 50 (OpenCV's `distanceThresh`).
    pub distance_threshold: f64,
}

impl Default for RecoverPoseParams {
    fn default() -> Self {
        Self {
            distance_threshold: 50.0,
        }
    }
}

/// The pose [`recover_pose`] chose and which points support it.
#[derive(Clone, Debug, PartialEq)]
pub struct RecoveredPose {
    /// cam2_from_cam1 with a unit translation.
    pub pose: RelativePose,
    /// One entry per correspondence: in the input mask (if any), in front of both cameras and
    /// nearer than the distance threshold under `pose`.
    pub mask: Vec<bool>,
    /// The number of `true` entries of `mask`.
    pub good: usize,
}

/// R and the unit t of cam2_from_cam1 from an essential matrix and the correspondences
/// (normalised coordinates), by the cheirality vote of `cv::recoverPose`; `mask` restricts the
/// vote to those points (e.g. RANSAC's inliers).
///
/// Errors: no correspondence, lists (or the mask) of different lengths, a non-finite entry,
/// a bad distance threshold.
pub fn recover_pose(
    e: &Matrix3<f64>,
    x1: &[Vector2<f64>],
    x2: &[Vector2<f64>],
    mask: Option<&[bool]>,
    params: &RecoverPoseParams,
) -> Result<RecoveredPose, GeometryError> {
    const SOLVER: &str = "recover_pose";
    if !(params.distance_threshold > 0.0) {
        return Err(GeometryError::InvalidParams {
            field: "distance_threshold",
            reason: "must be > 0".to_owned(),
        });
    }
    check_same_len(SOLVER, ("x1", x1.len()), ("x2", x2.len()))?;
    if let Some(m) = mask {
        check_same_len(SOLVER, ("x1", x1.len()), ("mask", m.len()))?;
    }
    if x1.is_empty() {
        return Err(GeometryError::TooFewPoints {
            solver: SOLVER,
            needed: 1,
            got: 0,
        });
    }
    check_finite(SOLVER, "x1 point", x1)?;
    check_finite(SOLVER, "x2 point", x2)?;
    check_essential_finite(SOLVER, e)?;
    let (r1, r2, t) = decompose_essential_unchecked(e).ok_or(GeometryError::Degenerate {
        solver: SOLVER,
        reason: "the SVD of E failed",
    })?;
    let candidates = [(r1, t), (r2, t), (r1, -t), (r2, -t)];
    let p0 = Matrix3x4::identity();
    let dist = params.distance_threshold;
    let mut best: Option<(usize, Vec<bool>, RelativePose)> = None;
    for (rotation, translation) in candidates {
        let pose = RelativePose {
            rotation,
            translation,
        };
        let p = pose.projection();
        let votes: Vec<bool> = x1
            .iter()
            .zip(x2)
            .enumerate()
            .map(|(i, (a, b))| {
                if mask.is_some_and(|m| !m[i]) {
                    return false;
                }
                let q = triangulate_dlt(&p0, &p, a, b);
                // OpenCV's test: Q₂Q₃ > 0, Q₂/Q₃ < d, then (P Q/Q₃)₂ in (0, d).
                if !(q.z * q.w > 0.0) {
                    return false;
                }
                let x = q / q.w;
                if !(x.z < dist) {
                    return false;
                }
                let z2 = (p * x).z;
                z2 > 0.0 && z2 < dist
            })
            .collect();
        let good = votes.iter().filter(|&&v| v).count();
        if best.as_ref().is_none_or(|(g, _, _)| good > *g) {
            best = Some((good, votes, pose));
        }
    }
    let (good, mask, pose) = best.ok_or(GeometryError::Degenerate {
        solver: SOLVER,
        reason: "no candidate pose",
    })?;
    Ok(RecoveredPose {
        pose: RelativePose {
            rotation: pose.rotation,
            translation: pose.translation.normalize(),
        },
        mask,
        good,
    })
}

/// The essential matrix E = [t]ₓR of a pose, scaled to unit Frobenius norm (zero for t = 0).
pub fn essential_from_pose(pose: &RelativePose) -> Matrix3<f64> {
    let e = pose.essential();
    let n = e.norm();
    if n > 0.0 { e / n } else { e }
}

/// The angle of the rotation between `a` and `b`, radians, accurate near zero (atan2 of the
/// skew and symmetric parts of aᵀb, not the acos of its trace, which loses half the digits).
pub fn rotation_angle(a: &Rotation3<f64>, b: &Rotation3<f64>) -> f64 {
    let m = a.matrix().tr_mul(b.matrix());
    let skew = Vector3::new(
        m[(2, 1)] - m[(1, 2)],
        m[(0, 2)] - m[(2, 0)],
        m[(1, 0)] - m[(0, 1)],
    );
    (0.5 * skew.norm()).atan2(0.5 * (m.trace() - 1.0))
}

/// The distance between two essential matrices up to scale and sign: ‖Ê₁ − Ê₂‖ minimised over
/// the sign, both scaled to unit Frobenius norm.
pub fn essential_distance(a: &Matrix3<f64>, b: &Matrix3<f64>) -> f64 {
    let a = a / a.norm();
    let b = b / b.norm();
    (a - b).norm().min((a + b).norm())
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Point3;

    fn scene() -> (RelativePose, Vec<Vector2<f64>>, Vec<Vector2<f64>>) {
        let pose = RelativePose {
            rotation: Rotation3::from_euler_angles(0.1, -0.15, 0.05),
            translation: Vector3::new(0.6, 0.1, -0.2).normalize(),
        };
        let (mut x1, mut x2) = (Vec::new(), Vec::new());
        for i in 0..40 {
            let f = i as f64;
            let p = Point3::new(
                (f * 0.37).sin() * 2.0,
                (f * 0.71).cos() * 1.5,
                4.0 + (f * 0.13).sin() * 2.0,
            );
            let q = pose.transform(&p);
            x1.push(Vector2::new(p.x / p.z, p.y / p.z));
            x2.push(Vector2::new(q.x / q.z, q.y / q.z));
        }
        (pose, x1, x2)
    }

    #[test]
    fn ransac_and_recover_pose_find_the_truth() {
        let (pose, x1, x2) = scene();
        let params = RansacParams {
            threshold: 1e-6,
            ..RansacParams::default()
        };
        let res = find_essential(&x1, &x2, &params).unwrap();
        assert_eq!(res.inliers.len(), 40);
        assert!(essential_distance(&res.model, &pose.essential()) < 1e-9);
        let rec = recover_pose(&res.model, &x1, &x2, None, &RecoverPoseParams::default()).unwrap();
        assert_eq!(rec.good, 40);
        assert!(rotation_angle(&rec.pose.rotation, &pose.rotation) < 1e-12);
        assert!((rec.pose.translation - pose.translation).norm() < 1e-9);
    }

    #[test]
    fn refinement_lowers_the_sampson_cost() {
        let (pose, x1, mut x2) = scene();
        for (i, p) in x2.iter_mut().enumerate() {
            p.x += 1e-3 * ((i * 7 % 11) as f64 / 11.0 - 0.5);
        }
        let est = EssentialEstimator::new(&x1, &x2, EssentialParams::default()).unwrap();
        let all: Vec<usize> = (0..x1.len()).collect();
        // Start 0.01 rad off the truth: the refinement must end below the truth's cost (the
        // optimum is at most that) and far below the start's.
        let truth = sampson_cost(&pose.essential(), &est.x1, &est.x2, &all);
        let off = RelativePose {
            rotation: pose.rotation * Rotation3::new(Vector3::new(0.01, 0.0, -0.005)),
            ..pose
        };
        let e0 = off.essential();
        let before = sampson_cost(&e0, &est.x1, &est.x2, &all);
        let e1 = est.refine(&e0, &all).unwrap();
        let after = sampson_cost(&e1, &est.x1, &est.x2, &all);
        eprintln!("Sampson cost: truth {truth:e}, start {before:e}, refined {after:e}");
        assert!(
            after <= truth && after < 1e-3 * before,
            "{truth:e}: {before:e} -> {after:e}"
        );
    }
}
