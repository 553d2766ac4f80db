//! GFTT and pyramidal KLT on a 1024×1024 8-bit image of Gaussian-blurred uniform noise (ChaCha8
//! seed 2024, `benches/common::blurred_noise`), Kimera-VIO's parameters: GFTT 300 corners,
//! quality 0.001, min distance 20, block 3, then cornerSubPix (half-window 10, 40 iterations,
//! ε 0.001); KLT of those 300 corners into a copy shifted by (2.5, 1.5) px (vistir's bilinear
//! warp), window 24, maxLevel 4, 30 iterations, ε 0.1. vistir with a 1- and a 2-thread rayon pool
//! (its KLT time includes building both pyramids, as OpenCV's call does) and, with
//! `--features oracle-opencv`, OpenCV 4.6 on the same images in the same process with 1 and 2
//! threads.
//!
//! Run with `cargo bench --features oracle-opencv --bench klt`. On a loaded machine, set
//! `VISTIR_BENCH_CPU_TIME=1` to time by the process's CPU time (the sum over its threads, read
//! from `/proc/self/task/*/schedstat`) instead of the wall clock: a fair measure of the
//! single-thread variants that time spent waiting for a core does not inflate (the 2-thread
//! variants then report total work, not latency).
//!
//! `vistir_*_reuse_buffers` is a tracker fed frame after frame: both pyramids rebuilt into the
//! storage of the last call (`Pyramid::rebuild`), so nothing large is allocated; OpenCV's
//! `opencv_*_reuse_buffers` likewise builds both pyramids with `buildOpticalFlowPyramid` into
//! vectors kept from the last call (it reuses a level's `Mat` of the same size), and
//! `_reuse_buffers_derivs` keeps the first pyramid's derivatives too (see the comment there).
//! `_reuse_prev` keeps only the previous frame's pyramid, as Kimera does, built untimed.
//!
//! Measured (2026-12-13, 2-core Xeon shared with other jobs; load average 4.3–8.5; median over
//! repeated runs of criterion's mean estimate, vistir / OpenCV 4.6, the ratio's spread over the
//! runs in brackets):
//!
//! | bench | CPU time, 1 thread | CPU time, 2 threads (total) | wall, 1 thread | wall, 2 threads |
//! |---|---|---|---|---|
//! | KLT, both pyramids (5 / 3 CPU runs, 3 / 2 wall) | 3.18 / 5.28 ms, 0.65× [0.43–0.69] | 3.73 / 5.37 ms, 0.69× [0.61–0.74] | 5.0 / 11.0 ms, 0.46× [0.44–0.56] | 5.5 / 11.0 ms, 0.50× [0.42–0.58] |
//! | KLT, previous pyramid kept (3 / 2 runs) | 2.90 / 5.16 ms, 0.63× [0.56–0.73] | 3.03 / 5.25 ms, 0.58× [0.43–0.64] | 4.8 / 8.0 ms, 0.60× [0.52–0.67] | 4.4 / 8.5 ms, 0.51× [0.51–0.52] |
//! | KLT, all storage kept, OpenCV without kept derivatives (2 / 1 runs) | 4.04 / 5.28 ms, 0.77× [0.63–0.92] | 3.54 / 6.15 ms, 0.58× [0.55–0.61] | 3.0 / 7.7 ms, 0.39× | 4.6 / 7.6 ms, 0.60× |
//! | KLT, all storage kept, OpenCV with kept derivatives (2 / 1 runs) | 4.04 / 5.80 ms, 0.70× [0.69–0.71] | 3.54 / 6.15 ms, 0.58× [0.55–0.60] | 3.0 / 5.6 ms, 0.54× | 4.6 / 5.2 ms, 0.88× |
//! | GFTT + cornerSubPix (earlier session, load ~10) | 40.6 / 55.5 ms (0.73×) | 41.0 / 55.1 ms (0.74×) | 89 / 329 ms | 85 / 345 ms |
//!
//! vistir's KLT parts (CPU, 1 thread, 3 runs): tracking 2.19 ms [2.15–3.85]; both pyramids with
//! every level of the first differentiated 1.83 ms [1.43–2.14] (the tracker itself no longer
//! differentiates the full-resolution level, see `src/features/klt.rs`). The same session's runs
//! of the code before this round: the full call 0.77× [0.71–0.84] (4.03 / 5.24 ms), tracking
//! 2.75 ms. Storage reuse did not measurably change vistir's time here: the allocator hands
//! back the blocks just freed, so a fresh build takes no page faults in the steady state
//! (`perf stat -e page-faults` counts the same ~12 000 for 1 s and 6 s of benchmarking), and
//! what the runs scatter by (±15–30 % between runs of one function) is the machine's load,
//! which also hits OpenCV: its worst run is what drove the low end of the ratios. Before the
//! first speed work (main, wall clock on a quieter machine): GFTT 54 vs 34 ms (1.6×), KLT 16.7
//! vs 3.9 ms (4.3×).

