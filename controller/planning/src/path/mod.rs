//! From a resection plan and the bone model to the tool motion the loop samples: milling
//! passes per plane (CT frame), the toolpath with transits between planes, the reachability
//! check through the arm's inverse kinematics, time parameterisation under the feed, rapid and
//! joint limits, and the allocation-free sampler the 1 kHz loop calls.
//!
//! Pipeline ([`plan_trajectory`]): [`passes::plane_passes`] for each plane →
//! [`toolpath::assemble`] (tool orientation per plane, transits over a sphere around the
//! bone) → [`reach`] (one arm configuration and a tool spin per plane, every waypoint checked
//! inside the limits with margin, away from singularities, no configuration change) →
//! [`Trajectory`] (trapezoidal profiles per straight segment, rest to rest).
//!
//! # The loop's calls
//!
//! ```no_run
//! # use planning::path::{Trajectory, Cursor};
//! # use kinematics::{IkOptions, Puma560};
//! # fn run(traj: &Trajectory, arm: &Puma560, mut q: [f64; 6]) {
//! let mut cursor = Cursor::default();
//! let opts = IkOptions { config: Some(traj.config()), ..IkOptions::default() };
//! let (dt, mut s) = (0.001, 0.0);
//! loop {
//!     let scale = 1.0; // from the safety gate: slow down when < 1
//!     s += dt * scale;
//!     let sample = traj.sample(&mut cursor, s); // O(1) amortised, no allocation
//!     let setpoint = arm.ik_nearest(&sample.robot_from_tool, &q, &opts);
//!     // … gate, command; sample.kind / plane / layer / pass / feed_m_s for the gate and logs
//! #   q = setpoint.map(|r| r.q_rad).unwrap_or(q);
//!     if sample.finished { break; }
//! }
//! # }
//! ```

pub mod joint_move;
pub mod passes;
mod profile;
mod raster;
pub mod reach;
pub mod svg;
pub mod toolpath;
mod track;
mod trajectory;

pub use joint_move::JointMove;
pub use passes::{PlanePasses, layering};
pub use profile::Trapezoid;
pub use reach::{ReachOptions, ReachReason};
pub use trajectory::{Cursor, PlaneSummary, Sample, Samples, Segment, Trajectory};

use nalgebra::{Isometry3, Point3, UnitQuaternion};

use crate::plan::Plan;
use kinematics::Puma560;

/// What a segment of the path does.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum SegmentKind {
    /// Move in the air at rapid speed (above the slab, or a transit between planes).
    Rapid,
    /// Descent from the rapid height to just above the material.
    Approach,
    /// Into the material, along the tool axis, at plunge feed.
    Plunge,
    /// Cutting at feed, in the layer.
    Cut,
    /// Out of the material at plunge feed.
    Lift,
    /// Up to the rapid height, or out to the transit sphere.
    Retract,
}

impl SegmentKind {
    /// Lower-case name (`"cut"`), as in passes.json.
    pub fn name(self) -> &'static str {
        match self {
            SegmentKind::Rapid => "rapid",
            SegmentKind::Approach => "approach",
            SegmentKind::Plunge => "plunge",
            SegmentKind::Cut => "cut",
            SegmentKind::Lift => "lift",
            SegmentKind::Retract => "retract",
        }
    }

    /// True for the kinds that move through bone (plunge, cut, lift).
    pub fn in_material(self) -> bool {
        matches!(
            self,
            SegmentKind::Plunge | SegmentKind::Cut | SegmentKind::Lift
        )
    }
}

/// One straight move of the tool centre, before timing. Positions and tool orientations
/// (`frame_from_tool` rotations) are in the CT frame in a toolpath, in the robot frame in a
/// trajectory.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Move {
    /// What it does.
    pub kind: SegmentKind,
    /// Plane index in the plan.
    pub plane: usize,
    /// Layer index, 0 at the top.
    pub layer: usize,
    /// Pass index within the layer.
    pub pass: usize,
    /// Start of the tool centre, m.
    pub from: Point3<f64>,
    /// End of the tool centre, m.
    pub to: Point3<f64>,
    /// Tool orientation at the start.
    pub from_rot: UnitQuaternion<f64>,
    /// Tool orientation at the end (slerped along the move).
    pub to_rot: UnitQuaternion<f64>,
    /// Nominal speed of the tool centre, m/s (feed for cuts).
    pub speed_m_s: f64,
}

