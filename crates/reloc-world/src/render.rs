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
/// Occluders farther than this along a shadow ray are ignored (taller than any building here).
const SHADOW_RANGE_M: f64 = 120.0;

/// Render colour and depth of `scene` seen by `camera` at `pose`, with the scene's default light.
pub fn render(scene: &Scene, camera: &PinholeCamera, pose: &Pose) -> (RgbImage, DepthMap) {
    render_with_light(scene, camera, pose, &scene.light)
}

/// A box face turned towards the camera, with the pixel rectangle that can see it.
#[derive(Clone, Copy, Debug)]
struct FaceProj {
    box_index: u32,
    axis: u8,
    positive: bool,
    plane: f64,
    /// Ranges of the two other axes (in axis order) that the face covers.
    lo: [f64; 2],
    hi: [f64; 2],
    x0: u32,
    x1: u32,
    y0: u32,
    y1: u32,
}

/// Front faces of all boxes with their conservative pixel bounding rectangles (faces clipped at
/// the camera plane, rectangles grown by one pixel).
fn visible_faces(scene: &Scene, camera: &PinholeCamera, pose: &Pose) -> Vec<FaceProj> {
    let o = pose.centre_world;
    let cam_from_world: Matrix3<f64> = pose
        .world_from_cam
        .to_rotation_matrix()
        .matrix()
        .transpose();
    let (w, h) = (camera.width as f64, camera.height as f64);
    let mut out = Vec::new();
    for (i, b) in scene.boxes.iter().enumerate() {
        for axis in 0..3 {
            let (plane, positive) = if o[axis] > b.max[axis] {
                (b.max[axis], true)
            } else if o[axis] < b.min[axis] {
                (b.min[axis], false)
            } else {
                continue;
            };
            let (a1, a2) = ((axis + 1) % 3, (axis + 2) % 3);
            let (a1, a2) = if a1 < a2 { (a1, a2) } else { (a2, a1) };
            let mut corners = [Vector3::zeros(); 4];
            for (k, (s1, s2)) in [(0, 0), (1, 0), (1, 1), (0, 1)].iter().enumerate() {
                let mut p = Vector3::zeros();
                p[axis] = plane;
                p[a1] = if *s1 == 0 { b.min[a1] } else { b.max[a1] };
                p[a2] = if *s2 == 0 { b.min[a2] } else { b.max[a2] };
                corners[k] = cam_from_world * (p - o);
            }
            // Clip the quad at z = NEAR and take the bounding box of the projections.
            const NEAR: f64 = 1e-6;
            let (mut umin, mut umax, mut vmin, mut vmax) = (
                f64::INFINITY,
                f64::NEG_INFINITY,
                f64::INFINITY,
                f64::NEG_INFINITY,
            );
            let mut any = false;
            let mut add = |p: &Vector3<f64>| {
                let u = camera.fx * p.x / p.z + camera.cx;
                let v = camera.fy * p.y / p.z + camera.cy;
                umin = umin.min(u);
                umax = umax.max(u);
                vmin = vmin.min(v);
                vmax = vmax.max(v);
                any = true;
            };
            for k in 0..4 {
                let (p, q) = (corners[k], corners[(k + 1) % 4]);
                if p.z >= NEAR {
                    add(&p);
                }
                if (p.z >= NEAR) != (q.z >= NEAR) {
                    let s = (NEAR - p.z) / (q.z - p.z);
                    add(&(p + (q - p) * s));
                }
            }
            if !any || umax < -1.0 || vmax < -1.0 || umin > w || vmin > h {
                continue;
            }
            let clampf = |x: f64, hi: f64| x.max(0.0).min(hi);
            let x0 = clampf((umin - 1.0).floor(), w - 1.0) as u32;
            let x1 = clampf((umax + 1.0).ceil(), w - 1.0) as u32;
            let y0 = clampf((vmin - 1.0).floor(), h - 1.0) as u32;
            let y1 = clampf((vmax + 1.0).ceil(), h - 1.0) as u32;
            out.push(FaceProj {
                box_index: i as u32,
                axis: axis as u8,
                positive,
                plane,
                lo: [b.min[a1], b.min[a2]],
                hi: [b.max[a1], b.max[a2]],
                x0,
                x1,
                y0,
                y1,
            });
        }
    }
    out
}

