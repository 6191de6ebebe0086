//! Quick re-registration after the bone moved on the table (issue 15, "Recovery"): the
//! fixation slipped (0.2–5 mm, up to 1–2°) or crept, the bone-motion monitor stopped the
//! controller, and the operator digitizes a few new points (10–30, plus the check points). The
//! registration starts from the previous one — or from the previous one moved by the monitor's
//! measured displacement — and runs the protocol ([`crate::protocol::register`]) with a budget
//! for a small move: one level of restarts (20°, the level the verdict reads its rivals from)
//! instead of five, the outlier pass and the envelope stage kept.
//!
//! What it adds to a full registration:
//! - at least [`MIN_POINTS`] points ([`Error::TooFewDataPoints`] names the count);
//! - the move from the previous registration, reported ([`Move`]: at the data centroid, at the
//!   targets, the angle) and bounded ([`QuickOptions::max_move`], [`QuickOptions::max_rotation`]):
//!   beyond it [`Error::MovedTooFar`] — a move that large is not a slip a few points can follow;
//! - conditioning in the verdict ([`judge`]): few points on a small patch may leave a rotation
//!   free, which the previous pose then fills in unseen; a weakest constraint below
//!   [`QuickOptions::min_constraint`] or a predicted TRE at the targets above
//!   [`QuickOptions::max_predicted_tre`] is refused, whatever the RMS;
//! - with the monitor's displacement ([`MonitorHint`]) the start is the previous pose moved by
//!   it, and the verdict refuses a registration whose move disagrees with it.

use crate::Error;
use crate::geometry::{centroid, transform_difference};
use crate::protocol::{Init, Options, Registration, register};
use crate::restarts::Schedule;
use crate::surface::Surface;
use crate::verdict::{Criteria, Verdict};
use nalgebra::{Isometry3, Point3};

/// Fewest new points a quick re-registration accepts.
pub const MIN_POINTS: usize = 10;

/// The monitor's measured displacement of the bone since the previous registration.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MonitorHint {
    /// Data frame: a point of the bone that was at `p` is now at `moved_from_registered · p`
    /// (the controller's `safety::BoneMotionStatus::moved_from_registered`, in the robot frame,
    /// conjugated into the data frame when a tracker is in between).
    pub moved_from_registered: Isometry3<f64>,
    /// The registration's move may differ from it by this much at the data centroid, metres…
    pub tolerance_distance: f64,
    /// …and by this angle, radians.
    pub tolerance_angle: f64,
}

impl MonitorHint {
    /// The hint with the default tolerances: 1 mm and 1° (a monitor reads a reference fixed to
    /// the bone to tens of µm; the tolerance covers the registration's own error and a
    /// reference that moved on the bone a little).
    pub fn new(moved_from_registered: Isometry3<f64>) -> Self {
        MonitorHint {
            moved_from_registered,
            tolerance_distance: 1e-3,
            tolerance_angle: 1f64.to_radians(),
        }
    }
}

/// Settings of a quick re-registration. SI units.
#[derive(Debug, Clone, PartialEq)]
pub struct QuickOptions {
    /// The protocol (its schedule replaced by [`quick_schedule`] in [`QuickOptions::new`]).
    pub protocol: Options,
    /// Largest move followed, at the data centroid, metres (10 mm).
    pub max_move: f64,
    /// Largest rotation followed, radians (5°).
    pub max_rotation: f64,
    /// Smallest weakest-constraint figure accepted ([`crate::diagnostics`]; 0.01).
    pub min_constraint: f64,
    /// Largest predicted TRE at the targets accepted, metres (1 mm).
    pub max_predicted_tre: f64,
    /// The monitor's displacement, when there is one.
    pub monitor: Option<MonitorHint>,
}

impl QuickOptions {
    /// The defaults around `protocol` (whose schedule becomes [`quick_schedule`]).
    pub fn new(protocol: Options) -> Self {
        QuickOptions {
            protocol: Options {
                schedule: quick_schedule(),
                ..protocol
            },
            max_move: 10e-3,
            max_rotation: 5f64.to_radians(),
            min_constraint: 0.01,
            max_predicted_tre: 1e-3,
            monitor: None,
        }
    }
}

impl Default for QuickOptions {
    fn default() -> Self {
        QuickOptions::new(Options::default())
    }
}

/// The restart schedule of a small move: its first level only (20° about ± the data's principal
/// axes: six short runs), one round. The start is within a few degrees of the answer, so the
/// later levels (40°–120°, for escaping a far start) would find nothing; the 20° level stays
/// because the verdict reads the rivals a small patch leaves from it.
pub fn quick_schedule() -> Schedule {
    Schedule {
        levels: vec![20f64.to_radians()],
        axes: vec![6],
        max_rounds: 1,
        ..Schedule::default()
    }
}

