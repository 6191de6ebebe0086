//! `tka-register reregister`: the quick re-registration after the bone moved
//! (`registration::reregister`): the previous RESULT.json's `robot_from_ct` as the start, 10–30
//! new points, the result written as `register` writes it plus a `reregistration` object, and
//! published through `register`'s own code path. Only a valid result is published.

use crate::args::ReregisterArgs;
use crate::register_cmd::{
    JudgeInputs, ModelInput, print_summary, publish, publish_bone, unchanged_since_read,
};
use nalgebra::Isometry3;
use registration::Error;
use registration::io::read_points;
use registration::protocol::check_point_distances;
use registration::report::{ReportContext, ResultReport, read_transform};
use registration::reregister::{self, MonitorHint, QuickOptions, ReregistrationReport};
use std::time::Instant;

/// Runs the subcommand; `Ok(false)`: the verdict refused the result (written, not published).
pub fn run(a: &ReregisterArgs) -> Result<bool, Error> {
    let t_load = Instant::now();
    let bone = publish_bone(&a.publishing, &a.model)?;
    for (name, v) in [
        ("max-move-mm", a.max_move_mm),
        ("max-move-deg", a.max_move_deg),
        ("monitor-tolerance-mm", a.monitor_tolerance_mm),
        ("monitor-tolerance-deg", a.monitor_tolerance_deg),
    ] {
        if !(v.is_finite() && v > 0.0) {
            return Err(Error::Usage(format!(
                "--{name} must be a positive number, got {v}"
            )));
        }
    }
    let model = ModelInput::read(&a.model)?;
    let previous_robot_from_ct = read_transform(&a.previous, "robot_from_ct")?;
    let data = read_points(&a.data)?;
    let inputs = JudgeInputs::read(&a.judge)?;
    let robot_from_data = inputs.robot_from_data.unwrap_or_else(Isometry3::identity);
    let data_from_robot = robot_from_data.inverse();
    let monitor = a
        .monitor
        .as_deref()
        .map(|p| read_transform(p, "moved_from_registered"))
        .transpose()?;
    let load_s = t_load.elapsed().as_secs_f64();

    let t_surface = Instant::now();
    let (surface, identity, seal) = model.surface()?;
    let surface_s = t_surface.elapsed().as_secs_f64();
    let mut opts = QuickOptions::new(a.protocol.options(surface.has_mesh(), a.seed)?);
    opts.max_move = a.max_move_mm / 1000.0;
    opts.max_rotation = a.max_move_deg.to_radians();
    opts.monitor = monitor.map(|robot_moved| MonitorHint {
        // Into the data frame (the tracker's, with --robot-from-data).
        moved_from_registered: data_from_robot * robot_moved * robot_from_data,
        tolerance_distance: a.monitor_tolerance_mm / 1000.0,
        tolerance_angle: a.monitor_tolerance_deg.to_radians(),
    });
    let criteria = a.judge.criteria()?;
    // model_from_data = (data_from_robot · robot_from_ct)⁻¹.
    let previous = (data_from_robot * previous_robot_from_ct).inverse();
    let (target_points, targets_label) = inputs.targets(&a.judge, &surface);
    let rr = reregister::reregister(&surface, &data, &previous, inputs.targets.as_deref(), &opts)?;
    let checks = inputs
        .check_points
        .as_ref()
        .map(|c| check_point_distances(&surface, c, &rr.registration.model_from_data));
    let verdict = reregister::judge(&rr, checks.as_deref(), &criteria, target_points, &opts);
    let load_s = load_s + unchanged_since_read(seal.as_ref())?;
    let mut reg = rr.registration.clone();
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
            options: &opts.protocol,
        },
    )
    .with_verdict(&verdict)
    .with_reregistration(ReregistrationReport::new(
        &rr,
        &a.previous.display().to_string(),
        &robot_from_data,
        &opts,
    ));
    if let Some(out) = &a.out {
        report.write(out)?;
    }
    print_summary(&a.model, &a.data, &reg, &report, surface.len());
    let targets = rr.moved.at_targets.map_or(String::new(), |t| {
        format!(", {:.2} mm at the targets", t * 1e3)
    });
    println!(
        "  re-registration from {}: the bone moved {:.2} mm / {:.2}°{targets} ({} new points)",
        a.previous.display(),
        rr.moved.at_centroid * 1e3,
        rr.moved.angle.to_degrees(),
        data.len()
    );
    if let Some(m) = &rr.monitor {
        println!(
            "  monitor: {:.2} mm / {:.2}°, the registration {:.2} mm / {:.2}° from it (agrees: {})",
            m.moved_mm, m.moved_deg, m.disagreement_mm, m.disagreement_deg, m.agrees
        );
    }
    if !valid {
        println!("  refused: not published (exit code 3)");
        return Ok(false);
    }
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
    Ok(true)
}
