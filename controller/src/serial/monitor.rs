//! [`SerialBoneMonitor`]: the bone-motion monitor — a bone-reference tracker or linkage over
//! our binary protocol ([`monitor_wire`](super::monitor_wire)) — as a [`BoneMonitor`].
//!
//! The constructor opens the port and starts the stream, waiting until a pose acknowledges
//! its start command (both directions work). `read` drains the port into a fixed decoder,
//! queues the samples of fitted bones (oldest first, newest kept when the queue is full) and
//! hands them out one per call. A frame that is damaged (CRC, header, content) is dropped and
//! counted, the search resumes one byte after its sync; a burst of them in a row is
//! [`SerialError::CrcBurst`]. A reference the device did not see, a repeated measurement, a
//! latency beyond the limit: no sample, a counter — the gate's staleness check then stops the
//! arm (docs/bone-motion.md). A device that reports itself not OK is
//! [`SerialError::DeviceFault`]; no valid frame for `timeout_ms` is [`SerialError::Timeout`].

use heapless::Deque;
use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use serde::Deserialize;

use super::error::{DeviceFault, FrameFault, Link, OpenError, SerialError};
use super::monitor_wire::{
    self as wire, BONES, COMMAND_FRAME_LEN, CommandMsg, DecodeFault, Decoder, Message, PoseMsg,
    RATE_RANGE_HZ, status_bits,
};
use super::port::{RawPort, TxQueue};
use super::servo_wire::SeqTracker;
use super::{ms_to_ns, ns_to_ms};
use crate::hw::{BoneMonitor, BoneReferenceSample};

const LINK: Link = Link::BoneMonitor;
/// Read system calls per drain at most (64 × 1 KiB: far more than a tty buffers between two
/// cycles at the line's 1800 frames/s).
const MAX_READS: usize = 64;
/// Samples waiting for the loop. The loop takes up to four a cycle; two bones at 1 kHz give
/// two: sixteen cover a stall of several cycles.
pub const QUEUE_LEN: usize = 16;

/// Which bone a reference is fixed to, as the configuration names it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum MonitoredBone {
    /// Bone 0.
    Femur,
    /// Bone 1.
    Tibia,
}

impl MonitoredBone {
    /// The loop's index (0 femur, 1 tibia), as on the wire.
    pub fn index(self) -> u8 {
        match self {
            MonitoredBone::Femur => 0,
            MonitoredBone::Tibia => 1,
        }
    }
}

/// Where the device's frame lies in the robot's (its hand-eye or base calibration).
#[derive(Debug, Clone, Copy, PartialEq, Deserialize, Default)]
#[serde(deny_unknown_fields)]
pub struct DeviceMount {
    /// The device frame's origin in the robot frame, mm.
    #[serde(default)]
    pub translation_mm: [f64; 3],
    /// The device frame's orientation in the robot frame, a rotation vector (axis × angle), deg.
    #[serde(default)]
    pub rotation_vector_deg: [f64; 3],
}

impl DeviceMount {
    /// `robot_from_device`, SI.
    pub fn robot_from_device(&self) -> Isometry3<f64> {
        let [x, y, z] = self.translation_mm.map(|v| v * 1e-3);
        let r = Vector3::from(self.rotation_vector_deg.map(f64::to_radians));
        Isometry3::from_parts(
            Translation3::new(x, y, z),
            UnitQuaternion::from_scaled_axis(r),
        )
    }
}

/// Configuration of the bone-monitor link. `MonitorConfig::new` fills the defaults.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MonitorConfig {
    /// Serial device, e.g. `/dev/ttyUSB2`.
    /// May be left out of a configuration file and come from the command line.
    #[serde(default)]
    pub port: String,
    /// Baud rate. Default 921 600 (a 51-byte pose takes 0.55 ms; 2 bones at 250 Hz use 28 %
    /// of the line).
    #[serde(default = "default_baud")]
    pub baud: u32,
    /// The bones that carry a reference ([`BoneMonitor::fitted`]). Default both.
    #[serde(default = "default_bones")]
    pub bones: Vec<MonitoredBone>,
    /// Per-bone rate asked for in the start command, Hz, 100–1000. Default 250.
    #[serde(default = "default_rate_hz")]
    pub rate_hz: u16,
    /// Longest gap between valid frames with an advancing device clock, ms. Default 20 (five
    /// periods at 250 Hz). The gate's staleness limit acts first; this names the cause.
    #[serde(default = "default_timeout_ms")]
    pub timeout_ms: u32,
    /// A pose whose declared latency is longer than this is dropped (`MonitorStats::late`),
    /// ms. Default 10.
    #[serde(default = "default_max_latency_ms")]
    pub max_latency_ms: u32,
    /// Damaged frames in a row that make the link bad. Default 3.
    #[serde(default = "default_crc_burst")]
    pub crc_burst: u16,
    /// Longest the start-up (start command, its acknowledgement) may take, ms. Default 500.
    #[serde(default = "default_open_timeout_ms")]
    pub open_timeout_ms: u32,
    /// The device frame in the robot frame. Default identity (a device that reports in the
    /// robot's base frame).
    #[serde(default)]
    pub robot_from_device: DeviceMount,
}

