//! The ray tracer: opaque textured containers and table with diffuse and glossy shading and
//! shadows, a clear dielectric liquid (exact Fresnel, Snell refraction, total internal
//! reflection, several bounces), a background plane showing a video frame, and an
//! environment panorama; plus the label and depth images from the pixel-centre rays.
//!
//! Everything is a pure function of the scene and the pixel, so images do not depend on the
//! number of threads.

use std::sync::Arc;

use glam::Vec3;
use liquids_scene::Pose;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::background::environment::Environment;
use crate::background::image::Image;
use crate::bvh::{ray_box_span, ray_meets_box, safe_recip, Bvh, Hit};
use crate::camera::Camera;
use crate::labels::{Label, Visible};
use crate::optics::{fresnel, reflect, refract};
use crate::ray::Ray;
use crate::texture::Texture;
use crate::tone::shoulder;

/// The labelled objects of a scene.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Object {
    /// The source container (label R; alpha 85 where visible).
    Cup,
    /// The target container (label G; alpha 170 where visible).
    Bowl,
    /// The liquid (label B; alpha 255 where visible).
    Liquid,
    /// The table (background in the labels: alpha 0).
    Table,
}

/// What the label image calls visible where `object` is the nearest one.
pub fn visible_of(object: Option<Object>) -> Visible {
    match object {
        Some(Object::Cup) => Visible::Cup,
        Some(Object::Bowl) => Visible::Bowl,
        Some(Object::Liquid) => Visible::Liquid,
        Some(Object::Table) | None => Visible::Nothing,
    }
}

/// A mesh placed in the world.
#[derive(Clone, Debug)]
pub struct Instance {
    /// Which object it is.
    pub object: Object,
    /// Its triangles, in its own frame.
    pub bvh: Arc<Bvh>,
    /// Its own frame to world.
    pub pose: Pose,
    /// Its surface, for opaque objects.
    pub texture: Option<Texture>,
    identity: bool,
    /// World-space bounding box.
    min: Vec3,
    max: Vec3,
}

impl Instance {
    /// Places `bvh` with `pose`.
    pub fn new(object: Object, bvh: Arc<Bvh>, pose: Pose, texture: Option<Texture>) -> Instance {
        let identity = pose == Pose::IDENTITY;
        let (lo, hi) = bvh.bounds();
        let (mut min, mut max) = (Vec3::splat(f32::INFINITY), Vec3::splat(f32::NEG_INFINITY));
        if lo.x <= hi.x {
            for k in 0..8 {
                let c = Vec3::new(
                    if k & 1 == 0 { lo.x } else { hi.x },
                    if k & 2 == 0 { lo.y } else { hi.y },
                    if k & 4 == 0 { lo.z } else { hi.z },
                );
                let w = pose.apply(c);
                min = min.min(w);
                max = max.max(w);
            }
        }
        // Pad for rounding in the transform.
        let pad = Vec3::splat(1e-5);
        Instance {
            object,
            bvh,
            pose,
            texture,
            identity,
            min: min - pad,
            max: max + pad,
        }
    }

    fn local(&self, ray: &Ray) -> Ray {
        if self.identity {
            return *ray;
        }
        let inv = self.pose.rotation.conjugate();
        Ray {
            origin: inv * (ray.origin - self.pose.translation),
            dir: inv * ray.dir,
            t_min: ray.t_min,
        }
    }

    fn may_hit(&self, ray: &Ray, t_max: f32) -> bool {
        ray_meets_box(
            ray.origin,
            safe_recip(ray.dir),
            self.min,
            self.max,
            ray.t_min,
            t_max,
        )
    }

    /// A direction of the mesh's frame in the world (the liquid's mesh is in the world
    /// already: no rotation).
    fn world_vector(&self, v: Vec3) -> Vec3 {
        if self.identity {
            v
        } else {
            self.pose.apply_vector(v)
        }
    }

    /// Where the ray enters the instance's world box at or after `t_min` (`inv` is
    /// `safe_recip(dir)`), or `None` where it misses the box.
    fn entry(&self, origin: Vec3, inv: Vec3, t_min: f32) -> Option<f32> {
        let (near, far) = ray_box_span(origin, inv, self.min, self.max, t_min);
        (near <= far).then_some(near)
    }

