//! Integration tests of the renderer: optics against closed-form answers, labels against
//! analytic projections, and a whole sequence from a short coarse simulation.

use std::path::Path;
use std::sync::Arc;

use glam::{Quat, Vec3};
use liquids_render::background::{Environment, Image};
use liquids_render::camera::{sample_pattern, Camera};
use liquids_render::sequence::{render_sequence, RenderConfig};
use liquids_render::texture::{BOWL_TEXTURES, CUP_TEXTURES};
use liquids_render::trace::{
    render_labels, render_rgb, BackgroundPlane, Instance, LiquidOptics, Object, World,
};
use liquids_render::{Bvh, Error, SurfaceConfig};
use liquids_scene::{Container, ContainerKind, Pose, SceneConfig, TriMesh};
use liquids_sim::SimConfig;

fn bvh(m: &TriMesh) -> Arc<Bvh> {
    Arc::new(Bvh::build(&m.positions, &m.normals, &m.triangles))
}

/// A flat-colour environment.
fn plain_env(c: Vec3) -> Arc<Environment> {
    Arc::new(Environment::from_image(Image {
        width: 2,
        height: 2,
        pixels: vec![c; 4],
    }))
}

fn world(instances: Vec<Instance>, env: Arc<Environment>, ior: f32) -> World {
    World {
        instances,
        plane: None,
        env,
        lights: liquids_render::trace::default_lights(),
        optics: LiquidOptics {
            ior,
            reflectivity: 0.2,
            tint: None,
        },
        max_depth: 8,
        branch_cut: 0.0,
        ambient: 0.6,
    }
}

/// An axis-aligned box, outward winding, flat normals per face.
fn cuboid(min: Vec3, max: Vec3) -> TriMesh {
    let mut m = TriMesh::default();
    let faces: [(Vec3, [Vec3; 4]); 6] = {
        let c = |x: f32, y: f32, z: f32| {
            Vec3::new(
                if x > 0.0 { max.x } else { min.x },
                if y > 0.0 { max.y } else { min.y },
                if z > 0.0 { max.z } else { min.z },
            )
        };
        [
            (
                Vec3::Z,
                [c(0., 0., 1.), c(1., 0., 1.), c(1., 1., 1.), c(0., 1., 1.)],
            ),
            (
                -Vec3::Z,
                [c(0., 0., 0.), c(0., 1., 0.), c(1., 1., 0.), c(1., 0., 0.)],
            ),
            (
                Vec3::X,
                [c(1., 0., 0.), c(1., 1., 0.), c(1., 1., 1.), c(1., 0., 1.)],
            ),
            (
                -Vec3::X,
                [c(0., 0., 0.), c(0., 0., 1.), c(0., 1., 1.), c(0., 1., 0.)],
            ),
            (
                Vec3::Y,
                [c(0., 1., 0.), c(0., 1., 1.), c(1., 1., 1.), c(1., 1., 0.)],
            ),
            (
                -Vec3::Y,
                [c(0., 0., 0.), c(1., 0., 0.), c(1., 0., 1.), c(0., 0., 1.)],
            ),
        ]
    };
    for (n, q) in faces {
        let b = m.positions.len() as u32;
        m.positions.extend(q);
        m.normals.extend([n; 4]);
        m.triangles.push([b, b + 1, b + 2]);
        m.triangles.push([b, b + 2, b + 3]);
    }
    m
}

/// A geodesic sphere (subdivided icosahedron), outward winding and exact normals.
fn sphere(centre: Vec3, r: f32, subdivisions: u32) -> TriMesh {
    let t = (1.0 + 5f32.sqrt()) / 2.0;
    let mut p: Vec<Vec3> = [
        (-1., t, 0.),
        (1., t, 0.),
        (-1., -t, 0.),
        (1., -t, 0.),
        (0., -1., t),
        (0., 1., t),
        (0., -1., -t),
        (0., 1., -t),
        (t, 0., -1.),
        (t, 0., 1.),
        (-t, 0., -1.),
        (-t, 0., 1.),
    ]
    .iter()
    .map(|&(x, y, z)| Vec3::new(x, y, z).normalize())
    .collect();
    let mut tris: Vec<[u32; 3]> = vec![
        [0, 11, 5],
        [0, 5, 1],
        [0, 1, 7],
        [0, 7, 10],
        [0, 10, 11],
        [1, 5, 9],
        [5, 11, 4],
        [11, 10, 2],
        [10, 7, 6],
        [7, 1, 8],
        [3, 9, 4],
        [3, 4, 2],
        [3, 2, 6],
        [3, 6, 8],
        [3, 8, 9],
        [4, 9, 5],
        [2, 4, 11],
        [6, 2, 10],
        [8, 6, 7],
        [9, 8, 1],
    ];
    for _ in 0..subdivisions {
        let mut mid = std::collections::HashMap::new();
        let mut next = Vec::new();
        for t in &tris {
            let mut m = [0u32; 3];
            for e in 0..3 {
                let (a, b) = (t[e].min(t[(e + 1) % 3]), t[e].max(t[(e + 1) % 3]));
                m[e] = *mid.entry((a, b)).or_insert_with(|| {
                    p.push((p[a as usize] + p[b as usize]).normalize());
                    p.len() as u32 - 1
                });
            }
            next.push([t[0], m[0], m[2]]);
            next.push([t[1], m[1], m[0]]);
            next.push([t[2], m[2], m[1]]);
            next.push([m[0], m[1], m[2]]);
        }
        tris = next;
    }
    TriMesh {
        positions: p.iter().map(|&q| centre + r * q).collect(),
        normals: p.clone(),
        triangles: tris,
    }
}

