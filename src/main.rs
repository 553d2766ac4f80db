//! The `vistir` command line: a thin layer over the library.

use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::Context;
use clap::{Parser, Subcommand};
use indicatif::{ProgressBar, ProgressStyle};
use plotters::style::RGBColor;

use vistir::imu::ImuSimulator;
use vistir::io::{StagedDir, csv, tum};
use vistir::report::plots::{Line3, SecondaryAxis, Series, plot_series, plot_trajectory_3d};
use vistir::scenario::{BUILTIN, DEFAULT_SCENARIO, Scenario, TruthSeries, generate_truth};

/// mimalloc keeps freed memory for reuse: with the system allocator each rendered frame's
/// buffers (images, shadow grids, projected triangles; ≈ 20 MB) came back as fresh pages, and the
/// page faults took ≈ 12 % of a VIS frame's CPU time (`perf`, `benches/render.rs`).
#[global_allocator]
static ALLOCATOR: mimalloc::MiMalloc = mimalloc::MiMalloc;

mod cli_eval;
mod cli_features;
mod cli_image;
mod cli_render;
mod cli_vio;

/// vistir: a testbench for navigating an inspector spacecraft around a target satellite with
/// visible and thermal-infrared cameras, after the paper's six scenarios.
#[derive(Parser)]
#[command(
    name = "vistir",
    version,
    propagate_version = true,
    after_help = "Examples:
  vistir scenario list                      the paper's six scenarios
  vistir scenario show 15m-range            every value, defaults filled in, and derived ones
  vistir truth --out out/15m-range          ground truth of the default scenario
  vistir truth -s flyby -o out/flyby        ... of a built-in scenario
  vistir truth -s my.toml -o out/mine --overwrite

Exit codes: 0 success; 2 bad input (the message names the file, field and line); 1 other failures.
Set RUST_LOG=info for progress messages."
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// List or inspect scenarios (the paper's six are built in).
    Scenario {
        #[command(subcommand)]
        action: ScenarioAction,
    },
    /// Propagate a scenario and write its ground truth: truth.tum, truth.csv, imu.csv, plots.
    ///
    /// The output folder appears only when everything in it has been written; an existing
    /// folder is never touched unless --overwrite is given (and then replaced only at the end).
    Truth {
        /// A built-in scenario name or a path to a scenario TOML file.
        #[arg(long, short, default_value = DEFAULT_SCENARIO)]
        scenario: String,
        /// Output folder (created; must not exist unless --overwrite).
        #[arg(long, short)]
        out: PathBuf,
        /// Replace an existing output folder once the new one is complete.
        #[arg(long)]
        overwrite: bool,
        /// Skip the PNG/SVG plots.
        #[arg(long)]
        no_plots: bool,
    },
    /// The visual frontend on PNG files: ORB, Shi–Tomasi corners, KLT tracks and ORB matches,
    /// as a summary or (--json) every keypoint for comparison with other tools.
    Features {
        #[command(subcommand)]
        action: cli_features::FeaturesAction,
    },
    /// Trajectory errors with evo's semantics: APE and RPE of an estimate (TUM) against a
    /// reference (TUM), with evo's association and alignments.
    Eval {
        #[command(subcommand)]
        action: cli_eval::EvalAction,
    },
    /// Image kernels on PNG files: CLAHE and bicubic resize.
    Image {
        #[command(subcommand)]
        action: cli_image::ImageAction,
    },
    /// Fuse a VIS and a TIR image (TSIFSD or ADF), or score a fusion (`fuse metrics`).
    #[command(args_conflicts_with_subcommands = true, subcommand_negates_reqs = true)]
    Fuse {
        #[command(subcommand)]
        action: Option<cli_image::FuseAction>,
        #[command(flatten)]
        args: cli_image::FuseArgs,
    },
    /// Render a scenario's frames (VIS and/or TIR) with the target, the thermal model and the
    /// sensors: DIR/vis/NNNNNN.png, DIR/tir/NNNNNN.png (8-bit; 16-bit raw in raw/ beside them),
    /// truth.csv and thermal.csv of those frames, contact_sheet.png, render.json.
    ///
    /// The output folder appears only when everything in it has been written.
    Render(cli_render::RenderArgs),
    /// Run the monocular VIO on a scenario: the VIS, TIR, TSIFSD or ADF stream (frames from
    /// `vistir render --out DIR`, given with --images DIR), or the synthetic scene. Writes
    /// estimate.tum, estimate.csv (pose, tracking flag, inliers, landmarks, error against the
    /// truth), truth.tum and vio.json; the folder appears only when complete.
    Vio(cli_vio::VioArgs),
    /// The target: export the procedural CloudSat-like model as OBJ + MTL + sidecar TOML, or
    /// print a model's counts and bounds.
    Target {
        #[command(subcommand)]
        action: TargetAction,
    },
}

