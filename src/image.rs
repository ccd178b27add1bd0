//! [`RgbImage`]: the host image a prediction starts from. Decoding files is not the core's
//! job (`bayesdepth-eval` reads PNG and JPEG); this is only the checked pixel container.

use crate::{Error, Result};

/// An 8-bit RGB image, rows top to bottom, pixels interleaved R, G, B.
#[derive(Clone, Debug, PartialEq, Eq)]
#[non_exhaustive]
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
}
