//! Levenberg–Marquardt as gtsam 4.3.0's `LevenbergMarquardtOptimizer` runs it by default.
//!
//! Per outer iteration: linearise at the current values (whitened, robust-reweighted), then
//! try λ: solve `(H + λI) δ = −g` (landmarks Schur-eliminated, see `system.rs`); if the
//! linearised cost change `L = ½Σ‖r‖² − ½Σ‖Aδ + r‖²` is ≥ 0, retract and evaluate the new
//! cost; the step is accepted when `L > ε·½Σ‖r‖²` and the model fidelity `ΔF / L >
//! min_model_fidelity`, then λ ← max(λ_lower, λ / factor); otherwise λ ← λ·factor and retry
//! until λ ≥ λ_upper, except that a tiny cost change (`|ΔF| < relative_error_tol · F`) ends
//! the inner loop. The outer loop stops as gtsam's `checkConvergence` does (cost ≤
//! `error_tol`, relative decrease < `relative_error_tol`, absolute decrease <
//! `absolute_error_tol`) or at `max_iterations` successful steps.
//!
//! One deliberate difference: when the inner loop gives up at λ_upper, vistir stops
//! ([`Termination::LambdaUpperBound`]); gtsam would evaluate its convergence test on the
//! unchanged cost, which stops too unless both tolerances are 0.

use super::system::{Assembly, Ordering};
use super::{FactorGraph, GraphError, Linearized, Values, linearize_all};

/// LM settings; `Default` is gtsam's `LevenbergMarquardtParams()`.
#[derive(Clone, Debug, PartialEq)]
pub struct LmParams {
    /// Initial damping λ (gtsam `lambdaInitial`, 1e-5).
    pub lambda_initial: f64,
    /// λ multiplier on rejection and divisor on acceptance (gtsam `lambdaFactor`, 10).
    pub lambda_factor: f64,
    /// Give up when λ reaches this (gtsam `lambdaUpperBound`, 1e5).
    pub lambda_upper_bound: f64,
    /// Floor for λ after an accepted step (gtsam `lambdaLowerBound`, 0).
    pub lambda_lower_bound: f64,
    /// Minimum actual/predicted cost-decrease ratio to accept (gtsam `minModelFidelity`, 1e-3).
    pub min_model_fidelity: f64,
    /// Maximum accepted steps (gtsam `maxIterations`, 100).
    pub max_iterations: usize,
    /// Stop when the relative cost decrease is below this (gtsam `relativeErrorTol`, 1e-5).
    pub relative_error_tol: f64,
    /// Stop when the absolute cost decrease is below this (gtsam `absoluteErrorTol`, 1e-5).
    pub absolute_error_tol: f64,
    /// Stop when the cost is at most this (gtsam `errorTol`, 0).
    pub error_tol: f64,
    /// Eliminate landmarks by Schur complement (true); false solves the full system with the
    /// same sparse Cholesky (for cross-checks).
    pub schur: bool,
}

impl Default for LmParams {
    fn default() -> Self {
        Self {
            lambda_initial: 1e-5,
            lambda_factor: 10.0,
            lambda_upper_bound: 1e5,
            lambda_lower_bound: 0.0,
            min_model_fidelity: 1e-3,
            max_iterations: 100,
            relative_error_tol: 1e-5,
            absolute_error_tol: 1e-5,
            error_tol: 0.0,
            schur: true,
        }
    }
}

/// Why the optimiser stopped.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Termination {
    /// Cost ≤ `error_tol`.
    ErrorBelowThreshold,
    /// Relative or absolute decrease below tolerance (incl. the tiny-change inner stop).
    Converged,
    /// `max_iterations` accepted steps.
    MaxIterations,
    /// No acceptable step up to `lambda_upper_bound`.
    LambdaUpperBound,
}

/// What the optimiser did.
#[derive(Clone, Debug, PartialEq)]
pub struct LmReport {
    /// Accepted steps (gtsam `iterations()`).
    pub iterations: usize,
    /// λ trials, accepted or not (gtsam `getInnerIterations()`).
    pub inner_iterations: usize,
    pub initial_cost: f64,
    pub final_cost: f64,
    pub final_lambda: f64,
    /// Cost after each outer iteration, starting with the initial cost.
    pub cost_history: Vec<f64>,
    pub termination: Termination,
    /// Landmarks eliminated by the Schur complement, and the reduced system's size.
    pub eliminated_landmarks: usize,
    pub reduced_dim: usize,
}

