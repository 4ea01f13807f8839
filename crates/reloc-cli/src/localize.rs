//! Localisation of query images (paper Sec. 3.3): top-1 retrieval neighbour among the map
//! images, relative pose from the model, absolute pose `R = R_NN R_relᵀ, t = t_NN + t_rel`.

use std::time::Instant;

use image::RgbImage;
use reloc_geometry::{compose_relative, Pose};
use reloc_retrieval::Index;
use reloc_retrieval::{thumbnail_descriptor, ThumbnailConfig};
use reloc_train::{predict_relative, Predictor};
use serde::Serialize;

/// One localised query.
#[derive(Clone, Debug, Serialize)]
pub struct Localized {
    pub name: String,
    pub nn: String,
    pub pose: Pose,
}

/// Throughput split as in the supplementary's speed analysis.
#[derive(Clone, Debug, Default, Serialize)]
pub struct Throughput {
    pub queries: usize,
    pub retrieval_secs: f64,
    pub regression_secs: f64,
    pub retrieval_images_per_sec: f64,
    pub regression_images_per_sec: f64,
    pub total_images_per_sec: f64,
}

/// A map (database) image: name, image at the working resolution, pose.
pub struct MapImage {
    pub name: String,
    pub rgb: RgbImage,
    pub pose: Pose,
}

/// How the NN of each query is chosen.
#[derive(Clone, Copy, Debug)]
pub enum NnChoice {
    /// Top-1 retrieval (thumbnail descriptors).
    Retrieval,
    /// A random map image (supplementary Table 5), seeded.
    Random(u64),
    /// Top-1 by GeM descriptors of the predictor's trained backbone (the default when a model
    /// is given and no other retrieval weights are).
    Gem,
}

/// Localise `queries` (images at the map's working resolution) against the map `views`.
/// Without a predictor the answer is the NN's pose (the retrieval-only baseline).
pub fn localize(
    views: &[MapImage],
    queries: &[(String, RgbImage)],
    predictor: Option<&Predictor>,
    choice: NnChoice,
) -> (Vec<Localized>, Throughput) {
    let t0 = Instant::now();
    let cfg = ThumbnailConfig::default();
    let nn: Vec<usize> = match choice {
        NnChoice::Retrieval => {
            let index = reloc_retrieval::thumbnail_index(views.iter().map(|v| &v.rgb), &cfg);
            queries
                .iter()
                .map(|(_, img)| {
                    index
                        .top_k(&thumbnail_descriptor(img, &cfg), 1)
                        .first()
                        .map(|x| x.0)
                        .unwrap_or(0)
                })
                .collect()
        }
        NnChoice::Gem => match predictor {
            Some(p) => {
                let map_imgs: Vec<&RgbImage> = views.iter().map(|v| &v.rgb).collect();
                let q_imgs: Vec<&RgbImage> = queries.iter().map(|(_, i)| i).collect();
                let db = reloc_train::descriptors(p, &map_imgs, 32);
                let mut index = Index::new(
                    db.first().map(|d| d.len()).unwrap_or(0),
                    "GeM (trained backbone)",
                );
                for d in &db {
                    index.push(d);
                }
                reloc_train::descriptors(p, &q_imgs, 32)
                    .iter()
                    .map(|d| index.top_k(d, 1).first().map(|x| x.0).unwrap_or(0))
                    .collect()
            }
            None => return localize(views, queries, None, NnChoice::Retrieval),
        },
        NnChoice::Random(seed) => {
            use rand::{Rng, SeedableRng};
            let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
            queries
                .iter()
                .map(|_| rng.gen_range(0..views.len().max(1)))
                .collect()
        }
    };
    let retrieval_secs = t0.elapsed().as_secs_f64();
    let t1 = Instant::now();
    let poses: Vec<Pose> = match predictor {
        Some(p) => {
            let qs: Vec<&RgbImage> = queries.iter().map(|(_, i)| i).collect();
            let ns: Vec<&RgbImage> = nn.iter().map(|j| &views[*j].rgb).collect();
            let rel = predict_relative(p, &qs, &ns, 16);
            nn.iter()
                .zip(&rel)
                .map(|(j, r)| compose_relative(&views[*j].pose, r))
                .collect()
        }
        None => nn.iter().map(|j| views[*j].pose).collect(),
    };
    let regression_secs = if predictor.is_some() {
        t1.elapsed().as_secs_f64()
    } else {
        0.0
    };
    let n = queries.len() as f64;
    let out = queries
        .iter()
        .zip(&nn)
        .zip(poses)
        .map(|(((name, _), j), pose)| Localized {
            name: name.clone(),
            nn: views[*j].name.clone(),
            pose,
        })
        .collect();
    let total = retrieval_secs + regression_secs;
    (
        out,
        Throughput {
            queries: queries.len(),
            retrieval_secs,
            regression_secs,
            retrieval_images_per_sec: n / retrieval_secs.max(1e-9),
            regression_images_per_sec: if regression_secs > 0.0 {
                n / regression_secs
            } else {
                f64::NAN
            },
            total_images_per_sec: n / total.max(1e-9),
        },
    )
}

