//! Driving the robot from the desk (a trial whose driver is [`crate::Driver::Desk`]): the
//! cursor over the mannequin is where the nozzle points (the robot keeps the stand-off along
//! the surface normal there), the keyboard sets the stand-off and the tilt, and Space or the
//! panel's button is the trigger. What the desk asks goes into the trial's
//! [`holospray_sim::DeskInput`] before the frame's steps; the trial's own
//! [`holospray_sim::desk::DeskHand`] moves the robot there at a hand's pace.

use crate::runner::TrialRunner;
use crate::shared::{DeskControls, MirrorCamera, PointerOverUi, Shown};
use bevy::prelude::*;
use holospray::components::MannequinSurface;
use holospray::convert::to_parry;
use holospray_sim::DeskInput;
use holospray_sim::desk::{MAX_TILT, STANDOFF_RANGE, aim_at};

/// Stand-off change per second with Q / E held, metres.
const STANDOFF_RATE: f32 = 0.1;
/// Tilt change per second with an arrow key held, radians (45°/s).
const TILT_RATE: f32 = std::f32::consts::FRAC_PI_4;

/// Reads the mouse and keyboard and writes the desk's command into the trial.
pub(crate) fn desk_input(
    mut runner: NonSendMut<TrialRunner>,
    mut controls: ResMut<DeskControls>,
    keys: Res<ButtonInput<KeyCode>>,
    buttons: Res<ButtonInput<MouseButton>>,
    time: Res<Time<Real>>,
    over_ui: Res<PointerOverUi>,
    shown: Res<Shown>,
    camera: Query<(&Camera, &Transform), With<MirrorCamera>>,
    window: Query<&Window, With<bevy::window::PrimaryWindow>>,
) {
    if !runner.is_desk_trial() {
        controls.hovering = false;
        return;
    }
    let dt = time.delta_secs().min(0.1);
    if !over_ui.keyboard {
        controls.key = keys.pressed(KeyCode::Space);
        let axis = |minus: KeyCode, plus: KeyCode| {
            keys.pressed(plus) as i32 as f32 - keys.pressed(minus) as i32 as f32
        };
        controls.standoff_m += axis(KeyCode::KeyQ, KeyCode::KeyE) * STANDOFF_RATE * dt;
        controls.tilt[0] += axis(KeyCode::ArrowDown, KeyCode::ArrowUp) * TILT_RATE * dt;
        controls.tilt[1] += axis(KeyCode::ArrowLeft, KeyCode::ArrowRight) * TILT_RATE * dt;
        if keys.just_pressed(KeyCode::KeyR) {
            controls.tilt = [0.0, 0.0];
        }
    } else {
        controls.key = false;
    }
    controls.standoff_m = controls.standoff_m.clamp(STANDOFF_RANGE[0], STANDOFF_RANGE[1]);
    controls.tilt = controls.tilt.map(|a| a.clamp(-MAX_TILT, MAX_TILT));

    // The cursor aims while no mouse button is held (a drag turns the view instead).
    controls.hovering = false;
    let free = !over_ui.pointer && !buttons.get_pressed().any(|_| true);
    if let (true, Ok((cam, transform)), Ok(w), Some(mannequin)) =
        (free, camera.single(), window.single(), shown.mannequin)
        && let Some(cursor) = w.cursor_position()
        && let Ok(ray) = cam.viewport_to_world(&GlobalTransform::from(*transform), cursor)
    {
        let to_local = mannequin.inverse();
        let origin = to_local * ray.origin;
        let dir = to_local.rotation * Vec3::from(ray.direction);
        let surface = runner.world().resource::<MannequinSurface>().0.clone();
        if let Some(aim) = aim_at(&surface, to_parry(origin), to_parry(dir)) {
            controls.aim = Some(aim);
            controls.hovering = true;
        }
    }
    let command = controls.command();
    if let Some(mut input) = runner.app.world_mut().get_resource_mut::<DeskInput>() {
        input.0 = command;
    }
}

/// Where the desk points, drawn on the mannequin (a ring on the surface, the spray axis).
pub(crate) fn draw_aim(
    mut gizmos: Gizmos,
    runner: NonSend<TrialRunner>,
    controls: Res<DeskControls>,
    shown: Res<Shown>,
) {
    if !runner.is_desk_trial() {
        return;
    }
    let (Some(aim), Some(m)) = (controls.aim, shown.mannequin) else { return };
    let point = m * holospray::convert::from_parry(aim.point);
    let normal = m.rotation * holospray::convert::from_parry(aim.normal);
    let colour = if controls.trigger() {
        Color::srgb(0.3, 0.8, 1.0)
    } else if controls.hovering {
        Color::srgb(1.0, 1.0, 1.0)
    } else {
        Color::srgb(0.6, 0.6, 0.6)
    };
    let rotation = Quat::from_rotation_arc(Vec3::Z, normal.normalize_or(Vec3::Z));
    gizmos.circle(Isometry3d::new(point + normal * 0.002, rotation), 0.02, colour);
    let (goal, forward) = controls.command().goal(&aim);
    let goal = m * holospray::convert::from_parry(goal);
    let forward = m.rotation * holospray::convert::from_parry(forward);
    gizmos.line(goal, goal + forward * controls.standoff_m, colour.with_alpha(0.6));
}

/// The desk's systems: the mouse and keyboard read into the trial, the aim drawn over the view.
pub(crate) fn plugin(app: &mut App) {
    use crate::shared::MirrorSystems;
    app.add_systems(Update, desk_input.in_set(MirrorSystems::Input))
        .add_systems(Update, draw_aim.in_set(MirrorSystems::Overlay));
}
