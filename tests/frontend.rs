//! The monocular frontend (`slam::frontend`) on images with known motion: a seeded
//! "Mondrian" texture (random grey rectangles, lightly blurred) seen by a 320×240 pinhole camera
//! (f = 400 px) as a plane, each frame made by warping it with the exact homography of the
//! camera's motion, so every track's true position is known. Plus a measured summary on
//! rendered 15m-range VIS and TIR frames (`--nocapture` prints it).

use std::time::Instant;

use nalgebra::{Matrix3, Rotation3, Vector3};
use vistir::frames::{Cam, Rot3};
use vistir::imgproc::GrayU8;
use vistir::slam::frontend::{Frontend, FrontendParams, Verification, gyro_rotation};
use vistir::slam::{FrameObservations, TrackId};

mod plane_scene;

use plane_scene::{H, W, intrinsics, mondrian};

/// A camera pose relative to the first camera: cam_from_cam0 = (R, t).
#[derive(Clone, Copy)]
struct CamPose {
    r: Rotation3<f64>,
    t: Vector3<f64>,
}

impl CamPose {
    fn identity() -> Self {
        Self {
            r: Rotation3::identity(),
            t: Vector3::zeros(),
        }
    }
    /// Pixels of camera 0 → pixels of this camera ([`plane_scene::pixels_from_cam0`]).
    fn pixels_from_cam0(&self) -> Matrix3<f64> {
        plane_scene::pixels_from_cam0(&self.r, &self.t)
    }
    /// cam_i_from_cam_j with i = `prev`, j = self (what the frontend takes).
    fn rotation_since(&self, prev: &CamPose) -> Rot3<Cam, Cam> {
        Rot3::from_matrix_unchecked(&(prev.r.matrix() * self.r.matrix().transpose()))
    }
}

/// The view of the texture plane from `pose`.
fn view(base: &GrayU8, pose: &CamPose) -> GrayU8 {
    plane_scene::view(base, &pose.r, &pose.t)
}

fn apply(h: &Matrix3<f64>, p: &nalgebra::Vector2<f64>) -> nalgebra::Vector2<f64> {
    let q = h * Vector3::new(p.x, p.y, 1.0);
    nalgebra::Vector2::new(q.x / q.z, q.y / q.z)
}

fn median(v: &mut [f64]) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

fn p95(v: &mut [f64]) -> f64 {
    v.sort_by(f64::total_cmp);
    v[(v.len() * 95 / 100).min(v.len() - 1)]
}

fn yaw_pitch_roll(yaw_deg: f64, pitch_deg: f64, roll_deg: f64) -> Rotation3<f64> {
    // Camera axes: x right, y down, z forward; yaw about y, pitch about x, roll about z.
    Rotation3::from_axis_angle(&Vector3::y_axis(), yaw_deg.to_radians())
        * Rotation3::from_axis_angle(&Vector3::x_axis(), pitch_deg.to_radians())
        * Rotation3::from_axis_angle(&Vector3::z_axis(), roll_deg.to_radians())
}

/// Runs the frontend over `poses` (frames 10 s apart), passing the exact rotations when `gyro`.
fn run(
    params: FrontendParams,
    base: &GrayU8,
    poses: &[CamPose],
    gyro: bool,
) -> (Vec<FrameObservations>, Vec<GrayU8>) {
    let mut f = Frontend::new(params, intrinsics(), (W, H)).unwrap();
    let mut out = Vec::new();
    let mut images = Vec::new();
    for (k, pose) in poses.iter().enumerate() {
        let img = view(base, pose);
        let rot = (k > 0 && gyro).then(|| pose.rotation_since(&poses[k - 1]));
        out.push(f.process(10.0 * k as f64, &img, None, rot).unwrap());
        images.push(img);
    }
    (out, images)
}

/// Errors (px) of the tracks of frame `b` that were alive in frame `a`, against the true warp.
fn track_errors(
    a: &FrameObservations,
    pa: &CamPose,
    b: &FrameObservations,
    pb: &CamPose,
) -> Vec<f64> {
    let b_from_a = pb.pixels_from_cam0() * pa.pixels_from_cam0().try_inverse().unwrap();
    b.observations
        .iter()
        .filter_map(|o| {
            let prev = a.observations.iter().find(|p| p.track == o.track)?;
            Some((apply(&b_from_a, &prev.px) - o.px).norm())
        })
        .collect()
}

