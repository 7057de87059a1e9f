//! `liquids predict`: run a trained network on images, a folder of frames, or a video.

use std::path::{Path, PathBuf};

use anyhow::{bail, Context, Result};
use clap::Parser;
use liquids_eval::visual;
use liquids_nets::inference::{image_tensor, Streamer};
use liquids_nets::{checkpoint, npy, ModelKind};

#[derive(Parser)]
pub struct Args {
    /// A checkpoint: a shipped network's name (`liquids models`), ours (a run directory, its
    /// latest), or one `torch_nets.py export` wrote.
    #[arg(long, value_parser = crate::names::network)]
    checkpoint: PathBuf,
    /// The network kind, needed only for PyTorch files without our metadata.
    #[arg(long)]
    model: Option<String>,
    /// An image, a folder of frames (in name order), a video (decoded by ffmpeg), or a
    /// sequence directory of a dataset (its rgb/ frames, with its labels/ shown beside).
    #[arg(long)]
    input: PathBuf,
    /// Also write the side-by-side video of the paper's figure 7: input | labels (for a
    /// sequence directory) | liquid heatmap, as OUT/side_by_side.mp4 (PNG frames in
    /// OUT/side_by_side/ without ffmpeg).
    #[arg(long)]
    video: bool,
    /// Frame rate of the video.
    #[arg(long, default_value_t = 30)]
    fps: u32,
    /// Also write the raw logits as NumPy .npy files.
    #[arg(long)]
    npy: bool,
    /// Device: flex or cpu (burn's CPU backend), wgpu (Vulkan, Metal or DX12; Mesa's
    /// lavapipe on a CPU machine) or cuda; the last two need a build with that feature.
    #[arg(long, default_value = "flex", value_parser = super::train::DEVICES)]
    device: String,
    /// Output directory: a liquid-probability PNG per input frame, named after it (and .npy
    /// logits), and the heatmap over the input in overlays/; video frames are numbered NNNNNN.
    #[arg(long)]
    out: PathBuf,
}

fn frames_of(input: &Path, work: &Path) -> Result<Vec<PathBuf>> {
    use liquids_render::video::{is_image, list_frames, Decoder};
    if input.is_dir() {
        return Ok(list_frames(input)?);
    }
    if is_image(input) {
        return Ok(vec![input.to_path_buf()]);
    }
    Ok(Decoder::new(input).to_folder(work)?)
}

pub fn run(a: Args, _quiet: bool) -> Result<()> {
    let dev = super::train::device(&a.device)?;
    let kind = a
        .model
        .as_deref()
        .map(str::parse::<ModelKind>)
        .transpose()
        .context("--model")?;
    let ckpt = liquids_nets::run_dir::resolve(&a.checkpoint)
        .with_context(|| format!("--checkpoint {}", a.checkpoint.display()))?
        .weights;
    let net = checkpoint::load(&ckpt, None, kind, &dev)
        .with_context(|| format!("loading {}", ckpt.display()))?;
    let cfg = net.config();
    if cfg.channels != 3 {
        bail!(
            "{}: a {}-channel (segmented-input) network cannot run on images",
            ckpt.display(),
            cfg.channels
        );
    }
    std::fs::create_dir_all(&a.out).with_context(|| format!("creating {}", a.out.display()))?;
    // A dataset sequence: its colour frames, and its labels for the side-by-side video.
    let seq = liquids_render::SequenceDir::new(&a.input);
    let (source, labels) = if seq.rgb_dir().is_dir() {
        (seq.rgb_dir(), Some(seq.labels_dir()))
    } else {
        (a.input.clone(), None)
    };
    let frames = frames_of(&source, &a.out.join(".frames"))?;
    let overlays = a.out.join("overlays");
    std::fs::create_dir_all(&overlays)
        .with_context(|| format!("creating {}", overlays.display()))?;
    let video_frames = a.out.join(".side_by_side.frames");
    if a.video {
        if video_frames.exists() {
            std::fs::remove_dir_all(&video_frames)
                .with_context(|| format!("removing {}", video_frames.display()))?;
        }
        std::fs::create_dir_all(&video_frames)
            .with_context(|| format!("creating {}", video_frames.display()))?;
    }
    let mut stream = Streamer::new(&net);
    for (k, f) in frames.iter().enumerate() {
        let img = image::open(f)
            .with_context(|| format!("reading {}", f.display()))?
            .to_rgb8();
        let (w, h) = (img.width() as usize, img.height() as usize);
        let v = liquids_data::reader::rgb_to_chw(&img);
        let x = image_tensor(&cfg, 3, h, w, v, &dev).with_context(|| f.display().to_string())?;
        let (l, p) = stream.push(x).with_context(|| f.display().to_string())?;
        let prob: Vec<u8> = p.iter().map(|v| (255.0 * v).round() as u8).collect();
        let name = f
            .file_stem()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_else(|| format!("{k:06}"));
        image::GrayImage::from_raw(w as u32, h as u32, prob)
            .context("probability image")?
            .save(a.out.join(format!("{name}.png")))
            .context("writing probability map")?;
        let heat = visual::heatmap_overlay(&img, &p);
        visual::save_png(&heat, &overlays.join(format!("{name}.png")))?;
        if a.video {
            let mut panels = vec![img.clone()];
            if let Some(dir) = &labels {
                let lp = dir.join(format!("{name}.png"));
                let lab = image::open(&lp)
                    .with_context(|| format!("reading the labels {}", lp.display()))?
                    .to_rgba8();
                if lab.dimensions() != img.dimensions() {
                    bail!(
                        "{}: {:?}, its frame is {w}x{h}",
                        lp.display(),
                        lab.dimensions()
                    );
                }
                let mask: Vec<bool> = lab
                    .pixels()
                    .map(|p| liquids_render::labels::mask(p.0, liquids_render::Target::Tracking))
                    .collect();
                panels.push(visual::mask_overlay(&img, &mask, visual::TRUTH_COLOUR));
            }
            panels.push(heat);
            visual::save_png(
                &visual::side_by_side(&panels),
                &video_frames.join(liquids_render::frame_file(k)),
            )?;
        }
        if a.npy {
            npy::write(&a.out.join(format!("{name}.npy")), &[1, 2, h, w], &l)?;
        }
    }
    let _ = std::fs::remove_dir_all(a.out.join(".frames"));
    if a.video {
        let v = visual::encode_video(&video_frames, a.fps, &a.out.join("side_by_side.mp4"))
            .context("writing the side-by-side video")?;
        println!("side-by-side video: {}", v.path().display());
    }
    println!(
        "{}: {} frames through the {} network into {}",
        a.input.display(),
        frames.len(),
        cfg.kind,
        a.out.display()
    );
    Ok(())
}
