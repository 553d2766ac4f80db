//! Kimera-VIO's monocular frontend on images: Shi–Tomasi corners tracked frame to frame by
//! pyramidal KLT with a gyro-predicted initial flow, verified by 2-point RANSAC with the IMU
//! rotation, topped up with new corners on keyframes. Its output is the backend's input,
//! [`FrameObservations`].
//!
//! Per frame ([`Frontend::process`]):
//! 1. **Track.** The previous frame's tracks are followed into this frame with
//!    [`klt::track`]; with a gyro rotation (and `gyro_prediction`) each starts at
//!    [`klt::predict_from_rotation`]'s guess, where the infinite homography K·R·K⁻¹ puts it
//!    (Kimera's `RotationalOpticalFlowPredictor`).
//! 2. **Prune.** Tracks KLT lost, whose KLT error exceeds `max_track_error`, that ended outside
//!    the image or on a zero mask pixel (the pixel nearest the point), or that would become
//!    older than `max_feature_age` frames are dropped.
//! 3. **Verify.** With a rotation, the survivors' pixels in both frames become unit bearings
//!    K⁻¹(u, v, 1) (pinhole, no distortion) and [`find_translation`] (OpenGV's 2-point
//!    translation-only RANSAC, residual 1 − cos summed over both views) keeps its inliers. When
//!    RANSAC finds no model with `min_inliers` inliers (or there are fewer tracks than that),
//!    the tracks are kept unverified and `n_inliers` is 0, as Kimera keeps its frame's tracks
//!    when its mono RANSAC fails; [`FrameStats::verification`] says which case happened.
//!    Without a rotation no verification runs (Kimera would fall back to 5-point RANSAC; vistir
//!    always has the gyro). When the median derotated parallax is below `low_parallax_rad`
//!    (a pure rotation, or a frame pair 10 s apart with the target far away) the translation is
//!    unobservable and RANSAC would keep a random subset; each track is then checked against
//!    the gyro rotation alone ([`Verification::RotationOnly`]).
//! 4. **Keyframe.** A frame is a keyframe if it is the first, if at least `max_interval_s` have
//!    passed since the last keyframe, if the median pixel displacement of the tracks common with
//!    the last keyframe exceeds `max_disparity_px`, or if fewer than `min_tracks` tracks survive.
//!    vistir's scenarios run images at 0.1 Hz, so with Kimera's 10 s every frame is a keyframe.
//! 5. **Detect** (keyframes only). GFTT runs inside the caller's mask with every pixel closer
//!    than `min_distance` to a surviving track masked out (Kimera's detection mask), asking for
//!    the budget (`detector.max_corners`) minus the tracks alive; new tracks get fresh ids and
//!    age 1. Ids are never reused. With a mask, [`gftt`] scores only the mask's bounding box
//!    (plus the few pixels its scores need), the same corners as the whole frame at the cost
//!    of the target's box.
//!
//! A blank or featureless frame (the VIS camera in eclipse) loses every track and detects
//! nothing: it gives zero observations, not an error, and the next textured frame (a keyframe
//! by the `min_tracks` or time rule) detects afresh.
//!
//! Rotations: the caller passes `cam_i_from_cam_j`, the rotation taking current-frame (j)
//! vectors into the previous frame's (i) camera axes — preintegration's ΔR_ij, which
//! [`gyro_rotation`] computes from raw gyro samples. KLT's prediction and the 2-point solver use
//! its inverse, cam_j_from_cam_i.
//!
//! Defaults are Kimera-VIO's (SPECS §6); `min_tracks`, `max_track_error` and
//! `low_parallax_rad` are vistir's additions.
//!
//! Measured (`tests/frontend.rs`, 320×240 views, f = 400 px, of a seeded texture plane warped by
//! the exact homography of the camera motion; no reference tool — the truth is the warp):
//! track error median / p95 0.021 / 0.116 px for a small pan, 0.218 / 0.444 px for a 3° roll
//! (KLT fits translations only), 0.150 / 0.324 px for pan + roll + baseline; ≥ 99 % of the
//! corners that stay in view are tracked. A 13° pan (≈ 90 px) with 4° roll: 65 of 67 correct
//! locks with the gyro prediction, 0 without. 8 injected outliers (10 px off the epipolar
//! line): all removed, 43 of 43 clean tracks kept. Over 8 drifting frames, tracks stay within
//! median 0.167 px, p99 0.78 px, max 1.05 px of their true path. Unrefined new corners keep
//! exactly ≥ 20 px from all tracks; sub-pixel refinement (as in OpenCV/Kimera) can bring
//! them closer (4.0 px measured). The gyro helper agrees with the truth rotation over 10 s frame
//! gaps to 1.2e-6 rad. On rendered 15m-range frames (VIS 512², TIR 320×256, threshold mask):
//! 40 / 33 corners, 38–44 / 33–38 2-point inliers per frame, derotated parallax ≈ 6e-3 rad,
//! median KLT error 2–2.7 grey levels.

use std::collections::BTreeMap;

use nalgebra::{Matrix3, Rotation3, Vector3 as Na3};

use super::SlamError;
use super::types::{FrameObservations, Observation, TrackId};
use crate::camera::Intrinsics;
use crate::features::gftt::{GfttParams, gftt};
use crate::features::klt::{self, KltParams};
use crate::features::pyramid::{Pyramid, PyramidParams};
use crate::frames::{Cam, Rot3};
use crate::geometry::GeometryError;
use crate::geometry::ransac::RansacParams;
use crate::geometry::two_point::{find_translation, kimera_ransac_params};
use crate::imgproc::GrayU8;
use crate::imu::ImuSample;