#[test]
fn a_flat_liquid_layer_shifts_the_floor_pattern_by_the_snell_amount() {
    // Bands 10 mm wide along world y on the floor z = 0, under 50 mm of liquid, seen from 45
    // degrees above. Every pixel whose analytic (Snell) floor point is more than half a pixel
    // from a band edge must show that band; the straight-line (no refraction) prediction must
    // be wrong for many pixels, so the test can fail.
    let (h, ior) = (0.05f32, 1.33f32);
    let floor = TriMesh {
        // Local frame: y = 0 plane, rotated so local z runs along world y (the bands' axis).
        positions: vec![
            Vec3::new(-0.5, 0.0, -0.5),
            Vec3::new(0.5, 0.0, -0.5),
            Vec3::new(0.5, 0.0, 0.5),
            Vec3::new(-0.5, 0.0, 0.5),
        ],
        normals: vec![-Vec3::Y; 4],
        triangles: vec![[0, 2, 1], [0, 3, 2]],
    };
    let rot = Quat::from_rotation_x(-std::f32::consts::FRAC_PI_2);
    assert!((rot * Vec3::Z - Vec3::Y).length() < 1e-6);
    let floor_pose = Pose {
        rotation: rot,
        translation: Vec3::ZERO,
    };
    let bands = BOWL_TEXTURES[2]; // green-bands, period 0.02 m
    let water = cuboid(Vec3::new(-0.5, -0.5, -0.01), Vec3::new(0.5, 0.5, h));
    let cam = Camera::look_at(
        Vec3::new(0.0, -0.25, 0.25 + h),
        Vec3::new(0.0, 0.0, h),
        30.0,
        160,
        120,
    );
    let instances = |with_water: bool| {
        let mut v = vec![Instance::new(
            Object::Table,
            bvh(&floor),
            floor_pose,
            Some(bands),
        )];
        if with_water {
            v.push(Instance::new(
                Object::Liquid,
                bvh(&water),
                Pose::IDENTITY,
                None,
            ));
        }
        v
    };
    let mut w = world(instances(true), plain_env(Vec3::splat(0.5)), ior);
    w.optics.reflectivity = 0.0;
    let rgb = render_rgb(&w, &cam, &sample_pattern(1));

    // Analytic floor point seen by a pixel centre, with or without refraction.
    let floor_y = |x: f32, y: f32, refract: bool| -> f32 {
        let r = cam.ray(x, y);
        let t = (h - r.origin.z) / r.dir.z;
        let p = r.at(t);
        let d = if refract {
            liquids_render::optics::refract(r.dir, Vec3::Z, 1.0 / ior).unwrap()
        } else {
            r.dir
        };
        (p + d * (-h / d.z)).y
    };
    let band_a = |y: f32| (y / 0.02).rem_euclid(1.0) < 0.5;
    let (mut checked, mut wrong, mut straight_wrong) = (0, 0, 0);
    for py in 0..cam.height {
        for px in 0..cam.width {
            let (x, y) = (px as f32 + 0.5, py as f32 + 0.5);
            let fy = floor_y(x, y, true);
            let per_px = (floor_y(x, y + 0.5, true) - floor_y(x, y - 0.5, true)).abs();
            let edge = (fy / 0.01).round() * 0.01;
            if (fy - edge).abs() < 0.5 * per_px {
                continue;
            }
            let c = rgb[(py * cam.width + px) as usize];
            // Band a is green (G/R about 2.5), band b near white (about 1).
            let seen_a = c[1] as f32 > 1.6 * c[0] as f32;
            checked += 1;
            if seen_a != band_a(fy) {
                wrong += 1;
            }
            if seen_a != band_a(floor_y(x, y, false)) {
                straight_wrong += 1;
            }
        }
    }
    assert!(checked > 10_000, "{checked}");
    assert_eq!(
        wrong, 0,
        "{wrong} of {checked} pixels disagree with Snell's law by > 0.5 px"
    );
    assert!(
        straight_wrong > checked / 5,
        "refraction made no difference: {straight_wrong}"
    );
}

#[test]
fn a_liquid_sphere_inverts_the_background_like_a_lens() {
    // Background plane: red above, blue below, far behind a liquid ball. Through a ball lens
    // (n = 1.33, focal length ~2 R) the image is inverted: the ball's upper part shows blue.
    let r = 0.05;
    let ball = sphere(Vec3::ZERO, r, 5);
    let cam = Camera::look_at(Vec3::new(0.0, -0.5, 0.0), Vec3::ZERO, 30.0, 120, 120);
    let mut w = world(
        vec![Instance::new(
            Object::Liquid,
            bvh(&ball),
            Pose::IDENTITY,
            None,
        )],
        plain_env(Vec3::ZERO),
        1.33,
    );
    w.optics.reflectivity = 0.0;
    w.lights.clear();
    let (wi, hi) = (64u32, 64u32);
    let pixels = (0..hi)
        .flat_map(|y| (0..wi).map(move |_| if y < hi / 2 { Vec3::X } else { Vec3::Z }))
        .collect();
    w.plane = Some(BackgroundPlane::behind(
        &cam,
        Vec3::ZERO,
        1.0,
        Image {
            width: wi,
            height: hi,
            pixels,
        },
    ));
    let rgb = render_rgb(&w, &cam, &sample_pattern(1));
    let at = |x: f32, z: f32| {
        let (px, py, _) = cam.project(Vec3::new(x, -r, z)).unwrap();
        rgb[(py as u32 * cam.width + px as u32) as usize]
    };
    // Outside the ball: upright.
    assert_eq!(at(0.0, 2.0 * r), [255, 0, 0]);
    assert_eq!(at(0.0, -2.0 * r), [0, 0, 255]);
    // Through the ball, well inside its rim: inverted.
    for f in [0.2, 0.4, 0.6] {
        let up = at(0.0, f * r);
        let down = at(0.0, -f * r);
        assert!(up[2] > 200 && up[0] < 30, "upper part at {f}: {up:?}");
        assert!(down[0] > 200 && down[2] < 30, "lower part at {f}: {down:?}");
    }
}

