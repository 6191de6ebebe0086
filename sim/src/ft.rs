//! The simulated wrist force/torque sensor: the wrench the tool feels from the world (bone
//! contact and cutting, the tool's weight, the surgeon's hand) in the sensor frame, with a
//! bias, seeded noise, a sample rate, range saturation, taring and faults.
//!
//! Frames: the sensor sits between flange and tool; `sensor_from_tool` places the tool centre
//! (the burr) in the sensor frame. Like an ATI sensor it reports the load the tool side
//! applies, about the sensor origin: external forces on the tool (from bone and hand, acting at
//! the burr centre) plus the tool's weight (at its centre of mass).

use controller::hw::{ForceSensor, WrenchSample};
use nalgebra::{Isometry3, Vector3};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;
use safety::Wrench;

use crate::cutting::{SharedWorld, World};

/// Set-up of the simulated sensor. SI units.
#[derive(Debug, Clone, PartialEq)]
pub struct FtParams {
    /// Sample period, ns (1 kHz by default).
    pub sample_period_ns: u64,
    /// Offset of the raw readings, sensor frame (removed by [`ForceSensor::tare`]).
    pub bias_sensor: Wrench,
    /// Standard deviation of the force noise per axis, N.
    pub force_noise_n: f64,
    /// Standard deviation of the torque noise per axis, N·m.
    pub torque_noise_nm: f64,
    /// Measuring range per axis (readings saturate there): force, N.
    pub force_range_n: Vector3<f64>,
    /// Measuring range per axis: torque, N·m.
    pub torque_range_nm: Vector3<f64>,
    /// Mass of everything below the sensor (spindle, burr), kg.
    pub tool_mass_kg: f64,
    /// Its centre of mass, sensor frame, m.
    pub tool_com_sensor_m: Vector3<f64>,
    /// Gravity, robot frame, m/s².
    pub gravity_robot_m_s2: Vector3<f64>,
    /// Pose of the tool centre in the sensor frame.
    pub sensor_from_tool: Isometry3<f64>,
    /// Seed of the noise.
    pub seed: u64,
}

impl Default for FtParams {
    /// An ATI Gamma SI-130-10 class sensor (±130 N, ±400 N axial, ±10 N·m; resolution 1/40 N,
    /// 1/800 N·m) at 1 kHz carrying the tool of `safety::GateConfig::default()`: 1.2 kg, its
    /// centre of mass 0.07 m and the burr centre 0.15 m down the sensor's z axis.
    fn default() -> Self {
        Self {
            sample_period_ns: 1_000_000,
            bias_sensor: Wrench {
                force_n: Vector3::new(1.5, -0.8, 2.3),
                torque_nm: Vector3::new(0.03, -0.02, 0.01),
            },
            force_noise_n: 0.025,
            torque_noise_nm: 0.00125,
            force_range_n: Vector3::new(130.0, 130.0, 400.0),
            torque_range_nm: Vector3::repeat(10.0),
            tool_mass_kg: 1.2,
            tool_com_sensor_m: Vector3::new(0.0, 0.0, 0.07),
            gravity_robot_m_s2: Vector3::new(0.0, 0.0, -9.81),
            sensor_from_tool: Isometry3::translation(0.0, 0.0, 0.15),
            seed: 0,
        }
    }
}

impl FtParams {
    /// What a sensor with these parameters reads under the true load `truth` (sensor frame):
    /// plus its bias and noise (drawn from `rng`), clipped to its range.
    pub fn reading(&self, truth: &Wrench, rng: &mut impl rand::Rng) -> Wrench {
        let mut noise = [0.0; 6];
        for n in &mut noise {
            *n = rng.sample::<f64, _>(StandardNormal);
        }
        let mut force = truth.force_n
            + self.bias_sensor.force_n
            + Vector3::new(noise[0], noise[1], noise[2]) * self.force_noise_n;
        let mut torque = truth.torque_nm
            + self.bias_sensor.torque_nm
            + Vector3::new(noise[3], noise[4], noise[5]) * self.torque_noise_nm;
        for i in 0..3 {
            force[i] = force[i].clamp(-self.force_range_n[i], self.force_range_n[i]);
            torque[i] = torque[i].clamp(-self.torque_range_nm[i], self.torque_range_nm[i]);
        }
        Wrench {
            force_n: force,
            torque_nm: torque,
        }
    }

