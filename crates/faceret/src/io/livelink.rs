//! Live Link Face CSV (Apple ARKit face tracking exported by Epic's app) → a weights
//! [`Animation`] with the 52 ARKit blendshape curves.
//!
//! Layout: `Timecode,BlendShapeCount,<blendshapes…>,<HeadYaw…RightEyeRoll>`. The timecode is
//! `HH:MM:SS:FF.fff` on a 60-frame base, where `FF.fff` is the (fractional) frame within the
//! second. Rows whose `BlendShapeCount` is 0 are tracking losses: they are dropped and the
//! remaining rows become consecutive frames (the time gap closes; the frame rate comes from
//! the median row interval, so a few gaps do not change it). Curve names stay ARKit PascalCase;
//! binding them to a rig is [`crate::names`]' job.

use std::path::Path;

use crate::animation::{Animation, AnimationData};
use crate::error::{Error, Result};
use crate::io::DEFAULT_FPS;

/// The most columns a take may have: every column costs memory per row and in the reports
/// (a 100 MB header took 1 GB). `python/faceret_train/core/livelink.py` has the same limit.
pub const MAX_COLUMNS: usize = 10_000;
/// Frames per second of the timecode's frame field.
const TIMECODE_BASE: f64 = 60.0;
/// Column name prefixes of the head and eye rotations, which are not blendshapes.
const ROTATION_PREFIXES: [&str; 5] = ["HeadYaw", "HeadPitch", "HeadRoll", "LeftEye", "RightEye"];

/// Reads a Live Link Face CSV file. Values are clamped to [0, 1] (ARKit overshoots slightly);
/// unparseable values, rows of the wrong width and files without frames are errors naming the
/// file (and line).
pub fn load_livelink_csv(path: &Path) -> Result<Animation> {
    let bytes = crate::files::read_regular(path, crate::files::MAX_FILE_BYTES)?;
    parse_livelink_bytes(&bytes, path)
}

/// Parses the bytes of a Live Link Face CSV file as [`load_livelink_csv`] does (bytes that are
/// not UTF-8 replaced); `path` names the source in errors and the animation.
pub fn parse_livelink_bytes(bytes: &[u8], path: &Path) -> Result<Animation> {
    parse_livelink_csv(&String::from_utf8_lossy(bytes), path)
}

/// Parses Live Link Face CSV text; `path` names the source in errors and the animation.
pub fn parse_livelink_csv(text: &str, path: &Path) -> Result<Animation> {
    let mut lines = text.lines().enumerate();
    let header = lines
        .next()
        .map(|(_, l)| l)
        .ok_or_else(|| Error::format(path, "the file is empty"))?;
    let layout = Layout::from_header(header).map_err(|m| Error::parse(path, 1, m))?;
    let mut values = Vec::new();
    let mut times = Vec::new();
    for (index, line) in lines {
        if line.trim().is_empty() {
            continue;
        }
        if let Some(time) = layout
            .row(line, &mut values)
            .map_err(|m| Error::parse(path, index + 1, m))?
        {
            times.push(time);
        }
    }
    if times.is_empty() {
        return Err(Error::format(
            path,
            "no tracked frames (every BlendShapeCount is 0)",
        ));
    }
    Ok(Animation {
        name: animation_name(path),
        fps: frame_rate(&times),
        data: AnimationData::Weights {
            names: layout.names,
            values,
        },
    })
}

fn animation_name(path: &Path) -> String {
    path.file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_else(|| path.display().to_string())
}

/// Which columns hold what.
struct Layout {
    width: usize,
    timecode: usize,
    count: usize,
    /// Blendshape columns and their names.
    columns: Vec<usize>,
    names: Vec<String>,
}

