//! The simulated digitizer (the paper's FARO arm): the one used by the laboratory's experiments
//! and tests on generated bones and by the simulator's digitizer (`sim::digitizer`, which adds
//! the robot frame's bones, landmarks picked by a surgeon and the cartilage layer on top).
//!
//! Points are drawn uniformly by area on the chosen regions of a sampling mesh and moved onto the
//! true surface ([`Touchable`]: for a mesh model the mesh itself is the surface; for the
//! simulator's implicit bones, the projection onto the exact surface). Exactly
//! `round(fraction · count)` of them, chosen at random, are gross outliers pushed out along the
//! surface normal by a uniform offset. Every point then gets isotropic Gaussian instrument noise
//! in the data frame, σ per axis from the instrument's 95% figure ([`sigma_from_95`]).
//!
//! The random stream is consumed in a fixed order — the outlier draw, then per point its sample,
//! its outlier offset (outliers only), its three noise components — so the same surface, options
//! and generator state give the same points, bit for bit.

use nalgebra::{Isometry3, Point3, Vector3};
use rand::{Rng, RngExt};
use rand_distr::{Distribution, StandardNormal};

/// √(χ²₃ at 95%) = 2.795 483 482 915 108: the 95th percentile of the magnitude of a 3-D
/// isotropic Gaussian error, in units of its per-axis σ (the χ distribution with three degrees
/// of freedom; χ²₃(0.95) = 7.814 727 903 251 178). "0.3 mm at 95%" (the paper's FARO arm) is
/// σ = 0.3 / 2.7955 = 0.1073 mm per axis.
pub const CHI3_95: f64 = 2.795_483_482_915_108;

/// σ per axis of an isotropic Gaussian whose 3-D error magnitude is below `x95` with 95%
/// probability: `x95 / CHI3_95` (any unit in, the same unit out).
pub fn sigma_from_95(x95: f64) -> f64 {
    x95 / CHI3_95
}

/// A surface the digitizer's tip touches: the mesh samples are drawn on, with a region per
/// triangle, and where a drawn sample lies on the true surface.
pub trait Touchable {
    /// Vertices of the sampling mesh (model frame, metres).
    fn vertices(&self) -> &[Point3<f64>];
    /// Triangles of the sampling mesh (indices into [`Touchable::vertices`]).
    fn triangles(&self) -> &[[u32; 3]];
    /// Region label of each triangle.
    fn triangle_regions(&self) -> &[u8];
    /// The true surface point for a point `p` drawn on triangle `t`, and that point's region.
    fn onto_surface(&self, p: &Point3<f64>, t: usize) -> (Point3<f64>, u8);
    /// Outward unit normal of the true surface at the surface point `s` (drawn on triangle `t`).
    fn normal(&self, s: &Point3<f64>, t: usize) -> Vector3<f64>;
    /// Area of triangle `t`, square metres.
    fn triangle_area(&self, t: usize) -> f64 {
        let [a, b, c] = self.triangles()[t].map(|i| self.vertices()[i as usize]);
        0.5 * (b - a).cross(&(c - a)).norm()
    }
}

/// A mesh model taken as the true surface (samples stay where they are drawn), with a region
/// per triangle: the laboratory's generated bones and model files with region labels.
#[derive(Debug, Clone, Copy)]
pub struct MeshSurface<'a> {
    vertices: &'a [Point3<f64>],
    triangles: &'a [[u32; 3]],
    triangle_regions: &'a [u8],
}

impl<'a> MeshSurface<'a> {
    /// The mesh of `model` with `triangle_regions`; `None` when the model has no triangles or
    /// the regions do not match them one to one.
    pub fn new(model: &'a registration::io::Model, triangle_regions: &'a [u8]) -> Option<Self> {
        let triangles = model.triangles.as_deref()?;
        (triangles.len() == triangle_regions.len()).then_some(Self {
            vertices: &model.points,
            triangles,
            triangle_regions,
        })
    }
}

