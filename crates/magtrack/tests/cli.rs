//! The command line as a user meets it: every verb, and every kind of bad input giving a clear
//! message (file, key path or line, value), exit status 2 and no panic.

mod common;

use common::{configs, edited, expect_input_error, json_file, magtrack, ok, text};

#[test]
fn malformed_configs_name_file_key_and_value() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let cases: &[(&str, &str, &str, &[&str])] = &[
        (
            "syntax.toml",
            "[solver]",
            "[solver",
            &["syntax.toml", "line"],
        ),
        (
            "plugin.toml",
            "type = \"dipole\"",
            "type = \"dipol\"",
            &[
                "plugin.toml",
                "magnets[0].model",
                "dipol",
                "registered field-model plugins: cylinder, dipole, ring",
                "did you mean `dipole`",
            ],
        ),
        (
            "solver.toml",
            "type = \"levenberg-marquardt\"",
            "type = \"levenberg\"",
            &[
                "solver",
                "gauss-newton",
                "did you mean `levenberg-marquardt`",
            ],
        ),
        (
            "missing.toml",
            "position = [\"-2 cm\", \"0 cm\", \"0 cm\"]",
            "",
            &["missing.toml", "sensors[0]", "missing field `position`"],
        ),
        (
            "unit.toml",
            "white = \"0 mG\"",
            "white = \"4 cm\"",
            &[
                "unit.toml",
                "sensors[0].noise.white",
                "\"4 cm\"",
                "length",
                "flux density",
            ],
        ),
        (
            "negative.toml",
            "white = \"0 mG\"",
            "white = \"-1 mG\"",
            &[
                "negative.toml",
                "sensors[0].noise.white",
                "negative",
                "-1e-7 T",
            ],
        ),
        (
            "power.toml",
            "white = \"0 mG\"",
            "white = \"0 mG\", relative = \"1 %\", relative_power = 1.5",
            &[
                "power.toml",
                "sensors[0].noise.relative_at",
                "missing",
                "10 uT",
            ],
        ),
        (
            "power-range.toml",
            "white = \"0 mG\"",
            "white = \"0 mG\", relative = \"1 %\", relative_power = 5",
            &[
                "power-range.toml",
                "sensors[0].noise.relative_power",
                "5",
                "1 (in proportion) to 3",
            ],
        ),
        (
            "duplicate.toml",
            "id = \"right\"",
            "id = \"left\"",
            &["duplicate.toml", "sensors[1].id", "duplicate", "\"left\""],
        ),
        (
            "unknown-key.toml",
            "lambda0 = 0.01",
            "lambda0 = 0.01\nlamda = 3",
            &["solver.lamda", "unknown field", "lambda0"],
        ),
        (
            "nan.toml",
            "lambda0 = 0.01",
            "lambda0 = nan",
            &["solver.lambda0", "positive"],
        ),
    ];
    for (name, from, to, needles) in cases {
        let path = edited(d, name, from, to);
        expect_input_error(&["rig", "--config", &path], d, needles);
        // The same message from every verb that reads a config.
        expect_input_error(&["simulate", "--config", &path, "--out", "out"], d, needles);
    }

    std::fs::write(
        d.join("empty.toml"),
        "name = \"x\"\nsensors = []\n[[magnets]]\nmodel = { type = \"dipole\", moment = 1 }\n",
    )
    .unwrap();
    expect_input_error(
        &["rig", "--config", "empty.toml"],
        d,
        &["empty.toml", "sensors", "at least one sensor"],
    );
    expect_input_error(&["rig", "--config", "absent.toml"], d, &["absent.toml"]);
}

#[test]
fn plugins_lists_every_kind_with_keys() {
    let dir = tempfile::tempdir().unwrap();
    let out = magtrack(&["plugins"], dir.path());
    assert!(out.status.success());
    let stdout = text(&out.stdout);
    for needle in [
        "field-model:",
        "dipole",
        "sensor:",
        "simulated",
        "solver:",
        "levenberg-marquardt",
        "gauss-newton",
        "lambda0",
        "remanence",
        "estimator:",
        "frame-by-frame",
        "ekf",
        "ukf",
        "process_noise.position",
    ] {
        assert!(stdout.contains(needle), "{needle} missing from:\n{stdout}");
    }
    let json: serde_json::Value =
        serde_json::from_slice(&magtrack(&["plugins", "--json"], dir.path()).stdout).unwrap();
    assert!(json.as_array().unwrap().len() >= 4);
}

#[test]
fn rig_prints_the_resolved_rig_in_si() {
    let dir = tempfile::tempdir().unwrap();
    let rig: serde_json::Value = serde_json::from_str(&ok(&["rig"], dir.path())).unwrap();
    let moment = rig["magnets"][0]["moment"].as_array().unwrap();
    let m = moment[2].as_f64().unwrap();
    assert!((m - 1.04).abs() < 0.01, "seed magnet moment {m}");
    assert_eq!(rig["magnets"][0]["model"], "dipole");
    assert!((rig["magnets"][0]["geometry"]["diameter"].as_f64().unwrap() - 0.01905).abs() < 1e-12);
    let sensor = &rig["sensors"][0];
    assert_eq!(sensor["id"], "phidget");
    assert!((sensor["noise"]["resolution"].as_f64().unwrap() - 3e-7).abs() < 1e-20);
    let rotation: Vec<f64> = sensor["rotation"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_f64().unwrap())
        .collect();
    assert_eq!(rotation.len(), 9);
    assert!((rotation[0] - 1.0).abs() < 1e-15 && (rotation[4] - 1.0).abs() < 1e-15);
    assert_eq!(rig["solver"]["type"], "levenberg-marquardt");
    assert_eq!(rig["solver"]["lambda0"], 0.01);

    // A yawed sensor's rotation is the row-major matrix from its frame to the rig frame.
    let out = magtrack(
        &[
            "rig",
            "--config",
            configs().join("cube-eight-sensors.toml").to_str().unwrap(),
        ],
        dir.path(),
    );
    let rig: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(rig["sensors"].as_array().unwrap().len(), 8);
}

