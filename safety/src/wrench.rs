//! From the wrist sensor's reading to the contact wrench at the burr: bias removed and the
//! tool's weight compensated for the current orientation.
//!
//! The sensor reads `w_meas = w_contact + w_weight(R) + bias` in the sensor frame, where
//! `w_weight(R)` is the tool's weight (mass `m`, centre of mass `c` in the sensor frame) for the
//! orientation `R = robot_from_sensor.rotation`: force `Rᵀ m g` and torque `c × Rᵀ m g` about
//! the sensor origin, with gravity `g` in the robot frame. [`WrenchModel::tare`] estimates the
//! bias with the tool free (`bias = w_meas − w_weight(R)`), so a hardware tare at another
//! orientation does no harm. The contact wrench is then moved to the burr centre.

use nalgebra::{Isometry3, Vector3};

use crate::error::SafetyError;
use crate::types::Wrench;

/// The tool mounted on the sensor, and where the sensor sits on the tool.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ToolLoad {
    /// Mass of everything on the tool side of the sensor, kg.
    pub mass_kg: f64,
    /// Its centre of mass in the sensor frame, m.
    pub com_sensor_m: Vector3<f64>,
    /// Pose of the sensor frame in the tool frame (tool = burr centre).
    pub tool_from_sensor: Isometry3<f64>,
    /// Gravity in the robot frame, m/s² (e.g. `(0, 0, −9.81)`).
    pub gravity_robot_m_s2: Vector3<f64>,
    /// Largest bias force a tare may find, N (a larger one means a load on the tool or a
    /// faulty sensor).
    pub max_bias_force_n: f64,
    /// Largest bias torque a tare may find, N·m.
    pub max_bias_torque_nm: f64,
    /// Largest contact force the current bias reads that a new tare may absorb, N: sensor
    /// drift, not a load. Above it the tool is held against something (the burr stalled in the
    /// bone, a hand on the tool), and a bias taken then would read the load's release as a
    /// pull toward it — a jog would drive the burr back in by itself.
    pub max_retare_load_n: f64,
}

/// The compensation model and the current bias.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct WrenchModel {
    load: ToolLoad,
    bias_sensor: Wrench,
    tared: bool,
}

impl WrenchModel {
    /// A model with zero bias, not yet tared.
    pub fn new(load: ToolLoad) -> Self {
        WrenchModel {
            load,
            bias_sensor: Wrench::zero(),
            tared: false,
        }
    }

    /// The configured load.
    pub fn load(&self) -> &ToolLoad {
        &self.load
    }

    /// The current bias, sensor frame.
    pub fn bias_sensor(&self) -> Wrench {
        self.bias_sensor
    }

    /// True once a tare succeeded.
    pub fn is_tared(&self) -> bool {
        self.tared
    }

    /// `robot_from_sensor` for the tool pose `robot_from_tool`.
    pub fn robot_from_sensor(&self, robot_from_tool: &Isometry3<f64>) -> Isometry3<f64> {
        robot_from_tool * self.load.tool_from_sensor
    }

    /// The tool's weight as the sensor feels it at this tool pose: sensor frame, torque about
    /// the sensor origin.
    pub fn weight_sensor(&self, robot_from_tool: &Isometry3<f64>) -> Wrench {
        let r = self.robot_from_sensor(robot_from_tool).rotation;
        let f = r.inverse_transform_vector(&(self.load.gravity_robot_m_s2 * self.load.mass_kg));
        Wrench {
            force_n: f,
            torque_nm: self.load.com_sensor_m.cross(&f),
        }
    }

