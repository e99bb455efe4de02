//! Wavefront OBJ loading with our own line parser.
//!
//! Why not `tobj`: it re-indexes vertices per object and reports no line numbers. We need the
//! file's own vertex order and count (landmark indices refer to them) and errors a user can act
//! on (`file:line: problem`). Only geometry is read: `v` and `f`, plus `o`, `g` and `usemtl`
//! to split the triangles into [`Part`]s. Texture coordinates, normals, smoothing groups,
//! materials libraries, lines, points and unknown statements are ignored.

use std::path::Path;

use crate::error::{Error, Result};
use crate::mesh::{Mesh, Part};

/// The most parts an OBJ file may have. Each costs a few hundred bytes here and more in
/// whatever lists them (`faceret inspect`): 400,000 `g` lines (7 MB) took 1.4 GB. Real files
/// have tens. The trainer reads OBJ files with this reader too (`faceret_py`); the ICT-FaceKit
/// import's polygon reader (`python/faceret_train/characters/obj_polygons.py`) keeps the limit.
pub const MAX_PARTS: usize = 10_000;

/// Reads and parses an OBJ file. Bytes that are not UTF-8 (Latin-1 comments are common) are
/// replaced rather than rejected: they can only matter in names.
pub fn load_obj(path: &Path) -> Result<Mesh> {
    let bytes = crate::files::read_regular(path, crate::files::MAX_FILE_BYTES)?;
    parse_obj_bytes(&bytes, path)
}

/// Parses the bytes of an OBJ file as [`load_obj`] does (bytes that are not UTF-8 replaced);
/// `path` only names the source in errors.
pub fn parse_obj_bytes(bytes: &[u8], path: &Path) -> Result<Mesh> {
    parse_obj(&String::from_utf8_lossy(bytes), path)
}

/// Parses OBJ text; `path` only names the source in errors.
///
/// Polygons are fan-split `(0, i, i + 1)`, so a quad becomes `(0, 1, 2)` + `(0, 2, 3)` (the
/// split of the shared ICT-FaceKit data). Vertices keep the file's order, including those no
/// face uses. A part is named `object/group` (`""` when the file names neither) and starts
/// whenever the object, group or material changes before more faces follow.
pub fn parse_obj(text: &str, path: &Path) -> Result<Mesh> {
    let mut parser = Parser::default();
    // A UTF-8 byte order mark (Windows editors) is not part of the first line's keyword.
    let text = text.strip_prefix('\u{feff}').unwrap_or(text);
    for (index, line) in text.lines().enumerate() {
        parser
            .line(index + 1, line)
            .map_err(|message| Error::parse(path, index + 1, message))?;
    }
    parser.finish(path)
}

/// The object, group and material in effect: faces under one state form one part.
#[derive(Debug, Clone, Default, PartialEq)]
struct PartKey {
    object: String,
    group: String,
    material: Option<String>,
}

impl PartKey {
    fn part_name(&self) -> String {
        if self.object.is_empty() && self.group.is_empty() {
            String::new()
        } else {
            format!("{}/{}", self.object, self.group)
        }
    }
}

#[derive(Default)]
struct Parser {
    mesh: Mesh,
    key: PartKey,
    /// The key of the last part opened, to tell when a face starts a new part.
    open_key: Option<PartKey>,
    /// `(line, largest index)` of faces that refer past the vertices read so far: OBJ allows
    /// checking those only once every `v` is known.
    forward_refs: Vec<(usize, u32)>,
    line_number: usize,
    /// Reused per face to avoid an allocation per line.
    corners: Vec<u32>,
}

