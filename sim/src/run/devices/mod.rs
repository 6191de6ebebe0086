//! `tka-sim devices`: the simulated rig behind the real serial protocols, for rehearsing
//! `tka-controller run --backend serial` before a robot is wired up.
//!
//! It opens a pseudo-terminal per device — the wrist F/T sensor's ATI controller
//! ([`crate::peers::AtiPeer`]) and the joint-servo controller with protocol version 2
//! ([`crate::peers::ServoPeer`], which also carries the e-stop and enabling-device inputs) —
//! and runs the physical simulator behind them in real time ([`physics`]): the servo dynamics,
//! the burr cutting the bones placed at their plans' default poses, the sensor feeling the
//! cutting force. Line faults and the operator's hardware inputs are injected from a script
//! file or over a control socket ([`command`], [`control`]). When asked to stop (Ctrl-C,
//! SIGTERM) it measures the cuts and writes the same report.json as `tka-sim cut`.

pub mod command;
pub mod control;
pub mod physics;

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use controller::app::plan_bone;
use controller::hw::DriveState;
use controller::kinematics::Puma560;
use controller::serial::serialport::TTYPort;
use controller::serial::{AtiConfig, ServoConfig};
use nalgebra::Isometry3;
use serde::{Deserialize, Serialize};

use self::command::{DeviceCommand, ScriptLine, When};
use self::physics::{FeltWrench, PhysicalJoints, Physics, SharedPhysics};
use super::cut::PlaneLine;
use super::rig::{HardwareParams, Theatre};
use crate::error::Error;
use crate::evaluate::{EvalParams, write_bone_outputs};
use crate::peers::{AtiPeer, AtiPeerConfig, ServoPeer, ServoPeerConfig, lock};

/// Options of `tka-sim devices`.
#[derive(Debug, Clone)]
pub struct DevicesOptions {
    /// Plan files: their bones are placed at their default poses.
    pub plans: Vec<PathBuf>,
    /// Seed of the encoders' and the sensor's noise.
    pub seed: u64,
    /// The simulated hardware's settings (`data/hardware/serial.toml`'s format: the F/T
    /// calibration and baud the simulated controller uses).
    pub hardware_file: PathBuf,
    /// The simulator's own hardware model.
    pub hardware: HardwareParams,
    /// Where devices.json, control.sock, report.json, the images and meshes go.
    pub out: PathBuf,
    /// A fault script.
    pub script: Option<PathBuf>,
    /// Also write the per-plane images and the resected bones' STL.
    pub outputs: bool,
    /// Run the two device threads under `SCHED_FIFO` at this priority when allowed (a real
    /// device is hardware of its own; on a loaded machine a starved device thread looks like a
    /// line fault to the controller). `None`: ordinary scheduling.
    pub fifo_priority: Option<i32>,
}

/// devices.json: what scripts need to talk to the devices.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct DevicesInfo {
    /// The F/T sensor's port (`--ft-port`).
    pub ft_port: String,
    /// The servo controller's port (`--robot-port`).
    pub robot_port: String,
    /// The control socket (`tka-sim inject --devices devices.json …`).
    pub control: PathBuf,
    /// The process to signal (SIGINT/SIGTERM) for the report.
    pub pid: u32,
    /// The plans whose bones are on the table.
    pub plans: Vec<PathBuf>,
    /// Where report.json will be written.
    pub report: PathBuf,
}

/// The servo controller's counters at the end.
#[derive(Debug, Clone, Copy, Serialize, Deserialize)]
pub struct ServoCounters {
    /// Valid setpoints accepted.
    pub setpoints: u64,
    /// Corrupted setpoint frames dropped.
    pub rx_errors: u64,
    /// Setpoints missing (sequence gaps).
    pub lost: u64,
    /// States sent.
    pub states_sent: u64,
    /// Servo watchdog trips.
    pub watchdog_trips: u64,
    /// Hold/follow refused at the start of a session.
    pub refused: u64,
    /// Times the e-stop circuit cut drive power.
    pub estop_trips: u64,
}

