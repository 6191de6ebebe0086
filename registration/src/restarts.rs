//! Escaping wrong minima: the restart schemes of the protocol (`--restarts paper|schedule`).
//!
//! - **Paper** (section 3, after Cuchet et al.): rotate the best estimate by 0.5° about a random
//!   axis, run ICP, keep the lower RMS, until K restarts land near the best. A 0.5° nudge cannot
//!   leave a wrong basin; it polishes the minimum it is in.
//! - **Schedule** (ours, the default): trimmed ICP from the start; then candidate starts on a
//!   growing schedule of rotations about the current best (about the data centroid, along the
//!   data's principal axes and spread directions), each run briefly by trimmed ICP on a
//!   spread-out subset of the data and scored by the trimmed RMS over all the data (the
//!   outliers, and the points a wrong pose leaves far from the model, do not count). A candidate
//!   that scores clearly better is refined and becomes the best, and the schedule starts again
//!   around it. Every minimum found is kept: the verdict ([`crate::verdict`]) reads the spread of
//!   the minima (a rival of nearly the same score far from the answer means the data cannot
//!   tell them apart).
//!
//! Seeded only through the data: the schedule is deterministic.

use crate::geometry::{centroid, principal_spreads, rotation_about, transform_difference};
use crate::icp::{IcpOptions, IcpOutcome, Scratch, icp_trimmed, icp_trimmed_until, trimmed_rms};
use crate::surface::{Matching, Surface};
use crate::verdict::{RIVAL_ANGLE, RIVAL_DISTANCE};
use nalgebra::{Isometry3, Point3, UnitQuaternion, Vector3};

/// How the protocol looks for a better minimum once ICP has converged.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Restarts {
    /// The paper's 0.5° perturbation restarts.
    Paper,
    /// A growing schedule of rotations around the best, scored by the trimmed RMS.
    #[default]
    Schedule,
}

/// Settings of [`Restarts::Schedule`].
#[derive(Debug, Clone, PartialEq)]
pub struct Schedule {
    /// Rotation magnitudes tried around the current best, radians, in order.
    pub levels: Vec<f64>,
    /// Rotation axes per level: 6 = ± the data's principal axes; otherwise that many
    /// directions spread over the sphere (in the principal axes' frame).
    pub axes: Vec<usize>,
    /// Data points of the exploratory ICP runs (a spread-out subset; all when fewer).
    pub explore_points: usize,
    /// Iteration budget of an exploratory run.
    pub explore_iterations: usize,
    /// Share of the matches that each trimmed step and the score use.
    pub keep: f64,
    /// A candidate replaces the best when its score is below `improvement ×` the best's.
    pub improvement: f64,
    /// How often the schedule may start again around a new best.
    pub max_rounds: usize,
    /// A best whose score is at most this (metres) is taken as clean: the schedule stops
    /// after the first level that finds nothing better (the later levels are for escaping).
    pub clean_score: f64,
    /// After the levels, also start from the best turned half a turn about each of the
    /// model's principal axes (see [`explore`]).
    pub half_turns: bool,
}

impl Default for Schedule {
    fn default() -> Self {
        Schedule {
            levels: [20.0f64, 40.0, 60.0, 90.0, 120.0]
                .map(f64::to_radians)
                .to_vec(),
            axes: vec![6, 12, 12, 12, 12],
            explore_points: 48,
            explore_iterations: 15,
            keep: 0.8,
            improvement: 0.9,
            max_rounds: 2,
            clean_score: 0.5e-3,
            half_turns: true,
        }
    }
}

/// A minimum one of the runs converged to.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Minimum {
    /// Where it is.
    pub model_from_data: Isometry3<f64>,
    /// Its trimmed RMS over all the data, metres (after the envelope stage: refitted under the
    /// layer model, its surface σ; [`crate::protocol::register`]).
    pub score: f64,
}

/// What [`explore`] found.
#[derive(Debug, Clone, PartialEq)]
pub struct Exploration {
    /// The best minimum, refined by trimmed ICP on all the data.
    pub best: IcpOutcome,
    /// Its score (trimmed RMS over all the data), metres.
    pub score: f64,
    /// Every minimum found, the best's first start included.
    pub minima: Vec<Minimum>,
    /// Exploratory runs made.
    pub restarts: usize,
    /// ICP iterations over all runs.
    pub iterations: usize,
    /// Wall time of the first run, from the start, seconds.
    pub first_icp_s: f64,
}

