//! The headset link over its real transport: a WebSocket client (tungstenite) against the
//! trial's server on loopback. The pairing token, the messages a client gets, its poses
//! reaching the headset's inbox, and bad input on the socket closing only that connection.

use holospray::components::*;
use holospray::config::Config;
use holospray_app::{Actuator, Mover, RealHeadset, SimHeadset, Source, TrialSetup, load_scene};
use holospray_headset::HeadsetLink;
use holospray_headset::protocol::{KIND_MESH, TexelRect};
use holospray_headset::transport::Transport as _;
use std::io::{Read, Write};
use std::net::TcpStream;
use std::time::Duration;
use tungstenite::Message;

const TOKEN: &str = "0123abcd";

fn app() -> bevy::app::App {
    app_on(holospray_headset::start_server("127.0.0.1:0".parse().unwrap(), TOKEN, 8, None).unwrap())
}

fn app_on(server: std::sync::Arc<holospray_headset::server::Server>) -> bevy::app::App {
    let mut c = Config::default();
    c.sim.max_duration_s = 30.0;
    let scene = load_scene(&c).unwrap();
    let headset = SimHeadset::Real(RealHeadset::WebXr { server, token: TOKEN.into() });
    let source = Source::Simulated { mover: Mover::default(), headset, robot: Actuator::Model };
    let mut app = TrialSetup::new(&c, &scene, source).build_app().unwrap();
    app.update();
    app
}

fn addr(app: &bevy::app::App) -> std::net::SocketAddr {
    url_addr(&app.world().resource::<HeadsetLink>().url().expect("a network link has a URL"))
}

/// The host and port of a link's URL.
fn url_addr(url: &str) -> std::net::SocketAddr {
    let rest = url.split_once("://").map_or(url, |(_, r)| r);
    rest.split('/').next().unwrap().parse().unwrap()
}

