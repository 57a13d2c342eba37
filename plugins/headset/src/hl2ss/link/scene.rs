//! The scene on the headset: the objects the link creates, places and colours, each change
//! sent as one display list whose results are all read and checked.

use super::*;

/// What the headset shows, as the link last set it.
#[derive(Default)]
pub(super) struct Scene {
    layout: Option<Arc<PatchLayout>>,
    body: u32,
    robot: u32,
    nozzle: u32,
    atlas: u32,
    /// The placement check's target box.
    target: u32,
    /// The status line's text and the aim's disc.
    text: u32,
    aim: u32,
    patches: Vec<u32>,
    mannequin_at: Option<Pose>,
    robot_at: Option<Pose>,
    nozzle_at: Option<Pose>,
    target_at: Option<(Pose, [f32; 3])>,
    status_shown: Option<String>,
    aim_at: Option<(Pose, f32)>,
    colours: Vec<Srgb8>,
    atlas_visible: bool,
    /// A transform failed: the objects are gone, build again.
    rebuild: bool,
}

/// Sends `commands` as one display list and reads and checks every result: `NotRunning` on
/// `0xFFFFFFFF`, failures counted by command. Returns the results of `commands`.
fn display_list(
    stream: &mut TcpStream,
    shared: &Shared,
    commands: &[RusCommand],
) -> Result<Vec<RusResult>, Fail> {
    let mut out = Vec::new();
    RusCommand::BeginDisplayList.encode(&mut out);
    for c in commands {
        c.encode(&mut out);
    }
    RusCommand::EndDisplayList.encode(&mut out);
    stream.write_all(&out).map_err(|e| e.to_string())?;
    let n = commands.len() + 2;
    // A large batch runs over a few frames; a headset gone quiet is given 5 s. The first
    // 0xFFFFFFFF ends it (the standalone app answers one command a frame).
    let deadline = std::time::Instant::now() + Duration::from_secs(5);
    let mut results = Vec::with_capacity(n);
    let mut word = [0u8; 4];
    for _ in 0..n {
        read_exact_by(stream, &mut word, deadline)?;
        let r = RusResult::of(u32::from_le_bytes(word));
        if r == RusResult::NotRunning {
            return Err(Fail::NotRunning);
        }
        results.push(r);
    }
    let names = std::iter::once("begin_display_list")
        .chain(commands.iter().map(RusCommand::name))
        .chain(std::iter::once("end_display_list"));
    let failed: Vec<&str> =
        names.zip(&results).filter(|(_, r)| **r == RusResult::Failed).map(|(n, _)| n).collect();
    stat(shared, |s| {
        s.display_lists += 1;
        s.commands += n as u64;
        for name in &failed {
            *s.failed.entry(name.to_string()).or_default() += 1;
        }
    });
    Ok(results[1..n - 1].to_vec())
}

fn moved(a: Option<Pose>, b: Option<Pose>, reach: f32) -> bool {
    match (a, b) {
        (Some((pa, qa)), Some((pb, qb))) => {
            let dp = (0..3).map(|i| (pa[i] - pb[i]).powi(2)).sum::<f32>().sqrt();
            let dot = (0..4).map(|i| qa[i] * qb[i]).sum::<f32>().abs().min(1.0);
            dp + 2.0 * dot.acos() * reach >= MOVE_M
        }
        (None, None) => false,
        _ => true,
    }
}

fn rgba(c: Srgb8) -> [f32; 4] {
    [c[0] as f32 / 255.0, c[1] as f32 / 255.0, c[2] as f32 / 255.0, 1.0]
}

/// Where one of the headset's objects goes: its key, its pose and its scale.
#[derive(Debug, Clone, Copy)]
struct Placed {
    key: u32,
    pose: Pose,
    scale: [f32; 3],
}

/// Where each of the mannequin's objects goes, from the mannequin's pose.
fn mannequin_objects(scene: &Scene, layout: &PatchLayout, m: Pose) -> Vec<Placed> {
    let (mp, mq) = m;
    let at = |local: [f32; 3]| {
        let r = rotate(mq, local);
        [mp[0] + r[0], mp[1] + r[1], mp[2] + r[2]]
    };
    let (lo, hi) = layout.bounds;
    let centre = [0, 1, 2].map(|i| 0.5 * (lo[i] + hi[i]));
    let size = [0, 1, 2].map(|i| hi[i] - lo[i]);
    let mut v = Vec::with_capacity(layout.patches.len() + 2);
    // The body: a capsule inside the mannequin (Unity's capsule is 1 × 2 × 1 at scale 1).
    v.push(Placed {
        key: scene.body,
        pose: (at(centre), mq),
        scale: [0.8 * size[0], 0.4 * size[1], 0.8 * size[2]],
    });
    // The atlas quad above the head, facing the mannequin's +z.
    let side = 0.4;
    v.push(Placed {
        key: scene.atlas,
        pose: (at([centre[0], hi[1] + 0.05 + side / 2.0, centre[2]]), mq),
        scale: [side, side, 1.0],
    });
    for (p, &key) in layout.patches.iter().zip(&scene.patches) {
        let q = compose(mq, facing(p.normal));
        v.push(Placed { key, pose: (at(p.position), q), scale: [p.side, p.side, 1.0] });
    }
    v
}

