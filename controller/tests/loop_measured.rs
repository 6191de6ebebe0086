//! The controller's gate input from the measured arm and the plan, on the emulated rig: a
//! robot state repeated unchanged ages (the source stamp), a move through bone without its
//! constraint is a stop (fail closed), and the spindle is part of the gated command.

// Test code: a failed unwrap is a failed test.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

mod rig;

use controller::app::{Controller, Io, LoopHooks, LoopLimits, StepReport, run_loop};
use controller::emulated::{EmulatedArm, EmulatedForceSensor};
use controller::kinematics::Puma560;
use controller::modes::{Mode, OperatorCommand as Op};
use controller::registration_intake::FixedRegistrations;
use controller::rt::StepClock;
use rig::{Rig, rig_for, rig_for_with, start_when_ready};

/// Scripts a run with the arm at hand.
struct Script<F: FnMut(&mut Controller, &mut EmulatedArm, u64, &StepReport) -> bool> {
    f: F,
}

impl<F: FnMut(&mut Controller, &mut EmulatedArm, u64, &StepReport) -> bool>
    LoopHooks<EmulatedArm, EmulatedForceSensor<Puma560>, FixedRegistrations> for Script<F>
{
    fn after_cycle(
        &mut self,
        ctl: &mut Controller,
        io: &mut Io<'_, EmulatedArm, EmulatedForceSensor<Puma560>, FixedRegistrations>,
        report: &StepReport,
        now_ns: u64,
    ) -> bool {
        (self.f)(ctl, io.robot, now_ns, report)
    }
}

fn run<F: FnMut(&mut Controller, &mut EmulatedArm, u64, &StepReport) -> bool>(
    rig: &mut Rig,
    seconds: u64,
    f: F,
) {
    let mut io = Io {
        robot: &mut rig.arm,
        ft: &mut rig.ft,
        registrations: &mut rig.regs,
        bone_monitor: &mut controller::hw::NoBoneMonitor,
    };
    let limits = LoopLimits {
        duration_ns: Some(seconds * 1_000_000_000),
        ..LoopLimits::default()
    };
    run_loop(
        &mut rig.ctl,
        &mut StepClock::new(1_000_000_000),
        &mut io,
        limits,
        &mut Script { f },
    );
}

#[test]
fn a_state_repeated_unchanged_ages_and_stops_the_arm() {
    let mut rig = rig_for(&["tibia.toml"]);
    let max_age = rig.ctl.gate().config().freshness.measurement_max_age_cycles;
    let mut executing = 0u32;
    let mut frozen_at = None;
    let mut stopped = None;
    run(&mut rig, 30, |ctl, arm, now, r| {
        start_when_ready(ctl, now, r);
        if r.mode == Mode::Executing {
            executing += 1;
        }
        // Two seconds into the job, the arm keeps answering with the same state.
        if executing == 2000 && frozen_at.is_none() {
            arm.set_frozen(true);
            frozen_at = Some(r.decision.cycle);
        }
        if frozen_at.is_some() && r.decision.outcome.is_stop() && stopped.is_none() {
            stopped = Some((r.decision.cycle, r.decision.first));
        }
        stopped.is_none_or(|(c, _)| r.decision.cycle < c + 10)
    });
    let (at, first) = stopped.expect("the frozen arm was never stopped");
    assert_eq!(first, Some(safety::Reason::MeasurementStale));
    let after = at - frozen_at.unwrap();
    assert!(
        after <= u64::from(max_age) + 1,
        "stale after {after} cycles (limit {max_age})"
    );
}

#[test]
fn a_move_through_bone_without_its_constraint_is_a_stop_not_a_rapid() {
    let mut rig = rig_for_with(&["tibia.toml"], |p| p.constraints.clear());
    let mut spun = false;
    let mut segment_at_stop = None;
    run(&mut rig, 30, |ctl, arm, now, r| {
        start_when_ready(ctl, now, r);
        spun |= arm.spindle_on();
        // The gate starts latched (start-up, drives off) until the operator powers on.
        let startup = r.decision.first == Some(safety::Reason::StartUp);
        if r.decision.outcome.is_stop() && !startup && segment_at_stop.is_none() {
            segment_at_stop = Some(ctl.position().map(|p| p.segment));
        }
        r.mode != Mode::ProtectiveStop
    });
    assert_eq!(rig.ctl.stop_reason(), Some("constraint_missing"));
    assert_eq!(segment_at_stop, Some(Some("plunge")));
    assert!(!spun, "the spindle never ran");
}

#[test]
fn the_spindle_runs_in_bone_only_and_stops_with_the_arm() {
    let mut rig = rig_for(&["tibia.toml"]);
    let (mut on, mut off_in_bone, mut on_in_air) = (0u32, 0u32, 0u32);
    let mut estop_at = None;
    run(&mut rig, 60, |ctl, arm, now, r| {
        start_when_ready(ctl, now, r);
        let segment = ctl.position().map(|p| p.segment);
        let in_bone = matches!(segment, Some("plunge" | "cut" | "lift"));
        let spinning = arm.spindle_on();
        if r.mode == Mode::Executing && !r.decision.outcome.is_stop() {
            on += u32::from(spinning);
            off_in_bone += u32::from(in_bone && !spinning);
            on_in_air += u32::from(!in_bone && spinning);
        }
        if let Some(t) = estop_at {
            assert!(
                !spinning,
                "spinning {} ms after the e-stop",
                (now - t) / 1_000_000
            );
            return now < t + 100_000_000;
        }
        if on > 5000 && in_bone {
            ctl.command(now, Op::EStop);
            estop_at = Some(now);
        }
        true
    });
    assert!(estop_at.is_some(), "never cut for 5 s");
    assert_eq!(off_in_bone, 0, "cycles in bone without the spindle");
    assert_eq!(on_in_air, 0, "cycles in the air with the spindle");
}
