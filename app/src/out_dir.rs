//! An output folder, claimed before any work: it must be a folder that can be created and
//! written, one run at a time writes to it (a lock file holding the run's pid), and no earlier
//! run's results survive in it unnoticed.
//!
//! Each run leaves a manifest, [`MANIFEST`]: the command, the holospray version, the files that
//! were in the folder before it started and, once it ends, the files it wrote. A later run into
//! the same folder is refused while the folder holds an earlier run's results, unless it is
//! given `--overwrite`, which first removes exactly those files (those the manifest lists; for a
//! run that was killed before it could list them, everything that was not in the folder before
//! it started). Files that no run wrote are never removed: a folder holding them and no manifest
//! is refused, with or without `--overwrite`.

use serde::{Deserialize, Serialize};
use std::collections::BTreeSet;
use std::path::{Path, PathBuf};

/// The lock file's name in an output folder.
pub const LOCK: &str = ".holospray.lock";

/// The manifest's name in an output folder.
pub const MANIFEST: &str = ".holospray-manifest.json";

/// What a run may do with a folder that holds an earlier run's results.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Earlier {
    /// Refuse the folder (the default).
    Refuse,
    /// Remove the earlier run's files first (`--overwrite`).
    Overwrite,
    /// Go on with the earlier run's files: the same work, resumed (`study --resume`).
    Continue,
}

/// The manifest a run leaves in its folder.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Manifest {
    /// The command that wrote the folder (`simulate`, `study`, …).
    pub command: String,
    pub holospray_version: String,
    /// Files (relative paths) that were in the folder before the run.
    pub before: BTreeSet<String>,
    /// Files the run wrote; `None` while it runs (or if it was killed).
    pub wrote: Option<BTreeSet<String>>,
}

impl Manifest {
    /// The earlier run's files that are still in `dir`.
    fn results(&self, now: &BTreeSet<String>) -> BTreeSet<String> {
        match &self.wrote {
            Some(w) => w.intersection(now).cloned().collect(),
            None => now.difference(&self.before).cloned().collect(),
        }
    }
}

/// A claimed output folder; the claim ends when this is dropped, which also completes the
/// manifest with the files the run wrote.
#[derive(Debug)]
pub struct OutDir {
    dir: PathBuf,
    lock: PathBuf,
    manifest: Manifest,
}

impl OutDir {
    /// The folder.
    pub fn path(&self) -> &Path {
        &self.dir
    }

    fn finish(&mut self) -> Result<(), String> {
        let now = files(&self.dir)?;
        self.manifest.wrote = Some(now.difference(&self.manifest.before).cloned().collect());
        write_manifest(&self.dir, &self.manifest)
    }
}

impl Drop for OutDir {
    fn drop(&mut self) {
        if let Err(e) = self.finish() {
            eprintln!(
                "holospray: {e}; a later --overwrite of this folder removes what was not there before"
            );
        }
        let _ = std::fs::remove_file(&self.lock);
    }
}

/// Whether process `pid` is alive (Linux: `/proc/PID`; elsewhere every holder is taken to be).
fn alive(pid: u32) -> bool {
    if cfg!(target_os = "linux") { Path::new(&format!("/proc/{pid}")).exists() } else { true }
}

/// Every file under `dir` (relative paths, `/`-separated), leaving out the lock and the manifest.
fn files(dir: &Path) -> Result<BTreeSet<String>, String> {
    fn walk(base: &Path, rel: &Path, out: &mut BTreeSet<String>) -> std::io::Result<()> {
        for entry in std::fs::read_dir(base.join(rel))? {
            let entry = entry?;
            let name = rel.join(entry.file_name());
            if entry.file_type()?.is_dir() {
                walk(base, &name, out)?;
            } else {
                out.insert(name.to_string_lossy().replace('\\', "/"));
            }
        }
        Ok(())
    }
    let mut out = BTreeSet::new();
    walk(dir, Path::new(""), &mut out)
        .map_err(|e| format!("cannot list the output folder {}: {e}", dir.display()))?;
    out.remove(LOCK);
    out.remove(MANIFEST);
    Ok(out)
}

