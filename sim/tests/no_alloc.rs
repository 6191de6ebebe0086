//! The simulated world's per-step path (servo step, burr sweep through bone with its height
//! maps, force sensor sample, arm backend read) allocates nothing: the counting global allocator
//! (`alloc_count`, this thread) proves it. Also: a seeded run is reproducible.
#![allow(clippy::unwrap_used)] // a test or bench: a failed unwrap is a failed run

use alloc_count::{CountingAllocator, count_this_thread, thread_counts};
use controller::hw::{ForceSensor, RobotBackend};
use nalgebra::{Isometry3, Point2, Point3, Translation3, UnitQuaternion, Vector3};
use safety::types::ToolKinematics;
use safety::{DriveState, JOINTS, Joints};
use sim::arm::{ServoModel, ServoParams, SimArm, SimArmParams};
use sim::cutting::{
    BoneParams, Bounds, CutPlane, Cutter, ForceParams, SharedWorld, VoxelBone, World,
};
use sim::ft::{FtParams, SimForceSensor};

#[global_allocator]
static GLOBAL: CountingAllocator = CountingAllocator;

/// This thread's allocations so far (while it counts).
fn allocations() -> u64 {
    thread_counts().allocating_calls()
}

/// q[0..3] are the burr's x, y, z in the robot frame.
#[derive(Debug, Clone, Copy)]
struct Gantry;
impl ToolKinematics for Gantry {
    fn robot_from_tool(&self, q: &Joints) -> Isometry3<f64> {
        Isometry3::from_parts(
            Translation3::new(q[0], q[1], q[2]),
            UnitQuaternion::identity(),
        )
    }
}

const ROBOT_FROM_CT: [f64; 3] = [0.5, 0.0, 0.1];

fn world() -> SharedWorld {
    let half = Vector3::new(20e-3, 15e-3, 10e-3);
    let sdf = move |p: &Point3<f64>| {
        let q = p.coords.abs() - half;
        q.map(|v| v.max(0.0)).norm() + q.max().min(0.0)
    };
    let bounds = Bounds {
        min_ct: Point3::from(-half),
        max_ct: Point3::from(half),
    };
    let plane = CutPlane::new(
        "top",
        Point3::new(0.0, 0.0, 6e-3),
        Vector3::z(),
        Vector3::x(),
        vec![
            Point2::new(-25e-3, -20e-3),
            Point2::new(25e-3, -20e-3),
            Point2::new(0.0, 20e-3),
        ],
    )
    .unwrap();
    let [x, y, z] = ROBOT_FROM_CT;
    let bone = VoxelBone::from_sdf(
        "block",
        sdf,
        &bounds,
        vec![plane],
        Isometry3::translation(x, y, z),
        &BoneParams::default(),
    )
    .unwrap();
    let mut w = World::new(3e-3, ForceParams::default());
    w.add_bone(bone);
    w.into_shared()
}

/// Setpoint of a zig-zag through the block's top 4 mm, robot frame.
fn setpoint(t_s: f64) -> (Joints, Joints) {
    let [x, y, z] = ROBOT_FROM_CT;
    let v = 0.03;
    let phase = (t_s * v / 40e-3).fract();
    let dir = if ((t_s * v / 40e-3) as u64).is_multiple_of(2) {
        1.0
    } else {
        -1.0
    };
    let u = if dir > 0.0 {
        -20e-3 + 40e-3 * phase
    } else {
        20e-3 - 40e-3 * phase
    };
    let w = -12e-3 + (t_s * 0.5e-3).min(24e-3);
    let mut q = [0.0; JOINTS];
    q[..3].copy_from_slice(&[x + u, y + w, z + 9e-3]);
    let mut qd = [0.0; JOINTS];
    qd[0] = dir * v;
    (q, qd)
}

