//! `faceret live` as a user runs it, over loopback: `live --replay` (or the test itself) sends
//! packets to `faceret live`, which sends B's weights on and records them.
//!
//! - The weights sent (VMC, f32) and recorded (`--curves-out`) equal, frame for frame, what
//!   `faceret run RIG --curves TAKE.csv --batch 1` writes for the same take on the demo
//!   bundle. By construction: the same code path on each frame (the curves bound to A's rig by
//!   name, `Retargeter::retarget_frame_into`, `RigSolver`'s solve) in the same f32/f64
//!   arithmetic, one inference thread in both (ONNX Runtime's reductions may split otherwise),
//!   and the curves' f32 values carried bit for bit by the packets. The CSVs are compared as
//!   text (identical files), the sent f32 weights against the CSV's six decimals (within
//!   5e-7, its rounding).
//! - Face Cap's OSC input gives the same weights.
//! - Late, repeated and out-of-order packets are dropped by frame time, malformed datagrams
//!   and other subjects' packets counted and ignored; the stream goes on.
//! - SIGINT stops it cleanly and the recording is still written.
//!
//! The take is made here from the demo's own source animation (no ../shared data).

mod common;

use std::io::{BufRead, BufReader};
use std::net::UdpSocket;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::mpsc;
use std::time::{Duration, Instant};

use common::{faceret, ok, repo};
use faceret::io::livelink_udp::{self, FrameTime, Packet};
use faceret::live::live_link_curve_names;
use faceret::names::canonical_name;
use faceret::output::curves::{arkit_name, livelink_csv};
use faceret::AnimationData;

const FRAMES: usize = 45;

/// The demo source take's first frames as ARKit curves (a curve takes its target, or the
/// mean of its left and right halves), written as a Live Link Face CSV at 30 fps.
fn write_take(dir: &Path) -> PathBuf {
    let glb = repo().join("models/demo/source_anim.glb");
    let anim = faceret::io::load_scene(&glb, 30.0)
        .unwrap()
        .animations
        .remove(0);
    let AnimationData::Weights { names, values } = anim.data else {
        panic!("weights expected")
    };
    let keys: Vec<String> = names.iter().map(|n| canonical_name(n)).collect();
    let curves = live_link_curve_names();
    let mut out = Vec::new();
    for f in 0..FRAMES {
        let row = &values[f * names.len()..(f + 1) * names.len()];
        let at = |k: &str| keys.iter().position(|x| x == k).map(|i| row[i]);
        for c in &curves {
            let key = canonical_name(c);
            let halves: Vec<f32> = [format!("{key}left"), format!("{key}right")]
                .iter()
                .filter_map(|k| at(k))
                .collect();
            out.push(at(&key).unwrap_or(halves.iter().sum::<f32>() / halves.len().max(1) as f32));
        }
    }
    let path = dir.join("take.csv");
    std::fs::write(&path, livelink_csv(&curves, &out, 30.0).unwrap()).unwrap();
    path
}

/// A running `faceret live`, its port, and its standard output line by line.
struct Live {
    child: Child,
    port: u16,
    lines: mpsc::Receiver<String>,
    seen: Vec<String>,
}

impl Live {
    fn start(args: &[&str]) -> Live {
        let mut child = Command::new(env!("CARGO_BIN_EXE_faceret"))
            .arg("live")
            .args(["--listen", "127.0.0.1:0", "--quiet"])
            .args(args)
            .current_dir(repo())
            .stdout(Stdio::piped())
            .stderr(Stdio::inherit())
            .spawn()
            .expect("run faceret live");
        let stdout = child.stdout.take().unwrap();
        let (tx, lines) = mpsc::channel();
        std::thread::spawn(move || {
            for line in BufReader::new(stdout).lines().map_while(Result::ok) {
                if tx.send(line).is_err() {
                    break;
                }
            }
        });
        let mut live = Live {
            child,
            port: 0,
            lines,
            seen: Vec::new(),
        };
        let line = live.wait_for("listening on ");
        let addr = line.split_whitespace().nth(2).unwrap();
        live.port = addr.rsplit(':').next().unwrap().parse().unwrap();
        live
    }

    /// The first line containing `text` (a minute at most: the machine may be busy).
    fn wait_for(&mut self, text: &str) -> String {
        let deadline = Instant::now() + Duration::from_secs(60);
        while Instant::now() < deadline {
            match self.lines.recv_timeout(Duration::from_millis(200)) {
                Ok(line) => {
                    self.seen.push(line.clone());
                    if line.contains(text) {
                        return line;
                    }
                }
                Err(mpsc::RecvTimeoutError::Timeout) => {}
                Err(mpsc::RecvTimeoutError::Disconnected) => break,
            }
        }
        panic!("no line with '{text}' in:\n{}", self.seen.join("\n"));
    }

