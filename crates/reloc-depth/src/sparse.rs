//! Sparse metric depth per image.

use nalgebra::Vector3;
use reloc_data::DepthMap;
use reloc_geometry::{PinholeCamera, Pose};

/// Project world points (those the model says the image observes) into the image: depth along
/// the optical axis, nearest point per pixel, points behind the camera or outside ignored.
pub fn depth_from_points(
    points_world: &[Vector3<f64>],
    camera: &PinholeCamera,
    pose: &Pose,
) -> DepthMap {
    let mut d = DepthMap::new(camera.width, camera.height);
    for p in points_world {
        let pc = pose.cam_from_world_point(p);
        if let Some(px) = camera.project(&pc) {
            if camera.contains(&px) {
                let (x, y) = (px.x.round() as usize, px.y.round() as usize);
                let i = y * camera.width as usize + x;
                let z = pc.z as f32;
                if d.depth_m[i] == 0.0 || z < d.depth_m[i] {
                    d.depth_m[i] = z;
                }
            }
        }
    }
    d
}

/// The 3D points an NVM model says image `image_index` observes.
pub fn nvm_points_for_image(
    model: &reloc_data::nvm::NvmModel,
    image_index: usize,
) -> Vec<Vector3<f64>> {
    model
        .points
        .iter()
        .filter(|p| p.measurements.iter().any(|m| m.image_index == image_index))
        .map(|p| p.xyz)
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn points_project_with_nearest_kept() {
        let cam = PinholeCamera::new(4, 4, 2.0, 2.0, 1.5, 1.5).unwrap();
        let pose = Pose::identity();
        let pts = [
            Vector3::new(0.0, 0.0, 2.0),
            Vector3::new(0.0, 0.0, 1.0),
            Vector3::new(0.0, 0.0, -1.0),
            Vector3::new(10.0, 0.0, 1.0),
        ];
        let d = depth_from_points(&pts, &cam, &pose);
        // (0,0,z) projects to (1.5,1.5) -> rounds to pixel (2,2).
        assert_eq!(d.get(2, 2), 1.0);
        assert_eq!(d.valid_fraction(), 1.0 / 16.0);
    }
}
