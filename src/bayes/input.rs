//! What a prediction starts from, as hosts have it: a borrowed host image of any common 8-bit
//! layout with a row stride, an image already on the device in a texture, or packed RGB words
//! in a storage buffer.

use crate::gpu::GpuContext;
use crate::{Error, Result, RgbImage};

/// The byte order of a host image's pixels (alpha, where there is one, is ignored).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
#[non_exhaustive]
pub enum PixelFormat {
    /// Red, green, blue: 3 bytes a pixel.
    Rgb8,
    /// Blue, green, red (OpenCV's order): 3 bytes a pixel.
    Bgr8,
    /// Red, green, blue, alpha: 4 bytes a pixel.
    Rgba8,
    /// Blue, green, red, alpha (most camera drivers and swapchains): 4 bytes a pixel.
    Bgra8,
}

impl PixelFormat {
    /// Every format.
    pub const ALL: [PixelFormat; 4] = [
        PixelFormat::Rgb8,
        PixelFormat::Bgr8,
        PixelFormat::Rgba8,
        PixelFormat::Bgra8,
    ];

    /// Bytes per pixel.
    pub fn bytes_per_pixel(self) -> usize {
        match self {
            PixelFormat::Rgb8 | PixelFormat::Bgr8 => 3,
            PixelFormat::Rgba8 | PixelFormat::Bgra8 => 4,
        }
    }

    /// Where red, green and blue are within a pixel.
    fn rgb_offsets(self) -> [usize; 3] {
        match self {
            PixelFormat::Rgb8 | PixelFormat::Rgba8 => [0, 1, 2],
            PixelFormat::Bgr8 | PixelFormat::Bgra8 => [2, 1, 0],
        }
    }
}

/// A borrowed host image: `height` rows of `width` pixels in `format`, each row starting
/// `stride` bytes after the one before (at least `width` pixels; more where rows are padded,
/// as OpenCV's `Mat::step` and camera buffers are). Nothing is copied until a prediction
/// uploads it.
#[derive(Clone, Copy, Debug)]
pub struct ImageView<'a> {
    data: &'a [u8],
    width: u32,
    height: u32,
    stride: usize,
    format: PixelFormat,
}

impl<'a> ImageView<'a> {
    /// A view of `data`, checked: a non-empty size, a stride of at least one row of pixels,
    /// and enough bytes for every row (the last one needs no padding).
    pub fn new(
        data: &'a [u8],
        width: u32,
        height: u32,
        stride: usize,
        format: PixelFormat,
    ) -> Result<Self> {
        let view = Self {
            data,
            width,
            height,
            stride,
            format,
        };
        view.check()?;
        Ok(view)
    }

    /// The checks of [`ImageView::new`] (a view of an [`RgbImage`], whose fields are public,
    /// is checked when a prediction takes it).
    pub(crate) fn check(&self) -> Result<()> {
        let (width, height, stride, format) = (self.width, self.height, self.stride, self.format);
        if width == 0 || height == 0 {
            return Err(Error::invalid(
                "image",
                format!("expected a non-empty image, got {width}x{height}"),
            ));
        }
        let row = (width as usize)
            .checked_mul(format.bytes_per_pixel())
            .ok_or_else(|| Error::invalid("image", format!("{width} pixels a row is too many")))?;
        if stride < row {
            return Err(Error::shape(
                format!("row stride of a {width}x{height} {format:?} image"),
                format!("at least {row} bytes"),
                format!("{stride} bytes"),
            ));
        }
        let needed = (height as usize - 1)
            .checked_mul(stride)
            .and_then(|n| n.checked_add(row))
            .ok_or_else(|| Error::invalid("image", format!("{width}x{height} is too large")))?;
        if self.data.len() < needed {
            return Err(Error::shape(
                format!("bytes of a {width}x{height} {format:?} image with a stride of {stride}"),
                format!("at least {needed}"),
                self.data.len(),
            ));
        }
        Ok(())
    }

