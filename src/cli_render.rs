//! `vistir render`: a scenario's frames from both cameras, written as PNG files with the truth
//! of those frames and a contact sheet.

use std::io::Write;
use std::ops::Range;
use std::path::PathBuf;

use anyhow::Context;
use indicatif::{ProgressBar, ProgressStyle};

use vistir::io::image::{write_png_u8, write_png_u16};
use vistir::io::{StagedDir, csv};
use vistir::render::pipeline::{Bands, ScenarioRenderer};
use vistir::render::{cloudsat, load_obj};
use vistir::report::contact_sheet::{Column, contact_sheet};
use vistir::scenario::{DEFAULT_SCENARIO, Scenario};

use crate::{Failure, generate_with_progress, input_error, write_file};

/// Minutes between the contact sheet's columns (the paper's image-sequence table).
pub const SHEET_STEP_MIN: f64 = 11.5;

#[derive(clap::Args)]
pub struct RenderArgs {
    /// A built-in scenario name or a path to a scenario TOML file.
    #[arg(long, short, default_value = DEFAULT_SCENARIO)]
    scenario: String,
    /// Frames to render: `A..B` (B excluded), `A..=B`, or one index `N`; all frames if absent.
    #[arg(long, short)]
    frames: Option<String>,
    /// Which cameras.
    #[arg(long, short, value_enum, default_value = "both")]
    band: Bands,
    /// Output folder (created; must not exist unless --overwrite).
    #[arg(long, short)]
    out: PathBuf,
    /// Replace an existing output folder once the new one is complete.
    #[arg(long)]
    overwrite: bool,
    /// A target model: an OBJ file with its sidecar TOML beside it (default: the built-in
    /// CloudSat-like model).
    #[arg(long)]
    target: Option<PathBuf>,
    /// Samples per pixel (overrides the scenario's `render.samples_per_pixel`).
    #[arg(long)]
    spp: Option<u32>,
}

/// Parses `A..B`, `A..=B` or `N` against a scenario of `count` frames.
pub fn parse_frames(text: &str, count: usize) -> anyhow::Result<Range<usize>> {
    let num = |s: &str| -> anyhow::Result<usize> {
        s.trim()
            .parse::<usize>()
            .with_context(|| format!("--frames `{text}`: `{s}` is not a frame index"))
    };
    let range = if let Some((a, b)) = text.split_once("..=") {
        num(a)?..num(b)? + 1
    } else if let Some((a, b)) = text.split_once("..") {
        num(a)?..num(b)?
    } else {
        let n = num(text)?;
        n..n + 1
    };
    anyhow::ensure!(
        range.start < range.end,
        "--frames `{text}`: the range is empty"
    );
    anyhow::ensure!(
        range.end <= count,
        "--frames `{text}`: the scenario has frames 0..{count}"
    );
    Ok(range)
}

