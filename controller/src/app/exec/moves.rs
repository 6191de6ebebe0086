//! The moves off the planned path, as pure functions: the joint move to a trajectory
//! ([`transfer`]), the straight rejoin and the retreat out of the bone ([`straight_pose`],
//! [`raised_pose`], [`retreat_to`], their timing [`rejoin_duration_s`] on [`smoothstep`]), and
//! the joints the trajectory's configuration reaches a pose with ([`joints_at`]).

use nalgebra::{Isometry3, Translation3};
use safety::Joints;
use wire::Bone;

use super::Phase;
use crate::app::ControllerConfig;
use crate::app::job::PlannedBone;
use crate::kinematics::{IkOptions, Puma560};
use crate::path::JointMove;

/// `3x² − 2x³` on `x` clamped to `[0, 1]`: 0 → 1 with zero slope at both ends.
pub(super) fn smoothstep(x: f64) -> f64 {
    let x = x.clamp(0.0, 1.0);
    x * x * (3.0 - 2.0 * x)
}

/// The pose a fraction `u` along the straight move from `from` to `to`: the position on the
/// line, the orientation on the shortest arc between the two (`to`'s when they are opposite).
pub(super) fn straight_pose(from: &Isometry3<f64>, to: &Isometry3<f64>, u: f64) -> Isometry3<f64> {
    let pos = from.translation.vector.lerp(&to.translation.vector, u);
    let rot = from
        .rotation
        .try_slerp(&to.rotation, u, 1e-9)
        .unwrap_or(to.rotation);
    Isometry3::from_parts(Translation3::from(pos), rot)
}

/// The pose a fraction `u` along the retreat from `from` to `to`: the position on the line,
/// `from`'s orientation kept.
pub(super) fn raised_pose(from: &Isometry3<f64>, to: &Isometry3<f64>, u: f64) -> Isometry3<f64> {
    let pos = from.translation.vector.lerp(&to.translation.vector, u);
    Isometry3::from_parts(Translation3::from(pos), from.rotation)
}

/// The joints reaching `pose` nearest `q_now`, in the trajectory's arm configuration (its
/// path, or a straight move off it).
pub(super) fn joints_at(
    arm: &Puma560,
    p: &PlannedBone,
    pose: &Isometry3<f64>,
    q_now: &Joints,
    cfg: &ControllerConfig,
) -> Option<Joints> {
    let opts = IkOptions {
        config: Some(p.trajectory.config()),
        ..cfg.ik
    };
    arm.ik_nearest(pose, q_now, &opts).ok().map(|s| s.q_rad)
}

/// A joint move from `q_now` to `to`, the tracked joints of `bone`'s trajectory at `s`.
pub(super) fn transfer(
    bone: Bone,
    q_now: &Joints,
    s: f64,
    to: &Joints,
    arm: &Puma560,
    cfg: &ControllerConfig,
) -> Phase {
    Phase::Transfer {
        bone,
        mv: JointMove::new(q_now, to, arm.limits(), cfg.transfer_fraction),
        t: 0.0,
        s,
        to: *to,
    }
}

/// A straight move's duration over `d` metres and `a` radians (smoothstep timing peaks at
/// 1.5× the mean speed).
pub(super) fn rejoin_duration_s(d: f64, a: f64, cfg: &ControllerConfig) -> f64 {
    (d / cfg.rejoin_speed_m_s)
        .max(a / cfg.rejoin_angular_speed_rad_s)
        .max(cfg.rejoin_min_s)
        * 1.5
}