/// KLT with Kimera's parameters on bilinear warps of a blurred texture, per case (median, p95
/// bounds in px). Measured: a pan (pure image shift, locally) 0.021 / 0.116 px; a 3° roll
/// 0.218 / 0.444 px — KLT fits a translation only, so a rotated patch biases it; the combined
/// case with a baseline in between. Bounds ≈ 1.3× the measurement, far below the 1 px of a
/// wrong lock.
const TRACK_TOL_PX: [(&str, f64, f64); 3] = [
    ("pan", 0.03, 0.15),
    ("roll", 0.28, 0.55),
    ("pan+roll+baseline", 0.2, 0.4),
];
/// Fewest of the first frame's corners that stay in view that must be tracked (measured: 93–100 %).
const MIN_SURVIVING_FRACTION: f64 = 0.9;

#[test]
fn tracks_of_a_known_shift_and_rotation_land_where_predicted() {
    let base = mondrian(1);
    let cases = [
        // An image shift (a small pan and tilt, about 7 and 4 px), no gyro given.
        ("pan", yaw_pitch_roll(1.0, -0.6, 0.0), false),
        // A 3° roll about the optical axis, gyro given.
        ("roll", yaw_pitch_roll(0.0, 0.0, 3.0), true),
        // Both, with a baseline so the 2-point RANSAC has a translation to find.
        ("pan+roll+baseline", yaw_pitch_roll(1.5, 0.5, 2.0), true),
    ];
    for (name, r, gyro) in cases {
        let t = if name.ends_with("baseline") {
            Vector3::new(0.2, 0.05, 0.0)
        } else {
            Vector3::zeros()
        };
        let poses = [CamPose::identity(), CamPose { r, t }];
        let (obs, _) = run(FrontendParams::default(), &base, &poses, gyro);
        let mut err = track_errors(&obs[0], &poses[0], &obs[1], &poses[1]);
        let n0 = obs[0].observations.len();
        // Corners whose true position stays in the view.
        let b_from_a = poses[1].pixels_from_cam0();
        let stay = obs[0]
            .observations
            .iter()
            .filter(|o| {
                let q = apply(&b_from_a, &o.px);
                q.x >= 0.0 && q.y >= 0.0 && q.x < W as f64 && q.y < H as f64
            })
            .count();
        let frac = err.len() as f64 / stay as f64;
        let (med, p) = (median(&mut err), p95(&mut err));
        println!(
            "{name}: {} corners, {stay} stay in view, {} tracked ({:.0} %), n_inliers {}, error \
             median {med:.4} px, p95 {p:.4} px, max {:.4} px",
            n0,
            err.len(),
            100.0 * frac,
            obs[1].n_inliers,
            err.last().unwrap()
        );
        assert!(n0 >= 100, "{name}: only {n0} corners detected");
        assert!(frac >= MIN_SURVIVING_FRACTION, "{name}: {frac}");
        let (_, tol_med, tol_p95) = TRACK_TOL_PX.iter().find(|c| c.0 == name).unwrap();
        assert!(med <= *tol_med, "{name}: median {med}");
        assert!(p <= *tol_p95, "{name}: p95 {p}");
    }
}

/// Track within this of the truth = correct lock (the tracker's error is ~0.03 px when right,
/// tens of px when wrong).
const CORRECT_PX: f64 = 1.0;

