//! The `street` world: a long straight street along +x lined with distinct buildings, and the
//! Cambridge-"Street"-like trajectories (four training walks facing 0°, 90°, 180°, 270°; test
//! walks whose heading sweeps the circle).
//!
//! Layout (metres, up = +z): carriageway `|y| < road_half_width`, parking lanes up to
//! `road_half_width + parking_lane`, raised pavements up to the facades at `|y| = width / 2`,
//! buildings from `x = -25` to `length + 25`, closed at both ends by a building across the street.

use rand::Rng;
use rand_chacha::ChaCha8Rng;
use reloc_data::Split;
use reloc_geometry::{world_from_cam_from_yaw_pitch_roll, Pose, Vector3, YawPitchRoll};

use crate::bvh::Aabb;
use crate::config::{StreetConfig, WorldConfig};
use crate::material::{FacadeStyle, Face, Material, SignStyle, WallPattern};
use crate::plan::{gauss, rng, sequence_light, PlannedFrame, SmoothNoise};
use crate::scene::{Ground, Scene, SceneBuilder, Sky};
use crate::tex::{hsv, Rgb};
use crate::worlds::World;

/// How far the built-up street extends beyond `[0, length]` at each end.
pub const END_EXTENSION_M: f64 = 25.0;

fn rgb_jitter(r: &mut ChaCha8Rng, c: Rgb, amount: f32) -> Rgb {
    let mut j = || 1.0 + r.gen_range(-amount..=amount);
    [c[0] * j(), c[1] * j(), c[2] * j()]
}

fn random_facade(r: &mut ChaCha8Rng, street_face: Face, width: f64, back_row: bool) -> FacadeStyle {
    let pattern = match r.gen_range(0..10) {
        0..=2 => WallPattern::Brick,
        3..=5 => WallPattern::Plaster,
        6 | 7 => WallPattern::Stone,
        8 => WallPattern::Siding,
        _ => WallPattern::Tiles,
    };
    let wall = match pattern {
        WallPattern::Brick => hsv(
            r.gen_range(0.0..0.08),
            r.gen_range(0.4..0.7),
            r.gen_range(0.4..0.7),
        ),
        WallPattern::Plaster => hsv(
            r.gen_range(0.0..1.0),
            r.gen_range(0.08..0.4),
            r.gen_range(0.68..0.93),
        ),
        WallPattern::Stone => hsv(
            r.gen_range(0.07..0.13),
            r.gen_range(0.08..0.28),
            r.gen_range(0.55..0.82),
        ),
        WallPattern::Siding => hsv(
            r.gen_range(0.0..1.0),
            r.gen_range(0.15..0.5),
            r.gen_range(0.45..0.85),
        ),
        WallPattern::Tiles => hsv(
            r.gen_range(0.0..1.0),
            r.gen_range(0.05..0.45),
            r.gen_range(0.5..0.9),
        ),
    };
    let mortar = match pattern {
        WallPattern::Brick => hsv(0.1, 0.08, r.gen_range(0.6..0.8)),
        _ => [wall[0] * 0.75, wall[1] * 0.75, wall[2] * 0.75],
    };
    let frames: [Rgb; 5] = [
        [0.92, 0.92, 0.9],
        [0.15, 0.15, 0.16],
        [0.35, 0.22, 0.12],
        [0.2, 0.3, 0.25],
        [0.55, 0.55, 0.58],
    ];
    let floor_height = r.gen_range(2.9..3.7);
    let window_spacing = r.gen_range(1.9..3.6);
    let window_width = (window_spacing * r.gen_range(0.35..0.7f64)).max(0.7);
    let window_height = (floor_height * r.gen_range(0.4..0.62f64)).max(1.0);
    let shopfront = !back_row && r.gen_bool(0.6);
    let frame_base = frames[r.gen_range(0..frames.len())];
    FacadeStyle {
        seed: r.gen(),
        wall,
        pattern,
        mortar,
        plinth: hsv(r.gen_range(0.0..1.0), 0.1, r.gen_range(0.25..0.55)),
        plinth_height: r.gen_range(0.2..0.8),
        ground_floor_height: if shopfront {
            r.gen_range(3.8..4.6)
        } else {
            r.gen_range(3.1..3.9)
        },
        floor_height,
        window_spacing,
        window_width,
        window_height,
        sill: (floor_height - window_height) * r.gen_range(0.45..0.7),
        frame_width: r.gen_range(0.05..0.14),
        frame_colour: rgb_jitter(r, frame_base, 0.08),
        glass: hsv(
            r.gen_range(0.52..0.64),
            r.gen_range(0.15..0.45),
            r.gen_range(0.22..0.45),
        ),
        band: rgb_jitter(r, [wall[0] * 1.15, wall[1] * 1.15, wall[2] * 1.15], 0.1),
        band_height: if r.gen_bool(0.45) {
            r.gen_range(0.12..0.35)
        } else {
            0.0
        },
        cornice: hsv(r.gen_range(0.0..1.0), 0.1, r.gen_range(0.5..0.9)),
        street_face,
        shopfront,
        shop_colour: hsv(
            r.gen_range(0.0..1.0),
            r.gen_range(0.45..0.85),
            r.gen_range(0.35..0.8),
        ),
        door_u: r.gen_range(1.2..(width - 1.2).max(1.3)),
        door_colour: hsv(
            r.gen_range(0.0..1.0),
            r.gen_range(0.3..0.8),
            r.gen_range(0.2..0.6),
        ),
    }
}

