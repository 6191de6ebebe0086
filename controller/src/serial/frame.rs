//! The frame layout our binary serial protocols share (the joint-servo link and the bone
//! monitor, docs/serial.md): `SYNC SYNC | version | type | length | seq u16 LE | payload |
//! CRC-32C LE` over version … payload. Each protocol has its own sync bytes, version and frame
//! types ([`Format`]); this module seals frames, finds them in a byte stream
//! ([`FrameDecoder`]) and hands their payloads to the protocol's decoding ([`Decoder`]).
//! Allocation-free.

use super::servo_wire::CRC32C;

/// Bytes before the payload: sync (2), version, type, length, sequence (2).
pub const HEADER_LEN: usize = 7;
/// Bytes of the CRC after the payload.
pub const CRC_LEN: usize = 4;
/// Capacity of a decoder's buffer: several frames, so a burst read in one call fits.
pub const DECODER_CAPACITY: usize = 1024;

/// What tells one protocol's frames from another's.
#[derive(Debug, Clone, Copy)]
pub struct Format {
    /// The two sync bytes.
    pub sync: [u8; 2],
    /// The protocol version in every frame.
    pub version: u8,
    /// Payload length of each frame type this version knows (`None`: unknown type).
    pub payload_len: fn(u8) -> Option<usize>,
}

impl Format {
    /// Writes header and CRC around a payload already in `frame[HEADER_LEN..]`.
    pub fn seal(&self, frame: &mut [u8], kind: u8, seq: u16) {
        let len = frame.len() - HEADER_LEN - CRC_LEN;
        frame[0..2].copy_from_slice(&self.sync);
        frame[2] = self.version;
        frame[3] = kind;
        frame[4] = len as u8;
        frame[5..7].copy_from_slice(&seq.to_le_bytes());
        let crc = CRC32C.checksum(&frame[2..HEADER_LEN + len]);
        frame[HEADER_LEN + len..].copy_from_slice(&crc.to_le_bytes());
    }
}

/// Why a decoder dropped a frame it had found the sync of.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Reject {
    /// Version, type or length impossible (or a frame of the other direction).
    Header,
    /// CRC mismatch.
    Crc,
}

/// A frame found: its type, sequence number and payload.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Frame<'a> {
    /// The frame type.
    pub kind: u8,
    /// Its sequence number.
    pub seq: u16,
    /// Its payload (checked by the CRC, not yet decoded).
    pub payload: &'a [u8],
}

/// Finds frames of one type in a byte stream.
///
/// Feed it with [`space`](Self::space) + [`filled`](Self::filled) (or [`push`](Self::push)),
/// then call [`next_frame`](Self::next_frame) until it returns `None`. After a bad frame it
/// resumes the search one byte after that frame's sync, so a false sync in a payload or in
/// garbage never hides a real frame.
#[derive(Debug, Clone)]
pub struct FrameDecoder {
    buf: [u8; DECODER_CAPACITY],
    start: usize,
    end: usize,
    format: Format,
    expect: u8,
    skipped: u64,
}

impl FrameDecoder {
    /// A decoder of `format`'s frames of type `expect`.
    pub fn new(format: Format, expect: u8) -> Self {
        Self {
            buf: [0; DECODER_CAPACITY],
            start: 0,
            end: 0,
            format,
            expect,
            skipped: 0,
        }
    }

    /// Bytes skipped while hunting for sync, since creation.
    pub fn skipped(&self) -> u64 {
        self.skipped
    }

    /// Drops everything buffered.
    pub fn clear(&mut self) {
        self.start = 0;
        self.end = 0;
    }

    /// Free room to read into (after compaction). Never empty after `next_frame` returned
    /// `None`: it never leaves more than one frame's bytes behind.
    pub fn space(&mut self) -> &mut [u8] {
        if self.start > 0 {
            self.buf.copy_within(self.start..self.end, 0);
            self.end -= self.start;
            self.start = 0;
        }
        &mut self.buf[self.end..]
    }

    /// Marks `n` bytes of [`space`](Self::space) as received.
    pub fn filled(&mut self, n: usize) {
        self.end = (self.end + n).min(DECODER_CAPACITY);
    }

    /// Copies `bytes` in (for tests and peers that already hold the bytes); returns how many
    /// fit.
    pub fn push(&mut self, bytes: &[u8]) -> usize {
        let space = self.space();
        let n = bytes.len().min(space.len());
        space[..n].copy_from_slice(&bytes[..n]);
        self.filled(n);
        n
    }