#[test]
fn a_spheres_label_covers_its_analytic_projected_disk() {
    let (r, d) = (0.04f32, 0.4f32);
    let ball = sphere(Vec3::ZERO, r, 6);
    let cam = Camera::look_at(Vec3::new(0.0, -d, 0.0), Vec3::ZERO, 40.0, 400, 300);
    let w = world(
        vec![Instance::new(
            Object::Liquid,
            bvh(&ball),
            Pose::IDENTITY,
            None,
        )],
        plain_env(Vec3::ZERO),
        1.33,
    );
    let (labels, depth) = render_labels(&w, &cam);
    let covered = labels.iter().filter(|l| l[2] == 255).count() as f64;
    assert!(labels
        .iter()
        .all(|l| l[0] == 0 && l[1] == 0 && (l[3] == 255) == (l[2] == 255)));
    // The silhouette of a sphere seen from a point is a circle of angular radius asin(r / d).
    let f_px = 150.0 / (20f64.to_radians().tan());
    let rad = f_px * ((r / d) as f64).asin().tan();
    let disk = std::f64::consts::PI * rad * rad;
    assert!(
        (covered - disk).abs() / disk < 0.01,
        "{covered} px vs {disk}"
    );
    // The nearest point of the ball is at depth d - r.
    let centre = depth[150 * 400 + 200] as f32;
    assert!((centre - 1000.0 * (d - r)).abs() <= 1.0, "{centre}");
}

/// The upright cup with liquid in it (a solid of the cavity's shape, a little inside the
/// wall), as `(cup, liquid)` meshes.
fn cup_with_liquid() -> (TriMesh, TriMesh) {
    let cup = Container::new(ContainerKind::Cup);
    let scene = liquids_scene::Scene::new(SceneConfig::default()).unwrap();
    let pts = liquids_sim::setup::seed_particles(&scene, 0.004, 0.0, 0);
    // seed_particles fills the source in its world pose at t = 0; bring them to the cup's frame.
    let pose = scene.source_pose(0.0);
    let local: Vec<Vec3> = pts.iter().map(|&p| pose.inverse_apply(p)).collect();
    let liquid =
        liquids_render::surface::reconstruct(&local, 0.004, &SurfaceConfig::default()).unwrap();
    (cup.mesh(64), liquid)
}

/// The upright cup and its liquid of [`cup_with_liquid`] in `env`, water's index.
fn cup_world(cup: &TriMesh, liquid: &TriMesh, env: Arc<Environment>) -> World {
    world(
        vec![
            Instance::new(Object::Cup, bvh(cup), Pose::IDENTITY, Some(CUP_TEXTURES[0])),
            Instance::new(Object::Liquid, bvh(liquid), Pose::IDENTITY, None),
        ],
        env,
        1.33,
    )
}

#[test]
fn liquid_inside_the_cup_seen_from_the_side_is_labelled_hidden() {
    let (cup, liquid) = cup_with_liquid();
    let cam = Camera::look_at(
        Vec3::new(0.0, -0.4, 0.03),
        Vec3::new(0.0, 0.0, 0.03),
        30.0,
        200,
        150,
    );
    let w = cup_world(&cup, &liquid, plain_env(Vec3::ZERO));
    let (labels, _) = render_labels(&w, &cam);
    let hidden = labels
        .iter()
        .filter(|l| l[2] == 255 && l[3] == 85 && l[0] == 255)
        .count();
    assert!(hidden > 1000, "{hidden}");
    assert!(
        labels.iter().all(|l| l[3] != 255),
        "liquid visible through an opaque wall"
    );
    // Looking down into the cup, the liquid is visible.
    let top = Camera::look_at(
        Vec3::new(0.0, -0.2, 0.4),
        Vec3::new(0.0, 0.0, 0.03),
        30.0,
        200,
        150,
    );
    let (labels, _) = render_labels(&w, &top);
    assert!(labels.iter().filter(|l| l[3] == 255).count() > 500);
}

#[test]
fn the_branch_cut_trades_faint_branches_for_little_change_in_the_picture() {
    // The cup of liquid seen from above in a room with structure: every branch traced (cut
    // 0) against the default cut. The faint internal reflections then no longer meet the
    // liquid; the picture moves by a few levels at most, and never where there is no liquid.
    let (cup, liquid) = cup_with_liquid();
    let cam = Camera::look_at(
        Vec3::new(0.0, -0.15, 0.25),
        Vec3::new(0.0, 0.0, 0.03),
        30.0,
        160,
        120,
    );
    let env = striped_env();
    let mut w = cup_world(&cup, &liquid, env);
    let samples = sample_pattern(4);
    w.branch_cut = 0.0;
    let all = render_rgb(&w, &cam, &samples);
    w.branch_cut = liquids_render::trace::DEFAULT_BRANCH_CUT;
    let cut = render_rgb(&w, &cam, &samples);
    let (labels, _) = render_labels(&w, &cam);
    let (width, height) = (160usize, 120usize);
    // Liquid at the pixel centre or at a neighbour's (the 4 samples reach past the centre).
    let near_liquid = |i: usize| {
        let (x, y) = ((i % width) as i64, (i / width) as i64);
        (-1..=1).any(|dy| {
            (-1..=1).any(|dx| {
                let (u, v) = (x + dx, y + dy);
                (0..width as i64).contains(&u)
                    && (0..height as i64).contains(&v)
                    && labels[v as usize * width + u as usize][2] == 255
            })
        })
    };
    let mut changed = 0;
    for (i, (a, b)) in all.iter().zip(&cut).enumerate() {
        let d = (0..3).map(|c| a[c].abs_diff(b[c])).max().unwrap_or(0);
        assert!(d <= 8, "pixel {i}: {a:?} against {b:?}");
        if d > 0 {
            changed += 1;
            assert!(near_liquid(i), "pixel {i} without liquid changed");
        }
    }
    // The cut does act: some liquid pixels change.
    assert!(changed > 0);
    // A cut at nearly 1 stops the reflections and everything past the first interface from
    // meeting the liquid again: a different picture, but still the liquid's (refracted) one.
    w.branch_cut = 0.999;
    let coarse = render_rgb(&w, &cam, &samples);
    assert_ne!(coarse, all);
}

