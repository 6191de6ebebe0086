//! Synthetic bones: a distal femur and a proximal tibia as signed distance functions in the CT
//! frame, their accessibility regions, preregistration landmarks and fiducials, and the
//! CT-derived models made from them (contour points on 1 mm slices, marching-cubes surfaces).
//!
//! CT frame (docs/architecture.md): x mediolateral (+x lateral: the bones are a right knee,
//! patient coordinates RAS; a left knee mirrors x), y anteroposterior (+y anterior), z
//! proximodistal (+z proximal). Femur: the most distal condyle point at z = 0, shaft up +z;
//! tibia: the plateau centre at z = 0, shaft down −z. Metres in the API; docs/bones.md has the
//! anatomy, figures and the commands that made `data/bones/`.

mod error;
pub mod femur;
pub mod io;
pub mod mesh;
pub mod sdf;
pub mod slices;
pub mod tibia;

pub use error::BoneError;
pub use femur::{Femur, FemurParams};
pub use tibia::{Tibia, TibiaParams};

use nalgebra::{Point3, Vector3};

/// Surface within this distance of the flat end of the model (where the scan stops, shaped by
/// the end's 2 mm blend) is labelled [`region::NONE`] and left out of the slice model.
pub const END_MARGIN_M: f64 = 1.5e-3;

/// Accessibility labels returned by [`BoneShape::region`] and written as the `region` vertex
/// property of the PLY models (shared with the registration crate).
pub mod region {
    /// Not bone surface: the flat end where the CT scan (the model) stops.
    pub const NONE: u8 = 0;
    /// Tibia area A (~39% of the surface): plateau, eminence and anterior face — most accessible.
    pub const TIBIA_A: u8 = 1;
    /// Tibia area B (~12%): the medial side of the proximal tibia.
    pub const TIBIA_B: u8 = 2;
    /// Tibia area C (~12%): the lateral side of the proximal tibia.
    pub const TIBIA_C: u8 = 3;
    /// Tibia area D (~37%): posterior surface and the shaft — not accessible.
    pub const TIBIA_D: u8 = 4;
    /// Femur: distal condyles, intercondylar notch, trochlea and the anterior cortex (accessible).
    pub const FEMUR_DISTAL_ANTERIOR: u8 = 1;
    /// Femur: the medial and lateral sides with the epicondyles (accessible).
    pub const FEMUR_SIDES: u8 = 2;
    /// Femur: the posterior compartment — posterior condyles and popliteal surface — and the
    /// shaft above 60 mm (under the quadriceps): not accessible.
    pub const FEMUR_POSTERIOR: u8 = 4;
}

/// Which bone: the workspace's one bone type ([`wire::Bone`]), with the simulator's anatomy
/// (its surface regions) in [`BoneRegions`].
pub use wire::Bone;

/// The anatomical regions of a bone, as the simulator's models label their surface.
pub trait BoneRegions {
    /// The region codes of this bone that count as bone surface, in order.
    fn region_codes(self) -> &'static [u8];
    /// A short name of one of this bone's region codes (`"?"` for an unknown code).
    fn region_name(self, code: u8) -> &'static str;
    /// The regions accessible during surgery (what the digitizer samples by default).
    fn accessible_regions(self) -> &'static [u8];
}

impl BoneRegions for Bone {
    /// The region codes of this bone that count as bone surface, in order.
    fn region_codes(self) -> &'static [u8] {
        match self {
            Bone::Femur => &[
                region::FEMUR_DISTAL_ANTERIOR,
                region::FEMUR_SIDES,
                region::FEMUR_POSTERIOR,
            ],
            Bone::Tibia => &[
                region::TIBIA_A,
                region::TIBIA_B,
                region::TIBIA_C,
                region::TIBIA_D,
            ],
        }
    }

    /// A short name of one of this bone's region codes (`"?"` for an unknown code).
    fn region_name(self, code: u8) -> &'static str {
        match (self, code) {
            (_, region::NONE) => "none (end of scan)",
            (Bone::Femur, region::FEMUR_DISTAL_ANTERIOR) => "distal/anterior",
            (Bone::Femur, region::FEMUR_SIDES) => "medial/lateral sides",
            (Bone::Femur, region::FEMUR_POSTERIOR) => "posterior compartment, proximal shaft",
            (Bone::Tibia, region::TIBIA_A) => "A: plateau and anterior face",
            (Bone::Tibia, region::TIBIA_B) => "B: medial side",
            (Bone::Tibia, region::TIBIA_C) => "C: lateral side",
            (Bone::Tibia, region::TIBIA_D) => "D: posterior and shaft",
            _ => "?",
        }
    }

    /// The regions accessible during surgery (what the digitizer samples by default).
    fn accessible_regions(self) -> &'static [u8] {
        match self {
            Bone::Femur => &[region::FEMUR_DISTAL_ANTERIOR, region::FEMUR_SIDES],
            Bone::Tibia => &[region::TIBIA_A, region::TIBIA_B, region::TIBIA_C],
        }
    }
}

