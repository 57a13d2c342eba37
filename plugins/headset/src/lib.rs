#![doc = include_str!("../README.md")]
//!
//! ## The crate
//!
//! Headset streaming (DESIGN §5 "headset streaming"): one transport-neutral core and its
//! transports.
//!
//! - In: timestamped `P_h` samples in the headset's own frame, into the headset's
//!   [`HeadsetPose`] inbox (in `Ingest`), as the simulated headset delivers them.
//! - Out (in `Present`): the mannequin mesh once per client, the dose texels as they change
//!   (the rectangle repainted, as the mirror uploads it), the poses of mannequin, robot and
//!   nozzle in the headset's frame (mocap poses through `T_ho⁻¹`), and a status.
//!
//! - [`protocol`] — the messages, version 1 (pure).
//! - [`view`] — what the headset shows beside the dose colours (`[view]`): the status line, the
//!   aim point and footprint, the gantry's plan; one computation for every transport.
//! - [`server`] — the WebXR transport: the page and a WebSocket on one port (pure threads).
//! - [`HeadsetLinkPlugin`] — the Bevy adapter.
//! - [`hl2ss`] — a HoloLens 2 running hl2ss and Remote Unity Scene, which speaks another
//!   protocol and takes the same scene ([`Outbound`]) and inbox: its wire layouts, the dose as
//!   coloured patches on the mannequin ([`hl2ss::patches`]), the link's threads
//!   ([`hl2ss::link`]) and its Bevy adapter [`Hl2ssPlugin`]. Its module docs say what Remote
//!   Unity Scene does that its byte layouts do not show, and what the link does about it.

pub mod hl2ss;
pub mod protocol;
pub mod server;
pub mod sim_client;
pub mod tls;
pub mod transport;
pub mod view;

use bevy::prelude::*;
use holospray::components::*;
use holospray::domain::dose_texture::{CellRect, DoseTexture};
use protocol::{ServerMessage, WireBody, WirePose};
use server::{Server, ServerConfig};
use std::sync::Arc;
use transport::{Event, Outgoing, Transport};

/// The built-in WebXR client (plain WebGL2 + WebXR), served at `/`.
pub const PAGE: &str = include_str!("../page/index.html");

/// Poses go out at most this often, Hz.
const POSE_HZ: f64 = 60.0;
/// Texel changes are batched and go out this often, Hz (the rectangle of everything
/// repainted since the last batch).
const TEXEL_HZ: f64 = 30.0;
/// The status goes out this often, Hz.
const STATUS_HZ: f64 = 2.0;

/// Streams the trial to headsets over a transport: the built-in WebXR page's server, or the
/// simulated headset's in-process client. The transport outlives a trial (the mirror's trials
/// share one server, so a headset stays connected across "new trial"): a new trial app greets
/// the clients already connected with its scene.
pub struct HeadsetLinkPlugin {
    pub transport: Arc<dyn Transport>,
    pub token: String,
}

/// Starts the WebXR server (the page and the WebSocket) on `listen`; over HTTPS and WSS with
/// `tls`.
pub fn start_server(
    listen: std::net::SocketAddr,
    token: &str,
    max_clients: usize,
    tls: Option<&tls::TlsIdentity>,
) -> Result<Arc<Server>, String> {
    let tls = tls.map(|t| t.config.clone());
    let config = ServerConfig { listen, token: token.to_string(), page: PAGE, max_clients, tls };
    Server::start(config).map(Arc::new).map_err(|e| {
        format!(
            "cannot listen on {listen}: {e} (another program on that port? choose another with \
             --listen)"
        )
    })
}

/// The link's state (the server, what each client was sent).
#[derive(Resource)]
pub struct HeadsetLink {
    pub transport: Arc<dyn Transport>,
    pub token: String,
    /// Clients connected before this trial, greeted with its scene at its first step.
    greet: Vec<u32>,
    /// Clients this trial has greeted (a join seen both ways is greeted once).
    greeted: std::collections::HashSet<u32>,
    /// The client whose poses drive the headset (the first to join; others observe).
    pub primary: Option<u32>,
    /// Poses received from the primary, and from observers (counted, not used).
    pub poses_in: u64,
    pub observer_poses: u64,
    /// The primary's last pose: its time (client clock) and value.
    pub last_pose: Option<(f64, WirePose)>,
    /// What the primary's page last said it entered (or why it cannot).
    pub session: Option<protocol::SessionReport>,
    /// The trial's mode has moved the gantry (its plan is shown from then on).
    gantry_used: bool,
    /// Lines of the calibration's log already in `log`.
    calibration_lines: usize,
    texture: Option<DoseTexture>,
    mesh: Option<Arc<[u8]>>,
    last_pose_t: f64,
    last_texel_t: f64,
    last_status_t: f64,
    /// What happened, for the log: `(time, text)`.
    pub log: Vec<(f64, String)>,
}

