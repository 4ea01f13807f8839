//! `reloc`: learned camera relocalisation (Ng et al., "Reassessing the Limitations of CNN
//! Methods for Camera Pose Regression").

mod analyze;
mod bench_cmd;
mod compat;
mod dataset;
mod demo;
mod depth_cmd;
mod eval_cmd;
mod index_cmd;
mod localize;
mod progress;
mod run_cmd;
mod serve_cmd;
mod split_cmd;
mod synth_check;
mod synth_cmd;
mod train_cmd;
mod weights_cmd;
mod world_cmd;

use std::path::PathBuf;

use anyhow::Result;
use clap::builder::{PossibleValuesParser, TypedValueParser};
use clap::{Parser, Subcommand};
use reloc_pipeline::options::SevenScenesReading;

#[derive(Parser)]
#[command(
    name = "reloc",
    version,
    about = "Learned camera relocalisation with synthetic Out-of-Distribution views"
)]
struct Cli {
    /// How 7-Scenes datasets are read: `file` (`camera-intrinsics.txt` when present, else
    /// f = 585; raw depth, not registered to colour) or `kinect` (colour f = 525 and the depth
    /// registered into the colour camera with the Kinect calibration; measured better on
    /// redkitchen, see BENCHMARKS.md).
    #[arg(long, global = true, value_enum, default_value_t = SevenScenesReading::File)]
    seven_scenes: SevenScenesReading,
    /// Read image and depth files that a dataset file names outside the dataset folder (refused
    /// by default: a downloaded list must not make reloc read elsewhere). Views made by
    /// `reloc split` say so themselves and need no flag.
    #[arg(long, global = true)]
    allow_outside_files: bool,
    /// Go on past input files that cannot be read (a truncated image, a depth map of another
    /// shape, a pose that is not a number, a file a split lists that is missing, a frame name
    /// that cannot name an output file safely): leave those frames out, print them, and list
    /// them in the output's `skipped.json`. Without it, the first such file stops the command
    /// with one error naming it.
    #[arg(long, global = true)]
    skip_bad: bool,
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// The whole method on a built-in world, resumable stage by stage, with a report.
    Demo(demo::DemoArgs),
    /// The whole method on your dataset (Cambridge, 7-Scenes, COLMAP, reloc layout), resumable
    /// stage by stage, with the demo's report and the equivalent single commands.
    Run(run_cmd::RunArgs),
    /// Pose-bias analysis of a dataset (paper Fig. 1 and 2): up vector, yaw/pitch/roll
    /// histograms, training yaw modes, bird's-eye plot, coverage of the test poses.
    Analyze(analyze::AnalyzeArgs),
    /// Warp frame i into frame i+k with its own depth and compare with the real frame i+k
    /// (masked PSNR) against copying frame i: proof that poses, intrinsics and warping agree.
    SynthCheck(synth_check::SynthCheckArgs),
    /// Fuse sparse metric depth with a dense relative prior for every training image.
    Depth(depth_cmd::DepthArgs),
    /// Write In-/Out-of-Distribution synthetic views with masks, poses, sources and a contact sheet.
    Synth(synth_cmd::SynthArgs),
    /// Median translation/rotation errors against ground truth (paper Table 1).
    Eval(eval_cmd::EvalArgs),
    /// Localise the test split with a trained model (retrieval NN + relative pose); writes
    /// predictions as reloc JSON, hloc results and a Cambridge list, with throughput.
    Localize(localize::LocalizeArgs),
    /// A relocalisation service: each map loaded once, queries (an image and its intrinsics)
    /// answered over HTTP with their pose (`docs/serve.openapi.yaml`).
    Serve(serve_cmd::ServeArgs),
    /// The retrieval database of the map images (weight-free colour histogram or thumbnail, or GeM).
    #[command(subcommand)]
    Index(index_cmd::IndexCommand),
    /// Train the relative pose regressor on real and synthetic pairs.
    Train(train_cmd::TrainArgs),
    /// The orchestrator of a data-parallel training run across machines (`reloc train --nodes`):
    /// start it on one machine and leave it running; stop it with Ctrl-C.
    Orchestrator(OrchestratorArgs),
    /// Benchmarks that need a dataset (`pipeline`: loading, pair synthesis, tensors).
    #[command(subcommand)]
    Bench(bench_cmd::BenchCommand),
    /// A reloc-layout view of a dataset with a train/test split by frame index (files stay
    /// where they are).
    Split(split_cmd::SplitArgs),
    /// Built-in procedural worlds rendered with exact depth.
    #[command(subcommand)]
    World(world_cmd::WorldCommand),
    /// Pretrained weights (torchvision ImageNet backbones, XFeat, XFeat + LighterGlue): where they
    /// are found, and fetching them with a checksum.
    #[command(subcommand)]
    Weights(weights_cmd::WeightsCommand),
}

