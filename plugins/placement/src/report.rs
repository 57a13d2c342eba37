//! The check's files from a trial (`live --placement`, the mirror's): `placement.csv`, one row
//! per placement, and `summary.csv`, the verdict (plain text, no Bevy types).

use crate::routine::{Confirmation, Placement};
use crate::summary::{Spread, Summary};

/// A pose as `x, y, z, qx, qy, qz, qw` (metres, unit quaternion).
#[must_use]
pub fn pose7(p: &crate::Pose) -> [f64; 7] {
    let (t, q) = (p.translation.vector, p.rotation.quaternion().coords);
    [t.x, t.y, t.z, q.x, q.y, q.z, q.w]
}

/// The header of [`placements_csv`].
pub const PLACEMENTS_HEADER: &str = "target,pos_err_mm,ang_err_mrad,seconds,confirmed_by,\
     calib_pairs,calib_residual_mm,calib_residual_mrad,calib_age_s,intended_x,intended_y,\
     intended_z,intended_qx,intended_qy,intended_qz,intended_qw,placed_x,placed_y,placed_z,\
     placed_qx,placed_qy,placed_qz,placed_qw";

/// `placement.csv` of a check in a trial: per placement its error, the time taken, how it was
/// confirmed, the calibration in force (empty without a registration), and both poses in the
/// mocap frame.
///
/// ```
/// use holospray_placement::report::{PLACEMENTS_HEADER, placements_csv};
/// assert_eq!(placements_csv(&[]), format!("{PLACEMENTS_HEADER}\n"));
/// ```
#[must_use]
pub fn placements_csv(placements: &[Placement]) -> String {
    let mut s = format!("{PLACEMENTS_HEADER}\n");
    for p in placements {
        let by = match p.confirmed_by {
            Confirmation::Hold => "hold",
            Confirmation::Button => "button",
        };
        s += &format!(
            "{},{},{},{},{by}",
            p.target, p.error.position_mm, p.error.angle_mrad, p.seconds
        );
        match &p.calibration {
            Some(c) => {
                s += &format!(",{},{},{},{}", c.pairs, c.residual_mm, c.residual_mrad, c.age_s)
            }
            None => s += ",,,,",
        }
        for v in pose7(&p.intended).iter().chain(&pose7(&p.placed)) {
            s += &format!(",{v}");
        }
        s.push('\n');
    }
    s
}

/// `summary.csv` of a check in a trial: the placements' mean, SD and 95 % interval, and the
/// verdict (one row; no row without placements).
#[must_use]
pub fn summary_csv(summary: Option<&Summary>) -> String {
    let mut s = String::from(
        "n,pos_mean_mm,pos_sd_mm,pos_ci95_low_mm,pos_ci95_high_mm,ang_mean_mrad,ang_sd_mrad,\
         ang_ci95_low_mrad,ang_ci95_high_mrad,threshold_mm,threshold_mrad,meets\n",
    );
    if let Some(m) = summary {
        let cell = |v: Option<f64>| v.map_or(String::new(), |x| format!("{x}"));
        let spread = |x: &Spread| {
            format!(
                "{},{},{},{}",
                x.mean,
                cell(x.sd),
                cell(x.ci95.map(|c| c[0])),
                cell(x.ci95.map(|c| c[1]))
            )
        };
        s += &format!(
            "{},{},{},{},{},{}\n",
            m.position_mm.n,
            spread(&m.position_mm),
            spread(&m.angle_mrad),
            m.threshold.mm,
            m.threshold.mrad,
            m.meets
        );
    }
    s
}
