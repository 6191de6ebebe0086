//! `tka-register prepare`: a model's surface computed before surgery ([`registration::prepared`]).

use crate::args::PrepareArgs;
use registration::Error;
use registration::prepared::{EXTENSION, is_prepared, prepare};
use std::time::Instant;

/// Runs the subcommand.
pub fn run(a: &PrepareArgs) -> Result<(), Error> {
    if !is_prepared(&a.out) {
        return Err(Error::Usage(format!(
            "--out {}: a prepared model's name ends in .{EXTENSION}",
            a.out.display()
        )));
    }
    if is_prepared(&a.model) {
        return Err(Error::Usage(format!(
            "--model {}: already a prepared model; give the source PLY, STL, CSV or XYZ",
            a.model.display()
        )));
    }
    let t = Instant::now();
    let p = prepare(&a.model, &a.out)?;
    println!(
        "prepared {} ({} points, {}, normals {:?}) in {:.1} ms: {} (source sha256 {})",
        a.model.display(),
        p.surface.len(),
        if p.surface.has_mesh() {
            "mesh"
        } else {
            "point set"
        },
        p.surface.normal_source(),
        t.elapsed().as_secs_f64() * 1e3,
        a.out.display(),
        p.source.model_id().hex(),
    );
    Ok(())
}
