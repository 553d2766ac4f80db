//! The fuzz target's seed corpus as an ordinary test: `ok_*` files parse, `bad_*` files are
//! rejected, nothing panics, and accepted scenarios round-trip through their own TOML (the same
//! property the fuzz target checks).

use vistir::scenario::Scenario;

/// The seed files of fuzz target `target`, by name, in name order.
fn seeds(target: &str) -> Vec<(String, std::path::PathBuf)> {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("fuzz/corpus")
        .join(target);
    let mut entries: Vec<_> = std::fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .map(|p| (p.file_name().unwrap().to_string_lossy().into_owned(), p))
        .collect();
    entries.sort();
    entries
}

#[test]
fn seed_corpus_behaves() {
    let (mut ok, mut bad) = (0, 0);
    for (name, path) in seeds("scenario_parse") {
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

/// The `obj_parse` target's seeds: an OBJ and its sidecar split at a `%%SIDECAR%%` line.
#[test]
fn obj_seed_corpus_behaves() {
    use std::path::Path;
    use vistir::render::obj::{canonicalize, obj_files, parse_obj};
    let (mut ok, mut bad) = (0, 0);
    for (name, path) in seeds("obj_parse") {
        let text = std::fs::read_to_string(&path).unwrap();
        let (obj, side) = text
            .split_once("\n%%SIDECAR%%\n")
            .expect("a %%SIDECAR%% line");
        let (on, sn) = (Path::new("seed.obj"), Path::new("seed.toml"));
        let result = std::panic::catch_unwind(|| parse_obj(obj, on, side, sn))
            .unwrap_or_else(|_| panic!("{name}: the parser panicked"));
        if name.starts_with("ok_") {
            let mut m = result.unwrap_or_else(|e| panic!("{name} must parse: {e}"));
            canonicalize(&mut m);
            let files = obj_files(&m, "seed").unwrap();
            let mut back = parse_obj(&files.obj, on, &files.toml, sn).unwrap();
            canonicalize(&mut back);
            assert_eq!(m, back, "{name} round-trips");
            ok += 1;
        } else {
            let e = result.expect_err(&format!("{name} must be rejected"));
            assert!(
                e.to_string().contains("seed."),
                "{name}: the error names a file: {e}"
            );
            bad += 1;
        }
    }
    assert!(ok >= 1 && bad >= 1, "corpus present ({ok} ok, {bad} bad)");
}
