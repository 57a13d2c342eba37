//! An output folder, claimed before any work: it must be a folder that can be created and
//! written, and one run at a time writes to it (a lock file holding the run's pid).

use std::path::{Path, PathBuf};

/// The lock file's name in an output folder.
pub const LOCK: &str = ".holospray.lock";

/// A claimed output folder; the claim ends when this is dropped.
#[derive(Debug)]
pub struct OutDir {
    lock: PathBuf,
}

impl Drop for OutDir {
    fn drop(&mut self) {
        let _ = std::fs::remove_file(&self.lock);
    }
}

/// Whether process `pid` is alive (Linux: `/proc/PID`; elsewhere every holder is taken to be).
fn alive(pid: u32) -> bool {
    if cfg!(target_os = "linux") { Path::new(&format!("/proc/{pid}")).exists() } else { true }
}

/// Claims `dir` for this run: creates it, checks it can be written, and takes its lock. Refused,
/// before any work, when `dir` is a file, cannot be created or written, or another running
/// holospray holds it (a lock left by a run that died is taken over).
pub fn claim(dir: &Path) -> Result<OutDir, String> {
    let shown = dir.display();
    if dir.exists() && !dir.is_dir() {
        return Err(format!(
            "--out {shown} is a file, not a folder: give a folder for the results"
        ));
    }
    std::fs::create_dir_all(dir)
        .map_err(|e| format!("cannot create the output folder {shown}: {e}"))?;
    let lock = dir.join(LOCK);
    let me = std::process::id();
    for _ in 0..2 {
        match std::fs::OpenOptions::new().write(true).create_new(true).open(&lock) {
            Ok(mut f) => {
                use std::io::Write as _;
                writeln!(f, "{me}").map_err(|e| format!("cannot write in {shown}: {e}"))?;
                return Ok(OutDir { lock });
            }
            Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => {
                let holder =
                    std::fs::read_to_string(&lock).ok().and_then(|t| t.trim().parse::<u32>().ok());
                match holder {
                    Some(pid) if pid != me && alive(pid) => {
                        return Err(format!(
                            "{shown} is being written by another holospray run (pid {pid}): \
                             wait for it to finish, or give another --out"
                        ));
                    }
                    // A lock left by a run that is gone: taken over.
                    _ => {
                        let _ = std::fs::remove_file(&lock);
                    }
                }
            }
            Err(e) => return Err(format!("cannot write in the output folder {shown}: {e}")),
        }
    }
    Err(format!("cannot take the lock {} in {shown}", LOCK))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_folder_is_claimed_once_and_a_file_or_a_dead_holder_is_handled() {
        let base = std::env::temp_dir().join(format!("holospray-out-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&base);
        let dir = base.join("a/b");
        let claim1 = claim(&dir).unwrap();
        assert!(dir.join(LOCK).exists());
        // Held by a live process (pid 1, init, is always alive).
        std::fs::write(dir.join(LOCK), "1\n").unwrap();
        let e = claim(&dir).unwrap_err();
        assert!(e.contains("pid 1") && e.contains("another --out"), "{e}");
        // A dead holder (a run that was killed): taken over.
        std::mem::forget(claim1);
        std::fs::write(dir.join(LOCK), "4000000000\n").unwrap();
        let claim2 = claim(&dir).unwrap();
        drop(claim2);
        assert!(!dir.join(LOCK).exists(), "released");
        let file = base.join("file");
        std::fs::write(&file, "x").unwrap();
        assert!(claim(&file).unwrap_err().contains("is a file"));
        assert!(claim(Path::new("/proc/x")).unwrap_err().contains("cannot create"));
        let _ = std::fs::remove_dir_all(&base);
    }
}
