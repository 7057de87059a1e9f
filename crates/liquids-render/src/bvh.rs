//! A bounding volume hierarchy over one triangle mesh: binned surface-area-heuristic build,
//! stack traversal nearest-first, Moeller-Trumbore triangle tests.
//!
//! The build is sequential and depends only on the triangle list, so the same mesh always gives
//! the same tree; closest-hit queries return the smallest `t` whatever the traversal order
//! (ties broken by the lower triangle index), so images never depend on thread count.

use glam::Vec3;

use crate::ray::Ray;

/// Number of SAH bins per axis.
const BINS: usize = 12;
/// Leaves hold at most this many triangles.
const MAX_LEAF: usize = 4;
/// Cost of one node traversal relative to one triangle test.
const TRAVERSAL_COST: f32 = 1.0;

#[derive(Clone, Copy, Debug)]
struct Node {
    min: Vec3,
    /// Leaf: first triangle; inner: index of the left child (the right one follows it).
    first: u32,
    max: Vec3,
    /// Leaf: number of triangles (> 0); inner: 0.
    count: u32,
}

/// A triangle prepared for intersection: one vertex and two edges.
#[derive(Clone, Copy, Debug)]
struct Tri {
    v0: Vec3,
    e1: Vec3,
    e2: Vec3,
}

/// A ray-mesh intersection.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Hit {
    /// Distance along the ray (in units of the ray direction's length).
    pub t: f32,
    /// Triangle index in the mesh.
    pub triangle: u32,
    /// Barycentric coordinate of the second vertex.
    pub u: f32,
    /// Barycentric coordinate of the third vertex.
    pub v: f32,
}

/// A BVH over the triangles of one mesh, with the mesh's normals for smooth shading.
#[derive(Clone, Debug, Default)]
pub struct Bvh {
    nodes: Vec<Node>,
    tris: Vec<Tri>,
    /// Triangle indices in leaf order.
    order: Vec<u32>,
    /// Vertex normals per triangle corner, in original triangle order.
    corner_normals: Vec<[Vec3; 3]>,
    /// Unit face normals, in original triangle order.
    face_normals: Vec<Vec3>,
}

#[derive(Clone, Copy)]
struct Bounds {
    min: Vec3,
    max: Vec3,
}

impl Bounds {
    const EMPTY: Bounds = Bounds {
        min: Vec3::splat(f32::INFINITY),
        max: Vec3::splat(f32::NEG_INFINITY),
    };
    fn grow(&mut self, p: Vec3) {
        self.min = self.min.min(p);
        self.max = self.max.max(p);
    }
    fn join(&mut self, b: &Bounds) {
        self.min = self.min.min(b.min);
        self.max = self.max.max(b.max);
    }
    fn area(&self) -> f32 {
        let d = self.max - self.min;
        if d.x < 0.0 {
            return 0.0;
        }
        2.0 * (d.x * d.y + d.y * d.z + d.z * d.x)
    }
}

impl Bvh {
    /// Builds the tree over `triangles` of `positions`; `normals` are per vertex (smooth
    /// shading). Degenerate triangles are kept (they never hit).
    pub fn build(positions: &[Vec3], normals: &[Vec3], triangles: &[[u32; 3]]) -> Bvh {
        let tris: Vec<Tri> = triangles
            .iter()
            .map(|t| {
                let [a, b, c] = t.map(|i| positions[i as usize]);
                Tri {
                    v0: a,
                    e1: b - a,
                    e2: c - a,
                }
            })
            .collect();
        let face_normals = tris
            .iter()
            .map(|t| t.e1.cross(t.e2).normalize_or(Vec3::Z))
            .collect();
        let corner_normals = triangles
            .iter()
            .map(|t| t.map(|i| normals.get(i as usize).copied().unwrap_or(Vec3::Z)))
            .collect();
        let boxes: Vec<Bounds> = triangles
            .iter()
            .map(|t| {
                let mut b = Bounds::EMPTY;
                for &i in t {
                    b.grow(positions[i as usize]);
                }
                b
            })
            .collect();
        let centroids: Vec<Vec3> = boxes.iter().map(|b| 0.5 * (b.min + b.max)).collect();
        let mut order: Vec<u32> = (0..triangles.len() as u32).collect();
        let mut nodes = Vec::with_capacity(2 * triangles.len().max(1));
        nodes.push(Node {
            min: Vec3::ZERO,
            first: 0,
            max: Vec3::ZERO,
            count: 0,
        });
        if !triangles.is_empty() {
            build_node(&mut nodes, 0, &mut order, 0, &boxes, &centroids);
        } else {
            // An empty tree: a leaf with no triangles and an inverted box never hit.
            nodes[0].min = Vec3::splat(f32::INFINITY);
            nodes[0].max = Vec3::splat(f32::NEG_INFINITY);
            nodes[0].count = 0;
        }
        let tris = order.iter().map(|&i| tris[i as usize]).collect();
        Bvh {
            nodes,
            tris,
            order,
            corner_normals,
            face_normals,
        }
    }

