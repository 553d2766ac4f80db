//! `vistir::slam::smoother::FixedLagSmoother` against gtsam 4.3.0's `BatchFixedLagSmoother`
//! (`reference/gtsam_smoother.py`).
//!
//! A seeded visual-inertial sequence of 45 keyframes (timestamps = keyframe indices, 0.5 s
//! apart, IMU at 20 Hz, gravity 9.81): every update adds the new pose, velocity and bias, an
//! IMU factor from the previous keyframe (alternately `CombinedImuFactor` and `ImuFactor` + a
//! bias between), a loose pose between, and pixel observations (no loss / Huber) of landmarks
//! that live for four keyframes — a new landmark enters with its first two observations and
//! is re-stamped with the keyframe of its latest one. With lag 5 the smoother marginalises a
//! keyframe (and the landmarks it was the last to see) at every update from the seventh on.
//! The same updates are replayed by gtsam; the estimates of every key in the window are
//! compared after every update. Figures: run with `--nocapture`.

mod common;

use nalgebra::{Isometry3, Matrix3, Translation3, UnitQuaternion, Vector2, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};
use serde_json::{Value as Json, json};
use vistir::frames::Vector3 as FVector3;
use vistir::imu::{Accel, Gyro};
use vistir::slam::graph::factors::var_json;
use vistir::slam::graph::{
    BetweenFactor, Bias, Cal3S2, CombinedImuFactor, Factor, GraphError, ImuBias, ImuFactor, Key,
    Landmark, LmParams, NoiseModel, Pose, PriorFactor, ProjectionFactor, RawKey, RobustLoss,
    Values, Var, Velocity,
};
use vistir::slam::preintegration::{Preintegrated, PreintegrationParams};
use vistir::slam::smoother::{FixedLagSmoother, LandmarkLinks, SmootherParams};

/// Worst pose difference over the 45 updates (measured 1.8e-9 m / 1.0e-10 rad: the windows
/// converge to the relative tolerance 1e-10 and the marginals are linearised at points that
/// differ by that much; issue: 1e-4).
const POSE_TOL_M: f64 = 1e-8;
const POSE_TOL_RAD: f64 = 1e-9;
/// Worst velocity / bias / landmark component over all updates (measured 6.1e-9).
const OTHER_TOL: f64 = 3e-8;

const N_KF: usize = 45;
const LAG: f64 = 5.0;
const KF_DT: f64 = 0.5;
const IMU_STEPS: usize = 10;
const LM_LIFE: usize = 4;
const LM_PER_KF: usize = 3;

type Update = (Vec<Box<dyn Factor>>, Values, Vec<(RawKey, f64)>);

fn key<V: vistir::slam::graph::Variable>(i: usize) -> Key<V> {
    Key::new(i as u64)
}

fn vec3(rng: &mut ChaCha8Rng, s: f64) -> Vector3<f64> {
    Vector3::new(
        rng.random_range(-s..s),
        rng.random_range(-s..s),
        rng.random_range(-s..s),
    )
}

