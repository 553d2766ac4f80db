//! Separable linear filters on `f32` images: the Gaussian blur used for the TIR optics and the
//! VIS bloom.
//!
//! **Kernel.** [`GaussianKernel::new`] follows OpenCV's `getGaussianKernel` for `CV_32F`: size
//! `round(8σ + 1) | 1` (radius ≈ 4σ), taps `exp(−i²/(2σ²))` computed in `f64`, normalised to a
//! sum of 1, stored as `f32`. [`GaussianKernel::with_radius`] sets the radius explicitly. For
//! σ ≥ 1 px the sampled kernel's variance is σ² less what the truncation cuts (measured
//! −7e-5 at σ = 1, −4.9e-4 at σ = 3.7); below 1 px sampling makes it narrower (0.86σ² at
//! σ = 0.5, an effective σ of 0.46 px), as with OpenCV.
//!
//! **Borders.** [`Border::Reflect101`] is OpenCV's `BORDER_DEFAULT` (`gfedcb|abcdefgh|gfedcba`,
//! folded again for kernels wider than the image); [`Border::Replicate`] repeats the edge
//! sample; [`Border::Zero`] treats the outside as 0, which is what a sensor needs (light that
//! leaves the frame is lost, none comes in from the dark sky). Only `Zero` keeps the image sum
//! exactly when content is near an edge; away from the edges (farther than the radius) all three
//! keep it to `f32` round-off.
//!
//! **Arithmetic.** Rows first, then columns, both as `f32` multiply-adds in tap order (no
//! parallelism, deterministic). Not bit-exact with OpenCV (which may reorder the sums with SIMD);
//! no differential test yet.

use super::image::{Gray, GrayF32, ImageError};

/// How samples outside the image are made up.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Border {
    /// Mirror without repeating the edge sample (OpenCV's `BORDER_REFLECT_101`, its default).
    #[default]
    Reflect101,
    /// Repeat the edge sample (OpenCV's `BORDER_REPLICATE`).
    Replicate,
    /// Zeros outside (OpenCV's `BORDER_CONSTANT` with value 0).
    Zero,
}

/// Where index `p` (possibly outside `0..len`) reads from, or None for a zero sample.
/// `len ≥ 1`. Same rule as OpenCV's `borderInterpolate`.
fn border_index(p: isize, len: usize, border: Border) -> Option<usize> {
    let n = len as isize;
    if (0..n).contains(&p) {
        return Some(p as usize);
    }
    match border {
        Border::Zero => None,
        Border::Replicate => Some(p.clamp(0, n - 1) as usize),
        Border::Reflect101 => {
            if n == 1 {
                return Some(0);
            }
            let mut p = p;
            while !(0..n).contains(&p) {
                p = if p < 0 { -p } else { 2 * n - p - 2 };
            }
            Some(p as usize)
        }
    }
}

/// A normalised, symmetric 1-D Gaussian kernel of `2·radius + 1` taps.
#[derive(Clone, Debug, PartialEq)]
pub struct GaussianKernel {
    sigma: f64,
    weights: Vec<f32>,
}

impl GaussianKernel {
    /// OpenCV's kernel for `CV_32F`: radius `(round(8σ + 1) | 1 − 1)/2`. `σ = 0` gives the
    /// identity (one tap of 1). Errors for a negative or non-finite `σ`.
    pub fn new(sigma: f64) -> Result<Self, ImageError> {
        check_sigma(sigma)?;
        let size = ((8.0 * sigma + 1.0).round() as usize) | 1;
        Self::with_radius(sigma, size / 2)
    }

    /// A kernel of `2·radius + 1` taps. `σ = 0` gives the identity whatever the radius.
    pub fn with_radius(sigma: f64, radius: usize) -> Result<Self, ImageError> {
        check_sigma(sigma)?;
        if sigma == 0.0 {
            return Ok(Self {
                sigma,
                weights: vec![1.0],
            });
        }
        let r = radius as isize;
        let raw: Vec<f64> = (-r..=r)
            .map(|i| (-((i * i) as f64) / (2.0 * sigma * sigma)).exp())
            .collect();
        let sum: f64 = raw.iter().sum();
        Ok(Self {
            sigma,
            weights: raw.iter().map(|&v| (v / sum) as f32).collect(),
        })
    }

    pub fn sigma(&self) -> f64 {
        self.sigma
    }

    pub fn radius(&self) -> usize {
        self.weights.len() / 2
    }

    /// The taps, from offset `−radius` to `+radius`.
    pub fn weights(&self) -> &[f32] {
        &self.weights
    }
}

