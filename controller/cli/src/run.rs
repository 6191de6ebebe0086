//! `tka-controller run --plan P.toml [--plan Q.toml] --backend sim|serial [--clock wall|sim]
//! [--ft-port DEV --robot-port DEV [--bone-monitor-port DEV]] [--rate HZ] [--duration S] [--stats STATS.json] [--log FILE]`:
//! the firmware-style real-time loop. Registrations arrive from `tka-register --publish` over
//! iceoryx2; operator commands on stdin and over the `tka/operator` iceoryx2 service
//! (`tka-controller op CMD`). With no registration it idles in its loop, measuring.

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use clap::{Args, ValueEnum};
use controller::app::session::{
    Rigging, SessionConfig, SessionReport, run_session, run_session_with,
};
use controller::app::{AppError, NoHooks};
use controller::emulated;
use controller::hw::ForceSensor;
use controller::rt::{StepClock, WallClock};
use controller::serial::{
    AtiConfig, AtiSensor, MonitorConfig, OpenError, SerialBoneMonitor, ServoConfig, ServoLink,
};

/// The robot backend.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum Backend {
    /// The emulated rig: ideal servos and a sensor that feels the tool's weight (the full
    /// physical simulator with bone cutting is `tka-sim`).
    Sim,
    /// The serial links: the wrist F/T sensor (ATI protocol) and the joint-servo controller.
    Serial,
}

/// The loop's clock.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum ClockKind {
    /// Real time (measures the loop's timing).
    Wall,
    /// Simulated time, as fast as the loop can run.
    Sim,
}

#[derive(Debug, Args)]
pub struct RunArgs {
    /// Resection plan(s), in the order the bones are cut.
    #[arg(long, required = true)]
    plan: Vec<PathBuf>,
    /// Robot backend.
    #[arg(long, value_enum, default_value = "sim")]
    backend: Backend,
    /// Loop clock.
    #[arg(long, value_enum, default_value = "wall")]
    clock: ClockKind,
    /// Serial device of the force/torque sensor (serial backend).
    #[arg(long, value_name = "DEV")]
    ft_port: Option<PathBuf>,
    /// Serial device of the joint-servo controller (serial backend).
    #[arg(long, value_name = "DEV")]
    robot_port: Option<PathBuf>,
    /// Serial device of the bone-motion monitor (serial backend; its settings are the
    /// hardware file's `[bone_monitor]`). Without it no bone is watched.
    #[arg(long, value_name = "DEV")]
    bone_monitor_port: Option<PathBuf>,
    /// Control rate, Hz (250–2000).
    #[arg(long, default_value_t = 1000.0)]
    rate: f64,
    /// Stop after this many seconds of loop time (default: until quit).
    #[arg(long, value_name = "S")]
    duration: Option<f64>,
    /// Write the timing statistics here (JSON).
    #[arg(long, value_name = "STATS.json")]
    stats: Option<PathBuf>,
    /// Write the telemetry here (JSON lines). An existing file is refused unless
    /// `--overwrite-log`.
    #[arg(long, value_name = "FILE")]
    log: Option<PathBuf>,
    /// Replace an existing `--log` file (by default it is refused: a log is never truncated
    /// silently).
    #[arg(long)]
    overwrite_log: bool,
    /// Log every Nth cycle (every cycle whose gate decision is not pass/hold is logged).
    #[arg(long, default_value_t = 10)]
    log_every: u32,
    /// Registration service (as `tka-register --publish --service`).
    #[arg(long, default_value = wire::DEFAULT_SERVICE)]
    service: String,
    /// Operator service name.
    #[arg(long, default_value = controller::operator::DEFAULT_SERVICE)]
    operator_service: String,
    /// Do not read operator commands from stdin.
    #[arg(long)]
    no_stdin: bool,
    /// Unattended runs (simulator, tests): power the drives after start-up, hold the enabling
    /// device and start as soon as the job is Ready (each in the log). Refused with
    /// `--backend serial`, where the enabling device is a hardware input.
    #[arg(long)]
    auto_start: bool,
    /// End when the job is done.
    #[arg(long)]
    until_done: bool,
    /// End this many seconds after the arm came to rest in a protective stop or a fault.
    #[arg(long, value_name = "S")]
    exit_after_stop: Option<f64>,
    /// Do not try SCHED_FIFO and mlockall.
    #[arg(long)]
    no_realtime: bool,
    /// Pin the loop thread to this CPU (best with the CPU kept free by `isolcpus=`).
    #[arg(long, value_name = "N")]
    cpu: Option<usize>,
    /// Wall clock: how long before each deadline the loop stops sleeping and spins, µs.
    #[arg(long, value_name = "US", default_value_t = controller::rt::DEFAULT_SPIN_NS / 1000)]
    spin_us: u64,
    /// The serial links' settings: the F/T sensor's calibration (`[ft]`), the servo link
    /// (`[robot]`) and the bone-motion monitor (`[bone_monitor]`), TOML.
    #[arg(long, value_name = "FILE", default_value = "data/hardware/serial.toml")]
    hardware: PathBuf,
}

