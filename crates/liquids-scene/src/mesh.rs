//! Triangle meshes of the scene's solids, for the renderer.
//!
//! A container's mesh is its profile's outline (traced by marching squares on the exact 2-D
//! distance at 0.1 mm, then simplified to 0.02 mm) revolved about the axis; the mug's handle is a
//! swept tube whose ends are buried in the wall. Normals come from the exact distance gradient,
//! and every triangle winds counter-clockwise seen from outside.

use std::collections::HashMap;

use glam::{Vec2, Vec3};
use serde::{Deserialize, Serialize};

use crate::container::{Container, Handle};
use crate::profile::Profile;
use crate::sdf::Table;

/// An indexed triangle mesh (metres), counter-clockwise seen from outside.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct TriMesh {
    /// Vertex positions.
    pub positions: Vec<Vec3>,
    /// Unit vertex normals, pointing out of the solid.
    pub normals: Vec<Vec3>,
    /// Triangles as vertex indices.
    pub triangles: Vec<[u32; 3]>,
}

impl TriMesh {
    fn append(&mut self, other: TriMesh) {
        let base = self.positions.len() as u32;
        self.positions.extend(other.positions);
        self.normals.extend(other.normals);
        self.triangles
            .extend(other.triangles.into_iter().map(|t| t.map(|i| i + base)));
    }

    /// Makes every triangle wind counter-clockwise about the outward direction `outward(centroid)`.
    fn orient(&mut self, outward: impl Fn(Vec3) -> Vec3) {
        for t in &mut self.triangles {
            let [a, b, c] = t.map(|i| self.positions[i as usize]);
            let n = (b - a).cross(c - a);
            if n.dot(outward((a + b + c) / 3.0)) < 0.0 {
                t.swap(1, 2);
            }
        }
    }

    /// Total surface area (m^2).
    pub fn area(&self) -> f64 {
        self.triangles
            .iter()
            .map(|t| {
                let [a, b, c] = t.map(|i| self.positions[i as usize]);
                0.5 * (b - a).cross(c - a).length() as f64
            })
            .sum()
    }

    /// Signed enclosed volume (m^3) by the divergence theorem; positive for outward winding.
    pub fn volume(&self) -> f64 {
        self.triangles
            .iter()
            .map(|t| {
                let [a, b, c] = t.map(|i| self.positions[i as usize].as_dvec3());
                a.dot(b.cross(c)) / 6.0
            })
            .sum()
    }
}

/// One connected piece of a mesh (triangles sharing vertices) and its Euler characteristic.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct Piece {
    /// Vertices used by the piece.
    pub vertices: usize,
    /// Distinct edges.
    pub edges: usize,
    /// Triangles.
    pub faces: usize,
    /// Edges used by one triangle only (0 for a closed piece).
    pub boundary_edges: usize,
}

impl Piece {
    /// `V - E + F`.
    pub fn euler(&self) -> i64 {
        self.vertices as i64 - self.edges as i64 + self.faces as i64
    }

    /// The genus `(2 - chi) / 2` of a closed orientable piece (the number of tunnels through
    /// it); `None` when the piece has a boundary.
    pub fn genus(&self) -> Option<i64> {
        (self.boundary_edges == 0).then(|| (2 - self.euler()) / 2)
    }
}

