//! Force-guided jog in closed loop: the contact wrench is read through the simulated sensor,
//! the admittance law gives the next tool pose, the gantry's exact IK turns it into joints,
//! and the gate checks it in the same jog context.

// Test code: a failed unwrap is a failed test.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::needless_range_loop)]

mod common;

use common::*;
use nalgebra::Vector3;
use safety::{
    CutConstraint, Decision, DriveState, Jog, JogConfig, JogInput, JogMode, JogOutput, JogStatus,
    MotionContext, Outcome, Reason, StopCategory, Wrench,
};

struct JogRig {
    rig: Rig<Gantry>,
    jog: Jog,
}

impl JogRig {
    fn at(home: safety::Joints) -> JogRig {
        let rig = Rig::ready(gantry_config(), Gantry, home);
        let jog = Jog::new(JogConfig::default(), &rig.gate).unwrap();
        JogRig { rig, jog }
    }

    /// One cycle: `contact` at the burr, jog step, IK, gate. `spoil` edits the jog input and
    /// the gate input the same way (enabling, wrench age).
    fn cycle_with(
        &mut self,
        mode: JogMode<'_>,
        contact: Wrench,
        spoil: impl Fn(&mut JogInput<'_>),
    ) -> (JogOutput, Decision) {
        self.rig.contact_robot = contact;
        let w = sensor_reading(&self.rig.gate, self.rig.gate.released_pose(), &contact);
        let mut ji = JogInput {
            dt_s: 0.001,
            mode,
            wrench_sensor: w,
            wrench_age_cycles: 0,
            enabling_held: true,
        };
        spoil(&mut ji);
        let out = self.jog.step(&self.rig.gate, &ji);
        let q = Gantry.ik(&out.robot_from_tool_target);
        let mut gi = self.rig.input(MotionContext::Jog(mode), q);
        gi.wrench_sensor = ji.wrench_sensor;
        gi.wrench_age_cycles = ji.wrench_age_cycles;
        gi.enabling_held = ji.enabling_held;
        (out, self.rig.step(&gi).decision)
    }

    fn cycle(&mut self, mode: JogMode<'_>, contact: Wrench) -> (JogOutput, Decision) {
        self.cycle_with(mode, contact, |_| {})
    }

    /// Runs `n` cycles; asserts the gate never stops; returns the decisions.
    fn run(&mut self, mode: JogMode<'_>, contact: Wrench, n: usize) -> Vec<Decision> {
        (0..n)
            .map(|k| {
                let (o, d) = self.cycle(mode, contact);
                assert!(!d.outcome.is_stop(), "cycle {k}: {d:?} / {o:?}");
                assert_eq!(o.status, JogStatus::Active);
                d
            })
            .collect()
    }
}

fn speed(d: &Decision) -> f64 {
    d.tcp_speed_m_s
}

#[test]
fn steady_speed_is_the_force_beyond_the_deadband_over_the_damping() {
    let mut j = JogRig::at(GANTRY_HOME);
    let ds = j.run(JogMode::Free, push(Vector3::x(), 12.0), 1000);
    let want = (12.0 - 2.0) / 60.0;
    let v = speed(ds.last().unwrap());
    assert!((v - want).abs() < want * 0.01, "{v} m/s, want {want}");
    let p = j.rig.burr();
    assert!(
        p.y.abs() < 1e-9 && (p.z - 0.12).abs() < 1e-9,
        "moves along the push: {p}"
    );
    // Let go: it slows down monotonically — at the acceleration limit, then with the virtual
    // time constant M/D = 33 ms — without a stop.
    let ds = j.run(JogMode::Free, Wrench::zero(), 300);
    assert!(ds.windows(2).all(|w| speed(&w[1]) <= speed(&w[0]) + 1e-12));
    let t_slow = ds.iter().position(|d| speed(d) < 1e-3).unwrap() as f64 * 0.001;
    assert!(t_slow <= 0.25, "below 1 mm/s after {t_slow} s");
}

#[test]
fn inside_the_deadband_nothing_moves() {
    let mut j = JogRig::at(GANTRY_HOME);
    let start = j.rig.burr();
    j.run(JogMode::Free, push(Vector3::new(1.0, -1.0, 0.3), 1.9), 300);
    assert_eq!(j.rig.burr(), start);
}

#[test]
fn the_tool_weight_is_compensated_in_a_new_orientation() {
    let mut j = JogRig::at(GANTRY_HOME);
    let tared_at = sensor_reading(&j.rig.gate, j.rig.gate.released_pose(), &Wrench::zero());
    // Turn the tool (roll ≈ 0.45 rad, pitch ≈ −0.3 rad) with a rapid move, then rest.
    j.rig
        .cruise(MotionContext::Rapid, [0.0, 0.0, 0.0, 0.5, -0.33, 0.0], 900);
    for _ in 0..300 {
        j.rig.idle();
    }
    let now = sensor_reading(&j.rig.gate, j.rig.gate.released_pose(), &Wrench::zero());
    let change = (now.force_n - tared_at.force_n).norm();
    assert!(
        change > 5.0,
        "the raw reading changed by {change} N: uncompensated, it would move"
    );
    let start = *j.rig.gate.released_pose();
    j.run(JogMode::Free, Wrench::zero(), 500);
    let end = j.rig.gate.released_pose();
    assert!((end.translation.vector - start.translation.vector).norm() < 1e-9);
    assert!(end.rotation.angle_to(&start.rotation) < 1e-9);
}

#[test]
fn hand_guiding_never_exceeds_250_mm_s_at_the_burr_or_the_wrist() {
    let mut j = JogRig::at(GANTRY_HOME);
    let mut prev_wrist = j.rig.gate.wrist_point(j.rig.gate.released_pose());
    let mut top: f64 = 0.0;
    for _ in 0..600 {
        let (_, d) = j.cycle(JogMode::Free, push(Vector3::new(-1.0, 1.0, 0.0), 70.0));
        assert!(!d.outcome.is_stop());
        let wrist = j.rig.gate.wrist_point(j.rig.gate.released_pose());
        let vw = (wrist - prev_wrist).norm() / 0.001;
        prev_wrist = wrist;
        assert!(speed(&d) <= 0.25 * (1.0 + 1e-9) && vw <= 0.25 * (1.0 + 1e-9));
        top = top.max(speed(&d));
    }
    assert!(top > 0.249, "reaches the limit: {top}");
}

#[test]
fn translation_only_ignores_torque_and_free_mode_turns_about_the_burr() {
    let twist = Wrench {
        force_n: Vector3::zeros(),
        torque_nm: Vector3::new(0.0, 0.0, 0.5),
    };
    let mut j = JogRig::at(GANTRY_HOME);
    let start = *j.rig.gate.released_pose();
    j.run(JogMode::TranslationOnly, twist, 300);
    assert!(
        j.rig
            .gate
            .released_pose()
            .rotation
            .angle_to(&start.rotation)
            < 1e-12
    );
    let mut j = JogRig::at(GANTRY_HOME);
    j.run(JogMode::Free, twist, 300);
    let end = j.rig.gate.released_pose();
    assert!(end.rotation.angle_to(&start.rotation) > 0.05, "turned");
    assert!(
        (end.translation.vector - start.translation.vector).norm() < 1e-9,
        "about the burr"
    );
}

/// Plane-limit clearance of the burr (negative = penetration), m.
fn plane_clearance(c: &CutConstraint, j: &JogRig) -> f64 {
    c.plane_wall(&j.rig.burr(), 0.003).clearance_m
}

#[test]
fn in_plane_the_burr_slows_smoothly_and_settles_on_the_plane() {
    let c = test_cut(1);
    let mode = JogMode::InPlane(&c);
    let mut j = JogRig::at(GANTRY_HOME);
    let mut prev_v = 0.0;
    let mut plane_limited = 0;
    for k in 0..2000 {
        let (o, d) = j.cycle(mode, push(-Vector3::z(), 20.0));
        // The jog says which wall shaped its approach; here only the plane is near.
        match o.wall_limited {
            None => {}
            Some(safety::WallKind::Plane) => plane_limited += 1,
            Some(w) => panic!("cycle {k}: limited by {w:?}"),
        }
        assert!(!d.outcome.is_stop(), "cycle {k}: {d:?}");
        let gap = plane_clearance(&c, &j);
        assert!(gap >= -1e-9, "never below the plane: {gap}");
        // Smooth: the speed changes by at most the jog's acceleration limit.
        assert!((speed(&d) - prev_v).abs() <= 1.5e-3 + 1e-9, "cycle {k}");
        prev_v = speed(&d);
        // The jog saw the plane as its nearest wall (one step earlier).
        let seen = o.nearest_wall_m.unwrap();
        assert!(
            seen >= gap - 1e-12 && seen <= gap + speed(&d) * 0.001 + 1e-12,
            "cycle {k}"
        );
    }
    let gap = plane_clearance(&c, &j);
    assert!(gap < 2e-4, "settled on the plane: {gap} m above");
    assert!(
        plane_limited > 10,
        "the plane shaped the approach: {plane_limited} cycles"
    );
}

#[test]
fn in_plane_the_burr_slides_along_the_plane_and_stops_at_the_boundary() {
    let c = test_cut(1);
    let mode = JogMode::InPlane(&c);
    let mut j = JogRig::at(GANTRY_HOME);
    j.run(mode, push(-Vector3::z(), 20.0), 1500);
    let ds = j.run(mode, push(Vector3::new(1.0, 0.0, -2.0), 22.0), 2500);
    let top = ds.iter().map(speed).fold(0.0, f64::max);
    assert!(top > 0.1, "slides freely: {top} m/s");
    let edge = c.boundary_clearance(&j.rig.burr(), 0.003);
    assert!((-1e-9..3e-4).contains(&edge), "at the boundary: {edge}");
    assert!(plane_clearance(&c, &j) >= -1e-9);
}

#[test]
fn from_outside_the_prism_the_burr_is_drawn_back_in() {
    let c = test_cut(1);
    let mode = JogMode::InPlane(&c);
    let mut j = JogRig::at([0.44, 0.0, 0.12, 0.0, 0.0, 0.0]);
    let before = c.boundary_clearance(&j.rig.burr(), 0.003);
    assert!(before < -0.01);
    // Even pushing outwards, it only ever gets closer to the inside; and the burr does not
    // spin on the way (outside the prism is tissue the plan does not cut: ligaments).
    let tol = safety::GateConfig::default().cut_tolerance_m;
    let mut prev = before;
    let mut spun_inside = false;
    for _ in 0..3000 {
        let (_, d) = j.cycle(mode, push(Vector3::x(), 5.0));
        assert!(!d.outcome.is_stop(), "{d:?}");
        let now = c.boundary_clearance(&j.rig.burr(), 0.003);
        assert!(now >= prev - 1e-12);
        assert!(
            !d.spindle_on || now >= -tol,
            "spinning {now} m outside the prism"
        );
        spun_inside |= d.spindle_on;
        prev = now;
    }
    assert!(prev > -1e-4, "back at the boundary: {prev}");
    assert!(
        spun_inside,
        "the burr spins again once it is back in the prism"
    );
}

#[test]
fn releasing_the_enabling_device_halts_the_jog_and_stops_the_arm() {
    let mut j = JogRig::at(GANTRY_HOME);
    j.run(JogMode::Free, push(Vector3::y(), 15.0), 300);
    let (o, d) = j.cycle_with(JogMode::Free, push(Vector3::y(), 15.0), |i| {
        i.enabling_held = false
    });
    assert_eq!(o.status, JogStatus::Halted(Reason::EnablingReleased));
    assert_eq!(o.twist, safety::Twist::zero());
    assert_eq!(d.outcome, Outcome::Stop(StopCategory::Cat2));
    assert_eq!(d.first, Some(Reason::EnablingReleased));
    // While stopped the jog commands nothing.
    let (o, d) = j.cycle(JogMode::Free, push(Vector3::y(), 15.0));
    assert_eq!(o.status, JogStatus::Halted(Reason::EnablingReleased));
    assert!(d.outcome.is_stop());
}

#[test]
fn losing_the_sensor_halts_the_jog_and_stops_the_arm() {
    let mut j = JogRig::at(GANTRY_HOME);
    j.run(JogMode::Free, push(Vector3::y(), 15.0), 300);
    let (o, d) = j.cycle_with(JogMode::Free, push(Vector3::y(), 15.0), |i| {
        i.wrench_age_cycles = 21
    });
    assert_eq!(o.status, JogStatus::Halted(Reason::WrenchStale));
    assert_eq!(
        (d.outcome, d.first),
        (Outcome::Stop(StopCategory::Cat2), Some(Reason::WrenchStale))
    );
    let mut j = JogRig::at(GANTRY_HOME);
    let (o, d) = j.cycle_with(JogMode::Free, Wrench::zero(), |i| {
        i.wrench_sensor.force_n.x = f64::NAN
    });
    assert_eq!(o.status, JogStatus::Halted(Reason::NonFiniteWrench));
    assert_eq!(d.outcome, Outcome::Stop(StopCategory::Cat1));
}

#[test]
fn a_force_spike_halts_the_jog_and_stops_the_arm() {
    let mut j = JogRig::at(GANTRY_HOME);
    j.run(JogMode::Free, push(Vector3::y(), 15.0), 300);
    let (o, d) = j.cycle(JogMode::Free, push(Vector3::y(), 85.0));
    assert_eq!(o.status, JogStatus::Halted(Reason::JogForceSpike));
    assert_eq!(
        (d.outcome, d.first),
        (
            Outcome::Stop(StopCategory::Cat2),
            Some(Reason::JogForceSpike)
        )
    );
    assert_eq!(
        d.drive,
        DriveState::Follow,
        "braking from hand-guiding speed"
    );
}