impl Layout {
    fn from_header(header: &str) -> std::result::Result<Self, String> {
        let width = header.bytes().filter(|&b| b == b',').count() + 1;
        if width > MAX_COLUMNS {
            return Err(format!(
                "the header has {width} columns, more than the {MAX_COLUMNS} faceret reads (a \
                 Live Link Face take has 61)"
            ));
        }
        let fields: Vec<&str> = header
            .trim_start_matches('\u{feff}')
            .split(',')
            .map(str::trim)
            .collect();
        let find = |name: &str| {
            fields
                .iter()
                .position(|f| *f == name)
                .ok_or_else(|| format!("the header has no '{name}' column"))
        };
        let timecode = find("Timecode")?;
        let count = find("BlendShapeCount")?;
        let columns: Vec<usize> = (count + 1..fields.len())
            .filter(|&c| c != timecode && !is_rotation(fields[c]))
            .collect();
        if columns.is_empty() {
            return Err("the header has no blendshape columns after BlendShapeCount".into());
        }
        let names = columns.iter().map(|&c| fields[c].to_string()).collect();
        Ok(Layout {
            width: fields.len(),
            timecode,
            count,
            columns,
            names,
        })
    }

    /// Appends the row's clamped blendshape values and returns its time in seconds, or
    /// `None` for a tracking-loss row.
    fn row(&self, line: &str, values: &mut Vec<f32>) -> std::result::Result<Option<f64>, String> {
        let fields: Vec<&str> = line.split(',').map(str::trim).collect();
        let count = fields
            .get(self.count)
            .ok_or_else(|| format!("the row has {} fields, no BlendShapeCount", fields.len()))?;
        let count: f64 = count
            .parse()
            .map_err(|_| format!("BlendShapeCount '{count}' is not a number"))?;
        if count == 0.0 {
            return Ok(None);
        }
        if fields.len() != self.width {
            return Err(format!(
                "the row has {} fields, the header {}",
                fields.len(),
                self.width
            ));
        }
        let time = parse_timecode(fields[self.timecode])?;
        for (&c, name) in self.columns.iter().zip(&self.names) {
            let v: f32 = fields[c]
                .parse()
                .ok()
                .filter(|v: &f32| v.is_finite())
                .ok_or_else(|| format!("{name} value '{}' is not a finite number", fields[c]))?;
            values.push(v.clamp(0.0, 1.0));
        }
        Ok(Some(time))
    }
}

/// Whether a column is a head or eye rotation (`HeadYaw`, `LeftEyePitch`, ...): not a curve.
pub fn is_rotation(column: &str) -> bool {
    ROTATION_PREFIXES.iter().any(|p| column.starts_with(p))
}

/// `HH:MM:SS:FF.fff` (`;` accepted as a drop-frame separator) → seconds.
fn parse_timecode(text: &str) -> std::result::Result<f64, String> {
    let bad = || format!("timecode '{text}' is not HH:MM:SS:FF.fff");
    let parts: Vec<&str> = text.split([':', ';']).collect();
    let [h, m, s, f] = parts.as_slice() else {
        return Err(bad());
    };
    let whole = |t: &str| t.parse::<u32>().map(f64::from).map_err(|_| bad());
    let frame: f64 = f.parse().map_err(|_| bad())?;
    if !frame.is_finite() || frame < 0.0 {
        return Err(bad());
    }
    Ok((whole(h)? * 60.0 + whole(m)?) * 60.0 + whole(s)? + frame / TIMECODE_BASE)
}

/// `round(1 / median interval)` of the increasing intervals; [`DEFAULT_FPS`] when there are
/// none (a single frame, or timecodes that never advance).
fn frame_rate(times: &[f64]) -> f32 {
    let mut dts: Vec<f64> = times
        .windows(2)
        .map(|w| w[1] - w[0])
        .filter(|&dt| dt > 1e-6)
        .collect();
    if dts.is_empty() {
        return DEFAULT_FPS;
    }
    dts.sort_by(f64::total_cmp);
    let median = dts[dts.len() / 2];
    (1.0 / median).round().clamp(1.0, 1000.0) as f32
}

#[cfg(test)]
mod tests {
    use super::*;

