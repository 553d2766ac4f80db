//! The VIFB benchmark's thirteen fusion-quality metrics, with VIFB's own definitions.
//!
//! VIFB (Zhang et al., *VIFB: A Visible and Infrared Image Fusion Benchmark*, 2020) scores a
//! fused image `F` against its visible (`VI`) and infrared (`IR`) sources with thirteen metrics.
//! The numbers in its tables come from its MATLAB, not from the papers the metrics are named
//! after, so this module follows that MATLAB (github.com/xingchenzhang/VIFB, `metrics/`, commit
//! 5d29ee72), read line by line: `metricsEntropy.m`, `metricsCross_entropy.m`,
//! `metricsMutinf.m`, `metricsPsnr.m`, `metricsRmse.m`, `metricsSsim.m`, `metricsVariance.m`,
//! `metricsAvg_gradient.m`, `metricsEdge_intensity.m`, `metricsSpatial_frequency.m`,
//! `metricsQabf.m`, `metricsQcb.m` and `metricsQcv.m` (the last two are Z. Liu's
//! `metricChenBlum.m` and `metricChen.m`). `shared/SPECS.md` §3 summarises them.
//!
//! | metric | VIFB's definition (and where it departs from the published metric) |
//! |---|---|
//! | [`entropy`] EN | `−Σ p log₂ p` over the 256-bin histogram of `F`, in bits |
//! | [`cross_entropy`] CE | `½ Σ_src Σ_k p_src log₂(p_src / p_F)` over bins where both are non-zero: a KL divergence, not a cross entropy, and it skips the bins where only one image has samples |
//! | [`mutual_information`] MI | `MI(VI,F) + MI(IR,F)` in nats; each image is min-max normalised and rounded to 256 levels first (so it is not the MI of the raw grey levels) |
//! | [`rmse`] RMSE | `½ (m(VI,F) + m(IR,F))` with `m(a,b) = √Σ(a−b)² / (M N)` — the root is taken *before* dividing by the pixel count, so this is `RMSE/√(MN)` |
//! | [`psnr`] PSNR | `20 log₁₀(255 / √RMSE)` with VIFB's RMSE above (hence values near 58 dB) |
//! | [`ssim`] SSIM | `SSIM(VI,F) + SSIM(IR,F)` (a sum, range up to 2); 11×11 Gaussian σ = 1.5, K = 0.01/0.03, L = 255, `'valid'` windows only |
//! | [`std_dev`] SD | population standard deviation of `F` (VIFB's `metricsVariance.m` returns the root) |
//! | [`avg_gradient`] AG | `Σ √((∂x² + ∂y²)/2) / ((M−1)(N−1))` with MATLAB's `gradient` (central differences inside, one-sided at the border) summed over all `M N` pixels |
//! | [`edge_intensity`] EI | mean Sobel magnitude, `imfilter` with replicated borders |
//! | [`spatial_frequency`] SF | `√(RF + CF)`, RF and CF the sums of squared row/column differences each divided by `M N` (no root on RF and CF separately) |
//! | [`qabf`] Qabf | Xydeas–Petrović with L = 1, Tg = 0.9994, kg = −15, Dg = 0.5, Ta = 0.9879, ka = −22, Da = 0.8; quirks below |
//! | [`qcb`] Qcb | Chen–Blum; quirks below |
//! | [`qcv`] Qcv | Chen–Varshney, lower is better; quirks below |
//!
//! VIFB quirks kept on purpose (they change the numbers):
//!
//! * **Qabf**: the Sobel responses come from `conv2(…, 'same')` (convolution, zero padding), so
//!   the x response has the opposite sign of a correlation; the orientation is
//!   `atan(Sy/Sx)` in (−π/2, π/2) (π/2 where `Sx = 0`), so edges at +89° and −89° count as
//!   178° apart; the strength ratio is `gF/gA` or `gA/gF`, but where `gA == gF` VIFB stores
//!   `gF` itself (not 1), on images scaled by 255 (`255·im2double` of an already-double image).
//! * **Qcb**: each image is min-max normalised and rounded to 0..255; the contrast sensitivity
//!   filter `exp(−(r/15.387)²) − 0.7622 exp(−(r/1.3456)²)` is applied in the frequency domain on
//!   MATLAB's `freqspace` grid scaled by `size/30` (circular, through the DFT); local contrast is
//!   `G₂ * I / G₄ * I − 1` with *unnormalised* 31×31 Gaussians (σ = 2, 4) and zero padding;
//!   `C' = |C|³ / (|C|² + 10⁻⁴)`; `Q = mean(λ₁ Q₁F + λ₂ Q₂F)`, `λᵢ = C'ᵢ² / (C'₁² + C'₂²)`.
//! * **Qcv**: min-max normalised and rounded; Sobel by `filter2` (correlation, zero padding);
//!   16×16 blocks with zero-padded partial blocks (`blkproc`), saliency `Σ G⁵` per block, the
//!   difference images filtered by Mannos–Sakrison's CSF on the `freqspace` grid scaled by
//!   `size/8`, `D = mean(Df²)` over the full 16×16 (padded) block; `Q = Σ(λ₁D₁ + λ₂D₂) / Σ(λ₁ +
//!   λ₂)`. VIFB also builds Daly's and Ahumada's filters and edge orientations; none enters `Q`.
//!
//! The frequency-domain filters need a DFT of any length; no FFT crate is a dependency, so this
//! file has a small one: iterative radix-2 for powers of two and Bluestein's chirp-z (through a
//! radix-2 convolution) for every other length, applied to rows then columns. MATLAB's `ifft2`
//! returns a complex image whose imaginary part is round-off (the filters are even in
//! frequency); vistir keeps the real part.
//!
//! # Degenerate cases (vistir's definitions, where VIFB's code divides 0 by 0)
//!
//! * Every metric rejects empty images and images of different sizes ([`ImageError`]).
//!   [`ssim`] needs at least 11×11 (`'valid'` windows), [`avg_gradient`] at least 2×2, and
//!   [`fusion_metrics`] therefore at least 11×11.
//! * A constant image: SSIM's constants keep its denominators positive (as in VIFB); MI
//!   normalises a constant image to level 0 (as in VIFB), so its MI term is 0.
//! * PSNR is `+∞` when `F` equals both sources (RMSE 0), as in VIFB.
//! * Qabf when neither source has any gradient (`Σ gA + gB = 0`, i.e. both all zero, since
//!   `conv2`'s zero padding gives any other constant image edges along its border): VIFB gives
//!   0/0; vistir returns 0 (there is no edge information to transfer). Because of the `gA == gF`
//!   branch, `F = A = B` does not score 1 but at most `Tg·Ta/(1 + e^{−22·0.2}) ≈ 0.9753`.
//! * Qcb and Qcv normalise a constant non-zero image by 0/0 in VIFB (NaN everywhere); vistir
//!   maps any constant image to zeros, as VIFB does for an all-zero one. In Qcb, where the σ = 4
//!   response is exactly 0 the contrast is taken as 0; a preservation ratio with both
//!   contrasts 0 is 1, and the saliency weights are ½ each where both source contrasts are 0.
//!   (VIFB's masked form `(a/b)·mask + (b/a)·(1−mask)` is NaN wherever one contrast is 0;
//!   vistir uses `min/max`, equal to VIFB's wherever VIFB's is finite.)
//! * Qcv when neither source has any gradient (`Σ λ = 0`): vistir returns the plain mean of
//!   `(D₁ + D₂)/2` over the blocks (the limit of equal weights).
//!
//! # Verification
//!
//! `tests/fusion_metrics_reference.rs` compares all thirteen against `reference/fusion_metrics.py`
//! (a NumPy/SciPy transcription of the same MATLAB) on deterministic image triples; the worst
//! relative differences measured are listed there.

