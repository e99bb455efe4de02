//! The landmark editor's state: the 68 ibug landmarks placed one by one on mesh vertices, in
//! order, with moves, clears and undo; the 20 extra ones derived by `faceret::landmarks` once
//! all 68 are placed; saved as the project's landmark file.

use std::path::{Path, PathBuf};

use faceret::landmarks::{derive_extra, LandmarkFile, IBUG_COUNT};

/// Why an edit was refused.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum EditError {
    #[error("vertex {vertex} is not a vertex of the mesh ({vertex_count} vertices)")]
    NotAVertex { vertex: u32, vertex_count: usize },
    #[error("vertex {vertex} is already landmark {landmark}")]
    Taken { vertex: u32, landmark: usize },
    #[error("landmark {0} is not one of the 68 editable ones")]
    NoSuchLandmark(usize),
    #[error("{missing} of the 68 landmarks are not placed yet (next: {next})")]
    Incomplete { missing: usize, next: usize },
    #[error("{0}")]
    Derive(String),
    #[error("{path}: refusing to overwrite an input of this session (save under a new name)")]
    OverwritesInput { path: PathBuf },
    #[error("{0}")]
    Save(String),
}

/// The 68 slots, the one the next click fills, and an undo history.
#[derive(Debug, Clone, PartialEq)]
pub struct LandmarkEditor {
    vertex_count: usize,
    slots: Vec<Option<u32>>,
    current: usize,
    history: Vec<(Vec<Option<u32>>, usize)>,
}

impl LandmarkEditor {
    /// An empty editor for a mesh of `vertex_count` vertices: the first click places 0.
    pub fn new(vertex_count: usize) -> Self {
        LandmarkEditor {
            vertex_count,
            slots: vec![None; IBUG_COUNT],
            current: 0,
            history: Vec::new(),
        }
    }

    /// Starts from existing landmarks (the first 68 of `indices` are used; ones past the mesh
    /// or repeated are left unplaced).
    pub fn from_indices(vertex_count: usize, indices: &[u32]) -> Self {
        let mut editor = LandmarkEditor::new(vertex_count);
        for (i, &v) in indices.iter().take(IBUG_COUNT).enumerate() {
            if (v as usize) < vertex_count && !editor.slots.contains(&Some(v)) {
                editor.slots[i] = Some(v);
            }
        }
        editor.current = editor.next_unplaced(0).unwrap_or(0);
        editor
    }

    pub fn vertex_count(&self) -> usize {
        self.vertex_count
    }

    /// The landmark the next placement fills.
    pub fn current(&self) -> usize {
        self.current
    }

    pub fn slots(&self) -> &[Option<u32>] {
        &self.slots
    }

    pub fn placed_count(&self) -> usize {
        self.slots.iter().filter(|s| s.is_some()).count()
    }

    pub fn is_complete(&self) -> bool {
        self.placed_count() == IBUG_COUNT
    }

    /// The landmark at `vertex`, if one is there.
    pub fn landmark_at(&self, vertex: u32) -> Option<usize> {
        self.slots.iter().position(|&s| s == Some(vertex))
    }

    /// Makes `landmark` the one the next placement fills.
    pub fn select(&mut self, landmark: usize) -> Result<(), EditError> {
        if landmark >= IBUG_COUNT {
            return Err(EditError::NoSuchLandmark(landmark));
        }
        self.current = landmark;
        Ok(())
    }

    /// Selects the previous (`-1`) or next (`+1`) landmark, wrapping.
    pub fn select_relative(&mut self, delta: i64) {
        self.current = (self.current as i64 + delta).rem_euclid(IBUG_COUNT as i64) as usize;
    }

    /// Places the current landmark on `vertex`, then moves on to the next unplaced landmark
    /// (searching forward, wrapping; the next one when all are placed). Clicking the vertex
    /// the current landmark already has keeps it there; a vertex held by another landmark is
    /// refused.
    pub fn place(&mut self, vertex: u32) -> Result<(), EditError> {
        self.check_vertex(vertex)?;
        let current = self.current;
        if self.slots[current] != Some(vertex) {
            self.check_free(vertex, current)?;
            self.remember();
            self.slots[current] = Some(vertex);
        }
        // On to the next unplaced landmark; with all placed, simply the next one (so the 68
        // can be re-placed in order).
        self.current = self
            .next_unplaced(current + 1)
            .unwrap_or((current + 1) % IBUG_COUNT);
        Ok(())
    }

