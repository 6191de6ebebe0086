//! Issue 12, "stops that do not stop", on the emulated rig and simulated time:
//! - boot leaves the drives off until the operator powers them (`power on`, or `reset`);
//! - `quit` mid-cut is a category 1 stop along the path, then the drives off (and the drives'
//!   own word on it), then the end of the run — never an end with the arm moving;
//! - with hardware safety inputs (`--backend serial`) software may press the e-stop but neither
//!   release it nor enable motion; the hardware e-stop is a category 0 stop.

mod rig;

use std::cell::Cell;
use std::rc::Rc;

use controller::app::runner::EndReason;
use controller::app::{Controller, InputSource, Io, LoopLimits, StepReport, run_loop};
use controller::emulated::{EmulatedArm, EmulatedError};
use controller::hw::{GatedCommand, HardwareInputs, JointFeedback, RobotBackend};
use controller::modes::{JogMode, Mode, OperatorCommand as Op};
use controller::rt::StepClock;
use controller::telemetry::Telemetry;
use rig::{Rig, Script, rig_for, rig_with, start_when_ready};
use safety::{DriveState, Outcome, Reason, StopCategory, StopPhase};

fn run_on<F: FnMut(&mut Controller, u64, &StepReport) -> bool>(
    rig: &mut Rig,
    clock: &mut StepClock,
    limits: LoopLimits,
    f: F,
) -> controller::app::LoopReport {
    let mut io = Io {
        robot: &mut rig.arm,
        ft: &mut rig.ft,
        registrations: &mut rig.regs,
        bone_monitor: &mut controller::hw::NoBoneMonitor,
    };
    run_loop(&mut rig.ctl, clock, &mut io, limits, &mut Script { f })
}

fn for_s(s: f64) -> LoopLimits {
    LoopLimits {
        duration_ns: Some((s * 1e9) as u64),
        ..LoopLimits::default()
    }
}

fn notes(rig: &Rig) -> Vec<(&'static str, &'static str)> {
    rig.telemetry
        .try_iter()
        .filter_map(|t| match t {
            Telemetry::Note { what, detail, .. } => Some((what.code(), detail)),
            Telemetry::Refused { refusal, .. } => Some(("refused", refusal.why)),
            _ => None,
        })
        .collect()
}

#[test]
fn boot_leaves_the_drives_off_until_the_operator_powers_them() {
    let mut rig = rig_for(&["tibia.toml"]);
    let mut clock = StepClock::new(1_000_000_000);
    let mut replies = Vec::new();
    // Two seconds with the registration and its trajectory ready and the enabling device
    // held: Start and jog are refused and not one command powers the drives.
    let report = run_on(&mut rig, &mut clock, for_s(2.0), |ctl, now, r| {
        assert_eq!(
            r.decision.drive,
            DriveState::PowerOff,
            "the drives were powered without the operator, in {:?} at {now}",
            r.mode
        );
        if r.mode == Mode::Ready && replies.is_empty() {
            assert!(ctl.command(now, Op::EnableHeld).taken);
            replies.push(ctl.command(now, Op::Start));
            replies.push(ctl.command(now, Op::JogOn(JogMode::Free)));
        }
        true
    });
    assert_eq!(report.final_mode, Mode::Ready);
    assert!(rig.ctl.awaiting_power_on());
    assert_eq!(replies.len(), 2, "never Ready");
    for r in &replies {
        assert!(!r.taken && r.text.contains("power on"), "{r:?}");
    }
    let n = notes(&rig);
    assert!(n.contains(&("drives_off", "awaiting power on")), "{n:?}");
    assert!(
        n.iter()
            .any(|(w, why)| *w == "refused" && why.contains("power on")),
        "refusals logged: {n:?}"
    );

    // `power on`: the gate holds with the drives powered, and the job starts.
    let mut powered_at = None;
    let report = run_on(&mut rig, &mut clock, for_s(2.0), |ctl, now, r| {
        if powered_at.is_none() {
            let rep = ctl.command(now, Op::PowerOn);
            assert!(rep.taken, "{rep:?}");
            powered_at = Some(now);
            return true;
        }
        assert_ne!(r.decision.drive, DriveState::PowerOff);
        if r.mode == Mode::Ready {
            assert!(ctl.command(now, Op::Start).taken);
        }
        true
    });
    assert_eq!(report.final_mode, Mode::Executing);
    assert!(notes(&rig).contains(&("drives_powered", "power_on")));
    // Powered once: a second `power on` is refused, saying why.
    assert!(
        !rig.ctl
            .command(clock_now(&clock), Op::PowerOn)
            .text
            .is_empty()
    );
}

