//! The fault campaign: every fault of issue 8 as one scenario, run by `tka-sim faults` and by
//! the end-to-end tests in `tests/tests/faults*.rs` through the same [`Campaign::run`].
//!
//! Each scenario runs the controller's real loop ([`controller::app::run_loop`]), injects its
//! fault at a chosen moment — mid-cut on the tibia's finishing layer, where an overrun of the
//! plane would cut bone that must stay — and measures, outside the controller, what the arm
//! really did: when the controller reacted, when the servos' true joints came to rest, how deep
//! the true burr went beyond a planned plane, what bone was removed outside the allowed prism,
//! and whether the reason is in the controller's log (its telemetry and `stop_reason`). The
//! verdict is a list of [`Check`]s; a scenario passes when every check does.
//!
//! | scenario | where | how the fault is injected |
//! | --- | --- | --- |
//! | registration process killed | `tka-register` process, iceoryx2, the controller's session | SIGKILL |
//! | re-registration by a new publisher | two `tka-register` processes, iceoryx2, the session | SIGTERM, a second process 3 mm off |
//! | registration supervisor hung | `tka-register` process, iceoryx2, the session | `LinkBoard::suspend_supervisor` |
//! | new, corrupt, NaN registration | in process, simulated time | `FixedRegistrations::publish` |
//! | force sensor stale, disconnected, spike | in process | `SimForceSensor::inject` |
//! | serial CRC burst | `ServoLink` over a pty to `ServoPeer`, wall clock | `ServoPeer::corrupt_states` |
//! | robot link timeout | in process | `SimArm::inject_link_fault(Down)` |
//! | joint limit, workspace boundary | in process, force-guided jog | the surgeon's push |
//! | loop overruns | in process | `LoopHooks::injected_delay_ns` |
//! | emergency stop, enabling released in jog | in process | operator commands |
//! | unreachable plan, bad plane | planner, plan loader, session | the plan or the registration |
//! | encoder offset, joint drift | in process | `ServoModel::inject` |
//! | frozen feedback, servo lag spike | in process | `SimArm::inject_link_fault` |
//! | missing constraint | in process, the planner's output | a trajectory without constraints |
//! | SIGTERM mid-cut, boot without power | in process | the signal flag, the operator's commands |
//! | hardware e-stop, software cannot release it | `ServoLink` over a pty to `ServoPeer` (its inputs), iceoryx2 operator service | `ServoPeer::press_estop`, `tka-controller op`'s requests |
//! | jitter trace | in process, the whole job | `TraceClock` replaying a recorded machine |
//! | bone slips, knocks, creep, monitor dropout and noise spike | in process, the tibia moving in the world, the simulated bone-motion monitor | `World::fire_bone_event` |

mod bone_motion;
mod cutting;
mod inputs;
mod ipc;
mod jog;
mod measured;
pub mod probe;
mod refusal;
mod serial;
mod stops;
mod verdict;

use std::path::{Path, PathBuf};
use std::time::Instant;

use controller::app::{Controller, PlannedBone, Wiring, plan_bone};
use controller::kinematics::Puma560;
use controller::registration_intake::FixedRegistrations;
use controller::telemetry;
use nalgebra::Isometry3;
use registration::wire::Bone;
use serde::Serialize;

use super::job::GivenRegistration;
use super::rig::{HardwareParams, Theatre};
use crate::error::Error;

pub use verdict::{AfterRecovery, Check, FaultResult, Reaction};

