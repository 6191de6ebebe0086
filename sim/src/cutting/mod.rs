//! Material removal: the bone as a voxel grid (≤ 0.5 mm) in its CT frame, cut by a ball burr
//! swept between control steps, plus an exact height-map record of each planned plane's cut
//! surface for the evaluation.
//!
//! - [`geometry`]: exact line/capsule intervals (no tunnelling through thin bone at speed);
//! - [`voxel`]: the occupancy grid, cleared a row of bits at a time;
//! - [`dexel`]: planned planes ([`CutPlane`]) and their height maps ([`DexelMap`]);
//! - [`bone`]: a bone placed in the robot frame by its true `robot_from_ct`;
//! - [`motion`]: the bones' poses as a state of the world (slips, creep, fixation);
//! - [`world`]: the shared world the arm moves and the force sensor feels;
//! - [`plan`]: the controller's plan planes and tool as cutting records.
//!
//! The per-step path ([`World::move_tool`]) allocates nothing and visits only the voxel rows
//! and dexel cells the swept ball touches.

pub mod bone;
pub mod dexel;
pub mod geometry;
pub mod motion;
pub mod plan;
pub mod voxel;
pub mod world;

pub use bone::{BoneCut, BoneParams, Cutter, VoxelBone};
pub use dexel::{CutPlane, DexelMap};
pub use motion::{MotionEvent, MotionScript};
pub use voxel::{Bounds, Carve, VoxelGrid};
pub use world::{Contact, ForceParams, HandPush, SharedWorld, World};
