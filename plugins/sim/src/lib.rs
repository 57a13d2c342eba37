#![doc = include_str!("../README.md")]

pub mod desk;
pub mod headset;
pub mod participant;

use bevy::math::{Isometry3d, Vec3A};
use bevy::prelude::*;
use holospray::components::*;
use holospray::convert::{from_parry, iso, to_parry};
use holospray::domain::rng::{Rng, Stream, stream};
use holospray::systems::{IngestSystems, interpolate_pose, spawn_scene};
use participant::{DoseView, Participant};
use rand::Rng as _;
use rand_distr::StandardNormal;
use std::collections::VecDeque;

/// The true pose of a tracked body (what the simulated world does; mocap measures it), with a
/// short history for sampling between steps: `(simulation time, world_T_body)`, newest last.
#[derive(Component, Debug, Clone, Default)]
pub struct GroundTruth {
    pub history: VecDeque<(f64, Isometry3d)>,
}

impl GroundTruth {
    /// Appends the pose at `t` (keeps the last 64).
    pub fn push(&mut self, t: f64, pose: Isometry3d) {
        self.history.push_back((t, pose));
        while self.history.len() > 64 {
            self.history.pop_front();
        }
    }

    /// The pose at `t`, interpolated between the bracketing entries (held at the ends).
    pub fn at(&self, t: f64) -> Option<Isometry3d> {
        let first = self.history.front()?;
        if t <= first.0 {
            return Some(first.1);
        }
        for w in self.history.iter().zip(self.history.iter().skip(1)) {
            let ((ta, a), (tb, b)) = (w.0, w.1);
            if t <= *tb {
                return Some(interpolate_pose(a, b, ((t - ta) / (tb - ta)) as f32));
            }
        }
        self.history.back().map(|e| e.1)
    }
}

/// The simulated mocap's per-body state.
#[derive(Component)]
pub struct SimMocapBody {
    rng: Rng,
    /// Index of the next sample on the mocap's own sample grid.
    next_index: i64,
    /// The body is invisible until this mocap time (a drop-out).
    dropout_until: f64,
}

/// Simulated motion capture for every tracked body.
pub struct SimMocapPlugin;

impl Plugin for SimMocapPlugin {
    fn build(&self, app: &mut App) {
        app.add_systems(Startup, attach_sim_mocap.after(spawn_scene))
            .add_systems(FixedUpdate, sample_mocap.in_set(IngestSystems::Sources));
    }
}

/// Gives every tracked body a ground truth (its spawn pose) and a mocap sampler.
pub fn attach_sim_mocap(
    mut commands: Commands,
    config: Res<RunConfig>,
    mut bodies: Query<(Entity, &TrackedBody, &Pose, &mut PoseSamples)>,
) {
    let c = &config.0;
    for (entity, body, pose, mut inbox) in &mut bodies {
        inbox.clock_offset = c.mocap.clock_offset_s;
        let mut truth = GroundTruth::default();
        truth.push(0.0, pose.0);
        commands.entity(entity).insert((
            truth,
            SimMocapBody {
                rng: stream(c.sim.seed, Stream::Mocap(body.id)),
                next_index: 0,
                dropout_until: f64::NEG_INFINITY,
            },
        ));
    }
}

