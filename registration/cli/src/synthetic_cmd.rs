//! `tka-register synthetic`: a generated bone and a simulated digitization, as files, so the
//! whole command line can be tried (and tested) without the simulator.
//!
//! Writes, for `--bone femur` into `--out DIR`: `femur.ply` (binary; normals, faces, regions),
//! `femur-data.csv` (robot frame), `femur-model-landmarks.csv`, `femur-data-landmarks.csv`,
//! `femur-truth.json` (`model_from_data`), `femur-model-fiducials.csv`,
//! `femur-data-fiducials.csv`, `femur-targets.csv` (CT frame).

use crate::args::SyntheticArgs;
use nalgebra::{Isometry3, Point3, Vector3};
use rand::SeedableRng;
use rand_distr::{Distribution, Normal};
use registration::Error;
use registration::io::{PlyEncoding, write_ply, write_points_csv};
use registration::report::write_init;
use registration::wire::Bone;
use tka_lab::digitizer::{DigitizerOptions, Regions, digitize_mesh, sigma_from_95};
use tka_lab::synthetic;

/// The pose of the bone in the robot frame used by the generated files (robot_from_ct).
pub fn robot_from_ct() -> Isometry3<f64> {
    Isometry3::new(
        Vector3::new(0.55, -0.05, 0.25),
        Vector3::new(0.15, -0.1, 0.4),
    )
}

/// Runs the subcommand.
pub fn run(a: &SyntheticArgs) -> Result<(), Error> {
    let bone = a.bone;
    let b = synthetic::bone(bone);
    std::fs::create_dir_all(&a.out).map_err(|e| Error::Io {
        path: a.out.clone(),
        source: e,
    })?;
    let name = bone.name();
    let file = |suffix: &str| a.out.join(format!("{name}{suffix}"));
    write_ply(&file(".ply"), &b.model, PlyEncoding::BinaryLittleEndian)?;
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(a.seed);
    let regions = match bone {
        Bone::Femur => vec![(1, 0.75), (2, 0.25)],
        Bone::Tibia => vec![(1, 0.6), (2, 0.25), (3, 0.15)],
    };
    let d = digitize_mesh(
        &b.model,
        &b.triangle_regions,
        &DigitizerOptions {
            count: a.count,
            regions: Regions::Shares(regions),
            noise_sigma: sigma_from_95(a.noise_mm / 1000.0),
            outlier_fraction: a.outliers,
            outlier_offset: (0.002, 0.006),
        },
        &mut rng,
    )
    .map_err(|e| Error::Usage(e.to_string()))?;
    let pose = robot_from_ct();
    let to_robot = |p: &Point3<f64>| pose * p;
    write_points_csv(
        &file("-data.csv"),
        &d.points.iter().map(to_robot).collect::<Vec<_>>(),
    )?;
    let pick = Normal::new(0.0, a.landmark_sigma_mm.max(0.0) / 1000.0)
        .map_err(|_| Error::Usage("--landmark-sigma-mm must be non-negative".into()))?;
    let picked: Vec<Point3<f64>> = b
        .landmarks
        .iter()
        .map(|p| {
            to_robot(
                &(p + Vector3::new(
                    pick.sample(&mut rng),
                    pick.sample(&mut rng),
                    pick.sample(&mut rng),
                )),
            )
        })
        .collect();
    write_points_csv(&file("-model-landmarks.csv"), &b.landmarks)?;
    write_points_csv(&file("-data-landmarks.csv"), &picked)?;
    write_points_csv(&file("-model-fiducials.csv"), &b.fiducials)?;
    write_points_csv(
        &file("-data-fiducials.csv"),
        &b.fiducials.iter().map(to_robot).collect::<Vec<_>>(),
    )?;
    write_points_csv(&file("-targets.csv"), &b.fiducials)?;
    write_init(&file("-truth.json"), &pose.inverse())?;
    println!(
        "tka-register synthetic: {} ({} points), {} data points ({} outliers), 4 landmarks, truth in {}",
        file(".ply").display(),
        b.model.points.len(),
        d.points.len(),
        d.outlier.iter().filter(|&&o| o).count(),
        file("-truth.json").display()
    );
    Ok(())
}
