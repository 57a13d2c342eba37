//! The ceilings, not causal modes. **hindsight-valve**: the valve schedule that minimises the
//! final MSE in the target box on exactly this trial's motion, found before the trial from a
//! first replay of it ([`crate::hindsight`]); the nozzle stays at gantry centre, as semi_auto's
//! does. It is the ceiling a valve-only mode is measured against: no mode that sees only the
//! present can do better on the same motion, except by the spray model's error.
//! **hindsight-gantry** ([`HindsightGantryPlugin`]): the valve and a gantry path, found by the
//! gantry search ([`crate::hindsight::gantry`], [`gantry_problem`]) on a 5 mm grid of the
//! travel, the valve then searched again per step on the path its set-points make
//! ([`GantrySearch::exact`]).
//!
//! A replay of the recording with [`MotionProbePlugin`] notes each step's gantry offset, the
//! nozzle's frame there and whether the valve may open then (trigger held, robot tracked,
//! trial running); [`valve_problem`] turns that into a [`ValveProblem`] with the spray model's
//! predicted deposits, [`gantry_problem`] into a [`GantryProblem`] (the frame moved along the
//! gantry's axis to each cell); a solution, as a [`HindsightSchedule`], drives the next
//! replay. [`ValveLogPlugin`] notes what a mode ran, as a schedule the ceilings can replay.

use crate::common::local_frame;
use crate::hindsight::{GantryPlan, GantryProblem, ValveProblem};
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

/// The texels the MSE counts (the target box's): each atlas texel's index among them
/// (`u32::MAX` outside) and whether each counted texel is a target.
fn counted(
    surface: &holospray::domain::surface::Surface,
    pattern: &TargetPattern,
) -> Option<(Vec<u32>, Vec<bool>)> {
    let atlas = &surface.atlas;
    let bbox = target_bbox(atlas, &pattern.is_target)?;
    let mut index = vec![u32::MAX; atlas.texels.len()];
    let mut is_target = Vec::new();
    for (k, t) in atlas.texels.iter().enumerate() {
        if in_bbox(&bbox, t.ix, t.iy) {
            index[k] = is_target.len() as u32;
            is_target.push(pattern.is_target[k]);
        }
    }
    Some((index, is_target))
}

/// The spray model's deposit from `frame`, as entries over the counted texels.
fn counted_deposit<'a>(
    index: &'a [u32],
    deposit: &'a [(u32, f32)],
) -> impl Iterator<Item = (u32, f64)> + 'a {
    deposit
        .iter()
        .filter(|&&(k, _)| index[k as usize] != u32::MAX)
        .map(|&(k, d)| (index[k as usize], d as f64))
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
    let (index, is_target) = counted(surface, pattern)?;
    let mut problem =
        ValveProblem::new(vec![0.0; is_target.len()], &is_target, pattern.dose as f64);
    let mut steps = Vec::new();
    let mut deposit = Vec::new();
    for p in probe.0.iter().filter(|p| p.allowed) {
        deposit.clear();
        model.predict(surface, &p.frame, p.volume, range, &mut deposit);
        problem.push_step(counted_deposit(&index, &deposit));
        steps.push(p.step);
    }
    (!steps.is_empty()).then_some((problem, steps))
}

/// The gantry search's grid: offsets `cell` apart over the travel, centre included, each held
/// for a block of `block_steps` steps (the steps the gantry needs to cross a cell at its top
/// speed), blocks counted from `first_step`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GantryGrid {
    pub cell: f32,
    pub cells: usize,
    pub centre: usize,
    pub block_steps: u64,
    pub first_step: u64,
    /// Half the travel, metres, and the most the gantry moves in a step.
    pub half: f32,
    pub per_step: f32,
}

impl GantryGrid {
    /// The grid of a gantry with `travel` (full stroke) and `max_speed`, stepped every `dt`,
    /// from `first_step`.
    #[must_use]
    pub fn new(cell: f32, travel: f32, max_speed: f32, dt: f32, first_step: u64) -> Self {
        let half = (0.5 * travel / cell + 1e-4).floor().max(0.0) as usize;
        let per_step = max_speed * dt;
        let block_steps = ((cell / per_step.max(f32::MIN_POSITIVE)) - 1e-4).ceil().max(1.0) as u64;
        Self {
            cell,
            cells: 2 * half + 1,
            centre: half,
            block_steps,
            first_step,
            half: 0.5 * travel,
            per_step,
        }
    }

    /// Cell `c`'s offset from centre, metres.
    #[must_use]
    pub fn offset(&self, c: usize) -> f32 {
        (c as f32 - self.centre as f32) * self.cell
    }

