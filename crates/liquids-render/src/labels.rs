//! The label image convention, `labels/NNNNNN.png`, and what is asked of it ([`Target`]).
//!
//! 8-bit RGBA per pixel: R the cup, G the bowl, B the liquid (255 where that object alone
//! covers the pixel centre, else 0); A the visible object there: 0 background or table, 85 the
//! cup, 170 the bowl, 255 the liquid. The renderer encodes it ([`Label::encode`]), the thermal
//! import writes it for real recordings, and every reader (datasets, scoring, verification,
//! prediction overlays) decodes it here ([`Label::decode`], [`mask`], [`visible_class`]).

use serde::{Deserialize, Serialize};

/// Alpha where nothing labelled (background, table) is visible.
pub const ALPHA_NONE: u8 = 0;
/// Alpha where the cup is visible.
pub const ALPHA_CUP: u8 = 85;
/// Alpha where the bowl is visible.
pub const ALPHA_BOWL: u8 = 170;
/// Alpha where the liquid is visible.
pub const ALPHA_LIQUID: u8 = 255;

/// The convention in words, for error messages.
pub const CONVENTION: &str = "R, G, B in {0, 255}, A in {0, 85, 170, 255}";

/// What liquid a network finds or a score counts, and from what.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Target {
    /// Visible liquid (A = 255), from RGB (E1, E2).
    Detection,
    /// All liquid, visible or hidden (B = 255), from the segmented visible-object map (E3).
    Tracking,
    /// All liquid (B = 255), from RGB (E4).
    Both,
}

impl Target {
    /// All three.
    pub const ALL: [Target; 3] = [Target::Detection, Target::Tracking, Target::Both];

    /// The truth it is scored against: visible liquid for detection, all liquid otherwise.
    pub fn truth(self) -> Target {
        match self {
            Target::Detection => Target::Detection,
            Target::Tracking | Target::Both => Target::Tracking,
        }
    }
}

liquids_scene::cli_names!(Target, "task", { Detection => "detection", Tracking => "tracking", Both => "both" });

/// The object visible at a pixel.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Visible {
    /// Background or table.
    Nothing,
    /// The cup.
    Cup,
    /// The bowl.
    Bowl,
    /// The liquid.
    Liquid,
}

impl Visible {
    /// Its class index in the segmented input (0 nothing, 1 cup, 2 bowl, 3 liquid).
    pub fn class(self) -> usize {
        self as usize
    }

    /// The object an alpha value names; `None` outside the convention.
    pub fn from_alpha(a: u8) -> Option<Visible> {
        match a {
            ALPHA_NONE => Some(Visible::Nothing),
            ALPHA_CUP => Some(Visible::Cup),
            ALPHA_BOWL => Some(Visible::Bowl),
            ALPHA_LIQUID => Some(Visible::Liquid),
            _ => None,
        }
    }

    fn alpha(self) -> u8 {
        match self {
            Visible::Nothing => ALPHA_NONE,
            Visible::Cup => ALPHA_CUP,
            Visible::Bowl => ALPHA_BOWL,
            Visible::Liquid => ALPHA_LIQUID,
        }
    }
}

/// One label pixel.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct Label {
    /// The cup covers the pixel centre (seen or not).
    pub cup: bool,
    /// The bowl covers it.
    pub bowl: bool,
    /// Liquid covers it.
    pub liquid: bool,
    /// What is seen there.
    pub visible: Visible,
}

impl Label {
    /// Its RGBA value.
    pub fn encode(self) -> [u8; 4] {
        let on = |b: bool| if b { 255 } else { 0 };
        [
            on(self.cup),
            on(self.bowl),
            on(self.liquid),
            self.visible.alpha(),
        ]
    }

    /// The label of an RGBA value; `None` when the value is outside the convention.
    pub fn decode(px: [u8; 4]) -> Option<Label> {
        let bit = |v: u8| match v {
            0 => Some(false),
            255 => Some(true),
            _ => None,
        };
        Some(Label {
            cup: bit(px[0])?,
            bowl: bit(px[1])?,
            liquid: bit(px[2])?,
            visible: Visible::from_alpha(px[3])?,
        })
    }

    /// Whether the visible object is also marked present in its own channel, as every label
    /// the renderer writes has it.
    pub fn is_consistent(self) -> bool {
        match self.visible {
            Visible::Nothing => true,
            Visible::Cup => self.cup,
            Visible::Bowl => self.bowl,
            Visible::Liquid => self.liquid,
        }
    }
}

/// Whether the pixel `px` is liquid for `target` (its [`Target::truth`]): A = 255 for
/// detection, B = 255 otherwise. Values are not checked (see [`Label::decode`]).
pub fn mask(px: [u8; 4], target: Target) -> bool {
    match target.truth() {
        Target::Detection => px[3] == ALPHA_LIQUID,
        _ => px[2] == 255,
    }
}

/// The visible object's class (0 nothing, 1 cup, 2 bowl, 3 liquid) of `px`; an alpha outside
/// the convention counts as nothing.
pub fn visible_class(px: [u8; 4]) -> usize {
    Visible::from_alpha(px[3]).map_or(0, Visible::class)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_label_round_trips_and_other_values_are_refused() {
        let mut valid = 0;
        for r in [0u8, 255] {
            for g in [0u8, 255] {
                for b in [0u8, 255] {
                    for a in [0u8, 85, 170, 255] {
                        let l = Label::decode([r, g, b, a]).unwrap();
                        assert_eq!(l.encode(), [r, g, b, a]);
                        valid += 1;
                    }
                }
            }
        }
        assert_eq!(valid, 32);
        for bad in [[1, 0, 0, 0], [0, 128, 0, 0], [0, 0, 254, 0], [0, 0, 0, 86]] {
            assert_eq!(Label::decode(bad), None, "{bad:?}");
        }
        let hidden = [0, 255, 255, ALPHA_BOWL];
        assert!(!mask(hidden, Target::Detection));
        assert!(mask(hidden, Target::Tracking) && mask(hidden, Target::Both));
        assert_eq!(visible_class(hidden), 2);
        assert!(Label::decode(hidden).unwrap().is_consistent());
        assert!(!Label::decode([0, 0, 0, ALPHA_CUP]).unwrap().is_consistent());
        assert_eq!("both".parse::<Target>().unwrap(), Target::Both);
        assert_eq!(Target::Both.truth(), Target::Tracking);
    }
}