fn check_params(p: &LmParams) -> Result<(), GraphError> {
    let ok = p.lambda_initial.is_finite()
        && p.lambda_initial >= 0.0
        && p.lambda_factor.is_finite()
        && p.lambda_factor > 1.0
        && p.lambda_lower_bound >= 0.0
        && p.lambda_upper_bound > p.lambda_lower_bound
        && p.min_model_fidelity.is_finite()
        && p.relative_error_tol >= 0.0
        && p.absolute_error_tol >= 0.0
        && !p.error_tol.is_nan();
    if ok {
        Ok(())
    } else {
        Err(GraphError::InvalidParams(format!("{p:?}")))
    }
}

/// Minimises the graph's cost from `initial`. `Err` on unknown keys, wrong variable kinds,
/// non-finite residuals, invalid parameters, or a system that stays singular (only possible
/// with λ = 0).
pub fn optimize(
    graph: &FactorGraph,
    initial: &Values,
    params: &LmParams,
) -> Result<(Values, LmReport), GraphError> {
    check_params(params)?;
    let mut values = initial.clone();
    let mut error = graph.cost(&values)?;
    let mut report = LmReport {
        iterations: 0,
        inner_iterations: 0,
        initial_cost: error,
        final_cost: error,
        final_lambda: params.lambda_initial,
        cost_history: vec![error],
        termination: Termination::ErrorBelowThreshold,
        eliminated_landmarks: 0,
        reduced_dim: 0,
    };
    if error <= params.error_tol {
        return Ok((values, report));
    }
    let mut lambda = params.lambda_initial;
    let mut lins: Vec<Linearized> = Vec::new();
    loop {
        let current = error;
        linearize_all(graph, &values, &mut lins)?;
        let ord = Ordering::new(&values, &lins, params.schur);
        report.eliminated_landmarks = ord.n_eliminated();
        report.reduced_dim = ord.n_reduced();
        let asm = Assembly::new(&ord, &lins)?;
        let mut gave_up = false;
        let mut small_change = false;
        loop {
            let (mut success, mut stop) = (false, false);
            let mut candidate = None;
            let solved = asm.solve(&ord, lambda);
            if let Ok(step) = &solved {
                let (old_lin, new_lin) = step.linear_errors(&ord, &lins);
                let lin_change = old_lin - new_lin;
                if lin_change >= 0.0 {
                    let new_values = step.retract(&ord, &values)?;
                    // A non-finite trial cost (e.g. NaN from a wild step) is a failed trial.
                    let new_error = graph.cost(&new_values).unwrap_or(f64::INFINITY);
                    let change = error - new_error;
                    if lin_change > f64::EPSILON * old_lin {
                        let fidelity = change / lin_change;
                        success = fidelity > params.min_model_fidelity;
                    }
                    if change.abs() < params.relative_error_tol * error {
                        stop = true;
                    }
                    candidate = Some((new_values, new_error));
                }
            }
            report.inner_iterations += 1;
            if success {
                let (v, e) = candidate.ok_or_else(|| {
                    GraphError::SingularSystem("accepted step without values".into())
                })?;
                values = v;
                error = e;
                lambda = (lambda / params.lambda_factor).max(params.lambda_lower_bound);
                report.iterations += 1;
                break;
            } else if !stop {
                let next = lambda * params.lambda_factor;
                if let Err(e) = &solved
                    && next <= lambda
                {
                    return Err(e.clone());
                }
                lambda = next;
                if lambda >= params.lambda_upper_bound {
                    gave_up = true;
                    break;
                }
            } else {
                small_change = true;
                break;
            }
        }
        report.cost_history.push(error);
        report.final_cost = error;
        report.final_lambda = lambda;
        if gave_up {
            report.termination = Termination::LambdaUpperBound;
            break;
        }
        if report.iterations >= params.max_iterations {
            report.termination = Termination::MaxIterations;
            break;
        }
        if error <= params.error_tol {
            report.termination = Termination::ErrorBelowThreshold;
            break;
        }
        let abs_dec = current - error;
        let rel_dec = abs_dec / current;
        if (params.relative_error_tol > 0.0 && rel_dec < params.relative_error_tol)
            || abs_dec < params.absolute_error_tol
            || small_change && abs_dec <= 0.0
        {
            report.termination = Termination::Converged;
            break;
        }
        if !current.is_finite() {
            return Err(GraphError::NonFinite("cost".into()));
        }
    }
    Ok((values, report))
}

/// gtsam `BatchFixedLagSmoother`'s floor for λ (hard-coded there; `lambda_lower_bound` is not
/// read).
pub const FIXED_LAG_LAMBDA_LOWER_BOUND: f64 = 1e-10;

