//! The [`Factor`] trait and the prior, between and pinhole-reprojection factors.
//!
//! A factor returns its **unwhitened** residual and, on request, one Jacobian block per key
//! with respect to that key's tangent perturbation (`x ⊕ δ`, see [`super::values`]); the graph
//! whitens and robustifies with the factor's [`NoiseModel`]. That is the whole contract, so the
//! IMU factor (pose/velocity/bias at i and j, bias evolution) is one more implementor with five
//! or six keys.
//!
//! Residuals follow gtsam 4.3.0:
//!
//! * `PriorFactor<T>`: `Local(prior, x)` = `Log(prior⁻¹ x)` (pose) or `x − prior` (vectors);
//!   Jacobian `J_r⁻¹(e)` or `I`.
//! * `BetweenFactor<T>`: `Local(measured, x1⁻¹ x2)`; pose Jacobians `−J_r⁻¹(e) Ad((x1⁻¹x2)⁻¹)`
//!   and `J_r⁻¹(e)`.
//! * `GenericProjectionFactor<Pose3, Point3, Cal3_S2>`: camera `world_from_cam = pose ·
//!   body_P_sensor`, residual `K π(cam_from_world · p) − z` with Cal3_S2 `u = fx x + s y + u0`,
//!   `v = fy y + v0`. A point with camera depth `z ≤ 0` gives gtsam's cheirality fallback: the
//!   residual `(2 fx, 2 fx)` and zero Jacobians.
//!
//! Every factor's Jacobians are checked by central differences in `tests.rs`.

use std::fmt;

use nalgebra::{DMatrix, DVector, Isometry3, Matrix2x3, Matrix3, Matrix3x6, Vector2, Vector3};
use serde_json::{Value as Json, json};

use super::GraphError;
use super::noise::{Gaussian, NoiseModel, RobustLoss};
use super::values::{Bias, ImuBias, Key, Landmark, Pose, RawKey, Values, Var, Variable, Velocity};
use crate::frames::lie;

/// A term of the nonlinear least-squares cost.
pub trait Factor: fmt::Debug + Send + Sync {
    /// The variables this factor touches, in the order of the Jacobian blocks.
    fn keys(&self) -> &[RawKey];
    /// Noise model (its dimension is the residual's).
    fn noise(&self) -> &NoiseModel;
    /// Unwhitened residual. When `jacobians` is given it holds one `dim × key_dim` block per
    /// key (already sized), to be overwritten.
    fn evaluate(
        &self,
        values: &Values,
        jacobians: Option<&mut [DMatrix<f64>]>,
    ) -> Result<DVector<f64>, GraphError>;
    /// JSON record for the gtsam reference script (`reference/gtsam_graph.py`).
    fn export(&self) -> Json;
    /// For a linear factor with a constant Jacobian `J` (all keys' blocks side by side) and a
    /// unit noise model without robust loss: its Gram matrix `JᵀJ`, which the solver then adds
    /// to `H` as it is instead of forming it again at every linearisation. `None` (the
    /// default) for every other factor.
    fn gram(&self) -> Option<&std::sync::Arc<DMatrix<f64>>> {
        None
    }
}

/// Noise model as JSON for the export.
pub fn noise_json(n: &NoiseModel) -> Json {
    let gaussian = match n.gaussian() {
        Gaussian::Unit { dim } => json!({"unit": dim}),
        Gaussian::Isotropic { dim, sigma } => json!({"isotropic": {"dim": dim, "sigma": sigma}}),
        Gaussian::Diagonal { sigmas } => json!({"diagonal": sigmas.as_slice()}),
        Gaussian::SqrtInformation { r } => json!({"sqrt_information": matrix_json(r)}),
    };
    let robust = match n.robust() {
        None => Json::Null,
        Some(RobustLoss::Huber { k }) => json!({"huber": k}),
        Some(RobustLoss::Cauchy { k }) => json!({"cauchy": k}),
    };
    json!({"gaussian": gaussian, "robust": robust})
}

/// Row-major nested arrays.
pub fn matrix_json(m: &DMatrix<f64>) -> Json {
    Json::from(
        (0..m.nrows())
            .map(|i| m.row(i).iter().copied().collect::<Vec<f64>>())
            .collect::<Vec<_>>(),
    )
}

