//! The bone monitor's `read` allocates and frees nothing: the test thread plays the loop
//! against the emulated tracker and counts (`controller::rt::alloc`, this thread only) every
//! allocation and free inside its reads — good poses, garbage, damaged frames and a CRC burst,
//! an unseen reference, a frozen device and its timeout, a device fault, the hang-up. The
//! tracker's thread and the fault injection between reads are not counted.

// Test code: a failed unwrap or expect is a failed test.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

mod monitor_rig;

use std::time::{Duration, Instant};

use controller::hw::BoneMonitor;
use controller::rt::alloc::{CountingAllocator, count_this_thread, counts};
use controller::rt::clock::monotonic_ns;
use controller::serial::monitor_peer::MonitorPeerConfig;
use controller::serial::monitor_wire::MonitorFault;
use controller::serial::{SerialBoneMonitor, SerialError};
use monitor_rig::{PATIENCE, connect};

#[global_allocator]
static ALLOC: CountingAllocator = CountingAllocator;

/// One loop cycle's reads (up to four), counted; the codes of the errors met.
fn cycle(mon: &mut SerialBoneMonitor, samples: &mut u64, errors: &mut [Option<SerialError>; 4]) {
    count_this_thread(true);
    for _ in 0..4 {
        match mon.read(monotonic_ns()) {
            Ok(Some(_)) => *samples += 1,
            Ok(None) => break,
            Err(e) => {
                let slot = match e {
                    SerialError::CrcBurst { .. } => 0,
                    SerialError::Timeout { .. } => 1,
                    SerialError::DeviceFault { .. } => 2,
                    _ => 3,
                };
                errors[slot] = Some(e);
                break;
            }
        }
    }
    count_this_thread(false);
}

#[test]
fn reads_allocate_nothing_on_any_path() {
    let (mut peer, mut mon) = connect(MonitorPeerConfig::default(), |c| c.timeout_ms = 20);
    let before = counts();
    let (mut samples, mut errors) = (0u64, [None; 4]);
    let t0 = Instant::now();
    let mut k = 0u32;
    // Each phase lasts until its effect is seen (or a second), then the next fault comes.
    let mut phase = 0;
    let mut phase_start = 0u32;
    while phase < 7 {
        assert!(t0.elapsed() < PATIENCE, "phase {phase}: {:?}", mon.stats());
        cycle(&mut mon, &mut samples, &mut errors);
        std::thread::sleep(Duration::from_millis(1));
        k += 1;
        let st = mon.stats();
        let done = k - phase_start > 200
            && match phase {
                0 => samples > 100,
                1 => st.crc_errors > 0 && st.skipped_bytes > 0,
                2 => errors[0].is_some(),
                3 => st.not_seen > 20,
                4 => errors[1].is_some() && st.repeated > 0,
                5 => errors[2].is_some(),
                _ => true,
            };
        if !done {
            continue;
        }
        // The next phase's fault, outside the counted reads.
        phase += 1;
        phase_start = k;
        match phase {
            1 => {
                peer.garbage(&[0xC3, 0x3C, 0x01, 0x81, 0x28, 0x00, 0x17, 0x42]);
                peer.corrupt(1);
            }
            2 => peer.corrupt(3),
            3 => peer.marker_lost(true),
            4 => {
                peer.marker_lost(false);
                peer.freeze(true);
            }
            5 => {
                peer.freeze(false);
                peer.fault(Some(MonitorFault::Calibration));
            }
            6 => {
                peer.fault(None);
                peer.unplug();
            }
            _ => {}
        }
    }
    // The hang-up, read until seen.
    while errors[3].is_none() {
        assert!(t0.elapsed() < PATIENCE);
        cycle(&mut mon, &mut samples, &mut errors);
    }
    let used = counts().since(&before);
    assert!(
        matches!(errors[3], Some(SerialError::Disconnected { .. })),
        "{errors:?}"
    );
    assert!(used.is_zero(), "reads allocated or freed: {used:?}");
    assert!(samples > 100, "{samples} samples");
}