#[test]
fn reset_after_start_up_also_powers_the_drives() {
    let mut rig = rig_for(&["tibia.toml"]);
    let mut clock = StepClock::new(1_000_000_000);
    let mut reset = None;
    run_on(&mut rig, &mut clock, for_s(0.5), |ctl, now, r| {
        if r.mode == Mode::Ready && reset.is_none() {
            reset = Some(ctl.command(now, Op::Reset));
        }
        true
    });
    let reset = reset.expect("Ready");
    assert!(reset.taken, "{reset:?}");
    assert!(!rig.ctl.awaiting_power_on());
    assert_eq!(rig.ctl.last_decision().unwrap().drive, DriveState::Hold);
}

fn clock_now(c: &StepClock) -> u64 {
    use controller::hw::Clock;
    c.now_ns()
}

#[test]
fn quit_mid_cut_is_a_controlled_stop_then_the_drives_off_then_the_end() {
    let mut rig = rig_for(&["tibia.toml"]);
    let mut clock = StepClock::new(1_000_000_000);
    let report = run_on(&mut rig, &mut clock, for_s(15.0), |ctl, now, r| {
        start_when_ready(ctl, now, r);
        true
    });
    assert_eq!(report.final_mode, Mode::Executing);
    let v0 = joint_speed(&rig.ctl);
    assert!(v0 > 1e-3, "moving when the operator quits: {v0} rad/s");
    let max_stop_s = rig.ctl.gate().config().stop.max_controlled_stop_s;

    let mut quit_at = None;
    let mut decisions = Vec::new();
    let report = run_on(&mut rig, &mut clock, for_s(5.0), |ctl, now, r| {
        match quit_at {
            None => {
                let rep = ctl.command(now, Op::Quit);
                assert!(rep.taken && rep.text == "shutting_down", "{rep:?}");
                quit_at = Some(now);
            }
            Some(t0) => decisions.push((now - t0, r.decision, r.quit)),
        }
        true
    });
    // The run ended by itself, through the shutdown, long before the 5 s limit.
    assert_eq!(report.end, EndReason::Quit);
    assert_eq!(
        report.final_mode,
        Mode::Executing,
        "the mode it was asked to quit in"
    );
    assert_eq!(rig.ctl.mode(), Mode::ShuttingDown);
    let (first, last) = (decisions[0].1, decisions.last().unwrap().1);
    assert_eq!(first.outcome, Outcome::Stop(StopCategory::Cat1));
    assert_eq!(first.first, Some(Reason::Shutdown));
    // Braked along the path: the speed only falls, the drives powered while braking.
    let speed = |d: &safety::Decision| d.qd_rad_s.iter().fold(0.0_f64, |a, v| a.max(v.abs()));
    for w in decisions.windows(2) {
        assert!(
            speed(&w[1].1) <= speed(&w[0].1) + 1e-12,
            "sped up while stopping"
        );
        if w[0].1.stop_phase == Some(StopPhase::Braking) {
            assert_eq!(w[0].1.drive, DriveState::Follow, "powered while braking");
        }
    }
    // At rest with the drives off at the end, within the controlled-stop bound.
    assert_eq!(
        (last.stop_phase, last.drive),
        (Some(StopPhase::AtRest), DriveState::PowerOff)
    );
    assert!(decisions.last().unwrap().2, "the last cycle ends the run");
    let s = rig.ctl.shutdown_report().unwrap();
    assert_eq!(s.cause, "quit");
    assert_eq!(s.requested_in, Mode::Executing);
    assert!(s.joint_speed_rad_s > 1e-3);
    assert!(s.confirmed_off && s.complete, "{s:?}");
    let off_ms = s.drives_off_ms.unwrap();
    assert!(off_ms > 5.0 && off_ms <= max_stop_s * 1e3, "{s:?}");
    // The emulated arm stands where the last setpoint left it.
    assert_eq!(rig.arm.q_rad(), last.q_rad);
    let n = notes(&rig);
    assert!(n.contains(&("shutdown_requested", "quit")), "{n:?}");
    assert!(n.contains(&("shutdown_complete", "quit")), "{n:?}");
}

/// The emulated arm with e-stop and enabling inputs, as the serial servo link reports them.
struct WithInputs<'a> {
    arm: &'a mut EmulatedArm,
    inputs: Rc<Cell<HardwareInputs>>,
}

impl RobotBackend for WithInputs<'_> {
    type Error = EmulatedError;
    fn read(&mut self, now_ns: u64) -> Result<JointFeedback, EmulatedError> {
        self.arm.read(now_ns)
    }
    fn command(&mut self, now_ns: u64, cmd: GatedCommand) -> Result<(), EmulatedError> {
        self.arm.command(now_ns, cmd)
    }
    fn hardware_inputs(&self) -> Option<HardwareInputs> {
        Some(self.inputs.get())
    }
}