/// A value as JSON: poses as `{"quat_wxyz", "t"}`, vectors as arrays.
pub fn var_json(v: &Var) -> Json {
    match v {
        Var::Pose(t) => pose_json(t),
        Var::Velocity(x) | Var::Landmark(x) => json!(x.as_slice()),
        Var::Bias(b) => json!(b.vector().as_slice()),
    }
}

fn pose_json(t: &Isometry3<f64>) -> Json {
    let q = t.rotation;
    json!({"quat_wxyz": [q.w, q.i, q.j, q.k], "t": t.translation.vector.as_slice()})
}

fn check_dim(noise: &NoiseModel, dim: usize) -> Result<(), GraphError> {
    if noise.dim() != dim {
        return Err(GraphError::DimensionMismatch(format!(
            "noise model has dimension {} but the residual has {dim}",
            noise.dim()
        )));
    }
    Ok(())
}

fn finite(what: &str, xs: impl IntoIterator<Item = f64>) -> Result<(), GraphError> {
    if xs.into_iter().all(f64::is_finite) {
        Ok(())
    } else {
        Err(GraphError::NonFinite(what.into()))
    }
}

/// Variable kinds that have prior and between factors.
pub trait Measurable: Variable {
    /// `Local(prior, x)` and, if asked, its Jacobian w.r.t. x's tangent.
    fn prior_residual(
        m: &Self::Value,
        x: &Self::Value,
        j: Option<&mut DMatrix<f64>>,
    ) -> DVector<f64>;
    /// `Local(m, between(x1, x2))` and its Jacobians.
    fn between_residual(
        m: &Self::Value,
        x1: &Self::Value,
        x2: &Self::Value,
        j: Option<&mut [DMatrix<f64>]>,
    ) -> DVector<f64>;
    fn finite(v: &Self::Value) -> bool;
}

impl Measurable for Pose {
    fn prior_residual(
        m: &Isometry3<f64>,
        x: &Isometry3<f64>,
        j: Option<&mut DMatrix<f64>>,
    ) -> DVector<f64> {
        let e = lie::se3_log(&(m.inverse() * x));
        if let Some(j) = j {
            j.copy_from(&lie::se3_right_jacobian_inv(&e));
        }
        DVector::from_column_slice(e.as_slice())
    }
    fn between_residual(
        m: &Isometry3<f64>,
        x1: &Isometry3<f64>,
        x2: &Isometry3<f64>,
        j: Option<&mut [DMatrix<f64>]>,
    ) -> DVector<f64> {
        let h = x1.inverse() * x2;
        let e = lie::se3_log(&(m.inverse() * h));
        if let Some(j) = j {
            let jr = lie::se3_right_jacobian_inv(&e);
            j[0].copy_from(&(-jr * lie::se3_adjoint(&h.inverse())));
            j[1].copy_from(&jr);
        }
        DVector::from_column_slice(e.as_slice())
    }
    fn finite(v: &Isometry3<f64>) -> bool {
        v.translation.vector.iter().all(|x| x.is_finite())
            && v.rotation.coords.iter().all(|x| x.is_finite())
    }
}

macro_rules! vector_measurable {
    ($kind:ty, $value:ty, $to:expr) => {
        impl Measurable for $kind {
            fn prior_residual(
                m: &$value,
                x: &$value,
                j: Option<&mut DMatrix<f64>>,
            ) -> DVector<f64> {
                if let Some(j) = j {
                    j.fill_with_identity();
                }
                let to = $to;
                to(x) - to(m)
            }
            fn between_residual(
                m: &$value,
                x1: &$value,
                x2: &$value,
                j: Option<&mut [DMatrix<f64>]>,
            ) -> DVector<f64> {
                if let Some(j) = j {
                    j[0].fill_with_identity();
                    j[0].neg_mut();
                    j[1].fill_with_identity();
                }
                let to = $to;
                to(x2) - to(x1) - to(m)
            }
            fn finite(v: &$value) -> bool {
                let to = $to;
                to(v).iter().all(|x| x.is_finite())
            }
        }
    };
}

vector_measurable!(Velocity, Vector3<f64>, |v: &Vector3<f64>| {
    DVector::from_column_slice(v.as_slice())
});
vector_measurable!(Landmark, Vector3<f64>, |v: &Vector3<f64>| {
    DVector::from_column_slice(v.as_slice())
});
vector_measurable!(Bias, ImuBias, |v: &ImuBias| DVector::from_column_slice(
    v.vector().as_slice()
));

