//! Fuzzes the OBJ + sidecar reader: the input is an OBJ text and a sidecar TOML text separated
//! by a line `%%SIDECAR%%`. Any bytes must give `Ok` or a clean error, never a panic; an accepted
//! model must write back (OBJ + sidecar) and read again to the same model.
#![no_main]

use std::path::Path;

use libfuzzer_sys::fuzz_target;
use vistir::render::obj::{canonicalize, obj_files, parse_obj};

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else { return };
    let Some((obj, side)) = text.split_once("\n%%SIDECAR%%\n") else { return };
    let (obj_name, side_name) = (Path::new("fuzz.obj"), Path::new("fuzz.toml"));
    if let Ok(mut model) = parse_obj(obj, obj_name, side, side_name) {
        canonicalize(&mut model);
        let files = obj_files(&model, "fuzz").expect("an accepted model writes");
        let mut again = parse_obj(&files.obj, obj_name, &files.toml, side_name).expect("its own files read back");
        canonicalize(&mut again);
        assert_eq!(model, again);
    }
});
