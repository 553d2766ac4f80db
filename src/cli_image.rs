//! `vistir image …` and `vistir fuse …`: the image kernels on files.

use std::path::{Path, PathBuf};

use anyhow::Context;
use clap::{Args, Subcommand, ValueEnum};

use vistir::fusion::adf::{AdfParams, adf};
use vistir::fusion::metrics::fusion_metrics;
use vistir::fusion::pipeline::{Registration, register_tir};
use vistir::fusion::tsifsd::{FusionMode, TsifsdParams, tsifsd};
use vistir::imgproc::clahe::{ClaheParams, clahe_u8, clahe_u16};
use vistir::imgproc::resize::resize_cubic_u8;
use vistir::imgproc::warp::Interpolation;
use vistir::imgproc::{Gray, GrayU8};
use vistir::io::image::{GrayImage, read_gray, read_gray_u8, write_png_u8, write_png_u16};
use vistir::scenario::Scenario;

use crate::{Failure, input_error};

#[derive(Subcommand)]
pub enum ImageAction {
    /// Contrast-limited adaptive histogram equalisation (bit-exact with OpenCV 4.6).
    ///
    /// 8-bit grey PNGs give 8-bit output, 16-bit give 16-bit.
    Clahe {
        input: PathBuf,
        output: PathBuf,
        /// Clip limit, as OpenCV's clipLimit (≤ 0: no clipping).
        #[arg(long, default_value_t = 2.0)]
        clip: f64,
        /// Tile grid as COLUMNSxROWS (OpenCV's tileGridSize order).
        #[arg(long, default_value = "8x8", value_parser = parse_size)]
        tiles: (usize, usize),
    },
    /// Bicubic resize (OpenCV INTER_CUBIC semantics) of an 8-bit grey PNG.
    Resize {
        input: PathBuf,
        output: PathBuf,
        /// Output size WIDTHxHEIGHT.
        #[arg(long, value_parser = parse_size)]
        size: (usize, usize),
    },
}

#[derive(Clone, Copy, ValueEnum)]
pub enum Method {
    Tsifsd,
    Adf,
}

#[derive(Clone, Copy, ValueEnum)]
pub enum ModeArg {
    /// Faithful to the authors' MATLAB, degenerate cases included.
    Paper,
    /// vistir's: the degenerate cases of black backgrounds defined.
    Vistir,
}

#[derive(Subcommand)]
pub enum FuseAction {
    /// Print the VIFB fusion-quality metrics of a fused image as JSON.
    Metrics {
        #[arg(long)]
        vis: PathBuf,
        #[arg(long)]
        tir: PathBuf,
        #[arg(long)]
        fused: PathBuf,
    },
}

#[derive(Args)]
pub struct FuseArgs {
    /// VIS image (8-bit grey PNG).
    #[arg(long, required = true)]
    vis: Option<PathBuf>,
    /// TIR image (8-bit grey PNG): at the VIS size, or at its own size with --scenario.
    #[arg(long, required = true)]
    tir: Option<PathBuf>,
    #[arg(long, value_enum, required = true)]
    method: Option<Method>,
    #[arg(long, value_enum, default_value = "vistir")]
    mode: ModeArg,
    /// Scenario whose cameras give the TIR → VIS registration (built-in name or file).
    #[arg(long)]
    scenario: Option<String>,
    /// Output PNG.
    #[arg(long, required = true)]
    out: Option<PathBuf>,
}

fn parse_size(s: &str) -> Result<(usize, usize), String> {
    let (a, b) = s
        .split_once(['x', 'X'])
        .ok_or_else(|| format!("expected AxB, got `{s}`"))?;
    let parse = |t: &str| {
        t.trim()
            .parse::<usize>()
            .map_err(|e| format!("`{t}` in `{s}`: {e}"))
    };
    let (a, b) = (parse(a)?, parse(b)?);
    if a == 0 || b == 0 {
        return Err(format!("`{s}`: both sizes must be at least 1"));
    }
    Ok((a, b))
}

/// Errors reading an input are the user's (exit 2).
fn read_input(path: &Path) -> Result<GrayU8, Failure> {
    read_gray_u8(path).map_err(input_error)
}