/// One side of the street and the numbers every step on it needs.
struct StreetSide<'a> {
    cfg: &'a StreetConfig,
    /// `+1` north (facades at `y = +w/2`, street face normal -y), `-1` south.
    side: f64,
    /// `|y|` of the facades: half the street width.
    half: f64,
    /// The facades' face towards the street.
    street_face: Face,
    /// Where the built-up street ends (`length + END_EXTENSION_M`).
    x_end: f64,
    /// `|y|` of the kerb: carriageway plus parking lane.
    kerb_y: f64,
    /// Height of the raised pavement.
    kerb: f64,
}

impl<'a> StreetSide<'a> {
    fn new(cfg: &'a StreetConfig, side: f64) -> Self {
        Self {
            cfg,
            side,
            half: cfg.width_m / 2.0,
            street_face: Face {
                axis: 1,
                positive: side < 0.0,
            },
            x_end: cfg.length_m + END_EXTENSION_M,
            kerb_y: cfg.road_half_width_m + cfg.parking_lane_m,
            kerb: cfg.kerb_height_m,
        }
    }
}

/// One side of the street: `side = +1` (north, facades at `y = +w/2`, street face normal -y) or
/// `-1` (south). The steps draw from one random stream in a fixed order: reordering them changes
/// every world.
fn build_side(b: &mut SceneBuilder, r: &mut ChaCha8Rng, cfg: &StreetConfig, side: f64) {
    let s = StreetSide::new(cfg, side);
    front_row(b, r, &s);
    if cfg.back_row {
        back_row(b, r, &s);
    }
    let pole = street_furniture(b, r, &s);
    bus_shelter(b, r, &s, pole);
    parked_cars(b, r, &s);
    pavement(b, r, &s);
}

/// The front row: buildings of random width, height and depth along the whole street, with
/// alleys between some of them.
fn front_row(b: &mut SceneBuilder, r: &mut ChaCha8Rng, s: &StreetSide) {
    let cfg = s.cfg;
    let mut x = -END_EXTENSION_M;
    while x < s.x_end - 2.0 {
        x += front_building(b, r, s, x);
        if r.gen_bool(cfg.alley_probability) {
            x += r.gen_range(cfg.alley_width_m[0]..=cfg.alley_width_m[1]);
        }
    }
}

/// A front-row building plot: where the building stands and the facade numbers its extras
/// (signs, awning, balconies, ledges) line up with.
struct Plot {
    /// `+1` north, `-1` south.
    side: f64,
    /// West end and width along the street.
    x: f64,
    w: f64,
    /// Height and depth (away from the street).
    h: f64,
    depth: f64,
    /// `y` of the facade.
    y0: f64,
    street_face: Face,
    shopfront: bool,
    ground_floor_height: f64,
    floor_height: f64,
    window_spacing: f64,
    window_width: f64,
}

impl Plot {
    /// `x` of facade coordinate `u` along the street face (north face: `u` runs along -x).
    fn x_of_u(&self, u: f64) -> f64 {
        if self.side > 0.0 {
            self.x + self.w - u
        } else {
            self.x + u
        }
    }

    /// `y` at distance `d` in front of the facade, towards the street.
    fn out(&self, d: f64) -> f64 {
        self.y0 - self.side * d
    }
}