/// Writes `dir/name` whole or not at all: under a temporary name (`.name.tmp`), then renamed.
pub fn write_file(dir: &Path, name: &str, bytes: &[u8]) -> Result<(), String> {
    let (path, tmp) = (dir.join(name), dir.join(format!(".{name}.tmp")));
    std::fs::write(&tmp, bytes)
        .and_then(|()| std::fs::rename(&tmp, &path))
        .map_err(|e| format!("cannot write {}: {e}", path.display()))
}

fn write_manifest(dir: &Path, m: &Manifest) -> Result<(), String> {
    let text = serde_json::to_string_pretty(m).expect("a manifest serialises") + "\n";
    write_file(dir, MANIFEST, text.as_bytes())
}

/// A few names of `set`, for a message.
fn some(set: &BTreeSet<String>) -> String {
    let mut s: Vec<&str> = set.iter().take(4).map(String::as_str).collect();
    if set.len() > 4 {
        s.push("…");
    }
    s.join(", ")
}

/// Claims `dir` for a run of `command`: creates it, checks it can be written, takes its lock and
/// deals with an earlier run's results as `earlier` says. `inputs` are files the run reads (a
/// recording to replay): `--overwrite` refuses to remove them.
///
/// Refused, before any work and leaving the folder as it was, when `dir` is a file, cannot be
/// created or written, another running holospray holds it (a lock left by a run that died is
/// taken over), it holds an earlier run's results and `earlier` is [`Earlier::Refuse`], or it
/// holds files that no holospray run listed.
pub fn claim(
    dir: &Path,
    command: &str,
    earlier: Earlier,
    inputs: &[&Path],
) -> Result<OutDir, String> {
    let shown = dir.display();
    if dir.exists() && !dir.is_dir() {
        return Err(format!(
            "--out {shown} is a file, not a folder: give a folder for the results"
        ));
    }
    std::fs::create_dir_all(dir)
        .map_err(|e| format!("cannot create the output folder {shown}: {e}"))?;
    let lock = take_lock(dir)?;
    // From here on a refusal drops the lock (and writes no manifest).
    let refuse = |lock: &Path, e: String| {
        let _ = std::fs::remove_file(lock);
        Err(e)
    };
    let now = match files(dir) {
        Ok(f) => f,
        Err(e) => return refuse(&lock, e),
    };
    let old: Option<Manifest> = match std::fs::read_to_string(dir.join(MANIFEST)) {
        Ok(text) => match serde_json::from_str(&text) {
            Ok(m) => Some(m),
            Err(e) => {
                return refuse(
                    &lock,
                    format!(
                        "{shown}/{MANIFEST} cannot be read ({e}): it lists what an earlier run \
                         wrote; remove the folder's results yourself, or give another --out"
                    ),
                );
            }
        },
        Err(_) => None,
    };
    let fresh = |before: BTreeSet<String>| Manifest {
        command: command.into(),
        holospray_version: holospray::VERSION.into(),
        before,
        wrote: None,
    };
    let manifest = match (old, earlier) {
        (None, _) if now.is_empty() => fresh(now),
        (None, Earlier::Continue) => fresh(BTreeSet::new()),
        (None, _) => {
            return refuse(
                &lock,
                format!(
                    "{shown} holds files that no holospray run listed as its own ({}): give an \
                     empty or new --out (--overwrite removes only what holospray wrote)",
                    some(&now)
                ),
            );
        }
        (Some(m), Earlier::Continue) => Manifest { wrote: None, ..m },
        (Some(m), how) => {
            let results = m.results(&now);
            let others: BTreeSet<String> = now.difference(&results).cloned().collect();
            if !results.is_empty() && how == Earlier::Refuse {
                return refuse(
                    &lock,
                    format!(
                        "{shown} holds the results of an earlier `holospray {}` ({}): give \
                         --overwrite to replace them, or another --out",
                        m.command,
                        some(&results)
                    ),
                );
            }
            let inside: Vec<&&Path> = inputs
                .iter()
                .filter(|p| {
                    let Ok(p) = p.canonicalize() else { return false };
                    results.iter().any(|r| dir.join(r).canonicalize().is_ok_and(|q| q == p))
                })
                .collect();
            if let Some(p) = inside.first() {
                return refuse(
                    &lock,
                    format!(
                        "{} is among the earlier results in {shown} that --overwrite would \
                         remove: give another --out",
                        p.display()
                    ),
                );
            }
            for r in &results {
                let path = dir.join(r);
                if let Err(e) = std::fs::remove_file(&path) {
                    return refuse(
                        &lock,
                        format!("--overwrite cannot remove {}: {e}", path.display()),
                    );
                }
                // Folders the earlier run made and that are now empty go too.
                let mut parent = path.parent();
                while let Some(p) = parent.filter(|p| *p != dir) {
                    if std::fs::remove_dir(p).is_err() {
                        break;
                    }
                    parent = p.parent();
                }
            }
            fresh(others)
        }
    };
    if let Err(e) = write_manifest(dir, &manifest) {
        return refuse(&lock, e);
    }
    Ok(OutDir { dir: dir.to_path_buf(), lock, manifest })
}

