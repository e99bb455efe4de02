//! `faceret run`: retarget an animation of the bundle's source character onto its target.
//!
//! Input: the source character with its animation — a glTF/GLB morph-target animation, a
//! folder of OBJ frames, or a rig plus a Live Link Face CSV (`--curves`). Output: the target
//! character (the bundle's `b_rest.glb`) with the retargeted animation, as a GLB — exact (one
//! morph target per frame, STEP keys at the source's frame times) or `--compact` (a few
//! principal-component morph targets and their weights) — and/or an OBJ per frame
//! (`--obj-seq`). Frames stream through the engine in batches: with only `--obj-seq` the memory
//! does not grow with the animation's length.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{bail, Context, Result};
use clap::Args;
use faceret::io::gltf_write::write_glb;
use faceret::names::{bind_curves, CurveBinding};
use faceret::{
    Animation, AnimationData, Backend, Direction, Mesh, MorphTarget, RetargetOptions, Retargeter,
};
use indicatif::{ProgressBar, ProgressStyle};
use nalgebra::{DMatrix, SymmetricEigen};

#[derive(Args)]
pub struct RunArgs {
    /// The source character with its animation: a .glb/.gltf with a morph-target animation, a
    /// folder of .obj frames, or (with --curves) a rig with morph targets (.glb/.gltf/.obj).
    input: PathBuf,
    /// The model bundle (a folder with faceret.json); models/demo when not given.
    #[arg(long)]
    model: Option<PathBuf>,
    /// The output GLB (default: next to the input, NAME_retargeted.glb). Written unless only
    /// --obj-seq is given.
    #[arg(short, long)]
    output: Option<PathBuf>,
    /// Also (or, without -o, only) write the retargeted frames as OBJ files into this folder.
    #[arg(long)]
    obj_seq: Option<PathBuf>,
    /// A Live Link Face CSV whose curves drive the input rig's morph targets.
    #[arg(long)]
    curves: Option<PathBuf>,
    /// Store the animation as a few principal-component morph targets plus weights instead of
    /// one morph target per frame; prints the worst vertex error this introduces.
    #[arg(long)]
    compact: bool,
    /// Principal components kept by --compact.
    #[arg(long, default_value_t = 16, requires = "compact")]
    components: usize,
    /// Inference backend: ort (ONNX Runtime), native (faceret's own executor, the fastest on
    /// CPU) or tract (pure Rust, needs a build with the `tract` feature).
    #[arg(long, default_value = "ort", value_parser = parse_backend)]
    backend: Backend,
    /// Frame rate: how often a glTF animation is sampled, and the rate of an OBJ sequence.
    #[arg(long)]
    fps: Option<f32>,
    /// Which glTF animation to retarget (name or index; default the first).
    #[arg(long)]
    animation: Option<String>,
    /// Retarget from the bundle's character B to A instead.
    #[arg(long)]
    reverse: bool,
    /// Inference threads (default: all cores).
    #[arg(long)]
    threads: Option<usize>,
    /// Frames per inference call (default: 64 for ort and tract, whose per-call overhead
    /// batching amortises; 8 for native, which gains little from batching and whose buffers
    /// grow with the batch).
    #[arg(long)]
    batch: Option<usize>,
}

pub fn parse_backend(s: &str) -> std::result::Result<Backend, String> {
    s.parse::<Backend>().map_err(|e| e.to_string())
}

/// The bundle folder: `--model`, else `models/demo` of the current folder or of this checkout.
pub fn resolve_model(model: Option<&Path>) -> Result<PathBuf> {
    if let Some(m) = model {
        return Ok(m.to_path_buf());
    }
    let here = PathBuf::from("models/demo");
    if here.join("faceret.json").is_file() {
        return Ok(here);
    }
    let checkout = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../models/demo");
    if checkout.join("faceret.json").is_file() {
        return Ok(checkout);
    }
    bail!(
        "no --model given and no demo bundle found (looked for models/demo/faceret.json here and \
         in {}); train one with `faceret-train fit ... --out models/NAME` or pass --model",
        checkout.display()
    )
}

