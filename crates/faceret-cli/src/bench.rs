//! `faceret bench BUNDLE`: per-frame latency at batch 1 and throughput at batch 64, with 1 and
//! 2 threads, then — in the same run, on the same bundle — onnxruntime-python and PyTorch eager
//! with the FLOP count per frame and the machine's measured FLOP rate (tests/engine_bench.py,
//! found at run time: see [`crate::locate`]).

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::{Duration, Instant};

use anyhow::{bail, Context, Result};
use clap::Args;
use faceret::{Backend, RetargetOptions, Retargeter};
use serde_json::Value;

#[derive(Args)]
pub struct BenchArgs {
    /// The model bundle (a folder with faceret.json).
    bundle: PathBuf,
    /// Inference backends to time, comma separated: ort, native, tract (tract needs a build
    /// with the `tract` feature).
    #[arg(long, default_value = "ort,native", value_parser = crate::run::parse_backend, value_delimiter = ',')]
    backend: Vec<Backend>,
    /// Thread counts to measure, comma separated.
    #[arg(long, default_value = "1,2", value_delimiter = ',')]
    threads: Vec<usize>,
    /// Frames timed one by one (batch 1).
    #[arg(long, default_value_t = 500)]
    frames: usize,
    /// Frames per call for the throughput run.
    #[arg(long, default_value_t = 64)]
    batch: usize,
    /// Seconds spent on each throughput measurement (at least 3 batches).
    #[arg(long, default_value_t = 2.0)]
    seconds: f64,
    /// Skip the Python comparison (onnxruntime-python, PyTorch eager, FLOPs).
    #[arg(long)]
    no_python: bool,
    /// The Python interpreter for tests/engine_bench.py (default: $FACERET_VENV's, else the
    /// .venv of the checkout the script is in, else python3). The script is found at run time:
    /// $FACERET_ENGINE_BENCH, engine_bench.py beside the program, or tests/engine_bench.py of
    /// the checkout the program is in (never from the current folder).
    #[arg(long)]
    python: Option<PathBuf>,
    /// Print the results as JSON.
    #[arg(long)]
    json: bool,
}

/// Source frames to time: the rest shape driven by its morph targets (or gently waved when it
/// has none), different every frame.
pub fn sample_frames(r: &Retargeter, count: usize) -> Vec<[f32; 3]> {
    let rest = &r.source().rest;
    let mut out = Vec::with_capacity(count * rest.vertex_count());
    let mut shape = Vec::new();
    for f in 0..count {
        if rest.morph_targets.is_empty() {
            let t = f as f32 * 0.05;
            out.extend(rest.positions.iter().enumerate().map(|(j, p)| {
                let s = 0.05 * (t + j as f32 * 0.01).sin();
                [p[0], p[1] + s, p[2]]
            }));
        } else {
            let w: Vec<f32> = (0..rest.morph_targets.len())
                .map(|i| (0.5 + 0.5 * (f as f32 * 0.07 + i as f32 * 1.3).sin()) * 0.8)
                .collect();
            rest.blend_into(&w, &mut shape);
            out.extend_from_slice(&shape);
        }
    }
    out
}

#[derive(Debug, Clone)]
struct Row {
    backend: Backend,
    threads: usize,
    median_ms: f64,
    p99_ms: f64,
    batch_ms_per_frame: f64,
    frames_per_s: f64,
}

fn percentile(sorted: &[f64], p: f64) -> f64 {
    let i = ((sorted.len() as f64 - 1.0) * p).round() as usize;
    sorted[i.min(sorted.len() - 1)]
}

