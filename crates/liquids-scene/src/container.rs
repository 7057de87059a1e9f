//! The six containers: procedural solids of revolution with real wall thickness and a rim.
//!
//! Every container stands on its base at `z = 0` of its local frame with its axis along `+z`.
//! Sizes are kitchen sizes in metres; [`Container::capacity`] gives the brimful volume.

use glam::{Vec2, Vec3};
use serde::{Deserialize, Serialize};

use crate::profile::{Profile, Stroke};
use crate::sdf::{Aabb, Sdf};
use crate::{Error, Result};

/// The container shapes. Sources (what pours) are cup, bottle, mug; targets are bowl, dog dish,
/// fruit bowl.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ContainerKind {
    /// A tapered drinking cup, ~257 ml.
    Cup,
    /// A bottle with shoulders and a narrow neck, ~337 ml.
    Bottle,
    /// A straight-sided mug with a handle, ~382 ml.
    Mug,
    /// A round cereal bowl on a foot ring, ~786 ml.
    Bowl,
    /// A wide, low dog dish with a thick rolled rim, ~1.8 l.
    DogDish,
    /// A wide, shallow fruit bowl on a pedestal foot, ~2.1 l.
    FruitBowl,
}

impl ContainerKind {
    /// All kinds, sources first.
    pub const ALL: [ContainerKind; 6] = [
        ContainerKind::Cup,
        ContainerKind::Bottle,
        ContainerKind::Mug,
        ContainerKind::Bowl,
        ContainerKind::DogDish,
        ContainerKind::FruitBowl,
    ];
    /// The pouring (source) containers.
    pub const SOURCES: [ContainerKind; 3] = [
        ContainerKind::Cup,
        ContainerKind::Bottle,
        ContainerKind::Mug,
    ];
    /// The receiving (target) containers.
    pub const TARGETS: [ContainerKind; 3] = [
        ContainerKind::Bowl,
        ContainerKind::DogDish,
        ContainerKind::FruitBowl,
    ];

    /// Whether this kind is one of the sources.
    pub fn is_source(self) -> bool {
        Self::SOURCES.contains(&self)
    }
}

crate::cli_names!(ContainerKind, "container", {
    Cup => "cup",
    Bottle => "bottle",
    Mug => "mug",
    Bowl => "bowl",
    DogDish => "dog-dish",
    FruitBowl => "fruit-bowl",
});

/// A mug handle: half a torus in the local `x`-`z` plane on the `+x` side, its ends buried in
/// the mug's wall.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Handle {
    /// Centre of the torus's circle `(x, z)` in metres.
    pub centre: Vec2,
    /// Radius of the circle the tube follows (m).
    pub major_radius: f32,
    /// Radius of the tube (m).
    pub tube_radius: f32,
}

impl Handle {
    /// The solid is the full torus cut by the plane `x >= centre.x`; the cut faces are buried
    /// in the mug's wall. Exact sign; outside the torus the distance is a lower bound.
    pub(crate) fn distance(&self, p: Vec3) -> (f32, Vec3) {
        let u = p.x - self.centre.x;
        let v = p.z - self.centre.y;
        let l = (u * u + v * v).sqrt().max(1e-12);
        let c = Vec3::new(
            self.centre.x + u / l * self.major_radius,
            0.0,
            self.centre.y + v / l * self.major_radius,
        );
        let d = p - c;
        let dl = d.length();
        let torus = (
            dl - self.tube_radius,
            if dl > 1e-12 { d / dl } else { Vec3::X },
        );
        if -u > torus.0 {
            (-u, -Vec3::X)
        } else {
            torus
        }
    }
}

/// The inside of a container: the inner radius as a function of height, tabulated.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Cavity {
    /// Height of the inner bottom on the axis (m).
    pub z_bottom: f32,
    /// Height at which liquid spills over the rim (m).
    pub z_spill: f32,
    /// Table step (m).
    pub dz: f32,
    /// Inner radius (m) at `z_bottom + k dz`.
    pub radius: Vec<f32>,
}

impl Cavity {
    /// Inner radius (m) at height `z` (clamped to the table's range).
    pub fn radius_at(&self, z: f32) -> f32 {
        let x = ((z - self.z_bottom) / self.dz).clamp(0.0, (self.radius.len() - 1) as f32);
        let i = (x as usize).min(self.radius.len() - 2);
        let f = x - i as f32;
        self.radius[i] * (1.0 - f) + self.radius[i + 1] * f
    }

