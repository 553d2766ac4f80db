//! A target from a Wavefront OBJ file plus a TOML sidecar, and the same files written back.
//!
//! The OBJ (read with `tobj`) gives the geometry: its objects (`o`) or groups (`g`) are gathered
//! into thermal parts and its `usemtl` names pick materials. The sidecar `NAME.toml` beside
//! `NAME.obj` is the only source of optics and thermal data; the `.mtl` file is never read (it
//! exists for viewers such as Blender). The format, with an example, is in `targets/README.md`:
//!
//! ```toml
//! name = "my-target"
//! emission_texture = { amplitude_k = 1.5, scale_m = 0.3 }    # optional, this is the default
//!
//! [[material]]                      # one per `usemtl` name (unused ones are allowed)
//! name = "mli"
//! vis = { diffuse = 0.15, specular = 0.40, roughness = 0.25 }
//! thermal = { absorptivity = 0.40, emissivity = 0.63 }
//!
//! [[part]]                          # every OBJ object in exactly one part
//! name = "bus"
//! objects = ["bus_top", "bus_side"] # may be empty: a node with no surface
//! heat_capacity_j_per_k = 2.5e5
//! internal_power_w = 240.0          # optional, default 0
//!
//! [[link]]
//! a = "bus"
//! b = "array"
//! conductance_w_per_k = 0.3
//! ```
//!
//! Loading checks everything it reads and fails on the first problem with the file and the
//! field or name at fault; it never returns a partial model. Faces are triangulated as fans;
//! points and lines are ignored; normals and texture coordinates are dropped (shading is flat).
//!
//! **Canonical form.** Vertices are welded within each part by exact position, then numbered in
//! order of first use with the triangles sorted by part and material (stable), see
//! [`canonicalize`]. The
//! procedural model is built in this form, so writing it and loading it back gives an equal
//! [`TargetModel`]: positions are printed with Rust's shortest round-trip `f32` formatting and
//! the sidecar's numbers with shortest round-trip `f64` formatting.

use std::collections::HashMap;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use super::mesh::{EmissionTexture, Link, Material, Mesh, Part, TargetModel, Triangle};
use super::target::DEFAULT_EMISSION_TEXTURE;

/// Why a target could not be read or written. Each names the file and the field or name.
#[derive(Debug, thiserror::Error)]
pub enum ObjError {
    #[error("{}: {source}", path.display())]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("{}: OBJ does not parse: {message} (tobj)", path.display())]
    ObjParse { path: PathBuf, message: String },
    #[error("{}{}: {message}", path.display(), location(*line, *column))]
    SidecarParse {
        path: PathBuf,
        line: Option<usize>,
        column: Option<usize>,
        message: String,
    },
    #[error("{}: field `{field}`: {reason}", path.display())]
    Invalid {
        path: PathBuf,
        field: String,
        reason: String,
    },
    #[error("{}:{line}: material `{name}` (usemtl) has no [[material]] in {}", obj.display(), sidecar.display())]
    UnknownMaterial {
        obj: PathBuf,
        sidecar: PathBuf,
        line: usize,
        name: String,
    },
    #[error("{}: object `{object}` has faces before any usemtl", obj.display())]
    NoMaterial { obj: PathBuf, object: String },
    #[error("{}: object `{object}` is in no [[part]] of {}", obj.display(), sidecar.display())]
    UnassignedObject {
        obj: PathBuf,
        sidecar: PathBuf,
        object: String,
    },
    #[error("{}: field `part.{part}.objects`: `{object}` is not an object with faces in {}", sidecar.display(), obj.display())]
    MissingObject {
        obj: PathBuf,
        sidecar: PathBuf,
        part: String,
        object: String,
    },
}

fn location(line: Option<usize>, column: Option<usize>) -> String {
    match (line, column) {
        (Some(l), Some(c)) => format!(":{l}:{c}"),
        (Some(l), None) => format!(":{l}"),
        _ => String::new(),
    }
}

/// The sidecar file as written on disk.
#[derive(Debug, serde::Deserialize)]
#[serde(deny_unknown_fields)]
struct Sidecar {
    name: String,
    #[serde(default)]
    emission_texture: Option<EmissionTexture>,
    #[serde(default, rename = "material")]
    materials: Vec<Material>,
    #[serde(default, rename = "part")]
    parts: Vec<SidecarPart>,
    #[serde(default, rename = "link")]
    links: Vec<SidecarLink>,
}

