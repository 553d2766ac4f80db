//! Rendering one frame of `15m-range` (frame 0, sunlit, 15 m) with the CloudSat-like target:
//! VIS 1024² and TIR 640×512 at 1 and 4 samples per pixel with shadow rays, radiance only (the
//! sensors have their own bench rows), on the machine's threads (2 here). Also the sensors, and
//! the thermal model over the whole scenario.
//!
//! Run with `cargo bench --bench render`; `ci/bench-report` runs Blender 3.4 Cycles on the same
//! job (same mesh, camera, Sun, resolution and samples, direct light only) and writes the ratio.
//! The goal: ≥ 10 VIS frames/s at 1 spp, and ≥ 20× Cycles.
//!
//! Measured 2026-12-13 on the 2-core machine shared with other jobs, Cycles 3.4.1 on the same
//! jobs right after the bench, in one run (medians; Cycles' three renders each):
//!
//! | VIS 1024², shadow rays | this bench | Cycles | Cycles / this |
//! |---|---|---|---|
//! | 1 spp, load 2.9–4.1, 9ddbb56, 3 runs | 28.8 / 47.9 / 49.1 ms | 391 ms | 13.6 / 8.2 / 8.0× |
//! | 4 spp, load 2.9–4.1, 9ddbb56, 3 runs | 107 / 132 / 130 ms | 1470 ms | 13.8 / 11.2 / 11.3× |
//! | 1 spp, same run, 1876a5a, between | 41.7 / 56.9 / 42.8 ms | 391 ms | 9.4 / 6.9 / 9.1× |
//! | 4 spp, same run, 1876a5a, between | 131 / 131 / 115 ms | 1470 ms | 11.2 / 11.2 / 12.7× |
//! | 1 spp, load ≈ 3.7, at 1876a5a | 42.1 ms | 460 ms | 10.9× |
//! | 4 spp, load ≈ 3.7, at 1876a5a | 121 ms | 1345 ms | 11.1× |
//! | 1 spp, load ≈ 3 | 42.8 ms | 374 ms | 8.7× |
//! | 4 spp, load ≈ 3 | 124 ms | 1316 ms | 10.6× |
//! | 1 spp, load ≈ 3.7 | 48.1 ms | 351 ms | 7.3× |
//! | 4 spp, load ≈ 3.7 | 135 ms | 1539 ms | 11.4× |
//! | 1 spp, load ≈ 4 | 54.1 ms | 476 ms | 8.8× |
//! | 4 spp, load ≈ 4 | 135 ms | 1624 ms | 12.0× |
//!
//! At 9ddbb56 (edge functions as `a·u + b·v + c`, the depth test without a square root, exact
//! products for divisions by powers of two; images bit-identical) a frame at 1 spp takes 315 M
//! instructions against 326 M at 1876a5a (valgrind, single thread, −3.4 %); on the shared machine
//! the wall times of the two commits overlap (the first runs above came at a moment of load ≈ 2.9).
//! Earlier rows are of the commits before 1876a5a (within a millisecond or two of it). Before these
//! changes (main at 1213ef2) the table read 34.0 / 116 ms against Cycles' 331 / 1236 ms at load ≈
//! 2.5 (9.7× / 10.7×). Before and after timed in one run by a harness rendering the same frame (2
//! threads, mean wall of 3 × 20 frames at 1 spp, 3 × 6 at 4 spp), with 1876a5a at load ≈ 3.7: 1 spp
//! 75.4 → 42.9 ms, 4 spp 180 → 110 ms; single-thread CPU at 1 spp 58.7 → 37.7 ms (earlier commits
//! at load ≈ 3: 66.1 → 43.3 ms and 189 → 135 ms; at load ≈ 4: 80.5 → 54.3 ms and 213 → 153 ms). The
//! images are bit-identical to before. At these loads the other jobs hold about one core, so the
//! wall time is close to the CPU time; the ratio moves with them (one run at load ≈ 4 gave 118 ms
//! against Cycles' 1887 ms at 4 spp, 16×). The 20× goal is not met (the best run, 13.8× at 4 spp,
//! came at load ≈ 2.9).

