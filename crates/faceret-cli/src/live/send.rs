//! `--send HOST:PORT`: B's rig weights on, once per frame, as Live Link Face packets
//! (`--send-as livelink`: Unreal's Live Link, and any Live Link Face reader) or as VMC-protocol
//! OSC bundles under B's own target names (`--send-as vmc`: VTuber apps).
//!
//! A Live Link Face packet has the 52 ARKit slots only: a target of B whose name means an
//! ARKit blendshape fills its slot (the rule of `--curves-out`); an ARKit shape that B has as
//! a left and a right half (`browInnerUp_L`, `browInnerUp_R` for `BrowInnerUp`) gets their mean,
//! which is what a reader binding the one curve to both halves, as faceret does, plays back;
//! targets with no ARKit meaning are not in the packet (VMC carries every one). The head and
//! eye rotations and the frame time of the frame that came in are passed on.

use std::net::{SocketAddr, ToSocketAddrs, UdpSocket};

use anyhow::{Context, Result};
use faceret::io::livelink_udp::{self, FrameTime, Packet, BLENDSHAPE_COUNT, CURVE_COUNT};
use faceret::names::canonical_name;
use faceret::output::curves::{arkit_name, ARKIT_BLENDSHAPES};

use super::input::Frame;
use super::osc::VmcFrame;

/// The device id of faceret's Live Link Face packets (a UUID's 36 characters: readers that
/// skip it by its length expect them).
pub const DEVICE_ID: &str = "faceret0-0000-4000-8000-000000000001";

/// The wire format of `--send`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum SendFormat {
    /// Live Link Face packets (ARKit slots, filled by B's targets' names).
    Livelink,
    /// VMC-protocol OSC: /VMC/Ext/Blend/Val NAME VALUE per target, then /VMC/Ext/Blend/Apply.
    Vmc,
}

/// Which of B's weights fill an ARKit slot.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Slot {
    Empty,
    One(usize),
    Mean(usize, usize),
}

enum Wire {
    LiveLink { subject: String, slots: Vec<Slot> },
    Vmc(VmcFrame),
}

pub struct Sender {
    socket: UdpSocket,
    pub to: SocketAddr,
    wire: Wire,
    bytes: Vec<u8>,
    frame: i32,
    pub sent: u64,
    pub errors: u64,
    pub last_error: Option<String>,
}

/// `HOST:PORT` as a socket address.
pub fn address(text: &str, option: &str) -> Result<SocketAddr> {
    text.to_socket_addrs()
        .with_context(|| format!("{option} {text}: not HOST:PORT"))?
        .next()
        .with_context(|| format!("{option} {text}: the host has no address"))
}

/// A socket to send from, of the address's family.
pub fn sending_socket(to: &SocketAddr) -> Result<UdpSocket> {
    let local = if to.is_ipv4() { "0.0.0.0:0" } else { "[::]:0" };
    UdpSocket::bind(local).context("cannot open a UDP socket to send from")
}

impl Sender {
    /// A sender of B's targets `names` (subject: B's name); also lines saying what goes where.
    pub fn new(
        to: &str,
        format: SendFormat,
        names: &[String],
        subject: &str,
    ) -> Result<(Sender, Vec<String>)> {
        let to = address(to, "--send")?;
        let socket = sending_socket(&to)?;
        let (wire, notes) = match format {
            SendFormat::Vmc => (
                Wire::Vmc(VmcFrame::new(names)),
                vec![format!(
                    "send: VMC to {to}, {} targets under B's own names",
                    names.len()
                )],
            ),
            SendFormat::Livelink => {
                let (slots, notes) = arkit_slots(names);
                let mut lines = vec![format!(
                    "send: Live Link Face packets to {to} as subject '{subject}'"
                )];
                lines.extend(notes);
                let subject = subject.to_string();
                (Wire::LiveLink { subject, slots }, lines)
            }
        };
        let sender = Sender {
            socket,
            to,
            wire,
            bytes: Vec::with_capacity(livelink_udp::MAX_PACKET_BYTES),
            frame: 0,
            sent: 0,
            errors: 0,
            last_error: None,
        };
        Ok((sender, notes))
    }