#[test]
fn rig_prints_the_gate_and_the_estimator_resolved() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    // The default rig: the gate's defaults in SI, the frame-by-frame estimator (not null).
    let rig: serde_json::Value = serde_json::from_str(&ok(&["rig"], d)).unwrap();
    let gate = &rig["tracking"]["gate"];
    assert_eq!(gate["p"], 1e-6);
    assert_eq!(gate["volume_margin"], 0.02);
    assert_eq!(gate["keep_out"], 0.01);
    assert_eq!(gate["acquisition_grid"], 3);
    assert_eq!(gate["max_dropped_sensors"], 0, "a quarter of one sensor");
    assert_eq!(
        rig["estimator"],
        serde_json::json!({"type": "frame-by-frame"})
    );

    // A gate the file sets, and an EKF with units: every value in SI, defaults filled in.
    let config = edited(
        d,
        "ekf.toml",
        "[tracking]",
        "[estimator]\ntype = \"ekf\"\nprocess_noise.direction = \"2 deg/s^0.5\"\n\n[tracking]\ngate = { p = 1e-3, keep_out = \"5 mm\" }",
    );
    let rig: serde_json::Value =
        serde_json::from_str(&ok(&["rig", "--config", &config], d)).unwrap();
    let gate = &rig["tracking"]["gate"];
    assert_eq!(gate["p"], 1e-3);
    assert_eq!(gate["keep_out"], 0.005);
    let estimator = &rig["estimator"];
    assert_eq!(estimator["type"], "ekf");
    assert_eq!(estimator["motion"], "constant-velocity");
    let noise = &estimator["process_noise"];
    assert_eq!(noise["position"], 0.5);
    let direction = noise["direction"].as_f64().unwrap();
    assert!((direction - 2f64.to_radians()).abs() < 1e-15, "{direction}");
    assert_eq!(noise["strength"], 1e-4);
    assert_eq!(noise["background"], 1e-7);
    // The filter's gate defaults to the rig's.
    assert_eq!(estimator["gate_p"], 1e-3);
    assert_eq!(estimator["reacquire_after"], 3);
    assert_eq!(estimator["initial_velocity"], 0.3);

    // summary.json carries the same rig.
    ok(
        &[
            "simulate", "--config", &config, "--trials", "1", "--out", "sim",
        ],
        d,
    );
    let summary = json_file(&d.join("sim/summary.json"));
    assert_eq!(summary["rig"]["estimator"], *estimator);
    assert_eq!(summary["rig"]["tracking"]["gate"], *gate);
}

#[test]
fn field_matches_the_on_axis_closed_form() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    // The embedded rig's magnet sits at (0, 0, 0.2) with m along z.
    std::fs::write(d.join("points.csv"), "x,y,z\n0,0,0.3\n0.1,0,0.2\n").unwrap();
    ok(&["field", "--points", "points.csv", "--out", "b.csv"], d);
    let written = std::fs::read_to_string(d.join("b.csv")).unwrap();
    assert!(
        written.lines().nth(1).unwrap().starts_with("0.0,0.0,0.3,") && !written.contains("e0"),
        "numbers as plain shortest decimals, not 0e0: {written}"
    );
    let mut reader = csv::Reader::from_path(d.join("b.csv")).unwrap();
    assert_eq!(
        reader.headers().unwrap(),
        vec!["x", "y", "z", "bx", "by", "bz"]
    );
    let rows: Vec<Vec<f64>> = reader
        .records()
        .map(|r| r.unwrap().iter().map(|v| v.parse().unwrap()).collect())
        .collect();
    let rig: serde_json::Value = serde_json::from_slice(&magtrack(&["rig"], d).stdout).unwrap();
    let m = rig["magnets"][0]["moment"][2].as_f64().unwrap();
    let mu0 = 1.25663706212e-6;
    let axial = mu0 * m / (2.0 * std::f64::consts::PI * 0.1f64.powi(3));
    assert!(
        (rows[0][5] - axial).abs() < 1e-9 * axial,
        "{} vs {axial}",
        rows[0][5]
    );
    assert!(
        (rows[1][5] + axial / 2.0).abs() < 1e-9 * axial,
        "equatorial {}",
        rows[1][5]
    );
}

