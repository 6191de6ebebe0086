//! The Puma 560's joint servos as a plain model: setpoint in, joint state out, with tracking
//! lag, velocity and acceleration saturation, hard stops, brakes, encoder quantisation and
//! seeded noise. [`super::SimArm`] drives it as the robot backend; a serial-link peer emulator
//! can drive it directly.
//!
//! Per joint, with setpoint `q*`, feed-forward `qd*` and the true state (q, qd), the position
//! error taken at the end of each sub-step:
//! `v = clamp(qd* + kp (q* − q), ±qd_max)`, `qdd = clamp((v − qd)/tau, ±qdd_max)`.
//! In steady motion with feed-forward the joint tracks without error; without it, it lags by
//! `qd*/kp`. With the drives off the brakes stop each joint at `brake_deceleration`.

use controller::hw::DriveStatus;
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;
use safety::{DriveState, JOINTS, Joints};

/// Gear ratios of the Puma 560 (motor turns per joint turn), after Corke and
/// Armstrong-Hélouvry (1994), "A search for consensus among model parameters reported for the
/// PUMA 560 robot".
pub const PUMA560_GEAR_RATIO: Joints = [62.6111, 107.815, 53.7063, 76.0364, 71.923, 76.686];

/// Encoder counts per motor turn assumed for the Puma 560 (a 250-line quadrature encoder).
pub const PUMA560_COUNTS_PER_MOTOR_TURN: f64 = 1000.0;

/// Parameters of the joint servos. SI units.
#[derive(Debug, Clone, PartialEq)]
pub struct ServoParams {
    /// Position loop gain, 1/s (a ramp without feed-forward lags by qd/kp).
    pub kp_1_s: Joints,
    /// Time constant of the velocity loop, s.
    pub tau_s: Joints,
    /// Velocity saturation, rad/s.
    pub max_velocity_rad_s: Joints,
    /// Acceleration saturation, rad/s².
    pub max_acceleration_rad_s2: Joints,
    /// Deceleration of the brakes with the drives off, rad/s².
    pub brake_deceleration_rad_s2: Joints,
    /// Mechanical stops, lower, rad.
    pub hard_stop_min_rad: Joints,
    /// Mechanical stops, upper, rad.
    pub hard_stop_max_rad: Joints,
    /// One encoder count, rad (0 = no quantisation).
    pub encoder_resolution_rad: Joints,
    /// Standard deviation of the position measurement noise, in encoder counts (0 = none).
    pub encoder_noise_counts: f64,
    /// Time constant of the velocity estimate (filtered difference of measured positions), s.
    pub velocity_filter_s: f64,
    /// Longest integration step, s; longer steps are split.
    pub max_substep_s: f64,
}

impl ServoParams {
    /// A Puma 560 with servos of about 25 ms tracking bandwidth: stops of Corke's model, the
    /// encoder resolution from the gear ratios, and velocity and acceleration limits of the
    /// order of the Unimate's.
    pub fn puma560() -> Self {
        let deg = core::f64::consts::PI / 180.0;
        let limits = controller::kinematics::puma560_limits();
        let mut res = [0.0; JOINTS];
        for (r, g) in res.iter_mut().zip(PUMA560_GEAR_RATIO) {
            *r = 2.0 * core::f64::consts::PI / (PUMA560_COUNTS_PER_MOTOR_TURN * g);
        }
        Self {
            kp_1_s: [40.0; JOINTS],
            tau_s: [0.005; JOINTS],
            max_velocity_rad_s: [1.5, 1.5, 2.5, 5.0, 5.0, 8.0],
            max_acceleration_rad_s2: [8.0, 8.0, 12.0, 25.0, 25.0, 40.0],
            brake_deceleration_rad_s2: [20.0, 20.0, 30.0, 60.0, 60.0, 80.0],
            // The mechanical stops sit 2° beyond the joint limits of the arm model (Corke's
            // `qlim`, `controller::kinematics::JointLimits::puma560`).
            hard_stop_min_rad: core::array::from_fn(|j| limits.min_rad[j] - 2.0 * deg),
            hard_stop_max_rad: core::array::from_fn(|j| limits.max_rad[j] + 2.0 * deg),
            encoder_resolution_rad: res,
            encoder_noise_counts: 0.0,
            velocity_filter_s: 0.002,
            max_substep_s: 1e-3,
        }
    }
}

