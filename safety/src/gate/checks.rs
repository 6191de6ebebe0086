//! The gate's condition checks: timing, finiteness, the joint measurement (freshness, limits,
//! tracking in millimetres at the burr, joint speeds), where the measured burr is against the
//! geometric limits, forces and the registration. Each returns the reasons it finds; none
//! depends on the requested setpoint.

use nalgebra::{Matrix3, Vector3};

use super::motion::Limit;
use super::{Gate, Geometry};
use crate::command::DriveState;
use crate::input::{GateInput, MotionContext};
use crate::reason::{Reason, ReasonSet};
use crate::types::{JOINTS, ToolKinematics};
use crate::volume::MAX_BONES;

/// The contact wrench the gate saw this cycle, and the cutting feed factor it implies.
#[derive(Debug, Clone, Copy)]
pub(super) struct ForceReading {
    pub force_n: f64,
    pub torque_nm: f64,
    /// Feed factor from the cutting-force slow-down band (1 outside cutting).
    pub slowdown: f64,
}

impl Gate {
    /// `dt` to use this cycle (the input's when valid, else the last valid one) and the
    /// timing reasons.
    pub(super) fn check_timing(&mut self, input: &GateInput<'_>) -> (f64, ReasonSet) {
        let mut r = ReasonSet::EMPTY;
        let t = &self.cfg.timing;
        let dt = input.dt_s;
        let mut ok = true;
        if !dt.is_finite() {
            r.insert(Reason::NonFiniteTime);
            ok = false;
        } else if dt < t.min_dt_s || dt > t.max_dt_s {
            r.insert(Reason::TimingInvalid);
            ok = false;
        }
        if let Some(c) = self.last_cycle
            && (input.cycle <= c || input.now_ns < self.last_now_ns)
        {
            r.insert(Reason::TimingInvalid);
            ok = false;
        }
        if ok {
            self.dt_last_s = dt;
        }
        (self.dt_last_s, r)
    }

    /// NaN/Inf in the request, the wrench or a present registration (the constraint's are
    /// [`Gate::check_geometry`]'s).
    pub(super) fn check_finite(&self, input: &GateInput<'_>) -> ReasonSet {
        let mut r = ReasonSet::EMPTY;
        let setpoint_ok = input
            .q_request_rad
            .iter()
            .chain(input.qd_request_rad_s.iter())
            .all(|v| v.is_finite());
        r.insert_if(!setpoint_ok, Reason::NonFiniteSetpoint);
        r.insert_if(!input.wrench_sensor.is_finite(), Reason::NonFiniteWrench);
        r.insert_if(
            input.registration.present && !input.registration.is_finite(),
            Reason::NonFiniteRegistration,
        );
        r
    }