/// Where the source frames come from.
enum Frames {
    /// A rig driven by weight curves (glTF morph animation, Live Link Face CSV).
    Weights {
        rig: Mesh,
        binding: CurveBinding,
        curves: usize,
        values: Vec<f32>,
    },
    /// Explicit positions (OBJ sequence, glTF written by `faceret run`'s exact form read back
    /// goes through Weights).
    Shapes {
        vertex_count: usize,
        positions: Vec<[f32; 3]>,
    },
}

struct Source {
    name: String,
    fps: f32,
    frames: Frames,
    count: usize,
    vertex_count: usize,
    note: Option<String>,
}

impl Source {
    fn frame_into(&self, f: usize, weights: &mut Vec<f32>, out: &mut Vec<[f32; 3]>) {
        match &self.frames {
            Frames::Weights {
                rig,
                binding,
                curves,
                values,
            } => {
                weights.clear();
                weights.resize(binding.target_count, 0.0);
                let row = &values[f * curves..(f + 1) * curves];
                for &(c, t) in &binding.pairs {
                    weights[t] = row[c];
                }
                rig.blend_into(weights, out);
            }
            Frames::Shapes {
                vertex_count,
                positions,
            } => {
                out.clear();
                out.extend_from_slice(&positions[f * vertex_count..(f + 1) * vertex_count]);
            }
        }
    }
}

fn load_source(args: &RunArgs, check: &dyn Fn(usize) -> Result<()>) -> Result<Source> {
    let input = &args.input;
    let fps = args.fps.unwrap_or(faceret::io::DEFAULT_FPS);
    if !(fps.is_finite() && fps > 0.0) {
        bail!("--fps must be a positive number, not {fps}");
    }
    if let Some(csv) = &args.curves {
        let rig = faceret::io::load_mesh(input)
            .with_context(|| format!("cannot read the rig {}", input.display()))?;
        check(rig.vertex_count())?;
        let anim = faceret::io::livelink::load_livelink_csv(csv)
            .with_context(|| format!("cannot read the curves {}", csv.display()))?;
        return weights_source(input, rig, anim, None);
    }
    if input.is_dir() {
        let scene = faceret::io::objseq::load_obj_sequence_fps(input, fps)
            .with_context(|| format!("cannot read the OBJ sequence {}", input.display()))?;
        let mesh = scene
            .mesh
            .with_context(|| format!("{}: no frames", input.display()))?;
        let anim = scene
            .animations
            .into_iter()
            .next()
            .with_context(|| format!("{}: no frames", input.display()))?;
        let AnimationData::Shapes {
            vertex_count,
            positions,
        } = anim.data
        else {
            bail!("{}: not an OBJ sequence", input.display());
        };
        check(mesh.vertex_count())?;
        let count = positions.len() / vertex_count.max(1);
        return Ok(Source {
            name: anim.name,
            fps: anim.fps,
            frames: Frames::Shapes {
                vertex_count,
                positions,
            },
            count,
            vertex_count,
            note: None,
        });
    }
    let scene = faceret::io::load_scene(input, fps)
        .with_context(|| format!("cannot read {}", input.display()))?;
    let mesh = scene.mesh.with_context(|| {
        format!(
            "{}: holds no mesh (a Live Link Face CSV goes with --curves and a rig)",
            input.display()
        )
    })?;
    check(mesh.vertex_count())?;
    let total = scene.animations.len();
    let chosen = match &args.animation {
        Some(sel) => {
            let by_name = scene.animations.iter().position(|a| &a.name == sel);
            let by_index = sel.parse::<usize>().ok().filter(|&i| i < total);
            by_name.or(by_index).with_context(|| {
                let names: Vec<String> = scene
                    .animations
                    .iter()
                    .enumerate()
                    .map(|(i, a)| format!("{i} '{}'", a.name))
                    .collect();
                format!(
                    "{}: no animation '{sel}' (it has: {})",
                    input.display(),
                    if names.is_empty() {
                        "none".to_string()
                    } else {
                        names.join(", ")
                    }
                )
            })?
        }
        None => 0,
    };
    let Some(anim) = scene.animations.into_iter().nth(chosen) else {
        bail!(
            "{}: holds no animation to retarget (a rig with morph targets needs --curves, an \
             animation in the file, or use a folder of OBJ frames)",
            input.display()
        );
    };
    let note = (total > 1 && args.animation.is_none())
        .then(|| format!("{total} animations in the file: retargeting the first (--animation)"));
    weights_source(input, mesh, anim, note)
}

