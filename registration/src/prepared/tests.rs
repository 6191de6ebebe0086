//! A prepared model answers exactly as the model it was made from, carries the source's
//! identity, and refuses damaged or inconsistent files without panicking.

use super::*;
use crate::surface::Matching;
use nalgebra::Point3;
use rand::{RngExt, SeedableRng};
use std::path::PathBuf;
use std::sync::Arc;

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
    let (mut p, _) = decode_payload(&Arc::new(Bytes::copied(&bytes))).unwrap();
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

/// [`parse_prepared`]'s verdict on `bytes` (copied into memory), the reason alone.
fn decode(bytes: &[u8]) -> Result<Prepared, String> {
    parse_prepared(Path::new("bytes"), bytes).map_err(|e| match e {
        Error::Format { reason, .. } => reason,
        e => e.to_string(),
    })
}

/// Why `bytes` are refused, by [`decode`]; [`read_prepared`], which maps the file, must refuse
/// them for the same reason.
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
            Box::new(|p| p.surface.mesh.as_mut().unwrap().triangles.to_mut()[5][1] = u32::MAX),
        ),
        (
            "normals",
            Box::new(|p| {
                p.surface.normals.to_mut().pop();
            }),
        ),
        (
            "finite",
            Box::new(|p| p.surface.points.to_mut()[3].z = f64::NAN),
        ),
        (
            "around the vertices",
            Box::new(|p| {
                p.surface.mesh.as_mut().unwrap().vertex_tris.to_mut()[0] = u32::MAX;
            }),
        ),
        (
            "hierarchy",
            Box::new(|p| {
                let m = p.surface.mesh.as_mut().unwrap();
                let n = &mut m.nodes.to_mut()[0];
                n.start = 0;
                n.count = 0;
            }),
        ),
        (
            "hierarchy",
            Box::new(|p| {
                p.surface.mesh.as_mut().unwrap().order.to_mut().pop();
            }),
        ),
        (
            "bounding spheres",
            Box::new(|p| {
                p.surface.mesh.as_mut().unwrap().spheres.to_mut().pop();
            }),
        ),
        ("region", Box::new(|p| p.regions = Some(vec![1, 2, 3]))),
    ];
    for (want, f) in cases {
        let e = refused(&forged(f));
        assert!(e.contains(want), "{want}: {e}");
    }
}

/// The arrays a registration reads lie in the mapped file: a program that writes into it while
/// it is in use changes them, and the seal's second look at the checksum refuses the result.
#[test]
fn a_prepared_model_written_in_place_while_in_use_fails_its_seal() {
    use std::io::{Seek, SeekFrom, Write};
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("tibia.tkam");
    prepare(&bones("tibia.stl"), &out).unwrap();
    let read = read_prepared(&out).unwrap();
    let seal = read.seal();
    assert!(seal.check().is_ok());
    let before = read.surface.points()[100];
    // The 100th point's x, in place (the points are the first array).
    let len = std::fs::metadata(&out).unwrap().len();
    let bytes = std::fs::read(&out).unwrap();
    let at = (0..len as usize - 8)
        .step_by(8)
        .find(|&i| bytes[i..i + 8] == before.x.to_le_bytes())
        .unwrap();
    let mut f = std::fs::OpenOptions::new().write(true).open(&out).unwrap();
    f.seek(SeekFrom::Start(at as u64)).unwrap();
    f.write_all(&(before.x + 0.01).to_le_bytes()).unwrap();
    f.sync_all().unwrap();
    drop(f);
    assert_eq!(
        read.surface.points()[100].x,
        before.x + 0.01,
        "the mapping shows the write"
    );
    let e = seal.check().unwrap_err().to_string();
    assert!(
        e.contains("changed while it was in use") && e.contains("tibia.tkam"),
        "{e}"
    );
    // A copy in memory has nothing to change under it.
    let copy = parse_prepared(&out, &bytes).unwrap();
    std::fs::write(&out, b"gone").unwrap();
    assert!(copy.seal().check().is_ok());
}

/// Each array starts at a multiple of 64 bytes from the file's start, so that views of a mapped
/// file (page-aligned) or of its aligned copy are aligned for their elements.
#[test]
fn every_array_of_a_prepared_model_lies_aligned_in_its_file() {
    let file = Arc::new(Bytes::copied(&prepared_bytes()));
    let (p, _) = decode_payload(&file).unwrap();
    let m = p.surface.mesh.as_ref().unwrap();
    let start = file.as_slice().as_ptr() as usize;
    let offsets = [
        p.surface.points.as_ptr() as usize,
        p.surface.normals.as_ptr() as usize,
        m.triangles.as_ptr() as usize,
        m.face_normals.as_ptr() as usize,
        m.nodes.as_ptr() as usize,
        m.order.as_ptr() as usize,
        m.offsets.as_ptr() as usize,
        m.vertex_tris.as_ptr() as usize,
        m.spheres.as_ptr() as usize,
    ]
    .map(|a| a - start);
    assert!(offsets.iter().all(|o| o % 64 == 0), "{offsets:?}");
    assert!(offsets.windows(2).all(|w| w[0] < w[1]), "{offsets:?}");
}
