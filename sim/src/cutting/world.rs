//! The simulated world the arm moves and the force sensor feels: the bones, the burr, the
//! spindle, and the forces between them. Single-threaded: the arm backend and the sensor share
//! it as a [`SharedWorld`] (`Rc<RefCell<World>>`).
//!
//! The arm calls [`World::move_tool`] once per servo step with the burr's new pose; the world
//! cuts every bone the swept ball meets and updates the forces the sensor reads:
//! - cutting (spindle on): proportional to the material removal rate, against the feed and
//!   pushing the tool out of the material;
//! - contact (spindle off): stiffness times the burr's penetration into bone;
//! - the surgeon's hand: scripted wrenches for jog tests.

use std::cell::RefCell;
use std::rc::Rc;

use nalgebra::{Isometry3, Point3, Vector3};
use safety::Wrench;

use super::bone::{Cutter, VoxelBone};
use super::motion::{CUTTING_RATE_M3_S, Fixation, MotionScript, MotionState, RAPID_SPEED_M_S};

/// A slow or resting burr still catches up this often, so the removal rate falls to zero.
const CARVE_AT_LEAST_NS: u64 = 10_000_000;

/// A bone's motion under the burr that makes the grids and height maps catch up, m: the
/// records' error from a bone moving to and fro between catch-ups stays under it. A
/// fixation that gives by micrometres every step no longer sweeps every step.
const BONE_SHIFT_M: f64 = 2e-6;

/// The world shared by the simulated arm and force sensor.
pub type SharedWorld = Rc<RefCell<World>>;

/// Force model of the burr in bone. SI units.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ForceParams {
    /// Force against the feed per removal rate, N/(m³/s). Default 5e7 (0.05 N per mm³/s:
    /// about 3 N for a 6 mm ball burr taking a 1 mm layer at 20 mm/s).
    pub feed_n_s_per_m3: f64,
    /// Force pushing the burr out of the material per removal rate, N/(m³/s). Default 3e7.
    pub normal_n_s_per_m3: f64,
    /// Time constant of the removal rate the force follows, s. The voxel record removes
    /// material in 0.125 mm³ quanta; the force sees their rate smoothed over this time.
    pub rate_time_constant_s: f64,
    /// Stiffness of bone against a burr that does not spin, N/m.
    pub contact_stiffness_n_per_m: f64,
    /// How long the burr goes on cutting after the spindle is switched off, s: a braked
    /// high-speed spindle spins down in tens of milliseconds, not at once (bone that slips into
    /// a burr just switched off is cut, not jammed against it). 0: it stops at once.
    pub spindle_stop_s: f64,
}

impl Default for ForceParams {
    fn default() -> Self {
        Self {
            feed_n_s_per_m3: 5e7,
            normal_n_s_per_m3: 3e7,
            rate_time_constant_s: 0.02,
            contact_stiffness_n_per_m: 5e4,
            spindle_stop_s: 0.05,
        }
    }
}

/// A scripted push of the surgeon's hand on the tool, applied at the tool centre.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HandPush {
    /// Start, on the loop's clock, ns.
    pub start_ns: u64,
    /// End (exclusive), ns.
    pub end_ns: u64,
    /// The wrench, robot frame.
    pub wrench_robot: Wrench,
}

/// Burr contact with bone when the spindle is off.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Contact {
    /// Depth of the burr into bone, m.
    pub penetration_m: f64,
    /// Unit direction from the bone towards the burr centre, robot frame.
    pub normal_robot: Vector3<f64>,
}

/// The bones, the burr and the forces between them.
#[derive(Debug, Clone)]
pub struct World {
    bones: Vec<VoxelBone>,
    cutter: Cutter,
    /// The burr spins (and cuts): from the spindle's start until its spin-down is over.
    spinning: bool,
    /// The spindle is switched on (as the last gated command said).
    spindle_on: bool,
    /// When the spin-down after the spindle was switched off ends, ns.
    spin_down_until_ns: Option<u64>,
    force: ForceParams,
    robot_from_tool: Option<Isometry3<f64>>,
    now_ns: u64,
    /// Where the last carve and the last height-map record ended (robot frame), while the
    /// spindle runs, and each bone's pose then: the next sweep starts there in each bone's
    /// own frame ([`carried`]), so a bone that moved since (a slip, the fixation's give)
    /// carries the start with it.
    carved_to: Option<Isometry3<f64>>,
    recorded_to: Option<Isometry3<f64>>,
    carved_bones: Vec<Isometry3<f64>>,
    recorded_bones: Vec<Isometry3<f64>>,
    velocity_robot_m_s: Vector3<f64>,
    removal_rate_m3_s: f64,
    rate_sample_m3_s: f64,
    carved_at_ns: u64,
    feed_robot: Vector3<f64>,
    away_robot: Vector3<f64>,
    contact: Option<Contact>,
    hand: Vec<HandPush>,
    hand_constant_robot: Wrench,
    removed_m3: f64,
    steps: u64,
    /// The bones' motion (slips, creep, fixation compliance), when scripted.
    motion: Option<MotionState>,
}

