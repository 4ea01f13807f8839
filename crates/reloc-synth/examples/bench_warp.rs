//! Times forward warping (paper Eq. 1) on real 7-Scenes redkitchen frames, the Rust side of
//! `bench/pytorch/warp_bench.py` (same pairs, same resolution, same intrinsics): frame i warped
//! with its own depth into frame i + k, k = 5, 10, 20, 40, i = 0, 10, 20, … while i + k < 1000
//! (393 warps), full 640x480, f = 585, c = (320, 240), depth as the colour camera's (no
//! registration, as the PyTorch script). Frames are decoded first; only the warps are timed,
//! once on one thread and once in parallel over pairs (rayon, all cores). Prints masked PSNR of
//! warp and copy per k and one JSON line.
//!
//! Run: `cargo run --release -p reloc-synth --example bench_warp [-- SEQ_DIR [MAX_PAIRS_PER_K
//! [SIZE [SOURCES]]]]` (default `$RELOC_DATA/7scenes/redkitchen/seq-01`, all pairs, `full`, 1).
//! `SIZE` = `320x180`: views of 320x180 (the 180×320), made exactly as the PyTorch
//! script does: centre crop to 640x360 (rows 60..419), then halve (colour 2x2 box average,
//! depth the pixel at (2y+1, 2x+1)). `SOURCES` = N: frame i, then i−2, i−4, … (clamped at 0),
//! each filling only the pixels still empty; all N are projected (no early stop).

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

/// The 320x180 view of a 640x480 frame (see the module docs).
fn small(f: Frame) -> Frame {
    let (rgb, depth, pose) = f;
    let out = RgbImage::from_fn(320, 180, |x, y| {
        let mut s = [0u32; 3];
        for (dx, dy) in [(0, 0), (1, 0), (0, 1), (1, 1)] {
            let p = rgb.get_pixel(2 * x + dx, 60 + 2 * y + dy).0;
            for c in 0..3 {
                s[c] += p[c] as u32;
            }
        }
        image::Rgb(s.map(|v| (v as f64 / 4.0).round() as u8))
    });
    let mut d = DepthMap::new(320, 180);
    for y in 0..180u32 {
        for x in 0..320u32 {
            d.depth_m[(y * 320 + x) as usize] =
                depth.depth_m[((60 + 2 * y + 1) * 640 + 2 * x + 1) as usize];
        }
    }
    (out, d, pose)
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let mut args = std::env::args().skip(1);
    let seq = args
        .next()
        .filter(|s| !s.is_empty())
        .map(PathBuf::from)
        .unwrap_or_else(|| reloc_data::real_data_dir().join("7scenes/redkitchen/seq-01"));
    let max_per_k: usize = args
        .next()
        .map(|s| s.parse())
        .transpose()?
        .unwrap_or(usize::MAX);
    let size = args.next().unwrap_or_else(|| "full".into());
    let n_sources: usize = args
        .next()
        .map(|s| s.parse())
        .transpose()?
        .unwrap_or(1)
        .max(1);
    let reduced = match size.as_str() {
        "full" => false,
        "320x180" => true,
        other => return Err(format!("SIZE `{other}`: full or 320x180").into()),
    };
    let cam = if reduced {
        PinholeCamera::new(320, 180, 292.5, 292.5, 159.75, 89.75)?
    } else {
        PinholeCamera::new(640, 480, 585.0, 585.0, 320.0, 240.0)?
    };
    let (vw, vh) = (cam.width, cam.height);
    let src_list =
        |i: usize| -> Vec<usize> { (0..n_sources).map(|m| i.saturating_sub(2 * m)).collect() };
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
    let mut needed: Vec<usize> = pairs
        .iter()
        .flat_map(|p| src_list(p.0).into_iter().chain([p.1]))
        .collect();
    needed.sort();
    needed.dedup();
    let t_load = Instant::now();
    let frames: std::collections::HashMap<usize, Frame> = needed
        .par_iter()
        .map(|&i| load(&seq, i).map(|f| (i, if reduced { small(f) } else { f })))
        .collect::<Result<_, _>>()?;
    let load_s = t_load.elapsed().as_secs_f64();
    let warp = |&(i, j, _): &(usize, usize, usize), bufs: &mut WarpBuffers| {
        let mut out = RgbImage::from_pixel(vw, vh, image::Rgb([255, 255, 255]));
        let mut out_depth = DepthMap::new(vw, vh);
        let mut filled = vec![false; (vw * vh) as usize];
        for s in src_list(i) {
            let (rgb, depth, pose) = &frames[&s];
            let src = SourceView {
                rgb,
                depth,
                camera: cam,
                pose: *pose,
            };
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
        }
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
        "{} views at {vw}x{vh} from {n_sources} source(s): one thread {:.2} ms/warp ({:.1} warps/s); {} threads {:.2} ms/warp; loading {:.2} s",
        pairs.len(),
        1e3 * one_thread_s / n,
        n / one_thread_s,
        rayon::current_num_threads(),
        1e3 * parallel_s / n,
        load_s
    );
    println!(
        "{{\"framework\":\"reloc-synth\",\"size\":\"{vw}x{vh}\",\"sources\":{n_sources},\"warps\":{},\"ms_per_warp_1_thread\":{:.2},\"ms_per_warp_parallel\":{:.2},\"threads\":{},\"per_k\":[{}]}}",
        pairs.len(),
        1e3 * one_thread_s / n,
        1e3 * parallel_s / n,
        rayon::current_num_threads(),
        per_k.join(",")
    );
    Ok(())
}
