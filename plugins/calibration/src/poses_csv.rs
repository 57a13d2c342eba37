//! Recorded pose streams as CSV: the columns `t,source,px,py,pz,qx,qy,qz,qw`, one pose per row,
//! `source` either `mocap` (the headset marker, `P_r`) or `headset` (the optical centre in the
//! headset's world frame, `P_h`), each stamped by its own clock in seconds, quaternions x, y, z,
//! w. The two streams at their own rates, unpaired.
//!
//! Read as a spreadsheet or pandas writes it: the columns are found by their names in the
//! header, in any order, other columns beside them are ignored (an index column, a frame
//! number); fields may be quoted and padded with spaces; lines end in LF or CRLF; blank lines
//! and lines starting with `#` are skipped. One record a line: the lines are [`str::lines`],
//! each split into fields by `csv_core` (the `csv` crate's parser, one reader for the file), so
//! that an error names the line it is on (the `csv` crate's own record positions count lines
//! wrongly around blank and comment lines: rust-csv issue 184). [`write`](fn@write) writes the
//! columns in the order above.

use crate::pairing::Stamped;
use crate::se3::Pose;
use nalgebra::{Quaternion, Translation3, UnitQuaternion};

/// The columns [`write`](fn@write) writes, and [`read`](fn@read) needs (by name, in any order).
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