impl World {
    /// An empty world with a ball burr of `burr_radius_m`, spindle on.
    pub fn new(burr_radius_m: f64, force: ForceParams) -> Self {
        Self::with_cutter(
            Cutter::Ball {
                radius_m: burr_radius_m,
            },
            force,
        )
    }

    /// An empty world with the given cutter, spindle on.
    pub fn with_cutter(cutter: Cutter, force: ForceParams) -> Self {
        Self {
            bones: Vec::new(),
            cutter,
            spinning: true,
            spindle_on: true,
            spin_down_until_ns: None,
            force,
            robot_from_tool: None,
            now_ns: 0,
            carved_to: None,
            recorded_to: None,
            carved_bones: Vec::new(),
            recorded_bones: Vec::new(),
            velocity_robot_m_s: Vector3::zeros(),
            removal_rate_m3_s: 0.0,
            rate_sample_m3_s: 0.0,
            carved_at_ns: 0,
            feed_robot: Vector3::zeros(),
            away_robot: Vector3::zeros(),
            contact: None,
            hand: Vec::new(),
            hand_constant_robot: Wrench::zero(),
            removed_m3: 0.0,
            steps: 0,
            motion: None,
        }
    }

    /// Adds a bone; returns its index.
    pub fn add_bone(&mut self, bone: VoxelBone) -> usize {
        self.bones.push(bone);
        // Room for every bone's mark, so that the servo steps never allocate.
        self.carved_bones.reserve(self.bones.len());
        self.recorded_bones.reserve(self.bones.len());
        self.bones.len() - 1
    }

    /// Makes the bones move as `script` says (see [`crate::cutting::motion`]), from the poses
    /// they have now. Set up before a run (allocates); replaces any earlier script.
    pub fn set_bone_motion(&mut self, script: &MotionScript) {
        let bones: Vec<(&str, Isometry3<f64>)> = self
            .bones
            .iter()
            .map(|b| (b.name(), *b.robot_from_ct()))
            .collect();
        self.motion = Some(MotionState::new(script, &bones));
    }

    /// Gives the bones the fixation compliance `f` unless a bone-motion script set its own (the
    /// realistic world's `[arm]`); a world without a script gets one with no events. Set up
    /// before a run, after [`World::set_bone_motion`].
    pub fn set_fixation_unless_scripted(&mut self, f: Fixation) {
        match self.motion.as_mut() {
            Some(m) => {
                if m.fixation.is_none() {
                    m.fixation = Some(f);
                }
            }
            None => self.set_bone_motion(&MotionScript {
                fixation: Some(f),
                ..MotionScript::default()
            }),
        }
    }

    /// The displacement of bone `index` from the pose it had when the motion was set up
    /// (robot frame: its pose is `D · robot_from_ct₀`); identity without a script.
    pub fn bone_displacement(&self, index: usize) -> Isometry3<f64> {
        match &self.motion {
            Some(m) => match (self.bones.get(index), m.base.get(index)) {
                (Some(b), Some(base)) => b.robot_from_ct() * base.inverse(),
                _ => Isometry3::identity(),
            },
            None => Isometry3::identity(),
        }
    }

    /// The scripted monitor faults on bone `index` at `now_ns`: a dropout, and the false
    /// displacement of a noise spike (robot frame, m).
    pub fn monitor_faults(&self, index: usize, now_ns: u64) -> (bool, Vector3<f64>) {
        match &self.motion {
            Some(m) => m.monitor_faults(index, now_ns),
            None => (false, Vector3::zeros()),
        }
    }

    /// The surgeon tightens bone `index`'s fixation again at `now_ns` (before re-registering
    /// it): a creep under way stops.
    pub fn refix_bone(&mut self, index: usize, now_ns: u64) {
        if let Some(m) = self.motion.as_mut() {
            m.refix(index, now_ns);
        }
    }

