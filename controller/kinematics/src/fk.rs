//! Forward kinematics, the geometric Jacobian in the robot frame, Yoshikawa's manipulability
//! and the three singularity measures of the Puma 560.

use nalgebra::{
    Isometry3, Matrix3, Matrix4, Matrix6, Rotation3, Translation3, UnitQuaternion, Vector3,
};
use safety::Joints;

use super::Puma560;

/// How far a configuration is from each of the Puma 560's singularities. Each measure is
/// signed; its sign is part of the configuration (shoulder left/right, elbow up/down, wrist
/// flip), so a sign change along a path is a singularity crossing. `|det J| = a2 ·
/// |shoulder_m| · |elbow| · √(a3² + d4²) · |wrist|`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Singularity {
    /// `sin q5`: zero when the axes of joints 4 and 6 align (wrist singularity).
    pub wrist: f64,
    /// `cos(q3 − atan2(a3, d4))`: zero when the arm is fully stretched or folded (elbow).
    pub elbow: f64,
    /// Distance of the wrist centre from the axis of joint 1, in the arm's plane, m: zero when
    /// the wrist centre is on that axis (shoulder).
    pub shoulder_m: f64,
}

impl Puma560 {
    /// `robot_from_tool` for joints `q_rad`.
    pub fn fk(&self, q_rad: &Joints) -> Isometry3<f64> {
        let (r, p) = self.fk_rp(q_rad);
        iso(&r, &p)
    }

    /// `robot_from_flange` for joints `q_rad` (the tool transform left out).
    pub fn fk_flange(&self, q_rad: &Joints) -> Isometry3<f64> {
        let (r, p) = self.chain(q_rad, |_, _, _| {});
        self.robot_from_base * iso(&r, &p)
    }

    /// `robot_from_tool` as a homogeneous 4×4 matrix, computed without a quaternion round trip
    /// (what the oracle tests and `kin fk` print).
    pub fn fk_matrix(&self, q_rad: &Joints) -> Matrix4<f64> {
        let (r, p) = self.fk_rp(q_rad);
        let mut m = Matrix4::identity();
        m.fixed_view_mut::<3, 3>(0, 0).copy_from(&r);
        m.fixed_view_mut::<3, 1>(0, 3).copy_from(&p);
        m
    }

    /// The geometric Jacobian at the tool centre point, in the robot frame: rows vx, vy, vz,
    /// ωx, ωy, ωz; `[v; ω] = J · q̇`.
    pub fn jacobian(&self, q_rad: &Joints) -> Matrix6<f64> {
        self.fk_jacobian(q_rad).1
    }

    /// Forward kinematics and the Jacobian in one pass.
    pub fn fk_jacobian(&self, q_rad: &Joints) -> (Isometry3<f64>, Matrix6<f64>) {
        let (r, p, j) = self.fk_jacobian_rp(q_rad);
        (iso(&r, &p), j)
    }

    /// Yoshikawa's manipulability `√det(J Jᵀ) = |det J|`, m³ (the Jacobian is square).
    pub fn manipulability(&self, q_rad: &Joints) -> f64 {
        let s = self.singularity(q_rad);
        let a2 = self.links[1].a_m;
        let h = self.links[2].a_m.hypot(self.links[3].d_m);
        (a2 * s.shoulder_m * s.elbow * h * s.wrist).abs()
    }

    /// The three singularity measures of `q_rad`.
    pub fn singularity(&self, q_rad: &Joints) -> Singularity {
        let a2 = self.links[1].a_m;
        let a3 = self.links[2].a_m;
        let d4 = self.links[3].d_m;
        let t: [f64; 6] = core::array::from_fn(|i| q_rad[i] + self.links[i].offset_rad);
        let (s3, c3) = t[2].sin_cos();
        let (s23, c23) = (t[1] + t[2]).sin_cos();
        let c2 = t[1].cos();
        Singularity {
            wrist: t[4].sin(),
            elbow: (d4 * c3 + a3 * s3) / a3.hypot(d4),
            shoulder_m: a2 * c2 - d4 * s23 + a3 * c23,
        }
    }

    /// Rotation and position of the tool in the robot frame.
    #[inline]
    pub(super) fn fk_rp(&self, q_rad: &Joints) -> (Matrix3<f64>, Vector3<f64>) {
        let (r, p) = self.chain(q_rad, |_, _, _| {});
        self.tool_in_robot(&r, &p)
    }