/// Where the burr at `pose_now` leaves the bone before joining `plane`'s `layer` of a new
/// trajectory: raised along the plane's normal to the layer's rapid height, its orientation
/// kept. `None` when it is there already (in the air above the layer).
pub(super) fn retreat_to(
    p: &PlannedBone,
    plane: usize,
    layer: usize,
    pose_now: &Isometry3<f64>,
) -> Option<Isometry3<f64>> {
    let pl = p.trajectory.planes_robot().get(plane)?;
    let n = pl.normal.into_inner();
    let h = |x: &nalgebra::Point3<f64>| (x - pl.point).dot(&n);
    let layer_segments = || {
        p.trajectory
            .segments()
            .iter()
            .filter(move |g| g.plane == plane && g.layer == layer)
    };
    let height_of = |kinds: &[crate::path::SegmentKind]| {
        layer_segments()
            .filter(|g| kinds.contains(&g.kind))
            .flat_map(|g| [h(&g.from), h(&g.to)])
            .fold(None, |m: Option<(f64, f64)>, v| {
                Some(m.map_or((v, v), |(lo, hi)| (lo.min(v), hi.max(v))))
            })
    };
    use crate::path::SegmentKind as K;
    let (_, cut_hi) = height_of(&[K::Cut])?;
    // The approaches descend from the layer's rapid height (the transits into a plane may
    // come from much higher).
    let (rapid_lo, rapid_hi) = height_of(&[K::Approach]).or_else(|| height_of(&[K::Rapid]))?;
    // The air side of the plane: where the rapids are, against the cuts.
    let up = if rapid_hi > cut_hi { 1.0 } else { -1.0 };
    let rapid = if up > 0.0 { rapid_hi } else { rapid_lo };
    let now = h(&pose_now.translation.vector.into());
    let rise = (rapid - now) * up;
    (rise > 1e-4).then(|| {
        Isometry3::from_parts(
            Translation3::from(pose_now.translation.vector + n * (rapid - now)),
            pose_now.rotation,
        )
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::app::exec::fixture::tibia;
    use crate::path::SegmentKind;
    use nalgebra::{UnitQuaternion, Vector3};

    #[test]
    fn smoothstep_eases_in_and_out_and_is_clamped() {
        assert_eq!(smoothstep(-1.0), 0.0);
        assert_eq!(smoothstep(0.0), 0.0);
        assert_eq!(smoothstep(0.5), 0.5);
        assert_eq!(smoothstep(1.0), 1.0);
        assert_eq!(smoothstep(2.0), 1.0);
        assert!(smoothstep(1e-3) < 1e-5 && 1.0 - smoothstep(1.0 - 1e-3) < 1e-5);
    }

    #[test]
    fn a_straight_move_ends_where_it_should_and_a_retreat_keeps_its_orientation() {
        let from = Isometry3::new(Vector3::new(0.1, 0.2, 0.3), Vector3::new(0.0, 0.0, 0.2));
        let to = Isometry3::new(Vector3::new(0.2, 0.2, 0.3), Vector3::new(0.0, 0.3, 0.0));
        let off = |p: Isometry3<f64>, q: &Isometry3<f64>| {
            (p.translation.vector - q.translation.vector).norm() + p.rotation.angle_to(&q.rotation)
        };
        assert!(off(straight_pose(&from, &to, 0.0), &from) < 1e-12);
        assert!(off(straight_pose(&from, &to, 1.0), &to) < 1e-12);
        let mid = straight_pose(&from, &to, 0.5);
        assert!((mid.translation.vector.x - 0.15).abs() < 1e-12);
        let (a, b) = (
            mid.rotation.angle_to(&from.rotation),
            mid.rotation.angle_to(&to.rotation),
        );
        assert!((a - b).abs() < 1e-9, "{a} {b}");
        let up = raised_pose(&from, &to, 0.5);
        assert_eq!(up.rotation, from.rotation);
        assert_eq!(up.translation.vector, mid.translation.vector);
    }

    #[test]
    fn a_straight_move_is_timed_by_its_slower_part_and_never_shorter_than_the_minimum() {
        let (_, _, cfg) = tibia();
        let peak = 1.5; // smoothstep's peak speed over its mean
        assert_eq!(rejoin_duration_s(0.0, 0.0, &cfg), cfg.rejoin_min_s * peak);
        let d = 10.0 * cfg.rejoin_speed_m_s;
        assert!((rejoin_duration_s(d, 0.0, &cfg) - 10.0 * peak).abs() < 1e-12);
        let a = 20.0 * cfg.rejoin_angular_speed_rad_s;
        assert!((rejoin_duration_s(d, a, &cfg) - 20.0 * peak).abs() < 1e-12);
    }

    #[test]
    fn a_retreat_rises_along_the_planes_normal_to_the_layers_rapid_height() {
        let (p, arm, cfg) = tibia();
        let g = p
            .trajectory
            .segments()
            .iter()
            .find(|g| g.kind == SegmentKind::Cut)
            .expect("a cut");
        let in_bone = Isometry3::from_parts(g.from.coords.into(), UnitQuaternion::identity());
        let to = retreat_to(&p, g.plane, g.layer, &in_bone).expect("out of the bone first");
        let n = p.trajectory.planes_robot()[g.plane].normal.into_inner();
        let rise = to.translation.vector - in_bone.translation.vector;
        assert!(rise.norm() > 1e-4, "{rise}");
        assert!(rise.cross(&n).norm() < 1e-12, "along the normal: {rise}");
        assert_eq!(to.rotation, in_bone.rotation);
        assert_eq!(
            retreat_to(&p, g.plane, g.layer, &to),
            None,
            "up there already"
        );

        // The joint move after it leads to the trajectory's tracked joints.
        let q = p.trajectory.start_joints();
        match transfer(p.bone, &q, 2.0, &g.start_joints, &arm, &cfg) {
            Phase::Transfer { bone, t, s, to, .. } => {
                assert_eq!((bone, t, s, to), (p.bone, 0.0, 2.0, g.start_joints));
            }
            other => panic!("{other:?}"),
        }
    }
}
