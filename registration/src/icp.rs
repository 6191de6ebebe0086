//! Iterative closest point (Besl & McKay 1992): match every data point to its closest model
//! point, solve the rigid step in closed form, repeat until the relative change of the RMS
//! distance falls below a threshold or the iteration budget is spent.
//!
//! Two step metrics: point-to-point (the paper's; the SVD fit of [`crate::geometry`]) and
//! point-to-plane (Chen & Medioni; one linearised 6×6 solve per iteration, the rotation rebuilt
//! exactly from its axis-angle vector). The loop allocates nothing (a run allocates its points'
//! hints once, `Surface::closest_hinted`; a [`Scratch`] keeps them from run to run).

use crate::geometry::RigidFitAccumulator;
use crate::surface::{Closest, Hint, Matching, Surface};
use nalgebra::{Isometry3, Matrix6, Point3, Translation3, UnitQuaternion, Vector3, Vector6};

/// The quantity each ICP step minimises.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Metric {
    /// Squared distances to the matched points (Besl & McKay; the paper).
    PointToPoint,
    /// Squared distances to the tangent planes at the matched points (Chen & Medioni).
    PointToPlane,
}

/// ICP settings.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct IcpOptions {
    /// Step metric.
    pub metric: Metric,
    /// Vertices or triangles.
    pub matching: Matching,
    /// Iteration budget of one ICP run.
    pub max_iterations: usize,
    /// Stop when `(rms_prev − rms) / rms_prev` falls below this, or (point-to-plane) when the
    /// step's own linearised model predicts a change below it.
    pub relative_tolerance: f64,
}

impl Default for IcpOptions {
    fn default() -> Self {
        IcpOptions {
            metric: Metric::PointToPlane,
            matching: Matching::Vertices,
            max_iterations: 100,
            relative_tolerance: 1e-6,
        }
    }
}

/// The result of one ICP run.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct IcpOutcome {
    /// The estimate, mapping data coordinates into the model frame.
    pub model_from_data: Isometry3<f64>,
    /// RMS residual at `model_from_data` (see [`residual`]), metres.
    pub rms: f64,
    /// Steps taken.
    pub iterations: usize,
    /// Whether the RMS criterion stopped it (rather than the budget or a degenerate step).
    pub converged: bool,
}

/// RMS below which the data sit on the model and iterating is pointless (metres).
const RMS_FLOOR: f64 = 1e-12;

/// The residual each metric minimises, for a point `p` matched to `c`: the Euclidean distance
/// (point-to-point) or the distance to the tangent plane (point-to-plane), metres.
#[inline]
pub fn residual(metric: Metric, p: &Point3<f64>, c: &crate::surface::Closest) -> f64 {
    match metric {
        Metric::PointToPoint => c.distance,
        Metric::PointToPlane => (p - c.point).dot(&c.normal).abs(),
    }
}

/// RMS residual of `data` under `model_from_data` (see [`residual`]).
pub fn rms_at(
    surface: &Surface,
    data: &[Point3<f64>],
    model_from_data: &Isometry3<f64>,
    opts: &IcpOptions,
) -> f64 {
    if data.is_empty() {
        return 0.0;
    }
    let sum: f64 = data
        .iter()
        .map(|d| {
            let p = model_from_data * d;
            let r = residual(opts.metric, &p, &surface.closest(&p, opts.matching));
            r * r
        })
        .sum();
    (sum / data.len() as f64).sqrt()
}

/// Runs ICP from `init` on `data` (data frame) against `surface` (model frame).
pub fn icp(
    surface: &Surface,
    data: &[Point3<f64>],
    init: &Isometry3<f64>,
    opts: &IcpOptions,
) -> IcpOutcome {
    icp_hinted(
        surface,
        data,
        init,
        opts,
        &mut vec![Hint::default(); data.len()],
    )
}

