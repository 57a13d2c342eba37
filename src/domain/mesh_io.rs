//! Reading a user's mesh (glTF 2.0: `.gltf` with embedded or side-by-side buffers, or `.glb`;
//! Wavefront `.obj`) and writing one (`.obj`, `.glb`), so a lab can bring its own mannequin and
//! paint its own masks over the built-in one's atlas.
//!
//! UVs follow glTF's convention (v down, row 0 at the top of a mask image). OBJ's `vt` has v up,
//! so it is flipped on reading and on writing. Positions are metres in the mesh's own frame; a
//! glTF node hierarchy is flattened with its transforms.

use super::mesh::{MeshError, SurfaceMesh};
use base64::Engine as _;
use std::borrow::Cow;
use std::collections::HashMap;
use std::path::Path;

/// The most vertices, and the most triangles, a mesh may have: 2²² (4.2 million). The largest
/// atlas (`mannequin.atlas_size` 4096) has 16.8 million texels; a mesh with more triangles than
/// a quarter of that has triangles smaller than a texel, and at 32 bytes a vertex it would
/// already hold 134 MB before its atlas and collision mesh are built. Checked as the mesh is
/// read, so that a small file that instances one big mesh many times (glTF nodes) is refused
/// before it is unpacked.
pub const MAX_MESH_VERTICES: usize = 1 << 22;
/// See [`MAX_MESH_VERTICES`].
pub const MAX_MESH_TRIANGLES: usize = 1 << 22;
/// The largest mesh file, or glTF buffer file, read: 1 GiB (a mesh at the limits above is
/// about 200 MB as GLB and 400 MB as OBJ text). Checked on the file's size before reading,
/// so that a buffer URI naming `/dev/zero` or a huge file is refused.
pub const MAX_MESH_FILE_BYTES: u64 = 1 << 30;
/// The deepest glTF node hierarchy walked, and the most mesh instances it may place: a
/// hierarchy that loops back on itself, or nests deeper than any scanned mannequin, is
/// refused.
pub const MAX_GLTF_DEPTH: usize = 64;
/// See [`MAX_GLTF_DEPTH`].
pub const MAX_GLTF_INSTANCES: usize = 65_536;

/// Reads a whole file of at most [`MAX_MESH_FILE_BYTES`].
fn read_limited(p: &Path, what: &str) -> Result<Vec<u8>, MeshError> {
    let meta = std::fs::metadata(p)
        .map_err(|e| MeshError::Read(format!("cannot read {what} {}: {e}", p.display())))?;
    if !meta.is_file() {
        return Err(MeshError::Read(format!("{what} {} is not a file", p.display())));
    }
    if meta.len() > MAX_MESH_FILE_BYTES {
        return Err(MeshError::Read(format!(
            "{what} {} is {} MiB, over the {} MiB a mesh file may be",
            p.display(),
            meta.len() >> 20,
            MAX_MESH_FILE_BYTES >> 20
        )));
    }
    std::fs::read(p)
        .map_err(|e| MeshError::Read(format!("cannot read {what} {}: {e}", p.display())))
}

fn too_many(what: &str, limit: usize) -> MeshError {
    MeshError::Read(format!(
        "the mesh has more than {limit} {what} (holospray's limit: decimate it, e.g. in Blender)"
    ))
}

/// Reads a mesh by its file extension.
pub fn load_mesh(path: &Path) -> Result<SurfaceMesh, MeshError> {
    let read = |p: &Path| read_limited(p, "mesh");
    let ext = path.extension().and_then(|e| e.to_str()).unwrap_or("").to_ascii_lowercase();
    match ext.as_str() {
        "obj" => {
            let bytes = read(path)?;
            let text = String::from_utf8_lossy(&bytes);
            parse_obj(&text)
        }
        "gltf" | "glb" => {
            let bytes = read(path)?;
            parse_gltf(&bytes, path.parent())
        }
        _ => Err(MeshError::Read(format!(
            "{}: unknown mesh format `.{ext}`: use .gltf, .glb or .obj",
            path.display()
        ))),
    }
}

