//! The researcher's panels (egui): the trial (participant, pattern, seed, mode; start, stop,
//! pause), its state and metrics, the calibration, live plots of score, coverage and MSE.

use crate::runner::TrialRunner;
use crate::shared::{DeskControls, PANEL_WIDTH, PLOTS_HEIGHT, PointerOverUi, Shown, ViewCamera};
use bevy::prelude::*;
use bevy_egui::{EguiContexts, egui};
use egui_plot::{Legend, Line, Plot, PlotPoints};
use holospray::components::*;

/// The panel's editable trial setup (applied by "new trial").
#[derive(Resource, Debug, Clone)]
pub(crate) struct Draft {
    pub participant: u32,
    pub pattern: String,
    pub seed: u64,
    pub seed_text: String,
    pub driver: crate::Driver,
    /// The recording to open as a replay source.
    pub replay_path: String,
}

pub(crate) fn panels(
    mut contexts: EguiContexts,
    mut runner: NonSendMut<TrialRunner>,
    mut draft: ResMut<Draft>,
    mut camera: ResMut<ViewCamera>,
    mut over_ui: ResMut<PointerOverUi>,
    mut desk: ResMut<DeskControls>,
    shown: Res<Shown>,
    mut study: Option<NonSendMut<crate::study::StudySession>>,
    time: Res<Time<Real>>,
    mut frame_ms: Local<f64>,
) -> Result {
    // The window's frame time, smoothed over about 30 frames.
    let ms = time.delta_secs_f64() * 1e3;
    *frame_ms = if *frame_ms == 0.0 { ms } else { *frame_ms + (ms - *frame_ms) / 30.0 };
    let ctx = contexts.ctx_mut()?.clone();
    // egui 0.36 panels are shown inside a Ui: one over the whole window, in the background.
    let mut root = egui::Ui::new(
        ctx.clone(),
        "mirror".into(),
        egui::UiBuilder::new().layer_id(egui::LayerId::background()).max_rect(ctx.viewport_rect()),
    );
    // The TLX form's window, when open (the 3D view leaves the mouse to it too).
    let mut form: Option<egui::Rect> = None;
    let left = egui::Panel::left("holospray")
        .exact_size(PANEL_WIDTH)
        .resizable(false)
        .show(&mut root, |ui| {
            egui::ScrollArea::vertical().show(ui, |ui| {
                ui.heading("holospray mirror");
                let keys = !over_ui.keyboard;
                if let Some(s) = study.as_deref_mut() {
                    form = study_panel(ui, s, &mut runner, keys);
                } else {
                    source(ui, &mut runner, &mut draft);
                    ui.separator();
                    trial_controls(ui, &mut runner, &mut draft);
                }
                ui.separator();
                if runner.is_desk_trial() {
                    desk_controls(ui, &mut desk);
                    ui.separator();
                }
                // The check, when it runs, is the task at hand: first.
                if placement(ui, &mut runner, over_ui.keyboard) {
                    ui.separator();
                }
                // A study between its trials shows an app nobody scores: its metrics say nothing.
                let scored = study.as_deref().is_none_or(|s| s.running());
                status(ui, &runner, *frame_ms, scored);
                ui.separator();
                if calibration(ui, &runner, shown.headset_marker.is_some(), over_ui.keyboard) {
                    // A new walk, at once: the registration in force is dropped (in a study,
                    // the session accepts the new one and records it with the trials after).
                    match study.as_deref_mut() {
                        Some(s) => s.recalibrate(&mut runner),
                        None => {
                            runner.app.world_mut().write_message(Recalibrate);
                        }
                    }
                }
                ui.separator();
                headset_link(ui, &runner);
                lab_links(ui, &runner);
                ui.label(egui::RichText::new("View").strong());
                ui.horizontal(|ui| {
                    ui.selectable_value(&mut *camera, ViewCamera::Orbit, "orbit");
                    let registered = runner
                        .world()
                        .get_resource::<WorldAlignment>()
                        .is_some_and(|a| a.t_ho.is_some());
                    ui.add_enabled_ui(registered, |ui| {
                        ui.selectable_value(
                            &mut *camera,
                            ViewCamera::Headset,
                            "through the headset",
                        )
                        .on_disabled_hover_text("the headset is not registered yet");
                    });
                });
                ui.small("orbit: left drag turns, right drag pans, wheel zooms");
            });
        })
        .response
        .rect;
    let bottom = egui::Panel::bottom("plots")
        .exact_size(PLOTS_HEIGHT)
        .resizable(false)
        .show(&mut root, |ui| {
            plots(ui, &runner);
        })
        .response
        .rect;
    // The orbit camera takes the mouse only outside the panels (and not while egui drags).
    let pointer = ctx.pointer_latest_pos();
    over_ui.pointer = pointer.is_some_and(|p| {
        left.contains(p) || bottom.contains(p) || form.is_some_and(|f| f.contains(p))
    }) || ctx.egui_is_using_pointer();
    over_ui.keyboard = ctx.egui_wants_keyboard_input();
    Ok(())
}

