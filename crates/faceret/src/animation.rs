//! Animations: either morph-target weights over time (compact; glTF, Live Link Face CSV) or
//! explicit per-frame vertex positions (OBJ sequences, retargeted output); and
//! [`RigSampler`], an animation played on a rig frame by frame (what `faceret run` feeds the
//! engine and what the viewer draws).

use crate::error::{Error, Result};
use crate::mesh::Mesh;
use crate::names::{bind_curves, CurveBinding};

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
                let binding = bind_curves(names, rig)?;
                blend_weights_row(
                    rig,
                    &binding,
                    names.len(),
                    values,
                    frame,
                    &mut Vec::new(),
                    out,
                );
                Ok(())
            }
            AnimationData::Shapes {
                vertex_count,
                positions,
            } => {
                if *vertex_count != rig.vertex_count() {
                    return Err(Error::vertex_count(
                        &self.name,
                        "each frame",
                        *vertex_count,
                        "the mesh",
                        rig.vertex_count(),
                    ));
                }
                copy_shape_frame(*vertex_count, positions, frame, out);
                Ok(())
            }
        }
    }
}

/// An animation played on a rig: the vertex positions of any frame. Weight curves are bound
/// to the rig's morph targets once, by name (see [`crate::names`]), so a frame is one blend;
/// shape frames are copied. `faceret run` streams its source take through one and the viewer
/// draws its tracks with one, so both show the same pose for the same frame.
#[derive(Debug, Clone)]
pub struct RigSampler {
    rig: Mesh,
    animation: Option<Animation>,
    /// The curves' morph targets, for a weights animation.
    binding: Option<CurveBinding>,
}

impl RigSampler {
    /// The rig standing still: every frame is its rest pose.
    pub fn still(rig: Mesh) -> RigSampler {
        RigSampler {
            rig,
            animation: None,
            binding: None,
        }
    }

    /// `animation` played on `rig`. Fails, naming `what` (the file), when the curves drive
    /// none of the rig's morph targets or the frames have another vertex count than the rig.
    pub fn new(what: &str, rig: Mesh, animation: Animation) -> Result<RigSampler> {
        let binding = match &animation.data {
            AnimationData::Weights { names, .. } => {
                Some(bind_curves(names, &rig).map_err(|e| e.in_context(what))?)
            }
            AnimationData::Shapes { vertex_count, .. } => {
                if *vertex_count != rig.vertex_count() {
                    return Err(Error::vertex_count(
                        what,
                        "each frame of the animation",
                        *vertex_count,
                        "the mesh",
                        rig.vertex_count(),
                    ));
                }
                None
            }
        };
        Ok(RigSampler {
            rig,
            animation: Some(animation),
            binding,
        })
    }

    /// The rig, at rest.
    pub fn rig(&self) -> &Mesh {
        &self.rig
    }

    /// What plays (None for a still rig).
    pub fn animation(&self) -> Option<&Animation> {
        self.animation.as_ref()
    }

    /// How the curves bound to the rig's morph targets (weights animations).
    pub fn binding(&self) -> Option<&CurveBinding> {
        self.binding.as_ref()
    }

    /// Frames of the animation (0 for a still rig or an animation without frames).
    pub fn frame_count(&self) -> usize {
        self.animation.as_ref().map_or(0, Animation::frame_count)
    }

    /// The positions of `frame` into `out`: past the last frame, the last; without frames, the
    /// rest pose. `weights` is scratch for the rig's weights, kept by the caller so that
    /// playing allocates nothing per frame.
    pub fn frame_into(&self, frame: usize, weights: &mut Vec<f32>, out: &mut Vec<[f32; 3]>) {
        let n = self.frame_count();
        let (Some(anim), true) = (&self.animation, n > 0) else {
            out.clear();
            out.extend_from_slice(&self.rig.positions);
            return;
        };
        let frame = frame.min(n - 1);
        match (&anim.data, &self.binding) {
            (AnimationData::Weights { names, values }, Some(binding)) => {
                blend_weights_row(&self.rig, binding, names.len(), values, frame, weights, out);
            }
            (
                AnimationData::Shapes {
                    vertex_count,
                    positions,
                },
                _,
            ) => copy_shape_frame(*vertex_count, positions, frame, out),
            // `new` binds every weights animation.
            (AnimationData::Weights { .. }, None) => {
                out.clear();
                out.extend_from_slice(&self.rig.positions);
            }
        }
    }
}

/// The rig posed by row `frame` of `values` (`curves` values a row), through `binding`.
fn blend_weights_row(
    rig: &Mesh,
    binding: &CurveBinding,
    curves: usize,
    values: &[f32],
    frame: usize,
    weights: &mut Vec<f32>,
    out: &mut Vec<[f32; 3]>,
) {
    let row = &values[frame * curves..(frame + 1) * curves];
    weights.clear();
    weights.resize(binding.target_count, 0.0);
    for &(c, t) in &binding.pairs {
        weights[t] = row[c];
    }
    rig.blend_into(weights, out);
}

