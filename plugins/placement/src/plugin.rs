//! The check in a trial: the Bevy adapter of [`crate::routine`], in [`FrameSystems::Score`]
//! (after the step's poses and registration, before the trial's phase).
//!
//! Each step it gives the routine the [`ValidationObject`]'s pose (none while the body is
//! stale or not yet seen), a confirmation (the robot's trigger pressed, or a
//! [`ConfirmPlacement`] message from the mirror), and the calibration in force
//! ([`WorldAlignment`]); it shows the current target as the [`PlacementHologram`], which the
//! headset links and the mirror draw. The check starts once the headset is registered (at once
//! in a trial with no headset, or with [`Start::AtOnce`]); when the last target is placed it stops the trial
//! ([`StopReason::PlacementDone`]). What it recorded and refused stays in [`PlacementCheck`].

use crate::hold::Stillness;
use crate::routine::{CalibrationInForce, Event, Placement, Routine};
use crate::summary::{Summary, Threshold};
use crate::symmetry::Shape;
use crate::targets::{TargetVolume, targets};
use bevy::prelude::*;
use holospray::components::*;
use holospray::convert::{iso_from_na, iso_to_na};
use holospray::domain::rng::{Stream, stream};
use holospray::systems::FrameSystems;

/// Runs the placement check in the trial. Needs a [`ValidationObject`] body (the trial's
/// `ValidationObjectPlugin`, when the lab's motion capture names `placement.object`).
#[derive(Debug, Clone, Copy, Default)]
pub struct PlacementPlugin {
    pub start: Start,
}

/// When the check shows its first target.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub enum Start {
    /// Once the headset is registered (at once in a trial with no headset).
    #[default]
    Registered,
    /// At once, registered or not: a dry run of the routine and the links. Before the
    /// registration the links draw the hologram in the mocap frame, not where the headset's
    /// registration would put it, so the errors measure the object against the targets only.
    AtOnce,
}

/// The check's state: the routine with its placements, and what happened.
#[derive(Resource, Debug, Clone)]
pub struct PlacementCheck {
    pub routine: Routine,
    pub threshold: Threshold,
    /// What happened, for the terminal and the mirror: `(trial time, text)`.
    pub log: Vec<(f64, String)>,
    /// Confirmations refused, with why: `(trial time, text)`.
    pub refused: Vec<(f64, String)>,
    started: bool,
    trigger_was: bool,
    start: Start,
}

impl PlacementCheck {
    /// The placements so far summarised against the threshold (`None` before the first).
    #[must_use]
    pub fn summary(&self) -> Option<Summary> {
        let errors: Vec<_> = self.routine.placements.iter().map(|p| p.error).collect();
        (!errors.is_empty()).then(|| Summary::of(&errors, self.threshold))
    }

    /// Whether the first target has been shown.
    #[must_use]
    pub fn started(&self) -> bool {
        self.started
    }
}

/// The targets of a check in a trial seeded `seed`: `placement.targets` poses in its volume.
#[must_use]
pub fn trial_targets(c: &holospray::config::PlacementConfig, seed: u64) -> Vec<crate::Pose> {
    targets(&TargetVolume::from_config(c), c.targets, &mut stream(seed, Stream::PlacementTargets))
}

impl Plugin for PlacementPlugin {
    fn build(&self, app: &mut App) {
        let config = &app.world().resource::<RunConfig>().0;
        let c = &config.placement;
        let still = Stillness { seconds: c.hold_s, max_mm: c.hold_mm, max_mrad: c.hold_mrad };
        let symmetries = Shape::Box { size: c.object_size_m }.symmetries();
        let routine = Routine::new(trial_targets(c, config.sim.seed), symmetries, still);
        let size = Vec3::from_array(c.object_size_m.map(|x| x as f32));
        let check = PlacementCheck {
            routine,
            threshold: Threshold::from_config(c),
            log: Vec::new(),
            refused: Vec::new(),
            started: false,
            trigger_was: false,
            start: self.start,
        };
        app.insert_resource(check)
            .insert_resource(PlacementHologram { shown: None, size })
            .add_systems(
                FixedUpdate,
                run_check
                    .in_set(FrameSystems::Score)
                    .before(holospray::systems::update_trial_phase),
            );
    }
}

