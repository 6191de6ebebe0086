//! The registration's share of the error budget, in seconds instead of minutes: per seed and
//! bone, the surgery's digitizing (the world's noise, outliers and cartilage layer) and CT model
//! error, `tka-register`'s protocol in-process, its verdict, and each plane's orientation and
//! position error as the registration alone leaves them (no arm, no machining: those add
//! 0.02 mm and, with the arm's error, 0.1–0.3 mm; docs/accuracy.md, "The error budget").
//!
//! It answers "how good can any registration of these points be in this world": the options
//! change what is digitized (`--points`, `--whole-bone`, `--pattern`), the model
//! (`--reduced-model`, the CT error's `--ct-*`) and the fit (`--envelope`, `--gls`).
//!
//! ```text
//! cargo run --profile ci -p sim --example world_registration -- --runs 50 --sources all
//! ```
//! Run from the repository root (it reads `data/plans/` and `data/bones/`).

use std::path::Path;

use clap::{Parser, ValueEnum};
use nalgebra::{DMatrix, DVector, Isometry3, Point3, Translation3, UnitQuaternion, Vector3};
use registration::diagnostics::ModelError;
use registration::envelope::Envelope;
use registration::protocol::{Init, Options, register};
use registration::surface::Matching;
use registration::verdict::{Criteria, judge};
use sim::bone::mesh::TriMesh;
use sim::bone::{Anatomy, Bone, BoneRegions, BoneShape, Side};
use sim::digitizer::cartilage::CartilageLayer;
use sim::digitizer::{DigitizedCase, Digitizer, DigitizerConfig, Pattern};
use sim::realism::CtModelError;

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
enum Fit {
    /// The protocol's envelope stage as shipped.
    Default,
    /// No envelope stage: least squares after the outlier pass (the paper).
    Off,
    /// The envelope stage taken whatever the surface's σ (its σ gate removed).
    Ungated,
}

