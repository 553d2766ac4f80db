//! The procedural CloudSat-like target and OBJ targets: the mesh conventions (closed, outward,
//! no slivers), the stated dimensions, determinism, the materials' SPECS §10 values, the OBJ
//! round trip, the loader's error messages and the `vistir target` commands.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use vistir::render::obj::{ObjError, canonicalize, load_obj, load_obj_with_sidecar, write_obj};
use vistir::render::target::{
    BUS_SIZE_M, CLOUDSAT_BOUNDS_M, CloudsatOptions, DISH_DIAMETER_M, DISH_FOCAL_LENGTH_M,
    check_solids, cloudsat, cloudsat_with,
};
use vistir::render::{Material, TargetModel};

/// Triangle budget of the default model (renderer and thermal model cost scale with it).
const MAX_TRIANGLES: usize = 30_000;
/// The dish's rim diameter must match CloudSat's antenna to a centimetre.
const DISH_DIAMETER_TOL_M: f64 = 0.01;

fn part_index(model: &TargetModel, name: &str) -> usize {
    model
        .parts
        .iter()
        .position(|p| p.name == name)
        .unwrap_or_else(|| panic!("no part {name}"))
}

fn material<'a>(model: &'a TargetModel, name: &str) -> &'a Material {
    model
        .materials
        .iter()
        .find(|m| m.name == name)
        .unwrap_or_else(|| panic!("no material {name}"))
}

/// Vertices used by the triangles of the parts `parts`.
fn part_vertices(model: &TargetModel, parts: &[usize]) -> Vec<[f64; 3]> {
    let mut used = vec![false; model.mesh.positions.len()];
    for t in &model.mesh.triangles {
        if parts.contains(&(t.part as usize)) {
            for v in t.v {
                used[v as usize] = true;
            }
        }
    }
    model
        .mesh
        .positions
        .iter()
        .zip(used)
        .filter(|(_, u)| *u)
        .map(|(p, _)| p.map(f64::from))
        .collect()
}

fn bounds(points: &[[f64; 3]]) -> ([f64; 3], [f64; 3]) {
    points.iter().fold(
        ([f64::INFINITY; 3], [f64::NEG_INFINITY; 3]),
        |(lo, hi), p| {
            (
                [0, 1, 2].map(|k| lo[k].min(p[k])),
                [0, 1, 2].map(|k| hi[k].max(p[k])),
            )
        },
    )
}

#[test]
fn every_part_is_a_closed_outward_solid() {
    let model = cloudsat();
    let checks = check_solids(&model);
    for s in &checks {
        println!(
            "{:<16} {:>6} triangles, {} bad edges, {} degenerate, volume {:.5} m³, area {:.3} m²",
            s.name, s.triangles, s.bad_edges, s.degenerate_triangles, s.signed_volume_m3, s.area_m2
        );
    }
    for s in &checks {
        if s.name == "bus_core" {
            assert_eq!(s.triangles, 0, "the core is a node without a surface");
            continue;
        }
        assert!(s.triangles > 0, "{} has no triangles", s.name);
        assert_eq!(s.bad_edges, 0, "{}: open or misoriented edges", s.name);
        assert_eq!(s.degenerate_triangles, 0, "{}: slivers", s.name);
        assert!(s.signed_volume_m3 > 0.0, "{}: inward normals", s.name);
        assert!(s.is_solid());
    }
    let total: usize = checks.iter().map(|s| s.triangles).sum();
    println!(
        "total {total} triangles, {} vertices, {} parts, {} materials",
        model.mesh.positions.len(),
        model.parts.len(),
        model.materials.len()
    );
    assert_eq!(total, model.mesh.triangles.len());
    assert!(total <= MAX_TRIANGLES, "{total} triangles");
    // Every material is used and every index is in range.
    for (k, m) in model.materials.iter().enumerate() {
        let n = model
            .mesh
            .triangles
            .iter()
            .filter(|t| t.material as usize == k)
            .count();
        assert!(n > 0, "material {} unused", m.name);
    }
}

