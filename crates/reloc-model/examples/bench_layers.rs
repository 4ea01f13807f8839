//! Where ResNet-34's inference time goes, op by op: the backbone of `bench_compare`'s
//! `resnet34_infer_b16` (evaluation mode, BatchNorm layers not folded, so their cost shows)
//! on 16 random 3x180x240 images, each op timed on its own (the flex backend runs ops
//! eagerly, so an op's call is its work). One JSON line per op kind,
//! `{"what": ..., "ms": ..., "share": ...}` (mean milliseconds per forward pass over ITERS
//! passes after one warm-up; `share` of the sum), then the sum.
//!
//! Run: `cargo run --release -p reloc-model --example bench_layers [-- ITERS]`.

use std::collections::BTreeMap;
use std::time::Instant;

use burn::module::Module;
use burn::tensor::{Device, Distribution, Tensor};
use reloc_model::BackboneConfig;

/// Per-kind sums of milliseconds, in first-seen order.
#[derive(Default)]
struct Profile {
    order: Vec<String>,
    ms: BTreeMap<String, f64>,
    on: bool,
}

impl Profile {
    /// Runs `f`, adding its time to `what` when recording.
    fn time(&mut self, what: String, f: impl FnOnce() -> Tensor<4>) -> Tensor<4> {
        let start = Instant::now();
        let y = f();
        if self.on {
            let ms = start.elapsed().as_secs_f64() * 1e3;
            if !self.ms.contains_key(&what) {
                self.order.push(what.clone());
            }
            *self.ms.entry(what).or_default() += ms;
        }
        y
    }
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let iters: usize = match std::env::args().nth(1) {
        Some(s) => s
            .parse()
            .map_err(|e| format!("ITERS `{s}`: expected a whole number ({e})"))?,
        None => 5,
    };
    let device = Device::flex();
    let backbone = BackboneConfig::resnet(34).build(&device)?.valid();
    let net = backbone.as_resnet().ok_or("ResNet-34 is a ResNet")?;
    let images = Tensor::<4>::random([16, 3, 180, 240], Distribution::Normal(0.0, 1.0), &device);
    let mut p = Profile::default();
    for pass in 0..=iters {
        p.on = pass > 0;
        let im = images.clone();
        let x = p.time("stem conv 7x7/2".into(), || net.conv1.forward(im));
        let x = p.time("batchnorm".into(), || net.bn1.forward(x));
        let x = p.time("relu".into(), || net.relu.forward(x));
        let mut x = p.time("maxpool 3x3/2".into(), || net.maxpool.forward(x));
        let stages = [&net.layer1, &net.layer2, &net.layer3, &net.layer4];
        for (s, stage) in stages.into_iter().enumerate() {
            for (i, block) in stage.iter().enumerate() {
                let strided = i == 0 && s > 0;
                let identity = match &block.downsample {
                    Some(ds) => {
                        let xc = x.clone();
                        let y = p.time(format!("layer{} downsample 1x1/2", s + 1), || {
                            ds.conv.forward(xc)
                        });
                        p.time("batchnorm".into(), || ds.bn.forward(y))
                    }
                    None => x.clone(),
                };
                let conv1 = if strided { "conv 3x3/2" } else { "conv 3x3" };
                let y = p.time(format!("layer{} {conv1}", s + 1), || block.conv1.forward(x));
                let y = p.time("batchnorm".into(), || block.bn1.forward(y));
                let y = p.time("relu".into(), || block.relu.forward(y));
                let y = p.time(format!("layer{} conv 3x3", s + 1), || {
                    block.conv2.forward(y)
                });
                let y = p.time("batchnorm".into(), || block.bn2.forward(y));
                let y = p.time("residual add".into(), || y + identity);
                x = p.time("relu".into(), || block.relu.forward(y));
            }
        }
        let _ = x.into_data(); // [16, 512, 6, 8]
    }
    let total: f64 = p.ms.values().sum::<f64>() / iters as f64;
    for what in &p.order {
        let ms = p.ms.get(what).copied().unwrap_or(0.0) / iters as f64;
        println!(
            "{{\"what\":\"{what}\",\"ms\":{ms:.1},\"share\":{:.3}}}",
            ms / total
        );
    }
    println!("{{\"what\":\"sum\",\"ms\":{total:.1}}}");
    Ok(())
}
