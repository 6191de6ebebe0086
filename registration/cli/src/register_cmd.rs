//! `tka-register register`: read the files, run the protocol, report, and optionally publish.
//! The pieces `reregister` shares with it (the model, the judging inputs, the summary, the
//! publishing) are `pub(crate)` here: one code path for both.

use crate::args::{JudgeArgs, PublishArgs, RegisterArgs, SpaceArg, bone_of};
use nalgebra::{Isometry3, Point3};
use registration::io::{read_model, read_points};
use registration::ipc::{self, Isolation, Publisher, Stop};
use registration::prepared::{Seal, is_prepared, read_prepared};
use registration::protocol::{Init, Registration, check_point_distances, register};
use registration::report::{ReportContext, ResultReport, read_init, read_transform};
use registration::surface::Surface;
use registration::wire::{Bone, ModelId, RegistrationSummary, model_identity};
use registration::{Error, itk};
use std::path::Path;
use std::time::Instant;

/// The model as given: a file to build the surface of, or a prepared model.
pub(crate) enum ModelInput {
    File(registration::io::Model),
    Prepared(Box<registration::prepared::Prepared>),
}

impl ModelInput {
    /// Reads `path`: a prepared model (with its surface and its source's identity) or a model
    /// file.
    pub(crate) fn read(path: &Path) -> Result<ModelInput, Error> {
        Ok(if is_prepared(path) {
            ModelInput::Prepared(Box::new(read_prepared(path)?))
        } else {
            ModelInput::File(read_model(path)?)
        })
    }

    /// The surface, the identity a prepared model carries (`None`: hash the file), and a
    /// prepared model's seal, for [`unchanged_since_read`].
    pub(crate) fn surface(self) -> Result<(Surface, Option<ModelId>, Option<Seal>), Error> {
        Ok(match self {
            ModelInput::Prepared(p) => {
                let seal = p.seal();
                (p.surface, Some(p.source.model_id()), Some(seal))
            }
            ModelInput::File(m) => (Surface::from_model(m)?, None, None),
        })
    }
}

/// Refuses the result when the prepared model it was computed from changed in its file while
/// in use (its arrays are the mapped file's; [`Seal`]). Returns the seconds the check took,
/// which count as the model's loading.
pub(crate) fn unchanged_since_read(seal: Option<&Seal>) -> Result<f64, Error> {
    let t = Instant::now();
    if let Some(s) = seal {
        s.check()?;
    }
    Ok(t.elapsed().as_secs_f64())
}

/// The model cut down to `regions` ([`registration::io::Model::restricted_to`]; none: as
/// read), and the line the result's warnings carry about it.
fn reduce(
    model: ModelInput,
    path: &Path,
    regions: &[u8],
) -> Result<(ModelInput, Option<String>), Error> {
    if regions.is_empty() {
        return Ok((model, None));
    }
    let ModelInput::File(m) = model else {
        return Err(Error::Usage(format!(
            "{}: --model-regions needs the model file with its region labels, not a prepared model",
            path.display()
        )));
    };
    let reduced = m.restricted_to(regions).ok_or_else(|| {
        Error::Usage(format!(
            "{}: --model-regions {:?}: {}",
            path.display(),
            regions,
            if m.regions.is_none() {
                "the model has no vertex property 'region' (a PLY from tka-sim bone or ct-model has)"
            } else {
                "no model point has one of these regions"
            }
        ))
    })?;
    let line = format!(
        "model: reduced to regions {:?} ({} of {} points)",
        regions,
        reduced.points.len(),
        m.points.len()
    );
    Ok((ModelInput::File(reduced), Some(line)))
}

/// The files of [`JudgeArgs`], read (metres).
pub(crate) struct JudgeInputs {
    pub check_points: Option<Vec<Point3<f64>>>,
    pub targets: Option<Vec<Point3<f64>>>,
    pub robot_from_data: Option<Isometry3<f64>>,
}

impl JudgeInputs {
    pub(crate) fn read(a: &JudgeArgs) -> Result<JudgeInputs, Error> {
        Ok(JudgeInputs {
            check_points: a.check_points.as_deref().map(read_points).transpose()?,
            targets: a.targets.as_deref().map(read_points).transpose()?,
            robot_from_data: a
                .robot_from_data
                .as_deref()
                .map(|p| read_transform(p, "robot_from_data"))
                .transpose()?,
        })
    }

