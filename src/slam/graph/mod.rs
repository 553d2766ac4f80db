//! Factor-graph core of the VIO backend: typed variables, factors with noise models and robust
//! losses, a dense linear prior from marginalisation, and Levenberg–Marquardt with Schur
//! elimination of landmarks on faer's sparse Cholesky.
//!
//! The oracle is gtsam 4.3.0 (`reference/gtsam_graph.py`, `tests/graph_gtsam.rs`): the same
//! graph, exported by [`FactorGraph::export`], is solved by gtsam's
//! `LevenbergMarquardtOptimizer`. Conventions (each matched to gtsam, see the submodules):
//!
//! * [`values`]: typed keys `Key<Pose>` … and gtsam's manifold charts (Pose3 `Expmap`
//!   retraction, which the Python wheel uses — checked empirically);
//! * [`noise`]: whiten, then robustify on the whitened norm (gtsam `noiseModel::Robust`);
//! * [`factors`]: prior, between, pinhole reprojection (gtsam `GenericProjectionFactor`);
//! * [`imu_factor`]: gtsam 4.3's `ImuFactor` and `CombinedImuFactor` (SE₂(3) `Logmap` error,
//!   noise = the preintegrated covariance mapped into error coordinates);
//! * [`linear_prior`]: gtsam's `LinearContainerFactor` on a `JacobianFactor`, and the
//!   Schur-complement marginalisation producing it;
//! * [`lm`]: gtsam's `LevenbergMarquardtParams` defaults and its accept/reject and λ schedule
//!   (fixed factor), with the landmarks eliminated by a Schur complement (reduced camera
//!   system) and the reduced system factored by faer's sparse LLᵀ; [`optimize_held`] is the
//!   variant gtsam's `BatchFixedLagSmoother` runs (see [`crate::slam::smoother`]).
//!
//! Measured against gtsam (`tests/graph_gtsam.rs`, seeded ring graph: 8 poses with
//! velocities and biases, 40 landmarks, 349 factors — priors with full/diagonal/isotropic
//! noise, betweens on all four kinds, reprojections plain/Huber/Cauchy with and without
//! `body_P_sensor`, a dense marginal prior): vistir takes the same LM steps as gtsam — same
//! iteration count, cost after every iteration equal to 3.7e-13 relative, also from a far start
//! where 30 of 50 λ trials are rejected — and ends within 4.9e-14 m / 5.4e-15 rad of gtsam's
//! poses with the final cost equal to 1.8e-15 relative (tolerances `POSE_TOL_M` = 1e-12,
//! `POSE_TOL_RAD` = 1e-12, `FINAL_COST_RTOL` = 1e-13, `HISTORY_RTOL` = 1e-12; the issue asks
//! 1e-6 m / 1e-6 rad / 1e-8). Per-factor costs agree to 1.6e-13 (`FACTOR_COST_RTOL` = 1e-12),
//! and the marginal information to 1e-14 of gtsam's `eliminatePartialSequential`
//! (`MARGINAL_RTOL` = 1e-13). Every factor's Jacobian is checked by central differences
//! (`tests.rs`, `JAC_TOL` = 3e-8, worst 9.9e-9) at 60 seeded points with rotations and
//! residual rotations near 0, generic and near π.
//!
//! IMU factors (`tests/graph_gtsam.rs`): per-factor cost equal to gtsam's `factor.error` to
//! 2.3e-15 (`ImuFactor`) and 3.2e-15 (`CombinedImuFactor`) at 24 random states with rotations
//! near 0, generic and near π, increments up to 3.95 rad (`IMU_FACTOR_COST_RTOL` = 1e-13).
//! Three VIO-like chains (10
//! keyframes 1 s apart at 100 Hz with CombinedImuFactors and g = 0, the same with ImuFactor +
//! bias between and g = 9.81, and 101 keyframes at 10 Hz with g = 9.81; priors on the first
//! state, 230–2,400 factors incl. reprojections with and without Huber): same iteration count
//! as gtsam's LM, final cost within 4.7e-15, poses within 1.2e-11 m / 4.3e-13 rad
//! (`CHAIN_POSE_TOL_M` = 1e-10, `CHAIN_POSE_TOL_RAD` = 1e-11), other variables within 1.2e-7 and
//! per-iteration costs within 2.3e-7 (both on the g = 0 chain's barely observable biases;
//! 6.6e-15 with gravity). Their Jacobians pass the central-difference check (worst 2.5e-9) at 45
//! seeded cases.

pub mod factors;
pub mod imu_factor;
pub mod linear_prior;
pub mod lm;
pub mod noise;
mod system;
pub mod values;

#[cfg(test)]
mod tests;

use nalgebra::{DMatrix, DVector};
use serde_json::{Value as Json, json};