/// [`icp`], each point's triangle queries using and renewing its hint in `hints` (one per point
/// of `data`; a point beyond its end queries plainly; `Surface::closest_hinted`): a run that starts where an earlier query of the same
/// points left off saves its first iteration's searches too. The same outcome as [`icp`].
pub fn icp_hinted(
    surface: &Surface,
    data: &[Point3<f64>],
    init: &Isometry3<f64>,
    opts: &IcpOptions,
    hints: &mut [Hint],
) -> IcpOutcome {
    let data_centroid = crate::geometry::centroid(data);
    run(
        init,
        opts,
        |t| {
            let mut closest =
                |i: usize, p: &Point3<f64>| surface.closest_by(p, opts.matching, hints.get_mut(i));
            match opts.metric {
                Metric::PointToPoint => point_to_point_step(data, t, &mut closest),
                Metric::PointToPlane => {
                    point_to_plane_step(data, t, &(t * data_centroid), &mut closest)
                }
            }
        },
        |_| false,
    )
}

/// The loop every ICP run shares: `iterate` matches at the current pose and returns the
/// iteration there; the run keeps the lowest-RMS pose it matched at and ends when it has
/// converged, spent its budget, met a degenerate step or `arrived` accepts the pose; else it
/// takes the step.
fn run(
    init: &Isometry3<f64>,
    opts: &IcpOptions,
    mut iterate: impl FnMut(&Isometry3<f64>) -> Iteration,
    arrived: impl Fn(&Isometry3<f64>) -> bool,
) -> IcpOutcome {
    let mut t = *init;
    let mut prev = f64::INFINITY;
    let mut iterations = 0;
    let mut best = IcpOutcome {
        model_from_data: t,
        rms: f64::INFINITY,
        iterations: 0,
        converged: false,
    };
    loop {
        let it = iterate(&t);
        if it.rms < best.rms {
            best.model_from_data = t;
            best.rms = it.rms;
        }
        let converged = it.converged(prev, opts.relative_tolerance);
        match it.step {
            Some(step) if !converged && iterations < opts.max_iterations && !arrived(&t) => {
                t = step * t;
                prev = it.rms;
                iterations += 1;
            }
            _ => {
                best.iterations = iterations;
                best.converged = converged;
                return best;
            }
        }
    }
}

/// One ICP iteration at `t`: match every point, return the RMS there and the rigid step
/// (`None` when degenerate). Exposed for benchmarks; [`icp`] loops over it.
pub fn step(
    surface: &Surface,
    data: &[Point3<f64>],
    t: &Isometry3<f64>,
    opts: &IcpOptions,
) -> (f64, Option<Isometry3<f64>>) {
    let mut closest = |_: usize, p: &Point3<f64>| surface.closest(p, opts.matching);
    let it = match opts.metric {
        Metric::PointToPoint => point_to_point_step(data, t, &mut closest),
        Metric::PointToPlane => {
            let c = t * crate::geometry::centroid(data);
            point_to_plane_step(data, t, &c, &mut closest)
        }
    };
    (it.rms, it.step)
}

/// Matches every point at `t`; returns the RMS there and the point-to-point step.
#[inline]
fn point_to_point_step(
    data: &[Point3<f64>],
    t: &Isometry3<f64>,
    // The match of data point `i` moved to `p` (`Surface::closest`, or its hinted form).
    closest: &mut impl FnMut(usize, &Point3<f64>) -> Closest,
) -> Iteration {
    let Some(first) = data.first() else {
        return Iteration::default();
    };
    let mut acc = RigidFitAccumulator::new(t * first);
    let mut sum = 0.0;
    for (i, d) in data.iter().enumerate() {
        let p = t * d;
        let c = closest(i, &p);
        sum += c.distance * c.distance;
        acc.add(&p, &c.point);
    }
    Iteration {
        rms: (sum / data.len() as f64).sqrt(),
        step: acc.solve(),
        predicted_change: f64::INFINITY,
    }
}