    /// Starts the script's event `index` now (a scenario's own moment: the fault campaign
    /// fires its slips mid-cut); false when there is no such event or it already started.
    pub fn fire_bone_event(&mut self, index: usize, now_ns: u64) -> bool {
        match self.motion.as_mut().and_then(|m| m.events.get_mut(index)) {
            Some(e) if e.started_ns.is_none() => {
                e.started_ns = Some(now_ns);
                true
            }
            _ => false,
        }
    }

    /// The scripted events that started so far, with their start times (ns).
    pub fn motion_events_started(&self) -> Vec<(super::motion::MotionEvent, u64)> {
        match &self.motion {
            Some(m) => m.started().map(|(e, t)| (e.clone(), t)).collect(),
            None => Vec::new(),
        }
    }

    /// Moves the bones to their scripted poses at `now_ns`. The triggers see the world as the
    /// last step left it. Allocation-free.
    fn move_bones(&mut self, now_ns: u64, dt_s: f64, burr: &Point3<f64>) {
        let Some(m) = self.motion.as_mut() else {
            return;
        };
        let cutting = self.spinning && self.removal_rate_m3_s > CUTTING_RATE_M3_S;
        let rapid = !self.spindle_on && self.velocity_robot_m_s.norm() > RAPID_SPEED_M_S;
        m.trigger(now_ns, cutting, rapid);
        // The fixation gives under the force the burr applies to the bone it is in.
        let f = &self.force;
        let mut on_burr = self.removal_rate_m3_s
            * (-f.feed_n_s_per_m3 * self.feed_robot + f.normal_n_s_per_m3 * self.away_robot);
        if let Some(c) = self.contact {
            on_burr += f.contact_stiffness_n_per_m * c.penetration_m * c.normal_robot;
        }
        let reach = self.cutter.reach_m();
        for (i, bone) in self.bones.iter_mut().enumerate() {
            let near = !bone.misses(burr, burr, reach);
            let force = if near { -on_burr } else { Vector3::zeros() };
            m.yield_to(i, &force, dt_s);
            let Some(base) = m.base.get(i).copied() else {
                continue;
            };
            let pose = m.displacement(i, now_ns) * base;
            let was = bone.robot_from_ct();
            if (pose.translation.vector - was.translation.vector).norm() > 1e-9
                || pose.rotation.angle_to(&was.rotation) > 1e-9
            {
                bone.set_robot_from_ct(pose);
            }
        }
    }

    /// Wraps the world for the arm and the sensor to share.
    pub fn into_shared(self) -> SharedWorld {
        Rc::new(RefCell::new(self))
    }

    /// The bones.
    pub fn bones(&self) -> &[VoxelBone] {
        &self.bones
    }

    /// The bone of that name.
    pub fn bone(&self, name: &str) -> Option<&VoxelBone> {
        self.bones.iter().find(|b| b.name() == name)
    }

    /// Mutable access to the bones (to re-place one, say). A bone re-placed while the burr
    /// spins has moved under it: the next sweep follows the burr's path in its frame from where
    /// the last one ended.
    pub fn bones_mut(&mut self) -> &mut [VoxelBone] {
        &mut self.bones
    }

    /// Burr radius, m.
    pub fn burr_radius_m(&self) -> f64 {
        self.cutter.radius_m()
    }

    /// The cutter.
    pub fn cutter(&self) -> &Cutter {
        &self.cutter
    }

    /// Starts or stops the spindle (the simulated arm does, as each gated command says). A
    /// burr switched off spins down for [`ForceParams::spindle_stop_s`], cutting as before;
    /// one that does not spin cuts nothing and meets bone as a stiff contact.
    pub fn set_spindle(&mut self, on: bool) {
        if on == self.spindle_on {
            return;
        }
        self.spindle_on = on;
        if on {
            self.spinning = true;
            self.spin_down_until_ns = None;
            return;
        }
        let stop_ns = (self.force.spindle_stop_s.max(0.0) * 1e9) as u64;
        self.spin_down_until_ns = Some(self.now_ns.saturating_add(stop_ns));
        if stop_ns == 0 {
            self.stop_spinning();
        }
    }

    /// The spin-down is over: the burr stops cutting.
    fn stop_spinning(&mut self) {
        if !self.spinning {
            return;
        }
        self.flush_records();
        self.carved_to = None;
        self.recorded_to = None;
        self.removal_rate_m3_s = 0.0;
        self.spinning = false;
        self.spin_down_until_ns = None;
    }

