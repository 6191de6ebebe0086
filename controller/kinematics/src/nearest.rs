//! The inverse kinematics the loop commands: the analytic solution nearest the present joints
//! inside the limits, or, near a singularity, a damped-least-squares step from the present
//! joints (Nakamura and Hanafusa's variable damping), so joint rates stay bounded.

use nalgebra::{Isometry3, Matrix3, Matrix6, Rotation3, Vector3, Vector6};
use safety::Joints;

use super::{Config, Puma560, Singularity, WrapIntoLimits};

/// Why no joint setpoint could be found. `Copy` and string-free: it travels on the loop path.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
#[non_exhaustive]
pub enum IkError {
    /// A target or joint value is NaN or infinite.
    #[error("non-finite target or joints")]
    NonFinite,
    /// The pose is out of the arm's reach (no analytic solution, and damped least squares does
    /// not get within tolerance).
    #[error("pose out of reach")]
    Unreachable,
    /// The pose has solutions, but none inside the joint limits (less the margin).
    #[error("no solution inside the joint limits")]
    OutsideLimits,
    /// The required configuration has no solution inside the limits.
    #[error("no solution in the required configuration")]
    ConfigurationUnavailable,
}

/// Where the singularity zone begins, per measure of [`Singularity`] (absolute values).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SingularityThresholds {
    /// `|sin q5|`.
    pub wrist: f64,
    /// `|cos(q3 − atan2(a3, d4))|`.
    pub elbow: f64,
    /// Wrist centre distance from the joint-1 axis, m.
    pub shoulder_m: f64,
}

impl Default for SingularityThresholds {
    /// 5° of wrist bend, about 5° from a straight elbow, 5 cm from the shoulder axis.
    fn default() -> Self {
        Self {
            wrist: 0.087,
            elbow: 0.087,
            shoulder_m: 0.05,
        }
    }
}

impl SingularityThresholds {
    /// `min(|measure| / threshold)`: below 1 inside the zone of at least one singularity.
    pub fn closeness(&self, s: &Singularity) -> f64 {
        (s.wrist.abs() / self.wrist)
            .min(s.elbow.abs() / self.elbow)
            .min(s.shoulder_m.abs() / self.shoulder_m)
    }
}

/// Options of [`Puma560::ik_nearest`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct IkOptions {
    /// Margin kept from every joint limit, rad.
    pub limit_margin_rad: f64,
    /// Inside this zone the damped-least-squares step replaces the analytic solution.
    pub dls_zone: SingularityThresholds,
    /// Damping at the singularity itself (λ, in the Jacobian's mixed units).
    pub dls_lambda_max: f64,
    /// Newton steps of damped least squares per call.
    pub dls_iterations: u8,
    /// Largest position error a damped solution of a pose just out of reach may keep, m.
    pub max_error_m: f64,
    /// Largest orientation error a damped solution of a pose just out of reach may keep, rad.
    pub max_error_rad: f64,
    /// Only this configuration (a planned path keeps one).
    pub config: Option<Config>,
    /// Weights of the joint distance `Σ w (q − q_now)²` that picks the nearest solution.
    pub weights: Joints,
}

impl Default for IkOptions {
    fn default() -> Self {
        Self {
            limit_margin_rad: 0.0,
            dls_zone: SingularityThresholds::default(),
            dls_lambda_max: 0.05,
            dls_iterations: 3,
            max_error_m: 1e-3,
            max_error_rad: 0.02,
            config: None,
            weights: [1.0; 6],
        }
    }
}

/// How a setpoint was found.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum IkMethod {
    /// Exact analytic solution.
    Analytic,
    /// Damped least squares near a singularity: small pose error, bounded joint rates.
    DampedLeastSquares,
}

/// A joint setpoint for a tool target.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct IkResult {
    /// Joint angles inside the limits, rad.
    pub q_rad: Joints,
    /// The analytic configuration it belongs to (for damped steps: that of the nearest
    /// analytic solution, when there is one).
    pub config: Option<Config>,
    /// Analytic or damped.
    pub method: IkMethod,
    /// Singularity measures at `q_rad`.
    pub singularity: Singularity,
    /// Remaining tool position error, m (rounding for analytic solutions).
    pub position_error_m: f64,
    /// Remaining tool orientation error, rad.
    pub orientation_error_rad: f64,
}

