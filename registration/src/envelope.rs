//! The bone lies *under* the digitized points: the last stage of the protocol, for points that
//! a layer lifted off the bone (cartilage, soft tissue).
//!
//! A digitizer tip on the articular surface rests on the cartilage or somewhere in it, never
//! inside the bone. So the signed residual `r` of a point (positive outside the model, along
//! its outward normal) is not symmetric: it is the digitizer's and the model's zero-mean error
//! for the points on bare or pierced bone, plus, for the points on a layer, the part of the
//! layer left under the tip, anywhere between 0 and the layer's thickness. A least-squares fit
//! splits the difference and sits about half a layer above the bone where the layer is: on a
//! femur whose condyles carry 2 mm of cartilage, that is 1° and 1 mm, the domain's whole budget
//! (docs/accuracy.md, "The error budget"). The outlier pass does not help: these points are
//! not far, they are *consistently* off to one side.
//!
//! The fit here is the maximum-likelihood pose under that model, by expectation–maximisation
//! (a mixture fit, as in Granger & Pennec's EM-ICP, with a one-sided component):
//!
//! - **surface** component: `r ~ N(0, σ²)`, σ estimated;
//! - **layer** component: `r = u + e`, `u ~ U(0, L)` (`L` = [`Envelope::layer_max`]), `e` the
//!   same noise: density `(Φ(r/σ) − Φ((r − L)/σ)) / L`;
//! - **stray** component: uniform from `L` out to [`Envelope::stray_range`] (what the outlier
//!   pass left above the layer).
//!
//! Each E-step gives every point its weight, the probability that it lies on the surface; each
//! M-step is one weighted point-to-plane step and the update of σ and of the shares. Points on
//! bare bone keep weight ≈ 1 on both sides of the surface; a point lifted 1 mm by a layer gets
//! weight ≈ 0 as soon as the surface has found the pierced and bare points under it. Without a
//! layer the layer share goes to zero and the fit is the least-squares one.

use crate::surface::{Hint, Matching, Surface};
use nalgebra::{Isometry3, Matrix6, Point3, Vector6};

/// Settings of the envelope stage. `Default` is what `tka-register register` uses.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Envelope {
    /// Thickest layer that can lift a point off the bone, metres (cartilage: 1.5–2.5 mm on
    /// the condyles and plateaus; docs/registration.md).
    pub layer_max: f64,
    /// The stray component (points above the layer the outlier pass left) reaches this far
    /// out, metres.
    pub stray_range: f64,
    /// Smallest σ the fit may estimate, metres (keeps the weights from becoming a step).
    pub sigma_floor: f64,
    /// Largest plausible share of points on a layer (cartilage covers the articular surfaces,
    /// not the whole bone): beyond it the stage's estimate is not taken.
    pub max_layer_share: f64,
    /// Widest surface σ under which a layer can be told from the surface (its points sit
    /// 0.5–2 mm off: about four σ), metres; beyond it the stage's estimate is not taken.
    pub max_sigma: f64,
    /// Layer share from which the stage counts a layer as seen.
    pub min_layer_share: f64,
    /// σ the fit starts from, metres (about the digitizer's noise along the normal).
    pub sigma_start: f64,
    /// Iterations σ is held at `sigma_start` before it is estimated.
    pub hold_sigma: usize,
    /// EM iterations at most.
    pub max_iterations: usize,
    /// Stop when the step moves every data point by less than this, metres.
    pub tolerance: f64,
}

impl Default for Envelope {
    fn default() -> Self {
        Envelope {
            layer_max: 2.5e-3,
            stray_range: 10e-3,
            sigma_floor: 0.05e-3,
            max_layer_share: 0.6,
            max_sigma: 0.3e-3,
            min_layer_share: 0.1,
            sigma_start: 0.15e-3,
            hold_sigma: 15,
            max_iterations: 60,
            tolerance: 1e-6,
        }
    }
}

/// How far the points may move on their tangent planes before they are matched again, metres:
/// 5% of the bundled models' 1 mm vertex spacing, where the nearest vertex or triangle changes
/// and a plane's curvature shows (curvature radii of 20 mm or more: 0.06 µm off the plane).
const REMATCH_DISTANCE: f64 = 0.05e-3;

/// Weight under which a point counts as lifted (it lies on a layer rather than on the bone).
pub const LIFTED_WEIGHT: f64 = 0.5;

