//! `reloc run`: the whole method on the user's own dataset (Cambridge, 7-Scenes, COLMAP, reloc
//! layout), resumable stage by stage, ending in the demo's report and a `commands.txt`.

use std::path::PathBuf;

use anyhow::Result;
use clap::Args;
use reloc_pipeline::dataset_run::{self, DatasetRunOptions, RunPreset};
use reloc_pipeline::options::{DenseSource, SparseSource};
use reloc_synth::ScenePreset;

#[derive(Args, Debug)]
pub struct RunArgs {
    /// Dataset folder (any layout reloc reads): its training split is the map and the training
    /// set, its test split the queries.
    #[arg(long)]
    pub dataset: PathBuf,
    /// Training preset: `cpu-xfeat` (XFeat frozen, the correspondence head: the best measured),
    /// `cpu` (ImageNet MobileNetV2 frozen, correlation head), `cpu-tokens`, `cpu-scratch` (no
    /// weights), `paper` (ResNet-34 fine-tuned, 1200 epochs: a GPU's work). Default: `cpu-xfeat`
    /// when XFeat's `xfeat.pt` is found (as `reloc weights find xfeat` looks), else `cpu`; it
    /// says which.
    #[arg(long, value_enum)]
    pub preset: Option<RunPreset>,
    /// `outdoor` or `indoor` synthesis values and loss weights (default: from the scene's
    /// extent, as the analysis says).
    #[arg(long = "scene", value_parser = crate::scene_preset_parser())]
    pub scene_preset: Option<ScenePreset>,
    /// Sparse metric depth (see `reloc depth --help`); default: the frames' own depth, else an
    /// NVM or COLMAP model in the dataset folder.
    #[arg(long)]
    pub sparse: Option<SparseSource>,
    /// Dense relative prior (see `reloc depth --help`); default `densify`.
    #[arg(long)]
    pub dense: Option<DenseSource>,
    /// Working resolution: short side in pixels (default 90; 180 with `--preset paper`).
    #[arg(long)]
    pub short_side: Option<u32>,
    /// Override the preset's epochs.
    #[arg(long)]
    pub epochs: Option<usize>,
    /// Override the preset's steps per epoch.
    #[arg(long)]
    pub steps: Option<usize>,
    /// Grid `ROWSxCOLS` of the spatial tokens or of the correlation head.
    #[arg(long, value_parser = reloc_pipeline::options::parse_grid)]
    pub token_grid: Option<[usize; 2]>,
    /// Also train the MLP head of the ablation (paper Table 3).
    #[arg(long)]
    pub mlp: bool,
    /// Smoke-test sizes (2 epochs of 4 steps; the refinement at most 256 keypoints an image).
    #[arg(long)]
    pub quick: bool,
    /// Run even when the training estimate is above `--confirm-above-hours`.
    #[arg(long)]
    pub yes: bool,
    /// Ask for `--yes` when training is estimated to take longer than this.
    #[arg(long, default_value_t = 3.0)]
    pub confirm_above_hours: f64,
    /// Never download weights (see `reloc demo --offline`).
    #[arg(long)]
    pub offline: bool,
    /// `cpu` (default), `cuda[:N]` or `wgpu` (needs `--features cuda|wgpu`).
    #[arg(long, default_value = "cpu")]
    pub device: String,
    /// Seed of every random choice: the same seed gives the same output.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Output folder (default `reloc-out/run/<scene>`).
    #[arg(long)]
    pub out: Option<PathBuf>,
}

pub fn run(args: &RunArgs, reader: reloc_pipeline::options::SevenScenesReading) -> Result<()> {
    let device = reloc_train::select_device(&args.device)?;
    let opened = crate::dataset::open_for(
        &args.dataset,
        reloc_pipeline::screen::Needs::images_and_depth(reloc_pipeline::options::FrameSplit::All),
    )?;
    let scene = &opened.scene;
    crate::print_warnings(&scene.report.warnings);
    let xfeat_found = reloc_pipeline::demo::xfeat_weights_found();
    let preset = match args.preset {
        Some(p) => p,
        None => {
            let p = if xfeat_found.is_some() {
                RunPreset::CpuXfeat
            } else {
                RunPreset::Cpu
            };
            eprintln!(
                "[run] preset {} ({}; --preset chooses)",
                p.name(),
                if xfeat_found.is_some() {
                    "XFeat's xfeat.pt found"
                } else {
                    "XFeat's xfeat.pt not found, so not cpu-xfeat"
                }
            );
            p
        }
    };
    let imagenet_weights = if preset.uses_mobilenet() {
        let w = crate::demo::imagenet_mobilenet(args.offline);
        anyhow::ensure!(
            w.is_some(),
            "--preset {} needs torchvision's ImageNet MobileNetV2 (`reloc weights fetch mobilenet_v2`, or RELOC_WEIGHTS); without it use --preset cpu-scratch",
            preset.name()
        );
        w
    } else {
        None
    };
    let xfeat_weights = if preset.uses_xfeat() {
        if let Some(w) = &xfeat_found {
            eprintln!("[weights] XFeat: {}", w.display());
        }
        xfeat_found
    } else {
        None
    };
    let options = DatasetRunOptions {
        preset,
        xfeat_weights,
        scene_preset: args.scene_preset,
        sparse: args.sparse.clone(),
        dense: args.dense.clone(),
        short_side: args.short_side,
        epochs: args.epochs,
        steps: args.steps,
        token_grid: args.token_grid,
        mlp: args.mlp,
        seed: args.seed,
        imagenet_weights,
        quick: args.quick,
        yes: args.yes,
        confirm_above_secs: args.confirm_above_hours * 3600.0,
        reader,
    };
    let plan = reloc_pipeline::runner::RunPlan {
        skipped: opened.skipped.clone(),
        ..dataset_run::plan_for(scene, &options)?
    };
    let out = args
        .out
        .clone()
        .unwrap_or_else(|| crate::default_out("run", &scene.name));
    eprintln!(
        "[run] {}: {} train / {} test frames; depth {} + {} at {} px; preset {}; output {}",
        scene.name,
        scene.count(reloc_data::Split::Train),
        scene.count(reloc_data::Split::Test),
        plan.depth.sparse,
        plan.depth.dense,
        plan.depth.short_side.unwrap_or(0),
        plan.train_preset,
        out.display()
    );
    let report = reloc_pipeline::runner::run_plan(
        scene,
        &plan,
        &out,
        &device,
        &crate::progress::Bars::default(),
        Vec::new(),
    )?;
    eprintln!(
        "[run] report: {}; the same as single commands: {}",
        report.display(),
        out.join("commands.txt").display()
    );
    Ok(())
}