impl Touchable for MeshSurface<'_> {
    fn vertices(&self) -> &[Point3<f64>] {
        self.vertices
    }
    fn triangles(&self) -> &[[u32; 3]] {
        self.triangles
    }
    fn triangle_regions(&self) -> &[u8] {
        self.triangle_regions
    }
    fn onto_surface(&self, p: &Point3<f64>, t: usize) -> (Point3<f64>, u8) {
        (*p, self.triangle_regions[t])
    }
    fn normal(&self, _s: &Point3<f64>, t: usize) -> Vector3<f64> {
        let [a, b, c] = self.triangles[t].map(|i| self.vertices[i as usize]);
        (b - a).cross(&(c - a)).normalize()
    }
}

/// Which regions the points come from.
#[derive(Debug, Clone, PartialEq)]
pub enum Regions {
    /// These regions together, uniformly by area (the simulator's digitization).
    ByArea(Vec<u8>),
    /// `(region, share)`: exactly this share of the points from each region (the paper's
    /// protocol: "A + B, 75/25%"); shares sum to 1, the points are in this order.
    Shares(Vec<(u8, f64)>),
}

/// What the digitizer collects and how badly.
#[derive(Debug, Clone, PartialEq)]
pub struct DigitizerOptions {
    /// Number of points.
    pub count: usize,
    /// Where they are taken.
    pub regions: Regions,
    /// σ per axis of the isotropic Gaussian instrument noise, metres (see [`sigma_from_95`]).
    pub noise_sigma: f64,
    /// Share of the points that are gross outliers (soft tissue), 0..=1: exactly
    /// `round(share · count)` of them.
    pub outlier_fraction: f64,
    /// Outliers sit this far off the surface, along the outward normal, metres (uniform).
    pub outlier_offset: (f64, f64),
}

/// A simulated digitization.
#[derive(Debug, Clone, PartialEq)]
pub struct Digitized {
    /// The points the digitizer reports (data frame, noise and outliers included).
    pub points: Vec<Point3<f64>>,
    /// For each point, the true surface point it was taken at (model frame).
    pub surface: Vec<Point3<f64>>,
    /// For each point, its region.
    pub regions: Vec<u8>,
    /// Which of the points are gross outliers.
    pub outlier: Vec<bool>,
}

impl Digitized {
    /// Indices of the outliers, ascending.
    pub fn outlier_indices(&self) -> Vec<usize> {
        (0..self.outlier.len())
            .filter(|&i| self.outlier[i])
            .collect()
    }
}

/// Why nothing could be digitized.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
#[non_exhaustive]
pub enum DigitizeError {
    /// A requested region has no area on the sampling mesh (or no sample drawn on it lands in it).
    #[error("region {region} has no surface to digitize")]
    EmptyRegion {
        /// The region (the first of them when sampling several by area).
        region: u8,
    },
}

/// Area-weighted choice of a point on some regions of a surface.
struct Sampler {
    regions: Vec<u8>,
    cumulative: Vec<f64>,
    chosen: Vec<usize>,
    total: f64,
}

impl Sampler {
    fn new<S: Touchable + ?Sized>(surface: &S, regions: Vec<u8>) -> Result<Self, DigitizeError> {
        let n = surface.triangles().len();
        let (mut cumulative, mut chosen) = (Vec::with_capacity(n), Vec::with_capacity(n));
        let mut total = 0.0;
        for (t, r) in surface.triangle_regions().iter().enumerate().take(n) {
            if regions.contains(r) {
                total += surface.triangle_area(t);
                cumulative.push(total);
                chosen.push(t);
            }
        }
        if chosen.is_empty() || !(total > 0.0) {
            return Err(DigitizeError::EmptyRegion {
                region: regions.first().copied().unwrap_or(0),
            });
        }
        Ok(Self {
            regions,
            cumulative,
            chosen,
            total,
        })
    }

    /// A point uniformly distributed (by area) over the regions of the true surface, its region
    /// and its triangle. A sample moved across a region boundary is drawn again; boundaries are
    /// a small share of any region, so this ends quickly.
    fn sample<S: Touchable + ?Sized, R: Rng + ?Sized>(
        &self,
        surface: &S,
        rng: &mut R,
    ) -> Result<(Point3<f64>, u8, usize), DigitizeError> {
        for _ in 0..1000 {
            let u = rng.random::<f64>() * self.total;
            let i = self
                .cumulative
                .partition_point(|&c| c <= u)
                .min(self.chosen.len() - 1);
            let t = self.chosen[i];
            let [a, b, c] = surface.triangles()[t].map(|v| surface.vertices()[v as usize]);
            let (r1, r2): (f64, f64) = (rng.random(), rng.random());
            let s = r1.sqrt();
            let p = Point3::from(
                a.coords * (1.0 - s) + b.coords * (s * (1.0 - r2)) + c.coords * (s * r2),
            );
            let (q, r) = surface.onto_surface(&p, t);
            if self.regions.contains(&r) {
                return Ok((q, r, t));
            }
        }
        Err(DigitizeError::EmptyRegion {
            region: self.regions.first().copied().unwrap_or(0),
        })
    }
}

