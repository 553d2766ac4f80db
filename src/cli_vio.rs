//! `vistir vio`: the monocular VIO over a scenario, on one of the four image streams or on the
//! synthetic scene, writing the per-frame real-time estimates (TUM and CSV) into a folder that
//! appears only when complete.

use std::io::Write;
use std::path::{Path, PathBuf};

use anyhow::Context;
use indicatif::{ProgressBar, ProgressStyle};

use vistir::frames::{Cam, Pose, Target, Vector3};
use vistir::fusion::pipeline::{PreprocessParams, Registration, preprocess_pair, register_tir};
use vistir::imgproc::clahe::clahe_u8;
use vistir::imgproc::mask::{apply_mask, target_mask};
use vistir::imgproc::warp::Interpolation;
use vistir::imgproc::{Gray, GrayU8};
use vistir::io::image::read_gray_u8;
use vistir::io::{StagedDir, tum};
use vistir::render::cloudsat;
use vistir::render::pipeline::{Bands, ScenarioRenderer};
use vistir::scenario::{DEFAULT_SCENARIO, Scenario, TruthSeries};
use vistir::slam::FrameEstimate;
use vistir::slam::preintegration::PreintegrationParams;
use vistir::slam::synthetic::{ImuMode, SyntheticParams, SyntheticScene, initial_from_truth};
use vistir::slam::vio::{Vio, VioParams};

use crate::cli_render::parse_frames;
use crate::{Failure, generate_with_progress, input_error, write_file};

/// Which stream the VIO runs on.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum Modality {
    Vis,
    Tir,
    Tsifsd,
    Adf,
    /// Exact projections of landmarks on a bus-sized box (no images).
    Synthetic,
}

impl Modality {
    fn name(self) -> &'static str {
        match self {
            Modality::Vis => "vis",
            Modality::Tir => "tir",
            Modality::Tsifsd => "tsifsd",
            Modality::Adf => "adf",
            Modality::Synthetic => "synthetic",
        }
    }
}

#[derive(clap::Args)]
pub struct VioArgs {
    /// A built-in scenario name or a path to a scenario TOML file.
    #[arg(long, short, default_value = DEFAULT_SCENARIO)]
    scenario: String,
    /// The image stream (or `synthetic`: the synthetic scene, no rendering).
    #[arg(long, short, value_enum)]
    modality: Modality,
    /// Output folder (created; must not exist unless --overwrite).
    #[arg(long, short)]
    out: PathBuf,
    /// Frames to run: `A..B` (B excluded), `A..=B`, or one index `N`; all frames if absent.
    /// The VIO is anchored at the truth of the first.
    #[arg(long, short)]
    frames: Option<String>,
    /// Frames rendered by `vistir render` (DIR/vis/NNNNNN.png, DIR/tir/NNNNNN.png); rendered
    /// on the fly when absent.
    #[arg(long)]
    images: Option<PathBuf>,
    /// Replace an existing output folder once the new one is complete.
    #[arg(long)]
    overwrite: bool,
    /// Synthetic scene: pixel noise σ, px.
    #[arg(long, default_value_t = 0.5)]
    pixel_noise: f64,
    /// Synthetic scene: landmarks on the box.
    #[arg(long, default_value_t = 400)]
    landmarks: usize,
    /// Use the true IMU instead of the scenario's noisy one.
    #[arg(long)]
    true_imu: bool,
}

/// Columns of `estimate.csv`; `reloc_inliers` is the PnP inlier count of a relocalisation
/// against the map on that frame (0: none; always 0 on the synthetic modality, which has no
/// images to describe).
pub const ESTIMATE_HEADER: &str = "frame,t,x,y,z,qx,qy,qz,qw,tracking_ok,n_inliers,n_landmarks,position_error_m,rotation_error_deg,reloc_inliers";

/// What a run produced, per frame.
struct RunOutput {
    estimates: Vec<FrameEstimate>,
    /// PnP inliers of a relocalisation on the frame (0: none).
    reloc_inliers: Vec<usize>,
    /// Wall clock of each frame's VIO call, ms.
    latency_ms: Vec<f64>,
}

