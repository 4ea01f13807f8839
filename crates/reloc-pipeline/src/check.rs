//! The synthesis check: proof on real data that geometry, conventions and intrinsics are right.
//! Frame `i` is warped with its own depth into the pose of frame `i + k` (paper Eq. 1) and
//! compared with the real frame `i + k` on the pixels the warp filled; the baseline is simply
//! copying frame `i`. A wrong pose convention or wrong intrinsics make the warp lose.

use std::path::Path;

use image::RgbImage;
use rayon::prelude::*;
use reloc_data::depth_set::{self, DepthSet};
use reloc_data::{load_frame_depth, load_rgb_resized, DepthMap, Frame, Scene};
use reloc_geometry::PinholeCamera;
use reloc_synth::metrics::masked_psnr;
use reloc_synth::{synthesize, SourceView, SynthConfig, WarpBuffers};
use serde::Serialize;

use crate::error::{bail, Context, Result};
use crate::Progress;

/// Options of the check.
#[derive(Clone, Debug, Serialize, serde::Deserialize)]
pub struct CheckOptions {
    /// Frame offsets k to test.
    pub k: Vec<usize>,
    /// Every `stride`-th frame is a source.
    pub stride: usize,
    /// Images (and depth, nearest) resized to this short side first (0: their own).
    pub short_side: u32,
    /// Splat radius in pixels (0 = single pixel, the paper's).
    pub splat_radius_px: u32,
}

impl Default for CheckOptions {
    fn default() -> Self {
        Self {
            k: vec![5, 10, 20, 40],
            stride: 10,
            short_side: 240,
            splat_radius_px: 0,
        }
    }
}

#[derive(Serialize, serde::Deserialize, Debug, Clone)]
pub struct KResult {
    pub k: usize,
    pub pairs: usize,
    #[serde(with = "reloc_geometry::json_f64")]
    pub warp_psnr_db: f64,
    #[serde(with = "reloc_geometry::json_f64")]
    pub copy_psnr_db: f64,
    #[serde(with = "reloc_geometry::json_f64")]
    pub filled_fraction: f64,
    /// Pairs where the warp's PSNR beat the copy's.
    #[serde(with = "reloc_geometry::json_f64")]
    pub warp_wins_fraction: f64,
}

#[derive(Serialize, serde::Deserialize, Debug, Clone)]
pub struct SynthCheck {
    pub dataset: String,
    pub short_side: u32,
    pub results: Vec<KResult>,
}

struct Loaded {
    rgb: RgbImage,
    depth: DepthMap,
    camera: PinholeCamera,
}

fn load(frame: &Frame, short_side: u32, set: Option<(&Path, &DepthSet)>) -> Result<Loaded> {
    let short = if short_side == 0 {
        frame.camera.width.min(frame.camera.height)
    } else {
        short_side
    };
    let (rgb, camera) = load_rgb_resized(&frame.image_path, &frame.camera, short)?;
    let depth = match set {
        Some((dir, set)) => {
            let rec = set
                .frames
                .iter()
                .find(|f| f.name == frame.name)
                .with_context(|| format!("no fused depth for {}", frame.name))?;
            depth_set::load_map(dir, set, rec)?
        }
        None => load_frame_depth(frame)?,
    };
    let depth = depth.resized_nearest(camera.width, camera.height);
    Ok(Loaded { rgb, depth, camera })
}

/// The check's table as text.
pub fn table(out: &SynthCheck) -> String {
    let mut s = format!(
        "{}: warp of frame i into frame i+k vs copying frame i (masked PSNR, dB)\n",
        out.dataset
    );
    s.push_str(&format!(
        "{:>4} {:>6} {:>10} {:>10} {:>8} {:>10}\n",
        "k", "pairs", "warp", "copy", "filled", "warp wins"
    ));
    for r in &out.results {
        s.push_str(&format!(
            "{:>4} {:>6} {:>10.2} {:>10.2} {:>7.1}% {:>9.1}%\n",
            r.k,
            r.pairs,
            r.warp_psnr_db,
            r.copy_psnr_db,
            100.0 * r.filled_fraction,
            100.0 * r.warp_wins_fraction
        ));
    }
    s
}