    /// Volume (m^3) of the cavity between its bottom and height `h`.
    pub fn volume_below(&self, h: f32) -> f64 {
        let h = h.clamp(self.z_bottom, self.z_spill);
        let n = (((h - self.z_bottom) / self.dz).ceil() as usize).max(1);
        let step = (h - self.z_bottom) as f64 / n as f64;
        // Trapezoid rule on pi r(z)^2.
        let area = |z: f64| std::f64::consts::PI * (self.radius_at(z as f32) as f64).powi(2);
        let mut v = 0.5 * (area(self.z_bottom as f64) + area(h as f64));
        for k in 1..n {
            v += area(self.z_bottom as f64 + k as f64 * step);
        }
        v * step
    }
}

/// One container: its profile, optional handle, and the derived cavity.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Container {
    /// Which shape this is.
    pub kind: ContainerKind,
    /// The wall's meridian profile.
    pub profile: Profile,
    /// The handle, for the mug.
    pub handle: Option<Handle>,
    /// The inside, derived from the profile.
    pub cavity: Cavity,
}

impl Container {
    /// Builds the container of the given kind at its kitchen size.
    pub fn new(kind: ContainerKind) -> Container {
        let s = Stroke::new;
        let (strokes, handle) = match kind {
            ContainerKind::Cup => (
                vec![
                    s(
                        &[
                            (0.0, 0.002),
                            (0.022, 0.002),
                            (0.0255, 0.0035),
                            (0.0265, 0.006),
                            (0.0368, 0.094),
                        ],
                        0.004,
                    ),
                    // A rolled bead on the rim.
                    s(&[(0.037, 0.0935)], 0.0055),
                ],
                None,
            ),
            ContainerKind::Bottle => (
                vec![
                    s(
                        &[
                            (0.0, 0.0015),
                            (0.024, 0.0015),
                            (0.0275, 0.005),
                            (0.0285, 0.010),
                            (0.0285, 0.118),
                            (0.026, 0.135),
                            (0.019, 0.150),
                            (0.0125, 0.162),
                            (0.0115, 0.170),
                            (0.0115, 0.196),
                        ],
                        0.003,
                    ),
                    // The lip of the neck.
                    s(&[(0.0122, 0.1905), (0.0122, 0.1955)], 0.0045),
                ],
                None,
            ),
            ContainerKind::Mug => (
                vec![s(
                    &[
                        (0.0, 0.0035),
                        (0.034, 0.0035),
                        (0.0385, 0.008),
                        (0.0385, 0.0975),
                    ],
                    0.005,
                )],
                Some(Handle {
                    centre: Vec2::new(0.0405, 0.052),
                    major_radius: 0.027,
                    tube_radius: 0.005,
                }),
            ),
            ContainerKind::Bowl => (
                vec![
                    s(
                        &[
                            (0.0, 0.010),
                            (0.030, 0.011),
                            (0.048, 0.016),
                            (0.062, 0.026),
                            (0.072, 0.039),
                            (0.078, 0.052),
                            (0.081, 0.066),
                        ],
                        0.004,
                    ),
                    // Foot ring.
                    s(&[(0.030, 0.011), (0.032, 0.0015)], 0.003),
                ],
                None,
            ),
            ContainerKind::DogDish => (
                vec![
                    s(
                        &[(0.0, 0.003), (0.086, 0.003), (0.092, 0.006), (0.111, 0.052)],
                        0.006,
                    ),
                    // Thick rolled rim.
                    s(&[(0.111, 0.052), (0.116, 0.058), (0.121, 0.056)], 0.010),
                ],
                None,
            ),
            ContainerKind::FruitBowl => (
                vec![
                    s(
                        &[
                            (0.0, 0.033),
                            (0.050, 0.034),
                            (0.085, 0.041),
                            (0.112, 0.054),
                            (0.130, 0.070),
                            (0.139, 0.086),
                        ],
                        0.005,
                    ),
                    // Pedestal foot.
                    s(
                        &[
                            (0.030, 0.034),
                            (0.028, 0.020),
                            (0.040, 0.008),
                            (0.055, 0.0025),
                        ],
                        0.005,
                    ),
                ],
                None,
            ),
        };
        let profile = Profile { strokes };
        let cavity = compute_cavity(&profile);
        Container {
            kind,
            profile,
            handle,
            cavity,
        }
    }

    /// Brimful inner volume (m^3).
    pub fn capacity(&self) -> f64 {
        self.cavity.volume_below(self.cavity.z_spill)
    }

    /// The height (m) to which the cavity must be filled to hold `fraction` of the capacity.
    pub fn fill_height(&self, fraction: f64) -> Result<f32> {
        if !(fraction > 0.0 && fraction < 1.0) {
            return Err(Error::BadFill(fraction));
        }
        let target = fraction * self.capacity();
        let (mut lo, mut hi) = (self.cavity.z_bottom, self.cavity.z_spill);
        for _ in 0..60 {
            let mid = 0.5 * (lo + hi);
            if self.cavity.volume_below(mid) < target {
                lo = mid;
            } else {
                hi = mid;
            }
        }
        Ok(0.5 * (lo + hi))
    }