#[derive(Subcommand)]
enum TargetAction {
    /// Write DIR/cloudsat.obj, cloudsat.mtl and cloudsat.toml (the folder appears only when
    /// complete; an existing one is replaced only with --overwrite).
    Export {
        /// Output folder (created; must not exist unless --overwrite).
        #[arg(long, short)]
        out: PathBuf,
        /// Replace an existing output folder once the new one is complete.
        #[arg(long)]
        overwrite: bool,
    },
    /// Print triangle, part and material counts and bounds of FILE.obj (its sidecar FILE.toml
    /// beside it), or of the procedural model when no file is given.
    Show {
        /// An OBJ file with a sidecar TOML of the same name.
        file: Option<PathBuf>,
    },
}

#[derive(Subcommand)]
enum ScenarioAction {
    /// List the built-in scenarios.
    List,
    /// Print a scenario with every default filled in, and the values derived from it.
    Show {
        /// A built-in scenario name or a path to a scenario TOML file.
        scenario: String,
    },
}

/// An error and the exit code it deserves: 2 for bad input, 1 for everything else.
pub(crate) struct Failure {
    code: u8,
    error: anyhow::Error,
}

pub(crate) fn input_error(e: impl Into<anyhow::Error>) -> Failure {
    Failure {
        code: 2,
        error: e.into(),
    }
}

impl<E: Into<anyhow::Error>> From<E> for Failure {
    fn from(e: E) -> Self {
        Failure {
            code: 1,
            error: e.into(),
        }
    }
}

fn main() -> ExitCode {
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env()
                .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("warn")),
        )
        .with_writer(std::io::stderr)
        .with_ansi(std::io::IsTerminal::is_terminal(&std::io::stderr()))
        .init();
    let cli = Cli::parse();
    match run(cli) {
        Ok(()) => ExitCode::SUCCESS,
        Err(f) => {
            eprintln!("error: {:#}", f.error);
            ExitCode::from(f.code)
        }
    }
}

