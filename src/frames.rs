//! Typed reference frames, points, free vectors, rotations and rigid poses.
//!
//! # Conventions
//!
//! * **Frames** are zero-sized marker types ([`Eci`], [`Hill`], [`Target`], [`Cam`], [`Imu`]).
//!   - `Hill`: x radial (away from the central body), y along-track, z orbit normal.
//!   - `Cam`: OpenCV optical frame (z forward along the boresight, x right, y down in the image).
//!   - `Imu`: coincides with `Cam` unless a scenario specifies an extrinsic.
//! * **Points vs. vectors.** [`Point3<F>`] is a position in `F` and transforms with rotation
//!   *and* translation; [`Vector3<F>`] is a free vector (direction, velocity, acceleration,
//!   angular rate) and transforms with rotation only. Points cannot be added or scaled.
//! * **Naming.** `Rot3<To, From>` is `R_to_from` and `Pose<To, From>` is `T_to_from`: they map
//!   quantities expressed in `From` into `To`, so `target_from_cam: Pose<Target, Cam>` takes a
//!   camera-frame point to the target frame. Composition only type-checks when the inner frames
//!   agree: `Pose<A, B> * Pose<B, C> -> Pose<A, C>`.
//! * **Translation** of `Pose<To, From>` is the origin of `From` expressed in `To`.
//! * **Tangent spaces.** SO(3) tangent vectors are rotation vectors φ (axis · angle, radians).
//!   SE(3) tangent vectors are ordered as in GTSAM: ξ = [φ; ρ] (rotation first, then
//!   translation), with `Exp(ξ) = (Exp(φ), J_l(φ) ρ)`.
//! * **Jacobians.** Right Jacobian: `Exp(ξ + δ) ≈ Exp(ξ) · Exp(J_r(ξ) δ)`; left Jacobian:
//!   `Exp(ξ + δ) ≈ Exp(J_l(ξ) δ) · Exp(ξ)`; and `J_r(ξ) = J_l(−ξ)`. Perturbations of a pose are
//!   therefore right-multiplied ("body-frame") when the right Jacobian is used.
//! * **Quaternions** are Hamilton (nalgebra), `R = R(q) = R(−q)`; `Log` always picks the
//!   representative with `w ≥ 0`, so the returned angle is in `[0, π]`.
//!
//! # Sources for the closed forms
//!
//! * T. D. Barfoot, *State Estimation for Robotics* (Cambridge, 2017; 2nd ed. 2024), chapter
//!   on matrix Lie groups: SO(3)/SE(3) exponentials, left Jacobians and the `Q(φ, ρ)` block
//!   of the SE(3) left Jacobian (also in Barfoot & Furgale, "Associating Uncertainty With
//!   Three-Dimensional Poses for Use in Estimation Problems", IEEE T-RO 2014). Barfoot orders
//!   ξ as [ρ; φ]; here the blocks are permuted to [φ; ρ].
//! * J. Solà, J. Deray, D. Atchuthan, *A micro Lie theory for state estimation in robotics*
//!   (arXiv:1812.01537): right/left Jacobians of SO(3) and their inverses (appendix on SO(3)),
//!   and the adjoint of SE(3) (appendix on SE(3), again with the opposite tangent ordering).
//! * C. Forster, L. Carlone, F. Dellaert, D. Scaramuzza, *On-Manifold Preintegration for
//!   Real-Time Visual-Inertial Odometry*, IEEE T-RO 2017, §III: the right-Jacobian convention
//!   `Exp(φ + δφ) ≈ Exp(φ) Exp(J_r(φ) δφ)` and `J_r⁻¹`, which IMU preintegration relies on.
//! * The small-angle series follow from the Taylor expansions of the closed forms; the
//!   orthonormalisation in [`Rot3::from_matrix_unchecked`] is Newton's polar iteration
//!   (N. J. Higham, "Computing the polar decomposition", SIAM J. Sci. Stat. Comput. 1986).
//!
//! # Examples
//!
//! A chain of poses composes only when adjacent frames match:
//!
//! ```
//! use vistir::frames::{Cam, Eci, Hill, Point3, Pose, Rot3, Target};
//!
//! let eci_from_hill = Pose::<Eci, Hill>::new(
//!     Rot3::exp(&nalgebra::Vector3::new(0.0, 0.0, 0.3)),
//!     Point3::new(7.0e6, 0.0, 0.0),
//! );
//! let hill_from_target = Pose::<Hill, Target>::new(Rot3::identity(), Point3::new(0.0, 50.0, 0.0));
//! let target_from_cam = Pose::<Target, Cam>::new(Rot3::identity(), Point3::new(0.0, 0.0, -10.0));
//!
//! let eci_from_cam: Pose<Eci, Cam> = eci_from_hill * hill_from_target * target_from_cam;
//! let boresight_tip: Point3<Eci> = eci_from_cam * Point3::<Cam>::new(0.0, 0.0, 1.0);
//! let expected = eci_from_hill * (hill_from_target * Point3::<Target>::new(0.0, 0.0, -9.0));
//! assert!(boresight_tip.distance(&expected) < 1e-6);
//! ```
//!
//! Composing poses whose frames do not chain is a compile error:
//!
//! ```compile_fail,E0277
//! use vistir::frames::{Cam, Eci, Hill, Pose, Target};
//!
//! let target_from_cam = Pose::<Target, Cam>::identity();
//! let hill_from_eci = Pose::<Hill, Eci>::identity();
//! let _ = target_from_cam * hill_from_eci; // Cam != Hill
//! ```
//!
//! Points cannot be added (only `Point3 + Vector3` or `Point3 - Point3` make sense):
//!
//! ```compile_fail,E0308
//! use vistir::frames::{Cam, Point3};
//!
//! let a = Point3::<Cam>::new(1.0, 0.0, 0.0);
//! let b = Point3::<Cam>::new(0.0, 1.0, 0.0);
//! let _ = a + b;
//! ```