    const HEADER: &str = "Timecode,BlendShapeCount,EyeBlinkLeft,JawOpen,TongueOut,\
                          HeadYaw,HeadPitch,HeadRoll,LeftEyeYaw";

    fn parse(text: &str) -> Result<Animation> {
        parse_livelink_csv(text, Path::new("take.csv"))
    }

    #[test]
    fn keeps_blendshapes_clamps_and_skips_tracking_loss() {
        let text = format!(
            "{HEADER}\n00:00:01:00.000,7,0.5,1.02,-0.01,0.1,0.2,0.3,0.4\n\
             00:00:01:02.000,0\n00:00:01:04.000,7,0.25,0.5,0,0,0,0,0\n\n"
        );
        let a = parse(&text).unwrap();
        let AnimationData::Weights { names, values } = &a.data else {
            panic!("weights expected");
        };
        assert_eq!(names, &["EyeBlinkLeft", "JawOpen", "TongueOut"]);
        assert_eq!(values, &[0.5, 1.0, 0.0, 0.25, 0.5, 0.0]);
        assert_eq!(a.frame_count(), 2);
        assert_eq!(a.name, "take");
    }

    #[test]
    fn frame_rate_comes_from_the_median_interval() {
        let rows = |step: f64| {
            (0..20)
                .map(|i| {
                    let frame = 10.0 + step * f64::from(i) + if i >= 7 { 8.0 } else { 0.0 };
                    let (s, f) = ((frame / 60.0).floor(), frame % 60.0);
                    format!("12:00:{s:02}:{f:06.3},7,0,0,0,0,0,0,0\n")
                })
                .collect::<String>()
        };
        assert_eq!(
            parse(&format!("{HEADER}\n{}", rows(2.0))).unwrap().fps,
            30.0
        );
        assert_eq!(
            parse(&format!("{HEADER}\n{}", rows(1.0))).unwrap().fps,
            60.0
        );
        let single = parse(&format!("{HEADER}\n00:00:00:00.000,7,0,0,0,0,0,0,0\n")).unwrap();
        assert_eq!(single.fps, DEFAULT_FPS);
    }

    #[test]
    fn timecodes_parse_on_a_60_frame_base() {
        let t = parse_timecode("01:02:03:30.5").unwrap();
        assert!((t - (3723.0 + 30.5 / 60.0)).abs() < 1e-9);
        assert!(parse_timecode("01:02:03").is_err());
        assert!(parse_timecode("01:xx:03:01.0").is_err());
    }

    #[test]
    fn errors_name_the_file_and_line() {
        let m = parse(&format!("{HEADER}\n00:00:00:00.000,7,0,0.x,0,0,0,0,0\n"))
            .unwrap_err()
            .to_string();
        assert!(m.starts_with("take.csv:2:") && m.contains("JawOpen"), "{m}");
        let m = parse(&format!(
            "{HEADER}\n00:00:00:00.000,7,0,0,0,0,0,0,0\n00:00:00:01.000,7,0\n"
        ))
        .unwrap_err()
        .to_string();
        assert!(
            m.starts_with("take.csv:3:") && m.contains("3 fields"),
            "{m}"
        );
        let m = parse(&format!("{HEADER}\nnoon,7,0,0,0,0,0,0,0\n"))
            .unwrap_err()
            .to_string();
        assert!(
            m.starts_with("take.csv:2:") && m.contains("timecode"),
            "{m}"
        );
        let m = parse("Time,Count,A\n").unwrap_err().to_string();
        assert!(m.starts_with("take.csv:1:"), "{m}");
    }

    #[test]
    fn files_without_frames_are_errors() {
        for text in [
            "",
            &format!("{HEADER}\n"),
            &format!("{HEADER}\n00:00:00:00.0,0\n"),
        ] {
            let m = parse(text).unwrap_err().to_string();
            assert!(m.contains("take.csv"), "{m}");
        }
    }
}
