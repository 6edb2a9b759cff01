//! The bad-input catalogue: named hostile or careless inputs for every reader and command, each
//! with the exit code and the one line it must print (what is wrong, which file or field, what
//! to do). A refusal is exit 1 and one `error:` line on stderr; a pose opde cannot judge is
//! exit 0 with "no decision: REASON" in its row. Never a panic, never a hang.

use std::path::Path;
use std::process::{Command, Output, Stdio};

/// Where the message must appear.
#[derive(Clone, Copy)]
enum Expect {
    /// Exit 1, exactly one line on stderr, starting with `error: `.
    Refused,
    /// Exit 0 and this text on stdout (a row's "no decision").
    NoDecision,
    /// Exit 0 and this text on stderr (a warning), the command still working.
    Warned,
    /// Exit 0 (the input is valid, however odd: it must be read, quickly).
    Accepted,
}

struct Case {
    name: &'static str,
    files: Vec<(&'static str, Vec<u8>)>,
    /// `{dir}` is the case's folder, `{model}` the shipped object-2 model.
    args: Vec<&'static str>,
    expect: Expect,
    says: Vec<&'static str>,
}

fn case(
    name: &'static str,
    files: Vec<(&'static str, Vec<u8>)>,
    args: &[&'static str],
    expect: Expect,
    says: &[&'static str],
) -> Case {
    Case {
        name,
        files,
        args: args.to_vec(),
        expect,
        says: says.to_vec(),
    }
}

fn model() -> String {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../models/object-2")
        .display()
        .to_string()
}

fn text(s: &str) -> Vec<u8> {
    s.as_bytes().to_vec()
}

/// Points on a Ø20 × 14 mm cylinder 400 mm in front of the camera (object-2's size).
fn cylinder() -> Vec<[f32; 3]> {
    let mut p = Vec::new();
    for i in 0..36 {
        let a = i as f32 / 36.0 * std::f32::consts::TAU;
        for j in 0..10 {
            p.push([
                10.0 * a.cos(),
                10.0 * a.sin(),
                393.0 + 14.0 * j as f32 / 9.0,
            ]);
        }
    }
    p
}

fn ascii_ply(points: &[[f32; 3]], normals: Option<[f32; 3]>) -> Vec<u8> {
    let mut s = format!(
        "ply\nformat ascii 1.0\nelement vertex {}\nproperty float x\nproperty float y\nproperty float z\n",
        points.len()
    );
    if normals.is_some() {
        s.push_str("property float nx\nproperty float ny\nproperty float nz\n");
    }
    s.push_str("end_header\n");
    for p in points {
        s.push_str(&format!("{} {} {}", p[0], p[1], p[2]));
        if let Some(n) = normals {
            s.push_str(&format!(" {} {} {}", n[0], n[1], n[2]));
        }
        s.push('\n');
    }
    s.into_bytes()
}

fn binary_ply(header_count: &str, points: &[[f32; 3]]) -> Vec<u8> {
    let mut out = format!(
        "ply\nformat binary_little_endian 1.0\nelement vertex {header_count}\nproperty float x\nproperty float y\nproperty float z\nend_header\n"
    )
    .into_bytes();
    for p in points {
        for c in p {
            out.extend_from_slice(&c.to_le_bytes());
        }
    }
    out
}

const TRIANGLE_PLY_HEAD: &str = "ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\nelement face 1\nproperty list uchar int vertex_indices\nend_header\n0 0 0\n10 0 0\n0 10 0\n";

fn pcd(header: &str, body: &[u8]) -> Vec<u8> {
    let mut out = text(header);
    out.extend_from_slice(body);
    out
}

const PCD_HEAD: &str = "VERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\n";

fn npy(descr: &str, shape: &str, data: &[u8]) -> Vec<u8> {
    let mut header = format!("{{'descr': '{descr}', 'fortran_order': False, 'shape': {shape}, }}");
    header.push_str(&" ".repeat((64 - (10 + header.len() + 1) % 64) % 64));
    header.push('\n');
    let mut out = b"\x93NUMPY\x01\x00".to_vec();
    out.extend_from_slice(&(header.len() as u16).to_le_bytes());
    out.extend_from_slice(header.as_bytes());
    out.extend_from_slice(data);
    out
}

/// A closed 12-sided prism, `scale` × Ø20 × 14 mm, as ascii STL (optionally without its end).
fn prism_stl(scale: f32, complete: bool) -> Vec<u8> {
    let n = 12;
    let ring = |i: usize, z: f32| {
        let a = i as f32 / n as f32 * std::f32::consts::TAU;
        [10.0 * a.cos() * scale, 10.0 * a.sin() * scale, z * scale]
    };
    let mut tris = Vec::new();
    for i in 0..n {
        let j = (i + 1) % n;
        tris.push([ring(i, -7.0), ring(j, -7.0), ring(j, 7.0)]);
        tris.push([ring(i, -7.0), ring(j, 7.0), ring(i, 7.0)]);
        tris.push([[0.0, 0.0, -7.0 * scale], ring(j, -7.0), ring(i, -7.0)]);
        tris.push([[0.0, 0.0, 7.0 * scale], ring(i, 7.0), ring(j, 7.0)]);
    }
    let mut s = String::from("solid prism\n");
    for t in &tris {
        s.push_str(" facet normal 0 0 0\n  outer loop\n");
        for v in t {
            s.push_str(&format!("   vertex {} {} {}\n", v[0], v[1], v[2]));
        }
        s.push_str("  endloop\n endfacet\n");
    }
    if complete {
        s.push_str("endsolid prism\n");
    }
    s.into_bytes()
}

/// A minimal PNG: signature, IHDR (width, height, bit depth, colour type), IDAT of `idat`.
fn png(width: u32, height: u32, bit_depth: u8, colour: u8, idat: &[u8]) -> Vec<u8> {
    fn chunk(out: &mut Vec<u8>, kind: &[u8], data: &[u8]) {
        out.extend_from_slice(&(data.len() as u32).to_be_bytes());
        let mut crc_input = kind.to_vec();
        crc_input.extend_from_slice(data);
        out.extend_from_slice(&crc_input);
        out.extend_from_slice(&crc32(&crc_input).to_be_bytes());
    }
    let mut out = b"\x89PNG\r\n\x1a\n".to_vec();
    let mut ihdr = width.to_be_bytes().to_vec();
    ihdr.extend_from_slice(&height.to_be_bytes());
    ihdr.extend_from_slice(&[bit_depth, colour, 0, 0, 0]);
    chunk(&mut out, b"IHDR", &ihdr);
    chunk(&mut out, b"IDAT", idat);
    chunk(&mut out, b"IEND", &[]);
    out
}

fn crc32(data: &[u8]) -> u32 {
    let mut crc = 0xffff_ffffu32;
    for &b in data {
        crc ^= b as u32;
        for _ in 0..8 {
            crc = if crc & 1 != 0 {
                (crc >> 1) ^ 0xedb8_8320
            } else {
                crc >> 1
            };
        }
    }
    !crc
}

/// A valid 16-bit depth PNG, 8×6, every pixel 4000 (400 mm at depth_scale 0.1): zlib stored.
fn depth_png() -> Vec<u8> {
    let (w, h) = (8u32, 6u32);
    // Each row: filter byte 0, then the big-endian pixels.
    let row: Vec<u8> = std::iter::once(0u8)
        .chain((0..w).flat_map(|_| 4000u16.to_be_bytes()))
        .collect();
    let raw: Vec<u8> = (0..h).flat_map(|_| row.clone()).collect();
    // zlib: header, one stored block, adler32.
    let mut z = vec![0x78, 0x01, 0x01];
    z.extend_from_slice(&(raw.len() as u16).to_le_bytes());
    z.extend_from_slice(&(!(raw.len() as u16)).to_le_bytes());
    z.extend_from_slice(&raw);
    let (mut a, mut b) = (1u32, 0u32);
    for &x in &raw {
        a = (a + x as u32) % 65521;
        b = (b + a) % 65521;
    }
    z.extend_from_slice(&((b << 16) | a).to_be_bytes());
    png(w, h, 16, 0, &z)
}

fn intrinsics(fx: &str, cx: &str, extra: &str) -> Vec<u8> {
    text(&format!(
        "{{\"cam_K\": [{fx}, 0, {cx}, 0, 600, 3, 0, 0, 1]{extra}}}"
    ))
}

const POSE_OK: &str = "[{\"cam_R_m2c\": [1, 0, 0, 0, 1, 0, 0, 0, 1], \"cam_t_m2c\": [0, 0, 400]}]";

fn meta_with(edit: impl Fn(&mut serde_json::Value)) -> Vec<u8> {
    let text = std::fs::read(Path::new(&model()).join("model.json")).expect("the shipped model");
    let mut v: serde_json::Value = serde_json::from_slice(&text).expect("JSON");
    edit(&mut v);
    serde_json::to_vec_pretty(&v).expect("JSON")
}

fn weights_with(edit: impl Fn(&mut Vec<u8>)) -> Vec<u8> {
    let mut w = std::fs::read(Path::new(&model()).join("model.safetensors")).expect("weights");
    edit(&mut w);
    w
}

fn weights() -> Vec<u8> {
    weights_with(|_| {})
}

/// Offset of the first tensor's data in the shipped safetensors file.
fn data_start(w: &[u8]) -> usize {
    8 + u64::from_le_bytes(w[..8].try_into().expect("8 bytes")) as usize
}

fn scene_camera(k: &str, scale: &str) -> Vec<u8> {
    text(&format!(
        "{{\"0\": {{\"cam_K\": {k}, \"depth_scale\": {scale}}}}}"
    ))
}

const K_OK: &str = "[600, 0, 4, 0, 600, 3, 0, 0, 1]";

fn catalogue() -> Vec<Case> {
    use Expect::*;
    let cyl = cylinder();
    let ok_cloud = ("scene.ply", ascii_ply(&cyl, None));
    let ok_poses = ("poses.json", text(POSE_OK));
    let predict = [
        "predict",
        "--model",
        "{model}",
        "--cloud",
        "{dir}/scene.ply",
        "--poses",
        "{dir}/poses.json",
    ];
    let predict_model = [
        "predict",
        "--model",
        "{dir}/m",
        "--cloud",
        "{dir}/scene.ply",
        "--poses",
        "{dir}/poses.json",
    ];
    let predict_depth = [
        "predict",
        "--model",
        "{model}",
        "--cloud",
        "{dir}/d.png",
        "--intrinsics",
        "{dir}/k.json",
        "--poses",
        "{dir}/poses.json",
    ];
    let model_case = |name, meta: Vec<u8>, w: Vec<u8>, says: &[&'static str]| {
        case(
            name,
            vec![
                ("m/model.json", meta),
                ("m/model.safetensors", w),
                ok_cloud.clone(),
                ok_poses.clone(),
            ],
            &predict_model,
            Refused,
            says,
        )
    };
    let info = ["info", "{dir}/f"];
    let predict_bop = [
        "predict",
        "--model",
        "{model}",
        "--bop",
        "{dir}/s",
        "--image",
        "0",
        "--poses",
        "{dir}/poses.json",
    ];
    let depth_case = |name, k: Vec<u8>, says: &[&'static str]| {
        case(
            name,
            vec![("d.png", depth_png()), ("k.json", k), ok_poses.clone()],
            &predict_depth,
            Refused,
            says,
        )
    };
    let poses_case = |name, poses: Vec<u8>, expect, says: &[&'static str]| {
        case(
            name,
            vec![ok_cloud.clone(), ("poses.json", poses)],
            &predict,
            expect,
            says,
        )
    };
    let object = ["object", "{dir}/part.stl"];
    vec![
        // ---- PLY
        case(
            "ply_not_ply",
            vec![("f.ply", text("hello"))],
            &["info", "{dir}/f.ply"],
            Refused,
            &["f.ply", "does not start with \"ply\""],
        ),
        case(
            "ply_no_end_header",
            vec![("f.ply", text("ply\nformat ascii 1.0\nelement vertex 1\n"))],
            &["info", "{dir}/f.ply"],
            Refused,
            &["no end_header"],
        ),
        case(
            "ply_unknown_format",
            vec![(
                "f.ply",
                text("ply\nformat binary_middle_endian 1.0\nend_header\n"),
            )],
            &["info", "{dir}/f.ply"],
            Refused,
            &["unknown format"],
        ),
        case(
            "ply_bad_count",
            vec![(
                "f.ply",
                text("ply\nformat ascii 1.0\nelement vertex abc\nend_header\n"),
            )],
            &["info", "{dir}/f.ply"],
            Refused,
            &["bad count"],
        ),
        case(
            "ply_vertex_count_wraps",
            vec![("f.ply", binary_ply("4611686018427387905", &cyl[..1]))],
            &["info", "{dir}/f.ply"],
            Refused,
            &["more than any file holds"],
        ),
        case(
            "ply_binary_truncated",
            vec![("f.ply", binary_ply("100", &cyl[..10]))],
            &["info", "{dir}/f.ply"],
            Refused,
            &["ends early", "vertex"],
        ),
        case(
            "ply_faces_10_to_the_12",
            vec![(
                "f.ply",
                text(
                    "ply\nformat binary_little_endian 1.0\nelement vertex 0\nproperty float x\nproperty float y\nproperty float z\nelement face 1000000000000\nproperty list uchar int vertex_indices\nend_header\n\x03",
                ),
            )],
            &["info", "{dir}/f.ply"],
            Refused,
            &["ends early", "face"],
        ),
        case(
            "ply_empty_element_huge_count",
            vec![("f.ply", {
                let mut b = text(
                    "ply\nformat binary_little_endian 1.0\nelement vertex 360\nproperty float x\nproperty float y\nproperty float z\nelement nothing 1000000000000000000\nend_header\n",
                );
                let body = binary_ply("360", &cyl);
                let start = body
                    .windows(11)
                    .position(|w| w == b"end_header\n")
                    .expect("header")
                    + 11;
                b.extend_from_slice(&body[start..]);
                b
            })],
            &["info", "{dir}/f.ply"],
            Accepted,
            &["360 points"],
        ),
        case(
            "ply_ascii_body_under_binary_format",
            vec![("f.ply", {
                let a = ascii_ply(&cyl, None);
                String::from_utf8(a)
                    .expect("text")
                    .replace("format ascii", "format binary_little_endian")
                    .into_bytes()
            })],
            &["info", "{dir}/f.ply"],
            Refused,
            &["the body does not match the header"],
        ),
        case(
            "ply_negative_face_index",
            vec![("f.ply", text(&format!("{TRIANGLE_PLY_HEAD}3 0 -1 2\n")))],
            &["info", "{dir}/f.ply"],
            Refused,
            &["vertex index -1"],
        ),
        case(
            "ply_fractional_face_index",
            vec![("f.ply", text(&format!("{TRIANGLE_PLY_HEAD}3 0 1 3.9\n")))],
            &["info", "{dir}/f.ply"],
            Refused,
            &["vertex index 3.9"],
        ),
        case(
            "ply_face_past_vertices",
            vec![("f.ply", text(&format!("{TRIANGLE_PLY_HEAD}3 0 1 7\n")))],
            &["info", "{dir}/f.ply"],
            Refused,
            &["past the 3 vertices"],
        ),
        case(
            "ply_missing_z",
            vec![(
                "f.ply",
                text(
                    "ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nproperty float y\nend_header\n1 2\n",
                ),
            )],
            &["info", "{dir}/f.ply"],
            Refused,
            &["lacks one of the properties x, y, z"],
        ),
        case(
            "ply_word_for_number",
            vec![(
                "f.ply",
                text(
                    "ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nproperty float y\nproperty float z\nend_header\n1 two 3\n",
                ),
            )],
            &["info", "{dir}/f.ply"],
            Refused,
            &["\"two\" is not a number"],
        ),
        case(
            "ply_trailing_rows",
            vec![(
                "f.ply",
                text(
                    "ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nproperty float y\nproperty float z\nend_header\n1 2 3\n4 5 6\n",
                ),
            )],
            &["info", "{dir}/f.ply"],
            Refused,
            &["goes on after the last element"],
        ),
        case(
            "ply_all_nan",
            vec![("f.ply", ascii_ply(&[[f32::NAN; 3]; 4], None))],
            &["info", "{dir}/f.ply"],
            Refused,
            &["NaN or infinite"],
        ),
        case(
            "ply_in_metres",
            vec![
                (
                    "scene.ply",
                    ascii_ply(
                        &cyl.iter()
                            .map(|p| p.map(|c| c / 1000.0))
                            .collect::<Vec<_>>(),
                        None,
                    ),
                ),
                ok_poses.clone(),
            ],
            &predict,
            Refused,
            &["millimetres", "scale it by 1000"],
        ),
        case(
            "ply_one_repeated_point",
            vec![
                ("scene.ply", ascii_ply(&[[1.0, 2.0, 400.0]; 50], None)),
                ok_poses.clone(),
            ],
            &predict,
            Refused,
            &["all 50 scene points lie at one place"],
        ),
        case(
            "ply_zero_normals",
            vec![
                ("scene.ply", ascii_ply(&cyl, Some([0.0, 0.0, 0.0]))),
                ok_poses.clone(),
            ],
            &predict,
            Warned,
            &["360 normals are zero or not finite", "re-estimated"],
        ),
        case(
            "ply_nan_normals_keep_points",
            vec![
                ("scene.ply", ascii_ply(&cyl, Some([f32::NAN, 0.0, 1.0]))),
                ok_poses.clone(),
            ],
            &predict,
            Warned,
            &["re-estimated"],
        ),
        case(
            "crop_of_copies_of_one_point",
            vec![
                ("scene.ply", {
                    let mut p = vec![[1.0, 1.0, 400.0]; 2000];
                    p.push([200.0, 200.0, 800.0]);
                    ascii_ply(&p, None)
                }),
                ok_poses.clone(),
            ],
            &predict,
            NoDecision,
            &["no decision: degenerate crop"],
        ),
        // ---- PCD
        case(
            "pcd_no_data_line",
            vec![("f.pcd", text(PCD_HEAD))],
            &["info", "{dir}/f.pcd"],
            Refused,
            &["no DATA line"],
        ),
        case(
            "pcd_count_zero",
            vec![(
                "f.pcd",
                text(
                    "VERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 0 1 1\nWIDTH 1\nHEIGHT 1\nPOINTS 1\nDATA ascii\n1 2 3\n",
                ),
            )],
            &["info", "{dir}/f.pcd"],
            Refused,
            &["COUNT 0"],
        ),
        case(
            "pcd_count_2_to_the_64",
            vec![(
                "f.pcd",
                text(
                    "VERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 18446744073709551615 1 1\nWIDTH 1\nHEIGHT 1\nPOINTS 1\nDATA binary\n",
                ),
            )],
            &["info", "{dir}/f.pcd"],
            Refused,
            &["COUNT 18446744073709551615"],
        ),
        case(
            "pcd_points_wrap",
            vec![(
                "f.pcd",
                pcd(
                    &format!("{PCD_HEAD}POINTS 4611686018427387905\nDATA binary\n"),
                    &[0; 12],
                ),
            )],
            &["info", "{dir}/f.pcd"],
            Refused,
            &["more data than any file holds"],
        ),
        case(
            "pcd_width_height_wrap",
            vec![(
                "f.pcd",
                text(&format!(
                    "{PCD_HEAD}WIDTH 4294967296\nHEIGHT 4294967296\nDATA binary\n"
                )),
            )],
            &["info", "{dir}/f.pcd"],
            Refused,
            &["more points than any file holds"],
        ),
        case(
            "pcd_points_disagree",
            vec![(
                "f.pcd",
                text(&format!(
                    "{PCD_HEAD}WIDTH 3\nHEIGHT 1\nPOINTS 4\nDATA ascii\n"
                )),
            )],
            &["info", "{dir}/f.pcd"],
            Refused,
            &["POINTS says 4"],
        ),
        case(
            "pcd_ascii_10_to_the_12_points",
            vec![(
                "f.pcd",
                text(&format!(
                    "{PCD_HEAD}POINTS 1000000000000\nDATA ascii\n1 2 3\n"
                )),
            )],
            &["info", "{dir}/f.pcd"],
            Refused,
            &["promises 1000000000000 points", "point 1 is missing"],
        ),
        case(
            "pcd_compressed_size_word",
            vec![(
                "f.pcd",
                pcd(
                    &format!("{PCD_HEAD}POINTS 1\nDATA binary_compressed\n"),
                    &[4, 0, 0, 0, 0xff, 0xff, 0xff, 0xff, 0, 1, 2, 3],
                ),
            )],
            &["info", "{dir}/f.pcd"],
            Refused,
            &["cannot unpack to"],
        ),
        case(
            "pcd_compressed_short",
            vec![(
                "f.pcd",
                pcd(
                    &format!("{PCD_HEAD}POINTS 1\nDATA binary_compressed\n"),
                    &[200, 0, 0, 0, 12, 0, 0, 0, 1],
                ),
            )],
            &["info", "{dir}/f.pcd"],
            Refused,
            &["promises 200 bytes"],
        ),
        case(
            "pcd_unknown_type",
            vec![(
                "f.pcd",
                text("FIELDS x y z\nSIZE 4 4 4\nTYPE X F F\nPOINTS 0\nDATA ascii\n"),
            )],
            &["info", "{dir}/f.pcd"],
            Refused,
            &["unsupported TYPE X"],
        ),
        case(
            "pcd_no_z",
            vec![(
                "f.pcd",
                text("FIELDS x y\nSIZE 4 4\nTYPE F F\nPOINTS 1\nDATA ascii\n1 2\n"),
            )],
            &["info", "{dir}/f.pcd"],
            Refused,
            &["FIELDS lacks one of x, y, z"],
        ),
        case(
            "pcd_fields_disagree",
            vec![(
                "f.pcd",
                text("FIELDS x y z\nSIZE 4 4\nTYPE F F F\nPOINTS 1\nDATA ascii\n1 2 3\n"),
            )],
            &["info", "{dir}/f.pcd"],
            Refused,
            &["disagree in length"],
        ),
        // ---- NPY
        case(
            "npy_bad_magic",
            vec![("f.npy", text("not numpy at all"))],
            &["info", "{dir}/f.npy"],
            Refused,
            &["NPY magic"],
        ),
        case(
            "npy_shape_wraps",
            vec![("f.npy", npy("<f4", "(4611686018427387904, 3)", &[0; 12]))],
            &["info", "{dir}/f.npy"],
            Refused,
            &["more data than any file holds"],
        ),
        case(
            "npy_truncated",
            vec![("f.npy", npy("<f4", "(10, 3)", &[0; 12]))],
            &["info", "{dir}/f.npy"],
            Refused,
            &["needs 120 bytes"],
        ),
        case(
            "npy_integer_dtype",
            vec![("f.npy", npy("<i4", "(1, 3)", &[0; 12]))],
            &["info", "{dir}/f.npy"],
            Refused,
            &["dtype \"<i4\""],
        ),
        case(
            "npy_four_columns",
            vec![("f.npy", npy("<f4", "(1, 4)", &[0; 16]))],
            &["info", "{dir}/f.npy"],
            Refused,
            &["expected (N, 3)"],
        ),
        // ---- meshes (opde object)
        case(
            "stl_empty",
            vec![("part.stl", Vec::new())],
            &object,
            Refused,
            &["part.stl", "shorter than a binary STL header"],
        ),
        case(
            "stl_ascii_cut_at_a_facet",
            vec![("part.stl", prism_stl(1.0, false))],
            &object,
            Refused,
            &["endsolid"],
        ),
        case(
            "stl_ascii_two_numbers",
            vec![(
                "part.stl",
                text("solid x\nfacet normal 0 0 1\nouter loop\nvertex 1 2\n"),
            )],
            &object,
            Refused,
            &["a vertex needs three numbers"],
        ),
        case(
            "stl_binary_count_lies",
            vec![("part.stl", {
                let mut b = vec![0u8; 80];
                b.extend_from_slice(&1000u32.to_le_bytes());
                b.extend_from_slice(&[0; 50]);
                b
            })],
            &object,
            Refused,
            &["promises 1000 triangles"],
        ),
        case(
            "stl_in_metres",
            vec![("part.stl", prism_stl(0.001, true))],
            &object,
            Refused,
            &["metres", "scale it by 1000"],
        ),
        case(
            "stl_stray_vertex_10_to_the_12",
            vec![(
                "part.stl",
                String::from_utf8(prism_stl(1.0, true))
                    .expect("text")
                    .replacen("vertex 10 0 -7", "vertex 1000000000000 0 -7", 1)
                    .into_bytes(),
            )],
            &object,
            Refused,
            &["more than the 5000 mm"],
        ),
        case(
            "stl_nan_vertex",
            vec![(
                "part.stl",
                String::from_utf8(prism_stl(1.0, true))
                    .expect("text")
                    .replacen("vertex 10 0 -7", "vertex NaN 0 -7", 1)
                    .into_bytes(),
            )],
            &object,
            Refused,
            &["NaN or infinite"],
        ),
        // `opde info` named no vertex: it described a "NaN mm²" surface.
        case(
            "info_stl_nan_vertex",
            vec![(
                "part.stl",
                String::from_utf8(prism_stl(1.0, true))
                    .expect("text")
                    .replacen("vertex 10 0 -7", "vertex NaN 0 -7", 1)
                    .into_bytes(),
            )],
            &["info", "{dir}/part.stl"],
            Refused,
            &[
                "part.stl",
                "vertex",
                "NaN or infinite",
                "the mesh is damaged",
            ],
        ),
        case(
            "obj_face_past_vertices",
            vec![("part.obj", text("v 0 0 0\nv 10 0 0\nv 0 10 0\nf 1 2 9\n"))],
            &["object", "{dir}/part.obj"],
            Refused,
            &["part.obj"],
        ),
        case(
            "mesh_unknown_extension",
            vec![("part.xyz", text("1 2 3"))],
            &["object", "{dir}/part.xyz"],
            Refused,
            &["unknown file type \"xyz\""],
        ),
        case(
            "object_a_billion_keypoints",
            vec![("part.stl", prism_stl(1.0, true))],
            &["object", "{dir}/part.stl", "--keypoints", "1000000000"],
            Refused,
            &["keypoints must be within 1..=1024"],
        ),
        case(
            "object_no_keypoints",
            vec![("part.stl", prism_stl(1.0, true))],
            &["object", "{dir}/part.stl", "--keypoints", "0"],
            Refused,
            &["--keypoints must be at least 1"],
        ),
        // ---- depth images and intrinsics
        case(
            "png_not_png",
            vec![
                ("d.png", text("GIF89a")),
                ("k.json", intrinsics("600", "4", "")),
                ok_poses.clone(),
            ],
            &predict_depth,
            Refused,
            &["d.png", "malformed depth PNG"],
        ),
        case(
            "png_8_bit",
            vec![
                (
                    "d.png",
                    png(
                        8,
                        6,
                        8,
                        0,
                        &[0x78, 0x01, 0x03, 0x00, 0x00, 0x00, 0x00, 0x01],
                    ),
                ),
                ("k.json", intrinsics("600", "4", "")),
                ok_poses.clone(),
            ],
            &predict_depth,
            Refused,
            &["must be 16-bit grayscale"],
        ),
        case(
            "png_100000_squared_header",
            vec![
                (
                    "d.png",
                    png(
                        100_000,
                        100_000,
                        16,
                        0,
                        &[0x78, 0x01, 0x03, 0x00, 0x00, 0x00, 0x00, 0x01],
                    ),
                ),
                ("k.json", intrinsics("600", "4", "")),
                ok_poses.clone(),
            ],
            &predict_depth,
            Refused,
            &["larger than any depth sensor"],
        ),
        case(
            "png_truncated",
            vec![
                ("d.png", {
                    let mut p = depth_png();
                    p.truncate(60);
                    p
                }),
                ("k.json", intrinsics("600", "4", "")),
                ok_poses.clone(),
            ],
            &predict_depth,
            Refused,
            &["d.png"],
        ),
        case(
            "depth_without_intrinsics",
            vec![("d.png", depth_png()), ok_poses.clone()],
            &[
                "predict",
                "--model",
                "{model}",
                "--cloud",
                "{dir}/d.png",
                "--poses",
                "{dir}/poses.json",
            ],
            Refused,
            &["needs intrinsics", "--intrinsics"],
        ),
        depth_case(
            "intrinsics_negative_focal",
            intrinsics("-600", "4", ""),
            &["k.json", "must be positive", "mirrors"],
        ),
        depth_case(
            "intrinsics_zero_focal",
            intrinsics("0", "4", ""),
            &["fx = 0"],
        ),
        depth_case(
            "intrinsics_depth_scale_string",
            intrinsics("600", "4", ", \"depth_scale\": \"0.1\""),
            &["depth_scale must be a number, got \"0.1\""],
        ),
        depth_case(
            "intrinsics_negative_depth_scale",
            intrinsics("600", "4", ", \"depth_scale\": -0.1"),
            &["depth_scale -0.1 is not a plausible"],
        ),
        depth_case(
            "intrinsics_for_another_size",
            intrinsics("600", "4", ", \"image_size\": [1944, 1200]"),
            &["the image is 8×6 but the intrinsics are for 1944×1200"],
        ),
        // A depth PNG half the size its intrinsics are for said "the pose is far from the cloud".
        depth_case(
            "intrinsics_for_a_twice_larger_image",
            intrinsics("600", "8", ""),
            &[
                "principal point (8, 3) lies at the edge of the 8×6 image",
                "another image size",
            ],
        ),
        depth_case(
            "intrinsics_principal_point_outside",
            intrinsics("600", "972", ""),
            &["principal point (972, 3) lies outside the 8×6 image"],
        ),
        depth_case(
            "intrinsics_with_skew",
            text("{\"cam_K\": [600, 5, 4, 0, 600, 3, 0, 0, 1]}"),
            &["no skew"],
        ),
        depth_case(
            "intrinsics_eight_numbers",
            text("{\"cam_K\": [600, 0, 4, 0, 600, 3, 0, 0]}"),
            &["must hold 9 numbers"],
        ),
        depth_case(
            "intrinsics_not_json",
            text("{cam_K: 1"),
            &["k.json", "invalid JSON"],
        ),
        case(
            "depth_scale_zero",
            vec![
                ("d.png", depth_png()),
                ("k.json", intrinsics("600", "4", "")),
                ok_poses.clone(),
            ],
            &[
                "predict",
                "--model",
                "{model}",
                "--cloud",
                "{dir}/d.png",
                "--intrinsics",
                "{dir}/k.json",
                "--depth-scale",
                "0",
                "--poses",
                "{dir}/poses.json",
            ],
            Refused,
            &["--depth-scale", "depth_scale 0 is not a plausible"],
        ),
        case(
            "info_depth_scale_nan",
            vec![
                ("d.png", depth_png()),
                ("k.json", intrinsics("600", "4", "")),
            ],
            &[
                "info",
                "{dir}/d.png",
                "--intrinsics",
                "{dir}/k.json",
                "--depth-scale",
                "NaN",
            ],
            Refused,
            &["--depth-scale"],
        ),
        // ---- initial poses
        poses_case(
            "poses_not_json",
            text("[{"),
            Refused,
            &["poses.json", "not JSON"],
        ),
        poses_case(
            "poses_eight_rotation_numbers",
            text("[{\"cam_R_m2c\": [1, 0, 0, 0, 1, 0, 0, 0], \"cam_t_m2c\": [0, 0, 400]}]"),
            Refused,
            &["pose 0: cam_R_m2c must hold 9 numbers, found 8"],
        ),
        poses_case(
            "poses_scaled_rotation",
            text("[{\"cam_R_m2c\": [2, 0, 0, 0, 1, 0, 0, 0, 1], \"cam_t_m2c\": [0, 0, 400]}]"),
            Refused,
            &["not orthonormal"],
        ),
        poses_case(
            "poses_reflection",
            text("[{\"cam_R_m2c\": [-1, 0, 0, 0, 1, 0, 0, 0, 1], \"cam_t_m2c\": [0, 0, 400]}]"),
            Refused,
            &["a reflection (det −1)"],
        ),
        poses_case(
            "poses_1e39",
            text("[{\"cam_R_m2c\": [1, 0, 0, 0, 1, 0, 0, 0, 1e39], \"cam_t_m2c\": [0, 0, 400]}]"),
            Refused,
            &["NaN or infinite"],
        ),
        poses_case(
            "poses_bottom_row",
            text(
                "[{\"cam_from_obj\": [[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 400], [0, 0, 1, 1]]}]",
            ),
            Refused,
            &["bottom row"],
        ),
        poses_case("poses_empty", text("[]"), Refused, &["holds no poses"]),
        poses_case(
            "poses_several_images",
            text(&format!("{{\"0\": {POSE_OK}, \"1\": {POSE_OK}}}")),
            Refused,
            &["poses for 2 images", "--image"],
        ),
        poses_case(
            "pose_far_from_the_points",
            text("[{\"cam_R_m2c\": [1, 0, 0, 0, 1, 0, 0, 0, 1], \"cam_t_m2c\": [500, 0, 400]}]"),
            NoDecision,
            &["no decision: no scene point lies within"],
        ),
        // ---- model folders
        case(
            "model_missing",
            vec![ok_cloud.clone(), ok_poses.clone()],
            &predict_model,
            Refused,
            &["model.json", "is this a model folder?"],
        ),
        model_case(
            "model_obj_from_sym_1e39",
            meta_with(|v| v["object"]["obj_from_sym"][0][0] = 1e39.into()),
            weights(),
            &["model.json", "obj_from_sym", "NaN or infinite"],
        ),
        model_case(
            "model_obj_from_sym_sheared",
            meta_with(|v| v["object"]["obj_from_sym"][0][1] = 0.5.into()),
            weights(),
            &["obj_from_sym", "not orthonormal"],
        ),
        model_case(
            "model_reflection_temperature_1e-30",
            meta_with(|v| {
                v["calibration"]["reflection_temperature"] = 1e-30.into();
            }),
            weights(),
            &["calibration temperatures", "rerun opde calibrate"],
        ),
        model_case(
            "model_certified_threshold_7",
            meta_with(|v| {
                v["certification"]["rules"][0]["certificate"]["threshold"] = 7.0.into();
            }),
            weights(),
            &[
                "certification is not usable",
                "outside (0, 1]",
                "rerun opde calibrate",
            ],
        ),
        model_case(
            "model_a_billion_points",
            meta_with(|v| v["config"]["points"] = 1_000_000_000u64.into()),
            weights(),
            &["points is 1000000000; at most 16384"],
        ),
        model_case(
            "model_features_48",
            meta_with(|v| v["config"]["features"] = 48.into()),
            weights(),
            &["features is 48", "multiple of 32"],
        ),
        model_case(
            "model_radius_zero",
            meta_with(|v| v["object"]["radius_mm"] = 0.into()),
            weights(),
            &["radius_mm must be positive"],
        ),
        model_case(
            "model_wrong_format",
            meta_with(|v| v["format"] = "opde-model/9".into()),
            weights(),
            &["format is \"opde-model/9\""],
        ),
        model_case(
            "weights_nan",
            meta_with(|_| {}),
            weights_with(|w| {
                let at = data_start(w);
                w[at..at + 4].copy_from_slice(&f32::NAN.to_le_bytes());
            }),
            &["model.safetensors", "NaN or infinite weight"],
        ),
        model_case(
            "weights_truncated",
            meta_with(|_| {}),
            weights_with(|w| w.truncate(w.len() / 2)),
            &["model.safetensors", "do not agree"],
        ),
        model_case(
            "weights_header_length_lies",
            meta_with(|_| {}),
            weights_with(|w| w[..8].copy_from_slice(&u64::MAX.to_le_bytes())),
            &["runs past the file"],
        ),
        // ---- BOP scenes
        case(
            "scene_camera_negative_focal",
            vec![
                (
                    "s/scene_camera.json",
                    scene_camera("[-900, 0, 4, 0, -900, 3, 0, 0, 1]", "0.1"),
                ),
                ("s/depth/000000.png", depth_png()),
                ok_poses.clone(),
            ],
            &predict_bop,
            Refused,
            &["scene_camera.json", "image 0", "must be positive"],
        ),
        case(
            "scene_camera_negative_depth_scale",
            vec![
                ("s/scene_camera.json", scene_camera(K_OK, "-1")),
                ("s/depth/000000.png", depth_png()),
                ok_poses.clone(),
            ],
            &predict_bop,
            Refused,
            &["depth_scale -1 is not a plausible"],
        ),
        case(
            "scene_camera_for_another_size",
            vec![
                (
                    "s/scene_camera.json",
                    scene_camera("[600, 0, 972, 0, 600, 600, 0, 0, 1]", "0.1"),
                ),
                ("s/depth/000000.png", depth_png()),
                ok_poses.clone(),
            ],
            &predict_bop,
            Refused,
            &["000000.png", "principal point"],
        ),
        case(
            "scene_gt_not_a_rotation",
            vec![
                ("s/scene_camera.json", scene_camera(K_OK, "0.1")),
                (
                    "s/scene_gt.json",
                    text(
                        "{\"0\": [{\"cam_R_m2c\": [1, 0, 0, 0, 2, 0, 0, 0, 1], \"cam_t_m2c\": [0, 0, 400], \"obj_id\": 1}]}",
                    ),
                ),
                ("s/depth/000000.png", depth_png()),
                ok_poses.clone(),
            ],
            &predict_bop,
            Refused,
            &["scene_gt.json", "image 0, instance 0", "not orthonormal"],
        ),
        // ---- options
        case(
            "synth_100000_instances",
            vec![],
            &[
                "synth",
                "--out",
                "{dir}/ds",
                "--scenes",
                "1",
                "--instances",
                "100000",
            ],
            Refused,
            &["at most 500"],
        ),
        case(
            "cell_unknown_task",
            vec![],
            &["cell", "--task", "spin", "--out", "{dir}/cell"],
            Refused,
            &["--task must be reflection, pose or task:N"],
        ),
        case(
            "cell_unknown_strategy",
            vec![],
            &["cell", "--strategy", "best", "--out", "{dir}/cell"],
            Refused,
            &[
                "--strategy must be both, all, or a comma list of distribution, paper, baseline, baseline+check",
            ],
        ),
        case(
            "cell_task_tolerance_out_of_range",
            vec![],
            &["cell", "--policy", "task:0", "--out", "{dir}/cell"],
            Refused,
            &["--task must be reflection, pose or task:N"],
        ),
        case(
            "cell_insertable_unparsable",
            vec![],
            &["cell", "--insertable", "sideways:10", "--out", "{dir}/cell"],
            Refused,
            &["--insertable", "lying:DEG or upright:DEG"],
        ),
        case(
            "cell_model_of_another_part",
            vec![],
            &[
                "cell",
                "--part",
                "builtin:object-1",
                "--model",
                "{model}",
                "--out",
                "{dir}/cell",
            ],
            Refused,
            &["trained for object \"object-2\"", "object-1"],
        ),
        case(
            "cell_no_parts",
            vec![],
            &["cell", "--parts", "0", "--out", "{dir}/cell"],
            Refused,
            &["the parts dropped must be within 1–200"],
        ),
        case(
            "cell_wrong_reflection_rate_above_one",
            vec![],
            &["cell", "--wrong-reflection", "1.5", "--out", "{dir}/cell"],
            Refused,
            &["wrong-reflection rate must be within 0–1"],
        ),
        case(
            "cell_recheck_level_not_a_probability",
            vec![],
            &["cell", "--recheck-below", "NaN", "--out", "{dir}/cell"],
            Refused,
            &["the recheck level must be within 0–1"],
        ),
        case(
            "cell_least_seen_share_not_a_share",
            vec![],
            &["cell", "--min-seen", "1.5", "--out", "{dir}/cell"],
            Refused,
            &["the least seen share must be within 0–1, got 1.5"],
        ),
        case(
            "cell_part_spec_missing",
            vec![],
            &[
                "cell",
                "--part",
                "{dir}/none.json",
                "--model",
                "{model}",
                "--out",
                "{dir}/cell",
            ],
            Refused,
            &["none.json", "cannot read"],
        ),
        case(
            "demo_100000_instances",
            vec![],
            &["demo", "--instances", "100000", "--out", "{dir}/demo"],
            Refused,
            &["--instances must be within 1..=500"],
        ),
        case(
            "train_batch_of_a_hundred_million",
            vec![],
            &[
                "train",
                "--data",
                "{dir}/none",
                "--out",
                "{dir}/run",
                "--steps",
                "1",
                "--batch",
                "100000000",
            ],
            Refused,
            &["batch (100000000) must be at most 256"],
        ),
        case(
            "info_zero_normals_warns",
            vec![("f.ply", ascii_ply(&cylinder(), Some([0.0, 0.0, 0.0])))],
            &["info", "{dir}/f.ply"],
            Accepted,
            &["360 normals are zero or not finite"],
        ),
        case(
            "eval_dataset_missing",
            vec![],
            &["eval", "--model", "{model}", "--data", "{dir}/nothing"],
            Refused,
            &["nothing/models/opde_objects.json", "cannot read the file"],
        ),
        case(
            "eval_a_billion_poses_per_instance",
            vec![],
            &[
                "eval",
                "--model",
                "{model}",
                "--data",
                "{dir}/nothing",
                "--poses-per-instance",
                "1000000000",
            ],
            Refused,
            &["--poses-per-instance must be within 1..=1000"],
        ),
        case(
            "eval_visibility_above_one",
            vec![],
            &[
                "eval",
                "--model",
                "{model}",
                "--data",
                "{dir}/nothing",
                "--min-visib",
                "2",
            ],
            Refused,
            &["--min-visib must be within [0, 1]"],
        ),
        case(
            "calibrate_dataset_missing",
            vec![],
            &["calibrate", "--model", "{model}", "--data", "{dir}/nothing"],
            Refused,
            &["nothing/models/opde_objects.json", "cannot read the file"],
        ),
        case(
            "calibrate_model_missing",
            vec![],
            &[
                "calibrate",
                "--model",
                "{dir}/none",
                "--data",
                "{dir}/nothing",
            ],
            Refused,
            &["none/model.json", "is this a model folder?"],
        ),
        case(
            "calibrate_target_out_of_range",
            vec![],
            &[
                "calibrate",
                "--model",
                "{model}",
                "--data",
                "{dir}/nothing",
                "--target",
                "1",
            ],
            Refused,
            &["--target (1)", "strictly between 0 and 1"],
        ),
        case(
            "calibrate_target_of_a_rule_not_certified",
            vec![],
            &[
                "calibrate",
                "--model",
                "{model}",
                "--data",
                "{dir}/nothing",
                "--target",
                "4-fold=0.995",
            ],
            Refused,
            &["--target 4-fold=0.995", "not among the rules certified"],
        ),
        case(
            "calibrate_floor_out_of_range",
            vec![],
            &[
                "calibrate",
                "--model",
                "{model}",
                "--data",
                "{dir}/nothing",
                "--min-tau",
                "0.3",
            ],
            Refused,
            &["--min-tau must be within [0.5, 1)"],
        ),
        case(
            "calibrate_certify_on_test",
            vec![],
            &[
                "calibrate",
                "--model",
                "{model}",
                "--data",
                "{dir}/nothing",
                "--cal-split",
                "test",
            ],
            Refused,
            &[
                "refusing to certify thresholds on split \"test\"",
                "--cal-scenes",
            ],
        ),
        case(
            "eval_tau_out_of_range",
            vec![],
            &[
                "eval",
                "--model",
                "{model}",
                "--data",
                "{dir}/nothing",
                "--tau",
                "1.5",
            ],
            Refused,
            &["τ must be within (0, 1]"],
        ),
        case(
            "onboard_minutes_below_a_session",
            vec![],
            &[
                "onboard",
                "builtin:shaft",
                "--out",
                "{dir}/o",
                "--minutes",
                "0.05",
            ],
            Refused,
            &["--minutes must be 0 (no training", "or within 0.1..=10000"],
        ),
        case(
            "onboard_into_a_folder_of_something_else",
            vec![("o/keep.txt", text("mine"))],
            &["onboard", "builtin:shaft", "--out", "{dir}/o"],
            Refused,
            &["is not empty and holds no onboard.json"],
        ),
        case(
            "info_missing_file",
            vec![],
            &["info", "{dir}/nothing.ply"],
            Refused,
            &["nothing.ply", "cannot read the file"],
        ),
        case(
            "info_unknown_extension",
            vec![("f", text("x"))],
            &info,
            Refused,
            &["unknown file type"],
        ),
    ]
}

fn run_case(c: &Case, root: &Path) -> Result<(), String> {
    let dir = root.join(c.name);
    std::fs::create_dir_all(&dir).map_err(|e| e.to_string())?;
    for (name, bytes) in &c.files {
        let path = dir.join(name);
        std::fs::create_dir_all(path.parent().expect("in the case folder"))
            .map_err(|e| e.to_string())?;
        std::fs::write(&path, bytes).map_err(|e| e.to_string())?;
    }
    let (dir_s, model_s) = (dir.display().to_string(), model());
    let args: Vec<String> = c
        .args
        .iter()
        .map(|a| a.replace("{dir}", &dir_s).replace("{model}", &model_s))
        .collect();
    let o: Output = Command::new(env!("CARGO_BIN_EXE_opde"))
        .args(&args)
        .env("RAYON_NUM_THREADS", "1")
        .output()
        .map_err(|e| e.to_string())?;
    let (out, err) = (
        String::from_utf8_lossy(&o.stdout).into_owned(),
        String::from_utf8_lossy(&o.stderr).into_owned(),
    );
    let fail = |why: &str| {
        Err(format!(
            "{why}\n  exit {:?}\n  stdout: {out}\n  stderr: {err}",
            o.status.code()
        ))
    };
    if err.contains("panicked") {
        return fail("panicked");
    }
    let (code, haystack) = match c.expect {
        Expect::Refused => (1, &err),
        Expect::NoDecision | Expect::Accepted => (0, &out),
        Expect::Warned => (0, &err),
    };
    if o.status.code() != Some(code) {
        return fail(&format!("expected exit {code}"));
    }
    if matches!(c.expect, Expect::Refused)
        && (err.trim_end().lines().count() != 1 || !err.starts_with("error: "))
    {
        return fail("expected exactly one `error: ` line");
    }
    for s in &c.says {
        if !haystack.contains(s) {
            return fail(&format!("the message lacks {s:?}"));
        }
    }
    Ok(())
}

#[test]
fn bad_input_catalogue() {
    let root = std::env::temp_dir().join(format!("opde-catalogue-{}", std::process::id()));
    let cases = catalogue();
    assert!(cases.len() >= 60, "{} cases", cases.len());
    let failures: Vec<String> = cases
        .iter()
        .filter_map(|c| run_case(c, &root).err().map(|e| format!("{}: {e}", c.name)))
        .collect();
    let _ = std::fs::remove_dir_all(&root);
    assert!(
        failures.is_empty(),
        "{} of {} cases failed:\n{}",
        failures.len(),
        cases.len(),
        failures.join("\n")
    );
}

/// Regression (issue 14): every command panicked when stdout was a closed pipe.
#[test]
fn regression_closed_stdout_pipe_panics() {
    let mut child = Command::new(env!("CARGO_BIN_EXE_opde"))
        .args(["object", "builtin:shaft"])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("runs");
    drop(child.stdout.take());
    let o = child.wait_with_output().expect("ends");
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!err.contains("panicked"), "{err}");
    assert!(
        err.is_empty(),
        "a closed pipe ends the program quietly: {err}"
    );
}

/// Regression (issue 14): a full output device (`> /dev/full`) panicked; now one line, exit 1.
#[test]
fn regression_full_stdout_panics() {
    let Ok(full) = std::fs::OpenOptions::new().write(true).open("/dev/full") else {
        return;
    };
    let o = Command::new(env!("CARGO_BIN_EXE_opde"))
        .args(["object", "builtin:shaft"])
        .stdout(full)
        .output()
        .expect("runs");
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(1), "{err}");
    assert_eq!(err.trim_end().lines().count(), 1, "{err}");
    assert!(err.contains("cannot write the output"), "{err}");
}
