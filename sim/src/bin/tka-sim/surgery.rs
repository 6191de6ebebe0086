//! `tka-sim surgery`: the simulated TKA end to end (the README's main command). With no
//! arguments it runs the bundled case: the synthetic femur and tibia at a true pose in front
//! of the arm, 4 landmarks and 200 digitized points per bone, `tka-register` as its own process
//! per bone publishing over iceoryx2, the controller milling the five femoral and the tibial
//! planes on the simulated arm, and the cuts measured. Writes OUT/report.json (and images, STL)
//! and exits non-zero when a plane misses the 1 mm / 1° goal.

use std::path::PathBuf;

use sim::run::HardwareParams;
use sim::run::surgery::{GOAL_DEG, GOAL_MM, ModelFile, SurgeryOptions, run_surgery, within_goal};

/// Options of `tka-sim surgery`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Resection plans, cut in this order.
    #[arg(long, default_values = ["data/plans/femur.toml", "data/plans/tibia.toml"])]
    plan: Vec<PathBuf>,
    /// Output folder (report.json, images, meshes, the digitized cases, logs).
    #[arg(long, default_value = "out")]
    out: PathBuf,
    /// Seed of everything random (true pose, digitizer, restarts, sensor noise).
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Digitized points per bone.
    #[arg(long, default_value_t = 200)]
    points: usize,
    /// Digitizer noise: 95% of 3D errors below this, mm [default: the world file's, 0.30].
    #[arg(long)]
    noise_mm: Option<f64>,
    /// Share of outlier points (cartilage, soft tissue).
    #[arg(long, default_value_t = 0.1)]
    outliers: f64,
    /// Landmark picking error, RMS, mm.
    #[arg(long, default_value_t = 2.0)]
    landmark_error_mm: f64,
    /// Largest offset of the true pose from the plan's default placement, mm.
    #[arg(long, default_value_t = 5.0)]
    pose_offset_mm: f64,
    /// Largest rotation of the true pose from the plan's default placement, degrees.
    #[arg(long, default_value_t = 3.0)]
    pose_rotation_deg: f64,
    /// Voxel edge of the simulated bones, mm (at most 0.5; coarser only for quick runs).
    #[arg(long, default_value_t = 0.5)]
    voxel_mm: f64,
    /// Control rate, Hz.
    #[arg(long, default_value_t = 1000.0)]
    rate: f64,
    /// Register to the CT contour points (`slices`, the paper's model) or the surface mesh.
    #[arg(long, value_enum, default_value = "surface")]
    model: Model,
    /// The tka-register executable [default: next to this one].
    #[arg(long)]
    register: Option<PathBuf>,
    /// Skip the images and meshes.
    #[arg(long)]
    no_images: bool,
    /// Log every Nth control cycle to OUT/telemetry.jsonl (0: no log).
    #[arg(long, default_value_t = 1000)]
    log_every: u32,
    /// No progress lines.
    #[arg(long)]
    quiet: bool,
    /// The error sources.
    #[command(flatten)]
    world: crate::world::WorldArgs,
    #[command(flatten)]
    pattern: crate::world::PatternArgs,
    /// A bone-motion script (docs/bone-motion.md, e.g. data/bone-motion/slips.toml): the
    /// bones slip and creep as it says, a bone-motion monitor watches them, and each stop is
    /// recovered from (re-digitizing, `tka-register reregister`, accept, resume).
    #[arg(long, value_name = "SCRIPT")]
    bone_motion: Option<PathBuf>,
}

/// The registration model.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Model {
    /// data/bones/BONE.ply: contour points on 1 mm slices.
    Slices,
    /// data/bones/BONE.stl: the surface's triangles.
    Surface,
}

/// The sibling executable `name` of the running one, or `name` on the PATH.
pub fn sibling_exe(name: &str) -> PathBuf {
    std::env::current_exe()
        .ok()
        .and_then(|p| p.parent().map(|d| d.join(name)))
        .filter(|p| p.exists())
        .unwrap_or_else(|| PathBuf::from(name))
}

/// The controller's own report of the run (`tka-controller report`, next to this executable)
/// into OUT/controller, which report.html links; a warning, not a failure, when it cannot run.
fn controller_report(out: &std::path::Path, report: &sim::run::surgery::SurgeryReport) {
    let log = out.join("telemetry.jsonl");
    if !log.is_file() {
        return;
    }
    let dir = out.join("controller");
    let stats = dir.join("stats.json");
    let written = std::fs::create_dir_all(&dir).is_ok()
        && serde_json::to_string_pretty(&report.controller)
            .ok()
            .is_some_and(|t| registration::io::write_atomic(&stats, t.as_bytes()).is_ok());
    let mut cmd = std::process::Command::new(sibling_exe("tka-controller"));
    cmd.arg("report")
        .arg("--log")
        .arg(&log)
        .arg("--out")
        .arg(&dir);
    if written {
        cmd.arg("--stats").arg(&stats);
    }
    match cmd.output() {
        Ok(o) if o.status.success() => {}
        Ok(o) => eprintln!(
            "surgery: tka-controller report failed: {}",
            String::from_utf8_lossy(&o.stderr).trim()
        ),
        Err(e) => eprintln!("surgery: tka-controller report did not run: {e}"),
    }
}

