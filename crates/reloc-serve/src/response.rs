//! The JSON bodies the service answers with (`docs/serve.openapi.yaml` describes them).

use reloc_pipeline::localizer::Answer;
use serde::{Deserialize, Serialize};

use crate::request::Refusal;

/// `cam_from_world` as COLMAP and hloc write it.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct QvecTvec {
    /// `(qw, qx, qy, qz)`.
    pub qvec: [f64; 4],
    /// Metres.
    pub tvec: [f64; 3],
}

/// What the refinement did.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RefinementReply {
    pub refined: bool,
    /// 2D-3D matches and PnP inliers.
    pub matches: usize,
    pub inliers: usize,
    /// The inliers' reprojection error (pixels; `None` when nothing was solved).
    pub rmse_px: Option<f64>,
}

/// Where a query's time went (milliseconds).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct TimingMs {
    /// Reading the body and decoding the image.
    pub decode: f64,
    /// Waiting for a worker.
    pub queue: f64,
    pub retrieval: f64,
    pub regression: f64,
    pub refinement: f64,
    /// From the request's headers to the answer.
    pub total: f64,
}

/// The answer of `POST /v1/maps/{name}/localize`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct LocalizeReply {
    pub map: String,
    pub name: String,
    /// `refined` (PnP on matches), `regressed` (the model's relative pose on the NN's),
    /// `retrieval` (the NN's pose) or `failed` (no pose; see `reason`).
    pub status: String,
    /// Why the refinement fell back, or why the query failed.
    pub reason: Option<String>,
    /// The camera's pose, camera to world, row-major 4×4 (metres).
    pub world_from_cam: Option<[[f64; 4]; 4]>,
    pub cam_from_world: Option<QvecTvec>,
    /// The camera centre in world coordinates (metres).
    pub centre: Option<[f64; 3]>,
    /// The nearest map image (the pose the answer starts from).
    pub nn: Option<String>,
    /// The retrieved map images, best first.
    pub neighbours: Vec<String>,
    pub refinement: Option<RefinementReply>,
    pub timing_ms: TimingMs,
}

impl LocalizeReply {
    /// The reply of an answer of the map `map` (with a model or not).
    pub fn answered(map: &str, answer: &Answer, has_model: bool, timing_ms: TimingMs) -> Self {
        let pose = &answer.localized.pose;
        let m = pose.world_from_cam_matrix();
        let mut rows = [[0.0; 4]; 4];
        for (r, row) in rows.iter_mut().enumerate() {
            for (c, v) in row.iter_mut().enumerate() {
                *v = m[(r, c)];
            }
        }
        let (q, t) = pose.cam_from_world();
        let c = pose.centre_world;
        Self {
            map: map.to_string(),
            name: answer.localized.name.clone(),
            status: answer.status(has_model).as_str().to_string(),
            reason: answer.fallback_reason().map(str::to_string),
            world_from_cam: Some(rows),
            cam_from_world: Some(QvecTvec {
                qvec: reloc_geometry::quaternion_to_wxyz(&q),
                tvec: [t.x, t.y, t.z],
            }),
            centre: Some([c.x, c.y, c.z]),
            nn: Some(answer.localized.nn.clone()),
            neighbours: answer.neighbours.clone(),
            refinement: answer.localized.refine.as_ref().map(|r| RefinementReply {
                refined: r.refined,
                matches: r.matches,
                inliers: r.inliers,
                rmse_px: r.rmse_px.is_finite().then_some(r.rmse_px),
            }),
            timing_ms: TimingMs {
                retrieval: answer.timing.retrieval_secs * 1e3,
                regression: answer.timing.regression_secs * 1e3,
                refinement: answer.timing.refine_secs * 1e3,
                ..timing_ms
            },
        }
    }

    /// The reply of a query that could not be localised.
    pub fn failed(map: &str, name: &str, reason: String, timing_ms: TimingMs) -> Self {
        Self {
            map: map.to_string(),
            name: name.to_string(),
            status: "failed".into(),
            reason: Some(reason),
            world_from_cam: None,
            cam_from_world: None,
            centre: None,
            nn: None,
            neighbours: Vec::new(),
            refinement: None,
            timing_ms,
        }
    }
}

/// The body of every refusal: `{"error": {...}}`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ErrorReply {
    pub error: ErrorBody,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ErrorBody {
    pub status: u16,
    pub code: String,
    /// The request field at fault (`image`, `fx`, `camera`, `name`, …), where there is one.
    pub field: Option<String>,
    pub message: String,
}

impl From<&Refusal> for ErrorReply {
    fn from(r: &Refusal) -> Self {
        Self {
            error: ErrorBody {
                status: r.status,
                code: r.code.to_string(),
                field: r.field.clone(),
                message: r.message.clone(),
            },
        }
    }
}
