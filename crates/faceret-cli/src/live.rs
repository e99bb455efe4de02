//! `faceret live`: a face-tracking stream retargeted onto the bundle's target character in
//! real time. Live Link Face packets (or Face Cap OSC) come in on a UDP port ([`input`]); each
//! frame drives A's rig by its curves (the binding of `run --curves`), is retargeted onto B and
//! B's rig weights are solved ([`faceret::live::LiveRetargeter`], the loop of
//! `examples/live.rs`); the weights go on as Live Link Face or VMC packets ([`send`]), into a
//! recording written when the session stops ([`record`]), and to the viewer (`--view`). Late
//! and out-of-order frames are dropped by their frame time, malformed datagrams counted and
//! ignored; the rates, the latency (packet received → weights sent), the CPU share and the
//! memory are printed as it runs ([`report`]). Ctrl-C (SIGINT, or SIGTERM) stops it cleanly,
//! writing the recording. `--replay take.csv --to HOST:PORT` sends a recorded take as the app
//! would ([`replay`]).

mod input;
mod osc;
mod record;
mod replay;
mod report;
mod send;
#[cfg(feature = "viewer")]
mod view;

use std::net::UdpSocket;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use anyhow::{bail, Context, Result};
use clap::Args;
use faceret::live::{live_link_curve_names, FrameOrder, LiveOptions, LiveRetargeter, Verdict};
use faceret::output::curves::BindingReport;
use faceret::output::guard::OutputGuard;
use faceret::{Backend, Mesh, RetargetOptions, Retargeter};

use faceret::workflow::part::{pick_character, Wanted};
use input::{Datagram, Decoder, Frame, Origin};
use record::Recording;
use replay::ReplayFormat;
use report::{Counters, Meter};
use send::{SendFormat, Sender};

