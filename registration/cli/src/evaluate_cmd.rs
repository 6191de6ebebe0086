//! `tka-register evaluate`: the paper's error transformation of a result against the truth.

use crate::args::EvaluateArgs;
use registration::Error;
use registration::evaluate::{error_transform, target_errors, truth_from_fiducials};
use registration::geometry::centroid;
use registration::io::read_points;
use registration::report::{read_result, read_transform};
use serde::Serialize;

#[derive(Debug, Serialize)]
struct Evaluation {
    /// Angle of the error rotation, degrees.
    angle_deg: f64,
    /// Helical vector components θx, θy, θz in the model frame, degrees.
    helical_deg: [f64; 3],
    /// Translation error at the reference point, mm (model frame).
    translation_mm: [f64; 3],
    /// Its length, mm.
    position_error_mm: f64,
    /// Where the translation is evaluated (model frame, mm) and what it is.
    reference_mm: [f64; 3],
    reference: String,
    /// TRE at each --targets point, mm.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    tre_mm: Vec<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    tre_max_mm: Option<f64>,
}

/// Runs the subcommand.
pub fn run(a: &EvaluateArgs) -> Result<(), Error> {
    let result = read_result(&a.result)?;
    let targets = a.targets.as_deref().map(read_points).transpose()?;
    let (truth, reference, label) = match (&a.truth, &a.model_fiducials, &a.data_fiducials) {
        (Some(t), _, _) => {
            let truth = read_transform(t, "model_from_data")?;
            if let Some(tg) = &targets {
                (truth, centroid(tg), "centroid of the targets".to_string())
            } else if let Some(c) = result.data_centroid {
                (
                    truth,
                    c,
                    "centroid of the registered data (result's data_centroid_mm)".to_string(),
                )
            } else {
                return Err(Error::Usage(
                    "the result has no data_centroid_mm: give --targets to set the reference point"
                        .into(),
                ));
            }
        }
        (None, Some(mf), Some(df)) => {
            let (truth, c) = truth_from_fiducials(&read_points(mf)?, &read_points(df)?)?;
            (truth, c, "centroid of the fiducials".to_string())
        }
        _ => {
            return Err(Error::Usage(
                "give --truth, or --model-fiducials and --data-fiducials".into(),
            ));
        }
    };
    let e = error_transform(&result.model_from_data, &truth, &reference);
    let tre = targets
        .as_ref()
        .map(|t| target_errors(&result.model_from_data, &truth, t))
        .unwrap_or_default();
    let ev = Evaluation {
        angle_deg: e.angle.to_degrees(),
        helical_deg: e.helical.map(f64::to_degrees).into(),
        translation_mm: (e.translation * 1000.0).into(),
        position_error_mm: e.position_error() * 1000.0,
        reference_mm: (reference.coords * 1000.0).into(),
        reference: label,
        tre_max_mm: (!tre.is_empty()).then(|| tre.iter().copied().fold(0.0, f64::max) * 1000.0),
        tre_mm: tre.iter().map(|v| v * 1000.0).collect(),
    };
    println!(
        "tka-register evaluate: orientation error {:.3}° (θx {:.3}°, θy {:.3}°, θz {:.3}°), position error {:.3} mm (Tx {:.3}, Ty {:.3}, Tz {:.3}) at the {}",
        ev.angle_deg,
        ev.helical_deg[0],
        ev.helical_deg[1],
        ev.helical_deg[2],
        ev.position_error_mm,
        ev.translation_mm[0],
        ev.translation_mm[1],
        ev.translation_mm[2],
        ev.reference
    );
    if let Some(m) = ev.tre_max_mm {
        println!("  TRE at {} targets: max {m:.3} mm", ev.tre_mm.len());
    }
    if let Some(out) = &a.out {
        let text = serde_json::to_string_pretty(&ev).map_err(|e| Error::Json {
            path: out.clone(),
            source: e,
        })?;
        registration::io::write_atomic(out, (text + "\n").as_bytes()).map_err(|e| Error::Io {
            path: out.clone(),
            source: e,
        })?;
    }
    Ok(())
}
