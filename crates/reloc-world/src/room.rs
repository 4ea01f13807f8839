//! The `room` world: a furnished room (7-Scenes-like) with textured walls, floor and ceiling,
//! bookshelves, a table with a chess board, a desk with a screen, a sofa, a cabinet, posters,
//! plants and boxes; hand-held-like smooth trajectories.
//!
//! Layout (metres, up = +z): the room is `[0, sx] x [0, sy] x [0, sz]`; walls, floor and ceiling
//! are boxes outside it. Tall furniture stands along the walls; cameras keep `wall_margin_m` from
//! the walls and move above the low furniture in the middle.

use rand::Rng;
use rand_chacha::ChaCha8Rng;
use reloc_data::Split;
use reloc_geometry::{world_from_cam_from_yaw_pitch_roll, Pose, Vector3, YawPitchRoll};

use crate::bvh::Aabb;
use crate::config::{RoomConfig, WorldConfig};
use crate::material::{Face, Material, PosterStyle, WallPattern};
use crate::plan::{gauss, rng, sequence_light, PlannedFrame, SmoothNoise};
use crate::scene::{Scene, SceneBuilder};
use crate::tex::hsv;
use crate::worlds::World;

/// Thickness of the walls, floor and ceiling (boxes outside the room).
const WALL_THICKNESS_M: f64 = 0.2;

fn plain(b: &mut SceneBuilder, colour: [f32; 3], noise: f32, r: &mut ChaCha8Rng) -> u32 {
    b.material(Material::Plain {
        colour,
        noise,
        feature_m: 0.1,
        seed: r.gen(),
    })
}

/// A table: top and four legs.
fn table(b: &mut SceneBuilder, top: Aabb, leg: f64, m: u32) {
    let z = top.min[2];
    b.add(top, m);
    for (x, y) in [
        (top.min[0] + leg, top.min[1] + leg),
        (top.max[0] - leg, top.min[1] + leg),
        (top.min[0] + leg, top.max[1] - leg),
        (top.max[0] - leg, top.max[1] - leg),
    ] {
        b.add(Aabb::footprint(x, y, 0.0, 0.05, 0.05, z), m);
    }
}

/// A bookshelf against a wall: `outer` is its bounding box, `along_x` whether it runs along x.
fn bookshelf(b: &mut SceneBuilder, r: &mut ChaCha8Rng, outer: Aabb, along_x: bool, shelves: usize) {
    let wood = b.material(Material::Wood {
        seed: r.gen(),
        colour: hsv(
            r.gen_range(0.05..0.1),
            r.gen_range(0.3..0.6),
            r.gen_range(0.3..0.7),
        ),
    });
    let t = 0.025;
    let (a0, a1) = if along_x {
        (outer.min[0], outer.max[0])
    } else {
        (outer.min[1], outer.max[1])
    };
    let (d0, d1) = if along_x {
        (outer.min[1], outer.max[1])
    } else {
        (outer.min[0], outer.max[0])
    };
    let mk = |a0: f64, a1: f64, d0: f64, d1: f64, z0: f64, z1: f64| {
        if along_x {
            Aabb::new([a0, d0, z0], [a1, d1, z1])
        } else {
            Aabb::new([d0, a0, z0], [d1, a1, z1])
        }
    };
    let (z0, z1) = (outer.min[2], outer.max[2]);
    b.add(mk(a0, a0 + t, d0, d1, z0, z1), wood);
    b.add(mk(a1 - t, a1, d0, d1, z0, z1), wood);
    // Back panel on the wall side (the side nearer the wall is the one at the room boundary).
    let wall_at_min = d0 <= 0.01;
    let (b0, b1) = if wall_at_min {
        (d0, d0 + 0.01)
    } else {
        (d1 - 0.01, d1)
    };
    b.add(mk(a0, a1, b0, b1, z0, z1), wood);
    let shelf_h = (z1 - z0) / shelves as f64;
    for s in 0..=shelves {
        let z = z0 + s as f64 * shelf_h;
        b.add(mk(a0, a1, d0, d1, z.max(z0), (z + t).min(z1)), wood);
        if s == shelves {
            break;
        }
        // Books, leaning against the back.
        let mut a = a0 + t + 0.01;
        while a < a1 - t - 0.06 {
            let bw = r.gen_range(0.02..0.07);
            if a + bw > a1 - t {
                break;
            }
            if r.gen_bool(0.08) {
                a += r.gen_range(0.05..0.2);
                continue;
            }
            let bh = r.gen_range(0.55..0.85) * (shelf_h - t);
            let bd = r.gen_range(0.15..0.24f64).min(d1 - d0 - 0.02);
            let colour = hsv(
                r.gen_range(0.0..1.0),
                r.gen_range(0.3..0.85),
                r.gen_range(0.25..0.85),
            );
            let m = plain(b, colour, 0.1, r);
            let (e0, e1) = if wall_at_min {
                (d0 + 0.01, d0 + 0.01 + bd)
            } else {
                (d1 - 0.01 - bd, d1 - 0.01)
            };
            b.add(mk(a, a + bw, e0, e1, z + t, z + t + bh), m);
            a += bw + 0.002;
        }
    }
}

