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
        let image = Self {
            width,
            height,
            data,
        };
        image.check()?;
        Ok(image)
    }

    /// Checks that the bytes are `width x height x 3` and not empty (the fields are public:
    /// a caller may have changed them after [`RgbImage::new`]).
    pub fn check(&self) -> Result<()> {
        let want = self.width as usize * self.height as usize * 3;
        if self.width == 0 || self.height == 0 || self.data.len() != want {
            return Err(Error::shape(
                "rgb image",
                format!(
                    "{}x{}x3 = {want} bytes (non-empty)",
                    self.width, self.height
                ),
                format!("{} bytes", self.data.len()),
            ));
        }
        Ok(())
    }
}
