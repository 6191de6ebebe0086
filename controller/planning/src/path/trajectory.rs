//! The timed trajectory in the robot frame and its sampler. Sampling is O(1) amortised with a
//! [`Cursor`] for monotone (variable-step) trajectory time, allocates nothing and never panics:
//! the 1 kHz loop calls it.

use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector3};
use safety::Joints;

use super::{SegmentKind, Trapezoid};
use crate::plan::Plane;
use kinematics::Config;

/// One timed straight segment, robot frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Segment {
    /// What it does.
    pub kind: SegmentKind,
    /// Plane index in the plan (transits carry the plane they lead to, exits the one they
    /// leave).
    pub plane: usize,
    /// Layer index, 0 at the top.
    pub layer: usize,
    /// Pass index within the layer.
    pub pass: usize,
    /// Trajectory time at its start, s.
    pub t0_s: f64,
    /// Its velocity profile over `u ∈ [0, 1]`.
    pub profile: Trapezoid,
    /// Tool centre at the start, robot frame, m.
    pub from: Point3<f64>,
    /// Tool centre at the end, robot frame, m.
    pub to: Point3<f64>,
    /// `robot_from_tool` rotation at the start.
    pub from_rot: UnitQuaternion<f64>,
    /// `robot_from_tool` rotation at the end.
    pub to_rot: UnitQuaternion<f64>,
    /// Nominal speed (the plan's feed for cuts), m/s.
    pub speed_m_s: f64,
    /// Rotation vector from `from_rot` to `to_rot` (robot frame), rad.
    pub turn: Vector3<f64>,
    /// The joints at its start as the reachability check tracked them (joint 6's winding
    /// along the path included): where to bring the arm to start following here.
    pub start_joints: Joints,
}

impl Segment {
    /// Duration, s.
    pub fn duration_s(&self) -> f64 {
        self.profile.duration()
    }

    /// Path length of the tool centre, m.
    pub fn length_m(&self) -> f64 {
        (self.to - self.from).norm()
    }
}

/// Per-plane figures of a trajectory.
#[derive(Debug, Clone, PartialEq)]
pub struct PlaneSummary {
    /// Plane index in the plan.
    pub plane: usize,
    /// Plane name.
    pub name: String,
    /// Layer thicknesses, top down, m.
    pub layers_m: Vec<f64>,
    /// Tool-centre path length of the plane's segments (its passes and the transit into it), m.
    pub path_length_m: f64,
    /// Their duration, s.
    pub estimated_s: f64,
    /// Trajectory time when the plane's segments begin, s.
    pub t_start_s: f64,
    /// Tool spin about its axis chosen for the plane, rad.
    pub tool_spin_rad: f64,
    /// Smallest singularity closeness along the plane (1 = at the planning threshold).
    pub min_singularity_closeness: f64,
    /// Smallest distance of any joint from its limit along the plane, rad.
    pub min_limit_distance_rad: f64,
}

/// Where sampling left off: the segment of the last sample. Start with `Cursor::default()`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Cursor {
    segment: usize,
}

impl Cursor {
    /// The segment of the last sample.
    pub fn segment(&self) -> usize {
        self.segment
    }
}

/// The target at one trajectory time.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sample {
    /// Trajectory time of the sample (the request clamped to `[0, duration]`), s.
    pub s: f64,
    /// Target tool pose.
    pub robot_from_tool: Isometry3<f64>,
    /// Tool-centre velocity at trajectory rate 1 (multiply by the loop's scale), m/s.
    pub velocity_m_s: Vector3<f64>,
    /// Tool angular velocity at trajectory rate 1, rad/s.
    pub angular_velocity_rad_s: Vector3<f64>,
    /// Segment kind.
    pub kind: SegmentKind,
    /// Plane index (into the plan's planes and [`Trajectory::planes_robot`]).
    pub plane: usize,
    /// Layer index.
    pub layer: usize,
    /// Pass index within the layer.
    pub pass: usize,
    /// The segment's nominal speed (the feed for cuts), m/s.
    pub feed_m_s: f64,
    /// Segment index.
    pub segment: usize,
    /// `s` has reached the end: the pose is the final one and velocities are zero.
    pub finished: bool,
}

/// A checked, timed tool trajectory in the robot frame.
#[derive(Debug, Clone, PartialEq)]
pub struct Trajectory {
    pub(super) segments: Vec<Segment>,
    pub(super) config: Config,
    pub(super) start_joints: Joints,
    pub(super) planes: Vec<PlaneSummary>,
    pub(super) planes_robot: Vec<Plane>,
    pub(super) robot_from_ct: Isometry3<f64>,
}

impl Trajectory {
    /// The segments, in time order.
    pub fn segments(&self) -> &[Segment] {
        &self.segments
    }

    /// Total duration at trajectory rate 1, s.
    pub fn duration_s(&self) -> f64 {
        self.segments
            .last()
            .map_or(0.0, |s| s.t0_s + s.duration_s())
    }

