//! `tka-register experiment`: the paper's validation protocol (Tables 1–5) on a synthetic bone or
//! on a model file with region labels, and the plain-ICP vs full-protocol success rates.
//!
//! As in the paper, data sets are registered with the true transform, perturbed by
//! rototranslations of random direction and fixed magnitude (about the data centroid), and
//! registered again; errors are the paper's: the angle of the error transformation and the
//! position error at the fiducials' centroid, as mean ± sd, before (b.o.e.) and after (a.o.e.)
//! outlier elimination.
//!
//! - Table 1, the femur's error components: the error vector's components in the model frame
//!   (x mediolateral, y anteroposterior, z proximodistal) before and after outlier
//!   elimination, 144 points from the 4°/2 mm the paper's preregistration left.
//! - Table 2, femur multiple test: one data set over the accessible regions (no posterior
//!   compartment, 144 points as in the paper), 20 perturbations each of 5°/5 mm, 10°/10 mm,
//!   15°/15 mm.
//! - Table 3, tibia test 1: 50/100/200 points over area A, A+B (75/25%), A+B+C (60/25/15%),
//!   10 data sets each, perturbed by 10°/10 mm.
//! - Table 4, tibia test 2: 200 points over A, A+B, A+B+C, 10 perturbations each of 5°/5 mm,
//!   10°/10 mm, 15°/15 mm.
//! - Table 5, the porcine experiment: the full model against the reduced one (the accessible
//!   regions only), femur 223 points from 15°/4 mm, tibia 111 from 10°/4 mm.
//! - Success: plain ICP (no restarts, no outlier pass) vs the full protocol, share of starts
//!   within 1° and 1 mm.

use crate::digitizer::{self, DigitizerOptions, Regions, digitize_mesh, gaussian};
use crate::synthetic::{self, SyntheticBone};
use nalgebra::{Isometry3, Point3, Vector3};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use registration::Error;
use registration::evaluate::{ErrorTransform, error_transform};
use registration::geometry::centroid;
use registration::io::Model;
use registration::protocol::{Init, Options, Registration, register};
use registration::stats::{mean_sd, rms};
use registration::surface::Surface;
use registration::wire::Bone;
use std::fmt::Write;

/// A bone to experiment on: the model to register to, the triangles data are sampled on,
/// and the point the position error is measured at.
#[derive(Debug, Clone)]
pub struct Specimen {
    /// Which bone.
    pub bone: Bone,
    /// What the registration matches to (a point lattice unless triangles are asked for).
    pub model: Model,
    /// The surface data are sampled on (mesh with regions), when there is one.
    pub mesh: Option<(Model, Vec<u8>)>,
    /// Reference point of the position error (model frame).
    pub reference: Point3<f64>,
    /// The fiducials (model frame): what the paper's reference transform is fitted to
    /// ([`Settings::reference`]).
    pub fiducials: Vec<Point3<f64>>,
    /// Where the specimen came from.
    pub label: String,
}

impl Specimen {
    /// The synthetic bone: the model is its point lattice (the paper's model), the data are
    /// sampled on its mesh, the reference is its five fiducials' centroid.
    pub fn synthetic(bone: Bone, with_triangles: bool) -> Specimen {
        let SyntheticBone {
            model,
            triangle_regions,
            fiducials,
            ..
        } = synthetic::bone(bone);
        let mut lattice = model.clone();
        if !with_triangles {
            lattice.triangles = None;
            lattice.normals = None;
        }
        Specimen {
            bone,
            model: lattice,
            mesh: Some((model, triangle_regions)),
            reference: centroid(&fiducials),
            fiducials: fiducials.to_vec(),
            label: format!("synthetic {} (generated)", bone.name()),
        }
    }

    /// A model file with a `region` per vertex (the simulator's bones). Data are sampled on its
    /// triangles when it has them (a triangle takes the region most of its corners have), else
    /// around its vertices; the reference is the centroid of the accessible vertices.
    pub fn from_model(
        bone: Bone,
        model: Model,
        label: &str,
        with_triangles: bool,
    ) -> Result<Specimen, Error> {
        let regions = model.regions.clone().ok_or_else(|| {
            Error::Usage(format!(
                "{label}: the model has no vertex property 'region'; experiment needs the region labels"
            ))
        })?;
        let accessible: Vec<Point3<f64>> = model
            .points
            .iter()
            .zip(&regions)
            .filter(|(_, r)| (1..=3).contains(*r))
            .map(|(p, _)| *p)
            .collect();
        if accessible.is_empty() {
            return Err(Error::Usage(format!(
                "{label}: no vertex has region 1, 2 or 3"
            )));
        }
        let mesh = model
            .triangles
            .as_ref()
            .map(|tris| (model.clone(), triangle_regions(tris, &regions)));
        let mut lattice = model.clone();
        if !with_triangles {
            lattice.triangles = None;
        }
        Ok(Specimen {
            bone,
            model: lattice,
            mesh,
            reference: centroid(&accessible),
            fiducials: registration::restarts::spread_subset(&accessible, FIDUCIALS),
            label: label.to_string(),
        })
    }