#[test]
fn with_hardware_inputs_software_may_press_the_estop_but_not_release_it_nor_enable() {
    let mut rig = rig_with(&["tibia.toml"], |c| c.safety_inputs = InputSource::Hardware);
    let inputs = Rc::new(Cell::new(HardwareInputs {
        estop_pressed: false,
        enabling_held: true,
    }));
    let mut clock = StepClock::new(1_000_000_000);
    #[derive(Debug, PartialEq)]
    enum Step {
        Start,
        Cutting,
        SoftwareEStop,
        Stopped,
        ButtonPressed,
        ButtonReleased,
        Reset,
    }
    let mut step = Step::Start;
    let mut refusals = Vec::new();
    let mut at = 0;
    let hw = inputs.clone();
    let mut script = Script {
        f: |ctl: &mut Controller, now: u64, r: &StepReport| {
            match step {
                Step::Start => {
                    if matches!(r.mode, Mode::Idle | Mode::Ready) && ctl.awaiting_power_on() {
                        // Powering the drives is still the operator's, from software.
                        assert!(ctl.command(now, Op::PowerOn).taken);
                    }
                    if r.mode == Mode::Ready {
                        // The enabling device is the hardware's: software may not hold it.
                        refusals.push(ctl.command(now, Op::EnableHeld));
                        assert!(ctl.enabling_held(), "held at the robot");
                        assert!(ctl.command(now, Op::Start).taken);
                        step = Step::Cutting;
                        at = now;
                    }
                }
                Step::Cutting if now - at > 5_000_000_000 => {
                    refusals.push(ctl.command(now, Op::EnableReleased));
                    assert_eq!(r.mode, Mode::Executing);
                    assert!(ctl.command(now, Op::EStop).taken, "software may press it");
                    step = Step::SoftwareEStop;
                }
                Step::SoftwareEStop => {
                    assert_eq!(r.decision.outcome, Outcome::Stop(StopCategory::Cat0));
                    assert_eq!(r.decision.first, Some(Reason::EStop));
                    step = Step::Stopped;
                    at = now;
                }
                Step::Stopped if now - at > 100_000_000 => {
                    refusals.push(ctl.command(now, Op::EStopReleased));
                    let reset = ctl.command(now, Op::Reset);
                    assert!(!reset.taken, "reset with the e-stop pressed: {reset:?}");
                    assert!(ctl.estop_pressed());
                    // The surgeon presses and releases the button at the robot.
                    hw.set(HardwareInputs {
                        estop_pressed: true,
                        enabling_held: true,
                    });
                    step = Step::ButtonPressed;
                }
                Step::ButtonPressed => {
                    hw.set(HardwareInputs {
                        estop_pressed: false,
                        enabling_held: true,
                    });
                    step = Step::ButtonReleased;
                }
                Step::ButtonReleased => {
                    assert!(
                        !ctl.estop_pressed(),
                        "the button's cycle releases the latch"
                    );
                    assert!(ctl.command(now, Op::Reset).taken);
                    step = Step::Reset;
                }
                _ => {}
            }
            step != Step::Reset
        },
    };
    {
        let mut robot = WithInputs {
            arm: &mut rig.arm,
            inputs: inputs.clone(),
        };
        let mut io = Io {
            robot: &mut robot,
            ft: &mut rig.ft,
            registrations: &mut rig.regs,
            bone_monitor: &mut controller::hw::NoBoneMonitor,
        };
        run_loop(&mut rig.ctl, &mut clock, &mut io, for_s(20.0), &mut script);
    }
    assert_eq!(step, Step::Reset);
    assert_eq!(rig.ctl.mode(), Mode::Paused);
    assert_eq!(refusals.len(), 3);
    for r in &refusals {
        assert!(!r.taken, "{r:?}");
    }
    assert!(
        refusals[0].text.contains("hardware input"),
        "{:?}",
        refusals[0]
    );
    assert!(
        refusals[2].text.contains("not release"),
        "{:?}",
        refusals[2]
    );
    let n = notes(&rig);
    for want in [
        ("hardware_estop", "pressed"),
        ("hardware_estop", "released"),
        (
            "software_estop_cleared",
            "hardware e-stop pressed and released",
        ),
    ] {
        assert!(n.contains(&want), "{want:?} not in {n:?}");
    }
    assert_eq!(
        n.iter().filter(|(w, _)| *w == "refused").count(),
        4,
        "three input refusals and the reset's, logged: {n:?}"
    );

    // The hardware e-stop while cutting: category 0 in the cycle it is read; the enabling
    // device let go: category 2.
    for (pressed, held, cat, reason) in [
        (true, true, StopCategory::Cat0, Reason::EStop),
        (false, false, StopCategory::Cat2, Reason::EnablingReleased),
    ] {
        let mut rig = rig_with(&["tibia.toml"], |c| c.safety_inputs = InputSource::Hardware);
        let inputs = Rc::new(Cell::new(HardwareInputs {
            estop_pressed: false,
            enabling_held: true,
        }));
        let mut clock = StepClock::new(1_000_000_000);
        let mut first_stop = None;
        let hw = inputs.clone();
        let mut script = Script {
            f: |ctl: &mut Controller, now: u64, r: &StepReport| {
                if matches!(r.mode, Mode::Idle | Mode::Ready) && ctl.awaiting_power_on() {
                    ctl.command(now, Op::PowerOn);
                }
                if r.mode == Mode::Ready {
                    ctl.command(now, Op::Start);
                }
                if r.mode == Mode::Executing && now > 8_000_000_000 {
                    hw.set(HardwareInputs {
                        estop_pressed: pressed,
                        enabling_held: held,
                    });
                }
                if r.decision.outcome.is_stop()
                    && first_stop.is_none()
                    && r.decision.first != Some(Reason::StartUp)
                {
                    first_stop = Some((r.decision.outcome, r.decision.first));
                }
                first_stop.is_none()
            },
        };
        let mut robot = WithInputs {
            arm: &mut rig.arm,
            inputs: inputs.clone(),
        };
        let mut io = Io {
            robot: &mut robot,
            ft: &mut rig.ft,
            registrations: &mut rig.regs,
            bone_monitor: &mut controller::hw::NoBoneMonitor,
        };
        run_loop(&mut rig.ctl, &mut clock, &mut io, for_s(12.0), &mut script);
        assert_eq!(first_stop, Some((Outcome::Stop(cat), Some(reason))));
    }
}

