//! The retrieval database of the map images: described by a weight-free descriptor or by GeM
//! ([`DescriptorSource`]), saved as one JSON file with what made it ([`SavedIndex`]), queried with
//! the test images described the same way.

use std::path::{Path, PathBuf};

use image::RgbImage;
use reloc_data::{Scene, Split};
use reloc_retrieval::{Index, WeightFree};
use serde::{Deserialize, Serialize};

use crate::error::{bail, ensure, fs, Context, PipelineError, Result};
use crate::localize::load_split;
use crate::options::Retrieval;

/// What made the descriptors of an index (saved with it; queries are described the same way).
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(tag = "source", rename_all = "kebab-case")]
pub enum DescriptorSource {
    WeightFree {
        descriptor: WeightFree,
    },
    /// GeM on the backbone of a trained model folder.
    GemTrained {
        model: PathBuf,
    },
    /// GeM (p = 3) on a torchvision ResNet of `depth` from `weights`.
    GemWeights {
        weights: PathBuf,
        depth: u32,
    },
    /// GeM on torchvision's ImageNet MobileNetV2 (`None`: the file found as `reloc weights`
    /// finds it), fed at `scale` times the image size (as `reloc localize --retrieval
    /// imagenet --gem-scale`).
    Imagenet {
        weights: Option<PathBuf>,
        scale: f64,
    },
}

impl DescriptorSource {
    /// The source of `retrieval` as `reloc localize --retrieval` names it (`model`: a `reloc
    /// train` folder for [`Retrieval::Gem`]; `imagenet_weights`: the MobileNetV2 file for
    /// [`Retrieval::Imagenet`], default searched, fed at `gem_scale` times the image size);
    /// `gem_weights` (a torchvision ResNet of depth `gem_depth`) takes the place of
    /// `retrieval`, as in `reloc localize`.
    pub fn new(
        retrieval: Retrieval,
        model: Option<&Path>,
        imagenet_weights: Option<&Path>,
        gem_scale: f64,
        gem_weights: Option<&Path>,
        gem_depth: u32,
    ) -> Result<Self> {
        if let Some(w) = gem_weights {
            return Ok(Self::GemWeights {
                weights: w.to_path_buf(),
                depth: gem_depth,
            });
        }
        Ok(match retrieval {
            Retrieval::Gem => Self::GemTrained {
                model: model
                    .context("--retrieval gem needs --model DIR (a `reloc train` output)")?
                    .to_path_buf(),
            },
            Retrieval::Imagenet => {
                ensure!(
                    gem_scale.is_finite() && gem_scale > 0.0,
                    "--gem-scale {gem_scale}: must be a positive number"
                );
                Self::Imagenet {
                    weights: imagenet_weights.map(Path::to_path_buf),
                    scale: gem_scale,
                }
            }
            Retrieval::Histogram => Self::WeightFree {
                descriptor: WeightFree::default(),
            },
            Retrieval::Thumbnail => Self::WeightFree {
                descriptor: WeightFree::Thumbnail(Default::default()),
            },
            Retrieval::Oracle => bail!(
                "--retrieval oracle is a localisation diagnostic (it picks each query's NN from the query's true pose); an index describes images, so it cannot be one"
            ),
        })
    }

    /// Describe images (all of one size), one unit row each.
    pub fn describe(&self, images: &[&RgbImage]) -> Result<Vec<Vec<f32>>> {
        let (w, h) = images.first().map(|i| i.dimensions()).unwrap_or((1, 1));
        Ok(match self {
            Self::WeightFree { descriptor } => {
                use rayon::prelude::*;
                images.par_iter().map(|i| descriptor.describe(i)).collect()
            }
            Self::GemTrained { model } => {
                // At the network's training input size, as `reloc localize --retrieval gem`.
                let p = reloc_train::load_trained(model, &burn::tensor::Device::flex())
                    .with_context(|| format!("loading the model in {}", model.display()))?;
                reloc_train::descriptors(&p, images, 32)
            }
            Self::Imagenet { weights, scale } => {
                let (gw, gh) = reloc_train::config::scale_size((w, h), *scale);
                let net = crate::localize::imagenet_gem(
                    weights.as_deref(),
                    gw,
                    gh,
                    &burn::tensor::Device::flex(),
                )?;
                net.descriptors(images, 16)
            }
            Self::GemWeights { weights, depth } => {
                let net = reloc_train::GemNetwork::load(
                    &reloc_model::BackboneConfig::resnet(*depth),
                    weights,
                    3.0,
                    w,
                    h,
                )?;
                net.descriptors(images, 16)
            }
        })
    }

