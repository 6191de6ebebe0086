//! The `tka-register` command line: its contracts (result fields, ITK file, evaluate) and a clear
//! one-line error with exit code 2 on every kind of bad input.

// Tests may unwrap: a failed unwrap is a failed test.
#![allow(clippy::unwrap_used, clippy::expect_used)]

mod common;

use common::{bin, scratch, synthetic, text};
use std::path::Path;

fn register(dir: &Path, extra: &[&str]) -> std::process::Output {
    bin()
        .arg("register")
        .arg("--model")
        .arg(dir.join("femur.ply"))
        .arg("--data")
        .arg(dir.join("femur-data.csv"))
        .args(extra)
        .output()
        .unwrap()
}

fn landmarks(dir: &Path) -> Vec<String> {
    vec![
        "--model-landmarks".into(),
        dir.join("femur-model-landmarks.csv").display().to_string(),
        "--data-landmarks".into(),
        dir.join("femur-data-landmarks.csv").display().to_string(),
    ]
}

fn json(path: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap()
}

#[test]
fn register_writes_the_contract_and_evaluate_reads_it() {
    let dir = scratch("contract");
    synthetic(&dir, "femur");
    let out_json = dir.join("result.json");
    let tfm = dir.join("out.tfm");
    let mut args = landmarks(&dir);
    args.extend([
        "--out".into(),
        out_json.display().to_string(),
        "--itk".into(),
        tfm.display().to_string(),
        "--check-points".into(),
        dir.join("femur-data-fiducials.csv").display().to_string(),
        "--targets".into(),
        dir.join("femur-targets.csv").display().to_string(),
        "--seed".into(),
        "4".into(),
    ]);
    let args: Vec<&str> = args.iter().map(String::as_str).collect();
    let out = register(&dir, &args);
    let (stdout, stderr) = text(&out);
    assert!(out.status.success(), "{stderr}");
    assert!(stdout.contains("registered: RMS"), "{stdout}");
    let r = json(&out_json);
    for field in [
        "model_from_data",
        "data_from_model",
        "rms_mm",
        "rms_initial_mm",
        "iterations",
        "restarts",
        "outliers",
        "inliers",
        "timing_ms",
        "diagnostics",
        "landmarks",
        "check_points",
    ] {
        assert!(r.get(field).is_some(), "no \"{field}\" in the result");
    }
    assert!(r["timing_ms"]["total"].as_f64().unwrap() > 0.0);
    assert_eq!(r["model_from_data"].as_array().unwrap().len(), 4);
    assert_eq!(r["landmarks"]["residuals_mm"].as_array().unwrap().len(), 4);
    assert!(r["diagnostics"]["weakest_constraint"].as_f64().unwrap() > 0.0);
    assert_eq!(
        r["diagnostics"]["predicted_tre_mm"]["at_targets"]
            .as_array()
            .unwrap()
            .len(),
        5
    );
    assert_eq!(r["check_points"].as_array().unwrap().len(), 5);
    assert!(r["rms_mm"].as_f64().unwrap() < r["rms_initial_mm"].as_f64().unwrap());
    let tfm_text = std::fs::read_to_string(&tfm).unwrap();
    assert!(tfm_text.starts_with("#Insight Transform File V1.0"));
    assert!(tfm_text.contains("AffineTransform_double_3_3"));

    // The same inputs and seed: the same result.
    let again = dir.join("again.json");
    let mut args2: Vec<String> = args.iter().map(|s| s.to_string()).collect();
    let pos = args2.iter().position(|a| a == "--out").unwrap();
    args2[pos + 1] = again.display().to_string();
    let args2: Vec<&str> = args2.iter().map(String::as_str).collect();
    assert!(register(&dir, &args2).status.success());
    assert_eq!(json(&again)["model_from_data"], r["model_from_data"]);
    assert_eq!(json(&again)["outliers"], r["outliers"]);

    // evaluate against the truth and against fiducials.
    let eval = dir.join("eval.json");
    let out = bin()
        .args(["evaluate", "--result"])
        .arg(&out_json)
        .arg("--truth")
        .arg(dir.join("femur-truth.json"))
        .arg("--out")
        .arg(&eval)
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", text(&out).1);
    let e = json(&eval);
    assert!(e["angle_deg"].as_f64().unwrap() < 1.0);
    assert!(e["position_error_mm"].as_f64().unwrap() < 1.0);
    assert_eq!(e["helical_deg"].as_array().unwrap().len(), 3);
    let out = bin()
        .args(["evaluate", "--result"])
        .arg(&out_json)
        .arg("--model-fiducials")
        .arg(dir.join("femur-model-fiducials.csv"))
        .arg("--data-fiducials")
        .arg(dir.join("femur-data-fiducials.csv"))
        .output()
        .unwrap();
    assert!(out.status.success());
    assert!(text(&out).0.contains("centroid of the fiducials"));

    // An INIT.json start works too (the truth itself here).
    let out = register(
        &dir,
        &[
            "--init",
            &dir.join("femur-truth.json").display().to_string(),
        ],
    );
    assert!(out.status.success(), "{}", text(&out).1);
}