    /// The tree's nearest hit, the box test left to the caller ([`Instance::entry`]).
    fn bvh_closest(&self, ray: &Ray, t_max: f32) -> Option<Hit> {
        self.bvh.closest(&self.local(ray), t_max)
    }

    /// Nearest hit (distance in world units: poses are rigid).
    pub fn closest(&self, ray: &Ray, t_max: f32) -> Option<Hit> {
        if !self.may_hit(ray, t_max) {
            return None;
        }
        self.bvh_closest(ray, t_max)
    }

    fn occluded(&self, ray: &Ray, t_max: f32) -> bool {
        self.may_hit(ray, t_max) && self.bvh.occluded(&self.local(ray), t_max)
    }

    /// Whether it can shadow the scene: the liquid is transparent, and the table lies below
    /// everything it could shadow.
    fn casts_shadows(&self) -> bool {
        matches!(self.object, Object::Cup | Object::Bowl)
    }
}

/// A point light.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct PointLight {
    /// Position (m).
    pub position: Vec3,
    /// Radiant intensity (display units x m^2: the irradiance at 1 m).
    pub intensity: Vec3,
}

/// The default lights: a key light above the camera's left, a weaker fill from the back.
pub fn default_lights() -> Vec<PointLight> {
    vec![
        PointLight {
            position: Vec3::new(0.6, -0.9, 1.4),
            intensity: Vec3::splat(2.6),
        },
        PointLight {
            position: Vec3::new(-1.0, 0.8, 1.0),
            intensity: Vec3::splat(0.8),
        },
    ]
}

/// The background plane: a rectangle facing the camera showing one video frame, unlit.
#[derive(Clone, Debug)]
pub struct BackgroundPlane {
    /// Centre (m).
    pub centre: Vec3,
    /// Unit normal, towards the camera.
    pub normal: Vec3,
    /// Unit image-right direction in the plane.
    pub right: Vec3,
    /// Unit image-up direction in the plane.
    pub up: Vec3,
    /// Half width and half height (m).
    pub half: (f32, f32),
    /// The frame shown.
    pub image: Image,
}

impl BackgroundPlane {
    /// A plane `behind` metres beyond `focus` along the camera's axis, just filling its view.
    pub fn behind(camera: &Camera, focus: Vec3, behind: f32, image: Image) -> BackgroundPlane {
        let f = camera.plane_behind(focus, behind);
        BackgroundPlane {
            centre: f.centre,
            normal: f.normal,
            right: f.right,
            up: f.up,
            half: f.half,
            image,
        }
    }

    /// `(t, colour)` where the ray meets the plane's front side.
    fn hit(&self, ray: &Ray, t_max: f32) -> Option<(f32, Vec3)> {
        let den = ray.dir.dot(self.normal);
        if den >= 0.0 {
            return None;
        }
        let t = (self.centre - ray.origin).dot(self.normal) / den;
        if !(t > ray.t_min && t < t_max) {
            return None;
        }
        let q = ray.at(t) - self.centre;
        let (x, y) = (
            q.dot(self.right) / self.half.0,
            q.dot(self.up) / self.half.1,
        );
        if x.abs() > 1.0 || y.abs() > 1.0 {
            return None;
        }
        Some((
            t,
            self.image.sample(0.5 * (x + 1.0), 0.5 * (1.0 - y), false),
        ))
    }
}

/// The liquid's optical render variables.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct LiquidOptics {
    /// Index of refraction.
    pub ior: f32,
    /// Reflection seen from outside, relative to [`REFLECTIVITY_NORMAL`]: the reflected
    /// share of light arriving from the air is `min(1, F * reflectivity / 0.2)` with `F` the
    /// exact Fresnel reflectance, so `normal` (0.2) is physical and `none` (0) shows no
    /// reflection. Inside the liquid the physical Fresnel share always applies.
    pub reflectivity: f32,
    /// A coloured or cloudy liquid (tea, juice, milky water); `None`: clear water.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub tint: Option<Tint>,
}

/// What a liquid does to the light crossing it: Beer-Lambert absorption per colour channel, and
/// a turbidity that scatters light out of the path and the room's ambient light into it (one
/// isotropic scattering, lit by the panorama's mean colour: a cloudy liquid glows with its
/// surroundings' light rather than showing what is behind it). Over a path of `d` metres inside
/// the liquid, the light behind, `L`, becomes `L T + (s / (a + s)) (1 - T) A` per channel, with
/// `T = exp(-(a + s) d)` and `A` the ambient light.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Tint {
    /// Absorption coefficient per channel, R, G, B (per metre; 0: that colour passes).
    pub absorption_per_m: [f32; 3],
    /// Scattering coefficient, the same for every channel (per metre; 0: clear).
    pub turbidity_per_m: f32,
}