mod common;

use common::blurred_noise;
use criterion::measurement::{Measurement, ValueFormatter};
use criterion::{BatchSize, Criterion, Throughput, criterion_group, criterion_main};
use nalgebra::Matrix3;
use vistir::features::gftt::{GfttParams, gftt};
use vistir::features::klt::{KltParams, track};
use vistir::features::pyramid::{Pyramid, PyramidParams};
use vistir::imgproc::warp::{Interpolation, warp_perspective_u8};

const SIDE: usize = 1024;

/// Wall-clock or process CPU time in nanoseconds (see the module documentation).
struct Clock {
    cpu: bool,
}

impl Clock {
    fn from_env() -> Clock {
        Clock {
            cpu: std::env::var_os("VISTIR_BENCH_CPU_TIME").is_some_and(|v| v == "1"),
        }
    }

    fn now_ns(&self) -> u64 {
        if !self.cpu {
            static T0: std::sync::OnceLock<std::time::Instant> = std::sync::OnceLock::new();
            return T0.get_or_init(std::time::Instant::now).elapsed().as_nanos() as u64;
        }
        // The first field of each thread's schedstat is its time on a CPU (ns).
        std::fs::read_dir("/proc/self/task")
            .expect("/proc/self/task")
            .filter_map(|e| std::fs::read_to_string(e.ok()?.path().join("schedstat")).ok())
            .filter_map(|s| s.split_whitespace().next()?.parse::<u64>().ok())
            .sum()
    }
}

impl Measurement for Clock {
    type Intermediate = u64;
    type Value = u64;
    fn start(&self) -> u64 {
        self.now_ns()
    }
    fn end(&self, start: u64) -> u64 {
        self.now_ns().saturating_sub(start)
    }
    fn add(&self, a: &u64, b: &u64) -> u64 {
        a + b
    }
    fn zero(&self) -> u64 {
        0
    }
    fn to_f64(&self, v: &u64) -> f64 {
        *v as f64
    }
    fn formatter(&self) -> &dyn ValueFormatter {
        &NsFormatter
    }
}

/// Nanoseconds shown as ns … s, as criterion's wall-clock formatter does.
struct NsFormatter;

impl ValueFormatter for NsFormatter {
    fn scale_values(&self, typical: f64, values: &mut [f64]) -> &'static str {
        let (factor, unit) = match typical {
            t if t < 1e3 => (1.0, "ns"),
            t if t < 1e6 => (1e-3, "µs"),
            t if t < 1e9 => (1e-6, "ms"),
            _ => (1e-9, "s"),
        };
        values.iter_mut().for_each(|v| *v *= factor);
        unit
    }
    fn scale_throughputs(&self, _: f64, _: &Throughput, _: &mut [f64]) -> &'static str {
        "elements/s"
    }
    fn scale_for_machines(&self, _: &mut [f64]) -> &'static str {
        "ns"
    }
}

