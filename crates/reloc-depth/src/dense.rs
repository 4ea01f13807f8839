//! Dense relative depth priors behind one trait.

use std::path::{Path, PathBuf};

use image::RgbImage;
use reloc_data::DepthMap;
use serde::{Deserialize, Serialize};

use crate::DepthError;

/// What a prior's values mean. Monocular networks (MiDaS, DPT, Depth-Anything) output
/// *relative inverse depth* (disparity) up to an unknown scale and shift; some tools write depth.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum DenseKind {
    InverseDepth,
    Depth,
}

/// A dense relative depth prior, `[H * W]` row-major.
#[derive(Clone, Debug, PartialEq)]
pub struct RelativeDepth {
    pub width: u32,
    pub height: u32,
    pub values: Vec<f32>,
    pub kind: DenseKind,
}

impl RelativeDepth {
    /// Values in inverse-depth-like form (inverse depth priors as they are, depth priors
    /// inverted; non-positive depths become NaN), for alignment.
    pub fn inverse_like(&self) -> Vec<f64> {
        self.values
            .iter()
            .map(|v| match self.kind {
                DenseKind::InverseDepth => *v as f64,
                DenseKind::Depth if *v > 0.0 => 1.0 / *v as f64,
                DenseKind::Depth => f64::NAN,
            })
            .collect()
    }

    /// Nearest-neighbour resize.
    pub fn resized(&self, width: u32, height: u32) -> Self {
        let mut values = Vec::with_capacity(width as usize * height as usize);
        for y in 0..height {
            let sy = (((y as f64 + 0.5) * self.height as f64 / height as f64) as u32)
                .min(self.height - 1);
            for x in 0..width {
                let sx = (((x as f64 + 0.5) * self.width as f64 / width as f64) as u32)
                    .min(self.width - 1);
                values.push(self.values[(sy * self.width + sx) as usize]);
            }
        }
        Self {
            width,
            height,
            values,
            kind: self.kind,
        }
    }
}

/// A source of dense relative depth for a frame.
pub trait DensePrior: Sync {
    /// Short name for reports.
    fn name(&self) -> String;
    /// The prior for the frame named `frame_name` with colour `rgb` and sparse depth `sparse`
    /// (same size as `rgb`); the result must have the size of `rgb`.
    fn predict(
        &self,
        frame_name: &str,
        rgb: &RgbImage,
        sparse: &DepthMap,
    ) -> Result<RelativeDepth, DepthError>;
}

/// Priors computed by the user with a monocular depth network and saved as files
/// `<dir>/<frame name with its extension replaced>.{npy,pfm,png}` (`/` in names kept as
/// sub-folders). `.npy`: 2-D (or `[1, H, W]`) little-endian `f4`/`f8`/`u2`, C order; `.pfm`:
/// greyscale `Pf`; `.png`: 16-bit single channel.
pub struct FilePrior {
    pub dir: PathBuf,
    pub kind: DenseKind,
}

impl FilePrior {
    pub fn path_for(&self, frame_name: &str) -> Option<PathBuf> {
        let stem = reloc_data::name_stem(frame_name);
        ["npy", "pfm", "png"]
            .iter()
            .map(|e| self.dir.join(format!("{stem}.{e}")))
            .find(|p| p.is_file())
    }
}

impl DensePrior for FilePrior {
    fn name(&self) -> String {
        format!("files in {} ({:?})", self.dir.display(), self.kind)
    }

    fn predict(
        &self,
        frame_name: &str,
        rgb: &RgbImage,
        _sparse: &DepthMap,
    ) -> Result<RelativeDepth, DepthError> {
        let path = self
            .path_for(frame_name)
            .ok_or_else(|| DepthError::Format {
                file: self.dir.join(frame_name).display().to_string(),
                message: "no .npy, .pfm or .png prior for this frame".into(),
            })?;
        let r = read_prior(&path, self.kind)?;
        Ok(if (r.width, r.height) != rgb.dimensions() {
            r.resized(rgb.width(), rgb.height())
        } else {
            r
        })
    }
}

/// Read a prior file by extension.
pub fn read_prior(path: &Path, kind: DenseKind) -> Result<RelativeDepth, DepthError> {
    let bytes = std::fs::read(path).map_err(|e| reloc_data::DataError::io(path, e))?;
    let name = path.display().to_string();
    let (width, height, values) = match path.extension().and_then(|e| e.to_str()) {
        Some("npy") => parse_npy(&bytes, &name)?,
        Some("pfm") => parse_pfm(&bytes, &name)?,
        Some("png") => {
            let img = image::load_from_memory(&bytes).map_err(|e| DepthError::Format {
                file: name.clone(),
                message: e.to_string(),
            })?;
            let l = img.into_luma16();
            let (w, h) = l.dimensions();
            (w, h, l.into_raw().into_iter().map(|v| v as f32).collect())
        }
        _ => {
            return Err(DepthError::Format {
                file: name,
                message: "expected .npy, .pfm or .png".into(),
            })
        }
    };
    Ok(RelativeDepth {
        width,
        height,
        values,
        kind,
    })
}

