//! The dense linear prior left by marginalisation, and the marginalisation that makes it.
//!
//! [`DenseLinearPrior`] is gtsam's `LinearContainerFactor` around a `JacobianFactor`
//! `½‖A δ − b‖²` on the tangent spaces of its keys at a fixed linearisation point `x̄`:
//! `δ_k = x̄_k ⊖ x_k` (gtsam `Values::localCoordinates`), cost `½‖A δ − b‖²`, and Jacobian `A`
//! as is — gtsam relinearises by moving `b` only, without the chart's Jacobian, and so does
//! this factor, so both costs agree at any point.
//!
//! [`marginalize`] linearises the factors touching the variables `M` to eliminate (whitened,
//! robust-reweighted), forms `H`, `g` over `M` and their separator `K`, and takes the Schur
//! complement `Λ = H_KK − H_KM H_MM⁻¹ H_MK`, `η = g_K − H_KM H_MM⁻¹ g_M` (what gtsam's
//! `eliminatePartialSequential` leaves on `K`). The prior is `A = D^½ Vᵀ`,
//! `b = −D^−½ Vᵀ η` from `Λ = V D Vᵀ`, keeping eigenvalues above
//! [`MARGINAL_RANK_RTOL`]·max, so `AᵀA = Λ` and `Aᵀb = −η` also when `Λ` is rank-deficient
//! (a gauge freedom). Checked against gtsam in `tests/graph_gtsam.rs`.
//!
//! Landmarks in `M` that no factor shares with another landmark are eliminated first, 3×3
//! block by block, with the solver's Schur complement (`system.rs`), and the rest of `M`
//! densely: the marginal does not depend on the order, only its rounding does. The prior keeps
//! its Gram matrix `AᵀA`, formed once ([`Factor::gram`]), which the solver adds to `H` at every
//! linearisation instead of forming it again (in the VIO window that product was a fifth of
//! the instructions spent assembling `H`, measured with callgrind).

use nalgebra::{DMatrix, DVector};
use serde_json::{Value as Json, json};

use super::factors::{Factor, matrix_json, var_json};
use super::noise::NoiseModel;
use super::system::{Assembly, Ordering, shared_landmarks};
use super::values::{RawKey, Values, Var, VarKind};
use super::{FactorGraph, GraphError, linearize_factor};

/// Eigenvalues of the marginal information below this fraction of the largest are dropped.
pub const MARGINAL_RANK_RTOL: f64 = 1e-12;

/// A `JacobianFactor` on the tangent space at a fixed linearisation point.
#[derive(Clone, Debug)]
pub struct DenseLinearPrior {
    keys: Vec<RawKey>,
    lin_point: Vec<Var>,
    a: DMatrix<f64>,
    b: DVector<f64>,
    noise: NoiseModel,
    /// `AᵀA`, formed once (see [`Factor::gram`]).
    gram: std::sync::Arc<DMatrix<f64>>,
}

impl DenseLinearPrior {
    /// `Err` when the columns of `a` do not add up to the keys' dimensions, `b` does not
    /// match `a`'s rows, a linearisation value is of the wrong kind, anything is non-finite,
    /// or a key repeats.
    pub fn new(
        keys: Vec<RawKey>,
        lin_point: Vec<Var>,
        a: DMatrix<f64>,
        b: DVector<f64>,
    ) -> Result<Self, GraphError> {
        let cols: usize = keys.iter().map(|k| k.kind.dim()).sum();
        if keys.len() != lin_point.len() || a.ncols() != cols || a.nrows() != b.len() {
            return Err(GraphError::DimensionMismatch(format!(
                "linear prior: {} keys ({cols} columns), {} values, A {}x{}, b {}",
                keys.len(),
                lin_point.len(),
                a.nrows(),
                a.ncols(),
                b.len()
            )));
        }
        for (i, (k, v)) in keys.iter().zip(&lin_point).enumerate() {
            if v.kind() != k.kind {
                return Err(GraphError::WrongVariableType {
                    key: *k,
                    found: v.kind(),
                });
            }
            if keys[..i].contains(k) {
                return Err(GraphError::DuplicateKey(*k));
            }
            Values::new().insert_raw(*k, *v)?;
        }
        if a.iter().chain(b.iter()).any(|x| !x.is_finite()) {
            return Err(GraphError::NonFinite("linear prior A or b".into()));
        }
        let noise = NoiseModel::unit(b.len());
        let gram = std::sync::Arc::new(a.tr_mul(&a));
        Ok(Self {
            keys,
            lin_point,
            a,
            b,
            noise,
            gram,
        })
    }

    pub fn a(&self) -> &DMatrix<f64> {
        &self.a
    }
    pub fn b(&self) -> &DVector<f64> {
        &self.b
    }
    pub fn linearization_point(&self) -> &[Var] {
        &self.lin_point
    }
}

impl Factor for DenseLinearPrior {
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
        let mut delta = DVector::zeros(self.a.ncols());
        let mut off = 0;
        for (k, lp) in self.keys.iter().zip(&self.lin_point) {
            let x = values.get_raw(*k)?;
            let d = lp.local(x).ok_or(GraphError::WrongVariableType {
                key: *k,
                found: x.kind(),
            })?;
            delta.rows_mut(off, d.len()).copy_from(&d);
            off += d.len();
        }
        if let Some(j) = jacobians {
            let mut off = 0;
            for (blk, k) in j.iter_mut().zip(&self.keys) {
                let d = k.kind.dim();
                blk.copy_from(&self.a.columns(off, d));
                off += d;
            }
        }
        Ok(&self.a * delta - &self.b)
    }
    fn export(&self) -> Json {
        let lp: Vec<Json> = self.lin_point.iter().map(var_json).collect();
        json!({"type": "linear_container",
               "keys": self.keys.iter().map(|k| k.to_string()).collect::<Vec<_>>(),
               "A": matrix_json(&self.a), "b": self.b.as_slice(), "linearization_point": lp})
    }
    fn gram(&self) -> Option<&std::sync::Arc<DMatrix<f64>>> {
        Some(&self.gram)
    }
}

