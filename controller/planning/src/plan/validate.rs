//! Validation of a plan as read: every value checked for plausibility (units, ranges), the
//! planes' geometry checked (unit normals, polygons planar, in their plane and simple, normals
//! pointing out of the bone in the CT convention, chamfers consistent with their neighbours),
//! then converted to SI. Each refusal names the file, the line and the field.

use std::path::Path;

use nalgebra::{Isometry3, Point2, Point3, Unit, Vector3};
use toml::Spanned;

use super::file::{PlanToml, PlaneToml, line_of, matrix_mm_to_isometry};
use super::geometry::{plane_basis, polygon_area, self_intersection};
use super::{Bone, Cutting, Plan, PlanError, Plane, PlaneKind, Tool, ToolKind};

/// Largest finishing scallop a plan may ask for, m.
pub const MAX_SCALLOP_M: f64 = 0.1e-3;
/// How far a polygon vertex may lie off its plane, m.
const PLANE_TOL_M: f64 = 0.05e-3;
/// Layer thickness the issue allows without forcing, m.
pub const LAYER_RANGE_M: (f64, f64) = (2.0e-3, 3.0e-3);

pub(super) struct Ctx<'a> {
    pub path: &'a Path,
    pub text: &'a str,
}

impl Ctx<'_> {
    pub(super) fn err<T>(
        &self,
        span: core::ops::Range<usize>,
        field: impl Into<String>,
        message: impl Into<String>,
    ) -> Result<T, PlanError> {
        Err(PlanError::Field {
            path: self.path.to_path_buf(),
            line: line_of(self.text, span.start),
            field: field.into(),
            message: message.into(),
        })
    }

    /// A number in `[lo, hi]` (file units), with a hint when it looks like metres.
    pub(super) fn ranged(
        &self,
        v: &Spanned<f64>,
        field: &str,
        lo: f64,
        hi: f64,
        unit: &str,
    ) -> Result<f64, PlanError> {
        let x = *v.get_ref();
        if !x.is_finite() || x < lo || x > hi {
            let hint = if unit == "mm" && x > 0.0 && x < lo && x * 1000.0 >= lo {
                " (looks like metres; the plan is in millimetres)"
            } else {
                ""
            };
            return self.err(
                v.span(),
                field,
                format!("{x} {unit} is outside {lo}…{hi} {unit}{hint}"),
            );
        }
        Ok(x)
    }

    fn opt(
        &self,
        v: &Option<Spanned<f64>>,
        field: &str,
        default: f64,
        lo: f64,
        hi: f64,
        unit: &str,
    ) -> Result<f64, PlanError> {
        match v {
            Some(s) => self.ranged(s, field, lo, hi, unit),
            None => Ok(default),
        }
    }
}

pub(super) fn build(raw: PlanToml, cx: &Ctx<'_>) -> Result<Plan, PlanError> {
    let bone = match raw.bone.get_ref().as_str() {
        "femur" => Bone::Femur,
        "tibia" => Bone::Tibia,
        other => {
            return cx.err(
                raw.bone.span(),
                "bone",
                format!("\"{other}\": expected \"femur\" or \"tibia\""),
            );
        }
    };
    if raw.model.get_ref().trim().is_empty() {
        return cx.err(raw.model.span(), "model", "empty path");
    }
    let dir = cx.path.parent().unwrap_or(Path::new(""));
    let model = dir.join(raw.model.get_ref());
    let mut registration_models = Vec::with_capacity(raw.registration_models.len());
    for (i, m) in raw.registration_models.iter().enumerate() {
        if i >= super::MAX_REGISTRATION_MODELS {
            return cx.err(
                m.span(),
                "registration_models",
                format!("at most {} files", super::MAX_REGISTRATION_MODELS),
            );
        }
        if m.get_ref().trim().is_empty() {
            return cx.err(m.span(), format!("registration_models[{i}]"), "empty path");
        }
        registration_models.push(dir.join(m.get_ref()));
    }
    let default_robot_from_ct = match &raw.default_robot_from_ct_mm {
        Some(m) => matrix_mm_to_isometry(m.get_ref())
            .or_else(|e| cx.err(m.span(), "default_robot_from_ct_mm", e))?,
        None => default_placement(bone),
    };
    let tool = build_tool(&raw, cx)?;
    let cutting = build_cutting(&raw, &tool, cx)?;
    if raw.planes.is_empty() {
        return cx.err(raw.bone.span(), "planes", "the plan has no [[planes]]");
    }
    let mut planes: Vec<Plane> = Vec::with_capacity(raw.planes.len());
    for (i, p) in raw.planes.iter().enumerate() {
        let plane = build_plane(i, p.get_ref(), bone, &tool, cx)?;
        if planes.iter().any(|q| q.name == plane.name) {
            return cx.err(
                p.get_ref().name.span(),
                format!("planes[{i}].name"),
                format!("\"{}\" appears twice", plane.name),
            );
        }
        planes.push(plane);
    }
    for (i, p) in raw.planes.iter().enumerate() {
        super::consistency::check_chamfer(i, p.get_ref(), &planes, cx)?;
    }
    Ok(Plan {
        source: cx.path.to_path_buf(),
        bone,
        model,
        registration_models,
        default_robot_from_ct,
        tool,
        cutting,
        planes,
    })
}