use core::fmt;
use core::marker::PhantomData;
use core::ops::{Add, AddAssign, Div, Mul, Neg, Sub, SubAssign};

use nalgebra as na;

/// A reference frame marker. `NAME` is used in `Debug` output and diagnostics.
pub trait Frame:
    'static + Copy + Clone + Default + core::fmt::Debug + PartialEq + Send + Sync
{
    const NAME: &'static str;
}

macro_rules! frame {
    ($(#[$doc:meta])* $name:ident) => {
        $(#[$doc])*
        #[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
        pub struct $name;
        impl Frame for $name {
            const NAME: &'static str = stringify!($name);
        }
    };
}

frame!(
    /// Earth-centred inertial frame.
    Eci
);
frame!(
    /// Hill (RSW/LVLH) frame of the target orbit: x radial out, y along-track, z orbit normal.
    Hill
);
frame!(
    /// Body frame of the target satellite.
    Target
);
frame!(
    /// Camera optical frame, OpenCV convention: z forward, x right, y down.
    Cam
);
frame!(
    /// IMU body frame; equal to `Cam` unless a scenario states an extrinsic.
    Imu
);

// ---------------------------------------------------------------------------------------------
// Points and free vectors
// ---------------------------------------------------------------------------------------------

/// A position expressed in frame `F`.
#[derive(Clone, Copy, PartialEq)]
pub struct Point3<F: Frame> {
    p: na::Vector3<f64>,
    // `fn() -> F` keeps the marker Send/Sync and variance-neutral without owning an `F`.
    _frame: PhantomData<fn() -> F>,
}

/// A free vector (direction, velocity, acceleration, angular rate) expressed in frame `F`.
#[derive(Clone, Copy, PartialEq)]
pub struct Vector3<F: Frame> {
    v: na::Vector3<f64>,
    _frame: PhantomData<fn() -> F>,
}

/// Accessors and `Debug` shared by the two coordinate triples.
macro_rules! xyz_common {
    ($ty:ident, $field:ident) => {
        impl<F: Frame> $ty<F> {
            pub fn new(x: f64, y: f64, z: f64) -> Self {
                Self::from_raw(na::Vector3::new(x, y, z))
            }
            pub fn from_raw($field: na::Vector3<f64>) -> Self {
                let _frame = PhantomData;
                Self { $field, _frame }
            }
            pub fn raw(&self) -> na::Vector3<f64> {
                self.$field
            }
            pub fn x(&self) -> f64 {
                self.$field.x
            }
            pub fn y(&self) -> f64 {
                self.$field.y
            }
            pub fn z(&self) -> f64 {
                self.$field.z
            }
        }
        impl<F: Frame> fmt::Debug for $ty<F> {
            fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
                let c = self.$field;
                let name = stringify!($ty);
                write!(f, "{name}<{}>({:?}, {:?}, {:?})", F::NAME, c.x, c.y, c.z)
            }
        }
    };
}
xyz_common!(Point3, p);
xyz_common!(Vector3, v);

impl<F: Frame> Point3<F> {
    pub fn origin() -> Self {
        Self::from_raw(na::Vector3::zeros())
    }
    /// Position vector from the origin of `F` to this point.
    pub fn to_vector(&self) -> Vector3<F> {
        Vector3::from_raw(self.p)
    }
    pub fn distance(&self, other: &Self) -> f64 {
        (self.p - other.p).norm()
    }
}

impl<F: Frame> Vector3<F> {
    pub fn zeros() -> Self {
        Self::from_raw(na::Vector3::zeros())
    }
    pub fn norm(&self) -> f64 {
        self.v.norm()
    }
    pub fn dot(&self, other: &Self) -> f64 {
        self.v.dot(&other.v)
    }
    pub fn cross(&self, other: &Self) -> Self {
        Self::from_raw(self.v.cross(&other.v))
    }
    /// Unit vector along `self`; a zero vector yields NaNs, as in nalgebra.
    pub fn normalize(&self) -> Self {
        Self::from_raw(self.v.normalize())
    }
}

impl<F: Frame> Sub for Point3<F> {
    type Output = Vector3<F>;
    fn sub(self, rhs: Self) -> Vector3<F> {
        Vector3::from_raw(self.p - rhs.p)
    }
}

impl<F: Frame> Add<Vector3<F>> for Point3<F> {
    type Output = Self;
    fn add(self, rhs: Vector3<F>) -> Self {
        Self::from_raw(self.p + rhs.v)
    }
}

impl<F: Frame> Sub<Vector3<F>> for Point3<F> {
    type Output = Self;
    fn sub(self, rhs: Vector3<F>) -> Self {
        Self::from_raw(self.p - rhs.v)
    }
}

impl<F: Frame> Add for Vector3<F> {
    type Output = Self;
    fn add(self, rhs: Self) -> Self {
        Self::from_raw(self.v + rhs.v)
    }
}

impl<F: Frame> Sub for Vector3<F> {
    type Output = Self;
    fn sub(self, rhs: Self) -> Self {
        Self::from_raw(self.v - rhs.v)
    }
}

impl<F: Frame> Neg for Vector3<F> {
    type Output = Self;
    fn neg(self) -> Self {
        Self::from_raw(-self.v)
    }
}

impl<F: Frame> AddAssign for Vector3<F> {
    fn add_assign(&mut self, rhs: Self) {
        self.v += rhs.v;
    }
}

impl<F: Frame> SubAssign for Vector3<F> {
    fn sub_assign(&mut self, rhs: Self) {
        self.v -= rhs.v;
    }
}

impl<F: Frame> Mul<f64> for Vector3<F> {
    type Output = Self;
    fn mul(self, s: f64) -> Self {
        Self::from_raw(self.v * s)
    }
}

impl<F: Frame> Mul<Vector3<F>> for f64 {
    type Output = Vector3<F>;
    fn mul(self, v: Vector3<F>) -> Vector3<F> {
        v * self
    }
}

impl<F: Frame> Div<f64> for Vector3<F> {
    type Output = Self;
    fn div(self, s: f64) -> Self {
        Self::from_raw(self.v / s)
    }
}

// ---------------------------------------------------------------------------------------------
// Rotations
// ---------------------------------------------------------------------------------------------

/// Rotation `R_to_from`: maps vectors expressed in `From` into `To`.
#[derive(Clone, Copy, PartialEq)]
pub struct Rot3<To: Frame, From: Frame> {
    q: na::UnitQuaternion<f64>,
    _frames: PhantomData<fn() -> (To, From)>,
}

impl<To: Frame, From: Frame> Rot3<To, From> {
    pub fn identity() -> Self {
        Self::from_quaternion(na::UnitQuaternion::identity())
    }
    pub fn from_quaternion(q: na::UnitQuaternion<f64>) -> Self {
        Self {
            q,
            _frames: PhantomData,
        }
    }
    /// Builds the rotation from a matrix the caller promises is (nearly) orthonormal with
    /// det = +1, projecting it onto the closest rotation (the orthogonal polar factor).
    pub fn from_matrix_unchecked(m: &na::Matrix3<f64>) -> Self {
        // Newton's polar iteration X <- (X + X^-T)/2 converges quadratically (Higham 1986):
        // a drift of 1e-3 is below 1e-16 after three steps. Converting the drifted matrix
        // directly would only be first-order accurate in the drift.
        let mut x = *m;
        for _ in 0..3 {
            match x.try_inverse() {
                Some(inv) => x = 0.5 * (x + inv.transpose()),
                None => break,
            }
        }
        // Shepperd's branch selection (inside nalgebra) stays accurate near π.
        let rot = na::Rotation3::from_matrix_unchecked(x);
        let q = na::UnitQuaternion::from_rotation_matrix(&rot).into_inner();
        Self::from_quaternion(na::UnitQuaternion::new_normalize(q))
    }
    pub fn quaternion(&self) -> na::UnitQuaternion<f64> {
        self.q
    }
    pub fn matrix(&self) -> na::Matrix3<f64> {
        self.q.to_rotation_matrix().into_inner()
    }
    pub fn inverse(&self) -> Rot3<From, To> {
        Rot3::from_quaternion(self.q.inverse())
    }
    /// `Exp` of a rotation vector expressed in `To` (equivalently in `From`: the axis is fixed).
    pub fn exp(phi: &na::Vector3<f64>) -> Self {
        Self::from_quaternion(lie::so3_exp(phi))
    }
    /// Rotation vector with angle in `[0, π]`.
    pub fn log(&self) -> na::Vector3<f64> {
        lie::so3_log(&self.q)
    }
    /// Rotation angle in `[0, π]`.
    pub fn angle(&self) -> f64 {
        let (w, v) = (self.q.w, self.q.imag());
        2.0 * v.norm().atan2(w.abs())
    }
}

impl<To: Frame, From: Frame> fmt::Debug for Rot3<To, From> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let q = self.q;
        write!(
            f,
            "Rot3<{}, {}>(w: {:?}, x: {:?}, y: {:?}, z: {:?})",
            To::NAME,
            From::NAME,
            q.w,
            q.i,
            q.j,
            q.k
        )
    }
}