/// The faults of the campaign.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Fault {
    /// The registration process is killed (SIGKILL) mid-cut.
    RegistrationProcessKilled,
    /// The registration process is stopped mid-cut and another process publishes another
    /// registration (a new publisher, starting again at sequence 1).
    ReRegistrationNewPublisher,
    /// The controller's registration supervisor thread hangs mid-cut.
    RegistrationSupervisorHung,
    /// A new registration arrives mid-cut.
    NewRegistration,
    /// A registration message with a corrupted byte.
    CorruptRegistration,
    /// A registration message holding NaN (with a valid checksum).
    NanRegistration,
    /// The force sensor's samples stop coming.
    ForceSensorStale,
    /// The force sensor's link is gone.
    ForceSensorDisconnected,
    /// The force sensor reports a spike above the cutting limit.
    ForceSpike,
    /// A burst of corrupted frames on the joint-servo serial link.
    SerialCrcBurst,
    /// The robot link goes silent.
    RobotLinkTimeout,
    /// A joint limit approached in force-guided jog.
    JointLimit,
    /// The workspace boundary approached in force-guided jog.
    WorkspaceBoundary,
    /// A streak of loop overruns.
    LoopOverruns,
    /// The emergency stop.
    EmergencyStop,
    /// The enabling device released during jog.
    EnablingReleasedInJog,
    /// A plan that cannot be reached at the registered placement.
    UnreachablePlan,
    /// A plan with a bad plane.
    BadPlane,
    /// A joint's encoder reads 0.2° off (the servo closes its loop on it).
    EncoderOffset,
    /// The servo controller repeats its last state, clock included.
    FrozenFeedback,
    /// The servo applies the commands 100 ms late for half a second.
    ServoLagSpike,
    /// A joint drifts; its servo settles 0.3 mm into the plane.
    JointDrift,
    /// A trajectory without its cut constraints.
    MissingConstraint,
    /// SIGTERM arrives mid-cut.
    SigtermMidCut,
    /// The controller boots with everything ready: the drives must stay off until power on.
    BootStaysPoweredOff,
    /// The hardware e-stop (the servo controller's input) is pressed mid-motion.
    HardwareEstop,
    /// Software presses the e-stop over iceoryx2, then tries to release it and to enable.
    IpcCannotReleaseEstop,
    /// The whole job through a recorded machine's late wake-ups.
    JitterTrace,
    /// The tibia slips 0.5 mm (into the burr, 0.2° turn) during the finishing pass.
    BoneSlip05Finishing,
    /// The tibia slips 1 mm during the finishing pass.
    BoneSlip1Finishing,
    /// The tibia slips 3 mm during the finishing pass.
    BoneSlip3Finishing,
    /// The tibia is knocked 0.5 mm during a rapid.
    BoneSlip05Rapid,
    /// The tibia is knocked 1 mm during a rapid.
    BoneSlip1Rapid,
    /// The tibia is knocked 3 mm during a rapid.
    BoneSlip3Rapid,
    /// The tibia creeps 0.1 mm/s into the burr.
    BoneCreep,
    /// The bone-motion monitor delivers nothing for 0.5 s.
    BoneMonitorDropout,
    /// The bone-motion monitor reports a false 0.5 mm for 20 ms.
    BoneMonitorNoiseSpike,
}

impl Fault {
    /// Every fault, in the campaign's order.
    pub const ALL: [Fault; 37] = [
        Fault::RegistrationProcessKilled,
        Fault::ReRegistrationNewPublisher,
        Fault::RegistrationSupervisorHung,
        Fault::NewRegistration,
        Fault::CorruptRegistration,
        Fault::NanRegistration,
        Fault::ForceSensorStale,
        Fault::ForceSensorDisconnected,
        Fault::ForceSpike,
        Fault::SerialCrcBurst,
        Fault::RobotLinkTimeout,
        Fault::JointLimit,
        Fault::WorkspaceBoundary,
        Fault::LoopOverruns,
        Fault::EmergencyStop,
        Fault::EnablingReleasedInJog,
        Fault::UnreachablePlan,
        Fault::BadPlane,
        Fault::EncoderOffset,
        Fault::FrozenFeedback,
        Fault::ServoLagSpike,
        Fault::JointDrift,
        Fault::MissingConstraint,
        Fault::SigtermMidCut,
        Fault::BootStaysPoweredOff,
        Fault::HardwareEstop,
        Fault::IpcCannotReleaseEstop,
        Fault::JitterTrace,
        Fault::BoneSlip05Finishing,
        Fault::BoneSlip1Finishing,
        Fault::BoneSlip3Finishing,
        Fault::BoneSlip05Rapid,
        Fault::BoneSlip1Rapid,
        Fault::BoneSlip3Rapid,
        Fault::BoneCreep,
        Fault::BoneMonitorDropout,
        Fault::BoneMonitorNoiseSpike,
    ];

