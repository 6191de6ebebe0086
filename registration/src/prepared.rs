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
//! record of the array lengths, then the arrays as raw numbers, read straight into their
//! vectors). Reading checks the magic, the version, the length, the lengths against it, the
//! checksum, and then every index and number of the surface, so a damaged or hand-made file is
//! an error naming the file, never a panic or a wrong answer.

use crate::Error;
use crate::surface::{Surface, SurfaceParts};
use crate::wire::ModelId;
use std::io::Read;
use std::path::Path;

/// The file extension of prepared models.
pub const EXTENSION: &str = "tkam";
/// The first bytes of every prepared model.
pub const MAGIC: [u8; 8] = *b"TKAPREP\0";
/// The format version this build writes and reads (1: the payload in `postcard`, read whole).
pub const VERSION: u32 = 2;

const HEADER: usize = 8 + 4 + 8 + 4;
/// The payload's CRC-32/ISO-HDLC (`crc32fast`: carry-less multiplication where the CPU has it,
/// 0.2 ms on the 2 MB of a prepared femur where a slice-by-16 table took 1 ms; the checksum is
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
    })
}

/// Reads a prepared model written by [`prepare`]: the header, then each array of the payload
/// straight from the file into its vector, the checksum computed on the way (no copy of the
/// whole file in memory: on this VM its 2 MB of fresh pages cost ~2 ms; docs/registration.md,
/// *Speed*).
pub fn read_prepared(path: &Path) -> Result<Prepared, Error> {
    let format_error = |reason: String| Error::Format {
        path: path.to_path_buf(),
        reason,
    };
    let mut file = std::fs::File::open(path).map_err(|e| Error::io(path, e))?;
    let size = file.metadata().map_err(|e| Error::io(path, e))?.len();
    if size < HEADER as u64 {
        let bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
        return parse_prepared(path, &bytes);
    }
    let mut header = [0u8; HEADER];
    file.read_exact(&mut header)
        .map_err(|e| Error::io(path, e))?;
    let (len, crc) = check_header(&header, size - HEADER as u64).map_err(format_error)?;
    let mut reader = Checksummed {
        inner: std::io::BufReader::with_capacity(64 << 10, file),
        hasher: crc32fast::Hasher::new(),
    };
    let payload = format::decode(&mut reader, len);
    if payload.is_err() {
        // The rest through the checksum too, so that a damaged file says so whatever its
        // damage made the decoding stumble on.
        std::io::copy(&mut reader, &mut std::io::sink()).map_err(|e| Error::io(path, e))?;
    }
    if reader.hasher.finalize() != crc {
        return Err(format_error(DAMAGED.into()));
    }
    payload.and_then(into_prepared).map_err(format_error)
}

/// What a checksum mismatch says.
const DAMAGED: &str = "checksum mismatch: the file is damaged";

/// A reader that updates a CRC-32 with every byte it passes on.
struct Checksummed<R> {
    inner: R,
    hasher: crc32fast::Hasher,
}

impl<R: Read> Read for Checksummed<R> {
    fn read(&mut self, buf: &mut [u8]) -> std::io::Result<usize> {
        let n = self.inner.read(buf)?;
        self.hasher.update(&buf[..n]);
        Ok(n)
    }
}

/// [`read_prepared`] on bytes already read (`path` names them in errors).
pub fn parse_prepared(path: &Path, bytes: &[u8]) -> Result<Prepared, Error> {
    decode(bytes).map_err(|reason| Error::Format {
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

fn decode(bytes: &[u8]) -> Result<Prepared, String> {
    into_prepared(decode_payload(bytes)?)
}

/// The header's checks and the payload, decoded but not yet checked for consistency.
fn decode_payload(bytes: &[u8]) -> Result<Payload, String> {
    if bytes.len() < HEADER {
        return Err(NOT_PREPARED.into());
    }
    let (len, crc) = check_header(&bytes[..HEADER], (bytes.len() - HEADER) as u64)?;
    let mut body = &bytes[HEADER..];
    if checksum(body) != crc {
        return Err(DAMAGED.into());
    }
    format::decode(&mut body, len)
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

/// The prepared model of a decoded payload, every index and number checked.
fn into_prepared(payload: Payload) -> Result<Prepared, String> {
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
    })
}

#[cfg(test)]
mod tests;
