//! `tka-sim bone`: writes a bone's CT-derived model — contour points on 1 mm axial slices as
//! binary PLY with normals and regions — and its marching-cubes surface as binary STL, then
//! prints what it made: point and slice counts, region shares, landmarks.

use sim::bone::BoneRegions;
use std::path::PathBuf;

use nalgebra::Point3;
use sim::bone::mesh::{bone_surface, region_areas};
use sim::bone::slices::{SliceParams, slice_model};
use sim::bone::{Anatomy, Bone, BoneError, BoneShape, Side, io, tetrahedrality};

/// Options of `tka-sim bone`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Which bone: femur or tibia.
    #[arg(long)]
    bone: Bone,
    /// The PLY file for the contour-point model.
    #[arg(long)]
    out: PathBuf,
    /// The STL file for the surface [default: --out with the extension .stl].
    #[arg(long)]
    stl: Option<PathBuf>,
    #[command(flatten)]
    size: BoneSize,
    /// Distance between slices, mm.
    #[arg(long, default_value_t = 1.0)]
    slice_mm: f64,
    /// Distance between neighbouring points along a contour, mm.
    #[arg(long, default_value_t = 1.0)]
    point_spacing_mm: f64,
    /// Marching-cubes grid spacing of the STL surface, mm.
    #[arg(long, default_value_t = 1.5)]
    stl_grid_mm: f64,
}

/// The bone's size and side (shared by the subcommands that make a bone).
#[derive(Debug, Clone, clap::Args)]
pub struct BoneSize {
    /// Width of the bone, mm (femur: across the epicondyles; tibia: the plateau).
    #[arg(long, default_value_t = 75.0)]
    width_mm: f64,
    /// Length of bone the scan covers, mm.
    #[arg(long, default_value_t = 80.0)]
    length_mm: f64,
    /// Which knee: right or left (mirrors x).
    #[arg(long, default_value = "right")]
    side: Side,
}

impl BoneSize {
    /// The bone of this size and side.
    pub fn bone(&self, kind: Bone) -> Result<Anatomy, BoneError> {
        let width_m = positive("--width-mm", self.width_mm, 200.0)?;
        let length_m = positive("--length-mm", self.length_mm, 400.0)?;
        Ok(Anatomy::with_size(kind, width_m, length_m, self.side))
    }
}

/// A length given in mm on the command line, in metres, refused unless in (0, max] mm.
pub fn positive(name: &'static str, value: f64, max: f64) -> Result<f64, BoneError> {
    if value.is_finite() && value > 0.0 && value <= max {
        Ok(value * 1e-3)
    } else {
        Err(BoneError::Parameter {
            name,
            value,
            reason: "must be positive and plausible",
        })
    }
}

/// Runs the subcommand.
pub fn run(args: &Args) -> Result<(), Box<dyn std::error::Error>> {
    let params = SliceParams {
        slice_spacing_m: positive("--slice-mm", args.slice_mm, 10.0)?,
        point_spacing_m: positive("--point-spacing-mm", args.point_spacing_mm, 10.0)?,
        pixel_m: 0.5e-3_f64.min(positive("--point-spacing-mm", args.point_spacing_mm, 10.0)? / 2.0),
    };
    let grid_m = positive("--stl-grid-mm", args.stl_grid_mm, 10.0)?;
    let bone = args.size.bone(args.bone)?;
    let kind = bone.kind();

    let model = slice_model(&bone, &params);
    let surface = bone_surface(&bone, grid_m);
    let areas = region_areas(&surface, &bone);
    let bone_area: f64 = areas[1..].iter().sum();

    let stl = args
        .stl
        .clone()
        .unwrap_or_else(|| args.out.with_extension("stl"));
    let mut comments = vec![
        format!("tka-sim synthetic {} ({:?} knee), CT frame, millimetres", kind, args.size.side),
        "frame x mediolateral (+ lateral for a right knee), y anteroposterior (+ anterior), z proximodistal (+ proximal)".to_string(),
        format!(
            "contour points on {} slices {} mm apart, about {} mm apart along each contour",
            model.slice_z_m.len(),
            args.slice_mm,
            args.point_spacing_mm
        ),
    ];
    for &code in kind.region_codes() {
        comments.push(format!("region {code} = {}", kind.region_name(code)));
    }
    io::write_slice_model(&args.out, &model, &comments)?;
    io::write_stl(&stl, &surface)?;

    let (z0, z1) = match (model.slice_z_m.first(), model.slice_z_m.last()) {
        (Some(a), Some(b)) => (a * 1e3, b * 1e3),
        _ => (0.0, 0.0),
    };
    println!(
        "{kind}: {} contour points on {} slices (z {z0:.0} to {z1:.0} mm) -> {}",
        model.points.len(),
        model.slice_z_m.len(),
        args.out.display()
    );
    println!(
        "surface: {} triangles, {} vertices, area {:.0} mm², volume {:.1} cm³, watertight {} -> {}",
        surface.triangles.len(),
        surface.vertices.len(),
        surface.area() * 1e6,
        surface.volume() * 1e6,
        surface.is_watertight(),
        stl.display()
    );
    let mut grad: Vec<f64> = surface
        .vertices
        .iter()
        .filter(|v| bone.region(v) != sim::bone::region::NONE)
        .map(|v| bone.gradient(v).norm())
        .collect();
    grad.sort_by(f64::total_cmp);
    if let (Some(lo), Some(hi)) = (grad.first(), grad.last()) {
        let at = |q: f64| grad[((grad.len() - 1) as f64 * q) as usize];
        println!(
            "|grad sdf| on the surface: median {:.3}, 5th percentile {:.3}, min {lo:.3}, max {hi:.6} (1 away from blends)",
            at(0.5),
            at(0.05)
        );
    }
    println!("regions, share of the bone surface (the scan's flat end excluded):");
    for &code in kind.region_codes() {
        let points = model.points.iter().filter(|p| p.region == code).count();
        println!(
            "  {code} {:<40} {:5.1}%  {:6} points",
            kind.region_name(code),
            100.0 * areas[usize::from(code)] / bone_area,
            points
        );
    }
    println!("landmarks (CT, mm):");
    let mut pts = [Point3::origin(); 4];
    for (i, l) in bone.landmarks().iter().enumerate() {
        pts[i] = l.point_m;
        let p = l.point_m.coords * 1e3;
        println!(
            "  {:<32} {:7.2} {:7.2} {:7.2}  region {}",
            l.name,
            p.x,
            p.y,
            p.z,
            bone.region(&l.point_m)
        );
    }
    let t = tetrahedrality(&pts);
    println!(
        "landmark tetrahedrality: volume ratio {:.2}, singular-value ratio {:.2} (regular tetrahedron 1, coplanar 0)",
        t.volume_ratio, t.singular_ratio
    );
    Ok(())
}