fn default_baud() -> u32 {
    921_600
}
fn default_bones() -> Vec<MonitoredBone> {
    vec![MonitoredBone::Femur, MonitoredBone::Tibia]
}
fn default_rate_hz() -> u16 {
    250
}
fn default_timeout_ms() -> u32 {
    20
}
fn default_max_latency_ms() -> u32 {
    10
}
fn default_crc_burst() -> u16 {
    3
}
fn default_open_timeout_ms() -> u32 {
    500
}

impl MonitorConfig {
    /// The defaults for a monitor on `port`.
    pub fn new(port: impl Into<String>) -> Self {
        Self {
            port: port.into(),
            baud: default_baud(),
            bones: default_bones(),
            rate_hz: default_rate_hz(),
            timeout_ms: default_timeout_ms(),
            max_latency_ms: default_max_latency_ms(),
            crc_burst: default_crc_burst(),
            open_timeout_ms: default_open_timeout_ms(),
            robot_from_device: DeviceMount::default(),
        }
    }

    /// Checks every field (before a port is opened); the error names the field.
    pub fn validate(&self) -> Result<(), OpenError> {
        let bad = |field, why| {
            Err(OpenError::Config {
                link: LINK,
                field,
                why,
            })
        };
        let nonzero = [
            ("baud", self.baud),
            ("timeout_ms", self.timeout_ms),
            ("max_latency_ms", self.max_latency_ms),
            ("crc_burst", u32::from(self.crc_burst)),
            ("open_timeout_ms", self.open_timeout_ms),
        ];
        for (field, v) in nonzero {
            if v == 0 {
                return bad(field, "must be greater than zero");
            }
        }
        if self.bones.is_empty() {
            return bad("bones", "must name at least one bone (femur, tibia)");
        }
        if !RATE_RANGE_HZ.contains(&self.rate_hz) {
            return bad("rate_hz", "must be within 100–1000 Hz");
        }
        // Every bone's frame every period must fit on the line (10 bits a byte, 8N1).
        let need = u64::from(self.rate_hz) * self.mask().count_ones() as u64 * 10 * 51;
        if need > u64::from(self.baud) {
            return bad(
                "baud",
                "too slow for rate_hz × bones pose frames of 51 bytes",
            );
        }
        let m = &self.robot_from_device;
        if !m
            .translation_mm
            .iter()
            .chain(&m.rotation_vector_deg)
            .all(|v| v.is_finite())
        {
            return bad("robot_from_device", "must be finite numbers");
        }
        Ok(())
    }

    /// The start command's bone mask.
    fn mask(&self) -> u8 {
        self.bones.iter().fold(0, |m, b| m | 1 << b.index())
    }
}

/// Counters of the link since it opened.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct MonitorStats {
    /// Samples queued for the loop.
    pub samples: u64,
    /// Valid poses whose reference the device did not see (marker array hidden, linkage not
    /// read): no sample.
    pub not_seen: u64,
    /// Valid poses whose device clock had not advanced for their bone (a frozen device): no
    /// sample, and no news for the timeout.
    pub repeated: u64,
    /// Valid poses whose declared latency exceeded `max_latency_ms`: no sample.
    pub late: u64,
    /// Valid poses of a bone the configuration does not fit: no sample.
    pub unfitted: u64,
    /// Poses from a device reporting itself not OK.
    pub device_faults: u64,
    /// Frames dropped for a CRC mismatch.
    pub crc_errors: u64,
    /// Frames dropped for an impossible header.
    pub header_errors: u64,
    /// Frames dropped for a field out of range.
    pub content_errors: u64,
    /// Frames missing (sequence gaps).
    pub lost: u64,
    /// Frames dropped as duplicates or out of order.
    pub stale: u64,
    /// Queued samples the loop had not taken when newer ones pushed them out.
    pub overflowed: u64,
    /// Bytes skipped while hunting for sync.
    pub skipped_bytes: u64,
    /// The newest command the device acknowledged.
    pub ack_seq: u16,
}

