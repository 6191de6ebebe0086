//! The controller's loop on the emulated rig and simulated time: the job from Boot to Done,
//! pause and resume, protective stops, faults, registration hazards.

#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

mod rig;

use controller::app::{Controller, plan_bone};
use controller::app::{Io, LoopHooks, LoopLimits, StepReport, run_loop};
use controller::emulated::{EmulatedArm, EmulatedForceSensor};
use controller::hw::Clock;
use controller::kinematics::Puma560;
use controller::modes::{Mode, OperatorCommand as Op};
use controller::registration_intake::{FixedRegistrations, LinkStatus};
use controller::rt::StepClock;
use controller::telemetry::Telemetry;
use rig::{Rig, Script, id_of, registration, registration_from, rig_for, start_when_ready};
use wire::Bone;
use wire::PublisherId;

/// Runs the rig's loop on `clock` (kept by the caller, so time goes on across calls).
fn run_on(
    rig: &mut Rig,
    clock: &mut StepClock,
    limits: LoopLimits,
    hooks: &mut impl LoopHooks<EmulatedArm, EmulatedForceSensor<Puma560>, FixedRegistrations>,
) -> controller::app::LoopReport {
    let mut io = Io {
        robot: &mut rig.arm,
        ft: &mut rig.ft,
        registrations: &mut rig.regs,
        bone_monitor: &mut controller::hw::NoBoneMonitor,
    };
    run_loop(&mut rig.ctl, clock, &mut io, limits, hooks)
}

/// Runs the rig's loop on a fresh clock with a script.
fn run<F: FnMut(&mut Controller, u64, &StepReport) -> bool>(
    rig: &mut Rig,
    limits: LoopLimits,
    f: F,
) -> controller::app::LoopReport {
    let mut clock = StepClock::new(1_000_000_000);
    run_on(rig, &mut clock, limits, &mut Script { f })
}

#[test]
fn the_tibial_plane_is_cut_from_boot_to_done_without_a_stop() {
    let mut rig = rig_for(&["tibia.toml"]);
    let telemetry = rig.telemetry.clone();
    let mut modes = vec![Mode::Boot];
    let report = run(
        &mut rig,
        LoopLimits {
            until_done: true,
            duration_ns: Some(1_500_000_000_000),
            ..LoopLimits::default()
        },
        |ctl, now, r| {
            for t in telemetry.try_iter() {
                if let controller::telemetry::Telemetry::Transition { transition, .. } = t {
                    assert_eq!(Some(&transition.from), modes.last());
                    modes.push(transition.to);
                }
            }
            start_when_ready(ctl, now, r);
            // The gate starts latched (start-up, drives off) until the operator powers on.
            if r.decision.first != Some(safety::Reason::StartUp) {
                assert!(
                    !r.decision.outcome.is_stop(),
                    "stopped: {:?} in {:?} at {now}",
                    r.decision.first,
                    r.mode
                );
            }
            true
        },
    );
    assert_eq!(
        report.final_mode,
        Mode::Done,
        "modes: {modes:?}, stop {:?}",
        rig.ctl.stop_reason()
    );
    assert_eq!(
        modes,
        [
            Mode::Boot,
            Mode::Idle,
            Mode::Ready,
            Mode::Executing,
            Mode::Done
        ]
    );
    // The trajectory (772 s planned) plus the transfer: simulated time close to the plan.
    let s = report.elapsed_ns as f64 * 1e-9;
    assert!((770.0..900.0).contains(&s), "took {s} s");
    assert_eq!(report.stats.overruns, 0);
}

