//! The payload of a prepared model (format version 2): a small `postcard` record that names
//! every array's length, then the arrays themselves as raw little-endian numbers, so that a
//! reader copies each one straight from the file into its own vector. Version 1 decoded a
//! `postcard` payload from the whole file read into memory: two fresh copies of 2 MB, and on
//! this VM a fresh page costs ~3.5 µs to fault in (docs/registration.md, *Speed*).
//!
//! After the meta record's length (`u32`) and the record, the arrays follow in this order: the
//! points and the normals (`[f64; 3]` each); with a mesh its triangles (`[u32; 3]`), face
//! normals (`[f64; 3]`), hierarchy nodes (seven `u64` words each: the box's six coordinates as
//! `f64` bits, then `start | count << 32`), triangle order, offsets and triangles around the
//! vertices (`u32` each); the region labels (`u8`) when there are any. The lengths are the
//! record's, checked against the payload's size before anything is allocated; their consistency
//! with each other is [`crate::surface::Surface::from_parts`]'s to check.

use super::{Payload, Source};
use crate::bvh::Node;
use crate::surface::{MeshParts, NormalSource, SurfaceParts};
use std::io::Read;

/// What the arrays after the record hold: every length, and the numbers that are not arrays.
#[derive(serde::Serialize, serde::Deserialize)]
struct Meta {
    source: Source,
    normal_source: NormalSource,
    spacing: f64,
    points: u64,
    normals: u64,
    mesh: Option<MeshMeta>,
    regions: Option<u64>,
}

#[derive(serde::Serialize, serde::Deserialize)]
struct MeshMeta {
    max_radius: f64,
    triangles: u64,
    face_normals: u64,
    nodes: u64,
    order: u64,
    offsets: u64,
    vertex_tris: u64,
}

/// Why a big-endian build neither writes nor reads prepared models.
const LITTLE_ENDIAN_ONLY: &str = "prepared models are little-endian; this build is big-endian";

/// Bytes of one element of type `T` in the file (its arrays are `T`'s bytes as they are).
fn bytes_of<T>() -> u64 {
    std::mem::size_of::<T>() as u64
}

fn node_words(n: &Node) -> [u64; 7] {
    let [a, b, c] = n.lo.map(f64::to_bits);
    let [d, e, f] = n.hi.map(f64::to_bits);
    [
        a,
        b,
        c,
        d,
        e,
        f,
        u64::from(n.start) | u64::from(n.count) << 32,
    ]
}

fn node_of(w: [u64; 7]) -> Node {
    Node {
        lo: [w[0], w[1], w[2]].map(f64::from_bits),
        hi: [w[3], w[4], w[5]].map(f64::from_bits),
        start: w[6] as u32,
        count: (w[6] >> 32) as u32,
    }
}

/// The payload's bytes (what the header's length and checksum cover).
pub(super) fn encode(p: &Payload) -> Result<Vec<u8>, String> {
    if cfg!(target_endian = "big") {
        return Err(LITTLE_ENDIAN_ONLY.into());
    }
    let s = &p.surface;
    let len = |v: usize| v as u64;
    let meta = Meta {
        source: p.source.clone(),
        normal_source: s.normal_source,
        spacing: s.spacing,
        points: len(s.points.len()),
        normals: len(s.normals.len()),
        mesh: s.mesh.as_ref().map(|m| MeshMeta {
            max_radius: m.max_radius,
            triangles: len(m.triangles.len()),
            face_normals: len(m.face_normals.len()),
            nodes: len(m.nodes.len()),
            order: len(m.order.len()),
            offsets: len(m.offsets.len()),
            vertex_tris: len(m.vertex_tris.len()),
        }),
        regions: p.regions.as_ref().map(|r| len(r.len())),
    };
    let meta = postcard::to_stdvec(&meta).map_err(|e| e.to_string())?;
    let mut body = Vec::new();
    body.extend_from_slice(&(meta.len() as u32).to_le_bytes());
    body.extend_from_slice(&meta);
    body.extend_from_slice(bytemuck::cast_slice(&s.points));
    body.extend_from_slice(bytemuck::cast_slice(&s.normals));
    if let Some(m) = &s.mesh {
        let nodes: Vec<[u64; 7]> = m.nodes.iter().map(node_words).collect();
        body.extend_from_slice(bytemuck::cast_slice(&m.triangles));
        body.extend_from_slice(bytemuck::cast_slice(&m.face_normals));
        body.extend_from_slice(bytemuck::cast_slice(&nodes));
        body.extend_from_slice(bytemuck::cast_slice(&m.order));
        body.extend_from_slice(bytemuck::cast_slice(&m.offsets));
        body.extend_from_slice(bytemuck::cast_slice(&m.vertex_tris));
    }
    if let Some(r) = &p.regions {
        body.extend_from_slice(r);
    }
    Ok(body)
}

