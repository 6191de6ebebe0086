//! The gate and the jog allocate nothing: the counting global allocator (`alloc_count`)
//! watches this thread over thousands of cycles through every context, scaling, stops, resets
//! and jog.

// Test code: a failed unwrap is a failed test.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::needless_range_loop)]

mod common;

use alloc_count::{CountingAllocator, count_this_thread, counted, thread_counts};
use common::*;
use nalgebra::Vector3;
use safety::{Jog, JogConfig, JogInput, JogMode, MotionContext, Wrench};

#[global_allocator]
static GLOBAL: CountingAllocator = CountingAllocator;

#[test]
fn thousands_of_cycles_allocate_nothing() {
    let cut = test_cut(1);
    let mut rig = gantry();
    let mut jog = Jog::new(JogConfig::default(), &rig.gate).unwrap();
    let mut cycles = 0usize;

    let before = thread_counts();
    count_this_thread(true);
    for round in 0..4 {
        // Automatic motion: rapid, then cutting (scaling for speed and braking distance).
        rig.cruise(MotionContext::Rapid, xyz(0.05, 0.0, -0.02), 300);
        rig.cruise(MotionContext::Cutting(&cut), xyz(0.0, 0.02, -0.03), 600);
        for _ in 0..200 {
            rig.idle();
        }
        // Force-guided jog, in-plane, pushing down and sideways.
        rig.gate
            .tare(&sensor_reading(
                &rig.gate,
                rig.gate.released_pose(),
                &Wrench::zero(),
            ))
            .unwrap();
        let mode = JogMode::InPlane(&cut);
        let contact = push(Vector3::new(0.3, -0.2, -1.0), 15.0);
        for _ in 0..800 {
            rig.contact_robot = contact;
            let w = sensor_reading(&rig.gate, rig.gate.released_pose(), &contact);
            let out = jog.step(
                &rig.gate,
                &JogInput {
                    dt_s: 0.001,
                    mode,
                    wrench_sensor: w,
                    wrench_age_cycles: 0,
                    enabling_held: true,
                },
            );
            let q = Gantry.ik(&out.robot_from_tool_target);
            rig.go(MotionContext::Jog(mode), q);
        }
        // A protective stop, and the reset after it.
        let q = *rig.gate.released_q();
        let mut i = rig.input(MotionContext::Rapid, q);
        if round % 2 == 0 {
            i.estop_pressed = true;
        } else {
            i.enabling_held = false;
        }
        rig.step(&i);
        for _ in 0..100 {
            rig.idle();
        }
        rig.gate.reset().unwrap();
        cycles += 300 + 600 + 200 + 800 + 101;
    }
    count_this_thread(false);

    let n = thread_counts().since(&before).allocating_calls();
    assert!(cycles > 8000);
    assert_eq!(n, 0, "{n} allocations in {cycles} cycles");
}

#[test]
fn the_counter_sees_an_allocation() {
    let (v, c) = counted(|| Vec::<u8>::with_capacity(std::hint::black_box(16)));
    drop(v);
    assert_eq!(c.allocating_calls(), 1, "the test can fail");
}
