//! A target as data: a triangle mesh in the target's body frame whose triangles name a
//! material (how the surface reflects and emits) and a part (the thermal node it belongs to).
//!
//! Conventions every mesh in vistir keeps, so that the ray tracer can cull back faces and the
//! thermal model can treat each triangle as one radiating side:
//! - positions are metres in `Target` axes;
//! - every part is a closed solid (thin plates are thin boxes), its triangles wound
//!   counter-clockwise seen from outside, so the geometric normal `(b − a) × (c − a)` points out;
//! - a triangle's material and part are indices into [`TargetModel::materials`] and
//!   [`TargetModel::parts`].

use nalgebra::Vector3;

/// One triangle: three vertex indices, its material and its part.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Triangle {
    pub v: [u32; 3],
    pub material: u16,
    pub part: u16,
}

/// Vertices and triangles, no per-vertex attributes (all shading is flat).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Mesh {
    pub positions: Vec<[f32; 3]>,
    pub triangles: Vec<Triangle>,
}

impl Mesh {
    /// Corners of triangle `i` in `f64`.
    pub fn corners(&self, i: usize) -> [Vector3<f64>; 3] {
        let t = &self.triangles[i];
        t.v.map(|k| {
            let p = self.positions[k as usize];
            Vector3::new(p[0] as f64, p[1] as f64, p[2] as f64)
        })
    }

    /// `(b − a) × (c − a)`: twice the area, along the outward normal.
    pub fn area_vector(&self, i: usize) -> Vector3<f64> {
        let [a, b, c] = self.corners(i);
        (b - a).cross(&(c - a))
    }

    pub fn area(&self, i: usize) -> f64 {
        0.5 * self.area_vector(i).norm()
    }

    /// Unit outward normal of triangle `i` (zero for a degenerate triangle).
    pub fn normal(&self, i: usize) -> Vector3<f64> {
        let n = self.area_vector(i);
        let len = n.norm();
        if len > 0.0 { n / len } else { Vector3::zeros() }
    }

    pub fn centroid(&self, i: usize) -> Vector3<f64> {
        let [a, b, c] = self.corners(i);
        (a + b + c) / 3.0
    }

    /// Axis-aligned bounds `(min, max)`; `None` for an empty mesh.
    pub fn bounds(&self) -> Option<([f32; 3], [f32; 3])> {
        let mut it = self.positions.iter();
        let first = *it.next()?;
        Some(it.fold((first, first), |(lo, hi), p| {
            (
                [lo[0].min(p[0]), lo[1].min(p[1]), lo[2].min(p[2])],
                [hi[0].max(p[0]), hi[1].max(p[1]), hi[2].max(p[2])],
            )
        }))
    }

    /// Appends a vertex, returning its index.
    pub fn push_vertex(&mut self, p: Vector3<f64>) -> u32 {
        self.positions.push([p.x as f32, p.y as f32, p.z as f32]);
        (self.positions.len() - 1) as u32
    }

    /// Appends triangle `a, b, c` (counter-clockwise seen from outside).
    pub fn push_triangle(&mut self, v: [u32; 3], material: u16, part: u16) {
        self.triangles.push(Triangle { v, material, part });
    }

    /// Appends the quad `a, b, c, d` (counter-clockwise seen from outside) as two triangles.
    pub fn push_quad(&mut self, v: [u32; 4], material: u16, part: u16) {
        self.push_triangle([v[0], v[1], v[2]], material, part);
        self.push_triangle([v[0], v[2], v[3]], material, part);
    }

    /// Appends the closed, outward-wound axis-aligned box from `lo` to `hi` (12 triangles).
    pub fn push_box(&mut self, lo: Vector3<f64>, hi: Vector3<f64>, material: u16, part: u16) {
        let c: Vec<u32> = (0..8)
            .map(|k| {
                let pick = |bit: usize, l: f64, h: f64| if k & bit != 0 { h } else { l };
                self.push_vertex(Vector3::new(
                    pick(4, lo.x, hi.x),
                    pick(2, lo.y, hi.y),
                    pick(1, lo.z, hi.z),
                ))
            })
            .collect();
        // c[xyz as bits]: −x, +x, −y, +y, −z, +z, each counter-clockwise seen from outside.
        for q in [
            [0, 1, 3, 2],
            [4, 6, 7, 5],
            [0, 4, 5, 1],
            [2, 3, 7, 6],
            [0, 2, 6, 4],
            [1, 5, 7, 3],
        ] {
            self.push_quad(q.map(|i| c[i]), material, part);
        }
    }

    /// Appends every vertex and triangle of `other`, its indices shifted.
    pub fn append(&mut self, other: &Mesh) {
        let base = self.positions.len() as u32;
        self.positions.extend_from_slice(&other.positions);
        self.triangles
            .extend(other.triangles.iter().map(|t| Triangle {
                v: t.v.map(|k| k + base),
                ..*t
            }));
    }
}

/// How a surface looks to the VIS camera (a single broad band, monochrome).
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct VisOptics {
    /// Lambertian (diffuse) reflectance, 0–1.
    pub diffuse: f64,
    /// Specular reflectance at normal incidence, 0–1 (Schlick's Fresnel raises it at grazing
    /// angles).
    pub specular: f64,
    /// GGX roughness α of the specular lobe (small is a sharp glint), > 0.
    pub roughness: f64,
}

/// How a surface exchanges heat by radiation.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ThermalOptics {
    /// Solar absorptivity α (0.2–4 µm), 0–1.
    pub absorptivity: f64,
    /// Infrared hemispherical emissivity ε, 0–1; the TIR band uses the same value.
    pub emissivity: f64,
}

/// A named surface finish.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Material {
    pub name: String,
    pub vis: VisOptics,
    pub thermal: ThermalOptics,
}

/// A thermal node: a component (or one face of one) that has one temperature.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Part {
    pub name: String,
    /// Heat capacity m·c, J/K, > 0.
    pub heat_capacity_j_per_k: f64,
    /// Electrical power dissipated inside, W, ≥ 0.
    #[serde(default)]
    pub internal_power_w: f64,
}

/// A conductive link between two parts (by index), W/K.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Link {
    pub a: usize,
    pub b: usize,
    pub conductance_w_per_k: f64,
}

/// The seeded spatial emission texture laid over every surface: smooth temperature variations
/// (the paper's randomized emission texture), in kelvin.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EmissionTexture {
    /// Standard deviation of the temperature offset, K.
    pub amplitude_k: f64,
    /// Correlation length of the variations, m.
    pub scale_m: f64,
}

/// Everything vistir knows about a target: its shape, finishes and thermal network.
#[derive(Clone, Debug, PartialEq)]
pub struct TargetModel {
    pub name: String,
    pub mesh: Mesh,
    pub materials: Vec<Material>,
    pub parts: Vec<Part>,
    pub links: Vec<Link>,
    pub emission_texture: EmissionTexture,
}
