//! One OBJ file per retargeted frame: the target's triangles with that frame's positions,
//! written atomically as the frames stream (memory does not grow with the take). A frame with
//! a non-finite coordinate is an error, never a `v NaN NaN NaN` line.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use crate::error::{Error, Result};

/// The file name of frame `f` in an OBJ-sequence folder (`frame_00042.obj`), which the OBJ
/// sequence reader sorts back into order.
pub fn frame_file(dir: &Path, frame: usize) -> PathBuf {
    dir.join(format!("frame_{frame:05}.obj"))
}

/// One frame as OBJ text into `out` (cleared first).
pub fn obj_text(
    out: &mut String,
    triangles: &[[u32; 3]],
    positions: &[[f32; 3]],
    frame: usize,
) -> Result<()> {
    if let Some(v) = positions
        .iter()
        .position(|p| !p.iter().all(|c| c.is_finite()))
    {
        return Err(Error::invalid(
            format!("OBJ frame {frame}"),
            format!(
                "vertex {v} is not finite ({:?}); refusing to write it",
                positions[v]
            ),
        ));
    }
    out.clear();
    let _ = writeln!(out, "# faceret run: retargeted frame {frame}");
    for p in positions {
        let _ = writeln!(out, "v {} {} {}", p[0], p[1], p[2]);
    }
    for t in triangles {
        let _ = writeln!(out, "f {} {} {}", t[0] + 1, t[1] + 1, t[2] + 1);
    }
    Ok(())
}

/// Writes frame `frame` to [`frame_file`] of `dir`, reusing `scratch` for the text.
pub fn write_frame(
    dir: &Path,
    triangles: &[[u32; 3]],
    positions: &[[f32; 3]],
    frame: usize,
    scratch: &mut String,
) -> Result<()> {
    obj_text(scratch, triangles, positions, frame)?;
    crate::io::write_atomic(&frame_file(dir, frame), scratch.as_bytes())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn frames_read_back_and_non_finite_ones_are_refused() {
        let dir = tempfile::tempdir().unwrap();
        let tri = [[0u32, 1, 2]];
        let mut s = String::new();
        for f in 0..3 {
            let p = [[f as f32, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.5]];
            write_frame(dir.path(), &tri, &p, f, &mut s).unwrap();
        }
        let seq = crate::io::objseq::load_obj_sequence(dir.path()).unwrap();
        assert_eq!(seq.animations[0].frame_count(), 3);
        let bad = [[f32::NAN, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.5]];
        let e = write_frame(dir.path(), &tri, &bad, 3, &mut s).unwrap_err();
        assert!(e.to_string().contains("vertex 0 is not finite"), "{e}");
        assert!(!frame_file(dir.path(), 3).exists());
    }
}