    /// Stable name (the `"fault"` field of the JSON).
    pub fn name(self) -> &'static str {
        match self {
            Fault::RegistrationProcessKilled => "registration_process_killed",
            Fault::ReRegistrationNewPublisher => "re_registration_new_publisher",
            Fault::RegistrationSupervisorHung => "registration_supervisor_hung",
            Fault::NewRegistration => "new_registration",
            Fault::CorruptRegistration => "corrupt_registration",
            Fault::NanRegistration => "nan_registration",
            Fault::ForceSensorStale => "force_sensor_stale",
            Fault::ForceSensorDisconnected => "force_sensor_disconnected",
            Fault::ForceSpike => "force_spike",
            Fault::SerialCrcBurst => "serial_crc_burst",
            Fault::RobotLinkTimeout => "robot_link_timeout",
            Fault::JointLimit => "joint_limit",
            Fault::WorkspaceBoundary => "workspace_boundary",
            Fault::LoopOverruns => "loop_overruns",
            Fault::EmergencyStop => "emergency_stop",
            Fault::EnablingReleasedInJog => "enabling_released_in_jog",
            Fault::UnreachablePlan => "unreachable_plan",
            Fault::BadPlane => "bad_plane",
            Fault::EncoderOffset => "encoder_offset",
            Fault::FrozenFeedback => "frozen_feedback",
            Fault::ServoLagSpike => "servo_lag_spike",
            Fault::JointDrift => "joint_drift",
            Fault::MissingConstraint => "missing_constraint",
            Fault::SigtermMidCut => "sigterm_mid_cut",
            Fault::BootStaysPoweredOff => "boot_stays_powered_off",
            Fault::HardwareEstop => "hardware_estop",
            Fault::IpcCannotReleaseEstop => "ipc_cannot_release_estop",
            Fault::JitterTrace => "jitter_trace",
            Fault::BoneSlip05Finishing => "bone_slip_0_5mm_finishing",
            Fault::BoneSlip1Finishing => "bone_slip_1mm_finishing",
            Fault::BoneSlip3Finishing => "bone_slip_3mm_finishing",
            Fault::BoneSlip05Rapid => "bone_slip_0_5mm_rapid",
            Fault::BoneSlip1Rapid => "bone_slip_1mm_rapid",
            Fault::BoneSlip3Rapid => "bone_slip_3mm_rapid",
            Fault::BoneCreep => "bone_creep",
            Fault::BoneMonitorDropout => "bone_monitor_dropout",
            Fault::BoneMonitorNoiseSpike => "bone_monitor_noise_spike",
        }
    }

    /// The fault of a name.
    pub fn from_name(name: &str) -> Option<Fault> {
        Fault::ALL.into_iter().find(|f| f.name() == name)
    }

    /// What is injected, in words.
    pub fn describe(self) -> &'static str {
        match self {
            Fault::RegistrationProcessKilled => "tka-register killed (SIGKILL) mid-cut",
            Fault::ReRegistrationNewPublisher => {
                "tka-register stopped mid-cut, a second one publishes a registration 3 mm off"
            }
            Fault::RegistrationSupervisorHung => "the registration supervisor thread hangs mid-cut",
            Fault::NewRegistration => "a new registration (1 mm off) published mid-cut",
            Fault::CorruptRegistration => "a registration message with one bit flipped",
            Fault::NanRegistration => "a registration message holding NaN, checksum valid",
            Fault::ForceSensorStale => "force sensor samples stop",
            Fault::ForceSensorDisconnected => "force sensor link gone",
            Fault::ForceSpike => "force spike of 60 N for 20 ms",
            Fault::SerialCrcBurst => "5 corrupted servo state frames in a row",
            Fault::RobotLinkTimeout => "robot link silent both ways",
            Fault::JointLimit => "jog pushed toward a joint limit",
            Fault::WorkspaceBoundary => "jog pushed toward the workspace boundary",
            Fault::LoopOverruns => "30 cycles overrunning by 1.5 ms",
            Fault::EmergencyStop => "emergency stop pressed",
            Fault::EnablingReleasedInJog => "enabling device released while jogging",
            Fault::UnreachablePlan => "registration places the plan beyond the arm's reach",
            Fault::BadPlane => "plan file with a non-unit plane normal",
            Fault::EncoderOffset => "a joint encoder reads 0.2° off mid-cut",
            Fault::FrozenFeedback => "the servo repeats its last state (clock included)",
            Fault::ServoLagSpike => "the servo applies commands 100 ms late for 0.5 s",
            Fault::JointDrift => "a joint drifts; its servo settles 0.3 mm into the plane",
            Fault::MissingConstraint => "the planner's trajectory has no cut constraints",
            Fault::SigtermMidCut => "SIGTERM to the controller mid-cut",
            Fault::BootStaysPoweredOff => "boot with registration and plan ready, start pressed",
            Fault::HardwareEstop => "the e-stop wired to the servo controller pressed",
            Fault::IpcCannotReleaseEstop => {
                "e-stop pressed over iceoryx2, then release and enable tried"
            }
            Fault::JitterTrace => "the whole job replaying this machine's wake-up lateness",
            Fault::BoneSlip05Finishing => "the tibia slips 0.5 mm into the burr mid-finishing",
            Fault::BoneSlip1Finishing => "the tibia slips 1 mm into the burr mid-finishing",
            Fault::BoneSlip3Finishing => "the tibia slips 3 mm into the burr mid-finishing",
            Fault::BoneSlip05Rapid => "the tibia is knocked 0.5 mm during a rapid",
            Fault::BoneSlip1Rapid => "the tibia is knocked 1 mm during a rapid",
            Fault::BoneSlip3Rapid => "the tibia is knocked 3 mm during a rapid",
            Fault::BoneCreep => "the tibia creeps 0.1 mm/s into the burr",
            Fault::BoneMonitorDropout => "the bone-motion monitor delivers nothing for 0.5 s",
            Fault::BoneMonitorNoiseSpike => "the bone-motion monitor reads a false 0.5 mm, 20 ms",
        }
    }
}

