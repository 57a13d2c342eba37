//! What the predictive modes share on the Bevy side.

use bevy::math::Isometry3d;
use bevy::prelude::*;
use holospray::convert::to_parry;
use holospray::domain::spray::NozzleFrame;

/// The spray frame of a nozzle at world pose `nozzle` (−Z the spray axis), in the frame of the
/// mannequin whose inverse pose is `world_to_local`.
pub fn local_frame(world_to_local: &Isometry3d, nozzle: &Isometry3d) -> NozzleFrame {
    let p = *world_to_local * *nozzle;
    NozzleFrame {
        origin: to_parry(Vec3::from(p.translation)),
        axis: to_parry(p.rotation * Vec3::NEG_Z),
        across1: to_parry(p.rotation * Vec3::X),
        across2: to_parry(p.rotation * Vec3::Y),
    }
}
