//! What a run says while it works, to whoever runs it ([`RunEvents`]): the library prints
//! nothing, so `faceret run` prints the notes and draws its progress bars, and a test or
//! another front end keeps or drops them ([`Quiet`]).

use crate::error::Result;

/// What a run says while it works, to whoever runs it: lines to show now (notes, how curves
/// bound), and the progress of each pass over the take. `faceret run` prints them and draws
/// a progress bar; a test or another front end may keep or drop them.
pub trait RunEvents {
    /// Text to show the user now (whole lines, each ending in a newline). An error stops the
    /// run with it.
    fn say(&mut self, text: &str) -> Result<()>;
    /// A pass over the take's `frames` frames begins (`what`: "retargeting", ...).
    fn pass_started(&mut self, what: &str, frames: usize);
    /// `done` frames of the pass are through.
    fn pass_progress(&mut self, done: usize);
    /// The pass is over.
    fn pass_finished(&mut self);
}

/// Events nobody listens to.
pub struct Quiet;

impl RunEvents for Quiet {
    fn say(&mut self, _text: &str) -> Result<()> {
        Ok(())
    }
    fn pass_started(&mut self, _what: &str, _frames: usize) {}
    fn pass_progress(&mut self, _done: usize) {}
    fn pass_finished(&mut self) {}
}