/// Matches every point at `t`; returns the RMS there and the linearised point-to-plane step
/// about `center` (the moved data centroid, for conditioning).
#[inline]
fn point_to_plane_step(
    data: &[Point3<f64>],
    t: &Isometry3<f64>,
    center: &Point3<f64>,
    // As in `point_to_point_step`.
    closest: &mut impl FnMut(usize, &Point3<f64>) -> Closest,
) -> Iteration {
    let mut jtj = Matrix6::<f64>::zeros();
    let mut jtr = Vector6::<f64>::zeros();
    let mut sum = 0.0;
    for (i, d) in data.iter().enumerate() {
        let p = t * d;
        let c = closest(i, &p);
        let n = c.normal;
        let r = (p - c.point).dot(&n);
        sum += r * r;
        let pc = p - center;
        let a = pc.cross(&n);
        let j = Vector6::new(a.x, a.y, a.z, n.x, n.y, n.z);
        jtj += j * j.transpose();
        jtr += j * r;
    }
    let rms = if data.is_empty() {
        0.0
    } else {
        (sum / data.len() as f64).sqrt()
    };
    Iteration::of_plane_step(rms, sum, plane_step(&jtj, &jtr, center))
}

/// One ICP iteration's outcome: the RMS where it matched, the rigid step from there (`None`
/// when degenerate), and the relative RMS change the step's own model predicts (point-to-plane;
/// infinite when unknown).
#[derive(Debug, Clone, Copy)]
struct Iteration {
    rms: f64,
    step: Option<Isometry3<f64>>,
    predicted_change: f64,
}

impl Default for Iteration {
    fn default() -> Self {
        Iteration {
            rms: 0.0,
            step: None,
            predicted_change: f64::INFINITY,
        }
    }
}

impl Iteration {
    fn of_plane_step(rms: f64, sum: f64, step: Option<(Isometry3<f64>, f64)>) -> Self {
        Iteration {
            rms,
            step: step.map(|(s, _)| s),
            predicted_change: step.map_or(f64::INFINITY, |(_, d)| predicted_change(sum, d)),
        }
    }

    /// Whether the run has converged at this iteration's pose: its RMS is at the floor, it
    /// improved on `prev` by less than `tolerance` (relative; an increase counts too: matching
    /// to a discrete point set can make the RMS jitter near the minimum), or its own step is
    /// predicted to improve it by less than that. The last saves the run's confirming
    /// iteration: near the minimum the point-to-plane model's prediction is what the next
    /// iteration would measure, and the step it would take is sub-micrometre.
    fn converged(&self, prev: f64, tolerance: f64) -> bool {
        self.rms < RMS_FLOOR
            || (prev.is_finite() && ((prev - self.rms) / prev) < tolerance)
            || self.predicted_change < tolerance
    }
}

/// Solves `(JᵀJ + λI) x = −Jᵀr` for `x = (ω, t)` and builds the exact rigid step
/// `p ↦ c + R(ω)(p − c) + t`. The tiny damping λ keeps free directions (a surface of revolution)
/// from blowing up: they simply do not move.
pub(crate) fn solve_plane_step(
    jtj: &Matrix6<f64>,
    jtr: &Vector6<f64>,
    center: &Point3<f64>,
) -> Option<Isometry3<f64>> {
    plane_step(jtj, jtr, center).map(|(step, _)| step)
}

/// [`solve_plane_step`], and the decrease of the sum of squared residuals the linearised model
/// predicts for the step (`−xᵀJᵀr ≥ 0`; exact while the matches stay).
fn plane_step(
    jtj: &Matrix6<f64>,
    jtr: &Vector6<f64>,
    center: &Point3<f64>,
) -> Option<(Isometry3<f64>, f64)> {
    let trace = jtj.trace();
    if !(trace > 0.0) {
        return None;
    }
    let damped = jtj + Matrix6::identity() * (trace * 1e-12);
    let x = damped.cholesky()?.solve(&(-jtr));
    let decrease = -x.dot(jtr);
    let omega = Vector3::new(x[0], x[1], x[2]);
    let tr = Vector3::new(x[3], x[4], x[5]);
    let rot = UnitQuaternion::from_scaled_axis(omega);
    let c = Translation3::from(center.coords);
    Some((
        Translation3::from(tr)
            * c
            * Isometry3::from_parts(Translation3::identity(), rot)
            * c.inverse(),
        decrease,
    ))
}