/// Delivers every mocap sample that has arrived by this step: sample instants on the mocap's
/// own clock grid, the truth there plus noise, unless the body is in a drop-out.
pub fn sample_mocap(
    clock: Res<TrialClock>,
    config: Res<RunConfig>,
    mut bodies: Query<(&GroundTruth, &mut SimMocapBody, &mut PoseSamples)>,
) {
    let m = &config.0.mocap;
    let t = clock.t();
    for (truth, mut sim, mut inbox) in &mut bodies {
        loop {
            // On the mocap's nanosecond clock.
            let t_ns = (m.clock_offset_s * 1e9).round() as i64
                + (sim.next_index as f64 * 1e9 / m.rate_hz).round() as i64;
            let t_source = seconds_from_ns(t_ns);
            let t_sim = t_source - m.clock_offset_s;
            if t_sim + m.latency_s > t + 1e-12 {
                break;
            }
            sim.next_index += 1;
            if t_source < sim.dropout_until {
                continue;
            }
            if sim.rng.random_bool(m.dropout_probability.clamp(0.0, 1.0)) {
                let u: f64 = sim.rng.random_range(1e-9..1.0);
                sim.dropout_until = t_source - m.dropout_mean_s * u.ln();
                continue;
            }
            let Some(true_pose) = truth.at(t_sim) else {
                continue;
            };
            let mut g = || -> f32 { sim.rng.sample(StandardNormal) };
            let dp = Vec3::new(g(), g(), g()) * m.position_noise_m;
            let dr = Vec3::new(g(), g(), g()) * m.rotation_noise_rad;
            let noisy = Isometry3d {
                translation: true_pose.translation + Vec3A::from(dp),
                rotation: (Quat::from_scaled_axis(dr) * true_pose.rotation).normalize(),
            };
            inbox.samples.push_back(PoseSample { t_source, pose: noisy });
        }
    }
}

/// The simulated participant driving the robot.
#[derive(Default)]
pub struct SimParticipantPlugin {
    /// The participant's index in a study (its own random streams).
    pub participant: u32,
    /// Seed of the participant's traits (the same person in every trial of a study); `None`:
    /// the run's seed.
    pub traits_seed: Option<u64>,
}

impl Plugin for SimParticipantPlugin {
    fn build(&self, app: &mut App) {
        app.insert_resource(ParticipantIdentity {
            index: self.participant,
            traits_seed: self.traits_seed,
        })
        .add_systems(Startup, create_participant.after(attach_sim_mocap))
        .add_systems(
            FixedUpdate,
            drive_participant.in_set(IngestSystems::Sources).before(sample_mocap),
        );
    }
}

/// Which participant this run simulates.
#[derive(Resource, Debug, Clone, Copy)]
pub struct ParticipantIdentity {
    pub index: u32,
    pub traits_seed: Option<u64>,
}

/// The participant's state.
#[derive(Resource)]
pub struct SimParticipant(pub Participant);

/// Creates the participant with the robot's start pose in the mannequin's frame.
pub fn create_participant(
    mut commands: Commands,
    config: Res<RunConfig>,
    who: Res<ParticipantIdentity>,
    mannequin: Query<&Pose, With<Mannequin>>,
    nozzles: Query<&NozzlePose>,
) -> Result {
    let c = &config.0;
    let (p, forward) = nozzle_in_mannequin(&mannequin, &nozzles)?;
    let traits_seed = who.traits_seed.unwrap_or(c.sim.seed);
    let traits = participant::Traits::draw(
        &c.participant,
        &mut stream(traits_seed, Stream::Participant(who.index)),
    );
    let rng = stream(c.sim.seed, Stream::ParticipantMotion(who.index));
    commands.insert_resource(ParticipantInfo {
        index: who.index,
        traits_seed: who.traits_seed,
        traits: serde_json::to_value(traits).ok(),
    });
    commands.insert_resource(SimParticipant(Participant::new(
        &c.participant,
        traits,
        rng,
        to_parry(p),
        to_parry(-forward),
    )));
    Ok(())
}

/// Where the nozzle starts and the direction it sprays, in the mannequin's frame.
fn nozzle_in_mannequin(
    mannequin: &Query<&Pose, With<Mannequin>>,
    nozzles: &Query<&NozzlePose>,
) -> Result<(Vec3, Vec3), BevyError> {
    let to_local = mannequin.single()?.0.inverse();
    let nozzle = nozzles.iter().next().ok_or("no nozzle in the scene")?;
    let p = to_local * Vec3::from(nozzle.current.translation);
    Ok((p, to_local.rotation * (nozzle.current.rotation * Vec3::NEG_Z)))
}