#[derive(Debug, serde::Deserialize)]
#[serde(deny_unknown_fields)]
struct SidecarPart {
    name: String,
    /// OBJ objects or groups (`o`/`g` names) whose faces make this part.
    objects: Vec<String>,
    heat_capacity_j_per_k: f64,
    #[serde(default)]
    internal_power_w: f64,
}

#[derive(Debug, serde::Deserialize)]
#[serde(deny_unknown_fields)]
struct SidecarLink {
    a: String,
    b: String,
    conductance_w_per_k: f64,
}

/// The sidecar beside an OBJ file: `NAME.obj` → `NAME.toml`.
pub fn sidecar_path(obj: &Path) -> PathBuf {
    obj.with_extension("toml")
}

/// Loads `NAME.obj` with the sidecar `NAME.toml` beside it.
pub fn load_obj(obj: &Path) -> Result<TargetModel, ObjError> {
    load_obj_with_sidecar(obj, &sidecar_path(obj))
}

/// Loads an OBJ file with the sidecar at `sidecar`.
pub fn load_obj_with_sidecar(obj: &Path, sidecar: &Path) -> Result<TargetModel, ObjError> {
    let read = |path: &Path| {
        std::fs::read_to_string(path).map_err(|source| ObjError::Io {
            path: path.to_path_buf(),
            source,
        })
    };
    let obj_text = read(obj)?;
    let side_text = read(sidecar)?;
    parse_obj(&obj_text, obj, &side_text, sidecar)
}

