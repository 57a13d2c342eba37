//! Standard output that may be a pipe whose reader has gone (`holospray simulate … | head`):
//! a line that cannot be written is dropped, and so is every later one, instead of the panic of
//! `println!`; the program goes on to finish its files. Progress and warnings go to stderr.

use std::io::Write as _;
use std::sync::atomic::{AtomicBool, Ordering};

static CLOSED: AtomicBool = AtomicBool::new(false);

/// Writes one line to stdout (flushed, so a closed pipe is noticed at once); nothing once stdout
/// has been found closed.
pub fn line(args: std::fmt::Arguments<'_>) {
    text(format_args!("{args}\n"));
}

/// Writes `args` to stdout as they are (flushed); nothing once stdout has been found closed.
pub fn text(args: std::fmt::Arguments<'_>) {
    if CLOSED.load(Ordering::Relaxed) {
        return;
    }
    let mut out = std::io::stdout().lock();
    if out.write_fmt(args).and_then(|()| out.flush()).is_err() {
        CLOSED.store(true, Ordering::Relaxed);
    }
}

/// Whether a write to stdout has failed (its reader has gone).
#[must_use]
pub fn closed() -> bool {
    CLOSED.load(Ordering::Relaxed)
}

/// `println!` that never panics: see [`line`](fn@line).
#[macro_export]
macro_rules! outln {
    ($($arg:tt)*) => { $crate::stdout::line(format_args!($($arg)*)) };
}

/// `print!` that never panics: see [`text`].
#[macro_export]
macro_rules! out {
    ($($arg:tt)*) => { $crate::stdout::text(format_args!($($arg)*)) };
}
