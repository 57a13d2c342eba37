#![doc = include_str!("../README.md")]

use bevy::math::Isometry3d;
use bevy::prelude::*;
use holospray::components::*;
use holospray::convert::{from_parry, to_parry};
use holospray::domain::rng::{Rng, Stream, stream};
use holospray::domain::spray::{NozzleFrame, sample_offset};
use holospray::systems::FrameSystems;
use std::collections::VecDeque;

/// The nozzle's own frame: the spray along −Z, X and Y across it.
const NOZZLE_FRAME: NozzleFrame = NozzleFrame {
    origin: parry3d::math::Vector::ZERO,
    axis: parry3d::math::Vector::NEG_Z,
    across1: parry3d::math::Vector::X,
    across2: parry3d::math::Vector::Y,
};

/// Spray particles and deposition.
pub struct DepositionPlugin;

impl Plugin for DepositionPlugin {
    fn build(&self, app: &mut App) {
        let seed = app.world().resource::<RunConfig>().0.sim.seed;
        app.insert_resource(SprayRng(stream(seed, Stream::Spray)))
            .init_resource::<Emission>()
            .init_resource::<CastFrame>()
            .init_resource::<ParticlePool>()
            .add_systems(
                FixedUpdate,
                (
                    (
                        update_nozzle_pose,
                        recast_on_mannequin_motion,
                        emit_particles,
                        advance_particles,
                    )
                        .chain()
                        .in_set(FrameSystems::Spray),
                    land_particles.in_set(FrameSystems::Deposit),
                ),
            );
    }
}

/// Landed particles waiting to be reused, and the particles in flight by the step they land
/// in, so a step visits only what is due.
#[derive(Resource, Default)]
pub struct ParticlePool {
    pub parked: Vec<Entity>,
    /// `landings[i]`: the particles landing at step `first_step + i`.
    landings: VecDeque<Vec<Entity>>,
    first_step: u64,
}

impl ParticlePool {
    /// Lists `entity` as landing at time `t` (the first step whose time is at least `t`).
    fn schedule(&mut self, entity: Entity, t: f64, dt: f64) {
        let step = (t / dt).ceil().max(0.0) as u64;
        let step = step.max(self.first_step);
        let i = (step - self.first_step) as usize;
        if self.landings.len() <= i {
            self.landings.resize_with(i + 1, Vec::new);
        }
        self.landings[i].push(entity);
    }
}

/// The random stream of particle directions.
#[derive(Resource)]
pub struct SprayRng(pub Rng);

/// The fraction of a particle carried from one step to the next, so the rate is exact.
#[derive(Resource, Default)]
pub struct Emission {
    pub carry: f64,
}

/// The mannequin pose the particles in flight were cast against, and its epoch.
#[derive(Resource, Default)]
pub struct CastFrame {
    /// The (smoothed) mannequin pose at the last cast of everything in flight.
    pub pose: Option<Isometry3d>,
    /// The mannequin pose averaged over ~50 ms.
    pub smoothed: Option<Isometry3d>,
    pub epoch: u32,
    /// Radius of the mannequin's bounding sphere about its origin, metres.
    pub radius: f32,
}

/// World pose of the nozzle: robot pose · (mount + gantry offset along the robot's +Y).
pub fn update_nozzle_pose(
    robots: Query<(&Pose, &Tracking), With<Robot>>,
    mut nozzles: Query<(&ChildOf, &Nozzle, &mut NozzlePose)>,
) {
    for (parent, nozzle, mut pose) in &mut nozzles {
        let Ok((robot, tracking)) = robots.get(parent.parent()) else {
            continue;
        };
        let current = holospray::systems::nozzle_world_pose(&robot.0, nozzle, nozzle.gantry_offset);
        pose.previous = if pose.tracked { pose.current } else { current };
        pose.current = current;
        pose.tracked = !tracking.stale;
    }
}

