//! The threads that write files and logs (the MCAP writer, the Rerun logger and the threads
//! Rerun starts) run at a lower priority than the frame loop: when the cores are busy the
//! scheduler gives the frame loop its core, and a writer that falls behind only writes later
//! (their queues are bounded; see each plugin). On an idle core they run as fast as before.

/// How much lower: the nice value the calling thread is given (Linux; 0 is normal, 19 the
/// lowest). At +10 a busy thread gets about a tenth of a core shared with a normal one.
pub const BACKGROUND_NICE: i32 = 10;

/// Gives the calling thread [`BACKGROUND_NICE`] (or leaves it lower still, if the whole
/// process was started with `nice`); threads it starts afterwards inherit it.
/// Returns whether the priority was lowered (only on Linux; a refusal is not an error: the
/// thread runs at normal priority).
pub fn make_background() -> bool {
    #[cfg(target_os = "linux")]
    {
        // Linux keeps a nice value per thread; PRIO_PROCESS with a thread id sets that one.
        // SAFETY: plain system calls on the calling thread's own id.
        let nice = BACKGROUND_NICE.max(current_nice().unwrap_or(0));
        unsafe {
            let tid = libc::gettid();
            libc::setpriority(libc::PRIO_PROCESS, tid as libc::id_t, nice) == 0
        }
    }
    #[cfg(not(target_os = "linux"))]
    {
        false
    }
}

/// The calling thread's nice value (Linux), for tests and diagnostics.
pub fn current_nice() -> Option<i32> {
    #[cfg(target_os = "linux")]
    {
        // SAFETY: as above. getpriority may return -1 legitimately; errno tells.
        unsafe {
            *libc::__errno_location() = 0;
            let n = libc::getpriority(libc::PRIO_PROCESS, libc::gettid() as libc::id_t);
            (*libc::__errno_location() == 0).then_some(n)
        }
    }
    #[cfg(not(target_os = "linux"))]
    {
        None
    }
}

/// Runs `f` on a short-lived background thread and returns its result: whatever threads `f`
/// starts (a library's writer threads) inherit the lower priority.
pub fn in_background<T: Send>(f: impl FnOnce() -> T + Send) -> T {
    std::thread::scope(|s| {
        let h = s.spawn(|| {
            make_background();
            f()
        });
        match h.join() {
            Ok(v) => v,
            Err(panic) => std::panic::resume_unwind(panic),
        }
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    #[cfg(target_os = "linux")]
    fn a_background_thread_and_its_children_run_nicer_and_the_caller_does_not() {
        let before = current_nice().unwrap();
        let (own, child) = in_background(|| {
            let own = current_nice().unwrap();
            let child = std::thread::spawn(|| current_nice().unwrap()).join().unwrap();
            (own, child)
        });
        assert_eq!(own, BACKGROUND_NICE.max(before));
        assert_eq!(child, own, "a thread started there inherits its priority");
        assert_eq!(current_nice().unwrap(), before, "the calling thread is unchanged");
    }
}