/// `reloc localize`: localise the test split of a dataset with a trained model.
#[derive(clap::Args, Debug)]
pub struct LocalizeArgs {
    /// Dataset: its training split is the map, its test split the queries.
    #[arg(long)]
    pub dataset: std::path::PathBuf,
    /// Training output folder (`checkpoint.safetensors`, `state.json`).
    #[arg(long)]
    pub model: std::path::PathBuf,
    /// Use a random map image as NN instead of retrieval (supplementary Table 5).
    #[arg(long)]
    pub random_nn: bool,
    /// Retrieval: `gem` (GeM on the trained backbone, default) or `thumbnail` (weight-free).
    #[arg(long, default_value = "gem")]
    pub retrieval: String,
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    #[arg(long)]
    pub out: std::path::PathBuf,
}

/// Load the split of a dataset at a short side.
pub fn load_split(
    scene: &reloc_data::Scene,
    split: reloc_data::Split,
    short_side: u32,
) -> anyhow::Result<Vec<MapImage>> {
    use rayon::prelude::*;
    let frames: Vec<_> = scene.split(split).collect();
    frames
        .par_iter()
        .map(|f| {
            let (rgb, _) = reloc_data::load_rgb_resized(&f.image_path, &f.camera, short_side)?;
            Ok(MapImage {
                name: f.name.clone(),
                rgb,
                pose: f.pose,
            })
        })
        .collect()
}

pub fn run(args: &LocalizeArgs) -> anyhow::Result<()> {
    use anyhow::Context;
    let scene = reloc_data::open(&args.dataset)
        .with_context(|| format!("opening {}", args.dataset.display()))?;
    let state: reloc_train::train::TrainState = serde_json::from_str(
        &std::fs::read_to_string(args.model.join("state.json"))
            .with_context(|| format!("{}: no state.json", args.model.display()))?,
    )?;
    let (w, h) = (state.input_width, state.input_height);
    anyhow::ensure!(
        w > 0 && h > 0,
        "{}: state.json has no input size (retrain with this version)",
        args.model.display()
    );
    let predictor = reloc_train::load_predictor(&args.model, w, h)?;
    let map = load_split(&scene, reloc_data::Split::Train, w.min(h))?;
    let queries: Vec<(String, RgbImage)> = load_split(&scene, reloc_data::Split::Test, w.min(h))?
        .into_iter()
        .map(|m| (m.name, m.rgb))
        .collect();
    anyhow::ensure!(
        !map.is_empty() && !queries.is_empty(),
        "the dataset needs training (map) and test (query) frames"
    );
    let choice = if args.random_nn {
        NnChoice::Random(args.seed)
    } else {
        NnChoice::Retrieval
    };
    let (loc, speed) = localize(&map, &queries, Some(&predictor), choice);
    std::fs::create_dir_all(&args.out)?;
    let entries: Vec<reloc_eval::PoseEntry> = loc
        .iter()
        .map(|l| reloc_eval::PoseEntry {
            name: l.name.clone(),
            pose: l.pose,
            nn: Some(l.nn.clone()),
            line: None,
        })
        .collect();
    std::fs::write(
        args.out.join("predictions.json"),
        reloc_eval::formats::format_reloc_json(&entries),
    )?;
    std::fs::write(
        args.out.join("predictions_hloc.txt"),
        reloc_eval::formats::format_hloc(&entries),
    )?;
    std::fs::write(
        args.out.join("predictions_cambridge.txt"),
        reloc_eval::formats::format_cambridge(&entries),
    )?;
    std::fs::write(
        args.out.join("throughput.json"),
        serde_json::to_string_pretty(&speed)?,
    )?;
    eprintln!(
        "localize: {} queries; retrieval {:.0} images/s, regression {:.1} images/s, total {:.1} images/s; predictions in {}/predictions{{.json,_hloc.txt,_cambridge.txt}}",
        speed.queries, speed.retrieval_images_per_sec, speed.regression_images_per_sec, speed.total_images_per_sec, args.out.display()
    );
    Ok(())
}
