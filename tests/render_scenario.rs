//! The renderer on the `15m-range` scenario with the CloudSat-like target: golden frames
//! (sunlit, terminator, eclipse) in both bands, per-frame statistics as insta snapshots, eclipse
//! behaviour, and VIS/TIR silhouette agreement through the calibrated cameras.

mod common;

use std::sync::OnceLock;

use vistir::imgproc::image::GrayU8;
use vistir::imgproc::warp::{Interpolation, warp_perspective_u8};
use vistir::render::cloudsat;
use vistir::render::pipeline::{Bands, RenderedFrame, ScenarioRenderer};
use vistir::scenario::{Scenario, TruthSeries, generate_truth};

/// Golden frames are compared by PSNR (the measure); identical images are +∞. 45 dB is
/// an RMS error of 1.4 DN: room for a one-ulp difference of a libm function on another machine
/// flipping a few pixels, not for a change of model.
const GOLDEN_PSNR_MIN_DB: f64 = 45.0;

struct Fixture {
    scenario: Scenario,
    truth: TruthSeries,
}

fn fixture() -> &'static Fixture {
    static F: OnceLock<Fixture> = OnceLock::new();
    F.get_or_init(|| {
        let scenario = Scenario::builtin("15m-range").unwrap();
        let truth = generate_truth(&scenario, |_| {}).unwrap();
        Fixture { scenario, truth }
    })
}

