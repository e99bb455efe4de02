//! Playback state: the current time, play/pause, loop, speed, stepping and scrubbing.
//!
//! Time is kept in seconds; a frame `i` is shown from `i / fps` until `(i + 1) / fps`, so a
//! looping animation of `n` frames lasts `n / fps` seconds and every frame gets its turn.

/// What the timeline plays: `frame_count` frames at `fps`.
#[derive(Debug, Clone, PartialEq)]
pub struct Timeline {
    frame_count: usize,
    fps: f64,
    time: f64,
    pub playing: bool,
    pub looping: bool,
    /// Playback speed factor (1 = real time); kept in [`Timeline::MIN_SPEED`, `MAX_SPEED`].
    speed: f64,
}

impl Timeline {
    pub const MIN_SPEED: f64 = 0.05;
    pub const MAX_SPEED: f64 = 8.0;

    /// A timeline at frame 0, paused, looping, at real-time speed. A non-positive or
    /// non-finite `fps` counts as 30.
    pub fn new(frame_count: usize, fps: f32) -> Self {
        let fps = if fps.is_finite() && fps > 0.0 {
            f64::from(fps)
        } else {
            30.0
        };
        Timeline {
            frame_count,
            fps,
            time: 0.0,
            playing: false,
            looping: true,
            speed: 1.0,
        }
    }

    pub fn frame_count(&self) -> usize {
        self.frame_count
    }

    pub fn fps(&self) -> f64 {
        self.fps
    }

    /// The current time in seconds.
    pub fn time(&self) -> f64 {
        self.time
    }

    pub fn speed(&self) -> f64 {
        self.speed
    }

    pub fn set_speed(&mut self, speed: f64) {
        if speed.is_finite() {
            self.speed = speed.clamp(Self::MIN_SPEED, Self::MAX_SPEED);
        }
    }

    /// The last frame's index (0 for an empty timeline).
    pub fn last_frame(&self) -> usize {
        self.frame_count.saturating_sub(1)
    }

    /// Seconds the whole animation takes to play once.
    pub fn period(&self) -> f64 {
        self.frame_count as f64 / self.fps
    }

    /// The frame shown at the current time.
    pub fn frame(&self) -> usize {
        // A small epsilon keeps `set_frame(i)` on frame i despite rounding of i / fps.
        let f = (self.time * self.fps + 1e-6).floor();
        if f <= 0.0 {
            0
        } else {
            (f as usize).min(self.last_frame())
        }
    }

    /// Jumps to `frame` (clamped to the animation); playing continues from there.
    pub fn set_frame(&mut self, frame: usize) {
        self.time = frame.min(self.last_frame()) as f64 / self.fps;
    }

    /// Moves `delta` frames and pauses; wraps around when looping, else stops at the ends.
    pub fn step(&mut self, delta: i64) {
        self.playing = false;
        if self.frame_count == 0 {
            return;
        }
        let n = self.frame_count as i64;
        let target = self.frame() as i64 + delta;
        let frame = if self.looping {
            target.rem_euclid(n)
        } else {
            target.clamp(0, n - 1)
        };
        self.set_frame(frame as usize);
    }

    /// Play or pause. Playing from the last frame of a non-looping animation starts over.
    pub fn toggle_play(&mut self) {
        if self.playing {
            self.playing = false;
        } else {
            if !self.looping && self.frame() >= self.last_frame() {
                self.time = 0.0;
            }
            self.playing = self.frame_count > 1;
        }
    }

    /// Advances the clock by `dt` wall-clock seconds (times the speed) when playing. Returns
    /// whether the shown frame changed. A non-looping animation stops on its last frame.
    pub fn advance(&mut self, dt: f64) -> bool {
        if !(self.playing && dt.is_finite() && dt > 0.0) || self.frame_count == 0 {
            return false;
        }
        let before = self.frame();
        let period = self.period();
        self.time += dt * self.speed;
        if self.time >= period {
            if self.looping {
                self.time = self.time.rem_euclid(period);
            } else {
                self.set_frame(self.last_frame());
                self.playing = false;
            }
        }
        self.frame() != before
    }

