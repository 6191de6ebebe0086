//! The CT model is not the bone: the registration's model (the plan's surface mesh) is the
//! true bone's surface moved along its normal by a smooth random field of the world's RMS
//! and correlation length, plus the slice staircase of a scan along CT z (a surface point's
//! height rounded to the nearest slice, which moves it by `Δz · n_z` along its normal). The
//! true bone, which is digitized and cut, stays the synthetic shape.
//!
//! Per run, [`perturb_plan`] writes the perturbed mesh and a copy of the plan that names it
//! among its `registration_models`, so the controller accepts a registration made on it.

use std::path::{Path, PathBuf};

use nalgebra::Point3;

use super::CtModelError;
use super::field::SmoothField;
use crate::bone::BoneShape;
use crate::bone::mesh::TriMesh;
use crate::error::Error;

/// What the perturbation did to a model.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct ModelErrorStats {
    /// RMS of the normal offset over the vertices (field and staircase), mm.
    pub rms_mm: f64,
    /// RMS of the staircase part alone, mm.
    pub staircase_rms_mm: f64,
    /// Largest offset, mm.
    pub max_mm: f64,
}

/// Reads a binary or ASCII STL (millimetres) as a mesh in metres.
pub fn read_stl_m(path: &Path) -> Result<TriMesh, Error> {
    let mut f = std::fs::File::open(path).map_err(|e| Error::io(path, e))?;
    let m = stl_io::read_stl(&mut f).map_err(|e| Error::io(path, e))?;
    let vertices = m
        .vertices
        .iter()
        .map(|v| Point3::new(f64::from(v[0]), f64::from(v[1]), f64::from(v[2])) * 1e-3)
        .collect();
    let triangles = m
        .faces
        .iter()
        .map(|f| f.vertices.map(|i| i as u32))
        .collect();
    Ok(TriMesh {
        vertices,
        triangles,
    })
}

/// Moves every vertex of `mesh` (CT frame, metres) along the bone's normal by the CT model
/// error drawn from `seed` (stream `stream`): the field scaled to exactly `rms_mm` over the
/// vertices, plus the staircase.
pub fn perturb_mesh<B: BoneShape>(
    mesh: &mut TriMesh,
    bone: &B,
    cfg: &CtModelError,
    seed: u64,
    stream: u64,
) -> ModelErrorStats {
    let field = SmoothField::new(cfg.correlation_mm * 1e-3, seed, stream);
    let normals: Vec<_> = mesh.vertices.iter().map(|v| bone.normal(v)).collect();
    let raw: Vec<f64> = mesh.vertices.iter().map(|v| field.at(v)).collect();
    let n = raw.len().max(1) as f64;
    let raw_rms = (raw.iter().map(|f| f * f).sum::<f64>() / n).sqrt();
    let scale = if raw_rms > 0.0 {
        cfg.rms_mm * 1e-3 / raw_rms
    } else {
        0.0
    };
    let s = cfg.slice_mm * 1e-3;
    let (mut sum2, mut stair2, mut max) = (0.0, 0.0, 0.0_f64);
    for ((v, nrm), f) in mesh.vertices.iter_mut().zip(&normals).zip(&raw) {
        let stair = if s > 0.0 {
            ((v.z / s).round() * s - v.z) * nrm.z
        } else {
            0.0
        };
        let d = f * scale + stair;
        *v += nrm * d;
        sum2 += d * d;
        stair2 += stair * stair;
        max = max.max(d.abs());
    }
    ModelErrorStats {
        rms_mm: (sum2 / n).sqrt() * 1e3,
        staircase_rms_mm: (stair2 / n).sqrt() * 1e3,
        max_mm: max * 1e3,
    }
}

/// [`perturb_mesh`] on the stream the surgery of `seed` draws `bone`'s model error from (one
/// per bone, so that the femur's and the tibia's errors are independent).
pub fn perturb_bone_model<B: BoneShape>(
    mesh: &mut TriMesh,
    bone: &B,
    cfg: &CtModelError,
    seed: u64,
) -> ModelErrorStats {
    let stream = 0x0c7 + u64::from(bone.kind() == crate::bone::Bone::Tibia);
    perturb_mesh(mesh, bone, cfg, seed, stream)
}

/// Writes `dir/model_ct.stl` (the plan's surface model with the CT model error) and
/// `dir/plan.toml` (the plan with its paths made absolute and that mesh as its only
/// registration model); returns the plan copy and the mesh's path.
pub fn perturb_plan<B: BoneShape>(
    plan_file: &Path,
    surface_model: &Path,
    bone: &B,
    cfg: &CtModelError,
    seed: u64,
    dir: &Path,
) -> Result<(PathBuf, PathBuf, ModelErrorStats), Error> {
    std::fs::create_dir_all(dir).map_err(|e| Error::io(dir, e))?;
    let mut mesh = read_stl_m(surface_model)?;
    let stats = perturb_bone_model(&mut mesh, bone, cfg, seed);
    let stl = absolute(&dir.join("model_ct.stl"))?;
    crate::bone::io::write_stl(&stl, &mesh).map_err(|e| Error::Setup(e.to_string()))?;
    let text = std::fs::read_to_string(plan_file).map_err(|e| Error::io(plan_file, e))?;
    let mut table: toml::Table = text
        .parse()
        .map_err(|e| Error::Setup(format!("{}: {e}", plan_file.display())))?;
    let base = absolute(plan_file.parent().unwrap_or(Path::new(".")))?;
    let model = table
        .get("model")
        .and_then(toml::Value::as_str)
        .ok_or_else(|| Error::Setup(format!("{}: no model", plan_file.display())))?;
    let model = base.join(model).to_string_lossy().into_owned();
    table.insert("model".into(), toml::Value::String(model));
    table.insert(
        "registration_models".into(),
        toml::Value::Array(vec![toml::Value::String(
            stl.to_string_lossy().into_owned(),
        )]),
    );
    let plan = dir.join("plan.toml");
    let out = toml::to_string(&table).map_err(|e| Error::Setup(e.to_string()))?;
    registration::io::write_atomic(&plan, out.as_bytes()).map_err(|e| Error::io(&plan, e))?;
    Ok((plan, stl, stats))
}