/// One front-row building starting at `x`, with its random extras; returns its width.
fn front_building(b: &mut SceneBuilder, r: &mut ChaCha8Rng, s: &StreetSide, x: f64) -> f64 {
    let StreetSide {
        cfg,
        side,
        half,
        street_face,
        x_end,
        ..
    } = *s;
    let w = r
        .gen_range(cfg.building_width_m[0]..=cfg.building_width_m[1])
        .min(x_end - x);
    let h = r.gen_range(cfg.building_height_m[0]..=cfg.building_height_m[1]);
    let depth = r.gen_range(cfg.building_depth_m[0]..=cfg.building_depth_m[1]);
    let y0 = side * half;
    let y1 = side * (half + depth);
    let style = random_facade(r, street_face, w, false);
    let p = Plot {
        side,
        x,
        w,
        h,
        depth,
        y0,
        street_face,
        shopfront: style.shopfront,
        ground_floor_height: style.ground_floor_height,
        floor_height: style.floor_height,
        window_spacing: style.window_spacing,
        window_width: style.window_width,
    };
    let mat = b.material(Material::Facade(Box::new(style)));
    b.add(Aabb::new([x, y0, 0.0], [x + w, y1, h]), mat);
    if p.shopfront && r.gen_bool(0.85) {
        shop_sign(b, r, &p);
    }
    if p.shopfront && r.gen_bool(0.4) {
        awning(b, r, &p);
    }
    if r.gen_bool(0.3) {
        blade_sign(b, r, &p);
    }
    let floors = ((h - p.ground_floor_height - 0.9) / p.floor_height).floor() as i64;
    if floors >= 2 && r.gen_bool(0.35) {
        balconies(b, r, &p, floors);
    }
    if r.gen_bool(0.6) {
        cornice(b, r, &p);
    }
    if r.gen_bool(0.5) {
        rooftop(b, r, &p, half);
    }
    w
}

/// Shop sign on the fascia above the shop windows.
fn shop_sign(b: &mut SceneBuilder, r: &mut ChaCha8Rng, p: &Plot) {
    let (w, y0, gf) = (p.w, p.y0, p.ground_floor_height);
    let sw = r.gen_range(2.0..(w - 1.0).clamp(2.1, 7.0));
    let u0 = r.gen_range(0.5..(w - sw - 0.5).max(0.6));
    let sign = SignStyle {
        seed: r.gen(),
        background: hsv(
            r.gen_range(0.0..1.0),
            r.gen_range(0.4..0.9),
            r.gen_range(0.3..0.9),
        ),
        ink: if r.gen_bool(0.5) {
            [0.96, 0.95, 0.9]
        } else {
            [0.08, 0.08, 0.1]
        },
        edge: hsv(r.gen_range(0.0..1.0), 0.2, r.gen_range(0.2..0.8)),
        face: p.street_face,
        letter_width: r.gen_range(0.3..0.5),
    };
    let m = b.material(Material::Sign(Box::new(sign)));
    let (xa, xb) = (p.x_of_u(u0), p.x_of_u(u0 + sw));
    b.add(
        Aabb::new([xa, y0, gf - 0.85], [xb, p.out(0.12), gf - 0.2]),
        m,
    );
}

/// Striped awning over the shop windows.
fn awning(b: &mut SceneBuilder, r: &mut ChaCha8Rng, p: &Plot) {
    let (x, w, y0, gf) = (p.x, p.w, p.y0, p.ground_floor_height);
    let a = hsv(
        r.gen_range(0.0..1.0),
        r.gen_range(0.5..0.9),
        r.gen_range(0.4..0.85),
    );
    let m = b.material(Material::Awning {
        a,
        b: [0.93, 0.92, 0.88],
        stripe_m: r.gen_range(0.2..0.45),
    });
    b.add(
        Aabb::new(
            [x + 0.4, y0, gf - 1.1],
            [x + w - 0.4, p.out(r.gen_range(1.0..1.6)), gf - 0.95],
        ),
        m,
    );
}

