//! `faceret inspect`: a summary of any file faceret reads.

use std::path::Path;

use anyhow::{Context, Result};
use faceret::io::{load_scene, Scene};
use faceret::AnimationData;
use serde_json::{json, Value};

pub fn run(file: &Path, as_json: bool, fps: f32) -> Result<()> {
    let scene =
        load_scene(file, fps).with_context(|| format!("cannot inspect {}", file.display()))?;
    let summary = summarize(&scene);
    if as_json {
        crate::emit(&(serde_json::to_string_pretty(&summary)? + "\n"))
    } else {
        crate::emit(&render_text(file, &summary))
    }
}

fn summarize(scene: &Scene) -> Value {
    let (vertices, triangles, parts, targets) = match &scene.mesh {
        Some(m) => (
            m.vertex_count(),
            m.triangle_count(),
            m.parts
                .iter()
                .map(|p| json!({"name": p.name, "material": p.material, "triangles": p.triangle_count}))
                .collect(),
            m.morph_targets.iter().map(|t| json!(t.name)).collect(),
        ),
        None => (0, 0, Vec::new(), Vec::new()),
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
        "parts": parts,
        "morph_targets": targets,
        "animations": animations,
    })
}

fn render_text(file: &Path, s: &Value) -> String {
    use std::fmt::Write;
    let mut o = String::new();
    let _ = writeln!(o, "{}", file.display());
    let _ = writeln!(o, "  vertices:      {}", s["vertices"]);
    let _ = writeln!(o, "  triangles:     {}", s["triangles"]);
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
