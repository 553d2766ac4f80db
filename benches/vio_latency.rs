//! Per-frame latency of the monocular VIO (`slam::vio::Vio::push_frame`: frontend + backend) on
//! rendered 1024×1024 VIS frames of the `15m-range` scenario, with the scenario's noisy IMU, on
//! one core (a rayon pool of 1) — issue #6's goal: median ≤ 30 ms with ~300 tracked features.
//!
//! Setup (untimed): the scenario's truth, [`BENCH_FRAMES`] VIS frames rendered as `vistir render`
//! renders them, each conditioned as `vistir vio --modality vis` conditions it (threshold mask,
//! masking, CLAHE). Then:
//!
//! * One explicit pass over the frames prints the distribution of the per-frame latency
//!   (median, p90, p99, max) of the frames after the window has filled ([`WARMUP`] keyframes,
//!   the smoother's 25-keyframe lag), split into the frontend alone (`Frontend::process` on
//!   the same frames in a second pass) and the whole `push_frame`, with the tracks per frame.
//! * criterion's `push_frame_1thread`: one iteration is one frame pushed into a VIO whose
//!   window is full; when the frames run out the VIO is rebuilt and warmed (untimed).
//!
//! Run with `cargo bench --bench vio_latency`. With `VISTIR_BENCH_IMAGES=DIR` the frames are read
//! from a `vistir render --scenario 15m-range` output (`DIR/vis/NNNNNN.png`, the same images)
//! instead of rendered: quicker under a profiler such as `valgrind --tool=callgrind
//! --toggle-collect='vistir::slam::vio::Vio::push_frame*'`.
//!
//! Measured 2026-12-14 on the 2-core machine with no other job (load ≈ 1.5), frames from
//! `VISTIR_BENCH_IMAGES`; 192–238 tracks (median 214) carried into each timed frame, topped up
//! to the 300-feature budget. Seven passes, then main at 1213ef2 (before this stop's backend
//! work) interleaved with three of them:
//!
//! | | median of each pass | p90 | criterion mean |
//! |---|---|---|---|
//! | `push_frame`, frontend + backend | 23.4, 23.4, 24.0, 25.7, 28.9, 31.2, 32.0 ms | 37–55 ms | 27.3, 27.6, 30.4, 35.2 ms |
//! | frontend alone | 7.8–12.1 ms | 8.3–13.7 ms | |
//! | main at 1213ef2, `push_frame` | 49.2, 50.8 ms | 61–62 ms | |
//!
//! The spread between passes is the host's: the frontend alone, whose work is the same in
//! every pass, moves by the same 50 %. Mean thread CPU time per frame over a pass: 28.2–36.4 ms.
//! valgrind's instruction count over the 48 frames' `push_frame`s: 11.9 G against 20.9 G at
//! 1213ef2 (−43 %): 2 LM steps per keyframe instead of up to 5 (Kimera's `numOptimize`), the
//! linearisation into reused buffers, `H` assembled by slice loops with the dense prior's Gram
//! matrix formed once, the Schur update one vectorisable pass per run of consecutive
//! keyframes, landmarks eliminated block by block in the marginalisation with faer's
//! eigensolver, and GFTT's selection scans under AVX2.
//!
//! Issue #6 asks a median ≤ 30 ms: met in 5 of 7 passes, 31–32 ms in the other two. Before this
//! bench's first run the backend kept gtsam's landmark rule and its sparse solve: 1171 ms median
//! per frame, frontend 16 ms.
//!
//! The allocator: since 2026-12-23 the bench uses mimalloc, as the `vistir` binary does (until
//! then it ran on the system allocator, so it timed slower allocation than the CLI has). Three
//! interleaved runs of each that day (AMD EPYC, 2 cores, load ≈ 1.8, rendered frames):
//!
//! | | `push_frame` median | p90 | thread CPU time, mean | frontend alone, median |
//! |---|---|---|---|---|
//! | system allocator | 29.1, 36.8, 27.0 ms | 45.5, 53.6, 36.2 ms | 32.5, 36.2, 29.6 ms | 9.1, 9.3, 9.8 ms |
//! | mimalloc | 24.5, 24.8, 24.0 ms | 33.8, 38.8, 36.3 ms | 26.9, 27.3, 26.4 ms | 8.7, 8.9, 8.5 ms |
//!
//! criterion's mean per `push_frame` was 28.2–29.7 ms under both.

use std::time::{Duration, Instant};

