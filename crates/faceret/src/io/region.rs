//! Face-region selection: a head file often carries eyes, teeth, tongue and lashes beside the
//! face skin, and only the skin should be retargeted. A [`Region`] is a sub-mesh plus the map
//! back to the full mesh, so results can be written back into the original file's vertices.

use std::collections::HashMap;

use crate::error::{Error, Result};
use crate::mesh::{GltfSource, Mesh, MorphTarget, Part};

/// A sub-mesh of a larger mesh. Region vertex `i` is full vertex `to_full[i]`; `to_full` is
/// strictly ascending (the full mesh's order is kept, and lookups rely on it).
#[derive(Debug, Clone, PartialEq)]
pub struct Region {
    pub mesh: Mesh,
    pub to_full: Vec<u32>,
}

impl Region {
    /// The region index of a full-mesh vertex, if the region holds it.
    pub fn full_to_region(&self, full_index: u32) -> Option<u32> {
        self.to_full
            .binary_search(&full_index)
            .ok()
            .map(|i| i as u32)
    }

    /// Writes region positions (for example a retargeted frame) into the full mesh's
    /// positions; vertices outside the region are left as they are.
    pub fn write_back(
        &self,
        full_positions: &mut [[f32; 3]],
        region_positions: &[[f32; 3]],
    ) -> Result<()> {
        if region_positions.len() != self.to_full.len() {
            return Err(Error::vertex_count(
                "region write-back",
                "the frame",
                region_positions.len(),
                "the region",
                self.to_full.len(),
            ));
        }
        if let Some(&bad) = self
            .to_full
            .iter()
            .find(|&&f| f as usize >= full_positions.len())
        {
            return Err(Error::invalid(
                "region write-back",
                format!(
                    "the region refers to vertex {bad} but the full mesh has {}",
                    full_positions.len()
                ),
            ));
        }
        for (&full, p) in self.to_full.iter().zip(region_positions) {
            full_positions[full as usize] = *p;
        }
        Ok(())
    }
}

/// The triangles of every part that one of `names` matches (exact, case-sensitive): its name,
/// the object or group component of an OBJ `object/group` name, its material, or for a glTF
/// primitive its mesh's name (`mesh{i}` for an unnamed one, as [`pieces`] shows it) or its
/// node's name; with the vertices they use. Fails, listing what the mesh has, when nothing
/// matches.
pub fn select_parts(mesh: &Mesh, names: &[String]) -> Result<Region> {
    let chosen = matching_parts(mesh, names);
    select_part_list(mesh, &chosen).ok_or_else(|| {
        Error::invalid(
            "face region",
            format!(
                "no mesh, node, part or material named {names:?}; the file has {}",
                available_names(mesh)
            ),
        )
    })?
}

/// The region of the parts `chosen` (indices into `mesh.parts`), `None` when they hold no
/// triangle.
fn select_part_list(mesh: &Mesh, chosen: &[usize]) -> Option<Result<Region>> {
    let mut keep_triangle = vec![false; mesh.triangle_count()];
    let mut matched = false;
    for part in chosen.iter().filter_map(|&p| mesh.parts.get(p)) {
        let end = (part.first_triangle + part.triangle_count).min(keep_triangle.len());
        if let Some(range) = keep_triangle.get_mut(part.first_triangle..end) {
            range.fill(true);
            matched |= !range.is_empty();
        }
    }
    if !matched {
        return None;
    }
    let mut keep_vertex = vec![false; mesh.vertex_count()];
    for (t, _) in keep_triangle.iter().enumerate().filter(|(_, &k)| k) {
        for &v in &mesh.triangles[t] {
            if let Some(k) = keep_vertex.get_mut(v as usize) {
                *k = true;
            }
        }
    }
    Some(build_region(mesh, &keep_vertex, &keep_triangle))
}

/// The indices of the parts that one of `names` matches, as [`select_parts`] matches them.
pub fn matching_parts(mesh: &Mesh, names: &[String]) -> Vec<usize> {
    let matches = |p: &usize| part_matches(&mesh.parts[*p], names);
    (0..mesh.parts.len()).filter(matches).collect()
}

fn part_matches(part: &Part, names: &[String]) -> bool {
    let (object, group) = part.name.split_once('/').unwrap_or((&part.name, ""));
    let mesh = part.gltf.as_ref().map(GltfSource::mesh_label);
    let node = part.gltf.as_ref().and_then(|s| s.node_name.as_deref());
    names.iter().any(|n| {
        *n == part.name
            || (!n.is_empty() && (n == object || n == group))
            || part.material.as_deref() == Some(n.as_str())
            || mesh.as_deref() == Some(n.as_str())
            || node == Some(n.as_str())
    })
}

