//! The Rust side of `bench/run_all.sh`'s comparisons with PyTorch
//! (`bench/pytorch/bench_compare.py` times the same work): one JSON line per comparison,
//! `{"what": ..., "reloc_ms": ...}`, the median of ITERS timed iterations after one warm-up.
//!
//! * `mobilenet_v2_infer_b16`, `resnet34_infer_b16`: the backbone's last feature map
//!   (evaluation mode, BatchNorm folded into the convolutions as reloc's inference paths run
//!   it) of 16 random 3x180x240 images.
//! * `train_step_finetuned_16_pairs`: one step of the paper model (ResNet-34 + RPR
//!   Transformer) on 16 pairs: both images through the backbone, the L1 loss (β = 3, γ = 0),
//!   backward, Adam.
//! * `train_step_frozen_16_pairs`: the same with the backbone frozen: its embeddings of the 32
//!   images in evaluation mode (folded) without gradients, then the head's forward, backward
//!   and Adam.
//! * `head_step_16_pairs`: the paper head alone (pre-processing MLP, Transformer, regressors)
//!   from random 512-d embeddings of 16 pairs: forward, backward, Adam.
//! * `localize_cpu_preset_16_queries`: whole localisation of 16 query images (3x90x160, the
//!   demo's views) with the `cpu` preset's model (`ModelConfig::cpu_correlation`: the
//!   ImageNet-architecture MobileNetV2 frozen and folded, the correlation head on its 3x5 map): one
//!   backbone pass per query, its GeM descriptor against a map of 1600 descriptors (dot
//!   products, arg max), the NN's cached pooled map gathered, the head on both. Random
//!   weights: speed does not depend on them. Pose composition (a few flops) is left out.
//!
//! Run: `cargo run --release -p reloc-model --example bench_compare [-- ITERS [WHAT,...]]`.
//! `RELOC_AB_VAR=NAME` alternates the iterations between the environment variable `NAME`
//! unset (`reloc_ms`) and set (`reloc_ms_b`), e.g. `BURN_FLEX_NO_DIRECT_CONV`: two code
//! paths timed at the same moments of a noisy machine. `RELOC_BENCH_UNFOLDED` set runs the
//! backbones with their BatchNorm layers (not folded), so `RELOC_AB_VAR=RELOC_BENCH_UNFOLDED`
//! times what folding saves.

#[path = "shared/ab_timing.rs"]
mod ab_timing;

use burn::module::Module;
use burn::optim::{AdamConfig, GradientsParams};
use burn::tensor::{Device, Distribution, Int, Tensor};
use reloc_model::{l2_normalize, BackboneConfig, ModelConfig};

/// Whether to run the backbones unfolded (`RELOC_BENCH_UNFOLDED` set; read at every
/// iteration, for A/B mode).
fn unfolded() -> bool {
    std::env::var_os("RELOC_BENCH_UNFOLDED").is_some()
}

/// The B side's median of the last `median_ms` in A/B mode (see `median_ms`).
static AB_MEDIAN: std::sync::Mutex<Option<f64>> = std::sync::Mutex::new(None);

/// Median milliseconds of `iters` runs of `f` after one warm-up run (and, in A/B mode,
/// `RELOC_AB_VAR`, the B side's median in `AB_MEDIAN` for `report`).
fn median_ms(iters: usize, mut f: impl FnMut()) -> f64 {
    f();
    let (a, b) = ab_timing::ab_medians_ms(iters, f);
    if let Ok(mut slot) = AB_MEDIAN.lock() {
        *slot = b;
    }
    a
}

/// One Adam step (lr 1e-4) of the module in `slot`, moved into the optimiser as the training
/// loop does (not cloned: the update of unshared tensors needs no copies).
fn step_moved<M: burn::module::Module>(
    optim: &mut burn::optim::ModuleOptimizer,
    slot: &mut Option<M>,
    grads: GradientsParams,
) {
    if let Some(m) = slot.take() {
        *slot = Some(optim.step(1e-4, m, grads));
    }
}

