//! The no-allocation claims are tests: `Subscriber::receive_latest` (while its publisher stays
//! the same) and `RegistrationMsg::validate` (the controller's loop validates every message)
//! and one ICP iteration allocate nothing once warmed up; a new publisher costs the subscriber
//! allocations once.
//! The counting global allocator (`alloc_count`) counts the allocations made by the current
//! thread only.

// Tests may unwrap: a failed unwrap is a failed test.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use alloc_count::{CountingAllocator, counted};
use nalgebra::{Isometry3, Vector3};
use registration::icp::{IcpOptions, step};
use registration::io::Model;
use registration::ipc::{self, Isolation, Publisher, Subscriber};
use registration::surface::Surface;
use registration::wire::{Bone, RegistrationSummary};

#[global_allocator]
static GLOBAL: CountingAllocator = CountingAllocator;

/// Allocations made by this thread while `f` runs.
fn allocations<T>(f: impl FnOnce() -> T) -> (u64, T) {
    let (out, c) = counted(f);
    (c.allocating_calls(), out)
}

#[test]
fn the_counter_counts() {
    let (n, v) = allocations(|| Vec::<u8>::with_capacity(8));
    assert_eq!(n, 1);
    drop(v);
}

#[test]
fn receiving_and_validating_do_not_allocate() {
    let iso = Isolation::unique("alloc");
    let config = ipc::config(Some(&iso)).unwrap();
    {
        let mut publisher = Publisher::new(&config, "tka/registration", Bone::Femur).unwrap();
        let sub = Subscriber::new(&config, "tka/registration", Bone::Femur).unwrap();
        let summary = RegistrationSummary {
            bone: Bone::Femur,
            model: registration::wire::ModelId::of_bytes(b"femur"),
            robot_from_ct: Isometry3::new(Vector3::new(0.6, 0.0, 0.2), Vector3::new(0.0, 0.2, 0.1)),
            rms_m: 1e-4,
            weakest_constraint: 0.05,
            predicted_tre_m: 2e-4,
            inliers: 190,
            outliers: 10,
            valid: true,
        };
        publisher.publish(&summary).unwrap();
        // Warm up: first receive and an empty poll.
        assert!(sub.receive_latest().is_some());
        assert!(sub.receive_latest().is_none());
        for _ in 0..20 {
            publisher.heartbeat().unwrap();
            let (n, msg) = allocations(|| sub.receive_latest());
            assert_eq!(n, 0, "receive_latest with a message allocated");
            let msg = msg.unwrap();
            let (n, valid) = allocations(|| msg.validate());
            assert_eq!(n, 0, "validate allocated");
            assert!(valid.is_ok());
            let (n, none) = allocations(|| sub.receive_latest());
            assert_eq!(n, 0, "an empty poll allocated");
            assert!(none.is_none());
        }
    }
    iso.cleanup();
}

#[test]
fn an_icp_iteration_does_not_allocate() {
    // The bundled tibia mesh (STL: triangles): the library's own test needs no generator.
    let model = registration::io::read_model(
        &std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../data/bones/tibia.stl"),
    )
    .unwrap();
    let lattice = Model {
        triangles: None,
        normals: None,
        ..model.clone()
    };
    let data: Vec<_> = model.points.iter().step_by(53).copied().collect();
    let t = Isometry3::new(Vector3::new(0.001, 0.0, 0.0), Vector3::new(0.0, 0.01, 0.0));
    for (surface, matching) in [
        (
            Surface::new(&lattice).unwrap(),
            registration::surface::Matching::Vertices,
        ),
        (
            Surface::new(&model).unwrap(),
            registration::surface::Matching::Triangles,
        ),
    ] {
        for metric in [
            registration::icp::Metric::PointToPoint,
            registration::icp::Metric::PointToPlane,
        ] {
            let opts = IcpOptions {
                metric,
                matching,
                ..IcpOptions::default()
            };
            let _ = step(&surface, &data, &t, &opts);
            let (n, (rms, next)) = allocations(|| step(&surface, &data, &t, &opts));
            assert_eq!(n, 0, "{metric:?} {matching:?} allocated {n} times");
            assert!(rms > 0.0 && next.is_some());
        }
    }
}

/// Why the controller's loop owns no subscriber (`controller::app::ipc` relays the messages
/// from its supervisor thread): the first receive after a *new* publisher appeared on the
/// service — a restarted `tka-register` — connects to it, and that allocates. Receiving from
/// the publisher afterwards does not. (If iceoryx2 ever connects without allocating, this test
/// fails and the relay may go.)
#[test]
fn a_new_publisher_costs_the_subscriber_allocations_once() {
    let iso = Isolation::unique("alloc-newpub");
    let config = ipc::config(Some(&iso)).unwrap();
    {
        let summary = RegistrationSummary {
            bone: Bone::Femur,
            model: registration::wire::ModelId::of_bytes(b"femur"),
            robot_from_ct: Isometry3::new(Vector3::new(0.6, 0.0, 0.2), Vector3::new(0.0, 0.2, 0.1)),
            rms_m: 1e-4,
            weakest_constraint: 0.05,
            predicted_tre_m: 2e-4,
            inliers: 190,
            outliers: 10,
            valid: true,
        };
        let sub = Subscriber::new(&config, "tka/registration", Bone::Femur).unwrap();
        {
            let mut first = Publisher::new(&config, "tka/registration", Bone::Femur).unwrap();
            first.publish(&summary).unwrap();
            assert!(sub.receive_latest().is_some());
            first.heartbeat().unwrap();
            assert_eq!(allocations(|| sub.receive_latest()).0, 0);
        }
        assert_eq!(
            allocations(|| sub.receive_latest()).0,
            0,
            "the publisher left"
        );
        let mut second = Publisher::new(&config, "tka/registration", Bone::Femur).unwrap();
        second.publish(&summary).unwrap();
        let (n, msg) = allocations(|| sub.receive_latest());
        assert!(n > 0, "connecting to the new publisher allocated nothing");
        assert_eq!(msg.unwrap().publisher_id, second.identity().id);
        second.heartbeat().unwrap();
        let (n, msg) = allocations(|| sub.receive_latest());
        assert_eq!(n, 0, "once connected: no allocation");
        assert!(msg.is_some());
    }
    iso.cleanup();
}
