//! Property: whatever the inputs — contexts, requests from still to jumps, faults of every kind,
//! contact forces, resets at random — what leaves the gate satisfies every limit, or is a stop
//! that behaves as its category says. The oracle is independent of the gate's code: it
//! recomputes the pose with the test kinematics, the geometry with its own formulas, and knows
//! which fault it injected.

// Test code: a failed unwrap is a failed test.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::needless_range_loop)]

mod common;

use common::*;
use nalgebra::{Isometry3, Point3, Vector2, Vector3};
use proptest::prelude::*;
use safety::{
    BoneVolume, CutConstraint, Decision, DriveState, GateConfig, GateInput, JOINTS, JogMode,
    Joints, KeepOut, MotionContext, Outcome, StopCategory, StopPhase, ToolKinematics, Wrench,
};

const HALF: f64 = 0.006;
const EPS: f64 = 1e-6;

#[derive(Debug, Clone)]
struct Segment {
    ctx: u8,
    dir: [f64; JOINTS],
    mag: f64,
    len: usize,
    fault: u8,
    fault_at: usize,
    contact: (f64, [f64; 3]),
    reset_after: bool,
}

fn segment() -> impl Strategy<Value = Segment> {
    (
        0u8..6,
        prop::array::uniform6(-1.0f64..1.0),
        prop_oneof![Just(0.0), 0.0f64..1.2, 1.0f64..8.0],
        1usize..150,
        0u8..30,
        0usize..150,
        (
            prop_oneof![5 => Just(0.0), 1 => 0.0f64..100.0],
            prop::array::uniform3(-1.0f64..1.0),
        ),
        any::<bool>(),
    )
        .prop_map(
            |(ctx, dir, mag, len, fault, fault_at, contact, reset_after)| Segment {
                ctx,
                dir,
                mag,
                len,
                fault,
                fault_at,
                contact,
                reset_after,
            },
        )
}

struct World {
    cfg: GateConfig,
    cut: CutConstraint,
    broken_cut: CutConstraint,
    bone: BoneVolume,
    home_burr: Vector3<f64>,
}

/// Keep-out ball centre relative to the home burr, and radius, m.
const ZONE: (Vector3<f64>, f64) = (Vector3::new(0.0, 0.012, 0.0), 0.004);
/// A block of bone: centre relative to the home burr, and half its edge, m.
const BLOCK: (Vector3<f64>, f64) = (Vector3::new(-0.012, 0.0, 0.0), 0.004);

/// Every limit within a few millimetres or milliradians of home, so that random motion
/// reaches each of them.
fn world() -> World {
    let mut cfg = GateConfig::default();
    let burr = SerialArm.robot_from_tool(&ARM_HOME).translation.vector;
    cfg.keep_out
        .push(KeepOut::Sphere {
            centre_m: burr + ZONE.0,
            radius_m: ZONE.1,
        })
        .unwrap();
    cfg.workspace = safety::Aabb::new(burr - Vector3::repeat(0.015), burr + Vector3::repeat(0.015));
    cfg.joints.min_rad[0] = -0.12;
    cfg.joints.max_rad[0] = 0.12;
    cfg.joints.margin_rad[0] = 0.09;
    cfg.joints.min_rad[5] = -0.4;
    cfg.joints.max_rad[5] = 0.4;
    cfg.joints.margin_rad[5] = 0.17;
    let pts = [
        Vector2::new(-HALF, -HALF),
        Vector2::new(HALF, -HALF),
        Vector2::new(HALF, HALF),
        Vector2::new(-HALF, HALF),
    ];
    let p0 = burr - Vector3::z() * (cfg.burr_radius_m + 0.001);
    let cut = CutConstraint::new(p0, Vector3::z(), Vector3::x(), &pts, 1).unwrap();
    let mut broken_cut = cut.clone();
    broken_cut.normal.x = f64::NAN;
    let corners = (0..8).map(|i| {
        let s = |bit: i32| if i & bit == 0 { -BLOCK.1 } else { BLOCK.1 };
        burr + BLOCK.0 + Vector3::new(s(1), s(2), s(4))
    });
    World {
        cfg,
        cut,
        broken_cut,
        bone: BoneVolume::bounding(corners, 0.0).unwrap(),
        home_burr: burr,
    }
}

/// The oracle's distance of a burr centre from the block of bone, m.
fn block_distance(w: &World, p: &Vector3<f64>) -> f64 {
    let d = (p - (w.home_burr + BLOCK.0)).abs() - Vector3::repeat(BLOCK.1);
    d.map(|v| v.max(0.0)).norm()
}

