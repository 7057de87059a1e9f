//! Solid boundaries for the solver: signed-distance shapes with scripted rigid motion, and the
//! continuous collision response that keeps particle centres out of them.

use std::sync::Arc;

use glam::Vec3;
use liquids_scene::{Aabb, Pose, Sdf};

/// How a collider moves: its local-to-world pose as a function of time (s).
pub type Motion = Arc<dyn Fn(f64) -> Pose + Send + Sync>;

/// A solid the liquid cannot enter.
#[derive(Clone)]
pub struct Collider {
    /// A name for reports (`source`, `target`, `table`, `tank`).
    pub name: String,
    /// The solid, in its local frame.
    pub shape: Arc<dyn Sdf>,
    /// Its pose over time.
    pub motion: Motion,
    /// Scale of the solver's wall friction on this solid: 1 for real walls, 0 for symmetry
    /// planes that stand for liquid continuing beyond them.
    pub friction: f32,
    bounds: Aabb,
}

impl Collider {
    /// A collider moving along `motion`.
    pub fn new(name: &str, shape: Arc<dyn Sdf>, motion: Motion) -> Collider {
        let bounds = shape.bounds();
        Collider {
            name: name.to_string(),
            shape,
            motion,
            friction: 1.0,
            bounds,
        }
    }

    /// The same collider with its wall friction scaled by `scale`.
    pub fn with_friction(mut self, scale: f32) -> Collider {
        self.friction = scale;
        self
    }

    /// A collider that never moves.
    pub fn fixed(name: &str, shape: Arc<dyn Sdf>, pose: Pose) -> Collider {
        Collider::new(name, shape, Arc::new(move |_| pose))
    }

    /// Local bounds of the solid.
    pub fn bounds(&self) -> Aabb {
        self.bounds
    }
}

/// A collider frozen at one instant: what the solver queries inside a substep.
#[derive(Clone, Copy)]
pub(crate) struct Placed<'a> {
    pub shape: &'a dyn Sdf,
    pub pose: Pose,
    pub bounds: Aabb,
    pub friction: f32,
}

impl<'a> Placed<'a> {
    pub fn at(c: &'a Collider, t: f64) -> Placed<'a> {
        Placed {
            shape: c.shape.as_ref(),
            pose: (c.motion)(t),
            bounds: c.bounds,
            friction: c.friction,
        }
    }

    /// Signed distance and world-space normal at world point `p`; beyond `far` metres from the
    /// bounds, returns a lower bound of the distance and a zero normal without evaluating the
    /// shape.
    #[inline]
    pub fn distance(&self, p: Vec3, far: f32) -> (f32, Vec3) {
        let l = self.pose.inverse_apply(p);
        let b = self.bounds.distance(l);
        if b > far {
            return (b, Vec3::ZERO);
        }
        let (d, n) = self.shape.distance(l);
        (d, self.pose.apply_vector(n))
    }

    /// [`distance`](Self::distance) at `p`, given what [`resolve_probed`] learnt there with
    /// this pose: the shape's own distance and normal are used as they are; a lower bound
    /// beyond `far` is returned as it is, with a zero normal, as beyond the bounds (the solver
    /// takes either as a lower bound and evaluates afresh where one comes within `far`).
    #[inline]
    pub fn distance_probed(&self, p: Vec3, far: f32, probe: Probe) -> (f32, Vec3) {
        match probe {
            Probe::Evaluated(d, n) => {
                let l = self.pose.inverse_apply(p);
                let b = self.bounds.distance(l);
                if b > far {
                    return (b, Vec3::ZERO);
                }
                (d, self.pose.apply_vector(n))
            }
            Probe::Clear(lower) if lower > far => (lower, Vec3::ZERO),
            _ => self.distance(p, far),
        }
    }
}

/// What [`resolve_probed`] learnt of the solid at the step's end point (pose `to`).
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) enum Probe {
    /// Nothing.
    Nothing,
    /// The shape's signed distance (m) and local unit normal there.
    Evaluated(f32, Vec3),
    /// A lower bound of the distance there (m): the clearance known at the start less the
    /// step.
    Clear(f32),
}

/// How much a known clearance must exceed the step before [`resolve_probed`] takes the step
/// without evaluating the shape (m): it covers the round-off of the bound and of the shape's
/// distance, so the shortcut is taken only where the evaluated tests pass too.
pub(crate) const CLEARANCE_SLACK: f32 = 1e-6;

const MAX_MARCH: usize = 64;

/// Sphere-traces the segment `a -> b` (local frame) against the solid inflated by `margin`;
/// `Ok(())` if clear, `Err(t)` with the parameter of the first contact.
fn march(shape: &dyn Sdf, a: Vec3, b: Vec3, margin: f32, tol: f32) -> Result<(), f32> {
    let seg = b - a;
    let len = seg.length();
    let mut s = 0.0f32;
    for _ in 0..MAX_MARCH {
        let p = if len > 0.0 {
            a + seg * (s / len).min(1.0)
        } else {
            a
        };
        let d = shape.distance(p).0 - margin;
        if d < tol {
            return Err(if len > 0.0 { s / len } else { 0.0 });
        }
        if s >= len {
            return Ok(());
        }
        s += d;
        if s >= len {
            // One last check at the end point.
            let d = shape.distance(b).0 - margin;
            return if d < tol {
                Err(((s - d) / len).clamp(0.0, 1.0))
            } else {
                Ok(())
            };
        }
    }
    Err((s / len.max(1e-20)).min(1.0))
}

