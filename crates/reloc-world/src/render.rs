//! The ray caster: one primary ray per pixel centre (depth, and colour unless supersampled),
//! procedural shading with a directional light, shadows, ambient light and haze. Pure and
//! deterministic; parallel over rows with rayon.
//!
//! The ray of pixel `(u, v)` has camera-frame direction `((u - cx)/fx, (v - cy)/fy, 1)`, so the
//! ray parameter of a hit *is* its depth along the optical axis: depth is exact by construction
//! (up to `f64` rounding, stored as `f32`).

use image::RgbImage;
use nalgebra::{Matrix3, Vector3};
use rayon::prelude::*;
use reloc_data::DepthMap;
use reloc_geometry::{PinholeCamera, Pose};

use crate::bvh::Aabb;
use crate::material::Face;
use crate::scene::{Hit, Light, Scene};
use crate::tex::{fbm, mix, scale, Rgb};

const T_MIN: f64 = 1e-6;

/// Render colour and depth of `scene` seen by `camera` at `pose`, with the scene's default light.
pub fn render(scene: &Scene, camera: &PinholeCamera, pose: &Pose) -> (RgbImage, DepthMap) {
    render_with_light(scene, camera, pose, &scene.light)
}

/// Render with a given light (sequences of a world each have their own).
pub fn render_with_light(
    scene: &Scene,
    camera: &PinholeCamera,
    pose: &Pose,
    light: &Light,
) -> (RgbImage, DepthMap) {
    let w = camera.width as usize;
    let h = camera.height as usize;
    let mut rgb = vec![0u8; w * h * 3];
    let mut depth = vec![0f32; w * h];
    let r: Matrix3<f64> = *pose.world_from_cam.to_rotation_matrix().matrix();
    let origin = pose.centre_world;
    let ss = scene.render.supersample.clamp(1, 4) as usize;
    let l = Vector3::new(light.direction[0], light.direction[1], light.direction[2]).normalize();
    rgb.par_chunks_mut(w * 3)
        .zip(depth.par_chunks_mut(w))
        .enumerate()
        .for_each(|(row, (rgb_row, depth_row))| {
            for col in 0..w {
                let (u, v) = (col as f64, row as f64);
                let dir = r * Vector3::new(
                    (u - camera.cx) / camera.fx,
                    (v - camera.cy) / camera.fy,
                    1.0,
                );
                let hit = scene.intersect(&origin, &dir, T_MIN);
                depth_row[col] = hit.map_or(0.0, |h| h.t() as f32);
                let colour = if ss == 1 {
                    shade(scene, &origin, &dir, hit, &l, light, camera.fx)
                } else {
                    let mut acc = [0.0f32; 3];
                    for sj in 0..ss {
                        for si in 0..ss {
                            let du = (si as f64 + 0.5) / ss as f64 - 0.5;
                            let dv = (sj as f64 + 0.5) / ss as f64 - 0.5;
                            let d = r * Vector3::new(
                                (u + du - camera.cx) / camera.fx,
                                (v + dv - camera.cy) / camera.fy,
                                1.0,
                            );
                            let hh = scene.intersect(&origin, &d, T_MIN);
                            let c = shade(scene, &origin, &d, hh, &l, light, camera.fx * ss as f64);
                            acc = [acc[0] + c[0], acc[1] + c[1], acc[2] + c[2]];
                        }
                    }
                    scale(acc, 1.0 / (ss * ss) as f32)
                };
                for k in 0..3 {
                    rgb_row[col * 3 + k] = (colour[k].clamp(0.0, 1.0) * 255.0 + 0.5) as u8;
                }
            }
        });
    let img = RgbImage::from_raw(camera.width, camera.height, rgb)
        .unwrap_or_else(|| RgbImage::new(camera.width, camera.height));
    (
        img,
        DepthMap {
            width: camera.width,
            height: camera.height,
            depth_m: depth,
        },
    )
}