/// The F/T controller's counters at the end.
#[derive(Debug, Clone, Copy, Serialize, Deserialize)]
pub struct FtCounters {
    /// Records streamed.
    pub records: u64,
    /// Bias (`SB`) commands.
    pub biases: u64,
    /// Streams started (`QS`): start-up, tares, realignments, restarts.
    pub streams_started: u64,
}

/// One command the devices carried out.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Injected {
    /// Seconds since the devices started.
    pub t_s: f64,
    /// `script:LINE` or `socket`.
    pub source: String,
    /// The command as given.
    pub command: String,
}

/// report.json of `tka-sim devices`: `planes` as in `tka-sim cut` (public contract), with the
/// devices' figures; the controller's own (cycles, mode, stop) are in its STATS.json.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct DevicesReport {
    /// Per plane, in the plans' order; `time_s` is the cutting time nearest that plane.
    pub planes: Vec<PlaneLine>,
    /// Seconds the devices ran (their clock is the wall clock).
    pub simulated_s: f64,
    /// Wall time from start to stop, s.
    pub wall_s: f64,
    /// Seconds the spindle ran while removing bone.
    pub cutting_s: f64,
    /// Bone removed, per bone, mm³.
    pub removed_mm3: Vec<(String, f64)>,
    /// Bone removed outside the allowed region, per bone, mm³ (voxel level).
    pub removed_outside_mm3: Vec<(String, f64)>,
    /// The servo controller's counters (`None` once unplugged).
    pub servo: Option<ServoCounters>,
    /// The F/T controller's counters (`None` once unplugged).
    pub ft: Option<FtCounters>,
    /// The commands carried out, in order.
    pub injected: Vec<Injected>,
}

/// The hardware settings file: the format of `data/hardware/serial.toml` (what
/// `tka-controller run --hardware` reads), of which the devices use the F/T calibration and
/// baud.
#[derive(Debug, serde::Deserialize)]
#[serde(deny_unknown_fields)]
struct HardwareFile {
    ft: AtiConfig,
    #[serde(default)]
    #[allow(dead_code)]
    robot: Option<ServoConfig>,
}

fn load_hardware(path: &Path) -> Result<AtiConfig, Error> {
    let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
    let hw: HardwareFile =
        toml::from_str(&text).map_err(|e| Error::Setup(format!("{}: {e}", path.display())))?;
    Ok(hw.ft)
}

/// The running devices, shared by the main thread, the script and the control socket.
#[derive(Debug)]
pub struct Rig {
    servo: Option<ServoPeer>,
    ati: Option<AtiPeer>,
    physics: SharedPhysics,
    started: Instant,
    injected: Vec<Injected>,
}

impl Rig {
    fn t_s(&self) -> f64 {
        self.started.elapsed().as_secs_f64()
    }

