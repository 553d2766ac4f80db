//! ADF: fusion of infrared and visible images by anisotropic diffusion and the Karhunen–Loève
//! transform (D. P. Bavirisetti and R. Dhuli, *IEEE Sensors Journal* 16(1), 203–209, 2016).
//!
//! # What is computed
//!
//! This follows the authors' MATLAB as shipped in VIFB (github.com/xingchenzhang/VIFB at commit
//! `5d29ee72`: `methods/ADF/run_ADF.m`, function `ADF(I1, I2)` called as `ADF(IR, VI)`, and
//! `methods/ADF/anisodiff2D.m` with option 1). vistir's [`adf`] takes `(vis, tir)` like every
//! fusion here. Inside it keeps the authors' order, `I₁` = TIR and `I₂` = VIS.
//!
//! 1. Base `Aₙ = anisodiff2D(Iₙ, 10, 0.15, 30, 1)`. This is Perona–Malik diffusion over 8
//!    neighbours in double precision, with no rounding between iterations. Each neighbour
//!    difference `∇` comes from `imfilter(·, mask, 'conv')` with zero padding, so an edge pixel
//!    sees 0 outside. The conductance is `c = exp(−(∇/κ)²)`. The update is
//!    `I ← I + Δt·Σₖ hₖ·cₖ·∇ₖ`, with `hₖ = 1/dy² = 1/dx² = 1` for the four axis neighbours and
//!    `hₖ = 1/dd²` for the diagonals. As written, `dd = sqrt(2)` and `1/dd² = 0.49999999999999989`,
//!    not ½.
//! 2. Detail `Dₙ = Iₙ − Aₙ`.
//! 3. `C = cov([D₁(:) D₂(:)])` (2×2, mean-subtracted, `N − 1`), `[V, Λ] = eig(C)`. `v` is column
//!    1 of `V` if `Λ₁₁ ≥ Λ₂₂`, else column 2. Since `eig` sorts ascending, that is the
//!    eigenvector of the larger eigenvalue, and column 1 on a tie. The weights are
//!    `p = v / sum(v)`.
//! 4. `F = (p₁·D₁ + p₂·D₂) + (½·A₁ + ½·A₂)`, returned as `uint8(F)`.
//!
//! Two things in the MATLAB code are easy to misread. First, `'conv'` rotates each mask by 180°,
//! so the term named `N` uses the pixel *below* and `W` the pixel to the *right*. The set of
//! eight terms is the same, but the summation order (N, S, W, E, NE, SE, SW, NW as named) is
//! the one vistir keeps. Second, the sign of `v` cancels in `v / sum(v)`.
//!
//! # Degenerate cases and the two modes
//!
//! * `sum(v) ≈ 0`: the details are anti-correlated with about equal variance, so
//!   `v ≈ (1, −1)/√2`. A VIS/TIR pair with inverted contrast (a sunlit, cold panel) gets there.
//!   [`FusionMode::Paper`] divides anyway: the weights are huge, or ±∞ when the sum is exactly
//!   0, and every pixel with non-zero detail saturates to 0 or 255 by the sign of rounding noise.
//!   [`FusionMode::Vistir`] uses `p = |v| / (|v₁| + |v₂|)` when `|v₁ + v₂| ≤` [`KL_SUM_MIN`].
//!   Why this rule rather than a flat ½: it is continuous with the paper's weights wherever `v`
//!   has same-signed components (`|v|/Σ|v| = v/Σv` there). Its weights stay in [0, 1]. It still
//!   weighs each source by its loading on the principal axis. At the degenerate point itself it
//!   gives (½, ½) to within `KL_SUM_MIN`, so the threshold hardly matters. The price: for
//!   anti-correlated details any non-negative weights partly cancel them. That is a property of
//!   the weighted sum, not of the rule.
//! * A single pixel: MATLAB's `cov` of a 1×2 row returns a scalar and `D11(2,2)` fails. `Paper`
//!   returns [`ImageError::Invalid`], and `Vistir` uses `p = (½, ½)`.
//!
//! Anywhere else the modes run identical arithmetic.
//!
//! # Arithmetic, parity and speed
//!
//! The oracle is `reference/fusion_vifb.py`, which uses `np.exp`, `np.cov` and
//! `np.linalg.eigh`. vistir uses the same operations in the same order for every neighbour
//! difference, product and sum. It differs in three places, all at rounding level:
//!
//! * `exp`: vistir's own branch-free exp (below, ≤ 1 ulp in the tests), shared by all CPUs,
//!   with no FMA. NumPy on an AVX-512 machine uses its own SIMD `exp`, which differs from glibc's
//!   in about 23 % of these arguments (measured on the test machine). So the oracle's
//!   intermediate bits are not portable either.
//! * the covariance sums (row-wise partial sums here; pairwise mean and BLAS dot in NumPy);
//! * the 2×2 eigenvector (LAPACK's `dlaev2` formulas re-derived, with `dsteqr`'s deflation
//!   tests).
//!
//! The diffused images agree with the oracle to [`DIFFUSION_MAX_ABS_DIFF`] (measured 5.7e-14).
//! The uint8 outputs are identical in every non-degenerate case of `tests/fusion_reference.rs`.
//! A pixel whose exact `F` lies within ~1e-12 of a half-integer could round differently; none
//! did. Exact ties, as in flat regions (`D = 0`, `A` exact), are unaffected. In paper mode with
//! `|sum(v)| ≤ KL_SUM_MIN` no oracle can be matched. There `sum(v)` is rounding noise (one test
//! pair gives ±6.4e15 weights), so the test reports such cases and does not assert them.
//!
//! Each edge's conductance is computed once and shared by its two pixels. `(−∇/κ)² = (∇/κ)²`
//! exactly, so the other pixel's term is the exact negation. That leaves 4 exp per pixel and
//! iteration instead of 8. The loops run over rows of contiguous slices and are compiled for
//! AVX-512F, AVX2 or the baseline, chosen at run time. All three variants give the same bits.