/// Emits this step's particles from every nozzle whose valve is open: parked particles are
/// reused first, new entities spawned for the rest.
pub fn emit_particles(
    mut commands: Commands,
    mut pool: ResMut<ParticlePool>,
    mut parked: Query<(&mut SprayParticle, &mut ParticleMotion, &mut Position, &mut Lifetime)>,
    clock: Res<TrialClock>,
    config: Res<RunConfig>,
    surface: Res<MannequinSurface>,
    index: Res<TexelIndex>,
    cast: Res<CastFrame>,
    mut rng: ResMut<SprayRng>,
    mut emission: ResMut<Emission>,
    mut ledger: ResMut<VolumeLedger>,
    mannequin: Query<&Pose, With<Mannequin>>,
    nozzles: Query<(&Nozzle, &NozzlePose, &Valve)>,
) -> Result {
    let n_cfg = &config.0.nozzle;
    let (t, dt) = (clock.t(), clock.dt);
    let world_to_local = mannequin.single()?.0.inverse();
    for (nozzle, pose, trigger) in &nozzles {
        if !trigger.0 {
            continue;
        }
        ledger.valve_open_s += dt;
        let rate = n_cfg.particle_rate_hz as f64;
        let exact = emission.carry + rate * dt;
        let n = exact.floor() as u32;
        emission.carry = exact - n as f64;
        let volume = nozzle.flow_rate / n_cfg.particle_rate_hz;
        let (speed, range) = (n_cfg.particle_speed_m_per_s, n_cfg.range_m);
        // The nozzle's start and end of step in the mannequin's frame too: each particle's ray
        // is cast there.
        let (prev_local, cur_local) =
            (world_to_local * pose.previous, world_to_local * pose.current);
        for i in 0..n {
            // Instant of emission within the step, and the nozzle pose then (a step turns the
            // nozzle by a fraction of a degree, where normalised lerp is slerp to 1e-6).
            let frac = (i as f64 + 0.5) / n as f64;
            let f = frac as f32;
            let t_emit = t - dt + frac * dt;
            let rotation = pose.previous.rotation.lerp(pose.current.rotation, f);
            let origin = Vec3::from(pose.previous.translation.lerp(pose.current.translation, f));
            let local_dir = from_parry(
                NOZZLE_FRAME.direction_of_offset(sample_offset(&mut rng.0, nozzle.cone_half_angle)),
            );
            let dir = rotation * local_dir;
            let local_rotation = prev_local.rotation.lerp(cur_local.rotation, f);
            let local_origin = Vec3::from(prev_local.translation.lerp(cur_local.translation, f));
            let landing = cast_local(
                &surface,
                &index,
                local_origin,
                local_rotation * local_dir,
                range,
                speed,
                t_emit,
            );
            let motion = ParticleMotion { origin, velocity: dir * speed, t_emit };
            let position = origin + motion.velocity * (t - t_emit) as f32;
            let particle =
                SprayParticle { in_flight: true, volume, landing, cast_epoch: cast.epoch };
            let life = Lifetime { t_emit, t_end: landing.t() };
            let reused = pool.parked.pop().and_then(|e| parked.get_mut(e).ok().map(|q| (e, q)));
            let entity = match reused {
                Some((e, (mut p, mut m, mut pos, mut l))) => {
                    (*p, *m, *pos, *l) = (particle, motion, Position(position), life);
                    e
                }
                None => commands.spawn((particle, motion, Position(position), life)).id(),
            };
            pool.schedule(entity, landing.t(), dt);
        }
        let v = n as f64 * volume as f64;
        ledger.emitted += v;
        ledger.airborne += v;
        ledger.particles_emitted += n as u64;
    }
    Ok(())
}

