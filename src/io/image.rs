//! Grey images as PNG files: read with the colour type checked, written atomically.
//!
//! A file is written to a temporary name beside its destination and renamed when complete, so a
//! failed write never leaves a partial file and never clobbers an old one halfway.

use std::io::Write;
use std::path::{Path, PathBuf};

use crate::imgproc::{Gray, GrayU8, GrayU16};

#[derive(Debug, thiserror::Error)]
pub enum ImageFileError {
    #[error("{}: {source}", path.display())]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("{}: not a readable image: {message}", path.display())]
    Decode { path: PathBuf, message: String },
    #[error("{}: is {found}; {wanted} is needed", path.display())]
    WrongType {
        path: PathBuf,
        found: String,
        wanted: &'static str,
    },
    #[error("{}: cannot write an empty ({width}×{height}) image", path.display())]
    Empty {
        path: PathBuf,
        width: usize,
        height: usize,
    },
    #[error("{}: cannot encode PNG: {message}", path.display())]
    Encode { path: PathBuf, message: String },
}

fn decode(path: &Path) -> Result<image::DynamicImage, ImageFileError> {
    let reader = image::ImageReader::open(path)
        .map_err(|source| ImageFileError::Io {
            path: path.to_path_buf(),
            source,
        })?
        .with_guessed_format()
        .map_err(|source| ImageFileError::Io {
            path: path.to_path_buf(),
            source,
        })?;
    reader.decode().map_err(|e| ImageFileError::Decode {
        path: path.to_path_buf(),
        message: e.to_string(),
    })
}

fn colour_name(img: &image::DynamicImage) -> String {
    use image::ColorType as C;
    let c = img.color();
    let human = match c {
        C::L8 => "8-bit grey",
        C::L16 => "16-bit grey",
        C::La8 | C::La16 => "grey with alpha",
        C::Rgb8 | C::Rgb16 | C::Rgb32F => "colour (RGB)",
        C::Rgba8 | C::Rgba16 | C::Rgba32F => "colour with alpha (RGBA)",
        _ => "an unsupported colour type",
    };
    format!("{human} ({c:?})")
}

/// A decoded single-channel image of either depth.
#[derive(Clone, Debug, PartialEq)]
pub enum GrayImage {
    U8(GrayU8),
    U16(GrayU16),
}

/// Reads an 8- or 16-bit single-channel image, decoding the file once. RGB and alpha files are
/// refused, naming what they are.
pub fn read_gray(path: &Path) -> Result<GrayImage, ImageFileError> {
    let wrap = |w: u32, h: u32| (w as usize, h as usize);
    match decode(path)? {
        image::DynamicImage::ImageLuma8(img) => {
            let (w, h) = wrap(img.width(), img.height());
            Ok(GrayImage::U8(
                Gray::from_vec(w, h, img.into_raw(), "decoded image")
                    .expect("the decoder sized it"),
            ))
        }
        image::DynamicImage::ImageLuma16(img) => {
            let (w, h) = wrap(img.width(), img.height());
            Ok(GrayImage::U16(
                Gray::from_vec(w, h, img.into_raw(), "decoded image")
                    .expect("the decoder sized it"),
            ))
        }
        other => Err(ImageFileError::WrongType {
            path: path.to_path_buf(),
            found: colour_name(&other),
            wanted: "8- or 16-bit grey (L8 or L16)",
        }),
    }
}

fn wrong_depth(path: &Path, found: &str, wanted: &'static str) -> ImageFileError {
    ImageFileError::WrongType {
        path: path.to_path_buf(),
        found: found.into(),
        wanted,
    }
}

/// Reads an 8-bit single-channel image. RGB, alpha and 16-bit files are refused, naming what
/// they are.
pub fn read_gray_u8(path: &Path) -> Result<GrayU8, ImageFileError> {
    match read_gray(path) {
        Ok(GrayImage::U8(img)) => Ok(img),
        Ok(GrayImage::U16(_)) => Err(wrong_depth(path, "16-bit grey (L16)", "8-bit grey (L8)")),
        Err(ImageFileError::WrongType { found, .. }) => {
            Err(wrong_depth(path, &found, "8-bit grey (L8)"))
        }
        Err(e) => Err(e),
    }
}

/// Reads a 16-bit single-channel image.
pub fn read_gray_u16(path: &Path) -> Result<GrayU16, ImageFileError> {
    match read_gray(path) {
        Ok(GrayImage::U16(img)) => Ok(img),
        Ok(GrayImage::U8(_)) => Err(wrong_depth(path, "8-bit grey (L8)", "16-bit grey (L16)")),
        Err(ImageFileError::WrongType { found, .. }) => {
            Err(wrong_depth(path, &found, "16-bit grey (L16)"))
        }
        Err(e) => Err(e),
    }
}

