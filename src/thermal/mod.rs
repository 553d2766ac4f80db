//! The target's temperatures: a lumped-node thermal model driven by the scenario's Sun, Earth
//! and shadow, and the seeded emission texture laid over its surfaces.
//!
//! **Nodes.** Every [`Part`](crate::render::Part) of a [`TargetModel`] is one isothermal node `i` of heat capacity
//! `C_i`, dissipating `P_i` inside. Its radiating surfaces are its triangles; since every part
//! is a closed outward-oriented solid, each triangle is one side facing space. Triangles of a
//! node are grouped into [`Facet`]s by normal (a cube map of [`NORMAL_BINS_PER_CUBE_FACE`]²
//! cells per face, ≲ 3.6° wide) summing `α·A` and `ε·A`, so a crinkled blanket of thousands of
//! triangles costs a few dozen facets. A cell absorbs as one flat facet along its summed area
//! vector, exact for the direct Sun unless the terminator crosses the cell.
//!
//! **Energy balance** of node `i` (Gilmore, *Spacecraft Thermal Control Handbook*, ch. 2):
//!
//! ```text
//! C_i dT_i/dt = Σ_f α_f A_f (S·λ·max(0, n_f·ŝ) + E_alb(n_f))     direct Sun, Earth albedo
//!             + Σ_f ε_f A_f E_IR(n_f)                             Earth IR (grey body: α_IR = ε)
//!             + P_i                                               internal dissipation
//!             − σ (Σ_f ε_f A_f) (T_i⁴ − T_space⁴)                 emission to deep space
//!             + Σ_j G_ij (T_j − T_i)                              conductive links
//! ```
//!
//! with `S` the solar constant, `λ` the lit fraction (1 sunlit … 0 umbra), `ŝ` the unit vector
//! towards the Sun in body axes, `E_alb`, `E_IR` the Earth's irradiance on a surface of normal
//! `n` from [`EarthLight`] (the view factor of the spherical Earth from the orbit radius, no
//! shadowing by the target itself) and [`T_SPACE_K`] = 3 K.
//!
//! **Neglected**, knowingly: radiation exchanged between the target's own surfaces (a face
//! that sees the bus radiates as if it saw space, and the bus's shadow on an array is not
//! modelled: every facet with `n·ŝ > 0` is lit); the inside of multi-layer insulation (an
//! MLI-covered part is one node whose faces radiate with the blanket's effective α and ε, so the
//! outer layer's own fast swing is not there); temperature gradients within a part (one node,
//! one temperature; [`EmissionField`] paints the small spatial variations on top); the Earth's
//! oblateness and the orbit's small eccentricity in the view factor (the scenario's semi-major
//! axis is the distance).
//!
//! **Integration.** The absorbed external power of every node is computed once per input time
//! (the truth frames, 10 s apart) into [`HeatInputs`] and is linear in between; that is where
//! the cost is (Earth irradiance per facet). Between two input times the network is stepped by
//! classical RK4 with an integer number of equal substeps no longer than
//! [`ThermalParams::max_step_s`] and [`ThermalParams::step_per_time_constant`] times the
//! shortest time constant `C_i / (4σ ε_iA_i T_ref³ + Σ_j G_ij)` at [`STIFFNESS_REFERENCE_K`]
//! (RK4 is stable to `h/τ < 2.78`; 0.1 keeps its error in the microkelvins). Conduction moves heat
//! between nodes antisymmetrically, so the integrator conserves `Σ C_i T_i` exactly up to the
//! absorbed and emitted power.
//!
//! **Spin-up.** The scenario starts from an orbit-periodic state: the first orbit's inputs
//! `[t₀, t₀ + P)`, closed with the input at `t₀` so they repeat without a jump, are integrated
//! over and over from the network's steady state under the orbit-averaged input until the
//! state repeats: `max_i |T_i(P) − T_i(0)|` and the distance to the periodic state it implies,
//! `r·ρ/(1 − ρ)` with `ρ` the measured contraction per orbit, are both below
//! [`ThermalParams::spin_up_tolerance_k`] (default [`SPIN_UP_TOLERANCE_K`]). A slow bus
//! (τ of a few orbits) needs ten to twenty orbits; each costs a few milliseconds.
//!
//! **Measured** in `tests/thermal.rs` (printed with `--nocapture`): a single-sided plate settles
//! within 3.5e-12 K of `α S cos θ = ε σ (T⁴ − T_space⁴)` at 0°, 60° and 80° (the issue asks for
//! 0.1 K); a night-side plate facing the Earth within 3e-14 K of `E_IR = σT⁴`; two linked nodes
//! follow the closed-form conduction decay within 1.3e-5 K at the 10 s step, and `Σ C ΔT`
//! matches `∫ (absorbed − emitted) dt` to 1.3e-14 relative; a quarter of the default step moves
//! no temperature of the 15 m scenario by more than 1.3e-6 K; a crinkled blanket (normals over
//! ±20°, 3,200 triangles in 41 facets) absorbs within 1.5e-4 of its triangles one by one; in
//! the 15 m scenario a CloudSat-like target's wings (2.5 kg/m²) cool 108 K in the first 10 min
//! of eclipse while its bus (2e5 J/K under MLI) changes 0.9 K, and the spin-up converges in 17
//! orbits to within 8e-3 K of the state 150 orbits later. The emission texture's standard
//! deviation over 40,000 points is within 0.6 % of `amplitude_k`, its correlation 0.9995 at
//! 0.02 `scale_m`, 0.36–0.37 at `scale_m` and 0.01 at 5 `scale_m`; a call costs ≈ 50 ns on the
//! project's 2-core machine.

mod emission;

pub use emission::EmissionField;

use std::collections::BTreeMap;