pub use super::tsifsd::FusionMode;
use super::tsifsd::{check_pair, matlab_uint8};
use crate::imgproc::{GrayF64, GrayU8, ImageError};

/// Below this `|v₁ + v₂|` (for a unit eigenvector `v`), [`FusionMode::Vistir`] treats the KL
/// weights as degenerate. The paper's weights would then exceed 7·10⁵ in magnitude, and every
/// detail pixel would saturate.
pub const KL_SUM_MIN: f64 = 1e-6;

/// Largest difference between vistir's and the oracle's diffused images (0–255 scale) that the
/// differential test accepts. It covers the ulp-level differences of `exp`, amplified over 10
/// iterations. Measured: 5.7e-14 (tests/fusion_reference.rs, 5 images up to 80×60).
pub const DIFFUSION_MAX_ABS_DIFF: f64 = 1e-12;

/// ADF parameters (the paper's values in `Default`).
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AdfParams {
    /// Perona–Malik iterations. The paper uses 10.
    pub iterations: usize,
    /// Integration step; stable for `0 ≤ Δt ≤ 1/7`. The paper uses 0.15.
    pub delta_t: f64,
    /// Gradient threshold κ of `c = exp(−(∇/κ)²)`, in grey levels (> 0). The paper uses 30.
    pub kappa: f64,
    /// Paper-faithful or vistir's handling of the degenerate KL weights.
    pub mode: FusionMode,
}

impl Default for AdfParams {
    fn default() -> Self {
        Self {
            iterations: 10,
            delta_t: 0.15,
            kappa: 30.0,
            mode: FusionMode::Vistir,
        }
    }
}

/// Fuses VIS and TIR with ADF into a new image. See the module doc.
pub fn adf(vis: &GrayU8, tir: &GrayU8, params: &AdfParams) -> Result<GrayU8, ImageError> {
    let mut dst = GrayU8::new(vis.width(), vis.height());
    adf_into(vis, tir, params, &mut dst)?;
    Ok(dst)
}

