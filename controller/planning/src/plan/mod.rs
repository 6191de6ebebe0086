//! Resection plans: what the surgeon planned on the CT model (the bone, its model file, the
//! resection planes with their boundary polygons, the tool, the cutting parameters), loaded
//! from TOML (millimetres and degrees) into plain SI types in the CT frame, and validated.
//!
//! The types are plain and public so that the safety gate (active constraint: a plane's point,
//! outward normal and boundary polygon) and the simulator (cut evaluation) use them as they
//! are. Every plane carries an in-plane orthonormal basis `(u, v)` with `u × v = n`, so its
//! polygon is stored in 2-D plane coordinates; [`Plane::transformed`] moves a plane into
//! another frame (the robot's, through `robot_from_ct`) keeping those coordinates.
//!
//! The file format is documented, with an annotated example, in `docs/plan.md`.

mod consistency;
mod error;
mod file;
mod geometry;
mod validate;

pub use error::PlanError;
pub use file::{matrix_mm_to_isometry, read_registration};
pub use geometry::{plane_basis, point_in_polygon, polygon_area};
pub use validate::{LAYER_RANGE_M, MAX_SCALLOP_M, default_placement};

use std::path::PathBuf;

use nalgebra::{Isometry3, Point2, Point3, Unit, Vector3};

/// The bone a plan cuts: the workspace's one bone type.
pub use wire::Bone;

/// Which resection a plane is; the validation of chamfer angles uses it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PlaneKind {
    /// Femoral distal cut.
    Distal,
    /// Femoral anterior cut.
    Anterior,
    /// Femoral posterior cut.
    Posterior,
    /// Femoral anterior chamfer (between anterior and distal).
    AnteriorChamfer,
    /// Femoral posterior chamfer (between posterior and distal).
    PosteriorChamfer,
    /// Tibial plateau cut.
    Tibial,
    /// Any other planar cut.
    Other,
}

impl PlaneKind {
    /// The kind a plane name implies: `distal`, `anterior`, `posterior`, `anterior_chamfer`,
    /// `posterior_chamfer`, `tibial` (or `tibia`); anything else is [`PlaneKind::Other`].
    pub fn from_name(name: &str) -> PlaneKind {
        match name {
            "distal" => PlaneKind::Distal,
            "anterior" => PlaneKind::Anterior,
            "posterior" => PlaneKind::Posterior,
            "anterior_chamfer" => PlaneKind::AnteriorChamfer,
            "posterior_chamfer" => PlaneKind::PosteriorChamfer,
            "tibial" | "tibia" => PlaneKind::Tibial,
            _ => PlaneKind::Other,
        }
    }
}

/// One planned resection plane, in the frame its points are given in (CT as loaded).
#[derive(Debug, Clone, PartialEq)]
pub struct Plane {
    /// Name from the plan (`"distal"`, …), unique within the plan.
    pub name: String,
    /// Which resection it is.
    pub kind: PlaneKind,
    /// A point on the plane, m.
    pub point: Point3<f64>,
    /// Unit normal pointing out of the bone that stays, into the material to remove.
    pub normal: Unit<Vector3<f64>>,
    /// First in-plane axis (the raster direction before `raster_angle_rad`).
    pub u: Unit<Vector3<f64>>,
    /// Second in-plane axis, `v = n × u`.
    pub v: Unit<Vector3<f64>>,
    /// The cut's boundary polygon in plane coordinates `(u, v)` about `point`, m,
    /// counter-clockwise seen from the normal's side.
    pub polygon: Vec<Point2<f64>>,
    /// The tool axis for this plane, unit, from the burr toward the spindle (the tool's
    /// approach direction is its opposite). Defaults to the normal.
    pub tool_axis: Unit<Vector3<f64>>,
    /// Rotation of the tool about its axis, rad; `None` lets the planner choose the most
    /// dexterous one.
    pub tool_spin_rad: Option<f64>,
    /// Direction of the raster passes in the plane, from `u` toward `v`, rad.
    pub raster_angle_rad: f64,
}

impl Plane {
    /// Plane coordinates `(u, v)` of the projection of `p`.
    pub fn to_plane(&self, p: &Point3<f64>) -> Point2<f64> {
        let d = p - self.point;
        Point2::new(d.dot(&self.u), d.dot(&self.v))
    }

    /// The point of the plane at plane coordinates `uv`, lifted `h` along the normal.
    pub fn from_plane(&self, uv: &Point2<f64>, h: f64) -> Point3<f64> {
        self.point
            + self.u.into_inner() * uv.x
            + self.v.into_inner() * uv.y
            + self.normal.into_inner() * h
    }

    /// Signed distance of `p` from the plane, positive on the side of the material to remove.
    pub fn height(&self, p: &Point3<f64>) -> f64 {
        (p - self.point).dot(&self.normal)
    }

    /// True when the projection of `p` lies inside the boundary polygon.
    pub fn contains(&self, p: &Point3<f64>) -> bool {
        point_in_polygon(&self.to_plane(p), &self.polygon)
    }

    /// The same plane expressed in another frame: `b_from_a` maps this plane's frame `a` into
    /// `b`. Plane coordinates of the polygon are unchanged (the basis moves with it).
    pub fn transformed(&self, b_from_a: &Isometry3<f64>) -> Plane {
        let r = b_from_a.rotation;
        Plane {
            point: b_from_a * self.point,
            normal: Unit::new_unchecked(r * self.normal.into_inner()),
            u: Unit::new_unchecked(r * self.u.into_inner()),
            v: Unit::new_unchecked(r * self.v.into_inner()),
            tool_axis: Unit::new_unchecked(r * self.tool_axis.into_inner()),
            ..self.clone()
        }
    }

