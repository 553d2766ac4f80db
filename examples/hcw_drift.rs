use vistir::scenario::{Scenario, generate_truth};
fn main() {
    let name = std::env::args().nth(1).unwrap_or("15m-range".into());
    let mut s = Scenario::builtin(&name).unwrap();
    s.duration_s = 16650.0;
    let n = s.mean_motion();
    let hcw = s.relative_orbit.hcw();
    let truth = generate_truth(&s, |_| {}).unwrap();
    for f in truth.frames.iter().step_by(111) {
        let d = f.hill_position.raw() - hcw.state(n, f.t).0;
        println!(
            "t={:7.0} range={:.3} d=({:+.4},{:+.4},{:+.4})",
            f.t, f.range_m, d.x, d.y, d.z
        );
    }
}
