//! A dense relative depth prior computed by a user-supplied ONNX model (MiDaS, DPT,
//! Depth-Anything exported to ONNX), run in-process with the pure-Rust runtime `tract-onnx`.
//! Behind the `onnx` cargo feature; no weights ship with reloc.
//!
//! The model must take one `[1, 3, H, W]` float input (RGB, channel-first, normalised as
//! `(x / 255 − mean) / std`) and give one output whose last two dimensions are the prior's
//! `[h, w]` (e.g. `[1, 1, h, w]`, `[1, h, w]` or `[h, w]`); the output is resized (bilinear) to
//! the image size. Inverse depth (what MiDaS/DPT/Depth-Anything output) unless stated.

use std::path::{Path, PathBuf};

use image::RgbImage;
use reloc_data::DepthMap;
use serde::{Deserialize, Serialize};
use tract_onnx::prelude::*;

use crate::{DenseKind, DensePrior, DepthError, RelativeDepth};

/// How images are fed to the network.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct OnnxPriorConfig {
    /// Network input size (the image is resized to it, bilinear).
    pub input_width: u32,
    pub input_height: u32,
    /// Per-channel normalisation `(x / 255 − mean) / std`. Default ImageNet (DPT-Hybrid and
    /// Depth-Anything); MiDaS v3 DPT-Large uses mean = std = 0.5.
    pub mean: [f32; 3],
    pub std: [f32; 3],
    /// What the output means.
    pub kind: DenseKind,
}

impl Default for OnnxPriorConfig {
    fn default() -> Self {
        Self {
            input_width: 384,
            input_height: 384,
            mean: [0.485, 0.456, 0.406],
            std: [0.229, 0.224, 0.225],
            kind: DenseKind::InverseDepth,
        }
    }
}

type Plan = TypedRunnableModel<TypedModel>;

/// The loaded, optimised model.
pub struct OnnxPrior {
    pub path: PathBuf,
    pub config: OnnxPriorConfig,
    plan: Plan,
}

fn onnx_err(path: &Path, e: impl std::fmt::Display) -> DepthError {
    DepthError::Format {
        file: path.display().to_string(),
        message: format!("ONNX model: {e}"),
    }
}

impl OnnxPrior {
    /// Load and optimise `path` for inputs of `config`'s size.
    pub fn load(path: &Path, config: OnnxPriorConfig) -> Result<Self, DepthError> {
        if config.input_width == 0 || config.input_height == 0 {
            return Err(onnx_err(path, "input size must be positive"));
        }
        let shape = [
            1,
            3,
            config.input_height as usize,
            config.input_width as usize,
        ];
        let plan = tract_onnx::onnx()
            .model_for_path(path)
            .and_then(|m| m.with_input_fact(0, f32::fact(shape).into()))
            .and_then(|m| m.into_optimized())
            .and_then(|m| m.into_runnable())
            .map_err(|e| onnx_err(path, format!("{e:#}")))?;
        Ok(Self {
            path: path.to_path_buf(),
            config,
            plan,
        })
    }

    /// Run the network on one image: the raw output `[h, w]` before resizing.
    pub fn infer(&self, rgb: &RgbImage) -> Result<(u32, u32, Vec<f32>), DepthError> {
        let c = &self.config;
        let (w, h) = (c.input_width, c.input_height);
        let resized;
        let img = if rgb.dimensions() == (w, h) {
            rgb
        } else {
            resized = image::imageops::resize(rgb, w, h, image::imageops::FilterType::Triangle);
            &resized
        };
        let input: Tensor = tract_ndarray::Array4::from_shape_fn(
            (1, 3, h as usize, w as usize),
            |(_, ch, y, x)| {
                let v = img.get_pixel(x as u32, y as u32).0[ch] as f32 / 255.0;
                (v - c.mean[ch]) / c.std[ch]
            },
        )
        .into();
        let out = self
            .plan
            .run(tvec!(input.into()))
            .map_err(|e| onnx_err(&self.path, format!("{e:#}")))?;
        let first = out
            .first()
            .ok_or_else(|| onnx_err(&self.path, "the model has no output"))?;
        let view = first
            .to_array_view::<f32>()
            .map_err(|e| onnx_err(&self.path, format!("output is not f32: {e}")))?;
        let dims = view.shape().to_vec();
        if dims.len() < 2 || dims[..dims.len() - 2].iter().any(|d| *d != 1) {
            return Err(onnx_err(
                &self.path,
                format!("output shape {dims:?}: expected [.., 1, h, w] for one image"),
            ));
        }
        let (oh, ow) = (dims[dims.len() - 2], dims[dims.len() - 1]);
        Ok((ow as u32, oh as u32, view.iter().copied().collect()))
    }
}

