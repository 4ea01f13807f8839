//! Localisation of query images (paper Sec. 3.3): top-1 retrieval neighbour among the map
//! images, relative pose from the model, absolute pose `R = R_NN R_relᵀ, t = t_NN + t_rel`.

use std::time::Instant;

use image::RgbImage;
use reloc_geometry::{compose_relative, Pose};
use reloc_retrieval::{thumbnail_descriptor, ThumbnailConfig};
use reloc_synth::TrainingView;
use reloc_train::pairs::thumbnail_index;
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

/// Localise `queries` (images at the map's working resolution) against the map `views`.
/// Without a predictor the answer is the NN's pose (the retrieval-only baseline).
pub fn localize(
    views: &[TrainingView],
    queries: &[(String, RgbImage)],
    predictor: Option<&Predictor>,
) -> (Vec<Localized>, Throughput) {
    let t0 = Instant::now();
    let index = thumbnail_index(views);
    let cfg = ThumbnailConfig::default();
    let nn: Vec<usize> = queries
        .iter()
        .map(|(_, img)| {
            index
                .top_k(&thumbnail_descriptor(img, &cfg), 1)
                .first()
                .map(|x| x.0)
                .unwrap_or(0)
        })
        .collect();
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
