//! reloc-model tests: torchvision import against PyTorch outputs, shapes of the paper and CPU
//! configs, order sensitivity of the RPR Transformer, GeM, and a tiny training run.
//!
//! One test binary on purpose (each extra binary links burn again).

use std::path::PathBuf;
use std::time::Instant;

use burn::module::Module;
use burn::optim::{AdamConfig, GradientsParams};
use burn::tensor::{Device, Distribution, Tensor, TensorData};
use reloc_model::{
    gem, global_avg_pool, import, l2_normalize, BackboneConfig, GemConfig, HeadConfig,
    MlpHeadConfig, ModelConfig, RprConfig,
};

type TestResult = Result<(), Box<dyn std::error::Error>>;

fn fixture(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("tests")
        .join("fixtures")
        .join(name)
}

fn to_vec<const D: usize>(t: Tensor<D>) -> Vec<f32> {
    t.into_data()
        .convert::<f32>()
        .try_to_vec::<f32>()
        .unwrap_or_default()
}

fn max_abs_diff(a: &[f32], b: &[f32]) -> f32 {
    assert_eq!(a.len(), b.len(), "length mismatch");
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f32::max)
}

/// Reads one f32 tensor of the fixture I/O file: (data, shape).
fn read_io(name: &str) -> Result<(Vec<f32>, Vec<usize>), Box<dyn std::error::Error>> {
    read_io_from("tiny_resnet_io.safetensors", name)
}

/// Reads one f32 tensor of a fixture file: (data, shape).
fn read_io_from(
    file: &str,
    name: &str,
) -> Result<(Vec<f32>, Vec<usize>), Box<dyn std::error::Error>> {
    let bytes = std::fs::read(fixture(file))?;
    let st = safetensors::SafeTensors::deserialize(&bytes)?;
    let view = st.tensor(name)?;
    assert_eq!(view.dtype(), safetensors::Dtype::F32);
    let data = view
        .data()
        .chunks_exact(4)
        .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
        .collect();
    Ok((data, view.shape().to_vec()))
}

fn tensor4(data: Vec<f32>, shape: &[usize], device: &Device) -> Tensor<4> {
    Tensor::from_data(
        TensorData::new(data, [shape[0], shape[1], shape[2], shape[3]]),
        device,
    )
}

/// Tolerance of the PyTorch comparison: |burn - torch| <= 1e-4 + 1e-4 * |torch|
/// (burn in f32 vs. a float64 PyTorch reference of the same f32 weights).
fn assert_close(burn: &[f32], torch: &[f32], what: &str) {
    assert_eq!(burn.len(), torch.len(), "{what}: length");
    let mut worst = 0.0f32;
    for (i, (&b, &t)) in burn.iter().zip(torch).enumerate() {
        let err = (b - t).abs();
        assert!(
            err <= 1e-4 + 1e-4 * t.abs(),
            "{what}[{i}]: burn {b} vs torch {t} (|diff| {err})"
        );
        worst = worst.max(err);
    }
    println!(
        "{what}: max |burn - torch| = {worst:e} over {} values",
        burn.len()
    );
}

fn check_torchvision_fixture(
    config: BackboneConfig,
    weights: &str,
    prefix: &str,
    embedding_dim: usize,
) -> TestResult {
    let device = Device::flex();
    let mut backbone = config.init(&device)?;
    assert_eq!(config.embedding_dim()?, embedding_dim);
    assert_eq!(backbone.embedding_dim(), embedding_dim);

    let (input, in_shape) = read_io("input")?;
    let (want_feat, feat_shape) = read_io(&format!("{prefix}.features"))?;
    let (want_emb, emb_shape) = read_io(&format!("{prefix}.embedding"))?;
    let x = tensor4(input, &in_shape, &device); // [2, 3, 32, 48]

    // Random init must not already match (guards against a vacuous comparison).
    let before = to_vec(backbone.forward(x.clone()));
    assert!(max_abs_diff(&before, &want_emb) > 1e-2);

    let report = import::load_torchvision(&mut backbone, fixture(weights))?;
    assert!(report.ignored.iter().any(|k| k == "fc.weight"));
    assert!(report.ignored.iter().any(|k| k == "fc.bias"));
    assert!(report
        .ignored
        .iter()
        .any(|k| k.ends_with("downsample.1.num_batches_tracked")
            || k.ends_with("downsample.bn.num_batches_tracked")));
    assert!(report
        .applied
        .iter()
        .any(|k| k.contains("downsample.bn.running_var")));

    let features = backbone.features(x.clone()); // [2, C, 1, 2]
    assert_eq!(features.dims().to_vec(), feat_shape);
    let emb = backbone.forward(x.clone()); // [2, C]
    assert_eq!(emb.dims().to_vec(), emb_shape);
    assert_close(
        &to_vec(features),
        &want_feat,
        &format!("{weights} features"),
    );
    assert_close(&to_vec(emb), &want_emb, &format!("{weights} embedding"));

    // The inference network with the (random, non-trivial) BatchNorms folded into the
    // convolutions gives PyTorch's features too.
    let folded = reloc_model::Backbone::Resnet(backbone).fold_batchnorm();
    assert!(folded.is_folded() && folded.as_resnet().is_none());
    assert_eq!(folded.embedding_dim(), embedding_dim);
    assert_close(
        &to_vec(folded.features(x)),
        &want_feat,
        &format!("{weights} features, BatchNorm folded"),
    );
    Ok(())
}

fn tiny_basic() -> BackboneConfig {
    // stem 4, planes 4/8/16/32: tools/make_resnet_fixture.py "tiny_resnet"
    BackboneConfig::resnet(18)
        .with_width(1.0 / 16.0)
        .with_blocks([1, 1, 1, 1])
}

#[test]
fn torchvision_import_safetensors_matches_pytorch() -> TestResult {
    check_torchvision_fixture(tiny_basic(), "tiny_resnet.safetensors", "tiny_resnet", 32)
}

#[test]
fn torchvision_import_pth_matches_pytorch() -> TestResult {
    check_torchvision_fixture(tiny_basic(), "tiny_resnet.pth", "tiny_resnet", 32)
}

#[test]
fn torchvision_import_bottleneck_matches_pytorch() -> TestResult {
    // stem 2, planes 2/4/8/16, expansion 4: "tiny_bottleneck"
    let config = BackboneConfig::resnet(50)
        .with_width(1.0 / 32.0)
        .with_blocks([1, 1, 1, 1]);
    check_torchvision_fixture(config, "tiny_bottleneck.safetensors", "tiny_bottleneck", 64)
}

#[test]
fn torchvision_import_rejects_wrong_topology() -> TestResult {
    let device = Device::flex();
    // Width 1/8 has twice the channels of the fixture: shapes mismatch.
    let mut wide = BackboneConfig::resnet(18)
        .with_width(1.0 / 8.0)
        .with_blocks([1, 1, 1, 1])
        .init(&device)?;
    assert!(import::load_torchvision(&mut wide, fixture("tiny_resnet.safetensors")).is_err());
    // Two blocks per stage: layerN.1.* missing from the file.
    let mut deep = BackboneConfig::resnet(18)
        .with_width(1.0 / 16.0)
        .init(&device)?;
    assert!(import::load_torchvision(&mut deep, fixture("tiny_resnet.pth")).is_err());
    // Bottleneck weights into a BasicBlock net.
    let mut basic = tiny_basic().init(&device)?;
    assert!(import::load_torchvision(&mut basic, fixture("tiny_bottleneck.safetensors")).is_err());
    Ok(())
}

#[test]
fn model_safetensors_roundtrip() -> TestResult {
    let device = Device::flex();
    let config = ModelConfig::cpu();
    let model = config.init(&device)?;
    let dir = std::env::temp_dir().join(format!("reloc-model-rt-{}", std::process::id()));
    std::fs::create_dir_all(&dir)?;
    let path = dir.join("model.safetensors");
    import::save_safetensors(&model, &path)?;
    let mut other = config.init(&device)?;
    import::load_safetensors(&mut other, &path)?;
    let q = Tensor::<4>::random([1, 3, 64, 64], Distribution::Default, &device);
    let n = Tensor::<4>::random([1, 3, 64, 64], Distribution::Default, &device);
    let (t1, q1) = model.forward(q.clone(), n.clone());
    let (t2, q2) = other.forward(q, n);
    assert!(max_abs_diff(&to_vec(t1), &to_vec(t2)) < 1e-6);
    assert!(max_abs_diff(&to_vec(q1), &to_vec(q2)) < 1e-6);
    std::fs::remove_dir_all(&dir)?;
    Ok(())
}

