//! The seeded emission texture: small, smooth temperature variations laid over the target's
//! surfaces (the paper's randomized emission texture), on top of each node's temperature.

use nalgebra::Vector3;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;

use super::ThermalError;
use crate::render::EmissionTexture;

/// Octaves of the emission texture (frequency doubling, amplitude halving). A third would add
/// 5 % of the variance at 50 % more cost per call.
const OCTAVES: usize = 2;
/// Gradient table size (a power of two).
const GRADIENTS: usize = 256;
/// Lattice cells of the first octave per correlation length: sets the distance at which the
/// field's autocorrelation falls to 1/e to `scale_m` (measured: see `tests/thermal.rs`).
const LATTICE_PER_SCALE: f64 = 0.46;

#[derive(Clone, Debug)]
struct Octave {
    /// Random rotation times the octave's lattice frequency, cells per metre.
    lattice_from_body: [[f64; 3]; 3],
    offset: [f64; 3],
    weight: f64,
    key: u64,
}

/// The seeded emission texture: a smooth random temperature offset over the target's surface,
/// the paper's "randomized emission texture".
///
/// Two octaves of gradient (Perlin) noise with random unit gradients, each octave seen through
/// its own random rotation and offset (so the lattice of one octave never lines up with the
/// other's, and neither with the body axes), weights 1 and ½, frequencies f₀ and 2f₀. For random
/// unit gradients the variance
/// of one octave averaged over a lattice cell is `A²B` with the 1-D integrals
/// `A = ∫₀¹ (w² + (1−w)²)`, `B = ∫₀¹ ((1−w)²u² + w²(1−u)²)` of the quintic fade `w(u)`; the sum
/// is scaled by `amplitude / √(A²B·Σweight²)` so its standard deviation over the surface is
/// `amplitude_k`. Its autocorrelation falls to 1/e at `scale_m` (f₀ set by
/// `LATTICE_PER_SCALE`). Deterministic for a seed, `Send + Sync`, no allocation per call.
#[derive(Clone, Debug)]
pub struct EmissionField {
    octaves: [Octave; OCTAVES],
    gradients: Box<[[f64; 3]; GRADIENTS]>,
    scale: f64,
}

fn fade(u: f64) -> f64 {
    u * u * u * (u * (u * 6.0 - 15.0) + 10.0)
}

/// `A²B` of the type doc, by the midpoint rule (exact to ~1e-9 for this polynomial).
fn single_octave_variance() -> f64 {
    const N: usize = 2000;
    let (mut a, mut b) = (0.0, 0.0);
    for i in 0..N {
        let u = (i as f64 + 0.5) / N as f64;
        let w = fade(u);
        a += w * w + (1.0 - w) * (1.0 - w);
        b += (1.0 - w) * (1.0 - w) * u * u + w * w * (1.0 - u) * (1.0 - u);
    }
    let (a, b) = (a / N as f64, b / N as f64);
    a * a * b
}

