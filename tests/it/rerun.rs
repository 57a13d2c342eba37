//! The Rerun logger through the app: it changes nothing of a trial, closes its file, keeps the
//! dose texture equal to the doses, and refuses an unusable sink before the trial starts.

use holospray::components::*;
use holospray::config::Config;
use holospray::domain::colour::dose_colour;
use holospray_app::{Source, TrialSetup, load_scene, output, run_to_end};
use holospray_rerun::{RerunSink, RerunState};
use std::path::PathBuf;

fn temp(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("holospray-it-rerun-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir.join(name)
}

fn short() -> Config {
    let mut c = Config::default();
    c.sim.max_duration_s = 6.0;
    c.sim.seed = 3;
    c
}

#[test]
fn logging_changes_nothing_of_the_trial_and_closes_its_file() {
    let c = short();
    let scene = load_scene(&c).unwrap();
    let run = |rerun: Option<RerunSink>| {
        let setup = TrialSetup::new(&c, &scene, Source::default());
        let mut app = setup.with_rerun(rerun.as_ref()).unwrap().build_app().unwrap();
        run_to_end(&mut app);
        assert_eq!(holospray_app::rerun_error(&app), None);
        app
    };
    // In a folder that does not exist yet (made as the MCAP's is).
    let path = temp("fresh").join("sub").join("trial.rrd");
    let _ = std::fs::remove_dir_all(temp("fresh"));
    let plain = run(None);
    let mut logged = run(Some(RerunSink::Save(path.clone())));
    let json = |app: &bevy::app::App| {
        serde_json::to_string(&output::metrics_file(app.world(), 0)).unwrap()
    };
    assert_eq!(json(&plain), json(&logged), "logging changed the trial");
    assert!(!logged.world_mut().resource::<RerunState>().is_open(), "the log was not closed");
    let bytes = std::fs::read(&path).unwrap();
    assert!(bytes.len() > 100_000, "{} bytes", bytes.len());
    assert_eq!(&bytes[..4], b"RRF2", "not an .rrd stream");
    let tail = &bytes[bytes.len() - 16..];
    assert!(tail.windows(8).any(|w| w == b"RRF2FOOT"), "no footer: the file was not finished");
}

#[test]
fn the_logged_texture_is_the_dose_colours_of_every_texel() {
    // Updated texel by texel from the changes of each step; at the end it must equal the
    // colours computed afresh from the final doses.
    let mut c = short();
    c.target.pattern = "strips".into();
    let scene = load_scene(&c).unwrap();
    let options = TrialSetup::new(&c, &scene, Source::default())
        .with_rerun(Some(&RerunSink::Save(temp("texture.rrd"))));
    let mut app = options.unwrap().build_app().unwrap();
    run_to_end(&mut app);
    let world = app.world();
    let doses = &world.resource::<DoseMirror>().0;
    let pattern = world.resource::<TargetPattern>();
    let atlas = &scene.surface.atlas;
    let tex = world.resource::<RerunState>().texture().expect("texture").clone();
    assert!(doses.iter().filter(|d| **d > 0.0).count() > 1000, "too little was sprayed to tell");
    let mut wrong = 0;
    for (k, t) in atlas.texels.iter().enumerate() {
        let i = ((t.iy * tex.width + t.ix) * 3) as usize;
        let want = dose_colour(doses[k], pattern.is_target[k], pattern.dose);
        wrong += (tex.rgb[i..i + 3] != want) as usize;
    }
    assert_eq!(wrong, 0, "{wrong} of {} texels have a stale colour", atlas.texels.len());
}

#[test]
fn an_unusable_sink_is_refused_before_the_trial_with_what_to_do() {
    let c = short();
    let scene = load_scene(&c).unwrap();
    let refuse = |sink: RerunSink| {
        let setup = TrialSetup::new(&c, &scene, Source::default());
        match setup.with_rerun(Some(&sink)).and_then(TrialSetup::build_app) {
            Ok(_) => panic!("accepted"),
            Err(e) => e.to_string(),
        }
    };
    // A folder that cannot be made: its parent is a file.
    let file = temp("a-file");
    std::fs::write(&file, b"not a folder").unwrap();
    let e = refuse(RerunSink::Save(file.join("x").join("trial.rrd")));
    assert!(e.contains("a-file/x") && e.contains("cannot create"), "{e}");
    // A port nothing listens on (bound, then released).
    let port = std::net::TcpListener::bind("127.0.0.1:0").unwrap().local_addr().unwrap().port();
    let e = refuse(RerunSink::Connect(format!("rerun+http://127.0.0.1:{port}/proxy")));
    assert!(e.contains("nothing answers") && e.contains("start a viewer"), "{e}");
}
