//! The job: what the loop executes for each bone — the plan, the model points, and the
//! trajectory planned for a particular registration.
//!
//! Planning allocates and takes milliseconds, so it never runs in the loop: a planner thread
//! (or, in `tka-sim cut`, the set-up code before the loop starts) turns a plan and a
//! `robot_from_ct` into a [`PlannedBone`] and hands it to the loop through a bounded channel.
//! The loop swaps it in and sends the one it replaces back, so that freeing it happens off the
//! real-time thread too.

use std::sync::Arc;

use nalgebra::{Isometry3, Point3, Vector2};
use safety::{BoneVolume, CutConstraint};
use wire::{Bone, ModelId, model_identity};

use crate::kinematics::Puma560;
use crate::path::{ReachOptions, Trajectory, plan_trajectory};
use crate::plan::Plan;

/// Reads a bone model file's points (CT frame, m). The loop's crate parses no mesh format: the
/// executable hands it the reader (`registration::io::read_model_points`: PLY, STL, CSV, XYZ).
pub type ReadModel = fn(&std::path::Path) -> Result<Vec<Point3<f64>>, String>;

/// A bone's plan and model, loaded once at start-up.
#[derive(Debug, Clone)]
pub struct BonePlan {
    /// The validated plan (CT frame, SI).
    pub plan: Plan,
    /// The bone model's points (CT frame, m), for planning the passes.
    pub model_m: Arc<Vec<Point3<f64>>>,
    /// The identities ([`model_identity`]: SHA-256 of the file's bytes) of the plan's model and
    /// of its `registration_models`, in that order: a registration of this bone must carry
    /// one of them.
    pub models: Vec<ModelId>,
}

impl BonePlan {
    /// Loads a plan and its bone model (with `read_model`), and takes the identity of every
    /// model file it names.
    pub fn load(
        path: &std::path::Path,
        read_model: ReadModel,
    ) -> Result<BonePlan, crate::app::AppError> {
        let plan = Plan::load(path).map_err(|e| crate::app::AppError::Plan(e.to_string()))?;
        let model = read_model(&plan.model).map_err(|e| {
            crate::app::AppError::Plan(format!(
                "{}: model {}: {e}",
                path.display(),
                plan.model.display()
            ))
        })?;
        let models = std::iter::once(&plan.model)
            .chain(&plan.registration_models)
            .map(|m| {
                model_identity(m).map_err(|e| {
                    crate::app::AppError::Plan(format!("{}: model: {e}", path.display()))
                })
            })
            .collect::<Result<Vec<_>, _>>()?;
        Ok(BonePlan {
            plan,
            model_m: Arc::new(model),
            models,
        })
    }

    /// What a registration of this bone must be of (for [`crate::app::Controller::new`]).
    pub fn binding(&self) -> crate::registration_intake::BoneBinding {
        let mut models = heapless::Vec::new();
        for m in &self.models {
            // The plan validator caps the files at the binding's capacity.
            let _ = models.push(*m);
        }
        crate::registration_intake::BoneBinding {
            bone: self.bone(),
            models,
        }
    }

    /// The identity of the model the plan was made on (its `model`).
    pub fn model_id(&self) -> ModelId {
        self.models.first().copied().unwrap_or_default()
    }

    /// The bone.
    pub fn bone(&self) -> Bone {
        self.plan.bone
    }
}

/// How far a bone's volume reaches beyond its model's points, m: the largest predicted target
/// registration error the gate accepts (1 mm), which also covers the true surface between the
/// model's contours (1 mm slices, points 1 mm apart along them: under 0.1 mm of bulge).
pub const BONE_VOLUME_MARGIN_M: f64 = 0.001;

/// A trajectory planned for one registration, with the cut constraints it is cut under.
#[derive(Debug)]
pub struct PlannedBone {
    /// The bone.
    pub bone: Bone,
    /// Identity of the registration it was planned for ([`wire::ValidRegistration::id`];
    /// 0: the plan's default placement).
    pub registration_id: u64,
    /// The registration's `robot_from_ct`.
    pub robot_from_ct: Isometry3<f64>,
    /// The timed trajectory in the robot frame.
    pub trajectory: Trajectory,
    /// Per plane, the active constraint in the robot frame.
    pub constraints: Vec<CutConstraint>,
    /// The bone's volume in the robot frame (its model's 26-DOP grown by
    /// [`BONE_VOLUME_MARGIN_M`], placed by the registration), the planned cuts excepted: what
    /// the gate keeps the burr out of outside cutting.
    pub volume: BoneVolume,
}

/// The volume of a bone model (CT frame) as the gate keeps the burr out of it: the 26-DOP of
/// the points grown by [`BONE_VOLUME_MARGIN_M`], placed by `robot_from_ct`, with the planned
/// cuts (`constraints`, robot frame) excepted.
pub fn bone_volume(
    model_ct_m: &[Point3<f64>],
    robot_from_ct: &Isometry3<f64>,
    constraints: &[CutConstraint],
) -> Result<BoneVolume, safety::SafetyError> {
    BoneVolume::bounding(model_ct_m.iter().map(|p| p.coords), BONE_VOLUME_MARGIN_M)?
        .transformed(robot_from_ct)
        .with_removable(constraints)
}

/// Why a bone could not be planned.
#[derive(Debug, Clone, PartialEq)]
pub struct PlanFailure {
    /// The bone.
    pub bone: Bone,
    /// Identity of the registration it was tried for.
    pub registration_id: u64,
    /// What failed (the first unreachable waypoint in CT mm, a bad plane, …).
    pub message: String,
}

/// Plans one bone for the registration `registration_id` at `robot_from_ct`: passes,
/// reachability, timing, constraints (which carry the identity for the gate's check).
pub fn plan_bone(
    bone_plan: &BonePlan,
    arm: &Puma560,
    robot_from_ct: &Isometry3<f64>,
    registration_id: u64,
) -> Result<PlannedBone, PlanFailure> {
    let fail = |message: String| PlanFailure {
        bone: bone_plan.bone(),
        registration_id,
        message,
    };
    // Timed against the gate's joint speeds, not the arm's, so the gate never has to slow
    // the path down.
    let planned = plan_trajectory(
        &bone_plan.plan,
        &bone_plan.model_m,
        robot_from_ct,
        &(*arm).with_limits(crate::app::gated_limits(arm)),
        &ReachOptions::default(),
    )
    .map_err(|e| fail(e.to_string()))?;
    let constraints = planned
        .trajectory
        .planes_robot()
        .iter()
        .map(|p| {
            p.cut_constraint(registration_id)
                .map_err(|e| fail(format!("plane \"{}\": {e}", p.name)))
        })
        .collect::<Result<Vec<_>, _>>()?;
    let volume = bone_volume(&bone_plan.model_m, robot_from_ct, &constraints)
        .map_err(|e| fail(format!("bone volume: {e}")))?;
    Ok(PlannedBone {
        bone: bone_plan.bone(),
        registration_id,
        robot_from_ct: *robot_from_ct,
        trajectory: planned.trajectory,
        constraints,
        volume,
    })
}

/// The centre of each plane's boundary polygon, CT frame, m: where the predicted target
/// registration error matters.
pub fn plane_centres_ct(plan: &Plan) -> Vec<Point3<f64>> {
    plan.planes
        .iter()
        .map(|p| {
            let n = p.polygon.len().max(1) as f64;
            let c = p.polygon.iter().fold(Vector2::zeros(), |a, q| a + q.coords) / n;
            p.from_plane(&nalgebra::Point2::from(c), 0.0)
        })
        .collect()
}
