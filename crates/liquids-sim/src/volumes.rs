//! `volumes.csv`: where the liquid is at every frame, in millilitres, from the particles.
//!
//! ```text
//! frame,t_s,source_ml,target_ml,table_ml,elsewhere_ml
//! 0,0.000000,182.412,0.000,0.000,0.000
//! ```
//!
//! A particle counts as in the source when its centre is inside the source's cavity (up to one
//! spacing above its spill height, at the frame's pose), in the target when inside the target's
//! cavity (up to two spacings above its brim: liquid heaped there), on the table within three
//! spacings of the table top, and elsewhere otherwise (in flight, or clinging to a container's
//! outside). A volume is the count times the particle volume (spacing cubed, the volume each
//! particle carries at rest density). These are the truths of the pouring task: how much has
//! been poured (`target_ml`), how much is left (`source_ml`), how much was spilled.
//!
//! This module owns the file: [`crate::scripted::simulate`] writes it; [`read`] reads it, and
//! [`read_or_measure`] also serves simulation directories made before it existed, by measuring
//! their particle frames.

use std::fmt::Write as _;
use std::path::Path;

use glam::Vec3;
use liquids_scene::{Pose, Scene};

use crate::{io_err, write_atomic, Error, Result};

/// The file's name in a simulation directory.
pub const FILE: &str = "volumes.csv";

const HEADER: &str = "frame,t_s,source_ml,target_ml,table_ml,elsewhere_ml";

/// The liquid's whereabouts at one frame (millilitres).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FrameVolumes {
    /// Frame index.
    pub frame: usize,
    /// Time (s): `frame / fps`.
    pub t_s: f64,
    /// In the source's cavity (ml).
    pub source_ml: f64,
    /// In the target's cavity (ml).
    pub target_ml: f64,
    /// On the table, outside both containers (ml).
    pub table_ml: f64,
    /// Anywhere else: in flight, or on a container's outside (ml).
    pub elsewhere_ml: f64,
}

/// Particles `[in source, in target, on table, elsewhere]` with the source at `source_pose`.
pub fn counts(scene: &Scene, source_pose: &Pose, x: &[Vec3], spacing: f32) -> [usize; 4] {
    let mut n = [0usize; 4];
    for p in x {
        let k = if scene
            .source
            .in_cavity(source_pose.inverse_apply(*p), spacing)
        {
            0
        } else if scene.target.in_cavity(*p, 2.0 * spacing) {
            1
        } else if p.z < 3.0 * spacing {
            2
        } else {
            3
        };
        n[k] += 1;
    }
    n
}

/// The volumes at frame `frame` (of `fps` frames per second) of particles `x` at `spacing` (m),
/// the source at `source_pose`.
pub fn measure(
    scene: &Scene,
    source_pose: &Pose,
    x: &[Vec3],
    spacing: f32,
    frame: usize,
    fps: f64,
) -> FrameVolumes {
    let [s, t, b, e] = counts(scene, source_pose, x, spacing);
    let ml = |n: usize| n as f64 * (spacing as f64).powi(3) * 1e6;
    FrameVolumes {
        frame,
        t_s: frame as f64 / fps,
        source_ml: ml(s),
        target_ml: ml(t),
        table_ml: ml(b),
        elsewhere_ml: ml(e),
    }
}

/// The CSV text of `rows`.
pub fn to_csv(rows: &[FrameVolumes]) -> String {
    let mut s = String::with_capacity(48 * (rows.len() + 1));
    s.push_str(HEADER);
    s.push('\n');
    for r in rows {
        let _ = writeln!(
            s,
            "{},{:.6},{:.3},{:.3},{:.3},{:.3}",
            r.frame, r.t_s, r.source_ml, r.target_ml, r.table_ml, r.elsewhere_ml
        );
    }
    s
}