/// Runs the check on `scene` and returns its numbers. With `depth` (a depth-stage folder) the
/// sources use its fused maps (training frames without a map are skipped), else the frames'
/// own depth.
pub fn check(
    scene: &Scene,
    args: &CheckOptions,
    depth: Option<&Path>,
    progress: &dyn Progress,
) -> Result<SynthCheck> {
    let set = match depth {
        Some(d) => Some(depth_set::read(d)?),
        None => None,
    };
    let set_ref = depth.zip(set.as_ref());
    let in_set: std::collections::HashSet<&str> = set
        .iter()
        .flat_map(|s| s.frames.iter().map(|f| f.name.as_str()))
        .collect();
    let mut frames: Vec<&Frame> = scene
        .frames
        .iter()
        .filter(|f| {
            if set.is_some() {
                f.split == reloc_data::Split::Train
            } else {
                f.depth.is_some()
            }
        })
        .collect();
    if frames.is_empty() {
        bail!("{}: no frame has depth", scene.root.display());
    }
    frames.sort_by(|a, b| (&a.sequence, &a.name).cmp(&(&b.sequence, &b.name)));
    let mut pairs: Vec<(usize, usize, usize)> = Vec::new(); // (k, i, j)
    for &k in &args.k {
        for i in (0..frames.len().saturating_sub(k)).step_by(args.stride.max(1)) {
            if frames[i].sequence == frames[i + k].sequence
                && (set.is_none() || in_set.contains(frames[i].name.as_str()))
            {
                pairs.push((k, i, i + k));
            }
        }
    }
    progress.start("warping", pairs.len() as u64);
    let cfg = SynthConfig {
        splat_radius_px: args.splat_radius_px,
        ..SynthConfig::indoor()
    };
    let per_pair: Vec<Result<(usize, f64, f64, f64)>> = pairs
        .par_iter()
        .map_init(WarpBuffers::default, |bufs, &(k, i, j)| {
            let a = load(frames[i], args.short_side, set_ref)?;
            let short = if args.short_side == 0 {
                frames[j].camera.width.min(frames[j].camera.height)
            } else {
                args.short_side
            };
            let (b_rgb, b_cam) = load_rgb_resized(&frames[j].image_path, &frames[j].camera, short)?;
            let b = Loaded {
                rgb: b_rgb,
                depth: DepthMap::new(1, 1),
                camera: b_cam,
            };
            let src = SourceView {
                rgb: &a.rgb,
                depth: &a.depth,
                camera: a.camera,
                pose: frames[i].pose,
            };
            let view = synthesize(&[src], &b.camera, &frames[j].pose, &cfg, bufs);
            let warp = masked_psnr(&view.rgb, &b.rgb, &view.mask).unwrap_or(f64::NAN);
            let copy = masked_psnr(&a.rgb, &b.rgb, &view.mask).unwrap_or(f64::NAN);
            progress.inc();
            Ok((k, warp, copy, view.filled_fraction))
        })
        .collect();
    progress.finish();
    let mut results = Vec::new();
    for &k in &args.k {
        let rows: Vec<(f64, f64, f64)> = per_pair
            .iter()
            .filter_map(|r| r.as_ref().ok())
            .filter(|r| r.0 == k && r.1.is_finite() && r.2.is_finite())
            .map(|r| (r.1, r.2, r.3))
            .collect();
        if let Some(Err(e)) = per_pair.iter().find(|r| r.is_err()) {
            bail!("{e}");
        }
        let n = rows.len().max(1) as f64;
        results.push(KResult {
            k,
            pairs: rows.len(),
            warp_psnr_db: rows.iter().map(|r| r.0).sum::<f64>() / n,
            copy_psnr_db: rows.iter().map(|r| r.1).sum::<f64>() / n,
            filled_fraction: rows.iter().map(|r| r.2).sum::<f64>() / n,
            warp_wins_fraction: rows.iter().filter(|r| r.0 > r.1).count() as f64 / n,
        });
    }
    Ok(SynthCheck {
        dataset: scene.root.display().to_string(),
        short_side: args.short_side,
        results,
    })
}
