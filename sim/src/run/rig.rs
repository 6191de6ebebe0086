//! Setting a simulated operating room up: the plans, the true bones as voxel grids, the
//! simulated arm and wrist sensor in one world, on simulated time.
//!
//! [`Theatre::load`] does the slow part once (planning, voxelising the bones: about half a
//! second per bone); [`Theatre::instantiate`] makes a fresh world for one run (the bones copied
//! and placed at their true poses, seeded arm and sensor), cheap enough to repeat 50 times.

use std::path::Path;

use controller::app::{BonePlan, ControllerConfig, Wiring};
use controller::kinematics::Puma560;
use nalgebra::Isometry3;

use crate::arm::{SimArm, SimArmParams};
use crate::bone::{Anatomy, Bone};
use crate::cutting::{
    BoneParams, Cutter, ForceParams, MotionScript, SharedWorld, VoxelBone, World,
};
use crate::error::Error;
use crate::ft::{FtParams, SimForceSensor};
use crate::monitor::{MonitorParams, SimBoneMonitor};

/// One bone of the job: its plan and its true shape as voxels (at the plan's default pose).
#[derive(Debug, Clone)]
pub struct TheatreBone {
    /// Plan and model points.
    pub plan: BonePlan,
    /// The synthetic bone the model was made from.
    pub shape: Anatomy,
    /// Its voxel grid and the planes' height maps.
    pub voxels: VoxelBone,
}

impl TheatreBone {
    /// The bone.
    pub fn bone(&self) -> Bone {
        self.plan.bone()
    }
}

/// Options of the simulated hardware.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct HardwareParams {
    /// Voxel grid of the bones.
    pub bone: BoneParams,
    /// Cutting and contact forces.
    pub force: ForceParams,
    /// The arm's servo model and link.
    pub arm: SimArmParams,
    /// The wrist sensor.
    pub ft: FtParams,
    /// The bone-motion monitor (off by default).
    pub monitor: MonitorParams,
    /// What the bones do during a run (slips, creep, fixation; `None`: they stay put).
    pub bone_motion: Option<MotionScript>,
}

/// Everything that stays the same across runs.
#[derive(Debug, Clone)]
pub struct Theatre {
    /// The bones, in the order they are cut.
    pub bones: Vec<TheatreBone>,
    /// The arm model with the plans' tool.
    pub arm: Puma560,
    /// The controller's configuration.
    pub config: ControllerConfig,
    /// The simulated hardware's parameters.
    pub hardware: HardwareParams,
}

/// One run's world.
#[derive(Debug)]
pub struct Stage {
    /// Bones, burr and forces.
    pub world: SharedWorld,
    /// The simulated arm.
    pub arm: SimArm<Puma560>,
    /// The simulated wrist sensor.
    pub ft: SimForceSensor,
    /// The simulated bone-motion monitor (watching nothing unless the hardware has one).
    pub monitor: SimBoneMonitor,
}

impl Theatre {
    /// Loads the plans and voxelises their bones.
    pub fn load(
        plan_files: &[&Path],
        rate_hz: f64,
        hardware: HardwareParams,
    ) -> Result<Theatre, Error> {
        let plans = plan_files
            .iter()
            .map(|f| BonePlan::load(f, registration::io::read_model_points))
            .collect::<Result<Vec<_>, _>>()
            .map_err(|e| Error::Setup(e.to_string()))?;
        let Wiring { arm, config, .. } =
            Wiring::for_plans(&plans, rate_hz).map_err(|e| Error::Setup(e.to_string()))?;
        let mut bones = Vec::new();
        for plan in plans {
            let shape = Anatomy::adult(plan.bone());
            let voxels = VoxelBone::for_plan(
                &shape,
                &plan.plan,
                plan.plan.default_robot_from_ct,
                &hardware.bone,
            )?;
            bones.push(TheatreBone {
                plan,
                shape,
                voxels,
            });
        }
        Ok(Theatre {
            bones,
            arm,
            config,
            hardware,
        })
    }

    /// The bone of the job `bone`.
    pub fn bone(&self, bone: Bone) -> Option<&TheatreBone> {
        self.bones.iter().find(|b| b.bone() == bone)
    }

    /// A fresh world with every bone at its true pose (`true_poses[i]` for `bones[i]`), the arm
    /// at `q0_rad`, and the seeds of the arm's and the sensor's noise.
    pub fn instantiate(
        &self,
        true_poses: &[Isometry3<f64>],
        q0_rad: safety::Joints,
        seed: u64,
    ) -> Stage {
        self.instantiate_with(true_poses, q0_rad, seed, None)
    }

    /// [`Theatre::instantiate`] with an arm that is not its model (`arm_truth`, see
    /// [`crate::realism::arm`]); `None` is the exact arm.
    pub fn instantiate_with(
        &self,
        true_poses: &[Isometry3<f64>],
        q0_rad: safety::Joints,
        seed: u64,
        arm_truth: Option<crate::arm::ArmTruth>,
    ) -> Stage {
        let tool = self.bones[0].plan.plan.tool;
        let mut world = World::with_cutter(Cutter::from(&tool), self.hardware.force);
        for (b, pose) in self.bones.iter().zip(true_poses) {
            let mut v = b.voxels.clone();
            v.set_robot_from_ct(*pose);
            world.add_bone(v);
        }
        if let Some(script) = &self.hardware.bone_motion {
            world.set_bone_motion(script);
        }
        let truth = arm_truth.or(self.hardware.arm.truth);
        if let Some(f) = truth.and_then(|t| t.fixation) {
            world.set_fixation_unless_scripted(f);
        }
        let world = world.into_shared();
        let arm = SimArm::new(
            SimArmParams {
                seed: Some(seed),
                truth,
                ..self.hardware.arm.clone()
            },
            q0_rad,
            self.arm,
            world.clone(),
        );
        let ft = SimForceSensor::new(
            FtParams {
                seed: seed ^ 0x5eed_f00d,
                ..self.hardware.ft.clone()
            }
            .with_tool_load(&self.config.gate.tool),
            world.clone(),
        );
        let monitor = SimBoneMonitor::new(
            MonitorParams {
                seed: seed ^ 0xb0e_0b0e,
                ..self.hardware.monitor
            },
            world.clone(),
        );
        Stage {
            world,
            arm,
            ft,
            monitor,
        }
    }
}
