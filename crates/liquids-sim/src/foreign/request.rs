//! The documents of a foreign solver's pour: what it is asked (`request.json`: [`Request`],
//! its settings and bodies) and the record an imported simulation's `sim.json` keeps of it
//! ([`Imported`]).

use serde::{Deserialize, Serialize};

use crate::config::SimConfig;

/// The physical settings a foreign solver is asked to use, in its own terms where it has
/// them.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ForeignSettings {
    /// Its particle radius (m): half our spacing, so that the particle count and the surface
    /// reconstruction match ours.
    pub particle_radius_m: f32,
    /// Rest density (kg/m^3).
    pub density_kg_m3: f32,
    /// Viscosity coefficient, in the solver's own (dimensionless) units.
    pub viscosity: f32,
    /// Surface-tension coefficient, in the solver's own (dimensionless) units; 0 = off.
    pub surface_tension: f32,
}

impl ForeignSettings {
    /// Water at the particle spacing of `cfg`: SPlisHSPlasH's defaults for water (its
    /// `XSPH` viscosity 0.01, Akinci 2013 surface tension 0.2).
    pub fn water(cfg: &SimConfig) -> ForeignSettings {
        ForeignSettings {
            particle_radius_m: 0.5 * cfg.solver.spacing,
            density_kg_m3: 1000.0,
            viscosity: 0.01,
            surface_tension: 0.2,
        }
    }
}

/// `request.json`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Request {
    /// Output frame rate (frames/s).
    pub fps: f64,
    /// Output frames; frame `k` is at `k / fps` after the settle.
    pub frames: usize,
    /// Simulated first with every body at its frame-0 pose, not output (s).
    pub settle_seconds: f64,
    /// Particle radius (m).
    pub particle_radius_m: f32,
    /// Rest density (kg/m^3).
    pub density_kg_m3: f32,
    /// Viscosity, the solver's units.
    pub viscosity: f32,
    /// Surface tension, the solver's units.
    pub surface_tension: f32,
    /// Gravity (m/s^2), world frame, z up.
    pub gravity: [f32; 3],
    /// The initial particles' file.
    pub fluid: String,
    /// The solid bodies.
    pub bodies: Vec<Body>,
}

/// One solid body of a request.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Body {
    /// `source`, `target` or `table`.
    pub name: String,
    /// Its OBJ file, local frame.
    pub mesh: String,
    /// Its poses per output frame (CSV), or none: fixed at the identity.
    pub poses: Option<String>,
}

/// The record of a foreign solver in an imported simulation's `sim.json`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Imported {
    /// The engine, from its `solver.json` (`SPlisHSPlasH`).
    pub engine: String,
    /// What it was asked for.
    pub request: Request,
    /// Its `solver.json`, verbatim.
    pub solver: serde_json::Value,
    /// How the quality figures of an import differ from ours.
    pub note: String,
}