/// The relative RMS change a step that lowers the sum of squares `sum` by `decrease` makes.
fn predicted_change(sum: f64, decrease: f64) -> f64 {
    if sum > 0.0 {
        1.0 - (1.0 - (decrease / sum).clamp(0.0, 1.0)).sqrt()
    } else {
        0.0
    }
}

/// One match of a trimmed step: moved point, matched point, normal there, |residual|.
type Match = (Point3<f64>, Point3<f64>, Vector3<f64>, f64);

/// Buffers of [`icp_trimmed`] and [`trimmed_rms`], allocated once and reused across runs.
#[derive(Debug, Default, Clone)]
pub struct Scratch {
    /// Per data point: moved point, matched point, normal, |residual|.
    matches: Vec<Match>,
    /// The |residual|s, reordered by the quantile selection.
    order: Vec<f64>,
    /// Per data point, its last query (`Surface::closest_hinted`): the runs that share a
    /// scratch match the same points, from nearby poses once they converge.
    hints: Vec<Hint>,
}

impl Scratch {
    /// Matches every point at `t`; returns the residual below which the best `keep` share lie.
    fn match_all(
        &mut self,
        surface: &Surface,
        data: &[Point3<f64>],
        t: &Isometry3<f64>,
        opts: &IcpOptions,
        keep: f64,
    ) -> f64 {
        self.matches.clear();
        self.order.clear();
        self.hints.resize(data.len(), Hint::default());
        for (d, h) in data.iter().zip(&mut self.hints) {
            let p = t * d;
            let c = surface.closest_hinted(&p, opts.matching, h);
            let r = residual(opts.metric, &p, &c);
            self.matches.push((p, c.point, c.normal, r));
            self.order.push(r);
        }
        quantile(&mut self.order, keep)
    }
}

/// The value below which the smallest `keep` share of `values` lie (reorders `values`).
fn quantile(values: &mut [f64], keep: f64) -> f64 {
    if values.is_empty() {
        return 0.0;
    }
    let k = ((keep.clamp(0.0, 1.0) * values.len() as f64).ceil() as usize).clamp(1, values.len());
    let (_, v, _) = values.select_nth_unstable_by(k - 1, |a, b| a.total_cmp(b));
    *v
}

/// RMS of the smallest `keep` share of the residuals at `t` (the robust score of a pose: the
/// outliers, and the points a wrong pose leaves far from the model, do not count), metres.
pub fn trimmed_rms(
    surface: &Surface,
    data: &[Point3<f64>],
    t: &Isometry3<f64>,
    opts: &IcpOptions,
    keep: f64,
    scratch: &mut Scratch,
) -> f64 {
    let threshold = scratch.match_all(surface, data, t, opts, keep);
    trimmed_sum(&scratch.matches, threshold)
}

fn trimmed_sum(matches: &[Match], threshold: f64) -> f64 {
    let (sum, n) = matches
        .iter()
        .filter(|m| m.3 <= threshold)
        .fold((0.0, 0usize), |(s, n), m| (s + m.3 * m.3, n + 1));
    if n == 0 { 0.0 } else { (sum / n as f64).sqrt() }
}

/// Trimmed ICP (Chetverikov et al. 2002): each step uses only the best `keep` share of the
/// matches, so outliers and the wrong matches of a far start do not pull it. Its `rms` is the
/// trimmed RMS it minimises. Allocation-free once `scratch` has grown to the data's size.
pub fn icp_trimmed(
    surface: &Surface,
    data: &[Point3<f64>],
    init: &Isometry3<f64>,
    opts: &IcpOptions,
    keep: f64,
    scratch: &mut Scratch,
) -> IcpOutcome {
    icp_trimmed_until(surface, data, init, opts, keep, scratch, |_| false)
}