impl Move {
    /// A move at constant (identity, until assigned) orientation.
    pub fn new(
        kind: SegmentKind,
        plane: usize,
        layer: usize,
        pass: usize,
        from: Point3<f64>,
        to: Point3<f64>,
        speed_m_s: f64,
    ) -> Self {
        Move {
            kind,
            plane,
            layer,
            pass,
            from,
            to,
            from_rot: UnitQuaternion::identity(),
            to_rot: UnitQuaternion::identity(),
            speed_m_s,
        }
    }

    /// Length of the tool centre's path, m.
    pub fn length_m(&self) -> f64 {
        (self.to - self.from).norm()
    }

    /// The move mapped through `b_from_a`.
    pub fn transformed(&self, b_from_a: &Isometry3<f64>) -> Move {
        Move {
            from: b_from_a * self.from,
            to: b_from_a * self.to,
            from_rot: b_from_a.rotation * self.from_rot,
            to_rot: b_from_a.rotation * self.to_rot,
            ..*self
        }
    }
}

/// Why a plan could not be turned into a trajectory. Planning happens before any motion, so
/// these carry names and CT coordinates for the surgeon.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum PathError {
    /// The plane has no bone above it inside its boundary (wrong point, flipped normal, or a
    /// model in another frame).
    #[error("plane \"{plane}\": no bone stands above the plane inside its boundary")]
    NoBone {
        /// Plane name.
        plane: String,
    },
    /// No arm configuration and tool spin reach all of a plane's key points.
    #[error("plane \"{plane}\": no arm configuration reaches it at this placement ({reason})")]
    NoConfiguration {
        /// Plane name.
        plane: String,
        /// The first failure of the best candidate.
        reason: ReachReason,
    },
    /// The first waypoint that fails the reachability check.
    #[error(
        "plane \"{plane}\" layer {layer} pass {pass} ({kind}) at CT ({:.1}, {:.1}, {:.1}) mm: {reason}",
        point_ct_mm[0], point_ct_mm[1], point_ct_mm[2], kind = kind.name()
    )]
    Unreachable {
        /// Plane name.
        plane: String,
        /// Layer index.
        layer: usize,
        /// Pass index.
        pass: usize,
        /// Segment kind.
        kind: SegmentKind,
        /// The failing waypoint, CT frame, mm.
        point_ct_mm: [f64; 3],
        /// Why.
        reason: ReachReason,
    },
    /// The bone model is empty.
    #[error("the bone model has no points")]
    EmptyModel,
}

/// A planned resection: the toolpath in CT, the checked and timed trajectory in the robot
/// frame, and the per-plane summary.
#[derive(Debug, Clone)]
pub struct Planned {
    /// Passes per plane (CT frame).
    pub passes: Vec<PlanePasses>,
    /// The trajectory the loop samples.
    pub trajectory: Trajectory,
}

/// Plans the passes of every plane over the bone model (CT, m), places them with
/// `robot_from_ct`, checks them reachable and times them for `arm` (its tool is replaced by the
/// plan's).
pub fn plan_trajectory(
    plan: &Plan,
    bone: &[Point3<f64>],
    robot_from_ct: &Isometry3<f64>,
    arm: &Puma560,
    opts: &ReachOptions,
) -> Result<Planned, PathError> {
    if bone.is_empty() {
        return Err(PathError::EmptyModel);
    }
    let arm = arm.with_tool(plan.tool.flange_from_tool);
    let passes = plan
        .planes
        .iter()
        .enumerate()
        .map(|(i, p)| passes::plane_passes(i, p, &plan.tool, &plan.cutting, bone))
        .collect::<Result<Vec<_>, _>>()?;
    let choice = reach::choose(plan, &passes, robot_from_ct, &arm, opts)?;
    let moves = toolpath::assemble(plan, &passes, &choice.rotations, bone);
    let mut trajectory =
        reach::check_and_time(plan, &moves, robot_from_ct, &arm, choice.config, opts)?;
    for (s, (pp, spin)) in trajectory
        .planes
        .iter_mut()
        .zip(passes.iter().zip(&choice.spins))
    {
        s.layers_m = pp.layers_m.clone();
        s.tool_spin_rad = *spin;
    }
    Ok(Planned { passes, trajectory })
}
