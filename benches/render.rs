//! Rendering one frame of `15m-range` (frame 0, sunlit, 15 m) with the CloudSat-like target:
//! VIS 1024² and TIR 640×512 at 1 and 4 samples per pixel with shadow rays, radiance only (the
//! sensors have their own bench rows), on the machine's threads (2 here). Also the sensors, and
//! the thermal model over the whole scenario.
//!
//! Run with `cargo bench --bench render`; `ci/bench-report` runs Blender 3.4 Cycles on the same
//! job (same mesh, camera, Sun, resolution and samples, direct light only) and writes the ratio.
//! The goal: ≥ 10 VIS frames/s at 1 spp, and ≥ 20× Cycles.
//!
//! 2026-12-24, at ec9f9ce, on another 2-core AMD EPYC (1 MiB L2 a core, AVX-512; quieter and
//! faster than the machines below: Cycles' 1-spp render 148–163 ms where it was 227–436 ms).
//! Since 634296d: a band rasterised in an AVX2 build of its own (its floors `roundsd`), and a
//! row's sample streams built as vectors at once at 1 spp and when four divide the samples;
//! images bit-identical. callgrind (one thread, Sun only, 1 spp) per frame: 198.1 M → 183.7 M
//! instructions; of them rasterising 51.1 M (the rows' sample streams 9.2 M), the shadow grid
//! 19.3 M and the rest of the lights' set-up 5.0 M, projecting and sorting into bands 8.3 M,
//! shading 100 M (shadow queries 25.9 M, the Sun-disc samples 6.6 M). Set-up at 2 threads:
//! 1.13 ms of a 7.5 ms frame. `ci/bench-render-paired` (this bench's Sun-only row and one warm
//! Cycles job in turn, each ratio against the bench's runs on either side of it):
//!
//! | VIS 1024², Sun only | vistir | Cycles warm | Cycles / vistir |
//! |---|---|---|---|
//! | 1 spp, 12 rounds | 6.94–8.04 ms | 151–163 ms | 20.0–22.6×, median 21.7×, 11 of 12 at 20× or more |
//! | 1 spp, 24 more rounds | 6.90–7.84 ms | 148–160 ms | 19.9–22.3×, median 21.3×, 23 of 24 at 20× or more |
//! | 4 spp, 6 rounds | 20.14–21.62 ms | 559–580 ms | 27.2–28.3×, median 27.5×, all 6 |
//! | 1 spp, `ci/bench-report` pass | 6.1 ms | 133 ms (cold 148 ms) | 21.9× (cold 24.4×) |
//! | 4 spp, `ci/bench-report` pass | 17.0 ms | 479 ms (cold 497 ms) | 28.2× (cold 29.2×) |
//!
//! With the Earth's albedo (which Cycles' job lacks) the pass measured 8.8 ms and 22.6 ms
//! (113 and 44 frames/s). At 1 spp the two rounds under 20× (19.96× and 19.9×) are rounds where
//! the bench's run on one side was ≈ 8 % slower than usual; on the previous machine 12 paired
//! rounds of ec9f9ce (the profiling harness in place of this bench) gave a median 21.5×
//! (Cycles 242–425 ms). So the goal holds at 1 spp by ≈ 7 % (≈ 21.5×, 34 of 36 rounds) and at
//! 4 spp by ≈ 37 %.
//!
//! Measured 2026-12-23 (second session) on a 2-core AMD EPYC (512 KiB L2 a core). In each pass
//! this bench and Cycles 3.4.1 ran back to back on the same jobs. Times are criterion's medians;
//! Cycles' are medians of its renders. "Sun only" is the same frame with the Earth's albedo off:
//! Cycles' job has the Sun alone, so that row is the like-for-like one. Cycles is timed two
//! ways: *warm*, keeping its BVH between renders (`persistent_data`, the renders after the
//! first), and *cold*, syncing the scene and building the BVH every render (Blender's default).
//! vistir builds its scene's hierarchy once, outside the timed loop, so warm is the like-for-like
//! figure; the earlier tables below are cold.
//!
//! 2026-12-23 (fifth session), at 072f179 and 634296d: the Sun grid's footprints widened by
//! each triangle's own drift (136k → 102k entries) and its heights over the cells that only the
//! drift reaches lowered by the climb a ray needs to get there (lit points' list scans 17.4k →
//! 13.1k a frame); then the GGX lobe's two roots in one `sqrtpd` and the rays' directions
//! compiled for AVX2. Images bit-identical throughout. callgrind (one thread, Sun only, 1 spp)
//! per frame: 208.2 M instructions at d59d306, 200.3 M at 072f179, 198.1 M at 634296d. Paired
//! rounds: the profiling harness at d59d306 (before) and at the later commit (after), one warm
//! Cycles job, then the two again; each ratio against the mean of a build's two runs:
//!
//! | VIS 1024², Sun only | Cycles warm | before (d59d306) | after |
//! |---|---|---|---|
//! | 1 spp, 16 rounds, after = 072f179 | 259–433 ms | 14.5–25.8×, median 18.4× | 16.0–24.8×, median 19.7× |
//! | 4 spp, 4 rounds, after = 072f179 | 827–1078 ms | 23.3–24.7×, median 23.8× | 21.4–25.9×, median 24.3× |
//! | 1 spp, 18 rounds, after = 634296d | 231–353 ms | 14.4–20.5×, median 18.9× | 18.0–24.9×, median 20.3× |
//! | 4 spp, 4 rounds, after = 634296d | 1086–1346 ms | 22.1–27.3×, median 24.1× | 24.9–27.3×, median 26.3× |
//! | 1 spp, 10 more rounds of 634296d alone | 233–320 ms | | 15.5–24.8×, median 21.2× |
//!
//! At 634296d a 1-spp frame took 11.3–18.8 ms (11.3–12.6 ms on the quiet host, in rounds where
//! Cycles took 231–239 ms: 19.9–21.0× there). Within a round the builds' times spread by up to
//! ±15 %, so the instruction counts measure the changes and the rounds place the ratio: at
//! 1 spp ≈ 20× (all 28 rounds of 634296d: median 20.9×, 19 of them at 20× or more), at 4 spp
//! ≈ 26×.
//!
//! 2026-12-23 (fourth session), at 0997bb0 (pass A) and 31f0c59 (pass B and the paired
//! rounds): the shadow grid's build and list scan cheaper, one AVX2 call per triangle for all
//! of its rows, the Sun-disc sample without a division, a row's sample streams four at a time
//! in AVX2; the bench frame's images bit-identical throughout. The host was slow and unsteady
//! all session (the profiling harness's 1-spp frame, 13 ms on the quiet host, took 15.6–21.3 ms),
//! so besides two passes as above, paired rounds alternated the profiling harness (the same frame,
//! Sun only, 30 frames' median before and after) with one warm Cycles job (its renders after
//! the first), so that each ratio is taken within ≈ 15 s:
//!
//! | VIS 1024², Sun only | vistir | Cycles warm | Cycles cold | warm / vistir |
//! |---|---|---|---|---|
//! | 1 spp, pass A | 14.6 ms | 379 ms | 481 ms | 26.0× |
//! | 1 spp, pass B | 17.6 ms | 258 ms | 394 ms | 14.6× |
//! | 1 spp, 8 paired rounds | 15.6–21.3 ms | 284–436 ms | | 15.6–22.2×, median 16.7× |
//! | 4 spp, pass A | 43.6 ms | 1446 ms | 1307 ms | 33.2× |
//! | 4 spp, pass B | 44.3 ms | 1181 ms | 898 ms | 26.7× |
//! | 4 spp, 4 paired rounds | 43.4–57.8 ms | 914–1346 ms | | 16.1–27.4×, median 22.7× |
//! | 1 spp, 8 paired rounds at ed38383, host quieter | 12.5–15.8 ms | 234–294 ms | | 16.9–22.4×, median 18.5× |
//! | 4 spp, 4 paired rounds at ed38383, host quieter | 34.2–40.2 ms | 809–899 ms | | 21.4–26.1×, median 24.1× |
//!
//! The passes disagree by a factor of 1.8 at 1 spp because the two programs slowed unequally
//! with the host; the paired rounds put 1 spp at ≈ 17× on the slow host and ≈ 18.5× once it
//! had quietened (Cycles back to 234–294 ms, near its quiet 227 ms), and 4 spp at 23–24×.
//! callgrind (one thread, Sun only, 1 spp, 7 frames and start-up): 2,090.7 M instructions at
//! 5fae89b, 2,013.9 M at 31f0c59.
//!
//! 2026-12-23 (third session), at 80f725c: the edge tests' masked store gone (LLVM had turned
//! the blend back into one; on this Zen 3 its wait was 30 % of the step), the rays' divisions
//! and lengths in passes of their own, the pixel mean as a product, the samples written in
//! place; all bit-identical. Three passes, this bench and Cycles back to back (the first two
//! passes' with-albedo 4-spp rows were not kept):
//!
//! | VIS 1024², shadow rays | this bench | Sun only | Cycles warm | Cycles cold | Cycles warm / Sun only | cold / Sun only |
//! |---|---|---|---|---|---|---|
//! | 1 spp, pass 1, quiet host | 16.5 ms | 13.1 ms | 227 ms | 249 ms | 17.3× | 19.0× |
//! | 1 spp, pass 2, noisy host | 17.2 ms | 13.5 ms | 276 ms | 384 ms | 20.5× | 28.5× |
//! | 1 spp, pass 3 | 17.0 ms | 13.2 ms | 233 ms | 292 ms | 17.7× | 22.2× |
//! | 4 spp, pass 1, quiet host | | 35.4 ms | 819 ms | 838 ms | 23.1× | 23.6× |
//! | 4 spp, pass 2, noisy host | | 38.2 ms | 1084 ms | 1141 ms | 28.4× | 29.8× |
//! | 4 spp, pass 3 | 44.8 ms | 36.0 ms | 826 ms | 997 ms | 23.0× | 27.7× |
//!
//! So like for like the ≥ 20× goal holds at 4 spp (23× on the quiet host), and at 1 spp only
//! where Cycles slowed with the host (17.3× and 17.7× otherwise). Interleaved runs of the builds
//! (profiling harness, Sun only, 2 threads): 1 spp 14.3 → 12.7–13.2 ms, 4 spp 41.0–41.7 →
//! 34.9–37.8 ms. Tried and not kept: the lobe worked out before the shadow test (so that it
//! overlaps the test; 13.2 → 14.0 ms), the band compiled whole for AVX2 (≈ 1 %, within the
//! noise), the shadow lists sifted without a branch per entry (+1 % at 1 spp, −1 % at 4 spp),
//! the images from `calloc` (no change). At 1 spp the set-up is 2.2 ms of the 13 (the Sun's
//! shadow grid 1.6 ms of it).
//!
//! At c5a11d0 (the rasteriser's edge tests and the shadow lists' triangle tests in vector code),
//! three passes on a host that had turned noisy (Cycles' 1-spp renders took 228–380 ms):
//!
//! | VIS 1024², shadow rays | this bench | Sun only | Cycles warm | Cycles cold | Cycles warm / Sun only | cold / Sun only |
//! |---|---|---|---|---|---|---|
//! | 1 spp | 19.0–20.4 ms | 14.7–15.7 ms | 229–254 ms | 261–301 ms | 15.6 / 17.3 / 14.6× | 19.8 / 19.9 / 16.7× |
//! | 4 spp | 49.6–57.6 ms | 40.9–43.1 ms | 811–886 ms | 919–977 ms | 21.4 / 19.4 / 20.5× | 23.9 / 22.0 / 22.3× |
//!
//! At 7f66b14 (before the vector code), three passes on a quiet host:
//!
//! | VIS 1024², shadow rays | this bench | Sun only | Cycles warm | Cycles cold | Cycles warm / Sun only | cold / Sun only |
//! |---|---|---|---|---|---|---|
//! | 1 spp | 18.7–19.5 ms | 15.4 ms | 225–228 ms | 246–250 ms | 14.8 / 14.7 / 14.7× | 16.2 / 16.2 / 16.0× |
//! | 4 spp | 52.2–53.0 ms | 42.7–43.2 ms | 803–806 ms | 822–842 ms | 18.8 / 18.8 / 18.6× | 19.2 / 19.7 / 19.1× |
//!
//! With the Earth's albedo the warm ratios were 11.6–13.3× (1 spp) and 15.4–17.7× (4 spp). The
//! ≥ 10 frames/s goal holds (≈ 50 frames/s at 1 spp). The ≥ 20× goal, like for like (warm, Sun
//! only): held at 4 spp in two passes of three, on the noisy host, where Cycles slowed more than
//! vistir; not at 1 spp. Before this session's changes one pass on the quiet host measured
//! 15.8 and 44.4 ms (Sun only) against Cycles' cold 252 and 830 ms. Interleaved runs of both
//! builds (a profiling harness, Sun only, 2 threads) put the vector code's gain at 0.5–1 ms at
//! 1 spp and 2–4 ms at 4 spp.
//!
//! Instructions a frame (valgrind, one thread): 237.7 M → 230.0 M Sun only, 290.7 M → 285.4 M
//! with the albedo; mispredicted branches (valgrind's model) 778k → 501k a frame. The scalar
//! changes of 7f66b14 cut the instructions by 6 % but the time by ≈ 1 %: calls and copies that
//! the core overlapped. The frame's time follows its mispredicted branches and its divisions
//! more than its instruction count: the vector code added instructions and saved time. Tried
//! and not kept: the shadow test four triangles at a time written for the compiler to
//! vectorise, lanes gathered value by value (+11 % instructions, ≈ 0.8 ms slower); the edge
//! tests four samples at a time as compiler-vectorised selects (+10 %, ≈ 1.2 ms slower); 8-row
//! bands (a band's samples inside the 512 KiB L2); 128 and 256 shadow-grid cells. Left to try:
//! the shading (`radiance`, the camera ray's normalisation) is scalar, with three square roots
//! and two divisions a specular sample, and a sample's stream takes up to four 64-bit hashes.
//!
//! 2026-12-14 (second session), another 2-core machine, three passes with a2c62c3 ("before",
//! from its own worktree), this bench and Cycles 3.4.1 back to back:
//!
//! | VIS 1024², shadow rays | before | this bench | Cycles | Cycles / this |
//! |---|---|---|---|---|
//! | 1 spp | 20.6 / 22.9 / 22.5 ms | 20.7 / 21.9 / 18.7 ms | 232 / 221 / 200 ms | 11.2 / 10.1 / 10.7× |
//! | 4 spp | 65.5 / 54.5 / 52.9 ms | 53.7 / 47.9 / 46.4 ms | 900 / 705 / 704 ms | 16.8 / 14.7 / 15.2× |
//!
//! The ≥ 10 frames/s goal holds (≈ 50 frames/s at 1 spp); the ≥ 20× goal does not. What changed
//! since a2c62c3, all of it bit-identical on these frames:
//! - the frame's set-up: no reallocation of the projected triangles, and light worked out only
//!   for triangles that face the camera (3.9 → 3.0 ms on 2 threads);
//! - the GGX lobe without a half vector (6 divisions and 2 square roots a specular sample
//!   become 1 and 2), and the hit point without a normalised direction.
//!
//! User-space work (valgrind, one thread): 308.2 M → 293.3 M instructions at 1 spp, and
//! 860.5 M → 841.9 M at 4 spp. The 4-spp gain in wall time is larger than the instruction
//! count suggests: the divisions removed were on the shading's critical path.
//!
//! The wall times move by ±15 % with the host from one minute to the next, and Cycles more so:
//! 200–283 ms at 1 spp and 649–900 ms at 4 spp over the two days. So compare within a pass.
//!
//! Earlier figures:
//! - the first session of 2026-12-14, against 063b150: 22.7–24.2 ms and 54.8–59.0 ms against
//!   Cycles' 217–278 ms and 808–883 ms (9.6–11.5× and 14.6–15.3×);
//! - 2026-12-13, loaded machine: 28.8–49.1 ms and 107–132 ms against Cycles' 391 and 1470 ms.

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
    // The job Cycles renders has the Sun alone (it has no light like the Earth's albedo map):
    // the same frame without the Earth's light is the like-for-like comparison.
    let sun_only = vis_light(&s, frame, &earth, None);
    for (suffix, light) in [("", &light), ("-sun-only", &sun_only)] {
        for spp in [1u32, 4] {
            group.bench_function(format!("vis-1024-spp{spp}{suffix}"), |b| {
                b.iter(|| {
                    render_vis(
                        &scene,
                        &vis_view,
                        light,
                        &Sampling {
                            samples_per_pixel: spp,
                            seed: 1,
                        },
                    )
                })
            });
        }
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
    let obj = dir.join("cloudsat.obj");
    for spp in [1u32, 4] {
        // Cold: every render syncs the scene and builds its BVH (Blender's default). Warm: the
        // BVH is kept between renders, as vistir keeps its own between frames (the scene is
        // built once, outside the timed loop), and the repeats after the first are the
        // like-for-like timing.
        for (name, repeat, persistent_data) in [
            (format!("spp{spp}"), 3, false),
            (format!("spp{spp}_warm"), 4, true),
        ] {
            let output = dir.join(format!("{name}.f32"));
            let job = cycles_job(
                view,
                &scene.target.materials,
                &CyclesJob {
                    obj: &obj,
                    sun_dir: sun,
                    sun_irradiance_w_m2: 1361.0,
                    sun_angular_radius_rad: vistir::render::vis::SUN_ANGULAR_RADIUS_RAD,
                    samples: spp,
                    repeat,
                    persistent_data,
                    output: &output,
                },
            );
            std::fs::write(
                dir.join(format!("job_{name}.json")),
                serde_json::to_string_pretty(&job).unwrap(),
            )
            .unwrap();
        }
    }
}

criterion_group!(benches, render);
criterion_main!(benches);