/// Blade sign sticking out perpendicular to the facade.
fn blade_sign(b: &mut SceneBuilder, r: &mut ChaCha8Rng, p: &Plot) {
    let (w, gf) = (p.w, p.ground_floor_height);
    let sign = SignStyle {
        seed: r.gen(),
        background: hsv(r.gen_range(0.0..1.0), 0.7, r.gen_range(0.4..0.9)),
        ink: [0.97, 0.97, 0.95],
        edge: [0.1, 0.1, 0.1],
        face: Face {
            axis: 0,
            positive: true,
        },
        letter_width: 0.18,
    };
    let m = b.material(Material::Sign(Box::new(sign)));
    let xs = p.x_of_u(r.gen_range(0.6..(w - 0.6).max(0.7)));
    b.add(
        Aabb::new(
            [xs - 0.04, p.out(0.1), gf + 0.2],
            [xs + 0.04, p.out(0.95), gf + 0.9],
        ),
        m,
    );
}

/// Balconies (slab and railing) in front of every or every other window column, on the upper
/// `floors - 1` floors.
fn balconies(b: &mut SceneBuilder, r: &mut ChaCha8Rng, p: &Plot, floors: i64) {
    let (w, y0, gf) = (p.w, p.y0, p.ground_floor_height);
    let (window_spacing, floor_h, window_w) = (p.window_spacing, p.floor_height, p.window_width);
    let rail = b.material(Material::Plain {
        colour: hsv(r.gen_range(0.0..1.0), 0.15, r.gen_range(0.15..0.8)),
        noise: 0.05,
        feature_m: 0.5,
        seed: r.gen(),
    });
    let n_cols = ((w - 0.6) / window_spacing).floor().max(0.0) as i64;
    let margin = (w - n_cols as f64 * window_spacing) / 2.0;
    let every = r.gen_range(1..=2);
    for f in 1..floors {
        for c in (0..n_cols).step_by(every) {
            let uc = margin + (c as f64 + 0.5) * window_spacing;
            let (xa, xb) = (
                p.x_of_u(uc - window_w / 2.0 - 0.3),
                p.x_of_u(uc + window_w / 2.0 + 0.3),
            );
            let z = gf + f as f64 * floor_h;
            b.add(
                Aabb::new([xa, y0, z - 0.05], [xb, p.out(0.9), z + 0.1]),
                rail,
            );
            b.add(
                Aabb::new([xa, p.out(0.85), z + 0.1], [xb, p.out(0.9), z + 1.0]),
                rail,
            );
        }
    }
}

/// Cornice ledge below the roof line.
fn cornice(b: &mut SceneBuilder, r: &mut ChaCha8Rng, p: &Plot) {
    let (x, w, h, y0) = (p.x, p.w, p.h, p.y0);
    let m = b.material(Material::Plain {
        colour: hsv(r.gen_range(0.0..1.0), 0.08, r.gen_range(0.55..0.9)),
        noise: 0.08,
        feature_m: 1.0,
        seed: r.gen(),
    });
    b.add(
        Aabb::new([x - 0.1, y0, h - 0.55], [x + w + 0.1, p.out(0.35), h - 0.3]),
        m,
    );
}

/// Rooftop structure on the roof; `half` is the facades' `|y|`.
fn rooftop(b: &mut SceneBuilder, r: &mut ChaCha8Rng, p: &Plot, half: f64) {
    let (side, x, w, h, depth) = (p.side, p.x, p.w, p.h, p.depth);
    let m = b.material(Material::Plain {
        colour: hsv(r.gen_range(0.0..1.0), 0.1, r.gen_range(0.3..0.7)),
        noise: 0.1,
        feature_m: 1.0,
        seed: r.gen(),
    });
    let rw = r.gen_range(2.0..(w * 0.6).max(2.1));
    let rx = x + r.gen_range(0.5..(w - rw - 0.5).max(0.6));
    let ry = side * (half + r.gen_range(2.0..(depth - 2.0).max(2.1)));
    b.add(
        Aabb::footprint(rx + rw / 2.0, ry, h, rw, 2.5, r.gen_range(1.5..3.5)),
        m,
    );
}

/// Back row: taller buildings behind, seen above the front row and through alleys.
fn back_row(b: &mut SceneBuilder, r: &mut ChaCha8Rng, s: &StreetSide) {
    let StreetSide {
        cfg,
        side,
        half,
        street_face,
        x_end,
        ..
    } = *s;
    let street_face_back = street_face;
    let mut x = -END_EXTENSION_M - 10.0;
    while x < x_end + 10.0 {
        let w = r.gen_range(12.0..30.0);
        let h = r.gen_range(cfg.building_height_m[1] * 0.8..cfg.building_height_m[1] * 1.8);
        let y0 = side * (half + cfg.building_depth_m[1] + r.gen_range(4.0..10.0));
        let style = random_facade(r, street_face_back, w, true);
        let m = b.material(Material::Facade(Box::new(style)));
        b.add(
            Aabb::new(
                [x, y0, 0.0],
                [x + w, y0 + side * r.gen_range(10.0..16.0), h],
            ),
            m,
        );
        x += w + r.gen_range(0.0..4.0);
    }
}

