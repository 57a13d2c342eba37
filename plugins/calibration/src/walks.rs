//! Calibration walks from a second generator, written apart from `holospray_sim::headset`
//! (which the rest of holospray tests itself with), to test the calibration on motion it was
//! not tuned on: other motion spectra (mixed, slow turns, fast nods, pauses, a circle, a figure
//! eight), other marker placements, headset rates of 30–90 Hz and any clock offset. Pure: a
//! walk is a function of its [`WalkSpec`].
//!
//! The optical centre's true path `O(τ)`: a walking path, with the head's yaw, pitch and roll a
//! sum of sinusoids of random frequency and phase in the motion's band, about the walking
//! direction. The marker is `P_r = O · T_ro⁻¹` in the mocap frame, sampled at 240 Hz and stamped
//! `τ + offset` (0.5 mm and 1 mrad of noise per axis); the headset reports
//! `P_h = T_ho(τ)⁻¹ · O` at its rate, stamped `τ` (2 mm and 3 mrad). `T_ho` and `T_ro` are drawn
//! per walk: the marker 5–12 cm from the optical centre and turned 15–45° about a random axis.
//! The headset's frame stays where it started unless [`WalkSpec::frame`] asks for this
//! generator's own creep and relocalisations ([`FrameEvents`]), and the streams are clean unless
//! [`WalkSpec::lab`] asks for what a lab's recordings have ([`LabStreams`]: a headset pose that
//! wanders, occlusions, late mocap stamps, lost headset reports).

use crate::pairing::Stamped;
use crate::se3::Pose;
use nalgebra::{Translation3, UnitQuaternion, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};

/// The kind of head motion.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Motion {
    /// Turning and nodding at mixed frequencies (0.2–1.5 Hz) while walking a line back and
    /// forth.
    Mixed,
    /// Slow wide turns (0.05–0.25 Hz).
    SlowTurns,
    /// Fast nods (1.5–3 Hz) over a slow turn.
    FastNods,
    /// Mixed motion that stops dead for 1–2 s at a time.
    Pauses,
    /// Walking a circle, looking around.
    Circle,
    /// Walking a figure eight, looking around.
    FigureEight,
    /// Creeping: the head turns and the body moves so slowly (0.02–0.04 Hz) that a clock
    /// offset of a few milliseconds moves no pair beyond the noise.
    Creep,
}

impl Motion {
    pub const ALL: [Motion; 6] = [
        Motion::Mixed,
        Motion::SlowTurns,
        Motion::FastNods,
        Motion::Pauses,
        Motion::Circle,
        Motion::FigureEight,
    ];
}

/// One walk.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct WalkSpec {
    pub seed: u64,
    pub motion: Motion,
    /// Headset pose rate, Hz.
    pub headset_hz: f64,
    /// Mocap clock minus headset clock, seconds.
    pub offset_s: f64,
    pub duration_s: f64,
    /// What the headset's world frame does (nothing: it stays where it started).
    pub frame: FrameEvents,
    /// What a lab's recordings have that clean streams do not (nothing: clean streams).
    pub lab: LabStreams,
}

/// What a lab's recordings have that clean, evenly sampled streams with white noise do not:
/// a headset tracking error that wanders slowly rather than jumping from report to report,
/// the marker lost to the cameras for a moment, mocap samples stamped when they arrived over
/// the network rather than when the cameras took them, and headset reports lost on the way.
/// Drawn from a generator of their own, so a walk with none is the same walk as without this.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct LabStreams {
    /// The headset's pose wanders on top of its white noise: per axis an Ornstein–Uhlenbeck
    /// process of this standard deviation, mm and mrad, ...
    pub wander_mm: f64,
    pub wander_mrad: f64,
    /// ... and this time constant, s.
    pub wander_tau_s: f64,
    /// The marker occluded for 0.1–0.6 s (uniform) at this many random moments a minute: its
    /// mocap samples are missing.
    pub occlusions_per_minute: f64,
    /// Each mocap sample stamped this much late, uniform in 0…`mocap_stamp_late_s` seconds.
    pub mocap_stamp_late_s: f64,
    /// The fraction of headset reports lost, at random.
    pub headset_lost: f64,
}

impl LabStreams {
    /// The lab streams of the tests and of `calibrate --walks N --lab`: a 1 mm / 1.5 mrad
    /// wander of 0.5 s, 6 occlusions a minute, mocap stamps up to 3 ms late, 3 % of the headset
    /// reports lost. (Chosen here, not measured on a headset or a lab's mocap.)
    pub const TYPICAL: LabStreams = LabStreams {
        wander_mm: 1.0,
        wander_mrad: 1.5,
        wander_tau_s: 0.5,
        occlusions_per_minute: 6.0,
        mocap_stamp_late_s: 0.003,
        headset_lost: 0.03,
    };
}

/// What the headset's world frame does during a walk: this generator's own model, apart from
/// `holospray_sim::headset`'s random walk and 5 cm, 1° jumps about random axes. The frame creeps
/// at a constant velocity, and relocalisations move the world, as the wearer sees it, about
/// where the wearer stands: 1–8 cm at the wearer (log-uniform), turned by up to 2° about the
/// vertical through the wearer (a tracker that keeps gravity), one in three spread over three
/// headset frames as a device that smooths its corrections would. Drawn from a generator of
/// their own, so a walk with none is the same walk as without this.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct FrameEvents {
    /// The creep's speed along a random direction, m/s, and about a random axis, rad/s.
    pub creep_m_per_s: f64,
    pub creep_rad_per_s: f64,
    /// Relocalisations, at least 4 s apart, none before `quiet_s` nor in the walk's last 5 s.
    pub relocalisations: usize,
    pub quiet_s: f64,
}

