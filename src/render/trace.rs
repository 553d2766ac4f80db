//! The camera side of the ray tracer: one scene (a target and its hierarchy), pinhole views,
//! jittered supersampling, and a parallel loop over bands or tiles whose result does not depend
//! on the number of threads.
//!
//! **Sampling.** Each pixel takes `samples_per_pixel` camera rays through jittered positions in
//! its footprint (a box filter of one pixel): a jittered `m × m` grid when the count is a square,
//! otherwise `n`-rooks strata. Every random number is a hash of (seed, pixel, sample,
//! dimension), so any tile may be traced by any thread in any order and the image is the same.
//! **Culling.** Rays outside the projection of the target's bounding box are not traced.
//! **Work.** With rasterised visibility each band of [`super::raster::BAND_ROWS`] rows is
//! rasterised and then shaded by one thread while its samples (stream, position, hit) are still
//! in cache; the hierarchy's path goes tile by tile ([`TILE`]). Either way a pixel's samples are
//! summed in order, so the image does not depend on the schedule.

use nalgebra::{Isometry3, Vector3};
use rayon::prelude::*;

use super::bvh::{Bvh, Ray, Tri};
use super::mesh::TargetModel;
use crate::camera::Intrinsics;
use crate::frames::{Cam, Pose, Target};
use crate::imgproc::image::GrayF32;

/// Side of the square tiles handed to threads, px.
pub const TILE: usize = 32;

/// A target ready to be traced.
#[derive(Clone, Debug)]
pub struct Scene {
    pub target: TargetModel,
    pub bvh: Bvh,
    /// Unit outward normal of each triangle.
    normals: Vec<Vector3<f64>>,
    /// Each triangle laid out for ray tests, in the mesh's order (for the shadow grids).
    tris: Vec<Tri>,
}

impl Scene {
    pub fn new(target: TargetModel) -> Self {
        let bvh = Bvh::build(&target.mesh);
        let normals = (0..target.mesh.triangles.len())
            .map(|i| target.mesh.normal(i))
            .collect();
        let tris = (0..target.mesh.triangles.len())
            .map(|i| Tri::new(&target.mesh, i))
            .collect();
        Self {
            target,
            bvh,
            normals,
            tris,
        }
    }

    pub fn normal(&self, triangle: usize) -> Vector3<f64> {
        self.normals[triangle]
    }

    /// Every triangle laid out for ray tests, in the mesh's order (for the shadow tests; the
    /// grids' queries take it from `self`).
    #[cfg(test)]
    pub(super) fn tris(&self) -> &[Tri] {
        &self.tris
    }

    /// [`Self::shadowed`], asking only the triangles `grid` (made for rays around `dir`) lists
    /// as possible blockers of the point; the same answer.
    pub fn shadowed_with(
        &self,
        grid: Option<&super::shadow::ShadowGrid>,
        point: &Vector3<f64>,
        normal: &Vector3<f64>,
        dir: &Vector3<f64>,
    ) -> bool {
        self.shadowed_aimed(grid, point, normal, || *dir)
    }

    /// [`Self::shadowed_with`] for a direction `aim` works out only when `grid` cannot rule the
    /// point lit on its own (a point above all of its cell's blockers is lit whatever the
    /// direction within the grid's cone); the same answer.
    #[inline]
    pub fn shadowed_aimed(
        &self,
        grid: Option<&super::shadow::ShadowGrid>,
        point: &Vector3<f64>,
        normal: &Vector3<f64>,
        aim: impl FnOnce() -> Vector3<f64>,
    ) -> bool {
        match grid.and_then(|g| g.query(point).map(|cell| (g, cell))) {
            Some((_, cell)) if cell.clear() => false,
            Some((g, cell)) => {
                let ray = shadow_ray(point, normal, &aim());
                LAST_BLOCKER.with(|last| {
                    // The slot of this grid (two lights take turns per sample).
                    let key = g as *const super::shadow::ShadowGrid as usize;
                    let slot = match last.iter().position(|s| s.get().0 == key) {
                        Some(k) => &last[k],
                        None => {
                            last[1].set(last[0].get());
                            last[0].set((key, u32::MAX));
                            &last[0]
                        }
                    };
                    let mut tri = slot.get().1;
                    let shadowed = cell.occluded(&ray, &self.tris, &mut tri);
                    slot.set((key, tri));
                    shadowed
                })
            }
            None => self.bvh.occluded(&shadow_ray(point, normal, &aim())),
        }
    }

    /// A [`super::shadow::ShadowGrid`] of this scene for shadow rays within `cone_radius` of
    /// `dir`.
    pub fn shadow_grid(&self, dir: &Vector3<f64>, cone_radius: f64) -> super::shadow::ShadowGrid {
        super::shadow::ShadowGrid::new(
            &self.target.mesh,
            &self.normals,
            dir,
            cone_radius,
            SHADOW_OFFSET_M,
        )
    }

    /// Whether anything of the target lies between `point` (offset off its surface along
    /// `normal`) and direction `dir` to infinity.
    pub fn shadowed(
        &self,
        point: &Vector3<f64>,
        normal: &Vector3<f64>,
        dir: &Vector3<f64>,
    ) -> bool {
        self.bvh.occluded(&shadow_ray(point, normal, dir))
    }
}