/// The seeded sequence of updates (module doc).
fn sequence(seed: u64) -> Vec<Update> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let n01 = Normal::new(0.0, 1.0).unwrap();
    let gauss = |s: f64, rng: &mut ChaCha8Rng| s * n01.sample(rng);
    let g = Vector3::new(0.0, -9.81, 0.0);
    let iso = |s: f64| Matrix3::identity() * s;
    let params = PreintegrationParams {
        gravity: FVector3::from_raw(g),
        accel_covariance: iso(1e-4),
        gyro_covariance: iso(1e-6),
        integration_covariance: iso(1e-9),
        bias_accel_covariance: iso(1e-6),
        bias_gyro_covariance: iso(1e-8),
    };
    let true_bias = ImuBias::new(
        Vector3::new(0.03, -0.02, 0.01),
        Vector3::new(1e-3, -2e-3, 1e-3),
    );
    let dt = KF_DT / IMU_STEPS as f64;
    let (accel_sd, gyro_sd) = ((1e-4f64 / dt).sqrt(), (1e-6f64 / dt).sqrt());

    // Truth: camera looking along +z, moving along +x, gentle rotation.
    let mut rot = UnitQuaternion::identity();
    let mut pos = Vector3::zeros();
    let mut vel = Vector3::new(1.0, 0.0, 0.1);
    let mut truth = vec![(Isometry3::from_parts(Translation3::from(pos), rot), vel)];
    let mut pims = Vec::new();
    for i in 0..N_KF - 1 {
        let mut pim = Preintegrated::new(params.clone(), ImuBias::default().into()).unwrap();
        for s in 0..IMU_STEPS {
            let t = (i * IMU_STEPS + s) as f64 * dt;
            let a = Vector3::new(0.2 * (0.6 * t).sin(), 0.1 * (0.4 * t).cos(), -0.05);
            let w = Vector3::new(0.04 * (0.5 * t).cos(), 0.05 * (0.3 * t).sin(), 0.02);
            let f = rot.inverse() * (a - g);
            let na = Vector3::from_fn(|_, _| gauss(accel_sd, &mut rng));
            let nw = Vector3::from_fn(|_, _| gauss(gyro_sd, &mut rng));
            pim.integrate(
                Accel(FVector3::from_raw(f + true_bias.accel + na)),
                Gyro(FVector3::from_raw(w + true_bias.gyro + nw)),
                dt,
            )
            .unwrap();
            pos += vel * dt + a * (0.5 * dt * dt);
            vel += a * dt;
            rot *= UnitQuaternion::from_scaled_axis(w * dt);
        }
        truth.push((Isometry3::from_parts(Translation3::from(pos), rot), vel));
        pims.push(pim);
    }
    // Landmarks born at keyframe k, in front of that camera.
    let landmarks: Vec<Vector3<f64>> = (0..N_KF * LM_PER_KF)
        .map(|m| {
            let pc = Vector3::new(
                rng.random_range(-1.5..1.5),
                rng.random_range(-1.0..1.0),
                rng.random_range(5.0..9.0),
            );
            (truth[m / LM_PER_KF].0 * nalgebra::Point3::from(pc)).coords
        })
        .collect();
    let calib = Cal3S2 {
        fx: 400.0,
        fy: 400.0,
        s: 0.0,
        u0: 320.0,
        v0: 240.0,
    };
    let pix = NoiseModel::isotropic(2, 1.0).unwrap();
    let mut n_obs = 0;
    let mut observe = |k: usize, m: usize, rng: &mut ChaCha8Rng| -> Box<dyn Factor> {
        let pc = truth[k].0.inverse() * nalgebra::Point3::from(landmarks[m]);
        let z = Vector2::new(
            calib.fx * pc.x / pc.z + calib.u0 + gauss(1.0, rng),
            calib.fy * pc.y / pc.z + calib.v0 + gauss(1.0, rng),
        );
        let noise = if n_obs % 2 == 0 {
            pix.clone()
        } else {
            pix.clone()
                .with_robust(RobustLoss::Huber { k: 1.345 })
                .unwrap()
        };
        n_obs += 1;
        Box::new(ProjectionFactor::new(key(k), key(m), z, calib, None, noise).unwrap())
    };

    let mut updates = Vec::new();
    for k in 0..N_KF {
        let mut factors: Vec<Box<dyn Factor>> = Vec::new();
        let mut values = Values::new();
        let mut stamps = Vec::new();
        let (x, v) = truth[k];
        values.insert(
            key::<Pose>(k),
            Isometry3::from_parts(
                Translation3::from(x.translation.vector + vec3(&mut rng, 0.05)),
                UnitQuaternion::from_scaled_axis(vec3(&mut rng, 0.01)) * x.rotation,
            ),
        );
        values.insert(key::<Velocity>(k), v + vec3(&mut rng, 0.05));
        values.insert(key::<Bias>(k), ImuBias::default());
        for r in [
            key::<Pose>(k).raw(),
            key::<Velocity>(k).raw(),
            key::<Bias>(k).raw(),
        ] {
            stamps.push((r, k as f64));
        }
        if k == 0 {
            factors.push(Box::new(
                PriorFactor::<Pose>::new(key(0), x, NoiseModel::isotropic(6, 1e-3).unwrap())
                    .unwrap(),
            ));
            factors.push(Box::new(
                PriorFactor::<Velocity>::new(key(0), v, NoiseModel::isotropic(3, 1e-2).unwrap())
                    .unwrap(),
            ));
            factors.push(Box::new(
                PriorFactor::<Bias>::new(
                    key(0),
                    ImuBias::default(),
                    NoiseModel::diagonal(&[0.1, 0.1, 0.1, 0.01, 0.01, 0.01]).unwrap(),
                )
                .unwrap(),
            ));
        } else {
            let (i, pim) = (k - 1, &pims[k - 1]);
            if k % 2 == 0 {
                factors.push(Box::new(
                    CombinedImuFactor::new(key(i), key(i), key(k), key(k), key(i), key(k), pim)
                        .unwrap(),
                ));
            } else {
                factors.push(Box::new(
                    ImuFactor::new(key(i), key(i), key(k), key(k), key(i), pim).unwrap(),
                ));
                factors.push(Box::new(
                    BetweenFactor::<Bias>::new(
                        key(i),
                        key(k),
                        ImuBias::default(),
                        NoiseModel::diagonal(&[1e-3, 1e-3, 1e-3, 1e-4, 1e-4, 1e-4]).unwrap(),
                    )
                    .unwrap(),
                ));
            }
            let rel = truth[i].0.inverse() * truth[k].0;
            factors.push(Box::new(
                BetweenFactor::<Pose>::new(
                    key(i),
                    key(k),
                    rel,
                    NoiseModel::diagonal(&[0.02, 0.02, 0.02, 0.1, 0.1, 0.1]).unwrap(),
                )
                .unwrap(),
            ));
            // Landmarks alive at k (born at b ∈ [k − LM_LIFE + 1, k − 1]); the ones born at
            // k − 1 enter now with both observations.
            for b in k.saturating_sub(LM_LIFE - 1)..k {
                for a in 0..LM_PER_KF {
                    let m = b * LM_PER_KF + a;
                    if b == k - 1 {
                        values.insert(key::<Landmark>(m), landmarks[m] + vec3(&mut rng, 0.2));
                        factors.push(observe(b, m, &mut rng));
                    }
                    factors.push(observe(k, m, &mut rng));
                    stamps.push((key::<Landmark>(m).raw(), k as f64));
                }
            }
        }
        updates.push((factors, values, stamps));
    }
    updates
}