/// Runs `steps` control steps; returns a fingerprint of everything observable.
fn run(steps: u64, seed: u64, count_from: u64) -> (Vec<f64>, u64) {
    let world = world();
    let params = ServoParams {
        encoder_noise_counts: 0.5,
        hard_stop_min_rad: [-10.0; JOINTS],
        hard_stop_max_rad: [10.0; JOINTS],
        ..ServoParams::puma560()
    };
    let (q0, _) = setpoint(0.0);
    let mut servo = ServoModel::new(params, q0, Some(seed));
    let mut sensor = SimForceSensor::new(
        FtParams {
            seed,
            ..FtParams::default()
        },
        world.clone(),
    );
    let mut trace = Vec::with_capacity(steps as usize * 4);
    let mut allocs = 0;
    world
        .borrow_mut()
        .move_tool(0, &Gantry.robot_from_tool(&q0));
    sensor.tare().unwrap(); // nothing cut yet: weight and bias only
    for n in 1..=steps {
        let before = allocations();
        let t_ns = n * 1_000_000;
        let (q, qd) = setpoint(t_ns as f64 * 1e-9);
        let meas = servo.step(&q, &qd, DriveState::Follow, 1e-3);
        world
            .borrow_mut()
            .move_tool(t_ns, &Gantry.robot_from_tool(&servo.truth().q_rad));
        let sample = sensor.read(t_ns).unwrap();
        if n >= count_from {
            allocs += allocations() - before;
        }
        if let Some(s) = sample {
            trace.extend([
                meas.q_rad[0],
                s.sensor.force_n.x,
                s.sensor.force_n.z,
                world.borrow().removed_m3(),
            ]);
        }
    }
    (trace, allocs)
}

#[test]
fn the_per_step_path_does_not_allocate() {
    count_this_thread(true);
    let (_, allocs) = run(3000, 1, 2);
    assert_eq!(allocs, 0);
    // The arm backend's read path too (drives off: the servo and world still step).
    let w = world();
    let mut arm = SimArm::new(
        SimArmParams::default(),
        [0.5, 0.0, 0.2, 0.0, 0.0, 0.0],
        Gantry,
        w.clone(),
    );
    arm.read(0).unwrap();
    let before = allocations();
    for n in 1..1000u64 {
        arm.read(n * 1_000_000).unwrap();
    }
    assert_eq!(allocations() - before, 0);
    assert_eq!(
        w.borrow().steps(),
        1000,
        "the first read and 999 servo periods"
    );
    // A flat end mill (interpolated poses, slerp) through the block's top layer.
    let bone = world().borrow().bones()[0].clone();
    let cutter = Cutter::FlatEndMill {
        radius_m: 3e-3,
        length_m: 10e-3,
    };
    let mut mill = World::with_cutter(cutter, ForceParams::default());
    mill.add_bone(bone);
    let [x, y, z] = ROBOT_FROM_CT;
    let down = UnitQuaternion::from_euler_angles(std::f64::consts::PI, 0.0, 0.0);
    let at = |n: u64| {
        Isometry3::from_parts(
            Translation3::new(x - 20e-3 + n as f64 * 2e-5, y, z + 8e-3),
            down,
        )
    };
    mill.move_tool(0, &at(0));
    mill.move_tool(1_000_000, &at(1));
    let before = allocations();
    for n in 2..2000u64 {
        mill.move_tool(n * 1_000_000, &at(n));
    }
    assert_eq!(allocations() - before, 0);
    assert!(mill.removed_m3() > 1e-7, "{}", mill.removed_m3());
}

#[test]
fn a_seeded_run_is_reproducible_and_the_seed_matters() {
    let (a, _) = run(3000, 42, u64::MAX);
    let (b, _) = run(3000, 42, u64::MAX);
    let (c, _) = run(3000, 43, u64::MAX);
    assert_eq!(a, b);
    assert_ne!(a, c);
    // The run cut bone and the sensor felt it.
    let removed = a[a.len() - 1];
    assert!(removed > 50e-9, "{removed}");
    let fx_max = a.chunks(4).map(|r| r[1].abs()).fold(0.0, f64::max);
    assert!(fx_max > 1.0, "cutting force after tare: {fx_max}");
}