thread_local! {
    /// Per thread, the buffers of the band it rasterises and shades.
    static BAND: std::cell::RefCell<super::raster::Band> = std::cell::RefCell::default();
    /// Per thread, for the last two shadow grids asked: the triangle that stopped their last
    /// shadowed ray (tried first on the next; see [`super::shadow::CellQuery::occluded`]).
    static LAST_BLOCKER: [std::cell::Cell<(usize, u32)>; 2] =
        const { [std::cell::Cell::new((0, u32::MAX)), std::cell::Cell::new((0, u32::MAX))] };
}

/// The shadow ray from `point` (offset off its surface along `normal`) towards `dir`.
fn shadow_ray(point: &Vector3<f64>, normal: &Vector3<f64>, dir: &Vector3<f64>) -> Ray {
    let o = point + normal * SHADOW_OFFSET_M;
    Ray {
        origin: [o.x as f32, o.y as f32, o.z as f32],
        dir: [dir.x as f32, dir.y as f32, dir.z as f32],
        t_min: 0.0,
        t_max: f32::INFINITY,
    }
}

/// How far a shadow ray starts off the surface, m: above `f32` rounding at 10 m from the origin
/// (≈1 µm) with margin, below any feature of the model.
pub const SHADOW_OFFSET_M: f64 = 2e-4;

/// A pinhole camera placed in the target's frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct View {
    pub intrinsics: Intrinsics,
    pub target_from_cam: Pose<Target, Cam>,
}

/// Samples per pixel and the seed of the jitter (and of every per-sample random choice).
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Sampling {
    pub samples_per_pixel: u32,
    pub seed: u64,
}

impl Default for Sampling {
    fn default() -> Self {
        Self {
            samples_per_pixel: 1,
            seed: 0,
        }
    }
}

/// What a camera sample hit.
#[derive(Clone, Copy, Debug)]
pub struct SurfaceHit {
    pub triangle: usize,
    pub material: usize,
    pub part: usize,
    /// Target frame, m.
    pub point: Vector3<f64>,
    /// Unit outward normal, target frame.
    pub normal: Vector3<f64>,
    /// Unit vector from the point towards the camera, target frame.
    pub to_camera: Vector3<f64>,
}

/// Counter-based random numbers for one sample: a stream of uniforms in [0, 1) that depends
/// only on (seed, pixel, sample).
#[derive(Clone, Copy, Debug)]
#[repr(transparent)]
pub struct SampleRng {
    state: u64,
}

/// The golden-ratio increment of SplitMix64, [`SampleRng`]'s step.
const GOLDEN: u64 = 0x9e37_79b9_7f4a_7c15;
/// SplitMix64's finaliser's two multipliers.
const MIX: [u64; 2] = [0xbf58_476d_1ce4_e5b9, 0x94d0_49bb_1331_11eb];
/// `2⁻⁵³`: a 53-bit draw times this is a uniform number in [0, 1).
const UNIT_53: f64 = 1.0 / (1u64 << 53) as f64;

/// SplitMix64's finaliser: a bijective mixing of 64 bits, for deriving seeds.
pub fn mix64(mut z: u64) -> u64 {
    z = (z ^ (z >> 30)).wrapping_mul(MIX[0]);
    z = (z ^ (z >> 27)).wrapping_mul(MIX[1]);
    z ^ (z >> 31)
}

impl SampleRng {
    pub fn new(seed: u64, pixel: u64, sample: u64) -> Self {
        Self::from_hashes(Self::seed_hash(seed), Self::pixel_hash(pixel), sample)
    }

    /// The part of the state that depends on the seed alone.
    fn seed_hash(seed: u64) -> u64 {
        mix64(seed ^ 0x005e_ed0f_u64.rotate_left(40))
    }

    /// The part of the state that depends on the pixel alone.
    fn pixel_hash(pixel: u64) -> u64 {
        mix64(pixel.wrapping_add(1))
    }

    /// [`Self::new`] from the seed's and the pixel's hashes, computed once for many samples.
    fn from_hashes(seed_hash: u64, pixel_hash: u64, sample: u64) -> Self {
        Self {
            state: mix64(seed_hash ^ pixel_hash ^ sample.wrapping_mul(GOLDEN)),
        }
    }

    /// The next uniform number in [0, 1).
    pub fn uniform(&mut self) -> f64 {
        self.state = self.state.wrapping_add(GOLDEN);
        // Below 2⁵³, so the signed conversion (one instruction) is exact.
        ((mix64(self.state) >> 11) as i64) as f64 * UNIT_53
    }
}

/// A traced image: mean radiance per pixel and the fraction of its samples that hit the target.
#[derive(Clone, Debug, PartialEq)]
pub struct Traced {
    pub radiance: GrayF32,
    pub coverage: GrayF32,
}