    /// The block of `step`.
    #[must_use]
    pub fn block(&self, step: u64) -> usize {
        (step.saturating_sub(self.first_step) / self.block_steps) as usize
    }

    /// The cell nearest to `offset`.
    #[must_use]
    pub fn cell_of(&self, offset: f32) -> usize {
        let c = (offset / self.cell).round() + self.centre as f32;
        c.clamp(0.0, (self.cells - 1) as f32) as usize
    }
}

/// The gantry and valve problem of a probed trial, on the motion the probe saw, with what it
/// takes to turn a plan back into a [`HindsightSchedule`].
#[derive(Clone)]
pub struct GantrySearch {
    pub problem: GantryProblem,
    /// The valve problem of the probed path itself ([`valve_problem`]; its columns are the
    /// deposits wherever a path stays where the probe saw the gantry).
    pub valve: ValveProblem,
    pub grid: GantryGrid,
    /// The steps the valve may open (their numbers), and the range of them each of the
    /// problem's steps (a block's) stands for.
    pub steps: Vec<u64>,
    pub in_block: Vec<std::ops::Range<usize>>,
    /// Every step the probe saw.
    pub probed: Vec<u64>,
    /// What the exact deposits of a path need: per problem step, the probed frame, the offset
    /// it was probed at and `Q·dt`; the surface, the spray model, its range, the counted
    /// texels and targets, the target dose.
    frames: Vec<(NozzleFrame, f32, f32)>,
    surface: std::sync::Arc<holospray::domain::surface::Surface>,
    model: holospray::domain::spray::SprayModel,
    range: f32,
    index: Vec<u32>,
    is_target: Vec<bool>,
    dose: f64,
}

/// Passes of the valve relaxation on a searched path ([`GantrySearch::exact`]), which starts
/// from the search's own valve.
const EXACT_PASSES: usize = 60;

/// The gantry search's cell, metres: 13 offsets over the 60 mm travel.
pub const GANTRY_CELL_M: f32 = 0.005;

/// The gantry and valve problem of a probed trial ([`crate::hindsight::gantry`]) on a grid of
/// `cell` metres (blocks as long as the gantry takes to cross a cell): one column per block
/// and cell, the planner's coarser spray model (`assist.plan_rings` × `assist.plan_per_ring`)
/// from the middle one of the block's steps that may open, moved along the gantry's axis to the
/// cell, with all those steps' volume. It holds the probed path's own [`valve_problem`] too.
/// `None` as [`valve_problem`].
#[must_use]
pub fn gantry_problem(world: &World, cell: f32) -> Option<GantrySearch> {
    let (valve, _) = valve_problem(world)?;
    let probe = world.get_resource::<MotionProbe>()?;
    let surface = &world.resource::<MannequinSurface>().0;
    let model = &world.resource::<SprayModel>().0;
    let pattern = world.resource::<TargetPattern>();
    let config = &world.resource::<RunConfig>().0;
    let dt = world.resource::<TrialClock>().dt as f32;
    let (index, is_target) = counted(surface, pattern)?;
    let first = probe.0.first()?.step;
    let n = &config.nozzle;
    let grid = GantryGrid::new(cell, n.gantry_travel_m, n.gantry_max_speed_m_per_s, dt, first);
    let blocks = grid.block(probe.0.last()?.step) + 1;
    let mut problem = GantryProblem::new(
        vec![0.0; is_target.len()],
        &is_target,
        pattern.dose as f64,
        grid.cells,
        grid.centre,
        blocks,
    );
    // The search's columns: per block, from the middle one of its steps the valve may open,
    // with all their volume, by the planner's coarser model.
    let coarse = holospray::domain::spray::SprayModel::new(
        n.cone_half_angle_deg.to_radians(),
        config.assist.plan_rings,
        config.assist.plan_per_ring,
    );
    let allowed: Vec<&ProbedStep> = probe.0.iter().filter(|p| p.allowed).collect();
    let steps: Vec<u64> = allowed.iter().map(|p| p.step).collect();
    let frames = allowed.iter().map(|p| (p.frame, p.offset, p.volume)).collect();
    let mut in_block = Vec::new();
    let mut deposit = Vec::new();
    let mut i = 0;
    while i < allowed.len() {
        let b = grid.block(allowed[i].step);
        let j = i + allowed[i..].iter().take_while(|p| grid.block(p.step) == b).count();
        let p = allowed[(i + j - 1) / 2];
        let volume: f32 = allowed[i..j].iter().map(|p| p.volume).sum();
        let columns: Vec<Vec<(u32, f64)>> = (0..grid.cells)
            .map(|c| {
                let mut frame = p.frame;
                frame.origin += frame.across2 * (grid.offset(c) - p.offset);
                deposit.clear();
                coarse.predict(surface, &frame, volume, n.range_m, &mut deposit);
                counted_deposit(&index, &deposit).collect()
            })
            .collect();
        problem.push_step(b, columns);
        in_block.push(i..j);
        i = j;
    }
    let probed = probe.0.iter().map(|p| p.step).collect();
    (!steps.is_empty()).then(|| GantrySearch {
        problem,
        valve,
        grid,
        steps,
        in_block,
        probed,
        frames,
        surface: world.resource::<MannequinSurface>().0.clone(),
        model: model.clone(),
        range: n.range_m,
        index,
        is_target,
        dose: pattern.dose as f64,
    })
}