    /// Sends one frame of B's `weights`; a failure is counted (a receiver not listening yet
    /// is no reason to stop).
    pub fn send(&mut self, weights: &[f32], frame: &Frame) {
        let encoded = match &mut self.wire {
            Wire::LiveLink { subject, slots } => {
                let mut curves = [0.0f32; CURVE_COUNT];
                for (c, slot) in curves.iter_mut().zip(slots.iter()) {
                    *c = match *slot {
                        Slot::Empty => 0.0,
                        Slot::One(t) => weights[t],
                        Slot::Mean(l, r) => 0.5 * (weights[l] + weights[r]),
                    };
                }
                curves[BLENDSHAPE_COUNT..].copy_from_slice(&frame.curves[BLENDSHAPE_COUNT..]);
                let packet = Packet {
                    device_id: DEVICE_ID,
                    subject,
                    time: frame.time.unwrap_or(FrameTime::at(self.frame, 60.0)),
                    curves: Some(curves),
                };
                livelink_udp::encode(&packet, &mut self.bytes).map_err(|e| e.to_string())
            }
            Wire::Vmc(vmc) => {
                let seconds = frame.seconds.unwrap_or(f64::from(self.frame) / 60.0);
                vmc.encode(seconds as f32, weights, &mut self.bytes)
            }
        };
        self.frame = self.frame.wrapping_add(1);
        let result = encoded.and_then(|()| {
            self.socket
                .send_to(&self.bytes, self.to)
                .map_err(|e| e.to_string())
        });
        match result {
            Ok(_) => self.sent += 1,
            Err(e) => {
                self.errors += 1;
                self.last_error = Some(e);
            }
        }
    }
}

/// The ARKit slot sources of B's targets `names`, and lines saying which went where.
fn arkit_slots(names: &[String]) -> (Vec<Slot>, Vec<String>) {
    let keys: Vec<String> = names.iter().map(|n| canonical_name(n)).collect();
    let mut used = vec![false; names.len()];
    let mut merged = Vec::new();
    let slots: Vec<Slot> = ARKIT_BLENDSHAPES
        .iter()
        .map(|a| {
            if let Some(t) = names.iter().position(|n| arkit_name(n) == Some(a)) {
                used[t] = true;
                return Slot::One(t);
            }
            let key = canonical_name(a);
            let side = |s: &str| keys.iter().position(|k| *k == format!("{key}{s}"));
            match (side("left"), side("right")) {
                (Some(l), Some(r)) => {
                    used[l] = true;
                    used[r] = true;
                    merged.push(format!("{} + {} → {a}", names[l], names[r]));
                    Slot::Mean(l, r)
                }
                _ => Slot::Empty,
            }
        })
        .collect();
    let filled = slots.iter().filter(|s| **s != Slot::Empty).count();
    let mut lines = vec![format!(
        "  {filled} of 52 ARKit slots filled from B's {} targets",
        names.len()
    )];
    if !merged.is_empty() {
        lines.push(format!("  their mean: {}", merged.join(", ")));
    }
    let left: Vec<&str> = names
        .iter()
        .zip(&used)
        .filter(|(_, u)| !**u)
        .map(|(n, _)| n.as_str())
        .collect();
    if !left.is_empty() {
        lines.push(format!(
            "  not in the packets (no ARKit meaning; --send-as vmc sends them): {}",
            left.join(", ")
        ));
    }
    (slots, lines)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn b_targets_fill_arkit_slots_by_name_and_halves_by_their_mean() {
        let names: Vec<String> = ["jawOpen", "browInnerUp_L", "browInnerUp_R", "myShape"]
            .iter()
            .map(|s| s.to_string())
            .collect();
        let (slots, lines) = arkit_slots(&names);
        let at = |a: &str| slots[ARKIT_BLENDSHAPES.iter().position(|x| *x == a).unwrap()];
        assert_eq!(at("JawOpen"), Slot::One(0));
        assert_eq!(at("BrowInnerUp"), Slot::Mean(1, 2));
        assert_eq!(at("CheekPuff"), Slot::Empty);
        let text = lines.join("\n");
        assert!(
            text.contains("2 of 52") && text.contains("myShape"),
            "{text}"
        );
    }

    #[test]
    fn packets_carry_the_weights_the_time_and_the_rotations() {
        let receiver = UdpSocket::bind("127.0.0.1:0").unwrap();
        let to = receiver.local_addr().unwrap().to_string();
        let names = vec!["jawOpen".to_string(), "eyeBlink_L".to_string()];
        let (mut s, _) = Sender::new(&to, SendFormat::Livelink, &names, "B").unwrap();
        let mut curves = [0.0f32; CURVE_COUNT];
        curves[52] = 0.3;
        let frame = Frame {
            curves,
            seconds: Some(2.0),
            time: Some(FrameTime::at(120, 60.0)),
        };
        s.send(&[0.25, 1.0], &frame);
        let mut buf = [0u8; 2048];
        let n = receiver.recv(&mut buf).unwrap();
        let p = livelink_udp::decode(&buf[..n]).unwrap();
        let c = p.curves.unwrap();
        assert_eq!((p.subject, p.time.frame), ("B", 120));
        assert_eq!((c[17], c[0], c[52]), (0.25, 1.0, 0.3));
        assert_eq!(s.sent, 1);
    }
}
