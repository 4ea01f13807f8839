//! Depth for view synthesis (paper Sec. 3.2 and Fig. 3: "combining densely-predicted but
//! scale-agnostic depths with the sparse metric MVS depths").
//!
//! * [`sparse`]: sparse metric depth from SfM points (NVM, COLMAP) seen by the image, or from
//!   a depth image (RGB-D, COLMAP dense maps, exact rendered depth).
//! * [`dense`]: dense relative depth priors behind one trait: files computed by the user with
//!   MiDaS/DPT/Depth-Anything (`.npy`, `.pfm`, 16-bit PNG), and a built-in edge-aware
//!   densification of the sparse depth guided by the colour image.
//! * [`align`]: scale-and-shift alignment of a prior to the sparse depth in inverse-depth space
//!   (closed-form least squares as in MiDaS) with a trimmed robust variant.
//! * [`fuse`]: keep valid sparse depth, fill the rest with the aligned dense depth.
//! * [`simulate`]: for built-in worlds, make the real situation from exact depth (MVS-like sparse
//!   depth, a dense prior under an unknown affine map in inverse depth with blur and noise).

pub mod align;
pub mod dense;
pub mod fuse;
#[cfg(feature = "onnx")]
pub mod onnx;
pub mod simulate;
pub mod sparse;

pub use align::{align_scale_shift, AlignConfig, Alignment};
pub use dense::{DenseKind, DensePrior, EdgeAwareDensify, RelativeDepth};
pub use fuse::{fuse, FusionReport};

use thiserror::Error;

/// Errors of the depth stage.
#[derive(Debug, Error)]
pub enum DepthError {
    #[error(transparent)]
    Data(#[from] reloc_data::DataError),
    #[error("{file}: {message}")]
    Format { file: String, message: String },
    #[error("size mismatch: {what} is {got_w}x{got_h}, expected {want_w}x{want_h}")]
    Size {
        what: String,
        got_w: u32,
        got_h: u32,
        want_w: u32,
        want_h: u32,
    },
    #[error("alignment failed: {0}")]
    Alignment(String),
}
