//! PNG output: 16-bit depth in millimetres, and 8-bit RGB colormaps carrying the value range
//! they map in tEXt chunks (`bayesdepth.quantity`, `bayesdepth.min`, `bayesdepth.max`,
//! `bayesdepth.unit`, `bayesdepth.colormap`).

use crate::{Error, Result};

fn png_err(what: &str, e: impl std::fmt::Display) -> Error {
    Error::Image {
        path: what.into(),
        reason: e.to_string(),
    }
}

/// Encodes depth in metres as a 16-bit grayscale PNG of millimetres (0 = no value; values are
/// rounded and clamped to 1..=65535 mm, non-finite ones become 0).
pub fn encode_depth_mm(width: u32, height: u32, depth_m: &[f32]) -> Result<Vec<u8>> {
    let mut data = Vec::with_capacity(depth_m.len() * 2);
    for &d in depth_m {
        let mm = if d.is_finite() && d > 0.0 {
            (d * 1000.0).round().clamp(1.0, 65535.0) as u16
        } else {
            0
        };
        data.extend_from_slice(&mm.to_be_bytes());
    }
    let mut out = Vec::new();
    {
        let mut enc = png::Encoder::new(&mut out, width, height);
        enc.set_color(png::ColorType::Grayscale);
        enc.set_depth(png::BitDepth::Sixteen);
        enc.add_text_chunk("bayesdepth.unit".into(), "millimetre".into())
            .map_err(|e| png_err("depth png", e))?;
        let mut w = enc.write_header().map_err(|e| png_err("depth png", e))?;
        w.write_image_data(&data)
            .map_err(|e| png_err("depth png", e))?;
    }
    Ok(out)
}

/// Encodes interleaved 8-bit RGB with text chunks.
pub fn encode_rgb(width: u32, height: u32, rgb: &[u8], text: &[(&str, String)]) -> Result<Vec<u8>> {
    let mut out = Vec::new();
    {
        let mut enc = png::Encoder::new(&mut out, width, height);
        enc.set_color(png::ColorType::Rgb);
        enc.set_depth(png::BitDepth::Eight);
        for (k, v) in text {
            enc.add_text_chunk((*k).into(), v.clone())
                .map_err(|e| png_err("colormap png", e))?;
        }
        let mut w = enc.write_header().map_err(|e| png_err("colormap png", e))?;
        w.write_image_data(rgb)
            .map_err(|e| png_err("colormap png", e))?;
    }
    Ok(out)
}

/// A perceptually ordered colormap (dark blue -> teal -> green -> yellow), t in [0, 1].
pub fn colormap(t: f32) -> [u8; 3] {
    const STOPS: [[f32; 3]; 6] = [
        [0.19, 0.07, 0.33],
        [0.23, 0.32, 0.55],
        [0.13, 0.53, 0.55],
        [0.20, 0.71, 0.42],
        [0.64, 0.84, 0.20],
        [0.99, 0.91, 0.15],
    ];
    let t = if t.is_finite() {
        t.clamp(0.0, 1.0)
    } else {
        0.0
    };
    let x = t * (STOPS.len() - 1) as f32;
    let i = (x as usize).min(STOPS.len() - 2);
    let f = x - i as f32;
    let c = |k: usize| ((STOPS[i][k] * (1.0 - f) + STOPS[i + 1][k] * f) * 255.0).round() as u8;
    [c(0), c(1), c(2)]
}

/// Colormaps `values` linearly between their 1st and 99th percentiles; returns the RGB bytes
/// and the (lo, hi) range mapped.
pub fn colorize(values: &[f32]) -> (Vec<u8>, f32, f32) {
    let mut sorted: Vec<f32> = values.iter().copied().filter(|v| v.is_finite()).collect();
    sorted.sort_by(f32::total_cmp);
    let (lo, hi) = if sorted.is_empty() {
        (0.0, 1.0)
    } else {
        let q = |p: f64| sorted[((sorted.len() - 1) as f64 * p).round() as usize];
        (q(0.01), q(0.99))
    };
    let span = if hi > lo { hi - lo } else { 1.0 };
    let rgb = values
        .iter()
        .flat_map(|&v| colormap((v - lo) / span))
        .collect();
    (rgb, lo, hi)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn depth_png_roundtrips_millimetres() {
        let depth = [0.0, 1.2345, 70.0, f32::NAN, 0.0004];
        let bytes = encode_depth_mm(5, 1, &depth).unwrap();
        let img = image::load_from_memory(&bytes).unwrap().into_luma16();
        assert_eq!(img.into_raw(), vec![0, 1235, 65535, 0, 1]);
    }

    #[test]
    fn colormap_ends() {
        assert_eq!(colormap(0.0), [48, 18, 84]);
        assert_eq!(colormap(1.0), [252, 232, 38]);
        assert_eq!(colormap(f32::NAN), colormap(0.0));
    }
}