/// Bilinear resize of a `[h, w]` field (pixel centres aligned, as `align_corners = false`).
fn bilinear(src: &[f32], sw: u32, sh: u32, dw: u32, dh: u32) -> Vec<f32> {
    let at = |x: i64, y: i64| {
        let x = x.clamp(0, sw as i64 - 1) as usize;
        let y = y.clamp(0, sh as i64 - 1) as usize;
        src[y * sw as usize + x]
    };
    let mut out = Vec::with_capacity((dw * dh) as usize);
    for y in 0..dh {
        let fy = ((y as f64 + 0.5) * sh as f64 / dh as f64 - 0.5).max(0.0);
        let (y0, ty) = (fy.floor() as i64, (fy - fy.floor()) as f32);
        for x in 0..dw {
            let fx = ((x as f64 + 0.5) * sw as f64 / dw as f64 - 0.5).max(0.0);
            let (x0, tx) = (fx.floor() as i64, (fx - fx.floor()) as f32);
            let top = at(x0, y0) * (1.0 - tx) + at(x0 + 1, y0) * tx;
            let bottom = at(x0, y0 + 1) * (1.0 - tx) + at(x0 + 1, y0 + 1) * tx;
            out.push(top * (1.0 - ty) + bottom * ty);
        }
    }
    out
}

impl DensePrior for OnnxPrior {
    fn name(&self) -> String {
        format!("onnx:{}", self.path.display())
    }

    fn predict(
        &self,
        _frame_name: &str,
        rgb: &RgbImage,
        _sparse: &DepthMap,
    ) -> Result<RelativeDepth, DepthError> {
        let (ow, oh, values) = self.infer(rgb)?;
        let (w, h) = rgb.dimensions();
        let values = if (ow, oh) == (w, h) {
            values
        } else {
            bilinear(&values, ow, oh, w, h)
        };
        Ok(RelativeDepth {
            width: w,
            height: h,
            values,
            kind: self.config.kind,
        })
    }
}

/// A tiny ONNX model made here, byte by byte (no ONNX tooling needed): `y = ReduceMean(x, axes
/// = [1], keepdims = 1)` for `x: [1, 3, h, w]` (opset 13), i.e. the channel mean as the
/// "prior". For tests and for trying `reloc depth --dense onnx:` without a real network.
pub fn channel_mean_model(h: u64, w: u64) -> Vec<u8> {
    pb::channel_mean_model(h, w)
}

mod pb {
    /// A minimal protobuf writer, enough to make an ONNX file here (the test's model is made
    /// by the project itself, no Python or ONNX tooling involved).
    #[derive(Default)]
    struct Pb(Vec<u8>);
    impl Pb {
        fn varint(&mut self, mut v: u64) {
            loop {
                let b = (v & 0x7f) as u8;
                v >>= 7;
                if v == 0 {
                    self.0.push(b);
                    break;
                }
                self.0.push(b | 0x80);
            }
        }
        fn int(mut self, field: u64, v: u64) -> Self {
            self.varint(field << 3);
            self.varint(v);
            self
        }
        fn bytes(mut self, field: u64, b: &[u8]) -> Self {
            self.varint((field << 3) | 2);
            self.varint(b.len() as u64);
            self.0.extend_from_slice(b);
            self
        }
        fn str(self, field: u64, s: &str) -> Self {
            self.bytes(field, s.as_bytes())
        }
        fn msg(self, field: u64, m: Pb) -> Self {
            self.bytes(field, &m.0)
        }
    }

    fn value_info(name: &str, dims: &[u64]) -> Pb {
        let mut shape = Pb::default();
        for d in dims {
            shape = shape.msg(1, Pb::default().int(1, *d)); // Dimension.dim_value
        }
        let tensor = Pb::default().int(1, 1).msg(2, shape); // elem_type FLOAT, shape
        Pb::default()
            .str(1, name)
            .msg(2, Pb::default().msg(1, tensor))
    }

