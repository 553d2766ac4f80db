//! Blackbody radiometry: Planck's law, its integral over a spectral band, the band's share of
//! the total exitance, and a fast table for temperature ↔ in-band radiance.
//!
//! **Units.** Wavelengths in metres, temperatures in kelvin, spectral radiance in
//! W/(m²·sr·m), band radiance in W/(m²·sr), exitance in W/m².
//!
//! **Band integral.** With `x = c₂/(λT)` (`c₂ = hc/k`), Planck's law integrates to
//!
//! ```text
//! L(T; λ₁, λ₂) = ∫ B_λ(λ, T) dλ = K·T⁴ · ∫_{x(λ₂)}^{x(λ₁)} x³/(eˣ − 1) dx,     K = 2k⁴/(h³c²),
//! dL/dT        = ∫ ∂B_λ/∂T dλ   = K·T³ · ∫_{x(λ₂)}^{x(λ₁)} x⁴eˣ/(eˣ − 1)² dx,
//! ```
//!
//! and over all wavelengths the first integral is π⁴/15, i.e. `σT⁴/π`. Both integrands are
//! analytic in a strip of half-width 2π about the real axis (the poles of `1/(eˣ − 1)` sit at
//! `2πin`), so composite 10-point Gauss–Legendre on panels of width 4 converges to round-off
//! (the Bernstein-ellipse bound is ≈ 6.4⁻²⁰ ≈ 1e-16 per panel). The range in `x` is cut 64
//! beyond `max(x(λ₂), 3)`: the integrands fall like `x⁴e⁻ˣ` past their peaks (x ≈ 2.8 and
//! 3.8), so the dropped tail is < 1e-20 of the integral. `tests/sensor.rs` measures 6.9e-15
//! relative against `σT⁴/π` (1 nm – 100 m, 3–5772 K), 4.0e-15 against the independent
//! Widger–Woodall series, and dL/dT within 2.8e-11 of a five-point difference.
//!
//! **Table.** [`BandTable`] samples `ln L` and `d ln L / d ln T` on a grid uniform in `ln T`
//! (3–600 K by default) and interpolates with cubic Hermite splines; in these variables the Wien
//! regime is nearly a straight line, so the grid needs no refinement at the cold end. The
//! accuracy is measured in `tests/sensor.rs` and quoted on [`BandTable`].

// `!(x > 0.0)` below is the test that also rejects NaN, on purpose.
#![allow(clippy::neg_cmp_op_on_partial_ord)]

/// Planck constant, J·s (exact, SI 2019).
pub const H_PLANCK: f64 = 6.626_070_15e-34;
/// Speed of light in vacuum, m/s (exact).
pub const C_LIGHT: f64 = 299_792_458.0;
/// Boltzmann constant, J/K (exact, SI 2019).
pub const K_BOLTZMANN: f64 = 1.380_649e-23;
/// Stefan–Boltzmann constant, W/(m²·K⁴), `2π⁵k⁴/(15h³c²)` (exact given h, c, k; CODATA's
/// rounded 5.670 374 419e-8 is 3e-11 low).
pub const SIGMA_SB: f64 = 5.670_374_419_184_429_4e-8;
/// First radiation constant for radiance, `2hc²`, W·m²/sr.
pub const C1L: f64 = 2.0 * H_PLANCK * C_LIGHT * C_LIGHT;
/// Second radiation constant, `hc/k`, m·K.
pub const C2: f64 = H_PLANCK * C_LIGHT / K_BOLTZMANN;

/// The TIR camera's band (SPECS §10: an uncooled microbolometer, 7.5–13.5 µm), metres.
pub const TIR_BAND_M: (f64, f64) = (7.5e-6, 13.5e-6);

/// How far past `max(x_lo, 3)` the integrals in `x = c₂/(λT)` are carried (see the module doc).
const X_TAIL: f64 = 64.0;
/// Width in `x` of one Gauss–Legendre panel.
const PANEL_WIDTH: f64 = 4.0;