#[test]
fn the_checker_sees_holes_flips_and_slivers() {
    let good = load_obj(&fixture("two_boxes.obj")).unwrap();
    assert!(check_solids(&good).iter().all(|s| s.is_solid()));
    let box_a = part_index(&good, "box_a");
    let first = good
        .mesh
        .triangles
        .iter()
        .position(|t| t.part as usize == box_a)
        .unwrap();

    let mut open = good.clone();
    open.mesh.triangles.remove(first);
    let s = &check_solids(&open)[box_a];
    println!("one triangle removed: {} bad edges", s.bad_edges);
    assert_eq!(s.bad_edges, 3);

    let mut flipped = good.clone();
    flipped.mesh.triangles[first].v.swap(1, 2);
    let s = &check_solids(&flipped)[box_a];
    println!("one triangle flipped: {} bad edges", s.bad_edges);
    assert_eq!(s.bad_edges, 3);

    let mut inside_out = good.clone();
    for t in &mut inside_out.mesh.triangles {
        t.v.swap(1, 2);
    }
    let s = &check_solids(&inside_out)[box_a];
    println!("all flipped: volume {} m³", s.signed_volume_m3);
    assert!(s.bad_edges == 0 && s.signed_volume_m3 < 0.0 && !s.is_solid());

    let mut sliver = good.clone();
    let t = sliver.mesh.triangles[first];
    sliver.mesh.positions[t.v[2] as usize] = sliver.mesh.positions[t.v[1] as usize];
    assert!(check_solids(&sliver)[box_a].degenerate_triangles > 0);
}

#[test]
fn dimensions_match_cloudsat() {
    let options = CloudsatOptions::default();
    let model = cloudsat();
    let mli: Vec<usize> = ["mli_px", "mli_mx", "mli_py", "mli_my", "mli_pz", "mli_mz"]
        .iter()
        .map(|n| part_index(&model, n))
        .collect();
    let (lo, hi) = bounds(&part_vertices(&model, &mli));
    let size = [0, 1, 2].map(|k| hi[k] - lo[k]);
    let slack = 2.0 * (options.crinkle_m + options.pillow_m);
    println!("bus blankets: {size:?} m (nominal {BUS_SIZE_M:?}, crinkle allowance {slack} m)");
    for k in 0..3 {
        // The blanket edges sit on the nominal box; crinkle only pushes interior vertices.
        assert!(
            size[k] >= BUS_SIZE_M[k] - 1e-5 && size[k] <= BUS_SIZE_M[k] + slack,
            "axis {k}: {} m",
            size[k]
        );
        assert!((hi[k] + lo[k]).abs() < slack, "bus centred on the origin");
    }

    let dish = part_index(&model, "dish");
    let pts = part_vertices(&model, &[dish]);
    let rim: Vec<&[f64; 3]> = pts
        .iter()
        .filter(|p| p[0].hypot(p[1]) > 0.45 * DISH_DIAMETER_M)
        .collect();
    let mut diameter: f64 = 0.0;
    for a in &rim {
        for b in &rim {
            diameter = diameter.max((a[0] - b[0]).hypot(a[1] - b[1]));
        }
    }
    println!("dish rim diameter {diameter:.5} m (CloudSat {DISH_DIAMETER_M} m)");
    assert!((diameter - DISH_DIAMETER_M).abs() <= DISH_DIAMETER_TOL_M);

    // The concave side is a paraboloid z = z0 + r²/(4f) with the feed's mouth at its focus.
    let top = pts
        .iter()
        .filter(|p| p[0].hypot(p[1]) < 1e-6)
        .map(|p| p[2])
        .fold(f64::NEG_INFINITY, f64::max);
    let edge = rim
        .iter()
        .map(|p| (p[0].hypot(p[1]), p[2]))
        .fold((0.0, 0.0), |a, b| {
            if b.0 > a.0 || (b.0 == a.0 && b.1 > a.1) {
                b
            } else {
                a
            }
        });
    let focal = edge.0 * edge.0 / (4.0 * (edge.1 - top));
    let feed = part_index(&model, "feed");
    let feed_low = part_vertices(&model, &[feed])
        .iter()
        .filter(|p| p[0].hypot(p[1]) < 0.1)
        .map(|p| p[2])
        .fold(f64::INFINITY, f64::min);
    println!(
        "dish f = {focal:.4} m, f/D = {:.3}; feed mouth at {:.4} m above the vertex",
        focal / diameter,
        feed_low - top
    );
    assert!((focal - DISH_FOCAL_LENGTH_M).abs() < 1e-3);
    assert!((0.25..=0.6).contains(&(focal / diameter)), "plausible f/D");
    assert!((feed_low - top - focal).abs() < 1e-3, "feed at the focus");
    assert!(top > 0.5 * BUS_SIZE_M[2], "the dish sits on top (+z)");

    // Wings extend along ±y with their cells facing +x.
    for (name, sign) in [("wing_py", 1.0), ("wing_my", -1.0)] {
        let (wlo, whi) = bounds(&part_vertices(&model, &[part_index(&model, name)]));
        println!("{name}: {wlo:?} … {whi:?}");
        let far = if sign > 0.0 { whi[1] } else { -wlo[1] };
        assert!(far > 2.0, "{name} reaches {far} m");
    }
    let cell = model
        .materials
        .iter()
        .position(|m| m.name == "gaas_cell")
        .unwrap();
    for (i, t) in model.mesh.triangles.iter().enumerate() {
        if t.material as usize == cell {
            assert!(model.mesh.normal(i).x > 0.999, "cells face +x");
        }
    }
}