fn measure(args: &BenchArgs, backend: Backend, threads: usize) -> Result<(Row, String)> {
    let mut r = Retargeter::load(
        &args.bundle,
        RetargetOptions {
            backend,
            threads,
            max_batch: args.batch,
            ..RetargetOptions::default()
        },
    )
    .with_context(|| format!("cannot load the bundle {}", args.bundle.display()))?;
    let (vi, vo) = (r.source_vertex_count(), r.target_vertex_count());
    let pool = 256.max(args.batch);
    let frames = sample_frames(&r, pool);
    let mut out = vec![[0.0f32; 3]; vo];
    for f in 0..20 {
        let i = f % pool;
        r.retarget_frame_into(&frames[i * vi..(i + 1) * vi], &mut out)?;
    }
    let mut times = Vec::with_capacity(args.frames);
    for f in 0..args.frames {
        let i = f % pool;
        let t = Instant::now();
        r.retarget_frame_into(&frames[i * vi..(i + 1) * vi], &mut out)?;
        times.push(t.elapsed().as_secs_f64() * 1e3);
    }
    times.sort_by(f64::total_cmp);
    let b = args.batch;
    let mut bout = vec![[0.0f32; 3]; b * vo];
    r.retarget_batch_into(&frames[..b * vi], b, &mut bout)?; // warm-up
    let budget = Duration::from_secs_f64(args.seconds);
    let start = Instant::now();
    let mut batches = 0usize;
    while batches < 3 || start.elapsed() < budget {
        let i = (batches * 7) % (pool - b + 1);
        r.retarget_batch_into(&frames[i * vi..(i + b) * vi], b, &mut bout)?;
        batches += 1;
    }
    let secs = start.elapsed().as_secs_f64();
    let per_frame = secs * 1e3 / (batches * b) as f64;
    Ok((
        Row {
            backend,
            threads,
            median_ms: percentile(&times, 0.5),
            p99_ms: percentile(&times, 0.99),
            batch_ms_per_frame: per_frame,
            frames_per_s: 1e3 / per_frame,
        },
        r.describe(),
    ))
}

/// The interpreter for `script`: `--python`, else `$FACERET_VENV`'s, else the `.venv` of the
/// checkout the script is in, else `python3`.
fn python_for(args: &BenchArgs, script: &Path) -> PathBuf {
    if let Some(p) = &args.python {
        return p.clone();
    }
    let checkout_venv = || {
        let checkout = script.parent()?.parent()?;
        Some(checkout.join(".venv"))
    };
    let venv = std::env::var_os("FACERET_VENV")
        .filter(|v| !v.is_empty())
        .map(PathBuf::from)
        .or_else(checkout_venv);
    match venv.map(|v| v.join("bin/python")) {
        Some(py) if py.is_file() => py,
        _ => PathBuf::from("python3"),
    }
}

fn python_side(args: &BenchArgs) -> std::result::Result<Value, String> {
    let script = crate::locate::engine_bench_script()?;
    let python = python_for(args, &script);
    let threads: Vec<String> = args.threads.iter().map(|t| t.to_string()).collect();
    let out = Command::new(&python)
        .arg(&script)
        .arg("time")
        .arg(&args.bundle)
        .args(["--json", "--threads", &threads.join(",")])
        .args(["--frames", &args.frames.min(300).to_string()])
        .args(["--batch", &args.batch.to_string()])
        .output()
        .map_err(|e| format!("cannot run {}: {e}", python.display()))?;
    if !out.status.success() {
        return Err(format!(
            "{} {} failed: {}",
            python.display(),
            script.display(),
            String::from_utf8_lossy(&out.stderr).trim()
        ));
    }
    serde_json::from_slice(&out.stdout).map_err(|e| format!("bad JSON from the script: {e}"))
}

/// What the Python side gave (the script's JSON), or why there is none.
type PythonSide = std::result::Result<Value, String>;

/// `faceret bench`: times every backend at every thread count, then prints the report.
pub fn run(args: &BenchArgs) -> Result<()> {
    check_args(args)?;
    let (rows, described) = measure_all(args)?;
    let bundle = faceret::bundle::Bundle::load(&args.bundle)?;
    let py = if args.no_python {
        Err("skipped (--no-python)".to_string())
    } else {
        python_side(args)
    };
    if args.json {
        let v = json_report(args, &bundle, &described, &rows, &py);
        return crate::emit(&(serde_json::to_string_pretty(&v)? + "\n"));
    }
    crate::emit(&text_report(args, &bundle, &described, &rows, &py))
}

/// The most frames timed one by one (they are made, and held, before timing).
const MAX_FRAMES: usize = 100_000;

