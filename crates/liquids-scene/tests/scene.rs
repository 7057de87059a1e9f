//! Integration tests of the scene crate: every scene builds, pours into its target, and has
//! meshes and poses for the renderer.

use glam::Vec3;
use liquids_scene::{Container, ContainerKind, Scene, SceneConfig, Sdf, Trajectory};

#[test]
fn every_scene_builds_with_lip_over_the_target() {
    for c in SceneConfig::all() {
        let s = Scene::new(c).unwrap();
        // The lip is over the target's opening, above its rim.
        let rim = s.target.cavity.radius_at(s.target.cavity.z_spill);
        assert!(s.pivot.x.abs() < rim, "{}", c.id());
        assert!(s.pivot.z > s.target.height(), "{}", c.id());
        // The fill height holds the requested share of the source.
        let v = s.source.cavity.volume_below(s.fill_height) / s.source.capacity();
        assert!((v - c.fill).abs() < 1e-3, "{}: {v}", c.id());
    }
}

#[test]
fn poses_at_every_frame_follow_the_trajectory() {
    let s = Scene::new(SceneConfig {
        trajectory: Trajectory::Partial,
        ..Default::default()
    })
    .unwrap();
    let poses = s.frame_poses(450, 30.0);
    assert_eq!(poses.len(), 450);
    assert_eq!(poses[150].tilt_deg, 100.0);
    assert!((poses[240].tilt_deg - 80.0).abs() < 1e-9);
    for p in &poses {
        assert_eq!(p.target, s.target_pose());
        // The source's axis makes the tilt angle with the vertical.
        let axis = p.source.apply_vector(Vec3::Z);
        let angle = axis.z.clamp(-1.0, 1.0).acos().to_degrees() as f64;
        assert!(
            (angle - p.tilt_deg).abs() < 1e-3,
            "frame {}: {angle} vs {}",
            p.frame,
            p.tilt_deg
        );
    }
    let json = serde_json::to_string(&poses[10]).unwrap();
    assert!(json.contains("rotation") && json.contains("translation"));
}

#[test]
fn meshes_match_the_distance_field() {
    for k in ContainerKind::ALL {
        let c = Container::new(k);
        let m = c.mesh(64);
        assert_eq!(m.positions.len(), m.normals.len());
        // Vertex normals point out of the solid: a fifth of a millimetre along them is outside.
        // (Handle vertices buried in the mug's wall are not on the surface and are skipped.)
        for (p, n) in m.positions.iter().zip(&m.normals).step_by(7) {
            if c.distance(*p).0 < -1e-4 {
                continue;
            }
            let d = c.distance(*p + *n * 2e-4).0;
            assert!(d > 0.0 && d < 2.5e-4, "{k}: {d} at {p}");
        }
        // Every triangle winds counter-clockwise about its vertices' normals.
        for t in &m.triangles {
            let [a, b, e] = t.map(|i| m.positions[i as usize]);
            let face = (b - a).cross(e - a);
            let n: Vec3 = t.iter().map(|&i| m.normals[i as usize]).sum();
            assert!(face.dot(n) >= 0.0, "{k}: triangle {t:?} winds inwards");
        }
        let b = c.bounds();
        for p in &m.positions {
            assert!(
                p.cmpge(b.min - Vec3::splat(1e-4)).all()
                    && p.cmple(b.max + Vec3::splat(1e-4)).all()
            );
        }
    }
}
