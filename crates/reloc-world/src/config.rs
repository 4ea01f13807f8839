//! The generating configuration of a world: every parameter, serde-serialisable, with
//! `Default` = the preset. [`WorldConfig::preset`] gives the two presets by name.

use reloc_geometry::PinholeCamera;
use serde::{Deserialize, Serialize};

use crate::WorldError;

/// Everything that determines a generated dataset (together with the crate version).
///
/// The same config (seed included) always gives byte-identical output files.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct WorldConfig {
    /// Dataset name written to the manifest (`street` / `room` for the presets).
    pub name: String,
    /// Seed of everything random: buildings, furniture, textures, trajectories, lighting.
    pub seed: u64,
    /// Image width in pixels.
    pub width: u32,
    /// Image height in pixels.
    pub height: u32,
    /// Focal length as a fraction of the width: `fx = fy = focal_factor * width`; the principal
    /// point is the image centre `((w-1)/2, (h-1)/2)` (pixel centres at integers).
    pub focal_factor: f64,
    /// Metres per unit of the 16-bit depth PNGs (depths `>= 65535 * scale` and sky become 0).
    pub depth_scale_m: f64,
    pub render: RenderConfig,
    pub lighting: LightingConfig,
    /// Which world and its own parameters.
    pub world: WorldKind,
}

/// The world proper.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum WorldKind {
    Street(StreetConfig),
    Room(RoomConfig),
}

/// Renderer settings.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RenderConfig {
    /// Colour samples per pixel along each axis (1 = one ray through the pixel centre, 2 = 2x2
    /// supersampling). Depth always comes from the pixel-centre ray, so it stays exact.
    pub supersample: u32,
    /// Cast shadow rays towards the sun / key light.
    pub shadows: bool,
    /// Distance over which colours fade to the horizon colour (`1 - exp(-d / haze)`); 0 = off.
    pub haze_distance_m: f64,
    /// Box-filter procedural textures over the pixel footprint (less aliasing at distance).
    pub texture_filtering: bool,
}

impl Default for RenderConfig {
    fn default() -> Self {
        Self {
            supersample: 1,
            shadows: true,
            haze_distance_m: 700.0,
            texture_filtering: true,
        }
    }
}

/// Lighting: a directional light ("sun" outdoors, key light indoors) plus ambient light; drawn
/// per sequence uniformly from the given ranges when `vary_per_sequence`, else the midpoints.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LightingConfig {
    pub vary_per_sequence: bool,
    /// Azimuth of the light direction (counter-clockwise from +x), degrees.
    pub sun_azimuth_deg: [f64; 2],
    /// Elevation of the light above the horizon, degrees.
    pub sun_elevation_deg: [f64; 2],
    /// Directional intensity (multiplies albedo × max(0, n·l)).
    pub sun_intensity: [f64; 2],
    /// Ambient intensity (multiplies albedo).
    pub ambient: [f64; 2],
}

impl LightingConfig {
    pub fn street() -> Self {
        Self {
            vary_per_sequence: true,
            sun_azimuth_deg: [110.0, 160.0],
            sun_elevation_deg: [30.0, 55.0],
            sun_intensity: [0.6, 0.8],
            ambient: [0.42, 0.52],
        }
    }

    pub fn room() -> Self {
        Self {
            vary_per_sequence: true,
            sun_azimuth_deg: [0.0, 360.0],
            sun_elevation_deg: [45.0, 75.0],
            sun_intensity: [0.30, 0.45],
            ambient: [0.60, 0.75],
        }
    }
}

impl Default for LightingConfig {
    fn default() -> Self {
        Self::street()
    }
}

/// One training walk of the street: the camera faces one predominant direction.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StreetTrainSequence {
    /// Predominant yaw (0 = along +x, 90 = towards the +y facade), degrees.
    pub yaw_deg: f64,
    /// Mean lateral position `y` of the walk (street centre line is `y = 0`), metres.
    pub lateral_offset_m: f64,
}

/// One test walk of the street: the heading sweeps the full circle.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StreetTestSequence {
    /// Mean lateral position `y` of the walk, metres.
    pub lateral_offset_m: f64,
    /// Yaw at the start of the walk, degrees.
    pub yaw_start_deg: f64,
    /// Full turns of the heading over the walk (negative = clockwise).
    pub yaw_turns: f64,
}

