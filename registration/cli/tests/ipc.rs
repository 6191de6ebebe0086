//! The publisher (`tka-register register --publish`, its own process) and the subscriber (this
//! process): history for a late subscriber, heartbeats, SIGKILL detection, SIGTERM shutdown.
//! Each test has its own iceoryx2 root and prefix and removes its files afterwards.

// Tests may unwrap: a failed unwrap is a failed test.
#![allow(clippy::unwrap_used, clippy::expect_used)]

mod common;

use registration::ipc::{self, Isolation, Liveness, LivenessMonitor, Subscriber};
use registration::wire::{Bone, DEFAULT_SERVICE};
use std::io::{BufRead, BufReader};
use std::process::{Child, Stdio};
use std::sync::mpsc;
use std::time::{Duration, Instant};

/// Kills the child and removes the namespace's files, whatever happens in the test.
struct Guard {
    child: Option<Child>,
    iso: Isolation,
}

impl Drop for Guard {
    fn drop(&mut self) {
        if let Some(c) = &mut self.child {
            let _ = c.kill();
            let _ = c.wait();
        }
        self.iso.cleanup();
    }
}

/// Starts a publishing `tka-register` and waits until it has published; returns the guard and
/// a channel with the rest of its stdout.
fn start_publisher(tag: &str, heartbeat_hz: &str) -> (Guard, mpsc::Receiver<String>) {
    let dir = common::scratch(tag);
    common::synthetic(&dir, "femur");
    let iso = Isolation::unique(tag);
    let mut cmd = common::bin();
    cmd.arg("register")
        .arg("--model")
        .arg(dir.join("femur.ply"))
        .arg("--data")
        .arg(dir.join("femur-data.csv"))
        .arg("--model-landmarks")
        .arg(dir.join("femur-model-landmarks.csv"))
        .arg("--data-landmarks")
        .arg(dir.join("femur-data-landmarks.csv"))
        .args(["--publish", "--heartbeat-hz", heartbeat_hz])
        .stdout(Stdio::piped())
        .stderr(Stdio::inherit());
    for (k, v) in iso.env_vars() {
        cmd.env(k, v);
    }
    let mut child = cmd.spawn().unwrap();
    let stdout = child.stdout.take().unwrap();
    let (tx, rx) = mpsc::channel();
    std::thread::spawn(move || {
        for line in BufReader::new(stdout).lines().map_while(Result::ok) {
            let _ = tx.send(line);
        }
    });
    let guard = Guard {
        child: Some(child),
        iso,
    };
    let deadline = Instant::now() + Duration::from_secs(60);
    loop {
        let line = rx
            .recv_timeout(deadline.saturating_duration_since(Instant::now()))
            .expect("the publisher never said it published");
        if line.contains("published:") {
            assert!(line.contains("tka/registration/femur"), "{line}");
            break;
        }
    }
    (guard, rx)
}

fn wait_for<T>(timeout: Duration, mut f: impl FnMut() -> Option<T>) -> Option<T> {
    let deadline = Instant::now() + timeout;
    while Instant::now() < deadline {
        if let Some(v) = f() {
            return Some(v);
        }
        std::thread::sleep(Duration::from_millis(5));
    }
    None
}

#[test]
fn late_subscriber_gets_the_history_and_a_killed_publisher_is_detected() {
    // Heartbeat every 2 s: a message within the first second can only be the history.
    let (mut guard, _rx) = start_publisher("late", "0.5");
    std::thread::sleep(Duration::from_millis(300));
    let config = ipc::config(Some(&guard.iso)).unwrap();
    let sub = Subscriber::new(&config, DEFAULT_SERVICE, Bone::Femur).unwrap();
    let first = wait_for(Duration::from_millis(1000), || sub.receive_latest())
        .expect("no history for the late subscriber");
    let valid = first.validate().expect("a valid registration");
    assert_eq!(valid.bone, Bone::Femur);
    assert_eq!(
        valid.publisher.pid,
        guard.child.as_ref().unwrap().id(),
        "the publishing process names itself"
    );
    assert_ne!(valid.publisher.id, 0);
    assert_eq!(valid.id, first.registration_id());
    assert_eq!(
        (first.sequence, first.heartbeat),
        (1, 1),
        "the first publish, from history"
    );
    // The pose is the generated robot_from_ct within 1°/1 mm.
    let truth = nalgebra::Isometry3::new(
        nalgebra::Vector3::new(0.55, -0.05, 0.25),
        nalgebra::Vector3::new(0.15, -0.1, 0.4),
    );
    let e = truth * valid.robot_from_ct.inverse();
    assert!(e.rotation.angle().to_degrees() < 1.0 && e.translation.vector.norm() < 0.002);
    assert!(valid.inliers > 150 && valid.rms_m < 0.5e-3);

    let monitor = LivenessMonitor::new(&config, DEFAULT_SERVICE, Bone::Femur).unwrap();
    assert_eq!(monitor.check().unwrap(), Liveness::Alive);

    // The next heartbeat: same sequence, next count, later stamp.
    let beat = wait_for(Duration::from_secs(4), || sub.receive_latest()).expect("no heartbeat");
    assert_eq!((beat.sequence, beat.heartbeat), (1, 2));
    assert!(beat.stamp_ns > first.stamp_ns);
    assert!(beat.validate().is_ok());

    // SIGKILL: no chance to clean up. The monitor sees the dead node and cleans it.
    let mut child = guard.child.take().unwrap();
    child.kill().unwrap();
    child.wait().unwrap();
    assert_eq!(
        monitor.publishers(),
        1,
        "a killed publisher still counts until cleanup"
    );
    let verdict = wait_for(Duration::from_secs(2), || {
        (monitor.check().unwrap() == Liveness::Dead).then_some(())
    });
    assert!(verdict.is_some(), "the killed publisher was not detected");
    assert_eq!(monitor.publishers(), 0, "cleaned up");
    assert_eq!(monitor.check().unwrap(), Liveness::NoPublisher);
    assert!(sub.receive_latest().is_none());
}

#[test]
fn sigterm_stops_the_publisher_cleanly() {
    let (mut guard, rx) = start_publisher("term", "50");
    let config = ipc::config(Some(&guard.iso)).unwrap();
    let sub = Subscriber::new(&config, DEFAULT_SERVICE, Bone::Femur).unwrap();
    let a = wait_for(Duration::from_secs(2), || sub.receive_latest()).unwrap();
    std::thread::sleep(Duration::from_millis(200));
    let b = wait_for(Duration::from_secs(2), || sub.receive_latest()).unwrap();
    assert!(
        b.heartbeat > a.heartbeat + 3,
        "50 Hz heartbeats: {} then {}",
        a.heartbeat,
        b.heartbeat
    );
    let mut child = guard.child.take().unwrap();
    // SAFETY: plain kill(2) on the pid of the child this test spawned and still owns.
    let rc = unsafe { libc::kill(child.id() as libc::pid_t, libc::SIGTERM) };
    assert_eq!(rc, 0);
    let status = child.wait().unwrap();
    assert!(status.success(), "{status:?}");
    let rest: Vec<String> = rx.iter().collect();
    assert!(
        rest.iter().any(|l| l.contains("stopped by SIGINT/SIGTERM")),
        "{rest:?}"
    );
    let monitor = LivenessMonitor::new(&config, DEFAULT_SERVICE, Bone::Femur).unwrap();
    assert_eq!(
        monitor.check().unwrap(),
        Liveness::NoPublisher,
        "the node removed itself"
    );
}
