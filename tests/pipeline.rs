//! One synthetic VIS/TIR frame pair through the whole preprocessing: mask, CLAHE, TIR upscale
//! and registration, TSIFSD and ADF.

mod common;

use nalgebra::{Matrix3, Vector3};
use vistir::camera::Intrinsics;
use vistir::fusion::pipeline::{PreprocessParams, Registration, preprocess_pair};
use vistir::imgproc::{Gray, GrayU8};
use vistir::scenario::Scenario;

/// A disc-shaped target 0.12 rad across on a black sky (with faint deterministic noise), seen
/// by camera `k` whose axes are turned into the VIS camera's by `vis_from_cam`.
fn render(k: &Intrinsics, vis_from_cam: &Matrix3<f64>, texture: f64) -> GrayU8 {
    let k_inv = k.matrix().try_inverse().unwrap();
    let mut seed = 0x9e37_79b9_7f4a_7c15u64;
    Gray::from_fn(k.width as usize, k.height as usize, |u, v| {
        seed = seed
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        let noise = (seed >> 61) as f64; // 0..7 DN of dark noise
        let d = vis_from_cam * (k_inv * Vector3::new(u as f64, v as f64, 1.0));
        let (x, y) = (d.x / d.z, d.y / d.z);
        if x * x + y * y < 0.06 * 0.06 {
            (110.0 + 60.0 * (x * 300.0 * texture).sin() * (y * 250.0).cos() + noise)
                .clamp(0.0, 255.0) as u8
        } else {
            noise as u8
        }
    })
}

/// The synthetic pair as the 15m-range cameras see it, with their registration.
fn synthetic_pair() -> (GrayU8, GrayU8, Registration) {
    let s = Scenario::builtin("15m-range").unwrap();
    let (kv, kt) = (s.cameras.vis.intrinsics(), s.cameras.tir.intrinsics());
    let vis = render(&kv, &Matrix3::identity(), 1.0);
    let tir = render(&kt, &s.cameras.tir_mounting.vis_from_tir(), 0.4);
    let reg = Registration {
        vis_width: 1024,
        vis_height: 1024,
        vis_from_tir: s.cameras.vis_from_tir_homography(),
    };
    (vis, tir, reg)
}

fn iou(a: &GrayU8, b: &GrayU8) -> f64 {
    let (mut inter, mut union) = (0usize, 0usize);
    for (&p, &q) in a.data().iter().zip(b.data()) {
        inter += (p != 0 && q != 0) as usize;
        union += (p != 0 || q != 0) as usize;
    }
    inter as f64 / union as f64
}

/// Measured: VIS/TIR mask IoU 0.966 after registration; the bound 0.95 allows the TIR's coarser
/// pixels (2 VIS px each) and the masks' 2 px dilation along the disc's edge.
#[test]
fn a_frame_pair_becomes_four_registered_streams() {
    const MASK_IOU_MIN: f64 = 0.95;
    let (vis, tir, reg) = synthetic_pair();
    let params = PreprocessParams::default();
    let out = preprocess_pair(&vis, &tir, &reg, &params).unwrap();
    for (name, img) in [
        ("vis", &out.vis),
        ("tir", &out.tir),
        ("tsifsd", &out.tsifsd),
        ("adf", &out.adf),
        ("vis_mask", &out.vis_mask),
        ("tir_mask", &out.tir_mask),
    ] {
        assert_eq!(img.size(), (1024, 1024), "{name}");
    }
    let overlap = iou(&out.vis_mask, &out.tir_mask);
    eprintln!("pipeline: VIS/TIR mask IoU after registration {overlap:.4}");
    assert!(overlap > MASK_IOU_MIN, "{overlap}");
    // The dark-noise specks are gone from the masks, and the masked sky stays near black.
    assert_eq!(out.vis_mask.get(5, 5), 0);
    assert!(
        out.vis.get(5, 5) < 20,
        "sky after CLAHE: {}",
        out.vis.get(5, 5)
    );
    // The fused streams carry the target.
    let centre = |img: &GrayU8| img.get(512, 512);
    assert!(centre(&out.tsifsd) > 40 && centre(&out.adf) > 40);
    // Deterministic.
    assert_eq!(preprocess_pair(&vis, &tir, &reg, &params).unwrap(), out);
    // A VIS frame of the wrong size is refused.
    assert!(preprocess_pair(&tir, &tir, &reg, &params).is_err());
}