#[derive(Debug, Parser)]
struct Args {
    /// Seeds 1..=RUNS per bone.
    #[arg(long, default_value_t = 20)]
    runs: u64,
    /// `all`, `none`, or a comma list of `ct_model`, `cartilage`.
    #[arg(long, default_value = "all")]
    sources: String,
    /// Points digitized per bone.
    #[arg(long, default_value_t = 200)]
    points: usize,
    /// Digitize the whole bone (every region, posterior and shaft too), without outliers: what
    /// no surgery can do, the floor the model's error leaves.
    #[arg(long)]
    whole_bone: bool,
    /// The digitizing pattern (`off-cartilage`: no point on the articular surfaces, as
    /// `tka-sim budget` digitizes; `accessible`: there too).
    #[arg(long, value_enum, default_value = "off-cartilage")]
    pattern: Pattern,
    /// Register to the model cut down to the accessible regions (the paper's reduced model).
    #[arg(long)]
    reduced_model: bool,
    /// The envelope stage.
    #[arg(long, value_enum, default_value = "default")]
    envelope: Fit,
    /// After the protocol, a generalised least-squares step under the declared model error
    /// (its correlation taken into account: `min rᵀ (σ_w² I + K)⁻¹ r`).
    #[arg(long)]
    gls: bool,
    /// The CT model error's RMS, mm (the world file: 0.4).
    #[arg(long, default_value_t = 0.4)]
    ct_rms_mm: f64,
    /// Its correlation length, mm (10).
    #[arg(long, default_value_t = 10.0)]
    ct_correlation_mm: f64,
    /// The slice spacing of its staircase, mm (1; 0: none).
    #[arg(long, default_value_t = 1.0)]
    ct_slice_mm: f64,
    /// Print a line per registration.
    #[arg(long)]
    verbose: bool,
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let a = Args::parse();
    let on = |s: &str| a.sources == "all" || a.sources.split(',').any(|x| x == s);
    let ct = CtModelError {
        enabled: on("ct_model"),
        rms_mm: a.ct_rms_mm,
        correlation_mm: a.ct_correlation_mm,
        slice_mm: a.ct_slice_mm,
    };
    let tmp = std::env::temp_dir().join(format!("world_registration_{}", std::process::id()));
    std::fs::create_dir_all(&tmp)?;
    let (mut within, mut planes, mut valid) = (0usize, 0usize, 0usize);
    println!(
        "bone   angle° mean  p95   max   | planes ≤1 mm/1° (valid only) | valid   | TRE actual/predicted: median, share ≤ 2×"
    );
    for bone in [Bone::Femur, Bone::Tibia] {
        let plan = controller::plan::Plan::load(format!("data/plans/{}.toml", bone.name()))?;
        let centres = controller::app::plane_centres_ct(&plan);
        let shape = Anatomy::with_size(bone, 75e-3, 80e-3, Side::Right);
        let digitizer = Digitizer::new(&shape);
        let robot_from_ct = plan.default_robot_from_ct;
        let (mut angles, mut bone_within, mut bone_valid) = (Vec::new(), 0, 0);
        let mut ratios = Vec::new();
        let mut helical: Vec<nalgebra::Vector3<f64>> = Vec::new();
        for seed in 1..=a.runs {
            let case = digitize(&a, &digitizer, &robot_from_ct, bone, seed, on("cartilage"))?;
            let mut mesh = sim::realism::ct::read_stl_m(Path::new(&format!(
                "data/bones/{}.stl",
                bone.name()
            )))?;
            if ct.enabled {
                sim::realism::ct::perturb_bone_model(&mut mesh, &shape, &ct, seed);
            }
            if a.reduced_model {
                mesh = keep_regions(&mesh, &shape, bone.accessible_regions());
            }
            let stl = tmp.join(format!("{}.stl", bone.name()));
            sim::bone::io::write_stl(&stl, &mesh)?;
            let surface = registration::Surface::new(&registration::read_model(&stl)?)?;
            let init = Init::Landmarks {
                model: case.landmarks.iter().map(|l| l.model_ct_m).collect(),
                data: case.landmarks.iter().map(|l| l.data_robot_m).collect(),
            };
            let model_error = ct.enabled.then(|| {
                let (rms_mm, correlation_mm) = ct.declared_mm();
                ModelError {
                    rms: rms_mm * 1e-3,
                    correlation: correlation_mm * 1e-3,
                }
            });
            let opts = Options {
                seed,
                model_error,
                envelope: match a.envelope {
                    Fit::Default => Some(Envelope::default()),
                    Fit::Off => None,
                    Fit::Ungated => Some(Envelope {
                        max_sigma: f64::INFINITY,
                        ..Envelope::default()
                    }),
                },
                ..Options::default()
            };
            let mut reg = register(&surface, &case.points_robot_m, &init, &opts)?;
            let verdict = judge(&reg, None, &Criteria::default());
            if a.gls {
                let me = model_error.unwrap_or(ModelError {
                    rms: 0.0,
                    correlation: 10e-3,
                });
                let kept: Vec<Point3<f64>> = (0..case.points_robot_m.len())
                    .filter(|i| !reg.outliers.contains(i) && !reg.lifted.contains(i))
                    .map(|i| case.points_robot_m[i])
                    .collect();
                let white = DigitizerConfig::default().sigma_m();
                reg.model_from_data = gls(&surface, &kept, reg.model_from_data, &me, white);
            }
            // The registration's robot_from_ct against the truth, in the CT frame.
            let err = robot_from_ct.inverse() * reg.model_from_data.inverse();
            let mut run_within = 0;
            for (p, centre) in plan.planes.iter().zip(&centres) {
                let n = p.normal.into_inner();
                let deg = (err.rotation * n).angle(&n).to_degrees();
                let mm = ((err * centre) - centre).dot(&n).abs() * 1e3;
                run_within += usize::from(verdict.valid && deg <= 1.0 && mm <= 1.0);
            }
            let angle = err.rotation.angle().to_degrees();
            // The TRE at the plane centres: actual (against the truth) and as the registration
            // predicted it (its covariance with the declared model error), as the surgery's.
            let actual_tre = centres
                .iter()
                .map(|c| ((err * c) - c).norm())
                .fold(0.0, f64::max);
            let predicted_tre = reg.diagnostics.max_predicted_tre(&centres);
            ratios.push(actual_tre / predicted_tre);
            if a.verbose {
                println!(
                    "{} seed {seed}: {angle:.3}°, {}/{} planes, valid {}{}",
                    bone.name(),
                    run_within,
                    plan.planes.len(),
                    verdict.valid,
                    verdict
                        .reasons
                        .iter()
                        .map(|r| format!("\n    {r}"))
                        .collect::<String>()
                );
            }
            angles.push(angle);
            helical.push(err.rotation.scaled_axis().map(f64::to_degrees));
            bone_within += run_within;
            bone_valid += usize::from(verdict.valid);
        }
        angles.sort_by(f64::total_cmp);
        ratios.sort_by(f64::total_cmp);
        let n = angles.len();
        let bone_planes = plan.planes.len() * n;
        let twice = ratios.iter().filter(|r| **r <= 2.0).count();
        println!(
            "{:6} {:6.3}  {:6.3} {:6.3} | {:4}/{:<4} {:5.1}%              | {:3}/{:<3} | {:5.2} {:5.1}%",
            bone.name(),
            angles.iter().sum::<f64>() / n as f64,
            angles[((0.95 * n as f64).ceil() as usize).clamp(1, n) - 1],
            angles[n - 1],
            bone_within,
            bone_planes,
            100.0 * bone_within as f64 / bone_planes as f64,
            bone_valid,
            n,
            ratios[n / 2],
            100.0 * twice as f64 / n as f64
        );
        let rms = |axis: usize| {
            registration::stats::rms(&helical.iter().map(|h| h[axis]).collect::<Vec<_>>())
        };
        println!(
            "{:6} the angle's components, RMS ° about x (flexion), y (varus–valgus), z (rotation): {:.3} {:.3} {:.3}",
            "",
            rms(0),
            rms(1),
            rms(2)
        );
        within += bone_within;
        planes += bone_planes;
        valid += bone_valid;
    }
    println!(
        "all    planes within 1 mm / 1°: {within}/{planes} = {:.1}%; valid registrations {valid}/{}",
        100.0 * within as f64 / planes as f64,
        2 * a.runs
    );
    let _ = std::fs::remove_dir_all(&tmp);
    Ok(())
}

