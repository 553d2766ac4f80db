//! The monocular visual-inertial odometry backend (`Vio`): keyframe states, preintegrated IMU
//! factors, robust reprojection factors of triangulated landmarks, and a fixed-lag smoother, in
//! the manner of Kimera-VIO (the paper's SLAM). It consumes [`FrameObservations`] (from the
//! frontend, or exact ones from [`super::synthetic`]) and the relative IMU, and returns one
//! [`FrameEstimate`] per frame: the real-time estimate the paper evaluates.
//!
//! # Per keyframe
//!
//! * **State** `x_k` (`target_from_cam`), `v_k` (m/s in `Target`), `b_k` (accel, gyro bias),
//!   keyed by the keyframe index `k`, which is also the smoother timestamp (lag
//!   [`VioParams::lag_keyframes`] = 25, Kimera's horizon).
//! * **IMU**: a combined IMU factor (pose, velocity, bias evolution) from the samples between
//!   the previous keyframe and this one, preintegrated at the previous bias estimate. The new
//!   state's initial value is that preintegration's prediction.
//! * **Vision** (only when the frame has at least [`VioParams::min_observations`]
//!   observations): an observation of a track that is already a landmark adds a projection
//!   factor (σ [`VioParams::pixel_sigma_px`] = 3 px, Kimera's smart-factor σ, Huber with
//!   k = [`VioParams::huber_k`] on the whitened residual), unless its reprojection at the
//!   predicted pose is off by more than [`VioParams::outlier_rejection_sigmas`] σ (3σ, Kimera's
//!   outlier rejection): such an observation is dropped, the landmark kept. A track that is not
//!   yet a landmark is triangulated from its oldest and newest keyframe observations in the
//!   window (see `landmarks`); on success the landmark enters with factors for all of them.
//!   A landmark's smoother timestamp is its latest observing keyframe.
//! * **Smoother** update (gtsam `BatchFixedLagSmoother` semantics, Levenberg–Marquardt
//!   ([`vio_lm_params`]) on the window, the states older than the lag marginalised into a
//!   dense linear prior, together with the landmarks they saw:
//!   [`LandmarkLinks::MarginalizeWithExpired`], see `smoother`).
//!
//! The estimate of a keyframe is the smoother's value of `x_k` right after its update; a
//! non-keyframe's is the IMU prediction from the latest keyframe (its `tracking_ok` still says
//! whether the frontend tracked it). A frame with fewer than `min_observations` observations
//! (blank, or featureless) is IMU-only (`tracking_ok = false`); it still becomes a keyframe when
//! [`VioParams::max_keyframe_interval_s`] has passed, so IMU factors keep chaining states
//! through a blank stretch and the smoother stays consistent.
//!
//! # Choices the task left open
//!
//! * **Outliers** are rejected before they enter the graph (the reprojection gate above, and
//!   the triangulation checks), not removed afterwards: the smoother has no factor removal, and
//!   the Huber loss bounds the influence of what passes the gate.
//! * **Landmarks leave with the oldest keyframe that saw them**, marginalised with it (their
//!   information stays in the linear prior), as Kimera's smart factors do, rather than with
//!   the last one (gtsam's rule for variables): that keeps every landmark Schur-eliminable and
//!   the prior on the window's states, the difference between ~40 ms and seconds per frame
//!   (see `smoother`). A track still seen becomes a new landmark once two new observations
//!   have 1° of parallax (3 frames on the synthetic run, where all tracks start at frame 0 and
//!   so leave together at frame 27; the frontend's tracks are at most 25 frames old anyway).
//!   Costs accuracy on the noisy synthetic run: 6.7 cm max on 40 frames against 4.6 cm with
//!   gtsam's rule. A landmark's position and descriptor stay in the map for relocalisation
//!   (below).
//! * **Landmark distance**: Kimera's default 10 m would reject every landmark at the
//!   scenarios' 15 m range (the paper says it re-tuned Kimera without listing values);
//!   [`VioParams::max_landmark_distance_m`] defaults to 100 m, twice the farthest scenario.
//! * **Parallax**: 1° between the two triangulating rays (the geometry module's default).
//! * **Initial state**: the caller's (the scenarios: truth at t₀, as the paper does), with the
//!   prior sigmas of [`InitialSigmas`].
//! * **Bias random walk**: floored at [`MIN_BIAS_WALK_DENSITY`] (the paper's table has no
//!   accelerometer random walk, which would make the combined factor singular).
//! * **Map and relocalisation** ([`relocalise`], [`VioParams::relocalisation`], on
//!   [`Vio::push_frame`] only: descriptors need the image). Every landmark is also kept in a
//!   map (latest position, rBRIEF descriptor at its pixel in the latest keyframe that saw it),
//!   which outlives the smoother's window; at most `max_map_points`, the least recently seen
//!   dropped first. The VIO is *lost* after `lost_after_frames` (1) IMU-only frames, or on a
//!   tracked frame whose observations are all new detections. On each later keyframe with
//!   vision (at most `max_attempts` = 5) the observations that are not landmarks are described,
//!   matched against the map points in the IMU-predicted view (grown by half the image per
//!   side; cross-check, ratio 0.8, ≤ 64 bits) and P3P RANSAC runs on the matches (3 px,
//!   ≥ 15 inliers). On success the keyframe's pose starts at the PnP pose with a prior of the
//!   fit's covariance (σ 3 px, floors 1 mrad / 1 cm), and each inlier track becomes a landmark
//!   at its map point with a 2 cm prior (`bind_matches`), so the following frames keep
//!   observing the old map; [`FrameStats`] reports `relocalised` and the inlier count (the
//!   `reloc_inliers` column of `vistir vio`'s CSV). A failed attempt is just "not
//!   relocalised": the new tracks are triangulated from the IMU-propagated pose as before.
//!   The pose prior and the bound landmarks' priors use the same matches, so that keyframe's
//!   map evidence counts twice (a deliberate bias towards the map, which after a long blank is
//!   far better than the IMU). Measured (`tests/vio_reloc.rs`, 320×240 warped texture, 40 s
//!   blank with an accelerometer-bias change): IMU-only drift 0.69 m at the last blank frame
//!   and 1.12 m at the first frame back; relocalised on it with 47 of 49 matches, error
//!   3.6 cm, ≤ 4.8 cm over the 5 frames after (without relocalisation ≥ 0.65 m).
//!
//! # Measured (`tests/vio_synthetic.rs`, 15m-range truth, VIS intrinsics, 400 box landmarks)
//!
//! | run | position max / mean | rotation max / mean |
//! |---|---|---|
//! | noise-free, first 40 frames | 1.1e-5 m / 2.4e-6 m | 1.3e-5° |
//! | noise-free, first orbit (556 frames, release) | 9.2e-3 m / 3.3e-3 m | 0.043° / 0.016° |
//! | 0.5 px + the paper's IMU, 40 frames | 6.69 cm / 2.29 cm | 0.32° / 0.14° |
//! | 0.5 px + the paper's IMU, first orbit | 1.21 m / 0.632 m | 5.49° / 3.09° |
//!
//! Every frame tracked, 141 landmarks per frame on the orbit. The bounds are that file's named
//! constants (the 1 cm for the noise-free orbit; the noisy ones just above the run).
//! With gtsam's landmark rule the noisy orbit was 0.997 m / 0.224 m / 2.78° (this scene's
//! tracks never end, so its landmarks lived the whole orbit) at 0.4–2 s per frame.