    /// The same specimen, its data digitized on `truth` instead of on the model: the true
    /// bone, of which the model is the CT-derived image (with its error). `truth` is a mesh with
    /// a `region` per vertex, in the model's frame.
    pub fn with_truth_surface(self, truth: Model, label: &str) -> Result<Specimen, Error> {
        let (Some(tris), Some(regions)) = (&truth.triangles, &truth.regions) else {
            return Err(Error::Usage(format!(
                "{label}: the truth surface must be a mesh with a vertex property 'region'"
            )));
        };
        let tri_regions = triangle_regions(tris, regions);
        Ok(Specimen {
            mesh: Some((truth, tri_regions)),
            label: format!("{} (digitized on {label})", self.label),
            ..self
        })
    }
}

/// Fiducials of a model file's specimen: the paper implanted four or five pins; here five
/// points spread over the accessible surface.
const FIDUCIALS: usize = 5;

/// A triangle's region: the one most of its corners have.
fn triangle_regions(tris: &[[u32; 3]], regions: &[u8]) -> Vec<u8> {
    tris.iter()
        .map(|t| {
            let r = t.map(|i| regions.get(i as usize).copied().unwrap_or(0));
            if r[0] == r[1] || r[0] == r[2] {
                r[0]
            } else {
                r[1]
            }
        })
        .collect()
}

/// The paper's reference transformation (section 5): the fiducials located in the CT with
/// sub-pixel accuracy and touched with the digitizer, fitted — "within 0.5° and 0.25 mm".
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Reference {
    /// σ per axis of a fiducial's position in the CT, metres (the paper: 0.1–0.2 mm).
    pub ct_sigma: f64,
    /// σ per axis of the digitizer touching it, metres.
    pub digitizer_sigma: f64,
}

/// Settings shared by the tables.
#[derive(Debug, Clone, PartialEq)]
pub struct Settings {
    /// The registration protocol.
    pub options: Options,
    /// Digitizer noise, σ per axis (m).
    pub noise_sigma: f64,
    /// Share of gross outliers.
    pub outlier_fraction: f64,
    /// Their distance off the surface (m).
    pub outlier_offset: (f64, f64),
    /// Trials per cell (0 = the paper's counts: 20 for Table 2, 10 for Tables 3–4).
    pub trials: usize,
    /// Seed of everything random.
    pub seed: u64,
    /// Score against the paper's fiducial reference instead of the truth (`None`: the truth).
    pub reference: Option<Reference>,
}

/// mean ± sd of the errors of one cell, before and after outlier elimination.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Cell {
    /// Orientation error before outlier elimination, degrees: mean, sd.
    pub angle_before: (f64, f64),
    /// After.
    pub angle_after: (f64, f64),
    /// Position error before, mm.
    pub position_before: (f64, f64),
    /// After.
    pub position_after: (f64, f64),
    /// Share of trials within 1° and 1 mm after the whole protocol.
    pub success: f64,
    /// Median protocol time, ms.
    pub median_ms: f64,
}

fn truth() -> Isometry3<f64> {
    // robot_from_ct of the experiments: the bone 0.6 m in front of the robot, turned.
    Isometry3::new(Vector3::new(0.6, -0.1, 0.3), Vector3::new(0.1, 0.2, -0.3))
}

/// Samples a data set (model frame): the digitizer on the mesh, or around the vertices of a
/// model without triangles.
fn sample(
    spec: &Specimen,
    count: usize,
    regions: &[(u8, f64)],
    s: &Settings,
    rng: &mut ChaCha8Rng,
) -> Result<Vec<Point3<f64>>, Error> {
    let opts = DigitizerOptions {
        count,
        regions: Regions::Shares(regions.to_vec()),
        noise_sigma: s.noise_sigma,
        outlier_fraction: s.outlier_fraction,
        outlier_offset: s.outlier_offset,
    };
    match &spec.mesh {
        Some((mesh, tri_regions)) => digitize_mesh(mesh, tri_regions, &opts, rng)
            .map(|d| d.points)
            .map_err(|e| Error::Usage(format!("{}: {e}", spec.label))),
        None => Ok(sample_near_vertices(&spec.model, regions, &opts, rng)),
    }
}

