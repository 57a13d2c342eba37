//! A source clock mapped onto the trial's by the arrivals of its reports (the motion capture's
//! over VRPN, a real headset's poses over its link).

/// The window both use, seconds: long, so that within a calibration walk a mapping moves only
/// when a faster arrival is seen (a late frame or a loaded machine moves no sample), yet a clock
/// drifting at 50 ppm is 3 ms off at most before the next window takes it up.
pub const WINDOW_S: f64 = 60.0;

use std::sync::LazyLock;
use std::time::{Duration, Instant};

/// The process's epoch for wall-clock seconds ([`wall_seconds`]).
static EPOCH: LazyLock<Instant> = LazyLock::new(Instant::now);

/// `at` in seconds of the process's wall clock (from an epoch taken once per process): the
/// clock a link's [`ClockSync`] maps its source onto, so that the mapping outlives a trial.
#[must_use]
pub fn wall_seconds(at: Instant) -> f64 {
    let epoch = *EPOCH;
    match at.checked_duration_since(epoch) {
        Some(d) => d.as_secs_f64(),
        None => -epoch.duration_since(at).as_secs_f64(),
    }
}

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
    /// `arrived`, on the process's wall clock ([`wall_seconds`]): observed, and the one offset
    /// to map them all by (so a batch keeps its spacing); 0 before any report.
    pub fn observe_batch(&mut self, reports: impl IntoIterator<Item = (f64, Instant)>) -> f64 {
        for (t_source, arrived) in reports {
            self.observe(t_source, wall_seconds(arrived));
        }
        self.current.unwrap_or(0.0)
    }
}

/// The window of [`WallAnchor`], seconds: a step that ran late never moves the anchor, and a
/// simulation left behind for good (a step held longer than the runner catches up) is followed
/// within two windows.
pub const WALL_WINDOW_S: f64 = 5.0;

/// The wall-clock instant of simulation time 0, for putting arrivals on the simulation clock.
///
/// A step due at wall time `W₀ + t` runs at `W₀ + t + lag`, `lag ≥ 0` (a real-time runner
/// never runs a step early, and catches up after a slow one), so `now − t` over the steps is
/// `W₀ + lag` and its smallest value is `W₀` itself: an arrival at instant `a` is at simulation
/// time `a − W₀` however late the step that reads it runs; and never later than the last step
/// (a simulation slower than real time, stepped by a test, maps each arrival to its step, as
/// taking `t − (now − a)` does). (Taking `t − (now − a)` instead puts
/// every arrival a step reads `lag` early, and a clock mapping that keeps the fastest arrival
/// then keeps the most delayed step; two such mappings, the mocap's and a headset's, keep
/// different steps and disagree by as much as a loaded machine delays one.)
///
/// ```
/// use holospray::domain::clock_sync::WallAnchor;
/// use std::time::{Duration, Instant};
/// let w0 = Instant::now();
/// let mut anchor = WallAnchor::new(5.0);
/// anchor.observe(w0 + Duration::from_millis(12), 0.010); // 2 ms late
/// anchor.observe(w0 + Duration::from_millis(20), 0.020); // on time
/// anchor.observe(w0 + Duration::from_millis(70), 0.030); // 40 ms late: moves nothing
/// let t = anchor.sim_time(w0 + Duration::from_millis(25)).unwrap();
/// assert!((t - 0.025).abs() < 1e-9);
/// ```
#[derive(Debug, Clone)]
pub struct WallAnchor {
    pub window_s: f64,
    current: Option<Instant>,
    window_min: Option<Instant>,
    window_start: f64,
    last_t: f64,
    /// The runner keeps the wall clock's pace ([`Self::wall_paced`]).
    paced: bool,
}

impl WallAnchor {
    #[must_use]
    pub fn new(window_s: f64) -> Self {
        Self {
            window_s,
            current: None,
            window_min: None,
            window_start: f64::NAN,
            last_t: f64::NEG_INFINITY,
            paced: false,
        }
    }

    /// The runner keeps the simulation at the wall clock's pace from `zero` on, never dropping
    /// time it owes (a window whose frame is slower than a step catches up in a burst of
    /// steps): simulation time `t` is due at `zero + t`, and an arrival at instant `a` is at
    /// `a − zero`, even past the last step (the burst's later steps use it). (Put at the last
    /// step, everything that came in while a frame was drawn would share one time, all but one
    /// of each body's samples be dropped as out of order, and the burst's later steps find their
    /// bodies stale; and the smallest `now − t` over a burst's steps is its last step's, so
    /// the zero [`Self::observe`] finds moves by a frame at the first burst, leaving a frame's
    /// gap in every body's samples.) Without it, as for a test stepping slower than real time,
    /// an arrival is put no later than the last step.
    ///
    /// `zero` is the instant `now` less `t_due`, the simulation time due at `now` (nothing
    /// changes if that is before the process's clock began).
    pub fn wall_paced(&mut self, now: Instant, t_due: f64) {
        if let Some(zero) = zero_of(now, t_due) {
            self.paced = true;
            self.current = Some(zero);
        }
    }

