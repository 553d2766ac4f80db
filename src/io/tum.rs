//! TUM trajectory files: one pose per line, `t x y z qx qy qz qw` (the format evo reads with
//! `evo_ape tum`). The pose is `T_world_sensor`: position of the sensor in the world frame and
//! the Hamilton quaternion rotating sensor vectors into the world.

use std::io::Write;

use crate::frames::{Frame, Pose};

/// Writes `(t, world_from_sensor)` pairs. Positions with 9 decimals (nm), quaternions with 12,
/// times with 6 (µs); the quaternion's sign is chosen with `qw ≥ 0`.
pub fn write_tum<W: Write, World: Frame, Sensor: Frame>(
    out: &mut W,
    poses: impl IntoIterator<Item = (f64, Pose<World, Sensor>)>,
) -> std::io::Result<()> {
    writeln!(
        out,
        "# timestamp tx ty tz qx qy qz qw  ({} from {})",
        World::NAME,
        Sensor::NAME
    )?;
    for (t, pose) in poses {
        let p = pose.translation().raw();
        let q = pose.rotation().quaternion();
        let s = if q.w < 0.0 { -1.0 } else { 1.0 };
        writeln!(
            out,
            "{t:.6} {:.9} {:.9} {:.9} {:.12} {:.12} {:.12} {:.12}",
            p.x,
            p.y,
            p.z,
            s * q.i,
            s * q.j,
            s * q.k,
            s * q.w
        )?;
    }
    Ok(())
}