#[test]
fn model_stays_within_its_stated_extent() {
    let (lo, hi) = CLOUDSAT_BOUNDS_M;
    for (seed, options) in [
        (1, CloudsatOptions::default()),
        (
            2,
            CloudsatOptions {
                crinkle_m: 0.008,
                pillow_m: 0.002,
                mli_cell_m: 0.05,
                ..Default::default()
            },
        ),
    ] {
        let model = cloudsat_with(seed, &options).unwrap();
        let (blo, bhi) = model.mesh.bounds().unwrap();
        println!("seed {seed}: {blo:?} … {bhi:?} m");
        for k in 0..3 {
            assert!(f64::from(blo[k]) >= lo[k] && f64::from(bhi[k]) <= hi[k]);
        }
    }
    // A 25° camera 15 m away sees a field 2·15·tan(12.5°) wide; the model fits in it.
    let field = 2.0 * 15.0 * 12.5f64.to_radians().tan();
    let half = lo.iter().chain(&hi).fold(0.0f64, |m, v| m.max(v.abs()));
    println!("field at 15 m: {field:.3} m; largest half extent {half} m");
    assert!(2.0 * half <= field);
}

#[test]
fn deterministic_and_the_seed_moves_only_the_crinkle() {
    let options = CloudsatOptions::default();
    let a = cloudsat_with(7, &options).unwrap();
    assert_eq!(
        a,
        cloudsat_with(7, &options).unwrap(),
        "same seed, same model"
    );
    let b = cloudsat_with(8, &options).unwrap();
    assert_eq!(a.mesh.triangles, b.mesh.triangles);
    assert_eq!(
        (&a.materials, &a.parts, &a.links),
        (&b.materials, &b.parts, &b.links)
    );
    assert_eq!(a.mesh.positions.len(), b.mesh.positions.len());
    let mut part_of = vec![u16::MAX; a.mesh.positions.len()];
    for t in &a.mesh.triangles {
        for v in t.v {
            part_of[v as usize] = t.part;
        }
    }
    let mut moved = 0;
    let mut largest: f64 = 0.0;
    for (k, (p, q)) in a.mesh.positions.iter().zip(&b.mesh.positions).enumerate() {
        if p == q {
            continue;
        }
        moved += 1;
        let name = &a.parts[part_of[k] as usize].name;
        assert!(name.starts_with("mli_"), "vertex {k} of {name} moved");
        let d: Vec<f64> = (0..3).map(|i| f64::from(q[i]) - f64::from(p[i])).collect();
        let along: Vec<usize> = (0..3).filter(|&i| d[i] != 0.0).collect();
        assert_eq!(
            along.len(),
            1,
            "vertex {k} moved off its face normal: {d:?}"
        );
        largest = largest.max(d[along[0]].abs());
    }
    println!(
        "seed 7 vs 8: {moved} of {} vertices moved, at most {largest:.4} m",
        a.mesh.positions.len()
    );
    assert!(moved > 1000);
    assert!(largest <= 2.0 * options.crinkle_m + 1e-6);
    assert!(
        cloudsat_with(
            1,
            &CloudsatOptions {
                crinkle_m: 0.02,
                ..options
            }
        )
        .is_err()
    );
}