/// The Cambridge "Street" situation (paper Sec. 3.1): a long straight street along +x lined
/// with distinct buildings; training walks each face one of four directions 90° apart, test
/// walks turn through the full circle.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StreetConfig {
    /// Length of the built-up street along +x (from x = 0), metres.
    pub length_m: f64,
    /// Facade-to-facade width (facades at `y = ±width/2`), metres.
    pub width_m: f64,
    /// Half width of the carriageway (lane edge lines at `y = ±road_half_width`), metres.
    pub road_half_width_m: f64,
    /// Width of the parking lane between carriageway and kerb, metres.
    pub parking_lane_m: f64,
    /// Height of the raised pavement (kerb), metres.
    pub kerb_height_m: f64,
    /// Range of building frontage widths, metres.
    pub building_width_m: [f64; 2],
    /// Range of building heights, metres.
    pub building_height_m: [f64; 2],
    /// Range of building depths (away from the street), metres.
    pub building_depth_m: [f64; 2],
    /// Probability of an alley after each building.
    pub alley_probability: f64,
    /// Range of alley widths, metres.
    pub alley_width_m: [f64; 2],
    /// A second, taller row of buildings behind each side (skyline, seen through alleys).
    pub back_row: bool,
    /// Spacing of street lamps along each pavement, metres.
    pub lamp_spacing_m: f64,
    /// Probability of a tree in each lamp interval.
    pub tree_probability: f64,
    /// Probability that a 6 m parking bay holds a car.
    pub parked_car_probability: f64,
    /// Positions along x of zebra crossings, metres.
    pub crossings_x_m: Vec<f64>,

    /// Training walks (one per predominant direction).
    pub train_sequences: Vec<StreetTrainSequence>,
    pub train_frames_per_sequence: usize,
    /// Standard deviation of the yaw jitter about the predominant direction, degrees.
    pub train_yaw_sigma_deg: f64,
    /// Test walks.
    pub test_sequences: Vec<StreetTestSequence>,
    pub test_frames_per_sequence: usize,
    /// Slow wobble of the test heading on top of the sweep (amplitude), degrees.
    pub test_yaw_wobble_deg: f64,
    /// Walks run along x from `walk_margin_m` to `length_m - walk_margin_m`.
    pub walk_margin_m: f64,
    /// Amplitude of the slow lateral wander of a walk about its offset, metres.
    pub lateral_wander_m: f64,
    /// Mean camera height above the road, metres.
    pub camera_height_m: f64,
    pub camera_height_sigma_m: f64,
    /// Mean pitch (positive looks up), degrees.
    pub pitch_mean_deg: f64,
    pub pitch_sigma_deg: f64,
    pub roll_sigma_deg: f64,
}

impl Default for StreetConfig {
    fn default() -> Self {
        Self {
            length_m: 300.0,
            width_m: 20.0,
            road_half_width_m: 3.5,
            parking_lane_m: 2.0,
            kerb_height_m: 0.12,
            building_width_m: [8.0, 22.0],
            building_height_m: [9.0, 24.0],
            building_depth_m: [10.0, 16.0],
            alley_probability: 0.2,
            alley_width_m: [3.0, 8.0],
            back_row: true,
            lamp_spacing_m: 24.0,
            tree_probability: 0.5,
            parked_car_probability: 0.45,
            crossings_x_m: vec![60.0, 150.0, 240.0],
            train_sequences: vec![
                StreetTrainSequence {
                    yaw_deg: 0.0,
                    lateral_offset_m: -1.5,
                },
                StreetTrainSequence {
                    yaw_deg: 90.0,
                    lateral_offset_m: -2.5,
                },
                StreetTrainSequence {
                    yaw_deg: 180.0,
                    lateral_offset_m: 1.5,
                },
                StreetTrainSequence {
                    yaw_deg: 270.0,
                    lateral_offset_m: 2.5,
                },
            ],
            train_frames_per_sequence: 400,
            train_yaw_sigma_deg: 4.0,
            test_sequences: vec![
                StreetTestSequence {
                    lateral_offset_m: 0.0,
                    yaw_start_deg: 20.0,
                    yaw_turns: 4.0,
                },
                StreetTestSequence {
                    lateral_offset_m: -0.8,
                    yaw_start_deg: 200.0,
                    yaw_turns: -3.5,
                },
            ],
            test_frames_per_sequence: 300,
            test_yaw_wobble_deg: 12.0,
            walk_margin_m: 8.0,
            lateral_wander_m: 0.5,
            camera_height_m: 1.7,
            camera_height_sigma_m: 0.04,
            pitch_mean_deg: 2.0,
            pitch_sigma_deg: 2.0,
            roll_sigma_deg: 1.5,
        }
    }
}

