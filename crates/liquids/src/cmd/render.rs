//! `liquids render`: one simulation as one sequence of RGB, label and depth images.

use std::path::PathBuf;

use anyhow::{Context, Result};
use clap::Parser;
use liquids_render::sequence::{parse_frames, parse_reflectivity, parse_size};
use liquids_render::texture::{self, Role};
use liquids_render::Kernels;
use liquids_render::{render_sequence, RenderConfig, Source, ThermalConfig, View};

use crate::progress::bar;

#[derive(Parser)]
pub struct Args {
    /// The simulation directory (from `liquids simulate`).
    #[arg(long)]
    sim: PathBuf,
    /// Camera view AZIMUTH-ELEVATION-DISTANCE: azimuth n|ne|e|se|s|sw|w|nw, elevation
    /// level|down, distance near|mid|far.
    #[arg(long, default_value = "s-level-mid")]
    view: String,
    /// Background on the plane behind the objects: 0..7 (procedural lab-wall videos), a real
    /// panorama's name (city, courtyard, forest, interior, night, studio, sunrise, sunset: the
    /// panorama as the camera sees it, slowly panning, with people walking past), a folder of
    /// images, or a video file (decoded by ffmpeg).
    #[arg(long, default_value = "0")]
    background: String,
    /// Environment panorama: 0..7 (procedural rooms), a real built-in by name (city,
    /// courtyard, forest, interior, night, studio, sunrise, sunset), or an equirectangular
    /// file (OpenEXR, Radiance .hdr, PNG, JPEG; 2:1). Default: the background's panorama
    /// when the background is a real one, else 0.
    #[arg(long)]
    env: Option<String>,
    /// Exposure of HDR panoramas in stops (default 0: the built-ins as photographed); linear
    /// radiance L is shown as shoulder(sRGB(2^EV L)), so radiance 2^-EV is display 0.926.
    #[arg(long, value_name = "EV", allow_hyphen_values = true)]
    env_exposure: Option<f32>,
    /// Accept a panorama that is not 2:1 (it is stretched over the sphere).
    #[arg(long)]
    env_any_aspect: bool,
    /// Turn the panorama (the light, its reflections, a photographic backdrop) about the
    /// vertical by this many degrees.
    #[arg(long, value_name = "DEG", allow_hyphen_values = true)]
    env_yaw: Option<f32>,
    /// Move the camera's eye off the view's pose by X,Y,Z metres (world axes: x east, y
    /// north, z up; each at most 0.25).
    #[arg(long, value_name = "X,Y,Z", allow_hyphen_values = true, value_parser = three::<f32>)]
    camera_offset: Option<[f32; 3]>,
    /// Turn the camera by YAW,PITCH,ROLL degrees (yaw to the left about the vertical, pitch up,
    /// roll counter-clockwise; each at most 30).
    #[arg(long, value_name = "YAW,PITCH,ROLL", allow_hyphen_values = true, value_parser = three::<f32>)]
    camera_turn: Option<[f32; 3]>,
    /// Scale the focal length (above 1 zooms in; 0.5..2).
    #[arg(long, value_name = "F")]
    focal_scale: Option<f32>,
    /// A coloured liquid: its colour R,G,B (each 0..1] seen through 5 cm of it (tea is about
    /// 0.9,0.55,0.25); absent: clear water.
    #[arg(long, value_name = "R,G,B", value_parser = three::<f32>)]
    liquid_tint: Option<[f32; 3]>,
    /// A cloudy liquid: light scattered per metre of path (0: clear; 50 is milky).
    #[arg(long, value_name = "PER_M")]
    turbidity: Option<f32>,
    /// Source-container texture: 0..6 or its name.
    #[arg(long, default_value = "0")]
    cup_texture: String,
    /// Target-container texture: 0..6 or its name.
    #[arg(long, default_value = "0")]
    bowl_texture: String,
    /// Liquid index of refraction (the paper's 1.1, 1.2, 1.33).
    #[arg(long, default_value_t = 1.33)]
    ior: f32,
    /// Liquid reflectivity: normal (0.2, physical Fresnel), none (0.0), or a number in [0, 1].
    #[arg(long, default_value = "normal")]
    reflectivity: String,
    /// Render without the liquid (a negative sequence).
    #[arg(long)]
    no_liquid: bool,
    /// Image size WIDTHxHEIGHT.
    #[arg(long, default_value = "400x300")]
    size: String,
    /// Frames A..B (A to B-1), A.. or K; all by default.
    #[arg(long)]
    frames: Option<String>,
    /// Samples per pixel of the colour image.
    #[arg(long, default_value_t = 4)]
    spp: u32,
    /// Largest number of liquid interfaces a path meets.
    #[arg(long, default_value_t = 8)]
    max_depth: u32,
    /// Share of a pixel's light (0 to 1) below which a branch of a liquid path stops meeting
    /// the liquid (traced on as past --max-depth); 0 traces every branch.
    #[arg(long, default_value_t = liquids_render::trace::DEFAULT_BRANCH_CUT)]
    branch_cut: f32,
    /// The liquid surface's kernels: anisotropic (stretched along streams and sheets, Yu &
    /// Turk 2013) or isotropic (round).
    #[arg(long, default_value = "anisotropic", value_parser = crate::names::names(&Kernels::ALL, Kernels::name))]
    kernels: Kernels,
    /// Also render a thermal camera beside the colour one (the synthetic rig of `liquids
    /// real`): hot liquid, cool surroundings, sensor blur and noise; writes thermal/ (16-bit
    /// centikelvin PNGs), thermal.json and a calibration pair in calibration/.
    #[arg(long)]
    thermal: bool,
    /// The thermal camera's settings as JSON (every field of liquids_render::ThermalConfig
    /// optional: offset_m, width, height, vfov_deg, liquid_c, ..., blur_px, noise_k, spp, seed).
    #[arg(long, value_name = "FILE", requires = "thermal")]
    thermal_config: Option<PathBuf>,
    /// Thermal image size WIDTHxHEIGHT (overrides the config file).
    #[arg(long, requires = "thermal")]
    thermal_size: Option<String>,
    /// Instead of rendering, write the first frame's scene (meshes as PLY, the panorama as it
    /// was used: env.exr for an HDR one, env.png for an 8-bit one; the background frame as
    /// PNG; camera, lights and panorama settings as JSON) into this directory, for other
    /// renderers or for inspection.
    #[arg(long, value_name = "DIR")]
    export_scene: Option<PathBuf>,
    /// The sequence directory to write.
    #[arg(long, required_unless_present = "export_scene")]
    out: Option<PathBuf>,
}