impl TriMesh {
    /// The connected pieces, largest first (by triangles, ties by vertices).
    pub fn pieces(&self) -> Vec<Piece> {
        let n = self.positions.len();
        let mut parent: Vec<u32> = (0..n as u32).collect();
        fn find(p: &mut [u32], mut x: u32) -> u32 {
            while p[x as usize] != x {
                p[x as usize] = p[p[x as usize] as usize];
                x = p[x as usize];
            }
            x
        }
        for t in &self.triangles {
            for k in 1..3 {
                let (a, b) = (find(&mut parent, t[0]), find(&mut parent, t[k]));
                if a != b {
                    parent[a.max(b) as usize] = a.min(b);
                }
            }
        }
        let mut edges: HashMap<(u32, u32), u32> = HashMap::new();
        for t in &self.triangles {
            for k in 0..3 {
                let (a, b) = (t[k], t[(k + 1) % 3]);
                *edges.entry((a.min(b), a.max(b))).or_insert(0) += 1;
            }
        }
        let mut by_root: HashMap<u32, Piece> = HashMap::new();
        let empty = Piece {
            vertices: 0,
            edges: 0,
            faces: 0,
            boundary_edges: 0,
        };
        let mut used = vec![false; n];
        for t in &self.triangles {
            let r = find(&mut parent, t[0]);
            by_root.entry(r).or_insert(empty).faces += 1;
            for &v in t {
                if !used[v as usize] {
                    used[v as usize] = true;
                    by_root.entry(r).or_insert(empty).vertices += 1;
                }
            }
        }
        for (&(a, _), &count) in &edges {
            let e = by_root.entry(find(&mut parent, a)).or_insert(empty);
            e.edges += 1;
            if count == 1 {
                e.boundary_edges += 1;
            }
        }
        let mut v: Vec<Piece> = by_root.into_values().collect();
        v.sort_by(|a, b| b.faces.cmp(&a.faces).then(b.vertices.cmp(&a.vertices)));
        v
    }
}

/// Traces the outline of the profile in the half-plane `r >= 0` as one polyline from the axis
/// (bottom) round to the axis (top), or a closed loop if the solid does not touch the axis.
fn outline(profile: &Profile, cell: f32) -> Vec<Vec2> {
    let (lo, hi) = profile.bounds();
    let pad = 2.0 * cell;
    let (z0, r1, z1) = (lo.y - pad, hi.x + pad, hi.y + pad);
    // Column 0 sits just left of the axis and is forced outside so the contour closes there.
    let r0 = -0.5 * cell;
    let nr = ((r1 - r0) / cell).ceil() as usize + 1;
    let nz = ((z1 - z0) / cell).ceil() as usize + 1;
    let at = |i: usize, j: usize| Vec2::new(r0 + i as f32 * cell, z0 + j as f32 * cell);
    let mut val = vec![0.0f32; nr * nz];
    for j in 0..nz {
        for i in 0..nr {
            val[j * nr + i] = if i == 0 {
                cell
            } else {
                profile.distance(at(i, j)).0
            };
        }
    }
    let v = |i: usize, j: usize| val[j * nr + i];
    // Edge ids: horizontal edge (i,j)-(i+1,j) -> 2*(j*nr+i), vertical (i,j)-(i,j+1) -> +1.
    let mut point: HashMap<usize, Vec2> = HashMap::new();
    let mut crossing = |e: usize, (ia, ja): (usize, usize), (ib, jb): (usize, usize)| -> usize {
        point.entry(e).or_insert_with(|| {
            let (va, vb) = (v(ia, ja), v(ib, jb));
            let t = va / (va - vb);
            at(ia, ja).lerp(at(ib, jb), t)
        });
        e
    };
    let mut next: HashMap<usize, usize> = HashMap::new();
    for j in 0..nz - 1 {
        for i in 0..nr - 1 {
            let inside = [
                v(i, j) < 0.0,
                v(i + 1, j) < 0.0,
                v(i + 1, j + 1) < 0.0,
                v(i, j + 1) < 0.0,
            ];
            let bottom = 2 * (j * nr + i);
            let right = 2 * (j * nr + i + 1) + 1;
            let top = 2 * ((j + 1) * nr + i);
            let left = 2 * (j * nr + i) + 1;
            let mut e = |x: usize| match x {
                0 => crossing(bottom, (i, j), (i + 1, j)),
                1 => crossing(right, (i + 1, j), (i + 1, j + 1)),
                2 => crossing(top, (i, j + 1), (i + 1, j + 1)),
                _ => crossing(left, (i, j), (i, j + 1)),
            };
            // Segments oriented with the solid on the left.
            let code = inside
                .iter()
                .enumerate()
                .fold(0, |c, (k, &b)| c | ((b as u8) << k));
            let centre_inside = (v(i, j) + v(i + 1, j) + v(i + 1, j + 1) + v(i, j + 1)) < 0.0;
            let segs: &[(usize, usize)] = match code {
                0 | 15 => &[],
                1 => &[(3, 0)],
                2 => &[(0, 1)],
                3 => &[(3, 1)],
                4 => &[(1, 2)],
                5 if centre_inside => &[(3, 2), (1, 0)],
                5 => &[(3, 0), (1, 2)],
                6 => &[(0, 2)],
                7 => &[(3, 2)],
                8 => &[(2, 3)],
                9 => &[(2, 0)],
                10 if centre_inside => &[(0, 3), (2, 1)],
                10 => &[(0, 1), (2, 3)],
                11 => &[(2, 1)],
                12 => &[(1, 3)],
                13 => &[(1, 0)],
                _ => &[(0, 3)],
            };
            for &(a, b) in segs {
                let (ea, eb) = (e(a), e(b));
                next.insert(ea, eb);
            }
        }
    }
    // Walk the longest loop.
    let mut best: Vec<Vec2> = Vec::new();
    let mut seen = std::collections::HashSet::new();
    let mut starts: Vec<usize> = next.keys().copied().collect();
    starts.sort_unstable();
    for s in starts {
        if seen.contains(&s) {
            continue;
        }
        let mut lp = Vec::new();
        let mut e = s;
        while seen.insert(e) {
            lp.push(point[&e]);
            match next.get(&e) {
                Some(&n) => e = n,
                None => break,
            }
        }
        if lp.len() > best.len() {
            best = lp;
        }
    }
    // Snap the forced column to the axis and rotate the loop so it starts where it leaves the
    // axis going outwards (bottom), ending where it returns (top).
    for p in &mut best {
        if p.x < 0.25 * cell {
            p.x = 0.0;
        }
    }
    let n = best.len();
    if let Some(k) = (0..n).find(|&k| best[k].x == 0.0 && best[(k + 1) % n].x > 0.0) {
        best.rotate_left(k);
        // Drop the run along the axis at the end.
        while best.len() > 2 && best[best.len() - 1].x == 0.0 && best[best.len() - 2].x == 0.0 {
            best.pop();
        }
    }
    best
}

