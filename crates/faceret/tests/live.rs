//! The live loop ([`faceret::live::LiveRetargeter`]) against the path `faceret run RIG
//! --curves TAKE.csv --batch 1` takes on the same frames (a [`RigSampler`], the retargeter one
//! frame per call, the rig fit pushing every frame): the same weights and frames, bit for bit,
//! on the demo bundle. Also what `--smooth` costs in delay, on a rig where it can be worked out.

use std::path::{Path, PathBuf};

use faceret::io::livelink_udp::{self, FrameTime, Packet};
use faceret::live::{live_link_curve_names, LiveOptions, LiveRetargeter};
use faceret::names::canonical_name;
use faceret::output::rig::{RigOptions, RigSolver};
use faceret::{
    Animation, AnimationData, Backend, MorphTarget, RetargetOptions, Retargeter, RigSampler,
};

fn demo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../models/demo")
}

fn native() -> RetargetOptions {
    RetargetOptions {
        backend: Backend::Native,
        ..RetargetOptions::default()
    }
}

/// The demo source take's weights as the 52 ARKit curves a phone would send: a curve takes the
/// target of its name, or the mean of its left and right halves (ARKit's one BrowInnerUp for
/// the rig's browInnerUp_L and _R).
fn arkit_take() -> (Vec<String>, Vec<f32>, usize) {
    let scene = faceret::io::load_scene(&demo().join("source_anim.glb"), 30.0).unwrap();
    let anim = scene.animations.into_iter().next().unwrap();
    let frames = anim.frame_count();
    let AnimationData::Weights { names, values } = anim.data else {
        panic!("weights expected")
    };
    let keys: Vec<String> = names.iter().map(|n| canonical_name(n)).collect();
    let curves = live_link_curve_names();
    let mut out = Vec::with_capacity(frames * curves.len());
    for f in 0..frames {
        let row = &values[f * names.len()..(f + 1) * names.len()];
        for c in &curves {
            let key = canonical_name(c);
            let at = |k: &str| keys.iter().position(|x| x == k).map(|i| row[i]);
            let value = at(&key).unwrap_or_else(|| {
                let halves: Vec<f32> = [format!("{key}left"), format!("{key}right")]
                    .iter()
                    .filter_map(|k| at(k))
                    .collect();
                halves.iter().sum::<f32>() / halves.len().max(1) as f32
            });
            out.push(value);
        }
    }
    (curves, out, frames)
}

#[test]
fn live_frames_equal_the_run_path_bit_for_bit() {
    let (curves, values, frames) = arkit_take();
    let frames = frames.min(60);
    let options = LiveOptions { smooth: 0.5 };

    // `run --curves --batch 1`: the sampler poses A, one frame per retargeter call, the rig fit
    // keeps every frame.
    let mut run = Retargeter::load(demo(), native()).unwrap();
    let b = run.target().rest.clone();
    let rig = run.source().rest.clone();
    let anim = Animation {
        name: "take".into(),
        fps: 30.0,
        data: AnimationData::Weights {
            names: curves.clone(),
            values: values[..frames * curves.len()].to_vec(),
        },
    };
    let sampler = RigSampler::new("take.csv", rig, anim).unwrap();
    let rig_options = RigOptions {
        smooth: options.smooth,
    };
    let mut solver = RigSolver::new(&b.positions, &b.morph_targets, rig_options).unwrap();
    let (mut w, mut pose) = (Vec::new(), Vec::new());
    let mut run_frames = Vec::new();
    let mut out = vec![[0.0f32; 3]; run.target_vertex_count()];
    for f in 0..frames {
        sampler.frame_into(f, &mut w, &mut pose);
        run.retarget_batch_into(&pose, 1, &mut out).unwrap();
        solver.push(f, &out).unwrap();
        run_frames.push(out.clone());
    }
    let fit = solver.finish();

    // The live loop, fed the same curves through Live Link Face packets.
    let r = Retargeter::load(demo(), native()).unwrap();
    let mut live = LiveRetargeter::from_bundle(r, options).unwrap();
    assert_eq!(live.target_names(), fit.target_names.as_slice());
    let m = fit.target_names.len();
    let mut bytes = Vec::new();
    for f in 0..frames {
        let mut sent = [0.0f32; livelink_udp::CURVE_COUNT];
        sent[..52].copy_from_slice(&values[f * 52..(f + 1) * 52]);
        let packet = Packet {
            device_id: "test",
            subject: "demo",
            time: FrameTime::at(f as i32, 30.0),
            curves: Some(sent),
        };
        livelink_udp::encode(&packet, &mut bytes).unwrap();
        let got = livelink_udp::decode(&bytes).unwrap().curves.unwrap();
        live.push(&got[..52]).unwrap();
        assert_eq!(live.target_frame(), run_frames[f].as_slice(), "frame {f}");
        let expected = &fit.weights[f * m..(f + 1) * m];
        assert_eq!(live.target_weights(), expected, "frame {f}");
    }
    assert_eq!(live.frames(), frames);
    // The take moves B: the weights are not all zero.
    assert!(fit.weights.iter().any(|&x| x > 0.1));
}

#[test]
fn bad_frames_are_errors_and_the_stream_goes_on() {
    let r = Retargeter::load(demo(), native()).unwrap();
    let mut live = LiveRetargeter::from_bundle(r, LiveOptions::default()).unwrap();
    assert!(live.push(&[0.0; 3]).is_err());
    let mut nan = [0.0f32; 52];
    nan[17] = f32::NAN;
    let e = live.push(&nan).unwrap_err().to_string();
    assert!(e.contains("JawOpen"), "{e}");
    // Out of [0, 1]: clamped, as the CSV reader does.
    let mut over = [0.0f32; 52];
    over[17] = 1.5;
    live.push(&over).unwrap();
    let once = live.target_weights().to_vec();
    over[17] = 1.0;
    live.push(&over).unwrap();
    assert_eq!(live.target_weights(), once.as_slice());
    assert_eq!(live.frames(), 2);
}

/// `--smooth λ` on one target, alone: an exponential average with factor 1 / (1 + λ), whose
/// delay on a ramp is λ frames — the latency `faceret live` states for it.
#[test]
fn smoothing_delays_a_ramp_by_lambda_frames() {
    let rest: Vec<[f32; 3]> = (0..40).map(|i| [i as f32, 0.0, 0.0]).collect();
    let target = MorphTarget {
        name: "jawOpen".into(),
        deltas: (0..40)
            .map(|i| [0.0, -((i % 7) as f32) * 0.1, 0.0])
            .collect(),
    };
    for smooth in [0.5, 1.0, 3.0] {
        let mut s =
            RigSolver::new(&rest, std::slice::from_ref(&target), RigOptions { smooth }).unwrap();
        let ramp = |f: usize| (f as f32 / 400.0).min(1.0);
        let mut lag = 0.0;
        for f in 0..300 {
            let p: Vec<[f32; 3]> = rest
                .iter()
                .zip(&target.deltas)
                .map(|(r, d)| [r[0], r[1] + ramp(f) * d[1], r[2]])
                .collect();
            s.solve(f, &p).unwrap();
            // Frames behind the ramp: (input − output) / slope.
            lag = (f64::from(ramp(f)) - s.last_weights()[0]) * 400.0;
        }
        assert!((lag - smooth).abs() < 0.01, "λ {smooth}: lag {lag} frames");
    }
}
