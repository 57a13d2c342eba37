//! The hl2ss link against the emulated HoloLens 2 of [`crate::hl2ss_emu`] (written from hl2ss's
//! and Remote Unity Scene's sources): what a wearer would see, frame by frame.

use bevy::prelude::With;
use holospray::components::*;
use holospray::config::Config;
use holospray_app::{Actuator, Mover, RealHeadset, SimHeadset, Source, TrialSetup, load_scene};
use holospray_headset::Hl2ssState;
use holospray_headset::hl2ss::emulator::{EmuOptions, FrameReport, Hl2ssEmu, Obj};
use holospray_headset::hl2ss::link::{COLOUR_STEP, DEFAULT_TEXTURE_BUDGET, Hl2ssLink};
use holospray_headset::hl2ss::{PACKET_HEADER, SI_PAYLOAD};
use std::collections::{BTreeMap, BTreeSet};
use std::io::Write;
use std::sync::Arc;
use std::time::{Duration, Instant};

const CAPSULE: u32 = 1;
const CYLINDER: u32 = 2;
const CUBE: u32 = 3;
const QUAD: u32 = 5;
const TEXT: u32 = 6;
/// The objects before the patches: body 0, robot 1, nozzle 2, atlas quad 3, the placement
/// check's box 4, the status text 5, the aim's disc 6.
const FIXED: u32 = 7;
const NOZZLE: u32 = 2;
const STATUS: u32 = 5;
const AIM: u32 = 6;

fn app_with(config: &Config, link: Hl2ssLink) -> bevy::app::App {
    let scene = load_scene(config).unwrap();
    let headset = SimHeadset::Real(RealHeadset::Hl2ss(Arc::new(link)));
    let source = Source::Simulated { mover: Mover::default(), headset, robot: Actuator::Model };
    TrialSetup::new(config, &scene, source).build_app().unwrap()
}

/// Steps `app` paced to `speed` × the wall clock until trial time `until` (or the trial's end),
/// calling `each` after every step with the wall time of the step.
fn paced(
    app: &mut bevy::app::App,
    speed: f64,
    until: f64,
    mut each: impl FnMut(&mut bevy::app::App, Instant),
) {
    let dt = app.world().resource::<TrialClock>().dt;
    let start = Instant::now();
    let t0 = app.world().resource::<TrialClock>().t();
    loop {
        let t = app.world().resource::<TrialClock>().t();
        if t >= until || app.world().resource::<TrialState>().phase == TrialPhase::Finished {
            return;
        }
        if t - t0 > start.elapsed().as_secs_f64() * speed {
            std::thread::sleep(Duration::from_micros(200));
            continue;
        }
        app.update();
        each(app, Instant::now());
        let _ = dt;
    }
}

/// The picture the wearer has, kept from the frame reports.
#[derive(Default)]
struct Seen {
    objects: BTreeMap<u32, Obj>,
}

impl Seen {
    fn apply(&mut self, f: &FrameReport) {
        for (k, o) in &f.changed {
            match o {
                Some(o) => {
                    self.objects.insert(*k, o.clone());
                }
                None => {
                    self.objects.remove(k);
                }
            }
        }
    }

    fn visible(&self, kind: u32) -> usize {
        self.objects.values().filter(|o| o.active && o.kind == kind).count()
    }
}

/// Unity's rotation applied to a vector of Unity's frame.
fn rotate(q: [f32; 4], v: [f32; 3]) -> [f32; 3] {
    holospray_headset::hl2ss::patches::rotate(q, v)
}

