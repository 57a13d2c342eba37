//! The one place that converts between the maths types of the stack (DESIGN §1):
//! Bevy's glam 0.32 (f32, the scene), parry3d's glam 0.33 (f32, ray casts) and nalgebra (f64,
//! estimation). Nothing else converts.

use bevy::math::{Isometry3d, Quat, Vec3, Vec3A};
use parry3d::math::{Pose as PPose, Vector as PVec};

/// Bevy vector → parry vector.
#[inline]
pub fn to_parry(v: Vec3) -> PVec {
    PVec::from_array(v.to_array())
}

/// Parry vector → Bevy vector.
#[inline]
pub fn from_parry(v: PVec) -> Vec3 {
    Vec3::from_array(v.to_array())
}

/// Bevy isometry → parry pose.
#[inline]
pub fn iso_to_parry(iso: &Isometry3d) -> PPose {
    let q = iso.rotation.to_array();
    PPose::from_parts(
        PVec::from_array(Vec3::from(iso.translation).to_array()),
        parry3d::math::Rotation::from_xyzw(q[0], q[1], q[2], q[3]),
    )
}

/// The spray frame of a nozzle at world pose `nozzle` (−Z the spray axis, +X and +Y across),
/// in the frame whose inverse pose is `world_to_local` (a mannequin's, for its surface).
#[must_use]
pub fn local_frame(
    world_to_local: &Isometry3d,
    nozzle: &Isometry3d,
) -> crate::domain::spray::NozzleFrame {
    let p = *world_to_local * *nozzle;
    crate::domain::spray::NozzleFrame {
        origin: to_parry(Vec3::from(p.translation)),
        axis: to_parry(p.rotation * Vec3::NEG_Z),
        across1: to_parry(p.rotation * Vec3::X),
        across2: to_parry(p.rotation * Vec3::Y),
    }
}

/// `[f32; 3]` → Bevy vector.
#[inline]
pub fn vec3(a: [f32; 3]) -> Vec3 {
    Vec3::from_array(a)
}

/// Bevy isometry from a translation and a rotation.
#[inline]
pub fn iso(translation: Vec3, rotation: Quat) -> Isometry3d {
    Isometry3d::new(Vec3A::from(translation), rotation)
}

/// A Bevy isometry as plain arrays: translation, and rotation quaternion (x, y, z, w), for the
/// file formats and viewers that take them.
#[inline]
pub fn iso_parts(iso: &Isometry3d) -> ([f32; 3], [f32; 4]) {
    let (t, q) = (iso.translation, iso.rotation);
    ([t.x, t.y, t.z], [q.x, q.y, q.z, q.w])
}

/// Bevy isometry → nalgebra f64 isometry.
pub fn iso_to_na(iso: &Isometry3d) -> nalgebra::Isometry3<f64> {
    let t = Vec3::from(iso.translation);
    let q = iso.rotation;
    nalgebra::Isometry3::from_parts(
        nalgebra::Translation3::new(t.x as f64, t.y as f64, t.z as f64),
        nalgebra::UnitQuaternion::new_normalize(nalgebra::Quaternion::new(
            q.w as f64, q.x as f64, q.y as f64, q.z as f64,
        )),
    )
}

/// nalgebra f64 isometry → Bevy isometry.
pub fn iso_from_na(iso: &nalgebra::Isometry3<f64>) -> Isometry3d {
    let t = iso.translation.vector;
    let q = iso.rotation.quaternion();
    Isometry3d::new(
        Vec3A::new(t.x as f32, t.y as f32, t.z as f32),
        Quat::from_xyzw(q.i as f32, q.j as f32, q.k as f32, q.w as f32).normalize(),
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn round_trips() {
        let a = iso(
            Vec3::new(1.0, 2.0, 3.0),
            Quat::from_euler(bevy::math::EulerRot::YXZ, 0.3, -0.2, 0.1),
        );
        let b = iso_from_na(&iso_to_na(&a));
        assert!(Vec3::from(a.translation).distance(Vec3::from(b.translation)) < 1e-6);
        assert!(a.rotation.angle_between(b.rotation) < 1e-5);
        let p = iso_to_parry(&a);
        let x = Vec3::new(0.5, -0.25, 2.0);
        assert!(from_parry(p.transform_point(to_parry(x))).distance(a * x) < 1e-5);
    }
}