    /// Carries `cmd` out; the answer for the operator, or why it could not be.
    pub fn apply(
        &mut self,
        cmd: DeviceCommand,
        source: &str,
        text: &str,
    ) -> Result<String, String> {
        use DeviceCommand as C;
        fn servo(rig: &Rig) -> Result<&ServoPeer, &'static str> {
            rig.servo
                .as_ref()
                .ok_or("the servo controller is unplugged")
        }
        fn ati(rig: &Rig) -> Result<&AtiPeer, &'static str> {
            rig.ati.as_ref().ok_or("the F/T controller is unplugged")
        }
        let answer = match cmd {
            C::Status => return Ok(self.status_json()),
            C::ServoCrc(n) => {
                servo(self)?.corrupt_states(n);
                format!("the next {n} servo states corrupted")
            }
            C::ServoFreeze(on) => {
                servo(self)?.freeze(on);
                format!("servo measurement {}", if on { "frozen" } else { "live" })
            }
            C::ServoStall(on) => {
                servo(self)?.stall(on);
                format!("servo states {}", if on { "stopped" } else { "flowing" })
            }
            C::ServoDeaf(on) => {
                servo(self)?.deafen(on);
                format!("servo setpoints {}", if on { "ignored" } else { "read" })
            }
            C::ServoFault(code) => {
                servo(self)?.inject_fault(code);
                format!("servo hardware fault {code:?} latched")
            }
            C::ServoClearFault => {
                servo(self)?.clear_fault();
                "servo hardware fault's cause gone (a power-off setpoint clears the latch)".into()
            }
            C::ServoUnplug => {
                let s = self
                    .servo
                    .take()
                    .ok_or("the servo controller is unplugged")?;
                s.unplug();
                "servo cable pulled".into()
            }
            C::FtStall(on) => {
                ati(self)?.stall(on);
                format!("F/T stream {}", if on { "stalled" } else { "flowing" })
            }
            C::FtDrop(n) => {
                ati(self)?.drop_bytes(n);
                format!("{n} bytes of the next F/T record lost")
            }
            C::FtStray(n) => {
                ati(self)?.misalign(n);
                format!("{n} stray bytes before the next F/T record")
            }
            C::FtStatus(b) => {
                ati(self)?.set_status(b);
                format!("F/T status byte 0x{b:02x}")
            }
            C::FtUnplug => {
                let a = self.ati.take().ok_or("the F/T controller is unplugged")?;
                a.unplug();
                "F/T cable pulled".into()
            }
            C::Estop(pressed) => {
                servo(self)?.press_estop(pressed);
                format!("e-stop {}", if pressed { "pressed" } else { "released" })
            }
            C::Enable(held) => {
                servo(self)?.hold_enabling(held);
                format!("enabling device {}", if held { "held" } else { "released" })
            }
        };
        let t_s = self.t_s();
        self.injected.push(Injected {
            t_s,
            source: source.into(),
            command: text.trim().to_string(),
        });
        println!("devices: {t_s:8.3} s  {source}: {} — {answer}", text.trim());
        Ok(answer)
    }

    fn status_json(&self) -> String {
        let servo = self.servo.as_ref().map(|s| {
            let st = s.status();
            serde_json::json!({
                "drive": drive_name(st.drive), "spindle": st.spindle, "fault": format!("{:?}", st.fault),
                "estop_pressed": st.estop_pressed, "enabling_held": st.enabling_held,
                "setpoints": st.setpoints, "rx_errors": st.rx_errors, "states_sent": st.states_sent,
                "watchdog_trips": st.watchdog_trips, "running": st.running,
            })
        });
        let ft = self.ati.as_ref().map(|a| {
            let st = a.status();
            serde_json::json!({
                "streaming": st.streaming, "records": st.records, "biases": st.biases,
                "streams_started": st.streams_started, "running": st.running,
            })
        });
        let p = lock(&self.physics);
        serde_json::json!({
            "t_s": self.t_s(), "servo": servo, "ft": ft,
            "cutting_s": p.cutting_s(), "bone_force_n": p.bone_force_n(),
        })
        .to_string()
    }
}

fn drive_name(d: DriveState) -> &'static str {
    match d {
        DriveState::PowerOff => "off",
        DriveState::Hold => "hold",
        DriveState::Follow => "follow",
    }
}