use std::f64::consts::{FRAC_PI_2, PI};

use crate::imgproc::{GrayU8, ImageError};

use super::dft::{C64, Dft, dft2};

/// SSIM's Gaussian window side (VIFB: `fspecial('gaussian', 11, 1.5)`).
pub const SSIM_WINDOW: usize = 11;

/// All thirteen VIFB metrics of one fused image, named as VIFB names them.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct FusionMetrics {
    /// Entropy of the fused image, bits (higher is better).
    pub en: f64,
    /// VIFB's "cross entropy" (a KL divergence), bits, mean over VI and IR (lower is better).
    pub ce: f64,
    /// `MI(VI,F) + MI(IR,F)`, nats (higher is better).
    pub mi: f64,
    /// dB, with VIFB's RMSE (higher is better).
    pub psnr: f64,
    /// VIFB's `½(m(VI,F) + m(IR,F))`, `m = √Σ(a−b)²/(MN)`, grey levels (lower is better).
    pub rmse: f64,
    /// `SSIM(VI,F) + SSIM(IR,F)` (higher is better, at most 2).
    pub ssim: f64,
    /// Population standard deviation of the fused image, grey levels.
    pub sd: f64,
    /// Average gradient, grey levels per pixel.
    pub ag: f64,
    /// Edge intensity (mean Sobel magnitude), grey levels per pixel.
    pub ei: f64,
    /// Spatial frequency, grey levels per pixel.
    pub sf: f64,
    /// Xydeas–Petrović edge transfer, 0..1 (higher is better).
    pub qabf: f64,
    /// Chen–Blum, 0..1 (higher is better).
    pub qcb: f64,
    /// Chen–Varshney (lower is better).
    pub qcv: f64,
}

/// All thirteen metrics of `fused` against its sources `vis` and `tir`.
///
/// Errors if the three sizes differ, if they are empty, or if they are smaller than 11×11.
pub fn fusion_metrics(
    vis: &GrayU8,
    tir: &GrayU8,
    fused: &GrayU8,
) -> Result<FusionMetrics, ImageError> {
    check_triple(vis, tir, fused, "fusion_metrics")?;
    check_min_size(fused, SSIM_WINDOW, "fusion_metrics")?;
    Ok(FusionMetrics {
        en: entropy(fused)?,
        ce: cross_entropy(vis, tir, fused)?,
        mi: mutual_information(vis, tir, fused)?,
        psnr: psnr(vis, tir, fused)?,
        rmse: rmse(vis, tir, fused)?,
        ssim: ssim(vis, tir, fused)?,
        sd: std_dev(fused)?,
        ag: avg_gradient(fused)?,
        ei: edge_intensity(fused)?,
        sf: spatial_frequency(fused)?,
        qabf: qabf(vis, tir, fused)?,
        qcb: qcb(vis, tir, fused)?,
        qcv: qcv(vis, tir, fused)?,
    })
}

// ---------------------------------------------------------------------------------------------
// Checks and planes
// ---------------------------------------------------------------------------------------------

fn check_triple(vis: &GrayU8, tir: &GrayU8, fused: &GrayU8, what: &str) -> Result<(), ImageError> {
    fused.check_not_empty(what)?;
    vis.check_same_size(fused, what)?;
    tir.check_same_size(fused, what)?;
    Ok(())
}

fn check_min_size(img: &GrayU8, min: usize, what: &str) -> Result<(), ImageError> {
    if img.width() < min || img.height() < min {
        return Err(ImageError::Invalid {
            what: what.into(),
            reason: format!(
                "{}×{} is smaller than {min}×{min}",
                img.width(),
                img.height()
            ),
        });
    }
    Ok(())
}

/// A row-major `f64` image (the kernels' working type).
#[derive(Clone, Debug)]
struct Plane {
    w: usize,
    h: usize,
    d: Vec<f64>,
}

impl Plane {
    fn from_u8(img: &GrayU8) -> Self {
        Self {
            w: img.width(),
            h: img.height(),
            d: img.data().iter().map(|&v| f64::from(v)).collect(),
        }
    }

