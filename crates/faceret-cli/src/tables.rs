//! `faceret tables`: the 88 landmarks and the pooling tables of a rest mesh.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use clap::Args;
use faceret::io::region::{select_component, select_parts, Region};
use faceret::landmarks::{LandmarkFile, EXTRA_RULES, IBUG_COUNT};
use faceret::tables::PoolingTables;
use faceret::Mesh;
use serde_json::json;

#[derive(Args)]
pub struct TablesArgs {
    /// Rest mesh (OBJ, glTF or GLB).
    mesh: PathBuf,
    /// Landmark file: {"scheme": "ibug68", "indices": [68], "extra": [20]?}; indices refer to
    /// the mesh file's vertices.
    #[arg(long)]
    landmarks: PathBuf,
    /// Use only these parts of a multi-part head: glTF mesh or node names, OBJ object or
    /// group names, or material names (as `faceret inspect` lists them).
    #[arg(long = "part")]
    parts: Vec<String>,
    /// Use only the connected component holding the first landmark.
    #[arg(long, conflicts_with = "parts")]
    component: bool,
    /// Print JSON instead of text.
    #[arg(long)]
    json: bool,
    /// With --json: include every table (assignment, neighbourhoods, P A Pᵀ) in the
    /// cross-language test-vector layout.
    #[arg(long, requires = "json")]
    full: bool,
}

pub fn run(args: &TablesArgs) -> Result<()> {
    let full_mesh = faceret::io::load_mesh(&args.mesh)
        .with_context(|| format!("cannot read the mesh {}", args.mesh.display()))?;
    let file = LandmarkFile::load(&args.landmarks)
        .with_context(|| format!("cannot read the landmarks {}", args.landmarks.display()))?;
    let region = select_region(&full_mesh, &file, args)?;
    let (mesh, file) = match &region {
        Some(r) => (&r.mesh, to_region(&file, r, &args.landmarks)?),
        None => (&full_mesh, file),
    };
    let context = args.landmarks.display().to_string();
    let landmarks = file.landmarks88(&mesh.positions, &context)?;
    let tables = PoolingTables::compute(&mesh.positions, &mesh.edges(), &landmarks)
        .with_context(|| format!("cannot build tables for {}", args.mesh.display()))?;
    let to_file = |v: u32| region.as_ref().map_or(v, |r| r.to_full[v as usize]);
    if args.json {
        print_json(&tables, mesh, args.full, &to_file)
    } else {
        crate::emit(&render_text(&args.mesh, mesh, &tables, &to_file))
    }
}

fn select_region(mesh: &Mesh, file: &LandmarkFile, args: &TablesArgs) -> Result<Option<Region>> {
    if !args.parts.is_empty() {
        let r = select_parts(mesh, &args.parts)
            .with_context(|| format!("cannot select parts in {}", args.mesh.display()))?;
        return Ok(Some(r));
    }
    if args.component {
        let seed = file
            .indices
            .first()
            .map(|&i| i.clamp(0, u32::MAX as i64) as u32);
        let r = select_component(mesh, seed)
            .with_context(|| format!("cannot select a component of {}", args.mesh.display()))?;
        return Ok(Some(r));
    }
    Ok(None)
}

/// Landmarks refer to the file's vertices; the region re-numbers them.
fn to_region(file: &LandmarkFile, region: &Region, path: &Path) -> Result<LandmarkFile> {
    let map = |list: &[i64]| -> Result<Vec<i64>> {
        list.iter()
            .map(|&i| {
                u32::try_from(i)
                    .ok()
                    .and_then(|v| region.full_to_region(v))
                    .map(i64::from)
                    .with_context(|| {
                        format!(
                            "{}: landmark vertex {i} is not in the selected region",
                            path.display()
                        )
                    })
            })
            .collect()
    };
    Ok(LandmarkFile {
        scheme: file.scheme.clone(),
        indices: map(&file.indices)?,
        extra: file.extra.as_deref().map(map).transpose()?,
    })
}

fn landmark_name(k: usize) -> String {
    if k < IBUG_COUNT {
        format!("ibug{k}")
    } else {
        EXTRA_RULES[k - IBUG_COUNT].name.to_string()
    }
}

fn print_json(
    tables: &PoolingTables,
    mesh: &Mesh,
    full: bool,
    to_file: &dyn Fn(u32) -> u32,
) -> Result<()> {
    let mut out = json!({
        "vertices": mesh.vertex_count(),
        "landmarks": tables.landmarks.iter().map(|&v| to_file(v)).collect::<Vec<_>>(),
        "landmark_names": (0..tables.landmarks.len()).map(landmark_name).collect::<Vec<_>>(),
        "region_sizes": tables.region_sizes,
        "mesh_neighbor_width": tables.mesh_neighbors.width,
        "pooled_neighbor_width": tables.pooled_neighbors.width,
    });
    if full {
        out["tables"] = serde_json::to_value(tables)?;
    }
    crate::emit(&(serde_json::to_string(&out)? + "\n"))
}

fn render_text(
    path: &Path,
    mesh: &Mesh,
    tables: &PoolingTables,
    to_file: &dyn Fn(u32) -> u32,
) -> String {
    use std::fmt::Write;
    let mut o = String::new();
    let _ = writeln!(
        o,
        "{}: {} vertices, {} landmarks, neighbourhood width {} (mesh) / {} (pooled)",
        path.display(),
        mesh.vertex_count(),
        tables.landmarks.len(),
        tables.mesh_neighbors.width,
        tables.pooled_neighbors.width
    );
    let _ = writeln!(
        o,
        "  {:>3}  {:<18} {:>7}  {:>7}",
        "#", "landmark", "vertex", "region"
    );
    for (k, (&v, &size)) in tables
        .landmarks
        .iter()
        .zip(&tables.region_sizes)
        .enumerate()
    {
        let _ = writeln!(
            o,
            "  {k:>3}  {:<18} {:>7}  {size:>7}",
            landmark_name(k),
            to_file(v)
        );
    }
    o
}