/// An SI server whose first client gets garbage (a wrong payload size) and whose second gets 20
/// head poses.
fn garbage_then_poses() -> std::net::SocketAddr {
    let si = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
    let addr = si.local_addr().unwrap();
    std::thread::spawn(move || {
        if let Ok((mut s, _)) = si.accept() {
            let _ = s.write_all(&[1, 2, 3, 4, 5, 6, 7, 8, 0xFF, 0xFF, 0, 0, 9, 9]);
        }
        let Ok((mut s, _)) = si.accept() else { return };
        for k in 0..20u64 {
            let mut p = Vec::new();
            p.extend_from_slice(&(1_000_000 + k * 333_333).to_le_bytes());
            p.extend_from_slice(&(SI_PAYLOAD as u32).to_le_bytes());
            p.extend_from_slice(&1u32.to_le_bytes());
            for v in [0.1 * k as f32, 1.6, -0.2, 0.0, 0.0, -1.0, 0.0, 1.0, 0.0] {
                p.extend_from_slice(&v.to_le_bytes());
            }
            p.resize(PACKET_HEADER + SI_PAYLOAD, 0);
            let _ = s.write_all(&p);
        }
        std::thread::sleep(Duration::from_secs(30));
    });
    addr
}

/// After connecting, the scene is visible within 2 emulated frames: the body's capsule, the
/// robot's cube, the nozzle's cylinder and one quad per surface patch, each quad facing out of
/// the mannequin. Every later update is one display list that runs in one frame, and nothing
/// runs outside a display list. Every result is a success. Head poses from Spatial Input come
/// in as `P_h` (device seconds, right-handed), and garbage on that stream ends only that
/// connection. The robot is placed in Unity's frame (z flipped).
#[test]
fn hl2ss_the_scene_appears_within_two_frames_and_each_update_lands_on_one_frame() {
    let emu = Hl2ssEmu::start(EmuOptions::default()).unwrap();
    let mut config = emu.config(DEFAULT_TEXTURE_BUDGET);
    config.si = garbage_then_poses();
    let mut c = Config::default();
    c.sim.max_duration_s = 30.0;
    let mut app = app_with(&c, Hl2ssLink::start(config));
    let mut robot_path = Vec::new();
    let mut mannequin = None;
    let mut frames = Vec::new();
    paced(&mut app, 1.0, 4.0, |app, _| {
        let world = app.world_mut();
        let robot = world.query_filtered::<&Pose, With<Robot>>().single(world).unwrap().0;
        robot_path.push(robot.translation);
        mannequin = Some(world.query_filtered::<&Pose, With<Mannequin>>().single(world).unwrap().0);
        frames.extend(emu.frames());
    });
    frames.extend(emu.frames());
    let state = app.world().resource::<Hl2ssState>();
    let layout = state.layout.clone().expect("the patches were laid out");
    let stats = state.link.stats();
    assert_eq!(stats.version.as_deref(), Some("1.0.34.0"));
    assert_eq!(stats.failures(), 0, "{:?}", stats.failed);
    assert!(stats.display_lists > 60, "{stats:?}");

    // Within 2 frames of the first that ran anything, everything is visible.
    let mut seen = Seen::default();
    let first = frames.first().expect("the headset ran nothing").frame;
    for f in frames.iter().take_while(|f| f.frame < first + 2) {
        seen.apply(f);
    }
    let n = layout.patches.len();
    let patches = seen.objects.values().filter(|o| o.active && o.kind == QUAD && o.serial >= FIXED);
    let nozzle = seen.objects.values().filter(|o| o.active && o.serial == NOZZLE);
    assert_eq!(
        (seen.visible(CAPSULE), seen.visible(CUBE), nozzle.count(), patches.count()),
        (1, 1, 1, n),
        "capsule, cube, the nozzle's cylinder and the {n} patches visible by frame {}",
        first + 1
    );
    // The status line as text fixed in view (placed relative to the camera), white.
    let text = seen.objects.values().find(|o| o.serial == STATUS).expect("the status text");
    let (line, size) = text.text.clone().expect("its text set");
    assert!(text.active && text.kind == TEXT && text.local, "{text:?}");
    assert!(line.starts_with("calibrating") || line == "manual", "{line}");
    assert!(size > 0.0 && text.colour == [1.0; 4], "{text:?}");
    // The spray's footprint: a yellow disc, centimetres across, once the nozzle aims at
    // the mannequin.
    let mut all = Seen::default();
    let mut aimed = 0;
    for f in &frames {
        all.apply(f);
        if let Some(o) = all.objects.values().find(|o| o.serial == AIM && o.active) {
            assert_eq!(o.kind, CYLINDER);
            assert!(o.colour[0] == 1.0 && o.colour[2] == 0.0, "{o:?}");
            assert!((0.005..0.3).contains(&o.scale[0]) && o.scale[0] == o.scale[2], "{o:?}");
            aimed += 1;
        }
    }
    assert!(aimed > 10, "the aim's disc was shown in {aimed} frames");
    // Keys are instance ids of objects made at run time: negative, so large as u32.
    assert!(seen.objects.keys().all(|k| *k > 0x8000_0000));
    // The patches face out of the mannequin: a Unity quad's front faces −z of its own frame.
    let m = mannequin.unwrap();
    let mut checked = 0;
    for o in seen.objects.values().filter(|o| o.kind == QUAD && o.serial >= FIXED) {
        let p = &layout.patches[(o.serial - FIXED) as usize];
        let front = rotate(o.rotation, [0.0, 0.0, -1.0]);
        let front = bevy::math::Vec3::new(front[0], front[1], -front[2]);
        let want = m.rotation * bevy::math::Vec3::from_array(p.normal);
        assert!(
            front.dot(want) > 0.999,
            "patch {}: front {front:?}, normal {want:?}",
            o.serial - FIXED
        );
        checked += 1;
    }
    assert_eq!(checked, n);

    // Display lists: each ran on one frame, but the one that built the scene (it may run over
    // two as its bytes arrive); nothing ran outside one.
    let mut lists: BTreeMap<u64, BTreeSet<u64>> = BTreeMap::new();
    for f in &frames {
        for r in &f.ran {
            let list =
                r.list.unwrap_or_else(|| panic!("command {} ran outside a display list", r.id));
            lists.entry(list).or_default().insert(f.frame);
        }
    }
    let (&build, _) = lists.iter().next().unwrap();
    for (list, frames) in &lists {
        assert!(
            frames.len() == 1 || *list == build,
            "display list {list} ran over frames {frames:?}"
        );
    }
    assert!(lists.len() > 60);
    // Every command succeeded, as the emulator saw it.
    let bad: Vec<_> = frames
        .iter()
        .flat_map(|f| &f.ran)
        .filter(|r| r.result == 0 || r.result == u32::MAX)
        .collect();
    assert!(bad.is_empty(), "{} commands failed: {:?}", bad.len(), bad.first());

    // The robot in Unity's frame: z flipped from its pose at one of the steps (the link trails
    // the steps a little).
    let robot = emu.visible().into_values().find(|o| o.kind == CUBE).unwrap();
    let p = robot.position;
    let near = robot_path.iter().any(|r| {
        (p[0] - r.x).abs() < 0.003 && (p[1] - r.y).abs() < 0.003 && (p[2] + r.z).abs() < 0.003
    });
    assert!(near, "the robot's cube at {p:?} is at no pose of the robot (z flipped)");

    // Head poses: the 20th of the second SI connection, after the first sent garbage, its
    // time moved from the device's clock onto the trial's by arrival (never after the step).
    let t_trial = app.world().resource::<TrialClock>().t();
    let world = app.world_mut();
    let h = world.query::<&HeadsetPose>().single(world).unwrap();
    let got: Vec<_> =
        h.samples.iter().chain(h.latest.iter()).map(|s| (s.t_source, s.pose)).collect();
    let last = got.iter().find(|(_, p)| (p.translation.x - 1.9).abs() < 1e-5);
    let (t, pose) = last.unwrap_or_else(|| panic!("the 20th head pose never came: {got:?}"));
    assert!((pose.translation.y - 1.6).abs() < 1e-6);
    assert!((0.0..=t_trial + 1e-9).contains(t), "at {t} s, the trial at {t_trial} s");
    assert!((pose.rotation.w - 1.0).abs() < 1e-6, "looking along −z: identity");
    let state = app.world().resource::<Hl2ssState>();
    assert!(
        state.log.iter().any(|(_, l)| l.contains("Spatial Input") && l.contains("reconnecting"))
    );
}