/// Parses an OBJ text and its sidecar text; `obj` and `sidecar` are the names errors give
/// (no file is read). What [`load_obj_with_sidecar`] does after reading the two files, and what
/// the fuzz target `obj_parse` drives.
pub fn parse_obj(
    obj_text: &str,
    obj: &Path,
    side_text: &str,
    sidecar: &Path,
) -> Result<TargetModel, ObjError> {
    let side: Sidecar = toml::from_str(side_text).map_err(|e| {
        let (line, column) = e.span().map_or((None, None), |span| {
            let before = &side_text[..span.start.min(side_text.len())];
            let line = before.matches('\n').count() + 1;
            let column = before.len() - before.rfind('\n').map_or(0, |i| i + 1) + 1;
            (Some(line), Some(column))
        });
        ObjError::SidecarParse {
            path: sidecar.to_path_buf(),
            line,
            column,
            message: e.message().trim().to_string(),
        }
    })?;
    let invalid = |field: String, reason: String| ObjError::Invalid {
        path: sidecar.to_path_buf(),
        field,
        reason,
    };

    let materials = side.materials;
    let emission_texture = side.emission_texture.unwrap_or(DEFAULT_EMISSION_TEXTURE);
    let parts: Vec<Part> = side
        .parts
        .iter()
        .map(|p| Part {
            name: p.name.clone(),
            heat_capacity_j_per_k: p.heat_capacity_j_per_k,
            internal_power_w: p.internal_power_w,
        })
        .collect();
    let part_index: HashMap<&str, usize> = parts
        .iter()
        .enumerate()
        .map(|(i, p)| (p.name.as_str(), i))
        .collect();
    let mut links = Vec::with_capacity(side.links.len());
    for (i, l) in side.links.iter().enumerate() {
        let end = |field: &str, name: &str| {
            part_index.get(name).copied().ok_or_else(|| {
                invalid(
                    format!("link[{i}].{field}"),
                    format!("no [[part]] named `{name}`"),
                )
            })
        };
        links.push(Link {
            a: end("a", &l.a)?,
            b: end("b", &l.b)?,
            conductance_w_per_k: l.conductance_w_per_k,
        });
    }
    check_values(
        &side.name,
        &materials,
        &parts,
        &links,
        &emission_texture,
        &|field, reason| invalid(field, reason),
    )?;

    // Which part each object belongs to.
    let mut object_part: HashMap<&str, usize> = HashMap::new();
    for (i, p) in side.parts.iter().enumerate() {
        for o in &p.objects {
            if let Some(&other) = object_part.get(o.as_str()) {
                return Err(invalid(
                    format!("part.{}.objects", p.name),
                    format!("object `{o}` is already in part `{}`", parts[other].name),
                ));
            }
            object_part.insert(o, i);
        }
    }

    // tobj keeps a `usemtl` name only if an MTL file defines it, and the sidecar, not the MTL,
    // is what vistir reads: so hand tobj an MTL listing exactly the names the OBJ uses.
    let mut used: Vec<(String, usize)> = Vec::new();
    for (k, line) in obj_text.lines().enumerate() {
        if line.split_whitespace().next() == Some("usemtl") {
            // The same extraction as tobj's.
            let name = line.split_once(' ').map_or("", |(_, rest)| rest).trim();
            if !name.is_empty() && !used.iter().any(|(n, _)| n == name) {
                used.push((name.to_string(), k + 1));
            }
        }
    }
    let material_index: HashMap<&str, usize> = materials
        .iter()
        .enumerate()
        .map(|(i, m)| (m.name.as_str(), i))
        .collect();
    let mut used_index = Vec::with_capacity(used.len());
    for (name, line) in &used {
        let &i = material_index
            .get(name.as_str())
            .ok_or_else(|| ObjError::UnknownMaterial {
                obj: obj.to_path_buf(),
                sidecar: sidecar.to_path_buf(),
                line: *line,
                name: name.clone(),
            })?;
        used_index.push(i);
    }
    const SENTINEL: &str = "\u{1}vistir-usemtl-names";
    let synthetic_mtl: String = used.iter().map(|(n, _)| format!("newmtl {n}\n")).collect();
    let input = format!("mtllib {SENTINEL}\n{obj_text}");
    // tobj's optional features add fields; the rest stay at their defaults.
    #[allow(clippy::needless_update)]
    let options = tobj::LoadOptions {
        triangulate: true,
        single_index: false,
        ignore_points: true,
        ignore_lines: true,
        ..Default::default()
    };
    let (models, _) = tobj::load_obj_buf(&mut std::io::Cursor::new(input), &options, |p| {
        if p == Path::new(SENTINEL) {
            tobj::load_mtl_buf(&mut synthetic_mtl.as_bytes())
        } else {
            tobj::load_mtl_buf(&mut &b""[..])
        }
    })
    .map_err(|e| ObjError::ObjParse {
        path: obj.to_path_buf(),
        message: e.to_string(),
    })?;

    let mut mesh = Mesh::default();
    let mut with_faces: Vec<&str> = Vec::new();
    for m in models.iter().filter(|m| !m.mesh.indices.is_empty()) {
        let &part = object_part
            .get(m.name.as_str())
            .ok_or_else(|| ObjError::UnassignedObject {
                obj: obj.to_path_buf(),
                sidecar: sidecar.to_path_buf(),
                object: m.name.clone(),
            })?;
        let material = m
            .mesh
            .material_id
            .and_then(|k| used_index.get(k).copied())
            .ok_or_else(|| ObjError::NoMaterial {
                obj: obj.to_path_buf(),
                object: m.name.clone(),
            })?;
        with_faces.push(&m.name);
        let p = &m.mesh.positions;
        for t in m.mesh.indices.chunks_exact(3) {
            let v = [t[0], t[1], t[2]].map(|k| {
                let k = 3 * k as usize;
                mesh.positions.push([p[k], p[k + 1], p[k + 2]]);
                (mesh.positions.len() - 1) as u32
            });
            mesh.triangles.push(Triangle {
                v,
                material: material as u16,
                part: part as u16,
            });
        }
    }
    for p in &side.parts {
        if let Some(o) = p.objects.iter().find(|o| !with_faces.contains(&o.as_str())) {
            return Err(ObjError::MissingObject {
                obj: obj.to_path_buf(),
                sidecar: sidecar.to_path_buf(),
                part: p.name.clone(),
                object: o.clone(),
            });
        }
    }
    if mesh.positions.len() > u32::MAX as usize {
        return Err(invalid(
            "objects".into(),
            format!("{} triangle corners exceed u32", mesh.positions.len()),
        ));
    }
    let mut model = TargetModel {
        name: side.name,
        mesh,
        materials,
        parts,
        links,
        emission_texture,
    };
    canonicalize(&mut model);
    Ok(model)
}