/// The depth of liquid (m) through which a tint's colour is given ([`Tint::of_colour`]).
pub const TINT_DEPTH_M: f32 = 0.05;

impl Tint {
    /// The largest coefficient [`Tint::validate`] accepts (per metre: 1 % of the light left
    /// after 5 mm).
    pub const MAX_PER_M: f32 = 1000.0;

    /// The tint whose colour after `depth_m` metres of liquid is `colour` (each channel in
    /// (0, 1]), clear of turbidity.
    pub fn of_colour(colour: [f32; 3], depth_m: f32) -> Tint {
        Tint {
            absorption_per_m: colour.map(|c| -c.max(1e-6).ln() / depth_m),
            turbidity_per_m: 0.0,
        }
    }

    /// Checks the coefficients, naming the field.
    pub fn validate(&self) -> crate::Result<()> {
        for (name, v) in [
            ("liquid_tint.absorption_per_m", self.absorption_per_m[0]),
            ("liquid_tint.absorption_per_m", self.absorption_per_m[1]),
            ("liquid_tint.absorption_per_m", self.absorption_per_m[2]),
            ("liquid_tint.turbidity_per_m", self.turbidity_per_m),
        ] {
            if !(v.is_finite() && (0.0..=Self::MAX_PER_M).contains(&v)) {
                return Err(crate::Error::BadValue {
                    name,
                    value: v.to_string(),
                    why: format!("must be in [0, {}] per metre", Self::MAX_PER_M),
                });
            }
        }
        Ok(())
    }

    /// The light `behind` seen through `d` metres of the liquid lit by `ambient`.
    pub fn through(&self, behind: Vec3, d: f32, ambient: Vec3) -> Vec3 {
        let s = self.turbidity_per_m;
        let mut out = [0.0f32; 3];
        for (c, o) in out.iter_mut().enumerate() {
            let k = self.absorption_per_m[c] + s;
            let t = (-k * d).exp();
            let glow = if k > 0.0 { s / k * (1.0 - t) } else { 0.0 };
            *o = behind[c] * t + glow * ambient[c];
        }
        Vec3::from_array(out)
    }
}

/// The generator's `normal` reflectivity, which this renderer makes physical.
pub const REFLECTIVITY_NORMAL: f32 = 0.2;

/// Branches whose weight falls below this are not traced (half an 8-bit step).
const MIN_WEIGHT: f32 = 1.0 / 512.0;

/// The default [`World::branch_cut`]: a branch carrying less than 1/64 of a pixel's light
/// stops meeting the liquid. Measured on issue 14's pour (`sw-down-near`, frames 110-130, 400x300
/// at 4 spp) against no cut: colours at most 6 levels off (of 255), 9 of 2.5 million pixels
/// more than 2 off, mean 0.007 levels, for 0.93x-0.96x the CPU time. (0.02 and 0.1: up to 8 and
/// 12 levels, 421 and 22,096 pixels more than 2 off.)
pub const DEFAULT_BRANCH_CUT: f32 = 1.0 / 64.0;
/// Offset of secondary ray origins off a surface (m).
const EPS: f32 = 2e-5;

/// Everything a frame is rendered from.
#[derive(Clone, Debug)]
pub struct World {
    /// Meshes; at most one per [`Object`].
    pub instances: Vec<Instance>,
    /// The background plane, if any.
    pub plane: Option<BackgroundPlane>,
    /// The panorama.
    pub env: Arc<Environment>,
    /// Lights.
    pub lights: Vec<PointLight>,
    /// Liquid optics.
    pub optics: LiquidOptics,
    /// Largest number of liquid interfaces a path crosses or reflects from.
    pub max_depth: u32,
    /// Weight (share of the pixel's light, 0 to 1) below which a branch of a liquid path's
    /// tree stops meeting the liquid: it is traced on to the containers, table and room as a
    /// path past `max_depth` is. The branch budget of a liquid's many interfaces: each
    /// interface splits a path in two, and the faint branches (internal reflections of a
    /// few per cent) are most of the rays but little of the light. 0 traces every branch.
    pub branch_cut: f32,
    /// Strength of the ambient light from the panorama.
    pub ambient: f32,
}