/// The pixel rectangle `[x0, x1) × [y0, y1)` that can see the target, or the whole image.
fn target_rect(scene: &Scene, view: &View) -> (usize, usize, usize, usize) {
    let k = &view.intrinsics;
    let full = (0, 0, k.width as usize, k.height as usize);
    let Some((lo, hi)) = scene.target.mesh.bounds() else {
        return (0, 0, 0, 0);
    };
    let cam_from_target = view.target_from_cam.inverse().isometry();
    let (mut u0, mut v0, mut u1, mut v1) = (
        f64::INFINITY,
        f64::INFINITY,
        f64::NEG_INFINITY,
        f64::NEG_INFINITY,
    );
    for i in 0..8 {
        let p = nalgebra::Point3::new(
            if i & 1 == 0 { lo[0] } else { hi[0] } as f64,
            if i & 2 == 0 { lo[1] } else { hi[1] } as f64,
            if i & 4 == 0 { lo[2] } else { hi[2] } as f64,
        );
        let c = cam_from_target * p;
        if c.z <= 1e-6 {
            return full;
        }
        let (u, v) = k.project(&c.coords);
        u0 = u0.min(u);
        v0 = v0.min(v);
        u1 = u1.max(u);
        v1 = v1.max(v);
    }
    let clamp = |x: f64, n: u32| x.clamp(0.0, n as f64) as usize;
    // One pixel of margin each side for the jitter (±0.5 px) and rounding.
    let (x0, y0) = (
        clamp(u0.floor() - 1.0, k.width),
        clamp(v0.floor() - 1.0, k.height),
    );
    let (x1, y1) = (
        clamp(u1.ceil() + 2.0, k.width),
        clamp(v1.ceil() + 2.0, k.height),
    );
    if x0 >= x1 || y0 >= y1 {
        return (0, 0, 0, 0);
    }
    (x0, y0, x1, y1)
}

/// The per-pixel permutation of the `n`-rooks strata (Fisher–Yates on the pixel's own stream).
fn rooks(seed: u64, pixel: u64, n: u32, out: &mut [u32]) {
    for (i, r) in out.iter_mut().enumerate() {
        *r = i as u32;
    }
    let mut rng = SampleRng::new(seed, pixel, u64::MAX);
    for i in (1..n as usize).rev() {
        let j = (rng.uniform() * (i + 1) as f64) as usize;
        out.swap(i, j.min(i));
    }
}

/// Sub-pixel offset in [−½, ½)² of sample `s` of `n` (`m = round(√n)`); draws two numbers from
/// `rng`.
/// With `m² = n`, `cells[s]` is sample `s`'s cell `(s mod m, s div m)` of the `m × m` grid.
/// `scale` is `1/m` (or `1/n` for rooks) when that is a power of two, so the product is the
/// quotient exactly; otherwise the quotient is taken.
#[inline]
fn jitter(
    s: u32,
    n: u32,
    m: u32,
    rng: &mut SampleRng,
    rooks: &[u32],
    cells: &[(f64, f64)],
    scale: Option<f64>,
) -> (f64, f64) {
    let (a, b) = (rng.uniform(), rng.uniform());
    let (x, y, k) = if m * m == n {
        let (i, j) = cells[s as usize];
        (i + a, j + b, m)
    } else {
        (s as f64 + a, rooks[s as usize] as f64 + b, n)
    };
    match scale {
        Some(r) => (x * r - 0.5, y * r - 0.5),
        None => (x / k as f64 - 0.5, y / k as f64 - 0.5),
    }
}

/// The samples of one pixel at a time: its `n`-rooks permutation (when `n` is not a square) is
/// drawn once per pixel, then each sample's stream and jittered position follow from it.
pub(super) struct PixelSampler<'a> {
    sampling: &'a Sampling,
    width: usize,
    n: u32,
    /// `round(√n)`.
    m: u32,
    square: bool,
    /// The jitter's divisor's reciprocal when the divisor is a power of two (see [`jitter`]).
    scale: Option<f64>,
    rooks: Vec<u32>,
    /// Each sample's cell of the `m × m` grid (when `n` is a square).
    cells: Vec<(f64, f64)>,
    seed_hash: u64,
    pixel_hash: u64,
    pixel: u64,
    xy: (usize, usize),
}

impl<'a> PixelSampler<'a> {
    /// A sampler for an image `width` pixels wide.
    pub(super) fn new(sampling: &'a Sampling, width: usize) -> Self {
        let n = sampling.samples_per_pixel.max(1);
        let m = (n as f64).sqrt().round() as u32;
        Self {
            sampling,
            width,
            n,
            m,
            square: m * m == n,
            scale: {
                let k = if m * m == n { m } else { n };
                k.is_power_of_two().then(|| 1.0 / k as f64)
            },
            rooks: vec![0; n as usize],
            cells: (0..n).map(|s| ((s % m) as f64, (s / m) as f64)).collect(),
            seed_hash: SampleRng::seed_hash(sampling.seed),
            pixel_hash: SampleRng::pixel_hash(0),
            pixel: 0,
            xy: (0, 0),
        }
    }

    /// Moves to pixel `(x, y)`.
    #[inline]
    pub(super) fn pixel(&mut self, x: usize, y: usize) {
        self.pixel = (y * self.width + x) as u64;
        self.xy = (x, y);
        self.pixel_hash = SampleRng::pixel_hash(self.pixel);
        if !self.square {
            rooks(self.sampling.seed, self.pixel, self.n, &mut self.rooks);
        }
    }

