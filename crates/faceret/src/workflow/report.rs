//! The lines a run prints about its fit: the rig fit's residual and the compact form's error
//! in mm, numbers to four significant digits, file sizes.

use std::path::Path;

use super::passes::Results;
use super::target::TargetRig;
use crate::output::stats::ErrorStats;
use crate::output::units::Units;

/// The rig fit's and the compact form's errors, in mm.
pub fn fit_lines(smooth: f64, rig: &TargetRig, results: &Results, units: &Units) -> Vec<String> {
    let mut lines = Vec::new();
    if let Some(fit) = &results.fit {
        lines.push(format!(
            "rig fit to {}, weights in [0, 1]{}; residual {}",
            rig.describe(),
            if smooth > 0.0 {
                format!(", smoothing {smooth}")
            } else {
                String::new()
            },
            in_mm(&fit.residual, units)
        ));
    }
    if let Some(c) = &results.compacted {
        lines.push(format!(
            "compact: {} principal-component morph targets + the always-on offset, weights in \
             [0, 1]; error {}",
            c.components(),
            in_mm(&c.error, units)
        ));
        lines.push(format!(
            "compact normals: linear normal offsets vs the true normals: p50 {:.2}°, p99 {:.2}°, \
             max {:.1}°",
            c.normal_error.quantile(0.5),
            c.normal_error.quantile(0.99),
            c.normal_error.worst()
        ));
    }
    lines
}

/// "mean 0.1203 mm, p95 0.3012 mm, p99 0.4100 mm, max 0.9312 mm (frame 41, vertex 812); B's
/// unit: cm (...)".
fn in_mm(stats: &ErrorStats, units: &Units) -> String {
    let mm = units.mm();
    let (worst, f, v) = stats.worst();
    format!(
        "mean {} mm, p95 {} mm, p99 {} mm, max {} mm (frame {f}, vertex {v}); B's unit: {}",
        significant(stats.mean() * mm),
        significant(stats.quantile(0.95) * mm),
        significant(stats.quantile(0.99) * mm),
        significant(f64::from(worst) * mm),
        units.describe()
    )
}

/// Four significant digits, in plain decimals (0.07590, 4.290, 0.00001235).
fn significant(x: f64) -> String {
    if x == 0.0 || !x.is_finite() {
        return format!("{x}");
    }
    let digits = (3 - x.abs().log10().floor() as i32).clamp(0, 12) as usize;
    format!("{x:.digits$}")
}

pub fn file_size(path: &Path) -> String {
    match std::fs::metadata(path) {
        Ok(m) if m.len() >= 1 << 20 => format!("{:.1} MB", m.len() as f64 / 1e6),
        Ok(m) => format!("{:.1} kB", m.len() as f64 / 1e3),
        Err(_) => "size unknown".into(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn numbers_keep_four_significant_digits() {
        assert_eq!(significant(0.0759), "0.07590");
        assert_eq!(significant(4.2903), "4.290");
        assert_eq!(significant(0.000012346), "0.00001235");
        assert_eq!(significant(1234.5), "1234");
        assert_eq!(significant(0.0), "0");
    }
}
