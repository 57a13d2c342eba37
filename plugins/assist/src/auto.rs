//! **auto** (seed §V-A, and the authors' ICRA 2017 paper): as semi_auto, and the nozzle slides on
//! its gantry, planned in a receding horizon.
//!
//! Each step: the robot's pose over the next `assist.horizon_s` is predicted from its current
//! position and velocity (constant velocity, orientation held). `assist.candidates` gantry plans
//! are compared — each drives the gantry from where it is toward one target (targets evenly over
//! the travel) at the gantry's top speed. A plan is scored by stepping through the horizon in
//! `assist.plan_step_s` steps: at each, the coarse spray model predicts the deposit from the
//! predicted nozzle pose, and the valve of that step is open when its gain is positive (then the
//! deposit counts, on top of what the plan has already sprayed). The plan with the largest total
//! gain wins (ties: the one that moves the gantry least); its target is the gantry set-point for
//! this step (the core then moves the gantry at most its speed toward it), and the valve follows
//! the semi_auto rule at the nozzle's pose now. Next step, everything is planned again.

use crate::common::{ValveRule, local_frame};
use crate::predict::{Overlay, gain_of};
use bevy::math::Isometry3d;
use bevy::prelude::*;
use holospray::components::*;
use holospray::domain::spray;
use holospray::systems::{AssistAppExt, AssistSystems, assist_is, nozzle_world_pose};

/// The automatic mode.
pub struct AutoAssistPlugin;

impl AutoAssistPlugin {
    pub const NAME: &'static str = "auto";
}

impl Plugin for AutoAssistPlugin {
    fn build(&self, app: &mut App) {
        let a = app.world().resource::<RunConfig>().0.assist.clone();
        let alpha = app.world().resource::<RunConfig>().0.nozzle.cone_half_angle_deg.to_radians();
        app.insert_resource(PlanModel(spray::SprayModel::new(
            alpha,
            a.plan_rings,
            a.plan_per_ring,
        )))
        .register_assist_mode(
            Self::NAME,
            "as semi_auto, and the nozzle slides on the gantry, planned over the next second",
        )
        .add_systems(
            FixedUpdate,
            auto_assist.in_set(AssistSystems::Mode).run_if(assist_is(Self::NAME)),
        );
    }
}

/// The coarser spray model the planner uses.
#[derive(Resource, Debug, Clone)]
pub struct PlanModel(pub spray::SprayModel);

/// A gantry target the planner tried: the net gain of its plan and how far the gantry moves.
#[derive(Debug, Clone, Copy)]
struct Candidate {
    gain: f64,
    /// |target − present offset|, m (of two equal gains, the shorter move wins).
    shift: f32,
    target: f32,
}

#[derive(Default)]
pub struct PlanScratch {
    deposit: Vec<(u32, f32)>,
    plan: Overlay,
    step: Overlay,
}

/// Robot velocity from its pose history: over the last 50 ms (or what there is).
fn velocity(history: &PoseHistory) -> Vec3 {
    let n = history.poses.len();
    if n < 2 {
        return Vec3::ZERO;
    }
    let k = 6.min(n - 1);
    let (t1, p1) = history.poses[n - 1];
    let (t0, p0) = history.poses[n - 1 - k];
    let dt = (t1 - t0) as f32;
    if dt <= 0.0 { Vec3::ZERO } else { Vec3::from(p1.translation - p0.translation) / dt }
}

/// Plans the gantry and decides the valve.
pub fn auto_assist(
    config: Res<RunConfig>,
    clock: Res<TrialClock>,
    surface: Res<MannequinSurface>,
    model: Res<SprayModel>,
    plan_model: Res<PlanModel>,
    mirror: Res<DoseMirror>,
    pattern: Res<TargetPattern>,
    mannequin: Query<&Pose, With<Mannequin>>,
    robots: Query<(&Pose, &PoseHistory), With<Robot>>,
    mut nozzles: Query<(&ChildOf, &Nozzle, &UserTrigger, &mut Valve, &mut GantrySetpoint)>,
    mut scratch: Local<PlanScratch>,
) -> Result {
    let c = &config.0;
    let a = &c.assist;
    let world_to_local = mannequin.single()?.0.inverse();
    let n = mirror.0.len();
    scratch.plan.reset(n);
    scratch.step.reset(n);
    for (parent, nozzle, user, mut valve, mut setpoint) in &mut nozzles {
        let Ok((robot, history)) = robots.get(parent.parent()) else { continue };
        let enabled = user.0 || !a.trigger_enables;
        if !enabled {
            valve.set_if_neq(Valve(false));
            continue;
        }
        let v = velocity(history);
        let (half, vmax) = (0.5 * nozzle.travel, nozzle.max_speed);
        let g0 = nozzle.gantry_offset;
        let steps = (a.horizon_s / a.plan_step_s).round().max(1.0) as usize;
        let volume = nozzle.flow_rate * a.plan_step_s;
        let mut best: Option<Candidate> = None;
        for i in 0..a.candidates {
            let target = -half + 2.0 * half * i as f32 / (a.candidates - 1) as f32;
            let PlanScratch { deposit, plan, step } = &mut *scratch;
            plan.clear();
            let mut total = 0.0;
            for j in 0..steps {
                let tau = (j as f32 + 0.5) * a.plan_step_s;
                let g = g0 + (target - g0).clamp(-vmax * tau, vmax * tau);
                let moved = Isometry3d {
                    translation: robot.0.translation + bevy::math::Vec3A::from(v * tau),
                    ..robot.0
                };
                let frame = local_frame(&world_to_local, &nozzle_world_pose(&moved, nozzle, g));
                deposit.clear();
                plan_model.0.predict(&surface.0, &frame, volume, c.nozzle.range_m, deposit);
                let gain = gain_of(
                    deposit,
                    &mirror.0,
                    Some(plan),
                    &pattern.is_target,
                    pattern.dose,
                    a.overdose_weight as f64,
                    step,
                );
                if gain.net > 0.0 {
                    total += gain.net;
                    plan.merge(step);
                }
            }
            let shift = (target - g0).abs();
            let better = match best {
                None => true,
                Some(b) => {
                    total > b.gain + 1e-12 || ((total - b.gain).abs() <= 1e-12 && shift < b.shift)
                }
            };
            if better {
                best = Some(Candidate { gain: total, shift, target });
            }
        }
        let target = best.map_or(0.0, |b| if b.gain > 0.0 { b.target } else { g0 });
        setpoint.set_if_neq(GantrySetpoint(target));
        // The valve now: the semi_auto rule at the nozzle's present pose.
        let rule = ValveRule {
            world_to_local,
            model: &model.0,
            surface: &surface.0,
            doses: &mirror.0,
            pattern: &pattern,
            range_m: c.nozzle.range_m,
            dt: clock.dt as f32,
            hysteresis: a.hysteresis as f64,
            overdose_weight: a.overdose_weight as f64,
        };
        let PlanScratch { deposit, step, .. } = &mut *scratch;
        valve.set_if_neq(Valve(rule.open(valve.0, &robot.0, nozzle, deposit, step)));
    }
    Ok(())
}