impl Parser {
    fn line(&mut self, number: usize, line: &str) -> std::result::Result<(), String> {
        self.line_number = number;
        let line = line.trim();
        let (keyword, rest) = match line.split_once(|c: char| c.is_ascii_whitespace()) {
            Some((k, r)) => (k, r.trim()),
            None => (line, ""),
        };
        // A trailing `# comment` ends the data of a line (names may hold '#', so only here).
        let data = || rest.split('#').next().unwrap_or_default();
        match keyword {
            "v" => self.vertex(data()),
            "f" | "fo" => self.face(data()),
            "o" => {
                self.key.object = rest.to_string();
                Ok(())
            }
            "g" => {
                self.key.group = rest.split_ascii_whitespace().collect::<Vec<_>>().join(" ");
                Ok(())
            }
            "usemtl" => {
                self.key.material = (!rest.is_empty()).then(|| rest.to_string());
                Ok(())
            }
            _ => Ok(()),
        }
    }

    /// `v x y z [w | r g b]`: components after the third are ignored.
    fn vertex(&mut self, rest: &str) -> std::result::Result<(), String> {
        let mut p = [0.0f32; 3];
        let mut tokens = rest.split_ascii_whitespace();
        for (axis, c) in p.iter_mut().enumerate() {
            let token = tokens.next().ok_or_else(|| {
                format!("a vertex needs 3 coordinates, this one has {axis} ('v {rest}')")
            })?;
            *c = parse_coordinate(token)?;
        }
        self.mesh.positions.push(p);
        Ok(())
    }

    fn face(&mut self, rest: &str) -> std::result::Result<(), String> {
        let known = self.mesh.positions.len();
        self.corners.clear();
        for token in rest.split_ascii_whitespace() {
            let index = resolve_index(token, known)?;
            self.corners.push(index);
        }
        if self.corners.len() < 3 {
            return Err(format!(
                "a face needs at least 3 vertices, this one has {} ('f {rest}')",
                self.corners.len()
            ));
        }
        if let Some(&largest) = self.corners.iter().max() {
            if largest as usize >= known {
                self.forward_refs.push((self.line_number, largest));
            }
        }
        self.open_part_if_needed()?;
        let c = &self.corners;
        for i in 1..c.len() - 1 {
            self.mesh.triangles.push([c[0], c[i], c[i + 1]]);
        }
        if let Some(part) = self.mesh.parts.last_mut() {
            part.triangle_count += c.len() - 2;
        }
        Ok(())
    }

    fn open_part_if_needed(&mut self) -> std::result::Result<(), String> {
        if self.open_key.as_ref() == Some(&self.key) {
            return Ok(());
        }
        if self.mesh.parts.len() >= MAX_PARTS {
            return Err(format!(
                "more than {MAX_PARTS} parts (runs of faces under one object, group and \
                 material): faceret reads at most {MAX_PARTS}"
            ));
        }
        self.mesh.parts.push(Part {
            name: self.key.part_name(),
            material: self.key.material.clone(),
            first_triangle: self.mesh.triangles.len(),
            triangle_count: 0,
            gltf: None,
        });
        self.open_key = Some(self.key.clone());
        Ok(())
    }

    fn finish(self, path: &Path) -> Result<Mesh> {
        let vertex_count = self.mesh.positions.len();
        if let Some(&(line, index)) = self
            .forward_refs
            .iter()
            .find(|&&(_, index)| index as usize >= vertex_count)
        {
            return Err(Error::parse(
                path,
                line,
                format!(
                    "face refers to vertex {} but the file has {vertex_count} vertices",
                    u64::from(index) + 1
                ),
            ));
        }
        if vertex_count == 0 {
            return Err(Error::format(
                path,
                "the OBJ file has no vertices ('v' lines)",
            ));
        }
        if self.mesh.triangles.is_empty() {
            return Err(Error::format(path, "the OBJ file has no faces ('f' lines)"));
        }
        self.mesh.validate(&path.display().to_string())?;
        Ok(self.mesh)
    }
}

fn parse_coordinate(token: &str) -> std::result::Result<f32, String> {
    let value: f32 = token
        .parse()
        .map_err(|_| format!("'{token}' is not a number"))?;
    if value.is_finite() {
        Ok(value)
    } else {
        Err(format!("coordinate '{token}' is not finite"))
    }
}

