//! Plain data: components, resources and messages (DESIGN §2). No logic beyond constructors.

mod assist;
mod bodies;
mod headset;
mod spray;
mod texel;
mod trial;

pub use assist::*;
pub use bodies::*;
pub use headset::*;
pub use spray::*;
pub use texel::*;
pub use trial::*;