    /// The true load of `world` at `now_ns` on a sensor with these parameters, sensor frame,
    /// without bias, noise or tare (zero before the world has a burr pose). The simulated
    /// devices (`tka-sim devices`) feed the serial F/T controller with it.
    pub fn true_wrench_sensor(&self, world: &World, now_ns: u64) -> Wrench {
        let Some(robot_from_tool) = world.robot_from_tool() else {
            return Wrench::zero();
        };
        let robot_from_sensor = robot_from_tool * self.sensor_from_tool.inverse();
        let sensor_from_robot = robot_from_sensor.rotation.inverse();
        // Weight at the centre of mass.
        let weight = sensor_from_robot * (self.gravity_robot_m_s2 * self.tool_mass_kg);
        let mut force = weight;
        let mut torque = self.tool_com_sensor_m.cross(&weight);
        // Bone and hand, at the tool centre.
        let hand = world.hand_wrench_robot(now_ns);
        let at_tool = sensor_from_robot * (world.bone_force_robot_n() + hand.force_n);
        let r = self.sensor_from_tool.translation.vector;
        force += at_tool;
        torque += r.cross(&at_tool) + sensor_from_robot * hand.torque_nm;
        Wrench {
            force_n: force,
            torque_nm: torque,
        }
    }

    /// These parameters carrying the tool the safety gate compensates for (mass, centre of
    /// mass, sensor placement, gravity), so that the simulated load and the gate's model agree.
    pub fn with_tool_load(self, load: &safety::ToolLoad) -> Self {
        Self {
            tool_mass_kg: load.mass_kg,
            tool_com_sensor_m: load.com_sensor_m,
            gravity_robot_m_s2: load.gravity_robot_m_s2,
            sensor_from_tool: load.tool_from_sensor.inverse(),
            ..self
        }
    }
}

/// Sensor faults for the fault campaign.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum FtFault {
    /// No new samples arrive (reads give `None`).
    Stale,
    /// The link is gone: reads and tares fail.
    Disconnected,
    /// Samples keep coming with the values of the last one (a stuck converter).
    Frozen,
    /// The next `samples` samples carry an extra wrench (sensor frame).
    Spike {
        /// Added to each affected sample.
        wrench_sensor: Wrench,
        /// How many samples.
        samples: u32,
    },
}

/// Errors of the simulated sensor. `Copy`, string-free.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
#[non_exhaustive]
pub enum FtError {
    /// The sensor does not answer.
    #[error("force sensor disconnected")]
    Disconnected,
}

impl controller::hw::ErrorCode for FtError {
    fn code(&self) -> &'static str {
        match self {
            FtError::Disconnected => "disconnected",
        }
    }
}

/// The simulated wrist force/torque sensor.
#[derive(Debug)]
pub struct SimForceSensor {
    params: FtParams,
    world: SharedWorld,
    rng: ChaCha8Rng,
    tare: Wrench,
    last_tick: Option<u64>,
    last: WrenchSample,
    fault: Option<FtFault>,
}

impl SimForceSensor {
    /// A sensor on the tool of `world`.
    pub fn new(params: FtParams, world: SharedWorld) -> Self {
        Self {
            rng: ChaCha8Rng::seed_from_u64(params.seed),
            params,
            world,
            tare: Wrench::zero(),
            last_tick: None,
            last: WrenchSample::default(),
            fault: None,
        }
    }

    /// The parameters.
    pub fn params(&self) -> &FtParams {
        &self.params
    }

    /// Injects a fault (replacing any other).
    pub fn inject(&mut self, fault: FtFault) {
        self.fault = Some(fault);
    }

    /// Clears the fault.
    pub fn clear_fault(&mut self) {
        self.fault = None;
    }

    /// The true load at `now_ns` in the sensor frame, without bias, noise or tare: what an
    /// ideal sensor would read.
    pub fn true_wrench_sensor(&self, now_ns: u64) -> Wrench {
        match self.world.try_borrow() {
            Ok(world) => self.params.true_wrench_sensor(&world, now_ns),
            Err(_) => Wrench::zero(),
        }
    }