/// 10-point Gauss–Legendre nodes (positive half) and weights on [−1, 1] (Abramowitz & Stegun
/// table 25.4); exact for polynomials of degree ≤ 19 (checked by a unit test below).
const GL_NODES: [f64; 5] = [
    0.148_874_338_981_631_2,
    0.433_395_394_129_247_2,
    0.679_409_568_299_024_4,
    0.865_063_366_688_984_5,
    0.973_906_528_517_171_7,
];
const GL_WEIGHTS: [f64; 5] = [
    0.295_524_224_714_752_9,
    0.269_266_719_309_996_4,
    0.219_086_362_515_982_04,
    0.149_451_349_150_580_6,
    0.066_671_344_308_688_14,
];

/// Spectral radiance of a blackbody, W/(m²·sr·m): `B_λ = 2hc²/λ⁵ / (exp(c₂/(λT)) − 1)`.
/// 0 for `t_k ≤ 0`; NaN for a non-positive or non-finite wavelength.
pub fn spectral_radiance(lambda_m: f64, t_k: f64) -> f64 {
    if !(lambda_m > 0.0 && lambda_m.is_finite()) {
        return f64::NAN;
    }
    if t_k <= 0.0 {
        return 0.0;
    }
    let x = C2 / (lambda_m * t_k);
    // x³/expm1 form, written with e^{-x} so that large x underflows to 0 instead of inf/inf.
    let e = (-x).exp();
    C1L / lambda_m.powi(5) * e / (-(-x).exp_m1())
}

/// In-band radiance and its temperature derivative of a blackbody.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BandRadiance {
    /// ∫ B_λ dλ over the band, W/(m²·sr).
    pub radiance_w_m2_sr: f64,
    /// d/dT of the above, W/(m²·sr·K).
    pub d_radiance_dt: f64,
}

/// Blackbody radiance in the band `[lo_m, hi_m]` (metres), W/(m²·sr), and its derivative in T.
/// Both are 0 for `t_k ≤ 0` or an empty band. See the module doc for the method.
pub fn band_radiance_and_derivative(t_k: f64, lo_m: f64, hi_m: f64) -> BandRadiance {
    let zero = BandRadiance {
        radiance_w_m2_sr: 0.0,
        d_radiance_dt: 0.0,
    };
    if !(t_k > 0.0) || !(hi_m > lo_m) || !(lo_m >= 0.0) {
        return zero;
    }
    // x decreases with λ: the band [lo, hi] is x ∈ [x(hi), x(lo)].
    let x_a = C2 / (hi_m * t_k);
    let x_b = if lo_m > 0.0 {
        C2 / (lo_m * t_k)
    } else {
        f64::INFINITY
    };
    let x_b = x_b.min(x_a.max(3.0) + X_TAIL);
    if !(x_b > x_a) || x_a > 745.0 {
        // e^{-x} underflows: nothing left to integrate in f64.
        return zero;
    }
    let panels = ((x_b - x_a) / PANEL_WIDTH).ceil().max(1.0) as usize;
    let width = (x_b - x_a) / panels as f64;
    let (mut i3, mut i4) = (0.0, 0.0);
    for p in 0..panels {
        let mid = x_a + (p as f64 + 0.5) * width;
        let half = 0.5 * width;
        for (&node, &weight) in GL_NODES.iter().zip(&GL_WEIGHTS) {
            for x in [mid - half * node, mid + half * node] {
                let (f3, f4) = integrands(x);
                i3 += weight * half * f3;
                i4 += weight * half * f4;
            }
        }
    }
    let k = 2.0 * K_BOLTZMANN.powi(4) / (H_PLANCK.powi(3) * C_LIGHT * C_LIGHT);
    BandRadiance {
        radiance_w_m2_sr: k * t_k.powi(4) * i3,
        d_radiance_dt: k * t_k.powi(3) * i4,
    }
}

/// `x³/(eˣ − 1)` and `x⁴eˣ/(eˣ − 1)²`, without overflow for large `x`.
#[inline]
fn integrands(x: f64) -> (f64, f64) {
    let e = (-x).exp();
    let d = -(-x).exp_m1(); // 1 − e^{-x}, accurate for small x
    let x3 = x * x * x;
    (x3 * e / d, x3 * x * e / (d * d))
}