/// Where the window, the door and the desk ended up (posters and boxes keep clear of them).
struct Openings {
    /// x of the window's left edge (south wall).
    window_x: f64,
    /// y of the door's north edge (east wall).
    door_y: f64,
    /// x of the desk's west edge (north wall).
    desk_x: f64,
}

/// The room, step by step. The steps draw from one random stream in a fixed order: reordering
/// them changes every world.
fn build(config: &WorldConfig, cfg: &RoomConfig) -> Scene {
    let mut r = rng(config.seed, 1);
    let mut b = SceneBuilder::default();
    walls(&mut b, &mut r, cfg);
    floor_and_ceiling(&mut b, &mut r, cfg);
    bookshelves(&mut b, &mut r, cfg);
    let (tx, ty) = central_table(&mut b, &mut r, cfg);
    rug(&mut b, &mut r, tx, ty);
    chairs(&mut b, &mut r, cfg, tx, ty);
    let (desk_x, black) = desk(&mut b, &mut r, cfg);
    cabinet_with_plant(&mut b, &mut r, cfg);
    sofa(&mut b, &mut r, cfg);
    let window_x = window_and_radiator(&mut b, &mut r);
    let door_y = door(&mut b, &mut r, cfg, black);
    let openings = Openings {
        window_x,
        door_y,
        desk_x,
    };
    floor_boxes(&mut b, &mut r, cfg, openings.window_x);
    corner_plants(&mut b, &mut r, cfg);
    posters(&mut b, &mut r, cfg, &openings);

    let light = sequence_light(&config.lighting, config.seed, 0);
    b.finish(None, None, light, config.render.clone(), [0.8, 0.8, 0.8])
}

/// The four walls, each its own style (plaster with stripes, plaster with wainscot, brick,
/// tiles), shuffled over the walls.
fn walls(b: &mut SceneBuilder, r: &mut ChaCha8Rng, cfg: &RoomConfig) {
    let [sx, sy, sz] = cfg.size_m;
    let th = WALL_THICKNESS_M;
    let mut wall_styles = [
        (WallPattern::Plaster, true, false),
        (WallPattern::Plaster, false, true),
        (WallPattern::Brick, false, false),
        (WallPattern::Tiles, false, false),
    ];
    // Shuffle which wall gets which style.
    for i in (1..wall_styles.len()).rev() {
        let j = r.gen_range(0..=i);
        wall_styles.swap(i, j);
    }
    let walls = [
        Aabb::new([-th, -th, 0.0], [0.0, sy + th, sz]),
        Aabb::new([sx, -th, 0.0], [sx + th, sy + th, sz]),
        Aabb::new([-th, -th, 0.0], [sx + th, 0.0, sz]),
        Aabb::new([-th, sy, 0.0], [sx + th, sy + th, sz]),
    ];
    for (w, (pattern, stripes, wainscot)) in walls.iter().zip(wall_styles) {
        let colour = match pattern {
            WallPattern::Brick => hsv(
                r.gen_range(0.0..0.08),
                r.gen_range(0.3..0.6),
                r.gen_range(0.45..0.7),
            ),
            WallPattern::Tiles => hsv(
                r.gen_range(0.0..1.0),
                r.gen_range(0.05..0.25),
                r.gen_range(0.7..0.9),
            ),
            _ => hsv(
                r.gen_range(0.0..1.0),
                r.gen_range(0.1..0.35),
                r.gen_range(0.7..0.92),
            ),
        };
        let m = b.material(Material::RoomWall {
            seed: r.gen(),
            colour,
            pattern,
            accent: hsv(
                r.gen_range(0.0..1.0),
                r.gen_range(0.2..0.5),
                r.gen_range(0.4..0.8),
            ),
            stripes,
            wainscot,
        });
        b.add(*w, m);
    }
}