#[test]
fn visible_label_and_colour_agree_at_the_edges() {
    // The cup alone in a pure green world, no background plane: at 1 spp (the pixel-centre
    // ray) a pixel differs from the green exactly where A says cup; at 4 spp every pixel that
    // differs is at most one pixel from an A = cup pixel and every A = cup pixel differs.
    let (cup, _) = cup_with_liquid();
    let cam = Camera::look_at(
        Vec3::new(0.05, -0.35, 0.12),
        Vec3::new(0.0, 0.0, 0.04),
        35.0,
        160,
        120,
    );
    let w = world(
        vec![Instance::new(
            Object::Cup,
            bvh(&cup),
            Pose::IDENTITY,
            Some(CUP_TEXTURES[0]),
        )],
        plain_env(Vec3::Y),
        1.33,
    );
    const GREEN: [u8; 3] = [0, 255, 0];
    let (labels, _) = render_labels(&w, &cam);
    let rgb1 = render_rgb(&w, &cam, &sample_pattern(1));
    let cup_px = labels.iter().filter(|l| l[3] == 85).count();
    assert!(cup_px > 1000);
    for (l, c) in labels.iter().zip(&rgb1) {
        assert_eq!(l[3] == 85, *c != GREEN, "{l:?} {c:?}");
    }
    let rgb4 = render_rgb(&w, &cam, &sample_pattern(4));
    let (wd, ht) = (cam.width as i64, cam.height as i64);
    for y in 0..ht {
        for x in 0..wd {
            let i = (y * wd + x) as usize;
            if labels[i][3] == 85 {
                assert!(rgb4[i] != GREEN);
            } else if rgb4[i] != GREEN {
                let near = (-1..=1).any(|dy| {
                    (-1..=1).any(|dx| {
                        let (u, v) = (x + dx, y + dy);
                        u >= 0
                            && v >= 0
                            && u < wd
                            && v < ht
                            && labels[(v * wd + u) as usize][3] == 85
                    })
                });
                assert!(near, "colour without a label nearby at {x},{y}");
            }
        }
    }
}

/// The shared tiny pour, 0.2 s after a 0.05-s settle.
fn tiny_sim(dir: &Path) -> SimConfig {
    let mut cfg = liquids_fixtures::sim_config(0.2);
    cfg.settle_seconds = 0.05;
    liquids_fixtures::simulate_into(&cfg, dir);
    cfg
}

fn small(frames: [usize; 2]) -> RenderConfig {
    RenderConfig {
        width: 64,
        height: 48,
        frames: Some(frames),
        spp: 1,
        ..RenderConfig::default()
    }
}

#[test]
fn an_exported_sequence_has_one_scene_per_frame_and_its_first_is_the_single_export() {
    let dir = tempfile::tempdir().unwrap();
    let sim = dir.path().join("sim");
    tiny_sim(&sim);
    let cfg = small([2, 5]);
    let seq = dir.path().join("scenes");
    assert_eq!(
        liquids_render::sequence::export_sequence(&sim, &cfg, &seq).unwrap(),
        3
    );
    let mut names: Vec<String> = std::fs::read_dir(&seq)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    names.sort();
    assert_eq!(names, ["000002", "000003", "000004"]);
    let one = dir.path().join("one");
    liquids_render::sequence::export_scene(&sim, &cfg, &one).unwrap();
    for f in [
        "scene.json",
        "cup.ply",
        "bowl.ply",
        "table.ply",
        "liquid.ply",
        "bg.png",
    ] {
        assert_eq!(
            std::fs::read(one.join(f)).unwrap(),
            std::fs::read(seq.join("000002").join(f)).unwrap(),
            "{f}"
        );
    }
    // The cup moves between frames: the exported meshes follow its pose.
    assert_ne!(
        std::fs::read(seq.join("000002/cup.ply")).unwrap(),
        std::fs::read(seq.join("000004/cup.ply")).unwrap()
    );
}