#[test]
fn no_start_without_registration_and_a_pause_stops_on_the_path() {
    let mut rig = rig_for(&["tibia.toml"]);
    // Replace the registration with a corrupt one before the first cycle: never Ready.
    let mut bad = registration(&rig.plans[0], rig.plans[0].plan.default_robot_from_ct, 1);
    bad.robot_from_ct[3] = f64::NAN;
    rig.regs.publish(Bone::Tibia, bad);
    let mut refused = false;
    run(
        &mut rig,
        LoopLimits {
            max_cycles: Some(2_000),
            ..Default::default()
        },
        |ctl, now, r| {
            assert_ne!(r.mode, Mode::Ready);
            if r.mode == Mode::Idle && !refused {
                if ctl.awaiting_power_on() {
                    assert!(ctl.command(now, Op::PowerOn).taken);
                }
                refused = !ctl.command(now, Op::Start).taken;
            }
            true
        },
    );
    assert!(
        refused,
        "start must be refused without a valid registration"
    );

    // A valid one: Ready, start, pause after 20 s, the arm stops within the ramp on the path.
    let mut rig = rig_for(&["tibia.toml"]);
    let mut paused_at = None;
    let mut pose_at_pause = None;
    let mut resumed = false;
    run(
        &mut rig,
        LoopLimits {
            duration_ns: Some(40_000_000_000),
            ..Default::default()
        },
        |ctl, now, r| {
            start_when_ready(ctl, now, r);
            if r.mode == Mode::Executing && paused_at.is_none() && now > 20_000_000_000 {
                assert!(ctl.command(now, Op::Pause).taken);
                paused_at = Some(now);
            }
            if let Some(t0) = paused_at
                && r.mode == Mode::Paused
                && now - t0 > 1_000_000_000
            {
                // At rest: the gate holds.
                assert_eq!(r.decision.tcp_speed_m_s, 0.0);
                let p = r.decision.robot_from_tool.translation.vector;
                let held = *pose_at_pause.get_or_insert(p);
                assert!((p - held).norm() < 1e-9);
                if now - t0 > 2_000_000_000 && !resumed {
                    assert!(ctl.command(now, Op::Resume).taken);
                    resumed = true;
                }
            }
            assert!(
                r.decision.first == Some(safety::Reason::StartUp) || !r.decision.outcome.is_stop()
            );
            true
        },
    );
    assert!(resumed);
    assert_eq!(rig.ctl.mode(), Mode::Executing);
}

#[test]
fn releasing_the_enabling_device_mid_cut_is_a_latched_stop_until_reset() {
    let mut rig = rig_for(&["tibia.toml"]);
    let mut released_at = None;
    let mut steps = Vec::new();
    run(
        &mut rig,
        LoopLimits {
            duration_ns: Some(30_000_000_000),
            ..Default::default()
        },
        |ctl, now, r| {
            start_when_ready(ctl, now, r);
            if r.mode == Mode::Executing && released_at.is_none() && now > 15_000_000_000 {
                ctl.command(now, Op::EnableReleased);
                released_at = Some(now);
            }
            let Some(t0) = released_at else { return true };
            let at_rest = r.decision.stop_phase == Some(safety::StopPhase::AtRest);
            match (steps.len(), r.mode) {
                // Latched: the arm brakes to rest; Resume is refused while stopped.
                (0, Mode::ProtectiveStop) if at_rest => {
                    assert!(!ctl.command(now, Op::Resume).taken);
                    // Not moving, the released device is no longer a present cause: reset works.
                    assert!(ctl.command(now, Op::Reset).taken);
                    steps.push(("reset", now - t0));
                }
                // Resuming without the enabling device stops again at once.
                (1, Mode::Paused) => {
                    assert!(ctl.command(now, Op::Resume).taken);
                    steps.push(("resume released", now - t0));
                }
                (2, Mode::ProtectiveStop) if at_rest => {
                    ctl.command(now, Op::EnableHeld);
                    steps.push(("held", now - t0));
                }
                (3, Mode::ProtectiveStop) => {
                    let rep = ctl.command(now, Op::Reset);
                    assert!(rep.taken, "{rep:?}");
                    steps.push(("reset", now - t0));
                }
                (4, Mode::Paused) => {
                    assert!(ctl.command(now, Op::Resume).taken);
                    steps.push(("resumed", now - t0));
                }
                _ => {}
            }
            true
        },
    );
    assert_eq!(rig.ctl.stop_reason(), Some("enabling_released"));
    assert_eq!(steps.len(), 5, "{steps:?}");
    // A category 2 stop from cutting speed is over well within its bound.
    assert!(steps[0].1 < 600_000_000, "{steps:?}");
    assert_eq!(rig.ctl.mode(), Mode::Executing);
}

