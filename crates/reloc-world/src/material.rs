//! Procedural materials, evaluated at the hit point. Each takes the hit point, the face hit
//! (axis and outward sign), the box (for face-local coordinates) and the pixel footprint `fp`
//! in metres (for filtering), and returns an albedo (or an emitted colour).

use nalgebra::Vector3;
use serde::{Deserialize, Serialize};

use crate::bvh::Aabb;
use crate::tex::{
    cell, detail, fbm, ffloor, frame, hash2, mix, noise, pulse, rand2, range, scale, Rgb,
};

/// Which face of a box was hit: normal axis (0 = x, 1 = y, 2 = z) and outward sign.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct Face {
    pub axis: usize,
    pub positive: bool,
}

impl Face {
    pub fn normal(&self) -> Vector3<f64> {
        let mut n = Vector3::zeros();
        n[self.axis] = if self.positive { 1.0 } else { -1.0 };
        n
    }
}

/// Face-local coordinates: for vertical faces `u` runs left-to-right as seen from outside
/// (world up +z), `v` is height above the box bottom; for horizontal faces `(u, v) = (x, y)`
/// relative to the box minimum. Also returns the face width and height.
pub fn face_uv(p: &Vector3<f64>, face: Face, b: &Aabb) -> (f64, f64, f64, f64) {
    match (face.axis, face.positive) {
        // Outward +y: right when looking at it is -x.
        (1, true) => (b.max[0] - p.x, p.z - b.min[2], b.size(0), b.size(2)),
        (1, false) => (p.x - b.min[0], p.z - b.min[2], b.size(0), b.size(2)),
        (0, true) => (p.y - b.min[1], p.z - b.min[2], b.size(1), b.size(2)),
        (0, false) => (b.max[1] - p.y, p.z - b.min[2], b.size(1), b.size(2)),
        _ => (p.x - b.min[0], p.y - b.min[1], b.size(0), b.size(1)),
    }
}

/// Wall surface patterns of facades and room walls.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum WallPattern {
    Plaster,
    Brick,
    Stone,
    Siding,
    Tiles,
}

/// One building's facade: each building draws its own.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct FacadeStyle {
    pub seed: u64,
    pub wall: Rgb,
    pub pattern: WallPattern,
    pub mortar: Rgb,
    pub plinth: Rgb,
    pub plinth_height: f64,
    pub ground_floor_height: f64,
    pub floor_height: f64,
    pub window_spacing: f64,
    pub window_width: f64,
    pub window_height: f64,
    pub sill: f64,
    pub frame_width: f64,
    pub frame_colour: Rgb,
    pub glass: Rgb,
    /// Horizontal band between floors: colour and height (0 = none).
    pub band: Rgb,
    pub band_height: f64,
    pub cornice: Rgb,
    /// The face (axis, sign) that fronts the street: doors and shop windows only there.
    pub street_face: Face,
    pub shopfront: bool,
    pub shop_colour: Rgb,
    /// Door centre along the street face (`u`), metres.
    pub door_u: f64,
    pub door_colour: Rgb,
}

/// Shop sign with letter-like glyphs.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SignStyle {
    pub seed: u64,
    pub background: Rgb,
    pub ink: Rgb,
    pub edge: Rgb,
    pub face: Face,
    pub letter_width: f64,
}

/// A poster or painting on a room wall.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PosterStyle {
    pub seed: u64,
    pub kind: u8,
    pub palette: [Rgb; 4],
    pub face: Face,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "type", rename_all = "snake_case")]
