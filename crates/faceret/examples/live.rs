//! A real-time loop of 60 lines: Live Link Face packets in over UDP, each frame retargeted onto
//! the bundle's target and B's rig weights solved (`faceret::live::LiveRetargeter`, which owns
//! the `Retargeter`), the weights printed. `faceret live` runs the same loop with more around
//! it (sending, recording, the viewer, the report).
//!
//! ```sh
//! cargo run --release -p faceret --example live -- [BUNDLE] [ADDR:PORT]   # default models/demo, 0.0.0.0:11111
//! faceret live --replay take.csv --to 127.0.0.1:11111                     # in another terminal
//! ```

use std::net::UdpSocket;
use std::time::Instant;

use faceret::io::livelink_udp::{self, BLENDSHAPE_COUNT};
use faceret::live::{FrameOrder, LiveOptions, LiveRetargeter, Verdict};
use faceret::{RetargetOptions, Retargeter};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let mut args = std::env::args().skip(1);
    let bundle = args.next().unwrap_or_else(|| "models/demo".into());
    let listen = args.next().unwrap_or_else(|| "0.0.0.0:11111".into());

    let retargeter = Retargeter::load(&bundle, RetargetOptions::default())?;
    let mut live = LiveRetargeter::from_bundle(retargeter, LiveOptions::default())?;
    let socket = UdpSocket::bind(&listen)?;
    println!("{bundle}: listening on {}", socket.local_addr()?);

    let mut order = FrameOrder::default();
    let mut buf = [0u8; livelink_udp::MAX_PACKET_BYTES];
    let (mut dropped, mut worst_ms) = (0u64, 0.0f64);
    loop {
        let (n, _) = socket.recv_from(&mut buf)?;
        let received = Instant::now();
        // Malformed packets, packets without a face and late frames are skipped, never fatal.
        let Ok(packet) = livelink_udp::decode(&buf[..n]) else {
            dropped += 1;
            continue;
        };
        let Some(curves) = packet.curves else {
            continue;
        };
        if order.check(&packet.time) == Verdict::Late {
            dropped += 1;
            continue;
        }
        // Curves → A's pose → B's frame → B's rig weights (the retargeter allocates nothing).
        live.push(&curves[..BLENDSHAPE_COUNT])?;
        let ms = received.elapsed().as_secs_f64() * 1e3;
        worst_ms = worst_ms.max(ms);
        if live.frames() % 60 == 1 {
            let shown: Vec<String> = live
                .target_names()
                .iter()
                .zip(live.target_weights())
                .filter(|(_, w)| **w > 0.05)
                .map(|(name, w)| format!("{name} {w:.2}"))
                .collect();
            println!(
                "frame {} ({ms:.2} ms, worst {worst_ms:.2} ms, {dropped} dropped): {}",
                live.frames(),
                shown.join(", ")
            );
        }
    }
}