fn config(a: &Args) -> Result<RenderConfig> {
    let (width, height) = parse_size(&a.size).context("--size")?;
    let frames = match &a.frames {
        None => None,
        Some(s) => {
            let (first, end) = parse_frames(s).context("--frames")?;
            // An open end is resolved against the simulation below.
            Some([first, end.unwrap_or(usize::MAX)])
        }
    };
    let background = Source::parse("background", &a.background).context("--background")?;
    let cfg = RenderConfig {
        view: a.view.parse::<View>().context("--view")?,
        background: background.clone(),
        env: match &a.env {
            Some(e) => Source::parse("environment panorama", e).context("--env")?,
            None => match background {
                Source::Photo(p) => Source::Photo(p),
                _ => Source::Builtin(0),
            },
        },
        env_exposure_ev: a.env_exposure,
        env_any_aspect: a.env_any_aspect,
        cup_texture: texture::find(Role::Cup, &a.cup_texture)
            .context("--cup-texture")?
            .0,
        bowl_texture: texture::find(Role::Bowl, &a.bowl_texture)
            .context("--bowl-texture")?
            .0,
        ior: a.ior,
        reflectivity: parse_reflectivity(&a.reflectivity).context("--reflectivity")?,
        liquid: !a.no_liquid,
        width,
        height,
        frames,
        spp: a.spp,
        max_depth: a.max_depth,
        branch_cut: a.branch_cut,
        surface: liquids_render::SurfaceConfig {
            kernels: a.kernels,
            ..Default::default()
        },
        thermal: thermal_config(a)?,
        env_yaw_rad: a.env_yaw.map(f32::to_radians),
        liquid_tint: (a.liquid_tint.is_some() || a.turbidity.is_some()).then(|| {
            liquids_render::trace::Tint {
                turbidity_per_m: a.turbidity.unwrap_or(0.0),
                ..liquids_render::trace::Tint::of_colour(
                    a.liquid_tint.unwrap_or([1.0; 3]),
                    liquids_render::trace::TINT_DEPTH_M,
                )
            }
        }),
        camera_jitter: (a.camera_offset.is_some()
            || a.camera_turn.is_some()
            || a.focal_scale.is_some())
        .then(|| {
            let none = liquids_render::camera::CameraJitter::NONE;
            let [yaw_deg, pitch_deg, roll_deg] =
                a.camera_turn
                    .unwrap_or([none.yaw_deg, none.pitch_deg, none.roll_deg]);
            liquids_render::camera::CameraJitter {
                offset_m: a.camera_offset.unwrap_or(none.offset_m),
                yaw_deg,
                pitch_deg,
                roll_deg,
                focal_scale: a.focal_scale.unwrap_or(none.focal_scale),
            }
        }),
        ..RenderConfig::default()
    };
    Ok(cfg)
}