/// A dropped connection: the link connects again and builds the scene again after remove all,
/// so the headset holds exactly one set of objects, not the old one beside it as ghosts.
#[test]
fn hl2ss_a_reconnect_leaves_exactly_one_set_of_objects() {
    let emu = Hl2ssEmu::start(EmuOptions::default()).unwrap();
    let mut c = Config::default();
    c.sim.max_duration_s = 30.0;
    let mut app = app_with(&c, Hl2ssLink::start(emu.config(DEFAULT_TEXTURE_BUDGET)));
    paced(&mut app, 1.0, 1.5, |_, _| {});
    let n = app.world().resource::<Hl2ssState>().layout.as_ref().unwrap().patches.len();
    // Body, robot, nozzle, atlas quad, the placement check's box, the status text, the aim's
    // disc, and the patches.
    let one_set = FIXED as usize + n;
    assert_eq!(emu.objects(), one_set);
    emu.drop_client();
    paced(&mut app, 1.0, 4.0, |_, _| {});
    assert_eq!(emu.connections(), 2, "the link connected again");
    // The new connection began with remove all.
    let second: Vec<u32> = emu
        .frames()
        .iter()
        .flat_map(|f| f.ran.clone())
        .filter(|r| r.conn == 2)
        .map(|r| r.id)
        .take(2)
        .collect();
    assert_eq!(second, [18, 17], "begin display list, remove all");
    assert_eq!(emu.objects(), one_set, "one set of objects after the reconnect");
    let visible: Vec<_> = emu.visible().into_values().filter(|o| o.serial != AIM).collect();
    assert_eq!(
        visible.len(),
        one_set - 3,
        "all but the atlas quad (no picture yet), the box (no check) and the aim (shown only \
         while aimed at the mannequin) visible"
    );
    let stats = app.world().resource::<Hl2ssState>().link.stats();
    assert_eq!((stats.scenes_built, stats.umq_connections), (2, 2), "{stats:?}");
    assert_eq!(stats.failures(), 0, "{:?}", stats.failed);
}

