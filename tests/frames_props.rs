//! Property tests for `vistir::frames`: group axioms, Exp/Log round trips, Jacobians.
//!
//! Determinism: every property runs through `TestRunner::new(config())`, whose config pins
//! `rng_algorithm = ChaCha` and `rng_seed = RngSeed::Fixed(SEED)` and disables failure
//! persistence, so each run draws the same cases regardless of `PROPTEST_*` environment
//! variables (explicit fields override the env-derived defaults) and writes no
//! regression files. Each property prints its worst observed error to stderr
//! (`cargo test --test frames_props -- --nocapture` shows them); the measured values are
//! recorded next to the tolerances below.

use core::cell::Cell;
use core::f64::consts::{PI, TAU};

use nalgebra as na;
use nalgebra::{DMatrix, DVector, Isometry3, Matrix3, Matrix6, Vector6};
use proptest::prelude::*;
use proptest::test_runner::{Config, RngAlgorithm, RngSeed, TestRunner};
use vistir::frames::lie::*;
use vistir::frames::{Cam, Eci, Frame, Hill, Point3, Pose, Rot3, Target, Vector3};
use vistir::testing::{JacobianBlock, assert_jacobian, jacobian_error, numerical_jacobian};

const SEED: u64 = 0x5649_5354_4952; // "VISTIR"
const CASES: u32 = 384;

// Each tolerance's bracket holds the worst error measured with this seed and case count.
/// Group axioms: a few quaternion products; translations relative to the chain's lever arms. [1.1e-15]
const GROUP_TOL: f64 = 1e-13;
/// Exp/Log round trips: absolute on angles ≤ π, relative (max(1, |ρ|)) on translations. [9.4e-16]
const ROUNDTRIP_TOL: f64 = 1e-13;
/// Central-difference step: truncation ~h²·|f‴|/6 ≈ 1e-11, roundoff ~ε·|f|/h ≈ 1e-11·|f|.
const H: f64 = 1e-5;
/// Jacobians vs. central differences with step H, scored |a−n|/max(1,|n|). [SO(3) 6.1e-11, SE(3) 5.2e-10]
const JAC_TOL: f64 = 1e-8;
/// Exact identities (J⁻¹J = I, J_l = R·J_r, Exp(Ad ξ) = T·Exp(ξ)·T⁻¹): roundoff only. [3.6e-15]
const IDENTITY_TOL: f64 = 1e-13;

fn config() -> Config {
    Config {
        cases: CASES,
        rng_algorithm: RngAlgorithm::ChaCha,
        rng_seed: RngSeed::Fixed(SEED),
        failure_persistence: None,
        ..Config::default()
    }
}

/// Runs `err` over `strategy`, fails if any case exceeds `tol`, reports the worst error.
fn check<S: Strategy>(name: &str, tol: f64, strategy: S, err: impl Fn(S::Value) -> f64) {
    let worst = Cell::new(0.0_f64);
    let mut runner = TestRunner::new(config());
    let result = runner.run(&strategy, |v| {
        let e = err(v);
        worst.set(worst.get().max(e));
        prop_assert!(e <= tol, "{name}: error {e:e} exceeds tol {tol:e}");
        Ok(())
    });
    eprintln!(
        "[measure] {name:<38} worst = {:.2e} (tol {tol:.0e})",
        worst.get()
    );
    if let Err(e) = result {
        panic!("{name}: {e}");
    }
}

// --- strategies ------------------------------------------------------------------------------

fn unit_axis() -> impl Strategy<Value = na::Vector3<f64>> {
    // Uniform on the sphere: z uniform in [-1, 1], azimuth uniform.
    (-1.0..=1.0_f64, 0.0..TAU).prop_map(|(z, az)| {
        let r = (1.0 - z * z).max(0.0).sqrt();
        na::Vector3::new(r * az.cos(), r * az.sin(), z)
    })
}

/// Angles for round trips: exactly 0, tiny, within 1e-6 of π, generic.
fn angle_roundtrip() -> impl Strategy<Value = f64> {
    prop_oneof![Just(0.0), 0.0..1e-6, (PI - 1e-6)..PI, 0.0..PI]
}

/// Angles for differencing: the log stays well-conditioned at θ ≤ π − 1e-3.
fn angle_jacobian() -> impl Strategy<Value = f64> {
    prop_oneof![
        Just(0.0),
        0.0..1e-6,
        (PI - 1e-2)..=(PI - 1e-3),
        0.0..(PI - 1e-3),
    ]
}