    /// Whether the local point `p` is inside the cavity, counting up to `above` metres over the
    /// spill height as inside (liquid heaped at the brim).
    pub fn in_cavity(&self, p: Vec3, above: f32) -> bool {
        let c = &self.cavity;
        p.z >= c.z_bottom - 1e-6
            && p.z <= c.z_spill + above
            && Vec2::new(p.x, p.y).length() <= c.radius_at(p.z)
    }

    /// The pouring lip in the local frame: the outer edge of the rim on the `-x` side. The source
    /// tilts about the `y` axis through this point.
    pub fn lip(&self) -> Vec3 {
        let (_, hi) = self.profile.bounds();
        let z_top = hi.y;
        // Outermost solid radius within a millimetre of the top.
        let mut r = 0.0f32;
        let mut z = z_top;
        for k in 0..=2000 {
            let rr = k as f32 * 1e-4;
            for dz in [0.0f32, 0.0005, 0.001, 0.0015] {
                if self.profile.distance(Vec2::new(rr, z_top - dz)).0 <= 0.0 && rr > r {
                    r = rr;
                    z = z_top - dz;
                }
            }
        }
        Vec3::new(-r, 0.0, z)
    }

    /// Outer height of the container (m).
    pub fn height(&self) -> f32 {
        self.profile.bounds().1.y
    }

    /// Outer radius of the container body, without the handle (m).
    pub fn radius(&self) -> f32 {
        self.profile.bounds().1.x
    }
}

impl Sdf for Container {
    fn distance(&self, p: Vec3) -> (f32, Vec3) {
        let r = Vec2::new(p.x, p.y).length();
        let (d, g) = self.profile.distance(Vec2::new(r, p.z));
        let radial = if r > 1e-9 {
            Vec3::new(p.x / r, p.y / r, 0.0)
        } else {
            Vec3::X
        };
        let mut best = (d, (radial * g.x + Vec3::Z * g.y).normalize_or(Vec3::Z));
        if let Some(h) = &self.handle {
            let dh = h.distance(p);
            if dh.0 < best.0 {
                best = dh;
            }
        }
        best
    }

    fn bounds(&self) -> Aabb {
        let (lo, hi) = self.profile.bounds();
        let mut b = Aabb {
            min: Vec3::new(-hi.x, -hi.x, lo.y),
            max: Vec3::new(hi.x, hi.x, hi.y),
        };
        if let Some(h) = &self.handle {
            let e = h.major_radius + h.tube_radius;
            b.max.x = b.max.x.max(h.centre.x + e);
            b.min.z = b.min.z.min(h.centre.y - e);
            b.max.z = b.max.z.max(h.centre.y + e);
        }
        b
    }
}