/// Runs a bad registration; asserts exit 2 and one line of stderr containing every `needle`.
fn refused(dir: &Path, model: &Path, data: &Path, extra: &[String], needles: &[&str]) {
    // Never publish into the machine's default iceoryx2 namespace, even by mistake.
    let iso = registration::ipc::Isolation::unique("refused");
    let out = bin()
        .arg("register")
        .arg("--model")
        .arg(model)
        .arg("--data")
        .arg(data)
        .args(extra)
        .envs(iso.env_vars())
        .output()
        .unwrap();
    iso.cleanup();
    let (_, stderr) = text(&out);
    assert_eq!(out.status.code(), Some(2), "{stderr}");
    assert_eq!(stderr.trim_end().lines().count(), 1, "one line: {stderr}");
    assert!(stderr.starts_with("tka-register: error: "), "{stderr}");
    for n in needles {
        assert!(stderr.contains(n), "'{n}' not in: {stderr}");
    }
    let _ = dir;
}

#[test]
fn bad_input_gets_one_clear_line_and_exit_code_2() {
    let dir = scratch("bad");
    synthetic(&dir, "femur");
    let model = dir.join("femur.ply");
    let data = dir.join("femur-data.csv");
    let lm = landmarks(&dir);
    let good = std::fs::read_to_string(&data).unwrap();
    let mut lines: Vec<&str> = good.lines().collect();

    let word = dir.join("word.csv");
    lines[3] = "1.0,abc,2.0";
    std::fs::write(&word, lines.join("\n")).unwrap();
    refused(
        &dir,
        &model,
        &word,
        &lm,
        &["word.csv:4: y: not a number: 'abc'"],
    );

    let nan = dir.join("nan.csv");
    lines[3] = "1.0,2.0,NaN";
    std::fs::write(&nan, lines.join("\n")).unwrap();
    refused(&dir, &model, &nan, &lm, &["nan.csv:4: z: not finite"]);

    let metres = dir.join("metres.csv");
    std::fs::write(
        &metres,
        "x,y,z\n0.51,0.02,0.3\n0.52,0.03,0.31\n0.50,0.01,0.29\n",
    )
    .unwrap();
    refused(
        &dir,
        &model,
        &metres,
        &lm,
        &["metres.csv", "looks like metres"],
    );

    let empty = dir.join("empty.ply");
    std::fs::write(&empty, "").unwrap();
    refused(&dir, &empty, &data, &lm, &["empty.ply"]);

    let cut = dir.join("cut.ply");
    let bytes = std::fs::read(&model).unwrap();
    std::fs::write(&cut, &bytes[..bytes.len() / 2]).unwrap();
    refused(&dir, &cut, &data, &lm, &["cut.ply", "truncated"]);

    // A model with fewer points than the data.
    let small = dir.join("small.csv");
    let pts: Vec<&str> = good.lines().skip(1).take(50).collect();
    std::fs::write(&small, pts.join("\n")).unwrap();
    refused(&dir, &small, &data, &lm, &["at least as many points"]);

    let init = dir.join("scaled.json");
    std::fs::write(
        &init,
        r#"{"model_from_data": [[1.01,0,0,0],[0,1,0,0],[0,0,1,0],[0,0,0,1]]}"#,
    )
    .unwrap();
    refused(
        &dir,
        &model,
        &data,
        &["--init".into(), init.display().to_string()],
        &["scaled.json", "model_from_data", "not a rigid transform"],
    );

    let line_lm = dir.join("line.csv");
    std::fs::write(&line_lm, "0,0,0\n10,0,0\n20,0.01,0\n30,0,0\n").unwrap();
    refused(
        &dir,
        &model,
        &data,
        &[
            "--model-landmarks".into(),
            line_lm.display().to_string(),
            "--data-landmarks".into(),
            line_lm.display().to_string(),
        ],
        &["collinear"],
    );
    let three = dir.join("three.csv");
    std::fs::write(&three, "0,0,0\n10,0,0\n0,10,0\n").unwrap();
    refused(
        &dir,
        &model,
        &data,
        &[
            "--model-landmarks".into(),
            lm[1].clone(),
            "--data-landmarks".into(),
            three.display().to_string(),
        ],
        &["4 model landmarks but 3 data landmarks"],
    );
    refused(&dir, &dir.join("missing.stl"), &data, &lm, &["missing.stl"]);
    // --publish needs the bone: from --bone or the model's file name.
    let unnamed = dir.join("bone.ply");
    std::fs::copy(&model, &unnamed).unwrap();
    refused(
        &dir,
        &unnamed,
        &data,
        &[
            lm[0].clone(),
            lm[1].clone(),
            lm[2].clone(),
            lm[3].clone(),
            "--publish".into(),
        ],
        &["cannot tell the bone"],
    );
    let mut bad_tolerance = lm.clone();
    bad_tolerance.extend(["--landmark-tolerance-deg".into(), "0".into()]);
    refused(
        &dir,
        &model,
        &data,
        &bad_tolerance,
        &["--landmark-tolerance-deg", "got 0"],
    );
}

