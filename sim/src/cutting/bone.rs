//! One bone in the simulated world: its voxel grid and its planes' height maps (both in the CT
//! frame), placed in the robot frame by the true `robot_from_ct` the registration has to find.

use nalgebra::{Isometry3, Point3, Vector3};

use super::dexel::{CutPlane, DexelMap};
use super::voxel::{Bounds, VoxelGrid};
use crate::bone::BoneShape;
use crate::error::Error;

/// Resolution of a bone's records.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BoneParams {
    /// Voxel edge, m (at most 0.5 mm).
    pub voxel_m: f64,
    /// Dexel spacing of the plane height maps, m.
    pub dexel_spacing_m: f64,
    /// How far the height maps reach beyond each boundary polygon, m.
    pub dexel_margin_m: f64,
    /// The height maps record the tool envelope up to this height above each plane, m
    /// (above: "not reached"; it must exceed the uncut tolerance of the evaluation, and it is
    /// the proudest cut the evaluation can measure: 3 mm, three times the domain's 1 mm).
    pub dexel_band_m: f64,
    /// Tool positions whose lowest point is deeper than this below a plane are not recorded
    /// in its map, m (the measurable overcut).
    pub dexel_depth_m: f64,
}

impl Default for BoneParams {
    fn default() -> Self {
        Self {
            voxel_m: 0.5e-3,
            dexel_spacing_m: 0.15e-3,
            dexel_margin_m: 2e-3,
            dexel_band_m: 3e-3,
            dexel_depth_m: 5e-3,
        }
    }
}

/// The cutter on the spindle.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Cutter {
    /// A spherical burr; the tool frame's origin is the ball's centre.
    Ball {
        /// Ball radius, m.
        radius_m: f64,
    },
    /// A flat end mill; the tool frame's origin is the centre of the end face, its z axis the
    /// approach direction (towards the bone), and the body runs `length_m` back along −z.
    FlatEndMill {
        /// Cutter radius, m.
        radius_m: f64,
        /// Cutting length, m.
        length_m: f64,
    },
}

impl Cutter {
    /// Cutter radius, m.
    pub fn radius_m(&self) -> f64 {
        match *self {
            Cutter::Ball { radius_m } | Cutter::FlatEndMill { radius_m, .. } => radius_m,
        }
    }

    /// Radius of a ball about the tool centre that holds the cutter, m.
    pub fn reach_m(&self) -> f64 {
        match *self {
            Cutter::Ball { radius_m } => radius_m,
            Cutter::FlatEndMill { radius_m, length_m } => radius_m.hypot(length_m),
        }
    }

    /// Spacing of the poses recorded in the height maps, m: the union of the recorded
    /// envelopes misses the swept one by s²/(8r), 0.5 µm for a ball (0.11 mm at r = 3 mm) and
    /// 2.5 µm at the rim of an end mill, whose flat face leaves no gap (0.24 mm).
    pub fn record_spacing_m(&self) -> f64 {
        match *self {
            Cutter::Ball { radius_m } => (8.0 * radius_m * 0.5e-6).sqrt(),
            Cutter::FlatEndMill { radius_m, .. } => (8.0 * radius_m * 2.5e-6).sqrt(),
        }
    }

    /// How far any point of the cutter moves from pose `a` to `b` (bound), m.
    pub fn displacement_m(&self, a: &Isometry3<f64>, b: &Isometry3<f64>) -> f64 {
        let t = (b.translation.vector - a.translation.vector).norm();
        match *self {
            Cutter::Ball { .. } => t,
            Cutter::FlatEndMill { .. } => t + a.rotation.angle_to(&b.rotation) * self.reach_m(),
        }
    }
}

/// What one sweep removed from one bone.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct BoneCut {
    /// Removed volume, m³.
    pub removed_m3: f64,
    /// Voxels removed.
    pub voxels: u32,
    /// Sum of the removed voxels' centres, robot frame, m (÷ `voxels` = centroid).
    pub sum_robot: Vector3<f64>,
}