    /// A view of tightly packed rows (stride = width x bytes per pixel).
    pub fn packed(data: &'a [u8], width: u32, height: u32, format: PixelFormat) -> Result<Self> {
        let stride = (width as usize).saturating_mul(format.bytes_per_pixel());
        Self::new(data, width, height, stride, format)
    }

    /// Width and height in pixels.
    pub fn size(&self) -> (u32, u32) {
        (self.width, self.height)
    }

    /// The pixel format.
    pub fn format(&self) -> PixelFormat {
        self.format
    }

    /// Bytes from one row's start to the next's.
    pub fn stride(&self) -> usize {
        self.stride
    }

    /// The pixels' red, green and blue bytes, row by row.
    pub(crate) fn rgb_bytes(&self) -> impl Iterator<Item = u8> + '_ {
        let bpp = self.format.bytes_per_pixel();
        let [r, g, b] = self.format.rgb_offsets();
        let row = self.width as usize * bpp;
        (0..self.height as usize).flat_map(move |y| {
            let start = y * self.stride;
            self.data[start..start + row]
                .chunks_exact(bpp)
                .flat_map(move |px| [px[r], px[g], px[b]])
        })
    }

    /// Packs the RGB bytes into the preprocessing kernel's words (4 bytes a little-endian u32,
    /// the last zero-padded) in `words`, which keeps its capacity from one call to the next.
    pub(crate) fn pack_into(&self, words: &mut Vec<u32>) {
        let n = (self.width as usize * self.height as usize * 3).div_ceil(4);
        words.clear();
        words.reserve(n);
        let mut bytes = self.rgb_bytes();
        for _ in 0..n {
            let mut word = [0u8; 4];
            for byte in &mut word {
                *byte = bytes.next().unwrap_or(0);
            }
            words.push(u32::from_le_bytes(word));
        }
    }

    /// The RGB bytes, interleaved and packed.
    pub(crate) fn to_rgb(self) -> Vec<u8> {
        self.rgb_bytes().collect()
    }
}

impl<'a> From<&'a RgbImage> for ImageView<'a> {
    fn from(image: &'a RgbImage) -> Self {
        Self {
            data: &image.data,
            width: image.width,
            height: image.height,
            stride: image.width as usize * 3,
            format: PixelFormat::Rgb8,
        }
    }
}

/// What a prediction starts from: one [`Session::predict`](crate::Session::predict) (and
/// its relatives) takes any of them, through `From` (`&RgbImage`, an [`ImageView`], a
/// `&wgpu::Texture`).
#[derive(Clone, Copy, Debug)]
#[non_exhaustive]
pub enum Input<'a> {
    /// A host image.
    Host(ImageView<'a>),
    /// A 2-D texture on the session's device with `TEXTURE_BINDING` usage, of any format that
    /// samples as float: `Rgba8Unorm`, `Bgra8Unorm` (the swapchain's), `Rgba16Float`, ... A
    /// value v is read as the byte round(255 v), so an 8-bit texture predicts the same bits
    /// as the same pixels given from the host; alpha is ignored. An sRGB texture is read
    /// through a view of its non-sRGB format (its bytes, not the decoded values), which it
    /// must list in its `view_formats`.
    Texture(&'a wgpu::Texture),
    /// A storage buffer holding `width x height` interleaved 8-bit RGB pixels, rows top to
    /// bottom, packed 4 bytes per little-endian u32 (zero-padded to a multiple of 4).
    Rgb8Buffer {
        buffer: &'a wgpu::Buffer,
        width: u32,
        height: u32,
    },
}

impl Input<'_> {
    /// Width and height in pixels.
    pub fn size(&self) -> (u32, u32) {
        match self {
            Input::Host(view) => view.size(),
            Input::Texture(t) => (t.width(), t.height()),
            Input::Rgb8Buffer { width, height, .. } => (*width, *height),
        }
    }
}

impl<'a> From<ImageView<'a>> for Input<'a> {
    fn from(view: ImageView<'a>) -> Self {
        Input::Host(view)
    }
}

impl<'a> From<&'a RgbImage> for Input<'a> {
    fn from(image: &'a RgbImage) -> Self {
        Input::Host(image.into())
    }
}

