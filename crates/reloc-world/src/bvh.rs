//! Axis-aligned boxes and a bounding-volume hierarchy over them (binned SAH build, flattened
//! nodes, ordered stack traversal). Hit distances are exact slab intersections.

use nalgebra::Vector3;
use serde::{Deserialize, Serialize};

/// An axis-aligned box `[min, max]`.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Aabb {
    pub min: [f64; 3],
    pub max: [f64; 3],
}

impl Aabb {
    pub fn new(min: [f64; 3], max: [f64; 3]) -> Self {
        let lo = [min[0].min(max[0]), min[1].min(max[1]), min[2].min(max[2])];
        let hi = [min[0].max(max[0]), min[1].max(max[1]), min[2].max(max[2])];
        Self { min: lo, max: hi }
    }

    /// From a centre point of the base (x, y, z0) and full sizes.
    pub fn footprint(cx: f64, cy: f64, z0: f64, sx: f64, sy: f64, sz: f64) -> Self {
        Self::new(
            [cx - sx / 2.0, cy - sy / 2.0, z0],
            [cx + sx / 2.0, cy + sy / 2.0, z0 + sz],
        )
    }

    fn empty() -> Self {
        Self {
            min: [f64::INFINITY; 3],
            max: [f64::NEG_INFINITY; 3],
        }
    }

    fn grow(&mut self, o: &Aabb) {
        for k in 0..3 {
            self.min[k] = self.min[k].min(o.min[k]);
            self.max[k] = self.max[k].max(o.max[k]);
        }
    }

    #[allow(clippy::needless_range_loop)]
    fn grow_point(&mut self, p: [f64; 3]) {
        for k in 0..3 {
            self.min[k] = self.min[k].min(p[k]);
            self.max[k] = self.max[k].max(p[k]);
        }
    }

    fn area(&self) -> f64 {
        let d = [
            (self.max[0] - self.min[0]).max(0.0),
            (self.max[1] - self.min[1]).max(0.0),
            (self.max[2] - self.min[2]).max(0.0),
        ];
        2.0 * (d[0] * d[1] + d[1] * d[2] + d[2] * d[0])
    }

    fn centre(&self) -> [f64; 3] {
        [
            0.5 * (self.min[0] + self.max[0]),
            0.5 * (self.min[1] + self.max[1]),
            0.5 * (self.min[2] + self.max[2]),
        ]
    }

    pub fn size(&self, axis: usize) -> f64 {
        self.max[axis] - self.min[axis]
    }

    pub fn contains(&self, p: &Vector3<f64>) -> bool {
        (0..3).all(|k| p[k] > self.min[k] && p[k] < self.max[k])
    }
}

fn nz(d: f64) -> f64 {
    if d == 0.0 {
        1e300
    } else {
        1.0 / d
    }
}

/// A ray with precomputed reciprocal direction. `dir` need not be unit: hit parameters `t` are
/// in units of `dir` (the renderer uses `dir_cam.z = 1`, so `t` is the depth).
#[derive(Clone, Copy, Debug)]
pub struct Ray {
    pub origin: [f64; 3],
    pub dir: [f64; 3],
    pub inv: [f64; 3],
}

impl Ray {
    pub fn new(origin: &Vector3<f64>, dir: &Vector3<f64>) -> Self {
        Self {
            origin: [origin.x, origin.y, origin.z],
            dir: [dir.x, dir.y, dir.z],
            // A zero component becomes a tiny one so that no slab product is 0 * inf = NaN.
            inv: [nz(dir.x), nz(dir.y), nz(dir.z)],
        }
    }

    /// Entry and exit parameters of the slab test (entry > exit: miss).
    #[inline]
    fn slab(&self, b: &Aabb) -> (f64, f64, usize) {
        let mut t_in = f64::NEG_INFINITY;
        let mut t_out = f64::INFINITY;
        let mut axis = 0;
        for k in 0..3 {
            let t1 = (b.min[k] - self.origin[k]) * self.inv[k];
            let t2 = (b.max[k] - self.origin[k]) * self.inv[k];
            let (lo, hi) = if t1 <= t2 { (t1, t2) } else { (t2, t1) };
            // NaN (0 * inf: origin on a slab plane, ray parallel) leaves the bounds unchanged.
            if lo > t_in {
                t_in = lo;
                axis = k;
            }
            if hi < t_out {
                t_out = hi;
            }
        }
        (t_in, t_out, axis)
    }