pub enum Material {
    /// Uniform colour with value-noise variation of the given amplitude and feature size.
    Plain {
        colour: Rgb,
        noise: f32,
        feature_m: f64,
        seed: u64,
    },
    Facade(Box<FacadeStyle>),
    Sign(Box<SignStyle>),
    /// Striped awning fabric (stripes along `u`).
    Awning {
        a: Rgb,
        b: Rgb,
        stripe_m: f64,
    },
    /// Paving slabs on top, kerb stone on the sides.
    Pavement {
        seed: u64,
        tile_m: f64,
        colour: Rgb,
        grout: Rgb,
        kerb: Rgb,
    },
    /// The street's ground plane: asphalt with lane markings, parking bays, crossings.
    Road {
        seed: u64,
        road_half_width: f64,
        parking_lane: f64,
        crossings_x: Vec<f64>,
    },
    Leaves {
        seed: u64,
        colour: Rgb,
    },
    /// Car / shelter glass: dark, slightly varying.
    Glass {
        seed: u64,
        tint: Rgb,
    },
    /// Room wall: a base pattern, skirting board, optional dado rail and wainscot.
    RoomWall {
        seed: u64,
        colour: Rgb,
        pattern: WallPattern,
        accent: Rgb,
        stripes: bool,
        wainscot: bool,
    },
    /// Wooden floor planks.
    Planks {
        seed: u64,
        colour: Rgb,
        plank_w: f64,
        plank_l: f64,
    },
    /// Ceiling tiles with light panels (emissive).
    Ceiling {
        seed: u64,
        tile_m: f64,
    },
    Poster(Box<PosterStyle>),
    /// Wood with grain along the longest horizontal axis.
    Wood {
        seed: u64,
        colour: Rgb,
    },
    /// Chess board / checker on the top face.
    Checker {
        a: Rgb,
        b: Rgb,
        cells: u32,
        edge: Rgb,
    },
    /// Cabinet with drawer outlines on its vertical faces.
    Drawers {
        colour: Rgb,
        line: Rgb,
        drawer_h: f64,
    },
    /// A screen: "windows" of colour on its front face.
    Screen {
        seed: u64,
        face: Face,
    },
    /// Rug with concentric borders and a motif grid.
    Rug {
        seed: u64,
        a: Rgb,
        b: Rgb,
        c: Rgb,
    },
    /// Emits its colour (not lit).
    Emissive {
        colour: Rgb,
    },
}

/// Albedo and whether it is emitted light (not shaded).
pub struct Surface {
    pub colour: Rgb,
    pub emissive: bool,
}

fn lit(colour: Rgb) -> Surface {
    Surface {
        colour,
        emissive: false,
    }
}