#[derive(Args)]
pub struct LiveArgs {
    /// The model bundle (a folder with faceret.json). Default: the demo bundle, found as
    /// `faceret run` finds it.
    #[arg(long)]
    model: Option<PathBuf>,
    /// A's rig that the curves drive (.glb/.gltf/.obj with morph targets; may be a whole
    /// avatar: the mesh that is the bundle's source character is used). Default: the bundle's
    /// source rest mesh and its morph targets.
    #[arg(long, value_name = "FILE")]
    rig: Option<PathBuf>,
    /// With --rig: its mesh that is the source character (as `run --source-part`).
    #[arg(long, value_name = "NAME", requires = "rig")]
    source_part: Option<String>,
    /// Where to listen for Live Link Face packets and Face Cap OSC messages (port 0: any free
    /// port, printed).
    #[arg(long, value_name = "ADDR:PORT", default_value = "0.0.0.0:11111")]
    listen: String,
    /// Follow only this subject (Live Link Face's subject name); default: the first heard.
    #[arg(long, value_name = "NAME")]
    subject: Option<String>,
    /// Show the source and the retargeted target side by side in the viewer as frames arrive.
    #[arg(long)]
    view: bool,
    /// With --view: take a screenshot once frame FRAME has arrived: FRAME:FILE.png
    /// (repeatable; the viewer closes and the session stops once all are written).
    #[arg(long = "screenshot-at", value_name = "FRAME:PNG", requires = "view", value_parser = parse_shot)]
    screenshots: Vec<(usize, PathBuf)>,
    /// Send B's rig weights to HOST:PORT every frame.
    #[arg(long, value_name = "HOST:PORT")]
    send: Option<String>,
    /// What --send sends.
    #[arg(long, value_enum, default_value = "livelink")]
    send_as: SendFormat,
    /// Write the session as a GLB when it stops: B's mesh with its morph targets and the
    /// weights animation (`faceret run`'s rig form).
    #[arg(long, value_name = "OUT.glb")]
    record: Option<PathBuf>,
    /// Write the session's B weights as a Live Link Face CSV when it stops (as `run
    /// --curves-out`).
    #[arg(long, value_name = "OUT.csv")]
    curves_out: Option<PathBuf>,
    /// Temporal smoothing of B's weights (`run --smooth`): delays them by about this many
    /// frames (0: none).
    #[arg(long, default_value_t = 0.0)]
    smooth: f64,
    /// Inference backend: auto (native, else ort when the native backend does not run the
    /// graph; as `run`), native, ort (ONNX Runtime) or tract (a build with `tract`).
    #[arg(long, default_value = "auto", value_parser = crate::run::parse_backend)]
    backend: Backend,
    /// Inference threads (1: the frame's latency on one core).
    #[arg(long, default_value_t = 1)]
    threads: usize,
    /// Stop after this many seconds.
    #[arg(long, value_name = "SECONDS")]
    duration: Option<f64>,
    /// Stop when no datagram has come for this many seconds after the first one.
    #[arg(long, value_name = "SECONDS")]
    exit_idle: Option<f64>,
    /// No line a second while running (the closing report is printed).
    #[arg(long)]
    quiet: bool,
    /// Retarget every frame that comes in order, even when behind the stream (a complete
    /// recording; the latency grows while behind). Default: when frames wait, only the newest
    /// is retargeted and the others are counted as skipped.
    #[arg(long)]
    every_frame: bool,
    /// Instead of listening: send this recorded Live Link Face CSV as the app would.
    #[arg(long, value_name = "TAKE.csv", conflicts_with_all = ["view", "send", "record", "curves_out", "rig"])]
    replay: Option<PathBuf>,
    /// With --replay: where to send it.
    #[arg(
        long,
        value_name = "HOST:PORT",
        default_value = "127.0.0.1:11111",
        requires = "replay"
    )]
    to: String,
    /// With --replay: frames a second (default: the take's).
    #[arg(long, requires = "replay")]
    fps: Option<f64>,
    /// With --replay: how many times to send the take (0: until stopped).
    #[arg(long, default_value_t = 1, requires = "replay")]
    loops: u32,
    /// With --replay: the wire format.
    #[arg(long, value_enum, default_value = "livelink", requires = "replay")]
    replay_as: ReplayFormat,
}

fn parse_shot(s: &str) -> Result<(usize, PathBuf), String> {
    let (frame, path) = s
        .split_once(':')
        .ok_or_else(|| format!("'{s}' is not FRAME:FILE.png"))?;
    let frame = frame
        .trim()
        .parse()
        .map_err(|_| format!("'{frame}' is not a frame number"))?;
    if path.is_empty() {
        return Err(format!("'{s}' names no file"));
    }
    Ok((frame, PathBuf::from(path)))
}

/// When the session stops by itself.
#[derive(Debug, Clone, Copy)]
struct Limits {
    duration: Option<Duration>,
    idle: Option<Duration>,
    quiet: bool,
    /// Retarget only the newest of the frames waiting (else every frame, in order).
    keep_up: bool,
}

pub fn run(args: &LiveArgs) -> Result<()> {
    let stop = Arc::new(AtomicBool::new(false));
    let handler = stop.clone();
    ctrlc::set_handler(move || handler.store(true, Ordering::SeqCst))
        .context("cannot catch Ctrl-C")?;
    if let Some(take) = &args.replay {
        let r = replay::Replay {
            take,
            to: &args.to,
            fps: args.fps,
            loops: args.loops,
            format: args.replay_as,
            subject: args.subject.as_deref().unwrap_or("faceret_replay"),
        };
        let lines = replay::replay(&r, &stop)?;
        return crate::emit(&(lines.join("\n") + "\n"));
    }
    let limits = limits(args)?;
    let (session, socket, outputs) = open(args)?;
    let finished = if args.view {
        serve_with_viewer(args, session, &socket, &stop, limits)?
    } else {
        let mut session = session;
        let why = serve(&mut session, &socket, &stop, limits)?;
        (session, why)
    };
    close(finished, &outputs)
}

