//! Times forward warping (paper Eq. 1) on real 7-Scenes redkitchen frames, the Rust side of
//! `bench/pytorch/warp_bench.py` (same pairs, same resolution, same intrinsics): frame i warped
//! with its own depth into frame i + k, k = 5, 10, 20, 40, i = 0, 10, 20, … while i + k < 1000
//! (393 warps), full 640x480, f = 585, c = (320, 240), depth as the colour camera's (no
//! registration, as the PyTorch script). Frames are decoded first; only the warps are timed,
//! once on one thread and once in parallel over pairs (rayon, all cores). Prints masked PSNR of
//! warp and copy per k and one JSON line.
//!
//! Run: `cargo run --release -p reloc-synth --example bench_warp [-- SEQ_DIR [MAX_PAIRS_PER_K]]`
//! (default `$RELOC_DATA/7scenes/redkitchen/seq-01`).

use std::path::PathBuf;
use std::time::Instant;

use image::RgbImage;
use rayon::prelude::*;
use reloc_data::DepthMap;
use reloc_geometry::{PinholeCamera, Pose};
use reloc_synth::metrics::masked_psnr;
use reloc_synth::warp::{warp_into, SourceView, WarpBuffers};

type Frame = (RgbImage, DepthMap, Pose);

fn load(seq: &std::path::Path, i: usize) -> Result<Frame, String> {
    let stem = seq.join(format!("frame-{i:06}"));
    let rgb = reloc_data::load_rgb(&stem.with_extension("color.jpg")).map_err(|e| e.to_string())?;
    let depth = reloc_data::load_depth_png(&stem.with_extension("depth.png"), 0.001, &[0, 65535])
        .map_err(|e| e.to_string())?;
    let path = stem.with_extension("pose.txt");
    let text = std::fs::read_to_string(&path).map_err(|e| format!("{}: {e}", path.display()))?;
    let (pose, _) = reloc_data::sevenscenes::parse_pose(&text, &path.display().to_string())
        .map_err(|e| e.to_string())?;
    Ok((rgb, depth, pose))
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let mut args = std::env::args().skip(1);
    let seq = args
        .next()
        .map(PathBuf::from)
        .unwrap_or_else(|| reloc_data::real_data_dir().join("7scenes/redkitchen/seq-01"));
    let max_per_k: usize = args
        .next()
        .map(|s| s.parse())
        .transpose()?
        .unwrap_or(usize::MAX);
    let cam = PinholeCamera::new(640, 480, 585.0, 585.0, 320.0, 240.0)?;
    let ks = [5usize, 10, 20, 40];
    let mut pairs = Vec::new();
    for &k in &ks {
        let (mut i, mut n) = (0, 0);
        while i + k < 1000 && n < max_per_k {
            pairs.push((i, i + k, k));
            i += 10;
            n += 1;
        }
    }
    let mut needed: Vec<usize> = pairs.iter().flat_map(|p| [p.0, p.1]).collect();
    needed.sort();
    needed.dedup();
    let t_load = Instant::now();
    let frames: std::collections::HashMap<usize, Frame> = needed
        .par_iter()
        .map(|&i| load(&seq, i).map(|f| (i, f)))
        .collect::<Result<_, _>>()?;
    let load_s = t_load.elapsed().as_secs_f64();
    let warp = |&(i, j, _): &(usize, usize, usize), bufs: &mut WarpBuffers| {
        let (rgb, depth, pose) = &frames[&i];
        let src = SourceView {
            rgb,
            depth,
            camera: cam,
            pose: *pose,
        };
        let mut out = RgbImage::from_pixel(640, 480, image::Rgb([255, 255, 255]));
        let mut out_depth = DepthMap::new(640, 480);
        let mut filled = vec![false; 640 * 480];
        warp_into(
            &src,
            &cam,
            &frames[&j].2,
            0,
            bufs,
            &mut filled,
            &mut out,
            &mut out_depth,
        );
        (out, filled)
    };
    // One thread, then all cores.
    let mut bufs = WarpBuffers::default();
    let t1 = Instant::now();
    let results: Vec<(RgbImage, Vec<bool>)> = pairs.iter().map(|p| warp(p, &mut bufs)).collect();
    let one_thread_s = t1.elapsed().as_secs_f64();
    let tp = Instant::now();
    let parallel: Vec<(RgbImage, Vec<bool>)> = pairs
        .par_iter()
        .map_init(WarpBuffers::default, |b, p| warp(p, b))
        .collect();
    let parallel_s = tp.elapsed().as_secs_f64();
    assert!(
        parallel == results,
        "parallel warps differ from the sequential ones"
    );
    let mut per_k = Vec::new();
    for &k in &ks {
        let (mut w_sum, mut c_sum, mut f_sum, mut n) = (0.0, 0.0, 0.0, 0usize);
        for (p, (img, mask)) in pairs.iter().zip(&results).filter(|(p, _)| p.2 == k) {
            let real = &frames[&p.1].0;
            let copy = &frames[&p.0].0;
            if let (Some(w), Some(c)) =
                (masked_psnr(img, real, mask), masked_psnr(copy, real, mask))
            {
                w_sum += w;
                c_sum += c;
                f_sum += mask.iter().filter(|m| **m).count() as f64 / mask.len() as f64;
                n += 1;
            }
        }
        let n_f = n.max(1) as f64;
        println!(
            "k={k}: {n} pairs, warp {:.2} dB, copy {:.2} dB, filled {:.1}%",
            w_sum / n_f,
            c_sum / n_f,
            100.0 * f_sum / n_f
        );
        per_k.push(format!(
            "{{\"k\":{k},\"pairs\":{n},\"warp_psnr_db\":{:.2},\"copy_psnr_db\":{:.2},\"filled\":{:.3}}}",
            w_sum / n_f,
            c_sum / n_f,
            f_sum / n_f
        ));
    }
    let n = pairs.len() as f64;
    println!(
        "{} warps at 640x480: one thread {:.2} ms/warp ({:.1} warps/s); {} threads {:.2} ms/warp; loading {:.2} s",
        pairs.len(),
        1e3 * one_thread_s / n,
        n / one_thread_s,
        rayon::current_num_threads(),
        1e3 * parallel_s / n,
        load_s
    );
    println!(
        "{{\"framework\":\"reloc-synth\",\"warps\":{},\"ms_per_warp_1_thread\":{:.2},\"ms_per_warp_parallel\":{:.2},\"threads\":{},\"per_k\":[{}]}}",
        pairs.len(),
        1e3 * one_thread_s / n,
        1e3 * parallel_s / n,
        rayon::current_num_threads(),
        per_k.join(",")
    );
    Ok(())
}