/// The oracle's own clearances of a burr at `p`: (workspace, keep-out, plane, boundary).
fn clearances(w: &World, p: &Vector3<f64>, with_cut: bool) -> [f64; 4] {
    let r = w.cfg.burr_radius_m;
    let b = &w.cfg.workspace;
    let ws = (0..3)
        .map(|i| (p[i] - b.min_m[i]).min(b.max_m[i] - p[i]))
        .fold(f64::INFINITY, f64::min);
    let ko = (p - (w.home_burr + ZONE.0)).norm() - ZONE.1 - r;
    if !with_cut {
        return [ws, ko, f64::INFINITY, f64::INFINITY];
    }
    let d = p - w.cut.plane_point_m;
    let plane = d.z - r;
    let (x, y) = (d.x.abs() - HALF, d.y.abs() - HALF);
    let sd = if x <= 0.0 && y <= 0.0 {
        -x.max(y)
    } else {
        -(x.max(0.0).hypot(y.max(0.0)))
    };
    [ws, ko, plane, sd - r]
}

fn ctx_of(w: &World, k: u8, broken: bool) -> MotionContext<'_> {
    let cut = if broken { &w.broken_cut } else { &w.cut };
    match k {
        0 => MotionContext::Idle,
        1 => MotionContext::Rapid,
        2 => MotionContext::Cutting(cut),
        3 => MotionContext::Jog(JogMode::Free),
        4 => MotionContext::Jog(JogMode::TranslationOnly),
        _ => MotionContext::Jog(JogMode::InPlane(cut)),
    }
}

/// Applies fault `f` to the input; returns true when it is one the gate must stop for in
/// this context.
fn inject(f: u8, i: &mut GateInput<'_>) -> bool {
    let motion = i.context.is_motion();
    let needs_reg = i.context.needs_registration();
    match f {
        0 => i.estop_pressed = true,
        1 => i.enabling_held = false,
        2 => i.q_request_rad[3] = f64::NAN,
        3 => i.q_measured_rad[1] = f64::INFINITY,
        4 => i.wrench_sensor.force_n.y = f64::NAN,
        5 => i.measured_age_cycles = 50,
        6 => i.wrench_age_cycles = 500,
        7 => i.overrun_streak = 12,
        8 => i.dt_s = 0.05,
        9 => i.registration.present = false,
        10 => i.registration.robot_from_ct = scaled_matrix(),
        11 => i.registration.rms_m = 0.01,
        12 => i.q_measured_rad[0] += 0.05,
        13 => i.registration.id = 2,
        14 => i.dt_s = f64::NAN,
        15 => i.q_request_rad[2] += 1.0,
        16 => i.qd_request_rad_s[5] = f64::NEG_INFINITY,
        18 => i.qd_measured_rad_s[1] = -10.0,
        19 => i.context = MotionContext::CuttingUnconstrained,
        _ => return false,
    }
    match f {
        1 | 6 => motion,
        9..=11 => needs_reg,
        13 => i.context.constraint().is_some(),
        15 => motion,
        _ => true,
    }
}

#[derive(Debug, Clone, Copy)]
struct Prev {
    q: Joints,
    v: Joints,
    stopped: bool,
    dt: f64,
}

