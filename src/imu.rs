//! The relative IMU: accelerometer and gyro of the inspector *relative to the target's body
//! frame*, expressed in the camera frame (the IMU frame is the camera frame here).
//!
//! The paper gives its SLAM an "IMU" whose inertial frame is the target body: the accelerometer
//! reads the camera's acceleration as seen in `Target` (so there is no gravity, g = 0), the gyro
//! reads the camera's angular velocity relative to `Target`. Both come from the ground truth plus
//! errors with the paper's table (its Table 4):
//!
//! | | accelerometer | gyro |
//! |---|---|---|
//! | noise density `N` | 0 | 1e-6 rad/s/√Hz |
//! | bias instability `B` | 1e-5 m/s² | 1e-6 rad/s |
//! | random walk `K` | 0 | 1e-6 rad/s·√Hz |
//!
//! **Noise model**, per axis, at sample rate `f_s` (`Δt = 1/f_s`), with independent standard
//! normal draws `w`:
//!
//! * white noise `σ = N·√f_s` per sample;
//! * bias instability as a first-order Gauss–Markov (AR(1)) process
//!   `b_k = c·b_{k−1} + B·w_k`, `b_0 = 0`, pole `c = 0.5` by default: the classic filter of
//!   MATLAB's `imuSensor` (numerator 1, denominator [1, −0.5]), which the paper used to make its
//!   data. Its stationary standard deviation is `B/√(1−c²)`;
//! * random walk `r_k = r_{k−1} + K·√Δt·w_k`, `r_0 = 0` (K in units·√Hz = units/√s).
//!
//! The measurement is truth + white + b + r. Each sample draws all 18 normals in a fixed order
//! whether or not a term is zero, so changing one parameter never reshuffles another's noise.
//!
//! The accelerometer's error then grows, doubly integrated, like a velocity random walk: the
//! AR(1) bias has the two-sided spectral density `S = Δt·B²/(1−c)²` at low frequency, so the
//! position error's standard deviation per axis is `√(S/3)·t^{3/2}`: ≈ 93 m per axis (≈ 160 m
//! in 3-D) after 24 h for the paper's table at 10 Hz — the "hundreds of metres over 24 hours" of
//! the paper's reference (Vallado 2006). `tests/imu.rs` measures it.

use nalgebra::Vector3 as NaVector3;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};
use serde::{Deserialize, Serialize};

use crate::frames::{Cam, Point3, Pose, Rot3, Target, Vector3};

/// Accelerometer reading: the camera's acceleration relative to `Target`, in `Cam` axes, m/s².
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Accel(pub Vector3<Cam>);

/// Gyro reading: the camera's angular velocity relative to `Target`, in `Cam` axes, rad/s.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Gyro(pub Vector3<Cam>);

/// One IMU sample.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ImuSample {
    /// Time since the scenario epoch, s.
    pub t: f64,
    pub accel: Accel,
    pub gyro: Gyro,
}

/// The error table of the relative IMU (see the module doc for the model).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ImuNoiseParams {
    /// Accelerometer white-noise density, m/s²/√Hz.
    pub accel_noise_density_m_s2_per_sqrt_hz: f64,
    /// Accelerometer bias instability (AR(1) driving σ), m/s².
    pub accel_bias_instability_m_s2: f64,
    /// Accelerometer bias random walk, m/s²·√Hz.
    pub accel_random_walk_m_s2_sqrt_hz: f64,
    /// Gyro white-noise density (angle random walk), rad/s/√Hz.
    pub gyro_noise_density_rad_s_per_sqrt_hz: f64,
    /// Gyro bias instability (AR(1) driving σ), rad/s.
    pub gyro_bias_instability_rad_s: f64,
    /// Gyro bias random walk (rate random walk), rad/s·√Hz.
    pub gyro_random_walk_rad_s_sqrt_hz: f64,
    /// Pole `c` of the AR(1) bias-instability filter per sample, in [0, 1).
    pub bias_instability_pole: f64,
}

impl Default for ImuNoiseParams {
    /// The paper's table.
    fn default() -> Self {
        Self {
            accel_noise_density_m_s2_per_sqrt_hz: 0.0,
            accel_bias_instability_m_s2: 1e-5,
            accel_random_walk_m_s2_sqrt_hz: 0.0,
            gyro_noise_density_rad_s_per_sqrt_hz: 1e-6,
            gyro_bias_instability_rad_s: 1e-6,
            gyro_random_walk_rad_s_sqrt_hz: 1e-6,
            bias_instability_pole: 0.5,
        }
    }
}

impl ImuNoiseParams {
    /// All error terms zero: the IMU reads the truth.
    pub fn noise_free() -> Self {
        Self {
            accel_noise_density_m_s2_per_sqrt_hz: 0.0,
            accel_bias_instability_m_s2: 0.0,
            accel_random_walk_m_s2_sqrt_hz: 0.0,
            gyro_noise_density_rad_s_per_sqrt_hz: 0.0,
            gyro_bias_instability_rad_s: 0.0,
            gyro_random_walk_rad_s_sqrt_hz: 0.0,
            bias_instability_pole: 0.5,
        }
    }