fn update_json(u: &Update) -> Json {
    json!({
        "factors": u.0.iter().map(|f| f.export()).collect::<Vec<_>>(),
        "values": u.1.iter().map(|(k, v)| json!({"key": k.to_string(), "value": var_json(v)}))
            .collect::<Vec<_>>(),
        "timestamps": u.2.iter().map(|(k, t)| json!({"key": k.to_string(), "t": t}))
            .collect::<Vec<_>>(),
    })
}

fn f64s(x: &Json) -> Vec<f64> {
    x.as_array()
        .unwrap()
        .iter()
        .map(|e| e.as_f64().unwrap())
        .collect()
}

fn parse_var(k: &str, v: &Json) -> Var {
    match &k[..1] {
        "x" => {
            let q = f64s(&v["quat_wxyz"]);
            let t = f64s(&v["t"]);
            Var::Pose(Isometry3::from_parts(
                Translation3::new(t[0], t[1], t[2]),
                UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(q[0], q[1], q[2], q[3])),
            ))
        }
        "b" => {
            let b = f64s(v);
            Var::Bias(ImuBias::new(
                Vector3::new(b[0], b[1], b[2]),
                Vector3::new(b[3], b[4], b[5]),
            ))
        }
        "v" => Var::Velocity(Vector3::from_vec(f64s(v))),
        _ => Var::Landmark(Vector3::from_vec(f64s(v))),
    }
}

fn lm_params() -> LmParams {
    LmParams {
        relative_error_tol: 1e-10,
        absolute_error_tol: 0.0,
        ..LmParams::default()
    }
}