fn weights_source(
    input: &Path,
    rig: Mesh,
    anim: Animation,
    note: Option<String>,
) -> Result<Source> {
    let count = anim.frame_count();
    let vertex_count = rig.vertex_count();
    if count == 0 {
        bail!(
            "{}: the animation '{}' has no frames",
            input.display(),
            anim.name
        );
    }
    let frames = match anim.data {
        AnimationData::Weights { names, values } => {
            let binding = bind_curves(&names, &rig).with_context(|| {
                format!(
                    "{}: the animation's curves drive none of the rig's morph targets",
                    input.display()
                )
            })?;
            Frames::Weights {
                rig,
                binding,
                curves: names.len(),
                values,
            }
        }
        AnimationData::Shapes {
            vertex_count: v,
            positions,
        } => {
            if v != vertex_count {
                bail!(
                    "{}: the animation's frames have {v} vertices but the mesh has {vertex_count}",
                    input.display()
                );
            }
            Frames::Shapes {
                vertex_count: v,
                positions,
            }
        }
    };
    Ok(Source {
        name: anim.name,
        fps: anim.fps,
        frames,
        count,
        vertex_count,
        note,
    })
}

/// `dir/STEM_retargeted.glb` next to the input (a folder: beside it).
fn default_output(input: &Path) -> PathBuf {
    let stem = input
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_else(|| "animation".into());
    let dir = input.parent().unwrap_or(Path::new("."));
    dir.join(format!("{stem}_retargeted.glb"))
}

/// Same file (or folder), comparing canonical paths where they exist.
fn same_path(a: &Path, b: &Path) -> bool {
    let canon = |p: &Path| -> PathBuf {
        if let Ok(c) = std::fs::canonicalize(p) {
            return c;
        }
        match (p.parent(), p.file_name()) {
            (Some(dir), Some(name)) => std::fs::canonicalize(if dir.as_os_str().is_empty() {
                Path::new(".")
            } else {
                dir
            })
            .map(|d| d.join(name))
            .unwrap_or_else(|_| p.to_path_buf()),
            _ => p.to_path_buf(),
        }
    };
    canon(a) == canon(b)
}

