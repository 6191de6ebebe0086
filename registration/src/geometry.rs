//! Rigid-transform geometry shared by every stage: the closed-form least-squares fit of one
//! point set onto another (SVD with the reflection guard, Arun/Umeyama — equivalent to Horn's
//! quaternion method), rotations about a point, and the distance between two transforms.
//!
//! Everything here is allocation-free (fixed-size nalgebra types) so the ICP loop can use it.

use nalgebra::{Isometry3, Matrix3, Point3, Translation3, UnitQuaternion, Vector3};

/// Accumulates corresponding point pairs `(src, dst)` for a rigid fit `dst ≈ T · src`
/// without storing them. Sums are kept relative to a reference point to avoid cancellation.
#[derive(Debug, Clone, Copy)]
pub struct RigidFitAccumulator {
    n: f64,
    origin: Vector3<f64>,
    sum_src: Vector3<f64>,
    sum_dst: Vector3<f64>,
    sum_cross: Matrix3<f64>,
}

impl RigidFitAccumulator {
    /// An empty accumulator; `origin` should be near the points (e.g. the first one).
    pub fn new(origin: Point3<f64>) -> Self {
        RigidFitAccumulator {
            n: 0.0,
            origin: origin.coords,
            sum_src: Vector3::zeros(),
            sum_dst: Vector3::zeros(),
            sum_cross: Matrix3::zeros(),
        }
    }

    /// Adds one pair.
    #[inline]
    pub fn add(&mut self, src: &Point3<f64>, dst: &Point3<f64>) {
        let s = src.coords - self.origin;
        let d = dst.coords - self.origin;
        self.n += 1.0;
        self.sum_src += s;
        self.sum_dst += d;
        self.sum_cross += s * d.transpose();
    }

    /// Number of pairs added.
    pub fn count(&self) -> usize {
        self.n as usize
    }

    /// The least-squares rigid transform, or `None` with fewer than 3 pairs or when the
    /// source points are (numerically) collinear.
    #[must_use]
    pub fn solve(&self) -> Option<Isometry3<f64>> {
        if self.n < 3.0 {
            return None;
        }
        let cs = self.sum_src / self.n;
        let cd = self.sum_dst / self.n;
        let h = self.sum_cross - self.n * cs * cd.transpose();
        let svd = h.svd(true, true);
        let (u, v_t) = (svd.u?, svd.v_t?);
        let mut s = svd.singular_values;
        s.as_mut_slice()
            .sort_by(|a, b| b.partial_cmp(a).unwrap_or(core::cmp::Ordering::Equal));
        if !(s[0] > 0.0) || s[1] <= 1e-12 * s[0] {
            return None;
        }
        let v = v_t.transpose();
        let d = (v * u.transpose()).determinant();
        let guard = Matrix3::from_diagonal(&Vector3::new(1.0, 1.0, d.signum()));
        let r = v * guard * u.transpose();
        let rot = UnitQuaternion::from_matrix(&r);
        let t = (cd + self.origin) - rot * (cs + self.origin);
        Some(Isometry3::from_parts(Translation3::from(t), rot))
    }
}

/// The least-squares rigid transform mapping `src[i]` onto `dst[i]`.
/// `None` with fewer than 3 pairs, mismatched lengths, or collinear sources.
#[must_use]
pub fn fit_rigid(src: &[Point3<f64>], dst: &[Point3<f64>]) -> Option<Isometry3<f64>> {
    if src.len() != dst.len() || src.is_empty() {
        return None;
    }
    let mut acc = RigidFitAccumulator::new(src[0]);
    for (s, d) in src.iter().zip(dst) {
        acc.add(s, d);
    }
    acc.solve()
}

/// The rigid motion rotating by `rot` about `center` (which stays fixed).
pub fn rotation_about(center: &Point3<f64>, rot: &UnitQuaternion<f64>) -> Isometry3<f64> {
    let c = Translation3::from(center.coords);
    c * Isometry3::from_parts(Translation3::identity(), *rot) * c.inverse()
}

/// How far apart two transforms are, in the paper's terms: the angle of `a · b⁻¹` (rad) and
/// the distance by which it moves `at` (m).
pub fn transform_difference(
    a: &Isometry3<f64>,
    b: &Isometry3<f64>,
    at: &Point3<f64>,
) -> (f64, f64) {
    let e = a * b.inverse();
    (e.rotation.angle(), (e * at - at).norm())
}

/// Centroid of a non-empty point set (the origin for an empty one).
pub fn centroid(points: &[Point3<f64>]) -> Point3<f64> {
    if points.is_empty() {
        return Point3::origin();
    }
    let sum = points
        .iter()
        .fold(Vector3::zeros(), |acc: Vector3<f64>, p| acc + p.coords);
    Point3::from(sum / points.len() as f64)
}

/// RMS distance of a point set from its centroid (0 for an empty one): the length that turns
/// a rotation into a displacement.
pub fn rms_radius(points: &[Point3<f64>]) -> f64 {
    let c = centroid(points);
    (points.iter().map(|p| (p - c).norm_squared()).sum::<f64>() / points.len().max(1) as f64).sqrt()
}