    /// Every sample of pixels `x0..x1` of row `y` in order (samples innermost): each one's
    /// stream after its jitter and its jittered position, into the first `(x1 − x0)·n` places
    /// of `rngs`, `us` and `vs` (asserted to be there). The same as [`Self::pixel`] and
    /// [`Self::sample`] one by one, bit for bit; with `n` a square, on a CPU with AVX2, four
    /// samples at a time (`avx2::row`).
    pub(super) fn row(
        &mut self,
        (x0, x1, y): (usize, usize, usize),
        rngs: &mut [std::mem::MaybeUninit<SampleRng>],
        us: &mut [std::mem::MaybeUninit<f64>],
        vs: &mut [std::mem::MaybeUninit<f64>],
    ) {
        let total = (x1 - x0) * self.n as usize;
        assert!(
            rngs.len() >= total && us.len() >= total && vs.len() >= total,
            "room for the row's samples"
        );
        let mut done = 0;
        #[cfg(target_arch = "x86_64")]
        if self.square && std::arch::is_x86_feature_detected!("avx2") {
            // SAFETY: the CPU supports AVX2 (checked); the arrays hold `total` (asserted).
            done = unsafe { avx2::row(self, (x0, y), total, rngs, us, vs) };
        }
        // The rest one by one, from the pixel of sample `done` on.
        let n = self.n as usize;
        let mut i = done;
        for x in x0 + done / n..x1 {
            self.pixel(x, y);
            for s in (i - (x - x0) * n) as u32..self.n {
                let (rng, u, v) = self.sample(s);
                rngs[i].write(rng);
                us[i].write(u);
                vs[i].write(v);
                i += 1;
            }
        }
        assert_eq!(i, total, "every sample of the row written");
    }

    /// The random stream of sample `s` of the current pixel after its jitter, and the jittered
    /// pixel position.
    #[inline]
    pub(super) fn sample(&self, s: u32) -> (SampleRng, f64, f64) {
        let mut rng = SampleRng::from_hashes(self.seed_hash, self.pixel_hash, s as u64);
        let (du, dv) = jitter(
            s,
            self.n,
            self.m,
            &mut rng,
            &self.rooks,
            &self.cells,
            self.scale,
        );
        (rng, self.xy.0 as f64 + du, self.xy.1 as f64 + dv)
    }
}

/// [`PixelSampler::row`] four samples at a time for a square sample count: SplitMix64's
/// finaliser on four 64-bit lanes (each 64-bit product from three 32-bit ones, AVX2 having
/// no 64-bit multiply), and the 53-bit draws turned into `f64` exactly (two 32-bit halves
/// through the `2⁵²` bias, where AVX2 has no 64-bit conversion), so every lane ends with
/// the scalar code's numbers.
#[cfg(target_arch = "x86_64")]
mod avx2 {
    use std::arch::x86_64::*;
    use std::mem::MaybeUninit;

    use super::{GOLDEN, MIX, PixelSampler, SampleRng, UNIT_53};

    /// The low 64 bits of `a·c` in each lane.
    #[inline]
    #[target_feature(enable = "avx2")]
    fn mul64(a: __m256i, c: u64) -> __m256i {
        let (lo, hi) = (
            _mm256_set1_epi64x((c & 0xffff_ffff) as i64),
            _mm256_set1_epi64x((c >> 32) as i64),
        );
        let cross = _mm256_add_epi64(
            _mm256_mul_epu32(_mm256_srli_epi64::<32>(a), lo),
            _mm256_mul_epu32(a, hi),
        );
        _mm256_add_epi64(_mm256_mul_epu32(a, lo), _mm256_slli_epi64::<32>(cross))
    }

    /// [`super::mix64`] in each lane.
    #[inline]
    #[target_feature(enable = "avx2")]
    fn mix64(z: __m256i) -> __m256i {
        let z = mul64(_mm256_xor_si256(z, _mm256_srli_epi64::<30>(z)), MIX[0]);
        let z = mul64(_mm256_xor_si256(z, _mm256_srli_epi64::<27>(z)), MIX[1]);
        _mm256_xor_si256(z, _mm256_srli_epi64::<31>(z))
    }

    /// [`SampleRng::uniform`]'s number from the state already stepped: `(mix64(state) >> 11)
    /// · 2⁻⁵³`, the 53-bit integer converted as its high 21 and low 32 bits, each exact
    /// through the `2⁵²` bias, and summed exactly.
    #[inline]
    #[target_feature(enable = "avx2")]
    fn uniform(state: __m256i) -> __m256d {
        let bits = _mm256_srli_epi64::<11>(mix64(state));
        let bias = _mm256_set1_epi64x(0x4330_0000_0000_0000);
        let two52 = _mm256_set1_pd((1u64 << 52) as f64);
        let half = |x: __m256i| _mm256_sub_pd(_mm256_castsi256_pd(_mm256_or_si256(x, bias)), two52);
        let lo = half(_mm256_and_si256(bits, _mm256_set1_epi64x(0xffff_ffff)));
        let hi = half(_mm256_srli_epi64::<32>(bits));
        _mm256_mul_pd(
            _mm256_add_pd(_mm256_mul_pd(hi, _mm256_set1_pd(4_294_967_296.0)), lo),
            _mm256_set1_pd(UNIT_53),
        )
    }

