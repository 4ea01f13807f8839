//! `reloc analyze`: the pose bias of a dataset (paper Sec. 3.1, Fig. 1 and Fig. 2).

use std::path::PathBuf;

use anyhow::Result;
use clap::Args;
use reloc_pipeline::analyze;
use reloc_pipeline::screen::Needs;

#[derive(Args, Debug)]
pub struct AnalyzeArgs {
    /// Dataset folder (any layout reloc reads: Cambridge, 7-Scenes, COLMAP, reloc).
    #[arg(long)]
    pub dataset: PathBuf,
    /// Output folder for the plots and `analysis.json` (default `reloc-out/analyze/<scene>`).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Print the machine-readable analysis (JSON) on stdout instead of the text summary.
    #[arg(long)]
    pub json: bool,
    /// Yaw radius for the coverage statistics, degrees.
    #[arg(long, default_value_t = 5.0)]
    pub yaw_radius_deg: f64,
    /// Distance radius for the pose coverage statistic, metres (default: 5% of the ground extent
    /// of the training cameras).
    #[arg(long)]
    pub radius_m: Option<f64>,
}

pub fn run(args: &AnalyzeArgs) -> Result<()> {
    let opened = crate::dataset::open_for(&args.dataset, Needs::poses_only())?;
    let scene = &opened.scene;
    crate::print_warnings(&scene.report.warnings);
    let (analysis, angles) = analyze::analyze_scene(scene, args.yaw_radius_deg, args.radius_m)?;
    let out = args
        .out
        .clone()
        .unwrap_or_else(|| crate::default_out("analyze", &scene.name));
    analyze::write(&out, &analysis, &angles)?;
    opened.finish(&out, false, &[])?;
    if args.json {
        println!("{}", serde_json::to_string_pretty(&analysis)?);
    } else {
        print!("{}", analyze::summary(&analysis));
        println!("wrote {}/{{analysis.json,analysis.txt,yaw_hist.png,pitch_hist.png,roll_hist.png,trajectory.png}}", out.display());
    }
    Ok(())
}
