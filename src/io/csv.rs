//! CSV tables of the truth and the IMU, one header line and one row per sample.

use std::io::Write;

use crate::imu::ImuSample;
use crate::scenario::Truth;

/// Columns of `truth.csv`.
pub const TRUTH_HEADER: &str = "frame,t,x,y,z,qx,qy,qz,qw,vx,vy,vz,wx,wy,wz,sun_tx,sun_ty,sun_tz,sun_cx,sun_cy,sun_cz,earth_tx,earth_ty,earth_tz,earth_cx,earth_cy,earth_cz,lit_fraction,range_m,hill_x,hill_y,hill_z";

/// Writes one row per image frame: pose of the camera in `Target` (position m, quaternion
/// xyzw with w ≥ 0), velocity in `Target` (m/s), angular velocity in `Cam` (rad/s), Sun and
/// Earth unit vectors in `Target` and `Cam`, lit fraction, range (m), Hill-frame position (m).
pub fn write_truth_csv<W: Write>(out: &mut W, frames: &[Truth]) -> std::io::Result<()> {
    writeln!(out, "{TRUTH_HEADER}")?;
    for f in frames {
        let p = f.target_from_cam.translation().raw();
        let q = f.target_from_cam.rotation().quaternion();
        let s = if q.w < 0.0 { -1.0 } else { 1.0 };
        write!(
            out,
            "{},{:.6},{:.9},{:.9},{:.9}",
            f.frame, f.t, p.x, p.y, p.z
        )?;
        write!(
            out,
            ",{:.12},{:.12},{:.12},{:.12}",
            s * q.i,
            s * q.j,
            s * q.k,
            s * q.w
        )?;
        for v in [
            f.velocity.raw(),
            f.angular_velocity.raw(),
            f.sun_target.raw(),
            f.sun_cam.raw(),
            f.earth_target.raw(),
            f.earth_cam.raw(),
        ] {
            write!(out, ",{:.12e},{:.12e},{:.12e}", v.x, v.y, v.z)?;
        }
        let h = f.hill_position.raw();
        writeln!(
            out,
            ",{:.9},{:.9},{:.9},{:.9},{:.9}",
            f.lit_fraction, f.range_m, h.x, h.y, h.z
        )?;
    }
    Ok(())
}

/// Columns of `imu.csv`.
pub const IMU_HEADER: &str = "t,ax,ay,az,gx,gy,gz,ax_true,ay_true,az_true,gx_true,gy_true,gz_true";

/// Writes measured and true IMU samples side by side (accel m/s², gyro rad/s, both in `Cam`).
pub fn write_imu_csv<W: Write>(
    out: &mut W,
    measured: &[ImuSample],
    truth: &[ImuSample],
) -> std::io::Result<()> {
    assert_eq!(
        measured.len(),
        truth.len(),
        "one measurement per true sample"
    );
    writeln!(out, "{IMU_HEADER}")?;
    for (m, t) in measured.iter().zip(truth) {
        write!(out, "{:.3}", m.t)?;
        for v in [
            m.accel.0.raw(),
            m.gyro.0.raw(),
            t.accel.0.raw(),
            t.gyro.0.raw(),
        ] {
            write!(out, ",{:.12e},{:.12e},{:.12e}", v.x, v.y, v.z)?;
        }
        writeln!(out)?;
    }
    Ok(())
}