#[test]
fn a_new_registration_mid_cut_pauses_until_accepted() {
    let mut rig = rig_for(&["tibia.toml"]);
    let pose = rig.plans[0].plan.default_robot_from_ct;
    let moved = nalgebra::Isometry3::translation(0.0005, 0.0, 0.0) * pose;
    let moved_msg = registration(&rig.plans[0], moved, 2);
    let replanned = plan_bone(&rig.plans[0], &Puma560::corke(), &moved, id_of(&moved_msg)).unwrap();
    let mut clock = StepClock::new(1_000_000_000);
    {
        let mut start = Script {
            f: |ctl: &mut Controller, now: u64, r: &StepReport| {
                start_when_ready(ctl, now, r);
                true
            },
        };
        run_on(
            &mut rig,
            &mut clock,
            LoopLimits {
                duration_ns: Some(20_000_000_000),
                ..Default::default()
            },
            &mut start,
        );
    }
    assert_eq!(rig.ctl.mode(), Mode::Executing);
    // The registration process publishes a new result; its trajectory is planned meanwhile.
    rig.regs.publish(Bone::Tibia, moved_msg);
    let (mut refused_resume, mut accepted, mut resumed) = (false, false, false);
    {
        let planned = rig.planned.clone();
        let mut replanned = Some(Box::new(replanned));
        let mut script = Script {
            f: |ctl: &mut Controller, now: u64, r: &StepReport| {
                assert!(
                    !r.decision.outcome.is_stop(),
                    "{:?} mode {:?} accepted {accepted} resumed {resumed} pos {:?} speed {} at {now}",
                    r.decision.first,
                    r.mode,
                    ctl.progress(),
                    r.decision.tcp_speed_m_s
                );
                if r.mode == Mode::Paused && !accepted {
                    // Resume is refused until the new registration is accepted; acceptance
                    // waits for its trajectory.
                    refused_resume |= !ctl.command(now, Op::Resume).taken;
                    if let Some(p) = replanned.take() {
                        assert!(!ctl.command(now, Op::AcceptRegistration).taken);
                        planned.send(p).unwrap();
                        return true;
                    }
                    accepted = ctl.command(now, Op::AcceptRegistration).taken;
                } else if accepted && r.mode == Mode::Paused && !resumed {
                    resumed = ctl.command(now, Op::Resume).taken;
                }
                true
            },
        };
        run_on(
            &mut rig,
            &mut clock,
            LoopLimits {
                duration_ns: Some(30_000_000_000),
                ..Default::default()
            },
            &mut script,
        );
    }
    assert!(refused_resume && accepted && resumed);
    assert_eq!(
        rig.ctl.intake().in_use(Bone::Tibia).unwrap().id,
        id_of(&moved_msg)
    );
    assert_eq!(rig.ctl.mode(), Mode::Executing);
    // The replaced trajectory went back to be freed off the loop.
    assert_eq!(rig.recycled.try_iter().count(), 1);
}