/// The materials street furniture shares.
struct FurnitureMaterials {
    pole: u32,
    lamp: u32,
    trunk: u32,
}

/// Street furniture on the pavement: a lamp post every `lamp_spacing_m` (staggered between the
/// sides), and between each lamp and the next a tree, or sometimes a bench or a bin. Returns the
/// pole material (the bus shelter reuses it).
fn street_furniture(b: &mut SceneBuilder, r: &mut ChaCha8Rng, s: &StreetSide) -> u32 {
    let StreetSide {
        cfg,
        side,
        x_end,
        kerb_y,
        ..
    } = *s;
    let pole = b.material(Material::Plain {
        colour: [0.16, 0.2, 0.18],
        noise: 0.05,
        feature_m: 0.5,
        seed: r.gen(),
    });
    let lamp = b.material(Material::Emissive {
        colour: [0.95, 0.93, 0.8],
    });
    let trunk = b.material(Material::Plain {
        colour: [0.3, 0.22, 0.15],
        noise: 0.2,
        feature_m: 0.15,
        seed: r.gen(),
    });
    let mats = FurnitureMaterials { pole, lamp, trunk };
    let offset = if side > 0.0 {
        0.0
    } else {
        cfg.lamp_spacing_m / 2.0
    };
    let mut k = 0;
    loop {
        let lx = -END_EXTENSION_M + 5.0 + offset + k as f64 * cfg.lamp_spacing_m;
        if lx > x_end - 3.0 {
            break;
        }
        k += 1;
        lamp_post(b, s, &mats, lx, side * (kerb_y + 0.5));
        // Tree between this lamp and the next.
        if r.gen_bool(cfg.tree_probability) {
            tree(b, r, s, &mats, lx);
        } else if r.gen_bool(0.4) {
            bench_or_bin(b, r, s, &mats, lx);
        }
    }
    pole
}

/// A lamp post at `(lx, ly)`: pole, arm over the road, lamp.
fn lamp_post(b: &mut SceneBuilder, s: &StreetSide, mats: &FurnitureMaterials, lx: f64, ly: f64) {
    let (side, kerb) = (s.side, s.kerb);
    let FurnitureMaterials { pole, lamp, .. } = *mats;
    b.add(Aabb::footprint(lx, ly, kerb, 0.16, 0.16, 5.6), pole);
    b.add(
        Aabb::new(
            [lx - 0.05, ly, 5.5 + kerb],
            [lx + 0.05, ly - side * 1.3, 5.62 + kerb],
        ),
        pole,
    );
    b.add(
        Aabb::new(
            [lx - 0.2, ly - side * 1.0, 5.3 + kerb],
            [lx + 0.2, ly - side * 1.5, 5.5 + kerb],
        ),
        lamp,
    );
}

/// A tree (trunk and two crowns) between the lamp at `lx` and the next.
fn tree(
    b: &mut SceneBuilder,
    r: &mut ChaCha8Rng,
    s: &StreetSide,
    mats: &FurnitureMaterials,
    lx: f64,
) {
    let StreetSide {
        cfg,
        side,
        kerb_y,
        kerb,
        ..
    } = *s;
    let trunk = mats.trunk;
    let tx = lx + cfg.lamp_spacing_m * r.gen_range(0.35..0.65);
    let ty = side * (kerb_y + 1.3);
    let leaves = b.material(Material::Leaves {
        seed: r.gen(),
        colour: hsv(
            r.gen_range(0.22..0.36),
            r.gen_range(0.45..0.75),
            r.gen_range(0.25..0.5),
        ),
    });
    let th = r.gen_range(2.4..3.2);
    let cw = r.gen_range(2.4..3.4);
    b.add(Aabb::footprint(tx, ty, kerb, 0.28, 0.28, th + 0.5), trunk);
    b.add(
        Aabb::footprint(tx, ty, kerb + th, cw, cw, r.gen_range(1.4..2.0)),
        leaves,
    );
    b.add(
        Aabb::footprint(
            tx + r.gen_range(-0.3..0.3),
            ty,
            kerb + th + 1.3,
            cw * 0.7,
            cw * 0.7,
            1.3,
        ),
        leaves,
    );
}

