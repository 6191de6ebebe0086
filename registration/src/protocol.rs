//! The paper's whole protocol (Fig. 1): preregistration from landmarks (or a given initial
//! transform) → ICP → perturbation restarts to escape local minima → outlier elimination →
//! registration again from the current estimate → constraint diagnostics.
//!
//! Restarts ([`crate::restarts`], `Options::restarts`): the paper's variant (after Cuchet et
//! al.: after convergence, rotate the best transform so far by a fixed angle, default 0.5°,
//! about a random axis through the data centroid, run ICP again, and keep the result when its
//! RMS is lower; stop when the last K restarts all land within the rotation and translation
//! tolerances of the best, or at the budget), or ours, the default: trimmed ICP and a growing
//! schedule of rotations about the best, scored by the trimmed RMS. Outliers: drop every data
//! point farther from the model surface than `k·RMS` (but never within `outlier_floor` of it;
//! the distance to the surface — exact on a mesh —, not to the tangent plane, so that points
//! beyond a cropped model's edge go), register again, repeat until the inlier set is stable
//! or the round budget is spent. Everything is seeded: the same inputs and seed give
//! bit-identical output.

use crate::Error;
use crate::diagnostics::{self, Diagnostics};
use crate::envelope::Envelope;
use crate::geometry::{centroid, principal_spreads, rotation_about, transform_difference};
use crate::icp::{IcpOptions, IcpOutcome, icp};
use crate::landmarks::{Preregistration, preregister};
use crate::restarts::{Minimum, Restarts, Schedule, explore};
use crate::surface::{Closest, Hint, Matching, Surface};
use nalgebra::{Isometry3, Point3, UnitQuaternion, Vector3};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, UnitSphere};
use std::time::Instant;

/// A search minimum this close to where least squares ended is in the answer's own basin (the
/// schedule's quick runs stop within a degree or two of it, and the outlier pass moves the
/// estimate by tenths of a degree): it takes the layer fit's pose and score without refitting.
/// The verdict's rival radius ([`crate::verdict::RIVAL_ANGLE`],
/// [`crate::verdict::RIVAL_DISTANCE`]): nothing this close can be a rival. Radians, and metres
/// at the data centroid.
const SAME_MINIMUM_ANGLE: f64 = crate::verdict::RIVAL_ANGLE;
const SAME_MINIMUM_DISTANCE: f64 = crate::verdict::RIVAL_DISTANCE;

/// A search minimum whose least-squares score is more than this many times the answer's is
/// scored under the layer model where it is, not refitted: a layer cannot bring it within the
/// verdict's rival ratio (1.5). A pose scores low under the layer model only when most points
/// lie within a few σ of the surface (a point on a layer counts at the layer's density, 1/L,
/// which alone scores ≈ 0.6 mm), and then its trimmed least-squares RMS, over the best 80%, is
/// low too. Refitting such a minimum is what made the envelope stage the slowest of the
/// protocol (a wrong pose's EM runs its 60 iterations: 8 ms on the vertices, 30 ms on the
/// triangles of the bundled femur).
const RIVAL_REFIT_RATIO: f64 = 3.0;

/// Fewest data points the protocol registers (the diagnostics need more than 6).
pub const MIN_DATA_POINTS: usize = 8;

/// Settings of the protocol. `Default` is what `tka-register register` uses.
#[derive(Debug, Clone, PartialEq)]
pub struct Options {
    /// Each ICP run.
    pub icp: IcpOptions,
    /// Magnitude of the restart rotation, radians (the paper: 0.5°).
    pub perturbation: f64,
    /// Stop restarting once this many consecutive restarts land near the best (K).
    pub stable_restarts: usize,
    /// Restart budget per registration (0 disables restarts).
    pub max_restarts: usize,
    /// "Near the best": rotation tolerance, radians.
    pub rotation_tolerance: f64,
    /// "Near the best": translation tolerance at the data centroid, metres.
    pub translation_tolerance: f64,
    /// Outlier threshold factor: a point is an outlier beyond `outlier_k · RMS`.
    pub outlier_k: f64,
    /// Points within this distance of the model (metres) are never outliers.
    pub outlier_floor: f64,
    /// Outlier elimination rounds (0 disables the outlier pass).
    pub outlier_rounds: usize,
    /// Seed of the restart directions.
    pub seed: u64,
    /// Which restart scheme (`Schedule`, ours, by default; `Paper` the paper's 0.5° one, which
    /// uses the `perturbation`, `stable_restarts`, `max_restarts` and tolerance fields).
    pub restarts: Restarts,
    /// Settings of [`Restarts::Schedule`].
    pub schedule: Schedule,
    /// The last stage: the fit under the layer model ([`crate::envelope`]) for points a layer
    /// (cartilage, soft tissue) lifted off the bone; `None` ends with least squares (the paper).
    pub envelope: Option<Envelope>,
    /// The model's own error, for the covariance and the predicted TRE
    /// ([`diagnostics::ModelError`]); `None`: the model is the bone.
    pub model_error: Option<diagnostics::ModelError>,
}

