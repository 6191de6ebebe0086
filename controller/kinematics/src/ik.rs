//! Analytic inverse kinematics of the Puma 560, all eight configurations, exactly as the
//! Robotics Toolbox solves it (`DHRobot.ikine_6s` with Paul and Zhang's closed form for the
//! arm, ZYZ Euler angles for the wrist), so the two agree to rounding, including the choice
//! the toolbox makes at a wrist singularity (joint 4 set to zero).

use core::f64::consts::PI;

use nalgebra::{Isometry3, Matrix3, Matrix4, Vector3};
use safety::Joints;

use super::Puma560;
use super::limits::wrap_pi;

/// One of the eight arm configurations, labelled like the toolbox: shoulder `l`eft/`r`ight,
/// elbow `u`p/`d`own, wrist `n`o flip/`f`lip.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Config {
    /// Left, up, no flip.
    Lun,
    /// Left, up, flip.
    Luf,
    /// Left, down, no flip.
    Ldn,
    /// Left, down, flip.
    Ldf,
    /// Right, up, no flip.
    Run,
    /// Right, up, flip.
    Ruf,
    /// Right, down, no flip.
    Rdn,
    /// Right, down, flip.
    Rdf,
}

impl Config {
    /// All eight, in the toolbox's order `lun, luf, ldn, ldf, run, ruf, rdn, rdf`.
    pub const ALL: [Config; 8] = [
        Config::Lun,
        Config::Luf,
        Config::Ldn,
        Config::Ldf,
        Config::Run,
        Config::Ruf,
        Config::Rdn,
        Config::Rdf,
    ];

    /// Position in [`Config::ALL`].
    pub fn index(self) -> usize {
        self as usize
    }

    /// The toolbox's three-letter label.
    pub fn label(self) -> &'static str {
        ["lun", "luf", "ldn", "ldf", "run", "ruf", "rdn", "rdf"][self.index()]
    }

    /// Parses a three-letter label (`"lun"` … `"rdf"`).
    pub fn from_label(s: &str) -> Option<Config> {
        Config::ALL.into_iter().find(|c| c.label() == s)
    }

    /// Shoulder on the left.
    pub fn left(self) -> bool {
        self.index() < 4
    }

    /// Elbow up.
    pub fn up(self) -> bool {
        self.index() % 4 < 2
    }

    /// Wrist flipped.
    pub fn flip(self) -> bool {
        self.index() % 2 == 1
    }
}

impl core::fmt::Display for Config {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.write_str(self.label())
    }
}

/// The analytic solutions of one pose, one slot per [`Config`] (`None` where the pose is out
/// of reach). Angles as the toolbox returns them: joints 1–3 in `[−π, π)`, joints 4–6 in
/// `(−π, π]`; limits are not applied.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct IkSolutions {
    /// Indexed by [`Config::index`].
    pub q_rad: [Option<Joints>; 8],
}

impl IkSolutions {
    /// The solution of one configuration.
    pub fn get(&self, c: Config) -> Option<Joints> {
        self.q_rad[c.index()]
    }

    /// The configurations that have a solution, with it.
    pub fn iter(&self) -> impl Iterator<Item = (Config, Joints)> + '_ {
        Config::ALL
            .into_iter()
            .filter_map(|c| self.get(c).map(|q| (c, q)))
    }

    /// Number of configurations with a solution.
    pub fn count(&self) -> usize {
        self.q_rad.iter().flatten().count()
    }
}

impl Puma560 {
    /// All eight analytic solutions for `robot_from_tool`.
    pub fn ik_all(&self, robot_from_tool: &Isometry3<f64>) -> IkSolutions {
        let (r, p) = self.flange_target(robot_from_tool);
        self.ik_all_rp(&r, &p)
    }

    /// All eight analytic solutions for `robot_from_tool` given as a homogeneous matrix (its
    /// rotation block must be orthonormal). Working on the matrix itself, without a quaternion
    /// round trip, reproduces the toolbox's choices at exact wrist singularities bit for bit.
    pub fn ik_all_matrix(&self, robot_from_tool: &Matrix4<f64>) -> IkSolutions {
        let (r, p) = self.flange_target_matrix(robot_from_tool);
        self.ik_all_rp(&r, &p)
    }

    fn ik_all_rp(&self, r: &Matrix3<f64>, p: &Vector3<f64>) -> IkSolutions {
        let mut out = IkSolutions::default();
        for left in [true, false] {
            let Some(sh) = self.shoulder(p, left) else {
                continue;
            };
            for up in [true, false] {
                let Some((arm, sc)) = self.elbow(&sh, left, up) else {
                    continue;
                };
                let r36 = self.r03_sc(&sc).transpose() * r;
                let (n, f) = self.wrist(&arm, &r36);
                let idx = (!left as usize) * 4 + (!up as usize) * 2;
                out.q_rad[idx] = Some(n);
                out.q_rad[idx + 1] = Some(f);
            }
        }
        out
    }

