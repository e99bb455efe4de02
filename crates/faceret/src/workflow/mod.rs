//! The run workflow: everything of `faceret run` that is not a file format nor an output
//! form, so that every front end (the CLI, the viewer, a script) reads, picks and writes the
//! same way.
//!
//! - [`part`]: which mesh of a file is one of the bundle's characters (a take's source, a
//!   rig, an avatar's face);
//! - [`source`]: the take, read and played on the bundle's input character;
//! - [`target`]: B's rig a take is solved against and written on (the bundle's, a rig file's
//!   mesh, or an avatar's face);
//! - [`options`] and [`plan`]: a run as plain options, the plan built from them and the
//!   loaded bundle (source, rig or avatar, form and [`outputs`] and their [`guard`]), and its
//!   execution — the passes of the take through the engine ([`passes`], [`frames`]) and the
//!   writing of the outputs ([`write`], [`report`]), with what it says on the way going to the
//!   caller's [`events::RunEvents`].
//!
//! `faceret run` parses its arguments into [`options::RunOptions`], builds a [`plan::RunPlan`]
//! and prints what it reports; the viewer opens a source through [`source`], as a run picks it.

pub mod events;
pub mod frames;
pub mod guard;
pub mod options;
pub mod outputs;
pub mod part;
pub mod passes;
pub mod plan;
pub mod report;
pub mod source;
pub mod target;
pub mod write;