impl Default for Options {
    fn default() -> Self {
        Options {
            icp: IcpOptions::default(),
            perturbation: 0.5f64.to_radians(),
            stable_restarts: 3,
            max_restarts: 20,
            rotation_tolerance: 0.1f64.to_radians(),
            translation_tolerance: 0.1e-3,
            outlier_k: 2.5,
            outlier_floor: 0.2e-3,
            outlier_rounds: 3,
            seed: 0,
            restarts: Restarts::default(),
            schedule: Schedule::default(),
            envelope: Some(Envelope::default()),
            model_error: Some(diagnostics::ModelError::CT_1MM),
        }
    }
}

impl Options {
    /// Plain ICP: no restarts, no outlier pass (the baseline the protocol is compared with).
    pub fn plain_icp() -> Self {
        Options {
            max_restarts: 0,
            outlier_rounds: 0,
            restarts: Restarts::Paper,
            envelope: None,
            ..Options::default()
        }
    }

    /// The paper's protocol: its 0.5° restarts.
    pub fn paper() -> Self {
        Options {
            restarts: Restarts::Paper,
            envelope: None,
            ..Options::default()
        }
    }
}

/// Where the iterations start.
#[derive(Debug, Clone, PartialEq)]
pub enum Init {
    /// Preregister from landmark pairs (model frame, data frame), metres.
    Landmarks {
        /// Landmarks picked on the model.
        model: Vec<Point3<f64>>,
        /// The same landmarks digitized.
        data: Vec<Point3<f64>>,
    },
    /// A given `model_from_data`.
    Transform(Isometry3<f64>),
}

/// Wall time of each phase, seconds.
#[derive(Debug, Clone, Copy, PartialEq, Default, serde::Serialize)]
pub struct Timing {
    /// Landmark fit.
    pub preregistration: f64,
    /// First ICP run.
    pub icp: f64,
    /// Restarts after the first ICP.
    pub restarts: f64,
    /// Outlier elimination (from the distances at the search's answer) and the registrations
    /// after it.
    pub outliers: f64,
    /// The envelope stage.
    pub envelope: f64,
    /// Constraint analysis.
    pub diagnostics: f64,
    /// The whole protocol.
    pub total: f64,
}

/// The outcome of [`register`].
#[derive(Debug, Clone, PartialEq)]
pub struct Registration {
    /// Final estimate: data coordinates → model coordinates.
    pub model_from_data: Isometry3<f64>,
    /// RMS residual of the inliers at the final estimate, metres.
    pub rms: f64,
    /// RMS residual of all data at the initial transform, matched to the nearest vertices,
    /// metres.
    pub rms_initial: f64,
    /// The estimate before outlier elimination (after ICP and restarts).
    pub model_from_data_before_outliers: Isometry3<f64>,
    /// RMS of all data at that estimate, metres.
    pub rms_before_outliers: f64,
    /// ICP iterations over all runs.
    pub iterations: usize,
    /// Restarts over all registrations.
    pub restarts: usize,
    /// Indices of the data points removed as outliers, ascending.
    pub outliers: Vec<usize>,
    /// Indices of the inliers the envelope stage judged lifted off the bone by a layer
    /// (cartilage, soft tissue), ascending: not in `rms` nor in the diagnostics.
    pub lifted: Vec<usize>,
    /// The envelope stage's estimates, when it ran.
    pub envelope: Option<EnvelopeSummary>,
    /// Number of data points in the final registration.
    pub inliers: usize,
    /// Distance of every data point to the model surface at the final estimate (see
    /// [`Surface::distance_to_surface`]; what the outlier rule compares), metres.
    pub distances: Vec<f64>,
    /// The same, signed: positive outside the model (along its outward normal), metres.
    pub signed_distances: Vec<f64>,
    /// The restart scheme used.
    pub restart_scheme: Restarts,
    /// The minima the schedule found, the answer's own included (with the paper's restarts:
    /// the answer's own, first, and what the half turns reached from it,
    /// [`crate::restarts::half_turn_rivals`]): what the verdict reads the restart spread from.
    pub minima: Vec<Minimum>,
    /// Constraint analysis at the final estimate (inliers).
    pub diagnostics: Diagnostics,
    /// The landmark stage, when used.
    pub preregistration: Option<Preregistration>,
    /// Phase timings.
    pub timing: Timing,
    /// Everything a user should know about (weak landmarks, weak directions, many outliers).
    pub warnings: Vec<String>,
}