fn place(key: u32, (p, q): Pose, scale: [f32; 3]) -> RusCommand {
    let (position, rotation) = to_unity(p, q);
    RusCommand::SetWorldTransform { key, position, rotation, scale }
}

const ROBOT_SCALE: [f32; 3] = [0.05, 0.2, 0.05];
const NOZZLE_SCALE: [f32; 3] = [0.016, 0.015, 0.016];
const BODY_RGBA: [f32; 4] = [0.35, 0.35, 0.38, 1.0];
const ROBOT_RGBA: [f32; 4] = [0.55, 0.6, 0.68, 1.0];
const NOZZLE_RGBA: [f32; 4] = [0.95, 0.75, 0.2, 1.0];
/// The placement check's target: magenta, half see-through (where the material blends).
const TARGET_RGBA: [f32; 4] = [1.0, 0.15, 0.85, 0.5];
/// The aim's disc: yellow (neither dose scale has it), half see-through.
const AIM_RGBA: [f32; 4] = [1.0, 0.9, 0.0, 0.6];
/// The disc's thickness, metres (Unity's cylinder is 2 tall at scale 1).
const AIM_THICKNESS_M: f32 = 0.002;
/// The status text: its place in front of the eyes (Unity's camera frame: z ahead, y up),
/// font size (TextMeshPro's, at scale 1: hl2ss's text sample uses 0.4 at 1 m) and colour.
const STATUS_AT: [f32; 3] = [0.0, -0.2, 1.2];
const STATUS_FONT: f32 = 0.3;
const STATUS_RGBA: [f32; 4] = [1.0, 1.0, 1.0, 1.0];
/// The scene's objects before the patches: body, robot, nozzle, atlas quad, target box, status
/// text, aim disc.
const FIXED_OBJECTS: usize = 7;

fn aim_scale(diameter: f32) -> [f32; 3] {
    [diameter, 0.5 * AIM_THICKNESS_M, diameter]
}

/// The status text's commands: its text and place (shown), or hidden.
fn status_commands(key: u32, status: &Option<String>) -> Vec<RusCommand> {
    match status {
        Some(text) => vec![
            RusCommand::SetText {
                key,
                font_size: STATUS_FONT,
                rgba: STATUS_RGBA,
                text: text.clone(),
            },
            RusCommand::SetLocalTransform {
                key,
                position: STATUS_AT,
                rotation: [0.0, 0.0, 0.0, 1.0],
                scale: [1.0; 3],
            },
            RusCommand::SetActive { key, active: true },
        ],
        None => vec![RusCommand::SetActive { key, active: false }],
    }
}