use criterion::{Criterion, criterion_group, criterion_main};
use vistir::fusion::pipeline::PreprocessParams;
use vistir::imgproc::clahe::clahe_u8;
use vistir::imgproc::mask::{apply_mask, target_mask};
use vistir::imgproc::{Gray, GrayU8};
use vistir::imu::{ImuSample, ImuSimulator};
use vistir::io::image::read_gray_u8;
use vistir::render::cloudsat;
use vistir::render::pipeline::{Bands, ScenarioRenderer};
use vistir::scenario::{Scenario, generate_truth};
use vistir::slam::frontend::{Frontend, gyro_rotation};
use vistir::slam::preintegration::PreintegrationParams;
use vistir::slam::synthetic::initial_from_truth;
use vistir::slam::vio::{Vio, VioParams};

/// The allocator the `vistir` binary uses (see `src/main.rs`), so that the bench times what
/// `vistir vio` runs.
#[global_allocator]
static ALLOCATOR: mimalloc::MiMalloc = mimalloc::MiMalloc;

/// Frames rendered (10 s apart, every one a keyframe at the scenarios' 0.1 Hz) when
/// benchmarking; `cargo test --all-targets` runs the bench once as a test, on [`TEST_FRAMES`].
const BENCH_FRAMES: usize = 48;
const TEST_FRAMES: usize = WARMUP + 2;
/// Frames pushed before timing starts: the smoother's window (25 keyframes) fills.
const WARMUP: usize = 26;

struct Sequence {
    params: VioParams,
    initial: vistir::slam::vio::VioInitial,
    intrinsics: vistir::camera::Intrinsics,
    /// (t, conditioned image, mask, IMU samples since the previous frame).
    frames: Vec<(f64, GrayU8, GrayU8, Vec<ImuSample>)>,
}

fn sequence(n_frames: usize) -> Sequence {
    let scenario = Scenario::resolve("15m-range").expect("built-in scenario");
    let truth = generate_truth(&scenario, |_| {}).expect("truth");
    let imu = ImuSimulator::new(
        scenario.imu.clone(),
        scenario.timing.imu_rate_hz,
        scenario.seeds.imu,
    )
    .measure_all(&truth.imu());
    let per = truth.imu_per_frame;
    let images = std::env::var_os("VISTIR_BENCH_IMAGES").map(std::path::PathBuf::from);
    let renderer = images
        .is_none()
        .then(|| ScenarioRenderer::new(&scenario, &truth, cloudsat()).expect("renderer"));
    let pre = PreprocessParams::default();
    let frames = (0..n_frames)
        .map(|k| {
            let vis = match &images {
                Some(dir) => {
                    let path = dir.join("vis").join(format!("{k:06}.png"));
                    read_gray_u8(&path).unwrap_or_else(|e| panic!("{}: {e:#}", path.display()))
                }
                None => {
                    let renderer = renderer.as_ref().expect("a renderer without images");
                    let raw = renderer.render(k, Bands::Vis).expect("render");
                    raw.vis.expect("VIS band").sensor.image
                }
            };
            let mask = target_mask(&vis, &pre.mask).expect("mask");
            let mut masked = Gray::new(0, 0);
            apply_mask(&vis, &mask, &mut masked).expect("apply mask");
            let mut img = Gray::new(0, 0);
            clahe_u8(&masked, &pre.clahe, &mut img).expect("clahe");
            let samples = if k == 0 {
                imu[..=0].to_vec()
            } else {
                imu[(k - 1) * per + 1..=k * per].to_vec()
            };
            (truth.frames[k].t, img, mask, samples)
        })
        .collect();
    let params = VioParams {
        preintegration: PreintegrationParams::from_imu_noise(
            &scenario.imu,
            scenario.timing.imu_rate_hz,
            vistir::frames::Vector3::zeros(),
        )
        .expect("IMU params"),
        ..VioParams::default()
    };
    Sequence {
        params,
        initial: initial_from_truth(&truth.frames[0]),
        intrinsics: scenario.cameras.vis.intrinsics(),
        frames,
    }
}

impl Sequence {
    fn vio(&self) -> Vio {
        Vio::new(self.params.clone(), self.intrinsics, self.initial).expect("vio")
    }

    fn push(&self, vio: &mut Vio, k: usize) -> usize {
        let (t, img, mask, imu) = &self.frames[k];
        vio.push_frame(*t, img, Some(mask), imu)
            .expect("push_frame")
            .n_inliers
    }
}

/// The calling thread's time on a CPU so far, ms (the first field of its schedstat): the
/// latency without the time other jobs on the shared machine take the core away (they still
/// share its caches).
fn thread_cpu_ms() -> f64 {
    std::fs::read_to_string("/proc/thread-self/schedstat")
        .ok()
        .and_then(|s| s.split_whitespace().next()?.parse::<u64>().ok())
        .map_or(f64::NAN, |ns| ns as f64 * 1e-6)
}