/// Plank floor and tiled ceiling.
fn floor_and_ceiling(b: &mut SceneBuilder, r: &mut ChaCha8Rng, cfg: &RoomConfig) {
    let [sx, sy, sz] = cfg.size_m;
    let th = WALL_THICKNESS_M;
    let floor = b.material(Material::Planks {
        seed: r.gen(),
        colour: hsv(
            r.gen_range(0.06..0.1),
            r.gen_range(0.35..0.6),
            r.gen_range(0.4..0.65),
        ),
        plank_w: r.gen_range(0.12..0.2),
        plank_l: r.gen_range(0.9..1.6),
    });
    b.add(Aabb::new([-th, -th, -th], [sx + th, sy + th, 0.0]), floor);
    let ceiling = b.material(Material::Ceiling {
        seed: r.gen(),
        tile_m: 0.6,
    });
    b.add(
        Aabb::new([-th, -th, sz], [sx + th, sy + th, sz + th]),
        ceiling,
    );
}

/// Bookshelves: west wall, south wall, then smaller ones along the east wall.
fn bookshelves(b: &mut SceneBuilder, r: &mut ChaCha8Rng, cfg: &RoomConfig) {
    let [sx, sy, _] = cfg.size_m;
    if cfg.shelves >= 1 {
        let y0 = r.gen_range(0.4..1.0);
        bookshelf(
            b,
            r,
            Aabb::new([0.0, y0, 0.0], [0.38, y0 + 1.3, 2.0]),
            false,
            5,
        );
    }
    if cfg.shelves >= 2 {
        let x0 = sx - r.gen_range(2.0..2.6);
        bookshelf(
            b,
            r,
            Aabb::new([x0, 0.0, 0.0], [x0 + 1.2, 0.36, 1.7]),
            true,
            4,
        );
    }
    for k in 2..cfg.shelves {
        let y0 = (sy - 1.0 - k as f64 * 1.1).max(0.2);
        bookshelf(
            b,
            r,
            Aabb::new([sx - 0.36, y0, 0.0], [sx, y0 + 0.9, 1.2]),
            false,
            3,
        );
    }
}

/// Central table with a chess board (and pieces), a book stack and a mug; returns its centre.
fn central_table(b: &mut SceneBuilder, r: &mut ChaCha8Rng, cfg: &RoomConfig) -> (f64, f64) {
    let [sx, sy, _] = cfg.size_m;
    let wood = b.material(Material::Wood {
        seed: r.gen(),
        colour: hsv(
            r.gen_range(0.05..0.11),
            r.gen_range(0.3..0.6),
            r.gen_range(0.35..0.7),
        ),
    });
    let (tx, ty) = (
        sx / 2.0 + r.gen_range(-0.3..0.3),
        sy / 2.0 + r.gen_range(-0.3..0.3),
    );
    let top = Aabb::footprint(tx, ty, 0.72, 1.5, 0.9, 0.04);
    table(b, top, 0.06, wood);
    let chess = b.material(Material::Checker {
        a: [0.9, 0.88, 0.8],
        b: [0.15, 0.12, 0.1],
        cells: 8,
        edge: [0.35, 0.2, 0.1],
    });
    b.add(Aabb::footprint(tx - 0.3, ty, 0.76, 0.42, 0.42, 0.02), chess);
    // Chess pieces as small boxes.
    for k in 0..10 {
        let c = if k % 2 == 0 {
            [0.92, 0.9, 0.85]
        } else {
            [0.1, 0.08, 0.07]
        };
        let m = plain(b, c, 0.05, r);
        let px = tx - 0.3 + (r.gen_range(0..8) as f64 - 3.5) * 0.048;
        let py = ty + (r.gen_range(0..8) as f64 - 3.5) * 0.048;
        b.add(
            Aabb::footprint(px, py, 0.78, 0.025, 0.025, r.gen_range(0.03..0.07)),
            m,
        );
    }
    let mut z = 0.76;
    for _ in 0..r.gen_range(2..5) {
        let c = hsv(r.gen_range(0.0..1.0), 0.6, r.gen_range(0.3..0.8));
        let m = plain(b, c, 0.05, r);
        let h = r.gen_range(0.02..0.05);
        b.add(
            Aabb::footprint(
                tx + 0.35 + r.gen_range(-0.03..0.03),
                ty + 0.15,
                z,
                r.gen_range(0.18..0.26),
                r.gen_range(0.13..0.2),
                h,
            ),
            m,
        );
        z += h;
    }
    let mug = plain(b, hsv(r.gen_range(0.0..1.0), 0.5, 0.8), 0.02, r);
    b.add(
        Aabb::footprint(tx + 0.4, ty - 0.2, 0.76, 0.08, 0.08, 0.1),
        mug,
    );
    (tx, ty)
}

