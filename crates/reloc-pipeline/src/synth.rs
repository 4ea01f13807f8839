//! Synthetic training views (paper Sec. 3.2, Fig. 6): the training views of a dataset at its
//! depth set's resolution ([`load_training_views`]), the synthesis engine of a scene preset
//! ([`engine_for`]), and In-/Out-of-Distribution views written in reloc's layout with masks,
//! poses, source lists and a contact sheet ([`write_views`]).

use std::path::Path;

use rand::SeedableRng;
use rayon::prelude::*;
use reloc_data::reloc_layout::{pose_row_major, write_manifest, FrameRecord, Manifest};
use reloc_data::{depth_set, Scene, Split};
use reloc_geometry::estimate_up;
use reloc_synth::{ScenePreset, SynthEngine, TrainingView, WarpBuffers};
use serde::{Deserialize, Serialize};

use crate::error::{bail, fs, Result};
use crate::options::ViewMode;
use crate::sheet::{contact_sheet, mask_image};
use crate::Progress;

/// Options of the synthesis stage.
#[derive(Clone, Debug)]
pub struct SynthOptions {
    pub mode: ViewMode,
    /// Synthetic views per training image.
    pub per_image: usize,
    /// `None`: [`ScenePreset::detect`] on the training poses.
    pub preset: Option<ScenePreset>,
    pub seed: u64,
    /// Views whose names cannot name a file safely are skipped and listed in
    /// [`SynthOutcome::skipped`] instead of stopping the stage.
    pub skip_bad: bool,
}

/// What the synthesis stage wrote.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct SynthOutcome {
    pub views: usize,
    /// Views whose filled fraction reached the synthesis threshold.
    pub usable: usize,
    #[serde(with = "reloc_geometry::json_f64")]
    pub mean_filled_fraction: f64,
    pub preset: ScenePreset,
    /// Training frames of the dataset without a map in the depth set (not synthesised from).
    #[serde(default)]
    pub frames_without_depth: usize,
    /// With `skip_bad`: one message per view skipped for its name.
    #[serde(default)]
    pub skipped: Vec<String>,
}

/// What the synthesis jobs of [`write_views`] share.
struct ViewWriter<'a> {
    engine: &'a SynthEngine,
    args: &'a SynthOptions,
    out: &'a Path,
    mode: &'a str,
    /// Contact-sheet rows come from every `sheet_step`-th anchor.
    sheet_step: usize,
    progress: &'a dyn Progress,
}

impl ViewWriter<'_> {
    /// View `k` of training view `i` (file names from `stem`): synthesised, its image and
    /// mask written, its records returned.
    fn write(&self, i: usize, k: usize, stem: &str, bufs: &mut WarpBuffers) -> Result<Made> {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(reloc_geometry::seed::mix(
            self.args.seed,
            (i * 1000 + k) as u64,
        ));
        let s = if self.args.mode == ViewMode::In {
            self.engine.in_distribution(i, &mut rng, bufs)
        } else {
            self.engine.out_of_distribution(i, false, &mut rng, bufs)
        };
        let anchor = &self.engine.views[i];
        let name = format!("{stem}_synth{k:02}");
        let (w, h) = s.view.rgb.dimensions();
        fs::save_image(&s.view.rgb, &self.out.join(format!("images/{name}.png")))?;
        let mask = image::GrayImage::from_fn(w, h, |x, y| {
            image::Luma([if s.view.mask[(y * w + x) as usize] {
                255
            } else {
                0
            }])
        });
        fs::save_image(&mask, &self.out.join(format!("masks/{name}.png")))?;
        self.progress.inc();
        let tiles = (k == 0 && s.usable && i.is_multiple_of(self.sheet_step)).then(|| {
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
                sequence: Some(format!("synthetic-{}", self.mode)),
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
                    .map(|j| self.engine.views[*j].name.clone())
                    .collect(),
                filled_fraction: s.view.filled_fraction,
                usable: s.usable,
            },
            tiles,
        ))
    }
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

/// The training views of `scene` that have a map in the depth set `depth_dir`, at the depth
/// set's resolution.
pub fn load_training_views(
    scene: &Scene,
    depth_dir: &Path,
    progress: &dyn Progress,
) -> Result<Vec<TrainingView>> {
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
            scene.root.display(),
            depth_dir.display()
        );
    }
    progress.start("loading training views", frames.len() as u64);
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
            progress.inc();
            Ok(TrainingView {
                name: f.name.clone(),
                rgb,
                depth,
                camera,
                pose: f.pose,
            })
        })
        .collect();
    progress.finish();
    views.into_iter().collect()
}

