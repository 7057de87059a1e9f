//! Procedural surface textures: 7 for the source ("cup") and 7 for the target ("bowl"), and the
//! table's wood. Textures are solid (functions of the point in the object's own frame, metres),
//! so they have no seams and move with the container.

use glam::Vec3;
use serde::{Deserialize, Serialize};

/// What a texture gives a surface point.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Surface {
    /// Diffuse albedo (linear, 0..1).
    pub albedo: Vec3,
    /// Strength of the glossy highlight (0..1).
    pub specular: f32,
    /// Blinn-Phong exponent of the highlight.
    pub shininess: f32,
}

/// The patterns textures are made of.
#[derive(Clone, Copy, Debug, PartialEq)]
enum Pattern {
    /// One colour with a faint glaze mottling.
    Plain(Vec3),
    /// Horizontal bands `period` metres apart.
    Bands(Vec3, Vec3, f32),
    /// Checker of `sectors` around the axis and `period` metres along it.
    Checker(Vec3, Vec3, u32, f32),
    /// Dots of colour b on a, `period` metres apart.
    Dots(Vec3, Vec3, f32),
    /// Marble veins of b in a.
    Marble(Vec3, Vec3),
    /// Wood grain: rings about the x axis.
    Wood(Vec3, Vec3),
    /// Spiral stripes, `turns` around per metre of height.
    Spiral(Vec3, Vec3, u32, f32),
    /// Speckled stoneware: dots of b, dense and small.
    Speckle(Vec3, Vec3),
    /// A flat checkerboard in the x-y plane: squares of side `square` metres, `a` where
    /// `floor(x / square) + floor(y / square)` is even (the square at the origin), else `b`.
    Board(Vec3, Vec3, f32),
}

/// A named procedural texture.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Texture {
    /// Name (for meta.json and the command line).
    pub name: &'static str,
    pattern: Pattern,
    specular: f32,
    shininess: f32,
}

const fn rgb(r: f32, g: f32, b: f32) -> Vec3 {
    Vec3::new(r, g, b)
}

const fn tex(name: &'static str, pattern: Pattern, specular: f32, shininess: f32) -> Texture {
    Texture {
        name,
        pattern,
        specular,
        shininess,
    }
}

/// The 7 source-container textures, `--cup-texture 0..6`.
pub const CUP_TEXTURES: [Texture; 7] = [
    tex(
        "white-ceramic",
        Pattern::Plain(rgb(0.92, 0.91, 0.88)),
        0.5,
        80.0,
    ),
    tex(
        "red-glaze",
        Pattern::Plain(rgb(0.70, 0.08, 0.07)),
        0.6,
        120.0,
    ),
    tex(
        "blue-bands",
        Pattern::Bands(rgb(0.10, 0.22, 0.62), rgb(0.93, 0.93, 0.95), 0.012),
        0.5,
        80.0,
    ),
    tex(
        "checker",
        Pattern::Checker(rgb(0.08, 0.08, 0.08), rgb(0.95, 0.80, 0.10), 12, 0.015),
        0.4,
        60.0,
    ),
    tex(
        "polka-dots",
        Pattern::Dots(rgb(0.15, 0.55, 0.25), rgb(0.97, 0.97, 0.92), 0.012),
        0.4,
        60.0,
    ),
    tex(
        "marble",
        Pattern::Marble(rgb(0.85, 0.85, 0.83), rgb(0.25, 0.27, 0.30)),
        0.7,
        150.0,
    ),
    tex(
        "wood",
        Pattern::Wood(rgb(0.55, 0.35, 0.18), rgb(0.35, 0.20, 0.09)),
        0.15,
        20.0,
    ),
];