#[test]
fn track_recovers_poses_from_samples_and_survives_bad_rows() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let two = configs().join("seed-two-sensors.toml");
    let two = two.to_str().unwrap();
    // Readings come from the `field` verb: with the magnet at the rig origin, the field at
    // (sensor - magnet position) is what that sensor reads for a magnet at that position.
    let truth = [
        (0.0, 0.0, 0.15),
        (0.002, 0.001, 0.152),
        (0.004, 0.002, 0.154),
    ];
    let sensors = [("left", -0.02), ("right", 0.02)];
    let mut points = String::from("x,y,z\n");
    for (x, y, z) in truth {
        for (_, sx) in sensors {
            // Sensor minus magnet position, as seen from a magnet at the rig origin.
            points.push_str(&format!("{},{},{}\n", sx - x, -y, -z));
        }
    }
    std::fs::write(d.join("points.csv"), points).unwrap();
    let origin_rig = std::fs::read_to_string(configs().join("seed-two-sensors.toml"))
        .unwrap()
        .replacen(
            "position = [\"0 cm\", \"0 cm\", \"20 cm\"]",
            "position = [0, 0, 0]",
            1,
        );
    std::fs::write(d.join("origin.toml"), origin_rig).unwrap();
    ok(
        &[
            "field",
            "--config",
            "origin.toml",
            "--points",
            "points.csv",
            "--out",
            "b.csv",
        ],
        d,
    );
    let b: Vec<Vec<String>> = csv::Reader::from_path(d.join("b.csv"))
        .unwrap()
        .records()
        .map(|r| r.unwrap().iter().map(String::from).collect())
        .collect();
    let mut samples = String::from("t,sensor,bx,by,bz\n");
    for (i, row) in b.iter().enumerate() {
        let (frame, sensor) = (i / 2, sensors[i % 2].0);
        samples.push_str(&format!(
            "{},{sensor},{},{},{}\n",
            frame as f64 * 0.008,
            row[3],
            row[4],
            row[5]
        ));
        if i == 1 {
            // Garbage between frames: each is counted and skipped.
            samples.push_str(
                "0.004,left,nan,0,0\n0.004,nobody,0,0,0\n0.004,left,1e-5\n0.004,left,inf,0,0\n",
            );
        }
    }
    std::fs::write(d.join("samples.csv"), samples).unwrap();
    let out = magtrack(
        &[
            "track",
            "--config",
            two,
            "--samples",
            "samples.csv",
            "--out",
            "poses.csv",
        ],
        d,
    );
    let stderr = text(&out.stderr);
    assert_eq!(
        out.status.code(),
        Some(2),
        "bad rows must be reported: {stderr}"
    );
    assert!(
        stderr.contains("samples.csv") && stderr.contains("bx is not finite"),
        "{stderr}"
    );
    assert!(stderr.contains("unknown sensor id \"nobody\""), "{stderr}");
    assert!(stderr.contains("4 bad rows"), "{stderr}");

    let mut reader = csv::Reader::from_path(d.join("poses.csv")).unwrap();
    let headers = reader.headers().unwrap().clone();
    // The published layout: one row per magnet per frame.
    assert_eq!(
        headers.iter().collect::<Vec<_>>(),
        "t,magnet,x,y,z,hx,hy,hz,moment,bgx,bgy,bgz,cost,dof,sensors,iterations,status,sigma_x,sigma_y,sigma_z,sigma_direction,sigma_moment,sigma_bgx,sigma_bgy,sigma_bgz,outliers"
            .split(',')
            .collect::<Vec<_>>()
    );
    let column = |name: &str| headers.iter().position(|h| h == name).unwrap();
    let poses: Vec<csv::StringRecord> = reader.records().map(|r| r.unwrap()).collect();
    assert_eq!(poses.len(), 3, "every good frame is tracked");
    for (pose, (x, y, z)) in poses.iter().zip(truth) {
        let get = |name: &str| pose[column(name)].parse::<f64>().unwrap();
        let error =
            ((get("x") - x).powi(2) + (get("y") - y).powi(2) + (get("z") - z).powi(2)).sqrt();
        assert!(error < 1e-6, "pose {pose:?} vs truth {:?}", (x, y, z));
        assert!(pose[column("status")].starts_with("converged"), "{pose:?}");
        assert_eq!(
            &pose[column("magnet")],
            "magnet",
            "the default id: {pose:?}"
        );
        // Two sensors, 3 unknowns: 3 degrees of freedom.
        assert_eq!(get("dof"), 3.0, "{pose:?}");
        assert_eq!(get("sensors"), 2.0, "{pose:?}");
        assert!(get("sigma_x") > 0.0 && get("sigma_x").is_finite());
        // Position only: the direction and strength are the rig's, with no sigma.
        assert_eq!(
            (get("hx"), get("hy"), get("hz")),
            (0.0, 0.0, 1.0),
            "{pose:?}"
        );
        assert!((get("moment") - 1.044).abs() < 1e-3, "{pose:?}");
        assert_eq!(
            (
                &pose[column("sigma_direction")],
                &pose[column("sigma_moment")]
            ),
            ("", ""),
            "{pose:?}"
        );
    }

    std::fs::write(d.join("short.csv"), "t,sensor,bx,by\n0,left,0,0\n").unwrap();
    expect_input_error(
        &["track", "--config", two, "--samples", "short.csv"],
        d,
        &["short.csv", "missing column bz"],
    );
}