impl Material {
    pub fn eval(&self, p: &Vector3<f64>, face: Face, b: &Aabb, fp: f64) -> Surface {
        match self {
            Material::Plain {
                colour,
                noise: amp,
                feature_m,
                seed,
            } => {
                let (u, v, _, _) = face_uv(p, face, b);
                let n = noise(*seed, u, v, *feature_m, fp);
                lit(scale(*colour, 1.0 + 2.0 * amp * n))
            }
            Material::Facade(s) => lit(facade(s, p, face, b, fp)),
            Material::Sign(s) => lit(sign(s, p, face, b, fp)),
            Material::Awning { a, b: c, stripe_m } => {
                let (u, _, _, _) = face_uv(p, face, b);
                let u = if face.axis == 2 { p.x + p.y } else { u };
                lit(mix(*a, *c, pulse(u, 2.0 * stripe_m, 0.0, *stripe_m, fp)))
            }
            Material::Pavement {
                seed,
                tile_m,
                colour,
                grout,
                kerb,
            } => {
                if face.axis != 2 {
                    let n = noise(*seed, p.x + p.y, p.z, 0.3, fp);
                    return lit(scale(*kerb, 1.0 + 0.3 * n));
                }
                let (x, y) = (p.x, p.y);
                // Running bond: every other row offset by half a tile.
                let row = cell(y, *tile_m, 0.0);
                let off = if row % 2 == 0 { 0.0 } else { tile_m * 0.5 };
                let col = cell(x, *tile_m * 1.5, off);
                let k = detail(fp, *tile_m);
                let var = (rand2(*seed, col, row) - 0.5) * 0.22 * k;
                let base = scale(*colour, 1.0 + var + 0.25 * fbm(*seed ^ 3, x, y, 1.5, 2, fp));
                let g = 0.025;
                let gx = pulse(x, tile_m * 1.5, off - g / 2.0, g, fp);
                let gy = pulse(y, *tile_m, -g / 2.0, g, fp);
                let line = 1.0 - (1.0 - gx) * (1.0 - gy);
                lit(mix(base, *grout, line))
            }
            Material::Road {
                seed,
                road_half_width,
                parking_lane,
                crossings_x,
            } => lit(road(
                *seed,
                *road_half_width,
                *parking_lane,
                crossings_x,
                p,
                fp,
            )),
            Material::Leaves { seed, colour } => {
                let (u, v, _, _) = face_uv(p, face, b);
                let n1 = noise(*seed, u, v, 0.25, fp);
                let n2 = noise(*seed ^ 9, u, v, 0.9, fp);
                let shade = 1.0 + 0.9 * n1 + 0.6 * n2;
                lit(scale(*colour, shade.max(0.2)))
            }
            Material::Glass { seed, tint } => {
                let (u, v, _, _) = face_uv(p, face, b);
                let streak = noise(*seed, u * 0.5 + v, v * 0.2, 0.4, fp);
                lit(scale(*tint, 1.0 + 0.8 * streak))
            }
            Material::RoomWall {
                seed,
                colour,
                pattern,
                accent,
                stripes,
                wainscot,
            } => lit(room_wall(
                *seed, *colour, *pattern, *accent, *stripes, *wainscot, p, face, b, fp,
            )),
            Material::Planks {
                seed,
                colour,
                plank_w,
                plank_l,
            } => {
                let row = cell(p.y, *plank_w, 0.0);
                let off = rand2(*seed, row, 7) as f64 * plank_l;
                let col = cell(p.x, *plank_l, off);
                let k = detail(fp, *plank_w);
                let var = (rand2(*seed, col, row) - 0.5) * 0.3 * k;
                let grain = noise(*seed ^ 5, p.x * 0.15, p.y * 4.0, 0.06, fp);
                let base = scale(*colour, 1.0 + var + 0.5 * grain);
                let gy = pulse(p.y, *plank_w, -0.003, 0.006, fp);
                let gx = pulse(p.x, *plank_l, off - 0.003, 0.006, fp);
                let line = 1.0 - (1.0 - gy) * (1.0 - gx);
                lit(mix(base, scale(*colour, 0.45), line))
            }
            Material::Ceiling { seed, tile_m } => {
                let ci = cell(p.x, *tile_m, 0.0);
                let cj = cell(p.y, *tile_m, 0.0);
                let grid = 1.0
                    - (1.0 - pulse(p.x, *tile_m, -0.01, 0.02, fp))
                        * (1.0 - pulse(p.y, *tile_m, -0.01, 0.02, fp));
                let light = ci.rem_euclid(3) == 1 && cj.rem_euclid(3) == 1;
                if light && grid < 0.5 {
                    let _ = seed;
                    return Surface {
                        colour: [1.0, 0.98, 0.92],
                        emissive: true,
                    };
                }
                let n = noise(*seed, p.x, p.y, 0.1, fp);
                lit(mix(
                    scale([0.88, 0.88, 0.86], 1.0 + 0.1 * n),
                    [0.6, 0.6, 0.6],
                    grid,
                ))
            }
            Material::Poster(s) => lit(poster(s, p, face, b, fp)),
            Material::Wood { seed, colour } => {
                let along_x = b.size(0) >= b.size(1);
                let (a, c) = if along_x {
                    (p.x, p.y + p.z)
                } else {
                    (p.y, p.x + p.z)
                };
                let grain = fbm(*seed, a * 0.2, c * 6.0, 0.05, 2, fp);
                let rings = noise(*seed ^ 1, a * 0.05, c * 1.5, 0.02, fp);
                lit(scale(*colour, 1.0 + 0.5 * grain + 0.3 * rings))
            }
            Material::Checker {
                a,
                b: c,
                cells,
                edge,
            } => {
                if face.axis != 2 {
                    return lit(*edge);
                }
                let (u, v, w, h) = face_uv(p, face, b);
                let m = 0.04 * w.min(h);
                let n = *cells as f64;
                let (cw, ch) = ((w - 2.0 * m) / n, (h - 2.0 * m) / n);
                let inside = range(u, m, w - m, fp) * range(v, m, h - m, fp);
                let su = pulse(u, 2.0 * cw, m, cw, fp);
                let sv = pulse(v, 2.0 * ch, m, ch, fp);
                let chk = su * sv + (1.0 - su) * (1.0 - sv);
                lit(mix(*edge, mix(*c, *a, chk), inside))
            }
            Material::Drawers {
                colour,
                line,
                drawer_h,
            } => {
                if face.axis == 2 {
                    return lit(*colour);
                }
                let (u, v, w, _) = face_uv(p, face, b);
                let l = pulse(v, *drawer_h, -0.01, 0.02, fp);
                let handle = range(u, w / 2.0 - 0.08, w / 2.0 + 0.08, fp)
                    * pulse(v, *drawer_h, drawer_h * 0.5 - 0.015, 0.03, fp);
                let c = mix(*colour, *line, l);
                lit(mix(c, [0.75, 0.75, 0.78], handle))
            }
            Material::Screen { seed, face: f } => {
                if face != *f {
                    return lit([0.08, 0.08, 0.09]);
                }
                let (u, v, w, h) = face_uv(p, face, b);
                let m = 0.02;
                let inside = range(u, m, w - m, fp) * range(v, m, h - m, fp);
                let mut c: Rgb = [0.15, 0.35, 0.55];
                for k in 0..4i64 {
                    let x0 = rand2(*seed, k, 0) as f64 * (w * 0.6);
                    let y0 = rand2(*seed, k, 1) as f64 * (h * 0.6);
                    let ww = w * (0.25 + 0.3 * rand2(*seed, k, 2) as f64);
                    let hh = h * (0.25 + 0.3 * rand2(*seed, k, 3) as f64);
                    let cov = range(u, x0, x0 + ww, fp) * range(v, y0, y0 + hh, fp);
                    let wc = crate::tex::hsv(rand2(*seed, k, 4), 0.3, 0.95);
                    c = mix(c, wc, cov);
                    let bar = range(u, x0, x0 + ww, fp) * range(v, y0 + hh - 0.02, y0 + hh, fp);
                    c = mix(c, [0.3, 0.3, 0.35], bar);
                }
                Surface {
                    colour: mix([0.05, 0.05, 0.06], c, inside),
                    emissive: true,
                }
            }
            Material::Rug { seed, a, b: c2, c } => {
                let (u, v, w, h) = face_uv(p, face, b);
                let du = u.min(w - u);
                let dv = v.min(h - v);
                let d = du.min(dv);
                let band = pulse(d, 0.3, 0.05, 0.12, fp);
                let motif_u = pulse(u, 0.25, 0.0, 0.12, fp);
                let motif_v = pulse(v, 0.25, 0.06, 0.12, fp);
                let inner = if d > 0.45 { motif_u * motif_v } else { 0.0 };
                let fuzz = noise(*seed, u, v, 0.02, fp);
                let col = mix(mix(*a, *c2, band), *c, inner);
                lit(scale(col, 1.0 + 0.4 * fuzz))
            }
            Material::Emissive { colour } => Surface {
                colour: *colour,
                emissive: true,
            },
        }
    }
}

