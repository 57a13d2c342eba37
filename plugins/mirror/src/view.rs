//! The 3D view: the mannequin in its dose colours, the robot with its nozzle on the gantry, the
//! particles, the headset and its view frustum, the mocap and headset-world frames; an orbit
//! camera and a camera at the headset's eye (the AR view as the registration places it).

use crate::runner::TrialRunner;
use crate::shared::{MirrorCamera, PANEL_WIDTH, PLOTS_HEIGHT, PointerOverUi, Shown, ViewCamera};
use bevy::asset::RenderAssetUsages;
use bevy::input::mouse::{AccumulatedMouseMotion, AccumulatedMouseScroll};
use bevy::mesh::{Indices, PrimitiveTopology};
use bevy::prelude::*;
use bevy::render::render_resource::{Extent3d, TextureDimension, TextureFormat};
use holospray::components::*;
use holospray::domain::dose_texture::{CellRect, DoseTexture};

/// The orbit camera's state.
#[derive(Resource, Debug, Clone, Copy)]
pub struct Orbit {
    pub focus: Vec3,
    pub yaw: f32,
    pub pitch: f32,
    pub distance: f32,
}

impl Default for Orbit {
    fn default() -> Self {
        Self { focus: Vec3::new(0.0, 1.15, 0.0), yaw: 0.6, pitch: 0.2, distance: 1.35 }
    }
}

#[derive(Component)]
pub(crate) struct MannequinView;

#[derive(Component)]
pub(crate) struct RobotView;

#[derive(Component)]
pub(crate) struct NozzleView;

/// The dose texture on the mannequin, and what it was painted from.
#[derive(Resource)]
pub(crate) struct DoseView {
    pub image: Handle<Image>,
    pub texture: DoseTexture,
    /// The trial the texture belongs to (a new trial repaints it whole).
    pub trial: u32,
}

/// The target patches' outline on the mannequin (its own frame).
#[derive(Resource, Debug, Clone, Default)]
pub(crate) struct TargetOutline {
    pub segments: Vec<[Vec3; 2]>,
}

impl TargetOutline {
    fn of(world: &World) -> Self {
        let surface = &world.resource::<MannequinSurface>().0;
        let pattern = world.resource::<TargetPattern>();
        let segments =
            holospray::domain::outline::target_outline(&surface.atlas, &pattern.is_target, 0.0015)
                .into_iter()
                .map(|s| s.map(Vec3::from_array))
                .collect();
        Self { segments }
    }
}

/// The headset's horizontal and vertical field of view, degrees (from the trial's config).
#[derive(Resource, Debug, Clone, Copy)]
pub(crate) struct HeadsetFov(pub [f64; 2]);