    /// Entry and exit parameters only (node tests): branch-free min/max.
    #[inline(always)]
    pub fn slab_t(&self, b: &Aabb) -> (f64, f64) {
        #[inline(always)]
        fn mn(a: f64, b: f64) -> f64 {
            if a < b {
                a
            } else {
                b
            }
        }
        #[inline(always)]
        fn mx(a: f64, b: f64) -> f64 {
            if a > b {
                a
            } else {
                b
            }
        }
        let tx1 = (b.min[0] - self.origin[0]) * self.inv[0];
        let tx2 = (b.max[0] - self.origin[0]) * self.inv[0];
        let ty1 = (b.min[1] - self.origin[1]) * self.inv[1];
        let ty2 = (b.max[1] - self.origin[1]) * self.inv[1];
        let tz1 = (b.min[2] - self.origin[2]) * self.inv[2];
        let tz2 = (b.max[2] - self.origin[2]) * self.inv[2];
        let t_in = mx(mx(mn(tx1, tx2), mn(ty1, ty2)), mn(tz1, tz2));
        let t_out = mn(mn(mx(tx1, tx2), mx(ty1, ty2)), mx(tz1, tz2));
        (t_in, t_out)
    }
}

/// A hit on a box: parameter, box index, entry face axis and whether the face normal is `+axis`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BoxHit {
    pub t: f64,
    pub index: usize,
    pub axis: usize,
    pub positive: bool,
}

#[derive(Clone, Copy, Debug, Serialize, Deserialize)]
struct Node {
    bounds: Aabb,
    /// Leaf: first index into `order`; inner: index of the second child (first is `self + 1`).
    first_or_right: u32,
    /// Leaf: number of boxes (> 0); inner: 0.
    count: u32,
    /// Inner: split axis (children ordered by it).
    axis: u32,
}

/// Bounding-volume hierarchy over a fixed list of boxes.
#[derive(Clone, Debug, Default, Serialize, Deserialize)]
pub struct Bvh {
    nodes: Vec<Node>,
    order: Vec<u32>,
}

const BINS: usize = 16;
const LEAF_MAX: usize = 2;

impl Bvh {
    pub fn build(boxes: &[Aabb]) -> Self {
        let mut bvh = Bvh {
            nodes: Vec::with_capacity(boxes.len() * 2),
            order: (0..boxes.len() as u32).collect(),
        };
        if !boxes.is_empty() {
            let centres: Vec<[f64; 3]> = boxes.iter().map(|b| b.centre()).collect();
            bvh.build_node(boxes, &centres, 0, boxes.len());
        }
        bvh
    }

