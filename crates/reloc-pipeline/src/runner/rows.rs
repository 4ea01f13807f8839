//! The rows of the results table, typed: which trained model (if any), where its nearest map
//! image (NN) comes from, what of the prediction is read, and which map depth refined it. The
//! label, the colour and dash of its curve, whether the bird's-eye figure and the gallery may
//! show it, its `reloc localize` line in `commands.txt` and the report's lookups are all derived
//! from a [`Row`]; nothing is decided by reading a label.

use serde::{Deserialize, Serialize};

use reloc_train::{SynthMode, Take};

/// A trained model of the run.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Model {
    /// Real pairs only.
    Real,
    /// Real and In-Distribution synthetic pairs.
    In,
    /// Real and Out-of-Distribution synthetic pairs (the paper's method).
    Out,
    /// Out-of-Distribution with the MLP head (paper Table 3's ablation).
    OutMlp,
}

impl Model {
    /// The three models of the paper's comparison, in the table's order.
    pub const PAPER: [Model; 3] = [Model::Real, Model::In, Model::Out];

    /// Its folder in the run's output.
    pub fn dir_name(self) -> &'static str {
        match self {
            Model::Real => "train-real",
            Model::In => "train-in",
            Model::Out => "train-ood",
            Model::OutMlp => "train-ood-mlp",
        }
    }

    /// Its name in the report.
    pub fn label(self) -> &'static str {
        match self {
            Model::Real => "real only",
            Model::In => "In-Distribution",
            Model::Out => "Out-of-Distribution",
            Model::OutMlp => "Out-of-Distribution, MLP head (ablation, Table 3)",
        }
    }

    /// The synthetic pairs it trains on.
    pub fn synth(self) -> SynthMode {
        match self {
            Model::Real => SynthMode::None,
            Model::In => SynthMode::In,
            Model::Out | Model::OutMlp => SynthMode::Out,
        }
    }

    /// Whether it has the MLP head of the ablation.
    pub fn mlp(self) -> bool {
        self == Model::OutMlp
    }
}

/// Where a row's NN comes from.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case", tag = "kind")]
pub enum Nn {
    /// The weight-free spatial colour histogram.
    Histogram,
    /// The weight-free tiny-image thumbnail.
    Thumbnail,
    /// GeM on torchvision's ImageNet MobileNetV2, fed at this size.
    ImagenetGem { width: u32, height: u32 },
    /// GeM on the Out-of-Distribution model's trained backbone (the run without ImageNet
    /// weights).
    BackboneGem,
    /// Diagnostic: the map image a perfect retrieval would return, chosen from the ground truth.
    Oracle,
}

impl Nn {
    /// In a retrieval-only row's label: `retrieval only (…)`.
    fn retrieval_label(self) -> String {
        match self {
            Nn::Histogram => "colour histogram NN".into(),
            Nn::Thumbnail => "thumbnail NN".into(),
            Nn::ImagenetGem { width, height } => {
                format!("GeM ImageNet MobileNetV2 {width}x{height}")
            }
            Nn::BackboneGem => "GeM, OoD backbone".into(),
            Nn::Oracle => "oracle NN, diagnostic".into(),
        }
    }

    /// In a model row's label: `<model> (…)`.
    pub fn model_label(self) -> &'static str {
        match self {
            Nn::Histogram => "histogram NN",
            Nn::Thumbnail => "thumbnail NN",
            Nn::ImagenetGem { .. } | Nn::BackboneGem => "GeM NN",
            Nn::Oracle => "oracle NN, diagnostic",
        }
    }

    /// Its `reloc localize --retrieval` value.
    pub fn retrieval_flag(self) -> &'static str {
        match self {
            Nn::Histogram => "histogram",
            Nn::Thumbnail => "thumbnail",
            Nn::ImagenetGem { .. } => "imagenet",
            Nn::BackboneGem => "gem",
            Nn::Oracle => "oracle",
        }
    }
}

/// The map depth a refinement row lifted its matches with.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum RefineDepth {
    /// Each map frame's own depth.
    Dataset,
    /// The `depth/` stage's fused depth.
    Fused,
}

