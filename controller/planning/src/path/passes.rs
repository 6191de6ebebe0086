//! Milling passes of one plane, in the CT frame: the slab of bone above the plane inside its
//! boundary (from the model points), cut in equal layers from the top down (the last exactly
//! on the plane), each layer a raster over the boundary eroded by the tool radius and limited
//! to where bone stands, linked into runs of approach, plunge, cuts, lift and retract.

use nalgebra::{Point2, Point3, Rotation2, Vector2};

use super::raster::{Interval, eroded_intervals, segment_inside_eroded};
use super::{Move, PathError, SegmentKind};
use crate::plan::{Cutting, LAYER_RANGE_M, Plane, Tool, point_in_polygon};

/// What the pass generator found and made for one plane (CT frame, SI units).
#[derive(Debug, Clone, PartialEq)]
pub struct PlanePasses {
    /// Index of the plane in the plan.
    pub plane: usize,
    /// Highest bone inside the boundary, above the plane, m.
    pub bone_height_m: f64,
    /// Top of the slab (bone height plus margin, raised if needed for equal 2–3 mm layers), m.
    pub top_m: f64,
    /// Height of the tool centre during rapid moves, m above the plane.
    pub rapid_height_m: f64,
    /// Thickness of each layer from the top down, m (all equal).
    pub layers_m: Vec<f64>,
    /// The raster lines of each layer in plane coordinates (tool centre), for drawings.
    pub rasters: Vec<Vec<(Point2<f64>, Point2<f64>)>>,
    /// The moves, tool centre positions in CT (orientation comes later).
    pub moves: Vec<Move>,
}

/// Equal layers for a slab of height `h`: their count and thickness, and the (possibly
/// raised) slab top. Thickness within `[lo, hi]`, nearest `nominal`.
pub fn layering(h: f64, nominal: f64, lo: f64, hi: f64) -> (usize, f64, f64) {
    let n_min = (h / hi).ceil().max(1.0) as usize;
    let n_max = (h / lo).floor() as usize;
    if n_max >= n_min {
        let n = (n_min..=n_max)
            .min_by(|&a, &b| {
                ((h / a as f64) - nominal)
                    .abs()
                    .total_cmp(&((h / b as f64) - nominal).abs())
            })
            .unwrap_or(n_min);
        (n, h / n as f64, h)
    } else {
        // No equal split fits (a slab thinner than `lo`, or between `hi` and 2·`lo`): raise the
        // top into the air until the thinnest allowed layers fit.
        (n_min, lo, lo * n_min as f64)
    }
}

