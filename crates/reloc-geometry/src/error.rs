use thiserror::Error;

/// Errors of pure geometry: numbers that cannot describe the requested object.
#[derive(Debug, Error, Clone, PartialEq)]
pub enum GeometryError {
    /// A quaternion with a non-finite component or a norm too close to zero to normalise.
    #[error("quaternion ({w}, {x}, {y}, {z}) cannot be normalised (norm {norm})")]
    DegenerateQuaternion {
        w: f64,
        x: f64,
        y: f64,
        z: f64,
        norm: f64,
    },
    /// A 4x4 matrix whose rotation block is not (close to) a proper rotation.
    #[error("matrix is not a rigid transform: {reason}")]
    NotRigid { reason: String },
    /// Non-finite numbers where finite ones are required.
    #[error("non-finite value in {what}")]
    NonFinite { what: &'static str },
    /// Intrinsics that cannot describe a pinhole camera.
    #[error("invalid intrinsics: {reason}")]
    InvalidIntrinsics { reason: String },
    /// Too few inputs for an estimate.
    #[error("not enough data: {reason}")]
    NotEnoughData { reason: String },
}
