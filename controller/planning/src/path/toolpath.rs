//! The whole toolpath of a plan in the CT frame: each plane's passes with its tool
//! orientation, joined by transits that leave along the tool axis to a sphere around the bone,
//! travel over the sphere while the tool turns, and come in along the next plane's axis.

use nalgebra::{Matrix3, Point3, Rotation3, Unit, UnitQuaternion, Vector3};

use super::trajectory::slerp;
use super::{Move, PlanePasses, SegmentKind};
use crate::plan::{Plan, Plane};

/// Largest arc of the transit sphere one straight chord spans, rad. A 10° chord dips 0.4% of
/// the radius inside the sphere.
const ARC_STEP_RAD: f64 = 10.0 * core::f64::consts::PI / 180.0;

/// `ct_from_tool` for a plane: the tool's z axis (approach) along the opposite of the plane's
/// tool axis, its x axis the plane's `u` projected square to it, turned by `spin` about z.
pub fn tool_rotation(plane: &Plane, spin_rad: f64) -> UnitQuaternion<f64> {
    let z = -plane.tool_axis.into_inner();
    let mut x = plane.u.into_inner() - z * plane.u.dot(&z);
    if x.norm() < 1e-6 {
        x = plane.v.into_inner() - z * plane.v.dot(&z);
    }
    let x = x.normalize();
    let y = z.cross(&x);
    let r = Rotation3::from_matrix_unchecked(Matrix3::from_columns(&[x, y, z]));
    let spin = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), spin_rad);
    UnitQuaternion::from_rotation_matrix(&r) * spin
}

/// The transit sphere: centre and radius (CT, m). It holds every plane's rapid-height points
/// over its polygon and the bone near the cuts, plus the clearance.
pub fn transit_sphere(
    plan: &Plan,
    passes: &[PlanePasses],
    bone: &[Point3<f64>],
) -> (Point3<f64>, f64) {
    let mut verts: Vec<Point3<f64>> = Vec::new();
    for (p, pp) in plan.planes.iter().zip(passes) {
        verts.extend(
            p.polygon
                .iter()
                .map(|uv| p.from_plane(uv, pp.rapid_height_m)),
        );
        verts.extend(p.polygon_points());
    }
    let c = Point3::from(
        verts.iter().fold(Vector3::zeros(), |s, v| s + v.coords) / verts.len().max(1) as f64,
    );
    let (mut lo, mut hi) = (
        Vector3::repeat(f64::INFINITY),
        Vector3::repeat(f64::NEG_INFINITY),
    );
    for v in &verts {
        lo = lo.inf(&v.coords);
        hi = hi.sup(&v.coords);
    }
    let pad = Vector3::repeat(0.01);
    let (lo, hi) = (lo - pad, hi + pad);
    let mut r = verts.iter().map(|v| (v - c).norm()).fold(0.0, f64::max);
    for p in bone {
        if p.coords >= lo && p.coords <= hi {
            r = r.max((p - c).norm());
        }
    }
    (c, r + plan.cutting.clearance_m)
}