/// [`adf`] into the caller's `dst` (resized if its size differs).
pub fn adf_into(
    vis: &GrayU8,
    tir: &GrayU8,
    params: &AdfParams,
    dst: &mut GrayU8,
) -> Result<(), ImageError> {
    check_pair(vis, tir, "adf")?;
    check_params(params)?;
    let (w, h) = vis.size();
    let n = w * h;
    if n == 1 && params.mode == FusionMode::Paper {
        return Err(ImageError::Invalid {
            what: "adf (paper mode)".into(),
            reason: "a single pixel has no 2×2 covariance; the authors' code fails there".into(),
        });
    }
    // The authors' order: I₁ = TIR, I₂ = VIS.
    let a1 = anisodiff(tir, params.iterations, params.delta_t, params.kappa)?;
    let a2 = anisodiff(vis, params.iterations, params.delta_t, params.kappa)?;
    let p = if n == 1 {
        [0.5, 0.5]
    } else {
        let (d1, d2) = (details(tir, &a1), details(vis, &a2));
        kl_weights(covariance(&d1, &d2), params.mode)
    };
    if dst.size() != (w, h) {
        *dst = GrayU8::new(w, h);
    }
    let (i1, i2, a1, a2) = (tir.data(), vis.data(), a1.data(), a2.data());
    for (k, o) in dst.data_mut().iter_mut().enumerate() {
        let (d1, d2) = (f64::from(i1[k]) - a1[k], f64::from(i2[k]) - a2[k]);
        *o = matlab_uint8((p[0] * d1 + p[1] * d2) + (0.5 * a1[k] + 0.5 * a2[k]));
    }
    Ok(())
}

fn check_params(params: &AdfParams) -> Result<(), ImageError> {
    if !(params.kappa > 0.0 && params.kappa.is_finite()) {
        return Err(ImageError::Invalid {
            what: "adf kappa".into(),
            reason: format!("must be finite and > 0, got {}", params.kappa),
        });
    }
    if !params.delta_t.is_finite() {
        return Err(ImageError::Invalid {
            what: "adf delta_t".into(),
            reason: format!("must be finite, got {}", params.delta_t),
        });
    }
    Ok(())
}

fn details(src: &GrayU8, base: &GrayF64) -> Vec<f64> {
    src.data()
        .iter()
        .zip(base.data())
        .map(|(&i, &a)| f64::from(i) - a)
        .collect()
}

/// The sample covariance `[c₁₁, c₁₂, c₂₂]` of paired samples (mean-subtracted, `N − 1`; needs
/// `N ≥ 2`). Sums run in blocks so that rounding grows like √blocks, not N.
fn covariance(d1: &[f64], d2: &[f64]) -> [f64; 3] {
    const BLOCK: usize = 1024;
    let n = d1.len() as f64;
    let blocked = |f: &dyn Fn(usize) -> f64| -> f64 {
        (0..d1.len())
            .step_by(BLOCK)
            .map(|s| (s..(s + BLOCK).min(d1.len())).map(f).sum::<f64>())
            .sum()
    };
    let m1 = blocked(&|k| d1[k]) / n;
    let m2 = blocked(&|k| d2[k]) / n;
    let c11 = blocked(&|k| (d1[k] - m1) * (d1[k] - m1)) / (n - 1.0);
    let c12 = blocked(&|k| (d1[k] - m1) * (d2[k] - m2)) / (n - 1.0);
    let c22 = blocked(&|k| (d2[k] - m2) * (d2[k] - m2)) / (n - 1.0);
    [c11, c12, c22]
}