use nalgebra::{DMatrix, DVector, Vector3};
use rayon::prelude::*;

use crate::frames::Target;
use crate::orbit::orbital_period;
use crate::render::earth::{DEFAULT_RINGS, EarthLight, EarthParams};
use crate::render::{Link, TargetModel};
use crate::scenario::{Scenario, TruthSeries};

/// Stefan–Boltzmann constant, W/(m²·K⁴) (CODATA 2018, exact).
pub const STEFAN_BOLTZMANN_W_M2_K4: f64 = 5.670_374_419e-8;
/// Temperature of deep space seen by every surface, K (SPECS §10).
pub const T_SPACE_K: f64 = 3.0;
/// Default bound on `T(P) − T(0)` and on the implied distance to the periodic state, K.
pub const SPIN_UP_TOLERANCE_K: f64 = 0.01;
/// Default cap on spin-up orbits; a node with τ of 20 orbits still converges within it.
pub const MAX_SPIN_UP_ORBITS: usize = 400;
/// Per-orbit contraction above which the spin-up extrapolates the slow tail (see
/// [`ThermalModel::periodic_state`]).
pub const SPIN_UP_EXTRAPOLATE_ABOVE: f64 = 0.9;
/// Cube-map cells per face edge for grouping triangles by normal (cells ≲ 3.6° wide).
pub const NORMAL_BINS_PER_CUBE_FACE: usize = 16;
/// Temperature at which the step is sized to the fastest node: hotter than any sunlit surface
/// with α/ε ≤ 3 radiating from one side (≈ 470 K), so the step is safe at any real state.
pub const STIFFNESS_REFERENCE_K: f64 = 500.0;
/// Shortest substep the integrator accepts, s; a node needing less is rejected as too stiff
/// (a parameter error, e.g. a heat capacity in kJ/K entered as J/K).
pub const MIN_STEP_S: f64 = 1e-3;

/// Why a thermal model could not be built or run. Parts and links are named by name and index.
#[derive(Debug, thiserror::Error)]
pub enum ThermalError {
    #[error("triangle {triangle}: {what} index {index} is out of range ({count} available)")]
    TriangleIndex {
        triangle: usize,
        what: &'static str,
        index: usize,
        count: usize,
    },
    #[error(
        "material `{material}` (used by part `{part}`): {property} = {value} is outside [0, 1]"
    )]
    Optics {
        material: String,
        part: String,
        property: &'static str,
        value: f64,
    },
    #[error("part `{part}` (#{index}): {field} = {value} must be {requirement}")]
    Part {
        part: String,
        index: usize,
        field: &'static str,
        value: f64,
        requirement: &'static str,
    },
    #[error(
        "part `{part}` (#{index}) has no triangles and no conductive link, so no way to exchange heat"
    )]
    EmptyPart { part: String, index: usize },
    #[error("link #{link} (`{a}` – `{b}`): {reason}")]
    Link {
        link: usize,
        a: String,
        b: String,
        reason: String,
    },
    #[error("thermal parameter `{field}`: {reason}")]
    Params { field: &'static str, reason: String },
    #[error("emission texture: {field} = {value} must be {requirement}")]
    Texture {
        field: &'static str,
        value: f64,
        requirement: &'static str,
    },
    #[error("heat inputs: sample {index} has {got} nodes, the model has {expected}")]
    InputNodes {
        index: usize,
        expected: usize,
        got: usize,
    },
    #[error("heat inputs: sample {index} at t = {t_s} s does not follow t = {previous_s} s")]
    InputTimes {
        index: usize,
        t_s: f64,
        previous_s: f64,
    },
    #[error("initial state has {got} temperatures, the model has {expected} nodes")]
    InitialState { expected: usize, got: usize },
    #[error(
        "the inputs span {span_s:.1} s, less than the {period_s:.1} s orbit the spin-up repeats"
    )]
    ShorterThanOrbit { span_s: f64, period_s: f64 },
    #[error(
        "part `{part}`: time constant {time_constant_s:.3e} s at {STIFFNESS_REFERENCE_K} K needs a step below the {MIN_STEP_S} s minimum"
    )]
    Stiff { part: String, time_constant_s: f64 },
    #[error("part `{part}`: no steady state ({reason})")]
    NoSteadyState { part: String, reason: &'static str },
    #[error(
        "spin-up did not converge in {orbits} orbits: part `{part}` still changes by {residual_k:.3e} K per orbit"
    )]
    SpinUp {
        orbits: usize,
        part: String,
        residual_k: f64,
    },
    #[error(
        "part `{part}` reached T = {temperature_k} K at t = {t_s:.1} s; the integration diverged"
    )]
    Diverged {
        part: String,
        t_s: f64,
        temperature_k: f64,
    },
}

/// How the thermal network is integrated (one options struct, defaults in `Default`).
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ThermalParams {
    /// Longest RK4 substep, s, > 0.
    pub max_step_s: f64,
    /// Substep as a fraction of the shortest node time constant at [`STIFFNESS_REFERENCE_K`],
    /// in (0, 1].
    pub step_per_time_constant: f64,
    /// Spin-up stops when `T(P) − T(0)` and the implied distance to the periodic state are both
    /// below this, K, > 0.
    pub spin_up_tolerance_k: f64,
    /// Most orbits the spin-up may take, ≥ 1.
    pub max_spin_up_orbits: usize,
    /// Rings of the Earth's quadrature ([`EarthLight::new`]), ≥ 1.
    pub earth_rings: usize,
}

impl Default for ThermalParams {
    fn default() -> Self {
        Self {
            max_step_s: 10.0,
            step_per_time_constant: 0.1,
            spin_up_tolerance_k: SPIN_UP_TOLERANCE_K,
            max_spin_up_orbits: MAX_SPIN_UP_ORBITS,
            earth_rings: DEFAULT_RINGS,
        }
    }
}

