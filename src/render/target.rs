//! A procedural CloudSat-like target: a triangle mesh with materials and thermal parts, built
//! from a seed. A target is data ([`TargetModel`]); this module only produces one, and checks the
//! mesh conventions of [`super::mesh`] on any model ([`check_solids`]).
//!
//! **Body frame (`Target`).** Origin at the centre of the bus (the truth's camera points at it);
//! +z is "up" in the images and is where CloudSat's 1.85 m radar antenna sits (in flight it
//! looks nadir, so +z is nadir); the two solar-array wings extend along ±y with their cells
//! facing +x; x completes the right-handed frame. The bus (Ball RS-2000, SPECS §10) is
//! 2.54 m along x, 2.03 m along y and 2.29 m along z. Everything lies inside
//! [`CLOUDSAT_BOUNDS_M`] (about 2.6 × 6.5 × 3.9 m; the wing tips at ±3.215 m), so a camera
//! 15 m away with a 25° field (6.65 m wide at that range) frames it, the tip of a wing
//! pointing at the camera excepted.
//!
//! **What is in it** (triangle counts with the default options are printed by
//! `vistir target show` and asserted in `tests/render_target.rs`):
//! - the bus as six MLI blankets, one thermal part per face. Each blanket is a closed slab
//!   ([`MLI_THICKNESS_M`] thick, laid like the six boards of a box: ±z boards cover the whole
//!   footprint, ±x boards fit between them, ±y boards between all four) whose outer face is a
//!   grid of ≈ 12 cm cells. Interior grid vertices are pushed along the face normal by a pillow
//!   bulge between seams plus seeded uniform crinkle, so the facets tilt by a few degrees: the
//!   texture a VIS camera tracks. A few 5 cm seams of aluminium tape cross each face and the
//!   blanket edges are taped too (flat, a different finish). The bus core (structure,
//!   electronics, propellant) is a thermal node with no surface of its own: it is seen only
//!   through the blankets and radiators linked to it.
//! - two radiators let into the ±x blankets, flush with them: white paint on +x, silver FEP
//!   (a second-surface mirror, which glints) on −x;
//! - two solar-array wings (thin honeycomb panels) on ±y, a grid of GaAs cells separated by
//!   Kapton-film gaps on the +x face, black CFRP on the back, each on two struts from the bus;
//! - the radar antenna: a paraboloid shell of rim diameter [`DISH_DIAMETER_M`], f/D = 0.4,
//!   painted white on the concave side (reflector paint scatters sunlight so the dish cannot
//!   focus it) with aluminised MLI on the back, on a pedestal; a feed horn at the focus on
//!   three struts;
//! - an electronics box (white) on the top deck, a star tracker with its baffle (black) and an
//!   S-band antenna (white) on the bottom.
//!
//! Every part is a closed solid wound counter-clockwise seen from outside, and parts may
//! touch or overlap (struts enter the bus); faces pressed against another part (a blanket's
//! inner side, a box's foot) are hidden, so a thermal model has to account for occlusion
//! rather than let every triangle see space.
//!
//! **Materials.** α/ε are SPECS §10 values. The VIS optics (a broad-band monochrome reflectance)
//! keep `diffuse + specular ≤ 1 − α`: what is not absorbed is at most reflected (the rest
//! transmitted into layers below, for films). Each choice is commented in [`MATERIALS`].
//!
//! **Thermal parts.** Heat capacities are mass × specific heat from typical areal masses (the
//! numbers and their reasoning are next to each part in [`cloudsat_with`]); conductances are
//! linearised: the MLI's effective emittance ε* ≈ 0.005 (a good blanket on a flat face) gives
//! `4σT³ε* ≈ 5.5 × 0.005 ≈ 0.03 W/(K·m²)` at 290 K.

use nalgebra::Vector3;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::mesh::{
    EmissionTexture, Link, Material, Mesh, Part, TargetModel, ThermalOptics, VisOptics,
};

type V3 = Vector3<f64>;

/// Bus size along body x, y, z, m (SPECS §10: the Ball RS-2000 bus of CloudSat).
pub const BUS_SIZE_M: [f64; 3] = [2.54, 2.03, 2.29];
/// Rim diameter of the radar antenna, m (SPECS §10).
pub const DISH_DIAMETER_M: f64 = 1.85;
/// Focal length of the antenna, m (f/D = 0.4, a usual prime-focus value).
pub const DISH_FOCAL_LENGTH_M: f64 = 0.4 * DISH_DIAMETER_M;
/// Thickness of the bus blankets (MLI stack plus stand-off), m.
pub const MLI_THICKNESS_M: f64 = 0.035;
/// Axis-aligned box `(min, max)` in `Target` that holds the whole model for any seed and any
/// valid options, m.
pub const CLOUDSAT_BOUNDS_M: ([f64; 3], [f64; 3]) = ([-1.30, -3.25, -1.50], [1.30, 3.25, 2.35]);
/// The seed [`cloudsat`] uses (CloudSat's launch year).
pub const DEFAULT_SEED: u64 = 2006;
/// The emission texture of the procedural model: 1.5 K (standard deviation) over 0.3 m, a few
/// crinkle cells and smaller than any face, so the TIR image has texture within each part.
pub const DEFAULT_EMISSION_TEXTURE: EmissionTexture = EmissionTexture {
    amplitude_k: 1.5,
    scale_m: 0.3,
};