/// Checks names and numbers, shared by the loader and the writer so that every file written
/// can be read back.
fn check_values(
    name: &str,
    materials: &[Material],
    parts: &[Part],
    links: &[Link],
    texture: &EmissionTexture,
    invalid: &dyn Fn(String, String) -> ObjError,
) -> Result<(), ObjError> {
    // A name must survive an OBJ line (`o NAME`, `usemtl NAME`), which tobj trims.
    let bad_name = |n: &str| n.is_empty() || n.trim() != n || n.chars().any(char::is_control);
    // The model's name also heads the OBJ and MTL files in a comment line: a line break in it
    // would write lines of its own there (found by the `obj_parse` fuzz target).
    if bad_name(name) {
        return Err(invalid(
            "name".into(),
            format!(
                "`{}` must be non-empty, without control characters (line breaks) or surrounding spaces",
                name.escape_debug()
            ),
        ));
    }
    // What a number may be: [0, 1], (0, 1], > 0 or ≥ 0, and always finite.
    #[derive(Clone, Copy)]
    enum Kind {
        Fraction,
        Roughness,
        Positive,
        NonNegative,
    }
    use Kind::*;
    let check = |field: String, v: f64, kind: Kind| {
        let (ok, want) = match kind {
            Fraction => ((0.0..=1.0).contains(&v), "in [0, 1]"),
            Roughness => (v > 0.0 && v <= 1.0, "in (0, 1]"),
            Positive => (v > 0.0, "a positive number"),
            NonNegative => (v >= 0.0, "a non-negative number"),
        };
        if ok && v.is_finite() {
            Ok(())
        } else {
            Err(invalid(field, format!("must be {want}, got {v}")))
        }
    };
    check(
        "emission_texture.amplitude_k".into(),
        texture.amplitude_k,
        NonNegative,
    )?;
    check("emission_texture.scale_m".into(), texture.scale_m, Positive)?;
    if materials.len() > u16::MAX as usize || parts.len() > u16::MAX as usize {
        return Err(invalid(
            "material".into(),
            "at most 65535 materials and parts".into(),
        ));
    }
    for (i, m) in materials.iter().enumerate() {
        if bad_name(&m.name) {
            return Err(invalid(
                format!("material[{i}].name"),
                format!(
                    "`{}` must be non-empty, without control characters or surrounding spaces",
                    m.name
                ),
            ));
        }
        if materials[..i].iter().any(|o| o.name == m.name) {
            return Err(invalid(
                format!("material.{}.name", m.name),
                "appears twice".into(),
            ));
        }
        let f = |k: &str| format!("material.{}.{k}", m.name);
        check(f("vis.diffuse"), m.vis.diffuse, Fraction)?;
        check(f("vis.specular"), m.vis.specular, Fraction)?;
        check(f("vis.roughness"), m.vis.roughness, Roughness)?;
        check(f("thermal.absorptivity"), m.thermal.absorptivity, Fraction)?;
        check(f("thermal.emissivity"), m.thermal.emissivity, Fraction)?;
    }
    for (i, p) in parts.iter().enumerate() {
        if bad_name(&p.name) {
            return Err(invalid(
                format!("part[{i}].name"),
                format!(
                    "`{}` must be non-empty, without control characters or surrounding spaces",
                    p.name
                ),
            ));
        }
        if parts[..i].iter().any(|o| o.name == p.name) {
            return Err(invalid(
                format!("part.{}.name", p.name),
                "appears twice".into(),
            ));
        }
        let f = |k: &str| format!("part.{}.{k}", p.name);
        check(
            f("heat_capacity_j_per_k"),
            p.heat_capacity_j_per_k,
            Positive,
        )?;
        check(f("internal_power_w"), p.internal_power_w, NonNegative)?;
    }
    for (i, l) in links.iter().enumerate() {
        for (end, k) in [("a", l.a), ("b", l.b)] {
            if k >= parts.len() {
                return Err(invalid(
                    format!("link[{i}].{end}"),
                    format!("part index {k} out of range"),
                ));
            }
        }
        if l.a == l.b {
            return Err(invalid(
                format!("link[{i}].b"),
                format!("links part `{}` to itself", parts[l.a].name),
            ));
        }
        check(
            format!("link[{i}].conductance_w_per_k"),
            l.conductance_w_per_k,
            NonNegative,
        )?;
    }
    Ok(())
}