pub fn run_vio(args: VioArgs) -> Result<(), Failure> {
    let scenario = Scenario::resolve(&args.scenario).map_err(input_error)?;
    let frames = match &args.frames {
        Some(f) => parse_frames(f, scenario.frame_count()).map_err(input_error)?,
        None => 0..scenario.frame_count(),
    };
    if let Some(dir) = &args.images {
        check_images(dir, args.modality, frames.start).map_err(input_error)?;
    }
    if !(args.pixel_noise.is_finite() && args.pixel_noise >= 0.0) {
        return Err(input_error(anyhow::anyhow!(
            "--pixel-noise must be a finite number ≥ 0, got {}",
            args.pixel_noise
        )));
    }
    let params = VioParams {
        preintegration: PreintegrationParams::from_imu_noise(
            &scenario.imu,
            scenario.timing.imu_rate_hz,
            Vector3::zeros(),
        )
        .with_context(|| format!("scenario `{}`: [imu]", scenario.name))
        .map_err(input_error)?,
        ..VioParams::default()
    };
    let staged = StagedDir::create(&args.out, args.overwrite).map_err(input_error)?;
    // The whole scenario's truth, as `vistir render` used it (its fitted initial velocity
    // depends on the duration, so a shortened run would be a slightly different trajectory).
    let truth = generate_with_progress(&scenario)
        .with_context(|| args.scenario.clone())
        .map_err(input_error)?;
    let started = std::time::Instant::now();
    let run = match args.modality {
        Modality::Synthetic => run_synthetic(&args, &scenario, &truth, params, frames.clone())?,
        m => run_images(&args, m, &scenario, &truth, params, frames.clone())?,
    };
    let seconds = started.elapsed().as_secs_f64();
    write_outputs(
        &staged,
        &scenario,
        &truth,
        &run,
        frames.start,
        args.modality,
        seconds,
    )?;
    let dest = staged.commit()?;
    let estimates = &run.estimates;
    let ok = estimates.iter().filter(|e| e.tracking_ok).count();
    eprintln!(
        "wrote {} ({} frames, tracking {ok}/{}, {:.2} frames/s)",
        dest.display(),
        estimates.len(),
        estimates.len(),
        estimates.len() as f64 / seconds
    );
    Ok(())
}

/// The images folder must hold the modality's first frame (TSIFSD and ADF need both bands).
fn check_images(dir: &Path, modality: Modality, first: usize) -> anyhow::Result<()> {
    anyhow::ensure!(
        dir.is_dir(),
        "--images {}: not a folder (expected the output of `vistir render`)",
        dir.display()
    );
    let bands: &[&str] = match modality {
        Modality::Vis => &["vis"],
        Modality::Tir => &["tir"],
        Modality::Tsifsd | Modality::Adf => &["vis", "tir"],
        Modality::Synthetic => &[],
    };
    for band in bands {
        let f = dir.join(band).join(format!("{first:06}.png"));
        anyhow::ensure!(
            f.is_file(),
            "--images {}: {} is missing (render the frames with `vistir render --band {}`)",
            dir.display(),
            f.display(),
            if bands.len() == 2 { "both" } else { band }
        );
    }
    Ok(())
}

fn progress(len: usize, msg: String) -> ProgressBar {
    let bar = ProgressBar::new(len as u64);
    bar.set_style(
        ProgressStyle::with_template("{msg} [{bar:40}] {pos}/{len} frames ({per_sec}, {eta})")
            .expect("static template")
            .progress_chars("=> "),
    );
    bar.set_message(msg);
    bar
}