    /// The cycle's geometric limits, each checked once: the cut constraint and the bone
    /// volumes that are finite and well formed, and a condition for each that is not (a bone
    /// volume is a constraint too: in motion, a broken one stops).
    pub(super) fn check_geometry<'a>(&self, input: &GateInput<'a>) -> (Geometry<'a>, ReasonSet) {
        let mut r = ReasonSet::EMPTY;
        let cut = input.context.constraint().filter(|c| {
            let fault = geometry_fault(c.is_finite(), || c.validity_problem());
            if let Some(f) = fault {
                r.insert(f);
            }
            fault.is_none()
        });
        let in_motion = input.context.is_motion();
        let bones = input.bone_volumes.map(|b| {
            b.filter(|v| {
                let fault = geometry_fault(v.is_finite(), || v.validity_problem());
                if let Some(f) = fault.filter(|_| in_motion) {
                    r.insert(f);
                }
                fault.is_none()
            })
        });
        (Geometry { cut, bones }, r)
    }

    /// The joint measurement: finite, fresh, inside the hard limits; initialises the gate from
    /// the first valid one; the tracking error per joint and, at the burr, in millimetres
    /// against the recently released path; and the measured joint speeds.
    pub(super) fn check_measurement<K: ToolKinematics + ?Sized>(
        &mut self,
        input: &GateInput<'_>,
        kin: &K,
    ) -> ReasonSet {
        let mut r = ReasonSet::EMPTY;
        let q = input.q_measured_rad;
        let qd = input.qd_measured_rad_s;
        let lim = &self.cfg.joints;
        self.measured_pose = None;
        self.tracking_m = None;
        self.measured_clearance_m = None;
        let finite = q.iter().chain(qd.iter()).all(|v| v.is_finite());
        let fresh = input.measured_age_cycles <= self.cfg.freshness.measurement_max_age_cycles;
        let in_range = (0..JOINTS).all(|j| q[j] >= lim.min_rad[j] && q[j] <= lim.max_rad[j]);
        r.insert_if(!finite, Reason::NonFiniteMeasurement);
        r.insert_if(!fresh, Reason::MeasurementStale);
        r.insert_if(finite && !in_range, Reason::JointPositionLimit);
        // A reading past the hard limits is still a reading: the arm is somewhere, and every
        // check of where it is and how it moves applies to it. (It cannot be where a released
        // setpoint is — those stay the margin inside the limits — so it trips the tracking
        // check, a category 0 stop, not the powered hold of the limit alone: a servo closing
        // its loop on a wrapped encoder must not be left powered and unwatched.)
        let usable = finite && fresh;
        self.measured_ok = usable && in_range;
        self.measured_still = usable
            && qd
                .iter()
                .all(|v| v.abs() <= self.cfg.measured.velocity_margin_rad_s);
        if self.measured_ok {
            self.q_measured = q;
        }
        if usable {
            let pose = kin.robot_from_tool(&q);
            if super::motion::pose_is_finite(&pose) {
                self.measured_pose = Some(pose);
            } else {
                r.insert(Reason::KinematicsFault);
            }
            // A runaway shows in the speed before the position: any joint faster than its
            // limit with the margin of the velocity estimate.
            let m = &self.cfg.measured;
            let fast = (0..JOINTS).any(|j| {
                qd[j].abs()
                    > lim.max_velocity_rad_s[j] * m.velocity_factor + m.velocity_margin_rad_s
            });
            r.insert_if(fast, Reason::MeasuredJointVelocity);
        }
        if !self.initialised {
            if let Some(pose) = self.measured_pose.filter(|_| self.measured_ok) {
                self.q_prev = q;
                self.v_prev = [0.0; JOINTS];
                self.pose_prev = pose;
                self.push_track(pose.translation.vector);
                self.initialised = true;
            }
            r.insert_if(!self.initialised, Reason::StartUp);
        } else if usable {
            // Powered, the drives must follow the command; powered off, the command follows the
            // arm, so the error is how far the arm moved in one cycle (it must be at rest to
            // reset).
            let off =
                (0..JOINTS).any(|j| (q[j] - self.q_prev[j]).abs() > self.cfg.tracking_error_rad[j]);
            r.insert_if(off, Reason::TrackingError);
            // At the burr: the measured centre against the path released over the window
            // (which absorbs the servo's latency along the path, not across it). Powered off,
            // the command follows the arm and the per-joint check above watches it.
            if let Some(pose) = self.measured_pose {
                let window = self.cfg.measured.tracking_window_cycles as usize;
                let e = self.track_distance(&pose.translation.vector, window);
                self.tracking_m = Some(e);
                r.insert_if(
                    self.drive_prev != DriveState::PowerOff
                        && e > self.cfg.measured.tracking_error_m,
                    Reason::TrackingError,
                );
            }
        }
        r
    }

    /// Where the measured burr is, in motion contexts: against the workspace box, the keep-out
    /// zones, the bone volumes and the cut constraint. A limit trips when the measured burr is
    /// beyond it by more than the measured tolerance — or, where the released setpoint itself is
    /// already that far beyond (jog drawing the burr back in), more than the tolerance further.
    pub(super) fn check_measured_position(
        &mut self,
        input: &GateInput<'_>,
        geo: &Geometry<'_>,
    ) -> ReasonSet {
        let mut r = ReasonSet::EMPTY;
        let Some(pose) = self.measured_pose else {
            return r;
        };
        if !(self.initialised && input.context.is_motion()) {
            return r;
        }
        let tol = self.cfg.measured.position_tolerance_m;
        let now = self.raw_clearances(&pose.translation.vector, geo);
        let least = now.min();
        self.measured_clearance_m = least.is_finite().then_some(least);
        // Within the tolerance of every limit: nothing to compare (the usual case).
        if least >= -tol {
            return r;
        }
        let was = self.raw_clearances(&self.pose_prev.translation.vector, geo);
        // Each zone and each bone against its own released clearance.
        for ((c, kind), (c_rel, _)) in now.each().zip(was.each()) {
            if c == f64::INFINITY {
                continue;
            }
            let reason = match kind {
                Limit::Workspace | Limit::KeepOut => Reason::MeasuredOutsideLimits,
                Limit::Plane | Limit::Boundary => Reason::MeasuredBeyondConstraint,
                Limit::Bone => Reason::MeasuredInBone,
            };
            // The tolerance about the released burr, or about the limit when the released burr
            // is inside it: continuous, so that a burr rising back in (a retreat from below a
            // moved plane) is not stopped where the released burr crosses the tolerance and
            // the measured one, a servo lag behind, has not yet.
            let threshold = c_rel.min(0.0) - tol;
            // NaN (not expected: the measurement is checked finite) counts as a violation.
            r.insert_if(c.is_nan() || c < threshold, reason);
        }
        r
    }

    /// Force freshness, tare, and the per-context force and torque limits on the contact
    /// wrench (bias and tool weight removed, at the last released pose).
    pub(super) fn check_forces(&self, input: &GateInput<'_>) -> (ForceReading, ReasonSet) {
        let mut r = ReasonSet::EMPTY;
        let mut reading = ForceReading {
            force_n: 0.0,
            torque_nm: 0.0,
            slowdown: 1.0,
        };
        if input.wrench_sensor.is_finite() {
            let c = self
                .wrench
                .contact_tool(&input.wrench_sensor, &self.pose_prev);
            reading.force_n = c.force_n.norm();
            reading.torque_nm = c.torque_nm.norm();
        }
        let ctx = input.context;
        if !ctx.is_motion() {
            return (reading, r);
        }
        r.insert_if(
            input.wrench_age_cycles > self.cfg.freshness.wrench_max_age_cycles,
            Reason::WrenchStale,
        );
        r.insert_if(!self.wrench.is_tared(), Reason::NotTared);
        if !input.wrench_sensor.is_finite() {
            return (reading, r);
        }
        let (f, t) = (reading.force_n, reading.torque_nm);
        let lim = &self.cfg.force;
        match ctx {
            MotionContext::Idle => {}
            MotionContext::Rapid => {
                r.insert_if(
                    f > lim.rapid_force_n || t > lim.rapid_torque_nm,
                    Reason::Collision,
                );
            }
            MotionContext::Cutting(_) | MotionContext::CuttingUnconstrained => {
                r.insert_if(
                    f > lim.cutting_stop_n || t > lim.cutting_torque_nm,
                    Reason::CuttingOverload,
                );
                if f > lim.cutting_slowdown_n {
                    let band = lim.cutting_stop_n - lim.cutting_slowdown_n;
                    let x = if band > 0.0 {
                        ((f - lim.cutting_slowdown_n) / band).min(1.0)
                    } else {
                        1.0
                    };
                    reading.slowdown = 1.0 - (1.0 - lim.cutting_min_scale) * x;
                }
            }
            MotionContext::Jog(_) => {
                r.insert_if(
                    f > lim.jog_force_n || t > lim.jog_torque_nm,
                    Reason::JogForceSpike,
                );
            }
        }
        (reading, r)
    }

    /// The registration, in contexts that need one: present, fresh, publisher alive, rigid,
    /// within the quality limits, and the same one since the cut started (and the one the
    /// constraint was built from).
    pub(super) fn check_registration(&mut self, input: &GateInput<'_>) -> ReasonSet {
        let mut r = ReasonSet::EMPTY;
        if !input.context.needs_registration() {
            self.reg_latch = [None; MAX_BONES];
            return r;
        }
        let reg = &input.registration;
        if !reg.present {
            r.insert(Reason::RegistrationMissing);
            return r;
        }
        if !reg.is_finite() {
            return r; // NonFiniteRegistration, from check_finite.
        }
        let lim = &self.cfg.registration;
        r.insert_if(
            reg.age_cycles > self.cfg.freshness.registration_max_age_cycles,
            Reason::RegistrationStale,
        );
        r.insert_if(!reg.publisher_alive, Reason::RegistrationPublisherLost);
        r.insert_if(
            !is_rigid(&reg.robot_from_ct, lim.rigidity_tolerance),
            Reason::RegistrationNotRigid,
        );
        r.insert_if(
            !(reg.rms_m >= 0.0
                && reg.rms_m <= lim.max_rms_m
                && reg.weakest_constraint >= lim.min_weakest_constraint
                && reg.predicted_tre_m >= 0.0
                && reg.predicted_tre_m <= lim.max_predicted_tre_m),
            Reason::RegistrationQuality,
        );
        if let Some(c) = input.context.constraint() {
            r.insert_if(c.registration_id != reg.id, Reason::RegistrationSuperseded);
        }
        // The same registration of this bone since its motion started (the job's next bone
        // has its own).
        let Some(latch) = self.reg_latch.get_mut(usize::from(reg.bone)) else {
            r.insert(Reason::RegistrationMissing);
            return r;
        };
        match *latch {
            Some(s) => r.insert_if(s != reg.id, Reason::RegistrationSuperseded),
            None => {
                if r.is_empty() {
                    *latch = Some(reg.id);
                }
            }
        }
        r
    }
}

