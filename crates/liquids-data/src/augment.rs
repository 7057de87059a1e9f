//! Label-preserving augmentation of training items: a left-right mirror, a colour jitter and
//! a sensor's blur and noise, drawn once per item and applied alike to each of its frames (a
//! window or an unroll keeps one camera, one lighting and one sensor; the noise itself is new
//! in every frame, as a camera's is), so that a network sees each training frame under more
//! than one appearance. The draw depends on a seed and the item's position in the run only, so a
//! run is the same whatever the thread count, and a resumed run draws what it would have.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::plan::derive_seed;
use crate::{Error, Result, Sample};

/// What augmentation a training run applies (both off by default: the paper's training).
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Augment {
    /// Mirror the item left-right with probability 1/2: input and target together. Pouring
    /// scenes are as likely seen from either side, and a mirrored frame is a frame the
    /// renderer could have made.
    #[serde(default)]
    pub flip: bool,
    /// Colour jitter strength `j` (unitless, 0 off, at most 0.5): each colour channel is
    /// scaled by a factor uniform in `[1 - j, 1 + j]` and shifted by one offset uniform in
    /// `[-j/2, j/2]` shared by the three, then clamped to `[0, 1]`: other lights, exposures
    /// and white balances. RGB inputs only; the segmented map of tracking is never jittered.
    #[serde(default)]
    pub colour: f32,
    /// Sensor blur: the largest standard deviation (pixels) of a Gaussian blur whose sigma is
    /// drawn uniform in `[0, blur]` per item (0 off, at most [`MAX_BLUR`]): defocus, motion and
    /// a lens softer than our pinhole. RGB inputs only.
    #[serde(default, skip_serializing_if = "is_zero")]
    pub blur: f32,
    /// Sensor noise: the largest standard deviation (in units of the 0..1 intensity) of
    /// additive Gaussian noise whose level is drawn uniform in `[0, noise]` per item and whose
    /// values are drawn per pixel, channel and frame (0 off, at most [`MAX_NOISE`]): a camera's
    /// read and shot noise, a path tracer's. Applied after the blur, then clamped to `[0, 1]`.
    /// RGB inputs only.
    ///
    /// No preset uses `blur` or `noise`: on the cross-engine benchmark they did not pay (on top
    /// of the mirror and the colour jitter, in-domain F1 fell and the foreign cells tied;
    /// BENCHMARKS.md, "Cross-engine transfer", and `docs/results/cross-engine/ab-sensor/`).
    /// They stay as the sensor factor of that benchmark's randomisation A/Bs.
    #[serde(default, skip_serializing_if = "is_zero")]
    pub noise: f32,
}

fn is_zero(v: &f32) -> bool {
    *v == 0.0
}

/// The most blur [`Augment::validate`] allows (pixels).
pub const MAX_BLUR: f32 = 3.0;
/// The most noise [`Augment::validate`] allows (intensity units).
pub const MAX_NOISE: f32 = 0.2;

/// The most colour jitter [`Augment::validate`] allows.
pub const MAX_COLOUR_JITTER: f32 = 0.5;

/// One item's draw.
#[derive(Clone, Copy, Debug, PartialEq)]
struct Draw {
    flip: bool,
    gain: [f32; 3],
    offset: f32,
    /// Gaussian blur sigma (pixels).
    sigma: f32,
    /// Noise standard deviation.
    noise: f32,
    /// Seed of the item's noise values.
    noise_seed: u64,
}

impl Augment {
    /// True when it changes nothing.
    pub fn is_off(&self) -> bool {
        !self.flip && self.colour == 0.0 && self.blur == 0.0 && self.noise == 0.0
    }

    /// Checks the values, naming the field.
    pub fn validate(&self) -> Result<()> {
        if !(self.colour.is_finite() && (0.0..=MAX_COLOUR_JITTER).contains(&self.colour)) {
            return Err(Error::BadValue {
                name: "augment.colour",
                value: self.colour.to_string(),
                why: format!("must be in [0, {MAX_COLOUR_JITTER}]"),
            });
        }
        crate::check_ranges(&[
            ("augment.blur", self.blur, MAX_BLUR),
            ("augment.noise", self.noise, MAX_NOISE),
        ])
    }