    /// Number of triangles.
    pub fn len(&self) -> usize {
        self.tris.len()
    }

    /// True when the mesh has no triangles.
    pub fn is_empty(&self) -> bool {
        self.tris.is_empty()
    }

    /// The bounding box of the whole mesh, `(min, max)`.
    pub fn bounds(&self) -> (Vec3, Vec3) {
        (self.nodes[0].min, self.nodes[0].max)
    }

    /// The nearest hit with `t` in `(ray.t_min, t_max)`.
    pub fn closest(&self, ray: &Ray, t_max: f32) -> Option<Hit> {
        if self.tris.is_empty() {
            return None;
        }
        let inv = safe_recip(ray.dir);
        let mut best: Option<Hit> = None;
        let mut t_best = t_max;
        let mut stack = [0u32; 64];
        let mut sp = 0usize;
        let mut node = 0u32;
        slab(&self.nodes[0], ray.origin, inv, ray.t_min, t_best)?;
        loop {
            let n = &self.nodes[node as usize];
            if n.count > 0 {
                for k in n.first..n.first + n.count {
                    if let Some((t, u, v)) = tri_hit(&self.tris[k as usize], ray, t_best) {
                        let tri = self.order[k as usize];
                        let better = match best {
                            Some(b) => t < b.t || (t == b.t && tri < b.triangle),
                            None => true,
                        };
                        if better {
                            t_best = t;
                            best = Some(Hit {
                                t,
                                triangle: tri,
                                u,
                                v,
                            });
                        }
                    }
                }
            } else {
                let (l, r) = (n.first, n.first + 1);
                let tl = slab(&self.nodes[l as usize], ray.origin, inv, ray.t_min, t_best);
                let tr = slab(&self.nodes[r as usize], ray.origin, inv, ray.t_min, t_best);
                match (tl, tr) {
                    (Some(a), Some(b)) => {
                        let (near, far) = if a <= b { (l, r) } else { (r, l) };
                        stack[sp] = far;
                        sp += 1;
                        node = near;
                        continue;
                    }
                    (Some(_), None) => {
                        node = l;
                        continue;
                    }
                    (None, Some(_)) => {
                        node = r;
                        continue;
                    }
                    (None, None) => {}
                }
            }
            // Pop, skipping nodes now farther than the best hit.
            loop {
                if sp == 0 {
                    return best;
                }
                sp -= 1;
                let c = stack[sp];
                if slab(&self.nodes[c as usize], ray.origin, inv, ray.t_min, t_best).is_some() {
                    node = c;
                    break;
                }
            }
        }
    }

    /// Whether anything is hit with `t` in `(ray.t_min, t_max)` (shadow rays).
    pub fn occluded(&self, ray: &Ray, t_max: f32) -> bool {
        if self.tris.is_empty() {
            return false;
        }
        let inv = safe_recip(ray.dir);
        let mut stack = [0u32; 64];
        let mut sp = 1usize;
        stack[0] = 0;
        while sp > 0 {
            sp -= 1;
            let n = &self.nodes[stack[sp] as usize];
            if slab(n, ray.origin, inv, ray.t_min, t_max).is_none() {
                continue;
            }
            if n.count > 0 {
                for k in n.first..n.first + n.count {
                    if tri_hit(&self.tris[k as usize], ray, t_max).is_some() {
                        return true;
                    }
                }
            } else {
                stack[sp] = n.first;
                stack[sp + 1] = n.first + 1;
                sp += 2;
            }
        }
        false
    }

    /// The interpolated (smooth) unit normal at a hit, in the mesh's frame.
    pub fn shading_normal(&self, hit: &Hit) -> Vec3 {
        let [a, b, c] = self.corner_normals[hit.triangle as usize];
        let n = a * (1.0 - hit.u - hit.v) + b * hit.u + c * hit.v;
        n.normalize_or(a)
    }

    /// The unit geometric normal of a hit's triangle (from its winding: outward for the
    /// scene's meshes).
    pub fn geometric_normal(&self, hit: &Hit) -> Vec3 {
        self.face_normals[hit.triangle as usize]
    }
}