/// How many of `count` points each share gets: the floors, then the remainder one by one from
/// the first region on.
fn counts(shares: &[(u8, f64)], count: usize) -> Vec<usize> {
    let mut counts: Vec<usize> = shares
        .iter()
        .map(|(_, s)| (s * count as f64).floor() as usize)
        .collect();
    let mut k = 0;
    while counts.iter().sum::<usize>() < count && !counts.is_empty() {
        let len = counts.len();
        counts[k % len] += 1;
        k += 1;
    }
    counts
}

/// An isotropic Gaussian vector with per-axis standard deviation `sigma` (x, y, z drawn in
/// that order).
pub fn gaussian<R: Rng + ?Sized>(rng: &mut R, sigma: f64) -> Vector3<f64> {
    let mut v = || -> f64 { StandardNormal.sample(rng) };
    Vector3::new(v(), v(), v()) * sigma
}

/// Digitizes `surface` (model frame) as seen by an instrument in the data frame
/// (`data_from_model`; the identity for data in the model frame). Deterministic for a given
/// `rng` state; the stream's order is the module's.
pub fn digitize<S: Touchable + ?Sized, R: Rng + ?Sized>(
    surface: &S,
    data_from_model: &Isometry3<f64>,
    opts: &DigitizerOptions,
    rng: &mut R,
) -> Result<Digitized, DigitizeError> {
    let n = opts.count;
    // Which sampler each point uses.
    let (samplers, of_point): (Vec<Sampler>, Vec<usize>) = match &opts.regions {
        Regions::ByArea(regions) => (vec![Sampler::new(surface, regions.clone())?], vec![0; n]),
        Regions::Shares(shares) => {
            let samplers = shares
                .iter()
                .map(|&(r, _)| Sampler::new(surface, vec![r]))
                .collect::<Result<Vec<_>, _>>()?;
            let of_point = counts(shares, n)
                .iter()
                .enumerate()
                .flat_map(|(k, &c)| std::iter::repeat_n(k, c))
                .collect();
            (samplers, of_point)
        }
    };

    // Which points are outliers: exactly round(share · N) of them, at random.
    let k = ((opts.outlier_fraction * n as f64).round() as usize).min(n);
    let mut order: Vec<usize> = (0..n).collect();
    for i in 0..k {
        let j = rng.random_range(i..n);
        order.swap(i, j);
    }
    let mut outlier = vec![false; n];
    for &i in &order[..k] {
        outlier[i] = true;
    }

    let sigma = opts.noise_sigma.max(0.0);
    let mut points = Vec::with_capacity(n);
    let mut on_surface = Vec::with_capacity(n);
    let mut regions = Vec::with_capacity(n);
    for (&is_outlier, &sampler) in outlier.iter().zip(&of_point) {
        let (s, r, t) = samplers[sampler].sample(surface, rng)?;
        let mut p = s;
        if is_outlier {
            let (lo, hi) = opts.outlier_offset;
            let offset = if hi > lo {
                rng.random_range(lo..hi)
            } else {
                lo
            };
            p += surface.normal(&s, t) * offset;
        }
        points.push(data_from_model * p + gaussian(rng, sigma));
        on_surface.push(s);
        regions.push(r);
    }
    Ok(Digitized {
        points,
        surface: on_surface,
        regions,
        outlier,
    })
}