impl ThermalParams {
    pub fn validate(&self) -> Result<(), ThermalError> {
        let bad = |field, reason: &str| {
            Err(ThermalError::Params {
                field,
                reason: reason.to_string(),
            })
        };
        if !(self.max_step_s > 0.0 && self.max_step_s.is_finite()) {
            return bad("max_step_s", "must be finite and > 0");
        }
        if !(self.step_per_time_constant > 0.0 && self.step_per_time_constant <= 1.0) {
            return bad("step_per_time_constant", "must be in (0, 1]");
        }
        if !(self.spin_up_tolerance_k > 0.0 && self.spin_up_tolerance_k.is_finite()) {
            return bad("spin_up_tolerance_k", "must be finite and > 0");
        }
        if self.max_spin_up_orbits == 0 {
            return bad("max_spin_up_orbits", "must be ≥ 1");
        }
        if self.earth_rings == 0 {
            return bad("earth_rings", "must be ≥ 1");
        }
        Ok(())
    }
}

/// Triangles of one node sharing a normal cell.
///
/// They absorb as one flat facet of normal `n̄ = ΣA·n / |ΣA·n|` and area `|ΣA·n|`, i.e. with
/// each sum below scaled by [`Facet::projection`]: exact for the direct Sun whenever the whole
/// cell is lit (`Σ A max(0, n·ŝ) = ΣA·n · ŝ`), and for any irradiance linear in `n`. They emit
/// with their full area.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Facet {
    /// Unit outward normal `n̄`, body axes.
    pub normal: Vector3<f64>,
    /// Σ α·A, m².
    pub absorbing_area_m2: f64,
    /// Σ ε·A, m².
    pub emitting_area_m2: f64,
    /// `|ΣA·n| / ΣA`, 1 for a flat cell, slightly less for a crinkled one.
    pub projection: f64,
}

/// One thermal node (a part of the target).
#[derive(Clone, Debug, PartialEq)]
pub struct ThermalNode {
    pub name: String,
    /// C, J/K.
    pub heat_capacity_j_per_k: f64,
    /// P, W.
    pub internal_power_w: f64,
    /// Σ ε·A over all its facets, m².
    pub emitting_area_m2: f64,
    /// Its surfaces grouped by normal, in cube-map cell order.
    pub facets: Vec<Facet>,
}

/// The thermal network of a target: its nodes and conductive links (validated).
#[derive(Clone, Debug, PartialEq)]
pub struct ThermalModel {
    nodes: Vec<ThermalNode>,
    links: Vec<Link>,
}

/// What heats the target at one time.
#[derive(Clone, Debug)]
pub struct ThermalEnv {
    /// Unit vector towards the Sun, body axes.
    pub sun_target: crate::frames::Vector3<Target>,
    /// Solar irradiance at the target, W/m² (the solar constant).
    pub solar_w_m2: f64,
    /// Fraction of the solar disc in view, 0–1.
    pub lit_fraction: f64,
    /// The Earth's albedo and IR, in body axes; `None` leaves both out.
    pub earth: Option<EarthLight>,
}

/// The cube-map cell of a unit normal: (face, row, column).
fn normal_cell(n: &Vector3<f64>) -> (u8, u16, u16) {
    let a = n.abs();
    let (axis, u, v) = if a.x >= a.y && a.x >= a.z {
        (0, n.y / a.x, n.z / a.x)
    } else if a.y >= a.z {
        (1, n.z / a.y, n.x / a.y)
    } else {
        (2, n.x / a.z, n.y / a.z)
    };
    let face = 2 * axis + u8::from(n[axis as usize] < 0.0);
    let bins = NORMAL_BINS_PER_CUBE_FACE;
    let cell = |c: f64| (((c + 1.0) * 0.5 * bins as f64) as usize).min(bins - 1) as u16;
    (face, cell(u), cell(v))
}

#[derive(Default)]
struct FacetSum {
    area_vector: Vector3<f64>,
    area: f64,
    absorbing: f64,
    emitting: f64,
}