/// One relocalisation of a walk's headset frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Relocalisation {
    /// Headset time of its first frame, s.
    pub t: f64,
    /// How far it moves the world at the wearer, m, and turns it about the vertical, rad.
    pub shift_m: f64,
    pub turn_rad: f64,
    /// Headset frames it is spread over.
    pub frames: usize,
}

/// The clock offsets of [`suite`]: in sync, +10, +37 and −60 ms.
pub const SUITE_OFFSETS_S: [f64; 4] = [0.0, 0.010, 0.037, -0.060];

/// `n` walks for each offset of [`SUITE_OFFSETS_S`], 10 s each: the motions and the headset
/// rates (30, 60, 90, 45 Hz) taken in turn, a seed of their own for each. Returns each walk's
/// index within its offset with its spec.
#[must_use]
pub fn suite(n: u64) -> Vec<(u64, WalkSpec)> {
    SUITE_OFFSETS_S
        .iter()
        .enumerate()
        .flat_map(|(i, &offset_s)| {
            (0..n).map(move |k| {
                let spec = WalkSpec {
                    seed: k + 1000 * i as u64,
                    motion: Motion::ALL[k as usize % Motion::ALL.len()],
                    headset_hz: [30.0, 60.0, 90.0, 45.0][(k as usize / 2) % 4],
                    offset_s,
                    duration_s: 10.0,
                    frame: FrameEvents::default(),
                    lab: LabStreams::default(),
                };
                (k, spec)
            })
        })
        .collect()
}

/// A generated walk: the two streams and the truth.
#[derive(Debug, Clone)]
pub struct Walk {
    pub headset: Vec<Stamped>,
    pub mocap: Vec<Stamped>,
    /// The headset's world frame at the walk's start.
    pub t_ho: Pose,
    pub t_ro: Pose,
    /// The headset's world frame at each headset report (all `t_ho` with no
    /// [`WalkSpec::frame`] events).
    pub frames: Vec<Pose>,
    pub relocalisations: Vec<Relocalisation>,
}

/// A sum of sinusoids.
struct Wave(Vec<Sinusoid>);

/// `a · sin(ω·t + φ)`.
struct Sinusoid {
    amplitude: f64,
    /// ω, rad/s.
    omega: f64,
    phase: f64,
}

impl Wave {
    fn new(rng: &mut ChaCha8Rng, amplitude: f64, band: (f64, f64), n: usize) -> Self {
        let parts = (0..n)
            .map(|_| {
                let f = rng.random_range(band.0..band.1);
                let a = amplitude * rng.random_range(0.5..1.0) / (n as f64).sqrt();
                Sinusoid {
                    amplitude: a,
                    omega: std::f64::consts::TAU * f,
                    phase: rng.random_range(0.0..std::f64::consts::TAU),
                }
            })
            .collect();
        Wave(parts)
    }

    fn at(&self, t: f64) -> f64 {
        self.0.iter().map(|s| s.amplitude * (s.omega * t + s.phase).sin()).sum()
    }
}

fn random_rotation(rng: &mut ChaCha8Rng, angle: f64) -> UnitQuaternion<f64> {
    let axis = Vector3::new(
        rng.random_range(-1.0..1.0),
        rng.random_range(-1.0..1.0),
        rng.random_range(-1.0..1.0),
    );
    let axis = if axis.norm() < 1e-3 { Vector3::y() } else { axis.normalize() };
    UnitQuaternion::from_scaled_axis(axis * angle)
}

