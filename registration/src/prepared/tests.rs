//! A prepared model answers exactly as the model it was made from, carries the source's
//! identity, and refuses damaged or inconsistent files without panicking.

use super::*;
use crate::surface::Matching;
use nalgebra::Point3;
use rand::{RngExt, SeedableRng};
use std::path::PathBuf;

fn bones(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../data/bones")
        .join(name)
}

fn queries(s: &Surface, n: usize) -> Vec<Point3<f64>> {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
    let pts = s.points();
    (0..n)
        .map(|_| {
            let p = pts[rng.random_range(0..pts.len())];
            let d = nalgebra::Vector3::new(
                rng.random_range(-4e-3..4e-3),
                rng.random_range(-4e-3..4e-3),
                rng.random_range(-4e-3..4e-3),
            );
            p + d
        })
        .collect()
}

#[test]
fn a_prepared_model_answers_exactly_as_its_source_and_names_it() {
    let dir = tempfile::tempdir().unwrap();
    for name in ["femur.stl", "tibia.ply"] {
        let src = bones(name);
        let out = dir.path().join(format!("{name}.{EXTENSION}"));
        let made = prepare(&src, &out).unwrap();
        let back = read_prepared(&out).unwrap();
        assert_eq!(back.source, made.source, "{name}");
        assert_eq!(
            back.source.model_id(),
            crate::wire::model_identity(&src).unwrap()
        );
        assert_eq!(back.source.file_name, name);
        assert_eq!(back.surface.len(), made.surface.len());
        assert_eq!(back.surface.has_mesh(), made.surface.has_mesh());
        assert_eq!(back.surface.normal_source(), made.surface.normal_source());
        assert_eq!(back.surface.spacing(), made.surface.spacing());
        assert_eq!(back.regions.is_some(), name.ends_with(".ply"));
        for q in queries(&made.surface, 2000) {
            for m in [Matching::Vertices, Matching::Triangles] {
                assert_eq!(
                    back.surface.closest(&q, m),
                    made.surface.closest(&q, m),
                    "{name}"
                );
            }
            assert_eq!(
                back.surface.signed_distance_to_surface(&q),
                made.surface.signed_distance_to_surface(&q)
            );
        }
    }
}

fn prepared_bytes() -> Vec<u8> {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("tibia.tkam");
    prepare(&bones("tibia.stl"), &out).unwrap();
    std::fs::read(&out).unwrap()
}

/// Re-encodes `parts` changed by `f` with a valid header: only the consistency checks stand
/// between such a file and the queries.
fn forged(f: impl FnOnce(&mut Payload)) -> Vec<u8> {
    let bytes = prepared_bytes();
    let mut p = decode_payload(&bytes).unwrap();
    f(&mut p);
    let body = format::encode(&p).unwrap();
    let mut file = bytes[..12].to_vec();
    file.extend_from_slice(&(body.len() as u64).to_le_bytes());
    file.extend_from_slice(&checksum(&body).to_le_bytes());
    file.extend_from_slice(&body);
    file
}

/// Files prepared before the checksum's implementation changed must still read: the check value
/// of CRC-32/ISO-HDLC (the one the format names) over the ASCII digits 1–9.
#[test]
fn the_checksum_is_crc_32_iso_hdlc() {
    assert_eq!(checksum(b"123456789"), 0xCBF4_3926);
    assert_eq!(payload_checksum(b""), 0);
}

/// Why `bytes` are refused, by [`decode`]; [`read_prepared`], which reads a file its own way
/// (array by array, the checksum on the way), must refuse them for the same reason.
fn refused(bytes: &[u8]) -> String {
    let reason = match decode(bytes) {
        Ok(_) => panic!("accepted"),
        Err(e) => e,
    };
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("refused.tkam");
    std::fs::write(&file, bytes).unwrap();
    match read_prepared(&file) {
        Ok(_) => panic!("accepted from the file: {reason}"),
        Err(e) => assert!(
            e.to_string().contains(&reason) && e.to_string().contains("refused.tkam"),
            "{e} / {reason}"
        ),
    }
    reason
}

#[test]
fn damaged_files_are_refused_by_the_header_and_the_checksum() {
    let good = prepared_bytes();
    assert!(decode(&good).is_ok());
    assert!(refused(b"solid tibia\n").contains("not a prepared model"));
    let mut v = good.clone();
    v[8] = 9;
    assert!(refused(&v).contains("version 9"));
    assert!(refused(&good[..good.len() - 10]).contains("truncated"));
    let mut flipped = good.clone();
    let mid = HEADER + (good.len() - HEADER) / 2;
    flipped[mid] ^= 0x10;
    assert!(refused(&flipped).contains("checksum"));
    // Cut short with a header that agrees: the record's lengths no longer fit the payload.
    let mut short = good[..good.len() - 8].to_vec();
    let len = (short.len() - HEADER) as u64;
    short[12..20].copy_from_slice(&len.to_le_bytes());
    let crc = payload_checksum(&short[HEADER..]);
    short[20..24].copy_from_slice(&crc.to_le_bytes());
    assert!(refused(&short).contains("array lengths"));
}

/// A change made to a valid payload.
type Forgery = Box<dyn FnOnce(&mut Payload)>;

#[test]
fn inconsistent_surfaces_with_a_valid_checksum_are_refused() {
    let cases: Vec<(&str, Forgery)> = vec![
        (
            "missing vertex",
            Box::new(|p| p.surface.mesh.as_mut().unwrap().triangles[5][1] = u32::MAX),
        ),
        (
            "normals",
            Box::new(|p| {
                p.surface.normals.pop();
            }),
        ),
        ("finite", Box::new(|p| p.surface.points[3][2] = f64::NAN)),
        (
            "around the vertices",
            Box::new(|p| {
                p.surface.mesh.as_mut().unwrap().vertex_tris[0] = u32::MAX;
            }),
        ),
        (
            "hierarchy",
            Box::new(|p| {
                let m = p.surface.mesh.as_mut().unwrap();
                m.nodes[0].start = 0;
                m.nodes[0].count = 0;
            }),
        ),
        (
            "hierarchy",
            Box::new(|p| {
                p.surface.mesh.as_mut().unwrap().order.pop();
            }),
        ),
        ("region", Box::new(|p| p.regions = Some(vec![1, 2, 3]))),
    ];
    for (want, f) in cases {
        let e = refused(&forged(f));
        assert!(e.contains(want), "{want}: {e}");
    }
}