    /// Brings the voxel grids and height maps up to the present burr position (they follow
    /// it lazily, see [`World::move_tool`]). Call before evaluating; [`World::evaluate`] does.
    pub fn flush_records(&mut self) {
        let Some(pose) = self.robot_from_tool else {
            return;
        };
        if !self.spinning {
            return;
        }
        let cutter = self.cutter;
        if let Some(a) = self.carved_to.replace(pose) {
            for (i, bone) in self.bones.iter_mut().enumerate() {
                let a = carried(bone, self.carved_bones.get(i), &a);
                if a != pose {
                    self.removed_m3 += bone.carve_sweep(&a, &pose, &cutter, false).removed_m3;
                }
            }
            mark(&self.bones, &mut self.carved_bones);
        }
        if let Some(a) = self.recorded_to.replace(pose) {
            for (i, bone) in self.bones.iter_mut().enumerate() {
                let a = carried(bone, self.recorded_bones.get(i), &a);
                if a != pose {
                    bone.record_sweep(&a, &pose, &cutter, false);
                }
            }
            mark(&self.bones, &mut self.recorded_bones);
        }
    }

    /// Evaluates every bone's cuts (after bringing the records up to date).
    pub fn evaluate(
        &mut self,
        params: &crate::evaluate::EvalParams,
    ) -> Vec<crate::evaluate::BoneReport> {
        self.flush_records();
        self.bones
            .iter()
            .map(|b| crate::evaluate::evaluate_bone(b, params))
            .collect()
    }

    /// The spindle is switched on (the burr may still be spinning down when it is not:
    /// [`World::spinning`]).
    pub fn spindle_on(&self) -> bool {
        self.spindle_on
    }

    /// The burr spins: the spindle is on, or spinning down after it was switched off.
    pub fn spinning(&self) -> bool {
        self.spinning
    }

    /// Replaces the scripted hand pushes (set up before a run; allocates).
    pub fn set_hand_pushes(&mut self, pushes: Vec<HandPush>) {
        self.hand = pushes;
    }

    /// Sets a hand wrench that acts until changed (robot frame, at the tool centre).
    pub fn set_hand_wrench(&mut self, wrench_robot: Wrench) {
        self.hand_constant_robot = wrench_robot;
    }

    /// The hand's wrench at `now_ns`, robot frame, at the tool centre.
    pub fn hand_wrench_robot(&self, now_ns: u64) -> Wrench {
        let mut w = self.hand_constant_robot;
        for p in &self.hand {
            if (p.start_ns..p.end_ns).contains(&now_ns) {
                w.force_n += p.wrench_robot.force_n;
                w.torque_nm += p.wrench_robot.torque_nm;
            }
        }
        w
    }

    /// The burr's pose, once the arm has reported one.
    pub fn robot_from_tool(&self) -> Option<&Isometry3<f64>> {
        self.robot_from_tool.as_ref()
    }

    /// Time of the last tool move, ns.
    pub fn now_ns(&self) -> u64 {
        self.now_ns
    }

    /// The burr centre's velocity over the last step, robot frame, m/s.
    pub fn tool_velocity_robot_m_s(&self) -> Vector3<f64> {
        self.velocity_robot_m_s
    }

    /// Smoothed material removal rate, m³/s.
    pub fn removal_rate_m3_s(&self) -> f64 {
        self.removal_rate_m3_s
    }

    /// Bone removed since the start, all bones, m³.
    pub fn removed_m3(&self) -> f64 {
        self.removed_m3
    }

    /// Tool moves so far.
    pub fn steps(&self) -> u64 {
        self.steps
    }

    /// The present contact, when the spindle is off and the burr touches bone.
    pub fn contact(&self) -> Option<Contact> {
        self.contact
    }

    /// Force of the bone on the burr, robot frame, N, acting at the burr centre.
    pub fn bone_force_robot_n(&self) -> Vector3<f64> {
        let f = &self.force;
        let mut out = self.removal_rate_m3_s
            * (-f.feed_n_s_per_m3 * self.feed_robot + f.normal_n_s_per_m3 * self.away_robot);
        if let Some(c) = self.contact {
            out += f.contact_stiffness_n_per_m * c.penetration_m * c.normal_robot;
        }
        out
    }

