//! faceret: facial animation retargeting between characters of different shape and topology.
//!
//! Data flows one way: files ([`io`]) → meshes and animations ([`mesh`], [`animation`]) →
//! landmarks and pooling tables ([`landmarks`], [`tables`]) → network ([`bundle`],
//! [`runtime`]) → animations ([`retarget`]) → files ([`output`]).
//!
//! The modules are layers, each importing only its own and lower ones: [`error`], [`backend`]
//! and [`locate`] at the bottom, then [`mesh`] / [`animation`] / [`names`], [`io`],
//! [`landmarks`] / [`tables`], [`bundle`], [`runtime`], [`retarget`]; [`output`] stands on
//! `io` and the meshes alone; [`live`] (a face-tracking stream retargeted in real time) and
//! [`workflow`] (a whole run: the meshes picked out of whole files, the plan built from plain
//! options, its execution through a [`Retargeter`]) on top of them.
//! ARCHITECTURE.md draws them; `tests/layers.rs` checks them.

pub mod animation;
pub mod backend;
pub mod bundle;
pub mod error;
pub mod files;
pub mod io;
pub mod landmarks;
pub mod live;
pub mod locate;
pub mod mesh;
pub mod names;
pub mod output;
pub mod retarget;
pub mod runtime;
pub mod tables;
pub mod workflow;

pub use animation::{Animation, AnimationData, RigSampler};
pub use backend::Backend;
pub use error::{Error, Result};
pub use mesh::{Mesh, MorphTarget, Part};
pub use retarget::{Direction, RetargetOptions, Retargeter};
