//! `Startup`: the mannequin with its texels, and the robot with its nozzle.

use crate::components::*;
use crate::convert::{iso, vec3};
use crate::domain::metrics::{in_bbox, target_bbox};
use crate::domain::reward::squared_error;
use bevy::math::Isometry3d;
use bevy::prelude::*;

/// Tracked-body ids of the scene.
pub const MANNEQUIN_ID: u32 = 1;
pub const ROBOT_ID: u32 = 2;
pub const HEADSET_ID: u32 = 3;
pub const VALIDATION_ID: u32 = 4;

/// Spawns the placement check's tracked object (`[placement] object`, its name). Added by
/// whichever source tracks it (the lab's motion capture when its bodies name it, a replay of
/// a recording that has it), at `Startup` after [`spawn_scene`].
pub fn spawn_validation_object(mut commands: Commands, config: Res<RunConfig>) {
    commands.spawn((
        TrackedBody { id: VALIDATION_ID, name: config.0.placement.object.clone() },
        ValidationObject,
        Pose(Isometry3d::IDENTITY),
        PoseHistory::default(),
        PoseSamples::default(),
        Tracking::default(),
        Arrivals::default(),
    ));
}

/// Spawns the headset's tracked body (the marker on the headset) with its inbox for the
/// headset's own reports. Added by whichever plugin brings a headset (simulated or live), at
/// `Startup` after [`spawn_scene`].
pub fn spawn_headset(mut commands: Commands) {
    commands.spawn((
        TrackedBody { id: HEADSET_ID, name: "headset".into() },
        Headset,
        Pose(Isometry3d::IDENTITY),
        PoseHistory::default(),
        PoseSamples::default(),
        Tracking::default(),
        Arrivals::default(),
        HeadsetPose::default(),
        RecentSamples::default(),
    ));
}

/// Spawns the mannequin body, one entity per covering texel, and the robot with its nozzle.
pub fn spawn_scene(world: &mut World) {
    let config = world.resource::<RunConfig>().0.clone();
    let surface = world.resource::<MannequinSurface>().0.clone();
    let pattern = world.resource::<TargetPattern>().clone();
    let t_dose = pattern.dose;

    let m = &config.mannequin;
    let mannequin_pose = iso(vec3(m.position), Quat::from_rotation_y(m.yaw_deg.to_radians()));
    world.spawn((
        TrackedBody { id: MANNEQUIN_ID, name: "mannequin".into() },
        Mannequin,
        Pose(mannequin_pose),
        PoseHistory::default(),
        PoseSamples::default(),
        Tracking::default(),
        Arrivals::default(),
    ));

    let atlas = &surface.atlas;
    let bbox = target_bbox(atlas, &pattern.is_target);
    // metrics.json's series: 10 samples a second.
    let series = ScoreSeries::new(ScoreSeries::every_for(config.sim.timestep_hz, 10.0));
    let mut score = TaskScore { bbox, series, ..default() };
    let texels: Vec<_> = atlas
        .texels
        .iter()
        .zip(&pattern.is_target)
        .enumerate()
        .map(|(k, (t, &is_target))| {
            let inside = bbox.is_some_and(|b| in_bbox(&b, t.ix, t.iy));
            let se = squared_error(0.0, is_target, t_dose);
            score.n_target += is_target as usize;
            if inside {
                score.n_bbox += 1;
                score.squared_error_sum += se as f64;
            }
            (
                Texel {
                    index: k as u32,
                    cell: UVec2::new(t.ix, t.iy),
                    position: vec3(t.position),
                    normal: vec3(t.normal),
                    area: t.area,
                },
                Dose(0.0),
                TargetDose(if is_target { t_dose } else { 0.0 }),
                TexelScore { reward: 0.0, squared_error: se, covered: false, in_bbox: inside },
                TexelColour(crate::domain::colour::dose_colour(0.0, is_target, t_dose)),
            )
        })
        .collect();
    let entities: Vec<Entity> = world.spawn_batch(texels).collect();
    world.insert_resource(DoseMirror(vec![0.0; entities.len()]));
    world.insert_resource(TexelIndex { entities });
    world.insert_resource(score);

    // The robot rests half a metre in front of the mannequin's chest, pointing at it.
    let chest = mannequin_pose * Vec3::new(0.0, 0.3, 0.0);
    let rest = mannequin_pose * Vec3::new(0.0, 0.3, 0.5);
    let robot_pose =
        iso(rest, Transform::from_translation(rest).looking_at(chest, Vec3::Y).rotation);
    let n = &config.nozzle;
    let robot = world
        .spawn((
            TrackedBody { id: ROBOT_ID, name: "robot".into() },
            Robot,
            Pose(robot_pose),
            PoseHistory::default(),
            PoseSamples::default(),
            Tracking::default(),
            Arrivals::default(),
        ))
        .id();
    let nozzle_pose = robot_pose * iso(vec3(n.mount_offset_m), Quat::IDENTITY);
    world.spawn((
        Nozzle {
            gantry_offset: 0.0,
            travel: n.gantry_travel_m,
            max_speed: n.gantry_max_speed_m_per_s,
            cone_half_angle: n.cone_half_angle_deg.to_radians(),
            flow_rate: n.flow_rate_ml_per_s,
            mount: vec3(n.mount_offset_m),
        },
        Valve(false),
        UserTrigger(false),
        GantrySetpoint(0.0),
        NozzlePose { current: nozzle_pose, previous: nozzle_pose, tracked: false },
        ChildOf(robot),
    ));
}