impl RefineDepth {
    /// In the label (as [`crate::refine::MapDepth::describe`] says it).
    pub fn describe(self) -> &'static str {
        match self {
            RefineDepth::Dataset => "dataset depth",
            RefineDepth::Fused => "fused depth",
        }
    }

    /// In a file or folder name.
    pub fn slug(self) -> &'static str {
        match self {
            RefineDepth::Dataset => "frames-depth",
            RefineDepth::Fused => "fused-depth",
        }
    }
}

/// One row of the results table.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct Row {
    /// `None`: retrieval only (the NN's own pose).
    pub model: Option<Model>,
    pub nn: Nn,
    /// What of the model's prediction the row reads ([`Take::Both`] or, from the same
    /// predictions, [`Take::Rotation`]: predicted rotation, the NN's centre).
    pub take: Take,
    /// `Some`: the row's answers refined by PnP against this depth.
    pub refine: Option<RefineDepth>,
}

impl Row {
    /// Retrieval only.
    pub fn retrieval(nn: Nn) -> Row {
        Row {
            model: None,
            nn,
            take: Take::Both,
            refine: None,
        }
    }

    /// A model from the NN of `nn`.
    pub fn model(model: Model, nn: Nn) -> Row {
        Row {
            model: Some(model),
            ..Row::retrieval(nn)
        }
    }

    /// The same predictions read as rotation only.
    pub fn rotation_only(self) -> Row {
        Row {
            take: Take::Rotation,
            ..self
        }
    }

    /// The row's answers refined with `depth`.
    pub fn refined(self, depth: RefineDepth) -> Row {
        Row {
            refine: Some(depth),
            ..self
        }
    }

    /// The label in the table, the plots' legends and `reloc eval`'s `--pred`.
    pub fn label(&self) -> String {
        let mut s = match self.model {
            None => format!("retrieval only ({})", self.nn.retrieval_label()),
            Some(m) => format!("{} ({})", m.label(), self.nn.model_label()),
        };
        if self.take == Take::Rotation {
            s.push_str(", rotation only");
        }
        if let Some(d) = self.refine {
            s.push_str(&format!(" + PnP ({})", d.describe()));
        }
        s
    }

    /// A diagnostic row (the oracle NN), not a method.
    pub fn is_diagnostic(&self) -> bool {
        self.nn == Nn::Oracle
    }

    /// Whether the row has a curve of its own (a rotation-only reading shares the translation
    /// of its NN and the rotation of the row above it: no curve).
    pub fn has_curve(&self) -> bool {
        self.take != Take::Rotation
    }

    /// Whether the bird's-eye figure and the gallery may show the row: a method with a
    /// retrieved NN.
    pub fn is_placed(&self) -> bool {
        self.has_curve() && !self.is_diagnostic()
    }

    /// Rows of one model share a curve colour (the oracle-NN row dashed); each retrieval row and
    /// each refinement row has its own.
    pub fn colour_key(&self) -> String {
        match (self.model, self.refine) {
            (Some(m), None) => m.label().to_string(),
            _ => self.label(),
        }
    }

    /// The row's name in file and folder names (`[A-Za-z0-9_]`).
    pub fn slug(&self) -> String {
        self.label()
            .chars()
            .map(|c| if c.is_ascii_alphanumeric() { c } else { '_' })
            .collect()
    }
}

/// The rows of a run's table before refinement, in the table's order: the retrieval rows (colour
/// histogram, thumbnail, the pipeline's GeM or, without ImageNet weights, GeM of the trained
/// backbone, the oracle), then each model with the pipeline's NN and each with the oracle NN.
/// (A model row's rotation-only reading follows it; see [`Row::rotation_only`].)
pub fn table_rows(pipeline: Nn, models: &[Model]) -> Vec<Row> {
    let gem = match pipeline {
        Nn::ImagenetGem { .. } => pipeline,
        _ => Nn::BackboneGem,
    };
    let mut rows = vec![
        Row::retrieval(Nn::Histogram),
        Row::retrieval(Nn::Thumbnail),
        Row::retrieval(gem),
        Row::retrieval(Nn::Oracle),
    ];
    rows.extend(models.iter().map(|&m| Row::model(m, pipeline)));
    rows.extend(models.iter().map(|&m| Row::model(m, Nn::Oracle)));
    rows
}