    fn raw(&mut self, now_ns: u64) -> Wrench {
        let truth = self.true_wrench_sensor(now_ns);
        self.params.reading(&truth, &mut self.rng)
    }
}

impl ForceSensor for SimForceSensor {
    type Error = FtError;

    fn read(&mut self, now_ns: u64) -> Result<Option<WrenchSample>, FtError> {
        if self.fault == Some(FtFault::Disconnected) {
            return Err(FtError::Disconnected);
        }
        let period = self.params.sample_period_ns.max(1);
        let tick = now_ns / period;
        if self.last_tick == Some(tick) || self.fault == Some(FtFault::Stale) {
            return Ok(None);
        }
        self.last_tick = Some(tick);
        let stamp_ns = tick * period;
        let seq = (tick & u64::from(u32::MAX)) as u32;
        let mut sensor = match self.fault {
            Some(FtFault::Frozen) => self.last.sensor,
            None | Some(FtFault::Stale | FtFault::Disconnected | FtFault::Spike { .. }) => {
                let raw = self.raw(now_ns);
                Wrench {
                    force_n: raw.force_n - self.tare.force_n,
                    torque_nm: raw.torque_nm - self.tare.torque_nm,
                }
            }
        };
        if let Some(FtFault::Spike {
            wrench_sensor,
            samples,
        }) = self.fault
        {
            sensor.force_n += wrench_sensor.force_n;
            sensor.torque_nm += wrench_sensor.torque_nm;
            self.fault = (samples > 1).then_some(FtFault::Spike {
                wrench_sensor,
                samples: samples - 1,
            });
        }
        self.last = WrenchSample {
            sensor,
            stamp_ns,
            seq,
        };
        Ok(Some(self.last))
    }