/// [`digitize`] on a mesh model with a region per triangle, in the model frame.
pub fn digitize_mesh<R: Rng + ?Sized>(
    model: &registration::io::Model,
    triangle_regions: &[u8],
    opts: &DigitizerOptions,
    rng: &mut R,
) -> Result<Digitized, DigitizeError> {
    let first = match &opts.regions {
        Regions::ByArea(r) => r.first().copied(),
        Regions::Shares(s) => s.first().map(|s| s.0),
    };
    let surface = MeshSurface::new(model, triangle_regions).ok_or(DigitizeError::EmptyRegion {
        region: first.unwrap_or(0),
    })?;
    digitize(&surface, &Isometry3::identity(), opts, rng)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::synthetic;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    /// P(|e| ≤ r) for e ~ N(0, I₃): erf(r/√2) − √(2/π)·r·exp(−r²/2), erf by its series.
    fn chi3_cdf(r: f64) -> f64 {
        let x = r / std::f64::consts::SQRT_2;
        let (mut term, mut erf) = (x, x);
        for n in 1..200 {
            term *= -x * x / n as f64;
            erf += term / (2 * n + 1) as f64;
        }
        erf *= 2.0 / std::f64::consts::PI.sqrt();
        erf - (2.0 / std::f64::consts::PI).sqrt() * r * (-r * r / 2.0).exp()
    }

    #[test]
    fn chi3_95_is_the_95th_percentile_of_a_3d_gaussian_magnitude() {
        assert!(
            (chi3_cdf(CHI3_95) - 0.95).abs() < 1e-12,
            "{}",
            chi3_cdf(CHI3_95)
        );
        // The value once used by the simulator, 2.795 483 5, is off in the eighth digit.
        assert!((chi3_cdf(2.795_483_5) - 0.95).abs() > 1e-10);
        assert!((sigma_from_95(0.3) - 0.1073).abs() < 1e-4);
    }

    #[test]
    fn is_seeded_and_honours_counts_shares_and_outliers() {
        let f = synthetic::femur();
        let opts = DigitizerOptions {
            count: 200,
            regions: Regions::Shares(vec![(1, 0.75), (2, 0.25)]),
            noise_sigma: sigma_from_95(0.0003),
            outlier_fraction: 0.1,
            outlier_offset: (0.002, 0.006),
        };
        let run = |seed| {
            digitize_mesh(
                &f.model,
                &f.triangle_regions,
                &opts,
                &mut ChaCha8Rng::seed_from_u64(seed),
            )
            .unwrap()
        };
        let (a, b) = (run(3), run(3));
        assert_eq!(a, b);
        assert_ne!(a, run(4));
        assert_eq!(a.points.len(), 200);
        assert_eq!(a.outlier.iter().filter(|&&o| o).count(), 20);
        assert_eq!(a.regions.iter().filter(|&&r| r == 1).count(), 150);
        assert_eq!(a.regions.iter().filter(|&&r| r == 2).count(), 50);
        // Inliers are within noise of their surface point, outliers 2–6 mm out.
        for i in 0..200 {
            let d = (a.points[i] - a.surface[i]).norm();
            if a.outlier[i] {
                assert!((0.0015..0.0065).contains(&d), "outlier {i} {d}");
            } else {
                assert!(d < 0.001, "inlier {i} {d}");
            }
        }
    }

    #[test]
    fn noise_is_0_3_mm_at_95_percent() {
        let t = synthetic::tibia();
        let opts = DigitizerOptions {
            count: 6000,
            regions: Regions::ByArea(vec![1, 2, 3]),
            noise_sigma: sigma_from_95(0.3e-3),
            outlier_fraction: 0.0,
            outlier_offset: (0.0, 0.0),
        };
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let d = digitize_mesh(&t.model, &t.triangle_regions, &opts, &mut rng).unwrap();
        let within = (0..d.points.len())
            .filter(|&i| (d.points[i] - d.surface[i]).norm() <= 0.3e-3)
            .count() as f64
            / d.points.len() as f64;
        assert!((within - 0.95).abs() < 0.01, "{within}");
    }

    #[test]
    fn an_empty_region_is_an_error() {
        let f = synthetic::femur();
        let opts = DigitizerOptions {
            count: 10,
            regions: Regions::Shares(vec![(1, 0.5), (9, 0.5)]),
            noise_sigma: 0.0,
            outlier_fraction: 0.0,
            outlier_offset: (0.0, 0.0),
        };
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        assert_eq!(
            digitize_mesh(&f.model, &f.triangle_regions, &opts, &mut rng),
            Err(DigitizeError::EmptyRegion { region: 9 })
        );
    }
}