mod landmarks;
pub mod relocalise;

use std::collections::VecDeque;

use nalgebra::{Isometry3, Vector2};

use super::SlamError;
use super::frontend::{Frontend, FrontendParams, gyro_rotation};
use super::graph::values::{ImuBias as GraphBias, LandmarkKey};
use super::graph::{
    BiasKey, Cal3S2, CombinedImuFactor, Factor, LmParams, NoiseModel, PoseKey, PriorFactor,
    ProjectionFactor, RawKey, RobustLoss, Values, VelocityKey,
};
use super::preintegration::{ImuBias, Preintegrated, PreintegrationParams};
use super::smoother::{FixedLagSmoother, LandmarkLinks, SmootherParams};
use super::types::{FrameEstimate, FrameObservations, TrackId};
use crate::camera::Intrinsics;
use crate::features::orb::{OrbParams, orb_describe};
use crate::frames::{Cam, Pose, Target, Vector3};
use crate::imgproc::GrayU8;
use crate::imu::{ImuSample, NavState};
use landmarks::{KeyframeObservation, Tracks, TriangulationGate, reprojection_error};
pub use relocalise::RelocParams;
use relocalise::{LandmarkMap, Query, relocalise};

/// Two times closer than this are the same instant, s (IMU samples and frames share clocks).
pub const TIME_EPS_S: f64 = 1e-9;

/// Floor on each bias random-walk density of the combined IMU factor: the paper's table has no
/// accelerometer random walk (its bias instability is folded into the white noise, see
/// `preintegration`), and a zero density makes the factor's 15×15 covariance singular. A
/// density of (1e-8 m/s²)²/s lets the accelerometer bias move 3e-8 m/s² per 10 s keyframe —
/// constant for all practical purposes. Same floor (in (rad/s)²/s) for the gyro.
pub const MIN_BIAS_WALK_DENSITY: f64 = 1e-16;

/// The VIO's Levenberg–Marquardt: gtsam's defaults with at most 2 accepted steps per keyframe
/// and λ capped at 1. Kimera-VIO (its `BackendParams::numOptimize_` = 2) updates its iSAM2
/// smoother twice per keyframe, one Gauss–Newton step each; two LM steps here are the same
/// budget. Each window starts from the previous one's solution plus the IMU prediction of the
/// new state, so the steps only refine it, and the λ trials past 1 — four orders of magnitude
/// below the pose blocks of the Hessian at 15 m with σ = 3 px — only confirm that no step
/// decreases the cost any more. Measured against 5 steps with everything else equal: the
/// synthetic orbit (556 frames, 0.5 px, the paper's IMU) 0.627 / 1.148 m mean / max position
/// error against 0.663 / 1.234 m; the noise-free orbit unchanged (9.22 mm max); the rendered
/// first orbit TIR 1.006 / 2.030 m against 1.262 / 2.082 m and VIS 2.00 / 4.41 m against
/// 1.94 / 4.09 m (VIS is IMU-only through the eclipse, where rounding-level differences at its
/// start decide the error after it).
pub fn vio_lm_params() -> LmParams {
    LmParams {
        max_iterations: 2,
        lambda_upper_bound: 1.0,
        ..LmParams::default()
    }
}