fn available_names(mesh: &Mesh) -> String {
    fn push_unique(list: &mut Vec<String>, name: &str) {
        let quoted = format!("'{name}'");
        if !list.contains(&quoted) {
            list.push(quoted);
        }
    }
    let mut meshes = Vec::new();
    if mesh.parts.iter().any(|p| p.gltf.is_some()) {
        for piece in pieces(mesh) {
            push_unique(&mut meshes, &piece.name);
            if let Some(node) = &piece.node {
                push_unique(&mut meshes, node);
            }
        }
    }
    let mut parts = Vec::new();
    for part in &mesh.parts {
        for n in [Some(&part.name), part.material.as_ref()]
            .into_iter()
            .flatten()
        {
            push_unique(&mut parts, n);
        }
    }
    match (meshes.is_empty(), parts.is_empty()) {
        (true, true) => "no parts".into(),
        (true, false) => format!("parts/materials {}", parts.join(", ")),
        (false, _) => format!(
            "meshes/nodes {}; parts/materials {}",
            meshes.join(", "),
            parts.join(", ")
        ),
    }
}

/// One mesh of a file as its user sees it: a glTF mesh as instanced by one node (all its
/// primitives), or an OBJ object/group (all its material runs).
#[derive(Debug, Clone, PartialEq)]
pub struct Piece {
    /// glTF: the mesh's name (`mesh{i}` when it has none); OBJ: the `object/group` name.
    pub name: String,
    /// glTF: the instancing node's name, when it has one.
    pub node: Option<String>,
    /// Its parts, as indices into `Mesh::parts`.
    pub parts: Vec<usize>,
    /// glTF: the primitives' vertex counts summed; OBJ: the vertices its triangles use.
    pub vertices: usize,
    pub triangles: usize,
    /// glTF: the mesh's own morph targets, in the file's order, as indices into
    /// `Mesh::morph_targets` (OBJ: none).
    pub morph_targets: Vec<usize>,
}

/// The pieces of a mesh in file order (see [`Piece`]).
pub fn pieces(mesh: &Mesh) -> Vec<Piece> {
    let mut out: Vec<Piece> = Vec::new();
    let mut index: HashMap<(Option<(usize, usize)>, String), usize> = HashMap::new();
    for (p, part) in mesh.parts.iter().enumerate() {
        let key = match &part.gltf {
            Some(s) => (Some((s.node, s.mesh)), String::new()),
            None => (None, part.name.clone()),
        };
        let i = match index.get(&key) {
            Some(&i) => i,
            None => {
                index.insert(key, out.len());
                out.push(Piece {
                    name: part
                        .gltf
                        .as_ref()
                        .map_or_else(|| part.name.clone(), GltfSource::mesh_label),
                    node: part.gltf.as_ref().and_then(|s| s.node_name.clone()),
                    parts: Vec::new(),
                    vertices: 0,
                    triangles: 0,
                    morph_targets: Vec::new(),
                });
                out.len() - 1
            }
        };
        let piece = &mut out[i];
        piece.parts.push(p);
        piece.triangles += part.triangle_count;
        if let Some(source) = &part.gltf {
            piece.vertices += source.vertex_count;
            for &t in &source.targets {
                if !piece.morph_targets.contains(&t) {
                    piece.morph_targets.push(t);
                }
            }
        }
    }
    for piece in out.iter_mut().filter(|p| p.vertices == 0) {
        piece.vertices = used_vertices(mesh, &piece.parts).len();
    }
    out
}

/// The vertices (ascending) the triangles of `parts` use; work in proportion to those
/// triangles, not to the whole mesh.
fn used_vertices(mesh: &Mesh, parts: &[usize]) -> Vec<u32> {
    let mut used: Vec<u32> = Vec::new();
    for part in parts.iter().filter_map(|&p| mesh.parts.get(p)) {
        let end = (part.first_triangle + part.triangle_count).min(mesh.triangle_count());
        let triangles = mesh
            .triangles
            .get(part.first_triangle..end)
            .unwrap_or_default();
        used.extend(triangles.iter().flatten());
    }
    used.sort_unstable();
    used.dedup();
    used
}

