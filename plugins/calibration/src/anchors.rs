//! Registrations kept with the headset's spatial anchors (plain Rust, no Bevy types): a file of
//! `uuid → the anchor's pose in the mocap frame`, so that a later session that restores the
//! anchor gets the registration back without a walk.
//!
//! When the calibration is tracking and the page reports an anchor at `T_ha` in the headset's
//! frame, the anchor's pose in the mocap frame is `T_oa = T_ho · T_ha`; kept under its id with
//! `T_ro`, the clock offset, the batch solve's residual and when. A later session (a new headset
//! frame `h′`) that restores the anchor at `T_h′a` has its registration back as
//! `T_h′o = T_oa · T_h′a⁻¹` — if the device put the anchor back where it was in the room.
//!
//! The file (`$XDG_CONFIG_HOME/holospray/anchors.json`) is JSON: `{"version": 1, "anchors":
//! [{uuid, t_oa, t_ro, clock_offset_s, residual_mm, saved_unix_s}]}`, poses as `{p: [x,y,z], q:
//! [x,y,z,w]}` (metres). A file that cannot be read is left as it is (it is never overwritten):
//! the calibration then keeps no anchor and says why.

use nalgebra::{Isometry3, Quaternion, Translation3, UnitQuaternion};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// A pose as the file holds it.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct FilePose {
    pub p: [f64; 3],
    pub q: [f64; 4],
}

impl FilePose {
    #[must_use]
    pub fn of(iso: &Isometry3<f64>) -> Self {
        let t = iso.translation.vector;
        let q = iso.rotation.coords;
        Self { p: [t.x, t.y, t.z], q: [q.x, q.y, q.z, q.w] }
    }

    /// The pose, or `None` for a non-finite or zero quaternion.
    #[must_use]
    pub fn iso(&self) -> Option<Isometry3<f64>> {
        let [x, y, z, w] = self.q;
        let q = Quaternion::new(w, x, y, z);
        let finite = self.p.iter().chain(&self.q).all(|v| v.is_finite());
        (finite && q.norm() > 0.5).then(|| {
            Isometry3::from_parts(
                Translation3::new(self.p[0], self.p[1], self.p[2]),
                UnitQuaternion::from_quaternion(q),
            )
        })
    }
}

/// A registration kept with an anchor.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct KeptRegistration {
    pub uuid: String,
    /// The anchor's pose in the mocap frame.
    pub t_oa: FilePose,
    pub t_ro: FilePose,
    pub clock_offset_s: f64,
    /// The batch solve's RMS position residual, mm.
    pub residual_mm: f64,
    /// When it was kept, seconds since the Unix epoch.
    pub saved_unix_s: f64,
}

#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
struct File {
    version: u32,
    anchors: Vec<KeptRegistration>,
}

/// The anchors file. Kept at most [`AnchorStore::MAX`] anchors, the newest.
#[derive(Debug, Clone)]
pub struct AnchorStore {
    path: PathBuf,
    anchors: Vec<KeptRegistration>,
}

impl AnchorStore {
    pub const MAX: usize = 64;

    /// Where the file is: `$XDG_CONFIG_HOME/holospray/anchors.json`, else
    /// `~/.config/holospray/anchors.json`.
    #[must_use]
    pub fn default_path() -> Option<PathBuf> {
        let base = std::env::var_os("XDG_CONFIG_HOME")
            .filter(|v| !v.is_empty())
            .map(PathBuf::from)
            .or_else(|| std::env::var_os("HOME").map(|h| PathBuf::from(h).join(".config")))?;
        Some(base.join("holospray").join("anchors.json"))
    }

    /// The file at `path` (none there: an empty store). A file that is not this format is an
    /// error that says so; nothing is written over it.
    pub fn open(path: &Path) -> Result<Self, String> {
        let anchors = match std::fs::read_to_string(path) {
            Ok(text) => {
                let f: File = serde_json::from_str(&text).map_err(|e| {
                    format!(
                        "{} is not holospray's anchors file ({e}): move it away to keep \
                         registrations with the headset's anchors",
                        path.display()
                    )
                })?;
                if f.version != 1 {
                    return Err(format!(
                        "{} is version {} of the anchors file; this holospray reads 1",
                        path.display(),
                        f.version
                    ));
                }
                f.anchors
            }
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => Vec::new(),
            Err(e) => return Err(format!("cannot read {}: {e}", path.display())),
        };
        Ok(Self { path: path.to_path_buf(), anchors })
    }

