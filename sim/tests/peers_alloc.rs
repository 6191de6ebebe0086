//! The serial drivers allocate nothing per call: the counting global allocator (`alloc_count`)
//! counts every allocation made on the test's thread while it plays the loop — thousands of
//! `read`s of both links against the simulated devices, with corrupted frames, a shifted stream, a tare,
//! the safety gate's commands through `ServoLink::command`, and the error paths (timeouts,
//! hang-up). The devices' own threads allocate freely and are not counted.

// Test code: a failed unwrap or expect is a failed test.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use std::sync::{Mutex, MutexGuard, PoisonError};
use std::time::Duration;

use alloc_count::{CountingAllocator, counted};
use controller::hw::{ForceSensor, RobotBackend, Wrench};
use controller::rt::clock::monotonic_ns;
use controller::serial::{AtiConfig, AtiSensor, Calibration, SerialError, ServoConfig, ServoLink};
use nalgebra::Vector3;
use sim::peers::{
    AtiPeer, AtiPeerConfig, ConstantWrench, ServoPeer, ServoPeerConfig, puma560_servo,
};

mod peers_gate;

#[global_allocator]
static GLOBAL: CountingAllocator = CountingAllocator;

/// Counts the allocations `f` makes on this thread.
fn allocations_in<T>(f: impl FnOnce() -> T) -> (T, u64) {
    let (out, c) = counted(f);
    (out, c.allocating_calls())
}

/// One test at a time: the device threads keep wall-clock time and share two cores.
fn one_at_a_time() -> MutexGuard<'static, ()> {
    static LOCK: Mutex<()> = Mutex::new(());
    LOCK.lock().unwrap_or_else(PoisonError::into_inner)
}

const CYCLES: u32 = 2000;

fn pause() {
    std::thread::sleep(Duration::from_micros(100));
}

#[test]
fn the_counter_counts() {
    let (v, n) = allocations_in(|| vec![1u8; 16]);
    assert_eq!((v.len(), n), (16, 1));
}

#[test]
fn servo_link_reads_do_not_allocate() {
    let _one = one_at_a_time();
    let cfg = ServoPeerConfig {
        watchdog_ms: 1000,
        ..ServoPeerConfig::default()
    };
    let (peer, host) = ServoPeer::spawn(cfg, puma560_servo([0.0; 6])).unwrap();
    let mut link_cfg = ServoConfig::new(peer.path());
    link_cfg.state_timeout_ms = 1000;
    link_cfg.open_timeout_ms = 5000;
    link_cfg.crc_burst = 1000;
    let mut link = ServoLink::with_port(host, link_cfg).unwrap();

    let (errors, n) = allocations_in(|| {
        let mut errors = 0u32;
        for k in 0..CYCLES {
            if k % 500 == 250 {
                peer.corrupt_states(1);
            }
            if link.read(monotonic_ns()).is_err() {
                errors += 1;
            }
            pause();
        }
        errors
    });
    // Errors are not expected, but a starved machine may time a link out; the point is the
    // count, and error paths are counted as well.
    assert_eq!(
        n, 0,
        "{n} allocations in {CYCLES} servo reads ({errors} errors)"
    );
    let s = link.stats();
    assert!(
        s.states > 100 && s.crc_errors + s.header_errors >= 1,
        "{s:?}"
    );

    // The error paths allocate nothing either: a timeout on a hand-driven clock.
    peer.stall(true);
    std::thread::sleep(Duration::from_millis(10));
    let t = monotonic_ns();
    let _ = link.read(t);
    let (err, n) = allocations_in(|| link.read(t + 10_000_000_000).unwrap_err());
    assert!(matches!(err, SerialError::Timeout { .. }), "{err:?}");
    assert_eq!(n, 0);
    peer.unplug();
    let (err, n) = allocations_in(|| {
        let mut last = None;
        for _ in 0..1000 {
            if let Err(e @ SerialError::Disconnected { .. }) = link.read(monotonic_ns()) {
                last = Some(e);
                break;
            }
            pause();
        }
        last
    });
    assert!(err.is_some());
    assert_eq!(n, 0);
}

