//! Differential test of the VIS renderer against Blender 3.4's Cycles (reference/BLENDER.md):
//! the same CloudSat-like mesh (exported as OBJ), the same OpenCV camera and the same Sun, direct
//! light only, Lambertian materials. Agreement asked by the issue: silhouette IoU ≥ 0.98 and
//! shading correlation ≥ 0.95; the absolute scale is checked too (Cycles' film value is radiance,
//! k = 1, measured by blender_selfcheck.py).
//!
//! Needs `blender` on PATH (or `VISTIR_BLENDER`); with `CI=true` a missing Blender fails.

mod common;

use std::path::PathBuf;
use std::process::Command;

use nalgebra::Vector3;
use vistir::camera::Intrinsics;
use vistir::render::cycles::{CyclesJob, cycles_job};
use vistir::render::trace::{Sampling, Scene, View};
use vistir::render::vis::{VisLight, render_vis};
use vistir::render::{cloudsat, write_obj};

/// Cycles and vistir both at 16 samples per pixel, box filter of one pixel.
const SPP: u32 = 16;
const SIZE: u32 = 384;
/// A pixel counts as lit target above this radiance, W/(m²·sr) (the dimmest lit surfaces at
/// grazing Sun are a few W/(m²·sr); the background is exactly 0 in both).
const LIT_THRESHOLD: f64 = 0.5;
/// Bounds, each just beyond the worst of the three views as measured (printed by the test); the
/// issue asks for IoU ≥ 0.98 and correlation ≥ 0.95. Measured: IoU 0.9957–0.9975 (edge pixels
/// where 16 jittered samples of either renderer straddle the threshold), correlation
/// 0.9983–0.9991.
const IOU_MIN: f64 = 0.993;
const CORRELATION_MIN: f64 = 0.997;
/// |mean(vistir)/mean(Cycles) − 1| over pixels lit in both; measured ≤ 8e-4.
const SCALE_TOL: f64 = 1.5e-3;

fn blender() -> Option<PathBuf> {
    if let Ok(p) = std::env::var("VISTIR_BLENDER") {
        return Some(PathBuf::from(p));
    }
    let out = Command::new("sh")
        .args(["-c", "command -v blender"])
        .output()
        .ok()?;
    out.status
        .success()
        .then(|| PathBuf::from(String::from_utf8_lossy(&out.stdout).trim().to_string()))
}

struct Case {
    name: &'static str,
    eye: Vector3<f64>,
    sun: Vector3<f64>,
}

#[test]
fn vis_matches_cycles_on_cloudsat() {
    let Some(blender) = blender() else {
        let msg = "render_blender: no `blender` on PATH (ci/setup installs Debian's blender)";
        assert!(std::env::var("CI").as_deref() != Ok("true"), "{msg}");
        eprintln!("skipping: {msg}");
        return;
    };
    let mut model = cloudsat();
    // Lambertian everywhere: Cycles' Diffuse BSDF and vistir's Lambert term are the same BRDF;
    // the glossy lobes differ in their Fresnel term, so they are left out of this comparison.
    for m in &mut model.materials {
        m.vis.specular = 0.0;
    }
    let dir = tempfile::tempdir().unwrap();
    write_obj(&model, dir.path(), "cloudsat").unwrap();
    let scene = Scene::new(model.clone());
    let k = Intrinsics::from_fov(SIZE, SIZE, 25f64.to_radians(), 25f64.to_radians());
    let cases = [
        Case {
            name: "front-lit",
            eye: Vector3::new(15.0, 0.0, 0.0),
            sun: Vector3::new(0.8, 0.3, 0.5),
        },
        Case {
            name: "oblique",
            eye: Vector3::new(9.0, -9.0, 7.0),
            sun: Vector3::new(0.2, -0.9, 0.4),
        },
        Case {
            name: "low-sun",
            eye: Vector3::new(-6.0, 12.0, 6.0),
            sun: Vector3::new(-0.3, 0.5, -0.8),
        },
    ];
    let root = common::repo_root();
    for case in &cases {
        let sun = case.sun.normalize();
        let view = View::look_at(k, case.eye, Vector3::zeros(), -Vector3::z());
        let light = VisLight::Natural {
            sun_dir: sun,
            sun_irradiance_w_m2: 1361.0,
            sun_angular_radius_rad: 0.0,
            earth: None,
        };
        let ours = render_vis(
            &scene,
            &view,
            &light,
            &Sampling {
                samples_per_pixel: SPP,
                seed: 3,
            },
        );
        let out = dir.path().join(format!("{}.f32", case.name));
        let obj = dir.path().join("cloudsat.obj");
        let job = cycles_job(
            &view,
            &model.materials,
            &CyclesJob {
                obj: &obj,
                sun_dir: sun,
                sun_irradiance_w_m2: 1361.0,
                sun_angular_radius_rad: 0.0,
                samples: SPP,
                repeat: 1,
                persistent_data: false,
                output: &out,
            },
        );
        let job_path = dir.path().join(format!("{}.json", case.name));
        std::fs::write(&job_path, serde_json::to_string_pretty(&job).unwrap()).unwrap();
        let run = Command::new(&blender)
            .args([
                "-b",
                "--factory-startup",
                "-noaudio",
                "--python-exit-code",
                "3",
                "--python",
            ])
            .arg(root.join("reference/blender_render.py"))
            .arg("--")
            .arg("--job")
            .arg(&job_path)
            .output()
            .expect("run blender");
        assert!(
            run.status.success(),
            "blender failed ({}):\n{}",
            run.status,
            String::from_utf8_lossy(&run.stderr)
        );
        let bytes = std::fs::read(&out).unwrap();
        let cycles: Vec<f64> = bytes
            .chunks(4)
            .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]) as f64)
            .collect();
        let mine: Vec<f64> = ours.radiance.data().iter().map(|&v| v as f64).collect();
        assert_eq!(cycles.len(), mine.len());
        let (mut inter, mut union) = (0usize, 0usize);
        let (mut sa, mut sb, mut saa, mut sbb, mut sab, mut n) = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0);
        let (mut both_a, mut both_b) = (0.0, 0.0);
        for (&a, &b) in mine.iter().zip(&cycles) {
            let (la, lb) = (a > LIT_THRESHOLD, b > LIT_THRESHOLD);
            if la && lb {
                inter += 1;
                both_a += a;
                both_b += b;
            }
            if la || lb {
                union += 1;
                sa += a;
                sb += b;
                saa += a * a;
                sbb += b * b;
                sab += a * b;
                n += 1.0;
            }
        }
        let iou = inter as f64 / union as f64;
        let corr = (sab / n - sa / n * sb / n)
            / ((saa / n - (sa / n).powi(2)).sqrt() * (sbb / n - (sb / n).powi(2)).sqrt());
        let scale = both_a / both_b;
        let meta: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(out.with_extension("json")).unwrap())
                .unwrap();
        println!(
            "{}: lit IoU {iou:.4} over {union} px, shading correlation {corr:.4}, scale vistir/Cycles {scale:.4} (Blender {})",
            case.name, meta["blender_version"]
        );
        assert!(union > 2000, "the target must fill a good part of the view");
        assert!(iou >= IOU_MIN, "{}: IoU {iou}", case.name);
        assert!(corr >= CORRELATION_MIN, "{}: correlation {corr}", case.name);
        assert!(
            (scale - 1.0).abs() <= SCALE_TOL,
            "{}: scale {scale}",
            case.name
        );
    }
}