#[test]
fn cpu_config_shapes() -> TestResult {
    let device = Device::flex();
    let model = ModelConfig::cpu().init(&device)?;
    let q = Tensor::<4>::random([2, 3, 64, 64], Distribution::Default, &device);
    let n = Tensor::<4>::random([2, 3, 64, 64], Distribution::Default, &device);
    let (t, r) = model.forward(q.clone(), n);
    assert_eq!(t.dims(), [2, 3]);
    assert_eq!(r.dims(), [2, 4]);
    assert_eq!(model.embed(q.clone()).dims(), [2, 128]);
    let desc = model.descriptor(q.clone());
    assert_eq!(desc.dims(), [2, 128]);
    let norms = to_vec(desc.powf_scalar(2.0).sum_dim(1).sqrt());
    assert!(norms.iter().all(|n| (n - 1.0).abs() < 1e-4), "{norms:?}");
    let (emb, _) = model.embed_and_descriptor(q.clone());
    assert!(max_abs_diff(&to_vec(emb), &to_vec(model.embed(q))) < 1e-6);
    // Non-square input, batch of 1.
    let q = Tensor::<4>::random([1, 3, 45, 60], Distribution::Default, &device);
    let (t, r) = model.forward(q.clone(), q);
    assert_eq!((t.dims(), r.dims()), ([1, 3], [1, 4]));
    Ok(())
}

#[test]
fn mlp_head_shapes() -> TestResult {
    let device = Device::flex();
    let config = ModelConfig {
        head: HeadConfig::Mlp(MlpHeadConfig::cpu()),
        ..ModelConfig::cpu()
    };
    let model = config.init(&device)?;
    let q = Tensor::<4>::random([2, 3, 64, 64], Distribution::Default, &device);
    let n = Tensor::<4>::random([2, 3, 64, 64], Distribution::Default, &device);
    let (t, r) = model.forward(q, n);
    assert_eq!((t.dims(), r.dims()), ([2, 3], [2, 4]));
    assert_eq!(ModelConfig::paper_mlp().backbone.embedding_dim()?, 512);
    Ok(())
}

/// The paper model (ResNet-34 + 6-layer 640-d Transformer) on one tiny batch: a few seconds.
#[test]
fn paper_config_shapes() -> TestResult {
    let device = Device::flex();
    let start = Instant::now();
    let config = ModelConfig::paper();
    assert_eq!(config.backbone.embedding_dim()?, 512);
    let model = config.init(&device)?;
    let q = Tensor::<4>::random([2, 3, 64, 64], Distribution::Default, &device);
    let n = Tensor::<4>::random([2, 3, 64, 64], Distribution::Default, &device);
    let (t, r) = model.forward(q, n);
    assert_eq!((t.dims(), r.dims()), ([2, 3], [2, 4]));
    assert!(to_vec(t).iter().all(|v| v.is_finite()));
    println!(
        "paper model: {} parameters, init + forward {:.2?}",
        model.num_params(),
        start.elapsed()
    );
    Ok(())
}

#[test]
fn resnet_depths_and_widths() -> TestResult {
    let device = Device::flex();
    for (depth, width, dim) in [(18, 0.25, 128), (34, 0.125, 64), (50, 0.125, 256)] {
        let config = BackboneConfig::resnet(depth).with_width(width);
        assert_eq!(config.embedding_dim()?, dim);
        let backbone = config.init(&device)?;
        let x = Tensor::<4>::random([1, 3, 64, 64], Distribution::Default, &device);
        assert_eq!(backbone.features(x.clone()).dims(), [1, dim, 2, 2]);
        assert_eq!(backbone.forward(x).dims(), [1, dim]);
    }
    assert_eq!(BackboneConfig::resnet(50).embedding_dim()?, 2048);
    assert_eq!(BackboneConfig::resnet(34).embedding_dim()?, 512);
    assert_eq!(BackboneConfig::cpu().stage_planes(), [16, 32, 64, 128]);
    assert!(BackboneConfig::resnet(101).init(&device).is_err());
    let bad_heads = RprConfig {
        heads: 7,
        ..RprConfig::cpu()
    };
    assert!(bad_heads.init(&device).is_err());
    let mismatch = ModelConfig {
        backbone: BackboneConfig::resnet(18),
        ..ModelConfig::cpu()
    };
    assert!(mismatch.init(&device).is_err());
    Ok(())
}