/// A bench (against the facades) or a bin (at the kerb) between the lamp at `lx` and the next.
fn bench_or_bin(
    b: &mut SceneBuilder,
    r: &mut ChaCha8Rng,
    s: &StreetSide,
    mats: &FurnitureMaterials,
    lx: f64,
) {
    let StreetSide {
        cfg,
        side,
        half,
        kerb_y,
        kerb,
        ..
    } = *s;
    let pole = mats.pole;
    let bx = lx + cfg.lamp_spacing_m * r.gen_range(0.3..0.7);
    let m = b.material(Material::Plain {
        colour: hsv(
            r.gen_range(0.0..1.0),
            r.gen_range(0.2..0.6),
            r.gen_range(0.2..0.5),
        ),
        noise: 0.1,
        feature_m: 0.2,
        seed: r.gen(),
    });
    if r.gen_bool(0.5) {
        let by = side * (half - 1.2);
        b.add(Aabb::footprint(bx, by, kerb + 0.42, 1.8, 0.5, 0.06), m);
        b.add(
            Aabb::footprint(bx, by + side * 0.22, kerb + 0.42, 1.8, 0.06, 0.5),
            m,
        );
        b.add(Aabb::footprint(bx - 0.8, by, kerb, 0.08, 0.45, 0.42), pole);
        b.add(Aabb::footprint(bx + 0.8, by, kerb, 0.08, 0.45, 0.42), pole);
    } else {
        b.add(
            Aabb::footprint(bx, side * (kerb_y + 0.6), kerb, 0.5, 0.5, 0.95),
            m,
        );
    }
}

/// One bus shelter per side (roof of material `pole`, glass back), with an advertisement panel.
fn bus_shelter(b: &mut SceneBuilder, r: &mut ChaCha8Rng, s: &StreetSide, pole: u32) {
    let StreetSide {
        cfg,
        side,
        kerb_y,
        kerb,
        ..
    } = *s;
    let sx = r.gen_range(20.0..(cfg.length_m - 20.0).max(21.0));
    let sy = side * (kerb_y + 1.6);
    let glass = b.material(Material::Glass {
        seed: r.gen(),
        tint: [0.45, 0.55, 0.6],
    });
    b.add(Aabb::footprint(sx, sy, kerb + 2.4, 4.0, 1.6, 0.12), pole);
    b.add(
        Aabb::footprint(sx, sy + side * 0.75, kerb, 4.0, 0.05, 2.4),
        glass,
    );
    let ad = b.material(Material::Poster(Box::new(crate::material::PosterStyle {
        seed: r.gen(),
        kind: r.gen_range(0..4),
        palette: [
            hsv(r.gen_range(0.0..1.0), 0.6, 0.9),
            hsv(r.gen_range(0.0..1.0), 0.7, 0.7),
            hsv(r.gen_range(0.0..1.0), 0.5, 0.5),
            hsv(r.gen_range(0.0..1.0), 0.8, 0.4),
        ],
        face: Face {
            axis: 0,
            positive: true,
        },
    })));
    b.add(
        Aabb::footprint(sx + 2.05, sy, kerb + 0.2, 0.1, 1.2, 1.8),
        ad,
    );
}

/// Parked cars in the 6 m bays of the parking lane (none near crossings).
fn parked_cars(b: &mut SceneBuilder, r: &mut ChaCha8Rng, s: &StreetSide) {
    let StreetSide {
        cfg, side, x_end, ..
    } = *s;
    let mut bay = 0;
    loop {
        let cx = 1.0 + 3.0 + bay as f64 * 6.0 - END_EXTENSION_M + 1.0;
        if cx > x_end - 4.0 {
            break;
        }
        bay += 1;
        if cfg.crossings_x_m.iter().any(|c| (c - cx).abs() < 7.0)
            || !r.gen_bool(cfg.parked_car_probability)
        {
            continue;
        }
        let cy = side * (cfg.road_half_width_m + cfg.parking_lane_m / 2.0);
        parked_car(b, r, cx, cy);
    }
}