/// The documented default placement of each bone in front of the arm (docs/plan.md), as the
/// knee lies in flexion with the robot at the foot of the table.
///
/// Femur: the CT axes first map x → robot y, y (anterior) → robot z, z (proximal) → robot x;
/// then the bone is pitched 45° about robot y (the shaft runs away from the arm and down, the
/// distal face looks at the arm and down) and turned 20° about robot z; the CT origin (the
/// distal condyles) sits at (0.50, −0.35, 0.40) m. Tibia: x → robot −y, y → robot z, z
/// (proximal) → robot −x, then pitched 30° about robot y (the plateau looks at the arm and
/// up); CT origin (the plateau) at (0.55, −0.35, 0.20) m.
pub fn default_placement(bone: Bone) -> Isometry3<f64> {
    use nalgebra::{Matrix3, Rotation3, UnitQuaternion};
    let deg = |d: f64| d.to_radians();
    let (axes, yaw, pitch, t) = match bone {
        Bone::Femur => (
            Matrix3::new(0.0, 0.0, 1.0, 1.0, 0.0, 0.0, 0.0, 1.0, 0.0),
            deg(20.0),
            deg(45.0),
            Vector3::new(0.50, -0.35, 0.40),
        ),
        Bone::Tibia => (
            Matrix3::new(0.0, 0.0, -1.0, -1.0, 0.0, 0.0, 0.0, 1.0, 0.0),
            0.0,
            deg(30.0),
            Vector3::new(0.55, -0.35, 0.20),
        ),
    };
    let r = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), yaw)
        * UnitQuaternion::from_axis_angle(&Vector3::y_axis(), pitch)
        * UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(axes));
    Isometry3::from_parts(t.into(), r)
}

fn build_tool(raw: &PlanToml, cx: &Ctx<'_>) -> Result<Tool, PlanError> {
    let t = raw.tool.get_ref();
    let kind = match t.kind.as_ref().map(|k| (k.get_ref().as_str(), k.span())) {
        None | Some(("ball", _)) => ToolKind::BallBurr,
        Some(("flat", _)) => ToolKind::FlatEndMill,
        Some((other, span)) => {
            return cx.err(
                span,
                "tool.kind",
                format!("\"{other}\": expected \"ball\" or \"flat\""),
            );
        }
    };
    let radius_mm = cx.ranged(&t.radius_mm, "tool.radius_mm", 0.5, 10.0, "mm")?;
    let length_mm = match kind {
        ToolKind::BallBurr => cx.opt(
            &t.length_mm,
            "tool.length_mm",
            2.0 * radius_mm,
            2.0 * radius_mm,
            60.0,
            "mm",
        )?,
        ToolKind::FlatEndMill => cx.opt(
            &t.length_mm,
            "tool.length_mm",
            2.0 * radius_mm,
            0.5,
            60.0,
            "mm",
        )?,
    };
    let o = t.tcp_offset_mm.get_ref();
    let off = Vector3::new(o[0], o[1], o[2]);
    if !off.iter().all(|v| v.is_finite()) || !(20.0..=500.0).contains(&off.norm()) {
        let hint = if off.norm() < 1.0 && off.norm() > 0.0 {
            " (looks like metres; the plan is in millimetres)"
        } else {
            ""
        };
        return cx.err(
            t.tcp_offset_mm.span(),
            "tool.tcp_offset_mm",
            format!(
                "offset length {:.3} mm is outside 20…500 mm{hint}",
                off.norm()
            ),
        );
    }
    Ok(Tool {
        kind,
        radius_m: radius_mm / 1000.0,
        length_m: length_mm / 1000.0,
        flange_from_tool: Isometry3::translation(off.x / 1000.0, off.y / 1000.0, off.z / 1000.0),
    })
}