/// Writes `dir/volumes.csv` atomically.
pub fn write(dir: &Path, rows: &[FrameVolumes]) -> Result<()> {
    write_atomic(&dir.join(FILE), to_csv(rows).as_bytes())
}

/// Reads `dir/volumes.csv`; an error names the file and the line.
pub fn read(dir: &Path) -> Result<Vec<FrameVolumes>> {
    let path = dir.join(FILE);
    let text = std::fs::read_to_string(&path).map_err(io_err(&path))?;
    let bad = |line: usize, what: String| Error::Format {
        path: path.clone(),
        what: format!("line {line}: {what}"),
    };
    let mut lines = text.lines();
    if lines.next() != Some(HEADER) {
        return Err(bad(1, format!("expected the header {HEADER:?}")));
    }
    lines
        .enumerate()
        .map(|(i, l)| {
            let f: Vec<&str> = l.split(',').collect();
            if f.len() != 6 {
                return Err(bad(i + 2, format!("{} fields, expected 6", f.len())));
            }
            let num = |k: usize| {
                f[k].parse::<f64>()
                    .ok()
                    .filter(|v| v.is_finite())
                    .ok_or_else(|| bad(i + 2, format!("{:?} is not a number", f[k])))
            };
            Ok(FrameVolumes {
                frame: f[0]
                    .parse()
                    .map_err(|_| bad(i + 2, format!("{:?} is not a frame index", f[0])))?,
                t_s: num(1)?,
                source_ml: num(2)?,
                target_ml: num(3)?,
                table_ml: num(4)?,
                elsewhere_ml: num(5)?,
            })
        })
        .collect()
}

/// `dir/volumes.csv`, or, for a simulation directory made before the file existed, the same
/// measured from its particle frames and poses (nothing is written).
pub fn read_or_measure(dir: &Path) -> Result<Vec<FrameVolumes>> {
    if dir.join(FILE).exists() {
        return read(dir);
    }
    let meta = crate::sim_dir::read_meta(dir)?;
    let poses = crate::sim_dir::read_poses(dir)?;
    let scene = Scene::new(meta.config.scene)?;
    let mut frames = crate::FramesReader::open(dir)?;
    let spacing = meta.config.solver.spacing;
    (0..frames.len())
        .map(|k| {
            let pose = poses
                .frames
                .get(k)
                .map(|f| f.source)
                .ok_or_else(|| Error::Format {
                    path: dir.join("poses.json"),
                    what: format!("no pose for frame {k}"),
                })?;
            let f = frames.frame(k)?;
            Ok(measure(&scene, &pose, &f.positions, spacing, k, poses.fps))
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn row(frame: usize) -> FrameVolumes {
        FrameVolumes {
            frame,
            t_s: frame as f64 / 30.0,
            source_ml: 100.0 - frame as f64,
            target_ml: frame as f64 * 0.75,
            table_ml: 0.125,
            elsewhere_ml: frame as f64 * 0.125,
        }
    }

    #[test]
    fn volumes_round_trip_through_the_csv_and_bad_lines_are_named() {
        let dir = tempfile::tempdir().unwrap();
        let rows: Vec<FrameVolumes> = (0..5).map(row).collect();
        write(dir.path(), &rows).unwrap();
        let back = read(dir.path()).unwrap();
        assert_eq!(back.len(), 5);
        for (a, b) in rows.iter().zip(&back) {
            assert_eq!(a.frame, b.frame);
            assert!((a.t_s - b.t_s).abs() < 1e-6 && (a.target_ml - b.target_ml).abs() < 1e-3);
        }
        let path = dir.path().join(FILE);
        std::fs::write(&path, format!("{HEADER}\n0,0,1,2,3\n")).unwrap();
        let e = read(dir.path()).unwrap_err().to_string();
        assert!(e.contains("volumes.csv") && e.contains("line 2"), "{e}");
        std::fs::write(&path, "frame,t\n").unwrap();
        assert!(read(dir.path()).unwrap_err().to_string().contains("header"));
    }
}
