//! The calibration plugin, in [`FrameSystems::Calibrate`]: collect → solve → track.
//!
//! It reads the headset's own reports ([`HeadsetPose`]) and the raw mocap samples of the marker
//! on the headset ([`RecentSamples`]), keeps both streams on their own clocks, and:
//!
//! 1. **collects** until the streams give the configured number of pairs (counted with the
//!    hold-off; [`CalibrationStatus::Collecting`]), or, with `calibration.stop_at_mm` (or
//!    `_mrad`), until a solve of the pairs so far, tried every [`STOP_CHECK_S`] from
//!    `min_pairs` on, predicts a 95 % bound under it ([`AlignmentQuality::bound_mm`] shows the
//!    bound falling meanwhile);
//! 2. **solves** the batch ([`crate::calibrate::calibrate`]: clock offset, pairing, solve) on a
//!    thread of its own, never inside a frame: the answer is taken [`SOLVE_LATENCY_S`] of trial
//!    time after the solve started (waiting for it then, if it is not done), so a trial is the
//!    same whatever the machine's speed; a refused batch reports what motion was missing
//!    ([`CalibrationStatus::Refused`]) and collection starts again;
//! 3. **tracks**: every later headset report is paired with the mocap at the same instant and
//!    folded into the drift filter ([`crate::filter::DriftFilter::after`]: by default a Kalman
//!    filter of the frame and the marker's offset from the batch's covariance, re-seeded at a
//!    detected jump of the headset's frame); [`WorldAlignment::t_ho`] and
//!    [`WorldAlignment::t_ro`] are the filtered estimates ([`CalibrationStatus::Tracking`]).
//!
//! **Anchors.** While tracking, each [`HeadsetAnchor`] the page reports (its spatial anchor's
//! pose in the headset's frame) keeps the registration with the anchor
//! ([`crate::anchors`]: the anchor's pose in the mocap frame, on disk). A new immersive session
//! ([`HeadsetSessionStarted`]: a new headset frame) starts again from 1; if the page then
//! restores an anchor kept within `calibration.anchor_valid_s`, its registration is the
//! candidate ([`CalibrationStatus::Checking`]): checked against
//! `calibration.anchor_check_pairs` fresh pairs, it is taken (tracking, no walk) when their RMS
//! position residual is within `anchor_check_factor` times the batch's own (at least
//! `anchor_check_min_mm`) and tracked from those pairs ([`DriftFilter::restored`]), and refused
//! otherwise (the walk goes on). Each is said in
//! [`CalibrationLog`].
//!
//! A [`Recalibrate`] message starts again from 1. A trial given a [`Registration`] (the last
//! trial's on the same headset) starts at 3: its clocks, mapped afresh by this trial's links,
//! are found again against the carried transforms ([`crate::pairing::realign_clock`]) on the
//! first [`REALIGN_S`] of reports whose motion fixes the offset to [`MAX_CLOCK_SE_S`] (those
//! before it are tracked on the carried offset); so are a restored anchor's.

use crate::calibrate::{CalibrateOptions, MAX_CLOCK_SE_S, Report, STOP_CHECK_S, calibrate};
use crate::filter::DriftFilter;
use crate::pairing::{Pair, Stamped, pair_streams, sample_at};
use crate::solve::CalibrationError;
use bevy::prelude::*;
use holospray::components::*;
use holospray::convert::{iso_from_na, iso_to_na};
use holospray::systems::FrameSystems;
use std::collections::VecDeque;

/// Registers the headset to the mocap and keeps it registered: from a walk, or from the
/// registration another trial on the same headset left (`from`: a study session's trials keep
/// their participant's calibration; a [`Recalibrate`] starts a walk again).
#[derive(Debug, Clone, Default)]
pub struct CalibrationPlugin {
    pub from: Option<Registration>,
}

