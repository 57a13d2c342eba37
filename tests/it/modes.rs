//! `holospray modes` through the library: a mode from outside in the table, the ceilings never
//! beaten on the same motion, manual's rows the study's own.

use bevy::prelude::*;
use holospray::components::*;
use holospray::config::Config;
use holospray::systems::{AssistAppExt, AssistSystems, assist_is};
use holospray_app::modes::{BenchPlan, run_bench, summarise, summary_table};

/// A third party's valve-only mode: the trigger, on every other step.
struct HalfFlow;

impl Plugin for HalfFlow {
    fn build(&self, app: &mut App) {
        app.register_assist_mode_info(
            AssistModeInfo::new("half_flow", "valve on every other step").valve_only(),
        )
        .add_systems(
            FixedUpdate,
            half_flow.in_set(AssistSystems::Mode).run_if(assist_is("half_flow")),
        );
    }
}

fn half_flow(
    clock: Res<TrialClock>,
    mut q: Query<(&UserTrigger, &mut Valve, &mut GantrySetpoint)>,
) {
    for (user, mut valve, mut setpoint) in &mut q {
        valve.0 = user.0 && clock.step.is_multiple_of(2);
        setpoint.0 = 0.0;
    }
}

#[test]
fn a_mode_from_outside_is_benchmarked_and_no_causal_mode_beats_its_ceiling() {
    let c = Config::default();
    let plan = BenchPlan { seeds: vec![3], participants: 1, shard: None };
    let work = std::env::temp_dir().join(format!("holospray-it-modes-{}", std::process::id()));
    let (modes, rows, complete) =
        run_bench(&c, &plan, 2, &work, &|g| g.add(HalfFlow), |_, _| {}).unwrap();
    let _ = std::fs::remove_dir_all(&work);
    assert!(complete);
    let names: Vec<&str> = modes.iter().map(|m| m.name.as_str()).collect();
    assert_eq!(
        names,
        ["manual", "semi_auto", "auto", "half_flow", "hindsight-valve", "hindsight-gantry"]
    );
    assert_eq!(rows.len(), 3 * names.len(), "one row per mode and motion");
    // The mode from outside is in the table, measured against the valve-only ceiling.
    let table = summary_table(&summarise(&modes, &rows));
    eprintln!("{table}");
    assert!(
        table
            .lines()
            .any(|l| l.starts_with("| all | half_flow |") && l.contains("of hindsight-valve")),
        "{table}"
    );
    // A ceiling's row says whose schedule it is; the others say nothing.
    for r in &rows {
        let from = r.schedule_from.as_str();
        match r.mode.as_str() {
            "hindsight-valve" => {
                assert!(["search", "manual", "semi_auto", "half_flow"].contains(&from), "{r:?}")
            }
            "hindsight-gantry" => assert!(
                from.starts_with("hindsight-valve (")
                    || from == "gantry search"
                    || names.contains(&from),
                "{r:?}"
            ),
            _ => assert_eq!(from, "", "{r:?}"),
        }
    }
    // On every motion each causal mode is at or above the ceiling of its freedom, and the
    // gantry's ceiling at or below the valve's.
    for pattern in ["area", "strips", "islands"] {
        let mse = |mode: &str| {
            rows.iter().find(|r| r.pattern == pattern && r.mode == mode).unwrap().mse_bbox
        };
        let (valve, gantry) = (mse("hindsight-valve"), mse("hindsight-gantry"));
        assert!(gantry <= valve, "{pattern}: the gantry's ceiling above the valve's");
        for m in modes.iter().filter(|m| m.causal) {
            let ceiling = if m.freedom == Freedom::Valve { valve } else { gantry };
            eprintln!("{pattern}: {} {:.4}, its ceiling {ceiling:.4}", m.name, mse(&m.name));
            assert!(ceiling <= mse(&m.name), "{pattern}: {} beat its ceiling", m.name);
        }
    }
    // Manual's rows are the study's manual trials of the same seed, to the bit.
    let scene = holospray_app::load_scene(&c).unwrap();
    let spec = holospray_app::study::plan(1, 3, &holospray_app::study::MODES)
        .into_iter()
        .find(|s| s.mode == "manual" && s.pattern == "area")
        .unwrap();
    let study = holospray_app::study::run_trial(&c, &scene, &spec, 3, None, None).unwrap();
    let manual = rows.iter().find(|r| r.mode == "manual" && r.pattern == "area").unwrap();
    assert_eq!(manual.mse_bbox.to_bits(), study.metrics.mse_bbox.to_bits());
}