impl<A: Frame, B: Frame, C: Frame> Mul<Rot3<B, C>> for Rot3<A, B> {
    type Output = Rot3<A, C>;
    fn mul(self, rhs: Rot3<B, C>) -> Rot3<A, C> {
        Rot3::from_quaternion(self.q * rhs.q)
    }
}

impl<To: Frame, From: Frame> Mul<Vector3<From>> for Rot3<To, From> {
    type Output = Vector3<To>;
    fn mul(self, rhs: Vector3<From>) -> Vector3<To> {
        Vector3::from_raw(self.q * rhs.v)
    }
}

// ---------------------------------------------------------------------------------------------
// Poses
// ---------------------------------------------------------------------------------------------

/// Rigid transform `T_to_from`: maps points expressed in `From` into `To`.
#[derive(Clone, Copy, PartialEq)]
pub struct Pose<To: Frame, From: Frame> {
    iso: na::Isometry3<f64>,
    _frames: PhantomData<fn() -> (To, From)>,
}

impl<To: Frame, From: Frame> Pose<To, From> {
    pub fn identity() -> Self {
        Self::from_isometry_unchecked(na::Isometry3::identity())
    }
    /// `translation` is the origin of `From` expressed in `To`.
    pub fn new(rotation: Rot3<To, From>, translation: Point3<To>) -> Self {
        Self::from_isometry_unchecked(na::Isometry3::from_parts(
            na::Translation3::from(translation.p),
            rotation.q,
        ))
    }
    /// Wraps a raw isometry; the caller vouches that it really is `T_to_from`.
    pub fn from_isometry_unchecked(iso: na::Isometry3<f64>) -> Self {
        Self {
            iso,
            _frames: PhantomData,
        }
    }
    pub fn isometry(&self) -> na::Isometry3<f64> {
        self.iso
    }
    pub fn rotation(&self) -> Rot3<To, From> {
        Rot3::from_quaternion(self.iso.rotation)
    }
    pub fn translation(&self) -> Point3<To> {
        Point3::from_raw(self.iso.translation.vector)
    }
    pub fn inverse(&self) -> Pose<From, To> {
        Pose::from_isometry_unchecked(self.iso.inverse())
    }
    /// SE(3) exponential of ξ = [φ; ρ].
    pub fn exp(xi: &na::Vector6<f64>) -> Self {
        Self::from_isometry_unchecked(lie::se3_exp(xi))
    }
    /// SE(3) logarithm, ξ = [φ; ρ] with |φ| ≤ π.
    pub fn log(&self) -> na::Vector6<f64> {
        lie::se3_log(&self.iso)
    }
}