/// Douglas-Peucker simplification of an open polyline, keeping the ends.
fn simplify(p: &[Vec2], tol: f32) -> Vec<Vec2> {
    if p.len() < 3 {
        return p.to_vec();
    }
    let mut keep = vec![false; p.len()];
    keep[0] = true;
    keep[p.len() - 1] = true;
    let mut stack = vec![(0usize, p.len() - 1)];
    while let Some((a, b)) = stack.pop() {
        let (pa, pb) = (p[a], p[b]);
        let ab = pb - pa;
        let mut far = (0.0f32, a);
        for (k, q) in p.iter().enumerate().take(b).skip(a + 1) {
            let t = ((*q - pa).dot(ab) / ab.length_squared().max(1e-20)).clamp(0.0, 1.0);
            let d = (*q - (pa + ab * t)).length();
            if d > far.0 {
                far = (d, k);
            }
        }
        if far.0 > tol {
            keep[far.1] = true;
            stack.push((a, far.1));
            stack.push((far.1, b));
        }
    }
    p.iter()
        .zip(keep)
        .filter(|(_, k)| *k)
        .map(|(q, _)| *q)
        .collect()
}

/// Revolves a profile outline about the `z` axis in `segments` steps.
fn revolve(line: &[Vec2], segments: usize, closed: bool) -> TriMesh {
    let mut m = TriMesh::default();
    // Each profile vertex becomes one pole vertex (on the axis) or a ring.
    let mut rings: Vec<Vec<u32>> = Vec::with_capacity(line.len());
    for q in line {
        let base = m.positions.len() as u32;
        if q.x == 0.0 {
            m.positions.push(Vec3::new(0.0, 0.0, q.y));
            rings.push(vec![base]);
        } else {
            for s in 0..segments {
                let a = s as f32 / segments as f32 * std::f32::consts::TAU;
                m.positions
                    .push(Vec3::new(q.x * a.cos(), q.x * a.sin(), q.y));
            }
            rings.push((base..base + segments as u32).collect());
        }
    }
    let n = line.len();
    let pairs = if closed { n } else { n - 1 };
    for k in 0..pairs {
        let (a, b) = (&rings[k], &rings[(k + 1) % n]);
        for s in 0..segments {
            let s1 = (s + 1) % segments;
            match (a.len(), b.len()) {
                (1, 1) => {}
                (1, _) => m.triangles.push([a[0], b[s], b[s1]]),
                (_, 1) => m.triangles.push([a[s], a[s1], b[0]]),
                _ => {
                    m.triangles.push([a[s], a[s1], b[s1]]);
                    m.triangles.push([a[s], b[s1], b[s]]);
                }
            }
        }
    }
    m
}

