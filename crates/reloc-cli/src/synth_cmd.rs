//! `reloc synth`: write synthetic training views (In- or Out-of-Distribution) with masks, poses
//! and source lists in reloc's layout, plus a contact sheet (paper Fig. 6).

use std::path::{Path, PathBuf};

use anyhow::{bail, Context, Result};
use clap::Args;
use indicatif::ProgressBar;
use rand::SeedableRng;
use rayon::prelude::*;
use reloc_data::reloc_layout::{pose_row_major, write_manifest, FrameRecord, Manifest};
use reloc_data::{depth_set, Split};
use reloc_geometry::estimate_up;
use reloc_synth::{ScenePreset, SynthEngine, TrainingView, WarpBuffers};
use serde::Serialize;

use crate::sheet::{contact_sheet, mask_image};

#[derive(Args, Debug, Clone)]
pub struct SynthArgs {
    #[arg(long)]
    pub dataset: PathBuf,
    /// Folder written by `reloc depth`.
    #[arg(long)]
    pub depth: PathBuf,
    /// `in` (In-Distribution), `out` (Out-of-Distribution, paper values), `auto`
    /// (Out-of-Distribution with spreads estimated from the training poses).
    #[arg(long, default_value = "out")]
    pub mode: String,
    /// Synthetic views per training image.
    #[arg(long, default_value_t = 1)]
    pub per_image: usize,
    /// `outdoor` or `indoor` paper values (default: outdoor when the scene spans > 20 m).
    #[arg(long)]
    pub preset: Option<String>,
    #[arg(long)]
    pub out: PathBuf,
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
}

/// One written view: its manifest record, its provenance, and contact-sheet tiles if chosen.
type Made = (FrameRecord, ViewRecord, Option<Vec<image::RgbImage>>);

#[derive(Serialize)]
struct ViewRecord {
    name: String,
    anchor: String,
    sources: Vec<String>,
    filled_fraction: f64,
    usable: bool,
}

/// Load the training views of a dataset at the depth set's resolution.
pub fn load_training_views(
    dataset: &Path,
    depth_dir: &Path,
) -> Result<(reloc_data::Scene, Vec<TrainingView>)> {
    let scene =
        crate::dataset::open(dataset).with_context(|| format!("opening {}", dataset.display()))?;
    let set = depth_set::read(depth_dir)?;
    let by_name = set.by_name();
    let frames: Vec<_> = scene
        .split(Split::Train)
        .filter(|f| by_name.contains_key(f.name.as_str()))
        .cloned()
        .collect();
    if frames.is_empty() {
        bail!(
            "no training frame of {} has a depth map in {}",
            dataset.display(),
            depth_dir.display()
        );
    }
    let bar = ProgressBar::new(frames.len() as u64).with_message("loading training views");
    let views: Vec<Result<TrainingView>> = frames
        .par_iter()
        .map(|f| {
            let d = by_name[f.name.as_str()];
            let (rgb, camera) = reloc_data::load_rgb_resized(
                &f.image_path,
                &f.camera,
                d.camera.width.min(d.camera.height),
            )?;
            let depth = depth_set::load_map(depth_dir, &set, d)?;
            bar.inc(1);
            Ok(TrainingView {
                name: f.name.clone(),
                rgb,
                depth,
                camera,
                pose: f.pose,
            })
        })
        .collect();
    bar.finish_and_clear();
    Ok((scene, views.into_iter().collect::<Result<Vec<_>>>()?))
}

/// The synthesis engine for `views` and the scene preset it was built with (`preset`:
/// `outdoor`/`indoor`, else [`reloc_synth::ScenePreset::detect`] on the views' poses).
pub fn engine_for(
    views: Vec<TrainingView>,
    mode: &str,
    preset: Option<&str>,
) -> Result<(SynthEngine, ScenePreset)> {
    let poses: Vec<_> = views.iter().map(|v| v.pose).collect();
    let up = estimate_up(&poses)?.up_world;
    let preset = match preset {
        Some(p) => ScenePreset::parse(p)
            .ok_or_else(|| anyhow::anyhow!("unknown preset `{p}`: outdoor or indoor"))?,
        None => ScenePreset::detect(&poses, &up),
    };
    let (in_dist, mut ood, synth) = preset.configs();
    match mode {
        "in" | "out" => {}
        "auto" => ood = reloc_synth::estimate_ood_config(&poses, &up).config,
        m => bail!("unknown --mode `{m}`: in, out or auto"),
    }
    Ok((SynthEngine::new(views, &up, in_dist, ood, synth), preset))
}