/// Width of the tape along seams and edges, m.
const TAPE_WIDTH_M: f64 = 0.05;
/// Solar-array wing: span (along y) and chord (along z), m. 2 × 2.28 m² of cells and frame.
const WING_SPAN_M: f64 = 1.9;
const WING_CHORD_M: f64 = 1.2;
const WING_THICKNESS_M: f64 = 0.035;
/// Gap between the bus's ±y faces and a wing's root, bridged by the yoke struts, m.
const YOKE_LENGTH_M: f64 = 0.30;
/// Dish pedestal: from the bus top to the dish vertex, m.
const PEDESTAL_HEIGHT_M: f64 = 0.12;
/// Dish shell thickness, measured along z, m.
const DISH_THICKNESS_M: f64 = 0.03;

/// Options of the procedural model that change its tessellation and texture, not its size.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct CloudsatOptions {
    /// Largest side of an MLI crinkle cell, m (cells are equal within each panel between seams).
    pub mli_cell_m: f64,
    /// Half-range of the seeded uniform crinkle displacement along the face normal, m.
    pub crinkle_m: f64,
    /// Outward pillow bulge of a blanket panel between seams, at its middle, m.
    pub pillow_m: f64,
    /// Solar cells per wing along the span and along the chord.
    pub array_cells: [usize; 2],
    /// Segments around the dish (even, so opposite rim vertices give the diameter).
    pub dish_segments: usize,
    /// Rings from the dish's vertex to its rim.
    pub dish_rings: usize,
}

impl Default for CloudsatOptions {
    fn default() -> Self {
        Self {
            mli_cell_m: 0.12,
            crinkle_m: 0.008,
            pillow_m: 0.006,
            array_cells: [12, 8],
            dish_segments: 64,
            dish_rings: 10,
        }
    }
}