/// The standalone hl2ss app (no Unity app) answers every command 0xFFFFFFFF: the scene side of
/// the link ends with a message that says what is missing, head poses go on, the trial goes on.
#[test]
fn hl2ss_standalone_ends_the_scene_with_a_message_and_the_trial_goes_on() {
    let emu = Hl2ssEmu::start(EmuOptions { standalone: true, ..Default::default() }).unwrap();
    let mut c = Config::default();
    c.sim.max_duration_s = 3.0;
    let mut app = app_with(&c, Hl2ssLink::start(emu.config(DEFAULT_TEXTURE_BUDGET)));
    paced(&mut app, 1.0, 2.5, |_, _| {});
    let state = app.world().resource::<Hl2ssState>();
    let stats = state.link.stats();
    assert!(stats.standalone, "{stats:?}");
    let why = stats.stopped.clone().unwrap();
    assert!(why.contains("Remote Unity Scene is not running on the emulated HoloLens"), "{why}");
    assert!(state.log.iter().any(|(_, l)| l.contains("Remote Unity Scene is not running")));
    assert_eq!(emu.connections(), 1, "the link did not try again");
    assert_eq!(emu.objects(), 0);
    let heads = state.heads_in;
    assert!(heads > 60, "head poses still came in: {heads}");
    holospray_app::run_to_end(&mut app);
    let t = app.world().resource::<TrialClock>().t();
    assert!(t >= 3.0, "the trial ran to its end ({t} s)");
}

