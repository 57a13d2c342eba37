//! Benchmarks (criterion), each against a baseline measured in the same run:
//!
//! - `hits`: spray particles through the whole ECS pipeline (emit → cast → fly → land →
//!   deposit → score → colour) against bare parry3d ray casts of the same number of rays from
//!   the same cone on the same mesh;
//! - `frame_256`: one full frame of the headless app at the default 256² atlas while the robot
//!   sweeps the chest with the valve open, against the same frame with the valve shut;
//! - `trial`: 60 s of continuous spraying through the whole headless app (simulated mocap
//!   included), and the default simulated participant's trial on each pattern; the figure is
//!   simulated seconds per wall second.
//! - `outputs`: the default participant's trial (area, seed 1) with nothing written, recorded
//!   to MCAP, and recorded and logged to an .rrd file (the target: both together cost
//!   at most 10 % of the trial's frame time); a paired run prints the ratios of the frames, of
//!   the frame loop's CPU and of the whole trial until both files are closed.
//! - `headset`: the headset link's frame-time cost with 0 and 4 WebSocket clients against the
//!   trial without it (paired), and in real time the bytes per second and the texel latency to
//!   one client on loopback.
//! - `vrpn`: in real time, a VRPN server on loopback streaming 3 trackers at 360 Hz each: the
//!   latency from the server writing a report to the end of the frame-loop step whose pose
//!   has it, against the latency to the link's thread reading it off the socket (same
//!   reports).
//!
//! Run: `cargo bench -p holospray_app --bench core` (`-- NAME` runs only the sections whose
//! name has NAME in it).

#[path = "../../../tests/it/vrpn_server.rs"]
mod vrpn_server;

mod links;
mod outputs;

use links::{headset, vrpn};
use outputs::outputs;

/// Whether a paired section runs: with a filter on the command line (`cargo bench -- NAME`),
/// only those whose name contains it.
fn selected(name: &str) -> bool {
    let filters: Vec<String> = std::env::args().skip(1).filter(|a| !a.starts_with('-')).collect();
    filters.is_empty() || filters.iter().any(|f| name.contains(f.as_str()))
}

use bevy::math::Isometry3d;
use bevy::prelude::*;
use criterion::{BatchSize, Criterion, Throughput, criterion_group, criterion_main};
use holospray::components::*;
use holospray::config::Config;
use holospray::convert::{iso, to_parry};
use holospray::domain::rng::{Stream, stream};
use holospray::domain::spray::{NozzleFrame, sample_offset};
use holospray::systems::IngestSystems;
use holospray_app::{
    Actuator, Mover, RealHeadset, SimHeadset, Source, TrialSetup, core_app, finish_headless,
    load_scene, run_to_end,
};
use parry3d::query::Ray;
use parry3d::shape::CompositeShapeRef;
use std::hint::black_box;
use std::time::{Duration, Instant};

/// CPU time of the calling thread, and of the whole process, seconds.
fn cpu_times() -> (f64, f64) {
    let read = |clock| {
        let mut ts = libc::timespec { tv_sec: 0, tv_nsec: 0 };
        // SAFETY: clock_gettime writes one timespec.
        unsafe { libc::clock_gettime(clock, &mut ts) };
        ts.tv_sec as f64 + ts.tv_nsec as f64 * 1e-9
    };
    (read(libc::CLOCK_THREAD_CPUTIME_ID), read(libc::CLOCK_PROCESS_CPUTIME_ID))
}

/// Defaults, with no end to the trial (criterion decides how many steps it runs).
fn endless() -> Config {
    let mut c = Config::default();
    c.sim.max_duration_s = 1e9;
    c
}

/// Where the robot is at `t`: its nozzle 15 cm in front of the chest, sweeping ±8 cm across
/// at 0.15 m/s, pointing at the mannequin (whose frame is the world's, shifted).
fn sweep(config: &Config, t: f64, moving: bool) -> Isometry3d {
    let m = Vec3::from_array(config.mannequin.position);
    let x = if moving {
        let phase = (0.15 * t / 0.16).rem_euclid(2.0) as f32;
        0.16 * (if phase < 1.0 { phase } else { 2.0 - phase }) - 0.08
    } else {
        0.0
    };
    let nozzle = m + Vec3::new(x, 0.30, 0.27);
    iso(nozzle - Vec3::from_array(config.nozzle.mount_offset_m), Quat::IDENTITY)
}

