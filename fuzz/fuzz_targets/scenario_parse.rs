//! Fuzzes the scenario parser and validator: any bytes must give `Ok` or a clean error, never a
//! panic, and an accepted scenario must survive a round trip through its own TOML.
#![no_main]

use libfuzzer_sys::fuzz_target;
use vistir::scenario::Scenario;

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else { return };
    if let Ok(s) = Scenario::from_toml_str(text, "fuzz") {
        let back = toml::to_string(&s).expect("a valid scenario serialises");
        let again = Scenario::from_toml_str(&back, "fuzz-roundtrip").expect("its own TOML reads back");
        assert_eq!(s, again);
        let _ = s.derived();
    }
});