/// The window over which a headset's clock offset is taken (the fastest arrival in it), s:
/// the mocap's ([`holospray::domain::clock_sync::WINDOW_S`]).
pub const HEADSET_CLOCK_WINDOW_S: f64 = holospray::domain::clock_sync::WINDOW_S;

impl HeadsetLink {
    /// What the link saw, for `headset_link.json`.
    pub fn summary(&self) -> serde_json::Value {
        serde_json::json!({
            "transport": self.transport.describe(),
            "url": self.url(),
            "clients_now": self.transport.clients(),
            "poses_from_primary": self.poses_in,
            "poses_from_observers": self.observer_poses,
            "last_pose": self.last_pose.map(|(t, p)| serde_json::json!({"t": t, "p": p.p, "q": p.q})),
            "bytes_sent": self.transport.bytes_sent(),
            "session": self.session,
            "log": self.log.iter().map(|(t, s)| serde_json::json!({"t": t, "event": s})).collect::<Vec<_>>(),
        })
    }

    /// The URL a headset opens (with the pairing token); `None` for an in-process headset.
    pub fn url(&self) -> Option<String> {
        self.transport.url(&self.token)
    }
}

/// `url` as a QR code of Unicode half blocks, for a terminal (dark modules drawn light, so
/// it reads on a dark terminal; a quiet zone around it). `None` if it does not fit a code.
pub fn qr_text(url: &str) -> Option<String> {
    let code = qrcode::QrCode::new(url.as_bytes()).ok()?;
    Some(
        code.render::<qrcode::render::unicode::Dense1x2>()
            .dark_color(qrcode::render::unicode::Dense1x2::Light)
            .light_color(qrcode::render::unicode::Dense1x2::Dark)
            .quiet_zone(true)
            .build(),
    )
}

/// `url` as QR modules: the side in modules and, row-major, whether each is dark (for a
/// window to paint). `None` if it does not fit a code.
pub fn qr_modules(url: &str) -> Option<(usize, Vec<bool>)> {
    let code = qrcode::QrCode::new(url.as_bytes()).ok()?;
    let side = code.width();
    let dark = code.to_colors().into_iter().map(|c| c == qrcode::Color::Dark).collect();
    Some((side, dark))
}

/// A pairing token from the OS's randomness (not the run's seed: it guards the link, and the
/// run's results never depend on it).
pub fn new_token() -> String {
    let mut b = [0u8; 6];
    if let Ok(mut f) = std::fs::File::open("/dev/urandom") {
        let _ = std::io::Read::read_exact(&mut f, &mut b);
    } else {
        let t = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map(|d| d.as_nanos())
            .unwrap_or(0);
        b.copy_from_slice(&t.to_le_bytes()[..6]);
    }
    b.iter().map(|x| format!("{x:02x}")).collect()
}

impl Plugin for HeadsetLinkPlugin {
    fn build(&self, app: &mut App) {
        let greet = self.transport.clients();
        app.insert_resource(HeadsetLink {
            transport: self.transport.clone(),
            token: self.token.clone(),
            primary: greet.first().copied(),
            greet,
            greeted: Default::default(),
            poses_in: 0,
            observer_poses: 0,
            last_pose: None,
            session: None,
            gantry_used: false,
            calibration_lines: 0,
            texture: None,
            mesh: None,
            last_pose_t: f64::NEG_INFINITY,
            last_texel_t: f64::NEG_INFINITY,
            last_status_t: f64::NEG_INFINITY,
            log: Vec::new(),
        });
        app.add_systems(
            FixedUpdate,
            (
                receive.in_set(holospray::systems::IngestSystems::Sources),
                transmit.in_set(holospray::systems::FrameSystems::Present),
            ),
        );
    }
}

fn wire(p: &Isometry3d) -> WirePose {
    let (t, r) = holospray::convert::iso_parts(p);
    WirePose { p: t, q: r }
}