    fn zeros(w: usize, h: usize) -> Self {
        Self {
            w,
            h,
            d: vec![0.0; w * h],
        }
    }

    fn map(&self, f: impl Fn(f64) -> f64) -> Self {
        Self {
            w: self.w,
            h: self.h,
            d: self.d.iter().map(|&v| f(v)).collect(),
        }
    }

    fn at(&self, x: usize, y: usize) -> f64 {
        self.d[y * self.w + x]
    }
}

fn histogram(img: &GrayU8) -> [u64; 256] {
    let mut hist = [0u64; 256];
    for &v in img.data() {
        hist[usize::from(v)] += 1;
    }
    hist
}

// ---------------------------------------------------------------------------------------------
// Information metrics: EN, CE, MI
// ---------------------------------------------------------------------------------------------

/// EN: `−Σ p log₂ p` over the 256-bin histogram, in bits (`metricsEntropy.m`).
pub fn entropy(fused: &GrayU8) -> Result<f64, ImageError> {
    fused.check_not_empty("entropy")?;
    let n = fused.data().len() as f64;
    let sum: f64 = histogram(fused)
        .iter()
        .filter(|&&c| c != 0)
        .map(|&c| c as f64 / n)
        .map(|p| p * p.log2())
        .sum();
    Ok(-sum)
}

/// VIFB's CE (`metricsCross_entropy.m`): the mean over `VI` and `IR` of
/// `Σ_k p_src(k) log₂(p_src(k)/p_F(k))`, summed over the grey levels where both are non-zero.
pub fn cross_entropy(vis: &GrayU8, tir: &GrayU8, fused: &GrayU8) -> Result<f64, ImageError> {
    check_triple(vis, tir, fused, "cross_entropy")?;
    let n = fused.data().len() as f64;
    let hf = histogram(fused);
    let one = |src: &GrayU8| -> f64 {
        histogram(src)
            .iter()
            .zip(hf.iter())
            .filter(|&(&a, &b)| a != 0 && b != 0)
            .map(|(&a, &b)| {
                let (p1, p2) = (a as f64 / n, b as f64 / n);
                p1 * (p1 / p2).log2()
            })
            .sum()
    };
    Ok((one(vis) + one(tir)) / 2.0)
}

/// MI's 256 levels (`metricsMutinf.m`): min-max normalised, `int16(a·255)` (round half away).
fn mi_levels(img: &GrayU8) -> Vec<usize> {
    let data = img.data();
    let lo = f64::from(*data.iter().min().unwrap_or(&0));
    let hi = f64::from(*data.iter().max().unwrap_or(&0));
    if hi == lo {
        return vec![0; data.len()];
    }
    data.iter()
        .map(|&v| ((f64::from(v) - lo) / (hi - lo) * 255.0).round() as usize)
        .collect()
}

fn plogp_nats(counts: &[u64], total: f64) -> f64 {
    counts
        .iter()
        .filter(|&&c| c != 0)
        .map(|&c| c as f64 / total)
        .map(|p| -p * p.ln())
        .sum()
}

/// Mutual information of two same-size images in nats, VIFB's `mutinf(a, b)`.
fn mutinf(a: &GrayU8, b: &GrayU8) -> f64 {
    let la = mi_levels(a);
    let lb = mi_levels(b);
    let mut hab = vec![0u64; 256 * 256];
    let mut ha = [0u64; 256];
    let mut hb = [0u64; 256];
    for (&i, &j) in la.iter().zip(lb.iter()) {
        hab[i * 256 + j] += 1;
        ha[i] += 1;
        hb[j] += 1;
    }
    let n = la.len() as f64;
    plogp_nats(&ha, n) + plogp_nats(&hb, n) - plogp_nats(&hab, n)
}

/// MI: `MI(VI,F) + MI(IR,F)`, natural log, each image min-max normalised to 256 levels.
pub fn mutual_information(vis: &GrayU8, tir: &GrayU8, fused: &GrayU8) -> Result<f64, ImageError> {
    check_triple(vis, tir, fused, "mutual_information")?;
    Ok(mutinf(vis, fused) + mutinf(tir, fused))
}

// ---------------------------------------------------------------------------------------------
// Reference-based metrics: RMSE, PSNR, SSIM
// ---------------------------------------------------------------------------------------------

/// VIFB's `mse(a, b)`: `√Σ(a−b)² / (M N)` (the root before the division).
fn vifb_m(a: &GrayU8, b: &GrayU8) -> f64 {
    let ss: f64 = a
        .data()
        .iter()
        .zip(b.data().iter())
        .map(|(&x, &y)| {
            let d = f64::from(x) - f64::from(y);
            d * d
        })
        .sum();
    ss.sqrt() / a.data().len() as f64
}

/// RMSE as VIFB computes it: `½(m(VI,F) + m(IR,F))`, `m(a,b) = √Σ(a−b)² / (M N)`.
pub fn rmse(vis: &GrayU8, tir: &GrayU8, fused: &GrayU8) -> Result<f64, ImageError> {
    check_triple(vis, tir, fused, "rmse")?;
    Ok((vifb_m(vis, fused) + vifb_m(tir, fused)) / 2.0)
}

/// PSNR as VIFB computes it: `20 log₁₀(255 / √RMSE)` with VIFB's [`rmse`]; `+∞` when the fused
/// image equals both sources.
pub fn psnr(vis: &GrayU8, tir: &GrayU8, fused: &GrayU8) -> Result<f64, ImageError> {
    let mes = rmse(vis, tir, fused)?;
    Ok(20.0 * (255.0 / mes.sqrt()).log10())
}