impl Default for ServoParams {
    fn default() -> Self {
        Self::puma560()
    }
}

/// The joints' state.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct JointState {
    /// Positions, rad.
    pub q_rad: Joints,
    /// Velocities, rad/s.
    pub qd_rad_s: Joints,
}

/// Faults the servo model can be given for the fault campaign.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum ServoFault {
    /// The joint does not move (a seized gearbox or a dead amplifier channel).
    Stalled(usize),
    /// The servo controller faults: drives off, brakes on, `fault` reported until cleared.
    DriveFault,
    /// The joint's encoder reads `offset_rad` more than the joint's true position from now on
    /// (a slipped encoder, a miscounted index): what the encoder reports and what the servo
    /// closes its loop on, so the servo drives the true joint `offset_rad` short of the
    /// setpoint while it reports the setpoint reached.
    EncoderOffset {
        /// The joint.
        joint: usize,
        /// The offset, rad.
        offset_rad: f64,
    },
    /// While powered the joint drifts at `rad_s` beyond what its servo commands (a failing
    /// amplifier, a dragging brake): the position loop fights it and settles `rad_s / kp`
    /// off the setpoint, which the encoder shows.
    Drift {
        /// The joint.
        joint: usize,
        /// The drift, rad/s.
        rad_s: f64,
    },
}

/// The joint servos of the arm.
#[derive(Debug, Clone)]
pub struct ServoModel {
    params: ServoParams,
    truth: JointState,
    measured: JointState,
    powered: bool,
    drive_fault: bool,
    stalled: [bool; JOINTS],
    encoder_offset: Joints,
    drift: Joints,
    rng: Option<ChaCha8Rng>,
}

impl ServoModel {
    /// Servos at rest at `q0_rad`, drives off and brakes on. `seed` enables measurement noise
    /// (when `params.encoder_noise_counts > 0`) from a seeded generator.
    pub fn new(params: ServoParams, q0_rad: Joints, seed: Option<u64>) -> Self {
        let mut model = Self {
            params,
            truth: JointState {
                q_rad: q0_rad,
                qd_rad_s: [0.0; JOINTS],
            },
            measured: JointState::default(),
            powered: false,
            drive_fault: false,
            stalled: [false; JOINTS],
            encoder_offset: [0.0; JOINTS],
            drift: [0.0; JOINTS],
            rng: seed.map(ChaCha8Rng::seed_from_u64),
        };
        model.measured.q_rad = model.measure_q();
        model
    }

    /// The parameters.
    pub fn params(&self) -> &ServoParams {
        &self.params
    }

    /// The true joint state (what moves the burr).
    pub fn truth(&self) -> &JointState {
        &self.truth
    }

    /// The joint state the encoders report: quantised, with noise, velocity estimated.
    pub fn measured(&self) -> &JointState {
        &self.measured
    }

    /// Drive status bits.
    pub fn status(&self) -> DriveStatus {
        DriveStatus {
            powered: self.powered,
            brakes_engaged: !self.powered,
            fault: self.drive_fault,
        }
    }

    /// Injects a fault.
    pub fn inject(&mut self, fault: ServoFault) {
        match fault {
            ServoFault::Stalled(j) => {
                if let Some(s) = self.stalled.get_mut(j) {
                    *s = true;
                }
            }
            ServoFault::DriveFault => {
                self.drive_fault = true;
                self.powered = false;
            }
            ServoFault::EncoderOffset { joint, offset_rad } => {
                if let Some(o) = self.encoder_offset.get_mut(joint) {
                    *o = offset_rad;
                }
                // The encoder reads the offset at once.
                self.measured.q_rad = self.measure_q();
            }
            ServoFault::Drift { joint, rad_s } => {
                if let Some(d) = self.drift.get_mut(joint) {
                    *d = rad_s;
                }
            }
        }
    }