#[test]
fn a_sequence_is_complete_deterministic_resumable_and_refuses_bad_input() {
    let dir = tempfile::tempdir().unwrap();
    let sim = dir.path().join("sim");
    tiny_sim(&sim);
    let out = dir.path().join("seq");
    let cfg = small([2, 5]);
    let mut calls = 0;
    let rep = render_sequence(&sim, &out, &cfg, &mut |_, _| calls += 1).unwrap();
    assert!(!rep.skipped);
    assert_eq!(calls, 3);
    assert!(!dir.path().join(".seq.partial").exists());
    for sub in ["rgb", "labels", "depth"] {
        for k in 2..5 {
            let p = out.join(sub).join(format!("{k:06}.png"));
            let img = image::open(&p).unwrap();
            assert_eq!((img.width(), img.height()), (64, 48), "{}", p.display());
        }
        assert!(!out.join(sub).join("000005.png").exists());
    }
    let labels = image::open(out.join("labels/000002.png"))
        .unwrap()
        .to_rgba8();
    assert!(labels.pixels().all(|p| [0, 85, 170, 255].contains(&p[3])));
    assert!(matches!(
        image::open(out.join("depth/000002.png")).unwrap(),
        image::DynamicImage::ImageLuma16(_)
    ));
    let meta: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out.join("meta.json")).unwrap()).unwrap();
    assert_eq!(meta["sim_id"], "cup-bowl-60-fast");
    assert_eq!(meta["config"]["view"], "s-level-mid");
    assert_eq!(meta["frames"], serde_json::json!([2, 5]));

    // Same bytes with one thread; a rerun with the same settings does nothing.
    let again = dir.path().join("again");
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build()
        .unwrap();
    pool.install(|| render_sequence(&sim, &again, &cfg, &mut |_, _| {}))
        .unwrap();
    for f in [
        "meta.json",
        "rgb/000003.png",
        "labels/000003.png",
        "depth/000003.png",
    ] {
        assert_eq!(
            std::fs::read(out.join(f)).unwrap(),
            std::fs::read(again.join(f)).unwrap(),
            "{f}"
        );
    }
    assert!(
        render_sequence(&sim, &out, &cfg, &mut |_, _| {})
            .unwrap()
            .skipped
    );
    // Different settings into a finished sequence: refused.
    let other = RenderConfig {
        ior: 1.1,
        ..cfg.clone()
    };
    assert!(matches!(
        render_sequence(&sim, &out, &other, &mut |_, _| {}),
        Err(Error::OutputExists(_))
    ));
    // A leftover partial directory is redone.
    let partial = dir.path().join(".fresh.partial");
    std::fs::create_dir_all(partial.join("rgb")).unwrap();
    std::fs::write(partial.join("rgb/000002.png"), b"garbage").unwrap();
    render_sequence(&sim, &dir.path().join("fresh"), &cfg, &mut |_, _| {}).unwrap();
    assert_eq!(
        std::fs::read(dir.path().join("fresh/rgb/000002.png")).unwrap(),
        std::fs::read(out.join("rgb/000002.png")).unwrap()
    );
    // No liquid: no B label anywhere.
    let neg = dir.path().join("neg");
    render_sequence(
        &sim,
        &neg,
        &RenderConfig {
            liquid: false,
            ..cfg.clone()
        },
        &mut |_, _| {},
    )
    .unwrap();
    let l = image::open(neg.join("labels/000004.png"))
        .unwrap()
        .to_rgba8();
    assert!(l.pixels().all(|p| p[2] == 0 && p[3] != 255));

    // Bad input: each error names the culprit and leaves no finished sequence.
    let missing = dir.path().join("nosuchsim");
    let e = render_sequence(&missing, &dir.path().join("x1"), &cfg, &mut |_, _| {}).unwrap_err();
    assert!(format!("{e}").contains("nosuchsim"), "{e}");
    let corrupt = dir.path().join("corrupt");
    std::fs::create_dir_all(&corrupt).unwrap();
    for f in ["sim.json", "poses.json"] {
        std::fs::copy(sim.join(f), corrupt.join(f)).unwrap();
    }
    std::fs::write(corrupt.join("particles.lqp"), b"LQPFjunk").unwrap();
    let e = render_sequence(&corrupt, &dir.path().join("x2"), &cfg, &mut |_, _| {}).unwrap_err();
    assert!(format!("{e}").contains("corrupt"), "{e}");
    for (bad, culprit) in [
        (
            RenderConfig {
                width: 0,
                ..cfg.clone()
            },
            "width",
        ),
        (
            RenderConfig {
                height: 9000,
                ..cfg.clone()
            },
            "height",
        ),
        (
            RenderConfig {
                frames: Some([0, 99]),
                ..cfg.clone()
            },
            "99",
        ),
        (
            RenderConfig {
                cup_texture: 7,
                ..cfg.clone()
            },
            "texture",
        ),
        (
            RenderConfig {
                ior: 0.5,
                ..cfg.clone()
            },
            "ior",
        ),
    ] {
        let e = render_sequence(&sim, &dir.path().join("x3"), &bad, &mut |_, _| {}).unwrap_err();
        assert!(format!("{e}").contains(culprit), "{culprit}: {e}");
        assert!(
            !dir.path().join("x3").exists(),
            "{culprit}: a sequence was left"
        );
    }
    for cut in [-0.1, 1.0, f32::NAN, f32::INFINITY] {
        let bad = RenderConfig {
            branch_cut: cut,
            ..cfg.clone()
        };
        let e = render_sequence(&sim, &dir.path().join("x3"), &bad, &mut |_, _| {})
            .unwrap_err()
            .to_string();
        assert!(e.contains("branch_cut"), "{cut}: {e}");
    }
    let bad_env = RenderConfig {
        env: liquids_render::Source::Path(dir.path().join("sim/sim.json")),
        ..cfg.clone()
    };
    let e = render_sequence(&sim, &dir.path().join("x4"), &bad_env, &mut |_, _| {}).unwrap_err();
    assert!(format!("{e}").contains("sim.json"), "{e}");
    // An exposure is for HDR panoramas: with an 8-bit one (and no photographic background)
    // it would do nothing, so it is refused.
    let png = dir.path().join("pano.png");
    image::RgbImage::from_pixel(16, 8, image::Rgb([90, 90, 90]))
        .save(&png)
        .unwrap();
    let ldr_exposed = RenderConfig {
        env: liquids_render::Source::Path(png),
        env_exposure_ev: Some(1.0),
        ..small([2, 5])
    };
    let e = render_sequence(&sim, &dir.path().join("x5"), &ldr_exposed, &mut |_, _| {})
        .unwrap_err()
        .to_string();
    assert!(e.contains("env_exposure_ev") && e.contains("8-bit"), "{e}");
    for x in ["x1", "x2", "x3", "x4", "x5"] {
        assert!(!dir.path().join(x).join("meta.json").exists(), "{x}");
    }
}

// ---- Panoramas: HDR files, the direction convention, photographic backgrounds ----