/// The mean of per-frame thread CPU times: this machine's schedstat advances in 4 ms scheduler
/// ticks, so single frames are too coarse for a distribution, but their mean over a pass is not.
fn mean_cpu(name: &str, ms: &[f64]) {
    println!(
        "{name}, CPU time: mean {:.2} ms over {} frames",
        ms.iter().sum::<f64>() / ms.len() as f64,
        ms.len()
    );
}

fn quantile(sorted: &[f64], q: f64) -> f64 {
    sorted[((sorted.len() - 1) as f64 * q).round() as usize]
}

fn summary(name: &str, mut ms: Vec<f64>) {
    ms.sort_by(f64::total_cmp);
    println!(
        "{name}: {} frames, median {:.2} ms, p90 {:.2}, p99 {:.2}, max {:.2}, min {:.2}",
        ms.len(),
        quantile(&ms, 0.5),
        quantile(&ms, 0.9),
        quantile(&ms, 0.99),
        ms[ms.len() - 1],
        ms[0]
    );
}

fn vio_latency(c: &mut Criterion) {
    let benchmarking = std::env::args().any(|a| a == "--bench");
    let n_frames = if benchmarking {
        BENCH_FRAMES
    } else {
        TEST_FRAMES
    };
    let seq = sequence(n_frames);
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build()
        .expect("pool");

    // The distribution over one pass, and the frontend alone on the same frames.
    pool.install(|| {
        let mut vio = seq.vio();
        let mut total = Vec::new();
        let mut total_cpu = Vec::new();
        let mut tracks = Vec::new();
        for k in 0..n_frames {
            let start = Instant::now();
            let cpu = thread_cpu_ms();
            let (t, img, mask, imu) = &seq.frames[k];
            let est = vio
                .push_frame(*t, img, Some(mask), imu)
                .expect("push_frame");
            if k >= WARMUP {
                total.push(start.elapsed().as_secs_f64() * 1e3);
                total_cpu.push(thread_cpu_ms() - cpu);
                tracks.push(vio.frontend_stats().map_or(0, |s| s.tracks_in));
                assert!(est.tracking_ok, "frame {k} lost tracking");
            }
        }
        let mut front = Frontend::new(
            seq.params.frontend.clone(),
            seq.intrinsics,
            seq.frames[0].1.size(),
        )
        .expect("frontend");
        let mut front_ms = Vec::new();
        let mut front_cpu = Vec::new();
        let mut all_imu: Vec<ImuSample> = Vec::new();
        for k in 0..n_frames {
            let (t, img, mask, imu) = &seq.frames[k];
            all_imu.extend(imu.iter().copied());
            let rot = (k > 0).then(|| {
                gyro_rotation(
                    &all_imu,
                    seq.frames[k - 1].0,
                    *t,
                    &nalgebra::Vector3::zeros(),
                )
                .expect("gyro")
            });
            let start = Instant::now();
            let cpu = thread_cpu_ms();
            front.process(*t, img, Some(mask), rot).expect("process");
            if k >= WARMUP {
                front_ms.push(start.elapsed().as_secs_f64() * 1e3);
                front_cpu.push(thread_cpu_ms() - cpu);
            }
        }
        summary("push_frame (frontend + backend), 1 thread, wall", total);
        mean_cpu("push_frame (frontend + backend), 1 thread", &total_cpu);
        summary("frontend alone, 1 thread, wall", front_ms);
        mean_cpu("frontend alone, 1 thread", &front_cpu);
        tracks.sort_unstable();
        println!(
            "tracks carried into each timed frame: median {}, min {}, max {}",
            tracks[tracks.len() / 2],
            tracks[0],
            tracks[tracks.len() - 1]
        );
    });

    let mut group = c.benchmark_group("vio_15m_range_vis_1024");
    group.sample_size(20);
    let mut vio = seq.vio();
    let mut next = n_frames;
    group.bench_function("push_frame_1thread", |b| {
        b.iter_custom(|iters| {
            let mut spent = Duration::ZERO;
            for _ in 0..iters {
                if next == n_frames {
                    vio = seq.vio();
                    for k in 0..WARMUP {
                        pool.install(|| seq.push(&mut vio, k));
                    }
                    next = WARMUP;
                }
                let start = Instant::now();
                std::hint::black_box(pool.install(|| seq.push(&mut vio, next)));
                spent += start.elapsed();
                next += 1;
            }
            spent
        })
    });
    group.finish();
}

criterion_group!(benches, vio_latency);
criterion_main!(benches);