/// Rug under the table centred at `(tx, ty)`.
fn rug(b: &mut SceneBuilder, r: &mut ChaCha8Rng, tx: f64, ty: f64) {
    let rug = b.material(Material::Rug {
        seed: r.gen(),
        a: hsv(r.gen_range(0.0..1.0), 0.5, 0.5),
        b: hsv(r.gen_range(0.0..1.0), 0.4, 0.7),
        c: hsv(r.gen_range(0.0..1.0), 0.6, 0.35),
    });
    b.add(Aabb::footprint(tx, ty, 0.0, 2.6, 1.9, 0.01), rug);
}

/// Up to four chairs (`cfg.chairs`) around the table centred at `(tx, ty)`.
fn chairs(b: &mut SceneBuilder, r: &mut ChaCha8Rng, cfg: &RoomConfig, tx: f64, ty: f64) {
    let chair_m = plain(b, hsv(r.gen_range(0.0..1.0), 0.4, 0.45), 0.1, r);
    let seats = [
        (0.0, -0.75, 1.0),
        (0.0, 0.75, -1.0),
        (-1.0, 0.0, 0.0),
        (1.0, 0.0, 0.0),
    ];
    for (i, (dx, dy, back)) in seats.iter().take(cfg.chairs).enumerate() {
        let cx = tx + dx * 1.05 + r.gen_range(-0.1..0.1);
        let cy = ty + dy + if i >= 2 { r.gen_range(-0.2..0.2) } else { 0.0 };
        table(
            b,
            Aabb::footprint(cx, cy, 0.45, 0.44, 0.44, 0.04),
            0.04,
            chair_m,
        );
        let (bx, by, bsx, bsy) = if *back != 0.0 {
            (cx, cy - back * 0.2, 0.44, 0.04)
        } else {
            (cx + dx * 0.2, cy, 0.04, 0.44)
        };
        b.add(Aabb::footprint(bx, by, 0.49, bsx, bsy, 0.45), chair_m);
    }
}

/// Desk with a screen, its stand and a keyboard against the north wall; returns the desk's x and
/// the black plastic material (the door handle reuses it).
fn desk(b: &mut SceneBuilder, r: &mut ChaCha8Rng, cfg: &RoomConfig) -> (f64, u32) {
    let [_, sy, _] = cfg.size_m;
    let dx0 = r.gen_range(0.9..1.4);
    let desk = b.material(Material::Wood {
        seed: r.gen(),
        colour: hsv(0.1, 0.15, r.gen_range(0.6..0.85)),
    });
    table(
        b,
        Aabb::new([dx0, sy - 0.75, 0.72], [dx0 + 1.5, sy - 0.02, 0.76]),
        0.05,
        desk,
    );
    let screen = b.material(Material::Screen {
        seed: r.gen(),
        face: Face {
            axis: 1,
            positive: false,
        },
    });
    let black = plain(b, [0.08, 0.08, 0.09], 0.05, r);
    b.add(
        Aabb::new([dx0 + 0.45, sy - 0.35, 0.9], [dx0 + 1.05, sy - 0.31, 1.26]),
        screen,
    );
    b.add(
        Aabb::footprint(dx0 + 0.75, sy - 0.3, 0.76, 0.06, 0.04, 0.15),
        black,
    );
    b.add(
        Aabb::footprint(dx0 + 0.75, sy - 0.3, 0.76, 0.25, 0.18, 0.015),
        black,
    );
    b.add(
        Aabb::footprint(dx0 + 0.75, sy - 0.55, 0.76, 0.45, 0.15, 0.02),
        black,
    );
    (dx0, black)
}

