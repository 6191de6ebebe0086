//! The bones' poses as a state of the world (issue 15 §1): a bone fixed to the table still
//! moves. Sudden slips (a fixation pin giving way: 0.2–5 mm, any direction, with rotation), slow
//! creep (0.01–0.1 mm/s), a knock during a rapid, and the fixation's compliance under the
//! cutting force, from a seeded TOML script (`tka-sim surgery --bone-motion SCRIPT`, the fault
//! campaign's `bone_motion` scenarios; the format is in docs/bone-motion.md).
//!
//! The world applies the motion to the bone itself ([`crate::cutting::VoxelBone::set_robot_from_ct`]),
//! so the moved bone is what the burr cuts, what the height maps of its planes record (they
//! live in the bone's CT frame: the evaluation measures against the *moved* planned planes)
//! and what a digitizer touches. The simulated bone-motion monitor ([`crate::SimBoneMonitor`]) reads
//! the same state, and the script's monitor faults (dropouts, noise spikes) act on it.
//!
//! A bone's displacement `D` is a rigid transform of the robot frame: its true pose is
//! `D · robot_from_ct₀`, `robot_from_ct₀` the pose it was placed at. Rotations turn about the
//! bone's CT origin. Per step the state costs a few isometry products; nothing allocates.

use std::path::Path;

use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;
use serde::Deserialize;

use crate::error::Error;

/// When a scripted event starts.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Trigger {
    /// At this time of the world's clock, ns.
    At(u64),
    /// The first step at or after `after_ns` in which the world is in `condition`.
    When {
        /// The world's state that starts it.
        condition: Condition,
        /// Not before this time, ns.
        after_ns: u64,
    },
}

/// A state of the world a scripted event can wait for.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Condition {
    /// The spindle runs and the burr removes bone (a pass is cutting).
    Cutting,
    /// The spindle is off and the burr moves faster than [`RAPID_SPEED_M_S`] (a rapid).
    Rapid,
}

/// The burr speed above which a move with the spindle off counts as a rapid, m/s.
pub const RAPID_SPEED_M_S: f64 = 0.03;
/// The removal rate above which the spindle counts as cutting, m³/s (0.1 mm³/s).
pub const CUTTING_RATE_M3_S: f64 = 1e-10;

/// What a scripted event does.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum EventKind {
    /// The bone jumps by `translation_m` and turns by the rotation vector `rotation_rad` (about
    /// its CT origin, robot frame), smoothly over `duration_ns`.
    Slip {
        /// Translation, robot frame, m.
        translation_m: Vector3<f64>,
        /// Rotation vector, robot frame, rad.
        rotation_rad: Vector3<f64>,
        /// How long the slip takes, ns (≥ 1).
        duration_ns: u64,
    },
    /// The bone drifts at `velocity_m_s` for `duration_ns`.
    Creep {
        /// Drift velocity, robot frame, m/s.
        velocity_m_s: Vector3<f64>,
        /// How long it drifts, ns.
        duration_ns: u64,
    },
    /// The monitor delivers no samples for `duration_ns`.
    MonitorDropout {
        /// How long, ns.
        duration_ns: u64,
    },
    /// The monitor's readings carry an extra `translation_m` for `duration_ns` (the bone does
    /// not move).
    MonitorNoiseSpike {
        /// The false displacement, robot frame, m.
        translation_m: Vector3<f64>,
        /// How long, ns.
        duration_ns: u64,
    },
}

impl EventKind {
    /// How long the event acts, ns.
    pub fn duration_ns(&self) -> u64 {
        match *self {
            EventKind::Slip { duration_ns, .. }
            | EventKind::Creep { duration_ns, .. }
            | EventKind::MonitorDropout { duration_ns }
            | EventKind::MonitorNoiseSpike { duration_ns, .. } => duration_ns,
        }
    }

    /// Its name in the script (`slip`, `creep`, `monitor_dropout`, `monitor_noise_spike`).
    pub fn name(&self) -> &'static str {
        match self {
            EventKind::Slip { .. } => "slip",
            EventKind::Creep { .. } => "creep",
            EventKind::MonitorDropout { .. } => "monitor_dropout",
            EventKind::MonitorNoiseSpike { .. } => "monitor_noise_spike",
        }
    }
}

/// One scripted event on one bone.
#[derive(Debug, Clone, PartialEq)]
pub struct MotionEvent {
    /// The bone's name ("femur", "tibia").
    pub bone: String,
    /// When it starts.
    pub trigger: Trigger,
    /// What it does.
    pub kind: EventKind,
}

