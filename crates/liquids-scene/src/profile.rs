//! Meridian profiles of solids of revolution.
//!
//! A container wall is described in its meridian half-plane `(r, z)` (metres, `r >= 0` the
//! distance from the container's axis, `z` the height above its base) as one or more *strokes*:
//! polylines swept by a disc of a fixed radius (half the wall thickness). The solid of revolution
//! is the set of points whose `(r, z)` lies within a stroke. Rims, beads and feet are extra
//! strokes. The signed distance of a point to such a solid is exactly the 2-D distance of its
//! `(r, z)` to the strokes minus their radius, because the nearest surface point of a solid of
//! revolution always lies in the point's own meridian plane.

use glam::Vec2;
use serde::{Deserialize, Serialize};

/// A polyline swept by a disc: one piece of a container wall in the meridian plane.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Stroke {
    /// Polyline vertices `(r, z)` in metres; at least one.
    pub points: Vec<Vec2>,
    /// Radius of the sweeping disc in metres (half the wall thickness).
    pub radius: f32,
}

impl Stroke {
    /// A stroke through `points` (`(r, z)` pairs in metres) with wall thickness `thickness` (m).
    pub fn new(points: &[(f32, f32)], thickness: f32) -> Self {
        Stroke {
            points: points.iter().map(|&(r, z)| Vec2::new(r, z)).collect(),
            radius: 0.5 * thickness,
        }
    }

    /// Signed distance (m) from `q = (r, z)` to this stroke, and the unit gradient.
    fn distance(&self, q: Vec2) -> (f32, Vec2) {
        let mut best = f32::INFINITY;
        let mut best_dir = Vec2::Y;
        let mut consider = |c: Vec2| {
            let d = q - c;
            let l2 = d.length_squared();
            if l2 < best {
                best = l2;
                best_dir = d;
            }
        };
        if self.points.len() == 1 {
            consider(self.points[0]);
        }
        for w in self.points.windows(2) {
            let (a, b) = (w[0], w[1]);
            let ab = b - a;
            let t = ((q - a).dot(ab) / ab.length_squared().max(f32::MIN_POSITIVE)).clamp(0.0, 1.0);
            consider(a + ab * t);
        }
        let len = best.sqrt();
        let dir = if len > 1e-12 { best_dir / len } else { Vec2::Y };
        (len - self.radius, dir)
    }
}

/// A union of strokes: the meridian profile of one solid of revolution.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Profile {
    /// The strokes; the solid is their union.
    pub strokes: Vec<Stroke>,
}

impl Profile {
    /// Signed distance (m) from `q = (r, z)` to the profile (negative inside the wall) and the
    /// unit gradient of the distance in the `(r, z)` plane.
    ///
    /// Exact outside the solid; inside, where strokes overlap, it is the distance to the surface
    /// of the deepest stroke (the sign is always exact).
    pub fn distance(&self, q: Vec2) -> (f32, Vec2) {
        let mut best = (f32::INFINITY, Vec2::Y);
        for s in &self.strokes {
            let d = s.distance(q);
            if d.0 < best.0 {
                best = d;
            }
        }
        best
    }

    /// Axis-aligned bounds `(min, max)` of the profile in `(r, z)`, metres.
    pub fn bounds(&self) -> (Vec2, Vec2) {
        let mut lo = Vec2::splat(f32::INFINITY);
        let mut hi = Vec2::splat(f32::NEG_INFINITY);
        for s in &self.strokes {
            for p in &s.points {
                lo = lo.min(*p - Vec2::splat(s.radius));
                hi = hi.max(*p + Vec2::splat(s.radius));
            }
        }
        (lo.max(Vec2::new(0.0, f32::NEG_INFINITY)), hi)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn stroke_distance_is_euclidean_minus_radius() {
        let s = Stroke::new(&[(0.0, 0.0), (1.0, 0.0)], 0.2);
        let (d, g) = s.distance(Vec2::new(0.5, 0.5));
        assert!((d - 0.4).abs() < 1e-6);
        assert!((g - Vec2::Y).length() < 1e-6);
        let (d, g) = s.distance(Vec2::new(2.0, 0.0));
        assert!((d - 0.9).abs() < 1e-6);
        assert!((g - Vec2::X).length() < 1e-6);
        assert!(s.distance(Vec2::new(0.3, 0.05)).0 < 0.0);
    }

    #[test]
    fn profile_is_union_of_strokes() {
        let p = Profile {
            strokes: vec![
                Stroke::new(&[(0.0, 0.0), (1.0, 0.0)], 0.2),
                Stroke::new(&[(1.0, 0.0), (1.0, 1.0)], 0.2),
            ],
        };
        assert!((p.distance(Vec2::new(0.5, 0.5)).0 - 0.4).abs() < 1e-6);
        assert!((p.distance(Vec2::new(0.9, 0.5)).0 + 0.0).abs() < 1e-6);
        let (lo, hi) = p.bounds();
        assert_eq!(lo, Vec2::new(0.0, -0.1));
        assert_eq!(hi, Vec2::new(1.1, 1.1));
    }
}
