//! `tka-controller kin fk|ik`: the arm model over JSON lines (a public contract).
//!
//! - `kin fk` reads `{"q":[6 radians]}` per line and writes `{"T":[[4×4 row-major, m]],
//!   "J":[[6×6]]}` (the geometric Jacobian in the base frame, rows vx vy vz ωx ωy ωz).
//! - `kin ik` reads `{"T":[[…]], "config":"lun"}` (`config` optional) and writes `{"q":[…]}`,
//!   or without `config` `{"solutions":{"lun":[…],…}}` (the configurations that have one), or
//!   `{"error":"…"}` when the pose is out of reach. Angles are the analytic solutions as the
//!   Robotics Toolbox returns them (limits not applied) unless `--limits` is given.
//!
//! The default arm is the toolbox's Puma 560 with identity base and tool. A malformed line
//! gets an `{"error":…}` line too, and the exit status is 1 at the end.

use controller::kinematics::WrapIntoLimits;
use std::io::{BufRead, Write};
use std::process::ExitCode;

use clap::{Args, Subcommand};
use controller::kinematics::{Config, Puma560};
use nalgebra::{Isometry3, Matrix4};
use serde::Deserialize;
use serde_json::{Value, json};

#[derive(Debug, Subcommand)]
pub enum KinCommand {
    /// Forward kinematics and Jacobian: `{"q":[…]}` → `{"T":…, "J":…}`.
    Fk(ArmArgs),
    /// Inverse kinematics: `{"T":…, "config":"lun"}` → `{"q":…}` or `{"solutions":…}`.
    Ik(IkArgs),
}

#[derive(Debug, Args)]
pub struct ArmArgs {
    /// Tool centre point on the flange, mm (default: none, the flange itself).
    #[arg(long, num_args = 3, value_names = ["X", "Y", "Z"], allow_negative_numbers = true)]
    tcp_offset_mm: Option<Vec<f64>>,
}

#[derive(Debug, Args)]
pub struct IkArgs {
    #[command(flatten)]
    arm: ArmArgs,
    /// Only solutions inside the joint limits, each angle brought into its range.
    #[arg(long)]
    limits: bool,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct FkIn {
    q: [f64; 6],
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct IkIn {
    #[serde(rename = "T")]
    t: [[f64; 4]; 4],
    config: Option<String>,
}

fn arm(a: &ArmArgs) -> Puma560 {
    let arm = Puma560::corke();
    match a.tcp_offset_mm.as_deref() {
        Some([x, y, z]) => arm.with_tool(Isometry3::translation(x / 1e3, y / 1e3, z / 1e3)),
        _ => arm,
    }
}

pub fn run(cmd: KinCommand) -> ExitCode {
    let stdin = std::io::stdin();
    let stdout = std::io::stdout();
    let mut out = std::io::BufWriter::new(stdout.lock());
    let mut bad = false;
    for (n, line) in stdin.lock().lines().enumerate() {
        let line = match line {
            Ok(l) => l,
            Err(e) => {
                eprintln!("tka-controller kin: stdin: {e}");
                return ExitCode::from(2);
            }
        };
        if line.trim().is_empty() {
            continue;
        }
        let reply = match &cmd {
            KinCommand::Fk(a) => fk_line(&arm(a), &line),
            KinCommand::Ik(a) => ik_line(&arm(&a.arm), a.limits, &line),
        };
        let reply = reply.unwrap_or_else(|e| {
            bad = true;
            json!({ "error": format!("line {}: {e}", n + 1) })
        });
        if writeln!(out, "{reply}").and_then(|_| out.flush()).is_err() {
            return ExitCode::from(2);
        }
    }
    if bad {
        ExitCode::from(1)
    } else {
        ExitCode::SUCCESS
    }
}

fn rows<const R: usize, const C: usize>(m: &nalgebra::SMatrix<f64, R, C>) -> Vec<Vec<f64>> {
    (0..R)
        .map(|i| (0..C).map(|j| m[(i, j)]).collect())
        .collect()
}

/// An `Err` is a malformed line; an unreachable pose is an `Ok` `{"error":…}` answer.
fn fk_line(arm: &Puma560, line: &str) -> Result<Value, String> {
    let inp: FkIn = serde_json::from_str(line).map_err(|e| e.to_string())?;
    if !inp.q.iter().all(|v| v.is_finite()) {
        return Err("q: non-finite joint angle".into());
    }
    Ok(json!({ "T": rows(&arm.fk_matrix(&inp.q)), "J": rows(&arm.jacobian(&inp.q)) }))
}

fn ik_line(arm: &Puma560, limits: bool, line: &str) -> Result<Value, String> {
    let inp: IkIn = serde_json::from_str(line).map_err(|e| e.to_string())?;
    let m = Matrix4::from_fn(|i, j| inp.t[i][j]);
    check_rigid(&m)?;
    let config = match inp.config.as_deref() {
        Some(s) => Some(Config::from_label(s).ok_or_else(|| {
            format!("config: \"{s}\" is not one of lun luf ldn ldf run ruf rdn rdf")
        })?),
        None => None,
    };
    let sols = arm.ik_all_matrix(&m);
    let keep = |q: [f64; 6]| {
        if limits {
            arm.limits().wrap_near(&q, &[0.0; 6], 0.0)
        } else {
            Some(q)
        }
    };
    Ok(match config {
        Some(c) => match sols.get(c) {
            None => json!({ "error": format!("pose out of reach in configuration {c}") }),
            Some(q) => match keep(q) {
                Some(q) => json!({ "q": q }),
                None => {
                    json!({ "error": format!("configuration {c} is outside the joint limits") })
                }
            },
        },
        None => {
            let map: serde_json::Map<String, Value> = sols
                .iter()
                .filter_map(|(c, q)| keep(q).map(|q| (c.label().to_string(), json!(q))))
                .collect();
            if map.is_empty() {
                let why = if sols.count() == 0 {
                    "pose out of reach"
                } else {
                    "no solution inside the joint limits"
                };
                json!({ "error": why })
            } else {
                json!({ "solutions": map })
            }
        }
    })
}

fn check_rigid(m: &Matrix4<f64>) -> Result<(), String> {
    if m.iter().any(|v| !v.is_finite()) {
        return Err("T: non-finite entry".into());
    }
    let r = m.fixed_view::<3, 3>(0, 0);
    let e = (r.transpose() * r - nalgebra::Matrix3::identity())
        .abs()
        .max();
    if e > 1e-6 || r.determinant() < 0.0 {
        return Err(format!(
            "T: rotation block is not a rotation (|RᵀR − I| = {e:.1e})"
        ));
    }
    let last = m.row(3);
    if (last - nalgebra::RowVector4::new(0.0, 0.0, 0.0, 1.0))
        .abs()
        .max()
        > 1e-9
    {
        return Err("T: last row must be [0, 0, 0, 1]".into());
    }
    Ok(())
}
