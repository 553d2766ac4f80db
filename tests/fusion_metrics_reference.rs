//! VIFB's thirteen fusion metrics (`vistir::fusion::metrics`) against
//! `reference/fusion_metrics.py`, a NumPy/SciPy transcription of VIFB's MATLAB.
//!
//! The image triples are deterministic (ChaCha8 with fixed seeds) and cover: independent noise,
//! space scenes (black background, a Lambert-lit target in VIS and a warm target in TIR), a
//! fused image equal to one input, a low-contrast scene (MI's and Qcb's min-max normalisation),
//! a smooth textured scene, and sizes odd and even, powers of two and not (the DFT's two paths;
//! Qcv's zero-padded partial 16×16 blocks). All cases go to Python in one call.
//!
//! Tolerance: every metric within [`REL_TOL`] relative to the reference, or [`ABS_FLOOR`]
//! absolute where the value is near zero. Measured worst relative differences over these 12
//! cases (numpy 1.26.4, scipy 1.17.1; run with `--nocapture` to see the table): RMSE and SF 0;
//! PSNR 1e-16; CE 9e-16; Qcv 5e-16; EN 4e-15; Qabf 1e-14; EI 2e-14; AG, SD and SSIM 2e-13
//! (summation order over up to 16k pixels; SSIM's separable window); MI 1.5e-12 (sums over the
//! 65 536-bin joint histogram); Qcb 4e-11 (vistir's own DFT vs pocketfft, and the real part vs
//! MATLAB's complex `abs`, amplified by the contrast ratio where the σ = 4 response is small).
//! The tolerance is 1e-6 so that it guards the definitions, not the last bits of the
//! arithmetic: a changed branch or constant moves these metrics by 1e-4 or more (checked by
//! mutating Qabf's `gA == gF` branch: 3e-4 to 5e-4; Qcv's CSF scale: 4e-3 to 9e-2), and
//! [`the_comparison_detects_a_changed_image`] shows every metric reacting by more than 1e-6 to
//! a one-grey-level change in a third of the pixels.

mod common;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use vistir::fusion::metrics::{FusionMetrics, fusion_metrics};
use vistir::imgproc::GrayU8;

/// Relative tolerance against the transcription (see the module doc for what was measured).
const REL_TOL: f64 = 1e-6;
/// Absolute floor for values near 0: SSIM terms and Qabf/Qcb are O(1) quantities (a mean of
/// per-pixel scores in [−1, 1]), CE is a KL divergence in bits; 1e-9 is 1e-6 of 1e-3, far
/// below any value a definition change would produce.
const ABS_FLOOR: f64 = 1e-9;

struct Case {
    name: String,
    vis: GrayU8,
    tir: GrayU8,
    fused: GrayU8,
}

fn clamp_u8(v: f64) -> u8 {
    v.round().clamp(0.0, 255.0) as u8
}

fn noise(w: usize, h: usize, rng: &mut ChaCha8Rng) -> GrayU8 {
    GrayU8::from_fn(w, h, |_, _| rng.random::<u8>())
}

/// A space scene: black background, a disc of radius `r` at (`cx`, `cy`). VIS: Lambert shading
/// from the Sun direction (terminator inside the disc) plus faint read noise; TIR: a warm disc
/// (hotter at the centre) on a cold, slightly noisy background with column offsets.
fn space_scene(w: usize, h: usize, cx: f64, cy: f64, r: f64, seed: u64) -> (GrayU8, GrayU8) {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let sun = {
        let s: [f64; 3] = [0.6, -0.3, 0.74];
        let n = (s[0] * s[0] + s[1] * s[1] + s[2] * s[2]).sqrt();
        [s[0] / n, s[1] / n, s[2] / n]
    };
    let col_offset: Vec<f64> = (0..w).map(|_| rng.random_range(-1.5..1.5)).collect();
    let mut vis = GrayU8::new(w, h);
    let mut tir = GrayU8::new(w, h);
    for y in 0..h {
        for (x, &offset) in col_offset.iter().enumerate() {
            let (dx, dy) = ((x as f64 - cx) / r, (y as f64 - cy) / r);
            let rho2 = dx * dx + dy * dy;
            let read: f64 = rng.random_range(-1.0..1.0);
            if rho2 < 1.0 {
                let nz = (1.0 - rho2).sqrt();
                let lit = (dx * sun[0] + dy * sun[1] + nz * sun[2]).max(0.0);
                vis.set(x, y, clamp_u8(240.0 * lit + 4.0 * read));
                tir.set(x, y, clamp_u8(110.0 + 80.0 * nz + 20.0 * lit + 2.0 * read));
            } else {
                // Black space in VIS (exact zeros, with the odd hot pixel); cold space in TIR.
                let hot = rng.random_range(0..500) == 0;
                vis.set(x, y, if hot { 180 } else { 0 });
                tir.set(x, y, clamp_u8(6.0 + offset + 1.5 * read));
            }
        }
    }
    (vis, tir)
}

