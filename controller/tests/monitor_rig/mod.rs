//! The bone monitor's test rig: the emulated tracker (`controller::serial::monitor_peer`) on
//! a pseudo-terminal, the production driver on the other end, a pose sequence both sides know,
//! and a reader that plays the loop (wall clock, a few reads a cycle) until a condition holds.

#![allow(dead_code, clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use std::time::{Duration, Instant};

use controller::hw::{BoneMonitor, BoneReferenceSample};
use controller::rt::clock::monotonic_ns;
use controller::serial::monitor_peer::{MonitorPeer, MonitorPeerConfig, Tick};
use controller::serial::{MonitorConfig, SerialBoneMonitor, SerialError};
use nalgebra::{Isometry3, Translation3, Unit, UnitQuaternion, Vector3};

/// The reference's pose in the device frame at frame `seq` of bone `bone`: moving a few µm
/// and a few µrad per frame, so that a sample taken from the wrong frame shows.
pub fn device_pose(bone: u8, seq: u32) -> Isometry3<f64> {
    let k = f64::from(seq);
    let axis = Unit::new_normalize(Vector3::new(0.2, -0.3, 0.9));
    Isometry3::from_parts(
        Translation3::new(
            0.1 + 0.2 * f64::from(bone) + 3.3e-6 * k,
            -0.45,
            1.2 - 1.7e-6 * k,
        ),
        UnitQuaternion::from_axis_angle(&axis, 0.4 + 1e-5 * k),
    )
}

/// The pose source of the emulated tracker.
pub fn source(t: Tick) -> Option<Isometry3<f64>> {
    Some(device_pose(t.bone, t.seq))
}

/// How long any condition may take to come true (a loaded machine: generous).
pub const PATIENCE: Duration = Duration::from_secs(20);

/// A tracker and the driver connected to it (its defaults, a 60 ms timeout so that a loaded
/// machine does not trip it where no timeout is under test).
pub fn connect(
    peer_cfg: MonitorPeerConfig,
    edit: impl FnOnce(&mut MonitorConfig),
) -> (MonitorPeer, SerialBoneMonitor) {
    let (peer, host) = MonitorPeer::pair(peer_cfg, source).unwrap();
    let mut cfg = MonitorConfig::new("pty");
    cfg.timeout_ms = 60;
    cfg.max_latency_ms = 50;
    cfg.open_timeout_ms = 2000;
    edit(&mut cfg);
    let mon = SerialBoneMonitor::with_port(host, cfg).unwrap();
    (peer, mon)
}

/// What the reader saw.
#[derive(Debug, Default)]
pub struct Seen {
    pub samples: Vec<BoneReferenceSample>,
    pub errors: Vec<SerialError>,
}

/// Plays the loop (up to four reads per 1 ms cycle, on the wall clock) until `done` holds;
/// panics after [`PATIENCE`].
pub fn read_until(
    mon: &mut SerialBoneMonitor,
    mut done: impl FnMut(&Seen, &SerialBoneMonitor) -> bool,
) -> Seen {
    let mut seen = Seen::default();
    let t0 = Instant::now();
    while !done(&seen, mon) {
        assert!(
            t0.elapsed() < PATIENCE,
            "condition not met: {} samples, errors {:?}, {:?}",
            seen.samples.len(),
            seen.errors,
            mon.stats()
        );
        for _ in 0..4 {
            match mon.read(monotonic_ns()) {
                Ok(Some(s)) => seen.samples.push(s),
                Ok(None) => break,
                Err(e) => {
                    seen.errors.push(e);
                    break;
                }
            }
        }
        std::thread::sleep(Duration::from_millis(1));
    }
    seen
}

/// Asserts that `s` is the pose frame `s.seq` carried, mapped by `robot_from_device`, to
/// within the wire's resolution (0.5 µm per axis, 1e-8 rad).
pub fn assert_is_frame(s: &BoneReferenceSample, robot_from_device: &Isometry3<f64>) {
    let want = robot_from_device * device_pose(s.bone, s.seq);
    let dt = (s.robot_from_reference.translation.vector - want.translation.vector).norm();
    let da = s.robot_from_reference.rotation.angle_to(&want.rotation);
    assert!(
        dt <= 0.5e-6 * 3f64.sqrt() + 1e-12 && da < 1e-8,
        "sample {} of bone {}: {dt:e} m, {da:e} rad off the frame it came from",
        s.seq,
        s.bone
    );
}