/// One car (body, glasshouse, four tyres) in the bay centred at `(cx, cy)`.
fn parked_car(b: &mut SceneBuilder, r: &mut ChaCha8Rng, cx: f64, cy: f64) {
    let colour = hsv(
        r.gen_range(0.0..1.0),
        r.gen_range(0.0..0.8),
        r.gen_range(0.15..0.9),
    );
    let body = b.material(Material::Plain {
        colour,
        noise: 0.04,
        feature_m: 0.6,
        seed: r.gen(),
    });
    let len = r.gen_range(3.8..4.8);
    let wid = r.gen_range(1.65..1.85);
    let bh = r.gen_range(0.65..0.85);
    let cx = cx + r.gen_range(-0.4..0.4);
    b.add(Aabb::footprint(cx, cy, 0.3, len, wid, bh), body);
    let glass = b.material(Material::Glass {
        seed: r.gen(),
        tint: [0.12, 0.14, 0.17],
    });
    let cl = len * r.gen_range(0.45..0.6);
    b.add(
        Aabb::footprint(
            cx + r.gen_range(-0.3..0.2),
            cy,
            0.3 + bh,
            cl,
            wid - 0.15,
            r.gen_range(0.4..0.55),
        ),
        glass,
    );
    let tyre = b.material(Material::Plain {
        colour: [0.06, 0.06, 0.06],
        noise: 0.0,
        feature_m: 1.0,
        seed: 0,
    });
    for (dx, dy) in [(-1.0, -1.0), (-1.0, 1.0), (1.0, -1.0), (1.0, 1.0)] {
        b.add(
            Aabb::footprint(
                cx + dx * (len / 2.0 - 0.7),
                cy + dy * (wid / 2.0 - 0.05),
                0.0,
                0.62,
                0.22,
                0.62,
            ),
            tyre,
        );
    }
}

/// Raised pavement (kerb), from the parking lane to the facades.
fn pavement(b: &mut SceneBuilder, r: &mut ChaCha8Rng, s: &StreetSide) {
    let StreetSide {
        side,
        half,
        x_end,
        kerb_y,
        kerb,
        ..
    } = *s;
    let paving = b.material(Material::Pavement {
        seed: r.gen(),
        tile_m: r.gen_range(0.35..0.6),
        colour: hsv(
            r.gen_range(0.05..0.12),
            r.gen_range(0.03..0.15),
            r.gen_range(0.55..0.7),
        ),
        grout: [0.38, 0.37, 0.35],
        kerb: [0.62, 0.62, 0.6],
    });
    // In 10 m pieces: one long box would make every BVH node along the street overlap it.
    let mut px = -END_EXTENSION_M - 1.0;
    while px < x_end + 1.0 {
        let px1 = (px + 10.0).min(x_end + 1.0);
        b.add(
            Aabb::new([px, side * kerb_y, 0.0], [px1, side * half, kerb]),
            paving,
        );
        px = px1;
    }
}

/// The street: both sides, the end buildings, the road and the sky.
fn build(config: &WorldConfig, cfg: &StreetConfig) -> Scene {
    let mut r = rng(config.seed, 1);
    let mut b = SceneBuilder::default();
    build_side(&mut b, &mut r, cfg, 1.0);
    build_side(&mut b, &mut r, cfg, -1.0);
    end_buildings(&mut b, &mut r, cfg);
    let road = b.material(Material::Road {
        seed: r.gen(),
        road_half_width: cfg.road_half_width_m,
        parking_lane: cfg.parking_lane_m,
        crossings_x: cfg.crossings_x_m.clone(),
    });
    let light = sequence_light(&config.lighting, config.seed, 0);
    let horizon = [0.8, 0.85, 0.92];
    b.finish(
        Some(Ground {
            height: 0.0,
            material: road,
        }),
        Some(Sky {
            horizon,
            zenith: [0.32, 0.52, 0.86],
            clouds: 0.7,
            seed: r.gen(),
        }),
        light,
        config.render.clone(),
        horizon,
    )
}

/// Buildings across both ends of the street, closing it.
fn end_buildings(b: &mut SceneBuilder, r: &mut ChaCha8Rng, cfg: &StreetConfig) {
    for (x0, x1, normal_positive) in [
        (-END_EXTENSION_M - 16.0, -END_EXTENSION_M, true),
        (
            cfg.length_m + END_EXTENSION_M,
            cfg.length_m + END_EXTENSION_M + 16.0,
            false,
        ),
    ] {
        let w = cfg.width_m + 2.0 * (cfg.building_depth_m[1] + 20.0);
        let style = random_facade(
            r,
            Face {
                axis: 0,
                positive: normal_positive,
            },
            w,
            false,
        );
        let m = b.material(Material::Facade(Box::new(style)));
        let h = r.gen_range(cfg.building_height_m[0]..=cfg.building_height_m[1]) + 6.0;
        b.add(Aabb::new([x0, -w / 2.0, 0.0], [x1, w / 2.0, h]), m);
    }
}

