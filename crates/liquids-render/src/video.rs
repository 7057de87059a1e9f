//! Videos and folders of frames: the one module that runs `ffmpeg` and `ffprobe`.
//!
//! - [`list_frames`]: the image files of a folder (PNG or JPEG), in name order;
//! - [`Decoder`]: a video file's frames, into memory (backgrounds) or into a folder of PNGs
//!   (real import, `liquids predict`), with one set of `ffmpeg` arguments;
//! - [`video_fps`]: a video's frame rate (`ffprobe`);
//! - [`VideoEncoder`]: a folder of `NNNNNN.png` frames into an H.264 MP4 with the bit-exact
//!   flags, so the same frames and the same `ffmpeg` give the same bytes (sequence previews,
//!   evaluation videos).
//!
//! `ffmpeg` is an optional system program: without it, decoding fails with an error that says
//! how to do without (a folder of frames), and encoding keeps the frames as a folder.

use std::ffi::{OsStr, OsString};
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::sync::OnceLock;

use crate::{Error, Result};

fn bad(path: &Path, what: impl Into<String>) -> Error {
    Error::Image {
        path: path.to_path_buf(),
        what: what.into(),
    }
}

fn io(path: &Path) -> impl FnOnce(std::io::Error) -> Error + '_ {
    move |source| Error::Io {
        path: path.to_path_buf(),
        source,
    }
}

/// Whether `p` names an image file that can be a frame (`.png`, `.jpg`, `.jpeg`, any case).
pub fn is_image(p: &Path) -> bool {
    p.extension()
        .and_then(|e| e.to_str())
        .is_some_and(|e| matches!(e.to_ascii_lowercase().as_str(), "png" | "jpg" | "jpeg"))
}

/// The frames (PNG or JPEG files) of the folder `dir`, in name order; an error when it has none.
pub fn list_frames(dir: &Path) -> Result<Vec<PathBuf>> {
    let mut v: Vec<PathBuf> = std::fs::read_dir(dir)
        .map_err(io(dir))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| is_image(p))
        .collect();
    v.sort();
    if v.is_empty() {
        return Err(bad(dir, "no .png or .jpg frames in this folder"));
    }
    Ok(v)
}

/// The frame rate `ffprobe` reports for the video `path` (frames per second); `None` when
/// `ffprobe` is missing or reports none.
pub fn video_fps(path: &Path) -> Option<f64> {
    let o = Command::new("ffprobe")
        .args(["-v", "error", "-select_streams", "v:0", "-show_entries"])
        .args(["stream=avg_frame_rate", "-of", "default=nw=1:nk=1"])
        .arg(path)
        .stdin(Stdio::null())
        .output()
        .ok()?;
    let s = String::from_utf8_lossy(&o.stdout);
    let s = s.trim();
    let (a, b) = s.split_once('/').unwrap_or((s, "1"));
    let (a, b): (f64, f64) = (a.parse().ok()?, b.parse().ok()?);
    (a > 0.0 && b > 0.0).then_some(a / b)
}

/// The pixels a [`Decoder`] writes.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum PixelFormat {
    /// 8-bit RGB.
    Rgb8,
    /// 16-bit grey (a thermal camera's raw counts).
    Gray16,
}

impl PixelFormat {
    fn ffmpeg_name(self, big_endian_png: bool) -> &'static str {
        match self {
            PixelFormat::Rgb8 => "rgb24",
            PixelFormat::Gray16 if big_endian_png => "gray16be",
            PixelFormat::Gray16 => "gray16le",
        }
    }
}

/// Decodes the frames of a video file with `ffmpeg`.
#[derive(Clone, Debug)]
pub struct Decoder {
    path: PathBuf,
    frames: Option<usize>,
    size: Option<(u32, u32)>,
    format: PixelFormat,
}

impl Decoder {
    /// Every frame of the video `path`, at its own size, as 8-bit RGB.
    pub fn new(path: impl Into<PathBuf>) -> Decoder {
        Decoder {
            path: path.into(),
            frames: None,
            size: None,
            format: PixelFormat::Rgb8,
        }
    }