fn fmt_err(file: &str, message: impl Into<String>) -> DepthError {
    DepthError::Format {
        file: file.to_string(),
        message: message.into(),
    }
}

/// Parse a `.npy` array: 2-D or `[1, H, W]`, little-endian `<f4`, `<f8` or `<u2`, C order.
pub fn parse_npy(bytes: &[u8], file: &str) -> Result<(u32, u32, Vec<f32>), DepthError> {
    if bytes.len() < 10 || &bytes[..6] != b"\x93NUMPY" {
        return Err(fmt_err(file, "not a .npy file (bad magic)"));
    }
    let major = bytes[6];
    let (hlen, start): (usize, usize) = if major == 1 {
        (u16::from_le_bytes([bytes[8], bytes[9]]) as usize, 10)
    } else {
        if bytes.len() < 12 {
            return Err(fmt_err(file, "truncated header"));
        }
        (
            u32::from_le_bytes([bytes[8], bytes[9], bytes[10], bytes[11]]) as usize,
            12,
        )
    };
    let header = bytes
        .get(start..start.saturating_add(hlen))
        .ok_or_else(|| fmt_err(file, "truncated header"))?;
    let header = String::from_utf8_lossy(header);
    let descr = if header.contains("'<f4'") {
        4
    } else if header.contains("'<f8'") {
        8
    } else if header.contains("'<u2'") {
        2
    } else {
        return Err(fmt_err(
            file,
            format!("unsupported dtype in header {header}"),
        ));
    };
    if header.contains("'fortran_order': True") {
        return Err(fmt_err(file, "Fortran-order arrays are not supported"));
    }
    let shape_str = header
        .split("'shape':")
        .nth(1)
        .and_then(|s| s.split('(').nth(1))
        .and_then(|s| s.split(')').next())
        .ok_or_else(|| fmt_err(file, "no shape in header"))?;
    let dims: Vec<usize> = shape_str
        .split(',')
        .map(str::trim)
        .filter(|s| !s.is_empty())
        .map(|s| s.parse::<usize>())
        .collect::<Result<_, _>>()
        .map_err(|_| fmt_err(file, format!("bad shape ({shape_str})")))?;
    let (h, w) = match dims.as_slice() {
        [h, w] => (*h, *w),
        [1, h, w] => (*h, *w),
        _ => {
            return Err(fmt_err(
                file,
                format!("expected a 2-D array, shape ({shape_str})"),
            ))
        }
    };
    let data = &bytes[start + hlen..];
    let n = h
        .checked_mul(w)
        .ok_or_else(|| fmt_err(file, "shape overflows"))?;
    if data.len() < n.saturating_mul(descr) || w > u32::MAX as usize || h > u32::MAX as usize {
        return Err(fmt_err(
            file,
            format!("{} data bytes for shape {h}x{w}", data.len()),
        ));
    }
    let values = (0..n)
        .map(|i| {
            let b = &data[i * descr..(i + 1) * descr];
            match descr {
                4 => f32::from_le_bytes([b[0], b[1], b[2], b[3]]),
                8 => f64::from_le_bytes([b[0], b[1], b[2], b[3], b[4], b[5], b[6], b[7]]) as f32,
                _ => u16::from_le_bytes([b[0], b[1]]) as f32,
            }
        })
        .collect();
    Ok((w as u32, h as u32, values))
}

