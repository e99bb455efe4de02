//! Landmark pooling tables (the paper's §III-B) in the exact form the network consumes.
//!
//! - assignment: each vertex belongs to its nearest landmark (Euclidean in f64; exact ties to
//!   the landmark fewer mesh edges away, then to the lower landmark index); P is the K×V 0/1
//!   matrix of that assignment.
//! - pooling: Z = DegreeNorm(P X), i.e. each region's mean: `pool_weights[v] = 1 / |region|`.
//! - unpooling: Pᵀ Z, i.e. each vertex takes its region's value: `Z[assignment[v]]`.
//! - pooled adjacency: P A Pᵀ with A the mesh's symmetric 0/1 edge adjacency (no self loops),
//!   kept as sorted (row, col, count) triples; entry (k, j) counts directed mesh edges from
//!   region k to region j.
//! - neighbourhood tables for graph convolution on both levels (mesh graph A; pooled graph =
//!   the off-diagonal support of P A Pᵀ): row i lists i itself, then its neighbours ascending,
//!   padded to a common width with i and weight 0; weights are the renormalised
//!   D̃^-1/2 (A + I) D̃^-1/2 of Kipf & Welling, w_ij = 1 / sqrt((deg_i + 1)(deg_j + 1)),
//!   computed in f64 and rounded to f32.
//!
//! The trainer calls this code through the binding `faceret_py`
//! (`python/faceret_train/core/tables.py`); `tests/vectors/` keeps the tables of fixed meshes.

use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};
use crate::landmarks::squared_distance;

/// A padded neighbour list: `indices[i * width .. (i + 1) * width]` with `weights` alike.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct NeighborTable {
    pub width: usize,
    pub indices: Vec<u32>,
    pub weights: Vec<f32>,
}

/// The most neighbours one vertex may have. Real face meshes stay far below it (the
/// ICT-FaceKit head: 32, faceret's demo pair: 8). The padded tables hold `nodes × (most
/// neighbours + 1)` entries, so without a limit one huge polygon (fan-split, its first corner
/// joins every other) would make them quadratic in the mesh: 26,719 corners, over 4 GB.
pub const MAX_NEIGHBOURS: usize = 256;

impl NeighborTable {
    pub fn node_count(&self) -> usize {
        self.indices.len().checked_div(self.width).unwrap_or(0)
    }

    /// Builds the table from sorted, unique undirected edges (low, high) on `n` nodes. Fails
    /// when an edge is not a pair of nodes or a node has more than [`MAX_NEIGHBOURS`].
    pub fn from_edges(n: usize, edges: &[(u32, u32)]) -> Result<Self> {
        if let Some(&(a, b)) = edges
            .iter()
            .find(|&&(a, b)| a as usize >= n || b as usize >= n)
        {
            return Err(Error::invalid(
                "neighbour table",
                format!("edge ({a}, {b}) is not a pair of the {n} nodes"),
            ));
        }
        let mut degree = vec![0usize; n];
        for &(a, b) in edges {
            degree[a as usize] += 1;
            degree[b as usize] += 1;
        }
        if let Some(v) = degree.iter().position(|&d| d > MAX_NEIGHBOURS) {
            return Err(too_many_neighbours(v, degree[v]));
        }
        let mut neighbors: Vec<Vec<u32>> = degree.iter().map(|&d| Vec::with_capacity(d)).collect();
        for &(a, b) in edges {
            neighbors[a as usize].push(b);
            neighbors[b as usize].push(a);
        }
        for list in &mut neighbors {
            list.sort_unstable();
        }
        let width = 1 + neighbors.iter().map(Vec::len).max().unwrap_or(0);
        let mut indices = Vec::with_capacity(n * width);
        let mut weights = Vec::with_capacity(n * width);
        for (i, list) in neighbors.iter().enumerate() {
            let di = list.len() as f64 + 1.0;
            indices.push(i as u32);
            weights.push((1.0 / (di * di).sqrt()) as f32);
            for &j in list {
                let dj = neighbors[j as usize].len() as f64 + 1.0;
                indices.push(j);
                weights.push((1.0 / (di * dj).sqrt()) as f32);
            }
            for _ in list.len() + 1..width {
                indices.push(i as u32);
                weights.push(0.0);
            }
        }
        Ok(NeighborTable {
            width,
            indices,
            weights,
        })
    }
}