fn rotvec(angle: impl Strategy<Value = f64>) -> impl Strategy<Value = na::Vector3<f64>> {
    (unit_axis(), angle).prop_map(|(axis, a)| axis * a)
}

fn vec3(range: f64) -> impl Strategy<Value = na::Vector3<f64>> {
    prop::array::uniform3(-range..range).prop_map(na::Vector3::from)
}

fn twist(angle: impl Strategy<Value = f64>) -> impl Strategy<Value = Vector6<f64>> {
    (rotvec(angle), vec3(10.0)).prop_map(|(phi, rho)| join(&phi, &rho))
}

fn rot<A: Frame, B: Frame>() -> impl Strategy<Value = Rot3<A, B>> {
    rotvec(angle_roundtrip()).prop_map(|phi| Rot3::exp(&phi))
}

fn pose<A: Frame, B: Frame>() -> impl Strategy<Value = Pose<A, B>> {
    (rot::<A, B>(), vec3(100.0)).prop_map(|(r, t)| Pose::new(r, Point3::from_raw(t)))
}

// --- helpers ---------------------------------------------------------------------------------

fn join(phi: &na::Vector3<f64>, rho: &na::Vector3<f64>) -> Vector6<f64> {
    Vector6::new(phi.x, phi.y, phi.z, rho.x, rho.y, rho.z)
}

fn dvec(v: &[f64]) -> DVector<f64> {
    DVector::from_column_slice(v)
}

fn dmat3(m: &Matrix3<f64>) -> DMatrix<f64> {
    DMatrix::from_column_slice(3, 3, m.as_slice())
}

fn dmat6(m: &Matrix6<f64>) -> DMatrix<f64> {
    DMatrix::from_column_slice(6, 6, m.as_slice())
}

fn v3(d: &DVector<f64>) -> na::Vector3<f64> {
    na::Vector3::new(d[0], d[1], d[2])
}

fn v6(d: &DVector<f64>) -> Vector6<f64> {
    Vector6::from_column_slice(d.as_slice())
}

fn mat_err(a: &Matrix3<f64>, b: &Matrix3<f64>) -> f64 {
    (a - b).abs().max()
}

fn rel_err(a: &na::Vector3<f64>, b: &na::Vector3<f64>) -> f64 {
    (a - b).norm() / b.norm().max(1.0)
}

fn iso_err(a: &Isometry3<f64>, b: &Isometry3<f64>) -> f64 {
    let ra = a.rotation.to_rotation_matrix().into_inner();
    let rb = b.rotation.to_rotation_matrix().into_inner();
    mat_err(&ra, &rb).max(rel_err(&a.translation.vector, &b.translation.vector))
}

fn pose_err<A: Frame, B: Frame>(a: &Pose<A, B>, b: &Pose<A, B>) -> f64 {
    iso_err(&a.isometry(), &b.isometry())
}

const SO3_BLOCK: [JacobianBlock<'static>; 1] = [JacobianBlock {
    name: "so3",
    rows: 0..3,
    cols: 0..3,
}];

fn se3_blocks() -> [JacobianBlock<'static>; 4] {
    [
        JacobianBlock::new("rot/rot", 0..3, 0..3),
        JacobianBlock::new("rot/trans", 0..3, 3..6),
        JacobianBlock::new("trans/rot (Q)", 3..6, 0..3),
        JacobianBlock::new("trans/trans", 3..6, 3..6),
    ]
}

/// Checks `analytic` against `f` at δ = 0 through `assert_jacobian`, returning the error.
fn jac_check(
    label: &str,
    f: impl Fn(&DVector<f64>) -> DVector<f64>,
    dim: usize,
    analytic: &DMatrix<f64>,
    blocks: &[JacobianBlock],
) -> f64 {
    let x = DVector::zeros(dim);
    let e = jacobian_error(&f, &x, analytic, blocks, H);
    assert_jacobian(label, &f, &x, analytic, blocks, H, JAC_TOL);
    e
}

// --- typed API ---------------------------------------------------------------------------------