/// Warnings and errors of the networking crates (burn-collective, burn-communication) on
/// stderr; `RELOC_LOG` (e.g. `info`) sets another filter. Installed first, so that
/// burn-communication's own subscriber (every transfer at INFO, on stdout) is not.
fn network_logs() {
    let filter = tracing_subscriber::EnvFilter::try_from_env("RELOC_LOG")
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("warn"));
    let _ = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
        .try_init();
}

#[derive(clap::Args)]
struct OrchestratorArgs {
    /// The port to listen on (all interfaces).
    #[arg(long, default_value_t = 3456)]
    port: u16,
}

fn main() -> Result<()> {
    // Earlier spellings (`demo --preset`, `analyze DATASET`, ...) still read, with a warning.
    let (args, renamed) = compat::rewrite(std::env::args_os().collect());
    for w in &renamed {
        eprintln!("warning: {w}");
    }
    let cli = Cli::parse_from(args);
    dataset::set_options(reloc_data::OpenOptions {
        allow_outside: cli.allow_outside_files,
        skip_bad: cli.skip_bad,
        ..cli.seven_scenes.open_options()
    });
    match cli.command {
        Command::Demo(args) => demo::run(&args),
        Command::Run(args) => run_cmd::run(&args, cli.seven_scenes),
        Command::Analyze(args) => analyze::run(&args),
        Command::SynthCheck(args) => synth_check::run(&args),
        Command::Depth(args) => depth_cmd::run(&args).map(|_| ()),
        Command::Synth(args) => synth_cmd::run(&args),
        Command::Eval(args) => eval_cmd::run(&args),
        Command::Index(cmd) => index_cmd::run(&cmd),
        Command::Localize(args) => localize::run(&args),
        Command::Serve(args) => serve_cmd::run(&args),
        Command::Train(args) => {
            if args.nodes.is_some() {
                network_logs();
            }
            train_cmd::run(&args).map(|_| ())
        }
        Command::Orchestrator(args) => {
            network_logs();
            eprintln!(
                "orchestrator: listening on port {} (ws://THIS_HOST:{0} for reloc train --orchestrator)",
                args.port
            );
            Ok(reloc_train::serve_orchestrator(args.port)?)
        }
        Command::Split(args) => split_cmd::run(&args),
        Command::Bench(cmd) => bench_cmd::run(&cmd),
        Command::World(world_cmd::WorldCommand::Generate(args)) => {
            world_cmd::run_generate(&args).map(|_| ())
        }
        Command::Weights(cmd) => weights_cmd::run(&cmd),
    }
}

/// The default output folder for a command: `reloc-out/<command>/<name>` in the current folder.
pub fn default_out(command: &str, name: &str) -> PathBuf {
    PathBuf::from("reloc-out").join(command).join(name)
}

/// Prints a dataset reader's warnings (the first 20, then a count).
pub fn print_warnings(warnings: &[String]) {
    for w in warnings.iter().take(20) {
        eprintln!("warning: {w}");
    }
    if warnings.len() > 20 {
        eprintln!("warning: ... and {} more", warnings.len() - 20);
    }
}

/// A flag whose values are `names`, parsed by `parse` when the command line is read (the
/// possible values show in `--help` and in the error).
fn choice<T: Clone + Send + Sync + 'static>(
    names: &'static [&'static str],
    parse: fn(&str) -> Option<T>,
) -> impl TypedValueParser<Value = T> {
    PossibleValuesParser::new(names).try_map(move |s: String| {
        parse(&s).ok_or_else(|| format!("`{s}`: one of {}", names.join(", ")))
    })
}

/// `--synth`: none, in, out, auto.
pub fn synth_mode_parser() -> impl TypedValueParser<Value = reloc_train::SynthMode> {
    choice(
        &["none", "in", "out", "auto"],
        reloc_train::SynthMode::parse,
    )
}

/// `--scene`: outdoor, indoor.
pub fn scene_preset_parser() -> impl TypedValueParser<Value = reloc_synth::ScenePreset> {
    choice(&["outdoor", "indoor"], reloc_synth::ScenePreset::parse)
}

/// `--take`: both, rotation, translation.
pub fn take_parser() -> impl TypedValueParser<Value = reloc_train::Take> {
    choice(
        &["both", "rotation", "translation"],
        reloc_train::Take::parse,
    )
}

/// `--format` of `world generate`: reloc, cambridge, 7scenes, kapture.
pub fn output_format_parser() -> impl TypedValueParser<Value = reloc_world::OutputFormat> {
    choice(
        &["reloc", "cambridge", "7scenes", "kapture"],
        reloc_world::OutputFormat::parse,
    )
}