/// The optimiser of the steps: reloc's fused Adam, or burn's with `RELOC_BURN_ADAM=1`.
fn adam() -> burn::optim::ModuleOptimizer {
    if std::env::var_os("RELOC_BURN_ADAM").is_some() {
        AdamConfig::new().init()
    } else {
        reloc_model::optim::FusedAdam::module_optimizer()
    }
}

fn report(what: &str, ms: f64, extra: &str) {
    let b = AB_MEDIAN.lock().ok().and_then(|mut s| s.take());
    let b = b
        .map(|b| format!(",\"reloc_ms_b\":{b:.1}"))
        .unwrap_or_default();
    println!("{{\"what\":\"{what}\",\"reloc_ms\":{ms:.1}{b}{extra}}}");
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let mut args = std::env::args().skip(1);
    let iters: usize = match args.next() {
        Some(s) => s
            .parse()
            .map_err(|e| format!("ITERS `{s}`: expected a whole number ({e})"))?,
        None => 5,
    };
    let only: Option<Vec<String>> = args
        .next()
        .map(|s| s.split(',').map(str::to_owned).collect());
    const NAMES: [&str; 6] = [
        "mobilenet_v2_infer_b16",
        "resnet34_infer_b16",
        "train_step_finetuned_16_pairs",
        "train_step_frozen_16_pairs",
        "head_step_16_pairs",
        "localize_cpu_preset_16_queries",
    ];
    if let Some(unknown) = only.iter().flatten().find(|w| !NAMES.contains(&w.as_str())) {
        return Err(format!(
            "unknown comparison `{unknown}`; one of {}",
            NAMES.join(", ")
        )
        .into());
    }
    let wanted = |what: &str| only.as_ref().is_none_or(|o| o.iter().any(|w| w == what));
    let (h, w) = (180, 240);
    let beta = 3f32.exp();
    let device = Device::flex();

    for (what, config) in [
        ("mobilenet_v2_infer_b16", BackboneConfig::mobilenet_v2()),
        ("resnet34_infer_b16", BackboneConfig::resnet(34)),
    ] {
        if !wanted(what) {
            continue;
        }
        let net = config.build(&device)?.valid();
        let folded = net.fold_batchnorm();
        let images = Tensor::<4>::random([16, 3, h, w], Distribution::Normal(0.0, 1.0), &device);
        let ms = median_ms(iters, || {
            let net = if unfolded() { &net } else { &folded };
            let _ = net.features(images.clone()).into_data(); // [16, C, h, w]
        });
        report(what, ms, "");
    }

    let pairs = 16;
    let ad = Device::flex().autodiff();
    let loss_of = |t: Tensor<2>, q: Tensor<2>, t_star: &Tensor<2>, q_star: &Tensor<2>| {
        (q - q_star.clone()).abs().sum_dim(1).mean() * beta
            + (t - t_star.clone()).abs().sum_dim(1).mean()
    };
    let t_star = Tensor::<2>::random([pairs, 3], Distribution::Normal(0.0, 1.0), &ad);
    let q_star = Tensor::<2>::random([pairs, 4], Distribution::Normal(0.0, 1.0), &ad);

    if wanted("train_step_finetuned_16_pairs") {
        let mut slot = Some(ModelConfig::paper().init(&ad)?);
        let mut optim = adam();
        let query = Tensor::<4>::random([pairs, 3, h, w], Distribution::Normal(0.0, 1.0), &ad);
        let nn = Tensor::<4>::random([pairs, 3, h, w], Distribution::Normal(0.0, 1.0), &ad);
        let ms = median_ms(iters, || {
            let Some(model) = &slot else { return };
            let (t, q) = model.forward(query.clone(), nn.clone()); // [B, 3], [B, 4]
            let grads =
                GradientsParams::from_grads(loss_of(t, q, &t_star, &q_star).backward(), model);
            step_moved(&mut optim, &mut slot, grads);
            if let Some(r) = slot.as_ref().and_then(|m| m.backbone.as_resnet()) {
                let _ = r.conv1.weight.val().sum().into_data(); // synchronise
            }
        });
        report("train_step_finetuned_16_pairs", ms, "");
    }

    if wanted("train_step_frozen_16_pairs") {
        let backbone = BackboneConfig::resnet(34).build(&device)?.valid();
        let folded = backbone.fold_batchnorm();
        let mut slot = Some(ModelConfig::paper().head.init(&ad)?);
        let mut optim = adam();
        let images = Tensor::<4>::random(
            [2 * pairs, 3, h, w],
            Distribution::Normal(0.0, 1.0),
            &device,
        );
        let ms = median_ms(iters, || {
            // [2B, 512] from the frozen backbone, onto the autodiff device as data.
            let net = if unfolded() { &backbone } else { &folded };
            let emb = Tensor::<2>::from_data(net.forward(images.clone()).into_data(), &ad);
            let Some(head) = &slot else { return };
            let (t, q) = head.forward(emb.clone().narrow(0, 0, pairs), emb.narrow(0, pairs, pairs));
            let grads =
                GradientsParams::from_grads(loss_of(t, q, &t_star, &q_star).backward(), head);
            step_moved(&mut optim, &mut slot, grads);
        });
        report("train_step_frozen_16_pairs", ms, "");
    }

    if wanted("head_step_16_pairs") {
        let mut slot = Some(ModelConfig::paper().head.init(&ad)?);
        let mut optim = adam();
        let emb = Tensor::<2>::random([2 * pairs, 512], Distribution::Normal(0.0, 1.0), &ad);
        let ms = median_ms(iters, || {
            let Some(head) = &slot else { return };
            let (t, q) = head.forward(
                emb.clone().narrow(0, 0, pairs),
                emb.clone().narrow(0, pairs, pairs),
            );
            let grads =
                GradientsParams::from_grads(loss_of(t, q, &t_star, &q_star).backward(), head);
            step_moved(&mut optim, &mut slot, grads);
        });
        report("head_step_16_pairs", ms, "");
    }

    if wanted("localize_cpu_preset_16_queries") {
        let (qh, qw, map_len, queries) = (90, 160, 1600, 16);
        let unfolded_model = ModelConfig::cpu_correlation().init(&device)?.valid();
        let folded = unfolded_model.fold_batchnorm();
        let c = folded.backbone.embedding_dim();
        let map_desc = l2_normalize(Tensor::<2>::random(
            [map_len, c],
            Distribution::Normal(0.0, 1.0),
            &device,
        )); // [N, C]
        let map_pooled = Tensor::<4>::random([map_len, c, 3, 5], Distribution::Default, &device); // [N, C, 3, 5]
        let images = Tensor::<4>::random(
            [queries, 3, qh, qw],
            Distribution::Normal(0.0, 1.0),
            &device,
        );
        let model = &folded;
        let ms = median_ms(iters, || {
            let model = if unfolded() { &unfolded_model } else { model };
            let features = model.backbone.features(images.clone()); // [Q, C, 3, 5]
            let pooled = model.pool_for_head(features.clone()); // [Q, C, 3, 5]
            let desc = l2_normalize(model.gem.forward(features)); // [Q, C]
            let nn: Tensor<1, Int> = desc
                .matmul(map_desc.clone().transpose())
                .argmax(1)
                .reshape([queries]); // [Q]
            let nn_pooled = map_pooled.clone().select(0, nn); // [Q, C, 3, 5]
            let (t, q) = model.forward_pooled(pooled, nn_pooled); // [Q, 3], [Q, 4]
            let _ = (t.into_data(), q.into_data());
        });
        report(
            "localize_cpu_preset_16_queries",
            ms,
            &format!(",\"images_per_s\":{:.1}", queries as f64 * 1e3 / ms),
        );
    }
    Ok(())
}