fn build_cutting(raw: &PlanToml, tool: &Tool, cx: &Ctx<'_>) -> Result<Cutting, PlanError> {
    let default = Spanned::new(0..0, Default::default());
    let c_sp = raw.cutting.as_ref().unwrap_or(&default);
    let c = c_sp.get_ref();
    let r_mm = tool.radius_m * 1000.0;
    let (lo, hi) = if c.force_layer_thickness {
        (0.2, 10.0)
    } else {
        (LAYER_RANGE_M.0 * 1e3, LAYER_RANGE_M.1 * 1e3)
    };
    let layer = cx
        .opt(
            &c.layer_thickness_mm,
            "cutting.layer_thickness_mm",
            2.5,
            lo,
            hi,
            "mm",
        )
        .map_err(|e| match e {
            PlanError::Field {
                path,
                line,
                field,
                message,
            } if !c.force_layer_thickness => PlanError::Field {
                path,
                line,
                field,
                message: format!(
                    "{message}; set cutting.force_layer_thickness = true to use it anyway"
                ),
            },
            e => e,
        })?;
    if layer > tool.length_m * 1000.0 {
        let span = c
            .layer_thickness_mm
            .as_ref()
            .map_or(c_sp.span(), |s| s.span());
        return cx.err(
            span,
            "cutting.layer_thickness_mm",
            format!(
                "{layer} mm is more than the tool cuts at once ({} mm)",
                tool.length_m * 1000.0
            ),
        );
    }
    let rough = cx.opt(
        &c.rough_stepover_mm,
        "cutting.rough_stepover_mm",
        r_mm,
        0.1,
        1.8 * r_mm,
        "mm",
    )?;
    let finish = cx.opt(
        &c.finish_stepover_mm,
        "cutting.finish_stepover_mm",
        0.8f64.min(r_mm),
        0.05,
        1.8 * r_mm,
        "mm",
    )?;
    let scallop = tool.scallop_m(finish / 1000.0);
    if scallop > MAX_SCALLOP_M {
        let span = c
            .finish_stepover_mm
            .as_ref()
            .map_or(c_sp.span(), |s| s.span());
        return cx.err(
            span,
            "cutting.finish_stepover_mm",
            format!(
                "{finish} mm leaves {:.3} mm scallops with a {r_mm} mm ball; at most {} mm",
                scallop * 1e3,
                MAX_SCALLOP_M * 1e3
            ),
        );
    }
    let feed = cx.opt(&c.feed_mm_s, "cutting.feed_mm_s", 15.0, 0.5, 50.0, "mm/s")?;
    let plunge = cx.opt(
        &c.plunge_feed_mm_s,
        "cutting.plunge_feed_mm_s",
        (feed / 3.0).max(0.1),
        0.1,
        feed,
        "mm/s",
    )?;
    let rapid = cx.opt(
        &c.rapid_mm_s,
        "cutting.rapid_mm_s",
        80.0,
        feed,
        250.0,
        "mm/s",
    )?;
    let accel = cx.opt(
        &c.acceleration_mm_s2,
        "cutting.acceleration_mm_s2",
        500.0,
        10.0,
        5000.0,
        "mm/s²",
    )?;
    let clearance = cx.opt(
        &c.clearance_mm,
        "cutting.clearance_mm",
        10.0,
        2.0,
        100.0,
        "mm",
    )?;
    let approach = cx.opt(
        &c.approach_mm,
        "cutting.approach_mm",
        2.0,
        0.5,
        clearance,
        "mm",
    )?;
    let margin = cx.opt(&c.margin_mm, "cutting.margin_mm", 1.5, 0.0, 10.0, "mm")?;
    Ok(Cutting {
        layer_thickness_m: layer / 1e3,
        forced_layer_thickness: c.force_layer_thickness,
        rough_stepover_m: rough / 1e3,
        finish_stepover_m: finish / 1e3,
        feed_m_s: feed / 1e3,
        plunge_feed_m_s: plunge / 1e3,
        rapid_m_s: rapid / 1e3,
        acceleration_m_s2: accel / 1e3,
        clearance_m: clearance / 1e3,
        approach_m: approach / 1e3,
        margin_m: margin / 1e3,
    })
}