fn source(ui: &mut egui::Ui, runner: &mut TrialRunner, draft: &mut Draft) {
    use crate::runner::TrialSource;
    if runner.sources.is_some() {
        ui.label(egui::RichText::new("Source").strong());
        ui.horizontal(|ui| {
            let simulated = runner.source == TrialSource::Simulated;
            if ui.selectable_label(simulated, "simulated").clicked() && !simulated {
                let _ = runner.set_source(TrialSource::Simulated);
            }
            let live = runner.source == TrialSource::Live;
            if ui
                .selectable_label(live, "live")
                .on_hover_text("the lab's motion capture (VRPN) and robot: the [lab] of --config")
                .clicked()
                && !live
            {
                let _ = runner.set_source(TrialSource::Live);
            }
        });
        ui.horizontal(|ui| {
            ui.label("replay");
            ui.add(
                egui::TextEdit::singleline(&mut draft.replay_path)
                    .hint_text("trial.mcap")
                    .desired_width(170.0),
            );
            let path = draft.replay_path.trim().to_string();
            if ui.add_enabled(!path.is_empty(), egui::Button::new("open")).clicked() {
                let _ = runner.set_source(TrialSource::Replay(path.into()));
            }
        });
    }
    let s = &runner.setup;
    match &runner.source {
        crate::runner::TrialSource::Simulated => ui.label(match s.driver {
            crate::Driver::Participant => format!(
                "showing: simulated participant {} (seed {}), pattern {}",
                s.participant + 1,
                s.seed,
                s.pattern
            ),
            crate::Driver::Desk => {
                format!("showing: driven from the desk (seed {}), pattern {}", s.seed, s.pattern)
            }
        }),
        crate::runner::TrialSource::Live => {
            ui.label(format!("showing: live from the lab's hardware, pattern {}", s.pattern))
        }
        crate::runner::TrialSource::Replay(path) => ui.label(format!(
            "showing: replay of {} (participant {}, pattern {}, seed {})",
            path.display(),
            s.participant + 1,
            s.pattern,
            s.seed
        )),
    };
}

fn trial_controls(ui: &mut egui::Ui, runner: &mut TrialRunner, draft: &mut Draft) {
    ui.label(egui::RichText::new("Trial").strong());
    // The mode: switched in the running trial, from the next step.
    let current = runner.mode();
    let mut chosen = current.clone();
    egui::ComboBox::from_label("assistance mode").selected_text(&chosen).show_ui(ui, |ui| {
        for m in runner.modes() {
            ui.selectable_value(&mut chosen, m.name.clone(), &m.name).on_hover_text(&m.description);
        }
    });
    if chosen != current {
        let _ = runner.set_mode(&chosen);
    }
    let simulated = runner.source == crate::runner::TrialSource::Simulated;
    ui.add_enabled_ui(simulated, |ui| {
        ui.horizontal(|ui| {
            ui.label("participant");
            // Shown from 1, as everywhere else; kept from 0.
            let index = &mut draft.participant;
            ui.add(
                egui::DragValue::from_get_set(|v| {
                    if let Some(v) = v {
                        *index = (v.round().max(1.0) as u32) - 1;
                    }
                    f64::from(*index + 1)
                })
                .range(1..=1000),
            );
            ui.label("seed");
            // Text, not a drag value: a drag value rounds through its own float steps.
            let r = ui.add(egui::TextEdit::singleline(&mut draft.seed_text).desired_width(150.0));
            match holospray::config::parse_seed(&draft.seed_text) {
                Ok(s) => draft.seed = s,
                Err(e) => {
                    r.on_hover_text(e);
                }
            }
        });
        egui::ComboBox::from_label("pattern").selected_text(&draft.pattern).show_ui(ui, |ui| {
            for p in ["area", "strips", "islands"] {
                ui.selectable_value(&mut draft.pattern, p.to_string(), p);
            }
        });
        ui.horizontal(|ui| {
            ui.label("robot driven by");
            match &runner.source {
                crate::runner::TrialSource::Simulated => {
                    ui.selectable_value(
                        &mut draft.driver,
                        crate::Driver::Participant,
                        "participant",
                    )
                    .on_hover_text("the simulated participant");
                    ui.selectable_value(&mut draft.driver, crate::Driver::Desk, "you")
                        .on_hover_text("the mouse and keyboard, from the next trial");
                }
                // Not a choice here: say who it is.
                crate::runner::TrialSource::Live => {
                    ui.label("the person holding it (live motion capture)");
                }
                crate::runner::TrialSource::Replay(_) => {
                    ui.label("the recorded motion");
                }
            }
        });
    });
    ui.horizontal(|ui| {
        if ui
            .button("new trial")
            .on_hover_text("stop this trial and start one from the settings above")
            .clicked()
        {
            let mut setup = runner.setup.clone();
            setup.participant = draft.participant;
            setup.pattern = draft.pattern.clone();
            setup.seed = draft.seed;
            setup.driver = draft.driver;
            let _ = runner.restart(setup);
        }
        let running = runner.phase() == TrialPhase::Running;
        if ui.add_enabled(running, egui::Button::new("stop")).clicked() {
            runner.stop();
        }
        if runner.is_real_time() {
            // The world goes on: the trial keeps stepping and recording its inputs, its valve
            // shut and its scored time standing, as the study's pause.
            let paused = runner.world().get_resource::<TrialState>().is_some_and(|s| s.paused);
            let label = if paused { "resume" } else { "pause (valve shut)" };
            if ui.add_enabled(running, egui::Button::new(label)).clicked()
                && let Some(mut s) = runner.app.world_mut().get_resource_mut::<TrialState>()
            {
                s.paused = !paused;
            }
        } else {
            let label = if runner.paused { "resume" } else { "pause" };
            if ui.button(label).clicked() {
                runner.paused = !runner.paused;
            }
        }
    });
    // Real inputs come at the wall clock's pace: no speed to choose.
    if !runner.is_real_time() {
        ui.horizontal(|ui| {
            ui.label("speed");
            ui.add(egui::Slider::new(&mut runner.speed, 0.1..=4.0).logarithmic(true).suffix("×"));
        });
    }
    if let Some(m) = &runner.message {
        ui.colored_label(egui::Color32::from_rgb(230, 120, 90), m);
    }
}

