//! The Puma 560 model against the Robotics Toolbox: forward kinematics, the base-frame
//! Jacobian, manipulability and all eight analytic IK solutions of every case in
//! `data/puma560.json`, to 1e-9 (metres, radians); then property tests of FK∘IK = id and of
//! IK returning every solution inside the limits.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use std::f64::consts::TAU;

use kinematics::{Config, IkOptions, Puma560, WrapIntoLimits};
use nalgebra::{Isometry3, Matrix3, Matrix4, Rotation3, Translation3, UnitQuaternion, Vector3};
use proptest::prelude::*;
use serde::Deserialize;

const TOL: f64 = 1e-9;

#[derive(Deserialize)]
struct Oracle {
    model: Model,
    cases: Vec<Case>,
}

#[derive(Deserialize)]
struct Model {
    links: Vec<Link>,
    named: std::collections::BTreeMap<String, [f64; 6]>,
}

#[derive(Deserialize)]
struct Link {
    a: f64,
    alpha: f64,
    d: f64,
    offset: f64,
    qlim: [f64; 2],
}

#[derive(Deserialize)]
struct Case {
    q: [f64; 6],
    fkine: [[f64; 4]; 4],
    jacob0: [[f64; 6]; 6],
    manipulability: f64,
    ikine_a: std::collections::BTreeMap<String, Option<[f64; 6]>>,
}

fn oracle() -> Oracle {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/data/puma560.json");
    serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap()
}

fn pose(m: &[[f64; 4]; 4]) -> Isometry3<f64> {
    let r = Matrix3::from_fn(|i, j| m[i][j]);
    let rot = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(r));
    Isometry3::from_parts(Translation3::new(m[0][3], m[1][3], m[2][3]), rot)
}

fn angle_diff(a: f64, b: f64) -> f64 {
    let d = (a - b).rem_euclid(TAU);
    d.min(TAU - d)
}

#[test]
fn model_matches_the_toolbox() {
    let o = oracle();
    let arm = Puma560::corke();
    for (i, l) in o.model.links.iter().enumerate() {
        let k = arm.links()[i];
        assert!(k.a_m == l.a && k.d_m == l.d, "link {i}");
        assert!((k.alpha_rad - l.alpha).abs() < 1e-12 && (k.offset_rad - l.offset).abs() < 1e-12);
        assert!(
            (arm.limits().min_rad[i] - l.qlim[0]).abs() < 1e-12,
            "qlim {i}"
        );
        assert!(
            (arm.limits().max_rad[i] - l.qlim[1]).abs() < 1e-12,
            "qlim {i}"
        );
    }
    // The named poses are the first four cases.
    for (k, name) in ["qz", "qr", "qs", "qn"].iter().enumerate() {
        assert_eq!(o.model.named[*name], o.cases[k].q);
    }
}

#[test]
fn fk_jacobian_manipulability_match_every_case() {
    let arm = Puma560::corke();
    for (n, c) in oracle().cases.iter().enumerate() {
        let t = arm.fk_matrix(&c.q);
        let j = arm.jacobian(&c.q);
        for r in 0..4 {
            for k in 0..4 {
                assert!(
                    (t[(r, k)] - c.fkine[r][k]).abs() < TOL,
                    "case {n} T[{r}][{k}]"
                );
            }
        }
        for r in 0..6 {
            for k in 0..6 {
                assert!(
                    (j[(r, k)] - c.jacob0[r][k]).abs() < TOL,
                    "case {n} J[{r}][{k}]"
                );
            }
        }
        assert!(
            (arm.manipulability(&c.q) - c.manipulability).abs() < TOL,
            "case {n} m"
        );
        // The isometry path (quaternion inside) agrees too.
        let e = arm.fk(&c.q).to_homogeneous() - t;
        assert!(e.abs().max() < 1e-12, "case {n}");
    }
}