impl ThermalModel {
    /// One node per part, its surfaces gathered from the part's triangles. Fails, naming the
    /// part, link, material or triangle, on: an index out of range, α or ε outside [0, 1], a
    /// heat capacity that is not > 0, a negative internal power, a part without triangles, a
    /// negative conductance or a link from a part to itself.
    pub fn from_target(target: &TargetModel) -> Result<Self, ThermalError> {
        let parts = &target.parts;
        for (index, p) in parts.iter().enumerate() {
            let bad = |field, value, requirement| ThermalError::Part {
                part: p.name.clone(),
                index,
                field,
                value,
                requirement,
            };
            let c = p.heat_capacity_j_per_k;
            if !(c > 0.0 && c.is_finite()) {
                return Err(bad("heat_capacity_j_per_k", c, "finite and > 0"));
            }
            let w = p.internal_power_w;
            if !(w >= 0.0 && w.is_finite()) {
                return Err(bad("internal_power_w", w, "finite and ≥ 0"));
            }
        }
        let name = |i: usize| {
            parts
                .get(i)
                .map_or_else(|| format!("#{i}"), |p| p.name.clone())
        };
        for (link, l) in target.links.iter().enumerate() {
            let bad = |reason: String| ThermalError::Link {
                link,
                a: name(l.a),
                b: name(l.b),
                reason,
            };
            if let Some(&i) = [l.a, l.b].iter().find(|&&i| i >= parts.len()) {
                return Err(bad(format!(
                    "part #{i} does not exist ({} parts)",
                    parts.len()
                )));
            }
            if l.a == l.b {
                return Err(bad("links a part to itself".into()));
            }
            let g = l.conductance_w_per_k;
            if !(g >= 0.0 && g.is_finite()) {
                return Err(bad(format!("conductance {g} W/K must be finite and ≥ 0")));
            }
        }

        let mesh = &target.mesh;
        let mut cells: Vec<BTreeMap<(u8, u16, u16), FacetSum>> =
            (0..parts.len()).map(|_| BTreeMap::new()).collect();
        let mut triangle_count = vec![0usize; parts.len()];
        let mut checked = vec![false; target.materials.len()];
        for (i, t) in mesh.triangles.iter().enumerate() {
            let out_of_range = |what, index: usize, count| ThermalError::TriangleIndex {
                triangle: i,
                what,
                index,
                count,
            };
            let (part, material) = (t.part as usize, t.material as usize);
            if part >= parts.len() {
                return Err(out_of_range("part", part, parts.len()));
            }
            if material >= target.materials.len() {
                return Err(out_of_range("material", material, target.materials.len()));
            }
            if let Some(&v) = t.v.iter().find(|&&v| v as usize >= mesh.positions.len()) {
                return Err(out_of_range("vertex", v as usize, mesh.positions.len()));
            }
            let optics = target.materials[material].thermal;
            if !checked[material] {
                for (property, value) in [
                    ("absorptivity", optics.absorptivity),
                    ("emissivity", optics.emissivity),
                ] {
                    if !(0.0..=1.0).contains(&value) {
                        return Err(ThermalError::Optics {
                            material: target.materials[material].name.clone(),
                            part: parts[part].name.clone(),
                            property,
                            value,
                        });
                    }
                }
                checked[material] = true;
            }
            triangle_count[part] += 1;
            let area_vector = 0.5 * mesh.area_vector(i);
            let area = area_vector.norm();
            if !(area > 0.0 && area.is_finite()) || optics.absorptivity + optics.emissivity == 0.0 {
                continue;
            }
            let sum = cells[part]
                .entry(normal_cell(&(area_vector / area)))
                .or_default();
            sum.area_vector += area_vector;
            sum.area += area;
            sum.absorbing += optics.absorptivity * area;
            sum.emitting += optics.emissivity * area;
        }
        // A part without surfaces is an internal node (the bus's core behind its blankets): it
        // needs a conductive link, or it could never shed its heat.
        let linked = |i: usize| target.links.iter().any(|l| l.a == i || l.b == i);
        if let Some(index) = (0..parts.len()).find(|&i| triangle_count[i] == 0 && !linked(i)) {
            return Err(ThermalError::EmptyPart {
                part: parts[index].name.clone(),
                index,
            });
        }
        let nodes = parts
            .iter()
            .zip(cells)
            .map(|(p, cells)| {
                let facets: Vec<Facet> = cells
                    .into_values()
                    .map(|s| Facet {
                        normal: s.area_vector.normalize(),
                        absorbing_area_m2: s.absorbing,
                        emitting_area_m2: s.emitting,
                        projection: s.area_vector.norm() / s.area,
                    })
                    .collect();
                ThermalNode {
                    name: p.name.clone(),
                    heat_capacity_j_per_k: p.heat_capacity_j_per_k,
                    internal_power_w: p.internal_power_w,
                    emitting_area_m2: facets.iter().map(|f| f.emitting_area_m2).sum(),
                    facets,
                }
            })
            .collect();
        Ok(Self {
            nodes,
            links: target.links.clone(),
        })
    }

    pub fn nodes(&self) -> &[ThermalNode] {
        &self.nodes
    }

    pub fn links(&self) -> &[Link] {
        &self.links
    }

    /// Index of the node called `name`.
    pub fn node_index(&self, name: &str) -> Option<usize> {
        self.nodes.iter().position(|n| n.name == name)
    }

    /// External power absorbed by every node, W (Sun, albedo, Earth IR; not `P_i`), into `dst`.
    pub fn external_heat_w(&self, env: &ThermalEnv, dst: &mut [f64]) {
        debug_assert_eq!(dst.len(), self.nodes.len());
        let s = env.sun_target.raw();
        let direct = env.solar_w_m2 * env.lit_fraction;
        for (node, out) in self.nodes.iter().zip(dst.iter_mut()) {
            *out = node
                .facets
                .iter()
                .map(|f| {
                    let sun = direct * f.normal.dot(&s).max(0.0);
                    let earth = env.earth.as_ref().map_or(0.0, |e| {
                        let e = e.irradiance(&f.normal);
                        f.absorbing_area_m2 * e.albedo_w_m2 + f.emitting_area_m2 * e.ir_w_m2
                    });
                    f.projection * (f.absorbing_area_m2 * sun + earth)
                })
                .sum();
        }
    }

    /// Power every node emits to space, `σ ε A (T⁴ − T_space⁴)`, W, into `dst`.
    pub fn emitted_w(&self, temperatures_k: &[f64], dst: &mut [f64]) {
        let space4 = T_SPACE_K.powi(4);
        for ((node, &t), out) in self.nodes.iter().zip(temperatures_k).zip(dst.iter_mut()) {
            *out = STEFAN_BOLTZMANN_W_M2_K4 * node.emitting_area_m2 * (t.powi(4) - space4);
        }
    }

    /// Net heat flow into every node, `C_i dT_i/dt`, W, into `dst`: external + internal −
    /// emitted + conducted.
    pub fn net_heat_w(&self, external_w: &[f64], temperatures_k: &[f64], dst: &mut [f64]) {
        debug_assert!(external_w.len() == dst.len() && temperatures_k.len() == dst.len());
        self.emitted_w(temperatures_k, dst);
        for ((out, node), q) in dst.iter_mut().zip(&self.nodes).zip(external_w) {
            *out = q + node.internal_power_w - *out;
        }
        for l in &self.links {
            let flow = l.conductance_w_per_k * (temperatures_k[l.b] - temperatures_k[l.a]);
            dst[l.a] += flow;
            dst[l.b] -= flow;
        }
    }

