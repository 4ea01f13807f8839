//! The Rust side of `bench/run_all.sh`'s XFeat comparison with the reference implementation
//! (`bench/pytorch/bench_xfeat.py` times the same work): one JSON line per comparison,
//! `{"what": ..., "reloc_ms": ...}`, the median of ITERS timed iterations after one warm-up, on
//! the real 640x480 redkitchen frame of the parity test (`$RELOC_DATA`) with `xfeat.pt`
//! (`$RELOC_WEIGHTS`).
//!
//! * `xfeat_network_640x480`: the network (BatchNorm folded) on the grey frame: descriptors,
//!   keypoint logits and heatmap.
//! * `xfeat_detect_640x480_top4096`: the whole sparse extraction (`detectAndCompute`,
//!   top_k = 4096): the network, the score map, NMS, scoring, top-k and the bicubic descriptors.
//! * `lighterglue_640x480_top{512,1024,2048}`: LighterGlue (`xfeat-lighterglue.pt`, pruning on
//!   as the reference runs it) matching the top N XFeat keypoints of frames 150 and 170.
//!
//! Run: `cargo run --release -p reloc-model --example bench_xfeat [-- ITERS]`.

use std::path::PathBuf;
use std::time::Instant;

use burn::tensor::{Device, Tensor, TensorData};
use reloc_model::xfeat::{self, detect::grey_from_rgb, DetectConfig};

fn median_ms(iters: usize, mut f: impl FnMut()) -> f64 {
    f();
    let mut ms: Vec<f64> = (0..iters.max(1))
        .map(|_| {
            let t = Instant::now();
            f();
            t.elapsed().as_secs_f64() * 1e3
        })
        .collect();
    ms.sort_by(f64::total_cmp);
    ms[ms.len() / 2]
}

fn shared(var: &str, default: &str) -> PathBuf {
    std::env::var_os(var)
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from(env!("CARGO_MANIFEST_DIR")).join(default))
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let iters: usize = std::env::args()
        .nth(1)
        .map(|s| s.parse())
        .transpose()?
        .unwrap_or(10);
    let weights = shared("RELOC_WEIGHTS", "../../../shared/weights").join("xfeat.pt");
    let frame = shared("RELOC_DATA", "../../../shared/data")
        .join("7scenes/redkitchen-png/seq-01/frame-000150.color.png");
    let device = Device::flex();
    let net = xfeat::load(&weights, &device)?.fold_batchnorm();
    let rgb = image::open(&frame)?.into_rgb8();
    let (w, h) = rgb.dimensions();
    let grey = grey_from_rgb(rgb.as_raw());
    let x = Tensor::<4>::from_data(
        TensorData::new(grey.clone(), [1, 1, h as usize, w as usize]),
        &device,
    );
    let ms = median_ms(iters, || {
        let out = net.forward(x.clone());
        let _ = out.heatmap.into_data();
        let _ = out.keypoint_logits.into_data();
        let _ = out.descriptors.into_data();
    });
    println!("{{\"what\": \"xfeat_network_640x480\", \"reloc_ms\": {ms:.2}}}");
    let cfg = DetectConfig::default();
    let mut n = 0;
    let ms = median_ms(iters, || {
        n = xfeat::detect(&net, &grey, w as usize, h as usize, &cfg, &device)
            .map(|k| k.len())
            .unwrap_or(0);
    });
    println!(
        "{{\"what\": \"xfeat_detect_640x480_top4096\", \"reloc_ms\": {ms:.2}, \"keypoints\": {n}}}"
    );
    let lg_path = weights.with_file_name("xfeat-lighterglue.pt");
    let lg = xfeat::lighterglue::load(&lg_path, &device)?;
    let other = image::open(frame.with_file_name("frame-000170.color.png"))?.into_rgb8();
    let grey1 = grey_from_rgb(other.as_raw());
    for top_k in [512, 1024, 2048] {
        let cfg = DetectConfig {
            top_k,
            ..DetectConfig::default()
        };
        let k0 = xfeat::detect(&net, &grey, w as usize, h as usize, &cfg, &device)?;
        let k1 = xfeat::detect(&net, &grey1, w as usize, h as usize, &cfg, &device)?;
        fn side(k: &xfeat::Keypoints, size_px: [u32; 2]) -> xfeat::lighterglue::Side<'_> {
            xfeat::lighterglue::Side {
                keypoints_xy: &k.xy,
                descriptors: &k.descriptors,
                size_px,
            }
        }
        let mut n = 0;
        let ms = median_ms(iters, || {
            n = lg
                .match_pair(
                    side(&k0, [w, h]),
                    side(&k1, [w, h]),
                    &Default::default(),
                    &device,
                )
                .map(|m| m.pairs.len())
                .unwrap_or(0);
        });
        println!(
            "{{\"what\": \"lighterglue_640x480_top{top_k}\", \"reloc_ms\": {ms:.2}, \"matches\": {n}}}"
        );
    }
    Ok(())
}
