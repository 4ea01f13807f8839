//! `reloc demo`: the whole method on a built-in world, stage by stage, resumable (a stage whose
//! `stage.json` exists is skipped on a rerun), ending in `report.md`.
//!
//! Stages now: world → pose-bias analysis → depth (simulated sparse MVS + dense prior, fused) →
//! Out-of-Distribution synthesis → synthesis check (warp vs copy, exact vs fused depth) →
//! report. Training, localisation and evaluation join as their crates land.

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{Context, Result};
use clap::Args;
use serde_json::json;

use crate::{analyze, depth_cmd, synth_check, synth_cmd, world_cmd};

#[derive(Args, Debug)]
pub struct DemoArgs {
    /// Built-in world: `street` (Cambridge Street bias) or `room` (7-Scenes-like).
    #[arg(long, default_value = "street")]
    pub preset: String,
    /// Smoke-test size: tiny images and few frames (≤ 3 minutes).
    #[arg(long)]
    pub quick: bool,
    /// The paper's sizes (for a GPU): full-size images and frame counts.
    #[arg(long)]
    pub paper: bool,
    #[arg(long, default_value = "reloc-out/demo")]
    pub out: PathBuf,
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
}

struct Stage<'a> {
    dir: PathBuf,
    name: &'a str,
}

impl Stage<'_> {
    fn done(&self) -> bool {
        self.dir.join("stage.json").is_file()
    }
    fn finish(&self, secs: f64, info: serde_json::Value) -> Result<()> {
        std::fs::create_dir_all(&self.dir)?;
        std::fs::write(
            self.dir.join("stage.json"),
            serde_json::to_string_pretty(
                &json!({"stage": self.name, "seconds": secs, "info": info}),
            )?,
        )?;
        Ok(())
    }
    fn seconds(&self) -> f64 {
        std::fs::read_to_string(self.dir.join("stage.json"))
            .ok()
            .and_then(|s| serde_json::from_str::<serde_json::Value>(&s).ok())
            .and_then(|v| v["seconds"].as_f64())
            .unwrap_or(f64::NAN)
    }
}

fn run_stage(
    out: &Path,
    name: &'static str,
    timings: &mut Vec<(String, f64, bool)>,
    f: impl FnOnce(&Path) -> Result<serde_json::Value>,
) -> Result<()> {
    let stage = Stage {
        dir: out.join(name),
        name,
    };
    if stage.done() {
        eprintln!("[demo] {name}: done earlier, skipped");
        timings.push((name.into(), stage.seconds(), true));
        return Ok(());
    }
    eprintln!("[demo] {name} ...");
    let t = Instant::now();
    let info = f(&stage.dir).with_context(|| format!("demo stage `{name}`"))?;
    let secs = t.elapsed().as_secs_f64();
    stage.finish(secs, info)?;
    timings.push((name.into(), secs, false));
    Ok(())
}

pub fn run(args: &DemoArgs) -> Result<()> {
    let out = &args.out;
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    let (size, frames) = match (args.quick, args.paper, args.preset.as_str()) {
        (true, _, "room") => (Some("128x96".to_string()), Some("60,60".to_string())),
        (true, _, _) => (Some("128x72".to_string()), Some("60,90".to_string())),
        (_, true, _) => (None, None),
        (_, _, "room") => (Some("160x120".to_string()), None),
        _ => (Some("160x90".to_string()), None),
    };
    let world_dir = out.join("world");
    let mut timings = Vec::new();
    let gen = world_cmd::GenerateArgs {
        preset: args.preset.clone(),
        seed: args.seed,
        size,
        frames,
        format: "reloc".into(),
        out: world_dir.join("dataset"),
        overwrite: true,
    };
    run_stage(out, "world", &mut timings, |_| {
        let s = world_cmd::run_generate(&gen)?;
        let cfg = world_cmd::config_for(&gen)?;
        std::fs::write(
            world_dir.join("world_config.json"),
            serde_json::to_string_pretty(&cfg)?,
        )?;
        Ok(serde_json::to_value(&s)?)
    })?;
    let dataset = world_dir.join("dataset");
    run_stage(out, "analysis", &mut timings, |dir| {
        analyze::run(&analyze::AnalyzeArgs {
            dataset: dataset.clone(),
            out: Some(dir.to_path_buf()),
            json: false,
            yaw_radius_deg: 5.0,
            radius_m: None,
        })?;
        Ok(json!({}))
    })?;
    let depth_args = depth_cmd::DepthArgs {
        dataset: dataset.clone(),
        sparse: "simulate".into(),
        dense: "simulate".into(),
        out: out.join("depth"),
        short_side: None,
        split: "train".into(),
        seed: args.seed,
    };
    run_stage(out, "depth", &mut timings, |_| {
        let set = depth_cmd::run(&depth_args)?;
        std::fs::write(
            out.join("depth").join("depth_args.json"),
            format!("{:#?}", depth_args),
        )?;
        Ok(json!({"maps": set.frames.len()}))
    })?;
    let synth_args = synth_cmd::SynthArgs {
        dataset: dataset.clone(),
        depth: out.join("depth"),
        mode: "out".into(),
        per_image: 1,
        preset: None,
        out: out.join("synth-ood"),
        seed: args.seed,
    };
    run_stage(out, "synth-ood", &mut timings, |_| {
        synth_cmd::run(&synth_args)?;
        Ok(json!({}))
    })?;
    run_stage(out, "synth-check", &mut timings, |dir| {
        let exact = synth_check::check(&synth_check::SynthCheckArgs {
            dataset: dataset.clone(),
            k: vec![2, 5, 10],
            stride: 4,
            short_side: 0,
            splat_radius_px: 0,
            json: false,
            depth: None,
        })?;
        let fused = synth_check::check(&synth_check::SynthCheckArgs {
            dataset: dataset.clone(),
            k: vec![2, 5, 10],
            stride: 4,
            short_side: 0,
            splat_radius_px: 0,
            json: false,
            depth: Some(out.join("depth")),
        })?;
        std::fs::create_dir_all(dir)?;
        let v = json!({"exact_depth": exact, "fused_depth": fused});
        std::fs::write(
            dir.join("synth_check.json"),
            serde_json::to_string_pretty(&v)?,
        )?;
        Ok(v)
    })?;
    write_report(out, &args.preset, &timings)?;
    eprintln!("[demo] report: {}", out.join("report.md").display());
    Ok(())
}