#[test]
fn point_vector_algebra_is_frame_consistent() {
    let a = Point3::<Cam>::new(1.0, 2.0, 3.0);
    let b = Point3::<Cam>::new(-1.0, 0.5, 4.0);
    let d: Vector3<Cam> = a - b;
    assert_eq!(b + d, a);
    assert_eq!(a - d, b);
    assert_eq!(a.to_vector().raw(), a.raw());
    assert!((a.distance(&b) - d.norm()).abs() < 1e-15);
    let mut v = Vector3::<Cam>::new(1.0, 0.0, 0.0);
    v += Vector3::new(0.0, 1.0, 0.0);
    assert_eq!(
        v.cross(&Vector3::new(0.0, 0.0, 1.0)),
        Vector3::new(1.0, -1.0, 0.0)
    );
    assert_eq!(2.0 * v, v * 2.0);
    assert_eq!(-v + v, Vector3::zeros());
    assert!((v.normalize().norm() - 1.0).abs() < 1e-15);
    assert_eq!(format!("{a:?}"), "Point3<Cam>(1.0, 2.0, 3.0)");
}

#[test]
fn pose_translation_is_child_origin_in_parent() {
    let r = Rot3::<Target, Cam>::exp(&na::Vector3::new(0.1, -0.2, 0.3));
    let t = Point3::<Target>::new(1.0, 2.0, 3.0);
    let pose = Pose::new(r, t);
    assert_eq!(pose * Point3::<Cam>::origin(), t);
    let v = Vector3::<Cam>::new(0.0, 0.0, 1.0);
    assert_eq!(pose * v, r * v);
}

#[test]
fn from_matrix_unchecked_recovers_rotation_and_repairs_drift() {
    for phi in [
        na::Vector3::new(0.3, -0.2, 0.1),
        na::Vector3::new(0.0, 0.0, PI),
        na::Vector3::new(1.0, 1.0, 1.0).normalize() * (PI - 1e-9),
    ] {
        let r = Rot3::<Hill, Eci>::exp(&phi);
        let back = Rot3::<Hill, Eci>::from_matrix_unchecked(&r.matrix());
        assert!((back.inverse() * r).angle() < 1e-14, "{phi:?}");
        // A uniformly scaled rotation has R itself as its closest rotation.
        let fixed = Rot3::<Hill, Eci>::from_matrix_unchecked(&(r.matrix() * (1.0 + 1e-9)));
        assert!((fixed.quaternion().norm() - 1.0).abs() < 1e-15);
        assert!((fixed.inverse() * r).angle() < 1e-14, "{phi:?}");
        // A generic drift of 1e-9 moves the projection by at most about as much.
        let drift = Matrix3::new(1.0, -2.0, 0.5, 0.3, 1.0, -1.0, 2.0, 0.1, -0.7) * 1e-9;
        let fixed = Rot3::<Hill, Eci>::from_matrix_unchecked(&(r.matrix() + drift));
        let m = fixed.matrix();
        assert!(mat_err(&(m.transpose() * m), &Matrix3::identity()) < 1e-15);
        assert!((fixed.inverse() * r).angle() < 1e-8, "{phi:?}");
    }
}

// --- group axioms ----------------------------------------------------------------------------

#[test]
fn rot3_group_axioms() {
    let s = (
        rot::<Eci, Hill>(),
        rot::<Hill, Target>(),
        rot::<Target, Cam>(),
        vec3(10.0),
    );
    check("rot3 group axioms", GROUP_TOL, s, |(a, b, c, v)| {
        let assoc = mat_err(&((a * b) * c).matrix(), &(a * (b * c)).matrix());
        let ident = mat_err(&(a * Rot3::<Hill, Hill>::identity()).matrix(), &a.matrix()).max(
            mat_err(&(Rot3::<Eci, Eci>::identity() * a).matrix(), &a.matrix()),
        );
        let inv = mat_err(&(a.inverse() * a).matrix(), &Matrix3::identity())
            .max(mat_err(&(a * a.inverse()).matrix(), &Matrix3::identity()));
        let raw = rel_err(&(a * Vector3::<Hill>::from_raw(v)).raw(), &(a.matrix() * v));
        let ortho = mat_err(&(a.matrix().transpose() * a.matrix()), &Matrix3::identity());
        assoc.max(ident).max(inv).max(raw).max(ortho)
    });
}