/// Puts a model in the form the OBJ loader returns: triangles sorted by part, then material
/// (stable, so one `o` and one `usemtl` run each when written), vertices
/// welded within each part by exact position (−0 taken as 0) and numbered in order of first
/// use; vertices no triangle uses are dropped, and a vertex two parts share is split.
pub fn canonicalize(model: &mut TargetModel) {
    let mesh = &mut model.mesh;
    mesh.triangles.sort_by_key(|t| (t.part, t.material));
    let mut index: HashMap<(u16, [u32; 3]), u32> = HashMap::new();
    let mut positions = Vec::new();
    for t in &mut mesh.triangles {
        for v in &mut t.v {
            let p = mesh.positions[*v as usize].map(|c| c + 0.0);
            *v = *index
                .entry((t.part, p.map(f32::to_bits)))
                .or_insert_with(|| {
                    positions.push(p);
                    (positions.len() - 1) as u32
                });
        }
    }
    mesh.positions = positions;
}

/// The three files of a target: geometry, viewer materials, sidecar.
#[derive(Clone, Debug, PartialEq)]
pub struct ObjFiles {
    pub obj: String,
    pub mtl: String,
    pub toml: String,
}

/// Formats a model as `STEM.obj` (one `o` per part with faces, a `usemtl` per material run),
/// `STEM.mtl` (Kd = the VIS diffuse reflectance, Ks/Ns from the specular lobe, for viewers)
/// and `STEM.toml` (the sidecar). `origin` names the model in errors.
pub fn obj_files(model: &TargetModel, stem: &str) -> Result<ObjFiles, ObjError> {
    let invalid = |field: String, reason: String| ObjError::Invalid {
        path: PathBuf::from(format!("{stem}.toml")),
        field,
        reason,
    };
    if stem.is_empty() || stem.contains(['/', '\\']) || stem.chars().any(char::is_whitespace) {
        return Err(invalid(
            "stem".into(),
            format!("`{stem}` is not a plain file name"),
        ));
    }
    check_values(
        &model.name,
        &model.materials,
        &model.parts,
        &model.links,
        &model.emission_texture,
        &invalid,
    )?;
    let mesh = &model.mesh;
    for (i, t) in mesh.triangles.iter().enumerate() {
        if t.v.iter().any(|&v| v as usize >= mesh.positions.len())
            || t.material as usize >= model.materials.len()
            || t.part as usize >= model.parts.len()
        {
            return Err(invalid(
                format!("triangles[{i}]"),
                "vertex, material or part index out of range".into(),
            ));
        }
    }
    if mesh.positions.iter().flatten().any(|c| !c.is_finite()) {
        return Err(invalid("positions".into(), "must be finite".into()));
    }

    let mut obj = String::with_capacity(40 * (mesh.positions.len() + mesh.triangles.len()));
    let _ = writeln!(
        obj,
        "# vistir target `{}`: {} triangles, {} parts; metres in the target body frame.\n\
         # Optics and thermal parts are in {stem}.toml (vistir reads that, not {stem}.mtl).\n\
         mtllib {stem}.mtl",
        model.name,
        mesh.triangles.len(),
        model.parts.len()
    );
    for p in &mesh.positions {
        let _ = writeln!(obj, "v {} {} {}", p[0], p[1], p[2]);
    }
    let mut faces: Vec<Vec<&Triangle>> = vec![Vec::new(); model.parts.len()];
    for t in &mesh.triangles {
        faces[t.part as usize].push(t);
    }
    for (part, tris) in model.parts.iter().zip(&faces) {
        if tris.is_empty() {
            continue;
        }
        let _ = writeln!(obj, "o {}", part.name);
        let mut current = None;
        for t in tris {
            if current != Some(t.material) {
                let _ = writeln!(obj, "usemtl {}", model.materials[t.material as usize].name);
                current = Some(t.material);
            }
            let _ = writeln!(obj, "f {} {} {}", t.v[0] + 1, t.v[1] + 1, t.v[2] + 1);
        }
    }

    let mut mtl = format!(
        "# vistir target `{}`: approximate looks for viewers; the optics vistir uses are in {stem}.toml.\n",
        model.name
    );
    for m in &model.materials {
        // Blinn-Phong exponent of about the same lobe width as GGX α: Ns ≈ 2/α² − 2.
        let ns = (2.0 / (m.vis.roughness * m.vis.roughness) - 2.0).clamp(1.0, 1000.0);
        let _ = writeln!(
            mtl,
            "\nnewmtl {}\nKd {d} {d} {d}\nKs {s} {s} {s}\nNs {ns:.1}\nillum 2",
            m.name,
            d = m.vis.diffuse,
            s = m.vis.specular,
        );
    }

    Ok(ObjFiles {
        obj,
        mtl,
        toml: sidecar_text(model, stem, &faces),
    })
}