struct SurfaceHit<'a> {
    t: f32,
    inst: &'a Instance,
    hit: Hit,
}

impl World {
    /// The nearest surface along `ray`, the liquid's only `with_liquid`.
    ///
    /// The instances are searched in the order the ray enters their boxes, so the nearest
    /// surface is usually found first and bounds the other searches (a ray inside the liquid
    /// no longer walks the bowl's tree to its far wall first), and the search stops at the
    /// first box entered beyond the nearest hit. The hit is the one a search of the instances
    /// in their own order finds, ties included: of equal `t` the earlier instance wins.
    fn nearest(&self, ray: &Ray, with_liquid: bool) -> Option<SurfaceHit<'_>> {
        const MAX_SORTED: usize = 8;
        let wanted = |inst: &Instance| with_liquid || inst.object != Object::Liquid;
        if self.instances.len() > MAX_SORTED {
            return self.nearest_in_order(ray, wanted);
        }
        let inv = safe_recip(ray.dir);
        let mut order = [(0.0f32, 0usize); MAX_SORTED];
        let mut n = 0;
        for (k, inst) in self.instances.iter().enumerate() {
            if !wanted(inst) {
                continue;
            }
            if let Some(t) = inst.entry(ray.origin, inv, ray.t_min) {
                // Insertion sort, stable: of equal entries the earlier instance first.
                let mut j = n;
                while j > 0 && order[j - 1].0 > t {
                    order[j] = order[j - 1];
                    j -= 1;
                }
                order[j] = (t, k);
                n += 1;
            }
        }
        let mut best: Option<(SurfaceHit, usize)> = None;
        for &(t_enter, k) in &order[..n] {
            let (t_best, k_best) = best
                .as_ref()
                .map_or((f32::INFINITY, usize::MAX), |b| (b.0.t, b.1));
            if t_enter > t_best {
                break;
            }
            // `closest` returns only `t < t_max`; an earlier instance must also win a tie.
            let t_max = if k < k_best { t_best.next_up() } else { t_best };
            let inst = &self.instances[k];
            if let Some(hit) = inst.bvh_closest(ray, t_max) {
                if hit.t < t_best || (hit.t == t_best && k < k_best) {
                    best = Some((
                        SurfaceHit {
                            t: hit.t,
                            inst,
                            hit,
                        },
                        k,
                    ));
                }
            }
        }
        best.map(|b| b.0)
    }

    /// [`World::nearest`] searching the instances in their own order.
    fn nearest_in_order(
        &self,
        ray: &Ray,
        wanted: impl Fn(&Instance) -> bool,
    ) -> Option<SurfaceHit<'_>> {
        let mut best: Option<SurfaceHit> = None;
        for inst in self.instances.iter().filter(|i| wanted(i)) {
            let t_max = best.as_ref().map_or(f32::INFINITY, |b| b.t);
            if let Some(hit) = inst.closest(ray, t_max) {
                best = Some(SurfaceHit {
                    t: hit.t,
                    inst,
                    hit,
                });
            }
        }
        best
    }

    /// The colour seen along `ray`.
    pub fn radiance(&self, ray: &Ray) -> Vec3 {
        self.trace(ray, 0, 1.0, false)
    }

    fn background(&self, ray: &Ray, t_max: f32) -> Option<Vec3> {
        self.plane
            .as_ref()
            .and_then(|p| p.hit(ray, t_max))
            .map(|h| h.1)
    }

    /// The light arriving along `ray`; `inside`: the ray runs inside the liquid, whose tint
    /// (if any) acts on the light over the distance to the surface it meets.
    fn trace(&self, ray: &Ray, depth: u32, weight: f32, inside: bool) -> Vec3 {
        match (inside, &self.optics.tint) {
            (true, Some(tint)) => {
                let (c, t) = self.trace_surface(ray, depth, weight);
                if t.is_finite() {
                    tint.through(c, t, self.env.ambient * self.ambient)
                } else {
                    c
                }
            }
            _ => self.trace_surface(ray, depth, weight).0,
        }
    }

    /// [`World::trace`] before the tint: the light from the first surface along `ray` and
    /// its distance (infinite where the ray meets none).
    fn trace_surface(&self, ray: &Ray, depth: u32, weight: f32) -> (Vec3, f32) {
        let with_liquid = depth < self.max_depth && weight >= self.branch_cut;
        let Some(sh) = self.nearest(ray, with_liquid) else {
            let c = self
                .background(ray, f32::INFINITY)
                .unwrap_or_else(|| self.env.lookup(ray.dir));
            return (c, f32::INFINITY);
        };
        if let Some(c) = self.background(ray, sh.t) {
            return (c, sh.t);
        }
        let inst = sh.inst;
        let p = ray.at(sh.t);
        let ns = inst.world_vector(inst.bvh.shading_normal(&sh.hit));
        let ng = inst.world_vector(inst.bvh.geometric_normal(&sh.hit));
        let c = match inst.texture {
            Some(tex) => self.shade_opaque(ray, p, ns, ng, inst, &tex),
            None => self.shade_liquid(ray, p, ns, ng, depth, weight),
        };
        (c, sh.t)
    }

    fn visible(&self, p: Vec3, light: Vec3) -> bool {
        let to = light - p;
        let dist = to.length();
        let ray = Ray {
            origin: p,
            dir: to / dist,
            t_min: 0.0,
        };
        !self
            .instances
            .iter()
            .filter(|i| i.casts_shadows())
            .any(|i| i.occluded(&ray, dist))
    }

    fn shade_opaque(
        &self,
        ray: &Ray,
        p: Vec3,
        ns: Vec3,
        ng: Vec3,
        inst: &Instance,
        tex: &Texture,
    ) -> Vec3 {
        // Face the viewer.
        let (n, ng) = if ng.dot(ray.dir) > 0.0 {
            (-ns, -ng)
        } else {
            (ns, ng)
        };
        let n = if n.dot(ray.dir) > 0.0 { ng } else { n };
        let s = tex.at(inst.pose.inverse_apply(p));
        let v = -ray.dir;
        let origin = p + ng * EPS;
        let sky = 0.5 + 0.5 * n.z;
        let mut diffuse = self.env.ambient * self.ambient * (0.4 + 0.6 * sky);
        let mut spec = Vec3::ZERO;
        for l in &self.lights {
            let to = l.position - origin;
            let d2 = to.length_squared();
            let ldir = to / d2.sqrt();
            let cos = n.dot(ldir);
            if cos <= 0.0 || ng.dot(ldir) <= 0.0 || !self.visible(origin, l.position) {
                continue;
            }
            let e = l.intensity / d2;
            diffuse += e * cos;
            let h = (ldir + v).normalize();
            spec += e * s.specular * n.dot(h).max(0.0).powf(s.shininess);
        }
        // A faint glaze reflection of the room (Schlick, 4 % at normal incidence).
        let cos_v = n.dot(v).clamp(0.0, 1.0);
        let glaze = s.specular * (0.04 + 0.96 * (1.0 - cos_v).powi(5));
        shoulder(
            s.albedo * diffuse * (1.0 - glaze)
                + spec
                + glaze * self.env.lookup(reflect(ray.dir, n)),
        )
    }

    #[allow(clippy::too_many_arguments)]
    fn shade_liquid(
        &self,
        ray: &Ray,
        p: Vec3,
        ns: Vec3,
        ng: Vec3,
        depth: u32,
        weight: f32,
    ) -> Vec3 {
        let entering = ng.dot(ray.dir) < 0.0;
        let (ng, ns) = if entering { (ng, ns) } else { (-ng, -ns) };
        // The shading normal must face the incoming ray too.
        let n = if ns.dot(ray.dir) < 0.0 { ns } else { ng };
        let (n_i, n_t) = if entering {
            (1.0, self.optics.ior)
        } else {
            (self.optics.ior, 1.0)
        };
        let cos_i = -ray.dir.dot(n);
        let f = fresnel(cos_i, n_i, n_t);
        let refracted = refract(ray.dir, n, n_i / n_t);
        let w_reflect = match refracted {
            None => 1.0,
            Some(_) if entering => (f * self.optics.reflectivity / REFLECTIVITY_NORMAL).min(1.0),
            Some(_) => f,
        };
        let mut c = Vec3::ZERO;
        if let Some(t) = refracted {
            let w = weight * (1.0 - w_reflect);
            if w >= MIN_WEIGHT {
                let r = Ray {
                    origin: p - ng * EPS,
                    dir: t,
                    t_min: 0.0,
                };
                // Refracted in from the air: inside; out of the liquid: outside.
                c += (1.0 - w_reflect) * self.trace(&r, depth + 1, w, entering);
            }
        }
        let w = weight * w_reflect;
        if w >= MIN_WEIGHT {
            let r = Ray {
                origin: p + ng * EPS,
                dir: reflect(ray.dir, n),
                t_min: 0.0,
            };
            // Reflected, a ray stays on its side.
            c += w_reflect * self.trace(&r, depth + 1, w, !entering);
        }
        if entering {
            // Specular highlights of the lights on the surface (Blinn-Phong, Fresnel-weighted).
            const SHININESS: f32 = 600.0;
            for l in &self.lights {
                let to = l.position - p;
                let d2 = to.length_squared();
                let ldir = to / d2.sqrt();
                let h = (ldir - ray.dir).normalize();
                let lobe = n.dot(h).max(0.0).powf(SHININESS) * (SHININESS + 8.0)
                    / (8.0 * std::f32::consts::PI);
                if lobe * f > 1e-3 && self.visible(p + ng * EPS, l.position) {
                    c += l.intensity / d2 * lobe * fresnel(h.dot(ldir), 1.0, self.optics.ior);
                }
            }
        }
        c
    }

    /// The first surface along `ray` of each labelled object alone, as distances:
    /// `[cup, bowl, liquid, table]` (`INFINITY` where missed).
    pub fn object_distances(&self, ray: &Ray) -> [f32; 4] {
        let mut d = [f32::INFINITY; 4];
        for inst in &self.instances {
            let k = inst.object as usize;
            if let Some(h) = inst.closest(ray, d[k]) {
                d[k] = h.t;
            }
        }
        d
    }
}

