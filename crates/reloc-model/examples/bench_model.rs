//! Times the paper-size model on the flex CPU backend.
//!
//! * ResNet-34 forward (inference, `Device::flex()`), batch 16, 3x180x240;
//! * one training step of the paper model (ResNet-34 + RPR Transformer) on
//!   `Device::flex().autodiff()`: forward of 8 (query, NN) pairs (16 images through the backbone),
//!   the paper's L1 loss, backward and an Adam update.
//!
//! Run: `cargo run --release -p reloc-model --example bench_model [-- ITERS]` (ITERS default 3,
//! after one warm-up iteration each).

use std::time::Instant;

use burn::module::Module;
use burn::optim::{AdamConfig, GradientsParams};
use burn::tensor::{Device, Distribution, Tensor};
use reloc_model::{BackboneConfig, ModelConfig};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let iters: usize = std::env::args()
        .nth(1)
        .map(|s| s.parse())
        .transpose()?
        .unwrap_or(3);
    let (h, w) = (180, 240);

    // ResNet-34 inference, batch 16.
    let device = Device::flex();
    let backbone = BackboneConfig::resnet(34).init(&device)?;
    let images = Tensor::<4>::random([16, 3, h, w], Distribution::Normal(0.0, 1.0), &device);
    let run = |x: Tensor<4>| {
        let emb = backbone.forward(x); // [16, 512]
        let _ = emb.into_data(); // synchronise
    };
    run(images.clone());
    let start = Instant::now();
    for _ in 0..iters {
        run(images.clone());
    }
    let fwd_ms = start.elapsed().as_secs_f64() * 1e3 / iters as f64;
    println!(
        "ResNet-34 forward, batch 16, 3x{h}x{w}, flex: {fwd_ms:.1} ms ({:.1} img/s)",
        16.0 * 1e3 / fwd_ms
    );

    // Training step of the full paper model, batch 8 pairs.
    let device = Device::flex().autodiff();
    let mut model = ModelConfig::paper().init(&device)?;
    println!("paper model parameters: {}", model.num_params());
    let mut optim = AdamConfig::new().init();
    let query = Tensor::<4>::random([8, 3, h, w], Distribution::Normal(0.0, 1.0), &device);
    let nn = Tensor::<4>::random([8, 3, h, w], Distribution::Normal(0.0, 1.0), &device);
    let t_star = Tensor::<2>::random([8, 3], Distribution::Normal(0.0, 1.0), &device);
    let q_star = Tensor::<2>::random([8, 4], Distribution::Normal(0.0, 1.0), &device);
    let mut times = Vec::new();
    for i in 0..=iters {
        let start = Instant::now();
        let (t, q) = model.forward(query.clone(), nn.clone()); // [8, 3], [8, 4]
        let loss = (q - q_star.clone()).abs().sum_dim(1).mean()
            + (t - t_star.clone()).abs().sum_dim(1).mean();
        let grads = GradientsParams::from_grads(loss.backward(), &model);
        model = optim.step(1e-4, model, grads);
        // Synchronise on an updated parameter.
        let _ = model.backbone.conv1.weight.val().sum().into_data();
        if i > 0 {
            times.push(start.elapsed().as_secs_f64() * 1e3);
        }
    }
    let step_ms = times.iter().sum::<f64>() / times.len().max(1) as f64;
    println!(
        "paper model train step (fwd+bwd+Adam), batch 8 pairs (16 images) 3x{h}x{w}, flex+autodiff: {step_ms:.1} ms"
    );
    Ok(())
}
