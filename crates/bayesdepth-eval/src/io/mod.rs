//! Files in and out: images, npy arrays, PNG outputs, PLY clouds, the dataset folder, the
//! files of a prediction (written all or nothing). Pure CPU code.

pub mod dataset;
pub mod npy;
pub mod outputs;
pub mod ply;
pub mod png;

use std::path::Path;

use bayesdepth::RgbImage;
use image::ImageDecoder;

use crate::{Error, Result};

/// Decodes an image file (PNG or JPEG; any colour type is converted to 8-bit RGB), turned
/// upright by its EXIF orientation where it has one (phone photos store portrait shots as
/// landscape pixels plus a rotation tag).
pub fn read_rgb(path: impl AsRef<Path>) -> Result<RgbImage> {
    let path = path.as_ref();
    let bytes = std::fs::read(path).map_err(|source| Error::Io {
        path: path.to_path_buf(),
        source,
    })?;
    decode_rgb(&bytes, path)
}

/// [`read_rgb`] of a file's bytes already in memory (the browser build gets them from the
/// page); `name` names the image in errors.
pub fn decode_rgb(bytes: &[u8], name: &Path) -> Result<RgbImage> {
    let bad = |e: image::ImageError| Error::Image {
        path: name.to_path_buf(),
        // The image crate's message already ends with its cause: keep it once.
        reason: e.to_string(),
    };
    let mut reader = image::ImageReader::new(std::io::Cursor::new(bytes))
        .with_guessed_format()
        .map_err(|source| Error::Io {
            path: name.to_path_buf(),
            source,
        })?;
    // Bytes of no known format: the name's extension picks the decoder, whose error says
    // what is wrong (a `.png` that is not one: "Invalid PNG signature").
    if reader.format().is_none() {
        if let Ok(format) = image::ImageFormat::from_path(name) {
            reader.set_format(format);
        }
    }
    let mut decoder = reader.into_decoder().map_err(bad)?;
    let orientation = decoder.orientation().map_err(bad)?;
    let mut img = image::DynamicImage::from_decoder(decoder).map_err(bad)?;
    img.apply_orientation(orientation);
    let rgb = img.to_rgb8();
    let (w, h) = rgb.dimensions();
    Ok(RgbImage::new(w, h, rgb.into_raw())?)
}
