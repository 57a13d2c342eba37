//! What a study and the benchmark of modes share to run many trials: the scene of each built-in
//! pattern, loaded once, and a pool of threads that takes jobs in order and stops taking them
//! after Ctrl-C.

use crate::{Scene, load_scene};
use holospray::config::Config;
use holospray::domain::mask::BUILTIN_PATTERNS;
use std::sync::Mutex;
use std::sync::atomic::{AtomicUsize, Ordering};

/// The scene of each of [`BUILTIN_PATTERNS`], in their order, from `base`.
pub fn pattern_scenes(base: &Config) -> Result<Vec<Scene>, String> {
    BUILTIN_PATTERNS
        .iter()
        .map(|pattern| {
            let mut c = base.clone();
            c.target.pattern = (*pattern).into();
            load_scene(&c).map_err(|e| e.to_string())
        })
        .collect()
}

/// Runs `job(k)` for `k` in `0..jobs` on `threads` threads, each taking the next job when it
/// is done with one; returns the results in job order. After Ctrl-C ([`crate::INTERRUPTED`])
/// no new job starts, the running ones finish, and the jobs never started are `None`. Calls
/// `progress(finished)` from the calling thread every 200 ms and once at the end.
pub fn run_jobs<T: Send>(
    jobs: usize,
    threads: usize,
    job: impl Fn(usize) -> T + Sync,
    mut progress: impl FnMut(usize),
) -> Vec<Option<T>> {
    let next = AtomicUsize::new(0);
    let finished = AtomicUsize::new(0);
    let running = AtomicUsize::new(0);
    let results: Mutex<Vec<Option<T>>> = Mutex::new((0..jobs).map(|_| None).collect());
    std::thread::scope(|s| {
        for _ in 0..threads.max(1) {
            s.spawn(|| {
                while !crate::INTERRUPTED.load(Ordering::SeqCst) {
                    running.fetch_add(1, Ordering::SeqCst);
                    let k = next.fetch_add(1, Ordering::SeqCst);
                    if k >= jobs {
                        running.fetch_sub(1, Ordering::SeqCst);
                        break;
                    }
                    let r = job(k);
                    results.lock().expect("results lock")[k] = Some(r);
                    finished.fetch_add(1, Ordering::SeqCst);
                    running.fetch_sub(1, Ordering::SeqCst);
                }
            });
        }
        loop {
            let d = finished.load(Ordering::SeqCst);
            progress(d);
            let stopped =
                crate::INTERRUPTED.load(Ordering::SeqCst) && running.load(Ordering::SeqCst) == 0;
            if d >= jobs || stopped {
                break;
            }
            std::thread::sleep(std::time::Duration::from_millis(200));
        }
    });
    results.into_inner().expect("results")
}