/// A registration to carry into the next trial on the same headset: the tracking filter as a
/// trial left it, and when.
#[derive(Debug, Clone)]
pub struct Registration {
    pub filter: DriftFilter,
    pub clock_offset_s: f64,
    pub t_ro: Isometry3d,
    pub quality: AlignmentQuality,
    /// Seconds since it was solved, when it was taken.
    pub age_s: f64,
    /// When it was taken (the gap to the next trial widens the filter's uncertainty).
    pub taken: std::time::Instant,
}

impl Registration {
    /// What a trial's calibration holds now, if it is tracking (solved).
    #[must_use]
    pub fn of(world: &World) -> Option<Self> {
        let state = world.get_resource::<CalibrationState>()?;
        let alignment = world.get_resource::<WorldAlignment>()?;
        let t = world.resource::<TrialClock>().t();
        Some(Self {
            filter: state.filter.clone()?,
            clock_offset_s: state.clock_offset_s,
            t_ro: alignment.t_ro?,
            quality: alignment.quality,
            age_s: alignment.quality.solved_at_s.map_or(0.0, |at| t - at),
            taken: std::time::Instant::now(),
        })
    }
}

impl Plugin for CalibrationPlugin {
    fn build(&self, app: &mut App) {
        let c = app.world().resource::<RunConfig>().0.calibration.clone();
        let mut state = CalibrationState {
            options: CalibrateOptions::from_config(&c),
            target: c.pairs,
            config: c.clone(),
            headset: Vec::new(),
            mocap: VecDeque::new(),
            filter: None,
            clock_offset_s: 0.0,
            pending: VecDeque::new(),
            next_count_t: 0.0,
            next_check_t: 0.0,
            solving: None,
            realign: false,
            anchors: None,
            check: None,
            refused: None,
        };
        if let Some(r) = &self.from {
            let gap = r.taken.elapsed().as_secs_f64();
            let mut filter = r.filter.clone();
            filter.resume_after(gap);
            let mut a = app.world_mut().resource_mut::<WorldAlignment>();
            a.t_ho = filter.t_ho.map(|t| iso_from_na(&t));
            a.t_ro = Some(r.t_ro);
            // Its age counts from its solve, before this trial began.
            a.quality = AlignmentQuality { solved_at_s: Some(-(r.age_s + gap)), ..r.quality };
            a.status = CalibrationStatus::Tracking { samples: filter.samples };
            state.filter = Some(filter);
            state.clock_offset_s = r.clock_offset_s;
            state.realign = true;
        }
        app.insert_resource(state)
            .add_systems(FixedUpdate, calibrate_headset.in_set(FrameSystems::Calibrate));
    }
}

/// The plugin's own state: the two streams and, once solved, the filter.
#[derive(Resource)]
pub struct CalibrationState {
    pub options: CalibrateOptions,
    pub target: usize,
    /// The calibration's configuration (the tracking filter is made from it).
    pub config: holospray::config::CalibrationConfig,
    /// Headset reports since collection started (headset clock).
    headset: Vec<Stamped>,
    /// Marker samples (mocap clock): since collection started, then the last seconds.
    mocap: VecDeque<Stamped>,
    filter: Option<DriftFilter>,
    clock_offset_s: f64,
    /// Headset reports waiting for the mocap to cover their instant.
    pending: VecDeque<Stamped>,
    next_count_t: f64,
    /// When the pairs so far are next solved to see whether they are good enough.
    next_check_t: f64,
    /// The batch being solved.
    solving: Option<Solving>,
    /// Tracking from a carried or restored registration finds the clocks again on
    /// [`REALIGN_S`] of reports, and on the next as long as their motion does not fix them.
    realign: bool,
    /// The anchors file, opened at the first anchor report (`Err`: why it cannot be used).
    anchors: Option<Result<crate::anchors::AnchorStore, String>>,
    /// A registration restored from an anchor, under check.
    check: Option<AnchorCheck>,
    /// The anchor whose registration this session refused (not checked again until the next).
    refused: Option<String>,
}