/// Without a mesh (a point cloud has no area to sample by): a random vertex of the region,
/// moved within half the vertex spacing along its tangent plane (so data do not sit on
/// vertices), then the digitizer's noise, and outliers with probability `outlier_fraction`.
fn sample_near_vertices(
    model: &Model,
    shares: &[(u8, f64)],
    opts: &DigitizerOptions,
    rng: &mut ChaCha8Rng,
) -> Vec<Point3<f64>> {
    let Ok(surface) = Surface::new(model) else {
        return Vec::new();
    };
    let regions = model.regions.clone().unwrap_or_default();
    let sigma = opts.noise_sigma.max(0.0);
    let mut out = Vec::new();
    for (region, share) in shares {
        let idx: Vec<usize> = (0..model.points.len())
            .filter(|&i| regions.get(i) == Some(region))
            .collect();
        if idx.is_empty() {
            continue;
        }
        let n = (share * opts.count as f64).round() as usize;
        for _ in 0..n {
            let i = idx[rng.random_range(0..idx.len())];
            let nrm = surface.normals()[i];
            let a = nrm
                .cross(&Vector3::x())
                .try_normalize(1e-6)
                .unwrap_or_else(|| nrm.cross(&Vector3::y()).normalize());
            let b = nrm.cross(&a);
            let (r, phi) = (
                0.5 * surface.spacing() * rng.random::<f64>().sqrt(),
                rng.random::<f64>() * std::f64::consts::TAU,
            );
            let mut p = model.points[i] + (a * phi.cos() + b * phi.sin()) * r;
            p += gaussian(rng, sigma);
            if rng.random::<f64>() < opts.outlier_fraction {
                let (lo, hi) = opts.outlier_offset;
                p += nrm * (lo + (hi - lo) * rng.random::<f64>());
            }
            out.push(p);
        }
    }
    out
}

/// One registered data set: the error transformations before and after outlier elimination
/// (their components in the model frame are Table 1's), and the protocol time.
struct Trial {
    before: ErrorTransform,
    after: ErrorTransform,
    ms: f64,
}

/// Registers one perturbed data set.
fn trial(
    surface: &Surface,
    spec: &Specimen,
    data_model: &[Point3<f64>],
    angle: f64,
    dist: f64,
    s: &Settings,
    rng: &mut ChaCha8Rng,
) -> Result<Trial, Error> {
    let truth = truth();
    let data: Vec<Point3<f64>> = data_model.iter().map(|p| truth * p).collect();
    let pert = synthetic::perturbation(rng, &centroid(data_model), angle, dist);
    let start = pert * truth.inverse();
    // What the errors are measured against: the truth, or the fiducials' fit.
    let model_from_data = match &s.reference {
        None => truth.inverse(),
        Some(r) => {
            let ct: Vec<Point3<f64>> = spec
                .fiducials
                .iter()
                .map(|f| f + gaussian(rng, r.ct_sigma))
                .collect();
            let touched: Vec<Point3<f64>> = spec
                .fiducials
                .iter()
                .map(|f| truth * f + gaussian(rng, r.digitizer_sigma))
                .collect();
            registration::landmarks::preregister(&ct, &touched)?.model_from_data
        }
    };
    let mut opts = s.options.clone();
    opts.seed = rng.random();
    let r: Registration = register(surface, &data, &Init::Transform(start), &opts)?;
    let before = error_transform(
        &r.model_from_data_before_outliers,
        &model_from_data,
        &spec.reference,
    );
    let after = error_transform(&r.model_from_data, &model_from_data, &spec.reference);
    Ok(Trial {
        before,
        after,
        ms: r.timing.total * 1000.0,
    })
}