/// The registration's model of `mesh` (CT frame, metres): its vertices, triangles and each
/// vertex's region on `bone` (what `tka-register experiment` samples and scores by).
pub fn labelled_model<B: BoneShape>(mesh: &TriMesh, bone: &B) -> registration::Model {
    registration::Model {
        points: mesh.vertices.clone(),
        normals: None,
        triangles: Some(mesh.triangles.clone()),
        regions: Some(mesh.vertices.iter().map(|v| bone.region(v)).collect()),
    }
}

/// Writes `dir/BONE_bone.ply` (the surface model `surface_model` of the true bone, a region per
/// vertex) and `dir/BONE_ct.ply` (the same mesh with the CT model error of `seed`, as the
/// surgery's run of that seed draws it, the regions of the true vertices it came from): the
/// pair `tka-register experiment --model BONE_ct.ply --truth-surface BONE_bone.ply` digitizes
/// the bone and registers to its CT model with. Returns the two paths and the error's figures.
pub fn write_experiment_models<B: BoneShape>(
    surface_model: &Path,
    bone: &B,
    cfg: &CtModelError,
    seed: u64,
    dir: &Path,
) -> Result<(PathBuf, PathBuf, ModelErrorStats), Error> {
    std::fs::create_dir_all(dir).map_err(|e| Error::io(dir, e))?;
    let mesh = read_stl_m(surface_model)?;
    let truth = labelled_model(&mesh, bone);
    let mut perturbed = mesh;
    let stats = perturb_bone_model(&mut perturbed, bone, cfg, seed);
    let ct = registration::Model {
        points: perturbed.vertices,
        ..truth.clone()
    };
    let name = bone.kind().name();
    let paths = [
        dir.join(format!("{name}_bone.ply")),
        dir.join(format!("{name}_ct.ply")),
    ];
    for (path, model) in paths.iter().zip([&truth, &ct]) {
        registration::io::write_ply(
            path,
            model,
            registration::io::PlyEncoding::BinaryLittleEndian,
        )
        .map_err(|e| Error::Setup(e.to_string()))?;
    }
    let [bone_ply, ct_ply] = paths;
    Ok((bone_ply, ct_ply, stats))
}

fn absolute(p: &Path) -> Result<PathBuf, Error> {
    std::path::absolute(p).map_err(|e| Error::io(p, e))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::bone::{Anatomy, Bone};

    #[test]
    fn the_offset_has_the_set_rms_and_the_staircase_its_share() {
        let bone = Anatomy::adult(Bone::Femur);
        let mesh0 = crate::bone::mesh::bone_surface(&bone, 2e-3);
        let cfg = CtModelError {
            enabled: true,
            rms_mm: 0.4,
            correlation_mm: 10.0,
            slice_mm: 0.0,
        };
        let mut m = mesh0.clone();
        let s = perturb_mesh(&mut m, &bone, &cfg, 3, 1);
        assert!((s.rms_mm - 0.4).abs() < 1e-9, "{s:?}");
        let moved: f64 = m
            .vertices
            .iter()
            .map(|v| bone.sdf_m(v).powi(2))
            .sum::<f64>()
            / m.vertices.len() as f64;
        // The vertices now sit about 0.4 mm RMS off the true surface.
        assert!((moved.sqrt() * 1e3 - 0.4).abs() < 0.05, "{}", moved.sqrt());
        let mut m2 = mesh0.clone();
        let s2 = perturb_mesh(
            &mut m2,
            &bone,
            &CtModelError {
                slice_mm: 1.0,
                ..cfg
            },
            3,
            1,
        );
        // A 1 mm staircase: uniform ±0.5 mm in z (RMS 0.29 mm) times |n_z|.
        assert!((0.05..0.29).contains(&s2.staircase_rms_mm), "{s2:?}");
        assert!(s2.rms_mm > s.rms_mm);
        // Another seed, another field; the same seed, the same one.
        let mut m3 = mesh0.clone();
        perturb_mesh(&mut m3, &bone, &cfg, 4, 1);
        assert_ne!(m3.vertices, m.vertices);
        let mut m4 = mesh0;
        perturb_mesh(&mut m4, &bone, &cfg, 3, 1);
        assert_eq!(m4.vertices, m.vertices);
    }
}