/// Frame `frame` of shape frames of `vertex_count` vertices into `out`.
fn copy_shape_frame(
    vertex_count: usize,
    positions: &[[f32; 3]],
    frame: usize,
    out: &mut Vec<[f32; 3]>,
) {
    out.clear();
    out.extend_from_slice(&positions[frame * vertex_count..(frame + 1) * vertex_count]);
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::MorphTarget;

    /// A quad with two targets: `lift` raises every vertex by 1, `browUp_L` moves x by 1.
    fn quad() -> Mesh {
        Mesh {
            positions: vec![
                [0.0, 0.0, 0.0],
                [1.0, 0.0, 0.0],
                [1.0, 1.0, 0.0],
                [0.0, 1.0, 0.0],
            ],
            triangles: vec![[0, 1, 2], [0, 2, 3]],
            morph_targets: vec![
                MorphTarget {
                    name: "lift".into(),
                    deltas: vec![[0.0, 0.0, 1.0]; 4],
                },
                MorphTarget {
                    name: "browUp_L".into(),
                    deltas: vec![[1.0, 0.0, 0.0]; 4],
                },
            ],
            ..Mesh::default()
        }
    }

    fn weights(names: &[&str], values: Vec<f32>) -> Animation {
        Animation {
            name: "take".into(),
            fps: 30.0,
            data: AnimationData::Weights {
                names: names.iter().map(|n| n.to_string()).collect(),
                values,
            },
        }
    }

    #[test]
    fn weights_frames_blend_the_bound_targets_and_clamp() {
        // ARKit-style `BrowUpLeft` binds to `browUp_L`; `TongueOut` binds to nothing.
        let anim = weights(
            &["Lift", "BrowUpLeft", "TongueOut"],
            vec![0.0, 0.0, 1.0, 0.5, 0.25, 1.0],
        );
        let s = RigSampler::new("take.glb", quad(), anim.clone()).unwrap();
        assert_eq!(s.frame_count(), 2);
        assert_eq!(
            s.binding().unwrap().unmatched,
            vec!["TongueOut".to_string()]
        );
        let (mut w, mut out) = (Vec::new(), Vec::new());
        s.frame_into(0, &mut w, &mut out);
        assert_eq!(out, quad().positions);
        s.frame_into(1, &mut w, &mut out);
        assert_eq!(out[2], [1.25, 1.0, 0.5]);
        assert_eq!(w, vec![0.5, 0.25]);
        // Past the end: the last frame.
        let mut last = Vec::new();
        s.frame_into(99, &mut w, &mut last);
        assert_eq!(last, out);
        // The same pose as the one-shot `Animation::frame_shape`.
        let mut once = Vec::new();
        anim.frame_shape(&quad(), 1, &mut once).unwrap();
        assert_eq!(once, out);
    }

    #[test]
    fn shape_frames_are_copied_and_still_rigs_rest() {
        let frames: Vec<[f32; 3]> = (0..2)
            .flat_map(|f| {
                quad()
                    .positions
                    .into_iter()
                    .map(move |p| [p[0], p[1], f as f32])
            })
            .collect();
        let anim = Animation {
            name: "seq".into(),
            fps: 24.0,
            data: AnimationData::Shapes {
                vertex_count: 4,
                positions: frames,
            },
        };
        let s = RigSampler::new("seq", quad(), anim).unwrap();
        let (mut w, mut out) = (Vec::new(), Vec::new());
        s.frame_into(1, &mut w, &mut out);
        assert_eq!(out[3], [0.0, 1.0, 1.0]);
        assert!(s.binding().is_none());
        let still = RigSampler::still(quad());
        assert_eq!(
            (still.frame_count(), still.animation().is_none()),
            (0, true)
        );
        still.frame_into(7, &mut w, &mut out);
        assert_eq!(out, quad().positions);
        // An animation without frames shows the rest pose too (no panic).
        let empty = RigSampler::new("e", quad(), weights(&["lift"], Vec::new())).unwrap();
        empty.frame_into(0, &mut w, &mut out);
        assert_eq!(out, quad().positions);
    }

    #[test]
    fn mismatches_are_errors_naming_the_file() {
        let err = RigSampler::new("other.glb", quad(), weights(&["jawOpen"], vec![1.0]))
            .unwrap_err()
            .to_string();
        assert!(err.starts_with("other.glb: none of the 1 curves"), "{err}");
        let anim = Animation {
            name: "seq".into(),
            fps: 24.0,
            data: AnimationData::Shapes {
                vertex_count: 3,
                positions: vec![[0.0; 3]; 6],
            },
        };
        let err = RigSampler::new("seq_dir", quad(), anim)
            .unwrap_err()
            .to_string();
        assert_eq!(
            err,
            "seq_dir: each frame of the animation has 3 vertices, but the mesh has 4"
        );
    }
}