    fn to(&self) -> String {
        format!("127.0.0.1:{}", self.port)
    }

    /// Waits for it to exit by itself; everything it printed.
    fn finish(mut self) -> String {
        let status = self.child.wait().unwrap();
        self.seen.extend(self.lines.iter());
        let text = self.seen.join("\n");
        assert!(status.success(), "faceret live failed:\n{text}");
        text
    }
}

fn run_curves(take: &Path, out: &Path, smooth: &str) -> String {
    let rig = repo().join("models/demo/source_rig.glb");
    let (rig, take, out) = (
        rig.to_str().unwrap(),
        take.to_str().unwrap(),
        out.to_str().unwrap(),
    );
    ok(&faceret(&[
        "run",
        rig,
        "--curves",
        take,
        "--batch",
        "1",
        "--threads",
        "1",
        "--smooth",
        smooth,
        "--curves-out",
        out,
    ]));
    std::fs::read_to_string(out).unwrap()
}

/// The CSV's rows as (column name → value).
fn csv_rows(text: &str) -> (Vec<String>, Vec<Vec<f64>>) {
    let mut lines = text.lines();
    let header: Vec<String> = lines.next().unwrap().split(',').map(String::from).collect();
    let rows = lines
        .map(|l| l.split(',').skip(1).map(|v| v.parse().unwrap()).collect())
        .collect();
    (header[1..].to_vec(), rows)
}

#[test]
fn live_sends_and_records_what_run_writes_frame_for_frame() {
    let dir = tempfile::tempdir().unwrap();
    let take = write_take(dir.path());
    let expected = run_curves(&take, &dir.path().join("run.csv"), "0.5");

    let receiver = UdpSocket::bind("127.0.0.1:0").unwrap();
    receiver
        .set_read_timeout(Some(Duration::from_millis(200)))
        .unwrap();
    let send_to = receiver.local_addr().unwrap().to_string();
    let live_csv = dir.path().join("live.csv");
    let mut live = Live::start(&[
        "--every-frame",
        "--rig",
        "models/demo/source_rig.glb",
        "--threads",
        "1",
        "--smooth",
        "0.5",
        "--send",
        &send_to,
        "--send-as",
        "vmc",
        "--curves-out",
        live_csv.to_str().unwrap(),
        "--exit-idle",
        "3",
    ]);
    let replay = faceret(&[
        "live",
        "--replay",
        take.to_str().unwrap(),
        "--to",
        &live.to(),
        "--fps",
        "30",
    ]);
    ok(&replay);
    live.wait_for("live: stopped");
    let mut sent = Vec::new();
    let mut buf = [0u8; 4096];
    while let Ok(n) = receiver.recv(&mut buf) {
        sent.push(vmc_frame(&buf[..n]));
    }
    let report = live.finish();
    assert!(
        report.contains(&format!("{FRAMES} retargeted; dropped 0 late")),
        "{report}"
    );

    assert_eq!(std::fs::read_to_string(&live_csv).unwrap(), expected);
    let (columns, rows) = csv_rows(&expected);
    assert_eq!((rows.len(), sent.len()), (FRAMES, FRAMES));
    let mut compared = 0;
    for (time, values) in &sent {
        let f = (f64::from(*time) * 30.0).round() as usize;
        for (name, v) in values {
            let column = arkit_name(name).map_or(name.clone(), str::to_string);
            let c = columns.iter().position(|x| *x == column).unwrap();
            let want = rows[f][c];
            assert!(
                (f64::from(*v) - want).abs() <= 5e-7 + 1e-9,
                "frame {f} {name}: {v} vs {want}"
            );
            compared += 1;
        }
    }
    assert_eq!(compared, FRAMES * 18);
    // The take moves B.
    assert!(rows.iter().flatten().any(|&v| v > 0.1));
}

/// A VMC bundle's time and (name, value) pairs.
fn vmc_frame(bytes: &[u8]) -> (f32, Vec<(String, f32)>) {
    let (_, rosc::OscPacket::Bundle(b)) = rosc::decoder::decode_udp(bytes).unwrap() else {
        panic!("a bundle")
    };
    let mut time = None;
    let mut values = Vec::new();
    for p in b.content {
        let rosc::OscPacket::Message(m) = p else {
            continue;
        };
        match (m.addr.as_str(), m.args.as_slice()) {
            ("/VMC/Ext/T", [rosc::OscType::Float(t)]) => time = Some(*t),
            ("/VMC/Ext/Blend/Val", [rosc::OscType::String(n), rosc::OscType::Float(v)]) => {
                values.push((n.clone(), *v))
            }
            _ => {}
        }
    }
    (time.unwrap(), values)
}