    /// A step of simulation time `t_sim` ran at `now`.
    pub fn observe(&mut self, now: Instant, t_sim: f64) {
        self.last_t = self.last_t.max(t_sim);
        if self.paced {
            return;
        }
        let Some(zero) = zero_of(now, t_sim) else {
            return;
        };
        if self.window_start.is_nan() {
            self.window_start = t_sim;
        }
        self.window_min = Some(self.window_min.map_or(zero, |m| m.min(zero)));
        self.current = Some(self.current.map_or(zero, |c| c.min(zero)));
        if t_sim - self.window_start >= self.window_s {
            // A new window: forget the minima older than one window.
            self.current = self.window_min;
            self.window_min = None;
            self.window_start = t_sim;
        }
    }

    /// The instant `at` on the simulation clock, no later than the last step (unless
    /// [`Self::wall_paced`]), seconds (before any step, none).
    #[must_use]
    pub fn sim_time(&self, at: Instant) -> Option<f64> {
        self.sim_time_of_wall(wall_seconds(at))
    }

    /// A time on the process's wall clock ([`wall_seconds`]) on the simulation clock, no
    /// later than the last step unless [`Self::wall_paced`] (before any step, none).
    #[must_use]
    pub fn sim_time_of_wall(&self, wall_s: f64) -> Option<f64> {
        let zero = wall_seconds(self.current?);
        let t = wall_s - zero;
        Some(if self.paced { t } else { t.min(self.last_t) })
    }
}

impl WallAnchor {
    /// A time on the simulation clock on the process's wall clock ([`wall_seconds`]): the
    /// inverse of [`Self::sim_time_of_wall`] (before any step, none).
    #[must_use]
    pub fn wall_of_sim(&self, t_sim: f64) -> Option<f64> {
        Some(wall_seconds(self.current?) + t_sim)
    }
}

/// The instant of simulation time 0, if simulation time `t` is at `now`.
fn zero_of(now: Instant, t: f64) -> Option<Instant> {
    Duration::try_from_secs_f64(t).ok().and_then(|d| now.checked_sub(d))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_wall_paced_burst_keeps_the_arrivals_of_the_frame_at_their_own_times() {
        let w0 = Instant::now();
        let ms = Duration::from_millis;
        let mut a = WallAnchor::new(5.0);
        // Steps on time to 0.1 s; then the window draws a frame for 0.2 s.
        for k in 0..=10 {
            a.observe(w0 + ms(10 * k), 0.01 * k as f64);
        }
        let arrived = wall_seconds(w0 + ms(250));
        // Read by the burst's first step: put at that step, unless the runner keeps pace.
        a.observe(w0 + ms(300), 0.11);
        assert!((a.sim_time_of_wall(arrived).unwrap() - 0.11).abs() < 1e-9);
        a.wall_paced(w0 + ms(300), 0.30);
        assert!((a.sim_time_of_wall(arrived).unwrap() - 0.25).abs() < 1e-6);
        // The burst's steps, all at one instant, move nothing.
        for k in 12..=30 {
            a.observe(w0 + ms(300), 0.01 * k as f64);
        }
        assert!((a.sim_time_of_wall(arrived).unwrap() - 0.25).abs() < 1e-6);
    }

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

    #[test]
    fn late_steps_move_no_arrival_and_a_simulation_left_behind_is_followed() {
        let w0 = Instant::now();
        let ms = |m: u64| w0 + Duration::from_millis(m);
        let mut a = WallAnchor::new(1.0);
        assert_eq!(a.sim_time(w0), None, "no step yet");
        // Steps every 10 ms, every third one 30 ms late.
        for k in 0..90u64 {
            a.observe(ms(10 * k + if k % 3 == 0 { 30 } else { 0 }), k as f64 * 0.01);
        }
        // An arrival 0.5 s in, and one at the first step, keep their wall-clock spacing.
        assert!((a.sim_time(ms(500)).unwrap() - 0.5).abs() < 1e-9);
        assert!(a.sim_time(w0).unwrap().abs() < 1e-9);
        // A hold of 200 ms the runner does not catch up: from then on each step is 200 ms
        // later than its time. Within two windows the anchor is the new one.
        for k in 90..400u64 {
            a.observe(ms(10 * k + 200), k as f64 * 0.01);
        }
        assert!((a.sim_time(ms(3000)).unwrap() - 2.8).abs() < 1e-9);
        // Nothing is put after the last step.
        assert!((a.sim_time(ms(9000)).unwrap() - 3.99).abs() < 1e-9);
        // A link's mapping is onto the wall clock; the anchor takes it to the trial's.
        let mut c = ClockSync::new(WINDOW_S);
        let off = c.observe_batch([(10.0, ms(3000))]);
        assert!((a.sim_time_of_wall(10.0 - off).unwrap() - 2.8).abs() < 1e-9, "{off}");
    }
}
