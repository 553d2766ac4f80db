//! The command line as a user meets it: listing, showing, writing truth, and failing clearly on
//! bad input (one message naming the file and field, exit code 2, no output folder left behind).

mod common;

use common::{short_scenario, stderr, vistir, write};

/// Runs `truth` on `scenario_text` and checks the failure contract.
fn assert_bad_input(scenario_text: &str, must_mention: &[&str]) {
    let dir = tempfile::tempdir().unwrap();
    let file = write(dir.path(), "bad.toml", scenario_text);
    let out = dir.path().join("out");
    let o = vistir(&[
        "truth",
        "--scenario",
        file.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    let err = stderr(&o);
    assert_eq!(o.status.code(), Some(2), "exit code; stderr: {err}");
    assert!(err.contains("bad.toml"), "names the file: {err}");
    for m in must_mention {
        assert!(err.contains(m), "mentions `{m}`: {err}");
    }
    assert_eq!(err.trim().lines().count(), 1, "one clear message: {err}");
    assert!(!out.exists(), "no output folder on failure");
    let leftovers: Vec<_> = std::fs::read_dir(dir.path())
        .unwrap()
        .map(|e| e.unwrap().file_name())
        .collect();
    assert_eq!(
        leftovers.len(),
        1,
        "nothing but the input file is left: {leftovers:?}"
    );
}

#[test]
fn unknown_field_is_named_with_its_line() {
    let text = short_scenario().replace("hfov_deg = 31.25", "hfov_deg = 31.25\nfocal_mm = 12.0");
    let line = text
        .lines()
        .position(|l| l.starts_with("focal_mm"))
        .unwrap()
        + 1;
    assert_bad_input(
        &text,
        &["unknown field `focal_mm`", &format!("bad.toml:{line}:")],
    );
}

#[test]
fn wrong_type_is_named_with_its_line() {
    let text = short_scenario().replace("image_rate_hz = 0.1", "image_rate_hz = \"fast\"");
    let line = text
        .lines()
        .position(|l| l.starts_with("image_rate_hz"))
        .unwrap()
        + 1;
    assert_bad_input(
        &text,
        &[
            "invalid type",
            "field `timing.image_rate_hz`",
            &format!("bad.toml:{line}:"),
        ],
    );
}

#[test]
fn missing_field_is_named() {
    let text = short_scenario().replace("duration_s = 600.0\n", "");
    assert_bad_input(&text, &["missing field `duration_s`"]);
}

#[test]
fn negative_duration_is_named() {
    assert_bad_input(
        &short_scenario().replace("duration_s = 600.0", "duration_s = -5.0"),
        &["duration_s", "positive"],
    );
}

#[test]
fn bad_rate_ratio_is_named() {
    assert_bad_input(
        &short_scenario().replace("imu_rate_hz = 10.0", "imu_rate_hz = 10.05"),
        &["timing.imu_rate_hz"],
    );
}

#[test]
fn singular_pointing_is_named() {
    // Starting on the target's z axis leaves "target z up in the image" undefined.
    let text = short_scenario()
        .replace("a0_m = 7.5", "a0_m = 0.0")
        .replace("b0_m = 12.990381056766580", "b0_m = 15.0");
    assert_bad_input(&text, &["boresight", "IMU sample 0"]);
}

#[test]
fn missing_file_is_named() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("out");
    let missing = dir.path().join("nope.toml");
    let o = vistir(&[
        "truth",
        "--scenario",
        missing.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("nope.toml"), "{}", stderr(&o));
    assert!(!out.exists());
}

#[test]
fn unknown_builtin_lists_the_builtins() {
    let o = vistir(&["scenario", "show", "16m-range"]);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("15m-range-fully-lit"), "{}", stderr(&o));
}

#[test]
fn list_and_show() {
    let o = vistir(&["scenario", "list"]);
    assert!(o.status.success());
    let text = String::from_utf8(o.stdout).unwrap();
    assert_eq!(text.lines().count(), 6);
    for name in [
        "15m-range ",
        "15m-range-fully-lit",
        "15m-range-rotating-target",
        "15-25m-range",
        "50m-range",
        "flyby",
    ] {
        assert!(text.contains(name), "{name} listed");
    }
    let o = vistir(&["scenario", "show", "50m-range"]);
    assert!(o.status.success());
    let text = String::from_utf8(o.stdout).unwrap();
    let (resolved, derived) = text.split_once("# derived").unwrap();
    let back = vistir::scenario::Scenario::from_toml_str(resolved, "show output").unwrap();
    assert_eq!(
        back,
        vistir::scenario::Scenario::builtin("50m-range").unwrap(),
        "show prints a file that reads back the same"
    );
    assert!(derived.contains("frames = 1661"), "{derived}");
}

#[test]
fn truth_writes_a_complete_folder_and_never_clobbers() {
    let dir = tempfile::tempdir().unwrap();
    let file = write(dir.path(), "short.toml", &short_scenario());
    let out = dir.path().join("run");
    let args = [
        "truth",
        "--scenario",
        file.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ];
    let o = vistir(&args);
    assert!(o.status.success(), "{}", stderr(&o));
    for f in [
        "truth.tum",
        "truth.csv",
        "imu.csv",
        "scenario.toml",
        "summary.json",
        "trajectory_hill.png",
        "trajectory_hill.svg",
        "trajectory_target.png",
        "trajectory_target.svg",
        "range.png",
        "range.svg",
    ] {
        assert!(out.join(f).is_file(), "{f} written");
    }
    let tum = std::fs::read_to_string(out.join("truth.tum")).unwrap();
    let rows: Vec<&str> = tum.lines().filter(|l| !l.starts_with('#')).collect();
    assert_eq!(
        rows.len(),
        61,
        "one TUM line per image frame (0 … 600 s at 0.1 Hz)"
    );
    for row in &rows {
        let v: Vec<f64> = row.split(' ').map(|x| x.parse().unwrap()).collect();
        assert_eq!(v.len(), 8);
        let qn = (v[4] * v[4] + v[5] * v[5] + v[6] * v[6] + v[7] * v[7]).sqrt();
        assert!((qn - 1.0).abs() < 1e-9);
        let range = (v[1] * v[1] + v[2] * v[2] + v[3] * v[3]).sqrt();
        assert!((range - 15.0).abs() < 0.5);
    }
    let csv = std::fs::read_to_string(out.join("truth.csv")).unwrap();
    assert!(csv.starts_with("frame,t,x,y,z,qx,qy,qz,qw,"));
    assert!(csv.lines().next().unwrap().contains("lit_fraction") && csv.contains("range_m"));
    assert_eq!(csv.lines().count(), 62);
    let imu = std::fs::read_to_string(out.join("imu.csv")).unwrap();
    assert_eq!(imu.lines().count(), 6002, "header + 6,001 samples at 10 Hz");
    let png = image::open(out.join("trajectory_hill.png"))
        .unwrap()
        .to_rgb8();
    let non_white = png.pixels().filter(|p| p.0 != [255, 255, 255]).count();
    assert!(non_white > 5000, "the plot has content ({non_white} px)");

    // A second run must not touch the existing folder…
    std::fs::write(out.join("notes.txt"), "mine").unwrap();
    let o = vistir(&args);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("already exists"), "{}", stderr(&o));
    assert_eq!(
        std::fs::read_to_string(out.join("notes.txt")).unwrap(),
        "mine"
    );
    // …and a failing run with --overwrite leaves it as it was.
    let bad = write(
        dir.path(),
        "bad.toml",
        &short_scenario().replace("duration_s = 600.0", "duration_s = 0.0"),
    );
    let o = vistir(&[
        "truth",
        "--scenario",
        bad.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--overwrite",
    ]);
    assert_eq!(o.status.code(), Some(2));
    assert_eq!(
        std::fs::read_to_string(out.join("notes.txt")).unwrap(),
        "mine"
    );
    // Same inputs, same outputs.
    let again = dir.path().join("run2");
    let o = vistir(&[
        "truth",
        "--scenario",
        file.to_str().unwrap(),
        "--out",
        again.to_str().unwrap(),
        "--no-plots",
    ]);
    assert!(o.status.success());
    for f in ["truth.tum", "truth.csv", "imu.csv"] {
        assert_eq!(
            std::fs::read(out.join(f)).unwrap(),
            std::fs::read(again.join(f)).unwrap(),
            "{f} deterministic"
        );
    }
}