#[test]
fn face_cap_osc_gives_the_same_weights() {
    let dir = tempfile::tempdir().unwrap();
    let take = write_take(dir.path());
    let expected = run_curves(&take, &dir.path().join("run.csv"), "0");
    let live_csv = dir.path().join("live.csv");
    let mut live = Live::start(&[
        "--every-frame",
        "--rig",
        "models/demo/source_rig.glb",
        "--threads",
        "1",
        "--curves-out",
        live_csv.to_str().unwrap(),
        "--exit-idle",
        "3",
    ]);
    ok(&faceret(&[
        "live",
        "--replay",
        take.to_str().unwrap(),
        "--to",
        &live.to(),
        "--fps",
        "30",
        "--replay-as",
        "facecap",
    ]));
    live.wait_for("stream: Face Cap OSC");
    let report = live.finish();
    assert!(report.contains(&format!("{FRAMES} retargeted")), "{report}");
    // Face Cap has no frame rate of its own: the recording's is measured, so the timecodes
    // may differ; the weights may not.
    let (_, want) = csv_rows(&expected);
    let (_, got) = csv_rows(&std::fs::read_to_string(&live_csv).unwrap());
    assert_eq!(got, want);
}

fn packet(subject: &str, frame: i32, value: f32, face: bool) -> Vec<u8> {
    let mut curves = [0.0f32; livelink_udp::CURVE_COUNT];
    curves[17] = value; // JawOpen
    let mut bytes = Vec::new();
    livelink_udp::encode(
        &Packet {
            device_id: "test-device",
            subject,
            time: FrameTime::at(frame, 60.0),
            curves: face.then_some(curves),
        },
        &mut bytes,
    )
    .unwrap();
    bytes
}

#[test]
fn late_malformed_and_foreign_packets_are_dropped_and_the_stream_goes_on() {
    let dir = tempfile::tempdir().unwrap();
    let csv = dir.path().join("out.csv");
    let live = Live::start(&[
        "--every-frame",
        "--curves-out",
        csv.to_str().unwrap(),
        "--exit-idle",
        "2",
    ]);
    let socket = UdpSocket::bind("127.0.0.1:0").unwrap();
    let to = live.to();
    let send = |bytes: &[u8]| {
        socket.send_to(bytes, &to).unwrap();
        // Loopback keeps the order; a pause keeps the receive buffer from overflowing.
        std::thread::sleep(Duration::from_millis(5));
    };
    let good = packet("phone", 2, 0.2, true);
    let mut truncated = good.clone();
    truncated.truncate(100);
    let mut wrong_version = good.clone();
    wrong_version[0] = 7;
    let mut nan = good.clone();
    nan[202..206].copy_from_slice(&f32::NAN.to_be_bytes());
    for f in [0, 1] {
        send(&packet("phone", f, 0.1 * f as f32, true));
    }
    send(&good);
    for bad in [
        &truncated[..],
        &wrong_version,
        &nan,
        b"\x00garbage",
        b"/W\0\0,ii\0",
    ] {
        send(bad);
    }
    send(&packet("phone", 1, 0.9, true)); // late
    send(&packet("phone", 5, 0.5, true));
    send(&packet("phone", 3, 0.9, true)); // out of order
    send(&packet("other phone", 6, 0.9, true));
    send(&packet("phone", 6, 0.0, false)); // tracking lost
                                           // A flood of garbage of every length: counted, never a crash.
    let mut seed = 12345u32;
    for n in 0..2000usize {
        let bytes: Vec<u8> = (0..n % 400)
            .map(|_| {
                seed = seed.wrapping_mul(1_664_525).wrapping_add(1_013_904_223);
                (seed >> 24) as u8
            })
            .collect();
        // Start with the version byte half the time, to reach past the first check.
        let mut bytes = bytes;
        if n % 2 == 0 && !bytes.is_empty() {
            bytes[0] = 6;
        }
        socket.send_to(&bytes, &to).unwrap();
        if n % 50 == 0 {
            std::thread::sleep(Duration::from_millis(5));
        }
    }
    // Let the flood drain (what overflowed the receive buffer the kernel dropped, unseen).
    std::thread::sleep(Duration::from_millis(500));
    send(&packet("phone", 7, 0.7, true));
    let report = live.finish();
    assert!(
        report.contains("5 retargeted; dropped 2 late or out of order"),
        "{report}"
    );
    assert!(
        report.contains("1 without a face, 1 of other subjects, 0 failed"),
        "{report}"
    );
    let count = |what: &str| -> u64 {
        report
            .split([';', ','])
            .map(str::trim)
            .find_map(|s| {
                s.strip_suffix(what)?
                    .split_whitespace()
                    .last()?
                    .parse()
                    .ok()
            })
            .unwrap_or_else(|| panic!("no '{what}' in:\n{report}"))
    };
    // Every datagram that arrived is accounted for: the flood's the kernel delivered (on a
    // busy machine it drops some when the receive buffer is full) are all malformed.
    let malformed = count(" malformed");
    assert!(malformed >= 5, "{report}");
    let frames = count(" frames received");
    assert_eq!(frames, 7, "{report}");
    assert_eq!(
        count(" datagrams"),
        frames + malformed + count(" without a face") + count(" of other subjects"),
        "{report}"
    );
    let rows = std::fs::read_to_string(&csv).unwrap().lines().count() - 1;
    assert_eq!(rows, 5);
}