    /// The row's samples from the first in groups of four; returns how many it wrote (a
    /// multiple of four: the rest is left to the caller).
    ///
    /// SAFETY (caller): the CPU supports AVX2; `sampler` has a square sample count; the three
    /// arrays hold `total` samples.
    #[target_feature(enable = "avx2")]
    pub(super) unsafe fn row(
        sampler: &PixelSampler<'_>,
        (x0, y): (usize, usize),
        total: usize,
        rngs: &mut [MaybeUninit<SampleRng>],
        us: &mut [MaybeUninit<f64>],
        vs: &mut [MaybeUninit<f64>],
    ) -> usize {
        let n = sampler.n as usize;
        let m = sampler.m as f64;
        let seed_hash = _mm256_set1_epi64x(sampler.seed_hash as i64);
        let (one, two) = (
            _mm256_set1_epi64x(GOLDEN as i64),
            _mm256_set1_epi64x(GOLDEN.wrapping_mul(2) as i64),
        );
        let half = _mm256_set1_pd(0.5);
        let first_pixel = (y * sampler.width + x0) as u64;
        let (steps, steps_pd) = (
            _mm256_set_epi64x(3, 2, 1, 0),
            _mm256_set_pd(3.0, 2.0, 1.0, 0.0),
        );
        // The pixel (from the row's first) and the sample of lane 0.
        let (mut p, mut s) = (0, 0);
        let mut i = 0;
        while i + 4 <= total {
            // Each lane's pixel index plus one, sample times GOLDEN, column, and the sample's
            // cell. At one sample per pixel the four lanes are four pixels of the row (sample
            // 0, cell (0, 0)); when four divide the samples, four samples of one pixel; else
            // they are worked out lane by lane.
            let (pixel1, sample, column, ci, cj);
            if n == 1 {
                pixel1 = _mm256_add_epi64(
                    _mm256_set1_epi64x((first_pixel + p as u64).wrapping_add(1) as i64),
                    steps,
                );
                sample = _mm256_setzero_si256();
                column = _mm256_add_pd(_mm256_set1_pd((x0 + p) as f64), steps_pd);
                let (c0, c1) = sampler.cells[0];
                (ci, cj) = (_mm256_set1_pd(c0), _mm256_set1_pd(c1));
                p += 4;
            } else if n.is_multiple_of(4) {
                pixel1 = _mm256_set1_epi64x((first_pixel + p as u64).wrapping_add(1) as i64);
                let g = |k: usize| (s + k) as u64;
                sample = _mm256_set_epi64x(
                    g(3).wrapping_mul(GOLDEN) as i64,
                    g(2).wrapping_mul(GOLDEN) as i64,
                    g(1).wrapping_mul(GOLDEN) as i64,
                    g(0).wrapping_mul(GOLDEN) as i64,
                );
                column = _mm256_set1_pd((x0 + p) as f64);
                let c = &sampler.cells[s..s + 4];
                ci = _mm256_set_pd(c[3].0, c[2].0, c[1].0, c[0].0);
                cj = _mm256_set_pd(c[3].1, c[2].1, c[1].1, c[0].1);
                s += 4;
                if s == n {
                    (p, s) = (p + 1, 0);
                }
            } else {
                let l: [(u64, u64, f64, f64, f64); 4] = std::array::from_fn(|_| {
                    let (ci, cj) = sampler.cells[s];
                    let lane = (first_pixel + p as u64, s as u64, (x0 + p) as f64, ci, cj);
                    s += 1;
                    if s == n {
                        (p, s) = (p + 1, 0);
                    }
                    lane
                });
                pixel1 = _mm256_set_epi64x(
                    l[3].0.wrapping_add(1) as i64,
                    l[2].0.wrapping_add(1) as i64,
                    l[1].0.wrapping_add(1) as i64,
                    l[0].0.wrapping_add(1) as i64,
                );
                sample = _mm256_set_epi64x(
                    l[3].1.wrapping_mul(GOLDEN) as i64,
                    l[2].1.wrapping_mul(GOLDEN) as i64,
                    l[1].1.wrapping_mul(GOLDEN) as i64,
                    l[0].1.wrapping_mul(GOLDEN) as i64,
                );
                let lane = |f: fn(&(u64, u64, f64, f64, f64)) -> f64| {
                    _mm256_set_pd(f(&l[3]), f(&l[2]), f(&l[1]), f(&l[0]))
                };
                (column, ci, cj) = (lane(|l| l.2), lane(|l| l.3), lane(|l| l.4));
            }
            let pixel_hash = mix64(pixel1);
            let state = mix64(_mm256_xor_si256(
                _mm256_xor_si256(seed_hash, pixel_hash),
                sample,
            ));
            let (a, b) = (
                uniform(_mm256_add_epi64(state, one)),
                uniform(_mm256_add_epi64(state, two)),
            );
            // The jitter as `jitter` takes it: `(cell + draw)·(1/m) − ½`, or over `m`.
            let offset = |c: __m256d, draw: __m256d| {
                let x = _mm256_add_pd(c, draw);
                let x = match sampler.scale {
                    Some(r) => _mm256_mul_pd(x, _mm256_set1_pd(r)),
                    None => _mm256_div_pd(x, _mm256_set1_pd(m)),
                };
                _mm256_sub_pd(x, half)
            };
            let u = _mm256_add_pd(column, offset(ci, a));
            let v = _mm256_add_pd(_mm256_set1_pd(y as f64), offset(cj, b));
            let rng = _mm256_add_epi64(state, two);
            // SAFETY: four places from `i`, within `total` and so within each array (as the
            // caller ensures; `PixelSampler::row` asserts it); `SampleRng` is a transparent
            // `u64`, and `MaybeUninit` has its type's layout.
            unsafe {
                _mm256_storeu_si256(rngs.as_mut_ptr().add(i) as *mut __m256i, rng);
                _mm256_storeu_pd(us.as_mut_ptr().add(i) as *mut f64, u);
                _mm256_storeu_pd(vs.as_mut_ptr().add(i) as *mut f64, v);
            }
            i += 4;
        }
        i
    }
}