impl Gate {
    /// The bone-motion monitor of the registration's bone, in contexts that need a
    /// registration (and, standing still with a registration, its displacement alone):
    /// fitted (when required), fresh, finite, and the bone's displacement since
    /// its registration within the threshold at the burr (the last released and the measured
    /// burr centre: where a moved plane matters) and at the bone's reference (the CT origin
    /// the registration places, so that a bone moving while the burr is far from it is seen
    /// before the next cut).
    pub(super) fn check_bone_motion(&self, input: &GateInput<'_>) -> ReasonSet {
        let mut r = ReasonSet::EMPTY;
        // Motion that relies on the registration needs a fresh reading; standing still with a
        // registration, a fresh reading that shows the bone moved is a condition too (so that
        // a stop raised first by the force sees it, and a reset waits for the new
        // registration), but a missing or stale one is not (the arm is not moving).
        let motion = input.context.needs_registration();
        if !motion && (input.context.is_motion() || !input.registration.present) {
            return r;
        }
        let lim = &self.cfg.bone_motion;
        let bone = usize::from(input.registration.bone);
        let Some(m) = input.bone_motion.get(bone) else {
            r.insert_if(motion && lim.required, Reason::BoneMotionMonitorMissing);
            return r;
        };
        if !m.fitted {
            r.insert_if(motion && lim.required, Reason::BoneMotionMonitorMissing);
            return r;
        }
        if m.age_cycles > lim.max_age_cycles {
            r.insert_if(motion, Reason::BoneMotionMonitorStale);
            return r;
        }
        if !m.is_finite() {
            r.insert(Reason::BoneMotion);
            return r;
        }
        let reference = input.registration.robot_from_ct.fixed_view::<3, 1>(0, 3);
        let mut worst = m.displacement_at_m(&self.pose_prev.translation.vector);
        if let Some(p) = self.measured_pose {
            worst = worst.max(m.displacement_at_m(&p.translation.vector));
        }
        if input.registration.present && input.registration.is_finite() {
            worst = worst.max(m.displacement_at_m(&reference.into_owned()));
        }
        // NaN (a finite reading cannot give one) counts as motion.
        r.insert_if(
            worst.is_nan() || worst > lim.max_displacement_m,
            Reason::BoneMotion,
        );
        r
    }
}

