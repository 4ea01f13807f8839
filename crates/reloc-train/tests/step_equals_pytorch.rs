//! One whole training step (backbone, head, paper Eq. 3, Adam) equals PyTorch's: from identical
//! weights and one identical batch, the loss and every updated tensor (parameters and BatchNorm
//! running statistics) match `tools/make_step_fixture.py`'s float64 PyTorch reference. One
//! difference is burn's and is checked as such: BatchNorm's running variance is updated with the
//! biased batch variance (PyTorch: unbiased); burn's Adam epsilon default is 1e-5 (PyTorch 1e-8),
//! so the reference uses 1e-5.

use std::collections::HashMap;

use burn::module::Module;
use burn::optim::GradientsParams;
use burn::tensor::{Device, Tensor, TensorData};
use reloc_model::{BackboneConfig, GemConfig, HeadConfig, ModelConfig, RprConfig};
use reloc_train::loss::pose_loss;

type TestResult = Result<(), Box<dyn std::error::Error>>;

/// Fixture tensors by name: (values, shape).
type Tensors = HashMap<String, (Vec<f32>, Vec<usize>)>;

/// The tiny model of the fixture script (its docstring has the architecture).
fn step_model_config() -> ModelConfig {
    ModelConfig {
        backbone: BackboneConfig::resnet(18)
            .with_width(1.0 / 16.0)
            .with_blocks([1, 1, 1, 1]),
        head: HeadConfig::Transformer(RprConfig {
            embed_dim: 32,
            pre_hidden: 64,
            pos_dim: 8,
            layers: 1,
            heads: 2,
            ff_dim: 48,
            dropout: 0.0,
            head_hidden: 24,
            tokens_per_image: 1,
        }),
        gem: GemConfig::default(),
        embedding_grid: [1, 1],
        tokens: None,
    }
}

fn read_fixture() -> Result<Tensors, Box<dyn std::error::Error>> {
    let path =
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/step.safetensors");
    let bytes = std::fs::read(path)?;
    let st = safetensors::SafeTensors::deserialize(&bytes)?;
    let mut out = HashMap::new();
    for (name, view) in st.tensors() {
        let v: Vec<f32> = view
            .data()
            .chunks_exact(4)
            .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
            .collect();
        out.insert(name, (v, view.shape().to_vec()));
    }
    Ok(out)
}

fn tensor<const D: usize>(t: &(Vec<f32>, Vec<usize>), device: &Device) -> Tensor<D> {
    let shape: [usize; D] = std::array::from_fn(|i| t.1[i]);
    Tensor::from_data(TensorData::new(t.0.clone(), shape), device)
}

/// Writes the fixture's `prefix.*` tensors (prefix stripped) as a safetensors file.
fn write_prefixed(fx: &Tensors, prefix: &str, path: &std::path::Path) -> TestResult {
    let bytes: Vec<(String, Vec<u8>, Vec<usize>)> = fx
        .iter()
        .filter_map(|(k, (v, s))| {
            k.strip_prefix(prefix).map(|name| {
                (
                    name.to_string(),
                    v.iter().flat_map(|x| x.to_le_bytes()).collect(),
                    s.clone(),
                )
            })
        })
        .collect();
    let views: Vec<(String, safetensors::tensor::TensorView)> = bytes
        .iter()
        .map(|(n, b, s)| {
            safetensors::tensor::TensorView::new(safetensors::Dtype::F32, s.clone(), b)
                .map(|v| (n.clone(), v))
        })
        .collect::<Result<_, _>>()?;
    safetensors::serialize_to_file(views, None, path)?;
    Ok(())
}

/// Tolerances: loss within 1e-5 relative (f32 vs a float64 reference); each updated value within
/// 1e-6 + 1e-4·|value| + s·lr, and each tensor's mean |difference| within 1e-6 + 0.02·lr.
/// Adam's first step is lr·g/(|g| + ε), so a gradient error δ moves it by about
/// lr·ε·δ/(|g| + ε)²: `s` is that for δ = `NOISE`, at least 0.25 and at most 2 (the step's
/// whole range), with g the reference's gradient read back from its step. Where a gradient is
/// near ε = 1e-5, float32 rounding of g through the tiny batches' BatchNorm backward is a
/// visible part of the step: PyTorch's own float32 step on this fixture misses the float64
/// gradient by up to 9.6e-6 on the small values of `layer3.0.conv2.weight` (max 5e-4 over the
/// tensor); reloc's by 1.1e-5 on one of them (0.65·lr on its step, the training BatchNorm of
/// the burn-flex patch), 0.11·lr before that patch.
const EPS: f32 = 1e-5;
/// The float32 gradient noise the per-value tolerance allows for (4x PyTorch's own, above).
const NOISE: f32 = 4e-5;

