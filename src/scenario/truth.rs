//! Ground truth of a scenario: both orbits propagated numerically, the inspector's camera pose
//! in the target's body frame, the Sun, the Earth, the shadow, and the true relative IMU.
//!
//! **Kinematics in the body frame.** With `ρ = r_insp − r_tgt` (ECI), `R = R_target_eci(t)` and
//! the target's body rate `ω` (body axes; constant unless the body follows the Hill frame), the
//! camera's position
//! `p = R·ρ` has
//!
//! ```text
//! ṗ = R·ρ̇ − ω × p
//! p̈ = R·ρ̈ − ω̇ × p − 2 ω × ṗ − ω × (ω × p)
//! ```
//!
//! where `ρ̈` is the difference of the two satellites' modelled accelerations (exact for the
//! force model, not a finite difference).
//!
//! **Pointing.** The camera's z (boresight) is on the target's centre, `ẑ = −p/|p|`; its y
//! (image down) is minus the target's body z made orthogonal to the boresight, so the target's
//! vertical axis is vertical in the image; `x̂ = ŷ × ẑ`. Differentiating these gives the
//! camera's angular velocity in closed form: with `C = [x̂ ŷ ẑ]`, `[ω_c]× = Cᵀ·Ċ`, so
//! `ω_c = (ẑ·ẏ, x̂·ż, ŷ·ẋ)`. The pointing is singular if the boresight is along the body z;
//! generation fails with the frame index if it comes within [`MIN_POLE_ANGLE_RAD`].

use nalgebra::{Matrix3, Rotation3, Vector3 as V3};

use super::{AttitudeMode, InitialState, Scenario};
use crate::frames::{Cam, Hill, Point3, Pose, Rot3, Target, Vector3};
use crate::imu::{Accel, Gyro, ImuSample};
use crate::orbit::{
    EciState, ForceModel, HcwOrbit, OrbitPropagator, hill_from_eci, inspector_state_from_hill,
    lit_fraction, relative::hill_rate, relative::hill_rate_derivative, relative_state_hill,
    sun::sun_direction, sun::sun_position,
};

/// Closest the boresight may come to the target's body z axis before the "vertical axis up"
/// rule is ill-defined (1°).
pub const MIN_POLE_ANGLE_RAD: f64 = 0.017_453_292_519_943_295;

/// Truth at one image frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Truth {
    /// Image index, 0-based.
    pub frame: usize,
    /// Time since epoch, s.
    pub t: f64,
    pub target_from_cam: Pose<Target, Cam>,
    /// Camera velocity relative to `Target`, in `Target` axes, m/s.
    pub velocity: Vector3<Target>,
    /// Camera angular velocity relative to `Target`, in `Cam` axes, rad/s.
    pub angular_velocity: Vector3<Cam>,
    /// Unit vector towards the Sun.
    pub sun_target: Vector3<Target>,
    pub sun_cam: Vector3<Cam>,
    /// Unit vector from the target towards the Earth's centre.
    pub earth_target: Vector3<Target>,
    pub earth_cam: Vector3<Cam>,
    /// Fraction of the solar disc seen from the target (1 sunlit, 0 umbra).
    pub lit_fraction: f64,
    /// Distance between camera and target centre, m.
    pub range_m: f64,
    /// The inspector's position in the target's Hill frame, m.
    pub hill_position: Point3<Hill>,
}

/// Truth at one IMU sample (every sample, images included).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StateSample {
    pub t: f64,
    pub target_from_cam: Pose<Target, Cam>,
    pub velocity: Vector3<Target>,
    pub hill_position: Point3<Hill>,
    /// What a perfect relative IMU reads here.
    pub imu: ImuSample,
}

/// The whole truth of a scenario.
#[derive(Clone, Debug)]
pub struct TruthSeries {
    pub frames: Vec<Truth>,
    pub samples: Vec<StateSample>,
    /// IMU samples per image frame: frame `k` is sample `k·imu_per_frame`.
    pub imu_per_frame: usize,
}

impl TruthSeries {
    /// The true IMU samples.
    pub fn imu(&self) -> Vec<ImuSample> {
        self.samples.iter().map(|s| s.imu).collect()
    }
}