/// Parses Wavefront OBJ text (`v`, `vt`, `vn`, `f` with `v/vt[/vn]`, negative indices, polygons
/// fanned into triangles). Faces without texture coordinates are refused.
pub fn parse_obj(text: &str) -> Result<SurfaceMesh, MeshError> {
    let (mut v, mut vt, mut vn) = (Vec::new(), Vec::new(), Vec::new());
    let mut mesh = SurfaceMesh { positions: vec![], uvs: vec![], normals: None, triangles: vec![] };
    let mut normals: Vec<[f32; 3]> = Vec::new();
    let mut all_have_normals = true;
    let mut map: HashMap<(usize, usize, Option<usize>), u32> = HashMap::new();
    let bad = |line: usize, what: &str| MeshError::Read(format!("OBJ line {line}: {what}"));
    let mut faces_without_uv = 0usize;
    for (n, raw) in text.lines().enumerate() {
        let line_no = n + 1;
        let line = raw.split('#').next().unwrap_or("").trim();
        let mut it = line.split_whitespace();
        let Some(tag) = it.next() else { continue };
        let nums = |it: std::str::SplitWhitespace, k: usize| -> Result<Vec<f32>, MeshError> {
            let vals: Vec<f32> = it
                .take(k)
                .map(|s| {
                    s.parse::<f32>().map_err(|_| bad(line_no, &format!("`{s}` is not a number")))
                })
                .collect::<Result<_, _>>()?;
            if vals.len() < k.min(2) {
                return Err(bad(line_no, "too few numbers"));
            }
            Ok(vals)
        };
        match tag {
            "v" => {
                let p = nums(it, 3)?;
                if p.len() < 3 {
                    return Err(bad(line_no, "a vertex needs x y z"));
                }
                if v.len() == MAX_MESH_VERTICES {
                    return Err(too_many("vertices", MAX_MESH_VERTICES));
                }
                v.push([p[0], p[1], p[2]]);
            }
            "vt" => {
                let p = nums(it, 2)?;
                vt.push([p[0], 1.0 - p[1]]);
            }
            "vn" => {
                let p = nums(it, 3)?;
                if p.len() < 3 {
                    return Err(bad(line_no, "a normal needs x y z"));
                }
                vn.push([p[0], p[1], p[2]]);
            }
            "f" => {
                let mut corners = Vec::new();
                for c in it {
                    let mut parts = c.split('/');
                    let resolve =
                        |s: Option<&str>, len: usize| -> Result<Option<usize>, MeshError> {
                            match s {
                                None | Some("") => Ok(None),
                                Some(s) => {
                                    let i: i64 = s
                                        .parse()
                                        .map_err(|_| bad(line_no, &format!("bad index `{s}`")))?;
                                    let idx = if i > 0 { i - 1 } else { len as i64 + i };
                                    if idx < 0 || idx as usize >= len {
                                        return Err(bad(
                                            line_no,
                                            &format!("index {i} is out of range"),
                                        ));
                                    }
                                    Ok(Some(idx as usize))
                                }
                            }
                        };
                    let pi = resolve(parts.next(), v.len())?
                        .ok_or_else(|| bad(line_no, "a face corner needs a vertex index"))?;
                    let ti = resolve(parts.next(), vt.len())?;
                    let ni = resolve(parts.next(), vn.len())?;
                    let Some(ti) = ti else {
                        faces_without_uv += 1;
                        corners.clear();
                        break;
                    };
                    let key = (pi, ti, ni);
                    let index = *map.entry(key).or_insert_with(|| {
                        mesh.positions.push(v[pi]);
                        mesh.uvs.push(vt[ti]);
                        match ni {
                            Some(ni) => normals.push(vn[ni]),
                            None => {
                                all_have_normals = false;
                                normals.push([0.0; 3]);
                            }
                        }
                        (mesh.positions.len() - 1) as u32
                    });
                    corners.push(index);
                }
                if mesh.positions.len() > MAX_MESH_VERTICES {
                    return Err(too_many("vertices", MAX_MESH_VERTICES));
                }
                for k in 1..corners.len().saturating_sub(1) {
                    if mesh.triangles.len() == MAX_MESH_TRIANGLES {
                        return Err(too_many("triangles", MAX_MESH_TRIANGLES));
                    }
                    mesh.triangles.push([corners[0], corners[k], corners[k + 1]]);
                }
            }
            _ => {}
        }
    }
    if faces_without_uv > 0 {
        return Err(MeshError::NoUvs);
    }
    if mesh.triangles.is_empty() {
        return Err(MeshError::NoTriangles);
    }
    if all_have_normals && !normals.is_empty() {
        mesh.normals = Some(normals);
    }
    Ok(mesh)
}