/// The version is asked at connect: hl2ss before v1.0.25.0 is refused with a message, and the
/// link sends the scene no command. Spatial Input streams at 30 Hz up to v1.0.33, 60 Hz from
/// v1.0.34; both reach the headset's inbox.
#[test]
fn hl2ss_the_version_is_asked_old_ones_refused_and_both_pose_rates_come_in() {
    let mut c = Config::default();
    c.sim.max_duration_s = 30.0;
    let old = Hl2ssEmu::start(EmuOptions { version: [1, 0, 24, 3], ..Default::default() }).unwrap();
    let mut app = app_with(&c, Hl2ssLink::start(old.config(DEFAULT_TEXTURE_BUDGET)));
    paced(&mut app, 1.0, 1.0, |_, _| {});
    let stats = app.world().resource::<Hl2ssState>().link.stats();
    let why = stats.stopped.clone().unwrap_or_default();
    assert!(why.contains("hl2ss 1.0.24.3") && why.contains("older than 1.0.25.0"), "{why}");
    assert!(old.frames().is_empty(), "no command reached the old headset");
    drop(app);
    for (version, hz) in [([1, 0, 33, 0], 30.0), ([1, 0, 34, 0], 60.0)] {
        let emu = Hl2ssEmu::start(EmuOptions { version, ..Default::default() }).unwrap();
        let mut app = app_with(&c, Hl2ssLink::start(emu.config(DEFAULT_TEXTURE_BUDGET)));
        let mut times = Vec::new();
        paced(&mut app, 1.0, 2.0, |app, _| {
            let world = app.world_mut();
            let h = world.query::<&HeadsetPose>().single(world).unwrap();
            times.extend(h.samples.iter().map(|s| s.t_source));
        });
        times.sort_by(f64::total_cmp);
        times.dedup();
        let span = times.last().unwrap() - times.first().unwrap();
        let rate = (times.len() - 1) as f64 / span;
        assert!((rate - hz).abs() < 0.1 * hz, "v{version:?}: {rate:.1} Hz, want {hz}");
        let stats = app.world().resource::<Hl2ssState>().link.stats();
        let want = holospray_headset::hl2ss::version_text(version);
        assert_eq!(stats.version.as_deref(), Some(want.as_str()));
    }
}

