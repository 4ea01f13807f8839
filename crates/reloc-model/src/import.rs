//! Import of torchvision ResNet and MobileNetV2 weights (`.pth` / `.pt` / `.safetensors`: the
//! zip files of `torch.save`, the legacy non-zip pickle torchvision's older files use, and
//! safetensors) with burn-store, and saving / loading this crate's own models as safetensors.
//!
//! MobileNetV2: see [`crate::mobilenet`] for the key mapping; `classifier.*` is dropped.
//!
//! torchvision → this crate:
//! * `conv1.weight`, `bn1.{weight,bias,running_mean,running_var}`, `layerN.i.convK.weight`,
//!   `layerN.i.bnK.*`: same paths (burn-store's PyTorch adapter maps BatchNorm
//!   `weight`/`bias` onto burn's `gamma`/`beta`);
//! * `layerN.i.downsample.0.weight` → `layerN.i.downsample.conv.weight`,
//!   `layerN.i.downsample.1.*` → `layerN.i.downsample.bn.*`;
//! * a leading `module.` (DataParallel checkpoints) is stripped;
//! * `fc.*` and `*.num_batches_tracked` are dropped (reported in [`ImportReport::ignored`]).
//!
//! Every backbone tensor must be found with the right shape, and no other key may remain,
//! otherwise the import fails.

use std::path::Path;

use burn::module::Module;
use burn::store::{
    KeyRemapper, ModuleSnapshot, PyTorchToBurnAdapter, PytorchStore, SafetensorsStore,
};

use crate::backbone::{Backbone, ResNet};
use crate::mobilenet::{MobileNetV2, INVERTED_RESIDUAL_SETTING};
use crate::ModelError;

/// What an import applied and ignored.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct ImportReport {
    /// Backbone tensors loaded (burn paths).
    pub applied: Vec<String>,
    /// File keys deliberately dropped (`fc.*`, `num_batches_tracked`).
    pub ignored: Vec<String>,
}

fn remapper() -> Result<KeyRemapper, ModelError> {
    KeyRemapper::from_patterns(vec![
        (r"^module\.", ""),
        (r"\.downsample\.0\.", ".downsample.conv."),
        (r"\.downsample\.1\.", ".downsample.bn."),
    ])
    .map_err(|e| ModelError::Config(format!("bad remap pattern: {e}")))
}

/// torchvision MobileNetV2 names → [`MobileNetV2`] paths (see [`crate::mobilenet`]).
pub fn mobilenet_remapper() -> Result<KeyRemapper, ModelError> {
    let mut patterns: Vec<(String, String)> = vec![
        (r"^module\.".into(), String::new()),
        (r"^features\.0\.0\.".into(), "stem.conv.".into()),
        (r"^features\.0\.1\.".into(), "stem.bn.".into()),
    ];
    let blocks: usize = INVERTED_RESIDUAL_SETTING.iter().map(|s| s.2).sum();
    patterns.push((
        format!(r"^features\.{}\.0\.", blocks + 1),
        "last.conv.".into(),
    ));
    patterns.push((
        format!(r"^features\.{}\.1\.", blocks + 1),
        "last.bn.".into(),
    ));
    for k in 0..blocks {
        let f = k + 1;
        let parts: &[(&str, &str)] = if k == 0 {
            &[
                ("0.0", "dw.conv"),
                ("0.1", "dw.bn"),
                ("1", "project.conv"),
                ("2", "project.bn"),
            ]
        } else {
            &[
                ("0.0", "expand.conv"),
                ("0.1", "expand.bn"),
                ("1.0", "dw.conv"),
                ("1.1", "dw.bn"),
                ("2", "project.conv"),
                ("3", "project.bn"),
            ]
        };
        for (from, to) in parts {
            patterns.push((
                format!(r"^features\.{f}\.conv\.{}\.", from.replace('.', r"\.")),
                format!("blocks.{k}.{to}."),
            ));
        }
    }
    KeyRemapper::from_patterns(patterns)
        .map_err(|e| ModelError::Config(format!("bad remap pattern: {e}")))
}

fn droppable(key: &str) -> bool {
    key.starts_with("fc.") || key.starts_with("classifier.") || key.ends_with("num_batches_tracked")
}

fn import_err(path: &Path, message: impl std::fmt::Display) -> ModelError {
    ModelError::Import {
        path: path.display().to_string(),
        message: message.to_string(),
    }
}

/// Loads torchvision ResNet weights into `backbone` from a `.pth`/`.pt` (PyTorch pickle /
/// zip) or `.safetensors` state dict, chosen by file extension.
///
/// The backbone must have the file's topology (e.g. `BackboneConfig::resnet(34)` for
/// `resnet34-b627a593.pth`); missing tensors, shape mismatches and unknown extra keys are
/// errors.
pub fn load_torchvision(
    backbone: &mut ResNet,
    path: impl AsRef<Path>,
) -> Result<ImportReport, ModelError> {
    load_with(backbone, path.as_ref(), remapper()?)
}

