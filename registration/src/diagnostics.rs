//! How well the final alignment is constrained, and what that predicts for the error at the
//! targets (none of the anchors reports this; surgeons need it).
//!
//! Each matched data point `p` with model normal `n` constrains the small motion `x = (ω, t)`
//! (rotation about the data centroid `c`, then translation) through `n·(ω × (p − c) + t)`; the
//! 6×6 constraint matrix is `H = Σ JᵀJ`, `J = [((p − c) × n)ᵀ, nᵀ]`. Scaled by the data's RMS
//! radius `L` (so rotations and translations compare) and by `1/N`, its eigenvalues are
//! dimensionless; their ratio smallest/largest is the "weakest constraint" figure (1 = equally
//! constrained in every direction, 0 = a free direction). The eigenvectors are named in the
//! model frame ("rotation about x", "translation along y").
//!
//! From it: the covariance of the estimate `Σ = σ̂² H⁻¹` (σ̂² = Σr²/(N − 6), r the point-to-plane
//! residuals) and the predicted target registration error `TRE(r) = √tr(A Σ Aᵀ)`,
//! `A = [−[r − c]×, I]`. Without a [`ModelError`] the prediction covers the random error of the
//! data only; with one, also the model's correlated error (a systematic error such as matching
//! to vertices still adds to it).

use crate::surface::{Closest, Matching, Surface};
use nalgebra::{Matrix3, Matrix6, Point3, Vector3, Vector6};

/// Weakest-constraint figure under which the result carries a warning. Calibrated on the
/// synthetic bones with 200 points: femur over its accessible regions (no posterior
/// compartment) ≈ 0.016, its weakest direction a rotation about x; with the posterior
/// compartment ≈ 0.07; tibia area A only ≈ 0.013, A+B ≈ 0.025, A+B+C ≈ 0.035, all ≈ 0.09
/// (see docs/registration.md).
pub const WEAK_CONSTRAINT_WARNING: f64 = 0.02;

/// One principal direction of the constraint matrix.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Direction {
    /// Normalised eigenvalue (dimensionless).
    pub eigenvalue: f64,
    /// Rotation part of the unit eigenvector (scaled by the data radius), model frame.
    pub rotation: [f64; 3],
    /// Translation part of the unit eigenvector, model frame.
    pub translation: [f64; 3],
    /// Its dominant component, e.g. `rotation about x`.
    pub name: String,
    /// Both parts, e.g. `rotation about x 0.93, translation along y -0.35`.
    pub description: String,
}

/// The constraint analysis of a registration.
#[derive(Debug, Clone, PartialEq)]
pub struct Diagnostics {
    /// The six directions, weakest first.
    pub directions: Vec<Direction>,
    /// Smallest over largest normalised eigenvalue.
    pub weakest_constraint: f64,
    /// RMS radius of the data about their centroid (m): the scale between rotation and translation.
    pub length_scale: f64,
    /// Data centroid in the model frame: the rotation centre of `covariance`.
    pub centre: Point3<f64>,
    /// Residual scale σ̂ (m), from the point-to-plane residuals.
    pub sigma: f64,
    /// Covariance of `(ω [rad], t [m])` about `centre`; `None` when a direction is free.
    pub covariance: Option<Matrix6<f64>>,
    /// Number of data points used.
    pub count: usize,
}

fn axis_name(i: usize) -> &'static str {
    ["x", "y", "z"][i]
}

fn name_direction(rot: &Vector3<f64>, tr: &Vector3<f64>) -> (String, String) {
    let dominant = |v: &Vector3<f64>| v.iamax();
    let name = if rot.norm_squared() >= tr.norm_squared() {
        format!("rotation about {}", axis_name(dominant(rot)))
    } else {
        format!("translation along {}", axis_name(dominant(tr)))
    };
    let mut parts = Vec::new();
    for i in 0..3 {
        if rot[i].abs() >= 0.2 {
            parts.push((
                rot[i].abs(),
                format!("rotation about {} {:.2}", axis_name(i), rot[i]),
            ));
        }
        if tr[i].abs() >= 0.2 {
            parts.push((
                tr[i].abs(),
                format!("translation along {} {:.2}", axis_name(i), tr[i]),
            ));
        }
    }
    parts.sort_by(|a, b| b.0.total_cmp(&a.0));
    let description = parts
        .into_iter()
        .map(|p| p.1)
        .collect::<Vec<_>>()
        .join(", ");
    (name, description)
}

