//! `tka-sim ct-model`: the true bone's surface model and its CT model (the world file's CT
//! model error, as the surgery of that seed draws it), both as PLY meshes with a region per
//! vertex, for `tka-register experiment --model BONE_ct.ply --truth-surface BONE_bone.ply`
//! (docs/registration.md, "The paper's trials on the anatomical bones").

use std::path::PathBuf;

use sim::bone::{Anatomy, Bone, Side};

/// Options of `tka-sim ct-model`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Which bone: femur or tibia.
    #[arg(long)]
    bone: Bone,
    /// The seed of the CT model error (the surgery's `--seed`).
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// The world file whose `[ct_model]` section gives the error.
    #[arg(long, default_value = sim::realism::REALISTIC_WORLD)]
    world: PathBuf,
    /// The bundled surface model of the bone [default: data/bones/BONE.stl].
    #[arg(long)]
    surface: Option<PathBuf>,
    /// Folder for BONE_bone.ply and BONE_ct.ply.
    #[arg(long)]
    out: PathBuf,
}

pub fn run(a: &Args) -> Result<(), Box<dyn std::error::Error>> {
    let world = sim::realism::WorldErrors::load(&a.world)?;
    let shape = Anatomy::with_size(a.bone, 75e-3, 80e-3, Side::Right);
    let surface = a
        .surface
        .clone()
        .unwrap_or_else(|| PathBuf::from(format!("data/bones/{}.stl", a.bone.name())));
    let cfg = sim::realism::CtModelError {
        enabled: true,
        ..world.ct_model
    };
    let (bone, ct, stats) =
        sim::realism::ct::write_experiment_models(&surface, &shape, &cfg, a.seed, &a.out)?;
    println!(
        "{}: {} (the bone) and {} (its CT model: {:.2} mm RMS, {:.2} mm of it the {} mm staircase, largest {:.2} mm; seed {})",
        a.bone.name(),
        bone.display(),
        ct.display(),
        stats.rms_mm,
        stats.staircase_rms_mm,
        cfg.slice_mm,
        stats.max_mm,
        a.seed
    );
    Ok(())
}