/// Options that cannot make a valid model.
#[derive(Debug, thiserror::Error)]
pub enum TargetError {
    #[error("cloudsat options: field `{field}`: {reason}")]
    Option { field: &'static str, reason: String },
}

impl CloudsatOptions {
    fn validate(&self) -> Result<(), TargetError> {
        let bad = |field, reason: String| Err(TargetError::Option { field, reason });
        let c = self.mli_cell_m;
        if !(c.is_finite() && (0.02..=1.0).contains(&c)) {
            return bad("mli_cell_m", format!("must be in [0.02, 1] m, got {c}"));
        }
        // The outer face must stay outside the blanket's flat inner face (and the bounds).
        let limit = 0.4 * MLI_THICKNESS_M;
        for (field, v) in [("crinkle_m", self.crinkle_m), ("pillow_m", self.pillow_m)] {
            if !(v.is_finite() && v >= 0.0) {
                return bad(field, format!("must be a non-negative length, got {v}"));
            }
        }
        if self.crinkle_m + self.pillow_m > limit {
            return bad(
                "crinkle_m",
                format!(
                    "crinkle_m + pillow_m must be at most {limit} m (0.4 × the blanket thickness), got {}",
                    self.crinkle_m + self.pillow_m
                ),
            );
        }
        let [nu, nv] = self.array_cells;
        if !(1..=64).contains(&nu) || !(1..=64).contains(&nv) {
            return bad(
                "array_cells",
                format!("each must be 1–64, got [{nu}, {nv}]"),
            );
        }
        let s = self.dish_segments;
        if !(8..=512).contains(&s) || !s.is_multiple_of(2) {
            return bad("dish_segments", format!("must be even and 8–512, got {s}"));
        }
        if !(2..=128).contains(&self.dish_rings) {
            return bad(
                "dish_rings",
                format!("must be 2–128, got {}", self.dish_rings),
            );
        }
        Ok(())
    }
}

// Material indices into [`MATERIALS`].
const MLI: u16 = 0;
const MLI_AL: u16 = 1;
const TAPE: u16 = 2;
const FEP: u16 = 3;
const WHITE: u16 = 4;
const BLACK: u16 = 5;
const CELL: u16 = 6;
const FILM: u16 = 7;
const AL: u16 = 8;

/// The finishes: name, VIS `[diffuse, specular, GGX α]`, thermal `[α, ε]` (SPECS §10).
pub const MATERIALS: [(&str, [f64; 3], [f64; 2]); 9] = [
    // Kapton-outer (aluminised behind) MLI, the bus blankets: amber, shiny and crinkled. Of the
    // 0.60 not absorbed most returns specularly off the film and the aluminium under it; the
    // crinkle between facets is geometry, the residual micro-crinkle a moderate roughness.
    ("mli_kapton", [0.15, 0.40, 0.25], [0.40, 0.63]),
    // Aluminium-outer MLI: the blankets' inner side and the dish's back. A dull mirror.
    ("mli_aluminium", [0.06, 0.78, 0.30], [0.14, 0.05]),
    // Aluminium tape on seams and blanket edges (polished-Al α/ε), slightly wrinkled.
    ("al_tape", [0.10, 0.65, 0.15], [0.24, 0.08]),
    // Silver FEP second-surface mirror on the −x radiator: a sharp, bright glint.
    ("silver_fep", [0.02, 0.88, 0.03], [0.08, 0.78]),
    // White paint (α 0.20 of the 0.12–0.26 range: a few years in LEO; ε 0.88 of 0.83–0.90):
    // a near-Lambertian reflector with a weak broad sheen.
    ("white_paint", [0.75, 0.04, 0.50], [0.20, 0.88]),
    // Black paint (struts, star tracker, CFRP array backs).
    ("black_paint", [0.035, 0.015, 0.50], [0.95, 0.90]),
    // GaAs cells under cover glass: dark, with the glass's sharp ≈ 4–5 % Fresnel glint.
    ("gaas_cell", [0.03, 0.05, 0.02], [0.88, 0.80]),
    // Kapton film between the cells (the Kapton-outer value of SPECS stands for film over the
    // panel): a brownish diffuse grid around the dark cells.
    ("kapton_film", [0.35, 0.10, 0.40], [0.40, 0.63]),
    // Polished aluminium: the feed horn.
    ("polished_al", [0.06, 0.68, 0.08], [0.24, 0.08]),
];

/// The default CloudSat-like model ([`DEFAULT_SEED`], default options).
pub fn cloudsat() -> TargetModel {
    cloudsat_with(DEFAULT_SEED, &CloudsatOptions::default()).expect("default options are valid")
}

/// The CloudSat-like model for a seed: the seed draws the MLI crinkle and nothing else.
pub fn cloudsat_with(seed: u64, options: &CloudsatOptions) -> Result<TargetModel, TargetError> {
    options.validate()?;
    let mut b = Builder::default();
    let [hx, hy, hz] = BUS_SIZE_M.map(|s| 0.5 * s);
    let t = MLI_THICKNESS_M;

    // The bus core: ≈ 280 kg of aluminium-dominated structure, electronics and tanks at
    // ≈ 900 J/(kg·K); it dissipates most of the ≈ 270 W the spacecraft uses (the radar's
    // transmitter and the avionics).
    let core = b.part("bus_core", 2.5e5, 240.0);

    // Blankets: ≈ 100 J/(K·m²) (20 layers of film and netting, ≈ 0.1 kg/m²), linked to the core
    // by 0.03 W/(K·m²) (ε* ≈ 0.005 linearised at 290 K).
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let x = V3::x();
    let y = V3::y();
    let z = V3::z();
    let radiator = ([-0.40, -0.75], [0.40, -0.05]); // (y, z) of both radiators, m
    #[rustfmt::skip]
    let faces = [
        // name, frame origin, u, v (n = u × v points out), size along (u, v), seam positions as
        // fractions of the size (placed off-centre and differently on each face, so no two
        // faces look alike), whether the radiator is let in
        ("mli_px", V3::new(hx, -hy, -hz + t), y, z, [2.0 * hy, 2.0 * hz - 2.0 * t], [0.30, 0.62], true),
        ("mli_mx", V3::new(-hx, -hy, -hz + t), z, y, [2.0 * hz - 2.0 * t, 2.0 * hy], [0.66, 0.41], true),
        ("mli_py", V3::new(-hx + t, hy, -hz + t), z, x, [2.0 * hz - 2.0 * t, 2.0 * hx - 2.0 * t], [0.36, 0.70], false),
        ("mli_my", V3::new(-hx + t, -hy, -hz + t), x, z, [2.0 * hx - 2.0 * t, 2.0 * hz - 2.0 * t], [0.58, 0.33], false),
        ("mli_pz", V3::new(-hx, -hy, hz), x, y, [2.0 * hx, 2.0 * hy], [0.12, 0.87], false),
        ("mli_mz", V3::new(-hx, -hy, -hz), y, x, [2.0 * hy, 2.0 * hx], [0.39, 0.64], false),
    ];
    for (name, origin, u, v, size, seams, has_hole) in faces {
        let frame = Frame { origin, u, v };
        let hole = has_hole.then(|| {
            let a = frame.local(V3::new(origin.x, radiator.0[0], radiator.0[1]));
            let c = frame.local(V3::new(origin.x, radiator.1[0], radiator.1[1]));
            [
                a[0].min(c[0]),
                a[1].min(c[1]),
                a[0].max(c[0]),
                a[1].max(c[1]),
            ]
        });
        let cut = hole.map_or(0.0, |h| (h[2] - h[0]) * (h[3] - h[1]));
        let area = size[0] * size[1] - cut;
        let p = b.part(name, round_to(100.0 * area, 1), 0.0);
        b.link(core, p, round_to(0.03 * area, 4));
        blanket(&mut b.mesh, &frame, size, seams, hole, options, &mut rng, p);
    }

    // Radiators: aluminium honeycomb with heat pipes, ≈ 8 kg/m² × 900 J/(kg·K), bolted to the
    // core's equipment panels (8 W/K each). 0.56 m² each rejects ≈ 170 W at 280 K.
    for (name, sign, material) in [("radiator_px", 1.0, WHITE), ("radiator_mx", -1.0, FEP)] {
        let area = (radiator.1[0] - radiator.0[0]) * (radiator.1[1] - radiator.0[1]);
        let p = b.part(name, round_to(8.0 * 900.0 * area, 1), 0.0);
        b.link(core, p, 8.0);
        let (x0, x1) = if sign > 0.0 {
            (hx - t, hx)
        } else {
            (-hx, -hx + t)
        };
        b.mesh.push_box(
            V3::new(x0, radiator.0[0], radiator.0[1]),
            V3::new(x1, radiator.1[0], radiator.1[1]),
            material,
            p,
        );
    }

    // Wings: ≈ 2.5 kg/m² (honeycomb, cells, glass) × 900 J/(kg·K); the yoke's titanium fittings
    // couple them weakly to the bus (0.3 W/K). The electrical power they export is left out.
    for (name, side) in [("wing_py", 1.0), ("wing_my", -1.0)] {
        let area = WING_SPAN_M * WING_CHORD_M;
        let p = b.part(name, round_to(2.5 * 900.0 * area, 1), 0.0);
        b.link(core, p, 0.3);
        wing(&mut b.mesh, side, options.array_cells, p);
    }

    // Antenna: a CFRP reflector of ≈ 12 kg with its pedestal (≈ 1.1e4 J/K), on the core through
    // the pedestal (0.5 W/K); the feed (≈ 3 kg) hangs on thin CFRP struts (0.1 W/K).
    let dish = b.part("dish", 1.1e4, 0.0);
    b.link(core, dish, 0.5);
    let feed = b.part("feed", 2.7e3, 0.0);
    b.link(dish, feed, 0.1);
    antenna(&mut b.mesh, options, dish, feed);

    // Small units: electronics box (12 kg, 20 W, bolted: 1 W/K), star tracker (3 kg, 8 W, on an
    // isolating bracket: 0.5 W/K), S-band antenna (0.5 kg, passive: 0.2 W/K).
    let boxes = b.part("electronics_box", 1.08e4, 20.0);
    b.link(core, boxes, 1.0);
    b.mesh.push_box(
        V3::new(0.77, -0.87, hz - 0.01),
        V3::new(1.13, -0.57, hz + 0.20),
        WHITE,
        boxes,
    );
    let tracker = b.part("star_tracker", 2.7e3, 8.0);
    b.link(core, tracker, 0.5);
    b.mesh.push_box(
        V3::new(-0.90, 0.50, -hz - 0.16),
        V3::new(-0.70, 0.70, -hz + 0.01),
        BLACK,
        tracker,
    );
    push_frustum(
        &mut b.mesh,
        [
            V3::new(-0.80, 0.60, -hz - 0.14),
            V3::new(-0.80, 0.60, -hz - 0.30),
        ],
        [0.06, 0.085],
        16,
        BLACK,
        tracker,
    );
    let sband = b.part("sband_antenna", 450.0, 0.0);
    b.link(core, sband, 0.2);
    push_frustum(
        &mut b.mesh,
        [
            V3::new(0.60, -0.50, -hz + 0.01),
            V3::new(0.60, -0.50, -hz - 0.12),
        ],
        [0.07, 0.07],
        16,
        WHITE,
        sband,
    );

    let mut model = TargetModel {
        name: "cloudsat".into(),
        mesh: b.mesh,
        materials: MATERIALS
            .iter()
            .map(
                |&(name, [diffuse, specular, roughness], [absorptivity, emissivity])| Material {
                    name: name.into(),
                    vis: VisOptics {
                        diffuse,
                        specular,
                        roughness,
                    },
                    thermal: ThermalOptics {
                        absorptivity,
                        emissivity,
                    },
                },
            )
            .collect(),
        parts: b.parts,
        links: b.links,
        emission_texture: DEFAULT_EMISSION_TEXTURE,
    };
    super::obj::canonicalize(&mut model);
    Ok(model)
}

/// `x` rounded to `decimals` places, so the sidecar shows the numbers as they were meant.
fn round_to(x: f64, decimals: i32) -> f64 {
    let scale = 10f64.powi(decimals);
    (x * scale).round() / scale
}

#[derive(Default)]
struct Builder {
    mesh: Mesh,
    parts: Vec<Part>,
    links: Vec<Link>,
}

impl Builder {
    fn part(&mut self, name: &str, heat_capacity_j_per_k: f64, internal_power_w: f64) -> u16 {
        self.parts.push(Part {
            name: name.into(),
            heat_capacity_j_per_k,
            internal_power_w,
        });
        (self.parts.len() - 1) as u16
    }