/// Which knee. The design is a right knee; a left one mirrors x.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Side {
    /// Right knee: +x is lateral.
    #[default]
    Right,
    /// Left knee: +x is medial.
    Left,
}

impl std::str::FromStr for Side {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "right" => Ok(Side::Right),
            "left" => Ok(Side::Left),
            _ => Err(format!("unknown side '{s}' (expected right or left)")),
        }
    }
}

/// A named anatomical point on the bone surface (CT frame, metres).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Landmark {
    /// Anatomical name, e.g. `"medial epicondyle"`.
    pub name: &'static str,
    /// The point on the surface.
    pub point_m: Point3<f64>,
}

/// A bone surface as a signed distance function in the CT frame.
///
/// Implementations are immutable after construction; every method is allocation-free.
pub trait BoneShape {
    /// Which bone this is.
    fn kind(&self) -> Bone;

    /// Signed distance bound from `p` (CT frame, metres) to the surface, negative inside.
    /// 1-Lipschitz everywhere and the exact distance away from blends, so sphere tracing and
    /// voxelisation are safe.
    fn sdf_m(&self, p: &Point3<f64>) -> f64;

    /// Axis-aligned box (min, max) that contains the bone with a margin of at least 1.5 mm.
    fn bounds_m(&self) -> (Point3<f64>, Point3<f64>);

    /// Accessibility region (see [`region`]) of a point on or near the surface.
    fn region(&self, p: &Point3<f64>) -> u8;

    /// The four preregistration landmarks, picked as the paper says: accessible during
    /// surgery, identifiable, and as three-dimensional (tetrahedron-like) as possible.
    fn landmarks(&self) -> &[Landmark; 4];

    /// Five fiducial markers just (1 mm) under the accessible surface, like the paper's
    /// implanted tantalum beads: the reference for registration errors.
    fn fiducials_m(&self) -> &[Point3<f64>; 5];

    /// Gradient of [`BoneShape::sdf_m`] by central differences (unit length away from blends).
    fn gradient(&self, p: &Point3<f64>) -> Vector3<f64> {
        const H: f64 = 1e-6;
        let d = |dx: f64, dy: f64, dz: f64| self.sdf_m(&Point3::new(p.x + dx, p.y + dy, p.z + dz));
        Vector3::new(
            d(H, 0.0, 0.0) - d(-H, 0.0, 0.0),
            d(0.0, H, 0.0) - d(0.0, -H, 0.0),
            d(0.0, 0.0, H) - d(0.0, 0.0, -H),
        ) / (2.0 * H)
    }

    /// Outward unit normal at (or near) the surface point `p`.
    fn normal(&self, p: &Point3<f64>) -> Vector3<f64> {
        let g = self.gradient(p);
        let n = g.norm();
        if n > 0.0 { g / n } else { Vector3::z() }
    }

    /// The surface point reached from `p` by Newton steps along the gradient (the closest
    /// surface point when `p` is within a few millimetres of the surface).
    fn project_to_surface(&self, p: &Point3<f64>) -> Point3<f64> {
        let mut q = *p;
        for _ in 0..8 {
            let d = self.sdf_m(&q);
            if d.abs() < 1e-10 {
                break;
            }
            let g = self.gradient(&q);
            let g2 = g.norm_squared();
            if g2 < 1e-12 {
                break;
            }
            q -= g * (d / g2);
        }
        q
    }
}