    /// Moves the burr to `robot_from_tool` at `now_ns` (the tool frame's origin is the ball's
    /// centre), cutting what the ball sweeps on the way. Allocation-free: the arm calls it
    /// every servo step.
    ///
    /// The voxel grids follow the burr every quarter voxel of travel (or 10 ms) and the height
    /// maps every `sqrt(8 r · 0.5 µm)` (0.11 mm for r = 3 mm), both also whenever a bone moved
    /// [`BONE_SHIFT_M`] under it, each catching up with an exact sweep from where it last
    /// stopped in each bone's frame: at cutting feeds that is every few control steps, and the
    /// records differ from a per-step sweep by under a micrometre. The removal rate the
    /// cutting force follows is the volume of each catch-up over the time it spans.
    pub fn move_tool(&mut self, now_ns: u64, robot_from_tool: &Isometry3<f64>) {
        let b = Point3::from(robot_from_tool.translation.vector);
        if !b.coords.iter().all(|c| c.is_finite()) {
            return; // a broken pose moves nothing
        }
        let Some(prev) = self.robot_from_tool.replace(*robot_from_tool) else {
            self.now_ns = now_ns;
            self.carved_at_ns = now_ns;
            return;
        };
        let a = Point3::from(prev.translation.vector);
        let dt_s = now_ns.saturating_sub(self.now_ns) as f64 * 1e-9;
        self.now_ns = now_ns.max(self.now_ns);
        self.steps += 1;
        let step = b - a;
        if dt_s > 0.0 {
            self.velocity_robot_m_s = step / dt_s;
        }
        if step.norm() > 1e-9 {
            self.feed_robot = step.normalize();
        }
        // The bones move first: the burr meets them where they are now.
        self.move_bones(now_ns, dt_s, &b);
        let cutter = self.cutter;
        let pose_b = *robot_from_tool;
        self.contact = None;
        if self.spin_down_until_ns.is_some_and(|t| now_ns >= t) {
            self.stop_spinning();
        }
        if !self.spinning {
            self.find_contact(&b);
            return;
        }
        // Carve.
        let voxel_m = self
            .bones
            .iter()
            .map(|b| b.grid().voxel_m())
            .fold(f64::INFINITY, f64::min);
        let (from, fresh) = match self.carved_to {
            Some(p) => (p, false),
            None => (prev, true),
        };
        let mut removed = 0.0;
        let since_ns = now_ns.saturating_sub(self.carved_at_ns);
        // A fresh sweep starts at the last step's pose where the bones are now.
        let carved_bones = if fresh {
            &[][..]
        } else {
            &self.carved_bones[..]
        };
        if fresh
            || cutter.displacement_m(&from, &pose_b) >= 0.25 * voxel_m
            || shift(&self.bones, carved_bones, &cutter, &from) >= BONE_SHIFT_M
            || since_ns >= CARVE_AT_LEAST_NS
        {
            let (mut voxels, mut sum) = (0u32, Vector3::zeros());
            for (i, bone) in self.bones.iter_mut().enumerate() {
                let from = carried(bone, carved_bones.get(i), &from);
                let cut = bone.carve_sweep(&from, &pose_b, &cutter, fresh);
                removed += cut.removed_m3;
                voxels += cut.voxels;
                sum += cut.sum_robot;
            }
            self.carved_to = Some(pose_b);
            mark(&self.bones, &mut self.carved_bones);
            self.removed_m3 += removed;
            if voxels > 0 {
                let away = b.coords - sum / f64::from(voxels);
                let away = away - self.feed_robot * away.dot(&self.feed_robot);
                if away.norm() > 1e-9 {
                    self.away_robot = away.normalize();
                }
            }
            let span_s = now_ns.saturating_sub(self.carved_at_ns) as f64 * 1e-9;
            self.carved_at_ns = now_ns;
            self.rate_sample_m3_s = if span_s > 0.0 { removed / span_s } else { 0.0 };
        }
        if dt_s > 0.0 {
            let alpha = dt_s / (self.force.rate_time_constant_s + dt_s);
            self.removal_rate_m3_s += alpha * (self.rate_sample_m3_s - self.removal_rate_m3_s);
        }
        // Record.
        let max_gap = cutter.record_spacing_m();
        match self.recorded_to {
            None => {
                for bone in &mut self.bones {
                    bone.record_sweep(&prev, &pose_b, &cutter, true);
                }
                self.recorded_to = Some(pose_b);
                mark(&self.bones, &mut self.recorded_bones);
            }
            // Before the next step would take the gap past the spacing, so that one ball
            // per record suffices.
            Some(p)
                if cutter.displacement_m(&p, &pose_b) + cutter.displacement_m(&prev, &pose_b)
                    > max_gap
                    || shift(&self.bones, &self.recorded_bones, &cutter, &p) >= BONE_SHIFT_M =>
            {
                for (i, bone) in self.bones.iter_mut().enumerate() {
                    let p = carried(bone, self.recorded_bones.get(i), &p);
                    bone.record_sweep(&p, &pose_b, &cutter, false);
                }
                self.recorded_to = Some(pose_b);
                mark(&self.bones, &mut self.recorded_bones);
            }
            Some(_) => {}
        }
    }

