//! STL meshes through `stl_io` (ASCII and binary, detected by content). Vertices are
//! deduplicated by exact value (an STL repeats each shared corner in every facet), triangles are
//! kept as indices; facets that collapse to a line or point are dropped.

use super::Model;
use crate::Error;
use nalgebra::Point3;
use rustc_hash::FxHashMap;
use std::collections::HashMap;
use std::path::Path;

/// Bytes of a binary STL's header and facet count, and of one facet.
const HEADER: usize = 84;
const FACET: usize = 50;

/// The fast path for binary STL (a file whose size is exactly 84 + 50 × its facet count):
/// facets decoded in place and welded ([`Weld`]). `None` for anything else (ASCII: `stl_io`
/// reads it).
fn parse_binary(path: &Path, bytes: &[u8]) -> Option<Result<Model, Error>> {
    if bytes.len() < HEADER {
        return None;
    }
    let n = facet_count(&bytes[..HEADER], bytes.len() as u64)?;
    let mut weld = Weld::new(n);
    for k in 0..n {
        let at = HEADER + FACET * k;
        if let Err(e) = weld.facet(path, k, &bytes[at..at + FACET]) {
            return Some(Err(e));
        }
    }
    Some(Ok(weld.finish()))
}

/// The facet count a binary STL's header gives, when the file's `len` is exactly what that many
/// facets take (`None`: not a binary STL).
fn facet_count(header: &[u8], len: u64) -> Option<usize> {
    let n = u32::from_le_bytes([header[80], header[81], header[82], header[83]]);
    (n > 0 && HEADER as u64 + FACET as u64 * u64::from(n) == len).then_some(n as usize)
}

/// Facets read at a time by [`read_binary`] (64 KB).
const CHUNK_FACETS: usize = 1310;

/// A binary STL read from its file a chunk at a time into one small buffer, welded as it
/// comes: the whole file in memory (1.1 MB for the bundled femur) cost a fresh process ~0.5 ms
/// of page faults more than the parse itself. `None` when the file is not a binary STL (by its
/// size), to be read whole.
pub(super) fn read_binary(path: &Path) -> Result<Option<Model>, Error> {
    use std::io::Read;
    let io = |e| Error::io(path, e);
    let mut file = std::fs::File::open(path).map_err(io)?;
    let len = file.metadata().map_err(io)?.len();
    if len < HEADER as u64 {
        return Ok(None);
    }
    let mut header = [0u8; HEADER];
    file.read_exact(&mut header).map_err(io)?;
    let Some(n) = facet_count(&header, len) else {
        return Ok(None);
    };
    let mut weld = Weld::new(n);
    let mut buf = vec![0u8; FACET * CHUNK_FACETS.min(n)];
    let mut k = 0;
    while k < n {
        let m = (n - k).min(CHUNK_FACETS);
        // A file cut short while it is read: an error, as any other failed read.
        file.read_exact(&mut buf[..m * FACET]).map_err(io)?;
        for (j, facet) in buf[..m * FACET].chunks_exact(FACET).enumerate() {
            weld.facet(path, k + j, facet)?;
        }
        k += m;
    }
    Ok(Some(weld.finish()))
}

/// A binary STL's corners deduplicated as its facets arrive, by their `f32` bits in an
/// `FxHashMap` (the compiler's own hash: a few times faster than SipHash on 12-byte keys;
/// `-0 = +0`).
struct Weld {
    points: Vec<Point3<f64>>,
    index: FxHashMap<[u32; 3], u32>,
    triangles: Vec<[u32; 3]>,
}

impl Weld {
    /// For `n` facets (a closed mesh has about half as many vertices).
    fn new(n: usize) -> Weld {
        let mut index = FxHashMap::default();
        index.reserve(n / 2 + 3);
        Weld {
            points: Vec::with_capacity(n / 2 + 3),
            index,
            triangles: Vec::with_capacity(n),
        }
    }

    /// Facet `k`'s 50 bytes (normal, three corners, attribute).
    fn facet(&mut self, path: &Path, k: usize, facet: &[u8]) -> Result<(), Error> {
        let f = |at: usize| {
            f32::from_le_bytes([facet[at], facet[at + 1], facet[at + 2], facet[at + 3]])
        };
        let mut tri = [0u32; 3];
        for (j, t) in tri.iter_mut().enumerate() {
            let at = 12 + 12 * j; // after the facet normal
            let c = [f(at), f(at + 4), f(at + 8)];
            if let Some(bad) = c.iter().find(|x| !x.is_finite()) {
                return Err(Error::parse(
                    path,
                    None,
                    format!("facet {k} vertex {j}"),
                    format!("not finite: {bad}"),
                ));
            }
            let key = c.map(|x| if x == 0.0 { 0u32 } else { x.to_bits() });
            let next = self.points.len() as u32;
            let id = *self.index.entry(key).or_insert(next);
            if id == next {
                self.points
                    .push(Point3::new(c[0] as f64, c[1] as f64, c[2] as f64));
            }
            *t = id;
        }
        if tri[0] != tri[1] && tri[1] != tri[2] && tri[0] != tri[2] {
            self.triangles.push(tri);
        }
        Ok(())
    }

    fn finish(self) -> Model {
        Model {
            points: self.points,
            normals: None,
            triangles: Some(self.triangles),
            regions: None,
        }
    }
}

/// Parses an STL file (coordinates in file units).
pub(super) fn parse(path: &Path, bytes: &[u8]) -> Result<Model, Error> {
    if bytes.is_empty() {
        return Err(Error::format(path, "empty file"));
    }
    if let Some(model) = parse_binary(path, bytes) {
        return model;
    }
    let mut cursor = std::io::Cursor::new(bytes);
    let reader = stl_io::create_stl_reader(&mut cursor)
        .map_err(|e| Error::format(path, format!("not a readable STL file ({e})")))?;
    let mut points: Vec<Point3<f64>> = Vec::new();
    let mut index: HashMap<[u64; 3], u32> = HashMap::new();
    let mut triangles = Vec::new();
    for (k, facet) in reader.enumerate() {
        let facet = facet.map_err(|e| {
            if e.kind() == std::io::ErrorKind::UnexpectedEof {
                Error::format(path, format!("truncated STL file at facet {k} ({e})"))
            } else {
                Error::parse(path, None, format!("facet {k}"), e.to_string())
            }
        })?;
        let mut tri = [0u32; 3];
        for (j, v) in facet.vertices.iter().enumerate() {
            let c = [v[0] as f64, v[1] as f64, v[2] as f64];
            if let Some(bad) = c.iter().find(|x| !x.is_finite()) {
                return Err(Error::parse(
                    path,
                    None,
                    format!("facet {k} vertex {j}"),
                    format!("not finite: {bad}"),
                ));
            }
            // +0.0 and -0.0 are the same corner.
            let key = c.map(|x| if x == 0.0 { 0u64 } else { x.to_bits() });
            let next = points.len() as u32;
            let id = *index.entry(key).or_insert(next);
            if id == next {
                points.push(Point3::new(c[0], c[1], c[2]));
            }
            tri[j] = id;
        }
        if tri[0] != tri[1] && tri[1] != tri[2] && tri[0] != tri[2] {
            triangles.push(tri);
        }
    }
    if points.is_empty() {
        return Err(Error::format(path, "the STL file has no facets"));
    }
    Ok(Model {
        points,
        normals: None,
        triangles: Some(triangles),
        regions: None,
    })
}