/// The outcome of [`fit`].
#[derive(Debug, Clone, PartialEq)]
pub struct EnvelopeFit {
    /// The pose: data → model.
    pub model_from_data: Isometry3<f64>,
    /// Each point's probability of lying on the surface (not lifted, not stray).
    pub weights: Vec<f64>,
    /// Each point's signed point-to-plane residual at the pose, metres (positive outside).
    pub residuals: Vec<f64>,
    /// The surface component's σ, metres.
    pub sigma: f64,
    /// Estimated share of points on a layer.
    pub layer_share: f64,
    /// EM iterations made.
    pub iterations: usize,
    /// The fit's score: the σ of the Gaussian whose mean log-likelihood per point equals the
    /// mixture's, `exp(−ℓ̄ − ½) / √(2π)`, metres. It is σ when no point is on a layer and grows
    /// with every point the layer or the strays must explain (their densities are far lower
    /// than the surface's), so that a pose cannot score well by calling most points lifted.
    pub score: f64,
}

impl EnvelopeFit {
    /// Indices of the points judged lifted: weight under [`LIFTED_WEIGHT`] and above the
    /// surface.
    pub fn lifted(&self) -> Vec<usize> {
        self.weights
            .iter()
            .zip(&self.residuals)
            .enumerate()
            .filter(|(_, (w, r))| **w < LIFTED_WEIGHT && **r > 0.0)
            .map(|(i, _)| i)
            .collect()
    }
}

/// The surface component's σ, from the points *inside* the surface only (weighted): a layer
/// lifts points outward, never inward, so the inner half of the residuals is the noise alone
/// once the fit rests on the bone. (Estimated from both sides, σ grows to cover the layer and
/// the fit stays where least squares put it: a single wide Gaussian is a fixed point too.)
fn inside_sigma(weights: &[f64], residuals: &[f64]) -> f64 {
    let (sum, wsum) = weights
        .iter()
        .zip(residuals)
        .filter(|(_, r)| **r < 0.0)
        .fold((0.0, 0.0), |(s, ws), (w, r)| (s + w * r * r, ws + w));
    if wsum > 0.0 { (sum / wsum).sqrt() } else { 0.0 }
}

/// Standard normal CDF.
fn phi(x: f64) -> f64 {
    0.5 * libm::erfc(-x / std::f64::consts::SQRT_2)
}

/// The mixture's shares: surface, layer, stray.
type Shares = (f64, f64, f64);

/// The E-step at residual `r`: the surface's and the layer's responsibilities and the mixture's
/// density there.
fn responsibilities(r: f64, sigma: f64, (s, l, x): Shares, e: &Envelope) -> (f64, f64, f64) {
    let (fs, fl, fx) = densities(r, sigma, e);
    let (ps, pl, px) = (s * fs, l * fl, x * fx);
    let total = ps + pl + px;
    if total > 0.0 {
        (ps / total, pl / total, total)
    } else {
        (0.0, 0.0, 0.0)
    }
}

/// Per-point densities of the three components at residual `r`.
fn densities(r: f64, sigma: f64, e: &Envelope) -> (f64, f64, f64) {
    let z = r / sigma;
    let surface = (-0.5 * z * z).exp() / (sigma * (2.0 * std::f64::consts::PI).sqrt());
    let layer = (phi(z) - phi((r - e.layer_max) / sigma)).max(0.0) / e.layer_max;
    // Only above the layer: a point inside the surface is the surface's (the outlier pass has
    // removed the far ones), so that from a lifted start the points under it pull it down.
    let stray = if r > e.layer_max && r <= e.stray_range {
        1.0 / (2.0 * e.stray_range)
    } else {
        0.0
    };
    (surface, layer, stray)
}

/// Fits the pose from `init` under the layer model (module docs) to `data` (data frame).
pub fn fit(
    surface: &Surface,
    data: &[Point3<f64>],
    init: &Isometry3<f64>,
    matching: Matching,
    e: &Envelope,
) -> EnvelopeFit {
    fit_hinted(
        surface,
        data,
        init,
        matching,
        e,
        &mut vec![Hint::default(); data.len()],
    )
}

/// [`fit`], each point's triangle queries using and renewing its hint in `hints` (one per point
/// of `data`; `Surface::closest_hinted`). The same fit.
pub fn fit_hinted(
    surface: &Surface,
    data: &[Point3<f64>],
    init: &Isometry3<f64>,
    matching: Matching,
    e: &Envelope,
    hints: &mut [Hint],
) -> EnvelopeFit {
    em(surface, data, init, matching, e, true, hints)
}

/// The layer model's σ, shares and [`EnvelopeFit::score`] at `pose`, the pose held.
pub fn score_at(
    surface: &Surface,
    data: &[Point3<f64>],
    pose: &Isometry3<f64>,
    matching: Matching,
    e: &Envelope,
) -> EnvelopeFit {
    // One matching with the pose held: nothing for hints to save.
    em(surface, data, pose, matching, e, false, &mut [])
}