use liquids_render::background::hdr::{self, Decoded};
use liquids_render::background::{PanoramaOptions, Photo, PhotoBackdrop, Source, PLANE_BEHIND};

fn data(name: &str) -> std::path::PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/data")
        .join(name)
}

fn linear(d: Decoded) -> Image {
    match d {
        Decoded::Linear(img) => img,
        Decoded::Display(_) => panic!("an HDR file decoded as 8-bit"),
    }
}

#[test]
fn exr_and_hdr_files_decode_to_their_known_radiance() {
    // known-4x2.exr was written by OpenEXR's Python package (ZIP, 32-bit float) and
    // known-4x2.hdr by hand (flat RGBE): pixel (x, y) = (0.25 (x + 1), 2^y (4 * 2^y at x = 1),
    // 100 at x = 3 else 0.125 x).
    for f in ["known-4x2.exr", "known-4x2.hdr"] {
        let img = linear(hdr::read(&data(f), false).unwrap());
        assert_eq!((img.width, img.height), (4, 2), "{f}");
        for y in 0..2u32 {
            for x in 0..4u32 {
                let g = if x == 1 { 4.0 } else { 1.0 } * 2f32.powi(y as i32);
                let want = Vec3::new(
                    0.25 * (x + 1) as f32,
                    g,
                    if x == 3 { 100.0 } else { 0.125 * x as f32 },
                );
                let got = img.pixels[(y * 4 + x) as usize];
                assert!(
                    (got - want).abs().max_element() < 1e-6,
                    "{f} ({x}, {y}): {got}"
                );
            }
        }
    }
    // The built-in courtyard against OpenEXR's own reader of Blender's original file.
    let img =
        linear(hdr::read_bytes(Photo::Courtyard.exr(), Path::new("courtyard"), false).unwrap());
    assert_eq!((img.width, img.height), (1024, 512));
    for (x, y, want) in [
        (0, 0, [0.022_537_231, 0.013_282_776, 0.007_751_465]),
        (700, 300, [0.848_632_8, 0.502_441_4, 0.205_200_2]),
        (1023, 511, [0.059_967_04, 0.039_184_57, 0.028_274_536]),
    ] {
        let got = img.pixels[y * 1024 + x];
        assert!(
            (got - Vec3::from(want)).abs().max_element() < 1e-6,
            "courtyard ({x}, {y}): {got}"
        );
    }
}

#[test]
fn bad_panoramas_are_refused_with_the_file_named() {
    let dir = tempfile::tempdir().unwrap();
    let write = |name: &str, bytes: &[u8]| {
        let p = dir.path().join(name);
        std::fs::write(&p, bytes).unwrap();
        p
    };
    let err = |p: &Path, any: bool| hdr::read(p, any).unwrap_err().to_string();
    // Truncated and corrupt files.
    let exr = std::fs::read(data("known-4x2.exr")).unwrap();
    let hdr_bytes = std::fs::read(data("known-4x2.hdr")).unwrap();
    for (name, bytes) in [
        ("cut.exr", &exr[..exr.len() * 2 / 3]),
        ("cut.hdr", &hdr_bytes[..hdr_bytes.len() - 9]),
        ("noise.exr", &[0x76, 0x2f, 0x31, 0x01, 7, 7, 7, 7, 7, 7][..]),
    ] {
        let p = write(name, bytes);
        let e = err(&p, false);
        assert!(e.contains(name), "{e}");
    }
    // Not 2:1, unless asked.
    let p = dir.path().join("square.png");
    image::RgbImage::from_pixel(8, 8, image::Rgb([9, 9, 9]))
        .save(&p)
        .unwrap();
    let e = err(&p, false);
    assert!(
        e.contains("square.png") && e.contains("8x8") && e.contains("2:1"),
        "{e}"
    );
    assert!(matches!(hdr::read(&p, true).unwrap(), Decoded::Display(_)));
    // Too wide: refused from the header alone (no pixel data follows it).
    let p = write(
        "wide.hdr",
        b"#?RADIANCE\nFORMAT=32-bit_rle_rgbe\n\n-Y 8194 +X 16388\n",
    );
    let e = err(&p, true);
    assert!(
        e.contains("wide.hdr") && e.contains("16388") && e.contains("16384"),
        "{e}"
    );
    // NaN and infinite radiance, with the first bad pixel named.
    for (name, bad) in [("nan.exr", f32::NAN), ("inf.exr", f32::INFINITY)] {
        let mut img = image::Rgb32FImage::from_pixel(8, 4, image::Rgb([0.5, 0.5, 0.5]));
        img.put_pixel(5, 2, image::Rgb([0.5, bad, 0.5]));
        img.put_pixel(1, 3, image::Rgb([bad, 0.5, 0.5]));
        let p = dir.path().join(name);
        img.save_with_format(&p, image::ImageFormat::OpenExr)
            .unwrap();
        let e = err(&p, false);
        assert!(e.contains(name) && e.contains("(5, 2)"), "{e}");
    }
    // Through the environment, with its options.
    let e = Environment::load(
        &Source::Path(dir.path().join("square.png")),
        &Default::default(),
    )
    .unwrap_err()
    .to_string();
    assert!(e.contains("--env-any-aspect"), "{e}");
    let e = Environment::load(
        &Source::Photo(Photo::Night),
        &PanoramaOptions {
            exposure_ev: Some(f32::NAN),
            ..PanoramaOptions::default()
        },
    )
    .unwrap_err()
    .to_string();
    assert!(e.contains("env_exposure_ev"), "{e}");
}