fn build_node(
    nodes: &mut Vec<Node>,
    index: usize,
    order: &mut [u32],
    offset: usize,
    boxes: &[Bounds],
    centroids: &[Vec3],
) {
    let mut bounds = Bounds::EMPTY;
    let mut cb = Bounds::EMPTY;
    for &i in order.iter() {
        bounds.join(&boxes[i as usize]);
        cb.grow(centroids[i as usize]);
    }
    nodes[index].min = bounds.min;
    nodes[index].max = bounds.max;
    let n = order.len();
    let leaf = |nodes: &mut Vec<Node>| {
        nodes[index].first = offset as u32;
        nodes[index].count = n as u32;
    };
    if n <= MAX_LEAF {
        leaf(nodes);
        return;
    }
    // Binned SAH over the axis of widest centroid extent, then the others if it is flat.
    let mut best: Option<(f32, usize, f32)> = None; // (cost, axis, split position)
    let extent = cb.max - cb.min;
    for axis in 0..3 {
        let (lo, span) = (cb.min[axis], extent[axis]);
        if span <= 1e-12 {
            continue;
        }
        let mut bins = [(Bounds::EMPTY, 0usize); BINS];
        let scale = BINS as f32 / span;
        for &i in order.iter() {
            let b = (((centroids[i as usize][axis] - lo) * scale) as usize).min(BINS - 1);
            bins[b].0.join(&boxes[i as usize]);
            bins[b].1 += 1;
        }
        let mut right_area = [0.0f32; BINS];
        let mut right_count = [0usize; BINS];
        let (mut acc, mut cnt) = (Bounds::EMPTY, 0);
        for b in (1..BINS).rev() {
            acc.join(&bins[b].0);
            cnt += bins[b].1;
            right_area[b] = acc.area();
            right_count[b] = cnt;
        }
        let (mut acc, mut cnt) = (Bounds::EMPTY, 0);
        for b in 0..BINS - 1 {
            acc.join(&bins[b].0);
            cnt += bins[b].1;
            if cnt == 0 || right_count[b + 1] == 0 {
                continue;
            }
            let cost = acc.area() * cnt as f32 + right_area[b + 1] * right_count[b + 1] as f32;
            if best.is_none_or(|(c, _, _)| cost < c) {
                best = Some((cost, axis, lo + (b + 1) as f32 / scale));
            }
        }
    }
    let leaf_cost = bounds.area() * n as f32;
    let Some((cost, axis, split)) = best else {
        // All centroids coincide: split in the middle of the list.
        return split_at(nodes, index, order, offset, n / 2, boxes, centroids);
    };
    if cost / bounds.area().max(1e-30) + TRAVERSAL_COST >= leaf_cost / bounds.area().max(1e-30)
        && n <= 2 * MAX_LEAF
    {
        leaf(nodes);
        return;
    }
    // Partition in place (two pointers: deterministic for a given input order).
    let (mut i, mut j) = (0usize, n);
    while i < j {
        if centroids[order[i] as usize][axis] < split {
            i += 1;
        } else {
            j -= 1;
            order.swap(i, j);
        }
    }
    let mid = i;
    if mid == 0 || mid == n {
        return split_at(nodes, index, order, offset, n / 2, boxes, centroids);
    }
    split_at(nodes, index, order, offset, mid, boxes, centroids)
}

fn split_at(
    nodes: &mut Vec<Node>,
    index: usize,
    order: &mut [u32],
    offset: usize,
    mid: usize,
    boxes: &[Bounds],
    centroids: &[Vec3],
) {
    let l = nodes.len();
    let blank = Node {
        min: Vec3::ZERO,
        first: 0,
        max: Vec3::ZERO,
        count: 0,
    };
    nodes.push(blank);
    nodes.push(blank);
    nodes[index].first = l as u32;
    nodes[index].count = 0;
    let (a, b) = order.split_at_mut(mid);
    build_node(nodes, l, a, offset, boxes, centroids);
    build_node(nodes, l + 1, b, offset + mid, boxes, centroids);
}

/// `1 / d` with zero components replaced by tiny ones of the same sign, so that a ray along a
/// box face never computes `0 * inf`.
pub(crate) fn safe_recip(d: Vec3) -> Vec3 {
    let f = |x: f32| {
        if x.abs() < 1e-20 {
            if x.is_sign_negative() {
                -1e20
            } else {
                1e20
            }
        } else {
            1.0 / x
        }
    };
    Vec3::new(f(d.x), f(d.y), f(d.z))
}

