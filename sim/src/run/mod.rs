//! Simulated runs of the whole system: the controller's loop on the simulated arm, sensor and
//! bones, on simulated time — `tka-sim cut`, and the surgery, jog, accuracy and fault
//! campaigns built on it.

pub mod budget;
pub mod budget_plots;
pub mod campaign;
pub mod campaign_plots;
pub mod cut;
pub mod devices;
pub mod faults;
pub mod job;
pub mod jog;
pub mod recovery;
pub(crate) mod registrars;
pub mod rig;
pub mod surgery;
pub mod surgery_html;

pub use job::{
    ACTIVITIES, GivenRegistration, JobHooks, JobOptions, JobOutcome, MeasuredRow, MeasuredStats,
    PlaneClock, SimIo, run_job, run_job_on,
};
pub use rig::{HardwareParams, Stage, Theatre, TheatreBone};