/// The KL weights `p` from the covariance `[c₁₁, c₁₂, c₂₂]`, as the authors pick them (module
/// doc), with vistir's rule for `sum(v) ≈ 0` in [`FusionMode::Vistir`].
pub(crate) fn kl_weights(cov: [f64; 3], mode: FusionMode) -> [f64; 2] {
    let (values, vectors) = sym2_eig(cov[0], cov[1], cov[2]);
    let v = if values[0] >= values[1] {
        vectors[0]
    } else {
        vectors[1]
    };
    let sum = v[0] + v[1];
    if mode == FusionMode::Vistir && sum.abs() <= KL_SUM_MIN {
        let l1 = v[0].abs() + v[1].abs();
        return [v[0].abs() / l1, v[1].abs() / l1];
    }
    [v[0] / sum, v[1] / sum]
}

/// Eigen-decomposition of the symmetric `[[a, b], [b, c]]` the way LAPACK's `dsyevd` does it
/// for n = 2. The matrix is already tridiagonal. `dsteqr` deflates a negligible `b` and
/// otherwise solves the block with `dlaev2`. Returns the eigenvalues ascending and the matching
/// unit eigenvectors (as columns: `vectors[j]` belongs to `values[j]`).
fn sym2_eig(a: f64, b: f64, c: f64) -> ([f64; 2], [[f64; 2]; 2]) {
    let eps = f64::EPSILON / 2.0; // dlamch('E')
    let eps2 = eps * eps;
    let safmin = f64::MIN_POSITIVE;
    let negligible = b == 0.0
        || b.abs() <= (a.abs().sqrt() * c.abs().sqrt()) * eps
        || if c.abs() < a.abs() {
            b.abs() * b.abs() <= (eps2 * c.abs()) * a.abs() + safmin // QR branch
        } else {
            b.abs() * b.abs() <= (eps2 * a.abs()) * c.abs() + safmin // QL branch
        };
    let (mut values, mut vectors) = if negligible {
        ([a, c], [[1.0, 0.0], [0.0, 1.0]])
    } else {
        let (rt1, rt2, cs, sn) = dlaev2(a, b, c);
        ([rt1, rt2], [[cs, sn], [-sn, cs]])
    };
    if values[1] < values[0] {
        values.swap(0, 1);
        vectors.swap(0, 1);
    }
    (values, vectors)
}

/// LAPACK `dlaev2`: eigenvalues of `[[a, b], [b, c]]`, `rt1` of larger magnitude, and the unit
/// eigenvector `(cs, sn)` of `rt1`, computed without overflow or cancellation.
fn dlaev2(a: f64, b: f64, c: f64) -> (f64, f64, f64, f64) {
    let sm = a + c;
    let df = a - c;
    let adf = df.abs();
    let tb = b + b;
    let ab = tb.abs();
    let (acmx, acmn) = if a.abs() > c.abs() { (a, c) } else { (c, a) };
    let rt = if adf > ab {
        adf * (1.0 + (ab / adf) * (ab / adf)).sqrt()
    } else if adf < ab {
        ab * (1.0 + (adf / ab) * (adf / ab)).sqrt()
    } else {
        ab * std::f64::consts::SQRT_2
    };
    let (rt1, rt2, sgn1) = if sm < 0.0 {
        let rt1 = 0.5 * (sm - rt);
        (rt1, (acmx / rt1) * acmn - (b / rt1) * b, -1.0)
    } else if sm > 0.0 {
        let rt1 = 0.5 * (sm + rt);
        (rt1, (acmx / rt1) * acmn - (b / rt1) * b, 1.0)
    } else {
        (0.5 * rt, -0.5 * rt, 1.0)
    };
    let (cs, sgn2) = if df >= 0.0 {
        (df + rt, 1.0)
    } else {
        (df - rt, -1.0)
    };
    let (mut cs1, mut sn1);
    if cs.abs() > ab {
        let ct = -tb / cs;
        sn1 = 1.0 / (1.0 + ct * ct).sqrt();
        cs1 = ct * sn1;
    } else if ab == 0.0 {
        cs1 = 1.0;
        sn1 = 0.0;
    } else {
        let tn = -cs / tb;
        cs1 = 1.0 / (1.0 + tn * tn).sqrt();
        sn1 = tn * cs1;
    }
    if sgn1 == sgn2 {
        let tn = cs1;
        cs1 = -sn1;
        sn1 = tn;
    }
    (rt1, rt2, cs1, sn1)
}

