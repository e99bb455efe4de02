//! What `faceret live` says as it runs and when it stops: frames in and out, what was dropped
//! and why, the latency from a packet received to B's weights sent (p50, p99, max, in bounded
//! memory: [`ErrorStats`]' log-spaced histogram, 2.3 % resolution), the process's CPU share
//! and its memory (Linux `/proc/self`: elsewhere not shown).

use std::time::{Duration, Instant};

use faceret::output::stats::ErrorStats;

/// What happened to the datagrams.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Counters {
    pub datagrams: u64,
    pub frames: u64,
    pub retargeted: u64,
    pub late: u64,
    /// Frames skipped because newer ones were waiting (behind the stream).
    pub behind: u64,
    pub restarts: u64,
    pub malformed: u64,
    pub no_face: u64,
    pub other_subject: u64,
    /// Frames the engine failed on (a non-finite output).
    pub failed: u64,
}

impl Counters {
    pub fn dropped(&self) -> String {
        format!(
            "dropped {} late or out of order, {} skipped behind newer ones, {} malformed, {} \
             without a face, {} of other subjects, {} failed",
            self.late, self.behind, self.malformed, self.no_face, self.other_subject, self.failed
        )
    }
}

/// Latencies in seconds.
#[derive(Debug, Clone, Default)]
pub struct Latency(ErrorStats);

impl Latency {
    pub fn add(&mut self, d: Duration) {
        self.0.add(0, 0, d.as_secs_f32());
    }

    pub fn count(&self) -> u64 {
        self.0.count()
    }

    /// "p50 0.41 ms, p99 0.80 ms, max 2.31 ms".
    pub fn describe(&self) -> String {
        if self.0.count() == 0 {
            return "no frames".into();
        }
        format!(
            "p50 {:.3} ms, p99 {:.3} ms, max {:.3} ms",
            self.0.quantile(0.5) * 1e3,
            self.0.quantile(0.99) * 1e3,
            f64::from(self.0.worst().0) * 1e3
        )
    }
}

/// CPU seconds this process has used (user + system), from `/proc/self/stat`.
pub fn cpu_seconds() -> Option<f64> {
    let stat = std::fs::read_to_string("/proc/self/stat").ok()?;
    // Fields after the command name (which may hold spaces) in parentheses.
    let rest = &stat[stat.rfind(')')? + 2..];
    let fields: Vec<&str> = rest.split_whitespace().collect();
    let ticks = |i: usize| fields.get(i)?.parse::<f64>().ok();
    // utime and stime are fields 14 and 15 of the line, 12 and 13 after the name; in
    // USER_HZ, 100 on Linux.
    Some((ticks(11)? + ticks(12)?) / 100.0)
}

/// A `/proc/self/status` size in MiB (`VmRSS`, `VmHWM`).
pub fn memory_mib(key: &str) -> Option<f64> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = status.lines().find(|l| l.starts_with(key))?;
    let kib: f64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kib / 1024.0)
}

/// The running report: totals, and the window since the last line.
pub struct Meter {
    started: Instant,
    cpu_at_start: Option<f64>,
    pub total: Latency,
    window: Latency,
    window_start: Instant,
    window_counts: Counters,
    window_cpu: Option<f64>,
}

impl Meter {
    pub fn new() -> Meter {
        let now = Instant::now();
        let cpu = cpu_seconds();
        Meter {
            started: now,
            cpu_at_start: cpu,
            total: Latency::default(),
            window: Latency::default(),
            window_start: now,
            window_counts: Counters::default(),
            window_cpu: cpu,
        }
    }

    pub fn add(&mut self, latency: Duration) {
        self.total.add(latency);
        self.window.add(latency);
    }

    pub fn window_elapsed(&self) -> Duration {
        self.window_start.elapsed()
    }

    /// The line of the window that ends now (`counts` are the totals so far); starts the next.
    pub fn window_line(&mut self, counts: &Counters) -> String {
        let now = Instant::now();
        let secs = now
            .duration_since(self.window_start)
            .as_secs_f64()
            .max(1e-9);
        let w = &self.window_counts;
        let cpu = cpu_seconds();
        let share = match (cpu, self.window_cpu) {
            (Some(b), Some(a)) => format!("; CPU {:.1}%", 100.0 * (b - a) / secs),
            _ => String::new(),
        };
        let rss = memory_mib("VmRSS:").map_or(String::new(), |m| format!("; RSS {m:.1} MiB"));
        let line = format!(
            "live: {:.1} frames/s in, {:.1} out; latency {}; {} late, {} skipped, {} malformed so \
             far{share}{rss}",
            (counts.frames - w.frames) as f64 / secs,
            (counts.retargeted - w.retargeted) as f64 / secs,
            self.window.describe(),
            counts.late,
            counts.behind,
            counts.malformed,
        );
        self.window = Latency::default();
        self.window_start = now;
        self.window_counts = *counts;
        self.window_cpu = cpu;
        line
    }

    /// The closing lines.
    pub fn summary(&self, counts: &Counters, why: &str) -> Vec<String> {
        let secs = self.started.elapsed().as_secs_f64();
        let mut lines = vec![
            format!("live: stopped ({why}) after {secs:.1} s"),
            format!(
                "frames: {} datagrams, {} frames received, {} retargeted; {}; {} restarts of \
                 the stream",
                counts.datagrams,
                counts.frames,
                counts.retargeted,
                counts.dropped(),
                counts.restarts
            ),
            format!(
                "latency (packet received → weights sent, {} frames): {}",
                self.total.count(),
                self.total.describe()
            ),
        ];
        let cpu = match (cpu_seconds(), self.cpu_at_start) {
            (Some(b), Some(a)) => {
                format!("CPU {:.1}% of one core", 100.0 * (b - a) / secs.max(1e-9))
            }
            _ => "CPU not measured".into(),
        };
        let peak = memory_mib("VmHWM:").map_or(String::new(), |m| format!("; peak RSS {m:.1} MiB"));
        lines.push(format!("{cpu}{peak}"));
        lines
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn latency_quantiles_are_upper_bounds_within_resolution() {
        let mut l = Latency::default();
        for us in 1..=1000u64 {
            l.add(Duration::from_micros(us));
        }
        let text = l.describe();
        // p50 500 µs, p99 990 µs, max 1 ms, each within 2.3 %.
        let ms: Vec<f64> = text
            .split(|c: char| !(c.is_ascii_digit() || c == '.'))
            .filter_map(|s| s.parse().ok())
            .collect();
        let (p50, p99, max) = (ms[1], ms[3], ms[4]);
        assert!((0.5..0.52).contains(&p50), "{text}");
        assert!((0.99..1.0001).contains(&p99), "{text}");
        assert!((max - 1.0).abs() < 1e-3, "{text}");
        assert_eq!(Latency::default().describe(), "no frames");
    }

    #[test]
    fn process_figures_are_read_on_linux() {
        if cfg!(target_os = "linux") {
            assert!(cpu_seconds().is_some());
            assert!(memory_mib("VmRSS:").unwrap() > 1.0);
        }
    }
}