impl HeadsetLink {
    /// The texture and the mesh message, made on first use.
    fn prepare(&mut self, surface: &MannequinSurface, pattern: &TargetPattern, doses: &DoseMirror) {
        if self.texture.is_none() {
            self.texture = Some(DoseTexture::new(
                &surface.0.atlas,
                &doses.0,
                &pattern.is_target,
                pattern.dose,
            ));
        }
        if self.mesh.is_none() {
            let m = &surface.0.mesh;
            let indices: Vec<u32> = m.triangles.iter().flatten().copied().collect();
            self.mesh = Some(protocol::encode_mesh(&m.positions, &m.uvs, &indices).into());
        }
    }
}

/// Client events: joins get a welcome, the mesh and the whole texture; the primary client's
/// poses go to the headset's inbox. A trial that has stopped leaves the events to the next
/// trial on the same transport (the mirror builds the next before it closes the last: a
/// headset joining meanwhile is the new trial's to greet).
pub fn receive(
    clock: Res<TrialClock>,
    wall: Res<WallClock>,
    trial: Res<TrialState>,
    config: Res<RunConfig>,
    surface: Res<MannequinSurface>,
    pattern: Res<TargetPattern>,
    doses: Res<DoseMirror>,
    mut link: ResMut<HeadsetLink>,
    mut headsets: Query<&mut HeadsetPose, With<Headset>>,
    mut anchors: MessageWriter<HeadsetAnchor>,
    mut sessions: MessageWriter<HeadsetSessionStarted>,
    calibration_log: Res<CalibrationLog>,
) {
    if trial.phase != TrialPhase::Running || trial.stop_request.is_some() {
        return;
    }
    let t = clock.t();
    // What the calibration said, into the link's log.
    for (at, line) in calibration_log.0.iter().skip(link.calibration_lines) {
        link.log.push((*at, format!("calibration: {line}")));
    }
    link.calibration_lines = calibration_log.0.len();
    let greet = std::mem::take(&mut link.greet);
    // Clients already there when the trial began: the transport says what they are.
    let already = link.transport.describe();
    let events: Vec<Event> = greet
        .into_iter()
        .map(|client| Event::Joined { client, peer: already.clone() })
        .chain(link.transport.events())
        .collect();
    // A device's clock onto the wall clock by arrival (as the mocap's), by the transport (its
    // mapping outlives the trial); one offset for the step's poses, so a batch keeps its
    // spacing; then onto the trial's clock.
    let remote = link.transport.remote();
    let offset = if remote {
        let primary = link.primary;
        let mut poses = events.iter().filter_map(|e| match e {
            Event::Pose { client, t, arrived, .. }
                if primary.is_none() || primary == Some(*client) =>
            {
                Some((*t, *arrived))
            }
            _ => None,
        });
        link.transport.map_clock(&mut poses)
    } else {
        0.0
    };
    for e in events {
        match e {
            Event::Joined { client, peer } => {
                if !link.greeted.insert(client) {
                    continue;
                }
                link.prepare(&surface, &pattern, &doses);
                if link.primary.is_none() {
                    link.primary = Some(client);
                }
                let role =
                    if link.primary == Some(client) { "drives the headset" } else { "observes" };
                link.log.push((t, format!("headset client {client} joined ({peer}; {role})")));
                let c = &config.0;
                let welcome = ServerMessage::Welcome {
                    version: protocol::VERSION,
                    atlas: [surface.0.atlas.width, surface.0.atlas.height],
                    session: format!("{}-{}-seed{}", c.target.pattern, c.assist.mode, c.sim.seed),
                };
                link.transport.send(&Outgoing::Text(welcome.to_json().into()), Some(client));
                send_all(&link, client);
            }
            Event::Session { client, report } => {
                let role = if link.primary == Some(client) { "" } else { " (an observer)" };
                link.log.push((t, format!("headset client {client}{role}: {report}")));
                if link.primary == Some(client) {
                    if report.mode.is_some() {
                        sessions.write(HeadsetSessionStarted);
                    }
                    link.session = Some(report);
                }
            }
            Event::Anchor { client, uuid, pose, restored } => {
                if link.primary == Some(client) {
                    let t_ha = Isometry3d {
                        translation: Vec3::from_array(pose.p).into(),
                        rotation: Quat::from_array(pose.q).normalize(),
                    };
                    anchors.write(HeadsetAnchor { uuid, t_ha, restored });
                }
            }
            Event::Refresh { client } => {
                link.prepare(&surface, &pattern, &doses);
                send_texture(&link, Some(client));
            }
            Event::Pose { client, t: t_client, pose, .. } => {
                if link.primary != Some(client) {
                    link.observer_poses += 1;
                    continue;
                }
                link.poses_in += 1;
                link.last_pose = Some((t_client, pose));
                let pose = Isometry3d {
                    translation: Vec3::from_array(pose.p).into(),
                    rotation: Quat::from_array(pose.q).normalize(),
                };
                let t_source = if remote {
                    let Some(t) = wall.0.sim_time_of_wall(t_client - offset) else { continue };
                    t
                } else {
                    t_client
                };
                for mut inbox in &mut headsets {
                    if inbox.samples.back().is_some_and(|s| s.t_source >= t_source) {
                        continue; // out of order: dropped
                    }
                    inbox.samples.push_back(HeadsetSample { t_source, pose });
                }
            }
            Event::Left { client, reason } => {
                if link.primary == Some(client) {
                    link.primary = None;
                }
                link.log.push((t, format!("headset client {client} left: {reason}")));
            }
        }
    }
}

