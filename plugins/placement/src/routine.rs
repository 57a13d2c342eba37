//! The check as a sequence, pure logic: show a target, wait for the object to be placed and the
//! placement confirmed, record it, show the next. The plugin that runs it in a trial feeds it
//! the object's pose each step and forwards the person's confirmations.

use crate::Pose;
use crate::error::{PlacementError, placement_error};
use crate::hold::{Hold, Stillness};
use nalgebra::UnitQuaternion;
use serde::Serialize;

/// The calibration in force when a placement was made.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct CalibrationInForce {
    /// Pairs its solve used.
    pub pairs: usize,
    pub residual_mm: f64,
    pub residual_mrad: f64,
    /// Seconds since it was solved.
    pub age_s: f64,
}

/// How a placement was confirmed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Confirmation {
    /// Held still for [`Stillness::seconds`].
    Hold,
    /// The robot's trigger, or a key or button in the mirror.
    Button,
}

/// One recorded placement.
#[derive(Debug, Clone, PartialEq)]
pub struct Placement {
    /// From 1.
    pub target: usize,
    /// The intended pose, mocap frame.
    pub intended: Pose,
    /// Where the object was when confirmed, mocap frame.
    pub placed: Pose,
    pub error: PlacementError,
    pub calibration: Option<CalibrationInForce>,
    /// From the target's showing to the confirmation, seconds.
    pub seconds: f64,
    pub confirmed_by: Confirmation,
}

/// What a step of the routine came to.
#[derive(Debug, Clone, PartialEq)]
pub enum Event {
    /// Nothing to report.
    None,
    /// A placement was recorded; the next target (if any) is shown.
    Recorded(Box<Placement>),
    /// A confirmation that could not be taken, with why; nothing was recorded.
    Refused(String),
}

/// How far the object must leave the place of the last placement, mm (or be out of view),
/// before a hold at the next target counts: a person who has not yet picked it up, left still
/// where the last target was, is not taken to have placed it at the new one.
pub const PICK_UP_MM: f64 = 10.0;

/// The check's sequence of targets and what has been placed.
#[derive(Debug, Clone)]
pub struct Routine {
    targets: Vec<Pose>,
    symmetries: Vec<UnitQuaternion<f64>>,
    hold: Hold,
    /// The target shown now (index), and since when.
    current: Option<(usize, f64)>,
    /// Where the last placement left the object, until it has been picked up from there.
    left_at: Option<Pose>,
    pub placements: Vec<Placement>,
}

impl Routine {
    /// A routine over `targets`, for an object with `symmetries`, confirmed by holding it as
    /// still as `still` says (or by a button). Nothing is shown until [`Routine::start`].
    #[must_use]
    pub fn new(targets: Vec<Pose>, symmetries: Vec<UnitQuaternion<f64>>, still: Stillness) -> Self {
        Self {
            targets,
            symmetries,
            hold: Hold::new(still),
            current: None,
            left_at: None,
            placements: Vec::new(),
        }
    }

    /// Shows the first target not yet placed, at time `t`.
    pub fn start(&mut self, t: f64) {
        let next = self.placements.len();
        self.current = (next < self.targets.len()).then_some((next, t));
        self.hold.reset();
    }

    /// The target shown now: its number from 1 and its pose.
    #[must_use]
    pub fn shown(&self) -> Option<(usize, Pose)> {
        self.current.map(|(i, _)| (i + 1, self.targets[i]))
    }

    /// How many targets there are.
    #[must_use]
    pub fn len(&self) -> usize {
        self.targets.len()
    }

    /// Whether the routine has no targets.
    #[must_use]
    pub fn is_empty(&self) -> bool {
        self.targets.is_empty()
    }