    /// Takes the bias from a reading with the tool free at this pose. Refuses a non-finite
    /// reading, a bias beyond the configured maximum (someone is touching the tool, or the
    /// sensor is faulty), and, once tared, a reading in which the current bias sees a contact
    /// force above [`ToolLoad::max_retare_load_n`]; the previous bias is kept then.
    pub fn tare(
        &mut self,
        measured_sensor: &Wrench,
        robot_from_tool: &Isometry3<f64>,
    ) -> Result<(), SafetyError> {
        if !measured_sensor.is_finite() {
            return Err(SafetyError::TareRefused {
                problem: "the wrench is not finite",
            });
        }
        if self.tared
            && self
                .contact_sensor(measured_sensor, robot_from_tool)
                .force_n
                .norm()
                > self.load.max_retare_load_n
        {
            return Err(SafetyError::TareRefused {
                problem: "the tool is loaded (the current bias reads a contact force): free it first",
            });
        }
        let w = self.weight_sensor(robot_from_tool);
        let bias = Wrench {
            force_n: measured_sensor.force_n - w.force_n,
            torque_nm: measured_sensor.torque_nm - w.torque_nm,
        };
        if bias.force_n.norm() > self.load.max_bias_force_n
            || bias.torque_nm.norm() > self.load.max_bias_torque_nm
        {
            return Err(SafetyError::TareRefused {
                problem: "the bias exceeds its configured maximum (tool not free?)",
            });
        }
        self.bias_sensor = bias;
        self.tared = true;
        Ok(())
    }

    /// The contact wrench in the sensor frame, about the sensor origin.
    pub fn contact_sensor(
        &self,
        measured_sensor: &Wrench,
        robot_from_tool: &Isometry3<f64>,
    ) -> Wrench {
        let w = self.weight_sensor(robot_from_tool);
        Wrench {
            force_n: measured_sensor.force_n - self.bias_sensor.force_n - w.force_n,
            torque_nm: measured_sensor.torque_nm - self.bias_sensor.torque_nm - w.torque_nm,
        }
    }

    /// The contact wrench at the burr centre, expressed in the tool frame.
    pub fn contact_tool(
        &self,
        measured_sensor: &Wrench,
        robot_from_tool: &Isometry3<f64>,
    ) -> Wrench {
        let c = self.contact_sensor(measured_sensor, robot_from_tool);
        let ts = &self.load.tool_from_sensor;
        let f = ts.rotation * c.force_n;
        // Moment about the burr centre = moment about the sensor origin + (sensor − burr) × F.
        let t = ts.rotation * c.torque_nm + ts.translation.vector.cross(&f);
        Wrench {
            force_n: f,
            torque_nm: t,
        }
    }

