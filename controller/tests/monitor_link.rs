//! The bone monitor's serial driver against the emulated tracker over a pseudo-terminal: poses
//! round-trip within the wire's resolution with none lost, damaged frames and garbage lose only
//! themselves, a reference out of sight or a frozen device gives no sample, device faults,
//! silence and a pulled cable are reported, and the start-up needs the device to acknowledge.
//! Waits are for conditions, never fixed durations (docs/serial.md, "Tests and figures").

// Test code: a failed unwrap or expect is a failed test.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

mod monitor_rig;

use std::collections::BTreeSet;

use controller::hw::BoneMonitor;
use controller::serial::monitor::{DeviceMount, MonitoredBone};
use controller::serial::monitor_peer::{MonitorPeer, MonitorPeerConfig};
use controller::serial::monitor_wire::MonitorFault;
use controller::serial::{
    DeviceFault, Link, MonitorConfig, OpenError, SerialBoneMonitor, SerialError,
};
use monitor_rig::{assert_is_frame, connect, read_until, source};
use nalgebra::Isometry3;

#[test]
fn poses_round_trip_within_the_wire_resolution_and_none_is_lost() {
    let mount = DeviceMount {
        translation_mm: [1200.0, -300.0, 150.0],
        rotation_vector_deg: [0.0, 10.0, 90.0],
    };
    let (peer, mut mon) = connect(MonitorPeerConfig::default(), |c| {
        c.robot_from_device = mount
    });
    // The start command asked for what the configuration says.
    let st = peer.status();
    assert!(
        st.streaming && st.bones == 0b11 && st.rate_hz == 250,
        "{st:?}"
    );
    assert!(mon.fitted(0) && mon.fitted(1) && !mon.fitted(2));
    let seen = read_until(&mut mon, |s, _| s.samples.len() >= 400);
    assert!(seen.errors.is_empty(), "{:?}", seen.errors);
    let robot_from_device = mount.robot_from_device();
    // Every frame the device got onto the line arrives, in order. (On a loaded machine the
    // test's reader may be descheduled until the pseudo-terminal is full; the frames the line
    // then refused never reached the driver, and the device says which.)
    let unsent: BTreeSet<u32> = peer.status().unsent.into_iter().collect();
    let mut gaps = 0u64;
    for (a, b) in seen.samples.iter().zip(&seen.samples[1..]) {
        let missing: Vec<u32> = (a.seq + 1..b.seq).collect();
        assert!(
            b.seq > a.seq && missing.iter().all(|s| unsent.contains(s)),
            "consecutive frames, oldest first: {} then {} (the line refused {unsent:?})",
            a.seq,
            b.seq
        );
        gaps += missing.len() as u64;
        if missing.is_empty() {
            assert_ne!(a.bone, b.bone, "one frame per bone per period");
        }
        assert!(b.stamp_ns >= a.stamp_ns);
    }
    for s in &seen.samples {
        assert_is_frame(s, &robot_from_device);
    }
    let stats = mon.stats();
    assert_eq!(stats.lost, gaps, "{stats:?}");
    // A frame the line refused in part arrives damaged: only those.
    assert!(
        stats.crc_errors + stats.header_errors <= unsent.len() as u64 && stats.overflowed == 0,
        "{stats:?}"
    );
    // The stamp is the read's time less the declared 3 ms latency.
    let before = controller::rt::clock::monotonic_ns();
    let next = read_until(&mut mon, |s, _| !s.samples.is_empty()).samples[0];
    let after = controller::rt::clock::monotonic_ns();
    assert!(next.stamp_ns + 3_000_000 >= before && next.stamp_ns + 3_000_000 <= after);
}

#[test]
fn only_the_fitted_bones_are_streamed_and_sampled() {
    let (peer, mut mon) = connect(MonitorPeerConfig::default(), |c| {
        c.bones = vec![MonitoredBone::Tibia];
        c.rate_hz = 500;
    });
    let st = peer.status();
    assert_eq!((st.bones, st.rate_hz), (0b10, 500));
    assert!(!mon.fitted(0) && mon.fitted(1));
    let seen = read_until(&mut mon, |s, _| s.samples.len() >= 50);
    assert!(seen.samples.iter().all(|s| s.bone == 1));
    // A device left streaming by an earlier session, deaf to us: its poses acknowledge none
    // of our start commands, so the start-up fails rather than trust a one-way line.
    let (peer, host) = MonitorPeer::pair(
        MonitorPeerConfig {
            streaming_at_start: Some((0b11, 250)),
            ..MonitorPeerConfig::default()
        },
        source,
    )
    .unwrap();
    peer.deaf(true);
    let mut cfg = MonitorConfig::new("pty");
    cfg.bones = vec![MonitoredBone::Femur];
    cfg.open_timeout_ms = 100;
    let err = SerialBoneMonitor::with_port(host, cfg).unwrap_err();
    assert!(
        matches!(
            err,
            OpenError::NoAnswer {
                what: "the start command",
                ..
            }
        ),
        "{err:?}"
    );
    assert!(err.to_string().contains("/dev/pts/"), "{err}");
}