fn desk_controls(ui: &mut egui::Ui, desk: &mut DeskControls) {
    use holospray_sim::desk::{MAX_TILT, STANDOFF_RANGE};
    ui.label(egui::RichText::new("Driving the robot").strong());
    ui.small(
        "point at the mannequin (no button held); Space or the button below sprays; \
         Q / E stand-off; arrow keys tilt; R straightens",
    );
    let mut cm = desk.standoff_m * 100.0;
    let range = STANDOFF_RANGE[0] * 100.0..=STANDOFF_RANGE[1] * 100.0;
    ui.add(egui::Slider::new(&mut cm, range).text("stand-off").suffix(" cm"));
    desk.standoff_m = cm / 100.0;
    let max = MAX_TILT.to_degrees();
    for (i, name) in ["tilt up", "tilt right"].into_iter().enumerate() {
        let mut deg = desk.tilt[i].to_degrees();
        ui.add(egui::Slider::new(&mut deg, -max..=max).text(name).suffix("°"));
        desk.tilt[i] = deg.to_radians();
    }
    ui.horizontal(|ui| {
        let spraying = desk.trigger();
        let button = egui::Button::new(if spraying { "spraying…" } else { "hold to spray" })
            .selected(spraying);
        let r = ui.add(button);
        desk.button = r.is_pointer_button_down_on();
        ui.label(match (desk.aim, desk.hovering) {
            (None, _) => "point at the mannequin",
            (Some(_), true) => "aiming",
            (Some(_), false) => "holding the last aim",
        });
    });
}

/// The trial's state; `scored`: its time and metrics (not for a study's app between trials,
/// where only the tracking and the frame are shown).
fn status(ui: &mut egui::Ui, runner: &TrialRunner, frame_ms: f64, scored: bool) {
    let world = runner.world();
    let score = world.resource::<TaskScore>();
    let last = score.series.last().copied();
    let ledger = world.resource::<VolumeLedger>();
    let state = world.resource::<TrialState>();
    let phase = match state.phase {
        TrialPhase::Running if state.paused => "running, paused: scored time stands",
        TrialPhase::Running => "running",
        TrialPhase::Draining => "stopped, particles landing",
        TrialPhase::Finished => "finished",
    };
    ui.label(egui::RichText::new("State").strong());
    egui::Grid::new("status").num_columns(2).show(ui, |ui| {
        if !scored {
            ui.label("trial");
            ui.label("none running (between steps)");
            ui.end_row();
        }
        if scored {
            ui.label("time");
            ui.label(format!("{:.1} s ({phase})", runner.t()));
            ui.end_row();
            if runner.behind {
                ui.label("");
                ui.colored_label(egui::Color32::YELLOW, "slower than real time");
                ui.end_row();
            }
            ui.label("score");
            ui.label(last.map(|s| format!("{:.3}", s.score)).unwrap_or_default());
            ui.end_row();
            ui.label("coverage");
            ui.label(last.map(|s| format!("{:.1} %", s.coverage * 100.0)).unwrap_or_default());
            ui.end_row();
            ui.label("MSE (bbox)");
            ui.label(last.map(|s| format!("{:.3}", s.mse_bbox)).unwrap_or_default());
            ui.end_row();
            ui.label("liquid");
            ui.label(format!(
                "{:.3} mL emitted, {:.3} mL landed",
                ledger.emitted, ledger.deposited
            ));
            ui.end_row();
            ui.label("valve open");
            ui.label(format!("{:.1} s", ledger.valve_open_s));
            ui.end_row();
        }
        // The motion capture: a stale body is held where it was last seen (a stale robot's
        // valve is shut).
        if let Some(mut q) = world.try_query::<(&TrackedBody, &Tracking)>() {
            let mut bodies: Vec<_> =
                q.iter(world).map(|(b, t)| (b.id, b.name.clone(), *t)).collect();
            bodies.sort_by_key(|b| b.0);
            // On the motion capture, the bodies none of its trackers follow (a mannequin on a
            // stand) stay where the configuration puts them.
            let followed = world.get_resource::<holospray_lab::VrpnState>().map(|v| &v.bodies);
            for (_, name, t) in bodies {
                let unfollowed = followed.is_some_and(|f| !f.contains(&name));
                ui.label(&name);
                let drops = if t.dropouts > 0 {
                    format!(" ({} drop-outs)", t.dropouts)
                } else {
                    String::new()
                };
                if unfollowed && t.last_sample_t.is_none() {
                    ui.label("fixed (no tracker)");
                } else if t.stale && t.last_sample_t.is_none() {
                    ui.colored_label(egui::Color32::from_rgb(255, 90, 70), "STALE: no sample yet");
                } else if t.stale {
                    ui.colored_label(
                        egui::Color32::from_rgb(255, 90, 70),
                        format!("STALE: not tracked{drops}"),
                    );
                } else {
                    ui.label(format!("tracked{drops}"));
                }
                ui.end_row();
            }
        }
        ui.label("frame");
        ui.label(format!(
            "{frame_ms:.1} ms ({:.0} fps), {} steps",
            1e3 / frame_ms.max(1e-3),
            runner.last_steps
        ));
        ui.end_row();
    });
}

