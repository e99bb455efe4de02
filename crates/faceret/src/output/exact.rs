//! The exact form: one morph target per frame, played by `STEP` keys (see
//! [`crate::io::gltf_write`]). Every frame is stored as retargeted, so the file and its weights
//! grow with the take: `frames × vertices × 24` bytes of targets (positions and normals) plus
//! `frames²` weights, and clients evaluate every target each frame (Blender plays a
//! 1913-frame file at ~5 fps). It is therefore an explicit choice with a limit, checked before
//! any work: at most [`MAX_FRAMES`] frames and [`MAX_BYTES`] of file.

use crate::error::{Error, Result};

/// The most frames the exact form stores (33 s at 30 fps).
pub const MAX_FRAMES: usize = 1000;
/// The largest exact-form file (the writer holds it in memory about twice while assembling).
pub const MAX_BYTES: u64 = 512 << 20;

/// The size of an exact-form file of `frames` frames of `vertices` vertices (targets with
/// positions and normals, one weight per target per key), without the rest mesh.
pub fn estimated_bytes(frames: usize, vertices: usize) -> u64 {
    let f = frames as u64;
    f * vertices as u64 * 24 + f * f * 4 + f * 4
}

/// Refuses a take the exact form should not store, saying why and what to use instead.
pub fn check_limits(frames: usize, vertices: usize, fps: f32) -> Result<()> {
    let bytes = estimated_bytes(frames, vertices);
    if frames > MAX_FRAMES || bytes > MAX_BYTES {
        return Err(Error::invalid(
            "--exact",
            format!(
                "the exact form stores one morph target per frame: {frames} frames ({:.1} s at \
                 {fps} fps) of {vertices} vertices would be {:.0} MB with {frames}² weights, and \
                 clients slow down with every target; it is limited to {MAX_FRAMES} frames and \
                 {} MB. Use the default output (B's rig, or --compact) for long takes, or \
                 --obj-seq for every frame as it is",
                frames as f32 / fps,
                bytes as f64 / 1e6,
                MAX_BYTES / 1_000_000
            ),
        ));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn long_takes_are_refused_with_the_numbers() {
        assert!(check_limits(1000, 3207, 30.0).is_ok());
        let e = check_limits(1913, 3207, 30.0).unwrap_err().to_string();
        assert!(
            e.contains("1913 frames") && e.contains("limited to 1000"),
            "{e}"
        );
        assert!(check_limits(900, 30_000, 30.0).is_err(), "650 MB");
        assert_eq!(estimated_bytes(2, 10), 2 * 10 * 24 + 16 + 8);
    }
}
