//! Head-only training step of the `cpu` ImageNet model on cached pooled features (what
//! `reloc train` runs per step with a frozen backbone): `cargo run --release -p reloc-model
//! --example bench_head [iters] [pairs]`; one JSON line.

use std::time::Instant;

use burn::optim::{AdamConfig, GradientsParams};
use burn::tensor::{Device, Distribution, Tensor};
use reloc_model::ModelConfig;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().collect();
    let iters: usize = args.get(1).and_then(|s| s.parse().ok()).unwrap_or(20);
    let b: usize = args.get(2).and_then(|s| s.parse().ok()).unwrap_or(16);
    let device = Device::flex().autodiff();
    let mut model = ModelConfig::cpu_imagenet().init(&device)?;
    let mut optim = AdamConfig::new().init();
    let q = Tensor::<4>::random([b, 1280, 3, 5], Distribution::Default, &device);
    let n = Tensor::<4>::random([b, 1280, 3, 5], Distribution::Default, &device);
    let mut fwd = 0.0;
    let mut bwd = 0.0;
    let mut stp = 0.0;
    for _ in 0..iters {
        let t0 = Instant::now();
        let (t, r) = model.forward_pooled(q.clone(), n.clone());
        let loss = t.abs().sum() + r.abs().sum();
        let _ = loss.clone().into_data();
        let t1 = Instant::now();
        let grads = GradientsParams::from_grads(loss.backward(), &model);
        let t2 = Instant::now();
        model = optim.step(1e-3, model, grads);
        let t3 = Instant::now();
        fwd += (t1 - t0).as_secs_f64();
        bwd += (t2 - t1).as_secs_f64();
        stp += (t3 - t2).as_secs_f64();
    }
    let k = 1000.0 / iters as f64;
    println!(
        "{{\"bench\":\"cpu_imagenet_head_step\",\"pairs\":{b},\"forward_ms\":{:.1},\"backward_ms\":{:.1},\"adam_ms\":{:.1}}}",
        fwd * k,
        bwd * k,
        stp * k
    );
    Ok(())
}