/// Joins the planes' passes (in plan order) into one toolpath with orientations and transits.
/// `rotations[i]` is plane `i`'s `ct_from_tool`.
pub fn assemble(
    plan: &Plan,
    passes: &[PlanePasses],
    rotations: &[UnitQuaternion<f64>],
    bone: &[Point3<f64>],
) -> Vec<Move> {
    let (c, radius) = transit_sphere(plan, passes, bone);
    let rapid = plan.cutting.rapid_m_s;
    let mut out: Vec<Move> = Vec::with_capacity(passes.iter().map(|p| p.moves.len() + 40).sum());
    // Where the previous plane left off: exit point on the sphere, tool rotation, last point,
    // plane index.
    type Exit = (Point3<f64>, UnitQuaternion<f64>, Point3<f64>, usize);
    let mut prev: Option<Exit> = None;
    for (pp, rot) in passes.iter().zip(rotations) {
        let Some(first) = pp.moves.first() else {
            continue;
        };
        let plane = &plan.planes[pp.plane];
        let axis = plane.tool_axis;
        let entry = to_sphere(&first.from, &axis, &c, radius);
        let m = |kind, from, to, fr, tr| Move {
            kind,
            plane: pp.plane,
            layer: 0,
            pass: 0,
            from,
            to,
            from_rot: fr,
            to_rot: tr,
            speed_m_s: rapid,
        };
        if let Some((exit, prot, last, pidx)) = prev {
            let mut r = m(SegmentKind::Retract, last, exit, prot, prot);
            r.plane = pidx;
            out.push(r);
            // Over the sphere from exit to entry, turning the tool on the way.
            let (d0, d1) = ((exit - c).normalize(), (entry - c).normalize());
            let angle = d0.dot(&d1).clamp(-1.0, 1.0).acos();
            let turn = prot.angle_to(rot);
            let n = (angle / ARC_STEP_RAD)
                .ceil()
                .max((turn / (3.0 * ARC_STEP_RAD)).ceil())
                .max(1.0) as usize;
            let ax = d0.cross(&d1);
            let ax = if ax.norm() > 1e-6 {
                Unit::new_normalize(ax)
            } else {
                Unit::new_normalize(d0.cross(&any_perpendicular(&d0)))
            };
            let mut p0 = exit;
            for i in 1..=n {
                let f = i as f64 / n as f64;
                let p1 = if i == n {
                    entry
                } else {
                    c + UnitQuaternion::from_axis_angle(&ax, angle * f) * d0 * radius
                };
                let (r0, r1) = (
                    slerp(&prot, rot, (i - 1) as f64 / n as f64),
                    slerp(&prot, rot, f),
                );
                out.push(m(SegmentKind::Rapid, p0, p1, r0, r1));
                p0 = p1;
            }
        } else if (entry - first.from).norm() > 1e-9 {
            out.push(m(SegmentKind::Rapid, entry, first.from, *rot, *rot));
        }
        if prev.is_some() && (entry - first.from).norm() > 1e-9 {
            out.push(m(SegmentKind::Rapid, entry, first.from, *rot, *rot));
        }
        out.extend(pp.moves.iter().map(|mv| Move {
            from_rot: *rot,
            to_rot: *rot,
            ..*mv
        }));
        let last = pp.moves.last().map_or(first.from, |mv| mv.to);
        prev = Some((to_sphere(&last, &axis, &c, radius), *rot, last, pp.plane));
    }
    if let Some((exit, rot, last, pidx)) = prev
        && (exit - last).norm() > 1e-9
    {
        out.push(Move {
            kind: SegmentKind::Retract,
            plane: pidx,
            layer: 0,
            pass: 0,
            from: last,
            to: exit,
            from_rot: rot,
            to_rot: rot,
            speed_m_s: rapid,
        });
    }
    out
}

/// Where the ray from `p` along `axis` leaves the sphere (or `p` itself when outside).
fn to_sphere(p: &Point3<f64>, axis: &Unit<Vector3<f64>>, c: &Point3<f64>, r: f64) -> Point3<f64> {
    let d = p - c;
    let b = axis.dot(&d);
    let disc = b * b - (d.norm_squared() - r * r);
    let lambda = if disc > 0.0 {
        (-b + disc.sqrt()).max(0.0)
    } else {
        0.0
    };
    p + axis.into_inner() * lambda
}

fn any_perpendicular(v: &Vector3<f64>) -> Vector3<f64> {
    if v.x.abs() < 0.9 {
        Vector3::x()
    } else {
        Vector3::y()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::plan::{PlaneKind, plane_basis};
    use nalgebra::Point2;

    #[test]
    fn tool_z_is_the_approach() {
        let n = Unit::new_normalize(Vector3::new(0.0, 1.0, -1.0));
        let (u, v) = plane_basis(&n);
        let plane = Plane {
            name: "c".into(),
            kind: PlaneKind::Other,
            point: Point3::origin(),
            normal: n,
            u,
            v,
            polygon: vec![Point2::new(0.0, 0.0)],
            tool_axis: n,
            tool_spin_rad: None,
            raster_angle_rad: 0.0,
        };
        for spin in [0.0, 1.0, -2.5] {
            let r = tool_rotation(&plane, spin);
            assert!((r * Vector3::z() + n.into_inner()).norm() < 1e-12);
        }
        let r0 = tool_rotation(&plane, 0.0);
        assert!((r0 * Vector3::x() - u.into_inner()).norm() < 1e-12);
    }

    #[test]
    fn ray_leaves_the_sphere() {
        let c = Point3::origin();
        let p = Point3::new(0.01, 0.0, 0.0);
        let e = to_sphere(&p, &Vector3::y_axis(), &c, 0.1);
        assert!(((e - c).norm() - 0.1).abs() < 1e-12);
        assert!(e.y > 0.0);
    }
}