impl Puma560 {
    /// The joints that put the tool at `robot_from_tool`, nearest `q_now_rad` inside the
    /// limits. Allocation-free, O(1): for the 1 kHz loop.
    pub fn ik_nearest(
        &self,
        robot_from_tool: &Isometry3<f64>,
        q_now_rad: &Joints,
        opts: &IkOptions,
    ) -> Result<IkResult, IkError> {
        if !iso_finite(robot_from_tool) || !q_now_rad.iter().all(|q| q.is_finite()) {
            return Err(IkError::NonFinite);
        }
        // A planned path keeps one configuration: solve that one alone. Where it has a
        // solution inside the limits, it is the one the search below would pick (the only
        // candidate); otherwise the search runs, to say why there is none.
        if let Some(c) = opts.config {
            let (r, p) = self.flange_target(robot_from_tool);
            if let Some(w) = self
                .ik_rp(&r, &p, c)
                .and_then(|q| self.limits.wrap_near(&q, q_now_rad, opts.limit_margin_rad))
            {
                return self.setpoint_from(robot_from_tool, q_now_rad, opts, c, w);
            }
        }
        let sols = self.ik_all(robot_from_tool);
        let mut best: Option<(f64, Config, Joints)> = None;
        let mut in_config = false;
        for (c, q) in sols.iter() {
            if opts.config.is_some_and(|k| k != c) {
                continue;
            }
            in_config = true;
            let Some(w) = self.limits.wrap_near(&q, q_now_rad, opts.limit_margin_rad) else {
                continue;
            };
            let d: f64 = (0..6)
                .map(|j| opts.weights[j] * (w[j] - q_now_rad[j]).powi(2))
                .sum();
            if best.is_none_or(|(bd, _, _)| d < bd) {
                best = Some((d, c, w));
            }
        }
        match best {
            Some((_, c, q)) => self.setpoint_from(robot_from_tool, q_now_rad, opts, c, q),
            None if sols.count() == 0
                && opts.dls_zone.closeness(&self.singularity(q_now_rad)) < 1.0 =>
            {
                // Just beyond the reach boundary (elbow straight): accept a small error only.
                self.dls(robot_from_tool, q_now_rad, opts, None, true)
            }
            None if sols.count() == 0 => Err(IkError::Unreachable),
            None if opts.config.is_some() && !in_config => Err(IkError::ConfigurationUnavailable),
            None => Err(IkError::OutsideLimits),
        }
    }

    /// The setpoint from the nearest analytic solution `q` (configuration `c`): `q` itself, or
    /// near a singularity (at `q` or at `q_now`) the damped step.
    fn setpoint_from(
        &self,
        robot_from_tool: &Isometry3<f64>,
        q_now_rad: &Joints,
        opts: &IkOptions,
        c: Config,
        q: Joints,
    ) -> Result<IkResult, IkError> {
        let near_now = opts.dls_zone.closeness(&self.singularity(q_now_rad)) < 1.0;
        let s = self.singularity(&q);
        if opts.dls_zone.closeness(&s) >= 1.0 && !near_now {
            let (pe, oe) = self.pose_error(&q, robot_from_tool);
            return Ok(IkResult {
                q_rad: q,
                config: Some(c),
                method: IkMethod::Analytic,
                singularity: s,
                position_error_m: pe,
                orientation_error_rad: oe,
            });
        }
        // Reachable: the damped step is the setpoint whatever error it keeps; the following
        // cycles close it.
        self.dls(robot_from_tool, q_now_rad, opts, Some(c), false)
    }