/// A registration restored from an anchor, checked against fresh pairs.
struct AnchorCheck {
    uuid: String,
    t_ho: nalgebra::Isometry3<f64>,
    t_ro: nalgebra::Isometry3<f64>,
    clock_offset_s: f64,
    residual_mm: f64,
    /// The fresh pairs so far (checked, then the tracking filter's first).
    fresh: Vec<Pair>,
    /// Reports waiting for the mocap to cover their instant.
    pending: VecDeque<Stamped>,
}

/// Reports a carried registration takes to find the clocks again, seconds (then as many again,
/// until their motion fixes the offset to [`MAX_CLOCK_SE_S`]).
pub const REALIGN_S: f64 = 1.0;
/// How far from the carried clock offset it looks, seconds.
pub const REALIGN_SPAN_S: f64 = 0.05;

/// A batch solve under way on its own thread.
struct Solving {
    handle: std::thread::JoinHandle<Result<Report, CalibrationError>>,
    /// Trial time its answer is taken.
    at: f64,
    /// A try of the pairs so far (`calibration.stop_at_mm`): taken only when good enough.
    interim: bool,
}

impl CalibrationState {
    /// The headset-clock times of the jumps the filter detected.
    pub fn jumps(&self) -> &[f64] {
        self.filter.as_ref().map_or(&[], |f| &f.jumps)
    }
}

/// Trial time from the start of a batch solve to the use of its answer, seconds. The solve takes
/// a few milliseconds on its own thread; the frames go on meanwhile.
pub const SOLVE_LATENCY_S: f64 = 0.25;

/// Longest stretch of collection kept while waiting for enough pairs, seconds.
const MAX_COLLECTION_S: f64 = 60.0;
/// Marker history kept while tracking, seconds.
const TRACKING_HISTORY_S: f64 = 3.0;

