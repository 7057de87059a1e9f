//! Rays.

use glam::Vec3;

/// A ray `origin + t * dir` for `t > t_min`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Ray {
    /// Origin (m).
    pub origin: Vec3,
    /// Unit direction.
    pub dir: Vec3,
    /// Hits closer than this are ignored (m), to step off the surface a ray starts on.
    pub t_min: f32,
}

impl Ray {
    /// A ray from `origin` along `dir` (normalised here), `t_min = 0`.
    pub fn new(origin: Vec3, dir: Vec3) -> Ray {
        Ray {
            origin,
            dir: dir.normalize(),
            t_min: 0.0,
        }
    }

    /// The point at distance `t`.
    pub fn at(&self, t: f32) -> Vec3 {
        self.origin + t * self.dir
    }
}
