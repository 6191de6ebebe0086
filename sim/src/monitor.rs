//! The simulated bone-motion monitor (issue 15 §2): the pose of a reference fixed to each bone
//! (an optical marker array, or a mechanical linkage), read from the world's bone state
//! ([`crate::cutting::motion`]) at its own rate, with its own noise and latency, and the
//! script's dropouts and noise spikes. It implements [`controller::hw::BoneMonitor`], as a
//! serial driver would.
//!
//! The reference's frame is the bone's CT frame: its pose is the bone's true `robot_from_ct`.
//! A sample taken at `t` (every `period_ns`) carries the world as it is then and is delivered
//! at `t + latency_ns`. Allocation-free after construction.

use controller::hw::{BoneMonitor, BoneReferenceSample};
use heapless::Deque;
use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;

use crate::cutting::SharedWorld;

/// Samples in flight (latency / period × bones, with room).
const IN_FLIGHT: usize = 32;

/// Set-up of the simulated monitor. SI units.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MonitorParams {
    /// A monitor is fitted (false: [`BoneMonitor::fitted`] says no and nothing is read).
    pub enabled: bool,
    /// Sample period, ns (100 Hz by default).
    pub period_ns: u64,
    /// From a sample's measurement to its delivery, ns.
    pub latency_ns: u64,
    /// Standard deviation of the position noise per axis, m.
    pub translation_noise_m: f64,
    /// Standard deviation of the rotation noise per axis, rad.
    pub rotation_noise_rad: f64,
    /// Seed of the noise.
    pub seed: u64,
}

impl Default for MonitorParams {
    /// An optical tracker's bone array (NDI Polaris class: 0.25 mm RMS volumetric, far better
    /// for the relative motion of one array seen in one place): 100 Hz, 5 ms latency, 20 µm
    /// and 0.005° per axis. Off: the rigs without a monitor.
    fn default() -> Self {
        MonitorParams {
            enabled: false,
            period_ns: 10_000_000,
            latency_ns: 5_000_000,
            translation_noise_m: 20e-6,
            rotation_noise_rad: 0.005f64.to_radians(),
            seed: 0,
        }
    }
}

/// Errors of the simulated monitor (none is produced: a dropout delivers no samples, as a
/// tracker that lost sight of the array does). `Copy`, string-free.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
#[non_exhaustive]
pub enum MonitorError {
    /// The monitor does not answer.
    #[error("bone monitor disconnected")]
    Disconnected,
}

impl controller::hw::ErrorCode for MonitorError {
    fn code(&self) -> &'static str {
        match self {
            MonitorError::Disconnected => "disconnected",
        }
    }
}

#[derive(Debug, Clone, Copy)]
struct InFlight {
    deliver_ns: u64,
    sample: BoneReferenceSample,
}

/// The simulated bone-motion monitor.
#[derive(Debug)]
pub struct SimBoneMonitor {
    params: MonitorParams,
    world: SharedWorld,
    /// Per world bone, the controller's index (0 femur, 1 tibia).
    bones: heapless::Vec<(usize, u8), 2>,
    rng: ChaCha8Rng,
    next_ns: Option<u64>,
    seq: u32,
    queue: Deque<InFlight, IN_FLIGHT>,
    disconnected: bool,
}

impl SimBoneMonitor {
    /// A monitor on every femur and tibia of `world`.
    pub fn new(params: MonitorParams, world: SharedWorld) -> Self {
        let mut bones = heapless::Vec::new();
        for (i, b) in world.borrow().bones().iter().enumerate() {
            let index = match b.name() {
                "femur" => Some(0),
                "tibia" => Some(1),
                _ => None,
            };
            if let Some(k) = index {
                let _ = bones.push((i, k));
            }
        }
        SimBoneMonitor {
            rng: ChaCha8Rng::seed_from_u64(params.seed),
            params,
            world,
            bones,
            next_ns: None,
            seq: 0,
            queue: Deque::new(),
            disconnected: false,
        }
    }

    /// The parameters.
    pub fn params(&self) -> &MonitorParams {
        &self.params
    }

    /// The link is gone (or back): reads fail.
    pub fn set_disconnected(&mut self, gone: bool) {
        self.disconnected = gone;
    }

