//! Wiring a controller: the arm and the configuration a job's plans call for, the channels the
//! loop talks through (planned bones in, replaced ones back, telemetry out, the operator's
//! commands), and the far ends of those channels for whoever plays the planner and the logger.
//!
//! One set-up for every caller: the session (`tka-controller run`, `tka-sim surgery`) hands
//! the far ends to its planner and logger threads; the controller's tests and benchmark, and
//! the simulator's in-process runs (`tka-sim cut`, the campaigns, the fault scenarios), keep
//! them and play those parts themselves.
//!
//! ```
//! use controller::app::{BonePlan, Wiring};
//! use controller::modes::Mode;
//!
//! # fn main() -> Result<(), controller::app::AppError> {
//! let plan = concat!(env!("CARGO_MANIFEST_DIR"), "/../data/plans/tibia.toml");
//! // The loop's crate parses no mesh format: the caller hands it the model reader.
//! let tibia = BonePlan::load(plan.as_ref(), registration::io::read_model_points)?;
//! let wiring = Wiring::for_plans(&[tibia], 1000.0)?;
//! assert_eq!(wiring.config.period_ns(), 1_000_000);
//! let wired = wiring.build()?;
//! assert_eq!(wired.ctl.mode(), Mode::Boot);
//! # Ok(())
//! # }
//! ```

use crossbeam_channel::{Receiver, Sender, TrySendError, bounded};

use super::cycle::{Controller, ControllerParts};
use super::job::{BonePlan, PlannedBone};
use super::{AppError, ControllerConfig};
use crate::kinematics::Puma560;
use crate::operator::OperatorPort;
use crate::registration_intake::BoneBinding;
use crate::telemetry::{self, Telemetry, TelemetryTx};

/// Planned bones the loop's inbox holds unless told otherwise.
pub const INBOX_CAPACITY: usize = 8;
/// Replaced trajectories the recycling channel holds unless told otherwise.
pub const RECYCLE_CAPACITY: usize = 8;

/// Where the loop's inbox of planned bones comes from.
#[derive(Debug)]
enum Inbox {
    /// A new channel of this capacity.
    Capacity(usize),
    /// A channel the caller made (and keeps a sender of).
    Given(Sender<Box<PlannedBone>>, Receiver<Box<PlannedBone>>),
}

/// What a [`Controller`] is built from, and how its channels are made. See the module
/// documentation.
#[derive(Debug)]
pub struct Wiring {
    /// Rates, limits, the gate's and the jog's configuration.
    pub config: ControllerConfig,
    /// The arm model the controller commands with (its tool included).
    pub arm: Puma560,
    /// The job's bones, in the order they are cut.
    pub order: Vec<BoneBinding>,
    inbox: Inbox,
    recycle_capacity: usize,
    /// `None`: records are discarded (a run without a log).
    telemetry_capacity: Option<usize>,
    operator: Option<OperatorPort>,
}

/// A controller and the far ends of its channels. The controller sees a channel closed once
/// its far end is dropped: keep them as long as it runs.
#[derive(Debug)]
pub struct Wired {
    /// The controller, in `Boot`.
    pub ctl: Controller,
    /// The planner's end of the inbox: planned bones for the loop.
    pub planned: Sender<Box<PlannedBone>>,
    /// Trajectories the loop replaced, to be freed off the loop thread.
    pub recycled: Receiver<Box<PlannedBone>>,
    /// The loop's telemetry (never yields a record when it is discarded).
    pub telemetry: Receiver<Telemetry>,
}

impl Wiring {
    /// The wiring of `config`, `arm` and the bones `order`, with the default channels: an
    /// inbox of [`INBOX_CAPACITY`], a recycling channel of [`RECYCLE_CAPACITY`], telemetry of
    /// [`telemetry::CHANNEL_CAPACITY`] cycle records, no operator.
    pub fn new(config: ControllerConfig, arm: Puma560, order: Vec<BoneBinding>) -> Wiring {
        Wiring {
            config,
            arm,
            order,
            inbox: Inbox::Capacity(INBOX_CAPACITY),
            recycle_capacity: RECYCLE_CAPACITY,
            telemetry_capacity: Some(telemetry::CHANNEL_CAPACITY),
            operator: None,
        }
    }

    /// The wiring a job of `plans` calls for, cut in that order at `rate_hz`: the Puma 560
    /// carrying the plans' tool (one tool for every plan) and its [`ControllerConfig`], each
    /// bone bound to its plan's models ([`BonePlan::binding`]).
    pub fn for_plans(plans: &[BonePlan], rate_hz: f64) -> Result<Wiring, AppError> {
        let first = plans
            .first()
            .ok_or_else(|| AppError::Config("no plan given".into()))?;
        let tool = first.plan.tool;
        if let Some(other) = plans.iter().find(|p| p.plan.tool != tool) {
            return Err(AppError::Config(format!(
                "{}: its tool differs from {}'s: one controller mills with one tool",
                other.plan.source.display(),
                first.plan.source.display()
            )));
        }
        let arm = Puma560::corke().with_tool(tool.flange_from_tool);
        let config = ControllerConfig::new(&arm, &tool, rate_hz)?;
        let order = plans.iter().map(BonePlan::binding).collect();
        Ok(Wiring::new(config, arm, order))
    }

    /// An inbox of planned bones holding `capacity`.
    #[must_use]
    pub fn inbox_capacity(mut self, capacity: usize) -> Wiring {
        self.inbox = Inbox::Capacity(capacity);
        self
    }