#[test]
fn pose_group_axioms() {
    let s = (
        pose::<Eci, Hill>(),
        pose::<Hill, Target>(),
        pose::<Target, Cam>(),
        vec3(100.0),
    );
    check("pose group axioms", GROUP_TOL, s, |(a, b, c, p)| {
        // Roundoff in translations scales with every lever arm in the chain, not with the
        // (possibly tiny) result, so translation errors are divided by that common scale.
        let scale = 1.0
            + a.translation().raw().norm()
            + b.translation().raw().norm()
            + c.translation().raw().norm()
            + p.norm();
        let e = |x: &Isometry3<f64>, y: &Isometry3<f64>| {
            let rx = x.rotation.to_rotation_matrix().into_inner();
            let ry = y.rotation.to_rotation_matrix().into_inner();
            let dt = (x.translation.vector - y.translation.vector).norm();
            mat_err(&rx, &ry).max(dt / scale)
        };
        let ev = |x: &na::Vector3<f64>, y: &na::Vector3<f64>| (x - y).norm() / scale;
        let assoc = e(&((a * b) * c).isometry(), &(a * (b * c)).isometry());
        let ident = e(
            &(a * Pose::<Hill, Hill>::identity()).isometry(),
            &a.isometry(),
        )
        .max(e(
            &(Pose::<Eci, Eci>::identity() * a).isometry(),
            &a.isometry(),
        ));
        let inv = e(&(a.inverse() * a).isometry(), &Isometry3::identity())
            .max(e(&(a * a.inverse()).isometry(), &Isometry3::identity()));
        // Composition acting on points/vectors matches the raw matrix math.
        let pc = Point3::<Cam>::from_raw(p);
        let (r, t) = (c.rotation().matrix(), c.translation().raw());
        let point = ev(&(c * pc).raw(), &(r * p + t));
        let chain = ev(&((a * b * c) * pc).raw(), &(a * (b * (c * pc))).raw());
        let vector = ev(&(c * Vector3::<Cam>::from_raw(p)).raw(), &(r * p));
        let inverse_point = ev(&(c.inverse() * (c * pc)).raw(), &p);
        let translation = ev(&(c * Point3::<Cam>::origin()).raw(), &t);
        [
            assoc,
            ident,
            inv,
            point,
            chain,
            vector,
            inverse_point,
            translation,
        ]
        .into_iter()
        .fold(0.0, f64::max)
    });
}

// --- round trips -----------------------------------------------------------------------------

#[test]
fn so3_log_of_exp() {
    check(
        "so3 log(exp(phi)) = phi",
        ROUNDTRIP_TOL,
        rotvec(angle_roundtrip()),
        |phi| (so3_log(&so3_exp(&phi)) - phi).norm(),
    );
}

#[test]
fn so3_exp_of_log() {
    // Angles straddling π exercise the wrap to the w ≥ 0 representative.
    let angle = prop_oneof![angle_roundtrip(), (PI - 1e-6)..(PI + 1e-6), PI..TAU];
    check("so3 exp(log(R)) = R", ROUNDTRIP_TOL, rotvec(angle), |phi| {
        let r = Rot3::<Hill, Cam>::exp(&phi);
        let back = Rot3::<Hill, Cam>::exp(&r.log());
        let angle_ok = (r.log().norm() - r.angle()).abs();
        mat_err(&back.matrix(), &r.matrix()).max(angle_ok)
    });
}

#[test]
fn se3_log_of_exp() {
    check(
        "se3 log(exp(xi)) = xi",
        ROUNDTRIP_TOL,
        twist(angle_roundtrip()),
        |xi| {
            let back = se3_log(&se3_exp(&xi));
            let (phi, rho) = (xi.fixed_rows::<3>(0), xi.fixed_rows::<3>(3));
            let e_phi = (back.fixed_rows::<3>(0) - phi).norm();
            let e_rho = (back.fixed_rows::<3>(3) - rho).norm() / rho.norm().max(1.0);
            e_phi.max(e_rho)
        },
    );
}

#[test]
fn se3_exp_of_log() {
    check(
        "se3 exp(log(T)) = T",
        ROUNDTRIP_TOL,
        pose::<Target, Cam>(),
        |t| {
            let back = Pose::<Target, Cam>::exp(&t.log());
            pose_err(&back, &t)
        },
    );
}

// --- SO(3) Jacobians -------------------------------------------------------------------------

#[test]
fn so3_right_jacobian_matches_differences() {
    check(
        "so3 J_r vs differences",
        JAC_TOL,
        rotvec(angle_jacobian()),
        |phi| {
            let r_inv = so3_exp(&phi).inverse();
            let f = |d: &DVector<f64>| dvec(so3_log(&(r_inv * so3_exp(&(phi + v3(d))))).as_slice());
            jac_check(
                "so3 J_r",
                f,
                3,
                &dmat3(&so3_right_jacobian(&phi)),
                &SO3_BLOCK,
            )
        },
    );
}