    /// The RK4 substep bound for this network under `params`, s; fails, naming the part, if
    /// the stiffest node would need less than [`MIN_STEP_S`].
    pub fn step_bound_s(&self, params: &ThermalParams) -> Result<f64, ThermalError> {
        let mut rate = vec![0.0; self.nodes.len()];
        for (r, node) in rate.iter_mut().zip(&self.nodes) {
            *r = 4.0
                * STEFAN_BOLTZMANN_W_M2_K4
                * node.emitting_area_m2
                * STIFFNESS_REFERENCE_K.powi(3);
        }
        for l in &self.links {
            rate[l.a] += l.conductance_w_per_k;
            rate[l.b] += l.conductance_w_per_k;
        }
        let (mut step, mut stiffest) = (params.max_step_s, None);
        for (i, (r, node)) in rate.iter().zip(&self.nodes).enumerate() {
            let tau = node.heat_capacity_j_per_k / r;
            if params.step_per_time_constant * tau < step {
                step = params.step_per_time_constant * tau;
                stiffest = Some((i, tau));
            }
        }
        match stiffest {
            Some((i, tau)) if step < MIN_STEP_S => Err(ThermalError::Stiff {
                part: self.nodes[i].name.clone(),
                time_constant_s: tau,
            }),
            _ => Ok(step),
        }
    }

    fn check_len(&self, initial_k: &[f64]) -> Result<(), ThermalError> {
        if initial_k.len() != self.nodes.len() {
            return Err(ThermalError::InitialState {
                expected: self.nodes.len(),
                got: initial_k.len(),
            });
        }
        Ok(())
    }

    /// Temperatures at every input time from `initial_k` at the first one.
    pub fn propagate(
        &self,
        inputs: &HeatInputs,
        initial_k: &[f64],
        params: &ThermalParams,
    ) -> Result<ThermalHistory, ThermalError> {
        params.validate()?;
        self.check_len(initial_k)?;
        let step = self.step_bound_s(params)?;
        let mut rk = Rk4::new(self.nodes.len());
        let mut temps = initial_k.to_vec();
        let mut temperatures_k = Vec::with_capacity(inputs.len() * temps.len());
        temperatures_k.extend_from_slice(&temps);
        for k in 1..inputs.len() {
            self.advance(inputs, k, step, &mut temps, &mut rk)?;
            temperatures_k.extend_from_slice(&temps);
        }
        Ok(ThermalHistory {
            node_names: self.nodes.iter().map(|n| n.name.clone()).collect(),
            times_s: inputs.times_s.clone(),
            temperatures_k,
            step_s: step,
            spin_up: None,
        })
    }

    /// RK4 from input time `k − 1` to `k` in equal substeps of at most `step`.
    fn advance(
        &self,
        inputs: &HeatInputs,
        k: usize,
        step: f64,
        temps: &mut [f64],
        rk: &mut Rk4,
    ) -> Result<(), ThermalError> {
        let (t0, t1) = (inputs.times_s[k - 1], inputs.times_s[k]);
        let (q0, q1) = (inputs.sample(k - 1), inputs.sample(k));
        let span = t1 - t0;
        let substeps = (span / step).ceil().max(1.0) as usize;
        let h = span / substeps as f64;
        for s in 0..substeps {
            // The inputs are linear over the interval: q0 + (q1 − q0)·f.
            let input = |along: f64, dst: &mut [f64]| {
                let f = (s as f64 + along) / substeps as f64;
                for ((d, a), b) in dst.iter_mut().zip(q0).zip(q1) {
                    *d = a + (b - a) * f;
                }
            };
            rk.step(self, temps, h, input);
        }
        if let Some(i) = temps.iter().position(|t| !(t.is_finite() && *t > 0.0)) {
            return Err(ThermalError::Diverged {
                part: self.nodes[i].name.clone(),
                t_s: t1,
                temperature_k: temps[i],
            });
        }
        Ok(())
    }