/// Marginalises `keys` out of the factors that touch them, at `values`; returns the prior on
/// their separator (in key order). `Err` on unknown keys, when nothing touches them, when no
/// separator remains, or when `H_MM` is not positive definite.
pub fn marginalize(
    graph: &FactorGraph,
    values: &Values,
    keys: &[RawKey],
) -> Result<DenseLinearPrior, GraphError> {
    for k in keys {
        values.get_raw(*k)?;
    }
    let touching: Vec<&dyn Factor> = graph
        .factors()
        .iter()
        .map(|f| f.as_ref())
        .filter(|f| f.keys().iter().any(|k| keys.contains(k)))
        .collect();
    if touching.is_empty() {
        return Err(GraphError::SingularSystem(format!(
            "no factor touches {keys:?}"
        )));
    }
    let mut sep: Vec<RawKey> = touching
        .iter()
        .flat_map(|f| f.keys().iter().copied())
        .filter(|k| !keys.contains(k))
        .collect();
    sep.sort();
    sep.dedup();
    if sep.is_empty() {
        return Err(GraphError::InvalidParams(
            "marginalisation leaves no separator".into(),
        ));
    }
    // Landmarks that no touching factor shares with another landmark have block-diagonal
    // information: they are marginalised first, one 3×3 block at a time (a Schur complement,
    // as the solver eliminates them), then the remaining keys densely. Marginals do not depend
    // on the order; only the rounding does.
    let shared = shared_landmarks(touching.iter().map(|f| f.keys()));
    let (eliminated, dense): (Vec<RawKey>, Vec<RawKey>) = keys
        .iter()
        .partition(|k| k.kind == VarKind::Landmark && !shared.contains(*k));
    let reduced: Vec<RawKey> = dense.iter().chain(&sep).copied().collect();
    let nm: usize = dense.iter().map(|k| k.kind.dim()).sum();
    let ord = Ordering::split(&reduced, &eliminated);
    let lins = touching
        .iter()
        .map(|f| linearize_factor(*f, values))
        .collect::<Result<Vec<_>, _>>()?;
    let (h, g) = Assembly::marginal(&ord, &lins)?;
    let ns = h.nrows() - nm;
    let hmm = h.view((0, 0), (nm, nm)).into_owned();
    let hsm = h.view((nm, 0), (ns, nm)).into_owned();
    let chol = hmm
        .cholesky()
        .ok_or_else(|| GraphError::SingularSystem(format!("H_MM of {keys:?}")))?;
    let x = chol.solve(&hsm.transpose()); // H_MM⁻¹ H_MS
    let gm = g.rows(0, nm).into_owned();
    let lambda = h.view((nm, nm), (ns, ns)) - &hsm * &x;
    let eta = g.rows(nm, ns) - x.transpose() * gm;
    let lambda = (&lambda + lambda.transpose()) * 0.5;
    // faer's blocked symmetric eigensolver (eigenvalues ascending); any orthonormal basis
    // gives the same `AᵀA` and `Aᵀb`.
    let eig = faer::Mat::<f64>::from_fn(ns, ns, |i, j| lambda[(i, j)])
        .self_adjoint_eigen(faer::Side::Lower)
        .map_err(|e| GraphError::SingularSystem(format!("marginal eigendecomposition: {e:?}")))?;
    let (eigenvalues, vectors) = (eig.S().column_vector(), eig.U());
    let max = (0..ns).map(|i| eigenvalues[i]).fold(0.0, f64::max);
    let keep: Vec<usize> = (0..ns)
        .filter(|&i| eigenvalues[i] > MARGINAL_RANK_RTOL * max)
        .collect();
    if keep.is_empty() {
        return Err(GraphError::SingularSystem(
            "marginal information is zero".into(),
        ));
    }
    let mut a = DMatrix::zeros(keep.len(), ns);
    let mut b = DVector::zeros(keep.len());
    for (row, &i) in keep.iter().enumerate() {
        let s = eigenvalues[i].sqrt();
        let v = vectors.col(i);
        let mut dot = 0.0;
        for r in 0..ns {
            a[(row, r)] = v[r] * s;
            dot += v[r] * eta[r];
        }
        b[row] = -dot / s;
    }
    let lin_point = sep
        .iter()
        .map(|k| values.get_raw(*k).copied())
        .collect::<Result<Vec<_>, _>>()?;
    DenseLinearPrior::new(sep, lin_point, a, b)
}

impl FactorGraph {
    /// Marginalises `keys`: replaces the factors touching them by their [`DenseLinearPrior`]
    /// and removes them from `values`. Returns the prior's factor index.
    pub fn marginalize_out(
        &mut self,
        values: &mut Values,
        keys: &[RawKey],
    ) -> Result<usize, GraphError> {
        let prior = marginalize(self, values, keys)?;
        self.take_factors(|f| f.keys().iter().any(|k| keys.contains(k)));
        for k in keys {
            values.remove(*k);
        }
        self.add(prior)
    }
}