pub(crate) fn setup(
    mut commands: Commands,
    mut runner: NonSendMut<TrialRunner>,
    mut meshes: ResMut<Assets<Mesh>>,
    mut materials: ResMut<Assets<StandardMaterial>>,
    mut images: ResMut<Assets<Image>>,
) {
    let number = runner.setup.number;
    let world = runner.app.world_mut();
    let nozzle = *world.query::<&Nozzle>().single(world).expect("the core spawns one nozzle");
    let surface = world.resource::<MannequinSurface>().0.clone();
    let pattern = world.resource::<TargetPattern>();
    let doses = world.resource::<DoseMirror>().0.clone();
    let texture = DoseTexture::new(&surface.atlas, &doses, &pattern.is_target, pattern.dose);
    let image = images.add(rgba_image(&texture));
    commands.insert_resource(HeadsetFov(world.resource::<RunConfig>().0.headset.fov_deg));
    commands.insert_resource(TargetOutline::of(world));

    let m = &surface.mesh;
    let mut mesh = Mesh::new(PrimitiveTopology::TriangleList, RenderAssetUsages::default());
    mesh.insert_attribute(Mesh::ATTRIBUTE_POSITION, m.positions.clone());
    mesh.insert_attribute(Mesh::ATTRIBUTE_UV_0, m.uvs.clone());
    mesh.insert_indices(Indices::U32(m.triangles.iter().flatten().copied().collect()));
    match &m.normals {
        Some(n) => mesh.insert_attribute(Mesh::ATTRIBUTE_NORMAL, n.clone()),
        None => mesh.compute_smooth_normals(),
    }
    commands.spawn((
        MannequinView,
        Mesh3d(meshes.add(mesh)),
        // Unlit: the colours on screen are the scheme's (as the headset overlays them).
        MeshMaterial3d(materials.add(StandardMaterial {
            base_color_texture: Some(image.clone()),
            unlit: true,
            ..default()
        })),
        Transform::default(),
    ));
    commands.insert_resource(DoseView { image, texture, trial: number });

    // The robot: a handle and a body, the gantry rail along +Y, the nozzle (−Z sprays).
    let grey =
        materials.add(StandardMaterial { base_color: Color::srgb(0.35, 0.37, 0.4), ..default() });
    let dark =
        materials.add(StandardMaterial { base_color: Color::srgb(0.15, 0.15, 0.17), ..default() });
    let brass = materials.add(StandardMaterial {
        base_color: Color::srgb(0.85, 0.65, 0.2),
        metallic: 0.6,
        ..default()
    });
    commands.spawn((RobotView, Transform::default(), Visibility::default())).with_children(|r| {
        let body = Vec3::new(0.05, nozzle.travel + 0.04, 0.05);
        r.spawn((
            Mesh3d(meshes.add(Cuboid::from_size(body))),
            MeshMaterial3d(grey.clone()),
            Transform::from_translation(nozzle.mount + Vec3::Z * 0.045),
        ));
        r.spawn((
            Mesh3d(meshes.add(Cuboid::new(0.03, 0.03, 0.12))),
            MeshMaterial3d(dark.clone()),
            Transform::from_translation(nozzle.mount + Vec3::new(0.0, -0.02, 0.13)),
        ));
        r.spawn((
            NozzleView,
            Mesh3d(meshes.add(Cylinder::new(0.008, 0.03))),
            MeshMaterial3d(brass.clone()),
            Transform::from_translation(nozzle.mount)
                .with_rotation(Quat::from_rotation_x(std::f32::consts::FRAC_PI_2)),
        ));
    });

    // Floor, light and the camera.
    commands.spawn((
        Mesh3d(meshes.add(Plane3d::default().mesh().size(4.0, 4.0))),
        MeshMaterial3d(materials.add(StandardMaterial {
            base_color: Color::srgb(0.22, 0.23, 0.25),
            perceptual_roughness: 1.0,
            ..default()
        })),
        Transform::from_xyz(0.0, 0.0, 0.0),
    ));
    commands.spawn((
        DirectionalLight { illuminance: 4000.0, shadow_maps_enabled: false, ..default() },
        Transform::from_xyz(1.0, 3.0, 2.0).looking_at(Vec3::new(0.0, 1.0, 0.0), Vec3::Y),
    ));
    commands.insert_resource(GlobalAmbientLight { brightness: 900.0, ..default() });
    // The panels' own camera over the whole window (the 3D camera's viewport leaves them room).
    commands.spawn((
        Camera2d,
        Camera { order: 1, clear_color: ClearColorConfig::None, ..default() },
        bevy_egui::PrimaryEguiContext,
    ));
    // No tonemapping: the dose colours reach the screen as the scheme defines them.
    commands.spawn((
        MirrorCamera,
        Camera3d::default(),
        bevy::core_pipeline::tonemapping::Tonemapping::None,
        Transform::default(),
    ));
}