fn unit(cx: &Ctx<'_>, v: &Spanned<[f64; 3]>, field: &str) -> Result<Unit<Vector3<f64>>, PlanError> {
    let a = v.get_ref();
    let n = Vector3::new(a[0], a[1], a[2]);
    if !n.iter().all(|x| x.is_finite()) || (n.norm() - 1.0).abs() > 1e-3 {
        return cx.err(
            v.span(),
            field,
            format!("not a unit vector (length {:.6})", n.norm()),
        );
    }
    Ok(Unit::new_normalize(n))
}

/// The direction, in the CT convention, the normal of each kind must roughly point to (out of
/// the bone that stays).
fn expected_normal(kind: PlaneKind) -> Option<(Vector3<f64>, &'static str)> {
    let s = core::f64::consts::FRAC_1_SQRT_2;
    match kind {
        PlaneKind::Distal => Some((-Vector3::z(), "distal (−z)")),
        PlaneKind::Anterior => Some((Vector3::y(), "anterior (+y)")),
        PlaneKind::Posterior => Some((-Vector3::y(), "posterior (−y)")),
        PlaneKind::AnteriorChamfer => Some((Vector3::new(0.0, s, -s), "anterior-distal (+y −z)")),
        PlaneKind::PosteriorChamfer => {
            Some((Vector3::new(0.0, -s, -s), "posterior-distal (−y −z)"))
        }
        PlaneKind::Tibial => Some((Vector3::z(), "proximal (+z)")),
        PlaneKind::Other => None,
    }
}

