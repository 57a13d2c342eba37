//! Driving the robot from a desk (the mirror's mouse and keyboard): plain Rust, no Bevy types.
//! Everything is in the mannequin's own frame, like the simulated participant.
//!
//! The person at the desk points at the mannequin; the nozzle goes to the stand-off along the
//! surface normal there, tilted by the tilt angles, and sprays while the trigger is held. A real
//! hand cannot jump: the tool moves toward where it is asked to be at no more than
//! [`DeskHand::max_speed`] and turns at no more than [`DeskHand::max_turn`], so a cursor that
//! leaps across the mannequin makes a fast sweep, not a teleport (which the mocap filters, the
//! assistance's prediction and the spray would all see as impossible).

use crate::participant::{Action, surface_point};
use holospray::domain::surface::Surface;
use parry3d::math::Vector;

/// Where the person points: a point on the surface and the outward normal there.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Aim {
    pub point: Vector,
    pub normal: Vector,
}

/// What the desk asks of the robot.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DeskCommand {
    /// `None`: hold the tool where it is.
    pub aim: Option<Aim>,
    /// Nozzle to surface along the spray axis, metres.
    pub standoff_m: f32,
    /// The spray axis tilted off the normal: about the surface's horizontal tangent (pitch,
    /// positive tips the nozzle up) and about its vertical tangent (yaw), radians.
    pub tilt: [f32; 2],
    /// The trigger button.
    pub trigger: bool,
}

impl Default for DeskCommand {
    fn default() -> Self {
        Self { aim: None, standoff_m: 0.15, tilt: [0.0, 0.0], trigger: false }
    }
}

/// The stand-offs the desk accepts, metres.
pub const STANDOFF_RANGE: [f32; 2] = [0.05, 0.35];
/// The largest tilt the desk accepts, radians (60°).
pub const MAX_TILT: f32 = std::f32::consts::FRAC_PI_3;

impl DeskCommand {
    /// The command with its stand-off and tilts in their ranges (and finite).
    pub fn clamped(mut self) -> Self {
        let finite = |x: f32, default: f32| if x.is_finite() { x } else { default };
        self.standoff_m = finite(self.standoff_m, 0.15).clamp(STANDOFF_RANGE[0], STANDOFF_RANGE[1]);
        self.tilt = self.tilt.map(|a| finite(a, 0.0).clamp(-MAX_TILT, MAX_TILT));
        if let Some(a) = self.aim
            && !(a.point.is_finite() && a.normal.is_finite() && a.normal.length() > 1e-6)
        {
            self.aim = None;
        }
        self
    }

    /// Where the nozzle should be and the unit direction it should spray along, for an aim.
    pub fn goal(&self, aim: &Aim) -> (Vector, Vector) {
        let c = self.clamped();
        let n = aim.normal.normalize_or(Vector::Z);
        let (u, v) = tangents(n);
        // Pitch turns the axis about the horizontal tangent, yaw about the vertical one.
        let back = rotate(rotate(n, u, -c.tilt[0]), v, c.tilt[1]);
        (aim.point + back * c.standoff_m, -back)
    }
}

/// Two unit tangents at a surface with normal `n`: `u` horizontal (perpendicular to the
/// mannequin's up, +Y), `v = n × u` (up the surface). On a surface facing straight up or down
/// `u` is +X.
pub fn tangents(n: Vector) -> (Vector, Vector) {
    let up = Vector::Y;
    let u = up.cross(n);
    let u = if u.length() < 1e-3 { Vector::X } else { u.normalize() };
    (u, n.cross(u).normalize_or(Vector::Y))
}

/// `x` turned by `angle` about unit `axis` (Rodrigues).
fn rotate(x: Vector, axis: Vector, angle: f32) -> Vector {
    let (s, c) = angle.sin_cos();
    x * c + axis.cross(x) * s + axis * axis.dot(x) * (1.0 - c)
}

/// Where a ray (mannequin frame, unit direction) first meets the surface, with the smooth
/// outward normal there (the same normal the simulated participant follows).
pub fn aim_at(surface: &Surface, origin: Vector, dir: Vector) -> Option<Aim> {
    if !(origin.is_finite() && dir.is_finite()) {
        return None;
    }
    let dir = dir.try_normalize()?;
    let hit = surface.cast(origin, dir, 100.0)?;
    let atlas = &surface.atlas;
    let p = [hit.uv[0] * atlas.width as f32, hit.uv[1] * atlas.height as f32];
    let (_, normal) = surface_point(p, atlas);
    // A ray that meets the inside of a face (through a gap) faces its back: point the normal at
    // the viewer, so the tool stays on the side the person sees.
    let normal = if normal.dot(dir) > 0.0 { -normal } else { normal };
    Some(Aim { point: origin + dir * hit.distance, normal })
}

/// The tool in the desk's hand.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DeskHand {
    pub nozzle: Vector,
    pub forward: Vector,
    /// Metres per second.
    pub max_speed: f32,
    /// Radians per second.
    pub max_turn: f32,
}

impl DeskHand {
    /// A hand holding the tool at `nozzle`, spraying along `forward`; 0.5 m/s and 180°/s at
    /// most (a brisk sweep by a person).
    pub fn new(nozzle: Vector, forward: Vector) -> Self {
        Self {
            nozzle,
            forward: forward.normalize_or(-Vector::Z),
            max_speed: 0.5,
            max_turn: std::f32::consts::PI,
        }
    }

