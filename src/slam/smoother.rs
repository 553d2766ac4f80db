//! A fixed-lag smoother with gtsam 4.3.0's `BatchFixedLagSmoother` semantics.
//!
//! Every key carries a timestamp (the VIO uses keyframe indices). [`FixedLagSmoother::update`]
//! does what gtsam's `update(newFactors, newTheta, timestamps)` does, in the same order:
//!
//! 1. add the new values and factors, set or move the given keys' timestamps (a landmark
//!    re-observed gets a later one);
//! 2. find the keys whose timestamp is **strictly below** `latest − lag`, `latest` being the
//!    largest timestamp held (gtsam `findKeysBefore`);
//! 3. optimise the whole window with gtsam's smoother LM loop
//!    ([`crate::slam::graph::optimize_held`] with [`SmootherParams::lm`]: identity damping
//!    towards the current offset, a step is kept when the cost decreases, λ floor 1e-10);
//! 4. marginalise the expired keys at the linearisation point: the factors touching them are
//!    replaced by one [`DenseLinearPrior`] on their separator (gtsam: `LinearContainerFactor`s
//!    from `eliminatePartialMultifrontal`, the same information), linearised once and kept;
//!    and, as gtsam's `enforceConsistency` (on by default), the prior's keys are **held** at
//!    that linearisation point from then on: every factor is linearised there (first-estimate
//!    Jacobians) and the key's estimate is `lin ⊕ δ`.
//!
//! **Landmarks**, with [`LandmarkLinks::Marginalize`] (the default, gtsam's rule), are treated
//! like any other key: they leave the window when *their own* timestamp expires. A landmark
//! observed by a marginalised pose but re-stamped later stays, and its observations from that
//! pose live on inside the dense prior (which then links the landmark to the pose's
//! separator). That is exact but costly: the prior grows by three dimensions per landmark the
//! pose saw, and every landmark in it leaves the Schur elimination — on the synthetic
//! 15m-range run (~140 landmarks per frame) the VIO's update took a median of 0.4 s at 60
//! frames and 2.2 s (43 s at worst) at 200. With [`LandmarkLinks::MarginalizeWithExpired`]
//! (the VIO's choice) the landmarks an expiring key shares a factor with go with it, all
//! their factors included, as a smart-factor smoother (Kimera's) marginalises a smart factor
//! whose oldest pose leaves: the prior stays on the window's non-landmark keys and every
//! landmark stays eliminable. A key that no factor touches when it expires is simply dropped
//! (gtsam erases it too); a marginalisation that leaves no separator (everything expired at
//! once) drops the factors without a prior.
//!
//! **Bad input** is refused before anything changes (the smoother is left as it was, checked by
//! `tests/smoother_gtsam.rs`): a new
//! value whose key already exists, a new key without a timestamp, a timestamp for a key that
//! exists nowhere, a non-finite timestamp or value, a factor touching an unknown key or
//! repeating one, a non-finite residual at the current estimate.
//!
//! # Agreement with gtsam
//!
//! The only structural difference is that gtsam may keep several marginal factors (one per
//! clique of the eliminated graph) where vistir keeps one dense prior: the same information,
//! so the same costs up to a constant. Measured in `tests/smoother_gtsam.rs` (45 updates, lag 5,
//! 225 keys marginalised, poses/velocities/biases with `ImuFactor`s, `CombinedImuFactor`s,
//! bias and pose betweens, 135 landmarks with plain and Huber reprojections, re-stamped as
//! they are re-observed): after every update the window holds the same keys as gtsam's and
//! the estimates agree to 1.8e-9 m / 1.0e-10 rad for poses and 6.1e-9 for the other
//! variables (tolerances 1e-8 m, 1e-9 rad, 3e-8; the issue asks 1e-4), while gtsam's held keys
//! sit up to 0.27 from their linearisation point — without the first-estimate rule the two
//! differ by up to 0.96 m on the same sequence. [`LandmarkLinks::MarginalizeWithExpired`] on
//! the same sequence equals gtsam's rule with the linked landmarks re-stamped to expire at
//! once, to 5.6e-17 (117 landmarks marginalised early). Cost: every LM trial evaluates the
//! whole window; the solve eliminates the landmarks by Schur complement and factors the
//! reduced system dense (up to 2000 scalars) or sparse ([`crate::slam::graph`]).

use std::collections::BTreeMap;

use nalgebra::DVector;

use super::graph::values::VarKind;
use super::graph::{
    DenseLinearPrior, Factor, FactorGraph, GraphError, LmParams, LmReport, RawKey, Values,
    marginalize, optimize_held,
};

