//! Scanline geometry in a plane's 2-D coordinates: where a raster line crosses the boundary
//! polygon eroded by the tool radius (the region the tool centre may visit so the whole
//! cutter stays inside the boundary's prism), for any simple polygon, convex or not.

use nalgebra::Point2;

/// An interval `[lo, hi]` along a scanline.
pub type Interval = (f64, f64);

/// The intervals of the horizontal line `y` that lie inside `poly` and at least `r` from every
/// edge, sorted and disjoint. This is the line's intersection with the polygon eroded by a
/// disc of radius `r`: inside-polygon intervals minus, for each edge, the interval where the
/// line passes within `r` of it (the edge's capsule is convex, so that set is one interval).
pub fn eroded_intervals(poly: &[Point2<f64>], y: f64, r: f64, out: &mut Vec<Interval>) {
    out.clear();
    let n = poly.len();
    let mut xs: Vec<f64> = Vec::with_capacity(8);
    for i in 0..n {
        let (a, b) = (poly[i], poly[(i + 1) % n]);
        if (a.y > y) != (b.y > y) {
            xs.push(a.x + (y - a.y) * (b.x - a.x) / (b.y - a.y));
        }
    }
    xs.sort_by(f64::total_cmp);
    let mut blocked: Vec<Interval> = Vec::with_capacity(n);
    for i in 0..n {
        if let Some(iv) = capsule_interval(&poly[i], &poly[(i + 1) % n], y, r) {
            blocked.push(iv);
        }
    }
    blocked.sort_by(|p, q| p.0.total_cmp(&q.0));
    for pair in xs.chunks_exact(2) {
        subtract(pair[0], pair[1], &blocked, out);
    }
}

/// Pushes `[lo, hi]` minus the union of `blocked` (sorted by start) onto `out`.
fn subtract(lo: f64, hi: f64, blocked: &[Interval], out: &mut Vec<Interval>) {
    let mut start = lo;
    for &(b0, b1) in blocked {
        if b1 <= start || b0 >= hi {
            continue;
        }
        if b0 > start {
            out.push((start, b0.min(hi)));
        }
        start = start.max(b1);
        if start >= hi {
            return;
        }
    }
    if start < hi {
        out.push((start, hi));
    }
}

/// Where the line `y` passes within `r` of the segment `ab`.
fn capsule_interval(a: &Point2<f64>, b: &Point2<f64>, y: f64, r: f64) -> Option<Interval> {
    let mut lo = f64::INFINITY;
    let mut hi = f64::NEG_INFINITY;
    for c in [a, b] {
        let dy = y - c.y;
        if dy.abs() <= r {
            let w = (r * r - dy * dy).sqrt();
            lo = lo.min(c.x - w);
            hi = hi.max(c.x + w);
        }
    }
    // The rectangle part: 0 ≤ (P − a)·d ≤ |d|² and |(P − a) × d| ≤ r |d|, linear in x.
    let d = b - a;
    let len2 = d.norm_squared();
    if len2 > 0.0 {
        let len = len2.sqrt();
        let mut t0 = f64::NEG_INFINITY;
        let mut t1 = f64::INFINITY;
        // (x − ax) dx + (y − ay) dy ∈ [0, len²]
        clip(
            d.x,
            (y - a.y) * d.y - a.x * d.x,
            0.0,
            len2,
            &mut t0,
            &mut t1,
        );
        // cross = (x − ax) dy − (y − ay) dx ∈ [−r len, r len]
        clip(
            d.y,
            -(y - a.y) * d.x - a.x * d.y,
            -r * len,
            r * len,
            &mut t0,
            &mut t1,
        );
        if t0 <= t1 {
            lo = lo.min(t0);
            hi = hi.max(t1);
        }
    }
    (lo <= hi).then_some((lo, hi))
}

/// Narrows `[t0, t1]` to the x with `k x + c ∈ [lo, hi]`.
fn clip(k: f64, c: f64, lo: f64, hi: f64, t0: &mut f64, t1: &mut f64) {
    if k == 0.0 {
        if c < lo || c > hi {
            *t0 = f64::INFINITY;
            *t1 = f64::NEG_INFINITY;
        }
        return;
    }
    let (x0, x1) = ((lo - c) / k, (hi - c) / k);
    *t0 = t0.max(x0.min(x1));
    *t1 = t1.min(x0.max(x1));
}

