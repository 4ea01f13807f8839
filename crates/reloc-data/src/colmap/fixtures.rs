//! Test fixtures shared by the COLMAP tests: a tiny hand-written text model (three cameras, two
//! images, one point) and the folder of the real model under `RELOC_DATA`.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::path::PathBuf;

use super::{parse_cameras_txt, parse_images_txt, parse_points3d_txt, ColmapModel};

pub(super) fn data_dir() -> Option<PathBuf> {
    reloc_testdata::data(
        "colmap/maupertuis/reconstruction/cameras.txt",
        "colmap real model",
    )?;
    reloc_testdata::data("colmap/maupertuis", "colmap real model")
}

pub(super) const CAMERAS: &str = "# comment\n\
    1 SIMPLE_PINHOLE 640 480 500 320.5 240.5\n\
    \n\
    2 OPENCV 100 50 80 81 50 25 0.1 -0.01 0.001 0.002\n\
    3 OPENCV_FISHEYE 100 50 80 81 50 25 0 0 0 0\n";
// Image 1: identity rotation, t = (0, 0, 5): the camera centre is (0, 0, -5). Its 2D points:
// (330.5, 240.5) observes point 7, (1, 2) observes nothing. Image 2 has no observations.
pub(super) const IMAGES: &str = "# Image list\n\
    1 1 0 0 0 0 0 5 1 a b.png\n\
    330.5 240.5 7 1 2 -1\n\
    2 0.7071067811865476 0 0 0.7071067811865476 1 2 3 2 dir/c.jpg\n\
    \n";
// Point 7 at (0.1, 0, 0): 5 m in front of camera 1, 0.1 m to the right.
pub(super) const POINTS: &str = "7 0.1 0 0 255 0 10 0.5 1 0\n";

pub(super) fn tiny() -> ColmapModel {
    ColmapModel::from_parts(
        parse_cameras_txt(CAMERAS, "cameras.txt").unwrap(),
        parse_images_txt(IMAGES, "images.txt").unwrap(),
        parse_points3d_txt(POINTS, "points3D.txt").unwrap(),
        "tiny",
    )
    .unwrap()
}