fn check_sigma(sigma: f64) -> Result<(), ImageError> {
    if sigma >= 0.0 && sigma.is_finite() {
        Ok(())
    } else {
        Err(ImageError::Invalid {
            what: "gaussian kernel".into(),
            reason: format!("sigma must be finite and ≥ 0 px, got {sigma}"),
        })
    }
}

/// Gaussian blur of `src` with the same `sigma_px` both ways and [`GaussianKernel::new`]'s
/// radius, into `dst` (resized to `src` if needed). `sigma_px = 0` copies.
///
/// Errors: [`ImageError::Empty`] for an empty `src`; [`ImageError::Invalid`] for a negative or
/// non-finite sigma.
pub fn gaussian_blur(
    src: &GrayF32,
    sigma_px: f64,
    border: Border,
    dst: &mut GrayF32,
) -> Result<(), ImageError> {
    let k = GaussianKernel::new(sigma_px)?;
    separable_filter(src, k.weights(), k.weights(), border, dst)
}

/// `dst = ky ⊗ (kx ⊗ src)`: each row convolved with `kernel_x`, then each column with
/// `kernel_y` (both of odd length, centred; correlation order, which is the same for symmetric
/// kernels). `dst` is resized to `src` if needed.
pub fn separable_filter(
    src: &GrayF32,
    kernel_x: &[f32],
    kernel_y: &[f32],
    border: Border,
    dst: &mut GrayF32,
) -> Result<(), ImageError> {
    src.check_not_empty("separable filter input")?;
    for (name, k) in [("kernel_x", kernel_x), ("kernel_y", kernel_y)] {
        if k.len() % 2 == 0 {
            return Err(ImageError::Invalid {
                what: "separable filter".into(),
                reason: format!("{name} must have an odd number of taps, got {}", k.len()),
            });
        }
    }
    let (w, h) = src.size();
    if dst.size() != src.size() {
        *dst = Gray::new(w, h);
    }
    let rx = kernel_x.len() / 2;
    let ry = kernel_y.len() / 2;

    // Rows: pad each row per the border, then accumulate tap by tap (a vectorisable axpy).
    let mut tmp = vec![0f32; w * h];
    let mut padded = vec![0f32; w + 2 * rx];
    for y in 0..h {
        let row = src.row(y);
        for (i, p) in padded.iter_mut().enumerate() {
            *p = border_index(i as isize - rx as isize, w, border).map_or(0.0, |j| row[j]);
        }
        let out = &mut tmp[y * w..(y + 1) * w];
        for (k, &wk) in kernel_x.iter().enumerate() {
            for (o, &p) in out.iter_mut().zip(&padded[k..k + w]) {
                *o += wk * p;
            }
        }
    }

    // Columns: each output row is a weighted sum of (bordered) rows of `tmp`.
    let data = dst.data_mut();
    for y in 0..h {
        let out = &mut data[y * w..(y + 1) * w];
        out.fill(0.0);
        for (k, &wk) in kernel_y.iter().enumerate() {
            let Some(sy) = border_index(y as isize + k as isize - ry as isize, h, border) else {
                continue;
            };
            for (o, &t) in out.iter_mut().zip(&tmp[sy * w..(sy + 1) * w]) {
                *o += wk * t;
            }
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn border_indices_follow_opencv() {
        let f = |p, b| border_index(p, 5, b);
        // gfedcb|abcdefgh|gfedcba with len 5: -1 → 1, -2 → 2, 5 → 3, 6 → 2.
        assert_eq!(
            [-2, -1, 5, 6].map(|p| f(p, Border::Reflect101)),
            [Some(2), Some(1), Some(3), Some(2)]
        );
        assert_eq!([-2, 6].map(|p| f(p, Border::Replicate)), [Some(0), Some(4)]);
        assert_eq!(f(-1, Border::Zero), None);
        // Wider than the image: folded again (len 3: -5 → 1).
        assert_eq!(border_index(-5, 3, Border::Reflect101), Some(1));
        assert_eq!(border_index(-3, 1, Border::Reflect101), Some(0));
    }

    #[test]
    fn kernel_size_matches_opencv_for_f32() {
        // ksize = round(8σ + 1) | 1.
        for (sigma, radius) in [(0.5, 2), (1.0, 4), (1.5, 6), (2.0, 8), (0.3, 1)] {
            assert_eq!(
                GaussianKernel::new(sigma).unwrap().radius(),
                radius,
                "σ = {sigma}"
            );
        }
        assert_eq!(GaussianKernel::new(0.0).unwrap().weights(), &[1.0]);
        assert!(GaussianKernel::new(-1.0).is_err());
        assert!(GaussianKernel::new(f64::NAN).is_err());
    }
}