/// The bone-motion monitor on a serial line, as the loop's [`BoneMonitor`].
#[derive(Debug)]
pub struct SerialBoneMonitor {
    port: RawPort,
    cfg: MonitorConfig,
    fitted: [bool; BONES as usize],
    robot_from_device: Isometry3<f64>,
    decoder: Decoder,
    tx: TxQueue<{ 2 * COMMAND_FRAME_LEN }>,
    tx_seq: u16,
    rx_seq: SeqTracker,
    /// The last accepted wire sequence and its 32-bit extension.
    ext_seq: Option<(u16, u32)>,
    queue: Deque<BoneReferenceSample, QUEUE_LEN>,
    last_device_time: [Option<u32>; BONES as usize],
    last_rx_ns: Option<u64>,
    bad_in_row: u16,
    stats: MonitorStats,
}

impl SerialBoneMonitor {
    /// Opens `cfg.port` and starts the stream: sends the start command (again every 20 ms)
    /// until a pose acknowledges one of them. Blocks up to `cfg.open_timeout_ms`: call it
    /// before the loop.
    pub fn open(cfg: MonitorConfig) -> Result<Self, OpenError> {
        cfg.validate()?;
        let port = RawPort::open(LINK, &cfg.port, cfg.baud)?;
        Self::start(port, cfg)
    }

    /// As [`open`](Self::open), on a port opened elsewhere (`cfg.port` is then only a name).
    pub fn with_port(tty: serialport::TTYPort, cfg: MonitorConfig) -> Result<Self, OpenError> {
        cfg.validate()?;
        let port = RawPort::from_tty(LINK, tty)?;
        Self::start(port, cfg)
    }

    fn start(port: RawPort, cfg: MonitorConfig) -> Result<Self, OpenError> {
        let mut fitted = [false; BONES as usize];
        for b in &cfg.bones {
            fitted[usize::from(b.index())] = true;
        }
        let mut s = Self {
            port,
            fitted,
            robot_from_device: cfg.robot_from_device.robot_from_device(),
            decoder: Decoder::for_poses(),
            tx: TxQueue::default(),
            // From the clock, so that an acknowledgement left from an earlier session is
            // unlikely to be one of this start-up's numbers.
            tx_seq: std::time::SystemTime::now()
                .duration_since(std::time::UNIX_EPOCH)
                .map(|d| (d.subsec_nanos() >> 8) as u16)
                .unwrap_or(0),
            rx_seq: SeqTracker::default(),
            ext_seq: None,
            queue: Deque::new(),
            last_device_time: [None; BONES as usize],
            last_rx_ns: None,
            bad_in_row: 0,
            stats: MonitorStats::default(),
            cfg,
        };
        let clock = std::time::Instant::now();
        let now = || clock.elapsed().as_nanos() as u64;
        let fail = |s: &Self, source| OpenError::Link {
            port: s.port.name().to_owned(),
            source,
        };
        let start = CommandMsg::start(s.cfg.mask(), s.cfg.rate_hz);
        let first = s.tx_seq.wrapping_add(1);
        let mut sent_at: Option<u64> = None;
        let mut last_fault = None;
        // Poses that carried no fault, and their count when the last fault came.
        let good = |s: &Self| s.stats.samples + s.stats.not_seen + s.stats.late + s.stats.unfitted;
        let mut good_at_fault = 0;
        while now() < ms_to_ns(s.cfg.open_timeout_ms) {
            if sent_at.is_none_or(|t| now() - t >= 20_000_000) {
                s.send(&start).map_err(|e| fail(&s, e))?;
                sent_at = Some(now());
            }
            std::thread::sleep(std::time::Duration::from_millis(1));
            match s.drain(now()) {
                Ok(()) => {}
                Err(e @ SerialError::DeviceFault { .. }) => {
                    last_fault = Some(e);
                    good_at_fault = good(&s);
                }
                // Damage while the device starts up is no verdict yet.
                Err(SerialError::CrcBurst { .. }) => {}
                Err(e) => return Err(fail(&s, e)),
            }
            let ack = s.stats.ack_seq;
            let ours = ack.wrapping_sub(first) <= s.tx_seq.wrapping_sub(first);
            // A pose without a fault since the last one, acknowledging one of our commands.
            if ours && good(&s) > good_at_fault {
                // The loop's clock starts anew: the first `read` anchors the timeout, and
                // start-up's samples are old news.
                s.queue.clear();
                s.last_rx_ns = None;
                return Ok(s);
            }
        }
        match last_fault {
            Some(e) => Err(fail(&s, e)),
            None => Err(OpenError::NoAnswer {
                link: LINK,
                port: s.port.name().to_owned(),
                what: "the start command",
                timeout_ms: s.cfg.open_timeout_ms,
            }),
        }
    }