/// Cabinet with drawers against the north wall, a potted plant on it.
fn cabinet_with_plant(b: &mut SceneBuilder, r: &mut ChaCha8Rng, cfg: &RoomConfig) {
    let [sx, sy, _] = cfg.size_m;
    let cab_x = r.gen_range(3.0..(sx - 1.8).max(3.1));
    let cab = b.material(Material::Drawers {
        colour: hsv(
            r.gen_range(0.0..1.0),
            r.gen_range(0.1..0.4),
            r.gen_range(0.4..0.8),
        ),
        line: [0.15, 0.15, 0.15],
        drawer_h: 0.27,
    });
    b.add(
        Aabb::new([cab_x, sy - 0.5, 0.0], [cab_x + 1.0, sy, 1.08]),
        cab,
    );
    // A plant on the cabinet.
    let pot = plain(b, [0.6, 0.3, 0.2], 0.1, r);
    let leaves = b.material(Material::Leaves {
        seed: r.gen(),
        colour: hsv(0.3, 0.6, 0.4),
    });
    b.add(
        Aabb::footprint(cab_x + 0.75, sy - 0.25, 1.08, 0.18, 0.18, 0.16),
        pot,
    );
    b.add(
        Aabb::footprint(cab_x + 0.75, sy - 0.25, 1.24, 0.3, 0.3, 0.25),
        leaves,
    );
}

/// Sofa along the east wall: seat, back, arms and two cushions.
fn sofa(b: &mut SceneBuilder, r: &mut ChaCha8Rng, cfg: &RoomConfig) {
    let [sx, _, _] = cfg.size_m;
    let sofa_c = hsv(
        r.gen_range(0.0..1.0),
        r.gen_range(0.3..0.7),
        r.gen_range(0.3..0.6),
    );
    let sofa = plain(b, sofa_c, 0.15, r);
    let cushion = plain(
        b,
        [sofa_c[0] * 1.2, sofa_c[1] * 1.2, sofa_c[2] * 1.2],
        0.15,
        r,
    );
    let sy0 = r.gen_range(0.8..1.3);
    b.add(Aabb::new([sx - 0.9, sy0, 0.0], [sx, sy0 + 2.1, 0.42]), sofa);
    b.add(
        Aabb::new([sx - 0.25, sy0, 0.0], [sx, sy0 + 2.1, 0.85]),
        sofa,
    );
    b.add(Aabb::new([sx - 0.9, sy0, 0.0], [sx, sy0 + 0.2, 0.62]), sofa);
    b.add(
        Aabb::new([sx - 0.9, sy0 + 1.9, 0.0], [sx, sy0 + 2.1, 0.62]),
        sofa,
    );
    b.add(
        Aabb::new([sx - 0.85, sy0 + 0.25, 0.42], [sx - 0.3, sy0 + 1.0, 0.52]),
        cushion,
    );
    b.add(
        Aabb::new([sx - 0.85, sy0 + 1.1, 0.42], [sx - 0.3, sy0 + 1.85, 0.52]),
        cushion,
    );
}