/// SSIM's normalised 1-D Gaussian; the 11×11 window is its outer product.
fn ssim_kernel_1d() -> [f64; SSIM_WINDOW] {
    let sigma = 1.5_f64;
    let mut k = [0.0; SSIM_WINDOW];
    let half = (SSIM_WINDOW / 2) as f64;
    for (i, v) in k.iter_mut().enumerate() {
        let x = i as f64 - half;
        *v = (-(x * x) / (2.0 * sigma * sigma)).exp();
    }
    let s: f64 = k.iter().sum();
    k.iter_mut().for_each(|v| *v /= s);
    k
}

/// `filter2(k kᵀ, p, 'valid')` for a symmetric separable kernel.
fn filter_valid_separable(p: &Plane, k: &[f64]) -> Plane {
    let n = k.len();
    let (w1, h1) = (p.w + 1 - n, p.h + 1 - n);
    let mut rows = Plane::zeros(w1, p.h);
    for y in 0..p.h {
        let src = &p.d[y * p.w..(y + 1) * p.w];
        for x in 0..w1 {
            rows.d[y * w1 + x] = k.iter().zip(&src[x..x + n]).map(|(a, b)| a * b).sum();
        }
    }
    let mut out = Plane::zeros(w1, h1);
    for y in 0..h1 {
        for x in 0..w1 {
            out.d[y * w1 + x] = k
                .iter()
                .enumerate()
                .map(|(i, a)| a * rows.d[(y + i) * w1 + x])
                .sum();
        }
    }
    out
}

fn ssim_one(a: &Plane, b: &Plane, k: &[f64]) -> f64 {
    const L: f64 = 255.0;
    let c1 = (0.01 * L) * (0.01 * L);
    let c2 = (0.03 * L) * (0.03 * L);
    let ua = filter_valid_separable(a, k);
    let ub = filter_valid_separable(b, k);
    let aa = filter_valid_separable(&a.map(|v| v * v), k);
    let bb = filter_valid_separable(&b.map(|v| v * v), k);
    let ab_img = Plane {
        w: a.w,
        h: a.h,
        d: a.d.iter().zip(&b.d).map(|(x, y)| x * y).collect(),
    };
    let ab = filter_valid_separable(&ab_img, k);
    let mut sum = 0.0;
    for i in 0..ua.d.len() {
        let (ma, mb) = (ua.d[i], ub.d[i]);
        let siga = aa.d[i] - ma * ma;
        let sigb = bb.d[i] - mb * mb;
        let sigab = ab.d[i] - ma * mb;
        sum += ((2.0 * ma * mb + c1) * (2.0 * sigab + c2))
            / ((ma * ma + mb * mb + c1) * (siga + sigb + c2));
    }
    sum / ua.d.len() as f64
}

/// SSIM as VIFB sums it: `SSIM(VI,F) + SSIM(IR,F)`, each the mean SSIM map over the `'valid'`
/// 11×11 Gaussian windows (σ = 1.5, K₁ = 0.01, K₂ = 0.03, L = 255). Needs at least 11×11.
pub fn ssim(vis: &GrayU8, tir: &GrayU8, fused: &GrayU8) -> Result<f64, ImageError> {
    check_triple(vis, tir, fused, "ssim")?;
    check_min_size(fused, SSIM_WINDOW, "ssim")?;
    let k = ssim_kernel_1d();
    let f = Plane::from_u8(fused);
    Ok(ssim_one(&Plane::from_u8(vis), &f, &k) + ssim_one(&Plane::from_u8(tir), &f, &k))
}

// ---------------------------------------------------------------------------------------------
// Fused-image-only metrics: SD, AG, EI, SF
// ---------------------------------------------------------------------------------------------

/// SD: population standard deviation of the fused image (`metricsVariance.m`).
pub fn std_dev(fused: &GrayU8) -> Result<f64, ImageError> {
    fused.check_not_empty("std_dev")?;
    let p = Plane::from_u8(fused);
    let n = p.d.len() as f64;
    let mean = p.d.iter().sum::<f64>() / n;
    Ok((p.d.iter().map(|v| (v - mean) * (v - mean)).sum::<f64>() / n).sqrt())
}

/// MATLAB's `gradient` along one line: central differences inside, one-sided at the ends.
fn matlab_gradient_at(get: impl Fn(usize) -> f64, i: usize, n: usize) -> f64 {
    if n < 2 {
        0.0
    } else if i == 0 {
        get(1) - get(0)
    } else if i == n - 1 {
        get(n - 1) - get(n - 2)
    } else {
        (get(i + 1) - get(i - 1)) / 2.0
    }
}

/// AG (`metricsAvg_gradient.m`): `Σ √((∂x² + ∂y²)/2) / ((M−1)(N−1))`, the derivatives from
/// MATLAB's `gradient`, summed over all pixels. Needs at least 2×2.
pub fn avg_gradient(fused: &GrayU8) -> Result<f64, ImageError> {
    fused.check_not_empty("avg_gradient")?;
    check_min_size(fused, 2, "avg_gradient")?;
    let p = Plane::from_u8(fused);
    let mut sum = 0.0;
    for y in 0..p.h {
        for x in 0..p.w {
            let dx = matlab_gradient_at(|i| p.at(i, y), x, p.w);
            let dy = matlab_gradient_at(|j| p.at(x, j), y, p.h);
            sum += ((dx * dx + dy * dy) / 2.0).sqrt();
        }
    }
    Ok(sum / ((p.w - 1) * (p.h - 1)) as f64)
}

#[derive(Clone, Copy)]
enum Border {
    Zero,
    Replicate,
}