    /// Clears all injected faults (an operator's reset).
    pub fn clear_faults(&mut self) {
        self.stalled = [false; JOINTS];
        self.drive_fault = false;
        self.encoder_offset = [0.0; JOINTS];
        self.drift = [0.0; JOINTS];
    }

    /// Advances the servos by `dt_s` towards setpoint `q_sp_rad` with velocity feed-forward
    /// `qd_ff_rad_s` (used with [`DriveState::Follow`] only; `Hold` holds `q_sp_rad`).
    /// Returns the measured state. Allocation-free.
    pub fn step(
        &mut self,
        q_sp_rad: &Joints,
        qd_ff_rad_s: &Joints,
        drive: DriveState,
        dt_s: f64,
    ) -> JointState {
        if !(dt_s.is_finite() && dt_s > 0.0) {
            return self.measured;
        }
        self.powered = !self.drive_fault && drive != DriveState::PowerOff;
        let n = (dt_s / self.params.max_substep_s).ceil().clamp(1.0, 1e6) as usize;
        let h = dt_s / n as f64;
        let q_before = self.measured.q_rad;
        for _ in 0..n {
            self.substep(q_sp_rad, qd_ff_rad_s, drive, h);
        }
        let q_meas = self.measure_q();
        let alpha = dt_s / (self.params.velocity_filter_s + dt_s);
        for j in 0..JOINTS {
            let raw = (q_meas[j] - q_before[j]) / dt_s;
            self.measured.qd_rad_s[j] += alpha * (raw - self.measured.qd_rad_s[j]);
        }
        self.measured.q_rad = q_meas;
        self.measured
    }

    fn substep(&mut self, q_sp: &Joints, qd_ff: &Joints, drive: DriveState, h: f64) {
        let p = &self.params;
        for j in 0..JOINTS {
            let (q, qd) = (self.truth.q_rad[j], self.truth.qd_rad_s[j]);
            if self.stalled[j] {
                self.truth.qd_rad_s[j] = 0.0;
                continue;
            }
            // A non-finite setpoint (never from the gate) is ignored: the joint holds.
            let (sp, ff_in) = if q_sp[j].is_finite() && qd_ff[j].is_finite() {
                (q_sp[j], qd_ff[j])
            } else {
                (q, 0.0)
            };
            let qdd = if self.powered {
                let ff = if drive == DriveState::Follow {
                    ff_in
                } else {
                    0.0
                };
                // Position error at the end of the step, as the state will be there, on the
                // encoder's reading (an encoder offset shifts what the loop holds).
                let q_enc = q + self.encoder_offset[j];
                let v = (ff + p.kp_1_s[j] * (sp - (q_enc + qd * h)))
                    .clamp(-p.max_velocity_rad_s[j], p.max_velocity_rad_s[j]);
                ((v - qd) / p.tau_s[j])
                    .clamp(-p.max_acceleration_rad_s2[j], p.max_acceleration_rad_s2[j])
            } else {
                // Brakes: decelerate to rest, without reversing.
                let d = p.brake_deceleration_rad_s2[j];
                if qd.abs() <= d * h {
                    -qd / h
                } else {
                    -qd.signum() * d
                }
            };
            let mut qd_new = qd + qdd * h;
            // A drift moves the joint on top of what the servo drives (its velocity state).
            let drift = if self.powered { self.drift[j] } else { 0.0 };
            let mut q_new = q + (qd_new + drift) * h;
            if q_new < p.hard_stop_min_rad[j] || q_new > p.hard_stop_max_rad[j] {
                q_new = q_new.clamp(p.hard_stop_min_rad[j], p.hard_stop_max_rad[j]);
                qd_new = 0.0;
            }
            self.truth.q_rad[j] = q_new;
            self.truth.qd_rad_s[j] = qd_new;
        }
    }