/// What happens, when keys expire, to their factors with landmarks that stay in the window.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum LandmarkLinks {
    /// gtsam's rule: marginalised with the expired keys, so the dense prior links the staying
    /// landmarks to the separator (exact, but the prior grows with every landmark the expired
    /// pose saw, and those landmarks can no longer be Schur-eliminated). The default.
    Marginalize,
    /// The staying landmarks linked to an expired key are marginalised with it, all their
    /// factors included — as a fixed-lag smoother over smart factors does (Kimera-VIO): the
    /// prior then links only the window's non-landmark keys their other observations touch,
    /// every landmark left stays Schur-eliminable, and no information is dropped. The
    /// landmarks go earlier than their timestamps ([`SmootherReport::also_marginalized`]);
    /// a VIO re-triangulates their tracks from new observations. Equal to
    /// [`LandmarkLinks::Marginalize`] with those landmarks re-stamped to expire now
    /// (`tests/smoother_gtsam.rs`).
    MarginalizeWithExpired,
}

/// Settings of the fixed-lag smoother.
#[derive(Clone, Debug, PartialEq)]
pub struct SmootherParams {
    /// Window length in timestamp units: keys older than `latest − lag` are marginalised.
    /// Default 25 (the VIO stamps keys with keyframe indices: 25 keyframes).
    pub lag: f64,
    /// The optimiser run at every update. Default gtsam's `LevenbergMarquardtParams()`.
    pub lm: LmParams,
    /// Expired keys' factors with staying landmarks. Default [`LandmarkLinks::Marginalize`]
    /// (gtsam's).
    pub landmark_links: LandmarkLinks,
}

impl Default for SmootherParams {
    fn default() -> Self {
        Self {
            lag: 25.0,
            lm: LmParams::default(),
            landmark_links: LandmarkLinks::Marginalize,
        }
    }
}

/// What one update did.
#[derive(Clone, Debug, PartialEq)]
pub struct SmootherReport {
    /// The optimiser's report (`None` when the window held no factor).
    pub lm: Option<LmReport>,
    /// Keys marginalised after the optimisation, sorted.
    pub marginalized: Vec<RawKey>,
    /// With [`LandmarkLinks::MarginalizeWithExpired`]: the staying landmarks marginalised
    /// with the expired keys, sorted.
    pub also_marginalized: Vec<RawKey>,
    /// Variables and factors left in the window.
    pub n_variables: usize,
    pub n_factors: usize,
}

/// gtsam `BatchFixedLagSmoother` (module doc).
#[derive(Debug)]
pub struct FixedLagSmoother {
    params: SmootherParams,
    graph: FactorGraph,
    /// `theta ⊕ delta`.
    estimate: Values,
    /// The linearisation point (gtsam `theta_`).
    theta: Values,
    /// Offsets of the held keys from their linearisation point (gtsam `delta_`).
    delta: BTreeMap<RawKey, DVector<f64>>,
    /// Keys of marginal priors, held at their linearisation point (gtsam `linearValues_`).
    held: Values,
    timestamps: BTreeMap<RawKey, f64>,
}

impl FixedLagSmoother {
    /// `Err(InvalidParams)` when the lag is negative or not finite.
    pub fn new(params: SmootherParams) -> Result<Self, GraphError> {
        if !(params.lag.is_finite() && params.lag >= 0.0) {
            return Err(GraphError::InvalidParams(format!(
                "smoother lag must be finite and >= 0, got {}",
                params.lag
            )));
        }
        Ok(Self {
            params,
            graph: FactorGraph::new(),
            estimate: Values::new(),
            theta: Values::new(),
            delta: BTreeMap::new(),
            held: Values::new(),
            timestamps: BTreeMap::new(),
        })
    }

    pub fn params(&self) -> &SmootherParams {
        &self.params
    }
    /// The current estimate of every key in the window.
    pub fn estimate(&self) -> &Values {
        &self.estimate
    }
    /// The timestamp of every key in the window.
    pub fn timestamps(&self) -> &BTreeMap<RawKey, f64> {
        &self.timestamps
    }
    /// The factors of the window (marginal priors included).
    pub fn graph(&self) -> &FactorGraph {
        &self.graph
    }