/// Mesh of the handle: a tube along the half circle, closed by flat caps in the plane
/// `x = centre.x`, inside the wall.
fn handle_mesh(h: &Handle, along: usize, around: usize) -> TriMesh {
    let mut m = TriMesh::default();
    let extra = 0.0f32;
    let (a0, a1) = (
        -std::f32::consts::FRAC_PI_2 - extra,
        std::f32::consts::FRAC_PI_2 + extra,
    );
    for i in 0..=along {
        let a = a0 + (a1 - a0) * i as f32 / along as f32;
        let dir = Vec3::new(a.cos(), 0.0, a.sin());
        let c = Vec3::new(h.centre.x, 0.0, h.centre.y) + dir * h.major_radius;
        for j in 0..around {
            let b = j as f32 / around as f32 * std::f32::consts::TAU;
            m.positions
                .push(c + (dir * b.cos() + Vec3::Y * b.sin()) * h.tube_radius);
        }
    }
    let ring = |i: usize, j: usize| (i * around + j % around) as u32;
    for i in 0..along {
        for j in 0..around {
            m.triangles
                .push([ring(i, j), ring(i + 1, j), ring(i + 1, j + 1)]);
            m.triangles
                .push([ring(i, j), ring(i + 1, j + 1), ring(i, j + 1)]);
        }
    }
    for i in [0, along] {
        for j in 1..around - 1 {
            m.triangles.push([ring(i, 0), ring(i, j), ring(i, j + 1)]);
        }
    }
    m
}

impl Container {
    /// The container's surface as a triangle mesh in its local frame, `segments` steps around
    /// the axis (64 is smooth at 400x300).
    pub fn mesh(&self, segments: usize) -> TriMesh {
        let segments = segments.max(8);
        let line = simplify(&outline(&self.profile, 1e-4), 2e-5);
        let closed = line.first().is_some_and(|p| p.x > 0.0);
        let mut m = revolve(&line, segments, closed);
        let body = self.profile.clone();
        let outward = |p: Vec3| {
            let r = Vec2::new(p.x, p.y).length();
            let g = body.distance(Vec2::new(r, p.z)).1;
            let radial = if r > 1e-9 {
                Vec3::new(p.x / r, p.y / r, 0.0)
            } else {
                Vec3::ZERO
            };
            (radial * g.x + Vec3::Z * g.y).normalize_or(Vec3::Z)
        };
        m.orient(outward);
        m.normals = m.positions.iter().map(|&p| outward(p)).collect();
        if let Some(h) = &self.handle {
            let mut hm = handle_mesh(h, 48, 16);
            let hd = |p: Vec3| h_outward(h, p);
            hm.orient(hd);
            hm.normals = hm.positions.iter().map(|&p| hd(p)).collect();
            m.append(hm);
        }
        m
    }
}

fn h_outward(h: &Handle, p: Vec3) -> Vec3 {
    // Direction from the tube's centre circle to p.
    let u = Vec2::new(p.x - h.centre.x, p.z - h.centre.y);
    let c = u.normalize_or(Vec2::X) * h.major_radius;
    (Vec3::new(u.x - c.x, p.y, u.y - c.y)).normalize_or(Vec3::X)
}