/// The error for a vertex past [`MAX_NEIGHBOURS`] (the same words as the Python side's).
fn too_many_neighbours(vertex: usize, degree: usize) -> Error {
    Error::invalid(
        "pooling tables",
        format!(
            "vertex {vertex} has {degree} neighbours, more than the {MAX_NEIGHBOURS} faceret \
             takes (the neighbour tables are padded to the most neighbours of any vertex): \
             split the huge polygon it is a corner of into smaller faces"
        ),
    )
}

/// Everything the network needs about one character's mesh.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PoolingTables {
    /// The 88 landmark vertex indices.
    pub landmarks: Vec<u32>,
    /// Landmark region of each vertex (also the unpooling map).
    pub assignment: Vec<u32>,
    /// Vertices per region.
    pub region_sizes: Vec<u32>,
    /// 1 / |region of v|, the degree normalisation of P.
    pub pool_weights: Vec<f32>,
    /// P A Pᵀ as sorted (row, col, count) triples, zeros left out.
    pub pooled_adjacency: Vec<(u32, u32, u32)>,
    pub mesh_neighbors: NeighborTable,
    pub pooled_neighbors: NeighborTable,
}

impl PoolingTables {
    /// Computes all tables for a rest mesh (`positions`, unique `edges` as from
    /// [`crate::Mesh::edges`]) and its landmarks. Fails when a landmark is past the mesh or
    /// a region would be empty (two landmarks on one vertex).
    pub fn compute(
        positions: &[[f32; 3]],
        edges: &[(u32, u32)],
        landmarks: &[u32],
    ) -> Result<Self> {
        let v_count = positions.len();
        if landmarks.is_empty() {
            return Err(Error::invalid("pooling tables", "no landmarks"));
        }
        if let Some(&bad) = landmarks.iter().find(|&&l| l as usize >= v_count) {
            return Err(Error::invalid(
                "pooling tables",
                format!("landmark vertex {bad} is past the mesh ({v_count} vertices)"),
            ));
        }
        if let Some(&(a, b)) = edges
            .iter()
            .find(|&&(a, b)| a as usize >= v_count || b as usize >= v_count || a >= b)
        {
            return Err(Error::invalid(
                "pooling tables",
                format!("edge ({a}, {b}) is not a (low, high) pair of mesh vertices"),
            ));
        }
        // before the assignment: a vertex with too many neighbours fails fast and first
        let mesh_neighbors = NeighborTable::from_edges(v_count, edges)?;
        let assignment = assign_regions(positions, edges, landmarks);
        let mut region_sizes = vec![0u32; landmarks.len()];
        for &k in &assignment {
            region_sizes[k as usize] += 1;
        }
        if let Some(k) = region_sizes.iter().position(|&s| s == 0) {
            return Err(Error::invalid(
                "pooling tables",
                format!(
                    "landmark {k} (vertex {}) owns no vertex: another landmark is the same vertex",
                    landmarks[k]
                ),
            ));
        }
        let pool_weights = assignment
            .iter()
            .map(|&k| (1.0 / f64::from(region_sizes[k as usize])) as f32)
            .collect();
        let pooled_adjacency = pooled_adjacency(&assignment, edges);
        let pooled_edges: Vec<(u32, u32)> = pooled_adjacency
            .iter()
            .filter(|&&(k, j, _)| k < j)
            .map(|&(k, j, _)| (k, j))
            .collect();
        Ok(PoolingTables {
            landmarks: landmarks.to_vec(),
            mesh_neighbors,
            pooled_neighbors: NeighborTable::from_edges(landmarks.len(), &pooled_edges)?,
            assignment,
            region_sizes,
            pool_weights,
            pooled_adjacency,
        })
    }
}

/// Hop count standing for "not connected".
pub const UNREACHABLE: u32 = u32::MAX;