/// A sensor stuck at a wrong value: `track` solves every frame without it, says so in the
/// poses (`outliers`, `sensors`) and names it in its summary with how often it was dropped.
#[test]
fn track_names_a_faulty_sensor_and_how_often_it_was_dropped() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let config = configs().join("cube-eight-sensors.toml");
    magtrack::plugins::link();
    let rig = magtrack_core::Rig::load(&config).unwrap();
    let magnet = &rig.magnets[0];
    let mut samples = String::from("t,sensor,bx,by,bz\n");
    let frames = 20;
    for frame in 0..frames {
        let state = magtrack_core::MagnetState {
            position: nalgebra::Vector3::new(0.002 * frame as f64, 0.01, 0.18),
            moment: magnet.direction * magnet.strength,
        };
        for s in &rig.sensors {
            let b = match s.id.as_str() {
                "top2" => nalgebra::Vector3::new(2e-5, -1e-5, 3e-5),
                _ => s
                    .pose
                    .to_sensor(&magnet.model.field(&state, &s.pose.position)),
            };
            samples.push_str(&format!(
                "{},{},{:?},{:?},{:?}\n",
                frame as f64 * 0.008,
                s.id,
                b.x,
                b.y,
                b.z
            ));
        }
    }
    std::fs::write(d.join("samples.csv"), samples).unwrap();
    let out = magtrack(
        &[
            "track",
            "--config",
            config.to_str().unwrap(),
            "--samples",
            "samples.csv",
            "--out",
            "poses.csv",
        ],
        d,
    );
    let stderr = text(&out.stderr);
    assert!(out.status.success(), "{stderr}");
    assert!(
        stderr.contains(&format!(
            "sensor top2: dropped as an outlier in {frames} of {frames} frames"
        )),
        "{stderr}"
    );
    assert!(
        stderr.contains(&format!("tracked {frames} frames (0 not converged")),
        "{stderr}"
    );
    let mut reader = csv::Reader::from_path(d.join("poses.csv")).unwrap();
    let headers = reader.headers().unwrap().clone();
    let column = |name: &str| headers.iter().position(|h| h == name).unwrap();
    for row in reader.records() {
        let row = row.unwrap();
        assert!(row[column("status")].starts_with("converged"), "{row:?}");
        assert_eq!(
            (&row[column("sensors")], &row[column("outliers")]),
            ("7", "1")
        );
    }
}

#[test]
fn simulate_writes_its_outputs_and_is_reproducible() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let run = |out: &str| {
        let stdout = ok(&["simulate", "--trials", "2", "--out", out], d);
        for bin in [
            "5-10 cm",
            "10-15 cm",
            "15-20 cm",
            "20-25 cm",
            ">25 cm",
            "res-equiv",
        ] {
            assert!(stdout.contains(bin), "{bin} missing:\n{stdout}");
        }
        let summary = json_file(&d.join(out).join("summary.json"));
        let mut points = csv::Reader::from_path(d.join(out).join("points.csv")).unwrap();
        let headers: Vec<String> = points.headers().unwrap().iter().map(String::from).collect();
        // The truth and errors, then the pose in the poses CSV's columns.
        assert_eq!(headers[..3], ["trial", "index", "true_x"]);
        assert_eq!(headers[17..], magtrack_core::Pose::CSV_COLUMNS);
        let first = points.records().next().unwrap().unwrap();
        assert_eq!((&first[13], &first[18]), ("", "magnet"), "{first:?}");
        let svg = std::fs::read_to_string(d.join(out).join("error_vs_distance.svg")).unwrap();
        // Resolution only: the legend names the bound for what it is, not a Cramér-Rao bound.
        assert!(svg.starts_with("<svg") && svg.contains("resolution as noise"));
        assert!(!svg.contains("Cramér-Rao"));
        let png = std::fs::read(d.join(out).join("error_vs_distance.png")).unwrap();
        assert!(png.starts_with(b"\x89PNG"), "a PNG beside the SVG");
        assert_eq!(summary["files"]["plot_png"], "error_vs_distance.png");
        summary["bins"].clone()
    };
    let first = run("a");
    assert_eq!(first, run("b"), "the same seed gives the same report");
    assert_eq!(first.as_array().unwrap().len(), 5);

    // Without --out, a fresh folder is made and named.
    let o = magtrack(&["simulate", "--trials", "1"], d);
    let stdout = text(&o.stdout);
    assert!(
        stdout.contains("magtrack-simulate-seed-one-sensor-001"),
        "{stdout}"
    );
    assert!(d
        .join("magtrack-simulate-seed-one-sensor-001/summary.json")
        .exists());

    ok(
        &["simulate", "--sweep", "--trials", "1", "--out", "sweep"],
        d,
    );
    let table = std::fs::read_to_string(d.join("sweep/sweep.csv")).unwrap();
    for case in [
        "resolution 3 mG",
        "white noise 3 mG",
        "scale 2 %",
        "bias 5 mG",
        "sensor position",
        "sensor rotation",
        "magnet position",
        "magnet rotation",
    ] {
        assert!(table.contains(case), "{case} missing from sweep.csv");
    }
    for file in ["sweep.svg", "sweep.png", "sweep.json"] {
        assert!(d.join("sweep").join(file).exists(), "{file} missing");
    }
}

