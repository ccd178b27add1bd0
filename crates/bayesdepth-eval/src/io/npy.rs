//! Minimal `.npy` (format 1.0) reading and writing for little-endian f32 and u8 arrays in C
//! order: what the fixtures and `predict` use.

use std::path::Path;

use crate::{Error, Result};

/// An array read from a `.npy` file.
#[derive(Clone, Debug, PartialEq)]
pub struct NpyArray<T> {
    pub shape: Vec<usize>,
    pub data: Vec<T>,
}

fn bad(path: &Path, reason: impl Into<String>) -> Error {
    Error::Invalid {
        what: format!("npy file `{}`", path.display()),
        reason: reason.into(),
    }
}

fn read_raw(path: &Path, descr: &str, item: usize) -> Result<(Vec<usize>, Vec<u8>)> {
    let bytes = std::fs::read(path).map_err(|source| Error::Io {
        path: path.to_path_buf(),
        source,
    })?;
    if bytes.len() < 10 || &bytes[..6] != b"\x93NUMPY" {
        return Err(bad(path, "no npy magic"));
    }
    let (header_len, start) = match bytes[6] {
        1 => (u16::from_le_bytes([bytes[8], bytes[9]]) as usize, 10),
        2 | 3 if bytes.len() >= 12 => (
            u32::from_le_bytes([bytes[8], bytes[9], bytes[10], bytes[11]]) as usize,
            12,
        ),
        v => return Err(bad(path, format!("unsupported npy version {v}"))),
    };
    let header = bytes
        .get(start..start + header_len)
        .and_then(|h| std::str::from_utf8(h).ok())
        .ok_or_else(|| bad(path, "truncated header"))?;
    if !header.contains(&format!("'descr': '{descr}'")) {
        return Err(bad(
            path,
            format!("expected dtype `{descr}`, header is {header}"),
        ));
    }
    if header.contains("'fortran_order': True") {
        return Err(bad(path, "fortran order is not supported"));
    }
    let shape_text = header
        .split("'shape': (")
        .nth(1)
        .and_then(|r| r.split(')').next())
        .ok_or_else(|| bad(path, "no shape"))?;
    let shape: Vec<usize> = shape_text
        .split(',')
        .map(str::trim)
        .filter(|s| !s.is_empty())
        .map(|s| {
            s.parse()
                .map_err(|_| bad(path, format!("bad shape `{shape_text}`")))
        })
        .collect::<Result<_>>()?;
    let n: usize = shape.iter().product();
    let data = bytes[start + header_len..].to_vec();
    if data.len() != n * item {
        return Err(bad(
            path,
            format!("expected {} data bytes, got {}", n * item, data.len()),
        ));
    }
    Ok((shape, data))
}

/// Reads a little-endian f32 array.
pub fn read_f32(path: impl AsRef<Path>) -> Result<NpyArray<f32>> {
    let (shape, data) = read_raw(path.as_ref(), "<f4", 4)?;
    Ok(NpyArray {
        shape,
        data: data
            .chunks_exact(4)
            .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
            .collect(),
    })
}

/// Reads a u8 array.
pub fn read_u8(path: impl AsRef<Path>) -> Result<NpyArray<u8>> {
    let (shape, data) = read_raw(path.as_ref(), "|u1", 1)?;
    Ok(NpyArray { shape, data })
}

/// The bytes of a `.npy` file holding `data` (f32, C order) of `shape`.
pub fn encode_f32(shape: &[usize], data: &[f32]) -> Vec<u8> {
    let dims: Vec<String> = shape.iter().map(|d| d.to_string()).collect();
    let shape_text = if dims.len() == 1 {
        format!("{},", dims[0])
    } else {
        dims.join(", ")
    };
    let mut header =
        format!("{{'descr': '<f4', 'fortran_order': False, 'shape': ({shape_text}), }}");
    // Pad so that the data starts at a multiple of 64 bytes, ending the header with '\n'.
    let total = 10 + header.len() + 1;
    header.push_str(&" ".repeat(total.div_ceil(64) * 64 - total));
    header.push('\n');
    let mut out = Vec::with_capacity(10 + header.len() + data.len() * 4);
    out.extend_from_slice(b"\x93NUMPY\x01\x00");
    out.extend_from_slice(&(header.len() as u16).to_le_bytes());
    out.extend_from_slice(header.as_bytes());
    for v in data {
        out.extend_from_slice(&v.to_le_bytes());
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn roundtrip_f32() {
        let dir = std::env::temp_dir().join(format!("bayesdepth-npy-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("a.npy");
        let data: Vec<f32> = (0..12).map(|i| i as f32 * 0.5).collect();
        std::fs::write(&path, encode_f32(&[3, 4], &data)).unwrap();
        let back = read_f32(&path).unwrap();
        assert_eq!(back.shape, vec![3, 4]);
        assert_eq!(back.data, data);
        assert!(read_u8(&path).is_err());
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
