//! Spray particles.

use bevy::prelude::*;

/// Where and when a particle's flight ends, as predicted by its last ray cast.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Landing {
    /// It lands on this texel entity at this simulation time.
    Texel { texel: Entity, t: f64 },
    /// It reaches its range at this simulation time without meeting the surface.
    Miss { t: f64 },
    /// It meets the surface where no texel is (impossible on a mesh the atlas accepted, barring
    /// rounding): its volume counts as missed, and as unmapped.
    Unmapped { t: f64 },
}

impl Landing {
    /// The instant the flight ends.
    pub fn t(&self) -> f64 {
        match *self {
            Landing::Texel { t, .. } | Landing::Miss { t } | Landing::Unmapped { t } => t,
        }
    }
}

/// A particle of liquid in flight.
///
/// Particle entities are pooled: one that has landed is parked (`in_flight == false`) and
/// reused by a later emission, so a step does not spawn and despawn hundreds of entities.
/// Readers skip parked particles.
#[derive(Component, Debug, Clone, Copy, PartialEq)]
pub struct SprayParticle {
    /// Flying now (false: parked for reuse; its other fields are stale).
    pub in_flight: bool,
    /// Liquid it carries, mL.
    pub volume: f32,
    /// The end of its flight.
    pub landing: Landing,
    /// The mannequin-motion epoch of the cast that predicted `landing` (recast when it moves).
    pub cast_epoch: u32,
}

/// Straight flight: position at time `t` is `origin + velocity · (t − t_emit)`.
#[derive(Component, Debug, Clone, Copy, PartialEq)]
pub struct ParticleMotion {
    /// World position at emission, metres.
    pub origin: Vec3,
    /// World velocity, m/s.
    pub velocity: Vec3,
    /// Simulation time of emission.
    pub t_emit: f64,
}

/// A particle's current world position (updated each step, for display and logging).
#[derive(Component, Debug, Clone, Copy, PartialEq)]
pub struct Position(pub Vec3);

/// A particle's time span: it is gone by `t_end` (landed or out of range).
#[derive(Component, Debug, Clone, Copy, PartialEq)]
pub struct Lifetime {
    pub t_emit: f64,
    pub t_end: f64,
}