/// How far the model may be from the bone it was made of: the CT's segmentation and
/// reconstruction error, a smooth offset of the surface along its normal (docs/sim.md, "The
/// world file": about 0.3–0.5 mm RMS for a 1 mm CT, correlated over about 10 mm).
///
/// Unlike the digitizer's noise it does not average out over the points: neighbours within a
/// correlation length share it. The covariance takes it as the sandwich
/// `H⁻¹ (σ_w² H + Jᵀ K J) H⁻¹`, `K_ij = σ_m² exp(−|p_i − p_j|² / 2ℓ²)`, with the white part
/// σ_w² = max(σ̂² − σ_m², 0) (the residuals already carry the model error's variance).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ModelError {
    /// RMS of the offset, metres.
    pub rms: f64,
    /// Its correlation length, metres.
    pub correlation: f64,
}

impl ModelError {
    /// A 1 mm CT's: 0.4 mm RMS, correlated over 10 mm (the realistic world's defaults).
    pub const CT_1MM: ModelError = ModelError {
        rms: 0.4e-3,
        correlation: 10e-3,
    };
}

/// Analyses data points already moved into the model frame; `model_error`, when given, adds
/// the model's correlated error to the covariance ([`ModelError`]).
pub fn analyse(
    surface: &Surface,
    data_in_model: &[Point3<f64>],
    matching: Matching,
    model_error: Option<&ModelError>,
) -> Diagnostics {
    let matches: Vec<Closest> = data_in_model
        .iter()
        .map(|p| surface.closest(p, matching))
        .collect();
    analyse_matched(data_in_model, &matches, model_error)
}

/// [`analyse`] from the points' matches (`matches[i]` is `surface.closest(data_in_model[i],
/// matching)`), when the caller has them already.
pub fn analyse_matched(
    data_in_model: &[Point3<f64>],
    matches: &[Closest],
    model_error: Option<&ModelError>,
) -> Diagnostics {
    let n = data_in_model.len();
    let centre = crate::geometry::centroid(data_in_model);
    let length_scale = crate::geometry::rms_radius(data_in_model).max(1e-9);
    let mut h = Matrix6::<f64>::zeros();
    let mut rss = 0.0;
    let mut rows = Vec::with_capacity(n);
    for (p, c) in data_in_model.iter().zip(matches) {
        let nrm = c.normal;
        let a = (p - centre).cross(&nrm);
        let j = Vector6::new(a.x, a.y, a.z, nrm.x, nrm.y, nrm.z);
        rows.push(j);
        h += j * j.transpose();
        let r = (p - c.point).dot(&nrm);
        rss += r * r;
    }
    // Normalised: rotations scaled by L, divided by N.
    let mut s = Matrix6::<f64>::identity();
    for i in 0..3 {
        s[(i, i)] = 1.0 / length_scale;
    }
    let hn = s * h * s / n.max(1) as f64;
    let eig = hn.symmetric_eigen();
    let mut order: Vec<usize> = (0..6).collect();
    order.sort_by(|&a, &b| eig.eigenvalues[a].total_cmp(&eig.eigenvalues[b]));
    let directions: Vec<Direction> = order
        .iter()
        .map(|&k| {
            let v = eig.eigenvectors.column(k);
            // Sign convention: the largest component positive.
            let sign = if v[v.iamax()] < 0.0 { -1.0 } else { 1.0 };
            let rot = Vector3::new(v[0], v[1], v[2]) * sign;
            let tr = Vector3::new(v[3], v[4], v[5]) * sign;
            let (name, description) = name_direction(&rot, &tr);
            Direction {
                eigenvalue: eig.eigenvalues[k].max(0.0),
                rotation: rot.into(),
                translation: tr.into(),
                name,
                description,
            }
        })
        .collect();
    let lmax = directions.last().map_or(0.0, |d| d.eigenvalue);
    let weakest_constraint = if lmax > 0.0 {
        directions[0].eigenvalue / lmax
    } else {
        0.0
    };
    let sigma = if n > 6 {
        (rss / (n - 6) as f64).sqrt()
    } else {
        f64::NAN
    };
    let covariance = invert_spd(&h).map(|hi| match model_error {
        None => hi * (sigma * sigma),
        Some(m) => {
            let white = (sigma * sigma - m.rms * m.rms).max(0.0);
            // Jᵀ K J = Σᵢ Jᵢ (Σⱼ kᵢⱼ Jⱼ)ᵀ: the inner sums first (a 6-vector per point, each
            // pair once for both ends), one outer product per point — not one per pair.
            let two_l2 = 2.0 * m.correlation * m.correlation;
            let mut kj: Vec<Vector6<f64>> = rows.iter().map(|j| j * (m.rms * m.rms)).collect();
            for (i, (ji, pi)) in rows.iter().zip(data_in_model).enumerate() {
                for (k, (jj, pj)) in rows.iter().zip(data_in_model).enumerate().skip(i + 1) {
                    let kij = m.rms * m.rms * (-(pi - pj).norm_squared() / two_l2).exp();
                    kj[i] += jj * kij;
                    kj[k] += ji * kij;
                }
            }
            let mut jkj = Matrix6::<f64>::zeros();
            for (ji, v) in rows.iter().zip(&kj) {
                jkj += ji * v.transpose();
            }
            // Symmetric in exact arithmetic; made so in floating point.
            let jkj = (jkj + jkj.transpose()) * 0.5;
            hi * white + hi * jkj * hi
        }
    });
    Diagnostics {
        directions,
        weakest_constraint,
        length_scale,
        centre,
        sigma,
        covariance: if sigma.is_finite() { covariance } else { None },
        count: n,
    }
}