/// Runs the devices until `stop` is set, then measures the cuts and writes the outputs.
/// `ready` is called once the ports are open and devices.json is written.
pub fn run_devices(
    opts: &DevicesOptions,
    stop: &AtomicBool,
    ready: impl FnOnce(&DevicesInfo),
) -> Result<(DevicesReport, Vec<PathBuf>), Error> {
    let ft_cfg = load_hardware(&opts.hardware_file)?;
    let script = match &opts.script {
        None => Vec::new(),
        Some(p) => {
            let text = std::fs::read_to_string(p).map_err(|e| Error::io(p, e))?;
            command::parse_script(&p.display().to_string(), &text).map_err(Error::Setup)?
        }
    };
    let files: Vec<&Path> = opts.plans.iter().map(PathBuf::as_path).collect();
    let theatre = Theatre::load(&files, 1000.0, opts.hardware.clone())?;
    let poses: Vec<Isometry3<f64>> = theatre
        .bones
        .iter()
        .map(|b| b.plan.plan.default_robot_from_ct)
        .collect();
    // The arm waits where the first bone's trajectory starts, as in `tka-sim cut`.
    let first = &theatre.bones[0];
    let q0 = plan_bone(&first.plan, &Puma560::corke(), &poses[0], 0)
        .map_err(|f| {
            Error::Setup(format!(
                "{}: cannot cut: {}",
                first.plan.plan.source.display(),
                f.message
            ))
        })?
        .trajectory
        .start_joints();
    let physics = Physics::new(&theatre, &poses, q0, opts.seed).into_shared();

    // The device threads inherit the scheduling of the thread that spawns them.
    let fifo = opts
        .fifo_priority
        .map(|p| controller::rt::sched::set_fifo(p).map(|()| p));
    let io = |e: std::io::Error| Error::Setup(format!("opening a pseudo-terminal: {e}"));
    let (servo, servo_host) =
        ServoPeer::spawn(ServoPeerConfig::default(), PhysicalJoints(physics.clone()))
            .map_err(io)?;
    let mut ati_cfg = AtiPeerConfig::new(
        ft_cfg.calibration.counts_per_n,
        ft_cfg.calibration.counts_per_nm,
    );
    ati_cfg.baud = ft_cfg.baud;
    let (ati, ati_host) = AtiPeer::spawn(ati_cfg, FeltWrench(physics.clone())).map_err(io)?;
    if let Some(Ok(_)) = fifo {
        normal_scheduling();
    }
    match fifo {
        Some(Ok(p)) => println!("devices: device threads under SCHED_FIFO priority {p}"),
        Some(Err(e)) => println!("devices: SCHED_FIFO refused (errno {e}): ordinary scheduling"),
        None => {}
    }
    // The host ends stay open for the whole run: a pty nobody holds reads as hung up.
    let _hosts: [TTYPort; 2] = [servo_host, ati_host];

    std::fs::create_dir_all(&opts.out).map_err(|e| Error::io(&opts.out, e))?;
    let info = DevicesInfo {
        ft_port: ati.path().to_string(),
        robot_port: servo.path().to_string(),
        control: opts.out.join("control.sock"),
        pid: std::process::id(),
        plans: opts.plans.clone(),
        report: opts.out.join("report.json"),
    };
    let rig = Arc::new(Mutex::new(Rig {
        servo: Some(servo),
        ati: Some(ati),
        physics: physics.clone(),
        started: Instant::now(),
        injected: Vec::new(),
    }));
    let control = control::serve(&info.control, Arc::clone(&rig))?;
    let json_path = opts.out.join("devices.json");
    let text = serde_json::to_string_pretty(&info)
        .map_err(|e| Error::Setup(format!("devices.json: {e}")))?;
    registration::io::write_atomic(&json_path, (text + "\n").as_bytes())
        .map_err(|e| Error::io(&json_path, e))?;
    ready(&info);

    run_script(&rig, &script, stop);
    control.stop();

    // Pull both cables (the threads end), then measure.
    let (servo, ft, injected, wall_s) = {
        let mut r = lock(&rig);
        let servo = r.servo.take().map(|s| {
            let st = s.status();
            s.unplug();
            ServoCounters {
                setpoints: st.setpoints,
                rx_errors: st.rx_errors,
                lost: st.lost,
                states_sent: st.states_sent,
                watchdog_trips: st.watchdog_trips,
                refused: st.refused,
                estop_trips: st.estop_trips,
            }
        });
        let ft = r.ati.take().map(|a| {
            let st = a.status();
            a.unplug();
            FtCounters {
                records: st.records,
                biases: st.biases,
                streams_started: st.streams_started,
            }
        });
        (servo, ft, std::mem::take(&mut r.injected), r.t_s())
    };
    let mut p = lock(&physics);
    let bones = p.evaluate();
    let times = p.plane_times_s();
    let mut planes = Vec::new();
    let mut k = 0;
    for b in &bones {
        for pl in &b.planes {
            planes.push(PlaneLine {
                eval: pl.clone(),
                time_s: times.get(k).copied().unwrap_or(0.0),
            });
            k += 1;
        }
    }
    let report = DevicesReport {
        planes,
        simulated_s: p.elapsed_s(),
        wall_s,
        cutting_s: p.cutting_s(),
        removed_mm3: bones
            .iter()
            .map(|b| (b.bone.clone(), b.removed_mm3))
            .collect(),
        removed_outside_mm3: bones
            .iter()
            .map(|b| (b.bone.clone(), b.removed_outside_mm3))
            .collect(),
        servo,
        ft,
        injected,
    };
    let path = opts.out.join("report.json");
    let text = serde_json::to_string_pretty(&report)
        .map_err(|e| Error::Setup(format!("report.json: {e}")))?;
    registration::io::write_atomic(&path, (text + "\n").as_bytes())
        .map_err(|e| Error::io(&path, e))?;
    let mut written = vec![path];
    if opts.outputs {
        for bone in p.world().bones() {
            written.extend(write_bone_outputs(bone, &EvalParams::default(), &opts.out)?);
        }
    }
    Ok((report, written))
}

