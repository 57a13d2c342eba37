//! The simulated headset and the calibration walk (plain Rust, f64).
//!
//! A person walks round the arena turning their head; the motion capture tracks the marker on
//! the headset (`P_r`, with the mocap's noise, on the mocap's clock and rate); the headset
//! reports its optical centre in its own world frame (`P_h`, with its own noise, clock and rate).
//! That world frame is where the headset believes the mocap origin is, `T_ho`; it drifts (a slow
//! random walk) and sometimes jumps (a relocalisation). The marker sits at a fixed, hidden
//! offset from the optical centre, `T_ro`. So, with `O` the optical centre's true pose in the
//! mocap frame: `P_r = O · T_ro⁻¹` and `P_h = T_ho(t)⁻¹ · O` (seed eq. 1).

use holospray::config::Config;
use holospray::domain::rng::Rng;
use holospray_calibration::pairing::Stamped;
use holospray_calibration::se3::Pose;
use nalgebra::{Translation3, UnitQuaternion, Vector3};
use rand::Rng as _;
use rand_distr::StandardNormal;

/// How the head moves during a walk.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Walk {
    /// The seed's calibration walk: round an ellipse at a walking pace, turning the head
    /// left-right, nodding up-down, a little tilt.
    Calibration,
    /// Walking a straight line without turning the head (degenerate: no rotation).
    PureTranslation,
    /// Walking round while turning the head left-right only (degenerate: one axis).
    YawOnly,
}

/// The optical centre's true pose in the mocap frame at time `tau` (Y up, the head's −Z
/// forward).
pub fn head_pose(walk: Walk, tau: f64) -> Pose {
    let speed = 0.6; // m/s
    let (a, b) = (1.2, 0.8); // ellipse semi-axes, m
    let bob = 0.015 * (2.0 * std::f64::consts::TAU * tau).sin(); // 2 steps a second
    match walk {
        Walk::PureTranslation => Pose::from_parts(
            Translation3::new(-1.5 + speed * tau, 1.65 + bob, 0.0),
            UnitQuaternion::from_euler_angles(0.0, -std::f64::consts::FRAC_PI_2, 0.0),
        ),
        Walk::Calibration | Walk::YawOnly => {
            // Angle round the ellipse for an approximately constant pace.
            let s = speed * tau / (0.5 * (a + b));
            let p = Vector3::new(a * s.cos(), 1.65 + bob, b * s.sin());
            let v = Vector3::new(-a * s.sin(), 0.0, b * s.cos());
            // Facing along the walk: the head's −Z along v.
            let heading = (-v.x).atan2(-v.z);
            let look = 35f64.to_radians() * (std::f64::consts::TAU * 0.4 * tau).sin();
            let (nod, tilt) = if walk == Walk::Calibration {
                (
                    20f64.to_radians() * (std::f64::consts::TAU * 0.55 * tau + 1.0).sin(),
                    5f64.to_radians() * (std::f64::consts::TAU * 0.3 * tau).sin(),
                )
            } else {
                (0.0, 0.0)
            };
            let q = UnitQuaternion::from_axis_angle(&Vector3::y_axis(), heading + look)
                * UnitQuaternion::from_axis_angle(&Vector3::x_axis(), nod)
                * UnitQuaternion::from_axis_angle(&Vector3::z_axis(), tilt);
            Pose::from_parts(Translation3::from(p), q)
        }
    }
}

/// The hidden truth of a simulated headset.
#[derive(Debug, Clone)]
pub struct HeadsetTruth {
    /// Optical centre in the marker frame.
    pub t_ro: Pose,
    /// The headset world frame in the mocap frame over time: `(simulation time, T_ho)`, one per
    /// headset sample.
    pub t_ho: Vec<(f64, Pose)>,
}

impl HeadsetTruth {
    /// `T_ho` at simulation time `tau` (the last value at or before it).
    pub fn t_ho_at(&self, tau: f64) -> Pose {
        let i = self.t_ho.partition_point(|e| e.0 <= tau);
        self.t_ho[i.saturating_sub(1)].1
    }
}