fn wall_pattern(
    seed: u64,
    pattern: WallPattern,
    wall: Rgb,
    mortar: Rgb,
    u: f64,
    v: f64,
    fp: f64,
) -> Rgb {
    match pattern {
        WallPattern::Plaster => {
            let n = fbm(seed, u, v, 1.2, 2, fp);
            scale(wall, 1.0 + 0.18 * n)
        }
        WallPattern::Brick => {
            let (ch, bl) = (0.075, 0.225);
            let row = cell(v, ch, 0.0);
            let off = if row % 2 == 0 { 0.0 } else { bl * 0.5 };
            let col = cell(u, bl, off);
            let k = detail(fp, ch);
            let var = (rand2(seed, col, row) - 0.5) * 0.35 * k;
            let base = scale(wall, 1.0 + var + 0.15 * fbm(seed ^ 2, u, v, 2.0, 2, fp));
            let m = 0.011;
            let lh = pulse(v, ch, -m / 2.0, m, fp);
            let lv = pulse(u, bl, off - m / 2.0, m, fp);
            mix(base, mortar, 1.0 - (1.0 - lh) * (1.0 - lv))
        }
        WallPattern::Stone => {
            let (ch, bl) = (0.42, 0.85);
            let row = cell(v, ch, 0.0);
            let off = rand2(seed, row, 3) as f64 * bl;
            let col = cell(u, bl, off);
            let k = detail(fp, ch);
            let var = (rand2(seed, col, row) - 0.5) * 0.2 * k;
            let base = scale(wall, 1.0 + var + 0.2 * fbm(seed ^ 4, u, v, 0.5, 3, fp));
            let m = 0.02;
            let lh = pulse(v, ch, -m / 2.0, m, fp);
            let lv = pulse(u, bl, off - m / 2.0, m, fp);
            mix(base, mortar, 1.0 - (1.0 - lh) * (1.0 - lv))
        }
        WallPattern::Siding => {
            let s = 0.22;
            let l = pulse(v, s, 0.0, 0.025, fp);
            let base = scale(wall, 1.0 + 0.12 * fbm(seed, u, v, 1.0, 2, fp));
            mix(base, scale(wall, 0.7), l)
        }
        WallPattern::Tiles => {
            let s = 0.3;
            let k = detail(fp, s);
            let var = (rand2(seed, cell(u, s, 0.0), cell(v, s, 0.0)) - 0.5) * 0.15 * k;
            let base = scale(wall, 1.0 + var);
            let m = 0.012;
            let lh = pulse(v, s, -m / 2.0, m, fp);
            let lv = pulse(u, s, -m / 2.0, m, fp);
            mix(base, mortar, 1.0 - (1.0 - lh) * (1.0 - lv))
        }
    }
}

