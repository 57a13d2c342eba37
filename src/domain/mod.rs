//! Pure domain maths: no Bevy types, unit-tested on their own.

pub mod atlas;
pub mod clock_sync;
pub mod colour;
pub mod dose_image;
pub mod dose_texture;
pub mod figure;
pub mod frame_times;
pub mod mask;
pub mod mesh;
pub mod mesh_io;
pub mod outline;

pub mod metrics;
pub mod reward;
pub mod rng;
pub mod session;
pub mod spray;
pub mod stats;
pub mod surface;
pub mod tlx;