    /// Counters since the link opened.
    pub fn stats(&self) -> MonitorStats {
        let mut s = self.stats;
        s.lost = self.rx_seq.lost;
        s.stale = self.rx_seq.stale;
        s.skipped_bytes = self.decoder.skipped();
        s
    }

    /// The configuration in use.
    pub fn config(&self) -> &MonitorConfig {
        &self.cfg
    }

    /// The port (its name, and the bytes waiting in it).
    pub fn port(&self) -> &RawPort {
        &self.port
    }

    fn send(&mut self, msg: &CommandMsg) -> Result<(), SerialError> {
        self.tx_seq = self.tx_seq.wrapping_add(1);
        let mut frame = [0u8; COMMAND_FRAME_LEN];
        wire::encode_command(self.tx_seq, msg, &mut frame);
        if !self.tx.supersede(&frame) {
            return Err(SerialError::StalledWrite {
                link: LINK,
                pending: self.tx.pending() as u16,
                calls: 1,
            });
        }
        self.tx.flush(&mut self.port).map(|_| ())
    }

    /// Reads what the port holds and decodes it into the queue.
    fn drain(&mut self, now_ns: u64) -> Result<(), SerialError> {
        self.tx.flush(&mut self.port)?;
        for _ in 0..MAX_READS {
            let space = self.decoder.space();
            let room = space.len();
            let n = self.port.read(space)?;
            self.decoder.filled(n);
            self.decode(now_ns)?;
            if n < room {
                break;
            }
        }
        Ok(())
    }

    fn decode(&mut self, now_ns: u64) -> Result<(), SerialError> {
        while let Some(r) = self.decoder.next_frame() {
            let fault = match r {
                Ok(Message::Pose(seq, msg)) => {
                    if self.rx_seq.accept(seq) {
                        self.bad_in_row = 0;
                        self.take(now_ns, seq, &msg)?;
                    }
                    continue;
                }
                // The pose decoder only yields poses.
                Ok(Message::Command(..)) | Err(DecodeFault::Content) => FrameFault::Content,
                Err(DecodeFault::Crc) => FrameFault::Crc,
                Err(DecodeFault::Header) => FrameFault::Header,
            };
            match fault {
                FrameFault::Crc => self.stats.crc_errors += 1,
                FrameFault::Header => self.stats.header_errors += 1,
                FrameFault::Content
                | FrameFault::Status(_)
                | FrameFault::Range(_)
                | FrameFault::Jump(_) => self.stats.content_errors += 1,
            }
            self.bad_in_row = self.bad_in_row.saturating_add(1);
            if self.bad_in_row >= self.cfg.crc_burst {
                let count = core::mem::take(&mut self.bad_in_row);
                return Err(SerialError::CrcBurst {
                    link: LINK,
                    count,
                    last: fault,
                });
            }
        }
        Ok(())
    }

    /// An accepted pose: a sample for the queue, or a counter.
    fn take(&mut self, now_ns: u64, seq: u16, msg: &PoseMsg) -> Result<(), SerialError> {
        let ext = match self.ext_seq {
            Some((last, ext)) => ext.wrapping_add(u32::from(seq.wrapping_sub(last))),
            None => u32::from(seq),
        };
        self.ext_seq = Some((seq, ext));
        self.stats.ack_seq = msg.ack_seq;
        let bone = usize::from(msg.bone);
        let last = &mut self.last_device_time[bone];
        if *last == Some(msg.device_time_us) {
            self.stats.repeated += 1;
            return Ok(());
        }
        *last = Some(msg.device_time_us);
        self.last_rx_ns = Some(now_ns);
        if !msg.has(status_bits::DEVICE_OK) {
            self.stats.device_faults += 1;
            return Err(SerialError::DeviceFault {
                link: LINK,
                fault: DeviceFault::BoneMonitor(msg.fault),
            });
        }
        if !self.fitted[bone] {
            self.stats.unfitted += 1;
        } else if !msg.has(status_bits::SEEN) {
            self.stats.not_seen += 1;
        } else if u32::from(msg.latency_us) > self.cfg.max_latency_ms.saturating_mul(1000) {
            self.stats.late += 1;
        } else {
            let sample = BoneReferenceSample {
                bone: msg.bone,
                robot_from_reference: self.robot_from_device * msg.device_from_reference,
                stamp_ns: now_ns.saturating_sub(u64::from(msg.latency_us) * 1000),
                seq: ext,
            };
            if self.queue.is_full() {
                self.queue.pop_front();
                self.stats.overflowed += 1;
            }
            let _ = self.queue.push_back(sample);
            self.stats.samples += 1;
        }
        Ok(())
    }
}