fn glass_colour(s: &FacadeStyle, col: i64, floor: i64, v_in: f64, fp: f64) -> Rgb {
    let h = hash2(s.seed ^ 0xABCD, col, floor);
    let r = crate::tex::unit(h);
    let k = detail(fp, s.window_spacing * 0.5);
    let mut g = s.glass;
    // Per-window variation: reflections, curtains, blinds, lit rooms.
    let varied = if r < 0.25 {
        // Curtains in the lower part.
        let curtain = crate::tex::hsv(crate::tex::unit(hash64h(h)), 0.35, 0.75);
        mix(g, curtain, if v_in < 0.65 { 1.0 } else { 0.0 })
    } else if r < 0.35 {
        [0.95, 0.85, 0.55]
    } else if r < 0.5 {
        scale(g, 0.55)
    } else if r < 0.6 {
        // Blinds.
        mix(g, [0.85, 0.85, 0.8], 0.7)
    } else {
        // Sky reflection gradient.
        mix(scale(g, 0.8), scale(g, 1.35), v_in as f32)
    };
    g = mix(mix(g, scale(g, 0.9), 0.5), varied, k);
    g
}

fn hash64h(h: u64) -> u64 {
    crate::tex::hash64(h ^ 0x5555)
}

fn facade(s: &FacadeStyle, p: &Vector3<f64>, face: Face, b: &Aabb, fp: f64) -> Rgb {
    if face.axis == 2 {
        // Roof.
        let n = fbm(s.seed ^ 11, p.x, p.y, 2.0, 2, fp);
        return scale([0.32, 0.31, 0.30], 1.0 + 0.3 * n);
    }
    let (u, v, w, h) = face_uv(p, face, b);
    let mut c = wall_pattern(s.seed, s.pattern, s.wall, s.mortar, u, v, fp);
    // Weathering: streaks darker towards the bottom and under windows.
    let dirt = noise(s.seed ^ 17, u * 0.7, v * 0.15, 2.0, fp);
    c = scale(
        c,
        1.0 + 0.25 * dirt - 0.08 * (1.0 - (v / h).min(1.0) as f32),
    );
    // Plinth.
    c = mix(c, s.plinth, range(v, -1.0, s.plinth_height, fp));
    // Cornice at the top.
    c = mix(c, s.cornice, range(v, h - 0.6, h + 1.0, fp));
    let is_street = face == s.street_face;
    let gf = s.ground_floor_height;
    // Bands between floors.
    if s.band_height > 0.0 && v > gf - 0.5 {
        let band = pulse(v - gf, s.floor_height, -s.band_height, s.band_height, fp)
            * range(v, gf - 0.5, h - 0.7, fp);
        c = mix(c, s.band, band);
    }
    // Upper-floor windows.
    let n_cols = ffloor((w - 0.6) / s.window_spacing).max(0.0);
    if n_cols >= 1.0 && v > gf - 0.1 {
        let margin = (w - n_cols * s.window_spacing) / 2.0;
        let col = cell(u, s.window_spacing, margin);
        let fv = v - gf;
        let floor = cell(fv, s.floor_height, 0.0);
        let u0 = margin + col as f64 * s.window_spacing + (s.window_spacing - s.window_width) / 2.0;
        let v0 = gf + floor as f64 * s.floor_height + s.sill;
        let in_cols = range(u, margin, w - margin, fp);
        let in_rows = range(v, gf, h - 0.9, fp);
        let (outer, inner) = frame(
            u,
            v,
            (u0, u0 + s.window_width),
            (v0, v0 + s.window_height),
            s.frame_width,
            fp,
        );
        // At large footprints the per-cell rectangle is replaced by the pulse-train average.
        let k = detail(fp, s.window_width * 0.5);
        let avg_u = pulse(
            u,
            s.window_spacing,
            margin + (s.window_spacing - s.window_width) / 2.0,
            s.window_width,
            fp,
        );
        let avg_v = pulse(fv, s.floor_height, s.sill, s.window_height, fp);
        let outer = (outer * k + avg_u * avg_v * (1.0 - k)) * in_cols * in_rows;
        let inner = (inner * k + avg_u * avg_v * 0.8 * (1.0 - k)) * in_cols * in_rows;
        let v_in = ((v - v0) / s.window_height).clamp(0.0, 1.0);
        c = mix(c, s.frame_colour, outer);
        c = mix(c, glass_colour(s, col, floor, v_in, fp), inner);
        // Sill shadow line under each window.
        let sill = range(u, u0 - 0.05, u0 + s.window_width + 0.05, fp)
            * range(v, v0 - 0.08, v0, fp)
            * in_cols
            * in_rows;
        c = mix(c, scale(s.frame_colour, 0.8), sill * k);
    }
    if is_street && v < gf {
        if s.shopfront {
            let sw = 3.6;
            let n = ffloor((w - 1.0) / sw).max(1.0);
            let margin = (w - n * sw) / 2.0;
            let col = cell(u, sw, margin);
            let u0 = margin + col as f64 * sw + 0.25;
            let in_cols = range(u, margin, w - margin, fp);
            let (outer, inner) = frame(u, v, (u0, u0 + sw - 0.5), (0.45, gf - 0.9), 0.1, fp);
            c = mix(c, s.shop_colour, outer * in_cols);
            let shop_glass = glass_colour(
                s,
                col + 1000,
                -1,
                ((v - 0.45) / (gf - 1.35)).clamp(0.0, 1.0),
                fp,
            );
            c = mix(c, shop_glass, inner * in_cols);
            // Fascia above the shop windows.
            c = mix(
                c,
                s.shop_colour,
                range(v, gf - 0.8, gf - 0.3, fp) * range(u, 0.2, w - 0.2, fp),
            );
        } else {
            let n_cols = ffloor((w - 0.6) / s.window_spacing).max(0.0);
            if n_cols >= 1.0 {
                let margin = (w - n_cols * s.window_spacing) / 2.0;
                let col = cell(u, s.window_spacing, margin);
                let u0 = margin
                    + col as f64 * s.window_spacing
                    + (s.window_spacing - s.window_width) / 2.0;
                let in_cols = range(u, margin, w - margin, fp);
                let (outer, inner) = frame(
                    u,
                    v,
                    (u0, u0 + s.window_width),
                    (1.0, 1.0 + s.window_height),
                    s.frame_width,
                    fp,
                );
                c = mix(c, s.frame_colour, outer * in_cols);
                c = mix(
                    c,
                    glass_colour(
                        s,
                        col,
                        -1,
                        ((v - 1.0) / s.window_height).clamp(0.0, 1.0),
                        fp,
                    ),
                    inner * in_cols,
                );
            }
        }
        // Door.
        let dw = 1.3;
        let (outer, inner) = frame(
            u,
            v,
            (s.door_u - dw / 2.0, s.door_u + dw / 2.0),
            (0.0, 2.4),
            0.1,
            fp,
        );
        c = mix(c, s.frame_colour, outer);
        let panel = frame(
            u,
            v,
            (s.door_u - dw / 2.0 + 0.2, s.door_u + dw / 2.0 - 0.2),
            (0.3, 2.1),
            0.05,
            fp,
        );
        let door = mix(s.door_colour, scale(s.door_colour, 0.7), panel.0 - panel.1);
        c = mix(c, door, inner);
    }
    c
}