pub fn run_image(action: ImageAction) -> Result<(), Failure> {
    match action {
        ImageAction::Clahe {
            input,
            output,
            clip,
            tiles,
        } => {
            let params = ClaheParams {
                clip_limit: clip,
                tiles_x: tiles.0,
                tiles_y: tiles.1,
            };
            // One decode decides the depth and gives the pixels.
            match read_gray(&input).map_err(input_error)? {
                GrayImage::U16(src) => {
                    let mut dst = Gray::new(0, 0);
                    clahe_u16(&src, &params, &mut dst)
                        .with_context(|| input.display().to_string())
                        .map_err(input_error)?;
                    write_png_u16(&output, &dst)?;
                }
                GrayImage::U8(src) => {
                    let mut dst = Gray::new(0, 0);
                    clahe_u8(&src, &params, &mut dst)
                        .with_context(|| input.display().to_string())
                        .map_err(input_error)?;
                    write_png_u8(&output, &dst)?;
                }
            }
            Ok(())
        }
        ImageAction::Resize {
            input,
            output,
            size,
        } => {
            let src = read_input(&input)?;
            let dst = resize_cubic_u8(&src, size.0, size.1)
                .with_context(|| input.display().to_string())
                .map_err(input_error)?;
            write_png_u8(&output, &dst)?;
            Ok(())
        }
    }
}

pub fn run_fuse(action: Option<FuseAction>, args: FuseArgs) -> Result<(), Failure> {
    if let Some(FuseAction::Metrics { vis, tir, fused }) = action {
        let (v, t, f) = (read_input(&vis)?, read_input(&tir)?, read_input(&fused)?);
        let m = fusion_metrics(&v, &t, &f).map_err(input_error)?;
        println!("{}", serde_json::to_string_pretty(&m)?);
        return Ok(());
    }
    let (Some(vis_path), Some(tir_path), Some(method), Some(out)) =
        (args.vis, args.tir, args.method, args.out)
    else {
        unreachable!("clap requires --vis, --tir, --method and --out without a subcommand");
    };
    let vis = read_input(&vis_path)?;
    let mut tir = read_input(&tir_path)?;
    if let Some(name) = &args.scenario {
        let s = Scenario::resolve(name).map_err(input_error)?;
        let reg = Registration {
            vis_width: vis.width(),
            vis_height: vis.height(),
            vis_from_tir: s.cameras.vis_from_tir_homography(),
        };
        let (vw, vh) = (
            s.cameras.vis.width_px as usize,
            s.cameras.vis.height_px as usize,
        );
        let (tw, th) = (
            s.cameras.tir.width_px as usize,
            s.cameras.tir.height_px as usize,
        );
        if vis.size() != (vw, vh) || tir.size() != (tw, th) {
            return Err(input_error(anyhow::anyhow!(
                "{}, {}: scenario `{}` expects VIS {vw}×{vh} and TIR {tw}×{th}, got {}×{} and {}×{}",
                vis_path.display(),
                tir_path.display(),
                s.name,
                vis.width(),
                vis.height(),
                tir.width(),
                tir.height()
            )));
        }
        tir = register_tir(&tir, &reg, Interpolation::Linear)?;
    } else if vis.size() != tir.size() {
        return Err(input_error(anyhow::anyhow!(
            "{} is {}×{} but {} is {}×{}: give --scenario to register TIR onto the VIS grid",
            vis_path.display(),
            vis.width(),
            vis.height(),
            tir_path.display(),
            tir.width(),
            tir.height()
        )));
    }
    let mode = match args.mode {
        ModeArg::Paper => FusionMode::Paper,
        ModeArg::Vistir => FusionMode::Vistir,
    };
    let fused = match method {
        Method::Tsifsd => tsifsd(
            &vis,
            &tir,
            &TsifsdParams {
                mode,
                ..TsifsdParams::default()
            },
        ),
        Method::Adf => adf(
            &vis,
            &tir,
            &AdfParams {
                mode,
                ..AdfParams::default()
            },
        ),
    }
    .map_err(input_error)?;
    write_png_u8(&out, &fused)?;
    Ok(())
}