impl EmissionField {
    /// The field of `texture` for `seed` (deterministic; any two seeds give unrelated fields).
    pub fn new(texture: &EmissionTexture, seed: u64) -> Result<Self, ThermalError> {
        if !(texture.amplitude_k >= 0.0 && texture.amplitude_k.is_finite()) {
            return Err(ThermalError::Texture {
                field: "amplitude_k",
                value: texture.amplitude_k,
                requirement: "finite and ≥ 0",
            });
        }
        if !(texture.scale_m > 0.0 && texture.scale_m.is_finite()) {
            return Err(ThermalError::Texture {
                field: "scale_m",
                value: texture.scale_m,
                requirement: "finite and > 0",
            });
        }
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        fn normal(rng: &mut ChaCha8Rng) -> f64 {
            rng.sample(StandardNormal)
        }
        let mut gradients = Box::new([[0.0; 3]; GRADIENTS]);
        for g in gradients.iter_mut() {
            let v = Vector3::new(normal(&mut rng), normal(&mut rng), normal(&mut rng)).normalize();
            *g = [v.x, v.y, v.z];
        }
        let f0 = LATTICE_PER_SCALE / texture.scale_m;
        let octaves = std::array::from_fn(|o| {
            let q = nalgebra::UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(
                normal(&mut rng),
                normal(&mut rng),
                normal(&mut rng),
                normal(&mut rng),
            ));
            let m = q.to_rotation_matrix().into_inner() * (f0 * (1u32 << o) as f64);
            let mut offset = [0.0; 3];
            offset.iter_mut().for_each(|c| *c = 1e3 * normal(&mut rng));
            Octave {
                lattice_from_body: std::array::from_fn(|r| [m[(r, 0)], m[(r, 1)], m[(r, 2)]]),
                offset,
                weight: 0.5f64.powi(o as i32),
                key: rng.random(),
            }
        });
        let weights2: f64 = (0..OCTAVES).map(|o| 0.25f64.powi(o as i32)).sum();
        Ok(Self {
            octaves,
            gradients,
            scale: texture.amplitude_k / (single_octave_variance() * weights2).sqrt(),
        })
    }

    /// Temperature offset at body-frame point `p` (metres), K.
    pub fn offset_k(&self, p: &Vector3<f64>) -> f64 {
        let mut sum = 0.0;
        for o in &self.octaves {
            let m = &o.lattice_from_body;
            let x = std::array::from_fn(|r| {
                m[r][0] * p.x + m[r][1] * p.y + m[r][2] * p.z + o.offset[r]
            });
            sum += o.weight * self.gradient_noise(x, o.key);
        }
        sum * self.scale
    }

    fn gradient_noise(&self, x: [f64; 3], key: u64) -> f64 {
        // `floor` is a library call on the baseline x86-64 target (no SSE4.1); truncation and a
        // correction are not. Offsets keep coordinates far inside the i64 range.
        let cell = x.map(|v| {
            let t = v as i64;
            t - i64::from((t as f64) > v)
        });
        let u: [f64; 3] = std::array::from_fn(|k| x[k] - cell[k] as f64);
        let w = u.map(fade);
        // The hash of a vertex is a finaliser over the xor of one product per axis, so the
        // products of the cell's two planes per axis are computed once.
        let axis = |k: usize| {
            let h = (cell[k] as u64).wrapping_mul(LATTICE_HASH_MULTIPLIERS[k]);
            [h, h.wrapping_add(LATTICE_HASH_MULTIPLIERS[k])]
        };
        let (hx, hy, hz) = (axis(0), axis(1), axis(2));
        let corner = |dx: usize, dy: usize, dz: usize| {
            let g = &self.gradients[lattice_index(key ^ hx[dx] ^ hy[dy] ^ hz[dz])];
            g[0] * (u[0] - dx as f64) + g[1] * (u[1] - dy as f64) + g[2] * (u[2] - dz as f64)
        };
        let lerp = |a: f64, b: f64, t: f64| a + (b - a) * t;
        let x00 = lerp(corner(0, 0, 0), corner(1, 0, 0), w[0]);
        let x10 = lerp(corner(0, 1, 0), corner(1, 1, 0), w[0]);
        let x01 = lerp(corner(0, 0, 1), corner(1, 0, 1), w[0]);
        let x11 = lerp(corner(0, 1, 1), corner(1, 1, 1), w[0]);
        lerp(lerp(x00, x10, w[1]), lerp(x01, x11, w[1]), w[2])
    }
}

/// Odd multipliers of the lattice coordinates in the vertex hash.
const LATTICE_HASH_MULTIPLIERS: [u64; 3] = [
    0x9E37_79B9_7F4A_7C15,
    0xC2B2_AE3D_27D4_EB4F,
    0x1656_67B1_9E37_79F9,
];

/// A lattice vertex's gradient index from `key ^ x·m₀ ^ y·m₁ ^ z·m₂`: a multiply–xorshift
/// finaliser.
fn lattice_index(mut h: u64) -> usize {
    h ^= h >> 32;
    h = h.wrapping_mul(0xD6E8_FEB8_6659_FD93);
    h ^= h >> 32;
    (h as usize) & (GRADIENTS - 1)
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    /// Sampled against predicted one-octave variance (measured 1.4e-3 relative, 40,000 points).
    const OCTAVE_VARIANCE_TOL_REL: f64 = 5e-3;

    #[test]
    fn one_octave_variance_matches_sampling() {
        // The A²B formula against the field itself, one octave's worth: sample one lattice cell
        // densely with a fixed gradient table and average over many cells.
        let tex = EmissionTexture {
            amplitude_k: 1.0,
            scale_m: 1.0,
        };
        let field = EmissionField::new(&tex, 3).unwrap();
        let mut sum2 = 0.0;
        let n = 40_000;
        let mut rng = ChaCha8Rng::seed_from_u64(4);
        for _ in 0..n {
            let x = std::array::from_fn(|_| rng.random::<f64>() * 200.0);
            sum2 += field.gradient_noise(x, 99).powi(2);
        }
        let measured = sum2 / n as f64;
        let predicted = single_octave_variance();
        println!("one-octave variance: sampled {measured:.5}, A²B {predicted:.5}");
        assert!((measured / predicted - 1.0).abs() < OCTAVE_VARIANCE_TOL_REL);
    }
}
