//! Morph-weight animations: each glTF animation's `weights` channels read and checked, then
//! sampled at a fixed rate (`LINEAR`, `STEP`, `CUBICSPLINE` as the spec says) into one
//! [`Animation`].

use std::collections::HashMap;

use gltf::accessor::Dimensions;
use gltf::animation::{Interpolation, Property};

use super::accessors::read_floats;
use super::data::{Bytes, Fallible};
use super::mesh::target_names;
use crate::animation::{Animation, AnimationData};

/// Largest sampled animation, in weights (frames × curves).
const MAX_SAMPLED_VALUES: f64 = (1u64 << 28) as f64;

/// One `weights` channel, read and checked.
struct WeightChannel {
    interpolation: Interpolation,
    times: Vec<f32>,
    /// Per key: `targets` values (LINEAR, STEP) or in-tangents, values, out-tangents
    /// (CUBICSPLINE), each `targets` long.
    values: Vec<f32>,
    /// The animation curve each of the mesh's targets writes to.
    columns: Vec<usize>,
}

pub(super) fn load_animation(
    animation: &gltf::Animation,
    data: &Bytes,
    fps: f32,
) -> Fallible<Option<Animation>> {
    let name = animation
        .name()
        .map(str::to_string)
        .unwrap_or_else(|| format!("animation{}", animation.index()));
    let mut curves: Vec<String> = Vec::new();
    let mut columns_by_name: HashMap<String, usize> = HashMap::new();
    let mut channels = Vec::new();
    for channel in animation.channels() {
        if channel.target().property() != Property::MorphTargetWeights {
            continue;
        }
        let Some(mesh) = channel.target().node().mesh() else {
            continue;
        };
        let names = target_names(&mesh);
        data.budget.charge(names.len(), || {
            format!("animation '{name}' channel {}", channel.index())
        })?;
        let columns = names
            .into_iter()
            .map(|n| curve_column(&mut curves, &mut columns_by_name, n))
            .collect();
        let read = read_channel(&channel, columns, data)
            .map_err(|m| format!("animation '{name}' channel {}: {m}", channel.index()))?;
        channels.push(read);
    }
    if channels.is_empty() || curves.is_empty() {
        return Ok(None);
    }
    let values = sample_channels(&channels, curves.len(), fps, data)
        .map_err(|m| format!("animation '{name}': {m}"))?;
    Ok(Some(Animation {
        name,
        fps,
        data: AnimationData::Weights {
            names: curves,
            values,
        },
    }))
}

fn curve_column(
    curves: &mut Vec<String>,
    columns: &mut HashMap<String, usize>,
    name: String,
) -> usize {
    *columns.entry(name).or_insert_with_key(|name| {
        curves.push(name.clone());
        curves.len() - 1
    })
}

fn read_channel(
    channel: &gltf::animation::Channel,
    columns: Vec<usize>,
    data: &Bytes,
) -> Fallible<WeightChannel> {
    let sampler = channel.sampler();
    let times = read_floats(&sampler.input(), data, Dimensions::Scalar)?;
    if times.iter().any(|t| !t.is_finite()) || times.windows(2).any(|w| w[1] < w[0]) {
        return Err("key times must be finite and increasing".into());
    }
    let values = read_floats(&sampler.output(), data, Dimensions::Scalar)?;
    let interpolation = sampler.interpolation();
    let per_key = match interpolation {
        Interpolation::CubicSpline => 3 * columns.len(),
        _ => columns.len(),
    };
    if values.len() != times.len() * per_key {
        return Err(format!(
            "{} outputs for {} keys of {} morph targets ({interpolation:?})",
            values.len(),
            times.len(),
            columns.len()
        ));
    }
    Ok(WeightChannel {
        interpolation,
        times,
        values,
        columns,
    })
}