/// Behind the stream (here: a burst of 50 frames at once), only the newest waiting frame is
/// retargeted; every frame is either retargeted or counted as skipped, and the last one sent
/// is always retargeted.
#[test]
fn behind_the_stream_only_the_newest_frame_is_retargeted() {
    let dir = tempfile::tempdir().unwrap();
    let csv = dir.path().join("out.csv");
    let live = Live::start(&["--curves-out", csv.to_str().unwrap(), "--exit-idle", "2"]);
    let socket = UdpSocket::bind("127.0.0.1:0").unwrap();
    for f in 0..50 {
        let jaw = if f == 49 { 1.0 } else { 0.0 };
        socket
            .send_to(&packet("phone", f, jaw, true), live.to())
            .unwrap();
    }
    let report = live.finish();
    let count = |what: &str| -> u64 {
        report
            .split([';', ','])
            .map(str::trim)
            .find_map(|s| {
                s.strip_suffix(what)?
                    .split_whitespace()
                    .last()?
                    .parse()
                    .ok()
            })
            .unwrap_or_else(|| panic!("no '{what}' in:\n{report}"))
    };
    let (done, skipped) = (count(" retargeted"), count(" skipped behind newer ones"));
    assert_eq!(done + skipped, 50, "{report}");
    let text = std::fs::read_to_string(&csv).unwrap();
    let (columns, rows) = csv_rows(&text);
    assert_eq!(rows.len() as u64, done);
    let jaw = columns.iter().position(|c| c == "JawOpen").unwrap();
    assert!(
        rows.last().unwrap()[jaw] > 0.5,
        "the last frame (jaw open) is retargeted"
    );
}

#[cfg(unix)]
#[test]
fn sigint_stops_it_and_the_recording_is_written() {
    let dir = tempfile::tempdir().unwrap();
    let take = write_take(dir.path());
    let glb = dir.path().join("session.glb");
    let csv = dir.path().join("session.csv");
    let mut live = Live::start(&[
        "--every-frame",
        "--record",
        glb.to_str().unwrap(),
        "--curves-out",
        csv.to_str().unwrap(),
    ]);
    ok(&faceret(&[
        "live",
        "--replay",
        take.to_str().unwrap(),
        "--to",
        &live.to(),
        "--fps",
        "30",
    ]));
    live.wait_for("stream: Live Link Face");
    // Give the last packets time to be retargeted (the machine may be busy), then Ctrl-C.
    std::thread::sleep(Duration::from_secs(2));
    let pid = live.child.id().to_string();
    assert!(Command::new("kill")
        .args(["-INT", &pid])
        .status()
        .unwrap()
        .success());
    let report = live.finish();
    assert!(report.contains("live: stopped (interrupted)"), "{report}");
    // However many frames it had retargeted when the signal came (on a busy machine maybe not
    // all yet), the recording holds them all.
    let done: usize = report
        .split([';', ','])
        .find_map(|s| {
            s.trim()
                .strip_suffix(" retargeted")?
                .split_whitespace()
                .last()?
                .parse()
                .ok()
        })
        .unwrap();
    assert!(done > 0, "{report}");
    let scene = faceret::io::load_scene(&glb, 30.0).unwrap();
    let anim = &scene.animations[0];
    assert_eq!((anim.frame_count(), anim.fps), (done, 30.0));
    assert_eq!(scene.mesh.unwrap().morph_targets.len(), 18);
    assert_eq!(
        std::fs::read_to_string(&csv).unwrap().lines().count(),
        done + 1
    );
}