    /// Seconds of wall-clock time until the shown frame changes (for scheduling repaints).
    pub fn until_next_frame(&self) -> Option<f64> {
        if !self.playing {
            return None;
        }
        let next = (self.frame() + 1) as f64 / self.fps;
        Some(((next - self.time) / self.speed).max(0.0))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn set_frame_lands_on_the_frame_and_clamps() {
        let mut t = Timeline::new(90, 30.0);
        for f in [0, 1, 29, 30, 45, 89] {
            t.set_frame(f);
            assert_eq!(t.frame(), f);
        }
        t.set_frame(500);
        assert_eq!(t.frame(), 89);
        assert!((t.time() - 89.0 / 30.0).abs() < 1e-12);
    }

    #[test]
    fn playing_advances_by_wall_time_and_speed() {
        let mut t = Timeline::new(90, 30.0);
        assert!(!t.advance(1.0), "paused timelines do not move");
        t.toggle_play();
        assert!(t.advance(0.5));
        assert_eq!(t.frame(), 15);
        t.set_speed(2.0);
        t.advance(0.25);
        assert_eq!(t.frame(), 30);
        t.set_speed(100.0);
        assert_eq!(t.speed(), Timeline::MAX_SPEED);
        t.set_speed(f64::NAN);
        assert_eq!(t.speed(), Timeline::MAX_SPEED);
    }

    #[test]
    fn looping_wraps_and_every_frame_gets_its_time() {
        let mut t = Timeline::new(10, 10.0);
        t.toggle_play();
        t.advance(0.95);
        assert_eq!(
            t.frame(),
            9,
            "the last frame is shown for a full frame period"
        );
        t.advance(0.1);
        assert_eq!(t.frame(), 0);
        assert!(t.playing);
        t.advance(2.32);
        assert_eq!(t.frame(), 3);
    }

    #[test]
    fn without_loop_playback_stops_on_the_last_frame_and_restarts() {
        let mut t = Timeline::new(10, 10.0);
        t.looping = false;
        t.toggle_play();
        t.advance(5.0);
        assert_eq!(t.frame(), 9);
        assert!(!t.playing);
        t.toggle_play();
        assert!(t.playing);
        assert_eq!(t.frame(), 0);
    }

    #[test]
    fn step_pauses_wraps_when_looping_and_clamps_otherwise() {
        let mut t = Timeline::new(5, 24.0);
        t.toggle_play();
        t.step(-1);
        assert!(!t.playing);
        assert_eq!(t.frame(), 4);
        t.step(2);
        assert_eq!(t.frame(), 1);
        t.looping = false;
        t.step(-7);
        assert_eq!(t.frame(), 0);
        t.step(100);
        assert_eq!(t.frame(), 4);
    }

    #[test]
    fn empty_and_single_frame_timelines_are_safe() {
        let mut t = Timeline::new(0, 0.0);
        assert_eq!(t.fps(), 30.0);
        t.toggle_play();
        assert!(!t.playing);
        t.step(3);
        assert_eq!(t.frame(), 0);
        let mut one = Timeline::new(1, 30.0);
        one.toggle_play();
        assert!(!one.playing, "nothing to play");
        assert!(!one.advance(1.0));
    }

    #[test]
    fn until_next_frame_schedules_the_next_change() {
        let mut t = Timeline::new(30, 30.0);
        assert_eq!(t.until_next_frame(), None);
        t.toggle_play();
        let dt = t.until_next_frame().unwrap();
        assert!((dt - 1.0 / 30.0).abs() < 1e-9);
        t.advance(dt + 1e-9);
        assert_eq!(t.frame(), 1);
    }
}