/// `n` directions spread over the unit sphere (a Fibonacci lattice; ± the axes for 6).
pub fn directions(n: usize) -> Vec<Vector3<f64>> {
    if n == 6 {
        return vec![
            Vector3::x(),
            -Vector3::x(),
            Vector3::y(),
            -Vector3::y(),
            Vector3::z(),
            -Vector3::z(),
        ];
    }
    let golden = std::f64::consts::PI * (3.0 - 5f64.sqrt());
    (0..n)
        .map(|i| {
            let z = 1.0 - (2.0 * i as f64 + 1.0) / n as f64;
            let r = (1.0 - z * z).max(0.0).sqrt();
            let phi = golden * i as f64;
            Vector3::new(r * phi.cos(), r * phi.sin(), z)
        })
        .collect()
}

/// Up to `n` data points spread over the set: farthest-point sampling from the point farthest
/// from the centroid (deterministic).
pub fn spread_subset(data: &[Point3<f64>], n: usize) -> Vec<Point3<f64>> {
    if data.len() <= n || n == 0 {
        return data.to_vec();
    }
    let c = centroid(data);
    let mut first = 0;
    let mut far = -1.0;
    for (i, p) in data.iter().enumerate() {
        let d = (p - c).norm_squared();
        if d > far {
            far = d;
            first = i;
        }
    }
    let mut nearest: Vec<f64> = data
        .iter()
        .map(|p| (p - data[first]).norm_squared())
        .collect();
    let mut out = Vec::with_capacity(n);
    out.push(data[first]);
    while out.len() < n {
        let (i, _) = nearest
            .iter()
            .enumerate()
            .fold((0, -1.0), |b, (i, &d)| if d > b.1 { (i, d) } else { b });
        let p = data[i];
        out.push(p);
        for (d, q) in nearest.iter_mut().zip(data) {
            *d = d.min((q - p).norm_squared());
        }
    }
    out
}

/// Runs the schedule from `start` (see the module docs). The search runs on the model's
/// vertices (point-to-plane to their normals: nearly exact and several times cheaper than the
/// triangles), whatever `icp.matching` says: the protocol refines the answer with it.
pub fn explore(
    surface: &Surface,
    data: &[Point3<f64>],
    start: &Isometry3<f64>,
    icp: &IcpOptions,
    s: &Schedule,
) -> Exploration {
    let mut x = Explorer::new(surface, data, icp, s);
    let t0 = std::time::Instant::now();
    let mut best = icp_trimmed(surface, data, start, &x.search, s.keep, &mut x.scratch);
    let first_icp_s = t0.elapsed().as_secs_f64();
    x.iterations += best.iterations;
    x.minima.push(minimum(&best));
    let (_, axes) = principal_spreads(data);
    for _round in 0..=s.max_rounds {
        let best_sub = x.subset_score(&best.model_from_data);
        let centre = best.model_from_data * x.data_centroid;
        // The data's principal axes, in the model frame.
        let frame = best.model_from_data.rotation.to_rotation_matrix().matrix() * axes;
        let mut champion: Option<Minimum> = None;
        for (&level, &count) in s.levels.iter().zip(&s.axes) {
            for dir in directions(count) {
                let axis = (frame * dir).normalize();
                let rot = UnitQuaternion::from_scaled_axis(axis * level);
                let m = x.candidate(
                    &(rotation_about(&centre, &rot) * best.model_from_data),
                    &minimum(&best),
                    best_sub,
                );
                champion = better(m, champion, best.rms * s.improvement);
            }
            if champion.is_some() || best.rms <= s.clean_score {
                break;
            }
        }
        match champion.and_then(|c| x.refine(&c, &best)) {
            Some(refined) => best = refined,
            None => break,
        }
    }
    // Half turns about the model's principal axes through its centroid, from wherever the
    // levels ended: the wrong minimum a near-symmetric bone offers lies there, beyond every
    // level, and a best that scores clean stops the levels after their first. A proximal
    // tibia turned 180° about its shaft still fits 83–87% of a plateau digitization within
    // 1 mm (3.6 mm off at the fiducials; `far_starts.rs`), with no rival near the truth to
    // show it. From the truth, the half turns start in flipped basins and score far worse.
    if s.half_turns {
        let champion = x.half_turns(&minimum(&best), best.rms * s.improvement);
        if let Some(refined) = champion.and_then(|c| x.refine(&c, &best)) {
            best = refined;
        }
    }
    Exploration {
        score: best.rms,
        best,
        minima: x.minima,
        restarts: x.restarts,
        iterations: x.iterations,
        first_icp_s,
    }
}

