//! The payload of a prepared model (format version 3): a small `postcard` record that names
//! every array's length, then the arrays themselves as raw little-endian numbers, each at a
//! file offset that is a multiple of [`ALIGN`], so that a reader uses them where they lie (the
//! file mapped, [`crate::store::Store`]). Version 2 had the same arrays packed, read into
//! vectors of their own: on this VM fresh pages cost ~3.5 µs each (docs/registration.md,
//! *Speed*), and a mapped file's are the page cache's.
//!
//! After the meta record's length (`u32`) and the record, the arrays follow in this order: the
//! points and the normals (`[f64; 3]` each); with a mesh its triangles (`[u32; 3]`), face
//! normals (`[f64; 3]`), hierarchy nodes ([`Node`]'s bytes: the box's six coordinates, then its
//! `start` and `count` as `u32`), triangle order, offsets and triangles around the vertices
//! (`u32` each), and the triangles' bounding spheres (`[f64; 4]`); the region labels (`u8`)
//! when there are any. An array that is not empty starts at the next multiple of [`ALIGN`]
//! (zero bytes between), and the payload ends where the last one does. The lengths are the
//! record's, checked against the payload's size before any array is used; their consistency
//! with each other is [`crate::surface::Surface::from_parts`]'s to check.

use super::{HEADER, Payload, Source};
use crate::bvh::Node;
use crate::store::{Bytes, Store};
use crate::surface::{MeshParts, NormalSource, SurfaceParts};
use std::sync::Arc;

/// Every array starts at a file offset that is a multiple of this (a cache line; more than any
/// element's alignment).
const ALIGN: u64 = 64;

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
    spheres: u64,
}

/// Why a big-endian build neither writes nor reads prepared models.
const LITTLE_ENDIAN_ONLY: &str = "prepared models are little-endian; this build is big-endian";

/// The arrays, in file order.
const ARRAYS: usize = 10;

/// Bytes of one element of type `T` in the file (its arrays are `T`'s bytes as they are).
fn bytes_of<T>() -> u64 {
    std::mem::size_of::<T>() as u64
}

/// Each array's length and element size, in file order.
fn arrays(meta: &Meta) -> [(u64, u64); ARRAYS] {
    let m = meta.mesh.as_ref();
    let mesh = |f: fn(&MeshMeta) -> u64| m.map_or(0, f);
    [
        (meta.points, bytes_of::<[f64; 3]>()),
        (meta.normals, bytes_of::<[f64; 3]>()),
        (mesh(|m| m.triangles), bytes_of::<[u32; 3]>()),
        (mesh(|m| m.face_normals), bytes_of::<[f64; 3]>()),
        (mesh(|m| m.nodes), bytes_of::<Node>()),
        (mesh(|m| m.order), bytes_of::<u32>()),
        (mesh(|m| m.offsets), bytes_of::<u32>()),
        (mesh(|m| m.vertex_tris), bytes_of::<u32>()),
        (mesh(|m| m.spheres), bytes_of::<[f64; 4]>()),
        (meta.regions.unwrap_or(0), bytes_of::<u8>()),
    ]
}

