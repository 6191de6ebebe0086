//! Recovery from a bone-motion stop, as the operating room does it (issue 15, "Recovery"):
//! once the gate has stopped for `bone_motion` and the arm is at rest, the surgeon digitizes a
//! few points on bone the plan keeps (not on what was or will be resected), the bone is
//! registered again from the registration in use (`registration::reregister`), the new
//! registration is published and planned, and the operator resets the stop, accepts the new
//! registration and resumes: the controller rejoins the job at the layer where it stopped.
//!
//! [`Recovery`] is the operating room's side, driven from the loop hooks of a simulated run
//! after every cycle; what re-registers and publishes is given to it: [`InProcess`] (the
//! library, published into the in-process registration source and planned here — the fault
//! campaign) or a `tka-register reregister … --publish` process (the surgery, over iceoryx2,
//! planned by the session's planner).

use crossbeam_channel::Sender;
use nalgebra::{Isometry3, Point3};
use registration::protocol::Options;
use registration::reregister::{QuickOptions, judge, reregister};
use registration::surface::Surface;
use registration::verdict::Criteria;
use registration::wire::{Bone, ModelId};
use safety::Reason;
use serde::Serialize;

use controller::app::{Controller, Io, PlannedBone, StepReport, plan_bone};
use controller::kinematics::Puma560;
use controller::modes::{Mode, OperatorCommand};
use controller::registration_intake::FixedRegistrations;

use super::faults::probe::REST_RAD_S;
use super::job::GivenRegistration;
use super::rig::TheatreBone;
use crate::arm::SimArm;
use crate::cutting::CutPlane;
use crate::digitizer::{DigitizedCase, Digitizer, DigitizerConfig};
use crate::error::Error;
use crate::ft::SimForceSensor;
use crate::monitor::SimBoneMonitor;

/// Points the surgeon digitizes for a quick re-registration.
pub const REREGISTRATION_POINTS: usize = 30;
/// How long the arm stands at rest before the surgeon starts, s (the stop is seen, the
/// digitizer picked up).
const REACTION_S: f64 = 0.5;
/// Bone the plan keeps: at least this far below every planned plane, m.
const KEPT_MARGIN_M: f64 = 2e-3;
/// How often the operator presses the next button while recovering, ns.
const PRESS_EVERY_NS: u64 = 50_000_000;
/// Candidates digitized per point kept (most of the accessible surface may be resected).
const CANDIDATES_PER_POINT: usize = 8;

/// One recovery, as measured.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct RecoveryReport {
    /// The bone that moved (the job's bone in progress when the gate stopped).
    pub bone: String,
    /// Simulated time of the stop for `bone_motion`, s.
    pub detected_at_s: f64,
    /// From the bone's motion event to `bone_motion` in the gate, ms (`None` when no event
    /// of the world's script had started: a false reading).
    pub detected_ms: Option<f64>,
    /// From the detection to the arm at rest (every joint below 1e-3 rad/s), ms.
    pub at_rest_ms: Option<f64>,
    /// The bone's true displacement at the planned planes' centres when re-digitized, mm.
    pub true_move_mm: f64,
    /// Its rotation, degrees.
    pub true_move_deg: f64,
    /// Points digitized (on bone the plan keeps).
    pub points: usize,
    /// The new registration's error at the planned planes' centres against the moved bone,
    /// mm (`None` until it is in).
    pub reregistration_error_mm: Option<f64>,
    /// The new registration's id.
    pub registration_id: Option<u64>,
    /// The operator's accept was taken.
    pub accepted: bool,
    /// Simulated time the job executed again, s.
    pub resumed_at_s: Option<f64>,
    /// Commands the controller refused on the way (text, once each).
    pub refusals: Vec<String>,
    /// Why the recovery did not complete, if it did not.
    pub failure: Option<String>,
}

/// What to re-register: the new points and the registration in use.
#[derive(Debug, Clone)]
pub struct ReregistrationRequest {
    /// The bone.
    pub bone: Bone,
    /// The digitized points, robot frame, m.
    pub points_robot_m: Vec<Point3<f64>>,
    /// The registration in use (`robot_from_ct`).
    pub previous_robot_from_ct: Isometry3<f64>,
}

/// Re-registers and publishes (with access to the run's registration source `S`).
pub type Reregistrar<'a, S> = dyn FnMut(&ReregistrationRequest, &mut S) -> Result<(), String> + 'a;

