//! The ceilings, not causal modes. **hindsight-valve**: the valve schedule that minimises the
//! final MSE in the target box on exactly this trial's motion, found before the trial from a
//! first replay of it ([`crate::hindsight`]); the nozzle stays at gantry centre, as semi_auto's
//! does. It is the ceiling a valve-only mode is measured against: no mode that sees only the
//! present can do better on the same motion, except by the spray model's error.
//! **hindsight-gantry** ([`HindsightGantryPlugin`]): the valve and a gantry path, the path one a
//! mode ran (auto's, or the centre) and the valve found for it the same way: the best known for
//! auto's freedom, not a search over paths.
//!
//! Two replays of one recording: the first with [`MotionProbePlugin`] notes each step's gantry
//! offset, the nozzle's frame there and whether the valve may open then (trigger held, robot
//! tracked, trial running); [`valve_problem`] turns that into a [`ValveProblem`] with the spray
//! model's predicted deposits; its solution, as a [`HindsightSchedule`] (with the probed gantry
//! path), drives the second. [`ValveLogPlugin`] notes what a mode ran, as a schedule the
//! ceilings can replay.

use crate::common::local_frame;
use crate::hindsight::ValveProblem;
use bevy::prelude::*;
use holospray::components::*;
use holospray::domain::metrics::{in_bbox, target_bbox};
use holospray::domain::spray::NozzleFrame;
use holospray::systems::{AssistAppExt, AssistSystems, assist_is, nozzle_world_pose};

/// One step as the probe saw it.
#[derive(Debug, Clone, Copy)]
pub struct ProbedStep {
    pub step: u64,
    /// The valve may open (the trigger held, unless `assist.trigger_enables` is off; the robot
    /// tracked; the trial running and not paused).
    pub allowed: bool,
    /// The nozzle's gantry offset after the core's limits, metres (0 under a valve-only mode).
    pub offset: f32,
    /// The spray frame at that offset, in the mannequin's frame.
    pub frame: NozzleFrame,
    /// `Q·dt`, mL.
    pub volume: f32,
}

/// What the probe saw, step by step (the first nozzle).
#[derive(Resource, Debug, Clone, Default)]
pub struct MotionProbe(pub Vec<ProbedStep>);

/// Notes every step's nozzle frame and gantry offset (after the core's limits, where the step
/// sprays from) and whether the valve may open ([`MotionProbe`]).
pub struct MotionProbePlugin;

impl Plugin for MotionProbePlugin {
    fn build(&self, app: &mut App) {
        app.init_resource::<MotionProbe>()
            .add_systems(FixedUpdate, probe_motion.after(AssistSystems::Limits));
    }
}

fn probe_motion(
    config: Res<RunConfig>,
    clock: Res<TrialClock>,
    state: Res<TrialState>,
    mannequin: Query<&Pose, With<Mannequin>>,
    robots: Query<(&Pose, &Tracking), With<Robot>>,
    nozzles: Query<(&ChildOf, &Nozzle, &UserTrigger)>,
    mut probe: ResMut<MotionProbe>,
) {
    let Ok(m) = mannequin.single() else { return };
    let Some((parent, nozzle, user)) = nozzles.iter().next() else { return };
    let Ok((robot, tracking)) = robots.get(parent.parent()) else { return };
    let running = state.phase == TrialPhase::Running && !state.paused;
    let pose = nozzle_world_pose(&robot.0, nozzle, nozzle.gantry_offset);
    probe.0.push(ProbedStep {
        step: clock.step,
        allowed: (user.0 || !config.0.assist.trigger_enables) && !tracking.stale && running,
        offset: nozzle.gantry_offset,
        frame: local_frame(&m.0.inverse(), &pose),
        volume: nozzle.flow_rate * clock.dt as f32,
    });
}

/// The valve problem of a probed trial (the world after its first replay): over the target
/// box's texels, from dry, one column per step the valve may open. Returns it with those steps'
/// numbers, or `None` when the pattern has no target texel or nothing was probed.
#[must_use]
pub fn valve_problem(world: &World) -> Option<(ValveProblem, Vec<u64>)> {
    let probe = world.get_resource::<MotionProbe>()?;
    let surface = &world.resource::<MannequinSurface>().0;
    let model = &world.resource::<SprayModel>().0;
    let pattern = world.resource::<TargetPattern>();
    let range = world.resource::<RunConfig>().0.nozzle.range_m;
    let atlas = &surface.atlas;
    let bbox = target_bbox(atlas, &pattern.is_target)?;
    // Atlas texel → index among the counted ones.
    let mut index = vec![u32::MAX; atlas.texels.len()];
    let mut is_target = Vec::new();
    for (k, t) in atlas.texels.iter().enumerate() {
        if in_bbox(&bbox, t.ix, t.iy) {
            index[k] = is_target.len() as u32;
            is_target.push(pattern.is_target[k]);
        }
    }
    let mut problem =
        ValveProblem::new(vec![0.0; is_target.len()], &is_target, pattern.dose as f64);
    let mut steps = Vec::new();
    let mut deposit = Vec::new();
    for p in probe.0.iter().filter(|p| p.allowed) {
        deposit.clear();
        model.predict(surface, &p.frame, p.volume, range, &mut deposit);
        problem.push_step(
            deposit
                .iter()
                .filter(|&&(k, _)| index[k as usize] != u32::MAX)
                .map(|&(k, d)| (index[k as usize], d as f64)),
        );
        steps.push(p.step);
    }
    (!steps.is_empty()).then_some((problem, steps))
}