#[test]
fn gyro_prediction_survives_a_rotation_that_defeats_plain_klt() {
    let base = mondrian(2);
    // A fast pan: ≈ 90 px of image motion plus 4° of roll between frames.
    let poses = [
        CamPose::identity(),
        CamPose {
            r: yaw_pitch_roll(13.0, 2.0, 4.0),
            t: Vector3::zeros(),
        },
    ];
    let correct = |gyro_prediction: bool| {
        let params = FrontendParams {
            gyro_prediction,
            ..FrontendParams::default()
        };
        // The rotation is always passed; only the prediction is switched.
        let (obs, _) = run(params, &base, &poses, true);
        let b_from_a = poses[1].pixels_from_cam0();
        // Correct locks among the corners of frame 0 that stay in view.
        let in_view: Vec<_> = obs[0]
            .observations
            .iter()
            .filter(|o| {
                let q = apply(&b_from_a, &o.px);
                q.x >= 12.0 && q.y >= 12.0 && q.x < W as f64 - 12.0 && q.y < H as f64 - 12.0
            })
            .collect();
        let ok = in_view
            .iter()
            .filter(|o| {
                let q = apply(&b_from_a, &o.px);
                let lastpos = obs[1].observations.iter().find(|n| n.track == o.track);
                lastpos.is_some_and(|n| (n.px - q).norm() < CORRECT_PX)
            })
            .count();
        (ok, in_view.len())
    };
    let (with, n) = correct(true);
    let (without, _) = correct(false);
    println!(
        "fast pan: {n} corners stay in view; correct locks with gyro prediction {with}, without {without}"
    );
    assert!(n >= 50, "{n}");
    assert!(with as f64 >= 0.9 * n as f64, "with prediction: {with}/{n}");
    assert!(
        (without as f64) <= 0.3 * n as f64,
        "without prediction: {without}/{n}"
    );
}

/// Share of the uncorrupted tracks RANSAC must keep (measured: all).
const MIN_CLEAN_KEPT: f64 = 0.95;

#[test]
fn two_point_ransac_removes_injected_outlier_tracks() {
    let base = mondrian(3);
    // Mostly sideways motion: epipolar lines nearly horizontal, so a vertical offset is off
    // them (≈ 25 mrad for 10 px at f = 400 px; the threshold 1e-6 is ≈ 1 mrad).
    let p0 = CamPose::identity();
    let p1 = CamPose {
        r: yaw_pitch_roll(1.0, 0.3, 0.5),
        t: Vector3::new(0.25, 0.0, 0.02),
    };
    let mut f = Frontend::new(FrontendParams::default(), intrinsics(), (W, H)).unwrap();
    let first = f.process(0.0, &view(&base, &p0), None, None).unwrap();
    let h10 = p1.pixels_from_cam0();
    let mut img = view(&base, &p1);
    // Corrupt 8 corners far from each other and the border: paste the 41×41 block of frame 1
    // around their true position 10 px lower, so KLT follows them there.
    let mut injected: Vec<TrackId> = Vec::new();
    let mut centres: Vec<nalgebra::Vector2<f64>> = Vec::new();
    for o in &first.observations {
        let q = apply(&h10, &o.px);
        let inside = q.x > 30.0 && q.y > 30.0 && q.x < W as f64 - 30.0 && q.y < H as f64 - 40.0;
        if inside && centres.iter().all(|c| (c - q).norm() > 60.0) && injected.len() < 8 {
            injected.push(o.track);
            centres.push(q);
        }
    }
    let src = img.clone();
    for q in &centres {
        let (cx, cy) = (q.x.round() as i64, q.y.round() as i64);
        for dy in -20..=20i64 {
            for dx in -20..=20i64 {
                let v = src.get((cx + dx) as usize, (cy + dy) as usize);
                img.set((cx + dx) as usize, (cy + dy + 10) as usize, v);
            }
        }
    }
    let second = f
        .process(10.0, &img, None, Some(p1.rotation_since(&p0)))
        .unwrap();
    let stats = *f.last_stats();
    let survivors: Vec<_> = second.observations.iter().filter(|o| o.age == 2).collect();
    let kept_injected = survivors
        .iter()
        .filter(|o| injected.contains(&o.track))
        .count();
    // Clean tracks: away from every pasted block (its 20 px half-side + KLT's 12 px half-window).
    let clean: Vec<TrackId> = first
        .observations
        .iter()
        .filter(|o| {
            let q = apply(&h10, &o.px);
            centres
                .iter()
                .all(|c| (q.x - c.x).abs() > 36.0 || (q.y - c.y - 10.0).abs() > 36.0)
        })
        .map(|o| o.track)
        .collect();
    let clean_kept = survivors
        .iter()
        .filter(|o| clean.contains(&o.track))
        .count();
    // Clean tracks KLT kept: a permissive twin (threshold 1, everything an inlier) shows them.
    let mut loose = FrontendParams::default();
    loose.ransac.threshold = 1.0;
    let mut g = Frontend::new(loose, intrinsics(), (W, H)).unwrap();
    g.process(0.0, &view(&base, &p0), None, None).unwrap();
    let all = g
        .process(10.0, &img, None, Some(p1.rotation_since(&p0)))
        .unwrap();
    let clean_tracked: Vec<_> = all
        .observations
        .iter()
        .filter(|o| o.age == 2 && clean.contains(&o.track))
        .collect();
    println!(
        "injected {} outliers (of {} tracks); verification {:?}, {} outliers dropped, injected kept {kept_injected}; \
         clean tracks kept {clean_kept} of the {} KLT tracked",
        injected.len(),
        first.observations.len(),
        stats.verification,
        stats.outliers,
        clean_tracked.len()
    );
    let mut dropped_err: Vec<f64> = clean_tracked
        .iter()
        .filter(|o| !survivors.iter().any(|s| s.track == o.track))
        .map(|o| {
            let p = first
                .observations
                .iter()
                .find(|x| x.track == o.track)
                .unwrap();
            (apply(&h10, &p.px) - o.px).norm()
        })
        .collect();
    dropped_err.sort_by(f64::total_cmp);
    println!("true errors of the dropped clean tracks (px): {dropped_err:.3?}");
    assert!(injected.len() >= 6, "{}", injected.len());
    assert!(matches!(stats.verification, Verification::Verified { .. }));
    assert_eq!(kept_injected, 0, "an injected outlier survived");
    assert!(clean_tracked.len() >= 20, "{}", clean_tracked.len());
    assert!(
        clean_kept as f64 >= MIN_CLEAN_KEPT * clean_tracked.len() as f64,
        "RANSAC dropped clean tracks: {clean_kept}/{}",
        clean_tracked.len()
    );
    assert_eq!(second.n_inliers, survivors.len());
}

