//! Writing result files atomically: into a temporary file in the destination's folder, synced,
//! then renamed over the destination (and the folder synced). A reader, or a crash at any
//! moment, sees the old file or the new one — never half of one, never an empty one.
//!
//! Every writer of a result or report in the workspace goes through here (RESULT.json, INIT.json
//! and ITK transforms of `tka-register`, STATS.json and the plan's passes of `tka-controller`,
//! the simulator's reports, points, meshes and images). The temporary file is named
//! `.NAME.XXXXXX.tmp` and removed if the write fails.

use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::Path;

/// Writes `bytes` to `path` atomically (see the module documentation).
pub fn write_atomic(path: &Path, bytes: &[u8]) -> std::io::Result<()> {
    write_atomic_with(path, |w| w.write_all(bytes))
}

/// Writes what `fill` writes to `path` atomically, through a buffered writer (which can seek,
/// for formats with a count in their header). When `fill` fails, `path` is left as it was.
pub fn write_atomic_with<F>(path: &Path, fill: F) -> std::io::Result<()>
where
    F: FnOnce(&mut BufWriter<&mut File>) -> std::io::Result<()>,
{
    let dir = match path.parent() {
        Some(d) if !d.as_os_str().is_empty() => d,
        _ => Path::new("."),
    };
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    let prefix = format!(".{name}.");
    let mut builder = tempfile::Builder::new();
    builder.prefix(&prefix).suffix(".tmp");
    #[cfg(unix)]
    {
        // As `std::fs::write` creates files: read-write for everyone, less the umask (a
        // temporary file is private by default).
        use std::os::unix::fs::PermissionsExt;
        builder.permissions(std::fs::Permissions::from_mode(0o666));
    }
    let mut tmp = builder.tempfile_in(dir)?;
    let mut out = BufWriter::new(tmp.as_file_mut());
    fill(&mut out)?;
    out.into_inner().map_err(|e| e.into_error())?.sync_data()?;
    tmp.persist(path).map_err(|e| e.error)?;
    // The rename is durable once the folder is synced; not every file system allows it.
    if let Ok(d) = File::open(dir) {
        let _ = d.sync_all();
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn scratch(tag: &str) -> std::path::PathBuf {
        let d = std::env::temp_dir().join(format!("tka-atomic-{tag}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).unwrap();
        d
    }

    fn entries(dir: &Path) -> Vec<String> {
        let mut v: Vec<String> = std::fs::read_dir(dir)
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .collect();
        v.sort();
        v
    }

    #[test]
    fn a_failed_write_leaves_the_old_file_and_no_temporary() {
        let dir = scratch("fail");
        let path = dir.join("RESULT.json");
        write_atomic(&path, b"old\n").unwrap();
        let err = write_atomic_with(&path, |w| {
            w.write_all(b"half of the new")?;
            Err(std::io::Error::other("disk full"))
        })
        .unwrap_err();
        assert_eq!(err.to_string(), "disk full");
        assert_eq!(std::fs::read(&path).unwrap(), b"old\n");
        assert_eq!(entries(&dir), ["RESULT.json"]);
        write_atomic(&path, b"new\n").unwrap();
        assert_eq!(std::fs::read(&path).unwrap(), b"new\n");
        assert_eq!(entries(&dir), ["RESULT.json"]);
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[cfg(unix)]
    #[test]
    fn the_file_is_readable_as_fs_write_makes_it() {
        use std::os::unix::fs::PermissionsExt;
        let dir = scratch("mode");
        let a = dir.join("a.json");
        let b = dir.join("b.json");
        std::fs::write(&a, b"x").unwrap();
        write_atomic(&b, b"x").unwrap();
        let mode = |p: &Path| std::fs::metadata(p).unwrap().permissions().mode() & 0o777;
        assert_eq!(mode(&b), mode(&a));
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
