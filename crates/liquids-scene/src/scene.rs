//! A pouring scene: source above and beside the target on a table, a fill level, a trajectory.

use glam::{Quat, Vec3};
use serde::{Deserialize, Serialize};

use crate::container::{Container, ContainerKind};
use crate::pose::Pose;
use crate::sdf::Table;
use crate::trajectory::Trajectory;
use crate::{Error, Result};

/// What makes one of the 81 pouring scenes.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct SceneConfig {
    /// The pouring container (cup, bottle or mug).
    pub source: ContainerKind,
    /// The receiving container (bowl, dog dish or fruit bowl).
    pub target: ContainerKind,
    /// Initial fill of the source as a fraction of its brimful volume, in (0, 1).
    pub fill: f64,
    /// How the source is tilted over time.
    pub trajectory: Trajectory,
}

impl Default for SceneConfig {
    fn default() -> Self {
        SceneConfig {
            source: ContainerKind::Cup,
            target: ContainerKind::Bowl,
            fill: 0.6,
            trajectory: Trajectory::Slow,
        }
    }
}

impl SceneConfig {
    /// The fill levels of the specification.
    pub const FILLS: [f64; 3] = [0.3, 0.6, 0.9];

    /// All 81 scenes of the specification, in a fixed order (source, target, fill, trajectory).
    pub fn all() -> Vec<SceneConfig> {
        let mut v = Vec::with_capacity(81);
        for source in ContainerKind::SOURCES {
            for target in ContainerKind::TARGETS {
                for fill in Self::FILLS {
                    for trajectory in Trajectory::ALL {
                        v.push(SceneConfig {
                            source,
                            target,
                            fill,
                            trajectory,
                        });
                    }
                }
            }
        }
        v
    }

    /// A stable identifier such as `cup-dog-dish-60-slow`.
    pub fn id(&self) -> String {
        format!(
            "{}-{}-{}-{}",
            self.source,
            self.target,
            (self.fill * 100.0).round() as i64,
            self.trajectory
        )
    }

    /// Checks the roles and the fill.
    pub fn validate(&self) -> Result<()> {
        if !self.source.is_source() {
            return Err(Error::WrongRole {
                given: self.source,
                role: "source",
            });
        }
        if self.target.is_source() {
            return Err(Error::WrongRole {
                given: self.target,
                role: "target",
            });
        }
        if !(self.fill > 0.0 && self.fill < 1.0) {
            return Err(Error::BadFill(self.fill));
        }
        Ok(())
    }
}

/// Vertical gap (m) between the source's base and the target's top at t = 0.
pub const CLEARANCE: f32 = 0.02;
/// Where the lip sits over the target, as a fraction of the target's inner rim radius towards
/// the source. A bottle's narrow neck shoots a jet that carries well past the lip, so its lip
/// sits just inside the near rim (0.9) and the jet lands in the target; cups and mugs pour a
/// sheet that falls close to the lip, so theirs sits nearer the middle (0.35).
pub fn lip_offset(source: ContainerKind) -> f32 {
    match source {
        ContainerKind::Bottle => 0.9,
        _ => 0.35,
    }
}

/// A pouring scene, in world coordinates: metres, `z` up, the table top at `z = 0`, the target
/// centred at the origin, the source on the `+x` side pouring towards `-x`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Scene {
    /// The configuration this scene was built from.
    pub config: SceneConfig,
    /// The source container (local frame).
    pub source: Container,
    /// The target container (local frame).
    pub target: Container,
    /// The table.
    pub table: Table,
    /// The pouring axis passes through this world point, along `y`.
    pub pivot: Vec3,
    /// The source's lip in its local frame (the point that sits on the pivot).
    pub lip: Vec3,
    /// Height (m) of the liquid surface in the upright source's local frame.
    pub fill_height: f32,
}

impl Scene {
    /// Builds the scene for `config`.
    pub fn new(config: SceneConfig) -> Result<Scene> {
        config.validate()?;
        let source = Container::new(config.source);
        let target = Container::new(config.target);
        let fill_height = source.fill_height(config.fill)?;
        let lip = source.lip();
        let rim = target.cavity.radius_at(target.cavity.z_spill);
        let pivot = Vec3::new(
            lip_offset(config.source) * rim,
            0.0,
            target.height() + CLEARANCE + lip.z,
        );
        Ok(Scene {
            config,
            source,
            target,
            table: Table::default(),
            pivot,
            lip,
            fill_height,
        })
    }

    /// The source's tilt (degrees) at time `t` (s).
    pub fn tilt_deg(&self, t: f64) -> f64 {
        self.config.trajectory.angle_deg(t)
    }