/// A bone as the recovery knows it: its world index, shape, planes and pose at registration.
#[derive(Debug, Clone)]
pub struct RecoveryBone {
    /// The bone.
    pub bone: Bone,
    /// Its index among the world's bones.
    pub index: usize,
    /// The synthetic bone (the digitizer's surface).
    pub shape: crate::bone::Anatomy,
    /// Its planned planes (CT frame).
    pub planes: Vec<CutPlane>,
    /// The planned planes' centres (CT frame): where registration errors are measured.
    pub targets_ct: Vec<Point3<f64>>,
    /// The bone's true pose before it moved.
    pub true_pose: Isometry3<f64>,
}

impl RecoveryBone {
    /// The theatre's bone `index` at `true_pose`.
    pub fn new(tb: &TheatreBone, index: usize, true_pose: Isometry3<f64>) -> Self {
        RecoveryBone {
            bone: tb.bone(),
            index,
            shape: tb.shape.clone(),
            planes: tb.voxels.maps().iter().map(|m| m.plane().clone()).collect(),
            targets_ct: controller::app::plane_centres_ct(&tb.plan.plan),
            true_pose,
        }
    }

    /// Digitizes `n` points on bone the plan keeps, with the bone at `robot_from_ct`.
    fn digitize(
        &self,
        robot_from_ct: &Isometry3<f64>,
        n: usize,
        cfg: &DigitizerConfig,
    ) -> Result<Vec<Point3<f64>>, String> {
        let cfg = DigitizerConfig {
            points: n * CANDIDATES_PER_POINT,
            outlier_fraction: 0.0,
            ..cfg.clone()
        };
        let case: DigitizedCase = Digitizer::new(&self.shape)
            .digitize(robot_from_ct, &cfg)
            .map_err(|e| e.to_string())?;
        let kept: Vec<Point3<f64>> = case
            .points_robot_m
            .iter()
            .zip(&case.surface_ct_m)
            .filter(|(_, s)| self.planes.iter().all(|p| p.height(s) <= -KEPT_MARGIN_M))
            .map(|(p, _)| *p)
            .take(n)
            .collect();
        if kept.len() < n {
            return Err(format!(
                "only {} of {} points on bone the plan keeps",
                kept.len(),
                n
            ));
        }
        Ok(kept)
    }

    /// Largest distance at the targets between two placements, m.
    fn error_at_targets(&self, a: &Isometry3<f64>, b: &Isometry3<f64>) -> f64 {
        self.targets_ct
            .iter()
            .map(|t| (a * t - b * t).norm())
            .fold(0.0, f64::max)
    }
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum State {
    /// Cutting; waiting for a bone-motion stop.
    Watching,
    /// Stopped for bone motion at `since`; waiting for the arm at rest and the surgeon.
    Stopped { bone: usize, since: u64 },
    /// The new registration is on its way (the one in use was `old`).
    Registering { bone: usize, old: Option<u64> },
    /// Reset, accept, resume.
    Operating { bone: usize },
    /// A recovery failed (its report says why): the operating room stops trying, the arm stays
    /// stopped.
    Failed,
}

/// The operating room's recovery from bone-motion stops, one after another.
#[derive(Debug)]
pub struct Recovery {
    bones: Vec<RecoveryBone>,
    digitizer: DigitizerConfig,
    /// The robot as the instrument, when it is (else the digitizer's points as they are).
    reader: Option<crate::realism::arm::RobotReader>,
    points: usize,
    state: State,
    last_press: u64,
    /// Every recovery so far (the last may be unfinished).
    pub reports: Vec<RecoveryReport>,
}

impl Recovery {
    /// Recovers `bones`, digitizing with `digitizer`'s noise (its seed varied per recovery).
    pub fn new(bones: Vec<RecoveryBone>, digitizer: DigitizerConfig) -> Self {
        Recovery {
            bones,
            digitizer,
            reader: None,
            points: REREGISTRATION_POINTS,
            state: State::Watching,
            last_press: 0,
            reports: Vec::new(),
        }
    }

    /// Re-digitizes with the robot as the instrument when `reader` is given: every point as
    /// the robot reads it through its own kinematic error, as the first registration's were.
    pub fn reading_with(mut self, reader: Option<crate::realism::arm::RobotReader>) -> Self {
        self.reader = reader;
        self
    }

