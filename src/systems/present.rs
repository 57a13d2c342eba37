//! `Present`: the dose colours of the texels whose dose changed this step.

use crate::components::*;
use crate::domain::colour::dose_colour;
use bevy::prelude::*;

/// Re-colours the texels whose dose changed.
pub fn update_texel_colours(
    pattern: Res<TargetPattern>,
    mut changed: MessageReader<DosesChanged>,
    mut texels: Query<(&Dose, &TargetDose, &mut TexelColour)>,
) {
    for &entity in changed.read().flat_map(|m| &m.texels) {
        let Ok((dose, target, mut colour)) = texels.get_mut(entity) else { continue };
        colour.0 = dose_colour(dose.0, target.0 > 0.0, pattern.dose);
    }
}
