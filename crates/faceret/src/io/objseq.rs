//! A folder of OBJ frames (`frame_1.obj`, `frame_2.obj`, …) → a rest mesh and a
//! per-frame-positions [`Animation`].

use std::cmp::Ordering;
use std::path::{Path, PathBuf};

use crate::animation::{Animation, AnimationData};
use crate::error::{Error, Result};
use crate::io::obj::load_obj;
use crate::io::{Scene, DEFAULT_FPS};

/// [`load_obj_sequence_fps`] at [`DEFAULT_FPS`] (30): OBJ files carry no frame rate.
pub fn load_obj_sequence(dir: &Path) -> Result<Scene> {
    load_obj_sequence_fps(dir, DEFAULT_FPS)
}

/// Loads every `.obj` in `dir` (not recursing), in natural order of the file names
/// (`frame_2` before `frame_10`). All frames must share the first one's vertex count and
/// triangles; the scene's mesh is the first frame and its one animation holds every frame.
pub fn load_obj_sequence_fps(dir: &Path, fps: f32) -> Result<Scene> {
    if !(fps.is_finite() && fps > 0.0) {
        return Err(Error::invalid(
            dir.display().to_string(),
            format!("the frame rate must be positive, not {fps}"),
        ));
    }
    let files = obj_files(dir)?;
    let Some((first_path, rest)) = files.split_first() else {
        return Err(Error::format(dir, "the folder holds no .obj files"));
    };
    let first = load_obj(first_path)?;
    let mut positions = first.positions.clone();
    positions.reserve(rest.len() * first.vertex_count());
    for path in rest {
        let frame = load_obj(path)?;
        check_same_topology(&first, first_path, &frame, path)?;
        positions.extend_from_slice(&frame.positions);
    }
    let name = dir
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_else(|| dir.display().to_string());
    let animation = Animation {
        name,
        fps,
        data: AnimationData::Shapes {
            vertex_count: first.vertex_count(),
            positions,
        },
    };
    Ok(Scene {
        mesh: Some(first),
        animations: vec![animation],
    })
}

fn obj_files(dir: &Path) -> Result<Vec<PathBuf>> {
    let entries = std::fs::read_dir(dir).map_err(|e| Error::io(dir, e))?;
    let mut files = Vec::new();
    for entry in entries {
        let path = entry.map_err(|e| Error::io(dir, e))?.path();
        if path.is_file() && crate::io::extension(&path).as_deref() == Some("obj") {
            files.push(path);
        }
    }
    files.sort_by(|a, b| natural_cmp(&file_name(a), &file_name(b)));
    Ok(files)
}

fn file_name(path: &Path) -> String {
    path.file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default()
}

fn check_same_topology(
    first: &crate::mesh::Mesh,
    first_path: &Path,
    frame: &crate::mesh::Mesh,
    path: &Path,
) -> Result<()> {
    if frame.vertex_count() != first.vertex_count() {
        return Err(Error::format(
            path,
            format!(
                "has {} vertices but the first frame {} has {}",
                frame.vertex_count(),
                first_path.display(),
                first.vertex_count()
            ),
        ));
    }
    if frame.triangles != first.triangles {
        return Err(Error::format(
            path,
            format!(
                "has different triangles ({}) from the first frame {} ({})",
                frame.triangle_count(),
                first_path.display(),
                first.triangle_count()
            ),
        ));
    }
    Ok(())
}

/// Compares names with runs of digits taken as numbers, so `frame_2` < `frame_10`. Ties
/// (`frame_01` vs `frame_1`) fall back to plain string order, keeping the order total.
pub(crate) fn natural_cmp(a: &str, b: &str) -> Ordering {
    let (mut x, mut y) = (a, b);
    loop {
        match (x.is_empty(), y.is_empty()) {
            (true, true) => return a.cmp(b),
            (true, false) => return Ordering::Less,
            (false, true) => return Ordering::Greater,
            _ => {}
        }
        let (cx, rx) = split_chunk(x);
        let (cy, ry) = split_chunk(y);
        let order = match (is_digits(cx), is_digits(cy)) {
            (true, true) => compare_numbers(cx, cy),
            _ => cx.cmp(cy),
        };
        if order != Ordering::Equal {
            return order;
        }
        (x, y) = (rx, ry);
    }
}

