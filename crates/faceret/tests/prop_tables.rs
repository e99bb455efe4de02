//! Property tests of the pooling tables on random small meshes (random points, random
//! triangles, random landmark vertices; coordinates on a coarse grid half the time, so exact
//! distance ties and coincident points happen): the assignment is the nearest landmark, pooling
//! is a region mean, the neighbour tables and the pooled adjacency are symmetric, and the only
//! refusal is a landmark left without a vertex.

use faceret::landmarks::squared_distance;
use faceret::tables::{NeighborTable, PoolingTables, MAX_NEIGHBOURS};
use faceret::Mesh;
use proptest::prelude::*;

fn mesh_strategy() -> impl Strategy<Value = (Mesh, Vec<u32>)> {
    (3usize..40, any::<bool>())
        .prop_flat_map(|(n, grid)| {
            let coordinate = if grid {
                (0i32..4).prop_map(|c| c as f32 * 0.5).boxed()
            } else {
                (-1000i32..1000).prop_map(|c| c as f32 * 1e-3).boxed()
            };
            let points =
                prop::collection::vec([coordinate.clone(), coordinate.clone(), coordinate], n);
            let triangle = [0..n as u32, 0..n as u32, 0..n as u32];
            let triangles = prop::collection::vec(triangle, 1..60);
            let landmarks =
                prop::sample::subsequence((0..n as u32).collect::<Vec<_>>(), 1..n.min(12));
            (points, triangles, landmarks)
        })
        .prop_map(|(positions, triangles, landmarks)| {
            let mesh = Mesh {
                positions,
                triangles,
                ..Default::default()
            };
            (mesh, landmarks)
        })
}

/// Row `i` of a neighbour table without its padding: (neighbour, weight) after `i` itself.
fn row(t: &NeighborTable, i: usize) -> Vec<(u32, f32)> {
    let w = t.width;
    let idx = &t.indices[i * w..(i + 1) * w];
    let wts = &t.weights[i * w..(i + 1) * w];
    idx.iter()
        .zip(wts)
        .skip(1)
        .filter(|(_, &x)| x != 0.0)
        .map(|(&j, &x)| (j, x))
        .collect()
}

fn check_neighbor_table(t: &NeighborTable, n: usize, edges: &[(u32, u32)]) {
    assert_eq!(t.node_count(), n);
    let mut degree = vec![0usize; n];
    for &(a, b) in edges {
        degree[a as usize] += 1;
        degree[b as usize] += 1;
    }
    assert_eq!(t.width, 1 + degree.iter().copied().max().unwrap_or(0));
    for i in 0..n {
        let w = t.width;
        assert_eq!(t.indices[i * w], i as u32, "row {i} starts with itself");
        let r = row(t, i);
        assert_eq!(r.len(), degree[i], "row {i}");
        assert!(
            r.windows(2).all(|p| p[0].0 < p[1].0),
            "row {i} ascending: {r:?}"
        );
        for slot in 1 + r.len()..w {
            assert_eq!(
                (t.indices[i * w + slot], t.weights[i * w + slot]),
                (i as u32, 0.0)
            );
        }
        for &(j, x) in &r {
            // symmetric, with the same weight both ways (Kipf's 1/sqrt((d_i+1)(d_j+1)))
            let back = row(t, j as usize);
            assert!(
                back.contains(&(i as u32, x)),
                "{i}→{j} but not back: {back:?}"
            );
            let want = 1.0 / (((degree[i] + 1) * (degree[j as usize] + 1)) as f64).sqrt();
            assert_eq!(x, want as f32);
        }
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(300))]

    #[test]
    fn tables_of_any_mesh((mesh, landmarks) in mesh_strategy()) {
        let edges = mesh.edges();
        let n = mesh.vertex_count();
        match PoolingTables::compute(&mesh.positions, &edges, &landmarks) {
            Err(e) => {
                // the only refusal: two landmarks on one spot leave one of them no vertex
                let m = e.to_string();
                prop_assert!(m.contains("owns no vertex"), "{}", m);
                let spots: Vec<[f32; 3]> =
                    landmarks.iter().map(|&l| mesh.positions[l as usize]).collect();
                let coincident = (0..spots.len())
                    .any(|i| (0..i).any(|j| spots[i] == spots[j]));
                prop_assert!(coincident, "refused without coincident landmarks: {}", m);
            }
            Ok(t) => {
                prop_assert_eq!(t.assignment.len(), n);
                // each vertex belongs to its nearest landmark
                for (v, &k) in t.assignment.iter().enumerate() {
                    let p = mesh.positions[v];
                    let d = |l: u32| squared_distance(p, mesh.positions[l as usize].map(f64::from));
                    let mine = d(landmarks[k as usize]);
                    prop_assert!(landmarks.iter().all(|&l| mine <= d(l)), "vertex {}", v);
                }
                // a landmark vertex belongs to its own region unless another landmark shares it
                // (never: coincident landmarks are refused)
                for (k, &l) in landmarks.iter().enumerate() {
                    let spot = mesh.positions[l as usize];
                    let shared = landmarks.iter().any(|&o| o != l && mesh.positions[o as usize] == spot);
                    if !shared {
                        prop_assert_eq!(t.assignment[l as usize], k as u32);
                    }
                }
                // pooling is a region mean: weights 1/|region|, summing to 1 in every region
                let mut sizes = vec![0u32; landmarks.len()];
                for &k in &t.assignment {
                    sizes[k as usize] += 1;
                }
                prop_assert_eq!(&t.region_sizes, &sizes);
                let mut sums = vec![0.0f64; landmarks.len()];
                for (v, &k) in t.assignment.iter().enumerate() {
                    prop_assert_eq!(t.pool_weights[v], (1.0 / f64::from(sizes[k as usize])) as f32);
                    sums[k as usize] += f64::from(t.pool_weights[v]);
                }
                prop_assert!(sums.iter().all(|s| (s - 1.0).abs() < 1e-5), "{:?}", sums);
                // the pooled adjacency is symmetric and counts every directed mesh edge once
                let total: u32 = t.pooled_adjacency.iter().map(|e| e.2).sum();
                prop_assert_eq!(total as usize, 2 * edges.len());
                for &(k, j, c) in &t.pooled_adjacency {
                    prop_assert!(t.pooled_adjacency.contains(&(j, k, c)));
                }
                check_neighbor_table(&t.mesh_neighbors, n, &edges);
                let pooled: Vec<(u32, u32)> = t
                    .pooled_adjacency
                    .iter()
                    .filter(|e| e.0 < e.1)
                    .map(|e| (e.0, e.1))
                    .collect();
                check_neighbor_table(&t.pooled_neighbors, landmarks.len(), &pooled);
            }
        }
    }

    /// Any graph whose degrees stay within the limit is taken; one past it is refused.
    #[test]
    fn the_neighbour_limit_is_exact(extra in 0usize..4, n in (MAX_NEIGHBOURS + 2)..(MAX_NEIGHBOURS + 40)) {
        let star = |arms: usize| -> Vec<(u32, u32)> { (1..=arms as u32).map(|j| (0, j)).collect() };
        prop_assert!(NeighborTable::from_edges(n, &star(MAX_NEIGHBOURS)).is_ok());
        let m = NeighborTable::from_edges(n, &star(MAX_NEIGHBOURS + 1 + extra.min(n - MAX_NEIGHBOURS - 2)))
            .unwrap_err()
            .to_string();
        prop_assert!(m.contains("vertex 0 has"), "{}", m);
    }
}
