//! The VIO's persistent landmark map and relocalisation against it after a blank stretch.
//!
//! * **Map.** Every landmark the backend triangulates gets a [`MapPoint`]: its latest position
//!   estimate in `Target` (refreshed at each keyframe while the landmark is in the smoother,
//!   frozen at its last value once the smoother marginalises it) and a 256-bit rBRIEF
//!   descriptor ([`crate::features::orb::orb_describe`] at the track's pixel in the latest
//!   keyframe that observed it). A landmark near the image edge (no descriptor there) keeps its
//!   older descriptor; one never described is not in the map.
//! * **Bound.** At most [`RelocParams::max_map_points`] points: beyond it, the points last seen
//!   longest ago are dropped (ties: the older landmark id first). The map thereby holds the
//!   most recently seen part of the target, which is what a short blank stretch returns to.
//! * **Matching** ([`relocalise`]): the map points in front of the IMU-predicted camera whose
//!   projection falls inside the image grown by [`RelocParams::view_margin`] of its size on
//!   every side are the candidates (the prediction has drifted, so the window is generous; what
//!   it removes — points behind the camera or far outside the view — could only give false
//!   matches). Brute-force Hamming matching of the frame's descriptors against them with
//!   cross-check, Lowe's ratio [`RelocParams::ratio`] and at most
//!   [`RelocParams::max_hamming_bits`].
//! * **Pose.** P3P RANSAC + refinement ([`crate::geometry::pnp::solve_pnp_ransac`], seeded)
//!   on the matches, inlier threshold [`RelocParams::ransac_threshold_px`]; success needs
//!   [`RelocParams::min_inliers`] inliers. The pose prior's covariance is the fit's,
//!   σ² (JᵀJ)⁻¹ with σ = [`RelocParams::pixel_sigma_px`] over the inliers' pixel Jacobians in
//!   the pose's tangent space (gtsam's `x·Exp(δ)`, δ = [ω; v]), plus the floors
//!   [`RelocParams::min_sigma_rotation_rad`]² and [`RelocParams::min_sigma_position_m`]² on the
//!   diagonal (the map points carry their own error, which the fit does not see).
//!
//! * **Binding** ([`RelocParams::bind_matches`], done by the VIO): each inlier track becomes a
//!   new landmark at its map point's position with a prior of σ
//!   [`RelocParams::map_point_sigma_m`]; the map point moves to the new landmark's index.
//!
//! A failed relocalisation (empty map, too few candidates or matches, no PnP model, a singular
//! fit) is `None`, not an error.

use std::collections::BTreeMap;

use nalgebra::{DMatrix, Isometry3, Matrix2x3, Matrix3, Matrix6, Translation3, UnitQuaternion};
use nalgebra::{Vector2, Vector3};

use crate::camera::Intrinsics;
use crate::features::Descriptor;
use crate::features::matching::{MatchParams, match_brute_force};
use crate::geometry::GeometryError;
use crate::geometry::pnp::solve_pnp_ransac;
use crate::geometry::ransac::RansacParams;
use crate::slam::SlamError;
use crate::slam::types::TrackId;

