//! `Present`: the dose colours of the texels whose dose changed this step.

use crate::components::*;
use crate::domain::colour::dose_colour;
use bevy::prelude::*;

/// Re-colours the texels whose dose changed.
pub fn update_texel_colours(
    pattern: Res<TargetPattern>,
    mut texels: Query<(&Dose, &TargetDose, &mut TexelColour), Changed<Dose>>,
) {
    for (dose, target, mut colour) in &mut texels {
        colour.0 = dose_colour(dose.0, target.0 > 0.0, pattern.dose);
    }
}
