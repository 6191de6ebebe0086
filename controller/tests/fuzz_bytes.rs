//! Bad bytes never panic: every parser of the controller that reads outside input, fed random
//! and mutated bytes — servo frames, bone-monitor frames, ATI records, operator requests, plan TOML, hardware TOML.
//! A fixed number of cases per parser from a fixed seed, so CI runs the same cases every time
//! (the deep, coverage-guided runs are `controller/fuzz`, docs/fuzzing.md). Each case must
//! return (never panic), and every rejection of a file must name the file.

// Test code: a failed unwrap or expect is a failed test.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

// The helpers are registration's (one file for both crates' byte-fuzz tests).
#[path = "../../registration/tests/mutate/mod.rs"]
mod mutate;

use controller::operator::{OperatorResponse, command_code, command_from_code, parse_command};
use controller::plan::Plan;
use controller::serial::ati::{self, Matcher, Record};
use controller::serial::monitor_wire::{self, PoseMsg, status_bits};
use controller::serial::servo_wire::{self, Decoder, Message};
use controller::serial::{AtiConfig, MonitorConfig, ServoConfig};
use mutate::{Mutations, bytes, check, chunked, mutations};
use proptest::prelude::*;

/// Cases per parser.
const CASES: u32 = 256;

fn repo_file(path: &str) -> Vec<u8> {
    let p = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("..")
        .join(path);
    std::fs::read(&p).unwrap_or_else(|e| panic!("{}: {e}", p.display()))
}

/// Feeds `chunks` to a decoder, draining it after each; the frames decoded.
fn decode_all(mut d: Decoder, chunks: &[Vec<u8>]) -> Vec<Message> {
    let mut out = Vec::new();
    for c in chunks {
        let mut rest: &[u8] = c;
        while !rest.is_empty() {
            let n = d.push(rest);
            rest = &rest[n..];
            // Each call consumes at least a byte or asks for more: bounded by the buffer.
            for _ in 0..=2 * servo_wire::DECODER_CAPACITY {
                match d.next_frame() {
                    None => break,
                    Some(Ok(m)) => out.push(m),
                    Some(Err(_)) => {}
                }
            }
            assert!(n > 0 || rest.is_empty(), "the decoder took no byte");
        }
    }
    out
}

/// A well-formed frame of `kind` with `payload` (the length the type demands), sealed with
/// the protocol's CRC: what the mutations start from.
fn frame(kind: u8, seq: u16, payload: &[u8]) -> Vec<u8> {
    let mut f = Vec::new();
    f.extend_from_slice(&servo_wire::SYNC);
    f.extend_from_slice(&[servo_wire::VERSION, kind, payload.len() as u8]);
    f.extend_from_slice(&seq.to_le_bytes());
    f.extend_from_slice(payload);
    let crc = servo_wire::CRC32C.checksum(&f[2..]);
    f.extend_from_slice(&crc.to_le_bytes());
    f
}

fn state_frame(seq: u16, fill: u8) -> Vec<u8> {
    let mut p = vec![fill; servo_wire::STATE_PAYLOAD_LEN];
    p[0] = 1; // powered
    p[1] = 0;
    frame(servo_wire::TYPE_STATE, seq, &p)
}

#[test]
fn servo_decoder_survives_any_byte_stream() {
    check("servo_bytes", CASES, chunked(bytes(0..600)), |chunks| {
        decode_all(Decoder::for_states(), &chunks);
        decode_all(Decoder::for_setpoints(), &chunks);
    });
}

#[test]
fn servo_decoder_survives_mutated_frames() {
    let mut stream = Vec::new();
    for k in 0..4u16 {
        stream.extend(state_frame(k, (k as u8).wrapping_mul(37)));
    }
    let setpoints = frame(
        servo_wire::TYPE_SETPOINT,
        9,
        &[0u8; servo_wire::SETPOINT_PAYLOAD_LEN],
    );
    check(
        "servo_mutated",
        CASES,
        (mutations(stream.clone()), mutations(setpoints.clone())),
        |(a, b)| {
            decode_all(Decoder::for_states(), &[a.apply(&stream)]);
            decode_all(Decoder::for_setpoints(), &[b.apply(&setpoints)]);
        },
    );
}

/// Garbage never hides a good frame behind it: the decoder resynchronises.
#[test]
fn servo_decoder_finds_the_frame_after_any_garbage() {
    let good = state_frame(77, 0x11);
    check("servo_resync", CASES, bytes(0..300), |garbage| {
        let mut stream = garbage.clone();
        stream.extend_from_slice(&good);
        let frames = decode_all(Decoder::for_states(), &[stream]);
        assert!(
            frames
                .iter()
                .any(|m| matches!(m, Message::State(77, s) if s.status == 1)),
            "the frame after {} bytes of garbage was lost",
            garbage.len()
        );
    });
}

/// Feeds `bytes` in random-sized pieces to a bone-monitor decoder, draining it after each.
fn monitor_decode_all(
    mut d: monitor_wire::Decoder,
    chunks: &[Vec<u8>],
) -> Vec<monitor_wire::Message> {
    let mut out = Vec::new();
    for c in chunks {
        let mut rest: &[u8] = c;
        while !rest.is_empty() {
            let n = d.push(rest);
            rest = &rest[n..];
            for _ in 0..=2 * monitor_wire::DECODER_CAPACITY {
                match d.next_frame() {
                    None => break,
                    Some(Ok(m)) => out.push(m),
                    Some(Err(_)) => {}
                }
            }
            assert!(n > 0 || rest.is_empty(), "the decoder took no byte");
        }
    }
    out
}