struct TexelDoses<'a, 'w, 's, 'd> {
    index: &'a TexelIndex,
    doses: &'a Query<'w, 's, &'d Dose>,
}

impl DoseView for TexelDoses<'_, '_, '_, '_> {
    fn dose(&self, texel: u32) -> f32 {
        self.doses.get(self.index.entities[texel as usize]).map_or(0.0, |d| d.0)
    }
}

/// One participant step: the robot's true pose, the finger on the trigger, the stop request.
pub fn drive_participant(
    clock: Res<TrialClock>,
    surface: Res<MannequinSurface>,
    pattern: Res<TargetPattern>,
    index: Res<TexelIndex>,
    active: Res<ActiveAssist>,
    mut state: ResMut<TrialState>,
    mut participant: ResMut<SimParticipant>,
    doses: Query<&Dose>,
    mannequin: Query<&GroundTruth, With<Mannequin>>,
    robots: Query<(&mut GroundTruth, &Children), (With<Robot>, Without<Mannequin>)>,
    triggers: Query<(&Nozzle, &mut UserTrigger)>,
) -> Result {
    let t = clock.t();
    let Some(mannequin_pose) = mannequin.single()?.at(t) else {
        return Ok(());
    };
    let view = TexelDoses { index: &index, doses: &doses };
    let manual = active.0 == "manual";
    let view = participant::View {
        atlas: &surface.0.atlas,
        is_target: &pattern.is_target,
        t_dose: pattern.dose,
        doses: &view,
    };
    let action = participant.0.step(t, clock.dt, &view, manual);
    if action.done && state.phase == TrialPhase::Running && state.stop_request.is_none() {
        state.stop_request = Some(StopReason::ParticipantDone);
    }
    hold_tool(t, &mannequin_pose, &action, robots, triggers)
}

/// The robot driven from a desk (the mirror's mouse and keyboard) instead of the simulated
/// participant: whoever holds [`DeskInput`] says where to point, the stand-off, the tilt and
/// the trigger; [`desk::DeskHand`] moves the robot's ground truth there at a hand's pace. The
/// trial runs until the operator stops it or its time is up.
pub struct DeskDrivePlugin;

/// What the desk asks of the robot (written by the mirror each frame, read each step).
#[derive(Resource, Debug, Clone, Copy, Default)]
pub struct DeskInput(pub desk::DeskCommand);

/// The desk's hand.
#[derive(Resource, Debug, Clone, Copy)]
pub struct DeskHandState(pub desk::DeskHand);

impl Plugin for DeskDrivePlugin {
    fn build(&self, app: &mut App) {
        app.init_resource::<DeskInput>()
            .add_systems(Startup, create_desk_hand.after(attach_sim_mocap))
            .add_systems(
                FixedUpdate,
                drive_desk.in_set(IngestSystems::Sources).before(sample_mocap),
            );
    }
}

/// The desk's hand holds the tool where the robot starts.
pub fn create_desk_hand(
    mut commands: Commands,
    mannequin: Query<&Pose, With<Mannequin>>,
    nozzles: Query<&NozzlePose>,
) -> Result {
    let (p, f) = nozzle_in_mannequin(&mannequin, &nozzles)?;
    commands.insert_resource(ParticipantInfo {
        index: 0,
        traits_seed: None,
        traits: Some(serde_json::json!({ "driver": "desk" })),
    });
    commands.insert_resource(DeskHandState(desk::DeskHand::new(to_parry(p), to_parry(f))));
    Ok(())
}

/// One desk step: the robot's true pose and the trigger, from the desk's command.
pub fn drive_desk(
    clock: Res<TrialClock>,
    input: Res<DeskInput>,
    mut hand: ResMut<DeskHandState>,
    mannequin: Query<&GroundTruth, With<Mannequin>>,
    robots: Query<(&mut GroundTruth, &Children), (With<Robot>, Without<Mannequin>)>,
    triggers: Query<(&Nozzle, &mut UserTrigger)>,
) -> Result {
    let t = clock.t();
    let Some(mannequin_pose) = mannequin.single()?.at(t) else {
        return Ok(());
    };
    let action = hand.0.step(&input.0, clock.dt as f32);
    hold_tool(t, &mannequin_pose, &action, robots, triggers)
}