/// Window (bright sky, frame, mullion, transom) on the south wall with a radiator below; returns
/// the window's x.
fn window_and_radiator(b: &mut SceneBuilder, r: &mut ChaCha8Rng) -> f64 {
    let wx = r.gen_range(0.9..1.6);
    let sky = b.material(Material::Emissive {
        colour: [0.85, 0.92, 1.0],
    });
    let frame_m = plain(b, [0.93, 0.93, 0.92], 0.02, r);
    b.add(Aabb::new([wx, 0.0, 1.0], [wx + 1.4, 0.02, 2.2]), sky);
    b.add(
        Aabb::new([wx - 0.05, 0.0, 0.95], [wx + 1.45, 0.06, 1.0]),
        frame_m,
    );
    b.add(
        Aabb::new([wx - 0.05, 0.0, 2.2], [wx + 1.45, 0.06, 2.25]),
        frame_m,
    );
    b.add(
        Aabb::new([wx + 0.68, 0.0, 1.0], [wx + 0.72, 0.05, 2.2]),
        frame_m,
    );
    b.add(Aabb::new([wx, 0.0, 1.58], [wx + 1.4, 0.05, 1.62]), frame_m);
    let radiator = b.material(Material::Drawers {
        colour: [0.9, 0.9, 0.88],
        line: [0.7, 0.7, 0.7],
        drawer_h: 0.06,
    });
    b.add(
        Aabb::new([wx + 0.1, 0.0, 0.15], [wx + 1.3, 0.1, 0.75]),
        radiator,
    );
    wx
}

/// Door on the east wall with a handle of material `handle`; returns the door's north edge y.
fn door(b: &mut SceneBuilder, r: &mut ChaCha8Rng, cfg: &RoomConfig, handle: u32) -> f64 {
    let [sx, sy, _] = cfg.size_m;
    let door = b.material(Material::Wood {
        seed: r.gen(),
        colour: hsv(0.08, 0.5, r.gen_range(0.35..0.6)),
    });
    let door_y = sy - r.gen_range(0.9..1.2);
    b.add(
        Aabb::new([sx - 0.04, door_y - 0.9, 0.0], [sx, door_y, 2.05]),
        door,
    );
    b.add(
        Aabb::new(
            [sx - 0.1, door_y - 0.2, 1.0],
            [sx - 0.04, door_y - 0.08, 1.04],
        ),
        handle,
    );
    door_y
}

/// Cardboard boxes (`cfg.floor_boxes`, some stacked) in free corners and along walls; `wx` is
/// the window's x.
fn floor_boxes(b: &mut SceneBuilder, r: &mut ChaCha8Rng, cfg: &RoomConfig, wx: f64) {
    let [sx, sy, _] = cfg.size_m;
    let spots = [
        (0.5, sy - 0.5),
        (sx - 0.5, 0.5),
        (0.45, sy - 1.2),
        (wx + 2.2, 0.45),
        (0.5, 2.6),
        (sx - 0.45, sy - 2.0),
    ];
    for &(x, y) in spots.iter().take(cfg.floor_boxes) {
        let m = plain(
            b,
            hsv(0.08, r.gen_range(0.35..0.5), r.gen_range(0.45..0.65)),
            0.15,
            r,
        );
        let (w, d, h) = (
            r.gen_range(0.3..0.6),
            r.gen_range(0.3..0.5),
            r.gen_range(0.25..0.5),
        );
        b.add(Aabb::footprint(x, y, 0.0, w, d, h), m);
        if r.gen_bool(0.5) {
            b.add(Aabb::footprint(x, y, h, w * 0.7, d * 0.8, h * 0.7), m);
        }
    }
}

/// Potted plants (`cfg.plants`) in the corners: a pot and three tiers of leaves.
fn corner_plants(b: &mut SceneBuilder, r: &mut ChaCha8Rng, cfg: &RoomConfig) {
    let [sx, sy, _] = cfg.size_m;
    let corners = [
        (sx - 0.35, sy - 0.35),
        (0.35, 0.3),
        (sx - 0.35, 0.3),
        (0.35, sy - 0.35),
    ];
    for &(x, y) in corners.iter().take(cfg.plants) {
        let pot = plain(b, hsv(r.gen_range(0.0..0.1), 0.5, 0.5), 0.1, r);
        let leaves = b.material(Material::Leaves {
            seed: r.gen(),
            colour: hsv(r.gen_range(0.22..0.36), 0.6, r.gen_range(0.3..0.5)),
        });
        b.add(Aabb::footprint(x, y, 0.0, 0.32, 0.32, 0.38), pot);
        let mut z = 0.38;
        for k in 0..3 {
            let s = 0.55 - 0.12 * k as f64;
            let h = r.gen_range(0.25..0.4);
            b.add(
                Aabb::footprint(
                    x + r.gen_range(-0.05..0.05),
                    y + r.gen_range(-0.05..0.05),
                    z,
                    s,
                    s,
                    h,
                ),
                leaves,
            );
            z += h * 0.8;
        }
    }
}