/// 3×3 correlation, `k[row][col]` over rows `y−1..=y+1` and columns `x−1..=x+1`.
fn correlate3(p: &Plane, k: &[[f64; 3]; 3], border: Border) -> Plane {
    let mut out = Plane::zeros(p.w, p.h);
    let (w, h) = (p.w as isize, p.h as isize);
    for y in 0..h {
        for x in 0..w {
            let mut s = 0.0;
            for (dy, krow) in k.iter().enumerate() {
                for (dx, &kv) in krow.iter().enumerate() {
                    let (xx, yy) = (x + dx as isize - 1, y + dy as isize - 1);
                    let v = match border {
                        Border::Zero if xx < 0 || yy < 0 || xx >= w || yy >= h => 0.0,
                        Border::Zero => p.at(xx as usize, yy as usize),
                        Border::Replicate => {
                            p.at(xx.clamp(0, w - 1) as usize, yy.clamp(0, h - 1) as usize)
                        }
                    };
                    s += kv * v;
                }
            }
            out.d[(y * w + x) as usize] = s;
        }
    }
    out
}

/// `fspecial('sobel')`: responds to vertical change (a horizontal-edge detector).
const SOBEL_ROWS: [[f64; 3]; 3] = [[1.0, 2.0, 1.0], [0.0, 0.0, 0.0], [-1.0, -2.0, -1.0]];

fn transpose3(k: &[[f64; 3]; 3]) -> [[f64; 3]; 3] {
    let mut t = [[0.0; 3]; 3];
    for (i, row) in k.iter().enumerate() {
        for (j, &v) in row.iter().enumerate() {
            t[j][i] = v;
        }
    }
    t
}

/// EI (`metricsEdge_intensity.m`): the mean of `√(gx² + gy²)`, both Sobel responses from
/// `imfilter` (correlation) with replicated borders.
pub fn edge_intensity(fused: &GrayU8) -> Result<f64, ImageError> {
    fused.check_not_empty("edge_intensity")?;
    let p = Plane::from_u8(fused);
    let gx = correlate3(&p, &SOBEL_ROWS, Border::Replicate);
    let gy = correlate3(&p, &transpose3(&SOBEL_ROWS), Border::Replicate);
    let sum: f64 =
        gx.d.iter()
            .zip(&gy.d)
            .map(|(a, b)| (a * a + b * b).sqrt())
            .sum();
    Ok(sum / p.d.len() as f64)
}

/// SF (`metricsSpatial_frequency.m`): `√(RF + CF)`, `RF = Σ (F(i,j) − F(i,j−1))² / (M N)` and
/// `CF` likewise down the columns.
pub fn spatial_frequency(fused: &GrayU8) -> Result<f64, ImageError> {
    fused.check_not_empty("spatial_frequency")?;
    let p = Plane::from_u8(fused);
    let n = p.d.len() as f64;
    let (mut rf, mut cf) = (0.0, 0.0);
    for y in 0..p.h {
        for x in 1..p.w {
            let d = p.at(x, y) - p.at(x - 1, y);
            rf += d * d;
        }
    }
    for x in 0..p.w {
        for y in 1..p.h {
            let d = p.at(x, y) - p.at(x, y - 1);
            cf += d * d;
        }
    }
    Ok((rf / n + cf / n).sqrt())
}

// ---------------------------------------------------------------------------------------------
// Qabf
// ---------------------------------------------------------------------------------------------

/// Edge strength and VIFB's orientation `atan(Sy/Sx)` (π/2 where `Sx = 0`), from
/// `conv2(p, h3, 'same')` and `conv2(p, h1, 'same')`; a convolution is a correlation with the
/// kernel turned by 180°, which is what these two are.
fn qabf_edges(p: &Plane) -> (Plane, Plane) {
    // h3 = [-1 0 1; -2 0 2; -1 0 1] and h1 = [1 2 1; 0 0 0; -1 -2 -1], turned by 180°.
    let h3_rot = [[1.0, 0.0, -1.0], [2.0, 0.0, -2.0], [1.0, 0.0, -1.0]];
    let h1_rot = [[-1.0, -2.0, -1.0], [0.0, 0.0, 0.0], [1.0, 2.0, 1.0]];
    let sx = correlate3(p, &h3_rot, Border::Zero);
    let sy = correlate3(p, &h1_rot, Border::Zero);
    let g = Plane {
        w: p.w,
        h: p.h,
        d: sx
            .d
            .iter()
            .zip(&sy.d)
            .map(|(x, y)| (x * x + y * y).sqrt())
            .collect(),
    };
    let a = Plane {
        w: p.w,
        h: p.h,
        d: sx
            .d
            .iter()
            .zip(&sy.d)
            .map(|(&x, &y)| if x == 0.0 { FRAC_PI_2 } else { (y / x).atan() })
            .collect(),
    };
    (g, a)
}

/// VIFB's per-pixel edge preservation `Q^{AF} = Q_g Q_a`.
fn qabf_preservation(g_src: f64, a_src: f64, g_f: f64, a_f: f64) -> f64 {
    const TG: f64 = 0.9994;
    const KG: f64 = -15.0;
    const DG: f64 = 0.5;
    const TA: f64 = 0.9879;
    const KA: f64 = -22.0;
    const DA: f64 = 0.8;
    // VIFB: where the strengths are equal it stores gF, not 1.
    let g_ratio = if g_src > g_f {
        g_f / g_src
    } else if g_src == g_f {
        g_f
    } else {
        g_src / g_f
    };
    let a_ratio = 1.0 - (a_src - a_f).abs() / FRAC_PI_2;
    let qg = TG / (1.0 + (KG * (g_ratio - DG)).exp());
    let qa = TA / (1.0 + (KA * (a_ratio - DA)).exp());
    qg * qa
}