/// How to run the campaign.
#[derive(Debug, Clone)]
pub struct CampaignOptions {
    /// The tibia's plan (one plane): every scenario cuts or jogs over it.
    pub tibia_plan: PathBuf,
    /// The `tka-register` executable (the killed-process scenario starts it).
    pub register_exe: Option<PathBuf>,
    /// Scratch folder (the digitized case, logs, the bad plan).
    pub work_dir: PathBuf,
    /// The simulated hardware.
    pub hardware: HardwareParams,
    /// Control rate, Hz.
    pub rate_hz: f64,
    /// Seed of the arm's and the sensor's noise and of the digitizer.
    pub seed: u64,
    /// The wake-up lateness trace the jitter scenario replays (`wakeup_floor --trace`).
    pub lateness_trace: PathBuf,
}

impl CampaignOptions {
    /// The bundled tibia plan under `data_dir` (the repository's `data/`), scratch in
    /// `work_dir`, 1 kHz, default hardware.
    pub fn new(data_dir: &Path, work_dir: &Path) -> CampaignOptions {
        CampaignOptions {
            tibia_plan: data_dir.join("plans").join("tibia.toml"),
            register_exe: None,
            work_dir: work_dir.to_path_buf(),
            hardware: HardwareParams::default(),
            rate_hz: 1000.0,
            seed: 1,
            lateness_trace: data_dir.join("timing").join("wakeup_floor_2vcpu_60s.txt"),
        }
    }
}

/// The campaign: the tibia voxelised once, shared by every scenario (`Sync`: tests run the
/// scenarios on parallel threads).
#[derive(Debug)]
pub struct Campaign {
    /// The options.
    pub opts: CampaignOptions,
    /// The tibia in the theatre.
    pub theatre: Theatre,
    /// Where the tibia lies (the plan's default placement; registered exactly in process).
    pub true_pose: Isometry3<f64>,
    /// Index of the finishing layer of the tibial plane (the one on the plane).
    pub finishing_layer: usize,
    /// The plan's feed, m/s.
    pub feed_m_s: f64,
    /// The tibia's trajectory for the exact registration (what the in-process controller
    /// follows: planning is deterministic); its `registration_id` is that registration's.
    pub nominal: PlannedBone,
}