    /// The contact wrench at the burr centre, expressed in the robot frame's axes.
    pub fn contact_robot(
        &self,
        measured_sensor: &Wrench,
        robot_from_tool: &Isometry3<f64>,
    ) -> Wrench {
        let c = self.contact_tool(measured_sensor, robot_from_tool);
        Wrench {
            force_n: robot_from_tool.rotation * c.force_n,
            torque_nm: robot_from_tool.rotation * c.torque_nm,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;
    use nalgebra::{Translation3, UnitQuaternion};

    fn load() -> ToolLoad {
        ToolLoad {
            mass_kg: 1.2,
            com_sensor_m: Vector3::new(0.01, 0.0, 0.08),
            tool_from_sensor: Isometry3::from_parts(
                Translation3::new(0.0, 0.0, -0.15),
                UnitQuaternion::from_euler_angles(0.0, 0.0, 0.5),
            ),
            gravity_robot_m_s2: Vector3::new(0.0, 0.0, -9.81),
            max_bias_force_n: 40.0,
            max_bias_torque_nm: 4.0,
            max_retare_load_n: 15.0,
        }
    }

    /// What an ideal sensor reads at this pose for a contact wrench applied at the burr centre
    /// (robot-frame axes), with a given bias: built the other way round from the model.
    fn reading(
        m: &WrenchModel,
        pose: &Isometry3<f64>,
        contact_robot: &Wrench,
        bias: &Wrench,
    ) -> Wrench {
        let rs = m.robot_from_sensor(pose);
        let f_s = rs.rotation.inverse_transform_vector(&contact_robot.force_n);
        // Burr centre in the sensor frame; moment about the sensor origin.
        let burr_s = m.load.tool_from_sensor.inverse().translation.vector;
        let t_s = rs
            .rotation
            .inverse_transform_vector(&contact_robot.torque_nm)
            + burr_s.cross(&f_s);
        let w = m.weight_sensor(pose);
        Wrench {
            force_n: f_s + w.force_n + bias.force_n,
            torque_nm: t_s + w.torque_nm + bias.torque_nm,
        }
    }

    #[test]
    fn weight_is_compensated_in_every_orientation_after_one_tare() {
        let mut m = WrenchModel::new(load());
        let bias = Wrench {
            force_n: Vector3::new(3.0, -2.0, 5.0),
            torque_nm: Vector3::new(0.1, 0.2, -0.3),
        };
        let p0 =
            Isometry3::from_parts(Translation3::new(0.4, 0.0, 0.3), UnitQuaternion::identity());
        m.tare(&reading(&m, &p0, &Wrench::zero(), &bias), &p0)
            .unwrap();
        assert!(m.is_tared());
        for (r, p, y) in [
            (0.0, 0.0, 0.0),
            (1.0, 0.3, -2.0),
            (3.0, -1.2, 0.4),
            (-0.7, 1.5, 2.5),
        ] {
            let pose = Isometry3::from_parts(
                Translation3::new(0.3, 0.1, 0.2),
                UnitQuaternion::from_euler_angles(r, p, y),
            );
            let free = m.contact_robot(&reading(&m, &pose, &Wrench::zero(), &bias), &pose);
            assert_relative_eq!(free.force_n, Vector3::zeros(), epsilon = 1e-9);
            assert_relative_eq!(free.torque_nm, Vector3::zeros(), epsilon = 1e-9);
            let push = Wrench {
                force_n: Vector3::new(5.0, -1.0, 2.0),
                torque_nm: Vector3::new(0.0, 0.3, 0.1),
            };
            let got = m.contact_robot(&reading(&m, &pose, &push, &bias), &pose);
            assert_relative_eq!(got.force_n, push.force_n, epsilon = 1e-9);
            assert_relative_eq!(got.torque_nm, push.torque_nm, epsilon = 1e-9);
        }
    }

    #[test]
    fn untared_model_misreads_the_weight_and_tare_refuses_large_bias() {
        let mut m = WrenchModel::new(load());
        let pose = Isometry3::identity();
        // Hardware tare at this pose: the reading is zero although the weight acts.
        let c = m.contact_robot(&Wrench::zero(), &pose);
        assert_relative_eq!(c.force_n.z, 1.2 * 9.81, epsilon = 1e-9);
        let big = Wrench {
            force_n: Vector3::new(0.0, 60.0, 0.0),
            torque_nm: Vector3::zeros(),
        };
        assert!(m.tare(&big, &pose).is_err());
        let nan = Wrench {
            force_n: Vector3::new(f64::NAN, 0.0, 0.0),
            torque_nm: Vector3::zeros(),
        };
        assert!(m.tare(&nan, &pose).is_err());
        assert!(!m.is_tared());
        m.tare(&Wrench::zero(), &pose).unwrap();
        let c = m.contact_robot(&Wrench::zero(), &pose);
        assert_relative_eq!(c.force_n, Vector3::zeros(), epsilon = 1e-12);
    }

    /// Once tared, a tare refuses a reading the bias sees as a load (the burr stalled against
    /// the bone after a cutting stop: 30 N), which would otherwise become the bias, and takes
    /// one that is drift (5 N).
    #[test]
    fn a_new_tare_refuses_to_absorb_a_load_and_takes_drift() {
        let mut m = WrenchModel::new(load());
        let pose =
            Isometry3::from_parts(Translation3::new(0.4, 0.0, 0.3), UnitQuaternion::identity());
        let bias = Wrench {
            force_n: Vector3::new(3.0, -2.0, 5.0),
            torque_nm: Vector3::zeros(),
        };
        m.tare(&reading(&m, &pose, &Wrench::zero(), &bias), &pose)
            .unwrap();
        let push = |n: f64| Wrench {
            force_n: Vector3::new(0.0, 0.0, n),
            torque_nm: Vector3::zeros(),
        };
        let loaded = reading(&m, &pose, &push(30.0), &bias);
        assert!(m.tare(&loaded, &pose).is_err());
        let c = m.contact_robot(&loaded, &pose);
        assert_relative_eq!(c.force_n.z, 30.0, epsilon = 1e-9);
        let drift = reading(&m, &pose, &push(5.0), &bias);
        m.tare(&drift, &pose).unwrap();
        let c = m.contact_robot(&drift, &pose);
        assert_relative_eq!(c.force_n, Vector3::zeros(), epsilon = 1e-9);
    }
}