/// The calibration's state; whether the researcher asked for a new walk (the button, or C).
fn calibration(
    ui: &mut egui::Ui,
    runner: &TrialRunner,
    has_headset: bool,
    keyboard_taken: bool,
) -> bool {
    ui.label(egui::RichText::new("Calibration").strong());
    let alignment = runner.world().get_resource::<WorldAlignment>();
    let Some(a) = alignment.filter(|_| has_headset) else {
        ui.label("no headset in this trial");
        return false;
    };
    let q = &a.quality;
    let stop_mm =
        runner.world().get_resource::<RunConfig>().map_or(0.0, |c| c.0.calibration.stop_at_mm);
    let progress = |ui: &mut egui::Ui, pairs: usize, target: usize| {
        let f = pairs as f32 / target.max(1) as f32;
        let mut text = format!("{pairs} / {target} pairs");
        if stop_mm > 0.0 {
            text += &match q.bound_mm {
                Some(b) => format!(" · 95 % bound {b:.1} mm, stops under {stop_mm:.1}"),
                None => format!(" · stops when the 95 % bound is under {stop_mm:.1} mm"),
            };
        }
        ui.add(egui::ProgressBar::new(f.min(1.0)).text(text));
    };
    match &a.status {
        CalibrationStatus::Idle => {
            ui.label("waiting for the headset");
        }
        CalibrationStatus::Collecting { pairs, target } => {
            ui.label("collecting pose pairs (the wearer walks, turning the head)");
            progress(ui, *pairs, *target);
        }
        CalibrationStatus::Refused { message, pairs, target } => {
            ui.colored_label(egui::Color32::from_rgb(230, 120, 90), message);
            progress(ui, *pairs, *target);
        }
        CalibrationStatus::Tracking { samples } => {
            ui.label(format!("tracking the drift ({samples} samples through the filter)"));
        }
        CalibrationStatus::Checking { pairs, target } => {
            ui.label("checking the registration kept with the headset's anchor");
            progress(ui, *pairs, *target);
        }
    }
    if a.t_ho.is_some() {
        ui.label(format!(
            "solved from {} pairs ({} inliers): residual {:.1} mm, {:.1} mrad",
            q.pairs, q.inliers, q.residual_mm, q.residual_mrad
        ));
        if let (Some(p), Some(b)) = (q.predicted_mm, q.bound_mm) {
            ui.label(format!("predicted hologram error {p:.1} mm (95 % under {b:.1} mm)"));
        }
        if let Some(e) = q.error_mm {
            ui.label(format!("hologram error against the simulation's truth: {e:.1} mm"));
        }
    }
    let button = ui
        .button("Recalibrate (C)")
        .on_hover_text(
            "drop the registration and walk again (the headset was refitted, or drifted)",
        )
        .clicked();
    button || (!keyboard_taken && ui.input(|i| i.key_pressed(egui::Key::C)))
}

/// The placement check, when the trial runs it: the target on show, each placement's error,
/// the running mean ± SD and the verdict; a button (or P) confirms. Whether it was shown.
fn placement(ui: &mut egui::Ui, runner: &mut TrialRunner, keyboard_taken: bool) -> bool {
    let Some(check) = runner.world().get_resource::<holospray_placement::PlacementCheck>() else {
        return false;
    };
    let red = egui::Color32::from_rgb(255, 90, 70);
    let green = egui::Color32::from_rgb(110, 210, 120);
    ui.label(egui::RichText::new("Placement check").strong());
    let r = &check.routine;
    let still = runner.world().resource::<RunConfig>().0.placement.hold_s;
    match r.shown() {
        Some((n, _)) => {
            ui.label(format!(
                "target {n} of {}: into the magenta box, then {still:.1} s still",
                r.len()
            ));
        }
        None if r.done() => {
            ui.label(format!("all {} targets placed", r.len()));
        }
        None if !check.started() => {
            ui.label("starts once the headset is registered");
        }
        None => {
            ui.label("stopped");
        }
    }
    if !r.placements.is_empty() {
        egui::Grid::new("placements").num_columns(4).striped(true).show(ui, |ui| {
            for h in ["target", "mm", "mrad", "s"] {
                ui.label(egui::RichText::new(h).small());
            }
            ui.end_row();
            // The last few: the panel is short.
            for p in r.placements.iter().rev().take(3).rev() {
                ui.label(format!("{}", p.target));
                ui.label(format!("{:.1}", p.error.position_mm));
                ui.label(format!("{:.1}", p.error.angle_mrad));
                ui.label(format!("{:.1}", p.seconds));
                ui.end_row();
            }
        });
    }
    if let Some(s) = check.summary() {
        let sd = |x: Option<f64>| x.map_or(String::new(), |v| format!(" ± {v:.1}"));
        ui.label(format!(
            "mean {:.1}{} mm, {:.1}{} mrad",
            s.position_mm.mean,
            sd(s.position_mm.sd),
            s.angle_mrad.mean,
            sd(s.angle_mrad.sd)
        ));
        let (text, colour) = if s.meets { ("within", green) } else { ("NOT within", red) };
        ui.colored_label(
            colour,
            format!("{text} the threshold of {} mm / {} mrad", s.threshold.mm, s.threshold.mrad),
        );
    }
    if let Some((_, why)) = check.refused.last() {
        ui.colored_label(red, why);
    }
    let can = r.shown().is_some();
    let pressed = ui
        .add_enabled(can, egui::Button::new("Confirm placement (P)"))
        .on_disabled_hover_text("no target is shown")
        .clicked();
    let key = !keyboard_taken && ui.input(|i| i.key_pressed(egui::Key::P));
    if pressed || key {
        // A key with no target shown goes through too: the check refuses it and says why.
        runner.app.world_mut().write_message(ConfirmPlacement);
    }
    true
}