/// What the envelope stage estimated.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct EnvelopeSummary {
    /// Whether its estimate was taken (false: it moved farther than a layer can explain, and
    /// the least-squares estimate was kept; the verdict refuses such a registration).
    pub applied: bool,
    /// Whether it found points on a layer (a share of at least
    /// [`Envelope::min_layer_share`]): least squares is then biased by them.
    pub layer_seen: bool,
    /// The surface component's σ, mm.
    pub sigma_mm: f64,
    /// Estimated share of the inliers on a layer.
    pub layer_share: f64,
    /// EM iterations.
    pub iterations: usize,
    /// How far the stage moved the estimate: rotation, degrees…
    pub moved_deg: f64,
    /// …and translation at the data centroid, mm.
    pub moved_mm: f64,
}

/// ICP then restarts; returns the best outcome, the restarts made and the iterations spent.
fn icp_with_restarts(
    surface: &Surface,
    data: &[Point3<f64>],
    first: IcpOutcome,
    opts: &Options,
    rng: &mut ChaCha8Rng,
) -> (IcpOutcome, usize, usize) {
    let mut best = first;
    let mut restarts = 0;
    let mut iterations = 0;
    let mut near = 0;
    let data_centroid = centroid(data);
    while restarts < opts.max_restarts && near < opts.stable_restarts {
        let axis: [f64; 3] = UnitSphere.sample(rng);
        let rot = UnitQuaternion::from_scaled_axis(Vector3::from(axis) * opts.perturbation);
        let c = best.model_from_data * data_centroid;
        let start = rotation_about(&c, &rot) * best.model_from_data;
        let out = icp(surface, data, &start, &opts.icp);
        restarts += 1;
        iterations += out.iterations;
        let (ang, tr) = transform_difference(&out.model_from_data, &best.model_from_data, &c);
        let close = ang <= opts.rotation_tolerance && tr <= opts.translation_tolerance;
        if out.rms < best.rms {
            best = out;
        }
        near = if close { near + 1 } else { 0 };
    }
    (best, restarts, iterations)
}

/// [`icp`] on `inliers` (`data` where `mask` holds), their hints taken from `hints` and put
/// back (`crate::icp::icp_hinted`).
fn icp_on(
    surface: &Surface,
    inliers: &[Point3<f64>],
    init: &Isometry3<f64>,
    opts: &crate::icp::IcpOptions,
    hints: &mut [Hint],
    mask: &[bool],
) -> crate::icp::IcpOutcome {
    let mut sub = select(hints, mask);
    let out = crate::icp::icp_hinted(surface, inliers, init, opts, &mut sub);
    scatter(hints, mask, &sub);
    out
}

/// Writes `sub` (one value per `true` of `mask`, in order) back into `all`.
fn scatter<T: Copy>(all: &mut [T], mask: &[bool], sub: &[T]) {
    for (a, s) in all
        .iter_mut()
        .zip(mask)
        .filter(|(_, m)| **m)
        .map(|(a, _)| a)
        .zip(sub)
    {
        *a = *s;
    }
}