/// Builds the scene in one display list (remove all first).
fn build(
    stream: &mut TcpStream,
    shared: &Shared,
    scene: &mut Scene,
    update: &SceneUpdate,
    layout: &Arc<PatchLayout>,
    m: Pose,
) -> Result<(), Fail> {
    let colours: Vec<Srgb8> = match &update.colours {
        Some((_, c)) if c.len() == layout.patches.len() => c.to_vec(),
        _ => vec![[255, 255, 255]; layout.patches.len()],
    };
    let fresh = Scene { patches: vec![0; layout.patches.len()], ..Default::default() };
    let objects = mannequin_objects(&fresh, layout, m);
    let last = |active: bool, placed: Option<(Pose, [f32; 3])>, rgba: [f32; 4]| {
        let mut v = vec![RusCommand::SetActive { key: 0, active }];
        if let Some((pose, scale)) = placed {
            v.push(place(0, pose, scale));
        }
        v.push(RusCommand::SetColor { key: 0, rgba });
        v
    };
    let mut cmds = vec![RusCommand::RemoveAll, RusCommand::SetTargetMode(1)];
    let mut creates = Vec::new();
    let mut add = |cmds: &mut Vec<RusCommand>, create: RusCommand, then: Vec<RusCommand>| {
        creates.push(cmds.len());
        cmds.push(create);
        cmds.extend(then);
    };
    let prim = RusCommand::CreatePrimitive;
    let (body, atlas) = (objects[0], objects[1]);
    add(&mut cmds, prim(Primitive::Capsule), last(true, Some((body.pose, body.scale)), BODY_RGBA));
    add(
        &mut cmds,
        prim(Primitive::Cube),
        last(update.robot.is_some(), update.robot.map(|p| (p, ROBOT_SCALE)), ROBOT_RGBA),
    );
    add(
        &mut cmds,
        prim(Primitive::Cylinder),
        last(update.nozzle.is_some(), update.nozzle.map(|p| (p, NOZZLE_SCALE)), NOZZLE_RGBA),
    );
    // The atlas quad shows once it has a picture.
    add(&mut cmds, prim(Primitive::Quad), last(false, Some((atlas.pose, atlas.scale)), [1.0; 4]));
    add(
        &mut cmds,
        prim(Primitive::Cube),
        last(update.target.is_some(), update.target, TARGET_RGBA),
    );
    add(&mut cmds, RusCommand::CreateText, status_commands(0, &update.status));
    let aim = update.aim.map(|(pose, d)| (pose, aim_scale(d)));
    add(&mut cmds, prim(Primitive::Cylinder), last(aim.is_some(), aim, AIM_RGBA));
    for (k, patch) in objects[2..].iter().enumerate() {
        add(
            &mut cmds,
            prim(Primitive::Quad),
            last(true, Some((patch.pose, patch.scale)), rgba(colours[k])),
        );
    }
    cmds.push(RusCommand::SetTargetMode(0));
    let results = display_list(stream, shared, &cmds)?;
    let mut keys = Vec::with_capacity(creates.len());
    for &i in &creates {
        match results[i] {
            RusResult::Ok(k) => keys.push(k),
            _ => {
                return Err(Fail::Io(format!(
                    "the headset could not create an object ({:?})",
                    cmds[i]
                )));
            }
        }
    }
    *scene = Scene {
        layout: Some(layout.clone()),
        body: keys[0],
        robot: keys[1],
        nozzle: keys[2],
        atlas: keys[3],
        target: keys[4],
        text: keys[5],
        aim: keys[6],
        patches: keys[FIXED_OBJECTS..].to_vec(),
        mannequin_at: Some(m),
        robot_at: update.robot,
        nozzle_at: update.nozzle,
        target_at: update.target,
        status_shown: update.status.clone(),
        aim_at: update.aim,
        colours,
        atlas_visible: false,
        rebuild: false,
    };
    let t = update.colours.as_ref().map(|(t, _)| *t);
    stat(shared, |s| {
        s.scenes_built += 1;
        s.objects = keys.len();
        s.patches = keys.len() - FIXED_OBJECTS;
        if t.is_some() {
            s.picture_t = t;
        }
    });
    Ok(())
}

/// One scene update in one display list: what moved, what changed colour.
fn refresh(
    stream: &mut TcpStream,
    shared: &Shared,
    scene: &mut Scene,
    update: &SceneUpdate,
    layout: &PatchLayout,
) -> Result<(), Fail> {
    let mut cmds = Vec::new();
    let mut placed = Vec::new();
    for (key, now, was, scale) in [
        (scene.robot, update.robot, &mut scene.robot_at, ROBOT_SCALE),
        (scene.nozzle, update.nozzle, &mut scene.nozzle_at, NOZZLE_SCALE),
    ] {
        if let Some(p) = now {
            if was.is_none() {
                cmds.push(RusCommand::SetActive { key, active: true });
            }
            cmds.push(place(key, p, scale));
            placed.push(cmds.len() - 1);
            *was = Some(p);
        }
    }
    // The target: shown where it changed, hidden when none is.
    match (update.target, scene.target_at) {
        (Some(now), was) if was != Some(now) => {
            if was.is_none() {
                cmds.push(RusCommand::SetActive { key: scene.target, active: true });
            }
            cmds.push(place(scene.target, now.0, now.1));
            placed.push(cmds.len() - 1);
        }
        (None, Some(_)) => cmds.push(RusCommand::SetActive { key: scene.target, active: false }),
        _ => {}
    }
    scene.target_at = update.target;
    if update.status != scene.status_shown {
        cmds.extend(status_commands(scene.text, &update.status));
        scene.status_shown = update.status.clone();
    }
    // The aim's disc: placed where it moved, hidden when there is none.
    match (update.aim, scene.aim_at) {
        (Some((pose, d)), was) if moved(was.map(|w| w.0), Some(pose), d) || was.is_none() => {
            if was.is_none() {
                cmds.push(RusCommand::SetActive { key: scene.aim, active: true });
            }
            cmds.push(place(scene.aim, pose, aim_scale(d)));
            placed.push(cmds.len() - 1);
            scene.aim_at = Some((pose, d));
        }
        (None, Some(_)) => {
            cmds.push(RusCommand::SetActive { key: scene.aim, active: false });
            scene.aim_at = None;
        }
        _ => {}
    }
    let (lo, hi) = layout.bounds;
    let reach = (0..3).map(|i| lo[i].abs().max(hi[i].abs()).powi(2)).sum::<f32>().sqrt();
    if let Some(m) = update.mannequin
        && moved(scene.mannequin_at, Some(m), reach)
    {
        for Placed { key, pose, scale } in mannequin_objects(scene, layout, m) {
            cmds.push(place(key, pose, scale));
            placed.push(cmds.len() - 1);
        }
        scene.mannequin_at = Some(m);
    }
    let mut recoloured = Vec::new();
    if let Some((_, colours)) = &update.colours
        && colours.len() == scene.colours.len()
    {
        for (k, (&now, shown)) in colours.iter().zip(&scene.colours).enumerate() {
            if (0..3).any(|j| now[j].abs_diff(shown[j]) >= COLOUR_STEP) {
                cmds.push(RusCommand::SetColor { key: scene.patches[k], rgba: rgba(now) });
                recoloured.push(k);
            }
        }
    }
    if cmds.is_empty() {
        return Ok(());
    }
    let results = display_list(stream, shared, &cmds)?;
    if placed.iter().any(|&i| results[i] == RusResult::Failed) {
        scene.rebuild = true;
        note(shared, "hl2ss: the headset has lost the scene's objects; building it again".into());
        return Ok(());
    }
    if let Some((t, colours)) = &update.colours {
        let changes = recoloured.len() as u64;
        for k in recoloured {
            scene.colours[k] = colours[k];
        }
        let t = *t;
        stat(shared, |s| {
            s.colour_changes += changes;
            s.picture_t = Some(t);
        });
    }
    Ok(())
}