    /// Moves landmark `landmark` to `vertex` (a drag) without changing the current one.
    pub fn move_to(&mut self, landmark: usize, vertex: u32) -> Result<(), EditError> {
        if landmark >= IBUG_COUNT {
            return Err(EditError::NoSuchLandmark(landmark));
        }
        self.check_vertex(vertex)?;
        if self.slots[landmark] == Some(vertex) {
            return Ok(());
        }
        self.check_free(vertex, landmark)?;
        self.remember();
        self.slots[landmark] = Some(vertex);
        Ok(())
    }

    /// Removes the current landmark's vertex.
    pub fn clear_current(&mut self) {
        if self.slots[self.current].is_some() {
            self.remember();
            self.slots[self.current] = None;
        }
    }

    /// Removes every landmark (undoable).
    pub fn clear_all(&mut self) {
        if self.placed_count() > 0 {
            self.remember();
            self.slots = vec![None; IBUG_COUNT];
            self.current = 0;
        }
    }

    /// Takes back the last change; false when there is nothing to undo.
    pub fn undo(&mut self) -> bool {
        match self.history.pop() {
            Some((slots, current)) => {
                self.slots = slots;
                self.current = current;
                true
            }
            None => false,
        }
    }

    /// The 68 vertex indices, when all are placed.
    pub fn indices(&self) -> Result<Vec<u32>, EditError> {
        let placed: Option<Vec<u32>> = self.slots.iter().copied().collect();
        placed.ok_or_else(|| EditError::Incomplete {
            missing: IBUG_COUNT - self.placed_count(),
            next: self.next_unplaced(0).unwrap_or(0),
        })
    }

    /// The 20 extra landmarks derived from the 68 on a mesh with these rest `positions`.
    pub fn derived(&self, positions: &[[f32; 3]]) -> Result<Vec<u32>, EditError> {
        let base = self.indices()?;
        derive_extra(positions, &base).map_err(|e| EditError::Derive(e.to_string()))
    }

    /// The landmark file of the 68 with the 20 derived ones written out.
    pub fn to_file(&self, positions: &[[f32; 3]]) -> Result<LandmarkFile, EditError> {
        let extra = self.derived(positions)?;
        let file = LandmarkFile::new(self.indices()?, Some(extra));
        // The same checks every reader of the file makes.
        file.landmarks88(positions, "the edited landmarks")
            .map_err(|e| EditError::Derive(e.to_string()))?;
        Ok(file)
    }

    /// Saves the landmark file atomically at `path`, refusing any path in `inputs` (the
    /// files this session read: meshes, animations, landmark files).
    pub fn save(
        &self,
        path: &Path,
        positions: &[[f32; 3]],
        inputs: &[PathBuf],
    ) -> Result<LandmarkFile, EditError> {
        if inputs.iter().any(|input| same_file(input, path)) {
            return Err(EditError::OverwritesInput {
                path: path.to_path_buf(),
            });
        }
        let file = self.to_file(positions)?;
        file.save(path)
            .map_err(|e| EditError::Save(e.to_string()))?;
        Ok(file)
    }

    fn check_vertex(&self, vertex: u32) -> Result<(), EditError> {
        if (vertex as usize) < self.vertex_count {
            Ok(())
        } else {
            Err(EditError::NotAVertex {
                vertex,
                vertex_count: self.vertex_count,
            })
        }
    }

    fn check_free(&self, vertex: u32, except: usize) -> Result<(), EditError> {
        match self.landmark_at(vertex) {
            Some(landmark) if landmark != except => Err(EditError::Taken { vertex, landmark }),
            _ => Ok(()),
        }
    }

    fn remember(&mut self) {
        const MAX_HISTORY: usize = 256;
        if self.history.len() == MAX_HISTORY {
            self.history.remove(0);
        }
        self.history.push((self.slots.clone(), self.current));
    }

    fn next_unplaced(&self, from: usize) -> Option<usize> {
        (0..IBUG_COUNT)
            .map(|k| (from + k) % IBUG_COUNT)
            .find(|&i| self.slots[i].is_none())
    }
}

