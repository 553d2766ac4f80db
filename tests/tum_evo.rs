//! Differential test: evo reads vistir's `truth.tum` (as `evo_ape tum` would) and gets back the
//! same timestamps, positions and orientations, and the same path length.
//!
//! Tolerances are the file's printed precision: positions with 9 decimals (0.5 nm rounding),
//! quaternions with 12 (0.5e-12), times with 6. Path length is summed over 61 segments of
//! rounded positions: 1e-7 m.

mod common;

use vistir::io::tum::write_tum;
use vistir::scenario::{Scenario, generate_truth};

const POSITION_TOL_M: f64 = 1e-9;
const QUATERNION_TOL: f64 = 1e-12;
const TIME_TOL_S: f64 = 1e-6;
const PATH_LENGTH_TOL_M: f64 = 1e-7;

#[test]
fn evo_reads_our_tum_file() {
    let mut s = Scenario::builtin("15m-range-rotating-target").unwrap();
    s.duration_s = 600.0;
    let truth = generate_truth(&s, |_| {}).unwrap();
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("truth.tum");
    let mut f = std::fs::File::create(&path).unwrap();
    write_tum(
        &mut f,
        truth.frames.iter().map(|t| (t.t, t.target_from_cam)),
    )
    .unwrap();
    drop(f);

    let out = common::require_reference!("evo_read_tum.py", serde_json::json!({ "path": path }));
    assert_eq!(out["poses"].as_u64().unwrap() as usize, truth.frames.len());
    let floats = |v: &serde_json::Value| -> Vec<f64> {
        v.as_array()
            .unwrap()
            .iter()
            .map(|x| x.as_f64().unwrap())
            .collect()
    };
    let mut length = 0.0;
    for (k, frame) in truth.frames.iter().enumerate() {
        let t = out["timestamps"][k].as_f64().unwrap();
        assert!(
            (t - frame.t).abs() < TIME_TOL_S,
            "frame {k}: t {t} vs {}",
            frame.t
        );
        let p = floats(&out["positions_xyz"][k]);
        let ours = frame.target_from_cam.translation().raw();
        let dp = (nalgebra::Vector3::new(p[0], p[1], p[2]) - ours).norm();
        assert!(
            dp < POSITION_TOL_M,
            "frame {k}: position differs by {dp:e} m"
        );
        let q = floats(&out["orientations_quat_wxyz"][k]);
        let theirs = nalgebra::UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(
            q[0], q[1], q[2], q[3],
        ));
        let angle = theirs.angle_to(&frame.target_from_cam.rotation().quaternion());
        assert!(
            angle < 2.0 * QUATERNION_TOL,
            "frame {k}: rotation differs by {angle:e} rad"
        );
        if k > 0 {
            length += (ours - truth.frames[k - 1].target_from_cam.translation().raw()).norm();
        }
    }
    let evo_length = out["path_length_m"].as_f64().unwrap();
    eprintln!(
        "evo {}: {} poses, path length {evo_length:.9} m (vistir {length:.9} m)",
        out["version"], out["poses"]
    );
    assert!((evo_length - length).abs() < PATH_LENGTH_TOL_M);
}