/// Why truth generation stopped.
#[derive(Debug, thiserror::Error)]
pub enum TruthError {
    #[error(
        "scenario `{scenario}`: at t = {t:.1} s (IMU sample {sample}) the boresight is {angle_deg:.3}° from the target's z axis; the image-vertical rule is undefined there"
    )]
    PointingSingular {
        scenario: String,
        sample: usize,
        t: f64,
        angle_deg: f64,
    },
    #[error("scenario `{scenario}`: the inspector reaches the target's centre at t = {t:.1} s")]
    Collision { scenario: String, t: f64 },
}

/// Everything about the target's body frame at one time.
struct BodyFrame {
    target_from_eci: Matrix3<f64>,
    /// Body rate relative to ECI, body axes, rad/s.
    omega: V3<f64>,
    /// Its rate of change (of the body-axis components), rad/s².
    omega_dot: V3<f64>,
}

impl BodyFrame {
    fn at(
        mode: AttitudeMode,
        epoch_frame: &Matrix3<f64>,
        rate: f64,
        t: f64,
        target: &EciState,
        force: ForceModel,
    ) -> Self {
        match mode {
            AttitudeMode::Inertial | AttitudeMode::Spin => {
                // The body turns by +rate·t about its own z: R_eci_target(t) = R_eci_target(0)·Rz(rate·t).
                let spin = Rotation3::from_axis_angle(&V3::z_axis(), rate * t);
                BodyFrame {
                    target_from_eci: spin.matrix().transpose() * epoch_frame,
                    omega: V3::new(0.0, 0.0, rate),
                    omega_dot: V3::zeros(),
                }
            }
            AttitudeMode::Lvlh => BodyFrame {
                target_from_eci: hill_from_eci(target),
                omega: hill_rate(target, &force.acceleration(&target.r)),
                omega_dot: hill_rate_derivative(target, force),
            },
        }
    }
}

/// Camera axes and their rates from the body-frame position and velocity of the camera.
fn pointing(p: &V3<f64>, v: &V3<f64>) -> (Matrix3<f64>, V3<f64>) {
    let range = p.norm();
    let z = -p / range;
    let z_dot = -(v - z * z.dot(v)) / range;
    let e = V3::z();
    let u = e - z * e.dot(&z);
    let un = u.norm();
    let u_hat = u / un;
    let u_dot = -z * e.dot(&z_dot) - z_dot * e.dot(&z);
    let y = -u_hat;
    let y_dot = -(u_dot - u_hat * u_hat.dot(&u_dot)) / un;
    let x = y.cross(&z);
    let x_dot = y_dot.cross(&z) + y.cross(&z_dot);
    let c = Matrix3::from_columns(&[x, y, z]);
    (c, V3::new(z.dot(&y_dot), x.dot(&z_dot), y.dot(&x_dot)))
}

/// Step of the propagations inside the initial-state fit, s (the fit compares positions every
/// 60 s; RK4 at 1 s is ~1e-12 m per orbit there).
const FIT_STEP_S: f64 = 1.0;

/// Target states every `every_s` seconds, `count + 1` of them, with their accelerations.
fn target_track(
    target: &EciState,
    force: ForceModel,
    every_s: f64,
    count: usize,
) -> Vec<(EciState, V3<f64>)> {
    let prop = OrbitPropagator::new(force, FIT_STEP_S);
    let per_sample = (every_s / FIT_STEP_S).round() as usize;
    std::iter::successors(Some(*target), |t| Some(prop.propagate(t, per_sample)))
        .take(count + 1)
        .map(|t| (t, force.acceleration(&t.r)))
        .collect()
}

/// Hill-frame positions, at the times of `targets` (every `every_s` seconds), of the inspector
/// started at (`rho`, `rho_dot`) relative to the first target state.
fn hill_track(
    targets: &[(EciState, V3<f64>)],
    force: ForceModel,
    rho: &V3<f64>,
    rho_dot: &V3<f64>,
    every_s: f64,
) -> Vec<V3<f64>> {
    let prop = OrbitPropagator::new(force, FIT_STEP_S);
    let per_sample = (every_s / FIT_STEP_S).round() as usize;
    let (t0, a0) = &targets[0];
    let mut insp = inspector_state_from_hill(t0, a0, rho, rho_dot);
    let mut out = Vec::with_capacity(targets.len());
    for (k, (tgt, acc)) in targets.iter().enumerate() {
        if k > 0 {
            insp = prop.propagate(&insp, per_sample);
        }
        out.push(relative_state_hill(tgt, acc, &insp).0);
    }
    out
}

