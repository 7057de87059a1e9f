//! One frame's scene written out for other renderers and for inspection: the meshes in world
//! coordinates as ASCII PLY (positions, normals, triangles), the panorama as it was used (an
//! HDR one as `env.exr`: linear radiance times its exposure, `2^EV L`, which is what a
//! physically based renderer should be given; an 8-bit one as `env.png`, display values), the
//! background frame as PNG, and the camera, lights, liquid index, panorama and background
//! plane as `scene.json`. The Blender Cycles comparison in BENCHMARKS.md renders exactly this.

use std::fmt::Write as _;
use std::path::Path;

use glam::Vec3;
use liquids_scene::{Pose, TriMesh};
use serde_json::json;

use crate::background::{Environment, Image};
use crate::camera::Camera;
use crate::trace::{BackgroundPlane, PointLight};
use crate::{io_err, Error, Result};

/// Writes `mesh`, placed by `pose`, as an ASCII PLY file.
pub fn write_ply(path: &Path, mesh: &TriMesh, pose: &Pose) -> Result<()> {
    let mut s = String::new();
    let _ = write!(
        s,
        "ply\nformat ascii 1.0\ncomment liquids-render\nelement vertex {}\nproperty float x\nproperty float y\nproperty float z\nproperty float nx\nproperty float ny\nproperty float nz\nelement face {}\nproperty list uchar int vertex_indices\nend_header\n",
        mesh.positions.len(),
        mesh.triangles.len()
    );
    for (p, n) in mesh.positions.iter().zip(&mesh.normals) {
        let (p, n) = (pose.apply(*p), pose.apply_vector(*n));
        let _ = writeln!(s, "{} {} {} {} {} {}", p.x, p.y, p.z, n.x, n.y, n.z);
    }
    for t in &mesh.triangles {
        let _ = writeln!(s, "3 {} {} {}", t[0], t[1], t[2]);
    }
    std::fs::write(path, s).map_err(io_err(path))
}

/// Writes an image as an 8-bit PNG.
pub fn write_png(path: &Path, img: &Image) -> Result<()> {
    let bytes: Vec<u8> = img
        .pixels
        .iter()
        .flat_map(|c| {
            (c.clamp(Vec3::ZERO, Vec3::ONE) * 255.0)
                .round()
                .to_array()
                .map(|v| v as u8)
        })
        .collect();
    image::RgbImage::from_raw(img.width, img.height, bytes)
        .ok_or_else(|| Error::Image {
            path: path.to_path_buf(),
            what: "image size mismatch".into(),
        })?
        .save(path)
        .map_err(|e| Error::Image {
            path: path.to_path_buf(),
            what: e.to_string(),
        })
}

/// Writes linear RGB as a 32-bit float OpenEXR file.
pub fn write_exr(path: &Path, img: &Image) -> Result<()> {
    let data: Vec<f32> = img.pixels.iter().flat_map(|c| c.to_array()).collect();
    image::Rgb32FImage::from_raw(img.width, img.height, data)
        .ok_or_else(|| Error::Image {
            path: path.to_path_buf(),
            what: "image size mismatch".into(),
        })?
        .save_with_format(path, image::ImageFormat::OpenExr)
        .map_err(|e| Error::Image {
            path: path.to_path_buf(),
            what: e.to_string(),
        })
}

/// The meshes of one frame, each with its pose.
pub struct ExportMeshes<'a> {
    /// Source container.
    pub cup: (&'a TriMesh, Pose),
    /// Target container.
    pub bowl: (&'a TriMesh, Pose),
    /// Table.
    pub table: &'a TriMesh,
    /// Liquid surface (world frame), if any.
    pub liquid: Option<&'a TriMesh>,
}

/// Writes the scene of one frame into `dir`.
#[allow(clippy::too_many_arguments)]
pub fn write_scene(
    dir: &Path,
    meshes: &ExportMeshes,
    camera: &Camera,
    focus: Vec3,
    lights: &[PointLight],
    ior: f32,
    env: &Environment,
    plane: &BackgroundPlane,
) -> Result<()> {
    std::fs::create_dir_all(dir).map_err(io_err(dir))?;
    write_ply(&dir.join("cup.ply"), meshes.cup.0, &meshes.cup.1)?;
    write_ply(&dir.join("bowl.ply"), meshes.bowl.0, &meshes.bowl.1)?;
    write_ply(&dir.join("table.ply"), meshes.table, &Pose::IDENTITY)?;
    if let Some(l) = meshes.liquid {
        write_ply(&dir.join("liquid.ply"), l, &Pose::IDENTITY)?;
    }
    let environment = match env.exposed_radiance() {
        Some((radiance, ev)) => {
            write_exr(&dir.join("env.exr"), &radiance)?;
            json!({"image": "env.exr", "values": "linear radiance, exposure applied", "exposure_ev": ev, "yaw_rad": env.yaw()})
        }
        None => {
            write_png(&dir.join("env.png"), env.image())?;
            json!({"image": "env.png", "values": "display (8-bit)", "yaw_rad": env.yaw()})
        }
    };
    write_png(&dir.join("bg.png"), &plane.image)?;
    let v = |p: Vec3| json!([p.x, p.y, p.z]);
    let doc = json!({
        "camera": {"eye": v(camera.eye), "target": v(focus), "up": [0, 0, 1], "vfov_deg": camera.vfov_deg},
        "width": camera.width,
        "height": camera.height,
        "ior": ior,
        // The panorama: z up, the image's centre column along +x, azimuth growing to the
        // image's left (Blender's convention), turned by yaw_rad about z.
        "environment": environment,
        // Point-light power in watts for renderers that want it: 4 pi times our intensity.
        "lights": lights.iter().map(|l| json!({
            "position": v(l.position),
            "power_w": 4.0 * std::f32::consts::PI * l.intensity.x,
        })).collect::<Vec<_>>(),
        "background_plane": {
            "center": v(plane.centre),
            "normal": v(plane.normal),
            "width": 2.0 * plane.half.0,
            "height": 2.0 * plane.half.1,
            "image": "bg.png",
        },
    });
    let path = dir.join("scene.json");
    let text = serde_json::to_string_pretty(&doc).map_err(|source| Error::Json {
        path: path.clone(),
        source,
    })?;
    std::fs::write(&path, text).map_err(io_err(&path))
}