/// Refuses arguments that would measure nothing, or more than memory holds (before any
/// bundle is loaded).
fn check_args(args: &BenchArgs) -> Result<()> {
    use faceret::retarget::{MAX_BATCH, MAX_THREADS};
    if args.threads.is_empty() || args.threads.iter().any(|t| !(1..=MAX_THREADS).contains(t)) {
        bail!("--threads needs thread counts of 1 to {MAX_THREADS}");
    }
    if !(1..=MAX_FRAMES).contains(&args.frames) || !(1..=MAX_BATCH).contains(&args.batch) {
        bail!("--frames must be 1 to {MAX_FRAMES} and --batch 1 to {MAX_BATCH}");
    }
    if args.backend.is_empty() {
        bail!("--backend needs at least one backend");
    }
    Ok(())
}

/// A row per backend and thread count, and the distinct engine descriptions.
fn measure_all(args: &BenchArgs) -> Result<(Vec<Row>, Vec<String>)> {
    let mut rows = Vec::new();
    let mut described = Vec::new();
    for &b in &args.backend {
        for &t in &args.threads {
            let (row, d) = measure(args, b, t)?;
            rows.push(row);
            if !described.contains(&d) {
                described.push(d);
            }
        }
    }
    Ok((rows, described))
}

/// The results as `--json` prints them.
fn json_report(
    args: &BenchArgs,
    bundle: &faceret::bundle::Bundle,
    described: &[String],
    rows: &[Row],
    py: &PythonSide,
) -> Value {
    let rust: Vec<Value> = rows
        .iter()
        .map(|r| {
            serde_json::json!({
                "backend": r.backend.name(),
                "threads": r.threads, "batch1_median_ms": r.median_ms,
                "batch1_p99_ms": r.p99_ms, "batch_ms_per_frame": r.batch_ms_per_frame,
                "batch_frames_per_s": r.frames_per_s, "batch": args.batch,
            })
        })
        .collect();
    serde_json::json!({
        "bundle": args.bundle, "a_vertices": bundle.a.vertex_count(),
        "b_vertices": bundle.b.vertex_count(), "engine": described, "rust": rust,
        "python": py.clone().unwrap_or_else(Value::String),
    })
}

/// The results as a table, with the bundle, the engines and the Python side's FLOP counts above
/// it and the speed-ups over PyTorch below.
fn text_report(
    args: &BenchArgs,
    bundle: &faceret::bundle::Bundle,
    described: &[String],
    rows: &[Row],
    py: &PythonSide,
) -> String {
    let mut s = format!(
        "bundle {}: A {} vertices → B {} vertices ({})\n",
        args.bundle.display(),
        bundle.a.vertex_count(),
        bundle.b.vertex_count(),
        bundle.manifest["training"]["config"]
            .as_str()
            .unwrap_or("training config not recorded")
    );
    for d in described {
        s += &format!("engine: {d}\n");
    }
    match py {
        Ok(v) => s += &python_summary(v),
        Err(e) => s += &format!("python comparison: {e}\n"),
    }
    let table = Table {
        python: py.as_ref().ok(),
        batch: args.batch,
    };
    s += &table.header();
    for r in rows {
        s += &table.line(
            &format!("faceret {} (Rust)", r.backend),
            r.threads,
            r.median_ms,
            r.p99_ms,
            r.batch_ms_per_frame,
        );
    }
    if let Ok(v) = py {
        s += &python_rows(v, &table);
        s += &speedups_over_torch(v, rows);
    }
    s += "(GFLOP/s from the batch throughput; % of the measured single-precision matrix-multiply rate at the same thread count)\n";
    s
}

