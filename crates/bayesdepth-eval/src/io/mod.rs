//! Files in and out: images, npy arrays, PNG outputs, PLY clouds, the dataset folder. Pure
//! CPU code.

pub mod dataset;
pub mod npy;
pub mod ply;
pub mod png;

use std::path::Path;

use bayesdepth::RgbImage;

use crate::{Error, Result};

/// Decodes an image file (PNG or JPEG; any colour type is converted to 8-bit RGB).
pub fn read_rgb(path: impl AsRef<Path>) -> Result<RgbImage> {
    let path = path.as_ref();
    let img = image::open(path).map_err(|e| Error::Image {
        path: path.to_path_buf(),
        reason: e.to_string(),
    })?;
    let rgb = img.to_rgb8();
    let (w, h) = rgb.dimensions();
    Ok(RgbImage::new(w, h, rgb.into_raw())?)
}