/// The initial relative velocity (Hill frame, m/s) whose numerically propagated motion best
/// follows the HCW trajectory `hcw`, in least squares on the positions sampled every 60 s over
/// the run (at most its first ten orbits, which bounds the cost of long runs). Gauss–Newton on
/// the three velocity components, starting from HCW's own velocity, with forward-difference
/// Jacobians; the initial position stays the HCW one.
///
/// The difference step δ = 1e-4 m/s moves the 15 m orbit by ~5 m over the run, against ~1e-5 m
/// of accumulated RK4 round-off in a relative position, and the map is linear to far better
/// than that. Measured (15 m, flyby, 50 m): the first step is 3e-4 / 8e-5 / 1e-3 m/s, the second
/// ~1e-9 m/s — the round-off floor, worth ~5e-5 m of trajectory — so it stops below 1e-8 m/s.
pub fn fitted_initial_velocity(
    target: &EciState,
    force: ForceModel,
    n: f64,
    hcw: &HcwOrbit,
    duration_s: f64,
) -> V3<f64> {
    const EVERY_S: f64 = 60.0;
    const DELTA_M_S: f64 = 1e-4;
    const STOP_M_S: f64 = 1e-8;
    const MAX_ORBITS: f64 = 10.0;
    let duration_s = duration_s.min(MAX_ORBITS * std::f64::consts::TAU / n);
    let (rho, mut v) = hcw.state(n, 0.0);
    let count = (duration_s / EVERY_S).floor() as usize;
    let want: Vec<V3<f64>> = (0..=count)
        .map(|k| hcw.state(n, k as f64 * EVERY_S).0)
        .collect();
    // The target's motion does not depend on the inspector's: propagate it once.
    let targets = target_track(target, force, EVERY_S, count);
    let residual = |v: &V3<f64>| -> Vec<V3<f64>> {
        hill_track(&targets, force, &rho, v, EVERY_S)
            .iter()
            .zip(&want)
            .map(|(g, w)| g - w)
            .collect()
    };
    for _ in 0..4 {
        let r0 = residual(&v);
        let columns: Vec<Vec<V3<f64>>> = (0..3)
            .map(|i| {
                let mut dv = v;
                dv[i] += DELTA_M_S;
                residual(&dv)
                    .iter()
                    .zip(&r0)
                    .map(|(a, b)| (a - b) / DELTA_M_S)
                    .collect()
            })
            .collect();
        let mut normal = Matrix3::<f64>::zeros();
        let mut rhs = V3::<f64>::zeros();
        for k in 0..r0.len() {
            let jac = Matrix3::from_columns(&[columns[0][k], columns[1][k], columns[2][k]]);
            normal += jac.transpose() * jac;
            rhs -= jac.transpose() * r0[k];
        }
        let Some(step) = normal.lu().solve(&rhs) else {
            break;
        };
        v += step;
        if step.norm() < STOP_M_S {
            break;
        }
    }
    v
}