/// The 7 target-container textures, `--bowl-texture 0..6`.
pub const BOWL_TEXTURES: [Texture; 7] = [
    tex("cream", Pattern::Plain(rgb(0.93, 0.88, 0.74)), 0.5, 80.0),
    tex("navy", Pattern::Plain(rgb(0.07, 0.10, 0.30)), 0.6, 120.0),
    tex(
        "green-bands",
        Pattern::Bands(rgb(0.20, 0.50, 0.20), rgb(0.90, 0.92, 0.80), 0.02),
        0.4,
        60.0,
    ),
    tex(
        "orange-checker",
        Pattern::Checker(rgb(0.95, 0.45, 0.05), rgb(0.98, 0.96, 0.90), 16, 0.02),
        0.4,
        60.0,
    ),
    tex(
        "speckled-stoneware",
        Pattern::Speckle(rgb(0.75, 0.68, 0.58), rgb(0.20, 0.15, 0.12)),
        0.3,
        40.0,
    ),
    tex(
        "purple-spiral",
        Pattern::Spiral(rgb(0.45, 0.12, 0.50), rgb(0.95, 0.90, 0.95), 8, 10.0),
        0.5,
        80.0,
    ),
    tex(
        "terracotta",
        Pattern::Marble(rgb(0.72, 0.33, 0.18), rgb(0.50, 0.20, 0.10)),
        0.1,
        15.0,
    ),
];

/// The table top.
pub const TABLE_TEXTURE: Texture = tex(
    "oak",
    Pattern::Wood(rgb(0.62, 0.45, 0.28), rgb(0.48, 0.32, 0.18)),
    0.25,
    30.0,
);

/// Which container a texture set is for.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum Role {
    /// The source (cup, bottle, mug).
    Cup,
    /// The target (bowl, dog dish, fruit bowl).
    Bowl,
}

/// Looks a texture up by index (`"3"`) or name (`"checker"`).
pub fn find(role: Role, key: &str) -> crate::Result<(usize, Texture)> {
    let set = match role {
        Role::Cup => &CUP_TEXTURES,
        Role::Bowl => &BOWL_TEXTURES,
    };
    let found = match key.parse::<usize>() {
        Ok(i) => set.get(i).map(|t| (i, *t)),
        Err(_) => set.iter().copied().enumerate().find(|(_, t)| t.name == key),
    };
    found.ok_or_else(|| crate::Error::UnknownName {
        what: match role {
            Role::Cup => "cup texture",
            Role::Bowl => "bowl texture",
        },
        given: key.to_string(),
        valid: set
            .iter()
            .enumerate()
            .map(|(i, t)| format!("{i} ({})", t.name))
            .collect::<Vec<_>>()
            .join(", "),
    })
}

impl Texture {
    /// A matte printed calibration checkerboard of `square`-metre squares in the x-y plane of
    /// its object, black at the origin's square.
    pub const fn board(square: f32) -> Texture {
        tex(
            "calibration-board",
            Pattern::Board(rgb(0.03, 0.03, 0.03), rgb(0.85, 0.85, 0.83), square),
            0.02,
            10.0,
        )
    }

    /// The surface at point `p` of the object's own frame (m).
    pub fn at(&self, p: Vec3) -> Surface {
        let theta = || p.y.atan2(p.x); // -pi..pi, only for the patterns around the axis
        let albedo = match self.pattern {
            Pattern::Plain(a) => a * (0.96 + 0.04 * fbm(p * 60.0)),
            Pattern::Bands(a, b, period) => {
                if (p.z / period).rem_euclid(1.0) < 0.5 {
                    a
                } else {
                    b
                }
            }
            Pattern::Checker(a, b, sectors, period) => {
                let s = ((theta() / std::f32::consts::TAU + 0.5) * sectors as f32).floor() as i32;
                let z = (p.z / period).floor() as i32;
                if (s + z).rem_euclid(2) == 0 {
                    a
                } else {
                    b
                }
            }
            Pattern::Dots(a, b, period) => {
                let q = p / period;
                let c = q.round();
                if (q - c).length() < 0.3 {
                    b
                } else {
                    a
                }
            }
            Pattern::Marble(a, b) => {
                let v = (p.x * 40.0 + p.z * 55.0 + 6.0 * fbm(p * 45.0)).sin();
                let w = v.abs().powf(0.35);
                a.lerp(b, 1.0 - w)
            }
            Pattern::Wood(a, b) => {
                let r = (p.y * p.y + p.z * p.z).sqrt() * 350.0 + 2.5 * noise(p * 25.0);
                let ring = 0.5 + 0.5 * r.sin();
                a.lerp(b, ring * ring)
            }
            Pattern::Spiral(a, b, stripes, turns) => {
                let s = theta() / std::f32::consts::TAU * stripes as f32 + p.z * turns;
                if s.rem_euclid(1.0) < 0.5 {
                    a
                } else {
                    b
                }
            }
            Pattern::Board(a, b, square) => {
                let (i, j) = ((p.x / square).floor() as i64, (p.y / square).floor() as i64);
                if (i + j).rem_euclid(2) == 0 {
                    a
                } else {
                    b
                }
            }
            Pattern::Speckle(a, b) => {
                if hash3((p * 900.0).floor()) > 0.93 {
                    b
                } else {
                    a * (0.93 + 0.07 * fbm(p * 80.0))
                }
            }
        };
        Surface {
            albedo,
            specular: self.specular,
            shininess: self.shininess,
        }
    }
}