/// Generates a walk.
#[must_use]
pub fn generate(spec: &WalkSpec) -> Walk {
    let mut rng = ChaCha8Rng::seed_from_u64(spec.seed ^ 0x5eed_ca11_b7a7_e000);
    // The marker: 5–12 cm from the optical centre, turned 15–45°.
    let dir = random_rotation(&mut rng, 1.0) * Vector3::new(0.0, 1.0, 0.3).normalize();
    let (distance, turn) = (rng.random_range(0.05..0.12), rng.random_range(15f64..45.0));
    let t_ro = Pose::from_parts(
        Translation3::from(dir * distance),
        random_rotation(&mut rng, turn.to_radians()),
    );
    // The headset's world frame in the mocap frame: anywhere in the room, any heading.
    let t_ho = Pose::from_parts(
        Translation3::new(
            rng.random_range(-2.0..2.0),
            rng.random_range(-0.5..0.5),
            rng.random_range(-2.0..2.0),
        ),
        UnitQuaternion::from_euler_angles(
            rng.random_range(-0.05..0.05),
            rng.random_range(-3.1..3.1),
            rng.random_range(-0.05..0.05),
        ),
    );
    let (yaw_a, yaw_band, pitch_a, pitch_band, roll_a) = match spec.motion {
        Motion::Mixed | Motion::Pauses => (0.5, (0.2, 1.2), 0.3, (0.3, 1.5), 0.1),
        Motion::SlowTurns => (0.9, (0.05, 0.25), 0.3, (0.08, 0.3), 0.08),
        Motion::FastNods => (0.4, (0.08, 0.3), 0.25, (1.5, 3.0), 0.05),
        Motion::Circle | Motion::FigureEight => (0.35, (0.15, 0.8), 0.25, (0.2, 1.0), 0.08),
        Motion::Creep => (0.5, (0.02, 0.04), 0.3, (0.02, 0.04), 0.05),
    };
    let yaw = Wave::new(&mut rng, yaw_a, yaw_band, 3);
    let pitch = Wave::new(&mut rng, pitch_a, pitch_band, 3);
    let roll = Wave::new(&mut rng, roll_a, (0.1, 0.6), 2);
    let bob =
        Wave::new(&mut rng, if spec.motion == Motion::Creep { 0.0 } else { 0.01 }, (1.6, 2.0), 1);
    let pace = if spec.motion == Motion::Creep { 0.1 } else { 1.0 };
    // Pauses: the motion's clock stands still for 1–2 s every 3–5 s.
    let mut stops = Vec::new();
    if spec.motion == Motion::Pauses {
        let mut t = rng.random_range(2.0..4.0);
        while t < spec.duration_s {
            let len = rng.random_range(1.0..2.0);
            stops.push((t, len));
            t += len + rng.random_range(3.0..5.0);
        }
    }
    let motion_time = |tau: f64| -> f64 {
        let mut t = tau;
        for &(s, len) in &stops {
            if tau > s {
                t -= (tau - s).min(len);
            }
        }
        t
    };
    let centre = Vector3::new(0.3, 1.65, -0.2);
    let path = |s: f64| -> (Vector3<f64>, f64) {
        match spec.motion {
            Motion::Circle => {
                let a = 0.33 * s;
                (
                    centre + Vector3::new(1.2 * a.cos(), 0.0, 1.2 * a.sin()),
                    a + std::f64::consts::FRAC_PI_2,
                )
            }
            Motion::FigureEight => {
                let a = 0.25 * s;
                let p = Vector3::new(1.3 * a.sin(), 0.0, 0.7 * (2.0 * a).sin());
                let v = Vector3::new(1.3 * a.cos(), 0.0, 1.4 * (2.0 * a).cos());
                (centre + p, v.x.atan2(v.z))
            }
            _ => {
                // Back and forth along a 2 m line, turning at the ends.
                let s = pace * s;
                let x = 1.0 * (0.2 * s).sin();
                // Facing the way of walking, turning round smoothly at the ends.
                let heading = std::f64::consts::FRAC_PI_2 * (1.0 - (3.0 * (0.2 * s).cos()).tanh());
                (centre + Vector3::new(x, 0.0, 0.0), heading + 0.3 * (0.2 * s).sin())
            }
        }
    };
    let optical_centre = |tau: f64| -> Pose {
        let s = motion_time(tau);
        let (p, heading) = path(s);
        let r = UnitQuaternion::from_euler_angles(0.0, heading + yaw.at(s), 0.0)
            * UnitQuaternion::from_euler_angles(pitch.at(s), 0.0, roll.at(s));
        Pose::from_parts(Translation3::from(p + Vector3::new(0.0, bob.at(s), 0.0)), r)
    };
    let noisy = |rng: &mut ChaCha8Rng, p: Pose, mm: f64, mrad: f64| -> Pose {
        let n = |rng: &mut ChaCha8Rng, s: f64| {
            Normal::new(0.0, s).expect("a positive deviation").sample(rng)
        };
        let dp = Vector3::new(n(rng, mm), n(rng, mm), n(rng, mm)) * 1e-3;
        let dr = Vector3::new(n(rng, mrad), n(rng, mrad), n(rng, mrad)) * 1e-3;
        Pose::from_parts(
            Translation3::from(p.translation.vector + dp),
            p.rotation * UnitQuaternion::from_scaled_axis(dr),
        )
    };
    let hn = (spec.duration_s * spec.headset_hz) as usize;
    let (frames, relocalisations) =
        frame_events(spec, &t_ho, hn, |tau| optical_centre(tau).translation.vector);
    let mut headset = Vec::new();
    for (k, frame) in frames.iter().enumerate() {
        let tau = k as f64 / spec.headset_hz;
        let p = frame.inverse() * optical_centre(tau);
        headset.push(Stamped { t: tau, pose: noisy(&mut rng, p, 2.0, 3.0) });
    }
    let mut mocap = Vec::new();
    // The mocap runs from before the headset's first sample to after its last, whatever the
    // offset.
    let (m0, m1) = (-0.5 - spec.offset_s.abs(), spec.duration_s + 0.5 + spec.offset_s.abs());
    let mut j = (m0 * 240.0).floor() as i64;
    while (j as f64) / 240.0 <= m1 {
        let tau = j as f64 / 240.0;
        let p = optical_centre(tau) * t_ro.inverse();
        mocap.push(Stamped { t: tau + spec.offset_s, pose: noisy(&mut rng, p, 0.5, 1.0) });
        j += 1;
    }
    let mut walk = Walk { headset, mocap, t_ho, t_ro, frames, relocalisations };
    lab_streams(spec, &mut walk);
    walk
}

