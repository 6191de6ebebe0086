//! Step 3 of the cycle: the operator and the start-up — the controller's own preconditions of
//! each command (drives powered, Ready, the new registration's trajectory planned, the arm at
//! rest…), checked before the mode machine sees the command, and what a taken command does to
//! the job (start it, swap an accepted trajectory in, resume, reset a stop).
//!
//! Refusals of these preconditions are logged here; the mode machine's own are logged by
//! `Controller::feed`. Every reply's text is `'static` (no allocation on the loop).

use wire::Bone;

use super::Controller;
use crate::modes::{
    Event, JogMode, Mode, OperatorCommand, Outcome as ModeOutcome, Refusal, ShutdownCause,
    jog_allowed_from, start_allowed_from,
};
use crate::operator::{OperatorPort, Reply};
use crate::telemetry::Note;

/// A contact force at least this large when a jog starts is a load on the tool, not the
/// sensor's drift since its last bias (a few newtons at most), N: the bias is kept.
pub const JOG_LOADED_N: f64 = 10.0;

/// Operator commands handled per cycle at most (the rest wait for the next cycle).
const COMMANDS_PER_CYCLE: usize = 4;

/// Why a command that could start motion is not carried out once its sender stopped waiting.
const ABANDONED: &str = "not carried out: its sender stopped waiting for the answer";

/// Why `start` is refused while a bone's registration or its trajectory is missing.
const NOT_READY: &str = "not ready: a registration or its trajectory is missing";

/// Why Start and jog are refused before the operator powers the drives.
pub(super) const DRIVES_OFF: &str =
    "the drives are off since start-up: power on (`power on` or `reset`) first";

/// A `'static` text for a safety error (for operator replies, which must not allocate).
pub(super) fn safety_error_text(e: safety::SafetyError) -> &'static str {
    match e {
        safety::SafetyError::ResetRefused(r) => r.code(),
        safety::SafetyError::StopInProgress => "the stopping motion is still in progress",
        safety::SafetyError::TareRefused { problem } => problem,
        safety::SafetyError::InvalidConfig { field, .. } => field,
        safety::SafetyError::InvalidConstraint { problem } => problem,
        // `SafetyError` is `#[non_exhaustive]` (another crate): a wildcard is required.
        _ => "refused by the safety gate",
    }
}

impl Controller {
    /// The operator channel's commands of this cycle, each answered.
    pub(super) fn take_commands(&mut self, now_ns: u64) {
        for _ in 0..COMMANDS_PER_CYCLE {
            let Some(request) = self.operator.as_ref().and_then(OperatorPort::try_next) else {
                break;
            };
            let reply = if request.abandoned() && !request.command.only_stops() {
                self.refuse(now_ns, request.command, ABANDONED)
            } else {
                self.handle_command(now_ns, request.command)
            };
            if let Some(op) = &self.operator {
                op.reply(request.client, reply);
            }
        }
    }

    /// Boot → Idle once the servo and the sensor answer: the gate has had a valid measurement
    /// (after its first checks), the sensor's bias is taken with the tool free. The start-up
    /// latch stays: the drives are off until the operator powers them (`power on` or `reset`,
    /// docs/safety.md §1).
    pub(super) fn boot(&mut self, now_ns: u64) {
        if self.modes.mode() != Mode::Boot || !self.sensors.both_answered() || self.cycle < 3 {
            return;
        }
        if self.gate.tare(&self.sensors.wrench.sensor).is_ok() {
            self.feed(now_ns, Event::StartupComplete);
            if self.awaiting_power_on() {
                self.log
                    .note(now_ns, Note::DrivesOff, "awaiting power on", 0.0);
            }
        }
    }