    /// The analytic solution of one configuration, `None` when out of reach.
    pub fn ik(&self, robot_from_tool: &Isometry3<f64>, config: Config) -> Option<Joints> {
        let (r, p) = self.flange_target(robot_from_tool);
        self.ik_rp(&r, &p, config)
    }

    /// The solution of one configuration for a flange target: the same arithmetic as that
    /// configuration's slot of [`Puma560::ik_all`], a quarter of its work.
    #[inline]
    pub(crate) fn ik_rp(
        &self,
        r: &Matrix3<f64>,
        p: &Vector3<f64>,
        config: Config,
    ) -> Option<Joints> {
        let sh = self.shoulder(p, config.left())?;
        let (arm, sc) = self.elbow(&sh, config.left(), config.up())?;
        let r36 = self.r03_sc(&sc).transpose() * r;
        let (n, f) = self.wrist(&arm, &r36);
        Some(if config.flip() { f } else { n })
    }

    /// `base_from_flange` of a tool target given as a matrix.
    fn flange_target_matrix(&self, robot_from_tool: &Matrix4<f64>) -> (Matrix3<f64>, Vector3<f64>) {
        let mut t = *robot_from_tool;
        if self.base_from_robot != Isometry3::identity() {
            t = self.base_from_robot.to_homogeneous() * t;
        }
        if self.tool_from_flange != Isometry3::identity() {
            t *= self.tool_from_flange.to_homogeneous();
        }
        (
            t.fixed_view::<3, 3>(0, 0).into_owned(),
            t.fixed_view::<3, 1>(0, 3).into_owned(),
        )
    }

    /// `base_from_flange` of a tool target, as rotation and position.
    #[inline]
    pub(crate) fn flange_target(
        &self,
        robot_from_tool: &Isometry3<f64>,
    ) -> (Matrix3<f64>, Vector3<f64>) {
        let t = self.base_from_robot * robot_from_tool * self.tool_from_flange;
        (
            *t.rotation.to_rotation_matrix().matrix(),
            t.translation.vector,
        )
    }

    /// Joint 1 for a wrist centre at `p` (base frame), after Paul and Zhang as the toolbox
    /// codes it, and what the elbow solutions share.
    #[inline]
    fn shoulder(&self, p: &Vector3<f64>, left: bool) -> Option<Shoulder> {
        let d1 = self.links[0].d_m;
        let d3 = self.links[2].d_m;
        let (px, py, pz) = (p.x, p.y, p.z - d1);
        // sqrt of the sum of squares, not hypot: the toolbox's rounding, so that its choices at
        // exact singularities are reproduced.
        let r = (px * px + py * py).sqrt();
        let asin = (d3 / r).asin();
        if !asin.is_finite() {
            return None;
        }
        let t1 = if left {
            py.atan2(px) + PI - asin
        } else {
            py.atan2(px) + asin
        };
        let (s1, c1) = t1.sin_cos();
        let v114 = px * c1 + py * s1;
        let t1w = wrap_pi(t1);
        let sc1 = if t1w == t1 { (s1, c1) } else { t1w.sin_cos() };
        Some(Shoulder {
            t1: t1w,
            sc1,
            v114,
            pz,
            rr: (v114 * v114 + pz * pz).sqrt(),
        })
    }

    /// Joints 2 and 3 for one elbow choice; the DH angles of joints 1–3 and their sines and
    /// cosines (for `R03`).
    #[inline]
    fn elbow(&self, sh: &Shoulder, left: bool, up: bool) -> Option<ArmAngles> {
        let a2 = self.links[1].a_m;
        let a3 = self.links[2].a_m;
        let d4 = self.links[3].d_m;
        let (v114, pz) = (sh.v114, sh.pz);
        let n2 = if up != left { 1.0 } else { -1.0 };
        let psi =
            ((a2 * a2 - d4 * d4 - a3 * a3 + v114 * v114 + pz * pz) / (2.0 * a2 * sh.rr)).acos();
        if !psi.is_finite() {
            return None;
        }
        let t2 = pz.atan2(v114) + n2 * psi;
        let (s2, c2) = t2.sin_cos();
        let num = c2 * v114 + s2 * pz - a2;
        let den = c2 * pz - s2 * v114;
        let t3 = wrap_pi(a3.atan2(d4) - num.atan2(den));
        let t2w = wrap_pi(t2);
        let sc2 = if t2w == t2 { (s2, c2) } else { t2w.sin_cos() };
        Some(([sh.t1, t2w, t3], [sh.sc1, sc2, t3.sin_cos()]))
    }