/// One step of collect → solve → track.
pub fn calibrate_headset(
    clock: Res<TrialClock>,
    mut state: ResMut<CalibrationState>,
    mut alignment: ResMut<WorldAlignment>,
    mut recalibrate: MessageReader<Recalibrate>,
    mut sessions: MessageReader<HeadsetSessionStarted>,
    mut anchor_reports: MessageReader<HeadsetAnchor>,
    mut log: ResMut<CalibrationLog>,
    mut headsets: Query<(&RecentSamples, &mut HeadsetPose), With<Headset>>,
) {
    let Ok((recent, mut inbox)) = headsets.single_mut() else {
        return;
    };
    let state = &mut *state;
    let new_session = sessions.read().count() > 0;
    if new_session {
        state.check = None;
        state.refused = None;
        // The last session's registration is of another frame: shown no more.
        alignment.t_ho = None;
        if state.filter.is_some() {
            log.0.push((
                clock.t(),
                "a new headset session: its frame is new, so is its registration".into(),
            ));
        }
    }
    if recalibrate.read().count() > 0 || new_session {
        state.filter = None;
        state.realign = false;
        state.solving = None;
        alignment.quality.bound_mm = None;
        alignment.quality.bound_mrad = None;
        state.headset.clear();
        state.pending.clear();
        alignment.status = CalibrationStatus::Collecting { pairs: 0, target: state.target };
    }
    // New marker samples, in order.
    let newest = state.mocap.back().map_or(f64::NEG_INFINITY, |s| s.t);
    for s in recent.samples.iter().filter(|s| s.t_source > newest) {
        state.mocap.push_back(Stamped { t: s.t_source, pose: iso_to_na(&s.pose) });
    }
    // New headset reports.
    let mut reports: Vec<Stamped> = inbox
        .samples
        .drain(..)
        .map(|s| Stamped { t: s.t_source, pose: iso_to_na(&s.pose) })
        .collect();
    if let Some(last) = reports.last() {
        inbox.latest = Some(HeadsetSample { t_source: last.t, pose: iso_from_na(&last.pose) });
    }
    for a in anchor_reports.read() {
        anchor(state, &mut alignment, &mut log, a, clock.t());
    }
    if state.check.is_some() {
        check_anchor(state, &mut alignment, &mut log, &reports, clock.t());
    }
    // A carried or restored registration: the clocks found again on a second of reports (this
    // trial mapped them afresh), then tracking goes on from them. A second whose motion does
    // not fix the offset to MAX_CLOCK_SE_S is tracked with the offset as it is, and the next
    // second tried.
    if state.realign
        && let Some(f) = &state.filter
    {
        state.headset.append(&mut reports);
        let span = match (state.headset.first(), state.headset.last()) {
            (Some(a), Some(b)) => b.t - a.t,
            _ => 0.0,
        };
        if span >= REALIGN_S {
            // The reports the mocap covers at every offset tried.
            let (from, to) = match (state.mocap.front(), state.mocap.back()) {
                (Some(a), Some(b)) => (a.t, b.t),
                _ => (f64::INFINITY, f64::NEG_INFINITY),
            };
            let o = state.clock_offset_s;
            let covered: Vec<Stamped> = state
                .headset
                .iter()
                .filter(|h| h.t + o - REALIGN_SPAN_S >= from && h.t + o + REALIGN_SPAN_S <= to)
                .copied()
                .collect();
            let mocap: Vec<Stamped> = state.mocap.iter().copied().collect();
            if let Some(t_ho) = f.t_ho
                && covered.len() >= 10
                && let Some(d) = crate::pairing::realign_clock(
                    &covered,
                    &mocap,
                    &t_ho,
                    &f.t_ro,
                    o,
                    REALIGN_SPAN_S,
                    state.options.max_gap_s,
                )
                && d.se_s <= MAX_CLOCK_SE_S
            {
                state.clock_offset_s = d.offset_s;
                alignment.quality.clock_offset_s = d.offset_s;
                state.realign = false;
            }
            reports = std::mem::take(&mut state.headset);
        }
    }

    match state.filter.as_mut() {
        None => {
            state.headset.extend(reports);
            // Keep collection bounded while the person is not yet moving enough.
            if let Some(last) = state.headset.last().map(|s| s.t) {
                let keep = state.headset.partition_point(|s| s.t < last - MAX_COLLECTION_S);
                state.headset.drain(..keep);
            }
            if let Some(last) = state.mocap.back().map(|s| s.t) {
                while state.mocap.front().is_some_and(|s| s.t < last - MAX_COLLECTION_S - 1.0) {
                    state.mocap.pop_front();
                }
            }
            if let Some(solving) = &state.solving {
                if clock.t() + 1e-9 < solving.at {
                    return;
                }
                let Solving { handle, interim, .. } = state.solving.take().expect("a solve");
                let result = handle.join().unwrap_or(Err(CalibrationError::NoConvergence));
                take(state, &mut alignment, result, interim, clock.t());
                return;
            }
            if clock.t() < state.next_count_t {
                return;
            }
            state.next_count_t = clock.t() + 0.25;
            let mocap: Vec<Stamped> = state.mocap.iter().copied().collect();
            let o = state.options;
            let count = pair_streams(&state.headset, &mocap, 0.0, o.hold_off_m, o.max_gap_s).len();
            let target = state.target;
            let check = o.stops()
                && count >= o.solve.min_pairs
                && count < target
                && clock.t() >= state.next_check_t;
            if count < target && !check {
                let pairs = count;
                if state.check.is_some() {
                    return; // the status is the check's
                }
                alignment.status = match &alignment.status {
                    CalibrationStatus::Refused { message, .. } => {
                        CalibrationStatus::Refused { message: message.clone(), pairs, target }
                    }
                    _ => CalibrationStatus::Collecting { pairs, target },
                };
                return;
            }
            if check {
                state.next_check_t = clock.t() + STOP_CHECK_S;
            } else if state.check.is_none() {
                alignment.status = CalibrationStatus::Collecting { pairs: count, target };
            }
            let headset = state.headset.clone();
            let solve = move || calibrate(&headset, &mocap, &o);
            match std::thread::Builder::new().name("calibration-solve".into()).spawn(solve) {
                Ok(handle) => {
                    state.solving =
                        Some(Solving { handle, at: clock.t() + SOLVE_LATENCY_S, interim: check })
                }
                // No thread to be had: solve here.
                Err(_) => {
                    let mocap: Vec<Stamped> = state.mocap.iter().copied().collect();
                    let result = calibrate(&state.headset, &mocap, &o);
                    take(state, &mut alignment, result, check, clock.t());
                }
            }
        }
        Some(filter) => {
            state.pending.extend(reports);
            let covered = state.mocap.back().map_or(f64::NEG_INFINITY, |s| s.t);
            let mocap = state.mocap.make_contiguous();
            pair_covered(
                &mut state.pending,
                mocap,
                state.clock_offset_s,
                state.options.max_gap_s,
                |p| {
                    filter.update(&p);
                },
            );
            // Reports the mocap will never cover (a drop-out) are let go after a second.
            while state.pending.front().is_some_and(|h| h.t + state.clock_offset_s < covered - 1.0)
            {
                state.pending.pop_front();
            }
            while state.mocap.front().is_some_and(|s| s.t < covered - TRACKING_HISTORY_S) {
                state.mocap.pop_front();
            }
            alignment.t_ho = filter.t_ho.map(|t| iso_from_na(&t));
            alignment.t_ro = Some(iso_from_na(&filter.t_ro));
            alignment.status = CalibrationStatus::Tracking { samples: filter.samples };
        }
    }
}