#[derive(Resource, Clone, Copy)]
struct Drive {
    moving: bool,
    valve: bool,
}

/// Scripted source: exact samples of the sweeping robot and the standing mannequin.
fn drive(
    clock: Res<TrialClock>,
    config: Res<RunConfig>,
    d: Res<Drive>,
    mut q: Query<(&mut PoseSamples, Has<Robot>)>,
    mut u: Query<&mut UserTrigger>,
) {
    let t = clock.t();
    let m = iso(Vec3::from_array(config.0.mannequin.position), Quat::IDENTITY);
    for (mut inbox, robot) in &mut q {
        let pose = if robot { sweep(&config.0, t, d.moving) } else { m };
        inbox.samples.push_back(PoseSample { t_source: t, pose });
    }
    for mut t in &mut u {
        t.0 = d.valve;
    }
}

fn assist(c: &mut Criterion) {
    // The frame of the sweeping robot under each mode (person's trigger held); the difference
    // to manual is the mode's decision.
    let mut g = c.benchmark_group("assist_frame_256");
    for mode in ["manual", "semi_auto", "auto"] {
        let mut config = endless();
        config.assist.mode = mode.into();
        let mut app = scripted(&config, true, true);
        g.bench_function(mode, |b| b.iter(|| app.update()));
    }
    g.finish();
}

fn scripted(config: &Config, moving: bool, valve: bool) -> App {
    let scene = load_scene(config).unwrap();
    let mut app = core_app(config, &scene);
    app.insert_resource(Drive { moving, valve })
        .add_systems(FixedUpdate, drive.in_set(IngestSystems::Sources));
    finish_headless(&mut app);
    // Fill the pipeline: particles in flight and landing every step.
    for _ in 0..60 {
        app.update();
    }
    app
}