    /// The source's pose at time `t` (s): rotated by the tilt about the `y` axis through the
    /// pivot, mouth towards `-x`.
    pub fn source_pose(&self, t: f64) -> Pose {
        self.source_pose_at(self.tilt_deg(t))
    }

    /// The source's pose at tilt `tilt_deg` (degrees; 0 upright) about the pivot, whatever
    /// the trajectory (a controller's pour).
    pub fn source_pose_at(&self, tilt_deg: f64) -> Pose {
        let rotation = Quat::from_rotation_y(-(tilt_deg.to_radians() as f32));
        Pose {
            rotation,
            translation: self.pivot - rotation * self.lip,
        }
    }

    /// The target's pose (static, standing on the table at the origin).
    pub fn target_pose(&self) -> Pose {
        Pose::IDENTITY
    }

    /// The world point where the camera rig aims: between the lip and the target's bottom.
    pub fn focus(&self) -> Vec3 {
        Vec3::new(0.5 * self.pivot.x, 0.0, 0.5 * self.pivot.z)
    }

    /// Poses of the source and target at every frame `k / fps`, `k = 0..frames`.
    pub fn frame_poses(&self, frames: usize, fps: f64) -> Vec<FramePoses> {
        (0..frames)
            .map(|k| {
                let t = k as f64 / fps;
                FramePoses {
                    frame: k,
                    time_s: t,
                    tilt_deg: self.tilt_deg(t),
                    source: self.source_pose(t),
                    target: self.target_pose(),
                }
            })
            .collect()
    }
}

/// The container poses at one frame.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct FramePoses {
    /// Frame index.
    pub frame: usize,
    /// Time of the frame (s).
    pub time_s: f64,
    /// Tilt of the source (degrees).
    pub tilt_deg: f64,
    /// Source pose, local to world.
    pub source: Pose,
    /// Target pose, local to world.
    pub target: Pose,
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sdf::Sdf;

    #[test]
    fn pivot_stays_fixed_and_lip_on_it() {
        let s = Scene::new(SceneConfig::default()).unwrap();
        for t in [0.0, 3.0, 11.0, 15.0] {
            assert!((s.source_pose(t).apply(s.lip) - s.pivot).length() < 1e-6);
        }
    }

    #[test]
    fn source_tips_mouth_towards_minus_x() {
        let s = Scene::new(SceneConfig {
            trajectory: Trajectory::Fast,
            ..Default::default()
        })
        .unwrap();
        let up = s.source_pose(5.0).apply_vector(Vec3::Z);
        assert!((up - Vec3::new(-1.0, 0.0, 0.0)).length() < 1e-5, "{up}");
    }

    #[test]
    fn source_never_touches_target_or_table() {
        for c in SceneConfig::all() {
            let s = Scene::new(c).unwrap();
            let src = &s.source;
            let b = src.bounds();
            for k in 0..=60 {
                let t = k as f64 * 0.25;
                let pose = s.source_pose(t);
                // Sample the source's bounding box corners and rim: all above the target's top
                // or outside its radius, and above the table.
                for i in 0..8 {
                    let corner = Vec3::new(
                        if i & 1 == 0 { b.min.x } else { b.max.x },
                        if i & 2 == 0 { b.min.y } else { b.max.y },
                        if i & 4 == 0 { b.min.z } else { b.max.z },
                    );
                    let w = pose.apply(corner);
                    assert!(w.z > 0.0, "{} at {t}: below table", c.id());
                }
                for z in [b.min.z, 0.5 * (b.min.z + b.max.z)] {
                    for r in [0.0, src.radius()] {
                        let w = pose.apply(Vec3::new(r, 0.0, z));
                        let tgt = s.target.distance(w).0;
                        assert!(tgt > 0.005, "{} at {t}: {tgt}", c.id());
                    }
                }
            }
        }
    }

    #[test]
    fn ids_are_unique_and_readable() {
        let all = SceneConfig::all();
        assert_eq!(all.len(), 81);
        let mut ids: Vec<_> = all.iter().map(|c| c.id()).collect();
        assert_eq!(ids[0], "cup-bowl-30-slow");
        ids.sort();
        ids.dedup();
        assert_eq!(ids.len(), 81);
    }

    #[test]
    fn bad_roles_and_fills_are_refused() {
        let c = SceneConfig {
            source: ContainerKind::Bowl,
            ..Default::default()
        };
        assert!(Scene::new(c).is_err());
        let c = SceneConfig {
            fill: 1.2,
            ..Default::default()
        };
        assert!(Scene::new(c).unwrap_err().to_string().contains("1.2"));
    }
}