/// Nearest landmark of each vertex (Euclidean, f64). Exact ties — as when the upper and lower
/// inner-lip landmarks of a closed mouth sit on one spot — go to the landmark fewer mesh edges
/// away, then to the lower landmark index. So the lower lip pools with the lower-lip landmark.
pub fn assign_regions(positions: &[[f32; 3]], edges: &[(u32, u32)], landmarks: &[u32]) -> Vec<u32> {
    let anchors: Vec<[f64; 3]> = landmarks
        .iter()
        .map(|&l| positions[l as usize].map(f64::from))
        .collect();
    let mut assignment = Vec::with_capacity(positions.len());
    // Tied vertices and their best squared distance; the tied landmarks are found again from
    // it, so memory stays a few bytes per vertex whatever the ties (a mesh of a million
    // coincident vertices ties every landmark everywhere).
    let mut tied: Vec<(u32, f64)> = Vec::new();
    for (v, &p) in positions.iter().enumerate() {
        let mut best = (f64::INFINITY, 0u32);
        let mut tie = false;
        for (k, &a) in anchors.iter().enumerate() {
            let d = squared_distance(p, a);
            if d < best.0 {
                best = (d, k as u32);
                tie = false;
            } else if d == best.0 {
                tie = true;
            }
        }
        assignment.push(best.1);
        if tie {
            tied.push((v as u32, best.0));
        }
    }
    if !tied.is_empty() {
        break_ties_by_hops(
            positions,
            edges,
            &anchors,
            landmarks,
            &tied,
            &mut assignment,
        );
    }
    assignment
}

/// Each tied vertex goes to the landmark, among those at its best distance, fewest mesh edges
/// away, then the lowest index: landmarks are visited in index order with one hop-distance
/// array at a time, so memory is one array of the mesh's size, not one per landmark.
fn break_ties_by_hops(
    positions: &[[f32; 3]],
    edges: &[(u32, u32)],
    anchors: &[[f64; 3]],
    landmarks: &[u32],
    tied: &[(u32, f64)],
    assignment: &mut [u32],
) {
    let adjacency = adjacency_lists(positions.len(), edges);
    let at_best = |k: usize, &(v, best): &(u32, f64)| {
        squared_distance(positions[v as usize], anchors[k]) == best
    };
    let mut best_hops = vec![(UNREACHABLE, u32::MAX); tied.len()];
    for (k, &landmark) in landmarks.iter().enumerate() {
        if !tied.iter().any(|t| at_best(k, t)) {
            continue;
        }
        let hops = hop_distances(&adjacency, landmark);
        for (t, best) in tied.iter().zip(best_hops.iter_mut()) {
            let candidate = (hops[t.0 as usize], k as u32);
            if at_best(k, t) && candidate < *best {
                *best = candidate;
                assignment[t.0 as usize] = k as u32;
            }
        }
    }
}

/// Neighbour lists of the undirected graph given by `edges`.
pub fn adjacency_lists(n: usize, edges: &[(u32, u32)]) -> Vec<Vec<u32>> {
    let mut adjacency = vec![Vec::new(); n];
    for &(a, b) in edges {
        adjacency[a as usize].push(b);
        adjacency[b as usize].push(a);
    }
    adjacency
}

/// Breadth-first edge counts from `source`; [`UNREACHABLE`] off its component.
pub fn hop_distances(adjacency: &[Vec<u32>], source: u32) -> Vec<u32> {
    let mut dist = vec![UNREACHABLE; adjacency.len()];
    let mut queue = std::collections::VecDeque::from([source]);
    dist[source as usize] = 0;
    while let Some(u) = queue.pop_front() {
        let next = dist[u as usize] + 1;
        for &w in &adjacency[u as usize] {
            if dist[w as usize] == UNREACHABLE {
                dist[w as usize] = next;
                queue.push_back(w);
            }
        }
    }
    dist
}