fn sign(s: &SignStyle, p: &Vector3<f64>, face: Face, b: &Aabb, fp: f64) -> Rgb {
    if face.axis != s.face.axis {
        return s.edge;
    }
    let (u, v, w, h) = face_uv(p, face, b);
    let m = 0.08 * h;
    let (outer, inner) = frame(u, v, (0.0, w), (0.0, h), m, fp);
    let _ = outer;
    let mut c = mix(s.edge, s.background, inner);
    // Text: letters on a 5x7 grid, each letter's bitmap from a hash.
    let lh = h * 0.6;
    let lw = s.letter_width;
    let n_letters = ffloor((w - 2.0 * m - lw * 0.5) / lw).max(0.0);
    if n_letters < 1.0 {
        return c;
    }
    let x0 = (w - n_letters * lw) / 2.0;
    let y0 = (h - lh) / 2.0;
    let k = detail(fp, lw / 5.0);
    let text_area = range(u, x0, x0 + n_letters * lw, fp) * range(v, y0, y0 + lh, fp);
    if k <= 0.0 {
        return mix(c, s.ink, 0.35 * text_area);
    }
    let li = cell(u, lw, x0);
    let lu = (u - x0 - li as f64 * lw) / lw; // 0..1 within letter cell
    let lv = (v - y0) / lh;
    let gx = ffloor(lu * 6.0) as i64; // 5 columns + 1 spacing
    let gy = ffloor(lv * 7.0) as i64;
    let on = (0..5).contains(&gx) && (0..7).contains(&gy) && {
        // Letters are symmetric-ish strokes: a random 5x7 bitmap thinned for legibility.
        let hbits = hash2(s.seed, li, 0);
        let bit = (gy * 5 + gx) as u64 % 35;
        let stroke = gx == 0 || gx == 4 || gy == 0 || gy == 3 || gy == 6;
        stroke && (hbits >> bit) & 1 == 1
    };
    let on_f = if on { 1.0 } else { 0.0 };
    c = mix(c, s.ink, (on_f * k + 0.35 * (1.0 - k)) * text_area);
    c
}

