//! Reading NumPy's `.npy` files of floats: depth maps and disparities computed elsewhere (a
//! depth model run on another machine) come as these.

use std::path::Path;

/// A file that is not a float `.npy` vti can read.
#[derive(Debug, thiserror::Error)]
#[error("{0}")]
pub struct NpyError(String);

/// The shape and the values (as f32, in C order) of a little-endian float16/32/64 `.npy`.
pub fn read_f32(path: &Path) -> Result<(Vec<usize>, Vec<f32>), NpyError> {
    let bytes = std::fs::read(path).map_err(|e| NpyError(e.to_string()))?;
    parse(&bytes)
}

fn parse(bytes: &[u8]) -> Result<(Vec<usize>, Vec<f32>), NpyError> {
    let bad = |what: &str| NpyError(format!("not a .npy file vti reads: {what}"));
    if bytes.len() < 10 || &bytes[..6] != b"\x93NUMPY" {
        return Err(bad("no NumPy magic"));
    }
    // Version 1 has a 2-byte header length, versions 2 and 3 a 4-byte one.
    let (len, start) = match bytes[6] {
        1 => (u16::from_le_bytes([bytes[8], bytes[9]]) as usize, 10),
        2 | 3 if bytes.len() >= 12 => (u32::from_le_bytes([bytes[8], bytes[9], bytes[10], bytes[11]]) as usize, 12),
        v => return Err(bad(&format!("format version {v}"))),
    };
    let header = bytes.get(start..start + len).ok_or_else(|| bad("a cut header"))?;
    let header = std::str::from_utf8(header).map_err(|_| bad("a header that is not text"))?;
    let field = |key: &str| -> Option<&str> {
        let at = header.find(&format!("'{key}'"))? + key.len() + 2;
        Some(header[at..].trim_start().strip_prefix(':')?.trim_start())
    };
    let descr = field("descr").and_then(|d| d.strip_prefix('\'')).and_then(|d| d.split('\'').next()).ok_or_else(|| bad("no descr"))?;
    if field("fortran_order").is_some_and(|f| f.starts_with("True")) {
        return Err(bad("Fortran order (save it with np.ascontiguousarray)"));
    }
    let shape_text = field("shape").and_then(|s| s.strip_prefix('(')).and_then(|s| s.split(')').next()).ok_or_else(|| bad("no shape"))?;
    let shape: Vec<usize> = shape_text
        .split(',')
        .map(str::trim)
        .filter(|s| !s.is_empty())
        .map(|s| s.parse().map_err(|_| bad("a shape that is not numbers")))
        .collect::<Result<_, _>>()?;
    let count: usize = shape.iter().product();
    let data = &bytes[start + len..];
    let values: Vec<f32> = match descr {
        "<f4" | "=f4" => chunks(data, count, 4, |b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))?,
        "<f8" | "=f8" => chunks(data, count, 8, |b| f64::from_le_bytes([b[0], b[1], b[2], b[3], b[4], b[5], b[6], b[7]]) as f32)?,
        "<f2" | "=f2" => chunks(data, count, 2, |b| half(u16::from_le_bytes([b[0], b[1]])))?,
        other => return Err(bad(&format!("values of type {other} (float16, float32 or float64 wanted)"))),
    };
    Ok((shape, values))
}

fn chunks(data: &[u8], count: usize, size: usize, f: impl Fn(&[u8]) -> f32) -> Result<Vec<f32>, NpyError> {
    if data.len() < count * size {
        return Err(NpyError(format!("not a .npy file vti reads: {} bytes of data for {count} values", data.len())));
    }
    Ok(data[..count * size].chunks_exact(size).map(f).collect())
}

/// An IEEE half-precision float.
fn half(h: u16) -> f32 {
    let sign = if h >> 15 == 1 { -1.0 } else { 1.0 };
    let exp = ((h >> 10) & 0x1f) as i32;
    let frac = (h & 0x3ff) as f32;
    sign * match exp {
        0 => frac * 2f32.powi(-24),
        31 => if frac == 0.0 { f32::INFINITY } else { f32::NAN },
        e => (1.0 + frac / 1024.0) * 2f32.powi(e - 15),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A version 1 `.npy` as NumPy writes it (header padded to 64 bytes with a newline).
    fn npy(descr: &str, shape: &str, data: &[u8]) -> Vec<u8> {
        let mut header = format!("{{'descr': '{descr}', 'fortran_order': False, 'shape': {shape}, }}");
        while (10 + header.len() + 1) % 64 != 0 {
            header.push(' ');
        }
        header.push('\n');
        let mut out = b"\x93NUMPY\x01\x00".to_vec();
        out.extend((header.len() as u16).to_le_bytes());
        out.extend(header.as_bytes());
        out.extend(data);
        out
    }

    #[test]
    fn floats_of_each_width_are_read_in_c_order() {
        let f4: Vec<u8> = [1.5f32, -2.0, 3.25, 0.0, 7.0, 8.5].iter().flat_map(|v| v.to_le_bytes()).collect();
        let (shape, v) = parse(&npy("<f4", "(2, 3)", &f4)).unwrap();
        assert_eq!((shape, v), (vec![2, 3], vec![1.5, -2.0, 3.25, 0.0, 7.0, 8.5]));
        let f8: Vec<u8> = [0.25f64, 4.0].iter().flat_map(|v| v.to_le_bytes()).collect();
        assert_eq!(parse(&npy("<f8", "(1, 1, 2)", &f8)).unwrap().1, vec![0.25, 4.0]);
        // 1.0, -2.5 and 65504 (the largest half) in float16.
        let f2: Vec<u8> = [0x3c00u16, 0xc100, 0x7bff].iter().flat_map(|v| v.to_le_bytes()).collect();
        assert_eq!(parse(&npy("<f2", "(3,)", &f2)).unwrap().1, vec![1.0, -2.5, 65504.0]);
    }

    #[test]
    fn what_cannot_be_read_says_why() {
        assert!(parse(b"PNG....").unwrap_err().to_string().contains("magic"));
        let err = parse(&npy("<i8", "(1,)", &[0; 8])).unwrap_err().to_string();
        assert!(err.contains("<i8"), "{err}");
        let err = parse(&npy("<f4", "(4,)", &[0; 8])).unwrap_err().to_string();
        assert!(err.contains("8 bytes of data for 4 values"), "{err}");
    }
}