/// The lab's hardware links of a live trial: the motion capture's connection and counts, the
/// robot's port, commands and refused frames; each link's last log line.
fn lab_links(ui: &mut egui::Ui, runner: &TrialRunner) {
    let world = runner.world();
    let red = egui::Color32::from_rgb(255, 90, 70);
    if let Some(v) = world.get_resource::<holospray_lab::VrpnState>() {
        let s = v.link.stats();
        ui.label(egui::RichText::new("Motion capture (VRPN)").strong());
        let line = format!("{} ({} connection(s))", v.link.config.server, s.connections);
        if s.connected {
            ui.label(format!("connected to {line}"));
        } else {
            ui.colored_label(red, format!("not connected: {line}"));
        }
        ui.label(format!(
            "{} reports kept; dropped: {} jumps, {} invalid",
            s.reports_kept, s.dropped_jumps, s.dropped_invalid
        ));
        if let Some((t, l)) = s.log.last() {
            ui.label(format!("{t:.1} s: {l}"));
        }
        ui.separator();
    }
    if let Some(r) = world.get_resource::<holospray_lab::RobotLinkState>() {
        let s = r.link.stats();
        ui.label(egui::RichText::new("Robot link").strong());
        if s.connected {
            ui.label(format!("{} open", r.link.port));
        } else {
            ui.colored_label(red, format!("{} not open", r.link.port));
        }
        ui.label(format!(
            "{} commands, {} states, {} frames refused, {} heartbeat trips",
            s.commands_sent, s.states_in, s.rejected, s.heartbeat_trips
        ));
        if let Some((t, l)) = s.log.last() {
            ui.label(format!("{t:.1} s: {l}"));
        }
        ui.separator();
    }
}

/// The headset links of the trial: the WebXR page's URL with its QR code and its clients;
/// hl2ss's head poses and connection log.
fn headset_link(ui: &mut egui::Ui, runner: &TrialRunner) {
    let world = runner.world();
    if let Some(link) = world.get_resource::<holospray_headset::HeadsetLink>() {
        ui.label(egui::RichText::new("Headset link").strong())
            .on_hover_text(link.transport.describe());
        let url = link.url();
        if let Some(url) = &url {
            ui.label(url).on_hover_text("open this in the headset's browser");
        }
        // The QR code with the link's counts beside it.
        ui.horizontal(|ui| {
            if let Some((side, dark)) = url.as_deref().and_then(holospray_headset::qr_modules) {
                let module = 3.0;
                let quiet = 4.0 * module;
                let size = egui::vec2(1.0, 1.0) * (side as f32 * module + 2.0 * quiet);
                let (rect, _) = ui.allocate_exact_size(size, egui::Sense::hover());
                let painter = ui.painter_at(rect);
                painter.rect_filled(rect, 0.0, egui::Color32::WHITE);
                for (k, &d) in dark.iter().enumerate() {
                    if d {
                        let (x, y) = ((k % side) as f32, (k / side) as f32);
                        let min = rect.min + egui::vec2(quiet + x * module, quiet + y * module);
                        painter.rect_filled(
                            egui::Rect::from_min_size(min, egui::vec2(module, module)),
                            0.0,
                            egui::Color32::BLACK,
                        );
                    }
                }
            }
            let clients = link.transport.clients().len();
            ui.vertical(|ui| {
                ui.label(format!("{clients} connected"));
                ui.label(format!("{} poses from the headset", link.poses_in));
                ui.label(format!("{:.1} MB sent", link.transport.bytes_sent() as f64 / 1e6));
            });
        });
        // What the page entered (mode, blend, reference space), or why it cannot.
        if let Some(session) = &link.session {
            let text = session.to_string();
            let text = if session.mode.is_none() {
                egui::RichText::new(text).color(egui::Color32::from_rgb(230, 120, 60))
            } else {
                egui::RichText::new(text)
            };
            ui.label(text);
        }
        ui.separator();
    }
    if let Some(h) = world.get_resource::<holospray_headset::Hl2ssState>() {
        ui.label(egui::RichText::new("Headset (hl2ss)").strong());
        let s = h.link.stats();
        if let Some(v) = &s.version {
            ui.label(format!("hl2ss {v}"));
        }
        if let Some(why) = &s.stopped {
            ui.colored_label(egui::Color32::from_rgb(220, 60, 60), why);
        }
        ui.label(format!(
            "{} head poses; {} objects shown ({} patches); {} display lists",
            h.heads_in, s.objects, s.patches, s.display_lists
        ));
        let failed = s.failures();
        let text = format!("{failed} failed results");
        if failed > 0 {
            let detail: Vec<String> = s.failed.iter().map(|(k, n)| format!("{k}: {n}")).collect();
            ui.colored_label(egui::Color32::from_rgb(220, 160, 40), text)
                .on_hover_text(detail.join("\n"));
        } else {
            ui.label(text);
        }
        ui.label(format!(
            "textures on the headset {:.1} of {:.0} MiB{}",
            s.texture_bytes as f64 / (1u64 << 20) as f64,
            s.texture_budget_bytes as f64 / (1u64 << 20) as f64,
            if s.atlas_over_budget { " (atlas hidden)" } else { "" }
        ));
        if let Some((_, last)) = h.log.last() {
            ui.small(last);
        }
        ui.separator();
    }
}