/// The synthesis engine for `views` and the scene preset it was built with (`preset`, else
/// [`ScenePreset::detect`] on the views' poses); `ViewMode::Auto` estimates the
/// Out-of-Distribution spreads from the poses.
pub fn engine_for(
    views: Vec<TrainingView>,
    mode: ViewMode,
    preset: Option<ScenePreset>,
) -> Result<(SynthEngine, ScenePreset)> {
    let poses: Vec<_> = views.iter().map(|v| v.pose).collect();
    let up = estimate_up(&poses)?.up_world;
    let preset = preset.unwrap_or_else(|| ScenePreset::detect(&poses, &up));
    let (in_dist, mut ood, synth) = preset.configs();
    if mode == ViewMode::Auto {
        ood = reloc_synth::estimate_ood_config(&poses, &up).config;
    }
    Ok((SynthEngine::new(views, &up, in_dist, ood, synth), preset))
}

/// Every view's file stem, from its anchor's name, checked before any work (a name from the
/// dataset never chooses where a view is written; two views never write one file): `None` for
/// an anchor left out with `args.skip_bad` (its reason in the second list).
fn view_stems(
    views: &[reloc_synth::TrainingView],
    args: &SynthOptions,
    out: &Path,
    source: &str,
) -> Result<(Vec<Option<String>>, Vec<String>)> {
    let mut names = reloc_data::safe_path::OutputNames::default();
    let mut skipped = Vec::new();
    let mut stems: Vec<Option<String>> = Vec::with_capacity(views.len());
    for v in views {
        let stem = reloc_data::name_stem(&v.name).replace('/', "_");
        let checked = reloc_data::safe_path::check_name(&v.name, source).and_then(|()| {
            (0..args.per_image).try_for_each(|k| {
                let file = format!("images/{stem}_synth{k:02}.png");
                let p = reloc_data::safe_path::output_path(out, &file, source)?;
                names.claim(&p, &v.name, source)
            })
        });
        match checked {
            Ok(()) => stems.push(Some(stem)),
            Err(e) if args.skip_bad => {
                skipped.push(e.to_string());
                stems.push(None);
            }
            Err(e) => return Err(e.into()),
        }
    }
    Ok((stems, skipped))
}

/// Writes `args.per_image` synthetic views per training view of `scene` (its fused depth in
/// `depth_dir`) into `out`: `images/`, `masks/`, `dataset.json` (reloc layout), `views.json`
/// (anchor, sources, filled fraction), `synth_config.json` and `contact_sheet.png`
/// (real | synthetic | mask).
pub fn write_views(
    scene: &Scene,
    depth_dir: &Path,
    args: &SynthOptions,
    out: &Path,
    progress: &dyn Progress,
) -> Result<SynthOutcome> {
    let views = load_training_views(scene, depth_dir, progress)?;
    let (engine, preset) = engine_for(views, args.mode, args.preset)?;
    // The manifest is written last; an earlier one goes first (a killed rerun leaves none).
    fs::remove_file_if_present(&out.join(reloc_data::reloc_layout::MANIFEST))?;
    fs::create_dir_all(&out.join("images"))?;
    fs::create_dir_all(&out.join("masks"))?;
    let frames_without_depth = scene.count(Split::Train).saturating_sub(engine.views.len());
    if frames_without_depth > 0 {
        progress.message(&format!(
            "warning: {frames_without_depth} training frames of {} have no map in {} and are not synthesised from",
            scene.root.display(),
            depth_dir.display()
        ));
    }
    let source = depth_dir.join(depth_set::MANIFEST).display().to_string();
    let (stems, skipped) = view_stems(&engine.views, args, out, &source)?;
    let jobs: Vec<(usize, usize)> = (0..engine.views.len())
        .filter(|&i| stems[i].is_some())
        .flat_map(|i| (0..args.per_image).map(move |k| (i, k)))
        .collect();
    let mode = args.mode.name();
    progress.start(&format!("synthesising ({mode})"), jobs.len() as u64);
    // Contact-sheet rows from anchors spread over the training set.
    let sheet_step = (engine.views.len() / 16).max(1);
    let writer = ViewWriter {
        engine: &engine,
        args,
        out,
        mode,
        sheet_step,
        progress,
    };
    let made: Vec<Result<Made>> = jobs
        .par_iter()
        .map_init(WarpBuffers::default, |bufs, &(i, k)| {
            writer.write(i, k, stems[i].as_deref().unwrap_or_default(), bufs)
        })
        .collect();
    progress.finish();
    let mut manifest = Manifest::new(format!("{}-synthetic-{mode}", scene.name), 0.001);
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
    write_manifest(out, &manifest)?;
    fs::write_json(&out.join("views.json"), &records)?;
    fs::write_json(
        &out.join("synth_config.json"),
        &serde_json::json!({
            "mode": mode, "per_image": args.per_image, "seed": args.seed, "scene_preset": preset,
            "in_distribution": engine.in_dist, "out_of_distribution": engine.ood_config(), "synthesis": engine.synth,
        }),
    )?;
    fs::save_image(&contact_sheet(&rows), &out.join("contact_sheet.png"))?;
    let usable = records.iter().filter(|r| r.usable).count();
    let mean_filled_fraction =
        records.iter().map(|r| r.filled_fraction).sum::<f64>() / records.len().max(1) as f64;
    Ok(SynthOutcome {
        views: records.len(),
        usable,
        mean_filled_fraction,
        preset,
        frames_without_depth,
        skipped,
    })
}