    /// Only the first `n` frames (at least one).
    pub fn frames(mut self, n: usize) -> Decoder {
        self.frames = Some(n.max(1));
        self
    }

    /// Scaled to `width` x `height` pixels.
    pub fn size(mut self, width: u32, height: u32) -> Decoder {
        self.size = Some((width, height));
        self
    }

    /// In `format`.
    pub fn format(mut self, format: PixelFormat) -> Decoder {
        self.format = format;
        self
    }

    /// `ffmpeg` reading the video, with the frame count and scale, up to the output options.
    fn command(&self) -> Command {
        let mut c = Command::new("ffmpeg");
        c.args(["-v", "error", "-nostdin", "-y", "-i"])
            .arg(&self.path)
            .stdin(Stdio::null());
        if let Some(n) = self.frames {
            c.args(["-frames:v", &n.to_string()]);
        }
        if let Some((w, h)) = self.size {
            c.args(["-vf", &format!("scale={w}:{h}")]);
        }
        c
    }

    fn run(&self, mut c: Command) -> Result<Vec<u8>> {
        let o = c.output().map_err(|e| {
            bad(
                &self.path,
                format!("decoding a video needs the ffmpeg program ({e}); install it or pass a folder of frames instead"),
            )
        })?;
        if !o.status.success() {
            let msg = String::from_utf8_lossy(&o.stderr);
            return Err(bad(
                &self.path,
                format!("ffmpeg could not decode it: {}", msg.trim()),
            ));
        }
        Ok(o.stdout)
    }

    /// The frames in memory, each `width * height * channels` values row-major from the
    /// top-left (`channels` is 3 for RGB, 1 for grey; 16-bit values in native order). Needs
    /// [`Decoder::size`], which fixes the frame size.
    pub fn to_memory(&self) -> Result<Vec<Vec<u16>>> {
        let Some((w, h)) = self.size else {
            return Err(bad(&self.path, "decoding into memory needs a frame size"));
        };
        let mut c = self.command();
        c.args([
            "-f",
            "rawvideo",
            "-pix_fmt",
            self.format.ffmpeg_name(cfg!(target_endian = "big")),
            "-",
        ]);
        let bytes = self.run(c)?;
        let (values, width) = match self.format {
            PixelFormat::Rgb8 => ((w * h * 3) as usize, 1),
            PixelFormat::Gray16 => ((w * h) as usize, 2),
        };
        let n = values * width;
        if bytes.len() < n {
            return Err(bad(&self.path, "ffmpeg decoded no whole frame"));
        }
        Ok(bytes
            .chunks_exact(n)
            .map(|f| match self.format {
                PixelFormat::Rgb8 => f.iter().map(|&b| b as u16).collect(),
                PixelFormat::Gray16 => f
                    .chunks_exact(2)
                    .map(|b| u16::from_ne_bytes([b[0], b[1]]))
                    .collect(),
            })
            .collect())
    }

    /// The frames as `dir/NNNNNN.png`, numbered from 0 (fast PNG compression); their paths in
    /// order.
    pub fn to_folder(&self, dir: &Path) -> Result<Vec<PathBuf>> {
        std::fs::create_dir_all(dir).map_err(io(dir))?;
        let mut c = self.command();
        c.args(["-start_number", "0", "-compression_level", "1", "-pix_fmt"])
            .arg(self.format.ffmpeg_name(true))
            .arg(dir.join("%06d.png"));
        self.run(c)?;
        list_frames(dir).map_err(|_| bad(&self.path, "the video has no frames"))
    }
}

/// What [`VideoEncoder::encode`] made.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum VideoOutput {
    /// An H.264 MP4 (yuv420p, padded to even size).
    Mp4(PathBuf),
    /// A folder of the PNG frames (no `ffmpeg`).
    Frames(PathBuf),
}

