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
use nalgebra::{Point3, Translation3, UnitQuaternion, Vector3};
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
    let (m, h) = (&config.mocap, &config.headset);
    let t_ro = configured_t_ro(config);
    let mut t_ho = initial_t_ho(rng);
    let mocap_clock = m.clock_offset_s;
    let headset_clock = m.clock_offset_s + h.clock_offset_s;
    let mocap: Vec<Stamped> = (0..(duration * m.rate_hz) as usize)
        .map(|i| {
            let tau = i as f64 / m.rate_hz;
            let p_r = head_pose(walk, tau) * t_ro.inverse();
            Stamped {
                t: tau + mocap_clock,
                pose: noisy(rng, &p_r, m.position_noise_m as f64, m.rotation_noise_rad as f64),
            }
        })
        .collect();
    let dt = 1.0 / h.rate_hz;
    let jump_probability = h.jumps_per_minute / 60.0 * dt;
    let mut forced = jump_at;
    let mut headset = Vec::new();
    let mut truth = Vec::new();
    for i in 0..(duration * h.rate_hz) as usize {
        let tau = i as f64 * dt;
        // Drift: a step of the random walk, in the headset world frame.
        if i > 0 {
            let mut g = || -> f64 { rng.sample(StandardNormal) };
            let s = dt.sqrt();
            let step = Pose::from_parts(
                Translation3::from(Vector3::new(g(), g(), g()) * (h.drift_position_m * s)),
                UnitQuaternion::from_scaled_axis(
                    Vector3::new(g(), g(), g()) * (h.drift_rotation_rad * s),
                ),
            );
            t_ho *= step;
        }
        let forced_now = forced.is_some_and(|t| tau >= t);
        if forced_now || rng.random_bool(jump_probability.clamp(0.0, 1.0)) {
            if forced_now {
                forced = None;
            }
            let dir = random_unit(rng);
            let axis = random_unit(rng);
            t_ho *= Pose::from_parts(
                Translation3::from(dir * h.jump_m),
                UnitQuaternion::from_scaled_axis(axis * h.jump_rad),
            );
        }
        truth.push((tau, t_ho));
        let p_h = t_ho.inverse() * head_pose(walk, tau);
        headset.push(Stamped {
            t: tau + headset_clock,
            pose: noisy(rng, &p_h, h.position_noise_m, h.rotation_noise_rad),
        });
    }
    Streams {
        headset,
        mocap,
        truth: HeadsetTruth { t_ro, t_ho: truth },
        clock_offset_s: mocap_clock - headset_clock,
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
    let d = t_ho_true * t_ho_est.inverse();
    let mut sum = 0.0;
    let mut n = 0;
    for i in 0..5 {
        for j in 0..3 {
            for k in 0..5 {
                let p =
                    Point3::new(-1.0 + 0.5 * i as f64, 0.8 + 0.5 * j as f64, -1.0 + 0.5 * k as f64);
                sum += (d * p - p).norm();
                n += 1;
            }
        }
    }
    (1000.0 * sum / n as f64, 1000.0 * d.rotation.angle())
}