    /// What the predicted TRE is computed over, and its label.
    pub(crate) fn targets<'a>(
        &'a self,
        a: &JudgeArgs,
        surface: &'a Surface,
    ) -> (&'a [Point3<f64>], String) {
        (
            self.targets.as_deref().unwrap_or(surface.points()),
            a.targets
                .as_ref()
                .map_or("model vertices".to_string(), |p| p.display().to_string()),
        )
    }
}

/// The bone `--publish` needs, checked before the work.
pub(crate) fn publish_bone(p: &PublishArgs, model: &Path) -> Result<Option<Bone>, Error> {
    Ok(if p.publish {
        Some(bone_of(p.bone, model)?)
    } else {
        p.bone
    })
}

/// Runs the subcommand.
pub fn run(a: &RegisterArgs) -> Result<(), Error> {
    let t_load = Instant::now();
    // Validate the publishing options before the work.
    let bone = publish_bone(&a.publishing, &a.model)?;
    // A prepared model is read with its surface (and names its source); a model file's
    // surface is built below.
    let model = ModelInput::read(&a.model)?;
    let (model, reduced) = reduce(model, &a.model, &a.model_regions)?;
    let data = read_points(&a.data)?;
    let init = match (&a.model_landmarks, &a.data_landmarks, &a.init) {
        (Some(lm), Some(ld), _) => Init::Landmarks {
            model: read_points(lm)?,
            data: read_points(ld)?,
        },
        (_, _, Some(init)) => Init::Transform(read_init(init)?),
        _ => {
            return Err(Error::Usage(
                "give --model-landmarks and --data-landmarks, or --init".into(),
            ));
        }
    };
    let inputs = JudgeInputs::read(&a.judge)?;
    let load_s = t_load.elapsed().as_secs_f64();

    let t_surface = Instant::now();
    let (surface, identity, seal) = model.surface()?;
    let surface_s = t_surface.elapsed().as_secs_f64();
    let options = a.protocol.options(surface.has_mesh(), a.seed)?;
    let criteria = a.judge.criteria()?;
    let mut reg = register(&surface, &data, &init, &options)?;

    let checks = inputs
        .check_points
        .as_ref()
        .map(|c| check_point_distances(&surface, c, &reg.model_from_data));
    let (target_points, targets_label) = inputs.targets(&a.judge, &surface);
    let verdict = registration::verdict::judge(&reg, checks.as_deref(), &criteria);
    let load_s = load_s + unchanged_since_read(seal.as_ref())?;
    reg.warnings.extend(reduced);
    reg.warnings.extend(verdict.reasons.iter().cloned());
    let valid = verdict.valid;
    let report = ResultReport::new(
        &reg,
        &ReportContext {
            model: &a.model.display().to_string(),
            data: &a.data.display().to_string(),
            model_points: surface.len(),
            normals: surface.normal_source(),
            targets: target_points,
            targets_label,
            list_targets: inputs.targets.is_some(),
            robot_from_data: inputs.robot_from_data,
            check_points: checks,
            load_s,
            surface_s,
            valid,
            options: &options,
        },
    )
    .with_verdict(&verdict);
    if let Some(out) = &a.out {
        report.write(out)?;
    }
    if let Some(path) = &a.itk {
        let space = match a.itk_space {
            SpaceArg::Lps => itk::Space::Lps,
            SpaceArg::Ras => itk::Space::Ras,
        };
        itk::write_itk(path, &reg.model_from_data, space)?;
    }
    print_summary(&a.model, &a.data, &reg, &report, surface.len());

    if a.publishing.publish {
        publish(
            &a.publishing,
            bone,
            &a.model,
            identity,
            &reg,
            &report,
            inputs.robot_from_data,
            valid,
        )?;
    }
    Ok(())
}