/// Qabf, Xydeas–Petrović as VIFB codes it (`metricsQabf.m`, L = 1):
/// `Σ(Q^{AF} g_A + Q^{BF} g_B) / Σ(g_A + g_B)`. 0 when neither source has any gradient.
pub fn qabf(vis: &GrayU8, tir: &GrayU8, fused: &GrayU8) -> Result<f64, ImageError> {
    check_triple(vis, tir, fused, "qabf")?;
    // 255·im2double(double(x)) = 255·x.
    let scaled = |img: &GrayU8| Plane::from_u8(img).map(|v| 255.0 * v);
    let (ga, aa) = qabf_edges(&scaled(vis));
    let (gb, ab) = qabf_edges(&scaled(tir));
    let (gf, af) = qabf_edges(&scaled(fused));
    let (mut nume, mut deno) = (0.0, 0.0);
    for i in 0..gf.d.len() {
        let qaf = qabf_preservation(ga.d[i], aa.d[i], gf.d[i], af.d[i]);
        let qbf = qabf_preservation(gb.d[i], ab.d[i], gf.d[i], af.d[i]);
        nume += qaf * ga.d[i] + qbf * gb.d[i];
        deno += ga.d[i] + gb.d[i];
    }
    Ok(if deno == 0.0 { 0.0 } else { nume / deno })
}

// ---------------------------------------------------------------------------------------------
// Qcb and Qcv (frequency-domain CSF filtering)
// ---------------------------------------------------------------------------------------------

/// Z. Liu's `normalize1`: min-max to 0..255 and rounded (half away from zero). A constant
/// image becomes zeros (VIFB: only an all-zero one does; any other constant gives 0/0).
fn normalize1(img: &GrayU8) -> Plane {
    let p = Plane::from_u8(img);
    let lo = p.d.iter().copied().fold(f64::INFINITY, f64::min);
    let hi = p.d.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    if hi == lo {
        return Plane::zeros(p.w, p.h);
    }
    p.map(|v| ((v - lo) / (hi - lo) * 255.0).round())
}

/// MATLAB's `freqspace(n)` value at unshifted DFT index `k`: the `fftshift`ed index
/// `i = (k + ⌊n/2⌋) mod n` sits at `(i − ⌊n/2⌋)·2/n`.
fn freqspace_at(k: usize, n: usize) -> f64 {
    let half = n / 2;
    let i = (k + half) % n;
    (i as f64 - half as f64) * (2.0 / n as f64)
}

/// `real(ifft2(ifftshift(fftshift(fft2(p)) .* H)))` with `H(v, u) = gain(v·rows_scale,
/// u·cols_scale)` on the `freqspace` grid (`u` along columns, `v` along rows).
fn csf_filter(
    p: &Plane,
    rows_scale: f64,
    cols_scale: f64,
    gain: impl Fn(f64, f64) -> f64,
) -> Plane {
    let (w, h) = (p.w, p.h);
    let mut buf: Vec<C64> = p.d.iter().map(|&v| C64::new(v, 0.0)).collect();
    let fw = Dft::new(w);
    let fh = Dft::new(h);
    dft2(&mut buf, w, h, &fw, &fh, false);
    let us: Vec<f64> = (0..w).map(|k| cols_scale * freqspace_at(k, w)).collect();
    for y in 0..h {
        let v = rows_scale * freqspace_at(y, h);
        for x in 0..w {
            buf[y * w + x] *= gain(v, us[x]);
        }
    }
    dft2(&mut buf, w, h, &fw, &fh, true);
    let scale = 1.0 / (w * h) as f64;
    Plane {
        w,
        h,
        d: buf.iter().map(|c| c.re * scale).collect(),
    }
}

/// `filter2(g gᵀ, p, 'same')` with zero padding, `g` odd-length and symmetric.
fn filter_same_separable(p: &Plane, g: &[f64]) -> Plane {
    let r = g.len() / 2;
    let (w, h) = (p.w as isize, p.h as isize);
    let mut rows = Plane::zeros(p.w, p.h);
    for y in 0..p.h {
        for x in 0..w {
            let mut s = 0.0;
            for (i, &gv) in g.iter().enumerate() {
                let xx = x + i as isize - r as isize;
                if xx >= 0 && xx < w {
                    s += gv * p.at(xx as usize, y);
                }
            }
            rows.d[y * p.w + x as usize] = s;
        }
    }
    let mut out = Plane::zeros(p.w, p.h);
    for y in 0..h {
        for x in 0..p.w {
            let mut s = 0.0;
            for (i, &gv) in g.iter().enumerate() {
                let yy = y + i as isize - r as isize;
                if yy >= 0 && yy < h {
                    s += gv * rows.at(x, yy as usize);
                }
            }
            out.d[y as usize * p.w + x] = s;
        }
    }
    out
}

/// Chen–Blum's masked contrast `C' = k|C|^p / (h|C|^q + Z)` (k = h = 1, p = 3, q = 2,
/// Z = 10⁻⁴) with `C = G₂ * I / G₄ * I − 1` (VIFB's unnormalised 31×31 Gaussians `gaussian2d`,
/// σ = 2 and 4, zero padding); `C = 0` where the σ = 4 response is exactly 0.
fn chen_blum_contrast(p: &Plane) -> Vec<f64> {
    let gauss = |sigma: f64| -> Vec<f64> {
        (-15..=15)
            .map(f64::from)
            .map(|x| (-(x * x) / (2.0 * sigma * sigma)).exp())
            .collect()
    };
    let (s1, s2) = (2.0_f64, 4.0_f64);
    let b1 = filter_same_separable(p, &gauss(s1));
    let b2 = filter_same_separable(p, &gauss(s2));
    let (n1, n2) = (1.0 / (2.0 * PI * s1 * s1), 1.0 / (2.0 * PI * s2 * s2));
    b1.d.iter()
        .zip(&b2.d)
        .map(|(&a, &b)| {
            let (a, b) = (a * n1, b * n2);
            let c = if b == 0.0 { 0.0 } else { (a / b - 1.0).abs() };
            c * c * c / (c * c + 1e-4)
        })
        .collect()
}

/// `min(a, b)/max(a, b)`, 1 when both are 0: VIFB's `(a/b)·[a<b] + (b/a)·[a≥b]`.
fn preservation_ratio(a: f64, b: f64) -> f64 {
    if a == 0.0 && b == 0.0 {
        1.0
    } else if a < b {
        a / b
    } else {
        b / a
    }
}