/// Recorded streams of one simulated walk.
#[derive(Debug, Clone)]
pub struct Streams {
    /// `P_h` on the headset's clock.
    pub headset: Vec<Stamped>,
    /// `P_r` on the mocap's clock.
    pub mocap: Vec<Stamped>,
    pub truth: HeadsetTruth,
    /// Mocap clock minus headset clock, seconds (the offset calibration must find).
    pub clock_offset_s: f64,
}

/// The hidden `T_ro` of the configuration.
pub fn configured_t_ro(config: &Config) -> Pose {
    let h = &config.headset;
    let [rx, ry, rz] = h.optical_centre_in_marker_deg.map(f64::to_radians);
    Pose::from_parts(
        Translation3::from(Vector3::from(h.optical_centre_in_marker_m)),
        UnitQuaternion::from_euler_angles(rx, ry, rz),
    )
}

/// Where the headset's world frame starts, drawn from the seed: anywhere within 2 m of the mocap
/// origin, turned any way about the vertical, tilted a little (the headset levels itself with
/// gravity).
pub fn initial_t_ho(rng: &mut Rng) -> Pose {
    let mut u = |lo: f64, hi: f64| rng.random_range(lo..hi);
    Pose::from_parts(
        Translation3::new(u(-2.0, 2.0), u(-0.5, 0.5), u(-2.0, 2.0)),
        UnitQuaternion::from_euler_angles(u(-0.02, 0.02), u(-3.1, 3.1), u(-0.02, 0.02)),
    )
}

fn noisy(rng: &mut Rng, pose: &Pose, sigma_t: f64, sigma_r: f64) -> Pose {
    let mut g = || -> f64 { rng.sample(StandardNormal) };
    let dt = Vector3::new(g(), g(), g()) * sigma_t;
    let dr = Vector3::new(g(), g(), g()) * sigma_r;
    Pose::from_parts(
        Translation3::from(pose.translation.vector + dt),
        UnitQuaternion::from_scaled_axis(dr) * pose.rotation,
    )
}

/// The headset's own tracking, sample by sample: its drifting, jumping world frame and the
/// noisy reports of its optical centre in it, on its own clock and at its own rate.
pub struct HeadsetModel {
    /// The true world frame of the headset in the mocap frame, now.
    pub t_ho: Pose,
    /// The hidden optical-centre-to-marker offset.
    pub t_ro: Pose,
    rng: Rng,
    next: u64,
    dt: f64,
    /// Headset clock minus simulation time.
    pub clock: f64,
    jump_probability: f64,
    forced_jump: Option<f64>,
    cfg: holospray::config::HeadsetConfig,
}

/// One report of the headset.
#[derive(Debug, Clone, Copy)]
pub struct HeadsetReport {
    /// Simulation time of the report.
    pub tau: f64,
    /// `P_h` on the headset's clock, with its noise.
    pub sample: Stamped,
    /// The true `T_ho` at that moment.
    pub t_ho: Pose,
}

impl HeadsetModel {
    /// A headset as `config` describes it; its world frame starts where `rng` puts it.
    pub fn new(config: &Config, mut rng: Rng) -> Self {
        let h = &config.headset;
        let t_ho = initial_t_ho(&mut rng);
        Self {
            t_ho,
            t_ro: configured_t_ro(config),
            rng,
            next: 0,
            dt: 1.0 / h.rate_hz,
            clock: config.mocap.clock_offset_s + h.clock_offset_s,
            jump_probability: (h.jumps_per_minute / 60.0 / h.rate_hz).clamp(0.0, 1.0),
            forced_jump: None,
            cfg: h.clone(),
        }
    }

    /// Forces one relocalisation at simulation time `tau` (for tests and demonstrations).
    pub fn force_jump_at(&mut self, tau: f64) {
        self.forced_jump = Some(tau);
    }

