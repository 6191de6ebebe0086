//! Bad bytes never panic: every reader of registration's outside input, fed random and mutated
//! bytes — bone models and point sets (PLY ascii/binary, STL ascii/binary, CSV, XYZ), the
//! registration wire message, the JSON and ITK files read back (INIT.json, RESULT.json, ITK
//! transforms), and prepared models (`.tkam`, also with their checksum repaired so that the
//! payload's own checks see the bytes). A fixed number of cases per parser from a fixed seed (see `mutate`); the
//! deep runs are `registration/fuzz` (docs/fuzzing.md). Every rejection of a file names the
//! file.

// Test code: a failed unwrap or expect is a failed test.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

mod mutate;

use std::path::{Path, PathBuf};

use mutate::{Mutations, bytes, check, mutations};
use nalgebra::{Isometry3, Point3, Vector3};
use registration::io::{Model, PlyEncoding, parse_model, parse_points, write_ply};
use registration::wire::RegistrationMsg;

/// Cases per parser.
const CASES: u32 = 512;

fn scratch() -> PathBuf {
    let d = std::env::temp_dir().join(format!("tka-fuzz-bytes-{}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// A small mesh with normals and regions, as the simulator's bones carry them.
fn model() -> Model {
    let points = (0..12)
        .map(|i| {
            let a = f64::from(i) * 0.5;
            Point3::new(0.02 * a.cos(), 0.02 * a.sin(), 0.002 * f64::from(i))
        })
        .collect();
    Model {
        points,
        normals: Some(vec![Vector3::z(); 12]),
        triangles: Some((0..10).map(|i| [i, i + 1, i + 2]).collect()),
        regions: Some((0..12).map(|i| (i % 5) as u8).collect()),
    }
}

fn ply_bytes(enc: PlyEncoding) -> Vec<u8> {
    let p = scratch().join(format!("seed-{enc:?}.ply"));
    write_ply(&p, &model(), enc).unwrap();
    std::fs::read(&p).unwrap()
}

fn stl_ascii() -> Vec<u8> {
    let mut s = String::from("solid bone\n");
    for t in model().triangles.unwrap() {
        s.push_str("facet normal 0 0 1\n outer loop\n");
        for i in t {
            let p = model().points[i as usize] * 1e3;
            s.push_str(&format!("  vertex {} {} {}\n", p.x, p.y, p.z));
        }
        s.push_str(" endloop\nendfacet\n");
    }
    s.push_str("endsolid bone\n");
    s.into_bytes()
}

fn stl_binary() -> Vec<u8> {
    let m = model();
    let tris = m.triangles.unwrap();
    let mut b = vec![0u8; 80];
    b.extend_from_slice(&(tris.len() as u32).to_le_bytes());
    for t in tris {
        for v in [0.0f32, 0.0, 1.0] {
            b.extend_from_slice(&v.to_le_bytes());
        }
        for i in t {
            let p = m.points[i as usize] * 1e3;
            for c in [p.x, p.y, p.z] {
                b.extend_from_slice(&(c as f32).to_le_bytes());
            }
        }
        b.extend_from_slice(&[0, 0]);
    }
    b
}

fn points_text(sep: &str, header: bool) -> Vec<u8> {
    let mut s = if header {
        format!("x{sep}y{sep}z\n")
    } else {
        String::new()
    };
    for p in model().points {
        let p = p * 1e3;
        s.push_str(&format!("{:.4}{sep}{:.4}{sep}{:.4}\n", p.x, p.y, p.z));
    }
    s.into_bytes()
}

/// Reads `bytes` as the file `name` both as a model and as points: never a panic, and a
/// rejection names the file.
fn read_as(name: &str, bytes: &[u8]) {
    let path = Path::new(name);
    if let Err(e) = parse_model(path, bytes) {
        assert!(e.to_string().contains(name), "{e}");
    }
    if let Err(e) = parse_points(path, bytes) {
        assert!(e.to_string().contains(name), "{e}");
    }
}

fn fuzz_format(tag: &str, name: &'static str, seed: Vec<u8>) {
    assert!(
        parse_model(Path::new(name), &seed).is_ok(),
        "the {name} seed reads"
    );
    check(tag, CASES, mutations(seed.clone()), |m: Mutations| {
        read_as(name, &m.apply(&seed))
    });
}

#[test]
fn ply_ascii_mutated() {
    fuzz_format("ply_ascii", "bone.ply", ply_bytes(PlyEncoding::Ascii));
}

#[test]
fn ply_binary_mutated() {
    fuzz_format(
        "ply_binary",
        "bone.ply",
        ply_bytes(PlyEncoding::BinaryLittleEndian),
    );
}

#[test]
fn stl_ascii_mutated() {
    fuzz_format("stl_ascii", "bone.stl", stl_ascii());
}

#[test]
fn stl_binary_mutated() {
    fuzz_format("stl_binary", "bone.stl", stl_binary());
}

#[test]
fn csv_mutated() {
    fuzz_format("csv", "data.csv", points_text(",", true));
}

#[test]
fn xyz_mutated() {
    fuzz_format("xyz", "data.xyz", points_text(" ", false));
}

#[test]
fn random_bytes_in_every_format() {
    check("model_random", CASES, bytes(0..400), |b| {
        for name in ["r.ply", "r.stl", "r.csv", "r.xyz", "r.txt"] {
            read_as(name, &b);
        }
    });
}

#[test]
fn prepared_models_never_panic() {
    use registration::prepared::{
        HEADER_LEN, parse_prepared, payload_checksum, prepare, read_prepared,
    };
    let dir = scratch();
    let src = dir.join("small.ply");
    write_ply(&src, &model(), PlyEncoding::BinaryLittleEndian).unwrap();
    let out = dir.join("small.tkam");
    prepare(&src, &out).unwrap();
    let seed = std::fs::read(&out).unwrap();
    let path = Path::new("small.tkam");
    assert!(parse_prepared(path, &seed).is_ok());
    check(
        "prepared",
        CASES,
        (mutations(seed.clone()), proptest::bool::ANY),
        |(m, repair)| {
            let mut b = m.apply(&seed);
            if repair && b.len() >= HEADER_LEN {
                let len = (b.len() - HEADER_LEN) as u64;
                b[12..20].copy_from_slice(&len.to_le_bytes());
                let c = payload_checksum(&b[HEADER_LEN..]);
                b[20..24].copy_from_slice(&c.to_le_bytes());
            }
            let from_bytes = parse_prepared(path, &b);
            if let Err(e) = &from_bytes {
                assert!(e.to_string().contains("small.tkam"), "{e}");
            }
            // The file is mapped and its arrays are views into the mapping: it must neither
            // panic nor disagree with the bytes copied into memory.
            let file = dir.join("mutated.tkam");
            std::fs::write(&file, &b).unwrap();
            let from_file = read_prepared(&file);
            assert_eq!(
                from_file.is_ok(),
                from_bytes.is_ok(),
                "{:?}",
                from_file.err()
            );
            if let Err(e) = from_file {
                assert!(e.to_string().contains("mutated.tkam"), "{e}");
            }
        },
    );
}

/// The message as the subscriber sees it: any bytes in the payload's place.
fn message_from(bytes: &[u8]) -> RegistrationMsg {
    let mut buf = [0u8; std::mem::size_of::<RegistrationMsg>()];
    let n = bytes.len().min(buf.len());
    buf[..n].copy_from_slice(&bytes[..n]);
    // SAFETY: `RegistrationMsg` is `#[repr(C)]` plain old data — integers and floats only, no
    // padding, no invalid bit patterns (wire.rs) — and `buf` has its size; the read is
    // unaligned.
    unsafe { std::ptr::read_unaligned(buf.as_ptr().cast::<RegistrationMsg>()) }
}

#[test]
fn the_wire_message_validates_any_bytes() {
    let size = std::mem::size_of::<RegistrationMsg>();
    check(
        "wire",
        CASES,
        (bytes(size..size + 1), proptest::bool::ANY),
        |(b, fix_checksum)| {
            let mut msg = message_from(&b);
            // Past the checksum, the deeper checks (bone, finiteness, rigidity, flag) see the
            // bytes too.
            if fix_checksum {
                msg.checksum = msg.compute_checksum();
            }
            let _ = msg.validate();
        },
    );
}

/// Mutations of a valid RESULT.json / INIT.json / ITK file, read back through their readers
/// (which take paths: the cases go through a scratch file).
#[test]
fn json_and_itk_readers_never_panic() {
    let dir = scratch();
    let pose = Isometry3::translation(0.01, -0.02, 0.03)
        * nalgebra::UnitQuaternion::from_euler_angles(0.1, -0.2, 0.3);
    let init = dir.join("INIT.json");
    registration::report::write_init(&init, &pose).unwrap();
    let itk = dir.join("seed.tfm");
    registration::itk::write_itk(&itk, &pose, registration::itk::Space::Lps).unwrap();
    let seeds = [std::fs::read(&init).unwrap(), std::fs::read(&itk).unwrap()];
    let case = dir.join("case.json");
    let tfm = dir.join("case.tfm");
    // Through files: fewer cases (each costs two file writes).
    check(
        "json_itk",
        CASES / 4,
        (mutations(seeds[0].clone()), mutations(seeds[1].clone())),
        |(a, b)| {
            std::fs::write(&case, a.apply(&seeds[0])).unwrap();
            for r in [
                registration::report::read_init(&case).map(|_| ()),
                registration::report::read_result(&case).map(|_| ()),
            ] {
                if let Err(e) = r {
                    assert!(e.to_string().contains("case.json"), "{e}");
                }
            }
            std::fs::write(&tfm, b.apply(&seeds[1])).unwrap();
            if let Err(e) = registration::itk::read_itk_matrix(&tfm) {
                assert!(e.to_string().contains("case.tfm"), "{e}");
            }
        },
    );
}