pub use factors::{BetweenFactor, Cal3S2, Factor, PriorFactor, ProjectionFactor};
pub use imu_factor::{CombinedImuFactor, ImuFactor, NavError, nav_error};
pub use linear_prior::{DenseLinearPrior, marginalize};
pub use lm::{LmParams, LmReport, Termination, optimize, optimize_held};
pub use noise::{Gaussian, NoiseModel, RobustLoss};
pub use values::{
    Bias, BiasKey, ImuBias, Key, Landmark, LandmarkKey, Pose, PoseKey, RawKey, Values, Var,
    VarKind, Variable, Velocity, VelocityKey,
};

/// Everything that can go wrong building or solving a graph.
#[derive(Debug, thiserror::Error, Clone, PartialEq)]
pub enum GraphError {
    #[error("unknown key {0}")]
    UnknownKey(RawKey),
    #[error("key {key} holds a {found:?}, not the kind this factor needs")]
    WrongVariableType { key: RawKey, found: VarKind },
    #[error("key {0} appears twice in one factor")]
    DuplicateKey(RawKey),
    #[error("non-finite {0}")]
    NonFinite(String),
    #[error("invalid noise model: {0}")]
    InvalidNoise(String),
    #[error("invalid measurement: {0}")]
    InvalidMeasurement(String),
    #[error("dimension mismatch: {0}")]
    DimensionMismatch(String),
    #[error("singular system: {0}")]
    SingularSystem(String),
    #[error("invalid parameters: {0}")]
    InvalidParams(String),
}

/// A factor's whitened, robust-reweighted linearisation: `√w R J_k` per key and `√w R r`.
#[derive(Clone, Debug)]
pub(crate) struct Linearized {
    pub keys: Vec<RawKey>,
    pub blocks: Vec<DMatrix<f64>>,
    pub r: DVector<f64>,
    /// `JᵀJ` of the blocks side by side (`J`) when the factor provides it ([`Factor::gram`]):
    /// the blocks are then its constant Jacobian, unwhitened and unweighted.
    pub gram: Option<std::sync::Arc<DMatrix<f64>>>,
}

/// A nonlinear factor graph.
#[derive(Debug, Default)]
pub struct FactorGraph {
    factors: Vec<Box<dyn Factor>>,
}

impl FactorGraph {
    pub fn new() -> Self {
        Self::default()
    }

    /// Adds a factor; `Err(DuplicateKey)` if it lists a key twice. Returns its index.
    pub fn add(&mut self, factor: impl Factor + 'static) -> Result<usize, GraphError> {
        self.add_boxed(Box::new(factor))
    }

    pub fn add_boxed(&mut self, factor: Box<dyn Factor>) -> Result<usize, GraphError> {
        let keys = factor.keys();
        for (i, k) in keys.iter().enumerate() {
            if keys[..i].contains(k) {
                return Err(GraphError::DuplicateKey(*k));
            }
        }
        self.factors.push(factor);
        Ok(self.factors.len() - 1)
    }

    pub fn len(&self) -> usize {
        self.factors.len()
    }
    pub fn is_empty(&self) -> bool {
        self.factors.is_empty()
    }
    pub fn factors(&self) -> &[Box<dyn Factor>] {
        &self.factors
    }

    /// Removes and returns the factors for which `pred` is true (keeps the others in order).
    pub fn take_factors(&mut self, pred: impl Fn(&dyn Factor) -> bool) -> Vec<Box<dyn Factor>> {
        let (taken, kept) = std::mem::take(&mut self.factors)
            .into_iter()
            .partition(|f| pred(f.as_ref()));
        self.factors = kept;
        taken
    }

    /// `Ok` when every factor's keys exist in `values` with the right kinds and residuals
    /// are finite.
    pub fn check(&self, values: &Values) -> Result<(), GraphError> {
        self.cost(values).map(|_| ())
    }

    /// gtsam's `graph.error(values)`: Σ ½‖R r‖² (or ρ(‖R r‖) with a robust loss).
    pub fn cost(&self, values: &Values) -> Result<f64, GraphError> {
        let mut total = 0.0;
        for f in &self.factors {
            total += factor_cost(f.as_ref(), values)?;
        }
        Ok(total)
    }

    /// Dense `H = Σ Aᵀ A` and `g = Σ Aᵀ r` of the whitened, reweighted linearisation, with
    /// the variables stacked in `order` (factors touching keys outside `order` are `Err`).
    /// For small graphs and tests (the solver never forms H densely).
    pub fn hessian(
        &self,
        values: &Values,
        order: &[RawKey],
    ) -> Result<(DMatrix<f64>, DVector<f64>), GraphError> {
        let mut offsets = std::collections::HashMap::new();
        let mut n = 0;
        for k in order {
            offsets.insert(*k, n);
            n += k.kind.dim();
        }
        let mut h = DMatrix::zeros(n, n);
        let mut g = DVector::zeros(n);
        for f in &self.factors {
            let lin = linearize_factor(f.as_ref(), values)?;
            accumulate_dense(&lin, &offsets, &mut h, &mut g)?;
        }
        Ok((h, g))
    }