/// A reference to a shape is the same shape (so code can own or borrow its bone).
impl<T: BoneShape + ?Sized> BoneShape for &T {
    fn kind(&self) -> Bone {
        (**self).kind()
    }
    #[inline]
    fn sdf_m(&self, p: &Point3<f64>) -> f64 {
        (**self).sdf_m(p)
    }
    fn bounds_m(&self) -> (Point3<f64>, Point3<f64>) {
        (**self).bounds_m()
    }
    fn region(&self, p: &Point3<f64>) -> u8 {
        (**self).region(p)
    }
    fn landmarks(&self) -> &[Landmark; 4] {
        (**self).landmarks()
    }
    fn fiducials_m(&self) -> &[Point3<f64>; 5] {
        (**self).fiducials_m()
    }
}

/// Either bone, for code that picks one at run time (`--bone femur|tibia`).
// Both variants are about 1 KiB of primitives; boxing would only add an indirection to every
// SDF evaluation.
#[allow(clippy::large_enum_variant)]
#[derive(Debug, Clone)]
pub enum Anatomy {
    /// A distal femur.
    Femur(Femur),
    /// A proximal tibia.
    Tibia(Tibia),
}

impl Anatomy {
    /// The adult model of the given bone, right knee.
    pub fn adult(kind: Bone) -> Self {
        match kind {
            Bone::Femur => Anatomy::Femur(Femur::adult()),
            Bone::Tibia => Anatomy::Tibia(Tibia::adult()),
        }
    }

    /// A bone of the given kind, width (femur: epicondylar; tibia: plateau), length and side.
    pub fn with_size(kind: Bone, width_m: f64, length_m: f64, side: Side) -> Self {
        match kind {
            Bone::Femur => Anatomy::Femur(Femur::new(FemurParams {
                epicondylar_width_m: width_m,
                length_m,
                side,
            })),
            Bone::Tibia => Anatomy::Tibia(Tibia::new(TibiaParams {
                plateau_width_m: width_m,
                length_m,
                side,
            })),
        }
    }
}

impl BoneShape for Anatomy {
    fn kind(&self) -> Bone {
        match self {
            Anatomy::Femur(b) => b.kind(),
            Anatomy::Tibia(b) => b.kind(),
        }
    }
    #[inline]
    fn sdf_m(&self, p: &Point3<f64>) -> f64 {
        match self {
            Anatomy::Femur(b) => b.sdf_m(p),
            Anatomy::Tibia(b) => b.sdf_m(p),
        }
    }
    fn bounds_m(&self) -> (Point3<f64>, Point3<f64>) {
        match self {
            Anatomy::Femur(b) => b.bounds_m(),
            Anatomy::Tibia(b) => b.bounds_m(),
        }
    }
    fn region(&self, p: &Point3<f64>) -> u8 {
        match self {
            Anatomy::Femur(b) => b.region(p),
            Anatomy::Tibia(b) => b.region(p),
        }
    }
    fn landmarks(&self) -> &[Landmark; 4] {
        match self {
            Anatomy::Femur(b) => b.landmarks(),
            Anatomy::Tibia(b) => b.landmarks(),
        }
    }
    fn fiducials_m(&self) -> &[Point3<f64>; 5] {
        match self {
            Anatomy::Femur(b) => b.fiducials_m(),
            Anatomy::Tibia(b) => b.fiducials_m(),
        }
    }
}

/// How three-dimensional four points are, as the paper asks of the preregistration landmarks.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Tetrahedrality {
    /// Volume of the tetrahedron over that of the regular tetrahedron with the same RMS edge
    /// length: 1 for a regular tetrahedron, 0 for coplanar points.
    pub volume_ratio: f64,
    /// Smallest over largest singular value of the centred points (1 regular, 0 coplanar).
    pub singular_ratio: f64,
}

/// Measures how close four points are to a regular tetrahedron (see [`Tetrahedrality`]).
pub fn tetrahedrality(p: &[Point3<f64>; 4]) -> Tetrahedrality {
    let vol = ((p[1] - p[0]).cross(&(p[2] - p[0])))
        .dot(&(p[3] - p[0]))
        .abs()
        / 6.0;
    let mut e2 = 0.0;
    for i in 0..4 {
        for j in (i + 1)..4 {
            e2 += (p[i] - p[j]).norm_squared();
        }
    }
    let l = (e2 / 6.0).sqrt();
    let regular = l * l * l / (6.0 * std::f64::consts::SQRT_2);
    let c = (p[0].coords + p[1].coords + p[2].coords + p[3].coords) / 4.0;
    let mut m = nalgebra::Matrix3::zeros();
    for q in p {
        let d = q.coords - c;
        m += d * d.transpose();
    }
    let ev = m.symmetric_eigenvalues();
    let (lo, hi) = (ev.min().max(0.0), ev.max());
    Tetrahedrality {
        volume_ratio: if regular > 0.0 { vol / regular } else { 0.0 },
        singular_ratio: if hi > 0.0 { (lo / hi).sqrt() } else { 0.0 },
    }
}