#[test]
fn materials_match_specs_and_conserve_energy() {
    let model = cloudsat();
    // SPECS §10 (α, ε).
    for (name, alpha, eps) in [
        ("mli_kapton", 0.40, 0.63),
        ("mli_aluminium", 0.14, 0.05),
        ("silver_fep", 0.08, 0.78),
        ("black_paint", 0.95, 0.90),
        ("gaas_cell", 0.88, 0.80),
        ("polished_al", 0.24, 0.08),
        ("al_tape", 0.24, 0.08),
        ("kapton_film", 0.40, 0.63),
    ] {
        let m = material(&model, name);
        assert_eq!(
            (m.thermal.absorptivity, m.thermal.emissivity),
            (alpha, eps),
            "{name}"
        );
    }
    let white = material(&model, "white_paint").thermal;
    assert!(
        (0.12..=0.26).contains(&white.absorptivity) && (0.83..=0.90).contains(&white.emissivity)
    );
    for m in &model.materials {
        let v = m.vis;
        let reflected = v.diffuse + v.specular;
        println!(
            "{:<14} α {:.2} ε {:.2}  diffuse {:.3} + specular {:.3} = {:.3} ≤ 1 − α = {:.3}, roughness {:.2}",
            m.name,
            m.thermal.absorptivity,
            m.thermal.emissivity,
            v.diffuse,
            v.specular,
            reflected,
            1.0 - m.thermal.absorptivity,
            v.roughness
        );
        assert!(
            reflected <= 1.0 - m.thermal.absorptivity + 1e-12,
            "{}",
            m.name
        );
        assert!(v.roughness > 0.0 && v.roughness <= 1.0);
    }
    // The looks the issue asks for: shiny crinkled MLI, glassy cells, diffuse white paint.
    let mli = material(&model, "mli_kapton").vis;
    assert!(mli.specular > mli.diffuse && (0.1..=0.4).contains(&mli.roughness));
    let cell = material(&model, "gaas_cell").vis;
    assert!(cell.diffuse + cell.specular < 0.12 && cell.roughness < 0.05);
    let paint = material(&model, "white_paint").vis;
    assert!(paint.diffuse > 10.0 * paint.specular);
    let tape = material(&model, "al_tape").vis;
    assert_ne!(tape, mli, "seams look different from the blanket");
}

#[test]
fn thermal_parts_are_plausible() {
    let model = cloudsat();
    let core = &model.parts[part_index(&model, "bus_core")];
    let power: f64 = model.parts.iter().map(|p| p.internal_power_w).sum();
    println!(
        "core {} J/K, {} W; total internal power {power} W",
        core.heat_capacity_j_per_k, core.internal_power_w
    );
    assert!((1e5..=5e5).contains(&core.heat_capacity_j_per_k));
    assert!((200.0..=300.0).contains(&core.internal_power_w));
    for p in &model.parts {
        assert!(p.heat_capacity_j_per_k > 0.0 && p.internal_power_w >= 0.0);
    }
    // Every part with a surface is connected to the core through the links.
    let mut reached = vec![false; model.parts.len()];
    reached[part_index(&model, "bus_core")] = true;
    for _ in 0..model.parts.len() {
        for l in &model.links {
            if reached[l.a] || reached[l.b] {
                reached[l.a] = true;
                reached[l.b] = true;
            }
        }
    }
    assert!(reached.iter().all(|r| *r), "thermal network is connected");
    for l in &model.links {
        println!(
            "{} – {}: {} W/K",
            model.parts[l.a].name, model.parts[l.b].name, l.conductance_w_per_k
        );
        assert!(l.conductance_w_per_k > 0.0 && l.a != l.b);
    }
    let mli_g = model
        .links
        .iter()
        .find(|l| model.parts[l.b].name == "mli_pz")
        .unwrap()
        .conductance_w_per_k;
    let rad_g = model
        .links
        .iter()
        .find(|l| model.parts[l.b].name == "radiator_px")
        .unwrap()
        .conductance_w_per_k;
    assert!(
        rad_g > 20.0 * mli_g,
        "radiators strongly, blankets weakly linked"
    );
}