// Sub-pixel refinement moves a corner after the distance check (OpenCV and Kimera alike), by up
// to its half-window (10 px): the rule is asserted on unrefined corners, the refined closest
// pair is printed (measured 4.0 px).

/// A slow drift over 8 frames: every 2nd frame a keyframe (time rule at 20 s).
fn drift_poses() -> Vec<CamPose> {
    (0..8)
        .map(|k| CamPose {
            r: yaw_pitch_roll(2.0 * k as f64, 0.4 * k as f64, 0.7 * k as f64),
            t: Vector3::new(0.05 * k as f64, -0.02 * k as f64, 0.0),
        })
        .collect()
}

/// Runs the drift sequence with `params` (keyframe interval 20 s) and checks ids, ages,
/// keyframes and the budget; returns the closest distance of a new corner to any other track on
/// a keyframe, and every track's distance from its true path.
fn drift_sequence(mut params: FrontendParams, base: &GrayU8) -> (f64, Vec<f64>) {
    params.keyframe.max_interval_s = 20.0;
    let poses = drift_poses();
    let budget = params.detector.max_corners;
    let (obs, _) = run(params, base, &poses, true);
    let mut ended: Vec<TrackId> = Vec::new();
    let mut max_id_seen: Option<TrackId> = None;
    let mut worst_gap = f64::INFINITY;
    let mut drifts = Vec::new();
    for (k, o) in obs.iter().enumerate() {
        let ids: Vec<TrackId> = o.observations.iter().map(|x| x.track).collect();
        let mut sorted = ids.clone();
        sorted.sort_unstable();
        sorted.dedup();
        assert_eq!(sorted.len(), ids.len(), "frame {k}: duplicate ids");
        assert!(ids.len() <= budget, "frame {k}: {} > budget", ids.len());
        assert_eq!(o.is_keyframe, k % 2 == 0, "frame {k}");
        assert!(
            ended.iter().all(|e| !ids.contains(e)),
            "frame {k}: an id came back"
        );
        for x in &o.observations {
            if x.age == 1 {
                assert!(
                    max_id_seen.is_none_or(|m| x.track > m),
                    "frame {k}: id reused"
                );
                assert!(o.is_keyframe, "frame {k}: new track on a non-keyframe");
            }
        }
        if k > 0 {
            let prev = &obs[k - 1];
            for x in o.observations.iter().filter(|x| x.age > 1) {
                let p = prev.observations.iter().find(|p| p.track == x.track);
                let p = p.unwrap_or_else(|| {
                    panic!("frame {k}: track {} not in frame {}", x.track, k - 1)
                });
                assert_eq!(x.age, p.age + 1);
            }
            for p in &prev.observations {
                if !ids.contains(&p.track) {
                    ended.push(p.track);
                }
            }
            // Same id, same physical point: against the true warp from the track's first frame.
            for x in &o.observations {
                let first = (0..k).find_map(|j| {
                    obs[j]
                        .observations
                        .iter()
                        .find(|y| y.track == x.track)
                        .map(|y| (j, y.px))
                });
                if let Some((j, px)) = first {
                    let b_from_a = poses[k].pixels_from_cam0()
                        * poses[j].pixels_from_cam0().try_inverse().unwrap();
                    drifts.push((apply(&b_from_a, &px) - x.px).norm());
                }
            }
        }
        if o.is_keyframe {
            for (i, a) in o.observations.iter().enumerate() {
                for b in &o.observations[..i] {
                    if a.age == 1 || b.age == 1 {
                        worst_gap = worst_gap.min((a.px - b.px).norm());
                    }
                }
            }
        }
        max_id_seen = ids.iter().copied().max().max(max_id_seen);
        println!(
            "frame {k}: {} observations ({} new), keyframe {}, n_inliers {}",
            ids.len(),
            o.observations.iter().filter(|x| x.age == 1).count(),
            o.is_keyframe,
            o.n_inliers
        );
    }
    assert!(obs.iter().skip(1).all(|o| o.n_inliers >= 10));
    (worst_gap, drifts)
}

