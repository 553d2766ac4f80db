//! `vistir image …` and `vistir fuse …` on files: outputs equal the library's, bad inputs give
//! one clear message, exit code 2 and no output file.

mod common;

use std::path::{Path, PathBuf};
use std::process::Output;

use common::vistir;

use vistir::fusion::tsifsd::{TsifsdParams, tsifsd};
use vistir::imgproc::clahe::{ClaheParams, clahe_u8};
use vistir::imgproc::{Gray, GrayU8};
use vistir::io::image::{read_gray_u8, read_gray_u16, write_png_u8, write_png_u16};

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

/// A dark sky with a bright textured blob, deterministic.
fn scene(w: usize, h: usize, phase: f64) -> GrayU8 {
    Gray::from_fn(w, h, |x, y| {
        let (dx, dy) = (x as f64 - w as f64 / 2.0, y as f64 - h as f64 / 2.0);
        let r = (dx * dx + dy * dy).sqrt() / (w.min(h) as f64 / 3.0);
        if r > 1.0 {
            3
        } else {
            (120.0 + 80.0 * ((x as f64 * 0.3 + phase).sin() * (y as f64 * 0.2).cos())) as u8
        }
    })
}

fn png(dir: &Path, name: &str, img: &GrayU8) -> PathBuf {
    let p = dir.join(name);
    write_png_u8(&p, img).unwrap();
    p
}

fn assert_refused(o: &Output, out: &Path, mention: &str) {
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "exit code; stderr: {err}");
    assert!(err.contains(mention), "mentions `{mention}`: {err}");
    assert_eq!(err.trim().lines().count(), 1, "one message: {err}");
    assert!(!out.exists(), "no output file");
}

#[test]
fn clahe_and_resize_match_the_library() {
    let dir = tempfile::tempdir().unwrap();
    let img = scene(97, 61, 0.0);
    let input = png(dir.path(), "in.png", &img);
    let out = dir.path().join("clahe.png");
    let o = vistir(&[
        "image",
        "clahe",
        s(&input),
        s(&out),
        "--clip",
        "3",
        "--tiles",
        "4x3",
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let mut want = Gray::new(0, 0);
    clahe_u8(
        &img,
        &ClaheParams {
            clip_limit: 3.0,
            tiles_x: 4,
            tiles_y: 3,
        },
        &mut want,
    )
    .unwrap();
    assert_eq!(read_gray_u8(&out).unwrap(), want);

    let wide = Gray::from_fn(40, 30, |x, y| (x * 1500 + y * 7) as u16);
    let input16 = dir.path().join("in16.png");
    write_png_u16(&input16, &wide).unwrap();
    let out16 = dir.path().join("clahe16.png");
    let o = vistir(&["image", "clahe", s(&input16), s(&out16)]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert_eq!(read_gray_u16(&out16).unwrap().size(), (40, 30));

    let resized = dir.path().join("resized.png");
    let o = vistir(&[
        "image",
        "resize",
        s(&input),
        s(&resized),
        "--size",
        "150x90",
    ]);
    assert!(o.status.success());
    let want = vistir::imgproc::resize::resize_cubic_u8(&img, 150, 90).unwrap();
    assert_eq!(read_gray_u8(&resized).unwrap(), want);

    let o = vistir(&[
        "image",
        "clahe",
        s(&input),
        s(&dir.path().join("x.png")),
        "--tiles",
        "0x8",
    ]);
    assert_eq!(
        o.status.code(),
        Some(2),
        "a zero tile count is a usage error"
    );
}

#[test]
fn fuse_same_size_and_registered() {
    let dir = tempfile::tempdir().unwrap();
    let (vis, tir) = (scene(128, 96, 0.0), scene(128, 96, 1.3));
    let (v, t) = (
        png(dir.path(), "vis.png", &vis),
        png(dir.path(), "tir.png", &tir),
    );
    let out = dir.path().join("fused.png");
    let o = vistir(&[
        "fuse",
        "--vis",
        s(&v),
        "--tir",
        s(&t),
        "--method",
        "tsifsd",
        "--out",
        s(&out),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert_eq!(
        read_gray_u8(&out).unwrap(),
        tsifsd(&vis, &tir, &TsifsdParams::default()).unwrap()
    );

    let o = vistir(&[
        "fuse",
        "metrics",
        "--vis",
        s(&v),
        "--tir",
        s(&t),
        "--fused",
        s(&out),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let m: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    for key in [
        "en", "ce", "mi", "psnr", "rmse", "ssim", "sd", "ag", "ei", "sf", "qabf", "qcb", "qcv",
    ] {
        assert!(m[key].is_number(), "{key} in {m}");
    }

    // TIR at its own resolution, registered with the scenario's calibration.
    let (v2, t2) = (
        png(dir.path(), "vis1024.png", &scene(1024, 1024, 0.0)),
        png(dir.path(), "tir640.png", &scene(640, 512, 0.7)),
    );
    let out2 = dir.path().join("fused_adf.png");
    let o = vistir(&[
        "fuse",
        "--vis",
        s(&v2),
        "--tir",
        s(&t2),
        "--method",
        "adf",
        "--scenario",
        "15m-range",
        "--out",
        s(&out2),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert_eq!(read_gray_u8(&out2).unwrap().size(), (1024, 1024));
}

#[test]
fn bad_inputs_are_refused_cleanly() {
    let dir = tempfile::tempdir().unwrap();
    let v = png(dir.path(), "vis.png", &scene(64, 48, 0.0));
    let t = png(dir.path(), "tir.png", &scene(32, 24, 0.0));
    let out = dir.path().join("fused.png");
    let o = vistir(&[
        "fuse",
        "--vis",
        s(&v),
        "--tir",
        s(&t),
        "--method",
        "tsifsd",
        "--out",
        s(&out),
    ]);
    assert_refused(&o, &out, "--scenario");
    let o = vistir(&[
        "fuse",
        "--vis",
        s(&v),
        "--tir",
        s(&t),
        "--method",
        "adf",
        "--scenario",
        "15m-range",
        "--out",
        s(&out),
    ]);
    assert_refused(&o, &out, "expects VIS 1024×1024");

    let rgb = dir.path().join("rgb.png");
    image::RgbImage::new(8, 8).save(&rgb).unwrap();
    let o = vistir(&[
        "fuse",
        "--vis",
        s(&rgb),
        "--tir",
        s(&t),
        "--method",
        "tsifsd",
        "--out",
        s(&out),
    ]);
    assert_refused(&o, &out, "8-bit grey");

    let wide = dir.path().join("wide.png");
    write_png_u16(&wide, &Gray::filled(8, 8, 1000u16)).unwrap();
    let o = vistir(&[
        "fuse",
        "--vis",
        s(&wide),
        "--tir",
        s(&t),
        "--method",
        "tsifsd",
        "--out",
        s(&out),
    ]);
    assert_refused(&o, &out, "16-bit");

    let bytes = std::fs::read(&v).unwrap();
    let truncated = dir.path().join("truncated.png");
    std::fs::write(&truncated, &bytes[..bytes.len() / 3]).unwrap();
    let o = vistir(&["image", "clahe", s(&truncated), s(&out)]);
    assert_refused(&o, &out, "truncated.png");
    let empty = dir.path().join("empty.png");
    std::fs::write(&empty, b"").unwrap();
    let o = vistir(&["image", "resize", s(&empty), s(&out), "--size", "4x4"]);
    assert_refused(&o, &out, "empty.png");
}