/// How far the bone moved between two registrations.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Move {
    /// Data frame: a point of the bone that was at `p` is now at `moved_from_registered · p`.
    pub moved_from_registered: Isometry3<f64>,
    /// Displacement at the new data's centroid, metres.
    pub at_centroid: f64,
    /// Largest displacement over the targets, metres (`None` without targets).
    pub at_targets: Option<f64>,
    /// Rotation angle, radians.
    pub angle: f64,
}

impl Move {
    /// The move from `previous` to `now` (both `model_from_data`), measured at `centre` (data
    /// frame) and at `targets` (model frame).
    pub fn between(
        previous: &Isometry3<f64>,
        now: &Isometry3<f64>,
        centre: &Point3<f64>,
        targets: Option<&[Point3<f64>]>,
    ) -> Move {
        let moved_from_registered = now.inverse() * previous;
        // Where the bone point now at `centre` was before.
        let (angle, at_centroid) = transform_difference(
            &moved_from_registered.inverse(),
            &Isometry3::identity(),
            centre,
        );
        let (prev_dm, now_dm) = (previous.inverse(), now.inverse());
        let at_targets = targets.map(|t| {
            t.iter()
                .map(|p| (now_dm * p - prev_dm * p).norm())
                .fold(0.0, f64::max)
        });
        Move {
            moved_from_registered,
            at_centroid,
            at_targets,
            angle,
        }
    }
}

/// How the registration's move compares with the monitor's.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct MonitorCheck {
    /// The monitor's displacement at the data centroid, mm.
    pub moved_mm: f64,
    /// …and its angle, degrees.
    pub moved_deg: f64,
    /// How far the registration's move is from it at the data centroid, mm…
    pub disagreement_mm: f64,
    /// …and in angle, degrees.
    pub disagreement_deg: f64,
    /// Both within the tolerances.
    pub agrees: bool,
}

/// The outcome of [`reregister`].
#[derive(Debug, Clone, PartialEq)]
pub struct Reregistration {
    /// The protocol's result, from [`Reregistration::start`].
    pub registration: Registration,
    /// The previous `model_from_data`.
    pub previous: Isometry3<f64>,
    /// Where the protocol started: the previous registration, moved by the monitor's
    /// displacement when given.
    pub start: Isometry3<f64>,
    /// The move from the previous registration.
    pub moved: Move,
    /// The comparison with the monitor, when given.
    pub monitor: Option<MonitorCheck>,
}

/// Re-registers `data` (the new points, data frame, metres) to `surface` from the previous
/// `model_from_data`. `targets` (model frame) are where the move is also measured (the planned
/// cuts; `None`: the data centroid only).
///
/// Refused: fewer than [`MIN_POINTS`] points ([`Error::TooFewDataPoints`]), a move beyond
/// `max_move`/`max_rotation` ([`Error::MovedTooFar`]), and whatever [`register`] refuses.
pub fn reregister(
    surface: &Surface,
    data: &[Point3<f64>],
    previous: &Isometry3<f64>,
    targets: Option<&[Point3<f64>]>,
    opts: &QuickOptions,
) -> Result<Reregistration, Error> {
    if data.len() < MIN_POINTS {
        return Err(Error::TooFewDataPoints {
            count: data.len(),
            min: MIN_POINTS,
        });
    }
    let start = match &opts.monitor {
        Some(h) => previous * h.moved_from_registered.inverse(),
        None => *previous,
    };
    let registration = register(surface, data, &Init::Transform(start), &opts.protocol)?;
    let centre = centroid(data);
    let moved = Move::between(previous, &registration.model_from_data, &centre, targets);
    if !(moved.at_centroid <= opts.max_move && moved.angle <= opts.max_rotation) {
        return Err(Error::MovedTooFar {
            moved_mm: moved.at_centroid * 1e3,
            moved_deg: moved.angle.to_degrees(),
            max_mm: opts.max_move * 1e3,
            max_deg: opts.max_rotation.to_degrees(),
        });
    }
    let monitor = opts.monitor.as_ref().map(|h| {
        let (moved_deg, moved_mm) =
            transform_difference(&h.moved_from_registered, &Isometry3::identity(), &centre);
        let (dis_angle, dis_distance) = transform_difference(
            &moved.moved_from_registered,
            &h.moved_from_registered,
            &centre,
        );
        MonitorCheck {
            moved_mm: moved_mm * 1e3,
            moved_deg: moved_deg.to_degrees(),
            disagreement_mm: dis_distance * 1e3,
            disagreement_deg: dis_angle.to_degrees(),
            agrees: dis_distance <= h.tolerance_distance && dis_angle <= h.tolerance_angle,
        }
    });
    Ok(Reregistration {
        registration,
        previous: *previous,
        start,
        moved,
        monitor,
    })
}