/// How many of the piece's morph targets move at least one of its vertices.
pub fn moving_targets(mesh: &Mesh, piece: &Piece) -> usize {
    let vertices = used_vertices(mesh, &piece.parts);
    piece
        .morph_targets
        .iter()
        .filter_map(|&t| mesh.morph_targets.get(t))
        .filter(|t| {
            vertices.iter().any(|&v| {
                t.deltas
                    .get(v as usize)
                    .is_some_and(|d| d.iter().any(|&c| c != 0.0))
            })
        })
        .count()
}

/// The piece a face most likely is, for the commands that need one mesh without being told
/// which: the one whose vertices the most morph targets move (then the one with the most
/// vertices, then the first). `None` when the file has a single piece, or none that a morph
/// target moves: then the whole mesh is meant. `python/faceret_train/core/region.py` picks alike.
pub fn face_piece(mesh: &Mesh, pieces: &[Piece]) -> Option<usize> {
    if pieces.len() < 2 {
        return None;
    }
    let mut best: Option<(usize, (usize, usize))> = None;
    for (i, piece) in pieces.iter().enumerate() {
        let score = (moving_targets(mesh, piece), piece.vertices);
        if score.0 > 0 && best.is_none_or(|(_, b)| score > b) {
            best = Some((i, score));
        }
    }
    best.map(|(i, _)| i)
}

/// The region of one piece.
pub fn select_piece(mesh: &Mesh, piece: &Piece) -> Result<Region> {
    select_part_list(mesh, &piece.parts).unwrap_or_else(|| {
        Err(Error::invalid(
            "face region",
            format!("mesh '{}' has no triangles", piece.name),
        ))
    })
}

/// The edge-connected component holding `vertex`, or the largest by vertex count (the lowest
/// such on ties) when `None`. Vertices no triangle uses belong to no component.
pub fn select_component(mesh: &Mesh, vertex: Option<u32>) -> Result<Region> {
    let n = mesh.vertex_count();
    let mut sets = DisjointSets::new(n);
    for t in &mesh.triangles {
        if t.iter().any(|&v| v as usize >= n) {
            return Err(Error::invalid(
                "face region",
                "a triangle refers past the last vertex",
            ));
        }
        sets.union(t[0] as usize, t[1] as usize);
        sets.union(t[0] as usize, t[2] as usize);
    }
    let mut used = vec![false; n];
    for &v in mesh.triangles.iter().flatten() {
        used[v as usize] = true;
    }
    let root = match vertex {
        Some(v) if v as usize >= n => {
            return Err(Error::invalid(
                "face region",
                format!("vertex {v} is past the last vertex ({n} vertices)"),
            ))
        }
        Some(v) if !used[v as usize] => {
            return Err(Error::invalid(
                "face region",
                format!("vertex {v} belongs to no triangle"),
            ))
        }
        Some(v) => sets.find(v as usize),
        None => largest_component(&mut sets, &used)
            .ok_or_else(|| Error::invalid("face region", "the mesh has no triangles"))?,
    };
    let keep_vertex: Vec<bool> = (0..n).map(|v| used[v] && sets.find(v) == root).collect();
    let keep_triangle: Vec<bool> = mesh
        .triangles
        .iter()
        .map(|t| keep_vertex[t[0] as usize])
        .collect();
    build_region(mesh, &keep_vertex, &keep_triangle)
}

fn largest_component(sets: &mut DisjointSets, used: &[bool]) -> Option<usize> {
    let mut sizes = vec![0usize; used.len()];
    let mut best: Option<usize> = None;
    for v in (0..used.len()).filter(|&v| used[v]) {
        let r = sets.find(v);
        sizes[r] += 1;
    }
    for v in (0..used.len()).filter(|&v| used[v]) {
        let r = sets.find(v);
        if best.is_none_or(|b| sizes[r] > sizes[b]) {
            best = Some(r);
        }
    }
    best
}

/// Union-find with path halving and union by size.
struct DisjointSets {
    parent: Vec<usize>,
    size: Vec<usize>,
}

impl DisjointSets {
    fn new(n: usize) -> Self {
        DisjointSets {
            parent: (0..n).collect(),
            size: vec![1; n],
        }
    }

    fn find(&mut self, mut v: usize) -> usize {
        while self.parent[v] != v {
            self.parent[v] = self.parent[self.parent[v]];
            v = self.parent[v];
        }
        v
    }

    fn union(&mut self, a: usize, b: usize) {
        let (mut a, mut b) = (self.find(a), self.find(b));
        if a == b {
            return;
        }
        if self.size[a] < self.size[b] {
            std::mem::swap(&mut a, &mut b);
        }
        self.parent[b] = a;
        self.size[a] += self.size[b];
    }
}