/// Two frame times closer than this to the keyframe interval count as a full interval: frame
/// times are `k / rate` in floating point, so 10 s steps can come out a few ulp short.
const KEYFRAME_TIME_SLACK_S: f64 = 1e-9;

/// When a frame becomes a keyframe.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct KeyframePolicy {
    /// A keyframe at least this often (s, > 0). Default 10 (SPECS §6).
    pub max_interval_s: f64,
    /// A keyframe when the median displacement of the tracks common with the last keyframe
    /// exceeds this (px, > 0). Default 200 (SPECS §6).
    pub max_disparity_px: f64,
    /// A keyframe when fewer tracks than this survive pruning and verification, so that a lost
    /// scene is re-detected at once. Default 10 (vistir's addition, the RANSAC minimum).
    pub min_tracks: usize,
}

impl Default for KeyframePolicy {
    fn default() -> Self {
        Self {
            max_interval_s: 10.0,
            max_disparity_px: 200.0,
            min_tracks: 10,
        }
    }
}

/// The mono RANSAC's knobs (serde twin of the geometry module's [`RansacParams`]).
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MonoRansacParams {
    /// Largest inlier residual, on (1 − cos θ₁) + (1 − cos θ₂) (> 0). Default 1e-6 (≈ 1 mrad,
    /// SPECS §6).
    pub threshold: f64,
    /// Most samples (≥ 1). Default 100.
    pub max_iterations: usize,
    /// Fewest inliers for a model (≥ 2). Default 10.
    pub min_inliers: usize,
    /// Confidence of the adaptive stopping rule, in (0, 1). Default 0.999.
    pub confidence: f64,
    /// Seed of the sampler; frame k uses a seed mixed from this and k. Default 0.
    pub seed: u64,
}

impl Default for MonoRansacParams {
    fn default() -> Self {
        let k = kimera_ransac_params();
        Self {
            threshold: k.threshold,
            max_iterations: k.max_iterations,
            min_inliers: k.min_inliers,
            confidence: k.confidence,
            seed: k.seed,
        }
    }
}

/// Parameters of [`Frontend`]. `Default` is Kimera-VIO's monocular frontend (SPECS §6).
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct FrontendParams {
    /// Shi–Tomasi detection; `max_corners` is the feature budget (tracks alive after a
    /// keyframe's top-up), `min_distance` also keeps new corners away from live tracks.
    /// Default [`GfttParams::default`]: 300, quality 0.001, 20 px, sub-pixel refinement.
    pub detector: GfttParams,
    /// KLT. Default [`KltParams::default`]: window 24, levels 0–4, 30 iterations, ε 0.1.
    pub tracker: KltParams,
    /// Start KLT at the gyro-predicted position when a rotation is given. Default true.
    pub gyro_prediction: bool,
    /// Tracks are dropped once they would be observed in more frames than this (≥ 1).
    /// Default 25 (Kimera `maxFeatureAge`).
    pub max_feature_age: u32,
    /// Drop a track whose KLT error (mean absolute difference of the two final patches, grey
    /// levels) exceeds this; `None` keeps all. KLT's eigenvalue test looks at the previous
    /// frame's patch only, so without this a track can "converge" on a blank frame. Default
    /// 30 (vistir's addition; tracks that are right measure 1–5, see `tests/frontend.rs`).
    pub max_track_error: Option<f32>,
    /// Below this median derotated parallax (rad, the angle between a track's previous
    /// bearing and its current one rotated back by the gyro) the translation is not
    /// observable and the 2-point RANSAC would pick a random direction: the tracks are then
    /// checked against the rotation alone (see [`Verification::RotationOnly`]). Default 2e-3
    /// (vistir's addition: the misalignment the 1e-6 threshold admits, 2·√1e-6).
    pub low_parallax_rad: f64,
    pub keyframe: KeyframePolicy,
    pub ransac: MonoRansacParams,
}

impl Default for FrontendParams {
    fn default() -> Self {
        Self {
            detector: GfttParams::default(),
            tracker: KltParams::default(),
            gyro_prediction: true,
            max_feature_age: 25,
            max_track_error: Some(30.0),
            low_parallax_rad: 2e-3,
            keyframe: KeyframePolicy::default(),
            ransac: MonoRansacParams::default(),
        }
    }
}