pub fn run(args: &SynthArgs) -> Result<()> {
    let (scene, views) = load_training_views(&args.dataset, &args.depth)?;
    let (engine, _) = engine_for(views, &args.mode, args.preset.as_deref())?;
    std::fs::create_dir_all(args.out.join("images"))
        .with_context(|| format!("creating {}", args.out.display()))?;
    std::fs::create_dir_all(args.out.join("masks"))?;
    let jobs: Vec<(usize, usize)> = (0..engine.views.len())
        .flat_map(|i| (0..args.per_image).map(move |k| (i, k)))
        .collect();
    let bar =
        ProgressBar::new(jobs.len() as u64).with_message(format!("synthesising ({})", args.mode));
    // Contact-sheet rows from anchors spread over the training set.
    let sheet_step = (engine.views.len() / 16).max(1);
    let made: Vec<Result<Made>> = jobs
        .par_iter()
        .map_init(WarpBuffers::default, |bufs, &(i, k)| {
            let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(
                args.seed ^ ((i * 1000 + k) as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15),
            );
            let s = if args.mode == "in" {
                engine.in_distribution(i, &mut rng, bufs)
            } else {
                engine.out_of_distribution(i, false, &mut rng, bufs)
            };
            let anchor = &engine.views[i];
            let stem = anchor
                .name
                .rsplit_once('.')
                .map(|(a, _)| a)
                .unwrap_or(&anchor.name)
                .replace('/', "_");
            let name = format!("{stem}_synth{k:02}");
            let (w, h) = s.view.rgb.dimensions();
            s.view
                .rgb
                .save(args.out.join(format!("images/{name}.png")))
                .context("writing a synthetic view")?;
            let mask = image::GrayImage::from_fn(w, h, |x, y| {
                image::Luma([if s.view.mask[(y * w + x) as usize] {
                    255
                } else {
                    0
                }])
            });
            mask.save(args.out.join(format!("masks/{name}.png")))?;
            bar.inc(1);
            let tiles = (k == 0 && s.usable && i % sheet_step == 0).then(|| {
                vec![
                    anchor.rgb.clone(),
                    s.view.rgb.clone(),
                    mask_image(&s.view.mask, w, h),
                ]
            });
            Ok((
                FrameRecord {
                    name: name.clone(),
                    image: format!("images/{name}.png"),
                    depth: None,
                    camera: 0,
                    split: Split::Train,
                    sequence: Some(format!("synthetic-{}", args.mode)),
                    world_from_cam: pose_row_major(&s.pose),
                    depth_invalid: None,
                    depth_registration: None,
                },
                ViewRecord {
                    name,
                    anchor: anchor.name.clone(),
                    sources: s
                        .sources
                        .iter()
                        .map(|j| engine.views[*j].name.clone())
                        .collect(),
                    filled_fraction: s.view.filled_fraction,
                    usable: s.usable,
                },
                tiles,
            ))
        })
        .collect();
    bar.finish_and_clear();
    let mut manifest = Manifest::new(format!("{}-synthetic-{}", scene.name, args.mode), 0.001);
    manifest.cameras.push(engine.views[0].camera);
    let mut records = Vec::new();
    let mut rows = Vec::new();
    for m in made {
        let (f, v, tiles) = m?;
        manifest.frames.push(f);
        records.push(v);
        if let Some(t) = tiles {
            if rows.len() < 8 {
                rows.push(t);
            }
        }
    }
    write_manifest(&args.out, &manifest)?;
    std::fs::write(
        args.out.join("views.json"),
        serde_json::to_string_pretty(&records)?,
    )?;
    std::fs::write(
        args.out.join("synth_config.json"),
        serde_json::to_string_pretty(&serde_json::json!({
            "mode": args.mode, "per_image": args.per_image, "seed": args.seed,
            "in_distribution": engine.in_dist, "out_of_distribution": engine.ood_config(), "synthesis": engine.synth,
        }))?,
    )?;
    contact_sheet(&rows).save(args.out.join("contact_sheet.png"))?;
    let usable = records.iter().filter(|r| r.usable).count();
    let mean_fill =
        records.iter().map(|r| r.filled_fraction).sum::<f64>() / records.len().max(1) as f64;
    eprintln!(
        "synth: {} views ({} usable, mean filled {:.1}%) written to {}; contact sheet {}/contact_sheet.png (real | synthetic | mask)",
        records.len(), usable, 100.0 * mean_fill, args.out.display(), args.out.display()
    );
    Ok(())
}