#[test]
fn gated_commands_do_not_allocate() {
    let _one = one_at_a_time();
    let cfg = ServoPeerConfig {
        watchdog_ms: 1000,
        ..ServoPeerConfig::default()
    };
    let (peer, host) = ServoPeer::spawn(cfg, puma560_servo(peers_gate::HOME)).unwrap();
    let mut link_cfg = ServoConfig::new(peer.path());
    link_cfg.state_timeout_ms = 1000;
    link_cfg.open_timeout_ms = 5000;
    let mut link = ServoLink::with_port(host, link_cfg).unwrap();
    let mut lp = peers_gate::Loop::new();
    // Only the link's calls are counted: the gate is another crate's claim.
    let mut total = 0;
    let mut errors = 0u32;
    let mut fb = loop {
        if let Ok(fb) = link.read(monotonic_ns()) {
            break fb;
        }
        pause();
    };
    for k in 0..CYCLES {
        let (r, n) = allocations_in(|| link.read(monotonic_ns()));
        total += n;
        match r {
            Ok(f) => fb = f,
            Err(_) => errors += 1,
        }
        let out = lp.cycle(&fb, if k == 0 { 0.0 } else { 5.0 });
        let (r, n) = allocations_in(|| link.command(monotonic_ns(), out.command));
        total += n;
        errors += u32::from(r.is_err());
        pause();
    }
    assert_eq!(
        total, 0,
        "{total} allocations in {CYCLES} gated cycles ({errors} errors)"
    );
    assert!(
        link.stats().setpoints >= u64::from(CYCLES),
        "{:?}",
        link.stats()
    );
    // The servo heard them (whether the gate let the arm move on a starved machine or not).
    let heard = peer.status().setpoints;
    assert!(heard > 100, "{heard} setpoints heard");
}

#[test]
fn ft_sensor_reads_restarts_and_tare_do_not_allocate() {
    let _one = one_at_a_time();
    let load = Wrench {
        force_n: Vector3::new(1.0, 2.0, -5.0),
        torque_nm: Vector3::new(0.05, 0.0, 0.1),
    };
    let (peer, host) =
        AtiPeer::spawn(AtiPeerConfig::new(100.0, 2000.0), ConstantWrench(load)).unwrap();
    let cal = Calibration {
        counts_per_n: 100.0,
        counts_per_nm: 2000.0,
        force_range_n: 130.0,
        torque_range_nm: 10.0,
    };
    let mut cfg = AtiConfig::new(peer.path(), cal);
    cfg.timeout_ms = 1000;
    // Realigning is the same restart as below; off, so one cannot swallow the glitch.
    cfg.realign_every_ms = 0;
    cfg.restart_timeout_ms = 3000;
    cfg.open_timeout_ms = 5000;
    let mut sensor = AtiSensor::with_port(host, cfg).unwrap();

    let (errors, n) = allocations_in(|| {
        let mut errors = 0u32;
        for k in 0..CYCLES {
            if k == 700 {
                peer.misalign(1);
            }
            if k == 1400 {
                sensor.tare().unwrap();
            }
            if sensor.read(monotonic_ns()).is_err() {
                errors += 1;
            }
            pause();
        }
        errors
    });
    assert_eq!(
        n, 0,
        "{n} allocations in {CYCLES} F/T reads ({errors} errors)"
    );
    let s = sensor.stats();
    assert!(s.records > 100 && s.restarts == 1 && s.tares == 1, "{s:?}");

    peer.stall(true);
    std::thread::sleep(Duration::from_millis(10));
    let t = monotonic_ns();
    let _ = sensor.read(t);
    let (err, n) = allocations_in(|| sensor.read(t + 10_000_000_000).unwrap_err());
    assert!(matches!(err, SerialError::Timeout { .. }), "{err:?}");
    assert_eq!(n, 0);
}