impl<'a> From<&'a wgpu::Texture> for Input<'a> {
    fn from(texture: &'a wgpu::Texture) -> Self {
        Input::Texture(texture)
    }
}

/// Refuses a texture the preprocessing cannot read, and gives the view it reads through.
pub(crate) fn texture_view(ctx: &GpuContext, texture: &wgpu::Texture) -> Result<wgpu::TextureView> {
    let bad = |reason: String| Err(Error::invalid("input texture", reason));
    let format = texture.format();
    if !matches!(
        format.sample_type(None, None),
        Some(wgpu::TextureSampleType::Float { .. })
    ) {
        return bad(format!(
            "expected a format that samples as float (Rgba8Unorm, Bgra8Unorm, Rgba16Float, ...), got {format:?}"
        ));
    }
    if !texture.usage().contains(wgpu::TextureUsages::TEXTURE_BINDING) {
        return bad(format!("expected TEXTURE_BINDING usage, got {:?}", texture.usage()));
    }
    if texture.dimension() != wgpu::TextureDimension::D2
        || texture.depth_or_array_layers() != 1
        || texture.sample_count() != 1
    {
        return bad("expected one 2-D layer, not multisampled".into());
    }
    // An sRGB format's bytes, not its decoded values: read through the non-sRGB view (which
    // wgpu refuses where the texture does not list it in its view formats).
    let linear = format.remove_srgb_suffix();
    let during = if linear == format {
        "viewing the input texture".to_string()
    } else {
        format!("viewing the {format:?} input texture as {linear:?} (list it in its view_formats)")
    };
    ctx.scoped(&during, || {
        Ok(texture.create_view(&wgpu::TextureViewDescriptor {
            label: Some("input texture"),
            format: Some(linear),
            ..Default::default()
        }))
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn views_read_rgb_in_any_byte_order_past_the_row_padding() {
        // 2x2 pixels, rows padded to 11 bytes; pixel (x, y) has r = 10y + x, g = r + 100,
        // b = r + 200, a = 7.
        let want: Vec<u8> = [0u8, 1, 10, 11]
            .iter()
            .flat_map(|&r| [r, r + 100, r + 200])
            .collect();
        for format in PixelFormat::ALL {
            let bpp = format.bytes_per_pixel();
            let [ro, go, bo] = format.rgb_offsets();
            let mut data = vec![0xEEu8; 11 + 2 * bpp];
            for y in 0..2 {
                for x in 0..2 {
                    let r = (10 * y + x) as u8;
                    let px = &mut data[y * 11 + x * bpp..][..bpp];
                    px[ro] = r;
                    px[go] = r + 100;
                    px[bo] = r + 200;
                    if bpp == 4 {
                        px[3] = 7;
                    }
                }
            }
            let view = ImageView::new(&data, 2, 2, 11, format).unwrap();
            assert_eq!(view.to_rgb(), want, "{format:?}");
            let mut words = Vec::new();
            view.pack_into(&mut words);
            let packed: Vec<u8> = words.iter().flat_map(|w| w.to_le_bytes()).collect();
            assert_eq!(&packed[..12], &want[..], "{format:?}");
        }
    }

    #[test]
    fn views_refuse_short_data_small_strides_and_empty_sizes() {
        let data = [0u8; 20];
        let err = ImageView::new(&data, 2, 2, 5, PixelFormat::Rgb8).unwrap_err();
        assert!(err.to_string().contains("at least 6 bytes"), "{err}");
        let err = ImageView::new(&data, 2, 3, 8, PixelFormat::Rgba8).unwrap_err();
        assert!(err.to_string().contains("at least 24"), "{err}");
        assert!(ImageView::new(&data, 0, 2, 6, PixelFormat::Rgb8).is_err());
        // The last row needs no padding: 2 rows of 8 bytes, stride 10, in 18 bytes.
        assert!(ImageView::new(&data[..18], 2, 2, 10, PixelFormat::Rgba8).is_ok());
    }
}