/// Traces `view` with `shade(hit, rng)` giving the radiance a sample carries back. Camera-ray
/// visibility comes from [`super::raster::visibility`] (the same nearest front face as the
/// hierarchy gives, found faster), or from the hierarchy when geometry reaches behind the
/// camera; shading casts its own rays (VIS: [`Scene::shadowed_aimed`]). `shade` runs on the
/// rayon pool and must not hand work back to it (a thread's band buffers are borrowed while it
/// shades; see [`FrameSetup::trace`]).
pub fn trace<F>(scene: &Scene, view: &View, sampling: &Sampling, shade: F) -> Traced
where
    F: Fn(&SurfaceHit, &mut SampleRng) -> f32 + Sync,
{
    trace_with(scene, view, sampling, Visibility::Raster, shade)
}

/// How camera rays find their first hit.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Visibility {
    /// Rasterised visibility, falling back to the hierarchy when it cannot be used.
    Raster,
    /// One hierarchy query per camera ray.
    Bvh,
}

/// [`trace`] with a choice of visibility method (both give the same images up to ties on
/// shared edges; `tests/render_radiometry.rs` compares them).
pub fn trace_with<F>(
    scene: &Scene,
    view: &View,
    sampling: &Sampling,
    visibility: Visibility,
    shade: F,
) -> Traced
where
    F: Fn(&SurfaceHit, &mut SampleRng) -> f32 + Sync,
{
    FrameSetup::new(scene, view, sampling, visibility).trace(shade)
}

/// What a frame's camera rays need before any shading: the pixels that can see the target, the
/// camera's pose and, for rasterised visibility, the projected triangles sorted into bands. It
/// depends on the view alone, so a caller may build it while it builds its lights.
pub struct FrameSetup<'a> {
    scene: &'a Scene,
    k: Intrinsics,
    sampling: &'a Sampling,
    origin: Vector3<f64>,
    rot: nalgebra::Matrix3<f64>,
    rect: (usize, usize, usize, usize),
    raster: Option<super::raster::Rasterizer<'a>>,
}

impl<'a> FrameSetup<'a> {
    pub fn new(
        scene: &'a Scene,
        view: &View,
        sampling: &'a Sampling,
        visibility: Visibility,
    ) -> Self {
        let k = view.intrinsics;
        let iso: Isometry3<f64> = view.target_from_cam.isometry();
        let origin = iso.translation.vector;
        let rot = iso.rotation.to_rotation_matrix().into_inner();
        let rect = target_rect(scene, view);
        let (x0, y0, x1, y1) = rect;
        let raster = match visibility {
            Visibility::Raster if x1 > x0 && y1 > y0 => {
                super::raster::Rasterizer::new(scene, &k, &origin, &rot, rect, sampling)
            }
            _ => None,
        };
        Self {
            scene,
            k,
            sampling,
            origin,
            rot,
            rect,
            raster,
        }
    }

