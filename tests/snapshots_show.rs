//! Regression snapshot (insta) of `vistir scenario show` for each built-in scenario: every
//! resolved value and every derived one (period, frame counts, intrinsics, eclipse fraction).
//! A change here is a change of what the paper scenarios mean; review it, then accept with
//! `cargo insta review` (or `INSTA_UPDATE=always`). The snapshots live in
//! `golden/regression/scenario_show/`.

use std::process::Command;

#[test]
fn scenario_show_is_stable() {
    for (name, _) in vistir::scenario::BUILTIN {
        let out = Command::new(env!("CARGO_BIN_EXE_vistir"))
            .args(["scenario", "show", name])
            .output()
            .unwrap();
        assert!(out.status.success());
        let text = String::from_utf8(out.stdout).unwrap();
        insta::with_settings!({ snapshot_path => "../golden/regression/scenario_show", prepend_module_to_snapshot => false }, {
            insta::assert_snapshot!(format!("show_{name}"), text);
        });
    }
}
