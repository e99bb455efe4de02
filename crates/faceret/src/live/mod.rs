//! Real time: a face-tracking stream — ARKit curves, as Epic's Live Link Face app sends them
//! ([`crate::io::livelink_udp`]) — retargeted frame by frame onto the bundle's target
//! character B, with B's own rig weights solved for every frame. `faceret live` and
//! `examples/live.rs` run this loop:
//!
//! ```no_run
//! use faceret::io::livelink_udp;
//! use faceret::live::{FrameOrder, LiveOptions, LiveRetargeter, Verdict};
//! use faceret::{RetargetOptions, Retargeter};
//!
//! let retargeter = Retargeter::load("models/demo", RetargetOptions::default())?;
//! let mut live = LiveRetargeter::from_bundle(retargeter, LiveOptions::default())?;
//! let socket = std::net::UdpSocket::bind(("0.0.0.0", livelink_udp::DEFAULT_PORT))?;
//! let mut order = FrameOrder::default();
//! let mut buf = [0u8; livelink_udp::MAX_PACKET_BYTES];
//! loop {
//!     let (n, _) = socket.recv_from(&mut buf)?;
//!     // A malformed packet, a packet without a face, a late one: ignored.
//!     let Ok(packet) = livelink_udp::decode(&buf[..n]) else { continue };
//!     let Some(curves) = packet.curves else { continue };
//!     if order.check(&packet.time) == Verdict::Late {
//!         continue;
//!     }
//!     live.push(&curves[..livelink_udp::BLENDSHAPE_COUNT])?;
//!     let weights = live.target_weights(); // B's morph-target weights, in [0, 1]
//! #   let _ = weights;
//! }
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```
//!
//! A frame is the same arithmetic as `faceret run RIG --curves TAKE.csv` on one frame: the
//! curves bound to A's morph targets by name ([`crate::names::bind_curves`]), A posed by them,
//! [`Retargeter::retarget_frame_into`], then [`RigSolver::solve`] (bounded least squares
//! warm-started from the previous frame). Per frame nothing grows: the retargeter allocates
//! nothing, the rig fit only small temporaries of its target count.

mod order;

pub use order::{FrameOrder, Verdict};

use crate::error::{Error, Result};
use crate::mesh::{Mesh, MorphTarget};
use crate::names::{bind_curves, CurveBinding};
use crate::output::curves::ARKIT_BLENDSHAPES;
use crate::output::rig::{RigOptions, RigSolver};
use crate::output::stats::ErrorStats;
use crate::retarget::Retargeter;

/// How a stream is retargeted.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct LiveOptions {
    /// The rig fit's temporal smoothing λ ([`RigOptions::smooth`], `run --smooth`): a pull of
    /// each frame's weights toward the previous frame's. It delays the weights by about λ
    /// frames (exactly λ for a target of average size that overlaps no other: the fit is then
    /// an exponential average with factor 1 / (1 + λ)).
    pub smooth: f64,
}

/// A [`Retargeter`] driven by curves: A's rig posed by each frame of curve values, the frame
/// retargeted onto B, and B's rig weights solved.
pub struct LiveRetargeter {
    retargeter: Retargeter,
    rig: Mesh,
    binding: CurveBinding,
    curve_names: Vec<String>,
    solver: Option<RigSolver>,
    frames: usize,
    curves: Vec<f32>,
    rig_weights: Vec<f32>,
    pose: Vec<[f32; 3]>,
    target: Vec<[f32; 3]>,
    weights: Vec<f32>,
}

impl std::fmt::Debug for LiveRetargeter {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("LiveRetargeter")
            .field("retargeter", &self.retargeter)
            .field("curves", &self.curve_names.len())
            .field("frames", &self.frames)
            .finish()
    }
}

/// The curves of a Live Link Face packet that are blendshapes, in its order.
pub fn live_link_curve_names() -> Vec<String> {
    ARKIT_BLENDSHAPES.iter().map(|s| s.to_string()).collect()
}

impl LiveRetargeter {
    /// The bundle's own characters: A's rest mesh (its morph targets) driven by the 52 ARKit
    /// curves of Live Link Face, B's rest mesh's morph targets solved for (none: no weights).
    pub fn from_bundle(retargeter: Retargeter, options: LiveOptions) -> Result<LiveRetargeter> {
        let rig = retargeter.source().rest.clone();
        let target = retargeter.target().rest.clone();
        LiveRetargeter::new(
            retargeter,
            rig,
            &live_link_curve_names(),
            &target.morph_targets,
            options,
        )
    }

    /// `rig` (A in the bundle's space: its vertex count and order) driven by curves named
    /// `curve_names`; `target_rig` B's morph targets in the bundle's space (may be empty).
    /// Fails when no curve drives a target of `rig`, or the sizes do not fit the bundle.
    pub fn new(
        retargeter: Retargeter,
        rig: Mesh,
        curve_names: &[String],
        target_rig: &[MorphTarget],
        options: LiveOptions,
    ) -> Result<LiveRetargeter> {
        if rig.vertex_count() != retargeter.source_vertex_count() {
            return Err(Error::vertex_count(
                "live",
                "the rig",
                rig.vertex_count(),
                format!(
                    "the bundle's source character '{}'",
                    retargeter.source().name
                ),
                retargeter.source_vertex_count(),
            ));
        }
        let binding = bind_curves(curve_names, &rig)?;
        let solver = if target_rig.is_empty() {
            None
        } else {
            let rest = &retargeter.target().rest.positions;
            let rig_options = RigOptions {
                smooth: options.smooth,
            };
            Some(RigSolver::new(rest, target_rig, rig_options)?)
        };
        let (vi, vo) = (
            retargeter.source_vertex_count(),
            retargeter.target_vertex_count(),
        );
        Ok(LiveRetargeter {
            weights: vec![0.0; target_rig.len()],
            rig_weights: Vec::with_capacity(rig.morph_targets.len()),
            curves: Vec::with_capacity(curve_names.len()),
            pose: Vec::with_capacity(vi),
            target: vec![[0.0; 3]; vo],
            retargeter,
            rig,
            binding,
            curve_names: curve_names.to_vec(),
            solver,
            frames: 0,
        })
    }

    /// Retargets one frame of curve values (one per curve name, clamped to [0, 1] as the
    /// Live Link Face CSV reader clamps them). A value that is not finite, a wrong count, or a
    /// frame the model turns into non-finite positions is an error; the next frame may follow.
    pub fn push(&mut self, curves: &[f32]) -> Result<()> {
        if curves.len() != self.curve_names.len() {
            return Err(Error::invalid(
                "live frame",
                format!(
                    "{} curve values for {} curves",
                    curves.len(),
                    self.curve_names.len()
                ),
            ));
        }
        if let Some(i) = curves.iter().position(|v| !v.is_finite()) {
            return Err(Error::invalid(
                "live frame",
                format!(
                    "curve {} is not finite ({})",
                    self.curve_names[i], curves[i]
                ),
            ));
        }
        self.curves.clear();
        self.curves.extend(curves.iter().map(|v| v.clamp(0.0, 1.0)));
        self.binding
            .rig_weights_into(&self.curves, &mut self.rig_weights);
        self.rig.blend_into(&self.rig_weights, &mut self.pose);
        self.retargeter
            .retarget_frame_into(&self.pose, &mut self.target)?;
        if let Some(v) = self
            .target
            .iter()
            .position(|p| !p.iter().all(|c| c.is_finite()))
        {
            return Err(Error::invalid(
                format!("live frame {}", self.frames),
                format!(
                    "the model produced a non-finite position at vertex {v} from a finite pose"
                ),
            ));
        }
        if let Some(solver) = &mut self.solver {
            solver.solve(self.frames, &self.target)?;
            for (w, &x) in self.weights.iter_mut().zip(solver.last_weights()) {
                *w = x as f32;
            }
        }
        self.frames += 1;
        Ok(())
    }

    /// Frames retargeted so far.
    pub fn frames(&self) -> usize {
        self.frames
    }

    /// A's rig weights of the last frame (one per morph target of the rig).
    pub fn source_weights(&self) -> &[f32] {
        &self.rig_weights
    }

    /// A posed by the last frame.
    pub fn source_pose(&self) -> &[[f32; 3]] {
        &self.pose
    }

    /// The last frame retargeted onto B (B's rest-mesh space).
    pub fn target_frame(&self) -> &[[f32; 3]] {
        &self.target
    }

    /// B's rig weights of the last frame, in [0, 1] (empty when B has no morph targets).
    pub fn target_weights(&self) -> &[f32] {
        &self.weights
    }

    /// B's morph targets whose weights are solved, in [`LiveRetargeter::target_weights`]
    /// order.
    pub fn target_names(&self) -> &[String] {
        self.solver.as_ref().map_or(&[], |s| s.target_names())
    }

    /// How the curves bound to A's morph targets.
    pub fn binding(&self) -> &CurveBinding {
        &self.binding
    }

    pub fn curve_names(&self) -> &[String] {
        &self.curve_names
    }

    /// A's rig at rest.
    pub fn rig(&self) -> &Mesh {
        &self.rig
    }

    pub fn retargeter(&self) -> &Retargeter {
        &self.retargeter
    }

    /// The rig fit's residual over the frames so far (None without B's rig).
    pub fn residual(&self) -> Option<&ErrorStats> {
        self.solver.as_ref().map(RigSolver::residual)
    }
}
