//! `Ingest`: the clock, and pose samples interpolated to the step time.

use crate::components::*;
use bevy::math::Isometry3d;
use bevy::prelude::*;

/// Advances the step counter: everything after this in the frame sees the new step's time.
/// The step's wall-clock instant goes to [`WallClock`] (live sources put their arrivals on the
/// trial's clock by it; nothing simulated reads it).
pub fn advance_clock(mut clock: ResMut<TrialClock>, mut wall: ResMut<WallClock>) {
    clock.step += 1;
    wall.0.observe(std::time::Instant::now(), clock.t());
}

/// Pauses a running trial whose robot or mannequin has been lost (tracked, then stale) for
/// `mocap.stale_pause_s`
/// (after the poses, so the pause holds this step's valve shut, live and replayed alike); the
/// researcher resumes it. A resume while still stale pauses again one such spell later.
pub fn pause_when_tracking_lost(
    clock: Res<TrialClock>,
    config: Res<RunConfig>,
    mut state: ResMut<TrialState>,
    mut watch: ResMut<TrackingWatch>,
    bodies: Query<&Tracking, Or<(With<Robot>, With<Mannequin>)>>,
) {
    let after = config.0.mocap.stale_pause_s;
    let t = clock.t();
    if !state.paused {
        watch.paused_trial = false;
    }
    // Lost: tracked once, stale now (a body never tracked, a static mannequin, is not lost).
    if !bodies.iter().any(|b| b.stale && b.last_sample_t.is_some()) {
        watch.stale_since = None;
        return;
    }
    let since = *watch.stale_since.get_or_insert(t);
    if after > 0.0 && state.phase == TrialPhase::Running && !state.paused && t - since >= after {
        state.paused = true;
        watch.paused_trial = true;
        watch.pauses += 1;
        watch.stale_since = Some(t);
    }
}

/// Notes what arrived this step in each body's inboxes (before they are consumed).
pub fn note_arrivals(mut bodies: Query<(&PoseSamples, Option<&HeadsetPose>, &mut Arrivals)>) {
    for (inbox, headset, mut arrivals) in &mut bodies {
        let arrivals = &mut *arrivals;
        arrivals.samples.clear();
        arrivals.headset.clear();
        let last = arrivals.last_sample_t.unwrap_or(f64::NEG_INFINITY);
        arrivals.samples.extend(inbox.samples.iter().filter(|s| s.t_source > last));
        if let Some(s) = arrivals.samples.last() {
            arrivals.last_sample_t = Some(s.t_source);
        }
        if let Some(h) = headset {
            let last = arrivals.last_headset_t.unwrap_or(f64::NEG_INFINITY);
            arrivals.headset.extend(h.samples.iter().filter(|s| s.t_source > last));
            if let Some(s) = arrivals.headset.last() {
                arrivals.last_headset_t = Some(s.t_source);
            }
        }
    }
}

/// Interpolates each tracked body's samples to the step time (lerp / slerp between the two
/// samples around it); when the newest sample is older than the step (the usual case for a live
/// source with latency), holds it. A body with no sample for longer than `mocap.max_gap_s` is
/// stale. Samples older than the one bracketing the step are dropped.
pub fn apply_pose_samples(
    clock: Res<TrialClock>,
    config: Res<RunConfig>,
    mut bodies: Query<(
        &mut PoseSamples,
        &mut Pose,
        &mut PoseHistory,
        &mut Tracking,
        Option<&mut RecentSamples>,
    )>,
) {
    let t = clock.t();
    let max_gap = config.0.mocap.max_gap_s;
    for (mut inbox, mut pose, mut history, mut tracking, mut recent) in &mut bodies {
        let offset = inbox.clock_offset;
        // Bodies that keep their raw samples get every sample that arrived, once.
        if let Some(recent) = recent.as_mut() {
            let newest = recent.samples.back().map_or(f64::NEG_INFINITY, |s| s.t_source);
            for s in inbox.samples.iter().filter(|s| s.t_source > newest) {
                recent.samples.push_back(*s);
            }
            let horizon =
                recent.samples.back().map_or(0.0, |s| s.t_source) - RecentSamples::SECONDS;
            while recent.samples.front().is_some_and(|s| s.t_source < horizon) {
                recent.samples.pop_front();
            }
        }
        // Keep the newest sample at or before t, and everything after it.
        while inbox.samples.len() >= 2 && inbox.samples[1].t_source - offset <= t {
            inbox.samples.pop_front();
            tracking.samples_used += 1;
        }
        if let Some(first) = inbox.samples.front().copied() {
            let t0 = first.t_source - offset;
            let (new_pose, pose_t) = match inbox.samples.get(1) {
                Some(next) if t0 <= t => {
                    let t1 = next.t_source - offset;
                    let s = ((t - t0) / (t1 - t0)) as f32;
                    (interpolate_pose(&first.pose, &next.pose, s), t)
                }
                _ => (first.pose, t0),
            };
            tracking.pose_t = Some(pose_t);
            let newest = inbox.samples.iter().map(|s| s.t_source - offset).filter(|&s| s <= t);
            let newest = newest.fold(f64::NEG_INFINITY, f64::max);
            if newest.is_finite() {
                tracking.last_sample_t = Some(newest);
            }
            pose.0 = new_pose;
        }
        let stale = tracking.last_sample_t.is_none_or(|s| t - s > max_gap);
        // A body never sampled (no source follows it, or none has yet) was never lost.
        if stale && !tracking.stale && tracking.last_sample_t.is_some() {
            tracking.dropouts += 1;
        }
        tracking.stale = stale;
        history.poses.push_back((t, pose.0));
        while history.poses.len() > PoseHistory::CAPACITY {
            history.poses.pop_front();
        }
    }
}

/// Pose between `a` (at 0) and `b` (at 1): translation lerp, rotation slerp.
pub fn interpolate_pose(a: &Isometry3d, b: &Isometry3d, s: f32) -> Isometry3d {
    let s = if s.is_finite() { s.clamp(0.0, 1.0) } else { 1.0 };
    Isometry3d {
        translation: a.translation.lerp(b.translation, s),
        rotation: a.rotation.slerp(b.rotation, s),
    }
}