impl Campaign {
    /// Loads the tibia's plan and voxelises the bone (about a quarter of a second).
    pub fn new(opts: CampaignOptions) -> Result<Campaign, Error> {
        let mut theatre = Theatre::load(
            &[opts.tibia_plan.as_path()],
            opts.rate_hz,
            opts.hardware.clone(),
        )?;
        // Keep the in-process logs small: every cycle the gate did not simply pass is logged
        // anyway; of the others, one in a thousand.
        theatre.config.telemetry_every = 1000;
        let tb = &theatre.bones[0];
        let true_pose = tb.plan.plan.default_robot_from_ct;
        let id = GivenRegistration::exact(Bone::Tibia, true_pose).id(tb.plan.model_id());
        let planned = plan_bone(&tb.plan, &Puma560::corke(), &true_pose, id)
            .map_err(|f| Error::Setup(format!("{}: {}", opts.tibia_plan.display(), f.message)))?;
        let finishing_layer = planned
            .trajectory
            .segments()
            .iter()
            .filter(|s| s.plane == 0 && s.kind.in_material())
            .map(|s| s.layer)
            .max()
            .unwrap_or(0);
        let feed_m_s = tb.plan.plan.cutting.feed_m_s;
        Ok(Campaign {
            opts,
            theatre,
            true_pose,
            finishing_layer,
            feed_m_s,
            nominal: planned,
        })
    }

    /// Runs one scenario. Errors are set-up failures (a missing executable, a file that cannot
    /// be written); a fault the controller handles badly is a result that did not pass.
    pub fn run(&self, fault: Fault) -> Result<FaultResult, Error> {
        let wall = Instant::now();
        let mut r = match fault {
            Fault::RegistrationProcessKilled => ipc::registration_process_killed(self),
            Fault::ReRegistrationNewPublisher => ipc::re_registration_new_publisher(self),
            Fault::RegistrationSupervisorHung => ipc::registration_supervisor_hung(self),
            Fault::NewRegistration => cutting::new_registration(self),
            Fault::CorruptRegistration => cutting::corrupt_registration(self),
            Fault::NanRegistration => cutting::nan_registration(self),
            Fault::ForceSensorStale => cutting::force_sensor_stale(self),
            Fault::ForceSensorDisconnected => cutting::force_sensor_disconnected(self),
            Fault::ForceSpike => cutting::force_spike(self),
            Fault::SerialCrcBurst => serial::crc_burst(self),
            Fault::RobotLinkTimeout => cutting::robot_link_timeout(self),
            Fault::JointLimit => jog::joint_limit(self),
            Fault::WorkspaceBoundary => jog::workspace_boundary(self),
            Fault::LoopOverruns => cutting::loop_overruns(self),
            Fault::EmergencyStop => cutting::emergency_stop(self),
            Fault::EnablingReleasedInJog => jog::enabling_released(self),
            Fault::UnreachablePlan => refusal::unreachable_plan(self),
            Fault::BadPlane => refusal::bad_plane(self),
            Fault::EncoderOffset => measured::encoder_offset(self),
            Fault::FrozenFeedback => measured::frozen_feedback(self),
            Fault::ServoLagSpike => measured::servo_lag_spike(self),
            Fault::JointDrift => measured::joint_drift(self),
            Fault::MissingConstraint => measured::missing_constraint(self),
            Fault::SigtermMidCut => stops::sigterm_mid_cut(self),
            Fault::BootStaysPoweredOff => stops::boot_stays_powered_off(self),
            Fault::HardwareEstop => inputs::hardware_estop(self),
            Fault::IpcCannotReleaseEstop => inputs::ipc_cannot_release_estop(self),
            Fault::JitterTrace => stops::jitter_trace(self),
            Fault::BoneSlip05Finishing
            | Fault::BoneSlip1Finishing
            | Fault::BoneSlip3Finishing
            | Fault::BoneSlip05Rapid
            | Fault::BoneSlip1Rapid
            | Fault::BoneSlip3Rapid
            | Fault::BoneCreep
            | Fault::BoneMonitorDropout
            | Fault::BoneMonitorNoiseSpike => bone_motion::scenario(self, fault),
        }?;
        r.wall_s = wall.elapsed().as_secs_f64();
        Ok(r)
    }

