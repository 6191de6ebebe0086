//! The arm is not its model: the simulated Puma 560's DH lengths, twists and joint offsets
//! differ from the nominal ones the controller keeps, by a seeded draw scaled so that the
//! nominal model's burr position error over the workspace around the knee has the world's
//! calibrated residual (RMS); its joints give under the cutting force (compliance) and have a
//! dead band (backlash). The simulated arm ([`crate::arm::SimArm`]) applies all three between
//! the joints its encoders measure and the burr; the controller never sees them. Past the
//! flange the burr bends across its axis under the same force, and the bone's fixation gives
//! under the force the burr puts on the bone (the world moves the bone).

use controller::kinematics::{IkOptions, Puma560};
use nalgebra::{Isometry3, Point3, Translation3, Vector3, Vector6};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};
use safety::Joints;

use super::ArmErrors;
use crate::arm::ArmTruth;
use crate::cutting::motion::Fixation;

/// How far around the reference joints the residual is measured, rad (±20°).
const WORKSPACE_RAD: f64 = 0.35;
/// Joint configurations the residual is measured on.
const SAMPLES: usize = 200;

/// RMS burr position difference of `a` and `b` over configurations within ±20° of `q_ref`
/// (a fixed, seeded sample), metres.
pub fn residual_rms_m(a: &Puma560, b: &Puma560, q_ref: &Joints) -> f64 {
    let mut rng = ChaCha8Rng::seed_from_u64(0x5a3);
    let mut sum = 0.0;
    for _ in 0..SAMPLES {
        let mut q = *q_ref;
        for qi in &mut q {
            let u: f64 = StandardNormal.sample(&mut rng);
            *qi += (u * 0.5).clamp(-1.0, 1.0) * WORKSPACE_RAD;
        }
        let d: Vector3<f64> = a.fk(&q).translation.vector - b.fk(&q).translation.vector;
        sum += d.norm_squared();
    }
    (sum / SAMPLES as f64).sqrt()
}

/// The true arm of a run: `nominal` with DH errors drawn from `seed` and scaled to the
/// residual `cfg.residual_rms_mm` around `q_ref`, and the compliance and backlash.
pub fn true_arm(nominal: &Puma560, cfg: &ArmErrors, q_ref: &Joints, seed: u64) -> ArmTruth {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    rng.set_stream(0xa53);
    let mut n = || -> f64 { StandardNormal.sample(&mut rng) };
    let draws: Vec<[f64; 4]> = (0..6).map(|_| [n(), n(), n(), n()]).collect();
    let make = |k: f64| {
        let mut links = *nominal.links();
        for (l, d) in links.iter_mut().zip(&draws) {
            l.a_m += k * d[0] * cfg.length_sigma_mm * 1e-3;
            l.d_m += k * d[1] * cfg.length_sigma_mm * 1e-3;
            l.alpha_rad += k * d[2] * cfg.twist_sigma_deg.to_radians();
            l.offset_rad += k * d[3] * cfg.joint_offset_sigma_deg.to_radians();
        }
        nominal.with_links(links)
    };
    // The residual is nearly linear in the errors' scale: two secant steps hit it.
    let target = cfg.residual_rms_mm * 1e-3;
    let mut k = 1.0;
    for _ in 0..3 {
        let r = residual_rms_m(&make(k), nominal, q_ref);
        if r <= 0.0 {
            break;
        }
        k *= target / r;
    }
    ArmTruth {
        kin: make(k),
        compliance_rad_per_nm: cfg.compliance_rad_per_nm,
        backlash_rad: cfg.backlash_deg.map(f64::to_radians),
        burr_compliance_m_per_n: cfg.burr_compliance_mm_per_n * 1e-3,
        fixation: (cfg.fixation_compliance_mm_per_n > 0.0).then(|| Fixation {
            stiffness_n_per_m: 1.0 / (cfg.fixation_compliance_mm_per_n * 1e-3),
            time_constant_s: crate::arm::COMPLIANCE_TAU_S,
        }),
    }
}