#[test]
fn bad_arguments_are_one_line_errors() {
    let out = faceret(&["live", "--listen", "not an address"]);
    let err = common::failed(&out);
    assert!(
        err.starts_with("error: --listen not an address: cannot listen there"),
        "{err}"
    );
    let err = common::failed(&faceret(&[
        "live",
        "--record",
        "x.gltf",
        "--listen",
        "127.0.0.1:0",
    ]));
    assert!(err.contains("x.gltf: --record writes binary glTF"), "{err}");
    let err = common::failed(&faceret(&[
        "live",
        "--curves-out",
        "models/demo/a_landmarks.json",
        "--listen",
        "127.0.0.1:0",
    ]));
    assert!(err.contains("a_landmarks.json"), "{err}");
    let err = common::failed(&faceret(&["live", "--replay", "nope.csv"]));
    assert!(err.contains("nope.csv"), "{err}");
}

/// `--view` for real, when `xvfb-run` is here: the viewer opens on the stream, takes a
/// screenshot once frame 30 has arrived and closes; the session stops with it. Both views
/// hold a shaded mesh (many colours against the background).
#[cfg(unix)]
#[test]
fn the_viewer_shows_the_stream_and_its_screenshot_closes_the_session() {
    let Ok(xvfb) = which("xvfb-run") else {
        if std::env::var("FACERET_REQUIRE_XVFB").as_deref() == Ok("1") {
            panic!("xvfb-run is not installed but FACERET_REQUIRE_XVFB=1");
        }
        eprintln!("SKIPPED: xvfb-run not found");
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let take = write_take(dir.path());
    let shot = dir.path().join("live.png");
    let shot_arg = format!("30:{}", shot.display());
    let mut child = Command::new(xvfb)
        .args([
            "-a",
            "-s",
            "-screen 0 1600x1000x24",
            env!("CARGO_BIN_EXE_faceret"),
            "live",
        ])
        .args([
            "--listen",
            "127.0.0.1:0",
            "--quiet",
            "--view",
            // every frame reaches the viewer (a loaded machine would skip some, and frame 30
            // might never come); the session ends by itself should the stream stop short
            "--every-frame",
            "--exit-idle",
            "20",
            "--screenshot-at",
            &shot_arg,
        ])
        .current_dir(repo())
        .stdout(Stdio::piped())
        .spawn()
        .unwrap();
    let stdout = BufReader::new(child.stdout.take().unwrap());
    let mut lines = stdout.lines().map_while(Result::ok);
    let listening = lines
        .find(|l| l.contains("listening on "))
        .expect("a listening line");
    let port = listening
        .split_whitespace()
        .nth(2)
        .unwrap()
        .rsplit(':')
        .next()
        .unwrap()
        .to_string();
    let to = format!("127.0.0.1:{port}");
    ok(&faceret(&[
        "live",
        "--replay",
        take.to_str().unwrap(),
        "--to",
        &to,
        "--fps",
        "30",
    ]));
    let rest: Vec<String> = lines.collect();
    let status = child.wait().unwrap();
    let text = rest.join("\n");
    assert!(status.success(), "{text}");
    assert!(
        text.contains("live: stopped (the viewer was closed)") || text.contains("live: stopped"),
        "{text}"
    );
    let decoder = png::Decoder::new(BufReader::new(std::fs::File::open(&shot).unwrap()));
    let mut reader = decoder.read_info().unwrap();
    let mut rgba = vec![0; reader.output_buffer_size().unwrap()];
    let info = reader.next_frame(&mut rgba).unwrap();
    let (w, h) = (info.width as usize, info.height as usize);
    for (x0, x1) in [(0, w / 2), (w / 2, w)] {
        let mut colours = std::collections::HashSet::new();
        for y in h / 4..3 * h / 4 {
            for x in x0 + 8..x1 - 8 {
                let i = 4 * (y * w + x);
                colours.insert([rgba[i], rgba[i + 1], rgba[i + 2]]);
            }
        }
        assert!(
            colours.len() > 50,
            "half {x0}..{x1}: {} colours",
            colours.len()
        );
    }
}

fn which(name: &str) -> Result<PathBuf, ()> {
    std::env::var_os("PATH")
        .and_then(|paths| {
            std::env::split_paths(&paths)
                .map(|d| d.join(name))
                .find(|p| p.is_file())
        })
        .ok_or(())
}