/// Blackbody radiance in the band `[lo_m, hi_m]`, W/(m²·sr).
pub fn band_radiance(t_k: f64, lo_m: f64, hi_m: f64) -> f64 {
    band_radiance_and_derivative(t_k, lo_m, hi_m).radiance_w_m2_sr
}

/// Fraction (0–1) of a blackbody's total exitance `σT⁴` that falls in `[lo_m, hi_m]`:
/// `π·L_band/(σT⁴)`. E.g. the Earth's effective 255 K in the TIR band, or the Sun's 5772 K in
/// the visible. 0 for `t_k ≤ 0`.
pub fn band_fraction(t_k: f64, lo_m: f64, hi_m: f64) -> f64 {
    if !(t_k > 0.0) {
        return 0.0;
    }
    std::f64::consts::PI * band_radiance(t_k, lo_m, hi_m) / (SIGMA_SB * t_k.powi(4))
}

/// The temperature of a blackbody with total exitance `exitance_w_m2`, K: `(M/σ)^{1/4}` (e.g.
/// the Earth's outgoing long-wave radiation 237 W/m² gives ≈ 254.3 K).
pub fn effective_temperature(exitance_w_m2: f64) -> f64 {
    (exitance_w_m2.max(0.0) / SIGMA_SB).powf(0.25)
}

/// In-band radiance leaving an opaque grey Lambertian surface, W/(m²·sr):
/// `ε·L_bb(T) + (1 − ε)·E/π`, where `blackbody_radiance` is `L_bb(T)` in the band and
/// `in_band_irradiance_w_m2` the in-band irradiance falling on it (Earth IR, and the Sun's
/// small share of the band). Kirchhoff's law for an opaque grey body gives reflectance `1 − ε`.
/// The Earth's in-band irradiance is its total IR irradiance times
/// `band_fraction(effective_temperature(olr), lo, hi)`.
pub fn grey_surface_radiance(
    emissivity: f64,
    blackbody_radiance: f64,
    in_band_irradiance_w_m2: f64,
) -> f64 {
    emissivity * blackbody_radiance
        + (1.0 - emissivity) * in_band_irradiance_w_m2 / std::f64::consts::PI
}

/// Why a [`BandTable`] could not be built.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PlanckError {
    #[error("band table: need 0 ≤ lo < hi (finite, metres), got [{lo_m}, {hi_m}]")]
    Band { lo_m: f64, hi_m: f64 },
    #[error("band table: need 0 < t_min < t_max (finite, K), got [{t_min_k}, {t_max_k}]")]
    Range { t_min_k: f64, t_max_k: f64 },
    #[error("band table: need at least 2 nodes, got {nodes}")]
    Nodes { nodes: usize },
    #[error(
        "band table: the band's radiance underflows f64 at {t_k} K (the band is too short for the table's coldest temperature)"
    )]
    Underflow { t_k: f64 },
}

/// Fast `T → L`, `L → T` and `dL/dT` for one band, by cubic Hermite interpolation of `ln L`
/// against `ln T` (exact derivatives at the nodes).
///
/// Accuracy (the default 1024 nodes over 3–600 K, the TIR band; measured at 7920 points between
/// the nodes in `tests/sensor.rs`): radiance 6.6e-10 relative, inverse (brightness
/// temperature) 2.0e-12 relative, derivative 1.5e-9 relative. Building it takes ≈ 0.7 ms. Outside `[t_min, t_max]` (or for radiances outside the
/// table's span) the methods fall back to the exact integral (slower, same answer).
#[derive(Clone, Debug)]
pub struct BandTable {
    lo_m: f64,
    hi_m: f64,
    ln_t0: f64,
    step: f64,
    /// ln L at the nodes.
    ln_l: Vec<f64>,
    /// d ln L / d ln T at the nodes.
    slope: Vec<f64>,
}

impl BandTable {
    /// Default span of [`BandTable::new`], K: from deep space to well above any surface of the
    /// target.
    pub const DEFAULT_RANGE_K: (f64, f64) = (3.0, 600.0);
    /// Default number of nodes of [`BandTable::new`].
    pub const DEFAULT_NODES: usize = 1024;