    /// The inbox is `channel`, whose sender the caller also keeps (to hand the loop a bone
    /// planned for a new registration later).
    #[must_use]
    pub fn inbox(
        mut self,
        (tx, rx): (Sender<Box<PlannedBone>>, Receiver<Box<PlannedBone>>),
    ) -> Wiring {
        self.inbox = Inbox::Given(tx, rx);
        self
    }

    /// A recycling channel holding `capacity` (0: a rendezvous channel, full unless a
    /// receiver waits on it).
    #[must_use]
    pub fn recycle_capacity(mut self, capacity: usize) -> Wiring {
        self.recycle_capacity = capacity;
        self
    }

    /// A telemetry channel of `capacity` cycle records (plus the events' reserve,
    /// [`telemetry::EVENT_RESERVE`]).
    #[must_use]
    pub fn telemetry_capacity(mut self, capacity: usize) -> Wiring {
        self.telemetry_capacity = Some(capacity);
        self
    }

    /// No telemetry channel: the loop's records are discarded, none counts as dropped.
    #[must_use]
    pub fn discard_telemetry(mut self) -> Wiring {
        self.telemetry_capacity = None;
        self
    }

    /// Operator commands come through `port` (stdin, the iceoryx2 operator service).
    #[must_use]
    pub fn operator(mut self, port: OperatorPort) -> Wiring {
        self.operator = Some(port);
        self
    }

    /// Makes the channels and the controller (in `Boot`; every allocation of the loop happens
    /// here).
    pub fn build(self) -> Result<Wired, AppError> {
        let (planned, inbox) = match self.inbox {
            Inbox::Capacity(n) => bounded(n),
            Inbox::Given(tx, rx) => (tx, rx),
        };
        let (recycle, recycled) = bounded(self.recycle_capacity);
        let (telemetry_tx, telemetry) = match self.telemetry_capacity {
            Some(n) => telemetry::channel(n),
            None => (TelemetryTx::discard(), crossbeam_channel::never()),
        };
        let ctl = Controller::new(ControllerParts {
            config: self.config,
            arm: self.arm,
            order: &self.order,
            planned: inbox,
            recycle,
            telemetry: telemetry_tx,
            operator: self.operator,
        })?;
        Ok(Wired {
            ctl,
            planned,
            recycled,
            telemetry,
        })
    }
}

impl Wired {
    /// Hands the loop a planned bone, as the planner thread does; refused, not waited for,
    /// when the inbox is full or closed.
    pub fn send_planned(&self, planned: PlannedBone) -> Result<(), AppError> {
        self.planned
            .try_send(Box::new(planned))
            .map_err(|e| match e {
                TrySendError::Full(_) => {
                    AppError::Config("the inbox of planned bones is full".into())
                }
                TrySendError::Disconnected(_) => {
                    AppError::Config("the inbox of planned bones is closed".into())
                }
            })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::app::plan_bone;
    use crate::modes::Mode;

    fn tibia() -> BonePlan {
        let plan = concat!(env!("CARGO_MANIFEST_DIR"), "/../data/plans/tibia.toml");
        BonePlan::load(plan.as_ref(), registration::io::read_model_points).unwrap()
    }

    #[test]
    fn the_plans_give_the_arm_its_tool_and_each_bone_its_models() {
        let plan = tibia();
        let w = Wiring::for_plans(std::slice::from_ref(&plan), 500.0).unwrap();
        assert_eq!(*w.arm.flange_from_tool(), plan.plan.tool.flange_from_tool);
        assert_eq!(w.config.rate_hz, 500.0);
        assert_eq!(w.order, [plan.binding()]);
        assert!(Wiring::for_plans(&[], 1000.0).is_err());
        let mut other = plan.clone();
        other.plan.tool.radius_m *= 2.0;
        let e = Wiring::for_plans(&[plan, other], 1000.0).unwrap_err();
        assert!(e.to_string().contains("one tool"), "{e}");
    }

    #[test]
    fn the_far_ends_are_the_planners_and_the_loggers() {
        let plan = tibia();
        let w = Wiring::for_plans(std::slice::from_ref(&plan), 1000.0)
            .unwrap()
            .inbox_capacity(1)
            .telemetry_capacity(4);
        let wired = w.build().unwrap();
        assert_eq!(wired.ctl.mode(), Mode::Boot);
        let pose = plan.plan.default_robot_from_ct;
        let planned = || plan_bone(&plan, &Puma560::corke(), &pose, 1).unwrap();
        wired.send_planned(planned()).unwrap();
        assert!(
            wired.send_planned(planned()).is_err(),
            "an inbox of one is full"
        );
        assert_eq!(wired.planned.capacity(), Some(1));
        assert_eq!(wired.recycled.capacity(), Some(RECYCLE_CAPACITY));
        assert_eq!(
            wired.telemetry.capacity(),
            Some(4 + telemetry::EVENT_RESERVE)
        );
        let Wired {
            ctl, planned: tx, ..
        } = wired;
        drop(ctl);
        assert!(
            tx.try_send(Box::new(planned())).is_err(),
            "the loop is gone"
        );
    }

    #[test]
    fn a_run_without_a_log_discards_its_telemetry() {
        let w = Wiring::for_plans(&[tibia()], 1000.0)
            .unwrap()
            .discard_telemetry();
        let wired = w.build().unwrap();
        assert_eq!(wired.telemetry.try_recv().ok(), None);
        assert_eq!(wired.ctl.telemetry_dropped(), 0);
    }

    #[test]
    fn a_given_inbox_is_the_callers() {
        let (tx, rx) = bounded(3);
        let w = Wiring::for_plans(&[tibia()], 1000.0)
            .unwrap()
            .inbox((tx, rx));
        let wired = w.build().unwrap();
        assert_eq!(wired.planned.capacity(), Some(3));
    }
}
