//! Writes the seed corpus, `tests/fuzz/corpus/<target>/…`, from the program's own encoders and
//! assets: `cargo run -p holospray_fuzz --bin holospray-fuzz-seeds -- tests/fuzz/corpus`.
//! (The MCAP seed is a short trial recorded by `holospray simulate`: see tests/fuzz/README.md.)

use holospray::domain::mesh::SurfaceMesh;
use holospray_lab::robot::{Command, State};
use std::path::Path;

fn vrpn_message(t: (u32, u32), sender: i32, kind: i32, payload: &[u8]) -> Vec<u8> {
    let mut b = Vec::new();
    b.extend_from_slice(&(24 + payload.len() as u32).to_be_bytes());
    b.extend_from_slice(&t.0.to_be_bytes());
    b.extend_from_slice(&t.1.to_be_bytes());
    b.extend_from_slice(&sender.to_be_bytes());
    b.extend_from_slice(&kind.to_be_bytes());
    b.extend_from_slice(&0u32.to_be_bytes());
    b.extend_from_slice(payload);
    while b.len() % 8 != 0 {
        b.push(0);
    }
    b
}

fn description(name: &str) -> Vec<u8> {
    let mut p = ((name.len() + 1) as u32).to_be_bytes().to_vec();
    p.extend_from_slice(name.as_bytes());
    p.push(0);
    p
}

fn pos_quat(sensor: i32, p: [f64; 3], q: [f64; 4]) -> Vec<u8> {
    let mut b = sensor.to_be_bytes().to_vec();
    b.extend_from_slice(&sensor.to_be_bytes());
    for v in p.iter().chain(&q) {
        b.extend_from_slice(&v.to_be_bytes());
    }
    b
}

fn vrpn_seeds() -> Vec<(String, Vec<u8>)> {
    let mut s = b"vrpn: ver. 07.35  0\0\0\0\0\0".to_vec();
    s.extend(vrpn_message((1, 0), 0, -1, &description("Robot")));
    s.extend(vrpn_message((1, 0), 1, -1, &description("Head")));
    s.extend(vrpn_message((1, 0), 3, -2, &description("vrpn_Tracker Pos_Quat")));
    for k in 0..6u32 {
        let x = 0.01 * k as f64;
        s.extend(vrpn_message((1, k * 4167), 0, 3, &pos_quat(0, [x, 1.2, 0.3], [0., 0., 0., 1.])));
        s.extend(vrpn_message(
            (1, k * 4167),
            1,
            3,
            &pos_quat(0, [0., 1.6, x], [0., 0.38, 0., 0.92]),
        ));
    }
    let mut bad = s[..200].to_vec();
    bad.extend_from_slice(&[0xff; 24]);
    vec![
        ("stream-1".into(), [&[0u8][..], &s].concat()),
        ("stream-7".into(), [&[6u8][..], &s].concat()),
        ("bad-length".into(), [&[60u8][..], &bad].concat()),
    ]
}

fn robot_seeds() -> Vec<(String, Vec<u8>)> {
    let mut s = Vec::new();
    for k in 0..8u8 {
        let state = State {
            trigger: k % 2 == 0,
            valve: k % 3 == 0,
            heartbeat_tripped: k == 5,
            gantry_m: 0.001 * k as f32 - 0.004,
            last_seq: k,
            device_ms: 1000 + 8 * k as u32,
        };
        s.extend(state.encode(k));
        if k == 3 {
            s.extend_from_slice(&[0xA5, 1, 0x81, 9, 200, 0, 0]);
        }
    }
    let cmd = Command { valve: true, gantry_m: 0.002 }.encode(4);
    vec![
        ("states-1".into(), [&[0u8][..], &s].concat()),
        ("states-5".into(), [&[4u8][..], &s].concat()),
        ("command".into(), [&[2u8][..], &cmd].concat()),
    ]
}

fn si_packet(ts: u64, valid: u32, head: [f32; 9]) -> Vec<u8> {
    use holospray_headset::hl2ss::SI_PAYLOAD;
    let mut b = ts.to_le_bytes().to_vec();
    b.extend_from_slice(&(SI_PAYLOAD as u32).to_le_bytes());
    let mut p = valid.to_le_bytes().to_vec();
    for v in head {
        p.extend_from_slice(&v.to_le_bytes());
    }
    p.resize(SI_PAYLOAD, 0);
    b.extend(p);
    b
}

