//! The shipped executables as child processes of a test: [`Running`] kills its child when the
//! test ends, however it ends; a [`Scene`] is one test's iceoryx2 namespace and scratch folder,
//! the commands started in it and the operator's and the devices' one-shot commands.

// Test scaffolding: a failed unwrap is a failed test, not a crash of anything shipped.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::time::{Duration, Instant};

use registration::ipc::Isolation;
use serde::de::DeserializeOwned;

/// A child process killed when the test ends, however it ends.
#[derive(Debug)]
pub struct Running(pub Child);

impl Drop for Running {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

impl Running {
    /// Its exit status, if it has exited.
    pub fn exited(&mut self) -> Option<ExitStatus> {
        self.0.try_wait().unwrap()
    }

    /// Waits for it to exit; fails the test after `limit`.
    pub fn wait_for(&mut self, limit: Duration) -> ExitStatus {
        let t0 = Instant::now();
        loop {
            if let Some(s) = self.exited() {
                return s;
            }
            assert!(t0.elapsed() < limit, "still running after {limit:?}");
            std::thread::sleep(Duration::from_millis(20));
        }
    }
}

/// One test's iceoryx2 namespace and scratch folder (made if missing; the namespace cleaned up
/// when dropped).
#[derive(Debug)]
pub struct Scene {
    /// The namespace every process of the test runs in.
    pub iso: Isolation,
    /// The scratch folder: logs, results.
    pub dir: PathBuf,
}

impl Scene {
    /// A fresh scene for the test `tag`.
    pub fn new(tag: &str) -> Scene {
        let dir = crate::scratch_dir(tag);
        std::fs::create_dir_all(&dir).unwrap();
        Scene {
            iso: Isolation::unique(tag),
            dir,
        }
    }

    /// The workspace binary `exe` in the scene, run from the repository's root, its stdout and
    /// stderr into `LOG.out` and `LOG.err`.
    pub fn command(&self, exe: &str, log: &str) -> Command {
        let mut c = Command::new(crate::workspace_exe(exe).unwrap());
        c.current_dir(crate::repo_root())
            .envs(self.iso.env_vars())
            .stdin(Stdio::null())
            .stdout(std::fs::File::create(self.file(&format!("{log}.out"))).unwrap())
            .stderr(std::fs::File::create(self.file(&format!("{log}.err"))).unwrap());
        c
    }

    /// A file of the scratch folder.
    pub fn file(&self, name: &str) -> PathBuf {
        self.dir.join(name)
    }

    /// `tka-controller op WORDS`: its exit code (0 taken, 1 refused, 2 nobody answered) and
    /// its answer.
    pub fn op(&self, words: &str) -> (i32, String) {
        let mut c = Command::new(crate::workspace_exe("tka-controller").unwrap());
        c.arg("op")
            .args(words.split_whitespace())
            .envs(self.iso.env_vars());
        answer(c)
    }

    /// `tka-sim inject WORDS` to the devices running in the scene (`devices/devices.json`):
    /// exit code and answer.
    pub fn inject(&self, words: &str) -> (i32, String) {
        let mut c = Command::new(crate::workspace_exe("tka-sim").unwrap());
        c.arg("inject")
            .arg("--devices")
            .arg(self.file("devices/devices.json"))
            .args(words.split_whitespace());
        answer(c)
    }
}

impl Drop for Scene {
    fn drop(&mut self) {
        self.iso.cleanup();
    }
}

/// Runs a one-shot command: exit code (−1 when killed) and its trimmed stdout.
fn answer(mut c: Command) -> (i32, String) {
    let out = c.output().unwrap();
    (
        out.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&out.stdout).trim().to_string(),
    )
}

/// A JSON file, read into `T` (a typed report, [`crate::reports`]); a missing file or field
/// fails the test, naming the file.
pub fn json<T: DeserializeOwned>(path: &Path) -> T {
    let text = std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    serde_json::from_str(&text).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}