/// A half turn is run only when the subset's trimmed RMS where it lands is at most this many
/// times the best's on the subset, or [`HALF_TURN_SCREEN_FLOOR`] if more. Measured: the tibia's
/// near-symmetric half turn lands at 0.25–0.33 mm (the answer's subset score 0.42–0.54 mm;
/// `far_starts.rs`), the flips of the bundled femur and tibia at 2.3–7.6 mm, whose quick runs
/// end at 1.5–3.9 mm, 15–40 times the answer's score: never a rival, and half the schedule's
/// time when they ran.
const HALF_TURN_SCREEN_FACTOR: f64 = 4.0;
/// See [`HALF_TURN_SCREEN_FACTOR`], metres.
const HALF_TURN_SCREEN_FLOOR: f64 = 1.5e-3;

/// A run's outcome as a minimum (its trimmed score).
fn minimum(o: &IcpOutcome) -> Minimum {
    Minimum {
        model_from_data: o.model_from_data,
        score: o.rms,
    }
}

/// `m` when it scores below `bar` and below the champion so far; else the champion.
fn better(m: Minimum, champion: Option<Minimum>, bar: f64) -> Option<Minimum> {
    if m.score < bar && champion.is_none_or(|c| m.score < c.score) {
        Some(m)
    } else {
        champion
    }
}

/// What [`explore`]'s runs share: the data, the settings and the tally.
struct Explorer<'a> {
    surface: &'a Surface,
    data: &'a [Point3<f64>],
    /// The spread-out subset the quick runs use.
    sub: Vec<Point3<f64>>,
    /// Full runs and scores: on the vertices.
    search: IcpOptions,
    /// The quick runs: the search's, with a small budget and a loose tolerance.
    quick: IcpOptions,
    keep: f64,
    /// The runs and scores on all the data.
    scratch: Scratch,
    /// The quick runs and scores on the subset (each point's hint is its own).
    sub_scratch: Scratch,
    minima: Vec<Minimum>,
    restarts: usize,
    iterations: usize,
    data_centroid: Point3<f64>,
}

/// The half-turn check alone, for an answer the schedule did not search (the paper's restarts,
/// plain ICP): the answer's own minimum, first, and the minima quick runs reach from it turned
/// half a turn about each of the model's principal axes, scored as the schedule scores its
/// minima, so that the verdict's rival check sees a near-symmetric wrong minimum (or the right
/// one, when the answer is the wrong one). Returns the minima, the runs and their iterations.
pub fn half_turn_rivals(
    surface: &Surface,
    data: &[Point3<f64>],
    answer: &Isometry3<f64>,
    icp: &IcpOptions,
    s: &Schedule,
) -> (Vec<Minimum>, usize, usize) {
    let mut x = Explorer::new(surface, data, icp, s);
    let score = trimmed_rms(surface, data, answer, &x.search, s.keep, &mut x.scratch);
    let home = Minimum {
        model_from_data: *answer,
        score,
    };
    x.minima.push(home);
    x.half_turns(&home, 0.0);
    (x.minima, x.restarts, x.iterations)
}