/// Inverse of a symmetric positive-definite matrix, or `None` when it is (numerically) singular.
fn invert_spd(h: &Matrix6<f64>) -> Option<Matrix6<f64>> {
    let eig = h.symmetric_eigen();
    let lmax = eig.eigenvalues.max();
    if !(lmax > 0.0) || eig.eigenvalues.min() <= lmax * 1e-12 {
        return None;
    }
    let d = Matrix6::from_diagonal(&eig.eigenvalues.map(|l| 1.0 / l));
    Some(eig.eigenvectors * d * eig.eigenvectors.transpose())
}

/// The predicted TRE at a target `r` as `√(c + l·d + dᵀ Q d)`, `d = r − centre`
/// ([`Diagnostics::tre_form`]): a dozen operations a target where the matrix form took ~160.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TreForm {
    centre: Point3<f64>,
    quadratic: Matrix3<f64>,
    linear: Vector3<f64>,
    constant: f64,
}

impl TreForm {
    /// The predicted TRE at `r` (model frame), metres.
    #[inline]
    pub fn at(&self, r: &Point3<f64>) -> f64 {
        let d = r - self.centre;
        (self.constant + self.linear.dot(&d) + d.dot(&(self.quadratic * d)))
            .max(0.0)
            .sqrt()
    }
}

impl Diagnostics {
    /// The weakest direction.
    pub fn weakest(&self) -> Option<&Direction> {
        self.directions.first()
    }

    /// Whether the weakest direction is poorly constrained (below [`WEAK_CONSTRAINT_WARNING`]).
    pub fn is_weak(&self) -> bool {
        self.weakest_constraint < WEAK_CONSTRAINT_WARNING
    }

    /// Predicted target registration error at `r` (model frame), metres; infinite when a
    /// direction is free.
    pub fn predicted_tre(&self, r: &Point3<f64>) -> f64 {
        self.tre_form().map_or(f64::INFINITY, |f| f.at(r))
    }

    /// The predicted TRE as a quadratic form of the target's position, or `None` when a
    /// direction is free: what [`Diagnostics::predicted_tre`] evaluates, set up once for many
    /// targets (the report asks it of every model vertex).
    pub fn tre_form(&self) -> Option<TreForm> {
        let c = self.covariance.as_ref()?;
        // The displacement at r of the error x = (ω, t) about the centre is A x with
        // A = [−[d]×  I], d = r − centre, and TRE² = tr(A C Aᵀ). With C's blocks Cωω, Cωt, Ctt:
        // tr([d]× Cωω [d]×ᵀ) = dᵀ (tr(Cωω) I − Cωω) d, the cross terms −2 tr([d]× Cωt) = −2 w·d
        // with w the axial vector of Cωt − Cωtᵀ, and tr(Ctt).
        let rr = c.fixed_view::<3, 3>(0, 0);
        let rt = c.fixed_view::<3, 3>(0, 3);
        let quadratic = Matrix3::identity() * rr.trace() - rr;
        let axial = Vector3::new(
            rt[(1, 2)] - rt[(2, 1)],
            rt[(2, 0)] - rt[(0, 2)],
            rt[(0, 1)] - rt[(1, 0)],
        );
        Some(TreForm {
            centre: self.centre,
            quadratic,
            linear: axial * -2.0,
            constant: c.fixed_view::<3, 3>(3, 3).trace(),
        })
    }

