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
//! * `exp`: vistir's own branch-free exp (below, ≤ 1 ulp in the tests), shared by all CPUs:
//!   a 16-entry `2^(j/16)` table and a degree-7 polynomial with explicit FMA (the baseline
//!   build uses the library's correctly rounded `fma`, so it gives the same bits, slowly). NumPy on an AVX-512 machine uses its own SIMD `exp`, which differs from glibc's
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
//! iteration instead of 8. A vector of edges whose `∇` are all +0 (flat sky) skips the exp: the
//! formula gives +0 there anyway. `∇/κ` is the exact quotient, computed without a division
//! (Markstein, see `flux_row`). A chunk of 128 pixels whose two input rows hold one value,
//! below a chunk that was such a chunk too, keeps its values without any arithmetic: every
//! term is +0 there. Where every lane of a vector has `(∇/κ)² ≤ 0.0216` (smooth areas), the
//! exp's range reduction is the identity and is skipped (`exp_neg_small`, same bits). Each
//! flux row runs as two loops over at most 128 edges (`∇` and `(∇/κ)²` into L1, then the
//! exp), which shortens the dependency chain the CPU must overlap. Rows are processed in
//! chunks of 128 edges so that a chunk's edge terms are summed while still in L1.
//!
//! The iterations run as a wavefront over rows (`diffuse_impl`): iteration `l` computes row
//! `t − l` as soon as iteration `l − 1` has row `t − l + 1`. Each iteration keeps a ring of
//! three rows and its own edge rows (about 80 KB per iteration at width 1024, so L2 holds all
//! 10). The image is read once as u8 and written once, and nothing of its size is allocated
//! besides the result. Only the schedule differs: every pixel gets the same operations in the
//! same order as with one full pass per iteration.
//!
//! Measured on the shared 2-core test machine (AVX-512, others building) with `cargo bench
//! --bench fusion`, medians, better of two runs: ADF 104 → 80 ms, the VIS diffusion
//! 30 → 22 ms, the TIR one 58 → 40 ms. Best of 15 in an interleaved A/B run: 85 → 74, 28 → 23
//! and 44 → 37.5 ms. The wavefront alone changed nothing measurable, because the kernel is
//! compute-bound, not memory-bound. The gains come from the two shortcuts above, flux buffers
//! left uninitialised (not zeroed), the covariance sums run side by side, and not building
//! the detail images. ADF is still about 2× from the 40 ms goal.
//!
//! The kernels are written once over a lane type (`Lanes`: one IEEE operation per lane, no
//! contraction) and compiled for AVX-512F+FMA, AVX2+FMA or the baseline, chosen at run time;
//! `every_simd_level_gives_the_same_bits` checks that all three give the same bits.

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
        let (i1, i2, a1, a2) = (tir.data(), vis.data(), a1.data(), a2.data());
        let d1 = |k: usize| f64::from(i1[k]) - a1[k];
        let d2 = |k: usize| f64::from(i2[k]) - a2[k];
        kl_weights(covariance(n, d1, d2), params.mode)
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

/// The sample covariance `[c₁₁, c₁₂, c₂₂]` of paired samples (mean-subtracted, `N − 1`; needs
/// `N ≥ 2`), sample `k` being `(d1(k), d2(k))`. Sums run in blocks so that rounding grows like
/// √blocks, not N.
fn covariance(len: usize, d1: impl Fn(usize) -> f64, d2: impl Fn(usize) -> f64) -> [f64; 3] {
    const BLOCK: usize = 1024;
    let n = len as f64;
    // Each of the sums adds the same terms in the same order as a pass of its own would
    // (`Iterator::sum`: from −0, block by block); they run side by side so that their
    // latency chains overlap.
    fn blocked<const M: usize>(n: usize, f: impl Fn(usize) -> [f64; M]) -> [f64; M] {
        let mut total = [-0.0; M];
        for s in (0..n).step_by(BLOCK) {
            let mut part = [-0.0; M];
            for k in s..(s + BLOCK).min(n) {
                let v = f(k);
                for j in 0..M {
                    part[j] += v[j];
                }
            }
            for j in 0..M {
                total[j] += part[j];
            }
        }
        total
    }
    let [s1, s2] = blocked(len, |k| [d1(k), d2(k)]);
    let (m1, m2) = (s1 / n, s2 / n);
    let [s11, s12, s22] = blocked(len, |k| {
        let (e1, e2) = (d1(k) - m1, d2(k) - m2);
        [e1 * e1, e1 * e2, e2 * e2]
    });
    [s11 / (n - 1.0), s12 / (n - 1.0), s22 / (n - 1.0)]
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
    anisodiff_at(src, iterations, delta_t, kappa, Level::detect())
}