/// Parse a greyscale `.pfm` (`Pf`, width height, scale: negative = little-endian; rows stored
/// bottom to top).
pub fn parse_pfm(bytes: &[u8], file: &str) -> Result<(u32, u32, Vec<f32>), DepthError> {
    // Three whitespace-separated header tokens after the magic, then one whitespace byte.
    let mut pos = 0;
    let mut tokens = Vec::new();
    while tokens.len() < 4 && pos < bytes.len() {
        while pos < bytes.len() && bytes[pos].is_ascii_whitespace() {
            pos += 1;
        }
        let s = pos;
        while pos < bytes.len() && !bytes[pos].is_ascii_whitespace() {
            pos += 1;
        }
        tokens.push(String::from_utf8_lossy(&bytes[s..pos]).into_owned());
    }
    pos += 1;
    if tokens.len() < 4 || tokens[0] != "Pf" {
        return Err(fmt_err(file, "not a greyscale PFM (expected `Pf` header)"));
    }
    let w: usize = tokens[1].parse().map_err(|_| fmt_err(file, "bad width"))?;
    let h: usize = tokens[2].parse().map_err(|_| fmt_err(file, "bad height"))?;
    let scale: f64 = tokens[3].parse().map_err(|_| fmt_err(file, "bad scale"))?;
    let n = w
        .checked_mul(h)
        .ok_or_else(|| fmt_err(file, "size overflows"))?;
    let data = bytes.get(pos..).unwrap_or(&[]);
    if data.len() < n.saturating_mul(4) || w > u32::MAX as usize {
        return Err(fmt_err(
            file,
            format!("{} data bytes for {w}x{h}", data.len()),
        ));
    }
    let mut values = vec![0.0f32; n];
    for row in 0..h {
        for col in 0..w {
            let i = (row * w + col) * 4;
            let b = [data[i], data[i + 1], data[i + 2], data[i + 3]];
            let v = if scale < 0.0 {
                f32::from_le_bytes(b)
            } else {
                f32::from_be_bytes(b)
            };
            values[(h - 1 - row) * w + col] = v;
        }
    }
    Ok((w as u32, h as u32, values))
}

/// Built-in prior that needs no weights: edge-aware densification of the sparse depth guided by
/// the colour image. Inverse sparse depth is first filled everywhere by push-pull (coarse-to-fine
/// averaging), then `iterations` Jacobi sweeps of colour-weighted diffusion over the 4-neighbours
/// (weight `exp(−|ΔI|² / 2σ²)`, `σ = colour_sigma` in 0..255 units) smooth it while respecting
/// image edges; sparse pixels stay fixed. Output: inverse depth (metric up to the alignment,
/// which then is close to the identity).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct EdgeAwareDensify {
    pub iterations: usize,
    pub colour_sigma: f64,
}

impl Default for EdgeAwareDensify {
    fn default() -> Self {
        Self {
            iterations: 40,
            colour_sigma: 12.0,
        }
    }
}

fn push_pull(values: &[f32], weights: &[f32], w: usize, h: usize) -> Vec<f32> {
    if w <= 1 && h <= 1 || weights.iter().all(|x| *x > 0.0) {
        return values
            .iter()
            .zip(weights)
            .map(|(v, wt)| if *wt > 0.0 { *v } else { 0.0 })
            .collect();
    }
    let (cw, ch) = (w.div_ceil(2), h.div_ceil(2));
    let mut cv = vec![0.0f32; cw * ch];
    let mut cwt = vec![0.0f32; cw * ch];
    for y in 0..h {
        for x in 0..w {
            let i = y * w + x;
            let j = (y / 2) * cw + x / 2;
            cv[j] += values[i] * weights[i];
            cwt[j] += weights[i];
        }
    }
    for j in 0..cv.len() {
        if cwt[j] > 0.0 {
            cv[j] /= cwt[j];
            cwt[j] = cwt[j].min(1.0);
        }
    }
    let coarse = push_pull(&cv, &cwt, cw, ch);
    (0..w * h)
        .map(|i| {
            if weights[i] > 0.0 {
                values[i]
            } else {
                coarse[(i / w / 2) * cw + (i % w) / 2]
            }
        })
        .collect()
}

impl DensePrior for EdgeAwareDensify {
    fn name(&self) -> String {
        format!(
            "edge-aware densification ({} iterations, colour sigma {})",
            self.iterations, self.colour_sigma
        )
    }