fn plots(ui: &mut egui::Ui, runner: &TrialRunner) {
    let series = &runner.world().resource::<TaskScore>().series;
    // metrics.json's 10 samples a second and the newest; a plot needs a few hundred at most.
    let (sampled, last) = (series.sampled(), series.last());
    let every = (sampled.len() / 600).max(1);
    let tail = last.filter(|l| sampled.last().is_none_or(|s| s.t < l.t));
    let pick = |f: fn(&ScoreSample) -> f64| -> PlotPoints {
        sampled.iter().step_by(every).chain(tail).map(|s| [s.t, f(s)]).collect()
    };
    Plot::new("score")
        .legend(Legend::default())
        .allow_drag(false)
        .allow_zoom(false)
        .allow_scroll(false)
        .x_axis_label("s")
        .show(ui, |p| {
            p.line(Line::new("score", pick(|s| s.score)));
            p.line(Line::new("coverage", pick(|s| s.coverage)));
            p.line(Line::new("MSE (bbox)", pick(|s| s.mse_bbox)));
        });
}

/// The study session's panel: where it is, what the wearer is told, the step's controls and
/// the researcher's (pause, resume, abort, redo, note); the step's screen (participant form,
/// instruction, break, NASA-TLX) in a window of its own, whose rectangle is returned. With
/// `keys` (no text field has the keyboard): Enter does the step's main action (submit, accept,
/// go on, start), Y / N answer consent, 1 / 2 the TLX's next unanswered pair.
fn study_panel(
    ui: &mut egui::Ui,
    s: &mut crate::study::StudySession,
    runner: &mut TrialRunner,
    keys: bool,
) -> Option<egui::Rect> {
    use holospray::domain::session::{AttemptStatus, Step, describe};
    let red = egui::Color32::from_rgb(255, 90, 70);
    let key = |ui: &egui::Ui, k: egui::Key| keys && ui.input(|i| i.key_pressed(k));
    ui.label(egui::RichText::new("Study session").strong());
    let (cursor, steps, scored, planned) = {
        let session = s.session();
        let scored = session
            .attempts
            .iter()
            .filter(|a| {
                matches!(session.steps[a.step], Step::Trial { .. })
                    && matches!(a.status, AttemptStatus::Finished | AttemptStatus::Aborted)
            })
            .count();
        (session.cursor, session.steps.len(), scored, session.plan.len())
    };
    ui.add(
        egui::ProgressBar::new(cursor as f32 / steps.max(1) as f32)
            .text(format!("step {} of {steps} · {scored} of {planned} scored trials", cursor + 1)),
    );
    let step = s.current();
    match &step {
        Some(st) => ui.label(egui::RichText::new(format!("now: {}", describe(st))).strong()),
        None => ui.label(egui::RichText::new("the session is over").strong()),
    };
    let mut screen = None;
    match &step {
        Some(Step::Participant { participant }) => {
            screen = person_window(ui.ctx(), s, *participant, keys);
        }
        Some(Step::Calibration { .. }) if !s.has_headset() => {
            ui.label("no headset in this session's trials: nothing to calibrate");
            if ui.button("go on (Enter)").clicked() || key(ui, egui::Key::Enter) {
                let _ = s.go_on(true);
            }
        }
        Some(Step::Calibration { .. }) => {
            ui.label("fit the headset; the wearer walks and turns the head (below: the pairs)");
            let solved = s.solved(runner);
            ui.horizontal(|ui| {
                let accept = ui
                    .add_enabled(solved, egui::Button::new("accept the calibration (Enter)"))
                    .on_disabled_hover_text("the walk has not solved yet");
                if accept.clicked() || (solved && key(ui, egui::Key::Enter)) {
                    let _ = s.accept(runner);
                }
            });
        }
        Some(Step::Placement { .. }) => {
            if s.shown == crate::study::Shown::Check {
                ui.label("the placement check is under way (below)");
                if ui.button("done: save the check and go on (Enter)").clicked()
                    || key(ui, egui::Key::Enter)
                {
                    let _ = s.check_done(runner);
                }
            } else {
                ui.label("the calibration is accepted: check the hologram's placement?");
                ui.horizontal(|ui| {
                    if ui.button("run the placement check").clicked() {
                        s.check(runner);
                    }
                    if ui.button("skip it (Enter)").clicked() || key(ui, egui::Key::Enter) {
                        let _ = s.go_on(true);
                    }
                });
            }
        }
        Some(Step::Instruction { mode, .. }) => {
            let text = s.instruction().unwrap_or_default();
            screen = screen_window(
                ui.ctx(),
                &format!("Instructions: {mode}"),
                &text,
                || {
                    let _ = s.go_on(false);
                },
                keys,
            );
        }
        Some(Step::Break { participant }) => {
            let last =
                s.session().steps.get(cursor + 1).is_none_or(|n| n.participant() != *participant);
            let text = if last {
                "That was the last mode: thank the participant, take the headset off."
            } else {
                "A break before the next mode: the participant rests, the headset may come off."
            };
            screen = screen_window(
                ui.ctx(),
                "Break",
                text,
                || {
                    let _ = s.go_on(false);
                },
                keys,
            );
        }
        Some(Step::Tlx { participant, mode }) => {
            ui.colored_label(egui::Color32::YELLOW, format!("the NASA-TLX for {mode} is open"));
            screen = tlx_window(ui.ctx(), s, *participant, mode, keys);
        }
        Some(st) if st.is_trial() => {
            if let crate::study::Shown::Run(name) = &s.shown {
                let name = name.clone();
                let paused = s.session().paused();
                let what = match s.ending() {
                    Some(crate::study::Ending::Abort) => "stopping: to be kept as aborted",
                    Some(crate::study::Ending::Redo) => "stopping: to be run again",
                    None if paused => "PAUSED (valve shut)",
                    None => "running",
                };
                // The buttons first: they stay where they are as the lines below change.
                ui.horizontal(|ui| {
                    let stopping = s.ending().is_some();
                    ui.add_enabled_ui(!stopping, |ui| {
                        if ui.button(if paused { "resume" } else { "pause" }).clicked() {
                            s.pause_or_resume(runner);
                        }
                        if ui
                            .button("abort")
                            .on_hover_text("stop it; it is kept with its stop reason")
                            .clicked()
                        {
                            s.abort(runner);
                        }
                        if ui
                            .button("redo")
                            .on_hover_text("stop it and run it again; it is kept as superseded")
                            .clicked()
                        {
                            s.redo(runner);
                        }
                    });
                });
                ui.label(format!("{name}: {what}"));
                if s.recalibrating() {
                    ui.colored_label(
                        egui::Color32::YELLOW,
                        "recalibrating: the wearer walks; accepted once it solves",
                    );
                }
            } else {
                ui.horizontal(|ui| {
                    if ui.button("start the trial (Enter)").clicked() || key(ui, egui::Key::Enter) {
                        s.begin(runner);
                    }
                    let any = !s.session().attempts.is_empty();
                    if ui
                        .add_enabled(any, egui::Button::new("redo the last"))
                        .on_hover_text("run the last trial again; it is kept as superseded")
                        .clicked()
                    {
                        s.redo(runner);
                    }
                });
            }
        }
        _ => {}
    }
    let tracking_lost =
        runner.world().get_resource::<TrackingWatch>().is_some_and(|w| w.paused_trial);
    if tracking_lost && s.running() {
        ui.colored_label(red, "TRACKING LOST: the trial is paused");
    }
    if let Some(p) = runner.world().get_resource::<HeadsetPrompt>().and_then(|p| p.0.clone()) {
        ui.label(format!("in the headset: \u{201c}{p}\u{201d}"));
    }
    if !s.session().attempts.is_empty() {
        ui.horizontal(|ui| {
            ui.add(
                egui::TextEdit::singleline(&mut s.note)
                    .hint_text("a note on this trial")
                    .desired_width(210.0),
            );
            if ui.button("save note").clicked() {
                let _ = s.save_note();
            }
        });
    }
    if !runner.is_real_time() {
        ui.horizontal(|ui| {
            ui.label("speed");
            ui.add(egui::Slider::new(&mut runner.speed, 0.1..=4.0).logarithmic(true).suffix("×"));
        });
    }
    ui.checkbox(&mut s.auto_next, "go on by itself where no one needs to answer");
    ui.small(format!("files: {}", s.destination()));
    for tlx in &s.submitted {
        ui.small(format!(
            "TLX participant {} {}: {:.1}",
            tlx.participant + 1,
            tlx.mode,
            tlx.weighted
        ));
    }
    if let Some(m) = &s.message {
        ui.colored_label(egui::Color32::from_rgb(230, 120, 90), m);
    } else if let Some(n) = &s.notice {
        ui.colored_label(egui::Color32::from_rgb(110, 210, 120), n);
    }
    screen
}