#[test]
fn every_config_in_the_tree_loads_and_simulates() {
    let dir = tempfile::tempdir().unwrap();
    for entry in std::fs::read_dir(configs()).unwrap() {
        let path = entry.unwrap().path();
        if path.extension().is_some_and(|e| e == "toml") {
            let p = path.to_str().unwrap();
            let out = magtrack(&["rig", "--config", p], dir.path());
            assert!(out.status.success(), "{p}: {}", text(&out.stderr));
            let out = magtrack(
                &["simulate", "--config", p, "--trials", "1", "--out", "o"],
                dir.path(),
            );
            assert!(out.status.success(), "{p}: {}", text(&out.stderr));
        }
    }
}

/// The bound column says what it is: the resolution's noise equivalent when no sensor draws white
/// noise (the seed rig: 3 mG resolution only), the Cramér-Rao bound when one does (the cube rig),
/// in the printed table, summary.json and the sweep's CSV and JSON.
#[test]
fn simulate_names_the_bound_by_the_noise() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let cube = configs().join("cube-eight-sensors.toml");
    for (args, column, key, kind) in [
        (
            vec!["simulate", "--trials", "1", "--out", "seed"],
            "res-equiv mm",
            "resolution_equivalent",
            "resolution_equivalent",
        ),
        (
            vec![
                "simulate",
                "--trials",
                "1",
                "--out",
                "cube",
                "--config",
                cube.to_str().unwrap(),
            ],
            "CRLB mm",
            "crlb",
            "cramer_rao",
        ),
    ] {
        let stdout = ok(&args, d);
        let other = if column == "CRLB mm" {
            "res-equiv"
        } else {
            "CRLB"
        };
        assert!(
            stdout.contains(column) && !stdout.contains(other),
            "{stdout}"
        );
        let summary = json_file(&d.join(args[4]).join("summary.json"));
        assert_eq!(summary["bound"], kind);
        for bin in summary["bins"]
            .as_array()
            .unwrap()
            .iter()
            .chain([&summary["total"]])
        {
            assert!(bin[key].as_f64().unwrap() > 0.0, "{key} in {bin}");
            let other = if key == "crlb" {
                "resolution_equivalent"
            } else {
                "crlb"
            };
            assert!(bin.get(other).is_none(), "{other} in {bin}");
        }
    }
    ok(
        &["simulate", "--sweep", "--trials", "1", "--out", "sweep"],
        d,
    );
    let mut reader = csv::Reader::from_path(d.join("sweep/sweep.csv")).unwrap();
    let headers = reader.headers().unwrap().clone();
    let (case, bound) = (
        headers.iter().position(|h| h == "case").unwrap(),
        headers.iter().position(|h| h == "bound").unwrap(),
    );
    for row in reader.records() {
        let row = row.unwrap();
        let want = if row[case].starts_with("white noise") {
            "crlb"
        } else {
            "resolution_equivalent"
        };
        assert_eq!(&row[bound], want, "{row:?}");
    }
    let sweep = json_file(&d.join("sweep/sweep.json"));
    for case in sweep["cases"].as_array().unwrap() {
        let white = case["name"].as_str().unwrap().starts_with("white noise");
        assert_eq!(
            case["bound"],
            if white {
                "cramer_rao"
            } else {
                "resolution_equivalent"
            },
            "{}",
            case["name"]
        );
    }
}