/// Calls `f` with poses from `a` to `b` (excluding `a` unless `fresh`) at most `max_step`
/// apart, for a cutter that moves at most `displacement` between them. Allocation-free.
fn for_each_pose(
    a: &Isometry3<f64>,
    b: &Isometry3<f64>,
    displacement: f64,
    max_step: f64,
    fresh: bool,
    mut f: impl FnMut(&Isometry3<f64>),
) {
    let n = ((displacement / max_step).ceil() as usize).clamp(1, 1 << 16);
    if fresh {
        f(a);
    }
    for s in 1..=n {
        let t = s as f64 / n as f64;
        let rotation = a.rotation.slerp(&b.rotation, t);
        let translation = a.translation.vector.lerp(&b.translation.vector, t);
        f(&Isometry3::from_parts(translation.into(), rotation));
    }
}

/// A bone the burr can cut.
#[derive(Debug, Clone)]
pub struct VoxelBone {
    name: String,
    grid: VoxelGrid,
    maps: Vec<DexelMap>,
    robot_from_ct: Isometry3<f64>,
    ct_from_robot: Isometry3<f64>,
    robot_min: Vector3<f64>,
    robot_max: Vector3<f64>,
}

impl VoxelBone {
    /// Samples `sdf_m` (CT frame, m, negative inside) over `bounds` and sets up a height map for
    /// each plane. Costs one distance evaluation per voxel near the surface and per dexel:
    /// build once and [`Clone`] the bone for repeated runs.
    pub fn from_sdf<F>(
        name: impl Into<String>,
        sdf_m: F,
        bounds: &Bounds,
        planes: Vec<CutPlane>,
        robot_from_ct: Isometry3<f64>,
        params: &BoneParams,
    ) -> Result<Self, Error>
    where
        F: Fn(&Point3<f64>) -> f64,
    {
        let grid = VoxelGrid::from_sdf(&sdf_m, bounds, params.voxel_m)?;
        let maps = planes
            .into_iter()
            .map(|p| {
                DexelMap::new(
                    p,
                    params.dexel_spacing_m,
                    params.dexel_margin_m,
                    params.dexel_band_m,
                    params.dexel_depth_m,
                    &sdf_m,
                )
            })
            .collect::<Result<Vec<_>, _>>()?;
        Ok(Self::new(name, grid, maps, robot_from_ct))
    }

    /// [`VoxelBone::from_sdf`] for one of the synthetic bones ([`crate::bone`]), named after
    /// its kind ("femur", "tibia").
    pub fn from_shape<S: BoneShape>(
        shape: &S,
        planes: Vec<CutPlane>,
        robot_from_ct: Isometry3<f64>,
        params: &BoneParams,
    ) -> Result<Self, Error> {
        let (min_ct, max_ct) = shape.bounds_m();
        Self::from_sdf(
            shape.kind().name(),
            |p: &Point3<f64>| shape.sdf_m(p),
            &Bounds { min_ct, max_ct },
            planes,
            robot_from_ct,
            params,
        )
    }

    /// A bone from a grid and height maps built beforehand.
    pub fn new(
        name: impl Into<String>,
        grid: VoxelGrid,
        maps: Vec<DexelMap>,
        robot_from_ct: Isometry3<f64>,
    ) -> Self {
        let mut bone = Self {
            name: name.into(),
            grid,
            maps,
            robot_from_ct,
            ct_from_robot: robot_from_ct.inverse(),
            robot_min: Vector3::zeros(),
            robot_max: Vector3::zeros(),
        };
        bone.set_robot_from_ct(robot_from_ct);
        bone
    }

    /// Places the bone in the robot frame.
    pub fn set_robot_from_ct(&mut self, robot_from_ct: Isometry3<f64>) {
        self.robot_from_ct = robot_from_ct;
        self.ct_from_robot = robot_from_ct.inverse();
        let b = self.grid.bounds_ct();
        let h = self.grid.voxel_m();
        let (mut lo, mut hi) = (
            Vector3::repeat(f64::INFINITY),
            Vector3::repeat(f64::NEG_INFINITY),
        );
        for c in 0..8 {
            let p = Point3::new(
                if c & 1 == 0 { b.min_ct.x } else { b.max_ct.x },
                if c & 2 == 0 { b.min_ct.y } else { b.max_ct.y },
                if c & 4 == 0 { b.min_ct.z } else { b.max_ct.z },
            );
            let q = (robot_from_ct * p).coords;
            lo = lo.inf(&q);
            hi = hi.sup(&q);
        }
        self.robot_min = lo - Vector3::repeat(h);
        self.robot_max = hi + Vector3::repeat(h);
    }

