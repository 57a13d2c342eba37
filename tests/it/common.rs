//! Helpers: scripted sources for a headless app, and small test scenes.

use bevy::math::Isometry3d;
use bevy::prelude::*;
use holospray::components::*;
use holospray::config::Config;
use holospray::convert::iso;
use holospray::domain::mesh::SurfaceMesh;
use holospray::domain::surface::Surface;
use holospray::systems::IngestSystems;
use holospray_app::Scene;
use std::sync::Arc;

/// A 1 m × 1 m square in the XY plane at z = 0, facing +Z; UV (0,1) at the origin, so texel
/// `(ix, iy)` of an `n × n` atlas holds x ∈ [ix/n, (ix+1)/n), y ∈ (1 − (iy+1)/n, 1 − iy/n].
pub fn square_mesh() -> SurfaceMesh {
    SurfaceMesh {
        positions: vec![[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [1.0, 1.0, 0.0], [0.0, 1.0, 0.0]],
        uvs: vec![[0.0, 1.0], [1.0, 1.0], [1.0, 0.0], [0.0, 0.0]],
        normals: None,
        triangles: vec![[0, 1, 2], [0, 2, 3]],
    }
}

/// A scene on the square with every texel a target.
pub fn square_scene(atlas: u32, t_dose: f32) -> Scene {
    let surface = Arc::new(Surface::new(square_mesh(), atlas).unwrap());
    let n = surface.atlas.texels.len();
    Scene {
        surface,
        pattern: TargetPattern {
            name: "all".into(),
            is_target: vec![true; n],
            dose: t_dose,
            resampled_from: None,
        },
    }
}

/// A configuration with the mannequin at the world origin.
pub fn config_at_origin() -> Config {
    let mut c = Config::default();
    c.mannequin.position = [0.0, 0.0, 0.0];
    c.mannequin.atlas_size = 8;
    c
}

/// What the scripted sources do at simulation time `t`.
#[derive(Resource, Clone, Copy)]
pub struct Script {
    pub robot: fn(f64) -> Isometry3d,
    pub mannequin: fn(f64) -> Isometry3d,
    pub trigger: fn(f64) -> bool,
    /// Whether the mocap sees the robot at `t` (no sample otherwise).
    pub robot_visible: fn(f64) -> bool,
}

impl Script {
    /// Robot and mannequin still, trigger as given, robot always visible.
    pub fn still(robot: fn(f64) -> Isometry3d, trigger: fn(f64) -> bool) -> Self {
        Self { robot, mannequin: |_| Isometry3d::IDENTITY, trigger, robot_visible: |_| true }
    }
}

/// A robot pose whose nozzle (default mount, gantry centre) sits at `nozzle` pointing along −Z.
pub fn robot_with_nozzle_at(nozzle: Vec3) -> Isometry3d {
    let mount = Vec3::from_array(Config::default().nozzle.mount_offset_m);
    iso(nozzle - mount, Quat::IDENTITY)
}

/// Feeds one exact sample per step to each tracked body (mocap clock = simulation time), and
/// the scripted trigger.
fn feed(
    clock: Res<TrialClock>,
    script: Res<Script>,
    mut bodies: Query<(&mut PoseSamples, Has<Robot>, Has<Mannequin>)>,
    mut triggers: Query<&mut UserTrigger>,
) {
    let t = clock.t();
    for (mut inbox, robot, mannequin) in &mut bodies {
        let pose = if robot {
            if !(script.robot_visible)(t) {
                continue;
            }
            (script.robot)(t)
        } else if mannequin {
            (script.mannequin)(t)
        } else {
            continue;
        };
        inbox.samples.push_back(PoseSample { t_source: t, pose });
    }
    for mut u in &mut triggers {
        u.0 = (script.trigger)(t);
    }
}

/// The core app (no simulated participant) driven by `script`.
pub fn scripted_app(config: &Config, scene: &Scene, script: Script) -> App {
    let mut app = holospray_app::core_app(config, scene);
    app.insert_resource(script).add_systems(FixedUpdate, feed.in_set(IngestSystems::Sources));
    holospray_app::finish_headless(&mut app);
    app
}

/// Doses of all texels, in atlas order.
pub fn doses(app: &mut App) -> Vec<f32> {
    let entities = app.world().resource::<TexelIndex>().entities.clone();
    entities.iter().map(|&e| app.world().get::<Dose>(e).unwrap().0).collect()
}

/// Total volume of the particles in flight.
pub fn airborne(app: &mut App) -> f64 {
    let w = app.world_mut();
    let mut q = w.query::<&SprayParticle>();
    q.iter(w).filter(|p| p.in_flight).map(|p| p.volume as f64).sum()
}

/// Asserts emitted = deposited + missed + airborne, and that airborne is what is in flight.
pub fn assert_conserved(app: &mut App) {
    let l = *app.world().resource::<VolumeLedger>();
    let scale = l.emitted.max(1e-9);
    assert!(
        (l.emitted - (l.deposited + l.missed + l.airborne)).abs() <= 1e-9 * scale,
        "not conserved: {l:?}"
    );
    let flying = airborne(app);
    assert!(
        (flying - l.airborne).abs() <= 1e-6 * scale + 1e-12,
        "airborne {} vs in flight {flying}",
        l.airborne
    );
    // Volume on the texels equals the deposited volume.
    let surface = app.world().resource::<MannequinSurface>().0.clone();
    let on_texels: f64 =
        doses(app).iter().zip(&surface.atlas.texels).map(|(d, t)| *d as f64 * t.area as f64).sum();
    assert!(
        (on_texels - l.deposited).abs() <= 1e-4 * scale + 1e-12,
        "texels hold {on_texels}, ledger {}",
        l.deposited
    );
}

/// A VRPN body of the lab's configuration: `body` (robot, mannequin, headset) on `tracker`,
/// sensor 0, no offset.
pub fn vrpn_body(body: &str, tracker: &str) -> holospray::config::VrpnBody {
    holospray::config::VrpnBody {
        body: body.into(),
        tracker: tracker.into(),
        sensor: 0,
        offset_m: [0.0; 3],
        offset_deg: [0.0; 3],
    }
}