/// Depth along the optical axis of the ray through the continuous pixel `(u, v)`; `None` where
/// the ray escapes (sky).
pub fn depth_at(scene: &Scene, camera: &PinholeCamera, pose: &Pose, u: f64, v: f64) -> Option<f64> {
    let dir = pose.world_from_cam
        * Vector3::new(
            (u - camera.cx) / camera.fx,
            (v - camera.cy) / camera.fy,
            1.0,
        );
    scene
        .intersect(&pose.centre_world, &dir, T_MIN)
        .map(|h| h.t())
}

fn sky_colour(scene: &Scene, origin: &Vector3<f64>, dir: &Vector3<f64>, l: &Vector3<f64>) -> Rgb {
    let Some(sky) = &scene.sky else {
        return [0.0, 0.0, 0.0];
    };
    let d = dir.normalize();
    let e = d.z.max(0.0);
    let mut c = mix(sky.horizon, sky.zenith, (e.sqrt()) as f32);
    if e > 0.01 && sky.clouds > 0.0 {
        let k = (1500.0 - origin.z) / d.z;
        let (x, y) = (origin.x + d.x * k, origin.y + d.y * k);
        let n = fbm(sky.seed, x, y, 900.0, 4, 0.0) + 0.5;
        let density = ((n - 0.45) / 0.25).clamp(0.0, 1.0) * sky.clouds;
        let fade = ((e - 0.01) / 0.15).clamp(0.0, 1.0) as f32;
        c = mix(c, [0.96, 0.96, 0.97], density * fade);
    }
    let s = d.dot(l).max(0.0);
    let glow = (s.powi(64) * 0.35 + if s > 0.9995 { 1.0 } else { 0.0 }) as f32;
    [c[0] + glow, c[1] + glow * 0.95, c[2] + glow * 0.8]
}

fn shade(
    scene: &Scene,
    origin: &Vector3<f64>,
    dir: &Vector3<f64>,
    hit: Option<Hit>,
    l: &Vector3<f64>,
    light: &Light,
    fx: f64,
) -> Rgb {
    let Some(hit) = hit else {
        return sky_colour(scene, origin, dir, l);
    };
    let t = hit.t();
    let p = origin + dir * t;
    let (material, face, bx) = match hit {
        Hit::Box { index, face, .. } => {
            (scene.box_material[index] as usize, face, scene.boxes[index])
        }
        Hit::Ground { .. } => (
            scene.ground.as_ref().map_or(0, |g| g.material as usize),
            Face {
                axis: 2,
                positive: true,
            },
            Aabb::new([0.0; 3], [0.0; 3]),
        ),
    };
    let n = face.normal();
    let len = dir.norm();
    let cos = (n.dot(dir).abs() / len).max(0.1);
    let fp = if scene.render.texture_filtering {
        t / fx / cos
    } else {
        0.0
    };
    let surf = match scene.materials.get(material) {
        Some(m) => m.eval(&p, face, &bx, fp),
        None => crate::material::Surface {
            colour: [1.0, 0.0, 1.0],
            emissive: false,
        },
    };
    let mut c = if surf.emissive {
        surf.colour
    } else {
        let ndl = n.dot(l);
        let mut direct = 0.0;
        if ndl > 0.0 {
            let lit =
                !scene.render.shadows || !scene.occluded(&(p + n * 1e-5), l, 0.0, f64::INFINITY);
            if lit {
                direct = light.intensity * ndl;
            }
        }
        // Hemispherical ambient: more from the sky above.
        let amb = light.ambient * (0.8 + 0.2 * n.z);
        let sun_tint = [1.0, 0.96, 0.88];
        let k = [
            (amb + direct * sun_tint[0]) as f32,
            (amb + direct * sun_tint[1]) as f32,
            (amb + direct * sun_tint[2]) as f32,
        ];
        [
            surf.colour[0] * k[0],
            surf.colour[1] * k[1],
            surf.colour[2] * k[2],
        ]
    };
    let haze = scene.render.haze_distance_m;
    if haze > 0.0 {
        let f = 1.0 - (-(t * len) / haze).exp();
        c = mix(c, scene.haze_colour, f as f32);
    }
    c
}