/// Principal spreads of a point set: the RMS distances from the centroid along its three
/// principal axes, largest first, and the axes (columns).
pub fn principal_spreads(points: &[Point3<f64>]) -> (Vector3<f64>, Matrix3<f64>) {
    let c = centroid(points);
    let mut cov = Matrix3::zeros();
    for p in points {
        let d = p - c;
        cov += d * d.transpose();
    }
    if !points.is_empty() {
        cov /= points.len() as f64;
    }
    let eig = cov.symmetric_eigen();
    let mut idx = [0usize, 1, 2];
    idx.sort_by(|&a, &b| {
        eig.eigenvalues[b]
            .partial_cmp(&eig.eigenvalues[a])
            .unwrap_or(core::cmp::Ordering::Equal)
    });
    let spreads = Vector3::new(
        eig.eigenvalues[idx[0]].max(0.0).sqrt(),
        eig.eigenvalues[idx[1]].max(0.0).sqrt(),
        eig.eigenvalues[idx[2]].max(0.0).sqrt(),
    );
    let axes = Matrix3::from_columns(&[
        eig.eigenvectors.column(idx[0]).into_owned(),
        eig.eigenvectors.column(idx[1]).into_owned(),
        eig.eigenvectors.column(idx[2]).into_owned(),
    ]);
    (spreads, axes)
}

/// A 4×4 row-major matrix (nested rows) in millimetres from a transform in metres.
pub fn to_rows_mm(iso: &Isometry3<f64>) -> [[f64; 4]; 4] {
    let m = iso.to_homogeneous();
    let mut out = [[0.0; 4]; 4];
    for (r, row) in out.iter_mut().enumerate() {
        for (c, v) in row.iter_mut().enumerate() {
            *v = m[(r, c)];
        }
        row[3] *= 1000.0;
    }
    out[3][3] = 1.0;
    out
}

/// The rigid transform (metres) of a 4×4 row-major matrix in millimetres, or why it is not rigid.
pub fn from_rows_mm(rows: &[[f64; 4]; 4], tol: f64) -> Result<Isometry3<f64>, String> {
    let mut flat = [0.0; 16];
    for (r, row) in rows.iter().enumerate() {
        for (c, v) in row.iter().enumerate() {
            if !v.is_finite() {
                return Err(format!("element [{r}][{c}] is not finite"));
            }
            flat[4 * r + c] = if c == 3 && r < 3 { v / 1000.0 } else { *v };
        }
    }
    let last = [rows[3][0], rows[3][1], rows[3][2], rows[3][3] - 1.0];
    if last.iter().any(|v| v.abs() > tol) {
        return Err("the last row is not [0, 0, 0, 1]".into());
    }
    let r = Matrix3::new(
        flat[0], flat[1], flat[2], flat[4], flat[5], flat[6], flat[8], flat[9], flat[10],
    );
    let gram = (r.transpose() * r - Matrix3::identity()).abs().max();
    if gram > tol {
        return Err(format!(
            "the rotation part is not orthonormal (RᵀR − I deviates by {gram:.2e})"
        ));
    }
    let det = r.determinant();
    if (det - 1.0).abs() > tol {
        return Err(format!(
            "the rotation part has determinant {det:.6} (a reflection or scaling)"
        ));
    }
    crate::wire::isometry_from_row_major(&flat, tol)
        .ok_or_else(|| "the matrix is not a rigid transform".to_string())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cloud() -> Vec<Point3<f64>> {
        vec![
            Point3::new(0.0, 0.0, 0.0),
            Point3::new(0.05, 0.0, 0.01),
            Point3::new(0.0, 0.04, -0.01),
            Point3::new(0.01, 0.01, 0.03),
            Point3::new(-0.02, 0.03, 0.02),
        ]
    }

    #[test]
    fn fit_recovers_a_known_transform() {
        let t = Isometry3::new(Vector3::new(0.4, -0.2, 0.9), Vector3::new(0.3, -1.1, 0.7));
        let src = cloud();
        let dst: Vec<_> = src.iter().map(|p| t * p).collect();
        let fit = fit_rigid(&src, &dst).unwrap();
        let (ang, tr) = transform_difference(&fit, &t, &centroid(&src));
        assert!(ang < 1e-12 && tr < 1e-12, "{ang} {tr}");
    }

    #[test]
    fn fit_never_returns_a_reflection() {
        // A mirrored copy: the best proper rotation, not the reflection.
        let src = cloud();
        let dst: Vec<_> = src.iter().map(|p| Point3::new(-p.x, p.y, p.z)).collect();
        let fit = fit_rigid(&src, &dst).unwrap();
        assert!((fit.rotation.to_rotation_matrix().matrix().determinant() - 1.0).abs() < 1e-12);
    }

    #[test]
    fn collinear_points_are_refused() {
        let src: Vec<_> = (0..5)
            .map(|i| Point3::new(i as f64 * 0.01, 0.0, 0.0))
            .collect();
        assert!(fit_rigid(&src, &src).is_none());
        assert!(fit_rigid(&src[..2], &src[..2]).is_none());
    }

    #[test]
    fn rotation_about_keeps_its_centre() {
        let c = Point3::new(0.1, 0.2, 0.3);
        let r = UnitQuaternion::from_scaled_axis(Vector3::new(0.1, 0.2, -0.3));
        assert!((rotation_about(&c, &r) * c - c).norm() < 1e-15);
    }

    #[test]
    fn rows_mm_round_trip_and_rigidity() {
        let t = Isometry3::new(Vector3::new(0.01, 0.02, -0.03), Vector3::new(0.2, 0.1, 0.3));
        let rows = to_rows_mm(&t);
        assert!((rows[0][3] - 10.0).abs() < 1e-12);
        let back = from_rows_mm(&rows, 1e-6).unwrap();
        assert!((back.to_homogeneous() - t.to_homogeneous()).abs().max() < 1e-12);
        let mut scaled = rows;
        scaled[0][0] *= 1.1;
        assert!(
            from_rows_mm(&scaled, 1e-6)
                .unwrap_err()
                .contains("orthonormal")
        );
        let mut refl = to_rows_mm(&Isometry3::identity());
        refl[0][0] = -1.0;
        assert!(
            from_rows_mm(&refl, 1e-6)
                .unwrap_err()
                .contains("determinant")
        );
    }
}