    /// The re-registration's points for bone `bone` at `robot_from_ct`: as many as the
    /// recovery takes, on bone the plan keeps ([`RecoveryBone::digitize`]), as the instrument
    /// reads them.
    fn redigitize(
        &self,
        bone: usize,
        robot_from_ct: &Isometry3<f64>,
        cfg: &DigitizerConfig,
    ) -> Result<Vec<Point3<f64>>, String> {
        let b = self.bones.get(bone).ok_or("no such bone")?;
        let mut points = b.digitize(robot_from_ct, self.points, cfg)?;
        if let Some(reader) = &self.reader {
            reader.read_all(&mut points)?;
        }
        Ok(points)
    }

    /// A new registration is on its way (a run over processes paces its simulated time to the
    /// wall clock meanwhile, which the registration's publisher lives on).
    pub fn is_registering(&self) -> bool {
        matches!(self.state, State::Registering { .. })
    }

    fn report(&mut self) -> Option<&mut RecoveryReport> {
        self.reports.last_mut()
    }

    /// One cycle of the operating room. `reregister` re-registers and publishes.
    pub fn after_cycle<S>(
        &mut self,
        ctl: &mut Controller,
        io: &mut Io<'_, SimArm<Puma560>, SimForceSensor, S, SimBoneMonitor>,
        r: &StepReport,
        now: u64,
        reregister: &mut Reregistrar<'_, S>,
    ) {
        let at_rest = io
            .robot
            .servo()
            .truth()
            .qd_rad_s
            .iter()
            .all(|v| v.abs() <= REST_RAD_S);
        match self.state {
            State::Watching => {
                // A stale monitor too: the bone may have moved while nobody watched it.
                let watched = [Reason::BoneMotion, Reason::BoneMotionMonitorStale];
                let moved = watched
                    .iter()
                    .any(|w| r.decision.active.contains(*w) || r.decision.latched.contains(*w));
                let Some(bone) = ctl.progress().map(|p| p.0) else {
                    return;
                };
                let Some(i) = self.bones.iter().position(|b| b.bone == bone) else {
                    return;
                };
                if !moved {
                    return;
                }
                let world = io.robot.world().borrow();
                let event = world
                    .motion_events_started()
                    .into_iter()
                    .filter(|(e, _)| e.bone == bone.name())
                    .map(|(_, t)| t)
                    .filter(|t| *t <= now)
                    .max();
                self.reports.push(RecoveryReport {
                    bone: bone.name().into(),
                    detected_at_s: now as f64 * 1e-9,
                    detected_ms: event.map(|t| now.saturating_sub(t) as f64 * 1e-6),
                    ..RecoveryReport::default()
                });
                self.state = State::Stopped {
                    bone: i,
                    since: now,
                };
            }
            State::Stopped { bone, since } => {
                if !at_rest {
                    return;
                }
                let rest_ms = now.saturating_sub(since) as f64 * 1e-6;
                if let Some(rep) = self.report()
                    && rep.at_rest_ms.is_none()
                {
                    rep.at_rest_ms = Some(rest_ms);
                }
                let b = &self.bones[bone];
                // The surgeon starts once the arm stands still and the tracker sees the bone's
                // reference again, and first tightens the fixation (a creep stops).
                let blind = io.robot.world().borrow().monitor_faults(b.index, now).0;
                if (rest_ms * 1e-3) < REACTION_S || blind {
                    return;
                }
                io.robot.world().borrow_mut().refix_bone(b.index, now);
                let now_pose = io.robot.world().borrow().bone_displacement(b.index) * b.true_pose;
                let angle = (now_pose * b.true_pose.inverse()).rotation.angle();
                let true_move = b.error_at_targets(&now_pose, &b.true_pose);
                let seed = self
                    .digitizer
                    .seed
                    .wrapping_add(0x5eed * self.reports.len() as u64);
                let cfg = DigitizerConfig {
                    seed,
                    ..self.digitizer.clone()
                };
                let old = ctl.intake().in_use(b.bone).map(|u| (u.id, u.robot_from_ct));
                let points = self.redigitize(bone, &now_pose, &cfg);
                let bone_name = b.bone;
                let outcome = match (points, old) {
                    (Err(e), _) => Err(format!("digitizing: {e}")),
                    (Ok(_), None) => Err("no registration in use to start from".into()),
                    (Ok(points), Some((_, previous))) => {
                        let req = ReregistrationRequest {
                            bone: bone_name,
                            points_robot_m: points,
                            previous_robot_from_ct: previous,
                        };
                        let n = req.points_robot_m.len();
                        reregister(&req, io.registrations).map(|()| n)
                    }
                };
                let rep = self.reports.last_mut();
                match (outcome, rep) {
                    (Ok(n), Some(rep)) => {
                        rep.points = n;
                        rep.true_move_mm = true_move * 1e3;
                        rep.true_move_deg = angle.to_degrees();
                        self.state = State::Registering {
                            bone,
                            old: old.map(|o| o.0),
                        };
                    }
                    (Err(e), Some(rep)) => {
                        rep.true_move_mm = true_move * 1e3;
                        rep.true_move_deg = angle.to_degrees();
                        rep.failure = Some(e);
                        self.state = State::Failed;
                    }
                    (_, None) => self.state = State::Watching,
                }
            }
            State::Registering { bone, old } => {
                let b = &self.bones[bone];
                let Some(latest) = ctl.intake().slot(b.bone).latest else {
                    return;
                };
                if Some(latest.id) == old || ctl.planned_registration(b.bone) != Some(latest.id) {
                    return;
                }
                let world = io.robot.world().borrow();
                let now_pose = world.bone_displacement(b.index) * b.true_pose;
                drop(world);
                let err = b.error_at_targets(&latest.robot_from_ct, &now_pose);
                if let Some(rep) = self.report() {
                    rep.reregistration_error_mm = Some(err * 1e3);
                    rep.registration_id = Some(latest.id);
                }
                self.state = State::Operating { bone };
            }
            State::Failed => {}
            State::Operating { bone } => {
                if now.saturating_sub(self.last_press) < PRESS_EVERY_NS {
                    return;
                }
                self.last_press = now;
                let b = self.bones[bone].bone;
                let command = if r.mode == Mode::Executing {
                    if let Some(rep) = self.report() {
                        rep.resumed_at_s = Some(now as f64 * 1e-9);
                    }
                    self.state = State::Watching;
                    return;
                } else if ctl.awaiting_power_on() {
                    OperatorCommand::PowerOn
                } else if r.mode == Mode::ProtectiveStop {
                    OperatorCommand::Reset
                } else if ctl.awaiting_acceptance() == Some(b) {
                    OperatorCommand::AcceptRegistration
                } else if r.mode == Mode::Paused {
                    OperatorCommand::Resume
                } else {
                    return;
                };
                let reply = ctl.command(now, command);
                let Some(rep) = self.reports.last_mut() else {
                    return;
                };
                if command == OperatorCommand::AcceptRegistration && reply.taken {
                    rep.accepted = true;
                }
                if !reply.taken {
                    let text = format!("{}: {}", command.name(), reply.text);
                    if !rep.refusals.contains(&text) {
                        rep.refusals.push(text);
                    }
                }
            }
        }
    }
}

impl std::fmt::Debug for InProcess {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("InProcess")
            .field("bone", &self.plan.bone())
            .field("model_points", &self.surface.len())
            .field("sequence", &self.sequence)
            .finish_non_exhaustive()
    }
}

