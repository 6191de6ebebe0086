//! Signed-distance primitives and blending operators the bone shapes are built from.
//!
//! Every primitive here is an exact Euclidean distance (negative inside). The blends are the
//! quadratic polynomial smooth minimum and maximum: their gradient is a convex combination of
//! the operands' gradients, so a blend of 1-Lipschitz fields is again 1-Lipschitz — a distance
//! *bound*, safe for sphere tracing and voxelisation, exact away from the blend zones.
//!
//! Shape-independent constants are precomputed in the constructors so that evaluation is a
//! handful of multiply-adds and one square root, with no allocation.

use nalgebra::{Matrix3, SVector, Vector2, Vector3};

/// Quadratic polynomial smooth minimum with blend radius `k` (units of the operands).
///
/// Equals `min(a, b)` when `|a - b| >= k`; below it by at most `k / 4`.
#[inline]
pub fn smin(a: f64, b: f64, k: f64) -> f64 {
    let h = (k - (a - b).abs()).max(0.0) / k;
    a.min(b) - h * h * k * 0.25
}

/// Quadratic polynomial smooth maximum (intersection, or subtraction with `-b`).
#[inline]
pub fn smax(a: f64, b: f64, k: f64) -> f64 {
    -smin(-a, -b, k)
}

/// `smin(d, x, k)` that evaluates `x` only when its lower bound `lb` (any `lb <= x`) is within
/// `k` of `d`: otherwise the blend is exactly `d`, so the result is bit-identical either way.
#[inline]
pub fn smin_lazy(d: f64, lb: f64, k: f64, x: impl FnOnce() -> f64) -> f64 {
    if lb >= d + k { d } else { smin(d, x(), k) }
}

/// `smax(d, -x, k)` (subtracting the shape of `x`) that evaluates `x` only when its lower bound
/// `lb` allows it to matter; bit-identical to the eager form.
#[inline]
pub fn ssub_lazy(d: f64, lb: f64, k: f64, x: impl FnOnce() -> f64) -> f64 {
    if lb >= k - d { d } else { smax(d, -x(), k) }
}

/// `min(d, x)` that evaluates `x` only when its lower bound `lb` is below `d`.
#[inline]
pub fn min_lazy(d: f64, lb: f64, x: impl FnOnce() -> f64) -> f64 {
    if lb >= d { d } else { d.min(x()) }
}

/// Sphere of radius `r` about `c`.
#[derive(Debug, Clone, Copy)]
pub struct Sphere {
    c: Vector3<f64>,
    r: f64,
}

impl Sphere {
    /// A sphere centred at `c` with radius `r`.
    pub fn new(c: Vector3<f64>, r: f64) -> Self {
        Self { c, r }
    }

    /// Signed distance from `p`.
    #[inline]
    pub fn dist(&self, p: &Vector3<f64>) -> f64 {
        (p - self.c).norm() - self.r
    }

    /// A lower bound of [`Sphere::dist`] without a square root (the largest coordinate
    /// difference is at most the Euclidean distance).
    #[inline]
    pub fn lower_bound(&self, p: &Vector3<f64>) -> f64 {
        (p - self.c).abs().max() - self.r
    }
}

/// Capsule: all points within `r` of the segment `a`–`b`.
#[derive(Debug, Clone, Copy)]
pub struct Capsule {
    a: Vector3<f64>,
    ba: Vector3<f64>,
    inv_ba2: f64,
    r: f64,
}

impl Capsule {
    /// The capsule around segment `a`–`b` (distinct points) with radius `r`.
    pub fn new(a: Vector3<f64>, b: Vector3<f64>, r: f64) -> Self {
        let ba = b - a;
        Self {
            a,
            ba,
            inv_ba2: 1.0 / ba.norm_squared(),
            r,
        }
    }

    /// Signed distance from `p`.
    #[inline]
    pub fn dist(&self, p: &Vector3<f64>) -> f64 {
        let pa = p - self.a;
        let h = (pa.dot(&self.ba) * self.inv_ba2).clamp(0.0, 1.0);
        (pa - self.ba * h).norm() - self.r
    }
}

/// The convex hull of two balls in `D` dimensions: a ball of radius `r1` at `a` and one of
/// radius `r2` at `b` (a round cone in 3D, an "uneven capsule" in the plane), with its exact
/// signed distance.
#[derive(Debug, Clone, Copy)]
pub struct RoundHull<const D: usize> {
    a: SVector<f64, D>,
    ba: SVector<f64, D>,
    l2: f64,
    rr: f64,
    a2: f64,
    il2: f64,
    r1: f64,
    r2: f64,
}

/// Round cone: the convex hull of a sphere of radius `r1` at `a` and one of radius `r2` at `b`.
pub type RoundCone = RoundHull<3>;

/// Planar profile: the hull of two discs (an "uneven capsule"), exact 2D distance.
pub type Profile2 = RoundHull<2>;