impl VideoOutput {
    /// The file or folder.
    pub fn path(&self) -> &Path {
        match self {
            VideoOutput::Mp4(p) | VideoOutput::Frames(p) => p,
        }
    }
}

/// Encodes frame folders with an `ffmpeg` program (by default `ffmpeg` on the `PATH`).
#[derive(Debug)]
pub struct VideoEncoder {
    program: OsString,
    available: OnceLock<bool>,
}

impl Default for VideoEncoder {
    fn default() -> Self {
        VideoEncoder::new("ffmpeg")
    }
}

impl VideoEncoder {
    /// An encoder running `program` (a name on the `PATH` or a path).
    pub fn new(program: impl AsRef<OsStr>) -> VideoEncoder {
        VideoEncoder {
            program: program.as_ref().to_os_string(),
            available: OnceLock::new(),
        }
    }

    /// Whether `program -version` runs and succeeds (checked once).
    pub fn available(&self) -> bool {
        *self.available.get_or_init(|| {
            Command::new(&self.program)
                .arg("-version")
                .stdin(Stdio::null())
                .stdout(Stdio::null())
                .stderr(Stdio::null())
                .status()
                .is_ok_and(|s| s.success())
        })
    }

    /// Writes the MP4 `out` from the frames `NNNNNN.png` of `frames_dir` (consecutive numbers
    /// from any start) at `fps` frames per second, under a temporary name renamed into place;
    /// the frames stay. H.264 (CRF 18), or MPEG-4 part 2 where this `ffmpeg` has no libx264;
    /// one encoder thread and no metadata, so the same frames give the same bytes.
    pub fn write_mp4(&self, frames_dir: &Path, fps: f64, out: &Path) -> Result<()> {
        let first = first_frame(frames_dir)?;
        let name = out
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_else(|| "video.mp4".into());
        let tmp = out.with_file_name(format!(".{name}.{}.partial", std::process::id()));
        let run = |codec: &[&str]| {
            Command::new(&self.program)
                .args(["-hide_banner", "-loglevel", "error", "-nostdin", "-y"])
                .args(["-framerate", &fps.to_string()])
                .args(["-start_number", &first.to_string()])
                .arg("-i")
                .arg(frames_dir.join("%06d.png"))
                .args(["-vf", "pad=ceil(iw/2)*2:ceil(ih/2)*2"])
                .args(codec)
                .args(["-pix_fmt", "yuv420p"])
                .args(["-threads", "1", "-map_metadata", "-1"])
                .args(["-fflags", "+bitexact", "-flags:v", "+bitexact"])
                .args(["-movflags", "+faststart", "-f", "mp4"])
                .arg(&tmp)
                .stdin(Stdio::null())
                .stdout(Stdio::null())
                .stderr(Stdio::piped())
                .output()
        };
        let failed = |what: String| {
            let _ = std::fs::remove_file(&tmp);
            bad(out, what)
        };
        let prog = self.program.to_string_lossy();
        let mut result = run(&["-c:v", "libx264", "-crf", "18"]);
        let no_x264 = |o: &std::process::Output| {
            !o.status.success() && String::from_utf8_lossy(&o.stderr).contains("libx264")
        };
        if result.as_ref().is_ok_and(no_x264) {
            result = run(&["-c:v", "mpeg4", "-q:v", "3"]);
        }
        match result {
            Err(e) => return Err(failed(format!("running {prog}: {e}"))),
            Ok(o) if !o.status.success() => {
                let err = String::from_utf8_lossy(&o.stderr);
                let tail: String = err.lines().rev().take(5).collect::<Vec<_>>().join(" | ");
                return Err(failed(format!("{prog} failed ({}): {tail}", o.status)));
            }
            Ok(_) => {}
        }
        std::fs::rename(&tmp, out).map_err(|source| {
            let _ = std::fs::remove_file(&tmp);
            io(out)(source)
        })
    }