#[test]
fn smoother_matches_gtsam_batch_fixed_lag_smoother() {
    let updates = sequence(17);
    let lm = lm_params();
    let input = json!({
        "lag": LAG,
        "lm": {"relative_error_tol": lm.relative_error_tol,
               "absolute_error_tol": lm.absolute_error_tol,
               "max_iterations": lm.max_iterations},
        "updates": updates.iter().map(update_json).collect::<Vec<_>>(),
    });
    let out = match common::run_reference("gtsam_smoother.py", &input) {
        common::Reference::Ran(v) => v,
        common::Reference::Skipped(_) => return,
    };
    let max_offset = f64s(&out["linearization_offsets"])
        .into_iter()
        .fold(0.0, f64::max);
    let mut smoother = FixedLagSmoother::new(SmootherParams {
        lag: LAG,
        lm,
        ..Default::default()
    })
    .unwrap();
    let (mut wt, mut wr, mut wo) = (0.0f64, 0.0f64, 0.0f64);
    let mut n_marg = 0;
    let mut per_update = Vec::new();
    for (n, u) in updates.into_iter().enumerate() {
        let report = smoother.update(u.0, u.1, &u.2).unwrap();
        n_marg += report.marginalized.len();
        let est = smoother.estimate();
        let g_est = &out["estimates"][n];
        let g_keys: Vec<&str> = g_est
            .as_array()
            .unwrap()
            .iter()
            .map(|r| r["key"].as_str().unwrap())
            .collect();
        let mut ours: Vec<String> = est.keys().map(|k| k.to_string()).collect();
        let mut theirs: Vec<String> = g_keys.iter().map(|s| s.to_string()).collect();
        ours.sort();
        theirs.sort();
        assert_eq!(ours, theirs, "window after update {n}");
        let (mut ut, mut ur, mut uo) = (0.0f64, 0.0f64, 0.0f64);
        for rec in g_est.as_array().unwrap() {
            let name = rec["key"].as_str().unwrap();
            let k = est.keys().find(|k| k.to_string() == name).unwrap();
            let a = est.get_raw(k).unwrap();
            let b = parse_var(name, &rec["value"]);
            match (a, &b) {
                (Var::Pose(p), Var::Pose(q)) => {
                    ut = ut.max((p.translation.vector - q.translation.vector).norm());
                    ur = ur.max((p.rotation.inverse() * q.rotation).angle());
                }
                _ => uo = uo.max(a.local(&b).unwrap().amax()),
            }
        }
        per_update.push(format!("{ut:.1e}/{ur:.1e}/{uo:.1e}"));
        wt = wt.max(ut);
        wr = wr.max(ur);
        wo = wo.max(uo);
    }
    eprintln!(
        "smoother vs gtsam BatchFixedLagSmoother over {N_KF} updates (lag {LAG}, {n_marg} keys \
         marginalised): worst pose {wt:.2e} m / {wr:.2e} rad, others {wo:.2e}; largest offset \
         of a held key from its linearisation point in gtsam {max_offset:.3} (first-estimate \
         linearisation active); per update m/rad/other: {}",
        per_update.join(" ")
    );
    assert!(
        max_offset > 1e-3,
        "gtsam held no key away from its linearisation point"
    );
    assert!(n_marg > 100, "marginalised only {n_marg} keys");
    assert!(
        wt <= POSE_TOL_M && wr <= POSE_TOL_RAD,
        "poses {wt:e} m {wr:e} rad"
    );
    assert!(wo <= OTHER_TOL, "other variables {wo:e}");
}

#[test]
fn smoother_rejects_bad_input_and_stays_unchanged() {
    let mut updates = sequence(3).into_iter();
    let mut s = FixedLagSmoother::new(SmootherParams::default()).unwrap();
    let u0 = updates.next().unwrap();
    s.update(u0.0, u0.1, &u0.2).unwrap();
    let before = s.estimate().clone();
    let prior = |k: usize| -> Box<dyn Factor> {
        Box::new(
            PriorFactor::<Velocity>::new(
                key(k),
                Vector3::zeros(),
                NoiseModel::isotropic(3, 1.0).unwrap(),
            )
            .unwrap(),
        )
    };
    // A factor on an unknown key.
    let err = s.update(vec![prior(7)], Values::new(), &[]).unwrap_err();
    assert_eq!(err, GraphError::UnknownKey(key::<Velocity>(7).raw()));
    // A new key without a timestamp.
    let mut v = Values::new();
    v.insert(key::<Velocity>(1), Vector3::zeros());
    let err = s.update(vec![prior(1)], v.clone(), &[]).unwrap_err();
    assert!(
        matches!(err, GraphError::InvalidParams(ref m) if m.contains("v1")),
        "{err}"
    );
    // A non-finite timestamp, a timestamp for a key that exists nowhere.
    let err = s
        .update(vec![], v.clone(), &[(key::<Velocity>(1).raw(), f64::NAN)])
        .unwrap_err();
    assert!(matches!(err, GraphError::NonFinite(_)), "{err}");
    let err = s
        .update(vec![], Values::new(), &[(key::<Velocity>(9).raw(), 1.0)])
        .unwrap_err();
    assert_eq!(err, GraphError::UnknownKey(key::<Velocity>(9).raw()));
    // A non-finite value.
    let mut nan = Values::new();
    nan.insert(key::<Velocity>(2), Vector3::new(f64::NAN, 0.0, 0.0));
    let err = s
        .update(vec![], nan, &[(key::<Velocity>(2).raw(), 1.0)])
        .unwrap_err();
    assert!(matches!(err, GraphError::NonFinite(_)), "{err}");
    // A value for a key already in the window.
    let mut dup = Values::new();
    dup.insert(key::<Velocity>(0), Vector3::zeros());
    let err = s
        .update(vec![], dup, &[(key::<Velocity>(0).raw(), 0.0)])
        .unwrap_err();
    assert!(matches!(err, GraphError::InvalidParams(_)), "{err}");
    // A negative or non-finite lag.
    assert!(
        FixedLagSmoother::new(SmootherParams {
            lag: -1.0,
            ..Default::default()
        })
        .is_err()
    );
    assert!(
        FixedLagSmoother::new(SmootherParams {
            lag: f64::INFINITY,
            ..Default::default()
        })
        .is_err()
    );
    assert_eq!(
        s.estimate(),
        &before,
        "a refused update changed the estimate"
    );
    assert_eq!(s.graph().len(), 3);
    // The sequence still runs afterwards.
    for u in updates.take(3) {
        s.update(u.0, u.1, &u.2).unwrap();
    }
    assert_eq!(SmootherParams::default().lag, 25.0);
}