    /// One step of `dt` seconds toward the command's goal (held without an aim).
    pub fn step(&mut self, command: &DeskCommand, dt: f32) -> Action {
        let c = command.clamped();
        if let Some(aim) = c.aim {
            let (goal, forward) = c.goal(&aim);
            let d = goal - self.nozzle;
            let reach = self.max_speed * dt.max(0.0);
            self.nozzle =
                if d.length() <= reach { goal } else { self.nozzle + d.normalize() * reach };
            let angle = self.forward.angle_between(forward);
            let turn = self.max_turn * dt.max(0.0);
            self.forward = if angle <= turn || angle < 1e-6 {
                forward
            } else {
                let axis = self.forward.cross(forward);
                let axis =
                    if axis.length() < 1e-6 { tangents(self.forward).0 } else { axis.normalize() };
                rotate(self.forward, axis, turn).normalize()
            };
        }
        Action { nozzle: self.nozzle, forward: self.forward, trigger: c.trigger, done: false }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use holospray::domain::mesh::builtin_mannequin;

    fn close(a: Vector, b: Vector, tol: f32) -> bool {
        (a - b).length() <= tol
    }

    #[test]
    fn the_goal_keeps_the_standoff_along_the_normal() {
        let aim = Aim { point: Vector::new(0.1, 0.2, 0.3), normal: Vector::new(0.0, 0.0, 2.0) };
        let c = DeskCommand { aim: Some(aim), standoff_m: 0.12, ..Default::default() };
        let (p, f) = c.goal(&aim);
        assert!(close(p, Vector::new(0.1, 0.2, 0.42), 1e-6), "{p:?}");
        assert!(close(f, -Vector::Z, 1e-6), "{f:?}");
    }

    #[test]
    fn a_tilt_turns_the_axis_about_the_aim_point() {
        let aim = Aim { point: Vector::ZERO, normal: Vector::Z };
        let c = DeskCommand {
            aim: Some(aim),
            standoff_m: 0.2,
            tilt: [30f32.to_radians(), 0.0],
            ..Default::default()
        };
        let (p, f) = c.goal(&aim);
        // Still 0.2 m from the aim point, on the spray axis, 30° off the normal.
        assert!((p.length() - 0.2).abs() < 1e-6);
        assert!(close(p + f * 0.2, Vector::ZERO, 1e-6));
        assert!((f.angle_between(-Vector::Z) - 30f32.to_radians()).abs() < 1e-5);
        // Pitch up: the nozzle rises above the aim point and sprays downward.
        assert!(f.y < 0.0, "pitching up sprays down onto the point: {f:?}");
        let yawed = DeskCommand { tilt: [0.0, 0.5], ..c };
        let (p2, f2) = yawed.goal(&aim);
        assert!(p2.y.abs() < 1e-6 && f2.y.abs() < 1e-6, "yaw stays horizontal: {p2:?} {f2:?}");
    }

    #[test]
    fn commands_out_of_range_are_clamped_and_non_finite_ones_dropped() {
        let c = DeskCommand {
            aim: Some(Aim { point: Vector::new(f32::NAN, 0.0, 0.0), normal: Vector::Z }),
            standoff_m: 9.0,
            tilt: [f32::INFINITY, -7.0],
            trigger: true,
        }
        .clamped();
        assert_eq!(c.aim, None);
        assert_eq!(c.standoff_m, STANDOFF_RANGE[1]);
        assert_eq!(c.tilt, [0.0, -MAX_TILT]);
    }

    #[test]
    fn the_hand_moves_no_faster_than_its_limits() {
        let mut hand = DeskHand::new(Vector::new(0.0, 0.0, 1.0), -Vector::Z);
        let aim = Aim { point: Vector::new(1.0, 0.0, 0.0), normal: Vector::X };
        let c = DeskCommand { aim: Some(aim), standoff_m: 0.1, ..Default::default() };
        let dt = 0.004;
        let mut last = hand.nozzle;
        let mut steps = 0;
        loop {
            let a = hand.step(&c, dt);
            assert!((a.nozzle - last).length() <= hand.max_speed * dt + 1e-6);
            last = a.nozzle;
            steps += 1;
            if close(a.nozzle, Vector::new(1.1, 0.0, 0.0), 1e-6)
                && close(a.forward, -Vector::X, 1e-5)
            {
                break;
            }
            assert!(steps < 10_000, "never arrived: {a:?}");
        }
        // The straight line from (0, 0, 1) to (1.1, 0, 0) is 1.487 m, at 0.5 m/s.
        let expected = ((1.1f32 * 1.1 + 1.0).sqrt() / (0.5 * dt)).ceil() as i32;
        assert!((steps - expected).abs() <= 1, "{steps} steps, expected {expected}");
        // Without an aim the hand holds still.
        let held = hand.step(&DeskCommand::default(), dt);
        assert_eq!(held.nozzle, hand.nozzle);
        assert!(!held.trigger);
    }

    #[test]
    fn a_ray_at_the_mannequin_aims_at_its_surface() {
        let surface = Surface::new(builtin_mannequin(), 64).unwrap();
        // From 1 m in front of the chest, straight back at it (off the column of vertices at
        // x = 0, which a ray along an edge can slip between).
        let aim = aim_at(&surface, Vector::new(0.013, 0.3, 1.0), -Vector::Z).expect("a hit");
        assert!(aim.point.z > 0.0 && aim.point.z < 0.5, "{aim:?}");
        assert!((aim.point.x, aim.point.y) == (0.013, 0.3));
        assert!(aim.normal.z > 0.7, "the chest faces the ray: {aim:?}");
        assert!((aim.normal.length() - 1.0).abs() < 1e-4);
        assert_eq!(aim_at(&surface, Vector::new(0.013, 0.3, 1.0), Vector::Z), None, "facing away");
        assert_eq!(aim_at(&surface, Vector::new(0.013, 0.3, 1.0), Vector::ZERO), None);
    }
}