/// `spec.lab`'s imperfections on `walk`'s clean streams.
fn lab_streams(spec: &WalkSpec, walk: &mut Walk) {
    let lab = &spec.lab;
    if *lab == LabStreams::default() {
        return;
    }
    let mut rng = ChaCha8Rng::seed_from_u64(spec.seed ^ 0x1ab5_7ea3_0c0d_e5a1);
    let normal = Normal::new(0.0, 1.0).expect("a unit deviation");
    // The wander: x_{k+1} = a·x_k + √(1 − a²)·σ·n_k with a = exp(−Δt/τ), stationary from the
    // first report.
    if lab.wander_tau_s > 0.0 && (lab.wander_mm > 0.0 || lab.wander_mrad > 0.0) {
        let a = (-1.0 / (spec.headset_hz * lab.wander_tau_s)).exp();
        let b = (1.0 - a * a).sqrt();
        let draw = |rng: &mut ChaCha8Rng| {
            Vector3::new(normal.sample(rng), normal.sample(rng), normal.sample(rng))
        };
        let (mut p, mut r) = (draw(&mut rng), draw(&mut rng));
        for h in &mut walk.headset {
            let pose = &mut h.pose;
            pose.translation.vector += p * (lab.wander_mm * 1e-3);
            pose.rotation *= UnitQuaternion::from_scaled_axis(r * (lab.wander_mrad * 1e-3));
            p = p * a + draw(&mut rng) * b;
            r = r * a + draw(&mut rng) * b;
        }
    }
    // Occlusions, on the mocap's own clock.
    let n = (lab.occlusions_per_minute * spec.duration_s / 60.0).round() as usize;
    let gaps: Vec<(f64, f64)> = (0..n)
        .map(|_| {
            let start = rng.random_range(0.0..spec.duration_s) + spec.offset_s;
            (start, start + rng.random_range(0.1..0.6))
        })
        .collect();
    walk.mocap.retain(|m| !gaps.iter().any(|&(a, b)| m.t >= a && m.t < b));
    if lab.mocap_stamp_late_s > 0.0 {
        for m in &mut walk.mocap {
            m.t += rng.random_range(0.0..lab.mocap_stamp_late_s);
        }
        walk.mocap.sort_by(|a, b| a.t.total_cmp(&b.t));
    }
    if lab.headset_lost > 0.0 {
        let keep: Vec<bool> =
            walk.headset.iter().map(|_| !rng.random_bool(lab.headset_lost.min(1.0))).collect();
        let mut k = keep.iter();
        walk.headset.retain(|_| *k.next().expect("one flag a report"));
        let mut k = keep.iter();
        walk.frames.retain(|_| *k.next().expect("one flag a report"));
    }
}

/// The headset's frame at each of `n` reports under `spec.frame`, from `t_ho`, for a wearer at
/// `wearer(τ)`: `C_m(τ)·…·C_1(τ) · exp(τ·ξ) · T_ho`, the creep `ξ` a constant twist in the mocap
/// frame and each relocalisation `C_j` a turn about the vertical through the wearer then a
/// shift, taken a fraction at a time over its frames.
fn frame_events(
    spec: &WalkSpec,
    t_ho: &Pose,
    n: usize,
    wearer: impl Fn(f64) -> Vector3<f64>,
) -> (Vec<Pose>, Vec<Relocalisation>) {
    let e = &spec.frame;
    let mut rng = ChaCha8Rng::seed_from_u64(spec.seed ^ 0x0f1a_3e5e_7e4e_4a11);
    let direction = |rng: &mut ChaCha8Rng| random_rotation(rng, 1.0) * Vector3::x();
    let creep = (direction(&mut rng) * e.creep_m_per_s, direction(&mut rng) * e.creep_rad_per_s);
    let dt = 1.0 / spec.headset_hz;
    // The relocalisations' times: evenly spread over the span allowed, jittered by ±1 s.
    let (start, end) = (e.quiet_s.max(1.0), spec.duration_s - 5.0);
    let mut jumps: Vec<(Relocalisation, Vector3<f64>)> = Vec::new();
    if e.relocalisations > 0 && end > start {
        let gap = (end - start) / e.relocalisations as f64;
        for j in 0..e.relocalisations {
            let t = start
                + gap * (j as f64 + 0.5)
                + rng.random_range(-1.0..1.0) * (gap - 4.0).clamp(0.0, 2.0) / 2.0;
            let t = (t / dt).round() * dt;
            let shift_m = 0.01 * 8f64.powf(rng.random_range(0.0..1.0));
            let turn_rad = rng.random_range(-2f64..2.0).to_radians();
            let frames = if j % 3 == 2 { 3 } else { 1 };
            let mut d = Vector3::new(
                rng.random_range(-1.0..1.0),
                rng.random_range(-0.3..0.3),
                rng.random_range(-1.0..1.0),
            );
            if d.norm() < 1e-3 {
                d = Vector3::x();
            }
            jumps.push((Relocalisation { t, shift_m, turn_rad, frames }, d.normalize() * shift_m));
        }
    }
    let frames = (0..n)
        .map(|k| {
            let tau = k as f64 * dt;
            let drift = Pose::from_parts(
                Translation3::from(creep.0 * tau),
                UnitQuaternion::from_scaled_axis(creep.1 * tau),
            );
            let mut frame = drift * t_ho;
            for (r, d) in &jumps {
                // The fraction of it done by this frame.
                let f = (((tau - r.t) / dt + 1.0) / r.frames as f64).clamp(0.0, 1.0);
                if f == 0.0 {
                    continue;
                }
                let p = wearer(r.t);
                let turn = UnitQuaternion::from_scaled_axis(Vector3::y() * r.turn_rad * f);
                // x ↦ R·(x − p) + p + f·d
                let c = Pose::from_parts(Translation3::from(p + d * f - turn * p), turn);
                frame = c * frame;
            }
            frame
        })
        .collect();
    (frames, jumps.into_iter().map(|(r, _)| r).collect())
}

/// The error of a registered hologram with the estimate `est` when the headset's world frame
/// truly is `truth`: the mean distance between where a point is drawn and where it is, over a
/// 5 × 3 × 5 grid of the 2 m × 1 m × 2 m box the walks cover (x −0.7…1.3, y 1.15…2.15,
/// z −1.2…0.8, metres), mm; and the rotation of `truth · est⁻¹`, mrad.
#[must_use]
pub fn hologram_error(est: &Pose, truth: &Pose) -> (f64, f64) {
    WALKS.error(est, truth)
}

/// The box the walks cover (x −0.7…1.3, y 1.15…2.15, z −1.2…0.8, metres).
pub const WALKS: crate::predict::Volume =
    crate::predict::Volume { min: [-0.7, 1.15, -1.2], max: [1.3, 2.15, 0.8] };

#[cfg(test)]
mod tests {
    use super::*;
    use crate::calibrate::{CalibrateOptions, calibrate};

    fn options() -> CalibrateOptions {
        let mut o = CalibrateOptions::from_config(&holospray::config::CalibrationConfig::default());
        o.pairs = None;
        o
    }