    /// Contact of a still cutter: a ball of the cutter's radius at the tool centre stands in
    /// for the end mill too.
    fn find_contact(&mut self, b: &Point3<f64>) {
        let r = self.cutter.radius_m();
        for bone in &self.bones {
            if let Some((d, p)) = bone.nearest_bone(b, r) {
                let normal = if d > 1e-9 {
                    (b - p) / d
                } else {
                    -self.feed_robot
                };
                // The nearest voxel's face, not its centre: half a voxel closer.
                let pen = (r - d + 0.5 * bone.grid().voxel_m()).min(r);
                if self.contact.is_none_or(|c| pen > c.penetration_m) {
                    self.contact = Some(Contact {
                        penetration_m: pen,
                        normal_robot: normal,
                    });
                }
            }
        }
    }
}

/// `pose`, taken when the bone stood at `then`, carried with the bone to where it stands now:
/// the same pose in the bone's frame. Unchanged, bit for bit, for a bone that did not move or
/// has no mark.
fn carried(
    bone: &VoxelBone,
    then: Option<&Isometry3<f64>>,
    pose: &Isometry3<f64>,
) -> Isometry3<f64> {
    match then {
        Some(then) if then != bone.robot_from_ct() => bone.robot_from_ct() * then.inverse() * pose,
        _ => *pose,
    }
}

/// How far the bones moved under the cutter at `from` since they stood at `marks`: the
/// largest displacement of that pose carried with a bone.
fn shift(
    bones: &[VoxelBone],
    marks: &[Isometry3<f64>],
    cutter: &Cutter,
    from: &Isometry3<f64>,
) -> f64 {
    bones
        .iter()
        .enumerate()
        .map(|(i, bone)| cutter.displacement_m(&carried(bone, marks.get(i), from), from))
        .fold(0.0, f64::max)
}