    #[allow(clippy::needless_range_loop)]
    fn build_node(
        &mut self,
        boxes: &[Aabb],
        centres: &[[f64; 3]],
        start: usize,
        end: usize,
    ) -> usize {
        let mut bounds = Aabb::empty();
        let mut cb = Aabb::empty();
        for &i in &self.order[start..end] {
            bounds.grow(&boxes[i as usize]);
            cb.grow_point(centres[i as usize]);
        }
        let id = self.nodes.len();
        self.nodes.push(Node {
            bounds,
            first_or_right: start as u32,
            count: (end - start) as u32,
            axis: 0,
        });
        let n = end - start;
        if n <= LEAF_MAX {
            return id;
        }
        // Binned SAH over the centroid bounds.
        let mut best = (f64::INFINITY, 0usize, 0usize); // cost, axis, bin split
        for axis in 0..3 {
            let lo = cb.min[axis];
            let ext = cb.max[axis] - lo;
            if ext <= 1e-12 {
                continue;
            }
            let mut bin_bounds = [Aabb::empty(); BINS];
            let mut bin_count = [0usize; BINS];
            for &i in &self.order[start..end] {
                let b =
                    (((centres[i as usize][axis] - lo) / ext * BINS as f64) as usize).min(BINS - 1);
                bin_count[b] += 1;
                bin_bounds[b].grow(&boxes[i as usize]);
            }
            let mut left_area = [0.0; BINS];
            let mut left_count = [0usize; BINS];
            let mut acc = Aabb::empty();
            let mut cnt = 0;
            for b in 0..BINS {
                acc.grow(&bin_bounds[b]);
                cnt += bin_count[b];
                left_area[b] = acc.area();
                left_count[b] = cnt;
            }
            let mut acc = Aabb::empty();
            let mut cnt = 0;
            for b in (1..BINS).rev() {
                acc.grow(&bin_bounds[b]);
                cnt += bin_count[b];
                let lc = left_count[b - 1];
                if lc == 0 || cnt == 0 {
                    continue;
                }
                let cost = left_area[b - 1] * lc as f64 + acc.area() * cnt as f64;
                if cost < best.0 {
                    best = (cost, axis, b);
                }
            }
        }
        let leaf_cost = bounds.area() * n as f64;
        let mid = if best.0.is_finite() && (best.0 < leaf_cost || n > 8) {
            let (axis, split) = (best.1, best.2);
            let lo = cb.min[axis];
            let ext = cb.max[axis] - lo;
            let slice = &mut self.order[start..end];
            let mut l = 0;
            for r in 0..slice.len() {
                let c = centres[slice[r] as usize][axis];
                let b = (((c - lo) / ext * BINS as f64) as usize).min(BINS - 1);
                if b < split {
                    slice.swap(l, r);
                    l += 1;
                }
            }
            self.nodes[id].axis = axis as u32;
            start + l
        } else if n > 8 {
            // Degenerate centroids: split in the middle of the list.
            start + n / 2
        } else {
            return id;
        };
        if mid == start || mid == end {
            return id;
        }
        self.build_node(boxes, centres, start, mid);
        let right = self.build_node(boxes, centres, mid, end);
        self.nodes[id].first_or_right = right as u32;
        self.nodes[id].count = 0;
        id
    }

    #[inline]
    fn child_hit(&self, ray: &Ray, id: usize, t_min: f64, t_max: f64) -> Option<f64> {
        let (a, b) = ray.slab_t(&self.nodes[id].bounds);
        (a <= b && b > t_min && a < t_max).then_some(a)
    }

    /// The nearest box entered at `t_min < t < t_max`.
    pub fn closest(&self, boxes: &[Aabb], ray: &Ray, t_min: f64, t_max: f64) -> Option<BoxHit> {
        if self.nodes.is_empty() || self.child_hit(ray, 0, t_min, t_max).is_none() {
            return None;
        }
        let mut best: Option<BoxHit> = None;
        let mut t_best = t_max;
        // Stack of (node, entry parameter): entries farther than the best hit are skipped.
        let mut stack = [(0u32, 0f64); 64];
        let mut sp = 0usize;
        let mut id = 0usize;
        loop {
            let node = &self.nodes[id];
            if node.count > 0 {
                let first = node.first_or_right as usize;
                for &i in &self.order[first..first + node.count as usize] {
                    let (a, b, axis) = ray.slab(&boxes[i as usize]);
                    if a <= b && a > t_min && a < t_best {
                        t_best = a;
                        best = Some(BoxHit {
                            t: a,
                            index: i as usize,
                            axis,
                            positive: ray.dir[axis] < 0.0,
                        });
                    }
                }
            } else {
                let (l, r) = (id + 1, node.first_or_right as usize);
                let hl = self.child_hit(ray, l, t_min, t_best);
                let hr = self.child_hit(ray, r, t_min, t_best);
                match (hl, hr) {
                    (Some(a), Some(b)) => {
                        let (near, far, tf) = if a <= b { (l, r, b) } else { (r, l, a) };
                        if sp < stack.len() {
                            stack[sp] = (far as u32, tf);
                            sp += 1;
                        }
                        id = near;
                        continue;
                    }
                    (Some(_), None) => {
                        id = l;
                        continue;
                    }
                    (None, Some(_)) => {
                        id = r;
                        continue;
                    }
                    (None, None) => {}
                }
            }
            // Pop the next subtree still in front of the best hit.
            loop {
                if sp == 0 {
                    return best;
                }
                sp -= 1;
                let (n, t) = stack[sp];
                if t < t_best {
                    id = n as usize;
                    break;
                }
            }
        }
    }