pub fn run(args: &RunArgs) -> Result<()> {
    let started = Instant::now();
    let batch = args.batch.unwrap_or(match args.backend {
        Backend::Native => 8,
        _ => 64,
    });
    if batch == 0 {
        bail!("--batch must be at least 1");
    }
    if args.compact && args.components == 0 {
        bail!("--components must be at least 1");
    }
    let model = resolve_model(args.model.as_deref())?;
    let threads = args.threads.unwrap_or_else(|| {
        std::thread::available_parallelism()
            .map(|n| n.get())
            .unwrap_or(1)
    });
    let options = RetargetOptions {
        backend: args.backend,
        threads,
        direction: if args.reverse {
            Direction::BToA
        } else {
            Direction::AToB
        },
        max_batch: batch,
    };
    let mut engine = Retargeter::load(&model, options)
        .with_context(|| format!("cannot load the model bundle {}", model.display()))?;
    let expected = engine.source_vertex_count();
    let check = |n: usize| -> Result<()> {
        if n == expected {
            return Ok(());
        }
        let c = engine.source();
        bail!(
            "{}: the source character has {n} vertices but the bundle {} expects {expected} (its \
             source character '{}', {}); retarget an animation of that character",
            args.input.display(),
            model.display(),
            c.name,
            c.rest_path.display()
        )
    };
    let source = load_source(args, &check)?;
    if let Some(note) = &source.note {
        eprintln!("note: {note}");
    }
    check(source.vertex_count)?;

    // Outputs: never over an input.
    let write_glb_file = args.output.is_some() || args.obj_seq.is_none();
    let glb_path = args
        .output
        .clone()
        .unwrap_or_else(|| default_output(&args.input));
    let target = engine.target().clone();
    let mut inputs: Vec<&Path> = vec![&args.input, &target.rest_path, &engine.source().rest_path];
    if let Some(c) = &args.curves {
        inputs.push(c);
    }
    if write_glb_file {
        if let Some(p) = inputs.iter().find(|p| same_path(p, &glb_path)) {
            bail!(
                "the output {} is an input ({}); choose another -o",
                glb_path.display(),
                p.display()
            );
        }
    }
    if let Some(dir) = &args.obj_seq {
        if same_path(dir, &args.input) {
            bail!(
                "the OBJ output folder {} is the input; choose another --obj-seq",
                dir.display()
            );
        }
        std::fs::create_dir_all(dir)
            .with_context(|| format!("cannot create the folder {}", dir.display()))?;
    }

    let (vi, vo) = (expected, engine.target_vertex_count());
    let n = source.count;
    let bar = ProgressBar::new(n as u64);
    bar.set_style(
        ProgressStyle::with_template("{msg} [{bar:40}] {pos}/{len} frames ({per_sec}, {eta})")
            .unwrap_or_else(|_| ProgressStyle::default_bar())
            .progress_chars("=> "),
    );
    bar.set_message("retargeting");
    let mut kept: Vec<[f32; 3]> = Vec::new();
    if write_glb_file {
        kept.try_reserve_exact(n * vo).with_context(|| {
            format!("{n} frames of {vo} vertices do not fit in memory (try --obj-seq only)")
        })?;
    }
    let chunk = batch;
    let mut input_buf: Vec<[f32; 3]> = Vec::with_capacity(chunk * vi);
    let mut output_buf = vec![[0.0f32; 3]; chunk * vo];
    let mut frame = Vec::with_capacity(vi);
    let mut weights = Vec::new();
    let mut obj = String::new();
    let mut infer_secs = 0.0f64;
    let mut f = 0;
    while f < n {
        let m = chunk.min(n - f);
        input_buf.clear();
        for i in f..f + m {
            source.frame_into(i, &mut weights, &mut frame);
            input_buf.extend_from_slice(&frame);
        }
        let t = Instant::now();
        engine
            .retarget_batch_into(&input_buf, m, &mut output_buf[..m * vo])
            .with_context(|| format!("retargeting frames {f}..{}", f + m))?;
        infer_secs += t.elapsed().as_secs_f64();
        if let Some(dir) = &args.obj_seq {
            for j in 0..m {
                let path = dir.join(format!("frame_{:05}.obj", f + j));
                obj_text(
                    &mut obj,
                    &target.rest,
                    &output_buf[j * vo..(j + 1) * vo],
                    f + j,
                );
                faceret::io::write_atomic(&path, obj.as_bytes())?;
            }
        }
        if write_glb_file {
            kept.extend_from_slice(&output_buf[..m * vo]);
        }
        f += m;
        bar.set_position(f as u64);
    }
    bar.finish_and_clear();

    let name = if source.name.is_empty() {
        "retargeted".to_string()
    } else {
        format!("{}_retargeted", source.name)
    };
    let mut lines = Vec::new();
    lines.push(format!(
        "retargeted {n} frames at {} fps ({:.2} s) of {} ({vi} vertices) onto '{}' ({vo} vertices) \
         with {}",
        source.fps,
        (n.saturating_sub(1)) as f32 / source.fps,
        args.input.display(),
        target.name,
        model.display()
    ));
    lines.push(format!(
        "inference: {:.3} ms per frame ({})",
        1e3 * infer_secs / n as f64,
        engine.describe()
    ));
    if write_glb_file {
        let rest = Mesh {
            positions: target.rest.positions.clone(),
            triangles: target.rest.triangles.clone(),
            parts: Vec::new(),
            morph_targets: Vec::new(),
        };
        if args.compact {
            let c = compact(&rest, &kept, n, args.components.min(n));
            let animation = Animation {
                name,
                fps: source.fps,
                data: AnimationData::Weights {
                    names: c
                        .mesh
                        .morph_targets
                        .iter()
                        .map(|t| t.name.clone())
                        .collect(),
                    values: c.weights,
                },
            };
            write_glb(&glb_path, &c.mesh, &[animation])
                .with_context(|| format!("cannot write {}", glb_path.display()))?;
            lines.push(format!(
                "compact: {} principal-component morph targets; worst vertex error {:.6} (frame \
                 {}, vertex {}), mean {:.6}, in the target mesh's units",
                c.mesh.morph_targets.len(),
                c.worst.0,
                c.worst.1,
                c.worst.2,
                c.mean_error
            ));
        } else {
            let animation = Animation {
                name,
                fps: source.fps,
                data: AnimationData::Shapes {
                    vertex_count: vo,
                    positions: kept,
                },
            };
            write_glb(&glb_path, &rest, &[animation])
                .with_context(|| format!("cannot write {}", glb_path.display()))?;
        }
        lines.push(format!("wrote {}", glb_path.display()));
    }
    if let Some(dir) = &args.obj_seq {
        lines.push(format!("wrote {n} OBJ frames to {}", dir.display()));
    }
    lines.push(format!("total {:.2} s", started.elapsed().as_secs_f64()));
    crate::emit(&(lines.join("\n") + "\n"))
}