    /// One operator command: the controller's preconditions, then the mode machine.
    pub(super) fn handle_command(&mut self, now_ns: u64, cmd: OperatorCommand) -> Reply {
        use OperatorCommand as Op;
        let shutting_down = self.modes.mode() == Mode::ShuttingDown;
        match cmd {
            Op::EnableHeld | Op::EnableReleased | Op::EStop | Op::EStopReleased => {
                if let Err(why) = self.inputs.command(cmd) {
                    return self.refuse(now_ns, cmd, why);
                }
            }
            Op::Quit => {
                self.request_shutdown(now_ns, ShutdownCause::Quit);
                return self.reply_mode(cmd);
            }
            // Shutting down, the mode machine refuses the rest ("the run is shutting down").
            Op::PowerOn
            | Op::Reset
            | Op::JogOn(_)
            | Op::JogOff
            | Op::Start
            | Op::Pause
            | Op::Resume
            | Op::Abort
            | Op::AcceptRegistration
                if shutting_down => {}
            Op::PowerOn => {
                return if self.awaiting_power_on() {
                    self.power_on(now_ns, cmd)
                } else {
                    self.refuse(now_ns, cmd, "the drives are already powered")
                };
            }
            Op::Reset
                if self.awaiting_power_on()
                    && !matches!(self.modes.mode(), Mode::ProtectiveStop | Mode::Fault) =>
            {
                return self.power_on(now_ns, cmd);
            }
            Op::JogOn(_) if self.awaiting_power_on() => {
                return self.refuse(now_ns, cmd, DRIVES_OFF);
            }
            Op::Reset if self.modes.mode() == Mode::ProtectiveStop => {
                return self.reset_stop(now_ns, cmd);
            }
            // Only for a start the mode machine will take: `start_job` puts the planned
            // trajectories in use and sets the job going. Run for a refused `start` (in Jog, a
            // stop, the cycle before Ready), it used up the trajectories — Ready was never
            // earned again — or, paused mid-job, turned the job into a joint move to the first
            // bone's start.
            Op::Start if start_allowed_from(self.modes.mode()) => {
                if let Err(why) = self.start_precondition() {
                    return self.refuse(now_ns, cmd, why);
                }
            }
            // Refused whatever the mode: say what is missing rather than the mode's name.
            Op::Start if self.modes.awaiting_acceptance().is_none() && !self.ready() => {
                return self.refuse(now_ns, cmd, NOT_READY);
            }
            Op::AcceptRegistration if self.modes.awaiting_acceptance().is_some() => {
                if let Err(why) = self.accept_registrations(now_ns) {
                    return self.refuse(now_ns, cmd, why);
                }
            }
            Op::JogOn(JogMode::InPlane) if self.jog_plane().is_none() => {
                return self.refuse(now_ns, cmd, "in-plane jog needs a registered plane");
            }
            // The plane comes from the newest registration's plan: not before it is accepted.
            Op::JogOn(JogMode::InPlane) if self.modes.awaiting_acceptance().is_some() => {
                return self.refuse(
                    now_ns,
                    cmd,
                    "a new registration must be accepted before in-plane jog",
                );
            }
            // A jog starts from rest, as `resume` does: entered while a pause still ramped the
            // job down along its path, it froze the ramp, and `jog off` let the job run on by
            // itself from wherever the jog had left the arm.
            Op::JogOn(_)
                if jog_allowed_from(self.modes.mode())
                    && (self.exec.moving(self.modes.mode()) || !self.arm_at_rest()) =>
            {
                return self.refuse(now_ns, cmd, "the arm is still coming to rest");
            }
            Op::JogOn(_) if jog_allowed_from(self.modes.mode()) => {
                // The bias is taken with the tool free, before the surgeon pushes; only for a
                // jog the mode machine will start (a refused command changes nothing), and
                // only from a fresh sample (a dead sensor's last one is no bias).
                if self.sensors.wrench_age > self.cfg.gate.freshness.wrench_max_age_cycles {
                    return self.refuse(now_ns, cmd, "the force sensor's last sample is stale");
                }
                // A tool loaded beyond what drift explains (the burr held against the bone
                // after a stop) keeps the bias it has: taken now, the load's release would
                // read as a pull and the jog would drive the burr back into the bone by
                // itself. With the old bias the load reads as the push it is, and the jog
                // backs the burr out along it.
                let sensor = &self.sensors.wrench.sensor;
                let model = self.gate.wrench_model();
                let load = model
                    .contact_tool(sensor, self.gate.released_pose())
                    .force_n
                    .norm();
                if model.is_tared() && load > JOG_LOADED_N {
                    self.log.note(now_ns, Note::JogBiasKept, "", load);
                } else if let Err(e) = self.gate.tare(sensor) {
                    return self.refuse(now_ns, cmd, safety_error_text(e));
                }
            }
            Op::Resume if !self.arm_at_rest() => {
                return self.refuse(now_ns, cmd, "the arm is still coming to rest");
            }
            Op::Resume
                if self.modes.mode() == Mode::Paused
                    && self.modes.awaiting_acceptance().is_none() =>
            {
                self.exec
                    .resume(&self.gate, &self.active, &self.arm, &self.cfg);
            }
            // No precondition of the controller's: the mode machine decides.
            Op::Start
            | Op::Pause
            | Op::Abort
            | Op::JogOff
            | Op::JogOn(_)
            | Op::Resume
            | Op::Reset
            | Op::AcceptRegistration => {}
        }
        match self.feed(now_ns, Event::Operator(cmd)) {
            ModeOutcome::Refused(r) => Reply {
                command: cmd,
                taken: false,
                text: r.why,
            },
            ModeOutcome::None | ModeOutcome::Transition(_) | ModeOutcome::Noted => {
                self.reply_mode(cmd)
            }
        }
    }