/// The mesh and the whole texture to one client.
fn send_all(link: &HeadsetLink, client: u32) {
    if let Some(mesh) = &link.mesh {
        link.transport.send(&Outgoing::Binary(mesh.clone()), Some(client));
    }
    send_texture(link, Some(client));
}

fn send_texture(link: &HeadsetLink, client: Option<u32>) {
    if let Some(tex) = &link.texture {
        let r = protocol::cut_rect(&tex.rgb, tex.width, CellRect::whole(tex.width, tex.height), 0);
        link.transport.send(&Outgoing::Texels(Arc::new(r)), client);
    }
}

/// What every transport sends of the scene: the surface, its pattern and doses, and the
/// tracked poses in the headset's frame.
#[derive(bevy::ecs::system::SystemParam)]
pub struct Outbound<'w, 's> {
    pub surface: Res<'w, MannequinSurface>,
    pub pattern: Res<'w, TargetPattern>,
    pub doses: Res<'w, DoseMirror>,
    pub alignment: Option<Res<'w, WorldAlignment>>,
    pub hologram: Option<Res<'w, PlacementHologram>>,
    mannequin: Query<'w, 's, &'static Pose, With<Mannequin>>,
    robot: Query<'w, 's, &'static Pose, With<Robot>>,
    nozzle: Query<'w, 's, &'static NozzlePose>,
    motions: Query<
        'w,
        's,
        (&'static PoseHistory, &'static Tracking, Has<Mannequin>),
        Or<(With<Mannequin>, With<Robot>)>,
    >,
}

/// A tracked body's motion: when its pose is from and its velocities.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Motion {
    /// Simulation time the pose is from.
    pub t: f64,
    /// Linear velocity, m/s, and angular velocity (axis × rate), rad/s, in the mocap frame.
    pub v: Vec3,
    pub w: Vec3,
}

impl Motion {
    /// The motion of a point `arm` away from the body (world offset), moving with it:
    /// `v + w × arm`.
    #[must_use]
    pub fn at(self, arm: Vec3) -> Self {
        Self { v: self.v + self.w.cross(arm), ..self }
    }

    /// `pose` carried `dt` seconds on: `p + v·dt`, `exp(w·dt)·q`.
    #[must_use]
    pub fn carry(&self, pose: &Isometry3d, dt: f32) -> Isometry3d {
        Isometry3d {
            translation: (Vec3::from(pose.translation) + self.v * dt).into(),
            rotation: (Quat::from_scaled_axis(self.w * dt) * pose.rotation).normalize(),
        }
    }
}

/// The window over which a body's velocities are taken from its step poses, seconds.
pub const VELOCITY_WINDOW_S: f64 = 0.05;