/// Traces the inner wall: from the axis outwards at each height, the first wall crossing.
fn compute_cavity(profile: &Profile) -> Cavity {
    let (_, hi) = profile.bounds();
    let z_spill = hi.y;
    // Inner bottom: sphere-trace down the axis from the top.
    let mut z = z_spill;
    for _ in 0..10_000 {
        let d = profile.distance(Vec2::new(0.0, z)).0;
        if d < 1e-7 {
            break;
        }
        z -= d;
    }
    let z_bottom = z;
    let dz = 1e-4f32;
    let n = (((z_spill - z_bottom) / dz).ceil() as usize).max(2) + 1;
    let radius = (0..n)
        .map(|k| {
            let z = (z_bottom + k as f32 * dz).min(z_spill);
            let mut r = 0.0f32;
            for _ in 0..10_000 {
                let d = profile.distance(Vec2::new(r, z)).0;
                if d < 1e-7 || r > hi.x {
                    break;
                }
                r += d;
            }
            r.min(hi.x)
        })
        .collect();
    Cavity {
        z_bottom,
        z_spill,
        dz,
        radius,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn capacities_are_kitchen_sizes() {
        let ml = |k| Container::new(k).capacity() * 1e6;
        for k in ContainerKind::ALL {
            eprintln!(
                "{k}: {:.0} ml, height {:.3} m",
                ml(k),
                Container::new(k).height()
            );
        }
        let cup = ml(ContainerKind::Cup);
        assert!((235.0..=265.0).contains(&cup), "cup {cup} ml");
        assert!(
            (300.0..=380.0).contains(&ml(ContainerKind::Bottle)),
            "bottle {}",
            ml(ContainerKind::Bottle)
        );
        assert!(
            (300.0..=400.0).contains(&ml(ContainerKind::Mug)),
            "mug {}",
            ml(ContainerKind::Mug)
        );
        // Each target holds more than the largest source, brimful.
        for t in ContainerKind::TARGETS {
            assert!(ml(t) > 450.0, "{t} holds {} ml", ml(t));
        }
    }

    #[test]
    fn container_sdf_sign_and_distance() {
        let cup = Container::new(ContainerKind::Cup);
        // On the axis above the inner bottom: distance is to the bottom (wall 4 mm, centre 2 mm).
        let (d, g) = cup.distance(Vec3::new(0.0, 0.0, 0.010));
        assert!((d - 0.006).abs() < 1e-5, "{d}");
        assert!((g - Vec3::Z).length() < 1e-4);
        // Inside the bottom wall.
        assert!(cup.distance(Vec3::new(0.0, 0.0, 0.001)).0 < 0.0);
        // Below the base: outside, 1 cm away.
        assert!((cup.distance(Vec3::new(0.0, 0.0, -0.01)).0 - 0.01).abs() < 1e-5);
        // Far outside along x at mid height: positive and roughly the gap to the wall.
        let (d, g) = cup.distance(Vec3::new(0.2, 0.0, 0.05));
        assert!(d > 0.15 && d < 0.17, "{d}");
        assert!(g.x > 0.99);
        // Symmetric about the axis.
        let a = cup.distance(Vec3::new(0.03, 0.0, 0.05)).0;
        let b = cup.distance(Vec3::new(0.0, -0.03, 0.05)).0;
        assert!((a - b).abs() < 1e-6);
        // The mug handle is solid, the middle of its loop is not.
        let mug = Container::new(ContainerKind::Mug);
        let h = mug.handle.unwrap();
        let on_tube = Vec3::new(h.centre.x + h.major_radius, 0.0, h.centre.y);
        assert!(mug.distance(on_tube).0 < -0.004);
        assert!(
            mug.distance(Vec3::new(
                h.centre.x + 0.5 * h.major_radius,
                0.0,
                h.centre.y
            ))
            .0 > 0.0
        );
    }

    #[test]
    fn handle_stays_out_of_the_cavity() {
        let mug = Container::new(ContainerKind::Mug);
        let h = mug.handle.unwrap();
        // The tube's ends sit inside the wall: points just inside the inner wall are outside the
        // handle.
        let r_in = mug.cavity.radius_at(h.centre.y + h.major_radius);
        let p = Vec3::new(r_in - 1e-4, 0.0, h.centre.y + h.major_radius);
        assert!(h.distance(p).0 > 0.0);
    }

    #[test]
    fn fill_height_hits_the_fraction() {
        for k in ContainerKind::SOURCES {
            let c = Container::new(k);
            for f in [0.3, 0.6, 0.9] {
                let h = c.fill_height(f).unwrap();
                let v = c.cavity.volume_below(h) / c.capacity();
                assert!((v - f).abs() < 1e-3, "{k} {f}: {v}");
            }
            assert!(c.fill_height(0.0).is_err());
            assert!(c.fill_height(1.0).is_err());
            assert!(c.fill_height(f64::NAN).is_err());
        }
    }

    #[test]
    fn cavity_radius_matches_profile() {
        let mug = Container::new(ContainerKind::Mug);
        // Straight wall: centreline 38.5 mm, 5 mm thick, inner 36 mm.
        assert!((mug.cavity.radius_at(0.05) - 0.036).abs() < 1e-5);
        assert!(mug.in_cavity(Vec3::new(0.0, 0.03, 0.05), 0.0));
        assert!(!mug.in_cavity(Vec3::new(0.0, 0.037, 0.05), 0.0));
        assert!(!mug.in_cavity(Vec3::new(0.0, 0.0, 0.003), 0.0));
    }

    #[test]
    fn lip_is_on_the_rim() {
        for k in ContainerKind::SOURCES {
            let c = Container::new(k);
            let lip = c.lip();
            assert!(lip.x < 0.0);
            assert!(c.distance(lip).0.abs() < 1e-3, "{k}: {}", c.distance(lip).0);
            assert!((lip.z - c.height()).abs() < 2e-3);
        }
    }

    #[test]
    fn unknown_name_lists_valid_ones() {
        let e = "teapot".parse::<ContainerKind>().unwrap_err().to_string();
        assert!(
            e.contains("teapot") && e.contains("dog-dish") && e.contains("cup"),
            "{e}"
        );
        assert_eq!(
            "fruit-bowl".parse::<ContainerKind>().unwrap(),
            ContainerKind::FruitBowl
        );
    }
}
