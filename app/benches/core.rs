//! Benchmarks (criterion), each against a baseline measured in the same run:
//!
//! - `hits`: spray particles through the whole ECS pipeline (emit → cast → fly → land →
//!   deposit) against bare parry3d ray casts of the same rays on the same mesh;
//! - `frame`: one full frame of the headless app at the default 256² atlas while the simulated
//!   participant sprays, against the same app with the valve shut (the frame's fixed cost);
//! - `trial`: a 60 s trial of continuous spraying, simulated seconds per wall second.
//!
//! Run: `cargo bench -p holospray_app --bench core`.

use bevy::math::Isometry3d;
use bevy::prelude::*;
use criterion::{BatchSize, Criterion, Throughput, criterion_group, criterion_main};
use holospray::components::*;
use holospray::config::Config;
use holospray::convert::{iso, to_parry};
use holospray::domain::rng::{Stream, stream};
use holospray::domain::spray::{NozzleFrame, sample_offset};
use holospray::systems::IngestSystems;
use holospray_app::{RunOptions, core_app, headless_app, load_scene, run_to_end};
use parry3d::query::Ray;
use parry3d::shape::CompositeShapeRef;
use std::hint::black_box;
use std::time::Duration;

/// The nozzle 15 cm in front of the chest, pointing at it (mannequin at its default place).
fn chest_nozzle(config: &Config) -> Isometry3d {
    let m = Vec3::from_array(config.mannequin.position);
    let nozzle = m + Vec3::new(0.0, 0.30, 0.12 + 0.15);
    iso(nozzle - Vec3::from_array(config.nozzle.mount_offset_m), Quat::IDENTITY)
}

#[derive(Resource, Clone, Copy)]
struct Hold(Isometry3d, Isometry3d, bool);

fn hold(
    clock: Res<TrialClock>,
    h: Res<Hold>,
    mut q: Query<(&mut PoseSamples, Has<Robot>)>,
    mut u: Query<&mut UserTrigger>,
) {
    for (mut inbox, robot) in &mut q {
        inbox
            .samples
            .push_back(PoseSample { t_source: clock.t(), pose: if robot { h.0 } else { h.1 } });
    }
    for mut t in &mut u {
        t.0 = h.2;
    }
}

fn spraying_app(config: &Config, valve: bool) -> App {
    let scene = load_scene(config).unwrap();
    let mut app = core_app(config, &scene);
    let mannequin = iso(Vec3::from_array(config.mannequin.position), Quat::IDENTITY);
    app.insert_resource(Hold(chest_nozzle(config), mannequin, valve))
        .add_systems(FixedUpdate, hold.in_set(IngestSystems::Sources));
    holospray_app::finish_headless(&mut app);
    // Fill the pipeline: particles in flight and landing every step.
    for _ in 0..60 {
        app.update();
    }
    app
}

fn hits(c: &mut Criterion) {
    let config = Config::default();
    let per_step = (config.nozzle.particle_rate_hz as f64 * config.dt()).round() as u64;
    let mut g = c.benchmark_group("hits");
    g.throughput(Throughput::Elements(per_step));
    // Baseline: the same number of rays, drawn from the same cone at the same place, cast with
    // parry3d directly against the same mesh (in its own frame).
    let scene = load_scene(&config).unwrap();
    let nozzle_local = Vec3::new(0.0, 0.30, 0.27);
    let frame = NozzleFrame {
        origin: to_parry(nozzle_local),
        axis: to_parry(Vec3::NEG_Z),
        across1: to_parry(Vec3::X),
        across2: to_parry(Vec3::Y),
    };
    let mut rng = stream(1, Stream::Spray);
    let alpha = config.nozzle.cone_half_angle_deg.to_radians();
    let rays: Vec<Ray> = (0..per_step)
        .map(|_| {
            let (t, p) = sample_offset(&mut rng, alpha);
            Ray::new(frame.origin, frame.direction(t, p))
        })
        .collect();
    let trimesh = &scene.surface.trimesh;
    g.bench_function("bare_parry3d_casts", |b| {
        b.iter(|| {
            let mut n = 0u32;
            for ray in &rays {
                if CompositeShapeRef(trimesh)
                    .cast_local_ray(ray, config.nozzle.range_m, false)
                    .is_some()
                {
                    n += 1;
                }
            }
            black_box(n)
        })
    });
    // Ours: one fixed step of the core app spraying at the chest = `per_step` particles
    // emitted (sampled, cast, spawned), all those in flight moved, `per_step` landed into their
    // texels, score and colours updated.
    let mut app = spraying_app(&config, true);
    g.bench_function("ecs_particles_one_step", |b| b.iter(|| app.update()));
    g.finish();
}

fn frame(c: &mut Criterion) {
    let mut g = c.benchmark_group("frame_256");
    g.measurement_time(Duration::from_secs(8));
    // The simulated participant mid-trial on `area`, 4 s in and sweeping; it never sees the
    // target as done, so it keeps spraying however many frames criterion asks for.
    let mut config = Config::default();
    config.sim.max_duration_s = 1e6;
    config.participant.done_fraction = [5.0, 5.0];
    config.participant.min_progress = -1.0;
    let scene = load_scene(&config).unwrap();
    let mut app = headless_app(&config, &scene, RunOptions::default()).unwrap();
    for _ in 0..(4.0 * config.sim.timestep_hz) as usize {
        app.update();
    }
    g.bench_function("participant_spraying", |b| b.iter(|| app.update()));
    let mut idle = spraying_app(&Config::default(), false);
    g.bench_function("valve_shut", |b| b.iter(|| idle.update()));
    g.finish();
}

fn trial(c: &mut Criterion) {
    let mut g = c.benchmark_group("trial");
    g.sample_size(10).measurement_time(Duration::from_secs(20));
    // A participant who never sees the target as done sprays for the whole 60 s.
    let mut config = Config::default();
    config.sim.max_duration_s = 60.0;
    config.participant.done_fraction = [5.0, 5.0];
    config.participant.min_progress = -1.0;
    let scene = load_scene(&config).unwrap();
    g.bench_function("60s_continuous_spraying", |b| {
        b.iter_batched(
            || headless_app(&config, &scene, RunOptions::default()).unwrap(),
            |mut app| {
                run_to_end(&mut app);
                let s = app.world().resource::<TrialState>();
                assert_eq!(s.stop_reason, Some(StopReason::MaxDuration));
                app
            },
            BatchSize::PerIteration,
        )
    });
    g.finish();
}

criterion_group!(benches, hits, frame, trial);
criterion_main!(benches);