    /// The registration kept with `uuid`, if it was kept within `valid_s` of `now_unix_s`.
    #[must_use]
    pub fn get(&self, uuid: &str, now_unix_s: f64, valid_s: f64) -> Option<&KeptRegistration> {
        self.anchors.iter().find(|a| a.uuid == uuid).filter(|a| {
            now_unix_s - a.saved_unix_s <= valid_s && now_unix_s >= a.saved_unix_s - 1.0
        })
    }

    /// Keeps `r` (replacing what `uuid` had) and writes the file (whole, through a temporary
    /// file renamed over it).
    pub fn keep(&mut self, r: KeptRegistration) -> Result<(), String> {
        self.anchors.retain(|a| a.uuid != r.uuid);
        self.anchors.push(r);
        if self.anchors.len() > Self::MAX {
            let extra = self.anchors.len() - Self::MAX;
            self.anchors.drain(..extra);
        }
        let text =
            serde_json::to_string_pretty(&File { version: 1, anchors: self.anchors.clone() })
                .map_err(|e| e.to_string())?;
        if let Some(dir) = self.path.parent() {
            std::fs::create_dir_all(dir)
                .map_err(|e| format!("cannot make {}: {e}", dir.display()))?;
        }
        let tmp = self.path.with_extension("json.tmp");
        std::fs::write(&tmp, text)
            .and_then(|_| std::fs::rename(&tmp, &self.path))
            .map_err(|e| format!("cannot write {}: {e}", self.path.display()))
    }
}

/// The registration of a new headset frame from an anchor restored in it at `t_h2a`:
/// `T_h′o = T_oa · T_h′a⁻¹`.
#[must_use]
pub fn restored(t_oa: &Isometry3<f64>, t_h2a: &Isometry3<f64>) -> Isometry3<f64> {
    t_oa * t_h2a.inverse()
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Vector3;

    fn pose(x: f64, yaw: f64) -> Isometry3<f64> {
        Isometry3::new(Vector3::new(x, 0.2, -0.3), Vector3::new(0.1, yaw, 0.0))
    }

    #[test]
    fn an_anchor_gives_the_registration_of_a_new_frame() {
        // The headset's first frame h in the mocap frame; the anchor in h.
        let (t_ho, t_ha) = (pose(0.35, 0.6), pose(-0.2, 0.3));
        let t_oa = t_ho * t_ha;
        // A second session's frame h2, somewhere else in the room: the same anchor in it.
        let t_oh2 = pose(1.1, -0.4);
        let t_h2a = t_oh2.inverse() * t_oa;
        let back = restored(&t_oa, &t_h2a);
        assert!((back.translation.vector - t_oh2.translation.vector).norm() < 1e-12);
        assert!(back.rotation.angle_to(&t_oh2.rotation) < 1e-12);
    }

    #[test]
    fn the_file_keeps_the_newest_and_a_foreign_file_is_left_alone() {
        let dir = std::env::temp_dir().join(format!("holospray-anchors-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        let path = dir.join("anchors.json");
        let mut store = AnchorStore::open(&path).unwrap();
        let kept = |uuid: &str, at: f64| KeptRegistration {
            uuid: uuid.into(),
            t_oa: FilePose::of(&pose(0.1, 0.2)),
            t_ro: FilePose::of(&pose(0.0, 0.0)),
            clock_offset_s: 0.04,
            residual_mm: 1.5,
            saved_unix_s: at,
        };
        store.keep(kept("a", 1000.0)).unwrap();
        store.keep(kept("b", 1010.0)).unwrap();
        store.keep(kept("a", 1020.0)).unwrap();
        let again = AnchorStore::open(&path).unwrap();
        assert_eq!(again.get("a", 1030.0, 60.0).map(|r| r.saved_unix_s), Some(1020.0));
        assert!(again.get("b", 1100.0, 60.0).is_none(), "kept longer ago than it is valid");
        assert!(again.get("c", 1030.0, 60.0).is_none());
        let p = again.get("a", 1030.0, 60.0).unwrap().t_oa.iso().unwrap();
        assert!((p.translation.vector - pose(0.1, 0.2).translation.vector).norm() < 1e-12);
        std::fs::write(&path, "{\"not\": \"anchors\"}").unwrap();
        let e = AnchorStore::open(&path).unwrap_err();
        assert!(e.contains("is not holospray's anchors file") && e.contains("move it away"), "{e}");
        assert_eq!(std::fs::read_to_string(&path).unwrap(), "{\"not\": \"anchors\"}");
        assert_eq!(FilePose { p: [0.0; 3], q: [0.0; 4] }.iso(), None);
        let _ = std::fs::remove_dir_all(&dir);
    }
}