#[test]
fn a_lost_publisher_pauses_and_a_robot_link_failure_faults() {
    let mut rig = rig_for(&["tibia.toml"]);
    let mut clock = StepClock::new(1_000_000_000);
    let mut started = Script {
        f: |ctl: &mut Controller, now: u64, r: &StepReport| {
            start_when_ready(ctl, now, r);
            true
        },
    };
    run_on(
        &mut rig,
        &mut clock,
        LoopLimits {
            duration_ns: Some(10_000_000_000),
            ..Default::default()
        },
        &mut started,
    );
    assert_eq!(rig.ctl.mode(), Mode::Executing);
    rig.regs.set_link(
        Bone::Tibia,
        LinkStatus {
            alive: false,
            ..LinkStatus::FRESH
        },
    );
    run_on(
        &mut rig,
        &mut clock,
        LoopLimits {
            max_cycles: Some(100),
            ..Default::default()
        },
        &mut controller::app::NoHooks,
    );
    assert_eq!(rig.ctl.mode(), Mode::Paused);
    rig.arm.set_link_down(true);
    run_on(
        &mut rig,
        &mut clock,
        LoopLimits {
            max_cycles: Some(100),
            ..Default::default()
        },
        &mut controller::app::NoHooks,
    );
    assert_eq!(rig.ctl.mode(), Mode::Fault);
    assert!(clock.now_ns() > 0);
    // The driver's error kind is in the log, once for the run of 100 failing cycles.
    let link_notes: Vec<(&str, f64)> = rig
        .telemetry
        .try_iter()
        .filter_map(|t| match t {
            Telemetry::Note {
                what: controller::telemetry::Note::RobotLinkError,
                detail,
                value,
                ..
            } => Some((detail, value)),
            _ => None,
        })
        .collect();
    assert_eq!(link_notes, [("link_down", 1.0)]);
}

/// The notes of the log so far: (what, detail, value).
fn notes(rig: &Rig) -> Vec<(&'static str, &'static str, f64)> {
    rig.telemetry
        .try_iter()
        .filter_map(|t| match t {
            Telemetry::Note {
                what,
                detail,
                value,
                ..
            } => Some((what.code(), detail, value)),
            _ => None,
        })
        .collect()
}

/// Boots and starts the tibia's job, runs it for 20 s, then the registration process goes
/// away (the supervisor reports it dead) and the job pauses.
fn cutting_then_publisher_gone(rig: &mut Rig, clock: &mut StepClock) {
    let mut start = Script {
        f: |ctl: &mut Controller, now: u64, r: &StepReport| {
            start_when_ready(ctl, now, r);
            true
        },
    };
    let limits = LoopLimits {
        duration_ns: Some(20_000_000_000),
        ..Default::default()
    };
    run_on(rig, clock, limits, &mut start);
    assert_eq!(rig.ctl.mode(), Mode::Executing);
    rig.regs.set_link(
        Bone::Tibia,
        LinkStatus {
            alive: false,
            ..LinkStatus::FRESH
        },
    );
    let limits = LoopLimits {
        max_cycles: Some(100),
        ..Default::default()
    };
    run_on(rig, clock, limits, &mut controller::app::NoHooks);
    assert_eq!(rig.ctl.mode(), Mode::Paused);
}

/// Another `tka-register` process: another publisher identity, starting again at sequence 1.
const SECOND: PublisherId = PublisherId { id: 2, pid: 2 };