#[allow(clippy::too_many_arguments)]
fn room_wall(
    seed: u64,
    colour: Rgb,
    pattern: WallPattern,
    accent: Rgb,
    stripes: bool,
    wainscot: bool,
    p: &Vector3<f64>,
    face: Face,
    b: &Aabb,
    fp: f64,
) -> Rgb {
    // The wall boxes surround the room: u/v from the inner face.
    let (u, v, _, _) = face_uv(p, face, b);
    let mut c = wall_pattern(seed, pattern, colour, scale(colour, 0.75), u, v, fp);
    if stripes {
        let s = pulse(u, 0.32, 0.0, 0.16, fp);
        c = mix(c, accent, 0.45 * s);
        // Small motif dots in the light stripes.
        let dot = pulse(u, 0.32, 0.2, 0.04, fp) * pulse(v, 0.2, 0.0, 0.04, fp);
        c = mix(c, scale(accent, 0.7), dot);
    }
    if wainscot {
        let lower = range(v, 0.0, 0.95, fp);
        let panels = frame(u.rem_euclid(0.8), v, (0.08, 0.72), (0.2, 0.8), 0.03, fp);
        let panel_c = mix(accent, scale(accent, 0.8), panels.0 - panels.1);
        c = mix(c, panel_c, lower);
        c = mix(c, scale(accent, 0.6), range(v, 0.95, 1.0, fp));
    }
    // Skirting board.
    c = mix(c, [0.92, 0.92, 0.9], range(v, -1.0, 0.1, fp));
    c
}