/// Pairs the reports of `pending` whose instant the mocap covers (`offset`: mocap clock less
/// the headset's) with the marker's pose then, oldest first, and hands each to `each`; a report
/// the mocap does not cover yet stays, one in a drop-out is let go.
fn pair_covered(
    pending: &mut VecDeque<Stamped>,
    mocap: &[Stamped],
    offset: f64,
    max_gap_s: f64,
    mut each: impl FnMut(Pair),
) {
    let covered = mocap.last().map_or(f64::NEG_INFINITY, |s| s.t);
    while let Some(h) = pending.front().copied() {
        let t_mocap = h.t + offset;
        if t_mocap > covered {
            break; // its mocap has not arrived yet
        }
        pending.pop_front();
        if let Some(p_r) = sample_at(mocap, t_mocap, max_gap_s) {
            each(Pair { t: h.t, p_h: h.pose, p_r });
        }
    }
}

/// An anchor's id as the log shows it: its first 8 characters.
fn short(uuid: &str) -> &str {
    uuid.get(..8).unwrap_or(uuid)
}

/// Seconds since the Unix epoch, now.
fn unix_now() -> f64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0.0, |d| d.as_secs_f64())
}

/// An anchor reported: kept with the registration while tracking; a restored one, while not,
/// starts the check of the registration kept with it.
fn anchor(
    state: &mut CalibrationState,
    alignment: &mut WorldAlignment,
    log: &mut CalibrationLog,
    a: &HeadsetAnchor,
    t: f64,
) {
    let valid_s = state.config.anchor_valid_s;
    if valid_s <= 0.0 {
        return;
    }
    let store = state.anchors.get_or_insert_with(|| {
        crate::anchors::AnchorStore::default_path()
            .ok_or_else(|| "no $XDG_CONFIG_HOME or $HOME to keep anchors in".to_string())
            .and_then(|p| crate::anchors::AnchorStore::open(&p))
    });
    let store = match store {
        Ok(s) => s,
        Err(e) => {
            if !log.0.iter().any(|(_, l)| l.contains(e.as_str())) {
                log.0.push((t, format!("anchors not kept: {e}")));
            }
            return;
        }
    };
    let short = short(&a.uuid);
    let t_ha = iso_to_na(&a.t_ha);
    match (&state.filter, alignment.t_ho, alignment.t_ro) {
        (Some(_), Some(t_ho), Some(t_ro)) if state.check.is_none() => {
            let first = store.get(&a.uuid, unix_now(), f64::INFINITY).is_none();
            let kept = crate::anchors::KeptRegistration {
                uuid: a.uuid.clone(),
                t_oa: crate::anchors::FilePose::of(&(iso_to_na(&t_ho) * t_ha)),
                t_ro: crate::anchors::FilePose::of(&iso_to_na(&t_ro)),
                clock_offset_s: state.clock_offset_s,
                residual_mm: alignment.quality.residual_mm,
                saved_unix_s: unix_now(),
            };
            match store.keep(kept) {
                Ok(()) if first => {
                    log.0.push((t, format!("registration kept with the headset's anchor {short}")))
                }
                Ok(()) => {}
                Err(e) => log.0.push((t, format!("anchor {short} not kept: {e}"))),
            }
        }
        (None, ..)
            if a.restored && state.check.is_none() && state.refused.as_ref() != Some(&a.uuid) =>
        {
            let Some(kept) = store.get(&a.uuid, unix_now(), valid_s) else {
                log.0.push((
                    t,
                    format!("anchor {short} restored, but no registration kept with it within {valid_s} s: walk"),
                ));
                return;
            };
            let (Some(t_oa), Some(t_ro)) = (kept.t_oa.iso(), kept.t_ro.iso()) else { return };
            state.check = Some(AnchorCheck {
                uuid: a.uuid.clone(),
                t_ho: crate::anchors::restored(&t_oa, &t_ha),
                t_ro,
                clock_offset_s: kept.clock_offset_s,
                residual_mm: kept.residual_mm,
                fresh: Vec::new(),
                pending: VecDeque::new(),
            });
            let target = state.config.anchor_check_pairs;
            alignment.status = CalibrationStatus::Checking { pairs: 0, target };
            log.0.push((
                t,
                format!(
                    "anchor {short} restored: checking its registration on {target} fresh pairs"
                ),
            ));
        }
        _ => {}
    }
}

