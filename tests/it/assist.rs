//! The assistance modes through the app: semi_auto's valve, auto's gantry, a mode from outside.

use crate::common::*;
use bevy::prelude::*;
use holospray::components::*;
use holospray::domain::surface::Surface;
use holospray_app::Scene;
use std::sync::Arc;

/// A 1 m plane, 128² atlas; target texels where `target(x, y)`.
fn plane(target: fn(f32, f32) -> bool) -> Scene {
    let surface = Arc::new(Surface::new(square_mesh(), 128).unwrap());
    let is_target =
        surface.atlas.texels.iter().map(|t| target(t.position[0], t.position[1])).collect();
    Scene {
        surface,
        pattern: TargetPattern { name: "test".into(), is_target, dose: 20.0, resampled_from: None },
    }
}

fn config(mode: &str) -> holospray::config::Config {
    let mut c = config_at_origin();
    c.mannequin.atlas_size = 128;
    c.assist.mode = mode.into();
    c
}

/// Sets every texel's dose (entities and mirror) with `dose(is_target)`.
fn preset(app: &mut App, dose: fn(bool) -> f32) {
    let w = app.world_mut();
    let mut q = w.query::<(&Texel, &TargetDose, &mut Dose)>();
    let mut mirror = vec![0.0; w.resource::<TexelIndex>().entities.len()];
    for (t, target, mut d) in q.iter_mut(w) {
        d.0 = dose(target.0 > 0.0);
        mirror[t.index as usize] = d.0;
    }
    w.insert_resource(DoseMirror(mirror));
}

fn valve_open_fraction(app: &mut App, steps: usize) -> f64 {
    let mut open = 0;
    for _ in 0..steps {
        app.update();
        let w = app.world_mut();
        open += w.query::<&Valve>().single(w).unwrap().0 as usize;
    }
    open as f64 / steps as f64
}

#[test]
fn semi_auto_opens_over_a_dry_target_and_stays_shut_over_a_full_one_or_over_skin() {
    let nozzle = |_| robot_with_nozzle_at(Vec3::new(0.5, 0.5, 0.15));
    // Dry target everywhere: opens (after the first step, which has no pose yet).
    let mut app =
        scripted_app(&config("semi_auto"), &plane(|_, _| true), Script::still(nozzle, |_| true));
    let dry = valve_open_fraction(&mut app, 12);
    assert!(dry > 0.8, "open {dry:.2} of the time over a dry target");
    // The same target, already at its dose: stays shut.
    let mut app =
        scripted_app(&config("semi_auto"), &plane(|_, _| true), Script::still(nozzle, |_| true));
    app.update();
    preset(&mut app, |_| 20.0);
    assert_eq!(valve_open_fraction(&mut app, 12), 0.0, "a full target");
    // Skin (no target anywhere): stays shut.
    let mut app =
        scripted_app(&config("semi_auto"), &plane(|_, _| false), Script::still(nozzle, |_| true));
    assert_eq!(valve_open_fraction(&mut app, 12), 0.0, "skin");
    // The person's trigger is an enable: released, nothing sprays over the dry target.
    let mut app =
        scripted_app(&config("semi_auto"), &plane(|_, _| true), Script::still(nozzle, |_| false));
    assert_eq!(valve_open_fraction(&mut app, 12), 0.0, "trigger released");
    // Unless configured otherwise.
    let mut c = config("semi_auto");
    c.assist.trigger_enables = false;
    let mut app = scripted_app(&c, &plane(|_, _| true), Script::still(nozzle, |_| false));
    assert!(valve_open_fraction(&mut app, 12) > 0.8);
}