/// Maps CT metres into the design frame of a bone (millimetres of the nominal right-knee
/// design) and back: a uniform scale and, for a left knee, a mirror of x. Both preserve
/// distances up to the scale, so design distances times [`Design::m_per_unit`] are metres.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Design {
    unit_per_m: f64,
    m_per_unit: f64,
    mirror: f64,
}

impl Design {
    /// `scale` is the bone's size relative to the nominal design (1 = adult).
    pub(crate) fn new(scale: f64, side: Side) -> Self {
        let m_per_unit = 1e-3 * scale;
        Self {
            unit_per_m: 1.0 / m_per_unit,
            m_per_unit,
            mirror: if side == Side::Left { -1.0 } else { 1.0 },
        }
    }

    #[inline]
    pub(crate) fn to_design(self, p: &Point3<f64>) -> Vector3<f64> {
        Vector3::new(p.x * self.mirror, p.y, p.z) * self.unit_per_m
    }

    #[inline]
    pub(crate) fn to_ct(self, q: &Vector3<f64>) -> Point3<f64> {
        Point3::new(q.x * self.mirror, q.y, q.z) * self.m_per_unit
    }

    /// Metres per design unit.
    #[inline]
    pub(crate) fn m_per_unit(self) -> f64 {
        self.m_per_unit
    }

    /// The CT box of a design box (mirroring swaps the x bounds).
    pub(crate) fn bounds(self, lo: Vector3<f64>, hi: Vector3<f64>) -> (Point3<f64>, Point3<f64>) {
        let a = self.to_ct(&lo);
        let b = self.to_ct(&hi);
        (
            Point3::new(a.x.min(b.x), a.y.min(b.y), a.z.min(b.z)),
            Point3::new(a.x.max(b.x), a.y.max(b.y), a.z.max(b.z)),
        )
    }
}

/// Newton projection onto the zero set of a design-frame field (used at construction to put
/// landmarks and fiducials exactly on the surface).
pub(crate) fn project_design(f: &dyn Fn(&Vector3<f64>) -> f64, p: Vector3<f64>) -> Vector3<f64> {
    let grad = |q: &Vector3<f64>| {
        const H: f64 = 1e-5;
        Vector3::new(
            f(&(q + Vector3::x() * H)) - f(&(q - Vector3::x() * H)),
            f(&(q + Vector3::y() * H)) - f(&(q - Vector3::y() * H)),
            f(&(q + Vector3::z() * H)) - f(&(q - Vector3::z() * H)),
        ) / (2.0 * H)
    };
    let mut q = p;
    for _ in 0..50 {
        let d = f(&q);
        if d.abs() < 1e-9 {
            break;
        }
        let g = grad(&q);
        q -= g * (d / g.norm_squared().max(1e-12));
    }
    q
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn regular_tetrahedron_scores_one_and_coplanar_zero() {
        let reg = [
            Point3::new(1.0, 1.0, 1.0),
            Point3::new(1.0, -1.0, -1.0),
            Point3::new(-1.0, 1.0, -1.0),
            Point3::new(-1.0, -1.0, 1.0),
        ];
        let t = tetrahedrality(&reg);
        assert!((t.volume_ratio - 1.0).abs() < 1e-12);
        assert!((t.singular_ratio - 1.0).abs() < 1e-9);
        let flat = [
            Point3::new(0.0, 0.0, 0.0),
            Point3::new(1.0, 0.0, 0.0),
            Point3::new(0.0, 1.0, 0.0),
            Point3::new(1.0, 1.0, 0.0),
        ];
        let t = tetrahedrality(&flat);
        assert!(t.volume_ratio.abs() < 1e-12 && t.singular_ratio < 1e-6);
    }

    #[test]
    fn design_frame_round_trips_and_mirrors() {
        let d = Design::new(1.2, Side::Left);
        let p = Point3::new(0.01, -0.02, 0.03);
        let q = d.to_design(&p);
        assert!((q.x + 10.0 / 1.2).abs() < 1e-9);
        assert!((d.to_ct(&q) - p).norm() < 1e-15);
    }
}
