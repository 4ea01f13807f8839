//! In-process synthesis over a loaded training set: what `reloc synth` writes to disk and what
//! training calls on the fly.

use image::RgbImage;
use nalgebra::Vector3;
use rand::Rng;
use reloc_geometry::DepthMap;
use reloc_geometry::{PinholeCamera, Pose};

use crate::sampler::OodSampler;
use crate::{
    sample_in_distribution, select_sources, synthesize, InDistConfig, OodConfig, SourceView,
    SynthConfig, WarpBuffers, WarpedView,
};

/// A training image with its fused depth, at the working resolution.
#[derive(Clone, Debug)]
pub struct TrainingView {
    pub name: String,
    pub rgb: RgbImage,
    pub depth: DepthMap,
    pub camera: PinholeCamera,
    pub pose: Pose,
}

/// A synthetic view and where it came from.
#[derive(Clone, Debug)]
pub struct SyntheticView {
    pub pose: Pose,
    pub view: WarpedView,
    /// Indices of the training views projected, in order.
    pub sources: Vec<usize>,
    /// The training view the pose was sampled around.
    pub anchor: usize,
    /// Whether the view is filled enough to train on (`≥ min_fill`).
    pub usable: bool,
}

/// Training views plus the samplers.
pub struct SynthEngine {
    pub views: Vec<TrainingView>,
    poses: Vec<Pose>,
    ood: OodSampler,
    pub in_dist: InDistConfig,
    pub synth: SynthConfig,
}

impl SynthEngine {
    pub fn new(
        views: Vec<TrainingView>,
        up: &Vector3<f64>,
        in_dist: InDistConfig,
        ood: OodConfig,
        synth: SynthConfig,
    ) -> Self {
        let poses: Vec<Pose> = views.iter().map(|v| v.pose).collect();
        let ood = OodSampler::new(ood, &poses, up);
        Self {
            views,
            poses,
            ood,
            in_dist,
            synth,
        }
    }

    pub fn ood_config(&self) -> &OodConfig {
        &self.ood.config
    }

    /// Synthesise the view at `pose` (camera of view `camera_of`) from the nearest eligible
    /// training views (supplementary source choice).
    pub fn view_at(
        &self,
        pose: &Pose,
        camera_of: usize,
        exclude: Option<usize>,
        bufs: &mut WarpBuffers,
    ) -> (WarpedView, Vec<usize>) {
        let mut idx = select_sources(
            pose,
            &self.poses,
            &SynthConfig {
                max_sources: self.synth.max_sources + 1,
                ..self.synth.clone()
            },
        );
        idx.retain(|i| Some(*i) != exclude);
        idx.truncate(self.synth.max_sources);
        let sources: Vec<SourceView> = idx
            .iter()
            .map(|&i| {
                let v = &self.views[i];
                SourceView {
                    rgb: &v.rgb,
                    depth: &v.depth,
                    camera: v.camera,
                    pose: v.pose,
                }
            })
            .collect();
        let view = synthesize(
            &sources,
            &self.views[camera_of].camera,
            pose,
            &self.synth,
            bufs,
        );
        let used = view.sources_used.iter().map(|k| idx[*k]).collect();
        (view, used)
    }

    /// Out-of-Distribution view around training view `query` (supplementary): sampled pose,
    /// synthesised from up to `max_sources` nearby training views (the query itself may be one
    /// of them unless `exclude_query`).
    pub fn out_of_distribution(
        &self,
        query: usize,
        exclude_query: bool,
        rng: &mut impl Rng,
        bufs: &mut WarpBuffers,
    ) -> SyntheticView {
        let s = self.ood.sample(&self.poses[query], rng);
        let (view, sources) = self.view_at(&s.pose, query, exclude_query.then_some(query), bufs);
        let usable = view.filled_fraction >= self.synth.min_fill;
        SyntheticView {
            pose: s.pose,
            view,
            sources,
            anchor: query,
            usable,
        }
    }

    /// In-Distribution view (Sec. 3.2): the NN's pose perturbed by Eq. 2, synthesised by
    /// projecting the NN itself with its fused depth.
    pub fn in_distribution(
        &self,
        nn: usize,
        rng: &mut impl Rng,
        bufs: &mut WarpBuffers,
    ) -> SyntheticView {
        let pose = sample_in_distribution(&self.poses[nn], &self.in_dist, rng);
        let v = &self.views[nn];
        let src = SourceView {
            rgb: &v.rgb,
            depth: &v.depth,
            camera: v.camera,
            pose: v.pose,
        };
        let view = synthesize(&[src], &v.camera, &pose, &self.synth, bufs);
        let usable = view.filled_fraction >= self.synth.min_fill;
        SyntheticView {
            pose,
            view,
            sources: vec![nn],
            anchor: nn,
            usable,
        }
    }
}