/// Casts a particle from `origin` (world) along unit `dir` for `range` metres against the
/// mannequin whose inverse pose is `world_to_local`; `t0` is the instant it is at `origin`.
fn cast_landing(
    surface: &MannequinSurface,
    index: &TexelIndex,
    world_to_local: &Isometry3d,
    origin: Vec3,
    dir: Vec3,
    range: f32,
    speed: f32,
    t0: f64,
) -> Landing {
    cast_local(
        surface,
        index,
        *world_to_local * origin,
        world_to_local.rotation * dir,
        range,
        speed,
        t0,
    )
}

/// [`cast_landing`] for a ray already in the mannequin's frame.
#[inline]
fn cast_local(
    surface: &MannequinSurface,
    index: &TexelIndex,
    origin: Vec3,
    dir: Vec3,
    range: f32,
    speed: f32,
    t0: f64,
) -> Landing {
    match surface.0.cast(to_parry(origin), to_parry(dir), range) {
        Some(hit) => match hit.texel {
            Some(k) => Landing::Texel {
                texel: index.entities[k as usize],
                t: t0 + (hit.distance / speed) as f64,
            },
            None => Landing::Unmapped { t: t0 + (hit.distance / speed) as f64 },
        },
        None => Landing::Miss { t: t0 + (range / speed) as f64 },
    }
}

/// When the mannequin has moved more than `deposition.recast_tolerance_m` since the particles in
/// flight were cast, casts them again from where they were at the previous step, for the rest
/// of their range, and lists them again by landing step.
pub fn recast_on_mannequin_motion(
    clock: Res<TrialClock>,
    config: Res<RunConfig>,
    surface: Res<MannequinSurface>,
    index: Res<TexelIndex>,
    mut cast: ResMut<CastFrame>,
    mut pool: ResMut<ParticlePool>,
    mannequin: Query<&Pose, With<Mannequin>>,
    mut particles: Query<(Entity, &mut SprayParticle, &ParticleMotion, &mut Lifetime)>,
) -> Result {
    let current = mannequin.single()?.0;
    let Some(reference) = cast.pose else {
        cast.radius = surface
            .0
            .mesh
            .positions
            .iter()
            .map(|p| Vec3::from_array(*p).length())
            .fold(0.0, f32::max);
        cast.pose = Some(current);
        cast.smoothed = Some(current);
        return Ok(());
    };
    // Motion is told from mocap noise on a 50 ms average of the pose: a standing mannequin's
    // jitter averages out there, a moving one's motion does not.
    let a = 1.0 - (-(clock.dt as f32) / 0.05).exp();
    let smoothed =
        holospray::systems::interpolate_pose(&cast.smoothed.unwrap_or(current), &current, a);
    cast.smoothed = Some(smoothed);
    let shift = Vec3::from(smoothed.translation - reference.translation).length()
        + smoothed.rotation.angle_between(reference.rotation) * cast.radius;
    if shift <= config.0.deposition.recast_tolerance_m {
        return Ok(());
    }
    cast.pose = Some(smoothed);
    cast.epoch = cast.epoch.wrapping_add(1);
    // Particles in flight were emitted in earlier steps; this step moves each from where it
    // was at the previous step (or its emission) to where it is now, so the cast starts there —
    // backed off along its path by twice the tolerance (never before its emission), because the
    // surface may have moved up to the tolerance toward it: a hit in the backed-off part means it
    // lands now, not that it flies on inside the mannequin.
    let t_prev = clock.t() - clock.dt;
    let n = &config.0.nozzle;
    let speed = n.particle_speed_m_per_s;
    let back_off = 2.0 * config.0.deposition.recast_tolerance_m;
    let world_to_local = current.inverse();
    pool.landings.clear();
    pool.first_step = clock.step;
    for (entity, mut particle, motion, mut life) in &mut particles {
        if !particle.in_flight {
            continue;
        }
        let t0 = t_prev.max(motion.t_emit);
        let flown = speed * (t0 - motion.t_emit) as f32;
        let left = n.range_m - flown;
        let dir = motion.velocity.normalize_or_zero();
        let back = back_off.min(flown);
        let start = motion.origin + dir * (flown - back);
        particle.landing = if left > 0.0 {
            match cast_landing(
                &surface,
                &index,
                &world_to_local,
                start,
                dir,
                left + back,
                speed,
                t0,
            ) {
                Landing::Texel { texel, t } => {
                    Landing::Texel { texel, t: (t - (back / speed) as f64).max(t0) }
                }
                Landing::Unmapped { t } => {
                    Landing::Unmapped { t: (t - (back / speed) as f64).max(t0) }
                }
                Landing::Miss { t } => Landing::Miss { t: t - (back / speed) as f64 },
            }
        } else {
            Landing::Miss { t: t0 }
        };
        particle.cast_epoch = cast.epoch;
        life.t_end = particle.landing.t();
        pool.schedule(entity, particle.landing.t(), clock.dt);
    }
    Ok(())
}