/// Posters (`cfg.posters`, at most 200 tries) on the walls at eye height, avoiding each other,
/// the window, the door, the desk's screen and the tall bookshelves.
fn posters(b: &mut SceneBuilder, r: &mut ChaCha8Rng, cfg: &RoomConfig, openings: &Openings) {
    let [sx, sy, sz] = cfg.size_m;
    let Openings {
        window_x: wx,
        door_y,
        desk_x: dx0,
    } = *openings;
    let mut placed: Vec<(usize, f64, f64, f64, f64)> = vec![
        (2, wx - 0.1, wx + 1.5, 0.9, 2.3),
        (1, door_y - 1.0, door_y + 0.1, 0.0, 2.2),
        (3, dx0 + 0.4, dx0 + 1.1, 0.8, 1.3),
    ];
    let mut tries = 0;
    let mut count = 0;
    while count < cfg.posters && tries < 200 {
        tries += 1;
        let wall = r.gen_range(0..4usize);
        let len = if wall < 2 { sy } else { sx };
        let pw = r.gen_range(0.4..1.0);
        let ph = pw * r.gen_range(0.7..1.45);
        let a0 = r.gen_range(0.2..(len - pw - 0.2));
        let z0 = r.gen_range(1.1..(sz - ph - 0.25).max(1.15));
        if placed.iter().any(|&(w, p0, p1, q0, q1)| {
            w == wall && a0 < p1 + 0.1 && a0 + pw > p0 - 0.1 && z0 < q1 + 0.1 && z0 + ph > q0 - 0.1
        }) {
            continue;
        }
        // Not behind the tall bookshelves.
        if (wall == 0 && z0 < 2.05) || (wall == 2 && z0 < 1.75 && a0 + pw > sx - 2.7) {
            continue;
        }
        placed.push((wall, a0, a0 + pw, z0, z0 + ph));
        count += 1;
        let (bx, face) = poster_box(cfg, wall, a0, pw, z0, ph);
        poster(b, r, bx, face);
    }
}

/// The thin box of a poster on wall `wall` (0 west, 1 east, 2 south, 3 north) spanning
/// `a0..a0 + pw` along the wall and `z0..z0 + ph` up, and the face it shows to the room.
fn poster_box(cfg: &RoomConfig, wall: usize, a0: f64, pw: f64, z0: f64, ph: f64) -> (Aabb, Face) {
    let [sx, sy, _] = cfg.size_m;
    match wall {
        0 => (
            Aabb::new([0.0, a0, z0], [0.012, a0 + pw, z0 + ph]),
            Face {
                axis: 0,
                positive: true,
            },
        ),
        1 => (
            Aabb::new([sx - 0.012, a0, z0], [sx, a0 + pw, z0 + ph]),
            Face {
                axis: 0,
                positive: false,
            },
        ),
        2 => (
            Aabb::new([a0, 0.0, z0], [a0 + pw, 0.012, z0 + ph]),
            Face {
                axis: 1,
                positive: true,
            },
        ),
        _ => (
            Aabb::new([a0, sy - 0.012, z0], [a0 + pw, sy, z0 + ph]),
            Face {
                axis: 1,
                positive: false,
            },
        ),
    }
}

/// One poster of a random style and palette in box `bx`, showing `face`.
fn poster(b: &mut SceneBuilder, r: &mut ChaCha8Rng, bx: Aabb, face: Face) {
    let h0 = r.gen_range(0.0..1.0f32);
    let m = b.material(Material::Poster(Box::new(PosterStyle {
        seed: r.gen(),
        kind: r.gen_range(0..4),
        palette: [
            hsv(h0, r.gen_range(0.3..0.8), r.gen_range(0.6..0.95)),
            hsv(h0 + 0.33, r.gen_range(0.4..0.9), r.gen_range(0.4..0.9)),
            hsv(h0 + 0.6, r.gen_range(0.3..0.8), r.gen_range(0.3..0.7)),
            hsv(h0 + 0.15, r.gen_range(0.5..0.9), r.gen_range(0.2..0.6)),
        ],
        face,
    })));
    b.add(bx, m);
}