fn average(a: &GrayU8, b: &GrayU8, wa: f64) -> GrayU8 {
    GrayU8::from_fn(a.width(), a.height(), |x, y| {
        clamp_u8(wa * f64::from(a.get(x, y)) + (1.0 - wa) * f64::from(b.get(x, y)))
    })
}

fn maximum(a: &GrayU8, b: &GrayU8) -> GrayU8 {
    GrayU8::from_fn(a.width(), a.height(), |x, y| a.get(x, y).max(b.get(x, y)))
}

fn cases() -> Vec<Case> {
    let mut out = Vec::new();
    let mut push = |name: &str, vis: GrayU8, tir: GrayU8, fused: GrayU8| {
        out.push(Case {
            name: format!("{name}_{}x{}", vis.width(), vis.height()),
            vis,
            tir,
            fused,
        });
    };

    // Independent noise, three sizes (even, odd/prime, power of two).
    for (i, (w, h)) in [(64, 48), (97, 61), (128, 128)].into_iter().enumerate() {
        let mut rng = ChaCha8Rng::seed_from_u64(100 + i as u64);
        let (v, t, f) = (
            noise(w, h, &mut rng),
            noise(w, h, &mut rng),
            noise(w, h, &mut rng),
        );
        push("noise", v, t, f);
    }
    // Noise where the fused image is the TIR input.
    {
        let mut rng = ChaCha8Rng::seed_from_u64(200);
        let (v, t) = (noise(64, 48, &mut rng), noise(64, 48, &mut rng));
        push("noise_fused_is_tir", v, t.clone(), t);
    }
    // Space scenes fused by a weighted average and by the maximum.
    for (i, (w, h, r)) in [(64, 48, 14.0), (97, 61, 22.0), (128, 128, 40.0)]
        .into_iter()
        .enumerate()
    {
        let (v, t) = space_scene(w, h, w as f64 * 0.45, h as f64 * 0.55, r, 300 + i as u64);
        let f = if i == 1 {
            maximum(&v, &t)
        } else {
            average(&v, &t, 0.6)
        };
        push(if i == 1 { "space_max" } else { "space_avg" }, v, t, f);
    }
    // Space scene where the fused image is the VIS input; a small far target (128×96).
    {
        let (v, t) = space_scene(97, 61, 50.0, 30.0, 18.0, 400);
        push("space_fused_is_vis", v.clone(), t, v);
        let (v, t) = space_scene(128, 96, 70.0, 40.0, 6.0, 401);
        let f = average(&v, &t, 0.5);
        push("space_far", v, t, f);
    }
    // Low contrast (grey levels 100..=112): MI's and Qcb/Qcv's min-max normalisation matter.
    {
        let mut rng = ChaCha8Rng::seed_from_u64(500);
        let (w, h) = (80, 50);
        let v = GrayU8::from_fn(w, h, |x, _| 100 + (x / 8) as u8 + rng.random_range(0..2));
        let t = GrayU8::from_fn(w, h, |_, y| 104 + (y / 7) as u8);
        let f = average(&v, &t, 0.5);
        push("low_contrast", v, t, f);
    }
    // A smooth textured scene (tall, odd): sinusoids plus a little noise.
    {
        let mut rng = ChaCha8Rng::seed_from_u64(600);
        let (w, h) = (61, 97);
        let v = GrayU8::from_fn(w, h, |x, y| {
            clamp_u8(
                128.0
                    + 90.0 * (x as f64 * 0.21).sin() * (y as f64 * 0.13).cos()
                    + rng.random_range(-3.0..3.0),
            )
        });
        let t = GrayU8::from_fn(w, h, |x, y| {
            let (dx, dy) = (x as f64 - 30.0, y as f64 - 60.0);
            clamp_u8(40.0 + 180.0 * (-(dx * dx + dy * dy) / 300.0).exp())
        });
        let f = average(&v, &t, 0.4);
        push("smooth", v, t, f);
    }
    out
}

