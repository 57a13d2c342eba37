//! holospray's integration tests: one binary (Bevy is linked once), one module per concern.

mod assist;
mod calibration;
mod cli;
mod common;
mod composition;
mod fuzz;
mod headset;
mod hl2ss;
mod lab;
mod mirror;
mod modes;
mod pipeline;
mod placement;
mod record;
mod refusals;
mod rerun;
mod scripted_lab;
mod session;
mod spray_model;
mod study;
mod trial;
mod vrpn_server;