/// `anisodiff2D(src, iterations, delta_t, kappa, 1)`: Perona–Malik diffusion with 8
/// neighbours and zero padding, in f64 on the 0–255 scale. See the module doc.
pub fn anisodiff(
    src: &GrayU8,
    iterations: usize,
    delta_t: f64,
    kappa: f64,
) -> Result<GrayF64, ImageError> {
    src.check_not_empty("anisodiff")?;
    if !(kappa > 0.0 && kappa.is_finite()) || !delta_t.is_finite() {
        return Err(ImageError::Invalid {
            what: "anisodiff".into(),
            reason: format!(
                "kappa must be finite and > 0 and delta_t finite, got {kappa}, {delta_t}"
            ),
        });
    }
    let (w, h) = src.size();
    let pw = w + 2;
    // Zero-padded images; the ring stays 0, as imfilter pads every iteration afresh.
    let mut cur = vec![0.0f64; pw * (h + 2)];
    for y in 0..h {
        for (d, &s) in cur[(y + 1) * pw + 1..][..w].iter_mut().zip(src.row(y)) {
            *d = f64::from(s);
        }
    }
    let mut next = cur.clone();
    let mut edges = EdgeRows::new(pw);
    for _ in 0..iterations {
        diffuse_once(&cur, &mut next, w, h, delta_t, kappa, &mut edges);
        std::mem::swap(&mut cur, &mut next);
    }
    let mut out = GrayF64::new(w, h);
    for y in 0..h {
        out.row_mut(y)
            .copy_from_slice(&cur[(y + 1) * pw + 1..][..w]);
    }
    Ok(out)
}

/// Edge fluxes `h·c(∇)·∇` for the edges between padded rows `r` and `r + 1` (`v`, `d`, `a`)
/// and within row `r` (`hz`); `prev_*` hold the same for rows `r − 1` and `r`.
struct EdgeRows {
    hz: Vec<f64>,
    v: Vec<f64>,
    d: Vec<f64>,
    a: Vec<f64>,
    prev_v: Vec<f64>,
    prev_d: Vec<f64>,
    prev_a: Vec<f64>,
}

impl EdgeRows {
    fn new(pw: usize) -> Self {
        let z = || vec![0.0; pw];
        Self {
            hz: z(),
            v: z(),
            d: z(),
            a: z(),
            prev_v: z(),
            prev_d: z(),
            prev_a: z(),
        }
    }
}