/// Generates the passes of plane `index` over bone model points (CT, m).
pub fn plane_passes(
    index: usize,
    plane: &Plane,
    tool: &Tool,
    cutting: &Cutting,
    bone: &[Point3<f64>],
) -> Result<PlanePasses, PathError> {
    let r = tool.radius_m;
    let rot = Rotation2::new(-plane.raster_angle_rad);
    let poly: Vec<Point2<f64>> = plane.polygon.iter().map(|p| rot * p).collect();
    let (mut lo, mut hi) = (
        Vector2::repeat(f64::INFINITY),
        Vector2::repeat(f64::NEG_INFINITY),
    );
    for p in &poly {
        lo = lo.inf(&p.coords);
        hi = hi.sup(&p.coords);
    }
    // Bone points in raster coordinates: (a, b, h). Those inside the polygon make the slab;
    // those near it decide the rapid height.
    let near = r + 0.01;
    let mut inside: Vec<[f64; 3]> = Vec::new();
    let mut highest_near = f64::NEG_INFINITY;
    for p in bone {
        let h = plane.height(p);
        let ab = rot * plane.to_plane(p);
        if ab.x < lo.x - near || ab.x > hi.x + near || ab.y < lo.y - near || ab.y > hi.y + near {
            continue;
        }
        highest_near = highest_near.max(h);
        if h > 0.0 && point_in_polygon(&ab, &poly) {
            inside.push([ab.x, ab.y, h]);
        }
    }
    let bone_height = inside
        .iter()
        .map(|p| p[2])
        .fold(f64::NEG_INFINITY, f64::max);
    if inside.is_empty() {
        return Err(PathError::NoBone {
            plane: plane.name.clone(),
        });
    }
    let forced_layers = cutting.forced_layer_thickness;
    let (lo_t, hi_t) = if forced_layers {
        (cutting.layer_thickness_m, cutting.layer_thickness_m)
    } else {
        (LAYER_RANGE_M.0, LAYER_RANGE_M.1)
    };
    let slab = bone_height + cutting.margin_m;
    let (n_layers, t, top) = if forced_layers {
        let n = (slab / cutting.layer_thickness_m).ceil().max(1.0) as usize;
        (n, slab / n as f64, slab)
    } else {
        layering(slab, cutting.layer_thickness_m, lo_t, hi_t)
    };
    let tcp = tool.tcp_height_m();
    let rapid_h = top.max(highest_near) + cutting.clearance_m + tcp;
    let to_ct = |a: f64, b: f64, h: f64| plane.from_plane(&(rot.inverse() * Point2::new(a, b)), h);
    let mut out = PlanePasses {
        plane: index,
        bone_height_m: bone_height,
        top_m: top,
        rapid_height_m: rapid_h,
        layers_m: vec![t; n_layers],
        rasters: Vec::with_capacity(n_layers),
        moves: Vec::new(),
    };
    let mut ivs: Vec<Interval> = Vec::new();
    for k in 0..n_layers {
        let mut pass = 0usize;
        let bottom = if k + 1 == n_layers {
            0.0
        } else {
            top - (k + 1) as f64 * t
        };
        let material_top = if k == 0 { top } else { bottom + t };
        let cut_h = bottom + tcp;
        let approach_h = material_top + cutting.approach_m + tcp;
        let stepover = if k + 1 == n_layers {
            cutting.finish_stepover_m
        } else {
            cutting.rough_stepover_m
        };
        // Raster lines over the eroded polygon.
        let (b0, b1) = (lo.y + r, hi.y - r);
        let n_lines = if b1 > b0 {
            ((b1 - b0) / stepover).ceil() as usize + 1
        } else {
            1
        };
        let spacing = if n_lines > 1 {
            (b1 - b0) / (n_lines - 1) as f64
        } else {
            0.0
        };
        let band = spacing / 2.0 + 1e-9;
        // Per line: the extent of bone above this layer's bottom, within half a spacing.
        let mut extent = vec![(f64::INFINITY, f64::NEG_INFINITY); n_lines];
        for p in inside.iter().filter(|p| p[2] > bottom) {
            let (i0, i1) = if spacing > 0.0 {
                (
                    ((p[1] - band - b0) / spacing).ceil().max(0.0) as usize,
                    ((p[1] + band - b0) / spacing).floor(),
                )
            } else {
                (0, 0.0)
            };
            if i1 < 0.0 {
                continue;
            }
            for e in extent
                .iter_mut()
                .take((i1 as usize + 1).min(n_lines))
                .skip(i0)
            {
                e.0 = e.0.min(p[0]);
                e.1 = e.1.max(p[0]);
            }
        }
        let mut segs: Vec<(f64, f64, f64)> = Vec::new(); // (b, a_lo, a_hi)
        for (i, e) in extent.iter().enumerate() {
            if e.0 > e.1 {
                continue;
            }
            let b = if n_lines > 1 {
                b0 + i as f64 * spacing
            } else {
                (lo.y + hi.y) / 2.0
            };
            eroded_intervals(&poly, b, r, &mut ivs);
            // Bone extent, widened by half a radius so the cutter's flank clears the ends.
            let (e0, e1) = (e.0 - r / 2.0, e.1 + r / 2.0);
            for &(x0, x1) in &ivs {
                let (a0, a1) = (x0.max(e0), x1.min(e1));
                if a1 >= a0 {
                    segs.push((b, a0, a1));
                }
            }
        }
        out.rasters.push(
            segs.iter()
                .map(|&(b, a0, a1)| {
                    (
                        rot.inverse() * Point2::new(a0, b),
                        rot.inverse() * Point2::new(a1, b),
                    )
                })
                .collect(),
        );
        // Order: greedy nearest endpoint; link at depth when short and inside the eroded region.
        let mut used = vec![false; segs.len()];
        let mut cur: Option<Point2<f64>> = None;
        for _ in 0..segs.len() {
            let here = cur.unwrap_or(Point2::new(f64::NEG_INFINITY, f64::NEG_INFINITY));
            let mut best: Option<(f64, usize, bool)> = None;
            for (j, s) in segs.iter().enumerate() {
                if used[j] {
                    continue;
                }
                for (rev, end) in [
                    (false, Point2::new(s.1, s.0)),
                    (true, Point2::new(s.2, s.0)),
                ] {
                    let d = if cur.is_some() {
                        (end - here).norm()
                    } else {
                        s.0 * 1e6 + end.x
                    };
                    if best.is_none_or(|(bd, _, _)| d < bd) {
                        best = Some((d, j, rev));
                    }
                }
            }
            let Some((_, j, rev)) = best else { break };
            used[j] = true;
            let (b, a0, a1) = segs[j];
            let (start, end) = if rev {
                (Point2::new(a1, b), Point2::new(a0, b))
            } else {
                (Point2::new(a0, b), Point2::new(a1, b))
            };
            let link = cur.is_some_and(|c| {
                (start - c).norm() <= 1.5 * spacing.max(stepover)
                    && segment_inside_eroded(&poly, &c, &start, r, 0.2e-3)
            });
            let prev = pass.saturating_sub(1);
            let mv = |kind, pass, from: Point3<f64>, to: Point3<f64>, speed| {
                Move::new(kind, index, k, pass, from, to, speed)
            };
            if link {
                let c = cur.unwrap_or(start);
                out.moves.push(mv(
                    SegmentKind::Cut,
                    pass,
                    to_ct(c.x, c.y, cut_h),
                    to_ct(start.x, start.y, cut_h),
                    cutting.feed_m_s,
                ));
            } else {
                if let Some(c) = cur {
                    out.moves.push(mv(
                        SegmentKind::Lift,
                        prev,
                        to_ct(c.x, c.y, cut_h),
                        to_ct(c.x, c.y, approach_h),
                        cutting.plunge_feed_m_s,
                    ));
                    out.moves.push(mv(
                        SegmentKind::Retract,
                        prev,
                        to_ct(c.x, c.y, approach_h),
                        to_ct(c.x, c.y, rapid_h),
                        cutting.rapid_m_s,
                    ));
                    out.moves.push(mv(
                        SegmentKind::Rapid,
                        pass,
                        to_ct(c.x, c.y, rapid_h),
                        to_ct(start.x, start.y, rapid_h),
                        cutting.rapid_m_s,
                    ));
                } else if let Some(last) = out.moves.last().map(|m| m.to) {
                    // From the previous layer's retract point.
                    out.moves.push(mv(
                        SegmentKind::Rapid,
                        pass,
                        last,
                        to_ct(start.x, start.y, rapid_h),
                        cutting.rapid_m_s,
                    ));
                }
                out.moves.push(mv(
                    SegmentKind::Approach,
                    pass,
                    to_ct(start.x, start.y, rapid_h),
                    to_ct(start.x, start.y, approach_h),
                    cutting.rapid_m_s,
                ));
                out.moves.push(mv(
                    SegmentKind::Plunge,
                    pass,
                    to_ct(start.x, start.y, approach_h),
                    to_ct(start.x, start.y, cut_h),
                    cutting.plunge_feed_m_s,
                ));
            }
            out.moves.push(mv(
                SegmentKind::Cut,
                pass,
                to_ct(start.x, start.y, cut_h),
                to_ct(end.x, end.y, cut_h),
                cutting.feed_m_s,
            ));
            cur = Some(end);
            pass += 1;
        }
        if let Some(c) = cur {
            let p = pass.saturating_sub(1);
            out.moves.push(Move::new(
                SegmentKind::Lift,
                index,
                k,
                p,
                to_ct(c.x, c.y, cut_h),
                to_ct(c.x, c.y, approach_h),
                cutting.plunge_feed_m_s,
            ));
            out.moves.push(Move::new(
                SegmentKind::Retract,
                index,
                k,
                p,
                to_ct(c.x, c.y, approach_h),
                to_ct(c.x, c.y, rapid_h),
                cutting.rapid_m_s,
            ));
        }
    }
    // Drop zero-length moves (a lift that starts at its own end, a rapid to where it is).
    out.moves.retain(|m| (m.to - m.from).norm() > 1e-9);
    Ok(out)
}