fn fixture(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/data/targets")
        .join(name)
}

#[test]
fn obj_round_trip_is_exact() {
    let model = cloudsat();
    let dir = tempfile::tempdir().unwrap();
    write_obj(&model, dir.path(), "cloudsat").unwrap();
    let mut names: Vec<String> = std::fs::read_dir(dir.path())
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    names.sort();
    assert_eq!(names, ["cloudsat.mtl", "cloudsat.obj", "cloudsat.toml"]);
    let back = load_obj(&dir.path().join("cloudsat.obj")).unwrap();
    let bits = |m: &TargetModel| -> Vec<[u32; 3]> {
        m.mesh
            .positions
            .iter()
            .map(|p| p.map(f32::to_bits))
            .collect()
    };
    assert_eq!(bits(&model), bits(&back), "positions bit-exact");
    assert_eq!(model.mesh.triangles, back.mesh.triangles);
    assert_eq!(model, back);
    println!(
        "round trip: {} vertices, {} triangles, {} parts, {} links identical",
        back.mesh.positions.len(),
        back.mesh.triangles.len(),
        back.parts.len(),
        back.links.len()
    );

    // The fixture: quads and a group are read, the order becomes canonical, and writing it
    // reproduces the same model.
    let two = load_obj(&fixture("two_boxes.obj")).unwrap();
    assert_eq!(two.name, "two-boxes");
    assert_eq!(two.mesh.triangles.len(), 12 + 4);
    assert_eq!(two.mesh.positions.len(), 8 + 4);
    assert_eq!(two.parts.len(), 3);
    assert_eq!(two.links.len(), 2);
    assert_eq!(two.emission_texture.scale_m, 0.5);
    let paint = two
        .materials
        .iter()
        .position(|m| m.name == "paint")
        .unwrap();
    let box_a = part_index(&two, "box_a");
    let top: Vec<usize> = (0..two.mesh.triangles.len())
        .filter(|&i| {
            let t = two.mesh.triangles[i];
            t.material as usize == paint && t.part as usize == box_a
        })
        .collect();
    assert_eq!(top.len(), 2);
    assert!(top.iter().all(|&i| two.mesh.normal(i).z > 0.999));
    let mut again = two.clone();
    canonicalize(&mut again);
    assert_eq!(again, two, "loaded models are canonical");
    let dir2 = tempfile::tempdir().unwrap();
    write_obj(&two, dir2.path(), "t").unwrap();
    assert_eq!(load_obj(&dir2.path().join("t.obj")).unwrap(), two);
}

/// Copies the fixture into a temporary folder with `edit_obj` and `edit_toml` applied, loads
/// it, and returns the error's message.
fn load_error(edit_obj: &dyn Fn(String) -> String, edit_toml: &dyn Fn(String) -> String) -> String {
    let dir = tempfile::tempdir().unwrap();
    let obj = dir.path().join("bad.obj");
    let side = dir.path().join("bad.toml");
    let read = |n| std::fs::read_to_string(fixture(n)).unwrap();
    std::fs::write(&obj, edit_obj(read("two_boxes.obj"))).unwrap();
    std::fs::write(&side, edit_toml(read("two_boxes.toml"))).unwrap();
    let err: ObjError = load_obj_with_sidecar(&obj, &side).unwrap_err();
    let msg = err.to_string();
    println!("{msg}");
    msg
}

fn same(s: String) -> String {
    s
}