/// A body's velocities from its step history: the newest pose against the newest one at least
/// [`VELOCITY_WINDOW_S`] older (or the oldest kept),
/// `v = (p₁ − p₀)/Δt`, `w = axis·angle(q₁ q₀⁻¹)/Δt`. Zero for a stale body or one with too
/// little history (a client then draws it where it was).
#[must_use]
pub fn motion(history: &PoseHistory, tracking: &Tracking) -> Option<Motion> {
    let t = tracking.pose_t?;
    let still = Motion { t, v: Vec3::ZERO, w: Vec3::ZERO };
    let Some(&(t1, p1)) = history.poses.back() else { return Some(still) };
    if tracking.stale {
        return Some(still);
    }
    let (t0, p0) = history
        .poses
        .iter()
        .rev()
        .find(|(t0, _)| t1 - t0 >= VELOCITY_WINDOW_S - 1e-9)
        .or(history.poses.front())
        .copied()
        .unwrap_or((t1, p1));
    let dt = (t1 - t0) as f32;
    if dt <= 0.0 {
        return Some(still);
    }
    let v = Vec3::from(p1.translation - p0.translation) / dt;
    let (axis, angle) = (p1.rotation * p0.rotation.inverse()).to_axis_angle();
    // The shorter way round: a rotation by more than π is one by less, the other way.
    let angle = if angle > std::f32::consts::PI { angle - std::f32::consts::TAU } else { angle };
    Some(Motion { t, v, w: axis * (angle / dt) })
}

/// The mannequin's, the robot's and the nozzle's poses, and the placement check's target.
/// `motions`: the mannequin's, the robot's and the nozzle's motions, in the same frame.
pub struct ScenePoses {
    pub motions: [Option<Motion>; 3],
    pub mannequin: Option<Isometry3d>,
    pub robot: Option<Isometry3d>,
    pub nozzle: Option<Isometry3d>,
    /// The target on show and its box's edge lengths (metres).
    pub target: Option<(ShownTarget, Vec3)>,
}

impl Outbound<'_, '_> {
    /// `T_ho`, once registered.
    pub fn t_ho(&self) -> Option<Isometry3d> {
        self.alignment.as_ref().and_then(|a| a.t_ho)
    }

    /// The poses in the headset's frame (mocap poses through `T_ho⁻¹`); before the
    /// registration, in the mocap frame.
    pub fn poses(&self) -> ScenePoses {
        let to_headset = self.t_ho().map(|x| x.inverse()).unwrap_or(Isometry3d::IDENTITY);
        let (mut of_mannequin, mut of_robot) = (None, None);
        for (history, tracking, is_mannequin) in &self.motions {
            let m = motion(history, tracking).map(|m| Motion {
                v: to_headset.rotation * m.v,
                w: to_headset.rotation * m.w,
                ..m
            });
            *(if is_mannequin { &mut of_mannequin } else { &mut of_robot }) = m;
        }
        let robot = self.robot.iter().next().map(|p| to_headset * p.0);
        let nozzle = self.nozzle.iter().next().map(|p| to_headset * p.current);
        // The nozzle moves with the robot (its gantry's own motion is not carried):
        // v_n = v_r + w_r × (p_n − p_r).
        let of_nozzle = match (of_robot, robot, nozzle) {
            (Some(m), Some(r), Some(n)) => Some(m.at(Vec3::from(n.translation - r.translation))),
            _ => None,
        };
        ScenePoses {
            motions: [of_mannequin, of_robot, of_nozzle],
            mannequin: self.mannequin.iter().next().map(|p| to_headset * p.0),
            robot,
            nozzle,
            target: self.hologram.as_ref().and_then(|h| {
                h.shown.map(|s| (ShownTarget { pose: to_headset * s.pose, ..s }, h.size))
            }),
        }
    }
}

/// A body as sent: its pose, and its motion with the time on the wall clock the server's
/// `clock` answers with.
fn body(pose: &Isometry3d, motion: Option<Motion>, wall: &WallClock) -> WireBody {
    let WirePose { p, q } = wire(pose);
    let t = motion.and_then(|m| wall.0.wall_of_sim(m.t));
    let (v, w) = match motion {
        Some(m) if t.is_some() => (Some(m.v.to_array()), Some(m.w.to_array())),
        _ => (None, None),
    };
    WireBody { p, q, t, v, w }
}

