//! What one control cycle pays for the serial links: the servo link's read + decode of one
//! state and encode + write of one setpoint, and the F/T sensor's read of one record, over a
//! pseudo-terminal (the system calls included), plus the pure codec costs.
//!
//! `cargo bench -p controller --bench serial`. Only the driver's work is timed: the far
//! end's writes and the wait for the kernel to deliver them happen outside the measurement.

// Bench code: a failed unwrap is a broken bench.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::hint::black_box;
use std::io::{Read, Write};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use controller::hw::{DriveState, ForceSensor, RobotBackend};
use controller::serial::ati::{self, Record};
use controller::serial::port::TxQueue;
use controller::serial::serialport::{SerialPort, TTYPort};
use controller::serial::servo_wire::{
    Decoder, FaultCode, Message, SETPOINT_FRAME_LEN, STATE_FRAME_LEN, SetpointMsg, StateMsg,
    encode_setpoint, encode_state, status_bits,
};
use controller::serial::{
    AtiConfig, AtiSensor, Calibration, Link, RawPort, ServoConfig, ServoLink,
};
use criterion::{Criterion, criterion_group, criterion_main};

fn setpoint(k: u32) -> SetpointMsg {
    let x = f64::from(k % 1000) * 1e-4;
    SetpointMsg {
        drive: DriveState::Follow,
        spindle: true,
        cycle: k,
        q_rad: [x, -x, 0.5, 0.0, 1.0, -1.0],
        qd_rad_s: [0.1, 0.0, -0.1, 0.0, 0.2, 0.0],
    }
}

fn state(seq: u16, ack: u16) -> [u8; STATE_FRAME_LEN] {
    let msg = StateMsg {
        status: status_bits::POWERED,
        drive: DriveState::Follow,
        fault: FaultCode::None,
        ack_seq: ack,
        rx_errors: 0,
        servo_time_us: u32::from(seq) * 1000,
        q_rad: [0.1, -0.1, 0.5, 0.0, 1.0, -1.0],
        qd_rad_s: [0.0; 6],
    };
    let mut f = [0u8; STATE_FRAME_LEN];
    encode_state(seq, &msg, &mut f).unwrap();
    f
}

/// Waits until `port` has `n` bytes to read (the kernel delivers pty writes asynchronously).
fn wait_for(port: &controller::serial::RawPort, n: u32) {
    while port.bytes_to_read().unwrap() < n {
        std::hint::spin_loop();
    }
}

fn codec(c: &mut Criterion) {
    let mut frame = [0u8; SETPOINT_FRAME_LEN];
    let mut k = 0u32;
    c.bench_function("servo_wire/encode_setpoint", |b| {
        b.iter(|| {
            k = k.wrapping_add(1);
            encode_setpoint(k as u16, black_box(&setpoint(k)), &mut frame).unwrap();
            black_box(&frame);
        })
    });
    let f = state(1, 1);
    let mut dec = Decoder::for_states();
    c.bench_function("servo_wire/decode_state", |b| {
        b.iter(|| {
            dec.push(black_box(&f));
            black_box(dec.next_frame())
        })
    });
    let rec = Record {
        status: 0,
        counts: [120, -250, 500, 200, -40, 100],
    }
    .encode();
    c.bench_function("ati/parse_record", |b| {
        b.iter(|| black_box(Record::parse(black_box(&rec))))
    });
}

/// A servo controller that answers the handshake, then hands its port back.
fn handshake_servo(mut device: TTYPort) -> JoinHandle<(TTYPort, u16)> {
    std::thread::spawn(move || {
        device.set_timeout(Duration::from_millis(1)).unwrap();
        let mut dec = Decoder::for_setpoints();
        let mut buf = [0u8; 512];
        let mut seq = 0u16;
        let mut last = Instant::now();
        // Answer until the driver stops asking (it has opened).
        while seq == 0 || last.elapsed() < Duration::from_millis(50) {
            let n = device.read(&mut buf).unwrap_or(0);
            dec.push(&buf[..n]);
            while let Some(Ok(Message::Setpoint(s, _))) = dec.next_frame() {
                seq += 1;
                last = Instant::now();
                device.write_all(&state(seq, s)).unwrap();
            }
        }
        while device.bytes_to_read().unwrap() > 0 {
            let _ = device.read(&mut buf);
        }
        (device, seq)
    })
}