/// The texture as Bevy's RGBA8 (sRGB) image.
fn rgba_image(texture: &DoseTexture) -> Image {
    let mut image = Image::new_fill(
        Extent3d { width: texture.width, height: texture.height, depth_or_array_layers: 1 },
        TextureDimension::D2,
        &[0, 0, 0, 255],
        TextureFormat::Rgba8UnormSrgb,
        RenderAssetUsages::default(),
    );
    if let Some(data) = image.data.as_mut() {
        copy_rgba(texture, data);
    }
    image
}

fn copy_rgba(texture: &DoseTexture, data: &mut [u8]) {
    for (px, rgb) in data.chunks_exact_mut(4).zip(texture.rgb.chunks_exact(3)) {
        px[..3].copy_from_slice(rgb);
        px[3] = 255;
    }
}

/// Gathers [`Shown`] from the trial.
pub(crate) fn gather(mut runner: NonSendMut<TrialRunner>, mut shown: ResMut<Shown>) {
    let world = runner.app.world_mut();
    let mut s = Shown {
        mannequin: world.query_filtered::<&Pose, With<Mannequin>>().iter(world).next().map(|p| p.0),
        robot: world.query_filtered::<&Pose, With<Robot>>().iter(world).next().map(|p| p.0),
        ..default()
    };
    // The nozzle is the robot's child, with the valve.
    if let Some((nozzle, trigger)) = world.query::<(&Nozzle, &Valve)>().iter(world).next() {
        s.nozzle = Some(*nozzle);
        s.valve_open = trigger.0;
    }
    s.t_ho = world.get_resource::<WorldAlignment>().and_then(|a| a.t_ho);
    if let Some((marker, hp)) =
        world.query_filtered::<(&Pose, &HeadsetPose), With<Headset>>().iter(world).next()
    {
        s.headset_marker = Some(marker.0);
        s.eye = s.t_ho.zip(hp.latest).map(|(t_ho, sample)| t_ho * sample.pose);
    }
    let size = world.resource::<RunConfig>().0.placement.object_size_m.map(|v| v as f32);
    s.validation = world
        .query_filtered::<&Pose, With<ValidationObject>>()
        .iter(world)
        .next()
        .map(|p| (p.0, Vec3::from_array(size)));
    s.target =
        world.get_resource::<PlacementHologram>().and_then(|h| h.shown.map(|t| (t.pose, h.size)));
    s.particles = world
        .query::<(&SprayParticle, &Position, &ParticleMotion)>()
        .iter(world)
        .filter(|(p, _, _)| p.in_flight)
        .map(|(_, x, m)| (x.0, m.velocity.normalize_or_zero()))
        .collect();
    *shown = s;
}