/// Tracks' distance from their true path over up to 7 frames of drift (measured: median
/// 0.167 px, p99 0.78 px, worst 1.05 px — in-plane rotation biases KLT, and a corner on a
/// T-junction slides along its edge); ≈ 1.3–1.5× the measurement.
const DRIFT_MEDIAN_PX: f64 = 0.25;
const DRIFT_P99_PX: f64 = 1.0;
const DRIFT_MAX_PX: f64 = 1.5;

#[test]
fn track_ids_are_stable_and_unique_and_the_budget_and_min_distance_hold() {
    let base = mondrian(4);
    let params = FrontendParams::default();
    let min_d = params.detector.min_distance;
    let (gap, mut drifts) = drift_sequence(params.clone(), &base);
    drifts.sort_by(f64::total_cmp);
    let n = drifts.len();
    let (med, p99, max) = (drifts[n / 2], drifts[n * 99 / 100], drifts[n - 1]);
    // Without sub-pixel refinement the distance rule holds exactly (GFTT's grid check and the
    // frontend's mask discs both use the unrefined corner).
    let mut unrefined = params;
    unrefined.detector.sub_pix = None;
    let (gap_unrefined, _) = drift_sequence(unrefined, &base);
    println!(
        "closest new corner to another track: {gap_unrefined:.2} px unrefined, {gap:.2} px \
         refined (min distance {min_d}); drift from the true path over {n} track-frames: \
         median {med:.3} px, p99 {p99:.3} px, max {max:.3} px"
    );
    assert!(gap_unrefined >= min_d, "{gap_unrefined}");
    assert!(med <= DRIFT_MEDIAN_PX, "{med}");
    assert!(p99 <= DRIFT_P99_PX, "{p99}");
    assert!(max <= DRIFT_MAX_PX, "{max}");
}