    /// The next frame or fault in the buffered bytes; `None` when more bytes are needed.
    pub fn next_frame(&mut self) -> Option<Result<Frame<'_>, Reject>> {
        let sync = self.format.sync;
        let avail = &self.buf[self.start..self.end];
        let Some(at) = avail.windows(2).position(|w| w == sync) else {
            // Keep a trailing first sync byte: its partner may be in the next read.
            let keep = usize::from(avail.last() == Some(&sync[0]));
            self.skipped += (avail.len() - keep) as u64;
            self.start = self.end - keep;
            return None;
        };
        self.skipped += at as u64;
        self.start += at;
        let avail = &self.buf[self.start..self.end];
        if avail.len() < HEADER_LEN {
            return None;
        }
        let (ver, kind, len) = (avail[2], avail[3], usize::from(avail[4]));
        if ver != self.format.version
            || kind != self.expect
            || (self.format.payload_len)(kind) != Some(len)
        {
            self.start += 1;
            return Some(Err(Reject::Header));
        }
        let total = HEADER_LEN + len + CRC_LEN;
        if avail.len() < total {
            return None;
        }
        let frame = &avail[..total];
        if CRC32C.checksum(&frame[2..HEADER_LEN + len]) != u32_at(frame, HEADER_LEN + len) {
            self.start += 1;
            return Some(Err(Reject::Crc));
        }
        let seq = u16_at(frame, 5);
        let from = self.start + HEADER_LEN;
        self.start += total;
        Some(Ok(Frame {
            kind,
            seq,
            payload: &self.buf[from..from + len],
        }))
    }
}

/// Little-endian `u16` at `b[i..]`.
pub fn u16_at(b: &[u8], i: usize) -> u16 {
    u16::from_le_bytes([b[i], b[i + 1]])
}

/// Little-endian `u32` at `b[i..]`.
pub fn u32_at(b: &[u8], i: usize) -> u32 {
    u32::from_le_bytes([b[i], b[i + 1], b[i + 2], b[i + 3]])
}

/// Little-endian `i32` at `b[i..]`.
pub fn i32_at(b: &[u8], i: usize) -> i32 {
    i32::from_le_bytes([b[i], b[i + 1], b[i + 2], b[i + 3]])
}

/// Why a protocol's decoder dropped bytes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum DecodeFault {
    /// Sync found, but version, type or length impossible (or a frame of the other direction).
    Header,
    /// CRC mismatch.
    Crc,
    /// CRC good, a field out of range (the protocol's payload checks: an unknown drive state,
    /// a reserved bit set, a bone id or quaternion out of range, an unknown command).
    Content,
}

/// A protocol's decoder: [`FrameDecoder`] and the protocol's payload decoding (`decode`:
/// frame type, sequence number, payload → message, `None` for a field out of range). Each wire
/// names its instance (`servo_wire::Decoder`, `monitor_wire::Decoder`) and its constructors.
#[derive(Debug, Clone)]
pub struct Decoder<M> {
    frames: FrameDecoder,
    decode: fn(u8, u16, &[u8]) -> Option<M>,
}

impl<M> Decoder<M> {
    /// A decoder of `format`'s frames of type `expect`, their payloads decoded by `decode`.
    pub fn new(format: Format, expect: u8, decode: fn(u8, u16, &[u8]) -> Option<M>) -> Self {
        Self {
            frames: FrameDecoder::new(format, expect),
            decode,
        }
    }

    /// Bytes skipped while hunting for sync, since creation.
    pub fn skipped(&self) -> u64 {
        self.frames.skipped()
    }

    /// Drops everything buffered.
    pub fn clear(&mut self) {
        self.frames.clear();
    }

    /// Free room to read into ([`FrameDecoder::space`]).
    pub fn space(&mut self) -> &mut [u8] {
        self.frames.space()
    }

    /// Marks `n` bytes of [`space`](Self::space) as received.
    pub fn filled(&mut self, n: usize) {
        self.frames.filled(n);
    }

    /// Copies `bytes` in; returns how many fit.
    pub fn push(&mut self, bytes: &[u8]) -> usize {
        self.frames.push(bytes)
    }

    /// The next message or fault in the buffered bytes; `None` when more bytes are needed.
    pub fn next_frame(&mut self) -> Option<Result<M, DecodeFault>> {
        let decode = self.decode;
        Some(match self.frames.next_frame()? {
            Ok(f) => decode(f.kind, f.seq, f.payload).ok_or(DecodeFault::Content),
            Err(Reject::Header) => Err(DecodeFault::Header),
            Err(Reject::Crc) => Err(DecodeFault::Crc),
        })
    }
}
