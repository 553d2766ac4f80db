//! One VIS/TIR frame pair → the four streams the SLAM runs on (VIS, TIR, TSIFSD, ADF), in the
//! paper's order: threshold mask and CLAHE on each frame; TIR upscaled (bicubic) to the VIS
//! width and padded to the VIS size; TIR registered onto the VIS grid by the calibrated
//! homography; then the two fusions.
//!
//! **Registration.** `vis_from_tir` maps raw TIR pixels to VIS pixels (from the two cameras'
//! intrinsics and mounting, [`crate::camera::homography_between`]). The upscale-and-pad stage is
//! itself the affine map `S` (OpenCV resize's pixel-centre rule `x' = (x + ½)·s − ½`, plus the
//! padding offset), so the warp applied to the padded image is `vis_from_tir · S⁻¹`. When the
//! TIR image already has the VIS size and the homography is the identity, both stages are
//! skipped and the images are fused as they are.

use nalgebra::Matrix3;

use super::adf::{AdfParams, adf};
use super::tsifsd::{TsifsdParams, tsifsd};
use crate::imgproc::clahe::{ClaheParams, clahe_u8};
use crate::imgproc::mask::{MaskParams, apply_mask, target_mask};
use crate::imgproc::resize::{pad, resize_cubic_u8};
use crate::imgproc::warp::{Interpolation, warp_perspective_u8};
use crate::imgproc::{Gray, GrayU8, ImageError};

/// Parameters of every stage of [`preprocess_pair`].
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PreprocessParams {
    pub mask: MaskParams,
    pub clahe: ClaheParams,
    pub tsifsd: TsifsdParams,
    pub adf: AdfParams,
    /// Interpolation of the registration warp (the masks always use nearest).
    pub registration: Interpolation,
}

impl Default for PreprocessParams {
    /// CLAHE with clip limit 2 on an 8×8 grid (the paper gives no values; 2 is the common
    /// choice for feature detection, OpenCV's own default of 40 barely limits at all).
    fn default() -> Self {
        Self {
            mask: MaskParams::default(),
            clahe: ClaheParams {
                clip_limit: 2.0,
                tiles_x: 8,
                tiles_y: 8,
            },
            tsifsd: TsifsdParams::default(),
            adf: AdfParams::default(),
            registration: Interpolation::Linear,
        }
    }
}

/// Where TIR pixels go on the VIS grid.
#[derive(Clone, Debug, PartialEq)]
pub struct Registration {
    pub vis_width: usize,
    pub vis_height: usize,
    /// Homography taking raw TIR pixels to VIS pixels.
    pub vis_from_tir: Matrix3<f64>,
}

impl Registration {
    /// For TIR images that are already on the VIS grid.
    pub fn identity(width: usize, height: usize) -> Self {
        Self {
            vis_width: width,
            vis_height: height,
            vis_from_tir: Matrix3::identity(),
        }
    }
}

/// The upscale-and-pad stage for a `tir_w × tir_h` image onto `vis_w × vis_h`: the bicubic
/// target size, the padding offsets and the affine map `S` from raw TIR pixels to padded ones.
#[derive(Clone, Debug, PartialEq)]
pub struct UpscaleStage {
    pub width: usize,
    pub height: usize,
    pub left: usize,
    pub top: usize,
    pub padded_from_tir: Matrix3<f64>,
}

/// Scale by the VIS/TIR width ratio (or the height ratio, if that is smaller, so the upscaled
/// image fits), centre the result.
pub fn upscale_stage(tir_w: usize, tir_h: usize, vis_w: usize, vis_h: usize) -> UpscaleStage {
    let s = (vis_w as f64 / tir_w as f64).min(vis_h as f64 / tir_h as f64);
    let width = ((tir_w as f64 * s).round() as usize).clamp(1, vis_w);
    let height = ((tir_h as f64 * s).round() as usize).clamp(1, vis_h);
    let (left, top) = ((vis_w - width) / 2, (vis_h - height) / 2);
    // OpenCV's resize scale is per axis: dst/src.
    let (sx, sy) = (width as f64 / tir_w as f64, height as f64 / tir_h as f64);
    let padded_from_tir = Matrix3::new(
        sx,
        0.0,
        0.5 * sx - 0.5 + left as f64,
        0.0,
        sy,
        0.5 * sy - 0.5 + top as f64,
        0.0,
        0.0,
        1.0,
    );
    UpscaleStage {
        width,
        height,
        left,
        top,
        padded_from_tir,
    }
}