/// The verdict on a re-registration: [`crate::verdict::judge`]'s checks, and those of a few
/// points ([`QuickOptions::min_constraint`], [`QuickOptions::max_predicted_tre`] at `targets`,
/// model frame) and of the monitor's agreement. Failed checks are reasons, as there.
pub fn judge(
    rr: &Reregistration,
    check_points: Option<&[f64]>,
    criteria: &Criteria,
    targets: &[Point3<f64>],
    opts: &QuickOptions,
) -> Verdict {
    let mut v = crate::verdict::judge(&rr.registration, check_points, criteria);
    let d = &rr.registration.diagnostics;
    if !(d.weakest_constraint >= opts.min_constraint) {
        v.reasons.push(format!(
            "invalid: too few points for a quick re-registration: {} is poorly constrained (weakest/strongest {:.4} < {:.4}); digitize points on surfaces that resist it",
            d.weakest().map_or("a direction", |w| w.name.as_str()),
            d.weakest_constraint,
            opts.min_constraint
        ));
    }
    let tre = d.max_predicted_tre(targets);
    if !(tre <= opts.max_predicted_tre) {
        v.reasons.push(format!(
            "invalid: predicted TRE {:.2} mm at the targets exceeds {:.2} mm: digitize more points, spread wider",
            tre * 1e3,
            opts.max_predicted_tre * 1e3
        ));
    }
    if let Some(m) = &rr.monitor
        && !m.agrees
    {
        v.reasons.push(format!(
            "invalid: the registration moved the bone {:.2} mm / {:.2}° from the previous one, {:.2} mm / {:.2}° away from the monitor's {:.2} mm / {:.2}°: check the monitor's reference and the points",
            rr.moved.at_centroid * 1e3,
            rr.moved.angle.to_degrees(),
            m.disagreement_mm,
            m.disagreement_deg,
            m.moved_mm,
            m.moved_deg
        ));
    }
    v.valid = v.reasons.is_empty();
    v
}

/// The `reregistration` object of RESULT.json.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct ReregistrationReport {
    /// The previous RESULT.json.
    pub previous: String,
    /// The previous `robot_from_ct`, mm.
    pub previous_robot_from_ct: crate::report::RowsMm,
    /// Where the protocol started (`model_from_data`, mm).
    pub start_model_from_data: crate::report::RowsMm,
    /// The bone's move from the previous registration, robot frame: a point of the bone that
    /// was at `p` is now at `moved_from_registered · p` (mm).
    pub moved_from_registered: crate::report::RowsMm,
    /// The move at the new points' centroid, mm.
    pub moved_mm: f64,
    /// The move's largest displacement over `--targets`, mm (`null` without).
    pub moved_at_targets_mm: Option<f64>,
    /// The move's rotation, degrees.
    pub moved_deg: f64,
    /// The bounds beyond which it is refused, mm and degrees.
    pub max_move_mm: f64,
    /// …
    pub max_move_deg: f64,
    /// New points given.
    pub points: usize,
    /// Fewest points accepted.
    pub min_points: usize,
    /// The conditioning bounds of the verdict.
    pub min_constraint: f64,
    /// …mm.
    pub max_predicted_tre_mm: f64,
    /// The comparison with the monitor's displacement (`null` without one).
    pub monitor: Option<MonitorCheck>,
}

impl ReregistrationReport {
    /// The report of `rr`; `previous` names the previous result, `robot_from_data` the tracker
    /// calibration (identity: the data are in the robot frame).
    pub fn new(
        rr: &Reregistration,
        previous: &str,
        robot_from_data: &Isometry3<f64>,
        opts: &QuickOptions,
    ) -> Self {
        use crate::geometry::to_rows_mm;
        let m = &rr.moved;
        ReregistrationReport {
            previous: previous.to_string(),
            previous_robot_from_ct: to_rows_mm(&(robot_from_data * rr.previous.inverse())),
            start_model_from_data: to_rows_mm(&rr.start),
            moved_from_registered: to_rows_mm(
                &(robot_from_data * m.moved_from_registered * robot_from_data.inverse()),
            ),
            moved_mm: m.at_centroid * 1e3,
            moved_at_targets_mm: m.at_targets.map(|v| v * 1e3),
            moved_deg: m.angle.to_degrees(),
            max_move_mm: opts.max_move * 1e3,
            max_move_deg: opts.max_rotation.to_degrees(),
            points: rr.registration.distances.len(),
            min_points: MIN_POINTS,
            min_constraint: opts.min_constraint,
            max_predicted_tre_mm: opts.max_predicted_tre * 1e3,
            monitor: rr.monitor,
        }
    }
}