fn session_config(a: &RunArgs) -> SessionConfig {
    SessionConfig {
        read_model: registration::io::read_model_points,
        plans: a.plan.clone(),
        rate_hz: a.rate,
        registration_service: a.service.clone(),
        operator_service: Some(a.operator_service.clone()),
        stdin: !a.no_stdin,
        log: a.log.clone(),
        overwrite_log: a.overwrite_log,
        log_every: a.log_every,
        auto_start: a.auto_start,
        duration_s: a.duration,
        until_done: a.until_done,
        after_stop_s: a.exit_after_stop,
        realtime: !a.no_realtime,
        realtime_cpu: a.cpu,
        isolation: None,
        // On the serial backend the e-stop and the enabling device are the servo controller's
        // digital inputs (docs/serial.md): software may press the e-stop, nothing more.
        hardware_inputs: a.backend == Backend::Serial,
        handle_signals: true,
    }
}

fn run_emulated(
    cfg: &SessionConfig,
    clock: ClockKind,
    spin_us: u64,
) -> Result<SessionReport, AppError> {
    let make = |ctx: &controller::app::session::RigContext| {
        let (robot, ft) = emulated::rig(ctx.q0_rad, ctx.arm, ctx.config.gate.tool);
        Ok(Rigging {
            robot,
            ft,
            hooks: NoHooks,
            bone_monitor: controller::hw::NoBoneMonitor,
        })
    };
    match clock {
        ClockKind::Wall => run_session(cfg, WallClock::new(spin_us * 1000), make),
        ClockKind::Sim => run_session(cfg, StepClock::new(0), make),
    }
}

/// The serial links' configuration file: `[ft]` (an `AtiConfig`: the sensor's calibration and
/// link settings), `[robot]` (a `ServoConfig`) and `[bone_monitor]` (a `MonitorConfig`); the
/// ports come from the command line.
#[derive(Debug, serde::Deserialize)]
#[serde(deny_unknown_fields)]
struct HardwareFile {
    ft: AtiConfig,
    #[serde(default)]
    robot: Option<ServoConfig>,
    #[serde(default)]
    bone_monitor: Option<MonitorConfig>,
}

fn load_hardware(path: &Path) -> Result<HardwareFile, AppError> {
    let text = std::fs::read_to_string(path)
        .map_err(|e| AppError::Config(format!("{}: {e}", path.display())))?;
    let hw: HardwareFile =
        toml::from_str(&text).map_err(|e| AppError::Config(format!("{}: {e}", path.display())))?;
    // Checked here too, so that the message names the file ([robot] fields; the port is
    // still to come from the command line).
    if let Some(robot) = &hw.robot {
        robot
            .validate()
            .map_err(|e| AppError::Config(format!("{}: [robot] {e}", path.display())))?;
    }
    if let Some(monitor) = &hw.bone_monitor {
        monitor
            .validate()
            .map_err(|e| AppError::Config(format!("{}: [bone_monitor] {e}", path.display())))?;
    }
    Ok(hw)
}