#[test]
fn one_training_step_equals_pytorch() -> TestResult {
    let fx = read_fixture()?;
    let dir = tempfile::tempdir()?;
    let before = dir.path().join("before.safetensors");
    write_prefixed(&fx, "before.", &before)?;
    let device = Device::flex().autodiff();
    let mut model = step_model_config().init(&device)?;
    reloc_model::import::load_safetensors(&mut model, &before)?;
    let get = |k: &str| fx.get(k).ok_or_else(|| format!("fixture has no {k}"));
    let (t, q) = model.forward(
        tensor::<4>(get("query")?, &device),
        tensor::<4>(get("nn")?, &device),
    );
    let (loss, _, _) = pose_loss(
        t,
        q,
        tensor::<2>(get("t_star")?, &device),
        tensor::<2>(get("q_star")?, &device),
        tensor::<2>(get("weights")?, &device),
        3.0,
        0.0,
    );
    let got_loss = loss
        .clone()
        .into_data()
        .convert::<f32>()
        .try_to_vec::<f32>()
        .map_err(|e| format!("{e:?}"))?[0];
    let want_loss = get("loss")?.0[0];
    println!("loss: burn {got_loss} vs torch {want_loss}");
    assert!(
        (got_loss - want_loss).abs() <= 1e-5 * want_loss.abs(),
        "loss {got_loss} vs {want_loss}"
    );
    let grads = GradientsParams::from_grads(loss.backward(), &model);
    // The training's optimiser: burn's Adam fused on the CPU.
    let mut optim = reloc_model::optim::FusedAdam::module_optimizer();
    let lr = 1e-3;
    let model = optim.step(lr, model, grads);
    let after = dir.path().join("after.safetensors");
    reloc_model::import::save_safetensors(&model.valid(), &after)?;
    let bytes = std::fs::read(&after)?;
    let st = safetensors::SafeTensors::deserialize(&bytes)?;
    let mut checked = 0;
    let mut worst = (0.0f32, String::new());
    for (name, view) in st.tensors() {
        let got: Vec<f32> = view
            .data()
            .chunks_exact(4)
            .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
            .collect();
        // burn updates BatchNorm's running variance with the biased batch variance, PyTorch
        // with the unbiased one (n/(n-1) larger): the fixture has both, and burn must equal the
        // biased one (and so differ from PyTorch's by that factor's share of the update).
        let key = if name.ends_with("running_var") {
            format!("after_biased_var.{name}")
        } else {
            format!("after.{name}")
        };
        let (want, shape) = get(&key)?;
        assert_eq!(view.shape(), shape.as_slice(), "{name}");
        let (before_v, _) = get(&format!("before.{name}"))?;
        let moved = want.iter().zip(before_v).any(|(a, b)| a != b);
        let mut sum_err = 0.0f64;
        for (i, ((g, w), b)) in got.iter().zip(want).zip(before_v).enumerate() {
            let err = (g - w).abs();
            // The reference's gradient from its step: (b − w)/lr = g/(|g| + ε).
            let r = ((b - w) / lr as f32).clamp(-0.999_999, 0.999_999);
            let g_ref = r * EPS / (1.0 - r.abs());
            let sensitivity = EPS * NOISE / (g_ref.abs() + EPS).powi(2);
            let tol = 1e-6 + 1e-4 * w.abs() + sensitivity.clamp(0.25, 2.0) * lr as f32;
            assert!(
                err <= tol,
                "{name}[{i}]: burn {g} vs torch {w} (|diff| {err}, tolerance {tol})"
            );
            sum_err += err as f64;
            if err > worst.0 {
                worst = (err, name.clone());
            }
        }
        let mean_err = sum_err / got.len().max(1) as f64;
        assert!(
            mean_err <= 1e-6 + 0.02 * lr,
            "{name}: mean |burn - torch| {mean_err:e} over {} values",
            got.len()
        );
        // gem.p is not trained; the attention key bias has an exactly zero gradient (it adds
        // the same q·b to every score of a query, which the softmax ignores).
        if name != "gem.p" && !name.ends_with("mha.key.bias") {
            assert!(moved, "{name}: the reference step did not change it");
        }
        checked += 1;
    }
    println!(
        "{checked} tensors after one Adam step: max |burn - torch| = {:e} ({})",
        worst.0, worst.1
    );
    assert_eq!(
        checked,
        fx.keys().filter(|k| k.starts_with("after.")).count()
    );
    Ok(())
}