#[test]
fn bad_targets_are_named() {
    let msg = load_error(&|s| s.replace("f 9 12 11", "f 9 12 x"), &same);
    assert!(msg.contains("bad.obj") && msg.contains("does not parse") && msg.contains("face"));

    let msg = load_error(&|s| s.replace("f 9 12 11", "f 9 12 99"), &same);
    assert!(msg.contains("bad.obj") && msg.contains("out of bounds"));

    let msg = load_error(&|s| s.replace("usemtl paint", "usemtl pain"), &same);
    let line = 1 + read_fixture("two_boxes.obj")
        .lines()
        .position(|l| l == "usemtl paint")
        .unwrap();
    assert!(
        msg.contains(&format!("bad.obj:{line}:"))
            && msg.contains("`pain`")
            && msg.contains("bad.toml"),
        "{msg}"
    );

    let msg = load_error(&|s| s + "o stray\nusemtl mli\nf 1 2 3\n", &same);
    assert!(msg.contains("bad.obj") && msg.contains("`stray`") && msg.contains("no [[part]]"));

    let msg = load_error(&|s| s.replace("usemtl mli\n", ""), &same);
    assert!(msg.contains("bad.obj") && msg.contains("`box_a`") && msg.contains("usemtl"));

    let msg = load_error(&same, &|s| s.replacen("b = \"mount\"", "b = \"mounty\"", 1));
    assert!(msg.contains("bad.toml") && msg.contains("link[1].b") && msg.contains("`mounty`"));

    let msg = load_error(&same, &|s| {
        s.replace("objects = [\"tetra\"]", "objects = [\"tetra\", \"ghost\"]")
    });
    assert!(
        msg.contains("bad.toml") && msg.contains("part.mount.objects") && msg.contains("`ghost`")
    );

    let msg = load_error(&same, &|s| {
        s.replace("objects = []", "objects = [\"tetra\"]")
    });
    assert!(
        msg.contains("bad.toml") && msg.contains("part.mount.objects") && msg.contains("already")
    );

    let msg = load_error(&same, &|s| {
        s.replace(
            "heat_capacity_j_per_k = 600.0",
            "heat_capacity_j_per_k = -600.0",
        )
    });
    assert!(
        msg.contains("bad.toml")
            && msg.contains("part.box_a.heat_capacity_j_per_k")
            && msg.contains("-600")
    );

    let msg = load_error(&same, &|s| {
        s.replace("internal_power_w = 2.5", "internal_power_w = -2.5")
    });
    assert!(msg.contains("part.mount.internal_power_w"));

    let msg = load_error(&same, &|s| s.replace("diffuse = 0.75", "diffuse = nan"));
    assert!(
        msg.contains("bad.toml")
            && msg.contains("material.paint.vis.diffuse")
            && msg.contains("NaN")
    );

    let msg = load_error(&same, &|s| {
        s.replace("emissivity = 0.63", "emissivity = inf")
    });
    assert!(msg.contains("material.mli.thermal.emissivity"));

    let msg = load_error(&same, &|s| {
        s.replace("conductance_w_per_k = 1.5", "conductance_w_per_k = -1.5")
    });
    assert!(msg.contains("link[1].conductance_w_per_k"));

    let msg = load_error(&same, &|s| s.replace("scale_m = 0.5", "scale_m = 0.0"));
    assert!(msg.contains("emission_texture.scale_m"));

    let text = read_fixture("two_boxes.toml");
    let line = 1 + text
        .lines()
        .position(|l| l.starts_with("heat_capacity_j_per_k = 600.0"))
        .unwrap();
    let msg = load_error(&same, &|s| {
        s.replace(
            "heat_capacity_j_per_k = 600.0",
            "heat_capacity_j_per_k = 600.0\nmass_kg = 3.0",
        )
    });
    assert!(
        msg.contains(&format!("bad.toml:{}:", line + 1)) && msg.contains("unknown field `mass_kg`"),
        "{msg}"
    );

    // A missing sidecar names the file it looked for.
    let dir = tempfile::tempdir().unwrap();
    let obj = dir.path().join("lonely.obj");
    std::fs::copy(fixture("two_boxes.obj"), &obj).unwrap();
    let msg = load_obj(&obj).unwrap_err().to_string();
    println!("{msg}");
    assert!(msg.contains("lonely.toml"));
}

fn read_fixture(name: &str) -> String {
    std::fs::read_to_string(fixture(name)).unwrap()
}