#[test]
fn all_eight_ik_solutions_match_every_case() {
    let arm = Puma560::corke();
    let mut compared = 0;
    for (n, c) in oracle().cases.iter().enumerate() {
        let m = Matrix4::from_fn(|i, j| c.fkine[i][j]);
        let sols = arm.ik_all_matrix(&m);
        // The isometry path agrees with the matrix path away from exact wrist singularities
        // (there the toolbox's choice of joint 4 hangs on rounding at 1e-15).
        let via_iso = arm.ik_all(&pose(&c.fkine));
        for (label, want) in &c.ikine_a {
            let config = Config::from_label(label).unwrap();
            match (want, sols.get(config)) {
                (None, None) => {}
                (Some(w), Some(got)) => {
                    for k in 0..6 {
                        let d = angle_diff(got[k], w[k]);
                        assert!(
                            d < TOL,
                            "case {n} {label} q{}: {} vs {} ({d:e})",
                            k + 1,
                            got[k],
                            w[k]
                        );
                    }
                    compared += 1;
                    if arm.singularity(&got).wrist.abs() > 1e-6 {
                        let g2 = via_iso.get(config).unwrap();
                        for k in 0..6 {
                            assert!(
                                angle_diff(g2[k], got[k]) < TOL,
                                "case {n} {label} (isometry)"
                            );
                        }
                    }
                }
                (w, g) => panic!("case {n} {label}: toolbox {w:?}, ours {g:?}"),
            }
        }
    }
    assert_eq!(compared, 20 * 8);
}

/// Joint values inside the limits, 5° inside, and away from the three singularities (where
/// the wrist angles are not unique).
fn q_inside() -> impl Strategy<Value = [f64; 6]> {
    let l = Puma560::corke().limits().to_owned();
    let m = 5f64.to_radians();
    let r = |j: usize| (l.min_rad[j] + m)..(l.max_rad[j] - m);
    (r(0), r(1), r(2), r(3), r(4), r(5))
        .prop_map(|(a, b, c, d, e, f)| [a, b, c, d, e, f])
        .prop_filter("away from singularities", |q| {
            let s = Puma560::corke().singularity(q);
            s.wrist.abs() > 0.02 && s.elbow.abs() > 0.02 && s.shoulder_m.abs() > 0.02
        })
}

fn tool() -> impl Strategy<Value = Isometry3<f64>> {
    (
        -0.05..0.05f64,
        -0.05..0.05f64,
        0.0..0.25f64,
        -0.5..0.5f64,
        -0.5..0.5f64,
        -0.5..0.5f64,
    )
        .prop_map(|(x, y, z, a, b, c)| Isometry3::new(Vector3::new(x, y, z), Vector3::new(a, b, c)))
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(256))]

    /// FK(IK(T)) = T for every configuration IK returns, with a base and a tool.
    #[test]
    fn fk_of_ik_is_identity(q in q_inside(), tool in tool(), base in tool()) {
        let arm = Puma560::corke().with_tool(tool).with_base(base);
        let t = arm.fk(&q);
        let sols = arm.ik_all(&t);
        prop_assert!(sols.count() >= 1);
        for (c, qs) in sols.iter() {
            let e = arm.fk(&qs).inverse() * t;
            prop_assert!(e.translation.vector.norm() < 1e-9, "{c}: {}", e.translation.vector.norm());
            prop_assert!(e.rotation.angle() < 1e-9, "{c}");
        }
    }

    /// The configuration that made a pose is among IK's solutions, and the nearest solution
    /// to it inside the limits is itself.
    #[test]
    fn every_solution_inside_the_limits_is_returned(q in q_inside(), tool in tool()) {
        let arm = Puma560::corke().with_tool(tool);
        let t = arm.fk(&q);
        let sols = arm.ik_all(&t);
        let found = sols.iter().any(|(_, s)| (0..6).all(|k| angle_diff(s[k], q[k]) < 1e-9));
        prop_assert!(found, "{q:?} not among {sols:?}");
        let r = arm.ik_nearest(&t, &q, &IkOptions { dls_zone: zero_zone(), ..IkOptions::default() }).unwrap();
        for (k, (got, want)) in r.q_rad.iter().zip(q.iter()).enumerate() {
            prop_assert!((got - want).abs() < 1e-9, "joint {k}: {got} vs {want}");
        }
        // Every solution the limits allow is reported by wrapping, and is a real solution.
        for (_, s) in sols.iter() {
            if let Some(w) = arm.limits().wrap_near(&s, &q, 0.0) {
                prop_assert!(arm.limits().contains(&w, 0.0));
                let e = arm.fk(&w).inverse() * t;
                prop_assert!(e.translation.vector.norm() < 1e-9);
            }
        }
    }
}

fn zero_zone() -> kinematics::SingularityThresholds {
    kinematics::SingularityThresholds {
        wrist: 1e-9,
        elbow: 1e-9,
        shoulder_m: 1e-9,
    }
}
