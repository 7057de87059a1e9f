//! The particle-frame file `particles.lqp`, and PLY export.
//!
//! Little-endian. A 32-byte header, then `frames` records of equal size:
//!
//! | bytes | field |
//! |---|---|
//! | 0..4 | magic `LQPF` |
//! | 4..8 | format version, u32 = 1 |
//! | 8..12 | particles `N`, u32 |
//! | 12..16 | frames `F`, u32 |
//! | 16..20 | frame rate (frames/s), f32 |
//! | 20..24 | flags, u32: bit 0 = velocities present |
//! | 24..32 | reserved, zero |
//!
//! Each frame: the particles' bounding box `min[3], max[3]` (f32, m), then `N` positions as
//! three u16 each (`p = min + q / 65535 * (max - min)`, so the error is at most
//! `(max - min) / 131070`, 4 um over a 0.5 m spread), then, if present, `N` velocities as three
//! IEEE half floats each (m/s, ~3 significant digits). Particle `i` is the same particle in
//! every frame. Frame `k` starts at `32 + k * (24 + 12 N)` (`24 + 6 N` without velocities).

use std::fs::File;
use std::io::{BufWriter, Read, Seek, SeekFrom, Write};
use std::path::{Path, PathBuf};

use glam::Vec3;
use half::f16;

use crate::{io_err, Error, Result};

/// The particle file's name in a simulation directory.
pub const PARTICLES_FILE: &str = "particles.lqp";

/// File magic.
pub const MAGIC: [u8; 4] = *b"LQPF";
/// Format version written by this code.
pub const VERSION: u32 = 1;
const HEADER: u64 = 32;

/// One frame of particles.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Frame {
    /// Positions (m), world frame.
    pub positions: Vec<Vec3>,
    /// Velocities (m/s); empty if the file has none.
    pub velocities: Vec<Vec3>,
}

fn frame_bytes(n: u32, velocities: bool) -> u64 {
    24 + n as u64 * if velocities { 12 } else { 6 }
}

/// Writes `particles.lqp` frame by frame.
pub struct FramesWriter {
    path: PathBuf,
    out: BufWriter<File>,
    particles: u32,
    frames: u32,
    velocities: bool,
}

impl FramesWriter {
    /// Creates the file at `path` for `particles` particles at `fps` frames per second.
    pub fn create(path: &Path, particles: usize, fps: f32, velocities: bool) -> Result<Self> {
        let file = File::create(path).map_err(io_err(path))?;
        let mut out = BufWriter::with_capacity(1 << 20, file);
        let particles = u32::try_from(particles).map_err(|_| Error::Format {
            path: path.to_path_buf(),
            what: format!("{particles} particles is more than the format holds"),
        })?;
        let mut h = Vec::with_capacity(HEADER as usize);
        h.extend_from_slice(&MAGIC);
        h.extend_from_slice(&VERSION.to_le_bytes());
        h.extend_from_slice(&particles.to_le_bytes());
        h.extend_from_slice(&0u32.to_le_bytes());
        h.extend_from_slice(&fps.to_le_bytes());
        h.extend_from_slice(&(velocities as u32).to_le_bytes());
        h.extend_from_slice(&[0u8; 8]);
        out.write_all(&h).map_err(io_err(path))?;
        Ok(FramesWriter {
            path: path.to_path_buf(),
            out,
            particles,
            frames: 0,
            velocities,
        })
    }

    /// Appends one frame.
    pub fn write_frame(&mut self, positions: &[Vec3], velocities: &[Vec3]) -> Result<()> {
        let n = self.particles as usize;
        if positions.len() != n || (self.velocities && velocities.len() != n) {
            return Err(Error::Format {
                path: self.path.clone(),
                what: format!("frame has {} particles, file has {n}", positions.len()),
            });
        }
        let mut lo = Vec3::splat(f32::INFINITY);
        let mut hi = Vec3::splat(f32::NEG_INFINITY);
        for p in positions {
            lo = lo.min(*p);
            hi = hi.max(*p);
        }
        if n == 0 {
            lo = Vec3::ZERO;
            hi = Vec3::ZERO;
        }
        let ext = hi - lo;
        let scale = Vec3::select(ext.cmpgt(Vec3::ZERO), 65535.0 / ext, Vec3::ZERO);
        let mut buf = Vec::with_capacity(frame_bytes(self.particles, self.velocities) as usize);
        for v in [lo, hi] {
            for c in v.to_array() {
                buf.extend_from_slice(&c.to_le_bytes());
            }
        }
        for p in positions {
            let q = ((*p - lo) * scale)
                .round()
                .clamp(Vec3::ZERO, Vec3::splat(65535.0));
            for c in q.to_array() {
                buf.extend_from_slice(&(c as u16).to_le_bytes());
            }
        }
        if self.velocities {
            for v in velocities {
                for c in v.to_array() {
                    buf.extend_from_slice(&f16::from_f32(c).to_le_bytes());
                }
            }
        }
        self.out.write_all(&buf).map_err(io_err(&self.path))?;
        self.frames += 1;
        Ok(())
    }