    /// The graph and its values as JSON for `reference/gtsam_graph.py`.
    pub fn export(&self, values: &Values) -> Json {
        let vals: Vec<Json> = values
            .iter()
            .map(|(k, v)| json!({"key": k.to_string(), "value": factors::var_json(v)}))
            .collect();
        let facs: Vec<Json> = self.factors.iter().map(|f| f.export()).collect();
        json!({"format": "vistir-graph-1", "values": vals, "factors": facs})
    }
}

pub(crate) fn accumulate_dense(
    lin: &Linearized,
    offsets: &std::collections::HashMap<RawKey, usize>,
    h: &mut DMatrix<f64>,
    g: &mut DVector<f64>,
) -> Result<(), GraphError> {
    let offs: Vec<usize> = lin
        .keys
        .iter()
        .map(|k| offsets.get(k).copied().ok_or(GraphError::UnknownKey(*k)))
        .collect::<Result<_, _>>()?;
    for (a, ba) in lin.blocks.iter().enumerate() {
        let (oa, da) = (offs[a], ba.ncols());
        let mut gv = g.rows_mut(oa, da);
        gv += ba.transpose() * &lin.r;
        for (b, bb) in lin.blocks.iter().enumerate() {
            let (ob, db) = (offs[b], bb.ncols());
            let mut hv = h.view_mut((oa, ob), (da, db));
            hv += ba.transpose() * bb;
        }
    }
    Ok(())
}

/// Unwhitened residual with the checks every caller needs (dimension, finiteness).
fn residual(
    f: &dyn Factor,
    values: &Values,
    jac: Option<&mut [DMatrix<f64>]>,
) -> Result<DVector<f64>, GraphError> {
    let r = f.evaluate(values, jac)?;
    if r.len() != f.noise().dim() {
        return Err(GraphError::DimensionMismatch(format!(
            "factor on {:?} returned {} residuals for a {}-dimensional noise model",
            f.keys(),
            r.len(),
            f.noise().dim()
        )));
    }
    if r.iter().any(|x| !x.is_finite()) {
        return Err(GraphError::NonFinite(format!(
            "residual of factor on {:?}",
            f.keys()
        )));
    }
    Ok(r)
}

/// One factor's cost.
pub fn factor_cost(f: &dyn Factor, values: &Values) -> Result<f64, GraphError> {
    let mut r = residual(f, values, None)?;
    f.noise().whiten(&mut r);
    Ok(f.noise().cost_of_whitened(&r))
}

pub(crate) fn linearize_factor(f: &dyn Factor, values: &Values) -> Result<Linearized, GraphError> {
    let mut lin = Linearized::empty();
    linearize_into(f, values, &mut lin)?;
    Ok(lin)
}

impl Linearized {
    pub(crate) fn empty() -> Self {
        Self {
            keys: Vec::new(),
            blocks: Vec::new(),
            r: DVector::zeros(0),
            gram: None,
        }
    }
}

/// [`linearize_factor`] into `lin`, reusing its blocks when they have this factor's keys and
/// shapes (the LM loops relinearise the same factors every iteration).
pub(crate) fn linearize_into(
    f: &dyn Factor,
    values: &Values,
    lin: &mut Linearized,
) -> Result<(), GraphError> {
    let m = f.noise().dim();
    let keys = f.keys();
    if lin.keys.as_slice() == keys && lin.blocks.iter().all(|b| b.nrows() == m) {
        for b in &mut lin.blocks {
            b.fill(0.0);
        }
    } else {
        lin.keys.clear();
        lin.keys.extend_from_slice(keys);
        lin.blocks.clear();
        lin.blocks
            .extend(keys.iter().map(|k| DMatrix::zeros(m, k.kind.dim())));
    }
    let mut r = residual(f, values, Some(&mut lin.blocks))?;
    let noise = f.noise();
    noise.whiten(&mut r);
    let sw = noise.sqrt_weight(&r);
    r *= sw;
    for b in &mut lin.blocks {
        if b.iter().any(|x| !x.is_finite()) {
            return Err(GraphError::NonFinite(format!(
                "Jacobian of factor on {:?}",
                f.keys()
            )));
        }
        noise.whiten_rows(b);
        *b *= sw;
    }
    lin.r = r;
    // The Gram matrix is the blocks' only when whitening and reweighting leave them alone.
    lin.gram = f
        .gram()
        .filter(|_| noise.robust().is_none() && matches!(noise.gaussian(), Gaussian::Unit { .. }))
        .cloned();
    Ok(())
}

/// Every factor of `graph` linearised at `values` into `lins` (one per factor, in order),
/// reusing the storage of the previous call.
pub(crate) fn linearize_all(
    graph: &FactorGraph,
    values: &Values,
    lins: &mut Vec<Linearized>,
) -> Result<(), GraphError> {
    lins.resize_with(graph.len(), Linearized::empty);
    for (f, lin) in graph.factors().iter().zip(lins.iter_mut()) {
        linearize_into(f.as_ref(), values, lin)?;
    }
    Ok(())
}
