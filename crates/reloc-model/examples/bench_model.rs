//! Times the paper-size model on the flex CPU backend, the Rust side of
//! `bench/pytorch/bench_model.py` (same shapes, same steps):
//!
//! * ResNet-34 inference (`Device::flex()`, eval mode), batch 16 images, 3x180x240;
//! * one training step of the paper model (ResNet-34 + RPR Transformer) on
//!   `Device::flex().autodiff()`: forward of B (query, NN) pairs (2B images through the
//!   backbone in one batch), the paper's L1 loss (β = 3, γ = 0), backward and an Adam update;
//! * the head alone (pre-processing MLP + Transformer + regressors), forward + backward + Adam,
//!   from random 512-d embeddings of B pairs.
//!
//! Run: `cargo run --release -p reloc-model --example bench_model [-- ITERS [PAIRS]]` (ITERS
//! default 3 after one warm-up iteration each, PAIRS default 16). Prints one line per timing and
//! a final JSON line.

use std::time::Instant;

use burn::module::Module;
use burn::optim::{AdamConfig, GradientsParams};
use burn::tensor::{Device, Distribution, Tensor};
use reloc_model::{BackboneConfig, ModelConfig};

fn time_ms(iters: usize, mut f: impl FnMut()) -> f64 {
    f(); // warm-up
    let start = Instant::now();
    for _ in 0..iters {
        f();
    }
    start.elapsed().as_secs_f64() * 1e3 / iters.max(1) as f64
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let mut args = std::env::args().skip(1);
    let iters: usize = args.next().map(|s| s.parse()).transpose()?.unwrap_or(3);
    let pairs: usize = args.next().map(|s| s.parse()).transpose()?.unwrap_or(16);
    let (h, w) = (180, 240);
    let beta = 3f32.exp();

    // ResNet-34 inference, batch 16.
    let device = Device::flex();
    let backbone = BackboneConfig::resnet(34).init(&device)?;
    let images = Tensor::<4>::random([16, 3, h, w], Distribution::Normal(0.0, 1.0), &device);
    let infer_ms = time_ms(iters, || {
        let emb = backbone.forward(images.clone()); // [16, 512]
        let _ = emb.into_data(); // synchronise
    });
    println!(
        "ResNet-34 inference, batch 16, 3x{h}x{w}, flex: {infer_ms:.1} ms ({:.1} img/s)",
        16.0 * 1e3 / infer_ms
    );

    // Training step of the full paper model.
    let device = Device::flex().autodiff();
    let mut model = ModelConfig::paper().init(&device)?;
    println!("paper model parameters: {}", model.num_params());
    let mut optim = AdamConfig::new().init();
    let query = Tensor::<4>::random([pairs, 3, h, w], Distribution::Normal(0.0, 1.0), &device);
    let nn = Tensor::<4>::random([pairs, 3, h, w], Distribution::Normal(0.0, 1.0), &device);
    let t_star = Tensor::<2>::random([pairs, 3], Distribution::Normal(0.0, 1.0), &device);
    let q_star = Tensor::<2>::random([pairs, 4], Distribution::Normal(0.0, 1.0), &device);
    let loss_of = |t: Tensor<2>, q: Tensor<2>| {
        (q - q_star.clone()).abs().sum_dim(1).mean() * beta
            + (t - t_star.clone()).abs().sum_dim(1).mean()
    };
    let step_ms = time_ms(iters, || {
        let (t, q) = model.forward(query.clone(), nn.clone()); // [B, 3], [B, 4]
        let grads = GradientsParams::from_grads(loss_of(t, q).backward(), &model);
        model = optim.step(1e-4, model.clone(), grads);
        if let Some(r) = model.backbone.as_resnet() {
            let _ = r.conv1.weight.val().sum().into_data(); // synchronise
        }
    });
    println!(
        "paper model train step (fwd+bwd+Adam), batch {pairs} pairs ({} images) 3x{h}x{w}, flex+autodiff: {step_ms:.1} ms",
        2 * pairs
    );

    // The head alone.
    let mut head = ModelConfig::paper().head.init(&device)?;
    let mut head_optim = AdamConfig::new().init();
    let eq = Tensor::<2>::random([pairs, 512], Distribution::Normal(0.0, 1.0), &device);
    let en = Tensor::<2>::random([pairs, 512], Distribution::Normal(0.0, 1.0), &device);
    let head_ms = time_ms(iters, || {
        let (t, q) = head.forward(eq.clone(), en.clone());
        let loss = loss_of(t, q);
        let grads = GradientsParams::from_grads(loss.backward(), &head);
        head = head_optim.step(1e-4, head.clone(), grads);
        // flex executes eagerly; reading the updated model's output would add a forward.
    });
    println!("paper head alone (fwd+bwd+Adam), batch {pairs} pairs: {head_ms:.1} ms");
    println!(
        "{{\"framework\":\"burn 0.22.1 flex\",\"iters\":{iters},\"pairs\":{pairs},\"inference_b16_ms\":{infer_ms:.1},\"train_step_ms\":{step_ms:.1},\"head_step_ms\":{head_ms:.1}}}"
    );
    Ok(())
}