/// True when `m` is a rigid transform: orthonormal rotation with determinant +1 and last row
/// `0 0 0 1`, all within `tol`.
pub(crate) fn is_rigid(m: &nalgebra::Matrix4<f64>, tol: f64) -> bool {
    let rot: Matrix3<f64> = m.fixed_view::<3, 3>(0, 0).into_owned();
    let err = rot.transpose() * rot - Matrix3::identity();
    let ortho = err.iter().all(|e| e.abs() <= tol);
    let det = (rot.determinant() - 1.0).abs() <= tol;
    let row = m.fixed_view::<1, 4>(3, 0);
    let last = Vector3::new(row[0], row[1], row[2])
        .iter()
        .all(|e| e.abs() <= tol)
        && (row[3] - 1.0).abs() <= tol;
    ortho && det && last
}

/// What is wrong with a constraint or a bone volume, if anything. Its validity is asked of
/// finite values only (what `validity_problem` assumes).
fn geometry_fault(finite: bool, problem: impl FnOnce() -> Option<&'static str>) -> Option<Reason> {
    if !finite {
        Some(Reason::NonFiniteConstraint)
    } else {
        problem().map(|_| Reason::ConstraintInvalid)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Isometry3, Matrix4, Translation3, UnitQuaternion};

    #[test]
    fn rigidity_accepts_isometries_and_rejects_scale_shear_mirror() {
        let iso = Isometry3::from_parts(
            Translation3::new(0.1, -0.2, 0.3),
            UnitQuaternion::from_euler_angles(0.4, 1.0, -2.0),
        );
        let m = iso.to_homogeneous();
        assert!(is_rigid(&m, 1e-9));
        let mut scaled = m;
        scaled[(0, 0)] *= 1.001;
        assert!(!is_rigid(&scaled, 1e-6));
        let mirror = m * Matrix4::from_diagonal(&nalgebra::Vector4::new(-1.0, 1.0, 1.0, 1.0));
        assert!(!is_rigid(&mirror, 1e-6));
        let mut projective = m;
        projective[(3, 1)] = 0.01;
        assert!(!is_rigid(&projective, 1e-6));
    }
}