    /// The steady state under constant external power `external_w` (W per node): Newton on
    /// the energy balance, whose Jacobian `−diag(4σεAT³) − L` (L the conductance Laplacian) is
    /// negative definite wherever every group of linked nodes radiates.
    pub fn steady_state(&self, external_w: &[f64]) -> Result<Vec<f64>, ThermalError> {
        let n = self.nodes.len();
        self.check_len(external_w)?;
        // Every connected group of nodes must radiate somewhere.
        let mut group: Vec<usize> = (0..n).collect();
        fn root(g: &mut [usize], mut i: usize) -> usize {
            while g[i] != i {
                g[i] = g[g[i]];
                i = g[i];
            }
            i
        }
        for l in self.links.iter().filter(|l| l.conductance_w_per_k > 0.0) {
            let (ra, rb) = (root(&mut group, l.a), root(&mut group, l.b));
            group[ra] = rb;
        }
        let mut radiating = vec![false; n];
        for i in 0..n {
            let r = root(&mut group, i);
            radiating[r] |= self.nodes[i].emitting_area_m2 > 0.0;
        }
        if let Some(i) = (0..n).find(|&i| !radiating[root(&mut group, i)]) {
            return Err(ThermalError::NoSteadyState {
                part: self.nodes[i].name.clone(),
                reason: "neither it nor any part linked to it radiates",
            });
        }
        // Start from each node's own radiative equilibrium (300 K if it does not radiate).
        let mut t: Vec<f64> = self
            .nodes
            .iter()
            .zip(external_w)
            .map(|(node, q)| {
                let p = (q + node.internal_power_w).max(0.0);
                if node.emitting_area_m2 > 0.0 {
                    (p / (STEFAN_BOLTZMANN_W_M2_K4 * node.emitting_area_m2) + T_SPACE_K.powi(4))
                        .powf(0.25)
                } else {
                    300.0
                }
            })
            .collect();
        let mut f = vec![0.0; n];
        for _ in 0..100 {
            self.net_heat_w(external_w, &t, &mut f);
            let mut jac = DMatrix::zeros(n, n);
            for (i, node) in self.nodes.iter().enumerate() {
                jac[(i, i)] =
                    -4.0 * STEFAN_BOLTZMANN_W_M2_K4 * node.emitting_area_m2 * t[i].powi(3);
            }
            for l in &self.links {
                let g = l.conductance_w_per_k;
                jac[(l.a, l.a)] -= g;
                jac[(l.b, l.b)] -= g;
                jac[(l.a, l.b)] += g;
                jac[(l.b, l.a)] += g;
            }
            let Some(dt) = jac.lu().solve(&-DVector::from_column_slice(&f)) else {
                break;
            };
            let mut largest = 0.0f64;
            for (ti, d) in t.iter_mut().zip(dt.iter()) {
                // Never step below half the current value: T⁴ must stay on its convex branch.
                *ti = (*ti + d).max(0.5 * *ti);
                largest = largest.max(d.abs());
            }
            if largest < 1e-9 {
                return Ok(t);
            }
        }
        let worst = (0..n).max_by(|&a, &b| f[a].abs().total_cmp(&f[b].abs()));
        Err(ThermalError::NoSteadyState {
            part: self.nodes[worst.unwrap_or(0)].name.clone(),
            reason: "Newton's iteration did not converge; its balance is off the most here",
        })
    }

    /// The orbit-periodic state at the first time of `orbit`, whose last sample closes the
    /// period (see [`HeatInputs::first_period`]). Starts from the steady state under the
    /// time-averaged input; see the module doc for the stopping rule.
    pub fn periodic_state(
        &self,
        orbit: &HeatInputs,
        params: &ThermalParams,
    ) -> Result<SpinUp, ThermalError> {
        params.validate()?;
        let step = self.step_bound_s(params)?;
        let mut temps = self.steady_state(&orbit.mean())?;
        let mut rk = Rk4::new(self.nodes.len());
        let tol = params.spin_up_tolerance_k;
        // No contraction estimate before the second orbit.
        let mut previous = f64::NAN;
        let (mut residual, mut worst) = (f64::INFINITY, 0);
        for orbits in 1..=params.max_spin_up_orbits {
            let start = temps.clone();
            for k in 1..orbit.len() {
                self.advance(orbit, k, step, &mut temps, &mut rk)?;
            }
            (residual, worst) = start
                .iter()
                .zip(&temps)
                .map(|(a, b)| (b - a).abs())
                .enumerate()
                .fold(
                    (0.0, 0),
                    |(r, w), (i, d)| if d > r { (d, i) } else { (r, w) },
                );
            let contraction = residual / previous;
            let remaining = if contraction < 1.0 {
                residual * contraction / (1.0 - contraction)
            } else {
                f64::INFINITY
            };
            // A residual at rounding level is converged whatever its ratio to the previous one.
            if residual < tol && (remaining < tol || residual < 1e-3 * tol) {
                return Ok(SpinUp {
                    temperatures_k: temps,
                    orbits,
                    residual_k: residual,
                    contraction,
                    period_s: orbit.span_s(),
                });
            }
            previous = residual;
            // A slow node (time constant of many orbits: a heavy core on weak links) shrinks
            // its change by only `ρ` per orbit. Its remaining geometric series is
            // `Δ·ρ/(1 − ρ)`: jump there (Aitken's extrapolation along the last orbit's change),
            // then measure the contraction afresh over the next two orbits.
            if (SPIN_UP_EXTRAPOLATE_ABOVE..1.0).contains(&contraction) {
                let gain = contraction / (1.0 - contraction);
                for (t, s) in temps.iter_mut().zip(&start) {
                    *t += (*t - s) * gain;
                }
                previous = f64::NAN;
            }
        }
        Err(ThermalError::SpinUp {
            orbits: params.max_spin_up_orbits,
            part: self.nodes[worst].name.clone(),
            residual_k: residual,
        })
    }
}

/// Scratch of the classical fourth-order Runge–Kutta step.
struct Rk4 {
    k: [Vec<f64>; 4],
    probe: Vec<f64>,
    q: Vec<f64>,
}

impl Rk4 {
    fn new(n: usize) -> Self {
        Self {
            k: std::array::from_fn(|_| vec![0.0; n]),
            probe: vec![0.0; n],
            q: vec![0.0; n],
        }
    }

    /// One step of `h` from `temps`; `input(along, dst)` writes the external power at the
    /// fraction `along` ∈ {0, ½, 1} of the step.
    fn step(
        &mut self,
        model: &ThermalModel,
        temps: &mut [f64],
        h: f64,
        input: impl Fn(f64, &mut [f64]),
    ) {
        for (s, along) in [0.0, 0.5, 0.5, 1.0].into_iter().enumerate() {
            input(along, &mut self.q);
            if s == 0 {
                self.probe.copy_from_slice(temps);
            } else {
                for ((p, t), k) in self.probe.iter_mut().zip(&*temps).zip(&self.k[s - 1]) {
                    *p = t + along * h * k;
                }
            }
            let out = &mut self.k[s];
            model.net_heat_w(&self.q, &self.probe, out);
            for (o, node) in out.iter_mut().zip(&model.nodes) {
                *o /= node.heat_capacity_j_per_k;
            }
        }
        let [k1, k2, k3, k4] = &self.k;
        for (i, t) in temps.iter_mut().enumerate() {
            *t += h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]);
        }
    }
}