    /// Composes the DH chain in the base frame; `visit(i, r, p)` sees frame `i` (0..=5) before
    /// link `i + 1` is applied.
    #[inline]
    pub(super) fn chain(
        &self,
        q_rad: &Joints,
        mut visit: impl FnMut(usize, &Matrix3<f64>, &Vector3<f64>),
    ) -> (Matrix3<f64>, Vector3<f64>) {
        let mut r = Matrix3::identity();
        let mut p = Vector3::zeros();
        for (i, &q) in q_rad.iter().enumerate() {
            visit(i, &r, &p);
            let (ri, pi) = self.link(i, q);
            p += r * pi;
            r *= ri;
        }
        (r, p)
    }

    /// Applies the base and tool transforms to a flange pose in the base frame.
    #[inline]
    fn tool_in_robot(&self, r: &Matrix3<f64>, p: &Vector3<f64>) -> (Matrix3<f64>, Vector3<f64>) {
        let tr = self.flange_from_tool.rotation.to_rotation_matrix();
        let tp = self.flange_from_tool.translation.vector;
        let br = self.robot_from_base.rotation.to_rotation_matrix();
        let bp = self.robot_from_base.translation.vector;
        let r_tool = r * tr.matrix();
        let p_tool = p + r * tp;
        (br.matrix() * r_tool, bp + br.matrix() * p_tool)
    }

    pub(super) fn fk_jacobian_rp(
        &self,
        q_rad: &Joints,
    ) -> (Matrix3<f64>, Vector3<f64>, Matrix6<f64>) {
        let mut z = [Vector3::zeros(); 6];
        let mut o = [Vector3::zeros(); 6];
        let (r, p) = self.chain(q_rad, |i, r, p| {
            z[i] = r.column(2).into_owned();
            o[i] = *p;
        });
        let (rt, pt) = self.tool_in_robot(&r, &p);
        let br = self.robot_from_base.rotation.to_rotation_matrix();
        let bp = self.robot_from_base.translation.vector;
        let mut j = Matrix6::zeros();
        for i in 0..6 {
            let zi = br.matrix() * z[i];
            let oi = bp + br.matrix() * o[i];
            let v = zi.cross(&(pt - oi));
            j.fixed_view_mut::<3, 1>(0, i).copy_from(&v);
            j.fixed_view_mut::<3, 1>(3, i).copy_from(&zi);
        }
        (rt, pt, j)
    }
}

/// An isometry from a rotation matrix (orthonormal by construction) and a translation.
#[inline]
pub(super) fn iso(r: &Matrix3<f64>, p: &Vector3<f64>) -> Isometry3<f64> {
    let rot = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(*r));
    Isometry3::from_parts(Translation3::from(*p), rot)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn jacobian_matches_finite_differences() {
        let arm = Puma560::corke().with_tool(Isometry3::translation(0.01, -0.02, 0.15));
        let q = [0.3, 0.7, -2.4, 0.5, 0.9, -0.4];
        let j = arm.jacobian(&q);
        let h = 1e-6;
        for k in 0..6 {
            let mut qp = q;
            let mut qm = q;
            qp[k] += h;
            qm[k] -= h;
            let tp = arm.fk(&qp);
            let tm = arm.fk(&qm);
            let v = (tp.translation.vector - tm.translation.vector) / (2.0 * h);
            let w = (tp.rotation * tm.rotation.inverse()).scaled_axis() / (2.0 * h);
            for r in 0..3 {
                assert!((j[(r, k)] - v[r]).abs() < 1e-7, "v {r} {k}");
                assert!((j[(r + 3, k)] - w[r]).abs() < 1e-7, "w {r} {k}");
            }
        }
    }

    #[test]
    fn manipulability_is_abs_det_for_any_tool_and_base() {
        let arm = Puma560::corke()
            .with_tool(Isometry3::translation(0.0, 0.0, 0.2))
            .with_base(Isometry3::new(
                Vector3::new(0.1, 0.2, 0.3),
                Vector3::new(0.1, 0.2, -0.3),
            ));
        for q in [
            [0.3, 0.7, -2.4, 0.5, 0.9, -0.4],
            [-1.0, 0.2, 0.1, 2.0, -0.3, 1.0],
        ] {
            let d = arm.jacobian(&q).determinant().abs();
            assert!(
                (arm.manipulability(&q) - d).abs() < 1e-12 * d.max(1.0),
                "{d}"
            );
        }
    }

    #[test]
    fn fk_matrix_agrees_with_isometry() {
        let arm = Puma560::corke().with_tool(Isometry3::translation(0.0, 0.0, 0.15));
        let q = [0.3, 0.7, -2.4, 0.5, 0.9, -0.4];
        let m = arm.fk_matrix(&q);
        let i = arm.fk(&q).to_homogeneous();
        assert!((m - i).abs().max() < 1e-14);
        let f = arm.fk_flange(&q) * arm.flange_from_tool();
        assert!((f.to_homogeneous() - m).abs().max() < 1e-14);
    }
}