    fn measure_q(&mut self) -> Joints {
        let mut out = self.truth.q_rad;
        for (q, o) in out.iter_mut().zip(self.encoder_offset) {
            *q += o;
        }
        let sigma = self.params.encoder_noise_counts;
        for (j, q) in out.iter_mut().enumerate() {
            let res = self.params.encoder_resolution_rad[j];
            let noise = match (&mut self.rng, sigma > 0.0) {
                (Some(rng), true) => sigma * rng.sample::<f64, _>(StandardNormal),
                _ => 0.0,
            };
            if res > 0.0 {
                *q = (*q / res + noise).round() * res;
            }
        }
        out
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;

    pub(crate) fn ideal() -> ServoParams {
        ServoParams {
            encoder_resolution_rad: [0.0; JOINTS],
            hard_stop_min_rad: [-10.0; JOINTS],
            hard_stop_max_rad: [10.0; JOINTS],
            ..ServoParams::puma560()
        }
    }

    #[test]
    fn a_ramp_without_feed_forward_lags_by_qd_over_kp() {
        let mut s = ServoModel::new(ideal(), [0.0; JOINTS], None);
        let v = 0.2;
        let dt = 1e-3;
        for n in 1..=2000 {
            let t = f64::from(n) * dt;
            s.step(&[v * t; JOINTS], &[0.0; JOINTS], DriveState::Follow, dt);
        }
        let lag = v * 2.0 - s.truth().q_rad[0];
        assert!((lag - v / 40.0).abs() < 1e-6, "lag {lag}");
        // With feed-forward the lag vanishes.
        let mut s = ServoModel::new(ideal(), [0.0; JOINTS], None);
        for n in 1..=2000 {
            let t = f64::from(n) * dt;
            s.step(&[v * t; JOINTS], &[v; JOINTS], DriveState::Follow, dt);
        }
        assert!((v * 2.0 - s.truth().q_rad[0]).abs() < 1e-6);
    }

    #[test]
    fn velocity_and_acceleration_saturate() {
        let p = ideal();
        let mut s = ServoModel::new(p.clone(), [0.0; JOINTS], None);
        let mut prev = [0.0; JOINTS];
        let dt = 1e-3;
        let mut reached = [false; JOINTS];
        for _ in 0..3000 {
            s.step(&[5.0; JOINTS], &[0.0; JOINTS], DriveState::Follow, dt);
            for j in 0..JOINTS {
                let qd = s.truth().qd_rad_s[j];
                assert!(qd.abs() <= p.max_velocity_rad_s[j] + 1e-9);
                assert!(((qd - prev[j]) / dt).abs() <= p.max_acceleration_rad_s2[j] + 1e-6);
                reached[j] |= (qd - p.max_velocity_rad_s[j]).abs() < 1e-9;
                prev[j] = qd;
            }
        }
        assert_eq!(
            reached, [true; JOINTS],
            "each joint reaches its velocity limit"
        );
    }

    #[test]
    fn power_off_brakes_the_joints_to_rest_quickly() {
        let p = ideal();
        let mut s = ServoModel::new(p.clone(), [0.0; JOINTS], None);
        for _ in 0..1000 {
            s.step(&[5.0; JOINTS], &[0.0; JOINTS], DriveState::Follow, 1e-3);
        }
        assert!(s.truth().qd_rad_s[0] > 1.0);
        let mut stop_ms = 0;
        while s.truth().qd_rad_s.iter().any(|v| v.abs() > 0.0) {
            s.step(&[5.0; JOINTS], &[0.0; JOINTS], DriveState::PowerOff, 1e-3);
            stop_ms += 1;
            assert!(stop_ms < 200, "brakes take too long");
        }
        assert!(s.status().brakes_engaged && !s.status().powered);
        // The worst joint: 8 rad/s at 80 rad/s² → 100 ms.
        assert!(stop_ms <= 101, "{stop_ms} ms");
        let q = s.truth().q_rad;
        s.step(&[0.0; JOINTS], &[0.0; JOINTS], DriveState::PowerOff, 0.1);
        assert_eq!(q, s.truth().q_rad, "braked joints stay put");
    }

    #[test]
    fn encoders_quantise_and_noise_is_seeded() {
        let p = ServoParams {
            encoder_noise_counts: 0.7,
            ..ServoParams::puma560()
        };
        let res = p.encoder_resolution_rad;
        assert!((res[0] - 2.0 * core::f64::consts::PI / 62_611.1).abs() < 1e-12);
        let run = |seed| {
            let mut s = ServoModel::new(p.clone(), [0.1; JOINTS], Some(seed));
            (0..100)
                .map(|_| {
                    s.step(&[0.1; JOINTS], &[0.0; JOINTS], DriveState::Hold, 1e-3)
                        .q_rad
                })
                .collect::<Vec<_>>()
        };
        let a = run(7);
        assert_eq!(a, run(7), "same seed, same measurements");
        assert_ne!(a, run(8));
        for q in &a {
            for j in 0..JOINTS {
                let counts = q[j] / res[j];
                assert!((counts - counts.round()).abs() < 1e-6, "quantised");
                assert!((q[j] - 0.1).abs() < 5.0 * res[j], "noise of a few counts");
            }
        }
    }

    #[test]
    fn an_encoder_offset_moves_the_true_joint_while_the_encoder_reports_the_setpoint() {
        let mut s = ServoModel::new(ideal(), [0.3; JOINTS], None);
        for _ in 0..200 {
            s.step(&[0.3; JOINTS], &[0.0; JOINTS], DriveState::Hold, 1e-3);
        }
        let off = 0.2f64.to_radians();
        s.inject(ServoFault::EncoderOffset {
            joint: 1,
            offset_rad: off,
        });
        assert!(
            (s.measured().q_rad[1] - (0.3 + off)).abs() < 1e-9,
            "read at once"
        );
        for _ in 0..1000 {
            s.step(&[0.3; JOINTS], &[0.0; JOINTS], DriveState::Hold, 1e-3);
        }
        assert!(
            (s.measured().q_rad[1] - 0.3).abs() < 1e-6,
            "the loop holds the reading"
        );
        assert!(
            (s.truth().q_rad[1] - (0.3 - off)).abs() < 1e-6,
            "the joint is off"
        );
        assert!((s.truth().q_rad[0] - 0.3).abs() < 1e-9);
    }

    #[test]
    fn a_drift_settles_its_speed_over_kp_off_the_setpoint() {
        let mut s = ServoModel::new(ideal(), [0.3; JOINTS], None);
        s.inject(ServoFault::Drift {
            joint: 2,
            rad_s: -0.004,
        });
        for _ in 0..1000 {
            s.step(&[0.3; JOINTS], &[0.0; JOINTS], DriveState::Hold, 1e-3);
        }
        // The loop takes its error at the end of the step (h = 1 ms): it settles at
        // drift · (1 + kp h) / kp, 4 % beyond drift / kp.
        let off = s.measured().q_rad[2] - 0.3;
        let want = -0.004 * (1.0 + 40.0 * 1e-3) / 40.0;
        assert!((off - want).abs() < 1e-6, "{off} vs {want}");
    }

    #[test]
    fn faults_stall_a_joint_and_drop_the_drives() {
        let mut s = ServoModel::new(ideal(), [0.0; JOINTS], None);
        s.inject(ServoFault::Stalled(2));
        for _ in 0..500 {
            s.step(&[1.0; JOINTS], &[0.0; JOINTS], DriveState::Follow, 1e-3);
        }
        assert_eq!(s.truth().q_rad[2], 0.0);
        assert!(s.truth().q_rad[1] > 0.5);
        s.inject(ServoFault::DriveFault);
        s.step(&[1.0; JOINTS], &[0.0; JOINTS], DriveState::Follow, 1e-3);
        assert!(s.status().fault && !s.status().powered);
        s.clear_faults();
        s.step(&[1.0; JOINTS], &[0.0; JOINTS], DriveState::Follow, 1e-3);
        assert!(s.status().powered && !s.status().fault);
    }
}