    /// Damped least squares from `q_now`: `Δq = Jᵀ (J Jᵀ + λ² I)⁻¹ e`, with λ growing inside the
    /// singularity zone.
    fn dls(
        &self,
        target: &Isometry3<f64>,
        q_now: &Joints,
        opts: &IkOptions,
        config: Option<Config>,
        bounded_error: bool,
    ) -> Result<IkResult, IkError> {
        let rt = *target.rotation.to_rotation_matrix().matrix();
        let pt = target.translation.vector;
        let mut q = *q_now;
        for _ in 0..opts.dls_iterations {
            let (r, p, j) = self.fk_jacobian_rp(&q);
            let e = twist_error(&r, &p, &rt, &pt);
            let m = opts.dls_zone.closeness(&self.singularity(&q)).min(1.0);
            let lambda2 = opts.dls_lambda_max.powi(2) * (1.0 - m * m) + 1e-10;
            let a = j * j.transpose() + Matrix6::identity() * lambda2;
            let Some(ch) = a.cholesky() else {
                return Err(IkError::Unreachable);
            };
            let dq = j.transpose() * ch.solve(&e);
            for k in 0..6 {
                q[k] += dq[k];
            }
        }
        if !self.limits.contains(&q, opts.limit_margin_rad) {
            return Err(IkError::OutsideLimits);
        }
        let (pe, oe) = self.pose_error(&q, target);
        if bounded_error && !(pe <= opts.max_error_m && oe <= opts.max_error_rad) {
            return Err(IkError::Unreachable);
        }
        Ok(IkResult {
            q_rad: q,
            config,
            method: IkMethod::DampedLeastSquares,
            singularity: self.singularity(&q),
            position_error_m: pe,
            orientation_error_rad: oe,
        })
    }

    /// Position (m) and orientation (rad) error of the tool at `q` from `target`.
    pub fn pose_error(&self, q: &Joints, target: &Isometry3<f64>) -> (f64, f64) {
        let (r, p) = self.fk_rp(q);
        let rt = target.rotation.to_rotation_matrix();
        let e = twist_error(&r, &p, rt.matrix(), &target.translation.vector);
        (e.fixed_rows::<3>(0).norm(), e.fixed_rows::<3>(3).norm())
    }
}

/// `[p_t − p; ω]` with `ω` the rotation vector of `R_t Rᵀ` (robot frame).
#[inline]
fn twist_error(
    r: &Matrix3<f64>,
    p: &Vector3<f64>,
    rt: &Matrix3<f64>,
    pt: &Vector3<f64>,
) -> Vector6<f64> {
    let w = Rotation3::from_matrix_unchecked(rt * r.transpose()).scaled_axis();
    let dp = pt - p;
    Vector6::new(dp.x, dp.y, dp.z, w.x, w.y, w.z)
}