    /// The gate released no joint speed: the arm is at rest (what `resume` and `jog` start
    /// from).
    fn arm_at_rest(&self) -> bool {
        self.gate.released_qd().iter().all(|v| *v == 0.0)
    }

    /// Refuses `cmd` for `why`, in the log as the mode machine's refusals are.
    fn refuse(&mut self, now_ns: u64, cmd: OperatorCommand, why: &'static str) -> Reply {
        let refusal = Refusal {
            command: cmd,
            mode: self.modes.mode(),
            why,
        };
        self.log.refused(now_ns, refusal);
        Reply {
            command: cmd,
            taken: false,
            text: why,
        }
    }

    fn reply_mode(&self, cmd: OperatorCommand) -> Reply {
        Reply {
            command: cmd,
            taken: true,
            text: self.modes.mode().name(),
        }
    }

    /// Powers the drives after start-up (clears the gate's start-up latch).
    fn power_on(&mut self, now_ns: u64, cmd: OperatorCommand) -> Reply {
        match self.modes.mode() {
            Mode::Boot => return self.refuse(now_ns, cmd, "the start-up checks are not done"),
            Mode::Fault => {
                return self.refuse(now_ns, cmd, "a hardware fault is latched: reset it first");
            }
            Mode::Idle
            | Mode::Ready
            | Mode::Executing
            | Mode::Paused
            | Mode::Done
            | Mode::Jog
            | Mode::ProtectiveStop
            | Mode::ShuttingDown => {}
        }
        match self.gate.reset() {
            Ok(()) => {
                self.log.note(now_ns, Note::DrivesPowered, cmd.name(), 0.0);
                Reply {
                    command: cmd,
                    taken: true,
                    text: "drives powered",
                }
            }
            Err(e) => self.refuse(now_ns, cmd, safety_error_text(e)),
        }
    }

    /// A protective stop's reset: the gate decides (the cause must be gone); a stop while the
    /// drives were off since start-up (an e-stop in Idle) is powered on by its reset.
    fn reset_stop(&mut self, now_ns: u64, cmd: OperatorCommand) -> Reply {
        let was_off = self.awaiting_power_on();
        match self.gate.reset() {
            Ok(()) => {
                if was_off {
                    self.log.note(now_ns, Note::DrivesPowered, cmd.name(), 0.0);
                }
                // The transition's reset of the job's ramp is `feed`'s (`Cause::ResetAccepted`).
                self.feed(now_ns, Event::GateReset);
                self.reply_mode(cmd)
            }
            Err(e) => self.refuse(now_ns, cmd, safety_error_text(e)),
        }
    }