impl<To: Frame, From: Frame> fmt::Debug for Pose<To, From> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let (q, t) = (self.iso.rotation, self.iso.translation.vector);
        write!(
            f,
            "Pose<{}, {}>(q: [w: {:?}, x: {:?}, y: {:?}, z: {:?}], t: [{:?}, {:?}, {:?}])",
            To::NAME,
            From::NAME,
            q.w,
            q.i,
            q.j,
            q.k,
            t.x,
            t.y,
            t.z
        )
    }
}

impl<A: Frame, B: Frame, C: Frame> Mul<Pose<B, C>> for Pose<A, B> {
    type Output = Pose<A, C>;
    fn mul(self, rhs: Pose<B, C>) -> Pose<A, C> {
        Pose::from_isometry_unchecked(self.iso * rhs.iso)
    }
}

impl<To: Frame, From: Frame> Mul<Point3<From>> for Pose<To, From> {
    type Output = Point3<To>;
    fn mul(self, rhs: Point3<From>) -> Point3<To> {
        Point3::from_raw(self.iso.rotation * rhs.p + self.iso.translation.vector)
    }
}

/// Free vectors ignore the translation.
impl<To: Frame, From: Frame> Mul<Vector3<From>> for Pose<To, From> {
    type Output = Vector3<To>;
    fn mul(self, rhs: Vector3<From>) -> Vector3<To> {
        Vector3::from_raw(self.iso.rotation * rhs.v)
    }
}

