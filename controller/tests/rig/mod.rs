//! A controller wired to the emulated rig and a fixed registration, on simulated time.

#![allow(dead_code, clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use std::path::PathBuf;

use controller::app::{
    BonePlan, Controller, ControllerConfig, Io, LoopHooks, PlannedBone, StepReport, Wired, Wiring,
    plan_bone,
};
use controller::emulated::{EmulatedArm, EmulatedForceSensor, rig};
use controller::kinematics::Puma560;
use controller::modes::{Mode, OperatorCommand as Op};
use controller::registration_intake::FixedRegistrations;
use controller::telemetry::Telemetry;
use crossbeam_channel::Receiver;
use nalgebra::Isometry3;
use wire::{PublisherId, RegistrationMsg, RegistrationSummary};

pub fn data(path: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("..")
        .join("data")
        .join(path)
}

/// The in-process publisher the rig's registrations come from.
pub const PUBLISHER: PublisherId = PublisherId { id: 1, pid: 1 };

/// A registration of `plan`'s bone and model at `robot_from_ct` from the rig's publisher.
pub fn registration(
    plan: &BonePlan,
    robot_from_ct: Isometry3<f64>,
    sequence: u64,
) -> RegistrationMsg {
    registration_from(plan, robot_from_ct, PUBLISHER, sequence)
}

/// A registration of `plan`'s bone and model at `robot_from_ct` from `publisher`.
pub fn registration_from(
    plan: &BonePlan,
    robot_from_ct: Isometry3<f64>,
    publisher: PublisherId,
    sequence: u64,
) -> RegistrationMsg {
    RegistrationMsg::new(
        &RegistrationSummary {
            bone: plan.bone(),
            model: plan.model_id(),
            robot_from_ct,
            rms_m: 3e-4,
            weakest_constraint: 0.2,
            predicted_tre_m: 3e-4,
            inliers: 190,
            outliers: 10,
            valid: true,
        },
        publisher,
        sequence,
        1,
        0,
    )
}

/// The identity of a registration message (which must be valid).
pub fn id_of(msg: &RegistrationMsg) -> u64 {
    msg.validate().unwrap().id
}

pub struct Rig {
    pub ctl: Controller,
    pub arm: EmulatedArm,
    pub ft: EmulatedForceSensor<Puma560>,
    pub regs: FixedRegistrations,
    pub telemetry: Receiver<Telemetry>,
    pub plans: Vec<BonePlan>,
    pub planned: crossbeam_channel::Sender<Box<PlannedBone>>,
    pub recycled: Receiver<Box<PlannedBone>>,
}

/// A controller for `plans` (file names under data/plans), each bone registered at its
/// default placement (sequence 1) and planned for that registration, the arm at the first
/// trajectory's start.
pub fn rig_for(plan_files: &[&str]) -> Rig {
    rig_built(plan_files, 8, |_| {}, |_| {}, None)
}

/// As [`rig_for`], with each planned bone passed through `mangle` before the controller gets
/// it (a planner fault).
pub fn rig_for_with(plan_files: &[&str], mangle: impl Fn(&mut PlannedBone)) -> Rig {
    rig_built(plan_files, 8, |_| {}, mangle, None)
}

/// [`rig_for`] with a recycling channel of `capacity` (0: a rendezvous channel, full unless
/// a receiver waits on it).
pub fn rig_with_recycling(plan_files: &[&str], capacity: usize) -> Rig {
    rig_built(plan_files, capacity, |_| {}, |_| {}, None)
}

/// [`rig_for`] with the controller's configuration changed by `tweak`.
pub fn rig_with(plan_files: &[&str], tweak: impl FnOnce(&mut ControllerConfig)) -> Rig {
    rig_built(plan_files, 8, tweak, |_| {}, None)
}

/// The rig of `plan_files`: a recycling channel of `capacity`, the configuration changed by
/// `tweak`, each planned bone passed through `mangle`, every bone's first registration placing
/// its model at `robot_from_ct` (default: the plan's default pose).
pub fn rig_built(
    plan_files: &[&str],
    capacity: usize,
    tweak: impl FnOnce(&mut ControllerConfig),
    mangle: impl Fn(&mut PlannedBone),
    robot_from_ct: Option<Isometry3<f64>>,
) -> Rig {
    let plans: Vec<BonePlan> = plan_files
        .iter()
        .map(|f| {
            BonePlan::load(
                &data(&format!("plans/{f}")),
                registration::io::read_model_points,
            )
            .unwrap()
        })
        .collect();
    let mut wiring = Wiring::for_plans(&plans, 1000.0)
        .unwrap()
        .recycle_capacity(capacity)
        .telemetry_capacity(1 << 16);
    tweak(&mut wiring.config);
    let (arm, tool) = (wiring.arm, wiring.config.gate.tool);
    let Wired {
        ctl,
        planned: tx,
        recycled,
        telemetry: trx,
    } = wiring.build().unwrap();
    let mut regs = FixedRegistrations::new();
    let mut q0 = None;
    for p in &plans {
        let pose = robot_from_ct.unwrap_or(p.plan.default_robot_from_ct);
        let msg = registration(p, pose, 1);
        let mut planned = plan_bone(p, &Puma560::corke(), &pose, id_of(&msg)).unwrap();
        mangle(&mut planned);
        q0.get_or_insert(planned.trajectory.start_joints());
        tx.send(Box::new(planned)).unwrap();
        regs.publish(p.bone(), msg);
    }
    let (arm_backend, ft) = rig(q0.unwrap(), arm, tool);
    Rig {
        ctl,
        arm: arm_backend,
        ft,
        regs,
        telemetry: trx,
        plans,
        planned: tx,
        recycled,
    }
}

/// Scripts operator commands by mode and time: `f(controller, now, report)` after each cycle;
/// the run goes on while it returns true.
pub struct Script<F: FnMut(&mut Controller, u64, &StepReport) -> bool> {
    pub f: F,
}

impl<R, T, S, B, F: FnMut(&mut Controller, u64, &StepReport) -> bool> LoopHooks<R, T, S, B>
    for Script<F>
{
    fn after_cycle(
        &mut self,
        ctl: &mut Controller,
        _io: &mut Io<'_, R, T, S, B>,
        report: &StepReport,
        now_ns: u64,
    ) -> bool {
        (self.f)(ctl, now_ns, report)
    }
}

/// Powers the drives after boot, and in Ready holds the enabling device and starts.
pub fn start_when_ready(ctl: &mut Controller, now: u64, r: &StepReport) {
    if matches!(r.mode, Mode::Idle | Mode::Ready) && ctl.awaiting_power_on() {
        assert!(ctl.command(now, Op::PowerOn).taken, "power on refused");
    }
    if r.mode == Mode::Ready {
        assert!(ctl.command(now, Op::EnableHeld).taken);
        assert!(ctl.command(now, Op::Start).taken, "start refused in Ready");
    }
}