#[test]
fn configs_roundtrip_serde() -> TestResult {
    for config in [
        ModelConfig::paper(),
        ModelConfig::cpu(),
        ModelConfig::paper_mlp(),
    ] {
        let json = serde_json::to_string(&config)?;
        let back: ModelConfig = serde_json::from_str(&json)?;
        assert_eq!(back, config);
    }
    let minimal: BackboneConfig = serde_json::from_str(r#"{"depth": 34}"#)?;
    assert_eq!(minimal, BackboneConfig::resnet(34));
    Ok(())
}

#[test]
fn transformer_output_depends_on_pair_order() -> TestResult {
    let device = Device::flex(); // inference: dropout off, BatchNorm on running stats
    device.seed(7);
    let head = RprConfig::cpu().init(&device)?;
    let a = Tensor::<2>::random([4, 128], Distribution::Normal(0.0, 1.0), &device);
    let b = Tensor::<2>::random([4, 128], Distribution::Normal(0.0, 1.0), &device);
    let (t_ab, q_ab) = head.forward(a.clone(), b.clone());
    let (t_ba, q_ba) = head.forward(b.clone(), a.clone());
    let (t_ab2, _) = head.forward(a, b);
    // Deterministic in inference mode ...
    assert!(max_abs_diff(&to_vec(t_ab.clone()), &to_vec(t_ab2)) < 1e-6);
    // ... and (query, NN) is not (NN, query).
    let dt = max_abs_diff(&to_vec(t_ab), &to_vec(t_ba));
    let dq = max_abs_diff(&to_vec(q_ab), &to_vec(q_ba));
    assert!(dt > 1e-3 && dq > 1e-3, "swap changed t by {dt}, q by {dq}");
    Ok(())
}

#[test]
fn gem_p1_is_average_pooling() -> TestResult {
    let device = Device::flex();
    // [1, 2, 2, 2]: channel 0 = [[1, 2], [3, 6]], channel 1 = [[0, 4], [4, 8]].
    let x = Tensor::<1>::from_floats([1.0, 2.0, 3.0, 6.0, 0.0, 4.0, 4.0, 8.0], &device)
        .reshape([1, 2, 2, 2]);
    // p = 1: (1+2+3+6)/4 = 3, (eps+4+4+8)/4 ≈ 4 (0 is clamped to eps = 1e-6).
    let fixed = to_vec(gem(x.clone(), 1.0, 1e-6));
    assert!(max_abs_diff(&fixed, &[3.0, 4.0]) < 1e-5, "{fixed:?}");
    let layer = GemConfig {
        p: 1.0,
        learnable: true,
        eps: 1e-6,
    }
    .init(&device);
    let pooled = to_vec(layer.forward(x.clone()));
    assert!(max_abs_diff(&pooled, &[3.0, 4.0]) < 1e-5, "{pooled:?}");
    assert!(max_abs_diff(&pooled, &to_vec(global_avg_pool(x.clone()))) < 1e-5);
    // p = 3 by hand: ((1+8+27+216)/4)^(1/3) = 63^(1/3), ((64+64+512)/4)^(1/3) = 160^(1/3).
    let p3 = to_vec(GemConfig::default().init(&device).forward(x));
    let want = [63f32.cbrt(), 160f32.cbrt()];
    assert!(max_abs_diff(&p3, &want) < 1e-4, "{p3:?} vs {want:?}");
    // L2 normalisation: [3, 4] -> [0.6, 0.8].
    let n = to_vec(l2_normalize(Tensor::<2>::from_floats(
        [[3.0, 4.0]],
        &device,
    )));
    assert!(max_abs_diff(&n, &[0.6, 0.8]) < 1e-6);
    Ok(())
}

/// The CPU-preset Transformer head alone fits 8 fixed random (embedding pair → pose) targets
/// with Adam: the paper's L1 loss falls by more than 10x.
#[test]
fn cpu_head_fits_random_targets() -> TestResult {
    let device = Device::flex().autodiff();
    device.seed(42);
    let mut head = RprConfig::cpu().init(&device)?;
    let query = Tensor::<2>::random([8, 128], Distribution::Normal(0.0, 1.0), &device);
    let nn = Tensor::<2>::random([8, 128], Distribution::Normal(0.0, 1.0), &device);
    let t_star = Tensor::<2>::random([8, 3], Distribution::Normal(0.0, 1.0), &device);
    let q_star = Tensor::<2>::random([8, 4], Distribution::Normal(0.0, 1.0), &device);
    let mut optim = AdamConfig::new().init();
    let start = Instant::now();
    let mut losses = Vec::new();
    for _ in 0..300 {
        let (t, q) = head.forward(query.clone(), nn.clone());
        // L = ||q - q*||_1 + ||t - t*||_1 (beta = gamma = 0), averaged over the batch.
        let loss = (q - q_star.clone()).abs().sum_dim(1).mean()
            + (t - t_star.clone()).abs().sum_dim(1).mean();
        losses.push(to_vec(loss.clone())[0]);
        let grads = GradientsParams::from_grads(loss.backward(), &head);
        head = optim.step(1e-3, head, grads);
    }
    let first = losses[0];
    let last = losses[losses.len() - 10..].iter().sum::<f32>() / 10.0;
    println!(
        "L1 loss {first:.4} -> {last:.4} (mean of last 10) in 300 Adam steps, {:.2?}",
        start.elapsed()
    );
    assert!(last * 10.0 < first, "loss fell only from {first} to {last}");
    Ok(())
}

/// `into_eval_mode_training`: on an autodiff device, BatchNorm uses running statistics (and
/// does not update them) and dropout is off, but gradients still reach the backbone.
#[test]
fn eval_mode_training_keeps_gradients() -> TestResult {
    let device = Device::flex().autodiff();
    let model = ModelConfig::cpu().init(&device)?;
    let q = Tensor::<4>::random([2, 3, 64, 64], Distribution::Default, &device);
    let n = Tensor::<4>::random([2, 3, 64, 64], Distribution::Default, &device);

    // Training mode: batch statistics, dropout on -> two passes differ.
    let (t1, _) = model.forward(q.clone(), n.clone());
    let (t2, _) = model.forward(q.clone(), n.clone());
    assert!(max_abs_diff(&to_vec(t1), &to_vec(t2)) > 1e-6);

    let model = model.into_eval_mode_training();
    let mean_before = to_vec(model.backbone.as_resnet().unwrap().bn1.running_mean.value());
    let (t1, q1) = model.forward(q.clone(), n.clone());
    let (t2, _) = model.forward(q.clone(), n.clone());
    assert!(max_abs_diff(&to_vec(t1.clone()), &to_vec(t2)) < 1e-6);
    assert_eq!(
        to_vec(model.backbone.as_resnet().unwrap().bn1.running_mean.value()),
        mean_before
    );
    // Same outputs as the inference snapshot.
    let (t_valid, _) = model.valid().forward(q.clone().inner(), n.clone().inner());
    assert!(max_abs_diff(&to_vec(t1.clone()), &to_vec(t_valid)) < 1e-5);

    let grads = (t1.sum() + q1.sum()).backward();
    assert!(model
        .backbone
        .as_resnet()
        .unwrap()
        .conv1
        .weight
        .grad(&grads)
        .is_some());
    assert!(model.gem.p.grad(&grads).is_none());
    Ok(())
}

#[test]
fn imagenet_normalisation() {
    let device = Device::flex();
    let x = Tensor::<4>::ones([1, 3, 2, 2], &device).mul_scalar(0.5);
    let y = to_vec(reloc_model::imagenet_normalize(x.clone()));
    let want: Vec<f32> = (0..3)
        .flat_map(|c| [(0.5 - reloc_model::IMAGENET_MEAN[c]) / reloc_model::IMAGENET_STD[c]; 4])
        .collect();
    assert!(max_abs_diff(&y, &want) < 1e-6);
    let back = reloc_model::imagenet_denormalize(reloc_model::imagenet_normalize(x.clone()));
    assert!(max_abs_diff(&to_vec(back), &to_vec(x)) < 1e-6);
}

/// torchvision's MobileNetV2 (width 0.1, random weights and BatchNorm statistics), from the
/// legacy pickle that torchvision's own ImageNet file uses and from safetensors, gives PyTorch's
/// last feature map (`tools/make_mobilenet_fixture.py`).
#[test]
fn mobilenet_import_matches_pytorch() -> TestResult {
    let device = Device::flex();
    let config = BackboneConfig::mobilenet_v2().with_width(0.1);
    assert_eq!(config.embedding_dim()?, 1280);
    let (input, in_shape) = read_io_from("mobilenet_io.safetensors", "input")?;
    let (want, want_shape) = read_io_from("mobilenet_io.safetensors", "tiny.features")?;
    let x = tensor4(input, &in_shape, &device); // [2, 3, 64, 96]
    for file in ["tiny_mobilenet_v2.pth", "tiny_mobilenet_v2.safetensors"] {
        let mut net = config.build(&device)?;
        let before = to_vec(net.features(x.clone()));
        assert!(
            max_abs_diff(&before, &want) > 1e-2,
            "{file}: random init already matches"
        );
        let report = import::load_torchvision_backbone(&mut net, fixture(file))?;
        assert!(
            report.ignored.iter().any(|k| k == "classifier.1.weight"),
            "{file}"
        );
        assert!(
            report
                .ignored
                .iter()
                .any(|k| k.ends_with("num_batches_tracked")),
            "{file}"
        );
        assert!(report
            .applied
            .iter()
            .any(|k| k.contains("blocks.16.project.bn.running_var")));
        let got = net.features(x.clone()); // [2, 1280, 2, 3]
        assert_eq!(got.dims().to_vec(), want_shape, "{file}");
        assert_close(&to_vec(got), &want, file);
        // BatchNorm folded into the convolutions (random statistics): PyTorch's features.
        let folded = net.fold_batchnorm();
        assert!(folded.is_folded() && folded.as_mobilenet().is_none());
        assert_eq!(folded.embedding_dim(), 1280);
        let got = to_vec(folded.features(x.clone()));
        assert_close(&got, &want, &format!("{file}, BatchNorm folded"));
        // A folded network cannot take weights.
        let mut folded = folded;
        let err = import::load_torchvision_backbone(&mut folded, fixture(file))
            .err()
            .map(|e| e.to_string())
            .unwrap_or_default();
        assert!(err.contains("folded") && err.contains(file), "{err}");
    }
    // A ResNet file into a MobileNetV2 is an error naming the keys.
    let mut net = config.build(&device)?;
    let err = import::load_torchvision_backbone(&mut net, fixture("tiny_resnet.pth"))
        .err()
        .ok_or("a ResNet file loaded into a MobileNetV2")?;
    assert!(err.to_string().contains("tiny_resnet.pth"), "{err}");
    assert!(
        err.to_string().contains("not a checkpoint of this network"),
        "{err}"
    );
    Ok(())
}

/// The input `tools/make_mobilenet_fixture.py` calls `pattern`: `[2, 3, 96, 128]`,
/// `x[b,c,h,w] = sin(0.05·h·(c+1) + 0.07·w + b)`.
fn pattern(device: &Device) -> Tensor<4> {
    let mut v = Vec::with_capacity(2 * 3 * 96 * 128);
    for b in 0..2 {
        for c in 0..3 {
            for h in 0..96 {
                for w in 0..128 {
                    v.push(
                        (0.05 * h as f64 * (c + 1) as f64 + 0.07 * w as f64 + b as f64).sin()
                            as f32,
                    );
                }
            }
        }
    }
    Tensor::from_data(TensorData::new(v, [2, 3, 96, 128]), device)
}

/// torchvision's ImageNet MobileNetV2 file itself (`$RELOC_WEIGHTS`, default
/// `../shared/weights`): loaded here, its pooled features of a fixed input equal PyTorch's
/// within 1e-4 + 1e-3·|torch| (17 blocks of f32 vs a float64 reference), as loaded and with its
/// BatchNorms folded into the convolutions. Skips with a message when the file is absent.
#[test]
fn mobilenet_imagenet_file_matches_pytorch() -> TestResult {
    let Some(path) = reloc_testdata::weights(
        "mobilenet_v2-b0353104.pth",
        "mobilenet_imagenet_file_matches_pytorch",
    ) else {
        return Ok(());
    };
    assert_eq!(
        reloc_model::weights::verify("mobilenet_v2", &path)?,
        "b03531047ffacf1e2488318dcd2aba1126cde36e3bfe1aa5cb07700aeeee9889"
    );
    let device = Device::flex();
    let mut net = BackboneConfig::mobilenet_v2().build(&device)?;
    let report = import::load_torchvision_backbone(&mut net, &path)?;
    assert_eq!(report.applied.len(), 312 - 52); // 314 tensors - classifier (2) - 52 num_batches_tracked
    let net = net.valid();
    let (want, shape) = read_io_from("mobilenet_io.safetensors", "imagenet.pooled")?;
    assert_eq!(shape, vec![2, 1280]);
    // As trained (BatchNorm layers), then as `reloc localize` runs it (BatchNorm folded).
    for (what, net) in [
        ("", net.clone()),
        (", BatchNorm folded", net.fold_batchnorm()),
    ] {
        let got = to_vec(net.forward(pattern(&device))); // [2, 1280]
        let mut worst = 0.0f32;
        for (i, (&b, &t)) in got.iter().zip(&want).enumerate() {
            let err = (b - t).abs();
            assert!(
                err <= 1e-4 + 1e-3 * t.abs(),
                "pooled[{i}]{what}: burn {b} vs torch {t}"
            );
            worst = worst.max(err);
        }
        println!(
            "ImageNet MobileNetV2{what}: max |burn - torch| = {worst:e} over {} values",
            got.len()
        );
    }
    Ok(())
}

/// The CPU ImageNet model: spatial tokens (3x5 grid of 128-d tokens per image) into the
/// Transformer; the output depends on which image is the query.
#[test]
fn spatial_token_model_shapes_and_order() -> TestResult {
    let device = Device::flex();
    let config = ModelConfig::cpu_imagenet();
    assert_eq!(config.tokens_per_image(), 15);
    let model = config.init(&device)?;
    let q = Tensor::<4>::random([2, 3, 90, 160], Distribution::Default, &device);
    let n = Tensor::<4>::random([2, 3, 90, 160], Distribution::Default, &device);
    let (t, r) = model.forward(q.clone(), n.clone());
    assert_eq!((t.dims(), r.dims()), ([2, 3], [2, 4]));
    let (t2, _) = model.forward(n, q.clone());
    assert!(max_abs_diff(&to_vec(t), &to_vec(t2)) > 1e-6);
    assert_eq!(model.embed(q).dims(), [2, 15 * 128]);
    // A head sized for another token count is refused.
    let mut bad = ModelConfig::cpu_imagenet();
    bad.tokens = Some(reloc_model::TokenConfig {
        channels: 128,
        grid: [2, 2],
    });
    assert!(bad.init(&device).is_err());
    Ok(())
}

/// The correlation head: the image path equals the cached-feature path (`pool_for_head` then
/// `forward_pooled`) within 1e-5, the output depends on which image is the query, gradients
/// reach the projection, and tokens beside a correlation head are refused.
#[test]
fn correlation_model_paths_agree_and_train() -> TestResult {
    let device = Device::flex().autodiff();
    let mut config = ModelConfig::cpu_correlation();
    config.backbone = config.backbone.with_width(0.1);
    if let reloc_model::HeadConfig::Correlation(c) = &mut config.head {
        c.embed_dim = config.backbone.embedding_dim()?;
        c.grid = [2, 3];
        c.dropout = 0.0;
    }
    let model = config.init(&device)?;
    let q = Tensor::<4>::random([2, 3, 64, 96], Distribution::Default, &device);
    let n = Tensor::<4>::random([2, 3, 64, 96], Distribution::Default, &device);
    let (t, r) = model.forward(q.clone(), n.clone());
    assert_eq!((t.dims(), r.dims()), ([2, 3], [2, 4]));
    // One backbone pass over both, as `forward` does (training-mode BatchNorm sees the batch).
    let both = Tensor::cat(vec![q.clone(), n.clone()], 0); // [4, 3, 64, 96]
    let pooled = model.pool_for_head(model.backbone.features(both)); // [4, C, 2, 3]
    assert_eq!(pooled.dims()[2..], [2, 3]);
    let (pooled_q, pooled_n) = (pooled.clone().narrow(0, 0, 2), pooled.narrow(0, 2, 2));
    let (t2, r2) = model.forward_pooled(pooled_q, pooled_n);
    assert!(max_abs_diff(&to_vec(t.clone()), &to_vec(t2)) < 1e-5);
    assert!(max_abs_diff(&to_vec(r.clone()), &to_vec(r2)) < 1e-5);
    let (t3, _) = model.forward(n, q);
    assert!(max_abs_diff(&to_vec(t.clone()), &to_vec(t3)) > 1e-6);
    let loss = t.abs().sum() + r.abs().sum();
    let grads = GradientsParams::from_grads(loss.backward(), &model);
    let reloc_model::PoseHead::Correlation(h) = &model.head else {
        panic!("cpu_correlation has a correlation head");
    };
    assert!(grads.get::<4>(h.projection.weight.id).is_some());
    let mut bad = ModelConfig::cpu_correlation();
    bad.tokens = Some(reloc_model::TokenConfig {
        channels: 128,
        grid: [3, 5],
    });
    assert!(bad.init(&Device::flex()).is_err());
    let mut bad = ModelConfig::cpu_correlation();
    if let reloc_model::HeadConfig::Correlation(c) = &mut bad.head {
        c.embed_dim = 512;
    }
    assert!(bad.init(&Device::flex()).is_err());
    Ok(())
}

/// `Freeze::All` on an autodiff device: the backbone gets no gradients and keeps its BatchNorm
/// statistics through a training forward, while the head trains.
#[test]
fn frozen_backbone_gets_no_gradients() -> TestResult {
    use reloc_model::Freeze;
    let device = Device::flex().autodiff();
    let mut config = ModelConfig::cpu_imagenet();
    config.backbone = config.backbone.with_width(0.1);
    let mut model = config.init(&device)?;
    model.backbone = model.backbone.apply_freeze(Freeze::All);
    let stats_before = to_vec(
        model
            .backbone
            .as_mobilenet()
            .unwrap()
            .stem
            .bn
            .running_mean
            .value(),
    );
    let q = Tensor::<4>::random([2, 3, 64, 96], Distribution::Default, &device);
    let n = Tensor::<4>::random([2, 3, 64, 96], Distribution::Default, &device);
    let (t, r) = model.forward(q, n);
    let loss = t.abs().sum() + r.abs().sum();
    let grads = GradientsParams::from_grads(loss.backward(), &model);
    let m = model.backbone.as_mobilenet().unwrap();
    assert!(grads.get::<4>(m.stem.conv.weight.id).is_none());
    assert!(grads
        .get::<4>(m.blocks[16].project.conv.weight.id)
        .is_none());
    let reloc_model::PoseHead::Transformer(h) = &model.head else {
        panic!("the cpu_imagenet head is a Transformer");
    };
    let head_w = h.translation.linear2.weight.id;
    assert!(grads.get::<2>(head_w).is_some());
    assert_eq!(to_vec(m.stem.bn.running_mean.value()), stats_before);
    assert_eq!(Freeze::parse("all"), Some(Freeze::All));
    assert_eq!(Freeze::parse("3"), Some(Freeze::Stages(3)));
    assert_eq!(Freeze::parse("0"), Some(Freeze::None));
    assert_eq!(Freeze::parse("x"), None);
    Ok(())
}

/// The flex backend's convolution kernels (reloc's patch in `vendor/burn-flex`: im2col on
/// NCHW + GEMM for the forward and for the weight gradient) against a plain f64 convolution
/// written out here, on every path the patch touches: 3x3, 7x7 stride 2, 1x1 stride 2,
/// dilation, groups, a rectangular kernel with per-axis stride and padding, asymmetric
/// padding, a 3-channel input (burn's small-channel forward, the patched weight gradient),
/// more output pixels than one 512-pixel tile, a batch of one, the 1x1 stride-1 GEMM and
/// depthwise paths, and a small-channel output large enough for the parallel bias pass (the
/// bias is written before the GEMMs accumulate onto it). Forward output, and the
/// gradients of input, weight and bias for the loss `Σ y·r` (r fixed random weights), each
/// within 1e-4 of the reference relative to its largest magnitude (f32 against f64).
/// The flex backend's f32 `exp` (vendor/burn-flex, `ops::unary::exp_f32`: a polynomial that
/// vectorises, not a libm call per element) against f64's `exp`: within 2.5e-7 relative on the
/// whole normal range (a sweep of 480,000 values, in place and on a transposed view), exactly 1
/// at 0, subnormal results as the true ones round, 0 below and +inf above the f32 range, NaN
/// kept; and a softmax over the last axis still sums to 1.
mod exp_kernel {
    use burn::tensor::{Device, Tensor, TensorData};

    #[test]
    fn exp_matches_f64_and_keeps_the_edges() {
        let device = Device::flex();
        let xs: Vec<f32> = (0..480_000).map(|i| -87.0 + i as f32 * 0.000_365).collect();
        let t = Tensor::<2>::from_data(TensorData::new(xs.clone(), [600, 800]), &device);
        for got in [t.clone().exp(), t.transpose().exp().transpose()] {
            let got = got.into_data().try_to_vec::<f32>().unwrap();
            let worst = xs
                .iter()
                .zip(&got)
                .map(|(&x, &g)| {
                    let want = f64::from(x).exp();
                    (f64::from(g) - want).abs() / want
                })
                .fold(0.0f64, f64::max);
            assert!(worst < 2.5e-7, "worst relative error {worst:e}");
        }
        let edges = [
            0.0f32,
            -0.0,
            -95.0,
            -103.0,
            -104.5,
            f32::NEG_INFINITY,
            88.8,
            f32::INFINITY,
            f32::NAN,
        ];
        let got = Tensor::<1>::from_data(TensorData::new(edges.to_vec(), [edges.len()]), &device)
            .exp()
            .into_data()
            .try_to_vec::<f32>()
            .unwrap();
        assert_eq!(got[0], 1.0);
        assert_eq!(got[1], 1.0);
        for (k, x) in [(2, -95.0f64), (3, -103.0)] {
            let want = x.exp();
            assert!(
                got[k] > 0.0
                    && (f64::from(got[k]) - want).abs() <= 2.0 * f64::from(f32::from_bits(1)),
                "{x}: {}",
                got[k]
            );
        }
        assert_eq!(&got[4..8], &[0.0, 0.0, f32::INFINITY, f32::INFINITY]);
        assert!(got[8].is_nan());
        let logits =
            Tensor::<2>::from_data(TensorData::new(xs[..4000].to_vec(), [4, 1000]), &device) * 0.1;
        let sums = burn::tensor::activation::softmax(logits, 1)
            .sum_dim(1)
            .into_data()
            .try_to_vec::<f32>()
            .unwrap();
        assert!(sums.iter().all(|s| (s - 1.0).abs() < 1e-5), "{sums:?}");
    }
}

mod conv_kernels {
    use burn::tensor::ops::ConvOptions;
    use burn::tensor::{Device, Distribution, Tensor};

    #[derive(Clone, Copy, Debug)]
    struct Case {
        batch: usize,
        c_in: usize,
        c_out: usize,
        hw: [usize; 2],
        kernel: [usize; 2],
        stride: [usize; 2],
        pad_begin: [usize; 2],
        pad_end: [usize; 2],
        dilation: [usize; 2],
        groups: usize,
    }

    struct Reference {
        y: Vec<f64>,
        dx: Vec<f64>,
        dw: Vec<f64>,
        db: Vec<f64>,
        out_hw: [usize; 2],
    }

    fn out_hw(c: &Case) -> [usize; 2] {
        [0, 1].map(|i| {
            (c.hw[i] + c.pad_begin[i] + c.pad_end[i] - c.dilation[i] * (c.kernel[i] - 1) - 1)
                / c.stride[i]
                + 1
        })
    }

    /// Calls `f(y_index, x_index, w_index)` for every output element and every kernel tap
    /// that falls inside the input (the padding contributes nothing).
    fn for_each_tap(c: &Case, mut f: impl FnMut(usize, usize, usize)) {
        let [h, wd] = c.hw;
        let [oh_n, ow_n] = out_hw(c);
        let cpg = c.c_in / c.groups;
        let opg = c.c_out / c.groups;
        let inside = |o: usize, k: usize, i: usize, n: usize| {
            let v = (o * c.stride[i] + k * c.dilation[i]) as isize - c.pad_begin[i] as isize;
            (v >= 0 && v < n as isize).then_some(v as usize)
        };
        for b in 0..c.batch {
            for o in 0..c.c_out {
                let ci0 = (o / opg) * cpg;
                for oh in 0..oh_n {
                    for ow in 0..ow_n {
                        let yi = ((b * c.c_out + o) * oh_n + oh) * ow_n + ow;
                        for cl in 0..cpg {
                            for kh in 0..c.kernel[0] {
                                let Some(ih) = inside(oh, kh, 0, h) else {
                                    continue;
                                };
                                for kw in 0..c.kernel[1] {
                                    let Some(iw) = inside(ow, kw, 1, wd) else {
                                        continue;
                                    };
                                    let xi = ((b * c.c_in + ci0 + cl) * h + ih) * wd + iw;
                                    let wi = ((o * cpg + cl) * c.kernel[0] + kh) * c.kernel[1] + kw;
                                    f(yi, xi, wi);
                                }
                            }
                        }
                    }
                }
            }
        }
    }

    /// The convolution and its gradients for the loss `Σ y·r`, in f64.
    fn reference(c: &Case, x: &[f64], w: &[f64], bias: &[f64], r: &[f64]) -> Reference {
        let [oh_n, ow_n] = out_hw(c);
        let plane = oh_n * ow_n;
        let mut y: Vec<f64> = (0..c.batch * c.c_out * plane)
            .map(|yi| bias[(yi / plane) % c.c_out])
            .collect();
        let mut dx = vec![0.0; x.len()];
        let mut dw = vec![0.0; w.len()];
        for_each_tap(c, |yi, xi, wi| {
            y[yi] += w[wi] * x[xi];
            dw[wi] += r[yi] * x[xi];
            dx[xi] += r[yi] * w[wi];
        });
        let mut db = vec![0.0; c.c_out];
        for (yi, ry) in r.iter().enumerate() {
            db[(yi / plane) % c.c_out] += ry;
        }
        Reference {
            y,
            dx,
            dw,
            db,
            out_hw: [oh_n, ow_n],
        }
    }

    fn values<const D: usize>(t: Tensor<D>) -> Vec<f64> {
        t.into_data()
            .convert::<f32>()
            .try_to_vec::<f32>()
            .unwrap_or_default()
            .into_iter()
            .map(f64::from)
            .collect()
    }

    /// Largest |a - b| over the largest |b| (1 when b is all zero).
    fn rel_err(a: &[f64], b: &[f64]) -> f64 {
        assert_eq!(a.len(), b.len());
        let scale = b.iter().fold(0.0f64, |m, v| m.max(v.abs())).max(1.0);
        a.iter()
            .zip(b)
            .fold(0.0f64, |m, (x, y)| m.max((x - y).abs()))
            / scale
    }

    fn check(c: Case) {
        let device = Device::flex().autodiff();
        let x = Tensor::<4>::random(
            [c.batch, c.c_in, c.hw[0], c.hw[1]],
            Distribution::Normal(0.0, 1.0),
            &device,
        );
        let w = Tensor::<4>::random(
            [c.c_out, c.c_in / c.groups, c.kernel[0], c.kernel[1]],
            Distribution::Normal(0.0, 0.5),
            &device,
        );
        let bias = Tensor::<1>::random([c.c_out], Distribution::Normal(0.0, 1.0), &device);
        let (xv, wv, bv) = (values(x.clone()), values(w.clone()), values(bias.clone()));
        let padding = [0, 1].map(|i| (c.pad_begin[i], c.pad_end[i]));
        let opts = ConvOptions::new_with_padding(c.stride, padding, c.dilation, c.groups);
        let (x, w, bias) = (x.require_grad(), w.require_grad(), bias.require_grad());
        let y = burn::tensor::module::conv2d(x.clone(), w.clone(), Some(bias.clone()), opts);
        let r = Tensor::<4>::random(y.dims(), Distribution::Normal(0.0, 1.0), &device);
        let rv = values(r.clone());
        let grads = (y.clone() * r).sum().backward();
        let want = reference(&c, &xv, &wv, &bv, &rv);
        assert_eq!(y.dims()[2..], want.out_hw, "{c:?}: output size");
        let got = [
            ("y", values(y)),
            ("dx", x.grad(&grads).map(values).unwrap_or_default()),
            ("dw", w.grad(&grads).map(values).unwrap_or_default()),
            ("db", bias.grad(&grads).map(values).unwrap_or_default()),
        ];
        for ((name, got), want) in got.iter().zip([&want.y, &want.dx, &want.dw, &want.db]) {
            let err = rel_err(got, want);
            assert!(
                err < 1e-4,
                "{c:?}: {name} off by {err:.2e} of its largest magnitude"
            );
        }
    }

    /// The patched one-pass inference BatchNorm against `(x - μ) / sqrt(σ² + ε) · γ + β` in
    /// f64: a plain input, a shared one (the input must stay unchanged), a transposed view,
    /// and a 2-D `[B, C]` input; within 1e-5 of the largest magnitude.
    #[test]
    fn inference_batch_norm_matches_its_formula() {
        let device = Device::flex();
        let c = 5;
        let vec_of = |t: Tensor<1>| values(t);
        let gamma = Tensor::<1>::random([c], Distribution::Normal(1.0, 0.5), &device);
        let beta = Tensor::<1>::random([c], Distribution::Normal(0.0, 1.0), &device);
        let mean = Tensor::<1>::random([c], Distribution::Normal(0.0, 1.0), &device);
        let var = Tensor::<1>::random([c], Distribution::Uniform(0.1, 2.0), &device);
        let (g, b, m, v) = (
            vec_of(gamma.clone()),
            vec_of(beta.clone()),
            vec_of(mean.clone()),
            vec_of(var.clone()),
        );
        let eps = 1e-5;
        let expect = |xv: &[f64], channel_of: &dyn Fn(usize) -> usize| -> Vec<f64> {
            xv.iter()
                .enumerate()
                .map(|(i, x)| {
                    let k = channel_of(i);
                    (x - m[k]) / (v[k] + eps).sqrt() * g[k] + b[k]
                })
                .collect()
        };
        let bn = |x: Tensor<4>| {
            burn::tensor::module::batch_norm(
                x,
                gamma.clone(),
                beta.clone(),
                mean.clone(),
                var.clone(),
                eps,
            )
        };
        // [2, 5, 3, 7], plain and shared.
        let x = Tensor::<4>::random([2, c, 3, 7], Distribution::Normal(0.0, 2.0), &device);
        let xv = values(x.clone());
        let want = expect(&xv, &|i| (i / 21) % c);
        let kept = x.clone();
        assert!(rel_err(&values(bn(x)), &want) < 1e-5);
        assert_eq!(values(kept), xv, "a shared input must stay unchanged");
        // A transposed view: [2, 3, 5, 7] swapped to [2, 5, 3, 7].
        let xt = Tensor::<4>::random([2, 3, c, 7], Distribution::Normal(0.0, 2.0), &device);
        let swapped = xt.swap_dims(1, 2);
        let sv = values(swapped.clone());
        assert!(rel_err(&values(bn(swapped)), &expect(&sv, &|i| (i / 21) % c)) < 1e-5);
        // [B, C] (BatchNorm1d on embeddings).
        let x2 = Tensor::<2>::random([4, c], Distribution::Normal(0.0, 2.0), &device);
        let x2v = values(x2.clone());
        let y2 = burn::tensor::module::batch_norm(
            x2,
            gamma.clone(),
            beta.clone(),
            mean.clone(),
            var.clone(),
            eps,
        );
        assert!(rel_err(&values(y2), &expect(&x2v, &|i| i % c)) < 1e-5);
    }

    /// The patched training BatchNorm (batch statistics, output, and the gradients of input,
    /// γ and β for the loss `Σ y·r`) against the formulas in f64: a hand-worked channel, planes
    /// that are not a multiple of the kernels' eight lanes, a batch of one, a channel whose
    /// mean is 10⁴ times its spread (the variance must be of deviations), a transposed view and
    /// a 2-D `[B, C]` input (one value per plane); within 1e-5 of each tensor's largest
    /// magnitude, the statistics within 1e-5 relative.
    #[test]
    fn training_batch_norm_and_its_gradients_match_an_f64_reference() {
        let device = Device::flex().autodiff();
        let eps = 1e-5;
        // Hand-worked: one channel holding 1 and 3 (B = 2): μ = 2, σ² = 1, γ = 2, β = 1,
        // ε = 0, so y = (x − 2)·2 + 1 = [−1, 3].
        let x = Tensor::<2>::from_floats([[1.0], [3.0]], &device);
        let out = burn::tensor::module::batch_norm_train(
            x,
            Tensor::from_floats([2.0], &device),
            Tensor::from_floats([1.0], &device),
            0.0,
        );
        assert_eq!(values(out.output), [-1.0, 3.0]);
        assert_eq!(values(out.mean), [2.0]);
        assert_eq!(values(out.variance), [1.0]);

        let check = |x: Tensor<4>, what: &str| {
            let [b, c, h, w] = x.dims();
            let xv = values(x.clone());
            let plane = h * w;
            let channel_of = |i: usize| (i / plane) % c;
            let gamma = Tensor::<1>::random([c], Distribution::Normal(1.0, 0.5), &device);
            let beta = Tensor::<1>::random([c], Distribution::Normal(0.0, 1.0), &device);
            let (g, be) = (values(gamma.clone()), values(beta.clone()));
            let (x, gamma, beta) = (x.require_grad(), gamma.require_grad(), beta.require_grad());
            let out =
                burn::tensor::module::batch_norm_train(x.clone(), gamma.clone(), beta.clone(), eps);
            let r = Tensor::<4>::random([b, c, h, w], Distribution::Normal(0.0, 1.0), &device);
            let rv = values(r.clone());
            let grads = (out.output.clone() * r).sum().backward();
            // The reference, per channel.
            let n = (b * plane) as f64;
            let mut mean = vec![0.0; c];
            for (i, v) in xv.iter().enumerate() {
                mean[channel_of(i)] += v / n;
            }
            let mut var = vec![0.0; c];
            for (i, v) in xv.iter().enumerate() {
                var[channel_of(i)] += (v - mean[channel_of(i)]).powi(2) / n;
            }
            let sd: Vec<f64> = var.iter().map(|v| (v + eps).sqrt()).collect();
            let xhat: Vec<f64> = xv
                .iter()
                .enumerate()
                .map(|(i, v)| (v - mean[channel_of(i)]) / sd[channel_of(i)])
                .collect();
            let y: Vec<f64> = xhat
                .iter()
                .enumerate()
                .map(|(i, v)| v * g[channel_of(i)] + be[channel_of(i)])
                .collect();
            let (mut db, mut dg) = (vec![0.0; c], vec![0.0; c]);
            for i in 0..xv.len() {
                db[channel_of(i)] += rv[i];
                dg[channel_of(i)] += rv[i] * xhat[i];
            }
            let dx: Vec<f64> = (0..xv.len())
                .map(|i| {
                    let k = channel_of(i);
                    g[k] / sd[k] * (rv[i] - db[k] / n - xhat[i] * dg[k] / n)
                })
                .collect();
            let stat_err = |got: Vec<f64>, want: &[f64]| {
                got.iter().zip(want).fold(0.0f64, |m, (a, b)| {
                    m.max((a - b).abs() / b.abs().max(1e-12))
                })
            };
            let mean_err = stat_err(values(out.mean), &mean);
            let var_err = stat_err(values(out.variance), &var);
            assert!(mean_err < 1e-5, "{what}: mean off by {mean_err:.2e}");
            assert!(var_err < 1e-5, "{what}: variance off by {var_err:.2e}");
            let got = [
                ("y", values(out.output)),
                ("dx", x.grad(&grads).map(values).unwrap_or_default()),
                ("dgamma", gamma.grad(&grads).map(values).unwrap_or_default()),
                ("dbeta", beta.grad(&grads).map(values).unwrap_or_default()),
            ];
            for ((name, got), want) in got.iter().zip([&y, &dx, &dg, &db]) {
                let err = rel_err(got, want);
                assert!(
                    err < 1e-5,
                    "{what}: {name} off by {err:.2e} of its largest magnitude"
                );
            }
        };
        let normal =
            |shape: [usize; 4]| Tensor::<4>::random(shape, Distribution::Normal(0.0, 2.0), &device);
        check(normal([3, 5, 7, 9]).add_scalar(0.5), "[3, 5, 7, 9]");
        check(normal([1, 4, 6, 10]), "a batch of one");
        check(
            normal([2, 3, 20, 30]).mul_scalar(1e-4).add_scalar(1.0),
            "mean 10^4 spreads",
        );
        check(
            normal([2, 6, 5, 4]).add_scalar(-1.0).swap_dims(1, 2),
            "a transposed view",
        );
        check(normal([8, 6, 1, 1]), "one value per plane");
        let x2 = Tensor::<2>::random([8, 6], Distribution::Normal(0.0, 2.0), &device);
        let out2 = burn::tensor::module::batch_norm_train(
            x2.clone(),
            Tensor::ones([6], &device),
            Tensor::zeros([6], &device),
            eps,
        );
        let via4 = burn::tensor::module::batch_norm_train(
            x2.reshape([8, 6, 1, 1]),
            Tensor::ones([6], &device),
            Tensor::zeros([6], &device),
            eps,
        );
        assert_eq!(values(out2.output), values(via4.output), "[B, C] input");
    }

    fn base() -> Case {
        Case {
            batch: 3,
            c_in: 8,
            c_out: 6,
            hw: [9, 11],
            kernel: [3, 3],
            stride: [1, 1],
            pad_begin: [1, 1],
            pad_end: [1, 1],
            dilation: [1, 1],
            groups: 1,
        }
    }

    #[test]
    fn conv2d_forward_and_gradients_match_a_plain_f64_convolution() {
        let cases = [
            base(),
            Case {
                stride: [2, 2],
                ..base()
            },
            Case {
                c_in: 5,
                kernel: [7, 7],
                stride: [2, 2],
                pad_begin: [3, 3],
                pad_end: [3, 3],
                hw: [17, 20],
                ..base()
            },
            Case {
                kernel: [1, 1],
                stride: [2, 2],
                pad_begin: [0, 0],
                pad_end: [0, 0],
                ..base()
            },
            Case {
                dilation: [2, 2],
                pad_begin: [2, 2],
                pad_end: [2, 2],
                ..base()
            },
            Case {
                groups: 2,
                ..base()
            },
            Case {
                kernel: [3, 2],
                stride: [2, 1],
                pad_begin: [1, 0],
                pad_end: [1, 0],
                ..base()
            },
            Case {
                pad_begin: [0, 1],
                pad_end: [2, 0],
                ..base()
            },
            Case {
                c_in: 3,
                c_out: 16,
                ..base()
            },
            Case {
                hw: [30, 31],
                c_in: 6,
                ..base()
            },
            Case {
                batch: 1,
                hw: [30, 31],
                ..base()
            },
            Case {
                c_in: 16,
                c_out: 32,
                kernel: [2, 5],
                pad_begin: [0, 2],
                pad_end: [0, 2],
                hw: [4, 40],
                ..base()
            },
            // The 1x1 stride-1 GEMM path (bias written before the GEMM accumulates).
            Case {
                kernel: [1, 1],
                pad_begin: [0, 0],
                pad_end: [0, 0],
                ..base()
            },
            // Depthwise.
            Case {
                c_in: 8,
                c_out: 8,
                groups: 8,
                ..base()
            },
            // The small-channel path with an output large enough for the parallel bias pass.
            Case {
                batch: 2,
                c_in: 3,
                c_out: 16,
                hw: [64, 70],
                ..base()
            },
        ];
        for c in cases {
            check(c);
        }
    }

    /// The patch's direct stride-1 kernels (`burn_flex::ops::conv_direct`), each forced on
    /// for this thread in turn where the CPU has it (AVX2's on AVX-512 machines too, which
    /// default to AVX-512's): forward and, through the stride-1 transposed convolution, the
    /// input gradient. Input channels below, at and across the 32-channel pass (16, 33, 40),
    /// output channels that leave partial 6- and 8-channel blocks (17, 20), 3x3, 5x5, 3x5 and
    /// 2x2 kernels, asymmetric padding, a batch of one (split across the cores by channel),
    /// flat outputs whose last block is 16, 32 and 48 pixels wide (the AVX-512 kernel's three
    /// widths). Each case must take the path twice (forward and input gradient), counted by
    /// the patch.
    #[test]
    fn direct_stride_one_kernel_matches_a_plain_f64_convolution() {
        use burn_flex::ops::conv_direct::{set_direct_conv, DirectChoice, DirectKernel};
        let kernels: Vec<DirectKernel> = [DirectKernel::Avx2, DirectKernel::Avx512]
            .into_iter()
            .filter(|k| {
                let ok = k.supported();
                if !ok {
                    println!("skipped the {k:?} kernel: this CPU lacks its features");
                }
                ok
            })
            .collect();
        let direct = |c_in, c_out, hw, kernel, pad_begin: [usize; 2], pad_end, batch| Case {
            batch,
            c_in,
            c_out,
            hw,
            kernel,
            stride: [1, 1],
            pad_begin,
            pad_end,
            dilation: [1, 1],
            groups: 1,
        };
        let cases = [
            direct(16, 20, [20, 30], [3, 3], [1, 1], [1, 1], 3),
            direct(40, 16, [12, 40], [5, 5], [2, 2], [2, 2], 1),
            direct(33, 17, [14, 44], [3, 5], [1, 2], [1, 2], 2),
            direct(16, 16, [12, 40], [3, 3], [0, 1], [2, 0], 2),
            direct(16, 16, [15, 41], [2, 2], [0, 0], [0, 0], 2),
            direct(24, 20, [10, 30], [3, 3], [1, 1], [1, 1], 2),
        ];
        for &kernel in &kernels {
            set_direct_conv(DirectChoice::Kernel(kernel));
            for &c in &cases {
                let before = burn_flex::ops::conv_direct::direct_conv_calls();
                check(c);
                let calls = burn_flex::ops::conv_direct::direct_conv_calls() - before;
                assert!(
                    calls >= 2,
                    "{kernel:?}, {c:?}: the direct kernel ran {calls} times, not 2"
                );
            }
        }
        set_direct_conv(DirectChoice::Default);
    }
}

/// The GPU path proven without a GPU (issue 13): with `--features wgpu` (on in `cargo test
/// --workspace`, through reloc-cli's dev-dependencies; run with `-- --ignored wgpu`), burn's wgpu backend on
/// whatever adapter wgpu finds — on these machines Mesa's lavapipe, a CPU Vulkan driver
/// (`apt-get install mesa-vulkan-drivers`; `.ci/run` installs it) — must give the CPU
/// backend's numbers: the imported torchvision backbones' features, the head's forward and one
/// Adam step. Correctness runs, not speed. Tolerance: |wgpu - cpu| ≤ 1e-4 + 1e-4 |cpu| (f32 on
/// both, different kernels and summation orders).
#[cfg(feature = "wgpu")]
mod wgpu {
    use super::*;

    fn wgpu() -> Device {
        Device::wgpu(burn::tensor::DeviceKind::DefaultDevice)
    }

    fn assert_same(gpu: &[f32], cpu: &[f32], what: &str) {
        assert_eq!(gpu.len(), cpu.len(), "{what}: length");
        let mut worst = 0.0f32;
        for (&g, &c) in gpu.iter().zip(cpu) {
            let err = (g - c).abs();
            assert!(err <= 1e-4 + 1e-4 * c.abs(), "{what}: wgpu {g} vs cpu {c}");
            worst = worst.max(err);
        }
        println!(
            "{what}: worst |wgpu - cpu| = {worst:.2e} over {} values",
            cpu.len()
        );
    }

    #[test]
    #[ignore = "needs a GPU adapter (Vulkan, Metal, DX12; Mesa's lavapipe will do): cargo test --workspace -- --ignored wgpu"]
    fn imported_backbones_on_wgpu_match_the_cpu() -> TestResult {
        let gpu = wgpu();
        for (config, weights, io, input_name) in [
            (
                tiny_basic(),
                "tiny_resnet.safetensors",
                "tiny_resnet_io.safetensors",
                "input",
            ),
            (
                BackboneConfig::mobilenet_v2().with_width(0.1),
                "tiny_mobilenet_v2.safetensors",
                "mobilenet_io.safetensors",
                "input",
            ),
        ] {
            let (input, shape) = read_io_from(io, input_name)?;
            let mut outs = Vec::new();
            for device in [Device::flex(), gpu.clone()] {
                let mut net = config.build(&device)?;
                import::load_torchvision_backbone(&mut net, fixture(weights))?;
                let x = tensor4(input.clone(), &shape, &device);
                outs.push((to_vec(net.features(x.clone())), to_vec(net.forward(x))));
            }
            assert_same(&outs[1].0, &outs[0].0, &format!("{weights} features"));
            assert_same(&outs[1].1, &outs[0].1, &format!("{weights} embedding"));
        }
        Ok(())
    }

    #[test]
    #[ignore = "needs a GPU adapter (Vulkan, Metal, DX12; Mesa's lavapipe will do): cargo test --workspace -- --ignored wgpu"]
    fn the_head_and_one_adam_step_on_wgpu_match_the_cpu() -> TestResult {
        let cpu = Device::flex().autodiff();
        cpu.seed(7);
        // Dropout off: its masks are drawn by each backend's own generator.
        let head = RprConfig {
            dropout: 0.0,
            ..RprConfig::cpu()
        }
        .init(&cpu)?;
        let make = |shape: [usize; 2]| {
            Tensor::<2>::random(shape, Distribution::Normal(0.0, 1.0), &cpu).into_data()
        };
        let (query, nn, t_star, q_star) =
            (make([4, 128]), make([4, 128]), make([4, 3]), make([4, 4]));
        let mut results = Vec::new();
        for device in [cpu.clone(), wgpu().autodiff()] {
            // The same initial weights on both (made on the CPU, moved).
            let mut head = head.clone().fork(&device);
            let t = |d: &TensorData| Tensor::<2>::from_data(d.clone(), &device);
            let forward = |h: &reloc_model::RprTransformer| {
                let (tr, q) = h.forward(t(&query), t(&nn));
                (tr, q)
            };
            let (tr, q) = forward(&head);
            let before = (to_vec(tr.clone()), to_vec(q.clone()));
            let loss = (q - t(&q_star)).abs().sum_dim(1).mean()
                + (tr - t(&t_star)).abs().sum_dim(1).mean();
            let loss_value = to_vec(loss.clone());
            let grads = GradientsParams::from_grads(loss.backward(), &head);
            let mut optim = AdamConfig::new().init();
            head = optim.step(1e-3, head, grads);
            let (tr, q) = forward(&head);
            results.push((before, loss_value, (to_vec(tr), to_vec(q))));
        }
        let (c, g) = (&results[0], &results[1]);
        // The step moved the answer (the comparison after it is not the one before, again).
        assert!(
            max_abs_diff(&c.0 .0, &c.2 .0) > 1e-5,
            "the Adam step changed nothing"
        );
        assert_same(&g.0 .0, &c.0 .0, "head translation");
        assert_same(&g.0 .1, &c.0 .1, "head quaternion");
        assert_same(&g.1, &c.1, "L1 loss");
        assert_same(&g.2 .0, &c.2 .0, "translation after one Adam step");
        assert_same(&g.2 .1, &c.2 .1, "quaternion after one Adam step");
        Ok(())
    }
}

/// The patched f32 max pools (burn-flex `pool::max_pool2d_f32`, row by row, and
/// `pool::max_pool2d_with_indices_f32`) against a plain f64 reference written from PyTorch's
/// definition, values and indices.
mod max_pool_kernel {
    use burn::tensor::module::{max_pool2d, max_pool2d_with_indices};
    use burn::tensor::ops::MaxPoolOptions;
    use burn::tensor::{Device, Tensor, TensorData};

    /// PyTorch's output size, with ceil mode's rule that the last window must start inside
    /// the input or its leading padding.
    fn out_size(input: usize, k: usize, s: usize, p: usize, d: usize, ceil: bool) -> usize {
        let span = input + 2 * p - d * (k - 1) - 1;
        let mut out = if ceil { span.div_ceil(s) } else { span / s } + 1;
        if ceil && (out - 1) * s >= input + p {
            out -= 1;
        }
        out
    }

    /// `x` is `[planes, h, w]`; every window's maximum over its taps inside the input, NaN
    /// where any of them is NaN, `-inf` where none is inside; and its index in the plane
    /// (`ih·w + iw`): PyTorch's, the first maximum in row-major window order, the last NaN,
    /// -1 for an empty window.
    fn reference(
        x: &[f32],
        [planes, h, w]: [usize; 3],
        k: [usize; 2],
        s: [usize; 2],
        p: [usize; 2],
        d: [usize; 2],
        ceil: bool,
    ) -> (Vec<f64>, Vec<i64>, [usize; 2]) {
        let oh_n = out_size(h, k[0], s[0], p[0], d[0], ceil);
        let ow_n = out_size(w, k[1], s[1], p[1], d[1], ceil);
        let mut out = Vec::new();
        let mut index = Vec::new();
        for pl in 0..planes {
            for oh in 0..oh_n {
                for ow in 0..ow_n {
                    let mut m = f64::NEG_INFINITY;
                    let mut at = -1i64;
                    for a in 0..k[0] {
                        for b in 0..k[1] {
                            let ih = (oh * s[0] + a * d[0]) as isize - p[0] as isize;
                            let iw = (ow * s[1] + b * d[1]) as isize - p[1] as isize;
                            if ih < 0 || iw < 0 || ih >= h as isize || iw >= w as isize {
                                continue;
                            }
                            let v = x[(pl * h + ih as usize) * w + iw as usize] as f64;
                            let here = ih as i64 * w as i64 + iw as i64;
                            if v.is_nan() {
                                (m, at) = (f64::NAN, here);
                            } else if at < 0 || (!m.is_nan() && v > m) {
                                (m, at) = (v, here);
                            }
                        }
                    }
                    out.push(m);
                    index.push(at);
                }
            }
        }
        (out, index, [oh_n, ow_n])
    }

    /// A hand-worked window: 2x2, stride 1 over 1..9 gives the lower-right of each window.
    #[test]
    fn a_two_by_two_window_over_one_to_nine() {
        let device = Device::flex();
        let x = Tensor::<4>::from_data(
            TensorData::new((1..=9).map(|v| v as f32).collect::<Vec<_>>(), [1, 1, 3, 3]),
            &device,
        );
        let y = max_pool2d(x, MaxPoolOptions::new([2, 2]).with_stride([1, 1]));
        assert_eq!(y.dims(), [1, 1, 2, 2]);
        let got = super::to_vec(y);
        assert_eq!(got, vec![5.0, 6.0, 8.0, 9.0]);
    }

    /// Exact equality (a maximum is one of its inputs) over ResNet's stem pool, strides
    /// below and above the kernel, dilation, asymmetric kernels and ceil mode, on values with
    /// NaNs, infinities and ties (many zeros, as after a ReLU).
    #[test]
    fn matches_the_f64_reference_with_nan_ties_and_ceil_mode() {
        let device = Device::flex();
        // (batch, channels, h, w, kernel, stride, padding, dilation, ceil)
        type Case = (
            usize,
            usize,
            usize,
            usize,
            [usize; 2],
            [usize; 2],
            [usize; 2],
            [usize; 2],
            bool,
        );
        let cases: [Case; 7] = [
            (2, 3, 17, 24, [3, 3], [2, 2], [1, 1], [1, 1], false), // the ResNet stem pool
            (1, 2, 9, 11, [2, 2], [2, 2], [0, 0], [1, 1], false),
            (1, 2, 9, 11, [3, 3], [1, 1], [1, 1], [1, 1], false),
            (1, 1, 13, 10, [3, 2], [2, 3], [1, 0], [2, 1], false),
            (2, 1, 10, 10, [3, 3], [2, 2], [1, 1], [1, 1], true),
            (1, 2, 8, 7, [2, 3], [3, 2], [0, 1], [1, 2], true),
            (1, 1, 4, 5, [5, 5], [1, 1], [2, 2], [1, 1], false),
        ];
        let mut state = 12345u64;
        for (batch, ch, h, w, k, s, p, d, ceil) in cases {
            let n = batch * ch * h * w;
            let x: Vec<f32> = (0..n)
                .map(|i| {
                    state = state
                        .wrapping_mul(6364136223846793005)
                        .wrapping_add(1442695040888963407);
                    let u = (state >> 40) as f32 / (1u64 << 24) as f32; // [0, 1)
                    match i % 37 {
                        5 => f32::NAN,
                        11 => f32::NEG_INFINITY,
                        17 => f32::INFINITY,
                        _ if u < 0.4 => 0.0,
                        _ => u * 4.0 - 2.0,
                    }
                })
                .collect();
            let (want, want_at, [oh, ow]) = reference(&x, [batch * ch, h, w], k, s, p, d, ceil);
            let options = MaxPoolOptions::new(k)
                .with_stride(s)
                .with_padding(p)
                .with_dilation(d)
                .with_ceil_mode(ceil);
            let t = Tensor::<4>::from_data(TensorData::new(x, [batch, ch, h, w]), &device);
            let case = format!("{batch}x{ch}x{h}x{w}, k {k:?} s {s:?} p {p:?} d {d:?} ceil {ceil}");
            let check = |y: Tensor<4>, what: &str| {
                assert_eq!(y.dims(), [batch, ch, oh, ow], "{case} {what}");
                let got = super::to_vec(y);
                assert_eq!(got.len(), want.len(), "{case} {what}");
                for (i, (&g, &e)) in got.iter().zip(&want).enumerate() {
                    let same = (g.is_nan() && e.is_nan()) || g as f64 == e;
                    assert!(same, "{case} {what}: output {i} is {g}, expected {e}");
                }
            };
            // Inference (no indices) and training (with indices, the backward's routing).
            check(max_pool2d(t.clone(), options.clone()), "max_pool2d");
            let (y, at) = max_pool2d_with_indices(t, options);
            check(y, "max_pool2d_with_indices");
            let at: Vec<i64> = at
                .into_data()
                .convert::<i64>()
                .try_to_vec()
                .unwrap_or_default();
            assert_eq!(at, want_at, "{case}: indices");
        }
    }
}
