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
//!   to MCAP, and recorded and logged to an .rrd file (the issue's target: both together cost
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

#[path = "../../tests/it/vrpn_server.rs"]
mod vrpn_server;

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

/// The participant's trial with `outputs`: none, the MCAP recording, both it and the Rerun log.
fn outputs(c: &mut Criterion) {
    if !selected("outputs") {
        return;
    }
    let config = Config::default();
    let scene = load_scene(&config).unwrap();
    let dir = std::env::temp_dir().join(format!("holospray-bench-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let variants = ["none", "mcap", "mcap_and_rerun"];
    let build = |variant: &str| {
        let rerun = (variant == "mcap_and_rerun")
            .then(|| holospray_rerun::RerunSink::Save(dir.join(format!("{variant}.rrd"))));
        TrialSetup::new(&config, &scene, Source::default())
            .recorded((variant != "none").then(|| dir.join(format!("{variant}.mcap"))))
            .with_rerun(rerun.as_ref())
            .and_then(TrialSetup::build_app)
            .unwrap()
    };
    // Setup excluded; closing the files (the writers' last work) included.
    let mut g = c.benchmark_group("outputs");
    g.sample_size(10).measurement_time(Duration::from_secs(10));
    for variant in variants {
        g.bench_function(variant, |b| {
            b.iter_custom(|iters| {
                let mut total = Duration::ZERO;
                for _ in 0..iters {
                    let mut app = build(variant);
                    let t0 = Instant::now();
                    run_to_end(&mut app);
                    total += t0.elapsed();
                }
                total
            })
        });
    }
    g.finish();
    // Paired: the variants in turn (the order rotating from round to round, so that a drift of
    // the machine's speed falls on each alike), 25 rounds; medians of wall time, of the frame loop's CPU
    // time (this thread: what the trial's frames cost) and of the process's CPU time (the
    // writer threads of the MCAP and of Rerun included).
    let rounds = 25;
    let mut wall = vec![Vec::new(); variants.len()];
    let mut frame_cpu = vec![Vec::new(); variants.len()];
    let mut all_cpu = vec![Vec::new(); variants.len()];
    let mut frames: Vec<Vec<f64>> = vec![Vec::new(); variants.len()];
    let mut first_last = vec![Vec::new(); variants.len()];
    let mut steps = 0;
    for round in 0..rounds {
        for k in 0..variants.len() {
            let i = (k + round) % variants.len();
            let v = &variants[i];
            let mut app = build(v);
            let (t0, (c0, p0)) = (Instant::now(), cpu_times());
            // The frames one by one (as run_to_end steps them), then run_to_end closes the
            // files (the writers' last work).
            steps = 0;
            while app.world().resource::<TrialState>().phase != TrialPhase::Finished {
                let f0 = Instant::now();
                app.update();
                frames[i].push(f0.elapsed().as_secs_f64());
                steps += 1;
            }
            run_to_end(&mut app);
            let (c1, p1) = cpu_times();
            first_last[i]
                .push((frames[i][frames[i].len() - steps], frames[i][frames[i].len() - 1]));
            wall[i].push(t0.elapsed().as_secs_f64());
            frame_cpu[i].push(c1 - c0);
            all_cpu[i].push(p1 - p0);
            assert!(holospray_app::recording_error(&app).is_none());
            assert!(holospray_app::rerun_error(&app).is_none());
        }
    }
    let median = |mut v: Vec<f64>| {
        v.sort_by(f64::total_cmp);
        v[v.len() / 2]
    };

    let report = |what: &str, series: Vec<Vec<f64>>| {
        // The ratio of each round's pair too (its median and quartiles): the pair ran
        // back to back, so a slow moment of the machine falls on both.
        let quartiles = |v: usize| {
            let mut r: Vec<f64> = (0..rounds).map(|k| series[v][k] / series[0][k]).collect();
            r.sort_by(f64::total_cmp);
            (r[rounds / 2], r[rounds / 4], r[rounds * 3 / 4])
        };
        let (q1, q2) = (quartiles(1), quartiles(2));
        let m: Vec<f64> = series.into_iter().map(median).collect();
        let us = |t: f64| t / steps as f64 * 1e6;
        println!(
            "outputs/{what} (paired, median of {rounds}, {steps} steps): none {:.1} µs/step, mcap {:.1} ({:.3}×), mcap+rerun {:.1} ({:.3}×); per-round ratios: mcap {:.3}× [{:.3}, {:.3}], mcap+rerun {:.3}× [{:.3}, {:.3}]",
            us(m[0]),
            us(m[1]),
            m[1] / m[0],
            us(m[2]),
            m[2] / m[0],
            q1.0,
            q1.1,
            q1.2,
            q2.0,
            q2.1,
            q2.2
        );
    };
    for (i, v) in variants.iter().enumerate() {
        let first = median(first_last[i].iter().map(|p| p.0).collect());
        let last = median(first_last[i].iter().map(|p| p.1).collect());
        println!(
            "outputs/{v}: first frame {:.1} ms, last frame (it hands the close to the writers) {:.1} ms (medians)",
            first * 1e3,
            last * 1e3
        );
        let mut f = frames[i].clone();
        f.sort_by(f64::total_cmp);
        let n = f.len();
        let mean = f.iter().sum::<f64>() / n as f64;
        let mut base = frames[0].clone();
        base.sort_by(f64::total_cmp);
        let base_mean = base.iter().sum::<f64>() / base.len() as f64;
        println!(
            "outputs/frame_time {v}: median {:.1} µs ({:.3}× none), mean {:.1} µs ({:.3}×), p99 {:.1} µs, max {:.0} µs",
            f[n / 2] * 1e6,
            f[n / 2] / base[base.len() / 2],
            mean * 1e6,
            mean / base_mean,
            f[n * 99 / 100] * 1e6,
            f[n - 1] * 1e6
        );
    }
    report("wall", wall);
    report("frame_loop_cpu", frame_cpu);
    report("process_cpu", all_cpu);
    let size = |name: &str| std::fs::metadata(dir.join(name)).map(|m| m.len()).unwrap_or(0);
    println!(
        "outputs: files of one trial: {:.2} MB MCAP, {:.2} MB .rrd",
        size("mcap_and_rerun.mcap") as f64 / 1e6,
        size("mcap_and_rerun.rrd") as f64 / 1e6
    );
    let _ = std::fs::remove_dir_all(&dir);
}

criterion_group!(benches, hits, frame, trial, calibration, assist, outputs, headset, vrpn);
criterion_main!(benches);

fn calibration(c: &mut Criterion) {
    use holospray_calibration::calibrate::CalibrateOptions;
    use holospray_calibration::solve::{initial_guess, solve};
    let config = Config::default();
    let (report, streams) =
        holospray_app::calibrate_cmd::calibrate_simulated(&config, 1, 500).unwrap();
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
                holospray_calibration::drift::follow_fitted(&pairs, &s.t_ho, &s.t_ro, prior)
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

/// A WebSocket client of the headset link on loopback: pairs, then reads as fast as it can;
/// returns (bytes read, arrival time of each texel message by its `seq`) when the server ends.
fn link_client(
    addr: std::net::SocketAddr,
    token: String,
) -> std::thread::JoinHandle<(u64, Vec<(u32, Instant)>)> {
    std::thread::spawn(move || {
        let (mut ws, _) = tungstenite::connect(format!("ws://{addr}/link")).unwrap();
        if let tungstenite::stream::MaybeTlsStream::Plain(s) = ws.get_ref() {
            let _ = s.set_nodelay(true);
        }
        let hello = format!(r#"{{"type":"hello","version":1,"token":"{token}"}}"#);
        ws.send(tungstenite::Message::Text(hello.into())).unwrap();
        let (mut bytes, mut texels) = (0u64, Vec::new());
        while let Ok(m) = ws.read() {
            let now = Instant::now();
            match m {
                tungstenite::Message::Binary(b) => {
                    bytes += b.len() as u64;
                    if b[0] == holospray_headset::protocol::KIND_TEXELS {
                        texels.push((u32::from_le_bytes([b[1], b[2], b[3], b[4]]), now));
                    }
                }
                tungstenite::Message::Text(t) => bytes += t.len() as u64,
                tungstenite::Message::Close(_) => break,
                _ => {}
            }
        }
        (bytes, texels)
    })
}

/// The headset link's costs (issue 7's figures), against the same trial without it:
/// - the frame time of the default trial (as fast as it goes) with no link, with the link and
///   no client, with 4 clients connected reading all they get (paired, rotating rounds);
/// - in real time (one step per 1/240 s of wall time, 12 s), one client: the bytes per second it
///   receives, and the latency from a texel message leaving the frame loop (handed to the
///   client's queue at the end of the step that repainted it) to the client having read it.
fn headset(_c: &mut Criterion) {
    if !selected("headset") {
        return;
    }
    let config = Config::default();
    let scene = load_scene(&config).unwrap();
    let token = "bench".to_string();
    let build = |clients: Option<usize>| {
        let link = clients.map(|_| {
            let server =
                holospray_headset::start_server("127.0.0.1:0".parse().unwrap(), &token, 8, None)
                    .unwrap();
            (server, token.clone())
        });
        let addr = link.as_ref().map(|l| l.0.addr);
        let server = link.as_ref().map(|l| l.0.clone());
        let headset = link.map_or(SimHeadset::None, |(server, token)| {
            SimHeadset::Real(RealHeadset::WebXr { server, token })
        });
        let source = Source::Simulated { mover: Mover::default(), headset, robot: Actuator::Model };
        let mut app = TrialSetup::new(&config, &scene, source).build_app().unwrap();
        app.update();
        let handles: Vec<_> =
            (0..clients.unwrap_or(0)).map(|_| link_client(addr.unwrap(), token.clone())).collect();
        // Wait until they have all joined.
        if let (Some(n), Some(server)) = (clients, &server) {
            use holospray_headset::transport::Transport as _;
            let t0 = Instant::now();
            while server.clients().len() < n && t0.elapsed() < Duration::from_secs(10) {
                std::thread::sleep(Duration::from_millis(5));
            }
        }
        (app, handles, server)
    };
    let variants: [(&str, Option<usize>); 3] =
        [("no_link", None), ("link_0_clients", Some(0)), ("link_4_clients", Some(4))];
    let rounds = 10;
    let mut mean_frame = vec![Vec::new(); variants.len()];
    let mut wall = vec![Vec::new(); variants.len()];
    let mut loop_cpu = vec![Vec::new(); variants.len()];
    let mut received = Vec::new();
    for round in 0..rounds {
        for k in 0..variants.len() {
            let i = (k + round) % variants.len();
            let (mut app, handles, _server) = build(variants[i].1);
            let (t0, (c0, _)) = (Instant::now(), cpu_times());
            let mut steps = 0u64;
            while app.world().resource::<TrialState>().phase != TrialPhase::Finished {
                app.update();
                steps += 1;
            }
            let w = t0.elapsed().as_secs_f64();
            loop_cpu[i].push(cpu_times().0 - c0);
            wall[i].push(w);
            mean_frame[i].push(w / steps as f64);
            drop(app); // the server closes its connections
            for h in handles {
                received.push(h.join().unwrap().0);
            }
        }
    }
    let median = |mut v: Vec<f64>| {
        v.sort_by(f64::total_cmp);
        v[v.len() / 2]
    };
    let m: Vec<f64> = mean_frame.iter().cloned().map(median).collect();
    let ratios = |v: usize| {
        let mut r: Vec<f64> = (0..rounds).map(|k| wall[v][k] / wall[0][k]).collect();
        r.sort_by(f64::total_cmp);
        (r[rounds / 2], r[rounds / 4], r[rounds * 3 / 4])
    };
    let (r1, r2) = (ratios(1), ratios(2));
    let c: Vec<f64> = loop_cpu.iter().cloned().map(median).collect();
    println!(
        "headset/frame_loop_cpu (this thread only, median of {rounds}): link with 0 clients {:.3}×, 4 clients {:.3}× the trial without the link",
        c[1] / c[0],
        c[2] / c[0]
    );
    println!(
        "headset/frame (paired, median of {rounds}): no link {:.1} µs/step, link with 0 clients {:.1} ({:.3}×, per-round {:.3} [{:.3}, {:.3}]), 4 clients {:.1} ({:.3}×, per-round {:.3} [{:.3}, {:.3}]); each client read {:.2} MB a trial (median)",
        m[0] * 1e6,
        m[1] * 1e6,
        m[1] / m[0],
        r1.0,
        r1.1,
        r1.2,
        m[2] * 1e6,
        m[2] / m[0],
        r2.0,
        r2.1,
        r2.2,
        median(received.iter().map(|&b| b as f64).collect()) / 1e6
    );

    // Real time, one client.
    let (mut app, mut handles, server) = build(Some(1));
    let server = server.unwrap();
    let dt = app.world().resource::<TrialClock>().dt;
    let (start, mut steps) = (Instant::now(), 0u64);
    let mut sent: Vec<Instant> = Vec::new();
    let seconds = 12.0;
    while start.elapsed().as_secs_f64() < seconds
        && app.world().resource::<TrialState>().phase == TrialPhase::Running
    {
        if steps as f64 * dt <= start.elapsed().as_secs_f64() {
            let before = server.texels_broadcast();
            app.update();
            steps += 1;
            if server.texels_broadcast() > before {
                sent.push(Instant::now());
            }
        } else {
            std::thread::sleep(Duration::from_micros(200));
        }
    }
    let elapsed = start.elapsed().as_secs_f64();
    drop(app);
    drop(server);
    let (bytes, arrivals) = handles.pop().unwrap().join().unwrap();
    // seq 1 is the whole texture sent on joining; seq k + 1 is the k-th broadcast.
    let mut latency: Vec<f64> = arrivals
        .iter()
        .filter(|(seq, _)| *seq >= 2)
        .filter_map(|(seq, at)| {
            sent.get(*seq as usize - 2).map(|s| at.saturating_duration_since(*s).as_secs_f64())
        })
        .collect();
    latency.sort_by(f64::total_cmp);
    let n = latency.len();
    let mesh_and_first = 546_205.0 + 196_621.0;
    println!(
        "headset/real_time ({elapsed:.1} s, 1 client): {:.1} kB/s received ({:.1} kB/s after the mesh and the first whole texture), {} texel messages ({:.1}/s); texel latency over {n}: median {:.2} ms, p95 {:.2} ms, max {:.2} ms",
        bytes as f64 / elapsed / 1e3,
        (bytes as f64 - mesh_and_first) / elapsed / 1e3,
        sent.len(),
        sent.len() as f64 / elapsed,
        latency.get(n / 2).copied().unwrap_or(f64::NAN) * 1e3,
        latency.get(n * 95 / 100).copied().unwrap_or(f64::NAN) * 1e3,
        latency.last().copied().unwrap_or(f64::NAN) * 1e3,
    );
}

/// VRPN pose latency through the frame loop (issue 8's figure): 3 trackers at 360 Hz each on
/// loopback, the app stepping in real time for 10 s.
fn vrpn(_c: &mut Criterion) {
    use std::sync::atomic::AtomicBool;
    use std::sync::{Arc, Mutex};
    if !selected("vrpn") {
        return;
    }
    let listener = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
    let port = listener.local_addr().unwrap().port();
    let q = [0.0, 0.0, 0.0, 1.0];
    let poses: vrpn_server::Poses = Arc::new(Mutex::new(vec![
        ("Robot".into(), [0.0, 0.3, 1.35], q),
        ("Bust".into(), [0.0, 0.0, 0.0], q),
        ("Head".into(), [0.2, 1.0, 1.7], q),
    ]));
    let (stop, sent) = (Arc::new(AtomicBool::new(false)), Arc::new(Mutex::new(Vec::new())));
    let (p2, s2, sent2) = (poses.clone(), stop.clone(), sent.clone());
    let clock0 = 1_700_000_000.0;
    let server = std::thread::spawn(move || {
        let (c, _) = listener.accept().unwrap();
        vrpn_server::serve_vrpn(c, &p2, 360.0, &s2, clock0, Some(&sent2));
    });
    let mut config = Config::default();
    config.sim.max_duration_s = 60.0;
    let body = |body: &str, tracker: &str| holospray::config::VrpnBody {
        body: body.into(),
        tracker: tracker.into(),
        sensor: 0,
        offset_m: [0.0; 3],
        offset_deg: [0.0; 3],
    };
    config.lab.vrpn = Some(holospray::config::VrpnConfig {
        server: format!("127.0.0.1:{port}"),
        bodies: vec![body("robot", "Robot"), body("mannequin", "Bust"), body("headset", "Head")],
        ..Default::default()
    });
    let scene = load_scene(&config).unwrap();
    let source = holospray_app::lab_links(&config).source(Mover::default(), SimHeadset::None);
    let mut app = TrialSetup::new(&config, &scene, source).build_app().unwrap();
    let dt = app.world().resource::<TrialClock>().dt;
    // Every sample: its write → the end of the first step whose body has it; and per step,
    // the age of the newest pose (from its write); the newest's read off the socket.
    let (mut every, mut through, mut read) = (Vec::new(), Vec::new(), Vec::new());
    let mut seen = [f64::NEG_INFINITY; 3];
    let index = |t: f64| ((t - clock0) * 360.0).round() as usize;
    let (start, mut steps) = (Instant::now(), 0u64);
    let mut step_ms = Vec::new();
    while start.elapsed().as_secs_f64() < 10.0 {
        if steps as f64 * dt > start.elapsed().as_secs_f64() {
            std::thread::sleep(Duration::from_micros(100));
            continue;
        }
        let t0 = Instant::now();
        app.update();
        let done = Instant::now();
        step_ms.push((done - t0).as_secs_f64() * 1e3);
        steps += 1;
        let newest = app.world().resource::<holospray_lab::VrpnState>().newest.clone();
        let sent = sent.lock().unwrap();
        for (i, n) in newest.iter().enumerate() {
            let Some((t, arrived)) = *n else { continue };
            if t > seen[i] {
                let first = if seen[i].is_finite() { index(seen[i]) + 1 } else { index(t) };
                for k in first..=index(t) {
                    if let Some((_, at)) = sent.get(k) {
                        every.push(done.saturating_duration_since(*at).as_secs_f64() * 1e3);
                    }
                }
                seen[i] = t;
                if let Some((_, at)) = sent.get(index(t)) {
                    through.push(done.saturating_duration_since(*at).as_secs_f64() * 1e3);
                    read.push(arrived.saturating_duration_since(*at).as_secs_f64() * 1e3);
                }
            }
        }
    }
    stop.store(true, std::sync::atomic::Ordering::Relaxed);
    let state = app.world().resource::<holospray_lab::VrpnState>();
    let (samples, stats) = (state.samples_in, state.link.stats());
    drop(app);
    server.join().unwrap();
    let pct = |v: &mut Vec<f64>, p: f64| {
        v.sort_by(|a, b| a.total_cmp(b));
        v[((v.len() - 1) as f64 * p).round() as usize]
    };
    let (e50, e95, e99) = (pct(&mut every, 0.5), pct(&mut every, 0.95), pct(&mut every, 0.99));
    let (t50, t95, t99) =
        (pct(&mut through, 0.5), pct(&mut through, 0.95), pct(&mut through, 0.99));
    let (r50, r95) = (pct(&mut read, 0.5), pct(&mut read, 0.95));
    println!(
        "vrpn: 3 trackers at 360 Hz for 10 s, {steps} steps of {:.1} ms (median step {:.2} ms): \
         {samples} samples to the bodies ({} kept by the link), {} newest-per-step measured",
        dt * 1e3,
        pct(&mut step_ms, 0.5),
        stats.reports_kept,
        through.len()
    );
    println!(
        "vrpn latency, every sample ({}), server write → the end of the first step that has it: \
         median {e50:.2} ms, p95 {e95:.2} ms, p99 {e99:.2} ms (the step period is {:.1} ms)",
        every.len(),
        dt * 1e3
    );
    println!(
        "vrpn: at each step the newest pose was written median {t50:.2} ms before, p95 \
         {t95:.2} ms, p99 {t99:.2} ms; it was read off the socket median {r50:.3} ms, p95 \
         {r95:.3} ms after its write (ratio of medians, step end / socket read: {:.0}×)",
        t50 / r50.max(1e-6)
    );
}