/// Notes every bone's pose, where the last sweep ended (no allocation after the first).
fn mark(bones: &[VoxelBone], into: &mut Vec<Isometry3<f64>>) {
    into.clear();
    into.extend(bones.iter().map(|b| *b.robot_from_ct()));
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::cutting::{BoneParams, Bounds, MotionScript};
    use nalgebra::Translation3;

    /// A slab 20.4 mm thick (|z| < 10.2 mm), 60 × 60 mm, in its CT frame.
    fn slab_sdf(p: &Point3<f64>) -> f64 {
        let q = p.coords.abs() - Vector3::new(30e-3, 30e-3, 10.2e-3);
        q.map(|v| v.max(0.0)).norm() + q.max().min(0.0)
    }

    fn slab_bounds() -> Bounds {
        Bounds {
            min_ct: Point3::new(-30e-3, -30e-3, -10e-3),
            max_ct: Point3::new(30e-3, 30e-3, 10e-3),
        }
    }

    fn slab_world() -> World {
        // A slab 20.4 mm thick (|z| < 10.2 mm), 60 × 60 mm, CT frame = robot frame shifted by x.
        let (sdf, bounds) = (slab_sdf, slab_bounds());
        let robot_from_ct = Isometry3::translation(0.5, 0.0, 0.0);
        let bone = VoxelBone::from_sdf(
            "slab",
            sdf,
            &bounds,
            vec![],
            robot_from_ct,
            &BoneParams::default(),
        )
        .unwrap();
        let mut w = World::new(3e-3, ForceParams::default());
        w.add_bone(bone);
        w
    }

    fn at(x: f64, y: f64, z: f64) -> Isometry3<f64> {
        Isometry3::from_parts(Translation3::new(x, y, z), Default::default())
    }

    #[test]
    fn cutting_force_opposes_the_feed_and_pushes_out_of_the_material() {
        let mut w = slab_world();
        // Feed along +y through the top 2 mm of the slab (voxelised top face at 10.25 mm).
        let z = 10.25e-3 + 1e-3;
        let v = 0.02; // m/s
        let mut t = 0u64;
        for s in 0..2000 {
            let y = -20e-3 + v * f64::from(s) * 1e-3;
            w.move_tool(t, &at(0.5, y, z));
            t += 1_000_000;
        }
        let f = w.bone_force_robot_n();
        assert!(f.y < -1.0, "against the feed: {f:?}");
        assert!(f.z > 0.5, "out of the material: {f:?}");
        // Removal rate: the cross-section of a 1 mm deep cut of a 3 mm ball times the feed.
        let r: f64 = 3e-3;
        let d: f64 = 2e-3;
        let area = r * r * ((r - d) / r).acos() - (r - d) * (2.0 * r * d - d * d).sqrt();
        let expect = area * v;
        let got = w.removal_rate_m3_s();
        assert!((got - expect).abs() / expect < 0.1, "{got} vs {expect}");
    }

    #[test]
    fn a_still_burr_meets_bone_as_a_spring() {
        let mut w = slab_world();
        w.move_tool(0, &at(0.5, 0.0, 20e-3));
        w.set_spindle(false);
        // Spun down in the air.
        w.move_tool(60_000_000, &at(0.5, 0.0, 20e-3));
        assert!(!w.spinning());
        w.move_tool(61_000_000, &at(0.5, 0.0, 12.7e-3));
        assert!(w.contact().is_some_and(|c| c.penetration_m > 0.2e-3));
        assert!(w.bone_force_robot_n().z > 10.0);
        assert_eq!(w.removed_m3(), 0.0, "a still burr cuts nothing");
        w.move_tool(62_000_000, &at(0.5, 0.0, 20e-3));
        assert!(w.contact().is_none());
        assert_eq!(w.bone_force_robot_n(), Vector3::zeros());
    }

    #[test]
    fn a_burr_switched_off_cuts_while_it_spins_down_then_stops_cutting() {
        let mut w = slab_world();
        w.move_tool(0, &at(0.5, 0.0, 20e-3));
        w.set_spindle(false);
        assert!(!w.spindle_on() && w.spinning());
        // 10 ms after the switch: still spinning, the bone it meets is cut.
        w.move_tool(10_000_000, &at(0.5, 0.0, 12.7e-3));
        w.flush_records();
        let cut = w.removed_m3();
        assert!(cut > 0.0, "a spinning-down burr cuts");
        // Past the spin-down it stops: moving deeper meets bone as a contact, cuts nothing.
        w.move_tool(60_000_000, &at(0.5, 0.0, 12.7e-3));
        assert!(!w.spinning());
        w.move_tool(61_000_000, &at(0.5, 0.0, 12.2e-3));
        assert!(w.contact().is_some());
        assert_eq!(w.removed_m3(), cut);
        // With no spin-down it stops at once.
        let mut w = slab_world();
        w.force.spindle_stop_s = 0.0;
        w.move_tool(0, &at(0.5, 0.0, 20e-3));
        w.set_spindle(false);
        w.move_tool(1_000_000, &at(0.5, 0.0, 12.7e-3));
        assert_eq!(w.removed_m3(), 0.0);
    }

    /// Feeds the burr along +y through the slab's top 1 mm for 2 s at 20 mm/s and returns the
    /// volume removed, m³.
    fn cut_slab(w: &mut World) -> f64 {
        let z = 10.25e-3 + 2e-3;
        let mut t = 0u64;
        for s in 0..2000 {
            let y = -20e-3 + 0.02 * f64::from(s) * 1e-3;
            w.move_tool(t, &at(0.5, y, z));
            t += 1_000_000;
        }
        w.flush_records();
        w.removed_m3()
    }

    /// [`slab_world`] whose slab slips by `translation_mm` at `at_s`, over `duration_ms`.
    fn slipping_slab(at_s: f64, translation_mm: [f64; 3], duration_ms: f64) -> World {
        let [x, y, z] = translation_mm;
        let mut w = slab_world();
        w.set_bone_motion(
            &MotionScript::parse(&format!(
                "[[event]]\nkind = \"slip\"\nbone = \"slab\"\nat_s = {at_s:?}\n\
                 translation_mm = [{x:?}, {y:?}, {z:?}]\nduration_ms = {duration_ms:?}\n"
            ))
            .unwrap(),
        );
        w
    }

    #[test]
    fn the_burr_cuts_the_moved_bone() {
        let still = cut_slab(&mut slab_world());
        // Half way along, the slab slips 0.5 mm up into the burr.
        let mut w = slipping_slab(1.0, [0.0, 0.0, 0.5], 2.0);
        let slipped = cut_slab(&mut w);
        assert!((w.bone_displacement(0).translation.vector.z - 0.5e-3).abs() < 1e-12);
        assert_eq!(w.motion_events_started().len(), 1);
        // Half the path 0.5 mm deeper: a 1 mm cut of a 3 mm ball becomes 1.5 mm.
        let extra = (slipped - still) / still;
        assert!(extra > 0.2 && extra < 0.5, "{still} → {slipped}");
        // A compliant fixation yields to the cutting force: a shallower cut.
        let mut w = slab_world();
        w.set_bone_motion(&MotionScript::parse("[fixation]\nstiffness_n_per_mm = 5\n").unwrap());
        let yielding = cut_slab(&mut w);
        assert!(yielding < 0.97 * still, "{still} → {yielding}");
        assert!(w.bone_displacement(0).translation.vector.z < -0.05e-3);
    }

    #[test]
    fn what_cuts_is_the_burrs_path_relative_to_the_bone() {
        // The burr 4 mm into the slab's top; after 10 ms, 10 mm of relative travel along y in
        // one 1 ms step: the burr moves, or the slab slips under the still burr.
        let z = 10.25e-3 - 1e-3;
        let run = |w: &mut World, burr_y: &dyn Fn(u64) -> f64| {
            for s in 0..40u64 {
                w.move_tool(s * 1_000_000, &at(0.5, burr_y(s), z));
            }
            w.flush_records();
            w.removed_m3()
        };
        let moving_burr = run(&mut slab_world(), &|s| if s > 10 { -10e-3 } else { 0.0 });
        let mut w = slipping_slab(0.0105, [0.0, 10.0, 0.0], 0.5);
        let slipping_bone = run(&mut w, &|_| 0.0);
        assert!((w.bone_displacement(0).translation.vector.y - 10e-3).abs() < 1e-12);
        // The same channel, not a ball at each end (a bone carved where the burr stands after
        // the slip only: two balls apart, 2 × `ball`).
        let ball = run(&mut slab_world(), &|_| 0.0);
        assert!(moving_burr > 2.5 * ball, "{ball} → {moving_burr}");
        assert!(
            (slipping_bone - moving_burr).abs() < 0.02 * moving_burr,
            "moving burr {moving_burr}, slipping bone {slipping_bone}"
        );
    }

    #[test]
    fn the_evaluation_measures_against_the_moved_plane() {
        // A plane 1 mm below the slab's top, cut with the burr's lowest point on it; half way
        // the slab slips 0.4 mm up into the burr.
        let (sdf, bounds) = (slab_sdf, slab_bounds());
        let h = 25e-3;
        let plane = crate::cutting::CutPlane::new(
            "top",
            Point3::new(0.0, 0.0, 9.2e-3),
            Vector3::z(),
            Vector3::x(),
            vec![
                nalgebra::Point2::new(-h, -h),
                nalgebra::Point2::new(h, -h),
                nalgebra::Point2::new(h, h),
                nalgebra::Point2::new(-h, h),
            ],
        )
        .unwrap();
        let run = |slip: bool, stop_at: u32| {
            let bone = VoxelBone::from_sdf(
                "slab",
                sdf,
                &bounds,
                vec![plane.clone()],
                Isometry3::translation(0.5, 0.0, 0.0),
                &BoneParams::default(),
            )
            .unwrap();
            let mut w = World::new(3e-3, ForceParams::default());
            w.add_bone(bone);
            if slip {
                w.set_bone_motion(
                    &MotionScript::parse(
                        "[[event]]\nkind = \"slip\"\nbone = \"slab\"\nat_s = 1.0\n\
                         translation_mm = [0, 0, 0.4]\nduration_ms = 5\n",
                    )
                    .unwrap(),
                );
            }
            let mut t = 0u64;
            for s in 0..2000 {
                if s == stop_at {
                    w.set_spindle(false);
                }
                let y = -20e-3 + 0.013 * f64::from(s.min(stop_at)) * 1e-3;
                w.move_tool(t, &at(0.5, y, 9.2e-3 + 3e-3));
                t += 1_000_000;
            }
            let r = w.evaluate(&crate::evaluate::EvalParams::default());
            r[0].planes[0].max_overcut_mm
        };
        let still = run(false, 2000);
        let slipped = run(true, 2000);
        assert!(still < 0.05, "{still}");
        assert!((slipped - 0.4).abs() < 0.1, "{slipped}");
        // The spindle stops 10 ms after the slip ended, as the gate stops it.
        let stopped = run(true, 1015);
        assert!((stopped - 0.4).abs() < 0.1, "{stopped}");
    }

    #[test]
    fn hand_pushes_follow_the_script() {
        let mut w = World::new(3e-3, ForceParams::default());
        let push = Wrench {
            force_n: Vector3::new(5.0, 0.0, 0.0),
            torque_nm: Vector3::zeros(),
        };
        w.set_hand_pushes(vec![HandPush {
            start_ns: 100,
            end_ns: 200,
            wrench_robot: push,
        }]);
        assert_eq!(w.hand_wrench_robot(99).force_n.x, 0.0);
        assert_eq!(w.hand_wrench_robot(100).force_n.x, 5.0);
        assert_eq!(w.hand_wrench_robot(200).force_n.x, 0.0);
    }
}