/// Where each array starts in the file, and where the last one ends, for a record of
/// `meta_len` bytes (`None` beyond 2⁶⁴).
fn layout(meta_len: u64, arrays: &[(u64, u64); ARRAYS]) -> Option<([u64; ARRAYS], u64)> {
    let mut at = (HEADER as u64).checked_add(4)?.checked_add(meta_len)?;
    let mut offsets = [0; ARRAYS];
    for (o, &(n, size)) in offsets.iter_mut().zip(arrays) {
        if n > 0 {
            at = at.checked_next_multiple_of(ALIGN)?;
        }
        *o = at;
        at = n.checked_mul(size)?.checked_add(at)?;
    }
    Some((offsets, at))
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
            spheres: len(m.spheres.len()),
        }),
        regions: p.regions.as_ref().map(|r| len(r.len())),
    };
    let record = postcard::to_stdvec(&meta).map_err(|e| e.to_string())?;
    let (offsets, end) = layout(len(record.len()), &arrays(&meta)).ok_or("too large")?;
    let mut chunks: Vec<&[u8]> = vec![
        bytemuck::cast_slice(&s.points),
        bytemuck::cast_slice(&s.normals),
    ];
    match &s.mesh {
        Some(m) => chunks.extend([
            bytemuck::cast_slice(&m.triangles),
            bytemuck::cast_slice(&m.face_normals),
            bytemuck::cast_slice(&m.nodes),
            bytemuck::cast_slice(&m.order),
            bytemuck::cast_slice(&m.offsets),
            bytemuck::cast_slice(&m.vertex_tris),
            bytemuck::cast_slice(&m.spheres),
        ]),
        None => chunks.extend([&[][..]; 7]),
    }
    chunks.push(p.regions.as_deref().unwrap_or_default());
    // Offsets count from the file's start; the payload follows the header.
    let mut body = Vec::with_capacity((end - HEADER as u64) as usize);
    body.extend_from_slice(&(record.len() as u32).to_le_bytes());
    body.extend_from_slice(&record);
    for (chunk, &at) in chunks.iter().zip(&offsets) {
        body.resize((at - HEADER as u64) as usize, 0);
        body.extend_from_slice(chunk);
    }
    Ok(body)
}

/// The payload of `bytes` (a whole file, its header and checksum already checked, whose payload
/// is `len` bytes): the record, its lengths checked against `len`, then each array as a view
/// into `bytes`.
pub(super) fn decode(bytes: &Arc<Bytes>, len: u64) -> Result<Payload, String> {
    if cfg!(target_endian = "big") {
        return Err(LITTLE_ENDIAN_ONLY.into());
    }
    let file = bytes.as_slice();
    let short = "payload: failed to fill whole buffer";
    let word = file.get(HEADER..HEADER + 4).ok_or(short)?;
    let meta_len = u64::from(u32::from_le_bytes([word[0], word[1], word[2], word[3]]));
    if meta_len > len.saturating_sub(4) {
        return Err("payload: its record is longer than the payload".into());
    }
    let record = &file[HEADER + 4..HEADER + 4 + meta_len as usize];
    let meta: Meta = postcard::from_bytes(record).map_err(|e| format!("payload: {e}"))?;
    let arrays = arrays(&meta);
    let placed = layout(meta_len, &arrays);
    let want = HEADER as u64 + len;
    let Some((offsets, _)) = placed.filter(|&(_, end)| end == want) else {
        return Err(format!(
            "payload: its record's array lengths need {} bytes, the payload has {len}",
            placed.map_or("more than 2^64".to_string(), |(_, e)| (e - HEADER as u64)
                .to_string())
        ));
    };
    // Every array fits the file (the layout ends at its end) and is aligned (the offsets are
    // multiples of `ALIGN`; the bytes are mapped or 8-byte aligned).
    let mut k = 0;
    let mut next = || {
        let i = k;
        k += 1;
        (offsets[i] as usize, arrays[i].0 as usize)
    };
    fn view<T: bytemuck::Pod>(b: &Arc<Bytes>, (at, n): (usize, usize)) -> Result<Store<T>, String> {
        Store::view(b, at, n).ok_or_else(|| "payload: an array is not aligned".to_string())
    }
    let points = view(bytes, next())?;
    let normals = view(bytes, next())?;
    let mesh = match meta.mesh {
        None => None,
        Some(mm) => Some(MeshParts {
            triangles: view(bytes, next())?,
            face_normals: view(bytes, next())?,
            nodes: view(bytes, next())?,
            order: view(bytes, next())?,
            offsets: view(bytes, next())?,
            vertex_tris: view(bytes, next())?,
            spheres: view(bytes, next())?,
            max_radius: mm.max_radius,
        }),
    };
    let (at, n) = (offsets[ARRAYS - 1] as usize, arrays[ARRAYS - 1].0 as usize);
    let regions = meta.regions.map(|_| file[at..at + n].to_vec());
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