#[test]
fn a_blank_frame_gives_no_observations_and_the_next_textured_frame_redetects() {
    let base = mondrian(5);
    let intr = intrinsics();
    // Frames 1 s apart, so only the min_tracks rule can make the frame after the blank a
    // keyframe.
    let mut f = Frontend::new(FrontendParams::default(), intr, (W, H)).unwrap();
    let a = f
        .process(0.0, &view(&base, &CamPose::identity()), None, None)
        .unwrap();
    let blank = GrayU8::filled(W, H, 3);
    let b = f
        .process(1.0, &blank, None, Some(Rot3::identity()))
        .unwrap();
    let stats_b = *f.last_stats();
    let c = f
        .process(
            2.0,
            &view(&base, &CamPose::identity()),
            None,
            Some(Rot3::identity()),
        )
        .unwrap();
    println!(
        "textured {} → blank {} (lost {}) → textured {} new",
        a.observations.len(),
        b.observations.len(),
        stats_b.lost,
        c.observations.len()
    );
    assert!(a.observations.len() >= 100);
    assert!(b.observations.is_empty());
    assert_eq!(b.n_inliers, 0);
    assert_eq!(stats_b.lost, a.observations.len());
    assert!(c.is_keyframe);
    let max_a = a.observations.iter().map(|o| o.track).max().unwrap();
    assert!(c.observations.len() >= 100);
    assert!(c.observations.iter().all(|o| o.age == 1 && o.track > max_a));
}

#[test]
fn the_same_input_gives_the_same_output() {
    let base = mondrian(6);
    let poses = drift_poses();
    let (a, _) = run(FrontendParams::default(), &base, &poses[..4], true);
    let (b, _) = run(FrontendParams::default(), &base, &poses[..4], true);
    assert_eq!(a, b);
    assert!(a.iter().all(|o| !o.observations.is_empty()));
}

#[test]
fn a_mask_limits_detection_and_drops_tracks_that_leave_it() {
    let base = mondrian(7);
    let mut mask = GrayU8::filled(W, H, 0);
    for y in 40..200 {
        for x in 60..260 {
            mask.set(x, y, 255);
        }
    }
    let mut f = Frontend::new(FrontendParams::default(), intrinsics(), (W, H)).unwrap();
    let a = f
        .process(0.0, &view(&base, &CamPose::identity()), Some(&mask), None)
        .unwrap();
    assert!(!a.observations.is_empty());
    assert!(
        a.observations
            .iter()
            .all(|o| mask.get(o.px.x.round() as usize, o.px.y.round() as usize) != 0)
    );
    // Pan by ≈ 28 px: the tracks that move out of the window are dropped as masked.
    let p1 = CamPose {
        r: yaw_pitch_roll(4.0, 0.0, 0.0),
        t: Vector3::zeros(),
    };
    let b = f
        .process(
            10.0,
            &view(&base, &p1),
            Some(&mask),
            Some(p1.rotation_since(&CamPose::identity())),
        )
        .unwrap();
    let s = *f.last_stats();
    println!(
        "mask: {} corners, {} masked after the pan, {} kept",
        a.observations.len(),
        s.masked,
        b.observations.len()
    );
    assert!(s.masked > 0);
    assert!(
        b.observations
            .iter()
            .all(|o| mask.get(o.px.x.round() as usize, o.px.y.round() as usize) != 0)
    );
}

#[test]
fn gyro_rotation_matches_the_truth_between_frames() {
    let mut s = vistir::scenario::Scenario::builtin("15m-range").unwrap();
    s.duration_s = 60.0;
    let truth = vistir::scenario::generate_truth(&s, |_| {}).unwrap();
    let imu = truth.imu();
    let mut worst: f64 = 0.0;
    for w in truth.frames.windows(2) {
        let got = gyro_rotation(&imu, w[0].t, w[1].t, &Vector3::zeros()).unwrap();
        let want = w[0].target_from_cam.rotation().inverse() * w[1].target_from_cam.rotation();
        worst = worst.max((got.inverse() * want).angle());
    }
    println!("gyro_rotation vs truth over 10 s frame gaps: worst {worst:.3e} rad");
    // Zero-order hold of a slowly varying rate at 10 Hz: measured 1e-7-level; 1e-5 rad is
    // 0.02 px at the VIS camera's f ≈ 2300 px.
    assert!(worst < GYRO_TRUTH_RAD, "{worst}");
}