/// Frame-major weights of all channels at `frame / fps`, frames `0 ..= floor(duration·fps)`.
/// Where two channels drive the same curve name, the later channel wins.
/// Every sampled value (each channel's columns at each frame) is charged to the budget.
fn sample_channels(
    channels: &[WeightChannel],
    curves: usize,
    fps: f32,
    data: &Bytes,
) -> Fallible<Vec<f32>> {
    let duration = channels
        .iter()
        .filter_map(|c| c.times.last().copied())
        .fold(0.0f32, f32::max);
    let frames_f = (f64::from(duration) * f64::from(fps) + 1e-4).floor() + 1.0;
    if frames_f * curves as f64 > MAX_SAMPLED_VALUES {
        return Err(format!("{duration} s at {fps} fps is too long to sample"));
    }
    let frames = frames_f as usize;
    let sampled: usize = channels.iter().map(|c| c.columns.len()).sum();
    data.budget.charge(
        frames.saturating_mul(curves.saturating_add(sampled)),
        || format!("sampling {frames} frames of {curves} curves"),
    )?;
    let mut values = vec![0.0f32; frames * curves];
    let mut scratch = Vec::new();
    for channel in channels {
        scratch.resize(channel.columns.len(), 0.0);
        for (f, row) in values.chunks_exact_mut(curves).enumerate() {
            let t = (f as f64 / f64::from(fps)) as f32;
            sample(channel, t, &mut scratch);
            for (&column, &v) in channel.columns.iter().zip(&scratch) {
                row[column] = v;
            }
        }
    }
    Ok(values)
}

/// The channel's values at time `t` (held constant before the first and after the last key).
fn sample(channel: &WeightChannel, t: f32, out: &mut [f32]) {
    let k = out.len();
    let times = &channel.times;
    let cubic = channel.interpolation == Interpolation::CubicSpline;
    let value = |key: usize, j: usize| {
        if cubic {
            channel.values[(3 * key + 1) * k + j]
        } else {
            channel.values[key * k + j]
        }
    };
    let last = times.len() - 1;
    let i = times.partition_point(|&x| x <= t);
    if i == 0 || i > last {
        let key = if i == 0 { 0 } else { last };
        for (j, o) in out.iter_mut().enumerate() {
            *o = value(key, j);
        }
        return;
    }
    let (i0, i1) = (i - 1, i);
    let dt = times[i1] - times[i0];
    let s = (t - times[i0]) / dt;
    for (j, o) in out.iter_mut().enumerate() {
        let (p0, p1) = (value(i0, j), value(i1, j));
        *o = match channel.interpolation {
            Interpolation::Step => p0,
            Interpolation::Linear => p0 + s * (p1 - p0),
            Interpolation::CubicSpline => {
                let m0 = dt * channel.values[(3 * i0 + 2) * k + j];
                let m1 = dt * channel.values[(3 * i1) * k + j];
                hermite(p0, m0, p1, m1, s)
            }
        };
    }
}

/// Cubic Hermite spline between `p0` and `p1` with tangents `m0`, `m1` (already scaled by the
/// key interval), at `s` ∈ [0, 1].
fn hermite(p0: f32, m0: f32, p1: f32, m1: f32, s: f32) -> f32 {
    let s2 = s * s;
    let s3 = s2 * s;
    (2.0 * s3 - 3.0 * s2 + 1.0) * p0
        + (s3 - 2.0 * s2 + s) * m0
        + (-2.0 * s3 + 3.0 * s2) * p1
        + (s3 - s2) * m1
}

#[cfg(test)]
mod tests {
    //! Helpers only; whole files are built and loaded in `tests/io_gltf.rs`.
    use super::*;

    #[test]
    fn hermite_meets_its_end_points_and_tangents() {
        assert_eq!(hermite(1.0, 5.0, 3.0, -7.0, 0.0), 1.0);
        assert_eq!(hermite(1.0, 5.0, 3.0, -7.0, 1.0), 3.0);
        // Zero tangents: smoothstep between the values.
        assert_eq!(hermite(0.0, 0.0, 1.0, 0.0, 0.5), 0.5);
        // Tangents of the straight line reproduce it.
        assert!((hermite(0.0, 2.0, 2.0, 2.0, 0.25) - 0.5).abs() < 1e-6);
    }
}