impl Table {
    /// The table top as a box mesh, its upper face at `z = 0`.
    pub fn mesh(&self) -> TriMesh {
        let (x, y, t) = (0.5 * self.size[0], 0.5 * self.size[1], self.thickness);
        let mut m = TriMesh::default();
        for k in 0..8 {
            m.positions.push(Vec3::new(
                if k & 1 == 0 { -x } else { x },
                if k & 2 == 0 { -y } else { y },
                if k & 4 == 0 { -t } else { 0.0 },
            ));
        }
        let quads = [
            [0, 1, 3, 2],
            [4, 6, 7, 5],
            [0, 4, 5, 1],
            [2, 3, 7, 6],
            [0, 2, 6, 4],
            [1, 5, 7, 3],
        ];
        for q in quads {
            m.triangles.push([q[0], q[1], q[2]]);
            m.triangles.push([q[0], q[2], q[3]]);
        }
        let c = Vec3::new(0.0, 0.0, -0.5 * t);
        m.orient(|p| p - c);
        // Flat faces: give the top face's normal to its corners (the renderer uses face normals
        // for boxes).
        m.normals = m
            .positions
            .iter()
            .map(|p| if p.z == 0.0 { Vec3::Z } else { -Vec3::Z })
            .collect();
        m
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// An octahedron (a sphere: genus 0) and a torus of 4 x 4 quads (genus 1), in one mesh.
    #[test]
    fn pieces_count_components_and_their_genus() {
        let mut m = TriMesh::default();
        let o = [Vec3::X, -Vec3::X, Vec3::Y, -Vec3::Y, Vec3::Z, -Vec3::Z];
        m.positions.extend(o);
        for (a, b) in [(0, 2), (2, 1), (1, 3), (3, 0)] {
            m.triangles.push([a, b, 4]);
            m.triangles.push([b, a, 5]);
        }
        let base = m.positions.len() as u32;
        let n = 4u32;
        for i in 0..n {
            for j in 0..n {
                let (u, v) = (i as f32, j as f32);
                m.positions.push(Vec3::new(u, v, 10.0));
                let id = |i: u32, j: u32| base + (i % n) * n + (j % n);
                let (a, b, c, d) = (id(i, j), id(i + 1, j), id(i + 1, j + 1), id(i, j + 1));
                m.triangles.push([a, b, c]);
                m.triangles.push([a, c, d]);
            }
        }
        m.normals = vec![Vec3::Z; m.positions.len()];
        let p = m.pieces();
        assert_eq!(p.len(), 2);
        assert_eq!((p[0].faces, p[0].euler(), p[0].genus()), (32, 0, Some(1)));
        assert_eq!((p[1].faces, p[1].euler(), p[1].genus()), (8, 2, Some(0)));
        // An open piece (one triangle) has no genus.
        let mut open = TriMesh::default();
        open.positions = vec![Vec3::ZERO, Vec3::X, Vec3::Y];
        open.triangles = vec![[0, 1, 2]];
        assert_eq!(open.pieces()[0].genus(), None);
        assert_eq!(open.pieces()[0].boundary_edges, 3);
    }
    use crate::container::ContainerKind;
    use crate::sdf::Sdf;

    #[test]
    fn container_meshes_lie_on_the_surface_and_enclose_the_wall_volume() {
        for kind in ContainerKind::ALL {
            let c = Container::new(kind);
            let m = c.mesh(96);
            assert!(m.triangles.len() > 500, "{kind}");
            for p in &m.positions {
                let d = c.distance(*p).0;
                // Handle caps are buried in the wall (inside), all else on the surface.
                assert!(d < 1e-4, "{kind}: vertex {p} at distance {d}");
            }
            // Volume of the wall from the body mesh (without handle) vs a Monte-Carlo-free
            // estimate: the revolved profile's area times 2 pi times its centroid radius.
            let body = Container {
                handle: None,
                ..c.clone()
            }
            .mesh(96);
            let v = body.volume();
            assert!(v > 0.0, "{kind}: volume {v} (winding)");
            let (lo, hi) = c.profile.bounds();
            let (mut area_moment, cell) = (0.0f64, 5e-5f32);
            let (nr, nz) = (
                ((hi.x - lo.x) / cell) as usize + 1,
                ((hi.y - lo.y) / cell) as usize + 1,
            );
            for j in 0..nz {
                for i in 0..nr {
                    let q = Vec2::new(
                        lo.x + (i as f32 + 0.5) * cell,
                        lo.y + (j as f32 + 0.5) * cell,
                    );
                    if c.profile.distance(q).0 < 0.0 {
                        area_moment += (q.x * cell * cell) as f64;
                    }
                }
            }
            let pappus = std::f64::consts::TAU * area_moment;
            assert!(
                (v - pappus).abs() / pappus < 0.02,
                "{kind}: mesh {v} vs {pappus}"
            );
        }
    }

    #[test]
    fn table_mesh_is_a_closed_box() {
        let t = Table::default();
        let m = t.mesh();
        let v = m.volume();
        assert!((v - (1.2 * 0.8 * 0.03) as f64).abs() < 1e-6, "{v}");
    }
}