/// The leading run of digits or of non-digits, and the rest.
fn split_chunk(s: &str) -> (&str, &str) {
    let digit = s.starts_with(|c: char| c.is_ascii_digit());
    let end = s
        .find(|c: char| c.is_ascii_digit() != digit)
        .unwrap_or(s.len());
    s.split_at(end)
}

fn is_digits(s: &str) -> bool {
    s.starts_with(|c: char| c.is_ascii_digit())
}

/// Digit strings of any length compared by value.
fn compare_numbers(a: &str, b: &str) -> Ordering {
    let a = a.trim_start_matches('0');
    let b = b.trim_start_matches('0');
    a.len().cmp(&b.len()).then_with(|| a.cmp(b))
}

#[cfg(test)]
mod tests {
    use super::*;

    const TRIANGLE: &str = "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n";

    #[test]
    fn natural_order_takes_numbers_as_numbers() {
        let mut names = vec![
            "frame_10.obj",
            "frame_2.obj",
            "frame_1.obj",
            "a.obj",
            "frame_02.obj",
        ];
        names.sort_by(|a, b| natural_cmp(a, b));
        assert_eq!(
            names,
            [
                "a.obj",
                "frame_1.obj",
                "frame_02.obj",
                "frame_2.obj",
                "frame_10.obj"
            ]
        );
        assert_eq!(
            natural_cmp("x99999999999999999999999", "x100000000000000000000000"),
            Ordering::Less
        );
    }

    #[test]
    fn frames_load_in_natural_order() {
        let dir = tempfile::tempdir().unwrap();
        for (name, x) in [("f_10.obj", 10.0), ("f_2.obj", 2.0), ("f_1.obj", 1.0)] {
            let text = TRIANGLE.replacen("v 0 0 0", &format!("v {x} 0 0"), 1);
            std::fs::write(dir.path().join(name), text).unwrap();
        }
        std::fs::write(dir.path().join("notes.txt"), "not a frame").unwrap();
        let scene = load_obj_sequence_fps(dir.path(), 24.0).unwrap();
        let animation = &scene.animations[0];
        assert_eq!(animation.fps, 24.0);
        assert_eq!(animation.frame_count(), 3);
        let AnimationData::Shapes { positions, .. } = &animation.data else {
            panic!("shapes expected");
        };
        let xs: Vec<f32> = positions.chunks(3).map(|f| f[0][0]).collect();
        assert_eq!(xs, [1.0, 2.0, 10.0]);
        assert_eq!(scene.mesh.unwrap().positions[0][0], 1.0);
    }

    #[test]
    fn mismatched_frames_and_empty_folders_are_errors() {
        let dir = tempfile::tempdir().unwrap();
        let m = load_obj_sequence(dir.path()).unwrap_err().to_string();
        assert!(m.contains("no .obj files"), "{m}");
        std::fs::write(dir.path().join("a1.obj"), TRIANGLE).unwrap();
        std::fs::write(dir.path().join("a2.obj"), format!("{TRIANGLE}v 1 1 1\n")).unwrap();
        let m = load_obj_sequence(dir.path()).unwrap_err().to_string();
        assert!(
            m.contains("a2.obj") && m.contains("4 vertices") && m.contains("has 3"),
            "{m}"
        );
        std::fs::write(
            dir.path().join("a2.obj"),
            TRIANGLE.replace("f 1 2 3", "f 1 3 2"),
        )
        .unwrap();
        let m = load_obj_sequence(dir.path()).unwrap_err().to_string();
        assert!(
            m.contains("a2.obj") && m.contains("different triangles"),
            "{m}"
        );
    }
}