/// A 10-minute trial, emulated 10 times faster than real time (the trial paced to the same
/// factor): the wearer's picture of the dose keeps changing in every minute, is never more
/// than 2 s old (each patch shows, within [`COLOUR_STEP`], a colour its texels had in the
/// last 2 s of the trial), every update lands on one frame, and the textures the headset holds
/// (never freed) stay within the budget, the atlas quad still shown at the end. The textures'
/// bytes as the link counts them equal the emulator's count from the decoded pictures.
#[test]
fn hl2ss_a_ten_minute_trial_keeps_the_picture_fresh_within_the_texture_budget() {
    const SPEED: f64 = 10.0;
    const MAX_AGE: f64 = 2.0;
    let emu = Hl2ssEmu::start(EmuOptions { speed: SPEED, ..Default::default() }).unwrap();
    let mut c = Config::default();
    c.sim.max_duration_s = 600.0;
    // A slow, thin spray and a participant who never gives a patch up: liquid lands all along.
    c.nozzle.flow_rate_ml_per_s = 0.0025;
    c.participant.speed_m_per_s = [0.05, 0.05];
    c.participant.min_progress = 0.0;
    let mut app = app_with(&c, Hl2ssLink::start(emu.config(DEFAULT_TEXTURE_BUDGET)));
    let wall_start = Instant::now();
    let mut steps: Vec<(Instant, f64)> = Vec::with_capacity(80_000);
    let mut truth: Vec<Vec<(f64, [u8; 3])>> = Vec::new();
    let mut next_truth = 0.0;
    let mut seen = Seen::default();
    let mut lists: BTreeMap<u64, BTreeSet<u64>> = BTreeMap::new();
    let mut sizes: BTreeMap<u64, usize> = BTreeMap::new();
    let mut recoloured = [0u32; 10];
    let (mut checked, mut next_check, mut worst) = (0u32, 0.0, (0.0f64, String::new()));
    // The longest stretch of the trial between two checks, seconds.
    let (mut last_check, mut longest_gap) = (None::<f64>, 0.0f64);
    let mut fresh_half_second = 0u32;
    let mut analyse = |frames: Vec<FrameReport>,
                       steps: &[(Instant, f64)],
                       truth: &[Vec<(f64, [u8; 3])>]| {
        for f in frames {
            for r in &f.ran {
                let list = r.list.expect("every command in a display list");
                lists.entry(list).or_default().insert(f.frame);
                *sizes.entry(list).or_insert(0usize) += 1;
            }
            let i = steps.partition_point(|s| s.0 <= f.wall);
            let now = if i == 0 { 0.0 } else { steps[i - 1].1 };
            for (k, o) in &f.changed {
                if let (Some(o), Some(old)) = (o, seen.objects.get(k))
                    && o.serial >= FIXED
                    && o.colour != old.colour
                {
                    recoloured[((now / 60.0) as usize).min(9)] += 1;
                }
            }
            seen.apply(&f);
            if now < next_check || truth.is_empty() {
                continue;
            }
            next_check = now + 0.1;
            checked += 1;
            if let Some(l) = last_check {
                longest_gap = longest_gap.max(now - l);
            }
            last_check = Some(now);
            // The age of the picture: the largest, over the patches, of how far back in the
            // trial one must go to find the colour shown.
            let mut frame_age: f64 = 0.0;
            for o in
                seen.objects.values().filter(|o| o.active && o.kind == QUAD && o.serial >= FIXED)
            {
                let shown = [0, 1, 2].map(|j| (o.colour[j] * 255.0).round() as i32);
                let history = &truth[(o.serial - FIXED) as usize];
                let within = |age: f64| {
                    let from = history.partition_point(|h| h.0 <= now - age).saturating_sub(1);
                    let to = history.partition_point(|h| h.0 <= now);
                    let window = &history[from..to.max(from + 1)];
                    (0..3).all(|j| {
                        let lo = window.iter().map(|h| h.1[j] as i32).min().unwrap();
                        let hi = window.iter().map(|h| h.1[j] as i32).max().unwrap();
                        (lo - COLOUR_STEP as i32..=hi + COLOUR_STEP as i32).contains(&shown[j])
                    })
                };
                let age = [0.0, 0.1, 0.2, 0.5, 1.0, MAX_AGE].into_iter().find(|&a| within(a));
                match age {
                    Some(a) => frame_age = frame_age.max(a),
                    None => panic!(
                        "at {now:.2} s patch {} shows {shown:?}, a colour it had at no time in the \
                         last {MAX_AGE} s",
                        o.serial - FIXED
                    ),
                }
            }
            if frame_age <= 0.5 {
                fresh_half_second += 1;
            }
            if frame_age > worst.0 {
                worst = (frame_age, format!("{now:.1} s"));
            }
        }
    };
    paced(&mut app, SPEED, 600.0, |app, wall| {
        let t = app.world().resource::<TrialClock>().t();
        steps.push((wall, t));
        if t >= next_truth
            && let Some(layout) = app.world().resource::<Hl2ssState>().layout.clone()
        {
            next_truth = t + 0.05;
            let w = app.world();
            let atlas = &w.resource::<MannequinSurface>().0.atlas;
            let pattern = w.resource::<TargetPattern>();
            let now = layout.colours(
                atlas,
                &pattern.is_target,
                &w.resource::<DoseMirror>().0,
                pattern.dose,
            );
            truth.resize(now.len(), Vec::new());
            for (h, c) in truth.iter_mut().zip(now) {
                if h.last().is_none_or(|l| l.1 != c) {
                    h.push((t, c));
                }
            }
        }
        if steps.len().is_multiple_of(60) {
            analyse(emu.frames(), &steps, &truth);
        }
    });
    analyse(emu.frames(), &steps, &truth);
    let wall = wall_start.elapsed().as_secs_f64();
    let t_end = steps.last().unwrap().1;
    assert!(t_end >= 599.9, "the trial ran {t_end} s");
    let stats = app.world().resource::<Hl2ssState>().link.stats();
    let (textures, texture_bytes) = emu.textures();
    eprintln!(
        "hl2ss 10-minute trial: {wall:.0} s wall ({:.1}× real time); {checked} checks (at most \
         {longest_gap:.2} s apart), the \
         picture at most {} old (at {}), within 0.5 s at {fresh_half_second}; patches \
         recoloured per minute {recoloured:?}; {} display lists; {textures} textures, {:.1} MB \
         of {:.0}; {} scenes superseded in the slot",
        t_end / wall,
        worst.0,
        worst.1,
        lists.len(),
        texture_bytes as f64 / (1 << 20) as f64,
        DEFAULT_TEXTURE_BUDGET as f64 / (1 << 20) as f64,
        stats.scenes_superseded,
    );
    // The updates stay small: the mannequin's objects are placed again only when it moved.
    let mut updates: Vec<usize> = sizes.values().skip(1).copied().collect();
    updates.sort_unstable();
    let median = updates[updates.len() / 2];
    let large = updates.iter().filter(|&&n| n > 100).count();
    eprintln!(
        "hl2ss 10-minute trial: commands per update, median {median}, largest {}; {large} of {} over 100",
        updates.last().unwrap(),
        updates.len()
    );
    assert!(median <= 20, "median update of {median} commands");
    assert!(
        large * 100 <= updates.len(),
        "{large} of {} updates placed the mannequin again",
        updates.len()
    );
    // The picture was checked all through the trial, never more than a second apart (at 10×
    // real time a second of the trial is 100 ms of wall: the emulator's frames, 16 ms apart,
    // came as much as 54 ms apart when the test binary's other tests loaded both cores).
    assert!(
        checked > 1000 && longest_gap <= 1.0,
        "{checked} checks, {longest_gap:.2} s apart at most"
    );
    assert!(last_check.is_some_and(|l| l > 599.0), "checked up to {last_check:?} s");
    assert!(recoloured.iter().all(|&n| n > 0), "the picture froze: {recoloured:?}");
    let (&build, _) = lists.iter().next().unwrap();
    for (list, frames) in &lists {
        assert!(
            frames.len() == 1 || *list == build,
            "display list {list} ran over frames {frames:?}"
        );
    }
    assert!(texture_bytes <= DEFAULT_TEXTURE_BUDGET, "{texture_bytes} bytes of textures");
    assert!(textures >= 100, "the atlas picture was refreshed {textures} times");
    assert_eq!(stats.texture_bytes, texture_bytes, "the link's count of the headset's textures");
    assert!(!stats.atlas_over_budget);
    assert!(emu.visible().values().any(|o| o.serial == 3 && o.texture == Some(textures)));
    assert_eq!(stats.failures(), 0, "{:?}", stats.failed);
}

