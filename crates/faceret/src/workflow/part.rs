//! Which mesh of a file is one of the bundle's characters: the input animation or rig of
//! `faceret run` and `faceret live` (character A) and `--target-rig` (character B) may be a
//! whole avatar, while the bundle was fitted on one mesh of it (`faceret-train fit
//! --source-part/--target-part`, by default the mesh with the morph targets).
//!
//! The same pieces and the same default as `fit` ([`faceret::io::region`]): the part named
//! (`--source-part`, `--target-part`); else the whole file when it has the character's vertex
//! count; else the mesh whose vertices are the character's (its count, and its shape up to a
//! similarity); else the mesh with the morph targets, which must then have the count. A pick
//! among several meshes is said, naming the others and the option that picks another.
//!
//! A rig that is the character up to a similarity other than the identity (the same face
//! exported in metres, or moved) is carried into the bundle's space, positions and morph
//! targets alike, so the engine sees what it was trained on.

use std::path::Path;

use crate::error::{Error, Result};
use crate::io::region::{face_piece, moving_targets, pieces, select_parts, select_piece, Piece};
use crate::mesh::Mesh;
use crate::output::into::MAX_RELATIVE_RESIDUAL;
use crate::output::similarity::{Similarity, SimilarityFit};

/// What the bundle knows of the character being looked for.
pub struct Wanted<'a> {
    /// "source character" / "target character", for messages.
    pub what: &'a str,
    /// The bundle's rest positions of it.
    pub rest: &'a [[f32; 3]],
    /// Its name and rest file in the bundle, for errors.
    pub bundle_file: &'a str,
    /// The option that names a part (`--source-part`).
    pub option: &'a str,
}

/// The character found in a file.
pub struct Picked {
    /// The character's mesh in the file's space (its own morph targets only).
    pub mesh: Mesh,
    /// The file's vertex of each of `mesh`'s (`None`: the whole file).
    pub to_full: Option<Vec<u32>>,
    /// The bundle's rest shape → `mesh` (the identity within rounding for the file the bundle
    /// was fitted on).
    pub fit: Option<SimilarityFit>,
    /// What was picked, for the user (`None`: the whole file, nothing to say).
    pub note: Option<String>,
}

impl Picked {
    /// Whether `mesh` is the bundle's shape up to a similarity (`fit` within tolerance).
    pub fn is_the_character(&self) -> bool {
        self.fit
            .as_ref()
            .is_some_and(|f| f.relative_residual() <= MAX_RELATIVE_RESIDUAL)
    }

    /// `mesh` carried into the bundle's space when it is the character placed otherwise
    /// (scaled, turned or moved by more than rounding); returns what was done.
    pub fn carry_into_bundle_space(&mut self) -> Option<String> {
        let fit = self.fit.as_ref()?;
        let s = &fit.similarity;
        // Within the same-mesh tolerance a similarity is rounding (a quantised copy), not a move.
        if !self.is_the_character() || s.is_identity(fit.size, MAX_RELATIVE_RESIDUAL) {
            return None;
        }
        let inverse = s.inverse();
        for p in &mut self.mesh.positions {
            *p = inverse.apply(*p);
        }
        for t in &mut self.mesh.morph_targets {
            for d in &mut t.deltas {
                *d = s.offset_back(*d);
            }
        }
        Some(format!(
            "it is the bundle's character scaled by {:.6}, turned and moved: carried into the \
             bundle's space",
            s.scale
        ))
    }
}

/// The character `wanted` in `mesh`, read from `file` (see the module docs). `part` is the
/// user's `--source-part`/`--target-part`.
pub fn pick(file: &Path, mesh: Mesh, part: Option<&str>, wanted: &Wanted) -> Result<Picked> {
    let n = wanted.rest.len();
    let name = file
        .file_name()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_default();
    let found = pieces(&mesh);
    if let Some(part) = part {
        let region = select_parts(&mesh, &[part.to_string()])
            .map_err(|e| Error::format(file, format!("{} {part}: {e}", wanted.option)))?;
        let sub = own_targets(region.mesh);
        if sub.vertex_count() != n {
            return Err(Error::format(
                file,
                format!(
                    "'{part}' has {} vertices but the bundle's {} has {n}; pick its mesh with {}",
                    sub.vertex_count(),
                    wanted.what,
                    wanted.option
                ),
            ));
        }
        let note = format!("using '{part}' ({}) of {name}", counts(&sub));
        return Ok(picked(sub, Some(region.to_full), wanted, Some(note)));
    }
    if mesh.vertex_count() == n {
        return Ok(picked(mesh, None, wanted, None));
    }
    // Pieces with the count, the best-fitting shape first.
    let mut same_count: Vec<(usize, Picked)> = Vec::new();
    for (i, piece) in found.iter().enumerate() {
        if piece.vertices != n {
            continue;
        }
        let (sub, to_full) = piece_mesh(&mesh, piece)?;
        if sub.vertex_count() == n {
            same_count.push((i, picked(sub, Some(to_full), wanted, None)));
        }
    }
    same_count.sort_by(|a, b| residual(&a.1).total_cmp(&residual(&b.1)));
    let default = face_piece(&mesh, &found);
    let by_shape = same_count.iter().position(|(_, p)| p.is_the_character());
    let by_default = default.and_then(|d| same_count.iter().position(|(i, _)| *i == d));
    let Some(k) = by_shape.or(by_default) else {
        return Err(Error::format(
            file,
            format!(
                "the bundle's {} ({}) has {n} vertices and no mesh of this file does{}; use a \
                 file of that character",
                wanted.what,
                wanted.bundle_file,
                list_pieces(&mesh, &found, None)
            ),
        ));
    };
    let (i, mut chosen) = same_count.swap_remove(k);
    let why = if chosen.is_the_character() {
        format!("its vertices are the bundle's {}'s", wanted.what)
    } else {
        format!(
            "the one with the morph targets (but not the bundle's {} in shape: a vertex is \
             {:.2}% of the face's size off after the best similarity)",
            wanted.what,
            100.0 * residual(&chosen)
        )
    };
    chosen.note = Some(format!(
        "using mesh '{}' ({}) of {name}: {why}{} ({} NAME picks another)",
        found[i].name,
        counts(&chosen.mesh),
        list_pieces(&mesh, &found, Some(i)),
        wanted.option
    ));
    Ok(chosen)
}