/// Moves a particle from `a` (at pose `from`) to `b` (at pose `to`) without letting its centre
/// come within `margin` of the solid: continuous collision by sphere tracing in the solid's
/// frame, so no step, however long, can tunnel through a thin wall. Where the straight path
/// hits, the end point is projected onto the margin surface if it can be reached from `a` on a
/// clear path, else the particle stops at the contact.
pub(crate) fn resolve(
    shape: &dyn Sdf,
    bounds: &Aabb,
    from: &Pose,
    to: &Pose,
    a: Vec3,
    b: Vec3,
    margin: f32,
) -> Vec3 {
    resolve_probed(shape, bounds, from, to, a, b, margin, f32::NEG_INFINITY).0
}

/// [`resolve`], given `clear_a`, a lower bound (m) of the solid's distance at `a` (pose
/// `from`; `-inf` if none is known). Where it shows the ball around `a` holds the whole step,
/// the step is taken without evaluating the shape. Also returns what it learnt of the solid at
/// `b` (pose `to`), for [`Placed::distance_probed`].
///
/// The shortcut gives what the evaluated tests give: the distance is 1-Lipschitz, so
/// `d(a) - margin >= |b - a| + slack` makes the two-ball test below pass. It saves a pour
/// one to two of its three distance evaluations per particle and container each substep
/// (they were 17 % of a quick-preset pour's time, measured with `perf`).
#[allow(clippy::too_many_arguments)]
pub(crate) fn resolve_probed(
    shape: &dyn Sdf,
    bounds: &Aabb,
    from: &Pose,
    to: &Pose,
    a: Vec3,
    b: Vec3,
    margin: f32,
    clear_a: f32,
) -> (Vec3, Probe) {
    let la = from.inverse_apply(a);
    let lb = to.inverse_apply(b);
    let grown = bounds.grown(margin);
    // Far from the solid along the whole segment: nothing to do.
    let seg = (lb - la).length();
    if grown.distance(la) > seg && grown.distance(lb) > 0.0 {
        return (b, Probe::Nothing);
    }
    if clear_a - margin >= seg + CLEARANCE_SLACK {
        return (b, Probe::Clear(clear_a - seg - CLEARANCE_SLACK));
    }
    let tol = 1e-3 * margin;
    // A start inside the margin (the solid moved into it, or round-off): push it out first.
    let (da, na) = shape.distance(la);
    let la = if da < margin {
        la + na * (margin - da)
    } else {
        la
    };
    // Two balls, around the ends, that are free of the solid and together cover the segment.
    let (db, nb) = shape.distance(lb);
    let probe = Probe::Evaluated(db, nb);
    if db >= margin && (lb - la).length() <= (da.max(margin) - margin) + (db - margin) {
        return (b, probe);
    }
    let Err(hit) = march(shape, la, lb, margin, tol) else {
        return (b, probe);
    };
    let mut target = lb;
    for _ in 0..3 {
        let (d, n) = shape.distance(target);
        if d >= margin {
            break;
        }
        target += n * (margin - d + tol);
    }
    let relaxed = margin * 0.9;
    if march(shape, la, target, relaxed, 0.0).is_ok() {
        return (to.apply(target), probe);
    }
    // Stop at the contact, backed off slightly along the path.
    let contact = la + (lb - la) * (hit - 1e-3).max(0.0);
    (to.apply(contact), probe)
}

#[cfg(test)]
mod tests {
    use super::*;
    use liquids_scene::{Container, ContainerKind};

    #[test]
    fn long_step_cannot_tunnel_through_a_thin_wall() {
        let cup = Container::new(ContainerKind::Cup);
        let b = cup.bounds();
        let id = Pose::IDENTITY;
        // From the middle of the cavity straight out through the side wall, 10 cm in one step.
        let a = Vec3::new(0.0, 0.0, 0.05);
        let end = Vec3::new(0.1, 0.0, 0.05);
        let r = resolve(&cup, &b, &id, &id, a, end, 0.001);
        assert!(cup.distance(r).0 >= 0.0009, "{r}");
        assert!(cup.in_cavity(r, 0.0), "escaped to {r}");
        // Sliding along the bottom keeps the tangential motion (a step of three margins, as
        // long as the solver's steps get).
        let a = Vec3::new(0.0, 0.0, 0.0045);
        let end = Vec3::new(0.003, 0.0, 0.0035);
        let r = resolve(&cup, &b, &id, &id, a, end, 0.001);
        assert!(
            (r.x - 0.003).abs() < 1e-4 && (r.z - 0.0050).abs() < 1e-4,
            "{r}"
        );
    }

    #[test]
    fn clear_paths_are_untouched() {
        let cup = Container::new(ContainerKind::Cup);
        let b = cup.bounds();
        let id = Pose::IDENTITY;
        let a = Vec3::new(0.0, 0.0, 0.05);
        let end = Vec3::new(0.005, 0.002, 0.045);
        assert_eq!(resolve(&cup, &b, &id, &id, a, end, 0.001), end);
    }
}