/// The Python side's FLOP count per frame and the machine's measured FLOP rates.
fn python_summary(v: &Value) -> String {
    let mut s = String::new();
    if let Some(f) = v["flops"].as_object() {
        let m = |k: &str| f.get(k).and_then(Value::as_f64).unwrap_or(0.0) / 1e6;
        s += &format!(
            "FLOPs per frame (A→B): {:.2} M in the graph ({:.2} M of them by non-zero \
             matrix entries) + {:.2} M per run (table preparation); {} — counted from \
             onnxruntime's tensor shapes\n",
            m("per_frame"),
            m("per_frame_nonzero"),
            m("per_run"),
            f.get("method").and_then(Value::as_str).unwrap_or("")
        );
    }
    if let Some(m) = v["machine"]["sgemm_gflops"].as_object() {
        let parts: Vec<String> = m
            .iter()
            .map(|(t, g)| format!("{t} thread(s) {:.1} GFLOP/s", g.as_f64().unwrap_or(0.0)))
            .collect();
        s += &format!(
            "machine: {} ({})\n",
            parts.join(", "),
            v["machine"]["method"].as_str().unwrap_or("")
        );
    }
    s
}

/// Table rows for onnxruntime-python and PyTorch eager (or why one was not measured).
fn python_rows(v: &Value, table: &Table) -> String {
    let mut s = String::new();
    for (key, label) in [
        ("onnxruntime", "onnxruntime-python"),
        ("torch", "PyTorch eager"),
    ] {
        match v[key].as_array() {
            Some(list) => {
                for e in list {
                    let g = |k: &str| e[k].as_f64().unwrap_or(f64::NAN);
                    s += &table.line(
                        label,
                        e["threads"].as_u64().unwrap_or(0) as usize,
                        g("batch1_median_ms"),
                        g("batch1_p99_ms"),
                        g("batch_ms_per_frame"),
                    );
                }
            }
            None => {
                s += &format!(
                    "{label:<24} {}\n",
                    v[key].as_str().unwrap_or("not measured")
                )
            }
        }
    }
    s
}

/// Batch-1 speed-up of each Rust row over PyTorch eager at the same thread count.
fn speedups_over_torch(v: &Value, rows: &[Row]) -> String {
    let mut s = String::new();
    let Some(torch) = v["torch"].as_array() else {
        return s;
    };
    for r in rows {
        let Some(t) = torch
            .iter()
            .find(|e| e["threads"].as_u64() == Some(r.threads as u64))
        else {
            continue;
        };
        let tm = t["batch1_median_ms"].as_f64().unwrap_or(f64::NAN);
        s += &format!(
            "batch 1, {} thread(s): faceret {} {:.3} ms vs PyTorch eager {:.3} ms: {:.1}×\n",
            r.threads,
            r.backend,
            r.median_ms,
            tm,
            tm / r.median_ms
        );
    }
    s
}

/// The text table's layout, with the GFLOP/s column from the Python side's FLOP count and
/// machine rates when it has them.
struct Table<'a> {
    python: Option<&'a Value>,
    batch: usize,
}

impl Table<'_> {
    fn header(&self) -> String {
        format!(
            "\n{:<24} {:>7} {:>12} {:>10} {:>16} {:>10} {:>18}\n",
            "engine",
            "threads",
            "b1 median",
            "b1 p99",
            &format!("b{} ms/frame", self.batch),
            "frames/s",
            "GFLOP/s (% peak)"
        )
    }

    fn line(&self, name: &str, t: usize, med: f64, p99: f64, bms: f64) -> String {
        format!(
            "{:<24} {:>7} {:>9.3} ms {:>7.3} ms {:>13.3} ms {:>10.0} {:>18}\n",
            name,
            t,
            med,
            p99,
            bms,
            1e3 / bms,
            self.flop_col(bms, t)
        )
    }

    /// GFLOP/s at `ms` per frame, with the share of the machine's rate at `t` threads.
    fn flop_col(&self, ms: f64, t: usize) -> String {
        let flops = self.python.and_then(|v| v["flops"]["per_frame"].as_f64());
        let peak = self
            .python
            .and_then(|v| v["machine"]["sgemm_gflops"][t.to_string()].as_f64());
        match (flops, peak) {
            (Some(f), Some(p)) => {
                let g = f / (ms * 1e-3) / 1e9;
                format!("{g:.2} ({:.1}%)", 100.0 * g / p)
            }
            (Some(f), None) => format!("{:.2}", f / (ms * 1e-3) / 1e9),
            _ => "-".into(),
        }
    }
}