fn read_json(p: &Path) -> serde_json::Value {
    std::fs::read_to_string(p)
        .ok()
        .and_then(|s| serde_json::from_str(&s).ok())
        .unwrap_or(serde_json::Value::Null)
}

fn write_report(out: &Path, preset: &str, timings: &[(String, f64, bool)]) -> Result<()> {
    let a = read_json(&out.join("analysis/analysis.json"));
    let sc = read_json(&out.join("synth-check/synth_check.json"));
    let mut r = String::new();
    r.push_str(&format!("# reloc demo: built-in `{preset}` world\n\n"));
    r.push_str("Stages run so far: world generation, pose-bias analysis, depth fusion (simulated sparse MVS depth + simulated dense prior), Out-of-Distribution view synthesis, and the synthesis check. **Training, localisation and the results table are not implemented yet** (issues 5 and 6); they will be added to this report when they land.\n\n");
    r.push_str("## The pose bias (paper Fig. 1 and Fig. 2)\n\n");
    r.push_str(&format!(
        "- frames: {} train / {} test\n- training yaw modes (deg): {}\n- test yaws with no training yaw within 5°: **{:.1}%**; with 4 Out-of-Distribution samples per training pose: **{:.1}%**\n\n",
        a["frames_train"], a["frames_test"], a["train_yaw_modes_deg"], 100.0 * a["test_yaw_uncovered_fraction"].as_f64().unwrap_or(f64::NAN),
        100.0 * a["test_yaw_uncovered_fraction_with_ood"].as_f64().unwrap_or(f64::NAN)
    ));
    r.push_str(
        "![trajectory](analysis/trajectory.png)\n\n![yaw histogram](analysis/yaw_hist.png)\n\n",
    );
    r.push_str("## Synthetic views (paper Fig. 6)\n\nReal training image | Out-of-Distribution synthetic view | mask of projected pixels:\n\n![synthetic views](synth-ood/contact_sheet.png)\n\nFused depth (colour | simulated sparse | fused):\n\n![depth](depth/preview.png)\n\n");
    r.push_str("## Synthesis check: warp frame i into frame i+k vs copying frame i (masked PSNR, dB)\n\n| depth | k | pairs | warp | copy | filled |\n|---|---|---|---|---|---|\n");
    for key in ["exact_depth", "fused_depth"] {
        for row in sc[key]["results"].as_array().cloned().unwrap_or_default() {
            r.push_str(&format!(
                "| {} | {} | {} | {:.2} | {:.2} | {:.1}% |\n",
                key.replace('_', " "),
                row["k"],
                row["pairs"],
                row["warp_psnr_db"].as_f64().unwrap_or(f64::NAN),
                row["copy_psnr_db"].as_f64().unwrap_or(f64::NAN),
                100.0 * row["filled_fraction"].as_f64().unwrap_or(f64::NAN)
            ));
        }
    }
    r.push_str("\n## Timings\n\n| stage | seconds | |\n|---|---|---|\n");
    for (name, secs, skipped) in timings {
        r.push_str(&format!(
            "| {name} | {secs:.1} | {} |\n",
            if *skipped { "from an earlier run" } else { "" }
        ));
    }
    r.push_str("\n## Configs\n\n`world/world_config.json`, `depth/depth.json`, `synth-ood/synth_config.json`, `analysis/analysis.json`.\n");
    std::fs::write(out.join("report.md"), r)?;
    Ok(())
}