/// A grey panorama with one white disc of 1.5 degrees radius around azimuth `az`, elevation
/// `el` (degrees), placed by the documented convention alone: column `u = 0.5 - az / 360`,
/// row `v = 0.5 - el / 180` (a photograph's: azimuth grows to the left), so a mirrored or
/// shifted lookup fails the tests that use it.
fn marker_env(az: f32, el: f32) -> Arc<Environment> {
    let (w, h) = (1024u32, 512u32);
    let marker = dir_deg(az, el);
    let mut pixels = Vec::with_capacity((w * h) as usize);
    for j in 0..h {
        for i in 0..w {
            let (u, v) = ((i as f32 + 0.5) / w as f32, (j as f32 + 0.5) / h as f32);
            let d = dir_deg(360.0 * (0.5 - u), 180.0 * (0.5 - v));
            let on = d.dot(marker) > 1.5f32.to_radians().cos();
            pixels.push(if on { Vec3::ONE } else { Vec3::splat(0.2) });
        }
    }
    Arc::new(Environment::from_image(Image {
        width: w,
        height: h,
        pixels,
    }))
}

/// A room of stripes: bands of azimuth 20 degrees wide, alternately dark and light, brighter
/// upward, so reflections and refractions show where they come from.
fn striped_env() -> Arc<Environment> {
    let (w, h) = (512u32, 256u32);
    let mut pixels = Vec::with_capacity((w * h) as usize);
    for j in 0..h {
        for i in 0..w {
            let band = (i * 18 / w) % 2 == 0;
            let up = 1.0 - j as f32 / h as f32;
            pixels.push(
                Vec3::new(0.3, 0.5, 0.7) * up + if band { Vec3::splat(0.25) } else { Vec3::ZERO },
            );
        }
    }
    Arc::new(Environment::from_image(Image {
        width: w,
        height: h,
        pixels,
    }))
}

/// Unit direction at azimuth `az` (from +x towards +y) and elevation `el`, in degrees.
fn dir_deg(az: f32, el: f32) -> Vec3 {
    let (az, el) = (az.to_radians(), el.to_radians());
    Vec3::new(el.cos() * az.cos(), el.cos() * az.sin(), el.sin())
}

/// Centroid (pixels) of the bright pixels.
fn bright_centroid(rgb: &[[u8; 3]], width: u32) -> (f32, f32, usize) {
    let (mut sx, mut sy, mut n) = (0.0, 0.0, 0usize);
    for (k, c) in rgb.iter().enumerate() {
        if c[0] > 128 {
            sx += (k as u32 % width) as f32 + 0.5;
            sy += (k as u32 / width) as f32 + 0.5;
            n += 1;
        }
    }
    (sx / n.max(1) as f32, sy / n.max(1) as f32, n)
}

#[test]
fn a_panorama_marker_appears_where_the_pinhole_camera_and_snell_predict() {
    let ior = 1.33f32;
    let (az, el) = (30.0f32, 50.0f32);
    let marker = dir_deg(az, el);
    let env = marker_env(az, el);
    let eye = Vec3::ZERO;
    // Seen directly: the pixel a pinhole camera predicts for a point at infinity.
    let cam = Camera::look_at(eye, eye + dir_deg(24.0, 44.0), 40.0, 160, 120);
    let rgb = render_rgb(&world(vec![], env.clone(), ior), &cam, &sample_pattern(1));
    let (x, y, n) = bright_centroid(&rgb, cam.width);
    let (px, py, _) = cam.project(eye + marker).unwrap();
    assert!(n > 20, "marker covers {n} pixels");
    assert!(
        (x - px).hypot(y - py) < 0.5,
        "direct: seen ({x}, {y}), predicted ({px}, {py})"
    );
    // The convention's handedness: the marker, at a larger azimuth (further left, seen from
    // above looking along +x with z up) than the view's centre, is left of the image centre.
    assert!(
        x < 80.0,
        "mirrored: the marker is right of centre at x = {x}"
    );

    // Seen from inside a flat liquid slab (its top face 0.3 m above the eye): Snell's law
    // raises the apparent elevation, azimuth unchanged (sin of the angle from the vertical
    // divided by the index).
    let slab = cuboid(Vec3::new(-2.0, -2.0, -1.0), Vec3::new(2.0, 2.0, 0.3));
    let alpha = (90.0 - el).to_radians();
    let apparent_el = 90.0 - (alpha.sin() / ior).asin().to_degrees();
    let seen_dir = dir_deg(az, apparent_el);
    let cam = Camera::look_at(eye, eye + dir_deg(24.0, apparent_el - 5.0), 40.0, 160, 120);
    let inst = vec![Instance::new(
        Object::Liquid,
        bvh(&slab),
        Pose::IDENTITY,
        None,
    )];
    let rgb = render_rgb(&world(inst, env, ior), &cam, &sample_pattern(1));
    let (x, y, n) = bright_centroid(&rgb, cam.width);
    let (px, py, _) = cam.project(eye + seen_dir).unwrap();
    let (sx, sy, _) = cam.project(eye + marker).unwrap();
    assert!(n > 20, "marker covers {n} pixels");
    assert!(
        (x - px).hypot(y - py) < 1.0,
        "through the slab: seen ({x}, {y}), Snell predicts ({px}, {py})"
    );
    assert!(
        (sx - px).hypot(sy - py) > 20.0,
        "the test cannot tell refraction from none"
    );
}

