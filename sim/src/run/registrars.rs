//! The registration processes of a simulated operation: one `tka-register register …
//! --publish` per bone ([`RegistrarSpec`], [`start_registrar`]), the set of them stopped with
//! SIGTERM when dropped ([`Registrars`]), and the re-registrations after a bone moved
//! ([`Reregistrars`]: `tka-register reregister --publish` in place of the bone's first
//! process). Shared by `tka-sim surgery` and the IPC fault scenarios.

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use nalgebra::Point3;
use registration::ipc::Isolation;
use registration::wire::Bone;
use rustix::process::{Pid, Signal, kill_process, set_parent_process_death_signal};

use super::recovery::ReregistrationRequest;
use crate::error::Error;

/// The surgery's point lists: `x,y,z` millimetres with four decimals (0.1 µm; the surgery's
/// figures and the golden trace were measured on points written so).
pub(crate) fn write_points_csv(path: &Path, pts: &[Point3<f64>]) -> Result<(), Error> {
    registration::io::write_points_csv_mm(path, pts, 4).map_err(|e| Error::io(path, e))
}

/// The registration processes, stopped (SIGTERM) when dropped.
pub(crate) struct Registrars(pub(crate) Vec<(Bone, Child)>);

impl Registrars {
    pub(crate) fn stop(&mut self) {
        for (_, c) in &mut self.0 {
            // A child we spawned and still own (not yet waited for, so its pid cannot have
            // been reused). One already gone is fine: it is waited for below.
            let _ = kill_process(Pid::from_child(c), Signal::TERM);
        }
        for (_, c) in &mut self.0 {
            let _ = c.wait();
        }
        self.0.clear();
    }
}

impl Registrars {
    /// Stops `bone`'s processes (SIGTERM), before another takes over its registration.
    pub(crate) fn stop_bone(&mut self, bone: Bone) {
        let (mut gone, kept): (Vec<_>, Vec<_>) = self.0.drain(..).partition(|(b, _)| *b == bone);
        self.0 = kept;
        let mut gone = Registrars(std::mem::take(&mut gone));
        gone.stop();
    }
}

/// The surgery's quick re-registrations after bone motion: per recovery a `tka-register
/// reregister … --publish` process from the bone's last result, with the points the surgeon
/// digitized (`DIR/reregistration-N.csv`), publishing over iceoryx2 as the first one did; the
/// bone's previous process is stopped first, so that one publisher speaks for the bone.
pub(crate) struct Reregistrars {
    /// Per bone, the first registrar's spec (the case folder, model, service, namespace).
    pub(crate) specs: Vec<RegistrarSpec>,
    /// Per bone, the result the next re-registration starts from.
    pub(crate) last: Vec<PathBuf>,
    /// The bones' running processes (shared with the surgery, which stops them at its end).
    pub(crate) running: Arc<Mutex<Registrars>>,
    /// Re-registrations so far (numbers their point files).
    pub(crate) count: usize,
}

impl Reregistrars {
    /// Runs the re-registration `req` asks for; the error says why it could not.
    pub(crate) fn run(&mut self, req: &ReregistrationRequest) -> Result<(), String> {
        let i = self
            .specs
            .iter()
            .position(|s| s.bone == req.bone)
            .ok_or_else(|| format!("no registrar for the {}", req.bone.name()))?;
        self.count += 1;
        let name = format!("reregistration-{}", self.count);
        let spec = self.specs[i].reregistration(&name, &self.last[i]);
        write_points_csv(&spec.dir.join(format!("{name}.csv")), &req.points_robot_m)
            .map_err(|e| e.to_string())?;
        let mut running = self
            .running
            .lock()
            .map_err(|_| "the registrars' list is poisoned".to_string())?;
        running.stop_bone(req.bone);
        let child = spec.spawn().map_err(|e| e.to_string())?;
        running.0.push((req.bone, child));
        self.last[i] = spec.result();
        Ok(())
    }
}

impl Drop for Registrars {
    fn drop(&mut self) {
        self.stop();
    }
}

/// One `tka-register register … --publish` process for one bone, as the surgery starts it.
#[derive(Debug, Clone)]
pub(crate) struct RegistrarSpec {
    /// The executable.
    pub exe: PathBuf,
    /// The bone.
    pub bone: Bone,
    /// The model file it registers to.
    pub model: PathBuf,
    /// The case folder (`data.csv`, the landmarks, `targets.csv`); its result and log go here.
    pub dir: PathBuf,
    /// The registration service.
    pub service: String,
    /// The iceoryx2 namespace.
    pub isolation: Isolation,
    /// The restarts' seed.
    pub seed: u64,
    /// Stem of its result (`NAME.json`) and log (`NAME.log`) files.
    pub name: String,
    /// `--robot-from-data FILE` (a tracker's calibration), if any.
    pub robot_from_data: Option<PathBuf>,
    /// What the registrar is told of the model's accuracy (`--model-error-mm`,
    /// `--model-error-correlation-mm`): RMS and correlation length, mm; `None`: the model is
    /// the bone (the exact world).
    pub model_error_mm: Option<(f64, f64)>,
    /// `tka-register reregister --previous FILE` with the points of `NAME.csv` (a quick
    /// re-registration after bone motion) instead of `register` from landmarks.
    pub previous: Option<PathBuf>,
}

