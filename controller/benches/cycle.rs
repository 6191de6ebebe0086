//! The control cycle's compute time: one `Controller::step` (sensors, registration intake,
//! modes, trajectory sample, IK, the safety gate, the backend command, telemetry) while milling
//! the tibial plane on the emulated rig, and the iceoryx2 delivery of a registration message.
//!
//! `cargo bench -p controller --bench cycle`

#![allow(clippy::expect_used, clippy::unwrap_used)]

use std::hint::black_box;

use controller::app::{BonePlan, Controller, Io, Wired, Wiring, plan_bone};
use controller::emulated::rig;
use controller::kinematics::Puma560;
use controller::modes::{Mode, OperatorCommand};
use controller::registration_intake::FixedRegistrations;
use controller::telemetry;
use criterion::{Criterion, criterion_group, criterion_main};
use wire::ipc::{Isolation, Publisher, Subscriber, config, monotonic_ns};
use wire::{Bone, ModelId, PublisherId, RegistrationMsg, RegistrationSummary};

fn data(p: &str) -> std::path::PathBuf {
    std::path::PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../data")
        .join(p)
}

fn summary(
    bone: Bone,
    model: ModelId,
    robot_from_ct: nalgebra::Isometry3<f64>,
) -> RegistrationSummary {
    RegistrationSummary {
        bone,
        model,
        robot_from_ct,
        rms_m: 3e-4,
        weakest_constraint: 0.2,
        predicted_tre_m: 3e-4,
        inliers: 190,
        outliers: 10,
        valid: true,
    }
}

/// A controller on the emulated rig, 30 s into milling the tibia (the arm in the bone).
struct Milling {
    ctl: Controller,
    robot: controller::emulated::EmulatedArm,
    ft: controller::emulated::EmulatedForceSensor<Puma560>,
    regs: FixedRegistrations,
    telemetry: crossbeam_channel::Receiver<telemetry::Telemetry>,
    now: u64,
}

const PERIOD_NS: u64 = 1_000_000;

impl Milling {
    fn new(plan: &BonePlan) -> Milling {
        let wiring = Wiring::for_plans(std::slice::from_ref(plan), 1000.0)
            .expect("wiring")
            .inbox_capacity(2)
            .recycle_capacity(2)
            .telemetry_capacity(1 << 10);
        let (arm, tool) = (wiring.arm, wiring.config.gate.tool);
        let pose = plan.plan.default_robot_from_ct;
        let msg = RegistrationMsg::new(
            &summary(Bone::Tibia, plan.model_id(), pose),
            PublisherId { id: 1, pid: 1 },
            1,
            1,
            0,
        );
        let planned =
            plan_bone(plan, &Puma560::corke(), &pose, msg.registration_id()).expect("planned");
        let q0 = planned.trajectory.start_joints();
        let wired = wiring.build().expect("controller");
        wired.send_planned(planned).expect("send");
        // The planner's ends go now: nothing is replanned while the bench runs.
        let Wired {
            ctl,
            telemetry: trx,
            ..
        } = wired;
        let (robot, ft) = rig(q0, arm, tool);
        let mut regs = FixedRegistrations::new();
        regs.publish(Bone::Tibia, msg);
        let mut m = Milling {
            ctl,
            robot,
            ft,
            regs,
            telemetry: trx,
            now: 1_000_000_000,
        };
        // Boot, become Ready, start, and mill for 30 s so the arm is in the bone.
        for _ in 0..31_000 {
            let mode = m.step();
            if matches!(mode, Mode::Idle | Mode::Ready) && m.ctl.awaiting_power_on() {
                m.ctl.command(m.now, OperatorCommand::PowerOn);
            }
            if mode == Mode::Ready {
                m.ctl.command(m.now, OperatorCommand::EnableHeld);
                m.ctl.command(m.now, OperatorCommand::Start);
            }
        }
        assert_eq!(m.ctl.mode(), Mode::Executing);
        m
    }

    fn step(&mut self) -> Mode {
        let r = {
            let mut io = Io {
                robot: &mut self.robot,
                ft: &mut self.ft,
                registrations: &mut self.regs,
                bone_monitor: &mut controller::hw::NoBoneMonitor,
            };
            self.ctl.step(self.now, 1e-3, 0, &mut io)
        };
        self.now += PERIOD_NS;
        while self.telemetry.try_recv().is_ok() {}
        black_box(r).mode
    }
}

fn cycle(c: &mut Criterion) {
    let plan = BonePlan::load(
        &data("plans/tibia.toml"),
        registration::io::read_model_points,
    )
    .expect("plan");
    let mut m = Milling::new(&plan);
    // Only cycles while executing count: the tibia's 770 s of motion is fewer cycles than
    // criterion runs, so when the job ends a fresh controller is set up (untimed).
    c.bench_function("controller step while cutting (emulated rig)", |b| {
        b.iter_custom(|iters| {
            let mut spent = std::time::Duration::ZERO;
            for _ in 0..iters {
                if m.ctl.mode() != Mode::Executing {
                    m = Milling::new(&plan);
                }
                let t0 = std::time::Instant::now();
                m.step();
                spent += t0.elapsed();
            }
            spent
        })
    });
}

fn delivery(c: &mut Criterion) {
    let iso = Isolation::unique("bench-delivery");
    let cfg = config(Some(&iso)).expect("iceoryx2 config");
    let mut publisher = Publisher::new(&cfg, "bench/registration", Bone::Femur).expect("publisher");
    let subscriber = Subscriber::new(&cfg, "bench/registration", Bone::Femur).expect("subscriber");
    let s = summary(
        Bone::Femur,
        ModelId::of_bytes(b"bench"),
        nalgebra::Isometry3::identity(),
    );
    c.bench_function("iceoryx2 registration message: publish to receive", |b| {
        b.iter(|| {
            publisher.publish(&s).expect("publish");
            loop {
                if let Some(m) = subscriber.receive_latest() {
                    break black_box(monotonic_ns().saturating_sub(m.stamp_ns));
                }
            }
        })
    });
    drop((publisher, subscriber));
    iso.cleanup();
}

criterion_group!(benches, cycle, delivery);
criterion_main!(benches);
