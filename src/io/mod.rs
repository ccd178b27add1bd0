//! Files in and out: images, npy arrays. Pure CPU code.

pub mod dataset;
pub mod npy;
pub mod ply;
pub mod png;

use std::path::Path;

use crate::{Error, Result};

/// An 8-bit RGB image, rows top to bottom, pixels interleaved R, G, B.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct RgbImage {
    pub width: u32,
    pub height: u32,
    pub data: Vec<u8>,
}

impl RgbImage {
    /// Wraps interleaved RGB bytes, checking their count.
    pub fn new(width: u32, height: u32, data: Vec<u8>) -> Result<Self> {
        let want = width as usize * height as usize * 3;
        if width == 0 || height == 0 || data.len() != want {
            return Err(Error::shape(
                "rgb image",
                format!("{width}x{height}x3 = {want} bytes (non-empty)"),
                format!("{} bytes", data.len()),
            ));
        }
        Ok(Self {
            width,
            height,
            data,
        })
    }

    /// Decodes an image file (PNG or JPEG; any colour type is converted to 8-bit RGB).
    pub fn open(path: impl AsRef<Path>) -> Result<Self> {
        let path = path.as_ref();
        let img = image::open(path).map_err(|e| Error::Image {
            path: path.to_path_buf(),
            reason: e.to_string(),
        })?;
        let rgb = img.to_rgb8();
        let (w, h) = rgb.dimensions();
        Self::new(w, h, rgb.into_raw())
    }
}
