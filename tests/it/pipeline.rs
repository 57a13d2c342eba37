//! The frame pipeline through the ECS: schedule, spray, deposition, limits.

use crate::common::*;
use bevy::math::Isometry3d;
use bevy::prelude::*;
use holospray::components::*;
use holospray::convert::iso;
use holospray::domain::spray::{centre_line_dose, centre_line_dose_truncated};
use holospray::systems::{AssistAppExt, AssistSystems, FrameSystems, assist_is};

#[derive(Resource, Default)]
struct Order(Vec<&'static str>);

#[test]
fn one_fixed_step_per_update_through_the_sets_in_order() {
    let config = config_at_origin();
    let scene = square_scene(8, 20.0);
    let mut app = holospray_app::core_app(&config, &scene);
    app.init_resource::<Order>();
    for (set, name) in [
        (FrameSystems::Present, "present"),
        (FrameSystems::Ingest, "ingest"),
        (FrameSystems::Score, "score"),
        (FrameSystems::Calibrate, "calibrate"),
        (FrameSystems::Deposit, "deposit"),
        (FrameSystems::Assist, "assist"),
        (FrameSystems::Spray, "spray"),
    ] {
        app.add_systems(FixedUpdate, (move |mut o: ResMut<Order>| o.0.push(name)).in_set(set));
    }
    holospray_app::finish_headless(&mut app);
    // Bevy's first update starts the clock (no time passes); every update after it is one step.
    app.update();
    let first = app.world().resource::<TrialClock>().step;
    assert_eq!(first, 0);
    for n in 1..=5u64 {
        app.update();
        assert_eq!(app.world().resource::<TrialClock>().step, n);
    }
    let order = &app.world().resource::<Order>().0;
    assert_eq!(order.len(), 35);
    assert_eq!(
        &order[..7],
        &["ingest", "calibrate", "assist", "spray", "deposit", "score", "present"]
    );
}

#[test]
fn a_particle_fired_at_a_known_point_lands_in_the_known_texel() {
    let mut config = config_at_origin();
    // A cone so narrow that every particle flies along the axis.
    config.nozzle.cone_half_angle_deg = 1e-4;
    let scene = square_scene(8, 20.0);
    let script = Script::still(|_| robot_with_nozzle_at(Vec3::new(0.30, 0.80, 0.25)), |t| t < 0.03);
    let mut app = scripted_app(&config, &scene, script);
    for _ in 0..30 {
        app.update();
        assert_conserved(&mut app);
    }
    let ledger = *app.world().resource::<VolumeLedger>();
    assert!(ledger.particles_emitted > 100, "{ledger:?}");
    assert_eq!(ledger.particles_landed, ledger.particles_emitted);
    let surface = app.world().resource::<MannequinSurface>().0.clone();
    let doses = doses(&mut app);
    for (t, d) in surface.atlas.texels.iter().zip(&doses) {
        if (t.ix, t.iy) == (2, 1) {
            let expect = (ledger.emitted / t.area as f64) as f32;
            assert!((d - expect).abs() < 1e-4 * expect, "texel (2,1) holds {d}, expected {expect}");
        } else {
            assert_eq!(*d, 0.0, "texel ({}, {}) got liquid", t.ix, t.iy);
        }
    }
}

#[test]
fn centre_line_dose_of_one_pass_matches_the_relation() {
    // One pass at v = 0.15 m/s from h = 0.15 m over a plane, defaults Q = 0.12 mL/s, α = 12°.
    let mut config = config_at_origin();
    config.mannequin.atlas_size = 256;
    let scene = square_scene(256, 20.0);
    let script = Script::still(
        |t| robot_with_nozzle_at(Vec3::new(0.2 + 0.15 * t as f32, 0.5, 0.15)),
        |t| t < 4.0,
    );
    let mut app = scripted_app(&config, &scene, script);
    for _ in 0..(4.2 * 120.0) as usize {
        app.update();
    }
    assert_conserved(&mut app);
    let surface = app.world().resource::<MannequinSurface>().0.clone();
    let doses = doses(&mut app);
    // Texels whose centre is on the centre line (y = 0.5 ± 2 mm), away from the pass's ends.
    let line: Vec<f32> = surface
        .atlas
        .texels
        .iter()
        .zip(&doses)
        .filter(|(t, _)| (t.position[1] - 0.5).abs() < 0.002 && (0.4..0.6).contains(&t.position[0]))
        .map(|(_, d)| *d)
        .collect();
    assert!(line.len() > 80, "{} texels on the line", line.len());
    let mean = line.iter().map(|&d| d as f64).sum::<f64>() / line.len() as f64;
    let truncated = centre_line_dose_truncated(0.12, 0.15, 0.15, 12f64.to_radians());
    let simple = centre_line_dose(0.12, 0.15, 0.15, 12f64.to_radians());
    eprintln!(
        "centre line: {mean:.2} mL/m² measured over {} texels; {truncated:.2} predicted \
         (truncated cone), {simple:.2} by Q/(v·√(2π)·σ_r)",
        line.len()
    );
    assert!(
        (mean / truncated - 1.0).abs() < 0.04,
        "centre line {mean:.2} mL/m², expected {truncated:.2}"
    );
    // The task's rule of thumb: about T = 20 mL/m² along the centre line.
    assert!(
        (mean / simple - 1.0).abs() < 0.15,
        "centre line {mean:.2} vs Q/(v√(2π)σ_r) = {simple:.2}"
    );
    assert!((mean - 20.0).abs() < 4.0);
}

#[test]
fn a_moving_mannequin_is_followed_and_nothing_is_lost() {
    let mut config = config_at_origin();
    config.mannequin.atlas_size = 64;
    let scene = square_scene(64, 20.0);
    let script = Script {
        // The nozzle stays put in the world, 15 cm in front of the plane's middle.
        robot: |_| robot_with_nozzle_at(Vec3::new(0.5, 0.5, 0.15)),
        // The plane slides along x at 0.2 m/s.
        mannequin: |t| iso(Vec3::new(0.2 * t as f32, 0.0, 0.0), Quat::IDENTITY),
        trigger: |t| t < 1.0,
        robot_visible: |_| true,
    };
    let mut app = scripted_app(&config, &scene, script);
    for _ in 0..130 {
        app.update();
        assert_conserved(&mut app);
    }
    let epoch = app.world().resource::<holospray_deposition::CastFrame>().epoch;
    assert!(epoch > 50, "the moving mannequin made only {epoch} recasts");
    let ledger = *app.world().resource::<VolumeLedger>();
    assert_eq!(ledger.particles_landed + ledger.particles_missed, ledger.particles_emitted);
    assert_eq!(ledger.particles_missed, 0, "every particle aimed at the plane lands on it");
    // In the plane's frame the spray spot travels from x = 0.5 to x = 0.3: a streak.
    let surface = app.world().resource::<MannequinSurface>().0.clone();
    let doses = doses(&mut app);
    let (mut lo, mut hi) = (f32::MAX, f32::MIN);
    for (t, d) in surface.atlas.texels.iter().zip(&doses) {
        if *d > 5.0 && (t.position[1] - 0.5).abs() < 0.01 {
            lo = lo.min(t.position[0]);
            hi = hi.max(t.position[0]);
        }
    }
    assert!(lo < 0.33 && lo > 0.25 && hi > 0.47 && hi < 0.55, "streak from {lo} to {hi}");
}

#[test]
fn the_valve_stays_shut_while_the_robot_is_stale() {
    let config = config_at_origin();
    let scene = square_scene(8, 20.0);
    let script = Script {
        robot: |_| robot_with_nozzle_at(Vec3::new(0.5, 0.5, 0.15)),
        mannequin: |_| Isometry3d::IDENTITY,
        trigger: |_| true,
        // The mocap loses the robot from 0.5 s to 1.0 s.
        robot_visible: |t| !(0.5..1.0).contains(&t),
    };
    let mut app = scripted_app(&config, &scene, script);
    let mut open_while_stale = 0;
    let mut stale_steps = 0;
    for _ in 0..150 {
        app.update();
        let w = app.world_mut();
        let stale = w.query_filtered::<&Tracking, With<Robot>>().single(w).unwrap().stale;
        let open = w.query::<&Valve>().single(w).unwrap().0;
        stale_steps += stale as u32;
        open_while_stale += (stale && open) as u32;
    }
    // Stale after max_gap_s = 0.1 s without samples, until they come back: ~0.4 s.
    assert!((40..=55).contains(&stale_steps), "{stale_steps} stale steps");
    assert_eq!(open_while_stale, 0);
    let dropouts =
        app.world_mut().query::<&Tracking>().iter(app.world()).map(|t| t.dropouts).sum::<u32>();
    assert_eq!(dropouts, 1);
}

/// A mode defined here, outside the library: it asks for an impossible gantry position.
struct GreedyGantry;

impl Plugin for GreedyGantry {
    fn build(&self, app: &mut App) {
        app.register_assist_mode(
            "greedy_gantry",
            "test: the gantry as far up as it goes, valve as the user",
        )
        .add_systems(
            FixedUpdate,
            (|mut q: Query<(&UserTrigger, &mut Valve, &mut GantrySetpoint)>| {
                for (u, mut t, mut s) in &mut q {
                    t.0 = u.0;
                    s.0 = 1.0;
                }
            })
            .in_set(AssistSystems::Mode)
            .run_if(assist_is("greedy_gantry")),
        );
    }
}

#[test]
fn no_mode_can_exceed_the_gantry_travel_or_speed() {
    let config = config_at_origin();
    let scene = square_scene(8, 20.0);
    let mut app = holospray_app::core_app(&config, &scene);
    app.add_plugins(GreedyGantry);
    holospray_app::check_mode(&app, "greedy_gantry").unwrap();
    app.insert_resource(ActiveAssist("greedy_gantry".into()));
    holospray_app::finish_headless(&mut app);
    let (travel, vmax) = (config.nozzle.gantry_travel_m, config.nozzle.gantry_max_speed_m_per_s);
    let dt = 1.0 / 120.0;
    let mut last = 0.0f32;
    for _ in 0..60 {
        app.update();
        let w = app.world_mut();
        let n = *w.query::<&Nozzle>().single(w).unwrap();
        assert!(n.gantry_offset <= 0.5 * travel + 1e-6);
        assert!(
            n.gantry_offset - last <= vmax * dt + 1e-6,
            "moved {} in a step",
            n.gantry_offset - last
        );
        last = n.gantry_offset;
    }
    assert!((last - 0.5 * travel).abs() < 1e-6, "reached the end of travel: {last}");
    // Back to manual mid-run: the gantry returns toward centre from the next step.
    app.insert_resource(ActiveAssist("manual".into()));
    app.update();
    let w = app.world_mut();
    let n = *w.query::<&Nozzle>().single(w).unwrap();
    assert!(n.gantry_offset < last);
}