impl FrontendParams {
    /// Checks every field; the error names the first bad one.
    pub fn validate(&self) -> Result<(), SlamError> {
        let bad = |field, reason: String| Err(SlamError::InvalidParams { field, reason });
        let d = &self.detector;
        if d.max_corners == 0 {
            return bad(
                "detector.max_corners",
                "the feature budget must be ≥ 1".into(),
            );
        }
        if !(d.quality_level > 0.0 && d.quality_level.is_finite()) {
            return bad(
                "detector.quality_level",
                format!("{} is not > 0", d.quality_level),
            );
        }
        if !(d.min_distance >= 0.0 && d.min_distance.is_finite()) {
            return bad(
                "detector.min_distance",
                format!("{} is not ≥ 0", d.min_distance),
            );
        }
        if d.block_size.is_multiple_of(2) {
            return bad(
                "detector.block_size",
                format!("{} is not odd", d.block_size),
            );
        }
        let t = &self.tracker;
        if t.window < 3 {
            return bad("tracker.window", format!("{} px is below 3", t.window));
        }
        if t.max_iterations == 0 || t.max_iterations > 100 {
            return bad(
                "tracker.max_iterations",
                format!("{} is outside 1–100", t.max_iterations),
            );
        }
        if !(0.0..=10.0).contains(&t.epsilon) {
            return bad(
                "tracker.epsilon",
                format!("{} is outside [0, 10]", t.epsilon),
            );
        }
        if self.max_feature_age == 0 {
            return bad("max_feature_age", "must be ≥ 1".into());
        }
        if let Some(e) = self.max_track_error
            && (e.is_nan() || e < 0.0)
        {
            return bad("max_track_error", format!("{e} is not ≥ 0"));
        }
        if !(self.low_parallax_rad >= 0.0 && self.low_parallax_rad.is_finite()) {
            return bad(
                "low_parallax_rad",
                format!("{} is not ≥ 0", self.low_parallax_rad),
            );
        }
        let k = &self.keyframe;
        if !(k.max_interval_s > 0.0 && k.max_interval_s.is_finite()) {
            return bad(
                "keyframe.max_interval_s",
                format!("{} is not > 0", k.max_interval_s),
            );
        }
        if k.max_disparity_px.is_nan() || k.max_disparity_px <= 0.0 {
            return bad(
                "keyframe.max_disparity_px",
                format!("{} is not > 0", k.max_disparity_px),
            );
        }
        let r = &self.ransac;
        if !(r.threshold > 0.0 && r.threshold.is_finite()) {
            return bad("ransac.threshold", format!("{} is not > 0", r.threshold));
        }
        if r.max_iterations == 0 {
            return bad("ransac.max_iterations", "must be ≥ 1".into());
        }
        if r.min_inliers < 2 {
            return bad(
                "ransac.min_inliers",
                format!("{} is below the 2-point sample", r.min_inliers),
            );
        }
        if !(r.confidence > 0.0 && r.confidence < 1.0) {
            return bad(
                "ransac.confidence",
                format!("{} is outside (0, 1)", r.confidence),
            );
        }
        Ok(())
    }
}

/// What the geometric verification of a frame did.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum Verification {
    /// No rotation was given, or there was no previous frame: nothing ran.
    #[default]
    NotRun,
    /// Fewer tracks than `ransac.min_inliers`: kept unverified.
    TooFewTracks,
    /// RANSAC found no model with `min_inliers` inliers: tracks kept unverified.
    NoModel,
    /// RANSAC kept `inliers` tracks and dropped the rest.
    Verified { inliers: usize },
    /// Parallax below `low_parallax_rad`: a track is kept when its derotated bearings agree,
    /// (1 − cos θ)/2 ≤ `ransac.threshold` (the 2-point residual of a point at infinity with the
    /// error split evenly between the views, ≈ θ²/4); `inliers` kept, the rest dropped.
    RotationOnly { inliers: usize },
}

/// Counts of what happened to one frame's tracks (diagnostics beside [`FrameObservations`]).
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct FrameStats {
    /// Tracks carried in from the previous frame.
    pub tracks_in: usize,
    /// Lost by KLT (status not tracked, ended outside the image, or error over
    /// `max_track_error`).
    pub lost: usize,
    /// Median KLT error of the tracks kept (grey levels); `None` when none were tracked.
    pub median_track_error: Option<f32>,
    /// Median derotated parallax of the tracks verified (rad); `None` when none ran.
    pub parallax_rad: Option<f64>,
    /// Ended on a zero mask pixel.
    pub masked: usize,
    /// Dropped for age.
    pub too_old: usize,
    /// Dropped by RANSAC.
    pub outliers: usize,
    pub verification: Verification,
    /// Median displacement since the last keyframe of the tracks common with it (px); `None`
    /// when none are.
    pub disparity_px: Option<f64>,
    /// New detections (0 on non-keyframes).
    pub detected: usize,
}

#[derive(Clone, Copy, Debug)]
struct Live {
    id: TrackId,
    px: [f32; 2],
    age: u32,
}

struct Previous {
    t: f64,
    pyramid: Pyramid,
    tracks: Vec<Live>,
}

struct KeyframeRef {
    t: f64,
    px: BTreeMap<TrackId, [f32; 2]>,
}

/// The monocular frontend (see the module doc). Feed it frames in time order.
pub struct Frontend {
    params: FrontendParams,
    intrinsics: Intrinsics,
    k: Matrix3<f64>,
    k_inv: Matrix3<f64>,
    size: (usize, usize),
    pyramid: PyramidParams,
    previous: Option<Previous>,
    /// The pyramid before the previous one, whose storage the next frame's is rebuilt in.
    spare_pyramid: Option<Pyramid>,
    keyframe: Option<KeyframeRef>,
    next_id: TrackId,
    frames: usize,
    stats: FrameStats,
}