#[test]
fn a_new_publisher_at_sequence_1_with_a_moved_registration_waits_for_acceptance() {
    // Issue 12: the second process's registration, 3 mm off, has the same sequence number as
    // the first process's; it is a new registration all the same.
    let mut rig = rig_for(&["tibia.toml"]);
    let mut clock = StepClock::new(1_000_000_000);
    let first_id = rig.ctl.intake().slot(Bone::Tibia).latest.map(|r| r.id);
    cutting_then_publisher_gone(&mut rig, &mut clock);
    let pose = rig.plans[0].plan.default_robot_from_ct;
    let moved = nalgebra::Isometry3::translation(0.003, 0.0, 0.0) * pose;
    let msg = registration_from(&rig.plans[0], moved, SECOND, 1);
    let replanned = plan_bone(&rig.plans[0], &Puma560::corke(), &moved, id_of(&msg)).unwrap();
    let _ = notes(&rig);
    rig.regs.publish(Bone::Tibia, msg);
    rig.regs.set_link(Bone::Tibia, LinkStatus::FRESH);
    let (mut refused_resume, mut refused_early_accept, mut accepted, mut resumed) =
        (false, false, false, false);
    {
        let planned = rig.planned.clone();
        let mut replanned = Some(Box::new(replanned));
        let mut script = Script {
            f: |ctl: &mut Controller, now: u64, r: &StepReport| {
                assert!(!r.decision.outcome.is_stop(), "{:?}", r.decision.first);
                if r.mode == Mode::Paused && !accepted {
                    if ctl.registrations_usable() {
                        // The publisher is back: resume is still refused.
                        refused_resume |= !ctl.command(now, Op::Resume).taken;
                    }
                    if let Some(p) = replanned.take() {
                        refused_early_accept = !ctl.command(now, Op::AcceptRegistration).taken;
                        planned.send(p).unwrap();
                        return true;
                    }
                    accepted = ctl.command(now, Op::AcceptRegistration).taken;
                } else if accepted && r.mode == Mode::Paused && !resumed {
                    resumed = ctl.command(now, Op::Resume).taken;
                }
                true
            },
        };
        let limits = LoopLimits {
            duration_ns: Some(10_000_000_000),
            ..Default::default()
        };
        run_on(&mut rig, &mut clock, limits, &mut script);
    }
    assert!(
        refused_resume,
        "resume taken before the new registration was accepted"
    );
    assert!(
        refused_early_accept,
        "accepted before its trajectory was planned"
    );
    assert!(accepted && resumed);
    assert_eq!(rig.ctl.mode(), Mode::Executing);
    let in_use = rig.ctl.intake().in_use(Bone::Tibia).unwrap();
    assert_eq!(in_use.id, id_of(&msg));
    assert_ne!(Some(in_use.id), first_id);
    assert_eq!(in_use.publisher, SECOND);
    let n = notes(&rig);
    let id = id_of(&msg) as f64;
    for want in [
        ("registration_publisher_changed", "tibia", 2.0),
        ("registration_received", "tibia", id),
        ("trajectory_planned", "tibia", id),
        ("registration_accepted", "tibia", id),
    ] {
        assert!(n.contains(&want), "{want:?} not in {n:?}");
    }
    assert_eq!(
        rig.recycled.try_iter().count(),
        1,
        "the old trajectory went back"
    );
}

#[test]
fn a_new_publisher_with_the_same_registration_resumes_without_acceptance() {
    let mut rig = rig_for(&["tibia.toml"]);
    let mut clock = StepClock::new(1_000_000_000);
    cutting_then_publisher_gone(&mut rig, &mut clock);
    let in_use = *rig.ctl.intake().in_use(Bone::Tibia).unwrap();
    let pose = rig.plans[0].plan.default_robot_from_ct;
    let same = registration_from(&rig.plans[0], pose, SECOND, 1);
    assert_eq!(id_of(&same), in_use.id);
    let _ = notes(&rig);
    rig.regs.publish(Bone::Tibia, same);
    rig.regs.set_link(Bone::Tibia, LinkStatus::FRESH);
    let mut resumed = false;
    let mut script = Script {
        f: |ctl: &mut Controller, now: u64, r: &StepReport| {
            assert!(ctl.awaiting_acceptance().is_none());
            if r.mode == Mode::Paused && ctl.registrations_usable() && !resumed {
                resumed = ctl.command(now, Op::Resume).taken;
            }
            true
        },
    };
    let limits = LoopLimits {
        duration_ns: Some(5_000_000_000),
        ..Default::default()
    };
    run_on(&mut rig, &mut clock, limits, &mut script);
    assert!(resumed);
    assert_eq!(rig.ctl.mode(), Mode::Executing);
    assert_eq!(rig.ctl.intake().in_use(Bone::Tibia).unwrap().id, in_use.id);
    let n = notes(&rig);
    assert!(
        n.contains(&("registration_publisher_changed", "tibia", 2.0)),
        "{n:?}"
    );
    assert!(
        !n.iter().any(|(w, _, _)| *w == "registration_received"),
        "{n:?}"
    );
}