use criterion::{Criterion, criterion_group, criterion_main};

/// The allocator the `vistir` binary uses (see `src/main.rs`), so that the bench times what the
/// command line runs.
#[global_allocator]
static ALLOCATOR: mimalloc::MiMalloc = mimalloc::MiMalloc;
use vistir::render::cloudsat;
use vistir::render::cycles::{CyclesJob, cycles_job};
use vistir::render::frame::{camera_views, earth_light, vis_light};
use vistir::render::pipeline::{Bands, ScenarioRenderer};
use vistir::render::trace::{Sampling, Scene};
use vistir::render::vis::render_vis;
use vistir::scenario::{Scenario, generate_truth};

fn render(c: &mut Criterion) {
    let mut s = Scenario::builtin("15m-range").unwrap();
    let truth = generate_truth(&s, |_| {}).unwrap();
    let scene = Scene::new(cloudsat());
    let frame = &truth.frames[0];
    let (vis_view, _) = camera_views(&s, frame);
    let earth = vistir::render::earth::EarthParams::default();
    let light = vis_light(&s, frame, &earth, earth_light(&s, frame, &earth).as_ref());
    write_cycles_jobs(&scene, &vis_view, frame.sun_target.raw().normalize());
    let mut group = c.benchmark_group("render");
    group.sample_size(10);
    for spp in [1u32, 4] {
        group.bench_function(format!("vis-1024-spp{spp}"), |b| {
            b.iter(|| {
                render_vis(
                    &scene,
                    &vis_view,
                    &light,
                    &Sampling {
                        samples_per_pixel: spp,
                        seed: 1,
                    },
                )
            })
        });
    }
    for spp in [1u32, 4] {
        s.render.samples_per_pixel = spp;
        let r = ScenarioRenderer::new(&s, &truth, cloudsat()).unwrap();
        group.bench_function(format!("tir-640x512-spp{spp}-with-sensor"), |b| {
            b.iter(|| r.render(0, Bands::Tir).unwrap())
        });
        if spp == 1 {
            group.bench_function("vis+tir-frame-spp1-with-sensors", |b| {
                b.iter(|| r.render(0, Bands::Both).unwrap())
            });
        }
    }
    s.render.samples_per_pixel = 1;
    group.bench_function("thermal-and-setup-1661-frames", |b| {
        b.iter(|| ScenarioRenderer::new(&s, &truth, cloudsat()).unwrap())
    });
    group.finish();
}

/// The same VIS job for Blender's Cycles (reference/blender_render.py): mesh, camera, Sun,
/// resolution, samples and materials (diffuse and GGX lobes), direct light, in
/// `target/bench-render-cycles/`. `ci/bench-report` renders them and reports the ratio. Cycles
/// gets no Earth albedo (it has no equivalent light), which only makes its job lighter.
fn write_cycles_jobs(
    scene: &Scene,
    view: &vistir::render::trace::View,
    sun: nalgebra::Vector3<f64>,
) {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("target/bench-render-cycles");
    std::fs::create_dir_all(&dir).unwrap();
    vistir::render::write_obj(&scene.target, &dir, "cloudsat").unwrap();
    for spp in [1u32, 4] {
        let (obj, output) = (dir.join("cloudsat.obj"), dir.join(format!("spp{spp}.f32")));
        let job = cycles_job(
            view,
            &scene.target.materials,
            &CyclesJob {
                obj: &obj,
                sun_dir: sun,
                sun_irradiance_w_m2: 1361.0,
                sun_angular_radius_rad: vistir::render::vis::SUN_ANGULAR_RADIUS_RAD,
                samples: spp,
                repeat: 3,
                output: &output,
            },
        );
        std::fs::write(
            dir.join(format!("job_spp{spp}.json")),
            serde_json::to_string_pretty(&job).unwrap(),
        )
        .unwrap();
    }
}

criterion_group!(benches, render);
criterion_main!(benches);