/// Settings of the map and of relocalisation (a field of [`super::VioParams`]).
#[derive(Clone, Debug, PartialEq)]
pub struct RelocParams {
    /// Keep a map and relocalise against it. Default true.
    pub enabled: bool,
    /// The VIO is lost after this many consecutive IMU-only frames (`tracking_ok = false`), or
    /// on a tracked frame whose observations are all new detections (every frontend track
    /// died). Default 1: at the scenarios' 0.1 Hz one IMU-only frame is 10 s without vision,
    /// and the frontend keeps no track through a blank frame.
    pub lost_after_frames: usize,
    /// Keyframes with vision on which a lost VIO tries to relocalise before it gives up and
    /// carries on with the new landmarks alone. Default 5.
    pub max_attempts: usize,
    /// Most points in the map (see the module doc for the rule). Default 5000: ≈ 35 times the
    /// landmarks alive at once on the 15m-range orbit, 0.2 MB, and brute-force matching 300
    /// descriptors against all of them costs ≈ 1.5 M Hamming distances.
    pub max_map_points: usize,
    /// Candidate window beyond each image edge, as a fraction of the image's width (height).
    /// Default 0.5: the view doubled, ≈ 6° at the VIS camera's 25° field of view, which covers
    /// a 1.5 m drift at 15 m.
    pub view_margin: f64,
    /// Lowe's ratio on the two best Hamming distances. Default 0.8 (Lowe's value; Kimera's
    /// loop closer uses 0.9 on whole keyframes, where the geometric check that follows sees more
    /// outliers than PnP RANSAC here can afford).
    pub ratio: f32,
    /// Largest Hamming distance of a match, bits. Default 64 (a quarter of the bits;
    /// ORB-SLAM's strict threshold is 50, its loose one 100).
    pub max_hamming_bits: u32,
    /// PnP RANSAC inlier threshold (reprojection error), px. Default 3 (Kimera's pixel σ: map
    /// points a few cm off still pass at the scenarios' ranges).
    pub ransac_threshold_px: f64,
    /// PnP RANSAC samples (cap). Default 500: 99.9 % confidence of an all-inlier triple down
    /// to a 24 % inlier ratio.
    pub ransac_max_iterations: usize,
    /// Fewest PnP inliers of a relocalisation. Default 15 (Kimera's mono RANSAC minimum is 10
    /// on verified tracks; descriptor matches are less reliable, so a margin).
    pub min_inliers: usize,
    /// Pixel σ of the fit's covariance, px. Default 3 (Kimera's smart-factor σ).
    pub pixel_sigma_px: f64,
    /// Floor on the prior's rotation σ, rad. Default 1e-3.
    pub min_sigma_rotation_rad: f64,
    /// Floor on the prior's position σ, m. Default 0.01 (about a landmark's error at 15 m).
    pub min_sigma_position_m: f64,
    /// Seed of the RANSAC samples (mixed with the frame index).
    pub seed: u64,
    /// Bind the PnP inlier tracks to their map points: each becomes a landmark at the map
    /// position with a prior of σ `map_point_sigma_m`, so the frames after the relocalisation
    /// keep seeing the old map instead of landmarks triangulated afresh. Default true.
    pub bind_matches: bool,
    /// σ of a bound landmark's prior, m. Default 0.02 (the map is as good as the poses it was
    /// triangulated from: 2.3 cm off at the end of the tracked stretch of `tests/vio_reloc.rs`).
    pub map_point_sigma_m: f64,
}

impl Default for RelocParams {
    fn default() -> Self {
        Self {
            enabled: true,
            lost_after_frames: 1,
            max_attempts: 5,
            max_map_points: 5000,
            view_margin: 0.5,
            ratio: 0.8,
            max_hamming_bits: 64,
            ransac_threshold_px: 3.0,
            ransac_max_iterations: 500,
            min_inliers: 15,
            pixel_sigma_px: 3.0,
            min_sigma_rotation_rad: 1e-3,
            min_sigma_position_m: 0.01,
            seed: 0,
            bind_matches: true,
            map_point_sigma_m: 0.02,
        }
    }
}