fn yaw_pose(centre: Vector3<f64>, yaw: f64, pitch: f64, roll: f64) -> Pose {
    let q = world_from_cam_from_yaw_pitch_roll(
        &Vector3::z(),
        &YawPitchRoll {
            yaw_deg: yaw,
            pitch_deg: pitch,
            roll_deg: roll,
        },
    );
    Pose::new(q, centre)
}

fn plan(config: &WorldConfig, cfg: &StreetConfig) -> Vec<PlannedFrame> {
    let mut frames = Vec::new();
    let x0 = cfg.walk_margin_m;
    let x1 = cfg.length_m - cfg.walk_margin_m;
    let n_train = cfg.train_sequences.len();
    let mut push_walk = |seq: usize,
                         split: Split,
                         n: usize,
                         lateral: f64,
                         reverse: bool,
                         yaw_of: &dyn Fn(f64, &mut ChaCha8Rng) -> f64| {
        let mut r = rng(config.seed, 100 + seq as u64);
        let wander = SmoothNoise::new(&mut r, 2, 1.0, 4.0);
        let step = (x1 - x0) / n.max(1) as f64;
        let light = sequence_light(&config.lighting, config.seed, seq);
        let name_seq = format!("seq{}", seq + 1);
        for i in 0..n {
            let s = (i as f64 + 0.5) / n as f64;
            let along = if reverse { 1.0 - s } else { s };
            let x = x0 + along * (x1 - x0) + gauss(&mut r) * 0.12 * step.min(1.0);
            let y = lateral + cfg.lateral_wander_m * wander.at(s) / wander.bound();
            let z = cfg.camera_height_m + gauss(&mut r) * cfg.camera_height_sigma_m;
            let yaw = yaw_of(s, &mut r);
            let pitch = cfg.pitch_mean_deg + gauss(&mut r) * cfg.pitch_sigma_deg;
            let roll = gauss(&mut r) * cfg.roll_sigma_deg;
            frames.push(PlannedFrame {
                name: format!("{name_seq}/frame{:05}", i + 1),
                sequence: name_seq.clone(),
                sequence_index: seq,
                frame_index: i,
                split,
                pose: yaw_pose(Vector3::new(x, y, z), yaw, pitch, roll),
                light,
            });
        }
    };
    for (k, t) in cfg.train_sequences.iter().enumerate() {
        let mut jr = rng(config.seed, 200 + k as u64);
        let smooth = SmoothNoise::new(&mut jr, 3, 2.0, 12.0);
        let sigma = cfg.train_yaw_sigma_deg;
        let mode = t.yaw_deg;
        let yaw_of = move |s: f64, r: &mut ChaCha8Rng| {
            mode + sigma * std::f64::consts::FRAC_1_SQRT_2 * (smooth.at(s) + gauss(r))
        };
        push_walk(
            k,
            Split::Train,
            cfg.train_frames_per_sequence,
            t.lateral_offset_m,
            k % 2 == 1,
            &yaw_of,
        );
    }
    for (k, t) in cfg.test_sequences.iter().enumerate() {
        let mut jr = rng(config.seed, 300 + k as u64);
        let wobble = SmoothNoise::new(&mut jr, 2, 3.0, 9.0);
        let amp = cfg.test_yaw_wobble_deg;
        let (start, turns) = (t.yaw_start_deg, t.yaw_turns);
        let yaw_of = move |s: f64, r: &mut ChaCha8Rng| {
            start + 360.0 * turns * s + amp * wobble.at(s) / wobble.bound() + gauss(r)
        };
        push_walk(
            n_train + k,
            Split::Test,
            cfg.test_frames_per_sequence,
            t.lateral_offset_m,
            k % 2 == 1,
            &yaw_of,
        );
    }
    frames
}

impl World for StreetConfig {
    fn build(&self, config: &WorldConfig) -> Scene {
        build(config, self)
    }

    fn plan(&self, config: &WorldConfig) -> Vec<PlannedFrame> {
        plan(config, self)
    }
}
