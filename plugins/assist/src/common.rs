//! What the predictive modes share on the Bevy side.

use bevy::math::Isometry3d;
use bevy::prelude::*;

pub use holospray::convert::local_frame;

/// The predictive valve rule, semi_auto's whole rule and auto's valve: the spray model predicts
/// the deposit of the next step (`Q·dt`) from the nozzle's present pose, and the valve is open
/// while its net reward gain passes the hysteresis ([`crate::predict::valve_with_hysteresis`]).
pub struct ValveRule<'a> {
    /// The mannequin's inverse pose.
    pub world_to_local: Isometry3d,
    pub model: &'a holospray::domain::spray::SprayModel,
    pub surface: &'a holospray::domain::surface::Surface,
    /// The doses as the robot knows them (`DoseMirror`).
    pub doses: &'a [f32],
    pub pattern: &'a holospray::components::TargetPattern,
    pub range_m: f32,
    /// The step, seconds.
    pub dt: f32,
    pub hysteresis: f64,
    /// `assist.overdose_weight` ([`crate::predict::gain_of`]).
    pub overdose_weight: f64,
}

impl ValveRule<'_> {
    /// Whether the valve of `nozzle` on a robot at `robot` is open this step, given that it is
    /// `open` now; `deposit` and `overlay` are scratch space.
    pub fn open(
        &self,
        open: bool,
        robot: &Isometry3d,
        nozzle: &holospray::components::Nozzle,
        deposit: &mut Vec<(u32, f32)>,
        overlay: &mut crate::predict::Overlay,
    ) -> bool {
        let pose = holospray::systems::nozzle_world_pose(robot, nozzle, nozzle.gantry_offset);
        let frame = local_frame(&self.world_to_local, &pose);
        deposit.clear();
        self.model.predict(self.surface, &frame, nozzle.flow_rate * self.dt, self.range_m, deposit);
        let p = self.pattern;
        let gain = crate::predict::gain_of(
            deposit,
            self.doses,
            None,
            &p.is_target,
            p.dose,
            self.overdose_weight,
            overlay,
        );
        crate::predict::valve_with_hysteresis(open, &gain, self.hysteresis)
    }
}