/// A bone-motion monitor on the tibia at 100 Hz: silent until `from_ns`, then still until
/// `moved_from_ns`, then the bone 1 mm off its registered place.
struct TibiaMonitor {
    from_ns: u64,
    moved_from_ns: u64,
    next_ns: u64,
    seq: u32,
}

impl TibiaMonitor {
    fn new(from_ns: u64, moved_from_ns: u64) -> Self {
        TibiaMonitor {
            from_ns,
            moved_from_ns,
            next_ns: 0,
            seq: 0,
        }
    }
}

impl controller::hw::BoneMonitor for TibiaMonitor {
    type Error = controller::hw::NoMonitorError;
    fn fitted(&self, bone: u8) -> bool {
        bone == 1
    }
    fn read(
        &mut self,
        now_ns: u64,
    ) -> Result<Option<controller::hw::BoneReferenceSample>, Self::Error> {
        if now_ns < self.from_ns || now_ns < self.next_ns {
            return Ok(None);
        }
        self.next_ns = now_ns + 10_000_000;
        self.seq += 1;
        let x = if now_ns >= self.moved_from_ns {
            1e-3
        } else {
            0.0
        };
        Ok(Some(controller::hw::BoneReferenceSample {
            bone: 1,
            robot_from_reference: nalgebra::Isometry3::translation(x, 0.0, 0.0),
            stamp_ns: now_ns,
            seq: self.seq,
        }))
    }
}

#[test]
fn the_job_is_not_ready_until_the_fitted_bone_monitor_delivers() {
    // The registration and its trajectory are there from the start, the monitor only after
    // 2 s: Ready (and the start) must wait for it — the first rapid would otherwise stop on
    // `bone_motion_monitor_stale`.
    let mut rig = rig_for(&["tibia.toml"]);
    let t0 = 1_000_000_000;
    let mut clock = StepClock::new(t0);
    let mut monitor = TibiaMonitor::new(t0 + 2_000_000_000, u64::MAX);
    let mut ready_at = None;
    let mut io = Io {
        robot: &mut rig.arm,
        ft: &mut rig.ft,
        registrations: &mut rig.regs,
        bone_monitor: &mut monitor,
    };
    let report = run_loop(
        &mut rig.ctl,
        &mut clock,
        &mut io,
        for_s(3.0),
        &mut Script {
            f: |ctl: &mut Controller, now: u64, r: &StepReport| {
                if ctl.awaiting_power_on() {
                    ctl.command(now, Op::PowerOn);
                }
                if r.mode == Mode::Ready && ready_at.is_none() {
                    ready_at = Some(now);
                    ctl.command(now, Op::EnableHeld);
                    ctl.command(now, Op::Start);
                }
                assert!(
                    !r.decision.active.contains(Reason::BoneMotionMonitorStale),
                    "stopped on a stale monitor at {now}"
                );
                true
            },
        },
    );
    let ready_at = ready_at.expect("Ready once the monitor delivers");
    assert!(
        ready_at >= t0 + 2_000_000_000,
        "Ready at {ready_at}, before the monitor"
    );
    assert_eq!(report.final_mode, Mode::Executing);
}