// ---------------------------------------------------------------------------------------------
// Lie kernels
// ---------------------------------------------------------------------------------------------

/// Untyped SO(3)/SE(3) kernels on nalgebra types.
///
/// # Small-angle handling
///
/// Each coefficient below is a function of θ = |φ| that is analytic at 0, but whose closed
/// form is 0/0 at θ = 0 or loses relative precision through cancellation as θ → 0.
///
/// * `sin(x)/x`-type coefficients (in `Exp`, `Log`, and `(1 − cos θ)/θ²` evaluated as
///   `½·sinc²(θ/2)`) do not cancel; three-term series (`1 − x²/6 + x⁴/120`, and
///   `2·atan(n/w)/n ≈ (2/w)(1 − r²/3 + r⁴/5)` with r = n/w in `Log`) are used below
///   [`SINC_SERIES_BELOW`](lie::SINC_SERIES_BELOW) = 1e-4 only to avoid 0/0 (first omitted terms < 2e-25).
/// * Cancelling coefficients — `(θ − sin θ)/θ³`, `1/θ² − cot(θ/2)/(2θ)`, and Barfoot's two
///   higher-order `Q` coefficients — lose about `c·ε/θ^k` relative (k = 2 or 4, c up to ~90)
///   in closed form, so they use their Taylor series (12 terms, alternating, factorial
///   decay: remainder < 1e-16 relative at the switch) below [`CANCEL_SERIES_BELOW`](lie::CANCEL_SERIES_BELOW) = 2 rad,
///   where the closed forms are back to ≲ 1e-15 relative. Both branches were compared
///   against 150-digit mpmath references at 650 angles in [0, 3.2]: worst relative error 8.8e-16 (see the
///   unit tests for the continuity check at the switch). A small switch (e.g. 1e-3) would be
///   wrong for `Q`: its coefficients multiply lower powers of φ than their 1/θ⁴
///   denominators, leaving O(ε/θ²) absolute error in the Jacobian.
pub mod lie {
    use nalgebra::{Isometry3, Matrix3, Matrix6, Translation3, UnitQuaternion, Vector3, Vector6};

    /// Below this |x| the `sin(x)/x`-type coefficients use their Taylor series.
    pub const SINC_SERIES_BELOW: f64 = 1e-4;
    /// Below this θ the cancelling coefficients use their Taylor series.
    pub const CANCEL_SERIES_BELOW: f64 = 2.0;
    /// Terms kept in those series; the 13th term is < 1e-16 relative at θ = 2.
    const SERIES_TERMS: usize = 12;