/// Whether two paths name the same file (by canonical path when both exist).
pub fn same_file(a: &Path, b: &Path) -> bool {
    match (a.canonicalize(), b.canonicalize()) {
        (Ok(x), Ok(y)) => x == y,
        _ => a == b,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn grid(n: usize) -> Vec<[f32; 3]> {
        (0..n * n)
            .map(|i| [(i % n) as f32, (i / n) as f32, 0.0])
            .collect()
    }

    fn place_all(editor: &mut LandmarkEditor) {
        for i in 0..IBUG_COUNT as u32 {
            editor.place(i * 7).unwrap();
        }
    }

    #[test]
    fn placing_fills_the_landmarks_in_order() {
        let mut e = LandmarkEditor::new(900);
        assert_eq!(e.current(), 0);
        e.place(10).unwrap();
        e.place(11).unwrap();
        assert_eq!(e.slots()[..3], [Some(10), Some(11), None]);
        assert_eq!(e.current(), 2);
        // Jump ahead; after placing, the next unplaced one after it is next.
        e.select(40).unwrap();
        e.place(400).unwrap();
        assert_eq!(e.current(), 41);
        // Going back to re-place an early one continues with the first gap after it.
        e.select(0).unwrap();
        e.place(20).unwrap();
        assert_eq!(e.slots()[0], Some(20));
        assert_eq!(e.current(), 2);
        assert_eq!(e.placed_count(), 3);
        assert!(matches!(e.select(68), Err(EditError::NoSuchLandmark(68))));
    }

    #[test]
    fn a_vertex_holds_one_landmark_and_must_exist() {
        let mut e = LandmarkEditor::new(100);
        e.place(5).unwrap();
        assert_eq!(
            e.place(5),
            Err(EditError::Taken {
                vertex: 5,
                landmark: 0
            })
        );
        assert_eq!(e.current(), 1, "a refused click changes nothing");
        assert!(matches!(e.place(100), Err(EditError::NotAVertex { .. })));
        // Re-clicking the current landmark's own vertex is fine.
        e.select(0).unwrap();
        e.place(5).unwrap();
        assert_eq!(e.landmark_at(5), Some(0));
    }

    #[test]
    fn move_clear_and_undo() {
        let mut e = LandmarkEditor::new(900);
        place_all(&mut e);
        assert!(e.is_complete());
        let current = e.current();
        assert_eq!(current, 0, "after the last one, back to the first");
        e.select(10).unwrap();
        e.place(700).unwrap();
        assert_eq!(
            (e.slots()[10], e.current()),
            (Some(700), 11),
            "re-placing walks on"
        );
        assert!(e.undo());
        e.select(current).unwrap();
        e.move_to(30, 899).unwrap();
        assert_eq!(e.slots()[30], Some(899));
        assert_eq!(
            e.current(),
            current,
            "a move does not change the current landmark"
        );
        assert!(matches!(
            e.move_to(30, 0),
            Err(EditError::Taken { landmark: 0, .. })
        ));
        e.select(12).unwrap();
        e.clear_current();
        assert!(!e.is_complete());
        assert!(matches!(
            e.indices(),
            Err(EditError::Incomplete {
                missing: 1,
                next: 12
            })
        ));
        assert!(e.undo());
        assert!(e.is_complete());
        assert!(e.undo());
        assert_eq!(e.slots()[30], Some(30 * 7));
        e.clear_all();
        assert_eq!(e.placed_count(), 0);
        assert!(e.undo());
        assert_eq!(e.placed_count(), 68);
        while e.undo() {}
        assert_eq!(e.placed_count(), 0);
    }

    #[test]
    fn from_indices_keeps_valid_distinct_ones() {
        let mut idx: Vec<u32> = (0..68).collect();
        idx[3] = 1; // repeats landmark 1
        idx[9] = 5000; // past the mesh
        let e = LandmarkEditor::from_indices(100, &idx);
        assert_eq!(e.placed_count(), 66);
        assert_eq!(e.slots()[3], None);
        assert_eq!(e.current(), 3);
    }

    #[test]
    fn derives_the_extra_20_and_saves_a_file_every_reader_accepts() {
        let pos = grid(30);
        let mut e = LandmarkEditor::new(pos.len());
        place_all(&mut e);
        let extra = e.derived(&pos).unwrap();
        let expected = derive_extra(&pos, &(0..68).map(|i| i * 7).collect::<Vec<u32>>()).unwrap();
        assert_eq!(extra, expected);
        let dir = tempfile::tempdir().unwrap();
        let out = dir.path().join("edited_landmarks.json");
        let input = dir.path().join("mesh.glb");
        std::fs::write(&input, b"x").unwrap();
        let file = e.save(&out, &pos, std::slice::from_ref(&input)).unwrap();
        let back = LandmarkFile::load(&out).unwrap();
        assert_eq!(back, file);
        let all = back.landmarks88(&pos, "back").unwrap();
        assert_eq!(all[..68], e.indices().unwrap()[..]);
        assert_eq!(all[68..], extra[..]);
        // Never over an input.
        let err = e
            .save(&input, &pos, std::slice::from_ref(&input))
            .unwrap_err();
        assert!(matches!(err, EditError::OverwritesInput { .. }));
        assert_eq!(std::fs::read(&input).unwrap(), b"x");
        // Incomplete landmarks are not saved.
        let partial = LandmarkEditor::new(pos.len());
        assert!(matches!(
            partial.save(&dir.path().join("p.json"), &pos, &[]),
            Err(EditError::Incomplete { missing: 68, .. })
        ));
    }
}