#[test]
fn so3_left_jacobian_matches_differences() {
    check(
        "so3 J_l vs differences",
        JAC_TOL,
        rotvec(angle_jacobian()),
        |phi| {
            let r_inv = so3_exp(&phi).inverse();
            let f = |d: &DVector<f64>| dvec(so3_log(&(so3_exp(&(phi + v3(d))) * r_inv)).as_slice());
            jac_check(
                "so3 J_l",
                f,
                3,
                &dmat3(&so3_left_jacobian(&phi)),
                &SO3_BLOCK,
            )
        },
    );
}

#[test]
fn so3_inverse_jacobians_match_differences() {
    // d/dδ Log(Exp(φ)·Exp(δ)) = J_r⁻¹(φ) and d/dδ Log(Exp(δ)·Exp(φ)) = J_l⁻¹(φ) at δ = 0.
    check(
        "so3 J_r^-1, J_l^-1 vs differences",
        JAC_TOL,
        rotvec(angle_jacobian()),
        |phi| {
            let r = so3_exp(&phi);
            let fr = |d: &DVector<f64>| dvec(so3_log(&(r * so3_exp(&v3(d)))).as_slice());
            let fl = |d: &DVector<f64>| dvec(so3_log(&(so3_exp(&v3(d)) * r)).as_slice());
            let er = jac_check(
                "so3 J_r^-1",
                fr,
                3,
                &dmat3(&so3_right_jacobian_inv(&phi)),
                &SO3_BLOCK,
            );
            let el = jac_check(
                "so3 J_l^-1",
                fl,
                3,
                &dmat3(&so3_left_jacobian_inv(&phi)),
                &SO3_BLOCK,
            );
            er.max(el)
        },
    );
}

#[test]
fn so3_jacobian_inverses_are_inverses() {
    check(
        "so3 J^-1 J = I",
        IDENTITY_TOL,
        rotvec(angle_jacobian()),
        |phi| {
            let i = Matrix3::identity();
            let er = mat_err(
                &(so3_right_jacobian_inv(&phi) * so3_right_jacobian(&phi)),
                &i,
            );
            let el = mat_err(&(so3_left_jacobian_inv(&phi) * so3_left_jacobian(&phi)), &i);
            // J_l(φ) = R(φ) J_r(φ) ties the two conventions together.
            let r = so3_exp(&phi).to_rotation_matrix().into_inner();
            let tie = mat_err(&so3_left_jacobian(&phi), &(r * so3_right_jacobian(&phi)));
            er.max(el).max(tie)
        },
    );
}

// --- SE(3) Jacobians and adjoint -------------------------------------------------------------

#[test]
fn se3_right_jacobian_matches_differences() {
    check(
        "se3 J_r vs differences",
        JAC_TOL,
        twist(angle_jacobian()),
        |xi| {
            let t_inv = se3_exp(&xi).inverse();
            let f = |d: &DVector<f64>| dvec(se3_log(&(t_inv * se3_exp(&(xi + v6(d))))).as_slice());
            jac_check(
                "se3 J_r",
                f,
                6,
                &dmat6(&se3_right_jacobian(&xi)),
                &se3_blocks(),
            )
        },
    );
}

#[test]
fn se3_left_jacobian_matches_differences() {
    check(
        "se3 J_l vs differences",
        JAC_TOL,
        twist(angle_jacobian()),
        |xi| {
            let t_inv = se3_exp(&xi).inverse();
            let f = |d: &DVector<f64>| dvec(se3_log(&(se3_exp(&(xi + v6(d))) * t_inv)).as_slice());
            jac_check(
                "se3 J_l",
                f,
                6,
                &dmat6(&se3_left_jacobian(&xi)),
                &se3_blocks(),
            )
        },
    );
}

#[test]
fn se3_inverse_jacobians_match_differences() {
    check(
        "se3 J_r^-1, J_l^-1 vs differences",
        JAC_TOL,
        twist(angle_jacobian()),
        |xi| {
            let t = se3_exp(&xi);
            let fr = |d: &DVector<f64>| dvec(se3_log(&(t * se3_exp(&v6(d)))).as_slice());
            let fl = |d: &DVector<f64>| dvec(se3_log(&(se3_exp(&v6(d)) * t)).as_slice());
            let b = se3_blocks();
            let er = jac_check(
                "se3 J_r^-1",
                fr,
                6,
                &dmat6(&se3_right_jacobian_inv(&xi)),
                &b,
            );
            let el = jac_check("se3 J_l^-1", fl, 6, &dmat6(&se3_left_jacobian_inv(&xi)), &b);
            er.max(el)
        },
    );
}