/// A hash of an integer lattice point to `[0, 1)`.
pub(crate) fn hash3(c: Vec3) -> f32 {
    let (x, y, z) = (c.x as i32 as u32, c.y as i32 as u32, c.z as i32 as u32);
    let mut h = x
        .wrapping_mul(0x8da6_b343)
        .wrapping_add(y.wrapping_mul(0xd816_3841))
        .wrapping_add(z.wrapping_mul(0xcb1a_b31f));
    h ^= h >> 15;
    h = h.wrapping_mul(0x2c1b_3c6d);
    h ^= h >> 12;
    h = h.wrapping_mul(0x297a_2d39);
    h ^= h >> 15;
    (h >> 8) as f32 / (1u32 << 24) as f32
}

/// Trilinear value noise in `[0, 1)`.
pub(crate) fn noise(p: Vec3) -> f32 {
    let c = p.floor();
    let f = p - c;
    let s = f * f * (Vec3::splat(3.0) - 2.0 * f);
    let mut acc = 0.0;
    for k in 0..8 {
        let o = Vec3::new((k & 1) as f32, ((k >> 1) & 1) as f32, ((k >> 2) & 1) as f32);
        let w = (if k & 1 == 1 { s.x } else { 1.0 - s.x })
            * (if k & 2 == 2 { s.y } else { 1.0 - s.y })
            * (if k & 4 == 4 { s.z } else { 1.0 - s.z });
        acc += w * hash3(c + o);
    }
    acc
}

/// Three octaves of value noise, in `[0, 1)`.
pub(crate) fn fbm(p: Vec3) -> f32 {
    (0.5 * noise(p)
        + 0.3 * noise(p * 2.03 + Vec3::splat(17.0))
        + 0.2 * noise(p * 4.01 + Vec3::splat(41.0)))
    .clamp(0.0, 0.999)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn textures_are_found_by_index_and_name_and_unknown_ones_listed() {
        assert_eq!(find(Role::Cup, "3").unwrap().1.name, "checker");
        assert_eq!(find(Role::Bowl, "navy").unwrap().0, 1);
        let e = find(Role::Bowl, "7").unwrap_err().to_string();
        assert!(
            e.contains("bowl texture") && e.contains("6 (terracotta)"),
            "{e}"
        );
    }

    #[test]
    fn the_seven_textures_of_each_set_are_clearly_different() {
        // Mean colour over a cylinder of points; every pair differs by a visible amount.
        for set in [&CUP_TEXTURES, &BOWL_TEXTURES] {
            let means: Vec<Vec3> = set
                .iter()
                .map(|t| {
                    let mut m = Vec3::ZERO;
                    let n = 2000;
                    for k in 0..n {
                        let a = k as f32 * 0.37;
                        let p =
                            Vec3::new(0.04 * a.cos(), 0.04 * a.sin(), 0.1 * k as f32 / n as f32);
                        m += t.at(p).albedo;
                    }
                    m / n as f32
                })
                .collect();
            for i in 0..7 {
                for j in i + 1..7 {
                    let d = (means[i] - means[j]).abs().max_element();
                    // Patterns with similar means differ in structure; require either.
                    let structured = |t: &Texture| !matches!(t.pattern, Pattern::Plain(_));
                    assert!(
                        d > 0.05 || structured(&set[i]) != structured(&set[j]),
                        "{} vs {}: {d}",
                        set[i].name,
                        set[j].name
                    );
                }
            }
        }
    }
}
