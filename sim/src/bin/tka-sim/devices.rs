//! `tka-sim devices [--plan P.toml] [--seed N] [--world W.toml] [--script F] [--out DIR]`: the
//! simulated F/T sensor and joint-servo controller on pseudo-terminals, the physical simulator
//! behind them in real time, until Ctrl-C (or SIGTERM); then the cuts measured into
//! DIR/report.json. `tka-sim inject [--devices DIR/devices.json] COMMAND…`: a line fault or a
//! hardware input for the running devices (docs/serial.md, "Rehearsing the serial backend").

use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::Arc;
use std::sync::atomic::AtomicBool;

use sim::run::HardwareParams;
use sim::run::devices::{DevicesInfo, DevicesOptions, control, run_devices};

/// Options of `tka-sim devices`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Resection plan(s) whose bones lie on the table, at their default poses.
    #[arg(long, default_value = "data/plans/tibia.toml")]
    plan: Vec<PathBuf>,
    /// Seed of the encoders' and the sensor's noise.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// The simulated hardware's settings. For now in the format of data/hardware/serial.toml
    /// (the F/T calibration and baud the simulated controller uses); the world file of the
    /// simulator will take its place.
    #[arg(
        long,
        value_name = "W.toml",
        default_value = "data/hardware/serial.toml"
    )]
    world: PathBuf,
    /// A fault script: lines `T COMMAND` (seconds after start) or `cut+T COMMAND` (seconds
    /// after the burr first meets bone).
    #[arg(long, value_name = "FILE")]
    script: Option<PathBuf>,
    /// Output folder: devices.json, control.sock, report.json, images, meshes.
    #[arg(long, default_value = "out/devices")]
    out: PathBuf,
    /// Voxel edge of the simulated bone, mm (at most 0.5).
    #[arg(long, default_value_t = 0.5)]
    voxel_mm: f64,
    /// Skip the images and meshes (report.json only).
    #[arg(long)]
    no_images: bool,
    /// Run the device threads under ordinary scheduling (by default they ask for
    /// SCHED_FIFO priority 79, just below the controller's loop, and run without when refused).
    #[arg(long)]
    no_realtime: bool,
}

pub fn run(a: &Args) -> Result<(), sim::Error> {
    let stop = Arc::new(AtomicBool::new(false));
    for sig in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
        signal_hook::flag::register(sig, Arc::clone(&stop))
            .map_err(|e| sim::Error::Setup(format!("signal handler: {e}")))?;
    }
    let mut hardware = HardwareParams::default();
    hardware.bone.voxel_m = a.voxel_mm * 1e-3;
    let opts = DevicesOptions {
        plans: a.plan.clone(),
        seed: a.seed,
        hardware_file: a.world.clone(),
        hardware,
        out: a.out.clone(),
        script: a.script.clone(),
        outputs: !a.no_images,
        fifo_priority: (!a.no_realtime).then_some(79),
    };
    let (report, files) = run_devices(&opts, &stop, |info| {
        println!(
            "devices: F/T sensor (ATI, 115200 baud)   --ft-port {}",
            info.ft_port
        );
        println!(
            "devices: servo controller (protocol v2) --robot-port {}",
            info.robot_port
        );
        println!(
            "devices: control socket {} (tka-sim inject --devices {} COMMAND)",
            info.control.display(),
            a.out.join("devices.json").display()
        );
        println!("devices: e-stop released, enabling device released; Ctrl-C ends and measures");
    })?;
    println!(
        "{:<10} {:<18} {:>8} {:>8} {:>9} {:>9} {:>7} {:>7}",
        "bone", "plane", "pos_mm", "ori_deg", "flat_mm", "over_mm", "uncut", "cut_s"
    );
    let f = |v: Option<f64>, d: usize| v.map_or("-".to_string(), |x| format!("{x:.d$}"));
    for p in &report.planes {
        let e = &p.eval;
        println!(
            "{:<10} {:<18} {:>8} {:>8} {:>9} {:>9.3} {:>7} {:>7.1}",
            e.bone,
            e.name,
            f(e.position_error_mm, 3),
            f(e.orientation_error_deg, 3),
            f(e.flatness_mm, 3),
            e.max_overcut_mm,
            f(e.uncut_fraction, 3),
            p.time_s
        );
    }
    println!(
        "devices ran {:.1} s, cut {:.1} s; servo {}; wrote {} files to {}",
        report.wall_s,
        report.cutting_s,
        report.servo.map_or("unplugged".into(), |s| format!(
            "{} setpoints, {} bad frames, {} watchdog trips",
            s.setpoints, s.rx_errors, s.watchdog_trips
        )),
        files.len(),
        a.out.display()
    );
    Ok(())
}

/// Options of `tka-sim inject`.
#[derive(Debug, clap::Args)]
pub struct InjectArgs {
    /// devices.json of the running `tka-sim devices` (it names the control socket).
    #[arg(long, default_value = "out/devices/devices.json")]
    devices: PathBuf,
    /// The command, e.g. `servo crc 3`, `ft drop 1`, `estop press`, `enable hold`, `status`.
    #[arg(required = true, num_args = 1..)]
    command: Vec<String>,
}

/// Exit code 0 when the devices did it, 1 when they refused, 2 when nobody answered.
pub fn inject(a: &InjectArgs) -> ExitCode {
    let socket = match std::fs::read_to_string(&a.devices)
        .map_err(|e| e.to_string())
        .and_then(|t| serde_json::from_str::<DevicesInfo>(&t).map_err(|e| e.to_string()))
    {
        Ok(info) => info.control,
        Err(e) => {
            eprintln!("tka-sim inject: {}: {e}", a.devices.display());
            return ExitCode::from(2);
        }
    };
    match control::send(&socket, &a.command.join(" ")) {
        Ok(answer) => {
            println!("{answer}");
            if answer.starts_with("ok") {
                ExitCode::SUCCESS
            } else {
                ExitCode::from(1)
            }
        }
        Err(e) => {
            eprintln!("tka-sim inject: {}: {e}", socket.display());
            ExitCode::from(2)
        }
    }
}