#[allow(clippy::too_many_arguments)]
fn check_output(
    w: &World,
    i: &GateInput<'_>,
    d: &Decision,
    q: &Joints,
    qd: &Joints,
    drive: DriveState,
    prev: &Prev,
    contact: &Wrench,
    must_stop: bool,
) -> Result<(), TestCaseError> {
    let lim = &w.cfg.joints;
    prop_assert!(q.iter().chain(qd.iter()).all(|v| v.is_finite()));
    prop_assert_eq!(*q, d.q_rad);
    prop_assert_eq!(drive, d.drive);
    let dt_ok =
        i.dt_s.is_finite() && i.dt_s >= w.cfg.timing.min_dt_s && i.dt_s <= w.cfg.timing.max_dt_s;
    let dt = if dt_ok { i.dt_s } else { prev.dt };
    if must_stop {
        prop_assert!(d.outcome.is_stop(), "injected fault not stopped: {:?}", d);
    }
    if i.estop_pressed {
        prop_assert_eq!(d.outcome, Outcome::Stop(StopCategory::Cat0));
    }
    if prev.stopped {
        prop_assert!(d.outcome.is_stop(), "a stop latches until reset: {:?}", d);
    }
    // The spindle runs only where the gate released cutting.
    if d.spindle_on {
        prop_assert!(
            matches!(d.outcome, Outcome::Pass | Outcome::Scale),
            "{:?}",
            d
        );
        prop_assert!(
            i.context.allows_cutting(),
            "spindle on in {}",
            i.context.code()
        );
    }
    if drive != DriveState::PowerOff {
        for j in 0..JOINTS {
            prop_assert!(q[j] >= lim.min_rad[j] - EPS && q[j] <= lim.max_rad[j] + EPS);
            prop_assert!(qd[j].abs() <= lim.max_velocity_rad_s[j] * (1.0 + EPS));
            // From a power-off command too: it sits where the arm is, and motion resumes from
            // rest there.
            let v = (q[j] - prev.q[j]) / dt;
            prop_assert!(
                v.abs() <= lim.max_velocity_rad_s[j] * (1.0 + EPS),
                "v {} j {}",
                v,
                j
            );
            // The acceleration between two chords acts over the time between their
            // midpoints (steps of unequal length after a skipped deadline).
            let a = (v - prev.v[j]).abs() / (0.5 * (dt + prev.dt));
            prop_assert!(
                a <= lim.max_acceleration_rad_s2[j] * (1.0 + EPS),
                "a {} j {}: {:?}",
                a,
                j,
                d
            );
        }
    }
    match d.outcome {
        Outcome::Pass | Outcome::Scale => {
            prop_assert!(!must_stop);
            prop_assert_eq!(drive, DriveState::Follow);
            prop_assert!(i.context.is_motion() && i.enabling_held && !i.estop_pressed);
            prop_assert!(i.measured_age_cycles <= 3 && i.wrench_age_cycles <= 20);
            let jog = i.context.is_jog();
            for j in 0..JOINTS {
                let (lo, hi) = (
                    lim.min_rad[j] + lim.margin_rad[j],
                    lim.max_rad[j] - lim.margin_rad[j],
                );
                let ok = (q[j] >= lo && q[j] <= hi)
                    || (jog && q[j] >= lo.min(prev.q[j]) && q[j] <= hi.max(prev.q[j]));
                prop_assert!(ok, "joint {} at {}", j, q[j]);
            }
            let pose = SerialArm.robot_from_tool(q);
            let before = SerialArm.robot_from_tool(&prev.q);
            let wrist = |p: &Isometry3<f64>| {
                p * Point3::from(w.cfg.tool.tool_from_sensor.translation.vector)
            };
            let limit = match i.context {
                MotionContext::Rapid => w.cfg.tcp_speed.rapid_m_s,
                MotionContext::Cutting(_) => w.cfg.tcp_speed.cutting_m_s,
                _ => w.cfg.tcp_speed.jog_m_s,
            };
            let v_tcp = (pose.translation.vector - before.translation.vector).norm() / dt;
            let v_wrist = (wrist(&pose) - wrist(&before)).norm() / dt;
            prop_assert!(v_tcp <= limit * (1.0 + EPS) && v_wrist <= limit * (1.0 + EPS));
            let with_cut = i.context.constraint().is_some();
            let now = clearances(w, &pose.translation.vector, with_cut);
            let was = clearances(w, &before.translation.vector, with_cut);
            let tol = w.cfg.cut_tolerance_m;
            for (k, min) in [0.0, 0.0, -tol, -tol].into_iter().enumerate() {
                // Inside, or no further out than the last released burr (in every context:
                // a burr a slipping bone or a jog left beyond a limit may come back in).
                prop_assert!(
                    now[k] >= min - 1e-12 || now[k] >= was[k] - 1e-12,
                    "limit {}: {:?}",
                    k,
                    now
                );
            }
            // It spins only on the planned side of the plane and inside the prism, whatever
            // let it move (coming back in is allowed, cutting on the way is not).
            if d.spindle_on {
                prop_assert!(
                    with_cut && now[2] >= -tol - 1e-12 && now[3] >= -tol - 1e-12,
                    "spinning at plane {} m, prism {} m",
                    now[2],
                    now[3]
                );
            }
            // Outside jog (which may draw the burr in), never into the bone — or, where the
            // burr is in already (a jog left it there), no deeper.
            if !jog {
                let r = w.cfg.burr_radius_m;
                let b = block_distance(w, &pose.translation.vector);
                let b_was = block_distance(w, &before.translation.vector);
                prop_assert!(
                    b >= r - 1e-12 || b >= b_was - 1e-12,
                    "burr {} m into the block",
                    r - b
                );
            }
            let f = contact.force_n.norm();
            let fmax = match i.context {
                MotionContext::Rapid => w.cfg.force.rapid_force_n,
                MotionContext::Cutting(_) => w.cfg.force.cutting_stop_n,
                _ => w.cfg.force.jog_force_n,
            };
            prop_assert!(f <= fmax + 1e-6, "force {} N released", f);
            prop_assert!((0.0..=1.0).contains(&d.scale));
            prop_assert_eq!(d.outcome == Outcome::Pass, d.scale == 1.0);
        }
        Outcome::Hold => {
            prop_assert!(!i.context.is_motion());
            prop_assert!(drive == DriveState::Hold || drive == DriveState::Follow);
            if drive == DriveState::Hold {
                prop_assert!(qd.iter().all(|v| *v == 0.0));
            }
        }
        Outcome::Stop(cat) => {
            prop_assert!(d.first.is_some() && d.latched.contains(d.first.unwrap()));
            prop_assert_eq!(d.scale, 0.0);
            if cat == StopCategory::Cat0 {
                prop_assert_eq!(drive, DriveState::PowerOff);
            }
            match d.stop_phase {
                Some(StopPhase::Braking) => {
                    prop_assert_eq!(drive, DriveState::Follow);
                    for j in 0..JOINTS {
                        prop_assert!(
                            qd[j] * prev.v[j] >= 0.0 && qd[j].abs() <= prev.v[j].abs() + 1e-12
                        );
                    }
                }
                Some(StopPhase::AtRest) => {
                    let want = if cat == StopCategory::Cat2 {
                        DriveState::Hold
                    } else {
                        DriveState::PowerOff
                    };
                    prop_assert_eq!(drive, want);
                    prop_assert!(qd.iter().all(|v| *v == 0.0));
                }
                None => prop_assert!(false, "a stop has a phase"),
            }
        }
    }
    Ok(())
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 256, ..ProptestConfig::default() })]

    #[test]
    fn what_leaves_the_gate_satisfies_every_limit_or_is_a_stop(segs in prop::collection::vec(segment(), 1..14)) {
        let w = world();
        let mut rig = Rig::ready(w.cfg.clone(), SerialArm, ARM_HOME);
        let mut prev = Prev { q: ARM_HOME, v: [0.0; JOINTS], stopped: false, dt: 0.001 };
        for s in &segs {
            let dir = Vector3::from(s.contact.1);
            let contact = if dir.norm() > 1e-3 { push(dir, s.contact.0) } else { Wrench::zero() };
            rig.contact_robot = contact;
            for k in 0..s.len {
                let fault = if k == s.fault_at { s.fault } else { 255 };
                let ctx = ctx_of(&w, s.ctx, fault == 17);
                let lim = &w.cfg.joints;
                // Now and then a step covers a skipped deadline, as after a late wake-up.
                rig.dt_s = if k % 7 == 5 { 0.002 } else { 0.001 };
                let dq: Joints = core::array::from_fn(|j| s.dir[j] * s.mag * lim.max_velocity_rad_s[j] * rig.dt_s);
                let q = rig.offset(dq);
                let mut input = rig.input(ctx, q);
                input.bone_volumes[0] = Some(&w.bone);
                let must_stop = inject(fault, &mut input) || (fault == 17 && input.context.constraint().is_some());
                let out = rig.step(&input);
                let c = out.command;
                check_output(&w, &input, &out.decision, c.q_rad(), c.qd_rad_s(), c.drive(), &prev, &contact, must_stop)?;
                prop_assert_eq!(c.cycle(), input.cycle);
                let dt_ok = input.dt_s.is_finite() && input.dt_s >= w.cfg.timing.min_dt_s && input.dt_s <= w.cfg.timing.max_dt_s;
                let dt = if dt_ok { input.dt_s } else { prev.dt };
                let moved: Joints = core::array::from_fn(|j| (c.q_rad()[j] - prev.q[j]) / dt);
                prev = Prev {
                    q: *c.q_rad(),
                    v: if c.drive() == DriveState::PowerOff { [0.0; JOINTS] } else { moved },
                    stopped: out.decision.outcome.is_stop(),
                    dt: if dt_ok { input.dt_s } else { prev.dt },
                };
            }
            if s.reset_after && rig.gate.reset().is_ok() {
                // A reset clears a stop only at rest; without a stop it changes nothing.
                if prev.stopped {
                    prop_assert!(prev.v.iter().all(|v| *v == 0.0));
                }
                prev.stopped = false;
            }
        }
    }
}