fn limits(args: &LiveArgs) -> Result<Limits> {
    let seconds = |v: Option<f64>, option: &str| -> Result<Option<Duration>> {
        v.map(|s| {
            if s.is_finite() && s > 0.0 && s < 1e9 {
                Ok(Duration::from_secs_f64(s))
            } else {
                bail!("{option} must be a positive number of seconds, not {s}")
            }
        })
        .transpose()
    };
    if !(args.smooth.is_finite() && args.smooth >= 0.0) {
        bail!("--smooth must be a number ≥ 0, not {}", args.smooth);
    }
    Ok(Limits {
        duration: seconds(args.duration, "--duration")?,
        idle: seconds(args.exit_idle, "--exit-idle")?,
        quiet: args.quiet,
        keep_up: !args.every_frame,
    })
}

#[cfg(feature = "viewer")]
fn serve_with_viewer(
    args: &LiveArgs,
    session: Session,
    socket: &UdpSocket,
    stop: &Arc<AtomicBool>,
    limits: Limits,
) -> Result<(Session, String)> {
    view::serve_with_viewer(args.screenshots.clone(), session, socket, stop, limits)
}

#[cfg(not(feature = "viewer"))]
fn serve_with_viewer(
    _: &LiveArgs,
    _: Session,
    _: &UdpSocket,
    _: &Arc<AtomicBool>,
    _: Limits,
) -> Result<(Session, String)> {
    bail!("--view: this faceret was built without the viewer (cargo feature `viewer`)")
}

/// What is written when the session stops.
struct Outputs {
    record: Option<PathBuf>,
    curves_out: Option<PathBuf>,
    /// B's mesh (the bundle's), which the recording's GLB is written on.
    mesh: Mesh,
}

/// What sees every frame retargeted (the viewer's feed).
type FrameObserver = Box<dyn FnMut(&LiveRetargeter, &Frame) + Send>;
/// What gets the line a second (the viewer's status line).
type StatusSink = Box<dyn FnMut(&str) + Send>;

/// Everything the loop works with.
pub struct Session {
    live: LiveRetargeter,
    decoder: Decoder,
    order: FrameOrder,
    sender: Option<Sender>,
    recording: Option<Recording>,
    counters: Counters,
    meter: Meter,
    first_failure: Option<String>,
    last_malformed: Option<String>,
    /// Called with every frame retargeted (the viewer's feed).
    observer: Option<FrameObserver>,
    /// Called with every line a second.
    status: Option<StatusSink>,
}

/// Loads the bundle and the rig, checks the outputs, binds the port; says what it did.
fn open(args: &LiveArgs) -> Result<(Session, UdpSocket, Outputs)> {
    let model = crate::run::resolve_model(args.model.as_deref())?;
    if args.threads == 0 {
        bail!("--threads must be at least 1");
    }
    let options = RetargetOptions {
        backend: args.backend,
        threads: args.threads,
        ..RetargetOptions::default()
    };
    let retargeter = Retargeter::load(&model, options)
        .with_context(|| format!("cannot open the model {}", model.display()))?;
    let rig = source_rig(args, &retargeter)?;
    let b_mesh = retargeter.target().rest.clone();
    let mut lines = vec![format!(
        "model: {} ('{}', {} vertices → '{}', {} vertices); {}",
        model.display(),
        retargeter.source().name,
        retargeter.source_vertex_count(),
        retargeter.target().name,
        retargeter.target_vertex_count(),
        retargeter.describe()
    )];
    let guard_inputs = inputs_guard(&model, &retargeter, args.rig.as_deref());
    let curves = live_link_curve_names();
    let options = LiveOptions {
        smooth: args.smooth,
    };
    let live = LiveRetargeter::new(retargeter, rig, &curves, &b_mesh.morph_targets, options)?;
    lines.extend(BindingReport::new(&curves, live.binding(), live.rig()).lines());
    let names = live.target_names().to_vec();
    let wants_weights = args.send.is_some() || args.record.is_some() || args.curves_out.is_some();
    if wants_weights && names.is_empty() {
        bail!(
            "{}: B has no morph targets, so there are no rig weights to send or record (the \
             viewer shows B's retargeted frames: --view)",
            model.display()
        );
    }
    lines.extend(rig_line(names.len(), args.smooth));
    let outputs = guard_outputs(args, guard_inputs, b_mesh)?;
    let sender = match &args.send {
        Some(to) => {
            let subject = &live.retargeter().target().name;
            let (sender, notes) = Sender::new(to, args.send_as, &names, subject)?;
            lines.extend(notes);
            Some(sender)
        }
        None => None,
    };
    let (socket, line) = listen(args)?;
    lines.push(line);
    crate::emit(&(lines.join("\n") + "\n"))?;
    let recording =
        (args.record.is_some() || args.curves_out.is_some()).then(|| Recording::new(&names));
    let session = Session {
        live,
        decoder: Decoder::new(args.subject.clone()),
        order: FrameOrder::default(),
        sender,
        recording,
        counters: Counters::default(),
        meter: Meter::new(),
        first_failure: None,
        last_malformed: None,
        observer: None,
        status: None,
    };
    Ok((session, socket, outputs))
}