/// gtsam `PriorFactor<T>` on a pose, velocity, bias or landmark.
#[derive(Debug)]
pub struct PriorFactor<V: Measurable> {
    keys: [RawKey; 1],
    prior: V::Value,
    noise: NoiseModel,
}

impl<V: Measurable> PriorFactor<V> {
    /// `Err` if the prior is not finite or the noise dimension is not `V`'s.
    pub fn new(key: Key<V>, prior: V::Value, noise: NoiseModel) -> Result<Self, GraphError> {
        if !V::finite(&prior) {
            return Err(GraphError::NonFinite(format!("prior on {}", key.raw())));
        }
        check_dim(&noise, V::KIND.dim())?;
        Ok(Self {
            keys: [key.raw()],
            prior,
            noise,
        })
    }
}

impl<V: Measurable> Factor for PriorFactor<V> {
    fn keys(&self) -> &[RawKey] {
        &self.keys
    }
    fn noise(&self) -> &NoiseModel {
        &self.noise
    }
    fn evaluate(
        &self,
        values: &Values,
        jacobians: Option<&mut [DMatrix<f64>]>,
    ) -> Result<DVector<f64>, GraphError> {
        let x = values.typed::<V>(self.keys[0])?;
        Ok(V::prior_residual(
            &self.prior,
            &x,
            jacobians.map(|j| &mut j[0]),
        ))
    }
    fn export(&self) -> Json {
        json!({"type": "prior", "keys": [self.keys[0].to_string()],
               "value": var_json(&V::wrap(self.prior)), "noise": noise_json(&self.noise)})
    }
}

/// gtsam `BetweenFactor<T>`: the measured `x1⁻¹ x2` (poses) or `x2 − x1` (vectors).
#[derive(Debug)]
pub struct BetweenFactor<V: Measurable> {
    keys: [RawKey; 2],
    measured: V::Value,
    noise: NoiseModel,
}

impl<V: Measurable> BetweenFactor<V> {
    /// `Err` on a non-finite measurement, a wrong noise dimension or `k1 == k2`.
    pub fn new(
        k1: Key<V>,
        k2: Key<V>,
        measured: V::Value,
        noise: NoiseModel,
    ) -> Result<Self, GraphError> {
        if !V::finite(&measured) {
            return Err(GraphError::NonFinite(format!(
                "between {} {}",
                k1.raw(),
                k2.raw()
            )));
        }
        if k1 == k2 {
            return Err(GraphError::DuplicateKey(k1.raw()));
        }
        check_dim(&noise, V::KIND.dim())?;
        Ok(Self {
            keys: [k1.raw(), k2.raw()],
            measured,
            noise,
        })
    }
}

impl<V: Measurable> Factor for BetweenFactor<V> {
    fn keys(&self) -> &[RawKey] {
        &self.keys
    }
    fn noise(&self) -> &NoiseModel {
        &self.noise
    }
    fn evaluate(
        &self,
        values: &Values,
        jacobians: Option<&mut [DMatrix<f64>]>,
    ) -> Result<DVector<f64>, GraphError> {
        let x1 = values.typed::<V>(self.keys[0])?;
        let x2 = values.typed::<V>(self.keys[1])?;
        Ok(V::between_residual(&self.measured, &x1, &x2, jacobians))
    }
    fn export(&self) -> Json {
        json!({"type": "between", "keys": [self.keys[0].to_string(), self.keys[1].to_string()],
               "value": var_json(&V::wrap(self.measured)), "noise": noise_json(&self.noise)})
    }
}

/// gtsam `Cal3_S2`: focal lengths and principal point in pixels, skew `s`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Cal3S2 {
    pub fx: f64,
    pub fy: f64,
    pub s: f64,
    pub u0: f64,
    pub v0: f64,
}

/// gtsam `GenericProjectionFactor<Pose3, Point3, Cal3_S2>`: a pixel observation of a
/// landmark from the camera at `pose · body_P_sensor`.
#[derive(Debug)]
pub struct ProjectionFactor {
    keys: [RawKey; 2],
    measured: Vector2<f64>,
    calib: Cal3S2,
    body_p_sensor: Option<Isometry3<f64>>,
    noise: NoiseModel,
}