    /// Traces the frame with `shade(hit, rng)` giving the radiance a sample carries back. Each
    /// pool thread rasterises and shades its bands in buffers it keeps between frames, borrowed
    /// while `shade` runs: a `shade` that ran rayon work could make the thread take up another
    /// band meanwhile, which panics (already borrowed) rather than mixing the two.
    pub fn trace<F>(self, shade: F) -> Traced
    where
        F: Fn(&SurfaceHit, &mut SampleRng) -> f32 + Sync,
    {
        let Self {
            scene,
            k,
            sampling,
            origin,
            rot,
            rect,
            raster,
        } = self;
        let (w, h) = (k.width as usize, k.height as usize);
        let n = sampling.samples_per_pixel.max(1);
        let (x0, y0, x1, y1) = rect;
        let (mut radiance, mut coverage) =
            rayon::join(|| zeroed_image(w, h), || zeroed_image(w, h));
        let mean = PixelMean::new(n);
        // The radiance a sample carries back, given the triangle it hit, its ray's direction
        // `r = R·(dx, dy, 1)` in the target's frame (`(dx, dy)` = `((u − cx)/fx, (v − cy)/fy)` of
        // its position) with `1/|r|`, and its hit's depth along `r` (the ray distance over `|r|`).
        let sample_radiance =
            |tri: usize, r: Vector3<f64>, inv_len: f64, depth: f64, rng: &mut SampleRng| {
                let tr = &scene.target.mesh.triangles[tri];
                let surface = SurfaceHit {
                    triangle: tri,
                    material: tr.material as usize,
                    part: tr.part as usize,
                    point: origin + r * depth,
                    normal: scene.normals[tri],
                    to_camera: r * -inv_len,
                };
                shade(&surface, rng)
            };
        if let Some(raster) = raster {
            // Each band is rasterised and shaded by one thread while its samples are in cache.
            let chunk = super::raster::BAND_ROWS * w;
            radiance.data_mut()[y0 * w..y1 * w]
                .par_chunks_mut(chunk)
                .zip(coverage.data_mut()[y0 * w..y1 * w].par_chunks_mut(chunk))
                .enumerate()
                .for_each(|(b, (rad, cov))| {
                    // The thread's band buffers, kept from band to band and frame to frame (a
                    // band's samples are ≈ 0.6 MB at 1 spp: fresh each time, they cost page
                    // faults). Shading does not reach back into the pool, so the borrow is never
                    // taken twice on one thread.
                    BAND.with_borrow_mut(|band| {
                        raster.band(b, band);
                        for yy in 0..raster.band_rows(b).len() {
                            let (cols, samples) = band.row(yy);
                            let mut samples = samples.iter();
                            for x in cols {
                                let (mut sum, mut hits) = (0f64, 0u32);
                                for sample in samples.by_ref().take(n as usize) {
                                    if let Some((depth, tri)) = sample.hit_depth() {
                                        let (dx, dy) = sample.dir;
                                        let mut rng = sample.rng;
                                        sum += sample_radiance(
                                            tri as usize,
                                            rot * Vector3::new(dx, dy, 1.0),
                                            sample.inv_len,
                                            depth,
                                            &mut rng,
                                        ) as f64;
                                        hits += 1;
                                    }
                                }
                                (rad[yy * w + x], cov[yy * w + x]) = mean.of(sum, hits);
                            }
                        }
                    })
                });
            return Traced { radiance, coverage };
        }
        let tiles: Vec<(usize, usize)> = (y0..y1)
            .step_by(TILE)
            .flat_map(|ty| (x0..x1).step_by(TILE).map(move |tx| (tx, ty)))
            .collect();
        let traced: Vec<(usize, usize, Vec<f32>, Vec<f32>)> = tiles
            .par_iter()
            .map(|&(tx, ty)| {
                let (tw, th) = ((x1 - tx).min(TILE), (y1 - ty).min(TILE));
                let mut rad = vec![0f32; tw * th];
                let mut cov = vec![0f32; tw * th];
                let mut sampler = PixelSampler::new(sampling, w);
                for yy in 0..th {
                    for xx in 0..tw {
                        let (x, y) = (tx + xx, ty + yy);
                        sampler.pixel(x, y);
                        let (mut sum, mut hits) = (0f64, 0u32);
                        for s in 0..n {
                            let (mut rng, u, v) = sampler.sample(s);
                            let d_cam = Vector3::new((u - k.cx) / k.fx, (v - k.cy) / k.fy, 1.0);
                            let r = rot * d_cam;
                            let inv_len = 1.0 / d_cam.norm();
                            let d = r * inv_len;
                            let hit = scene
                                .bvh
                                .closest(&Ray {
                                    origin: [origin.x as f32, origin.y as f32, origin.z as f32],
                                    dir: [d.x as f32, d.y as f32, d.z as f32],
                                    t_min: 0.0,
                                    t_max: f32::INFINITY,
                                })
                                .map(|h| (h.t as f64, h.triangle as usize));
                            if let Some((t, tri)) = hit {
                                sum +=
                                    sample_radiance(tri, r, inv_len, t * inv_len, &mut rng) as f64;
                                hits += 1;
                            }
                        }
                        (rad[yy * tw + xx], cov[yy * tw + xx]) = mean.of(sum, hits);
                    }
                }
                (tx, ty, rad, cov)
            })
            .collect();
        for (tx, ty, rad, cov) in traced {
            let tw = (x1 - tx).min(TILE);
            for (yy, (rrow, crow)) in rad.chunks(tw).zip(cov.chunks(tw)).enumerate() {
                let start = (ty + yy) * w + tx;
                radiance.data_mut()[start..start + tw].copy_from_slice(rrow);
                coverage.data_mut()[start..start + tw].copy_from_slice(crow);
            }
        }
        Traced { radiance, coverage }
    }
}

/// A pixel's mean radiance and coverage over its `n` samples. For `n` a power of two (1 and 4,
/// the usual counts) the quotients are products by `1/n`, which are exact and so the same
/// numbers as the divisions, without a division's wait on the shading loop's path.
#[derive(Clone, Copy)]
struct PixelMean {
    n: u32,
    inv: Option<(f64, f32)>,
}

impl PixelMean {
    fn new(n: u32) -> Self {
        Self {
            n,
            inv: n
                .is_power_of_two()
                .then(|| (1.0 / n as f64, 1.0 / n as f32)),
        }
    }

    /// `(sum/n, hits/n)`.
    #[inline]
    fn of(self, sum: f64, hits: u32) -> (f32, f32) {
        match self.inv {
            Some((inv64, inv32)) => ((sum * inv64) as f32, hits as f32 * inv32),
            None => ((sum / self.n as f64) as f32, hits as f32 / self.n as f32),
        }
    }
}