/// Whether the ray (origin `o`, `inv` from [`safe_recip`]) meets the box within
/// `(t_min, t_max)`.
#[inline(always)]
pub(crate) fn ray_meets_box(
    o: Vec3,
    inv: Vec3,
    min: Vec3,
    max: Vec3,
    t_min: f32,
    t_max: f32,
) -> bool {
    let t0 = (min - o) * inv;
    let t1 = (max - o) * inv;
    t0.min(t1).max_element().max(t_min) <= t0.max(t1).min_element().min(t_max)
}

/// Entry distance of the ray into the node's box within `(t_min, t_max)`, if it enters.
#[inline(always)]
fn slab(n: &Node, o: Vec3, inv: Vec3, t_min: f32, t_max: f32) -> Option<f32> {
    let t0 = (n.min - o) * inv;
    let t1 = (n.max - o) * inv;
    let near = t0.min(t1).max_element().max(t_min);
    let far = t0.max(t1).min_element().min(t_max);
    // NaN (0 * inf on a slab face) compares false and is treated as a miss of that slab.
    (near <= far).then_some(near)
}

/// Moeller-Trumbore: `(t, u, v)` for a hit with `t` in `(ray.t_min, t_max)`; both sides.
#[inline(always)]
fn tri_hit(tri: &Tri, ray: &Ray, t_max: f32) -> Option<(f32, f32, f32)> {
    let p = ray.dir.cross(tri.e2);
    let det = tri.e1.dot(p);
    if det.abs() < 1e-20 {
        return None;
    }
    let inv = 1.0 / det;
    let s = ray.origin - tri.v0;
    let u = s.dot(p) * inv;
    if !(0.0..=1.0).contains(&u) {
        return None;
    }
    let q = s.cross(tri.e1);
    let v = ray.dir.dot(q) * inv;
    if v < 0.0 || u + v > 1.0 {
        return None;
    }
    let t = tri.e2.dot(q) * inv;
    (t > ray.t_min && t < t_max).then_some((t, u, v))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn grid_mesh(n: usize) -> (Vec<Vec3>, Vec<Vec3>, Vec<[u32; 3]>) {
        // A bumpy height field of n x n quads.
        let mut p = Vec::new();
        for j in 0..=n {
            for i in 0..=n {
                let (x, y) = (i as f32 / n as f32, j as f32 / n as f32);
                p.push(Vec3::new(x, y, 0.1 * (7.0 * x).sin() * (5.0 * y).cos()));
            }
        }
        let mut t = Vec::new();
        let w = (n + 1) as u32;
        for j in 0..n as u32 {
            for i in 0..n as u32 {
                let a = j * w + i;
                t.push([a, a + 1, a + w + 1]);
                t.push([a, a + w + 1, a + w]);
            }
        }
        let nrm = vec![Vec3::Z; p.len()];
        (p, nrm, t)
    }

    #[test]
    fn closest_hit_equals_brute_force() {
        let (p, n, t) = grid_mesh(30);
        let bvh = Bvh::build(&p, &n, &t);
        let tris: Vec<Tri> = t
            .iter()
            .map(|t| {
                let [a, b, c] = t.map(|i| p[i as usize]);
                Tri {
                    v0: a,
                    e1: b - a,
                    e2: c - a,
                }
            })
            .collect();
        let mut misses = 0;
        for k in 0..2000 {
            let f = k as f32;
            let o = Vec3::new((f * 0.618).fract(), (f * 0.414).fract(), 1.0);
            let d = Vec3::new((f * 0.31).sin() * 0.3, (f * 0.17).cos() * 0.3, -1.0);
            let ray = Ray::new(o, d);
            let brute = tris
                .iter()
                .filter_map(|tr| tri_hit(tr, &ray, f32::INFINITY).map(|h| h.0))
                .fold(f32::INFINITY, f32::min);
            match bvh.closest(&ray, f32::INFINITY) {
                Some(h) => {
                    assert!((h.t - brute).abs() < 1e-6, "{} vs {brute}", h.t);
                    assert!(bvh.occluded(&ray, f32::INFINITY));
                }
                None => {
                    assert!(
                        brute.is_infinite(),
                        "k {k} o {o} d {d} brute {brute} nodes {}",
                        bvh.nodes.len()
                    );
                    assert!(!bvh.occluded(&ray, f32::INFINITY));
                    misses += 1;
                }
            }
        }
        assert!(misses < 2000);
    }

    #[test]
    fn empty_mesh_is_never_hit() {
        let bvh = Bvh::build(&[], &[], &[]);
        let ray = Ray::new(Vec3::ZERO, Vec3::X);
        assert!(bvh.closest(&ray, 1e9).is_none());
        assert!(!bvh.occluded(&ray, 1e9));
    }
}