/// A self-signed identity for loopback made afresh in a folder of its own (`tag`): the folder,
/// the identity, and whether it was made.
fn loopback_identity(tag: &str) -> (std::path::PathBuf, holospray_headset::tls::TlsIdentity, bool) {
    let dir = std::env::temp_dir().join(format!("holospray-it-{tag}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let names = holospray_headset::tls::local_names("127.0.0.1:0".parse().unwrap());
    let (id, made) = holospray_headset::tls::self_signed(&dir, &names).unwrap();
    (dir, id, made)
}

type Ws = tungstenite::WebSocket<tungstenite::stream::MaybeTlsStream<TcpStream>>;

fn connect(app: &bevy::app::App) -> Ws {
    let (ws, _) = tungstenite::connect(format!("ws://{}/link", addr(app))).unwrap();
    if let tungstenite::stream::MaybeTlsStream::Plain(s) = ws.get_ref() {
        s.set_read_timeout(Some(Duration::from_millis(20))).unwrap();
    }
    ws
}

/// A read that found nothing within the socket's timeout (try again).
fn nothing_yet(e: &tungstenite::Error) -> bool {
    matches!(e, tungstenite::Error::Io(e)
        if matches!(e.kind(), std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut))
}

/// Reads what has arrived, stepping the app between tries, until `done` or ~5 s.
fn read_until(
    app: &mut bevy::app::App,
    ws: &mut Ws,
    mut done: impl FnMut(&Message) -> bool,
) -> Vec<Message> {
    let mut got = Vec::new();
    for _ in 0..250 {
        app.update();
        match ws.read() {
            Ok(m) => {
                let stop = done(&m);
                got.push(m);
                if stop {
                    return got;
                }
            }
            Err(e) if nothing_yet(&e) => {}
            Err(e) => panic!("the link failed: {e} after {got:?}"),
        }
    }
    panic!("not there within the time; got {} messages", got.len());
}

fn close_reason(app: &mut bevy::app::App, ws: &mut Ws) -> String {
    for _ in 0..250 {
        app.update();
        match ws.read() {
            Ok(Message::Close(Some(f))) => return f.reason.to_string(),
            Ok(Message::Close(None)) => return String::new(),
            Ok(_) => {}
            Err(e) if nothing_yet(&e) => {}
            Err(e) => return format!("(no close frame: {e})"),
        }
    }
    panic!("the server never closed the connection");
}

#[test]
fn a_client_pairs_receives_the_scene_and_its_poses_reach_the_headset() {
    let mut app = app();
    // A wrong token: closed with the reason, nothing else.
    let mut bad = connect(&app);
    bad.send(Message::Text(r#"{"type":"hello","version":1,"token":"guess"}"#.into())).unwrap();
    assert_eq!(close_reason(&mut app, &mut bad), "pairing token refused");

    let mut ws = connect(&app);
    let hello = format!(r#"{{"type":"hello","version":1,"token":"{TOKEN}"}}"#);
    ws.send(Message::Text(hello.into())).unwrap();
    let mut mesh_vertices = 0;
    let mut texels = Vec::new();
    let mut welcome = None;
    let got = read_until(&mut app, &mut ws, |m| {
        if let Message::Text(t) = m {
            let v: serde_json::Value = serde_json::from_str(t.as_str()).unwrap();
            if v["type"] == "welcome" {
                welcome = Some(v);
            }
        }
        if let Message::Binary(b) = m {
            if b[0] == KIND_MESH {
                mesh_vertices = u32::from_le_bytes(b[1..5].try_into().unwrap());
            } else if let Some(r) = TexelRect::decode(b) {
                texels.push(r);
            }
        }
        mesh_vertices > 0 && !texels.is_empty()
    });
    let welcome = welcome.expect("a welcome first");
    assert_eq!(welcome["version"], 1);
    assert_eq!(welcome["atlas"], serde_json::json!([256, 256]));
    assert!(matches!(&got[0], Message::Text(_)), "the welcome comes first");
    let positions = app.world().resource::<MannequinSurface>().0.mesh.positions.len();
    assert_eq!(mesh_vertices as usize, positions);
    let full = &texels[0];
    assert_eq!((full.seq, full.x, full.y, full.w, full.h), (1, 0, 0, 256, 256));
    // Poses come (in the mocap frame while unregistered).
    read_until(
        &mut app,
        &mut ws,
        |m| matches!(m, Message::Text(t) if t.as_str().contains("\"poses\"")),
    );

    // The client's viewer pose reaches the headset's inbox, as `P_h`, its time moved from the
    // client's clock onto the trial's by its arrival (no later than the step that took it).
    let pose = r#"{"type":"pose","t":12.5,"p":[0.1,1.6,0.4],"q":[0,0.7071068,0,0.7071068]}"#;
    ws.send(Message::Text(pose.into())).unwrap();
    let mut seen = None;
    for _ in 0..200 {
        app.update();
        let world = app.world_mut();
        let h = world.query::<&HeadsetPose>().single(world).unwrap();
        if let Some(s) =
            h.samples.iter().chain(h.latest.iter()).find(|s| s.pose.translation.x > 0.0)
        {
            seen = Some(*s);
            break;
        }
        std::thread::sleep(Duration::from_millis(5));
    }
    let s = seen.expect("the pose never reached the headset");
    assert_eq!(Vec3::from(s.pose.translation), bevy::prelude::Vec3::new(0.1, 1.6, 0.4));
    let t_trial = app.world().resource::<TrialClock>().t();
    assert!((0.0..=t_trial + 1e-9).contains(&s.t_source), "{} against {t_trial}", s.t_source);
    assert_eq!(app.world().resource::<HeadsetLink>().last_pose.map(|p| p.0), Some(12.5));
    assert!((s.pose.rotation.y - std::f32::consts::FRAC_1_SQRT_2).abs() < 1e-6);
    assert_eq!(app.world().resource::<HeadsetLink>().poses_in, 1);
}

use bevy::prelude::Vec3;

#[test]
fn bad_input_on_the_socket_closes_that_connection_and_the_run_goes_on() {
    let mut app = app();
    let a = addr(&app);
    // Random bytes, a truncated upgrade, a truncated frame: no panic, nothing joins.
    let mut rng = 0x9E37_79B9_7F4A_7C15u64;
    for n in [1usize, 7, 100, 3000] {
        let mut s = TcpStream::connect(a).unwrap();
        let junk: Vec<u8> = (0..n)
            .map(|_| {
                rng ^= rng << 13;
                rng ^= rng >> 7;
                rng ^= rng << 17;
                rng as u8
            })
            .collect();
        let _ = s.write_all(&junk);
    }
    {
        let mut s = TcpStream::connect(a).unwrap();
        let _ =
            s.write_all(b"GET /link HTTP/1.1\r\nHost: x\r\nUpgrade: websocket\r\nConnection: Up");
    }
    // Over the size limit, unknown type, binary, a second hello: each closes with its reason.
    let hello = format!(r#"{{"type":"hello","version":1,"token":"{TOKEN}"}}"#);
    let cases: Vec<(Message, &str)> = vec![
        (Message::Text("x".repeat(10_000).into()), "too large"),
        (Message::Text(r#"{"type":"teleport"}"#.into()), "malformed or unknown"),
        (Message::Binary(vec![1, 2, 3].into()), "text messages only"),
        (Message::Text(hello.clone().into()), "hello twice"),
        (Message::Text(r#"{"type":"pose","t":1,"p":[0,0,0],"q":[0,0,0,0]}"#.into()), "non-finite"),
    ];
    for (bad, why) in cases {
        let mut ws = connect(&app);
        ws.send(Message::Text(hello.clone().into())).unwrap();
        let _ = ws.send(bad);
        let reason = close_reason(&mut app, &mut ws);
        assert!(reason.contains(why), "{why}: closed with `{reason}`");
    }
    // A frame whose header says 100 MB (the limit is protocol::MAX_CLIENT_MESSAGE, 4096 bytes):
    // refused from its header, with the reason, before any of it is read.
    {
        let mut ws = connect(&app);
        ws.send(Message::Text(hello.clone().into())).unwrap();
        if let tungstenite::stream::MaybeTlsStream::Plain(s) = ws.get_mut() {
            let mut frame = vec![0x82, 0xFF];
            frame.extend_from_slice(&100_000_000u64.to_be_bytes());
            frame.extend_from_slice(&[1, 2, 3, 4, 0, 0, 0, 0]);
            s.write_all(&frame).unwrap();
        }
        let reason = close_reason(&mut app, &mut ws);
        assert!(reason.contains("too large"), "a 100 MB frame: closed with `{reason}`");
    }
    // A truncated WebSocket frame after a good hello: that connection ends, nothing else.
    {
        let mut ws = connect(&app);
        ws.send(Message::Text(hello.clone().into())).unwrap();
        if let tungstenite::stream::MaybeTlsStream::Plain(s) = ws.get_mut() {
            let _ = s.write_all(&[0x81, 0xFE, 0x10]);
        }
    }
    // The run goes on and a good client still pairs.
    let t0 = app.world().resource::<TrialClock>().t();
    let mut ws = connect(&app);
    ws.send(Message::Text(hello.into())).unwrap();
    read_until(&mut app, &mut ws, |m| matches!(m, Message::Binary(b) if b[0] == KIND_MESH));
    assert!(app.world().resource::<TrialClock>().t() > t0);
    // The page is served on the same port.
    let mut s = TcpStream::connect(a).unwrap();
    s.write_all(b"GET / HTTP/1.1\r\nHost: x\r\n\r\n").unwrap();
    let mut page = String::new();
    let _ = s.read_to_string(&mut page);
    assert!(
        page.starts_with("HTTP/1.1 200") && page.contains("webgl2"),
        "{}",
        &page[..page.len().min(200)]
    );
}

/// The page's own messages over the socket: a clock probe answered at once with the server's
/// clock (the process's wall clock, between the send and the answer); the session the page
/// entered, logged and kept for the mirror and `headset_link.json`, and a new immersive session
/// sent on to the calibration; its anchor sent on as a [`HeadsetAnchor`]; and each body's pose
/// carrying the time it is from and its velocities.
#[test]
fn the_pages_clock_session_and_anchor_reach_the_trial() {
    let mut app = app();
    let mut ws = connect(&app);
    let hello = format!(r#"{{"type":"hello","version":1,"token":"{TOKEN}"}}"#);
    ws.send(Message::Text(hello.into())).unwrap();
    read_until(&mut app, &mut ws, |m| matches!(m, Message::Binary(b) if b[0] == KIND_MESH));
    let before = holospray::domain::clock_sync::wall_seconds(std::time::Instant::now());
    ws.send(Message::Text(r#"{"type":"clock","id":42,"t":7.5}"#.into())).unwrap();
    let got = read_until(
        &mut app,
        &mut ws,
        |m| matches!(m, Message::Text(t) if t.as_str().contains(r#""type":"clock""#)),
    );
    let after = holospray::domain::clock_sync::wall_seconds(std::time::Instant::now());
    let answer: serde_json::Value = got
        .iter()
        .find_map(|m| match m {
            Message::Text(t) if t.as_str().contains(r#""type":"clock""#) => {
                serde_json::from_str(t.as_str()).ok()
            }
            _ => None,
        })
        .unwrap();
    assert_eq!((answer["id"].as_u64(), answer["t"].as_f64()), (Some(42), Some(7.5)));
    let server = answer["server"].as_f64().unwrap();
    assert!((before..=after).contains(&server), "{before} <= {server} <= {after}");
    // A pose message's bodies: their time on that clock, and velocities.
    let poses = read_until(
        &mut app,
        &mut ws,
        |m| matches!(m, Message::Text(t) if t.as_str().contains(r#""type":"poses""#)),
    );
    let Some(Message::Text(t)) = poses.last() else { panic!() };
    let v: serde_json::Value = serde_json::from_str(t.as_str()).unwrap();
    let robot = &v["robot"];
    let t_robot = robot["t"].as_f64().expect("the robot's pose has its time");
    let now = holospray::domain::clock_sync::wall_seconds(std::time::Instant::now());
    assert!(t_robot <= now && now - t_robot < 5.0, "{t_robot} against {now}");
    assert!(robot["v"].as_array().is_some_and(|a| a.len() == 3), "{robot}");
    assert!(robot["w"].as_array().is_some_and(|a| a.len() == 3), "{robot}");

    let session = r#"{"type":"session","mode":"immersive-vr","blend":"additive","space":"local","features":[],"note":"immersive-ar is not offered"}"#;
    ws.send(Message::Text(session.into())).unwrap();
    let anchor = r#"{"type":"anchor","uuid":"a1b2c3d4-e5f6","p":[0.5,1.0,-0.2],"q":[0,0,0,1],"restored":true}"#;
    ws.send(Message::Text(anchor.into())).unwrap();
    let mut started = 0;
    let mut anchors = Vec::new();
    for _ in 0..500 {
        app.update();
        let w = app.world_mut();
        started +=
            w.resource_mut::<bevy::ecs::message::Messages<HeadsetSessionStarted>>().drain().count();
        anchors.extend(w.resource_mut::<bevy::ecs::message::Messages<HeadsetAnchor>>().drain());
        if started > 0 && !anchors.is_empty() {
            break;
        }
        std::thread::sleep(Duration::from_millis(2));
    }
    let link = app.world().resource::<HeadsetLink>();
    let kept = link.session.as_ref().expect("the page's session kept");
    assert_eq!(
        (kept.mode.as_deref(), kept.blend.as_deref()),
        (Some("immersive-vr"), Some("additive"))
    );
    assert!(
        link.log.iter().any(|(_, l)| l.contains("entered immersive-vr (additive) in local")),
        "{:?}",
        link.log
    );
    assert_eq!(started, 1, "the new session sent on to the calibration");
    assert_eq!(anchors.len(), 1);
    assert_eq!((anchors[0].uuid.as_str(), anchors[0].restored), ("a1b2c3d4-e5f6", true));
    assert!((anchors[0].t_ha.translation.x - 0.5).abs() < 1e-6);
    let summary = link.summary();
    assert_eq!(summary["session"]["space"], "local", "{summary}");
}

/// The mirror's trials share one server: a headset connected during one trial is greeted with
/// the next trial's scene (welcome, mesh, whole texture) without reconnecting.
#[test]
fn a_new_trial_greets_the_headset_already_connected() {
    let server =
        holospray_headset::start_server("127.0.0.1:0".parse().unwrap(), TOKEN, 8, None).unwrap();
    let mut first = app_on(server.clone());
    let mut ws = connect(&first);
    let hello = format!(r#"{{"type":"hello","version":1,"token":"{TOKEN}"}}"#);
    ws.send(Message::Text(hello.into())).unwrap();
    read_until(&mut first, &mut ws, |m| matches!(m, Message::Binary(b) if b[0] == KIND_MESH));
    drop(first);
    let mut second = app_on(server.clone());
    let mut welcomed = false;
    read_until(&mut second, &mut ws, |m| {
        welcomed |= matches!(m, Message::Text(t) if t.as_str().contains("\"welcome\""));
        welcomed
            && matches!(m, Message::Binary(b) if TexelRect::decode(b).is_some_and(|r| r.w == 256))
    });
    assert_eq!(server.clients().len(), 1);
}

/// The mirror builds the next trial before it closes the last one; a headset that joins while
/// the last one is being closed (stepped until its particles land) is greeted by the new one.
#[test]
fn a_headset_joining_while_the_last_trial_closes_is_greeted_by_the_next() {
    let server =
        holospray_headset::start_server("127.0.0.1:0".parse().unwrap(), TOKEN, 8, None).unwrap();
    let mut old = app_on(server.clone());
    for _ in 0..50 {
        old.update();
    }
    let mut new = app_on(server.clone()); // built (and primed) first, as the mirror does
    old.world_mut().resource_mut::<TrialState>().stop_request = Some(StopReason::Operator);
    let mut ws = connect(&old);
    let hello = format!(r#"{{"type":"hello","version":1,"token":"{TOKEN}"}}"#);
    ws.send(Message::Text(hello.into())).unwrap();
    // The old trial closes while the client joins (and sends a pose).
    let pose = r#"{"type":"pose","t":3.0,"p":[0,1.6,0],"q":[0,0,0,1]}"#;
    let mut joined = false;
    for _ in 0..2000 {
        old.update();
        if !joined && server.clients().len() == 1 {
            joined = true;
            ws.send(Message::Text(pose.into())).unwrap();
        }
        if joined && old.world().resource::<TrialState>().phase == TrialPhase::Finished {
            break;
        }
        std::thread::sleep(Duration::from_millis(1));
    }
    assert!(joined, "the client joined during the close");
    drop(old);
    let mut welcomed = false;
    read_until(&mut new, &mut ws, |m| {
        welcomed |= matches!(m, Message::Text(t) if t.as_str().contains("\"welcome\""));
        welcomed && matches!(m, Message::Binary(b) if b[0] == KIND_MESH)
    });
    for _ in 0..5 {
        new.update();
    }
    let link = new.world().resource::<HeadsetLink>();
    assert_eq!(link.primary, Some(1), "the new trial's headset is the client");
    assert_eq!(link.poses_in, 1, "the pose sent during the close reached the new trial");
    let joins = link.log.iter().filter(|(_, s)| s.contains("joined")).count();
    assert_eq!(joins, 1, "greeted once: {:?}", link.log);
}

/// The simulated headset is a client of the same core: its poses go in through the link, and
/// what the link sends it (encoded as for the WebSocket, read by the reference client) is the
/// scene: the mesh, the dose atlas texel for texel, and the nozzle where it truly is.
#[test]
fn the_simulated_headset_goes_through_the_link_and_sees_the_scene() {
    use holospray::domain::dose_texture::DoseTexture;
    let mut c = Config::default();
    c.sim.max_duration_s = 30.0;
    let scene = load_scene(&c).unwrap();
    let source = Source::Simulated {
        mover: Mover::default(),
        headset: SimHeadset::Simulated,
        robot: Actuator::Model,
    };
    let mut app = TrialSetup::new(&c, &scene, source).build_app().unwrap();
    // In: while the trial runs, every headset report goes through the link (the headset
    // reports at its rate from t = 0); a stopped trial leaves them to the next.
    while app.world().resource::<TrialState>().phase == TrialPhase::Running {
        app.update();
    }
    let t_stop = app.world().resource::<TrialClock>().t();
    let reports = (t_stop * c.headset.rate_hz).floor() as u64 + 1;
    let poses_in = app.world().resource::<HeadsetLink>().poses_in;
    assert!(poses_in.abs_diff(reports) <= 1, "{poses_in} poses in, {reports} reported");
    holospray_app::run_to_end(&mut app);
    // More steps after the end: a texel batch (30 Hz: every 8 steps) after the last change,
    // then a poses message from the step the test looks at.
    for _ in 0..16 {
        app.update();
    }
    let mut fresh = false;
    for _ in 0..8 {
        app.update();
        let t = app.world().resource::<TrialClock>().t();
        let sim = app.world().resource::<holospray_sim::SimHeadset>();
        if let Some(holospray_headset::protocol::ServerMessage::Poses { t: sent, .. }) =
            sim.client.view().poses
        {
            fresh = (sent - t).abs() < 1e-9;
        }
        if fresh {
            break;
        }
    }
    assert!(fresh, "a poses message in the last step");
    let world = app.world_mut();
    let nozzle = world.query::<&NozzlePose>().iter(world).next().unwrap().current;
    let world = app.world();
    let sim = world.resource::<holospray_sim::SimHeadset>();
    let link = world.resource::<HeadsetLink>();
    let view = sim.client.view();
    assert!(sim.client.unreadable().is_empty(), "{:?}", sim.client.unreadable());
    assert_eq!(link.poses_in, poses_in, "none after the stop");
    // Out: the session, the mesh, and the atlas equal to a fresh render of the final doses.
    let surface = world.resource::<MannequinSurface>();
    let pattern = world.resource::<TargetPattern>();
    let doses = world.resource::<DoseMirror>();
    assert_eq!(view.session, "area-manual-seed1");
    let mesh = view.mesh.as_ref().expect("the mesh arrived");
    assert_eq!(mesh.positions.len(), surface.0.mesh.positions.len());
    assert_eq!(mesh.indices.len(), surface.0.mesh.triangles.len() * 3);
    let fresh_render =
        DoseTexture::new(&surface.0.atlas, &doses.0, &pattern.is_target, pattern.dose).rgb;
    let sprayed = doses.0.iter().filter(|&&d| d > 0.0).count();
    assert!(sprayed > 1000, "the trial sprayed ({sprayed} texels)");
    assert!(view.texel_messages > 100, "{} texel messages", view.texel_messages);
    assert_eq!(view.gaps, 0);
    let differ = view.rgb.iter().zip(&fresh_render).filter(|(a, b)| a != b).count();
    assert_eq!(differ, 0, "bytes of the atlas the headset has that differ from the doses");
    // The nozzle where it truly is: its pose in the headset's frame, through the headset's
    // true world frame, against the mocap's nozzle pose.
    let (nozzle_h, registered) = view.pose("nozzle").expect("the nozzle's pose");
    assert!(registered, "calibrated by the end of the walk");
    let t_ho = sim.model.t_ho;
    let seen = t_ho * nalgebra::Point3::from(nalgebra::Vector3::from(nozzle_h.p).cast::<f64>());
    let truth = holospray::convert::iso_to_na(&nozzle).translation.vector;
    let error_mm = 1000.0 * (seen.coords - truth).norm();
    let unregistered_mm =
        1000.0 * (nalgebra::Vector3::from(nozzle_h.p).cast::<f64>() - truth).norm();
    println!(
        "{} reports in, {} texel messages, {} bytes",
        link.poses_in,
        view.texel_messages,
        sim.client.bytes_sent()
    );
    println!(
        "nozzle hologram {error_mm:.2} mm from the nozzle ({unregistered_mm:.0} mm apart in the two frames)"
    );
    assert!(error_mm < 10.0, "{error_mm} mm");
    assert!(unregistered_mm > 100.0, "the frames differ: the pose was converted");
}

/// HTTPS and WSS: a TLS client that trusts only the link's self-signed certificate gets the
/// page and pairs; plain HTTP on that port is sent to https://; a garbage handshake ends only
/// its connection.
#[test]
fn over_tls_the_page_and_the_link_work_and_plain_http_is_redirected() {
    use rustls_pki_types::ServerName;
    let (dir, id, made) = loopback_identity("tls");
    assert!(made);
    let server =
        holospray_headset::start_server("127.0.0.1:0".parse().unwrap(), TOKEN, 8, Some(&id))
            .unwrap();
    let url = server.url(TOKEN).unwrap();
    assert!(url.starts_with("https://127.0.0.1:"), "{url}");
    let mut app = app_on(server);
    let addr = addr(&app);

    // The client trusts the one certificate (read back from the PEM file the server kept).
    let mut roots = rustls::RootCertStore::empty();
    use rustls_pki_types::pem::PemObject as _;
    for c in rustls_pki_types::CertificateDer::pem_file_iter(dir.join("cert.pem")).unwrap() {
        roots.add(c.unwrap()).unwrap();
    }
    #[allow(deprecated)]
    let provider = std::sync::Arc::new(rustls::crypto::ring::default_provider());
    let client_config = std::sync::Arc::new(
        rustls::ClientConfig::builder_with_provider(provider)
            .with_safe_default_protocol_versions()
            .unwrap()
            .with_root_certificates(roots)
            .with_no_client_auth(),
    );
    let tls_stream = || {
        let tcp = TcpStream::connect(addr).unwrap();
        tcp.set_read_timeout(Some(Duration::from_millis(20))).unwrap();
        let name = ServerName::try_from("127.0.0.1").unwrap();
        let conn = rustls::ClientConnection::new(client_config.clone(), name).unwrap();
        rustls::StreamOwned::new(conn, tcp)
    };

    // The page over HTTPS.
    // The TLS handshake runs inside the first write and blocks (the server's threads answer
    // it, not the frames): a read timeout of seconds for it, then the short one.
    let mut s = tls_stream();
    s.sock.set_read_timeout(Some(Duration::from_secs(10))).unwrap();
    s.write_all(b"GET / HTTP/1.1\r\nHost: 127.0.0.1\r\n\r\n").unwrap();
    s.sock.set_read_timeout(Some(Duration::from_millis(20))).unwrap();
    let mut page = Vec::new();
    for _ in 0..250 {
        app.update();
        let mut buf = [0u8; 65536];
        match s.read(&mut buf) {
            Ok(0) => break,
            Ok(n) => page.extend_from_slice(&buf[..n]),
            Err(e) if e.kind() == std::io::ErrorKind::UnexpectedEof => break,
            Err(_) => {}
        }
    }
    let page = String::from_utf8_lossy(&page);
    assert!(page.starts_with("HTTP/1.1 200 OK") && page.contains("WebGL2"), "{:.200}", page);

    // The link over WSS: hello, then the welcome and the mesh.
    // The same for the TLS and WebSocket handshakes of the link.
    let handshake = tls_stream();
    handshake.sock.set_read_timeout(Some(Duration::from_secs(10))).unwrap();
    let (mut ws, _) = tungstenite::client(format!("wss://{addr}/link"), handshake).unwrap();
    ws.get_ref().sock.set_read_timeout(Some(Duration::from_millis(20))).unwrap();
    let hello = format!(r#"{{"type":"hello","version":1,"token":"{TOKEN}"}}"#);
    ws.send(Message::Text(hello.into())).unwrap();
    let mut view = holospray_headset::protocol::ClientView::default();
    for _ in 0..500 {
        app.update();
        match ws.read() {
            Ok(Message::Text(t)) => view.text(t.as_str()).unwrap(),
            Ok(Message::Binary(b)) => {
                view.binary(&b).unwrap();
            }
            Ok(_) => {}
            Err(e) if nothing_yet(&e) => {}
            Err(e) => panic!("the link over TLS failed: {e}"),
        }
        if view.mesh.is_some() && view.texel_messages > 0 {
            break;
        }
    }
    assert_eq!(view.version, Some(1));
    assert!(view.mesh.as_ref().is_some_and(|m| m.positions.len() > 1000));
    assert!(view.texel_messages > 0);

    // Plain HTTP on the HTTPS port: a redirect.
    let mut plain = TcpStream::connect(addr).unwrap();
    plain.write_all(b"GET /?x HTTP/1.1\r\nHost: 127.0.0.1:1234\r\n\r\n").unwrap();
    let mut reply = String::new();
    plain.read_to_string(&mut reply).unwrap();
    assert!(reply.starts_with("HTTP/1.1 301"), "{reply}");
    assert!(reply.contains("location: https://127.0.0.1:1234/?x"), "{reply}");

    // A handshake of garbage: only that connection ends.
    let mut junk = TcpStream::connect(addr).unwrap();
    junk.write_all(&[0x16, 3, 1, 0, 5, 1, 2, 3, 4, 5, 0xff, 0xff]).unwrap();
    let mut sink = Vec::new();
    let _ = junk.read_to_end(&mut sink);
    for _ in 0..10 {
        app.update();
    }
    assert_eq!(app.world().resource::<HeadsetLink>().transport.clients().len(), 1);
    let _ = std::fs::remove_dir_all(&dir);
}

/// A client that trickles its request head (plain HTTP), or its TLS handshake, a byte every
/// half second, each read inside the socket's timeout, is closed `HEAD_DEADLINE` after it
/// connected, not when it likes; the server answers a whole request after it.
#[test]
fn a_trickled_request_head_or_tls_handshake_is_closed_at_the_deadline() {
    use holospray_headset::server::HEAD_DEADLINE;
    use std::time::Instant;
    let (dir, id, _) = loopback_identity("trickle");
    let plain =
        holospray_headset::start_server("127.0.0.1:0".parse().unwrap(), TOKEN, 8, None).unwrap();
    let tls = holospray_headset::start_server("127.0.0.1:0".parse().unwrap(), TOKEN, 8, Some(&id))
        .unwrap();
    let (plain_addr, tls_addr) =
        (url_addr(&plain.url(TOKEN).unwrap()), url_addr(&tls.url(TOKEN).unwrap()));
    // Writes `first`, then a byte every 0.5 s until the server closes: how long that took,
    // and how many bytes it took.
    let trickle = |addr: std::net::SocketAddr, first: &'static [u8]| {
        std::thread::spawn(move || {
            let mut tcp = TcpStream::connect(addr).unwrap();
            let t0 = Instant::now();
            tcp.write_all(first).unwrap();
            tcp.set_read_timeout(Some(Duration::from_millis(500))).unwrap();
            let mut sent = first.len();
            loop {
                let mut b = [0u8; 256];
                match tcp.read(&mut b) {
                    Ok(0) => break,
                    Ok(n) => panic!("answered a head that never ended: {:?}", &b[..n]),
                    Err(e)
                        if matches!(
                            e.kind(),
                            std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut
                        ) => {}
                    Err(_) => break, // reset
                }
                assert!(t0.elapsed() < Duration::from_secs(30), "still open after 30 s");
                if tcp.write_all(b"x").is_err() {
                    break;
                }
                sent += 1;
            }
            (t0.elapsed(), sent)
        })
    };
    let head = trickle(plain_addr, b"GET / HTTP/1.1\r\nHost: 127.0.0.1\r\nX-Slow: ");
    // A handshake record's header announcing 512 bytes, then its bytes one by one.
    let hello = trickle(tls_addr, &[0x16, 0x03, 0x01, 0x02, 0x00]);
    for (what, t) in [("request head", head), ("TLS handshake", hello)] {
        let (took, sent) = t.join().unwrap();
        eprintln!("a trickled {what}: closed after {took:.2?}, {sent} bytes");
        assert!(
            took >= HEAD_DEADLINE - Duration::from_millis(100)
                && took < HEAD_DEADLINE + Duration::from_secs(3),
            "a trickled {what} closed after {took:?} (the deadline {HEAD_DEADLINE:?})"
        );
    }
    // The server goes on answering.
    let mut tcp = TcpStream::connect(plain_addr).unwrap();
    tcp.set_read_timeout(Some(Duration::from_secs(5))).unwrap();
    tcp.write_all(b"GET / HTTP/1.1\r\nHost: 127.0.0.1\r\n\r\n").unwrap();
    let mut reply = [0u8; 15];
    tcp.read_exact(&mut reply).unwrap();
    assert_eq!(&reply, b"HTTP/1.1 200 OK");
    let _ = std::fs::remove_dir_all(&dir);
}
