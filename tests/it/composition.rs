//! Every trial composition [`TrialSetup`] can express, built through [`TrialPlugins`] and
//! stepped; parts swapped with `.set` and `.disable().add`.

use bevy::prelude::*;
use holospray::components::*;
use holospray::config::{Config, RobotLinkConfig, VrpnConfig};
use holospray_app::{
    Actuator, Mover, RealHeadset, SimHeadset, Source, TrialSetup, lab_links, load_scene, output,
    run_to_end,
};
use std::sync::Arc;

fn short() -> Config {
    let mut c = Config::default();
    c.sim.max_duration_s = 2.0;
    c.mannequin.atlas_size = 64;
    c
}

/// Links with nothing behind them (they reconnect in the background): enough to build and step.
fn links() -> (RealHeadset, RealHeadset, Config) {
    let server =
        holospray_headset::start_server("127.0.0.1:0".parse().unwrap(), "t", 8, None).unwrap();
    let webxr = RealHeadset::WebXr { server, token: "t".into() };
    let config = holospray_headset::hl2ss::link::Hl2ssConfig::standard("127.0.0.1").unwrap();
    let hl2ss =
        RealHeadset::Hl2ss(Arc::new(holospray_headset::hl2ss::link::Hl2ssLink::start(config)));
    let mut lab = short();
    let body = crate::common::vrpn_body;
    lab.lab.vrpn = Some(VrpnConfig {
        server: "127.0.0.1:1".into(),
        bodies: vec![body("robot", "Robot"), body("mannequin", "Bust")],
        ..Default::default()
    });
    lab.lab.robot =
        Some(RobotLinkConfig { port: "/nonexistent/holospray-robot".into(), baud: 115_200 });
    (webxr, hl2ss, lab)
}

fn headsets(app: &mut App) -> usize {
    app.world_mut().query_filtered::<(), With<Headset>>().iter(app.world()).count()
}

#[test]
fn every_composition_builds_through_the_plugin_group_and_steps() {
    let c = short();
    let scene = load_scene(&c).unwrap();
    let (webxr, hl2ss, lab) = links();
    let lab_scene = load_scene(&lab).unwrap();
    let links = lab_links(&lab);
    let serial = Actuator::Serial(links.robot.clone().unwrap());
    let vrpn = links.vrpn.clone().unwrap();
    // (what, config, scene, source, headset entities expected)
    let mut cases: Vec<(String, &Config, &holospray_app::Scene, Source, usize)> = Vec::new();
    for (mover, who) in [
        (Mover::Participant { index: 2, traits_seed: Some(9) }, "participant"),
        (Mover::Desk { index: 0 }, "desk"),
    ] {
        for (headset, name, n) in [
            (SimHeadset::None, "none", 0),
            (SimHeadset::Simulated, "simulated", 1),
            (SimHeadset::Real(webxr.clone()), "webxr", 1),
            (SimHeadset::Real(hl2ss.clone()), "hl2ss", 1),
        ] {
            for (robot, r) in [(Actuator::Model, "model"), (serial.clone(), "serial")] {
                let source = Source::Simulated { mover, headset: headset.clone(), robot };
                cases.push((
                    format!("simulated {who}, headset {name}, robot {r}"),
                    &c,
                    &scene,
                    source,
                    n,
                ));
            }
        }
    }
    for (headset, name, n) in
        [(None, "none", 0), (Some(webxr.clone()), "webxr", 1), (Some(hl2ss.clone()), "hl2ss", 1)]
    {
        for (robot, r) in [(Actuator::Model, "model"), (serial.clone(), "serial")] {
            let source = Source::Lab { vrpn: vrpn.clone(), headset: headset.clone(), robot };
            cases.push((format!("lab, headset {name}, robot {r}"), &lab, &lab_scene, source, n));
        }
    }
    let built = cases.len();
    for (what, config, scene, source, expected) in cases {
        let mut app = TrialSetup::new(config, scene, source)
            .build_app()
            .unwrap_or_else(|e| panic!("{what}: {e}"));
        app.update();
        let first = app.world().resource::<TrialClock>().step;
        for _ in 0..5 {
            app.update();
        }
        assert_eq!(app.world().resource::<TrialClock>().step, first + 5, "{what}: stepped");
        assert_eq!(headsets(&mut app), expected, "{what}: headset entities");
    }
    assert_eq!(built, 22);
}

/// A mover that holds the robot still and never sprays, in place of the simulated participant.
struct StillMover;

impl Plugin for StillMover {
    fn build(&self, app: &mut App) {
        app.insert_resource(ParticipantInfo::default());
    }
}

#[test]
fn a_part_is_swapped_with_set_or_disable_and_add() {
    let c = short();
    let scene = load_scene(&c).unwrap();
    let metrics = |app: &mut App| {
        run_to_end(app);
        serde_json::to_value(output::metrics_file(app.world(), 0).metrics).unwrap()
    };
    // `.set`: participant 3's plugin in the place of participant 0's is participant 3's trial.
    let mut set = TrialSetup::new(&c, &scene, Source::participant(0))
        .build_app_with(|g| {
            g.set(holospray_sim::SimParticipantPlugin { participant: 3, traits_seed: None })
        })
        .unwrap();
    let mut third = TrialSetup::new(&c, &scene, Source::participant(3)).build_app().unwrap();
    let mut first = TrialSetup::new(&c, &scene, Source::participant(0)).build_app().unwrap();
    let (set, third, first) = (metrics(&mut set), metrics(&mut third), metrics(&mut first));
    assert_eq!(set, third);
    assert_ne!(set, first, "participants 0 and 3 spray differently");
    // `.disable().add()`: a mover of the test's own; nothing sprayed.
    let mut still = TrialSetup::new(&c, &scene, Source::participant(0))
        .build_app_with(|g| g.disable::<holospray_sim::SimParticipantPlugin>().add(StillMover))
        .unwrap();
    let m = metrics(&mut still);
    assert_eq!(m["volume_emitted_ml"], 0.0, "{m}");
    assert!(first["volume_emitted_ml"].as_f64().unwrap() > 0.0);
}