/// Checks what the `gltf` crate takes for granted, before it is asked to validate or read the
/// file (on such input it panics: found by the `mesh_gltf` fuzz target): a GLB header's length
/// covers the header; every accessor a primitive names exists; positions and normals are
/// `VEC3` floats, texture coordinates `VEC2` floats or normalised `u8`/`u16`, indices `SCALAR`
/// unsigned integers; such an accessor holds at least one element, and its view's stride (if
/// given) is at least an element; a sparse accessor has at least one value; every accessor's
/// last element lies inside its buffer view.
fn check_gltf(root: &gltf::json::Root) -> Result<(), MeshError> {
    use gltf::json::accessor::{ComponentType as C, Type};
    use gltf::json::mesh::Semantic;
    use gltf::json::validation::Checked::Valid;
    for (k, a) in root.accessors.iter().enumerate() {
        if a.sparse.as_ref().is_some_and(|s| s.count.0 == 0) {
            return Err(MeshError::Read(format!("glTF accessor {k} is sparse with no values")));
        }
    }
    for (mi, mesh) in root.meshes.iter().enumerate() {
        for (pi, prim) in mesh.primitives.iter().enumerate() {
            let bad =
                |what: String| MeshError::Read(format!("glTF mesh {mi} primitive {pi}: {what}"));
            let accessor = |i: gltf::json::Index<gltf::json::Accessor>| {
                root.accessors.get(i.value()).ok_or_else(|| {
                    bad(format!(
                        "accessor {} does not exist (the file has {})",
                        i.value(),
                        root.accessors.len()
                    ))
                })
            };
            let is = |a: &gltf::json::Accessor, ty: Type, cs: &[C]| {
                let Some((c, element, stride, _)) = layout(root, a) else { return false };
                a.type_ == Valid(ty) && cs.contains(&c) && a.count.0 >= 1 && stride >= element
            };
            for (semantic, &i) in &prim.attributes {
                let a = accessor(i)?;
                let ok = match semantic {
                    Valid(Semantic::Positions | Semantic::Normals) => is(a, Type::Vec3, &[C::F32]),
                    Valid(Semantic::TexCoords(_)) => is(a, Type::Vec2, &[C::F32, C::U8, C::U16]),
                    _ => true,
                };
                if !ok {
                    return Err(bad(format!(
                        "attribute {semantic:?} is {:?} of {:?}, not what glTF allows for it",
                        a.type_, a.component_type
                    )));
                }
            }
            if let Some(i) = prim.indices {
                let a = accessor(i)?;
                if !is(a, Type::Scalar, &[C::U8, C::U16, C::U32]) {
                    return Err(bad(format!(
                        "indices are {:?} of {:?}, not unsigned integer scalars",
                        a.type_, a.component_type
                    )));
                }
            }
            for target in prim.targets.iter().flatten() {
                for i in [target.positions, target.normals, target.tangents].into_iter().flatten() {
                    accessor(i)?;
                }
            }
        }
    }
    for (k, a) in root.accessors.iter().enumerate() {
        // Its last element inside its buffer view, checked here: the reader's own arithmetic
        // overflows on a count no file can hold.
        let Some((_, element, stride, Some(view))) = layout(root, a) else {
            continue;
        };
        let end = a
            .count
            .0
            .saturating_sub(1)
            .checked_mul(stride as u64)
            .and_then(|n| n.checked_add(element as u64))
            .and_then(|n| n.checked_add(a.byte_offset.map_or(0, |o| o.0)));
        if end.is_none_or(|end| end > view.byte_length.0) {
            return Err(MeshError::Read(format!(
                "glTF accessor {k} ({} elements) does not fit in its buffer view of {} bytes",
                a.count.0, view.byte_length.0
            )));
        }
    }
    Ok(())
}