/// P A Pᵀ for a symmetric 0/1 adjacency given by unique undirected edges.
fn pooled_adjacency(assignment: &[u32], edges: &[(u32, u32)]) -> Vec<(u32, u32, u32)> {
    let mut pairs: Vec<(u32, u32)> = Vec::with_capacity(edges.len() * 2);
    for &(a, b) in edges {
        let (ka, kb) = (assignment[a as usize], assignment[b as usize]);
        pairs.push((ka, kb));
        pairs.push((kb, ka));
    }
    pairs.sort_unstable();
    let mut out: Vec<(u32, u32, u32)> = Vec::new();
    for (k, j) in pairs {
        match out.last_mut() {
            Some(last) if last.0 == k && last.1 == j => last.2 += 1,
            _ => out.push((k, j, 1)),
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A 3×3 grid of two triangles per cell: vertices 0..9, row-major.
    fn grid3() -> (Vec<[f32; 3]>, Vec<(u32, u32)>) {
        let pos: Vec<[f32; 3]> = (0..9)
            .map(|i| [(i % 3) as f32, (i / 3) as f32, 0.0])
            .collect();
        let mesh = crate::Mesh {
            positions: pos.clone(),
            triangles: vec![
                [0, 1, 4],
                [0, 4, 3],
                [1, 2, 5],
                [1, 5, 4],
                [3, 4, 7],
                [3, 7, 6],
                [4, 5, 8],
                [4, 8, 7],
            ],
            ..Default::default()
        };
        (pos, mesh.edges())
    }

    #[test]
    fn ties_go_to_the_lower_landmark() {
        let (pos, edges) = grid3();
        // Vertex 1 is at distance 1 from both landmarks 0 (vertex 0) and 1 (vertex 2).
        let t = PoolingTables::compute(&pos, &edges, &[0, 2, 8]).unwrap();
        assert_eq!(t.assignment[1], 0);
        assert_eq!(t.region_sizes.iter().sum::<u32>(), 9);
        assert_eq!(t.pool_weights[0], 1.0 / t.region_sizes[0] as f32);
    }

    #[test]
    fn pooled_adjacency_counts_directed_edges() {
        let (pos, edges) = grid3();
        let t = PoolingTables::compute(&pos, &edges, &[0, 8]).unwrap();
        let total: u32 = t.pooled_adjacency.iter().map(|e| e.2).sum();
        assert_eq!(total as usize, 2 * edges.len());
        let sym = |k, j| {
            t.pooled_adjacency
                .iter()
                .find(|e| e.0 == k && e.1 == j)
                .map(|e| e.2)
        };
        assert_eq!(sym(0, 1), sym(1, 0));
        assert_eq!(t.pooled_neighbors.width, 2);
    }

    #[test]
    fn neighbor_rows_start_with_self_and_are_normalised() {
        let (pos, edges) = grid3();
        let t = PoolingTables::compute(&pos, &edges, &[0, 8]).unwrap();
        let n = &t.mesh_neighbors;
        // Centre vertex 4 touches all 8 others in this triangulation? No: 6 (grid diagonals).
        let row = &n.indices[4 * n.width..5 * n.width];
        assert_eq!(row[0], 4);
        let w = &n.weights[4 * n.width..5 * n.width];
        assert!((w[0] - 1.0 / 7.0).abs() < 1e-7, "{w:?}");
    }

    #[test]
    fn coincident_landmarks_split_by_hops() {
        // Two strips that touch along a seam (like closed lips): vertices 0..3 on top,
        // 3..6 below at the same spots; no edge joins the strips.
        let pos: Vec<[f32; 3]> = (0..6).map(|i| [(i % 3) as f32, 0.0, 0.0]).collect();
        let edges = vec![(0, 1), (1, 2), (3, 4), (4, 5)];
        let t = PoolingTables::compute(&pos, &edges, &[1, 4]).unwrap();
        assert_eq!(t.assignment, vec![0, 0, 0, 1, 1, 1]);
        assert_eq!(
            hop_distances(&adjacency_lists(6, &edges), 0)[5],
            UNREACHABLE
        );
    }

    #[test]
    fn repeated_landmark_vertices_are_an_error() {
        let (pos, edges) = grid3();
        let err = PoolingTables::compute(&pos, &edges, &[0, 0])
            .unwrap_err()
            .to_string();
        assert!(err.contains("landmark 1"), "{err}");
    }
}
