//! Helpers for the end-to-end tests in `tests/tests/`: where the repository and the workspace's
//! binaries are, and the fault campaign shared by the tests of one test binary.
//!
//! **Binaries.** A test of this crate cannot name another package's executable with
//! `env!("CARGO_BIN_EXE_…")`. It finds it next to the test executable instead: Cargo puts test
//! executables in `target/<profile>/deps/` and binaries in `target/<profile>/`. The README's test
//! command, `cargo test --workspace --profile ci`, builds every workspace binary before it runs
//! any test (Cargo builds a package's binaries for its integration tests, and `--workspace`
//! selects every package), so `target/ci/tka-register` is there and current. `cargo test -p
//! tests` alone does not build it: [`workspace_exe`] then says how to.

pub mod process;
pub mod reports;

use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use sim::run::faults::{Campaign, CampaignOptions, Fault, FaultResult};

/// The repository's root (this crate's parent folder).
pub fn repo_root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .map_or_else(|| PathBuf::from(".."), Path::to_path_buf)
}

/// The workspace binary `name` (`tka-register`, `tka-controller`, `tka-sim`) of the profile the
/// tests were built with: `$TKA_BIN_DIR/name` when that is set, else next to the test
/// executable's `deps/` folder. The error says how to build it.
pub fn workspace_exe(name: &str) -> Result<PathBuf, String> {
    let dir = match std::env::var_os("TKA_BIN_DIR") {
        Some(d) => PathBuf::from(d),
        None => std::env::current_exe()
            .ok()
            .and_then(|exe| exe.parent().and_then(Path::parent).map(Path::to_path_buf))
            .ok_or_else(|| "cannot tell where the test executable is".to_string())?,
    };
    let exe = dir.join(name);
    if exe.is_file() {
        return Ok(exe);
    }
    let profile = dir
        .file_name()
        .map_or("ci".into(), |p| p.to_string_lossy().into_owned());
    let profile = if profile == "debug" {
        "dev".to_string()
    } else {
        profile
    };
    let package = match name {
        "tka-register" => "tka-register-cli",
        "tka-controller" => "controller",
        "tka-sim" => "sim",
        other => other,
    };
    Err(format!(
        "{} is not built: run the workspace's tests (`cargo test --workspace --profile ci` builds \
         every binary first), or `cargo build --profile {profile} -p {package} --bin {name}`",
        exe.display()
    ))
}

/// A scratch folder for this test process (`$TMPDIR/tka-tests-PID/tag`).
pub fn scratch_dir(tag: &str) -> PathBuf {
    std::env::temp_dir()
        .join(format!("tka-tests-{}", std::process::id()))
        .join(tag)
}

/// The fault campaign of this test binary: the bundled tibia voxelised once and shared by the
/// tests, which run on parallel threads. `tka-register` is given when it is built.
pub fn campaign() -> Result<&'static Campaign, String> {
    static CAMPAIGN: OnceLock<Result<Campaign, String>> = OnceLock::new();
    CAMPAIGN
        .get_or_init(|| {
            let root = repo_root();
            let mut opts = CampaignOptions::new(&root.join("data"), &scratch_dir("faults"));
            opts.register_exe = workspace_exe("tka-register").ok();
            Campaign::new(opts).map_err(|e| e.to_string())
        })
        .as_ref()
        .map_err(Clone::clone)
}

/// Runs one fault of the shared campaign and prints its line and checks (visible with
/// `--nocapture`, and in the output of a failed test).
pub fn run_fault(fault: Fault) -> Result<FaultResult, String> {
    let r = campaign()?
        .run(fault)
        .map_err(|e| format!("{}: {e}", fault.name()))?;
    eprintln!("{}", describe(&r));
    Ok(r)
}

/// A result in a few lines: the figures, then every check.
pub fn describe(r: &FaultResult) -> String {
    let ms = |v: Option<f64>| v.map_or("-".to_string(), |x| format!("{x:.1} ms"));
    let mut s = format!(
        "{}: {} — injected {}; detected after {}; {}; at rest after {} (bound {}); overcut {:.4} mm, \
         burr beyond a plane {:.4} mm, outside {:.3} mm³; reason: {}\n",
        r.fault,
        if r.passed { "pass" } else { "FAIL" },
        r.injected,
        ms(r.detected_ms),
        r.reaction,
        ms(r.stop_ms),
        ms(r.stop_bound_ms),
        r.max_overcut_mm,
        r.max_burr_beyond_plane_mm,
        r.removed_outside_mm3,
        r.reason
    );
    for c in &r.checks {
        s.push_str(&format!(
            "  {} {}: {}\n",
            if c.ok { "ok  " } else { "FAIL" },
            c.check,
            c.detail
        ));
    }
    s
}