/// An accessor's component type, its element's bytes and its stride (its view's, or the element
/// when the view gives none), and its view; `None` when its component type or type is invalid.
fn layout<'a>(
    root: &'a gltf::json::Root,
    a: &gltf::json::Accessor,
) -> Option<(gltf::json::accessor::ComponentType, usize, usize, Option<&'a gltf::json::buffer::View>)>
{
    use gltf::json::accessor::GenericComponentType;
    use gltf::json::validation::Checked::Valid;
    let (Valid(GenericComponentType(c)), Valid(ty)) = (a.component_type, a.type_) else {
        return None;
    };
    let element = c.size() * ty.multiplicity();
    let view = a.buffer_view.and_then(|v| root.buffer_views.get(v.value()));
    let stride = view.and_then(|v| v.byte_stride).map_or(element, |s| s.0);
    Some((c, element, stride, view))
}

/// Parses glTF 2.0 (JSON or binary). External buffers are read relative to `dir` (at most
/// [`MAX_MESH_FILE_BYTES`] each); with no `dir`, a buffer outside the file is refused.
pub fn parse_gltf(bytes: &[u8], dir: Option<&Path>) -> Result<SurfaceMesh, MeshError> {
    let invalid =
        |e: &dyn std::fmt::Display| MeshError::Read(format!("not a valid glTF 2.0 file: {e}"));
    if bytes.starts_with(b"glTF")
        && bytes.get(8..12).is_some_and(|l| u32::from_le_bytes(l.try_into().unwrap()) < 12)
    {
        return Err(invalid(&"its GLB header says it is shorter than the header"));
    }
    let gltf = gltf::Gltf::from_slice_without_validation(bytes).map_err(|e| invalid(&e))?;
    check_gltf(gltf.as_json())?;
    {
        use gltf::json::validation::Validate;
        let root = gltf.as_json();
        let mut errors = Vec::new();
        root.validate(root, gltf::json::Path::new, &mut |path, error| {
            errors.push(format!("{}: {error}", path()))
        });
        if !errors.is_empty() {
            return Err(invalid(&errors.join("; ")));
        }
    }
    let mut buffers: Vec<Cow<[u8]>> = Vec::new();
    for buffer in gltf.buffers() {
        let data = match buffer.source() {
            gltf::buffer::Source::Bin => Cow::Borrowed(gltf.blob.as_deref().ok_or_else(|| {
                MeshError::Read("glTF buffer refers to a missing GLB BIN chunk".into())
            })?),
            gltf::buffer::Source::Uri(uri) => {
                if let Some(rest) = uri.strip_prefix("data:") {
                    let b64 = rest.split_once(";base64,").map(|(_, d)| d).ok_or_else(|| {
                        MeshError::Read("glTF data URI is not base64-encoded".into())
                    })?;
                    Cow::Owned(
                        base64::engine::general_purpose::STANDARD
                            .decode(b64)
                            .map_err(|e| MeshError::Read(format!("glTF data URI: {e}")))?,
                    )
                } else {
                    let dir = dir.ok_or_else(|| {
                        MeshError::Read(format!(
                            "glTF buffer {} is a file ({uri}), and this glTF was not read from \
                             a folder to find it in",
                            buffer.index()
                        ))
                    })?;
                    Cow::Owned(read_limited(&dir.join(uri), "glTF buffer")?)
                }
            }
        };
        if data.len() < buffer.length() {
            return Err(MeshError::Read(format!(
                "glTF buffer {} holds {} bytes, the file says {}",
                buffer.index(),
                data.len(),
                buffer.length()
            )));
        }
        buffers.push(data);
    }
    let mut mesh = SurfaceMesh { positions: vec![], uvs: vec![], normals: None, triangles: vec![] };
    let mut normals: Vec<[f32; 3]> = Vec::new();
    let mut all_normals = true;
    let mut any_primitive_without_uv = false;
    let identity =
        [[1.0, 0.0, 0.0, 0.0], [0.0, 1.0, 0.0, 0.0], [0.0, 0.0, 1.0, 0.0], [0.0, 0.0, 0.0, 1.0]];
    let mut instances: Vec<(gltf::Mesh, [[f32; 4]; 4])> = Vec::new();
    let scenes: Vec<gltf::Scene> = gltf.default_scene().into_iter().collect();
    let scenes = if scenes.is_empty() { gltf.scenes().collect() } else { scenes };
    if scenes.is_empty() {
        instances.extend(gltf.meshes().map(|m| (m, identity)));
    }
    // The hierarchy, depth first, without recursion (a file's depth is the file's to choose).
    let mut stack: Vec<(gltf::Node, [[f32; 4]; 4], usize)> = Vec::new();
    for scene in scenes {
        stack.extend(scene.nodes().map(|n| (n, identity, 1)));
        while let Some((node, parent, depth)) = stack.pop() {
            if depth > MAX_GLTF_DEPTH {
                return Err(MeshError::Read(format!(
                    "the glTF node hierarchy is deeper than {MAX_GLTF_DEPTH} (does a node list \
                     its own ancestor as a child?)"
                )));
            }
            let m = mat_mul(parent, node.transform().matrix());
            if let Some(mesh) = node.mesh() {
                if instances.len() == MAX_GLTF_INSTANCES {
                    return Err(MeshError::Read(format!(
                        "the glTF scene places more than {MAX_GLTF_INSTANCES} meshes"
                    )));
                }
                instances.push((mesh, m));
            }
            stack.extend(node.children().map(|c| (c, m, depth + 1)));
        }
    }
    for (gmesh, m) in instances {
        for prim in gmesh.primitives() {
            if prim.mode() != gltf::mesh::Mode::Triangles {
                continue;
            }
            let reader = prim.reader(|b| buffers.get(b.index()).map(|d| &d[..]));
            let Some(pos) = reader.read_positions() else {
                continue;
            };
            if mesh.positions.len() + pos.len() > MAX_MESH_VERTICES {
                return Err(too_many("vertices", MAX_MESH_VERTICES));
            }
            let pos: Vec<[f32; 3]> = pos.collect();
            let Some(uv) = reader.read_tex_coords(0) else {
                any_primitive_without_uv = true;
                continue;
            };
            let uv: Vec<[f32; 2]> = uv.into_f32().collect();
            if uv.len() != pos.len() {
                return Err(MeshError::UvCountMismatch { uvs: uv.len(), vertices: pos.len() });
            }
            let nrm: Option<Vec<[f32; 3]>> = reader.read_normals().map(|n| n.collect());
            let base = mesh.positions.len() as u32;
            mesh.positions.extend(pos.iter().map(|p| transform_point(&m, *p)));
            mesh.uvs.extend(uv);
            match nrm {
                Some(n) if n.len() == pos.len() => {
                    normals.extend(n.iter().map(|v| transform_vector(&m, *v)))
                }
                _ => {
                    all_normals = false;
                    normals.extend(std::iter::repeat_n([0.0; 3], pos.len()));
                }
            }
            let indices: Vec<u32> = match reader.read_indices() {
                Some(i) => i.into_u32().collect(),
                None => (0..pos.len() as u32).collect(),
            };
            if mesh.triangles.len() + indices.len() / 3 > MAX_MESH_TRIANGLES {
                return Err(too_many("triangles", MAX_MESH_TRIANGLES));
            }
            for tri in indices.chunks_exact(3) {
                if tri.iter().any(|&i| i as usize >= pos.len()) {
                    return Err(MeshError::Read("glTF index out of range of its vertices".into()));
                }
                mesh.triangles.push([tri[0] + base, tri[1] + base, tri[2] + base]);
            }
        }
    }
    if mesh.triangles.is_empty() {
        return Err(if any_primitive_without_uv {
            MeshError::NoUvs
        } else {
            MeshError::NoTriangles
        });
    }
    if any_primitive_without_uv {
        return Err(MeshError::NoUvs);
    }
    if all_normals {
        mesh.normals = Some(normals);
    }
    Ok(mesh)
}

fn mat_mul(a: [[f32; 4]; 4], b: [[f32; 4]; 4]) -> [[f32; 4]; 4] {
    // Column-major: c[j][i] = Σ_k a[k][i] · b[j][k]
    let mut c = [[0.0; 4]; 4];
    for j in 0..4 {
        for i in 0..4 {
            c[j][i] = (0..4).map(|k| a[k][i] * b[j][k]).sum();
        }
    }
    c
}

fn transform_point(m: &[[f32; 4]; 4], p: [f32; 3]) -> [f32; 3] {
    [0, 1, 2].map(|i| m[0][i] * p[0] + m[1][i] * p[1] + m[2][i] * p[2] + m[3][i])
}

fn transform_vector(m: &[[f32; 4]; 4], v: [f32; 3]) -> [f32; 3] {
    [0, 1, 2].map(|i| m[0][i] * v[0] + m[1][i] * v[1] + m[2][i] * v[2])
}

/// Writes a mesh as Wavefront OBJ text (v flipped to OBJ's convention).
pub fn write_obj(mesh: &SurfaceMesh) -> String {
    use std::fmt::Write as _;
    let mut s = String::from("# holospray mesh: metres, Y up\n");
    for p in &mesh.positions {
        let _ = writeln!(s, "v {} {} {}", p[0], p[1], p[2]);
    }
    for uv in &mesh.uvs {
        let _ = writeln!(s, "vt {} {}", uv[0], 1.0 - uv[1]);
    }
    for t in &mesh.triangles {
        let _ = writeln!(s, "f {0}/{0} {1}/{1} {2}/{2}", t[0] + 1, t[1] + 1, t[2] + 1);
    }
    s
}

/// Writes a mesh as binary glTF (positions, TEXCOORD_0, u32 indices).
pub fn write_glb(mesh: &SurfaceMesh) -> Vec<u8> {
    let mut bin = Vec::new();
    for p in &mesh.positions {
        for c in p {
            bin.extend_from_slice(&c.to_le_bytes());
        }
    }
    let uv_offset = bin.len();
    for uv in &mesh.uvs {
        for c in uv {
            bin.extend_from_slice(&c.to_le_bytes());
        }
    }
    let idx_offset = bin.len();
    for t in &mesh.triangles {
        for i in t {
            bin.extend_from_slice(&i.to_le_bytes());
        }
    }
    let (mut min, mut max) = ([f32::MAX; 3], [f32::MIN; 3]);
    for p in &mesh.positions {
        for k in 0..3 {
            min[k] = min[k].min(p[k]);
            max[k] = max[k].max(p[k]);
        }
    }
    let n = mesh.positions.len();
    let json = serde_json::json!({
        "asset": {"version": "2.0", "generator": "holospray"},
        "scene": 0,
        "scenes": [{"nodes": [0]}],
        "nodes": [{"mesh": 0, "name": "mannequin"}],
        "meshes": [{"primitives": [{"attributes": {"POSITION": 0, "TEXCOORD_0": 1}, "indices": 2}]}],
        "buffers": [{"byteLength": bin.len()}],
        "bufferViews": [
            {"buffer": 0, "byteOffset": 0, "byteLength": uv_offset, "target": 34962},
            {"buffer": 0, "byteOffset": uv_offset, "byteLength": idx_offset - uv_offset, "target": 34962},
            {"buffer": 0, "byteOffset": idx_offset, "byteLength": bin.len() - idx_offset, "target": 34963}
        ],
        "accessors": [
            {"bufferView": 0, "componentType": 5126, "count": n, "type": "VEC3", "min": min, "max": max},
            {"bufferView": 1, "componentType": 5126, "count": n, "type": "VEC2"},
            {"bufferView": 2, "componentType": 5125, "count": mesh.triangles.len() * 3, "type": "SCALAR"}
        ]
    });
    let mut json_bytes = serde_json::to_vec(&json).expect("JSON of plain values");
    while !json_bytes.len().is_multiple_of(4) {
        json_bytes.push(b' ');
    }
    while !bin.len().is_multiple_of(4) {
        bin.push(0);
    }
    let total = 12 + 8 + json_bytes.len() + 8 + bin.len();
    let mut out = Vec::with_capacity(total);
    out.extend_from_slice(b"glTF");
    out.extend_from_slice(&2u32.to_le_bytes());
    out.extend_from_slice(&(total as u32).to_le_bytes());
    out.extend_from_slice(&(json_bytes.len() as u32).to_le_bytes());
    out.extend_from_slice(b"JSON");
    out.extend_from_slice(&json_bytes);
    out.extend_from_slice(&(bin.len() as u32).to_le_bytes());
    out.extend_from_slice(b"BIN\0");
    out.extend_from_slice(&bin);
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::domain::atlas::build_atlas;
    use crate::domain::mesh::builtin_mannequin;

    #[test]
    fn obj_and_glb_round_trip_the_builtin_mannequin() {
        let m = builtin_mannequin();
        let a = build_atlas(&m, 128, 128).unwrap();
        let obj = parse_obj(&write_obj(&m)).unwrap();
        let glb = parse_gltf(&write_glb(&m), None).unwrap();
        for back in [obj, glb] {
            let b = build_atlas(&back, 128, 128).unwrap();
            assert_eq!(a.texels.len(), b.texels.len());
            assert!((a.area() - b.area()).abs() < 1e-6 * a.area());
            for (x, y) in a.texels.iter().zip(&b.texels) {
                assert_eq!((x.ix, x.iy), (y.ix, y.iy));
            }
        }
    }

    #[test]
    fn obj_refusals() {
        let no_uv = "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n";
        assert_eq!(parse_obj(no_uv), Err(MeshError::NoUvs));
        let no_faces = "v 0 0 0\nv 1 0 0\nvt 0 0\n";
        assert_eq!(parse_obj(no_faces), Err(MeshError::NoTriangles));
        let bad = "v 0 0 0\nv 1 zero 0\n";
        let e = parse_obj(bad).unwrap_err().to_string();
        assert!(e.contains("line 2") && e.contains("zero"), "{e}");
        let out_of_range = "v 0 0 0\nvt 0 0\nf 1/1 2/1 3/1\n";
        assert!(parse_obj(out_of_range).unwrap_err().to_string().contains("out of range"));
        // Quads are fanned, negative indices resolve.
        let quad = "v 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nvt 0 0\nvt 1 0\nvt 1 1\nvt 0 1\nf -4/-4 -3/-3 -2/-2 -1/-1\n";
        let q = parse_obj(quad).unwrap();
        assert_eq!(q.triangles.len(), 2);
        assert_eq!(q.uvs[0], [0.0, 1.0]); // v flipped
    }

    #[test]
    fn gltf_refusals() {
        assert!(parse_gltf(b"{ not json", None).unwrap_err().to_string().contains("glTF"));
        // A glTF mesh without TEXCOORD_0, its buffer in a data URI.
        let json = serde_json::json!({
            "asset": {"version": "2.0"},
            "meshes": [{"primitives": [{"attributes": {"POSITION": 0}}]}],
            "buffers": [{"byteLength": 36, "uri": format!("data:application/octet-stream;base64,{}",
                base64::engine::general_purpose::STANDARD.encode([0u8; 36]))}],
            "bufferViews": [{"buffer": 0, "byteLength": 36}],
            "accessors": [{"bufferView": 0, "componentType": 5126, "count": 3, "type": "VEC3",
                "min": [0, 0, 0], "max": [0, 0, 0]}]
        });
        let e = parse_gltf(json.to_string().as_bytes(), None).unwrap_err();
        assert_eq!(e, MeshError::NoUvs);
    }

    /// A triangle with UVs, its buffer in a data URI; `edit` changes the JSON first; read as
    /// from the folder `dir`.
    fn triangle_gltf_in(
        dir: Option<&Path>,
        edit: impl FnOnce(&mut serde_json::Value),
    ) -> Result<SurfaceMesh, MeshError> {
        let mut bin = Vec::new();
        for v in [0f32, 0., 0., 1., 0., 0., 0., 1., 0., 0., 0., 1., 0., 0., 1.] {
            bin.extend_from_slice(&v.to_le_bytes());
        }
        let b64 = base64::engine::general_purpose::STANDARD.encode(&bin);
        let mut json = serde_json::json!({
            "asset": {"version": "2.0"},
            "scene": 0,
            "scenes": [{"nodes": [0]}],
            "nodes": [{"mesh": 0}],
            "meshes": [{"primitives": [{"attributes": {"POSITION": 0, "TEXCOORD_0": 1}}]}],
            "buffers": [{"byteLength": 60, "uri": format!("data:application/octet-stream;base64,{b64}")}],
            "bufferViews": [{"buffer": 0, "byteLength": 36}, {"buffer": 0, "byteOffset": 36, "byteLength": 24}],
            "accessors": [
                {"bufferView": 0, "componentType": 5126, "count": 3, "type": "VEC3", "min": [0, 0, 0], "max": [1, 1, 0]},
                {"bufferView": 1, "componentType": 5126, "count": 3, "type": "VEC2"}
            ]
        });
        edit(&mut json);
        parse_gltf(json.to_string().as_bytes(), dir)
    }

    fn triangle_gltf(edit: impl FnOnce(&mut serde_json::Value)) -> Result<SurfaceMesh, MeshError> {
        triangle_gltf_in(None, edit)
    }

    /// What the `gltf` crate panics on, and what would ask for unbounded memory or time, is
    /// refused with a message (found by the `mesh_gltf` fuzz target, inputs in
    /// tests/fuzz/regressions).
    #[test]
    fn gltf_bombs_and_what_the_gltf_crate_takes_for_granted_are_refused() {
        assert_eq!(triangle_gltf(|_| {}).unwrap().triangles.len(), 1);
        let said = |e: MeshError| e.to_string();
        // A node that is its own child: a loop, not a stack overflow.
        let e = said(
            triangle_gltf(|j| j["nodes"][0]["children"] = serde_json::json!([0])).unwrap_err(),
        );
        assert!(e.contains("deeper than 64"), "{e}");
        // A buffer that names a device, with no folder given: nothing is read.
        let e = said(triangle_gltf(|j| j["buffers"][0]["uri"] = "/dev/zero".into()).unwrap_err());
        assert!(e.contains("not read from a folder"), "{e}");
        // With a folder, a device is not a file.
        let in_tmp = Some(Path::new("/tmp"));
        let e = said(
            triangle_gltf_in(in_tmp, |j| j["buffers"][0]["uri"] = "/dev/zero".into()).unwrap_err(),
        );
        assert!(e.contains("is not a file"), "{e}");
        // An attribute naming an accessor that is not there (the crate's validation indexes it).
        let e = said(
            triangle_gltf(|j| j["meshes"][0]["primitives"][0]["attributes"]["POSITION"] = 9.into())
                .unwrap_err(),
        );
        assert!(e.contains("accessor 9 does not exist"), "{e}");
        // Texture coordinates as VEC3, indices as floats (the crate's reader asserts on them).
        let e = said(triangle_gltf(|j| j["accessors"][1]["type"] = "VEC3".into()).unwrap_err());
        assert!(e.contains("TexCoords(0)") && e.contains("Vec3"), "{e}");
        let e = said(
            triangle_gltf(|j| j["meshes"][0]["primitives"][0]["indices"] = 1.into()).unwrap_err(),
        );
        assert!(e.contains("indices are"), "{e}");
        // A count whose bytes overflow the reader's arithmetic, and one past its view's end.
        let e = said(
            triangle_gltf(|j| j["accessors"][0]["count"] = 2_222_222_222_222_222_224u64.into())
                .unwrap_err(),
        );
        assert!(e.contains("accessor 0") && e.contains("does not fit"), "{e}");
        let e = said(triangle_gltf(|j| j["accessors"][0]["count"] = 4.into()).unwrap_err());
        assert!(e.contains("does not fit"), "{e}");
        // No elements (the crate's reader computes `count - 1`), or a stride under an element.
        let e = said(triangle_gltf(|j| j["accessors"][1]["count"] = 0.into()).unwrap_err());
        assert!(e.contains("TexCoords(0)"), "{e}");
        let e = said(triangle_gltf(|j| j["bufferViews"][1]["byteStride"] = 4.into()).unwrap_err());
        assert!(e.contains("TexCoords(0)"), "{e}");
        // A GLB header shorter than itself.
        let mut glb = write_glb(&crate::domain::mesh::builtin_mannequin());
        glb[8..12].copy_from_slice(&4u32.to_le_bytes());
        assert!(said(parse_gltf(&glb, None).unwrap_err()).contains("GLB header"));
    }

    #[test]
    fn obj_over_the_vertex_limit_is_refused_as_it_is_read() {
        let mut text = String::with_capacity(MAX_MESH_VERTICES * 8 + 64);
        for _ in 0..=MAX_MESH_VERTICES {
            text.push_str("v 0 0 0\n");
        }
        let e = parse_obj(&text).unwrap_err().to_string();
        assert!(e.contains("more than 4194304 vertices"), "{e}");
    }
}
