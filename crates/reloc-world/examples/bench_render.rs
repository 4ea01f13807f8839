//! Render speed of the built-in worlds: frames/s of rendering alone (parallel over frames, like
//! `generate`) and of `generate` (render + PNG writing) into a temporary folder.
//!
//! `cargo run --release -p reloc-world --example bench_render [-- FRAMES [no-shadows] [full]]`
//! (`full`: time `generate` of the whole default street preset, 2200 frames, instead).
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::time::Instant;

use rayon::prelude::*;
use reloc_world::{generate, plan_frames, render_with_light, Scene, WorldConfig, WriteOptions};

/// CPU seconds used by this process so far (Linux `/proc/self/stat`, 100 ticks/s), so that
/// throughput per core can be reported even when other jobs share the machine.
fn cpu_seconds() -> f64 {
    let stat = std::fs::read_to_string("/proc/self/stat").unwrap_or_default();
    let after = stat.rsplit(')').next().unwrap_or("");
    let f: Vec<f64> = after
        .split_whitespace()
        .map(|x| x.parse().unwrap_or(0.0))
        .collect();
    if f.len() > 12 {
        (f[11] + f[12]) / 100.0
    } else {
        f64::NAN
    }
}

fn main() {
    let n: usize = std::env::args()
        .nth(1)
        .and_then(|s| s.parse().ok())
        .unwrap_or(200);
    let args: Vec<String> = std::env::args().collect();
    let shadows = !args.iter().any(|a| a == "no-shadows");
    if args.iter().any(|a| a == "full") {
        let mut cfg = WorldConfig::preset("street").unwrap();
        cfg.render.shadows = shadows;
        let dir = tempfile::tempdir().unwrap();
        let c0 = cpu_seconds();
        let sum = generate(
            &cfg,
            &dir.path().join("street"),
            &WriteOptions::default(),
            &|_, _| {},
        )
        .unwrap();
        let cpu = cpu_seconds() - c0;
        let n = sum.train_frames + sum.test_frames;
        println!(
            "generate default street ({n} frames, 320x180): {:.1} s = {:.1} frames/s wall, {:.1} CPU-ms/frame = {:.1} frames/s per core, mean valid depth {:.3}",
            sum.seconds,
            sum.frames_per_second,
            cpu * 1e3 / n as f64,
            n as f64 / cpu,
            sum.mean_valid_depth_fraction
        );
        return;
    }
    println!(
        "threads: {}, shadows: {shadows}",
        rayon::current_num_threads()
    );
    for preset in ["street", "room"] {
        for (w, h) in [(320u32, 180u32), (640, 480)] {
            let mut cfg = WorldConfig::preset(preset).unwrap().with_size(w, h);
            cfg.render.shadows = shadows;
            let t0 = Instant::now();
            let scene = Scene::build(&cfg);
            let build = t0.elapsed().as_secs_f64();
            let frames = plan_frames(&cfg);
            let step = (frames.len() / n).max(1);
            let chosen: Vec<_> = frames.iter().step_by(step).take(n).collect();
            let cam = cfg.camera();
            let t = Instant::now();
            let c0 = cpu_seconds();
            let valid: f64 = chosen
                .par_iter()
                .map(|f| {
                    render_with_light(&scene, &cam, &f.pose, &f.light)
                        .1
                        .valid_fraction()
                })
                .sum();
            let s = t.elapsed().as_secs_f64();
            let cpu = cpu_seconds() - c0;
            println!(
                "{preset:6} {w}x{h}: {} boxes (build {:.1} ms), render {:.1} frames/s wall ({} frames, {:.2} s), {:.1} CPU-ms/frame = {:.1} frames/s per core, valid depth {:.3}",
                scene.boxes.len(),
                build * 1e3,
                chosen.len() as f64 / s,
                chosen.len(),
                s,
                cpu * 1e3 / chosen.len() as f64,
                chosen.len() as f64 / cpu,
                valid / chosen.len() as f64
            );
        }
    }
    // Full generate (render + PNG + manifest) of a street dataset at 320x180.
    let per_seq = (n / 6).max(1);
    let mut cfg = WorldConfig::preset("street")
        .unwrap()
        .with_frames_per_sequence(per_seq, per_seq);
    cfg.render.shadows = shadows;
    let dir = tempfile::tempdir().unwrap();
    let c0 = cpu_seconds();
    let sum = generate(
        &cfg,
        &dir.path().join("street"),
        &WriteOptions::default(),
        &|_, _| {},
    )
    .unwrap();
    let cpu = cpu_seconds() - c0;
    let n = sum.train_frames + sum.test_frames;
    println!(
        "generate street 320x180: {n} frames in {:.2} s = {:.1} frames/s wall, {:.1} CPU-ms/frame = {:.1} frames/s per core (incl. PNG writing)",
        sum.seconds,
        sum.frames_per_second,
        cpu * 1e3 / n as f64,
        n as f64 / cpu
    );
}