impl<const D: usize> RoundHull<D> {
    /// The hull of ball (`a`, `r1`) and ball (`b`, `r2`); neither may contain the other.
    pub fn new(a: SVector<f64, D>, b: SVector<f64, D>, r1: f64, r2: f64) -> Self {
        let ba = b - a;
        let l2 = ba.norm_squared();
        let rr = r1 - r2;
        Self {
            a,
            ba,
            l2,
            rr,
            a2: l2 - rr * rr,
            il2: 1.0 / l2,
            r1,
            r2,
        }
    }

    /// Signed distance from `p` (exact; single square root).
    #[inline]
    pub fn dist(&self, p: &SVector<f64, D>) -> f64 {
        let pa = p - self.a;
        let y = pa.dot(&self.ba);
        let z = y - self.l2;
        let x2 = (pa * self.l2 - self.ba * y).norm_squared();
        let y2 = y * y * self.l2;
        let z2 = z * z * self.l2;
        let k = self.rr.signum() * self.rr * self.rr * x2;
        if z.signum() * self.a2 * z2 > k {
            return (x2 + z2).sqrt() * self.il2 - self.r2;
        }
        if y.signum() * self.a2 * y2 < k {
            return (x2 + y2).sqrt() * self.il2 - self.r1;
        }
        ((x2 * self.a2 * self.il2).sqrt() + y * self.rr) * self.il2 - self.r1
    }
}

/// Extrusion of a planar field along the third axis, `|w - centre| <= half`, with its edges
/// rounded by `round`. Exact when the planar field is exact: the rounded extrusion is the
/// `round` offset of the extrusion of the profile shrunk by `round`.
#[inline]
pub fn extrude_rounded(d2: f64, w: f64, centre: f64, half: f64, round: f64) -> f64 {
    let dx = d2 + round;
    let dw = (w - centre).abs() - (half - round);
    let outside = Vector2::new(dx.max(0.0), dw.max(0.0)).norm();
    dx.max(dw).min(0.0) + outside - round
}

/// A rigid local frame: `to_local(p) = rot * (p - origin)` (rotation only, so distances
/// evaluated in the local frame are distances in the parent frame).
#[derive(Debug, Clone, Copy)]
pub struct Frame {
    origin: Vector3<f64>,
    rot: Matrix3<f64>,
}

impl Frame {
    /// A frame at `origin` whose local axes are the parent's rotated by `-angle_rad` about z
    /// (so a shape drawn along the local axes appears rotated by `+angle_rad`).
    pub fn about_z(origin: Vector3<f64>, angle_rad: f64) -> Self {
        let (s, c) = angle_rad.sin_cos();
        let rot = Matrix3::new(c, s, 0.0, -s, c, 0.0, 0.0, 0.0, 1.0);
        Self { origin, rot }
    }

    /// A frame at `origin` rotated by `+angle_rad` about x (see [`Frame::about_z`]).
    pub fn about_x(origin: Vector3<f64>, angle_rad: f64) -> Self {
        let (s, c) = angle_rad.sin_cos();
        let rot = Matrix3::new(1.0, 0.0, 0.0, 0.0, c, s, 0.0, -s, c);
        Self { origin, rot }
    }

    /// Parent coordinates into this frame's coordinates.
    #[inline]
    pub fn to_local(&self, p: &Vector3<f64>) -> Vector3<f64> {
        self.rot * (p - self.origin)
    }