fn sidecar_text(model: &TargetModel, stem: &str, faces: &[Vec<&Triangle>]) -> String {
    let s = |v: &str| toml::Value::String(v.to_string()).to_string();
    let mut t = String::new();
    let _ = writeln!(
        t,
        "# vistir target sidecar for {stem}.obj: optics per usemtl material, thermal parts per OBJ\n\
         # object, conductive links (format: targets/README.md).\n\
         name = {}\n\
         emission_texture = {{ amplitude_k = {:?}, scale_m = {:?} }}",
        s(&model.name),
        model.emission_texture.amplitude_k,
        model.emission_texture.scale_m
    );
    for m in &model.materials {
        let _ = writeln!(
            t,
            "\n[[material]]\nname = {}\nvis = {{ diffuse = {:?}, specular = {:?}, roughness = {:?} }}\n\
             thermal = {{ absorptivity = {:?}, emissivity = {:?} }}",
            s(&m.name),
            m.vis.diffuse,
            m.vis.specular,
            m.vis.roughness,
            m.thermal.absorptivity,
            m.thermal.emissivity
        );
    }
    for (p, tris) in model.parts.iter().zip(faces) {
        let objects = if tris.is_empty() {
            "[]".to_string()
        } else {
            format!("[{}]", s(&p.name))
        };
        let _ = writeln!(
            t,
            "\n[[part]]\nname = {}\nobjects = {objects}\nheat_capacity_j_per_k = {:?}\ninternal_power_w = {:?}",
            s(&p.name),
            p.heat_capacity_j_per_k,
            p.internal_power_w
        );
    }
    for l in &model.links {
        let _ = writeln!(
            t,
            "\n[[link]]\na = {}\nb = {}\nconductance_w_per_k = {:?}",
            s(&model.parts[l.a].name),
            s(&model.parts[l.b].name),
            l.conductance_w_per_k
        );
    }
    t
}

/// Writes `dir/STEM.obj`, `STEM.mtl` and `STEM.toml` (see [`obj_files`]). Each file is written
/// under a temporary name and renamed into place only once all three are written; for a folder
/// that appears whole, write into a staging folder (`io::StagedDir`).
pub fn write_obj(model: &TargetModel, dir: &Path, stem: &str) -> Result<(), ObjError> {
    let files = obj_files(model, stem)?;
    let items = [("obj", files.obj), ("mtl", files.mtl), ("toml", files.toml)];
    let mut staged: Vec<(PathBuf, PathBuf)> = Vec::new();
    let cleanup = |staged: &[(PathBuf, PathBuf)]| {
        for (tmp, _) in staged {
            let _ = std::fs::remove_file(tmp);
        }
    };
    for (ext, text) in &items {
        let dest = dir.join(format!("{stem}.{ext}"));
        let tmp = dir.join(format!(".{stem}.{ext}.partial"));
        staged.push((tmp.clone(), dest));
        if let Err(source) = std::fs::write(&tmp, text) {
            cleanup(&staged);
            return Err(ObjError::Io { path: tmp, source });
        }
    }
    for (k, (tmp, dest)) in staged.iter().enumerate() {
        if let Err(source) = std::fs::rename(tmp, dest) {
            cleanup(&staged[k..]);
            return Err(ObjError::Io {
                path: dest.clone(),
                source,
            });
        }
    }
    Ok(())
}
