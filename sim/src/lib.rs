//! The kinematic simulator: arm servos, wrist force sensor, bone material removal and the
//! digitizer, behind the same traits as the hardware (`controller::hw`), and the evaluation of
//! how well the bone was cut.

pub mod arm;
pub mod basin;
pub mod bone;
pub mod cutting;
pub mod digitizer;
pub mod error;
pub mod evaluate;
pub mod ft;
pub mod monitor;
pub mod peers;
pub mod realism;
pub mod run;

pub use error::Error;