/// A budget of three atlas pictures: the third that would pass it is not sent, the atlas quad
/// is hidden with a message, and the patches go on being recoloured.
#[test]
fn hl2ss_past_the_texture_budget_the_atlas_quad_is_hidden_and_the_patches_go_on() {
    const SPEED: f64 = 10.0;
    let emu = Hl2ssEmu::start(EmuOptions { speed: SPEED, ..Default::default() }).unwrap();
    let budget = 3 * holospray_headset::hl2ss::texture_cost(128, 128);
    let mut c = Config::default();
    c.sim.max_duration_s = 40.0;
    let mut app = app_with(&c, Hl2ssLink::start(emu.config(budget)));
    let mut recoloured_after = 0;
    let mut hidden_at = None;
    let mut seen = Seen::default();
    paced(&mut app, SPEED, 40.0, |app, _| {
        let t = app.world().resource::<TrialClock>().t();
        for f in emu.frames() {
            for (k, o) in &f.changed {
                if let (Some(o), Some(old)) = (o, seen.objects.get(k))
                    && o.serial >= FIXED
                    && o.colour != old.colour
                    && hidden_at.is_some()
                {
                    recoloured_after += 1;
                }
            }
            seen.apply(&f);
            let atlas = seen.objects.values().find(|o| o.serial == 3);
            if hidden_at.is_none() && atlas.is_some_and(|a| !a.active && a.texture.is_some()) {
                hidden_at = Some(t);
            }
        }
    });
    let state = app.world().resource::<Hl2ssState>();
    let stats = state.link.stats();
    let (textures, bytes) = emu.textures();
    assert_eq!(textures, 3, "three pictures fit the budget");
    assert!(bytes <= budget && stats.atlas_over_budget, "{stats:?}");
    let t = hidden_at.expect("the atlas quad was hidden");
    assert!(
        (10.0..=16.0).contains(&t),
        "hidden at {t} s (pictures at 0, 5, 10 s; the 4th at 15 s)"
    );
    assert!(state.log.iter().any(|(_, l)| l.contains("atlas quad is hidden")), "{:?}", state.log);
    assert!(recoloured_after > 50, "{recoloured_after} patches recoloured after it was hidden");
}