    /// Largest predicted TRE over `targets`, metres (0 for none).
    pub fn max_predicted_tre(&self, targets: &[Point3<f64>]) -> f64 {
        let Some(f) = self.tre_form() else {
            return if targets.is_empty() {
                0.0
            } else {
                f64::INFINITY
            };
        };
        targets.iter().map(|r| f.at(r)).fold(0.0, f64::max)
    }

    /// Standard deviations of the rotation about x, y, z (rad) and of the translation along
    /// x, y, z at the data centroid (m); infinite when a direction is free.
    pub fn standard_deviations(&self) -> ([f64; 3], [f64; 3]) {
        match &self.covariance {
            Some(c) => (
                [c[(0, 0)].sqrt(), c[(1, 1)].sqrt(), c[(2, 2)].sqrt()],
                [c[(3, 3)].sqrt(), c[(4, 4)].sqrt(), c[(5, 5)].sqrt()],
            ),
            None => ([f64::INFINITY; 3], [f64::INFINITY; 3]),
        }
    }

    /// Human-readable warnings (empty when all is well).
    pub fn warnings(&self) -> Vec<String> {
        let mut w = Vec::new();
        if let Some(d) = self.weakest()
            && self.is_weak()
        {
            w.push(format!(
                "poorly constrained: {} ({}); weakest/strongest = {:.4} < {}; add points on surfaces that resist it",
                d.name, d.description, self.weakest_constraint, WEAK_CONSTRAINT_WARNING
            ));
        }
        if self.covariance.is_none() {
            w.push("a direction is unconstrained: the predicted error is unbounded".into());
        }
        w
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::io::Model;

    fn plane_grid() -> Model {
        let n = 30;
        let mut points = Vec::new();
        for j in 0..n {
            for i in 0..n {
                points.push(Point3::new(i as f64 * 0.001, j as f64 * 0.001, 0.0));
            }
        }
        let mut tris = Vec::new();
        for j in 0..n - 1 {
            for i in 0..n - 1 {
                let v = (j * n + i) as u32;
                tris.push([v, v + 1, v + n as u32]);
                tris.push([v + 1, v + n as u32 + 1, v + n as u32]);
            }
        }
        Model {
            points,
            triangles: Some(tris),
            ..Model::default()
        }
    }

    #[test]
    fn a_plane_leaves_three_directions_free() {
        let s = Surface::new(&plane_grid()).unwrap();
        let data: Vec<_> = (0..50)
            .map(|k| {
                Point3::new(
                    0.003 + (k % 7) as f64 * 0.003,
                    0.004 + (k / 7) as f64 * 0.003,
                    0.0001 * ((k % 3) as f64 - 1.0),
                )
            })
            .collect();
        let d = analyse(&s, &data, Matching::Triangles, None);
        // Free: translation along x and y, rotation about z.
        let free: Vec<_> = d.directions[..3].iter().map(|x| x.name.clone()).collect();
        assert!(free.contains(&"rotation about z".to_string()), "{free:?}");
        assert!(free.contains(&"translation along x".to_string()));
        assert!(free.contains(&"translation along y".to_string()));
        assert!(d.weakest_constraint < 1e-9);
        assert!(d.is_weak());
        assert!(d.covariance.is_none());
        assert!(d.predicted_tre(&Point3::origin()).is_infinite());
    }

    #[test]
    fn the_model_errors_covariance_is_the_pairwise_sum_it_stands_for() {
        // A bumpy sheet (every direction constrained by the curvature), points on and near it.
        let mut m = plane_grid();
        for p in &mut m.points {
            p.z = 0.004 * (p.x * 250.0).sin() * (p.y * 180.0).cos();
        }
        let s = Surface::new(&m).unwrap();
        let data: Vec<_> = (0..60)
            .map(|k| {
                let (x, y) = (
                    0.002 + (k % 8) as f64 * 0.0033,
                    0.002 + (k / 8) as f64 * 0.0035,
                );
                let z = 0.004 * (x * 250.0).sin() * (y * 180.0).cos();
                Point3::new(x, y, z + 0.0002 * ((k % 5) as f64 - 2.0))
            })
            .collect();
        let me = ModelError {
            rms: 0.4e-3,
            correlation: 5e-3,
        };
        let d = analyse(&s, &data, Matching::Triangles, Some(&me));
        let cov = d.covariance.expect("constrained");
        // The definition, term by term: H⁻¹ (σ̂² − s²) + H⁻¹ (Σᵢⱼ kᵢⱼ JᵢJⱼᵀ) H⁻¹.
        let centre = crate::geometry::centroid(&data);
        let rows: Vec<Vector6<f64>> = data
            .iter()
            .map(|p| {
                let n = s.closest(p, Matching::Triangles).normal;
                let a = (p - centre).cross(&n);
                Vector6::new(a.x, a.y, a.z, n.x, n.y, n.z)
            })
            .collect();
        let h: Matrix6<f64> = rows.iter().map(|j| j * j.transpose()).sum();
        let mut jkj = Matrix6::<f64>::zeros();
        for (ji, pi) in rows.iter().zip(&data) {
            for (jj, pj) in rows.iter().zip(&data) {
                let k = me.rms
                    * me.rms
                    * (-(pi - pj).norm_squared() / (2.0 * me.correlation * me.correlation)).exp();
                jkj += ji * jj.transpose() * k;
            }
        }
        let hi = h.try_inverse().unwrap();
        let white = (d.sigma * d.sigma - me.rms * me.rms).max(0.0);
        let expected = hi * white + hi * jkj * hi;
        let scale = expected.abs().max();
        assert!(
            (cov - expected).abs().max() < 1e-9 * scale,
            "{cov} vs {expected}"
        );
        // And the correlated term matters here: it is not the white covariance alone.
        assert!((cov - hi * white).abs().max() > 1e-3 * scale);
    }

    #[test]
    fn predicted_tre_grows_away_from_the_centre() {
        let mut cov = Matrix6::<f64>::zeros();
        cov[(0, 0)] = 1e-6; // rotation about x, (1 mrad)²
        cov[(3, 3)] = 1e-8; // translation along x, (0.1 mm)²
        let d = Diagnostics {
            directions: vec![],
            weakest_constraint: 1.0,
            length_scale: 0.03,
            centre: Point3::origin(),
            sigma: 1e-4,
            covariance: Some(cov),
            count: 100,
        };
        assert!((d.predicted_tre(&Point3::origin()) - 1e-4).abs() < 1e-12);
        // 50 mm along y: rotation about x moves it by 1 mrad × 50 mm = 0.05 mm (along z).
        let at = d.predicted_tre(&Point3::new(0.0, 0.05, 0.0));
        assert!((at - (1e-8f64 + 2.5e-9).sqrt()).abs() < 1e-12, "{at}");
        // Along x the rotation about x does nothing.
        assert!((d.predicted_tre(&Point3::new(0.05, 0.0, 0.0)) - 1e-4).abs() < 1e-12);
    }

    /// The quadratic form gives what the matrix form `√tr(A C Aᵀ)`, `A = [−[d]× I]`, gives.
    #[test]
    fn the_predicted_tre_form_is_the_matrix_form() {
        use rand::{RngExt, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        let skew = |v: &Vector3<f64>| Matrix3::new(0.0, -v.z, v.y, v.z, 0.0, -v.x, -v.y, v.x, 0.0);
        for _ in 0..200 {
            let b = Matrix6::<f64>::from_fn(|_, _| rng.random_range(-1e-3..1e-3));
            let centre = Point3::new(rng.random_range(-0.1..0.1), 0.02, -0.03);
            let mut d = analyse_matched(&[], &[], None);
            d.covariance = Some(b * b.transpose());
            d.centre = centre;
            for _ in 0..20 {
                let r = Point3::new(
                    rng.random_range(-0.2..0.2),
                    rng.random_range(-0.2..0.2),
                    rng.random_range(-0.2..0.2),
                );
                let mut a = nalgebra::Matrix3x6::<f64>::zeros();
                a.fixed_view_mut::<3, 3>(0, 0)
                    .copy_from(&(-skew(&(r - centre))));
                a.fixed_view_mut::<3, 3>(0, 3)
                    .copy_from(&Matrix3::identity());
                let want = (a * b * b.transpose() * a.transpose()).trace().sqrt();
                let got = d.predicted_tre(&r);
                assert!((got - want).abs() <= 1e-12 * want, "{got} {want}");
            }
        }
    }
}