    /// Checks ranges; on failure returns the field name and the reason.
    pub fn validate(&self) -> Result<(), (String, String)> {
        for (field, v) in [
            (
                "accel_noise_density_m_s2_per_sqrt_hz",
                self.accel_noise_density_m_s2_per_sqrt_hz,
            ),
            (
                "accel_bias_instability_m_s2",
                self.accel_bias_instability_m_s2,
            ),
            (
                "accel_random_walk_m_s2_sqrt_hz",
                self.accel_random_walk_m_s2_sqrt_hz,
            ),
            (
                "gyro_noise_density_rad_s_per_sqrt_hz",
                self.gyro_noise_density_rad_s_per_sqrt_hz,
            ),
            (
                "gyro_bias_instability_rad_s",
                self.gyro_bias_instability_rad_s,
            ),
            (
                "gyro_random_walk_rad_s_sqrt_hz",
                self.gyro_random_walk_rad_s_sqrt_hz,
            ),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return Err((
                    field.into(),
                    format!("must be a finite number ≥ 0, got {v}"),
                ));
            }
        }
        let c = self.bias_instability_pole;
        if !(0.0..1.0).contains(&c) {
            return Err((
                "bias_instability_pole".into(),
                format!("must be in [0, 1), got {c}"),
            ));
        }
        Ok(())
    }
}

/// Per-axis error state of one sensor.
#[derive(Clone, Copy, Default)]
struct SensorErrors {
    instability: NaVector3<f64>,
    random_walk: NaVector3<f64>,
}

/// Adds the error model to true IMU samples, deterministically from `seed`.
pub struct ImuSimulator {
    params: ImuNoiseParams,
    rate_hz: f64,
    rng: ChaCha8Rng,
    accel: SensorErrors,
    gyro: SensorErrors,
}

impl ImuSimulator {
    pub fn new(params: ImuNoiseParams, rate_hz: f64, seed: u64) -> Self {
        Self {
            params,
            rate_hz,
            rng: ChaCha8Rng::seed_from_u64(seed),
            accel: SensorErrors::default(),
            gyro: SensorErrors::default(),
        }
    }

    fn normal3(&mut self) -> NaVector3<f64> {
        let mut draw = || -> f64 { StandardNormal.sample(&mut self.rng) };
        NaVector3::new(draw(), draw(), draw())
    }

    /// Error of one sensor for the next sample: white + bias instability + random walk.
    fn next_error(
        &mut self,
        density: f64,
        instability: f64,
        walk: f64,
        which_gyro: bool,
    ) -> NaVector3<f64> {
        let (white_w, bi_w, rw_w) = (self.normal3(), self.normal3(), self.normal3());
        let c = self.params.bias_instability_pole;
        let dt = 1.0 / self.rate_hz;
        let state = if which_gyro {
            &mut self.gyro
        } else {
            &mut self.accel
        };
        state.instability = state.instability * c + bi_w * instability;
        state.random_walk += rw_w * (walk * dt.sqrt());
        white_w * (density * self.rate_hz.sqrt()) + state.instability + state.random_walk
    }

    /// The measurement for one true sample.
    pub fn measure(&mut self, truth: &ImuSample) -> ImuSample {
        let p = self.params.clone();
        let ea = self.next_error(
            p.accel_noise_density_m_s2_per_sqrt_hz,
            p.accel_bias_instability_m_s2,
            p.accel_random_walk_m_s2_sqrt_hz,
            false,
        );
        let eg = self.next_error(
            p.gyro_noise_density_rad_s_per_sqrt_hz,
            p.gyro_bias_instability_rad_s,
            p.gyro_random_walk_rad_s_sqrt_hz,
            true,
        );
        ImuSample {
            t: truth.t,
            accel: Accel(truth.accel.0 + Vector3::from_raw(ea)),
            gyro: Gyro(truth.gyro.0 + Vector3::from_raw(eg)),
        }
    }

    /// Measurements for a whole series of true samples.
    pub fn measure_all(&mut self, truth: &[ImuSample]) -> Vec<ImuSample> {
        truth.iter().map(|s| self.measure(s)).collect()
    }
}

/// A pose and velocity dead-reckoned from IMU samples.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct NavState {
    pub target_from_cam: Pose<Target, Cam>,
    /// Camera velocity relative to `Target`, in `Target` axes, m/s.
    pub velocity: Vector3<Target>,
}

/// Integrates IMU samples from `start` (at `samples[0].t`) with the trapezoidal rule on the
/// angular rate and acceleration (exact for rates and accelerations linear in time between
/// samples); returns one state per sample. No gravity: the IMU is relative to `Target`.
pub fn dead_reckon(start: NavState, samples: &[ImuSample]) -> Vec<NavState> {
    let mut out = Vec::with_capacity(samples.len());
    out.push(start);
    let mut rot = start.target_from_cam.rotation();
    let mut pos = start.target_from_cam.translation().to_vector();
    let mut vel = start.velocity;
    for pair in samples.windows(2) {
        let (s0, s1) = (&pair[0], &pair[1]);
        let dt = s1.t - s0.t;
        let omega = (s0.gyro.0 + s1.gyro.0) * 0.5;
        let rot1 = rot * Rot3::<Cam, Cam>::exp(&(omega * dt).raw());
        let a0 = rot * s0.accel.0;
        let a1 = rot1 * s1.accel.0;
        pos = pos + vel * dt + (a0 * 2.0 + a1) * (dt * dt / 6.0);
        vel += (a0 + a1) * (0.5 * dt);
        rot = rot1;
        out.push(NavState {
            target_from_cam: Pose::new(rot, Point3::from_raw(pos.raw())),
            velocity: vel,
        });
    }
    out
}
