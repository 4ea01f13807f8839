//! The paper's pipeline as a library (Ng et al., "Reassessing the Limitations of CNN Methods
//! for Camera Pose Regression"): one typed entry point and one typed result per stage, and the
//! demo runner that chains them on a built-in world.
//!
//! | stage | entry point | result |
//! |---|---|---|
//! | pose-bias analysis (Sec. 3.1) | [`analyze::analyze_scene`], [`analyze::write`] | [`analyze::Analysis`] |
//! | fused depth (Sec. 3.2) | [`depth::run`] | [`depth::DepthOutcome`] |
//! | synthetic views (Sec. 3.2) | [`synth::write_views`] | [`synth::SynthOutcome`] |
//! | synthesis check | [`check::check`] | [`check::SynthCheck`] |
//! | training (Sec. 3.3) | [`train::run`] | [`reloc_train::TrainOutcome`] |
//! | retrieval index | [`index::build`], [`index::query`] | [`index::SavedIndex`] |
//! | localisation (Sec. 3.3) | [`localize::localize`], [`localize::run`] | [`localize::Localized`], [`localize::Throughput`] |
//! | a map kept in memory, queries in memory | [`localizer::Localizer`] | [`localizer::Answer`] |
//! | evaluation (Table 1) | [`evaluate::evaluate_files`] | [`reloc_eval::EvalReport`] |
//! | built-in worlds | [`world::generate`] | [`reloc_world::GenerateSummary`] |
//! | everything, with a report | [`demo::run`] | `report.md` |
//!
//! Options are typed and validated before work starts ([`options`]); errors are
//! [`PipelineError`]s that name the file; progress and messages go through [`Progress`].
//! File I/O happens in the stage functions named above (which write their artefacts) and in
//! [`plots`] and [`sheet`]'s callers; the computations themselves are in the stage crates.

#![warn(clippy::too_many_lines)]

pub mod analyze;
pub mod answer;
pub mod check;
pub mod dataset_run;
pub mod demo;
pub mod depth;
pub mod error;
pub mod evaluate;
pub mod html;
pub mod index;
pub mod localize;
pub mod localizer;
pub mod options;
pub mod plots;
pub mod progress;
pub mod refine;
pub mod runner;
pub mod screen;
pub mod sheet;
pub mod split;
pub mod synth;
pub mod train;
pub mod world;

pub use error::{Context, PipelineError, Result};
pub use progress::{Progress, Silent};
