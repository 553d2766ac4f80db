//! A small discrete Fourier transform for the fusion metrics that filter in the frequency domain
//! (VIFB's Qcb and Qcv): radix-2 Cooley–Tukey for powers of two, Bluestein's chirp-z otherwise,
//! and a 2-D transform by rows then columns. No FFT crate is in the dependency set; the metric
//! images are at most a frame, so clarity wins over the last factor of speed.

use std::f64::consts::PI;

use nalgebra::Complex;

pub(crate) type C64 = Complex<f64>;

/// An unnormalised forward DFT `X_k = Σ x_j e^{−2πi jk/n}` of one length.
pub(crate) struct Dft {
    n: usize,
    plan: DftPlan,
}

enum DftPlan {
    /// `twiddles[k] = e^{−2πik/n}`, `k < n/2`.
    Radix2 { twiddles: Vec<C64> },
    /// Chirp-z: `X_k = c_k Σ_j (x_j c_j) conj(c_{k−j})`, `c_k = e^{−iπk²/n}`, the convolution
    /// done by a radix-2 DFT of length `m ≥ 2n − 1`.
    Bluestein {
        m: usize,
        chirp: Vec<C64>,
        kernel_hat: Vec<C64>,
        twiddles: Vec<C64>,
    },
}

fn radix2_twiddles(m: usize) -> Vec<C64> {
    (0..m / 2)
        .map(|k| {
            let a = -2.0 * PI * k as f64 / m as f64;
            C64::new(a.cos(), a.sin())
        })
        .collect()
}

/// In-place iterative radix-2 forward DFT (`buf.len()` a power of two).
fn fft_radix2(buf: &mut [C64], twiddles: &[C64]) {
    let n = buf.len();
    if n <= 1 {
        return;
    }
    let bits = n.trailing_zeros();
    for i in 0..n {
        let j = i.reverse_bits() >> (usize::BITS - bits);
        if j > i {
            buf.swap(i, j);
        }
    }
    let mut len = 2;
    while len <= n {
        let step = n / len;
        let half = len / 2;
        for start in (0..n).step_by(len) {
            for j in 0..half {
                let t = buf[start + j + half] * twiddles[j * step];
                let u = buf[start + j];
                buf[start + j] = u + t;
                buf[start + j + half] = u - t;
            }
        }
        len *= 2;
    }
}

impl Dft {
    pub(crate) fn new(n: usize) -> Self {
        if n.is_power_of_two() {
            return Self {
                n,
                plan: DftPlan::Radix2 {
                    twiddles: radix2_twiddles(n),
                },
            };
        }
        let m = (2 * n - 1).next_power_of_two();
        let two_n = 2 * n as u128;
        let chirp: Vec<C64> = (0..n)
            .map(|k| {
                // k² mod 2n keeps the angle small and exact.
                let k2 = (k as u128 * k as u128) % two_n;
                let a = -PI * k2 as f64 / n as f64;
                C64::new(a.cos(), a.sin())
            })
            .collect();
        let twiddles = radix2_twiddles(m);
        let mut kernel = vec![C64::new(0.0, 0.0); m];
        kernel[0] = chirp[0].conj();
        for k in 1..n {
            kernel[k] = chirp[k].conj();
            kernel[m - k] = chirp[k].conj();
        }
        fft_radix2(&mut kernel, &twiddles);
        Self {
            n,
            plan: DftPlan::Bluestein {
                m,
                chirp,
                kernel_hat: kernel,
                twiddles,
            },
        }
    }

    /// Forward (unnormalised) DFT of `buf`, or with `inverse` the unnormalised inverse
    /// (`e^{+2πi jk/n}`, by conjugation).
    pub(crate) fn apply(&self, buf: &mut [C64], inverse: bool) {
        debug_assert_eq!(buf.len(), self.n);
        if inverse {
            buf.iter_mut().for_each(|c| *c = c.conj());
        }
        match &self.plan {
            DftPlan::Radix2 { twiddles } => fft_radix2(buf, twiddles),
            DftPlan::Bluestein {
                m,
                chirp,
                kernel_hat,
                twiddles,
            } => {
                let mut a = vec![C64::new(0.0, 0.0); *m];
                for k in 0..self.n {
                    a[k] = buf[k] * chirp[k];
                }
                fft_radix2(&mut a, twiddles);
                for (x, k) in a.iter_mut().zip(kernel_hat) {
                    *x = (*x * k).conj();
                }
                fft_radix2(&mut a, twiddles); // inverse by conjugation, scaled below
                let scale = 1.0 / *m as f64;
                for k in 0..self.n {
                    buf[k] = a[k].conj() * scale * chirp[k];
                }
            }
        }
        if inverse {
            buf.iter_mut().for_each(|c| *c = c.conj());
        }
    }
}

/// 2-D DFT of a row-major `w × h` buffer: rows, then columns (unnormalised either way).
pub(crate) fn dft2(buf: &mut [C64], w: usize, h: usize, fw: &Dft, fh: &Dft, inverse: bool) {
    for row in buf.chunks_exact_mut(w) {
        fw.apply(row, inverse);
    }
    let mut col = vec![C64::new(0.0, 0.0); h];
    for x in 0..w {
        for y in 0..h {
            col[y] = buf[y * w + x];
        }
        fh.apply(&mut col, inverse);
        for y in 0..h {
            buf[y * w + x] = col[y];
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn dft_matches_the_direct_sum_for_odd_even_and_prime_lengths() {
        for n in [1usize, 2, 6, 7, 8, 12, 61, 64, 97] {
            let x: Vec<C64> = (0..n)
                .map(|j| C64::new((j as f64 * 0.7).sin(), (j as f64 * 1.3).cos()))
                .collect();
            let mut fast = x.clone();
            let dft = Dft::new(n);
            dft.apply(&mut fast, false);
            for (k, got) in fast.iter().enumerate() {
                let want: C64 = x
                    .iter()
                    .enumerate()
                    .map(|(j, &v)| {
                        let a = -2.0 * PI * ((j * k) % n) as f64 / n as f64;
                        v * C64::new(a.cos(), a.sin())
                    })
                    .sum();
                assert!(
                    (got - want).norm() < 1e-12 * n as f64,
                    "n = {n}, k = {k}: {got} vs {want}"
                );
            }
            dft.apply(&mut fast, true);
            for (a, b) in fast.iter().zip(&x) {
                assert!(
                    (a / n as f64 - b).norm() < 1e-13 * n as f64,
                    "n = {n} round trip"
                );
            }
        }
    }
}
