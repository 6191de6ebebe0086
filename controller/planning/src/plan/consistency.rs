//! Consistency of a plan's planes with one another: a chamfer lies between its neighbours and
//! cuts off their corner; the anterior and posterior cuts stand square to the distal one.

use nalgebra::{Point3, Unit, Vector3};

use super::file::PlaneToml;
use super::validate::Ctx;
use super::{PlanError, Plane, PlaneKind};

/// A chamfer must lie between its two neighbours: normal in the plane of theirs, between them,
/// at the declared angle to the distal plane, and cutting off their corner.
pub(super) fn check_chamfer(
    i: usize,
    p: &PlaneToml,
    planes: &[Plane],
    cx: &Ctx<'_>,
) -> Result<(), PlanError> {
    let me = &planes[i];
    let other = match me.kind {
        PlaneKind::AnteriorChamfer => PlaneKind::Anterior,
        PlaneKind::PosteriorChamfer => PlaneKind::Posterior,
        PlaneKind::Anterior | PlaneKind::Posterior => {
            if let Some(d) = planes.iter().find(|q| q.kind == PlaneKind::Distal) {
                let a = me
                    .normal
                    .dot(&d.normal)
                    .clamp(-1.0, 1.0)
                    .acos()
                    .to_degrees();
                if !(80.0..=100.0).contains(&a) {
                    return cx.err(
                        p.normal.span(),
                        format!("planes[{i}].normal"),
                        format!("{a:.1}° from the distal plane's normal; expected 80…100°"),
                    );
                }
            }
            return Ok(());
        }
        PlaneKind::Distal | PlaneKind::Tibial | PlaneKind::Other => return Ok(()),
    };
    let field = format!("planes[{i}].normal");
    let (Some(d), Some(o)) = (
        planes.iter().find(|q| q.kind == PlaneKind::Distal),
        planes.iter().find(|q| q.kind == other),
    ) else {
        return cx.err(
            p.name.span(),
            format!("planes[{i}].name"),
            format!(
                "a {:?} needs the distal and the {other:?} planes in the plan",
                me.kind
            ),
        );
    };
    let deg = |a: &Unit<Vector3<f64>>, b: &Unit<Vector3<f64>>| {
        a.dot(b).clamp(-1.0, 1.0).acos().to_degrees()
    };
    let axis = d.normal.cross(&o.normal);
    if axis.norm() < 1e-6 {
        return cx.err(
            p.name.span(),
            format!("planes[{i}].name"),
            format!("the distal and {} planes are parallel", o.name),
        );
    }
    let out_of_span = me.normal.dot(&axis.normalize()).abs().asin().to_degrees();
    if out_of_span > 1.0 {
        return cx.err(p.normal.span(), field, format!("tilted {out_of_span:.2}° out of the plane of the distal and {} normals; at most 1°", o.name));
    }
    let (to_d, to_o, between) = (
        deg(&me.normal, &d.normal),
        deg(&me.normal, &o.normal),
        deg(&d.normal, &o.normal),
    );
    if (to_d + to_o - between).abs() > 0.5
        || !(20.0..=70.0).contains(&to_d)
        || !(20.0..=70.0).contains(&to_o)
    {
        return cx.err(
            p.normal.span(),
            field,
            format!("{to_d:.1}° from the distal and {to_o:.1}° from the {} normal: a chamfer lies between them, 20…70° from each", o.name),
        );
    }
    if let Some(a) = &p.chamfer_angle_deg {
        let want = cx.ranged(
            a,
            &format!("planes[{i}].chamfer_angle_deg"),
            10.0,
            80.0,
            "°",
        )?;
        if (to_d - want).abs() > 0.5 {
            return cx.err(
                a.span(),
                format!("planes[{i}].chamfer_angle_deg"),
                format!("declared {want}° but the normal is {to_d:.2}° from the distal plane's"),
            );
        }
    }
    // The corner of the distal and the other plane: a point on both, then its height above
    // the chamfer. The chamfer must cut it off (positive height).
    let dir = axis.normalize();
    let (n1, n2) = (d.normal.into_inner(), o.normal.into_inner());
    let (h1, h2) = (n1.dot(&d.point.coords), n2.dot(&o.point.coords));
    let c12 = n1.dot(&n2);
    let det = 1.0 - c12 * c12;
    let corner = Point3::from(n1 * ((h1 - h2 * c12) / det) + n2 * ((h2 - h1 * c12) / det));
    let corner = corner + dir * dir.dot(&(me.point - corner));
    if me.height(&corner) <= 0.0 {
        return cx.err(
            p.point_mm.span(),
            format!("planes[{i}].point_mm"),
            format!("the chamfer does not cut off the corner of the distal and {} planes (the corner is {:.1} mm on the kept side)", o.name, -me.height(&corner) * 1e3),
        );
    }
    Ok(())
}