/// The four streams of one frame pair, all on the VIS grid.
#[derive(Clone, Debug, PartialEq)]
pub struct Streams {
    pub vis: GrayU8,
    pub tir: GrayU8,
    pub tsifsd: GrayU8,
    pub adf: GrayU8,
    pub vis_mask: GrayU8,
    pub tir_mask: GrayU8,
}

/// Masks and equalises one frame.
fn condition(
    src: &GrayU8,
    params: &PreprocessParams,
    what: &str,
) -> Result<(GrayU8, GrayU8), ImageError> {
    src.check_not_empty(what)?;
    let mask = target_mask(src, &params.mask)?;
    let mut masked = Gray::new(0, 0);
    apply_mask(src, &mask, &mut masked)?;
    let mut out = Gray::new(0, 0);
    clahe_u8(&masked, &params.clahe, &mut out)?;
    Ok((out, mask))
}

/// Brings a TIR-grid image onto the VIS grid: bicubic upscale and pad, then the registration
/// warp (or, for `Nearest`, used for masks, one nearest-neighbour warp from the raw grid).
pub fn register_tir(
    tir: &GrayU8,
    reg: &Registration,
    interpolation: Interpolation,
) -> Result<GrayU8, ImageError> {
    let (tw, th) = tir.size();
    if (tw, th) == (reg.vis_width, reg.vis_height) && reg.vis_from_tir == Matrix3::identity() {
        return Ok(tir.clone());
    }
    let (w, h) = (reg.vis_width, reg.vis_height);
    if interpolation == Interpolation::Nearest {
        // Masks: one nearest-neighbour warp straight from the raw grid, no bicubic ringing.
        return warp_perspective_u8(tir, &reg.vis_from_tir, w, h, Interpolation::Nearest, 0);
    }
    let stage = upscale_stage(tw, th, w, h);
    let up = resize_cubic_u8(tir, stage.width, stage.height)?;
    let padded = pad(&up, w, h, stage.left, stage.top, 0)?;
    let tir_from_padded = stage
        .padded_from_tir
        .try_inverse()
        .expect("a positive scale is invertible");
    warp_perspective_u8(
        &padded,
        &(reg.vis_from_tir * tir_from_padded),
        w,
        h,
        interpolation,
        0,
    )
}

/// Runs the whole preprocessing and both fusions on one VIS/TIR pair.
pub fn preprocess_pair(
    vis: &GrayU8,
    tir: &GrayU8,
    reg: &Registration,
    params: &PreprocessParams,
) -> Result<Streams, ImageError> {
    if vis.size() != (reg.vis_width, reg.vis_height) {
        return Err(ImageError::Invalid {
            what: "VIS frame".into(),
            reason: format!(
                "is {}×{}, the registration expects {}×{}",
                vis.width(),
                vis.height(),
                reg.vis_width,
                reg.vis_height
            ),
        });
    }
    let (vis_c, vis_mask) = condition(vis, params, "VIS frame")?;
    let (tir_c, tir_mask_raw) = condition(tir, params, "TIR frame")?;
    let tir_reg = register_tir(&tir_c, reg, params.registration)?;
    let tir_mask = register_tir(&tir_mask_raw, reg, Interpolation::Nearest)?;
    let fused_tsifsd = tsifsd(&vis_c, &tir_reg, &params.tsifsd)?;
    let fused_adf = adf(&vis_c, &tir_reg, &params.adf)?;
    Ok(Streams {
        vis: vis_c,
        tir: tir_reg,
        tsifsd: fused_tsifsd,
        adf: fused_adf,
        vis_mask,
        tir_mask,
    })
}