fn run(cli: Cli) -> Result<(), Failure> {
    match cli.command {
        Command::Scenario {
            action: ScenarioAction::List,
        } => {
            let mut out = std::io::stdout().lock();
            for (name, _) in BUILTIN {
                let s = Scenario::builtin(name).expect("listed built-in");
                writeln!(out, "{name:<28} {}", s.description)?;
            }
            Ok(())
        }
        Command::Scenario {
            action: ScenarioAction::Show { scenario },
        } => {
            let s = Scenario::resolve(&scenario).map_err(input_error)?;
            let mut out = std::io::stdout().lock();
            writeln!(out, "{}", toml::to_string_pretty(&s)?)?;
            writeln!(out, "# derived")?;
            writeln!(out, "{}", toml::to_string_pretty(&s.derived())?)?;
            Ok(())
        }
        Command::Features { action } => cli_features::run_features(action),
        Command::Eval { action } => cli_eval::run_eval(action),
        Command::Image { action } => cli_image::run_image(action),
        Command::Fuse { action, args } => cli_image::run_fuse(action, args),
        Command::Target { action } => run_target(action),
        Command::Render(args) => cli_render::run_render(args),
        Command::Vio(args) => cli_vio::run_vio(args),
        Command::Truth {
            scenario,
            out,
            overwrite,
            no_plots,
        } => {
            let s = Scenario::resolve(&scenario).map_err(input_error)?;
            tracing::info!(
                scenario = %s.name,
                frames = s.frame_count(),
                imu_samples = s.imu_sample_count(),
                "scenario resolved"
            );
            let staged = StagedDir::create(&out, overwrite).map_err(input_error)?;
            let started = std::time::Instant::now();
            // The scenario's own geometry can be impossible (the inspector on the target's z
            // axis, or at its centre): that is bad input too, so name where it came from.
            let truth = generate_with_progress(&s)
                .with_context(|| scenario.clone())
                .map_err(input_error)?;
            tracing::info!(
                seconds = started.elapsed().as_secs_f64(),
                "truth propagated"
            );
            write_truth_folder(&s, &truth, &staged, !no_plots)?;
            tracing::info!(staging = %staged.path().display(), "files written; moving into place");
            let dest = staged.commit()?;
            let (lo, hi) = range_extent(&truth);
            eprintln!(
                "wrote {} ({} frames, {} IMU samples, range {lo:.2}–{hi:.2} m)",
                dest.display(),
                truth.frames.len(),
                truth.samples.len()
            );
            Ok(())
        }
    }
}

fn run_target(action: TargetAction) -> Result<(), Failure> {
    use vistir::render::{cloudsat, load_obj, write_obj};
    match action {
        TargetAction::Export { out, overwrite } => {
            let model = cloudsat();
            let staged = StagedDir::create(&out, overwrite).map_err(input_error)?;
            write_obj(&model, staged.path(), "cloudsat")?;
            let dest = staged.commit()?;
            eprintln!(
                "wrote {} (cloudsat.obj, .mtl, .toml: {} triangles, {} parts)",
                dest.display(),
                model.mesh.triangles.len(),
                model.parts.len()
            );
        }
        TargetAction::Show { file } => {
            let model = match file {
                Some(f) => load_obj(&f).map_err(input_error)?,
                None => cloudsat(),
            };
            write!(
                std::io::stdout().lock(),
                "{}",
                vistir::render::target::summary(&model)
            )?;
        }
    }
    Ok(())
}

pub(crate) fn generate_with_progress(s: &Scenario) -> anyhow::Result<TruthSeries> {
    let bar = ProgressBar::new(s.imu_sample_count() as u64);
    bar.set_style(
        ProgressStyle::with_template("{msg} [{bar:40}] {pos}/{len} IMU samples ({eta})")
            .expect("static template")
            .progress_chars("=> "),
    );
    bar.set_message(format!("propagating {}", s.name));
    let truth = generate_truth(s, |done| bar.set_position(done as u64))?;
    bar.finish_and_clear();
    Ok(truth)
}

fn range_extent(truth: &TruthSeries) -> (f64, f64) {
    truth
        .frames
        .iter()
        .fold((f64::INFINITY, 0.0), |(lo, hi), f| {
            (lo.min(f.range_m), hi.max(f.range_m))
        })
}

/// Writes one output file through a buffer, flushing it so a late write error is not lost.
pub(crate) fn write_file(
    path: &Path,
    write: impl FnOnce(&mut BufWriter<std::fs::File>) -> std::io::Result<()>,
) -> anyhow::Result<()> {
    let file =
        std::fs::File::create(path).with_context(|| format!("creating {}", path.display()))?;
    let mut w = BufWriter::new(file);
    write(&mut w)
        .and_then(|()| w.flush())
        .with_context(|| format!("writing {}", path.display()))
}