fn run_synthetic(
    args: &VioArgs,
    scenario: &Scenario,
    truth: &TruthSeries,
    params: VioParams,
    frames: std::ops::Range<usize>,
) -> Result<RunOutput, Failure> {
    let scene = SyntheticScene::new(
        SyntheticParams {
            pixel_noise_px: args.pixel_noise,
            n_landmarks: args.landmarks,
            seed: scenario.seeds.render,
            imu: if args.true_imu {
                ImuMode::Truth
            } else {
                ImuMode::Simulated {
                    noise: scenario.imu.clone(),
                    seed: scenario.seeds.imu,
                }
            },
            ..SyntheticParams::default()
        },
        scenario.cameras.vis.intrinsics(),
        truth,
    )
    .map_err(input_error)?;
    let first = frames.start;
    let mut vio = Vio::new(
        params,
        *scene.intrinsics(),
        initial_from_truth(&scene.frames()[first]),
    )?;
    vio.push_imu(scene.imu_between(first, first))?;
    let bar = progress(
        frames.len(),
        format!("VIO on {} (synthetic)", scenario.name),
    );
    let mut out = Vec::with_capacity(frames.len());
    let mut latency_ms = Vec::with_capacity(frames.len());
    for k in frames {
        if k > first {
            vio.push_imu(&scene.imu_between(k - 1, k)[1..])?;
        }
        let obs = scene.observations(k)?;
        let start = std::time::Instant::now();
        let est = vio
            .push_observations(&obs)
            .with_context(|| format!("frame {k}"))?;
        latency_ms.push(start.elapsed().as_secs_f64() * 1e3);
        out.push(est);
        bar.inc(1);
    }
    bar.finish_and_clear();
    // Observations carry no image: no descriptors, no relocalisation.
    let reloc_inliers = vec![0; out.len()];
    Ok(RunOutput {
        estimates: out,
        reloc_inliers,
        latency_ms,
    })
}

/// Mask and CLAHE of one frame (the paper's preprocessing, `fusion::pipeline`'s parameters).
fn condition(src: &GrayU8, p: &PreprocessParams) -> anyhow::Result<(GrayU8, GrayU8)> {
    let mask = target_mask(src, &p.mask)?;
    let mut masked = Gray::new(0, 0);
    apply_mask(src, &mask, &mut masked)?;
    let mut out = Gray::new(0, 0);
    clahe_u8(&masked, &p.clahe, &mut out)?;
    Ok((out, mask))
}

/// The stream the VIO sees, on the VIS grid, and its mask (for the fusions: where either
/// camera sees the target).
fn stream(
    modality: Modality,
    vis: Option<&GrayU8>,
    tir: Option<&GrayU8>,
    reg: &Registration,
    p: &PreprocessParams,
) -> anyhow::Result<(GrayU8, GrayU8)> {
    let need = |img: Option<&GrayU8>, band: &str| -> anyhow::Result<GrayU8> {
        img.cloned()
            .ok_or_else(|| anyhow::anyhow!("the {band} frame is missing"))
    };
    Ok(match modality {
        Modality::Vis => condition(&need(vis, "VIS")?, p)?,
        Modality::Tir => {
            let (img, mask) = condition(&need(tir, "TIR")?, p)?;
            (
                register_tir(&img, reg, p.registration)?,
                register_tir(&mask, reg, Interpolation::Nearest)?,
            )
        }
        Modality::Tsifsd | Modality::Adf => {
            let s = preprocess_pair(&need(vis, "VIS")?, &need(tir, "TIR")?, reg, p)?;
            let mut mask = s.vis_mask.clone();
            for (m, t) in mask.data_mut().iter_mut().zip(s.tir_mask.data()) {
                *m = (*m).max(*t);
            }
            let img = if modality == Modality::Tsifsd {
                s.tsifsd
            } else {
                s.adf
            };
            (img, mask)
        }
        Modality::Synthetic => unreachable!("the synthetic scene has no images"),
    })
}