/// Regression snapshot of the four streams of the synthetic pair (vistir's own frozen output,
/// `golden/regression/pipeline/`): bit-exact. Refresh on purpose with `UPDATE_GOLDEN=1` and
/// review the images. The rendered frames' goldens are in the next test.
#[test]
fn synthetic_pair_matches_its_golden_streams() {
    let (vis, tir, reg) = synthetic_pair();
    let out = preprocess_pair(&vis, &tir, &reg, &PreprocessParams::default()).unwrap();
    let dir = common::repo_root().join("golden/regression/pipeline");
    for (name, img) in [
        ("vis", &out.vis),
        ("tir", &out.tir),
        ("tsifsd", &out.tsifsd),
        ("adf", &out.adf),
    ] {
        let path = dir.join(format!("synthetic_15m-range_{name}.png"));
        let Some(golden) = common::golden_u8(&path, img, "pipeline") else {
            continue;
        };
        let differing = common::differing_px(&golden, img);
        assert_eq!(
            differing,
            0,
            "{name}: {differing} pixels differ from {}",
            path.display()
        );
    }
}

/// The rendered golden frames of `15m-range` (`golden/regression/render/`, made by
/// `tests/render_scenario.rs`) through the whole image stage: their four streams are frozen in
/// `golden/regression/pipeline/15m-range_<frame>_<stream>.png`, bit-exact. The inputs are the
/// golden PNGs themselves, so this checks the image stage alone, whatever the renderer does.
#[test]
fn rendered_golden_frames_fuse_to_their_golden_streams() {
    let s = Scenario::builtin("15m-range").unwrap();
    let reg = Registration {
        vis_width: 1024,
        vis_height: 1024,
        vis_from_tir: s.cameras.vis_from_tir_homography(),
    };
    let root = common::repo_root().join("golden/regression");
    for frame in ["sunlit", "eclipse"] {
        let read = |band: &str| {
            vistir::io::image::read_gray_u8(
                &root.join(format!("render/15m-range_{frame}_{band}.png")),
            )
            .unwrap()
        };
        let out = preprocess_pair(
            &read("vis"),
            &read("tir"),
            &reg,
            &PreprocessParams::default(),
        )
        .unwrap();
        for (name, img) in [
            ("vis", &out.vis),
            ("tir", &out.tir),
            ("tsifsd", &out.tsifsd),
            ("adf", &out.adf),
        ] {
            let path = root.join(format!("pipeline/15m-range_{frame}_{name}.png"));
            let Some(golden) = common::golden_u8(&path, img, "pipeline") else {
                continue;
            };
            let differing = common::differing_px(&golden, img);
            let covered = img.data().iter().filter(|&&v| v > 0).count();
            println!("{frame} {name}: {covered} non-zero px, {differing} differ from the golden");
            assert_eq!(
                differing,
                0,
                "{frame} {name}: {differing} pixels differ from {}",
                path.display()
            );
        }
        // In eclipse the fused streams carry the target that VIS alone has lost.
        if frame == "eclipse" {
            let lit = |img: &vistir::imgproc::image::GrayU8| {
                img.data().iter().filter(|&&v| v > 12).count()
            };
            println!(
                "eclipse: pixels above 12 DN: VIS {}, TSIFSD {}, ADF {}",
                lit(&out.vis),
                lit(&out.tsifsd),
                lit(&out.adf)
            );
            assert!(
                lit(&out.tsifsd) > 20 * lit(&out.vis).max(1)
                    && lit(&out.adf) > 20 * lit(&out.vis).max(1)
            );
        }
    }
}