impl Frontend {
    /// A frontend for `image_size` (width, height) frames of a pinhole camera without
    /// distortion. Errors: bad parameters (the field is named), intrinsics that are not finite,
    /// have a non-positive focal length or another size than `image_size`, or an image too small
    /// for the detector's sub-pixel window.
    pub fn new(
        params: FrontendParams,
        intrinsics: Intrinsics,
        image_size: (usize, usize),
    ) -> Result<Self, SlamError> {
        params.validate()?;
        let bad = |field, reason: String| Err(SlamError::InvalidParams { field, reason });
        let Intrinsics { fx, fy, cx, cy, .. } = intrinsics;
        if ![fx, fy, cx, cy].iter().all(|v| v.is_finite()) || fx <= 0.0 || fy <= 0.0 {
            return bad(
                "intrinsics",
                format!("fx {fx}, fy {fy}, cx {cx}, cy {cy}: not finite or focal length ≤ 0"),
            );
        }
        let (w, h) = image_size;
        if (intrinsics.width as usize, intrinsics.height as usize) != (w, h) {
            return bad(
                "image_size",
                format!(
                    "{w}×{h}, but the intrinsics are for {}×{}",
                    intrinsics.width, intrinsics.height
                ),
            );
        }
        let need = params
            .detector
            .sub_pix
            .map_or(3, |sp| 2 * sp.half_window + 5)
            .max(params.tracker.window);
        if w < need || h < need {
            return bad(
                "image_size",
                format!("{w}×{h} is too small: at least {need} px on each side"),
            );
        }
        let k = intrinsics.matrix();
        let k_inv = k.try_inverse().ok_or(SlamError::InvalidParams {
            field: "intrinsics",
            reason: "K is singular".into(),
        })?;
        let pyramid = PyramidParams {
            window: params.tracker.window,
            max_level: params.tracker.max_level,
        };
        Ok(Self {
            params,
            intrinsics,
            k,
            k_inv,
            size: image_size,
            pyramid,
            previous: None,
            spare_pyramid: None,
            keyframe: None,
            next_id: 0,
            frames: 0,
            stats: FrameStats::default(),
        })
    }

    pub fn params(&self) -> &FrontendParams {
        &self.params
    }

    pub fn intrinsics(&self) -> &Intrinsics {
        &self.intrinsics
    }

    /// What happened to the last processed frame's tracks.
    pub fn last_stats(&self) -> &FrameStats {
        &self.stats
    }

    /// Processes the frame at time `t` (s; finite, after the previous frame's). `mask`
    /// (same size, non-zero = usable; e.g. the target's threshold mask) limits detection and
    /// drops tracks that leave it. `cam_i_from_cam_j` is the rotation since the previous frame
    /// (ΔR_ij, see [`gyro_rotation`]); it seeds KLT and enables the 2-point verification.
    ///
    /// Observations are sorted by track id (surviving tracks first, as they are older). On
    /// error the frontend's state is unchanged.
    pub fn process(
        &mut self,
        t: f64,
        image: &GrayU8,
        mask: Option<&GrayU8>,
        cam_i_from_cam_j: Option<Rot3<Cam, Cam>>,
    ) -> Result<FrameObservations, SlamError> {
        self.check_input(t, image, mask, cam_i_from_cam_j.as_ref())?;
        let pyramid = match self.spare_pyramid.take() {
            Some(mut p) => p.rebuild(image, &self.pyramid).map(|()| p),
            None => Pyramid::build(image, &self.pyramid),
        }
        .map_err(feature_error("pyramid"))?;
        // cam_j_from_cam_i: takes the previous frame's vectors into this frame's.
        let j_from_i = cam_i_from_cam_j.map(|r| r.inverse().matrix());
        let mut stats = FrameStats::default();

        let mut pairs: Vec<(Live, [f32; 2])> = Vec::new();
        if let Some(prev) = &self.previous {
            stats.tracks_in = prev.tracks.len();
            pairs = self.track(prev, &pyramid, j_from_i.as_ref(), mask, &mut stats)?;
        }
        if let Some(r) = &j_from_i {
            let kept = self.verify(&pairs, r, &mut stats)?;
            pairs = kept;
        }
        let mut tracks: Vec<Live> = pairs
            .iter()
            .map(|(l, px)| Live {
                id: l.id,
                px: *px,
                age: l.age + 1,
            })
            .collect();

        stats.disparity_px = self.disparity(&tracks);
        let is_keyframe = self.is_keyframe(t, tracks.len(), stats.disparity_px);
        if is_keyframe {
            let fresh = self.detect(image, mask, &tracks)?;
            stats.detected = fresh.len();
            tracks.extend(fresh.into_iter().enumerate().map(|(n, px)| Live {
                id: self.next_id + n as TrackId,
                px,
                age: 1,
            }));
            self.next_id += stats.detected as TrackId;
            self.keyframe = Some(KeyframeRef {
                t,
                px: tracks.iter().map(|l| (l.id, l.px)).collect(),
            });
        }

        let out = FrameObservations {
            t,
            index: self.frames,
            is_keyframe,
            observations: tracks
                .iter()
                .map(|l| Observation {
                    track: l.id,
                    px: nalgebra::Vector2::new(l.px[0] as f64, l.px[1] as f64),
                    age: l.age,
                })
                .collect(),
            n_inliers: match stats.verification {
                Verification::Verified { inliers } | Verification::RotationOnly { inliers } => {
                    inliers
                }
                _ => 0,
            },
        };
        let old = self.previous.replace(Previous { t, pyramid, tracks });
        self.spare_pyramid = old.map(|p| p.pyramid);
        self.frames += 1;
        self.stats = stats;
        Ok(out)
    }

