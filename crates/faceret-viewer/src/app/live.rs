//! `faceret live --view`: the views follow a live feed. While playing, both views show the
//! newest frame; paused, any kept frame can be scrubbed to. The status line shows the live
//! loop's report; the window closes when the stream ends.

use std::time::Duration;

use eframe::egui;

use super::ViewerApp;

/// How often the views look for a new frame (a stream comes at up to 60 a second).
const POLL: Duration = Duration::from_millis(8);

impl ViewerApp {
    /// One pass: take in new frames, keep playing on the newest, close when the stream ended.
    pub(super) fn follow_live(&mut self, ctx: &egui::Context) {
        let Some(feed) = self.session.live.clone() else {
            return;
        };
        if feed.is_closed() {
            let result = match &self.shots {
                Some(_) => Err("the stream stopped before every screenshot's frame came".into()),
                None => Ok("the stream stopped".into()),
            };
            self.finish(result, ctx);
            return;
        }
        let pushed = feed.pushed();
        if pushed != self.live_seen {
            self.live_seen = pushed;
            self.session.version += 1;
            let playing = self.timeline.playing;
            self.follow_timing();
            self.timeline.playing = playing;
            self.timing_for = self.session.version;
            let status = feed.status();
            if !status.is_empty() {
                self.say(status, false);
            }
        }
        if self.timeline.playing {
            self.timeline.set_frame(self.timeline.last_frame());
        }
        ctx.request_repaint_after(POLL);
    }
}