    /// `sin(x)/x`.
    fn sinc(x: f64) -> f64 {
        if x.abs() < SINC_SERIES_BELOW {
            let x2 = x * x;
            1.0 - x2 / 6.0 * (1.0 - x2 / 20.0)
        } else {
            x.sin() / x
        }
    }

    /// `(1 − cos θ)/θ²`; the half-angle form avoids the cancellation in `1 − cos θ`.
    pub(crate) fn coef_b(theta: f64) -> f64 {
        let s = sinc(0.5 * theta);
        0.5 * s * s
    }

    /// Sums `t_0 + … + t_{n−1}` with `t_0 = first`, `t_{k+1} = t_k · ratio(k)`.
    fn series(first: f64, ratio: impl Fn(f64) -> f64) -> f64 {
        let mut terms = [0.0; SERIES_TERMS];
        let mut term = first;
        for (k, slot) in terms.iter_mut().enumerate() {
            *slot = term;
            term *= ratio(k as f64);
        }
        // Smallest terms first, so the tail's rounding does not reach the leading digits.
        terms.iter().rev().sum()
    }

    /// `(θ − sin θ)/θ³ = Σ (−1)^k θ^{2k}/(2k+3)!`.
    pub(crate) fn coef_c(theta: f64) -> f64 {
        let t2 = theta * theta;
        if theta < CANCEL_SERIES_BELOW {
            series(1.0 / 6.0, |k| -t2 / ((2.0 * k + 4.0) * (2.0 * k + 5.0)))
        } else {
            (theta - theta.sin()) / (t2 * theta)
        }
    }

    /// `1/θ² − (1 + cos θ)/(2θ sin θ) = 1/θ² − cot(θ/2)/(2θ)`.
    ///
    /// With x = θ/2 this is `(sin x − x cos x)/(θ² sin x) = S(x)/(4·sinc x)`, where
    /// `S(x) = (sin x − x cos x)/x³ = Σ (−1)^k (2k+2) x^{2k}/(2k+3)!` has factorial decay
    /// (the direct Bernoulli series only converges like (θ/2π)^{2n}).
    pub(crate) fn coef_d(theta: f64) -> f64 {
        let x = 0.5 * theta;
        if theta < CANCEL_SERIES_BELOW {
            let x2 = x * x;
            let s = series(1.0 / 3.0, |k| -x2 / ((2.0 * k + 2.0) * (2.0 * k + 5.0)));
            s / (4.0 * sinc(x))
        } else {
            1.0 / (theta * theta) - x.cos() / (2.0 * theta * x.sin())
        }
    }

    /// `(θ² + 2 cos θ − 2)/(2θ⁴) = Σ (−1)^k θ^{2k}/(2k+4)!`.
    pub(crate) fn coef_q2(theta: f64) -> f64 {
        let t2 = theta * theta;
        if theta < CANCEL_SERIES_BELOW {
            series(1.0 / 24.0, |k| -t2 / ((2.0 * k + 5.0) * (2.0 * k + 6.0)))
        } else {
            (t2 + 2.0 * theta.cos() - 2.0) / (2.0 * t2 * t2)
        }
    }

    /// `(2θ − 3 sin θ + θ cos θ)/(2θ⁵) = Σ (−1)^k (k+1) θ^{2k}/(2k+5)!`.
    pub(crate) fn coef_q3(theta: f64) -> f64 {
        let t2 = theta * theta;
        if theta < CANCEL_SERIES_BELOW {
            series(1.0 / 120.0, |k| {
                -t2 * (k + 2.0) / ((k + 1.0) * (2.0 * k + 6.0) * (2.0 * k + 7.0))
            })
        } else {
            (2.0 * theta - 3.0 * theta.sin() + theta * theta.cos()) / (2.0 * t2 * t2 * theta)
        }
    }

    /// Skew-symmetric matrix with `hat(a) b = a × b`.
    pub fn hat(v: &Vector3<f64>) -> Matrix3<f64> {
        Matrix3::new(0.0, -v.z, v.y, v.z, 0.0, -v.x, -v.y, v.x, 0.0)
    }

    /// Inverse of [`hat`]; uses the antisymmetric part so slightly non-skew input is tolerated.
    pub fn vee(m: &Matrix3<f64>) -> Vector3<f64> {
        0.5 * Vector3::new(
            m[(2, 1)] - m[(1, 2)],
            m[(0, 2)] - m[(2, 0)],
            m[(1, 0)] - m[(0, 1)],
        )
    }