fn write_truth_folder(
    s: &Scenario,
    truth: &TruthSeries,
    dir: &StagedDir,
    plots: bool,
) -> anyhow::Result<()> {
    write_file(&dir.join("truth.tum"), |w| {
        tum::write_tum(w, truth.frames.iter().map(|t| (t.t, t.target_from_cam)))
    })?;
    write_file(&dir.join("truth.csv"), |w| {
        csv::write_truth_csv(w, &truth.frames)
    })?;
    let true_imu = truth.imu();
    let measured =
        ImuSimulator::new(s.imu.clone(), s.timing.imu_rate_hz, s.seeds.imu).measure_all(&true_imu);
    write_file(&dir.join("imu.csv"), |w| {
        csv::write_imu_csv(w, &measured, &true_imu)
    })?;
    std::fs::write(dir.join("scenario.toml"), toml::to_string_pretty(s)?)?;
    let (lo, hi) = range_extent(truth);
    let lit: f64 =
        truth.frames.iter().map(|f| f.lit_fraction).sum::<f64>() / truth.frames.len() as f64;
    let summary = serde_json::json!({
        "scenario": s.name,
        "frames": truth.frames.len(),
        "imu_samples": truth.samples.len(),
        "range_min_m": lo,
        "range_max_m": hi,
        "mean_lit_fraction": lit,
        "derived": s.derived(),
        "vistir_version": env!("CARGO_PKG_VERSION"),
    });
    std::fs::write(
        dir.join("summary.json"),
        serde_json::to_string_pretty(&summary)?,
    )?;
    if plots {
        write_plots(s, truth, dir)?;
    }
    Ok(())
}

fn write_plots(s: &Scenario, truth: &TruthSeries, dir: &StagedDir) -> anyhow::Result<()> {
    const BLUE: RGBColor = RGBColor(31, 119, 180);
    const RED: RGBColor = RGBColor(214, 39, 40);
    const ORANGE: RGBColor = RGBColor(255, 160, 0);
    // Plotted as (y, z, x): a cyclic permutation, so the picture stays right-handed with z up.
    // One point per image frame (10 s): smooth lines (plotters strokes each segment on its
    // own, so 1 s segments render ragged) and small SVGs.
    let yzx = |p: nalgebra::Vector3<f64>| [p.y, p.z, p.x];
    let hill: Vec<[f64; 3]> = truth
        .frames
        .iter()
        .map(|f| yzx(f.hill_position.raw()))
        .collect();
    let body: Vec<[f64; 3]> = truth
        .frames
        .iter()
        .map(|f| yzx(f.target_from_cam.translation().raw()))
        .collect();
    for (stem, title, axes, label, points, color) in [
        (
            "trajectory_hill",
            "inspector in the Hill frame",
            ["y along-track", "z orbit normal", "x radial"],
            "inspector",
            &hill,
            BLUE,
        ),
        (
            "trajectory_target",
            "camera in the target body frame",
            ["y", "z", "x"],
            "camera",
            &body,
            RED,
        ),
    ] {
        plot_trajectory_3d(
            &dir.join(stem),
            &format!("{}: {title}", s.name),
            axes,
            &[Line3 {
                label,
                points,
                color,
            }],
        )?;
    }
    let range: Vec<(f64, f64)> = truth
        .frames
        .iter()
        .map(|f| (f.t / 3600.0, f.range_m))
        .collect();
    let lit: Vec<(f64, f64)> = truth
        .frames
        .iter()
        .map(|f| (f.t / 3600.0, f.lit_fraction))
        .collect();
    plot_series(
        &dir.join("range"),
        &format!("{}: range and sunlight", s.name),
        "time (h)",
        "range (m)",
        &[Series {
            label: "range",
            points: &range,
            color: BLUE,
        }],
        Some(&SecondaryAxis {
            label: "lit fraction of the Sun's disc",
            range: -0.05..1.05,
            series: &[Series {
                label: "lit fraction (right axis)",
                points: &lit,
                color: ORANGE,
            }],
        }),
    )?;
    Ok(())
}