impl<'a> Explorer<'a> {
    fn new(
        surface: &'a Surface,
        data: &'a [Point3<f64>],
        icp: &IcpOptions,
        s: &Schedule,
    ) -> Explorer<'a> {
        let search = IcpOptions {
            matching: Matching::Vertices,
            ..*icp
        };
        Explorer {
            surface,
            data,
            sub: spread_subset(data, s.explore_points),
            search,
            quick: IcpOptions {
                max_iterations: s.explore_iterations,
                relative_tolerance: icp.relative_tolerance.max(1e-4),
                ..search
            },
            keep: s.keep,
            scratch: Scratch::default(),
            sub_scratch: Scratch::default(),
            minima: Vec::new(),
            restarts: 0,
            iterations: 0,
            data_centroid: centroid(data),
        }
    }

    /// Quick runs from `home` (the best so far) turned half a turn about each of the model's
    /// principal axes through its centroid (as the bone's own near-symmetry would turn it), those
    /// that land near a fit; returns the best-scoring one below `bar`.
    fn half_turns(&mut self, home: &Minimum, bar: f64) -> Option<Minimum> {
        let from = &home.model_from_data;
        let points = self.surface.points();
        let (_, model_axes) = principal_spreads(points);
        let model_centre = centroid(points);
        let best_sub = self.subset_score(from);
        let mut champion = None;
        for k in 0..3 {
            let axis = model_axes.column(k).normalize();
            let turn = UnitQuaternion::from_scaled_axis(axis * std::f64::consts::PI);
            let start = rotation_about(&model_centre, &turn) * from;
            // A near-symmetry fits nearly as well where the turn lands; a flip does not, and
            // its quick run (matching points far from the surface) is the costly kind.
            let at_start = self.subset_score(&start);
            if at_start > (HALF_TURN_SCREEN_FACTOR * best_sub).max(HALF_TURN_SCREEN_FLOOR) {
                continue;
            }
            let m = self.candidate(&start, home, best_sub);
            champion = better(m, champion, bar);
        }
        champion
    }

    /// The trimmed score at `pose` on the subset: a cheap first look at a pose.
    fn subset_score(&mut self, pose: &Isometry3<f64>) -> f64 {
        trimmed_rms(
            self.surface,
            &self.sub,
            pose,
            &self.search,
            self.keep,
            &mut self.sub_scratch,
        )
    }

    /// A quick run from `from`, scored by the trimmed RMS over all the data and kept. One that
    /// comes within the verdict's rival radius of `home` (the best so far) has found `home`'s
    /// own minimum again: it stops there and is kept as `home` itself, pose and score, without
    /// the scoring pass (nothing that close is a rival, and it cannot beat a converged best by
    /// the schedule's margin). Stopping on arrival saves about half of a quick run's
    /// iterations: the runs from the 20° level enter the radius after 2–5 and converged after
    /// 5–8 (bundled femur and tibia).
    fn candidate(&mut self, from: &Isometry3<f64>, home: &Minimum, best_sub: f64) -> Minimum {
        let at = home.model_from_data * self.data_centroid;
        let near_home = |t: &Isometry3<f64>| {
            let (angle, distance) = transform_difference(t, &home.model_from_data, &at);
            angle <= RIVAL_ANGLE && distance <= RIVAL_DISTANCE
        };
        let out = icp_trimmed_until(
            self.surface,
            &self.sub,
            from,
            &self.quick,
            self.keep,
            &mut self.sub_scratch,
            near_home,
        );
        self.restarts += 1;
        self.iterations += out.iterations;
        let m = if near_home(&out.model_from_data) {
            *home
        } else {
            Minimum {
                model_from_data: out.model_from_data,
                // Clearly worse on the subset: not a contender, and not a rival either.
                score: if out.rms > 2.0 * best_sub {
                    out.rms
                } else {
                    trimmed_rms(
                        self.surface,
                        self.data,
                        &out.model_from_data,
                        &self.search,
                        self.keep,
                        &mut self.scratch,
                    )
                },
            }
        };
        self.minima.push(m);
        m
    }

    /// The champion refined by trimmed ICP on all the data, when it then beats `best`.
    fn refine(&mut self, champion: &Minimum, best: &IcpOutcome) -> Option<IcpOutcome> {
        let refined = icp_trimmed(
            self.surface,
            self.data,
            &champion.model_from_data,
            &self.search,
            self.keep,
            &mut self.scratch,
        );
        self.iterations += refined.iterations;
        if !(refined.rms < best.rms) {
            return None;
        }
        self.minima.push(Minimum {
            model_from_data: refined.model_from_data,
            score: refined.rms,
        });
        Some(refined)
    }
}

/// The best-scoring minimum at least `angle` (radians) or `distance` (metres, at `at`) away
/// from `from`, if any: the rival of an answer.
pub fn rival(
    minima: &[Minimum],
    from: &Isometry3<f64>,
    at: &Point3<f64>,
    angle: f64,
    distance: f64,
) -> Option<Minimum> {
    minima
        .iter()
        .filter(|m| {
            let (a, d) = transform_difference(&m.model_from_data, from, at);
            a > angle || d > distance
        })
        .copied()
        .min_by(|a, b| a.score.total_cmp(&b.score))
}