/// Puts the robot where `action` holds the nozzle (at gantry centre) and the finger on the
/// trigger: the robot's −Z along the spray direction, its +Y (the gantry) as near world up as
/// the direction allows.
fn hold_tool(
    t: f64,
    mannequin_pose: &Isometry3d,
    action: &participant::Action,
    mut robots: Query<(&mut GroundTruth, &Children), (With<Robot>, Without<Mannequin>)>,
    mut triggers: Query<(&Nozzle, &mut UserTrigger)>,
) -> Result {
    let (mut truth, children) = robots.single_mut()?;
    for child in children.iter() {
        if let Ok((nozzle, mut user)) = triggers.get_mut(child) {
            user.set_if_neq(UserTrigger(action.trigger));
            let forward = mannequin_pose.rotation * from_parry(action.forward);
            let nozzle_world = *mannequin_pose * from_parry(action.nozzle);
            let up = if forward.y.abs() > 0.95 { Vec3::Z } else { Vec3::Y };
            let rotation = Transform::IDENTITY.looking_to(forward, up).rotation;
            let origin = nozzle_world - rotation * nozzle.mount;
            truth.push(t, iso(origin, rotation));
        }
    }
    Ok(())
}

/// The simulated headset: a person doing the calibration walk for `walk_s` seconds, then
/// stepping up to the mannequin and watching its chest, the head turning a little; the mocap tracks the marker on the headset, the headset reports
/// its optical centre in its own drifting world frame ([`headset::HeadsetModel`]).
pub struct SimHeadsetPlugin {
    /// Seconds of calibration walk before the person stands still.
    pub walk_s: f64,
    /// Force a relocalisation of the headset's world frame at this time.
    pub jump_at: Option<f64>,
}

impl Default for SimHeadsetPlugin {
    fn default() -> Self {
        Self { walk_s: 15.0, jump_at: None }
    }
}

/// The simulated headset's state and hidden truth.
#[derive(Resource)]
pub struct SimHeadset {
    pub model: headset::HeadsetModel,
    /// Its client on the headset link: its poses go in through the link's core like a real
    /// headset's, and it holds what the core sent it (what the wearer would see).
    pub client: std::sync::Arc<holospray_headset::sim_client::SimClient>,
    pub walk_s: f64,
    /// Where the wearer stands after the walk ([`spraying_stance`]).
    pub stance: holospray_calibration::se3::Pose,
}

/// Seconds the wearer takes from the walk's end to the mannequin.
pub const STEP_UP_S: f64 = 3.0;

/// Where the wearer stands to spray and what they look at: 1 m in front of the mannequin and
/// 0.25 m to its left, eyes at 1.65 m, on its chest (a person holding the robot watches the
/// surface they spray).
pub fn spraying_stance(config: &holospray::config::Config) -> holospray_calibration::se3::Pose {
    use nalgebra::{Point3, UnitQuaternion, Vector3};
    let m = &config.mannequin;
    let yaw = UnitQuaternion::from_axis_angle(&Vector3::y_axis(), (m.yaw_deg as f64).to_radians());
    let origin = Vector3::new(m.position[0] as f64, m.position[1] as f64, m.position[2] as f64);
    let chest = origin + yaw * Vector3::new(0.0, 0.3, 0.0);
    let mut eye = origin + yaw * Vector3::new(0.25, 0.0, 1.0);
    eye.y = 1.65;
    // −Z toward the chest, Y up.
    let view =
        nalgebra::Isometry3::look_at_rh(&Point3::from(eye), &Point3::from(chest), &Vector3::y());
    view.inverse()
}