    /// Rotation of DH frame 3 in the base frame from the sines and cosines of the DH angles
    /// of joints 1–3 (the link offsets are already in them).
    #[inline]
    fn r03_sc(&self, sc: &[(f64, f64); 3]) -> Matrix3<f64> {
        let m = |i: usize| {
            let (st, ct) = sc[i];
            let (ca, sa) = (self.cos_alpha[i], self.sin_alpha[i]);
            Matrix3::new(ct, -st * ca, st * sa, st, ct * ca, -ct * sa, 0.0, sa, ca)
        };
        m(0) * m(1) * m(2)
    }

    /// Wrist angles from `r36` (ZYZ Euler angles, the toolbox's `tr2eul`) without and with the
    /// flip, then joint angles. The flipped solution is `(φ ± π, −θ, ψ ± π)`, computed from the
    /// same terms (the toolbox's separate evaluation agrees to the last bits).
    #[inline]
    fn wrist(&self, arm: &[f64; 3], r: &Matrix3<f64>) -> (Joints, Joints) {
        let eps = 10.0 * f64::EPSILON;
        let singular = r[(0, 2)].abs() < eps && r[(1, 2)].abs() < eps;
        let phi = if singular {
            0.0
        } else {
            r[(1, 2)].atan2(r[(0, 2)])
        };
        let (sp, cp) = phi.sin_cos();
        let x = cp * r[(0, 2)] + sp * r[(1, 2)];
        let (a, b) = (
            -sp * r[(0, 0)] + cp * r[(1, 0)],
            -sp * r[(0, 1)] + cp * r[(1, 1)],
        );
        let theta = x.atan2(r[(2, 2)]);
        let psi = a.atan2(b);
        let (phi_f, theta_f, psi_f) = if singular {
            (phi, theta, psi)
        } else {
            // atan2(−R12, −R02), atan2(−x, R22), atan2(−a, −b).
            ((-r[(1, 2)]).atan2(-r[(0, 2)]), -theta, (-a).atan2(-b))
        };
        // Joint 5's twist is −π/2 after joint 4's +π/2: Rz(q4)Rx(π/2)Rz(q5)Rx(−π/2) = Rz(q4)Ry(−q5).
        let s5 = if self.links[3].alpha_rad > 0.0 {
            -1.0
        } else {
            1.0
        };
        let q = |phi: f64, theta: f64, psi: f64| -> Joints {
            let t = [arm[0], arm[1], arm[2], phi, s5 * theta, psi];
            core::array::from_fn(|i| t[i] - self.links[i].offset_rad)
        };
        (q(phi, theta, psi), q(phi_f, theta_f, psi_f))
    }
}

/// DH angles of joints 1–3 and their sines and cosines.
type ArmAngles = ([f64; 3], [(f64, f64); 3]);

/// What the two elbow solutions of one shoulder choice share.
struct Shoulder {
    t1: f64,
    sc1: (f64, f64),
    v114: f64,
    pz: f64,
    rr: f64,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn labels_round_trip() {
        for c in Config::ALL {
            assert_eq!(Config::from_label(c.label()), Some(c));
        }
        assert_eq!(Config::from_label("xyz"), None);
        assert!(Config::Ldf.left() && !Config::Ldf.up() && Config::Ldf.flip());
        assert!(!Config::Run.left() && Config::Run.up() && !Config::Run.flip());
    }

    #[test]
    fn every_solution_reaches_the_pose() {
        let arm = Puma560::corke().with_tool(Isometry3::translation(0.0, 0.0, 0.15));
        let q = [0.4, 0.6, -2.2, 0.7, 0.8, -0.3];
        let t = arm.fk(&q);
        let s = arm.ik_all(&t);
        assert_eq!(s.count(), 8);
        for (c, qs) in s.iter() {
            let e = arm.fk(&qs).inverse() * t;
            assert!(e.translation.vector.norm() < 1e-12, "{c}");
            assert!(e.rotation.angle() < 1e-12, "{c}");
            assert_eq!(arm.ik(&t, c), Some(qs));
        }
    }

    #[test]
    fn out_of_reach_has_no_solution() {
        let arm = Puma560::corke();
        let t = Isometry3::translation(2.0, 0.0, 0.5);
        assert_eq!(arm.ik_all(&t).count(), 0);
        // On the axis of joint 1, within the shoulder offset: no shoulder solution.
        let t = Isometry3::translation(0.0, 0.05, 0.9);
        assert_eq!(arm.ik_all(&t).count(), 0);
    }
}
