//! Rendering one frame of `15m-range` (frame 0, sunlit, 15 m) with the CloudSat-like target:
//! VIS 1024² and TIR 640×512 at 1 and 4 samples per pixel with shadow rays, radiance only (the
//! sensors have their own bench rows), on the machine's threads (2 here). Also the sensors, and
//! the thermal model over the whole scenario.
//!
//! Run with `cargo bench --bench render`; `ci/bench-report` runs Blender 3.4 Cycles on the same
//! job (same mesh, camera, Sun, resolution and samples, direct light only) and writes the ratio.
//! The goal: ≥ 10 VIS frames/s at 1 spp, and ≥ 20× Cycles.
//!
//! Measured 2026-12-14 on the 2-core machine (no other job; load 1.0–1.9), Cycles 3.4.1 on the
//! same jobs right after each bench pass, three passes. Times are criterion's means; Cycles' are
//! medians of its three renders. "Before" is 063b150, benched from its own worktree in each pass.
//!
//! | VIS 1024², shadow rays | before | this bench | Cycles | Cycles / this |
//! |---|---|---|---|---|
//! | 1 spp | 27.0 / 29.6 / 24.3 ms | 23.5 / 24.2 / 22.7 ms | 237 / 278 / 217 ms | 10.1 / 11.5 / 9.6× |
//! | 4 spp | 65.3 / 68.8 / 67.1 ms | 59.0 / 57.9 / 54.8 ms | 859 / 883 / 808 ms | 14.6 / 15.3 / 14.7× |
//!
//! The ≥ 10 frames/s goal holds (≈ 42 frames/s at 1 spp); the ≥ 20× goal does not. What changed
//! since 063b150: the camera's set-up runs while the shadow grids are built; the Sun's disc is
//! sampled without trigonometry (a different realisation of the penumbra noise; every other step
//! is bit-identical); tighter inner loops in the rasteriser and the grid; and the memory: each
//! frame's ≈ 20 MB of buffers came back from glibc as fresh pages, and their page faults were
//! 12.5 % of the frame's CPU samples (`perf`), now 3.3 % with the images zeroed in parallel,
//! band buffers kept per thread and mimalloc (the allocator of the `vistir` binary, used here
//! too). User-space work at 1 spp: 321 M → 297.5 M instructions (valgrind, one thread).
//! The wall times move by ±20 % with the host from one minute to the next (Cycles more so:
//! 205–283 ms at 1 spp over the day), so compare within a pass. Earlier figures (2026-12-13,
//! loaded machine): 28.8–49.1 ms and 107–132 ms against Cycles' 391 and 1470 ms.

use criterion::{Criterion, criterion_group, criterion_main};

use vistir::render::cloudsat;
use vistir::render::cycles::{CyclesJob, cycles_job};
use vistir::render::frame::{camera_views, earth_light, vis_light};
use vistir::render::pipeline::{Bands, ScenarioRenderer};
use vistir::render::trace::{Sampling, Scene};
use vistir::render::vis::render_vis;
use vistir::scenario::{Scenario, generate_truth};

/// The allocator the `vistir` binary uses (see `src/main.rs`), so that the bench times what the
/// command line runs.
#[global_allocator]
static ALLOCATOR: mimalloc::MiMalloc = mimalloc::MiMalloc;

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