/// The frames the goldens show: the first frame (sunlit), the last sunlit frame before the
/// first eclipse (the Sun's light at its lowest over the target's terminator), the middle of
/// the first eclipse.
fn golden_frames(truth: &TruthSeries) -> [(&'static str, usize); 3] {
    let f = &truth.frames;
    let entry = f
        .iter()
        .position(|t| t.lit_fraction < 1.0)
        .expect("an eclipse");
    let exit = entry
        + f[entry..]
            .iter()
            .position(|t| t.lit_fraction >= 1.0)
            .expect("eclipse ends");
    [
        ("sunlit", 0),
        ("terminator", entry - 1),
        ("eclipse", (entry + exit) / 2),
    ]
}

fn psnr(a: &GrayU8, b: &GrayU8) -> f64 {
    let mse = a
        .data()
        .iter()
        .zip(b.data())
        .map(|(&x, &y)| (x as f64 - y as f64).powi(2))
        .sum::<f64>()
        / a.data().len() as f64;
    if mse == 0.0 {
        f64::INFINITY
    } else {
        10.0 * (255.0f64.powi(2) / mse).log10()
    }
}

fn stats(img: &GrayU8, coverage: &[f32]) -> serde_json::Value {
    let on: Vec<f64> = img
        .data()
        .iter()
        .zip(coverage)
        .filter(|(_, c)| **c > 0.5)
        .map(|(&v, _)| v as f64)
        .collect();
    let mean = on.iter().sum::<f64>() / on.len().max(1) as f64;
    let std = (on.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / on.len().max(1) as f64).sqrt();
    let frac = on.len() as f64 / img.data().len() as f64;
    serde_json::json!({
        "target_fraction": format!("{frac:.4}"),
        "target_mean_dn": format!("{mean:.1}"),
        "target_std_dn": format!("{std:.1}"),
        "max_dn": img.data().iter().max(),
    })
}

fn render(frames: &[usize]) -> Vec<RenderedFrame> {
    let f = fixture();
    let r = ScenarioRenderer::new(&f.scenario, &f.truth, cloudsat()).unwrap();
    frames
        .iter()
        .map(|&k| r.render(k, Bands::Both).unwrap())
        .collect()
}

#[test]
fn golden_frames_statistics_and_eclipse() {
    let f = fixture();
    let chosen = golden_frames(&f.truth);
    let frames = render(&chosen.map(|(_, k)| k));
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("golden/regression/render");
    let mut snapshot = serde_json::Map::new();
    for ((name, k), out) in chosen.iter().zip(&frames) {
        let t = &f.truth.frames[*k];
        let vis = out.vis.as_ref().unwrap();
        let tir = out.tir.as_ref().unwrap();
        snapshot.insert(
            format!("{name} (frame {k})"),
            serde_json::json!({
                "lit_fraction": format!("{:.3}", t.lit_fraction),
                "vis": stats(&vis.sensor.image, vis.traced.coverage.data()),
                "tir": stats(&tir.sensor.image, tir.traced.coverage.data()),
            }),
        );
        for (band, img) in [("vis", &vis.sensor.image), ("tir", &tir.sensor.image)] {
            let path = dir.join(format!("15m-range_{name}_{band}.png"));
            let Some(golden) = common::golden_u8(&path, img, "render_scenario") else {
                continue;
            };
            let p = psnr(&golden, img);
            let differing = common::differing_px(&golden, img);
            println!(
                "{name} {band} (frame {k}): PSNR {p:.1} dB against the golden, {differing} px differ"
            );
            assert!(p >= GOLDEN_PSNR_MIN_DB, "{name} {band}: PSNR {p:.2} dB");
        }
    }
    insta::with_settings!({snapshot_path => "../golden/regression/render", prepend_module_to_snapshot => false}, {
        insta::assert_snapshot!("15m-range_frame_statistics", serde_json::to_string_pretty(&snapshot).unwrap());
    });

    // In eclipse VIS is (near) black on the target, TIR still shows it with contrast.
    let ecl = &frames[2];
    let (vis, tir) = (ecl.vis.as_ref().unwrap(), ecl.tir.as_ref().unwrap());
    let on = |img: &GrayU8, cov: &[f32]| -> Vec<f64> {
        img.data()
            .iter()
            .zip(cov)
            .filter(|(_, c)| **c > 0.5)
            .map(|(&v, _)| v as f64)
            .collect()
    };
    let vis_on = on(&vis.sensor.image, vis.traced.coverage.data());
    let tir_on = on(&tir.sensor.image, tir.traced.coverage.data());
    let vis_off = on(
        &vis.sensor.image,
        &vis.traced
            .coverage
            .data()
            .iter()
            .map(|c| 1.0 - c)
            .collect::<Vec<_>>(),
    );
    let tir_off = on(
        &tir.sensor.image,
        &tir.traced
            .coverage
            .data()
            .iter()
            .map(|c| 1.0 - c)
            .collect::<Vec<_>>(),
    );
    let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len() as f64;
    let p95 = |v: &[f64]| {
        let mut s = v.to_vec();
        s.sort_by(f64::total_cmp);
        s[(0.95 * (s.len() - 1) as f64) as usize]
    };
    println!(
        "eclipse: VIS target mean {:.2} DN (sky {:.2}), 95th percentile {:.0}; TIR target mean {:.1} DN (sky {:.1}), 95th percentile {:.0}",
        mean(&vis_on),
        mean(&vis_off),
        p95(&vis_on),
        mean(&tir_on),
        mean(&tir_off),
        p95(&tir_on)
    );
    assert!(
        mean(&vis_on) - mean(&vis_off) < ECLIPSE_VIS_MAX_EXCESS_DN,
        "VIS must be near black in eclipse"
    );
    assert!(
        mean(&tir_on) - mean(&tir_off) > ECLIPSE_TIR_MIN_CONTRAST_DN,
        "TIR must still show the target"
    );
}

/// In eclipse the target may exceed the sky in VIS by at most this (the night Earth sends no
/// albedo; only read noise and the dark level remain). Measured 0.00 DN (both 0.38).
const ECLIPSE_VIS_MAX_EXCESS_DN: f64 = 0.5;
/// ... and in TIR must exceed the 3 K sky by at least this. Measured 53.9 DN.
const ECLIPSE_TIR_MIN_CONTRAST_DN: f64 = 50.0;

/// Silhouette agreement after mapping TIR into VIS pixels: measured 0.9876–0.9926 over 18
/// frames (TIR's coarser pixels along the edges); the issue asks for 0.95.
const SILHOUETTE_IOU_MIN: f64 = 0.985;

#[test]
fn vis_and_tir_silhouettes_agree_through_the_calibration() {
    let f = fixture();
    let h = f.scenario.cameras.vis_from_tir_homography();
    let (vw, vh) = (
        f.scenario.cameras.vis.width_px as usize,
        f.scenario.cameras.vis.height_px as usize,
    );
    let picks: Vec<usize> = (0..f.truth.frames.len()).step_by(97).collect();
    let frames = render(&picks);
    let mut checked = 0;
    for out in &frames {
        let (vis, tir) = (out.vis.as_ref().unwrap(), out.tir.as_ref().unwrap());
        let mask = |cov: &[f32], w: usize, hgt: usize| {
            let mut m = GrayU8::new(w, hgt);
            for (d, c) in m.data_mut().iter_mut().zip(cov) {
                *d = if *c >= 0.5 { 255 } else { 0 };
            }
            m
        };
        let vm = mask(vis.traced.coverage.data(), vw, vh);
        let (tw, th) = tir.sensor.image.size();
        let tm = mask(tir.traced.coverage.data(), tw, th);
        let fill = vm.data().iter().filter(|&&v| v > 0).count() as f64 / vm.data().len() as f64;
        if fill <= 0.05 {
            continue;
        }
        let mapped = warp_perspective_u8(&tm, &h, vw, vh, Interpolation::Nearest, 0).unwrap();
        let (mut inter, mut union) = (0usize, 0usize);
        for (&a, &b) in vm.data().iter().zip(mapped.data()) {
            inter += (a > 0 && b > 0) as usize;
            union += (a > 0 || b > 0) as usize;
        }
        let iou = inter as f64 / union as f64;
        println!(
            "frame {}: target fills {:.1} % of VIS, silhouette IoU {iou:.4}",
            out.frame,
            100.0 * fill
        );
        assert!(iou >= SILHOUETTE_IOU_MIN, "frame {}: IoU {iou}", out.frame);
        checked += 1;
    }
    assert!(
        checked >= 10,
        "enough frames fill more than 5 % ({checked})"
    );
}
