//! A source clock mapped onto the trial's by the arrivals of its reports (the motion capture's
//! over VRPN, a real headset's poses over its link).

/// The window both use, seconds: long, so that within a calibration walk a mapping moves only
/// when a faster arrival is seen (a late frame or a loaded machine moves no sample), yet a clock
/// drifting at 50 ppm is 3 ms off at most before the next window takes it up.
pub const WINDOW_S: f64 = 60.0;

/// A change of offset larger than this is a clock that jumped, not latency, seconds.
pub const JUMP_S: f64 = 1.0;

/// The source clock's offset from simulation time: the largest `t_source − t_sim(arrival)`
/// seen over the last window. A report made at simulation time τ arrives at τ + latency, so
/// `t_source − t_arrival = offset_true − latency`: its largest value is the fastest report's,
/// and a report's time less that is its instant plus the smallest latency, never later than
/// its arrival. Windows of `window_s`: the estimate follows clocks that drift apart.
#[derive(Debug, Clone)]
pub struct ClockSync {
    pub window_s: f64,
    current: Option<f64>,
    window_max: f64,
    window_start: f64,
}

impl ClockSync {
    pub fn new(window_s: f64) -> Self {
        Self { window_s, current: None, window_max: f64::NEG_INFINITY, window_start: f64::NAN }
    }

    /// A report stamped `t_source` arrived by simulation time `t_sim`; returns the offset to
    /// use now.
    pub fn observe(&mut self, t_source: f64, t_sim: f64) -> f64 {
        let d = t_source - t_sim;
        if self.window_start.is_nan() {
            self.window_start = t_sim;
        }
        // A clock that jumped (a source restarted on another clock) is taken at once, either way.
        if self.current.is_some_and(|c| (d - c).abs() > JUMP_S) {
            self.current = None;
            self.window_max = f64::NEG_INFINITY;
            self.window_start = t_sim;
        }
        self.window_max = self.window_max.max(d);
        let current = match self.current {
            None => d,
            Some(c) => c.max(d),
        };
        self.current = Some(current);
        if t_sim - self.window_start >= self.window_s {
            // A new window: forget maxima older than one window.
            self.current = Some(self.window_max);
            self.window_max = f64::NEG_INFINITY;
            self.window_start = t_sim;
        }
        self.current.unwrap_or(d)
    }

    pub fn offset(&self) -> Option<f64> {
        self.current
    }

    /// The reports one step took, each stamped `t_source` and read off its connection at
    /// `arrived`, at simulation time `t_sim`: observed, and the one offset to map them all by
    /// (so a batch keeps its spacing); 0 before any report.
    pub fn observe_batch(
        &mut self,
        reports: impl IntoIterator<Item = (f64, std::time::Instant)>,
        t_sim: f64,
    ) -> f64 {
        for (t_source, arrived) in reports {
            self.observe(t_source, t_sim - arrived.elapsed().as_secs_f64());
        }
        self.current.unwrap_or(0.0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_fastest_arrival_holds_a_late_one_moves_nothing_and_a_jump_is_taken() {
        let mut c = ClockSync::new(WINDOW_S);
        // Stamped 100 s ahead, arriving 5 ms late, then one 1 ms late, then a slow one.
        assert!((c.observe(100.0, 0.005) - 99.995).abs() < 1e-9);
        assert!((c.observe(100.1, 0.101) - 99.999).abs() < 1e-9);
        assert!((c.observe(100.2, 0.25) - 99.999).abs() < 1e-9, "a late one moves nothing");
        // The source restarts on a clock 50 s behind: taken at once.
        assert!((c.observe(50.3, 0.302) - 49.998).abs() < 1e-9);
    }
}
