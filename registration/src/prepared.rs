//! Prepared models (`tka-register prepare`): the model's surface — points, normals, triangles
//! and their hierarchy, the triangles around each vertex — computed once before surgery and
//! read back in a few milliseconds, so that what the user waits for in the operating room is
//! the registration, not the model's set-up (issue 14: reading `femur.stl` and building its
//! surface took 13–16 ms of CPU; docs/registration.md, Speed).
//!
//! A prepared file is **bound to its source**: it carries the SHA-256 of the model file it was
//! made from ([`crate::wire::model_identity`]), and a registration made with it publishes that
//! identity, so the controller's binding to the plan's model file holds whichever of the two
//! the registration read.
//!
//! Layout (little-endian): the magic `TKAPREP\0`, the format version (`u32`), the payload's
//! length (`u64`) and CRC-32 (ISO-HDLC, `u32`), then the payload ([`format`]: a `postcard`
//! record of the array lengths, then the arrays as raw numbers, each aligned to 64 bytes).
//! Reading maps the file and uses the arrays where they lie (no copy: [`crate::store`]). It
//! checks the magic, the version, the length, the checksum, the lengths against the length,
//! and every length and index of the surface: a damaged file is an error naming the file, and
//! so is a hand-made one that could make a query go out of bounds or loop, never a panic.
//!
//! **A mapped file must not change while it is in use.** `prepare` never writes a prepared
//! model in place: it writes a new file and renames it over the old one, so a reader's mapping
//! keeps the old file whole. Another program that wrote into the file would change what a
//! registration reads under it; [`Prepared::seal`] checks the checksum again after the
//! registration, so such a result is refused instead of used. One that truncated it would end
//! the reading process with `SIGBUS` (no result, nothing published).

use crate::Error;
use crate::store::Bytes;
use crate::surface::{Surface, SurfaceParts};
use crate::wire::ModelId;
use std::path::{Path, PathBuf};
use std::sync::Arc;

/// The file extension of prepared models.
pub const EXTENSION: &str = "tkam";
/// The first bytes of every prepared model.
pub const MAGIC: [u8; 8] = *b"TKAPREP\0";
/// The format version this build writes and reads (1: the payload in `postcard`, read whole;
/// 2: the arrays packed, read into vectors; 3: the arrays aligned, used in place, and the
/// triangles' bounding spheres stored).
pub const VERSION: u32 = 3;

const HEADER: usize = 8 + 4 + 8 + 4;
/// The payload's CRC-32/ISO-HDLC (`crc32fast`: carry-less multiplication where the CPU has it,
/// 0.2 ms on the 2.6 MB of a prepared femur where a slice-by-16 table took 1 ms; the checksum is
/// on the path the user waits for).
fn checksum(payload: &[u8]) -> u32 {
    crc32fast::hash(payload)
}

/// Where a prepared model came from.
#[derive(Debug, Clone, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct Source {
    /// The SHA-256 of the source model file's bytes (what a registration publishes).
    pub identity: [u8; 32],
    /// The source file's name (no directories), for the logs.
    pub file_name: String,
    /// Its size, bytes.
    pub bytes: u64,
}

impl Source {
    /// The source's identity as the wire message carries it.
    pub fn model_id(&self) -> ModelId {
        ModelId(self.identity)
    }
}

mod format;

/// A prepared model's contents, as [`format`] writes and reads them.
#[derive(Debug)]
struct Payload {
    source: Source,
    surface: SurfaceParts,
    regions: Option<Vec<u8>>,
}

/// A prepared model as read back.
#[derive(Debug)]
pub struct Prepared {
    /// The surface, ready for queries.
    pub surface: Surface,
    /// The model file it was made from.
    pub source: Source,
    /// Per-point region labels of the source (PLY `region`), when it had them.
    pub regions: Option<Vec<u8>>,
    /// What [`Prepared::seal`] checks again.
    seal: Seal,
}

/// A prepared model's bytes and the checksum they were read with: [`Seal::check`] tells
/// whether the file the surface's arrays lie in is still what was checked when it was read.
#[derive(Debug, Clone)]
pub struct Seal {
    path: PathBuf,
    bytes: Option<Arc<Bytes>>,
    crc: u32,
}

impl Seal {
    /// An error when the bytes a prepared model was read from no longer match the checksum they
    /// were accepted with (another program wrote into the mapped file since); always `Ok` for a
    /// model built in memory. ~0.2 ms for a prepared femur.
    pub fn check(&self) -> Result<(), Error> {
        match &self.bytes {
            Some(b) if checksum(&b.as_slice()[HEADER..]) != self.crc => Err(Error::Format {
                path: self.path.clone(),
                reason: "changed while it was in use (written in place by another program): \
                         the registration made from it is refused"
                    .into(),
            }),
            _ => Ok(()),
        }
    }
}

impl Prepared {
    /// The check of the model's bytes to run once the surface has been used (see [`Seal`]).
    pub fn seal(&self) -> Seal {
        self.seal.clone()
    }
}

/// Whether `path` names a prepared model (by its extension, case-insensitive).
pub fn is_prepared(path: &Path) -> bool {
    path.extension()
        .and_then(|e| e.to_str())
        .is_some_and(|e| e.eq_ignore_ascii_case(EXTENSION))
}