    /// This frame's coordinates back into the parent's.
    #[inline]
    pub fn to_parent(&self, q: &Vector3<f64>) -> Vector3<f64> {
        self.rot.transpose() * q + self.origin
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Brute-force distance to the hull of two spheres: the hull is the union of the spheres
    /// with linearly interpolated centre and radius, so outside it the distance is the least
    /// distance to one of them; inside, that least value is an upper bound of the signed
    /// distance (each sphere lies inside the hull).
    fn hull_dist(p: &Vector3<f64>, a: Vector3<f64>, b: Vector3<f64>, r1: f64, r2: f64) -> f64 {
        (0..=20_000)
            .map(|i| {
                let t = i as f64 / 20_000.0;
                (p - (a + (b - a) * t)).norm() - (r1 + (r2 - r1) * t)
            })
            .fold(f64::INFINITY, f64::min)
    }

    #[test]
    fn round_cone_is_exact_outside_and_bounded_inside() {
        let a = Vector3::new(1.0, -2.0, 3.0);
        let b = Vector3::new(4.0, 5.0, 20.0);
        let cone = RoundCone::new(a, b, 6.0, 3.0);
        for i in 0..400 {
            let t = i as f64 * 0.37;
            let p = Vector3::new(
                15.0 * t.sin(),
                12.0 * (1.3 * t).cos(),
                12.0 + 15.0 * (0.7 * t).sin(),
            );
            let d = cone.dist(&p);
            let brute = hull_dist(&p, a, b, 6.0, 3.0);
            assert!(d <= brute + 1e-9, "{d} vs {brute} at {p:?}");
            if d > 0.0 {
                assert!(brute - d < 1e-4, "{d} vs {brute} at {p:?}");
            }
        }
    }

    #[test]
    fn profile2_matches_round_cone_in_its_plane() {
        let cone = RoundCone::new(
            Vector3::new(0.0, 0.0, 0.0),
            Vector3::new(10.0, 3.0, 0.0),
            5.0,
            2.0,
        );
        let prof = Profile2::new(Vector2::new(0.0, 0.0), Vector2::new(10.0, 3.0), 5.0, 2.0);
        for i in 0..200 {
            let t = i as f64 * 0.21;
            let p = Vector2::new(20.0 * t.sin(), 15.0 * (0.9 * t).cos());
            let d3 = cone.dist(&Vector3::new(p.x, p.y, 0.0));
            assert!((prof.dist(&p) - d3).abs() < 1e-12);
        }
    }

    #[test]
    fn capsule_and_sphere_distances() {
        let c = Capsule::new(
            Vector3::new(0.0, 0.0, 0.0),
            Vector3::new(0.0, 0.0, 10.0),
            2.0,
        );
        assert!((c.dist(&Vector3::new(5.0, 0.0, 5.0)) - 3.0).abs() < 1e-12);
        assert!((c.dist(&Vector3::new(0.0, 0.0, 15.0)) - 3.0).abs() < 1e-12);
        assert!((c.dist(&Vector3::new(0.0, 0.0, 5.0)) + 2.0).abs() < 1e-12);
        let s = Sphere::new(Vector3::new(1.0, 1.0, 1.0), 1.0);
        assert!((s.dist(&Vector3::new(1.0, 1.0, 4.0)) - 2.0).abs() < 1e-12);
        for i in 0..100 {
            let t = f64::from(i) * 0.3;
            let p = Vector3::new(3.0 * t.sin(), 2.0 * t.cos(), t - 15.0);
            assert!(s.lower_bound(&p) <= s.dist(&p));
        }
    }

    #[test]
    fn rounded_extrusion_of_a_disc_is_a_rounded_cylinder() {
        // Disc of radius 5 extruded to |w| <= 3 with 1 mm rounding.
        let d = |x: f64, w: f64| extrude_rounded(x - 5.0, w, 0.0, 3.0, 1.0);
        assert!((d(0.0, 3.0)).abs() < 1e-12); // top face centre
        assert!((d(5.0, 0.0)).abs() < 1e-12); // side
        assert!((d(0.0, 5.0) - 2.0).abs() < 1e-12);
        // Corner: the rounding circle is centred at (4, 2) with radius 1.
        let corner = d(4.0 + 2f64.sqrt(), 2.0 + 2f64.sqrt());
        assert!((corner - 1.0).abs() < 1e-12);
    }

    #[test]
    fn smooth_blends_stay_within_their_bounds() {
        for (a, b) in [(0.0, 0.0), (1.0, 0.5), (-2.0, 3.0), (4.0, 4.1)] {
            let k = 2.0;
            let m = smin(a, b, k);
            assert!(m <= a.min(b) && m >= a.min(b) - k / 4.0);
            let x = smax(a, b, k);
            assert!(x >= a.max(b) && x <= a.max(b) + k / 4.0);
        }
        assert_eq!(smin(0.0, 5.0, 2.0), 0.0);
    }

    #[test]
    fn lazy_blends_are_bit_identical_to_eager_ones() {
        for i in 0..1000 {
            let t = f64::from(i) * 0.013;
            let (d, x) = (3.0 * t.sin(), 4.0 * (1.7 * t).cos());
            for lb in [x - 5.0, x - 1.0, x] {
                assert_eq!(
                    smin_lazy(d, lb, 2.0, || x).to_bits(),
                    smin(d, x, 2.0).to_bits()
                );
                assert_eq!(
                    ssub_lazy(d, lb, 2.0, || x).to_bits(),
                    smax(d, -x, 2.0).to_bits()
                );
                assert_eq!(min_lazy(d, lb, || x).to_bits(), d.min(x).to_bits());
            }
        }
    }

    #[test]
    fn frames_are_rigid() {
        let f = Frame::about_z(Vector3::new(1.0, 2.0, 3.0), 0.3);
        let p = Vector3::new(-4.0, 5.0, 6.0);
        let q = f.to_local(&p);
        assert!((f.to_parent(&q) - p).norm() < 1e-12);
        assert!(((q).norm() - (p - Vector3::new(1.0, 2.0, 3.0)).norm()).abs() < 1e-12);
        let g = Frame::about_x(Vector3::zeros(), 0.5);
        assert!((g.to_parent(&g.to_local(&p)) - p).norm() < 1e-12);
    }
}