    /// Writes the frame count into the header, flushes and syncs the file.
    pub fn finish(self) -> Result<()> {
        let path = self.path;
        let mut file = self.out.into_inner().map_err(|e| Error::Io {
            path: path.clone(),
            source: e.into_error(),
        })?;
        file.seek(SeekFrom::Start(12)).map_err(io_err(&path))?;
        file.write_all(&self.frames.to_le_bytes())
            .map_err(io_err(&path))?;
        file.sync_all().map_err(io_err(&path))?;
        Ok(())
    }
}

/// Reads `particles.lqp` with random access to frames.
pub struct FramesReader {
    path: PathBuf,
    file: File,
    particles: u32,
    frames: u32,
    fps: f32,
    velocities: bool,
}

impl FramesReader {
    /// Opens a particle file (or a simulation directory holding `particles.lqp`).
    pub fn open(path: &Path) -> Result<Self> {
        let path = if path.is_dir() {
            path.join(PARTICLES_FILE)
        } else {
            path.to_path_buf()
        };
        let mut file = File::open(&path).map_err(io_err(&path))?;
        let mut h = [0u8; HEADER as usize];
        let bad = |what: String| Error::Format {
            path: path.clone(),
            what,
        };
        file.read_exact(&mut h)
            .map_err(|_| bad("too short for a header".into()))?;
        if h[0..4] != MAGIC {
            return Err(bad("not a liquids particle file (bad magic)".into()));
        }
        let u = |k: usize| u32::from_le_bytes([h[k], h[k + 1], h[k + 2], h[k + 3]]);
        if u(4) != VERSION {
            return Err(bad(format!(
                "format version {} (this code reads {VERSION})",
                u(4)
            )));
        }
        let (particles, frames, velocities) = (u(8), u(12), u(20) & 1 == 1);
        let fps = f32::from_le_bytes([h[16], h[17], h[18], h[19]]);
        let want = HEADER + frames as u64 * frame_bytes(particles, velocities);
        let have = file.metadata().map_err(io_err(&path))?.len();
        if have != want {
            return Err(bad(format!(
                "{have} bytes, header says {want} ({frames} frames of {particles} particles)"
            )));
        }
        Ok(FramesReader {
            path,
            file,
            particles,
            frames,
            fps,
            velocities,
        })
    }

    /// Number of frames.
    pub fn len(&self) -> usize {
        self.frames as usize
    }

    /// Whether the file holds no frames.
    pub fn is_empty(&self) -> bool {
        self.frames == 0
    }

    /// Particles per frame.
    pub fn particles(&self) -> usize {
        self.particles as usize
    }

    /// Frame rate (frames/s).
    pub fn fps(&self) -> f32 {
        self.fps
    }

    /// Reads frame `k`.
    pub fn frame(&mut self, k: usize) -> Result<Frame> {
        if k >= self.len() {
            return Err(Error::Format {
                path: self.path.clone(),
                what: format!("frame {k} asked, file has {}", self.frames),
            });
        }
        let size = frame_bytes(self.particles, self.velocities);
        self.file
            .seek(SeekFrom::Start(HEADER + k as u64 * size))
            .map_err(io_err(&self.path))?;
        let mut buf = vec![0u8; size as usize];
        self.file.read_exact(&mut buf).map_err(io_err(&self.path))?;
        let f = |k: usize| f32::from_le_bytes([buf[k], buf[k + 1], buf[k + 2], buf[k + 3]]);
        let lo = Vec3::new(f(0), f(4), f(8));
        let hi = Vec3::new(f(12), f(16), f(20));
        let step = (hi - lo) / 65535.0;
        let n = self.particles as usize;
        let q = |k: usize| u16::from_le_bytes([buf[k], buf[k + 1]]);
        let positions = (0..n)
            .map(|i| {
                let b = 24 + 6 * i;
                lo + Vec3::new(q(b) as f32, q(b + 2) as f32, q(b + 4) as f32) * step
            })
            .collect();
        let velocities = if self.velocities {
            let base = 24 + 6 * n;
            let hf = |k: usize| f16::from_le_bytes([buf[k], buf[k + 1]]).to_f32();
            (0..n)
                .map(|i| Vec3::new(hf(base + 6 * i), hf(base + 6 * i + 2), hf(base + 6 * i + 4)))
                .collect()
        } else {
            Vec::new()
        };
        Ok(Frame {
            positions,
            velocities,
        })
    }
}