    /// The bone's name ("femur", "tibia").
    pub fn name(&self) -> &str {
        &self.name
    }

    /// The true pose of the CT frame in the robot frame.
    pub fn robot_from_ct(&self) -> &Isometry3<f64> {
        &self.robot_from_ct
    }

    /// The voxel grid.
    pub fn grid(&self) -> &VoxelGrid {
        &self.grid
    }

    /// The planes' height maps.
    pub fn maps(&self) -> &[DexelMap] {
        &self.maps
    }

    /// Memory held, bytes.
    pub fn memory_bytes(&self) -> usize {
        self.grid.memory_bytes() + self.maps.iter().map(DexelMap::memory_bytes).sum::<usize>()
    }

    /// The swept ball's box misses this bone.
    pub(crate) fn misses(
        &self,
        a_robot: &Point3<f64>,
        b_robot: &Point3<f64>,
        radius_m: f64,
    ) -> bool {
        let r = Vector3::repeat(radius_m);
        let lo = a_robot.coords.inf(&b_robot.coords) - r;
        let hi = a_robot.coords.sup(&b_robot.coords) + r;
        (0..3).any(|i| hi[i] < self.robot_min[i] || lo[i] > self.robot_max[i])
    }

    /// Removes the bone a ball of radius `radius_m` sweeps from `a_robot` to `b_robot`. With
    /// `fresh` the start ball is cut too (the first cut, or after the spindle was off);
    /// otherwise the previous cut ended there, and a move of at most half a voxel cuts only
    /// the end ball: the union of the two balls misses the capsule by at most s²/(8r) (under
    /// 3 µm for s = 0.25 mm, r = 3 mm), so voxel centres are classified as the exact sweep
    /// would. Longer moves cut the exact capsule. Allocation-free.
    pub fn carve(
        &mut self,
        a_robot: &Point3<f64>,
        b_robot: &Point3<f64>,
        radius_m: f64,
        fresh: bool,
    ) -> BoneCut {
        if self.misses(a_robot, b_robot, radius_m) {
            return BoneCut::default();
        }
        let a = self.ct_from_robot * a_robot;
        let b = self.ct_from_robot * b_robot;
        let carve = if !fresh && (b - a).norm() <= 0.5 * self.grid.voxel_m() {
            self.grid.carve_ball(&b, radius_m)
        } else {
            self.grid.carve_capsule(&a, &b, radius_m)
        };
        BoneCut {
            removed_m3: f64::from(carve.voxels) * self.grid.voxel_m().powi(3),
            voxels: carve.voxels,
            sum_robot: self.robot_from_ct.rotation * carve.sum_ct
                + self.robot_from_ct.translation.vector * f64::from(carve.voxels),
        }
    }

    /// Records the ball swept from `a_robot` to `b_robot` in the height maps of the planes it
    /// comes near (see [`DexelMap::stamp_sweep`]; `fresh` includes the start ball).
    /// Allocation-free.
    pub fn record(
        &mut self,
        a_robot: &Point3<f64>,
        b_robot: &Point3<f64>,
        radius_m: f64,
        fresh: bool,
    ) {
        if self.misses(a_robot, b_robot, radius_m) {
            return;
        }
        let a = self.ct_from_robot * a_robot;
        let b = self.ct_from_robot * b_robot;
        for map in &mut self.maps {
            let pa = map.plane().to_plane(&a);
            let pb = map.plane().to_plane(&b);
            if pa.z.min(pb.z) - radius_m < map.band_m()
                && pa.z.max(pb.z) - radius_m > -map.depth_m()
            {
                map.stamp_sweep(&pa, &pb, radius_m, fresh);
            }
        }
    }