/// Settings of the backend; `Default` is Kimera's (SPECS §6) where it has one.
#[derive(Clone, Debug, PartialEq)]
pub struct VioParams {
    /// Smoother horizon in keyframes (timestamps are keyframe indices). Default 25.
    pub lag_keyframes: f64,
    /// Pixel noise σ of a projection factor, px. Default 3 (Kimera's smart-factor σ).
    pub pixel_sigma_px: f64,
    /// Huber threshold on the whitened reprojection residual. Default 1.345 (gtsam's).
    pub huber_k: f64,
    /// An observation reprojecting further than this many σ from its landmark (at the
    /// predicted pose), or a triangulation that does so in any view, is an outlier. Default 3.
    pub outlier_rejection_sigmas: f64,
    /// Landmarks farther than this from an observing camera are rejected, m. Default 100.
    pub max_landmark_distance_m: f64,
    /// Smallest angle between the two rays a landmark is triangulated from, degrees.
    /// Default 1.
    pub min_parallax_deg: f64,
    /// Fewer observations than this make a frame IMU-only (`tracking_ok = false`). Default
    /// 10 (Kimera's minimum RANSAC inliers).
    pub min_observations: usize,
    /// A frame at least this long after the last keyframe becomes one even when the frontend
    /// did not ask (IMU-only stretches), s. Default 10 (Kimera's keyframe interval).
    pub max_keyframe_interval_s: f64,
    /// Longest an IMU sample may be held (to the next sample or the frame), s: a longer
    /// stretch without samples is an [`SlamError::ImuGap`]. Default 1 (ten periods at 10 Hz).
    pub max_imu_gap_s: f64,
    /// Levenberg–Marquardt of each smoother update. Default [`vio_lm_params`]: gtsam's, with
    /// at most 2 accepted steps and λ capped at 1.
    pub lm: LmParams,
    /// What happens to the landmarks an expiring keyframe saw. Default
    /// [`LandmarkLinks::MarginalizeWithExpired`] (Kimera's smart-factor behaviour, see the
    /// module doc: the per-frame cost); [`LandmarkLinks::Marginalize`] is gtsam's rule.
    pub landmark_links: LandmarkLinks,
    /// The image frontend of [`Vio::push_frame`]. Default Kimera's (SPECS §6).
    pub frontend: FrontendParams,
    /// IMU noise model and gravity. Default the paper's table at 10 Hz, zero gravity. Bias
    /// random-walk densities below [`MIN_BIAS_WALK_DENSITY`] are raised to it.
    pub preintegration: PreintegrationParams,
    /// The landmark map and relocalisation against it ([`Vio::push_frame`] only: it needs the
    /// image for descriptors). Defaults in [`RelocParams`].
    pub relocalisation: RelocParams,
}

impl Default for VioParams {
    fn default() -> Self {
        Self {
            lag_keyframes: 25.0,
            pixel_sigma_px: 3.0,
            huber_k: 1.345,
            outlier_rejection_sigmas: 3.0,
            max_landmark_distance_m: 100.0,
            min_parallax_deg: 1.0,
            min_observations: 10,
            max_keyframe_interval_s: 10.0,
            max_imu_gap_s: 1.0,
            lm: vio_lm_params(),
            landmark_links: LandmarkLinks::MarginalizeWithExpired,
            frontend: FrontendParams::default(),
            preintegration: PreintegrationParams::default(),
            relocalisation: RelocParams::default(),
        }
    }
}

impl VioParams {
    fn validate(&self) -> Result<(), SlamError> {
        let positive = [
            ("lag_keyframes", self.lag_keyframes),
            ("pixel_sigma_px", self.pixel_sigma_px),
            ("huber_k", self.huber_k),
            ("outlier_rejection_sigmas", self.outlier_rejection_sigmas),
            ("max_landmark_distance_m", self.max_landmark_distance_m),
            ("max_keyframe_interval_s", self.max_keyframe_interval_s),
            ("max_imu_gap_s", self.max_imu_gap_s),
        ];
        for (field, v) in positive {
            if !(v.is_finite() && v > 0.0) {
                return Err(SlamError::InvalidParams {
                    field,
                    reason: format!("must be finite and > 0, got {v}"),
                });
            }
        }
        if !(self.min_parallax_deg.is_finite() && (0.0..90.0).contains(&self.min_parallax_deg)) {
            return Err(SlamError::InvalidParams {
                field: "min_parallax_deg",
                reason: format!("must be in [0, 90), got {}", self.min_parallax_deg),
            });
        }
        self.frontend.validate()?;
        self.relocalisation.validate()?;
        self.preintegration.validate()
    }
}

/// Standard deviations of the prior on the first state.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct InitialSigmas {
    /// Per rotation axis, rad. Default 1e-3.
    pub rotation_rad: f64,
    /// Per position axis, m. Default 1e-3.
    pub position_m: f64,
    /// Per velocity axis, m/s. Default 1e-5 (the scale of a monocular VIO rests on it and
    /// on the tiny relative accelerations; ≈ 1e-3 of the 15 m orbit's 0.02 m/s).
    pub velocity_m_s: f64,
    /// Per accelerometer-bias axis, m/s². Default 1e-5 (the paper's bias instability).
    pub accel_bias_m_s2: f64,
    /// Per gyro-bias axis, rad/s. Default 1e-5.
    pub gyro_bias_rad_s: f64,
}

impl Default for InitialSigmas {
    fn default() -> Self {
        Self {
            rotation_rad: 1e-3,
            position_m: 1e-3,
            velocity_m_s: 1e-5,
            accel_bias_m_s2: 1e-5,
            gyro_bias_rad_s: 1e-5,
        }
    }
}

/// The anchor of the estimate: the state at `t` (the scenarios give the truth at t₀).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct VioInitial {
    pub t: f64,
    pub state: NavState,
    pub bias: ImuBias,
    pub sigmas: InitialSigmas,
}

/// The latest keyframe's state.
#[derive(Clone, Copy, Debug)]
struct Keyframe {
    index: u64,
    t: f64,
    state: NavState,
    bias: ImuBias,
    /// Whether a frame has been attached to it (keyframe 0 exists before any frame).
    has_frame: bool,
}