/// [`icp_trimmed`], stopped at the first pose `arrived` accepts (where the run is known to
/// end: the schedule's quick runs stop once they reach the best's own minimum).
pub fn icp_trimmed_until(
    surface: &Surface,
    data: &[Point3<f64>],
    init: &Isometry3<f64>,
    opts: &IcpOptions,
    keep: f64,
    scratch: &mut Scratch,
    arrived: impl Fn(&Isometry3<f64>) -> bool,
) -> IcpOutcome {
    run(
        init,
        opts,
        |t| trimmed_iteration(surface, data, t, opts, keep, scratch),
        arrived,
    )
}

/// One trimmed iteration at `t`: every point matched, the step from the best `keep` share.
fn trimmed_iteration(
    surface: &Surface,
    data: &[Point3<f64>],
    t: &Isometry3<f64>,
    opts: &IcpOptions,
    keep: f64,
    scratch: &mut Scratch,
) -> Iteration {
    let threshold = scratch.match_all(surface, data, t, opts, keep);
    let kept = scratch.matches.iter().filter(|m| m.3 <= threshold);
    match opts.metric {
        Metric::PointToPoint => {
            let mut acc =
                RigidFitAccumulator::new(scratch.matches.first().map_or(Point3::origin(), |m| m.0));
            for m in kept {
                acc.add(&m.0, &m.1);
            }
            Iteration {
                rms: trimmed_sum(&scratch.matches, threshold),
                step: acc.solve(),
                predicted_change: f64::INFINITY,
            }
        }
        Metric::PointToPlane => {
            let mut centre = Vector3::zeros();
            let mut n = 0usize;
            for m in kept.clone() {
                centre += m.0.coords;
                n += 1;
            }
            let centre = Point3::from(centre / n.max(1) as f64);
            let mut jtj = Matrix6::<f64>::zeros();
            let mut jtr = Vector6::<f64>::zeros();
            let mut sum = 0.0;
            for m in kept {
                let r = (m.0 - m.1).dot(&m.2);
                let a = (m.0 - centre).cross(&m.2);
                let j = Vector6::new(a.x, a.y, a.z, m.2.x, m.2.y, m.2.z);
                jtj += j * j.transpose();
                jtr += j * r;
                sum += r * r;
            }
            Iteration::of_plane_step(
                trimmed_sum(&scratch.matches, threshold),
                sum,
                plane_step(&jtj, &jtr, &centre),
            )
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::io::Model;

    /// A closed, bumpy, star-shaped test surface (about 60 mm across), as a mesh.
    fn blob() -> Model {
        let (nu, nv) = (90usize, 45usize);
        let mut points = Vec::new();
        let r = |u: f64, v: f64| {
            0.03 * (1.0 + 0.15 * (3.0 * u).cos() * v.sin() + 0.1 * (2.0 * v).cos())
        };
        points.push(Point3::new(0.0, 0.0, r(0.0, 0.0)));
        for j in 1..nv {
            let v = std::f64::consts::PI * j as f64 / nv as f64;
            for i in 0..nu {
                let u = std::f64::consts::TAU * i as f64 / nu as f64;
                let rr = r(u, v);
                points.push(Point3::new(
                    rr * v.sin() * u.cos(),
                    rr * v.sin() * u.sin(),
                    rr * v.cos() * 0.8,
                ));
            }
        }
        points.push(Point3::new(0.0, 0.0, -r(0.0, std::f64::consts::PI) * 0.8));
        let ring = |j: usize, i: usize| (1 + (j - 1) * nu + i % nu) as u32;
        let mut tris = Vec::new();
        for i in 0..nu {
            tris.push([0, ring(1, i), ring(1, i + 1)]);
        }
        for j in 1..nv - 1 {
            for i in 0..nu {
                tris.push([ring(j, i), ring(j + 1, i), ring(j + 1, i + 1)]);
                tris.push([ring(j, i), ring(j + 1, i + 1), ring(j, i + 1)]);
            }
        }
        let last = points.len() as u32 - 1;
        for i in 0..nu {
            tris.push([ring(nv - 1, i), last, ring(nv - 1, i + 1)]);
        }
        Model {
            points,
            triangles: Some(tris),
            ..Model::default()
        }
    }

    fn truth() -> Isometry3<f64> {
        Isometry3::new(Vector3::new(0.3, -0.1, 0.05), Vector3::new(0.2, 0.1, -0.15))
    }

    /// Every `step`th vertex of `model`, moved into a "robot" frame by the inverse of the truth.
    fn vertex_data(model: &Model, step: usize) -> Vec<Point3<f64>> {
        model
            .points
            .iter()
            .step_by(step)
            .map(|p| truth().inverse() * p)
            .collect()
    }

    /// The centroid of every `step`th triangle of `model` (on the mesh, not at a vertex),
    /// lifted off it along the face normal by `lift(k)` for the `k`th, in the "robot" frame.
    fn centroid_data(model: &Model, step: usize, lift: impl Fn(usize) -> f64) -> Vec<Point3<f64>> {
        let tris = model.triangles.as_ref().unwrap();
        tris.iter()
            .step_by(step)
            .enumerate()
            .map(|(k, t)| {
                let [a, b, c] = t.map(|i| model.points[i as usize].coords);
                let centre = (a + b + c) / 3.0;
                let h = lift(k);
                let p = if h == 0.0 {
                    centre
                } else {
                    centre + (b - a).cross(&(c - a)).normalize() * h
                };
                truth().inverse() * Point3::from(p)
            })
            .collect()
    }

    #[test]
    fn point_to_point_recovers_vertex_data_exactly() {
        let model = blob();
        let surface = Surface::new(&model).unwrap();
        let data = vertex_data(&model, 13);
        let perturb = Isometry3::new(
            Vector3::new(0.004, 0.002, -0.003),
            Vector3::new(0.05, -0.04, 0.06),
        );
        let init = perturb * truth();
        let opts = IcpOptions {
            metric: Metric::PointToPoint,
            ..IcpOptions::default()
        };
        let out = icp(&surface, &data, &init, &opts);
        let (ang, tr) = crate::geometry::transform_difference(
            &out.model_from_data,
            &truth(),
            &Point3::origin(),
        );
        assert!(out.converged);
        assert!(
            ang < 1e-9 && tr < 1e-9,
            "{ang} {tr} after {}",
            out.iterations
        );
    }

    #[test]
    fn point_to_plane_recovers_data_on_the_triangles() {
        let model = blob();
        let surface = Surface::new(&model).unwrap();
        let data = centroid_data(&model, 29, |_| 0.0);
        let perturb = Isometry3::new(
            Vector3::new(0.003, -0.002, 0.002),
            Vector3::new(-0.04, 0.03, 0.05),
        );
        let opts = IcpOptions {
            metric: Metric::PointToPlane,
            matching: Matching::Triangles,
            ..IcpOptions::default()
        };
        let out = icp(&surface, &data, &(perturb * truth()), &opts);
        let (ang, tr) = crate::geometry::transform_difference(
            &out.model_from_data,
            &truth(),
            &Point3::origin(),
        );
        assert!(
            ang < 1e-8 && tr < 1e-8,
            "{ang} {tr} after {}",
            out.iterations
        );
        assert!(out.rms < 1e-8);
        // Hints only save searches: none, too few (the points beyond query plainly) or the
        // run's own, the outcome is the same.
        let init = perturb * truth();
        assert_eq!(icp_hinted(&surface, &data, &init, &opts, &mut []), out);
        let mut hints = vec![Hint::default(); data.len()];
        assert_eq!(icp_hinted(&surface, &data, &init, &opts, &mut hints), out);
        assert_eq!(icp_hinted(&surface, &data, &init, &opts, &mut hints), out);
    }

    #[test]
    fn budget_stops_the_loop() {
        let model = blob();
        let surface = Surface::new(&model).unwrap();
        let data: Vec<_> = model.points.iter().step_by(17).copied().collect();
        let init = Isometry3::new(Vector3::new(0.01, 0.0, 0.0), Vector3::new(0.2, 0.0, 0.0));
        let opts = IcpOptions {
            max_iterations: 2,
            ..IcpOptions::default()
        };
        let out = icp(&surface, &data, &init, &opts);
        assert_eq!(out.iterations, 2);
        assert!(!out.converged);
    }

    #[test]
    fn a_trimmed_run_stops_where_it_arrives_and_not_before() {
        let model = blob();
        let surface = Surface::new(&model).unwrap();
        let data = vertex_data(&model, 11);
        let init = Isometry3::new(
            Vector3::new(0.003, -0.002, 0.002),
            Vector3::new(0.1, -0.08, 0.06),
        ) * truth();
        let opts = IcpOptions {
            relative_tolerance: 1e-9,
            ..IcpOptions::default()
        };
        let mut scratch = Scratch::default();
        let full = icp_trimmed(&surface, &data, &init, &opts, 0.8, &mut scratch);
        let (angle, _) = crate::geometry::transform_difference(
            &full.model_from_data,
            &truth(),
            &Point3::origin(),
        );
        assert!(
            angle < 1e-6 && full.iterations > 3,
            "{angle} {}",
            full.iterations
        );
        // Arrival within 0.5° of the truth: fewer iterations, and a pose that did arrive.
        let near = |t: &Isometry3<f64>| {
            crate::geometry::transform_difference(t, &truth(), &Point3::origin()).0
                < 0.5f64.to_radians()
        };
        let early = icp_trimmed_until(&surface, &data, &init, &opts, 0.8, &mut scratch, near);
        assert!(
            early.iterations < full.iterations,
            "{} {}",
            early.iterations,
            full.iterations
        );
        assert!(near(&early.model_from_data));
        assert!(!near(&init));
        // A predicate nothing meets is the plain run.
        let never = icp_trimmed_until(&surface, &data, &init, &opts, 0.8, &mut scratch, |_| false);
        assert_eq!(never, full);
    }

    #[test]
    fn the_predicted_change_is_what_the_next_iteration_measures() {
        let model = blob();
        let surface = Surface::new(&model).unwrap();
        // Triangle centroids lifted off the mesh by a deterministic ±50 µm pattern: a minimum
        // whose RMS is not zero.
        let data = centroid_data(&model, 7, |k| if k % 2 == 0 { 5e-5 } else { -5e-5 });
        let centroid = crate::geometry::centroid(&data);
        let measure = |t: &Isometry3<f64>| {
            let mut closest = |_: usize, p: &Point3<f64>| surface.closest(p, Matching::Triangles);
            point_to_plane_step(&data, t, &(t * centroid), &mut closest)
        };
        // From 0.05° and 20 µm off: the step's own prediction against the next measurement
        // (measured: 0.0407566 predicted, 0.0407569 measured; then 1.29277e-10 and 1.29279e-10).
        let mut t = Isometry3::new(
            Vector3::new(2e-5, -1e-5, 1e-5),
            Vector3::new(4e-4, -6e-4, 5e-4),
        ) * truth();
        for _ in 0..2 {
            let it = measure(&t);
            let next = it.step.unwrap() * t;
            let measured = (it.rms - measure(&next).rms) / it.rms;
            assert!(it.predicted_change > 0.0);
            assert!(
                (it.predicted_change - measured).abs() <= 0.05 * it.predicted_change + 1e-9,
                "predicted {} measured {measured}",
                it.predicted_change
            );
            t = next;
        }
        // And at the minimum the prediction stops the run before the confirming iteration.
        let it = measure(&t);
        assert!(it.predicted_change < 1e-6, "{}", it.predicted_change);
        assert!(it.converged(f64::INFINITY, 1e-6));
    }
}