/// The library's quick re-registration, in process: judged, planned (sent to the loop's
/// inbox, as the session's planner does) and published into the fixed registrations.
pub struct InProcess {
    /// The model surface (the exact world's: the bone).
    pub surface: Surface,
    /// The plan's model identity.
    pub model: ModelId,
    /// The bone's plan.
    pub plan: controller::app::BonePlan,
    /// The planned planes' centres (CT frame): the verdict's targets.
    pub targets_ct: Vec<Point3<f64>>,
    /// The loop's inbox of planned bones.
    pub planned: Sender<Box<PlannedBone>>,
    /// Sequence of the next published registration.
    pub sequence: u64,
    /// Seed of the restarts.
    pub seed: u64,
}

impl InProcess {
    /// For `tb`, registering to its model file (`plan.model` with extension `ply`).
    pub fn new(
        tb: &TheatreBone,
        planned: Sender<Box<PlannedBone>>,
        seed: u64,
    ) -> Result<Self, Error> {
        let path = tb.plan.plan.model.with_extension("ply");
        let model = registration::io::read_model(&path).map_err(|e| Error::Setup(e.to_string()))?;
        let surface = Surface::new(&model).map_err(|e| Error::Setup(e.to_string()))?;
        Ok(InProcess {
            surface,
            model: tb.plan.model_id(),
            plan: tb.plan.clone(),
            targets_ct: controller::app::plane_centres_ct(&tb.plan.plan),
            planned,
            sequence: 2,
            seed,
        })
    }