    /// 20 walks of the independent generator for each of four clock offsets (in sync, 10 ms,
    /// 37 ms, −60 ms), every motion kind and headset rates of 30, 60 and 90 Hz: the offset is
    /// found within 2 ms on every walk, and the solve's 95 % bound over the walks' box holds
    /// the true error on 90–99 % of them (a bound tuned to holospray's own simulator only
    /// would not).
    #[test]
    fn the_offset_is_found_on_walks_of_another_generator() {
        let mut o = options();
        o.volume = WALKS;
        let mut worst = (0.0f64, String::new());
        let mut errors = Vec::new();
        let (mut under_mm, mut under_mrad) = (0, 0);
        for (_, spec) in suite(20) {
            let w = generate(&spec);
            let r = calibrate(&w.headset, &w.mocap, &o).unwrap_or_else(|e| panic!("{spec:?}: {e}"));
            assert!(r.clock_note.is_none(), "{spec:?}: {:?}", r.clock_note);
            let err = (r.clock_offset_s - spec.offset_s).abs();
            if err > worst.0 {
                worst = (err, format!("{spec:?}"));
            }
            assert!(err < 0.002, "{spec:?}: offset {:+.2} ms", r.clock_offset_s * 1e3);
            let (mm, mrad) = hologram_error(&r.solution.t_ho, &w.t_ho);
            let p = r.prediction.unwrap_or_else(|| panic!("{spec:?}: no prediction"));
            under_mm += usize::from(mm <= p.bound_mm);
            under_mrad += usize::from(mrad <= p.bound_mrad);
            errors.push(mm);
        }
        errors.sort_by(f64::total_cmp);
        println!(
            "80 walks: worst offset error {:.2} ms ({}); hologram median {:.2} mm, worst {:.2} mm; \
             under the 95 % bound {under_mm} (mm) and {under_mrad} (mrad)",
            worst.0 * 1e3,
            worst.1,
            errors[errors.len() / 2],
            errors.last().unwrap()
        );
        let n = errors.len();
        for (what, under) in [("mm", under_mm), ("mrad", under_mrad)] {
            assert!(
                under * 100 >= 90 * n && under * 100 <= 99 * n,
                "the {what} bound holds on {under} of {n} walks, not 90-99 %"
            );
        }
    }

    /// The 80 walks of [`suite`] as a lab records them ([`LabStreams::TYPICAL`]: the headset's
    /// pose wandering, the marker occluded, mocap stamps late, headset reports lost): the offset
    /// the late stamps make (the true one plus their mean lateness) is found within 2 ms on
    /// every walk, the drift model takes the wander for what it is, and the 95 % bound holds the
    /// true error on 90–99 % of the walks.
    #[test]
    fn the_offset_is_found_on_lab_streams() {
        let mut o = options();
        o.volume = WALKS;
        let (mut errors, mut wanders, mut worst) = (Vec::new(), 0, 0.0f64);
        let (mut under_mm, mut under_mrad) = (0, 0);
        for (_, mut spec) in suite(20) {
            spec.lab = LabStreams::TYPICAL;
            let w = generate(&spec);
            let r = calibrate(&w.headset, &w.mocap, &o).unwrap_or_else(|e| panic!("{spec:?}: {e}"));
            assert!(r.clock_note.is_none(), "{spec:?}: {:?}", r.clock_note);
            let offset = spec.offset_s + spec.lab.mocap_stamp_late_s / 2.0;
            let err = (r.clock_offset_s - offset).abs();
            assert!(
                err < 0.002,
                "{spec:?}: offset {:+.2} ms off",
                (r.clock_offset_s - offset) * 1e3
            );
            worst = worst.max(err);
            wanders += usize::from(r.followed.as_ref().is_some_and(|f| f.wander.is_some()));
            let (mm, mrad) = hologram_error(&r.solution.t_ho, &w.t_ho);
            let p = r.prediction.unwrap_or_else(|| panic!("{spec:?}: no prediction"));
            under_mm += usize::from(mm <= p.bound_mm);
            under_mrad += usize::from(mrad <= p.bound_mrad);
            errors.push(mm);
        }
        errors.sort_by(f64::total_cmp);
        let n = errors.len();
        println!(
            "80 lab walks: worst offset error {:.2} ms; the wander modelled on {wanders}; hologram \
             median {:.2} mm, worst {:.2} mm; under the 95 % bound {under_mm} (mm) and \
             {under_mrad} (mrad)",
            worst * 1e3,
            errors[n / 2],
            errors[n - 1]
        );
        assert!(wanders * 10 >= n * 9, "the wander modelled on {wanders} of {n}");
        assert!(errors[n / 2] < 2.5, "hologram median {:.2} mm", errors[n / 2]);
        for (what, under) in [("mm", under_mm), ("mrad", under_mrad)] {
            assert!(
                under * 100 >= 90 * n && under * 100 <= 99 * n,
                "the {what} bound holds on {under} of {n} walks, not 90-99 %"
            );
        }
    }

    /// A walk whose motion is too slow to fix the clock offset is solved with the clocks in
    /// sync, and says so.
    #[test]
    fn a_walk_that_cannot_fix_the_offset_says_so() {
        let spec = WalkSpec {
            seed: 3,
            motion: Motion::Creep,
            headset_hz: 60.0,
            offset_s: 0.0,
            duration_s: 60.0,
            frame: FrameEvents::default(),
            lab: LabStreams::default(),
        };
        let w = generate(&spec);
        let r = calibrate(&w.headset, &w.mocap, &options()).unwrap();
        let note = r.clock_note.clone().expect("no note");
        assert!(
            note.contains("does not fix the clock offset") && note.contains("in sync"),
            "{note}"
        );
        assert_eq!(r.clock_offset_s, 0.0);
        assert!(r.clock_se_s.unwrap() > crate::calibrate::MAX_CLOCK_SE_S);
    }