fn em(
    surface: &Surface,
    data: &[Point3<f64>],
    init: &Isometry3<f64>,
    matching: Matching,
    e: &Envelope,
    move_pose: bool,
    // One per point, or none (plain queries).
    hints: &mut [Hint],
) -> EnvelopeFit {
    let n = data.len();
    let mut t = *init;
    let mut weights = vec![1.0; n];
    let mut residuals = vec![0.0; n];
    let mut normals = vec![nalgebra::Vector3::zeros(); n];
    let mut moved = vec![Point3::origin(); n];
    let mut match_all = |t: &Isometry3<f64>,
                         residuals: &mut [f64],
                         normals: &mut [nalgebra::Vector3<f64>],
                         moved: &mut [Point3<f64>]| {
        for (i, d) in data.iter().enumerate() {
            let p = t * d;
            let c = surface.closest_by(&p, matching, hints.get_mut(i));
            residuals[i] = (p - c.point).dot(&c.normal);
            normals[i] = c.normal;
            moved[i] = p;
        }
    };
    match_all(&t, &mut residuals, &mut normals, &mut moved);
    // With the pose held, only σ and the shares are estimated, from the start.
    let hold = if move_pose { e.hold_sigma } else { 0 };
    // Start tight, with half the points on a layer: from a least-squares fit that a layer
    // lifted, the points above it are the layer's and the ones below pull it down. σ is held
    // for the first iterations (from the mixed residuals of the lifted fit it would cover the
    // layer and keep the fit where it is).
    let mut sigma = e.sigma_start;
    let (mut share_surface, mut share_layer, mut share_stray) = (0.5, 0.45, 0.05);
    let mut iterations = 0;
    // How far the points may have moved since they were last matched, metres (a bound).
    let mut unmatched = 0.0;
    while iterations < e.max_iterations && n > 0 {
        // E-step.
        let (mut sum_s, mut sum_l, mut sum_x) = (0.0, 0.0, 0.0);
        for (w, &r) in weights.iter_mut().zip(&residuals) {
            let (gs, gl, _) =
                responsibilities(r, sigma, (share_surface, share_layer, share_stray), e);
            *w = gs;
            sum_s += gs;
            sum_l += gl;
            sum_x += 1.0 - gs - gl;
        }
        let nn = n as f64;
        share_surface = (sum_s / nn).max(1e-6);
        share_layer = (sum_l / nn).max(1e-6);
        share_stray = (sum_x / nn).max(1e-6);
        // M-step: one weighted point-to-plane step about the weighted centroid.
        let wsum: f64 = weights.iter().sum();
        if !(wsum > 6.0) {
            break;
        }
        let centre = Point3::from(
            moved
                .iter()
                .zip(&weights)
                .map(|(p, w)| p.coords * *w)
                .sum::<nalgebra::Vector3<f64>>()
                / wsum,
        );
        let mut jtj = Matrix6::<f64>::zeros();
        let mut jtr = Vector6::<f64>::zeros();
        for i in 0..n {
            let nrm = normals[i];
            let a = (moved[i] - centre).cross(&nrm);
            let j = Vector6::new(a.x, a.y, a.z, nrm.x, nrm.y, nrm.z);
            jtj += j * j.transpose() * weights[i];
            jtr += j * (residuals[i] * weights[i]);
        }
        let step = if move_pose {
            match crate::icp::solve_plane_step(&jtj, &jtr, &centre) {
                Some(step) => step,
                None => break,
            }
        } else {
            Isometry3::identity()
        };
        let largest_move = moved
            .iter()
            .map(|p| (step * p - p).norm())
            .fold(0.0, f64::max);
        t = step * t;
        // Matched again once the points may have slid off their tangent planes; until then
        // the planes stay and each residual moves with its point along the normal (exact for
        // the point-to-plane residual). Nearly every step near the end moves the points by
        // micrometres: matching them again is most of the stage's cost and changes nothing.
        unmatched += largest_move;
        if unmatched > REMATCH_DISTANCE {
            match_all(&t, &mut residuals, &mut normals, &mut moved);
            unmatched = 0.0;
        } else {
            for i in 0..n {
                let p = step * moved[i];
                residuals[i] += (p - moved[i]).dot(&normals[i]);
                moved[i] = p;
            }
        }
        iterations += 1;
        if iterations >= hold {
            sigma = inside_sigma(&weights, &residuals).max(e.sigma_floor);
        }
        if largest_move < e.tolerance && iterations >= hold {
            break;
        }
    }
    if unmatched > 0.0 {
        // The final weights and score from the matches at the final pose.
        match_all(&t, &mut residuals, &mut normals, &mut moved);
    }
    // Final weights and likelihood at the final pose.
    let mut log_likelihood = 0.0;
    for (w, &r) in weights.iter_mut().zip(&residuals) {
        let (gs, _, total) =
            responsibilities(r, sigma, (share_surface, share_layer, share_stray), e);
        *w = gs;
        // A point no component explains (far inside) counts as a stray would.
        log_likelihood += total.max(share_stray / (2.0 * e.stray_range)).ln();
    }
    let mean = log_likelihood / n.max(1) as f64;
    let score = (-mean - 0.5).exp() / (2.0 * std::f64::consts::PI).sqrt();
    EnvelopeFit {
        model_from_data: t,
        weights,
        residuals,
        sigma,
        layer_share: share_layer,
        iterations,
        score,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::surface::Surface;
    use nalgebra::{Translation3, UnitQuaternion, Vector3};
    use rand::{RngExt, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    /// A sphere of radius 40 mm as a point model with exact normals, and points on its upper
    /// half: `layer` of them lifted by U(0.8, 1.8) mm (cartilage), all with 0.15 mm noise.
    fn sphere_case(layer: f64, seed: u64) -> (Surface, Vec<Point3<f64>>) {
        let r = 40e-3;
        let mut model = Vec::new();
        let mut normals = Vec::new();
        let k = 120;
        for i in 0..k {
            let theta = std::f64::consts::PI * (i as f64 + 0.5) / k as f64;
            let m = ((2.0 * k as f64 * theta.sin()) as usize).max(1);
            for j in 0..m {
                let ph = 2.0 * std::f64::consts::PI * j as f64 / m as f64;
                let v = Vector3::new(theta.sin() * ph.cos(), theta.sin() * ph.sin(), theta.cos());
                model.push(Point3::from(v * r));
                normals.push(v);
            }
        }
        let surface = Surface::new(&crate::io::Model {
            points: model,
            normals: Some(normals),
            ..crate::io::Model::default()
        })
        .unwrap();
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let mut data = Vec::new();
        for i in 0..200 {
            // A cap (z > 0.3 r) — a patch, so the translation along its axis is what a layer
            // biases — plus a band on one side that carries no layer.
            let v = loop {
                let v = Vector3::new(
                    rng.random_range(-1.0..1.0),
                    rng.random_range(-1.0..1.0),
                    rng.random_range(-1.0..1.0),
                );
                if v.norm() > 0.1 && v.norm() <= 1.0 && v.z / v.norm() > 0.3 {
                    break v.normalize();
                }
            };
            let lifted = (i as f64) < layer * 200.0 && v.x > -0.2;
            let lift = if lifted {
                rng.random_range(0.8e-3..1.8e-3)
            } else {
                0.0
            };
            let noise: f64 = rng.random_range(-0.26e-3..0.26e-3);
            data.push(Point3::from(v * (r + lift + noise)));
        }
        (surface, data)
    }

    fn error_mm(t: &Isometry3<f64>) -> f64 {
        t.translation.vector.norm() * 1e3
    }

    #[test]
    fn a_layer_under_part_of_the_points_does_not_lift_the_fit() {
        let (surface, data) = sphere_case(0.6, 7);
        let init = Isometry3::from_parts(
            Translation3::new(0.3e-3, -0.2e-3, 0.5e-3),
            UnitQuaternion::identity(),
        );
        let ls = crate::icp::icp(&surface, &data, &init, &crate::icp::IcpOptions::default());
        let env = fit(
            &surface,
            &data,
            &ls.model_from_data,
            Matching::Vertices,
            &Envelope::default(),
        );
        let (ls_mm, env_mm) = (
            error_mm(&ls.model_from_data),
            error_mm(&env.model_from_data),
        );
        // Least squares sits about half the mean lift above the bone; the envelope on it.
        assert!(ls_mm > 0.4, "least squares {ls_mm:.3} mm");
        assert!(
            env_mm < 0.12,
            "envelope {env_mm:.3} mm (least squares {ls_mm:.3})"
        );
        assert!(
            env.layer_share > 0.3 && env.layer_share < 0.8,
            "{}",
            env.layer_share
        );
        let lifted = env.lifted();
        assert!(lifted.len() > 60, "{} lifted", lifted.len());
    }

    #[test]
    fn without_a_layer_it_is_the_least_squares_fit() {
        let (surface, data) = sphere_case(0.0, 8);
        let ls = crate::icp::icp(
            &surface,
            &data,
            &Isometry3::identity(),
            &crate::icp::IcpOptions::default(),
        );
        let env = fit(
            &surface,
            &data,
            &ls.model_from_data,
            Matching::Vertices,
            &Envelope::default(),
        );
        let moved =
            (env.model_from_data.translation.vector - ls.model_from_data.translation.vector).norm();
        assert!(moved < 0.03e-3, "moved {:.4} mm", moved * 1e3);
        assert!(env.layer_share < 0.1, "{}", env.layer_share);
        assert!(env.lifted().len() < 10, "{} lifted", env.lifted().len());
    }
}
