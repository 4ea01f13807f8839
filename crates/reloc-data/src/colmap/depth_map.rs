//! COLMAP's dense depth maps (`*.geometric.bin`, `*.photometric.bin`; layout in the module
//! documentation): parsing into a [`DepthMap`], reading, encoding and writing.

use std::path::Path;

use crate::reloc_layout::write_atomic;
use crate::{DataError, DepthMap};

/// Parse a COLMAP dense depth map (`*.geometric.bin`, `*.photometric.bin`); see the module
/// documentation for the layout. Only one-channel maps are depth (normal maps have three).
pub fn parse_depth_map(bytes: &[u8], source: &str) -> Result<DepthMap, DataError> {
    let err = |offset: usize, field: &str, message: String| DataError::Binary {
        file: source.to_string(),
        offset: offset as u64,
        field: field.to_string(),
        message,
    };
    let mut pos = 0usize;
    let mut dims = [0u64; 3];
    for (k, field) in ["width", "height", "channels"].iter().enumerate() {
        // `operator>>` skips leading whitespace before each number.
        while bytes.get(pos).is_some_and(|b| b.is_ascii_whitespace()) {
            pos += 1;
        }
        let start = pos;
        let mut v: u64 = 0;
        while let Some(d) = bytes.get(pos).filter(|b| b.is_ascii_digit()) {
            v = v
                .checked_mul(10)
                .and_then(|v| v.checked_add(u64::from(d - b'0')))
                .ok_or_else(|| err(start, field, "number too large".into()))?;
            pos += 1;
        }
        if pos == start {
            return Err(err(
                start,
                field,
                "expected a decimal number in the header `width&height&channels&`".into(),
            ));
        }
        if bytes.get(pos) != Some(&b'&') {
            return Err(err(pos, field, "expected `&` after the number".into()));
        }
        pos += 1;
        dims[k] = v;
    }
    let [width, height, channels] = dims;
    if channels != 1 {
        return Err(err(
            0,
            "channels",
            format!("a depth map has 1 channel, found {channels}"),
        ));
    }
    let w = u32::try_from(width).map_err(|_| err(0, "width", format!("{width} too large")))?;
    let h = u32::try_from(height).map_err(|_| err(0, "height", format!("{height} too large")))?;
    if w == 0 || h == 0 {
        return Err(err(0, "width", format!("empty depth map {w}x{h}")));
    }
    let data = &bytes[pos..];
    let expected = (w as usize)
        .checked_mul(h as usize)
        .and_then(|n| n.checked_mul(4));
    if expected != Some(data.len()) {
        return Err(err(
            pos,
            "data",
            format!(
                "{w}x{h} float32 values need {} bytes, found {}",
                expected.map_or("too many".to_string(), |e| e.to_string()),
                data.len()
            ),
        ));
    }
    let depth_m = data
        .chunks_exact(4)
        .map(|c| {
            let d = f32::from_le_bytes([c[0], c[1], c[2], c[3]]);
            if d.is_finite() && d > 0.0 {
                d
            } else {
                0.0
            }
        })
        .collect();
    Ok(DepthMap {
        width: w,
        height: h,
        depth_m,
    })
}

/// Read a COLMAP dense depth map from disk.
pub fn read_depth_map(path: &Path) -> Result<DepthMap, DataError> {
    let bytes = std::fs::read(path).map_err(|e| DataError::io(path, e))?;
    parse_depth_map(&bytes, &path.display().to_string())
}

/// Encode a depth map in COLMAP's format (one channel).
pub fn encode_depth_map(depth: &DepthMap) -> Vec<u8> {
    let mut out = format!("{}&{}&1&", depth.width, depth.height).into_bytes();
    out.reserve(depth.depth_m.len() * 4);
    for d in &depth.depth_m {
        out.extend_from_slice(&d.to_le_bytes());
    }
    out
}

/// Write a depth map in COLMAP's format.
pub fn write_depth_map(path: &Path, depth: &DepthMap) -> Result<(), DataError> {
    if depth.depth_m.len() != depth.width as usize * depth.height as usize {
        return Err(DataError::Invalid {
            file: path.display().to_string(),
            message: format!(
                "depth map of {}x{} holds {} values",
                depth.width,
                depth.height,
                depth.depth_m.len()
            ),
        });
    }
    write_atomic(path, &encode_depth_map(depth))
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::expect_used)]
mod tests {
    use super::*;

    #[test]
    fn depth_map_layout_by_hand() {
        // 3 wide, 2 high: row-major values 1..6, with an invalid NaN and a negative value.
        let mut b = b"3&2&1&".to_vec();
        for v in [1.0f32, 2.0, f32::NAN, 4.0, -5.0, 6.0] {
            b.extend(v.to_le_bytes());
        }
        let d = parse_depth_map(&b, "d.bin").unwrap();
        assert_eq!((d.width, d.height), (3, 2));
        assert_eq!(d.get(1, 0), 2.0);
        assert_eq!(d.get(0, 1), 4.0);
        assert_eq!(d.get(2, 1), 6.0);
        assert_eq!((d.get(2, 0), d.get(1, 1)), (0.0, 0.0));
        let again = parse_depth_map(&encode_depth_map(&d), "d.bin").unwrap();
        assert_eq!(again, d);
        for (bytes, field) in [
            (&b"3&2&3&"[..], "channels"),
            (&b"3&2&1&\0\0"[..], "data"),
            (&b"3&x&1&"[..], "height"),
            (&b"3&2"[..], "height"),
            (&b"0&2&1&"[..], "width"),
            (&b"99999999999999999999999&1&1&"[..], "width"),
            (&b"4294967296&1&1&"[..], "width"),
            (&b"65536&65536&1&"[..], "data"),
        ] {
            match parse_depth_map(bytes, "d.bin") {
                Err(DataError::Binary { field: f, .. }) => assert_eq!(f, field, "{bytes:?}"),
                other => panic!("{bytes:?}: {other:?}"),
            }
        }
    }
}