pub fn run_render(args: RenderArgs) -> Result<(), Failure> {
    let mut scenario = Scenario::resolve(&args.scenario).map_err(input_error)?;
    if let Some(spp) = args.spp {
        if spp == 0 {
            return Err(input_error(anyhow::anyhow!("--spp must be at least 1")));
        }
        scenario.render.samples_per_pixel = spp;
    }
    let frames = match &args.frames {
        Some(f) => parse_frames(f, scenario.frame_count()).map_err(input_error)?,
        None => 0..scenario.frame_count(),
    };
    let target = match &args.target {
        Some(path) => load_obj(path).map_err(input_error)?,
        None => cloudsat(),
    };
    let staged = StagedDir::create(&args.out, args.overwrite).map_err(input_error)?;
    let truth = generate_with_progress(&scenario)
        .with_context(|| args.scenario.clone())
        .map_err(input_error)?;
    let started = std::time::Instant::now();
    let renderer = ScenarioRenderer::new(&scenario, &truth, target)
        .with_context(|| format!("scenario `{}`", scenario.name))
        .map_err(input_error)?;
    tracing::info!(
        seconds = started.elapsed().as_secs_f64(),
        "thermal model and sensors ready"
    );
    for (band, on) in [("vis", args.band.vis()), ("tir", args.band.tir())] {
        if on {
            std::fs::create_dir_all(staged.join(band).join("raw"))?;
        }
    }
    let bar = ProgressBar::new(frames.len() as u64);
    bar.set_style(
        ProgressStyle::with_template("{msg} [{bar:40}] {pos}/{len} frames ({per_sec}, {eta})")
            .expect("static template")
            .progress_chars("=> "),
    );
    bar.set_message(format!("rendering {}", scenario.name));
    let frame_s = 1.0 / scenario.timing.image_rate_hz;
    let mut sheet: Vec<(
        f64,
        Option<vistir::imgproc::image::GrayU8>,
        Option<vistir::imgproc::image::GrayU8>,
    )> = Vec::new();
    let mut stats = Vec::new();
    let mut next_sheet_min =
        (frames.start as f64 * frame_s / 60.0 / SHEET_STEP_MIN).ceil() * SHEET_STEP_MIN;
    for k in frames.clone() {
        let out = renderer.render(k, args.band)?;
        let name = format!("{k:06}.png");
        let mut row = serde_json::json!({ "frame": k, "t_s": truth.frames[k].t });
        for (band, frame) in [("vis", &out.vis), ("tir", &out.tir)] {
            let Some(f) = frame else { continue };
            write_png_u8(&staged.join(band).join(&name), &f.sensor.image)?;
            write_png_u16(&staged.join(band).join("raw").join(&name), &f.sensor.raw)?;
            let covered = f
                .traced
                .coverage
                .data()
                .iter()
                .filter(|&&c| c > 0.0)
                .count();
            let mean8 = f.sensor.image.data().iter().map(|&v| v as f64).sum::<f64>()
                / f.sensor.image.data().len() as f64;
            row[band] = serde_json::json!({
                "target_pixels": covered,
                "mean_dn8": mean8,
                "saturated_pixels": f.sensor.saturated_pixels,
            });
        }
        stats.push(row);
        let minutes = truth.frames[k].t / 60.0;
        if minutes + 0.5 * frame_s / 60.0 >= next_sheet_min {
            sheet.push((
                minutes,
                out.vis.as_ref().map(|f| f.sensor.image.clone()),
                out.tir.as_ref().map(|f| f.sensor.image.clone()),
            ));
            next_sheet_min += SHEET_STEP_MIN;
        }
        bar.inc(1);
    }
    bar.finish_and_clear();
    let seconds = started.elapsed().as_secs_f64();
    write_file(&staged.join("truth.csv"), |w| {
        csv::write_truth_csv(w, &truth.frames[frames.clone()])
    })?;
    let thermal = renderer.thermal();
    write_file(&staged.join("thermal.csv"), |w| {
        write!(w, "frame,t_s")?;
        for n in thermal.node_names() {
            write!(w, ",{n}_k")?;
        }
        writeln!(w)?;
        for k in frames.clone() {
            write!(w, "{k},{}", truth.frames[k].t)?;
            for t in thermal.temperatures(k) {
                write!(w, ",{t:.4}")?;
            }
            writeln!(w)?;
        }
        Ok(())
    })?;
    if !sheet.is_empty() {
        let cols: Vec<Column> = sheet
            .iter()
            .map(|(m, v, t)| Column {
                minutes: *m,
                vis: v.as_ref(),
                tir: t.as_ref(),
            })
            .collect();
        write_png_u8(&staged.join("contact_sheet.png"), &contact_sheet(&cols))?;
    }
    std::fs::write(
        staged.join("scenario.toml"),
        toml::to_string_pretty(&scenario)?,
    )?;
    let summary = serde_json::json!({
        "scenario": scenario.name,
        "frames": [frames.start, frames.end],
        "band": format!("{:?}", args.band).to_lowercase(),
        "samples_per_pixel": scenario.render.samples_per_pixel,
        "target": args.target.as_ref().map_or("cloudsat (built in)".to_string(), |p| p.display().to_string()),
        "triangles": renderer.scene().target.mesh.triangles.len(),
        "seconds": seconds,
        "frames_per_second": frames.len() as f64 / seconds,
        "per_frame": stats,
        "vistir_version": env!("CARGO_PKG_VERSION"),
    });
    std::fs::write(
        staged.join("render.json"),
        serde_json::to_string_pretty(&summary)?,
    )?;
    let dest = staged.commit()?;
    eprintln!(
        "wrote {} ({} frames, {:.2} frames/s)",
        dest.display(),
        frames.len(),
        frames.len() as f64 / seconds
    );
    Ok(())
}
