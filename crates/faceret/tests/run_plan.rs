//! The run plan of `faceret::workflow` on its own, as any front end uses it: options in, a
//! plan built on the engine fixture bundle, its execution writing the output and reporting,
//! what it says going to the caller's events — and the refusals before anything is run.

use std::path::{Path, PathBuf};

use faceret::workflow::events::RunEvents;
use faceret::workflow::options::{Form, RunOptions};
use faceret::workflow::plan::RunPlan;
use faceret::{Backend, Error};

fn engine_tiny() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../tests/fixtures/engine_tiny")
}

/// A Live Link Face take of 6 frames driving the fixture rig's jaw.
fn take(dir: &Path) -> PathBuf {
    let mut text = String::from("Timecode,BlendShapeCount,JawOpen\n");
    for f in 0..6 {
        text += &format!("00:00:00:{:02}.000,1,{}\n", 2 * f, f as f32 / 5.0);
    }
    let path = dir.join("take.csv");
    std::fs::write(&path, text).unwrap();
    path
}

/// What the run said, and the passes it reported.
#[derive(Default)]
struct Recorded {
    said: String,
    passes: Vec<(String, usize)>,
    done: usize,
}

impl RunEvents for Recorded {
    fn say(&mut self, text: &str) -> faceret::Result<()> {
        self.said += text;
        Ok(())
    }
    fn pass_started(&mut self, what: &str, frames: usize) {
        self.passes.push((what.to_string(), frames));
    }
    fn pass_progress(&mut self, done: usize) {
        self.done = done;
    }
    fn pass_finished(&mut self) {}
}

fn options(dir: &Path) -> RunOptions {
    let mut o = RunOptions::new(engine_tiny().join("a_rest.glb"));
    o.curves = Some(take(dir));
    o.backend = Backend::Native;
    o.threads = Some(1);
    o
}

#[test]
fn a_plan_built_from_options_runs_and_reports() {
    let dir = tempfile::tempdir().unwrap();
    let mut o = options(dir.path());
    let out = dir.path().join("out.glb");
    o.output = Some(out.clone());
    o.form = Some(Form::Exact);
    let mut events = Recorded::default();
    let plan = RunPlan::open(o, &engine_tiny(), &mut events).unwrap();
    assert_eq!(plan.outputs().form, Form::Exact);
    assert_eq!(plan.source().count, 6);
    assert!(
        events.said.contains("curves: 1 of 1"),
        "the binding is said: {}",
        events.said
    );
    let report = plan.execute(&mut events).unwrap();
    assert!(out.is_file());
    assert_eq!((report.frames, report.passes), (6, 1));
    assert!(
        report.lines[0].starts_with("retargeted 6 frames"),
        "{report:?}"
    );
    assert!(report.lines.iter().any(|l| l.starts_with("wrote ")));
    assert_eq!(events.passes, vec![("retargeting".to_string(), 6)]);
    assert_eq!(events.done, 6);
}

#[test]
fn a_plan_refuses_before_running() {
    let dir = tempfile::tempdir().unwrap();
    let mut quiet = faceret::workflow::events::Quiet;
    // An output over the input it reads.
    let mut o = options(dir.path());
    o.output = o.curves.clone();
    let e = RunPlan::open(o, &engine_tiny(), &mut quiet).err().unwrap();
    assert!(e.to_string().contains("this run reads"), "{e}");
    // Numbers out of range, before the bundle is read.
    for (set, said) in [
        (
            RunOptions {
                batch: Some(0),
                ..options(dir.path())
            },
            "--batch 0",
        ),
        (
            RunOptions {
                components: 0,
                ..options(dir.path())
            },
            "--components",
        ),
        (
            RunOptions {
                smooth: f64::NAN,
                ..options(dir.path())
            },
            "--smooth",
        ),
    ] {
        let e = RunPlan::open(set, Path::new("no/such/bundle"), &mut quiet)
            .err()
            .unwrap();
        assert!(matches!(e, Error::Request { .. }), "{e:?}");
        assert!(e.to_string().starts_with(said), "{e}");
    }
    let o = RunOptions {
        fps: Some(-1.0),
        ..options(dir.path())
    };
    let e = RunPlan::open(o, &engine_tiny(), &mut quiet).err().unwrap();
    assert_eq!(e.to_string(), "--fps must be a positive number, not -1");
    // A take without an animation.
    let o = RunOptions {
        backend: Backend::Native,
        ..RunOptions::new(engine_tiny().join("a_rest.glb"))
    };
    let e = RunPlan::open(o, &engine_tiny(), &mut quiet).err().unwrap();
    assert!(e.to_string().contains("holds no animation"), "{e}");
}