/// What one frame did to the backend (for diagnostics and tests).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct FrameStats {
    pub keyframe: bool,
    /// Projection factors added on this keyframe.
    pub factors: usize,
    /// Landmarks created on this keyframe.
    pub new_landmarks: usize,
    /// Observations rejected by the reprojection gate.
    pub rejected: usize,
    /// A relocalisation against the map was tried on this keyframe.
    pub reloc_attempted: bool,
    /// It succeeded: the keyframe got the PnP pose as initial value and a pose prior.
    pub relocalised: bool,
    /// Descriptor matches and PnP inliers of the attempt (0 when none).
    pub reloc_matches: usize,
    pub reloc_inliers: usize,
}

/// The monocular VIO backend.
pub struct Vio {
    params: VioParams,
    intrinsics: Intrinsics,
    calib: Cal3S2,
    smoother: FixedLagSmoother,
    /// IMU samples not yet fully integrated, oldest first.
    imu: VecDeque<ImuSample>,
    /// Time up to which `pim` has integrated, s.
    imu_cursor: f64,
    /// Preintegration since the latest keyframe.
    pim: Preintegrated,
    last: Keyframe,
    last_frame_t: Option<f64>,
    tracks: Tracks,
    next_landmark: u64,
    last_stats: FrameStats,
    /// Built by the first [`Vio::push_frame`] (for that image's size).
    frontend: Option<Frontend>,
    /// Every described landmark of the run (`relocalise`).
    map: LandmarkMap,
    /// Consecutive IMU-only frames.
    untracked_frames: usize,
    /// Lost: relocalisation is tried on keyframes with vision, `Some(attempts made)`.
    lost: Option<usize>,
}

fn pose_key(k: u64) -> PoseKey {
    PoseKey::new(k)
}
fn velocity_key(k: u64) -> VelocityKey {
    VelocityKey::new(k)
}
fn bias_key(k: u64) -> BiasKey {
    BiasKey::new(k)
}
fn to_graph_bias(b: &ImuBias) -> GraphBias {
    GraphBias::new(b.accel.raw(), b.gyro.raw())
}
fn from_graph_bias(b: &GraphBias) -> ImuBias {
    ImuBias {
        accel: Vector3::from_raw(b.accel),
        gyro: Vector3::from_raw(b.gyro),
    }
}

fn graph_err(frame: usize) -> impl Fn(super::graph::GraphError) -> SlamError {
    move |source| SlamError::Backend {
        frame,
        reason: source.to_string(),
    }
}