impl RelocParams {
    pub(crate) fn validate(&self) -> Result<(), SlamError> {
        let bad = |field, reason: String| Err(SlamError::InvalidParams { field, reason });
        for (field, v) in [
            ("relocalisation.lost_after_frames", self.lost_after_frames),
            ("relocalisation.max_attempts", self.max_attempts),
            ("relocalisation.max_map_points", self.max_map_points),
            (
                "relocalisation.ransac_max_iterations",
                self.ransac_max_iterations,
            ),
        ] {
            if v == 0 {
                return bad(field, "must be ≥ 1, got 0".into());
            }
        }
        if self.min_inliers < 4 {
            return bad(
                "relocalisation.min_inliers",
                format!(
                    "must be ≥ 4 (P3P needs 3 and a check), got {}",
                    self.min_inliers
                ),
            );
        }
        if !(self.view_margin.is_finite() && self.view_margin >= 0.0) {
            return bad(
                "relocalisation.view_margin",
                format!("must be finite and ≥ 0, got {}", self.view_margin),
            );
        }
        if !(self.ratio > 0.0 && self.ratio <= 1.0) {
            return bad(
                "relocalisation.ratio",
                format!("must lie in (0, 1], got {}", self.ratio),
            );
        }
        if self.max_hamming_bits > 256 {
            return bad(
                "relocalisation.max_hamming_bits",
                format!("must be ≤ 256, got {}", self.max_hamming_bits),
            );
        }
        for (field, v) in [
            (
                "relocalisation.ransac_threshold_px",
                self.ransac_threshold_px,
            ),
            ("relocalisation.pixel_sigma_px", self.pixel_sigma_px),
            (
                "relocalisation.min_sigma_rotation_rad",
                self.min_sigma_rotation_rad,
            ),
            (
                "relocalisation.min_sigma_position_m",
                self.min_sigma_position_m,
            ),
            ("relocalisation.map_point_sigma_m", self.map_point_sigma_m),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return bad(field, format!("must be finite and > 0, got {v}"));
            }
        }
        Ok(())
    }
}

/// One remembered landmark.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) struct MapPoint {
    /// Latest estimate, `Target` (m).
    pub position: Vector3<f64>,
    pub descriptor: Descriptor,
    /// Latest keyframe that observed it.
    pub last_seen: u64,
}

/// The landmarks of the run, by landmark index (see the module doc).
#[derive(Clone, Debug, Default)]
pub(crate) struct LandmarkMap {
    points: BTreeMap<u64, MapPoint>,
}

impl LandmarkMap {
    pub fn len(&self) -> usize {
        self.points.len()
    }

    pub fn is_empty(&self) -> bool {
        self.points.is_empty()
    }

    #[cfg(test)]
    pub fn get(&self, landmark: u64) -> Option<&MapPoint> {
        self.points.get(&landmark)
    }

    /// Landmark `landmark` seen in `keyframe` at `position`: inserted when new and described,
    /// else its position, last-seen keyframe and (when given) descriptor are updated.
    pub fn observe(
        &mut self,
        landmark: u64,
        position: Vector3<f64>,
        descriptor: Option<Descriptor>,
        keyframe: u64,
    ) {
        match (self.points.get_mut(&landmark), descriptor) {
            (Some(p), d) => {
                p.position = position;
                p.last_seen = p.last_seen.max(keyframe);
                if let Some(d) = d {
                    p.descriptor = d;
                }
            }
            (None, Some(descriptor)) => {
                self.points.insert(
                    landmark,
                    MapPoint {
                        position,
                        descriptor,
                        last_seen: keyframe,
                    },
                );
            }
            (None, None) => {}
        }
    }

    /// Removes a point (handed over to another landmark index).
    pub fn remove(&mut self, landmark: u64) -> Option<MapPoint> {
        self.points.remove(&landmark)
    }

    /// Inserts (or replaces) a point.
    pub fn insert(&mut self, landmark: u64, point: MapPoint) {
        self.points.insert(landmark, point);
    }

    /// A new estimate of a landmark still in the smoother (ignored when not in the map).
    pub fn set_position(&mut self, landmark: u64, position: Vector3<f64>) {
        if let Some(p) = self.points.get_mut(&landmark) {
            p.position = position;
        }
    }

    /// Drops the points last seen longest ago (then the oldest ids) beyond `max_points`.
    pub fn prune(&mut self, max_points: usize) {
        let excess = self.points.len().saturating_sub(max_points);
        if excess == 0 {
            return;
        }
        let mut order: Vec<(u64, u64)> = self
            .points
            .iter()
            .map(|(&id, p)| (p.last_seen, id))
            .collect();
        order.sort_unstable();
        for &(_, id) in &order[..excess] {
            self.points.remove(&id);
        }
    }