/// A mode's valve and gantry as they ran, after the core's limits ([`ValveLogPlugin`]), as a
/// [`HindsightSchedule`] that [`HindsightValvePlugin`] or [`HindsightGantryPlugin`] replays.
#[derive(Resource, Debug, Clone, Default, PartialEq)]
pub struct ValveLog(pub HindsightSchedule);

/// Notes the steps the valve was open at ([`ValveLog`]).
pub struct ValveLogPlugin;

impl Plugin for ValveLogPlugin {
    fn build(&self, app: &mut App) {
        app.init_resource::<ValveLog>()
            .add_systems(FixedUpdate, log_valve.after(AssistSystems::Limits));
    }
}

fn log_valve(clock: Res<TrialClock>, nozzles: Query<(&Valve, &Nozzle)>, mut log: ResMut<ValveLog>) {
    if let Some((valve, nozzle)) = nozzles.iter().next() {
        if valve.0 {
            log.0.open.push(clock.step);
        }
        log.0.gantry.push((clock.step, nozzle.gantry_offset));
    }
}

/// The valve and the gantry of each step of the replay [`HindsightValvePlugin`] or
/// [`HindsightGantryPlugin`] drives: the valve open at the step numbers of `open` (sorted), shut
/// at all others; the gantry's set-point at a step of `gantry` (sorted by step) its offset
/// there, else centre. A path the core's limits allowed once (a mode's, as it ran) is followed
/// exactly.
#[derive(Resource, Debug, Clone, Default, PartialEq)]
pub struct HindsightSchedule {
    pub open: Vec<u64>,
    pub gantry: Vec<(u64, f32)>,
}

impl HindsightSchedule {
    /// Whether the valve is open at `step`.
    #[must_use]
    pub fn is_open(&self, step: u64) -> bool {
        self.open.binary_search(&step).is_ok()
    }

    /// The gantry's set-point at `step`, metres from centre.
    #[must_use]
    pub fn setpoint(&self, step: u64) -> f32 {
        self.gantry.binary_search_by_key(&step, |g| g.0).map_or(0.0, |i| self.gantry[i].1)
    }
}

/// The **hindsight-valve** mode (not causal): the valve follows a [`HindsightSchedule`]; the
/// nozzle stays at gantry centre.
pub struct HindsightValvePlugin;

impl HindsightValvePlugin {
    pub const NAME: &'static str = "hindsight-valve";
}

impl Plugin for HindsightValvePlugin {
    fn build(&self, app: &mut App) {
        app.init_resource::<HindsightSchedule>()
            .register_assist_mode_info(
                AssistModeInfo::new(
                    Self::NAME,
                    "not causal: the valve schedule with the least final MSE on this very motion, \
                     found with hindsight from a first replay of the recording",
                )
                .valve_only()
                .with_hindsight(),
            )
            .add_systems(
                FixedUpdate,
                hindsight_valve.in_set(AssistSystems::Mode).run_if(assist_is(Self::NAME)),
            );
    }
}

fn hindsight_valve(
    clock: Res<TrialClock>,
    schedule: Res<HindsightSchedule>,
    mut nozzles: Query<(&mut Valve, &mut GantrySetpoint)>,
) {
    for (mut valve, mut setpoint) in &mut nozzles {
        valve.set_if_neq(Valve(schedule.is_open(clock.step)));
        setpoint.set_if_neq(GantrySetpoint(schedule.setpoint(clock.step)));
    }
}

/// The **hindsight-gantry** mode (not causal): the valve and the gantry follow a
/// [`HindsightSchedule`] (the best known for auto's freedom on this motion).
pub struct HindsightGantryPlugin;

impl HindsightGantryPlugin {
    pub const NAME: &'static str = "hindsight-gantry";
}

impl Plugin for HindsightGantryPlugin {
    fn build(&self, app: &mut App) {
        app.init_resource::<HindsightSchedule>()
            .register_assist_mode_info(
                AssistModeInfo::new(
                    Self::NAME,
                    "not causal: the valve and gantry schedule with the least final MSE known on \
                     this very motion, found with hindsight from replays of the recording",
                )
                .with_hindsight(),
            )
            .add_systems(
                FixedUpdate,
                hindsight_valve.in_set(AssistSystems::Mode).run_if(assist_is(Self::NAME)),
            );
    }
}