fn klt(c: &mut Criterion<Clock>) {
    let a = blurred_noise(SIDE, SIDE, 2024);
    let shift = Matrix3::new(1.0, 0.0, 2.5, 0.0, 1.0, 1.5, 0.0, 0.0, 1.0);
    let b = warp_perspective_u8(&a, &shift, SIDE, SIDE, Interpolation::Linear, 0).expect("warp");
    let gp = GfttParams::default();
    let kp = KltParams::default();
    let pp = PyramidParams::default();
    let corners = gftt(&a, None, &gp).expect("gftt");
    assert_eq!(corners.len(), 300);
    let pts: Vec<[f32; 2]> = corners.iter().map(|k| [k.x, k.y]).collect();
    let pools: Vec<(usize, rayon::ThreadPool)> = [1, 2]
        .into_iter()
        .map(|n| {
            let pool = rayon::ThreadPoolBuilder::new()
                .num_threads(n)
                .build()
                .expect("pool");
            (n, pool)
        })
        .collect();

    let mut group = c.benchmark_group("gftt_1024x1024_300_subpix");
    group.sample_size(20);
    for (n, pool) in &pools {
        group.bench_function(format!("vistir_{n}thread"), |bch| {
            bch.iter(|| pool.install(|| gftt(&a, None, &gp).expect("gftt")))
        });
    }
    #[cfg(feature = "oracle-opencv")]
    {
        use opencv::core::{
            Mat, Point2f, Size, TermCriteria, TermCriteria_Type, Vector, set_num_threads,
        };
        let cv_a = Mat::new_rows_cols_with_data(SIDE as i32, SIDE as i32, a.data()).expect("Mat");
        let crit = TermCriteria::new(
            TermCriteria_Type::EPS as i32 + TermCriteria_Type::COUNT as i32,
            40,
            0.001,
        )
        .expect("criteria");
        for threads in [1, 2] {
            set_num_threads(threads).expect("set_num_threads");
            group.bench_function(format!("opencv_{threads}thread"), |bch| {
                bch.iter(|| {
                    let mut corners = Vector::<Point2f>::new();
                    opencv::imgproc::good_features_to_track(
                        &cv_a,
                        &mut corners,
                        300,
                        0.001,
                        20.0,
                        &Mat::default(),
                        3,
                        false,
                        0.04,
                    )
                    .expect("GFTT");
                    opencv::imgproc::corner_sub_pix(
                        &cv_a,
                        &mut corners,
                        Size::new(10, 10),
                        Size::new(-1, -1),
                        crit,
                    )
                    .expect("cornerSubPix");
                    corners
                })
            });
        }
    }
    group.finish();

    let mut group = c.benchmark_group("klt_1024x1024_300pts_win24_maxlevel4");
    group.sample_size(20);
    for (n, pool) in &pools {
        group.bench_function(format!("vistir_{n}thread"), |bch| {
            bch.iter(|| {
                pool.install(|| {
                    let pa = Pyramid::build(&a, &pp).expect("pyramid");
                    let pb = Pyramid::build(&b, &pp).expect("pyramid");
                    track(&pa, &pb, &pts, None, &kp).expect("track")
                })
            })
        });
    }
    // Kimera's use: the previous frame's pyramid is kept from the last call, so a frame costs
    // the new image's pyramid, the previous one's derivatives (computed on first use) and the
    // tracking; the setup builds the previous pyramid untimed.
    for (n, pool) in &pools {
        group.bench_function(format!("vistir_{n}thread_reuse_prev"), |bch| {
            bch.iter_batched(
                || Pyramid::build(&a, &pp).expect("pyramid"),
                |pa| {
                    pool.install(|| {
                        let pb = Pyramid::build(&b, &pp).expect("pyramid");
                        let t = track(&pa, &pb, &pts, None, &kp).expect("track");
                        (pa, pb, t)
                    })
                },
                BatchSize::PerIteration,
            )
        });
    }
    // A tracker fed frame after frame: both pyramids rebuilt in storage kept from the last call
    // (`Pyramid::rebuild`, derivatives included), so nothing is allocated in the steady state;
    // both pyramids and the derivatives are still computed in the timed part.
    for (n, pool) in &pools {
        let mut pa = Pyramid::build(&a, &pp).expect("pyramid");
        let mut pb = Pyramid::build(&b, &pp).expect("pyramid");
        group.bench_function(format!("vistir_{n}thread_reuse_buffers"), |bch| {
            bch.iter(|| {
                pool.install(|| {
                    pa.rebuild(&a, &pp).expect("pyramid");
                    pb.rebuild(&b, &pp).expect("pyramid");
                    track(&pa, &pb, &pts, None, &kp).expect("track")
                })
            })
        });
    }
    // The parts: building both pyramids (with every level of the first one differentiated, as
    // `Level::deriv` does it), and tracking alone.
    let (_, pool1) = &pools[0];
    group.bench_function("vistir_1thread_pyramids_only", |bch| {
        bch.iter(|| {
            pool1.install(|| {
                let pa = Pyramid::build(&a, &pp).expect("pyramid");
                let pb = Pyramid::build(&b, &pp).expect("pyramid");
                pa.levels().iter().for_each(|l| {
                    l.deriv();
                });
                (pa, pb)
            })
        })
    });
    {
        let pa = Pyramid::build(&a, &pp).expect("pyramid");
        let pb = Pyramid::build(&b, &pp).expect("pyramid");
        group.bench_function("vistir_1thread_track_only", |bch| {
            bch.iter(|| pool1.install(|| track(&pa, &pb, &pts, None, &kp).expect("track")))
        });
    }
    #[cfg(feature = "oracle-opencv")]
    {
        use opencv::core::{
            Mat, Point2f, Size, TermCriteria, TermCriteria_Type, Vector, set_num_threads,
        };
        let cv_a = Mat::new_rows_cols_with_data(SIDE as i32, SIDE as i32, a.data()).expect("Mat");
        let cv_b = Mat::new_rows_cols_with_data(SIDE as i32, SIDE as i32, b.data()).expect("Mat");
        let prev: Vector<Point2f> = pts.iter().map(|p| Point2f::new(p[0], p[1])).collect();
        let crit = TermCriteria::new(
            TermCriteria_Type::COUNT as i32 + TermCriteria_Type::EPS as i32,
            30,
            0.1,
        )
        .expect("criteria");
        // OpenCV's LK with the bench's parameters (window 24, maxLevel 4, 30 iterations,
        // ε 0.1), from images or from pyramids.
        let lk = |from: &dyn opencv::core::ToInputArray, to: &dyn opencv::core::ToInputArray| {
            let (from, to) = (
                from.input_array().expect("input"),
                to.input_array().expect("input"),
            );
            let (mut next, mut status, mut err) = (
                Vector::<Point2f>::new(),
                Vector::<u8>::new(),
                Vector::<f32>::new(),
            );
            opencv::video::calc_optical_flow_pyr_lk(
                &from,
                &to,
                &prev,
                &mut next,
                &mut status,
                &mut err,
                Size::new(24, 24),
                4,
                crit,
                0,
                1e-4,
            )
            .expect("LK");
            next
        };
        // `buildOpticalFlowPyramid` into `pyr` (storage kept when the sizes match), with or
        // without each level's derivatives.
        let build_into = |img: &opencv::boxed_ref::BoxedRef<Mat>, pyr: &mut Vector<Mat>, deriv| {
            opencv::video::build_optical_flow_pyramid(
                img,
                pyr,
                Size::new(24, 24),
                4,
                deriv,
                opencv::core::BORDER_REFLECT_101,
                opencv::core::BORDER_CONSTANT,
                true,
            )
            .expect("pyramid");
        };
        let run = || lk(&cv_a, &cv_b);
        // Same answer as vistir before timing anything.
        let pa = Pyramid::build(&a, &pp).expect("pyramid");
        let pb = Pyramid::build(&b, &pp).expect("pyramid");
        let ours = track(&pa, &pb, &pts, None, &kp).expect("track");
        let theirs = run();
        for (o, t) in ours.iter().zip(theirs.iter()) {
            assert_eq!(o.point, [t.x, t.y], "vistir and OpenCV disagree");
        }
        for threads in [1, 2] {
            set_num_threads(threads).expect("set_num_threads");
            group.bench_function(format!("opencv_{threads}thread"), |bch| bch.iter(run));
        }
        // The same reuse with OpenCV: the previous pyramid from `buildOpticalFlowPyramid`
        // (without derivatives, which `calcOpticalFlowPyrLK` then computes), the new one built in
        // the timed part.
        let build = |img: &opencv::boxed_ref::BoxedRef<Mat>| {
            let mut pyr = Vector::<Mat>::new();
            build_into(img, &mut pyr, false);
            pyr
        };
        let run_pyr = |prev_pyr: &Vector<Mat>| lk(prev_pyr, &build(&cv_b));
        let theirs = run_pyr(&build(&cv_a));
        for (o, t) in ours.iter().zip(theirs.iter()) {
            assert_eq!(o.point, [t.x, t.y], "vistir and OpenCV (pyramids) disagree");
        }
        // OpenCV given the same storage reuse where its API allows it: both pyramids built by
        // `buildOpticalFlowPyramid` into vectors kept from the last call (it re-creates a level
        // only when its size or type changes). Two ways: without derivatives
        // (`_reuse_buffers`; `calcOpticalFlowPyrLK` then differentiates each level of the first
        // into a buffer it allocates per call, its only large allocation), and with the first
        // pyramid's derivatives kept too (`_reuse_buffers_derivs`; nothing large allocated, but
        // OpenCV then differentiates every level up front, with a `copyMakeBorder` each). Only
        // the three small output vectors are allocated, as vistir's `Vec<Track>` is.
        let track_pyr = |pa: &Vector<Mat>, pb: &Vector<Mat>| lk(pa, pb);
        for (suffix, derivs) in [("", false), ("_derivs", true)] {
            let (mut cv_pa, mut cv_pb) = (Vector::<Mat>::new(), Vector::<Mat>::new());
            build_into(&cv_a, &mut cv_pa, derivs);
            build_into(&cv_b, &mut cv_pb, false);
            let theirs = track_pyr(&cv_pa, &cv_pb);
            for (o, t) in ours.iter().zip(theirs.iter()) {
                assert_eq!(
                    o.point,
                    [t.x, t.y],
                    "vistir and OpenCV (kept pyramids) disagree"
                );
            }
            for threads in [1, 2] {
                set_num_threads(threads).expect("set_num_threads");
                let name = format!("opencv_{threads}thread_reuse_buffers{suffix}");
                group.bench_function(name, |bch| {
                    bch.iter(|| {
                        build_into(&cv_a, &mut cv_pa, derivs);
                        build_into(&cv_b, &mut cv_pb, false);
                        track_pyr(&cv_pa, &cv_pb)
                    })
                });
            }
        }
        for threads in [1, 2] {
            set_num_threads(threads).expect("set_num_threads");
            group.bench_function(format!("opencv_{threads}thread_reuse_prev"), |bch| {
                bch.iter_batched(
                    || build(&cv_a),
                    |pa| {
                        let next = run_pyr(&pa);
                        (pa, next)
                    },
                    BatchSize::PerIteration,
                )
            });
        }
    }
    group.finish();
}

criterion_group! {
    name = benches;
    config = Criterion::default().with_measurement(Clock::from_env());
    targets = klt
}
criterion_main!(benches);
