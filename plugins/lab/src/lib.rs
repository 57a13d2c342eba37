#![doc = include_str!("../README.md")]
//!
//! ## The crate
//!
//! Live lab hardware behind the same boundaries as the simulated sources.
//!
//! - [`vrpn`] — the VRPN protocol, client side (pure): cookie, framing, descriptions,
//!   tracker reports; frames converted at the boundary; jumps filtered; the source clock.
//! - [`robot`] — the robot link's frames (pure) and the firmware's logic (the emulator's).

#[cfg(unix)]
pub mod emulator;
pub mod robot;
pub mod robot_link;
pub mod vrpn;
pub mod vrpn_link;
mod worker;

use bevy::prelude::*;
use holospray::components::*;
use std::sync::Arc;

/// The motion capture over VRPN: each configured tracker's reports go into its tracked body's
/// inbox, with their time moved onto the trial's clock at this boundary (the recording then
/// replays them as they were used). Replaces the simulated mocap.
pub struct VrpnPlugin {
    pub link: Arc<vrpn_link::VrpnLink>,
    /// The body (`robot`, `mannequin`, `headset`) of each tracker of the link's configuration.
    pub bodies: Vec<String>,
}

/// The VRPN source's state in the app.
#[derive(Resource)]
pub struct VrpnState {
    pub link: Arc<vrpn_link::VrpnLink>,
    pub bodies: Vec<String>,
    targets: Vec<Option<Entity>>,
    last_t: Vec<f64>,
    /// Samples handed to the bodies, and those dropped as out of order after the clock move.
    pub samples_in: u64,
    pub out_of_order: u64,
    /// Reports the trial's steps took from the link (`samples_in + out_of_order +
    /// without_body`); the link's `reports_kept` beyond it came after the last step.
    pub reports_taken: u64,
    /// Reports of a tracker whose body is not in the trial.
    pub without_body: u64,
    /// The source clock's offset now onto the process's wall clock (source time − wall
    /// seconds, `clock_sync::wall_seconds`), s.
    pub clock_offset: Option<f64>,
    /// Per tracker, the newest sample handed to its body: its time on the server's clock and
    /// when it was read off the socket (for the latency figures).
    pub newest: Vec<Option<(f64, std::time::Instant)>>,
}

impl Plugin for VrpnPlugin {
    fn build(&self, app: &mut App) {
        let n = self.bodies.len();
        app.insert_resource(VrpnState {
            link: self.link.clone(),
            bodies: self.bodies.clone(),
            targets: vec![None; n],
            last_t: vec![f64::NEG_INFINITY; n],
            samples_in: 0,
            out_of_order: 0,
            reports_taken: 0,
            without_body: 0,
            clock_offset: None,
            newest: vec![None; n],
        })
        .add_systems(PostStartup, find_vrpn_bodies)
        .add_systems(FixedUpdate, vrpn_ingest.in_set(holospray::systems::IngestSystems::Sources));
    }
}

fn find_vrpn_bodies(
    mut state: ResMut<VrpnState>,
    mut bodies: Query<(Entity, &TrackedBody, &mut PoseSamples)>,
) {
    let state = &mut *state;
    for (i, name) in state.bodies.iter().enumerate() {
        for (e, body, mut inbox) in &mut bodies {
            if &body.name == name {
                state.targets[i] = Some(e);
                // Times are moved onto the trial's clock as they come in.
                inbox.clock_offset = 0.0;
            }
        }
    }
}

/// The reports since the last step into their bodies' inboxes.
pub fn vrpn_ingest(
    wall: Res<WallClock>,
    mut state: ResMut<VrpnState>,
    mut inboxes: Query<&mut PoseSamples>,
) {
    let state = &mut *state;
    for r in state.link.take() {
        state.reports_taken += 1;
        // The server's clock onto the wall clock by the link (its mapping outlives the trial),
        // then onto the trial's (however late this step runs).
        let offset = state.link.map_clock(r.t_source, r.arrived);
        let Some(t) = wall.0.sim_time_of_wall(r.t_source - offset) else { continue };
        state.clock_offset = Some(offset);
        let t = seconds_from_ns((t * 1e9).round() as i64);
        let Some(Some(e)) = state.targets.get(r.index) else {
            state.without_body += 1;
            continue;
        };
        if t <= state.last_t[r.index] {
            state.out_of_order += 1;
            continue;
        }
        let Ok(mut inbox) = inboxes.get_mut(*e) else {
            state.without_body += 1;
            continue;
        };
        state.last_t[r.index] = t;
        state.newest[r.index] = Some((r.t_source, r.arrived));
        state.samples_in += 1;
        inbox
            .samples
            .push_back(PoseSample { t_source: t, pose: holospray::convert::iso_from_na(&r.pose) });
    }
}

/// The robot over its serial link: the handle's trigger comes in (in `Ingest`), the valve and
/// the gantry set-point go out every step (in `Present`, after the assistance mode and the
/// stale check have had their say). The nozzle is where the core's gantry model puts it (the
/// recording replays it exactly); the device's reported position is compared with it
/// ([`RobotLinkState::max_gantry_gap_m`]). With `trigger_from_device` false (a simulated
/// participant moves the robot) the device only takes commands.
pub struct RobotLinkPlugin {
    pub link: Arc<robot_link::RobotLink>,
    pub trigger_from_device: bool,
}

/// The robot link's state in the app.
#[derive(Resource)]
pub struct RobotLinkState {
    pub link: Arc<robot_link::RobotLink>,
    pub trigger_from_device: bool,
    /// Steps with no fresh state from the device (its trigger then counts as released).
    pub silent_steps: u64,
    pub commands: u64,
    /// The largest gap seen between the gantry's model (what the spray uses) and the device's
    /// reported position, m.
    pub max_gantry_gap_m: f32,
}

/// A state older than this is not the device's present.
const STATE_FRESH: std::time::Duration = std::time::Duration::from_millis(200);

impl Plugin for RobotLinkPlugin {
    fn build(&self, app: &mut App) {
        app.insert_resource(RobotLinkState {
            link: self.link.clone(),
            trigger_from_device: self.trigger_from_device,
            silent_steps: 0,
            commands: 0,
            max_gantry_gap_m: 0.0,
        })
        .add_systems(
            FixedUpdate,
            (
                robot_in.in_set(holospray::systems::IngestSystems::Sources),
                robot_out.in_set(holospray::systems::FrameSystems::Present),
            ),
        );
    }
}

fn robot_in(mut state: ResMut<RobotLinkState>, mut nozzles: Query<(&Nozzle, &mut UserTrigger)>) {
    let latest = state.link.latest().filter(|(_, at)| at.elapsed() < STATE_FRESH);
    if latest.is_none() {
        state.silent_steps += 1;
    }
    for (nozzle, mut trigger) in &mut nozzles {
        match latest {
            Some((s, _)) => {
                let gap = (s.gantry_m - nozzle.gantry_offset).abs();
                state.max_gantry_gap_m = state.max_gantry_gap_m.max(gap);
                if state.trigger_from_device {
                    trigger.0 = s.trigger;
                }
            }
            None if state.trigger_from_device => trigger.0 = false,
            None => {}
        }
    }
}

fn robot_out(
    mut state: ResMut<RobotLinkState>,
    nozzles: Query<(&Valve, &GantrySetpoint), With<Nozzle>>,
) {
    for (trigger, setpoint) in &nozzles {
        let g = if setpoint.0.is_finite() { setpoint.0 } else { 0.0 };
        state.link.send(robot::Command { valve: trigger.0, gantry_m: g });
        state.commands += 1;
    }
}
