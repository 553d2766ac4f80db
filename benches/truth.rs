//! Ground-truth generation of one paper scenario: 1,661 frames and 166,001 IMU samples (two
//! RK4-propagated orbits with J2, body-frame kinematics, pointing, shadow), and the relative-IMU
//! error model over the same samples.
//!
//! Run with `cargo bench --bench truth`; `ci/bench-report` runs it together with scipy's DOP853
//! on the same propagation job (two satellites, 16,600 s, 10 Hz output) and writes the ratio.

use criterion::{Criterion, criterion_group, criterion_main};
use vistir::imu::ImuSimulator;
use vistir::orbit::{EciState, ForceModel, OrbitPropagator};
use vistir::scenario::{Scenario, generate_truth};

fn truth(c: &mut Criterion) {
    let s = Scenario::builtin("15m-range").unwrap();
    let mut group = c.benchmark_group("truth");
    group.sample_size(10);
    group.bench_function("15m-range/1661-frames", |b| {
        b.iter(|| generate_truth(&s, |_| {}).unwrap())
    });
    let imu = generate_truth(&s, |_| {}).unwrap().imu();
    group.bench_function("15m-range/imu-noise-166001", |b| {
        b.iter(|| ImuSimulator::new(s.imu.clone(), s.timing.imu_rate_hz, 1).measure_all(&imu))
    });
    // The propagation alone, as the reference does it: two satellites, 166,001 states each.
    let target = EciState::circular(6_778_000.0, 51.6f64.to_radians(), 0.0, 0.0);
    let mut inspector = target;
    inspector.r.z += 15.0;
    let prop = OrbitPropagator::new(ForceModel::TwoBodyJ2, 0.1);
    group.bench_function("orbit/rk4-j2-2sats-16600s-10hz", |b| {
        b.iter(|| {
            (
                prop.trajectory(&target, 166_000),
                prop.trajectory(&inspector, 166_000),
            )
        })
    });
    group.finish();
}

criterion_group!(benches, truth);
criterion_main!(benches);