    /// Runs `faults` in order; a set-up error becomes a result that did not pass. `each` sees
    /// every result as it comes.
    pub fn run_all(
        &self,
        faults: &[Fault],
        mut each: impl FnMut(&FaultResult),
    ) -> Vec<FaultResult> {
        faults
            .iter()
            .map(|f| {
                let r = self
                    .run(*f)
                    .unwrap_or_else(|e| FaultResult::setup_failed(*f, &e.to_string()));
                each(&r);
                r
            })
            .collect()
    }

    /// The identity of the tibia's model file (what its registrations must carry).
    pub(crate) fn model_id(&self) -> registration::wire::ModelId {
        self.theatre.bones[0].plan.model_id()
    }

    /// The control period, s.
    pub(crate) fn period_s(&self) -> f64 {
        1.0 / self.theatre.config.rate_hz
    }

    /// A tibia controller on the campaign's configuration, for the scenarios that drive
    /// `run_loop` themselves: `planned` (if any) waits in its inbox, the exact registration
    /// at `pose` is published, and its telemetry comes out of [`Wired::telemetry`].
    pub(crate) fn wire_controller(
        &self,
        pose: &Isometry3<f64>,
        planned: Option<PlannedBone>,
    ) -> Result<Wired, Error> {
        self.wire_controller_with(pose, planned, self.theatre.config.clone(), None)
    }

    /// [`wire_controller`](Self::wire_controller) with another configuration and an operator
    /// port (the channel stdin and the iceoryx2 operator service feed).
    pub(crate) fn wire_controller_with(
        &self,
        pose: &Isometry3<f64>,
        planned: Option<PlannedBone>,
        config: controller::app::ControllerConfig,
        operator: Option<controller::operator::OperatorPort>,
    ) -> Result<Wired, Error> {
        let mut wiring = Wiring::new(
            config,
            self.theatre.arm,
            vec![self.theatre.bones[0].plan.binding()],
        );
        if let Some(port) = operator {
            wiring = wiring.operator(port);
        }
        let wired = wiring.build().map_err(|e| Error::Setup(e.to_string()))?;
        if let Some(p) = planned {
            wired
                .send_planned(p)
                .map_err(|e| Error::Setup(e.to_string()))?;
        }
        let mut registrations = FixedRegistrations::new();
        registrations.publish(
            Bone::Tibia,
            GivenRegistration::exact(Bone::Tibia, *pose).message(self.model_id(), 1),
        );
        Ok(Wired {
            ctl: wired.ctl,
            registrations,
            telemetry: wired.telemetry,
            _planner: (wired.planned, wired.recycled),
        })
    }
}

/// A controller wired up by [`Campaign::wire_controller`]; the channels' far ends live as long
/// as it does, so the controller never sees them closed.
pub(crate) struct Wired {
    pub ctl: Controller,
    pub registrations: FixedRegistrations,
    pub telemetry: crossbeam_channel::Receiver<telemetry::Telemetry>,
    _planner: (
        crossbeam_channel::Sender<Box<PlannedBone>>,
        crossbeam_channel::Receiver<Box<PlannedBone>>,
    ),
}

impl Wired {
    /// Runs the loop under `probe` on a fresh stage of the campaign's true tibia, the arm at
    /// `q0`, for at most `max_s` of simulated time: the loop's report, the controller's log and
    /// the cut's evaluation.
    pub(crate) fn run_on_stage(
        mut self,
        c: &Campaign,
        q0: safety::Joints,
        probe: &mut probe::Probe<'_, FixedRegistrations>,
        max_s: f64,
    ) -> Result<StageRun, Error> {
        use controller::hw::ForceSensor as _;
        let mut stage = c.theatre.instantiate(&[c.true_pose], q0, c.opts.seed);
        stage
            .ft
            .tare()
            .map_err(|e| Error::Setup(format!("sensor tare: {e}")))?;
        let report = {
            let mut io = controller::app::Io {
                robot: &mut stage.arm,
                ft: &mut stage.ft,
                registrations: &mut self.registrations,
                bone_monitor: &mut stage.monitor,
            };
            let limits = controller::app::LoopLimits {
                duration_ns: Some((max_s * 1e9) as u64),
                ..Default::default()
            };
            controller::app::run_loop(
                &mut self.ctl,
                &mut controller::rt::StepClock::new(0),
                &mut io,
                limits,
                probe,
            )
        };
        let records: Vec<_> = self.telemetry.try_iter().collect();
        let log = verdict::Log::from_telemetry(&records, self.ctl.stop_reason());
        let bones = stage
            .world
            .borrow_mut()
            .evaluate(&crate::evaluate::EvalParams::default());
        Ok(StageRun { report, log, bones })
    }
}