fn poster(s: &PosterStyle, p: &Vector3<f64>, face: Face, b: &Aabb, fp: f64) -> Rgb {
    if face.axis != s.face.axis {
        return [0.85, 0.85, 0.85];
    }
    let (u, v, w, h) = face_uv(p, face, b);
    let pal = &s.palette;
    let m = 0.03;
    let inside = range(u, m, w - m, fp) * range(v, m, h - m, fp);
    let (x, y) = ((u - m) / (w - 2.0 * m), (v - m) / (h - 2.0 * m));
    let fpn = fp / w.min(h);
    let art = match s.kind % 4 {
        0 => {
            // Concentric circles.
            let cx = 0.3 + 0.4 * rand2(s.seed, 0, 0) as f64;
            let cy = 0.4 + 0.3 * rand2(s.seed, 0, 1) as f64;
            let r = ((x - cx).powi(2) + (y - cy).powi(2)).sqrt();
            let ring = pulse(r, 0.16, 0.0, 0.08, fpn);
            mix(pal[0], pal[1], ring)
        }
        1 => {
            // Colour blocks (Mondrian-like).
            let bx = cell(x, 0.33, rand2(s.seed, 1, 0) as f64 * 0.2);
            let by = cell(y, 0.25, rand2(s.seed, 1, 1) as f64 * 0.2);
            let pick = (hash2(s.seed, bx, by) % 4) as usize;
            let line = 1.0
                - (1.0 - pulse(x, 0.33, rand2(s.seed, 1, 0) as f64 * 0.2 - 0.015, 0.03, fpn))
                    * (1.0 - pulse(y, 0.25, rand2(s.seed, 1, 1) as f64 * 0.2 - 0.015, 0.03, fpn));
            mix(pal[pick], [0.05, 0.05, 0.05], line)
        }
        2 => {
            // Landscape: sky, mountains (sine ridge), field.
            let ridge = 0.45
                + 0.12 * (x * 9.0 + rand2(s.seed, 2, 0) as f64 * 6.0).sin()
                + 0.06 * (x * 23.0).sin();
            let sky = mix(pal[0], [0.95, 0.95, 1.0], y as f32);
            let sun = if ((x - 0.75).powi(2) + (y - 0.8).powi(2)).sqrt() < 0.08 {
                1.0
            } else {
                0.0
            };
            let top = mix(sky, [1.0, 0.9, 0.3], sun);
            let t = range(y, ridge, 10.0, fpn);
            mix(mix(pal[2], pal[3], range(y, 0.0, 0.2, fpn)), top, t)
        }
        _ => {
            // Typography poster: title bar and text lines.
            let mut c = pal[0];
            c = mix(
                c,
                pal[1],
                range(y, 0.7, 0.9, fpn) * range(x, 0.08, 0.92, fpn),
            );
            let lines = pulse(y, 0.06, 0.0, 0.025, fpn) * range(y, 0.1, 0.6, fpn);
            let len = 0.5 + 0.4 * rand2(s.seed, cell(y, 0.06, 0.0), 3) as f64;
            c = mix(c, pal[2], lines * range(x, 0.1, len, fpn));
            c
        }
    };
    let _ = face;
    mix([0.95, 0.95, 0.93], art, inside)
}

fn road(seed: u64, half: f64, parking: f64, crossings: &[f64], p: &Vector3<f64>, fp: f64) -> Rgb {
    let (x, y) = (p.x, p.y);
    let ay = y.abs();
    let base: Rgb = [0.27, 0.27, 0.28];
    let patches = fbm(seed, x, y, 6.0, 2, fp);
    let grit = noise(seed ^ 1, x, y, 0.08, fp);
    let mut c = scale(base, 1.0 + 0.35 * patches + 0.25 * grit);
    let paint: Rgb = [0.86, 0.86, 0.82];
    let lw = 0.12;
    // Centre line, dashed 3 m on, 6 m off.
    let centre = range(y, -lw / 2.0, lw / 2.0, fp) * pulse(x, 9.0, 0.0, 3.0, fp);
    // Lane edge lines (solid).
    let edge = range(ay, half - lw / 2.0, half + lw / 2.0, fp);
    // Parking bay separators every 6 m.
    let bays = range(ay, half, half + parking, fp) * pulse(x, 6.0, 1.0, 0.1, fp);
    // Zebra crossings, 4 m long, stripes across the carriageway.
    let mut zebra = 0.0f32;
    for &cx in crossings {
        zebra = zebra.max(
            range(x, cx - 2.0, cx + 2.0, fp)
                * pulse(y, 1.0, 0.0, 0.5, fp)
                * range(ay, -1.0, half - 0.3, fp),
        );
    }
    let m = centre.max(edge).max(bays).max(zebra);
    let wear = 0.85 + 0.3 * noise(seed ^ 2, x, y, 0.5, fp);
    c = mix(c, scale(paint, wear), m);
    // Manhole covers: one per 17 m cell at a hashed place.
    let ci = cell(x, 17.0, 0.0);
    let side = if y >= 0.0 { 1 } else { 0 };
    let mx = ci as f64 * 17.0 + 2.0 + 13.0 * rand2(seed, ci, 40 + side) as f64;
    let my = (0.8 + (half - 1.6) * rand2(seed, ci, 50 + side) as f64)
        * if side == 1 { 1.0 } else { -1.0 };
    let r = ((x - mx).powi(2) + (y - my).powi(2)).sqrt();
    let disc = range(r, 0.0, 0.35, fp);
    let rim = range(r, 0.3, 0.35, fp);
    c = mix(c, [0.2, 0.2, 0.2], disc);
    c = mix(c, [0.35, 0.34, 0.33], rim);
    c
}
