//! What a retargeting run writes, and how: the output forms of `faceret run`, each bounded in
//! memory for any take length, and the checks that keep outputs off the inputs.
//!
//! Retargeted frames arrive as absolute positions of the target character B (the bundle's
//! `b_rest.glb` space, see [`crate::retarget`]) from a [`FrameSource`], which can replay them:
//! forms that need more than one look at the take ([`compact`]) make several passes instead of
//! keeping every frame in memory.
//!
//! | form | module | what the file holds | size |
//! |---|---|---|---|
//! | rig | [`rig`] | B's own morph targets and a weight per target per frame, solved by bounded least squares | targets + frames × targets |
//! | compact | [`compact`] | a few principal-component targets (weights in [0, 1]) and an always-on offset target | k targets + frames × k |
//! | exact | [`exact`] | one morph target per frame (`STEP` keys), limited to [`exact::MAX_FRAMES`] frames | frames × vertices + frames² |
//! | OBJ frames | [`obj`] | one OBJ per frame, streamed | frames × vertices |
//! | curves | [`curves`] | the rig's weights as a Live Link Face CSV (ARKit column names) | frames × targets |
//!
//! Any of the GLB forms can also go into the user's own file ([`into`]): the whole avatar kept,
//! the animation added to its face mesh. [`guard`] refuses outputs over anything the run reads;
//! [`units`] says how long a mesh unit is, for errors printed in mm.

pub mod compact;
pub mod curves;
pub mod exact;
pub mod guard;
pub mod into;
pub mod obj;
pub mod rig;
pub mod similarity;
pub mod stats;
pub mod units;

use crate::error::Result;

/// What a pass calls for every frame: `(frame index, positions)`.
pub type FrameVisitor<'a> = dyn FnMut(usize, &[[f32; 3]]) -> Result<()> + 'a;

/// Frames of one character that can be visited more than once, in order.
pub trait FrameSource {
    /// Frames in the take.
    fn frame_count(&self) -> usize;
    /// Vertices per frame.
    fn vertex_count(&self) -> usize;
    /// Calls `visit(frame, positions)` for every frame in order; `what` names the pass (for a
    /// progress display). Every pass gives the same frames.
    fn pass(&mut self, what: &str, visit: &mut FrameVisitor) -> Result<()>;
}

/// Frames already in memory (`frames × vertex_count` positions, frame-major).
#[derive(Debug, Clone, Copy)]
pub struct FramesInMemory<'a> {
    pub vertex_count: usize,
    pub positions: &'a [[f32; 3]],
}

impl FrameSource for FramesInMemory<'_> {
    fn frame_count(&self) -> usize {
        self.positions
            .len()
            .checked_div(self.vertex_count)
            .unwrap_or(0)
    }

    fn vertex_count(&self) -> usize {
        self.vertex_count
    }

    fn pass(&mut self, _what: &str, visit: &mut FrameVisitor) -> Result<()> {
        if self.vertex_count == 0 {
            return Ok(());
        }
        for (f, frame) in self.positions.chunks_exact(self.vertex_count).enumerate() {
            visit(f, frame)?;
        }
        Ok(())
    }
}

/// `frame - rest`, flattened (x, y, z per vertex), into `out`.
pub(crate) fn offsets_into(frame: &[[f32; 3]], rest: &[[f32; 3]], out: &mut Vec<f64>) {
    out.clear();
    for (p, r) in frame.iter().zip(rest) {
        for k in 0..3 {
            out.push(f64::from(p[k]) - f64::from(r[k]));
        }
    }
}

/// Euclidean distance of two points.
pub(crate) fn distance(a: [f32; 3], b: [f32; 3]) -> f32 {
    let d = [a[0] - b[0], a[1] - b[1], a[2] - b[2]];
    (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt()
}