/// docs/calibration.md's calibration flow without hardware, on `configs/calibration-demo.toml`
/// (sensor and mount errors injected, the Earth's field as background), each command as the page
/// writes it: simulate, emitting the calibration data and the first trial's samples; calibrate
/// the sensors (ellipsoid) and the rig (Eq. 7-8); the background from the written samples;
/// simulate and track the samples with all three stages: the error falls to the bound. Every
/// figure the page quotes of it is held here.
#[test]
fn calibration_flow_recovers_the_injected_errors() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let page = magtrack_fixtures::readme::docs("calibration.md");
    let page_flat = page.split_whitespace().collect::<Vec<_>>().join(" ");
    let demo = std::fs::read_to_string(configs().join("calibration-demo.toml")).unwrap();
    std::fs::create_dir(d.join("configs")).unwrap();
    std::fs::write(d.join("configs/calibration-demo.toml"), &demo).unwrap();
    // A command of the page's flow, run as written there.
    let step = |command: &str| -> std::process::Output {
        assert!(
            page.contains(&format!("\nmagtrack {command}\n")),
            "docs/calibration.md's flow no longer says `magtrack {command}`"
        );
        let mut args = Vec::new();
        let mut quoted: Option<String> = None;
        for word in command.split(' ') {
            match (&mut quoted, word.strip_prefix('"')) {
                (None, Some(rest)) if rest.ends_with('"') => {
                    args.push(rest.trim_end_matches('"').to_string())
                }
                (None, Some(rest)) => quoted = Some(rest.to_string()),
                (Some(q), _) => {
                    q.push(' ');
                    q.push_str(word.trim_end_matches('"'));
                    if word.ends_with('"') {
                        args.push(quoted.take().unwrap());
                    }
                }
                (None, None) => args.push(word.to_string()),
            }
        }
        let args: Vec<&str> = args.iter().map(String::as_str).collect();
        let out = magtrack(&args, d);
        assert!(out.status.success(), "{command}: {}", text(&out.stderr));
        out
    };
    let stdout = |out: std::process::Output| text(&out.stdout);

    // 1. The data: rotation and peg-board data, and the samples of a session.
    let emitted = stdout(step(
        "simulate --config configs/calibration-demo.toml --trials 1 --out before --emit-calibration-data data --write-samples data/samples.csv",
    ));
    for said in [
        "1000 orientations per sensor in a uniform 0.5484 G field: calibrate sensor --field-magnitude \"0.5484 G\"",
        "samples: data/samples.csv (8500 samples of trial 0, 4250 frames at 125 Hz: the magnet away for the first 1250 frames (10.0 s), then the trajectory)",
    ] {
        assert!(emitted.contains(said), "{said:?} not in:\n{emitted}");
    }
    let samples = std::fs::read_to_string(d.join("data/samples.csv")).unwrap();
    assert!(
        samples.starts_with("t,sensor,bx,by,bz\n0,left,"),
        "{}",
        &samples[..80]
    );
    assert_eq!(samples.lines().count(), 1 + 8500);

    // 2. The sensors.
    let sensor = stdout(step(
        "calibrate sensor --samples data/rotation.csv --field-magnitude \"0.5484 G\" --out sensor.toml",
    ));
    assert!(
        sensor.contains("left: 1000 samples, bias (19.9"),
        "{sensor}"
    );

    // 3. The rig, after the sensor calibration.
    let stage = |kind: &str, file: &str| {
        format!("\n[[calibration]]\ntype = \"{kind}\"\nfile = \"{file}\"\n")
    };
    std::fs::write(
        d.join("with-sensor.toml"),
        format!("{demo}{}", stage("ellipsoid", "sensor.toml")),
    )
    .unwrap();
    let table_text = stdout(step(
        "calibrate rig --config with-sensor.toml --measurements data/pegboard.csv --out rig.toml",
    ));
    assert!(
        table_text.contains("sensor left") && table_text.contains("magnet strength"),
        "{table_text}"
    );
    assert!(
        d.join("rig.svg").exists() && d.join("rig.png").exists(),
        "the Figure-3 plot is written beside the calibration"
    );
    let calibration: toml::Value =
        toml::from_str(&std::fs::read_to_string(d.join("rig.toml")).unwrap()).unwrap();
    let left = &calibration["sensors"][0];
    let offset: Vec<f64> = left["position_offset"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_float().unwrap())
        .collect();
    for (got, want) in offset.iter().zip([-0.47e-3, -0.08e-3, 0.56e-3]) {
        assert!((got - want).abs() < 0.1e-3, "left offset {offset:?}");
    }
    // --solver: Levenberg-Marquardt by name is the default; Gauss-Newton reaches the same
    // minimum; an unknown name lists the registered solvers.
    let rig_with = |solver: &str, out: &str| {
        ok(
            &[
                "calibrate",
                "rig",
                "--config",
                "with-sensor.toml",
                "--measurements",
                "data/pegboard.csv",
                "--solver",
                solver,
                "--out",
                out,
            ],
            d,
        )
    };
    let file = |name: &str| std::fs::read_to_string(d.join(name)).unwrap();
    rig_with("levenberg-marquardt", "rig-lm.toml");
    assert_eq!(file("rig-lm.toml"), file("rig.toml"));
    rig_with("gauss-newton", "rig-gn.toml");
    let gn: toml::Value = toml::from_str(&file("rig-gn.toml")).unwrap();
    for (key, tolerance) in [("position_offset", 1e-9), ("scale", 1e-7)] {
        for (a, b) in calibration["sensors"][0][key]
            .as_array()
            .unwrap()
            .iter()
            .zip(gn["sensors"][0][key].as_array().unwrap())
        {
            let (a, b) = (a.as_float().unwrap(), b.as_float().unwrap());
            assert!((a - b).abs() < tolerance, "{key}: LM {a}, Gauss-Newton {b}");
        }
    }
    let out = magtrack(
        &[
            "calibrate",
            "rig",
            "--config",
            "with-sensor.toml",
            "--measurements",
            "data/pegboard.csv",
            "--solver",
            "gauss-newtn",
            "--out",
            "x.toml",
        ],
        d,
    );
    assert_eq!(out.status.code(), Some(2), "{}", text(&out.stderr));
    let message = text(&out.stderr);
    assert!(
        message.contains("levenberg-marquardt, gauss-newton")
            || message.contains("gauss-newton, levenberg-marquardt"),
        "{message}"
    );
    assert!(message.contains("did you mean `gauss-newton`"), "{message}");

    // 4. The background, from the first 10 s of the samples (magnet away), sensor-calibrated:
    // the Earth's field in each sensor's frame.
    let background = stdout(step(
        "calibrate background --config with-sensor.toml --samples data/samples.csv --out background.toml",
    ));
    let stored: toml::Value =
        toml::from_str(&std::fs::read_to_string(d.join("background.toml")).unwrap()).unwrap();
    let right: Vec<f64> = stored["sensors"][1]["field"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_float().unwrap())
        .collect();
    for (got, want) in right.iter().zip([15e-6, -4e-6, -52.6e-6]) {
        assert!((got - want).abs() < 0.5e-7, "right's background {right:?}");
    }
    assert_eq!(stored["sensors"][1]["samples"].as_integer(), Some(1250));

    // 5. All three stages: simulate, and track the samples.
    std::fs::write(
        d.join("calibrated.toml"),
        format!(
            "{demo}{}{}{}",
            stage("ellipsoid", "sensor.toml"),
            stage("background", "background.toml"),
            stage("rig", "rig.toml")
        ),
    )
    .unwrap();
    let tracked = stdout(step("simulate --config calibrated.toml --out after"));
    let track = step("track --config calibrated.toml --samples data/samples.csv --out poses.csv");
    let track_said = text(&track.stderr);
    let poses: Vec<csv::StringRecord> = csv::Reader::from_path(d.join("poses.csv"))
        .unwrap()
        .records()
        .map(Result::unwrap)
        .collect();
    assert_eq!(poses.len(), 4250);
    // Converged (frame by frame): the only statuses of a good pose here.
    let good = |p: &csv::StringRecord| p[16].starts_with("converged");
    let (away, path) = poses.split_at(1250);
    assert!(
        away.iter().all(|p| !good(p)),
        "a pose good with the magnet away"
    );
    assert!(path.iter().all(good), "a pose of the path refused");
    // The path's poses against the first trial's truth: the error of the simulation.
    let truth: Vec<csv::StringRecord> = csv::Reader::from_path(d.join("after/points.csv"))
        .unwrap()
        .records()
        .map(Result::unwrap)
        .filter(|r| &r[0] == "0")
        .collect();
    let rms = |error: &dyn Fn(usize) -> f64| {
        ((0..3000).map(|i| error(i).powi(2)).sum::<f64>() / 3000.0).sqrt()
    };
    let value = |r: &csv::StringRecord, i: usize| r[i].parse::<f64>().unwrap();
    let tracked_rms = rms(&|i| {
        (0..3)
            .map(|c| (value(&path[i], 2 + c) - value(&truth[i], 2 + c)).powi(2))
            .sum::<f64>()
            .sqrt()
    });
    let simulated_rms = rms(&|i| value(&truth[i], 9));
    assert!(
        (tracked_rms / simulated_rms - 1.0).abs() < 0.05,
        "track {tracked_rms} m, simulate's first trial {simulated_rms} m"
    );

    // docs/calibration.md quotes this run: its table, and each figure in the sentences before
    // and after it (the page's wording, then what the commands print), to the digit printed.
    let start = page
        .find("the bound:\n\n```text\n")
        .expect("the flow's table in docs/calibration.md")
        + 19;
    let table = &page[start..start + page[start..].find("```").unwrap()];
    assert!(
        tracked.contains(table),
        "docs/calibration.md table:\n{table}\nsimulate printed:\n{tracked}"
    );
    let printed = format!("{emitted}{sensor}{table_text}{background}{track_said}");
    for (quoted, said) in [
        (
            "bias as 19.94/-10.04/5.00 mG",
            "bias (19.94, -10.04, 5.00) mG",
        ),
        (
            "from 14.6 mG to 1.3 mG",
            "sphericity RMS 14.584 mG before, 1.331 mG after",
        ),
        (
            "offset as -0.471/-0.079/0.558 mm",
            "-0.471 ± 0.001, -0.079 ± 0.001, 0.558 ± 0.001",
        ),
        (
            "rotation as -0.083/0.344/-0.069 deg",
            "-0.083 ± 0.001, 0.344 ± 0.001, -0.069 ± 0.001",
        ),
        ("chi-square 1.67", "(reduced 1.671)"),
        (
            "(149.89, -39.91, -525.69) mG for `right`",
            "right: background (149.89, -39.91, -525.69) mG from 1250 samples",
        ),
        (
            "(153.27, -39.01, -525.24) mG for `left`",
            "left: background (153.27, -39.01, -525.24) mG from 1250 samples",
        ),
        (
            "\"tracked 4250 frames (1250 not converged\"",
            "tracked 4250 frames (1250 not converged",
        ),
    ] {
        assert!(
            page_flat.contains(quoted),
            "docs/calibration.md no longer says {quoted:?}"
        );
        assert!(
            printed.contains(said),
            "{quoted:?}: {said:?} not printed:\n{printed}"
        );
    }
    let summary = json_file(&d.join("after/summary.json"));
    let total = &summary["total"];
    let (after, before, bound) = (
        total["rms_error"].as_f64().unwrap(),
        total["rms_error_uncalibrated"].as_f64().unwrap(),
        total["crlb"].as_f64().unwrap(),
    );
    assert!(
        after < 1.1 * bound,
        "calibrated RMS {after} vs CRLB {bound}"
    );
    assert!(
        before > 3.0 * after,
        "uncalibrated RMS {before} vs calibrated {after}"
    );

    // Recalibrating on top of a rig calibration is refused, not silently doubled.
    let out = magtrack(
        &[
            "calibrate",
            "rig",
            "--config",
            "calibrated.toml",
            "--measurements",
            "data/pegboard.csv",
            "--out",
            "again.toml",
        ],
        d,
    );
    assert_eq!(out.status.code(), Some(2));
    assert!(text(&out.stderr).contains("already has a rig calibration"));
}