    fn check_input(
        &self,
        t: f64,
        image: &GrayU8,
        mask: Option<&GrayU8>,
        rotation: Option<&Rot3<Cam, Cam>>,
    ) -> Result<(), SlamError> {
        let what = "Frontend::process";
        if !t.is_finite() {
            return Err(SlamError::NonFinite { what, field: "t" });
        }
        if let Some(prev) = &self.previous
            && t <= prev.t
        {
            return Err(SlamError::InvalidTimeStep {
                what: "Frontend::process: frame time since the previous frame",
                dt: t - prev.t,
            });
        }
        let (w, h) = self.size;
        for (field, img) in [("image", Some(image)), ("mask", mask)] {
            if let Some(img) = img
                && img.size() != (w, h)
            {
                return Err(SlamError::InvalidParams {
                    field,
                    reason: format!(
                        "{}×{}, but the frontend was configured for {w}×{h}",
                        img.width(),
                        img.height()
                    ),
                });
            }
        }
        if let Some(r) = rotation
            && !r.quaternion().coords.iter().all(|v| v.is_finite())
        {
            return Err(SlamError::NonFinite {
                what,
                field: "cam_i_from_cam_j",
            });
        }
        Ok(())
    }

    /// KLT from the previous frame, then pruning; returns (track before, position now).
    fn track(
        &self,
        prev: &Previous,
        pyramid: &Pyramid,
        j_from_i: Option<&Matrix3<f64>>,
        mask: Option<&GrayU8>,
        stats: &mut FrameStats,
    ) -> Result<Vec<(Live, [f32; 2])>, SlamError> {
        if prev.tracks.is_empty() {
            return Ok(Vec::new());
        }
        let points: Vec<[f32; 2]> = prev.tracks.iter().map(|l| l.px).collect();
        let initial = match j_from_i {
            Some(r) if self.params.gyro_prediction => Some(
                klt::predict_from_rotation(&self.k, r, &points, self.size)
                    .map_err(feature_error("gyro prediction"))?,
            ),
            _ => None,
        };
        let result = klt::track(
            &prev.pyramid,
            pyramid,
            &points,
            initial.as_deref(),
            &self.params.tracker,
        )
        .map_err(feature_error("klt"))?;
        let (w, h) = (self.size.0 as f32, self.size.1 as f32);
        let max_err = self.params.max_track_error.unwrap_or(f32::INFINITY);
        let mut out = Vec::with_capacity(points.len());
        let mut errors = Vec::with_capacity(points.len());
        for (live, tr) in prev.tracks.iter().zip(&result) {
            let [x, y] = tr.point;
            // NaN-safe: a NaN position or error fails the comparisons.
            let kept =
                tr.is_tracked() && (x >= 0.0 && x < w && y >= 0.0 && y < h) && tr.error <= max_err;
            if !kept {
                stats.lost += 1;
                continue;
            }
            if let Some(m) = mask {
                let (u, v) = (x.round() as usize, y.round() as usize);
                let (u, v) = (u.min(self.size.0 - 1), v.min(self.size.1 - 1));
                if m.get(u, v) == 0 {
                    stats.masked += 1;
                    continue;
                }
            }
            if live.age >= self.params.max_feature_age {
                stats.too_old += 1;
                continue;
            }
            out.push((*live, tr.point));
            errors.push(tr.error);
        }
        errors.sort_by(f32::total_cmp);
        stats.median_track_error = errors.get(errors.len() / 2).copied();
        Ok(out)
    }

    fn bearing(&self, px: [f32; 2]) -> Na3<f64> {
        self.k_inv * Na3::new(px[0] as f64, px[1] as f64, 1.0)
    }

    /// 2-point RANSAC with the known rotation; keeps the inliers (or all, when it cannot run).
    fn verify(
        &self,
        pairs: &[(Live, [f32; 2])],
        j_from_i: &Matrix3<f64>,
        stats: &mut FrameStats,
    ) -> Result<Vec<(Live, [f32; 2])>, SlamError> {
        let p = &self.params.ransac;
        if pairs.len() < p.min_inliers.max(2) {
            stats.verification = if pairs.is_empty() {
                Verification::NotRun
            } else {
                Verification::TooFewTracks
            };
            return Ok(pairs.to_vec());
        }
        let f1: Vec<Na3<f64>> = pairs.iter().map(|(l, _)| self.bearing(l.px)).collect();
        let f2: Vec<Na3<f64>> = pairs.iter().map(|(_, px)| self.bearing(*px)).collect();
        let rotation = Rotation3::from_matrix_unchecked(*j_from_i);
        // Derotated parallax: the angle between f₁ and R₁₂ f₂.
        let i_from_j = rotation.inverse();
        let cosines: Vec<f64> = f1
            .iter()
            .zip(&f2)
            .map(|(a, b)| (a.dot(&(i_from_j * b)) / (a.norm() * b.norm())).clamp(-1.0, 1.0))
            .collect();
        let mut angles: Vec<f64> = cosines.iter().map(|c| c.acos()).collect();
        angles.sort_by(f64::total_cmp);
        let parallax = angles[angles.len() / 2];
        stats.parallax_rad = Some(parallax);
        if parallax < self.params.low_parallax_rad {
            let kept: Vec<_> = pairs
                .iter()
                .zip(&cosines)
                .filter(|(_, c)| 0.5 * (1.0 - **c) <= p.threshold)
                .map(|(pair, _)| *pair)
                .collect();
            stats.verification = Verification::RotationOnly {
                inliers: kept.len(),
            };
            stats.outliers = pairs.len() - kept.len();
            return Ok(kept);
        }
        let params = RansacParams {
            threshold: p.threshold,
            confidence: p.confidence,
            max_iterations: p.max_iterations,
            min_iterations: 1,
            min_inliers: p.min_inliers,
            seed: splitmix(p.seed ^ splitmix(self.frames as u64)),
        };
        match find_translation(&f1, &f2, &rotation, &params) {
            Ok(res) => {
                stats.verification = Verification::Verified {
                    inliers: res.inliers.len(),
                };
                stats.outliers = pairs.len() - res.inliers.len();
                Ok(res.inliers.iter().map(|&i| pairs[i]).collect())
            }
            Err(GeometryError::NoModel { .. } | GeometryError::TooFewPoints { .. }) => {
                stats.verification = Verification::NoModel;
                Ok(pairs.to_vec())
            }
            Err(e) => Err(SlamError::InvalidParams {
                field: "ransac",
                reason: e.to_string(),
            }),
        }
    }