/// The changed texels, the poses in the headset's frame, the status.
pub fn transmit(
    clock: Res<TrialClock>,
    wall: Res<WallClock>,
    mut link: ResMut<HeadsetLink>,
    scene: Outbound,
    state: Res<TrialState>,
    active: Res<ActiveAssist>,
    score: Res<TaskScore>,
    prompt: Option<Res<HeadsetPrompt>>,
    view: view::ViewInputs,
) {
    let (surface, pattern, doses) = (&scene.surface, &scene.pattern, &scene.doses);
    let t = clock.t();
    let link = &mut *link;
    if !link.transport.has_clients() {
        // Nobody to send to: no work. The texture is made again from the doses when a client
        // joins (it gets the whole of it then anyway).
        link.texture = None;
        return;
    }
    link.prepare(surface, pattern, doses);
    if let Some(tex) =
        link.texture.as_mut().filter(|_| t - link.last_texel_t >= 1.0 / TEXEL_HZ - 1e-9)
    {
        link.last_texel_t = t;
        let (_, rect) = tex.update_rect(&doses.0, &pattern.is_target, pattern.dose);
        tex.take_dirty();
        if let Some(rect) = rect {
            let r = protocol::cut_rect(&tex.rgb, tex.width, rect, 0);
            link.transport.send(&Outgoing::Texels(Arc::new(r)), None);
        }
    }
    for client in link.transport.take_behind() {
        send_texture(link, Some(client));
    }
    let t_ho = scene.t_ho();
    if t - link.last_pose_t >= 1.0 / POSE_HZ - 1e-9 {
        link.last_pose_t = t;
        // In the headset's frame once registered; before, in the mocap frame (`registered`
        // says which), so a page without a registration still shows the scene.
        let poses = scene.poses();
        let msg = ServerMessage::Poses {
            t,
            registered: t_ho.is_some(),
            mannequin: poses.mannequin.as_ref().map(|p| body(p, poses.motions[0], &wall)),
            robot: poses.robot.as_ref().map(|p| body(p, poses.motions[1], &wall)),
            nozzle: poses.nozzle.as_ref().map(|p| body(p, poses.motions[2], &wall)),
            target: poses.target.map(|(s, size)| {
                let WirePose { p, q } = wire(&s.pose);
                protocol::WireTarget { p, q, size: size.to_array(), number: s.number, of: s.of }
            }),
            aim: view.aim(),
            gantry: view.gantry(&mut link.gantry_used),
        };
        link.transport.send(&Outgoing::Text(msg.to_json().into()), None);
    }
    if t - link.last_status_t >= 1.0 / STATUS_HZ - 1e-9 {
        link.last_status_t = t;
        let last = score.series.last();
        let msg = ServerMessage::Status {
            t,
            mode: active.0.clone(),
            phase: format!("{:?}", state.phase).to_lowercase(),
            score: last.map_or(0.0, |s| s.score),
            coverage: last.map_or(0.0, |s| s.coverage),
            registered: t_ho.is_some(),
            prompt: prompt.and_then(|p| p.0.clone()),
            line: view.line(&active.0, &state),
        };
        link.transport.send(&Outgoing::Text(msg.to_json().into()), None);
    }
}

#[cfg(test)]
mod tests {
    use bevy::prelude::*;
    use holospray::components::{PoseHistory, Tracking};

    #[test]
    fn a_bodys_velocities_come_from_its_step_poses_over_the_window() {
        // 0.4 m/s along x and 2 rad/s about y, stepped at 120 Hz for 0.2 s.
        let mut history = PoseHistory::default();
        for k in 0..=24 {
            let t = k as f64 / 120.0;
            let pose = Isometry3d {
                translation: Vec3::new(0.4 * t as f32, 1.0, 0.0).into(),
                rotation: Quat::from_rotation_y(2.0 * t as f32),
            };
            history.poses.push_back((t, pose));
        }
        let tracking = Tracking { pose_t: Some(0.19), ..Default::default() };
        let m = super::motion(&history, &tracking).unwrap();
        assert_eq!(m.t, 0.19, "the time the pose is from, not the step's");
        assert!((m.v - Vec3::new(0.4, 0.0, 0.0)).length() < 1e-4, "{:?}", m.v);
        assert!((m.w - Vec3::new(0.0, 2.0, 0.0)).length() < 1e-3, "{:?}", m.w);
        // A turn the other way is a negative rate, not one near 2π/Δt.
        let mut back = PoseHistory::default();
        for k in 0..=12 {
            let t = k as f64 / 120.0;
            let pose = Isometry3d { rotation: Quat::from_rotation_z(-3.0 * t as f32), ..default() };
            back.poses.push_back((t, pose));
        }
        let m = super::motion(&back, &tracking).unwrap();
        assert!((m.w - Vec3::new(0.0, 0.0, -3.0)).length() < 1e-3, "{:?}", m.w);
        // A stale body is sent still; one never sampled has no motion at all.
        let stale = Tracking { stale: true, ..tracking };
        assert_eq!(super::motion(&history, &stale).unwrap().v, Vec3::ZERO);
        assert_eq!(super::motion(&history, &Tracking::default()), None);
    }