#[test]
fn calibration_input_errors_are_clear() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    // Rotation data in one plane only: the fit refuses it and says why.
    let mut planar = String::from("t,sensor,bx,by,bz\n");
    for k in 0..200 {
        let a = k as f64 * 0.1;
        planar.push_str(&format!(
            "{},s,{:e},{:e},0\n",
            k as f64 * 0.008,
            5e-5 * a.cos(),
            5e-5 * a.sin()
        ));
    }
    std::fs::write(d.join("planar.csv"), planar).unwrap();
    expect_input_error(
        &[
            "calibrate",
            "sensor",
            "--samples",
            "planar.csv",
            "--field-magnitude",
            "0.5 G",
            "--out",
            "x.toml",
        ],
        d,
        &["planar.csv", "sensor \"s\""],
    );
    expect_input_error(
        &[
            "calibrate",
            "sensor",
            "--samples",
            "planar.csv",
            "--field-magnitude",
            "5 cm",
            "--out",
            "x.toml",
        ],
        d,
        &["field-magnitude", "length"],
    );
    expect_input_error(
        &[
            "calibrate",
            "sensor",
            "--samples",
            "planar.csv",
            "--wmm",
            "44.2,-76.5,100,2031-01-01",
            "--out",
            "x.toml",
        ],
        d,
        &["--wmm"],
    );
    // Too few peg-board positions for the parameters.
    let two = configs().join("seed-two-sensors.toml");
    std::fs::write(
        d.join("pegs.csv"),
        "x,y,z,left_bx,left_by,left_bz,right_bx,right_by,right_bz\n0,0,0.1,1e-5,1e-5,1e-4,1e-5,1e-5,1e-4\n",
    )
    .unwrap();
    expect_input_error(
        &[
            "calibrate",
            "rig",
            "--config",
            two.to_str().unwrap(),
            "--measurements",
            "pegs.csv",
            "--out",
            "r.toml",
        ],
        d,
        &["pegs.csv"],
    );
}