fn cell(results: &[Trial]) -> Cell {
    let deg = |e: &ErrorTransform| e.angle.to_degrees();
    let mm = |e: &ErrorTransform| e.position_error() * 1000.0;
    let col = |f: &dyn Fn(&Trial) -> f64| results.iter().map(f).collect::<Vec<_>>();
    let mut times = col(&|r| r.ms);
    times.sort_by(f64::total_cmp);
    Cell {
        angle_before: mean_sd(&col(&|r| deg(&r.before))),
        position_before: mean_sd(&col(&|r| mm(&r.before))),
        angle_after: mean_sd(&col(&|r| deg(&r.after))),
        position_after: mean_sd(&col(&|r| mm(&r.after))),
        success: results
            .iter()
            .filter(|r| deg(&r.after) < 1.0 && mm(&r.after) < 1.0)
            .count() as f64
            / results.len().max(1) as f64,
        median_ms: times.get(times.len() / 2).copied().unwrap_or(0.0),
    }
}

/// Degrees as the paper prints them: `1°21'`.
pub fn deg_min(deg: f64) -> String {
    let total = (deg * 60.0).round() as i64;
    format!("{}°{:02}'", total / 60, total % 60)
}

fn ms(v: (f64, f64)) -> String {
    format!("{} ± {}", deg_min(v.0), deg_min(v.1))
}

fn mm(v: (f64, f64)) -> String {
    format!("{:.2} ± {:.2} mm", v.0, v.1)
}

const MAGNITUDES: [f64; 3] = [5.0, 10.0, 15.0];