fn run_serial(
    cfg: &SessionConfig,
    a: &RunArgs,
    clock: ClockKind,
) -> Result<SessionReport, AppError> {
    let (Some(ft_port), Some(robot_port)) = (a.ft_port.clone(), a.robot_port.clone()) else {
        return Err(AppError::Config(
            "--backend serial needs --ft-port DEV and --robot-port DEV".into(),
        ));
    };
    if clock == ClockKind::Sim {
        return Err(AppError::Config(
            "--backend serial runs on the wall clock (--clock wall)".into(),
        ));
    }
    let hw = load_hardware(&a.hardware)?;
    let mut ft_cfg = hw.ft;
    ft_cfg.port = ft_port.display().to_string();
    let mut robot_cfg = hw.robot.unwrap_or_else(|| ServoConfig::new(""));
    robot_cfg.port = robot_port.display().to_string();
    let monitor_cfg = a.bone_monitor_port.as_ref().map(|port| MonitorConfig {
        port: port.display().to_string(),
        ..hw.bone_monitor.unwrap_or_else(|| MonitorConfig::new(""))
    });
    let make = move |_ctx: &controller::app::session::RigContext| {
        let open = |e: OpenError| AppError::Config(e.to_string());
        let robot = ServoLink::open(robot_cfg).map_err(open)?;
        let mut ft = AtiSensor::open(ft_cfg).map_err(open)?;
        ft.tare()
            .map_err(|e| AppError::Config(format!("F/T sensor tare: {e}")))?;
        // `None` (no --bone-monitor-port) watches no bone, as `NoBoneMonitor` does.
        let bone_monitor = monitor_cfg
            .map(SerialBoneMonitor::open)
            .transpose()
            .map_err(open)?;
        Ok(Rigging {
            robot,
            ft,
            hooks: NoHooks,
            bone_monitor,
        })
    };
    // `run_session_with`: `run_session` is for rigs without a monitor.
    run_session_with(cfg, WallClock::new(a.spin_us * 1000), make, |_, _| ()).map(|(r, ())| r)
}

pub fn run(a: &RunArgs) -> ExitCode {
    if a.auto_start && a.backend == Backend::Serial {
        eprintln!(
            "tka-controller run: --auto-start is refused with --backend serial: the enabling \
             device and the e-stop are hardware inputs at the robot, and no software may hold \
             them for the surgeon"
        );
        return ExitCode::from(2);
    }
    if a.bone_monitor_port.is_some() && a.backend != Backend::Serial {
        eprintln!("tka-controller run: --bone-monitor-port needs --backend serial");
        return ExitCode::from(2);
    }
    let cfg = session_config(a);
    let result = match a.backend {
        Backend::Sim => run_emulated(&cfg, a.clock, a.spin_us),
        Backend::Serial => run_serial(&cfg, a, a.clock),
    };
    let report = match result {
        Ok(r) => r,
        Err(e) => {
            eprintln!("tka-controller run: {e}");
            return ExitCode::from(2);
        }
    };
    if let Some(s) = &report.shutdown {
        eprintln!(
            "tka-controller run: shutdown ({}) in {}: at rest after {}, drives off after {}{}",
            s.cause,
            s.requested_in.name(),
            s.at_rest_ms.map_or("-".into(), |v| format!("{v:.0} ms")),
            s.drives_off_ms.map_or("-".into(), |v| format!("{v:.0} ms")),
            if s.confirmed_off {
                ", confirmed by the drives"
            } else {
                ", NOT confirmed by the drives"
            }
        );
    }
    eprintln!(
        "tka-controller run: {} cycles at {} Hz, {} overruns; lateness p99.9 {:.1} µs, compute p99 {:.1} µs; {} allocations after start; ended {} in {:?}{}",
        report.cycles,
        report.rate_hz,
        report.overruns,
        report.lateness_us.p999,
        report.compute_us.p99,
        report.allocations_after_start,
        report.end,
        report.final_mode,
        report
            .stop_reason
            .map(|r| format!(" (stop: {r})"))
            .unwrap_or_default()
    );
    if let Some(path) = &a.stats {
        let text = match serde_json::to_string_pretty(&report) {
            Ok(t) => t,
            Err(e) => {
                eprintln!("tka-controller run: stats: {e}");
                return ExitCode::from(2);
            }
        };
        // Atomically: a reader (or a crash) never sees half a STATS.json.
        if let Err(e) = wire::files::write_atomic(path, (text + "\n").as_bytes()) {
            eprintln!("tka-controller run: {}: {e}", path.display());
            return ExitCode::from(2);
        }
    }
    if report.stop_reason.is_some() {
        ExitCode::from(1)
    } else {
        ExitCode::SUCCESS
    }
}