fn iso_finite(t: &Isometry3<f64>) -> bool {
    t.translation.vector.iter().all(|v| v.is_finite())
        && t.rotation.coords.iter().all(|v| v.is_finite())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn arm() -> Puma560 {
        Puma560::corke().with_tool(Isometry3::translation(0.0, 0.0, 0.15))
    }

    #[test]
    fn nearest_is_the_present_configuration() {
        let arm = arm();
        let q = [0.4, 0.6, -2.2, 0.7, 0.8, -0.3];
        let t = arm.fk(&q) * Isometry3::translation(0.0005, 0.0, 0.0);
        let r = arm.ik_nearest(&t, &q, &IkOptions::default()).unwrap();
        assert_eq!(r.method, IkMethod::Analytic);
        let d: f64 = (0..6)
            .map(|j| (r.q_rad[j] - q[j]).abs())
            .fold(0.0, f64::max);
        assert!(d < 0.01, "{d}");
        assert!(r.position_error_m < 1e-12);
    }

    #[test]
    fn a_required_configuration_gets_what_the_search_over_all_eight_picks() {
        let arm = arm();
        // The search's own pick, written out: the configuration's slot of all eight, wrapped
        // into the limits nearest the present joints.
        let searched = |t: &Isometry3<f64>, q: &Joints, c: Config, margin: f64| {
            let s = arm.ik_all(t).get(c)?;
            arm.limits().wrap_near(&s, q, margin)
        };
        let mut checked = 0;
        for i in 0..400 {
            let f = i as f64;
            let q = [
                (0.37 * f).sin() * 2.0,
                0.3 + 0.5 * (0.23 * f).cos(),
                -2.2 + 0.6 * (0.41 * f).sin(),
                (0.53 * f).cos() * 2.5,
                0.6 + 0.7 * (0.29 * f).sin(),
                (0.61 * f).sin() * 3.0,
            ];
            let t = arm.fk(&q) * Isometry3::translation(0.002 * (0.7 * f).sin(), 0.001, 0.0);
            for c in Config::ALL {
                let opts = IkOptions {
                    config: Some(c),
                    limit_margin_rad: 0.02,
                    ..IkOptions::default()
                };
                let got = arm.ik_nearest(&t, &q, &opts);
                let clear = |q: &Joints| opts.dls_zone.closeness(&arm.singularity(q)) >= 1.0;
                match searched(&t, &q, c, opts.limit_margin_rad) {
                    // Away from singularities: exactly that solution, analytic.
                    Some(w) if clear(&w) && clear(&q) => {
                        let r = got.unwrap();
                        assert_eq!((r.method, r.config), (IkMethod::Analytic, Some(c)));
                        assert_eq!(r.q_rad, w, "pose {i}, {c}");
                        checked += 1;
                    }
                    // Near one the damped step takes over (its own tests are below).
                    Some(_) => {}
                    // None in this configuration: an error, or just beyond the reach (no
                    // solution at all) the bounded damped step.
                    None => assert!(
                        got.is_err()
                            || got
                                .is_ok_and(|r| r.method == IkMethod::DampedLeastSquares
                                    && r.config.is_none()),
                        "pose {i}, {c}: {got:?}"
                    ),
                }
            }
        }
        assert!(checked > 1000, "{checked}");
    }

    #[test]
    fn joint_six_wraps_to_the_nearest_turn() {
        let arm = arm();
        // q6 = 4 rad: the toolbox returns 4 − 2π; the nearest representative is 4.
        let q = [0.4, 0.6, -2.2, 0.7, 0.8, 4.0];
        let r = arm
            .ik_nearest(&arm.fk(&q), &q, &IkOptions::default())
            .unwrap();
        assert!((r.q_rad[5] - 4.0).abs() < 1e-9);
    }

    #[test]
    fn near_the_wrist_singularity_damped_steps_stay_small() {
        let arm = arm();
        let opts = IkOptions::default();
        // Wrist almost straight; a target that the analytic solution reaches by spinning
        // joints 4 and 6 half a turn each.
        let q = [0.4, 0.6, -2.2, 0.7, 0.01, -0.3];
        let mut qb = q;
        qb[4] = -0.01;
        qb[3] += 1.0;
        qb[5] -= 1.0;
        let t = arm.fk(&qb);
        let r = arm.ik_nearest(&t, &q, &opts).unwrap();
        assert_eq!(r.method, IkMethod::DampedLeastSquares);
        let step: f64 = (0..6)
            .map(|j| (r.q_rad[j] - q[j]).abs())
            .fold(0.0, f64::max);
        assert!(step < 0.2, "{step}");
        let (pe0, oe0) = arm.pose_error(&q, &t);
        // Position and orientation trade off under damping: their sum (orientation scaled by
        // the tool length) falls.
        assert!(r.position_error_m + 0.15 * r.orientation_error_rad < pe0 + 0.15 * oe0);
        // Tracking the same target cycle after cycle converges, in bounded steps.
        let mut qc = r.q_rad;
        for _ in 0..500 {
            let next = arm.ik_nearest(&t, &qc, &opts).unwrap().q_rad;
            let step: f64 = (0..6).map(|j| (next[j] - qc[j]).abs()).fold(0.0, f64::max);
            assert!(step < 0.2, "{step}");
            qc = next;
        }
        let (pe, _) = arm.pose_error(&qc, &t);
        assert!(pe < pe0 / 5.0, "{pe}");
    }

    #[test]
    fn errors_are_reported() {
        let arm = arm();
        let q = [0.0, 0.8, -2.6, 0.0, 0.7, 0.0];
        let opts = IkOptions::default();
        let far = Isometry3::translation(3.0, 0.0, 0.0);
        assert_eq!(arm.ik_nearest(&far, &q, &opts), Err(IkError::Unreachable));
        let nan = Isometry3::translation(f64::NAN, 0.0, 0.0);
        assert_eq!(arm.ik_nearest(&nan, &q, &opts), Err(IkError::NonFinite));
        // A pose whose every solution needs joint 5 beyond 100°: fold joint 5 to 120°.
        let q5 = [0.2, 0.6, -2.2, 0.0, 120f64.to_radians(), 0.0];
        let t = arm.fk(&q5);
        let all = arm.ik_all(&t);
        assert!(all.count() > 0);
        let res = arm.ik_nearest(&t, &q, &opts);
        // Either the flipped wrist solves it inside the limits, or the limits refuse it.
        match res {
            Ok(r) => assert!(arm.limits().contains(&r.q_rad, 0.0)),
            Err(e) => assert_eq!(e, IkError::OutsideLimits),
        }
    }
}