fn plan(config: &WorldConfig, cfg: &RoomConfig) -> Vec<PlannedFrame> {
    let [sx, sy, _] = cfg.size_m;
    let m = cfg.wall_margin_m;
    let (cx, cy) = (sx / 2.0, sy / 2.0);
    let (rx, ry) = (sx / 2.0 - m, sy / 2.0 - m);
    let mut frames = Vec::new();
    let n_seq = cfg.train_sequences + cfg.test_sequences;
    for seq in 0..n_seq {
        let train = seq < cfg.train_sequences;
        let (n, hr) = if train {
            (cfg.train_frames_per_sequence, cfg.train_height_m)
        } else {
            (cfg.test_frames_per_sequence, cfg.test_height_m)
        };
        let mut r = rng(config.seed, 500 + seq as u64);
        let k = cfg.path_harmonics;
        let px = SmoothNoise::new(&mut r, k, 0.4, 1.6);
        let py = SmoothNoise::new(&mut r, k, 0.4, 1.6);
        let pz = if train {
            SmoothNoise::new(&mut r, 2, 0.3, 1.2)
        } else {
            SmoothNoise::new(&mut r, 3, 1.0, 3.0)
        };
        let yaw_n = SmoothNoise::new(&mut r, 3, 0.5, 2.0);
        let pitch_n = SmoothNoise::new(&mut r, 2, 0.5, 2.5);
        let roll_n = SmoothNoise::new(&mut r, 2, 0.5, 3.0);
        let main_yaw = if train {
            seq as f64 * 360.0 / cfg.train_sequences.max(1) as f64 + r.gen_range(-25.0..25.0)
        } else {
            r.gen_range(0.0..360.0)
        };
        let turns = if train {
            0.0
        } else {
            r.gen_range(0.8..1.5) * if r.gen_bool(0.5) { 1.0 } else { -1.0 }
        };
        let light = sequence_light(&config.lighting, config.seed, seq);
        let name_seq = format!("seq-{:02}", seq + 1);
        for i in 0..n {
            let s = (i as f64 + 0.5) / n as f64;
            let x = cx + rx * px.at(s) / px.bound();
            let y = cy + ry * py.at(s) / py.bound();
            let z = 0.5 * (hr[0] + hr[1]) + 0.5 * (hr[1] - hr[0]) * pz.at(s) / pz.bound();
            let yaw = if train {
                main_yaw + cfg.train_yaw_half_range_deg * yaw_n.at(s) / yaw_n.bound()
            } else {
                main_yaw + 360.0 * turns * s + 40.0 * yaw_n.at(s) / yaw_n.bound()
            } + 0.3 * gauss(&mut r);
            let pitch = cfg.pitch_mean_deg
                + cfg.pitch_amplitude_deg * pitch_n.at(s) / pitch_n.bound()
                + 0.3 * gauss(&mut r);
            let roll =
                cfg.roll_sigma_deg * roll_n.at(s) / roll_n.bound() * 1.4 + 0.2 * gauss(&mut r);
            let q = world_from_cam_from_yaw_pitch_roll(
                &Vector3::z(),
                &YawPitchRoll {
                    yaw_deg: yaw,
                    pitch_deg: pitch,
                    roll_deg: roll,
                },
            );
            frames.push(PlannedFrame {
                name: format!("{name_seq}/frame-{i:06}"),
                sequence: name_seq.clone(),
                sequence_index: seq,
                frame_index: i,
                split: if train { Split::Train } else { Split::Test },
                pose: Pose::new(q, Vector3::new(x, y, z)),
                light,
            });
        }
    }
    frames
}

impl World for RoomConfig {
    fn build(&self, config: &WorldConfig) -> Scene {
        build(config, self)
    }

    fn plan(&self, config: &WorldConfig) -> Vec<PlannedFrame> {
        plan(config, self)
    }
}
