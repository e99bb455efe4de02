//! A live source for the viewer (`faceret live --view`): frames that arrive while the window
//! is open — A posed by the stream and its retargeted B — kept in a ring of the latest ones
//! ([`LiveFeed`]), which the views play like a take that grows. The producer (the live loop,
//! on its own thread) pushes; the app reads the newest while playing, or any kept frame when
//! paused or scrubbed. The ring is allocated once ([`LiveFeed::new`]'s budget), so pushing a
//! frame allocates nothing and memory stays flat however long the stream runs.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};

/// The frames kept, oldest first, as a ring.
struct Ring {
    source_vertices: usize,
    target_vertices: usize,
    capacity: usize,
    /// Slot of the oldest frame.
    start: usize,
    len: usize,
    pushed: u64,
    source: Vec<[f32; 3]>,
    target: Vec<[f32; 3]>,
    fps: f32,
    status: String,
}

/// Frames shared between the live loop and the viewer.
pub struct LiveFeed {
    ring: Mutex<Ring>,
    closed: AtomicBool,
}

impl std::fmt::Debug for LiveFeed {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("LiveFeed")
            .field("frames", &self.len())
            .field("closed", &self.is_closed())
            .finish()
    }
}

impl LiveFeed {
    /// A ring for frames of `source_vertices` and `target_vertices` positions holding as many
    /// as fit in `max_bytes` (at least 2).
    pub fn new(source_vertices: usize, target_vertices: usize, max_bytes: usize) -> Arc<LiveFeed> {
        let frame_bytes = (source_vertices + target_vertices).max(1) * 12;
        let capacity = (max_bytes / frame_bytes).max(2);
        Arc::new(LiveFeed {
            ring: Mutex::new(Ring {
                source_vertices,
                target_vertices,
                capacity,
                start: 0,
                len: 0,
                pushed: 0,
                source: vec![[0.0; 3]; capacity * source_vertices],
                target: vec![[0.0; 3]; capacity * target_vertices],
                fps: 60.0,
                status: String::new(),
            }),
            closed: AtomicBool::new(false),
        })
    }

    fn ring(&self) -> std::sync::MutexGuard<'_, Ring> {
        // A producer that panicked leaves whole frames: the data is still good to show.
        self.ring.lock().unwrap_or_else(|e| e.into_inner())
    }

    /// Adds a frame (the oldest goes when the ring is full); false, and nothing kept, for
    /// frames of other sizes.
    pub fn push(&self, source: &[[f32; 3]], target: &[[f32; 3]]) -> bool {
        let mut r = self.ring();
        if source.len() != r.source_vertices || target.len() != r.target_vertices {
            return false;
        }
        let slot = (r.start + r.len) % r.capacity;
        let (vs, vt) = (r.source_vertices, r.target_vertices);
        r.source[slot * vs..(slot + 1) * vs].copy_from_slice(source);
        r.target[slot * vt..(slot + 1) * vt].copy_from_slice(target);
        if r.len == r.capacity {
            r.start = (r.start + 1) % r.capacity;
        } else {
            r.len += 1;
        }
        r.pushed += 1;
        true
    }

    /// Frames kept now (the timeline's length).
    pub fn len(&self) -> usize {
        self.ring().len
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// The most frames kept.
    pub fn capacity(&self) -> usize {
        self.ring().capacity
    }

    /// Frames pushed since the start (changes with every new frame).
    pub fn pushed(&self) -> u64 {
        self.ring().pushed
    }

    /// Kept frame `index` (0: the oldest kept) of the source (or the target) into `out`;
    /// false when there is no such frame.
    pub fn copy(&self, index: usize, target: bool, out: &mut Vec<[f32; 3]>) -> bool {
        let r = self.ring();
        if index >= r.len {
            return false;
        }
        let slot = (r.start + index) % r.capacity;
        let (v, data) = if target {
            (r.target_vertices, &r.target)
        } else {
            (r.source_vertices, &r.source)
        };
        out.clear();
        out.extend_from_slice(&data[slot * v..(slot + 1) * v]);
        true
    }

    /// The stream's frame rate (the timeline's).
    pub fn fps(&self) -> f32 {
        self.ring().fps
    }

    pub fn set_fps(&self, fps: f32) {
        if fps.is_finite() && fps > 0.0 {
            self.ring().fps = fps;
        }
    }

    /// The producer's latest report line (shown in the status line).
    pub fn status(&self) -> String {
        self.ring().status.clone()
    }

    pub fn set_status(&self, line: &str) {
        let mut r = self.ring();
        r.status.clear();
        r.status.push_str(line);
    }

    /// The stream has ended: the viewer closes.
    pub fn close(&self) {
        self.closed.store(true, Ordering::SeqCst);
    }

    pub fn is_closed(&self) -> bool {
        self.closed.load(Ordering::SeqCst)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn frame(v: usize, x: f32) -> Vec<[f32; 3]> {
        vec![[x, 0.0, 0.0]; v]
    }

    #[test]
    fn the_ring_keeps_the_newest_frames_in_order() {
        // Room for 3 frames of 2 + 1 vertices.
        let feed = LiveFeed::new(2, 1, 3 * 3 * 12);
        assert_eq!((feed.capacity(), feed.len()), (3, 0));
        let mut out = Vec::new();
        assert!(!feed.copy(0, false, &mut out));
        for i in 0..5 {
            assert!(feed.push(&frame(2, i as f32), &frame(1, 10.0 + i as f32)));
        }
        assert_eq!((feed.len(), feed.pushed()), (3, 5));
        for (k, want) in [(0, 2.0), (1, 3.0), (2, 4.0)] {
            assert!(feed.copy(k, false, &mut out));
            assert_eq!(out, frame(2, want));
            assert!(feed.copy(k, true, &mut out));
            assert_eq!(out, frame(1, 10.0 + want));
        }
        assert!(!feed.push(&frame(3, 0.0), &frame(1, 0.0)), "wrong size");
        assert_eq!(feed.pushed(), 5);
        feed.set_status("live: 60 frames/s");
        feed.set_fps(30.0);
        assert_eq!(
            (feed.status().as_str(), feed.fps()),
            ("live: 60 frames/s", 30.0)
        );
        assert!(!feed.is_closed());
        feed.close();
        assert!(feed.is_closed());
    }

    #[test]
    fn a_feed_is_shared_across_threads() {
        let feed = LiveFeed::new(4, 4, 1 << 16);
        let producer = feed.clone();
        std::thread::spawn(move || {
            for i in 0..100 {
                producer.push(&frame(4, i as f32), &frame(4, i as f32));
            }
            producer.close();
        })
        .join()
        .unwrap();
        assert_eq!(feed.pushed(), 100);
        let mut out = Vec::new();
        assert!(feed.copy(feed.len() - 1, true, &mut out));
        assert_eq!(out[0][0], 99.0);
    }
}