#[test]
fn se3_adjoint_identities() {
    let s = (twist(angle_roundtrip()), twist(angle_jacobian()));
    check("se3 adjoint identities", IDENTITY_TOL, s, |(tau, xi)| {
        let t = se3_exp(&tau);
        let ad = se3_adjoint(&t);
        // Exp(Ad_T ξ) = T·Exp(ξ)·T⁻¹
        let conj = iso_err(&se3_exp(&(ad * xi)), &(t * se3_exp(&xi) * t.inverse()));
        // J_l(ξ) = Ad_{Exp ξ}·J_r(ξ), scaled by the Jacobian's size.
        let jl = se3_left_jacobian(&xi);
        let tie = (jl - se3_adjoint(&se3_exp(&xi)) * se3_right_jacobian(&xi))
            .abs()
            .max()
            / jl.abs().max().max(1.0);
        let inv = (se3_left_jacobian_inv(&xi) * jl - Matrix6::identity())
            .abs()
            .max();
        conj.max(tie).max(inv)
    });
}

#[test]
fn se3_adjoint_matches_differences() {
    // The adjoint is also the Jacobian of ξ ↦ Log(T·Exp(ξ)·T⁻¹) at ξ = 0.
    check(
        "se3 adjoint vs differences",
        JAC_TOL,
        twist(angle_roundtrip()),
        |tau| {
            let t = se3_exp(&tau);
            let f =
                |d: &DVector<f64>| dvec(se3_log(&(t * se3_exp(&v6(d)) * t.inverse())).as_slice());
            jac_check("se3 Ad", f, 6, &dmat6(&se3_adjoint(&t)), &se3_blocks())
        },
    );
}

// --- the checker itself ----------------------------------------------------------------------

/// f(x) = [2x₀ + x₁; x₀x₁] at x = (1.5, −0.5).
fn two_block_f(x: &DVector<f64>) -> DVector<f64> {
    dvec(&[2.0 * x[0] + x[1], x[0] * x[1]])
}

/// Row 0 is right ([2, 1]); row 1 should be [x₁, x₀] = [−0.5, 1.5] but claims [−0.5, 1.0].
fn two_block_case() -> (DVector<f64>, DMatrix<f64>) {
    let x = dvec(&[1.5, -0.5]);
    let analytic = DMatrix::from_row_slice(2, 2, &[2.0, 1.0, -0.5, 1.0]);
    (x, analytic)
}

const TWO_BLOCKS: [JacobianBlock<'static>; 2] = [
    JacobianBlock {
        name: "good block",
        rows: 0..1,
        cols: 0..2,
    },
    JacobianBlock {
        name: "wrong block",
        rows: 1..2,
        cols: 0..2,
    },
];

#[test]
#[should_panic(expected = "wrong block")]
fn assert_jacobian_names_failing_block() {
    let (x, analytic) = two_block_case();
    assert_jacobian(
        "deliberately wrong",
        two_block_f,
        &x,
        &analytic,
        &TWO_BLOCKS,
        H,
        JAC_TOL,
    );
}

#[test]
fn assert_jacobian_message_pinpoints_entry() {
    let (x, analytic) = two_block_case();
    let msg = std::panic::catch_unwind(|| {
        assert_jacobian(
            "deliberately wrong",
            two_block_f,
            &x,
            &analytic,
            &TWO_BLOCKS,
            H,
            JAC_TOL,
        )
    })
    .expect_err("must panic")
    .downcast::<String>()
    .expect("formatted message");
    assert!(msg.contains("deliberately wrong"), "{msg}");
    assert!(
        msg.contains("wrong block") && !msg.contains("good block"),
        "{msg}"
    );
    assert!(msg.contains("(row 1, col 1)"), "{msg}");
    assert!(
        msg.contains("analytic = +1.0") && msg.contains("numeric = +1.5"),
        "{msg}"
    );
    assert!(msg.contains(&format!("tol = {JAC_TOL:e}")), "{msg}");
    // The good block alone passes.
    let n = numerical_jacobian(two_block_f, &x, H);
    assert!((n[(0, 0)] - 2.0).abs() < 1e-9 && (n[(0, 1)] - 1.0).abs() < 1e-9);
    assert_jacobian(
        "good only",
        two_block_f,
        &x,
        &analytic,
        &TWO_BLOCKS[..1],
        H,
        JAC_TOL,
    );
}
