//! Time series gathered over a short while and sent as columns (`send_columns`): one Arrow
//! chunk per entity per batch instead of one per row, which is what keeps the logger cheap in
//! the frame loop.

use rerun::{RecordingStream, RecordingStreamError, TimeColumn};
use std::collections::BTreeMap;

#[derive(Default)]
struct Index {
    frames: Vec<i64>,
    seconds: Vec<f64>,
}

impl Index {
    fn push(&mut self, frame: u64, t: f64) {
        self.frames.push(frame as i64);
        self.seconds.push(t);
    }

    fn take(&mut self) -> [TimeColumn; 2] {
        [
            TimeColumn::new_sequence("frame", std::mem::take(&mut self.frames)),
            TimeColumn::new_duration_secs("sim_time", std::mem::take(&mut self.seconds)),
        ]
    }

    fn is_empty(&self) -> bool {
        self.frames.is_empty()
    }

    fn reserved_like(&self) -> Self {
        let n = self.frames.len();
        Self { frames: Vec::with_capacity(n), seconds: Vec::with_capacity(n) }
    }
}

#[derive(Default)]
struct Poses {
    index: Index,
    translations: Vec<[f32; 3]>,
    rotations: Vec<rerun::Quaternion>,
}

#[derive(Default)]
struct Series {
    index: Index,
    values: Vec<f64>,
}

#[derive(Default)]
struct Points {
    index: Index,
    lengths: Vec<usize>,
    positions: Vec<[f32; 3]>,
}

/// The rows gathered since the last [`Batch::send`], per entity.
#[derive(Default)]
pub struct Batch {
    poses: BTreeMap<&'static str, Poses>,
    series: BTreeMap<&'static str, Series>,
    points: BTreeMap<&'static str, Points>,
    rows: usize,
}

impl Batch {
    /// A pose (translation, rotation quaternion x, y, z, w) of `entity` at `frame`, `t`.
    pub fn pose(
        &mut self,
        entity: &'static str,
        frame: u64,
        t: f64,
        translation: [f32; 3],
        xyzw: [f32; 4],
    ) {
        let p = self.poses.entry(entity).or_default();
        p.index.push(frame, t);
        p.translations.push(translation);
        p.rotations.push(rerun::Quaternion::from_xyzw(xyzw));
        self.rows += 1;
    }

    /// A scalar of `entity`.
    pub fn scalar(&mut self, entity: &'static str, frame: u64, t: f64, value: f64) {
        let s = self.series.entry(entity).or_default();
        s.index.push(frame, t);
        s.values.push(value);
        self.rows += 1;
    }

    /// A point cloud of `entity` (one row, any number of points).
    pub fn points(
        &mut self,
        entity: &'static str,
        frame: u64,
        t: f64,
        points: impl IntoIterator<Item = [f32; 3]>,
    ) {
        let p = self.points.entry(entity).or_default();
        p.index.push(frame, t);
        let before = p.positions.len();
        p.positions.extend(points);
        p.lengths.push(p.positions.len() - before);
        self.rows += 1;
    }

    /// Rows waiting.
    pub fn rows(&self) -> usize {
        self.rows
    }

    /// Takes the rows gathered so far and leaves an empty batch with room for as many of each
    /// entity's, so that the next batch's columns do not grow (and copy) step by step.
    pub fn take_reserved(&mut self) -> Batch {
        let poses = self.poses.iter().map(|(k, p)| {
            let n = p.translations.len();
            (
                *k,
                Poses {
                    index: p.index.reserved_like(),
                    translations: Vec::with_capacity(n),
                    rotations: Vec::with_capacity(n),
                },
            )
        });
        let series = self.series.iter().map(|(k, s)| {
            (
                *k,
                Series {
                    index: s.index.reserved_like(),
                    values: Vec::with_capacity(s.values.len()),
                },
            )
        });
        let points = self.points.iter().map(|(k, p)| {
            (
                *k,
                Points {
                    index: p.index.reserved_like(),
                    lengths: Vec::with_capacity(p.lengths.len()),
                    // A little more: the number of particles in flight varies.
                    positions: Vec::with_capacity(p.positions.len() + p.positions.len() / 4),
                },
            )
        });
        let next = Batch {
            poses: poses.collect(),
            series: series.collect(),
            points: points.collect(),
            rows: 0,
        };
        std::mem::replace(self, next)
    }

    /// Sends every entity's rows as columns and empties the batch.
    pub fn send(&mut self, rec: &RecordingStream) -> Result<(), RecordingStreamError> {
        for (entity, p) in &mut self.poses {
            if p.index.is_empty() {
                continue;
            }
            let columns = rerun::Transform3D::update_fields()
                .with_many_translation(std::mem::take(&mut p.translations))
                .with_many_quaternion(std::mem::take(&mut p.rotations))
                .columns_of_unit_batches()?;
            rec.send_columns(*entity, p.index.take(), columns)?;
        }
        for (entity, s) in &mut self.series {
            if s.index.is_empty() {
                continue;
            }
            let columns =
                rerun::Scalars::new(std::mem::take(&mut s.values)).columns_of_unit_batches()?;
            rec.send_columns(*entity, s.index.take(), columns)?;
        }
        for (entity, p) in &mut self.points {
            if p.index.is_empty() {
                continue;
            }
            let lengths = std::mem::take(&mut p.lengths);
            let columns = rerun::Points3D::update_fields()
                .with_positions(std::mem::take(&mut p.positions))
                .columns(lengths)?;
            rec.send_columns(*entity, p.index.take(), columns)?;
        }
        self.rows = 0;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_reserved_batch_is_empty_with_room_for_the_last_ones_rows() {
        let mut b = Batch::default();
        for step in 0..100u64 {
            b.pose("world/robot", step, step as f64 / 120.0, [0.0; 3], [0.0, 0.0, 0.0, 1.0]);
            b.scalar("plots/score", step, 0.0, 0.5);
            b.points("world/particles", step, 0.0, (0..7).map(|i| [i as f32; 3]));
        }
        let taken = b.take_reserved();
        assert_eq!(taken.rows(), 300);
        assert_eq!(taken.points["world/particles"].positions.len(), 700);
        assert_eq!(b.rows(), 0);
        let p = &b.poses["world/robot"];
        assert!(p.index.is_empty() && p.translations.is_empty());
        assert!(p.translations.capacity() >= 100 && p.index.frames.capacity() >= 100);
        assert!(b.series["plots/score"].values.capacity() >= 100);
        let pts = &b.points["world/particles"];
        assert!(pts.positions.is_empty() && pts.positions.capacity() >= 700);
        assert!(pts.lengths.capacity() >= 100);
    }
}