#[test]
fn a_bad_truth_model_is_an_input_error_naming_the_option() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    expect_input_error(
        &[
            "simulate",
            "--trials",
            "1",
            "--truth-model",
            "{ type = \"cylindr\" }",
        ],
        d,
        &[
            "--truth-model",
            "cylindr",
            "expected one of `cylinder`, `dipole`, `ring`",
        ],
    );
    expect_input_error(
        &[
            "simulate",
            "--trials",
            "1",
            "--truth-model",
            "{ type = \"cylinder\", moment = \"1 A m^2\", diameter = \"-1 in\", height = \"1 mm\" }",
        ],
        d,
        &["--truth-model", "diameter", "must be positive"],
    );
    // Nothing was written: the option is checked before any output.
    assert_eq!(std::fs::read_dir(d).unwrap().count(), 0);
}

#[test]
fn a_bad_estimator_is_an_input_error_listing_the_registered_ones() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let unknown = edited(
        d,
        "estimator.toml",
        "[tracking]",
        "[estimator]\ntype = \"ekff\"\n\n[tracking]",
    );
    expect_input_error(
        &["simulate", "--config", &unknown, "--trials", "1"],
        d,
        &[
            "estimator.toml",
            "estimator.type",
            "ekff",
            "registered estimator plugins: ekf, frame-by-frame, ukf",
            "did you mean `ekf`",
        ],
    );
    let bad_value = edited(
        d,
        "noise.toml",
        "[tracking]",
        "[estimator]\ntype = \"ukf\"\nprocess_noise.position = \"5 cm/s^0.5\"\n\n[tracking]",
    );
    // Constant velocity (the default) drives position by acceleration: m/s^1.5.
    expect_input_error(
        &["simulate", "--config", &bad_value, "--trials", "1"],
        d,
        &["noise.toml", "estimator.process_noise.position", "m/s^1.5"],
    );
    let bad_key = edited(
        d,
        "key.toml",
        "[tracking]",
        "[estimator]\ntype = \"ekf\"\ngain = 2\n\n[tracking]",
    );
    expect_input_error(&["rig", "--config", &bad_key], d, &["key.toml", "gain"]);
    let seed = configs().join("seed-two-sensors.toml");
    expect_input_error(
        &[
            "simulate",
            "--config",
            seed.to_str().unwrap(),
            "--estimator",
            "ekf,kalman",
        ],
        d,
        &["kalman", "registered estimator plugins"],
    );
}

#[test]
fn simulate_compares_estimators_on_the_same_readings() {
    let dir = tempfile::tempdir().unwrap();
    let seed = configs().join("seed-two-sensors.toml");
    let stdout = ok(
        &[
            "simulate",
            "--config",
            seed.to_str().unwrap(),
            "--trials",
            "2",
            "--estimator",
            "frame-by-frame,ekf",
            "--estimator",
            "ukf",
            "--out",
            "cmp",
        ],
        dir.path(),
    );
    for needle in [
        "RMS error mm",
        "lag ms",
        "gated",
        "frame-by-frame",
        "ekf",
        "ukf",
    ] {
        assert!(stdout.contains(needle), "{needle} missing from:\n{stdout}");
    }
    let summary = json_file(&dir.path().join("cmp/comparison.json"));
    let names: Vec<&str> = summary["estimators"]
        .as_array()
        .unwrap()
        .iter()
        .map(|e| e["estimator"].as_str().unwrap())
        .collect();
    assert_eq!(names, ["frame-by-frame", "ekf", "ukf"]);
    assert!(dir.path().join("cmp/points-ukf.csv").exists());
}