    fn disparity(&self, tracks: &[Live]) -> Option<f64> {
        let kf = self.keyframe.as_ref()?;
        let mut d: Vec<f64> = tracks
            .iter()
            .filter_map(|l| {
                kf.px
                    .get(&l.id)
                    .map(|p| ((l.px[0] - p[0]) as f64).hypot((l.px[1] - p[1]) as f64))
            })
            .collect();
        if d.is_empty() {
            return None;
        }
        d.sort_by(f64::total_cmp);
        let n = d.len();
        Some(if n % 2 == 1 {
            d[n / 2]
        } else {
            0.5 * (d[n / 2 - 1] + d[n / 2])
        })
    }

    fn is_keyframe(&self, t: f64, n_tracks: usize, disparity: Option<f64>) -> bool {
        let k = &self.params.keyframe;
        let Some(kf) = &self.keyframe else {
            return true;
        };
        t - kf.t + KEYFRAME_TIME_SLACK_S >= k.max_interval_s
            || disparity.is_some_and(|d| d > k.max_disparity_px)
            || n_tracks < k.min_tracks
    }

    /// New corners inside `mask`, at least `min_distance` from every live track, up to the
    /// budget; strongest first.
    fn detect(
        &self,
        image: &GrayU8,
        mask: Option<&GrayU8>,
        tracks: &[Live],
    ) -> Result<Vec<[f32; 2]>, SlamError> {
        let budget = self.params.detector.max_corners;
        let wanted = budget.saturating_sub(tracks.len());
        if wanted == 0 {
            return Ok(Vec::new());
        }
        let (w, h) = self.size;
        let mut allowed = match mask {
            Some(m) => m.map(|v| if v != 0 { 255 } else { 0 }),
            None => GrayU8::filled(w, h, 255),
        };
        let r = self.params.detector.min_distance;
        if r > 0.0 {
            let ri = r.ceil() as isize;
            for l in tracks {
                let (cx, cy) = (l.px[0] as f64, l.px[1] as f64);
                let (x0, y0) = (cx.round() as isize, cy.round() as isize);
                for y in (y0 - ri).max(0)..=(y0 + ri).min(h as isize - 1) {
                    for x in (x0 - ri).max(0)..=(x0 + ri).min(w as isize - 1) {
                        if (x as f64 - cx).powi(2) + (y as f64 - cy).powi(2) < r * r {
                            allowed.set(x as usize, y as usize, 0);
                        }
                    }
                }
            }
        }
        let params = GfttParams {
            max_corners: wanted,
            ..self.params.detector
        };
        let corners = gftt(image, Some(&allowed), &params).map_err(feature_error("gftt"))?;
        // Sub-pixel refinement can move a corner up to its half-window: one that lands on a
        // masked-out pixel (of the caller's mask) is dropped.
        Ok(corners
            .iter()
            .map(|c| [c.x, c.y])
            .filter(|p| {
                mask.is_none_or(|m| {
                    let u = (p[0].round().max(0.0) as usize).min(w - 1);
                    let v = (p[1].round().max(0.0) as usize).min(h - 1);
                    m.get(u, v) != 0
                })
            })
            .collect())
    }
}

fn feature_error(field: &'static str) -> impl Fn(crate::features::FeatureError) -> SlamError {
    move |e| SlamError::InvalidParams {
        field,
        reason: e.to_string(),
    }
}

/// SplitMix64's finaliser: decorrelates the per-frame RANSAC seeds.
fn splitmix(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9e37_79b9_7f4a_7c15);
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^ (z >> 31)
}