    fn predict(
        &self,
        _frame_name: &str,
        rgb: &RgbImage,
        sparse: &DepthMap,
    ) -> Result<RelativeDepth, DepthError> {
        let (w, h) = (sparse.width as usize, sparse.height as usize);
        if rgb.dimensions() != (sparse.width, sparse.height) {
            return Err(DepthError::Size {
                what: "sparse depth".into(),
                got_w: sparse.width,
                got_h: sparse.height,
                want_w: rgb.width(),
                want_h: rgb.height(),
            });
        }
        let fixed: Vec<bool> = sparse
            .depth_m
            .iter()
            .map(|d| *d > 0.0 && d.is_finite())
            .collect();
        let inv: Vec<f32> = sparse
            .depth_m
            .iter()
            .zip(&fixed)
            .map(|(d, f)| if *f { 1.0 / d } else { 0.0 })
            .collect();
        let wts: Vec<f32> = fixed.iter().map(|f| if *f { 1.0 } else { 0.0 }).collect();
        if !fixed.iter().any(|f| *f) {
            return Err(DepthError::Alignment("no sparse depth to densify".into()));
        }
        let mut cur = push_pull(&inv, &wts, w, h);
        let px: Vec<[f32; 3]> = rgb
            .pixels()
            .map(|p| [p.0[0] as f32, p.0[1] as f32, p.0[2] as f32])
            .collect();
        let inv2s2 = 1.0 / (2.0 * self.colour_sigma * self.colour_sigma) as f32;
        let weight = |a: usize, b: usize| -> f32 {
            let d: f32 = (0..3).map(|k| (px[a][k] - px[b][k]).powi(2)).sum();
            (-d * inv2s2).exp()
        };
        // Horizontal and vertical edge weights, computed once.
        let wx: Vec<f32> = (0..w * h)
            .map(|i| if i % w + 1 < w { weight(i, i + 1) } else { 0.0 })
            .collect();
        let wy: Vec<f32> = (0..w * h)
            .map(|i| if i / w + 1 < h { weight(i, i + w) } else { 0.0 })
            .collect();
        let mut next = cur.clone();
        for _ in 0..self.iterations {
            for i in 0..w * h {
                if fixed[i] {
                    continue;
                }
                let (mut s, mut t) = (0.0f32, 0.0f32);
                if i % w + 1 < w {
                    s += wx[i] * cur[i + 1];
                    t += wx[i];
                }
                if i % w > 0 {
                    s += wx[i - 1] * cur[i - 1];
                    t += wx[i - 1];
                }
                if i / w + 1 < h {
                    s += wy[i] * cur[i + w];
                    t += wy[i];
                }
                if i / w > 0 {
                    s += wy[i - w] * cur[i - w];
                    t += wy[i - w];
                }
                next[i] = if t > 1e-6 { s / t } else { cur[i] };
            }
            std::mem::swap(&mut cur, &mut next);
        }
        Ok(RelativeDepth {
            width: sparse.width,
            height: sparse.height,
            values: cur,
            kind: DenseKind::InverseDepth,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn npy_f4_and_errors() {
        let header = "{'descr': '<f4', 'fortran_order': False, 'shape': (2, 3), }";
        let mut h = header.to_string();
        while !(10 + h.len() + 1).is_multiple_of(64) {
            h.push(' ');
        }
        h.push('\n');
        let mut bytes = b"\x93NUMPY\x01\x00".to_vec();
        bytes.extend_from_slice(&(h.len() as u16).to_le_bytes());
        bytes.extend_from_slice(h.as_bytes());
        for v in [1.0f32, 2.0, 3.0, 4.0, 5.0, 6.0] {
            bytes.extend_from_slice(&v.to_le_bytes());
        }
        let (w, hh, v) = parse_npy(&bytes, "a.npy").unwrap();
        assert_eq!((w, hh), (3, 2));
        assert_eq!(v, vec![1.0, 2.0, 3.0, 4.0, 5.0, 6.0]);
        assert!(parse_npy(&bytes[..bytes.len() - 4], "a.npy")
            .unwrap_err()
            .to_string()
            .contains("a.npy"));
        assert!(parse_npy(b"garbage", "b.npy").is_err());
    }

    #[test]
    fn pfm_rows_bottom_to_top() {
        let mut bytes = b"Pf\n2 2\n-1.0\n".to_vec();
        for v in [1.0f32, 2.0, 3.0, 4.0] {
            bytes.extend_from_slice(&v.to_le_bytes());
        }
        let (_, _, v) = parse_pfm(&bytes, "a.pfm").unwrap();
        assert_eq!(v, vec![3.0, 4.0, 1.0, 2.0]);
        assert!(parse_pfm(b"PF\n1 1\n-1\n", "x").is_err());
        assert!(parse_pfm(b"Pf\n100000 100000\n-1\n", "x").is_err());
    }

    #[test]
    fn densify_respects_colour_edges() {
        // Left half dark at depth 1 m, right half bright at 4 m; one sparse pixel per half.
        let (w, h) = (16u32, 8u32);
        let rgb = RgbImage::from_fn(w, h, |x, _| {
            if x < 8 {
                image::Rgb([20, 20, 20])
            } else {
                image::Rgb([230, 230, 230])
            }
        });
        let mut sparse = DepthMap::new(w, h);
        sparse.depth_m[(4 * w + 2) as usize] = 1.0;
        sparse.depth_m[(4 * w + 13) as usize] = 4.0;
        let r = EdgeAwareDensify::default()
            .predict("f", &rgb, &sparse)
            .unwrap();
        let at = |x: u32, y: u32| 1.0 / r.values[(y * w + x) as usize];
        assert!((at(6, 0) - 1.0).abs() < 0.1, "{}", at(6, 0));
        assert!((at(9, 7) - 4.0).abs() < 0.4, "{}", at(9, 7));
    }
}
