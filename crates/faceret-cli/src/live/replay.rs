//! `faceret live --replay take.csv --to HOST:PORT [--fps 60] [--loops N]`: a recorded Live
//! Link Face CSV sent as the app sends it — one packet per frame on a fixed schedule (each
//! send at its own time from the start, so a late one does not delay the rest), frame times
//! counting on across loops — so `live` can be tried without a phone. `--replay-as facecap`
//! sends Face Cap's OSC bundles instead.

use std::path::Path;
use std::time::{Duration, Instant};

use anyhow::{bail, Context, Result};
use faceret::io::livelink_udp::{self, FrameTime, Packet, BLENDSHAPE_COUNT, CURVE_COUNT};
use faceret::names::canonical_name;
use faceret::output::curves::ARKIT_BLENDSHAPES;
use faceret::AnimationData;

use super::osc::facecap_bundle;
use super::send::{address, sending_socket, DEVICE_ID};

/// The wire format of a replay.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum ReplayFormat {
    /// Live Link Face packets, as the iPhone app sends them.
    Livelink,
    /// Face Cap's OSC bundles (/W index value, /HR, /ELR, /ERR).
    Facecap,
}

/// What to replay, and how.
pub struct Replay<'a> {
    pub take: &'a Path,
    pub to: &'a str,
    pub fps: Option<f64>,
    /// 0: until stopped.
    pub loops: u32,
    pub format: ReplayFormat,
    pub subject: &'a str,
}

/// The take's frames as packet values (52 ARKit curves by name; rotations 0) and its rate.
fn frames_of(take: &Path) -> Result<(Vec<[f32; CURVE_COUNT]>, f32, Vec<String>)> {
    let anim = faceret::io::livelink::load_livelink_csv(take)
        .with_context(|| format!("cannot read the take {}", take.display()))?;
    let AnimationData::Weights { names, values } = &anim.data else {
        bail!("{}: not a curves take", take.display());
    };
    let slots: Vec<Option<usize>> = names
        .iter()
        .map(|n| {
            let key = canonical_name(n);
            ARKIT_BLENDSHAPES
                .iter()
                .position(|a| canonical_name(a) == key)
        })
        .collect();
    let unsent: Vec<String> = names
        .iter()
        .zip(&slots)
        .filter(|(_, s)| s.is_none())
        .map(|(n, _)| n.clone())
        .collect();
    if slots.iter().all(Option::is_none) {
        bail!(
            "{}: none of its {} curves is one of the 52 ARKit blendshapes a Live Link Face \
             packet carries",
            take.display(),
            names.len()
        );
    }
    let frames = values
        .chunks_exact(names.len().max(1))
        .map(|row| {
            let mut curves = [0.0f32; CURVE_COUNT];
            for (v, slot) in row.iter().zip(&slots) {
                if let Some(a) = slot {
                    curves[*a] = *v;
                }
            }
            curves
        })
        .collect();
    Ok((frames, anim.fps, unsent))
}