/// Qcb, Chen–Blum as VIFB codes it (`metricsQcb.m`): contrast-sensitivity filtering in the
/// frequency domain, local contrast preservation, saliency-weighted mean. 0..1, higher is better.
pub fn qcb(vis: &GrayU8, tir: &GrayU8, fused: &GrayU8) -> Result<f64, ImageError> {
    check_triple(vis, tir, fused, "qcb")?;
    const F0: f64 = 15.3870;
    const F1: f64 = 1.3456;
    const A: f64 = 0.7622;
    let (w, h) = fused.size();
    let (hh, ll) = (h as f64 / 30.0, w as f64 / 30.0);
    let sd = |v: f64, u: f64| {
        let r = (u * u + v * v).sqrt();
        (-(r / F0) * (r / F0)).exp() - A * (-(r / F1) * (r / F1)).exp()
    };
    let c1 = chen_blum_contrast(&csf_filter(&normalize1(vis), hh, ll, sd));
    let c2 = chen_blum_contrast(&csf_filter(&normalize1(tir), hh, ll, sd));
    let cf = chen_blum_contrast(&csf_filter(&normalize1(fused), hh, ll, sd));
    let mut sum = 0.0;
    for i in 0..cf.len() {
        let (l1, l2) = if c1[i] == 0.0 && c2[i] == 0.0 {
            (0.5, 0.5)
        } else {
            let d = c1[i] * c1[i] + c2[i] * c2[i];
            (c1[i] * c1[i] / d, c2[i] * c2[i] / d)
        };
        sum += l1 * preservation_ratio(c1[i], cf[i]) + l2 * preservation_ratio(c2[i], cf[i]);
    }
    Ok(sum / cf.len() as f64)
}

/// Qcv's 16×16 block size (`blkproc`, partial blocks zero-padded).
const QCV_WINDOW: usize = 16;

/// Per 16×16 block (partial blocks padded with zeros): `Σ f(x)` over the block's pixels.
fn block_sums(p: &Plane, f: impl Fn(f64) -> f64) -> Vec<f64> {
    let (bw, bh) = (p.w.div_ceil(QCV_WINDOW), p.h.div_ceil(QCV_WINDOW));
    let mut out = vec![0.0; bw * bh];
    for y in 0..p.h {
        for x in 0..p.w {
            out[(y / QCV_WINDOW) * bw + x / QCV_WINDOW] += f(p.at(x, y));
        }
    }
    out
}