/// The atlas picture, within the budget.
fn texture(
    stream: &mut TcpStream,
    shared: &Shared,
    scene: &mut Scene,
    png: Vec<u8>,
    budget: u64,
) -> Result<(), Fail> {
    let Some((w, h)) = png_size(&png) else { return Ok(()) };
    let cost = texture_cost(w, h);
    let (spent, said) = shared
        .stats
        .lock()
        .map(|s| (s.texture_bytes, s.atlas_over_budget))
        .unwrap_or((u64::MAX, true));
    if spent.saturating_add(cost) > budget {
        // Hidden once (and said once); a quad not yet shown is hidden all the same.
        if scene.atlas_visible || !said {
            display_list(
                stream,
                shared,
                &[RusCommand::SetActive { key: scene.atlas, active: false }],
            )?;
            scene.atlas_visible = false;
            stat(shared, |s| s.atlas_over_budget = true);
            note(
                shared,
                format!(
                    "hl2ss: the atlas quad is hidden: one more picture would pass the budget of \
                     {:.0} MiB of textures (the headset frees none); the patches go on showing \
                     the dose",
                    budget as f64 / (1 << 20) as f64
                ),
            );
        }
        return Ok(());
    }
    let mut cmds = vec![RusCommand::SetTexture { key: scene.atlas, image: png }];
    if !scene.atlas_visible {
        cmds.push(RusCommand::SetActive { key: scene.atlas, active: true });
    }
    let results = display_list(stream, shared, &cmds)?;
    // The texture exists on the headset whether or not the call reports success.
    stat(shared, |s| {
        s.textures_sent += 1;
        s.texture_bytes += cost;
    });
    if results[0] == RusResult::Failed {
        scene.rebuild = true;
    } else {
        scene.atlas_visible = true;
    }
    Ok(())
}

/// Builds the scene, then sends each scene the frame loop hands over, until the link stops.
pub(super) fn run_scene(
    stream: &mut TcpStream,
    shared: &Shared,
    config: &Hl2ssConfig,
    scene: &mut Scene,
) -> Result<(), Fail> {
    while !shared.stop.load(Ordering::Relaxed) {
        let update = {
            let mut slot = shared.slot.lock().map_err(|_| "lock".to_string())?;
            if slot.is_none() {
                slot = shared
                    .wake
                    .wait_timeout(slot, Duration::from_millis(50))
                    .map_err(|_| "lock".to_string())?
                    .0;
            }
            match slot.take() {
                Some(u) => u,
                None => continue,
            }
        };
        let (Some(layout), Some(m)) =
            (update.layout.clone().or(scene.layout.clone()), update.mannequin)
        else {
            continue;
        };
        let same = scene.layout.as_ref().is_some_and(|l| Arc::ptr_eq(l, &layout) || **l == *layout);
        if same {
            // Another trial's equal layout: compared once.
            scene.layout = Some(layout.clone());
        }
        if !same || scene.rebuild {
            build(stream, shared, scene, &update, &layout, m)?;
        } else {
            refresh(stream, shared, scene, &update, &layout)?;
        }
        if let Some(png) = update.atlas_png
            && !scene.rebuild
        {
            texture(stream, shared, scene, png, config.texture_budget_bytes)?;
        }
    }
    Ok(())
}