/// The character `wanted` out of `mesh` (read from `file`), in the bundle's space; the notes
/// say what was picked and what was done to it.
pub fn pick_character(
    file: &Path,
    mesh: Mesh,
    part: Option<&str>,
    wanted: &Wanted,
) -> Result<(Mesh, Vec<String>)> {
    let mut picked = pick(file, mesh, part, wanted)?;
    let mut notes: Vec<String> = picked.note.take().into_iter().collect();
    notes.extend(picked.carry_into_bundle_space());
    Ok((picked.mesh, notes))
}

fn picked(mesh: Mesh, to_full: Option<Vec<u32>>, wanted: &Wanted, note: Option<String>) -> Picked {
    let fit = Similarity::fit(wanted.rest, &mesh.positions);
    Picked {
        mesh,
        to_full,
        fit,
        note,
    }
}

fn residual(p: &Picked) -> f64 {
    p.fit
        .as_ref()
        .map_or(f64::INFINITY, SimilarityFit::relative_residual)
}

/// A piece's mesh and its vertices in the file, with its own morph targets only.
fn piece_mesh(mesh: &Mesh, piece: &Piece) -> Result<(Mesh, Vec<u32>)> {
    let region = select_piece(mesh, piece)?;
    Ok((own_targets(region.mesh), region.to_full))
}

/// A glTF selection keeps the morph targets its meshes have, not every name the file's meshes
/// were merged under (as `region.py`'s `_restrict_targets`); OBJ selections keep all. (A
/// region keeps the full mesh's target list and its parts' sources, which index it.)
fn own_targets(mut sub: Mesh) -> Mesh {
    let sources: Vec<_> = sub.parts.iter().map(|x| x.gltf.as_ref()).collect();
    if sources.is_empty() || sources.iter().any(Option::is_none) {
        return sub;
    }
    let mut keep: Vec<usize> = sources
        .iter()
        .flatten()
        .flat_map(|s| s.targets.clone())
        .collect();
    keep.sort_unstable();
    keep.dedup();
    let targets = std::mem::take(&mut sub.morph_targets);
    sub.morph_targets = targets
        .into_iter()
        .enumerate()
        .filter(|(t, _)| keep.binary_search(t).is_ok())
        .map(|(_, target)| target)
        .collect();
    sub
}

fn counts(mesh: &Mesh) -> String {
    let t = mesh.morph_targets.len();
    match t {
        0 => format!("{} vertices", mesh.vertex_count()),
        1 => format!("{} vertices, 1 morph target", mesh.vertex_count()),
        _ => format!("{} vertices, {t} morph targets", mesh.vertex_count()),
    }
}

/// "; other meshes: 'Teeth' (26 vertices, 1 morph target), ..." (all of them without `except`).
fn list_pieces(mesh: &Mesh, found: &[Piece], except: Option<usize>) -> String {
    let shown: Vec<String> = found
        .iter()
        .enumerate()
        .filter(|(i, _)| Some(*i) != except)
        .map(|(_, p)| {
            let t = moving_targets(mesh, p);
            let targets = match t {
                0 => String::new(),
                1 => ", 1 morph target".into(),
                _ => format!(", {t} morph targets"),
            };
            format!("'{}' ({} vertices{targets})", p.name, p.vertices)
        })
        .collect();
    match (shown.is_empty(), except.is_some()) {
        (true, _) => String::new(),
        (false, true) => format!("; other meshes: {}", shown.join(", ")),
        (false, false) => format!(" (it has {})", shown.join(", ")),
    }
}