fn run_images(
    args: &VioArgs,
    modality: Modality,
    scenario: &Scenario,
    truth: &TruthSeries,
    params: VioParams,
    frames: std::ops::Range<usize>,
) -> Result<RunOutput, Failure> {
    let bands = match modality {
        Modality::Vis => Bands::Vis,
        Modality::Tir => Bands::Tir,
        _ => Bands::Both,
    };
    let renderer = match &args.images {
        Some(_) => None,
        None => Some(
            ScenarioRenderer::new(scenario, truth, cloudsat())
                .with_context(|| format!("scenario `{}`", scenario.name))
                .map_err(input_error)?,
        ),
    };
    let vis_k = scenario.cameras.vis.intrinsics();
    let reg = Registration {
        vis_width: vis_k.width as usize,
        vis_height: vis_k.height as usize,
        vis_from_tir: scenario.cameras.vis_from_tir_homography(),
    };
    let pre = PreprocessParams::default();
    let first = frames.start;
    let mut vio = Vio::new(params, vis_k, initial_from_truth(&truth.frames[first]))?;
    let imu = measured_imu(scenario, truth, args.true_imu);
    let per = truth.imu_per_frame;
    let bar = progress(
        frames.len(),
        format!("VIO on {} ({})", scenario.name, modality.name()),
    );
    let mut out = Vec::with_capacity(frames.len());
    let mut latency_ms = Vec::with_capacity(frames.len());
    let mut reloc = Vec::with_capacity(frames.len());
    for k in frames {
        let (vis, tir) = match (&renderer, &args.images) {
            (Some(r), _) => {
                let f = r.render(k, bands)?;
                (f.vis.map(|b| b.sensor.image), f.tir.map(|b| b.sensor.image))
            }
            (None, Some(dir)) => {
                let read = |band: &str| -> Result<Option<GrayU8>, Failure> {
                    let on = match band {
                        "vis" => bands.vis(),
                        _ => bands.tir(),
                    };
                    if !on {
                        return Ok(None);
                    }
                    let path = dir.join(band).join(format!("{k:06}.png"));
                    read_gray_u8(&path)
                        .with_context(|| format!("frame {k}"))
                        .map(Some)
                        .map_err(input_error)
                };
                (read("vis")?, read("tir")?)
            }
            (None, None) => unreachable!("a renderer exists without --images"),
        };
        let (img, mask) = stream(modality, vis.as_ref(), tir.as_ref(), &reg, &pre)
            .with_context(|| format!("frame {k}"))?;
        let samples = if k == first {
            &imu[k * per..=k * per]
        } else {
            &imu[(k - 1) * per + 1..=k * per]
        };
        let start = std::time::Instant::now();
        let est = vio
            .push_frame(truth.frames[k].t, &img, Some(&mask), samples)
            .with_context(|| format!("frame {k}"))?;
        latency_ms.push(start.elapsed().as_secs_f64() * 1e3);
        out.push(est);
        reloc.push(vio.last_stats().reloc_inliers);
        bar.inc(1);
    }
    bar.finish_and_clear();
    Ok(RunOutput {
        estimates: out,
        reloc_inliers: reloc,
        latency_ms,
    })
}

/// The scenario's IMU as measured (its noise table and seed), or the truth's.
fn measured_imu(
    scenario: &Scenario,
    truth: &TruthSeries,
    true_imu: bool,
) -> Vec<vistir::imu::ImuSample> {
    let t = truth.imu();
    if true_imu {
        return t;
    }
    vistir::imu::ImuSimulator::new(
        scenario.imu.clone(),
        scenario.timing.imu_rate_hz,
        scenario.seeds.imu,
    )
    .measure_all(&t)
}

/// Median, 90th and 99th percentile (nearest rank) and maximum of per-frame latencies, ms.
fn latency_summary(ms: &[f64]) -> serde_json::Value {
    if ms.is_empty() {
        return serde_json::Value::Null;
    }
    let mut s = ms.to_vec();
    s.sort_by(f64::total_cmp);
    let q = |p: f64| s[((s.len() - 1) as f64 * p).round() as usize];
    serde_json::json!({
        "median": q(0.5),
        "p90": q(0.9),
        "p99": q(0.99),
        "max": s[s.len() - 1],
    })
}