/// One rendered frame: RGB, labels (RGBA) and depth, row-major from the top-left.
#[derive(Clone, Debug, PartialEq)]
pub struct FrameImages {
    /// Width (pixels).
    pub width: u32,
    /// Height (pixels).
    pub height: u32,
    /// Colour, 8-bit.
    pub rgb: Vec<[u8; 3]>,
    /// Labels: R cup, G bowl, B liquid (255 where the object alone covers the pixel centre);
    /// A the visible object (0, 85, 170, 255).
    pub labels: Vec<[u8; 4]>,
    /// Depth of the visible object's surface along the camera axis (mm, 0 where none).
    pub depth: Vec<u16>,
}

/// Renders the colour image with the sub-pixel `samples` (box filter).
pub fn render_rgb(world: &World, camera: &Camera, samples: &[(f32, f32)]) -> Vec<[u8; 3]> {
    let (w, h) = (camera.width as usize, camera.height as usize);
    let mut out = vec![[0u8; 3]; w * h];
    out.par_chunks_mut(w).enumerate().for_each(|(y, row)| {
        for (x, px) in row.iter_mut().enumerate() {
            let mut c = Vec3::ZERO;
            for &(sx, sy) in samples {
                let r = camera.ray(x as f32 + sx, y as f32 + sy);
                c += world.radiance(&r);
            }
            let c = (c / samples.len() as f32).clamp(Vec3::ZERO, Vec3::ONE) * 255.0;
            *px = [c.x.round() as u8, c.y.round() as u8, c.z.round() as u8];
        }
    });
    out
}

