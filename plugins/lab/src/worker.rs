//! What the lab's link threads share (plain Rust): their log lines, stamped from the link's
//! start and capped; the reconnection back-off; a sleep that a stop request cuts short.

use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

/// Lines a link's log keeps (a link that fails for hours must not grow without end).
const LOG_LINES: usize = 1000;

/// Adds `text` to a link's log, stamped with the seconds since `started`.
pub(crate) fn push_log(log: &mut Vec<(f64, String)>, started: Instant, text: String) {
    if log.len() < LOG_LINES {
        log.push((started.elapsed().as_secs_f64(), text));
    }
}

/// Sleeps `seconds`, or less if `stop` is set meanwhile.
pub(crate) fn sleep_unless_stopped(stop: &AtomicBool, seconds: f64) {
    let end = Instant::now() + Duration::from_secs_f64(seconds);
    while Instant::now() < end && !stop.load(Ordering::Relaxed) {
        std::thread::sleep(Duration::from_millis(10));
    }
}

/// The wait before the next attempt: 0.25 s, doubling to `max` seconds; back to 0.25 once a
/// connection has worked.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Backoff {
    pub(crate) next: f64,
    max: f64,
}

impl Backoff {
    const FIRST: f64 = 0.25;

    pub(crate) fn new(max: f64) -> Self {
        Self { next: Self::FIRST, max }
    }

    /// Waits the current time (cut short by `stop`), then doubles it.
    pub(crate) fn wait(&mut self, stop: &AtomicBool) {
        sleep_unless_stopped(stop, self.next);
        self.next = (self.next * 2.0).min(self.max);
    }

    pub(crate) fn reset(&mut self) {
        self.next = Self::FIRST;
    }
}

#[cfg(test)]
mod tests {
    #[test]
    fn the_backoff_doubles_to_its_limit_and_resets() {
        let stop = std::sync::atomic::AtomicBool::new(true); // no actual waiting
        let mut b = super::Backoff::new(1.0);
        let mut seen = Vec::new();
        for _ in 0..4 {
            seen.push(b.next);
            b.wait(&stop);
        }
        assert_eq!(seen, vec![0.25, 0.5, 1.0, 1.0]);
        b.reset();
        assert_eq!(b.next, 0.25);
    }
}