    /// Start: no registration waiting, Ready, the drives powered, a trajectory to start on
    /// (then the job starts).
    fn start_precondition(&mut self) -> Result<(), &'static str> {
        if self.modes.awaiting_acceptance().is_some() {
            return Err("a new registration must be accepted first (accept)");
        }
        if !self.ready() {
            return Err(NOT_READY);
        }
        if self.awaiting_power_on() {
            return Err(DRIVES_OFF);
        }
        if !self.start_job() {
            return Err("no trajectory to start");
        }
        Ok(())
    }

    /// `accept`: every bone whose newest registration is not the one in use goes in use — each
    /// needs its trajectory planned for that registration first. Mid-job the new trajectory
    /// goes in now (rejoining its layer); before Start, `start_job` takes it.
    fn accept_registrations(&mut self, now_ns: u64) -> Result<(), &'static str> {
        let mut waiting = heapless::Vec::<Bone, 2>::new();
        for b in self.intake.superseded() {
            let _ = waiting.push(b);
        }
        for b in &waiting {
            let latest = self.intake.slot(*b).latest.map(|r| r.id);
            if self.planned_registration(*b) != latest {
                return Err("the new registration's trajectory is not planned yet");
            }
        }
        let job = self.modes.job_active();
        for b in waiting {
            self.intake.accept(b);
            let id = self.intake.in_use(b).map_or(0, |r| r.id);
            self.log
                .note(now_ns, Note::RegistrationAccepted, b.name(), id as f64);
            if job {
                self.swap_in(b);
            }
        }
        Ok(())
    }

    /// Moves the planned trajectories of every bone into use and starts with the first bone
    /// (`ready()` holds: each is planned for the registration in use).
    fn start_job(&mut self) -> bool {
        self.intake.take_all_into_use();
        for b in self.order.clone() {
            self.swap_in(b);
        }
        let Some(first) = self.order.first().copied() else {
            return false;
        };
        let Some(p) = self.active[first.index()].as_deref() else {
            return false;
        };
        self.exec
            .start(first, p, self.gate.released_q(), &self.arm, &self.cfg);
        true
    }

    /// Puts the planned trajectory of `bone` in use; if the job is on that bone, rejoins the
    /// new trajectory at the start of the layer it was cutting.
    fn swap_in(&mut self, bone: Bone) {
        let i = bone.index();
        let Some(new) = self.planned[i].take() else {
            return;
        };
        if let Some(old) = self.active[i].replace(new) {
            self.recycle.hand_back(old);
        }
        if let Some(p) = self.active[i].as_deref() {
            let (pose, q) = (*self.gate.released_pose(), *self.gate.released_q());
            self.exec.retarget(bone, p, &pose, &q, &self.arm, &self.cfg);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::app::{ControllerConfig, Wiring};
    use crate::kinematics::Puma560;
    use crate::plan::{Tool, ToolKind};
    use crate::registration_intake::BoneBinding;
    use wire::ModelId;

    /// The wiring of a controller with no hardware behind it: only its command path is
    /// exercised.
    fn wiring() -> Wiring {
        let tool = Tool {
            kind: ToolKind::BallBurr,
            radius_m: 0.003,
            length_m: 0.006,
            flange_from_tool: nalgebra::Isometry3::translation(0.0, 0.0, 0.15),
        };
        let arm = Puma560::corke().with_tool(tool.flange_from_tool);
        let config = ControllerConfig::new(&arm, &tool, 1000.0).unwrap();
        let order = vec![BoneBinding::new(Bone::Tibia, ModelId::of_bytes(b"tibia"))];
        Wiring::new(config, arm, order)
            .inbox_capacity(1)
            .recycle_capacity(1)
            .discard_telemetry()
    }

    /// A controller in Boot with no hardware behind it.
    fn controller() -> Controller {
        wiring().build().unwrap().ctl
    }

    #[test]
    fn a_command_its_sender_gave_up_on_is_not_carried_out_unless_it_only_stops() {
        // Commands queued while the loop was starting up or stalled ran later, when their
        // sender had reported them "not answered": a late `start` or `resume` moves the arm
        // when nobody expects it. A late e-stop or pause is still carried out.
        let (port, client) = crate::operator::channel();
        let mut c = wiring().operator(port).build().unwrap().ctl;
        let long_ago = std::time::Instant::now()
            .checked_sub(crate::operator::ANSWER_TIMEOUT * 2)
            .expect("the machine has been up a second");
        for (cmd, sent) in [
            (OperatorCommand::PowerOn, long_ago),
            (OperatorCommand::PowerOn, std::time::Instant::now()),
            (OperatorCommand::EStop, long_ago),
        ] {
            assert!(client.send_at(cmd, sent));
        }
        c.take_commands(0);
        let replies: Vec<_> = std::iter::from_fn(|| client.try_reply()).collect();
        assert_eq!(replies.len(), 3, "{replies:?}");
        assert_eq!(refused(replies[0]), ABANDONED);
        assert_eq!(refused(replies[1]), "the start-up checks are not done");
        assert!(replies[2].taken, "{:?}", replies[2]);
        assert_ne!(replies[2].text, ABANDONED);
    }

    fn refused(r: Reply) -> &'static str {
        assert!(!r.taken, "{:?} was taken", r.command);
        r.text
    }

    #[test]
    fn before_start_up_ends_the_drives_stay_off_and_nothing_starts() {
        let mut c = controller();
        assert_eq!(c.mode(), Mode::Boot);
        assert!(c.awaiting_power_on());
        assert_eq!(
            refused(c.command(0, OperatorCommand::PowerOn)),
            "the start-up checks are not done"
        );
        assert_eq!(
            refused(c.command(0, OperatorCommand::Reset)),
            "the start-up checks are not done"
        );
        assert_eq!(
            refused(c.command(0, OperatorCommand::JogOn(JogMode::Free))),
            DRIVES_OFF
        );
        assert_eq!(
            refused(c.command(0, OperatorCommand::Start)),
            "not ready: a registration or its trajectory is missing"
        );
        assert_eq!(
            refused(c.command(0, OperatorCommand::AcceptRegistration)),
            "no new registration is waiting"
        );
        assert!(c.awaiting_power_on(), "still off");
    }

    #[test]
    fn quit_shuts_down_and_then_only_the_e_stop_is_taken() {
        let mut c = controller();
        let r = c.command(0, OperatorCommand::Quit);
        assert!(r.taken);
        assert_eq!(r.text, "shutting_down");
        assert_eq!(c.mode(), Mode::ShuttingDown);
        assert_eq!(c.shutdown_report().map(|s| s.cause), Some("quit"));
        for cmd in [
            OperatorCommand::Start,
            OperatorCommand::PowerOn,
            OperatorCommand::Reset,
            OperatorCommand::Resume,
            OperatorCommand::JogOn(JogMode::InPlane),
        ] {
            assert_eq!(
                refused(c.command(0, cmd)),
                "the run is shutting down",
                "{cmd:?}"
            );
        }
        assert!(c.command(0, OperatorCommand::EStop).taken);
        assert!(c.estop_pressed());
        assert!(
            c.command(0, OperatorCommand::Quit).taken,
            "a second quit changes nothing"
        );
        assert_eq!(c.mode(), Mode::ShuttingDown);
    }

    #[test]
    fn the_operator_source_takes_the_enabling_device_from_commands() {
        let mut c = controller();
        assert!(!c.enabling_held());
        assert!(c.command(0, OperatorCommand::EnableHeld).taken);
        assert!(c.enabling_held());
        assert!(c.command(0, OperatorCommand::EnableReleased).taken);
        assert!(!c.enabling_held());
    }
}