fn build_plane(
    i: usize,
    p: &PlaneToml,
    bone: Bone,
    tool: &Tool,
    cx: &Ctx<'_>,
) -> Result<Plane, PlanError> {
    let f = |name: &str| format!("planes[{i}].{name}");
    let name = p.name.get_ref().clone();
    if name.is_empty() {
        return cx.err(p.name.span(), f("name"), "empty");
    }
    let kind = match &p.kind {
        Some(k) => match PlaneKind::from_name(k.get_ref()) {
            PlaneKind::Other if k.get_ref() != "other" => {
                return cx.err(
                    k.span(),
                    f("kind"),
                    format!("\"{}\" is not a known kind", k.get_ref()),
                );
            }
            kind => kind,
        },
        None => PlaneKind::from_name(&name),
    };
    let femoral = matches!(
        kind,
        PlaneKind::Distal
            | PlaneKind::Anterior
            | PlaneKind::Posterior
            | PlaneKind::AnteriorChamfer
            | PlaneKind::PosteriorChamfer
    );
    if (bone == Bone::Tibia && femoral) || (bone == Bone::Femur && kind == PlaneKind::Tibial) {
        return cx.err(
            p.name.span(),
            f("name"),
            format!("a {kind:?} plane in a {} plan", bone.name()),
        );
    }
    let pt = p.point_mm.get_ref();
    if !pt.iter().all(|x| x.is_finite() && x.abs() <= 1000.0) {
        return cx.err(
            p.point_mm.span(),
            f("point_mm"),
            format!("{pt:?} is not a point within ±1000 mm"),
        );
    }
    let point = Point3::new(pt[0], pt[1], pt[2]) / 1000.0;
    let normal = unit(cx, &p.normal, &f("normal"))?;
    if let Some((want, label)) = expected_normal(kind)
        && normal.dot(&want) < 45f64.to_radians().cos()
    {
        return cx.err(
            p.normal.span(),
            f("normal"),
            format!("a {name} plane's normal points out of the bone that stays, roughly {label} in CT coordinates; this one is {:?}", p.normal.get_ref()),
        );
    }
    let (u, v) = plane_basis(&normal);
    // Polygon: 3-D vertices in the plane.
    let verts = p.polygon_mm.get_ref();
    let span = p.polygon_mm.span();
    if verts.len() < 3 {
        return cx.err(
            span,
            f("polygon_mm"),
            format!("{} vertices; a polygon needs at least 3", verts.len()),
        );
    }
    if verts.len() > safety::MAX_BOUNDARY_VERTICES {
        return cx.err(
            span,
            f("polygon_mm"),
            format!(
                "{} vertices; the safety gate takes at most {}",
                verts.len(),
                safety::MAX_BOUNDARY_VERTICES
            ),
        );
    }
    if verts.iter().flatten().any(|x| !x.is_finite()) {
        return cx.err(span, f("polygon_mm"), "non-finite coordinate");
    }
    let pts: Vec<Point3<f64>> = verts
        .iter()
        .map(|a| Point3::new(a[0], a[1], a[2]) / 1000.0)
        .collect();
    let centroid = pts.iter().fold(Vector3::zeros(), |s, p| s + p.coords) / pts.len() as f64;
    let fit = best_fit_normal(&pts, &centroid);
    let planarity = pts
        .iter()
        .map(|p| (p.coords - centroid).dot(&fit).abs())
        .fold(0.0, f64::max);
    if planarity > PLANE_TOL_M {
        return cx.err(
            span,
            f("polygon_mm"),
            format!(
                "not planar: a vertex is {:.3} mm off the vertices' best plane",
                planarity * 1e3
            ),
        );
    }
    let off = pts
        .iter()
        .map(|q| (q - point).dot(&normal).abs())
        .fold(0.0, f64::max);
    if off > PLANE_TOL_M {
        return cx.err(
            span,
            f("polygon_mm"),
            format!(
                "a vertex lies {:.3} mm off the plane (point_mm, normal); at most {} mm",
                off * 1e3,
                PLANE_TOL_M * 1e3
            ),
        );
    }
    let mut polygon: Vec<Point2<f64>> = pts
        .iter()
        .map(|q| Point2::new((q - point).dot(&u), (q - point).dot(&v)))
        .collect();
    let area = polygon_area(&polygon);
    let extent = polygon
        .iter()
        .map(|a| (a - polygon[0]).norm())
        .fold(0.0, f64::max);
    if extent < 5e-3 {
        let hint = if extent < 5e-6 {
            " (looks like metres; the plan is in millimetres)"
        } else {
            ""
        };
        return cx.err(
            span,
            f("polygon_mm"),
            format!("spans only {:.4} mm; at least 5 mm{hint}", extent * 1e3),
        );
    }
    if extent > 0.3 {
        return cx.err(
            span,
            f("polygon_mm"),
            format!("spans {:.0} mm; at most 300 mm", extent * 1e3),
        );
    }
    if let Some((a, b)) = self_intersection(&polygon) {
        return cx.err(
            span,
            f("polygon_mm"),
            format!("edges {a} and {b} cross: the polygon must be simple"),
        );
    }
    if area < 0.0 {
        polygon.reverse();
    }
    let tool_axis = match &p.tool_axis {
        Some(a) => {
            let axis = unit(cx, a, &f("tool_axis"))?;
            let angle = axis.dot(&normal).clamp(-1.0, 1.0).acos().to_degrees();
            let max = match tool.kind {
                ToolKind::BallBurr => 75.0,
                ToolKind::FlatEndMill => 0.5,
            };
            if angle > max {
                return cx.err(
                    a.span(),
                    f("tool_axis"),
                    format!(
                        "{angle:.1}° from the plane's normal; a {:?} allows at most {max}°",
                        tool.kind
                    ),
                );
            }
            axis
        }
        None => normal,
    };
    let angle = |s: &Option<Spanned<f64>>, n: &str| -> Result<Option<f64>, PlanError> {
        match s {
            Some(a) => Ok(Some(cx.ranged(a, &f(n), -360.0, 360.0, "°")?.to_radians())),
            None => Ok(None),
        }
    };
    Ok(Plane {
        name,
        kind,
        point,
        normal,
        u,
        v,
        polygon,
        tool_axis,
        tool_spin_rad: angle(&p.tool_spin_deg, "tool_spin_deg")?,
        raster_angle_rad: angle(&p.raster_angle_deg, "raster_angle_deg")?.unwrap_or(0.0),
    })
}

/// Normal of the least-squares plane through points (smallest eigenvector of the scatter).
fn best_fit_normal(pts: &[Point3<f64>], c: &Vector3<f64>) -> Vector3<f64> {
    let mut s = nalgebra::Matrix3::zeros();
    for p in pts {
        let d = p.coords - c;
        s += d * d.transpose();
    }
    let e = s.symmetric_eigen();
    let k = e.eigenvalues.imin();
    e.eigenvectors.column(k).into_owned()
}