#[test]
fn a_new_registration_after_ready_leaves_ready_until_accepted() {
    let mut rig = rig_for(&["tibia.toml"]);
    let mut clock = StepClock::new(1_000_000_000);
    let mut ready = Script {
        f: |_: &mut Controller, _: u64, r: &StepReport| r.mode != Mode::Ready,
    };
    let limits = LoopLimits {
        duration_ns: Some(10_000_000_000),
        ..Default::default()
    };
    run_on(&mut rig, &mut clock, limits, &mut ready);
    assert_eq!(rig.ctl.mode(), Mode::Ready);
    assert!(rig.ctl.command(clock.now_ns(), Op::PowerOn).taken);
    // Shown Ready with the first registration; another process publishes another one.
    let pose = rig.plans[0].plan.default_robot_from_ct;
    let moved = nalgebra::Isometry3::translation(0.0, 0.003, 0.0) * pose;
    let msg = registration_from(&rig.plans[0], moved, SECOND, 1);
    rig.regs.publish(Bone::Tibia, msg);
    let limits = LoopLimits {
        max_cycles: Some(10),
        ..Default::default()
    };
    run_on(&mut rig, &mut clock, limits, &mut controller::app::NoHooks);
    assert_eq!(rig.ctl.mode(), Mode::Idle);
    assert_eq!(rig.ctl.awaiting_acceptance(), Some(Bone::Tibia));
    let now = clock.now_ns();
    assert!(rig.ctl.command(now, Op::EnableHeld).taken);
    let start = rig.ctl.command(now, Op::Start);
    assert!(!start.taken && start.text.contains("accepted"), "{start:?}");
    // Accepting needs its trajectory; then Ready comes back and Start cuts the new one.
    assert!(!rig.ctl.command(now, Op::AcceptRegistration).taken);
    let replanned = plan_bone(&rig.plans[0], &Puma560::corke(), &moved, id_of(&msg)).unwrap();
    rig.planned.send(Box::new(replanned)).unwrap();
    run_on(&mut rig, &mut clock, limits, &mut controller::app::NoHooks);
    assert!(
        rig.ctl
            .command(clock.now_ns(), Op::AcceptRegistration)
            .taken
    );
    run_on(&mut rig, &mut clock, limits, &mut controller::app::NoHooks);
    assert_eq!(rig.ctl.mode(), Mode::Ready);
    assert!(rig.ctl.command(clock.now_ns(), Op::Start).taken);
    assert_eq!(
        rig.ctl.intake().in_use(Bone::Tibia).unwrap().id,
        id_of(&msg)
    );
}

/// Cuts the tibia registered at `first` (its trajectory spinning the tool by `first_spin_rad`
/// when given, else by the planner's choice), and at `when` (a test of the controller's
/// progress) publishes `second` (another registration, replanned meanwhile with the planner's
/// choice of spin), accepts it once the arm is at rest, resumes and runs to the end; panics on
/// any stop.
fn re_register_mid_job(
    first: nalgebra::Isometry3<f64>,
    first_spin_rad: Option<f64>,
    second: nalgebra::Isometry3<f64>,
    what: &str,
    mut when: impl FnMut(&Controller) -> bool,
) {
    let spun = |p: &mut controller::app::PlannedBone| {
        let Some(spin) = first_spin_rad else { return };
        let mut plan = controller::app::BonePlan::load(
            &rig::data("plans/tibia.toml"),
            registration::io::read_model_points,
        )
        .unwrap();
        plan.plan.planes[0].tool_spin_rad = Some(spin);
        *p = plan_bone(&plan, &Puma560::corke(), &first, p.registration_id).unwrap();
    };
    let mut rig = rig::rig_built(&["tibia.toml"], 8, |_| {}, spun, Some(first));
    let msg = registration_from(&rig.plans[0], second, SECOND, 1);
    let replanned = plan_bone(&rig.plans[0], &Puma560::corke(), &second, id_of(&msg)).unwrap();
    let mut clock = StepClock::new(1_000_000_000);
    let mut start = Script {
        f: |ctl: &mut Controller, now: u64, r: &StepReport| {
            start_when_ready(ctl, now, r);
            !(r.mode == Mode::Executing && when(ctl))
        },
    };
    let limits = LoopLimits {
        duration_ns: Some(800_000_000_000),
        ..Default::default()
    };
    run_on(&mut rig, &mut clock, limits, &mut start);
    assert_eq!(rig.ctl.mode(), Mode::Executing, "{what}: never reached");
    let at = rig.ctl.progress();
    rig.regs.publish(Bone::Tibia, msg);
    rig.planned.send(Box::new(replanned)).unwrap();
    let (mut accepted, mut resumed) = (false, false);
    let mut script = Script {
        f: |ctl: &mut Controller, now: u64, r: &StepReport| {
            assert!(
                !r.decision.outcome.is_stop(),
                "{what} ({at:?}): {:?} in {:?}, accepted {accepted}, resumed {resumed}, at \
                 {:?}, joints {:?}",
                r.decision.first,
                r.mode,
                ctl.position(),
                ctl.gate().released_q(),
            );
            if r.mode == Mode::Paused && ctl.gate().released_qd().iter().all(|v| *v == 0.0) {
                if !accepted {
                    accepted = ctl.command(now, Op::AcceptRegistration).taken;
                } else if !resumed {
                    resumed = ctl.command(now, Op::Resume).taken;
                }
            }
            true
        },
    };
    let limits = LoopLimits {
        until_done: true,
        duration_ns: Some(1_500_000_000_000),
        ..Default::default()
    };
    let report = run_on(&mut rig, &mut clock, limits, &mut script);
    assert!(
        accepted && resumed,
        "{what}: accepted {accepted} resumed {resumed}"
    );
    assert_eq!(report.final_mode, Mode::Done, "{what}");
    assert_eq!(
        rig.ctl.intake().in_use(Bone::Tibia).unwrap().id,
        id_of(&msg),
        "{what}"
    );
}