/// Loads torchvision MobileNetV2 weights (e.g. `mobilenet_v2-b0353104.pth`, torchvision's
/// legacy pickle) into `net`; as [`load_torchvision`] otherwise.
pub fn load_torchvision_mobilenet(
    net: &mut MobileNetV2,
    path: impl AsRef<Path>,
) -> Result<ImportReport, ModelError> {
    load_with(net, path.as_ref(), mobilenet_remapper()?)
}

/// Loads torchvision weights of the backbone's family into it.
pub fn load_torchvision_backbone(
    backbone: &mut Backbone,
    path: impl AsRef<Path>,
) -> Result<ImportReport, ModelError> {
    match backbone {
        Backbone::Resnet(r) => load_torchvision(r, path),
        Backbone::MobilenetV2(m) => load_torchvision_mobilenet(m, path),
        Backbone::Xfeat(x) if !x.is_folded() => {
            let device = x.skip1.weight.device();
            *x = crate::xfeat::load(path.as_ref(), &device)?;
            Ok(ImportReport::default())
        }
        Backbone::ResnetFolded(_) | Backbone::MobilenetV2Folded(_) | Backbone::Xfeat(_) => Err(ModelError::Import {
            path: path.as_ref().display().to_string(),
            message: "the backbone's BatchNorms are folded (an inference network): load the                       weights into the unfolded network, then fold it"
                .into(),
        }),
    }
}

fn load_with<M: Module>(
    backbone: &mut M,
    path: &Path,
    remap: KeyRemapper,
) -> Result<ImportReport, ModelError> {
    if !path.is_file() {
        return Err(import_err(path, "no such file"));
    }
    let ext = path
        .extension()
        .and_then(|e| e.to_str())
        .unwrap_or("")
        .to_ascii_lowercase();
    let result = match ext.as_str() {
        "pth" | "pt" | "bin" => {
            let mut store = PytorchStore::from_file(path)
                .remap(remap)
                .map_indices_contiguous(false)
                .allow_partial(true);
            backbone
                .load_from(&mut store)
                .map_err(|e| import_err(path, e))?
        }
        "safetensors" => {
            let mut store = SafetensorsStore::from_file(path)
                .remap(remap)
                .with_from_adapter(PyTorchToBurnAdapter)
                .map_indices_contiguous(false)
                .allow_partial(true);
            backbone
                .load_from(&mut store)
                .map_err(|e| import_err(path, e))?
        }
        other => {
            return Err(import_err(
                path,
                format!("unknown weights format {other:?} (expected .pth, .pt or .safetensors)"),
            ))
        }
    };
    // Missing tensors and shape errors are checked here (the store loads partially) so that
    // the message says what the file is, not which store option to change.
    if !result.errors.is_empty() || !result.missing.is_empty() {
        let first = |v: &[String]| v.iter().take(3).cloned().collect::<Vec<_>>().join(", ");
        let missing: Vec<String> = result.missing.iter().map(|m| m.0.clone()).collect();
        let errors: Vec<String> = result.errors.iter().map(|e| e.to_string()).collect();
        return Err(import_err(
            path,
            format!(
                "not a checkpoint of this network: {} of its tensors missing (first: {}), {} shape errors{}{}; {} keys of the file unused (first: {})",
                missing.len(),
                first(&missing),
                errors.len(),
                if errors.is_empty() { "" } else { ": " },
                first(&errors),
                result.unused.len(),
                first(&result.unused)
            ),
        ));
    }
    let (ignored, unexpected): (Vec<String>, Vec<String>) =
        result.unused.iter().cloned().partition(|k| droppable(k));
    if !unexpected.is_empty() {
        return Err(import_err(
            path,
            format!("keys not matching the backbone: {unexpected:?}"),
        ));
    }
    Ok(ImportReport {
        applied: result.applied.clone(),
        ignored,
    })
}

/// Saves all of `module`'s tensors (parameters and BatchNorm running statistics) as
/// safetensors, keyed by burn module paths.
pub fn save_safetensors<M: Module>(module: &M, path: impl AsRef<Path>) -> Result<(), ModelError> {
    let path = path.as_ref();
    let mut store = SafetensorsStore::from_file(path).overwrite(true);
    module
        .save_into(&mut store)
        .map_err(|e| import_err(path, e))
}

/// Loads a file written by [`save_safetensors`] into a module of the same configuration
/// (every tensor must be present).
pub fn load_safetensors<M: Module>(
    module: &mut M,
    path: impl AsRef<Path>,
) -> Result<(), ModelError> {
    let path = path.as_ref();
    let mut store = SafetensorsStore::from_file(path).allow_partial(false);
    let result = module
        .load_from(&mut store)
        .map_err(|e| import_err(path, e))?;
    if !result.errors.is_empty() || !result.missing.is_empty() || !result.unused.is_empty() {
        return Err(import_err(path, &result));
    }
    Ok(())
}
