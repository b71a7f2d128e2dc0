//! A borrowed, row-major `(H, W, C)` image and the sample types the kernels accept.

use crate::error::{fmt_shape, BevlocError, Result};

/// A pixel component the kernels can read: `u8` and `f32` (two monomorphised paths).
pub trait Sample: Copy + Default + Send + Sync + 'static {
    fn to_f32(self) -> f32;
}

impl Sample for u8 {
    #[inline(always)]
    fn to_f32(self) -> f32 {
        self as f32
    }
}

impl Sample for f32 {
    #[inline(always)]
    fn to_f32(self) -> f32 {
        self
    }
}

/// A contiguous `(H, W, C)` image: element `(v, u, c)` is `data[(v * W + u) * C + c]`.
#[derive(Debug, Clone, Copy)]
pub struct ImageView<'a, T> {
    data: &'a [T],
    height: usize,
    width: usize,
    channels: usize,
}

impl<'a, T: Sample> ImageView<'a, T> {
    /// Wrap `data` as an `(height, width, channels)` image. Every extent must be >= 1 and
    /// `data.len()` must equal their product.
    pub fn new(data: &'a [T], height: usize, width: usize, channels: usize) -> Result<Self> {
        if height == 0 || width == 0 || channels == 0 {
            return Err(BevlocError::empty(format!("image {} (H, W, C)", fmt_shape(&[height, width, channels]))));
        }
        let n = height.checked_mul(width).and_then(|n| n.checked_mul(channels));
        if n != Some(data.len()) {
            return Err(BevlocError::shape(
                "image",
                format!("{} elements for {}", n.map_or("overflow".into(), |n| n.to_string()), fmt_shape(&[height, width, channels])),
                format!("{} elements", data.len()),
            ));
        }
        Ok(Self { data, height, width, channels })
    }

    pub fn height(&self) -> usize {
        self.height
    }
    pub fn width(&self) -> usize {
        self.width
    }
    pub fn channels(&self) -> usize {
        self.channels
    }
    pub fn data(&self) -> &'a [T] {
        self.data
    }
}
