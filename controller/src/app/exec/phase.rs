//! Where the job is ([`Phase`]), where the tool is along it ([`Position`]), and the setpoint it
//! asks for ([`Request`]): the plain data the execution state machine works on.

use nalgebra::Isometry3;
use safety::Joints;
use wire::Bone;

use crate::path::{Cursor, JointMove};

/// Where the job is.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub enum Phase {
    /// No job.
    #[default]
    None,
    /// Joint move to `bone`'s trajectory at `s`: its start, or a layer's start after a
    /// replanning.
    Transfer {
        /// The bone.
        bone: Bone,
        /// The move.
        mv: JointMove,
        /// Time along it, s.
        t: f64,
        /// Trajectory time the move leads to, s.
        s: f64,
        /// The trajectory's tracked joints there (the move's end).
        to: Joints,
    },
    /// Out of the bone along the plane's normal, orientation kept, before a [`Phase::Transfer`]
    /// to `bone`'s trajectory at `s`.
    Retreat {
        /// The bone.
        bone: Bone,
        /// The pose the move starts from.
        from: Isometry3<f64>,
        /// The pose it ends at: `from` raised to the layer's rapid height.
        to: Isometry3<f64>,
        /// Time along the move, s.
        t: f64,
        /// Its duration, s.
        duration_s: f64,
        /// Trajectory time the transfer after it leads to, s.
        s: f64,
        /// The trajectory's tracked joints there.
        q_to: Joints,
    },
    /// Following `bone`'s trajectory.
    Follow {
        /// The bone.
        bone: Bone,
        /// Trajectory time, s.
        s: f64,
        /// Sampling cursor.
        cursor: Cursor,
    },
    /// Straight back to `bone`'s trajectory at `s`.
    Rejoin {
        /// The bone.
        bone: Bone,
        /// The pose the move starts from.
        from: Isometry3<f64>,
        /// Trajectory time it rejoins at.
        s: f64,
        /// Time along the move, s.
        t: f64,
        /// Its duration, s.
        duration_s: f64,
    },
    /// Every bone done.
    Done,
}

/// Where the tool is along the job, for logs and the jog's plane.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Position {
    /// The bone.
    pub bone: Bone,
    /// Plane index.
    pub plane: usize,
    /// Layer index.
    pub layer: usize,
    /// Pass index.
    pub pass: usize,
    /// Segment kind (`"transfer"`, `"rejoin"`, or the path segment's).
    pub segment: &'static str,
}

/// The setpoint the job asks for this cycle.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Request {
    /// Joint setpoint, rad.
    pub q_rad: Joints,
    /// Joint velocity feed-forward, rad/s.
    pub qd_rad_s: Joints,
    /// The bone it works on.
    pub bone: Bone,
    /// The plane whose constraint applies, when in material.
    pub plane: Option<usize>,
    /// The move goes through bone (the active constraint applies).
    pub in_material: bool,
}
