//! Rigid poses: local container frame to world frame.

use glam::{Mat3, Quat, Vec3};
use serde::{Deserialize, Serialize};

/// A rigid transform `world = rotation * local + translation` (metres).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Pose {
    /// Rotation as a unit quaternion, serialised `[x, y, z, w]`.
    pub rotation: Quat,
    /// Translation (m).
    pub translation: Vec3,
}

impl Pose {
    /// The identity pose.
    pub const IDENTITY: Pose = Pose {
        rotation: Quat::IDENTITY,
        translation: Vec3::ZERO,
    };

    /// A pure translation.
    pub fn from_translation(t: Vec3) -> Pose {
        Pose {
            rotation: Quat::IDENTITY,
            translation: t,
        }
    }

    /// Maps a local point to the world.
    pub fn apply(&self, p: Vec3) -> Vec3 {
        self.rotation * p + self.translation
    }

    /// Maps a local direction to the world.
    pub fn apply_vector(&self, v: Vec3) -> Vec3 {
        self.rotation * v
    }

    /// Maps a world point to the local frame.
    pub fn inverse_apply(&self, p: Vec3) -> Vec3 {
        self.rotation.inverse() * (p - self.translation)
    }

    /// The row-major 4x4 matrix `[R t; 0 1]`.
    pub fn matrix(&self) -> [[f32; 4]; 4] {
        let r = Mat3::from_quat(self.rotation);
        let mut m = [[0.0; 4]; 4];
        for (i, row) in m.iter_mut().enumerate().take(3) {
            for (j, v) in row.iter_mut().enumerate().take(3) {
                *v = r.col(j)[i];
            }
            row[3] = self.translation[i];
        }
        m[3][3] = 1.0;
        m
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn inverse_undoes_apply() {
        let p = Pose {
            rotation: Quat::from_rotation_y(0.7),
            translation: Vec3::new(0.1, -0.2, 0.3),
        };
        let x = Vec3::new(0.05, 0.02, -0.04);
        assert!((p.inverse_apply(p.apply(x)) - x).length() < 1e-6);
        let m = p.matrix();
        let y = p.apply(x);
        for i in 0..3 {
            let v = m[i][0] * x.x + m[i][1] * x.y + m[i][2] * x.z + m[i][3];
            assert!((v - y[i]).abs() < 1e-6);
        }
    }
}
