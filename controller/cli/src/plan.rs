//! `tka-controller plan --plan P.toml [--registration R.json] --out passes.json [--svg DIR]`:
//! plans the milling passes of a resection plan over its bone model, places them in the robot
//! frame (the registration's `data_from_model`, or the plan's documented default placement),
//! checks them reachable and times them, and writes passes.json (a public contract: `"planes"`
//! with `"name"`, `"layers_mm"`, `"path_length_mm"`, `"estimated_s"` per plane, then the
//! segments). A plan that fails the check writes nothing and names the first failing waypoint
//! in CT millimetres.

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use clap::Args;
use controller::kinematics::Puma560;
use controller::path::{Planned, ReachOptions, plan_trajectory, svg};
use controller::plan::{Plan, read_registration};
use nalgebra::{Isometry3, Point3};
use serde::Serialize;

#[derive(Debug, Args)]
pub struct PlanArgs {
    /// The resection plan (TOML).
    #[arg(long)]
    plan: PathBuf,
    /// `tka-register`'s result (its "data_from_model" is robot_from_ct). Without it, the
    /// plan's default placement in front of the arm.
    #[arg(long)]
    registration: Option<PathBuf>,
    /// Where to write the passes (JSON).
    #[arg(long)]
    out: PathBuf,
    /// Also draw each plane's layers and raster as DIR/<plane>.svg.
    #[arg(long, value_name = "DIR")]
    svg: Option<PathBuf>,
}

#[derive(Serialize)]
struct PassesJson<'a> {
    plan: String,
    bone: &'a str,
    model: String,
    registration: Option<String>,
    robot_from_ct_mm: [[f64; 4]; 4],
    configuration: &'a str,
    start_joints_rad: [f64; 6],
    total_path_length_mm: f64,
    total_estimated_s: f64,
    planes: Vec<PlaneJson>,
    segments: Vec<SegmentJson>,
}

#[derive(Serialize)]
struct PlaneJson {
    name: String,
    layers_mm: Vec<f64>,
    path_length_mm: f64,
    estimated_s: f64,
    start_s: f64,
    bone_height_mm: f64,
    tool_axis_ct: [f64; 3],
    tool_spin_deg: f64,
    passes: usize,
    min_singularity_closeness: f64,
    min_limit_distance_deg: f64,
}

#[derive(Serialize)]
struct SegmentJson {
    kind: &'static str,
    plane: usize,
    layer: usize,
    pass: usize,
    t0_s: f64,
    duration_s: f64,
    speed_mm_s: f64,
    from_mm: [f64; 3],
    to_mm: [f64; 3],
    /// `robot_from_tool` rotation at the end, quaternion `[w, x, y, z]`.
    rotation: [f64; 4],
}

pub fn run(a: &PlanArgs) -> ExitCode {
    match plan(a) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("tka-controller plan: {e}");
            ExitCode::from(1)
        }
    }
}

fn mm(p: &Point3<f64>) -> [f64; 3] {
    [p.x * 1e3, p.y * 1e3, p.z * 1e3]
}

