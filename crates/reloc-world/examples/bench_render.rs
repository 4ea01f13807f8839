//! Render speed of the built-in worlds: frames/s of rendering alone (parallel over frames, like
//! `generate`) and of `generate` (render + PNG writing) into a temporary folder.
//!
//! `cargo run --release -p reloc-world --example bench_render [-- FRAMES]`
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::time::Instant;

use rayon::prelude::*;
use reloc_world::{generate, plan_frames, render_with_light, Scene, WorldConfig, WriteOptions};

fn main() {
    let n: usize = std::env::args()
        .nth(1)
        .and_then(|s| s.parse().ok())
        .unwrap_or(200);
    println!("threads: {}", rayon::current_num_threads());
    for preset in ["street", "room"] {
        for (w, h) in [(320u32, 180u32), (640, 480)] {
            let cfg = WorldConfig::preset(preset).unwrap().with_size(w, h);
            let t0 = Instant::now();
            let scene = Scene::build(&cfg);
            let build = t0.elapsed().as_secs_f64();
            let frames = plan_frames(&cfg);
            let step = (frames.len() / n).max(1);
            let chosen: Vec<_> = frames.iter().step_by(step).take(n).collect();
            let cam = cfg.camera();
            let t = Instant::now();
            let valid: f64 = chosen
                .par_iter()
                .map(|f| {
                    render_with_light(&scene, &cam, &f.pose, &f.light)
                        .1
                        .valid_fraction()
                })
                .sum();
            let s = t.elapsed().as_secs_f64();
            println!(
                "{preset:6} {w}x{h}: {} boxes (build {:.1} ms), render {:.1} frames/s ({} frames, {:.2} s), valid depth {:.3}",
                scene.boxes.len(),
                build * 1e3,
                chosen.len() as f64 / s,
                chosen.len(),
                s,
                valid / chosen.len() as f64
            );
        }
    }
    // Full generate (render + PNG + manifest) of a street dataset at 320x180.
    let per_seq = (n / 6).max(1);
    let cfg = WorldConfig::preset("street")
        .unwrap()
        .with_frames_per_sequence(per_seq, per_seq);
    let dir = tempfile::tempdir().unwrap();
    let sum = generate(
        &cfg,
        &dir.path().join("street"),
        &WriteOptions::default(),
        &|_, _| {},
    )
    .unwrap();
    println!(
        "generate street 320x180: {} frames in {:.2} s = {:.1} frames/s (incl. PNG writing)",
        sum.train_frames + sum.test_frames,
        sum.seconds,
        sum.frames_per_second
    );
}