/// Render with a given light (sequences of a world each have their own).
///
/// Primary visibility is found by projecting the front faces of all boxes and testing, for each
/// pixel in a face's rectangle, the exact ray-plane intersection (inside the face, nearer than
/// what the pixel has): the same hit the ray caster finds, at a fraction of the cost. Shadow rays
/// and supersampled colour rays use the BVH.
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
    let faces = visible_faces(scene, camera, pose);
    const BAND: usize = 8;
    rgb.par_chunks_mut(w * 3 * BAND)
        .zip(depth.par_chunks_mut(w * BAND))
        .enumerate()
        .for_each(|(band, (rgb_band, depth_band))| {
            let r0 = band * BAND;
            let rows = depth_band.len() / w;
            let dir_of = |u: f64, v: f64| {
                r * Vector3::new(
                    (u - camera.cx) / camera.fx,
                    (v - camera.cy) / camera.fy,
                    1.0,
                )
            };
            // Nearest hit per pixel: start with the ground plane, then every face.
            let mut t_buf = vec![f64::INFINITY; rows * w];
            let mut hit_buf: Vec<Option<Hit>> = vec![None; rows * w];
            if let Some(g) = &scene.ground {
                for y in 0..rows {
                    for x in 0..w {
                        let d = dir_of(x as f64, (r0 + y) as f64);
                        if d.z < 0.0 && origin.z > g.height {
                            let t = (g.height - origin.z) / d.z;
                            t_buf[y * w + x] = t;
                            hit_buf[y * w + x] = Some(Hit::Ground { t });
                        }
                    }
                }
            }
            let (band_y0, band_y1) = (r0 as u32, (r0 + rows - 1) as u32);
            for f in &faces {
                if f.y1 < band_y0 || f.y0 > band_y1 {
                    continue;
                }
                let axis = f.axis as usize;
                let (a1, a2) = ((axis + 1) % 3, (axis + 2) % 3);
                let (a1, a2) = if a1 < a2 { (a1, a2) } else { (a2, a1) };
                let face = Face {
                    axis,
                    positive: f.positive,
                };
                for yy in f.y0.max(band_y0)..=f.y1.min(band_y1) {
                    let y = (yy - band_y0) as usize;
                    let row_base = r * Vector3::new(
                        -camera.cx / camera.fx,
                        (yy as f64 - camera.cy) / camera.fy,
                        1.0,
                    );
                    let col = r.column(0) / camera.fx;
                    for xx in f.x0..=f.x1 {
                        let d = row_base + col * xx as f64;
                        let da = d[axis];
                        if da == 0.0 {
                            continue;
                        }
                        let t = (f.plane - origin[axis]) / da;
                        let idx = y * w + xx as usize;
                        if !(t > T_MIN && t < t_buf[idx]) {
                            continue;
                        }
                        let p1 = origin[a1] + t * d[a1];
                        let p2 = origin[a2] + t * d[a2];
                        if p1 < f.lo[0] || p1 > f.hi[0] || p2 < f.lo[1] || p2 > f.hi[1] {
                            continue;
                        }
                        t_buf[idx] = t;
                        hit_buf[idx] = Some(Hit::Box {
                            t,
                            index: f.box_index as usize,
                            face,
                        });
                    }
                }
            }
            let mut cache = None;
            for y in 0..rows {
                let v = (r0 + y) as f64;
                for x in 0..w {
                    let u = x as f64;
                    let idx = y * w + x;
                    let hit = hit_buf[idx];
                    depth_band[idx] = hit.map_or(0.0, |hh| hh.t() as f32);
                    let colour = if ss == 1 {
                        shade(
                            scene,
                            &origin,
                            &dir_of(u, v),
                            hit,
                            &l,
                            light,
                            camera.fx,
                            &mut cache,
                        )
                    } else {
                        let mut acc = [0.0f32; 3];
                        for sj in 0..ss {
                            for si in 0..ss {
                                let du = (si as f64 + 0.5) / ss as f64 - 0.5;
                                let dv = (sj as f64 + 0.5) / ss as f64 - 0.5;
                                let d = dir_of(u + du, v + dv);
                                let hh = scene.intersect(&origin, &d, T_MIN);
                                let fx = camera.fx * ss as f64;
                                let c = shade(scene, &origin, &d, hh, &l, light, fx, &mut cache);
                                acc = [acc[0] + c[0], acc[1] + c[1], acc[2] + c[2]];
                            }
                        }
                        scale(acc, 1.0 / (ss * ss) as f32)
                    };
                    for k in 0..3 {
                        rgb_band[idx * 3 + k] = (colour[k].clamp(0.0, 1.0) * 255.0 + 0.5) as u8;
                    }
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

/// The same image rendered by casting every pixel's ray through the BVH (reference for tests).
pub fn render_ray_cast(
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
    let l = Vector3::new(light.direction[0], light.direction[1], light.direction[2]).normalize();
    rgb.par_chunks_mut(w * 3)
        .zip(depth.par_chunks_mut(w))
        .enumerate()
        .for_each(|(row, (rgb_row, depth_row))| {
            let mut cache = None;
            for col in 0..w {
                let d = r * Vector3::new(
                    (col as f64 - camera.cx) / camera.fx,
                    (row as f64 - camera.cy) / camera.fy,
                    1.0,
                );
                let hit = scene.intersect(&origin, &d, T_MIN);
                depth_row[col] = hit.map_or(0.0, |hh| hh.t() as f32);
                let c = shade(scene, &origin, &d, hit, &l, light, camera.fx, &mut cache);
                for k in 0..3 {
                    rgb_row[col * 3 + k] = (c[k].clamp(0.0, 1.0) * 255.0 + 0.5) as u8;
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

#[allow(clippy::too_many_arguments)]
fn shade(
    scene: &Scene,
    origin: &Vector3<f64>,
    dir: &Vector3<f64>,
    hit: Option<Hit>,
    l: &Vector3<f64>,
    light: &Light,
    fx: f64,
    cache: &mut Option<usize>,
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
            let lit = !scene.render.shadows
                || !scene.occluded_cached(&(p + n * 1e-5), l, 0.0, SHADOW_RANGE_M, cache);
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