/// Reads a payload of `len` bytes from `r`: the record, its lengths checked against `len`,
/// then each array straight into its vector.
pub(super) fn decode(r: &mut impl Read, len: u64) -> Result<Payload, String> {
    if cfg!(target_endian = "big") {
        return Err(LITTLE_ENDIAN_ONLY.into());
    }
    let short = |e: std::io::Error| format!("payload: {e}");
    let mut word = [0u8; 4];
    r.read_exact(&mut word).map_err(short)?;
    let meta_len = u64::from(u32::from_le_bytes(word));
    if meta_len > len.saturating_sub(4) {
        return Err("payload: its record is longer than the payload".into());
    }
    let mut meta = vec![0u8; meta_len as usize];
    r.read_exact(&mut meta).map_err(short)?;
    let meta: Meta = postcard::from_bytes(&meta).map_err(|e| format!("payload: {e}"))?;
    let m = meta.mesh.as_ref();
    // Each array's length and element size, as read below.
    let arrays = [
        (meta.points, bytes_of::<[f64; 3]>()),
        (meta.normals, bytes_of::<[f64; 3]>()),
        (m.map_or(0, |m| m.triangles), bytes_of::<[u32; 3]>()),
        (m.map_or(0, |m| m.face_normals), bytes_of::<[f64; 3]>()),
        (m.map_or(0, |m| m.nodes), bytes_of::<[u64; 7]>()),
        (m.map_or(0, |m| m.order), bytes_of::<u32>()),
        (m.map_or(0, |m| m.offsets), bytes_of::<u32>()),
        (m.map_or(0, |m| m.vertex_tris), bytes_of::<u32>()),
        (meta.regions.unwrap_or(0), bytes_of::<u8>()),
    ];
    let size = arrays.iter().try_fold(4 + meta_len, |acc, &(n, b)| {
        n.checked_mul(b)?.checked_add(acc)
    });
    if size != Some(len) {
        return Err(format!(
            "payload: its record's array lengths need {} bytes, the payload has {len}",
            size.map_or("more than 2^64".to_string(), |s| s.to_string())
        ));
    }
    // Every length fits the payload, so no vector below is larger than the file.
    let points = array::<[f64; 3]>(r, meta.points)?;
    let normals = array::<[f64; 3]>(r, meta.normals)?;
    let mesh = match meta.mesh {
        None => None,
        Some(mm) => Some(MeshParts {
            triangles: array::<[u32; 3]>(r, mm.triangles)?,
            face_normals: array::<[f64; 3]>(r, mm.face_normals)?,
            nodes: array::<[u64; 7]>(r, mm.nodes)?
                .into_iter()
                .map(node_of)
                .collect(),
            order: array::<u32>(r, mm.order)?,
            max_radius: mm.max_radius,
            offsets: array::<u32>(r, mm.offsets)?,
            vertex_tris: array::<u32>(r, mm.vertex_tris)?,
        }),
    };
    let regions = match meta.regions {
        None => None,
        Some(n) => Some(array::<u8>(r, n)?),
    };
    Ok(Payload {
        source: meta.source,
        surface: SurfaceParts {
            points,
            normals,
            normal_source: meta.normal_source,
            spacing: meta.spacing,
            mesh,
        },
        regions,
    })
}

/// `n` elements of `T` read from `r` into a vector of their own (zeroed, then filled in place:
/// the reader's bytes land in the vector's pages, with no buffer between).
fn array<T: bytemuck::Pod>(r: &mut impl Read, n: u64) -> Result<Vec<T>, String> {
    let mut v = vec![T::zeroed(); n as usize];
    r.read_exact(bytemuck::cast_slice_mut(&mut v))
        .map_err(|e| format!("payload: {e}"))?;
    Ok(v)
}