/// Issue 12 §1 across processes found this: the replanned trajectory of a registration 3 mm
/// off spun the tool otherwise (the spin search's choice moves with the pose), and the old
/// straight rejoin to it turned joint 6 the short way into its limit (`joint_position_limit`
/// 16 s after the resume). The registrations are those two `tka-register` processes published
/// (`processes.rs::a_second_registration_process_publishing_3_mm_off_…`); the new trajectory
/// is joined at its layer's start through its own tracked joints, wherever the job was.
#[test]
fn a_3_mm_re_registration_accepted_mid_job_rejoins_and_finishes_without_a_stop() {
    let published = |x_mm: f64| {
        let m = nalgebra::Matrix4::new(
            0.0002506950317436307,
            0.5002993388023196,
            -0.8658524751630402,
            x_mm * 1e-3,
            -0.999999911922058,
            0.00041687921480065837,
            -4.86579588858671e-05,
            -0.3499970918648126,
            0.00033661235532111977,
            0.8658524110988445,
            0.5002993992465312,
            0.19997930304356126,
            0.0,
            0.0,
            0.0,
            1.0,
        );
        let r = nalgebra::Rotation3::from_matrix(&m.fixed_view::<3, 3>(0, 0).into_owned());
        nalgebra::Isometry3::from_parts(
            nalgebra::Translation3::new(m[(0, 3)], m[(1, 3)], m[(2, 3)]),
            nalgebra::UnitQuaternion::from_rotation_matrix(&r),
        )
    };
    let (first, second) = (published(550.0176276665787), published(553.0176276665787));
    let at = |segment: &'static str, layer: usize| {
        move |ctl: &Controller| {
            ctl.position()
                .is_some_and(|p| p.segment == segment && p.layer == layer)
        }
    };
    re_register_mid_job(
        first,
        None,
        second,
        "approaching layer 1",
        at("approach", 1),
    );
    re_register_mid_job(first, None, second, "in the transfer", at("transfer", 0));
    // The spin the planner chooses moves with the pose (both choices were seen for these two
    // registrations): whatever the spin of the trajectory in use, the new one is joined.
    for deg in [0.0f64, 90.0] {
        let what = format!("cutting layer 2 of a trajectory spun {deg}°");
        re_register_mid_job(first, Some(deg.to_radians()), second, &what, at("cut", 2));
    }
    let moved = nalgebra::Isometry3::translation(0.0, 0.003, 0.0) * first;
    re_register_mid_job(
        first,
        None,
        moved,
        "3 mm in y, cutting layer 5",
        at("cut", 5),
    );
}