fn tibia_mixes() -> [(&'static str, Vec<(u8, f64)>); 3] {
    [
        ("A", vec![(1, 1.0)]),
        ("A + B", vec![(1, 0.75), (2, 0.25)]),
        ("A + B + C", vec![(1, 0.6), (2, 0.25), (3, 0.15)]),
    ]
}

fn femur_mix() -> Vec<(u8, f64)> {
    vec![(1, 0.75), (2, 0.25)]
}

/// The paper's Table 1 (its first femur trial, one data set): the error vector's components
/// in the model frame (x mediolateral, y anteroposterior, z proximodistal), before and after
/// outlier elimination — θ the helical vector's, T the translation at the reference point.
const PAPER_TABLE1: [(&str, &str, &str); 6] = [
    ("θx", "1°17'", "1°07'"),
    ("θy", "0°07'", "0°12'"),
    ("θz", "0°22'", "0°27'"),
    ("Tx", "0.18 mm", "0.26 mm"),
    ("Ty", "1.43 mm", "1.42 mm"),
    ("Tz", "0.94 mm", "0.79 mm"),
];

/// Table 1's trials: data sets of 144 points over the femur's regions 1 + 2 (75/25%), each
/// registered from where the paper's preregistration left its data ("within approximately 4°
/// and 2 mm": a 4°/2 mm perturbation of random direction); the error transformations before
/// and after outlier elimination, one pair per data set (10 unless `trials` says).
pub fn table1_errors(
    spec: &Specimen,
    s: &Settings,
) -> Result<Vec<(ErrorTransform, ErrorTransform)>, Error> {
    let surface = Surface::new(&spec.model)?;
    let mut rng = ChaCha8Rng::seed_from_u64(s.seed ^ 0x7ab1e1);
    let trials = if s.trials == 0 { 10 } else { s.trials };
    (0..trials)
        .map(|_| {
            let data = sample(spec, 144, &femur_mix(), s, &mut rng)?;
            let t = trial(&surface, spec, &data, 4f64.to_radians(), 2e-3, s, &mut rng)?;
            Ok((t.before, t.after))
        })
        .collect()
}

/// The axis (0 = x, 1 = y, 2 = z) of `v`'s largest component in magnitude.
fn largest_axis(v: &Vector3<f64>) -> usize {
    v.abs().imax()
}

/// Table 1: the error vector's components in the model frame, before and after outlier
/// elimination, next to the paper's; and how often the largest orientation component is
/// about x and the largest position component along y, as the paper found ("the lack of data
/// in the posterior compartment"). Returns markdown.
pub fn table1(spec: &Specimen, s: &Settings) -> Result<String, Error> {
    let errors = table1_errors(spec, s)?;
    let n = errors.len();
    let mut out = format!(
        "Table 1 — femur error components ({}, 144 points over regions 1+2 from 4°/2 mm, {n} data sets; mean ± sd of the signed component, and its RMS, model frame)\n\n| error | component | paper b.o.e. | paper a.o.e. | b.o.e. | a.o.e. | a.o.e. RMS |\n|---|---|---|---|---|---|---|\n",
        spec.label
    );
    let signed_deg = |d: f64| {
        let sign = if d.to_degrees() * 60.0 <= -0.5 {
            "−"
        } else {
            ""
        };
        format!("{sign}{}", deg_min(d.to_degrees().abs()))
    };
    for (k, (name, paper_before, paper_after)) in PAPER_TABLE1.iter().enumerate() {
        let axis = k % 3;
        let pick = |e: &ErrorTransform| {
            if k < 3 {
                e.helical[axis]
            } else {
                e.translation[axis]
            }
        };
        let before: Vec<f64> = errors.iter().map(|(b, _)| pick(b)).collect();
        let after: Vec<f64> = errors.iter().map(|(_, a)| pick(a)).collect();
        let rms = rms(&after);
        let (kind, show): (&str, &dyn Fn((f64, f64)) -> String) = if k < 3 {
            ("orientation", &|(m, sd)| {
                format!("{} ± {}", signed_deg(m), deg_min(sd.to_degrees()))
            })
        } else {
            ("position", &|(m, sd)| {
                // `+ 0.0` turns a rounded −0 into 0.
                let m = (m * 1e5).round() / 1e2 + 0.0;
                format!("{m:.2} ± {:.2} mm", sd * 1e3)
            })
        };
        let rms = if k < 3 {
            deg_min(rms.to_degrees())
        } else {
            format!("{:.2} mm", rms * 1e3)
        };
        let _ = writeln!(
            out,
            "| {} | {name} | {paper_before} | {paper_after} | {} | {} | {rms} |",
            if axis == 0 { kind } else { "" },
            show(mean_sd(&before)),
            show(mean_sd(&after)),
        );
    }
    let about_x = errors
        .iter()
        .filter(|(_, a)| largest_axis(&a.helical) == 0)
        .count();
    let along_y = errors
        .iter()
        .filter(|(_, a)| largest_axis(&a.translation) == 1)
        .count();
    let _ = writeln!(
        out,
        "\nAfter outlier elimination the largest orientation component is about x in {about_x} of {n} data sets, the largest position component along y in {along_y} of {n} (the paper's one data set: both)."
    );
    Ok(out)
}

/// Table 2: femur multiple test. Returns markdown.
pub fn table2(spec: &Specimen, s: &Settings) -> Result<String, Error> {
    let surface = Surface::new(&spec.model)?;
    let mut rng = ChaCha8Rng::seed_from_u64(s.seed ^ 0x7ab1e2);
    let data = sample(spec, 144, &femur_mix(), s, &mut rng)?;
    let trials = if s.trials == 0 { 20 } else { s.trials };
    let mut out = format!(
        "Table 2 — femur multiple test ({}, {} data points over regions 1+2, {} perturbations per magnitude)\n\n| perturbation | error | before outlier elimination | after outlier elimination |\n|---|---|---|---|\n",
        spec.label,
        data.len(),
        trials
    );
    for mag in MAGNITUDES {
        let res = (0..trials)
            .map(|_| {
                trial(
                    &surface,
                    spec,
                    &data,
                    mag.to_radians(),
                    mag / 1000.0,
                    s,
                    &mut rng,
                )
            })
            .collect::<Result<Vec<_>, _>>()?;
        let c = cell(&res);
        let _ = writeln!(
            out,
            "| {mag}°/{mag} mm | orientation | {} | {} |",
            ms(c.angle_before),
            ms(c.angle_after)
        );
        let _ = writeln!(
            out,
            "| | position | {} | {} |",
            mm(c.position_before),
            mm(c.position_after)
        );
    }
    Ok(out)
}

/// Table 5: the porcine experiment (section 4.2) — femur 223 points over its accessible
/// regions from 15°/4 mm, tibia 111 points over A + B + C from 10°/4 mm — on the **full model**
/// and on the **reduced model** (the model cut down to the accessible regions 1–3,
/// [`Model::restricted_to`]). The paper: femur 2°51' / 1.43 mm on the full model, 0°23' /
/// 0.64 mm on the reduced one; tibia 6°12' / 5.62 mm (a data set it judged inadequate). Returns
/// markdown.
pub fn table5(spec: &Specimen, s: &Settings) -> Result<String, Error> {
    let (points, mix, mag_deg, paper_full, paper_reduced) = match spec.bone {
        Bone::Femur => (
            223,
            femur_mix(),
            15.0_f64,
            "2°51' / 1.43 mm",
            "0°23' / 0.64 mm",
        ),
        Bone::Tibia => (
            111,
            tibia_mixes()[2].1.clone(),
            10.0,
            "6°12' / 5.62 mm",
            "—",
        ),
    };
    let reduced = spec.model.restricted_to(&[1, 2, 3]).ok_or_else(|| {
        Error::Usage(format!(
            "{}: Table 5 needs a model with regions 1–3 (the accessible ones)",
            spec.label
        ))
    })?;
    let trials = if s.trials == 0 { 10 } else { s.trials };
    let mut out = format!(
        "Table 5 — porcine {} ({}, {points} points over the accessible regions, {mag_deg}°/4 mm starts, {trials} data sets; after the whole protocol)\n\n| model | points | paper | orientation | position | within 1°/1 mm |\n|---|---|---|---|---|---|\n",
        spec.bone.name(),
        spec.label,
    );
    for (name, model, paper) in [
        ("full", &spec.model, paper_full),
        ("reduced", &reduced, paper_reduced),
    ] {
        let surface = Surface::new(model)?;
        // The same data sets and starts for both models.
        let mut rng = ChaCha8Rng::seed_from_u64(s.seed ^ 0x7ab1e5);
        let res = (0..trials)
            .map(|_| {
                let data = sample(spec, points, &mix, s, &mut rng)?;
                trial(
                    &surface,
                    spec,
                    &data,
                    mag_deg.to_radians(),
                    4e-3,
                    s,
                    &mut rng,
                )
            })
            .collect::<Result<Vec<_>, _>>()?;
        let c = cell(&res);
        let _ = writeln!(
            out,
            "| {name} | {} | {paper} | {} | {} | {:.0}% |",
            model.points.len(),
            ms(c.angle_after),
            mm(c.position_after),
            100.0 * c.success
        );
    }
    Ok(out)
}

/// Table 3: tibia test 1. Returns markdown.
pub fn table3(spec: &Specimen, s: &Settings) -> Result<String, Error> {
    let surface = Surface::new(&spec.model)?;
    let mut rng = ChaCha8Rng::seed_from_u64(s.seed ^ 0x7ab1e3);
    let trials = if s.trials == 0 { 10 } else { s.trials };
    let mut out = format!(
        "Table 3 — tibia test 1 ({}, 10°/10 mm perturbation, {} data sets per cell)\n\n| region | error | 50 b.o.e. | 50 a.o.e. | 100 b.o.e. | 100 a.o.e. | 200 b.o.e. | 200 a.o.e. |\n|---|---|---|---|---|---|---|---|\n",
        spec.label, trials
    );
    for (name, mix) in tibia_mixes() {
        let mut cells = Vec::new();
        for n in [50, 100, 200] {
            let res = (0..trials)
                .map(|_| {
                    let data = sample(spec, n, &mix, s, &mut rng)?;
                    trial(
                        &surface,
                        spec,
                        &data,
                        10f64.to_radians(),
                        0.010,
                        s,
                        &mut rng,
                    )
                })
                .collect::<Result<Vec<_>, _>>()?;
            cells.push(cell(&res));
        }
        let _ = writeln!(
            out,
            "| {name} | orientation | {} |",
            cells
                .iter()
                .map(|c| format!("{} | {}", ms(c.angle_before), ms(c.angle_after)))
                .collect::<Vec<_>>()
                .join(" | ")
        );
        let _ = writeln!(
            out,
            "| | position | {} |",
            cells
                .iter()
                .map(|c| format!("{} | {}", mm(c.position_before), mm(c.position_after)))
                .collect::<Vec<_>>()
                .join(" | ")
        );
    }
    Ok(out)
}

/// Table 4: tibia test 2. Returns markdown.
pub fn table4(spec: &Specimen, s: &Settings) -> Result<String, Error> {
    let surface = Surface::new(&spec.model)?;
    let mut rng = ChaCha8Rng::seed_from_u64(s.seed ^ 0x7ab1e4);
    let trials = if s.trials == 0 { 10 } else { s.trials };
    let mut out = format!(
        "Table 4 — tibia test 2 ({}, 200 points, {} perturbations per cell; after the whole protocol)\n\n| region | error | 5°/5 mm | 10°/10 mm | 15°/15 mm |\n|---|---|---|---|---|\n",
        spec.label, trials
    );
    for (name, mix) in tibia_mixes() {
        let data = sample(spec, 200, &mix, s, &mut rng)?;
        let mut cells = Vec::new();
        for mag in MAGNITUDES {
            let res = (0..trials)
                .map(|_| {
                    trial(
                        &surface,
                        spec,
                        &data,
                        mag.to_radians(),
                        mag / 1000.0,
                        s,
                        &mut rng,
                    )
                })
                .collect::<Result<Vec<_>, _>>()?;
            cells.push(cell(&res));
        }
        let _ = writeln!(
            out,
            "| {name} | orientation | {} |",
            cells
                .iter()
                .map(|c| ms(c.angle_after))
                .collect::<Vec<_>>()
                .join(" | ")
        );
        let _ = writeln!(
            out,
            "| | position | {} |",
            cells
                .iter()
                .map(|c| mm(c.position_after))
                .collect::<Vec<_>>()
                .join(" | ")
        );
    }
    Ok(out)
}

/// Success rates within 1°/1 mm from 15°/15 mm starts: plain ICP vs the full protocol, on the
/// given region mixes. Returns markdown.
pub fn success(
    spec: &Specimen,
    mixes: &[(&str, Vec<(u8, f64)>)],
    s: &Settings,
) -> Result<String, Error> {
    let surface = Surface::new(&spec.model)?;
    let trials = if s.trials == 0 { 40 } else { s.trials };
    let shares = spec
        .mesh
        .as_ref()
        .map(|(m, r)| synthetic::region_shares(m, r));
    let mut out = format!(
        "Success within 1° and 1 mm — {} ({} starts at 15°/15 mm, 200 points, noise σ {:.4} mm, {:.0}% outliers {:.0}–{:.0} mm off)\n\n| regions | surface share | plain ICP | full protocol | median time plain / full |\n|---|---|---|---|---|\n",
        spec.label,
        trials,
        s.noise_sigma * 1000.0,
        s.outlier_fraction * 100.0,
        s.outlier_offset.0 * 1000.0,
        s.outlier_offset.1 * 1000.0
    );
    for (name, mix) in mixes {
        let share: f64 = shares.as_ref().map_or(f64::NAN, |sh| {
            mix.iter()
                .map(|(r, _)| sh.iter().find(|x| x.0 == *r).map_or(0.0, |x| x.1))
                .sum()
        });
        let mut cells = Vec::new();
        for opts in [
            Options {
                max_restarts: 0,
                outlier_rounds: 0,
                ..s.options.clone()
            },
            s.options.clone(),
        ] {
            let st = Settings {
                options: opts,
                ..s.clone()
            };
            // The same data and starts for both.
            let mut rng =
                ChaCha8Rng::seed_from_u64(s.seed ^ 0x5cce55u64.wrapping_add(name.len() as u64));
            let res = (0..trials)
                .map(|_| {
                    let data = sample(spec, 200, mix, &st, &mut rng)?;
                    trial(
                        &surface,
                        spec,
                        &data,
                        15f64.to_radians(),
                        0.015,
                        &st,
                        &mut rng,
                    )
                })
                .collect::<Result<Vec<_>, _>>()?;
            cells.push(cell(&res));
        }
        let share = if share.is_finite() {
            format!("{:.0}%", share * 100.0)
        } else {
            "n/a (no mesh)".to_string()
        };
        let _ = writeln!(
            out,
            "| {name} | {share} | {:.0}% | {:.0}% | {:.1} / {:.1} ms |",
            cells[0].success * 100.0,
            cells[1].success * 100.0,
            cells[0].median_ms,
            cells[1].median_ms
        );
    }
    Ok(out)
}

/// Vertex-matching bias: noise-free (and noisy) data sampled on the mesh, registered from the
/// truth perturbed by 2°/2 mm, matched to the vertices (the point lattice) or to the triangles,
/// with both metrics. Needs a mesh. Returns markdown.
pub fn bias(spec: &Specimen, s: &Settings) -> Result<String, Error> {
    let Some((mesh, _)) = &spec.mesh else {
        return Err(Error::Usage(format!(
            "{}: the bias table needs a mesh",
            spec.label
        )));
    };
    let lattice = Model {
        triangles: None,
        normals: None,
        ..mesh.clone()
    };
    let on_lattice = Surface::new(&lattice)?;
    let on_mesh = Surface::new(mesh)?;
    let trials = if s.trials == 0 { 20 } else { s.trials };
    let mix = match spec.bone {
        Bone::Femur => femur_mix(),
        Bone::Tibia => vec![(1, 0.6), (2, 0.25), (3, 0.15)],
    };
    let mut out = format!(
        "Vertex-matching bias — {} (vertex spacing {:.2} mm; 200 points over the accessible regions, {} trials per row, started at the truth or 2°/2 mm off; full protocol)\n\n| matching | metric | noise | start | orientation error | position error | RMS at the true pose |\n|---|---|---|---|---|---|---|\n",
        spec.label,
        on_lattice.spacing() * 1000.0,
        trials
    );
    use registration::icp::Metric;
    use registration::surface::Matching;
    for (label, noise, start) in [
        // (noise label, σ, start offset in ° and mm)
        ("none", 0.0, 0.0f64),
        ("none", 0.0, 2.0),
        ("0.3 mm (95%)", digitizer::sigma_from_95(0.0003), 2.0),
    ] {
        for (surface, matching) in [
            (&on_lattice, Matching::Vertices),
            (&on_mesh, Matching::Triangles),
        ] {
            for metric in [Metric::PointToPoint, Metric::PointToPlane] {
                let mut opts = s.options.clone();
                opts.icp.matching = matching;
                opts.icp.metric = metric;
                let st = Settings {
                    options: opts,
                    noise_sigma: noise,
                    outlier_fraction: 0.0,
                    ..s.clone()
                };
                let mut rng = ChaCha8Rng::seed_from_u64(s.seed ^ 0xb1a5);
                let mut rms = Vec::new();
                let res = (0..trials)
                    .map(|_| {
                        let data = sample(spec, 200, &mix, &st, &mut rng)?;
                        let r = trial(
                            surface,
                            spec,
                            &data,
                            start.to_radians(),
                            start / 1000.0,
                            &st,
                            &mut rng,
                        );
                        if r.is_ok() {
                            rms.push(
                                registration::icp::rms_at(
                                    surface,
                                    &data,
                                    &Isometry3::identity(),
                                    &st.options.icp,
                                ) * 1000.0,
                            );
                        }
                        r
                    })
                    .collect::<Result<Vec<_>, _>>()?;
                let c = cell(&res);
                let _ = writeln!(
                    out,
                    "| {} | {} | {label} | {start}°/{start} mm | {:.3}° ± {:.3}° | {:.3} ± {:.3} mm | {:.3} mm |",
                    match matching {
                        Matching::Vertices => "vertices",
                        Matching::Triangles => "triangles",
                    },
                    match metric {
                        Metric::PointToPoint => "point-to-point",
                        Metric::PointToPlane => "point-to-plane",
                    },
                    c.angle_after.0,
                    c.angle_after.1,
                    c.position_after.0,
                    c.position_after.1,
                    mean_sd(&rms).0
                );
            }
        }
    }
    Ok(out)
}

/// The region mixes of the success table for a bone.
pub fn success_mixes(bone: Bone) -> Vec<(&'static str, Vec<(u8, f64)>)> {
    match bone {
        Bone::Tibia => tibia_mixes().to_vec(),
        Bone::Femur => vec![
            ("1 + 2 (no posterior)", femur_mix()),
            ("1 only", vec![(1, 1.0)]),
        ],
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_point_cloud_with_regions_runs_the_tables() {
        // As the simulator's PLY may come: points and regions, no faces.
        let mut model = synthetic::tibia().model;
        model.triangles = None;
        model.normals = None;
        let spec = Specimen::from_model(Bone::Tibia, model, "cloud.ply", false).unwrap();
        assert!(spec.mesh.is_none());
        let settings = Settings {
            options: Options::default(),
            noise_sigma: digitizer::sigma_from_95(0.0003),
            outlier_fraction: 0.05,
            outlier_offset: (0.002, 0.006),
            trials: 1,
            seed: 3,
            reference: None,
        };
        let t = table4(&spec, &settings).unwrap();
        assert_eq!(
            t.lines().filter(|l| l.contains("orientation")).count(),
            3,
            "{t}"
        );
        assert!(
            bias(&spec, &settings).is_err(),
            "the bias table needs a mesh"
        );
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let pts = sample(&spec, 100, &[(1, 0.75), (2, 0.25)], &settings, &mut rng).unwrap();
        assert_eq!(pts.len(), 100);
    }

    #[test]
    fn deg_min_formats_like_the_paper() {
        assert_eq!(deg_min(1.35), "1°21'");
        assert_eq!(deg_min(0.0), "0°00'");
        assert_eq!(deg_min(0.999), "1°00'");
    }
}