/// Qcv, Chen–Varshney as VIFB codes it (`metricsQcv.m`, α = 5, Mannos–Sakrison CSF, 16×16
/// blocks): `Σ(λ₁D₁ + λ₂D₂) / Σ(λ₁ + λ₂)`. Lower is better.
pub fn qcv(vis: &GrayU8, tir: &GrayU8, fused: &GrayU8) -> Result<f64, ImageError> {
    check_triple(vis, tir, fused, "qcv")?;
    const ALPHA: f64 = 5.0;
    let (im1, im2, f) = (normalize1(vis), normalize1(tir), normalize1(fused));
    let flt1 = [[-1.0, 0.0, 1.0], [-2.0, 0.0, 2.0], [-1.0, 0.0, 1.0]];
    let flt2 = transpose3(&flt1);
    let grad = |p: &Plane| {
        let gx = correlate3(p, &flt1, Border::Zero);
        let gy = correlate3(p, &flt2, Border::Zero);
        Plane {
            w: p.w,
            h: p.h,
            d: gx
                .d
                .iter()
                .zip(&gy.d)
                .map(|(a, b)| (a * a + b * b).sqrt())
                .collect(),
        }
    };
    let ramda1 = block_sums(&grad(&im1), |g| g.powf(ALPHA));
    let ramda2 = block_sums(&grad(&im2), |g| g.powf(ALPHA));

    let (w, h) = fused.size();
    let (hh, ll) = (h as f64 / 8.0, w as f64 / 8.0);
    let theta_m = |v: f64, u: f64| {
        let r = (u * u + v * v).sqrt();
        2.6 * (0.0192 + 0.144 * r) * (-(0.144 * r).powf(1.1)).exp()
    };
    let diff = |a: &Plane| Plane {
        w,
        h,
        d: a.d.iter().zip(&f.d).map(|(x, y)| x - y).collect(),
    };
    let block_area = (QCV_WINDOW * QCV_WINDOW) as f64;
    let d1: Vec<f64> = block_sums(&csf_filter(&diff(&im1), hh, ll, theta_m), |x| x * x)
        .iter()
        .map(|s| s / block_area)
        .collect();
    let d2: Vec<f64> = block_sums(&csf_filter(&diff(&im2), hh, ll, theta_m), |x| x * x)
        .iter()
        .map(|s| s / block_area)
        .collect();

    let weight: f64 = ramda1.iter().zip(&ramda2).map(|(a, b)| a + b).sum();
    if weight == 0.0 {
        let n = d1.len() as f64;
        return Ok(d1.iter().zip(&d2).map(|(a, b)| (a + b) / 2.0).sum::<f64>() / n);
    }
    let num: f64 = (0..d1.len())
        .map(|i| ramda1[i] * d1[i] + ramda2[i] * d2[i])
        .sum();
    Ok(num / weight)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn img(w: usize, h: usize, f: impl FnMut(usize, usize) -> u8) -> GrayU8 {
        GrayU8::from_fn(w, h, f)
    }

    /// A deterministic pseudo-random image (an LCG; the values only need to be irregular).
    fn noise(w: usize, h: usize, seed: u64) -> GrayU8 {
        let mut s = seed;
        img(w, h, |_, _| {
            s = s
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (s >> 56) as u8
        })
    }

    #[test]
    fn entropy_is_in_bits() {
        // Two levels, equally often: exactly 1 bit (VIFB uses log2).
        let two = img(16, 16, |x, _| if x % 2 == 0 { 10 } else { 200 });
        assert_eq!(entropy(&two).unwrap(), 1.0);
        // Four equally frequent levels: 2 bits; a constant image: 0.
        let four = img(16, 16, |x, _| (x % 4) as u8 * 60);
        assert_eq!(entropy(&four).unwrap(), 2.0);
        assert_eq!(entropy(&GrayU8::filled(5, 5, 7)).unwrap(), 0.0);
    }

    #[test]
    fn psnr_and_rmse_of_identical_images() {
        let a = noise(20, 15, 1);
        assert_eq!(rmse(&a, &a, &a).unwrap(), 0.0);
        assert_eq!(psnr(&a, &a, &a).unwrap(), f64::INFINITY);
        // One pixel off by 10 in a 10×10 image, against both sources: m = 10/100 = 0.1.
        let b = GrayU8::filled(10, 10, 50);
        let mut f = b.clone();
        f.set(3, 4, 60);
        assert!((rmse(&b, &b, &f).unwrap() - 0.1).abs() < 1e-15);
        let want = 20.0 * (255.0 / 0.1_f64.sqrt()).log10();
        assert!((psnr(&b, &b, &f).unwrap() - want).abs() < 1e-12);
    }

    #[test]
    fn spatial_frequency_of_a_checkerboard() {
        let (w, h) = (8usize, 6usize);
        let board = img(w, h, |x, y| if (x + y) % 2 == 0 { 0 } else { 255 });
        let want = 255.0 * ((w - 1) as f64 / w as f64 + (h - 1) as f64 / h as f64).sqrt();
        assert!((spatial_frequency(&board).unwrap() - want).abs() < 1e-12);
        assert_eq!(spatial_frequency(&GrayU8::filled(4, 4, 9)).unwrap(), 0.0);
    }

    #[test]
    fn std_dev_ag_and_ei_of_simple_images() {
        // Half 0, half 100: population SD 50.
        let halves = img(10, 4, |x, _| if x < 5 { 0 } else { 100 });
        assert!((std_dev(&halves).unwrap() - 50.0).abs() < 1e-12);
        // A ramp of slope 3 along x: gradient 3 everywhere, so AG = 3/√2 · MN/((M−1)(N−1)).
        let ramp = img(6, 5, |x, _| 3 * x as u8);
        let want = 3.0 / 2f64.sqrt() * 30.0 / 20.0;
        assert!((avg_gradient(&ramp).unwrap() - want).abs() < 1e-12);
        // Sobel of the ramp with replicated borders: 8·3 inside, 4·3 in the first/last column.
        let ei_want = (4.0 * 24.0 + 2.0 * 12.0) / 6.0;
        assert!((edge_intensity(&ramp).unwrap() - ei_want).abs() < 1e-12);
    }

    #[test]
    fn identical_images_score_perfectly() {
        let a = noise(32, 24, 7);
        assert!((ssim(&a, &a, &a).unwrap() - 2.0).abs() < 1e-12);
        assert_eq!(cross_entropy(&a, &a, &a).unwrap(), 0.0);
        // MI(a, a) = H(a) in nats (a spans 0..255 after normalisation only if it already does).
        let levels = img(16, 16, |x, y| ((x + 16 * y) % 256) as u8);
        let mi = mutual_information(&levels, &levels, &levels).unwrap();
        assert!((mi - 2.0 * 256f64.ln()).abs() < 1e-12, "{mi}");
        assert!(qcv(&a, &a, &a).unwrap().abs() < 1e-20);
        assert!((qcb(&a, &a, &a).unwrap() - 1.0).abs() < 1e-12);
    }

    #[test]
    fn degenerate_inputs_have_defined_values() {
        let flat = GrayU8::filled(20, 20, 40);
        let m = fusion_metrics(&flat, &flat, &flat).unwrap();
        // conv2's zero padding gives a constant non-zero image edges along its border, and
        // VIFB's gA == gF branch stores gF (≫ 1): every pixel scores Tg·Ta/(1 + e^{−22·0.2}).
        let ceiling = 0.9994 * 0.9879 / (1.0 + (-22.0_f64 * 0.2).exp());
        assert!((m.qabf - ceiling).abs() < 1e-12, "{}", m.qabf);
        let black = GrayU8::new(20, 20);
        assert_eq!(qabf(&black, &black, &flat).unwrap(), 0.0);
        assert_eq!(m.mi, 0.0);
        assert!((m.ssim - 2.0).abs() < 1e-12);
        assert_eq!(m.qcb, 1.0);
        assert_eq!(m.qcv, 0.0);
        assert_eq!(m.psnr, f64::INFINITY);
        let target = img(20, 20, |x, y| {
            if (8..12).contains(&x) && (8..12).contains(&y) {
                250
            } else {
                0
            }
        });
        let m = fusion_metrics(&flat, &target, &flat).unwrap();
        for v in [
            m.en, m.ce, m.mi, m.rmse, m.psnr, m.ssim, m.qabf, m.qcb, m.qcv,
        ] {
            assert!(v.is_finite(), "{m:?}");
        }
    }

    #[test]
    fn bad_sizes_are_errors() {
        let a = GrayU8::new(20, 20);
        let b = GrayU8::new(21, 20);
        assert!(matches!(
            fusion_metrics(&a, &a, &b),
            Err(ImageError::SizeMismatch { .. })
        ));
        assert!(matches!(
            qabf(&b, &a, &a),
            Err(ImageError::SizeMismatch { .. })
        ));
        assert!(matches!(
            entropy(&GrayU8::new(0, 3)),
            Err(ImageError::Empty { .. })
        ));
        let small = GrayU8::new(10, 12);
        assert!(matches!(
            ssim(&small, &small, &small),
            Err(ImageError::Invalid { .. })
        ));
        assert!(matches!(
            avg_gradient(&GrayU8::new(5, 1)),
            Err(ImageError::Invalid { .. })
        ));
        assert!(fusion_metrics(&small, &small, &small).is_err());
    }
}