/// Sends the take; returns the closing lines. Stops early when `stop` is set.
pub fn replay(r: &Replay, stop: &std::sync::atomic::AtomicBool) -> Result<Vec<String>> {
    let (frames, take_fps, unsent) = frames_of(r.take)?;
    let fps = r.fps.unwrap_or(f64::from(take_fps));
    if !(fps.is_finite() && fps > 0.0 && fps <= 10_000.0) {
        bail!("--fps must be a number of frames a second in (0, 10000], not {fps}");
    }
    let to = address(r.to, "--to")?;
    let socket = sending_socket(&to)?;
    let mut head = vec![format!(
        "replay: {} ({} frames) to {to} at {fps} fps as {}, {}",
        r.take.display(),
        frames.len(),
        match r.format {
            ReplayFormat::Livelink => "Live Link Face packets",
            ReplayFormat::Facecap => "Face Cap OSC bundles",
        },
        match r.loops {
            0 => "looping until stopped".to_string(),
            1 => "once".to_string(),
            n => format!("{n} times"),
        }
    )];
    if !unsent.is_empty() {
        head.push(format!(
            "  not sent (not ARKit blendshapes): {}",
            unsent.join(", ")
        ));
    }
    crate::emit(&(head.join("\n") + "\n"))?;
    let period = Duration::from_secs_f64(1.0 / fps);
    let start = Instant::now();
    let mut bytes = Vec::with_capacity(livelink_udp::MAX_PACKET_BYTES);
    let (mut sent, mut failed, mut worst_behind) = (0u64, 0u64, Duration::ZERO);
    let total = if r.loops == 0 {
        u64::MAX
    } else {
        frames.len() as u64 * u64::from(r.loops)
    };
    let mut k = 0u64;
    while k < total && !stop.load(std::sync::atomic::Ordering::Relaxed) {
        let due = start + period.mul_f64(k as f64);
        let now = Instant::now();
        if due > now {
            std::thread::sleep(due - now);
        } else {
            worst_behind = worst_behind.max(now - due);
        }
        let curves = &frames[(k % frames.len() as u64) as usize];
        let frame = i32::try_from(k).unwrap_or(i32::MAX);
        encode(r, curves, frame, fps, &mut bytes)?;
        match socket.send_to(&bytes, to) {
            Ok(_) => sent += 1,
            Err(_) => failed += 1,
        }
        k += 1;
    }
    let secs = start.elapsed().as_secs_f64();
    Ok(vec![format!(
        "replay: sent {sent} packets in {secs:.2} s ({:.1} a second){}; the latest send was \
         {:.2} ms behind its time",
        sent as f64 / secs.max(1e-9),
        if failed > 0 {
            format!(", {failed} sends failed")
        } else {
            String::new()
        },
        worst_behind.as_secs_f64() * 1e3
    )])
}

fn encode(
    r: &Replay,
    curves: &[f32; CURVE_COUNT],
    frame: i32,
    fps: f64,
    bytes: &mut Vec<u8>,
) -> Result<()> {
    let time = FrameTime::at(frame, fps);
    match r.format {
        ReplayFormat::Livelink => {
            let packet = Packet {
                device_id: DEVICE_ID,
                subject: r.subject,
                time,
                curves: Some(*curves),
            };
            livelink_udp::encode(&packet, bytes).context("cannot encode a packet")
        }
        ReplayFormat::Facecap => {
            let seconds = time.seconds().unwrap_or(0.0);
            bytes.clear();
            rosc::encoder::encode_into(&facecap_bundle(curves, seconds), bytes)
                .map(|_| ())
                .map_err(|e| anyhow::anyhow!("cannot encode a Face Cap bundle: {e}"))
        }
    }
}

/// The ARKit blendshapes are the first [`BLENDSHAPE_COUNT`] values of a packet.
const _: () = assert!(ARKIT_BLENDSHAPES.len() == BLENDSHAPE_COUNT);

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn takes_become_arkit_slots_and_other_curves_are_named() {
        let dir = tempfile::tempdir().unwrap();
        let csv = dir.path().join("take.csv");
        std::fs::write(
            &csv,
            "Timecode,BlendShapeCount,JawOpen,eyeBlink_L,myShape,HeadYaw\n\
             00:00:00:00.000,4,0.5,0.25,1,0\n00:00:00:02.000,4,0.75,0,0,0\n",
        )
        .unwrap();
        let (frames, fps, unsent) = frames_of(&csv).unwrap();
        assert_eq!((frames.len(), fps), (2, 30.0));
        assert_eq!(
            (frames[0][17], frames[0][0], frames[1][17]),
            (0.5, 0.25, 0.75)
        );
        assert_eq!(unsent, vec!["myShape".to_string()]);
        std::fs::write(
            &csv,
            "Timecode,BlendShapeCount,foo\n00:00:00:00.000,1,0.5\n",
        )
        .unwrap();
        assert!(frames_of(&csv).is_err());
    }
}