    /// Zeroes the present load: the mean of many samples, i.e. bias plus the present true
    /// load without noise.
    fn tare(&mut self) -> Result<(), FtError> {
        if self.fault == Some(FtFault::Disconnected) {
            return Err(FtError::Disconnected);
        }
        let now = self.world.try_borrow().map_or(0, |w| w.now_ns());
        let truth = self.true_wrench_sensor(now);
        self.tare = Wrench {
            force_n: truth.force_n + self.params.bias_sensor.force_n,
            torque_nm: truth.torque_nm + self.params.bias_sensor.torque_nm,
        };
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::cutting::{ForceParams, World};
    use nalgebra::{Translation3, UnitQuaternion};

    fn sensor_at(pose: Isometry3<f64>, params: FtParams) -> SimForceSensor {
        let mut world = World::new(3e-3, ForceParams::default());
        world.move_tool(0, &pose);
        SimForceSensor::new(params, world.into_shared())
    }

    fn stats(samples: &[Wrench]) -> ([f64; 6], [f64; 6]) {
        let n = samples.len() as f64;
        let mut mean = [0.0; 6];
        let mut var = [0.0; 6];
        let comps = |w: &Wrench| {
            [
                w.force_n.x,
                w.force_n.y,
                w.force_n.z,
                w.torque_nm.x,
                w.torque_nm.y,
                w.torque_nm.z,
            ]
        };
        for w in samples {
            for (m, c) in mean.iter_mut().zip(comps(w)) {
                *m += c / n;
            }
        }
        for w in samples {
            for ((v, c), m) in var.iter_mut().zip(comps(w)).zip(mean) {
                *v += (c - m).powi(2) / (n - 1.0);
            }
        }
        (mean, var.map(f64::sqrt))
    }

    #[test]
    fn untared_readings_carry_bias_weight_and_noise_of_the_set_size() {
        let params = FtParams::default();
        // Tool pointing down: sensor z along robot −z (rotate π about x).
        let down = Isometry3::from_parts(
            Translation3::new(0.5, 0.0, 0.3),
            UnitQuaternion::from_euler_angles(core::f64::consts::PI, 0.0, 0.0),
        );
        let mut s = sensor_at(down, params.clone());
        let samples: Vec<Wrench> = (0..20_000u64)
            .filter_map(|n| s.read(n * 1_000_000).unwrap())
            .map(|w| w.sensor)
            .collect();
        assert_eq!(samples.len(), 20_000, "one sample per period");
        let (mean, sd) = stats(&samples);
        let weight = 1.2 * 9.81; // along sensor +z when the tool points down
        let expect = [1.5, -0.8, 2.3 + weight, 0.03, -0.02, 0.01];
        for i in 0..6 {
            let sigma = if i < 3 { 0.025 } else { 0.00125 };
            assert!(
                (mean[i] - expect[i]).abs() < 4.0 * sigma / (20_000f64).sqrt() + 1e-12,
                "mean {i}: {}",
                mean[i]
            );
            assert!((sd[i] - sigma).abs() < 0.03 * sigma, "sd {i}: {}", sd[i]);
        }
        // Tared, the mean is zero.
        s.tare().unwrap();
        let tared: Vec<Wrench> = (20_000..30_000u64)
            .filter_map(|n| s.read(n * 1_000_000).unwrap())
            .map(|w| w.sensor)
            .collect();
        let (mean, _) = stats(&tared);
        assert!(mean.iter().take(3).all(|m| m.abs() < 0.002), "{mean:?}");
    }

    #[test]
    fn hand_force_at_the_tool_gives_force_and_lever_torque() {
        let params = FtParams {
            force_noise_n: 0.0,
            torque_noise_nm: 0.0,
            ..FtParams::default()
        };
        let mut s = sensor_at(Isometry3::translation(0.5, 0.0, 0.3), params);
        s.tare().unwrap();
        s.world.borrow_mut().set_hand_wrench(Wrench {
            force_n: Vector3::new(10.0, 0.0, 0.0),
            torque_nm: Vector3::zeros(),
        });
        let w = s.read(1_000_000).unwrap().unwrap().sensor;
        assert!((w.force_n - Vector3::new(10.0, 0.0, 0.0)).norm() < 1e-9);
        // 10 N along x, 0.15 m down z: torque (0, 1.5, 0) N·m about the sensor.
        assert!(
            (w.torque_nm - Vector3::new(0.0, 1.5, 0.0)).norm() < 1e-9,
            "{:?}",
            w.torque_nm
        );
    }

    #[test]
    fn sample_rate_seeds_and_faults() {
        let params = FtParams {
            sample_period_ns: 2_000_000,
            seed: 3,
            ..FtParams::default()
        };
        let mut a = sensor_at(Isometry3::identity(), params.clone());
        let mut b = sensor_at(Isometry3::identity(), params.clone());
        let got: Vec<_> = (0..10u64).map(|n| a.read(n * 1_000_000).unwrap()).collect();
        assert_eq!(
            got.iter().filter(|s| s.is_some()).count(),
            5,
            "500 Hz read at 1 kHz"
        );
        assert_eq!(
            got,
            (0..10u64)
                .map(|n| b.read(n * 1_000_000).unwrap())
                .collect::<Vec<_>>()
        );
        a.inject(FtFault::Stale);
        assert_eq!(a.read(100_000_000).unwrap(), None);
        a.inject(FtFault::Disconnected);
        assert_eq!(a.read(102_000_000), Err(FtError::Disconnected));
        assert_eq!(a.tare(), Err(FtError::Disconnected));
        a.clear_fault();
        let before = a.read(104_000_000).unwrap().unwrap();
        a.inject(FtFault::Frozen);
        let frozen = a.read(106_000_000).unwrap().unwrap();
        assert_eq!(frozen.sensor, before.sensor);
        assert_eq!(frozen.seq, before.seq + 1);
        let spike = Wrench {
            force_n: Vector3::new(0.0, 0.0, 80.0),
            torque_nm: Vector3::zeros(),
        };
        a.inject(FtFault::Spike {
            wrench_sensor: spike,
            samples: 1,
        });
        let s1 = a.read(108_000_000).unwrap().unwrap();
        let s2 = a.read(110_000_000).unwrap().unwrap();
        assert!(s1.sensor.force_n.z - s2.sensor.force_n.z > 70.0);
        // Saturation at the range.
        a.inject(FtFault::Spike {
            wrench_sensor: Wrench {
                force_n: Vector3::new(1e4, 0.0, 0.0),
                torque_nm: Vector3::zeros(),
            },
            samples: 1,
        });
        assert!(
            a.read(112_000_000).unwrap().unwrap().sensor.force_n.x > 1e3,
            "a spike after the converter"
        );
    }
}
