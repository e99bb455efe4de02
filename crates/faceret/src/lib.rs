//! faceret: facial animation retargeting between characters of different shape and topology.
//!
//! Data flows one way: files ([`io`]) → meshes and animations ([`mesh`], [`animation`]) →
//! landmarks and pooling tables ([`landmarks`], [`tables`]) → network → animations → files.

pub mod animation;
pub mod bundle;
pub mod error;
pub mod io;
pub mod landmarks;
pub mod mesh;
pub mod names;
pub mod output;
pub mod retarget;
pub mod runtime;
pub mod tables;

pub use animation::{Animation, AnimationData, RigSampler};
pub use error::{Error, Result};
pub use mesh::{Mesh, MorphTarget, Part};
pub use retarget::{Direction, RetargetOptions, Retargeter};
pub use runtime::Backend;