/// The fixation's compliance: the bone gives under the force the burr applies to it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Fixation {
    /// Stiffness of the bone's fixation, N/m.
    pub stiffness_n_per_m: f64,
    /// Time constant of its response, s.
    pub time_constant_s: f64,
}

/// A bone-motion script: what the bones do during a run.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct MotionScript {
    /// The seed the random directions were drawn with.
    pub seed: u64,
    /// Fixation compliance under the cutting force (none: rigid).
    pub fixation: Option<Fixation>,
    /// The events, in the file's order.
    pub events: Vec<MotionEvent>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct ScriptFile {
    #[serde(default)]
    seed: u64,
    fixation: Option<FixationFile>,
    #[serde(default)]
    event: Vec<EventFile>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct FixationFile {
    stiffness_n_per_mm: f64,
    #[serde(default = "default_fixation_ms")]
    time_constant_ms: f64,
}

fn default_fixation_ms() -> f64 {
    8.0
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct EventFile {
    kind: String,
    #[serde(default = "default_bone")]
    bone: String,
    at_s: Option<f64>,
    when: Option<String>,
    #[serde(default)]
    after_s: f64,
    translation_mm: Option<[f64; 3]>,
    magnitude_mm: Option<f64>,
    rotation_deg: Option<f64>,
    axis: Option<[f64; 3]>,
    duration_ms: Option<f64>,
    rate_mm_s: Option<f64>,
    direction: Option<[f64; 3]>,
}

fn default_bone() -> String {
    "tibia".into()
}

fn bad(field: &'static str, i: usize, why: impl std::fmt::Display) -> Error {
    Error::invalid(field, format!("event {}: {why}", i + 1))
}

fn ns(s: f64) -> u64 {
    (s * 1e9).round() as u64
}

/// A unit vector: the given one normalised, or a random one from `rng`.
fn direction(given: Option<[f64; 3]>, rng: &mut ChaCha8Rng) -> Option<Vector3<f64>> {
    let v = match given {
        Some(d) => Vector3::from(d),
        None => Vector3::new(
            rng.sample::<f64, _>(StandardNormal),
            rng.sample::<f64, _>(StandardNormal),
            rng.sample::<f64, _>(StandardNormal),
        ),
    };
    (v.iter().all(|x| x.is_finite()) && v.norm() > 1e-9).then(|| v.normalize())
}

impl MotionScript {
    /// Reads a script file (TOML, docs/bone-motion.md). Errors name the file and the field.
    pub fn load(path: &Path) -> Result<MotionScript, Error> {
        let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
        MotionScript::parse(&text)
            .map_err(|e| Error::Setup(format!("bone-motion script {}: {e}", path.display())))
    }

    /// Parses a script's text.
    pub fn parse(text: &str) -> Result<MotionScript, Error> {
        let file: ScriptFile = toml::from_str(text).map_err(|e| Error::Setup(e.to_string()))?;
        let mut rng = ChaCha8Rng::seed_from_u64(file.seed);
        let fixation = match file.fixation {
            Some(f) => {
                if !(f.stiffness_n_per_mm.is_finite() && f.stiffness_n_per_mm > 0.0) {
                    return Err(Error::invalid(
                        "fixation.stiffness_n_per_mm",
                        "must be finite and > 0",
                    ));
                }
                if !(f.time_constant_ms.is_finite() && f.time_constant_ms > 0.0) {
                    return Err(Error::invalid(
                        "fixation.time_constant_ms",
                        "must be finite and > 0",
                    ));
                }
                Some(Fixation {
                    stiffness_n_per_m: f.stiffness_n_per_mm * 1e3,
                    time_constant_s: f.time_constant_ms * 1e-3,
                })
            }
            None => None,
        };
        let mut events = Vec::with_capacity(file.event.len());
        for (i, e) in file.event.iter().enumerate() {
            events.push(Self::event(i, e, &mut rng)?);
        }
        Ok(MotionScript {
            seed: file.seed,
            fixation,
            events,
        })
    }

    fn event(i: usize, e: &EventFile, rng: &mut ChaCha8Rng) -> Result<MotionEvent, Error> {
        if !(e.after_s.is_finite() && e.after_s >= 0.0) {
            return Err(bad("event.after_s", i, "must be finite and >= 0"));
        }
        let when = match e.when.as_deref() {
            None => None,
            Some("cutting") => Some(Condition::Cutting),
            Some("rapid") => Some(Condition::Rapid),
            Some(other) => {
                return Err(bad(
                    "event.when",
                    i,
                    format!("\"{other}\" is not one of cutting, rapid"),
                ));
            }
        };
        // A knock is a slip during a rapid unless said otherwise.
        let when = when.or((e.kind == "knock").then_some(Condition::Rapid));
        let trigger = match (e.at_s, when) {
            (Some(t), None) if t.is_finite() && t >= 0.0 => Trigger::At(ns(t)),
            (Some(_), None) => return Err(bad("event.at_s", i, "must be finite and >= 0")),
            (None, Some(condition)) => Trigger::When {
                condition,
                after_ns: ns(e.after_s),
            },
            (Some(_), Some(_)) => return Err(bad("event.at_s", i, "give at_s or when, not both")),
            (None, None) => return Err(bad("event.at_s", i, "give at_s or when")),
        };
        let dur = |default_ms: f64| -> Result<u64, Error> {
            let ms = e.duration_ms.unwrap_or(default_ms);
            if ms.is_finite() && (0.0..=3.6e6).contains(&ms) {
                Ok(ns(ms * 1e-3).max(1))
            } else {
                Err(bad("event.duration_ms", i, "must be in 0..=3600000"))
            }
        };
        let translation = |rng: &mut ChaCha8Rng| -> Result<Vector3<f64>, Error> {
            match (e.translation_mm, e.magnitude_mm) {
                (Some(t), None) if t.iter().all(|x| x.is_finite() && x.abs() <= 50.0) => {
                    Ok(Vector3::from(t) * 1e-3)
                }
                (Some(_), None) => Err(bad("event.translation_mm", i, "must be finite, ≤ 50 mm")),
                (None, Some(m)) if m.is_finite() && (0.0..=50.0).contains(&m) => {
                    let d = direction(e.direction, rng)
                        .ok_or_else(|| bad("event.direction", i, "must be a non-zero vector"))?;
                    Ok(d * m * 1e-3)
                }
                (None, Some(_)) => Err(bad("event.magnitude_mm", i, "must be in 0..=50")),
                (Some(_), Some(_)) => Err(bad(
                    "event.magnitude_mm",
                    i,
                    "give translation_mm or magnitude_mm, not both",
                )),
                (None, None) => Err(bad(
                    "event.translation_mm",
                    i,
                    "give translation_mm or magnitude_mm",
                )),
            }
        };
        let kind = match e.kind.as_str() {
            "slip" | "knock" => {
                let translation_m = translation(rng)?;
                let deg = e.rotation_deg.unwrap_or(0.0);
                if !(deg.is_finite() && deg.abs() <= 10.0) {
                    return Err(bad("event.rotation_deg", i, "must be within ±10°"));
                }
                let axis = direction(e.axis, rng)
                    .ok_or_else(|| bad("event.axis", i, "must be a non-zero vector"))?;
                EventKind::Slip {
                    translation_m,
                    rotation_rad: axis * deg.to_radians(),
                    duration_ns: dur(5.0)?,
                }
            }
            "creep" => {
                let rate = e
                    .rate_mm_s
                    .ok_or_else(|| bad("event.rate_mm_s", i, "a creep needs rate_mm_s"))?;
                if !(rate.is_finite() && (0.0..=10.0).contains(&rate)) {
                    return Err(bad("event.rate_mm_s", i, "must be in 0..=10"));
                }
                let d = direction(e.direction, rng)
                    .ok_or_else(|| bad("event.direction", i, "must be a non-zero vector"))?;
                EventKind::Creep {
                    velocity_m_s: d * rate * 1e-3,
                    duration_ns: dur(60_000.0)?,
                }
            }
            "monitor_dropout" => EventKind::MonitorDropout {
                duration_ns: dur(200.0)?,
            },
            "monitor_noise_spike" => EventKind::MonitorNoiseSpike {
                translation_m: translation(rng)?,
                duration_ns: dur(20.0)?,
            },
            other => {
                return Err(bad(
                    "event.kind",
                    i,
                    format!(
                        "\"{other}\" is not one of slip, knock, creep, monitor_dropout, \
                         monitor_noise_spike"
                    ),
                ));
            }
        };
        Ok(MotionEvent {
            bone: e.bone.clone(),
            trigger,
            kind,
        })
    }
}

/// The displacement a slip of `translation_m`, rotation vector `rotation_rad` about `centre`
/// makes at fraction `s` of its course.
fn slip_at(
    translation_m: &Vector3<f64>,
    rotation_rad: &Vector3<f64>,
    centre: &Vector3<f64>,
    s: f64,
) -> Isometry3<f64> {
    let r = UnitQuaternion::from_scaled_axis(rotation_rad * s);
    Isometry3::from_parts(Translation3::from(centre + translation_m * s), r)
        * Translation3::from(-centre)
}

/// One event as the world runs it.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct RunningEvent {
    pub event: MotionEvent,
    /// The bone's index in the world (`None`: no such bone; the event does nothing).
    pub bone: Option<usize>,
    /// When it started, ns.
    pub started_ns: Option<u64>,
    /// A motion event's displacement is folded into its bone's settled one.
    pub settled: bool,
}

/// The world's bone-motion state: per bone, the pose it was placed at and what moved it.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct MotionState {
    pub base: Vec<Isometry3<f64>>,
    /// Displacement of the events that are over, per bone.
    pub settled: Vec<Isometry3<f64>>,
    /// The fixation's elastic offset, per bone, robot frame, m.
    pub elastic: Vec<Vector3<f64>>,
    pub fixation: Option<Fixation>,
    pub events: Vec<RunningEvent>,
}