    fn link(&mut self, a: u16, b: u16, conductance_w_per_k: f64) {
        self.links.push(Link {
            a: a as usize,
            b: b as usize,
            conductance_w_per_k,
        });
    }
}

/// A face frame: `origin + a·u + b·v + h·n` with `n = u × v` (u, v orthonormal).
struct Frame {
    origin: V3,
    u: V3,
    v: V3,
}

impl Frame {
    fn n(&self) -> V3 {
        self.u.cross(&self.v)
    }

    fn at(&self, a: f64, b: f64, h: f64) -> V3 {
        self.origin + a * self.u + b * self.v + h * self.n()
    }

    fn local(&self, p: V3) -> [f64; 2] {
        let d = p - self.origin;
        [d.dot(&self.u), d.dot(&self.v)]
    }
}

/// Grid lines from 0 to `size` through every break, intervals at most `cell` long and equal
/// between consecutive breaks.
fn grid_lines(size: f64, breaks: &[f64], cell: f64) -> Vec<f64> {
    let mut b: Vec<f64> = breaks
        .iter()
        .copied()
        .filter(|&x| x > 1e-6 && x < size - 1e-6)
        .chain([0.0, size])
        .collect();
    b.sort_by(f64::total_cmp);
    b.dedup_by(|x, y| (*x - *y).abs() < 1e-6);
    let mut lines = vec![0.0];
    for w in b.windows(2) {
        let n = ((w[1] - w[0]) / cell - 1e-9).ceil().max(1.0) as usize;
        lines.extend((1..=n).map(|k| {
            if k == n {
                w[1]
            } else {
                w[0] + (w[1] - w[0]) * k as f64 / n as f64
            }
        }));
    }
    lines
}

/// A closed slab over a grid: the outer face (normal `n`) is the grid's cells, each with its
/// material, or a hole where `cell` gives `None`; the inner face is the same grid flat at depth
/// `thickness`; walls close every edge between a cell and a hole or the border. Outer vertices
/// inside the slab (all four cells around them present) are lifted by `lift` along `n`.
#[allow(clippy::too_many_arguments)]
fn push_slab(
    mesh: &mut Mesh,
    frame: &Frame,
    us: &[f64],
    vs: &[f64],
    thickness: f64,
    cell: &dyn Fn(usize, usize) -> Option<u16>,
    lift: &dyn Fn(usize, usize) -> f64,
    inner_material: u16,
    wall_material: u16,
    part: u16,
) {
    let (nu, nv) = (us.len() - 1, vs.len() - 1);
    let present = |i: isize, j: isize| {
        i >= 0
            && j >= 0
            && (i as usize) < nu
            && (j as usize) < nv
            && cell(i as usize, j as usize).is_some()
    };
    let id = |i: usize, j: usize| j * (nu + 1) + i;
    let mut outer = Vec::with_capacity((nu + 1) * (nv + 1));
    let mut inner = Vec::with_capacity((nu + 1) * (nv + 1));
    for (j, &b) in vs.iter().enumerate() {
        for (i, &a) in us.iter().enumerate() {
            let (si, sj) = (i as isize, j as isize);
            let interior = present(si - 1, sj - 1)
                && present(si, sj - 1)
                && present(si - 1, sj)
                && present(si, sj);
            let h = if interior { lift(i, j) } else { 0.0 };
            outer.push(mesh.push_vertex(frame.at(a, b, h)));
            inner.push(mesh.push_vertex(frame.at(a, b, -thickness)));
        }
    }
    for j in 0..nv {
        for i in 0..nu {
            let Some(material) = cell(i, j) else { continue };
            let o = |a, b| outer[id(a, b)];
            let n = |a, b| inner[id(a, b)];
            mesh.push_quad(
                [o(i, j), o(i + 1, j), o(i + 1, j + 1), o(i, j + 1)],
                material,
                part,
            );
            mesh.push_quad(
                [n(i, j), n(i, j + 1), n(i + 1, j + 1), n(i + 1, j)],
                inner_material,
                part,
            );
            let (si, sj) = (i as isize, j as isize);
            let w = wall_material;
            if !present(si - 1, sj) {
                mesh.push_quad([o(i, j), o(i, j + 1), n(i, j + 1), n(i, j)], w, part);
            }
            if !present(si + 1, sj) {
                mesh.push_quad(
                    [o(i + 1, j + 1), o(i + 1, j), n(i + 1, j), n(i + 1, j + 1)],
                    w,
                    part,
                );
            }
            if !present(si, sj - 1) {
                mesh.push_quad([o(i + 1, j), o(i, j), n(i, j), n(i + 1, j)], w, part);
            }
            if !present(si, sj + 1) {
                mesh.push_quad(
                    [o(i, j + 1), o(i + 1, j + 1), n(i + 1, j + 1), n(i, j + 1)],
                    w,
                    part,
                );
            }
        }
    }
}

/// One bus blanket: crinkled Kapton cells, taped seams at `seams` (fractions of the face's u
/// and v sizes) and edges, an optional rectangular cut-out `[u0, v0, u1, v1]`.
#[allow(clippy::too_many_arguments)]
fn blanket(
    mesh: &mut Mesh,
    frame: &Frame,
    size: [f64; 2],
    seams: [f64; 2],
    hole: Option<[f64; 4]>,
    options: &CloudsatOptions,
    rng: &mut ChaCha8Rng,
    part: u16,
) {
    let half = 0.5 * TAPE_WIDTH_M;
    let seam = [seams[0] * size[0], seams[1] * size[1]];
    let breaks = |k: usize| {
        let mut b = vec![seam[k] - half, seam[k] + half];
        if let Some(h) = hole {
            b.extend([h[k], h[k + 2]]);
        }
        b
    };
    let us = grid_lines(size[0], &breaks(0), options.mli_cell_m);
    let vs = grid_lines(size[1], &breaks(1), options.mli_cell_m);
    let (nu, nv) = (us.len() - 1, vs.len() - 1);
    let centre = |lines: &[f64], i: usize| 0.5 * (lines[i] + lines[i + 1]);
    let cell = |i: usize, j: usize| {
        let (a, b) = (centre(&us, i), centre(&vs, j));
        if let Some(h) = hole
            && a > h[0]
            && a < h[2]
            && b > h[1]
            && b < h[3]
        {
            return None;
        }
        let taped = (a - seam[0]).abs() < half || (b - seam[1]).abs() < half;
        Some(if taped { TAPE } else { MLI })
    };
    // One draw per grid vertex, in a fixed order, whatever the mask: the seed alone decides.
    let noise: Vec<f64> = (0..(nu + 1) * (nv + 1))
        .map(|_| options.crinkle_m * (2.0 * rng.random::<f64>() - 1.0))
        .collect();
    // The pillow bulges each panel between seams and edges like sin·sin.
    let pillow = |x: f64, k: usize| {
        let (lo, hi) = if x < seam[k] - half {
            (0.0, seam[k] - half)
        } else {
            (seam[k] + half, size[k])
        };
        (std::f64::consts::PI * ((x - lo) / (hi - lo)).clamp(0.0, 1.0)).sin()
    };
    let lift = |i: usize, j: usize| {
        let near_tape = (i.saturating_sub(1)..(i + 1).min(nu))
            .any(|a| (j.saturating_sub(1)..(j + 1).min(nv)).any(|b| cell(a, b) == Some(TAPE)));
        if near_tape {
            return 0.0;
        }
        options.pillow_m * pillow(us[i], 0) * pillow(vs[j], 1) + noise[j * (nu + 1) + i]
    };
    push_slab(
        mesh,
        frame,
        &us,
        &vs,
        MLI_THICKNESS_M,
        &cell,
        &lift,
        MLI_AL,
        TAPE,
        part,
    );
}

/// A solar-array wing on the `side` (±1) of the bus along y: cells on the +x face.
fn wing(mesh: &mut Mesh, side: f64, cells: [usize; 2], part: u16) {
    const MARGIN_M: f64 = 0.03;
    const GAP_M: f64 = 0.01;
    // Lines: margin, then cell/gap alternating, margin; interval k is a cell when k is odd.
    let lines = |size: f64, n: usize| {
        let w = (size - 2.0 * MARGIN_M - (n - 1) as f64 * GAP_M) / n as f64;
        let mut l = vec![0.0, MARGIN_M];
        for k in 0..n {
            let start = MARGIN_M + k as f64 * (w + GAP_M);
            l.push(start + w);
            if k + 1 < n {
                l.push(start + w + GAP_M);
            }
        }
        l.push(size);
        l
    };
    let us = lines(WING_SPAN_M, cells[0]);
    let vs = lines(WING_CHORD_M, cells[1]);
    let root = 0.5 * BUS_SIZE_M[1] + YOKE_LENGTH_M;
    let y0 = if side > 0.0 {
        root
    } else {
        -root - WING_SPAN_M
    };
    let frame = Frame {
        origin: V3::new(0.5 * WING_THICKNESS_M, y0, -0.5 * WING_CHORD_M),
        u: V3::y(),
        v: V3::z(),
    };
    let cell = |i: usize, j: usize| Some(if i % 2 == 1 && j % 2 == 1 { CELL } else { FILM });
    push_slab(
        mesh,
        &frame,
        &us,
        &vs,
        WING_THICKNESS_M,
        &cell,
        &|_, _| 0.0,
        BLACK,
        BLACK,
        part,
    );
    // Yoke: two struts from inside the bus blanket into the wing's root edge.
    let bus_face = side * (0.5 * BUS_SIZE_M[1] - 0.02);
    let into_wing = side * (root + 0.03);
    for zs in [-0.35, 0.35] {
        push_frustum(
            mesh,
            [V3::new(0.0, bus_face, zs), V3::new(0.0, into_wing, zs)],
            [0.015, 0.015],
            8,
            BLACK,
            part,
        );
    }
}

/// The radar antenna (dish and pedestal in `dish`, horn and struts in `feed`).
fn antenna(mesh: &mut Mesh, options: &CloudsatOptions, dish: u16, feed: u16) {
    let top = 0.5 * BUS_SIZE_M[2];
    let z_vertex = top + PEDESTAL_HEIGHT_M;
    let f = DISH_FOCAL_LENGTH_M;
    let r_rim = 0.5 * DISH_DIAMETER_M;
    let h = DISH_THICKNESS_M;
    let (ns, nr) = (options.dish_segments, options.dish_rings);
    let sag = |r: f64| r * r / (4.0 * f);
    let ring = |k: usize, s: usize, lower: f64| {
        let r = r_rim * k as f64 / nr as f64;
        let phi = std::f64::consts::TAU * (s % ns) as f64 / ns as f64;
        V3::new(r * phi.cos(), r * phi.sin(), z_vertex + sag(r) - lower)
    };
    // Front (concave, white) and back (aluminised MLI) surfaces; the pole is one vertex each.
    let front_pole = mesh.push_vertex(V3::new(0.0, 0.0, z_vertex));
    let back_pole = mesh.push_vertex(V3::new(0.0, 0.0, z_vertex - h));
    let mut front = vec![vec![front_pole; ns]];
    let mut back = vec![vec![back_pole; ns]];
    for k in 1..=nr {
        front.push((0..ns).map(|s| mesh.push_vertex(ring(k, s, 0.0))).collect());
        back.push((0..ns).map(|s| mesh.push_vertex(ring(k, s, h))).collect());
    }
    for s in 0..ns {
        let s1 = (s + 1) % ns;
        mesh.push_triangle([front_pole, front[1][s], front[1][s1]], WHITE, dish);
        mesh.push_triangle([back_pole, back[1][s1], back[1][s]], MLI_AL, dish);
        for k in 1..nr {
            let (a, b) = (&front[k], &front[k + 1]);
            mesh.push_quad([a[s], b[s], b[s1], a[s1]], WHITE, dish);
            let (a, b) = (&back[k], &back[k + 1]);
            mesh.push_quad([a[s], a[s1], b[s1], b[s]], MLI_AL, dish);
        }
        let (fr, bk) = (&front[nr], &back[nr]);
        mesh.push_quad([fr[s], bk[s], bk[s1], fr[s1]], WHITE, dish);
    }
    // Pedestal, wrapped in MLI, from inside the top blanket to inside the shell.
    push_frustum(
        mesh,
        [
            V3::new(0.0, 0.0, top - 0.01),
            V3::new(0.0, 0.0, z_vertex - 0.5 * h),
        ],
        [0.30, 0.30],
        24,
        MLI,
        dish,
    );
    // Feed: horn mouth at the focus facing the dish, a housing behind it, three struts from
    // inside the rim into the housing.
    let z_focus = z_vertex + f;
    push_frustum(
        mesh,
        [
            V3::new(0.0, 0.0, z_focus),
            V3::new(0.0, 0.0, z_focus + 0.18),
        ],
        [0.07, 0.03],
        16,
        AL,
        feed,
    );
    push_frustum(
        mesh,
        [
            V3::new(0.0, 0.0, z_focus + 0.16),
            V3::new(0.0, 0.0, z_focus + 0.30),
        ],
        [0.045, 0.045],
        16,
        BLACK,
        feed,
    );
    for k in 0..3 {
        let phi = std::f64::consts::FRAC_PI_2 + std::f64::consts::TAU * k as f64 / 3.0;
        let (c, s) = (phi.cos(), phi.sin());
        let r0 = r_rim - 0.03;
        push_frustum(
            mesh,
            [
                V3::new(r0 * c, r0 * s, z_vertex + sag(r0) - 0.5 * h),
                V3::new(0.03 * c, 0.03 * s, z_focus + 0.22),
            ],
            [0.012, 0.012],
            6,
            BLACK,
            feed,
        );
    }
}

/// A closed frustum (a cylinder when the radii are equal) from `ends[0]` to `ends[1]`.
fn push_frustum(
    mesh: &mut Mesh,
    ends: [V3; 2],
    radii: [f64; 2],
    segments: usize,
    material: u16,
    part: u16,
) {
    let a = (ends[1] - ends[0]).normalize();
    let helper = if a.x.abs() < 0.9 { V3::x() } else { V3::y() };
    let e1 = helper.cross(&a).normalize();
    let e2 = a.cross(&e1);
    let rings: Vec<Vec<u32>> = (0..2)
        .map(|e| {
            (0..segments)
                .map(|s| {
                    let phi = std::f64::consts::TAU * s as f64 / segments as f64;
                    mesh.push_vertex(ends[e] + radii[e] * (phi.cos() * e1 + phi.sin() * e2))
                })
                .collect()
        })
        .collect();
    let c0 = mesh.push_vertex(ends[0]);
    let c1 = mesh.push_vertex(ends[1]);
    for s in 0..segments {
        let s1 = (s + 1) % segments;
        let (r0, r1) = (&rings[0], &rings[1]);
        mesh.push_quad([r0[s], r0[s1], r1[s1], r1[s]], material, part);
        mesh.push_triangle([c1, r1[s], r1[s1]], material, part);
        mesh.push_triangle([c0, r0[s1], r0[s]], material, part);
    }
}

/// How well one part keeps the mesh conventions.
#[derive(Clone, Debug, PartialEq)]
pub struct PartSolidity {
    pub name: String,
    pub triangles: usize,
    /// Undirected edges not used exactly once in each direction by the part's triangles (open
    /// boundaries, edges shared by more than two triangles, or neighbours wound alike).
    pub bad_edges: usize,
    /// Triangles whose smallest height is under [`DEGENERATE_HEIGHT_M`].
    pub degenerate_triangles: usize,
    /// `Σ a·(b × c)/6`: positive for a closed solid whose normals point out, m³.
    pub signed_volume_m3: f64,
    pub area_m2: f64,
}

/// A triangle lower than this (twice its area over its longest side) counts as degenerate, m:
/// ten times the f32 spacing at 5 m, so it is a real sliver, not rounding.
pub const DEGENERATE_HEIGHT_M: f64 = 1e-5;

impl PartSolidity {
    /// A closed, outward, non-degenerate solid (or a part with no surface at all).
    pub fn is_solid(&self) -> bool {
        self.triangles == 0
            || (self.bad_edges == 0
                && self.degenerate_triangles == 0
                && self.signed_volume_m3 > 0.0)
    }
}

/// Checks every part against the mesh conventions: closed (each undirected edge used by two of
/// the part's triangles, in opposite directions), outward (positive signed volume), no slivers.
pub fn check_solids(model: &TargetModel) -> Vec<PartSolidity> {
    let mesh = &model.mesh;
    let mut out: Vec<PartSolidity> = model
        .parts
        .iter()
        .map(|p| PartSolidity {
            name: p.name.clone(),
            triangles: 0,
            bad_edges: 0,
            degenerate_triangles: 0,
            signed_volume_m3: 0.0,
            area_m2: 0.0,
        })
        .collect();
    let mut edges: Vec<std::collections::HashMap<(u32, u32), [u32; 2]>> =
        vec![Default::default(); model.parts.len()];
    for (i, t) in mesh.triangles.iter().enumerate() {
        let Some(s) = out.get_mut(t.part as usize) else {
            continue;
        };
        let [a, b, c] = mesh.corners(i);
        s.triangles += 1;
        s.area_m2 += mesh.area(i);
        s.signed_volume_m3 += a.dot(&b.cross(&c)) / 6.0;
        let longest = [(b - a).norm(), (c - b).norm(), (a - c).norm()]
            .into_iter()
            .fold(0.0, f64::max);
        if mesh.area_vector(i).norm() < DEGENERATE_HEIGHT_M * longest || longest == 0.0 {
            s.degenerate_triangles += 1;
        }
        for k in 0..3 {
            let (p, q) = (t.v[k], t.v[(k + 1) % 3]);
            let e = edges[t.part as usize]
                .entry((p.min(q), p.max(q)))
                .or_default();
            e[usize::from(p > q)] += 1;
        }
    }
    for (s, e) in out.iter_mut().zip(&edges) {
        s.bad_edges = e.values().filter(|c| **c != [1, 1]).count();
    }
    out
}

/// Counts and extents of a model, for `vistir target show`.
#[derive(Clone, Debug)]
pub struct TargetSummary {
    pub name: String,
    pub vertices: usize,
    pub triangles: usize,
    pub bounds_m: Option<([f32; 3], [f32; 3])>,
    pub emission_texture: EmissionTexture,
    pub parts: Vec<(Part, PartSolidity)>,
    /// Each material with its triangle count and area, m².
    pub materials: Vec<(Material, usize, f64)>,
    pub links: Vec<(String, String, f64)>,
}

/// Summarises a model (parts and materials in the model's order).
pub fn summary(model: &TargetModel) -> TargetSummary {
    let mut materials: Vec<(Material, usize, f64)> = model
        .materials
        .iter()
        .map(|m| (m.clone(), 0, 0.0))
        .collect();
    for (i, t) in model.mesh.triangles.iter().enumerate() {
        if let Some(m) = materials.get_mut(t.material as usize) {
            m.1 += 1;
            m.2 += model.mesh.area(i);
        }
    }
    let name = |i: usize| {
        model
            .parts
            .get(i)
            .map_or("?", |p| p.name.as_str())
            .to_string()
    };
    TargetSummary {
        name: model.name.clone(),
        vertices: model.mesh.positions.len(),
        triangles: model.mesh.triangles.len(),
        bounds_m: model.mesh.bounds(),
        emission_texture: model.emission_texture,
        parts: model
            .parts
            .iter()
            .cloned()
            .zip(check_solids(model))
            .collect(),
        materials,
        links: model
            .links
            .iter()
            .map(|l| (name(l.a), name(l.b), l.conductance_w_per_k))
            .collect(),
    }
}

impl std::fmt::Display for TargetSummary {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        writeln!(
            f,
            "target {}: {} triangles, {} vertices, {} parts, {} materials, {} links",
            self.name,
            self.triangles,
            self.vertices,
            self.parts.len(),
            self.materials.len(),
            self.links.len()
        )?;
        if let Some((lo, hi)) = self.bounds_m {
            writeln!(
                f,
                "bounds: x {:.3} … {:.3} m, y {:.3} … {:.3} m, z {:.3} … {:.3} m",
                lo[0], hi[0], lo[1], hi[1], lo[2], hi[2]
            )?;
        }
        writeln!(
            f,
            "emission texture: {} K over {} m",
            self.emission_texture.amplitude_k, self.emission_texture.scale_m
        )?;
        writeln!(f, "parts:")?;
        for (p, s) in &self.parts {
            let shape = if s.triangles == 0 {
                "no surface".to_string()
            } else if s.is_solid() {
                format!("closed, {:.3} m², {:.4} m³", s.area_m2, s.signed_volume_m3)
            } else {
                format!(
                    "NOT A CLOSED OUTWARD SOLID ({} bad edges, {} degenerate triangles, volume {:.4} m³)",
                    s.bad_edges, s.degenerate_triangles, s.signed_volume_m3
                )
            };
            writeln!(
                f,
                "  {:<16} {:>6} triangles  C {:>9.1} J/K  P {:>6.1} W  {shape}",
                p.name, s.triangles, p.heat_capacity_j_per_k, p.internal_power_w
            )?;
        }
        writeln!(f, "materials:")?;
        for (m, n, area) in &self.materials {
            writeln!(
                f,
                "  {:<16} {:>6} triangles {:>7.3} m²  α {:.2} ε {:.2}  diffuse {:.3} specular {:.3} roughness {:.3}",
                m.name,
                n,
                area,
                m.thermal.absorptivity,
                m.thermal.emissivity,
                m.vis.diffuse,
                m.vis.specular,
                m.vis.roughness
            )?;
        }
        writeln!(f, "links:")?;
        for (a, b, g) in &self.links {
            writeln!(f, "  {a} – {b}: {g:.3} W/K")?;
        }
        Ok(())
    }
}