    /// A table over [`Self::DEFAULT_RANGE_K`] with [`Self::DEFAULT_NODES`] nodes.
    pub fn new(lo_m: f64, hi_m: f64) -> Result<Self, PlanckError> {
        let (a, b) = Self::DEFAULT_RANGE_K;
        Self::with_range(lo_m, hi_m, a, b, Self::DEFAULT_NODES)
    }

    /// A table over `[t_min_k, t_max_k]` with `nodes` nodes, uniform in `ln T`.
    pub fn with_range(
        lo_m: f64,
        hi_m: f64,
        t_min_k: f64,
        t_max_k: f64,
        nodes: usize,
    ) -> Result<Self, PlanckError> {
        if !(lo_m >= 0.0 && hi_m > lo_m && hi_m.is_finite()) {
            return Err(PlanckError::Band { lo_m, hi_m });
        }
        if !(t_min_k > 0.0 && t_max_k > t_min_k && t_max_k.is_finite()) {
            return Err(PlanckError::Range { t_min_k, t_max_k });
        }
        if nodes < 2 {
            return Err(PlanckError::Nodes { nodes });
        }
        let ln_t0 = t_min_k.ln();
        let step = (t_max_k.ln() - ln_t0) / (nodes - 1) as f64;
        let mut ln_l = Vec::with_capacity(nodes);
        let mut slope = Vec::with_capacity(nodes);
        for i in 0..nodes {
            let t = if i == nodes - 1 {
                t_max_k
            } else {
                (ln_t0 + step * i as f64).exp()
            };
            let b = band_radiance_and_derivative(t, lo_m, hi_m);
            if !(b.radiance_w_m2_sr > 0.0) {
                // The band is so far into the Wien tail at t_min that L underflows.
                return Err(PlanckError::Underflow { t_k: t });
            }
            ln_l.push(b.radiance_w_m2_sr.ln());
            slope.push(t * b.d_radiance_dt / b.radiance_w_m2_sr);
        }
        Ok(Self {
            lo_m,
            hi_m,
            ln_t0,
            step,
            ln_l,
            slope,
        })
    }

    /// The band, metres.
    pub fn band_m(&self) -> (f64, f64) {
        (self.lo_m, self.hi_m)
    }

    /// The table's span, K.
    pub fn range_k(&self) -> (f64, f64) {
        (
            self.ln_t0.exp(),
            (self.ln_t0 + self.step * (self.ln_l.len() - 1) as f64).exp(),
        )
    }

    /// Cell index and local coordinate `u ∈ [0, 1]` of `s = ln T`, or None outside the table.
    fn cell(&self, s: f64) -> Option<(usize, f64)> {
        let f = (s - self.ln_t0) / self.step;
        let last = self.ln_l.len() - 1;
        if !(f >= 0.0 && f <= last as f64) {
            return None;
        }
        let i = (f.floor() as usize).min(last - 1);
        Some((i, f - i as f64))
    }

    /// Hermite value and derivative (in `u`) of `ln L` in cell `i` at `u`.
    #[inline]
    fn hermite(&self, i: usize, u: f64) -> (f64, f64) {
        let (y0, y1) = (self.ln_l[i], self.ln_l[i + 1]);
        let (m0, m1) = (self.slope[i] * self.step, self.slope[i + 1] * self.step);
        let (u2, u3) = (u * u, u * u * u);
        let h00 = 2.0 * u3 - 3.0 * u2 + 1.0;
        let h10 = u3 - 2.0 * u2 + u;
        let h01 = -2.0 * u3 + 3.0 * u2;
        let h11 = u3 - u2;
        let value = h00 * y0 + h10 * m0 + h01 * y1 + h11 * m1;
        let d00 = 6.0 * u2 - 6.0 * u;
        let d10 = 3.0 * u2 - 4.0 * u + 1.0;
        let d01 = -d00;
        let d11 = 3.0 * u2 - 2.0 * u;
        let deriv = d00 * y0 + d10 * m0 + d01 * y1 + d11 * m1;
        (value, deriv)
    }