/// The surgery's digitizing of `bone` for `seed`, as the options change it.
fn digitize(
    a: &Args,
    digitizer: &Digitizer<&Anatomy>,
    robot_from_ct: &Isometry3<f64>,
    bone: Bone,
    seed: u64,
    cartilage: bool,
) -> Result<DigitizedCase, sim::bone::BoneError> {
    let cfg = DigitizerConfig {
        points: a.points,
        seed: seed.wrapping_mul(31),
        cartilage_layer: cartilage.then(CartilageLayer::default),
        pattern: a.pattern,
        ..DigitizerConfig::default()
    };
    if a.whole_bone {
        let regions = bone.region_codes().iter().copied().filter(|&r| r != 0);
        return digitizer.digitize(
            robot_from_ct,
            &DigitizerConfig {
                regions: regions.collect(),
                outlier_fraction: 0.0,
                ..cfg
            },
        );
    }
    digitizer.digitize(robot_from_ct, &cfg)
}

/// The mesh's triangles whose centre lies in one of `regions`, its vertices renumbered.
fn keep_regions(mesh: &TriMesh, shape: &Anatomy, regions: &[u8]) -> TriMesh {
    let mut index = vec![u32::MAX; mesh.vertices.len()];
    let mut vertices = Vec::new();
    let triangles = mesh
        .triangles
        .iter()
        .filter(|t| regions.contains(&shape.region(&mesh.centroid(t))))
        .map(|t| {
            t.map(|v| {
                let slot = &mut index[v as usize];
                if *slot == u32::MAX {
                    *slot = vertices.len() as u32;
                    vertices.push(mesh.vertices[v as usize]);
                }
                *slot
            })
        })
        .collect();
    TriMesh {
        vertices,
        triangles,
    }
}

/// Generalised least squares under the model's correlated error from `t`: Gauss–Newton on
/// the point-to-plane residuals `r`, minimising `rᵀ (σ_w² I + K)⁻¹ r` with
/// `K_ij = σ_m² exp(−|c_i − c_j|² / 2ℓ²)` over the matched model points `c`.
fn gls(
    surface: &registration::Surface,
    pts: &[Point3<f64>],
    mut t: Isometry3<f64>,
    me: &ModelError,
    white: f64,
) -> Isometry3<f64> {
    let n = pts.len();
    for _ in 0..8 {
        let q: Vec<Point3<f64>> = pts.iter().map(|p| t * p).collect();
        let centre = Point3::from(q.iter().map(|p| p.coords).sum::<Vector3<f64>>() / n as f64);
        let cl: Vec<_> = q
            .iter()
            .map(|p| surface.closest(p, Matching::Triangles))
            .collect();
        let mut j = DMatrix::<f64>::zeros(n, 6);
        let mut r = DVector::<f64>::zeros(n);
        for i in 0..n {
            let nr = cl[i].normal;
            let arm = (q[i] - centre).cross(&nr);
            for k in 0..3 {
                j[(i, k)] = arm[k];
                j[(i, 3 + k)] = nr[k];
            }
            r[i] = (q[i] - cl[i].point).dot(&nr);
        }
        let two_l2 = 2.0 * me.correlation * me.correlation;
        let k = DMatrix::from_fn(n, n, |a, b| {
            let d2 = (cl[a].point - cl[b].point).norm_squared();
            me.rms * me.rms * (-d2 / two_l2).exp() + if a == b { white * white } else { 0.0 }
        });
        let Some(chol) = k.cholesky() else {
            return t;
        };
        let h = j.transpose() * chol.solve(&j);
        let g = j.transpose() * chol.solve(&r);
        let Some(x) = h.lu().solve(&(-g)) else {
            return t;
        };
        let c = Translation3::from(centre.coords);
        let rot = UnitQuaternion::from_scaled_axis(Vector3::new(x[0], x[1], x[2]));
        let about = c * Isometry3::from_parts(Translation3::identity(), rot) * c.inverse();
        t = Translation3::new(x[3], x[4], x[5]) * about * t;
        if x.norm() < 1e-9 {
            break;
        }
    }
    t
}