/// A face corner `v`, `v/vt`, `v//vn` or `v/vt/vn` → 0-based vertex index. Negative indices
/// count back from the last vertex read so far (`-1` is the latest). Positive indices past
/// `known` are accepted here and checked once the whole file is read.
fn resolve_index(token: &str, known: usize) -> std::result::Result<u32, String> {
    let first = token.split('/').next().unwrap_or_default();
    let value: i64 = first
        .parse()
        .map_err(|_| format!("face vertex '{token}' does not start with an integer index"))?;
    let resolved = match value {
        0 => {
            return Err(format!(
                "face vertex '{token}': OBJ indices start at 1, not 0"
            ))
        }
        v if v > 0 => v - 1,
        v => known as i64 + v,
    };
    if resolved < 0 {
        return Err(format!(
            "face vertex '{token}' refers before the first vertex ({known} vertices so far)"
        ));
    }
    u32::try_from(resolved).map_err(|_| format!("face vertex index '{token}' is too large"))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse(text: &str) -> Result<Mesh> {
        parse_obj(text, Path::new("test.obj"))
    }

    fn message(text: &str) -> String {
        parse(text).unwrap_err().to_string()
    }

    const SQUARE: &str = "v 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\n";

    #[test]
    fn quads_split_like_the_shared_data() {
        let mesh = parse(&format!("{SQUARE}f 1 2 3 4\n")).unwrap();
        assert_eq!(mesh.triangles, vec![[0, 1, 2], [0, 2, 3]]);
        assert_eq!(mesh.vertex_count(), 4);
    }

    #[test]
    fn ngons_fan_split_and_all_index_forms_parse() {
        let text = "v 0 0 0\nv 1 0 0\nv 2 1 0\nv 1 2 0\nv 0 1 0\nvt 0 0\nvn 0 0 1\n\
                    f 1/1 2/1/1 3//1 4 5/1/1\n";
        let mesh = parse(text).unwrap();
        assert_eq!(mesh.triangles, vec![[0, 1, 2], [0, 2, 3], [0, 3, 4]]);
    }

    #[test]
    fn negative_indices_are_relative_to_vertices_so_far() {
        let text = "v 0 0 0\nv 1 0 0\nv 0 1 0\nf -3 -2 -1\nv 5 5 5\nf -4 -3 -1\n";
        let mesh = parse(text).unwrap();
        assert_eq!(mesh.triangles, vec![[0, 1, 2], [0, 1, 3]]);
    }

    #[test]
    fn extra_vertex_components_and_unknown_statements_are_ignored() {
        let text = "mtllib x.mtl\nv 0 0 0 1 0 0\nv 1 0 0 0.5\nv 0 1 0 # top\ns 1\nl 1 2\n\
                    p 1\ncurv 0 1\nf 1 2 3 # the only face\n";
        let mesh = parse(text).unwrap();
        assert_eq!(mesh.positions[1], [1.0, 0.0, 0.0]);
        assert_eq!(mesh.triangle_count(), 1);
    }

    #[test]
    fn crlf_and_forward_references_are_fine() {
        let mesh = parse("f 1 2 3\r\nv 0 0 0\r\nv 1 0 0\r\nv 0 1 0\r\n").unwrap();
        assert_eq!(mesh.triangles, vec![[0, 1, 2]]);
    }

    #[test]
    fn parts_follow_object_group_and_material() {
        let text = format!(
            "{SQUARE}f 1 2 3\nusemtl skin\nf 1 3 4\nf 1 2 4\no head\ng face lips\n\
             usemtl skin\nf 1 2 3\nusemtl eye\ng eyes\nusemtl eye\nf 2 3 4\nusemtl unused\n"
        );
        let mesh = parse(&text).unwrap();
        let parts: Vec<_> = mesh
            .parts
            .iter()
            .map(|p| {
                (
                    p.name.as_str(),
                    p.material.as_deref(),
                    p.first_triangle,
                    p.triangle_count,
                )
            })
            .collect();
        assert_eq!(
            parts,
            vec![
                ("", None, 0, 1),
                ("", Some("skin"), 1, 2),
                ("head/face lips", Some("skin"), 3, 1),
                ("head/eyes", Some("eye"), 4, 1),
            ]
        );
    }

    #[test]
    fn truncated_number_names_file_and_line() {
        let m = message("v 0 0 0\nv 1 0 0\nv 0 1 1.5e\nf 1 2 3\n");
        assert!(m.starts_with("test.obj:3:"), "{m}");
        assert!(m.contains("1.5e"), "{m}");
    }

    #[test]
    fn short_vertex_and_short_face_are_errors() {
        let m = message("v 0 0 0\nv 1 0\n");
        assert!(
            m.starts_with("test.obj:2:") && m.contains("3 coordinates"),
            "{m}"
        );
        let m = message(&format!("{SQUARE}f 1 2\n"));
        assert!(
            m.starts_with("test.obj:5:") && m.contains("at least 3"),
            "{m}"
        );
    }

    #[test]
    fn non_finite_coordinates_are_errors() {
        for bad in ["nan", "inf", "-infinity", "NaN"] {
            let m = message(&format!("v 0 0 0\nv 1 {bad} 0\nv 0 1 0\nf 1 2 3\n"));
            assert!(
                m.starts_with("test.obj:2:") && m.contains("not finite"),
                "{m}"
            );
        }
    }

    #[test]
    fn bad_face_indices_report_the_face_line() {
        let m = message(&format!("{SQUARE}f 1 2 0\n"));
        assert!(
            m.starts_with("test.obj:5:") && m.contains("start at 1"),
            "{m}"
        );
        let m = message(&format!("{SQUARE}\nf 1 2 5\nv 0 0 1\nv 0 0 2\nf 1 2 9\n"));
        assert!(
            m.starts_with("test.obj:9:") && m.contains("vertex 9"),
            "{m}"
        );
        let m = message(&format!("{SQUARE}f 1 2 -5\n"));
        assert!(m.starts_with("test.obj:5:"), "{m}");
        let m = message(&format!("{SQUARE}f 1 2 x/1\n"));
        assert!(m.starts_with("test.obj:5:") && m.contains("'x/1'"), "{m}");
        let m = message(&format!("{SQUARE}f 1 2 99999999999\n"));
        assert!(m.starts_with("test.obj:5:"), "{m}");
    }

    #[test]
    fn empty_meshes_are_errors() {
        let m = message("# nothing\n");
        assert!(m.contains("test.obj") && m.contains("no vertices"), "{m}");
        let m = message(SQUARE);
        assert!(m.contains("test.obj") && m.contains("no faces"), "{m}");
    }

    #[test]
    fn missing_file_is_an_io_error_naming_it() {
        let m = load_obj(Path::new("/nonexistent/x.obj"))
            .unwrap_err()
            .to_string();
        assert!(m.contains("/nonexistent/x.obj"), "{m}");
    }

    /// The shared ICT-FaceKit head, when present: same corner positions and triangle count as
    /// `tobj` (which re-indexes, so only positions can be compared).
    #[test]
    fn ict_head_matches_tobj() {
        let path = Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("../../../shared/data/ict-facekit/obj/generic_neutral_mesh.obj");
        if !path.exists() {
            eprintln!("skipped: {} is absent", path.display());
            return;
        }
        let mesh = load_obj(&path).unwrap();
        let options = tobj::LoadOptions {
            triangulate: true,
            ..Default::default()
        };
        let (models, _materials) = tobj::load_obj(&path, &options).unwrap();
        let theirs: Vec<[f32; 3]> = models
            .iter()
            .flat_map(|m| {
                let p = &m.mesh.positions;
                m.mesh
                    .indices
                    .iter()
                    .map(move |&i| [0, 1, 2].map(|k| p[3 * i as usize + k]))
            })
            .collect();
        let ours: Vec<[f32; 3]> = mesh
            .triangles
            .iter()
            .flatten()
            .map(|&i| mesh.positions[i as usize])
            .collect();
        assert_eq!(ours.len(), theirs.len(), "triangle corner counts");
        assert!(ours == theirs, "corner positions differ from tobj");
        assert_eq!(mesh.vertex_count(), 26719);
    }
}
