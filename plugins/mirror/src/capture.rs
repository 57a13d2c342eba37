//! `--screenshot FILE --frames N`: render N frames, wait until every render pipeline is
//! compiled (before that the 3D view is blank), save the window as a PNG and exit.

use bevy::prelude::*;
use bevy::render::render_resource::PipelineCache;
use bevy::render::view::screenshot::{Screenshot, ScreenshotCaptured};
use bevy::render::{Render, RenderApp};
use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::{AtomicUsize, Ordering};

/// Frames with no pipeline waiting before the picture is taken.
const SETTLED_FRAMES: u32 = 5;
/// Frames after N to wait for the pipelines at most.
const PATIENCE_FRAMES: u32 = 1_200;

/// A capture to take.
#[derive(Resource, Debug, Clone)]
pub struct Capture {
    pub path: PathBuf,
    /// Frames to render first (the trial steps `sim_s_per_frame` each, so the picture shows
    /// the same moment of the trial on any machine).
    pub frames: u32,
    pub sim_s_per_frame: f64,
}

#[derive(Resource, Default)]
pub(crate) struct CaptureState {
    pub frame: u32,
    /// Wall time of each frame after the first (the renderer's start-up excluded), seconds.
    frame_s: Vec<f64>,
    /// Main-world time of each of those frames (`First` to `Last`: the trial's steps, the
    /// view, the panels; not the render world), seconds.
    main_s: Vec<f64>,
    /// When this frame's `First` began.
    began: Option<std::time::Instant>,
    settled: u32,
    requested: bool,
}

/// Pipelines the render world is still compiling, as the main world sees it.
#[derive(Resource, Clone, Default)]
struct WaitingPipelines(Arc<AtomicUsize>);

pub(crate) fn add(app: &mut App) {
    let waiting = WaitingPipelines::default();
    app.insert_resource(waiting.clone())
        .init_resource::<CaptureState>()
        .add_systems(First, |mut s: ResMut<CaptureState>| s.began = Some(std::time::Instant::now()))
        .add_systems(Last, step);
    if let Some(render) = app.get_sub_app_mut(RenderApp) {
        render.insert_resource(waiting).add_systems(Render, count_waiting);
    }
}

fn count_waiting(cache: Res<PipelineCache>, waiting: Res<WaitingPipelines>) {
    waiting.0.store(cache.waiting_pipelines().count(), Ordering::Relaxed);
}

fn step(
    mut commands: Commands,
    capture: Res<Capture>,
    mut state: ResMut<CaptureState>,
    waiting: Res<WaitingPipelines>,
    time: Res<Time<Real>>,
    mut exit: MessageWriter<AppExit>,
) {
    state.frame += 1;
    if state.requested {
        return;
    }
    // Frames once everything is compiled: what a running mirror costs.
    if state.settled >= SETTLED_FRAMES {
        state.frame_s.push(time.delta_secs_f64());
        if let Some(t) = state.began {
            state.main_s.push(t.elapsed().as_secs_f64());
        }
    }
    if waiting.0.load(Ordering::Relaxed) == 0 {
        state.settled += 1;
    } else {
        state.settled = 0;
    }
    if state.frame >= capture.frames && state.settled >= SETTLED_FRAMES {
        state.requested = true;
        let mut f = std::mem::take(&mut state.frame_s);
        let mut m = std::mem::take(&mut state.main_s);
        if f.len() >= 2 && m.len() >= 2 {
            f.sort_by(f64::total_cmp);
            m.sort_by(f64::total_cmp);
            holospray::outln!(
                "frame time over {} frames (compiled pipelines): median {:.1} ms, p95 {:.1} ms; \
                 main world (trial steps, view, panels; not rendering): median {:.1} ms, p95 {:.1} ms",
                f.len(),
                f[f.len() / 2] * 1e3,
                f[f.len() * 95 / 100] * 1e3,
                m[m.len() / 2] * 1e3,
                m[m.len() * 95 / 100] * 1e3
            );
        }
        let path = capture.path.clone();
        commands.spawn(Screenshot::primary_window()).observe(
            move |shot: On<ScreenshotCaptured>, mut exit: MessageWriter<AppExit>| match save(
                &shot.image,
                &path,
            ) {
                Ok((w, h)) => {
                    holospray::outln!("wrote {} ({w}×{h})", path.display());
                    exit.write(AppExit::Success);
                }
                Err(e) => {
                    eprintln!("holospray: error: cannot save the screenshot: {e}");
                    exit.write(AppExit::error());
                }
            },
        );
    } else if state.frame > capture.frames + PATIENCE_FRAMES {
        eprintln!(
            "holospray: error: the renderer was still compiling {} pipelines after {} frames; no \
             screenshot taken",
            waiting.0.load(Ordering::Relaxed),
            state.frame
        );
        exit.write(AppExit::error());
    }
}

fn save(image: &Image, path: &std::path::Path) -> Result<(u32, u32), String> {
    let rgb = image.clone().try_into_dynamic().map_err(|e| e.to_string())?.to_rgb8();
    if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).map_err(|e| format!("{}: {e}", dir.display()))?;
    }
    rgb.save_with_format(path, image::ImageFormat::Png)
        .map_err(|e| format!("{}: {e}", path.display()))?;
    Ok(rgb.dimensions())
}