/// One frame as OBJ text: the target's triangles with this frame's positions.
fn obj_text(out: &mut String, mesh: &Mesh, positions: &[[f32; 3]], frame: usize) {
    out.clear();
    let _ = writeln!(out, "# faceret run: retargeted frame {frame}");
    for p in positions {
        let _ = writeln!(out, "v {} {} {}", p[0], p[1], p[2]);
    }
    for t in &mesh.triangles {
        let _ = writeln!(out, "f {} {} {}", t[0] + 1, t[1] + 1, t[2] + 1);
    }
}

/// The compact form of an animation.
struct Compact {
    /// The rest mesh with one morph target per component.
    mesh: Mesh,
    /// `frames × components` weights.
    weights: Vec<f32>,
    /// (distance, frame, vertex) of the worst reconstructed vertex.
    worst: (f32, usize, usize),
    mean_error: f32,
}

/// A rank-`k` approximation of the frames' offsets from the rest shape (randomized SVD with two
/// power iterations, exact when there are few frames): morph targets are the top right singular
/// vectors scaled so each weight curve peaks at ±1; weights are the least-squares projections.
fn compact(rest: &Mesh, frames: &[[f32; 3]], n: usize, k: usize) -> Compact {
    let v = rest.vertex_count();
    let cols = 3 * v;
    let d = DMatrix::<f32>::from_fn(n, cols, |f, c| {
        frames[f * v + c / 3][c % 3] - rest.positions[c / 3][c % 3]
    });
    let sketch = (k + 10).min(n).min(cols);
    let mut rng = 0x9e37_79b9_7f4a_7c15u64;
    let omega = DMatrix::<f32>::from_fn(cols, sketch, |_, _| gaussian(&mut rng));
    let mut q = (&d * omega).qr().q();
    for _ in 0..2 {
        let z = (d.transpose() * &q).qr().q();
        q = (&d * z).qr().q();
    }
    // B = Qᵀ D (sketch × cols); its right singular vectors from B Bᵀ in f64.
    let b = q.transpose() * &d;
    let b64 = b.map(f64::from);
    let gram = &b64 * b64.transpose();
    let eig = SymmetricEigen::new(gram);
    let mut order: Vec<usize> = (0..eig.eigenvalues.len()).collect();
    order.sort_by(|&i, &j| eig.eigenvalues[j].total_cmp(&eig.eigenvalues[i]));
    let mut basis: Vec<Vec<f64>> = Vec::new();
    for &i in order.iter().take(k) {
        let s2 = eig.eigenvalues[i];
        if s2 <= 1e-18 {
            break;
        }
        let u = eig.eigenvectors.column(i);
        let row = u.transpose() * &b64; // 1 × cols, norm sqrt(s2)
        let norm = s2.sqrt();
        basis.push(row.iter().map(|x| x / norm).collect());
    }
    let kk = basis.len().max(1);
    if basis.is_empty() {
        basis.push(vec![0.0; cols]); // no motion at all: one zero target keeps the file valid
    }
    // Weights: D Cᵀ (C has orthonormal rows), then scale each component so |w| peaks at 1.
    let c = DMatrix::<f64>::from_fn(kk, cols, |i, j| basis[i][j]);
    let w = d.map(f64::from) * c.transpose(); // n × kk
    let mut targets = Vec::with_capacity(kk);
    let mut scale = vec![1.0f64; kk];
    for (i, s) in scale.iter_mut().enumerate() {
        let peak = w.column(i).iter().fold(0.0f64, |m, x| m.max(x.abs()));
        if peak > 0.0 {
            *s = peak;
        }
    }
    for (i, s) in scale.iter().enumerate() {
        let deltas = (0..v)
            .map(|j| {
                [
                    (c[(i, 3 * j)] * s) as f32,
                    (c[(i, 3 * j + 1)] * s) as f32,
                    (c[(i, 3 * j + 2)] * s) as f32,
                ]
            })
            .collect();
        targets.push(MorphTarget {
            name: format!("pc{i}"),
            deltas,
        });
    }
    let mut weights = Vec::with_capacity(n * kk);
    for f in 0..n {
        for (i, s) in scale.iter().enumerate() {
            weights.push((w[(f, i)] / s) as f32);
        }
    }
    let mesh = Mesh {
        morph_targets: targets,
        ..rest.clone()
    };
    // The error a viewer shows: rest + Σ w t in f32, against the exact frames.
    let mut worst = (0.0f32, 0usize, 0usize);
    let mut total = 0.0f64;
    let mut shape = Vec::with_capacity(v);
    for f in 0..n {
        mesh.blend_into(&weights[f * kk..(f + 1) * kk], &mut shape);
        for (j, (p, q)) in shape.iter().zip(&frames[f * v..(f + 1) * v]).enumerate() {
            let e = ((p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2) + (p[2] - q[2]).powi(2)).sqrt();
            total += f64::from(e);
            if e > worst.0 {
                worst = (e, f, j);
            }
        }
    }
    Compact {
        mesh,
        weights,
        worst,
        mean_error: (total / (n * v) as f64) as f32,
    }
}