/// The 7-Scenes situation: one furnished room, hand-held-like sequences.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RoomConfig {
    /// Room size along x, y, z (floor at z = 0, corner at the origin), metres.
    pub size_m: [f64; 3],
    /// Bookshelves along the walls.
    pub shelves: usize,
    /// Posters on the walls.
    pub posters: usize,
    /// Chairs around the table.
    pub chairs: usize,
    /// Cardboard boxes on the floor.
    pub floor_boxes: usize,
    /// Potted plants.
    pub plants: usize,
    /// Cameras keep at least this distance from the walls, metres.
    pub wall_margin_m: f64,
    pub train_sequences: usize,
    pub train_frames_per_sequence: usize,
    pub test_sequences: usize,
    pub test_frames_per_sequence: usize,
    /// Camera height range of training sequences, metres.
    pub train_height_m: [f64; 2],
    /// Camera height range of test sequences (wider: elevation changes), metres.
    pub test_height_m: [f64; 2],
    /// Half range of the heading sweep of a training sequence about its main direction, degrees.
    pub train_yaw_half_range_deg: f64,
    /// Mean pitch (negative looks down), degrees.
    pub pitch_mean_deg: f64,
    /// Amplitude of the pitch variation, degrees.
    pub pitch_amplitude_deg: f64,
    pub roll_sigma_deg: f64,
    /// Number of sinusoid harmonics of the smooth random paths.
    pub path_harmonics: usize,
}

impl Default for RoomConfig {
    fn default() -> Self {
        Self {
            size_m: [6.0, 5.0, 3.0],
            shelves: 2,
            posters: 7,
            chairs: 3,
            floor_boxes: 4,
            plants: 2,
            wall_margin_m: 1.3,
            train_sequences: 4,
            train_frames_per_sequence: 300,
            test_sequences: 2,
            test_frames_per_sequence: 300,
            train_height_m: [1.3, 1.7],
            test_height_m: [1.1, 1.9],
            train_yaw_half_range_deg: 70.0,
            pitch_mean_deg: -15.0,
            pitch_amplitude_deg: 12.0,
            roll_sigma_deg: 3.0,
            path_harmonics: 3,
        }
    }
}

impl Default for WorldConfig {
    /// The `street` preset.
    fn default() -> Self {
        Self {
            name: "street".into(),
            seed: 0,
            width: 320,
            height: 180,
            focal_factor: 0.9,
            depth_scale_m: 0.005,
            render: RenderConfig::default(),
            lighting: LightingConfig::street(),
            world: WorldKind::Street(StreetConfig::default()),
        }
    }
}

