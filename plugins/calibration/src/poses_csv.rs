//! Recorded pose streams as CSV: the header `t,source,px,py,pz,qx,qy,qz,qw`, one pose per row,
//! `source` either `mocap` (the headset marker, `P_r`) or `headset` (the optical centre in the
//! headset's world frame, `P_h`), each stamped by its own clock in seconds, quaternions x, y, z,
//! w. The two streams at their own rates, unpaired.

use crate::pairing::Stamped;
use crate::se3::Pose;
use nalgebra::{Quaternion, Translation3, UnitQuaternion};

/// The expected header.
pub const HEADER: &str = "t,source,px,py,pz,qx,qy,qz,qw";

/// What is wrong with a poses file.
#[derive(Debug, Clone, PartialEq)]
pub struct CsvError {
    /// The line (from 1), or `None` for what is wrong with the file as a whole.
    pub line: Option<usize>,
    pub message: String,
}

impl std::fmt::Display for CsvError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self.line {
            Some(line) => write!(f, "line {line}: {}", self.message),
            None => f.write_str(&self.message),
        }
    }
}

impl std::error::Error for CsvError {}

/// Reads the two streams (each sorted by time). Refuses a wrong header, a row with the wrong
/// number of fields, an unknown source, a value that is not a finite number, or a quaternion
/// far from unit length (within 1 % it is normalised).
pub fn read(text: &str) -> Result<(Vec<Stamped>, Vec<Stamped>), CsvError> {
    let err = |line: usize, message: String| CsvError { line: Some(line), message };
    let mut lines = text.lines().enumerate().filter(|(_, l)| !l.trim().is_empty());
    let (_, header) = lines.next().ok_or_else(|| err(1, "the file is empty".into()))?;
    let fields: Vec<&str> = header.split(',').map(str::trim).collect();
    if fields.join(",") != HEADER {
        return Err(err(1, format!("the header must be `{HEADER}`, not `{}`", header.trim())));
    }
    let (mut headset, mut mocap) = (Vec::new(), Vec::new());
    for (i, line) in lines {
        let n = i + 1;
        let f: Vec<&str> = line.split(',').map(str::trim).collect();
        if f.len() != 9 {
            return Err(err(n, format!("{} fields, expected 9 ({HEADER})", f.len())));
        }
        let mut v = [0.0f64; 8];
        for (k, idx) in [0usize, 2, 3, 4, 5, 6, 7, 8].iter().enumerate() {
            v[k] = f[*idx]
                .parse::<f64>()
                .ok()
                .filter(|x| x.is_finite())
                .ok_or_else(|| err(n, format!("`{}` is not a finite number", f[*idx])))?;
        }
        let q = Quaternion::new(v[7], v[4], v[5], v[6]);
        let norm = q.norm();
        if (norm - 1.0).abs() > 0.01 {
            return Err(err(
                n,
                format!("the quaternion has length {norm:.4}: give a unit quaternion x, y, z, w"),
            ));
        }
        let pose =
            Pose::from_parts(Translation3::new(v[1], v[2], v[3]), UnitQuaternion::new_normalize(q));
        let s = Stamped { t: v[0], pose };
        match f[1] {
            "headset" => headset.push(s),
            "mocap" => mocap.push(s),
            other => return Err(err(n, format!("source `{other}`: use `mocap` or `headset`"))),
        }
    }
    for (name, s) in [("headset", &mut headset), ("mocap", &mut mocap)] {
        if s.len() < 2 {
            return Err(CsvError {
                line: None,
                message: format!(
                    "the file has {} `{name}` rows: both streams are needed, at least 2 of each",
                    s.len()
                ),
            });
        }
        s.sort_by(|a, b| a.t.total_cmp(&b.t));
    }
    Ok((headset, mocap))
}

/// Writes two streams in the same format.
pub fn write(headset: &[Stamped], mocap: &[Stamped]) -> String {
    use std::fmt::Write as _;
    let mut out = String::from(HEADER);
    out.push('\n');
    for (source, stream) in [("mocap", mocap), ("headset", headset)] {
        for s in stream {
            let t = s.pose.translation.vector;
            let q = s.pose.rotation.coords; // x, y, z, w
            let _ = writeln!(
                out,
                "{},{source},{},{},{},{},{},{},{}",
                s.t, t.x, t.y, t.z, q.x, q.y, q.z, q.w
            );
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn round_trip_and_refusals() {
        let a = Stamped {
            t: 1.5,
            pose: Pose::from_parts(
                Translation3::new(1.0, 2.0, 3.0),
                UnitQuaternion::from_euler_angles(0.1, 0.2, 0.3),
            ),
        };
        let b = Stamped { t: 1.6, ..a };
        let text = write(&[a, b], &[b, a]);
        let (h, m) = read(&text).unwrap();
        assert_eq!(h.len(), 2);
        assert_eq!(m[0].t, 1.5, "sorted");
        assert!((h[0].pose.translation.vector - a.pose.translation.vector).norm() < 1e-12);
        assert!(h[0].pose.rotation.angle_to(&a.pose.rotation) < 1e-12);
        assert!(read("t,src\n").unwrap_err().message.contains("header"));
        let bad = format!("{HEADER}\n0,mocap,1,2,x,0,0,0,1\n");
        let e = read(&bad).unwrap_err();
        assert_eq!(e.line, Some(2));
        assert!(e.message.contains("`x`"));
        let e = read(&format!("{HEADER}\n0,camera,1,2,3,0,0,0,1\n")).unwrap_err();
        assert!(e.message.contains("camera"));
        let e = read(&format!("{HEADER}\n0,mocap,1,2,3,0,0,0,2\n")).unwrap_err();
        assert!(e.message.contains("unit quaternion"));
        let e =
            read(&format!("{HEADER}\n0,mocap,1,2,3,0,0,0,1\n1,mocap,1,2,3,0,0,0,1\n")).unwrap_err();
        assert!(e.message.contains("headset"));
        assert_eq!(e.line, None, "the file as a whole, no line 0");
        assert!(!e.to_string().contains("line"), "{e}");
    }
}
