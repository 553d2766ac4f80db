//! Inputs shared by the image benches.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use vistir::imgproc::GrayU8;

/// Uniform noise (ChaCha8, `seed`) blurred by [1 4 6 4 1]/16 along rows then columns (integer,
/// rounded, borders replicated): SPECS §12's "Gaussian-blurred noise" bench image.
pub fn blurred_noise(width: usize, height: usize, seed: u64) -> GrayU8 {
    const K: [u32; 5] = [1, 4, 6, 4, 1];
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let noise: Vec<u8> = (0..width * height).map(|_| rng.random()).collect();
    let blur = |get: &dyn Fn(isize) -> u8| -> u8 {
        let s: u32 = K
            .iter()
            .enumerate()
            .map(|(k, &w)| w * get(k as isize - 2) as u32)
            .sum();
        ((s + 8) / 16) as u8
    };
    let clamp = |i: isize, n: usize| i.clamp(0, n as isize - 1) as usize;
    let rows = GrayU8::from_fn(width, height, |x, y| {
        blur(&|d| noise[y * width + clamp(x as isize + d, width)])
    });
    GrayU8::from_fn(width, height, |x, y| {
        blur(&|d| rows.get(x, clamp(y as isize + d, height)))
    })
}