    /// Takes a sample of the world at `t_ns`, delivered at `deliver_ns`.
    fn sample(&mut self, t_ns: u64, deliver_ns: u64) {
        let world = self.world.borrow();
        for &(i, bone) in &self.bones {
            let Some(b) = world.bones().get(i) else {
                continue;
            };
            let (dropout, spike) = world.monitor_faults(i, t_ns);
            if dropout {
                continue;
            }
            let mut n = [0.0; 6];
            for v in &mut n {
                *v = self.rng.sample::<f64, _>(StandardNormal);
            }
            let p = &self.params;
            // The noise is the reference's own (about its origin, in its frame); a spike is a
            // false displacement in the robot frame.
            let spike = Translation3::from(spike);
            let noise = Isometry3::from_parts(
                Translation3::from(Vector3::new(n[0], n[1], n[2]) * p.translation_noise_m),
                UnitQuaternion::from_scaled_axis(
                    Vector3::new(n[3], n[4], n[5]) * p.rotation_noise_rad,
                ),
            );
            self.seq = self.seq.wrapping_add(1);
            // Full queue (a reader that stopped reading): the oldest sample goes.
            if self.queue.is_full() {
                self.queue.pop_front();
            }
            let _ = self.queue.push_back(InFlight {
                deliver_ns,
                sample: BoneReferenceSample {
                    bone,
                    robot_from_reference: spike * b.robot_from_ct() * noise,
                    stamp_ns: deliver_ns,
                    seq: self.seq,
                },
            });
        }
    }
}

impl BoneMonitor for SimBoneMonitor {
    type Error = MonitorError;

    fn fitted(&self, bone: u8) -> bool {
        self.params.enabled && self.bones.iter().any(|&(_, b)| b == bone)
    }

    fn read(&mut self, now_ns: u64) -> Result<Option<BoneReferenceSample>, MonitorError> {
        if !self.params.enabled {
            return Ok(None);
        }
        if self.disconnected {
            return Err(MonitorError::Disconnected);
        }
        let period = self.params.period_ns.max(1);
        let mut next = match self.next_ns {
            Some(n) => n,
            None => {
                // A monitor runs before the loop starts: the first read finds a sample.
                self.sample(now_ns, now_ns);
                now_ns + period
            }
        };
        while next <= now_ns {
            self.sample(next, next + self.params.latency_ns);
            next += period;
        }
        self.next_ns = Some(next);
        match self.queue.front() {
            Some(f) if f.deliver_ns <= now_ns => Ok(self.queue.pop_front().map(|f| f.sample)),
            _ => Ok(None),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::cutting::{BoneParams, Bounds, ForceParams, MotionScript, VoxelBone, World};
    use nalgebra::Point3;

    fn world() -> SharedWorld {
        let sdf = |p: &Point3<f64>| p.coords.norm() - 0.02;
        let bounds = Bounds {
            min_ct: Point3::new(-0.02, -0.02, -0.02),
            max_ct: Point3::new(0.02, 0.02, 0.02),
        };
        let bone = VoxelBone::from_sdf(
            "tibia",
            sdf,
            &bounds,
            vec![],
            Isometry3::translation(0.5, 0.0, 0.0),
            &BoneParams::default(),
        )
        .unwrap();
        let mut w = World::new(3e-3, ForceParams::default());
        w.add_bone(bone);
        w.set_bone_motion(
            &MotionScript::parse(
                "[[event]]\nkind = \"slip\"\nat_s = 0.1\ntranslation_mm = [1, 0, 0]\n\
                 duration_ms = 1\n[[event]]\nkind = \"monitor_dropout\"\nat_s = 0.3\n\
                 duration_ms = 100\n",
            )
            .unwrap(),
        );
        w.into_shared()
    }

    #[test]
    fn samples_arrive_at_the_rate_late_by_the_latency_and_see_the_slip_and_the_dropout() {
        let w = world();
        let mut m = SimBoneMonitor::new(
            MonitorParams {
                enabled: true,
                ..MonitorParams::default()
            },
            w.clone(),
        );
        assert!(m.fitted(1) && !m.fitted(0));
        let mut got = Vec::new();
        for ms in 0..500u64 {
            let now = ms * 1_000_000;
            w.borrow_mut()
                .move_tool(now, &Isometry3::translation(0.0, 0.3, 0.0));
            while let Some(s) = m.read(now).unwrap() {
                got.push((ms, s));
            }
        }
        // 100 Hz, less the 100 ms dropout (10 samples), the first at once (the monitor ran
        // before the loop), the next taken at 10 ms and delivered at 15 ms.
        assert_eq!(got[0].0, 0);
        assert_eq!(got[1].0, 15);
        assert!((39..=42).contains(&got.len()), "{}", got.len());
        assert!(got.windows(2).all(|w| w[1].0 - w[0].0 >= 10));
        let x = |s: &BoneReferenceSample| s.robot_from_reference.translation.vector.x;
        let before = got.iter().filter(|(t, _)| *t < 100).map(|(_, s)| x(s));
        assert!(before.into_iter().all(|v| (v - 0.5).abs() < 1e-4));
        // The slip at 100 ms shows from the sample taken at 110 ms on (delivered at 115 ms).
        let after = got.iter().find(|(t, _)| *t >= 115).unwrap();
        assert_eq!(after.0, 115);
        assert!((x(&after.1) - 0.501).abs() < 1e-4);
        assert!(!got.iter().any(|(t, _)| (305..=395).contains(t)), "dropout");
    }
}