/// `A,B,C`: three numbers.
fn three<T: std::str::FromStr>(s: &str) -> std::result::Result<[T; 3], String> {
    let parts: Vec<&str> = s.split(',').map(str::trim).collect();
    let [a, b, c] = parts.as_slice() else {
        return Err(format!("{s:?}: expected three comma-separated numbers"));
    };
    let num = |t: &str| t.parse::<T>().map_err(|_| format!("{t:?} is not a number"));
    Ok([num(a)?, num(b)?, num(c)?])
}

fn thermal_config(a: &Args) -> Result<Option<ThermalConfig>> {
    if !a.thermal {
        return Ok(None);
    }
    let mut t = match &a.thermal_config {
        Some(p) => {
            let text =
                std::fs::read_to_string(p).with_context(|| format!("reading {}", p.display()))?;
            serde_json::from_str::<ThermalConfig>(&text)
                .with_context(|| format!("{}: not a thermal camera configuration", p.display()))?
        }
        None => ThermalConfig::default(),
    };
    if let Some(s) = &a.thermal_size {
        (t.width, t.height) = parse_size(s).context("--thermal-size")?;
    }
    Ok(Some(t))
}

pub fn run(a: Args, quiet: bool) -> Result<()> {
    let mut cfg = config(&a)?;
    if let Some([first, usize::MAX]) = cfg.frames {
        let n = liquids_sim::FramesReader::open(&a.sim.join(liquids_sim::frames::PARTICLES_FILE))
            .with_context(|| format!("reading simulation {}", a.sim.display()))?
            .len();
        cfg.frames = Some([first, n]);
    }
    cfg.validate().context("invalid render settings")?;
    if let Some(dir) = &a.export_scene {
        liquids_render::sequence::export_scene(&a.sim, &cfg, dir).with_context(|| {
            format!(
                "exporting the scene of {} into {}",
                a.sim.display(),
                dir.display()
            )
        })?;
        println!("scene written to {}", dir.display());
        return Ok(());
    }
    let Some(out) = a.out.as_deref() else {
        anyhow::bail!("--out is required");
    };
    let pb = bar(0, "frames", quiet);
    pb.set_prefix("render");
    let report = render_sequence(&a.sim, out, &cfg, &mut |done, total| {
        pb.set_length(total as u64);
        pb.set_position(done as u64);
    })
    .with_context(|| format!("rendering {} into {}", a.sim.display(), out.display()))?;
    pb.finish_and_clear();
    if report.skipped {
        println!(
            "{} is complete with these settings, skipping",
            out.display()
        );
        return Ok(());
    }
    let t = &report.timing;
    let per = |s: f64| 1e3 * s / t.frames.max(1) as f64;
    println!(
        "{}: {} frames {}x{} at {} spp in {:.1} s ({:.0} ms/frame: mesh {:.0}, bvh {:.0}, trace {:.0}, labels {:.0}, png {:.0}, input {:.0}; {:.0} liquid triangles/frame, {} threads)",
        out.display(),
        t.frames,
        cfg.width,
        cfg.height,
        cfg.spp,
        t.total_s,
        per(t.total_s),
        per(t.mesh_s),
        per(t.bvh_s),
        per(t.trace_s),
        per(t.labels_s),
        per(t.png_s),
        per(t.input_s),
        t.liquid_triangles,
        t.threads
    );
    if let Some(why) = report.preview_missing {
        eprintln!("note: no preview.mp4: {why}");
    }
    Ok(())
}
