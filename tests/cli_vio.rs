//! `vistir vio` as a user meets it: the synthetic modality end to end on a few frames, and clear
//! failures on bad input (non-zero exit, a message naming the problem, no output folder).

mod common;

use common::{assert_refused, short_scenario, stderr, vistir, write};

#[test]
fn synthetic_run_writes_tum_csv_and_summary() {
    let dir = tempfile::tempdir().unwrap();
    let scenario = write(dir.path(), "short.toml", &short_scenario());
    let out = dir.path().join("out");
    let o = vistir(&[
        "vio",
        "-s",
        scenario.to_str().unwrap(),
        "--modality",
        "synthetic",
        "--frames",
        "0..8",
        "--true-imu",
        "--pixel-noise",
        "0",
        "-o",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let tum = std::fs::read_to_string(out.join("estimate.tum")).unwrap();
    let rows: Vec<&str> = tum.lines().filter(|l| !l.starts_with('#')).collect();
    assert_eq!(rows.len(), 8);
    assert!(rows[1].starts_with("10.000000 "), "{}", rows[1]);
    let csv = std::fs::read_to_string(out.join("estimate.csv")).unwrap();
    let mut lines = csv.lines();
    assert_eq!(lines.next().unwrap(), vistir_cli_header());
    let last: Vec<&str> = lines.last().unwrap().split(',').collect();
    assert_eq!(last[0], "7");
    assert_eq!(last[9], "1", "tracking_ok");
    let err_m: f64 = last[12].parse().unwrap();
    // Noise-free synthetic run: the same bound as tests/vio_synthetic.rs.
    assert!(err_m < 0.01, "position error {err_m} m");
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("vio.json")).unwrap()).unwrap();
    assert_eq!(summary["modality"], "synthetic");
    assert_eq!(summary["tracking_ok_fraction"], 1.0);
    assert!(out.join("truth.tum").is_file());
}

fn vistir_cli_header() -> &'static str {
    "frame,t,x,y,z,qx,qy,qz,qw,tracking_ok,n_inliers,n_landmarks,position_error_m,rotation_error_deg,reloc_inliers"
}

#[test]
fn unknown_modality_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("out");
    let o = vistir(&["vio", "--modality", "lidar", "-o", out.to_str().unwrap()]);
    assert_refused(&o, &out, &["lidar", "--modality"]);
}

#[test]
fn missing_images_folder_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("out");
    let missing = dir.path().join("no-such-render");
    let o = vistir(&[
        "vio",
        "--modality",
        "vis",
        "--images",
        missing.to_str().unwrap(),
        "-o",
        out.to_str().unwrap(),
    ]);
    assert_refused(&o, &out, &["--images", "no-such-render"]);
    // A folder without the frame files is refused too, naming the first missing file.
    let empty = dir.path().join("empty-render");
    std::fs::create_dir(&empty).unwrap();
    let o = vistir(&[
        "vio",
        "--modality",
        "tsifsd",
        "--frames",
        "3..5",
        "--images",
        empty.to_str().unwrap(),
        "-o",
        out.to_str().unwrap(),
    ]);
    assert_refused(&o, &out, &["000003.png"]);
}

#[test]
fn bad_frames_and_scenario_are_refused() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("out");
    let o = vistir(&[
        "vio",
        "--modality",
        "synthetic",
        "--frames",
        "5..2",
        "-o",
        out.to_str().unwrap(),
    ]);
    assert_refused(&o, &out, &["--frames"]);
    let o = vistir(&[
        "vio",
        "-s",
        "no-such-scenario",
        "--modality",
        "synthetic",
        "-o",
        out.to_str().unwrap(),
    ]);
    assert_refused(&o, &out, &["no-such-scenario"]);
}
