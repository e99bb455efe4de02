//! A game loop driving [`faceret::Retargeter`] frame by frame at a fixed 60 Hz tick.
//!
//! Each tick makes a source pose (the source rig's morph targets driven by a few sine curves,
//! as an animation system or a face tracker would), retargets it into a preallocated target
//! buffer with `retarget_frame_into` (no allocation per frame), then sleeps to the next tick.
//! At the end it prints the retargeting latency (median, p99, max), how many ticks went over
//! the 16.7 ms budget, how many heap allocations the loop made (a counting global allocator;
//! ONNX Runtime's own C++ allocations are not seen by it), and the process's peak resident
//! memory (Linux `VmHWM`).
//!
//! ```sh
//! cargo run --release -p faceret --example realtime -- [BUNDLE] [--backend ort|native|tract] \
//!     [--frames N] [--threads T] [--no-sleep]
//! ```
//! BUNDLE defaults to models/demo (tests/fixtures/engine_tiny, the untrained test fixture, when
//! models/demo has no bundle). `--no-sleep` runs the ticks back to back: with
//! `--frames 10000` it shows that streaming a long animation keeps memory flat.

use std::path::PathBuf;
use std::time::{Duration, Instant};

use faceret::{Backend, RetargetOptions, Retargeter};

#[path = "support/counting_alloc.rs"]
mod counting_alloc;

const TICK: Duration = Duration::from_nanos(16_666_667);

fn peak_rss_kib() -> Option<u64> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = status.lines().find(|l| l.starts_with("VmHWM:"))?;
    line.split_whitespace().nth(1)?.parse().ok()
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    // An example runs from its own checkout, never shipped: the build path is the checkout's
    // (the default bundle, models/demo).
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../..");
    let mut bundle: Option<PathBuf> = None;
    let mut frames = 600usize;
    let mut threads = 1usize;
    let mut backend = Backend::default();
    let mut sleep = true;
    let mut args = std::env::args().skip(1);
    while let Some(a) = args.next() {
        match a.as_str() {
            "--frames" => frames = args.next().ok_or("--frames N")?.parse()?,
            "--threads" => threads = args.next().ok_or("--threads T")?.parse()?,
            "--backend" => backend = args.next().ok_or("--backend NAME")?.parse()?,
            "--no-sleep" => sleep = false,
            "-h" | "--help" => {
                println!("realtime [BUNDLE] [--backend ort|native|tract] [--frames N] [--threads T] [--no-sleep]");
                return Ok(());
            }
            _ if a.starts_with("--") => return Err(format!("unknown option {a}").into()),
            _ => bundle = Some(PathBuf::from(a)),
        }
    }
    let root = std::fs::canonicalize(&root).unwrap_or(root);
    let bundle = bundle.unwrap_or_else(|| {
        let demo = root.join("models/demo");
        if demo.join("faceret.json").is_file() {
            demo
        } else {
            root.join("tests/fixtures/engine_tiny")
        }
    });

    let t0 = Instant::now();
    let mut r = Retargeter::load(
        &bundle,
        RetargetOptions {
            threads,
            backend,
            ..RetargetOptions::default()
        },
    )?;
    println!(
        "loaded {} in {:.0} ms: {} → {} vertices; {}",
        bundle.display(),
        t0.elapsed().as_secs_f64() * 1e3,
        r.source_vertex_count(),
        r.target_vertex_count(),
        r.describe()
    );
    let rig = r.source().rest.clone();
    let rss_loaded = peak_rss_kib();

    // Everything a frame needs, allocated once.
    let mut weights = vec![0.0f32; rig.morph_targets.len()];
    let mut pose: Vec<[f32; 3]> = Vec::with_capacity(rig.vertex_count());
    let mut target = vec![[0.0f32; 3]; r.target_vertex_count()];
    let mut latency_us: Vec<f64> = Vec::with_capacity(frames);
    let mut over_budget = 0usize;

    r.retarget_frame_into(&rig.positions, &mut target)?; // first call outside the count
    counting_alloc::start();
    let start = Instant::now();
    let mut next_tick = start;
    for f in 0..frames {
        let time = f as f32 / 60.0;
        for (i, w) in weights.iter_mut().enumerate() {
            *w = 0.5 + 0.5 * (time * (1.0 + 0.37 * i as f32) + i as f32).sin();
        }
        rig.blend_into(&weights, &mut pose);
        if rig.morph_targets.is_empty() {
            for (j, p) in pose.iter_mut().enumerate() {
                p[1] += 0.05 * (time * 3.0 + j as f32 * 0.01).sin();
            }
        }
        let t = Instant::now();
        r.retarget_frame_into(&pose, &mut target)?;
        let dt = t.elapsed();
        latency_us.push(dt.as_secs_f64() * 1e6);
        // (a renderer would upload `target` here)
        next_tick += TICK;
        let now = Instant::now();
        if now > next_tick {
            over_budget += 1;
            next_tick = now;
        } else if sleep {
            std::thread::sleep(next_tick - now);
        }
    }
    let wall = start.elapsed().as_secs_f64();
    let allocations = counting_alloc::stop();
    latency_us.sort_by(f64::total_cmp);
    let pct = |p: f64| latency_us[((latency_us.len() - 1) as f64 * p).round() as usize];
    println!(
        "{frames} frames in {wall:.2} s{}: retarget_frame_into median {:.1} µs, p99 {:.1} µs, \
         max {:.1} µs; {over_budget} ticks over the 16.7 ms budget; {allocations} heap \
         allocations in the loop",
        if sleep { " at 60 Hz" } else { " back to back" },
        pct(0.5),
        pct(0.99),
        latency_us[latency_us.len() - 1]
    );
    if let (Some(a), Some(b)) = (rss_loaded, peak_rss_kib()) {
        println!(
            "peak RSS: {:.1} MiB after loading, {:.1} MiB after {frames} frames",
            a as f64 / 1024.0,
            b as f64 / 1024.0
        );
    }
    Ok(())
}
