//! Puma 560 kinematics: the arm model, forward kinematics, the geometric Jacobian, analytic
//! inverse kinematics (all eight configurations), the choice of the solution the loop should
//! command, singularities and damped least squares. Nothing here allocates or panics: every
//! function is safe to call from the 1 kHz loop.
//!
//! The model is the standard-DH Puma 560 of Peter Corke's Robotics Toolbox
//! (`models.DH.Puma560`), checked against it to 1e-9 in `controller/kinematics/tests/kinematics_oracle.rs`.
//! Frames: `robot` (the arm's base frame, the frame of the whole controller), `base` (DH frame
//! 0), `flange` (DH frame 6), `tool` (the burr centre). Poses compose right to left:
//! `robot_from_tool = robot_from_base · base_from_flange(q) · flange_from_tool`.
//!
//! # The loop's call
//!
//! Each cycle the loop asks for the joints that put the tool at the trajectory's target pose,
//! nearest the present joints and inside the limits:
//!
//! ```
//! use kinematics::{IkOptions, Puma560};
//! use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
//!
//! let arm = Puma560::corke(); // or .with_tool(flange_from_tool) for the burr
//! let opts = IkOptions::default();
//! let q_now = [0.1, 0.8, -2.6, 0.2, 0.7, 0.1];
//! let target = arm.fk(&q_now) * Isometry3::translation(0.0, 0.0, 0.001); // 1 mm further
//! let sol = arm.ik_nearest(&target, &q_now, &opts).expect("reachable");
//! assert!((arm.fk(&sol.q_rad).translation.vector - target.translation.vector).norm() < 1e-9);
//! ```
//!
//! [`Puma560::ik_nearest`] takes the analytic solution nearest `q_now` among those inside the
//! limits (less a margin). When that solution is near a wrist, elbow or shoulder singularity
//! (thresholds in [`IkOptions`]), it takes a damped-least-squares step from `q_now` instead, so
//! the joint rates stay bounded while the pose error stays small; the result says which
//! ([`IkMethod`]) and how large the remaining error is.

mod fk;
mod ik;
mod limits;
mod nearest;

pub use fk::Singularity;
pub use ik::{Config, IkSolutions};
pub use limits::{JointLimits, WrapIntoLimits, puma560_limits, wrap_into, wrap_pi};
pub use nearest::{IkError, IkMethod, IkOptions, IkResult, SingularityThresholds};

use core::f64::consts::FRAC_PI_2;

use nalgebra::{Isometry3, Matrix3, Vector3};
use safety::Joints;
use safety::types::ToolKinematics;

/// One link in standard Denavit–Hartenberg form: `A = Rz(θ) · Tz(d) · Tx(a) · Rx(α)` with
/// `θ = q + offset`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DhLink {
    /// Link length `a`, m.
    pub a_m: f64,
    /// Link twist `α`, rad.
    pub alpha_rad: f64,
    /// Link offset `d`, m.
    pub d_m: f64,
    /// Joint angle offset, rad.
    pub offset_rad: f64,
}

/// The Puma 560 arm: its DH chain, joint limits, and the base and tool transforms.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Puma560 {
    links: [DhLink; 6],
    cos_alpha: [f64; 6],
    sin_alpha: [f64; 6],
    limits: JointLimits,
    robot_from_base: Isometry3<f64>,
    flange_from_tool: Isometry3<f64>,
    base_from_robot: Isometry3<f64>,
    tool_from_flange: Isometry3<f64>,
}

impl Puma560 {
    /// The Robotics Toolbox's Puma 560 (`models.DH.Puma560`, standard DH, metres), its classic
    /// joint limits, identity base and tool.
    pub fn corke() -> Self {
        let l = |a_m, alpha_rad, d_m| DhLink {
            a_m,
            alpha_rad,
            d_m,
            offset_rad: 0.0,
        };
        let links = [
            // 26.45 in, as the toolbox computes it (0.6718299999999999, one ulp below 0.67183).
            l(0.0, FRAC_PI_2, 26.45 * 0.0254),
            l(0.4318, 0.0, 0.0),
            l(0.0203, -FRAC_PI_2, 0.15005),
            l(0.0, FRAC_PI_2, 0.4318),
            l(0.0, -FRAC_PI_2, 0.0),
            l(0.0, 0.0, 0.0),
        ];
        Self {
            links,
            cos_alpha: links.map(|k| k.alpha_rad.cos()),
            sin_alpha: links.map(|k| k.alpha_rad.sin()),
            limits: crate::puma560_limits(),
            robot_from_base: Isometry3::identity(),
            flange_from_tool: Isometry3::identity(),
            base_from_robot: Isometry3::identity(),
            tool_from_flange: Isometry3::identity(),
        }
    }

    /// The same arm mounted at `robot_from_base` (the toolbox's `base`).
    #[must_use]
    pub fn with_base(mut self, robot_from_base: Isometry3<f64>) -> Self {
        self.robot_from_base = robot_from_base;
        self.base_from_robot = robot_from_base.inverse();
        self
    }

    /// The same arm carrying a tool whose centre point is `flange_from_tool` (the toolbox's
    /// `tool`; for the burr, the TCP offset of the plan).
    #[must_use]
    pub fn with_tool(mut self, flange_from_tool: Isometry3<f64>) -> Self {
        self.flange_from_tool = flange_from_tool;
        self.tool_from_flange = flange_from_tool.inverse();
        self
    }

    /// The same arm with other joint limits.
    #[must_use]
    pub fn with_limits(mut self, limits: JointLimits) -> Self {
        self.limits = limits;
        self
    }

    /// The same arm with other DH links (a calibrated arm, or the simulator's "true" arm
    /// that differs from the nominal model).
    #[must_use]
    pub fn with_links(mut self, links: [DhLink; 6]) -> Self {
        self.links = links;
        self.cos_alpha = links.map(|k| k.alpha_rad.cos());
        self.sin_alpha = links.map(|k| k.alpha_rad.sin());
        self
    }

    /// The DH links.
    pub fn links(&self) -> &[DhLink; 6] {
        &self.links
    }

    /// The joint limits.
    pub fn limits(&self) -> &JointLimits {
        &self.limits
    }

    /// `robot_from_base`.
    pub fn robot_from_base(&self) -> &Isometry3<f64> {
        &self.robot_from_base
    }

    /// `flange_from_tool`.
    pub fn flange_from_tool(&self) -> &Isometry3<f64> {
        &self.flange_from_tool
    }

    /// The link transform `A_i(q)` as a rotation and a translation.
    #[inline]
    fn link(&self, i: usize, q: f64) -> (Matrix3<f64>, Vector3<f64>) {
        let k = &self.links[i];
        let (st, ct) = (q + k.offset_rad).sin_cos();
        let (ca, sa) = (self.cos_alpha[i], self.sin_alpha[i]);
        let r = Matrix3::new(ct, -st * ca, st * sa, st, ct * ca, -ct * sa, 0.0, sa, ca);
        (r, Vector3::new(k.a_m * ct, k.a_m * st, k.d_m))
    }
}

impl Default for Puma560 {
    fn default() -> Self {
        Self::corke()
    }
}

impl ToolKinematics for Puma560 {
    fn robot_from_tool(&self, q_rad: &Joints) -> Isometry3<f64> {
        self.fk(q_rad)
    }
}