impl MotionState {
    pub fn new(script: &MotionScript, bones: &[(&str, Isometry3<f64>)]) -> Self {
        let events = script
            .events
            .iter()
            .map(|e| RunningEvent {
                bone: bones.iter().position(|(n, _)| *n == e.bone),
                event: e.clone(),
                started_ns: None,
                settled: false,
            })
            .collect();
        MotionState {
            base: bones.iter().map(|(_, p)| *p).collect(),
            settled: vec![Isometry3::identity(); bones.len()],
            elastic: vec![Vector3::zeros(); bones.len()],
            fixation: script.fixation,
            events,
        }
    }

    /// Starts the events whose trigger holds at `now_ns` in the world's `state`.
    pub fn trigger(&mut self, now_ns: u64, cutting: bool, rapid: bool) {
        for e in &mut self.events {
            if e.started_ns.is_some() {
                continue;
            }
            let go = match e.event.trigger {
                Trigger::At(t) => now_ns >= t,
                Trigger::When {
                    condition,
                    after_ns,
                } => {
                    now_ns >= after_ns
                        && match condition {
                            Condition::Cutting => cutting,
                            Condition::Rapid => rapid,
                        }
                }
            };
            if go {
                e.started_ns = Some(now_ns);
            }
        }
    }

    /// The fixation's response to the force the burr applies to the bone (`force_on_bone_n`,
    /// robot frame) over `dt_s`, for the bone `bone`.
    pub fn yield_to(&mut self, bone: usize, force_on_bone_n: &Vector3<f64>, dt_s: f64) {
        let (Some(f), Some(e)) = (self.fixation, self.elastic.get_mut(bone)) else {
            return;
        };
        let target = force_on_bone_n / f.stiffness_n_per_m;
        let k = (dt_s / f.time_constant_s).clamp(0.0, 1.0);
        *e += (target - *e) * k;
    }