#[test]
fn experiment_runs_on_a_model_file_with_regions() {
    let dir = scratch("exp");
    synthetic(&dir, "tibia");
    let out = bin()
        .args(["experiment", "--table", "4", "--trials", "1", "--model"])
        .arg(dir.join("tibia.ply"))
        .output()
        .unwrap();
    let (stdout, stderr) = text(&out);
    assert!(out.status.success(), "{stderr}");
    assert!(
        stdout.contains("Table 4") && stdout.contains("A + B + C"),
        "{stdout}"
    );
    let out = bin()
        .args(["experiment", "--table", "3", "--model"])
        .arg(dir.join("tibia-data.csv"))
        .args(["--bone", "tibia"])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    assert!(text(&out).1.contains("region"));
    // Table 1 is the femur's: on the tibia, nothing applies.
    let out = bin()
        .args(["experiment", "--table", "1", "--trials", "1", "--model"])
        .arg(dir.join("tibia.ply"))
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2), "{}", text(&out).0);
}

#[test]
fn experiment_table_1_gives_the_six_components_next_to_the_papers() {
    let out = bin()
        .args(["experiment", "--table", "1", "--trials", "2"])
        .output()
        .unwrap();
    let (stdout, stderr) = text(&out);
    assert!(out.status.success(), "{stderr}");
    let rows: Vec<&str> = stdout
        .lines()
        .filter(|l| {
            ["θx", "θy", "θz", "Tx", "Ty", "Tz"]
                .iter()
                .any(|c| l.contains(&format!("| {c} |")))
        })
        .collect();
    assert_eq!(rows.len(), 6, "{stdout}");
    // The paper's θx after outlier elimination stands next to ours.
    assert!(
        rows[0].contains("1°17'") && rows[0].contains("1°07'"),
        "{stdout}"
    );
    assert!(stdout.contains("of 2 data sets"), "{stdout}");
}