/// External power absorbed by every node at increasing times, W; linear in between (clamped
/// outside).
#[derive(Clone, Debug, PartialEq)]
pub struct HeatInputs {
    nodes: usize,
    times_s: Vec<f64>,
    /// Row-major: sample × node.
    external_w: Vec<f64>,
}

impl HeatInputs {
    pub fn new(nodes: usize) -> Self {
        Self {
            nodes,
            times_s: Vec::new(),
            external_w: Vec::new(),
        }
    }

    /// Appends the input at `t_s`, which must follow the last one.
    pub fn push(&mut self, t_s: f64, external_w: &[f64]) -> Result<(), ThermalError> {
        let index = self.times_s.len();
        if external_w.len() != self.nodes {
            return Err(ThermalError::InputNodes {
                index,
                expected: self.nodes,
                got: external_w.len(),
            });
        }
        if let Some(&previous_s) = self.times_s.last()
            && (t_s.is_nan() || t_s <= previous_s)
        {
            return Err(ThermalError::InputTimes {
                index,
                t_s,
                previous_s,
            });
        }
        self.times_s.push(t_s);
        self.external_w.extend_from_slice(external_w);
        Ok(())
    }

    /// The model's absorbed power for each `(time, environment)`, computed in parallel (each
    /// sample on its own, so the result does not depend on the thread count).
    pub fn tabulate(
        model: &ThermalModel,
        samples: &[(f64, ThermalEnv)],
    ) -> Result<Self, ThermalError> {
        let rows: Vec<Vec<f64>> = samples
            .par_iter()
            .map(|(_, env)| {
                let mut q = vec![0.0; model.nodes.len()];
                model.external_heat_w(env, &mut q);
                q
            })
            .collect();
        let mut out = Self::new(model.nodes.len());
        for ((t, _), q) in samples.iter().zip(&rows) {
            out.push(*t, q)?;
        }
        Ok(out)
    }

    pub fn len(&self) -> usize {
        self.times_s.len()
    }

    pub fn is_empty(&self) -> bool {
        self.times_s.is_empty()
    }

    pub fn times_s(&self) -> &[f64] {
        &self.times_s
    }

    /// Last time minus first, s (0 when empty).
    pub fn span_s(&self) -> f64 {
        match (self.times_s.first(), self.times_s.last()) {
            (Some(a), Some(b)) => b - a,
            _ => 0.0,
        }
    }

    /// The absorbed power of every node at sample `k`, W.
    pub fn sample(&self, k: usize) -> &[f64] {
        &self.external_w[k * self.nodes..(k + 1) * self.nodes]
    }

    /// The absorbed power at `t_s`, interpolated linearly, into `dst`.
    pub fn at(&self, t_s: f64, dst: &mut [f64]) {
        let k = self.times_s.partition_point(|&t| t <= t_s);
        if k == 0 || k == self.len() {
            dst.copy_from_slice(self.sample(if k == 0 { 0 } else { self.len() - 1 }));
            return;
        }
        let (t0, t1) = (self.times_s[k - 1], self.times_s[k]);
        let a = (t_s - t0) / (t1 - t0);
        for ((d, x), y) in dst.iter_mut().zip(self.sample(k - 1)).zip(self.sample(k)) {
            *d = x + (y - x) * a;
        }
    }

    /// Time average over the whole span (trapezoid rule), W per node.
    pub fn mean(&self) -> Vec<f64> {
        let mut sum = vec![0.0; self.nodes];
        if self.len() < 2 {
            return self
                .times_s
                .first()
                .map_or(sum, |_| self.sample(0).to_vec());
        }
        for k in 1..self.len() {
            let h = 0.5 * (self.times_s[k] - self.times_s[k - 1]);
            for ((s, a), b) in sum.iter_mut().zip(self.sample(k - 1)).zip(self.sample(k)) {
                *s += h * (a + b);
            }
        }
        let span = self.span_s();
        sum.iter_mut().for_each(|s| *s /= span);
        sum
    }

    /// The samples of `[t₀, t₀ + period_s)` closed by the first sample repeated at
    /// `t₀ + period_s`, so the inputs repeat with that period without a jump.
    pub fn first_period(&self, period_s: f64) -> Result<Self, ThermalError> {
        if !(self.span_s() >= period_s && period_s > 0.0) {
            return Err(ThermalError::ShorterThanOrbit {
                span_s: self.span_s(),
                period_s,
            });
        }
        let t0 = self.times_s[0];
        let mut out = Self::new(self.nodes);
        for k in (0..self.len()).take_while(|&k| self.times_s[k] < t0 + period_s) {
            out.push(self.times_s[k], self.sample(k))?;
        }
        out.push(t0 + period_s, self.sample(0))?;
        Ok(out)
    }
}

/// How the spin-up ended.
#[derive(Clone, Debug, PartialEq)]
pub struct SpinUp {
    /// The orbit-periodic state at the first input time, K per node.
    pub temperatures_k: Vec<f64>,
    /// Orbits integrated.
    pub orbits: usize,
    /// `max_i |T_i(P) − T_i(0)|` over the last orbit, K.
    pub residual_k: f64,
    /// Ratio of the last two residuals (how much one orbit shrinks the distance to the periodic
    /// state); NaN if the first orbit already repeated to rounding level.
    pub contraction: f64,
    /// The repeated period, s.
    pub period_s: f64,
}