/// A hardware fault mid-cut, reset as soon as the controller takes it, then resumed as soon as
/// the arm is at rest: the job goes on to its end without a protective stop. Before, the reset
/// left the job's pause ramp where the fault had found it, so `Paused` went on commanding the
/// path from where its clock had stopped, at the speed it had, while the gate had braked the
/// arm past that point: the arm chased a target that then stopped short of it,
/// `joint_acceleration_limit` (the serial rehearsal's force-sensor timeouts under load met it).
#[test]
fn a_fault_reset_while_the_arm_brakes_and_resumed_at_rest_finishes_the_job() {
    // The short tibial job (one plane, ~31 s of motion), faulted 10 s in.
    let mut rig = rig_for(&["tibia_short.toml"]);
    let mut clock = StepClock::new(1_000_000_000);
    run_on(&mut rig, &mut clock, for_s(10.0), |ctl, now, r| {
        start_when_ready(ctl, now, r);
        true
    });
    assert_eq!(rig.ctl.mode(), Mode::Executing);
    assert!(joint_speed(&rig.ctl) > 1e-3, "moving when the link fails");

    rig.ft.set_link_down(true);
    run_on(&mut rig, &mut clock, for_s(0.005), |_, _, _| true);
    assert_eq!(rig.ctl.mode(), Mode::Fault);
    rig.ft.set_link_down(false);

    let (mut reset, mut resumed, mut modes) = (false, false, Vec::new());
    let report = run_on(&mut rig, &mut clock, for_s(60.0), |ctl, now, r| {
        if modes.last() != Some(&r.mode) {
            modes.push(r.mode);
        }
        match r.mode {
            Mode::Fault if !reset => reset = ctl.command(now, Op::Reset).taken,
            Mode::Paused if !resumed => resumed = ctl.command(now, Op::Resume).taken,
            _ => {}
        }
        r.mode != Mode::Done
    });
    assert!(reset, "the fault's reset was never taken");
    assert!(resumed, "never resumed: {modes:?}");
    assert!(
        !modes.contains(&Mode::ProtectiveStop),
        "a protective stop on the way: {modes:?}, {:?}",
        rig.ctl.gate().stop_reason()
    );
    assert_eq!(
        (modes.last(), rig.ctl.mode()),
        (Some(&Mode::Done), Mode::Done),
        "{modes:?}, {:?}",
        report.end
    );
}

/// Ready with the drives powered (`power on`), on a fresh clock.
fn powered_and_ready(rig: &mut Rig, clock: &mut StepClock) {
    let mut powered = false;
    run_on(rig, clock, for_s(1.0), |ctl, now, r| {
        if r.mode == Mode::Ready && !powered {
            powered = ctl.command(now, Op::PowerOn).taken;
        }
        true
    });
    assert!(powered && !rig.ctl.awaiting_power_on());
    assert_eq!(rig.ctl.mode(), Mode::Ready);
}

#[test]
fn a_refused_jog_takes_no_new_force_bias() {
    // A protective stop with the tool loaded (the burr held against the bone by 30 N): `jog`
    // is refused there, and a refused command must change nothing — a bias taken now would
    // hide that load from every later force check.
    let mut rig = rig_for(&["tibia.toml"]);
    let mut clock = StepClock::new(1_000_000_000);
    powered_and_ready(&mut rig, &mut clock);
    assert!(rig.ctl.command(clock_now(&clock), Op::EStop).taken);
    rig.ft.set_extra(safety::Wrench {
        force_n: nalgebra::Vector3::new(0.0, 0.0, 30.0),
        torque_nm: nalgebra::Vector3::zeros(),
    });
    run_on(&mut rig, &mut clock, for_s(0.3), |_, _, _| true);
    assert_eq!(rig.ctl.mode(), Mode::ProtectiveStop);
    let bias = rig.ctl.gate().wrench_model().bias_sensor();
    for mode in [JogMode::Free, JogMode::Translation, JogMode::InPlane] {
        let reply = rig.ctl.command(clock_now(&clock), Op::JogOn(mode));
        assert!(!reply.taken, "{reply:?}");
        assert_eq!(
            rig.ctl.gate().wrench_model().bias_sensor(),
            bias,
            "{mode:?}"
        );
    }
}

