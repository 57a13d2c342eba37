//! Bad meshes, masks and settings are refused with a message that says what is wrong.

use holospray::config::Config;
use holospray::domain::mask::builtin_png;
use holospray_app::{SetupError, Source, TrialSetup, load_scene};
use std::path::PathBuf;

fn temp(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("holospray-it-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir.join(name)
}

fn with_mesh(file: &str, contents: &[u8]) -> Result<holospray_app::Scene, SetupError> {
    let path = temp(file);
    std::fs::write(&path, contents).unwrap();
    let mut c = Config::default();
    c.mannequin.mesh = path.display().to_string();
    load_scene(&c)
}

fn with_mask(contents: &[u8]) -> Result<holospray_app::Scene, SetupError> {
    let path = temp(&format!("mask-{}.png", contents.len()));
    std::fs::write(&path, contents).unwrap();
    let mut c = Config::default();
    c.target.pattern = path.display().to_string();
    load_scene(&c)
}

fn png(w: u32, h: u32, value: u8) -> Vec<u8> {
    let img = image::GrayImage::from_pixel(w, h, image::Luma([value]));
    let mut out = std::io::Cursor::new(Vec::new());
    img.write_to(&mut out, image::ImageFormat::Png).unwrap();
    out.into_inner()
}

#[test]
fn meshes_without_uvs_with_overlapping_uvs_or_without_triangles_are_refused() {
    let e =
        with_mesh("nouv.obj", b"v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n").err().unwrap().to_string();
    assert!(e.contains("no UVs"), "{e}");
    let overlap = b"v 0 0 0\nv 1 0 0\nv 0 1 0\nv 0 0 1\nvt 0 0\nvt 1 0\nvt 0 1\nf 1/1 2/2 3/3\nf 1/1 2/2 4/3\n";
    let e = with_mesh("overlap.obj", overlap).err().unwrap().to_string();
    assert!(e.contains("overlapping UVs"), "{e}");
    let e = with_mesh("empty.obj", b"v 0 0 0\nvt 0 0\n").err().unwrap().to_string();
    assert!(e.contains("no triangles"), "{e}");
    let e = with_mesh("garbage.glb", b"glTF\x02\x00\x00\x00garbage").err().unwrap().to_string();
    assert!(e.contains("glTF"), "{e}");
    let e = with_mesh("mesh.stl", b"solid").err().unwrap().to_string();
    assert!(e.contains("unknown mesh format"), "{e}");
    let mut c = Config::default();
    c.mannequin.mesh = "/nonexistent/mannequin.obj".into();
    let e = load_scene(&c).err().unwrap().to_string();
    assert!(e.contains("cannot read") && e.contains("/nonexistent/mannequin.obj"), "{e}");
}

#[test]
fn an_exported_mannequin_loads_back_as_a_user_mesh() {
    let mesh = holospray::domain::mesh::builtin_mannequin();
    for (file, bytes) in [
        ("mannequin.obj", holospray::domain::mesh_io::write_obj(&mesh).into_bytes()),
        ("mannequin.glb", holospray::domain::mesh_io::write_glb(&mesh)),
    ] {
        let scene = with_mesh(file, &bytes).unwrap();
        let builtin = load_scene(&Config::default()).unwrap();
        assert_eq!(scene.surface.atlas.texels.len(), builtin.surface.atlas.texels.len());
        assert_eq!(scene.pattern.is_target, builtin.pattern.is_target, "{file}");
    }
}

#[test]
fn masks_of_another_shape_empty_or_not_png_are_refused_and_other_sizes_resampled() {
    let e = with_mask(&png(300, 100, 255)).err().unwrap().to_string();
    assert!(e.contains("300×100") && e.contains("aspect"), "{e}");
    let e = with_mask(&png(256, 256, 0)).err().unwrap().to_string();
    assert!(e.contains("no target pixel"), "{e}");
    let e = with_mask(b"GIF89a not a png").err().unwrap().to_string();
    assert!(e.contains("PNG"), "{e}");
    // The area pattern at 512×512: resampled to the atlas, and said so.
    let area = image::load_from_memory(builtin_png("area").unwrap()).unwrap();
    let big = area.resize_exact(512, 512, image::imageops::FilterType::Nearest);
    let mut bytes = std::io::Cursor::new(Vec::new());
    big.write_to(&mut bytes, image::ImageFormat::Png).unwrap();
    let scene = with_mask(bytes.get_ref()).unwrap();
    assert_eq!(scene.pattern.resampled_from, Some((512, 512)));
    let builtin = load_scene(&Config::default()).unwrap();
    assert_eq!(scene.pattern.is_target, builtin.pattern.is_target);
    let mut c = Config::default();
    c.target.pattern = "checkerboard".into();
    let e = load_scene(&c).err().unwrap().to_string();
    assert!(e.contains("unknown pattern") && e.contains("islands"), "{e}");
}

#[test]
fn an_unknown_mode_names_the_ones_there_are() {
    let mut c = Config::default();
    c.assist.mode = "telepathic".into();
    let scene = load_scene(&c).unwrap();
    let e = TrialSetup::new(&c, &scene, Source::default()).build_app().err().unwrap().to_string();
    assert!(e.contains("telepathic") && e.contains("manual"), "{e}");
}