/// Temperatures of every node at every input time.
#[derive(Clone, Debug, PartialEq)]
pub struct ThermalHistory {
    node_names: Vec<String>,
    times_s: Vec<f64>,
    /// Row-major: time × node, K.
    temperatures_k: Vec<f64>,
    step_s: f64,
    spin_up: Option<SpinUp>,
}

impl ThermalHistory {
    /// Temperature of `node` at time index `frame`, K.
    pub fn temperature(&self, frame: usize, node: usize) -> f64 {
        self.temperatures_k[frame * self.node_names.len() + node]
    }

    /// All nodes at time index `frame`, K.
    pub fn temperatures(&self, frame: usize) -> &[f64] {
        let n = self.node_names.len();
        &self.temperatures_k[frame * n..(frame + 1) * n]
    }

    /// `(t, T)` of one node over time.
    pub fn node_series(&self, node: usize) -> Vec<(f64, f64)> {
        (0..self.len())
            .map(|k| (self.times_s[k], self.temperature(k, node)))
            .collect()
    }

    pub fn node_names(&self) -> &[String] {
        &self.node_names
    }

    pub fn times_s(&self) -> &[f64] {
        &self.times_s
    }

    pub fn len(&self) -> usize {
        self.times_s.len()
    }

    pub fn is_empty(&self) -> bool {
        self.times_s.is_empty()
    }

    /// The RK4 substep bound used, s.
    pub fn step_s(&self) -> f64 {
        self.step_s
    }

    /// The spin-up that produced the initial state, if one did.
    pub fn spin_up(&self) -> Option<&SpinUp> {
        self.spin_up.as_ref()
    }
}

/// The absorbed external power of every node at every truth frame of a scenario: the truth's
/// Sun direction and lit fraction, the Earth seen from the orbit's semi-major axis, the Sun at
/// the solar constant of `earth`. Frames are done in parallel, each on its own.
pub fn scenario_heat_inputs(
    scenario: &Scenario,
    truth: &TruthSeries,
    model: &ThermalModel,
    earth: &EarthParams,
    params: &ThermalParams,
) -> Result<HeatInputs, ThermalError> {
    params.validate()?;
    let distance_m = scenario.semi_major_axis_m();
    let rows: Vec<Vec<f64>> = truth
        .frames
        .par_iter()
        .map(|f| {
            let env = ThermalEnv {
                sun_target: f.sun_target,
                solar_w_m2: earth.solar_constant_w_m2,
                lit_fraction: f.lit_fraction,
                earth: Some(EarthLight::new(
                    &f.earth_target.raw(),
                    &f.sun_target.raw(),
                    distance_m,
                    earth,
                    params.earth_rings,
                )),
            };
            let mut q = vec![0.0; model.nodes.len()];
            model.external_heat_w(&env, &mut q);
            q
        })
        .collect();
    let mut inputs = HeatInputs::new(model.nodes.len());
    for (f, q) in truth.frames.iter().zip(&rows) {
        inputs.push(f.t, q)?;
    }
    Ok(inputs)
}

/// Every node's temperature at every truth frame of a scenario, from the orbit-periodic state
/// of its first orbit (so the truth must span at least one orbit, else
/// [`ThermalError::ShorterThanOrbit`]). Inputs as [`scenario_heat_inputs`].
pub fn scenario_temperatures(
    scenario: &Scenario,
    truth: &TruthSeries,
    model: &ThermalModel,
    earth: &EarthParams,
    params: &ThermalParams,
) -> Result<ThermalHistory, ThermalError> {
    let inputs = scenario_heat_inputs(scenario, truth, model, earth, params)?;
    let orbit = inputs.first_period(orbital_period(scenario.semi_major_axis_m()))?;
    let spin_up = model.periodic_state(&orbit, params)?;
    let mut history = model.propagate(&inputs, &spin_up.temperatures_k, params)?;
    history.spin_up = Some(spin_up);
    Ok(history)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cube_cells_cover_every_direction_once() {
        // Opposite normals and the three axes land in different faces; neighbours of a cell
        // differ by at most one row/column.
        let cells: Vec<_> = [
            Vector3::x(),
            -Vector3::x(),
            Vector3::y(),
            -Vector3::y(),
            Vector3::z(),
            -Vector3::z(),
        ]
        .iter()
        .map(normal_cell)
        .collect();
        for (i, a) in cells.iter().enumerate() {
            assert!(cells[i + 1..].iter().all(|b| b.0 != a.0), "{cells:?}");
        }
        let a = normal_cell(&Vector3::new(1.0, 0.3, -0.2).normalize());
        let b = normal_cell(&Vector3::new(1.0, 0.3001, -0.2).normalize());
        assert_eq!(a, b);
    }

    #[test]
    fn inputs_interpolate_and_close_the_period() {
        let mut inputs = HeatInputs::new(2);
        inputs.push(0.0, &[0.0, 10.0]).unwrap();
        inputs.push(10.0, &[10.0, 10.0]).unwrap();
        inputs.push(20.0, &[20.0, 0.0]).unwrap();
        let mut q = [0.0; 2];
        inputs.at(5.0, &mut q);
        assert_eq!(q, [5.0, 10.0]);
        inputs.at(25.0, &mut q);
        assert_eq!(q, [20.0, 0.0]);
        assert!(inputs.push(20.0, &[0.0, 0.0]).is_err());
        assert!(inputs.push(30.0, &[0.0]).is_err());
        let period = inputs.first_period(15.0).unwrap();
        assert_eq!(period.times_s(), &[0.0, 10.0, 15.0]);
        assert_eq!(period.sample(2), inputs.sample(0));
        assert!(inputs.first_period(25.0).is_err());
        // Trapezoid mean of the first node over [0, 20]: 10.
        assert_eq!(inputs.mean()[0], 10.0);
    }
}