/// The check of a restored registration: each fresh pair's position residual; once there are
/// enough, the registration taken (tracking) or refused (the walk goes on).
fn check_anchor(
    state: &mut CalibrationState,
    alignment: &mut WorldAlignment,
    log: &mut CalibrationLog,
    reports: &[Stamped],
    t: f64,
) {
    let Some(check) = state.check.as_mut() else { return };
    check.pending.extend(reports.iter().copied());
    let mocap = state.mocap.make_contiguous();
    pair_covered(&mut check.pending, mocap, check.clock_offset_s, state.options.max_gap_s, |p| {
        check.fresh.push(p);
    });
    let target = state.config.anchor_check_pairs;
    let n = check.fresh.len();
    if n < target {
        alignment.status = CalibrationStatus::Checking { pairs: n, target };
        return;
    }
    // Where the registration puts the optical centre, and where the marker does, mm.
    let (t_ho, t_ro) = (check.t_ho, check.t_ro);
    let off =
        |p: &Pair| ((t_ho * p.p_h).translation.vector - (p.p_r * t_ro).translation.vector).norm();
    let rms = (check.fresh.iter().map(|p| off(p).powi(2)).sum::<f64>() / n as f64).sqrt() * 1e3;
    let c = &state.config;
    let limit = (c.anchor_check_factor * check.residual_mm).max(c.anchor_check_min_mm);
    let check = state.check.take().expect("a check");
    let short = short(&check.uuid).to_string();
    if rms <= limit {
        let filter = DriftFilter::restored(check.t_ho, check.t_ro, &check.fresh, c);
        let t_ho = filter.t_ho.unwrap_or(check.t_ho);
        state.filter = Some(filter);
        state.clock_offset_s = check.clock_offset_s;
        // The offset kept with the anchor is another process's mapping of the clocks.
        state.realign = true;
        state.headset.clear();
        state.pending.clear();
        state.solving = None;
        alignment.t_ho = Some(iso_from_na(&t_ho));
        alignment.t_ro = Some(iso_from_na(&check.t_ro));
        alignment.quality = AlignmentQuality {
            residual_mm: check.residual_mm,
            clock_offset_s: check.clock_offset_s,
            solved_at_s: Some(t),
            ..AlignmentQuality::default()
        };
        alignment.status = CalibrationStatus::Tracking { samples: 0 };
        log.0.push((
            t,
            format!(
                "registration restored from the headset's anchor {short}: {rms:.1} mm RMS off \
                 {n} fresh pairs (at most {limit:.1}), no walk"
            ),
        ));
    } else {
        let message = format!(
            "the registration kept with the headset's anchor is {rms:.0} mm off (at most \
             {limit:.1}): walk about and turn your head"
        );
        log.0.push((
            t,
            format!(
                "registration of the headset's anchor {short} refused: {rms:.1} mm RMS off {n} \
                 fresh pairs (at most {limit:.1}); a walk instead"
            ),
        ));
        alignment.status = CalibrationStatus::Refused { message, pairs: 0, target: state.target };
        state.refused = Some(check.uuid);
    }
}