/// Puts the calling thread back under ordinary time-sharing scheduling.
fn normal_scheduling() {
    let param = libc::sched_param { sched_priority: 0 };
    // SAFETY: pthread_self() is always a valid handle for the calling thread and `param` is a
    // valid sched_param that outlives the call.
    let _ = unsafe { libc::pthread_setschedparam(libc::pthread_self(), libc::SCHED_OTHER, &param) };
}

/// Runs the script's lines when they are due and prints a status line every 5 s, until
/// `stop`.
fn run_script(rig: &Mutex<Rig>, script: &[ScriptLine], stop: &AtomicBool) {
    let mut done = vec![false; script.len()];
    let mut cut_started: Option<Instant> = None;
    let mut next_status = Instant::now() + Duration::from_secs(5);
    while !stop.load(Ordering::Relaxed) {
        let now = Instant::now();
        let mut r = lock(rig);
        if cut_started.is_none() && lock(&r.physics).cutting_s() > 0.0 {
            cut_started = Some(now);
            println!("devices: {:8.3} s  the burr meets bone", r.t_s());
        }
        for (line, done) in script.iter().zip(done.iter_mut()) {
            let due = match line.when {
                When::AfterStart(t) => r.t_s() >= t,
                When::AfterCutStart(t) => {
                    cut_started.is_some_and(|c| now.duration_since(c).as_secs_f64() >= t)
                }
            };
            if due && !*done {
                *done = true;
                let source = format!("script:{}", line.line);
                if let Err(e) = r.apply(line.command, &source, &line.text) {
                    println!("devices: script line {}: {e}", line.line);
                }
            }
        }
        if now >= next_status {
            next_status += Duration::from_secs(5);
            println!("devices: {:8.3} s  {}", r.t_s(), r.status_line());
        }
        drop(r);
        std::thread::sleep(Duration::from_millis(5));
    }
}

impl Rig {
    fn status_line(&self) -> String {
        let servo = self
            .servo
            .as_ref()
            .map_or("servo unplugged".to_string(), |s| {
                let st = s.status();
                format!(
                    "servo {} spindle {} fault {:?} estop {} enabling {} setpoints {}",
                    drive_name(st.drive),
                    if st.spindle { "on" } else { "off" },
                    st.fault,
                    if st.estop_pressed { "pressed" } else { "clear" },
                    if st.enabling_held { "held" } else { "released" },
                    st.setpoints
                )
            });
        let ft = self.ati.as_ref().map_or("ft unplugged".to_string(), |a| {
            format!("ft records {}", a.status().records)
        });
        let p = lock(&self.physics);
        format!(
            "{servo}; {ft}; cutting {:.1} s, bone force {:.1} N",
            p.cutting_s(),
            p.bone_force_n()
        )
    }
}