    fn draw(&self, seed: u64, position: u64) -> Draw {
        // A stream of its own, apart from the crops' and the data order's.
        let mut rng = ChaCha8Rng::seed_from_u64(derive_seed(seed ^ 0x6175_676d_656e_74, position));
        let flip = rng.random_bool(0.5) && self.flip;
        let j = self.colour;
        let mut gain = [1.0f32; 3];
        for g in &mut gain {
            *g = 1.0 + j * (2.0 * rng.random::<f32>() - 1.0);
        }
        let offset = 0.5 * j * (2.0 * rng.random::<f32>() - 1.0);
        // Drawn after the colour's, so a run without blur and noise draws as before.
        let (mut sigma, mut noise, mut noise_seed) = (0.0, 0.0, 0);
        if self.blur > 0.0 || self.noise > 0.0 {
            sigma = self.blur * rng.random::<f32>();
            noise = self.noise * rng.random::<f32>();
            noise_seed = rng.random();
        }
        Draw {
            flip,
            gain,
            offset,
            sigma,
            noise,
            noise_seed,
        }
    }

    /// Augments the frames of the item at `position` (the count of items the run consumed
    /// before it) of a run seeded `seed`, in place.
    pub fn apply(&self, frames: &mut [Sample], seed: u64, position: u64) {
        if self.is_off() {
            return;
        }
        let d = self.draw(seed, position);
        let mut noise = ChaCha8Rng::seed_from_u64(d.noise_seed);
        for s in frames {
            let (w, h) = (s.width as usize, s.height as usize);
            if d.flip {
                for row in s.target.chunks_exact_mut(w) {
                    row.reverse();
                }
                for row in s.input.chunks_exact_mut(w) {
                    row.reverse();
                }
            }
            if self.colour > 0.0 && s.channels == 3 {
                for (c, plane) in s.input.chunks_exact_mut(w * h).enumerate() {
                    for v in plane {
                        *v = (*v * d.gain[c] + d.offset).clamp(0.0, 1.0);
                    }
                }
            }
            if s.channels == 3 && d.sigma > 0.0 {
                for plane in s.input.chunks_exact_mut(w * h) {
                    gaussian_blur(plane, w, h, d.sigma);
                }
            }
            if s.channels == 3 && d.noise > 0.0 {
                for v in s.input.iter_mut() {
                    *v = (*v + d.noise * standard_normal(&mut noise)).clamp(0.0, 1.0);
                }
            }
        }
    }
}

/// A standard normal draw (Box-Muller; one of the pair is used, so each value costs two
/// uniform draws and the stream's use is simple to reproduce).
fn standard_normal(rng: &mut ChaCha8Rng) -> f32 {
    let u1 = 1.0 - rng.random::<f32>(); // (0, 1]
    let u2 = rng.random::<f32>();
    (-2.0 * u1.ln()).sqrt() * (std::f32::consts::TAU * u2).cos()
}