/// What B's rig fit does each frame, and what its smoothing costs (none without targets).
fn rig_line(targets: usize, smooth: f64) -> Option<String> {
    let smoothing = if smooth > 0.0 {
        format!(
            ", smoothing {smooth}: the weights lag about {smooth} frames ({:.1} ms at 60 fps)",
            smooth * 1e3 / 60.0
        )
    } else {
        String::new()
    };
    (targets > 0).then(|| {
        format!(
            "B's rig: {targets} morph targets solved per frame (bounded least squares){smoothing}"
        )
    })
}

/// The socket of `--listen` (reads time out so that a stop is seen), and the line saying where.
fn listen(args: &LiveArgs) -> Result<(UdpSocket, String)> {
    let socket = UdpSocket::bind(&args.listen)
        .with_context(|| format!("--listen {}: cannot listen there", args.listen))?;
    socket
        .set_read_timeout(Some(Duration::from_millis(50)))
        .context("cannot set the socket's timeout")?;
    let local = socket.local_addr().context("the socket has no address")?;
    let line = format!(
        "listening on {local} for Live Link Face packets and Face Cap OSC (Ctrl-C stops{})",
        if args.record.is_some() || args.curves_out.is_some() {
            " and writes the recording"
        } else {
            ""
        }
    );
    Ok((socket, line))
}

/// A's rig: `--rig` (its mesh that is the bundle's source, carried into its space, as `run
/// --curves` takes it), else the bundle's source rest mesh.
fn source_rig(args: &LiveArgs, retargeter: &Retargeter) -> Result<Mesh> {
    let c = retargeter.source();
    let Some(path) = &args.rig else {
        if c.rest.morph_targets.is_empty() {
            bail!(
                "{}: the bundle's source rest mesh has no morph targets for the curves to \
                 drive; give A's rig with --rig",
                c.rest_path.display()
            );
        }
        return Ok(c.rest.clone());
    };
    let file = faceret::io::load_mesh(path)
        .with_context(|| format!("cannot read the rig {}", path.display()))?;
    let bundle_file = format!("'{}', {}", c.name, c.rest_path.display());
    let wanted = Wanted {
        what: "source character",
        rest: &c.rest.positions,
        bundle_file: &bundle_file,
        option: "--source-part",
    };
    let (rig, notes) = pick_character(path, file, args.source_part.as_deref(), &wanted)?;
    for n in notes {
        crate::emit(&format!("note: --rig: {n}\n"))?;
    }
    Ok(rig)
}