#[test]
fn in_plane_jog_waits_for_a_new_registration_to_be_accepted() {
    // Ready with one registration; another arrives and is planned: until the operator
    // accepts it, in-plane jog (whose plane would come from the new registration's plan) is
    // refused, as `start` is. Free jog needs no plane and stays allowed.
    let mut rig = rig_for(&["tibia.toml"]);
    let mut clock = StepClock::new(1_000_000_000);
    powered_and_ready(&mut rig, &mut clock);
    let moved =
        nalgebra::Isometry3::translation(0.003, 0.0, 0.0) * rig.plans[0].plan.default_robot_from_ct;
    rig.regs.publish(
        wire::Bone::Tibia,
        rig::registration(&rig.plans[0], moved, 2),
    );
    run_on(&mut rig, &mut clock, for_s(0.3), |_, _, _| true);
    assert_eq!(rig.ctl.awaiting_acceptance(), Some(wire::Bone::Tibia));
    let reply = rig
        .ctl
        .command(clock_now(&clock), Op::JogOn(JogMode::InPlane));
    assert!(!reply.taken, "{reply:?}");
    assert!(reply.text.contains("accepted"), "{reply:?}");
    assert_ne!(rig.ctl.mode(), Mode::Jog);
    assert!(
        rig.ctl
            .command(clock_now(&clock), Op::JogOn(JogMode::Free))
            .taken
    );
}

#[test]
fn a_jog_started_with_the_tool_loaded_keeps_its_bias() {
    // The burr held against the bone by 30 N when the surgeon starts a jog (after a stop,
    // say): the bias stays what it was, so that the load reads as the push it is. A small
    // reading (the sensor's drift) is taken as the new bias, as always.
    let mut rig = rig_for(&["tibia.toml"]);
    let mut clock = StepClock::new(1_000_000_000);
    powered_and_ready(&mut rig, &mut clock);
    let load = |n: f64| safety::Wrench {
        force_n: nalgebra::Vector3::new(0.0, 0.0, n),
        torque_nm: nalgebra::Vector3::zeros(),
    };
    rig.ft.set_extra(load(30.0));
    run_on(&mut rig, &mut clock, for_s(0.1), |_, _, _| true);
    let bias = rig.ctl.gate().wrench_model().bias_sensor();
    assert!(
        rig.ctl
            .command(clock_now(&clock), Op::JogOn(JogMode::Free))
            .taken
    );
    assert_eq!(rig.ctl.gate().wrench_model().bias_sensor(), bias);
    assert!(notes(&rig).iter().any(|(w, _)| *w == "jog_bias_kept"));
    assert!(rig.ctl.command(clock_now(&clock), Op::JogOff).taken);
    rig.ft.set_extra(load(1.5));
    run_on(&mut rig, &mut clock, for_s(0.1), |_, _, _| true);
    assert!(
        rig.ctl
            .command(clock_now(&clock), Op::JogOn(JogMode::Free))
            .taken
    );
    let drift = rig.ctl.gate().wrench_model().bias_sensor().force_n - bias.force_n;
    assert!((drift.norm() - 1.5).abs() < 0.1, "{drift:?}");
}

#[test]
fn a_bone_that_moved_during_an_in_plane_jog_keeps_its_stop_while_it_stays_moved() {
    // Before any job: an in-plane jog, the tibia slips 1 mm, the gate stops on bone_motion.
    // Standing still in the stop the gate must still watch that bone, so that `reset` is
    // refused while the bone stays moved (docs/safety.md: reset waits for the bone).
    let mut rig = rig_for(&["tibia.toml"]);
    let t0 = 1_000_000_000;
    let mut clock = StepClock::new(t0);
    let mut monitor = TibiaMonitor::new(0, t0 + 1_500_000_000);
    let (mut jogging, mut stopped_at, mut resets) = (false, None, Vec::new());
    let mut io = Io {
        robot: &mut rig.arm,
        ft: &mut rig.ft,
        registrations: &mut rig.regs,
        bone_monitor: &mut monitor,
    };
    run_loop(
        &mut rig.ctl,
        &mut clock,
        &mut io,
        for_s(4.0),
        &mut Script {
            f: |ctl: &mut Controller, now: u64, r: &StepReport| {
                if ctl.awaiting_power_on() && r.mode == Mode::Ready {
                    assert!(ctl.command(now, Op::PowerOn).taken);
                    assert!(ctl.command(now, Op::EnableHeld).taken);
                } else if r.mode == Mode::Ready && !jogging {
                    let reply = ctl.command(now, Op::JogOn(JogMode::InPlane));
                    assert!(reply.taken, "{reply:?}");
                    jogging = true;
                }
                if jogging && r.decision.outcome.is_stop() && stopped_at.is_none() {
                    assert_eq!(r.decision.first, Some(Reason::BoneMotion));
                    stopped_at = Some(now);
                }
                if let Some(t) = stopped_at
                    && now > t + 1_000_000_000
                    && resets.len() < 5
                {
                    resets.push(ctl.command(now, Op::Reset));
                }
                true
            },
        },
    );
    assert!(jogging && stopped_at.is_some(), "no bone-motion stop");
    assert_eq!(resets.len(), 5);
    for r in &resets {
        assert!(!r.taken, "reset accepted with the bone still moved: {r:?}");
    }
    assert_eq!(rig.ctl.mode(), Mode::ProtectiveStop);
}