/// Renders the label and depth images from the pixel-centre rays.
pub fn render_labels(world: &World, camera: &Camera) -> (Vec<[u8; 4]>, Vec<u16>) {
    let (w, h) = (camera.width as usize, camera.height as usize);
    let mut labels = vec![[0u8; 4]; w * h];
    let mut depth = vec![0u16; w * h];
    labels
        .par_chunks_mut(w)
        .zip(depth.par_chunks_mut(w))
        .enumerate()
        .for_each(|(y, (lrow, drow))| {
            for x in 0..w {
                let r = camera.ray(x as f32 + 0.5, y as f32 + 0.5);
                let d = world.object_distances(&r);
                let objects = [Object::Cup, Object::Bowl, Object::Liquid, Object::Table];
                let mut nearest: Option<(f32, Object)> = None;
                for (k, &o) in objects.iter().enumerate() {
                    if d[k].is_finite() && nearest.is_none_or(|n| d[k] < n.0) {
                        nearest = Some((d[k], o));
                    }
                }
                lrow[x] = Label {
                    cup: d[0].is_finite(),
                    bowl: d[1].is_finite(),
                    liquid: d[2].is_finite(),
                    visible: visible_of(nearest.map(|n| n.1)),
                }
                .encode();
                drow[x] = nearest.map_or(0, |(t, _)| {
                    (t * r.dir.dot(camera.forward) * 1000.0)
                        .round()
                        .clamp(1.0, 65535.0) as u16
                });
            }
        });
    (labels, depth)
}

