//! # vistir
//!
//! A verification-first testbench for navigating an inspector spacecraft around an unknown
//! target satellite with visible (VIS) and thermal-infrared (TIR) cameras, after
//! *Visible/Thermal-Infrared Fusion for Navigation around an Unknown Target* (the paper in
//! `shared/paper`).
//!
//! The pipeline runs bottom-up through these modules: [`frames`] (typed poses and Lie groups) →
//! [`orbit`] (HCW, two-body + J2, Sun, eclipse) → [`scenario`] (the scenario files and their
//! ground truth) and [`imu`] (the relative accelerometer and gyro) → rendering, image processing,
//! fusion, SLAM and evaluation (later stages) → [`io`] and [`report`] (files, plots). Each stage
//! is a plain function of plain values, so each can be run and checked on its own, and each is
//! cross-checked against an independent reference tool in `tests/`.

// `!(x > 0.0)` is how the validators and solvers reject NaN together with the out-of-range
// values; the `partial_cmp` form clippy suggests says the same less plainly.
#![allow(clippy::neg_cmp_op_on_partial_ord)]
// Fixed-size lockstep loops over several arrays (`for a in 0..3` over a box's min, max and a
// ray's origin) read better indexed than zipped.
#![allow(clippy::needless_range_loop)]

pub mod camera;
pub mod eval;
pub mod features;
pub mod frames;
pub mod fusion;
pub mod geometry;
pub mod imgproc;
pub mod imu;
pub mod io;
mod num;
pub mod orbit;
pub mod render;
pub mod report;
pub mod scenario;
pub mod sensor;
pub mod slam;
pub mod thermal;

#[doc(hidden)]
pub mod testing;