/// Takes a solve's answer; an `interim` one (a try of the pairs so far) only when it is good
/// enough: otherwise its bound is shown, a refusal is let pass, and collection goes on.
fn take(
    state: &mut CalibrationState,
    alignment: &mut WorldAlignment,
    result: Result<Report, CalibrationError>,
    interim: bool,
    t: f64,
) {
    match result {
        Ok(r) if interim && !state.options.good_enough(&r) => {
            set_prediction(&mut alignment.quality, &r)
        }
        Err(_) if interim => {}
        result => apply(state, alignment, result, t),
    }
}

/// The report's predicted error and bound into `q`.
fn set_prediction(q: &mut AlignmentQuality, r: &Report) {
    q.predicted_mm = r.prediction.map(|p| p.error_mm);
    q.bound_mm = r.prediction.map(|p| p.bound_mm);
    q.bound_mrad = r.prediction.map(|p| p.bound_mrad);
}

/// Takes a batch's answer at trial time `t`: tracking from the reports after it, or the
/// refusal.
fn apply(
    state: &mut CalibrationState,
    alignment: &mut WorldAlignment,
    result: Result<Report, CalibrationError>,
    t: f64,
) {
    match result {
        Ok(report) => {
            let s = &report.solution;
            state.check = None; // a walk's own answer stands over an anchor's
            state.clock_offset_s = report.clock_offset_s;
            state.filter = Some(DriftFilter::after(&report, &state.config));
            alignment.t_ho = Some(iso_from_na(&s.t_ho));
            alignment.t_ro = Some(iso_from_na(&s.t_ro));
            alignment.quality = AlignmentQuality {
                residual_mm: s.residual_mm,
                residual_mrad: s.residual_mrad,
                pairs: s.pairs,
                inliers: s.inliers,
                clock_offset_s: report.clock_offset_s,
                excitation_deg: s.excitation_deg,
                error_mm: None,
                error_mrad: None,
                solved_at_s: Some(t),
                ..AlignmentQuality::default()
            };
            set_prediction(&mut alignment.quality, &report);
            alignment.status = CalibrationStatus::Tracking { samples: 0 };
            // Track from the reports after the batch (those of the solve's time among them).
            let after = report.pairs.last().map_or(f64::NEG_INFINITY, |p| p.t);
            state.pending = state.headset.iter().filter(|h| h.t > after).copied().collect();
            state.headset.clear();
        }
        Err(e) => {
            if state.check.is_none() {
                alignment.status = CalibrationStatus::Refused {
                    message: e.to_string(),
                    pairs: 0,
                    target: state.target,
                };
            }
            state.headset.clear();
        }
    }
}
