//! The answer for one query: its pose, the map image it started from, and what the geometric
//! refinement did, in the documented reloc predictions format. Localisation
//! ([`crate::localize`]) makes answers and the refinement ([`crate::refine`]) revises them;
//! both depend on this module, neither on the other's types for it.

use reloc_geometry::Pose;
use serde::{Deserialize, Serialize};

/// One localised query.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct Localized {
    pub name: String,
    pub nn: String,
    pub pose: Pose,
    /// What the geometric refinement did (`None`: not refined).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub refine: Option<reloc_refine::Refinement>,
}

/// Answers in the documented reloc predictions format (`reloc eval` reads it).
pub fn predictions_json(loc: &[Localized]) -> String {
    reloc_eval::formats::format_reloc_json(&pose_entries(loc))
}

/// The answers as the evaluation crate's pose entries.
pub fn pose_entries(loc: &[Localized]) -> Vec<reloc_eval::PoseEntry> {
    loc.iter()
        .map(|l| reloc_eval::PoseEntry {
            name: l.name.clone(),
            pose: l.pose,
            nn: Some(l.nn.clone()),
            line: None,
            refine: l.refine.as_ref().map(|r| reloc_eval::RefineNote {
                status: if r.refined { "refined" } else { "fallback" }.into(),
                reason: r.reason.clone(),
                matches: r.matches,
                inliers: r.inliers,
                rmse_px: r.rmse_px,
            }),
        })
        .collect()
}