    #[test]
    fn the_pairing_url_makes_a_qr_code_and_tokens_differ() {
        let url = "http://192.168.1.20:8090/#token=0123456789ab";
        let qr = super::qr_text(url).unwrap();
        let lines: Vec<_> = qr.lines().collect();
        // A version-3 code is 29 modules (+ 8 of quiet zone): 37 wide, 19 rows of two.
        assert!(
            lines.len() >= 15
                && lines.iter().all(|l| l.chars().count() == lines[0].chars().count())
        );
        let (side, dark) = super::qr_modules(url).unwrap();
        assert_eq!(dark.len(), side * side);
        // The finder pattern's corner module is dark, the one inside its ring light.
        assert!(dark[0] && !dark[side + 1]);
        let (a, b) = (super::new_token(), super::new_token());
        assert_eq!(a.len(), 12);
        assert_ne!(a, b);
    }
}

/// Streams the trial to a HoloLens 2 running hl2ss: head poses from its Spatial Input stream
/// become `P_h`; the scene goes out as Remote Unity Scene commands (see [`hl2ss::link`]): the
/// robot and the nozzle at [`RUS_HZ`], the dose as coloured patches on the mannequin
/// ([`hl2ss::patches`], recomputed at [`RUS_COLOUR_HZ`]) and as the atlas picture on a quad above
/// it (at most every [`RUS_ATLAS_PERIOD_S`], when the doses changed, within the texture budget).
pub struct Hl2ssPlugin {
    /// The link (made outside the trial app, so the mirror's trials share one connection).
    pub link: Arc<hl2ss::link::Hl2ssLink>,
}

/// The hl2ss link's state.
#[derive(Resource)]
pub struct Hl2ssState {
    pub link: Arc<hl2ss::link::Hl2ssLink>,
    pub heads_in: u64,
    pub log: Vec<(f64, String)>,
    /// The surface patches of this trial's mannequin.
    pub layout: Option<Arc<hl2ss::patches::PatchLayout>>,
    last_scene_t: f64,
    last_colour_t: f64,
    last_atlas_t: f64,
    /// The doses changed since the last atlas picture.
    atlas_stale: bool,
    /// The mannequin's pose smoothed over [`RUS_MANNEQUIN_TAU_S`]: the patches are placed from
    /// it, so the motion capture's noise on a still mannequin does not move 700 objects.
    mannequin: Option<Isometry3d>,
}

impl Hl2ssState {
    /// What the link did, for `headset_link.json`.
    pub fn summary(&self) -> serde_json::Value {
        let stats = self.link.stats();
        serde_json::json!({
            "transport": "hl2ss",
            "head_poses_in_trial": self.heads_in,
            "link": stats,
            "log": self.log.iter().map(|(t, l)| serde_json::json!({"t": t, "line": l})).collect::<Vec<_>>(),
        })
    }
}

/// Scene updates to the headset (poses), Hz: Remote Unity Scene is a command queue, not a
/// stream, and each update is one display list.
pub const RUS_HZ: f64 = 30.0;
/// The patches' colours are recomputed this often, Hz.
pub const RUS_COLOUR_HZ: f64 = 5.0;
/// The atlas picture goes out at most this often, seconds (each one stays on the headset).
pub const RUS_ATLAS_PERIOD_S: f64 = 5.0;
/// The patches' size, metres.
pub const RUS_PATCH_M: f32 = 0.04;
/// The time constant of the mannequin's smoothed pose, seconds (a jump of more than
/// [`RUS_MANNEQUIN_SNAP_M`] is taken at once).
pub const RUS_MANNEQUIN_TAU_S: f64 = 0.3;
pub const RUS_MANNEQUIN_SNAP_M: f32 = 0.05;

impl Plugin for Hl2ssPlugin {
    fn build(&self, app: &mut App) {
        app.insert_resource(Hl2ssState {
            link: self.link.clone(),
            heads_in: 0,
            log: Vec::new(),
            layout: None,
            last_scene_t: f64::NEG_INFINITY,
            last_colour_t: f64::NEG_INFINITY,
            last_atlas_t: f64::NEG_INFINITY,
            atlas_stale: true,
            mannequin: None,
        })
        .add_systems(
            FixedUpdate,
            (
                hl2ss_receive.in_set(holospray::systems::IngestSystems::Sources),
                hl2ss_transmit.in_set(holospray::systems::FrameSystems::Present),
            ),
        );
    }
}

