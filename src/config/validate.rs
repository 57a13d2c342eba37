//! The checks of a configuration's values, each naming its field and what to change.

use super::*;

impl Config {
    /// Checks the values that would make a run meaningless, with what to change.
    pub fn validate(&self) -> Result<(), ConfigError> {
        let mut problems = Vec::new();
        if self.sim.seed > MAX_SEED {
            problems.push(format!(
                "sim.seed must be at most {MAX_SEED} (2^53 - 1) so that the files keep it exact \
                 (it is {})",
                self.sim.seed
            ));
        }
        let mut positive = |name: &str, v: f64| {
            if !(v.is_finite() && v > 0.0) {
                problems.push(format!("{name} must be a positive number (it is {v})"));
            }
        };
        positive("sim.timestep_hz", self.sim.timestep_hz);
        positive("sim.max_duration_s", self.sim.max_duration_s);
        positive("target.dose_ml_per_m2", self.target.dose_ml_per_m2 as f64);
        positive("nozzle.cone_half_angle_deg", self.nozzle.cone_half_angle_deg as f64);
        positive("nozzle.flow_rate_ml_per_s", self.nozzle.flow_rate_ml_per_s as f64);
        positive("nozzle.particle_rate_hz", self.nozzle.particle_rate_hz as f64);
        positive("nozzle.particle_speed_m_per_s", self.nozzle.particle_speed_m_per_s as f64);
        positive("nozzle.range_m", self.nozzle.range_m as f64);
        positive("nozzle.gantry_max_speed_m_per_s", self.nozzle.gantry_max_speed_m_per_s as f64);
        positive("mocap.rate_hz", self.mocap.rate_hz);
        positive("deposition.recast_tolerance_m", self.deposition.recast_tolerance_m as f64);
        positive("headset.rate_hz", self.headset.rate_hz);
        positive("calibration.max_gap_s", self.calibration.max_gap_s);
        positive("calibration.max_clock_offset_s", self.calibration.max_clock_offset_s);
        positive("calibration.filter_f", self.calibration.filter_f);
        positive("mocap.max_gap_s", self.mocap.max_gap_s);
        positive("assist.horizon_s", self.assist.horizon_s as f64);
        positive("assist.plan_step_s", self.assist.plan_step_s as f64);
        positive("view.aim_ahead_s", self.view.aim_ahead_s);
        positive("calibration.anchor_check_factor", self.calibration.anchor_check_factor);
        let pl = &self.placement;
        positive("placement.hold_s", pl.hold_s);
        positive("placement.hold_mm", pl.hold_mm);
        positive("placement.hold_mrad", pl.hold_mrad);
        positive("placement.threshold_mm", pl.threshold_mm);
        positive("placement.threshold_mrad", pl.threshold_mrad);
        for k in 0..3 {
            positive("placement.object_size_m", pl.object_size_m[k]);
        }
        let c = &self.calibration;
        if !(c.anchor_valid_s.is_finite() && c.anchor_valid_s >= 0.0) {
            problems.push(format!(
                "calibration.anchor_valid_s must be 0 (never restore) or a time in seconds (it is {})",
                c.anchor_valid_s
            ));
        }
        if !(c.anchor_check_min_mm.is_finite() && c.anchor_check_min_mm >= 0.0) {
            problems.push(format!(
                "calibration.anchor_check_min_mm must be 0 or more (it is {})",
                c.anchor_check_min_mm
            ));
        }
        if c.anchor_check_pairs < 3 {
            problems.push(format!(
                "calibration.anchor_check_pairs must be at least 3 (it is {})",
                c.anchor_check_pairs
            ));
        }
        if !(self.mocap.stale_pause_s.is_finite() && self.mocap.stale_pause_s >= 0.0) {
            problems.push(format!(
                "mocap.stale_pause_s must be 0 (never) or a time in seconds (it is {})",
                self.mocap.stale_pause_s
            ));
        }
        if pl.object.is_empty() || ["robot", "mannequin", "headset"].contains(&pl.object.as_str()) {
            problems.push(format!(
                "placement.object must name a body of its own, not empty nor robot, mannequin or \
                 headset (it is {:?})",
                pl.object
            ));
        }
        if pl.targets == 0 {
            problems.push("placement.targets must be at least 1".to_string());
        }
        for k in 0..3 {
            let (lo, hi) = (pl.volume_min_m[k], pl.volume_max_m[k]);
            if !(lo.is_finite() && hi.is_finite() && lo <= hi) {
                problems.push(format!(
                    "placement.volume_min_m[{k}] ({lo}) must not be above volume_max_m[{k}] ({hi})"
                ));
            }
        }
        let [b0, b1] = pl.placer_depth_bias_mm;
        let sds = [pl.placer_depth_sd_mm, pl.placer_lateral_sd_mm, pl.placer_rotation_sd_mrad];
        if !(b0.is_finite() && b1.is_finite() && b0 <= b1)
            || sds.iter().any(|v| v.is_nan() || *v < 0.0)
        {
            problems.push(
                "placement.placer_depth_bias_mm must be [low, high] with low ≤ high, and the \
                 placer's SDs 0 or more"
                    .to_string(),
            );
        }
        if let Some(v) = &self.lab.vrpn {
            for (name, x) in [
                ("lab.vrpn.max_speed_m_per_s", v.max_speed_m_per_s),
                ("lab.vrpn.max_turn_rad_per_s", v.max_turn_rad_per_s),
                ("lab.vrpn.relock_s", v.relock_s),
                ("lab.vrpn.max_backoff_s", v.max_backoff_s),
            ] {
                if !(x.is_finite() && x > 0.0) {
                    problems.push(format!("{name} must be a positive number (it is {x})"));
                }
            }
            if v.bodies.is_empty() {
                problems.push(
                    "lab.vrpn.bodies is empty: add [[lab.vrpn.bodies]] with body and tracker"
                        .into(),
                );
            }
            let mut seen = std::collections::HashSet::new();
            for b in &v.bodies {
                let object = self.placement.object.as_str();
                if !["robot", "mannequin", "headset", object].contains(&b.body.as_str()) {
                    problems.push(format!(
                        "lab.vrpn.bodies: body {:?} is not one of robot, mannequin, headset or \
                         the placement check's object ({object:?}, placement.object)",
                        b.body
                    ));
                }
                if !seen.insert(b.body.clone()) {
                    problems.push(format!("lab.vrpn.bodies: {} is given twice", b.body));
                }
                if b.tracker.is_empty() {
                    problems.push(format!("lab.vrpn.bodies: {} has no tracker name", b.body));
                }
                if !b.offset_m.iter().chain(&b.offset_deg).all(|x| x.is_finite()) {
                    problems.push(format!("lab.vrpn.bodies: {}'s offset is not finite", b.body));
                }
            }
        }
        if let Some(r) = &self.lab.robot
            && (r.port.is_empty() || r.baud == 0)
        {
            problems.push("lab.robot needs a port and a baud rate above 0".into());
        }
        if self.calibration.pairs < self.calibration.min_pairs {
            problems.push("calibration.pairs must be at least calibration.min_pairs".into());
        }
        if self.nozzle.cone_half_angle_deg >= 80.0 {
            problems.push("nozzle.cone_half_angle_deg must be below 80".into());
        }
        if self.nozzle.gantry_travel_m.is_nan() || self.nozzle.gantry_travel_m < 0.0 {
            problems.push("nozzle.gantry_travel_m must be zero or more".into());
        }
        if self.nozzle.particle_rate_hz > MAX_PARTICLE_RATE_HZ {
            problems.push(format!(
                "nozzle.particle_rate_hz must be at most {MAX_PARTICLE_RATE_HZ} (it is {}): more \
                 particles than that fill the memory, not the dose",
                self.nozzle.particle_rate_hz
            ));
        }
        if !(8..=4096).contains(&self.mannequin.atlas_size) {
            problems.push(format!(
                "mannequin.atlas_size must be between 8 and 4096 (it is {})",
                self.mannequin.atlas_size
            ));
        }
        for (name, v) in [
            ("calibration.drift_m_per_sqrt_s", self.calibration.drift_m_per_sqrt_s),
            ("calibration.drift_rad_per_sqrt_s", self.calibration.drift_rad_per_sqrt_s),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                problems
                    .push(format!("{name} must be zero (none) or a positive drift (it is {v})"));
            }
        }
        for (name, v) in [
            ("calibration.stop_at_mm", self.calibration.stop_at_mm),
            ("calibration.stop_at_mrad", self.calibration.stop_at_mrad),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                problems.push(format!("{name} must be zero (off) or a positive bound (it is {v})"));
            }
        }
        let r = &self.rerun;
        for (name, v) in [
            ("rerun.transforms_hz", r.transforms_hz),
            ("rerun.particles_hz", r.particles_hz),
            ("rerun.scalars_hz", r.scalars_hz),
            ("rerun.dose_hz", r.dose_hz),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                problems.push(format!("{name} must be zero (off) or a positive rate (it is {v})"));
            }
        }
        for (name, v) in [("rerun.batch_s", r.batch_s), ("rerun.file_batch_s", r.file_batch_s)] {
            if !(v.is_finite() && v > 0.0) {
                problems.push(format!("{name} must be a positive number of seconds (it is {v})"));
            }
        }
        if !self.headset.fov_deg.iter().all(|a| a.is_finite() && *a > 1.0 && *a < 179.0) {
            problems.push(format!(
                "headset.fov_deg must be two angles between 1 and 179 degrees (it is {:?})",
                self.headset.fov_deg
            ));
        }
        if self.calibration.filter_f > 1.0 {
            problems.push("calibration.filter_f must be at most 1".into());
        }
        if self.assist.candidates < 2
            || self.assist.plan_rings == 0
            || self.assist.plan_per_ring == 0
        {
            problems.push("assist.candidates must be at least 2, assist.plan_rings and assist.plan_per_ring at least 1".into());
        }
        if !(0.0..1.0).contains(&self.assist.hysteresis) {
            problems.push("assist.hysteresis must be in [0, 1)".into());
        }
        if !(self.assist.overdose_weight >= 1.0 && self.assist.overdose_weight.is_finite()) {
            problems.push(
                "assist.overdose_weight must be a number of at least 1 (1: the plain predicted \
                 gain)"
                    .into(),
            );
        }
        if self.spray_model.rings == 0 || self.spray_model.per_ring == 0 {
            problems.push("spray_model.rings and spray_model.per_ring must be at least 1".into());
        }
        let p = &self.participant;
        for (name, r) in [
            ("participant.speed_m_per_s", p.speed_m_per_s),
            ("participant.standoff_m", p.standoff_m),
            ("participant.pass_spacing_m", p.pass_spacing_m),
            ("participant.reaction_time_s", p.reaction_time_s),
            ("participant.tremor_amplitude_m", p.tremor_amplitude_m),
            ("participant.wander_m", p.wander_m),
            (
                "participant.anticipation_error_s",
                [0.0, p.anticipation_error_s[1] - p.anticipation_error_s[0]],
            ),
            ("participant.done_fraction", p.done_fraction),
            ("participant.start_delay_s", p.start_delay_s),
        ] {
            if !(r[0].is_finite() && r[1].is_finite() && r[0] >= 0.0 && r[0] <= r[1]) {
                problems.push(format!(
                    "{name} must be two numbers [low, high] with 0 <= low <= high (it is {r:?})"
                ));
            }
        }
        if p.speed_m_per_s[0] <= 0.0 || p.standoff_m[0] <= 0.0 || p.pass_spacing_m[0] <= 0.0 {
            problems.push(
                "participant speed, standoff and pass spacing must be above zero".to_string(),
            );
        }
        if problems.is_empty() {
            Ok(())
        } else {
            Err(ConfigError(format!("invalid configuration: {}", problems.join("; "))))
        }
    }
}
