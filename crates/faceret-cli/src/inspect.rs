//! `faceret inspect`: a summary of any file faceret reads.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use clap::Args;
use faceret::io::region::{face_piece, pieces, Piece};
use faceret::io::{load_scene, Scene};
use faceret::{AnimationData, Mesh};
use serde_json::{json, Value};

#[derive(Args)]
pub struct InspectArgs {
    file: PathBuf,
    /// Print JSON instead of text.
    #[arg(long)]
    json: bool,
    /// With --json: also every position, triangle and morph-target offset as read (after
    /// decompression and node transforms), under "geometry".
    #[arg(long, requires = "json")]
    full: bool,
    /// Frame rate for sampling glTF animations.
    #[arg(long, default_value_t = faceret::io::DEFAULT_FPS)]
    fps: f32,
}

pub fn run(args: &InspectArgs) -> Result<()> {
    let file = &args.file;
    let scene =
        load_scene(file, args.fps).with_context(|| format!("cannot inspect {}", file.display()))?;
    let mut summary = summarize(&scene);
    if args.json {
        if let (true, Some(mesh)) = (args.full, &scene.mesh) {
            summary["geometry"] = geometry(mesh);
        }
        crate::emit(&(serde_json::to_string_pretty(&summary)? + "\n"))
    } else {
        crate::emit(&render_text(file, &summary))
    }
}

fn summarize(scene: &Scene) -> Value {
    let (vertices, triangles, parts, targets, meshes, default_mesh) = match &scene.mesh {
        Some(m) => {
            let list = pieces(m);
            let default_mesh = face_piece(m, &list).map(|i| list[i].name.clone());
            (
                m.vertex_count(),
                m.triangle_count(),
                m.parts
                    .iter()
                    .map(|p| json!({"name": p.name, "material": p.material, "triangles": p.triangle_count}))
                    .collect(),
                m.morph_targets.iter().map(|t| json!(t.name)).collect(),
                list.iter().map(|p| mesh_entry(m, p)).collect(),
                default_mesh,
            )
        }
        None => (0, 0, Vec::new(), Vec::new(), Vec::new(), None),
    };
    let animations: Vec<Value> = scene
        .animations
        .iter()
        .map(|a| {
            let (kind, channels) = match &a.data {
                AnimationData::Weights { names, .. } => ("weights", json!(names)),
                AnimationData::Shapes { vertex_count, .. } => ("shapes", json!(vertex_count)),
            };
            json!({
                "name": a.name,
                "kind": kind,
                "frames": a.frame_count(),
                "fps": a.fps,
                "duration_s": a.duration(),
                if kind == "weights" { "curves" } else { "vertices" }: channels,
            })
        })
        .collect();
    json!({
        "vertices": vertices,
        "triangles": triangles,
        "meshes": meshes,
        "default_mesh": default_mesh,
        "parts": parts,
        "morph_targets": targets,
        "animations": animations,
    })
}

/// One glTF mesh (as one node instances it) or OBJ object/group. glTF entries also say where
/// it came from; its vertices are `first_vertex ..` of the file's, placed by `transform`
/// (column-major; that of its first primitive: they differ only for a posed skinned mesh).
fn mesh_entry(mesh: &Mesh, piece: &Piece) -> Value {
    let names: Vec<&str> = piece
        .morph_targets
        .iter()
        .filter_map(|&t| mesh.morph_targets.get(t))
        .map(|t| t.name.as_str())
        .collect();
    let mut entry = json!({
        "name": piece.name,
        "vertices": piece.vertices,
        "triangles": piece.triangles,
        "morph_targets": names.len(),
        "target_names": names,
    });
    let first = piece
        .parts
        .first()
        .and_then(|&p| mesh.parts[p].gltf.as_ref());
    if let Some(source) = first {
        entry["node"] = json!(piece.node);
        entry["node_index"] = json!(source.node);
        entry["mesh_index"] = json!(source.mesh);
        entry["skin"] = json!(source.skin);
        entry["first_vertex"] = json!(source.first_vertex);
        entry["transform"] = json!(source.transform);
    }
    entry
}

fn geometry(mesh: &Mesh) -> Value {
    json!({
        "positions": mesh.positions,
        "triangles": mesh.triangles,
        "morph_targets": mesh
            .morph_targets
            .iter()
            .map(|t| json!({"name": t.name, "deltas": t.deltas}))
            .collect::<Vec<_>>(),
    })
}

fn render_text(file: &Path, s: &Value) -> String {
    use std::fmt::Write;
    let mut o = String::new();
    let _ = writeln!(o, "{}", file.display());
    let _ = writeln!(o, "  vertices:      {}", s["vertices"]);
    let _ = writeln!(o, "  triangles:     {}", s["triangles"]);
    let meshes = s["meshes"].as_array().map(Vec::as_slice).unwrap_or(&[]);
    let default = match s["default_mesh"].as_str() {
        Some(name) => format!(
            " (fit and landmarks use '{name}' unless told otherwise with --source-part/--target-part)"
        ),
        None => String::new(),
    };
    let _ = writeln!(o, "  meshes:        {}{default}", meshes.len());
    for m in meshes {
        let node = match m["node"].as_str() {
            Some(n) if Some(n) != m["name"].as_str() => format!("node '{n}'"),
            _ => String::new(),
        };
        let names: Vec<&str> = m["target_names"]
            .as_array()
            .map(|a| a.iter().filter_map(Value::as_str).collect())
            .unwrap_or_default();
        let targets = match names.len() {
            0 => String::new(),
            1 => format!("1 morph target {}", abbreviate(&names)),
            n => format!("{n} morph targets {}", abbreviate(&names)),
        };
        let _ = writeln!(
            o,
            "    {:<28} {:<20} {:>7} vertices {:>7} triangles  {targets}",
            m["name"]
                .as_str()
                .filter(|n| !n.is_empty() && *n != "/")
                .unwrap_or("-"),
            node,
            m["vertices"],
            m["triangles"],
        );
    }
    let parts = s["parts"].as_array().map(Vec::as_slice).unwrap_or(&[]);
    let _ = writeln!(o, "  parts:         {}", parts.len());
    for p in parts {
        let material = p["material"].as_str().unwrap_or("-");
        let _ = writeln!(
            o,
            "    {:<32} material {:<20} {} triangles",
            p["name"]
                .as_str()
                .filter(|n| !n.is_empty() && *n != "/")
                .unwrap_or("-"),
            material,
            p["triangles"]
        );
    }
    let targets = s["morph_targets"]
        .as_array()
        .map(Vec::as_slice)
        .unwrap_or(&[]);
    let names: Vec<&str> = targets.iter().filter_map(Value::as_str).collect();
    let _ = writeln!(o, "  morph targets: {} {}", names.len(), abbreviate(&names));
    let animations = s["animations"].as_array().map(Vec::as_slice).unwrap_or(&[]);
    let _ = writeln!(o, "  animations:    {}", animations.len());
    for a in animations {
        let _ = writeln!(
            o,
            "    {:<32} {} frames at {} fps ({:.2} s, {})",
            a["name"].as_str().unwrap_or(""),
            a["frames"],
            a["fps"],
            a["duration_s"].as_f64().unwrap_or(0.0),
            a["kind"].as_str().unwrap_or("")
        );
    }
    o
}

fn abbreviate(names: &[&str]) -> String {
    match names.len() {
        0 => String::new(),
        n if n <= 8 => format!("({})", names.join(", ")),
        n => format!("({}, ... {} more)", names[..6].join(", "), n - 6),
    }
}