/// Moves every particle to its position at the step time.
pub fn advance_particles(
    clock: Res<TrialClock>,
    mut particles: Query<(&SprayParticle, &ParticleMotion, &mut Position)>,
) {
    let t = clock.t();
    for (particle, motion, mut pos) in &mut particles {
        if !particle.in_flight {
            continue;
        }
        pos.0 = motion.origin + motion.velocity * (t - motion.t_emit) as f32;
    }
}

/// Lands the particles whose flight ends by this step: their volume goes to their texel's dose
/// (volume / texel area) or to the missed volume. Sends [`DosesChanged`] with the texels hit.
pub fn land_particles(
    clock: Res<TrialClock>,
    mut ledger: ResMut<VolumeLedger>,
    mut pool: ResMut<ParticlePool>,
    mut changed: MessageWriter<DosesChanged>,
    mut touched: Local<Vec<Entity>>,
    mut stamps: Local<Vec<u64>>,
    mut due: Local<Vec<Entity>>,
    mut particles: Query<&mut SprayParticle>,
    mut texels: Query<(&Texel, &mut Dose)>,
) {
    let t = clock.t();
    touched.clear();
    due.clear();
    while pool.first_step <= clock.step {
        let Some(bucket) = pool.landings.pop_front() else {
            pool.first_step = clock.step + 1;
            break;
        };
        pool.first_step += 1;
        due.extend(bucket);
    }
    for &entity in due.iter() {
        let Ok(mut particle) = particles.get_mut(entity) else { continue };
        if !particle.in_flight {
            continue;
        }
        if particle.landing.t() > t {
            // Rounding put it a step early: next step.
            pool.schedule(entity, particle.landing.t(), clock.dt);
            continue;
        }
        particle.in_flight = false;
        pool.parked.push(entity);
        let v = particle.volume as f64;
        ledger.airborne -= v;
        match particle.landing {
            Landing::Texel { texel, .. } => match texels.get_mut(texel) {
                Ok((tx, mut dose)) => {
                    dose.0 += particle.volume / tx.area;
                    ledger.deposited += v;
                    ledger.particles_landed += 1;
                    // Each texel once per step: stamped with the step that last listed it.
                    let k = tx.index as usize;
                    if stamps.len() <= k {
                        stamps.resize(k + 1, u64::MAX);
                    }
                    if stamps[k] != clock.step {
                        stamps[k] = clock.step;
                        touched.push(texel);
                    }
                }
                Err(_) => {
                    ledger.missed += v;
                    ledger.particles_missed += 1;
                    ledger.particles_unmapped += 1;
                }
            },
            Landing::Miss { .. } => {
                ledger.missed += v;
                ledger.particles_missed += 1;
            }
            Landing::Unmapped { .. } => {
                ledger.missed += v;
                ledger.particles_missed += 1;
                ledger.particles_unmapped += 1;
            }
        }
    }
    if !touched.is_empty() {
        changed.write(DosesChanged { texels: touched.clone() });
    }
}
