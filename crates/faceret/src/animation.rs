//! Animations: either morph-target weights over time (compact; glTF, Live Link Face CSV) or
//! explicit per-frame vertex positions (OBJ sequences, retargeted output).

use crate::error::{Error, Result};
use crate::mesh::Mesh;

/// What an animation stores per frame.
#[derive(Debug, Clone, PartialEq)]
pub enum AnimationData {
    /// `values[frame * names.len() + i]` is the weight of the curve `names[i]`.
    Weights {
        names: Vec<String>,
        values: Vec<f32>,
    },
    /// `positions[frame * vertex_count + v]` is vertex `v` in that frame.
    Shapes {
        vertex_count: usize,
        positions: Vec<[f32; 3]>,
    },
}

/// A sequence of frames sampled at a fixed rate.
#[derive(Debug, Clone, PartialEq)]
pub struct Animation {
    pub name: String,
    pub fps: f32,
    pub data: AnimationData,
}

impl Animation {
    pub fn frame_count(&self) -> usize {
        match &self.data {
            AnimationData::Weights { names, values } => {
                values.len().checked_div(names.len()).unwrap_or(0)
            }
            AnimationData::Shapes {
                vertex_count,
                positions,
            } => positions.len().checked_div(*vertex_count).unwrap_or(0),
        }
    }

    /// Length in seconds (time of the last frame).
    pub fn duration(&self) -> f32 {
        let n = self.frame_count();
        if n == 0 || self.fps <= 0.0 {
            0.0
        } else {
            (n - 1) as f32 / self.fps
        }
    }

    /// The weights of one frame, when this is a weights animation.
    pub fn frame_weights(&self, frame: usize) -> Option<&[f32]> {
        match &self.data {
            AnimationData::Weights { names, values } => {
                let k = names.len();
                values.get(frame * k..(frame + 1) * k)
            }
            AnimationData::Shapes { .. } => None,
        }
    }

    /// Vertex positions of `frame` on `rig`: weights are matched to the rig's morph targets by
    /// name (see [`crate::names`]); shape frames must have the rig's vertex count.
    pub fn frame_shape(&self, rig: &Mesh, frame: usize, out: &mut Vec<[f32; 3]>) -> Result<()> {
        let n = self.frame_count();
        if frame >= n {
            return Err(Error::invalid(
                &self.name,
                format!("frame {frame} is past the last frame ({n} frames)"),
            ));
        }
        match &self.data {
            AnimationData::Weights { names, values } => {
                let binding = crate::names::bind_curves(names, rig)?;
                let k = names.len();
                let weights = binding.rig_weights(&values[frame * k..(frame + 1) * k]);
                rig.blend_into(&weights, out);
                Ok(())
            }
            AnimationData::Shapes {
                vertex_count,
                positions,
            } => {
                if *vertex_count != rig.vertex_count() {
                    return Err(Error::invalid(
                        &self.name,
                        format!(
                            "frames have {vertex_count} vertices but the mesh has {}",
                            rig.vertex_count()
                        ),
                    ));
                }
                out.clear();
                out.extend_from_slice(&positions[frame * vertex_count..(frame + 1) * vertex_count]);
                Ok(())
            }
        }
    }
}