/// What [`Wired::run_on_stage`] gives.
pub(crate) struct StageRun {
    pub report: controller::app::LoopReport,
    pub log: verdict::Log,
    pub bones: Vec<crate::evaluate::BoneReport>,
}

/// The results as two Markdown tables (so that `docs/faults.md` shows exactly what the command
/// printed): per fault, when it was injected, when the controller reacted, how, the stop time
/// and its bound, the deepest overcut, the bone removed outside the allowed prism and the
/// verdict; then the reason as the controller logged it. Failed checks follow.
pub fn table(results: &[FaultResult]) -> String {
    let ms = |v: Option<f64>| v.map_or("-".to_string(), |x| format!("{x:.1}"));
    let mut out = String::from(
        "| fault | injected | detected ms | reaction | stop ms | bound ms | overcut mm | outside mm³ | result |\n\
         | --- | --- | ---: | --- | ---: | ---: | ---: | ---: | --- |\n",
    );
    for r in results {
        out.push_str(&format!(
            "| {} | {} | {} | {} | {} | {} | {:.3} | {:.3} | {} |\n",
            r.fault,
            r.injected,
            ms(r.detected_ms),
            r.reaction,
            ms(r.stop_ms),
            ms(r.stop_bound_ms),
            r.max_overcut_mm,
            r.removed_outside_mm3,
            if r.passed { "pass" } else { "**FAIL**" }
        ));
    }
    out.push_str("\n| fault | reason in the log |\n| --- | --- |\n");
    for r in results {
        out.push_str(&format!(
            "| {} | {} |\n",
            r.fault,
            r.reason.replace('|', "/")
        ));
    }
    for r in results.iter().filter(|r| !r.passed) {
        out.push_str(&format!("\n{} failed:\n", r.fault));
        for c in r.checks.iter().filter(|c| !c.ok) {
            out.push_str(&format!("- {}: {}\n", c.check, c.detail));
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_are_unique_and_round_trip() {
        for f in Fault::ALL {
            assert_eq!(Fault::from_name(f.name()), Some(f));
            assert_eq!(
                Fault::ALL.iter().filter(|g| g.name() == f.name()).count(),
                1
            );
        }
        assert_eq!(Fault::from_name("no_such_fault"), None);
    }

    #[test]
    fn the_json_has_the_public_fields() {
        // FILE of `tka-sim faults --json FILE`: a list of objects with exactly these six
        // fields (a public contract), and more.
        let mut r = FaultResult::setup_failed(Fault::EmergencyStop, "because");
        r.stop_ms = Some(2.0);
        let v = serde_json::to_value(vec![r]).unwrap();
        let o = v[0].as_object().unwrap();
        assert_eq!(o["fault"], "emergency_stop");
        assert_eq!(o["passed"], false);
        assert_eq!(o["stop_ms"], 2.0);
        assert!(o["max_overcut_mm"].is_f64());
        assert!(o["removed_outside_mm3"].is_f64());
        assert!(o["reason"].as_str().unwrap().contains("because"));
        let none = serde_json::to_value(FaultResult::setup_failed(Fault::BadPlane, "x")).unwrap();
        assert!(none["stop_ms"].is_null(), "never at rest: null");
    }

    #[test]
    fn the_table_marks_failures_and_lists_their_checks() {
        let r = FaultResult::setup_failed(Fault::ForceSpike, "no plan");
        let t = table(&[r]);
        assert!(
            t.contains("| force_spike |") && t.contains("**FAIL**"),
            "{t}"
        );
        assert!(t.contains("- set-up: no plan"), "{t}");
    }
}