/// The trajectory time of a job following its path (`None` in any other phase).
fn follow_s(ctl: &Controller) -> Option<f64> {
    match ctl.phase() {
        controller::app::exec::Phase::Follow { s, .. } => Some(*s),
        _ => None,
    }
}

/// The fastest joint's released speed, rad/s.
fn joint_speed(ctl: &Controller) -> f64 {
    ctl.gate()
        .released_qd()
        .iter()
        .fold(0.0_f64, |a, v| a.max(v.abs()))
}

/// Executing the short tibial job 10 s in, then `pause`d and 50 ms into its ramp down.
fn paused_mid_ramp() -> (Rig, StepClock) {
    let mut rig = rig_for(&["tibia_short.toml"]);
    let mut clock = StepClock::new(1_000_000_000);
    run_on(&mut rig, &mut clock, for_s(10.0), |ctl, now, r| {
        start_when_ready(ctl, now, r);
        true
    });
    assert_eq!(rig.ctl.mode(), Mode::Executing);
    assert!(follow_s(&rig.ctl).is_some(), "{:?}", rig.ctl.phase());
    assert!(rig.ctl.command(clock_now(&clock), Op::Pause).taken);
    run_on(&mut rig, &mut clock, for_s(0.05), |_, _, _| true);
    assert_eq!(rig.ctl.mode(), Mode::Paused);
    assert!(joint_speed(&rig.ctl) > 1e-4, "the ramp is over already");
    (rig, clock)
}

#[test]
fn a_jog_waits_for_the_pause_to_come_to_rest_and_after_it_only_resume_moves_the_job() {
    // A jog entered while the pause still ramped the job down along its path froze the ramp
    // where it was; `jog off` returned to `Paused` with the ramp up, and the job went on along
    // its path by itself from wherever the jog had left the arm, spindle on, no `resume` given.
    let (mut rig, mut clock) = paused_mid_ramp();
    for mode in [JogMode::Free, JogMode::Translation, JogMode::InPlane] {
        let reply = rig.ctl.command(clock_now(&clock), Op::JogOn(mode));
        assert!(!reply.taken, "{mode:?} taken mid-ramp: {reply:?}");
        assert_eq!(reply.text, "the arm is still coming to rest");
    }
    // At rest, the jog is taken; the surgeon lets go; `jog off` returns to the pause at rest.
    run_on(&mut rig, &mut clock, for_s(0.5), |_, _, _| true);
    assert_eq!(joint_speed(&rig.ctl), 0.0);
    assert!(
        rig.ctl
            .command(clock_now(&clock), Op::JogOn(JogMode::Free))
            .taken
    );
    run_on(&mut rig, &mut clock, for_s(0.5), |_, _, _| true);
    assert_eq!(rig.ctl.mode(), Mode::Jog);
    assert!(rig.ctl.command(clock_now(&clock), Op::JogOff).taken);
    let s0 = follow_s(&rig.ctl);
    run_on(&mut rig, &mut clock, for_s(1.0), |_, _, r| {
        assert_eq!(r.mode, Mode::Paused);
        assert!(!r.decision.outcome.is_stop(), "{:?}", r.decision);
        assert_eq!(r.decision.tcp_speed_m_s, 0.0, "the job moved by itself");
        true
    });
    assert_eq!(follow_s(&rig.ctl), s0);
    // `resume` rejoins the path and the job goes on to its end.
    assert!(rig.ctl.command(clock_now(&clock), Op::Resume).taken);
    run_on(&mut rig, &mut clock, for_s(60.0), |_, _, r| {
        r.mode != Mode::Done
    });
    assert_eq!(
        rig.ctl.mode(),
        Mode::Done,
        "{:?}",
        rig.ctl.gate().stop_reason()
    );
}