/// Blurs a `w x h` plane in place by a Gaussian of `sigma` pixels (separable, truncated at
/// 3 sigma, edges clamped).
fn gaussian_blur(plane: &mut [f32], w: usize, h: usize, sigma: f32) {
    let r = (3.0 * sigma).ceil() as isize;
    let mut k: Vec<f32> = (-r..=r)
        .map(|i| (-(i * i) as f32 / (2.0 * sigma * sigma)).exp())
        .collect();
    let sum: f32 = k.iter().sum();
    k.iter_mut().for_each(|x| *x /= sum);
    let mut tmp = vec![0.0f32; w * h];
    let clamp = |v: isize, n: usize| v.clamp(0, n as isize - 1) as usize;
    for y in 0..h {
        for x in 0..w {
            tmp[y * w + x] = k
                .iter()
                .enumerate()
                .map(|(j, kj)| kj * plane[y * w + clamp(x as isize + j as isize - r, w)])
                .sum();
        }
    }
    for y in 0..h {
        for x in 0..w {
            plane[y * w + x] = k
                .iter()
                .enumerate()
                .map(|(j, kj)| kj * tmp[clamp(y as isize + j as isize - r, h) * w + x])
                .sum();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample(channels: usize) -> Sample {
        let (w, h) = (4u32, 2u32);
        let n = (w * h) as usize;
        Sample {
            width: w,
            height: h,
            channels,
            input: (0..channels * n).map(|i| (i % 10) as f32 / 10.0).collect(),
            target: (0..n).map(|i| (i % 4 == 0) as u8).collect(),
        }
    }

    #[test]
    fn off_changes_nothing_and_a_flip_mirrors_input_and_target_together() {
        let s = sample(3);
        let mut a = vec![s.clone()];
        Augment::default().apply(&mut a, 7, 3);
        assert_eq!(a[0], s);
        let flip = Augment {
            flip: true,
            ..Augment::default()
        };
        // Half the positions flip, and a flipped frame is the mirror, row by row.
        let mut flipped = 0;
        for p in 0..200 {
            let mut v = vec![s.clone()];
            flip.apply(&mut v, 7, p);
            if v[0] != s {
                flipped += 1;
                assert_eq!(v[0].target[..4], [0, 0, 0, 1]);
                assert_eq!(v[0].input[..4], [0.3, 0.2, 0.1, 0.0]);
                // Twice is the original.
                flip.apply(&mut v, 7, p);
                assert_eq!(v[0], s);
            }
        }
        assert!((70..130).contains(&flipped), "{flipped} of 200 flipped");
    }

    #[test]
    fn colour_jitter_keeps_the_range_and_labels_and_skips_the_segmented_map() {
        let aug = Augment {
            colour: 0.3,
            ..Augment::default()
        };
        let v = changes_colour_frames_only(&aug);
        // One draw for every frame of the item; the same draw again for the same position.
        assert_eq!(v[0], v[1]);
        let mut again = vec![sample(3)];
        aug.apply(&mut again, 1, 5);
        assert_eq!(again[0], v[0]);
    }

    /// A two-frame colour item augmented by `aug` at position 5 of seed 1, after checking
    /// that it changed within the range and kept its labels, and that a segmented map is
    /// left as it was.
    fn changes_colour_frames_only(aug: &Augment) -> Vec<Sample> {
        let s = sample(3);
        let mut v = vec![s.clone(), s.clone()];
        aug.apply(&mut v, 1, 5);
        assert_ne!(v[0].input, s.input);
        assert!(v[0].input.iter().all(|x| (0.0..=1.0).contains(x)));
        assert_eq!(v[0].target, s.target);
        let seg = sample(4);
        let mut m = vec![seg.clone()];
        aug.apply(&mut m, 1, 5);
        assert_eq!(m[0], seg);
        v
    }

    #[test]
    fn out_of_range_jitter_is_refused_by_name() {
        for bad in [-0.1, 0.6, f32::NAN] {
            let e = Augment {
                colour: bad,
                ..Augment::default()
            }
            .validate()
            .unwrap_err();
            assert!(e.to_string().contains("augment.colour"), "{e}");
        }
        for (blur, noise, name) in [(3.5, 0.0, "augment.blur"), (0.0, -0.01, "augment.noise")] {
            let e = Augment {
                blur,
                noise,
                ..Augment::default()
            }
            .validate()
            .unwrap_err();
            assert!(e.to_string().contains(name), "{e}");
        }
    }

    #[test]
    fn sensor_blur_and_noise_change_only_colour_frames_and_are_drawn_from_the_position() {
        let aug = Augment {
            blur: 1.5,
            noise: 0.05,
            ..Augment::default()
        };
        let v = changes_colour_frames_only(&aug);
        // The noise is new in each frame of an item; the whole item repeats for its position.
        assert_ne!(v[0].input, v[1].input);
        let mut again = vec![sample(3), sample(3)];
        aug.apply(&mut again, 1, 5);
        assert_eq!(again, v);
        // A run without blur and noise draws nothing more than its flip and colours (the
        // sensor's draws come after them in the stream) and writes its config as before.
        let old = Augment {
            flip: true,
            colour: 0.2,
            ..Augment::default()
        };
        assert_eq!(old.draw(3, 9).noise_seed, 0);
        assert_eq!(
            serde_json::to_string(&old).unwrap(),
            r#"{"flip":true,"colour":0.2}"#
        );
    }

    #[test]
    fn the_blur_keeps_a_flat_image_flat_and_spreads_a_point_by_its_sigma() {
        let (w, h) = (21, 21);
        let mut flat = vec![0.4f32; w * h];
        gaussian_blur(&mut flat, w, h, 2.0);
        assert!(flat.iter().all(|v| (v - 0.4).abs() < 1e-5));
        let mut point = vec![0.0f32; w * h];
        point[10 * w + 10] = 1.0;
        gaussian_blur(&mut point, w, h, 2.0);
        let total: f32 = point.iter().sum();
        assert!((total - 1.0).abs() < 1e-4);
        // The variance along x of the spread point is sigma^2 (truncation at 3 sigma aside).
        let var: f32 = (0..w * h)
            .map(|i| point[i] * ((i % w) as f32 - 10.0).powi(2))
            .sum();
        assert!((var - 4.0).abs() < 0.1, "{var}");
        // A standard normal's moments.
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let xs: Vec<f32> = (0..20000).map(|_| standard_normal(&mut rng)).collect();
        let mean = xs.iter().sum::<f32>() / xs.len() as f32;
        let var = xs.iter().map(|x| (x - mean).powi(2)).sum::<f32>() / xs.len() as f32;
        assert!(
            mean.abs() < 0.03 && (var - 1.0).abs() < 0.04,
            "{mean} {var}"
        );
    }
}
