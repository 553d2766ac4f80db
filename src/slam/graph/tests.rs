//! Numerical-Jacobian tests of every factor, robust-gradient and Schur checks, and bad input.

use nalgebra::{DMatrix, DVector, Isometry3, Translation3, UnitQuaternion, Vector2, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::*;
use crate::testing::{JacobianBlock, assert_tangent_jacobian, jacobian_error};

/// Central-difference step on the tangent coordinates (SE(3) and vector factors).
const H: f64 = 1e-6;
/// Step for the projection factor, whose residuals are hundreds of pixels: a larger step
/// keeps the rounding term `ε|r|/h` below the truncation term.
const H_PIXELS: f64 = 1e-5;
/// Jacobian tolerance, `|a − n| ≤ tol·max(1, |n|)`. Worst measured over the 60 seeded cases
/// (printed by `factor_jacobians_match_central_differences`): prior pose 1.3e-9, between pose
/// 2.0e-9, vector factors 3.0e-10, linear prior 1.2e-9, projection (h = 1e-5) below 1e-8.
const JAC_TOL: f64 = 3e-8;
/// Robust gradient vs numerical gradient of the cost, relative to its largest entry
/// (measured 2.1e-10).
const GRAD_TOL: f64 = 1e-9;
/// Schur-eliminated vs full solve of the same graph (measured 2.7e-15).
const SCHUR_TOL: f64 = 1e-12;

const CAL: Cal3S2 = Cal3S2 {
    fx: 520.0,
    fy: 500.0,
    s: 0.8,
    u0: 320.0,
    v0: 240.0,
};

/// A rotation vector whose angle is in one of three regimes: near 0, generic, near π.
fn rotvec(rng: &mut ChaCha8Rng, regime: usize) -> Vector3<f64> {
    let axis = Vector3::new(
        rng.random_range(-1.0..1.0),
        rng.random_range(-1.0..1.0),
        rng.random_range(-1.0..1.0),
    )
    .normalize();
    let angle = match regime {
        0 => 10f64.powf(rng.random_range(-9.0..-4.0)),
        1 => rng.random_range(0.1..3.0),
        _ => std::f64::consts::PI - 10f64.powf(rng.random_range(-3.0..-1.5)),
    };
    axis * angle
}

fn pose(rng: &mut ChaCha8Rng, regime: usize) -> Isometry3<f64> {
    Isometry3::from_parts(
        Translation3::new(
            rng.random_range(-3.0..3.0),
            rng.random_range(-3.0..3.0),
            rng.random_range(-3.0..3.0),
        ),
        UnitQuaternion::from_scaled_axis(rotvec(rng, regime)),
    )
}

fn vec3(rng: &mut ChaCha8Rng, s: f64) -> Vector3<f64> {
    Vector3::new(
        rng.random_range(-s..s),
        rng.random_range(-s..s),
        rng.random_range(-s..s),
    )
}

/// Checks `f`'s Jacobian blocks against central differences at `values`; returns the worst
/// score.
fn check_factor(label: &str, f: &dyn Factor, values: &Values) -> f64 {
    check_factor_h(label, f, values, H)
}

fn check_factor_h(label: &str, f: &dyn Factor, values: &Values, h: f64) -> f64 {
    let keys = f.keys().to_vec();
    let m = f.noise().dim();
    let dims: Vec<usize> = keys.iter().map(|k| k.kind.dim()).collect();
    let total: usize = dims.iter().sum();
    let mut blocks: Vec<DMatrix<f64>> = dims.iter().map(|d| DMatrix::zeros(m, *d)).collect();
    f.evaluate(values, Some(&mut blocks)).unwrap();
    let mut analytic = DMatrix::zeros(m, total);
    let mut off = 0;
    let names: Vec<String> = keys.iter().map(|k| format!("d r / d {k}")).collect();
    let mut jb = Vec::new();
    for (i, b) in blocks.iter().enumerate() {
        analytic.columns_mut(off, dims[i]).copy_from(b);
        jb.push(JacobianBlock::new(&names[i], 0..m, off..off + dims[i]));
        off += dims[i];
    }
    let g = |d: &DVector<f64>| {
        let mut v = values.clone();
        let mut off = 0;
        for (k, dim) in keys.iter().zip(&dims) {
            v = v.retracted(*k, &d.as_slice()[off..off + dim]).unwrap();
            off += dim;
        }
        f.evaluate(&v, None).unwrap()
    };
    let err = jacobian_error(g, &DVector::zeros(total), &analytic, &jb, h);
    assert_tangent_jacobian(label, g, total, &analytic, &jb, h, JAC_TOL);
    err
}

#[test]
fn factor_jacobians_match_central_differences() {
    let mut rng = ChaCha8Rng::seed_from_u64(42);
    let mut worst = [0.0f64; 6];
    let names = [
        "prior pose",
        "between pose",
        "prior/between vectors",
        "projection",
        "projection body_P_sensor",
        "linear prior",
    ];
    for case in 0..60 {
        let regime = case % 3;
        let (x1, x2) = (pose(&mut rng, regime), pose(&mut rng, (case / 3) % 3));
        let mut v = Values::new();
        v.insert(Key::<Pose>::new(1), x1);
        v.insert(Key::<Pose>::new(2), x2);
        // Priors whose residual Log(m⁻¹x) is itself near 0, generic or near π.
        let m = x1 * lie_exp(&rotvec(&mut rng, regime), &vec3(&mut rng, 1.0)).inverse();
        let n6 = NoiseModel::isotropic(6, 0.1).unwrap();
        let f = PriorFactor::<Pose>::new(Key::new(1), m, n6.clone()).unwrap();
        worst[0] = worst[0].max(check_factor("prior pose", &f, &v));
        let meas = (x1.inverse() * x2) * lie_exp(&rotvec(&mut rng, regime), &vec3(&mut rng, 1.0));
        let f = BetweenFactor::<Pose>::new(Key::new(1), Key::new(2), meas, n6.clone()).unwrap();
        worst[1] = worst[1].max(check_factor("between pose", &f, &v));

        // Vector kinds.
        v.insert(Key::<Velocity>::new(1), vec3(&mut rng, 2.0));
        v.insert(Key::<Velocity>::new(2), vec3(&mut rng, 2.0));
        let b = |rng: &mut ChaCha8Rng| ImuBias::new(vec3(rng, 0.1), vec3(rng, 0.01));
        v.insert(Key::<Bias>::new(1), b(&mut rng));
        v.insert(Key::<Bias>::new(2), b(&mut rng));
        v.insert(Key::<Landmark>::new(1), vec3(&mut rng, 1.0));
        v.insert(Key::<Landmark>::new(2), vec3(&mut rng, 1.0));
        let n3 = NoiseModel::isotropic(3, 0.1).unwrap();
        let fs: Vec<Box<dyn Factor>> = vec![
            Box::new(
                PriorFactor::<Velocity>::new(Key::new(1), vec3(&mut rng, 1.0), n3.clone()).unwrap(),
            ),
            Box::new(
                BetweenFactor::<Velocity>::new(
                    Key::new(1),
                    Key::new(2),
                    vec3(&mut rng, 1.0),
                    n3.clone(),
                )
                .unwrap(),
            ),
            Box::new(PriorFactor::<Bias>::new(Key::new(2), b(&mut rng), n6.clone()).unwrap()),
            Box::new(
                BetweenFactor::<Bias>::new(Key::new(1), Key::new(2), b(&mut rng), n6.clone())
                    .unwrap(),
            ),
            Box::new(
                PriorFactor::<Landmark>::new(Key::new(1), vec3(&mut rng, 1.0), n3.clone()).unwrap(),
            ),
            Box::new(
                BetweenFactor::<Landmark>::new(
                    Key::new(2),
                    Key::new(1),
                    vec3(&mut rng, 1.0),
                    n3.clone(),
                )
                .unwrap(),
            ),
        ];
        for f in &fs {
            worst[2] = worst[2].max(check_factor("vector factor", f.as_ref(), &v));
        }

        // Projection: a landmark 2–10 m in front of the camera, with and without body_P_sensor.
        let bps = pose(&mut rng, 1);
        for (slot, sensor) in [(3, None), (4, Some(bps))] {
            let cam = x1 * sensor.unwrap_or_else(Isometry3::identity);
            let pc = Vector3::new(
                rng.random_range(-1.0..1.0),
                rng.random_range(-1.0..1.0),
                rng.random_range(2.0..10.0),
            );
            let pw = cam * nalgebra::Point3::from(pc);
            v.insert(Key::<Landmark>::new(3), pw.coords);
            let z = Vector2::new(rng.random_range(0.0..640.0), rng.random_range(0.0..480.0));
            let f = ProjectionFactor::new(
                Key::new(1),
                Key::new(3),
                z,
                CAL,
                sensor,
                NoiseModel::isotropic(2, 1.0).unwrap(),
            )
            .unwrap();
            worst[slot] = worst[slot].max(check_factor_h("projection", &f, &v, H_PIXELS));
        }

        // Dense linear prior: its Jacobian is A (gtsam's LinearContainerFactor), exact at the
        // linearisation point for poses and everywhere for vector kinds.
        let keys = vec![
            Key::<Pose>::new(1).raw(),
            Key::<Velocity>::new(1).raw(),
            Key::<Landmark>::new(2).raw(),
        ];
        let lp: Vec<Var> = keys.iter().map(|k| *v.get_raw(*k).unwrap()).collect();
        let a = DMatrix::from_fn(7, 12, |_, _| rng.random_range(-1.0..1.0));
        let bvec = DVector::from_fn(7, |_, _| rng.random_range(-1.0..1.0));
        let f = DenseLinearPrior::new(keys.clone(), lp, a, bvec).unwrap();
        worst[5] = worst[5].max(check_factor("linear prior", &f, &v));
        let mut moved = v.clone();
        moved.insert(Key::<Velocity>::new(1), vec3(&mut rng, 2.0));
        moved.insert(Key::<Landmark>::new(2), vec3(&mut rng, 2.0));
        worst[5] = worst[5].max(check_factor("linear prior (vectors moved)", &f, &moved));
    }
    for (n, w) in names.iter().zip(&worst) {
        eprintln!("worst Jacobian score {n}: {w:.2e} (tol {JAC_TOL:e})");
    }
}

fn lie_exp(w: &Vector3<f64>, v: &Vector3<f64>) -> Isometry3<f64> {
    crate::frames::lie::se3_exp(&nalgebra::Vector6::new(w.x, w.y, w.z, v.x, v.y, v.z))
}

/// A small bundle-adjustment graph: 4 poses around 12 landmarks, priors, betweens and
/// reprojections with each loss.
fn small_graph(seed: u64) -> (FactorGraph, Values) {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut g = FactorGraph::new();
    let mut v = Values::new();
    let lms: Vec<Vector3<f64>> = (0..12).map(|_| vec3(&mut rng, 1.0)).collect();
    let mut poses = Vec::new();
    for i in 0..4u64 {
        let a = i as f64 * 0.4;
        let pos = Vector3::new(6.0 * a.sin(), 0.3 * i as f64, -6.0 * a.cos());
        let z = (-pos).normalize();
        let x = Vector3::y().cross(&z).normalize();
        let y = z.cross(&x);
        let r =
            nalgebra::Rotation3::from_matrix_unchecked(nalgebra::Matrix3::from_columns(&[x, y, z]));
        let t = Isometry3::from_parts(
            Translation3::from(pos),
            UnitQuaternion::from_rotation_matrix(&r),
        );
        poses.push(t);
        v.insert(
            Key::<Pose>::new(i),
            t * lie_exp(&vec3(&mut rng, 0.03), &vec3(&mut rng, 0.05)),
        );
    }
    for (j, p) in lms.iter().enumerate() {
        v.insert(Key::<Landmark>::new(j as u64), p + vec3(&mut rng, 0.05));
    }
    g.add(
        PriorFactor::<Pose>::new(
            Key::new(0),
            poses[0],
            NoiseModel::isotropic(6, 0.01).unwrap(),
        )
        .unwrap(),
    )
    .unwrap();
    for i in 0..3u64 {
        let m = poses[i as usize].inverse() * poses[i as usize + 1];
        g.add(
            BetweenFactor::<Pose>::new(
                Key::new(i),
                Key::new(i + 1),
                m,
                NoiseModel::isotropic(6, 0.05).unwrap(),
            )
            .unwrap(),
        )
        .unwrap();
    }
    let mut n = 0;
    for (i, t) in poses.iter().enumerate() {
        for (j, p) in lms.iter().enumerate() {
            let pc = t.inverse() * nalgebra::Point3::from(*p);
            let z = Vector2::new(
                CAL.fx * pc.x / pc.z + CAL.s * pc.y / pc.z + CAL.u0,
                CAL.fy * pc.y / pc.z + CAL.v0,
            ) + Vector2::new(rng.random_range(-3.0..3.0), rng.random_range(-3.0..3.0));
            let base = NoiseModel::isotropic(2, 1.0).unwrap();
            let noise = match n % 3 {
                0 => base,
                1 => base.with_robust(RobustLoss::Huber { k: 1.345 }).unwrap(),
                _ => base.with_robust(RobustLoss::Cauchy { k: 1.0 }).unwrap(),
            };
            n += 1;
            g.add(
                ProjectionFactor::new(Key::new(i as u64), Key::new(j as u64), z, CAL, None, noise)
                    .unwrap(),
            )
            .unwrap();
        }
    }
    (g, v)
}

#[test]
fn robust_gradient_is_the_cost_gradient() {
    let (g, v) = small_graph(3);
    let order: Vec<RawKey> = v.keys().collect();
    let (_, grad) = g.hessian(&v, &order).unwrap();
    let n = grad.len();
    let cost = |d: &DVector<f64>| {
        let mut w = v.clone();
        let mut off = 0;
        for k in &order {
            w = w
                .retracted(*k, &d.as_slice()[off..off + k.kind.dim()])
                .unwrap();
            off += k.kind.dim();
        }
        DVector::from_element(1, g.cost(&w).unwrap())
    };
    let num = crate::testing::numerical_jacobian(cost, &DVector::zeros(n), 1e-6);
    let err = (num.transpose() - &grad).amax() / grad.amax();
    eprintln!(
        "robust gradient vs d cost / d δ: {err:.2e} (scale {:.3e})",
        grad.amax()
    );
    assert!(err <= GRAD_TOL);
}

#[test]
fn schur_and_full_solves_agree() {
    let (g, v) = small_graph(5);
    let p = LmParams::default();
    let (a, ra) = optimize(&g, &v, &p).unwrap();
    let (b, rb) = optimize(&g, &v, &LmParams { schur: false, ..p }).unwrap();
    let worst = a
        .iter()
        .map(|(k, x)| x.local(b.get_raw(*k).unwrap()).unwrap().amax())
        .fold(0.0, f64::max);
    eprintln!(
        "Schur ({} eliminated, reduced {}) vs full ({}): worst {worst:.2e}; cost {:.6e} / {:.6e}",
        ra.eliminated_landmarks, ra.reduced_dim, rb.reduced_dim, ra.final_cost, rb.final_cost
    );
    assert_eq!(ra.eliminated_landmarks, 12);
    assert_eq!(rb.eliminated_landmarks, 0);
    assert!(worst <= SCHUR_TOL);
    assert!(ra.final_cost < 0.05 * ra.initial_cost);
}

/// Dense and sparse factorisations of the same reduced system: the same step up to rounding
/// (measured 2.5e-14 of the step's largest component).
const DENSE_SPARSE_TOL: f64 = 1e-12;

#[test]
fn dense_and_sparse_reduced_solves_agree() {
    use super::system::{Assembly, Ordering};
    let (g, v) = small_graph(5);
    let lins: Vec<_> = g
        .factors()
        .iter()
        .map(|f| linearize_factor(f.as_ref(), &v))
        .collect::<Result<_, _>>()
        .unwrap();
    let ord = Ordering::new(&v, &lins, true);
    assert!(ord.n_eliminated() > 0 && ord.n_reduced() > 0);
    let dense = Assembly::new(&ord, &lins)
        .unwrap()
        .solve(&ord, 1e-3)
        .unwrap();
    let sparse = Assembly::with_dense_limit(&ord, &lins, 0)
        .unwrap()
        .solve(&ord, 1e-3)
        .unwrap();
    let scale = dense.dc.iter().fold(0.0f64, |m, x| m.max(x.abs()));
    let mut worst = 0.0f64;
    for k in v.keys() {
        let (a, b) = (
            dense.delta(&ord, k).unwrap(),
            sparse.delta(&ord, k).unwrap(),
        );
        for (x, y) in a.iter().zip(b) {
            worst = worst.max((x - y).abs() / scale);
        }
    }
    eprintln!("dense vs sparse reduced solve: worst {worst:.2e} of the step's largest component");
    assert!(scale > 0.0 && worst <= DENSE_SPARSE_TOL);
}

#[test]
fn whitening_matches_the_covariance() {
    let mut rng = ChaCha8Rng::seed_from_u64(9);
    let a = DMatrix::from_fn(4, 4, |_, _| rng.random_range(-1.0..1.0));
    let cov = &a * a.transpose() + DMatrix::identity(4, 4) * 0.1;
    let n = NoiseModel::from_covariance(&cov).unwrap();
    let r = DVector::from_fn(4, |_, _| rng.random_range(-1.0..1.0));
    let mut w = r.clone();
    n.whiten(&mut w);
    let maha = (r.transpose() * cov.clone().try_inverse().unwrap() * &r)[0];
    assert!((w.norm_squared() - maha).abs() <= 1e-12 * maha);
    // Robust losses: ρ' = w·d (checked by central differences).
    for loss in [
        RobustLoss::Huber { k: 1.345 },
        RobustLoss::Cauchy { k: 0.7 },
    ] {
        for d in [0.3, 1.0, 2.5, 10.0] {
            let num = (loss.loss(d + 1e-6) - loss.loss(d - 1e-6)) / 2e-6;
            assert!((num - loss.weight(d) * d).abs() < 1e-8, "{loss:?} at {d}");
        }
    }
}

#[test]
fn point_behind_the_camera_gives_gtsams_cheirality_residual() {
    let mut v = Values::new();
    v.insert(Key::<Pose>::new(0), Isometry3::identity());
    v.insert(Key::<Landmark>::new(0), Vector3::new(0.0, 0.0, -2.0));
    let f = ProjectionFactor::new(
        Key::new(0),
        Key::new(0),
        Vector2::new(1.0, 2.0),
        CAL,
        None,
        NoiseModel::isotropic(2, 1.0).unwrap(),
    )
    .unwrap();
    let mut j = vec![
        DMatrix::from_element(2, 6, 1.0),
        DMatrix::from_element(2, 3, 1.0),
    ];
    let r = f.evaluate(&v, Some(&mut j)).unwrap();
    assert_eq!(r.as_slice(), &[2.0 * CAL.fx, 2.0 * CAL.fx]);
    assert!(j.iter().all(|b| b.iter().all(|x| *x == 0.0)));
}

#[test]
fn bad_input_is_an_error() {
    let (g, v) = small_graph(1);
    let p = LmParams::default();
    // Unknown key.
    let mut g2 = small_graph(1).0;
    g2.add(
        ProjectionFactor::new(
            Key::new(0),
            Key::new(99),
            Vector2::new(1.0, 1.0),
            CAL,
            None,
            NoiseModel::isotropic(2, 1.0).unwrap(),
        )
        .unwrap(),
    )
    .unwrap();
    let l99 = Key::<Landmark>::new(99).raw();
    assert_eq!(
        optimize(&g2, &v, &p).unwrap_err(),
        GraphError::UnknownKey(l99)
    );
    assert_eq!(g2.cost(&v).unwrap_err(), GraphError::UnknownKey(l99));
    // Wrong variable type, untyped paths.
    let mut w = Values::new();
    let x0 = Key::<Pose>::new(0).raw();
    assert!(matches!(
        w.insert_raw(x0, Var::Landmark(Vector3::zeros())),
        Err(GraphError::WrongVariableType { .. })
    ));
    assert!(matches!(
        DenseLinearPrior::new(
            vec![x0],
            vec![Var::Velocity(Vector3::zeros())],
            DMatrix::zeros(1, 6),
            DVector::zeros(1)
        ),
        Err(GraphError::WrongVariableType { .. })
    ));
    assert!(matches!(
        DenseLinearPrior::new(
            vec![x0],
            vec![Var::Pose(Isometry3::identity())],
            DMatrix::zeros(1, 5),
            DVector::zeros(1)
        ),
        Err(GraphError::DimensionMismatch(_))
    ));
    // NaN measurements, values and noise.
    let nan = f64::NAN;
    let iso2 = NoiseModel::isotropic(2, 1.0).unwrap();
    assert!(matches!(
        ProjectionFactor::new(
            Key::new(0),
            Key::new(0),
            Vector2::new(nan, 1.0),
            CAL,
            None,
            iso2.clone()
        ),
        Err(GraphError::NonFinite(_))
    ));
    assert!(matches!(
        PriorFactor::<Pose>::new(
            Key::new(0),
            Isometry3::translation(nan, 0.0, 0.0),
            NoiseModel::isotropic(6, 1.0).unwrap()
        ),
        Err(GraphError::NonFinite(_))
    ));
    assert!(matches!(
        BetweenFactor::<Velocity>::new(
            Key::new(0),
            Key::new(1),
            Vector3::new(0.0, nan, 0.0),
            NoiseModel::isotropic(3, 1.0).unwrap()
        ),
        Err(GraphError::NonFinite(_))
    ));
    assert!(matches!(
        BetweenFactor::<Velocity>::new(
            Key::new(1),
            Key::new(1),
            Vector3::zeros(),
            NoiseModel::isotropic(3, 1.0).unwrap()
        ),
        Err(GraphError::DuplicateKey(_))
    ));
    assert!(matches!(
        PriorFactor::<Velocity>::new(Key::new(0), Vector3::zeros(), iso2.clone()),
        Err(GraphError::DimensionMismatch(_))
    ));
    assert!(NoiseModel::isotropic(3, nan).is_err());
    assert!(NoiseModel::diagonal(&[1.0, 0.0]).is_err());
    assert!(
        NoiseModel::from_covariance(&DMatrix::from_row_slice(2, 2, &[1.0, 2.0, 2.0, 1.0])).is_err()
    );
    assert!(
        iso2.clone()
            .with_robust(RobustLoss::Huber { k: 0.0 })
            .is_err()
    );
    assert!(
        w.insert_raw(x0, Var::Pose(Isometry3::translation(0.0, nan, 0.0)))
            .is_err()
    );
    let mut vn = v.clone();
    vn.insert(Key::<Landmark>::new(0), Vector3::new(nan, 0.0, 0.0));
    assert!(matches!(
        optimize(&g, &vn, &p),
        Err(GraphError::NonFinite(_))
    ));
    // Invalid parameters.
    assert!(matches!(
        optimize(
            &g,
            &v,
            &LmParams {
                lambda_factor: 1.0,
                ..p.clone()
            }
        ),
        Err(GraphError::InvalidParams(_))
    ));
    // Singular system: an unconstrained variable with no damping.
    let mut vs = v.clone();
    vs.insert(Key::<Velocity>::new(0), Vector3::zeros());
    let undamped = LmParams {
        lambda_initial: 0.0,
        ..p.clone()
    };
    assert!(matches!(
        optimize(&g, &vs, &undamped),
        Err(GraphError::SingularSystem(_))
    ));
    // … which gtsam's default damping solves (the free variable stays put).
    let (out, _) = optimize(&g, &vs, &p).unwrap();
    assert_eq!(out.get(Key::<Velocity>::new(0)).unwrap(), Vector3::zeros());
    // Marginalising a variable nothing touches, or an unknown one.
    let v0 = Key::<Velocity>::new(0).raw();
    assert!(matches!(
        marginalize(&g, &vs, &[v0]),
        Err(GraphError::SingularSystem(_))
    ));
    assert!(matches!(
        marginalize(&g, &v, &[l99]),
        Err(GraphError::UnknownKey(_))
    ));
}

/// A seeded preintegration: `n` steps of `dt` with accelerations up to 3 m/s² and angular
/// rates up to `max_rate` rad/s, non-diagonal noise and a non-zero bias random walk.
fn random_pim(
    rng: &mut ChaCha8Rng,
    n: usize,
    dt: f64,
    max_rate: f64,
    gravity: Vector3<f64>,
) -> crate::slam::preintegration::Preintegrated {
    use crate::frames::Vector3 as V3;
    use crate::imu::{Accel, Gyro};
    use crate::slam::preintegration::{Preintegrated, PreintegrationParams};
    let spd = |rng: &mut ChaCha8Rng, s: f64| {
        let m = nalgebra::Matrix3::from_fn(|_, _| rng.random_range(-1.0..1.0));
        (m * m.transpose() + nalgebra::Matrix3::identity()) * s
    };
    let params = PreintegrationParams {
        gravity: V3::from_raw(gravity),
        accel_covariance: spd(rng, 1e-3),
        gyro_covariance: spd(rng, 1e-5),
        integration_covariance: spd(rng, 1e-8),
        bias_accel_covariance: spd(rng, 1e-6),
        bias_gyro_covariance: spd(rng, 1e-8),
    };
    let bias_hat = ImuBias::new(vec3(rng, 0.1), vec3(rng, 0.01));
    let mut pim = Preintegrated::new(params, bias_hat.into()).unwrap();
    for _ in 0..n {
        pim.integrate(
            Accel(V3::from_raw(vec3(rng, 3.0))),
            Gyro(V3::from_raw(vec3(rng, max_rate))),
            dt,
        )
        .unwrap();
    }
    pim
}

/// IMU states for a factor on `pim` whose rotations are in `regime` and whose rotation
/// residual `e_θ` is in `res_regime` (near 0, generic, near π).
fn imu_values(
    rng: &mut ChaCha8Rng,
    pim: &crate::slam::preintegration::Preintegrated,
    regime: usize,
    res_regime: usize,
) -> Values {
    let xi = pose(rng, regime);
    let bi = ImuBias::new(vec3(rng, 0.1), vec3(rng, 0.01));
    let theta_c = pim.bias_corrected_delta(&bi.into()).unwrap().theta;
    let e = rotvec(rng, res_regime);
    let rj = xi.rotation
        * crate::frames::lie::so3_exp(&theta_c)
        * crate::frames::lie::so3_exp(&e).inverse();
    let xj = Isometry3::from_parts(Translation3::from(vec3(rng, 3.0)), rj);
    let mut v = Values::new();
    v.insert(Key::<Pose>::new(1), xi);
    v.insert(Key::<Pose>::new(2), xj);
    v.insert(Key::<Velocity>::new(1), vec3(rng, 2.0));
    v.insert(Key::<Velocity>::new(2), vec3(rng, 2.0));
    v.insert(Key::<Bias>::new(1), bi);
    v.insert(
        Key::<Bias>::new(2),
        ImuBias::new(vec3(rng, 0.1), vec3(rng, 0.01)),
    );
    v
}

/// The IMU factors through their `unwhitened` method (what `evaluate` returns), so that the
/// public method is checked too.
#[derive(Debug)]
enum Unwhitened {
    Imu(ImuFactor, NoiseModel),
    Combined(CombinedImuFactor, NoiseModel),
}

impl Factor for Unwhitened {
    fn keys(&self) -> &[RawKey] {
        match self {
            Unwhitened::Imu(f, _) => f.keys(),
            Unwhitened::Combined(f, _) => f.keys(),
        }
    }
    fn noise(&self) -> &NoiseModel {
        match self {
            Unwhitened::Imu(_, n) | Unwhitened::Combined(_, n) => n,
        }
    }
    fn evaluate(
        &self,
        values: &Values,
        jacobians: Option<&mut [DMatrix<f64>]>,
    ) -> Result<DVector<f64>, GraphError> {
        match self {
            Unwhitened::Imu(f, _) => f.unwhitened(values, jacobians).map(|r| r.0),
            Unwhitened::Combined(f, _) => f.unwhitened(values, jacobians).map(|r| r.0),
        }
    }
    fn export(&self) -> serde_json::Value {
        serde_json::Value::Null
    }
}

#[test]
fn imu_factor_jacobians_match_central_differences() {
    let mut rng = ChaCha8Rng::seed_from_u64(4242);
    let (mut worst_imu, mut worst_comb) = (0.0f64, 0.0f64);
    for case in 0..45 {
        let g = if case % 2 == 0 {
            Vector3::zeros()
        } else {
            Vector3::new(0.0, 0.0, -9.81)
        };
        // Short and long windows, slow and fast rotation (|θ| up to ~3 rad).
        let (n, dt, rate) = [(10, 0.01, 0.5), (100, 0.01, 3.0), (10, 0.1, 1.0)][case % 3];
        let pim = random_pim(&mut rng, n, dt, rate, g);
        let v = imu_values(&mut rng, &pim, (case / 3) % 3, (case / 9) % 3);
        let f = ImuFactor::new(
            Key::new(1),
            Key::new(1),
            Key::new(2),
            Key::new(2),
            Key::new(1),
            &pim,
        )
        .unwrap();
        let f = Unwhitened::Imu(f, NoiseModel::unit(9));
        worst_imu = worst_imu.max(check_factor("imu", &f, &v));
        let f = CombinedImuFactor::new(
            Key::new(1),
            Key::new(1),
            Key::new(2),
            Key::new(2),
            Key::new(1),
            Key::new(2),
            &pim,
        )
        .unwrap();
        let f = Unwhitened::Combined(f, NoiseModel::unit(15));
        worst_comb = worst_comb.max(check_factor("combined imu", &f, &v));
    }
    eprintln!(
        "worst Jacobian score imu {worst_imu:.2e}, combined imu {worst_comb:.2e} (tol {JAC_TOL:e})"
    );
}

#[test]
fn imu_factor_at_the_prediction_is_zero_and_rejects_bad_input() {
    use crate::slam::preintegration::{Preintegrated, PreintegrationParams};
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let pim = random_pim(&mut rng, 20, 0.05, 1.0, Vector3::new(0.0, 0.0, -9.81));
    let v = imu_values(&mut rng, &pim, 1, 1);
    // Put state j at gtsam's prediction from state i: the residual vanishes.
    let xi = v.get(Key::<Pose>::new(1)).unwrap();
    let vi = v.get(Key::<Velocity>::new(1)).unwrap();
    let bi = v.get(Key::<Bias>::new(1)).unwrap();
    let nav_i = crate::imu::NavState {
        target_from_cam: crate::frames::Pose::from_isometry_unchecked(xi),
        velocity: crate::frames::Vector3::from_raw(vi),
    };
    let pred = pim.predict(&nav_i, &bi.into()).unwrap();
    let mut at = v.clone();
    at.insert(Key::<Pose>::new(2), pred.target_from_cam.isometry());
    at.insert(Key::<Velocity>::new(2), pred.velocity.raw());
    let f = ImuFactor::new(
        Key::new(1),
        Key::new(1),
        Key::new(2),
        Key::new(2),
        Key::new(1),
        &pim,
    )
    .unwrap();
    let r = f.evaluate(&at, None).unwrap();
    eprintln!("IMU residual at the prediction: {:.2e}", r.amax());
    assert!(r.amax() < 1e-12, "{r}");
    assert!(f.evaluate(&v, None).unwrap().amax() > 1e-3);

    // Bad input.
    let empty = Preintegrated::new(
        PreintegrationParams::default(),
        crate::slam::preintegration::ImuBias::zero(),
    )
    .unwrap();
    fn k<V: Variable>(i: u64) -> Key<V> {
        Key::new(i)
    }
    assert!(matches!(
        ImuFactor::new(k(1), k(1), k(2), k(2), k(1), &empty),
        Err(GraphError::InvalidMeasurement(_))
    ));
    assert!(matches!(
        ImuFactor::new(k(1), k(1), k(1), k(2), k(1), &pim),
        Err(GraphError::DuplicateKey(_))
    ));
    assert!(matches!(
        CombinedImuFactor::new(k(1), k(1), k(2), k(2), k(1), k(1), &pim),
        Err(GraphError::DuplicateKey(_))
    ));
    // Zero bias random walk: the combined covariance is singular.
    let mut params = pim.params().clone();
    params.bias_accel_covariance = nalgebra::Matrix3::zeros();
    let mut flat =
        Preintegrated::new(params, crate::slam::preintegration::ImuBias::zero()).unwrap();
    let m = pim.measurements()[0];
    flat.integrate(m.accel, m.gyro, m.dt).unwrap();
    assert!(matches!(
        CombinedImuFactor::new(k(1), k(1), k(2), k(2), k(1), k(2), &flat),
        Err(GraphError::InvalidNoise(_))
    ));
    assert!(ImuFactor::new(k(1), k(1), k(2), k(2), k(1), &flat).is_ok());
    // A missing key and a key of the wrong kind.
    let mut missing = v.clone();
    missing.remove(Key::<Bias>::new(1).raw());
    assert_eq!(
        f.evaluate(&missing, None).unwrap_err(),
        GraphError::UnknownKey(Key::<Bias>::new(1).raw())
    );
}
