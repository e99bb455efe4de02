//! `faceret live --view`: the viewer on the main thread (windows want it there), the live loop
//! on a worker thread pushing every retargeted frame — A's pose and B's retargeted frame — into
//! the viewer's [`LiveFeed`]. Closing the window stops the session; stopping the session
//! (Ctrl-C, `--duration`, ...) closes the window.

use std::net::UdpSocket;
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;

use anyhow::{anyhow, Context, Result};
use faceret_viewer::live::LiveFeed;
use faceret_viewer::LiveView;

use super::{serve, Limits, Session};

/// Memory for the frames the viewer keeps to scrub back through (for the demo pair about 14 s
/// at 60 fps).
const FEED_BYTES: usize = 64 << 20;

pub fn serve_with_viewer(
    screenshots: Vec<(usize, PathBuf)>,
    mut session: Session,
    socket: &UdpSocket,
    stop: &Arc<AtomicBool>,
    limits: Limits,
) -> Result<(Session, String)> {
    let r = session.live.retargeter();
    let (source, target) = (r.source(), r.target());
    let feed = LiveFeed::new(source.vertex_count(), target.vertex_count(), FEED_BYTES);
    let view = LiveView {
        feed: feed.clone(),
        source: (
            format!("{} (live)", source.name),
            session.live.rig().clone(),
        ),
        target: (
            format!("{} (retargeted live)", target.name),
            target.rest.clone(),
        ),
        screenshots,
        window_size: (1440.0, 860.0),
    };
    let pushing = feed.clone();
    session.observer = Some(Box::new(move |live, frame| {
        if let Some(rate) = frame.time.and_then(|t| t.rate()) {
            pushing.set_fps(rate as f32);
        }
        pushing.push(live.source_pose(), live.target_frame());
    }));
    let reporting = feed.clone();
    session.status = Some(Box::new(move |line| reporting.set_status(line)));
    let socket = socket.try_clone().context("cannot share the socket")?;
    let worker_stop = stop.clone();
    let closing = feed.clone();
    let worker = std::thread::Builder::new()
        .name("faceret-live".into())
        .spawn(move || {
            let result = serve(&mut session, &socket, &worker_stop, limits);
            closing.close();
            (session, result)
        })
        .context("cannot start the live loop's thread")?;
    let shown = faceret_viewer::run_live(view);
    let closed_by_viewer = !stop.load(Ordering::SeqCst) && !feed.is_closed();
    stop.store(true, Ordering::SeqCst);
    let (session, result) = worker
        .join()
        .map_err(|_| anyhow!("the live loop's thread panicked"))?;
    shown?;
    let why = result?;
    Ok((
        session,
        if closed_by_viewer {
            "the viewer was closed".into()
        } else {
            why
        },
    ))
}