/// What the protocol asks of every point at one pose (see [`at_pose`]).
struct AtPose {
    /// The match by the protocol's matching ([`Surface::closest`]).
    matches: Vec<Closest>,
    /// The residual as the metric measures it ([`residuals`]).
    residuals: Vec<f64>,
    /// The signed distance to the surface ([`Surface::signed_distance_to_surface`]).
    signed: Vec<f64>,
}

/// Each point's [`AtPose`] at `t`, from one search per point (on a mesh the exact search on the
/// triangles is most of the protocol's cost: two passes at the same pose were one too many).
fn at_pose(
    surface: &Surface,
    data: &[Point3<f64>],
    t: &Isometry3<f64>,
    opts: &Options,
    hints: &mut [Hint],
) -> AtPose {
    let mut at = AtPose {
        matches: Vec::with_capacity(data.len()),
        residuals: Vec::with_capacity(data.len()),
        signed: Vec::with_capacity(data.len()),
    };
    for (d, h) in data.iter().zip(hints) {
        let p = t * d;
        let (c, signed) = surface.closest_and_signed_distance_hinted(&p, opts.icp.matching, h);
        at.residuals
            .push(crate::icp::residual(opts.icp.metric, &p, &c));
        at.matches.push(c);
        at.signed.push(signed);
    }
    at
}

/// Each point's residual at `t` as the metric measures it (see [`crate::icp::residual`]),
/// matched by `matching`.
fn residuals(
    surface: &Surface,
    data: &[Point3<f64>],
    t: &Isometry3<f64>,
    metric: crate::icp::Metric,
    matching: Matching,
) -> Vec<f64> {
    data.iter()
        .map(|d| {
            let p = t * d;
            crate::icp::residual(metric, &p, &surface.closest(&p, matching))
        })
        .collect()
}

fn rms_of(d: &[f64], mask: &[bool]) -> f64 {
    let (sum, n) = d
        .iter()
        .zip(mask)
        .filter(|(_, m)| **m)
        .fold((0.0, 0usize), |(s, n), (x, _)| (s + x * x, n + 1));
    if n == 0 { 0.0 } else { (sum / n as f64).sqrt() }
}

fn select<T: Copy>(data: &[T], mask: &[bool]) -> Vec<T> {
    data.iter()
        .zip(mask)
        .filter(|(_, m)| **m)
        .map(|(p, _)| *p)
        .collect()
}