#[test]
fn a_registration_hazard_in_a_pause_still_ramping_down_halts_the_job_at_once() {
    // The publisher is lost 50 ms into a pause's ramp: the job's clock stops there and then
    // (the gate holds the arm where it is), as it does for a hazard while executing. Before,
    // `Paused` took the hazard as nothing, the ramp carried the path on for the rest of its
    // 0.3 s with a registration nobody vouched for, and the gate ended it in a protective stop.
    let (mut rig, mut clock) = paused_mid_ramp();
    let _ = notes(&rig);
    rig.regs.set_link(
        wire::Bone::Tibia,
        controller::registration_intake::LinkStatus {
            alive: false,
            ..controller::registration_intake::LinkStatus::FRESH
        },
    );
    let one_cycle = LoopLimits {
        max_cycles: Some(1),
        ..LoopLimits::default()
    };
    run_on(&mut rig, &mut clock, one_cycle, |_, _, _| true);
    assert!(
        notes(&rig).contains(&("registration_publisher_lost", "tibia")),
        "the loss was not taken in the cycle after it"
    );
    let at_hazard = follow_s(&rig.ctl);
    assert!(at_hazard.is_some(), "{:?}", rig.ctl.phase());
    run_on(&mut rig, &mut clock, for_s(1.0), |ctl, _, r| {
        assert_ne!(r.mode, Mode::ProtectiveStop, "{:?}", r.decision);
        assert_eq!(
            follow_s(ctl),
            at_hazard,
            "the path went on after the hazard"
        );
        true
    });
    assert_eq!(rig.ctl.mode(), Mode::Paused);
}

#[test]
fn a_pause_in_the_jobs_last_moments_ends_in_done() {
    // The pause ramp carries the path about 0.15 s of trajectory time on: paused closer than
    // that to the end, the job finishes in `Paused`. The mode machine took that as nothing,
    // `resume` then went to `Executing` with nothing left to follow, and the job never reached
    // `Done` (`--until-done` never ended; `abort` was the only way out, as an aborted job).
    let run = |pause_at: Option<f64>| {
        let mut rig = rig_for(&["tibia_short.toml"]);
        let mut clock = StepClock::new(1_000_000_000);
        let (mut last_s, mut paused, mut modes) = (0.0_f64, false, Vec::new());
        run_on(&mut rig, &mut clock, for_s(120.0), |ctl, now, r| {
            start_when_ready(ctl, now, r);
            if let Some(s) = follow_s(ctl) {
                last_s = last_s.max(s);
                if pause_at.is_some_and(|at| s > at) && !paused {
                    paused = ctl.command(now, Op::Pause).taken;
                }
            }
            if paused && r.mode == Mode::Paused {
                ctl.command(now, Op::Resume);
            }
            if modes.last() != Some(&r.mode) {
                modes.push(r.mode);
            }
            r.mode != Mode::Done
        });
        (rig.ctl.mode(), last_s, paused, modes)
    };
    let (mode, end_s, _, _) = run(None);
    assert_eq!(mode, Mode::Done);
    let (mode, _, paused, modes) = run(Some(end_s - 0.05));
    assert!(paused, "never paused near the end ({end_s} s)");
    assert_eq!(mode, Mode::Done, "{modes:?}");
}

#[test]
fn a_refused_start_leaves_the_job_startable() {
    // `start` put the planned trajectories in use before the mode machine decided: refused in
    // Jog (or a stop, or the cycle before Ready), it had used them up, and Ready — which needs
    // each bone's trajectory planned for the registration in use — was never earned again.
    let mut rig = rig_for(&["tibia.toml"]);
    let mut clock = StepClock::new(1_000_000_000);
    powered_and_ready(&mut rig, &mut clock);
    assert!(rig.ctl.command(clock_now(&clock), Op::EnableHeld).taken);
    assert!(
        rig.ctl
            .command(clock_now(&clock), Op::JogOn(JogMode::Free))
            .taken
    );
    run_on(&mut rig, &mut clock, for_s(0.1), |_, _, _| true);
    assert_eq!(rig.ctl.mode(), Mode::Jog);
    let reply = rig.ctl.command(clock_now(&clock), Op::Start);
    assert!(!reply.taken, "{reply:?}");
    assert!(rig.ctl.command(clock_now(&clock), Op::JogOff).taken);
    run_on(&mut rig, &mut clock, for_s(0.2), |_, _, _| true);
    assert_eq!(rig.ctl.mode(), Mode::Ready, "Ready was not earned again");
    let mut done = false;
    run_on(&mut rig, &mut clock, for_s(0.01), |ctl, now, r| {
        if r.mode == Mode::Ready && !done {
            done = ctl.command(now, Op::Start).taken;
        }
        true
    });
    assert!(done, "start refused after the jog");
    assert_eq!(rig.ctl.mode(), Mode::Executing);
}