#[test]
fn a_photographic_background_shows_the_environment_as_the_camera_sees_it() {
    let opts = PanoramaOptions::default();
    let env = Environment::load(&Source::Photo(Photo::Courtyard), &opts).unwrap();
    let other = Environment::load(&Source::Photo(Photo::Forest), &opts).unwrap();
    let focus = Vec3::new(0.0, 0.0, 0.08);
    let cam = Camera::look_at(Vec3::new(0.0, -0.6, 0.2), focus, 40.0, 160, 120);
    let backdrop = PhotoBackdrop::new(Photo::Courtyard, &env, &cam, focus, PLANE_BEHIND);
    // Share of pixels whose background-plane colour is the panorama's along the camera ray.
    let agreement = |t: f32, env: &Environment| {
        let plane = BackgroundPlane::behind(&cam, focus, PLANE_BEHIND, backdrop.frame(t));
        let mut w = world(
            vec![],
            Arc::new(Environment::from_image(Image {
                width: 2,
                height: 1,
                pixels: vec![Vec3::ZERO; 2],
            })),
            1.33,
        );
        w.plane = Some(plane);
        let rgb = render_rgb(&w, &cam, &sample_pattern(1));
        let mut agree = 0;
        for (k, c) in rgb.iter().enumerate() {
            let r = cam.ray((k as u32 % 160) as f32 + 0.5, (k as u32 / 160) as f32 + 0.5);
            let e = env.lookup(r.dir) * 255.0;
            if (0..3).all(|i| (c[i] as f32 - e[i]).abs() <= 6.0) {
                agree += 1;
            }
        }
        agree as f32 / rgb.len() as f32
    };
    // People cover part of the frame; elsewhere backdrop and environment agree.
    let a0 = agreement(0.0, &env);
    assert!(a0 > 0.6, "only {a0} of the backdrop shows the environment");
    assert!(
        agreement(0.0, &other) < 0.2,
        "the check cannot tell panoramas apart"
    );
    // After 4 s of panning the backdrop agrees with the environment turned by the same yaw.
    let yaw = backdrop.yaw(4.0);
    assert!(yaw.abs() > 0.05, "no pan: {yaw}");
    assert!(agreement(4.0, &env.with_yaw(yaw)) > 0.6);
    assert!(
        agreement(4.0, &env) < a0 - 0.1,
        "the pan did not move the backdrop"
    );
}

#[test]
fn a_turned_panorama_relights_the_frame_and_a_moved_camera_moves_its_labels() {
    use liquids_render::camera::CameraJitter;
    let dir = tempfile::tempdir().unwrap();
    let sim = dir.path().join("sim");
    tiny_sim(&sim);
    let cfg = RenderConfig {
        env: Source::Photo(Photo::Courtyard),
        ..small([3, 4])
    };
    let render = |name: &str, c: &RenderConfig| {
        let out = dir.path().join(name);
        render_sequence(&sim, &out, c, &mut |_, _| {}).unwrap();
        let read = |f: &str| std::fs::read(out.join(f)).unwrap();
        (
            read("rgb/000003.png"),
            read("labels/000003.png"),
            read("depth/000003.png"),
        )
    };
    let plain = render("plain", &cfg);
    // The light turned: other colours, the same labels and depth.
    let turned = render(
        "turned",
        &RenderConfig {
            env_yaw_rad: Some(2.0),
            ..cfg.clone()
        },
    );
    assert_ne!(turned.0, plain.0);
    assert_eq!((&turned.1, &turned.2), (&plain.1, &plain.2));
    // A camera moved by nothing is the view's camera, byte for byte.
    let none = CameraJitter::NONE;
    let still = render(
        "still",
        &RenderConfig {
            camera_jitter: Some(none),
            ..cfg.clone()
        },
    );
    assert_eq!(still, plain);
    // Turned to the left: the scene, and its labels, move right in the image.
    let moved = render(
        "moved",
        &RenderConfig {
            camera_jitter: Some(CameraJitter {
                yaw_deg: 6.0,
                ..none
            }),
            ..cfg.clone()
        },
    );
    let centroid_x = |png: &[u8]| {
        let l = image::load_from_memory(png).unwrap().to_rgba8();
        let (mut sx, mut n) = (0.0f64, 0.0f64);
        for (x, _, p) in l.enumerate_pixels() {
            if p.0[3] != 0 {
                sx += x as f64;
                n += 1.0;
            }
        }
        sx / n.max(1.0)
    };
    let (a, b) = (centroid_x(&plain.1), centroid_x(&moved.1));
    assert!(b > a + 1.0, "objects' centroid {a} -> {b}");
    // A tea-coloured liquid, seen from above into the cup: the same labels, and the liquid's
    // pixels redder against blue than the clear water's.
    let down = RenderConfig {
        view: "s-down-near".parse().unwrap(),
        ..cfg.clone()
    };
    let plain = render("down", &down);
    let tea = render(
        "tea",
        &RenderConfig {
            liquid_tint: Some(liquids_render::trace::Tint::of_colour(
                [0.9, 0.5, 0.15],
                liquids_render::trace::TINT_DEPTH_M,
            )),
            ..down.clone()
        },
    );
    assert_eq!((&tea.1, &tea.2), (&plain.1, &plain.2));
    let red_minus_blue = |rgb: &[u8]| {
        let (c, l) = (
            image::load_from_memory(rgb).unwrap().to_rgb8(),
            image::load_from_memory(&plain.1).unwrap().to_rgba8(),
        );
        let (mut s, mut n) = (0.0f64, 0.0f64);
        for (p, q) in c.pixels().zip(l.pixels()) {
            if q.0[3] == 255 {
                s += p.0[0] as f64 - p.0[2] as f64;
                n += 1.0;
            }
        }
        assert!(n > 0.0, "no visible liquid in the frame");
        s / n
    };
    let (clear, tinted) = (red_minus_blue(&plain.0), red_minus_blue(&tea.0));
    assert!(
        tinted > clear + 5.0,
        "liquid R - B: clear {clear}, tea {tinted}"
    );
    let bad = RenderConfig {
        camera_jitter: Some(CameraJitter {
            focal_scale: 5.0,
            ..none
        }),
        ..cfg.clone()
    };
    let err = render_sequence(&sim, &dir.path().join("bad"), &bad, &mut |_, _| {})
        .unwrap_err()
        .to_string();
    assert!(err.contains("focal_scale"), "{err}");
}
