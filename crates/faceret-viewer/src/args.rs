//! The command line of the viewer, shared by `faceret-viewer` and `faceret view`.

use std::path::PathBuf;

use clap::{Args, ValueEnum};

/// Which side the landmark editor starts on.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum EditSide {
    Source,
    Target,
}

/// `faceret view ANIM [--model DIR | --target OUT.glb] [--gt GT.glb] ...`
#[derive(Debug, Clone, Args)]
pub struct ViewArgs {
    /// The source animation (glTF/GLB with a morph-target animation, an OBJ, or a folder of
    /// OBJ frames). Optional: files can be opened from the menu or dropped on the window.
    pub source: Option<PathBuf>,
    /// A model bundle (models/NAME): its target character is driven by the engine, its
    /// landmark files are used for both sides. Without it, a bundle in the source's folder
    /// (one with faceret.json) is used.
    #[arg(long, value_name = "DIR")]
    pub model: Option<PathBuf>,
    /// A retargeted output to show on the right (`faceret run ... -o OUT.glb`, exact form).
    #[arg(long, value_name = "FILE")]
    pub target: Option<PathBuf>,
    /// Ground truth of the target animation: shown on the right when there is nothing else,
    /// and the reference of the error heatmap.
    #[arg(long, value_name = "FILE")]
    pub gt: Option<PathBuf>,
    /// Landmark file of the source mesh (default: the bundle's, or a `NAME_landmarks.json`
    /// beside the file whose name starts with NAME).
    #[arg(long, value_name = "FILE")]
    pub source_landmarks: Option<PathBuf>,
    /// Landmark file of the target mesh (default as for the source).
    #[arg(long, value_name = "FILE")]
    pub target_landmarks: Option<PathBuf>,
    /// Do not run the engine even when a bundle is found.
    #[arg(long)]
    pub no_engine: bool,
    /// Millimetres per mesh unit, for the heatmap legend (10: meshes in centimetres).
    #[arg(long, default_value_t = 10.0, value_name = "MM")]
    pub mm_per_unit: f32,
    /// Frame to start on.
    #[arg(long, default_value_t = 0, value_name = "N")]
    pub frame: usize,
    /// Start playing.
    #[arg(long)]
    pub play: bool,
    /// Start with the wireframe on.
    #[arg(long)]
    pub wireframe: bool,
    /// Start with the landmarks shown.
    #[arg(long)]
    pub landmarks: bool,
    /// Start with the landmark regions shown.
    #[arg(long)]
    pub regions: bool,
    /// Start with the error heatmap shown.
    #[arg(long)]
    pub heatmap: bool,
    /// Start in the landmark editor on this side.
    #[arg(long, value_name = "SIDE")]
    pub edit_landmarks: Option<EditSide>,
    /// Initial camera angles in degrees, YAW,PITCH (positive yaw shows the subject's left).
    #[arg(long, default_value = "0,0", value_name = "YAW,PITCH", value_parser = parse_orbit)]
    pub orbit: (f32, f32),
    /// Initial window size in points, WIDTHxHEIGHT.
    #[arg(long, default_value = "1440x860", value_name = "WxH", value_parser = parse_size)]
    pub window_size: (f32, f32),
    /// Take a screenshot of the window at a frame: FRAME:FILE.png (repeatable; the viewer
    /// exits once all are written).
    #[arg(long = "screenshot-at", value_name = "FRAME:PNG", value_parser = parse_shot)]
    pub screenshots: Vec<(usize, PathBuf)>,
    /// Benchmark: draw N frames, advancing the animation one frame per drawn frame, print the
    /// median and worst frame time, and exit.
    #[arg(long, value_name = "N")]
    pub bench_frames: Option<usize>,
    /// With --bench-frames: two procedural meshes of about this many vertices each instead of
    /// the files.
    #[arg(long, value_name = "VERTICES")]
    pub bench_synthetic: Option<usize>,
}

fn parse_size(s: &str) -> Result<(f32, f32), String> {
    let (w, h) = s
        .split_once(['x', 'X'])
        .ok_or_else(|| format!("'{s}' is not WIDTHxHEIGHT"))?;
    let w: f32 = w
        .trim()
        .parse()
        .map_err(|_| format!("bad width in '{s}'"))?;
    let h: f32 = h
        .trim()
        .parse()
        .map_err(|_| format!("bad height in '{s}'"))?;
    if !(200.0..=10000.0).contains(&w) || !(150.0..=10000.0).contains(&h) {
        return Err(format!("window size {w}x{h} is out of range"));
    }
    Ok((w, h))
}

fn parse_orbit(s: &str) -> Result<(f32, f32), String> {
    let (y, p) = s
        .split_once(',')
        .ok_or_else(|| format!("'{s}' is not YAW,PITCH"))?;
    let y: f32 = y.trim().parse().map_err(|_| format!("bad yaw in '{s}'"))?;
    let p: f32 = p
        .trim()
        .parse()
        .map_err(|_| format!("bad pitch in '{s}'"))?;
    if !(y.is_finite() && p.is_finite()) {
        return Err(format!("'{s}' is not finite"));
    }
    Ok((y, p))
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

#[cfg(test)]
mod tests {
    use super::*;
    use clap::Parser;

    #[derive(Parser)]
    struct Cli {
        #[command(flatten)]
        view: ViewArgs,
    }

    #[test]
    fn parses_the_documented_command_lines() {
        let cli = Cli::try_parse_from([
            "v",
            "models/demo/source_test_anim.glb",
            "--gt",
            "models/demo/target_test_gt.glb",
            "--screenshot-at",
            "12:/tmp/a.png",
            "--screenshot-at",
            "40:/tmp/b.png",
            "--window-size",
            "1200x700",
            "--edit-landmarks",
            "target",
        ])
        .unwrap();
        let v = cli.view;
        assert_eq!(
            v.source.unwrap(),
            PathBuf::from("models/demo/source_test_anim.glb")
        );
        assert_eq!(v.screenshots.len(), 2);
        assert_eq!(v.screenshots[1], (40, PathBuf::from("/tmp/b.png")));
        assert_eq!(v.window_size, (1200.0, 700.0));
        assert_eq!(v.edit_landmarks, Some(EditSide::Target));
        assert_eq!(v.mm_per_unit, 10.0);
        let bench =
            Cli::try_parse_from(["v", "--bench-frames", "300", "--bench-synthetic", "9409"])
                .unwrap()
                .view;
        assert_eq!(
            (bench.bench_frames, bench.bench_synthetic),
            (Some(300), Some(9409))
        );
    }

    #[test]
    fn rejects_bad_sizes_and_shots() {
        assert!(Cli::try_parse_from(["v", "--window-size", "big"]).is_err());
        assert!(Cli::try_parse_from(["v", "--window-size", "10x10"]).is_err());
        assert!(Cli::try_parse_from(["v", "--screenshot-at", "x:/a.png"]).is_err());
        assert!(Cli::try_parse_from(["v", "--screenshot-at", "3:"]).is_err());
        assert!(Cli::try_parse_from(["v", "--orbit", "30"]).is_err());
        let v = Cli::try_parse_from(["v", "--orbit", "30,-10"])
            .unwrap()
            .view;
        assert_eq!(v.orbit, (30.0, -10.0));
    }
}