/// A standard normal sample (xorshift64* and Box–Muller), deterministic.
fn gaussian(state: &mut u64) -> f32 {
    let mut next = || {
        *state ^= *state >> 12;
        *state ^= *state << 25;
        *state ^= *state >> 27;
        let x = state.wrapping_mul(0x2545_f491_4f6c_dd1d);
        ((x >> 11) as f64 + 0.5) / (1u64 << 53) as f64
    };
    let (u1, u2) = (next(), next());
    ((-2.0 * u1.ln()).sqrt() * (2.0 * std::f64::consts::PI * u2).cos()) as f32
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn compact_is_exact_for_low_rank_motion() {
        // 3 vertices, 20 frames spanned by two motions: 2 components reproduce it.
        let rest = Mesh {
            positions: vec![[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]],
            triangles: vec![[0, 1, 2]],
            ..Mesh::default()
        };
        let mut frames = Vec::new();
        for f in 0..20 {
            let (a, b) = ((f as f32 * 0.3).sin(), (f as f32 * 0.17).cos());
            for (j, p) in rest.positions.iter().enumerate() {
                let j = j as f32;
                frames.push([p[0] + a * j, p[1] + b, p[2] + a * 0.5 - b * j]);
            }
        }
        let c = compact(&rest, &frames, 20, 2);
        assert_eq!(c.mesh.morph_targets.len(), 2);
        assert!(c.worst.0 < 1e-4, "{:?}", c.worst);
        let peak = c.weights.iter().fold(0.0f32, |m, w| m.max(w.abs()));
        assert!((peak - 1.0).abs() < 1e-5);
        // One component cannot: the error is reported, not hidden.
        let c1 = compact(&rest, &frames, 20, 1);
        assert!(c1.worst.0 > 1e-2, "{:?}", c1.worst);
    }

    #[test]
    fn default_output_sits_next_to_the_input() {
        assert_eq!(
            default_output(Path::new("shots/take1.glb")),
            PathBuf::from("shots/take1_retargeted.glb")
        );
        assert_eq!(
            default_output(Path::new("frames")),
            PathBuf::from("frames_retargeted.glb")
        );
    }
}