#[test]
fn check_points_enter_valid_and_the_paper_scheme_is_selectable() {
    let dir = scratch("checks");
    synthetic(&dir, "femur");
    // The generated fiducials lie 3 mm under the surface: as check points they are 3 mm off.
    let run = |extra: &[&str]| {
        let out_json = dir.join("r.json");
        let mut args = landmarks(&dir);
        args.extend([
            "--out".into(),
            out_json.display().to_string(),
            "--check-points".into(),
            dir.join("femur-data-fiducials.csv").display().to_string(),
        ]);
        args.extend(extra.iter().map(|s| s.to_string()));
        let args: Vec<&str> = args.iter().map(String::as_str).collect();
        let out = register(&dir, &args);
        assert!(out.status.success(), "{}", text(&out).1);
        (text(&out).0, json(&out_json))
    };
    let (stdout, r) = run(&[]);
    assert_eq!(r["valid"], false, "{stdout}");
    assert_eq!(r["restart_scheme"], "schedule");
    let reasons = r["validity"]["reasons"].as_array().unwrap();
    assert!(
        reasons
            .iter()
            .any(|w| w.as_str().unwrap().contains("check point")),
        "{reasons:?}"
    );
    assert!(stdout.contains("invalid: a check point"), "{stdout}");
    let (_, r) = run(&["--check-point-tolerance-mm", "4", "--restarts", "paper"]);
    assert_eq!(r["valid"], true, "{:?}", r["validity"]);
    assert_eq!(r["restart_scheme"], "paper");
    assert!(r["validity"]["evidence"]["near_share"].as_f64().unwrap() > 0.8);
    // The landmarks' fit is a few degrees from the answer: within the default 30°, beyond a
    // tolerance of a hundredth of a degree.
    let angle = r["validity"]["evidence"]["landmark_angle_deg"]
        .as_f64()
        .unwrap();
    assert!(angle > 0.01 && angle < 30.0, "{angle}");
    let (_, r) = run(&[
        "--check-point-tolerance-mm",
        "4",
        "--landmark-tolerance-deg",
        "0.01",
    ]);
    assert_eq!(r["valid"], false);
    let reasons = r["validity"]["reasons"].as_array().unwrap();
    assert!(
        reasons
            .iter()
            .any(|w| w.as_str().unwrap().contains("landmarks' fit")),
        "{reasons:?}"
    );
}

#[test]
fn a_prepared_model_registers_exactly_as_its_source() {
    let dir = scratch("prepared");
    synthetic(&dir, "femur");
    let prepared = dir.join("femur.tkam");
    let out = bin()
        .args(["prepare", "--model"])
        .arg(dir.join("femur.ply"))
        .arg("--out")
        .arg(&prepared)
        .output()
        .unwrap();
    let (stdout, stderr) = text(&out);
    assert!(out.status.success(), "{stderr}");
    assert!(stdout.contains("source sha256"), "{stdout}");
    let mut results = Vec::new();
    for (model, name) in [
        (dir.join("femur.ply"), "source.json"),
        (prepared.clone(), "prepared.json"),
    ] {
        let result = dir.join(name);
        let mut args = vec![
            "register".to_string(),
            "--model".into(),
            model.display().to_string(),
        ];
        args.extend([
            "--data".into(),
            dir.join("femur-data.csv").display().to_string(),
        ]);
        args.extend(landmarks(&dir));
        args.extend(["--out".into(), result.display().to_string()]);
        let out = bin().args(&args).output().unwrap();
        assert!(out.status.success(), "{}", text(&out).1);
        results.push(json(&result));
    }
    for field in [
        "model_from_data",
        "rms_mm",
        "inliers",
        "outliers",
        "restarts",
    ] {
        assert_eq!(results[0][field], results[1][field], "{field}");
    }

    // Misuse: a name without the extension, a prepared model prepared again, a damaged file.
    let out = bin()
        .args(["prepare", "--model"])
        .arg(dir.join("femur.ply"))
        .arg("--out")
        .arg(dir.join("femur.bin"))
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    assert!(text(&out).1.contains(".tkam"), "{}", text(&out).1);
    let mut bytes = std::fs::read(&prepared).unwrap();
    let n = bytes.len();
    bytes[n / 2] ^= 1;
    let damaged = dir.join("damaged.tkam");
    std::fs::write(&damaged, bytes).unwrap();
    let out = bin()
        .args(["register", "--model"])
        .arg(&damaged)
        .arg("--data")
        .arg(dir.join("femur-data.csv"))
        .args(landmarks(&dir))
        .output()
        .unwrap();
    let stderr = text(&out).1;
    assert_eq!(out.status.code(), Some(2), "{stderr}");
    assert!(
        stderr.contains("damaged.tkam") && stderr.contains("checksum"),
        "{stderr}"
    );
}