fn servo_over_pty(c: &mut Criterion) {
    let (device, host) = TTYPort::pair().unwrap();
    let answering = handshake_servo(device);
    let mut link = ServoLink::with_port(host, ServoConfig::new("pty")).unwrap();
    let (mut device, mut seq) = answering.join().unwrap();
    let t0 = Instant::now();
    c.bench_function("servo_link/read_one_state_pty", |b| {
        b.iter_custom(|iters| {
            let mut spent = Duration::ZERO;
            for _ in 0..iters {
                seq = seq.wrapping_add(1);
                device.write_all(&state(seq, seq)).unwrap();
                wait_for(link.port(), STATE_FRAME_LEN as u32);
                let start = Instant::now();
                let fb = link.read(t0.elapsed().as_nanos() as u64).unwrap();
                spent += start.elapsed();
                black_box(fb);
            }
            spent
        })
    });

    // The body of `ServoLink::command` (which needs a `GatedCommand` from the safety gate):
    // encode, queue, non-blocking write.
    let (mut device, host) = TTYPort::pair().unwrap();
    device.set_timeout(Duration::from_millis(100)).unwrap();
    let mut port = RawPort::from_tty(Link::Servo, host).unwrap();
    let mut tx = TxQueue::<{ 2 * SETPOINT_FRAME_LEN }>::default();
    let mut frame = [0u8; SETPOINT_FRAME_LEN];
    let mut sink = [0u8; SETPOINT_FRAME_LEN];
    let mut k = 0u32;
    c.bench_function("servo_link/encode_write_setpoint_pty", |b| {
        b.iter_custom(|iters| {
            let mut spent = Duration::ZERO;
            for _ in 0..iters {
                k = k.wrapping_add(1);
                let start = Instant::now();
                encode_setpoint(k as u16, &setpoint(k), &mut frame).unwrap();
                tx.supersede(&frame);
                tx.flush(&mut port).unwrap();
                spent += start.elapsed();
                device.read_exact(&mut sink).unwrap();
            }
            spent
        })
    });
}

/// An ATI controller that answers the start-up (`CD B`, `QS`) and streams one record, then
/// hands its port back.
fn handshake_ati(mut device: TTYPort, rec: [u8; ati::RECORD_LEN]) -> JoinHandle<TTYPort> {
    std::thread::spawn(move || {
        device.set_timeout(Duration::from_millis(1)).unwrap();
        let mut line = Vec::new();
        let mut buf = [0u8; 64];
        loop {
            let n = device.read(&mut buf).unwrap_or(0);
            for &b in &buf[..n] {
                if b != b'\r' {
                    line.push(b);
                    continue;
                }
                device.write_all(&line).unwrap();
                device.write_all(b"\r\n").unwrap();
                if line == b"QS" {
                    device.write_all(&rec).unwrap();
                    return device;
                }
                device.write_all(b">").unwrap();
                line.clear();
            }
        }
    })
}

fn ft_over_pty(c: &mut Criterion) {
    let rec = Record {
        status: 0,
        counts: [120, -250, 500, 200, -40, 100],
    }
    .encode();
    let (device, host) = TTYPort::pair().unwrap();
    let answering = handshake_ati(device, rec);
    let cal = Calibration {
        counts_per_n: 100.0,
        counts_per_nm: 2000.0,
        force_range_n: 130.0,
        torque_range_nm: 10.0,
    };
    let mut cfg = AtiConfig::new("pty", cal);
    cfg.realign_every_ms = 0; // this far end answers the start-up only
    cfg.timeout_ms = 60_000; // criterion pauses between samples
    let mut sensor = AtiSensor::with_port(host, cfg).unwrap();
    let mut device = answering.join().unwrap();
    let t0 = Instant::now();
    c.bench_function("ft_sensor/read_one_record_pty", |b| {
        b.iter_custom(|iters| {
            let mut spent = Duration::ZERO;
            for _ in 0..iters {
                device.write_all(&rec).unwrap();
                wait_for(sensor.port(), ati::RECORD_LEN as u32);
                let start = Instant::now();
                let s = sensor.read(t0.elapsed().as_nanos() as u64).unwrap();
                spent += start.elapsed();
                assert!(s.is_some());
            }
            spent
        })
    });
}

criterion_group!(benches, codec, servo_over_pty, ft_over_pty);
criterion_main!(benches);