impl RegistrarSpec {
    /// The bone's registrar as the surgery runs it: `registration.json`, `tka-register.log`.
    pub(crate) fn new(
        exe: &Path,
        bone: Bone,
        model: &Path,
        dir: &Path,
        service: &str,
        isolation: &Isolation,
        seed: u64,
    ) -> RegistrarSpec {
        RegistrarSpec {
            exe: exe.to_path_buf(),
            bone,
            model: model.to_path_buf(),
            dir: dir.to_path_buf(),
            service: service.to_string(),
            isolation: isolation.clone(),
            seed,
            name: "registration".into(),
            robot_from_data: None,
            model_error_mm: None,
            previous: None,
        }
    }

    /// The quick re-registration `name` of this bone from the result `previous`, with the
    /// points `DIR/NAME.csv`.
    pub(crate) fn reregistration(&self, name: &str, previous: &Path) -> RegistrarSpec {
        RegistrarSpec {
            name: name.into(),
            previous: Some(previous.to_path_buf()),
            ..self.clone()
        }
    }

    /// Its result file.
    pub(crate) fn result(&self) -> PathBuf {
        self.dir.join(format!("{}.json", self.name))
    }

    fn log(&self) -> PathBuf {
        if self.name == "registration" {
            self.dir.join("tka-register.log")
        } else {
            self.dir.join(format!("{}.log", self.name))
        }
    }

    /// Starts the process and returns at once (its result file is removed first).
    pub(crate) fn spawn(&self) -> Result<Child, Error> {
        let result = self.result();
        let _ = std::fs::remove_file(&result);
        let log_path = self.log();
        let log = std::fs::File::create(&log_path).map_err(|e| Error::io(&log_path, e))?;
        let err_log = log.try_clone().map_err(|e| Error::io(&self.dir, e))?;
        let dir = &self.dir;
        let mut cmd = Command::new(&self.exe);
        match &self.previous {
            None => cmd
                .arg("register")
                .arg("--model")
                .arg(&self.model)
                .arg("--data")
                .arg(dir.join("data.csv"))
                .arg("--model-landmarks")
                .arg(dir.join("model_landmarks.csv"))
                .arg("--data-landmarks")
                .arg(dir.join("data_landmarks.csv")),
            Some(previous) => cmd
                .arg("reregister")
                .arg("--model")
                .arg(&self.model)
                .arg("--previous")
                .arg(previous)
                .arg("--data")
                .arg(dir.join(format!("{}.csv", self.name))),
        };
        cmd.arg("--targets")
            .arg(dir.join("targets.csv"))
            .arg("--out")
            .arg(&result)
            .arg("--seed")
            .arg(self.seed.to_string())
            .arg("--publish")
            .arg("--bone")
            .arg(self.bone.name())
            .arg("--service")
            .arg(&self.service)
            .stdin(Stdio::null())
            .stdout(log)
            .stderr(err_log);
        if let Some(f) = &self.robot_from_data {
            cmd.arg("--robot-from-data").arg(f);
        }
        let (rms, correlation) = self.model_error_mm.unwrap_or((0.0, 10.0));
        cmd.arg("--model-error-mm")
            .arg(rms.to_string())
            .arg("--model-error-correlation-mm")
            .arg(correlation.to_string());
        for (k, v) in self.isolation.env_vars() {
            cmd.env(k, v);
        }
        // If this process dies without stopping it (SIGKILL, a crash), the registration process
        // goes too, instead of publishing to nobody forever. (Linux sends the signal when the
        // *thread* that started the child ends: here the one that runs the surgery and stops
        // its registrars anyway.)
        // SAFETY: the closure runs in the forked child before exec and only makes the prctl
        // system call (rustix: a raw syscall, async-signal-safe); it allocates nothing and
        // touches no lock.
        unsafe {
            std::os::unix::process::CommandExt::pre_exec(&mut cmd, || {
                let _ = set_parent_process_death_signal(Some(Signal::TERM));
                Ok(())
            });
        }
        cmd.spawn()
            .map_err(|e| Error::Setup(format!("cannot start {}: {e}", self.exe.display())))
    }

    /// Waits until `child`'s result file exists (the registration is done and published).
    pub(crate) fn wait_published(&self, mut child: Child) -> Result<Child, Error> {
        let result = self.result();
        let t0 = Instant::now();
        while !result.exists() {
            if let Ok(Some(status)) = child.try_wait() {
                let log = std::fs::read_to_string(self.log()).unwrap_or_default();
                return Err(Error::Setup(format!(
                    "tka-register for the {} exited ({status}) before publishing: {}",
                    self.bone.name(),
                    log.trim()
                )));
            }
            if t0.elapsed() > Duration::from_secs(60) {
                let _ = child.kill();
                let _ = child.wait();
                return Err(Error::Setup(format!(
                    "tka-register for the {} took over 60 s",
                    self.bone.name()
                )));
            }
            std::thread::sleep(Duration::from_millis(20));
        }
        Ok(child)
    }
}

/// Starts `tka-register register … --publish` for one bone and waits until its result file
/// exists (the registration is done and published).
pub(crate) fn start_registrar(spec: &RegistrarSpec) -> Result<Child, Error> {
    spec.wait_published(spec.spawn()?)
}