fn image_json(img: &GrayU8) -> serde_json::Value {
    serde_json::Value::from(img.data().to_vec())
}

fn reference_value(v: &serde_json::Value, what: &str) -> f64 {
    match v {
        serde_json::Value::Number(n) => n.as_f64().expect("f64"),
        serde_json::Value::String(s) if s == "inf" => f64::INFINITY,
        serde_json::Value::String(s) if s == "-inf" => f64::NEG_INFINITY,
        serde_json::Value::String(s) if s == "nan" => f64::NAN,
        other => panic!("{what}: unexpected reference value {other}"),
    }
}

fn named(m: &FusionMetrics) -> [(&'static str, f64); 13] {
    [
        ("en", m.en),
        ("ce", m.ce),
        ("mi", m.mi),
        ("psnr", m.psnr),
        ("rmse", m.rmse),
        ("ssim", m.ssim),
        ("sd", m.sd),
        ("ag", m.ag),
        ("ei", m.ei),
        ("sf", m.sf),
        ("qabf", m.qabf),
        ("qcb", m.qcb),
        ("qcv", m.qcv),
    ]
}

/// `|got − want| / max(|want|, ABS_FLOOR / REL_TOL)`, so that passing means
/// `|got − want| ≤ max(REL_TOL·|want|, ABS_FLOOR)`.
fn scaled_error(got: f64, want: f64) -> f64 {
    if got == want {
        return 0.0; // also equal infinities
    }
    (got - want).abs() / want.abs().max(ABS_FLOOR / REL_TOL)
}

#[test]
fn all_thirteen_metrics_match_the_vifb_transcription() {
    let cases = cases();
    assert!(cases.len() >= 10);
    let input = serde_json::json!({
        "cases": cases.iter().map(|c| serde_json::json!({
            "name": c.name,
            "width": c.fused.width(),
            "height": c.fused.height(),
            "vis": image_json(&c.vis),
            "tir": image_json(&c.tir),
            "fused": image_json(&c.fused),
        })).collect::<Vec<_>>()
    });
    let out = common::require_reference!("fusion_metrics.py", input);
    let results = out["results"].as_array().expect("results");
    assert_eq!(results.len(), cases.len());

    let mut worst: Vec<(&str, f64, String)> = Vec::new();
    let mut failures = Vec::new();
    for (case, reference) in cases.iter().zip(results) {
        assert_eq!(reference["name"], case.name.as_str());
        let ours = fusion_metrics(&case.vis, &case.tir, &case.fused).expect("metrics");
        for (i, (key, got)) in named(&ours).into_iter().enumerate() {
            let want = reference_value(&reference[key], key);
            assert!(
                want.is_finite(),
                "{}: reference {key} is {want}; pick a non-degenerate case",
                case.name
            );
            let err = scaled_error(got, want);
            if worst.len() <= i {
                worst.push((key, err, case.name.clone()));
            } else if err > worst[i].1 {
                worst[i] = (key, err, case.name.clone());
            }
            if err.is_nan() || err > REL_TOL {
                failures.push(format!(
                    "{}: {key} = {got:.17e}, reference {want:.17e} (rel {err:.2e})",
                    case.name
                ));
            }
        }
    }
    eprintln!("worst relative difference per metric vs reference/fusion_metrics.py:");
    for (key, err, name) in &worst {
        eprintln!("  {key:>5}: {err:.2e}  ({name})");
    }
    assert!(
        failures.is_empty(),
        "metrics differ from the VIFB transcription:\n{}",
        failures.join("\n")
    );
}

/// The transcription itself must be able to disagree: a fused image one grey level brighter
/// moves every metric that depends on it by far more than the tolerance.
#[test]
fn the_comparison_detects_a_changed_image() {
    let case = &cases()[4]; // space_avg_64x48
    let brighter = GrayU8::from_fn(case.fused.width(), case.fused.height(), |x, y| {
        case.fused
            .get(x, y)
            .saturating_add(if (x + y) % 3 == 0 { 1 } else { 0 })
    });
    let a = fusion_metrics(&case.vis, &case.tir, &case.fused).unwrap();
    let b = fusion_metrics(&case.vis, &case.tir, &brighter).unwrap();
    for ((key, x), (_, y)) in named(&a).into_iter().zip(named(&b)) {
        assert!(
            scaled_error(y, x) > REL_TOL,
            "{key} did not notice the change: {x} vs {y}"
        );
    }
}