/// `points` moved by `mm` along x and `deg` about z through their centroid, written as CSV.
fn moved_points(points: &[[f64; 3]], mm: f64, deg: f64, path: &Path) {
    let n = points.len() as f64;
    let c = points.iter().fold([0.0; 3], |a, p| {
        [a[0] + p[0] / n, a[1] + p[1] / n, a[2] + p[2] / n]
    });
    let (s, co) = deg.to_radians().sin_cos();
    let mut text = String::from("x,y,z\n");
    for p in points {
        let (x, y) = (p[0] - c[0], p[1] - c[1]);
        let q = [c[0] + co * x - s * y + mm, c[1] + s * x + co * y, p[2]];
        text.push_str(&format!("{},{},{}\n", q[0], q[1], q[2]));
    }
    std::fs::write(path, text).unwrap();
}

fn read_csv(path: &Path) -> Vec<[f64; 3]> {
    std::fs::read_to_string(path)
        .unwrap()
        .lines()
        .filter_map(|l| {
            let v: Vec<f64> = l.split(',').filter_map(|x| x.trim().parse().ok()).collect();
            (v.len() == 3).then(|| [v[0], v[1], v[2]])
        })
        .collect()
}

#[test]
fn reregister_writes_the_result_with_the_move_and_refuses_what_it_cannot_follow() {
    let dir = scratch("reregister");
    synthetic(&dir, "femur");
    let first = dir.join("result.json");
    let mut args = landmarks(&dir);
    args.extend(["--out".into(), first.display().to_string()]);
    let args: Vec<&str> = args.iter().map(String::as_str).collect();
    let out = register(&dir, &args);
    assert!(out.status.success(), "{}", text(&out).1);
    // 30 of the digitized points (every 6th: spread over the bone), moved 1 mm / 0.5°.
    let points: Vec<[f64; 3]> = read_csv(&dir.join("femur-data.csv"))
        .into_iter()
        .step_by(6)
        .take(30)
        .collect();
    let reregister = |data: &Path, out: &Path| {
        bin()
            .arg("reregister")
            .arg("--model")
            .arg(dir.join("femur.ply"))
            .arg("--previous")
            .arg(&first)
            .arg("--data")
            .arg(data)
            .arg("--targets")
            .arg(dir.join("femur-targets.csv"))
            .arg("--out")
            .arg(out)
            // The generated model is the bone: with the default 0.4 mm CT error, 30 points
            // predict 1.1 mm at these targets and are refused (docs/registration.md).
            .args(["--model-error-mm", "0"])
            .output()
            .unwrap()
    };
    let new = dir.join("new.csv");
    moved_points(&points, 1.0, 0.5, &new);
    let rr_json = dir.join("rr.json");
    let out = reregister(&new, &rr_json);
    let (stdout, stderr) = text(&out);
    assert!(out.status.success(), "{stdout}\n{stderr}");
    assert!(stdout.contains("the bone moved"), "{stdout}");
    let r = json(&rr_json);
    // The schema of `register`…
    for field in [
        "model_from_data",
        "robot_from_ct",
        "rms_mm",
        "timing_ms",
        "diagnostics",
        "validity",
        "valid",
    ] {
        assert!(r.get(field).is_some(), "no \"{field}\" in the result");
    }
    assert_eq!(r["valid"], true, "{:#}", r["validity"]);
    // …and the move.
    let m = &r["reregistration"];
    assert_eq!(m["previous"], first.display().to_string());
    assert_eq!(m["points"], 30);
    let moved_mm = m["moved_mm"].as_f64().unwrap();
    let moved_deg = m["moved_deg"].as_f64().unwrap();
    assert!(
        (moved_mm - 1.0).abs() < 0.3 && (moved_deg - 0.5).abs() < 0.3,
        "{m:#}"
    );
    assert!(m["moved_at_targets_mm"].as_f64().unwrap() > 0.5, "{m:#}");
    assert_eq!(m["max_move_mm"], 10.0);
    assert!(m["moved_from_registered"].as_array().unwrap().len() == 4);
    assert!(r["timing_ms"]["total"].as_f64().unwrap() > 0.0);

    // 20 mm: refused (exit code 3), the move named.
    moved_points(&points, 20.0, 0.5, &new);
    let out = reregister(&new, &dir.join("far.json"));
    let (_, stderr) = text(&out);
    assert_eq!(out.status.code(), Some(3), "{stderr}");
    assert!(
        stderr.contains("register again from landmarks") && stderr.contains("mm"),
        "{stderr}"
    );
    // 9 points: bad input (exit code 2), the count named.
    moved_points(&points[..9], 1.0, 0.5, &new);
    let out = reregister(&new, &dir.join("few.json"));
    let (_, stderr) = text(&out);
    assert_eq!(out.status.code(), Some(2), "{stderr}");
    assert!(stderr.contains("9 data points"), "{stderr}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn the_reduced_model_keeps_only_the_named_regions_and_table_5_compares_it() {
    let dir = scratch("reduced");
    synthetic(&dir, "femur");
    let out_json = dir.join("reduced.json");
    let mut args = landmarks(&dir);
    args.extend([
        "--model-regions".into(),
        "1,2".into(),
        "--out".into(),
        out_json.display().to_string(),
    ]);
    let args: Vec<&str> = args.iter().map(String::as_str).collect();
    let out = register(&dir, &args);
    assert!(out.status.success(), "{}", text(&out).1);
    let r = json(&out_json);
    let full = registration::read_model(&dir.join("femur.ply")).unwrap();
    let kept = full
        .regions
        .as_ref()
        .unwrap()
        .iter()
        .filter(|&&g| g == 1 || g == 2)
        .count();
    // The posterior compartment (region 4) is gone, and the result says so.
    assert_eq!(r["model_points"].as_u64().unwrap() as usize, kept);
    assert!(kept < full.points.len());
    let warnings = r["warnings"].as_array().unwrap();
    assert!(
        warnings.iter().any(|w| w
            .as_str()
            .unwrap()
            .starts_with("model: reduced to regions [1, 2]")),
        "{warnings:?}"
    );
    // A region no point has, and a model without regions, are refused, naming the flag.
    let mut none = landmarks(&dir);
    none.extend(["--model-regions".into(), "9".into()]);
    let none: Vec<&str> = none.iter().map(String::as_str).collect();
    let out = register(&dir, &none);
    assert_eq!(out.status.code(), Some(2));
    assert!(text(&out).1.contains("--model-regions"), "{}", text(&out).1);
    let out = bin()
        .args(["register", "--model"])
        .arg(dir.join("femur-data.csv"))
        .arg("--data")
        .arg(dir.join("femur-data.csv"))
        .args(landmarks(&dir))
        .args(["--model-regions", "1"])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    assert!(
        text(&out).1.contains("no vertex property 'region'"),
        "{}",
        text(&out).1
    );
    // Table 5: the full and the reduced model side by side.
    let out = bin()
        .args(["experiment", "--table", "5", "--trials", "2", "--model"])
        .arg(dir.join("femur.ply"))
        .output()
        .unwrap();
    let (stdout, stderr) = text(&out);
    assert!(out.status.success(), "{stderr}");
    assert!(
        stdout.contains("Table 5") && stdout.contains("| full |") && stdout.contains("| reduced |"),
        "{stdout}"
    );
}