    /// The displacement of bone `bone` at `now_ns` (folding finished events in).
    pub fn displacement(&mut self, bone: usize, now_ns: u64) -> Isometry3<f64> {
        let (Some(base), Some(settled)) = (self.base.get(bone), self.settled.get(bone).copied())
        else {
            return Isometry3::identity();
        };
        let mut settled = settled;
        let mut moving = Isometry3::identity();
        for e in &mut self.events {
            let (Some(t0), Some(b)) = (e.started_ns, e.bone) else {
                continue;
            };
            if b != bone || e.settled {
                continue;
            }
            let dur = e.event.kind.duration_ns().max(1);
            let s = (now_ns.saturating_sub(t0) as f64 / dur as f64).clamp(0.0, 1.0);
            let centre = (settled * base).translation.vector;
            let d = match e.event.kind {
                EventKind::Slip {
                    translation_m,
                    rotation_rad,
                    ..
                } => slip_at(&translation_m, &rotation_rad, &centre, s),
                EventKind::Creep {
                    velocity_m_s,
                    duration_ns,
                } => Isometry3::from_parts(
                    Translation3::from(velocity_m_s * (duration_ns as f64 * 1e-9 * s)),
                    UnitQuaternion::identity(),
                ),
                // The monitor's faults: the bone stays put.
                EventKind::MonitorDropout { .. } | EventKind::MonitorNoiseSpike { .. } => continue,
            };
            if s >= 1.0 {
                settled = d * settled;
                e.settled = true;
            } else {
                moving = d * moving;
            }
        }
        self.settled[bone] = settled;
        let elastic = Translation3::from(self.elastic[bone]);
        elastic * moving * settled
    }

    /// The fixation of bone `bone` tightened again at `now_ns`: a creep under way stops where
    /// it is (a slip runs its few milliseconds out; the monitor's own faults are not the
    /// bone's).
    pub fn refix(&mut self, bone: usize, now_ns: u64) {
        for e in &mut self.events {
            let (Some(t0), Some(b)) = (e.started_ns, e.bone) else {
                continue;
            };
            if b != bone || e.settled {
                continue;
            }
            if let EventKind::Creep { duration_ns, .. } = &mut e.event.kind {
                *duration_ns = now_ns.saturating_sub(t0).min(*duration_ns).max(1);
            }
        }
        self.displacement(bone, now_ns);
    }

