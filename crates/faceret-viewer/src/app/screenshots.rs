//! `--screenshot-at FRAME:FILE.png`: go to each frame, let the views settle, ask egui for a
//! screenshot of the window, write it as a PNG (atomically), and close the window once all
//! are written (or on the first failure, which [`crate::run`] reports).

use std::collections::VecDeque;
use std::path::{Path, PathBuf};
use std::sync::{mpsc, Arc};

use eframe::egui;

use super::ViewerApp;

/// Passes drawn at a frame before its screenshot is taken.
const SETTLE_PASSES: u32 = 4;
/// Passes to wait for a screenshot that was asked for.
const MAX_WAIT_PASSES: u32 = 600;

/// The screenshots still to take, the one asked for, and those written.
pub(super) struct Shots {
    queue: VecDeque<(usize, PathBuf)>,
    settle: u32,
    waited: u32,
    pending: Option<(PathBuf, mpsc::Receiver<Arc<egui::ColorImage>>)>,
    written: Vec<PathBuf>,
}

impl Shots {
    /// The run for `(frame, file)` pairs; None when there are none.
    pub(super) fn new(shots: Vec<(usize, PathBuf)>) -> Option<Shots> {
        (!shots.is_empty()).then(|| Shots {
            queue: shots.into_iter().collect(),
            settle: 0,
            waited: 0,
            pending: None,
            written: Vec::new(),
        })
    }
}

impl ViewerApp {
    /// One pass of the screenshot run.
    pub(super) fn drive_screenshots(&mut self, ctx: &egui::Context) {
        let Some(shots) = &mut self.shots else {
            return;
        };
        ctx.request_repaint();
        if shots.pending.is_some() && !self.collect_screenshot(ctx) {
            return;
        }
        self.next_screenshot(ctx);
    }

    /// Writes the screenshot asked for when it has arrived; false while it is awaited or when
    /// the run failed.
    fn collect_screenshot(&mut self, ctx: &egui::Context) -> bool {
        let Some(shots) = &mut self.shots else {
            return false;
        };
        let Some((path, rx)) = &shots.pending else {
            return true;
        };
        match rx.try_recv() {
            Ok(image) => {
                let path = path.clone();
                shots.pending = None;
                match save_png(&path, &image) {
                    Ok(()) => {
                        println!(
                            "screenshot: {} ({}x{})",
                            path.display(),
                            image.size[0],
                            image.size[1]
                        );
                        shots.written.push(path);
                        true
                    }
                    Err(e) => {
                        self.finish(Err(format!("{}: {e}", path.display())), ctx);
                        false
                    }
                }
            }
            Err(mpsc::TryRecvError::Empty) => {
                shots.waited += 1;
                if shots.waited > MAX_WAIT_PASSES {
                    self.finish(Err("the screenshot never arrived".into()), ctx);
                }
                false
            }
            Err(mpsc::TryRecvError::Disconnected) => {
                self.finish(Err("the screenshot was dropped".into()), ctx);
                false
            }
        }
    }

    /// Goes to the next screenshot's frame, and asks for it once the views have settled there;
    /// with none left, the run is done.
    fn next_screenshot(&mut self, ctx: &egui::Context) {
        let Some(shots) = &mut self.shots else {
            return;
        };
        let Some((frame, path)) = shots.queue.front().cloned() else {
            let n = shots.written.len();
            self.finish(Ok(format!("{n} screenshot(s) written")), ctx);
            return;
        };
        if self.session.live.as_ref().is_some_and(|f| f.len() <= frame) {
            // A live stream: wait for the frame to come.
            return;
        }
        if self.timeline.frame() != frame.min(self.timeline.last_frame()) || self.timeline.playing {
            self.timeline.playing = false;
            self.timeline.set_frame(frame);
            shots.settle = 0;
            return;
        }
        shots.settle += 1;
        if shots.settle < SETTLE_PASSES {
            return;
        }
        let (tx, rx) = mpsc::channel();
        ctx.send_viewport_cmd(egui::ViewportCommand::Screenshot(
            egui::ScreenshotCallback::new(move |image| {
                let _ = tx.send(image);
            }),
        ));
        shots.queue.pop_front();
        shots.pending = Some((path, rx));
        shots.waited = 0;
        shots.settle = 0;
    }
}

/// Writes an RGBA PNG atomically.
pub fn save_png(path: &Path, image: &egui::ColorImage) -> anyhow::Result<()> {
    let mut bytes = Vec::new();
    {
        let mut enc = png::Encoder::new(&mut bytes, image.size[0] as u32, image.size[1] as u32);
        enc.set_color(png::ColorType::Rgba);
        enc.set_depth(png::BitDepth::Eight);
        enc.set_compression(png::Compression::High);
        let mut w = enc.write_header()?;
        w.write_image_data(image.as_raw())?;
    }
    faceret::io::write_atomic(path, &bytes)?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use eframe::egui::Color32;

    #[test]
    fn png_round_trip() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("x.png");
        let mut img = egui::ColorImage::filled([3, 2], Color32::from_rgb(10, 20, 30));
        img.pixels[4] = Color32::from_rgb(200, 100, 50);
        save_png(&path, &img).unwrap();
        let decoder =
            png::Decoder::new(std::io::BufReader::new(std::fs::File::open(&path).unwrap()));
        let mut reader = decoder.read_info().unwrap();
        let mut buf = vec![0; reader.output_buffer_size().unwrap()];
        let info = reader.next_frame(&mut buf).unwrap();
        assert_eq!((info.width, info.height), (3, 2));
        assert_eq!(&buf[16..20], &[200, 100, 50, 255]);
    }
}