    /// The arm configuration the whole trajectory keeps (pass it to `IkOptions::config`).
    pub fn config(&self) -> Config {
        self.config
    }

    /// The joints at the first sample (bring the arm there before starting).
    pub fn start_joints(&self) -> Joints {
        self.start_joints
    }

    /// Per-plane figures.
    pub fn planes(&self) -> &[PlaneSummary] {
        &self.planes
    }

    /// The plan's planes in the robot frame, indexed like [`Sample::plane`] (for the gate's
    /// active constraint).
    pub fn planes_robot(&self) -> &[Plane] {
        &self.planes_robot
    }

    /// The registration the trajectory was planned with.
    pub fn robot_from_ct(&self) -> &Isometry3<f64> {
        &self.robot_from_ct
    }

    /// Total tool-centre path length, m.
    pub fn path_length_m(&self) -> f64 {
        self.segments.iter().map(Segment::length_m).sum()
    }

    /// The target at trajectory time `s`. Moves the cursor forward (or back, if `s` went
    /// back) to the segment holding `s`: O(1) amortised for monotone `s`. Non-finite `s` is
    /// read as the cursor's segment start. No allocation, no panic.
    pub fn sample(&self, cursor: &mut Cursor, s: f64) -> Sample {
        let n = self.segments.len();
        let Some(last) = self.segments.last() else {
            return Sample {
                s: 0.0,
                robot_from_tool: Isometry3::identity(),
                velocity_m_s: Vector3::zeros(),
                angular_velocity_rad_s: Vector3::zeros(),
                kind: SegmentKind::Rapid,
                plane: 0,
                layer: 0,
                pass: 0,
                feed_m_s: 0.0,
                segment: 0,
                finished: true,
            };
        };
        let end = last.t0_s + last.duration_s();
        let mut i = cursor.segment.min(n - 1);
        let s = if s.is_finite() {
            s.clamp(0.0, end)
        } else {
            self.segments[i].t0_s
        };
        while i + 1 < n && s >= self.segments[i + 1].t0_s {
            i += 1;
        }
        while i > 0 && s < self.segments[i].t0_s {
            i -= 1;
        }
        cursor.segment = i;
        let seg = &self.segments[i];
        let finished = s >= end;
        let (u, ud) = if finished {
            (1.0, 0.0)
        } else {
            seg.profile.at(s - seg.t0_s)
        };
        let p = seg.from + (seg.to - seg.from) * u;
        let rot = if seg.turn.norm_squared() > 0.0 {
            slerp(&seg.from_rot, &seg.to_rot, u)
        } else {
            seg.from_rot
        };
        Sample {
            s,
            robot_from_tool: Isometry3::from_parts(Translation3::from(p.coords), rot),
            velocity_m_s: (seg.to - seg.from) * ud,
            angular_velocity_rad_s: seg.turn * ud,
            kind: seg.kind,
            plane: seg.plane,
            layer: seg.layer,
            pass: seg.pass,
            feed_m_s: seg.speed_m_s,
            segment: i,
            finished,
        }
    }
}

/// Samples of a trajectory at a fixed control period, from `s = 0` to the end inclusive
/// ([`Trajectory::samples`]). Allocation-free; the loop itself, whose step the gate scales,
/// calls [`Trajectory::sample`] with its own cursor instead.
#[derive(Debug, Clone)]
pub struct Samples<'a> {
    trajectory: &'a Trajectory,
    cursor: Cursor,
    dt_s: f64,
    k: u64,
    done: bool,
}

impl Iterator for Samples<'_> {
    type Item = Sample;

    fn next(&mut self) -> Option<Sample> {
        if self.done {
            return None;
        }
        let s = self
            .trajectory
            .sample(&mut self.cursor, self.k as f64 * self.dt_s);
        self.k += 1;
        // A bad period yields the start only.
        self.done = s.finished || self.dt_s <= 0.0;
        Some(s)
    }
}

impl Trajectory {
    /// An iterator over samples every `dt_s` seconds of trajectory time (the last one at the
    /// end, `finished`). A non-positive or non-finite period yields only the start.
    pub fn samples(&self, dt_s: f64) -> Samples<'_> {
        let dt_s = if dt_s.is_finite() && dt_s > 0.0 {
            dt_s
        } else {
            0.0
        };
        Samples {
            trajectory: self,
            cursor: Cursor::default(),
            dt_s,
            k: 0,
            done: false,
        }
    }
}

/// Spherical interpolation that never panics (same rotations interpolate to the first).
#[inline]
pub(crate) fn slerp(
    a: &UnitQuaternion<f64>,
    b: &UnitQuaternion<f64>,
    t: f64,
) -> UnitQuaternion<f64> {
    a.try_slerp(b, t, 1e-12).unwrap_or(*a)
}
