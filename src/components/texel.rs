//! Texels of the mannequin's atlas.

use bevy::prelude::*;

/// One atlas texel that covers part of the mannequin's surface.
#[derive(Component, Debug, Clone, Copy, PartialEq)]
pub struct Texel {
    /// Index in the atlas's texel list (and in [`crate::components::TexelIndex::entities`]).
    pub index: u32,
    /// Column and row in the atlas (row 0 at the top of a mask image).
    pub cell: UVec2,
    /// Centroid of the covered surface in the mannequin's frame, metres.
    pub position: Vec3,
    /// Unit outward normal in the mannequin's frame.
    pub normal: Vec3,
    /// Covered surface area, m².
    pub area: f32,
}

/// Liquid the texel holds, mL/m².
#[derive(Component, Debug, Clone, Copy, Default, PartialEq)]
pub struct Dose(pub f32);

/// The dose the texel should hold: T on target texels, 0 elsewhere, mL/m².
#[derive(Component, Debug, Clone, Copy, Default, PartialEq)]
pub struct TargetDose(pub f32);

/// The texel's current terms in the task metrics (kept so that a change of dose updates the
/// sums by difference).
#[derive(Component, Debug, Clone, Copy, Default, PartialEq)]
pub struct TexelScore {
    /// Reward r(d).
    pub reward: f32,
    /// ((d − t)/T)².
    pub squared_error: f32,
    /// Within ±50 % of the target (target texels only).
    pub covered: bool,
    /// Inside the bounding box of the target patch.
    pub in_bbox: bool,
}

/// The texels whose dose changed in this step, each once. Whoever changes a [`Dose`] (the
/// deposition plugin, a reset) sends it; score, colours, streaming and logging read it rather
/// than scanning every texel for `Changed<Dose>` (an O(texels) pass per reader per step).
#[derive(Message, Debug, Clone, Default)]
pub struct DosesChanged {
    pub texels: Vec<Entity>,
}

/// The texel's colour in the dose colour scheme (8-bit sRGB).
#[derive(Component, Debug, Clone, Copy, PartialEq, Eq)]
pub struct TexelColour(pub [u8; 3]);