    /// Whether any box is entered at `t_min < t < t_max` (shadow rays).
    pub fn any(&self, boxes: &[Aabb], ray: &Ray, t_min: f64, t_max: f64) -> bool {
        self.any_index(boxes, ray, t_min, t_max).is_some()
    }

    /// Some box entered at `t_min < t < t_max`, if any.
    pub fn any_index(&self, boxes: &[Aabb], ray: &Ray, t_min: f64, t_max: f64) -> Option<usize> {
        if self.nodes.is_empty() || self.child_hit(ray, 0, t_min, t_max).is_none() {
            return None;
        }
        let mut stack = [0u32; 64];
        let mut sp = 0usize;
        let mut id = 0usize;
        loop {
            let node = &self.nodes[id];
            if node.count > 0 {
                let first = node.first_or_right as usize;
                for &i in &self.order[first..first + node.count as usize] {
                    let (a, b) = ray.slab_t(&boxes[i as usize]);
                    if a <= b && a > t_min && a < t_max {
                        return Some(i as usize);
                    }
                }
            } else {
                let (l, r) = (id + 1, node.first_or_right as usize);
                let hl = self.child_hit(ray, l, t_min, t_max).is_some();
                let hr = self.child_hit(ray, r, t_min, t_max).is_some();
                if hl && hr {
                    if sp < stack.len() {
                        stack[sp] = r as u32;
                        sp += 1;
                    }
                    id = l;
                    continue;
                } else if hl {
                    id = l;
                    continue;
                } else if hr {
                    id = r;
                    continue;
                }
            }
            if sp == 0 {
                return None;
            }
            sp -= 1;
            id = stack[sp] as usize;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn brute(boxes: &[Aabb], ray: &Ray) -> Option<(f64, usize)> {
        let mut best: Option<(f64, usize)> = None;
        for (i, b) in boxes.iter().enumerate() {
            let (a, c, _) = ray.slab(b);
            if a <= c && a > 1e-9 && best.is_none_or(|(t, _)| a < t) {
                best = Some((a, i));
            }
        }
        best
    }

    #[test]
    fn bvh_matches_brute_force() {
        let mut boxes = Vec::new();
        let mut s = 1u64;
        let mut r = || {
            s = crate::tex::hash64(s);
            (s >> 11) as f64 / (1u64 << 53) as f64
        };
        for _ in 0..300 {
            let c = [r() * 100.0, r() * 100.0, r() * 20.0];
            let e = [r() * 5.0 + 0.1, r() * 5.0 + 0.1, r() * 5.0 + 0.1];
            boxes.push(Aabb::new(c, [c[0] + e[0], c[1] + e[1], c[2] + e[2]]));
        }
        let bvh = Bvh::build(&boxes);
        for _ in 0..2000 {
            let o = Vector3::new(r() * 120.0 - 10.0, r() * 120.0 - 10.0, r() * 30.0 - 5.0);
            let d = Vector3::new(r() - 0.5, r() - 0.5, r() - 0.5);
            let ray = Ray::new(&o, &d);
            let got = bvh.closest(&boxes, &ray, 1e-9, f64::INFINITY);
            let want = brute(&boxes, &ray);
            match (got, want) {
                (None, None) => {}
                (Some(g), Some((t, _))) => assert!((g.t - t).abs() < 1e-9),
                other => panic!("mismatch {other:?}"),
            }
            assert_eq!(bvh.any(&boxes, &ray, 1e-9, f64::INFINITY), want.is_some());
        }
    }
}