#[cfg(test)]
mod tests {
    use super::*;
    use liquids_scene::{Container, ContainerKind, TriMesh};

    fn bvh(m: &TriMesh) -> Arc<Bvh> {
        Arc::new(Bvh::build(&m.positions, &m.normals, &m.triangles))
    }

    /// A tilted cup, a bowl, a table slab and a ball of liquid in the bowl, each in its own
    /// tree, and random rays among them, many starting inside the liquid or on the bowl.
    #[test]
    fn the_nearest_surface_is_the_one_a_search_in_instance_order_finds() {
        let cup = Container::new(ContainerKind::Cup).mesh(48);
        let bowl = Container::new(ContainerKind::Bowl).mesh(48);
        let mut pts = Vec::new();
        for i in -5i32..=5 {
            for j in -5i32..=5 {
                for k in 0..5 {
                    let p = Vec3::new(i as f32, j as f32, k as f32) * 0.004 + Vec3::Z * 0.01;
                    if p.x * p.x + p.y * p.y < 0.02 * 0.02 {
                        pts.push(p);
                    }
                }
            }
        }
        let liquid =
            crate::surface::reconstruct(&pts, 0.004, &crate::SurfaceConfig::default()).unwrap();
        let table = liquids_scene::Table::default().mesh();
        let tilt = Pose {
            rotation: glam::Quat::from_rotation_y(1.1),
            translation: Vec3::new(0.06, 0.0, 0.08),
        };
        let env = Arc::new(Environment::from_image(Image {
            width: 2,
            height: 2,
            pixels: vec![Vec3::splat(0.5); 4],
        }));
        let w = World {
            instances: vec![
                Instance::new(Object::Cup, bvh(&cup), tilt, None),
                Instance::new(Object::Bowl, bvh(&bowl), Pose::IDENTITY, None),
                Instance::new(Object::Table, bvh(&table), Pose::IDENTITY, None),
                Instance::new(Object::Liquid, bvh(&liquid), Pose::IDENTITY, None),
            ],
            plane: None,
            env,
            lights: default_lights(),
            optics: LiquidOptics {
                ior: 1.33,
                reflectivity: REFLECTIVITY_NORMAL,
                tint: None,
            },
            max_depth: 8,
            branch_cut: 0.0,
            ambient: 0.5,
        };
        let mut s = 7u64;
        let mut r = || {
            s = s
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (s >> 40) as f32 / (1u64 << 24) as f32 * 2.0 - 1.0
        };
        let (mut hits, mut liquid_hits) = (0, 0);
        for n in 0..20_000 {
            // Half from around the scene, half from in and around the liquid.
            let origin = if n % 2 == 0 {
                Vec3::new(r() * 0.12, r() * 0.12, 0.06 + r() * 0.07)
            } else {
                Vec3::new(r() * 0.025, r() * 0.025, 0.02 + r() * 0.015)
            };
            let dir = Vec3::new(r(), r(), r()).normalize_or(Vec3::Z);
            let ray = Ray {
                origin,
                dir,
                t_min: 0.0,
            };
            for with_liquid in [true, false] {
                let wanted = |i: &Instance| with_liquid || i.object != Object::Liquid;
                let a = w.nearest(&ray, with_liquid);
                let b = w.nearest_in_order(&ray, wanted);
                match (a, b) {
                    (Some(a), Some(b)) => {
                        assert_eq!(a.t.to_bits(), b.t.to_bits());
                        assert_eq!(a.hit, b.hit);
                        assert_eq!(a.inst.object, b.inst.object);
                        hits += 1;
                        liquid_hits += usize::from(a.inst.object == Object::Liquid);
                    }
                    (None, None) => {}
                    (a, b) => panic!("{:?} against {:?}", a.map(|h| h.t), b.map(|h| h.t)),
                }
            }
        }
        assert!(hits > 10_000 && liquid_hits > 2_000, "{hits} {liquid_hits}");
    }
}