/// One explicit Perona–Malik step from `cur` into `next` (both padded, `(w+2)×(h+2)`).
fn diffuse_once(
    cur: &[f64],
    next: &mut [f64],
    w: usize,
    h: usize,
    dt: f64,
    kappa: f64,
    e: &mut EdgeRows,
) {
    #[cfg(target_arch = "x86_64")]
    {
        if std::arch::is_x86_feature_detected!("avx512f") {
            // SAFETY: the CPU supports AVX-512F (checked just above).
            return unsafe { diffuse_once_avx512(cur, next, w, h, dt, kappa, e) };
        }
        if std::arch::is_x86_feature_detected!("avx2") {
            // SAFETY: the CPU supports AVX2 (checked just above).
            return unsafe { diffuse_once_avx2(cur, next, w, h, dt, kappa, e) };
        }
    }
    diffuse_once_impl(cur, next, w, h, dt, kappa, e)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
fn diffuse_once_avx512(
    cur: &[f64],
    next: &mut [f64],
    w: usize,
    h: usize,
    dt: f64,
    kappa: f64,
    e: &mut EdgeRows,
) {
    diffuse_once_impl(cur, next, w, h, dt, kappa, e)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
fn diffuse_once_avx2(
    cur: &[f64],
    next: &mut [f64],
    w: usize,
    h: usize,
    dt: f64,
    kappa: f64,
    e: &mut EdgeRows,
) {
    diffuse_once_impl(cur, next, w, h, dt, kappa, e)
}

/// The scale of the diagonal terms as the MATLAB writes it: `1/(dd^2)`, `dd = sqrt(2)`.
fn diagonal_scale() -> f64 {
    let dd = 2.0f64.sqrt();
    1.0 / (dd * dd)
}

#[inline(always)]
fn diffuse_once_impl(
    cur: &[f64],
    next: &mut [f64],
    w: usize,
    h: usize,
    dt: f64,
    kappa: f64,
    e: &mut EdgeRows,
) {
    let pw = w + 2;
    let hd = diagonal_scale();
    let row = |r: usize| &cur[r * pw..(r + 1) * pw];
    // Edges between padded rows 0 and 1 (only their lower ends are pixels).
    edge_rows_below(row(0), row(1), kappa, hd, e);
    for r in 1..=h {
        std::mem::swap(&mut e.prev_v, &mut e.v);
        std::mem::swap(&mut e.prev_d, &mut e.d);
        std::mem::swap(&mut e.prev_a, &mut e.a);
        edge_rows_below(row(r), row(r + 1), kappa, hd, e);
        flux_row(
            &row(r)[1..],
            &row(r)[..pw - 1],
            kappa,
            1.0,
            &mut e.hz[..pw - 1],
        );
        // Pixel x of row r (padded column x + 1). Terms in MATLAB's order N S W E NE SE SW NW.
        let (t_n, t_s) = (&e.v[1..=w], &e.prev_v[1..=w]);
        let (t_w, t_e) = (&e.hz[1..=w], &e.hz[..w]);
        let (t_ne, t_se) = (&e.a[..w], &e.prev_d[..w]);
        let (t_sw, t_nw) = (&e.prev_a[1..=w], &e.d[1..=w]);
        let old = &row(r)[1..=w];
        let out = &mut next[r * pw + 1..][..w];
        for x in 0..w {
            let sum = t_n[x] - t_s[x] + t_w[x] - t_e[x] + t_ne[x] - t_se[x] - t_sw[x] + t_nw[x];
            out[x] = old[x] + dt * sum;
        }
    }
}

/// Fluxes of the edges from padded row `up` to `down`: vertical, diagonal (↘) and
/// anti-diagonal (↙), each as `h·c·∇` with `∇` = lower end − upper end.
#[inline(always)]
fn edge_rows_below(up: &[f64], down: &[f64], kappa: f64, hd: f64, e: &mut EdgeRows) {
    let pw = up.len();
    flux_row(down, up, kappa, 1.0, &mut e.v);
    flux_row(&down[1..], &up[..pw - 1], kappa, hd, &mut e.d[..pw - 1]);
    flux_row(&down[..pw - 1], &up[1..], kappa, hd, &mut e.a[..pw - 1]);
}

/// `out[i] = (scale·exp(−((to[i] − from[i])/κ)²))·(to[i] − from[i])`, as the MATLAB evaluates
/// `(1/(d^2))*c.*nabla`.
#[inline(always)]
fn flux_row(to: &[f64], from: &[f64], kappa: f64, scale: f64, out: &mut [f64]) {
    let n = out.len();
    let (to, from) = (&to[..n], &from[..n]);
    let mut underflow = false;
    for i in 0..n {
        let g = to[i] - from[i];
        let q = g / kappa;
        let x = -(q * q);
        underflow |= x < EXP_FAST_MIN;
        out[i] = (scale * exp_fast(x)) * g;
    }
    if underflow {
        // Rare (tiny κ): results below 2^-1022 need the library's subnormal handling.
        for i in 0..n {
            let g = to[i] - from[i];
            let q = g / kappa;
            let x = -(q * q);
            if x < EXP_FAST_MIN {
                out[i] = (scale * x.exp()) * g;
            }
        }
    }
}

/// Lower end of [`exp_fast`]'s domain (its result stays a normal number).
const EXP_FAST_MIN: f64 = -708.0;

/// `exp(x)` for `EXP_FAST_MIN ≤ x ≤ 709`, branch-free so that loops over it vectorise; within
/// about 1 ulp of the correctly rounded value. Cody–Waite reduction `x = k·ln2 + r`,
/// `|r| ≤ ln2/2`; a degree-13 Taylor polynomial (truncation < 5e-18); `2^k` built in the
/// exponent bits. Plain multiplies and adds only, so every CPU gives the same bits.
#[inline(always)]
fn exp_fast(x: f64) -> f64 {
    const INV_LN2: f64 = std::f64::consts::LOG2_E;
    const SHIFT: f64 = 6_755_399_441_055_744.0; // 1.5·2^52: adding it rounds to an integer
    const LN2_HI: f64 = 6.931_471_803_691_238_2e-1; // 32 significant bits: k·LN2_HI is exact
    const LN2_LO: f64 = 1.908_214_929_270_587_7e-10;
    const C: [f64; 12] = [
        1.0 / 2.0,
        1.0 / 6.0,
        1.0 / 24.0,
        1.0 / 120.0,
        1.0 / 720.0,
        1.0 / 5040.0,
        1.0 / 40320.0,
        1.0 / 362_880.0,
        1.0 / 3_628_800.0,
        1.0 / 39_916_800.0,
        1.0 / 479_001_600.0,
        1.0 / 6_227_020_800.0,
    ];
    let x = x.max(EXP_FAST_MIN);
    let shifted = x * INV_LN2 + SHIFT;
    let k_bits = shifted.to_bits(); // low bits: k in two's complement
    let k = shifted - SHIFT;
    let r = (x - k * LN2_HI) - k * LN2_LO;
    let mut p = C[11];
    for &c in C[..11].iter().rev() {
        p = p * r + c;
    }
    let p = 1.0 + r * (1.0 + r * p);
    let scale = f64::from_bits((k_bits << 52).wrapping_add(1023u64 << 52));
    p * scale
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    #[test]
    fn exp_fast_is_within_one_ulp() {
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let mut worst = 0u64;
        for i in 0..200_000 {
            let x = if i < 1000 {
                -(i as f64) * 0.7
            } else {
                rng.random_range(EXP_FAST_MIN..0.0)
            };
            let (a, b) = (exp_fast(x), x.exp());
            worst = worst.max(a.to_bits().abs_diff(b.to_bits()));
        }
        assert!(worst <= 1, "worst {worst} ulp against the library exp");
        assert_eq!(exp_fast(0.0), 1.0);
    }

    #[test]
    fn dlaev2_gives_unit_eigenvectors() {
        let mut rng = ChaCha8Rng::seed_from_u64(6);
        for _ in 0..1000 {
            let (a, b, c): (f64, f64, f64) = (
                rng.random_range(-50.0..50.0),
                rng.random_range(-50.0..50.0),
                rng.random_range(-50.0..50.0),
            );
            let (values, vectors) = sym2_eig(a, b, c);
            assert!(values[0] <= values[1]);
            for (l, v) in values.iter().zip(vectors) {
                let r0 = a * v[0] + b * v[1] - l * v[0];
                let r1 = b * v[0] + c * v[1] - l * v[1];
                assert!(r0.abs() < 1e-12 && r1.abs() < 1e-12, "residual {r0} {r1}");
                assert!((v[0].hypot(v[1]) - 1.0).abs() < 1e-15);
            }
        }
    }

    #[test]
    fn kl_weights_follow_the_authors_choice() {
        // Diagonal: the axis of the larger variance; a tie takes eig's first column (e₁).
        assert_eq!(kl_weights([4.0, 0.0, 1.0], FusionMode::Paper), [1.0, 0.0]);
        assert_eq!(kl_weights([1.0, 0.0, 4.0], FusionMode::Paper), [0.0, 1.0]);
        assert_eq!(kl_weights([2.0, 0.0, 2.0], FusionMode::Paper), [1.0, 0.0]);
        assert_eq!(kl_weights([0.0, 0.0, 0.0], FusionMode::Paper), [1.0, 0.0]);
        // Perfectly correlated, equal variance: (½, ½).
        let p = kl_weights([3.0, 3.0, 3.0], FusionMode::Paper);
        assert!((p[0] - 0.5).abs() < 1e-15 && (p[1] - 0.5).abs() < 1e-15);
    }

    #[test]
    fn anti_correlated_details_blow_up_in_paper_mode_and_not_in_vistir_mode() {
        // v = (1, −1)/√2 exactly: sum(v) = 0.
        let p = kl_weights([5.0, -5.0, 5.0], FusionMode::Paper);
        assert!(p.iter().all(|q| !q.is_finite()), "{p:?}");
        assert_eq!(kl_weights([5.0, -5.0, 5.0], FusionMode::Vistir), [0.5, 0.5]);
        // Nearly: huge in paper mode, |v|/Σ|v| in vistir mode.
        let cov = [5.0, -5.0 + 1e-9, 5.0 + 1e-8];
        let paper = kl_weights(cov, FusionMode::Paper);
        assert!(paper[0].abs() > 1e6, "{paper:?}");
        let ours = kl_weights(cov, FusionMode::Vistir);
        assert!(
            (ours[0] + ours[1] - 1.0).abs() < 1e-15 && ours.iter().all(|&q| (q - 0.5).abs() < 1e-6)
        );
        // Elsewhere the modes agree bit for bit, negative correlation included.
        for cov in [[5.0, -2.0, 3.0], [5.0, 2.0, 3.0], [1.0, 0.5, 9.0]] {
            assert_eq!(
                kl_weights(cov, FusionMode::Paper),
                kl_weights(cov, FusionMode::Vistir)
            );
        }
    }

    #[test]
    fn anisodiff_keeps_flat_interiors_and_darkens_edges() {
        let img = GrayU8::filled(30, 30, 100);
        let a = anisodiff(&img, 10, 0.15, 30.0).unwrap();
        assert_eq!(a.get(15, 15), 100.0, "10 iterations reach 10 pixels in");
        assert!(a.get(0, 0) < 100.0, "zero padding pulls the border down");
    }

    #[test]
    fn single_pixel_is_an_error_in_paper_mode_and_the_average_in_vistir_mode() {
        let (vis, tir) = (GrayU8::filled(1, 1, 100), GrayU8::filled(1, 1, 201));
        let paper = AdfParams {
            mode: FusionMode::Paper,
            ..Default::default()
        };
        assert!(matches!(
            adf(&vis, &tir, &paper),
            Err(ImageError::Invalid { .. })
        ));
        let a = |v: u8| {
            anisodiff(&GrayU8::filled(1, 1, v), 10, 0.15, 30.0)
                .unwrap()
                .get(0, 0)
        };
        let (d1, d2) = (201.0 - a(201), 100.0 - a(100));
        let want = matlab_uint8((0.5 * d1 + 0.5 * d2) + (0.5 * a(201) + 0.5 * a(100)));
        assert_eq!(
            adf(&vis, &tir, &AdfParams::default()).unwrap().get(0, 0),
            want
        );
    }

    #[test]
    fn bad_inputs_are_errors() {
        let a = GrayU8::new(4, 4);
        let p = AdfParams::default();
        assert!(matches!(
            adf(&a, &GrayU8::new(5, 4), &p),
            Err(ImageError::SizeMismatch { .. })
        ));
        assert!(matches!(
            adf(&GrayU8::new(3, 0), &GrayU8::new(3, 0), &p),
            Err(ImageError::Empty { .. })
        ));
        for kappa in [0.0, -1.0, f64::NAN, f64::INFINITY] {
            let bad = AdfParams {
                kappa,
                ..Default::default()
            };
            assert!(
                matches!(adf(&a, &a, &bad), Err(ImageError::Invalid { .. })),
                "kappa {kappa}"
            );
        }
        let bad = AdfParams {
            delta_t: f64::NAN,
            ..Default::default()
        };
        assert!(matches!(adf(&a, &a, &bad), Err(ImageError::Invalid { .. })));
    }
}
