//! Recording and replay: exact replay, counterfactual replay, and bad files.

use holospray::config::Config;
use holospray_app::{Source, TrialSetup, load_scene, output, run_to_end};
use holospray_record::{ReadError, Recording};
use std::path::PathBuf;
use std::sync::Arc;

fn temp(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("holospray-it-rec-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir.join(name)
}

/// Simulates and records a trial; returns its metrics file (as JSON text) and the recording.
fn recorded(pattern: &str, mode: &str, seed: u64, name: &str) -> (String, PathBuf) {
    let mut c = Config::default();
    c.target.pattern = pattern.into();
    c.assist.mode = mode.into();
    c.sim.seed = seed;
    c.sim.max_duration_s = 8.0;
    let scene = load_scene(&c).unwrap();
    let path = temp(name);
    let setup = TrialSetup::new(&c, &scene, Source::default()).recorded(Some(path.clone()));
    let mut app = setup.build_app().unwrap();
    run_to_end(&mut app);
    assert_eq!(holospray_app::recording_error(&app), None);
    let m = output::metrics_file(app.world(), 0);
    (serde_json::to_string_pretty(&m).unwrap(), path)
}

fn replayed(rec: Recording, mode: Option<&str>) -> (String, output::MetricsFile) {
    let participant = rec.run.participant;
    let mut app =
        TrialSetup::replay(Arc::new(rec), mode.map(String::from)).unwrap().build_app().unwrap();
    run_to_end(&mut app);
    let m = output::metrics_file(app.world(), participant);
    (serde_json::to_string_pretty(&m).unwrap(), m)
}

#[test]
fn a_replay_gives_the_recorded_metrics_to_the_bit() {
    for (pattern, mode) in [("area", "manual"), ("strips", "auto")] {
        let (original, path) = recorded(pattern, mode, 4, &format!("{pattern}-{mode}.mcap"));
        let rec = Recording::open(&path).unwrap();
        assert!(rec.is_complete(), "{:?}", rec.cut_short);
        let recorded_metrics = rec.metrics.clone().unwrap();
        let (again, m) = replayed(rec, None);
        assert_eq!(original, again, "{pattern}/{mode}: metrics.json of the replay differs");
        assert_eq!(
            recorded_metrics,
            serde_json::to_value(&m.metrics).unwrap(),
            "against the recorded metrics message"
        );
    }
}

/// The trial's last frame only tells the writers to close (it does not wait for them); an app
/// dropped right after it still leaves a whole MCAP and a whole .rrd.
#[test]
fn files_closing_after_the_last_frame_are_whole_when_the_app_goes() {
    let mut c = Config::default();
    c.sim.max_duration_s = 4.0;
    let scene = load_scene(&c).unwrap();
    let (mcap, rrd) = (temp("dropped.mcap"), temp("dropped.rrd"));
    let sink = holospray_rerun::RerunSink::Save(rrd.clone());
    let setup = TrialSetup::new(&c, &scene, Source::default()).recorded(Some(mcap.clone()));
    let mut app = setup.with_rerun(Some(&sink)).unwrap().build_app().unwrap();
    use holospray::components::{TrialPhase, TrialState};
    let mut steps = 0;
    while app.world().resource::<TrialState>().phase != TrialPhase::Finished && steps < 2000 {
        app.update();
        steps += 1;
    }
    assert_eq!(app.world().resource::<TrialState>().phase, TrialPhase::Finished);
    drop(app);
    let rec = Recording::open(&mcap).unwrap();
    assert!(rec.is_complete(), "{:?}", rec.cut_short);
    assert!(rec.metrics.is_some(), "no metrics message");
    let bytes = std::fs::read(&rrd).unwrap();
    let tail = &bytes[bytes.len() - 16..];
    assert!(tail.windows(8).any(|w| w == b"RRF2FOOT"), "no footer: the .rrd was not finished");
}

#[test]
fn a_counterfactual_replay_keeps_the_motion_and_changes_the_robot() {
    let (original, path) = recorded("strips", "manual", 5, "counterfactual.mcap");
    let rec = Recording::open(&path).unwrap();
    let (_, semi) = replayed(rec, Some("semi_auto"));
    let manual: serde_json::Value = serde_json::from_str(&original).unwrap();
    assert_eq!(semi.mode, "semi_auto");
    // Same motion: the same trial length; another robot: other liquid.
    assert_eq!(manual["duration_s"].as_f64().unwrap(), semi.metrics.duration_s);
    assert_ne!(manual["volume_emitted_ml"].as_f64().unwrap(), semi.metrics.volume_emitted_ml);
}

#[test]
fn a_file_cut_short_is_read_to_its_last_whole_chunk_and_replayed_that_far() {
    let (_, path) = recorded("area", "manual", 6, "cut.mcap");
    let bytes = std::fs::read(&path).unwrap();
    let full = Recording::read(&bytes).unwrap();
    for fraction in [0.3, 0.6, 0.9] {
        let cut = &bytes[..(bytes.len() as f64 * fraction) as usize];
        let rec = Recording::read(cut).unwrap();
        assert!(
            rec.cut_short.is_some() || rec.metrics.is_none(),
            "{fraction}: reported as cut short"
        );
        assert!(!rec.is_complete());
        assert!(rec.last_step <= full.last_step);
        // It replays as far as it goes, and stops there.
        let last = rec.last_step;
        let (_, m) = replayed(rec, None);
        assert!(
            m.metrics.duration_s <= (last + 2) as f64 / 120.0 + 1e-9,
            "{fraction}: {} s",
            m.metrics.duration_s
        );
    }
}

#[test]
fn random_bytes_a_foreign_mcap_and_a_damaged_chunk_are_refused_or_read_partly_without_panic() {
    // Random bytes.
    let mut x: u64 = 0x1234_5678;
    let noise: Vec<u8> = (0..5000)
        .map(|_| {
            x ^= x << 13;
            x ^= x >> 7;
            x ^= x << 17;
            x as u8
        })
        .collect();
    let e = Recording::read(&noise).unwrap_err();
    assert!(matches!(e, ReadError::NotMcap(_)), "{e}");
    assert!(e.to_string().contains("not an MCAP file"));
    // An MCAP from another program.
    let path = temp("foreign.mcap");
    {
        let mut w =
            mcap::Writer::new(std::io::BufWriter::new(std::fs::File::create(&path).unwrap()))
                .unwrap();
        let schema = w.add_schema("sensor_msgs/Image", "ros1msg", b"uint32 height").unwrap();
        let ch = w.add_channel(schema, "/camera/image", "ros1", &Default::default()).unwrap();
        let header = mcap::records::MessageHeader {
            channel_id: ch,
            sequence: 1,
            log_time: 5,
            publish_time: 5,
        };
        w.write_to_known_channel(&header, &[1, 2, 3, 4]).unwrap();
        w.finish().unwrap();
    }
    let e = Recording::open(&path).unwrap_err();
    assert!(matches!(e, ReadError::NotHolospray { .. }), "{e}");
    assert!(
        e.to_string().contains("/camera/image")
            && e.to_string().contains("not recorded by holospray"),
        "{e}"
    );
    // A damaged chunk in the middle of a holospray recording.
    let (_, path) = recorded("islands", "manual", 7, "damaged.mcap");
    let mut bytes = std::fs::read(&path).unwrap();
    let mid = bytes.len() / 2;
    for b in &mut bytes[mid..mid + 64] {
        *b ^= 0xA5;
    }
    match Recording::read(&bytes) {
        Ok(rec) => assert!(rec.cut_short.is_some(), "the damage is reported"),
        Err(e) => assert!(!e.to_string().is_empty()),
    }
    // Empty and tiny files.
    assert!(matches!(Recording::read(b""), Err(ReadError::NotMcap(_))));
    assert!(Recording::read(b"\x89MCAP0\r\n").is_err());
}

/// Lengths that ask for gigabytes are refused, with the record and its length, before the MCAP
/// reader is asked to make room for them (`holospray_record::MAX_RECORD_BYTES`): a record that
/// says it is 4 GiB long, and a chunk that says it holds 4 GiB uncompressed.
#[test]
fn records_and_chunks_claiming_gigabytes_are_refused_from_the_bytes_there_are() {
    let record = |op: u8, body: &[u8], len: Option<u64>| {
        let mut r = vec![op];
        r.extend_from_slice(&len.unwrap_or(body.len() as u64).to_le_bytes());
        r.extend_from_slice(body);
        r
    };
    let string = |s: &str| {
        let mut b = (s.len() as u32).to_le_bytes().to_vec();
        b.extend_from_slice(s.as_bytes());
        b
    };
    let mut head = b"\x89MCAP0\r\n".to_vec();
    head.extend(record(0x01, &[string(""), string("holospray")].concat(), None));
    // A message record of 4 GiB, 16 bytes of it there.
    let mut bomb = head.clone();
    bomb.extend(record(0x05, &[0u8; 16], Some(4 << 30)));
    let started = std::time::Instant::now();
    let e = Recording::read(&bomb).map(|r| r.cut_short).unwrap_err();
    assert!(matches!(e, ReadError::NotMcap(_)), "{e}");
    let said = e.to_string();
    assert!(said.contains("(opcode 0x05) says it is 4096 MiB long, over the 256 MiB"), "{said}");
    // A chunk that says 4 GiB uncompressed, its records 32 bytes.
    let mut chunk = Vec::new();
    chunk.extend_from_slice(&0u64.to_le_bytes()); // message start time
    chunk.extend_from_slice(&0u64.to_le_bytes()); // message end time
    chunk.extend_from_slice(&(4u64 << 30).to_le_bytes()); // uncompressed size
    chunk.extend_from_slice(&0u32.to_le_bytes()); // uncompressed CRC (0: not checked)
    chunk.extend(string("")); // no compression
    chunk.extend_from_slice(&32u64.to_le_bytes());
    chunk.extend_from_slice(&[0u8; 32]);
    let mut bomb = head.clone();
    bomb.extend(record(0x06, &chunk, None));
    let e = Recording::read(&bomb).map(|r| r.cut_short).unwrap_err();
    assert!(e.to_string().contains("holds 4096 MiB uncompressed, over the 256 MiB"), "{e}");
    // A chunk the writer had not finished (its placeholder lengths, as a process killed
    // mid-chunk leaves it) is the tail of a recording cut short, not a bomb: left to the reader.
    let mut unfinished = chunk.clone();
    unfinished[16..24].copy_from_slice(&u64::MAX.to_le_bytes());
    let mut tail = head.clone();
    tail.extend(record(0x06, &unfinished, Some(u64::MAX)));
    if let Err(e) = Recording::read(&tail) {
        assert!(!e.to_string().contains("MiB"), "an unfinished chunk refused as too large: {e}");
    }
    // A channel whose topic says 4 GiB, in a 30-byte record: refused from its bytes, not
    // made room for (the mcap crate's reader would reserve the 4 GiB first).
    let mut channel = vec![1, 0, 0, 0];
    channel.extend_from_slice(&u32::MAX.to_le_bytes());
    channel.extend_from_slice(b"/holospray/run");
    let mut bomb = head.clone();
    bomb.extend(record(0x04, &channel, None));
    let e = Recording::read(&bomb).map(|r| r.cut_short).unwrap_err().to_string();
    assert!(e.contains("as far as its run: a channel record whose strings run past"), "{e}");
    assert!(started.elapsed() < std::time::Duration::from_secs(5), "no gigabytes were made");
}

/// A copy of the recording at `path` with its run message's `format` and `participant` set.
fn with_run(path: &std::path::Path, format: u64, participant: u64, name: &str) -> Vec<u8> {
    let bytes = std::fs::read(path).unwrap();
    let out = temp(name);
    {
        let mut w =
            mcap::Writer::new(std::io::BufWriter::new(std::fs::File::create(&out).unwrap()))
                .unwrap();
        for m in mcap::MessageStream::new(&bytes).unwrap() {
            let mut m = m.unwrap();
            if m.channel.topic == "/holospray/run" {
                let mut v: serde_json::Value = serde_json::from_slice(&m.data).unwrap();
                v["format"] = format.into();
                v["participant"] = participant.into();
                m.data = serde_json::to_vec(&v).unwrap().into();
            }
            w.write(&m).unwrap();
        }
        w.finish().unwrap();
    }
    std::fs::read(out).unwrap()
}

#[test]
fn the_recording_numbers_participants_from_1_and_still_reads_format_1() {
    let (_, path) = recorded("area", "manual", 3, "numbering.mcap");
    let bytes = std::fs::read(&path).unwrap();
    let run = mcap::MessageStream::new(&bytes)
        .unwrap()
        .map(Result::unwrap)
        .find(|m| m.channel.topic == "/holospray/run")
        .unwrap();
    let v: serde_json::Value = serde_json::from_slice(&run.data).unwrap();
    assert_eq!((v["format"].as_u64(), v["participant"].as_u64()), (Some(2), Some(1)), "{v}");
    assert_eq!(Recording::open(&path).unwrap().run.participant, 0, "read back as the index");
    // Format 1 numbered from 0.
    let old = Recording::read(&with_run(&path, 1, 4, "format1.mcap")).unwrap();
    assert_eq!(old.run.participant, 4);
    assert_eq!(Recording::read(&with_run(&path, 2, 5, "format2.mcap")).unwrap().run.participant, 4);
    for (format, participant, says) in [(2, 0, "participant 0"), (9, 1, "format 9")] {
        let e = Recording::read(&with_run(&path, format, participant, "bad.mcap")).unwrap_err();
        assert!(matches!(e, ReadError::BadRun(_)) && e.to_string().contains(says), "{e}");
    }
}

/// The researcher's pause: while paused the valve stays shut and the trial's own time stands
/// still (the score series, the longest trial and the duration count only the time running);
/// the recording marks it and its replay gives the same metrics to the bit.
#[test]
fn a_paused_trial_sprays_nothing_meanwhile_its_time_stops_and_its_replay_matches() {
    use holospray::components::*;
    let mut c = Config::default();
    c.sim.seed = 3;
    c.sim.max_duration_s = 6.0;
    // A slow participant, far from done at 6 s: the trial ends at its longest.
    c.participant.speed_m_per_s = [0.02, 0.02];
    c.participant.start_delay_s = [0.2, 0.2];
    let scene = load_scene(&c).unwrap();
    let path = temp("paused.mcap");
    let setup = TrialSetup::new(&c, &scene, Source::default()).recorded(Some(path.clone()));
    let mut app = setup.build_app().unwrap();
    let dt = app.world().resource::<TrialClock>().dt;
    let steps = |s: f64| (s / dt).round() as u64;
    let (mut emitted_at_pause, mut series_at_pause) = (0, 0.0);
    while app.world().resource::<TrialState>().phase != TrialPhase::Finished {
        let step = app.world().resource::<TrialClock>().step;
        if step == steps(2.0) {
            app.world_mut().resource_mut::<TrialState>().paused = true;
        }
        if step == steps(4.5) {
            app.world_mut().resource_mut::<TrialState>().paused = false;
        }
        app.update();
        let w = app.world();
        let paused = w.resource::<TrialState>().paused;
        let ledger = w.resource::<VolumeLedger>();
        let last_t = w.resource::<TaskScore>().series.last().map_or(0.0, |s| s.t);
        if step == steps(2.0) {
            (emitted_at_pause, series_at_pause) = (ledger.particles_emitted, last_t);
        } else if paused {
            assert_eq!(ledger.particles_emitted, emitted_at_pause, "sprayed while paused");
            assert_eq!(last_t, series_at_pause, "the trial's time moved while paused");
        }
        assert!(step < steps(30.0), "the trial did not end");
    }
    let m = holospray::systems::trial_metrics(app.world());
    let state = *app.world().resource::<TrialState>();
    assert_eq!(m.stop_reason, Some(StopReason::MaxDuration));
    assert!((m.paused_s - 2.5).abs() < 1.5 * dt, "{}", m.paused_s);
    assert!((m.duration_s - 6.0).abs() < 1.5 * dt, "{}", m.duration_s);
    assert!((state.t_stop.unwrap() - 8.5).abs() < 1.5 * dt, "{:?}", state.t_stop);
    assert!(m.particles_emitted > emitted_at_pause, "sprayed again after the pause");
    drop(app);
    let rec = Recording::open(&path).unwrap();
    assert_eq!(
        rec.pauses.iter().map(|p| (p.step, p.paused)).collect::<Vec<_>>(),
        vec![(steps(2.0) + 1, true), (steps(4.5) + 1, false)]
    );
    let (_, again) = replayed(rec, None);
    assert_eq!(again.metrics, m, "the replay of a paused trial");
}

/// `replay --mode hindsight-valve` on a manual trial's motion: the schedule's search says its
/// predicted MSE is below manual's and above its own bound, and in the particle simulation the
/// replay under it ends with a lower MSE in the target box than manual and semi_auto on the same
/// motion.
#[test]
fn the_hindsight_valve_is_not_beaten_by_a_causal_mode_on_the_same_motion() {
    use holospray_assist::hindsight_mode::HindsightValvePlugin;
    let (_, path) = recorded("area", "manual", 5, "hindsight-area.mcap");
    let rec = Arc::new(Recording::open(&path).unwrap());
    let (schedule, found) = holospray_app::hindsight::valve_schedule(&rec).unwrap();
    assert!(found.bound <= found.objective && found.objective < found.manual, "{found:?}");
    assert!(!schedule.open.is_empty() && schedule.open.len() < found.steps, "{found:?}");
    let mse = |mode: &str| {
        let setup = TrialSetup::replay(rec.clone(), Some(mode.into())).unwrap();
        let mut app = setup.build_app_with(|g| g.add(HindsightValvePlugin)).unwrap();
        app.insert_resource(schedule.clone());
        run_to_end(&mut app);
        output::metrics_file(app.world(), 1).metrics.mse_bbox
    };
    let (manual, semi, hindsight) = (mse("manual"), mse("semi_auto"), mse("hindsight-valve"));
    eprintln!(
        "area, seed 5: MSE manual {manual:.4}, semi_auto {semi:.4}, hindsight-valve {hindsight:.4} \
         (predicted {:.4}, bound {:.4})",
        found.objective, found.bound
    );
    assert!(hindsight < manual && hindsight < semi, "{hindsight} {manual} {semi}");
}

#[test]
fn the_gantry_search_follows_its_own_path_and_is_not_beaten_by_auto() {
    use holospray_assist::hindsight_mode::{
        GANTRY_CELL_M, HindsightGantryPlugin, MotionProbe, MotionProbePlugin, gantry_problem,
    };
    let (_, path) = recorded("strips", "manual", 5, "gantry-strips.mcap");
    let rec = Arc::new(Recording::open(&path).unwrap());
    let mut probe = TrialSetup::replay(rec.clone(), Some("manual".into()))
        .and_then(|t| t.build_app_with(|g| g.add(MotionProbePlugin)))
        .unwrap();
    run_to_end(&mut probe);
    let search = gantry_problem(probe.world(), GANTRY_CELL_M).unwrap();
    assert_eq!((search.grid.cells, search.grid.centre, search.grid.block_steps), (13, 6, 3));
    let (schedule, found) = holospray_app::hindsight::gantry_search(&search, &[], true);
    assert!(found.bound <= found.objective, "{found:?}");
    assert!(schedule.gantry.iter().any(|g| g.1 != 0.0), "the search never moved the gantry");
    // Replayed, the gantry goes exactly where the search's model of the core's limits says.
    let mut app = TrialSetup::replay(rec.clone(), Some(HindsightGantryPlugin::NAME.into()))
        .and_then(|t| t.build_app_with(|g| g.add(HindsightGantryPlugin).add(MotionProbePlugin)))
        .unwrap();
    app.insert_resource(schedule.clone());
    run_to_end(&mut app);
    let ran: Vec<(u64, f32)> =
        app.world().resource::<MotionProbe>().0.iter().map(|p| (p.step, p.offset)).collect();
    // (The two replays end as their last particles land: the common steps are compared.)
    let predicted = search.path_of(&schedule);
    let common = ran.len().min(predicted.len());
    assert!(common >= search.steps.len() && ran.last().unwrap().0 >= *search.steps.last().unwrap());
    assert_eq!(ran[..common], predicted[..common]);
    let searched = output::metrics_file(app.world(), 1).metrics.mse_bbox;
    let ceiling = holospray_app::hindsight::gantry_schedule(&rec).unwrap();
    let (_, auto) = replayed(Recording::open(&path).unwrap(), Some("auto"));
    eprintln!(
        "strips, seed 5: auto {:.4}, hindsight-gantry {:.4} ({}; {:?}); the search predicted \
         {:.4}, bound {:.4}, replayed {searched:.4}",
        auto.metrics.mse_bbox,
        ceiling.mse,
        ceiling.from,
        ceiling.candidates,
        found.exact,
        found.bound
    );
    assert!(ceiling.mse <= searched && ceiling.mse < auto.metrics.mse_bbox);
}
