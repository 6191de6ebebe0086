//! `tka-register experiment`: Tables 1–5 of the paper and the success rates.

use crate::args::{ExperimentArgs, MatchingArg, TableArg, bone_of};
use registration::Error;
use registration::io::read_model;
use registration::wire::Bone;
use tka_lab::digitizer::sigma_from_95;
use tka_lab::experiment::{self, Settings, Specimen};

/// Runs the subcommand.
pub fn run(a: &ExperimentArgs) -> Result<(), Error> {
    let triangles = a.protocol.matching == MatchingArg::Triangles;
    let specimens: Vec<Specimen> = match &a.model {
        Some(path) => {
            let bone = bone_of(a.bone, path)?;
            let model = read_model(path)?;
            if triangles && model.triangles.is_none() {
                return Err(Error::Usage(format!(
                    "{}: --matching triangles needs a mesh",
                    path.display()
                )));
            }
            let spec = Specimen::from_model(bone, model, &path.display().to_string(), triangles)?;
            match &a.truth_surface {
                Some(t) => vec![spec.with_truth_surface(read_model(t)?, &t.display().to_string())?],
                None => vec![spec],
            }
        }
        None => vec![
            Specimen::synthetic(Bone::Femur, triangles),
            Specimen::synthetic(Bone::Tibia, triangles),
        ],
    };
    let mut text = String::new();
    for spec in &specimens {
        let settings = Settings {
            options: a.protocol.options(spec.model.triangles.is_some(), 0)?,
            noise_sigma: sigma_from_95(a.noise_mm / 1000.0),
            outlier_fraction: a.outliers,
            outlier_offset: (a.outlier_min_mm / 1000.0, a.outlier_max_mm / 1000.0),
            trials: a.trials,
            seed: a.seed,
            reference: (a.reference_ct_mm > 0.0).then(|| experiment::Reference {
                ct_sigma: a.reference_ct_mm / 1000.0,
                digitizer_sigma: sigma_from_95(a.noise_mm / 1000.0),
            }),
        };
        let want = |t: TableArg| a.table == t || a.table == TableArg::All;
        let mut tables = Vec::new();
        match spec.bone {
            Bone::Femur => {
                if want(TableArg::T1) {
                    tables.push(experiment::table1(spec, &settings)?);
                }
                if want(TableArg::T2) {
                    tables.push(experiment::table2(spec, &settings)?);
                }
            }
            Bone::Tibia => {
                if want(TableArg::T3) {
                    tables.push(experiment::table3(spec, &settings)?);
                }
                if want(TableArg::T4) {
                    tables.push(experiment::table4(spec, &settings)?);
                }
            }
        }
        // Table 5 needs the region labels of a model file (the generated bones' lattice has
        // them too, but the paper ran it on its porcine CT model: --model).
        if want(TableArg::T5) && a.model.is_some() {
            tables.push(experiment::table5(spec, &settings)?);
        }
        if want(TableArg::Success) {
            let s = Settings {
                outlier_fraction: a.success_outliers,
                ..settings.clone()
            };
            tables.push(experiment::success(
                spec,
                &experiment::success_mixes(spec.bone),
                &s,
            )?);
        }
        if want(TableArg::Bias) && spec.mesh.is_some() {
            tables.push(experiment::bias(spec, &settings)?);
        }
        for t in tables {
            println!("{t}");
            text.push_str(&t);
            text.push('\n');
        }
    }
    if text.is_empty() {
        return Err(Error::Usage(
            "no table applies to this bone (Tables 1–2: femur; Tables 3–4: tibia)".into(),
        ));
    }
    if let Some(out) = &a.out {
        registration::io::write_atomic(out, text.as_bytes()).map_err(|e| Error::Io {
            path: out.clone(),
            source: e,
        })?;
    }
    Ok(())
}