impl BoneMonitor for SerialBoneMonitor {
    type Error = SerialError;

    /// The bones the configuration names.
    fn fitted(&self, bone: u8) -> bool {
        self.fitted.get(usize::from(bone)).copied().unwrap_or(false)
    }

    /// The oldest queued sample; when none is queued, drains the port first. Its `stamp_ns`
    /// is this call's `now_ns` less the device's declared latency, `seq` the frame's sequence
    /// extended to 32 bits. Fails on a burst of damaged frames, a device fault, a silent link
    /// (`timeout_ms`) or a hang-up; samples decoded before the failure stay queued.
    fn read(&mut self, now_ns: u64) -> Result<Option<BoneReferenceSample>, SerialError> {
        if self.queue.is_empty() {
            self.drain(now_ns)?;
        }
        if let Some(s) = self.queue.pop_front() {
            return Ok(Some(s));
        }
        let silent = now_ns.saturating_sub(*self.last_rx_ns.get_or_insert(now_ns));
        if silent > ms_to_ns(self.cfg.timeout_ms) {
            return Err(SerialError::Timeout {
                link: LINK,
                silent_ms: ns_to_ms(silent),
                limit_ms: self.cfg.timeout_ms,
            });
        }
        Ok(None)
    }
}

/// An optional monitor (`tka-controller run` without `--bone-monitor-port`): watches no bone
/// when `None`.
impl BoneMonitor for Option<SerialBoneMonitor> {
    type Error = SerialError;

    fn fitted(&self, bone: u8) -> bool {
        self.as_ref().is_some_and(|m| m.fitted(bone))
    }

    fn read(&mut self, now_ns: u64) -> Result<Option<BoneReferenceSample>, SerialError> {
        match self {
            Some(m) => m.read(now_ns),
            None => Ok(None),
        }
    }
}

impl Drop for SerialBoneMonitor {
    /// Asks the device to stop streaming (one non-blocking write; a device that misses it
    /// streams on, which is harmless).
    fn drop(&mut self) {
        self.tx.clear();
        let _ = self.send(&CommandMsg::stop());
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn configuration_reads_from_toml_with_defaults_and_names_bad_fields() {
        let cfg: MonitorConfig = toml::from_str(
            "bones = [\"tibia\"]\nrate_hz = 500\n\
             robot_from_device = { translation_mm = [1000, 0, 0], rotation_vector_deg = [0, 0, 90] }",
        )
        .unwrap();
        cfg.validate().unwrap();
        assert_eq!(cfg.mask(), 0b10);
        assert_eq!((cfg.baud, cfg.timeout_ms, cfg.crc_burst), (921_600, 20, 3));
        let m = cfg.robot_from_device.robot_from_device();
        let p = m * nalgebra::Point3::new(0.1, 0.0, 0.0);
        assert!(
            (p - nalgebra::Point3::new(1.0, 0.1, 0.0)).norm() < 1e-12,
            "{p}"
        );
        assert!(toml::from_str::<MonitorConfig>("bones = [\"patella\"]").is_err());
        assert!(toml::from_str::<MonitorConfig>("rate = 250").is_err());
        let check = |edit: fn(&mut MonitorConfig)| {
            let mut c = MonitorConfig::new("/dev/ttyUSB2");
            edit(&mut c);
            c.validate().unwrap_err().to_string()
        };
        assert_eq!(
            check(|c| c.rate_hz = 50),
            "bone monitor link: configuration field `rate_hz`: must be within 100–1000 Hz"
        );
        assert!(check(|c| c.bones.clear()).contains("`bones`"));
        assert!(check(|c| c.baud = 115_200).contains("`baud`"));
        assert!(check(|c| c.timeout_ms = 0).contains("`timeout_ms`"));
        assert!(
            check(|c| c.robot_from_device.translation_mm[1] = f64::NAN)
                .contains("`robot_from_device`")
        );
    }
}
