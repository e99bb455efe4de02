//! Which frames of a stream to keep: UDP delivers packets late, twice or out of order, and a
//! frame older than one already shown must not be shown after it.

use crate::io::livelink_udp::FrameTime;

/// A frame's fate.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Verdict {
    /// After the last frame kept: keep it.
    Next,
    /// At or before the last frame kept (a late, repeated or out-of-order packet): drop it.
    Late,
    /// Far before the last frame kept (more than [`FrameOrder::restart_after`]): the sender
    /// started over (the app restarted, a timecode wrapped at midnight). Keep it; the stream
    /// goes on from it.
    Restart,
}

/// Orders a stream by its frames' times.
#[derive(Debug, Clone, PartialEq)]
pub struct FrameOrder {
    /// A frame this many seconds or more before the last one kept starts the stream over.
    pub restart_after: f64,
    last: Option<f64>,
}

impl Default for FrameOrder {
    /// Restarts after two seconds back: more than any network delays a packet, less than a
    /// user waits for a restarted app to show up.
    fn default() -> Self {
        FrameOrder::new(2.0)
    }
}

impl FrameOrder {
    pub fn new(restart_after: f64) -> FrameOrder {
        FrameOrder {
            restart_after,
            last: None,
        }
    }

    /// The verdict on a Live Link Face frame time. Without a valid rate its frames are taken
    /// at 60 a second (the app's rate).
    pub fn check(&mut self, time: &FrameTime) -> Verdict {
        let seconds = time.seconds().unwrap_or(time.frames() / 60.0);
        self.check_seconds(seconds)
    }

    /// The verdict on a frame at `seconds` (any clock that only moves forward within a
    /// stream; not finite: late).
    pub fn check_seconds(&mut self, seconds: f64) -> Verdict {
        if !seconds.is_finite() {
            return Verdict::Late;
        }
        let verdict = match self.last {
            None => Verdict::Next,
            Some(last) if seconds > last => Verdict::Next,
            Some(last) if last - seconds >= self.restart_after => Verdict::Restart,
            Some(_) => Verdict::Late,
        };
        if verdict != Verdict::Late {
            self.last = Some(seconds);
        }
        verdict
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn late_repeated_and_reordered_frames_are_dropped() {
        let mut order = FrameOrder::default();
        let verdicts: Vec<Verdict> = [0, 1, 2, 1, 2, 5, 3, 6]
            .iter()
            .map(|&f| order.check(&FrameTime::at(f, 60.0)))
            .collect();
        use Verdict::*;
        assert_eq!(verdicts, [Next, Next, Next, Late, Late, Next, Late, Next]);
    }

    #[test]
    fn a_stream_that_starts_over_is_followed() {
        let mut order = FrameOrder::default();
        assert_eq!(order.check(&FrameTime::at(60 * 3600, 60.0)), Verdict::Next);
        // One second back: a late packet. Three seconds back: the app started over.
        assert_eq!(order.check(&FrameTime::at(60 * 3599, 60.0)), Verdict::Late);
        assert_eq!(order.check(&FrameTime::at(10, 60.0)), Verdict::Restart);
        assert_eq!(order.check(&FrameTime::at(11, 60.0)), Verdict::Next);
        assert_eq!(order.check_seconds(f64::NAN), Verdict::Late);
        // A rate of 0 (some senders): frames at 60 a second.
        let no_rate = FrameTime {
            rate_denominator: 0,
            ..FrameTime::at(12, 60.0)
        };
        assert_eq!(order.check(&no_rate), Verdict::Next);
    }
}
