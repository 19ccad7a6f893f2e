//! glTF/GLB loading: hand-built files checked exactly, and malformed files
//! that must give errors (never panics).

use std::path::{Path, PathBuf};

use mpcvs_scenes::gltf_loader::{UpAxis, load_gltf};
use mpcvs_scenes::{Scene, SceneError, TextureSource};
use serde_json::{Value, json};

/// A fresh, empty folder for one test's files.
fn test_dir(name: &str) -> PathBuf {
    let dir = Path::new(env!("CARGO_TARGET_TMPDIR"))
        .join("gltf_loader")
        .join(name);
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// Accumulates a binary buffer and the JSON bufferViews/accessors into it.
#[derive(Default)]
struct Bin {
    bytes: Vec<u8>,
    views: Vec<Value>,
    accessors: Vec<Value>,
}

impl Bin {
    fn view(&mut self, data: &[u8]) -> usize {
        while !self.bytes.len().is_multiple_of(4) {
            self.bytes.push(0);
        }
        self.views.push(json!({
            "buffer": 0, "byteOffset": self.bytes.len(), "byteLength": data.len()
        }));
        self.bytes.extend_from_slice(data);
        self.views.len() - 1
    }

    fn accessor(&mut self, data: &[u8], component: u32, ty: &str, count: usize) -> usize {
        let view = self.view(data);
        self.accessors.push(json!({
            "bufferView": view, "componentType": component, "count": count, "type": ty
        }));
        self.accessors.len() - 1
    }

    fn vec3(&mut self, v: &[[f32; 3]]) -> usize {
        let data: Vec<u8> = v.iter().flatten().flat_map(|f| f.to_le_bytes()).collect();
        self.accessor(&data, 5126, "VEC3", v.len())
    }

    fn vec2(&mut self, v: &[[f32; 2]]) -> usize {
        let data: Vec<u8> = v.iter().flatten().flat_map(|f| f.to_le_bytes()).collect();
        self.accessor(&data, 5126, "VEC2", v.len())
    }

    fn indices_u16(&mut self, v: &[u16]) -> usize {
        let data: Vec<u8> = v.iter().flat_map(|i| i.to_le_bytes()).collect();
        self.accessor(&data, 5123, "SCALAR", v.len())
    }
}

fn glb(json_doc: &Value, bin: &[u8]) -> Vec<u8> {
    let mut json_bytes = serde_json::to_vec(json_doc).unwrap();
    while !json_bytes.len().is_multiple_of(4) {
        json_bytes.push(b' ');
    }
    let mut bin = bin.to_vec();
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

/// A 2x2 RGBA texture; alpha must be dropped by the loader.
const TEXELS_RGBA: [[u8; 4]; 4] = [
    [255, 0, 0, 255],
    [0, 255, 0, 128],
    [0, 0, 255, 0],
    [10, 20, 30, 255],
];

fn texture_png() -> Vec<u8> {
    let img =
        image::RgbaImage::from_fn(2, 2, |x, y| image::Rgba(TEXELS_RGBA[(y * 2 + x) as usize]));
    let mut out = Vec::new();
    img.write_to(&mut std::io::Cursor::new(&mut out), image::ImageFormat::Png)
        .unwrap();
    out
}

fn expected_texels_rgb() -> Vec<u8> {
    TEXELS_RGBA
        .iter()
        .flat_map(|p| [p[0], p[1], p[2]])
        .collect()
}

const QUAD_POSITIONS: [[f32; 3]; 4] = [
    [0.0, 0.0, 3.0],
    [1.0, 0.0, 3.0],
    [1.0, 2.0, 3.0],
    [0.0, 2.0, 3.0],
];
const QUAD_UVS: [[f32; 2]; 4] = [[0.0, 1.0], [1.0, 1.0], [1.0, 0.0], [0.0, 0.0]];
const QUAD_INDICES: [u16; 6] = [0, 1, 2, 0, 2, 3];

/// A textured quad with the PNG embedded in the BIN chunk.
fn textured_quad_glb() -> Vec<u8> {
    let mut bin = Bin::default();
    let pos = bin.vec3(&QUAD_POSITIONS);
    let uv = bin.vec2(&QUAD_UVS);
    let idx = bin.indices_u16(&QUAD_INDICES);
    let png_view = bin.view(&texture_png());
    let doc = json!({
        "asset": {"version": "2.0"},
        "scene": 0,
        "scenes": [{"nodes": [0]}],
        "nodes": [{"mesh": 0}],
        "meshes": [{"primitives": [{
            "attributes": {"POSITION": pos, "TEXCOORD_0": uv},
            "indices": idx, "material": 0
        }]}],
        "materials": [{"name": "wall", "pbrMetallicRoughness": {"baseColorTexture": {"index": 0}}}],
        "textures": [{"source": 0}],
        "images": [{"bufferView": png_view, "mimeType": "image/png"}],
        "buffers": [{"byteLength": bin.bytes.len()}],
        "bufferViews": bin.views,
        "accessors": bin.accessors,
    });
    glb(&doc, &bin.bytes)
}

fn write(dir: &Path, name: &str, bytes: &[u8]) -> PathBuf {
    let p = dir.join(name);
    std::fs::write(&p, bytes).unwrap();
    p
}

fn check_textured_quad(scene: &Scene, up: UpAxis) {
    assert_eq!(scene.meshes.len(), 1);
    let mesh = &scene.meshes[0];
    let expected: Vec<[f32; 3]> = QUAD_POSITIONS
        .iter()
        .map(|&[x, y, z]| match up {
            UpAxis::Y => [x, -z, y],
            UpAxis::Z => [x, y, z],
        })
        .collect();
    assert_eq!(mesh.positions_m, expected);
    assert_eq!(mesh.uvs, QUAD_UVS.to_vec());
    assert_eq!(mesh.triangles, vec![[0, 1, 2], [0, 2, 3]]);
    let material = &scene.materials[mesh.material];
    assert!(material.name.ends_with("wall"), "{}", material.name);
    assert_eq!(
        material.texture,
        TextureSource::Image {
            width: 2,
            height: 2,
            rgb: expected_texels_rgb()
        }
    );
    assert!(scene.solids.is_empty());
    assert!(scene.interior.is_none());
}

#[test]
fn textured_glb_loads_with_both_up_axes() {
    let dir = test_dir("textured_glb");
    let path = write(&dir, "quad.glb", &textured_quad_glb());
    for up in [UpAxis::Y, UpAxis::Z] {
        let scene = load_gltf(&path, up).unwrap();
        assert_eq!(scene.name, "quad");
        check_textured_quad(&scene, up);
    }
    // Y up: file +y is world +z, file +z is world -y.
    let scene = load_gltf(&path, UpAxis::Y).unwrap();
    assert_eq!(scene.meshes[0].positions_m[2], [1.0, -3.0, 2.0]);
    assert!(scene.bake_textures().is_ok());
}

#[test]
fn default_up_axis_is_y_and_names_parse() {
    assert_eq!(UpAxis::default(), UpAxis::Y);
    assert_eq!("z".parse::<UpAxis>().unwrap(), UpAxis::Z);
    assert!("x".parse::<UpAxis>().is_err());
    assert_eq!(serde_json::to_string(&UpAxis::Z).unwrap(), "\"z\"");
    assert_eq!(serde_json::from_str::<UpAxis>("\"y\"").unwrap(), UpAxis::Y);
}

/// node 0 (translation) -> node 1 (180 deg about z, scale 2) carrying a
/// red untextured triangle; node 2 (matrix, a mirror in x) carrying a strip
/// of two triangles without material, plus a LINES primitive to skip.
fn hierarchy_glb() -> Vec<u8> {
    let mut bin = Bin::default();
    let tri = bin.vec3(&[[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]);
    let strip = bin.vec3(&[
        [0.0, 0.0, 0.0],
        [1.0, 0.0, 0.0],
        [0.0, 1.0, 0.0],
        [1.0, 1.0, 0.0],
    ]);
    let doc = json!({
        "asset": {"version": "2.0"},
        "scene": 0,
        "scenes": [{"nodes": [0, 2]}],
        "nodes": [
            {"translation": [1.0, 2.0, 3.0], "children": [1]},
            {"rotation": [0.0, 0.0, 1.0, 0.0], "scale": [2.0, 2.0, 2.0], "mesh": 0},
            {"matrix": [-1.0, 0.0, 0.0, 0.0,  0.0, 1.0, 0.0, 0.0,  0.0, 0.0, 1.0, 0.0,  10.0, 0.0, 0.0, 1.0],
             "mesh": 1}
        ],
        "meshes": [
            {"primitives": [{"attributes": {"POSITION": tri}, "material": 0}]},
            {"primitives": [
                {"attributes": {"POSITION": strip}, "mode": 5},
                {"attributes": {"POSITION": strip}, "mode": 1}
            ]}
        ],
        "materials": [{"pbrMetallicRoughness": {"baseColorFactor": [1.0, 0.0, 0.0, 1.0]}}],
        "buffers": [{"byteLength": bin.bytes.len()}],
        "bufferViews": bin.views,
        "accessors": bin.accessors,
    });
    glb(&doc, &bin.bytes)
}

#[test]
fn node_hierarchy_transforms_compose_exactly() {
    let dir = test_dir("hierarchy");
    let path = write(&dir, "tree.glb", &hierarchy_glb());
    let scene = load_gltf(&path, UpAxis::Z).unwrap();
    assert_eq!(scene.meshes.len(), 2, "the LINES primitive is skipped");

    // p -> translate(1,2,3) * rotz(180) * scale(2) * p
    let red = &scene.meshes[0];
    assert_eq!(
        red.positions_m,
        vec![[-1.0, 2.0, 3.0], [1.0, 0.0, 3.0], [1.0, 2.0, 5.0]]
    );
    assert_eq!(red.uvs, vec![[0.0, 0.0]; 3], "no TEXCOORD_0 gives zeros");
    assert_eq!(
        scene.materials[red.material].texture,
        TextureSource::Solid { rgb: [255, 0, 0] }
    );

    // Strip (0,1,2), (2,1,3) and then flipped by the mirror: (0,2,1), (2,3,1).
    let strip = &scene.meshes[1];
    assert_eq!(
        strip.positions_m,
        vec![
            [10.0, 0.0, 0.0],
            [9.0, 0.0, 0.0],
            [10.0, 1.0, 0.0],
            [9.0, 1.0, 0.0]
        ]
    );
    assert_eq!(strip.triangles, vec![[0, 2, 1], [2, 3, 1]]);
    assert_eq!(
        scene.materials[strip.material].texture,
        TextureSource::Solid {
            rgb: [128, 128, 128]
        },
        "no material gives the default grey"
    );

    // Y up applies the same conversion after the node transforms.
    let y_up = load_gltf(&path, UpAxis::Y).unwrap();
    for (a, b) in y_up.meshes.iter().zip(&scene.meshes) {
        let converted: Vec<[f32; 3]> = b.positions_m.iter().map(|&[x, y, z]| [x, -z, y]).collect();
        assert_eq!(a.positions_m, converted);
        assert_eq!(a.triangles, b.triangles);
    }
}

/// Minimal base64 encoder for building data URIs in tests.
fn base64(data: &[u8]) -> String {
    const ALPHABET: &[u8] = b"ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789+/";
    let mut out = String::new();
    for chunk in data.chunks(3) {
        let b = [
            chunk[0],
            *chunk.get(1).unwrap_or(&0),
            *chunk.get(2).unwrap_or(&0),
        ];
        let n = (u32::from(b[0]) << 16) | (u32::from(b[1]) << 8) | u32::from(b[2]);
        for k in 0..4 {
            if k <= chunk.len() {
                out.push(ALPHABET[((n >> (18 - 6 * k)) & 63) as usize] as char);
            } else {
                out.push('=');
            }
        }
    }
    out
}

/// A .gltf JSON for the textured quad, with the given buffer and image URIs.
fn quad_gltf_json(bin: &Bin, buffer_uri: &str, image_uri: &str) -> Vec<u8> {
    let doc = json!({
        "asset": {"version": "2.0"},
        "scenes": [{"nodes": [0]}],
        "nodes": [{"mesh": 0}],
        "meshes": [{"primitives": [{
            "attributes": {"POSITION": 0, "TEXCOORD_0": 1}, "indices": 2, "material": 0
        }]}],
        "materials": [{"name": "wall", "pbrMetallicRoughness": {"baseColorTexture": {"index": 0}}}],
        "textures": [{"source": 0}],
        "images": [{"uri": image_uri}],
        "buffers": [{"byteLength": bin.bytes.len(), "uri": buffer_uri}],
        "bufferViews": bin.views,
        "accessors": bin.accessors,
    });
    serde_json::to_vec_pretty(&doc).unwrap()
}

fn quad_bin() -> Bin {
    let mut bin = Bin::default();
    bin.vec3(&QUAD_POSITIONS);
    bin.vec2(&QUAD_UVS);
    bin.indices_u16(&QUAD_INDICES);
    bin
}

#[test]
fn gltf_with_external_bin_and_png() {
    let dir = test_dir("external");
    let bin = quad_bin();
    write(&dir, "quad data.bin", &bin.bytes);
    write(&dir, "tex.png", &texture_png());
    let path = write(
        &dir,
        "room.gltf",
        &quad_gltf_json(&bin, "quad%20data.bin", "tex.png"),
    );
    for up in [UpAxis::Y, UpAxis::Z] {
        let scene = load_gltf(&path, up).unwrap();
        assert_eq!(scene.name, "room");
        check_textured_quad(&scene, up);
    }
}

#[test]
fn gltf_with_data_uris() {
    let dir = test_dir("data_uri");
    let bin = quad_bin();
    let buffer_uri = format!(
        "data:application/octet-stream;base64,{}",
        base64(&bin.bytes)
    );
    let image_uri = format!("data:image/png;base64,{}", base64(&texture_png()));
    let path = write(
        &dir,
        "inline.gltf",
        &quad_gltf_json(&bin, &buffer_uri, &image_uri),
    );
    let scene = load_gltf(&path, UpAxis::Z).unwrap();
    check_textured_quad(&scene, UpAxis::Z);
}

#[test]
fn jpeg_texture_decodes() {
    let dir = test_dir("jpeg");
    let img = image::RgbImage::from_pixel(16, 8, image::Rgb([200, 100, 50]));
    let mut jpeg = Vec::new();
    img.write_to(
        &mut std::io::Cursor::new(&mut jpeg),
        image::ImageFormat::Jpeg,
    )
    .unwrap();
    let bin = quad_bin();
    write(&dir, "quad.bin", &bin.bytes);
    write(&dir, "tex.jpg", &jpeg);
    let path = write(
        &dir,
        "jpeg.gltf",
        &quad_gltf_json(&bin, "quad.bin", "tex.jpg"),
    );
    let scene = load_gltf(&path, UpAxis::Z).unwrap();
    let TextureSource::Image { width, height, rgb } = &scene.materials[0].texture else {
        panic!("expected an image texture");
    };
    assert_eq!((*width, *height), (16, 8));
    for px in rgb.chunks(3) {
        for (got, want) in px.iter().zip([200u8, 100, 50]) {
            assert!(got.abs_diff(want) <= 3, "{px:?}");
        }
    }
}

#[test]
fn base_colour_factor_tints_texture_in_linear_space() {
    let dir = test_dir("tint");
    let bin = quad_bin();
    write(&dir, "quad.bin", &bin.bytes);
    write(&dir, "tex.png", &texture_png());
    let mut doc: Value =
        serde_json::from_slice(&quad_gltf_json(&bin, "quad.bin", "tex.png")).unwrap();
    doc["materials"][0]["pbrMetallicRoughness"]["baseColorFactor"] = json!([1.0, 0.0, 1.0, 1.0]);
    let path = write(&dir, "tint.gltf", &serde_json::to_vec(&doc).unwrap());
    let scene = load_gltf(&path, UpAxis::Z).unwrap();
    let TextureSource::Image { rgb, .. } = &scene.materials[0].texture else {
        panic!("expected an image texture");
    };
    let expected: Vec<u8> = expected_texels_rgb()
        .chunks(3)
        .flat_map(|p| [p[0], 0, p[2]])
        .collect();
    assert_eq!(rgb, &expected);
}

// ---- malformed input ----

fn assert_gltf_error(path: &Path, what: &str) -> String {
    match load_gltf(path, UpAxis::Y) {
        Ok(_) => panic!("{what}: loaded without error"),
        Err(e) => {
            let text = e.to_string();
            let file = path.file_name().unwrap().to_string_lossy().into_owned();
            assert!(
                text.contains(&file),
                "{what}: `{text}` does not name {file}"
            );
            text
        }
    }
}

#[test]
fn missing_file_is_an_io_error() {
    let dir = test_dir("missing");
    let err = load_gltf(&dir.join("nothing.glb"), UpAxis::Y).unwrap_err();
    assert!(matches!(err, SceneError::Io { .. }), "{err}");
}

#[test]
fn empty_garbage_and_non_gltf_json_are_errors() {
    let dir = test_dir("garbage");
    assert_gltf_error(&write(&dir, "empty.glb", b""), "empty file");
    let garbage: Vec<u8> = (0..4096u32)
        .map(|i| (i.wrapping_mul(2_654_435_761) >> 13) as u8)
        .collect();
    assert_gltf_error(&write(&dir, "garbage.glb", &garbage), "garbage bytes");
    let mut fake_glb = b"glTF".to_vec();
    fake_glb.extend_from_slice(&garbage);
    assert_gltf_error(
        &write(&dir, "fake.glb", &fake_glb),
        "garbage after GLB magic",
    );
    let text = assert_gltf_error(
        &write(&dir, "other.gltf", br#"{"hello": [1, 2]}"#),
        "non-glTF JSON",
    );
    assert!(text.contains("asset"), "{text}");
    assert_gltf_error(&write(&dir, "array.gltf", b"[1, 2, 3]"), "JSON array");
    assert_gltf_error(
        &write(&dir, "v1.gltf", br#"{"asset": {"version": "1.0"}}"#),
        "glTF 1",
    );
    let text = assert_gltf_error(
        &write(&dir, "nothing.gltf", br#"{"asset": {"version": "2.0"}}"#),
        "no geometry",
    );
    assert!(text.contains("no triangles"), "{text}");
}

#[test]
fn truncated_glb_is_an_error_at_every_length() {
    let dir = test_dir("truncated");
    let full = textured_quad_glb();
    for len in 0..full.len() {
        let path = write(&dir, "cut.glb", &full[..len]);
        assert_gltf_error(&path, &format!("truncated at {len}"));
        // Same cut with the header length patched to match, so that the chunk
        // parsing and the JSON/BIN checks are reached as well.
        if len >= 12 {
            let mut patched = full[..len].to_vec();
            patched[8..12].copy_from_slice(&(len as u32).to_le_bytes());
            let path = write(&dir, "cut_patched.glb", &patched);
            assert_gltf_error(&path, &format!("truncated at {len}, header patched"));
        }
    }
}

#[test]
fn corrupted_bytes_never_panic() {
    let dir = test_dir("corrupt");
    let full = textured_quad_glb();
    let mut state = 0x9E37_79B9_7F4A_7C15u64;
    for trial in 0..400 {
        let mut bytes = full.clone();
        for _ in 0..1 + trial % 4 {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            let at = (state % bytes.len() as u64) as usize;
            bytes[at] = (state >> 32) as u8;
        }
        let path = write(&dir, "flip.glb", &bytes);
        // Either outcome is fine; a panic fails the test.
        let _ = load_gltf(&path, UpAxis::Z);
    }
}

/// Load a hand-edited variant of the textured quad's JSON.
fn quad_variant(dir: &Path, name: &str, edit: impl FnOnce(&mut Value, &mut Vec<u8>)) -> PathBuf {
    let bin = quad_bin();
    let mut bytes = bin.bytes.clone();
    write(dir, "tex.png", &texture_png());
    let mut doc: Value =
        serde_json::from_slice(&quad_gltf_json(&bin, "quad.bin", "tex.png")).unwrap();
    edit(&mut doc, &mut bytes);
    write(dir, "quad.bin", &bytes);
    write(dir, name, &serde_json::to_vec(&doc).unwrap())
}

#[test]
fn missing_external_files_are_errors() {
    let dir = test_dir("missing_external");
    let path = quad_variant(&dir, "no_png.gltf", |doc, _| {
        doc["images"][0]["uri"] = json!("absent.png")
    });
    let text = assert_gltf_error(&path, "missing texture");
    assert!(text.contains("absent.png"), "{text}");
    let path = quad_variant(&dir, "no_bin.gltf", |doc, _| {
        doc["buffers"][0]["uri"] = json!("absent.bin")
    });
    let text = assert_gltf_error(&path, "missing buffer");
    assert!(text.contains("absent.bin"), "{text}");
    let path = quad_variant(&dir, "web.gltf", |doc, _| {
        doc["buffers"][0]["uri"] = json!("https://example.com/a.bin")
    });
    assert_gltf_error(&path, "remote buffer");
    let path = quad_variant(&dir, "bad_png.gltf", |doc, _| {
        doc["images"][0]["uri"] = json!("quad.bin")
    });
    assert_gltf_error(&path, "texture that is not an image");
}

/// An in-place edit of a document and its binary buffer.
type Edit = dyn FnOnce(&mut Value, &mut Vec<u8>);

#[test]
fn broken_references_and_data_are_errors() {
    let dir = test_dir("broken");
    let cases: Vec<(&str, Box<Edit>, &str)> = vec![
        (
            "index_range.gltf",
            Box::new(|_, bytes| {
                // Index 0 of the u16 index buffer (after 48 + 32 bytes) -> 7.
                bytes[80..82].copy_from_slice(&7u16.to_le_bytes());
            }),
            "out of range",
        ),
        (
            "nan.gltf",
            Box::new(|_, bytes| bytes[4..8].copy_from_slice(&f32::NAN.to_le_bytes())),
            "non-finite",
        ),
        (
            "inf.gltf",
            Box::new(|_, bytes| bytes[0..4].copy_from_slice(&f32::INFINITY.to_le_bytes())),
            "non-finite",
        ),
        (
            "bad_accessor.gltf",
            Box::new(|doc, _| {
                doc["meshes"][0]["primitives"][0]["attributes"]["POSITION"] = json!(99)
            }),
            "",
        ),
        (
            "huge_count.gltf",
            Box::new(|doc, _| doc["accessors"][0]["count"] = json!(4_000_000_000u64)),
            "",
        ),
        (
            "view_past_buffer.gltf",
            Box::new(|doc, _| doc["bufferViews"][0]["byteLength"] = json!(1_000_000)),
            "",
        ),
        (
            "short_buffer.gltf",
            Box::new(|doc, bytes| {
                bytes.truncate(20);
                let _ = doc;
            }),
            "bytes",
        ),
        (
            "wrong_type.gltf",
            Box::new(|doc, _| doc["accessors"][0]["type"] = json!("VEC2")),
            "",
        ),
        (
            "points_only.gltf",
            Box::new(|doc, _| doc["meshes"][0]["primitives"][0]["mode"] = json!(0)),
            "no triangles",
        ),
        (
            "cycle.gltf",
            Box::new(|doc, _| doc["nodes"][0]["children"] = json!([0])),
            "twice",
        ),
        (
            "zero_quaternion.gltf",
            Box::new(|doc, _| doc["nodes"][0]["rotation"] = json!([0.0, 0.0, 0.0, 0.0])),
            "quaternion",
        ),
        (
            "odd_indices.gltf",
            Box::new(|doc, _| doc["accessors"][2]["count"] = json!(5)),
            "multiple of 3",
        ),
    ];
    for (name, edit, needle) in cases {
        let path = quad_variant(&dir, name, edit);
        let text = assert_gltf_error(&path, name);
        assert!(text.contains(needle), "{name}: `{text}` lacks `{needle}`");
    }
}

/// Every JSON pointer to a value inside `v`.
fn pointers(v: &Value, prefix: String, out: &mut Vec<String>) {
    match v {
        Value::Object(map) => {
            for (k, child) in map {
                let p = format!("{prefix}/{k}");
                out.push(p.clone());
                pointers(child, p, out);
            }
        }
        Value::Array(items) => {
            for (i, child) in items.iter().enumerate() {
                let p = format!("{prefix}/{i}");
                out.push(p.clone());
                pointers(child, p, out);
            }
        }
        _ => {}
    }
}

/// Structural mutations of a valid document (bad indices, removed keys,
/// wrong types) reach deep into the loader; none may panic.
#[test]
fn mutated_json_never_panics() {
    let dir = test_dir("mutated");
    let bin = quad_bin();
    write(&dir, "quad.bin", &bin.bytes);
    write(&dir, "tex.png", &texture_png());
    let mut doc: Value =
        serde_json::from_slice(&quad_gltf_json(&bin, "quad.bin", "tex.png")).unwrap();
    doc["nodes"][0]["children"] = json!([]);
    let mut paths = Vec::new();
    pointers(&doc, String::new(), &mut paths);
    let replacements = [
        json!(0),
        json!(1),
        json!(2),
        json!(3),
        json!(99),
        json!(-1),
        json!(4_294_967_295u64),
        json!(1e300),
        json!("x"),
        json!(null),
        json!([]),
        json!({}),
    ];
    let mut loaded = 0;
    for pointer in &paths {
        for r in &replacements {
            let mut variant = doc.clone();
            *variant.pointer_mut(pointer).unwrap() = r.clone();
            let path = write(&dir, "m.gltf", &serde_json::to_vec(&variant).unwrap());
            loaded += usize::from(load_gltf(&path, UpAxis::Y).is_ok());
        }
        // And with the key removed.
        let (parent, key) = pointer.rsplit_once('/').unwrap();
        let mut variant = doc.clone();
        if let Some(Value::Object(map)) = variant.pointer_mut(parent) {
            map.remove(key);
        }
        let path = write(&dir, "m.gltf", &serde_json::to_vec(&variant).unwrap());
        loaded += usize::from(load_gltf(&path, UpAxis::Y).is_ok());
    }
    assert!(loaded > 0, "some harmless mutations must still load");
}