    /// Points in front of `world_from_cam` projecting inside the image grown by `margin` of
    /// its size on each side, by landmark index.
    pub fn candidates(
        &self,
        world_from_cam: &Isometry3<f64>,
        k: &Intrinsics,
        margin: f64,
    ) -> Vec<(u64, MapPoint)> {
        let (w, h) = (k.width as f64, k.height as f64);
        let (mx, my) = (margin * w, margin * h);
        self.points
            .iter()
            .filter(|(_, p)| {
                let pc = world_from_cam.inverse_transform_point(&p.position.into());
                if pc.z <= 0.0 {
                    return false;
                }
                let (u, v) = k.project(&pc.coords);
                u >= -0.5 - mx && u <= w - 0.5 + mx && v >= -0.5 - my && v <= h - 0.5 + my
            })
            .map(|(&id, p)| (id, *p))
            .collect()
    }
}

/// A frame's feature offered for relocalisation.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) struct Query {
    pub track: TrackId,
    pub px: Vector2<f64>,
    pub descriptor: Descriptor,
}

/// A successful relocalisation.
#[derive(Clone, Debug, PartialEq)]
pub(crate) struct Relocalisation {
    /// The camera pose from PnP, `Target` ← `Cam`.
    pub world_from_cam: Isometry3<f64>,
    /// Covariance of the pose in its tangent space ([ω; v], gtsam's order).
    pub covariance: Matrix6<f64>,
    /// Descriptor matches PnP ran on.
    pub matches: usize,
    /// (track, landmark) of the PnP inliers.
    pub inliers: Vec<(TrackId, u64)>,
}

/// Relocalises the queries against `map` (see the module doc); `predicted` is the IMU's
/// `world_from_cam`. Returns the relocalisation (`None` when it does not succeed) and the
/// number of descriptor matches PnP ran on (0 when it stopped before); `Err` only for bad
/// parameters.
pub(crate) fn relocalise(
    map: &LandmarkMap,
    queries: &[Query],
    predicted: &Isometry3<f64>,
    k: &Intrinsics,
    params: &RelocParams,
    frame: usize,
) -> Result<(Option<Relocalisation>, usize), SlamError> {
    params.validate()?;
    let bad = |e: String| SlamError::InvalidParams {
        field: "relocalisation",
        reason: e,
    };
    let candidates = map.candidates(predicted, k, params.view_margin);
    if candidates.len() < params.min_inliers || queries.len() < params.min_inliers {
        return Ok((None, 0));
    }
    let query_desc: Vec<Descriptor> = queries.iter().map(|q| q.descriptor).collect();
    let train_desc: Vec<Descriptor> = candidates.iter().map(|(_, p)| p.descriptor).collect();
    let matches = match_brute_force(
        &query_desc,
        &train_desc,
        &MatchParams {
            ratio: Some(params.ratio),
            cross_check: true,
            max_distance: Some(params.max_hamming_bits),
        },
    )
    .map_err(|e| bad(e.to_string()))?;
    let n = matches.len();
    if n < params.min_inliers {
        return Ok((None, n));
    }
    let world: Vec<Vector3<f64>> = matches
        .iter()
        .map(|m| candidates[m.train].1.position)
        .collect();
    let image: Vec<Vector2<f64>> = matches
        .iter()
        .map(|m| {
            let px = queries[m.query].px;
            Vector2::new((px.x - k.cx) / k.fx, (px.y - k.cy) / k.fy)
        })
        .collect();
    let ransac = RansacParams {
        threshold: params.ransac_threshold_px / k.fx.max(k.fy),
        confidence: 0.999,
        max_iterations: params.ransac_max_iterations,
        min_iterations: 1,
        min_inliers: params.min_inliers,
        seed: params.seed ^ (frame as u64).wrapping_mul(0x9e37_79b9_7f4a_7c15),
    };
    let fit = match solve_pnp_ransac(&world, &image, &ransac) {
        Ok(fit) => fit,
        Err(
            GeometryError::NoModel { .. }
            | GeometryError::TooFewPoints { .. }
            | GeometryError::Degenerate { .. },
        ) => return Ok((None, n)),
        Err(e) => return Err(bad(e.to_string())),
    };
    let cam_from_world = fit.model;
    let r_wc = cam_from_world.rotation.inverse();
    let world_from_cam = Isometry3::from_parts(
        Translation3::from(r_wc * -cam_from_world.translation),
        UnitQuaternion::from_rotation_matrix(&r_wc),
    );
    let inlier_points: Vec<Vector3<f64>> = fit.inliers.iter().map(|&i| world[i]).collect();
    let Some(covariance) = fit_covariance(&world_from_cam, &inlier_points, k, params) else {
        return Ok((None, n));
    };
    let found = Relocalisation {
        world_from_cam,
        covariance,
        matches: matches.len(),
        inliers: fit
            .inliers
            .iter()
            .map(|&i| {
                let m = matches[i];
                (queries[m.query].track, candidates[m.train].0)
            })
            .collect(),
    };
    Ok((Some(found), n))
}