/// Moves the view's bodies to the trial's poses and repaints the texels whose dose changed.
pub(crate) fn sync_scene(
    runner: NonSend<TrialRunner>,
    shown: Res<Shown>,
    mut dose_view: ResMut<DoseView>,
    mut images: ResMut<Assets<Image>>,
    mut upload: ResMut<TextureUpload>,
    mut outline: ResMut<TargetOutline>,
    mut mannequin: Query<
        &mut Transform,
        (With<MannequinView>, Without<RobotView>, Without<NozzleView>),
    >,
    mut robot: Query<
        &mut Transform,
        (With<RobotView>, Without<MannequinView>, Without<NozzleView>),
    >,
    mut nozzle_view: Query<
        &mut Transform,
        (With<NozzleView>, Without<MannequinView>, Without<RobotView>),
    >,
) {
    if let Some(pose) = shown.mannequin {
        for mut t in &mut mannequin {
            *t = Transform::from_isometry(pose);
        }
    }
    if let Some(pose) = shown.robot {
        for mut t in &mut robot {
            *t = Transform::from_isometry(pose);
        }
    }
    if let Some(n) = shown.nozzle {
        for mut t in &mut nozzle_view {
            t.translation = n.mount + Vec3::Y * n.gantry_offset;
        }
    }
    let world = runner.world();
    let pattern = world.resource::<TargetPattern>();
    let doses = &world.resource::<DoseMirror>().0;
    let view = &mut *dose_view;
    upload.rect = None;
    if view.trial != runner.setup.number {
        // A new trial: a new texture (its pattern may differ), uploaded whole.
        let surface = world.resource::<MannequinSurface>().0.clone();
        view.texture = DoseTexture::new(&surface.atlas, doses, &pattern.is_target, pattern.dose);
        view.trial = runner.setup.number;
        if let Some(mut image) = images.get_mut(&view.image)
            && let Some(data) = image.data.as_mut()
        {
            copy_rgba(&view.texture, data);
        }
        view.texture.take_dirty();
        *outline = TargetOutline::of(world);
        return;
    }
    // Only the rectangle of the texels repainted this frame goes to the GPU (render world:
    // `write_dose_texels`); the image asset is left alone, or Bevy would re-upload it whole.
    let (_, rect) = view.texture.update_rect(doses, &pattern.is_target, pattern.dose);
    view.texture.take_dirty();
    if let Some(rect @ CellRect { x, y, width: w, height: h }) = rect {
        let tw = view.texture.width as usize;
        upload.rgba.clear();
        for row in y..y + h {
            let start = (row as usize * tw + x as usize) * 3;
            for rgb in view.texture.rgb[start..start + w as usize * 3].chunks_exact(3) {
                upload.rgba.extend_from_slice(&[rgb[0], rgb[1], rgb[2], 255]);
            }
        }
        upload.rect = Some(rect);
        upload.image = view.image.id();
        // The asset's own pixels kept current without marking it changed (a later whole
        // upload, should Bevy prepare the image again, has today's colours).
        // Only the rectangle's rows, from the bytes just gathered for the GPU.
        if let Some(image) = images.get_mut_untracked(&view.image)
            && let Some(data) = image.data.as_mut()
        {
            let row_bytes = w as usize * 4;
            for (r, src) in upload.rgba.chunks_exact(row_bytes).enumerate() {
                let start = ((y as usize + r) * tw + x as usize) * 4;
                if let Some(dst) = data.get_mut(start..start + row_bytes) {
                    dst.copy_from_slice(src);
                }
            }
        }
    }
}

/// The rectangle of the dose texture repainted this frame, for the render world to write into
/// the GPU texture.
#[derive(Resource, Clone, Default, bevy::render::extract_resource::ExtractResource)]
pub struct TextureUpload {
    pub image: AssetId<Image>,
    pub rect: Option<CellRect>,
    pub rgba: Vec<u8>,
}

/// Render world: writes this frame's repainted rectangle into the mannequin's GPU texture.
pub(crate) fn write_dose_texels(
    upload: Res<TextureUpload>,
    images: Res<bevy::render::render_asset::RenderAssets<bevy::render::texture::GpuImage>>,
    queue: Res<bevy::render::renderer::RenderQueue>,
) {
    use bevy::render::render_resource::{
        Origin3d, TexelCopyBufferLayout, TexelCopyTextureInfo, TextureAspect,
    };
    let Some(CellRect { x, y, width: w, height: h }) = upload.rect else { return };
    let Some(gpu) = images.get(upload.image) else { return };
    if upload.rgba.len() != (w * h * 4) as usize {
        return;
    }
    queue.write_texture(
        TexelCopyTextureInfo {
            texture: &gpu.texture,
            mip_level: 0,
            origin: Origin3d { x, y, z: 0 },
            aspect: TextureAspect::All,
        },
        &upload.rgba,
        TexelCopyBufferLayout { offset: 0, bytes_per_row: Some(w * 4), rows_per_image: Some(h) },
        Extent3d { width: w, height: h, depth_or_array_layers: 1 },
    );
}