    /// The reports due up to simulation time `tau`, for a head whose optical centre is at
    /// `head(t)` in the mocap frame.
    pub fn advance(&mut self, tau: f64, head: impl Fn(f64) -> Pose) -> Vec<HeadsetReport> {
        let mut out = Vec::new();
        loop {
            let t = self.next as f64 * self.dt;
            if t > tau + 1e-12 {
                break;
            }
            if self.next > 0 {
                let s = self.dt.sqrt();
                let (dp, dr) = (self.cfg.drift_position_m * s, self.cfg.drift_rotation_rad * s);
                let mut g = || -> f64 { self.rng.sample(StandardNormal) };
                let step = Pose::from_parts(
                    Translation3::from(Vector3::new(g(), g(), g()) * dp),
                    UnitQuaternion::from_scaled_axis(Vector3::new(g(), g(), g()) * dr),
                );
                self.t_ho *= step;
            }
            let forced = self.forced_jump.is_some_and(|j| t >= j);
            if forced || self.rng.random_bool(self.jump_probability) {
                if forced {
                    self.forced_jump = None;
                }
                let dir = random_unit(&mut self.rng);
                let axis = random_unit(&mut self.rng);
                self.t_ho *= Pose::from_parts(
                    Translation3::from(dir * self.cfg.jump_m),
                    UnitQuaternion::from_scaled_axis(axis * self.cfg.jump_rad),
                );
            }
            let p_h = self.t_ho.inverse() * head(t);
            let (sp, sr) = (self.cfg.position_noise_m, self.cfg.rotation_noise_rad);
            let pose = noisy(&mut self.rng, &p_h, sp, sr);
            // On the headset's nanosecond clock.
            let t_ns = (self.clock * 1e9).round() as i64
                + (self.next as f64 * self.dt * 1e9).round() as i64;
            let stamp = holospray::components::seconds_from_ns(t_ns);
            out.push(HeadsetReport { tau: t, sample: Stamped { t: stamp, pose }, t_ho: self.t_ho });
            self.next += 1;
        }
        out
    }
}

/// Simulates `duration` seconds of `walk`: the mocap stream of the headset marker (rate, noise
/// and clock of `config.mocap`) and the headset's own stream (`config.headset`), with `T_ho`
/// drifting and jumping as configured. `jump_at` forces one relocalisation at that time.
pub fn simulate(
    config: &Config,
    rng: &mut Rng,
    walk: Walk,
    duration: f64,
    jump_at: Option<f64>,
) -> Streams {
    let m = &config.mocap;
    // The headset's own generator, seeded from the caller's (independent of the mocap noise).
    let mut model =
        HeadsetModel::new(config, <Rng as rand::SeedableRng>::seed_from_u64(rng.random()));
    if let Some(j) = jump_at {
        model.force_jump_at(j);
    }
    let t_ro = model.t_ro;
    let mocap: Vec<Stamped> = (0..(duration * m.rate_hz) as usize)
        .map(|i| {
            let tau = i as f64 / m.rate_hz;
            let p_r = head_pose(walk, tau) * t_ro.inverse();
            Stamped {
                t: tau + m.clock_offset_s,
                pose: noisy(rng, &p_r, m.position_noise_m as f64, m.rotation_noise_rad as f64),
            }
        })
        .collect();
    let reports = model.advance(duration - 1e-9, |t| head_pose(walk, t));
    let truth = HeadsetTruth { t_ro, t_ho: reports.iter().map(|r| (r.tau, r.t_ho)).collect() };
    Streams {
        headset: reports.iter().map(|r| r.sample).collect(),
        mocap,
        truth,
        clock_offset_s: m.clock_offset_s - model.clock,
    }
}

fn random_unit(rng: &mut Rng) -> Vector3<f64> {
    loop {
        let v = Vector3::new(
            rng.random_range(-1.0..1.0),
            rng.random_range(-1.0..1.0),
            rng.random_range(-1.0..1.0),
        );
        let n = v.norm();
        if n > 0.1 && n <= 1.0 {
            return v / n;
        }
    }
}

/// Error of a registered hologram: how far a hologram placed with the estimate `t_ho_est` is
/// from where it should be, when the headset's true world frame is `t_ho_true`. A hologram meant
/// to be at mocap point p is drawn at `T_est⁻¹·p` in the headset frame, which is truly at
/// `T_true·T_est⁻¹·p`. Mean distance over the working volume (a 2 m × 1 m × 2 m box around the
/// arena centre, 0.8–1.8 m high), mm; and the rotation of `T_true·T_est⁻¹`, mrad.
pub fn hologram_error(t_ho_est: &Pose, t_ho_true: &Pose) -> (f64, f64) {
    holospray_calibration::predict::Volume::ROOM.error(t_ho_est, t_ho_true)
}