/// Reads the model file at `source_path`, builds its surface, and writes the prepared model to
/// `out` (atomically: a reader never sees half a file). Returns what was written.
pub fn prepare(source_path: &Path, out: &Path) -> Result<Prepared, Error> {
    let bytes = std::fs::read(source_path).map_err(|e| Error::io(source_path, e))?;
    let model = crate::io::read_model(source_path)?;
    let surface = Surface::new(&model)?;
    let source = Source {
        identity: ModelId::of_bytes(&bytes).0,
        file_name: source_path
            .file_name()
            .map_or_else(String::new, |n| n.to_string_lossy().into_owned()),
        bytes: bytes.len() as u64,
    };
    let payload = Payload {
        source,
        surface: surface.to_parts(),
        regions: model.regions,
    };
    let body = format::encode(&payload).map_err(|e| Error::Format {
        path: out.to_path_buf(),
        reason: format!("could not encode the prepared model: {e}"),
    })?;
    let mut file = Vec::with_capacity(HEADER + body.len());
    file.extend_from_slice(&MAGIC);
    file.extend_from_slice(&VERSION.to_le_bytes());
    file.extend_from_slice(&(body.len() as u64).to_le_bytes());
    file.extend_from_slice(&checksum(&body).to_le_bytes());
    file.extend_from_slice(&body);
    crate::io::write_atomic(out, &file).map_err(|e| Error::io(out, e))?;
    Ok(Prepared {
        surface,
        source: payload.source,
        regions: payload.regions,
        seal: Seal {
            path: out.to_path_buf(),
            bytes: None,
            crc: 0,
        },
    })
}

/// Reads a prepared model written by [`prepare`]: the file mapped read-only, its header and
/// checksum checked, and the surface's arrays used where they lie in it (see the module's
/// docs on files changed while in use). A file that cannot be mapped (a pipe, say) is read into
/// memory instead.
pub fn read_prepared(path: &Path) -> Result<Prepared, Error> {
    let file = std::fs::File::open(path).map_err(|e| Error::io(path, e))?;
    // SAFETY: the mapping is read-only and private, and nothing in this process writes to the
    // file. Another process could: what it wrote would show through the mapping. The checksum
    // is checked before any byte is used and again after the registration
    // (`Prepared::seal`), and `prepare` replaces files by renaming, never in place.
    let mapped = unsafe { memmap2::Mmap::map(&file) };
    let bytes = match mapped {
        Ok(m) => Bytes::Mapped(m),
        Err(_) => Bytes::copied(&std::fs::read(path).map_err(|e| Error::io(path, e))?),
    };
    parse(path, Arc::new(bytes))
}

/// What a checksum mismatch says.
const DAMAGED: &str = "checksum mismatch: the file is damaged";

/// [`read_prepared`] on bytes already read (`path` names them in errors).
pub fn parse_prepared(path: &Path, bytes: &[u8]) -> Result<Prepared, Error> {
    parse(path, Arc::new(Bytes::copied(bytes)))
}

fn parse(path: &Path, bytes: Arc<Bytes>) -> Result<Prepared, Error> {
    let (payload, crc) = decode_payload(&bytes).map_err(|reason| Error::Format {
        path: path.to_path_buf(),
        reason,
    })?;
    let seal = Seal {
        path: path.to_path_buf(),
        // A copy in memory cannot change under the surface.
        bytes: matches!(*bytes, Bytes::Mapped(_)).then_some(bytes),
        crc,
    };
    into_prepared(payload, seal).map_err(|reason| Error::Format {
        path: path.to_path_buf(),
        reason,
    })
}

/// The checksum a prepared model's header carries for `payload` (the bytes after the header):
/// for tools and tests that build or repair files.
pub fn payload_checksum(payload: &[u8]) -> u32 {
    checksum(payload)
}

/// Bytes before the payload: magic, version, payload length, checksum.
pub const HEADER_LEN: usize = HEADER;

/// The header's checks and the payload, decoded but not yet checked for consistency, with the
/// checksum it was accepted with.
fn decode_payload(bytes: &Arc<Bytes>) -> Result<(Payload, u32), String> {
    let file = bytes.as_slice();
    if file.len() < HEADER {
        return Err(NOT_PREPARED.into());
    }
    let (len, crc) = check_header(&file[..HEADER], (file.len() - HEADER) as u64)?;
    if checksum(&file[HEADER..]) != crc {
        return Err(DAMAGED.into());
    }
    Ok((format::decode(bytes, len)?, crc))
}

/// What a file that is no prepared model says.
const NOT_PREPARED: &str = "not a prepared model (run `tka-register prepare`)";

/// The payload's length and checksum from `header`, checked against the `available` bytes
/// after it.
fn check_header(header: &[u8], available: u64) -> Result<(u64, u32), String> {
    if header.len() < HEADER || header[..8] != MAGIC {
        return Err(NOT_PREPARED.into());
    }
    let word = |at: usize| {
        u32::from_le_bytes([header[at], header[at + 1], header[at + 2], header[at + 3]])
    };
    let version = word(8);
    if version != VERSION {
        return Err(format!(
            "prepared model format version {version}; this build reads version {VERSION} \
             (prepare the model again)"
        ));
    }
    let mut len = [0u8; 8];
    len.copy_from_slice(&header[12..20]);
    let len = u64::from_le_bytes(len);
    if available != len {
        return Err(format!(
            "truncated or extended: the header says {len} bytes of payload, the file has \
             {available}"
        ));
    }
    Ok((len, word(20)))
}

/// The prepared model of a decoded payload, every length and index checked.
fn into_prepared(payload: Payload, seal: Seal) -> Result<Prepared, String> {
    if payload
        .regions
        .as_ref()
        .is_some_and(|r| r.len() != payload.surface.points.len())
    {
        return Err("payload: the region labels do not match the points".into());
    }
    let surface = Surface::from_parts(payload.surface).map_err(|e| format!("payload: {e}"))?;
    Ok(Prepared {
        surface,
        source: payload.source,
        regions: payload.regions,
        seal,
    })
}

#[cfg(test)]
mod tests;