    /// [`VoxelBone::carve`] for any cutter, from pose `a` to pose `b` (robot frame). A flat
    /// end mill is carved as static cylinders at poses interpolated at most
    /// `min(voxel/2, sqrt(8 r · 1 µm))` apart (its rim misses the sweep by under 1 µm).
    pub fn carve_sweep(
        &mut self,
        a: &Isometry3<f64>,
        b: &Isometry3<f64>,
        cutter: &Cutter,
        fresh: bool,
    ) -> BoneCut {
        match *cutter {
            Cutter::Ball { radius_m } => {
                let (pa, pb) = (
                    Point3::from(a.translation.vector),
                    Point3::from(b.translation.vector),
                );
                self.carve(&pa, &pb, radius_m, fresh)
            }
            Cutter::FlatEndMill { radius_m, length_m } => {
                let (pa, pb) = (
                    Point3::from(a.translation.vector),
                    Point3::from(b.translation.vector),
                );
                if self.misses(&pa, &pb, cutter.reach_m()) {
                    return BoneCut::default();
                }
                let max_step = (0.5 * self.grid.voxel_m()).min((8.0 * radius_m * 1e-6).sqrt());
                let mut out = BoneCut::default();
                for_each_pose(a, b, cutter.displacement_m(a, b), max_step, fresh, |pose| {
                    let tip = self.ct_from_robot * Point3::from(pose.translation.vector);
                    let axis = self.ct_from_robot.rotation * (pose.rotation * Vector3::z());
                    let carve = self.grid.carve_cylinder(&tip, &axis, radius_m, length_m);
                    out.voxels += carve.voxels;
                    out.sum_robot += self.robot_from_ct.rotation * carve.sum_ct
                        + self.robot_from_ct.translation.vector * f64::from(carve.voxels);
                });
                out.removed_m3 = f64::from(out.voxels) * self.grid.voxel_m().powi(3);
                out
            }
        }
    }

    /// [`VoxelBone::record`] for any cutter; a flat end mill is stamped at poses at most
    /// [`Cutter::record_spacing_m`] apart.
    pub fn record_sweep(
        &mut self,
        a: &Isometry3<f64>,
        b: &Isometry3<f64>,
        cutter: &Cutter,
        fresh: bool,
    ) {
        match *cutter {
            Cutter::Ball { radius_m } => {
                let (pa, pb) = (
                    Point3::from(a.translation.vector),
                    Point3::from(b.translation.vector),
                );
                self.record(&pa, &pb, radius_m, fresh);
            }
            Cutter::FlatEndMill { radius_m, length_m } => {
                let (pa, pb) = (
                    Point3::from(a.translation.vector),
                    Point3::from(b.translation.vector),
                );
                if self.misses(&pa, &pb, cutter.reach_m()) {
                    return;
                }
                let max_step = cutter.record_spacing_m();
                let (ct_from_robot, maps) = (self.ct_from_robot, &mut self.maps);
                for_each_pose(a, b, cutter.displacement_m(a, b), max_step, fresh, |pose| {
                    let tip = ct_from_robot * Point3::from(pose.translation.vector);
                    let axis = ct_from_robot.rotation * (pose.rotation * Vector3::z());
                    for map in maps.iter_mut() {
                        let plane = map.plane();
                        let tip_p = plane.to_plane(&tip);
                        let axis_p = Vector3::new(
                            axis.dot(&plane.u_ct),
                            axis.dot(&plane.v_ct),
                            axis.dot(&plane.normal_ct),
                        );
                        map.stamp_cylinder(&tip_p, &axis_p, radius_m, length_m);
                    }
                });
            }
        }
    }

    /// The bone voxel nearest to `c_robot` within `radius_m`: (distance, its centre in the
    /// robot frame).
    pub fn nearest_bone(&self, c_robot: &Point3<f64>, radius_m: f64) -> Option<(f64, Point3<f64>)> {
        let r = Vector3::repeat(radius_m);
        if (0..3)
            .any(|i| c_robot[i] + r[i] < self.robot_min[i] || c_robot[i] - r[i] > self.robot_max[i])
        {
            return None;
        }
        self.grid
            .nearest_bone(&(self.ct_from_robot * c_robot), radius_m)
            .map(|(d, p)| (d, self.robot_from_ct * p))
    }
}