#[test]
fn monitor_decoder_survives_any_byte_stream() {
    check("monitor_bytes", CASES, chunked(bytes(0..600)), |chunks| {
        monitor_decode_all(monitor_wire::Decoder::for_poses(), &chunks);
        monitor_decode_all(monitor_wire::Decoder::for_commands(), &chunks);
    });
}

/// Whatever is done to a stream of pose frames, the decoder yields only frames that were sent
/// (bit for bit the same message): a frame with a bad CRC never becomes a sample.
#[test]
fn monitor_decoder_yields_only_frames_that_were_sent() {
    let mut stream = Vec::new();
    let mut sent = Vec::new();
    for k in 0..6u16 {
        let msg = PoseMsg {
            bone: (k % 2) as u8,
            status: if k == 3 {
                status_bits::DEVICE_OK
            } else {
                status_bits::SEEN | status_bits::DEVICE_OK
            },
            fault: monitor_wire::MonitorFault::None,
            ack_seq: 7,
            latency_us: 2000 + k,
            device_time_us: 4000 * u32::from(k),
            device_from_reference: nalgebra::Isometry3::new(
                nalgebra::Vector3::new(0.1 * f64::from(k), -0.3, 1.1),
                nalgebra::Vector3::new(0.01, 0.2 * f64::from(k), -0.4),
            ),
        };
        let mut f = [0u8; monitor_wire::POSE_FRAME_LEN];
        monitor_wire::encode_pose(k, &msg, &mut f).unwrap();
        stream.extend_from_slice(&f);
    }
    sent.extend(monitor_decode_all(
        monitor_wire::Decoder::for_poses(),
        std::slice::from_ref(&stream),
    ));
    assert_eq!(sent.len(), 6);
    check("monitor_mutated", CASES, mutations(stream.clone()), |m| {
        let got = monitor_decode_all(monitor_wire::Decoder::for_poses(), &[m.apply(&stream)]);
        for g in &got {
            assert!(sent.contains(g), "a frame that was never sent: {g:?}");
        }
    });
}

#[test]
fn ati_records_and_prompts_survive_any_byte_stream() {
    check("ati_bytes", CASES, chunked(bytes(0..400)), |chunks| {
        let mut prompt = Matcher::new(ati::PROMPT);
        let mut echo = Matcher::new(ati::STREAM_ECHO);
        let mut rec = [0u8; ati::RECORD_LEN];
        let mut n = 0;
        for c in &chunks {
            for &b in c {
                prompt.feed(b);
                echo.feed(b);
                rec[n] = b;
                n += 1;
                if n == ati::RECORD_LEN {
                    n = 0;
                    let r = Record::parse(&rec);
                    assert_eq!(r.encode(), rec, "a record does not round-trip");
                }
            }
        }
    });
}

#[test]
fn operator_lines_and_codes_never_panic() {
    check(
        "operator",
        CASES,
        (bytes(0..64), any::<u8>(), any::<[u8; 32]>()),
        |(line, code, tail)| {
            let line = String::from_utf8_lossy(&line);
            if let Err(e) = parse_command(&line) {
                assert!(e.to_string().contains("unknown operator command"), "{e}");
            }
            match command_from_code(code) {
                Some(cmd) => assert_eq!(command_code(cmd), code),
                None => assert!(code == 0 || code > 15, "code {code} has no command"),
            }
            let mut text = [0u8; 95];
            text[..32].copy_from_slice(&tail);
            let _ = OperatorResponse { status: code, text }.text();
        },
    );
}

#[test]
fn plan_toml_rejections_name_the_file() {
    let seed = repo_file("data/plans/tibia.toml");
    // The plan names its model relative to its own folder.
    let source = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../data/plans/fuzzed.toml");
    check(
        "plan_toml",
        CASES,
        mutations(seed.clone()),
        |m: Mutations| {
            let text = String::from_utf8_lossy(&m.apply(&seed)).into_owned();
            if let Err(e) = Plan::from_toml(&text, &source) {
                assert!(e.to_string().contains("fuzzed.toml"), "{e}");
            }
        },
    );
}

#[test]
fn plan_toml_of_random_bytes_is_refused_with_the_file() {
    check("plan_random", CASES, bytes(0..300), |b| {
        let text = String::from_utf8_lossy(&b).into_owned();
        match Plan::from_toml(&text, "random.toml") {
            Err(e) => assert!(e.to_string().starts_with("random.toml"), "{e}"),
            Ok(_) => panic!("random bytes made a plan: {text:?}"),
        }
    });
}

/// The `--hardware` file: `[ft]` and `[robot]` as `tka-controller run` reads them.
#[derive(Debug, serde::Deserialize)]
#[serde(deny_unknown_fields)]
#[allow(dead_code)]
struct HardwareFile {
    ft: AtiConfig,
    #[serde(default)]
    robot: Option<ServoConfig>,
    #[serde(default)]
    bone_monitor: Option<MonitorConfig>,
}

#[test]
fn hardware_toml_never_panics() {
    let seed = repo_file("data/hardware/serial.toml");
    check(
        "hardware_toml",
        CASES,
        mutations(seed.clone()),
        |m: Mutations| {
            let text = String::from_utf8_lossy(&m.apply(&seed)).into_owned();
            if let Ok(hw) = toml::from_str::<HardwareFile>(&text) {
                if let Err(e) = hw.ft.validate() {
                    assert!(!e.to_string().is_empty());
                }
                if let Some(r) = hw.robot {
                    let _ = r.validate();
                }
                if let Some(m) = hw.bone_monitor {
                    let _ = m.validate();
                }
            }
        },
    );
}
