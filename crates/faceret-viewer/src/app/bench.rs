//! `--bench-frames N`: draw N frames (after a warm-up), one animation frame per drawn frame
//! so every frame recomputes both views, then print the frame time, eframe's CPU time and the
//! views' update time (median, p95, worst) and close the window.

use std::time::Instant;

use eframe::egui;

use super::ViewerApp;
use crate::scene::Track;
use crate::session::Session;
use crate::stats::Summary;

/// Frames drawn before the measurement starts.
const WARMUP: usize = 10;

/// The benchmark's measurements so far, ms.
pub(super) struct Bench {
    frames: usize,
    warmup: usize,
    seen: usize,
    /// Wall-clock time between drawn frames.
    intervals: Vec<f64>,
    /// eframe's CPU time per frame (UI and paint).
    cpu: Vec<f64>,
    /// The views' update time.
    update: Vec<f64>,
    last: Option<Instant>,
}

impl Bench {
    /// A benchmark of `frames` drawn frames.
    pub(super) fn new(frames: usize) -> Bench {
        Bench {
            frames,
            warmup: WARMUP,
            seen: 0,
            intervals: Vec::with_capacity(frames),
            cpu: Vec::with_capacity(frames),
            update: Vec::with_capacity(frames),
            last: None,
        }
    }

    /// Records one drawn frame (the interval since the last one, after the warm-up).
    fn record(&mut self, cpu_secs: Option<f32>, update_ms: f64) {
        let now = Instant::now();
        self.seen += 1;
        if self.seen > self.warmup {
            if let Some(last) = self.last {
                self.intervals
                    .push(now.duration_since(last).as_secs_f64() * 1e3);
                if let Some(cpu) = cpu_secs {
                    self.cpu.push(f64::from(cpu) * 1e3);
                }
                self.update.push(update_ms);
            }
        }
        self.last = Some(now);
    }

    fn done(&self) -> bool {
        self.intervals.len() >= self.frames
    }
}

impl ViewerApp {
    /// One pass of the benchmark: record it, step one frame, report when done.
    pub(super) fn drive_bench(
        &mut self,
        ctx: &egui::Context,
        frame: &eframe::Frame,
        update_ms: f64,
    ) {
        let Some(b) = &mut self.bench else {
            return;
        };
        ctx.request_repaint();
        b.record(frame.info().cpu_usage, update_ms);
        // One animation frame per drawn frame: every frame recomputes both views.
        self.timeline.playing = false;
        self.timeline.step(1);
        if b.done() {
            let report = bench_report(b, &self.session, ctx);
            println!("{report}");
            self.finish(Ok(report), ctx);
        }
    }
}

/// The benchmark's printed report: what was drawn and the three timings.
fn bench_report(b: &Bench, session: &Session, ctx: &egui::Context) -> String {
    let size = ctx.content_rect().size() * ctx.pixels_per_point();
    format!(
        "bench: {} frames drawn (after {} warm-up), window {:.0}x{:.0} px\n  source {}\n  target {}\n  frame time (between frames): {}\n  cpu per frame (eframe: ui + paint): {}\n  view update (sample + normals + colours, both views): {}",
        b.intervals.len(),
        b.warmup,
        size.x,
        size.y,
        mesh_text(session.source.as_ref()),
        mesh_text(session.right_track()),
        summary_text(&b.intervals),
        summary_text(&b.cpu),
        summary_text(&b.update),
    )
}

/// "median …, p95 …, worst … ms" of `times` (n/a when empty).
fn summary_text(times: &[f64]) -> String {
    Summary::of(times.iter().copied()).map_or("n/a".into(), |s| {
        format!(
            "median {:.2} ms, p95 {:.2} ms, worst {:.2} ms",
            s.median, s.p95, s.worst
        )
    })
}

fn mesh_text(track: Option<&Track>) -> String {
    track.map_or("-".into(), |t| {
        format!(
            "{} vertices / {} triangles",
            t.vertex_count(),
            t.rig().triangle_count()
        )
    })
}