/// The rows the refinement starts from: the pipeline's retrieval and the Out-of-Distribution
/// model with it.
pub fn refined_starts(pipeline: Nn, models: &[Model]) -> Vec<Row> {
    let mut rows = vec![Row::retrieval(pipeline)];
    if models.contains(&Model::Out) {
        rows.push(Row::model(Model::Out, pipeline));
    }
    rows
}

#[cfg(test)]
mod tests {
    use super::*;

    const GEM: Nn = Nn::ImagenetGem {
        width: 320,
        height: 180,
    };

    /// The labels are the demo's table's, to the character (the report, the prediction file
    /// names and earlier runs' `results.json` use them).
    #[test]
    fn labels_are_the_tables() {
        let cases = [
            (
                Row::retrieval(Nn::Histogram),
                "retrieval only (colour histogram NN)",
            ),
            (
                Row::retrieval(Nn::Thumbnail),
                "retrieval only (thumbnail NN)",
            ),
            (
                Row::retrieval(GEM),
                "retrieval only (GeM ImageNet MobileNetV2 320x180)",
            ),
            (
                Row::retrieval(Nn::BackboneGem),
                "retrieval only (GeM, OoD backbone)",
            ),
            (
                Row::retrieval(Nn::Oracle),
                "retrieval only (oracle NN, diagnostic)",
            ),
            (Row::model(Model::Real, GEM), "real only (GeM NN)"),
            (
                Row::model(Model::In, Nn::Histogram).rotation_only(),
                "In-Distribution (histogram NN), rotation only",
            ),
            (
                Row::model(Model::Out, Nn::Oracle),
                "Out-of-Distribution (oracle NN, diagnostic)",
            ),
            (
                Row::model(Model::OutMlp, GEM),
                "Out-of-Distribution, MLP head (ablation, Table 3) (GeM NN)",
            ),
            (
                Row::retrieval(GEM).refined(RefineDepth::Fused),
                "retrieval only (GeM ImageNet MobileNetV2 320x180) + PnP (fused depth)",
            ),
            (
                Row::model(Model::Out, GEM).refined(RefineDepth::Dataset),
                "Out-of-Distribution (GeM NN) + PnP (dataset depth)",
            ),
        ];
        for (row, label) in cases {
            assert_eq!(row.label(), label);
        }
        assert_eq!(
            Row::model(Model::Out, GEM).rotation_only().slug(),
            "Out_of_Distribution__GeM_NN___rotation_only"
        );
    }

    #[test]
    fn roles_follow_the_row() {
        let m = Row::model(Model::In, GEM);
        assert!(m.is_placed() && m.has_curve() && !m.is_diagnostic());
        assert!(!m.rotation_only().has_curve() && !m.rotation_only().is_placed());
        let o = Row::model(Model::In, Nn::Oracle);
        assert!(o.is_diagnostic() && o.has_curve() && !o.is_placed());
        // A model's rows share its colour; a refined row has its own.
        assert_eq!(m.colour_key(), o.colour_key());
        assert_ne!(m.colour_key(), m.refined(RefineDepth::Fused).colour_key());
        assert_ne!(
            Row::retrieval(GEM).colour_key(),
            Row::retrieval(Nn::Oracle).colour_key()
        );
    }

    #[test]
    fn the_table_has_the_demos_rows_in_order() {
        let rows = table_rows(GEM, &Model::PAPER);
        assert_eq!(rows.len(), 10);
        assert_eq!(rows[2], Row::retrieval(GEM));
        assert_eq!(rows[4], Row::model(Model::Real, GEM));
        assert_eq!(rows[9], Row::model(Model::Out, Nn::Oracle));
        // Without ImageNet weights the third retrieval row is the trained backbone's GeM.
        assert_eq!(
            table_rows(Nn::Histogram, &Model::PAPER)[2],
            Row::retrieval(Nn::BackboneGem)
        );
        assert_eq!(
            refined_starts(GEM, &Model::PAPER),
            vec![Row::retrieval(GEM), Row::model(Model::Out, GEM)]
        );
        // A row reads back from results.json as itself.
        let r = Row::model(Model::OutMlp, GEM).refined(RefineDepth::Fused);
        let json = serde_json::to_string(&r).unwrap();
        assert_eq!(serde_json::from_str::<Row>(&json).unwrap(), r);
    }
}