pub fn run(a: &Args) -> Result<(), sim::Error> {
    let world = a.world.load()?;
    let mut hardware = HardwareParams::default();
    hardware.bone.voxel_m = a.voxel_mm * 1e-3;
    if let Some(script) = &a.bone_motion {
        hardware.bone_motion = Some(sim::cutting::MotionScript::load(script)?);
        hardware.monitor.enabled = true;
    }
    let opts = SurgeryOptions {
        plans: a.plan.clone(),
        seed: a.seed,
        points: a.points,
        noise_mm: a.noise_mm.unwrap_or(world.digitizer.noise_95_mm),
        outliers: a.outliers,
        landmark_error_mm: a.landmark_error_mm,
        pose_offset_mm: a.pose_offset_mm,
        pose_rotation_deg: a.pose_rotation_deg,
        rate_hz: a.rate,
        hardware,
        model: match a.model {
            Model::Slices => ModelFile::Slices,
            Model::Surface => ModelFile::Surface,
        },
        register_exe: a
            .register
            .clone()
            .unwrap_or_else(|| sibling_exe("tka-register")),
        out: a.out.clone(),
        outputs: !a.no_images,
        progress: !a.quiet,
        log_every: a.log_every,
        world,
        pattern: a.pattern.for_world(&world),
    };
    if !a.quiet {
        let on = opts.world.on_names();
        eprintln!(
            "surgery: world {}: {}",
            a.world.world.display(),
            if on.is_empty() {
                "exact (every error source off)".to_string()
            } else {
                on.join(", ")
            }
        );
    }
    let report = run_surgery(&opts)?;
    let path = a.out.join("report.json");
    let text = serde_json::to_string_pretty(&report)
        .map_err(|e| sim::Error::Setup(format!("report.json: {e}")))?;
    registration::io::write_atomic(&path, (text + "\n").as_bytes())
        .map_err(|e| sim::Error::Setup(format!("{}: {e}", path.display())))?;
    controller_report(&a.out, &report);
    let html = sim::run::surgery_html::write_surgery_html(&a.out, &report)?;

    println!(
        "\nRegistration (error transformation, paper section 4.1; translation at the fiducials' centroid)"
    );
    println!(
        "{:<7} {:>9} {:>8} {:>8} {:>8} {:>9} {:>9} {:>9} {:>7}",
        "bone",
        "angle_deg",
        "θx_deg",
        "θy_deg",
        "θz_deg",
        "trans_mm",
        "TRE_mm",
        "pred_mm",
        "rms_mm"
    );
    for r in &report.registration {
        println!(
            "{:<7} {:>9.3} {:>8.3} {:>8.3} {:>8.3} {:>9.3} {:>9.3} {:>9} {:>7.3}",
            r.bone,
            r.angle_deg,
            r.helical_deg[0],
            r.helical_deg[1],
            r.helical_deg[2],
            r.translation_mm,
            r.actual_tre_mm,
            r.predicted_tre_mm.map_or("-".into(), |v| format!("{v:.3}")),
            r.rms_mm
        );
    }
    println!("\nCuts (against the plan, on the true bone)");
    println!(
        "{:<7} {:<18} {:>8} {:>8} {:>8} {:>8} {:>7} {:>7}  goal",
        "bone", "plane", "pos_mm", "ori_deg", "flat_mm", "over_mm", "uncut", "time_s"
    );
    let f = |v: Option<f64>| v.map_or("-".to_string(), |x| format!("{x:.3}"));
    for p in &report.planes {
        let e = &p.eval;
        println!(
            "{:<7} {:<18} {:>8} {:>8} {:>8} {:>8.3} {:>7} {:>7.0}  {}",
            e.bone,
            e.name,
            f(e.position_error_mm),
            f(e.orientation_error_deg),
            f(e.flatness_mm),
            e.max_overcut_mm,
            f(e.uncut_fraction),
            p.time_s,
            if within_goal(e) { "ok" } else { "MISSED" }
        );
    }
    let c = &report.controller;
    println!(
        "\n{:.0} s simulated in {:.1} s ({} control cycles, compute p99 {:.1} µs, {} allocations after start); controller ended {}{}",
        report.simulated_s,
        report.wall_s,
        c.cycles,
        c.compute_us.p99,
        c.allocations_after_start,
        c.final_mode.name(),
        c.stop_reason
            .map(|r| format!(" (stop: {r})"))
            .unwrap_or_default()
    );
    if !c.pauses.is_empty() {
        let p: Vec<String> = c
            .pauses
            .iter()
            .map(|(why, n)| format!("{why} ×{n}"))
            .collect();
        println!("the job paused: {}", p.join(", "));
    }
    println!("report: {}", path.display());
    println!("report: {}", html.display());
    if !report.passed {
        // The last line still names the page (README: the quick start ends with it).
        return Err(sim::Error::Setup(format!(
            "a plane missed the {GOAL_MM} mm / {GOAL_DEG}° goal, or the job did not finish: \
             see {}",
            html.display()
        )));
    }
    Ok(())
}