impl ProjectionFactor {
    /// `Err` on a non-finite pixel or calibration, `fx`/`fy` not positive, or a noise model
    /// that is not 2-dimensional.
    pub fn new(
        pose: Key<Pose>,
        landmark: Key<Landmark>,
        measured: Vector2<f64>,
        calib: Cal3S2,
        body_p_sensor: Option<Isometry3<f64>>,
        noise: NoiseModel,
    ) -> Result<Self, GraphError> {
        finite("pixel measurement", measured.iter().copied())?;
        let Cal3S2 { fx, fy, s, u0, v0 } = calib;
        finite("calibration", [fx, fy, s, u0, v0])?;
        if fx <= 0.0 || fy <= 0.0 {
            return Err(GraphError::InvalidMeasurement(format!(
                "focal lengths fx = {fx}, fy = {fy} must be positive"
            )));
        }
        if let Some(b) = &body_p_sensor
            && !Pose::finite(b)
        {
            return Err(GraphError::NonFinite("body_P_sensor".into()));
        }
        check_dim(&noise, 2)?;
        Ok(Self {
            keys: [pose.raw(), landmark.raw()],
            measured,
            calib,
            body_p_sensor,
            noise,
        })
    }

    /// Residual and Jacobians from typed inputs (also used by the tests).
    pub fn project(
        &self,
        world_from_body: &Isometry3<f64>,
        point: &Vector3<f64>,
    ) -> (Vector2<f64>, Matrix2x3<f64>, [[f64; 6]; 2]) {
        let c = self.calib;
        let r_tt = world_from_body
            .rotation
            .to_rotation_matrix()
            .into_inner()
            .transpose();
        let q = r_tt * (point - world_from_body.translation.vector);
        let (pc, r_s_t) = match &self.body_p_sensor {
            None => (q, Matrix3::identity()),
            Some(s) => {
                let r_st = s.rotation.to_rotation_matrix().into_inner().transpose();
                (r_st * (q - s.translation.vector), r_st)
            }
        };
        if pc.z <= 0.0 {
            let v = 2.0 * c.fx;
            return (Vector2::new(v, v), Matrix2x3::zeros(), [[0.0; 6]; 2]);
        }
        let iz = 1.0 / pc.z;
        let (x, y) = (pc.x * iz, pc.y * iz);
        let res = Vector2::new(c.fx * x + c.s * y + c.u0, c.fy * y + c.v0) - self.measured;
        let dpi = Matrix2x3::new(
            c.fx * iz,
            c.s * iz,
            -(c.fx * x + c.s * y) * iz,
            0.0,
            c.fy * iz,
            -c.fy * y * iz,
        );
        let mut dq = Matrix3x6::zeros();
        dq.fixed_view_mut::<3, 3>(0, 0).copy_from(&lie::hat(&q));
        dq.fixed_view_mut::<3, 3>(0, 3)
            .copy_from(&-Matrix3::identity());
        let dpose = dpi * r_s_t * dq;
        let dpoint = dpi * r_s_t * r_tt;
        let mut jp = [[0.0; 6]; 2];
        for (i, row) in jp.iter_mut().enumerate() {
            for (k, e) in row.iter_mut().enumerate() {
                *e = dpose[(i, k)];
            }
        }
        (res, dpoint, jp)
    }
}

impl Factor for ProjectionFactor {
    fn keys(&self) -> &[RawKey] {
        &self.keys
    }
    fn noise(&self) -> &NoiseModel {
        &self.noise
    }
    fn evaluate(
        &self,
        values: &Values,
        jacobians: Option<&mut [DMatrix<f64>]>,
    ) -> Result<DVector<f64>, GraphError> {
        let t = values.typed::<Pose>(self.keys[0])?;
        let p = values.typed::<Landmark>(self.keys[1])?;
        let (res, dpoint, dpose) = self.project(&t, &p);
        if let Some(j) = jacobians {
            for i in 0..2 {
                for k in 0..6 {
                    j[0][(i, k)] = dpose[i][k];
                }
                for k in 0..3 {
                    j[1][(i, k)] = dpoint[(i, k)];
                }
            }
        }
        Ok(DVector::from_column_slice(res.as_slice()))
    }
    fn export(&self) -> Json {
        let c = self.calib;
        json!({"type": "projection",
               "keys": [self.keys[0].to_string(), self.keys[1].to_string()],
               "measured": self.measured.as_slice(),
               "calib": [c.fx, c.fy, c.s, c.u0, c.v0],
               "body_P_sensor": self.body_p_sensor.as_ref().map(pose_json),
               "noise": noise_json(&self.noise)})
    }
}