/// The Levenberg–Marquardt loop of gtsam 4.3's `BatchFixedLagSmoother::optimize`, with its
/// linearisation control: the estimate is `theta ⊕ delta`; the keys in `held` (the separator
/// of marginal priors, gtsam's `linearValues_` under `enforceConsistency`) stay at their value in
/// `held` in `theta` and move through `delta` only, so every factor is linearised at their
/// first estimate. Per iteration: linearise at `theta`, then try λ: solve the system damped
/// towards the current `delta` (`λ‖δ − delta‖²`), keep the step when the cost at `theta ⊕ δ`
/// decreases (no model-fidelity test), λ ← max(1e-10, λ/factor); otherwise λ ← λ·factor until
/// λ ≥ `lambda_upper_bound`. Stops by gtsam's `checkConvergence` or at `max_iterations`.
pub fn optimize_held(
    graph: &FactorGraph,
    theta: &mut Values,
    delta: &mut std::collections::BTreeMap<super::RawKey, nalgebra::DVector<f64>>,
    held: &Values,
    params: &LmParams,
) -> Result<LmReport, GraphError> {
    use nalgebra::DVector;
    check_params(params)?;
    let eval = |theta: &Values, delta: &std::collections::BTreeMap<_, DVector<f64>>| {
        let mut v = theta.clone();
        for (k, d) in delta {
            let x = theta.get_raw(*k)?.retract(d.as_slice());
            v.set(*k, x);
        }
        Ok::<Values, GraphError>(v)
    };
    let mut error = graph.cost(&eval(theta, delta)?)?;
    let mut report = LmReport {
        iterations: 0,
        inner_iterations: 0,
        initial_cost: error,
        final_cost: error,
        final_lambda: params.lambda_initial,
        cost_history: vec![error],
        termination: Termination::ErrorBelowThreshold,
        eliminated_landmarks: 0,
        reduced_dim: 0,
    };
    if error <= params.error_tol {
        return Ok(report);
    }
    let mut lambda = params.lambda_initial;
    let mut lins: Vec<Linearized> = Vec::new();
    loop {
        let previous = error;
        linearize_all(graph, theta, &mut lins)?;
        // Unknown u = δ − delta: the damping λ‖u‖² is then the standard one, and the
        // residual moves to r + A·delta.
        for lin in &mut lins {
            for (k, b) in lin.keys.iter().zip(&lin.blocks) {
                if let Some(d) = delta.get(k) {
                    lin.r.gemv(1.0, b, d, 1.0);
                }
            }
        }
        let ord = Ordering::new(theta, &lins, params.schur);
        report.eliminated_landmarks = ord.n_eliminated();
        report.reduced_dim = ord.n_reduced();
        let asm = Assembly::new(&ord, &lins)?;
        loop {
            report.inner_iterations += 1;
            let mut accepted = false;
            if let Ok(step) = asm.solve(&ord, lambda) {
                let mut candidate = theta.clone();
                let mut new_delta = std::collections::BTreeMap::new();
                for (k, x) in theta.iter() {
                    let mut d = match step.delta(&ord, *k) {
                        Some(u) => DVector::from_column_slice(u),
                        None => DVector::zeros(k.kind.dim()),
                    };
                    if let Some(old) = delta.get(k) {
                        d += old;
                    }
                    candidate.set(*k, x.retract(d.as_slice()));
                    if held.contains(*k) {
                        new_delta.insert(*k, d);
                    }
                }
                let new_error = graph.cost(&candidate).unwrap_or(f64::INFINITY);
                if new_error < error {
                    error = new_error;
                    for (k, v) in held.iter() {
                        candidate.set(*k, *v);
                    }
                    *theta = candidate;
                    *delta = new_delta;
                    lambda = (lambda / params.lambda_factor).max(FIXED_LAG_LAMBDA_LOWER_BOUND);
                    accepted = true;
                }
            }
            if accepted || lambda >= params.lambda_upper_bound {
                if !accepted {
                    report.termination = Termination::LambdaUpperBound;
                }
                break;
            }
            lambda *= params.lambda_factor;
        }
        report.iterations += 1;
        report.cost_history.push(error);
        report.final_cost = error;
        report.final_lambda = lambda;
        if report.iterations >= params.max_iterations {
            report.termination = Termination::MaxIterations;
            break;
        }
        // gtsam `checkConvergence`.
        if error <= params.error_tol {
            report.termination = Termination::ErrorBelowThreshold;
            break;
        }
        let decrease = previous - error;
        if (params.relative_error_tol > 0.0 && decrease / previous <= params.relative_error_tol)
            || decrease <= params.absolute_error_tol
        {
            if report.termination != Termination::LambdaUpperBound {
                report.termination = Termination::Converged;
            }
            break;
        }
        if !previous.is_finite() {
            return Err(GraphError::NonFinite("cost".into()));
        }
    }
    Ok(report)
}
