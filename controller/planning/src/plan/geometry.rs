//! Small 2-D polygon helpers shared by validation, pass generation and the gate's users:
//! point-in-polygon, signed area, simplicity, and the in-plane basis of a normal.

use nalgebra::{Point2, Unit, Vector3};

/// True when `p` lies inside the polygon (even–odd rule; points exactly on an edge may fall
/// either way).
pub fn point_in_polygon(p: &Point2<f64>, poly: &[Point2<f64>]) -> bool {
    let n = poly.len();
    let mut inside = false;
    let mut j = n.wrapping_sub(1);
    for i in 0..n {
        let (a, b) = (poly[i], poly[j]);
        if (a.y > p.y) != (b.y > p.y) {
            let x = a.x + (p.y - a.y) * (b.x - a.x) / (b.y - a.y);
            if p.x < x {
                inside = !inside;
            }
        }
        j = i;
    }
    inside
}

/// Signed area (shoelace), positive for counter-clockwise vertices.
pub fn polygon_area(poly: &[Point2<f64>]) -> f64 {
    let n = poly.len();
    (0..n)
        .map(|i| {
            let (a, b) = (poly[i], poly[(i + 1) % n]);
            a.x * b.y - b.x * a.y
        })
        .sum::<f64>()
        / 2.0
}

/// The first pair of non-adjacent edges that cross, if any (a simple polygon has none).
pub fn self_intersection(poly: &[Point2<f64>]) -> Option<(usize, usize)> {
    let n = poly.len();
    for i in 0..n {
        for j in (i + 1)..n {
            if j == i + 1 || (i == 0 && j == n - 1) {
                continue;
            }
            let (a, b) = (poly[i], poly[(i + 1) % n]);
            let (c, d) = (poly[j], poly[(j + 1) % n]);
            if segments_cross(&a, &b, &c, &d) {
                return Some((i, j));
            }
        }
    }
    None
}

fn segments_cross(a: &Point2<f64>, b: &Point2<f64>, c: &Point2<f64>, d: &Point2<f64>) -> bool {
    let o = |p: &Point2<f64>, q: &Point2<f64>, r: &Point2<f64>| (q - p).perp(&(r - p));
    let (d1, d2) = (o(c, d, a), o(c, d, b));
    let (d3, d4) = (o(a, b, c), o(a, b, d));
    (d1 > 0.0) != (d2 > 0.0)
        && (d3 > 0.0) != (d4 > 0.0)
        && d1 != 0.0
        && d2 != 0.0
        && d3 != 0.0
        && d4 != 0.0
}

/// The in-plane basis of a plane with normal `n`: `u` is the CT x axis (mediolateral)
/// projected into the plane — or y when the normal is within 30° of x — and `v = n × u`.
pub fn plane_basis(n: &Unit<Vector3<f64>>) -> (Unit<Vector3<f64>>, Unit<Vector3<f64>>) {
    let seed = if n.x.abs() < 0.866 {
        Vector3::x()
    } else {
        Vector3::y()
    };
    let u = Unit::new_normalize(seed - n.into_inner() * seed.dot(n));
    let v = Unit::new_normalize(n.cross(&u));
    (u, v)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn square() -> Vec<Point2<f64>> {
        vec![
            Point2::new(0.0, 0.0),
            Point2::new(1.0, 0.0),
            Point2::new(1.0, 1.0),
            Point2::new(0.0, 1.0),
        ]
    }

    #[test]
    fn inside_area_simple() {
        let s = square();
        assert!(point_in_polygon(&Point2::new(0.5, 0.5), &s));
        assert!(!point_in_polygon(&Point2::new(1.5, 0.5), &s));
        assert!((polygon_area(&s) - 1.0).abs() < 1e-15);
        assert_eq!(self_intersection(&s), None);
        let bow = vec![
            Point2::new(0.0, 0.0),
            Point2::new(1.0, 1.0),
            Point2::new(1.0, 0.0),
            Point2::new(0.0, 1.0),
        ];
        assert!(self_intersection(&bow).is_some());
    }

    #[test]
    fn basis_is_right_handed() {
        for n in [
            Vector3::z(),
            -Vector3::y(),
            Vector3::new(0.0, 1.0, -1.0),
            Vector3::x(),
        ] {
            let n = Unit::new_normalize(n);
            let (u, v) = plane_basis(&n);
            assert!(u.dot(&n).abs() < 1e-15 && v.dot(&n).abs() < 1e-15);
            assert!((u.cross(&v) - n.into_inner()).norm() < 1e-15);
        }
    }
}