    /// Pairs that no registration fits (the mocap's rigid body is another walker's) are
    /// refused with what to check, not answered with a frame.
    #[test]
    fn a_marker_on_another_body_is_refused() {
        let spec = |seed| WalkSpec {
            seed,
            motion: Motion::Mixed,
            headset_hz: 60.0,
            offset_s: 0.0,
            duration_s: 10.0,
            frame: FrameEvents::default(),
            lab: LabStreams::default(),
        };
        let (a, b) = (generate(&spec(5)), generate(&spec(6)));
        let e = calibrate(&a.headset, &b.mocap, &options()).expect_err("refused");
        assert!(matches!(e, crate::solve::CalibrationError::PoorFit { .. }), "{e}");
        assert!(e.to_string().contains("rigid body"), "{e}");
    }

    /// The tracking tests' walks: every motion kind at 30 and 60 Hz, 70 s, a 37 ms clock
    /// offset, seeds from `seed` on, the frame doing `frame`.
    fn tracking_walks(seed: u64, frame: FrameEvents) -> impl Iterator<Item = WalkSpec> {
        Motion::ALL.iter().enumerate().flat_map(move |(k, &motion)| {
            [30.0, 60.0].map(|headset_hz| WalkSpec {
                seed: seed + k as u64,
                motion,
                headset_hz,
                offset_s: 0.037,
                duration_s: 70.0,
                frame,
                lab: LabStreams::default(),
            })
        })
    }

    /// The batch on the first 10 s of `w`.
    fn first_10_s(w: &Walk, spec: &WalkSpec) -> crate::calibrate::Report {
        let batch: Vec<Stamped> = w.headset.iter().filter(|h| h.t < 10.0).copied().collect();
        calibrate(&batch, &w.mocap, &options()).unwrap_or_else(|e| panic!("{spec:?}: {e}"))
    }

    /// `f` over the rest of `w`, each report paired at the batch's clock offset: the times and
    /// the registered hologram's errors (mm).
    fn tracked(
        f: &mut crate::filter::DriftFilter,
        w: &Walk,
        r: &crate::calibrate::Report,
    ) -> Vec<(f64, f64)> {
        use crate::pairing::{Pair, sample_at};
        let mut e = Vec::new();
        for (i, h) in w.headset.iter().enumerate().filter(|(_, h)| h.t >= 10.0) {
            let Some(p_r) = sample_at(&w.mocap, h.t + r.clock_offset_s, 0.02) else { continue };
            if let Some(est) = f.update(&Pair { t: h.t, p_h: h.pose, p_r }) {
                e.push((h.t, hologram_error(&est, &w.frames[i]).0));
            }
        }
        e
    }

    /// Tracking after a 10 s walk of this generator, for 60 s more of the same motion (every
    /// kind, 30 and 60 Hz, a 37 ms clock offset; this generator's frame does not drift): no jump
    /// is detected, and the filter's refining `T_ro` with every pair brings the hologram closer
    /// than holding the batch's `T_ro` (what the filter did before it refined it).
    #[test]
    fn tracking_on_walks_of_another_generator_refines_t_ro_and_detects_nothing() {
        use crate::filter::DriftFilter;
        let cfg = holospray::config::CalibrationConfig::default();
        let (mut held_p50, mut refined_p50, mut closer) = (Vec::new(), Vec::new(), 0);
        for spec in tracking_walks(77, FrameEvents::default()) {
            let w = generate(&spec);
            let r = first_10_s(&w, &spec);
            let track = |hold: bool| {
                let f = DriftFilter::after(&r, &cfg);
                let mut f = if hold { f.with_t_ro_held() } else { f };
                let mut e: Vec<f64> = tracked(&mut f, &w, &r).into_iter().map(|x| x.1).collect();
                assert!(f.jumps.is_empty(), "{spec:?}: jumps detected at {:?}", f.jumps);
                let last = *e.last().expect("tracked");
                e.sort_by(f64::total_cmp);
                (e[e.len() / 2], last, crate::se3::distance(&f.t_ro, &w.t_ro).0)
            };
            let (held, refined) = (track(true), track(false));
            eprintln!(
                "{:?} {} Hz: hologram median {:.2} mm with T_ro held, {:.2} \
                 refined; at the end {:.2} and {:.2} mm; T_ro {:.2} and {:.2} mm off",
                spec.motion,
                spec.headset_hz,
                held.0,
                refined.0,
                held.1,
                refined.1,
                held.2 * 1e3,
                refined.2 * 1e3
            );
            assert!(refined.1 < 1.0, "{spec:?}: {:.2} mm off at the end", refined.1);
            held_p50.push(held.0);
            refined_p50.push(refined.0);
            closer += (refined.2 < held.2) as usize;
        }
        use holospray::domain::stats::median;
        let (h, r) = (median(&held_p50), median(&refined_p50));
        eprintln!(
            "median of the walks' medians: {h:.2} mm held, {r:.2} mm refined; T_ro closer on {closer} of 12"
        );
        assert!(r < 0.5 * h, "{r:.2} mm refined against {h:.2} mm held");
        assert!(closer >= 10, "T_ro closer to the truth on {closer} of 12 walks");
    }