fn plan(a: &PlanArgs) -> Result<(), String> {
    let plan = Plan::load(&a.plan).map_err(|e| e.to_string())?;
    let robot_from_ct = match &a.registration {
        Some(r) => read_registration(r).map_err(|e| e.to_string())?,
        None => plan.default_robot_from_ct,
    };
    let bone = load_bone(&plan.model)?;
    // Timed as the controller times it (`app::plan_bone`): within the gate's joint speeds.
    let arm = Puma560::corke();
    let planned = plan_trajectory(
        &plan,
        &bone,
        &robot_from_ct,
        &arm.with_limits(controller::app::gated_limits(&arm)),
        &ReachOptions::default(),
    )
    .map_err(|e| format!("{}: {e}", a.plan.display()))?;
    let json = passes_json(&plan, a, &robot_from_ct, &planned);
    let text = serde_json::to_string(&json).map_err(|e| e.to_string())?;
    wire::files::write_atomic(&a.out, (text + "\n").as_bytes())
        .map_err(|e| format!("{}: {e}", a.out.display()))?;
    if let Some(dir) = &a.svg {
        svg::write_svgs(&plan.planes, &planned.passes, dir)
            .map_err(|e| format!("{}: {e}", dir.display()))?;
    }
    println!(
        "{:<20} {:>22} {:>10} {:>8}",
        "plane", "layers_mm", "path_m", "time_s"
    );
    for p in &json.planes {
        let layers: Vec<String> = p.layers_mm.iter().map(|l| format!("{l:.2}")).collect();
        println!(
            "{:<20} {:>22} {:>10.2} {:>8.0}",
            p.name,
            layers.join(" "),
            p.path_length_mm / 1e3,
            p.estimated_s
        );
    }
    println!(
        "{:<20} {:>22} {:>10.2} {:>8.0}   configuration {}",
        "total",
        "",
        json.total_path_length_mm / 1e3,
        json.total_estimated_s,
        json.configuration
    );
    Ok(())
}

fn passes_json<'a>(
    plan: &'a Plan,
    a: &PlanArgs,
    robot_from_ct: &Isometry3<f64>,
    planned: &'a Planned,
) -> PassesJson<'a> {
    let t = &planned.trajectory;
    let h = robot_from_ct.to_homogeneous();
    let robot_from_ct_mm = core::array::from_fn(|i| {
        core::array::from_fn(|j| {
            if j == 3 && i < 3 {
                h[(i, j)] * 1e3
            } else {
                h[(i, j)]
            }
        })
    });
    let planes = t
        .planes()
        .iter()
        .zip(&planned.passes)
        .map(|(s, pp)| {
            let p = &plan.planes[s.plane];
            PlaneJson {
                name: s.name.clone(),
                layers_mm: s.layers_m.iter().map(|l| l * 1e3).collect(),
                path_length_mm: s.path_length_m * 1e3,
                estimated_s: s.estimated_s,
                start_s: s.t_start_s,
                bone_height_mm: pp.bone_height_m * 1e3,
                tool_axis_ct: [p.tool_axis.x, p.tool_axis.y, p.tool_axis.z],
                tool_spin_deg: s.tool_spin_rad.to_degrees(),
                passes: pp.rasters.iter().map(Vec::len).sum(),
                min_singularity_closeness: s.min_singularity_closeness,
                min_limit_distance_deg: s.min_limit_distance_rad.to_degrees(),
            }
        })
        .collect();
    let segments = t
        .segments()
        .iter()
        .map(|s| SegmentJson {
            kind: s.kind.name(),
            plane: s.plane,
            layer: s.layer,
            pass: s.pass,
            t0_s: s.t0_s,
            duration_s: s.duration_s(),
            speed_mm_s: s.speed_m_s * 1e3,
            from_mm: mm(&s.from),
            to_mm: mm(&s.to),
            rotation: [s.to_rot.w, s.to_rot.i, s.to_rot.j, s.to_rot.k],
        })
        .collect();
    PassesJson {
        plan: a.plan.display().to_string(),
        bone: plan.bone.name(),
        model: plan.model.display().to_string(),
        registration: a.registration.as_ref().map(|r| r.display().to_string()),
        robot_from_ct_mm,
        configuration: t.config().label(),
        start_joints_rad: t.start_joints(),
        total_path_length_mm: t.path_length_m() * 1e3,
        total_estimated_s: t.duration_s(),
        planes,
        segments,
    }
}

/// The bone model's points, CT frame, metres (`registration::io::read_model`: PLY, STL, CSV or
/// XYZ in millimetres).
fn load_bone(path: &Path) -> Result<Vec<Point3<f64>>, String> {
    registration::io::read_model(path)
        .map(|m| m.points)
        .map_err(|e| e.to_string())
}