fn inputs_guard(model: &Path, r: &Retargeter, rig: Option<&Path>) -> OutputGuard {
    let mut guard = OutputGuard::new();
    guard.bundle(model);
    for c in [&r.bundle().a, &r.bundle().b] {
        for path in [&c.rest_path, &c.landmarks_path] {
            let name = path.file_name().unwrap_or_default().to_string_lossy();
            guard.input(path, format!("the bundle's {name}"));
        }
    }
    if let Some(rig) = rig {
        guard.input(rig, format!("the rig {}", rig.display()));
    }
    guard
}

/// The recording's files: never over an input or each other, only a .glb for the GLB.
fn guard_outputs(args: &LiveArgs, mut guard: OutputGuard, mesh: Mesh) -> Result<Outputs> {
    if let Some(glb) = &args.record {
        let is_glb = glb
            .extension()
            .is_some_and(|e| e.eq_ignore_ascii_case("glb"));
        if !is_glb {
            bail!(
                "{}: --record writes binary glTF; give it a .glb name",
                glb.display()
            );
        }
        guard.output(glb, "--record GLB")?;
    }
    if let Some(csv) = &args.curves_out {
        guard.output(csv, "--curves-out CSV")?;
    }
    Ok(Outputs {
        record: args.record.clone(),
        curves_out: args.curves_out.clone(),
        mesh,
    })
}

impl Session {
    /// One datagram: the frame to retarget, if it is one in order (everything else counted).
    fn classify(&mut self, bytes: &[u8]) -> Option<Frame> {
        self.counters.datagrams += 1;
        let frame = match self.decoder.read(bytes) {
            Datagram::Frame(f) => f,
            Datagram::NoFace => {
                self.counters.no_face += 1;
                return None;
            }
            Datagram::Partial => return None,
            Datagram::OtherSubject => {
                self.counters.other_subject += 1;
                return None;
            }
            Datagram::Malformed(why) => {
                self.counters.malformed += 1;
                self.last_malformed = Some(why);
                return None;
            }
        };
        self.counters.frames += 1;
        if self.counters.frames == 1 {
            self.announce_stream();
        }
        match frame.seconds.map(|s| self.order.check_seconds(s)) {
            Some(Verdict::Late) => {
                self.counters.late += 1;
                None
            }
            Some(Verdict::Restart) => {
                self.counters.restarts += 1;
                Some(frame)
            }
            Some(Verdict::Next) | None => Some(frame),
        }
    }

    fn retarget(&mut self, frame: &Frame, arrived: Instant) {
        if let Err(e) = self.live.push(frame.blendshapes()) {
            self.counters.failed += 1;
            self.first_failure.get_or_insert_with(|| e.to_string());
            return;
        }
        if let Some(sender) = &mut self.sender {
            sender.send(self.live.target_weights(), frame);
        }
        self.meter.add(arrived.elapsed());
        self.counters.retargeted += 1;
        if let Some(r) = &mut self.recording {
            r.push(self.live.target_weights(), frame, arrived);
        }
        if let Some(observe) = &mut self.observer {
            observe(&self.live, frame);
        }
    }

    fn announce_stream(&self) {
        let line = match &self.decoder.origin {
            Some(Origin::LiveLink {
                subject,
                device,
                rate,
            }) => format!(
                "stream: Live Link Face, subject '{subject}' (device {device}){}",
                rate.map_or(String::new(), |r| format!(", {r} fps"))
            ),
            Some(Origin::FaceCap) => "stream: Face Cap OSC".to_string(),
            None => return,
        };
        let _ = crate::emit(&(line + "\n"));
    }

    fn tick(&mut self, quiet: bool) {
        if self.meter.window_elapsed() < Duration::from_secs(1) {
            return;
        }
        let line = self.meter.window_line(&self.counters);
        if let Some(status) = &mut self.status {
            status(&line);
        }
        if !quiet {
            let _ = crate::emit(&(line + "\n"));
        }
    }
}

