//! A single-channel image: `width × height` samples, row-major, no padding between rows.
//!
//! Sensor output is `u8` or `u16`; fusion kernels work on `f32` or `f64` in the sample's own
//! scale (0–255 for 8-bit sources) unless a function says otherwise. Coordinates: `x` is the
//! column (0 at the left), `y` the row (0 at the top); pixel (x, y)'s centre is at (x, y), as in
//! OpenCV.

/// Why an image could not be made or used.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ImageError {
    #[error("{what}: {width}×{height} needs {expected} samples, got {got}")]
    DataLength {
        what: String,
        width: usize,
        height: usize,
        expected: usize,
        got: usize,
    },
    #[error("{what}: the image is empty ({width}×{height})")]
    Empty {
        what: String,
        width: usize,
        height: usize,
    },
    #[error("{what}: sizes differ ({a_width}×{a_height} vs {b_width}×{b_height})")]
    SizeMismatch {
        what: String,
        a_width: usize,
        a_height: usize,
        b_width: usize,
        b_height: usize,
    },
    #[error("{what}: {reason}")]
    Invalid { what: String, reason: String },
}

/// A single-channel image with samples of type `T`.
#[derive(Clone, Debug, PartialEq)]
pub struct Gray<T> {
    width: usize,
    height: usize,
    data: Vec<T>,
}

pub type GrayU8 = Gray<u8>;
pub type GrayU16 = Gray<u16>;
pub type GrayF32 = Gray<f32>;
pub type GrayF64 = Gray<f64>;

impl<T: Copy + Default> Gray<T> {
    /// An image of `width × height` default (zero) samples. Either size may be 0.
    pub fn new(width: usize, height: usize) -> Self {
        Self {
            width,
            height,
            data: vec![T::default(); width * height],
        }
    }

    /// An image filled with `value`.
    pub fn filled(width: usize, height: usize, value: T) -> Self {
        Self {
            width,
            height,
            data: vec![value; width * height],
        }
    }

    /// Wraps row-major `data`; `what` names the image in the error.
    pub fn from_vec(
        width: usize,
        height: usize,
        data: Vec<T>,
        what: &str,
    ) -> Result<Self, ImageError> {
        let expected = width
            .checked_mul(height)
            .ok_or_else(|| ImageError::Invalid {
                what: what.into(),
                reason: format!("{width}×{height} overflows"),
            })?;
        if data.len() != expected {
            return Err(ImageError::DataLength {
                what: what.into(),
                width,
                height,
                expected,
                got: data.len(),
            });
        }
        Ok(Self {
            width,
            height,
            data,
        })
    }

    /// An image whose sample at (x, y) is `f(x, y)`.
    pub fn from_fn(width: usize, height: usize, mut f: impl FnMut(usize, usize) -> T) -> Self {
        let mut data = Vec::with_capacity(width * height);
        for y in 0..height {
            for x in 0..width {
                data.push(f(x, y));
            }
        }
        Self {
            width,
            height,
            data,
        }
    }

    pub fn width(&self) -> usize {
        self.width
    }

    pub fn height(&self) -> usize {
        self.height
    }

    /// `(width, height)`.
    pub fn size(&self) -> (usize, usize) {
        (self.width, self.height)
    }

    pub fn is_empty(&self) -> bool {
        self.data.is_empty()
    }

    /// Row-major samples.
    pub fn data(&self) -> &[T] {
        &self.data
    }

    pub fn data_mut(&mut self) -> &mut [T] {
        &mut self.data
    }

    pub fn into_vec(self) -> Vec<T> {
        self.data
    }

    /// The sample at column `x`, row `y` (panics outside the image, like slice indexing).
    #[inline]
    pub fn get(&self, x: usize, y: usize) -> T {
        assert!(x < self.width, "x = {x} outside width {}", self.width);
        self.data[y * self.width + x]
    }

    #[inline]
    pub fn set(&mut self, x: usize, y: usize, value: T) {
        assert!(x < self.width, "x = {x} outside width {}", self.width);
        self.data[y * self.width + x] = value;
    }

    /// Row `y`.
    #[inline]
    pub fn row(&self, y: usize) -> &[T] {
        &self.data[y * self.width..(y + 1) * self.width]
    }

    #[inline]
    pub fn row_mut(&mut self, y: usize) -> &mut [T] {
        &mut self.data[y * self.width..(y + 1) * self.width]
    }

    /// The `width × height` sub-image whose top-left sample is (`x0`, `y0`), copied; `None` when
    /// it does not lie inside the image.
    pub fn crop(&self, x0: usize, y0: usize, width: usize, height: usize) -> Option<Self> {
        if x0.checked_add(width)? > self.width || y0.checked_add(height)? > self.height {
            return None;
        }
        let mut data = Vec::with_capacity(width * height);
        for y in y0..y0 + height {
            data.extend_from_slice(&self.row(y)[x0..x0 + width]);
        }
        Some(Self {
            width,
            height,
            data,
        })
    }

    /// A new image with `f` applied to every sample.
    pub fn map<U: Copy + Default>(&self, f: impl FnMut(T) -> U) -> Gray<U> {
        Gray {
            width: self.width,
            height: self.height,
            data: self.data.iter().copied().map(f).collect(),
        }
    }

    /// Errors unless `self` and `other` have the same size.
    pub fn check_same_size<U>(&self, other: &Gray<U>, what: &str) -> Result<(), ImageError> {
        if self.width == other.width && self.height == other.height {
            Ok(())
        } else {
            Err(ImageError::SizeMismatch {
                what: what.into(),
                a_width: self.width,
                a_height: self.height,
                b_width: other.width,
                b_height: other.height,
            })
        }
    }

    /// Errors if the image has no samples.
    pub fn check_not_empty(&self, what: &str) -> Result<(), ImageError> {
        if self.is_empty() {
            Err(ImageError::Empty {
                what: what.into(),
                width: self.width,
                height: self.height,
            })
        } else {
            Ok(())
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn layout_is_row_major() {
        let img = Gray::from_fn(3, 2, |x, y| (10 * y + x) as u8);
        assert_eq!(img.data(), &[0, 1, 2, 10, 11, 12]);
        assert_eq!(img.row(1), &[10, 11, 12]);
        assert_eq!(img.get(2, 1), 12);
        assert!(Gray::<u8>::from_vec(3, 2, vec![0; 5], "t").is_err());
        assert!(Gray::<u8>::new(0, 4).check_not_empty("t").is_err());
        assert!(img.check_same_size(&Gray::<f32>::new(2, 3), "t").is_err());
    }
}