#[test]
fn auto_moves_the_nozzle_toward_an_unfilled_strip_beside_the_aim_point() {
    // The nozzle aims at y = 0.50; the only target is a strip 2–5 cm above (the gantry is the
    // robot's +Y, here world up). A strip below instead makes it go down.
    for (strip, sign) in [((0.52, 0.55), 1.0f32), ((0.45, 0.48), -1.0)] {
        let scene = if sign > 0.0 {
            plane(|_, y| (0.52..0.55).contains(&y))
        } else {
            plane(|_, y| (0.45..0.48).contains(&y))
        };
        let c = config("auto");
        let nozzle = |_| robot_with_nozzle_at(Vec3::new(0.5, 0.5, 0.15));
        let mut app = scripted_app(&c, &scene, Script::still(nozzle, |_| true));
        let (travel, vmax) = (c.nozzle.gantry_travel_m, c.nozzle.gantry_max_speed_m_per_s);
        let mut last = 0.0f32;
        for _ in 0..60 {
            app.update();
            let w = app.world_mut();
            let n = *w.query::<&Nozzle>().single(w).unwrap();
            assert!(n.gantry_offset.abs() <= 0.5 * travel + 1e-6, "beyond the travel");
            assert!(
                (n.gantry_offset - last).abs() <= vmax / 120.0 + 1e-6,
                "faster than the gantry"
            );
            last = n.gantry_offset;
        }
        assert!(sign * last > 0.02, "strip {strip:?}: the gantry went to {last:.4} m");
        // And it sprayed for the strip: with the spot (σ ≈ 1.6 cm) on a 3 cm strip, a good part
        // lands on it — from the gantry's centre it would be a tenth.
        let surface = app.world().resource::<MannequinSurface>().0.clone();
        let doses = doses(&mut app);
        let (mut on, mut off) = (0.0f64, 0.0f64);
        let pattern = app.world().resource::<TargetPattern>().clone();
        for ((t, d), target) in surface.atlas.texels.iter().zip(&doses).zip(&pattern.is_target) {
            let v = *d as f64 * t.area as f64;
            if *target { on += v } else { off += v }
        }
        assert!(on / (on + off) > 0.3, "on the strip {on:.5} mL, beside it {off:.5} mL");
    }
}

/// A mode written outside the library: it sprays whenever the trigger is held but only every
/// other step (half the flow), nozzle at centre.
struct HalfFlow;

impl Plugin for HalfFlow {
    fn build(&self, app: &mut App) {
        use holospray::systems::{AssistAppExt, AssistSystems, assist_is};
        app.register_assist_mode("half_flow", "test: valve on every other step").add_systems(
            FixedUpdate,
            (|clock: Res<TrialClock>,
              mut q: Query<(&UserTrigger, &mut Valve, &mut GantrySetpoint)>| {
                for (u, mut t, mut s) in &mut q {
                    t.0 = u.0 && clock.step.is_multiple_of(2);
                    s.0 = 0.0;
                }
            })
            .in_set(AssistSystems::Mode)
            .run_if(assist_is("half_flow")),
        );
    }
}

#[test]
fn a_mode_from_outside_is_added_with_one_line_and_takes_effect_mid_trial() {
    let config = {
        let mut c = holospray::config::Config::default();
        c.sim.max_duration_s = 8.0;
        c
    };
    let scene = holospray_app::load_scene(&config).unwrap();
    let mut app = holospray_app::core_app(&config, &scene);
    app.add_plugins((
        holospray_sim::SimMocapPlugin,
        holospray_sim::SimParticipantPlugin::default(),
    ));
    app.add_plugins(HalfFlow); // the one line
    holospray_app::finish_headless(&mut app);
    let registry = app.world().resource::<AssistRegistry>().clone();
    assert!(registry.modes.iter().any(|m| m.name == "half_flow"));
    // Manual until the participant sprays, then switch.
    let mut switched_at = None;
    let mut pattern = Vec::new();
    for _ in 0..(8.0 * 120.0) as usize {
        app.update();
        let w = app.world_mut();
        let user = w.query::<&UserTrigger>().single(w).unwrap().0;
        let valve = w.query::<&Valve>().single(w).unwrap().0;
        let step = w.resource::<TrialClock>().step;
        if switched_at.is_none() && user {
            w.insert_resource(ActiveAssist("half_flow".into()));
            switched_at = Some(step);
            continue;
        }
        if switched_at.is_some() && user {
            pattern.push((step, valve));
        }
    }
    assert!(switched_at.is_some(), "the participant pressed the trigger");
    assert!(pattern.len() > 50);
    // From the very next step the valve follows the new mode: open exactly on even steps.
    assert!(pattern.iter().all(|&(s, v)| v == s.is_multiple_of(2)), "{:?}", &pattern[..6]);
}