    pub fn so3_exp(phi: &Vector3<f64>) -> UnitQuaternion<f64> {
        let theta = phi.norm();
        let half = 0.5 * theta;
        // sin(θ/2)/θ = ½·sinc(θ/2), well-conditioned down to θ = 0.
        let v = phi * (0.5 * sinc(half));
        UnitQuaternion::new_unchecked(nalgebra::Quaternion::new(half.cos(), v.x, v.y, v.z))
    }

    /// Rotation vector with angle in `[0, π]`. Uses `θ = 2·atan2(|v|, |w|)`, which stays
    /// well-conditioned near π where `acos(w)` or the trace formula would not.
    pub fn so3_log(q: &UnitQuaternion<f64>) -> Vector3<f64> {
        let (mut w, mut v) = (q.w, q.imag());
        if w < 0.0 {
            w = -w;
            v = -v;
        }
        let n = v.norm();
        let scale = if n < SINC_SERIES_BELOW {
            // 2·atan(n/w)/n = (2/w)(1 − n²/(3w²) + n⁴/(5w⁴) − …); w ≈ 1 here.
            let r2 = (n / w) * (n / w);
            2.0 / w * (1.0 - r2 / 3.0 * (1.0 - 0.6 * r2))
        } else {
            2.0 * n.atan2(w) / n
        };
        v * scale
    }

    /// `J_r(φ) = I − (1−cos θ)/θ² Φ + (θ−sin θ)/θ³ Φ²`, `Φ = hat(φ)`.
    pub fn so3_right_jacobian(phi: &Vector3<f64>) -> Matrix3<f64> {
        so3_left_jacobian(&-phi)
    }

    /// `J_r⁻¹(φ) = I + ½Φ + (1/θ² − (1+cos θ)/(2θ sin θ)) Φ²`.
    pub fn so3_right_jacobian_inv(phi: &Vector3<f64>) -> Matrix3<f64> {
        so3_left_jacobian_inv(&-phi)
    }

    /// `J_l(φ) = I + (1−cos θ)/θ² Φ + (θ−sin θ)/θ³ Φ²`.
    pub fn so3_left_jacobian(phi: &Vector3<f64>) -> Matrix3<f64> {
        let theta = phi.norm();
        let p = hat(phi);
        Matrix3::identity() + p * coef_b(theta) + p * p * coef_c(theta)
    }

    /// `J_l⁻¹(φ) = I − ½Φ + (1/θ² − (1+cos θ)/(2θ sin θ)) Φ²`; singular at θ = 2π.
    pub fn so3_left_jacobian_inv(phi: &Vector3<f64>) -> Matrix3<f64> {
        let theta = phi.norm();
        let p = hat(phi);
        Matrix3::identity() - p * 0.5 + p * p * coef_d(theta)
    }

    fn split(xi: &Vector6<f64>) -> (Vector3<f64>, Vector3<f64>) {
        (xi.fixed_rows::<3>(0).into(), xi.fixed_rows::<3>(3).into())
    }

    fn join(phi: &Vector3<f64>, rho: &Vector3<f64>) -> Vector6<f64> {
        Vector6::new(phi.x, phi.y, phi.z, rho.x, rho.y, rho.z)
    }

    /// `Exp([φ; ρ]) = (Exp(φ), J_l(φ) ρ)`.
    pub fn se3_exp(xi: &Vector6<f64>) -> Isometry3<f64> {
        let (phi, rho) = split(xi);
        let t = so3_left_jacobian(&phi) * rho;
        Isometry3::from_parts(Translation3::from(t), so3_exp(&phi))
    }

    /// `Log(T) = [φ; J_l⁻¹(φ) t]` with `φ = Log(R)`, |φ| ≤ π.
    pub fn se3_log(t: &Isometry3<f64>) -> Vector6<f64> {
        let phi = so3_log(&t.rotation);
        let rho = so3_left_jacobian_inv(&phi) * t.translation.vector;
        join(&phi, &rho)
    }

    /// Barfoot's `Q(φ, ρ)`: the translation-from-rotation block of the SE(3) left Jacobian.
    pub fn se3_q(phi: &Vector3<f64>, rho: &Vector3<f64>) -> Matrix3<f64> {
        let theta = phi.norm();
        let p = hat(phi);
        let r = hat(rho);
        let pr = p * r;
        let rp = r * p;
        let prp = pr * p;
        let pp = p * p;
        r * 0.5
            + (pr + rp + prp) * coef_c(theta)
            + (pp * r + rp * p - prp * 3.0) * coef_q2(theta)
            + (prp * p + pp * rp) * coef_q3(theta)
    }

