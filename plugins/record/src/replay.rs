//! Replay: the recorded inputs fed back at the steps they drove (in `Ingest`, as a source):
//! mocap samples and headset reports into the bodies' inboxes, the person's trigger, mode
//! switches and the stop. With the recording's configuration and seed the run is then the same,
//! to the bit; with another mode it is a counterfactual (the same person's motion and trigger,
//! another robot).

use crate::reader::Recording;
use bevy::prelude::*;
use holospray::components::*;
use holospray::systems::IngestSystems;
use std::sync::Arc;

/// Feeds a recording's inputs.
pub struct ReplayPlugin {
    pub recording: Arc<Recording>,
    /// Replay under this mode instead of the recorded ones.
    pub mode: Option<String>,
}

/// The recording being replayed, and the override.
#[derive(Resource, Clone)]
pub struct Replay {
    pub recording: Arc<Recording>,
    pub mode: Option<String>,
    /// Per body id and for the headset: the next arrival to feed.
    cursor: std::collections::BTreeMap<u32, usize>,
    headset_cursor: usize,
}

impl Plugin for ReplayPlugin {
    fn build(&self, app: &mut App) {
        let r = &self.recording.run;
        app.insert_resource(ParticipantInfo {
            index: r.participant,
            traits_seed: r.traits_seed,
            traits: r.participant_traits.clone(),
        })
        .insert_resource(Replay {
            recording: self.recording.clone(),
            mode: self.mode.clone(),
            cursor: Default::default(),
            headset_cursor: 0,
        })
        .add_systems(Startup, set_clock_offsets.after(holospray::systems::spawn_scene))
        .add_systems(FixedUpdate, feed_replay.in_set(IngestSystems::Sources));
        if !self.recording.headset.is_empty() {
            app.add_systems(
                Startup,
                holospray::systems::spawn_headset
                    .after(holospray::systems::spawn_scene)
                    .before(set_clock_offsets),
            );
        }
        if r.bodies.iter().any(|b| b.id == holospray::systems::VALIDATION_ID) {
            app.add_systems(
                Startup,
                holospray::systems::spawn_validation_object
                    .after(holospray::systems::spawn_scene)
                    .before(set_clock_offsets),
            );
        }
        if let Some(m) = &self.mode {
            app.insert_resource(ActiveAssist(m.clone()));
        }
    }
}

/// Each body's source clock as recorded.
fn set_clock_offsets(replay: Res<Replay>, mut bodies: Query<(&TrackedBody, &mut PoseSamples)>) {
    for (b, mut inbox) in &mut bodies {
        if let Some(rb) = replay.recording.run.bodies.iter().find(|rb| rb.id == b.id) {
            inbox.clock_offset = rb.clock_offset;
        }
    }
}

/// One step of recorded inputs.
pub fn feed_replay(
    clock: Res<TrialClock>,
    mut replay: ResMut<Replay>,
    mut state: ResMut<TrialState>,
    mut active: ResMut<ActiveAssist>,
    mut bodies: Query<(&TrackedBody, &mut PoseSamples, Option<&mut HeadsetPose>)>,
    mut triggers: Query<&mut UserTrigger>,
) {
    let step = clock.step;
    let rec = replay.recording.clone();
    for (b, mut inbox, headset) in &mut bodies {
        if let Some(list) = rec.mocap.get(&b.id) {
            let i = replay.cursor.entry(b.id).or_insert(0);
            while let Some(a) = list.get(*i).filter(|a| a.step <= step) {
                inbox.samples.push_back(PoseSample { t_source: a.t_source, pose: a.pose });
                *i += 1;
            }
        }
        if let Some(mut h) = headset {
            while let Some(a) = rec.headset.get(replay.headset_cursor).filter(|a| a.step <= step) {
                h.samples.push_back(HeadsetSample { t_source: a.t_source, pose: a.pose });
                replay.headset_cursor += 1;
            }
        }
    }
    if let Some(t) = rec.triggers.iter().rev().find(|t| t.step <= step) {
        for mut u in &mut triggers {
            u.set_if_neq(UserTrigger(t.pressed));
        }
    }
    if replay.mode.is_none()
        && let Some(m) = rec.modes.iter().find(|m| m.step == step)
        && active.0 != m.mode
    {
        active.0 = m.mode.clone();
    }
    let paused = rec.pauses.iter().rev().find(|p| p.step <= step).is_some_and(|p| p.paused);
    if state.paused != paused {
        state.paused = paused;
    }
    if state.phase == TrialPhase::Running {
        match &rec.stop {
            Some(s) if s.step == step => {
                state.stop_request =
                    Some(StopReason::from_key(&s.reason).unwrap_or(StopReason::Operator));
            }
            // A recording cut short: stop where its inputs end.
            None if step > rec.last_step => state.stop_request = Some(StopReason::Operator),
            _ => {}
        }
    }
}