/// Distance from `p` to the polygon's boundary.
pub fn boundary_distance(poly: &[Point2<f64>], p: &Point2<f64>) -> f64 {
    let n = poly.len();
    (0..n)
        .map(|i| {
            let (a, b) = (poly[i], poly[(i + 1) % n]);
            let d = b - a;
            let t = ((p - a).dot(&d) / d.norm_squared().max(f64::MIN_POSITIVE)).clamp(0.0, 1.0);
            (p - (a + d * t)).norm()
        })
        .fold(f64::INFINITY, f64::min)
}

/// True when the straight move from `a` to `b` keeps the tool centre inside the polygon and
/// at least `r − tol` from its boundary (checked every `step`).
pub fn segment_inside_eroded(
    poly: &[Point2<f64>],
    a: &Point2<f64>,
    b: &Point2<f64>,
    r: f64,
    step: f64,
) -> bool {
    let n = ((b - a).norm() / step).ceil().max(1.0) as usize;
    (0..=n).all(|i| {
        let p = a + (b - a) * (i as f64 / n as f64);
        crate::plan::point_in_polygon(&p, poly) && boundary_distance(poly, &p) >= r - 1e-9
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn rect(w: f64, h: f64) -> Vec<Point2<f64>> {
        vec![
            Point2::new(0.0, 0.0),
            Point2::new(w, 0.0),
            Point2::new(w, h),
            Point2::new(0.0, h),
        ]
    }

    #[test]
    fn rectangle_erodes_by_r() {
        let mut out = Vec::new();
        eroded_intervals(&rect(10.0, 4.0), 2.0, 1.0, &mut out);
        assert_eq!(out.len(), 1);
        assert!((out[0].0 - 1.0).abs() < 1e-12 && (out[0].1 - 9.0).abs() < 1e-12);
        // Within r of the bottom edge: nothing.
        eroded_intervals(&rect(10.0, 4.0), 0.5, 1.0, &mut out);
        assert!(out.is_empty());
    }

    #[test]
    fn u_shape_gives_two_intervals_and_respects_the_notch() {
        // A U: outer 0..10 × 0..10 with a notch 4..6 × 4..10.
        let u = vec![
            Point2::new(0.0, 0.0),
            Point2::new(10.0, 0.0),
            Point2::new(10.0, 10.0),
            Point2::new(6.0, 10.0),
            Point2::new(6.0, 4.0),
            Point2::new(4.0, 4.0),
            Point2::new(4.0, 10.0),
            Point2::new(0.0, 10.0),
        ];
        let mut out = Vec::new();
        eroded_intervals(&u, 7.0, 0.5, &mut out);
        assert_eq!(out.len(), 2, "{out:?}");
        assert!((out[0].0 - 0.5).abs() < 1e-12 && (out[0].1 - 3.5).abs() < 1e-12);
        assert!((out[1].0 - 6.5).abs() < 1e-12 && (out[1].1 - 9.5).abs() < 1e-12);
        // Just below the notch's bottom, the notch corners' discs bite into the interval.
        eroded_intervals(&u, 3.8, 0.5, &mut out);
        assert_eq!(out.len(), 2, "{out:?}");
        // Every interval point is at least r from the boundary, and inside.
        for y in [0.6, 2.0, 3.6, 3.8, 4.4, 8.0] {
            eroded_intervals(&u, y, 0.5, &mut out);
            for &(lo, hi) in &out {
                for k in 0..=20 {
                    let p = Point2::new(lo + (hi - lo) * k as f64 / 20.0, y);
                    assert!(
                        crate::plan::point_in_polygon(&Point2::new(p.x, p.y), &u)
                            || k == 0
                            || k == 20
                    );
                    assert!(boundary_distance(&u, &p) >= 0.5 - 1e-9, "{y} {p:?}");
                }
            }
        }
    }

    #[test]
    fn slanted_edge_clearance() {
        let tri = vec![
            Point2::new(0.0, 0.0),
            Point2::new(10.0, 0.0),
            Point2::new(0.0, 10.0),
        ];
        let mut out = Vec::new();
        eroded_intervals(&tri, 3.0, 1.0, &mut out);
        assert_eq!(out.len(), 1);
        // Right end where the distance to x + y = 10 equals 1: x = 7 − √2.
        assert!((out[0].1 - (7.0 - 2f64.sqrt())).abs() < 1e-12, "{out:?}");
        assert!((out[0].0 - 1.0).abs() < 1e-12);
        assert!(segment_inside_eroded(
            &tri,
            &Point2::new(1.0, 1.0),
            &Point2::new(1.0, 7.0),
            1.0,
            0.1
        ));
        assert!(!segment_inside_eroded(
            &tri,
            &Point2::new(1.0, 1.0),
            &Point2::new(6.0, 6.0),
            1.0,
            0.1
        ));
    }
}