    /// The safety gate's active constraint for this plane (give it the plane in the robot
    /// frame, [`Plane::transformed`] or `Trajectory::planes_robot`): point, normal, basis and
    /// boundary polygon as they are.
    pub fn cut_constraint(
        &self,
        registration_id: u64,
    ) -> Result<safety::CutConstraint, safety::SafetyError> {
        let boundary: Vec<nalgebra::Vector2<f64>> = self.polygon.iter().map(|p| p.coords).collect();
        safety::CutConstraint::new(
            self.point.coords,
            self.normal.into_inner(),
            self.u.into_inner(),
            &boundary,
            registration_id,
        )
    }

    /// The polygon's vertices as 3-D points of the plane.
    pub fn polygon_points(&self) -> impl Iterator<Item = Point3<f64>> + '_ {
        self.polygon.iter().map(|uv| self.from_plane(uv, 0.0))
    }
}

/// The cutter's shape.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ToolKind {
    /// Spherical burr; the tool centre point is the sphere's centre.
    BallBurr,
    /// Flat end mill; the tool centre point is the centre of its end face.
    FlatEndMill,
}

/// The milling tool.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Tool {
    /// Ball burr or flat end mill.
    pub kind: ToolKind,
    /// Cutter radius, m.
    pub radius_m: f64,
    /// Cutting length along the axis, m (a ball burr's is its diameter).
    pub length_m: f64,
    /// The tool centre point on the flange: `flange_from_tool`. Its z axis is the tool's
    /// approach direction (out of the flange, toward the bone).
    pub flange_from_tool: Isometry3<f64>,
}

impl Tool {
    /// Height of the tool centre point above the bottom of the cut it makes: the radius for a
    /// ball (its centre rides one radius above the surface it leaves), zero for a flat mill.
    pub fn tcp_height_m(&self) -> f64 {
        match self.kind {
            ToolKind::BallBurr => self.radius_m,
            ToolKind::FlatEndMill => 0.0,
        }
    }

    /// Scallop height a raster of `stepover_m` leaves on a plane, m (zero for a flat mill,
    /// whose end face leaves it flat as long as passes overlap).
    pub fn scallop_m(&self, stepover_m: f64) -> f64 {
        match self.kind {
            ToolKind::BallBurr => {
                let r = self.radius_m;
                let h = stepover_m / 2.0;
                if h >= r {
                    r
                } else {
                    r - (r * r - h * h).sqrt()
                }
            }
            ToolKind::FlatEndMill => 0.0,
        }
    }
}

/// Cutting parameters.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Cutting {
    /// Nominal layer thickness, m (2–3 mm unless forced); layers of a plane are equal.
    pub layer_thickness_m: f64,
    /// The layer thickness was forced outside 2–3 mm: layers are at most that thick, and the
    /// 2–3 mm range is not imposed.
    pub forced_layer_thickness: bool,
    /// Stepover between raster passes of roughing layers, m.
    pub rough_stepover_m: f64,
    /// Stepover of the finishing layer (the one on the plane), m.
    pub finish_stepover_m: f64,
    /// Cutting feed, m/s.
    pub feed_m_s: f64,
    /// Feed when plunging into or lifting out of material, m/s.
    pub plunge_feed_m_s: f64,
    /// Speed of moves in the air, m/s.
    pub rapid_m_s: f64,
    /// Tool tip acceleration limit, m/s² (the joint limits may lower it).
    pub acceleration_m_s2: f64,
    /// Height of rapid moves above the highest bone near the plane, m.
    pub clearance_m: f64,
    /// Where an approach ends and the plunge begins: this far above the material, m.
    pub approach_m: f64,
    /// Added above the highest bone inside the polygon before layering, m.
    pub margin_m: f64,
}

/// The most files a plan's `registration_models` may name.
pub const MAX_REGISTRATION_MODELS: usize = 3;

/// A validated resection plan, SI units, CT frame.
#[derive(Debug, Clone, PartialEq)]
pub struct Plan {
    /// The file it was read from (for messages).
    pub source: PathBuf,
    /// The bone it cuts.
    pub bone: Bone,
    /// The bone model (PLY/STL/XYZ), resolved against the plan file's folder: the model the
    /// plan was made on and the passes are planned over.
    pub model: PathBuf,
    /// Further files of the same CT model, in the same CT frame, that a registration may have
    /// been computed on (the surface mesh of the contour points), resolved like `model`. A
    /// registration of any other file is refused.
    pub registration_models: Vec<PathBuf>,
    /// Where the CT frame sits in front of the arm when no registration is given.
    pub default_robot_from_ct: Isometry3<f64>,
    /// The milling tool.
    pub tool: Tool,
    /// Cutting parameters.
    pub cutting: Cutting,
    /// The planes, in the order they are cut.
    pub planes: Vec<Plane>,
}

impl Plan {
    /// Reads and validates a plan file.
    pub fn load(path: impl AsRef<std::path::Path>) -> Result<Plan, PlanError> {
        file::load(path.as_ref())
    }

    /// Parses and validates plan text; `source` names it in messages and anchors the model
    /// path.
    pub fn from_toml(text: &str, source: impl AsRef<std::path::Path>) -> Result<Plan, PlanError> {
        file::parse(text, source.as_ref())
    }

    /// The plane of a name.
    pub fn plane(&self, name: &str) -> Option<&Plane> {
        self.planes.iter().find(|p| p.name == name)
    }
}