    /// One step at time `t`: the object's pose (`None` while its body is stale: the hold starts
    /// again once it is tracked), whether a button confirmed, and the calibration in force.
    pub fn step(
        &mut self,
        t: f64,
        object: Option<&Pose>,
        button: bool,
        calibration: Option<CalibrationInForce>,
    ) -> Event {
        let Some((index, since)) = self.current else {
            return if button {
                Event::Refused("no target is shown: start the check first".into())
            } else {
                Event::None
            };
        };
        let Some(pose) = object else {
            // Out of view: picked up.
            self.left_at = None;
            self.hold.reset();
            return if button {
                Event::Refused(
                    "the object is not tracked (its body is stale): nothing recorded; bring it \
                     back into the motion capture's view and confirm again"
                        .into(),
                )
            } else {
                Event::None
            };
        };
        if let Some(left) = self.left_at {
            let moved_mm = (pose.translation.vector - left.translation.vector).norm() * 1e3;
            if moved_mm < PICK_UP_MM && !button {
                self.hold.reset();
                return Event::None;
            }
            self.left_at = None;
        }
        let (placed, by) = match (button, self.hold.observe(t, pose)) {
            (true, _) => (*pose, Confirmation::Button),
            (false, Some(held)) => (held, Confirmation::Hold),
            (false, None) => return Event::None,
        };
        let intended = self.targets[index];
        let placement = Placement {
            target: index + 1,
            intended,
            placed,
            error: placement_error(&intended, &placed, &self.symmetries),
            calibration,
            seconds: t - since,
            confirmed_by: by,
        };
        self.placements.push(placement.clone());
        self.left_at = Some(placed);
        self.start(t);
        Event::Recorded(Box::new(placement))
    }

    /// Whether every target is placed.
    #[must_use]
    pub fn done(&self) -> bool {
        self.placements.len() == self.targets.len()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Translation3, Vector3};

    fn routine() -> Routine {
        let targets = vec![Pose::translation(0.4, 0.775, 0.0), Pose::translation(0.6, 0.775, 0.1)];
        let cube = crate::symmetry::Shape::Box { size: [0.05; 3] }.symmetries();
        Routine::new(targets, cube, Stillness::default())
    }

    #[test]
    fn a_held_object_is_recorded_with_its_offset_and_the_next_target_shown() {
        let mut r = routine();
        assert_eq!(
            r.step(0.0, None, true, None),
            Event::Refused("no target is shown: start the check first".into())
        );
        assert!(r.placements.is_empty(), "a confirm with no target records nothing");
        r.start(1.0);
        // Put 7 mm off the first target and turned 15 mrad, then held still.
        let (_, first) = r.shown().unwrap();
        let placed = Pose::from_parts(
            Translation3::from(first.translation.vector + Vector3::new(0.007, 0.0, 0.0)),
            UnitQuaternion::from_axis_angle(&Vector3::y_axis(), 0.015) * first.rotation,
        );
        let mut recorded = None;
        for i in 0..400 {
            let t = 1.0 + i as f64 / 100.0;
            if let Event::Recorded(p) = r.step(t, Some(&placed), false, None) {
                recorded = Some(*p);
                break;
            }
        }
        let p = recorded.expect("held still: recorded");
        assert_eq!((p.target, p.confirmed_by), (1, Confirmation::Hold));
        assert!(
            (p.error.position_mm - 7.0).abs() < 1e-9 && (p.error.angle_mrad - 15.0).abs() < 1e-9
        );
        assert!((p.seconds - 1.5).abs() < 0.011, "{}", p.seconds);
        assert_eq!(r.shown().map(|s| s.0), Some(2), "the next target");
        // Left where it was placed, the object places nothing at the next target, however
        // long it stays; moved 5 mm it is still not picked up.
        let nudged = Pose::from_parts(
            Translation3::from(placed.translation.vector + Vector3::new(0.0, 0.005, 0.0)),
            placed.rotation,
        );
        for i in 0..230 {
            let t = 2.6 + i as f64 / 100.0;
            let at = if i < 115 { &placed } else { &nudged };
            assert_eq!(r.step(t, Some(at), false, None), Event::None, "at {t}");
        }
        // A stale body: a confirm is refused and nothing recorded; the routine goes on.
        match r.step(5.0, None, true, None) {
            Event::Refused(why) => assert!(why.contains("not tracked"), "{why}"),
            e => panic!("{e:?}"),
        }
        assert_eq!(r.placements.len(), 1);
        let (_, second) = r.shown().unwrap();
        assert!(matches!(r.step(5.1, Some(&second), true, None), Event::Recorded(_)));
        assert!(r.done() && r.shown().is_none());
        assert_eq!(r.placements[1].confirmed_by, Confirmation::Button);
    }
}