/// Writes one frame as a binary little-endian PLY point cloud (`x y z` and, if present,
/// `vx vy vz`, float32), readable by ParaView, Blender, MeshLab and CloudCompare.
pub fn write_ply(path: &Path, frame: &Frame) -> Result<()> {
    let file = File::create(path).map_err(io_err(path))?;
    let mut out = BufWriter::new(file);
    let vel = !frame.velocities.is_empty();
    let mut head = format!(
        "ply\nformat binary_little_endian 1.0\ncomment liquids particle frame, metres\nelement vertex {}\nproperty float x\nproperty float y\nproperty float z\n",
        frame.positions.len()
    );
    if vel {
        head.push_str("property float vx\nproperty float vy\nproperty float vz\n");
    }
    head.push_str("end_header\n");
    let mut buf = head.into_bytes();
    for (i, p) in frame.positions.iter().enumerate() {
        for c in p.to_array() {
            buf.extend_from_slice(&c.to_le_bytes());
        }
        if vel {
            for c in frame.velocities[i].to_array() {
                buf.extend_from_slice(&c.to_le_bytes());
            }
        }
    }
    out.write_all(&buf).map_err(io_err(path))?;
    out.flush().map_err(io_err(path))?;
    Ok(())
}

/// Reads a PLY point cloud: the `vertex` element's `x y z` and, when all three are there,
/// `vx vy vz` (other properties are skipped), in `ascii 1.0` or `binary_little_endian 1.0`,
/// each property a float, double, char, uchar, short, ushort, int or uint, as written by
/// [`write_ply`], SPlisHSPlasH, Houdini or ParaView. The `vertex` element must come first.
///
/// Hand-written: the PLY crates parse a file into maps of dynamic values per vertex, which
/// for the 10^4 particles of a frame costs more than the frame's simulation import should;
/// this reads the one element a point cloud has, straight into positions.
pub fn read_ply(path: &Path) -> Result<Frame> {
    let bytes = std::fs::read(path).map_err(io_err(path))?;
    let bad = |what: String| Error::Format {
        path: path.to_path_buf(),
        what,
    };
    // The header ends at "end_header" and its line break (LF, or CRLF from some writers).
    let (end, body_start) = bytes
        .windows(12)
        .position(|w| w == b"end_header\r\n")
        .map(|e| (e, e + 12))
        .or_else(|| {
            bytes
                .windows(11)
                .position(|w| w == b"end_header\n")
                .map(|e| (e, e + 11))
        })
        .ok_or_else(|| bad("not a PLY file: no end_header".into()))?;
    let header =
        std::str::from_utf8(&bytes[..end]).map_err(|_| bad("header is not text".into()))?;
    let mut lines = header.lines();
    if lines.next().map(str::trim) != Some("ply") {
        return Err(bad("not a PLY file: no \"ply\" line".into()));
    }
    let (mut binary, mut count, mut props, mut in_vertex) = (None, None, Vec::new(), false);
    for line in lines {
        let w: Vec<&str> = line.split_whitespace().collect();
        match w.as_slice() {
            ["format", "ascii", _] => binary = Some(false),
            ["format", "binary_little_endian", _] => binary = Some(true),
            ["format", f, _] => return Err(bad(format!("PLY format {f} is not supported"))),
            ["element", "vertex", n] => {
                if count.is_some() || !props.is_empty() {
                    return Err(bad("more than one vertex element".into()));
                }
                count = Some(
                    n.parse::<usize>()
                        .map_err(|_| bad(format!("vertex count {n:?}")))?,
                );
                in_vertex = true;
            }
            ["element", ..] => {
                if count.is_none() {
                    return Err(bad("the vertex element must come first".into()));
                }
                in_vertex = false;
            }
            ["property", "list", ..] if in_vertex => {
                return Err(bad("list properties of vertices are not supported".into()))
            }
            ["property", ty, name] if in_vertex => {
                let size = match *ty {
                    "char" | "uchar" | "int8" | "uint8" => 1,
                    "short" | "ushort" | "int16" | "uint16" => 2,
                    "int" | "uint" | "float" | "int32" | "uint32" | "float32" => 4,
                    "double" | "float64" => 8,
                    _ => return Err(bad(format!("property type {ty} is not supported"))),
                };
                props.push((ty.to_string(), name.to_string(), size));
            }
            _ => {}
        }
    }
    let binary = binary.ok_or_else(|| bad("no format line".into()))?;
    let n = count.ok_or_else(|| bad("no vertex element".into()))?;
    let at = |name: &str| props.iter().position(|p| p.1 == name);
    let [Some(ix), Some(iy), Some(iz)] = [at("x"), at("y"), at("z")] else {
        return Err(bad("the vertices have no x, y and z".into()));
    };
    let vel = match [at("vx"), at("vy"), at("vz")] {
        [Some(a), Some(b), Some(c)] => Some([a, b, c]),
        _ => None,
    };
    let mut values = vec![0.0f64; props.len()];
    let body = &bytes[body_start..];
    let stride: usize = props.iter().map(|p| p.2).sum();
    // No more vertices than the body can hold (a corrupt count is refused below, by vertex).
    let room = n.min(body.len() / stride.max(1) + 1);
    let mut frame = Frame {
        positions: Vec::with_capacity(room),
        velocities: Vec::with_capacity(if vel.is_some() { room } else { 0 }),
    };
    let mut words = (!binary).then(|| {
        std::str::from_utf8(body)
            .map(|t| t.split_ascii_whitespace())
            .map_err(|_| bad("ASCII body is not text".into()))
    });
    for i in 0..n {
        if let Some(words) = &mut words {
            let words = words.as_mut().map_err(|e| bad(e.to_string()))?;
            for v in values.iter_mut() {
                let w = words
                    .next()
                    .ok_or_else(|| bad(format!("vertex {i} is cut short")))?;
                *v = w
                    .parse()
                    .map_err(|_| bad(format!("vertex {i}: {w:?} is not a number")))?;
            }
        } else {
            let rec = body.get(i * stride..(i + 1) * stride).ok_or_else(|| {
                bad(format!(
                    "{n} vertices announced, the file ends at vertex {i}"
                ))
            })?;
            let mut o = 0;
            for (v, (ty, _, size)) in values.iter_mut().zip(&props) {
                let b = &rec[o..o + size];
                *v = match ty.as_str() {
                    "char" | "int8" => b[0] as i8 as f64,
                    "uchar" | "uint8" => b[0] as f64,
                    "short" | "int16" => i16::from_le_bytes([b[0], b[1]]) as f64,
                    "ushort" | "uint16" => u16::from_le_bytes([b[0], b[1]]) as f64,
                    "int" | "int32" => i32::from_le_bytes([b[0], b[1], b[2], b[3]]) as f64,
                    "uint" | "uint32" => u32::from_le_bytes([b[0], b[1], b[2], b[3]]) as f64,
                    "float" | "float32" => f32::from_le_bytes([b[0], b[1], b[2], b[3]]) as f64,
                    _ => f64::from_le_bytes([b[0], b[1], b[2], b[3], b[4], b[5], b[6], b[7]]),
                };
                o += size;
            }
        }
        let v3 =
            |[a, b, c]: [usize; 3]| Vec3::new(values[a] as f32, values[b] as f32, values[c] as f32);
        let p = v3([ix, iy, iz]);
        if !p.is_finite() {
            return Err(bad(format!("vertex {i} is not finite")));
        }
        frame.positions.push(p);
        if let Some(ids) = vel {
            frame.velocities.push(v3(ids));
        }
    }
    Ok(frame)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_ply_point_cloud_reads_back_in_binary_and_in_ascii() {
        let dir = tempfile::tempdir().unwrap();
        let f = Frame {
            positions: vec![Vec3::new(0.1, -0.2, 0.3), Vec3::new(1.0, 2.0, 3.0)],
            velocities: vec![Vec3::new(0.0, 0.5, -1.0), Vec3::ZERO],
        };
        let bin = dir.path().join("a.ply");
        write_ply(&bin, &f).unwrap();
        assert_eq!(read_ply(&bin).unwrap(), f);
        let ascii = dir.path().join("b.ply");
        std::fs::write(
            &ascii,
            "ply\nformat ascii 1.0\nelement vertex 2\nproperty double z\nproperty float x\nproperty uchar id\nproperty float y\nelement face 0\nproperty list uchar int vertex_indices\nend_header\n3 1 7 2\n-1.5 0.25 8 0\n",
        )
        .unwrap();
        let crlf = dir.path().join("crlf.ply");
        std::fs::write(
            &crlf,
            "ply\r\nformat ascii 1.0\r\nelement vertex 1\r\nproperty float x\r\nproperty float y\r\nproperty float z\r\nend_header\r\n1 2 3\r\n",
        )
        .unwrap();
        assert_eq!(
            read_ply(&crlf).unwrap().positions,
            vec![Vec3::new(1.0, 2.0, 3.0)]
        );
        let g = read_ply(&ascii).unwrap();
        assert_eq!(
            g.positions,
            vec![Vec3::new(1.0, 2.0, 3.0), Vec3::new(0.25, 0.0, -1.5)]
        );
        assert!(g.velocities.is_empty());
    }

    #[test]
    fn a_ply_that_is_cut_short_or_has_no_positions_is_refused_by_name() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("c.ply");
        let f = Frame {
            positions: vec![Vec3::ONE; 3],
            velocities: vec![],
        };
        write_ply(&p, &f).unwrap();
        let bytes = std::fs::read(&p).unwrap();
        std::fs::write(&p, &bytes[..bytes.len() - 4]).unwrap();
        let e = read_ply(&p).unwrap_err().to_string();
        assert!(e.contains("c.ply") && e.contains("ends at vertex 2"), "{e}");
        std::fs::write(
            &p,
            "ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nend_header\n1\n",
        )
        .unwrap();
        let e = read_ply(&p).unwrap_err().to_string();
        assert!(e.contains("no x, y and z"), "{e}");
        // A count far beyond the file is refused, not allocated.
        let mut huge = b"ply\nformat binary_little_endian 1.0\nelement vertex 4000000000\nproperty float x\nproperty float y\nproperty float z\nend_header\n".to_vec();
        huge.extend_from_slice(&[0u8; 24]);
        std::fs::write(&p, huge).unwrap();
        let e = read_ply(&p).unwrap_err().to_string();
        assert!(e.contains("ends at vertex 2"), "{e}");
    }

    #[test]
    fn frames_round_trip_within_quantisation() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("particles.lqp");
        let pos: Vec<Vec3> = (0..100)
            .map(|i| Vec3::new(i as f32 * 0.003, 0.1, -(i as f32) * 0.001))
            .collect();
        let vel: Vec<Vec3> = (0..100)
            .map(|i| Vec3::new(0.5, -(i as f32) * 0.01, 0.0))
            .collect();
        let mut w = FramesWriter::create(&path, 100, 30.0, true).unwrap();
        w.write_frame(&pos, &vel).unwrap();
        w.write_frame(&vel, &pos).unwrap();
        w.finish().unwrap();
        let mut r = FramesReader::open(dir.path()).unwrap();
        assert_eq!((r.len(), r.particles(), r.fps()), (2, 100, 30.0));
        let f = r.frame(0).unwrap();
        for (a, b) in f.positions.iter().zip(&pos) {
            assert!((*a - *b).abs().max_element() <= 0.3 / 131070.0 + 1e-7);
        }
        for (a, b) in f.velocities.iter().zip(&vel) {
            assert!((*a - *b).length() < 1e-3);
        }
        assert!(r.frame(2).is_err());
    }

    #[test]
    fn truncated_file_is_refused() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("particles.lqp");
        let mut w = FramesWriter::create(&path, 3, 30.0, false).unwrap();
        w.write_frame(&[Vec3::ZERO; 3], &[]).unwrap();
        w.finish().unwrap();
        let len = std::fs::metadata(&path).unwrap().len();
        let f = std::fs::OpenOptions::new().write(true).open(&path).unwrap();
        f.set_len(len - 1).unwrap();
        let e = FramesReader::open(&path).err().unwrap().to_string();
        assert!(e.contains("bytes"), "{e}");
    }

    #[test]
    fn ply_has_header_and_payload() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("f.ply");
        let f = Frame {
            positions: vec![Vec3::ONE; 4],
            velocities: vec![Vec3::ZERO; 4],
        };
        write_ply(&path, &f).unwrap();
        let bytes = std::fs::read(&path).unwrap();
        let text = String::from_utf8_lossy(&bytes);
        let end = text.find("end_header\n").unwrap() + 11;
        assert!(text.contains("element vertex 4"));
        assert_eq!(bytes.len() - end, 4 * 24);
    }
}
