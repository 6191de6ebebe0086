//! `tka-controller kin fk|ik`, the public JSON-lines contract, against the toolbox oracle.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use std::io::Write;
use std::process::{Command, Stdio};

use serde_json::Value;

fn run(args: &[&str], input: &str) -> (Vec<Value>, i32) {
    let mut child = Command::new(env!("CARGO_BIN_EXE_tka-controller"))
        .args(args)
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .spawn()
        .unwrap();
    child
        .stdin
        .take()
        .unwrap()
        .write_all(input.as_bytes())
        .unwrap();
    let out = child.wait_with_output().unwrap();
    let lines = String::from_utf8(out.stdout)
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    (lines, out.status.code().unwrap_or(-1))
}

fn oracle() -> Value {
    serde_json::from_str(
        &std::fs::read_to_string(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../kinematics/tests/data/puma560.json"
        ))
        .unwrap(),
    )
    .unwrap()
}

fn close(a: &Value, b: &Value) -> bool {
    match (a, b) {
        (Value::Array(x), Value::Array(y)) => {
            x.len() == y.len() && x.iter().zip(y).all(|(p, q)| close(p, q))
        }
        (Value::Number(x), Value::Number(y)) => {
            (x.as_f64().unwrap() - y.as_f64().unwrap()).abs() < 1e-9
        }
        _ => false,
    }
}

#[test]
fn fk_lines_match_the_oracle() {
    let o = oracle();
    let cases = o["cases"].as_array().unwrap();
    let input: String = cases
        .iter()
        .map(|c| format!("{{\"q\":{}}}\n", c["q"]))
        .collect();
    let (lines, code) = run(&["kin", "fk"], &input);
    assert_eq!(code, 0);
    assert_eq!(lines.len(), cases.len());
    for (l, c) in lines.iter().zip(cases) {
        assert!(close(&l["T"], &c["fkine"]), "{l}");
        assert!(close(&l["J"], &c["jacob0"]), "{l}");
    }
}

#[test]
fn ik_lines_answer_one_all_or_error() {
    let o = oracle();
    let c = &o["cases"][6];
    let input = format!(
        "{{\"T\":{t},\"config\":\"rdf\"}}\n{{\"T\":{t}}}\n{{\"T\":[[1,0,0,3],[0,1,0,0],[0,0,1,0],[0,0,0,1]]}}\n{{\"T\":{t},\"config\":\"xyz\"}}\nnot json\n",
        t = c["fkine"]
    );
    let (lines, code) = run(&["kin", "ik"], &input);
    assert_eq!(lines.len(), 5);
    let angles = |v: &Value| {
        v.as_array()
            .unwrap()
            .iter()
            .map(|x| x.as_f64().unwrap())
            .collect::<Vec<_>>()
    };
    let same = |a: &[f64], b: &[f64]| {
        a.iter().zip(b).all(|(x, y)| {
            ((x - y).rem_euclid(std::f64::consts::TAU) + 1e-9) % std::f64::consts::TAU < 2e-9
        })
    };
    assert!(
        same(&angles(&lines[0]["q"]), &angles(&c["ikine_a"]["rdf"])),
        "{}",
        lines[0]
    );
    let sols = lines[1]["solutions"].as_object().unwrap();
    assert_eq!(sols.len(), 8);
    for (k, v) in sols {
        assert!(same(&angles(v), &angles(&c["ikine_a"][k])), "{k}");
    }
    assert!(lines[2]["error"].as_str().unwrap().contains("reach"));
    assert!(lines[3]["error"].as_str().unwrap().contains("config"));
    assert!(lines[4]["error"].as_str().unwrap().starts_with("line 5"));
    assert_eq!(code, 1, "a malformed line makes the exit status 1");
}