fn anisodiff_at(
    src: &GrayU8,
    iterations: usize,
    delta_t: f64,
    kappa: f64,
    level: Level,
) -> Result<GrayF64, ImageError> {
    src.check_not_empty("anisodiff")?;
    if !(kappa > 0.0 && kappa.is_finite() && delta_t.is_finite()) {
        return Err(ImageError::Invalid {
            what: "anisodiff".into(),
            reason: format!(
                "kappa must be finite and > 0 and delta_t finite, got {kappa}, {delta_t}"
            ),
        });
    }
    let (w, h) = src.size();
    let mut out = GrayF64::new(w, h);
    if iterations == 0 {
        for y in 0..h {
            for (d, &s) in out.row_mut(y).iter_mut().zip(src.row(y)) {
                *d = f64::from(s);
            }
        }
        return Ok(out);
    }
    let k = FluxConsts::new(kappa);
    // Up to MAX_LEVELS iterations per pass over the image; the paper's 10 take one pass.
    let mut done = 0;
    while done < iterations {
        let levels = (iterations - done).min(MAX_LEVELS);
        diffuse(src, &mut out, done == 0, levels, delta_t, &k, level);
        done += levels;
    }
    Ok(out)
}

/// Iterations per wavefront pass of [`diffuse_impl`]. Its working set is about
/// `10·(w + 2)` doubles per iteration (80 KB per iteration at w = 1024), meant to stay in L2.
const MAX_LEVELS: usize = 16;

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
    /// Per chunk of [`diffuse_row`]: its `v`, `d`, `a` are all +0 (`prev_flat`: the row above).
    flat: Vec<bool>,
    prev_flat: Vec<bool>,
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
            flat: vec![false; pw.div_ceil(CHUNK - 1)],
            prev_flat: vec![false; pw.div_ceil(CHUNK - 1)],
        }
    }
}

/// Which instruction set runs the diffusion. All give the same bits (module doc).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Level {
    /// Scalar, `mul_add` through the library's correctly rounded `fma` where the CPU has none.
    Baseline,
    /// 4 lanes (AVX2 + FMA).
    Avx2,
    /// 8 lanes (AVX-512F).
    Avx512,
}

impl Level {
    fn detect() -> Self {
        #[cfg(target_arch = "x86_64")]
        {
            if std::arch::is_x86_feature_detected!("avx512f")
                && std::arch::is_x86_feature_detected!("fma")
            {
                return Level::Avx512;
            }
            if std::arch::is_x86_feature_detected!("avx2")
                && std::arch::is_x86_feature_detected!("fma")
            {
                return Level::Avx2;
            }
        }
        Level::Baseline
    }

    /// This level if the CPU supports it, else the best one below.
    #[cfg(test)]
    fn at_most(self) -> Self {
        let best = Self::detect();
        let rank = |l: Level| l as u8;
        if rank(self) <= rank(best) { self } else { best }
    }
}

/// The per-call constants of the flux kernel.
#[derive(Clone, Copy)]
struct FluxConsts {
    kappa: f64,
    /// `RN(1/κ)`, for the Markstein quotient.
    inv_kappa: f64,
    /// `κ` is in the range where the Markstein quotient equals `∇/κ` (see [`Lanes`] users).
    markstein: bool,
    /// `1/(dd²)` for the diagonal edges.
    diag: f64,
}

impl FluxConsts {
    fn new(kappa: f64) -> Self {
        Self {
            kappa,
            inv_kappa: 1.0 / kappa,
            markstein: (2f64.powi(-200)..=2f64.powi(200)).contains(&kappa),
            diag: diagonal_scale(),
        }
    }
}