    /// Re-registers `req`, plans and publishes it into `regs`.
    pub fn run(
        &mut self,
        req: &ReregistrationRequest,
        regs: &mut FixedRegistrations,
    ) -> Result<(), String> {
        let opts = QuickOptions::new(Options {
            seed: self.seed,
            model_error: None,
            ..Options::default()
        });
        let previous = req.previous_robot_from_ct.inverse();
        let rr = reregister(
            &self.surface,
            &req.points_robot_m,
            &previous,
            Some(&self.targets_ct),
            &opts,
        )
        .map_err(|e| format!("re-registration: {e}"))?;
        let verdict = judge(&rr, None, &Criteria::default(), &self.targets_ct, &opts);
        if !verdict.valid {
            return Err(format!(
                "re-registration refused: {}",
                verdict.reasons.join("; ")
            ));
        }
        let reg = &rr.registration;
        let given = GivenRegistration {
            bone: req.bone,
            robot_from_ct: reg.model_from_data.inverse(),
            rms_m: reg.rms,
            weakest_constraint: reg.diagnostics.weakest_constraint,
            predicted_tre_m: reg.diagnostics.max_predicted_tre(&self.targets_ct),
            inliers: reg.inliers as u32,
        };
        let msg = given.message(self.model, self.sequence);
        self.sequence += 1;
        let planned = plan_bone(
            &self.plan,
            &Puma560::corke(),
            &given.robot_from_ct,
            msg.registration_id(),
        )
        .map_err(|f| format!("planning the new registration: {}", f.message))?;
        self.planned
            .try_send(Box::new(planned))
            .map_err(|_| "the loop's inbox of planned bones is full".to_string())?;
        regs.publish(req.bone, msg);
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::bone::Anatomy;
    use crate::realism::arm::{RobotReader, true_arm};
    use nalgebra::Translation3;

    #[test]
    fn with_the_robot_as_the_instrument_the_re_registrations_points_are_what_it_reads() {
        let nominal = Puma560::corke().with_tool(Isometry3::translation(0.0, 0.0, 0.15));
        let q = [0.1, 0.8, -2.6, 0.2, 0.7, 0.1];
        let reader = RobotReader {
            truth: true_arm(
                &nominal,
                &crate::realism::WorldErrors::realistic().arm,
                &q,
                3,
            ),
            nominal,
            q_ref: q,
        };
        let bone = RecoveryBone {
            bone: Bone::Tibia,
            index: 0,
            shape: Anatomy::adult(Bone::Tibia),
            planes: Vec::new(),
            targets_ct: Vec::new(),
            true_pose: Isometry3::identity(),
        };
        // The bone where the arm reaches it, in the pose the reader keeps.
        let at = Isometry3::from_parts(
            Translation3::from(nominal.fk(&q).translation.vector),
            nalgebra::UnitQuaternion::identity(),
        );
        let cfg = DigitizerConfig {
            seed: 9,
            ..DigitizerConfig::default()
        };
        let faro = Recovery::new(vec![bone.clone()], cfg.clone());
        let robot = Recovery::new(vec![bone], cfg.clone()).reading_with(Some(reader));
        let by_faro = faro.redigitize(0, &at, &cfg).unwrap();
        let by_robot = robot.redigitize(0, &at, &cfg).unwrap();
        assert_eq!(by_faro.len(), REREGISTRATION_POINTS);
        let mut misread = Vec::new();
        for (f, r) in by_faro.iter().zip(&by_robot) {
            assert_eq!(*r, reader.read(f).unwrap());
            misread.push((r - f).norm());
        }
        // Off by the arm's kinematic error there (tenths of a millimetre), not by nothing.
        let rms = registration::stats::rms(&misread);
        assert!((0.02e-3..1.0e-3).contains(&rms), "{rms}");
    }
}