/// Where the optical centre truly is at `t`: the calibration walk for `walk_s` seconds, then
/// [`STEP_UP_S`] stepping up to `stance`, then standing there turning the head slowly (±10°
/// left-right, ±5° up-down).
pub fn walk_then_stand(
    walk_s: f64,
    stance: &holospray_calibration::se3::Pose,
    t: f64,
) -> holospray_calibration::se3::Pose {
    use headset::{Walk, head_pose};
    if t <= walk_s {
        return head_pose(Walk::Calibration, t);
    }
    let s = t - walk_s;
    let end = head_pose(Walk::Calibration, walk_s);
    let sway = nalgebra::UnitQuaternion::from_euler_angles(
        5f64.to_radians() * (0.7 * s).sin(),
        10f64.to_radians() * (0.5 * s).sin(),
        0.0,
    );
    // Smoothstep from the walk's end to the stance (no jump for the mocap's filters to see).
    let a = (s / STEP_UP_S).clamp(0.0, 1.0);
    let a = a * a * (3.0 - 2.0 * a);
    let p = end.translation.vector.lerp(&stance.translation.vector, a);
    let q = end.rotation.slerp(&stance.rotation, a);
    holospray_calibration::se3::Pose::from_parts(nalgebra::Translation3::from(p), q * sway)
}

impl Plugin for SimHeadsetPlugin {
    fn build(&self, app: &mut App) {
        let config = app.world().resource::<RunConfig>().0.clone();
        let mut model =
            headset::HeadsetModel::new(&config, stream(config.sim.seed, Stream::Headset));
        if let Some(t) = self.jump_at {
            model.force_jump_at(t);
        }
        let stance = spraying_stance(&config);
        let client = std::sync::Arc::new(holospray_headset::sim_client::SimClient::new());
        app.add_plugins(holospray_headset::HeadsetLinkPlugin {
            transport: client.clone(),
            token: String::new(),
        });
        app.insert_resource(SimHeadset { model, client, walk_s: self.walk_s, stance })
            .add_systems(
                Startup,
                holospray::systems::spawn_headset.after(spawn_scene).before(attach_sim_mocap),
            )
            .add_systems(
                FixedUpdate,
                (
                    drive_headset
                        .in_set(IngestSystems::Sources)
                        .before(sample_mocap)
                        .before(holospray_headset::receive),
                    report_alignment_error.in_set(holospray::systems::FrameSystems::Score),
                ),
            );
    }
}

/// Moves the headset marker's ground truth and hands the headset's own reports to its client
/// on the link (the link's core puts them in the headset's inbox, as a real headset's).
pub fn drive_headset(
    clock: Res<TrialClock>,
    mut sim: ResMut<SimHeadset>,
    mut headsets: Query<&mut GroundTruth, With<Headset>>,
) {
    let t = clock.t();
    let Ok(mut truth) = headsets.single_mut() else { return };
    let (walk_s, stance) = (sim.walk_s, sim.stance);
    let marker = walk_then_stand(walk_s, &stance, t) * sim.model.t_ro.inverse();
    truth.push(t, holospray::convert::iso_from_na(&marker));
    for r in sim.model.advance(t, |t| walk_then_stand(walk_s, &stance, t)) {
        let (p, q) =
            holospray::convert::iso_parts(&holospray::convert::iso_from_na(&r.sample.pose));
        sim.client.report(r.sample.t, holospray_headset::protocol::WirePose { p, q });
    }
}

/// Simulation only: the registered hologram's error against the headset's true world frame.
pub fn report_alignment_error(sim: Res<SimHeadset>, mut alignment: ResMut<WorldAlignment>) {
    if let Some(t_ho) = alignment.t_ho {
        let (mm, mrad) =
            headset::hologram_error(&holospray::convert::iso_to_na(&t_ho), &sim.model.t_ho);
        alignment.quality.error_mm = Some(mm);
        alignment.quality.error_mrad = Some(mrad);
    }
}