/// Propagates the scenario and returns its truth. `progress` is called with the number of IMU
/// samples done so far (every few thousand samples and at the end).
pub fn generate_truth(
    scenario: &Scenario,
    mut progress: impl FnMut(usize),
) -> Result<TruthSeries, TruthError> {
    let orbit = &scenario.target_orbit;
    let a = scenario.semi_major_axis_m();
    let (inc, raan) = (
        orbit.inclination_deg.to_radians(),
        orbit.raan_deg.to_radians(),
    );
    let force: ForceModel = orbit.force_model.into();
    let n = scenario.mean_motion();

    let mut target = EciState::circular(a, inc, raan, orbit.arg_latitude_deg.to_radians());
    let hcw = scenario.relative_orbit.hcw();
    let (rho0, mut rho_dot0) = hcw.state(n, 0.0);
    if scenario.relative_orbit.initial_state == InitialState::Fitted {
        rho_dot0 = fitted_initial_velocity(&target, force, n, &hcw, scenario.duration_s);
    }
    let mut inspector =
        inspector_state_from_hill(&target, &force.acceleration(&target.r), &rho0, &rho_dot0);

    let sun_dir = sun_direction(
        inc,
        raan,
        scenario.sun.beta_deg.to_radians(),
        scenario.sun.phase_deg.to_radians(),
    );
    let sun_pos = sun_position(&sun_dir);
    let epoch_frame = hill_from_eci(&target);
    let mode = scenario.target_attitude.mode;
    let rate = match mode {
        AttitudeMode::Spin => scenario.target_attitude.spin_rate_rad_s,
        AttitudeMode::Inertial | AttitudeMode::Lvlh => 0.0,
    };

    let timing = &scenario.timing;
    let imu_dt = 1.0 / timing.imu_rate_hz;
    let substeps = timing.substeps();
    let prop = OrbitPropagator::new(force, imu_dt / substeps as f64);
    let per_frame = timing.imu_per_image();
    let n_samples = scenario.imu_sample_count();
    let mut samples = Vec::with_capacity(n_samples);
    let mut frames = Vec::with_capacity(scenario.frame_count());

    for k in 0..n_samples {
        let t = k as f64 * imu_dt;
        if k > 0 {
            target = prop.propagate(&target, substeps);
            inspector = prop.propagate(&inspector, substeps);
        }
        let acc_t = force.acceleration(&target.r);
        let acc_i = force.acceleration(&inspector.r);
        let body = BodyFrame::at(mode, &epoch_frame, rate, t, &target, force);
        let r_te = body.target_from_eci;
        let w = body.omega;
        let rho = inspector.r - target.r;
        let p = r_te * rho;
        let v = r_te * (inspector.v - target.v) - w.cross(&p);
        let acc = r_te * (acc_i - acc_t)
            - body.omega_dot.cross(&p)
            - 2.0 * w.cross(&v)
            - w.cross(&w.cross(&p));
        let range = p.norm();
        if range < 1e-6 {
            return Err(TruthError::Collision {
                scenario: scenario.name.clone(),
                t,
            });
        }
        let pole = (p.z / range).abs().min(1.0).acos();
        if pole < MIN_POLE_ANGLE_RAD {
            return Err(TruthError::PointingSingular {
                scenario: scenario.name.clone(),
                sample: k,
                t,
                angle_deg: pole.to_degrees(),
            });
        }
        let (c, omega_cam) = pointing(&p, &v);
        let rot: Rot3<Target, Cam> = Rot3::from_matrix_unchecked(&c);
        let target_from_cam = Pose::new(rot, Point3::from_raw(p));
        let (rho_hill, _) = relative_state_hill(&target, &acc_t, &inspector);
        let velocity = Vector3::<Target>::from_raw(v);
        let imu = ImuSample {
            t,
            accel: Accel(rot.inverse() * Vector3::from_raw(acc)),
            gyro: Gyro(Vector3::from_raw(omega_cam)),
        };
        let hill_position = Point3::from_raw(rho_hill);
        samples.push(StateSample {
            t,
            target_from_cam,
            velocity,
            hill_position,
            imu,
        });

        if k % per_frame == 0 {
            let sun_target = Vector3::<Target>::from_raw(r_te * sun_dir);
            let earth_target = Vector3::<Target>::from_raw(r_te * (-target.r.normalize()));
            frames.push(Truth {
                frame: k / per_frame,
                t,
                target_from_cam,
                velocity,
                angular_velocity: imu.gyro.0,
                sun_target,
                sun_cam: rot.inverse() * sun_target,
                earth_target,
                earth_cam: rot.inverse() * earth_target,
                lit_fraction: lit_fraction(scenario.sun.shadow, &target.r, &sun_pos),
                range_m: range,
                hill_position,
            });
        }
        if k % 4096 == 0 || k + 1 == n_samples {
            progress(k + 1);
        }
    }
    Ok(TruthSeries {
        frames,
        samples,
        imu_per_frame: per_frame,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The closed-form camera rate against a central difference of the camera axes.
    #[test]
    fn pointing_rate_matches_finite_difference() {
        let p0 = V3::new(7.0, -4.0, 11.0);
        let v0 = V3::new(-0.01, 0.02, 0.004);
        let h = 1e-3;
        let (c, w) = pointing(&p0, &v0);
        let (cp, _) = pointing(&(p0 + v0 * h), &v0);
        let (cm, _) = pointing(&(p0 - v0 * h), &v0);
        let c_dot = (cp - cm) / (2.0 * h);
        let skew = c.transpose() * c_dot;
        let w_fd = V3::new(skew[(2, 1)], skew[(0, 2)], skew[(1, 0)]);
        assert!(
            (w - w_fd).norm() < 1e-9 * w.norm().max(1e-6),
            "{w} vs {w_fd}"
        );
        // Right-handed, boresight on the centre, image-down opposite the body z.
        assert!((c.determinant() - 1.0).abs() < 1e-12);
        assert!((c.column(2) + p0.normalize()).norm() < 1e-12);
        assert!(c.column(1).z < 0.0);
        assert!(c.column(0).z.abs() < 1e-12, "image x stays horizontal");
    }
}