/// One step of the check.
pub fn run_check(
    clock: Res<TrialClock>,
    mut check: ResMut<PlacementCheck>,
    mut hologram: ResMut<PlacementHologram>,
    mut prompt: ResMut<HeadsetPrompt>,
    mut trial: ResMut<TrialState>,
    mut confirms: MessageReader<ConfirmPlacement>,
    alignment: Res<WorldAlignment>,
    headsets: Query<(), With<Headset>>,
    objects: Query<(&Pose, &Tracking), With<ValidationObject>>,
    triggers: Query<&UserTrigger, With<Robot>>,
) {
    let t = clock.t();
    let check = &mut *check;
    let pressed = triggers.iter().any(|u| u.0);
    let button = (pressed && !check.trigger_was) | (confirms.read().count() > 0);
    check.trigger_was = pressed;
    if trial.phase != TrialPhase::Running {
        hologram.shown = None;
        prompt.set_if_neq(HeadsetPrompt(None));
        return;
    }
    let registered = alignment.t_ho.is_some();
    let at_once = check.start == Start::AtOnce;
    if !check.started && (registered || headsets.is_empty() || at_once) && !check.routine.done() {
        check.started = true;
        check.routine.start(t);
        let why = match (registered, headsets.is_empty()) {
            (true, _) => "the headset is registered",
            (false, true) => "no headset",
            (false, false) => {
                "at once, the headset not registered: the hologram in the mocap frame"
            }
        };
        check.log.push((t, format!("placement check started ({why}): target 1 shown")));
    }
    let object = objects.iter().next();
    let pose =
        object.filter(|(_, k)| !k.stale && k.last_sample_t.is_some()).map(|(p, _)| iso_to_na(&p.0));
    let q = &alignment.quality;
    let calibration = alignment.t_ho.and(q.solved_at_s).map(|at| CalibrationInForce {
        pairs: q.pairs,
        residual_mm: q.residual_mm,
        residual_mrad: q.residual_mrad,
        age_s: t - at,
    });
    match check.routine.step(t, pose.as_ref(), button, calibration) {
        Event::None => {}
        Event::Recorded(p) => {
            let line = describe(&p, check.routine.len());
            check.log.push((t, line));
            if check.routine.done() {
                check.log.push((t, "placement check done".into()));
                trial.stop_request.get_or_insert(StopReason::PlacementDone);
            }
        }
        Event::Refused(why) => {
            let why = if check.started {
                why
            } else {
                "no target is shown yet: the check starts once the headset is registered \
                 (the calibration walk first); nothing recorded"
                    .into()
            };
            check.log.push((t, format!("confirmation refused: {why}")));
            check.refused.push((t, why));
        }
    }
    let of = check.routine.len();
    hologram.shown = check.routine.shown().map(|(number, pose)| ShownTarget {
        number,
        of,
        pose: iso_from_na(&pose),
    });
    let text = match hologram.shown {
        Some(s) => Some(format!(
            "Put the cube into the magenta box and hold it still (target {} of {of})",
            s.number
        )),
        None if !check.started => {
            Some("Placement check: it starts once the headset is calibrated".to_string())
        }
        None => None,
    };
    prompt.set_if_neq(HeadsetPrompt(text));
}

fn describe(p: &Placement, of: usize) -> String {
    format!(
        "target {} of {of} placed: {:.1} mm, {:.1} mrad ({:.1} s, by {})",
        p.target,
        p.error.position_mm,
        p.error.angle_mrad,
        p.seconds,
        match p.confirmed_by {
            crate::routine::Confirmation::Hold => "holding still",
            crate::routine::Confirmation::Button => "a button",
        }
    )
}