impl Vio {
    /// A backend anchored at `initial` (prior factors on pose, velocity and bias at keyframe 0).
    pub fn new(
        params: VioParams,
        intrinsics: Intrinsics,
        initial: VioInitial,
    ) -> Result<Self, SlamError> {
        params.validate()?;
        let s = initial.sigmas;
        for (field, v) in [
            ("sigmas.rotation_rad", s.rotation_rad),
            ("sigmas.position_m", s.position_m),
            ("sigmas.velocity_m_s", s.velocity_m_s),
            ("sigmas.accel_bias_m_s2", s.accel_bias_m_s2),
            ("sigmas.gyro_bias_rad_s", s.gyro_bias_rad_s),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err(SlamError::InvalidParams {
                    field,
                    reason: format!("must be finite and > 0, got {v}"),
                });
            }
        }
        if !initial.t.is_finite() {
            return Err(SlamError::NonFinite {
                what: "Vio::new",
                field: "initial.t",
            });
        }
        let calib = Cal3S2 {
            fx: intrinsics.fx,
            fy: intrinsics.fy,
            s: 0.0,
            u0: intrinsics.cx,
            v0: intrinsics.cy,
        };
        let mut params = params;
        for m in [
            &mut params.preintegration.bias_accel_covariance,
            &mut params.preintegration.bias_gyro_covariance,
        ] {
            for i in 0..3 {
                m[(i, i)] = m[(i, i)].max(MIN_BIAS_WALK_DENSITY);
            }
        }
        let pim = Preintegrated::new(params.preintegration.clone(), initial.bias)?;
        let smoother = FixedLagSmoother::new(SmootherParams {
            lag: params.lag_keyframes,
            lm: params.lm.clone(),
            landmark_links: params.landmark_links,
        })
        .map_err(graph_err(0))?;
        let mut vio = Self {
            params,
            intrinsics,
            calib,
            smoother,
            imu: VecDeque::new(),
            imu_cursor: initial.t,
            pim,
            last: Keyframe {
                index: 0,
                t: initial.t,
                state: initial.state,
                bias: initial.bias,
                has_frame: false,
            },
            last_frame_t: None,
            tracks: Tracks::new(),
            next_landmark: 0,
            last_stats: FrameStats::default(),
            frontend: None,
            map: LandmarkMap::default(),
            untracked_frames: 0,
            lost: None,
        };
        vio.add_first_keyframe(&initial).map_err(graph_err(0))?;
        Ok(vio)
    }

    fn add_first_keyframe(&mut self, initial: &VioInitial) -> Result<(), super::graph::GraphError> {
        let s = initial.sigmas;
        let (r, p) = (s.rotation_rad, s.position_m);
        let (a, g) = (s.accel_bias_m_s2, s.gyro_bias_rad_s);
        let factors: Vec<Box<dyn Factor>> = vec![
            Box::new(PriorFactor::new(
                pose_key(0),
                initial.state.target_from_cam.isometry(),
                NoiseModel::diagonal(&[r, r, r, p, p, p])?,
            )?),
            Box::new(PriorFactor::new(
                velocity_key(0),
                initial.state.velocity.raw(),
                NoiseModel::isotropic(3, s.velocity_m_s)?,
            )?),
            Box::new(PriorFactor::new(
                bias_key(0),
                to_graph_bias(&initial.bias),
                NoiseModel::diagonal(&[a, a, a, g, g, g])?,
            )?),
        ];
        let mut values = Values::new();
        values.insert(pose_key(0), initial.state.target_from_cam.isometry());
        values.insert(velocity_key(0), initial.state.velocity.raw());
        values.insert(bias_key(0), to_graph_bias(&initial.bias));
        let stamps = [
            (pose_key(0).raw(), 0.0),
            (velocity_key(0).raw(), 0.0),
            (bias_key(0).raw(), 0.0),
        ];
        self.smoother.update(factors, values, &stamps)?;
        Ok(())
    }

    pub fn params(&self) -> &VioParams {
        &self.params
    }

    /// What the last [`Vio::push_observations`] did.
    pub fn last_stats(&self) -> FrameStats {
        self.last_stats
    }

    /// The latest keyframe's time, state and bias (as estimated at its update).
    pub fn latest_keyframe(&self) -> (f64, NavState, ImuBias) {
        (self.last.t, self.last.state, self.last.bias)
    }

    /// Landmarks currently in the smoother.
    pub fn n_landmarks(&self) -> usize {
        self.tracks
            .values()
            .filter(|t| t.landmark.is_some())
            .count()
    }

    /// Queues IMU samples (strictly increasing times, after every sample queued before).
    pub fn push_imu(&mut self, samples: &[ImuSample]) -> Result<(), SlamError> {
        let mut prev = self.imu.back().map(|s| s.t);
        for (i, s) in samples.iter().enumerate() {
            let finite = s.t.is_finite()
                && s.accel.0.raw().iter().all(|x| x.is_finite())
                && s.gyro.0.raw().iter().all(|x| x.is_finite());
            if !finite {
                return Err(SlamError::BadImuSample {
                    index: i,
                    t: s.t,
                    reason: "has a non-finite time or component".into(),
                });
            }
            if prev.is_some_and(|p| s.t <= p) {
                return Err(SlamError::BadImuSample {
                    index: i,
                    t: s.t,
                    reason: format!(
                        "is not after the previous sample at {} s",
                        prev.unwrap_or(0.0)
                    ),
                });
            }
            prev = Some(s.t);
        }
        // A sample that is entirely in the integrated past is useless; one that straddles the
        // cursor still covers [cursor, next).
        self.imu.extend(samples.iter().copied());
        Ok(())
    }

    /// One image (and the IMU samples since the previous call): the frontend
    /// ([`VioParams::frontend`]: KLT seeded by the gyro rotation since the previous frame,
    /// 2-point RANSAC, GFTT top-up inside `mask` on keyframes), then
    /// [`Vio::push_observations`]. The frame index in errors counts the images pushed.
    pub fn push_frame(
        &mut self,
        t: f64,
        image: &GrayU8,
        mask: Option<&GrayU8>,
        imu: &[ImuSample],
    ) -> Result<FrameEstimate, SlamError> {
        self.push_imu(imu)?;
        if self.frontend.is_none() {
            self.frontend = Some(Frontend::new(
                self.params.frontend.clone(),
                self.intrinsics,
                image.size(),
            )?);
        }
        // The queue starts with the sample held at the previous frame (the integration cursor).
        let rotation = match self.last_frame_t {
            Some(prev) => {
                let samples: Vec<ImuSample> = self.imu.iter().copied().collect();
                Some(gyro_rotation(
                    &samples,
                    prev,
                    t,
                    &self.last.bias.gyro.raw(),
                )?)
            }
            None => None,
        };
        let frontend = self.frontend.as_mut().expect("built above");
        let obs = frontend.process(t, image, mask, rotation)?;
        self.push_observations_with(&obs, Some(image))
    }

    /// Points in the landmark map (see `relocalise`; only [`Vio::push_frame`] fills it).
    pub fn map_len(&self) -> usize {
        self.map.len()
    }

    /// Whether the VIO is lost (waiting to relocalise against the map).
    pub fn is_lost(&self) -> bool {
        self.lost.is_some()
    }

    /// The frontend's statistics of the last [`Vio::push_frame`] (`None` before the first).
    pub fn frontend_stats(&self) -> Option<&super::frontend::FrameStats> {
        self.frontend.as_ref().map(Frontend::last_stats)
    }

    /// Integrates the queued samples from the cursor up to `t` (each sample held until the
    /// next one, zero-order hold like gtsam); `Err` when no sample covers part of the span.
    fn integrate_to(&mut self, t: f64, frame: usize) -> Result<(), SlamError> {
        while self.imu_cursor < t - TIME_EPS_S {
            // Drop samples superseded before the cursor.
            while self.imu.len() >= 2 && self.imu[1].t <= self.imu_cursor + TIME_EPS_S {
                self.imu.pop_front();
            }
            let Some(s) = self.imu.front().copied() else {
                return Err(SlamError::ImuGap {
                    frame,
                    from: self.imu_cursor,
                    to: t,
                });
            };
            if s.t > self.imu_cursor + TIME_EPS_S {
                return Err(SlamError::ImuGap {
                    frame,
                    from: self.imu_cursor,
                    to: s.t.min(t),
                });
            }
            let end = self.imu.get(1).map_or(t, |n| n.t.min(t));
            let held_until = self.imu.get(1).map_or(t, |n| n.t);
            if held_until - s.t > self.params.max_imu_gap_s + TIME_EPS_S {
                return Err(SlamError::ImuGap {
                    frame,
                    from: s.t,
                    to: held_until,
                });
            }
            self.pim.integrate(s.accel, s.gyro, end - self.imu_cursor)?;
            self.imu_cursor = end;
        }
        self.imu_cursor = self.imu_cursor.max(t);
        Ok(())
    }

    fn predict(&self) -> Result<NavState, SlamError> {
        if self.pim.delta_t() == 0.0 {
            return Ok(self.last.state);
        }
        self.pim.predict(&self.last.state, &self.last.bias)
    }

    /// One frame's observations (after the IMU up to its time was pushed): the frame's
    /// real-time estimate. Without the image there are no descriptors, so neither the map nor
    /// relocalisation (that is [`Vio::push_frame`]).
    pub fn push_observations(
        &mut self,
        obs: &FrameObservations,
    ) -> Result<FrameEstimate, SlamError> {
        self.push_observations_with(obs, None)
    }

    fn push_observations_with(
        &mut self,
        obs: &FrameObservations,
        image: Option<&GrayU8>,
    ) -> Result<FrameEstimate, SlamError> {
        let frame = obs.index;
        if !obs.t.is_finite() {
            return Err(SlamError::BadFrame {
                frame,
                reason: "time is not finite".into(),
            });
        }
        if let Some(prev) = self.last_frame_t
            && obs.t <= prev
        {
            return Err(SlamError::BadFrame {
                frame,
                reason: format!(
                    "time {} s is not after the previous frame's {prev} s",
                    obs.t
                ),
            });
        }
        if obs.t < self.last.t - TIME_EPS_S {
            return Err(SlamError::BadFrame {
                frame,
                reason: format!(
                    "time {} s is before the initial state's {} s",
                    obs.t, self.last.t
                ),
            });
        }
        if let Some(o) = obs
            .observations
            .iter()
            .find(|o| !o.px.iter().all(|x| x.is_finite()))
        {
            return Err(SlamError::BadFrame {
                frame,
                reason: format!("track {} has a non-finite pixel", o.track),
            });
        }
        let mut ids: Vec<_> = obs.observations.iter().map(|o| o.track).collect();
        ids.sort_unstable();
        if let Some(w) = ids.windows(2).find(|w| w[0] == w[1]) {
            return Err(SlamError::BadFrame {
                frame,
                reason: format!("track {} is observed twice", w[0]),
            });
        }
        self.integrate_to(obs.t, frame)?;
        self.last_frame_t = Some(obs.t);

        let tracking_ok = obs.observations.len() >= self.params.min_observations;
        let attach_to_first = !self.last.has_frame && obs.t - self.last.t <= TIME_EPS_S;
        let due = obs.t - self.last.t >= self.params.max_keyframe_interval_s - TIME_EPS_S;
        let keyframe = attach_to_first || due || (obs.is_keyframe && tracking_ok);
        self.last_stats = FrameStats {
            keyframe,
            ..FrameStats::default()
        };
        let reloc = self.params.relocalisation.clone();
        if reloc.enabled {
            self.update_lost(obs, tracking_ok);
        }
        if !keyframe {
            let state = self.predict()?;
            let n_landmarks = obs
                .observations
                .iter()
                .filter(|o| {
                    self.tracks
                        .get(&o.track)
                        .is_some_and(|t| t.landmark.is_some())
                })
                .count();
            return Ok(FrameEstimate {
                t: obs.t,
                target_from_cam: state.target_from_cam,
                tracking_ok,
                n_inliers: obs.n_inliers,
                n_landmarks,
            });
        }

        let mut factors: Vec<Box<dyn Factor>> = Vec::new();
        let mut values = Values::new();
        let mut stamps: Vec<(RawKey, f64)> = Vec::new();
        // Tracks bound to map points by a relocalisation on this keyframe.
        let mut bound = 0;
        let j = if attach_to_first {
            self.last.index
        } else {
            let i = self.last.index;
            let j = i + 1;
            let pred = self.predict()?;
            factors.push(Box::new(
                CombinedImuFactor::new(
                    pose_key(i),
                    velocity_key(i),
                    pose_key(j),
                    velocity_key(j),
                    bias_key(i),
                    bias_key(j),
                    &self.pim,
                )
                .map_err(graph_err(frame))?,
            ));
            values.insert(pose_key(j), pred.target_from_cam.isometry());
            values.insert(velocity_key(j), pred.velocity.raw());
            values.insert(bias_key(j), to_graph_bias(&self.last.bias));
            let ts = j as f64;
            stamps.extend([
                (pose_key(j).raw(), ts),
                (velocity_key(j).raw(), ts),
                (bias_key(j).raw(), ts),
            ]);
            self.last.state = pred;
            if let (Some(attempts), Some(image), true) = (self.lost, image, tracking_ok) {
                let (found, matches) =
                    self.try_relocalise(obs, image, &pred.target_from_cam.isometry())?;
                let mut stats = self.last_stats;
                stats.reloc_attempted = true;
                stats.reloc_matches = matches;
                match found {
                    Some(r) => {
                        let noise = NoiseModel::from_covariance(
                            &nalgebra::DMatrix::from_column_slice(6, 6, r.covariance.as_slice()),
                        )
                        .map_err(graph_err(frame))?;
                        factors.push(Box::new(
                            PriorFactor::new(pose_key(j), r.world_from_cam, noise)
                                .map_err(graph_err(frame))?,
                        ));
                        values.insert(pose_key(j), r.world_from_cam);
                        self.last.state.target_from_cam =
                            Pose::<Target, Cam>::from_isometry_unchecked(r.world_from_cam);
                        stats.relocalised = true;
                        stats.reloc_inliers = r.inliers.len();
                        self.lost = None;
                        if reloc.bind_matches {
                            let n = self.bind_to_map(
                                obs,
                                j,
                                &r.inliers,
                                &mut factors,
                                &mut values,
                                &mut stamps,
                            )?;
                            stats.new_landmarks += n;
                            stats.factors += n;
                            bound = n;
                        }
                    }
                    None => {
                        self.lost = (attempts + 1 < reloc.max_attempts).then_some(attempts + 1);
                    }
                }
                self.last_stats = stats;
            }
            j
        };

        let mut n_landmarks = bound;
        if tracking_ok {
            let world_from_cam_j = self.last.state.target_from_cam.isometry();
            n_landmarks += self.vision_factors(
                obs,
                j,
                &world_from_cam_j,
                &mut factors,
                &mut values,
                &mut stamps,
            )?;
        }

        self.smoother
            .update(factors, values, &stamps)
            .map_err(graph_err(frame))?;
        let est = self.smoother.estimate();
        let pose = est.get(pose_key(j)).map_err(graph_err(frame))?;
        let velocity = est.get(velocity_key(j)).map_err(graph_err(frame))?;
        let bias = est.get(bias_key(j)).map_err(graph_err(frame))?;
        let state = NavState {
            target_from_cam: Pose::<Target, Cam>::from_isometry_unchecked(pose),
            velocity: Vector3::from_raw(velocity),
        };
        self.last = Keyframe {
            index: j,
            t: obs.t,
            state,
            bias: from_graph_bias(&bias),
            has_frame: true,
        };
        self.pim.reset(self.last.bias)?;
        if let (true, Some(image)) = (reloc.enabled, image) {
            self.update_map(j, image, frame)?;
        }
        self.prune();
        Ok(FrameEstimate {
            t: obs.t,
            target_from_cam: state.target_from_cam,
            tracking_ok,
            n_inliers: obs.n_inliers,
            n_landmarks,
        })
    }

    /// Projection factors (and new landmarks) of keyframe `j` seen from `world_from_cam_j` (its
    /// predicted pose). Returns the number of landmarks observed in it.
    fn vision_factors(
        &mut self,
        obs: &FrameObservations,
        j: u64,
        world_from_cam_j: &Isometry3<f64>,
        factors: &mut Vec<Box<dyn Factor>>,
        values: &mut Values,
        stamps: &mut Vec<(RawKey, f64)>,
    ) -> Result<usize, SlamError> {
        let frame = obs.index;
        let gate_px = self.params.outlier_rejection_sigmas * self.params.pixel_sigma_px;
        let noise = NoiseModel::isotropic(2, self.params.pixel_sigma_px)
            .and_then(|n| {
                n.with_robust(RobustLoss::Huber {
                    k: self.params.huber_k,
                })
            })
            .map_err(graph_err(frame))?;
        let tri_gate = TriangulationGate {
            min_parallax_deg: self.params.min_parallax_deg,
            max_distance_m: self.params.max_landmark_distance_m,
            max_reprojection_px: gate_px,
        };
        let calib = self.calib;
        let intrinsics = self.intrinsics;
        let projection = |l: u64, px: Vector2<f64>, k: u64| -> Result<Box<dyn Factor>, SlamError> {
            Ok(Box::new(
                ProjectionFactor::new(
                    pose_key(k),
                    LandmarkKey::new(l),
                    px,
                    calib,
                    None,
                    noise.clone(),
                )
                .map_err(graph_err(frame))?,
            ))
        };
        let mut sorted: Vec<_> = obs.observations.iter().collect();
        sorted.sort_by_key(|o| o.track);
        let mut seen = 0;
        let mut stats = self.last_stats;
        let est = self.smoother.estimate().clone();
        let pose_of = |k: u64| -> Option<Isometry3<f64>> {
            if k == j {
                Some(*world_from_cam_j)
            } else {
                est.get(pose_key(k)).ok()
            }
        };
        for o in sorted {
            let track = self.tracks.entry(o.track).or_default();
            // Already observed in `j`: bound to the map by this keyframe's relocalisation.
            if track.observations.last().is_some_and(|ko| ko.keyframe == j) {
                continue;
            }
            let kobs = KeyframeObservation {
                keyframe: j,
                px: o.px,
            };
            if let Some(l) = track.landmark {
                let p = est.get(LandmarkKey::new(l)).map_err(graph_err(frame))?;
                match reprojection_error(&intrinsics, world_from_cam_j, &p, &o.px) {
                    Some(e) if e <= gate_px => {
                        track.observations.push(kobs);
                        factors.push(projection(l, o.px, j)?);
                        stamps.push((LandmarkKey::new(l).raw(), j as f64));
                        stats.factors += 1;
                        seen += 1;
                    }
                    _ => stats.rejected += 1,
                }
                continue;
            }
            track.observations.push(kobs);
            if track.observations.len() < 2 {
                continue;
            }
            let Some(p) =
                landmarks::triangulate_track(&intrinsics, &track.observations, pose_of, &tri_gate)
            else {
                continue;
            };
            let l = self.next_landmark;
            self.next_landmark += 1;
            track.landmark = Some(l);
            values.insert(LandmarkKey::new(l), p);
            stamps.push((LandmarkKey::new(l).raw(), j as f64));
            for ko in &track.observations {
                factors.push(projection(l, ko.px, ko.keyframe)?);
                stats.factors += 1;
            }
            stats.new_landmarks += 1;
            seen += 1;
        }
        self.last_stats = stats;
        Ok(seen)
    }

    /// Binds the relocalisation's inlier tracks (track, map landmark) to new landmarks at the
    /// map positions, each with a prior of σ [`RelocParams::map_point_sigma_m`] and the
    /// projection factor of its observation in keyframe `j`. The map point is handed over to
    /// the new landmark (removed under its old index). Returns the landmarks created.
    fn bind_to_map(
        &mut self,
        obs: &FrameObservations,
        j: u64,
        inliers: &[(TrackId, u64)],
        factors: &mut Vec<Box<dyn Factor>>,
        values: &mut Values,
        stamps: &mut Vec<(RawKey, f64)>,
    ) -> Result<usize, SlamError> {
        let frame = obs.index;
        let pixel = NoiseModel::isotropic(2, self.params.pixel_sigma_px)
            .and_then(|n| {
                n.with_robust(RobustLoss::Huber {
                    k: self.params.huber_k,
                })
            })
            .map_err(graph_err(frame))?;
        let prior = NoiseModel::isotropic(3, self.params.relocalisation.map_point_sigma_m)
            .map_err(graph_err(frame))?;
        let mut n = 0;
        for &(track_id, old) in inliers {
            let Some(o) = obs.observations.iter().find(|o| o.track == track_id) else {
                continue;
            };
            let Some(point) = self.map.remove(old) else {
                continue;
            };
            let l = self.next_landmark;
            self.next_landmark += 1;
            let key = LandmarkKey::new(l);
            values.insert(key, point.position);
            stamps.push((key.raw(), j as f64));
            factors.push(Box::new(
                PriorFactor::new(key, point.position, prior.clone()).map_err(graph_err(frame))?,
            ));
            factors.push(Box::new(
                ProjectionFactor::new(pose_key(j), key, o.px, self.calib, None, pixel.clone())
                    .map_err(graph_err(frame))?,
            ));
            self.map.insert(l, point);
            let track = self.tracks.entry(track_id).or_default();
            track.observations.push(KeyframeObservation {
                keyframe: j,
                px: o.px,
            });
            track.landmark = Some(l);
            n += 1;
        }
        Ok(n)
    }

    /// Lost-state bookkeeping of one frame (see `relocalise`): lost after
    /// `lost_after_frames` IMU-only frames, or on a tracked frame of new detections only.
    fn update_lost(&mut self, obs: &FrameObservations, tracking_ok: bool) {
        if self.map.is_empty() {
            return;
        }
        if tracking_ok {
            self.untracked_frames = 0;
            if self.lost.is_none() && obs.observations.iter().all(|o| o.age <= 1) {
                self.lost = Some(0);
            }
        } else {
            self.untracked_frames += 1;
            if self.lost.is_none()
                && self.untracked_frames >= self.params.relocalisation.lost_after_frames
            {
                self.lost = Some(0);
            }
        }
    }

    /// Describes the frame's observations that are not landmarks in the window and
    /// relocalises them against the map from `predicted` (`world_from_cam`).
    fn try_relocalise(
        &self,
        obs: &FrameObservations,
        image: &GrayU8,
        predicted: &Isometry3<f64>,
    ) -> Result<(Option<relocalise::Relocalisation>, usize), SlamError> {
        let fresh: Vec<_> = obs
            .observations
            .iter()
            .filter(|o| {
                self.tracks
                    .get(&o.track)
                    .is_none_or(|t| t.landmark.is_none())
            })
            .collect();
        let points: Vec<[f32; 2]> = fresh
            .iter()
            .map(|o| [o.px.x as f32, o.px.y as f32])
            .collect();
        let descriptors = orb_describe(image, &points, &OrbParams::default()).map_err(|e| {
            SlamError::BadFrame {
                frame: obs.index,
                reason: format!("describing for relocalisation: {e}"),
            }
        })?;
        let queries: Vec<Query> = fresh
            .iter()
            .zip(descriptors)
            .filter_map(|(o, d)| {
                d.map(|descriptor| Query {
                    track: o.track,
                    px: o.px,
                    descriptor,
                })
            })
            .collect();
        relocalise(
            &self.map,
            &queries,
            predicted,
            &self.intrinsics,
            &self.params.relocalisation,
            obs.index,
        )
    }

    /// After keyframe `j`'s update: every landmark in the smoother gets its new position in the
    /// map; those observed in `j` are described at their pixel there; then the map is bounded.
    fn update_map(&mut self, j: u64, image: &GrayU8, frame: usize) -> Result<(), SlamError> {
        let est = self.smoother.estimate();
        let mut seen: Vec<(u64, nalgebra::Vector3<f64>, [f32; 2])> = Vec::new();
        for t in self.tracks.values() {
            let Some(l) = t.landmark else { continue };
            let Ok(p) = est.get(LandmarkKey::new(l)) else {
                continue;
            };
            self.map.set_position(l, p);
            if let Some(o) = t.observations.last().filter(|o| o.keyframe == j) {
                seen.push((l, p, [o.px.x as f32, o.px.y as f32]));
            }
        }
        let points: Vec<[f32; 2]> = seen.iter().map(|s| s.2).collect();
        let descriptors = orb_describe(image, &points, &OrbParams::default()).map_err(|e| {
            SlamError::BadFrame {
                frame,
                reason: format!("describing landmarks: {e}"),
            }
        })?;
        for ((l, p, _), d) in seen.into_iter().zip(descriptors) {
            self.map.observe(l, p, d, j);
        }
        self.map.prune(self.params.relocalisation.max_map_points);
        Ok(())
    }

    /// Forgets observations of keyframes that left the window and landmarks the smoother
    /// marginalised; drops tracks with nothing left.
    fn prune(&mut self) {
        let est = self.smoother.estimate();
        self.tracks.retain(|_, t| {
            t.observations
                .retain(|o| est.contains(pose_key(o.keyframe).raw()));
            if let Some(l) = t.landmark
                && !est.contains(LandmarkKey::new(l).raw())
            {
                t.landmark = None;
                t.observations.clear();
            }
            t.landmark.is_some() || !t.observations.is_empty()
        });
    }
}

#[cfg(test)]
mod tests;
