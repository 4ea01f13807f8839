//! The scene description: boxes with materials, an optional ground plane and sky, the default
//! light, and the acceleration structure; [`SceneBuilder`] for the worlds that fill it. Knows no
//! particular world: [`Scene::build`] (the dispatch on the config's world) is in `worlds`.

use nalgebra::Vector3;
use serde::{Deserialize, Serialize};

use crate::bvh::{Aabb, Bvh, Ray};
use crate::config::RenderConfig;
use crate::material::{Face, Material};
use crate::tex::Rgb;

/// A directional light plus ambient light.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Light {
    /// Unit vector towards the light (world frame).
    pub direction: [f64; 3],
    pub intensity: f64,
    pub ambient: f64,
}

impl Light {
    pub fn from_angles(azimuth_deg: f64, elevation_deg: f64, intensity: f64, ambient: f64) -> Self {
        let (sa, ca) = azimuth_deg.to_radians().sin_cos();
        let (se, ce) = elevation_deg.to_radians().sin_cos();
        Self {
            direction: [ce * ca, ce * sa, se],
            intensity,
            ambient,
        }
    }
}

/// An infinite horizontal plane `z = height`, seen from above.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Ground {
    pub height: f64,
    pub material: u32,
}

/// Sky gradient with clouds.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Sky {
    pub horizon: Rgb,
    pub zenith: Rgb,
    pub clouds: f32,
    pub seed: u64,
}

/// A renderable world: boxes, materials, ground, sky, light and render settings.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct Scene {
    pub boxes: Vec<Aabb>,
    /// Material index of each box.
    pub box_material: Vec<u32>,
    pub materials: Vec<Material>,
    pub ground: Option<Ground>,
    /// `None`: rays that miss everything are black (closed room).
    pub sky: Option<Sky>,
    /// Light used by [`crate::render`] (sequences may use their own).
    pub light: Light,
    pub render: RenderConfig,
    /// Colour that distant surfaces fade to (haze).
    pub haze_colour: Rgb,
    bvh: Bvh,
}

/// What a ray hit.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Hit {
    Box { t: f64, index: usize, face: Face },
    Ground { t: f64 },
}

impl Hit {
    pub fn t(&self) -> f64 {
        match self {
            Hit::Box { t, .. } | Hit::Ground { t } => *t,
        }
    }
}

/// Accumulates boxes and materials while a world is being built.
#[derive(Default)]
pub struct SceneBuilder {
    pub boxes: Vec<Aabb>,
    pub box_material: Vec<u32>,
    pub materials: Vec<Material>,
}

impl SceneBuilder {
    pub fn material(&mut self, m: Material) -> u32 {
        self.materials.push(m);
        (self.materials.len() - 1) as u32
    }

    pub fn add(&mut self, b: Aabb, material: u32) {
        self.boxes.push(b);
        self.box_material.push(material);
    }

    pub fn finish(
        self,
        ground: Option<Ground>,
        sky: Option<Sky>,
        light: Light,
        render: RenderConfig,
        haze_colour: Rgb,
    ) -> Scene {
        let bvh = Bvh::build(&self.boxes);
        Scene {
            boxes: self.boxes,
            box_material: self.box_material,
            materials: self.materials,
            ground,
            sky,
            light,
            render,
            haze_colour,
            bvh,
        }
    }
}

impl Scene {
    /// Nearest hit at `t > t_min` of the ray `origin + t dir`.
    pub fn intersect(&self, origin: &Vector3<f64>, dir: &Vector3<f64>, t_min: f64) -> Option<Hit> {
        let mut t_max = f64::INFINITY;
        let mut ground_hit = None;
        if let Some(g) = &self.ground {
            if dir.z < 0.0 && origin.z > g.height {
                let t = (g.height - origin.z) / dir.z;
                if t > t_min {
                    t_max = t;
                    ground_hit = Some(Hit::Ground { t });
                }
            }
        }
        let ray = Ray::new(origin, dir);
        match self.bvh.closest(&self.boxes, &ray, t_min, t_max) {
            Some(h) => Some(Hit::Box {
                t: h.t,
                index: h.index,
                face: Face {
                    axis: h.axis,
                    positive: h.positive,
                },
            }),
            None => ground_hit,
        }
    }

    /// Whether a box blocks the ray at `t_min < t < t_max` (the ground never occludes lights above
    /// it).
    pub fn occluded(
        &self,
        origin: &Vector3<f64>,
        dir: &Vector3<f64>,
        t_min: f64,
        t_max: f64,
    ) -> bool {
        let ray = Ray::new(origin, dir);
        self.bvh.any(&self.boxes, &ray, t_min, t_max)
    }

    /// Like [`Scene::occluded`], trying first the box that occluded the previous query (`cache`,
    /// updated): neighbouring shadowed pixels usually share their occluder.
    pub fn occluded_cached(
        &self,
        origin: &Vector3<f64>,
        dir: &Vector3<f64>,
        t_min: f64,
        t_max: f64,
        cache: &mut Option<usize>,
    ) -> bool {
        let ray = Ray::new(origin, dir);
        if let Some(i) = *cache {
            let (a, b) = ray.slab_t(&self.boxes[i]);
            if a <= b && a > t_min && a < t_max {
                return true;
            }
        }
        match self.bvh.any_index(&self.boxes, &ray, t_min, t_max) {
            Some(i) => {
                *cache = Some(i);
                true
            }
            None => false,
        }
    }

    /// Whether a point lies strictly inside some box (cameras must not).
    pub fn inside_any_box(&self, p: &Vector3<f64>) -> bool {
        self.boxes.iter().any(|b| b.contains(p))
    }
}