#[test]
fn garbage_and_damaged_frames_lose_only_themselves() {
    let (peer, mut mon) = connect(MonitorPeerConfig::default(), |_| {});
    let mut all = read_until(&mut mon, |s, _| s.samples.len() >= 20).samples;
    // A false sync and a plausible header in the garbage: the decoder must not lose the real
    // frame that follows inside the false one's length.
    peer.garbage(&[
        0x00, 0xC3, 0x3C, 0x01, 0x81, 0x28, 0x07, 0x00, 0xC3, 0x11, 0xFF,
    ]);
    let more = |all: &mut Vec<_>, mon: &mut SerialBoneMonitor, n: usize| {
        let seen = read_until(mon, |s, _| s.samples.len() >= n);
        assert!(seen.errors.is_empty(), "{:?}", seen.errors);
        all.extend(seen.samples);
    };
    more(&mut all, &mut mon, 10);
    peer.corrupt(2);
    more(&mut all, &mut mon, 10);
    peer.drop_bytes(5);
    more(&mut all, &mut mon, 10);
    peer.drop_bytes(30);
    more(&mut all, &mut mon, 10);
    let damaged: BTreeSet<u32> = peer.status().damaged.into_iter().collect();
    assert_eq!(damaged.len(), 4, "{damaged:?}");
    let got: BTreeSet<u32> = all.iter().map(|s| s.seq).collect();
    let (first, last) = (all[0].seq, all[all.len() - 1].seq);
    for seq in first..=last {
        assert!(
            got.contains(&seq) != damaged.contains(&seq),
            "frame {seq}: received {}, damaged {}",
            got.contains(&seq),
            damaged.contains(&seq)
        );
    }
    for s in &all {
        assert_is_frame(s, &Isometry3::identity());
    }
    let st = mon.stats();
    assert!(st.crc_errors >= 3 && st.skipped_bytes > 0, "{st:?}");
    assert_eq!(st.lost, 4, "{st:?}");
    // Three in a row are a burst: reported, and the stream goes on.
    peer.corrupt(3);
    let seen = read_until(&mut mon, |s, _| !s.errors.is_empty());
    assert!(
        matches!(
            seen.errors[0],
            SerialError::CrcBurst {
                link: Link::BoneMonitor,
                count: 3,
                ..
            }
        ),
        "{:?}",
        seen.errors
    );
    let after = peer.status().last_seq.unwrap();
    let seen = read_until(&mut mon, |s, _| s.samples.iter().any(|x| x.seq > after));
    assert!(seen.errors.is_empty(), "{:?}", seen.errors);
}

/// A small deterministic generator (xorshift64*), so every run sends the same garbage.
fn bytes(state: &mut u64, n: usize) -> Vec<u8> {
    (0..n)
        .map(|_| {
            *state ^= *state >> 12;
            *state ^= *state << 25;
            *state ^= *state >> 27;
            (state.wrapping_mul(0x2545_F491_4F6C_DD1D) >> 56) as u8
        })
        .collect()
}

#[test]
fn random_garbage_between_frames_never_yields_a_false_sample() {
    let (peer, mut mon) = connect(MonitorPeerConfig::default(), |c| c.crc_burst = 1000);
    let mut state = 0x9E37_79B9_7F4A_7C15u64;
    let mut all = Vec::new();
    for round in 0..60 {
        let n = 1 + (round * 37) % 300;
        let mut g = bytes(&mut state, n);
        if round % 3 == 0 {
            // Now and then a real header start in it.
            g.splice(n / 2..n / 2, [0xC3, 0x3C, 0x01, 0x81, 0x28]);
        }
        peer.garbage(&g);
        let seen = read_until(&mut mon, |s, _| s.samples.len() >= 2);
        all.extend(seen.samples);
    }
    for s in &all {
        assert_is_frame(s, &Isometry3::identity());
    }
    let st = mon.stats();
    assert!(st.skipped_bytes > 3000, "{st:?}");
    // Garbage damages no frame, and a false header's length swallows none behind it.
    assert_eq!(st.lost, 0, "{st:?}");
    assert!(st.crc_errors + st.header_errors >= 20, "{st:?}");
}

