//! The fuzz target's seed corpus as an ordinary test: `ok_*` files parse, `bad_*` files are
//! rejected, nothing panics, and accepted scenarios round-trip through their own TOML (the same
//! property the fuzz target checks).

use vistir::scenario::Scenario;

#[test]
fn seed_corpus_behaves() {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("fuzz/corpus/scenario_parse");
    let mut entries: Vec<_> = std::fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .collect();
    entries.sort();
    let (mut ok, mut bad) = (0, 0);
    for path in entries {
        let name = path.file_name().unwrap().to_string_lossy().into_owned();
        let bytes = std::fs::read(&path).unwrap();
        let text = String::from_utf8_lossy(&bytes);
        let result = std::panic::catch_unwind(|| Scenario::from_toml_str(&text, &name));
        let result = result.unwrap_or_else(|_| panic!("{name}: the parser panicked"));
        if name.starts_with("ok_") {
            let s = result.unwrap_or_else(|e| panic!("{name} must parse: {e}"));
            let back = Scenario::from_toml_str(&toml::to_string(&s).unwrap(), "roundtrip").unwrap();
            assert_eq!(s, back, "{name} round-trips");
            ok += 1;
        } else if name.starts_with("bad_") {
            let e = result.expect_err(&format!("{name} must be rejected"));
            assert!(
                e.to_string().contains(&name),
                "{name}: the error names its origin: {e}"
            );
            bad += 1;
        } else {
            panic!("{name}: corpus files are named ok_* or bad_*");
        }
    }
    assert!(ok >= 7 && bad >= 10, "corpus present ({ok} ok, {bad} bad)");
}