    /// Blackbody in-band radiance at `t_k`, W/(m²·sr) (0 for `t_k ≤ 0`).
    pub fn radiance(&self, t_k: f64) -> f64 {
        if !(t_k > 0.0) {
            return 0.0;
        }
        match self.cell(t_k.ln()) {
            Some((i, u)) => self.hermite(i, u).0.exp(),
            None => band_radiance(t_k, self.lo_m, self.hi_m),
        }
    }

    /// dL/dT at `t_k`, W/(m²·sr·K) (0 for `t_k ≤ 0`).
    pub fn d_radiance_dt(&self, t_k: f64) -> f64 {
        if !(t_k > 0.0) {
            return 0.0;
        }
        match self.cell(t_k.ln()) {
            Some((i, u)) => {
                let (y, dy_du) = self.hermite(i, u);
                // dL/dT = L · (d ln L/d ln T) / T, and d/d ln T = (1/step)·d/du.
                y.exp() * dy_du / (self.step * t_k)
            }
            None => band_radiance_and_derivative(t_k, self.lo_m, self.hi_m).d_radiance_dt,
        }
    }

    /// The blackbody temperature with in-band radiance `l_w_m2_sr`, K (the brightness
    /// temperature). 0 for `l ≤ 0`; NaN for NaN.
    pub fn temperature(&self, l_w_m2_sr: f64) -> f64 {
        if l_w_m2_sr.is_nan() {
            return f64::NAN;
        }
        if l_w_m2_sr <= 0.0 {
            return 0.0;
        }
        let y = l_w_m2_sr.ln();
        let last = self.ln_l.len() - 1;
        if !(y >= self.ln_l[0] && y <= self.ln_l[last]) {
            return self.exact_temperature(y);
        }
        // First node with ln L > y, so y lies in cell i = that − 1.
        let i = self.ln_l.partition_point(|&v| v <= y).clamp(1, last) - 1;
        let (y0, y1) = (self.ln_l[i], self.ln_l[i + 1]);
        // Newton on the cell's cubic from the chord's guess, kept inside [0, 1].
        let mut u = ((y - y0) / (y1 - y0)).clamp(0.0, 1.0);
        for _ in 0..8 {
            let (v, d) = self.hermite(i, u);
            if !(d > 0.0) {
                break;
            }
            let du = (v - y) / d;
            u = (u - du).clamp(0.0, 1.0);
            if du.abs() < 1e-15 {
                break;
            }
        }
        (self.ln_t0 + self.step * (i as f64 + u)).exp()
    }

    /// Brightness temperature from the exact integral, by bisection in `ln T` on
    /// [0.5 K, 1e6 K] (used outside the table's span).
    fn exact_temperature(&self, y: f64) -> f64 {
        let (mut a, mut b) = (0.5f64.ln(), 1e6f64.ln());
        for _ in 0..80 {
            let m = 0.5 * (a + b);
            let l = band_radiance(m.exp(), self.lo_m, self.hi_m);
            if l > 0.0 && l.ln() > y {
                b = m;
            } else {
                a = m;
            }
        }
        (0.5 * (a + b)).exp()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn gauss_legendre_is_exact_to_degree_19() {
        for degree in [0u32, 2, 4, 10, 18] {
            let mut sum = 0.0;
            for (&x, &w) in GL_NODES.iter().zip(&GL_WEIGHTS) {
                sum += 2.0 * w * x.powi(degree as i32);
            }
            let exact = 2.0 / (degree as f64 + 1.0);
            assert!(
                (sum - exact).abs() < 1e-15,
                "degree {degree}: {sum} vs {exact}"
            );
        }
    }

    #[test]
    fn stefan_boltzmann_constant_matches_its_definition() {
        let pi = std::f64::consts::PI;
        let s =
            2.0 * pi.powi(5) * K_BOLTZMANN.powi(4) / (15.0 * H_PLANCK.powi(3) * C_LIGHT.powi(2));
        assert!((s / SIGMA_SB - 1.0).abs() < 1e-15, "{s}");
    }
}