/// Adds `names` (relative paths) to the files the finished run in `dir` wrote, for a command
/// that writes beside another's results (`analyse` into a study's folder): a later
/// `--overwrite` then removes them with the results they were made from. Refused while a run
/// writes the folder; a folder without a finished run's manifest is left as it is.
pub fn add_to_results(dir: &Path, names: &[&str]) -> Result<(), String> {
    let lock = take_lock(dir)?;
    let done = (|| {
        let Ok(text) = std::fs::read_to_string(dir.join(MANIFEST)) else { return Ok(()) };
        let Ok(mut m) = serde_json::from_str::<Manifest>(&text) else { return Ok(()) };
        if let Some(wrote) = m.wrote.as_mut() {
            wrote.extend(names.iter().map(|n| (*n).to_string()));
            write_manifest(dir, &m)?;
        }
        Ok(())
    })();
    let _ = std::fs::remove_file(&lock);
    done
}

fn take_lock(dir: &Path) -> Result<PathBuf, String> {
    let shown = dir.display();
    let lock = dir.join(LOCK);
    let me = std::process::id();
    for _ in 0..2 {
        match std::fs::OpenOptions::new().write(true).create_new(true).open(&lock) {
            Ok(mut f) => {
                use std::io::Write as _;
                writeln!(f, "{me}").map_err(|e| format!("cannot write in {shown}: {e}"))?;
                return Ok(lock);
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
    Err(format!("cannot take the lock {LOCK} in {shown}"))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn base(name: &str) -> PathBuf {
        let b = std::env::temp_dir().join(format!("holospray-out-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&b);
        b
    }

    fn listing(dir: &Path) -> Vec<(String, Vec<u8>)> {
        let mut v: Vec<_> = files(dir)
            .unwrap()
            .into_iter()
            .map(|f| {
                let bytes = std::fs::read(dir.join(&f)).unwrap();
                (f, bytes)
            })
            .collect();
        v.push((MANIFEST.into(), std::fs::read(dir.join(MANIFEST)).unwrap_or_default()));
        v.sort();
        v
    }

    #[test]
    fn a_folder_is_claimed_once_and_a_file_or_a_dead_holder_is_handled() {
        let base = base("lock");
        let dir = base.join("a/b");
        let claim1 = claim(&dir, "simulate", Earlier::Refuse, &[]).unwrap();
        assert!(dir.join(LOCK).exists());
        // Held by a live process (pid 1, init, is always alive).
        std::fs::write(dir.join(LOCK), "1\n").unwrap();
        let e = claim(&dir, "simulate", Earlier::Overwrite, &[]).unwrap_err();
        assert!(e.contains("pid 1") && e.contains("another --out"), "{e}");
        // A dead holder (a run that was killed): taken over.
        std::mem::forget(claim1);
        std::fs::write(dir.join(LOCK), "4000000000\n").unwrap();
        let claim2 = claim(&dir, "simulate", Earlier::Refuse, &[]).unwrap();
        drop(claim2);
        assert!(!dir.join(LOCK).exists(), "released");
        let file = base.join("file");
        std::fs::write(&file, "x").unwrap();
        assert!(claim(&file, "simulate", Earlier::Refuse, &[]).unwrap_err().contains("is a file"));
        let e = claim(Path::new("/proc/x"), "simulate", Earlier::Refuse, &[]).unwrap_err();
        assert!(e.contains("cannot create"), "{e}");
        let _ = std::fs::remove_dir_all(&base);
    }

    #[test]
    fn earlier_results_are_refused_or_removed_and_nothing_else_is_touched() {
        let base = base("manifest");
        let dir = base.join("out");
        {
            let _c = claim(&dir, "study", Earlier::Refuse, &[]).unwrap();
            std::fs::write(dir.join("trials.csv"), "a").unwrap();
            std::fs::create_dir_all(dir.join("rec")).unwrap();
            std::fs::write(dir.join("rec/p02.mcap"), "b").unwrap();
        }
        let m: Manifest =
            serde_json::from_str(&std::fs::read_to_string(dir.join(MANIFEST)).unwrap()).unwrap();
        assert_eq!(m.command, "study");
        assert_eq!(
            m.wrote.unwrap().into_iter().collect::<Vec<_>>(),
            ["rec/p02.mcap", "trials.csv"]
        );
        // A file of the user's beside them.
        std::fs::write(dir.join("notes.txt"), "mine").unwrap();
        let before = listing(&dir);
        let e = claim(&dir, "simulate", Earlier::Refuse, &[]).unwrap_err();
        assert!(e.contains("holospray study") && e.contains("--overwrite"), "{e}");
        assert_eq!(listing(&dir), before, "a refused run changes nothing");
        assert!(!dir.join(LOCK).exists());
        // The input of a replay is among the results: refused, nothing removed.
        let e =
            claim(&dir, "replay", Earlier::Overwrite, &[&dir.join("rec/p02.mcap")]).unwrap_err();
        assert!(e.contains("p02.mcap") && e.contains("another --out"), "{e}");
        assert_eq!(listing(&dir), before);
        // --overwrite removes exactly the earlier run's files (and the folder it made).
        {
            let _c = claim(&dir, "simulate", Earlier::Overwrite, &[]).unwrap();
            assert_eq!(files(&dir).unwrap().into_iter().collect::<Vec<_>>(), ["notes.txt"]);
            assert!(!dir.join("rec").exists());
            std::fs::write(dir.join("metrics.json"), "{}").unwrap();
        }
        // Resuming keeps the results; a killed run (no list) is cleaned by what it added.
        {
            let c = claim(&dir, "simulate", Earlier::Continue, &[]).unwrap();
            std::fs::write(dir.join("dose.png"), "p").unwrap();
            std::mem::forget(c);
        }
        let _ = std::fs::remove_file(dir.join(LOCK));
        let e = claim(&dir, "simulate", Earlier::Refuse, &[]).unwrap_err();
        assert!(e.contains("dose.png") && e.contains("metrics.json"), "{e}");
        drop(claim(&dir, "simulate", Earlier::Overwrite, &[]).unwrap());
        assert_eq!(files(&dir).unwrap().into_iter().collect::<Vec<_>>(), ["notes.txt"]);
        // A folder of someone else's files, with no manifest: refused even with --overwrite.
        let theirs = base.join("theirs");
        std::fs::create_dir_all(&theirs).unwrap();
        std::fs::write(theirs.join("thesis.tex"), "x").unwrap();
        let e = claim(&theirs, "simulate", Earlier::Overwrite, &[]).unwrap_err();
        assert!(e.contains("thesis.tex") && e.contains("no holospray run"), "{e}");
        assert!(theirs.join("thesis.tex").exists() && !theirs.join(MANIFEST).exists());
        let _ = std::fs::remove_dir_all(&base);
    }

    #[test]
    fn an_analysis_added_to_a_studys_results_goes_with_them() {
        let base = base("added");
        let dir = base.join("study");
        {
            let _c = claim(&dir, "study", Earlier::Refuse, &[]).unwrap();
            std::fs::write(dir.join("trials.csv"), "a").unwrap();
        }
        std::fs::create_dir_all(dir.join("analysis")).unwrap();
        std::fs::write(dir.join("analysis/stats.json"), "{}").unwrap();
        add_to_results(&dir, &["analysis/stats.json"]).unwrap();
        assert!(!dir.join(LOCK).exists());
        // Refused while a run writes the folder.
        std::fs::write(dir.join(LOCK), "1\n").unwrap();
        assert!(add_to_results(&dir, &["x"]).unwrap_err().contains("pid 1"));
        std::fs::remove_file(dir.join(LOCK)).unwrap();
        drop(claim(&dir, "study", Earlier::Overwrite, &[]).unwrap());
        assert!(files(&dir).unwrap().is_empty(), "{:?}", files(&dir));
        let _ = std::fs::remove_dir_all(&base);
    }
}