/// The particles in flight, the frames, the gantry and the headset with its frustum.
pub(crate) fn draw_gizmos(
    mut gizmos: Gizmos,
    shown: Res<Shown>,
    fov: Res<HeadsetFov>,
    which: Res<ViewCamera>,
    outline: Res<TargetOutline>,
) {
    // The mocap (world) frame at its origin.
    gizmos.axes(Transform::IDENTITY, 0.25);
    if let Some(m) = shown.mannequin {
        let ink = Color::srgb(0.05, 0.05, 0.08);
        for [a, b] in &outline.segments {
            gizmos.line(m * *a, m * *b, ink);
        }
    }
    let spray = Color::srgb(0.45, 0.75, 1.0);
    for &(x, dir) in &shown.particles {
        // A short streak along the flight.
        gizmos.line(x - dir * 0.012, x, spray);
    }
    if let (Some(pose), Some(n)) = (shown.robot, shown.nozzle) {
        gizmos.axes(Transform::from_isometry(pose), 0.08);
        let a = pose * (n.mount - Vec3::Y * n.travel / 2.0);
        let b = pose * (n.mount + Vec3::Y * n.travel / 2.0);
        gizmos.line(a, b, Color::srgb(0.9, 0.9, 0.9));
    }
    if let Some(marker) = shown.headset_marker {
        gizmos.axes(Transform::from_isometry(marker), 0.06);
    }
    if let Some((pose, size)) = shown.validation {
        // The placement check's box, as the motion capture sees it.
        gizmos.cube(Transform::from_isometry(pose).with_scale(size), Color::srgb(0.3, 0.9, 0.5));
    }
    if let Some((pose, size)) = shown.target {
        // The target the headset shows, where it is meant to be (the mocap frame): magenta,
        // as in the headset, with its axes.
        let at = Transform::from_isometry(pose);
        gizmos.cube(at.with_scale(size), Color::srgb(1.0, 0.15, 0.85));
        gizmos.cube(at.with_scale(size * 1.04), Color::srgb(1.0, 0.15, 0.85));
        gizmos.axes(at, size.max_element());
    }
    if let Some(eye) = shown.eye.filter(|_| *which == ViewCamera::Orbit) {
        frustum(&mut gizmos, eye, fov.0, Color::srgb(1.0, 0.8, 0.2));
    }
    if let Some(t_ho) = shown.t_ho {
        // The headset's world frame where the registration puts it.
        gizmos.axes(Transform::from_isometry(t_ho), 0.15);
    }
}

/// A view frustum at `eye` (−Z forward, Y up), 0.3 m deep.
fn frustum(gizmos: &mut Gizmos, eye: Isometry3d, fov_deg: [f64; 2], colour: Color) {
    let d = 0.3;
    let x = (fov_deg[0].to_radians() / 2.0).tan() as f32 * d;
    let y = (fov_deg[1].to_radians() / 2.0).tan() as f32 * d;
    let o = eye * Vec3::ZERO;
    let c =
        [Vec3::new(-x, -y, -d), Vec3::new(x, -y, -d), Vec3::new(x, y, -d), Vec3::new(-x, y, -d)]
            .map(|p| eye * p);
    for p in c {
        gizmos.line(o, p, colour);
    }
    gizmos.lineloop(c, colour);
}