    /// Tracking through this generator's relocalisations after a 10 s walk: 8 in 60 s, 11–75 mm
    /// at the wearer, up to 2° about the vertical, one in three spread over three frames; every
    /// motion kind at 30 and 60 Hz, a 37 ms clock offset; with the frame still, and creeping at
    /// 1 mm/s and 0.3 mrad/s (a drift that is not the random walk of holospray's simulator: the
    /// batch finds the creep, and the tracking filter carries the frame forward at it). Every
    /// relocalisation is detected within 0.5 s and none is detected that did not happen.
    #[test]
    fn tracking_through_relocalisations_of_another_generator() {
        for (creep_m_per_s, creep_rad_per_s) in [(0.0, 0.0), (0.001, 0.0003)] {
            let (mut back, mut medians, mut ends) = (Vec::new(), Vec::new(), Vec::new());
            let frame =
                FrameEvents { creep_m_per_s, creep_rad_per_s, relocalisations: 8, quiet_s: 12.0 };
            for spec in tracking_walks(177, frame) {
                let (median, walk_back, end) = track_through(&spec);
                medians.push(median);
                ends.push(end);
                back.extend(walk_back);
            }
            back.sort_by(f64::total_cmp);
            medians.sort_by(f64::total_cmp);
            ends.sort_by(f64::total_cmp);
            let (b50, worst) = (back[back.len() / 2], back[back.len() - 1]);
            eprintln!(
                "creep {:.1} mm/s: the batch's end frame {:.2}–{:.2} mm off; {} relocalisations \
                 back within 2 mm after {b50:.2} s (median), at most {worst:.2} s; tracking \
                 medians {:.2}–{:.2} mm",
                creep_m_per_s * 1e3,
                ends[0],
                ends[ends.len() - 1],
                back.len(),
                medians[0],
                medians[medians.len() - 1]
            );
            assert!(b50 <= 0.3 && worst <= 1.5, "back after {b50:.2} s, at most {worst:.2}");
            // The creep is carried forward at the batch's estimate of it.
            let most = if creep_m_per_s == 0.0 { 1.2 } else { 1.5 };
            assert!(medians[medians.len() - 1] < most, "{medians:.2?}");
        }
    }

    /// Tracking on streams as a lab records them ([`LabStreams::TYPICAL`]: the headset's pose
    /// wandering, the marker occluded, mocap stamps late, reports lost) after a 10 s walk,
    /// every motion at 30 and 60 Hz: the batch finds the wander and the tracking filter carries
    /// it in its state. With no relocalisation nothing is detected; through 8 relocalisations a
    /// walk each, every one is detected within 0.6 s, all but 1 in 20 within 0.5 s (an
    /// occlusion of up to 0.6 s may hide one: 2 of 96 came 0.53 and 0.55 s after, both in one),
    /// and none that did not happen.
    #[test]
    fn tracking_on_lab_streams() {
        let cfg = holospray::config::CalibrationConfig::default();
        for relocalisations in [0, 8] {
            let frame = FrameEvents { relocalisations, quiet_s: 12.0, ..Default::default() };
            let (mut medians, mut late, mut total, mut wanders) = (Vec::new(), 0, 0, 0);
            for mut spec in tracking_walks(177, frame) {
                spec.lab = LabStreams::TYPICAL;
                let w = generate(&spec);
                let r = first_10_s(&w, &spec);
                wanders += usize::from(r.followed.as_ref().is_some_and(|f| f.wander.is_some()));
                let mut f = crate::filter::DriftFilter::after(&r, &cfg);
                let e = tracked(&mut f, &w, &r);
                let within = |d: f64, j: &Relocalisation| d >= j.t && d <= j.t + 0.6;
                for j in &w.relocalisations {
                    let first = f.jumps.iter().find(|&&d| within(d, j));
                    let Some(&d) = first else {
                        panic!("{spec:?}: {j:?} not detected (detections at {:?})", f.jumps)
                    };
                    total += 1;
                    late += usize::from(d > j.t + 0.5);
                }
                let false_detections: Vec<&f64> = f
                    .jumps
                    .iter()
                    .filter(|&&d| !w.relocalisations.iter().any(|j| within(d, j)))
                    .collect();
                assert!(
                    false_detections.is_empty(),
                    "{spec:?}: false detections at {false_detections:?}"
                );
                let errors: Vec<f64> = e.iter().map(|x| x.1).collect();
                medians.push(holospray::domain::stats::median(&errors));
            }
            medians.sort_by(f64::total_cmp);
            eprintln!(
                "lab streams, {relocalisations} relocalisations a walk: the wander modelled on \
                 {wanders} of 12; {total} detected, {late} of them after 0.5 s; tracking \
                 medians {:.2}-{:.2} mm",
                medians[0],
                medians[medians.len() - 1]
            );
            assert!(wanders >= 11, "the wander modelled on {wanders} of 12 walks");
            assert!(late * 20 <= total, "{late} of {total} detected after 0.5 s");
            let most = if relocalisations == 0 { 1.5 } else { 2.0 };
            assert!(medians[medians.len() - 1] < most, "{medians:.2?}");
        }
    }

    /// [`tracking_through_relocalisations_of_another_generator`]'s one walk: the batch on its
    /// first 10 s, then the filter. Asserts the detections; returns the hologram's median error
    /// while tracking (mm), the seconds after each relocalisation until it was within 2 mm, and
    /// the batch's error against the frame at its last report (mm).
    fn track_through(spec: &WalkSpec) -> (f64, Vec<f64>, f64) {
        let w = generate(spec);
        let r = first_10_s(&w, spec);
        let last = w.headset.iter().rposition(|h| h.t < 10.0).expect("reports");
        let end = hologram_error(&r.solution.t_ho, &w.frames[last]).0;
        let mut f =
            crate::filter::DriftFilter::after(&r, &holospray::config::CalibrationConfig::default());
        let e = tracked(&mut f, &w, &r);
        let within = |d: f64, j: &Relocalisation| d >= j.t && d <= j.t + 0.5;
        let back = w
            .relocalisations
            .iter()
            .map(|j| {
                assert!(
                    f.jumps.iter().any(|&d| within(d, j)),
                    "{spec:?}: {j:?} not detected (detections at {:?})",
                    f.jumps
                );
                let back = e.iter().find(|(t, x)| *t > j.t && *x < 2.0);
                back.map_or(f64::INFINITY, |(t, _)| t - j.t)
            })
            .collect();
        let false_detections: Vec<&f64> =
            f.jumps.iter().filter(|&&d| !w.relocalisations.iter().any(|j| within(d, j))).collect();
        assert!(false_detections.is_empty(), "{spec:?}: false detections at {false_detections:?}");
        let errors: Vec<f64> = e.iter().map(|x| x.1).collect();
        (holospray::domain::stats::median(&errors), back, end)
    }