/// The region of the flagged vertices and triangles (every flagged triangle's vertices must be
/// flagged): re-indexed triangles, restricted morph targets, parts re-based and empty ones
/// dropped.
fn build_region(mesh: &Mesh, keep_vertex: &[bool], keep_triangle: &[bool]) -> Result<Region> {
    let to_full: Vec<u32> = (0..mesh.vertex_count() as u32)
        .filter(|&v| keep_vertex[v as usize])
        .collect();
    let mut to_region = vec![u32::MAX; mesh.vertex_count()];
    for (r, &f) in to_full.iter().enumerate() {
        to_region[f as usize] = r as u32;
    }
    let mut triangles = Vec::new();
    let mut parts = Vec::new();
    let mut kept_before = vec![0usize; mesh.triangle_count() + 1];
    for (t, tri) in mesh.triangles.iter().enumerate() {
        kept_before[t + 1] = kept_before[t] + usize::from(keep_triangle[t]);
        if keep_triangle[t] {
            triangles.push(tri.map(|v| to_region.get(v as usize).copied().unwrap_or(u32::MAX)));
        }
    }
    for part in &mesh.parts {
        let first = part.first_triangle.min(mesh.triangle_count());
        let end = (part.first_triangle + part.triangle_count).min(mesh.triangle_count());
        let count = kept_before[end] - kept_before[first];
        if count > 0 {
            parts.push(Part {
                first_triangle: kept_before[first],
                triangle_count: count,
                ..part.clone()
            });
        }
    }
    let morph_targets = mesh
        .morph_targets
        .iter()
        .map(|t| MorphTarget {
            name: t.name.clone(),
            deltas: to_full
                .iter()
                .map(|&v| t.deltas.get(v as usize).copied().unwrap_or([0.0; 3]))
                .collect(),
        })
        .collect();
    let region = Region {
        mesh: Mesh {
            positions: to_full
                .iter()
                .map(|&v| mesh.positions[v as usize])
                .collect(),
            triangles,
            parts,
            morph_targets,
        },
        to_full,
    };
    region.mesh.validate("face region")?;
    Ok(region)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Two separate quads (vertices 0..4 and 4..8) in two parts, plus an unused vertex 8,
    /// with one morph target.
    fn two_pieces() -> Mesh {
        let positions = (0..9).map(|i| [i as f32, 0.0, 0.0]).collect();
        Mesh {
            positions,
            triangles: vec![[0, 1, 2], [0, 2, 3], [4, 5, 6], [4, 6, 7], [5, 7, 6]],
            parts: vec![
                Part {
                    name: "head/skin".into(),
                    material: Some("M_Face".into()),
                    first_triangle: 0,
                    triangle_count: 2,
                    gltf: None,
                },
                Part {
                    name: "head/eyes".into(),
                    material: Some("M_Eye".into()),
                    first_triangle: 2,
                    triangle_count: 3,
                    gltf: None,
                },
            ],
            morph_targets: vec![MorphTarget {
                name: "blink".into(),
                deltas: (0..9).map(|i| [0.0, i as f32, 0.0]).collect(),
            }],
        }
    }

    fn names(list: &[&str]) -> Vec<String> {
        list.iter().map(|s| s.to_string()).collect()
    }

    #[test]
    fn parts_are_selected_by_name_component_or_material() {
        let mesh = two_pieces();
        for key in ["head/eyes", "eyes", "M_Eye"] {
            let r = select_parts(&mesh, &names(&[key])).unwrap();
            assert_eq!(r.to_full, [4, 5, 6, 7], "{key}");
            assert_eq!(r.mesh.triangles, [[0, 1, 2], [0, 2, 3], [1, 3, 2]]);
            assert_eq!(r.mesh.parts.len(), 1);
            assert_eq!(r.mesh.parts[0].first_triangle, 0);
            assert_eq!(r.mesh.morph_targets[0].deltas[0], [0.0, 4.0, 0.0]);
        }
        let both = select_parts(&mesh, &names(&["head"])).unwrap();
        assert_eq!(both.to_full.len(), 8);
        assert_eq!(both.mesh.parts[1].first_triangle, 2);
    }

    #[test]
    fn unknown_names_list_what_exists() {
        let m = select_parts(&two_pieces(), &names(&["m_face"]))
            .unwrap_err()
            .to_string();
        assert!(m.contains("'M_Face'") && m.contains("'head/eyes'"), "{m}");
    }

    #[test]
    fn components_by_vertex_or_size() {
        let mesh = two_pieces();
        let r = select_component(&mesh, Some(2)).unwrap();
        assert_eq!(r.to_full, [0, 1, 2, 3]);
        assert_eq!(r.mesh.parts.len(), 1);
        let r = select_component(&mesh, None).unwrap();
        assert_eq!(r.to_full, [0, 1, 2, 3], "ties go to the lowest component");
        assert!(select_component(&mesh, Some(8)).is_err(), "unused vertex");
        assert!(select_component(&mesh, Some(9)).is_err(), "past the end");
    }

    #[test]
    fn lookups_and_write_back() {
        let mesh = two_pieces();
        let r = select_parts(&mesh, &names(&["M_Eye"])).unwrap();
        assert_eq!(r.full_to_region(6), Some(2));
        assert_eq!(r.full_to_region(1), None);
        let mut full = mesh.positions.clone();
        r.write_back(&mut full, &[[9.0; 3]; 4]).unwrap();
        assert_eq!(full[5], [9.0; 3]);
        assert_eq!(full[3], [3.0, 0.0, 0.0]);
        assert!(r.write_back(&mut full, &[[0.0; 3]; 3]).is_err());
        assert!(r.write_back(&mut full[..5], &[[0.0; 3]; 4]).is_err());
    }

    /// `two_pieces` as glTF read it: quad 0 is mesh "Head" (node "HeadNode") with target 0,
    /// quad 1 an unnamed mesh 3 with no targets.
    fn two_gltf_meshes() -> Mesh {
        let mut mesh = two_pieces();
        let source =
            |node: usize, name: Option<&str>, m: usize, first: usize, targets: Vec<usize>| {
                GltfSource {
                    node,
                    node_name: name.map(|n| format!("{n}Node")),
                    mesh: m,
                    mesh_name: name.map(str::to_string),
                    primitive: 0,
                    skin: None,
                    first_vertex: first,
                    vertex_count: 4,
                    transform: [
                        1.0, 0., 0., 0., 0., 1., 0., 0., 0., 0., 1., 0., 0., 0., 0., 1.,
                    ],
                    targets,
                }
            };
        mesh.parts[0].gltf = Some(source(0, Some("Head"), 0, 0, vec![0]));
        mesh.parts[1].gltf = Some(source(1, None, 3, 4, vec![]));
        mesh
    }

    #[test]
    fn gltf_parts_match_their_mesh_and_node_names() {
        let mesh = two_gltf_meshes();
        for key in ["Head", "HeadNode"] {
            assert_eq!(
                select_parts(&mesh, &names(&[key])).unwrap().to_full,
                [0, 1, 2, 3]
            );
        }
        assert_eq!(
            select_parts(&mesh, &names(&["mesh3"])).unwrap().to_full,
            [4, 5, 6, 7]
        );
        let m = select_parts(&mesh, &names(&["Face"]))
            .unwrap_err()
            .to_string();
        assert!(
            m.contains("meshes/nodes 'Head', 'HeadNode', 'mesh3'"),
            "{m}"
        );
    }

    #[test]
    fn pieces_group_parts_and_the_face_is_the_mesh_its_targets_move() {
        let mut mesh = two_gltf_meshes();
        let found = pieces(&mesh);
        let summary: Vec<_> = found
            .iter()
            .map(|p| {
                (
                    p.name.as_str(),
                    p.node.as_deref(),
                    p.vertices,
                    p.morph_targets.clone(),
                )
            })
            .collect();
        assert_eq!(
            summary,
            [
                ("Head", Some("HeadNode"), 4, vec![0]),
                ("mesh3", None, 4, vec![])
            ]
        );
        // blink moves vertices 1..8; on the head's 0..4 it moves 1, 2, 3.
        assert_eq!(moving_targets(&mesh, &found[0]), 1);
        assert_eq!(face_piece(&mesh, &found), Some(0));
        assert_eq!(
            select_piece(&mesh, &found[0]).unwrap().to_full,
            [0, 1, 2, 3]
        );
        assert_eq!(
            face_piece(&mesh, &found[..1]),
            None,
            "a single mesh is the whole file"
        );
        mesh.morph_targets[0].deltas = vec![[0.0; 3]; 9];
        assert_eq!(face_piece(&mesh, &found), None, "no target moves anything");
        // OBJ parts are pieces by object/group name, counting the vertices they use.
        let obj = two_pieces();
        let found = pieces(&obj);
        assert_eq!(found.len(), 2);
        assert_eq!(
            (found[1].name.as_str(), found[1].vertices),
            ("head/eyes", 4)
        );
    }
}