/// Orbit controls (when the pointer is not over a panel) and the camera's pose.
pub(crate) fn move_camera(
    mut orbit: ResMut<Orbit>,
    which: Res<ViewCamera>,
    shown: Res<Shown>,
    buttons: Res<ButtonInput<MouseButton>>,
    motion: Res<AccumulatedMouseMotion>,
    scroll: Res<AccumulatedMouseScroll>,
    over_ui: Res<PointerOverUi>,
    fov: Res<HeadsetFov>,
    mut camera: Query<(&mut Transform, &mut Projection, &mut Camera), With<MirrorCamera>>,
    window: Query<&Window, With<bevy::window::PrimaryWindow>>,
) {
    if !over_ui.pointer {
        let d = motion.delta;
        if buttons.pressed(MouseButton::Left) {
            orbit.yaw -= d.x * 0.008;
            orbit.pitch = (orbit.pitch + d.y * 0.008).clamp(-1.4, 1.4);
        }
        if buttons.pressed(MouseButton::Right) {
            let (yaw, dist) = (orbit.yaw, orbit.distance);
            let right = Vec3::new(yaw.cos(), 0.0, -yaw.sin());
            orbit.focus += (-right * d.x + Vec3::Y * d.y) * 0.0015 * dist;
        }
        if scroll.delta.y != 0.0 {
            orbit.distance = (orbit.distance * (1.0 - scroll.delta.y * 0.1)).clamp(0.2, 8.0);
        }
    }
    let Ok((mut t, mut projection, mut cam)) = camera.single_mut() else { return };
    // The 3D view fills the window beside and above the panels.
    if let Ok(w) = window.single() {
        let scale = w.scale_factor();
        let left = (PANEL_WIDTH * scale) as u32;
        let bottom = (PLOTS_HEIGHT * scale) as u32;
        let (pw, ph) = (w.physical_width(), w.physical_height());
        if pw > left + 16 && ph > bottom + 16 {
            cam.viewport = Some(bevy::camera::Viewport {
                physical_position: UVec2::new(left, 0),
                physical_size: UVec2::new(pw - left, ph - bottom),
                ..default()
            });
        }
    }
    let eye = shown.eye.filter(|_| *which == ViewCamera::Headset);
    let vertical_fov = match eye {
        Some(eye) => {
            *t = Transform::from_isometry(eye);
            (fov.0[1] as f32).to_radians()
        }
        None => {
            let o = *orbit;
            let dir =
                Vec3::new(o.yaw.sin() * o.pitch.cos(), o.pitch.sin(), o.yaw.cos() * o.pitch.cos());
            *t = Transform::from_translation(o.focus + dir * o.distance)
                .looking_at(o.focus, Vec3::Y);
            std::f32::consts::FRAC_PI_4
        }
    };
    if let Projection::Perspective(p) = &mut *projection {
        p.fov = vertical_fov;
        p.near = 0.02;
    }
}

/// The 3D view's systems: the scene built, what to show gathered from the trial, the scene
/// synced and drawn, the camera moved; the dose texture written in the render world.
pub(crate) fn plugin(app: &mut App) {
    use crate::shared::MirrorSystems;
    // A trial with the placement check opens on the mannequin and the check's table together.
    let orbit = app
        .world()
        .get_non_send::<crate::runner::TrialRunner>()
        .filter(|r| r.world().contains_resource::<holospray_placement::PlacementCheck>())
        .map_or_else(Orbit::default, |r| {
            let c = &r.world().resource::<RunConfig>().0.placement;
            let table = Vec3::from_array(
                [0, 1, 2].map(|i| 0.5 * (c.volume_min_m[i] + c.volume_max_m[i]) as f32),
            );
            let focus = 0.5 * (Orbit::default().focus + table);
            Orbit { focus, yaw: 0.9, pitch: 0.55, distance: 1.9 }
        });
    app.insert_resource(orbit)
        .init_resource::<TextureUpload>()
        .add_plugins(
            bevy::render::extract_resource::ExtractResourcePlugin::<TextureUpload>::default(),
        )
        .add_systems(Startup, setup)
        .add_systems(Update, gather.in_set(MirrorSystems::Gather))
        .add_systems(Update, sync_scene.in_set(MirrorSystems::Scene))
        .add_systems(Update, draw_gizmos.in_set(MirrorSystems::Draw))
        .add_systems(Update, move_camera.in_set(MirrorSystems::Camera));
    if let Some(render) = app.get_sub_app_mut(bevy::render::RenderApp) {
        render.add_systems(
            bevy::render::Render,
            write_dose_texels
                .after(bevy::render::RenderSystems::PrepareAssets)
                .before(bevy::render::RenderSystems::Render),
        );
    }
}