fn errors(est: &Pose<Target, Cam>, truth: &Pose<Target, Cam>) -> (f64, f64) {
    let dp = est.translation().distance(&truth.translation());
    let dr = (est.rotation().inverse() * truth.rotation())
        .angle()
        .to_degrees();
    (dp, dr)
}

fn write_outputs(
    dir: &StagedDir,
    scenario: &Scenario,
    truth: &TruthSeries,
    run: &RunOutput,
    first: usize,
    modality: Modality,
    seconds: f64,
) -> anyhow::Result<()> {
    let (estimates, reloc_inliers) = (&run.estimates, &run.reloc_inliers);
    write_file(&dir.join("estimate.tum"), |w| {
        tum::write_tum(w, estimates.iter().map(|e| (e.t, e.target_from_cam)))
    })?;
    write_file(&dir.join("truth.tum"), |w| {
        tum::write_tum(
            w,
            truth.frames[first..first + estimates.len()]
                .iter()
                .map(|t| (t.t, t.target_from_cam)),
        )
    })?;
    let mut errs = Vec::with_capacity(estimates.len());
    write_file(&dir.join("estimate.csv"), |w| {
        writeln!(w, "{ESTIMATE_HEADER}")?;
        for (i, e) in estimates.iter().enumerate() {
            let k = first + i;
            let p = e.target_from_cam.translation().raw();
            let q = e.target_from_cam.rotation().quaternion();
            let s = if q.w < 0.0 { -1.0 } else { 1.0 };
            let (dp, dr) = errors(&e.target_from_cam, &truth.frames[k].target_from_cam);
            errs.push((dp, dr));
            writeln!(
                w,
                "{k},{:.6},{:.9},{:.9},{:.9},{:.12},{:.12},{:.12},{:.12},{},{},{},{dp:.9},{dr:.9},{}",
                e.t,
                p.x,
                p.y,
                p.z,
                s * q.i,
                s * q.j,
                s * q.k,
                s * q.w,
                u8::from(e.tracking_ok),
                e.n_inliers,
                e.n_landmarks,
                reloc_inliers.get(i).copied().unwrap_or(0)
            )?;
        }
        Ok(())
    })?;
    let n = errs.len().max(1) as f64;
    let summary = serde_json::json!({
        "scenario": scenario.name,
        "modality": modality.name(),
        "frames": [first, first + estimates.len()],
        "tracking_ok_fraction": estimates.iter().filter(|e| e.tracking_ok).count() as f64 / n,
        "mean_inliers": estimates.iter().map(|e| e.n_inliers).sum::<usize>() as f64 / n,
        "mean_landmarks": estimates.iter().map(|e| e.n_landmarks).sum::<usize>() as f64 / n,
        "relocalisations": reloc_inliers.iter().filter(|&&r| r > 0).count(),
        "position_error_m": {
            "mean": errs.iter().map(|e| e.0).sum::<f64>() / n,
            "max": errs.iter().map(|e| e.0).fold(0.0, f64::max),
        },
        "rotation_error_deg": {
            "mean": errs.iter().map(|e| e.1).sum::<f64>() / n,
            "max": errs.iter().map(|e| e.1).fold(0.0, f64::max),
        },
        "seconds": seconds,
        // Wall clock of each frame's VIO call (frontend + backend; the synthetic scene has no
        // frontend), not of reading or conditioning the images. Timing, so not reproducible.
        "latency_ms": latency_summary(&run.latency_ms),
        "vistir_version": env!("CARGO_PKG_VERSION"),
    });
    std::fs::write(
        dir.join("vio.json"),
        serde_json::to_string_pretty(&summary)?,
    )?;
    // Apart from estimate.csv, which is reproducible: timings are not.
    write_file(&dir.join("latency.csv"), |w| {
        writeln!(w, "frame,latency_ms")?;
        for (i, ms) in run.latency_ms.iter().enumerate() {
            writeln!(w, "{},{ms:.3}", first + i)?;
        }
        Ok(())
    })?;
    Ok(())
}