    /// Turns the frame folder `frames_dir` into the video `out`: with the program, writes the
    /// MP4 ([`VideoEncoder::write_mp4`]) and removes `frames_dir`; without it, renames
    /// `frames_dir` to `out` less its extension. Either way, the other form left by an earlier
    /// run is removed.
    pub fn encode(&self, frames_dir: &Path, fps: u32, out: &Path) -> Result<VideoOutput> {
        let folder = out.with_extension("");
        if !self.available() {
            first_frame(frames_dir)?;
            if out.exists() {
                std::fs::remove_file(out).map_err(io(out))?;
            }
            if folder != frames_dir {
                if folder.exists() {
                    std::fs::remove_dir_all(&folder).map_err(io(&folder))?;
                }
                std::fs::rename(frames_dir, &folder).map_err(io(&folder))?;
            }
            return Ok(VideoOutput::Frames(folder));
        }
        self.write_mp4(frames_dir, fps as f64, out)?;
        std::fs::remove_dir_all(frames_dir).map_err(io(frames_dir))?;
        if folder.is_dir() && folder != frames_dir {
            std::fs::remove_dir_all(&folder).map_err(io(&folder))?;
        }
        Ok(VideoOutput::Mp4(out.to_path_buf()))
    }
}

/// The first number of the consecutive frames `NNNNNN.png` in `dir`.
fn first_frame(dir: &Path) -> Result<usize> {
    let mut n: Vec<usize> = std::fs::read_dir(dir)
        .map_err(io(dir))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|e| e == "png"))
        .filter_map(|p| {
            let s = p.file_stem()?.to_str()?.to_string();
            (s.len() == 6).then(|| s.parse().ok()).flatten()
        })
        .collect();
    n.sort_unstable();
    match (n.first(), n.last()) {
        (Some(&a), Some(&b)) if b - a + 1 == n.len() => Ok(a),
        (Some(_), _) => Err(bad(dir, "frame numbers NNNNNN.png are not consecutive")),
        _ => Err(bad(dir, "no frames NNNNNN.png")),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn write_frames(dir: &Path, numbers: std::ops::Range<usize>, colour: [u8; 3]) {
        std::fs::create_dir_all(dir).unwrap();
        for k in numbers {
            let img = image::RgbImage::from_pixel(33, 20, image::Rgb(colour));
            img.save(dir.join(crate::frame_file(k))).unwrap();
        }
    }

    fn has_ffmpeg() -> bool {
        let ok = VideoEncoder::default().available();
        if !ok {
            eprintln!("ffmpeg not found: skipping the ffmpeg check");
        }
        ok
    }

    #[test]
    fn a_folder_lists_its_images_in_name_order_and_an_empty_one_is_refused() {
        let dir = tempfile::tempdir().unwrap();
        write_frames(dir.path(), 3..5, [1, 2, 3]);
        std::fs::write(dir.path().join("000000.JPG"), b"x").unwrap();
        std::fs::write(dir.path().join("notes.txt"), b"x").unwrap();
        let names: Vec<_> = list_frames(dir.path())
            .unwrap()
            .iter()
            .map(|p| p.file_name().unwrap().to_string_lossy().into_owned())
            .collect();
        assert_eq!(names, ["000000.JPG", "000003.png", "000004.png"]);
        let empty = tempfile::tempdir().unwrap();
        let e = list_frames(empty.path()).unwrap_err().to_string();
        assert!(e.contains("no .png or .jpg frames"), "{e}");
    }

    #[test]
    fn without_ffmpeg_the_frames_are_kept_as_a_folder() {
        let dir = tempfile::tempdir().unwrap();
        let tmp = dir.path().join(".s1.frames");
        write_frames(&tmp, 5..8, [200, 10, 10]);
        let out = dir.path().join("s1.mp4");
        let enc = VideoEncoder::new(dir.path().join("no-such-ffmpeg"));
        assert!(!enc.available());
        let v = enc.encode(&tmp, 30, &out).unwrap();
        assert_eq!(v, VideoOutput::Frames(dir.path().join("s1")));
        assert!(dir.path().join("s1/000007.png").exists() && !tmp.exists() && !out.exists());
        // Gaps and empty folders are named.
        let gap = dir.path().join("gap");
        write_frames(&gap, 0..1, [9, 9, 9]);
        write_frames(&gap, 2..3, [9, 9, 9]);
        let e = enc.encode(&gap, 30, &out).unwrap_err().to_string();
        assert!(e.contains("not consecutive"), "{e}");
        let empty = dir.path().join("empty");
        std::fs::create_dir_all(&empty).unwrap();
        let e = enc.encode(&empty, 30, &out).unwrap_err().to_string();
        assert!(e.contains("no frames"), "{e}");
    }

    #[test]
    fn with_ffmpeg_an_mp4_replaces_the_frames() {
        if !has_ffmpeg() {
            return;
        }
        let dir = tempfile::tempdir().unwrap();
        // A fallback folder from an earlier run is replaced.
        std::fs::create_dir_all(dir.path().join("s1")).unwrap();
        let tmp = dir.path().join(".s1.frames");
        write_frames(&tmp, 20..24, [10, 200, 10]);
        let out = dir.path().join("s1.mp4");
        let v = VideoEncoder::default().encode(&tmp, 30, &out).unwrap();
        assert_eq!(v, VideoOutput::Mp4(out.clone()));
        let bytes = std::fs::read(&out).unwrap();
        assert!(bytes.len() > 100 && &bytes[4..8] == b"ftyp");
        assert!(!tmp.exists() && !dir.path().join("s1").exists());
        let left: Vec<_> = std::fs::read_dir(dir.path())
            .unwrap()
            .flatten()
            .map(|e| e.file_name())
            .collect();
        assert_eq!(
            left,
            [std::ffi::OsString::from("s1.mp4")],
            "no temporary file is left"
        );
    }

    #[test]
    fn an_encoded_video_decodes_to_its_frames_and_encodes_to_the_same_bytes_twice() {
        if !has_ffmpeg() {
            return;
        }
        let dir = tempfile::tempdir().unwrap();
        let frames = dir.path().join("frames");
        write_frames(&frames, 10..16, [180, 40, 40]);
        let enc = VideoEncoder::default();
        let (a, b) = (dir.path().join("a.mp4"), dir.path().join("b.mp4"));
        enc.write_mp4(&frames, 30.0, &a).unwrap();
        enc.write_mp4(&frames, 30.0, &b).unwrap();
        assert_eq!(std::fs::read(&a).unwrap(), std::fs::read(&b).unwrap());
        assert!(frames.is_dir(), "write_mp4 keeps the frames");
        let fps = video_fps(&a).expect("ffprobe reports a frame rate");
        assert!((fps - 30.0).abs() < 1e-6, "{fps}");
        // Into a folder: every frame, at the padded (even) size.
        let back = Decoder::new(&a)
            .to_folder(&dir.path().join("back"))
            .unwrap();
        assert_eq!(back.len(), 6);
        let first = image::open(&back[0]).unwrap().to_rgb8();
        assert_eq!(first.dimensions(), (34, 20));
        // Into memory: the first 2, scaled; the colour survives H.264 within a few levels.
        let mem = Decoder::new(&a).frames(2).size(8, 4).to_memory().unwrap();
        assert_eq!(mem.len(), 2);
        assert_eq!(mem[0].len(), 8 * 4 * 3);
        let centre = &mem[0][(2 * 8 + 4) * 3..(2 * 8 + 4) * 3 + 3];
        for (got, want) in centre.iter().zip([180u16, 40, 40]) {
            assert!(got.abs_diff(want) <= 8, "{centre:?}");
        }
        // A file that is not a video says so.
        std::fs::write(dir.path().join("x.mp4"), b"not a video").unwrap();
        let e = Decoder::new(dir.path().join("x.mp4"))
            .to_folder(&dir.path().join("x"))
            .unwrap_err()
            .to_string();
        assert!(e.contains("ffmpeg could not decode it"), "{e}");
    }
}