    /// SE(3) left Jacobian `[[J_l, 0], [Q, J_l]]` in the [φ; ρ] ordering.
    pub fn se3_left_jacobian(xi: &Vector6<f64>) -> Matrix6<f64> {
        let (phi, rho) = split(xi);
        let jl = so3_left_jacobian(&phi);
        let mut out = Matrix6::zeros();
        out.fixed_view_mut::<3, 3>(0, 0).copy_from(&jl);
        out.fixed_view_mut::<3, 3>(3, 3).copy_from(&jl);
        out.fixed_view_mut::<3, 3>(3, 0)
            .copy_from(&se3_q(&phi, &rho));
        out
    }

    /// `J_r(ξ) = J_l(−ξ)`.
    pub fn se3_right_jacobian(xi: &Vector6<f64>) -> Matrix6<f64> {
        se3_left_jacobian(&-xi)
    }

    /// Closed-form inverse `[[J_l⁻¹, 0], [−J_l⁻¹ Q J_l⁻¹, J_l⁻¹]]`.
    pub fn se3_left_jacobian_inv(xi: &Vector6<f64>) -> Matrix6<f64> {
        let (phi, rho) = split(xi);
        let jli = so3_left_jacobian_inv(&phi);
        let mut out = Matrix6::zeros();
        out.fixed_view_mut::<3, 3>(0, 0).copy_from(&jli);
        out.fixed_view_mut::<3, 3>(3, 3).copy_from(&jli);
        out.fixed_view_mut::<3, 3>(3, 0)
            .copy_from(&(-jli * se3_q(&phi, &rho) * jli));
        out
    }

    /// `J_r⁻¹(ξ) = J_l⁻¹(−ξ)`.
    pub fn se3_right_jacobian_inv(xi: &Vector6<f64>) -> Matrix6<f64> {
        se3_left_jacobian_inv(&-xi)
    }

    /// `Ad_T = [[R, 0], [t^ R, R]]` in the [φ; ρ] ordering, so `Exp(Ad_T ξ) = T Exp(ξ) T⁻¹`.
    pub fn se3_adjoint(t: &Isometry3<f64>) -> Matrix6<f64> {
        let r = t.rotation.to_rotation_matrix().into_inner();
        let mut out = Matrix6::zeros();
        out.fixed_view_mut::<3, 3>(0, 0).copy_from(&r);
        out.fixed_view_mut::<3, 3>(3, 3).copy_from(&r);
        out.fixed_view_mut::<3, 3>(3, 0)
            .copy_from(&(hat(&t.translation.vector) * r));
        out
    }
}

#[cfg(test)]
mod tests {
    use super::lie::*;
    use super::*;

    #[test]
    fn series_and_closed_forms_agree_at_the_switch() {
        // Series just below the switch vs closed form at it: one ulp apart in θ, so the
        // difference is the branches' disagreement, not the coefficients' slope.
        let (lo, hi) = (
            f64::from_bits(CANCEL_SERIES_BELOW.to_bits() - 1),
            CANCEL_SERIES_BELOW,
        );
        for (name, f) in [
            ("c", coef_c as fn(f64) -> f64),
            ("d", coef_d),
            ("q2", coef_q2),
            ("q3", coef_q3),
        ] {
            let rel = (f(lo) - f(hi)).abs() / f(hi).abs();
            assert!(rel < 5e-15, "{name}: relative jump {rel:e}");
        }
        let x = 2.0 * SINC_SERIES_BELOW; // coef_b evaluates sinc(θ/2)
        let below = f64::from_bits(x.to_bits() - 1);
        let jump = (coef_b(below) - coef_b(x)).abs() / coef_b(x);
        assert!(jump < 3e-16, "b: relative jump {jump:e}");
        assert_eq!(
            so3_log(&so3_exp(&na::Vector3::zeros())),
            na::Vector3::zeros()
        );
    }

    #[test]
    fn hat_vee_round_trip() {
        let v = na::Vector3::new(0.4, -1.5, 2.0);
        assert_eq!(vee(&hat(&v)), v);
        let w = na::Vector3::new(-0.3, 0.7, 0.1);
        assert_eq!(hat(&v) * w, v.cross(&w));
    }
}