#[test]
fn an_unseen_reference_gives_no_sample_and_no_error() {
    let (peer, mut mon) = connect(MonitorPeerConfig::default(), |_| {});
    read_until(&mut mon, |s, _| s.samples.len() >= 10);
    peer.marker_lost(true);
    let hidden_from = peer.status().last_seq.unwrap();
    let before = mon.stats().not_seen;
    let seen = read_until(&mut mon, |_, m| m.stats().not_seen >= before + 50);
    assert!(seen.errors.is_empty(), "{:?}", seen.errors);
    assert!(
        seen.samples.iter().all(|s| s.seq <= hidden_from),
        "a sample from a frame without the reference"
    );
    peer.marker_lost(false);
    let seen = read_until(&mut mon, |s, _| s.samples.len() >= 10);
    assert!(seen.errors.is_empty(), "{:?}", seen.errors);
}

#[test]
fn a_frozen_device_gives_no_sample_and_times_out() {
    let (peer, mut mon) = connect(MonitorPeerConfig::default(), |c| c.timeout_ms = 20);
    read_until(&mut mon, |s, _| s.samples.len() >= 10);
    peer.freeze(true);
    let seen = read_until(&mut mon, |s, _| !s.errors.is_empty());
    // The first frame formed after the call: the one in flight at the call is still fresh.
    let frozen_from = peer.status().first_frozen_seq.unwrap();
    assert!(
        matches!(
            seen.errors[0],
            SerialError::Timeout {
                link: Link::BoneMonitor,
                limit_ms: 20,
                ..
            }
        ),
        "{:?}",
        seen.errors
    );
    assert!(mon.stats().repeated > 0);
    assert!(seen.samples.iter().all(|s| s.seq < frozen_from));
    peer.freeze(false);
    read_until(&mut mon, |s, _| s.samples.len() >= 4);
}

#[test]
fn device_faults_silence_and_a_pulled_cable_are_reported() {
    let (mut peer, mut mon) = connect(MonitorPeerConfig::default(), |c| c.timeout_ms = 20);
    read_until(&mut mon, |s, _| s.samples.len() >= 4);
    peer.fault(Some(MonitorFault::AtStop));
    let seen = read_until(&mut mon, |s, _| !s.errors.is_empty());
    let e = seen.errors[0];
    assert_eq!(
        e,
        SerialError::DeviceFault {
            link: Link::BoneMonitor,
            fault: DeviceFault::BoneMonitor(MonitorFault::AtStop)
        }
    );
    assert_eq!(
        e.to_string(),
        "bone monitor link: device fault: bone monitor: linkage joint at its mechanical stop"
    );
    peer.fault(None);
    read_until(&mut mon, |s, _| s.samples.len() >= 4);
    peer.stall(true);
    let seen = read_until(&mut mon, |s, _| !s.errors.is_empty());
    assert!(
        matches!(seen.errors[0], SerialError::Timeout { .. }),
        "{:?}",
        seen.errors
    );
    peer.stall(false);
    read_until(&mut mon, |s, _| s.samples.len() >= 4);
    peer.unplug();
    let seen = read_until(&mut mon, |s, _| !s.errors.is_empty());
    assert_eq!(
        seen.errors[0],
        SerialError::Disconnected {
            link: Link::BoneMonitor
        }
    );
}

#[test]
fn start_up_fails_on_a_silent_or_faulted_device_naming_it() {
    let (_peer, host) = MonitorPeer::pair(MonitorPeerConfig::default(), source).unwrap();
    _peer.deaf(true);
    let mut cfg = MonitorConfig::new("pty");
    cfg.open_timeout_ms = 60;
    let err = SerialBoneMonitor::with_port(host, cfg.clone()).unwrap_err();
    assert!(matches!(err, OpenError::NoAnswer { .. }), "{err:?}");
    let (peer, host) = MonitorPeer::pair(MonitorPeerConfig::default(), source).unwrap();
    peer.fault(Some(MonitorFault::Sensor));
    let err = SerialBoneMonitor::with_port(host, cfg)
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("/dev/pts/") && err.contains("sensor fault"),
        "{err}"
    );
}