impl GantrySearch {
    /// A schedule's gantry path (a mode's, as it ran) on the grid: the nearest cell per block,
    /// followed at one cell a block; and its valve on the problem's steps.
    #[must_use]
    pub fn start_of(&self, schedule: &HindsightSchedule) -> (Vec<usize>, Vec<bool>) {
        let mut wanted = vec![self.grid.centre; self.problem.blocks()];
        for &(step, offset) in &schedule.gantry {
            if let Some(w) = wanted.get_mut(self.grid.block(step)) {
                *w = self.grid.cell_of(offset);
            }
        }
        // A block open when most of its steps are.
        let open = self
            .in_block
            .iter()
            .map(|r| {
                2 * self.steps[r.clone()].iter().filter(|&&s| schedule.is_open(s)).count() > r.len()
            })
            .collect();
        (self.problem.follow(&wanted), open)
    }

    /// The path the core's limits make of `schedule`'s set-points (as
    /// `holospray::systems::apply_limits` moves the gantry, from centre), at every probed step.
    #[must_use]
    pub fn path_of(&self, schedule: &HindsightSchedule) -> Vec<(u64, f32)> {
        let (half, step) = (self.grid.half, self.grid.per_step);
        let mut at = 0.0f32;
        self.probed
            .iter()
            .map(|&s| {
                let goal = schedule.setpoint(s).clamp(-half, half);
                at = (at + (goal - at).clamp(-step, step)).clamp(-half, half);
                (s, at)
            })
            .collect()
    }

    /// `schedule`'s set-points with the valve searched again on the path they make
    /// ([`Self::path_of`]), from the spray model's deposits there ([`ValveProblem::solve`], from
    /// the schedule's own valve too): the valve for the exact path rather than for the grid's
    /// cells. Returns it with the search's predicted MSE.
    #[must_use]
    pub fn exact(&self, schedule: &HindsightSchedule) -> (HindsightSchedule, f64) {
        let path = self.path_of(schedule);
        let mut problem =
            ValveProblem::new(vec![0.0; self.is_target.len()], &self.is_target, self.dose);
        let mut deposit = Vec::new();
        let mut at = path.iter();
        for (k, (&s, &(frame, probed_at, volume))) in
            self.steps.iter().zip(&self.frames).enumerate()
        {
            let offset = loop {
                match at.next() {
                    Some(&(k, o)) if k == s => break o,
                    Some(_) => continue,
                    None => break probed_at,
                }
            };
            if offset == probed_at {
                problem.push_step(self.valve.column(k).iter().copied());
                continue;
            }
            let mut frame = frame;
            frame.origin += frame.across2 * (offset - probed_at);
            deposit.clear();
            self.model.predict(&self.surface, &frame, volume, self.range, &mut deposit);
            problem.push_step(counted_deposit(&self.index, &deposit));
        }
        let init: Vec<bool> = self.steps.iter().map(|&s| schedule.is_open(s)).collect();
        let found = problem.solve_with(&init, EXACT_PASSES);
        let open =
            self.steps.iter().zip(&found.open).filter(|(_, o)| **o).map(|(s, _)| *s).collect();
        (HindsightSchedule { open, gantry: schedule.gantry.clone() }, found.objective)
    }

    /// A plan as a schedule: every probed step's set-point the offset of its block's cell (the
    /// core's limits take the gantry there at its top speed), the valve open on the plan's
    /// open steps.
    #[must_use]
    pub fn schedule(&self, plan: &GantryPlan) -> HindsightSchedule {
        let open =
            self.steps.iter().zip(&plan.open).filter(|(_, o)| **o).map(|(s, _)| *s).collect();
        let gantry = self
            .probed
            .iter()
            .map(|&s| {
                let b = self.grid.block(s).min(plan.cells.len().saturating_sub(1));
                (s, plan.cells.get(b).map_or(0.0, |&c| self.grid.offset(c)))
            })
            .collect();
        HindsightSchedule { open, gantry }
    }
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
/// [`HindsightSchedule`] (the gantry search's, or any schedule known to score better on this
/// motion).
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