    pub fn name(&self) -> String {
        match self {
            Self::WeightFree { descriptor } => descriptor.name(),
            Self::GemTrained { model } => format!("GeM on the backbone of {}", model.display()),
            Self::GemWeights { weights, depth } => {
                format!("GeM on ResNet-{depth} from {}", weights.display())
            }
            Self::Imagenet { scale, .. } => {
                format!("GeM on the ImageNet MobileNetV2 at {scale}x the image size")
            }
        }
    }
}

/// The saved database.
#[derive(Serialize, Deserialize)]
pub struct SavedIndex {
    pub format: String,
    pub descriptor: DescriptorSource,
    pub short_side: u32,
    pub names: Vec<String>,
    pub index: Index,
}

/// One query's neighbours, best first.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct QueryNeighbours {
    pub query: String,
    pub neighbours: Vec<Neighbour>,
}

#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct Neighbour {
    pub name: String,
    pub score: f32,
}

/// Describes every training image of `scene` (resized to `short_side`) with `source`.
pub fn build(scene: &Scene, short_side: u32, source: DescriptorSource) -> Result<SavedIndex> {
    let map = load_split(scene, Split::Train, short_side)?;
    let imgs: Vec<&RgbImage> = map.iter().map(|m| &m.rgb).collect();
    let rows = source.describe(&imgs)?;
    let index = Index::from_rows(&rows, source.name())?;
    Ok(SavedIndex {
        format: "reloc-index".into(),
        descriptor: source,
        short_side,
        names: map.iter().map(|m| m.name.clone()).collect(),
        index,
    })
}

impl SavedIndex {
    /// Writes the index (JSON) to `path`.
    pub fn save(&self, path: &Path) -> Result<()> {
        let bytes = serde_json::to_vec(self).map_err(|e| PipelineError::Format {
            path: path.to_path_buf(),
            message: e.to_string(),
        })?;
        fs::write(path, bytes)
    }

    /// Reads an index written by [`SavedIndex::save`], checking that its rows, their size and
    /// its names agree (a damaged or hand-edited file is an error naming the field).
    pub fn load(path: &Path) -> Result<Self> {
        let saved: SavedIndex =
            serde_json::from_slice(&fs::read(path)?).map_err(|e| PipelineError::Format {
                path: path.to_path_buf(),
                message: format!("not a reloc index: {e}"),
            })?;
        ensure!(
            saved.index.dim > 0
                && saved.index.descriptors.len() == saved.names.len() * saved.index.dim,
            "{}: {} descriptor values for {} names of dimension {} (field `index.descriptors`)",
            path.display(),
            saved.index.descriptors.len(),
            saved.names.len(),
            saved.index.dim
        );
        Ok(saved)
    }

    /// The top `k` map images of every test image of `scene`, described as the map was.
    pub fn query(&self, scene: &Scene, k: usize) -> Result<Vec<QueryNeighbours>> {
        let queries = load_split(scene, Split::Test, self.short_side)?;
        let imgs: Vec<&RgbImage> = queries.iter().map(|q| &q.rgb).collect();
        let rows = self.descriptor.describe(&imgs)?;
        if let Some(r) = rows.first() {
            ensure!(
                r.len() == self.index.dim,
                "{}-d index but the queries give {}-d descriptors",
                self.index.dim,
                r.len()
            );
        }
        Ok(queries
            .iter()
            .zip(&rows)
            .map(|(q, d)| QueryNeighbours {
                query: q.name.clone(),
                neighbours: self
                    .index
                    .top_k(d, k)
                    .into_iter()
                    .map(|(i, score)| Neighbour {
                        name: self.names[i].clone(),
                        score,
                    })
                    .collect(),
            })
            .collect())
    }
}