/// Receives and retargets until stopped; says why it stopped.
fn serve(
    session: &mut Session,
    socket: &UdpSocket,
    stop: &AtomicBool,
    limits: Limits,
) -> Result<String> {
    // Any datagram fits; those larger than a packet are refused by the decoders.
    let mut buf = vec![0u8; 1 << 16];
    let started = Instant::now();
    let mut last_datagram: Option<Instant> = None;
    loop {
        if stop.load(Ordering::SeqCst) {
            return Ok("interrupted".into());
        }
        if limits.duration.is_some_and(|d| started.elapsed() >= d) {
            return Ok("--duration reached".into());
        }
        if let (Some(idle), Some(last)) = (limits.idle, last_datagram) {
            if last.elapsed() >= idle {
                return Ok(format!("no datagram for {} s", idle.as_secs_f64()));
            }
        }
        match socket.recv_from(&mut buf) {
            Ok((n, _)) => {
                let mut arrived = Instant::now();
                last_datagram = Some(arrived);
                let mut newest = session.classify(&buf[..n]);
                if limits.keep_up {
                    // Behind the stream (a stall, a model slower than the frame rate): only
                    // the newest of the frames waiting is retargeted.
                    for (frame, at) in drain(session, socket, &mut buf)? {
                        if newest.is_some() {
                            session.counters.behind += 1;
                        }
                        (newest, arrived) = (Some(frame), at);
                    }
                }
                if let Some(frame) = newest {
                    session.retarget(&frame, arrived);
                }
            }
            Err(e)
                if matches!(
                    e.kind(),
                    std::io::ErrorKind::WouldBlock
                        | std::io::ErrorKind::TimedOut
                        | std::io::ErrorKind::Interrupted
                ) => {}
            // A refused send to --send's host shows up here on some systems: not our input.
            Err(e) if e.kind() == std::io::ErrorKind::ConnectionRefused => {}
            Err(e) => return Err(e).context("cannot receive"),
        }
        session.tick(limits.quiet);
    }
}

/// The datagrams waiting on the socket, read without blocking: the frames among them, with
/// when each was read.
fn drain(
    session: &mut Session,
    socket: &UdpSocket,
    buf: &mut [u8],
) -> Result<Vec<(Frame, Instant)>> {
    socket
        .set_nonblocking(true)
        .context("cannot read the socket without blocking")?;
    let mut frames = Vec::new();
    while let Ok((n, _)) = socket.recv_from(buf) {
        if let Some(frame) = session.classify(&buf[..n]) {
            frames.push((frame, Instant::now()));
        }
    }
    socket
        .set_nonblocking(false)
        .context("cannot set the socket back to blocking")?;
    Ok(frames)
}

/// The closing report and the recording.
fn close((session, why): (Session, String), outputs: &Outputs) -> Result<()> {
    let mut lines = session.meter.summary(&session.counters, &why);
    if let Some(why) = &session.last_malformed {
        lines.push(format!("  last malformed datagram: {why}"));
    }
    if let Some(e) = &session.first_failure {
        lines.push(format!("  first failed frame: {e}"));
    }
    if let Some(s) = &session.sender {
        lines.push(format!(
            "sent {} frames to {}{}",
            s.sent,
            s.to,
            match (&s.last_error, s.errors) {
                (Some(e), n) => format!(" ({n} sends failed, the last: {e})"),
                _ => String::new(),
            }
        ));
    }
    if let Some(residual) = session.live.residual().filter(|r| r.count() > 0) {
        lines.push(format!(
            "rig fit residual: mean {:.4}, p99 {:.4}, max {:.4} (B's units)",
            residual.mean(),
            residual.quantile(0.99),
            residual.worst().0
        ));
    }
    if let Some(r) = &session.recording {
        let name = format!("{}_live", session.live.retargeter().target().name);
        lines.extend(r.write(
            outputs.record.as_deref(),
            outputs.curves_out.as_deref(),
            &outputs.mesh,
            &name,
        )?);
    }
    crate::emit(&(lines.join("\n") + "\n"))
}