fn hl2ss_seeds() -> Vec<(String, Vec<u8>)> {
    // The version answer (u16 × 4, little-endian: 1.0.34.0), then SI packets.
    let version = [1u16, 0, 34, 0].iter().flat_map(|v| v.to_le_bytes()).collect::<Vec<u8>>();
    let mut s = version.clone();
    s.extend(si_packet(10_000_000, 1, [0.1, 1.6, -0.2, 0., 0., -1., 0., 1., 0.]));
    s.extend(si_packet(10_166_667, 1, [0.1, 1.6, -0.21, 0.1, 0., -1., 0., 1., 0.]));
    s.extend(si_packet(10_333_333, 0, [0.0; 9]));
    let png = holospray::domain::mask::builtin_png("practice").expect("built in").to_vec();
    vec![
        ("si".into(), s),
        ("si-partial".into(), [&version[..], &si_packet(5, 1, [0.; 9])[..900]].concat()),
        ("png".into(), png),
    ]
}

/// A client's frame: FIN, `opcode`, masked with `key`.
fn client_frame(opcode: u8, fin: bool, payload: &[u8]) -> Vec<u8> {
    let key = [0x37, 0xfa, 0x21, 0x3d];
    let mut b = vec![(fin as u8) << 7 | opcode];
    match payload.len() {
        n if n < 126 => b.push(0x80 | n as u8),
        n if n < 65536 => {
            b.push(0x80 | 126);
            b.extend_from_slice(&(n as u16).to_be_bytes());
        }
        n => {
            b.push(0x80 | 127);
            b.extend_from_slice(&(n as u64).to_be_bytes());
        }
    }
    b.extend_from_slice(&key);
    b.extend(payload.iter().enumerate().map(|(i, v)| v ^ key[i % 4]));
    b
}

const MESSAGES: &[&str] = &[
    r#"{"type":"hello","version":1,"token":"k3q9"}"#,
    r#"{"type":"pose","t":1.5,"p":[0,1.6,0],"q":[0,0,0,1]}"#,
    r#"{"type":"refresh"}"#,
    r#"{"type":"clock","id":7,"t":12.5}"#,
    r#"{"type":"session","mode":"immersive-vr","blend":"additive","space":"local","features":["local"],"note":"local-floor refused"}"#,
    r#"{"type":"session","mode":null,"note":"no WebXR"}"#,
    r#"{"type":"anchor","uuid":"ab-12","p":[0,1,0],"q":[0,0,0,1],"restored":true}"#,
];

fn websocket_seeds() -> Vec<(String, Vec<u8>)> {
    let mut talk = Vec::new();
    for m in MESSAGES {
        talk.extend(client_frame(1, true, m.as_bytes()));
    }
    talk.extend(client_frame(9, true, b"ping"));
    let (a, b) = MESSAGES[1].split_at(20);
    let mut fragmented = client_frame(1, false, a.as_bytes());
    fragmented.extend(client_frame(0, true, b.as_bytes()));
    fragmented.extend(client_frame(8, true, &[0x03, 0xe8]));
    vec![
        ("talk".into(), talk),
        ("fragmented-close".into(), fragmented),
        ("binary".into(), client_frame(2, true, &[1, 2, 3, 4])),
    ]
}

fn headset_message_seeds() -> Vec<(String, Vec<u8>)> {
    MESSAGES
        .iter()
        .enumerate()
        .map(|(i, m)| (format!("message-{i}"), m.as_bytes().to_vec()))
        .collect()
}

fn poses_csv_seeds() -> Vec<(String, Vec<u8>)> {
    use holospray_calibration::poses_csv;
    let mut text = String::from(poses_csv::HEADER);
    text.push('\n');
    for k in 0..6 {
        let t = 0.01 * k as f64;
        text.push_str(&format!("{t},headset,0.1,1.6,{},0,0.1,0,0.995\n", 0.01 * k as f64));
        text.push_str(&format!(
            "{},mocap,0.3,1.2,{},0,0,0.0998,0.995\n",
            t + 0.004,
            -0.01 * k as f64
        ));
    }
    // The same as a spreadsheet might export it: a comment, an index column, the columns in
    // another order, quotes, CRLF, a blank line.
    let mut sheet = String::from("# exported\r\n,\"source\",qw,qx,qy,qz,px,py,pz,t\r\n");
    for k in 0..6 {
        let t = 0.01 * k as f64;
        sheet.push_str(&format!("{k},\"headset\",0.995,0,0.1,0,0.1,1.6,{t},{t}\r\n"));
        sheet.push_str(&format!("{k}, mocap ,0.995,0,0,0.0998,0.3,1.2,-{t},{}\r\n\r\n", t + 0.004));
    }
    vec![("walk".into(), text.into_bytes()), ("sheet".into(), sheet.into_bytes())]
}

