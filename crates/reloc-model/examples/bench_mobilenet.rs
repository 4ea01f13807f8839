//! MobileNetV2 inference speed (flex, eval mode): `cargo run --release -p reloc-model --example
//! bench_mobilenet [iters] [batch] [HxW]` prints ms per batch and images/s, one JSON line last.

use std::time::Instant;

use burn::module::Module;
use burn::tensor::{Device, Distribution, Tensor};
use reloc_model::BackboneConfig;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().collect();
    let iters: usize = args.get(1).and_then(|s| s.parse().ok()).unwrap_or(3);
    let batch: usize = args.get(2).and_then(|s| s.parse().ok()).unwrap_or(16);
    let (h, w) = args
        .get(3)
        .and_then(|s| s.split_once('x'))
        .and_then(|(a, b)| Some((a.parse().ok()?, b.parse().ok()?)))
        .unwrap_or((90usize, 160usize));
    let device = Device::flex();
    let net = BackboneConfig::mobilenet_v2().build(&device)?.valid();
    let x = Tensor::<4>::random([batch, 3, h, w], Distribution::Default, &device);
    let _ = net.features(x.clone()).into_data(); // warm-up
    let t = Instant::now();
    for _ in 0..iters {
        let _ = net.features(x.clone()).into_data();
    }
    let ms = t.elapsed().as_secs_f64() * 1000.0 / iters as f64;
    println!(
        "{{\"bench\":\"mobilenet_v2_infer\",\"backend\":\"burn-flex\",\"batch\":{batch},\"height\":{h},\"width\":{w},\"ms_per_batch\":{ms:.1},\"images_per_s\":{:.1}}}",
        batch as f64 * 1000.0 / ms
    );
    Ok(())
}