/// σ² (JᵀJ)⁻¹ of the pixel reprojections of `points` at `world_from_cam` in the pose's tangent
/// space (x·Exp(δ), δ = [ω; v]: x_cam ← x_cam + [x_cam]ₓ ω − v to first order), plus the
/// floors; `None` when a point is behind the camera or JᵀJ is singular.
pub(crate) fn fit_covariance(
    world_from_cam: &Isometry3<f64>,
    points: &[Vector3<f64>],
    k: &Intrinsics,
    params: &RelocParams,
) -> Option<Matrix6<f64>> {
    let mut info = Matrix6::<f64>::zeros();
    for p in points {
        let c = world_from_cam.inverse_transform_point(&(*p).into()).coords;
        if c.z <= 0.0 {
            return None;
        }
        let (iz, iz2) = (1.0 / c.z, 1.0 / (c.z * c.z));
        let d_proj = Matrix2x3::new(
            k.fx * iz,
            0.0,
            -k.fx * c.x * iz2,
            0.0,
            k.fy * iz,
            -k.fy * c.y * iz2,
        );
        let d_rot = d_proj * c.cross_matrix();
        let d_pos = -d_proj * Matrix3::identity();
        let mut j = nalgebra::Matrix2x6::<f64>::zeros();
        j.fixed_view_mut::<2, 3>(0, 0).copy_from(&d_rot);
        j.fixed_view_mut::<2, 3>(0, 3).copy_from(&d_pos);
        info += j.transpose() * j;
    }
    let s2 = params.pixel_sigma_px * params.pixel_sigma_px;
    let mut cov = info.try_inverse()? * s2;
    if !cov.iter().all(|x| x.is_finite()) {
        return None;
    }
    for i in 0..3 {
        cov[(i, i)] += params.min_sigma_rotation_rad.powi(2);
        cov[(i + 3, i + 3)] += params.min_sigma_position_m.powi(2);
    }
    let sym = (cov + cov.transpose()) * 0.5;
    // The noise model wants a positive-definite covariance (a near-singular JᵀJ inverts to
    // garbage): check it here so a poor fit is "not relocalised".
    DMatrix::from_column_slice(6, 6, sym.as_slice())
        .cholesky()
        .map(|_| sym)
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    fn reloc_only(
        map: &LandmarkMap,
        queries: &[Query],
        predicted: &Isometry3<f64>,
        k: &Intrinsics,
        params: &RelocParams,
        frame: usize,
    ) -> Result<Option<Relocalisation>, SlamError> {
        relocalise(map, queries, predicted, k, params, frame).map(|r| r.0)
    }

    fn k() -> Intrinsics {
        Intrinsics {
            fx: 400.0,
            fy: 400.0,
            cx: 159.5,
            cy: 119.5,
            width: 320,
            height: 240,
        }
    }

    fn random_descriptor(rng: &mut ChaCha8Rng) -> Descriptor {
        let mut d = [0u8; 32];
        rng.fill(&mut d[..]);
        Descriptor(d)
    }

    /// Flips `n` distinct bits.
    fn flip(d: &Descriptor, n: usize, rng: &mut ChaCha8Rng) -> Descriptor {
        let mut out = *d;
        let mut bits: Vec<usize> = (0..256).collect();
        for i in 0..n {
            let j = rng.random_range(i..256);
            bits.swap(i, j);
            out.0[bits[i] / 8] ^= 1 << (bits[i] % 8);
        }
        out
    }

    /// Camera at `c` looking along +z (camera axes = Target axes).
    fn at(c: Vector3<f64>) -> Isometry3<f64> {
        Isometry3::from_parts(Translation3::from(c), UnitQuaternion::identity())
    }

    /// 80 map points on two planes 5 and 6 m ahead of the origin camera, and their views from
    /// `truth`: each query's descriptor is its map point's with 10 bits flipped.
    fn scene(truth: &Isometry3<f64>, seed: u64) -> (LandmarkMap, Vec<Query>) {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let mut map = LandmarkMap::default();
        let mut queries = Vec::new();
        for id in 0..80u64 {
            let z = if id % 2 == 0 { 5.0 } else { 6.0 };
            let p = Vector3::new(rng.random_range(-1.8..1.8), rng.random_range(-1.3..1.3), z);
            let d = random_descriptor(&mut rng);
            map.observe(id, p, Some(d), id / 10);
            let pc = truth.inverse_transform_point(&p.into()).coords;
            let (u, v) = k().project(&pc);
            if (0.0..320.0).contains(&u) && (0.0..240.0).contains(&v) {
                queries.push(Query {
                    track: 1000 + id,
                    px: Vector2::new(u, v),
                    descriptor: flip(&d, 10, &mut rng),
                });
            }
        }
        (map, queries)
    }

    /// Noise-free pixels and exact map points: the PnP pose is the truth to LM's tolerance.
    const EXACT_POSE_TOL: f64 = 1e-9;
    /// Analytic against central-difference covariance (h = 1e-6: truncation O(h²) and
    /// rounding ≈ 1e-10 relative on the Jacobian, amplified by the poor conditioning of a
    /// narrow-view fit; measured 1.0e-10).
    const COVARIANCE_REL_TOL: f64 = 1e-8;

    #[test]
    fn relocalises_from_a_drifted_prediction_and_binds_the_right_tracks() {
        let truth = at(Vector3::new(0.3, -0.1, 0.2));
        let (map, queries) = scene(&truth, 1);
        // The IMU prediction 40 cm and 2° off.
        let predicted = Isometry3::from_parts(
            Translation3::new(0.6, 0.15, 0.1),
            UnitQuaternion::from_euler_angles(0.02, -0.03, 0.01),
        );
        let p = RelocParams::default();
        let r = reloc_only(&map, &queries, &predicted, &k(), &p, 7)
            .unwrap()
            .expect("relocalised");
        let dp = (r.world_from_cam.translation.vector - truth.translation.vector).norm();
        let dr = r.world_from_cam.rotation.angle_to(&truth.rotation);
        println!(
            "reloc: {} queries, {} matches, {} inliers, error {dp:.2e} m / {dr:.2e} rad",
            queries.len(),
            r.matches,
            r.inliers.len()
        );
        assert!(dp < EXACT_POSE_TOL && dr < EXACT_POSE_TOL, "{dp} {dr}");
        assert_eq!(r.inliers.len(), queries.len());
        assert!(r.inliers.iter().all(|&(t, l)| t == 1000 + l));
        // The covariance: σ² (JᵀJ)⁻¹ with J by central differences of x·Exp(δ) (to first
        // order x · (Exp(ω), v)), plus the floors.
        let inliers: Vec<Vector3<f64>> = r
            .inliers
            .iter()
            .map(|&(_, l)| map.get(l).unwrap().position)
            .collect();
        let pose = r.world_from_cam;
        let pixels = |x: &Isometry3<f64>| -> Vec<f64> {
            inliers
                .iter()
                .flat_map(|p| {
                    let (u, v) = k().project(&x.inverse_transform_point(&(*p).into()).coords);
                    [u, v]
                })
                .collect()
        };
        let h = 1e-6;
        let mut jac = DMatrix::<f64>::zeros(2 * inliers.len(), 6);
        for c in 0..6 {
            let mut d = [0.0; 6];
            d[c] = h;
            let step = |s: f64| {
                let w = Vector3::new(d[0], d[1], d[2]) * s;
                let v = Vector3::new(d[3], d[4], d[5]) * s;
                pose * Isometry3::from_parts(Translation3::from(v), UnitQuaternion::new(w))
            };
            let (a, b) = (pixels(&step(1.0)), pixels(&step(-1.0)));
            for row in 0..a.len() {
                jac[(row, c)] = (a[row] - b[row]) / (2.0 * h);
            }
        }
        let mut want = (jac.transpose() * &jac).try_inverse().unwrap() * (p.pixel_sigma_px.powi(2));
        for i in 0..3 {
            want[(i, i)] += p.min_sigma_rotation_rad.powi(2);
            want[(i + 3, i + 3)] += p.min_sigma_position_m.powi(2);
        }
        let rel = (DMatrix::from_column_slice(6, 6, r.covariance.as_slice()) - &want).amax()
            / want.amax();
        println!("fit covariance vs numerical: {rel:.1e} relative");
        assert!(rel < COVARIANCE_REL_TOL, "{rel}");
    }

    #[test]
    fn failures_are_none_not_errors() {
        let truth = at(Vector3::zeros());
        let (map, queries) = scene(&truth, 2);
        let p = RelocParams::default();
        let k = k();
        // Empty map, no queries.
        let empty = LandmarkMap::default();
        assert_eq!(reloc_only(&empty, &queries, &truth, &k, &p, 0), Ok(None));
        assert_eq!(reloc_only(&map, &[], &truth, &k, &p, 0), Ok(None));
        // Too few queries.
        assert_eq!(
            reloc_only(&map, &queries[..10], &truth, &k, &p, 0),
            Ok(None)
        );
        // Descriptors that match nothing.
        let mut rng = ChaCha8Rng::seed_from_u64(9);
        let unrelated: Vec<Query> = queries
            .iter()
            .map(|q| Query {
                descriptor: random_descriptor(&mut rng),
                ..*q
            })
            .collect();
        assert_eq!(reloc_only(&map, &unrelated, &truth, &k, &p, 0), Ok(None));
        // Right descriptors at scrambled pixels: matches, but no PnP consensus.
        let mut scrambled = queries.clone();
        for q in scrambled.iter_mut() {
            q.px = Vector2::new(rng.random_range(0.0..320.0), rng.random_range(0.0..240.0));
        }
        assert_eq!(reloc_only(&map, &scrambled, &truth, &k, &p, 0), Ok(None));
        // Every map point on one line through the camera: degenerate, not relocalised.
        let mut line = LandmarkMap::default();
        let mut line_q = Vec::new();
        for id in 0..30u64 {
            let d = random_descriptor(&mut rng);
            line.observe(
                id,
                Vector3::new(0.0, 0.0, 3.0 + id as f64 * 0.1),
                Some(d),
                0,
            );
            line_q.push(Query {
                track: id,
                px: Vector2::new(k.cx, k.cy),
                descriptor: d,
            });
        }
        assert_eq!(reloc_only(&line, &line_q, &truth, &k, &p, 0), Ok(None));
        // The map is behind the predicted camera: no candidates.
        let behind = Isometry3::from_parts(
            Translation3::new(0.0, 0.0, 20.0),
            UnitQuaternion::identity(),
        );
        assert_eq!(reloc_only(&map, &queries, &behind, &k, &p, 0), Ok(None));
        // Bad parameters are an error naming the field.
        let bad = RelocParams {
            ratio: 1.5,
            ..p.clone()
        };
        assert!(matches!(
            reloc_only(&map, &queries, &truth, &k, &bad, 0),
            Err(SlamError::InvalidParams {
                field: "relocalisation.ratio",
                ..
            })
        ));
    }

    #[test]
    fn the_view_window_and_the_ratio_test_filter_candidates() {
        let mut map = LandmarkMap::default();
        let d = Descriptor([0; 32]);
        let cam = at(Vector3::zeros());
        // Centre, just outside the image, beyond the margin, behind.
        for (id, p) in [
            (0, Vector3::new(0.0, 0.0, 5.0)),
            (1, Vector3::new(2.5, 0.0, 5.0)), // u = 359.5: inside the 0.5 margin
            (2, Vector3::new(10.0, 0.0, 5.0)), // u = 959.5: outside
            (3, Vector3::new(0.0, 0.0, -5.0)),
        ] {
            map.observe(id, p, Some(d), 0);
        }
        let ids =
            |m: f64| -> Vec<u64> { map.candidates(&cam, &k(), m).iter().map(|c| c.0).collect() };
        assert_eq!(ids(0.5), vec![0, 1]);
        assert_eq!(ids(0.0), vec![0]);
        assert_eq!(ids(2.0), vec![0, 1, 2]);
    }

    #[test]
    fn the_map_keeps_the_most_recently_seen_points() {
        let mut map = LandmarkMap::default();
        let mut rng = ChaCha8Rng::seed_from_u64(4);
        let d0 = random_descriptor(&mut rng);
        // Not described: not in the map.
        map.observe(9, Vector3::zeros(), None, 0);
        assert!(map.is_empty());
        for id in 0..10u64 {
            map.observe(id, Vector3::new(id as f64, 0.0, 1.0), Some(d0), id);
        }
        // Landmark 2 seen again at keyframe 20 (no new descriptor): position and last-seen
        // move, the descriptor stays; then a new descriptor replaces it.
        map.observe(2, Vector3::new(2.0, 1.0, 1.0), None, 20);
        assert_eq!(map.get(2).unwrap().last_seen, 20);
        assert_eq!(map.get(2).unwrap().descriptor, d0);
        let d1 = random_descriptor(&mut rng);
        map.observe(2, Vector3::new(2.0, 1.0, 1.0), Some(d1), 21);
        assert_eq!(map.get(2).unwrap().descriptor, d1);
        map.set_position(3, Vector3::new(3.0, 3.0, 3.0));
        assert_eq!(map.get(3).unwrap().position, Vector3::new(3.0, 3.0, 3.0));
        map.set_position(99, Vector3::zeros());
        assert_eq!(map.len(), 10);
        // Bound 4: the four last seen stay (2 at 21, then 9, 8, 7).
        map.prune(4);
        let kept: Vec<u64> = map.points.keys().copied().collect();
        assert_eq!(kept, vec![2, 7, 8, 9]);
        map.prune(10);
        assert_eq!(map.len(), 4);
        // Ties in last-seen: the older id goes first.
        let mut tie = LandmarkMap::default();
        for id in 0..3 {
            tie.observe(id, Vector3::zeros(), Some(d0), 5);
        }
        tie.prune(2);
        assert_eq!(tie.points.keys().copied().collect::<Vec<_>>(), vec![1, 2]);
    }

    #[test]
    fn bad_parameters_name_their_field() {
        let p = RelocParams::default();
        assert!(p.validate().is_ok());
        for (bad, field) in [
            (
                RelocParams {
                    max_map_points: 0,
                    ..p.clone()
                },
                "relocalisation.max_map_points",
            ),
            (
                RelocParams {
                    min_inliers: 3,
                    ..p.clone()
                },
                "relocalisation.min_inliers",
            ),
            (
                RelocParams {
                    view_margin: f64::NAN,
                    ..p.clone()
                },
                "relocalisation.view_margin",
            ),
            (
                RelocParams {
                    min_sigma_position_m: 0.0,
                    ..p.clone()
                },
                "relocalisation.min_sigma_position_m",
            ),
            (
                RelocParams {
                    max_hamming_bits: 300,
                    ..p.clone()
                },
                "relocalisation.max_hamming_bits",
            ),
        ] {
            match bad.validate() {
                Err(SlamError::InvalidParams { field: f, .. }) => assert_eq!(f, field),
                other => panic!("{field}: {other:?}"),
            }
        }
    }
}
