//! Label-preserving augmentation of training items: a left-right mirror and a colour jitter,
//! drawn once per item and applied alike to each of its frames (a window or an unroll keeps
//! one camera and one lighting), so that a network sees each training frame under more than
//! one appearance. The draw depends on a seed and the item's position in the run only, so a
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
}

/// The most colour jitter [`Augment::validate`] allows.
pub const MAX_COLOUR_JITTER: f32 = 0.5;

/// One item's draw.
#[derive(Clone, Copy, Debug, PartialEq)]
struct Draw {
    flip: bool,
    gain: [f32; 3],
    offset: f32,
}

impl Augment {
    /// True when it changes nothing.
    pub fn is_off(&self) -> bool {
        !self.flip && self.colour == 0.0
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
        Ok(())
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
        Draw { flip, gain, offset }
    }

    /// Augments the frames of the item at `position` (the count of items the run consumed
    /// before it) of a run seeded `seed`, in place.
    pub fn apply(&self, frames: &mut [Sample], seed: u64, position: u64) {
        if self.is_off() {
            return;
        }
        let d = self.draw(seed, position);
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
            colour: 0.0,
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
            flip: false,
            colour: 0.3,
        };
        let s = sample(3);
        let mut v = vec![s.clone(), s.clone()];
        aug.apply(&mut v, 1, 5);
        assert_ne!(v[0].input, s.input);
        assert!(v[0].input.iter().all(|x| (0.0..=1.0).contains(x)));
        assert_eq!(v[0].target, s.target);
        // One draw for every frame of the item; the same draw again for the same position.
        assert_eq!(v[0], v[1]);
        let mut again = vec![s.clone()];
        aug.apply(&mut again, 1, 5);
        assert_eq!(again[0], v[0]);
        let seg = sample(4);
        let mut m = vec![seg.clone()];
        aug.apply(&mut m, 1, 5);
        assert_eq!(m[0], seg);
    }

    #[test]
    fn out_of_range_jitter_is_refused_by_name() {
        for bad in [-0.1, 0.6, f32::NAN] {
            let e = Augment {
                flip: false,
                colour: bad,
            }
            .validate()
            .unwrap_err();
            assert!(e.to_string().contains("augment.colour"), "{e}");
        }
    }
}