/// What the robot reads when its probe tip (the burr centre) touches `p_robot` (robot frame):
/// the true arm brings the tip there in the orientation the nominal model gives `q_ref`, the
/// encoders read its joints, and the nominal model turns them into a position. The
/// difference from `p_robot` is the arm's kinematic error there, the one a cut in that pose is
/// made with. `None` where no joints near the nominal solution reach `p_robot`.
pub fn robot_reading(
    truth: &ArmTruth,
    nominal: &Puma560,
    q_ref: &Joints,
    p_robot: &Point3<f64>,
) -> Option<Point3<f64>> {
    let target = Isometry3::from_parts(
        Translation3::from(p_robot.coords),
        nominal.fk(q_ref).rotation,
    );
    let q_nominal = nominal
        .ik_nearest(&target, q_ref, &IkOptions::default())
        .ok()?
        .q_rad;
    let q = reach(&truth.kin, &target, q_nominal)?;
    Some(Point3::from(nominal.fk(&q).translation.vector))
}

/// The robot as the digitizing instrument: the true arm `truth` touching points in the pose of
/// `q_ref` (where the session waits), the nominal model `nominal` reading them
/// ([`robot_reading`]). The first registration's points and landmarks and every
/// re-registration's points go through it when the world's digitizer is the robot.
#[derive(Debug, Clone, Copy)]
pub struct RobotReader {
    /// The arm as it is.
    pub truth: ArmTruth,
    /// The arm as the controller models it.
    pub nominal: Puma560,
    /// The pose whose orientation the probe keeps.
    pub q_ref: Joints,
}

impl RobotReader {
    /// What the robot reads at `p_robot`; the error names a point it cannot reach.
    pub fn read(&self, p_robot: &Point3<f64>) -> Result<Point3<f64>, String> {
        robot_reading(&self.truth, &self.nominal, &self.q_ref, p_robot).ok_or_else(|| {
            format!(
                "the robot cannot reach the point ({:.1}, {:.1}, {:.1}) mm to touch it",
                p_robot.x * 1e3,
                p_robot.y * 1e3,
                p_robot.z * 1e3
            )
        })
    }

    /// Every point of `points` as the robot reads it.
    pub fn read_all(&self, points: &mut [Point3<f64>]) -> Result<(), String> {
        for p in points {
            *p = self.read(p)?;
        }
        Ok(())
    }

    /// Every point and landmark of a digitized case as the robot reads it.
    pub fn read_case(&self, case: &mut crate::digitizer::DigitizedCase) -> Result<(), String> {
        self.read_all(&mut case.points_robot_m)?;
        for l in &mut case.landmarks {
            l.data_robot_m = self.read(&l.data_robot_m)?;
        }
        Ok(())
    }
}

/// Joints near `q` at which `kin` puts its tool at `target`: Newton steps on the geometric
/// Jacobian (`[v; ω]`, robot frame), to a nanometre; `None` if they do not get there.
fn reach(kin: &Puma560, target: &Isometry3<f64>, mut q: Joints) -> Option<Joints> {
    for _ in 0..12 {
        let pose = kin.fk(&q);
        let ep = target.translation.vector - pose.translation.vector;
        let eo = (target.rotation * pose.rotation.inverse()).scaled_axis();
        if ep.norm() < 1e-9 && eo.norm() < 1e-9 {
            return Some(q);
        }
        let e = Vector6::new(ep.x, ep.y, ep.z, eo.x, eo.y, eo.z);
        let dq = kin.jacobian(&q).lu().solve(&e)?;
        for (qi, d) in q.iter_mut().zip(dq.iter()) {
            *qi += d;
        }
    }
    None
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::realism::WorldErrors;

    #[test]
    fn the_drawn_arm_has_the_calibrated_residual() {
        let nominal = Puma560::corke();
        let q = [0.1, 0.8, -2.6, 0.2, 0.7, 0.1];
        let cfg = WorldErrors::realistic().arm;
        let t = true_arm(&nominal, &cfg, &q, 9);
        let r = residual_rms_m(&t.kin, &nominal, &q) * 1e3;
        assert!((r - cfg.residual_rms_mm).abs() < 0.01, "{r}");
        assert_ne!(true_arm(&nominal, &cfg, &q, 10).kin, t.kin);
        let none = ArmErrors {
            residual_rms_mm: 0.0,
            ..cfg
        };
        assert_eq!(
            residual_rms_m(&true_arm(&nominal, &none, &q, 9).kin, &nominal, &q),
            0.0
        );
    }
}