fn hits(c: &mut Criterion) {
    let config = endless();
    let per_step = (config.nozzle.particle_rate_hz as f64 * config.dt()).round() as u64;
    let mut g = c.benchmark_group("hits");
    g.throughput(Throughput::Elements(per_step));
    // Baseline: the same number of rays, drawn from the same cone at the same place, cast with
    // parry3d directly against the same mesh (in its own frame). Every iteration casts the next
    // `per_step` of 200 000 distinct rays: each particle is a fresh ray, and re-casting the same
    // few hundred rays would let the branch predictor learn them (0.245 against 0.29–0.32 µs a
    // ray, measured).
    let scene = load_scene(&config).unwrap();
    let frame = NozzleFrame {
        origin: to_parry(Vec3::new(0.0, 0.30, 0.27)),
        axis: to_parry(Vec3::NEG_Z),
        across1: to_parry(Vec3::X),
        across2: to_parry(Vec3::Y),
    };
    let mut rng = stream(1, Stream::Spray);
    let alpha = config.nozzle.cone_half_angle_deg.to_radians();
    let rays: Vec<Ray> = (0..200_000)
        .map(|_| Ray::new(frame.origin, frame.direction_of_offset(sample_offset(&mut rng, alpha))))
        .collect();
    let trimesh = &scene.surface.trimesh;
    let mut batches = rays.chunks_exact(per_step as usize).cycle();
    g.bench_function("bare_parry3d_casts", |b| {
        b.iter(|| {
            let mut n = 0u32;
            for ray in batches.next().unwrap() {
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
    // Ours: one fixed step of the core app with the nozzle held at the chest: `per_step`
    // particles emitted (sampled, cast, spawned), all in flight moved, `per_step` landed into
    // their texels, score and colours updated.
    let mut app = scripted(&config, false, true);
    let l = *app.world().resource::<VolumeLedger>();
    assert!(l.particles_landed > 1000, "the benchmark sprays: {l:?}");
    g.bench_function("ecs_particles_one_step", |b| b.iter(|| app.update()));
    g.finish();
}

fn frame(c: &mut Criterion) {
    let mut g = c.benchmark_group("frame_256");
    let config = endless();
    let mut spraying = scripted(&config, true, true);
    let l = *spraying.world().resource::<VolumeLedger>();
    assert!(l.particles_landed > 1000, "the benchmark sprays: {l:?}");
    g.bench_function("sweeping_valve_open", |b| b.iter(|| spraying.update()));
    let mut idle = scripted(&config, true, false);
    g.bench_function("sweeping_valve_shut", |b| b.iter(|| idle.update()));
    g.finish();
}

/// Scripted sweep as the robot's ground truth, sampled by the simulated mocap.
fn drive_truth(
    clock: Res<TrialClock>,
    config: Res<RunConfig>,
    mut robots: Query<&mut holospray_sim::GroundTruth, With<Robot>>,
    mut u: Query<&mut UserTrigger>,
) {
    let t = clock.t();
    for mut truth in &mut robots {
        truth.push(t, sweep(&config.0, t, true));
    }
    for mut t in &mut u {
        t.0 = true;
    }
}

fn trial(c: &mut Criterion) {
    let mut g = c.benchmark_group("trial");
    g.sample_size(10).measurement_time(Duration::from_secs(15));
    let mut config = Config::default();
    config.sim.max_duration_s = 60.0;
    let scene = load_scene(&config).unwrap();
    let build = || {
        let mut app = core_app(&config, &scene);
        app.add_plugins(holospray_sim::SimMocapPlugin).add_systems(
            FixedUpdate,
            drive_truth.in_set(IngestSystems::Sources).before(holospray_sim::sample_mocap),
        );
        finish_headless(&mut app);
        app
    };
    g.bench_function("60s_continuous_spraying", |b| {
        b.iter_batched(
            build,
            |mut app| {
                run_to_end(&mut app);
                app
            },
            BatchSize::PerIteration,
        )
    });
    g.finish();
    // Real-time factor of the same, and of the participant's trials (printed, not criterion:
    // their lengths differ).
    let mut app = build();
    let t0 = Instant::now();
    run_to_end(&mut app);
    let wall = t0.elapsed().as_secs_f64();
    let sim = app.world().resource::<TrialState>().t_stop.unwrap_or(0.0);
    println!(
        "trial/60s_continuous_spraying: {sim:.1} s simulated in {wall:.3} s = {:.0}× real time",
        sim / wall
    );
    for pattern in ["area", "strips", "islands"] {
        let mut config = Config::default();
        config.target.pattern = pattern.into();
        let scene = load_scene(&config).unwrap();
        let t0 = Instant::now();
        let mut app = TrialSetup::new(&config, &scene, Source::default()).build_app().unwrap();
        run_to_end(&mut app);
        let wall = t0.elapsed().as_secs_f64();
        let sim = app.world().resource::<TrialState>().t_stop.unwrap_or(0.0);
        println!(
            "trial/participant_{pattern}: {sim:.1} s simulated in {wall:.3} s (setup included) = {:.0}× real time",
            sim / wall
        );
    }
}

criterion_group!(benches, hits, frame, trial, calibration, assist, outputs, headset, vrpn);
criterion_main!(benches);

fn calibration(c: &mut Criterion) {
    use holospray_calibration::calibrate::CalibrateOptions;
    use holospray_calibration::solve::{initial_guess, solve};
    let config = Config::default();
    let (report, streams) =
        holospray_app::calibration::calibrate_simulated(&config, 1, 500, None).unwrap();
    let pairs = report.pairs;
    assert_eq!(pairs.len(), 500);
    let o = CalibrateOptions::from_config(&config.calibration);
    let mut g = c.benchmark_group("calibration");
    // Baseline: the closed-form initial guess (centroids, SVD, mean T_ro) on the same pairs.
    g.bench_function("initial_guess_500_pairs", |b| b.iter(|| black_box(initial_guess(&pairs))));
    g.bench_function("batch_solve_500_pairs", |b| {
        b.iter(|| black_box(solve(&pairs, &o.solve).unwrap()))
    });
    // The drift followed over the same pairs from the batch's answer, at the six rates tried.
    let s = solve(&pairs, &o.solve).unwrap();
    let prior = holospray_calibration::drift::DriftRate {
        translation_m: config.calibration.drift_m_per_sqrt_s,
        rotation_rad: config.calibration.drift_rad_per_sqrt_s,
    };
    g.bench_function("follow_drift_500_pairs", |b| {
        b.iter(|| {
            black_box(
                holospray_calibration::drift::follow_fitted(&pairs, &s.t_ho, &s.t_ro, prior, None)
                    .unwrap(),
            )
        })
    });
    // The whole off-frame solve: the first guess of the clock offset, then the solve with the
    // offset as a 13th unknown, re-paired until it settles, the drift followed, the prediction.
    g.bench_function("calibrate_with_clock_500_pairs", |b| {
        b.iter(|| {
            let r =
                holospray_calibration::calibrate::calibrate(&streams.headset, &streams.mocap, &o);
            black_box(r.unwrap())
        })
    });
    g.finish();
}