/// Writes `bytes` to `path` through a temporary file in the same folder.
fn write_atomically(
    path: &Path,
    encode: impl FnOnce(&mut dyn Write) -> Result<(), String>,
) -> Result<(), ImageFileError> {
    let dir = match path.parent() {
        Some(p) if !p.as_os_str().is_empty() => p.to_path_buf(),
        _ => PathBuf::from("."),
    };
    let io = |source| ImageFileError::Io {
        path: path.to_path_buf(),
        source,
    };
    let mut tmp = tempfile::Builder::new()
        .prefix(".vistir-")
        .suffix(".partial")
        .tempfile_in(&dir)
        .map_err(io)?;
    {
        let mut buf = std::io::BufWriter::new(tmp.as_file_mut());
        encode(&mut buf).map_err(|message| ImageFileError::Encode {
            path: path.to_path_buf(),
            message,
        })?;
        buf.flush().map_err(io)?;
    }
    // Temporary files are private (0600); a written image is an ordinary output file.
    #[cfg(unix)]
    {
        use std::os::unix::fs::PermissionsExt;
        std::fs::set_permissions(tmp.path(), std::fs::Permissions::from_mode(0o644)).map_err(io)?;
    }
    tmp.persist(path).map_err(|e| io(e.error))?;
    Ok(())
}

/// Writes an 8-bit grey PNG.
pub fn write_png_u8(path: &Path, img: &GrayU8) -> Result<(), ImageFileError> {
    if img.is_empty() {
        return Err(ImageFileError::Empty {
            path: path.to_path_buf(),
            width: img.width(),
            height: img.height(),
        });
    }
    write_atomically(path, |w| {
        image::codecs::png::PngEncoder::new(w)
            .write_image(
                img.data(),
                img.width() as u32,
                img.height() as u32,
                image::ExtendedColorType::L8,
            )
            .map_err(|e| e.to_string())
    })
}

/// Writes a 16-bit grey PNG.
pub fn write_png_u16(path: &Path, img: &GrayU16) -> Result<(), ImageFileError> {
    if img.is_empty() {
        return Err(ImageFileError::Empty {
            path: path.to_path_buf(),
            width: img.width(),
            height: img.height(),
        });
    }
    // The encoder takes 16-bit samples as native-endian bytes.
    let bytes: Vec<u8> = img.data().iter().flat_map(|v| v.to_ne_bytes()).collect();
    write_atomically(path, |w| {
        image::codecs::png::PngEncoder::new(w)
            .write_image(
                &bytes,
                img.width() as u32,
                img.height() as u32,
                image::ExtendedColorType::L16,
            )
            .map_err(|e| e.to_string())
    })
}

use image::ImageEncoder as _;

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn round_trips_and_refusals() {
        let dir = tempfile::tempdir().unwrap();
        let img = Gray::from_fn(7, 5, |x, y| (x * 30 + y) as u8);
        let p = dir.path().join("a.png");
        write_png_u8(&p, &img).unwrap();
        assert_eq!(read_gray_u8(&p).unwrap(), img);
        let wide = Gray::from_fn(3, 2, |x, y| (x * 20_000 + y) as u16);
        let q = dir.path().join("b.png");
        write_png_u16(&q, &wide).unwrap();
        assert_eq!(read_gray_u16(&q).unwrap(), wide);
        assert!(matches!(
            read_gray_u8(&q),
            Err(ImageFileError::WrongType { .. })
        ));
        // Truncated file: a clear decode error naming it.
        let bytes = std::fs::read(&p).unwrap();
        let t = dir.path().join("truncated.png");
        std::fs::write(&t, &bytes[..bytes.len() / 2]).unwrap();
        let e = read_gray_u8(&t).unwrap_err();
        assert!(e.to_string().contains("truncated.png"), "{e}");
        // Empty image: refused, and nothing is left behind.
        let e = write_png_u8(&dir.path().join("empty.png"), &Gray::new(0, 3)).unwrap_err();
        assert!(matches!(e, ImageFileError::Empty { .. }));
        let names: Vec<_> = std::fs::read_dir(dir.path())
            .unwrap()
            .map(|e| e.unwrap().file_name())
            .collect();
        assert_eq!(names.len(), 3, "{names:?}");
        // An RGB file is refused as non-grey.
        let rgb = dir.path().join("rgb.png");
        image::RgbImage::new(2, 2).save(&rgb).unwrap();
        let e = read_gray_u8(&rgb).unwrap_err();
        assert!(e.to_string().contains("Rgb8"), "{e}");
    }
}