    /// `y = ReduceMean(x, axes = [1], keepdims = 1)` (opset 13): the channel mean.
    pub fn channel_mean_model(h: u64, w: u64) -> Vec<u8> {
        let axes = Pb::default().str(1, "axes").int(8, 1).int(20, 7); // ints [1], type INTS
        let keep = Pb::default().str(1, "keepdims").int(3, 1).int(20, 2); // i 1, type INT
        let node = Pb::default()
            .str(1, "x")
            .str(2, "y")
            .str(3, "mean")
            .str(4, "ReduceMean")
            .msg(5, axes)
            .msg(5, keep);
        let graph = Pb::default()
            .msg(1, node)
            .str(2, "channel_mean")
            .msg(11, value_info("x", &[1, 3, h, w]))
            .msg(12, value_info("y", &[1, 1, h, w]));
        Pb::default()
            .int(1, 7) // ir_version
            .msg(8, Pb::default().str(1, "").int(2, 13)) // opset_import
            .msg(7, graph)
            .0
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn runs_a_tiny_onnx_model_exactly() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("mean.onnx");
        std::fs::write(&path, super::channel_mean_model(3, 4)).unwrap();
        let cfg = OnnxPriorConfig {
            input_width: 4,
            input_height: 3,
            mean: [0.0; 3],
            std: [1.0; 3],
            kind: DenseKind::InverseDepth,
        };
        let prior = OnnxPrior::load(&path, cfg).unwrap();
        let rgb = RgbImage::from_fn(4, 3, |x, y| {
            image::Rgb([(x * 60) as u8, (y * 100) as u8, 51])
        });
        let sparse = DepthMap::new(4, 3);
        let r = prior.predict("f", &rgb, &sparse).unwrap();
        assert_eq!((r.width, r.height), (4, 3));
        for y in 0..3u32 {
            for x in 0..4u32 {
                // (60x + 100y + 51) / (3 · 255), by hand.
                let want = (60 * x + 100 * y + 51) as f32 / 765.0;
                let got = r.values[(y * 4 + x) as usize];
                assert!((got - want).abs() < 1e-6, "({x},{y}) {got} vs {want}");
            }
        }
        // A larger image is resized to the network input (bilinear) and the output back to the
        // image size (bilinear): for the channel-mean model the result must equal the channel
        // mean of the resized image, resized back, computed here from the pieces.
        let big = RgbImage::from_fn(8, 6, |x, y| {
            image::Rgb([(x * 30) as u8, (y * 40) as u8, ((x + y) * 10) as u8])
        });
        let r = prior.predict("f", &big, &DepthMap::new(8, 6)).unwrap();
        assert_eq!((r.width, r.height, r.values.len()), (8, 6, 48));
        let small = image::imageops::resize(&big, 4, 3, image::imageops::FilterType::Triangle);
        let mean: Vec<f32> = small
            .pixels()
            .map(|p| p.0.iter().map(|v| *v as f32).sum::<f32>() / 765.0)
            .collect();
        let want = bilinear(&mean, 4, 3, 8, 6);
        for (i, (a, b)) in r.values.iter().zip(&want).enumerate() {
            assert!((a - b).abs() < 1e-5, "pixel {i}: {a} vs {b}");
        }
        // Not a constant: the gradient survives both resizes.
        assert!(r.values[47] > r.values[0] + 0.2);
    }

    #[test]
    fn bad_files_are_errors_naming_the_file() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("junk.onnx");
        std::fs::write(&path, b"not a protobuf at all \xff\xff").unwrap();
        let err = OnnxPrior::load(&path, OnnxPriorConfig::default())
            .err()
            .unwrap();
        assert!(err.to_string().contains("junk.onnx"), "{err}");
        let missing = dir.path().join("missing.onnx");
        let err = OnnxPrior::load(&missing, OnnxPriorConfig::default())
            .err()
            .unwrap();
        assert!(err.to_string().contains("missing.onnx"), "{err}");
    }

    #[test]
    fn bilinear_by_hand() {
        // 2x1 -> 4x1 with centres aligned: x' = (x + 0.5)/2 - 0.5 = -0.25, 0.25, 0.75, 1.25 →
        // clamped 0, 0.25, 0.75, 1 (edge) → 0, 2.5, 7.5, 10 for values [0, 10].
        let v = bilinear(&[0.0, 10.0], 2, 1, 4, 1);
        let want = [0.0, 2.5, 7.5, 10.0];
        for (a, b) in v.iter().zip(want) {
            assert!((a - b).abs() < 1e-6, "{v:?}");
        }
    }
}
