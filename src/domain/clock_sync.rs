//! A source clock mapped onto the trial's by the arrivals of its reports (the motion capture's
//! over VRPN, a real headset's poses over its link).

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
}