/// Where the step's screen goes: the middle of the 3D view.
fn centred(title: impl Into<egui::WidgetText>) -> egui::Window<'static> {
    egui::Window::new(title)
        .collapsible(false)
        .resizable(false)
        .default_width(560.0)
        .anchor(egui::Align2::CENTER_CENTER, [PANEL_WIDTH / 2.0, -PLOTS_HEIGHT / 2.0])
}

/// A screen read to the participant, and a button (or Enter) that goes on.
fn screen_window(
    ctx: &egui::Context,
    title: &str,
    text: &str,
    go_on: impl FnOnce(),
    keys: bool,
) -> Option<egui::Rect> {
    let mut pressed = false;
    let r = centred(title.to_string()).show(ctx, |ui| {
        ui.label(egui::RichText::new(text).size(16.0));
        ui.separator();
        pressed = ui.button("go on (Enter)").clicked()
            || (keys && ui.input(|i| i.key_pressed(egui::Key::Enter)));
    });
    if pressed {
        go_on();
    }
    r.map(|r| r.response.rect)
}

/// The participant's details and consent.
fn person_window(
    ctx: &egui::Context,
    s: &mut crate::study::StudySession,
    participant: u32,
    keys: bool,
) -> Option<egui::Rect> {
    let title = format!("Participant {}", participant + 1);
    let mut submit = false;
    let r = centred(title).show(ctx, |ui| {
        let f = &mut s.person;
        egui::Grid::new("person").num_columns(2).show(ui, |ui| {
            ui.label("id (the lab's, not a name)");
            let id = ui.add(egui::TextEdit::singleline(&mut f.id).desired_width(200.0));
            // Typing starts in the id.
            if f.id.is_empty() && f.consent.is_none() && !ui.ctx().memory(|m| m.has_focus(id.id)) {
                let anything = ui.ctx().memory(|m| m.focused().is_some());
                if !anything {
                    id.request_focus();
                }
            }
            ui.end_row();
            for (name, value, hint) in [
                ("age", &mut f.age, "years (optional)"),
                ("gender", &mut f.gender, "as they put it (optional)"),
                ("handedness", &mut f.handedness, "left / right / both (optional)"),
                ("prior AR/VR use", &mut f.prior_ar_vr, "e.g. never, a few times, weekly"),
            ] {
                ui.label(name);
                ui.add(egui::TextEdit::singleline(value).hint_text(hint).desired_width(200.0));
                ui.end_row();
            }
            ui.label("consent (Y / N)");
            ui.horizontal(|ui| {
                ui.selectable_value(&mut f.consent, Some(true), "yes, given");
                ui.selectable_value(&mut f.consent, Some(false), "no");
            });
            ui.end_row();
        });
        if keys {
            if ui.input(|i| i.key_pressed(egui::Key::Y)) {
                f.consent = Some(true);
            }
            if ui.input(|i| i.key_pressed(egui::Key::N)) {
                f.consent = Some(false);
            }
        }
        ui.small("without consent the participant's steps are skipped");
        submit = ui.button("save and go on (Enter)").clicked()
            || (keys && ui.input(|i| i.key_pressed(egui::Key::Enter)));
    });
    if submit {
        let _ = s.submit_person();
    }
    r.map(|r| r.response.rect)
}