    /// Adds factors, values and timestamps, optimises, marginalises what fell out of the lag
    /// (module doc). Bad input is an `Err` with nothing changed; an `Err` from the solve or the
    /// marginalisation itself (e.g. an expired landmark seen once: `SingularSystem`) comes after
    /// the new factors and values were added.
    pub fn update(
        &mut self,
        new_factors: Vec<Box<dyn Factor>>,
        new_values: Values,
        timestamps: &[(RawKey, f64)],
    ) -> Result<SmootherReport, GraphError> {
        // Validate against a copy of the state, then commit.
        let mut values = self.estimate.clone();
        for (k, v) in new_values.iter() {
            if values.contains(*k) {
                return Err(GraphError::InvalidParams(format!(
                    "new value for {k}, which is already in the smoother"
                )));
            }
            values.insert_raw(*k, *v)?;
        }
        let mut stamps = self.timestamps.clone();
        for (k, t) in timestamps {
            if !t.is_finite() {
                return Err(GraphError::NonFinite(format!("timestamp of {k}")));
            }
            if !values.contains(*k) {
                return Err(GraphError::UnknownKey(*k));
            }
            stamps.insert(*k, *t);
        }
        for k in new_values.keys() {
            if !stamps.contains_key(&k) {
                return Err(GraphError::InvalidParams(format!(
                    "new key {k} has no timestamp"
                )));
            }
        }
        let mut check = FactorGraph::new();
        for f in new_factors {
            check.add_boxed(f)?;
        }
        check.check(&values)?;
        for f in check.take_factors(|_| true) {
            self.graph.add_boxed(f)?;
        }
        for (k, v) in new_values.iter() {
            self.theta.insert_raw(*k, *v)?;
        }
        self.estimate = values;
        self.timestamps = stamps;

        let latest = self
            .timestamps
            .values()
            .copied()
            .fold(f64::NEG_INFINITY, f64::max);
        let cutoff = latest - self.params.lag;
        let expired: Vec<RawKey> = self
            .timestamps
            .iter()
            .filter(|(_, t)| **t < cutoff)
            .map(|(k, _)| *k)
            .collect();

        let lm = if self.graph.is_empty() {
            None
        } else {
            let report = optimize_held(
                &self.graph,
                &mut self.theta,
                &mut self.delta,
                &self.held,
                &self.params.lm,
            )?;
            self.refresh_estimate()?;
            Some(report)
        };
        let mut also_marginalized = Vec::new();
        if !expired.is_empty() {
            match self.params.landmark_links {
                LandmarkLinks::Marginalize => self.marginalize(&expired)?,
                LandmarkLinks::MarginalizeWithExpired => {
                    also_marginalized = self.linked_landmarks(&expired);
                    let mut all = expired.clone();
                    all.extend(also_marginalized.iter().copied());
                    self.marginalize(&all)?;
                }
            }
        }
        Ok(SmootherReport {
            lm,
            marginalized: expired,
            also_marginalized,
            n_variables: self.estimate.len(),
            n_factors: self.graph.len(),
        })
    }

    fn refresh_estimate(&mut self) -> Result<(), GraphError> {
        let mut est = self.theta.clone();
        for (k, d) in &self.delta {
            est.insert_raw(*k, self.theta.get_raw(*k)?.retract(d.as_slice()))?;
        }
        self.estimate = est;
        Ok(())
    }

    /// The staying landmarks that share a factor with an `expired` key, sorted.
    fn linked_landmarks(&self, expired: &[RawKey]) -> Vec<RawKey> {
        let mut out = std::collections::BTreeSet::new();
        for f in self.graph.factors() {
            if f.keys().iter().any(|k| expired.contains(k)) {
                out.extend(f.keys().iter().copied().filter(|k| {
                    k.kind == VarKind::Landmark && !expired.contains(k) && !self.held.contains(*k)
                }));
            }
        }
        out.into_iter().collect()
    }

    /// Replaces the factors touching `keys` by their marginal on the separator, linearised at
    /// the linearisation point (gtsam: at `theta_`), drops the keys, and holds the prior's keys
    /// at their linearisation point from now on.
    fn marginalize(&mut self, keys: &[RawKey]) -> Result<(), GraphError> {
        let touches = |f: &dyn Factor| f.keys().iter().any(|k| keys.contains(k));
        let has_separator = self
            .graph
            .factors()
            .iter()
            .filter(|f| touches(f.as_ref()))
            .any(|f| f.keys().iter().any(|k| !keys.contains(k)));
        let prior: Option<DenseLinearPrior> = if has_separator {
            match marginalize(&self.graph, &self.theta, keys) {
                Ok(p) => Some(p),
                // Nothing to keep: the removed factors carried no information on the separator.
                Err(GraphError::SingularSystem(msg)) if msg.contains("marginal information") => {
                    None
                }
                Err(e) => return Err(e),
            }
        } else {
            None
        };
        self.graph.take_factors(touches);
        for k in keys {
            self.estimate.remove(*k);
            self.theta.remove(*k);
            self.delta.remove(k);
            self.held.remove(*k);
            self.timestamps.remove(k);
        }
        if let Some(p) = prior {
            for k in Factor::keys(&p) {
                if !self.held.contains(*k) {
                    self.held.insert_raw(*k, *self.theta.get_raw(*k)?)?;
                }
            }
            self.graph.add(p)?;
        }
        Ok(())
    }
}