/// Runs `levels` iterations of `anisodiff2D` at the given level (the CPU must support it): from
/// `src` into `out` if `from_src`, else from `out` into itself.
fn diffuse(
    src: &GrayU8,
    out: &mut GrayF64,
    from_src: bool,
    levels: usize,
    dt: f64,
    k: &FluxConsts,
    level: Level,
) {
    match level {
        #[cfg(target_arch = "x86_64")]
        // SAFETY: `Level::detect` (or `at_most`) found AVX-512F and FMA on this CPU.
        Level::Avx512 => unsafe { diffuse_avx512(src, out, from_src, levels, dt, k) },
        #[cfg(target_arch = "x86_64")]
        // SAFETY: `Level::detect` (or `at_most`) found AVX2 and FMA on this CPU.
        Level::Avx2 => unsafe { diffuse_avx2(src, out, from_src, levels, dt, k) },
        _ => diffuse_impl::<f64>(src, out, from_src, levels, dt, k),
    }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,fma")]
fn diffuse_avx512(
    src: &GrayU8,
    out: &mut GrayF64,
    from_src: bool,
    levels: usize,
    dt: f64,
    k: &FluxConsts,
) {
    diffuse_impl::<lanes::F64x8>(src, out, from_src, levels, dt, k)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
fn diffuse_avx2(
    src: &GrayU8,
    out: &mut GrayF64,
    from_src: bool,
    levels: usize,
    dt: f64,
    k: &FluxConsts,
) {
    diffuse_impl::<lanes::F64x4>(src, out, from_src, levels, dt, k)
}

/// `levels` explicit Perona–Malik steps as a wavefront over rows: at step `t` the input row `t`
/// enters, and iteration `l` computes its row `t − l`, whose three inputs (rows `t − l − 1 ..=
/// t − l + 1` of iteration `l − 1`) are then ready. Each iteration keeps its last three rows in
/// a ring and its own edge rows, so the working set stays in cache across iterations. Every
/// pixel gets the same operations in the same order as a full-image step, so the bits are
/// those of `levels` separate passes. Rows of `out` are read (when `!from_src`) before the
/// last iteration overwrites them, `levels` rows behind.
#[inline(always)]
fn diffuse_impl<V: Lanes>(
    src: &GrayU8,
    out: &mut GrayF64,
    from_src: bool,
    levels: usize,
    dt: f64,
    k: &FluxConsts,
) {
    let (w, h) = out.size();
    let pw = w + 2;
    let ring = 3 * pw;
    // Padded rows (zero columns 0 and w + 1) of iterations 0..levels, three each: padded row
    // r in slot r % 3. Padded rows 0 and h + 1 are the zero row.
    let zero = vec![0.0f64; pw];
    let mut rings = vec![0.0f64; levels * ring];
    let mut edges: Vec<EdgeRows> = (0..levels).map(|_| EdgeRows::new(pw)).collect();
    for t in 1..=h + levels {
        if t <= h {
            let dst = &mut rings[(t % 3) * pw + 1..][..w];
            if from_src {
                for (d, &s) in dst.iter_mut().zip(src.row(t - 1)) {
                    *d = f64::from(s);
                }
            } else {
                dst.copy_from_slice(out.row(t - 1));
            }
        }
        for l in 1..=levels.min(t - 1) {
            let r = t - l;
            if r > h {
                continue;
            }
            let (before, after) = rings.split_at_mut(l * ring);
            let input = &before[(l - 1) * ring..];
            let row = |i: usize| {
                if i == 0 || i == h + 1 {
                    &zero[..]
                } else {
                    &input[(i % 3) * pw..][..pw]
                }
            };
            let (up, down) = (row(r), row(r + 1));
            let e = &mut edges[l - 1];
            if r == 1 {
                // Edges between padded rows 0 and 1 (only their lower ends are pixels).
                edge_rows_below::<V>(&zero, up, 0, pw - 1, k, e);
            }
            let dst = if l == levels {
                out.row_mut(r - 1)
            } else {
                &mut after[(r % 3) * pw + 1..][..w]
            };
            diffuse_row::<V>(up, down, w, dt, k, e, dst);
        }
    }
}

/// The scale of the diagonal terms as the MATLAB writes it: `1/(dd^2)`, `dd = sqrt(2)`.
fn diagonal_scale() -> f64 {
    let dd = 2.0f64.sqrt();
    1.0 / (dd * dd)
}

/// One explicit Perona–Malik step of padded row `up` (with `down` below it; `e` holds the
/// edges to the row above) into `out` (the `w` pixels of that row).
#[inline(always)]
fn diffuse_row<V: Lanes>(
    up: &[f64],
    down: &[f64],
    w: usize,
    dt: f64,
    k: &FluxConsts,
    e: &mut EdgeRows,
    out: &mut [f64],
) {
    std::mem::swap(&mut e.prev_v, &mut e.v);
    std::mem::swap(&mut e.prev_d, &mut e.d);
    std::mem::swap(&mut e.prev_a, &mut e.a);
    std::mem::swap(&mut e.prev_flat, &mut e.flat);
    // Chunks of pixels x0..x1, small enough that their edges stay in L1 until summed.
    // They need the edges at padded indices x0..=x1; neighbouring chunks share one, which
    // both compute with the same bits.
    let mut x0 = 0;
    let mut chunk = 0;
    while x0 < w {
        let x1 = (x0 + CHUNK - 1).min(w);
        // The chunk's edges join padded columns x0..=x1 + 1 of `up` and `down`. If all of
        // those hold the same finite value, every edge's ∇ is +0 and so is its flux. If the
        // row above's edges were all +0 too, every term is +0 and each pixel keeps its value
        // (`old + dt·(±0) = old`, as no value is −0).
        let c = up[x0];
        let flat = c.is_finite()
            && all_bits(&up[x0..x1 + 2], c.to_bits())
            && all_bits(&down[x0..x1 + 2], c.to_bits());
        e.flat[chunk] = flat;
        if flat {
            e.v[x0..=x1].fill(0.0);
            e.d[x0..=x1].fill(0.0);
            e.a[x0..=x1].fill(0.0);
            e.hz[x0..=x1].fill(0.0);
            if e.prev_flat[chunk] && c.to_bits() != (-0.0f64).to_bits() {
                out[x0..x1].fill(c);
                x0 = x1;
                chunk += 1;
                continue;
            }
        } else {
            edge_rows_below::<V>(up, down, x0, x1 + 1, k, e);
            flux_row::<V, false>(&up[x0 + 1..], &up[x0..], k, &mut e.hz[x0..=x1]);
        }
        // Pixel x of the row (padded column x + 1). Terms in MATLAB's order N S W E NE SE
        // SW NW.
        let (t_n, t_s) = (&e.v[x0 + 1..=x1], &e.prev_v[x0 + 1..=x1]);
        let (t_w, t_e) = (&e.hz[x0 + 1..=x1], &e.hz[x0..x1]);
        let (t_ne, t_se) = (&e.a[x0..x1], &e.prev_d[x0..x1]);
        let (t_sw, t_nw) = (&e.prev_a[x0 + 1..=x1], &e.d[x0 + 1..=x1]);
        let old = &up[x0 + 1..=x1];
        let out = &mut out[x0..x1];
        for x in 0..x1 - x0 {
            let sum = t_n[x] - t_s[x] + t_w[x] - t_e[x] + t_ne[x] - t_se[x] - t_sw[x] + t_nw[x];
            out[x] = old[x] + dt * sum;
        }
        x0 = x1;
        chunk += 1;
    }
}

/// Every element of `s` has the bits `b`.
#[inline(always)]
fn all_bits(s: &[f64], b: u64) -> bool {
    let mut it = s.chunks_exact(8);
    for ch in &mut it {
        let mut ok = true;
        for v in ch {
            ok &= v.to_bits() == b;
        }
        if !ok {
            return false;
        }
    }
    it.remainder().iter().all(|v| v.to_bits() == b)
}
/// Edge indices per chunk of [`diffuse_once`] (a multiple of every lane count).
const CHUNK: usize = 128;

/// Fluxes of the edges from padded row `up` to `down`: vertical, diagonal (↘) and
/// anti-diagonal (↙), each as `h·c·∇` with `∇` = lower end − upper end.
#[inline(always)]
fn edge_rows_below<V: Lanes>(
    up: &[f64],
    down: &[f64],
    i0: usize,
    i1: usize,
    k: &FluxConsts,
    e: &mut EdgeRows,
) {
    flux_row::<V, false>(&down[i0..], &up[i0..], k, &mut e.v[i0..i1]);
    flux_row::<V, true>(&down[i0 + 1..], &up[i0..], k, &mut e.d[i0..i1]);
    flux_row::<V, true>(&down[i0..], &up[i0 + 1..], k, &mut e.a[i0..i1]);
}

/// `out[i] = (h·exp(−((to[i] − from[i])/κ)²))·(to[i] − from[i])`, as the MATLAB evaluates
/// `(1/(d^2))*c.*nabla` (`h` = 1, and its multiply skipped, unless `DIAG`).
///
/// Per vector: an all-zero `∇` gives +0 (what the formula gives) without the exp. The quotient
/// `∇/κ` is Markstein's `q₀ = ∇·RN(1/κ)`, `q = q₀ + (∇ − q₀κ)·RN(1/κ)` (FMA), which is the
/// correctly rounded quotient whenever nothing over- or underflows; with `2⁻²⁰⁰ ≤ κ ≤ 2²⁰⁰`
/// the only other cases are `|∇/κ| < 2⁻⁶⁰⁰`, where `q² = 0` either way, and `q² > 708` or NaN,
/// which the lane fallback recomputes with a true division and the library exp.
#[inline(always)]
fn flux_row<V: Lanes, const DIAG: bool>(to: &[f64], from: &[f64], k: &FluxConsts, out: &mut [f64]) {
    let n = out.len();
    let mut s = 0;
    while s < n {
        let e = (s + FLUX_BLOCK).min(n);
        flux_block::<V, DIAG>(&to[s..e], &from[s..e], k, &mut out[s..e]);
        s = e;
    }
}

/// Edges per [`flux_block`] (a multiple of every lane count).
const FLUX_BLOCK: usize = 128;

/// [`flux_row`] on at most [`FLUX_BLOCK`] edges, in two loops: `∇` and `(∇/κ)²` into L1
/// buffers, then the exp and the products. The per-lane operations are the same; splitting
/// the long dependency chain lets the CPU overlap more vectors.
#[inline(always)]
fn flux_block<V: Lanes, const DIAG: bool>(
    to: &[f64],
    from: &[f64],
    k: &FluxConsts,
    out: &mut [f64],
) {
    let n = out.len();
    debug_assert!(n <= FLUX_BLOCK);
    let (to, from) = (&to[..n], &from[..n]);
    let main = n - n % V::N;
    let (kv, iv, hv, lim) = (
        V::splat(k.kappa),
        V::splat(k.inv_kappa),
        V::splat(k.diag),
        V::splat(EXP_NEG_MAX),
    );
    let small = V::splat(EXP_NEG_SMALL);
    // Not initialised: the first loop writes every `gbuf[..main]`, and `ybuf` where `∇` is not
    // all +0, which is where the second loop reads it.
    let mut gbuf = std::mem::MaybeUninit::<[f64; FLUX_BLOCK]>::uninit();
    let mut ybuf = std::mem::MaybeUninit::<[f64; FLUX_BLOCK]>::uninit();
    let (gp, yp) = (
        gbuf.as_mut_ptr().cast::<f64>(),
        ybuf.as_mut_ptr().cast::<f64>(),
    );
    let mut i = 0;
    while i < main {
        // SAFETY: i + V::N ≤ n ≤ FLUX_BLOCK, and all slices and buffers have ≥ n elements.
        unsafe {
            let g = V::load(to.as_ptr().add(i)).sub(V::load(from.as_ptr().add(i)));
            g.store(gp.add(i));
            if !g.all_pos_zero() {
                let q = if k.markstein {
                    let q0 = g.mul(iv);
                    q0.fnma(kv, g).fma(iv, q0)
                } else {
                    g.div(kv)
                };
                q.mul(q).store(yp.add(i));
            }
        }
        i += V::N;
    }
    let mut i = 0;
    while i < main {
        // SAFETY: as above.
        let g = unsafe { V::load(gp.add(i)) };
        if g.all_pos_zero() {
            // SAFETY: as above.
            unsafe { V::splat(0.0).store(out.as_mut_ptr().add(i)) };
            i += V::N;
            continue;
        }
        // SAFETY: as above.
        let y = unsafe { V::load(yp.add(i)) };
        if y.not_le_mask(small) == 0 {
            let c = exp_neg_small(y);
            let f = if DIAG { hv.mul(c) } else { c };
            // SAFETY: as above.
            unsafe { f.mul(g).store(out.as_mut_ptr().add(i)) };
            i += V::N;
            continue;
        }
        let c = exp_neg(y.min(lim));
        let f = if DIAG { hv.mul(c) } else { c };
        // SAFETY: as above.
        unsafe { f.mul(g).store(out.as_mut_ptr().add(i)) };
        let mut bad = y.not_le_mask(lim);
        while bad != 0 {
            let l = bad.trailing_zeros() as usize;
            out[i + l] = flux_exact::<DIAG>(to[i + l] - from[i + l], k);
            bad &= bad - 1;
        }
        i += V::N;
    }
    for i in main..n {
        out[i] = flux_one::<DIAG>(to[i] - from[i], k);
    }
}

/// One flux with the same arithmetic as a lane of [`flux_row`].
#[inline(always)]
fn flux_one<const DIAG: bool>(g: f64, k: &FluxConsts) -> f64 {
    if g.to_bits() == 0 {
        return 0.0;
    }
    let q = if k.markstein {
        let q0 = g * k.inv_kappa;
        q0.fnma(k.kappa, g).fma(k.inv_kappa, q0)
    } else {
        g / k.kappa
    };
    let y = q * q;
    #[allow(clippy::neg_cmp_op_on_partial_ord)] // also true for NaN, on purpose
    if !(y <= EXP_NEG_MAX) {
        return flux_exact::<DIAG>(g, k);
    }
    let c = exp_neg(y);
    let f = if DIAG { k.diag * c } else { c };
    f * g
}

/// The rare lanes: `∇/κ` by division and the library's exp (which handles subnormal results).
#[cold]
fn flux_exact<const DIAG: bool>(g: f64, k: &FluxConsts) -> f64 {
    let q = g / k.kappa;
    let x = -(q * q);
    let c = if x < -EXP_NEG_MAX {
        x.exp()
    } else {
        exp_neg(-x)
    };
    let f = if DIAG { k.diag * c } else { c };
    f * g
}

/// Upper end of [`exp_neg`]'s domain (its result stays a normal number).
const EXP_NEG_MAX: f64 = 708.0;

/// `exp(−y)` for `0 ≤ y ≤ 708`, branch-free and lane-wise so that every [`Lanes`] width gives
/// the same bits; within 1 ulp of the library exp (tests). Reduction `−y = (16m + j)·ln2/16 + r`,
/// `|r| ≤ ln2/32` (FMA, two-part ln2/16), `exp(r) − 1` as a degree-7 Taylor polynomial
/// (truncation 1e-18), `2^(j/16)` from a two-part table, `2^m` added to the exponent bits.
#[inline(always)]
fn exp_neg<V: Lanes>(y: V) -> V {
    const SHIFT: f64 = 6_755_399_441_055_744.0; // 1.5·2^52: adding it rounds to an integer
    const INV_L: f64 = 23.083120654223414; // 16/ln2
    const L_HI: f64 = 0.04332169878499658; // ln2/16
    const L_LO: f64 = 1.4494042586539372e-18;
    // t = SHIFT + k with k = round(−y·16/ln2); its low mantissa bits are k in two's complement.
    let t = y.fnma(V::splat(INV_L), V::splat(SHIFT));
    let kf = t.sub(V::splat(SHIFT));
    // rn = −r = y + k·ln2/16.
    let rn = kf.fma(V::splat(L_LO), kf.fma(V::splat(L_HI), y));
    // exp(r) − 1 = r + r²·(1/2 + r/6 + …) with r = −rn.
    let mut p = rn.fma(V::splat(-1.0 / 5040.0), V::splat(1.0 / 720.0));
    p = rn.fma(p, V::splat(-1.0 / 120.0));
    p = rn.fma(p, V::splat(1.0 / 24.0));
    p = rn.fma(p, V::splat(-1.0 / 6.0));
    p = rn.fma(p, V::splat(0.5));
    let em1 = rn.mul(rn).fms(p, rn);
    let (hi, lo) = (t.lookup(&EXP2_HI), t.lookup(&EXP2_LO));
    hi.add(hi.fma(em1, lo)).add_exponent(t)
}

/// Up to here [`exp_neg`]'s `k` is 0 (`y·16/ln2 < ½`), see [`exp_neg_small`].
const EXP_NEG_SMALL: f64 = 0.0216;
const _: () = assert!(EXP_NEG_SMALL * 23.083120654223414 < 0.5); // 16/ln2, as in exp_neg

/// [`exp_neg`] for `0 ≤ y ≤` [`EXP_NEG_SMALL`], with the same bits: there `t` rounds to
/// `SHIFT`, so `k = 0`, `rn = y` exactly, the table gives `1 + 0` and the exponent is unchanged;
/// `1 + RN(1·em1 + 0)` is `1 + em1`.
#[inline(always)]
fn exp_neg_small<V: Lanes>(y: V) -> V {
    let rn = y;
    let mut p = rn.fma(V::splat(-1.0 / 5040.0), V::splat(1.0 / 720.0));
    p = rn.fma(p, V::splat(-1.0 / 120.0));
    p = rn.fma(p, V::splat(1.0 / 24.0));
    p = rn.fma(p, V::splat(-1.0 / 6.0));
    p = rn.fma(p, V::splat(0.5));
    let em1 = rn.mul(rn).fms(p, rn);
    V::splat(1.0).add(em1)
}

/// `RN(2^(j/16))` and `RN(2^(j/16) − RN(2^(j/16)))`, j = 0..16 (computed with 60 digits).
// 2^(j/16) to the nearest double (entry 8 is √2: data, not an approximation of a constant).
#[allow(clippy::approx_constant)]
const EXP2_HI: [f64; 16] = [
    1.0,
    1.0442737824274138,
    1.0905077326652577,
    1.1387886347566916,
    1.189207115002721,
    1.241857812073484,
    1.2968395546510096,
    1.3542555469368927,
    1.4142135623730951,
    1.4768261459394993,
    1.5422108254079407,
    1.6104903319492543,
    1.681792830507429,
    1.7562521603732995,
    1.8340080864093424,
    1.9152065613971474,
];
const EXP2_LO: [f64; 16] = [
    0.0,
    8.551889705537965e-17,
    -3.046782079812471e-17,
    8.912812676025408e-17,
    3.982015231465646e-17,
    4.658027591836937e-17,
    2.5382502794888315e-17,
    7.70094837980299e-17,
    -9.667293313452913e-17,
    -3.483994556892796e-17,
    7.949834809697621e-17,
    2.4707192569797888e-17,
    8.199010020581497e-17,
    2.960140695448873e-17,
    3.283107224245627e-17,
    -1.0619946056195963e-16,
];

/// `exp(x)` for `−708 ≤ x ≤ 0` with [`exp_neg`]'s arithmetic.
#[cfg(test)]
fn exp_fast(x: f64) -> f64 {
    exp_neg(-x)
}

/// The lane-wise operations of the diffusion kernels, each one IEEE operation per lane (no
/// contraction, explicit FMA), so every width computes the same bits.
trait Lanes: Copy {
    const N: usize;
    /// # Safety
    /// `p` must be valid for reading `N` values.
    unsafe fn load(p: *const f64) -> Self;
    /// # Safety
    /// `p` must be valid for writing `N` values.
    unsafe fn store(self, p: *mut f64);
    fn splat(x: f64) -> Self;
    fn add(self, b: Self) -> Self;
    fn sub(self, b: Self) -> Self;
    fn mul(self, b: Self) -> Self;
    fn div(self, b: Self) -> Self;
    /// `self·b + c`, one rounding.
    fn fma(self, b: Self, c: Self) -> Self;
    /// `c − self·b`, one rounding.
    fn fnma(self, b: Self, c: Self) -> Self;
    /// `self·b − c`, one rounding.
    fn fms(self, b: Self, c: Self) -> Self;
    /// `self < b ? self : b` (so `b` for a NaN `self`).
    fn min(self, b: Self) -> Self;
    /// `table[bits & 15]` per lane.
    fn lookup(self, table: &[f64; 16]) -> Self;
    /// Adds `⌊k/16⌋` to the exponent, `k` being the low mantissa bits of `t` (see [`exp_neg`]).
    fn add_exponent(self, t: Self) -> Self;
    /// Every lane is +0.
    fn all_pos_zero(self) -> bool;
    /// Bit `i` set where `!(selfᵢ ≤ limᵢ)`.
    fn not_le_mask(self, lim: Self) -> u32;
}

const EXPONENT_MASK: u64 = 0xFFF0_0000_0000_0000;

impl Lanes for f64 {
    const N: usize = 1;
    unsafe fn load(p: *const f64) -> Self {
        // SAFETY: the caller's contract.
        unsafe { *p }
    }
    unsafe fn store(self, p: *mut f64) {
        // SAFETY: the caller's contract.
        unsafe { *p = self }
    }
    #[inline(always)]
    fn splat(x: f64) -> Self {
        x
    }
    #[inline(always)]
    fn add(self, b: Self) -> Self {
        self + b
    }
    #[inline(always)]
    fn sub(self, b: Self) -> Self {
        self - b
    }
    #[inline(always)]
    fn mul(self, b: Self) -> Self {
        self * b
    }
    #[inline(always)]
    fn div(self, b: Self) -> Self {
        self / b
    }
    #[inline(always)]
    fn fma(self, b: Self, c: Self) -> Self {
        self.mul_add(b, c)
    }
    #[inline(always)]
    fn fnma(self, b: Self, c: Self) -> Self {
        (-self).mul_add(b, c)
    }
    #[inline(always)]
    fn fms(self, b: Self, c: Self) -> Self {
        self.mul_add(b, -c)
    }
    #[inline(always)]
    fn min(self, b: Self) -> Self {
        if self < b { self } else { b }
    }
    #[inline(always)]
    fn lookup(self, table: &[f64; 16]) -> Self {
        table[(self.to_bits() & 15) as usize]
    }
    #[inline(always)]
    fn add_exponent(self, t: Self) -> Self {
        f64::from_bits(
            self.to_bits()
                .wrapping_add((t.to_bits() << 48) & EXPONENT_MASK),
        )
    }
    #[inline(always)]
    fn all_pos_zero(self) -> bool {
        self.to_bits() == 0
    }
    #[inline(always)]
    #[allow(clippy::neg_cmp_op_on_partial_ord)] // true for NaN too, on purpose
    fn not_le_mask(self, lim: Self) -> u32 {
        u32::from(!(self <= lim))
    }
}

#[cfg(target_arch = "x86_64")]
mod lanes {
    //! The x86-64 vector widths. Only used inside functions compiled with the features they
    //! need (`avx512f,fma` and `avx2,fma`), into which everything here is inlined.
    #![allow(unsafe_op_in_unsafe_fn)]
    use super::{EXPONENT_MASK, Lanes};
    use std::arch::x86_64::*;

    #[derive(Clone, Copy)]
    pub(super) struct F64x8(__m512d);
    #[derive(Clone, Copy)]
    pub(super) struct F64x4(__m256d);

    /// The lane operations that are one intrinsic each (load, store, splat, the binary and the
    /// fused ones), written once for every `Lanes` impl.
    macro_rules! one_intrinsic_ops {
        (load $load:ident, store $store:ident, splat $splat:ident,
         binary { $($bin:ident => $bi:ident),* },
         fused { $($fu:ident => $fi:ident),* }) => {
            #[inline(always)]
            unsafe fn load(p: *const f64) -> Self {
                unsafe { Self($load(p)) }
            }
            #[inline(always)]
            unsafe fn store(self, p: *mut f64) {
                unsafe { $store(p, self.0) }
            }
            #[inline(always)]
            fn splat(x: f64) -> Self {
                unsafe { Self($splat(x)) }
            }
            $(
                #[inline(always)]
                fn $bin(self, b: Self) -> Self {
                    unsafe { Self($bi(self.0, b.0)) }
                }
            )*
            $(
                #[inline(always)]
                fn $fu(self, b: Self, c: Self) -> Self {
                    unsafe { Self($fi(self.0, b.0, c.0)) }
                }
            )*
        };
    }

    // SAFETY (all methods): only called from `#[target_feature(enable = "avx512f,fma")]`
    // functions, which the dispatcher enters only when the CPU has those features.
    impl Lanes for F64x8 {
        const N: usize = 8;
        one_intrinsic_ops! {
            load _mm512_loadu_pd, store _mm512_storeu_pd, splat _mm512_set1_pd,
            binary { add => _mm512_add_pd, sub => _mm512_sub_pd, mul => _mm512_mul_pd, div => _mm512_div_pd, min => _mm512_min_pd },
            fused { fma => _mm512_fmadd_pd, fnma => _mm512_fnmadd_pd, fms => _mm512_fmsub_pd }
        }
        #[inline(always)]
        fn lookup(self, table: &[f64; 16]) -> Self {
            unsafe {
                let lo = _mm512_loadu_pd(table.as_ptr());
                let hi = _mm512_loadu_pd(table.as_ptr().add(8));
                Self(_mm512_permutex2var_pd(lo, _mm512_castpd_si512(self.0), hi))
            }
        }
        #[inline(always)]
        fn add_exponent(self, t: Self) -> Self {
            unsafe {
                let e = _mm512_and_si512(
                    _mm512_slli_epi64::<48>(_mm512_castpd_si512(t.0)),
                    _mm512_set1_epi64(EXPONENT_MASK as i64),
                );
                Self(_mm512_castsi512_pd(_mm512_add_epi64(
                    _mm512_castpd_si512(self.0),
                    e,
                )))
            }
        }
        #[inline(always)]
        fn all_pos_zero(self) -> bool {
            unsafe {
                let b = _mm512_castpd_si512(self.0);
                _mm512_test_epi64_mask(b, b) == 0
            }
        }
        #[inline(always)]
        fn not_le_mask(self, lim: Self) -> u32 {
            unsafe { u32::from(_mm512_cmp_pd_mask::<_CMP_NLE_UQ>(self.0, lim.0)) }
        }
    }

    // SAFETY (all methods): only called from `#[target_feature(enable = "avx2,fma")]`
    // functions, which the dispatcher enters only when the CPU has those features.
    impl Lanes for F64x4 {
        const N: usize = 4;
        one_intrinsic_ops! {
            load _mm256_loadu_pd, store _mm256_storeu_pd, splat _mm256_set1_pd,
            binary { add => _mm256_add_pd, sub => _mm256_sub_pd, mul => _mm256_mul_pd, div => _mm256_div_pd, min => _mm256_min_pd },
            fused { fma => _mm256_fmadd_pd, fnma => _mm256_fnmadd_pd, fms => _mm256_fmsub_pd }
        }
        #[inline(always)]
        fn lookup(self, table: &[f64; 16]) -> Self {
            unsafe {
                let idx = _mm256_and_si256(_mm256_castpd_si256(self.0), _mm256_set1_epi64x(15));
                Self(_mm256_i64gather_pd::<8>(table.as_ptr(), idx))
            }
        }
        #[inline(always)]
        fn add_exponent(self, t: Self) -> Self {
            unsafe {
                let e = _mm256_and_si256(
                    _mm256_slli_epi64::<48>(_mm256_castpd_si256(t.0)),
                    _mm256_set1_epi64x(EXPONENT_MASK as i64),
                );
                Self(_mm256_castsi256_pd(_mm256_add_epi64(
                    _mm256_castpd_si256(self.0),
                    e,
                )))
            }
        }
        #[inline(always)]
        fn all_pos_zero(self) -> bool {
            unsafe {
                let b = _mm256_castpd_si256(self.0);
                _mm256_testz_si256(b, b) != 0
            }
        }
        #[inline(always)]
        fn not_le_mask(self, lim: Self) -> u32 {
            unsafe { _mm256_movemask_pd(_mm256_cmp_pd::<_CMP_NLE_UQ>(self.0, lim.0)) as u32 }
        }
    }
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
                rng.random_range(-EXP_NEG_MAX..0.0)
            };
            let (a, b) = (exp_fast(x), x.exp());
            worst = worst.max(a.to_bits().abs_diff(b.to_bits()));
        }
        assert!(worst <= 1, "worst {worst} ulp against the library exp");
        assert_eq!(exp_fast(0.0), 1.0);
    }

    #[test]
    fn exp_neg_small_is_exp_neg() {
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let mut ys: Vec<f64> = (0..200_000)
            .map(|_| rng.random::<f64>() * EXP_NEG_SMALL)
            .collect();
        ys.extend([0.0, 1e-300, 5e-324, 1e-17, EXP_NEG_SMALL]);
        ys.extend((1..2000).map(|i| EXP_NEG_SMALL * (1.0 - f64::EPSILON * i as f64)));
        for y in ys {
            assert_eq!(
                exp_neg_small(y).to_bits(),
                exp_neg(y).to_bits(),
                "y = {y:e}"
            );
        }
    }

    #[test]
    fn every_simd_level_gives_the_same_bits() {
        let mut rng = ChaCha8Rng::seed_from_u64(8);
        // Noise, flat regions (the all-zero-∇ shortcut) and odd widths (vector tails).
        let imgs = [
            GrayU8::from_fn(37, 23, |_, _| rng.random()),
            GrayU8::from_fn(64, 9, |x, y| if x < 20 { 0 } else { (x * 7 + y * 3) as u8 }),
            GrayU8::filled(5, 4, 90),
        ];
        let params = [
            (10, 0.15, 30.0),
            (3, 0.1, 10.0),
            (2, 0.15, 1e-3),
            (2, 0.15, 1e-70),
        ];
        for img in &imgs {
            for &(it, dt, kappa) in &params {
                let levels = [Level::Baseline, Level::Avx2, Level::Avx512];
                let outs: Vec<Vec<u64>> = levels
                    .iter()
                    .map(|&l| {
                        let a = anisodiff_at(img, it, dt, kappa, l.at_most()).unwrap();
                        a.data().iter().map(|v| v.to_bits()).collect()
                    })
                    .collect();
                assert_eq!(outs[0], outs[1], "κ {kappa}: baseline vs AVX2");
                assert_eq!(outs[0], outs[2], "κ {kappa}: baseline vs AVX-512");
            }
        }
    }

    #[test]
    fn markstein_quotient_is_the_division() {
        let mut rng = ChaCha8Rng::seed_from_u64(9);
        for kappa in [30.0, 10.0, 1.0 / 3.0, 7.123, 1e-3, 2e5] {
            let k = FluxConsts::new(kappa);
            assert!(k.markstein);
            for _ in 0..100_000 {
                let g: f64 = rng.random_range(-300.0..300.0);
                let q0 = g * k.inv_kappa;
                let q = q0.fnma(k.kappa, g).fma(k.inv_kappa, q0);
                assert_eq!(q.to_bits(), (g / kappa).to_bits(), "{g} / {kappa}");
            }
        }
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