/// The NASA-TLX form: the six ratings, then the 15 pairs.
fn tlx_window(
    ctx: &egui::Context,
    s: &mut crate::study::StudySession,
    participant: u32,
    mode: &str,
    keys: bool,
) -> Option<egui::Rect> {
    use holospray::domain::tlx::{Subscale, pairs};
    let title = format!("NASA-TLX: participant {}, {mode}", participant + 1);
    let mut submit = false;
    let r = centred(title).show(ctx, |ui| {
        egui::ScrollArea::vertical().max_height(560.0).show(ui, |ui| {
            ui.label("Rate the task you just did in this mode, from low to high.");
            for sub in Subscale::ALL {
                let (name, question) = sub.question();
                ui.label(egui::RichText::new(name).strong());
                ui.small(question);
                let r = &mut s.form.ratings[sub.index()];
                ui.add(egui::Slider::new(r, 0.0..=100.0).step_by(5.0));
            }
            ui.separator();
            ui.label("For each pair: which contributed more to the workload of this task? (1 / 2)");
            if keys {
                let pick = ui.input(|i| {
                    [(egui::Key::Num1, 0), (egui::Key::Num2, 1)]
                        .into_iter()
                        .find(|(k, _)| i.key_pressed(*k))
                        .map(|(_, n)| n)
                });
                if let (Some(n), Some(k)) = (pick, s.form.choices.iter().position(Option::is_none))
                {
                    let (a, b) = pairs()[k];
                    s.form.choices[k] = Some(if n == 0 { a } else { b });
                }
            }
            for (k, (a, b)) in pairs().iter().enumerate() {
                ui.horizontal(|ui| {
                    ui.label(format!("{:>2}.", k + 1));
                    for x in [*a, *b] {
                        let on = s.form.choices[k] == Some(x);
                        if ui.selectable_label(on, x.question().0).clicked() {
                            s.form.choices[k] = Some(x);
                        }
                    }
                });
            }
            ui.separator();
            ui.horizontal(|ui| {
                let missing = s.form.missing();
                submit = ui.button("submit (Enter)").clicked()
                    || (keys && ui.input(|i| i.key_pressed(egui::Key::Enter)));
                if missing > 0 {
                    ui.label(format!("{missing} pairs to go"));
                }
            });
        });
    });
    if submit {
        let _ = s.submit();
    }
    r.map(|r| r.response.rect)
}

/// The panels' systems, the draft trial seeded from the first trial's choice.
pub(crate) fn plugin(app: &mut App, first: &crate::runner::TrialChoice) {
    app.insert_resource(Draft {
        participant: first.participant,
        pattern: first.pattern.clone(),
        seed: first.seed,
        seed_text: first.seed.to_string(),
        driver: first.driver,
        replay_path: String::new(),
    })
    .add_systems(bevy_egui::EguiPrimaryContextPass, panels);
}