#[cfg(test)]
mod tests {
    use std::path::Path;

    use clap::Parser;
    use reloc_pipeline::depth::DepthOptions;
    use reloc_pipeline::options::{DenseSource, FrameSplit, SevenScenesReading, SparseSource};
    use reloc_pipeline::runner::{commands_txt, results::all_rows, Nn, RefineDepth, RunPlan};

    fn plan(imagenet: bool, kinect: bool) -> RunPlan {
        RunPlan {
            title: "t".into(),
            depth: DepthOptions {
                sparse: SparseSource::Nvm("/data/my street/reconstruction.nvm".into()),
                dense: DenseSource::Densify,
                short_side: Some(90),
                split: FrameSplit::Train,
                seed: 3,
                skip_bad: false,
            },
            check: Default::default(),
            train_preset: "cpu-tokens".into(),
            epochs: Some(2),
            steps: Some(4),
            pool_refresh: Some(3),
            token_grid: Some([3, 5]),
            scene_preset: Some(reloc_synth::ScenePreset::Indoor),
            imagenet_weights: imagenet.then(|| "/w/mobilenet v2.pth".into()),
            train_weights: None,
            mlp: true,
            seed: 3,
            confirm: None,
            reader: if kinect {
                SevenScenesReading::Kinect
            } else {
                SevenScenesReading::File
            },
            refine: Some(reloc_refine::RefineConfig::indoor()),
            skipped: kinect.then(Vec::new),
            cpu_replicas: 1,
        }
    }

    /// Every line of `commands.txt` is a `reloc` command that today's CLI parses as it stands
    /// (no earlier spelling to rewrite), for a run with and without ImageNet weights, and one
    /// `reloc localize` per row of the results table, each scored by `reloc eval` under the
    /// row's label.
    #[test]
    fn commands_txt_parses_with_the_clis_own_definitions() {
        for (imagenet, kinect) in [(true, false), (false, true)] {
            let plan = plan(imagenet, kinect);
            let pipeline = if imagenet {
                Nn::ImagenetGem {
                    width: 320,
                    height: 180,
                }
            } else {
                Nn::Histogram
            };
            let rows = all_rows(&plan, pipeline, &[RefineDepth::Dataset, RefineDepth::Fused]);
            let dataset = Path::new("/data/my street");
            let out = Path::new("/runs/it's here");
            for text in [
                commands_txt(dataset, &plan, 15.0, 90, out, None),
                commands_txt(dataset, &plan, 15.0, 90, out, Some(&rows)),
            ] {
                let mut commands = 0;
                for line in text
                    .lines()
                    .filter(|l| !l.is_empty() && !l.starts_with('#'))
                {
                    let words = shlex::split(line).unwrap_or_else(|| panic!("unquoted: {line}"));
                    assert_eq!(words[0], "reloc", "{line}");
                    let os: Vec<std::ffi::OsString> = words.iter().map(Into::into).collect();
                    let (rewritten, warnings) = crate::compat::rewrite(os.clone());
                    assert!(warnings.is_empty(), "{line}: {warnings:?}");
                    assert_eq!(rewritten, os);
                    if let Err(e) = crate::Cli::try_parse_from(&words) {
                        panic!("{line}\n{e}");
                    }
                    commands += 1;
                }
                assert!(commands >= 8, "{text}");
            }
            let full = commands_txt(dataset, &plan, 15.0, 90, out, Some(&rows));
            let localize = full.matches("localize --dataset").count();
            // Without ImageNet weights one row (GeM of the trained backbone, read as the NN's
            // pose) has no single command and says so.
            let without = usize::from(!imagenet);
            assert_eq!(localize + without, rows.len(), "{full}");
            assert_eq!(full.matches(" --pred ").count(), localize, "{full}");
            // The labels `reloc eval` reports are the table's.
            let eval = full
                .lines()
                .find(|l| l.contains(" eval --pred "))
                .expect("an eval line");
            let words = shlex::split(eval).unwrap();
            let labels: Vec<&str> = words
                .windows(2)
                .filter(|w| w[0] == "--pred")
                .filter_map(|w| w[1].split_once('=').map(|(label, _)| label))
                .collect();
            let expected: Vec<String> = rows
                .iter()
                .filter(|r| !(r.model.is_none() && r.nn == Nn::BackboneGem))
                .map(|r| r.label())
                .collect();
            assert_eq!(labels, expected);
            assert_eq!(full.contains("--seven-scenes kinect"), kinect);
            assert_eq!(full.contains("--skip-bad"), kinect);
        }
    }
}