fn config_seeds() -> Vec<(String, Vec<u8>)> {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../..");
    let mut out = Vec::new();
    for (name, file) in [("holospray", "assets/holospray.toml"), ("lab", "assets/lab.example.toml")]
    {
        out.push((name.to_string(), std::fs::read(root.join(file)).expect("the asset")));
    }
    out.push(("small".into(), b"seed = 7\n[participant]\nspeed_m_per_s = [0.02, 0.02]\n".to_vec()));
    out
}

fn mask_seeds() -> Vec<(String, Vec<u8>)> {
    ["area", "islands", "practice"]
        .iter()
        .enumerate()
        .map(|(i, n)| {
            let png = holospray::domain::mask::builtin_png(n).expect("built in");
            (n.to_string(), [&[i as u8][..], png].concat())
        })
        .collect()
}

/// A unit cube, each face its own square of the UV plane.
fn cube() -> SurfaceMesh {
    let mut m = SurfaceMesh { positions: vec![], uvs: vec![], normals: None, triangles: vec![] };
    let faces: [([f32; 3], [f32; 3], [f32; 3]); 6] = [
        ([0., 0., 0.], [1., 0., 0.], [0., 1., 0.]),
        ([0., 0., 1.], [0., 1., 0.], [1., 0., 0.]),
        ([0., 0., 0.], [0., 1., 0.], [0., 0., 1.]),
        ([1., 0., 0.], [0., 0., 1.], [0., 1., 0.]),
        ([0., 0., 0.], [0., 0., 1.], [1., 0., 0.]),
        ([0., 1., 0.], [1., 0., 0.], [0., 0., 1.]),
    ];
    for (f, (o, u, v)) in faces.iter().enumerate() {
        let base = m.positions.len() as u32;
        let (cu, cv) = ((f % 3) as f32 / 3.0, (f / 3) as f32 / 2.0);
        for (a, b) in [(0., 0.), (1., 0.), (1., 1.), (0., 1.)] {
            m.positions.push([0, 1, 2].map(|i| 0.1 * (o[i] + a * u[i] + b * v[i])));
            m.uvs.push([cu + 0.3 * a + 0.01, cv + 0.45 * b + 0.02]);
        }
        m.triangles.push([base, base + 1, base + 2]);
        m.triangles.push([base, base + 2, base + 3]);
    }
    m
}

fn mesh_seeds() -> (Vec<(String, Vec<u8>)>, Vec<(String, Vec<u8>)>) {
    use holospray::domain::mesh_io::{write_glb, write_obj};
    let m = cube();
    let obj = vec![
        ("cube".to_string(), write_obj(&m).into_bytes()),
        (
            "quad-negative".to_string(),
            b"v 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nvt 0 0\nvt 1 0\nvt 1 1\nvt 0 1\nvn 0 0 1\nf -4/-4/1 -3/-3/1 -2/-2/1 -1/-1/1\n"
                .to_vec(),
        ),
    ];
    let glb = write_glb(&m);
    let gltf = vec![("cube-glb".to_string(), glb)];
    (obj, gltf)
}

fn main() -> std::process::ExitCode {
    let Some(out) = std::env::args().nth(1) else {
        eprintln!("usage: holospray-fuzz-seeds DIR (writes DIR/<target>/<seed>)");
        return std::process::ExitCode::from(2);
    };
    let (obj, gltf) = mesh_seeds();
    let sets = [
        ("vrpn", vrpn_seeds()),
        ("robot", robot_seeds()),
        ("hl2ss", hl2ss_seeds()),
        ("websocket", websocket_seeds()),
        ("headset_message", headset_message_seeds()),
        ("poses_csv", poses_csv_seeds()),
        ("config", config_seeds()),
        ("mask_png", mask_seeds()),
        ("mesh_obj", obj),
        ("mesh_gltf", gltf),
    ];
    for (target, seeds) in sets {
        let dir = Path::new(&out).join(target);
        if let Err(e) = std::fs::create_dir_all(&dir) {
            eprintln!("{}: {e}", dir.display());
            return std::process::ExitCode::FAILURE;
        }
        for (name, bytes) in seeds {
            if let Err(e) = std::fs::write(dir.join(&name), &bytes) {
                eprintln!("{}: {e}", dir.join(&name).display());
                return std::process::ExitCode::FAILURE;
            }
            println!("{target}/{name}: {} bytes", bytes.len());
        }
    }
    std::process::ExitCode::SUCCESS
}