/// See `gyro_rotation_matches_the_truth_between_frames`.
const GYRO_TRUTH_RAD: f64 = 1e-5;

/// The first frames of the 15m-range scenario (sunlit), rendered small so the test stays fast:
/// VIS 512×512 (25°, f ≈ 1155 px), TIR 320×256 (31.25°×25°, half the real detector), 1 sample per pixel, each band's
/// threshold mask, gyro rotations integrated from the truth IMU. Prints per frame: tracks in,
/// tracked, inliers, new detections, time.
/// Fewest 2-point inliers per rendered frame (measured 33–44 over both bands).
const MIN_RENDERED_INLIERS: usize = 25;

#[test]
fn measured_summary_on_rendered_15m_range_frames() {
    use vistir::imgproc::mask::{MaskParams, target_mask};
    use vistir::render::cloudsat;
    use vistir::render::pipeline::{Bands, ScenarioRenderer};
    use vistir::scenario::{Scenario, generate_truth};

    const FRAMES: usize = 6;
    let mut s = Scenario::builtin("15m-range").unwrap();
    s.duration_s = 10.0 * (FRAMES - 1) as f64;
    s.cameras.vis.width_px = 512;
    s.cameras.vis.height_px = 512;
    s.cameras.tir.width_px = 320;
    s.cameras.tir.height_px = 256;
    let truth = generate_truth(&s, |_| {}).unwrap();
    let imu = truth.imu();
    let renderer = ScenarioRenderer::new(&s, &truth, cloudsat()).unwrap();
    let frames: Vec<_> = (0..FRAMES)
        .map(|k| renderer.render(k, Bands::Both).unwrap())
        .collect();
    for band in ["vis", "tir"] {
        let spec = if band == "vis" {
            &s.cameras.vis
        } else {
            &s.cameras.tir
        };
        let intr = spec.intrinsics();
        let size = (spec.width_px as usize, spec.height_px as usize);
        let mut f = Frontend::new(FrontendParams::default(), intr, size).unwrap();
        let mut inliers = Vec::new();
        for (k, fr) in frames.iter().enumerate() {
            let bf = if band == "vis" { &fr.vis } else { &fr.tir };
            let img = &bf.as_ref().unwrap().sensor.image;
            let mask = target_mask(img, &MaskParams::default()).unwrap();
            let t = truth.frames[k].t;
            let rot = (k > 0)
                .then(|| gyro_rotation(&imu, truth.frames[k - 1].t, t, &Vector3::zeros()).unwrap());
            let start = Instant::now();
            let o = f.process(t, img, Some(&mask), rot).unwrap();
            let ms = start.elapsed().as_secs_f64() * 1e3;
            let st = f.last_stats();
            println!(
                "{band} frame {k}: in {}, tracked {}, lost {}, masked {}, outliers {}, \
                 {:?}, new {}, total {}, disparity {:?} px, parallax {:.2e} rad, KLT error \
                 median {:?}, {ms:.1} ms (test profile)",
                st.tracks_in,
                o.observations.iter().filter(|x| x.age > 1).count(),
                st.lost,
                st.masked,
                st.outliers,
                st.verification,
                st.detected,
                o.observations.len(),
                st.disparity_px.map(|d| (d * 100.0).round() / 100.0),
                st.parallax_rad.unwrap_or(f64::NAN),
                st.median_track_error,
            );
            if k > 0 {
                inliers.push(o.n_inliers);
                assert!(
                    matches!(st.verification, Verification::Verified { .. }),
                    "{band} frame {k}: {:?}",
                    st.verification
                );
            }
        }
        println!("{band}: inliers per frame {inliers:?}");
        // Measured: VIS 38–44, TIR 33–38 inliers per frame.
        assert!(
            inliers.iter().all(|&n| n >= MIN_RENDERED_INLIERS),
            "{band}: {inliers:?}"
        );
    }
}