/// Publishes `reg` to the controller and stays up until SIGINT/SIGTERM (`--publish`).
#[allow(clippy::too_many_arguments)]
pub(crate) fn publish(
    p: &PublishArgs,
    bone: Option<Bone>,
    model: &Path,
    identity: Option<ModelId>,
    reg: &Registration,
    report: &ResultReport,
    robot_from_data: Option<Isometry3<f64>>,
    valid: bool,
) -> Result<(), Error> {
    let bone = bone.ok_or_else(|| Error::Usage("--publish needs a bone".into()))?;
    let robot_from_ct = robot_from_data.map_or(reg.model_from_data.inverse(), |rd| {
        rd * reg.model_from_data.inverse()
    });
    let summary = RegistrationSummary {
        bone,
        // What was registered: the controller refuses a registration of a model other
        // than its plan's.
        model: match identity {
            Some(id) => id,
            None => model_identity(model)?,
        },
        robot_from_ct,
        rms_m: reg.rms,
        weakest_constraint: reg.diagnostics.weakest_constraint,
        predicted_tre_m: report
            .diagnostics
            .predicted_tre_mm
            .max
            .map_or(f64::MAX, |v| v / 1000.0),
        inliers: reg.inliers as u32,
        outliers: reg.outliers.len() as u32,
        valid,
    };
    run_publisher(p, &summary)
}

/// The summary on stdout.
pub(crate) fn print_summary(
    model: &Path,
    data: &Path,
    r: &Registration,
    report: &ResultReport,
    model_points: usize,
) {
    println!(
        "tka-register: {} ({} points) <- {} ({} points), {} / {}",
        model.display(),
        model_points,
        data.display(),
        r.distances.len(),
        serde_json::to_value(report.metric)
            .ok()
            .and_then(|v| v.as_str().map(String::from))
            .unwrap_or_default(),
        serde_json::to_value(report.matching)
            .ok()
            .and_then(|v| v.as_str().map(String::from))
            .unwrap_or_default()
    );
    if let Some(l) = &report.landmarks {
        println!(
            "  landmarks: {} pairs, FRE {:.2} mm, three-dimensionality {:.2}",
            l.residuals_mm.len(),
            l.fre_mm,
            l.three_dimensionality
        );
    }
    println!(
        "  registered: RMS {:.3} mm (initial {:.2} mm), {} iterations, {} restarts, {} outliers removed, {:.1} ms",
        report.rms_mm,
        report.rms_initial_mm,
        r.iterations,
        r.restarts,
        r.outliers.len(),
        report.timing_ms.total
    );
    let d = &report.diagnostics;
    let tre = d
        .predicted_tre_mm
        .max
        .map_or("unbounded".to_string(), |v| format!("{v:.3} mm"));
    println!(
        "  weakest direction: {} (constraint {:.4}); predicted TRE max {} over {}",
        d.weakest_direction, d.weakest_constraint, tre, d.predicted_tre_mm.targets
    );
    if let Some(c) = &report.check_points {
        let worst = c.iter().map(|p| p.distance_mm).fold(0.0, f64::max);
        println!(
            "  check points: {} , farthest {:.2} mm from the model",
            c.len(),
            worst
        );
    }
    for w in &r.warnings {
        println!("  warning: {w}");
    }
    println!("  valid: {}", report.valid);
}

fn run_publisher(a: &PublishArgs, summary: &RegistrationSummary) -> Result<(), Error> {
    registration_log_level();
    let isolation = match (&a.ipc_root, &a.ipc_prefix) {
        (Some(root), Some(prefix)) => Some(Isolation {
            root: root.clone(),
            prefix: prefix.clone(),
        }),
        _ => Isolation::from_env(),
    };
    let config = ipc::config(isolation.as_ref())?;
    let mut publisher = Publisher::new(&config, &a.service, summary.bone)?;
    let msg = publisher.publish(summary)?;
    println!(
        "  published: {} sequence {} (valid {}); heartbeat {} Hz until SIGINT/SIGTERM",
        ipc::service_name(&a.service, summary.bone),
        msg.sequence,
        summary.valid,
        a.heartbeat_hz
    );
    println!(
        "  registration id {}, model sha256 {}, publisher {:016x} (pid {})",
        msg.registration_id(),
        summary.model,
        msg.publisher_id,
        msg.publisher_pid
    );
    use std::io::Write;
    let _ = std::io::stdout().flush();
    let Stop::TerminationSignal = publisher.run(a.heartbeat_hz, |_| {})?;
    println!("  stopped by SIGINT/SIGTERM");
    Ok(())
}

/// iceoryx2 logs at info by default; keep the summary readable.
fn registration_log_level() {
    iceoryx2::prelude::set_log_level(iceoryx2::prelude::LogLevel::Warn);
}