/// Any `f64` at all: ordinary values, huge ones, NaN and both infinities.
fn wild() -> impl Strategy<Value = f64> {
    prop_oneof![
        6 => -2.0f64..2.0,
        1 => Just(f64::NAN),
        1 => Just(f64::INFINITY),
        1 => Just(f64::NEG_INFINITY),
        1 => prop_oneof![Just(1e300), Just(-1e300), Just(f64::MIN_POSITIVE), Just(0.0)],
        1 => any::<f64>(),
    ]
}

#[derive(Debug, Clone)]
struct Wild {
    nums: Vec<f64>,
    flags: [bool; 4],
    ages: [u32; 4],
    ctx: u8,
    cycle_skip: u64,
    polygon: usize,
}

fn wild_input() -> impl Strategy<Value = Wild> {
    (
        prop::collection::vec(wild(), 64),
        prop::array::uniform4(any::<bool>()),
        prop::array::uniform4(prop_oneof![0u32..5, any::<u32>()]),
        0u8..6,
        prop_oneof![Just(1u64), any::<u64>()],
        0usize..6,
    )
        .prop_map(|(nums, flags, ages, ctx, cycle_skip, polygon)| Wild {
            nums,
            flags,
            ages,
            ctx,
            cycle_skip,
            polygon,
        })
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 128, ..ProptestConfig::default() })]

    /// Nothing the loop can put in the input makes the gate panic or release a non-finite
    /// command, and a non-finite number in a field the gate uses is a stop.
    #[test]
    fn arbitrary_numbers_never_panic_and_never_leak(steps in prop::collection::vec(wild_input(), 1..40)) {
        let mut rig = Rig::ready(GateConfig::default(), SerialArm, ARM_HOME);
        let mut cycle = rig.cycle;
        for s in &steps {
            let n = &s.nums;
            let mut cut = test_cut(1);
            cut.plane_point_m = Vector3::new(n[40], n[41], n[42]);
            cut.normal = Vector3::new(n[43], n[44], n[45]);
            cut.boundary_m.truncate(s.polygon.min(4));
            let ctx = match s.ctx {
                0 => MotionContext::Idle,
                1 => MotionContext::Rapid,
                2 => MotionContext::Cutting(&cut),
                3 => MotionContext::Jog(JogMode::Free),
                4 => MotionContext::Jog(JogMode::TranslationOnly),
                _ => MotionContext::Jog(JogMode::InPlane(&cut)),
            };
            let q_req = rig.offset(core::array::from_fn(|j| n[j] * 1e-3));
            let mut i = rig.input(ctx, q_req);
            cycle = cycle.wrapping_add(s.cycle_skip);
            i.cycle = cycle;
            i.dt_s = if s.flags[3] { n[6] } else { 0.001 };
            i.qd_request_rad_s = core::array::from_fn(|j| n[7 + j]);
            i.q_measured_rad = core::array::from_fn(|j| if s.flags[0] { n[13 + j] } else { i.q_measured_rad[j] });
            i.wrench_sensor.force_n = Vector3::new(n[19], n[20], n[21]) * 10.0;
            i.wrench_sensor.torque_nm = Vector3::new(n[22], n[23], n[24]);
            i.registration.present = s.flags[1];
            i.registration.rms_m = n[25];
            i.registration.predicted_tre_m = n[26];
            i.registration.weakest_constraint = n[27];
            i.registration.robot_from_ct[(0, 3)] = n[28];
            i.measured_age_cycles = s.ages[0];
            i.wrench_age_cycles = s.ages[1];
            i.registration.age_cycles = s.ages[2];
            i.overrun_streak = s.ages[3];
            i.enabling_held = s.flags[2];
            let uses_nan = !i.dt_s.is_finite()
                || i.q_request_rad.iter().chain(&i.qd_request_rad_s).chain(&i.q_measured_rad).any(|v| !v.is_finite())
                || !i.wrench_sensor.is_finite()
                || (i.registration.present && !i.registration.is_finite())
                || i.context.constraint().is_some_and(|c| !c.is_finite());
            let out = rig.step(&i);
            let c = &out.command;
            prop_assert!(c.q_rad().iter().chain(c.qd_rad_s()).all(|v| v.is_finite()));
            let d = &out.decision;
            prop_assert!(d.scale.is_finite() && d.tcp_speed_m_s.is_finite());
            if uses_nan {
                prop_assert!(d.outcome.is_stop(), "{:?}", d);
            }
            if s.flags[0] && s.flags[1] {
                let _ = rig.gate.reset();
            }
        }
    }
}