/// Reads the two streams (each sorted by time). Refuses a header without one of the columns
/// (or with one twice), a row without a value in each, an unknown source, a value that is not a
/// finite number, or a quaternion far from unit length (within 1 % it is normalised).
pub fn read(text: &str) -> Result<(Vec<Stamped>, Vec<Stamped>), CsvError> {
    let err = |line: Option<usize>, message: String| CsvError { line, message };
    let mut splitter = Splitter::default();
    // Each line that is not blank or a comment, with its number (from 1).
    let mut lines = text.lines().enumerate().map(|(i, l)| (i + 1, l)).filter(|(_, l)| {
        let l = l.trim();
        !l.is_empty() && !l.starts_with('#')
    });
    let Some((hline, header)) = lines.next() else {
        return Err(err(Some(1), "the file is empty".into()));
    };
    let header: Vec<String> = splitter.split(header).into_iter().map(String::from).collect();
    let hline = Some(hline);
    let names: Vec<&str> = HEADER.split(',').collect();
    let mut column = [0usize; 9];
    for (k, name) in names.iter().enumerate() {
        let mut at = header.iter().enumerate().filter(|(_, h)| h == name).map(|(i, _)| i);
        column[k] = match (at.next(), at.next()) {
            (Some(i), None) => i,
            (None, _) => {
                return Err(err(
                    hline,
                    format!(
                        "the header has no column `{name}`: it needs `{HEADER}` (in any order, \
                         other columns beside them), not `{}`",
                        header.join(",")
                    ),
                ));
            }
            (Some(_), Some(_)) => {
                return Err(err(hline, format!("the header names the column `{name}` twice")));
            }
        };
    }
    let (mut headset, mut mocap) = (Vec::new(), Vec::new());
    for (n, line) in lines {
        let n = Some(n);
        let record = splitter.split(line);
        // The row's value of each column, in HEADER's order.
        let mut field = [""; 9];
        for (k, f) in field.iter_mut().enumerate() {
            *f = record.get(column[k]).ok_or_else(|| {
                let (got, of) = (record.len(), header.len());
                err(
                    n,
                    format!(
                        "{got} fields, none in the column `{}` ({of} columns in the header)",
                        names[k]
                    ),
                )
            })?;
        }
        let mut v = [0.0f64; 8];
        for (slot, k) in [0usize, 2, 3, 4, 5, 6, 7, 8].into_iter().enumerate() {
            let f = field[k];
            v[slot] = f.parse::<f64>().ok().filter(|x| x.is_finite()).ok_or_else(|| {
                err(n, format!("`{f}` in the column `{}` is not a finite number", names[k]))
            })?;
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
        match field[1] {
            "headset" => headset.push(s),
            "mocap" => mocap.push(s),
            other => return Err(err(n, format!("source `{other}`: use `mocap` or `headset`"))),
        }
    }
    for (name, s) in [("headset", &mut headset), ("mocap", &mut mocap)] {
        if s.len() < 2 {
            return Err(err(
                None,
                format!(
                    "the file has {} `{name}` rows: both streams are needed, at least 2 of each",
                    s.len()
                ),
            ));
        }
        s.sort_by(|a, b| a.t.total_cmp(&b.t));
    }
    Ok((headset, mocap))
}

/// Splits a line into its CSV fields (quotes taken off, spaces trimmed), reusing one parser and
/// its buffers.
struct Splitter {
    core: csv_core::Reader,
    out: Vec<u8>,
    ends: Vec<usize>,
}

impl Default for Splitter {
    fn default() -> Self {
        // Built: `csv_core::Reader::default()` did not split a line at its commas.
        Self { core: csv_core::ReaderBuilder::new().build(), out: Vec::new(), ends: Vec::new() }
    }
}

impl Splitter {
    fn split(&mut self, line: &str) -> Vec<&str> {
        let input = line.as_bytes();
        // A field's bytes are never more than the line's, nor the fields more than its bytes + 1.
        self.out.resize(input.len() + 1, 0);
        self.ends.resize(input.len() + 2, 0);
        self.core.reset();
        let (mut at, mut nout, mut nend) = (0, 0, 0);
        loop {
            let (result, i, o, e) =
                self.core.read_record(&input[at..], &mut self.out[nout..], &mut self.ends[nend..]);
            (at, nout, nend) = (at + i, nout + o, nend + e);
            match result {
                // All of the line read: the next call, with nothing, ends the record.
                csv_core::ReadRecordResult::InputEmpty => {}
                csv_core::ReadRecordResult::Record | csv_core::ReadRecordResult::End => break,
                // Cannot happen with the sizes above; what was read stands.
                csv_core::ReadRecordResult::OutputFull
                | csv_core::ReadRecordResult::OutputEndsFull => break,
            }
        }
        let mut start = 0;
        self.ends[..nend]
            .iter()
            .map(|&end| {
                // The parser splits at ASCII bytes only, so each field of a &str is UTF-8.
                let f = std::str::from_utf8(&self.out[start..end.min(nout)]).unwrap_or_default();
                start = end;
                f.trim()
            })
            .collect()
    }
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

    #[test]
    fn a_file_as_a_spreadsheet_or_pandas_writes_it() {
        // An index column first, the columns in another order, a frame number, quotes, spaces,
        // CRLF, a comment and a blank line.
        let text = "# exported 2026-12-23\r\n\
                    ,source,t,frame,qw,qx,qy,qz,px,py,pz\r\n\
                    0,\"mocap\", 0.50 ,7,1,0,0,0,1,2,3\r\n\
                    \r\n\
                    1,mocap,0.25,6,1,0,0,0,1,2,4\r\n\
                    2,headset,0.3,9,0,1,0,0,5,6,7\r\n\
                    3,headset,0.4,10,0,1,0,0,5,6,8\r\n";
        let (h, m) = read(text).unwrap();
        assert_eq!(m.iter().map(|s| s.t).collect::<Vec<_>>(), [0.25, 0.5]);
        assert_eq!(m[1].pose.translation.vector, nalgebra::Vector3::new(1.0, 2.0, 3.0));
        assert_eq!(h[1].pose.translation.vector, nalgebra::Vector3::new(5.0, 6.0, 8.0));
        let half_turn = UnitQuaternion::from_euler_angles(std::f64::consts::PI, 0.0, 0.0);
        assert!(h[0].pose.rotation.angle_to(&half_turn) < 1e-12);
        // A wrong value is named by its line in the file (the comment and blank line counted).
        let e = read(&text.replace(",5,6,8", ",5,six,8")).unwrap_err();
        assert_eq!(e.line, Some(7), "{e}");
        assert!(e.message.contains("`six` in the column `py`"), "{e}");
        // A missing column is named; so is one given twice.
        let e = read("t,source,px,py,pz,qx,qy,qw\n").unwrap_err();
        assert!(e.message.contains("no column `qz`"), "{e}");
        assert_eq!(e.line, Some(1));
        let e = read(&format!("{HEADER},t\n")).unwrap_err();
        assert!(e.message.contains("`t` twice"), "{e}");
        // A short row says which column it lacks.
        let e = read(&format!("{HEADER}\n0,mocap,1,2,3,0,0\n")).unwrap_err();
        assert!(e.message.contains("none in the column `qz`"), "{e}");
        assert_eq!(e.line, Some(2));
        // A quote left open takes the rest of its line: that row is short.
        let e = read(&format!("{HEADER}\n0,\"mocap,1,2,3,0,0,0,1\n")).unwrap_err();
        assert_eq!(e.line, Some(2), "{e}");
        assert!(e.message.contains("2 fields"), "{e}");
    }
}