    /// A relocalisation of this generator halfway through a 20 s walk (24 walks, every motion,
    /// 10–69 mm at the wearer): the batch splits the walk there and solves the part after it,
    /// or refuses it with the motion that part lacks.
    #[test]
    fn a_relocalisation_during_a_walk_of_another_generator_splits_it() {
        let (mut split, mut errors, mut refused) = (0, Vec::new(), 0);
        for k in 0..24u64 {
            let motion = Motion::ALL[k as usize % Motion::ALL.len()];
            let frame = FrameEvents { relocalisations: 1, quiet_s: 5.0, ..Default::default() };
            let spec = WalkSpec {
                seed: 500 + k,
                motion,
                headset_hz: 60.0,
                offset_s: 0.037,
                duration_s: 20.0,
                frame,
                lab: LabStreams::default(),
            };
            let w = generate(&spec);
            let j = w.relocalisations[0];
            match calibrate(&w.headset, &w.mocap, &options()) {
                Ok(r) => {
                    assert!(r.drift_note.is_none(), "{spec:?}: {:?}", r.drift_note);
                    let at = r.frame_jump_s.map(|s| s + w.headset[0].t);
                    split += usize::from(at.is_some_and(|s| (s - j.t).abs() < 0.2));
                    let end = w.frames[w.frames.len() - 1];
                    errors.push(hologram_error(&r.solution.t_ho, &end).0);
                }
                Err(crate::solve::CalibrationError::TooLittleRotation { .. }) => refused += 1,
                Err(e) => panic!("{spec:?}: {e}"),
            }
        }
        let m = holospray::domain::stats::median(&errors);
        eprintln!(
            "{split} of {} split at the relocalisation ({refused} refused for the motion after \
             it); the frame at the end {m:.2} mm off (median), {:.2?}",
            errors.len(),
            errors
        );
        assert!(split >= 22 && refused <= 1, "{split} split, {refused} refused");
        assert!(m < 1.5, "{errors:.2?}");
        // A pass whose fast random walk slid over the jump no longer wins on the pairs after it
        // alone: that left a 13.7 mm step on slow turns unsplit and the frame 7.5 mm off.
        assert!(errors.iter().all(|&e| e < 3.0), "{errors:.2?}");
    }

    /// The 95 % bound of 10 s walks (every motion at 30 and 60 Hz, 37 ms offset, 8 seeds) whose
    /// frame creeps at a constant 0.5 or 1 mm/s and 0.15 or 0.3 mrad/s, a drift that is not
    /// the random walk of holospray's simulator: with the creep in the drift model, the end
    /// frame's true error is under it on at least 85 % of the walks (the random walk alone
    /// covered 52 of 96 at 1 mm/s).
    #[test]
    fn the_bound_holds_when_the_frame_creeps() {
        let mut o = options();
        o.volume = WALKS;
        for (creep_m_per_s, creep_rad_per_s) in [(0.0005, 0.00015), (0.001, 0.0003)] {
            let frame =
                FrameEvents { creep_m_per_s, creep_rad_per_s, relocalisations: 0, quiet_s: 0.0 };
            let (mut under_mm, mut under_mrad, mut creeps) = (0, 0, 0);
            let mut errors = Vec::new();
            for seed in 0..8u64 {
                for (k, &motion) in Motion::ALL.iter().enumerate() {
                    for headset_hz in [30.0, 60.0] {
                        let spec = WalkSpec {
                            seed: 5000 + seed * 10 + k as u64,
                            motion,
                            headset_hz,
                            offset_s: 0.037,
                            duration_s: 10.0,
                            frame,
                            lab: LabStreams::default(),
                        };
                        let w = generate(&spec);
                        let r = calibrate(&w.headset, &w.mocap, &o)
                            .unwrap_or_else(|e| panic!("{spec:?}: {e}"));
                        let end = w.frames.last().expect("frames");
                        let (mm, mrad) = hologram_error(&r.solution.t_ho, end);
                        let p = r.prediction.unwrap_or_else(|| panic!("{spec:?}: no prediction"));
                        under_mm += usize::from(mm <= p.bound_mm);
                        under_mrad += usize::from(mrad <= p.bound_mrad);
                        creeps += usize::from(r.followed.is_some_and(|f| f.creep.is_some()));
                        errors.push(mm);
                    }
                }
            }
            errors.sort_by(f64::total_cmp);
            let n = errors.len();
            println!(
                "creep {:.1} mm/s: {n} walks, the creep modelled on {creeps}; the end frame \
                 {:.2} mm off (median), at most {:.2}; under the bound {under_mm} (mm) and \
                 {under_mrad} (mrad)",
                creep_m_per_s * 1e3,
                errors[n / 2],
                errors[n - 1]
            );
            for (what, under) in [("mm", under_mm), ("mrad", under_mrad)] {
                assert!(under * 100 >= 85 * n, "the {what} bound holds on {under} of {n}");
            }
        }
    }
}