/// Registers `data` (data frame, metres) to `surface` (model frame) from `init`.
pub fn register(
    surface: &Surface,
    data: &[Point3<f64>],
    init: &Init,
    opts: &Options,
) -> Result<Registration, Error> {
    let t_start = Instant::now();
    if surface.len() < data.len() {
        return Err(Error::ModelSmallerThanData {
            model: surface.len(),
            data: data.len(),
        });
    }
    if data.len() < MIN_DATA_POINTS {
        return Err(Error::TooFewDataPoints {
            count: data.len(),
            min: MIN_DATA_POINTS,
        });
    }
    let (spread, _) = principal_spreads(data);
    if !(spread[0] > 0.0) || spread[1] < 0.05 * spread[0] {
        return Err(Error::Degenerate(
            "the data points lie (nearly) on a line: digitize a surface patch, not a line",
        ));
    }
    let mut timing = Timing::default();
    let mut warnings = Vec::new();
    let t0 = Instant::now();
    let (init_t, preregistration) = match init {
        Init::Landmarks { model, data } => {
            let p = preregister(model, data)?;
            warnings.extend(p.warnings.iter().map(|w| format!("landmarks: {w}")));
            (p.model_from_data, Some(p))
        }
        Init::Transform(t) => (*t, None),
    };
    timing.preregistration = t0.elapsed().as_secs_f64();
    let mut rng = ChaCha8Rng::seed_from_u64(opts.seed);
    let all = vec![true; data.len()];
    // Matched to the nearest vertices: the start is millimetres off, where an exact search of
    // the triangles costs ~2.5 µs a point (a fifth of a millisecond for 100 points, as much as
    // the first ICP run) and moves this RMS by a few micrometres (the bundled registrations
    // from their landmarks: 2–7 µm of 1.5–1.6 mm).
    let rms_initial = rms_of(
        &residuals(surface, data, &init_t, opts.icp.metric, Matching::Vertices),
        &all,
    );

    let mut minima = Vec::new();
    // The answer's trimmed score in the search (what the minima's scores compare with).
    let mut search_score = f64::INFINITY;
    let (mut best, mut restarts, mut iterations) = match opts.restarts {
        Restarts::Paper => {
            let t0 = Instant::now();
            let first = icp(surface, data, &init_t, &opts.icp);
            timing.icp = t0.elapsed().as_secs_f64();
            let t0 = Instant::now();
            let (best, restarts, it) = icp_with_restarts(surface, data, first, opts, &mut rng);
            timing.restarts = t0.elapsed().as_secs_f64();
            (best, restarts, first.iterations + it)
        }
        Restarts::Schedule => {
            let t0 = Instant::now();
            let ex = explore(surface, data, &init_t, &opts.icp, &opts.schedule);
            timing.icp = ex.first_icp_s;
            timing.restarts = t0.elapsed().as_secs_f64() - ex.first_icp_s;
            minima = ex.minima;
            search_score = ex.score;
            (ex.best, ex.restarts, ex.iterations)
        }
    };
    let before = best.model_from_data;
    let t0 = Instant::now();
    // The plain RMS there (the exploration's is trimmed) and the distances the outlier rule
    // starts from, from one search per point (timed with the outlier stage: on a mesh, the
    // first exact search of every point is a sixth of the protocol).
    // Each point's last exact triangle query, carried from stage to stage: the pose moves by
    // micrometres between them (`Surface::closest_hinted`).
    let mut hints = vec![Hint::default(); data.len()];
    let at = at_pose(surface, data, &before, opts, &mut hints);
    best.rms = rms_of(&at.residuals, &all);
    let rms_before_outliers = best.rms;
    let mut d: Vec<f64> = at.signed.iter().map(|x| x.abs()).collect();

    // The schedule's outlier rounds match vertices, as its search did; its last run matches
    // as asked (triangles on a mesh).
    let round_icp = match opts.restarts {
        Restarts::Paper => opts.icp,
        Restarts::Schedule => crate::icp::IcpOptions {
            matching: crate::surface::Matching::Vertices,
            ..opts.icp
        },
    };
    let mut mask = all.clone();
    let mut changed = false;
    for _ in 0..opts.outlier_rounds {
        let threshold = (opts.outlier_k * rms_of(&d, &mask)).max(opts.outlier_floor);
        // The points the last round left out have no distance yet (NaN): now that the threshold
        // is known, each needs it only if it is within the threshold.
        for (x, p) in d.iter_mut().zip(data) {
            if x.is_nan() {
                let q = best.model_from_data * p;
                *x = surface
                    .distance_to_surface_within(&q, threshold)
                    .unwrap_or(f64::INFINITY);
            }
        }
        let next: Vec<bool> = d.iter().map(|&x| x <= threshold).collect();
        if next == mask {
            break;
        }
        let kept = next.iter().filter(|&&m| m).count();
        if kept < MIN_DATA_POINTS.max(data.len() / 2) {
            warnings.push(format!(
                "outlier elimination stopped: it would keep only {kept} of {} points",
                data.len()
            ));
            break;
        }
        mask = next;
        let inliers = select(data, &mask);
        let again = icp_on(
            surface,
            &inliers,
            &best.model_from_data,
            &round_icp,
            &mut hints,
            &mask,
        );
        iterations += again.iterations;
        best = again;
        changed = true;
        // Exact for the inliers (the next threshold is their RMS); the others are filled in
        // above against it.
        d = data
            .iter()
            .zip(&mask)
            .zip(&mut hints)
            .map(|((p, &m), h)| {
                if m {
                    surface.distance_to_surface_hinted(&(best.model_from_data * p), h)
                } else {
                    f64::NAN
                }
            })
            .collect();
    }
    match opts.restarts {
        Restarts::Paper if changed => {
            // The registration repeated on the final inlier set, restarts included.
            let inliers = select(data, &mask);
            let (b, r, it) = icp_with_restarts(surface, &inliers, best, opts, &mut rng);
            best = b;
            restarts += r;
            iterations += it;
        }
        Restarts::Schedule => {
            // The search minimised the trimmed RMS on the vertices: finish on the inliers,
            // matched as asked.
            let inliers = select(data, &mask);
            let again = icp_on(
                surface,
                &inliers,
                &best.model_from_data,
                &opts.icp,
                &mut hints,
                &mask,
            );
            iterations += again.iterations;
            best = again;
        }
        _ => {}
    }
    timing.outliers = t0.elapsed().as_secs_f64();
    if opts.restarts == Restarts::Paper && opts.schedule.half_turns {
        // The paper's restarts search no rivals: the half turns give the verdict some.
        let (m, r, it) = crate::restarts::half_turn_rivals(
            surface,
            data,
            &best.model_from_data,
            &opts.icp,
            &opts.schedule,
        );
        search_score = m.first().map_or(f64::INFINITY, |a| a.score);
        minima = m;
        restarts += r;
        iterations += it;
    }
    let mut lifted = Vec::new();
    let mut envelope = None;
    if let Some(e) = &opts.envelope {
        let t0 = Instant::now();
        let index: Vec<usize> = (0..data.len()).filter(|&i| mask[i]).collect();
        let inliers = select(data, &mask);
        // The surface component is at least as wide as the model's declared error: started
        // tighter, the fit chases the lower envelope of the model's own error field.
        let e = &Envelope {
            sigma_start: opts
                .model_error
                .map_or(e.sigma_start, |m| e.sigma_start.hypot(m.rms)),
            ..*e
        };
        let mut inlier_hints = select(&hints, &mask);
        let fit = crate::envelope::fit_hinted(
            surface,
            &inliers,
            &best.model_from_data,
            opts.icp.matching,
            e,
            &mut inlier_hints,
        );
        scatter(&mut hints, &mask, &inlier_hints);
        let c = best.model_from_data * centroid(&inliers);
        let (moved_rad, moved_mm) =
            transform_difference(&fit.model_from_data, &best.model_from_data, &c);
        // A layer up to L thick biases least squares by less than L at the centroid and by
        // less than L over the data's radius in rotation; a larger move is not a layer's
        // correction but the EM wandering off (from a wrong minimum, typically): keep least
        // squares and say so (the verdict refuses it when it saw a layer). So too when most
        // points would be on a layer (cartilage covers the articular surfaces, not the bone),
        // and when the surface's σ is too wide to tell the layer from it (a CT model error:
        // the fit then chases the lower envelope of the model's own error field, measured
        // 1.7° → 3.6° on the budget's `all` seed 3).
        let radius = crate::geometry::rms_radius(&inliers);
        let plausible = |fit: &crate::envelope::EnvelopeFit, from: &Isometry3<f64>| {
            let (a, d) = transform_difference(&fit.model_from_data, from, &c);
            d <= e.layer_max
                && a * radius <= e.layer_max
                && fit.layer_share <= e.max_layer_share
                && fit.sigma <= e.max_sigma
        };
        let before_envelope = best.model_from_data;
        let applied = plausible(&fit, &before_envelope);
        if applied {
            lifted = fit.lifted().into_iter().map(|i| index[i]).collect();
            // Never more than the diagnostics can spare.
            if index.len() - lifted.len() < MIN_DATA_POINTS {
                lifted.clear();
            }
            for &i in &lifted {
                mask[i] = false;
            }
            best.model_from_data = fit.model_from_data;
            // The search's minima were scored under least squares, which a layer flattens (two
            // poses a few degrees apart fit a lifted cloud about as well): score them under the
            // layer model too, each refitted from where it was (where the refit is plausible),
            // by the layer model's score ([`crate::envelope::EnvelopeFit::score`]) — so the
            // verdict compares rivals with the answer under the model the answer was fitted by.
            // A minimum where least squares ended (the one the envelope started from) refits to
            // the answer: it takes the answer's pose and score without the work.
            for m in &mut minima {
                let (a, d) = transform_difference(&m.model_from_data, &before_envelope, &c);
                if a <= SAME_MINIMUM_ANGLE && d <= SAME_MINIMUM_DISTANCE {
                    m.model_from_data = fit.model_from_data;
                    m.score = fit.score;
                    continue;
                }
                let refit = m.score <= RIVAL_REFIT_RATIO * search_score;
                let f = refit.then(|| {
                    crate::envelope::fit(
                        surface,
                        &inliers,
                        &m.model_from_data,
                        opts.icp.matching,
                        e,
                    )
                });
                let f = if let Some(f) = f.filter(|f| plausible(f, &m.model_from_data)) {
                    f
                } else {
                    // A minimum too far behind to be a rival is scored on the vertices, as the
                    // search scored it: at a wrong pose most points are millimetres off, where
                    // an exact search of the triangles costs 3–5 µs a point (half a millisecond
                    // for the bundled femur's one such minimum, a sixth of its protocol), and
                    // the score moves by hundredths of a percent (14.938 → 14.944 times the
                    // answer's) where the verdict's line is 1.5.
                    let matching = if refit {
                        opts.icp.matching
                    } else {
                        Matching::Vertices
                    };
                    crate::envelope::score_at(surface, &inliers, &m.model_from_data, matching, e)
                };
                m.model_from_data = f.model_from_data;
                m.score = f.score;
            }
        } else {
            warnings.push(format!(
                "envelope: not taken (it moved the estimate {:.1}° / {:.1} mm with {:.0}% of the points on a layer and σ {:.2} mm; taken up to {:.1} mm at the centroid, {:.0}% lifted and σ {:.2} mm): kept least squares",
                moved_rad.to_degrees(),
                moved_mm * 1e3,
                fit.layer_share * 100.0,
                fit.sigma * 1e3,
                e.layer_max * 1e3,
                e.max_layer_share * 100.0,
                e.max_sigma * 1e3
            ));
        }
        iterations += fit.iterations;
        envelope = Some(EnvelopeSummary {
            applied,
            layer_seen: fit.layer_share >= e.min_layer_share,
            sigma_mm: fit.sigma * 1e3,
            layer_share: fit.layer_share,
            iterations: fit.iterations,
            moved_deg: moved_rad.to_degrees(),
            moved_mm: moved_mm * 1e3,
        });
        timing.envelope = t0.elapsed().as_secs_f64();
    }
    let at = at_pose(surface, data, &best.model_from_data, opts, &mut hints);
    let d: Vec<f64> = at.signed.iter().map(|x| x.abs()).collect();

    let outliers: Vec<usize> = mask
        .iter()
        .enumerate()
        .filter(|(i, m)| !**m && lifted.binary_search(i).is_err())
        .map(|(i, _)| i)
        .collect();
    let (inliers_moved, inlier_matches): (Vec<Point3<f64>>, Vec<Closest>) = data
        .iter()
        .zip(&mask)
        .zip(&at.matches)
        .filter(|((_, m), _)| **m)
        .map(|((p, _), c)| (best.model_from_data * p, *c))
        .unzip();
    let t0 = Instant::now();
    // The matches at the answer, found once for the residuals and distances above.
    let diagnostics =
        diagnostics::analyse_matched(&inliers_moved, &inlier_matches, opts.model_error.as_ref());
    timing.diagnostics = t0.elapsed().as_secs_f64();
    warnings.extend(diagnostics.warnings());
    if outliers.len() * 5 > data.len() {
        warnings.push(format!(
            "{} of {} points were removed as outliers: check the digitization",
            outliers.len(),
            data.len()
        ));
    }
    let rms = rms_of(&at.residuals, &mask);
    let signed_distances = at.signed;
    timing.total = t_start.elapsed().as_secs_f64();
    Ok(Registration {
        model_from_data: best.model_from_data,
        rms,
        rms_initial,
        model_from_data_before_outliers: before,
        rms_before_outliers,
        iterations,
        restarts,
        inliers: data.len() - outliers.len(),
        outliers,
        lifted,
        envelope,
        distances: d,
        signed_distances,
        restart_scheme: opts.restarts,
        minima,
        diagnostics,
        preregistration,
        timing,
        warnings,
    })
}

/// Distance of each point (data frame) to the model surface after registration, metres (see
/// [`Surface::distance_to_surface`]): what a surgeon checks by touching verification points
/// before cutting.
pub fn check_point_distances(
    surface: &Surface,
    points: &[Point3<f64>],
    model_from_data: &Isometry3<f64>,
) -> Vec<f64> {
    points
        .iter()
        .map(|p| surface.distance_to_surface(&(model_from_data * p)))
        .collect()
}