#[test]
fn writer_refuses_models_it_could_not_read_back() {
    let dir = tempfile::tempdir().unwrap();
    let mut model = load_obj(&fixture("two_boxes.obj")).unwrap();
    model.parts[1].name = "box a ".into();
    let msg = write_obj(&model, dir.path(), "t").unwrap_err().to_string();
    println!("{msg}");
    assert!(msg.contains("part[1].name"));
    assert_eq!(
        std::fs::read_dir(dir.path()).unwrap().count(),
        0,
        "nothing written"
    );
}

fn vistir(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_vistir"))
        .args(args)
        .output()
        .expect("run vistir")
}

#[test]
fn cli_exports_and_shows_targets() {
    let root = tempfile::tempdir().unwrap();
    let out = root.path().join("cloudsat");
    let o = vistir(&["target", "export", "--out", out.to_str().unwrap()]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    for f in ["cloudsat.obj", "cloudsat.mtl", "cloudsat.toml"] {
        assert!(out.join(f).is_file(), "{f}");
    }
    assert_eq!(load_obj(&out.join("cloudsat.obj")).unwrap(), cloudsat());

    let again = vistir(&["target", "export", "--out", out.to_str().unwrap()]);
    assert_eq!(
        again.status.code(),
        Some(2),
        "existing folder without --overwrite"
    );
    let replaced = vistir(&[
        "target",
        "export",
        "--out",
        out.to_str().unwrap(),
        "--overwrite",
    ]);
    assert!(replaced.status.success());
    assert_eq!(
        std::fs::read_dir(root.path()).unwrap().count(),
        1,
        "no staging left"
    );

    let show = vistir(&["target", "show"]);
    let text = String::from_utf8_lossy(&show.stdout);
    println!("{text}");
    let model = cloudsat();
    assert!(show.status.success());
    assert!(text.contains(&format!("{} triangles", model.mesh.triangles.len())));
    assert!(text.contains("16 parts") && text.contains("9 materials") && text.contains("bounds:"));
    assert!(!text.contains("NOT A CLOSED"));

    let show = vistir(&["target", "show", fixture("two_boxes.obj").to_str().unwrap()]);
    let text = String::from_utf8_lossy(&show.stdout);
    assert!(show.status.success());
    assert!(
        text.contains("target two-boxes: 16 triangles, 12 vertices, 3 parts, 2 materials, 2 links"),
        "{text}"
    );

    let missing = root.path().join("nope.obj");
    let bad = vistir(&["target", "show", missing.to_str().unwrap()]);
    let err = String::from_utf8_lossy(&bad.stderr);
    assert_eq!(bad.status.code(), Some(2), "{err}");
    assert!(
        err.contains("nope.obj") && err.trim().lines().count() == 1,
        "{err}"
    );
}

#[test]
fn blanket_crinkle_tilts_the_facets() {
    // The VIS camera tracks the blankets through facets tilted by the crinkle: measure the tilt
    // of every Kapton triangle from its face's axis.
    let model = cloudsat();
    let kapton = model
        .materials
        .iter()
        .position(|m| m.name == "mli_kapton")
        .unwrap();
    let tilts: Vec<f64> = (0..model.mesh.triangles.len())
        .filter(|&i| model.mesh.triangles[i].material as usize == kapton)
        .filter(|&i| {
            model.parts[model.mesh.triangles[i].part as usize]
                .name
                .starts_with("mli_")
        })
        .map(|i| {
            let n = model.mesh.normal(i);
            let axis = n.abs().max();
            axis.clamp(-1.0, 1.0).acos().to_degrees()
        })
        .collect();
    let rms = (tilts.iter().map(|t| t * t).sum::<f64>() / tilts.len() as f64).sqrt();
    let max = tilts.iter().copied().fold(0.0, f64::max);
    let flat = tilts.iter().filter(|&&t| t < 0.5).count();
    println!(
        "{} blanket facets: RMS tilt {rms:.2}°, max {max:.2}°, {flat} within 0.5° of flat",
        tilts.len()
    );
    assert!((1.5..=10.0).contains(&rms), "RMS tilt {rms}°");
    assert!(max < 20.0);
    assert!(flat < tilts.len() / 4, "most facets are tilted");
}
