//! How long a real-time run's frames took, in constant memory: a histogram of 0.1 ms bins up
//! to 100 ms (longer frames in the last bin, the longest kept exactly), for `holospray live`'s
//! `frame_times.json` and the soak test that reads it.

use serde::Serialize;

/// Bin width, seconds.
const BIN_S: f64 = 1e-4;
/// Bins: 0 … 100 ms; the last holds everything longer.
const BINS: usize = 1000;

/// Frame durations of a run stepped at `step_s`.
#[derive(Debug, Clone)]
pub struct FrameTimes {
    step_s: f64,
    bins: Vec<u64>,
    frames: u64,
    over_3x: u64,
    max_s: f64,
    /// The most the run fell behind its schedule, seconds.
    behind_max_s: f64,
}

/// The summary written to `frame_times.json`.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct FrameTimesSummary {
    pub step_s: f64,
    pub frames: u64,
    /// Frames that took longer than three steps, and their share of all frames.
    pub over_3x_step: u64,
    pub fraction_over_3x_step: f64,
    pub p50_ms: f64,
    pub p99_ms: f64,
    pub p999_ms: f64,
    pub max_ms: f64,
    pub behind_max_ms: f64,
}

impl FrameTimes {
    #[must_use]
    pub fn new(step_s: f64) -> Self {
        Self { step_s, bins: vec![0; BINS], frames: 0, over_3x: 0, max_s: 0.0, behind_max_s: 0.0 }
    }

    /// One frame of `took_s`, started `behind_s` after its scheduled time.
    pub fn add(&mut self, took_s: f64, behind_s: f64) {
        let bin = ((took_s.max(0.0) / BIN_S) as usize).min(BINS - 1);
        self.bins[bin] += 1;
        self.frames += 1;
        self.over_3x += u64::from(took_s > 3.0 * self.step_s);
        self.max_s = self.max_s.max(took_s);
        self.behind_max_s = self.behind_max_s.max(behind_s);
    }

    /// The `q` quantile (0…1), seconds, to the bin's upper edge (at most the longest frame).
    ///
    /// ```
    /// let mut f = holospray::domain::frame_times::FrameTimes::new(1.0 / 120.0);
    /// for k in 0..100 {
    ///     f.add(if k < 99 { 0.002 } else { 0.050 }, 0.0);
    /// }
    /// assert!((f.quantile(0.5) - 0.0021).abs() < 1e-9);
    /// assert!((f.quantile(1.0) - 0.050).abs() < 1e-9);
    /// assert_eq!(f.summary().over_3x_step, 1);
    /// ```
    #[must_use]
    pub fn quantile(&self, q: f64) -> f64 {
        if self.frames == 0 {
            return 0.0;
        }
        let rank = ((q.clamp(0.0, 1.0) * self.frames as f64).ceil() as u64).max(1);
        let mut seen = 0;
        for (k, n) in self.bins.iter().enumerate() {
            seen += n;
            if seen >= rank {
                return ((k + 1) as f64 * BIN_S).min(self.max_s);
            }
        }
        self.max_s
    }

    #[must_use]
    pub fn summary(&self) -> FrameTimesSummary {
        let ms = |s: f64| (s * 1e6).round() / 1e3;
        FrameTimesSummary {
            step_s: self.step_s,
            frames: self.frames,
            over_3x_step: self.over_3x,
            fraction_over_3x_step: if self.frames == 0 {
                0.0
            } else {
                self.over_3x as f64 / self.frames as f64
            },
            p50_ms: ms(self.quantile(0.5)),
            p99_ms: ms(self.quantile(0.99)),
            p999_ms: ms(self.quantile(0.999)),
            max_ms: ms(self.max_s),
            behind_max_ms: ms(self.behind_max_s),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quantiles_come_from_the_bins_and_long_frames_are_counted() {
        let mut f = FrameTimes::new(0.01);
        assert_eq!(f.quantile(0.99), 0.0);
        for k in 0..1000 {
            f.add(0.001 + 1e-5 * k as f64, 0.0);
        }
        f.add(0.5, 0.2);
        let s = f.summary();
        assert_eq!((s.frames, s.over_3x_step), (1001, 1));
        assert!((s.p50_ms - 6.1).abs() < 0.11, "{s:?}");
        assert!((s.p99_ms - 10.9).abs() < 0.11, "{s:?}");
        assert_eq!((s.max_ms, s.behind_max_ms), (500.0, 200.0));
        assert!((s.fraction_over_3x_step - 1.0 / 1001.0).abs() < 1e-12);
    }
}