    /// The monitor's faults at `now_ns`: a dropout, and the false displacement of a noise
    /// spike, on bone `bone`.
    pub fn monitor_faults(&self, bone: usize, now_ns: u64) -> (bool, Vector3<f64>) {
        let mut dropout = false;
        let mut spike = Vector3::zeros();
        for e in &self.events {
            let (Some(t0), Some(b)) = (e.started_ns, e.bone) else {
                continue;
            };
            if b != bone || now_ns >= t0.saturating_add(e.event.kind.duration_ns()) {
                continue;
            }
            match e.event.kind {
                EventKind::MonitorDropout { .. } => dropout = true,
                EventKind::MonitorNoiseSpike { translation_m, .. } => spike += translation_m,
                // The bone's own motion: the monitor sees it truly.
                EventKind::Slip { .. } | EventKind::Creep { .. } => {}
            }
        }
        (dropout, spike)
    }

    /// The events that started so far, with their start times, ns.
    pub fn started(&self) -> impl Iterator<Item = (&MotionEvent, u64)> {
        self.events
            .iter()
            .filter_map(|e| e.started_ns.map(|t| (&e.event, t)))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_script_parses_with_seeded_directions_and_names_bad_fields() {
        let text = r#"
            seed = 7
            [fixation]
            stiffness_n_per_mm = 100
            [[event]]
            kind = "slip"
            bone = "femur"
            when = "cutting"
            after_s = 2.0
            magnitude_mm = 1.0
            rotation_deg = 0.5
            [[event]]
            kind = "creep"
            at_s = 1.0
            rate_mm_s = 0.05
            direction = [0, 0, -1]
            duration_ms = 10000
            [[event]]
            kind = "knock"
            translation_mm = [0, 2, 0]
        "#;
        let a = MotionScript::parse(text).unwrap();
        let b = MotionScript::parse(text).unwrap();
        assert_eq!(a, b, "seeded: the same script draws the same directions");
        assert_eq!(a.events.len(), 3);
        let EventKind::Slip { translation_m, .. } = a.events[0].kind else {
            panic!("slip");
        };
        assert!((translation_m.norm() - 1e-3).abs() < 1e-12);
        assert!(matches!(
            a.events[2].trigger,
            Trigger::When {
                condition: Condition::Rapid,
                ..
            }
        ));
        let c = MotionScript::parse(&text.replace("seed = 7", "seed = 8")).unwrap();
        assert_ne!(
            a.events[0].kind, c.events[0].kind,
            "another seed, another direction"
        );
        let e = MotionScript::parse("[[event]]\nkind = \"slip\"\nat_s = 1\n").unwrap_err();
        assert!(e.to_string().contains("translation_mm"), "{e}");
        let e = MotionScript::parse("[[event]]\nkind = \"wobble\"\nat_s = 1\n").unwrap_err();
        assert!(e.to_string().contains("event.kind"), "{e}");
    }

    #[test]
    fn a_slip_moves_the_bone_over_its_duration_and_stays() {
        let script = MotionScript::parse(
            "[[event]]\nkind = \"slip\"\nbone = \"tibia\"\nat_s = 0.01\n\
             translation_mm = [1, 0, 0]\nrotation_deg = 1\naxis = [0, 0, 1]\nduration_ms = 10\n",
        )
        .unwrap();
        let base = Isometry3::translation(0.5, 0.0, 0.0);
        let mut m = MotionState::new(&script, &[("tibia", base)]);
        m.trigger(5_000_000, false, false);
        assert_eq!(m.displacement(0, 5_000_000), Isometry3::identity());
        m.trigger(10_000_000, false, false);
        let half = m.displacement(0, 15_000_000);
        let origin = (half * base).translation.vector;
        assert!((origin.x - 0.5005).abs() < 1e-9, "half way: {origin}");
        let end = m.displacement(0, 20_000_000);
        let later = m.displacement(0, 90_000_000);
        assert!((end.translation.vector - later.translation.vector).norm() < 1e-12);
        // The CT origin moved 1 mm; a point 50 mm from it also turned by 1°.
        let p = base * nalgebra::Point3::new(0.0, 0.05, 0.0);
        let moved = later * p;
        assert!(((moved - p).x - (1e-3 - 0.05 * 1f64.to_radians().sin())).abs() < 1e-6);
    }
}