/// A `w × h` image of zeros, written by the pool's threads (rayon's indexed `collect` fills
/// the vector in place, chunk by chunk). A frame's two 4-MiB images otherwise come from
/// `calloc`, which clears fresh pages with one thread's `memset`: the page faults and the
/// clearing took ≈ 8 % of a 1-spp VIS frame's CPU time, all of it on one thread (`perf`, 2
/// threads).
fn zeroed_image(w: usize, h: usize) -> GrayF32 {
    let data: Vec<f32> = rayon::iter::repeat_n(0.0, w * h).collect();
    GrayF32::from_vec(w, h, data, "traced image").expect("w × h samples")
}

impl View {
    /// A camera at `eye` (target frame) looking at `at`, with `down` (roughly) towards the
    /// image's bottom: OpenCV axes, z along the boresight, y down, x = y × z.
    pub fn look_at(
        intrinsics: Intrinsics,
        eye: Vector3<f64>,
        at: Vector3<f64>,
        down: Vector3<f64>,
    ) -> Self {
        let z = (at - eye).normalize();
        let y = (down - z * z.dot(&down)).normalize();
        let x = y.cross(&z);
        let r = nalgebra::Matrix3::from_columns(&[x, y, z]);
        let iso = Isometry3::from_parts(
            nalgebra::Translation3::from(eye),
            nalgebra::UnitQuaternion::from_matrix(&r),
        );
        Self {
            intrinsics,
            target_from_cam: Pose::from_isometry_unchecked(iso),
        }
    }
}

#[cfg(test)]
mod tests {
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    use super::{PixelMean, PixelSampler, Sampling};

    /// A row's samples from [`PixelSampler::row`] (four at a time in AVX2 for square counts)
    /// are those of [`PixelSampler::pixel`] and [`PixelSampler::sample`] one by one, bit for
    /// bit: streams and positions, for square and other counts, rows of every length from 0
    /// (so every tail after the groups of four), anywhere in images of several widths.
    #[test]
    fn a_rows_samples_are_the_samples_one_by_one() {
        // Without AVX2 the scalar row is still compared (and the vector one said untested).
        #[cfg(target_arch = "x86_64")]
        crate::render::avx2_to_test("the AVX2 row");
        let mut rng = ChaCha8Rng::seed_from_u64(11);
        let mut compared = 0;
        for n in [1, 2, 3, 4, 5, 9, 16] {
            for _ in 0..80 {
                let sampling = Sampling {
                    samples_per_pixel: n,
                    seed: rng.random(),
                };
                let width = rng.random_range(64..3000);
                let x0 = rng.random_range(0..width - 40);
                let x1 = x0 + rng.random_range(0..40);
                let y = rng.random_range(0..3000);
                let total = (x1 - x0) * n as usize;
                let mut one_by_one = PixelSampler::new(&sampling, width);
                let mut want = Vec::new();
                for x in x0..x1 {
                    one_by_one.pixel(x, y);
                    want.extend((0..n).map(|s| one_by_one.sample(s)));
                }
                let mut rngs = vec![std::mem::MaybeUninit::uninit(); total];
                let mut us = vec![std::mem::MaybeUninit::uninit(); total];
                let mut vs = vec![std::mem::MaybeUninit::uninit(); total];
                PixelSampler::new(&sampling, width).row((x0, x1, y), &mut rngs, &mut us, &mut vs);
                for (i, (r, u, v)) in want.into_iter().enumerate() {
                    // SAFETY: `row` writes every one of the row's places (it asserts so).
                    let got = unsafe {
                        (
                            rngs[i].assume_init(),
                            us[i].assume_init(),
                            vs[i].assume_init(),
                        )
                    };
                    assert!(
                        got.0.state == r.state
                            && got.1.to_bits() == u.to_bits()
                            && got.2.to_bits() == v.to_bits(),
                        "n {n}, pixel {} of {x0}..{x1}, sample {}: {got:?}, want {:?}",
                        x0 + i / n as usize,
                        i % n as usize,
                        (r, u, v)
                    );
                    compared += 1;
                }
            }
        }
        assert!(compared > 50_000, "{compared} samples compared");
    }

    /// The pixel mean must be the quotient itself, bit for bit, for every sample count: a product
    /// by `1/n` for powers of two (exact there) and the division for the others (where the
    /// product would round differently). Sums over the radiances' range and far beyond it.
    #[test]
    fn the_pixel_mean_is_the_quotient() {
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let mut compared = 0;
        for n in 1..=64u32 {
            let mean = PixelMean::new(n);
            for _ in 0..2_000 {
                let sum = rng.random_range(0.0..1.0f64) * 10f64.powi(rng.random_range(-30..30));
                let hits = rng.random_range(0..=n);
                let (radiance, coverage) = mean.of(sum, hits);
                assert_eq!(
                    (radiance.to_bits(), coverage.to_bits()),
                    (
                        ((sum / n as f64) as f32).to_bits(),
                        (hits as f32 / n as f32).to_bits()
                    ),
                    "n {n}, sum {sum:e}, hits {hits}"
                );
                compared += 1;
            }
        }
        println!("{compared} means compared");
    }
}
