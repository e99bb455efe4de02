//! The run workflow, the part of it that is not a file format nor an output form: which mesh
//! of a file is one of the bundle's characters ([`part`]: a take's source, a rig, an avatar's
//! face), and B's rig a take is solved against and written on ([`target`]). `faceret run` and
//! `faceret live` build them from their arguments and print what they say, so any other
//! front end (the viewer, a script) picks the same meshes.
//!
//! What `faceret run` still does itself (`crates/faceret-cli/src/run/`): reading the take,
//! the output plan and its guard, the passes over the take, writing the forms.

pub mod part;
pub mod target;
