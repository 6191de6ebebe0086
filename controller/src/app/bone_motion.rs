//! The loop's bookkeeping of the bone-motion monitor (issue 15 §2): per bone, the newest pose
//! of the reference fixed to it, its age, and the pose it had when the bone's registration
//! arrived. The gate gets the bone's displacement since then
//! ([`safety::BoneMotionStatus::moved_from_registered`]) and decides (docs/bone-motion.md).
//!
//! The reference pose of a registration is the monitor's first fresh sample at or after the
//! registration's arrival: the points were digitized on the bone where it was then. A
//! registration that arrives while the monitor is stale has no reference until a fresh sample
//! comes, and the gate sees the monitor stale meanwhile. Allocation-free, like the loop.

use nalgebra::Isometry3;
use safety::{BoneMotionStatus, MAX_BONES};

use crate::hw::{BoneMonitor, ErrorCode};

/// Samples read per cycle at most (two bones at a few hundred Hz: one or two a cycle).
const READS_PER_CYCLE: usize = 4;

/// What the loop knows of the bones' references.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct BoneMotionTrack {
    fitted: [bool; MAX_BONES],
    now: [Option<Isometry3<f64>>; MAX_BONES],
    age: [u32; MAX_BONES],
    /// The registration id each reference belongs to, and the reference's pose then.
    registered: [Option<(u64, Isometry3<f64>)>; MAX_BONES],
    /// The freshness, in cycles, a sample must have to become a registration's reference.
    max_age_cycles: u32,
    errors: u64,
}

/// What one cycle's reading found worth a log line.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) struct ReadReport {
    /// A link error's code, the first of the cycle.
    pub error: Option<&'static str>,
}

impl BoneMotionTrack {
    pub fn new(max_age_cycles: u32) -> Self {
        BoneMotionTrack {
            fitted: [false; MAX_BONES],
            now: [None; MAX_BONES],
            age: [u32::MAX; MAX_BONES],
            registered: [None; MAX_BONES],
            max_age_cycles,
            errors: 0,
        }
    }

    /// Reads the monitor's waiting samples; every bone's reading ages by one cycle unless a
    /// sample of it arrived.
    pub fn read<M: BoneMonitor>(&mut self, now_ns: u64, monitor: &mut M) -> ReadReport {
        let mut report = ReadReport { error: None };
        let mut fresh = [false; MAX_BONES];
        for (b, f) in self.fitted.iter_mut().enumerate() {
            *f = monitor.fitted(b as u8);
        }
        for _ in 0..READS_PER_CYCLE {
            match monitor.read(now_ns) {
                Ok(Some(s)) => {
                    // A broken (non-finite) sample is kept: the gate stops on it
                    // (`bone_motion`).
                    if let (Some(now), Some(f)) = (
                        self.now.get_mut(usize::from(s.bone)),
                        fresh.get_mut(usize::from(s.bone)),
                    ) {
                        *now = Some(s.robot_from_reference);
                        *f = true;
                    }
                }
                Ok(None) => break,
                Err(e) => {
                    self.errors += 1;
                    report.error.get_or_insert(e.code());
                    break;
                }
            }
        }
        for (age, fresh) in self.age.iter_mut().zip(fresh) {
            *age = if fresh { 0 } else { age.saturating_add(1) };
        }
        report
    }

    /// Takes the newest sample of bone `bone` as the reference of its registration `id` (the
    /// newest received) when it has none yet; true when it took one.
    pub fn register(&mut self, bone: usize, id: Option<u64>) -> bool {
        let Some(slot) = self.registered.get_mut(bone) else {
            return false;
        };
        let Some(id) = id else {
            *slot = None;
            return false;
        };
        if slot.is_some_and(|(r, _)| r == id) {
            return false;
        }
        *slot = None;
        match self.now[bone] {
            Some(pose) if self.age[bone] <= self.max_age_cycles => {
                *slot = Some((id, pose));
                true
            }
            _ => false,
        }
    }

    /// The gate's view of every bone.
    pub fn statuses(&self) -> [BoneMotionStatus; MAX_BONES] {
        core::array::from_fn(|b| self.status(b))
    }

    /// The gate's view of bone `bone`: fitted or not, the reading's age (none while it has no
    /// reference), and its displacement since the registration's reference.
    pub fn status(&self, bone: usize) -> BoneMotionStatus {
        if !self.fitted[bone] {
            return BoneMotionStatus::not_fitted();
        }
        match (self.now[bone], self.registered[bone]) {
            (Some(now), Some((_, then))) => BoneMotionStatus {
                fitted: true,
                age_cycles: self.age[bone],
                moved_from_registered: now * then.inverse(),
            },
            _ => BoneMotionStatus {
                fitted: true,
                age_cycles: u32::MAX,
                moved_from_registered: Isometry3::identity(),
            },
        }
    }

    /// Link errors so far.
    pub fn errors(&self) -> u64 {
        self.errors
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::hw::BoneReferenceSample;

    struct Fake {
        queue: heapless::Vec<BoneReferenceSample, 8>,
    }

    impl BoneMonitor for Fake {
        type Error = crate::hw::NoMonitorError;
        fn fitted(&self, bone: u8) -> bool {
            bone == 1
        }
        fn read(&mut self, _: u64) -> Result<Option<BoneReferenceSample>, Self::Error> {
            Ok(if self.queue.is_empty() {
                None
            } else {
                Some(self.queue.remove(0))
            })
        }
    }

    fn sample(x: f64) -> BoneReferenceSample {
        BoneReferenceSample {
            bone: 1,
            robot_from_reference: Isometry3::translation(0.5 + x, 0.1, 0.0),
            stamp_ns: 0,
            seq: 0,
        }
    }

    #[test]
    fn the_displacement_counts_from_the_registrations_reference_and_ages() {
        let mut m = Fake {
            queue: heapless::Vec::new(),
        };
        let mut t = BoneMotionTrack::new(25);
        t.read(0, &mut m);
        assert_eq!(t.status(0), BoneMotionStatus::not_fitted());
        assert_eq!(t.status(1).age_cycles, u32::MAX, "no sample, no reference");
        m.queue.push(sample(0.0)).unwrap();
        t.read(1, &mut m);
        assert!(!t.register(1, None));
        assert!(t.register(1, Some(7)));
        assert!(!t.register(1, Some(7)), "once per registration");
        m.queue.push(sample(0.001)).unwrap();
        t.read(2, &mut m);
        let s = t.status(1);
        assert_eq!(s.age_cycles, 0);
        assert!((s.moved_from_registered.translation.vector.x - 0.001).abs() < 1e-12);
        for _ in 0..3 {
            t.read(3, &mut m);
        }
        assert_eq!(t.status(1).age_cycles, 3);
        // A new registration of the moved bone: its reference is where the bone is now.
        assert!(t.register(1, Some(8)));
        assert!(t.status(1).moved_from_registered.translation.vector.norm() < 1e-12);
    }
}