fn hl2ss_receive(
    clock: Res<TrialClock>,
    wall: Res<WallClock>,
    mut state: ResMut<Hl2ssState>,
    mut headsets: Query<&mut HeadsetPose, With<Headset>>,
) {
    let t = clock.t();
    for line in state.link.log() {
        state.log.push((t, line));
    }
    // The device's clock onto the trial's, by arrival (as the mocap's): each pose's arrival on
    // the trial's clock; one offset for the step's poses, so a batch keeps its spacing.
    let heads = state.link.heads();
    let offset = state.link.map_clock(&heads);
    for (t_device, p, q, _) in heads {
        state.heads_in += 1;
        let Some(t_source) = wall.0.sim_time_of_wall(t_device - offset) else { continue };
        let pose = Isometry3d {
            translation: Vec3::from_array(p).into(),
            rotation: Quat::from_array(q).normalize(),
        };
        for mut inbox in &mut headsets {
            if inbox.samples.back().is_some_and(|s| s.t_source >= t_source) {
                continue;
            }
            inbox.samples.push_back(HeadsetSample { t_source, pose });
        }
    }
}

fn hl2ss_transmit(
    clock: Res<TrialClock>,
    mut state: ResMut<Hl2ssState>,
    scene: Outbound,
    mut changed: MessageReader<DosesChanged>,
    trial: Res<TrialState>,
    active: Res<ActiveAssist>,
    view: view::ViewInputs,
) {
    let t = clock.t();
    if !changed.is_empty() {
        state.atlas_stale = true;
        changed.clear();
    }
    if t - state.last_scene_t < 1.0 / RUS_HZ - 1e-9 || state.link.scene_stopped() {
        return;
    }
    state.last_scene_t = t;
    let atlas = &scene.surface.0.atlas;
    let layout = state
        .layout
        .get_or_insert_with(|| Arc::new(hl2ss::patches::PatchLayout::new(atlas, RUS_PATCH_M)))
        .clone();
    let colours = (t - state.last_colour_t >= 1.0 / RUS_COLOUR_HZ - 1e-9).then(|| {
        state.last_colour_t = t;
        let c = layout.colours(atlas, &scene.pattern.is_target, &scene.doses.0, scene.pattern.dose);
        (t, Arc::new(c))
    });
    let atlas_png = (state.atlas_stale && t - state.last_atlas_t >= RUS_ATLAS_PERIOD_S - 1e-9)
        .then(|| {
            state.atlas_stale = false;
            state.last_atlas_t = t;
            hl2ss::patches::atlas_picture(
                atlas,
                &scene.pattern.is_target,
                &scene.doses.0,
                scene.pattern.dose,
            )
        });
    let parts = |p: Isometry3d| holospray::convert::iso_parts(&p);
    let poses = scene.poses();
    let a = (1.0 - (-1.0 / (RUS_HZ * RUS_MANNEQUIN_TAU_S)).exp()) as f32;
    state.mannequin = match (state.mannequin, poses.mannequin) {
        (Some(s), Some(m)) if s.translation.distance(m.translation) < RUS_MANNEQUIN_SNAP_M => {
            Some(holospray::systems::interpolate_pose(&s, &m, a))
        }
        (_, m) => m,
    };
    // The footprint as a disc at the aim point, facing the nozzle, as wide as the ring.
    let aim = match (view.aim(), poses.mannequin, poses.nozzle) {
        (Some(a), Some(m), Some(n)) => {
            let centre = Vec3::from_array(a.aim);
            let ring: Vec<f32> =
                a.ring.iter().flatten().map(|p| Vec3::from_array(*p).distance(centre)).collect();
            let diameter = 2.0 * ring.iter().sum::<f32>() / ring.len().max(1) as f32;
            let at = m * centre;
            let normal = (Vec3::from(n.translation) - at).normalize_or(Vec3::Y);
            let pose = Isometry3d {
                translation: at.into(),
                rotation: Quat::from_rotation_arc(Vec3::Y, normal),
            };
            (!ring.is_empty()).then_some((parts(pose), diameter))
        }
        _ => None,
    };
    state.link.update(hl2ss::link::SceneUpdate {
        mannequin: state.mannequin.map(parts),
        robot: poses.robot.map(parts),
        nozzle: poses.nozzle.map(parts),
        target: poses.target.map(|(s, size)| (parts(s.pose), size.to_array())),
        layout: Some(layout),
        colours,
        atlas_png,
        status: view.line(&active.0, &trial),
        aim,
    });
}