/// Worst difference between [`LandmarkLinks::MarginalizeWithExpired`] and gtsam's rule with the
/// same landmarks re-stamped by the caller to expire now: measured 5.6e-17 (the two marginalise
/// the same keys in another order; the bound allows a few ulps of order-one values).
const RESTAMP_TOL: f64 = 1e-15;

/// `MarginalizeWithExpired` is gtsam's rule (checked against gtsam above) applied to a window
/// whose landmarks linked to an expiring key are re-stamped to expire with it.
#[test]
fn marginalizing_linked_landmarks_equals_restamping_them() {
    let lm = lm_params();
    let mut with = FixedLagSmoother::new(SmootherParams {
        lag: LAG,
        lm: lm.clone(),
        landmark_links: LandmarkLinks::MarginalizeWithExpired,
    })
    .unwrap();
    let mut restamped = FixedLagSmoother::new(SmootherParams {
        lag: LAG,
        lm,
        landmark_links: LandmarkLinks::Marginalize,
    })
    .unwrap();
    let (mut worst, mut n_linked) = (0.0f64, 0);
    for (n, (a, b)) in sequence(17).into_iter().zip(sequence(17)).enumerate() {
        // What `restamped` will expire in this update, and the landmarks sharing a factor
        // (held or new) with those keys: stamp them just below the cut-off.
        let mut stamps: std::collections::BTreeMap<RawKey, f64> = restamped.timestamps().clone();
        stamps.extend(b.2.iter().copied());
        let latest = stamps.values().copied().fold(f64::NEG_INFINITY, f64::max);
        let cutoff = latest - LAG;
        let expired: Vec<RawKey> = stamps
            .iter()
            .filter(|(_, t)| **t < cutoff)
            .map(|(k, _)| *k)
            .collect();
        let mut linked = std::collections::BTreeSet::new();
        for keys in restamped
            .graph()
            .factors()
            .iter()
            .map(|f| f.keys().to_vec())
            .chain(b.0.iter().map(|f| f.keys().to_vec()))
        {
            if keys.iter().any(|k| expired.contains(k)) {
                linked.extend(keys.into_iter().filter(|k| {
                    k.kind == vistir::slam::graph::values::VarKind::Landmark && !expired.contains(k)
                }));
            }
        }
        let mut b_stamps = b.2.clone();
        b_stamps.extend(linked.iter().map(|k| (*k, cutoff - 0.5)));
        let ra = with.update(a.0, a.1, &a.2).unwrap();
        restamped.update(b.0, b.1, &b_stamps).unwrap();
        assert_eq!(
            ra.also_marginalized,
            linked.iter().copied().collect::<Vec<_>>(),
            "update {n}: the landmarks marginalised with the expired keys"
        );
        n_linked += linked.len();
        let (ea, eb) = (with.estimate(), restamped.estimate());
        let ka: Vec<RawKey> = ea.keys().collect();
        assert_eq!(ka, eb.keys().collect::<Vec<_>>(), "window after update {n}");
        for k in ka {
            let d = ea
                .get_raw(k)
                .unwrap()
                .local(eb.get_raw(k).unwrap())
                .unwrap();
            worst = worst.max(d.amax());
        }
    }
    eprintln!(
        "MarginalizeWithExpired vs re-stamped Marginalize over {N_KF} updates: {n_linked} \
         landmarks marginalised early, worst difference {worst:.2e}"
    );
    assert!(n_linked > 50, "only {n_linked} landmarks were linked");
    assert!(worst <= RESTAMP_TOL, "worst difference {worst:e}");
}