impl WorldConfig {
    /// The preset names accepted by [`WorldConfig::preset`].
    pub const PRESETS: [&'static str; 2] = ["street", "room"];

    /// A preset by name: `street` or `room`.
    pub fn preset(name: &str) -> Option<WorldConfig> {
        match name {
            "street" => Some(Self::default()),
            "room" => Some(Self {
                name: "room".into(),
                seed: 0,
                width: 320,
                height: 240,
                // 7-Scenes: f = 585 px at 640 px width.
                focal_factor: 585.0 / 640.0,
                depth_scale_m: 0.001,
                render: RenderConfig {
                    haze_distance_m: 0.0,
                    ..RenderConfig::default()
                },
                lighting: LightingConfig::room(),
                world: WorldKind::Room(RoomConfig::default()),
            }),
            _ => None,
        }
    }

    /// Same config with another seed.
    pub fn with_seed(mut self, seed: u64) -> Self {
        self.seed = seed;
        self
    }

    /// Same config with another image size (the focal length follows the width).
    pub fn with_size(mut self, width: u32, height: u32) -> Self {
        self.width = width;
        self.height = height;
        self
    }

    /// Same config with other frame counts per training and per test sequence.
    pub fn with_frames_per_sequence(mut self, train: usize, test: usize) -> Self {
        match &mut self.world {
            WorldKind::Street(s) => {
                s.train_frames_per_sequence = train;
                s.test_frames_per_sequence = test;
            }
            WorldKind::Room(r) => {
                r.train_frames_per_sequence = train;
                r.test_frames_per_sequence = test;
            }
        }
        self
    }

    /// The pinhole camera of every frame.
    pub fn camera(&self) -> PinholeCamera {
        let f = self.focal_factor * self.width as f64;
        PinholeCamera {
            width: self.width,
            height: self.height,
            fx: f,
            fy: f,
            cx: (self.width as f64 - 1.0) / 2.0,
            cy: (self.height as f64 - 1.0) / 2.0,
        }
    }

    /// Total frames (train, test).
    pub fn frame_counts(&self) -> (usize, usize) {
        match &self.world {
            WorldKind::Street(s) => (
                s.train_sequences.len() * s.train_frames_per_sequence,
                s.test_sequences.len() * s.test_frames_per_sequence,
            ),
            WorldKind::Room(r) => (
                r.train_sequences * r.train_frames_per_sequence,
                r.test_sequences * r.test_frames_per_sequence,
            ),
        }
    }

    /// Check the numbers describe something renderable.
    pub fn validate(&self) -> Result<(), WorldError> {
        let bad = |m: String| Err(WorldError::InvalidConfig(m));
        if self.width == 0 || self.height == 0 || self.width > 16384 || self.height > 16384 {
            return bad(format!("image size {}x{}", self.width, self.height));
        }
        if !(self.focal_factor.is_finite() && self.focal_factor > 0.0) {
            return bad(format!("focal_factor {}", self.focal_factor));
        }
        if !(self.depth_scale_m.is_finite() && self.depth_scale_m > 0.0) {
            return bad(format!("depth_scale_m {}", self.depth_scale_m));
        }
        if !(1..=4).contains(&self.render.supersample) {
            return bad(format!(
                "render.supersample {} (must be 1..=4)",
                self.render.supersample
            ));
        }
        let ranges = [
            (
                "lighting.sun_elevation_deg",
                self.lighting.sun_elevation_deg,
            ),
            ("lighting.sun_intensity", self.lighting.sun_intensity),
            ("lighting.ambient", self.lighting.ambient),
            ("lighting.sun_azimuth_deg", self.lighting.sun_azimuth_deg),
        ];
        for (name, [a, b]) in ranges {
            if !(a.is_finite() && b.is_finite() && a <= b) {
                return bad(format!("{name} [{a}, {b}]"));
            }
        }
        match &self.world {
            WorldKind::Street(s) => {
                if !(s.length_m > 2.0 * s.walk_margin_m && s.width_m > 0.0) {
                    return bad(format!(
                        "street length {} m / width {} m / walk margin {} m",
                        s.length_m, s.width_m, s.walk_margin_m
                    ));
                }
                if s.road_half_width_m + s.parking_lane_m >= s.width_m / 2.0 {
                    return bad("carriageway and parking lane wider than the street".into());
                }
                for (name, [a, b]) in [
                    ("building_width_m", s.building_width_m),
                    ("building_height_m", s.building_height_m),
                    ("building_depth_m", s.building_depth_m),
                    ("alley_width_m", s.alley_width_m),
                ] {
                    if !(a > 0.0 && a <= b && b.is_finite()) {
                        return bad(format!("street.{name} [{a}, {b}]"));
                    }
                }
                if s.lamp_spacing_m.is_nan() || s.lamp_spacing_m <= 1.0 {
                    return bad(format!("street.lamp_spacing_m {}", s.lamp_spacing_m));
                }
            }
            WorldKind::Room(r) => {
                if r.size_m.iter().any(|v| !(v.is_finite() && *v >= 2.0)) {
                    return bad(format!("room.size_m {:?}", r.size_m));
                }
                if r.wall_margin_m.is_nan() || 2.0 * r.wall_margin_m >= r.size_m[0].min(r.size_m[1])
                {
                    return bad(format!("room.wall_margin_m {}", r.wall_margin_m));
                }
                for (name, [a, b]) in [
                    ("train_height_m", r.train_height_m),
                    ("test_height_m", r.test_height_m),
                ] {
                    if !(a > 0.0 && a <= b && b < r.size_m[2]) {
                        return bad(format!("room.{name} [{a}, {b}]"));
                    }
                }
            }
        }
        let (train, test) = self.frame_counts();
        if train + test == 0 {
            return bad("no frames".into());
        }
        Ok(())
    }
}