/// The camera's rotation between times `t0` and `t1` from gyro samples: ΔR = Π Exp((ω_k − b)·Δt_k),
/// sample k held over [t_k, t_{k+1}) (the last one past its time), the pieces clipped to
/// [t0, t1] — preintegration's ΔR_ij (zero-order hold, as gtsam) for arbitrary end times.
/// Returns cam_i_from_cam_j (R_i⁻¹·R_j: current-frame vectors into the earlier frame's axes),
/// what [`Frontend::process`] takes. `gyro_bias` is in `Cam` axes, rad/s.
///
/// Errors: no samples, a first sample after `t0`, samples not strictly increasing in time,
/// non-finite values, or `t1 < t0`.
pub fn gyro_rotation(
    samples: &[ImuSample],
    t0: f64,
    t1: f64,
    gyro_bias: &Na3<f64>,
) -> Result<Rot3<Cam, Cam>, SlamError> {
    let what = "gyro_rotation";
    let bad = |field, reason: String| Err(SlamError::InvalidParams { field, reason });
    if !(t0.is_finite() && t1.is_finite()) {
        return Err(SlamError::NonFinite {
            what,
            field: "t0 / t1",
        });
    }
    if t1 < t0 {
        return Err(SlamError::InvalidTimeStep {
            what: "gyro_rotation: t1 − t0",
            dt: t1 - t0,
        });
    }
    if !gyro_bias.iter().all(|v| v.is_finite()) {
        return Err(SlamError::NonFinite {
            what,
            field: "gyro_bias",
        });
    }
    let Some(first) = samples.first() else {
        return bad("samples", "no IMU samples".into());
    };
    if first.t.is_nan() || first.t > t0 {
        return bad(
            "samples",
            format!("the first sample (t = {} s) is after t0 = {t0} s", first.t),
        );
    }
    for (k, s) in samples.iter().enumerate() {
        if !(s.t.is_finite() && s.gyro.0.raw().iter().all(|v| v.is_finite())) {
            return Err(SlamError::NonFinite {
                what,
                field: "sample time or gyro",
            });
        }
        if k > 0 && s.t <= samples[k - 1].t {
            return bad(
                "samples",
                format!("sample {k} (t = {} s) is not after the one before", s.t),
            );
        }
    }
    let mut r = Rot3::<Cam, Cam>::identity();
    for (k, s) in samples.iter().enumerate() {
        let end = samples.get(k + 1).map_or(f64::INFINITY, |n| n.t);
        let (a, b) = (s.t.max(t0), end.min(t1));
        if b <= a {
            if s.t >= t1 {
                break;
            }
            continue;
        }
        let omega = s.gyro.0.raw() - gyro_bias;
        r = r * Rot3::exp(&(omega * (b - a)));
    }
    Ok(r)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::frames::Vector3;
    use crate::imu::{Accel, Gyro};

    fn sample(t: f64, w: [f64; 3]) -> ImuSample {
        ImuSample {
            t,
            accel: Accel(Vector3::zeros()),
            gyro: Gyro(Vector3::new(w[0], w[1], w[2])),
        }
    }

    /// Composition of a few exact exponentials: rounding only.
    const GYRO_EXACT_RAD: f64 = 1e-14;

    #[test]
    fn gyro_rotation_clips_the_pieces_to_the_interval() {
        let s = [
            sample(0.0, [0.1, 0.0, 0.0]),
            sample(1.0, [0.0, 0.2, 0.0]),
            sample(2.0, [0.0, 0.0, 0.3]),
        ];
        let zero = Na3::zeros();
        // [0.5, 2.5]: 0.5 s of x, 1 s of y, 0.5 s of z (the last sample held past its time).
        let got = gyro_rotation(&s, 0.5, 2.5, &zero).unwrap();
        let want = Rot3::<Cam, Cam>::exp(&Na3::new(0.05, 0.0, 0.0))
            * Rot3::<Cam, Cam>::exp(&Na3::new(0.0, 0.2, 0.0))
            * Rot3::<Cam, Cam>::exp(&Na3::new(0.0, 0.0, 0.15));
        let err = (got.inverse() * want).angle();
        assert!(err < GYRO_EXACT_RAD, "{err}");
        // A bias equal to the rate cancels it.
        let still = gyro_rotation(&s[..1], 0.0, 3.0, &Na3::new(0.1, 0.0, 0.0)).unwrap();
        assert!(still.angle() < GYRO_EXACT_RAD);
        // Empty interval: identity.
        assert!(gyro_rotation(&s, 1.5, 1.5, &zero).unwrap().angle() == 0.0);
    }

    #[test]
    fn gyro_rotation_rejects_bad_input() {
        let s = [sample(1.0, [0.0; 3]), sample(2.0, [0.0; 3])];
        let zero = Na3::zeros();
        assert!(matches!(
            gyro_rotation(&s, 0.5, 1.5, &zero),
            Err(SlamError::InvalidParams {
                field: "samples",
                ..
            })
        ));
        assert!(matches!(
            gyro_rotation(&s, 1.5, 1.2, &zero),
            Err(SlamError::InvalidTimeStep { .. })
        ));
        assert!(gyro_rotation(&[], 0.0, 1.0, &zero).is_err());
        let rev = [sample(2.0, [0.0; 3]), sample(1.0, [0.0; 3])];
        assert!(gyro_rotation(&rev, 2.0, 3.0, &zero).is_err());
        assert!(gyro_rotation(&s, f64::NAN, 1.5, &zero).is_err());
        assert!(gyro_rotation(&s, 1.0, 1.5, &Na3::new(f64::NAN, 0.0, 0.0)).is_err());
    }

    #[test]
    fn params_default_is_kimera_and_every_field_is_validated() {
        let p = FrontendParams::default();
        assert_eq!(p.detector.max_corners, 300);
        assert_eq!(p.detector.quality_level, 0.001);
        assert_eq!(p.detector.min_distance, 20.0);
        assert!(p.detector.sub_pix.is_some());
        assert_eq!(
            (
                p.tracker.window,
                p.tracker.max_level,
                p.tracker.max_iterations
            ),
            (24, 4, 30)
        );
        assert_eq!(p.tracker.epsilon, 0.1);
        assert!(p.gyro_prediction);
        assert_eq!(p.max_feature_age, 25);
        assert_eq!(p.keyframe.max_interval_s, 10.0);
        assert_eq!(p.keyframe.max_disparity_px, 200.0);
        assert_eq!(
            (
                p.ransac.threshold,
                p.ransac.max_iterations,
                p.ransac.min_inliers
            ),
            (1e-6, 100, 10)
        );
        p.validate().unwrap();

        type Edit = fn(&mut FrontendParams);
        let cases: [(&str, Edit); 16] = [
            ("max_track_error", |p| p.max_track_error = Some(-1.0)),
            ("low_parallax_rad", |p| p.low_parallax_rad = f64::NAN),
            ("detector.max_corners", |p| p.detector.max_corners = 0),
            ("detector.quality_level", |p| p.detector.quality_level = 0.0),
            ("detector.min_distance", |p| p.detector.min_distance = -1.0),
            ("detector.block_size", |p| p.detector.block_size = 4),
            ("tracker.window", |p| p.tracker.window = 2),
            ("tracker.max_iterations", |p| p.tracker.max_iterations = 0),
            ("tracker.epsilon", |p| p.tracker.epsilon = f64::NAN),
            ("max_feature_age", |p| p.max_feature_age = 0),
            ("keyframe.max_interval_s", |p| {
                p.keyframe.max_interval_s = 0.0
            }),
            ("keyframe.max_disparity_px", |p| {
                p.keyframe.max_disparity_px = f64::NAN
            }),
            ("ransac.threshold", |p| p.ransac.threshold = -1.0),
            ("ransac.max_iterations", |p| p.ransac.max_iterations = 0),
            ("ransac.min_inliers", |p| p.ransac.min_inliers = 1),
            ("ransac.confidence", |p| p.ransac.confidence = 1.0),
        ];
        for (name, edit) in cases {
            let mut p = FrontendParams::default();
            edit(&mut p);
            match p.validate() {
                Err(SlamError::InvalidParams { field, .. }) => assert_eq!(field, name),
                other => panic!("{name}: {other:?}"),
            }
        }
    }

    #[test]
    fn params_parse_from_toml_with_every_field_read() {
        let text = r#"
            gyro_prediction = false
            max_feature_age = 7
            max_track_error = 12.5
            low_parallax_rad = 0.01
            [detector]
            max_corners = 123
            quality_level = 0.01
            min_distance = 9.0
            block_size = 5
            sub_pix = { half_window = 4, max_iterations = 10, epsilon = 0.01 }
            spread = "none"
            [tracker]
            window = 15
            max_level = 2
            max_iterations = 11
            epsilon = 0.05
            min_eig_threshold = 0.001
            [keyframe]
            max_interval_s = 3.0
            max_disparity_px = 50.0
            min_tracks = 4
            [ransac]
            threshold = 2e-6
            max_iterations = 33
            min_inliers = 6
            confidence = 0.99
            seed = 5
        "#;
        let p: FrontendParams = toml::from_str(text).unwrap();
        let d = FrontendParams::default();
        assert_ne!(p.detector, d.detector);
        assert_ne!(p.tracker, d.tracker);
        assert_ne!(p.keyframe, d.keyframe);
        assert_ne!(p.ransac, d.ransac);
        assert_eq!(
            (
                p.gyro_prediction,
                p.max_feature_age,
                p.max_track_error,
                p.low_parallax_rad,
                p.detector.max_corners,
                p.tracker.window,
                p.keyframe.min_tracks,
                p.ransac.seed
            ),
            (false, 7, Some(12.5), 0.01, 123, 15, 4, 5)
        );
        p.validate().unwrap();
        assert!(toml::from_str::<FrontendParams>("unknown = 1").is_err());
    }

    #[test]
    fn new_and_process_reject_bad_input() {
        let intr = Intrinsics::from_fov(64, 48, 1.0, 0.8);
        let bad_size = Frontend::new(FrontendParams::default(), intr, (64, 40));
        assert!(matches!(
            bad_size,
            Err(SlamError::InvalidParams {
                field: "image_size",
                ..
            })
        ));
        let mut f = Frontend::new(FrontendParams::default(), intr, (64, 48)).unwrap();
        let img = GrayU8::filled(64, 48, 0);
        let field = |r: Result<FrameObservations, SlamError>| match r {
            Err(SlamError::InvalidParams { field, .. }) => field,
            Err(SlamError::NonFinite { field, .. }) => field,
            Err(SlamError::InvalidTimeStep { .. }) => "t",
            Err(_) => "other",
            Ok(_) => "ok",
        };
        assert_eq!(field(f.process(f64::NAN, &img, None, None)), "t");
        let small = GrayU8::filled(32, 48, 0);
        assert_eq!(field(f.process(0.0, &small, None, None)), "image");
        assert_eq!(field(f.process(0.0, &img, Some(&small), None)), "mask");
        assert_eq!(field(f.process(0.0, &img, None, None)), "ok");
        assert_eq!(field(f.process(0.0, &img, None, None)), "t");
        assert_eq!(field(f.process(-1.0, &img, None, None)), "t");
        // The failed calls changed nothing: the next frame is index 1.
        let next = f.process(10.0, &img, None, None).unwrap();
        assert_eq!(next.index, 1);
        assert!(next.observations.is_empty());
    }
}
