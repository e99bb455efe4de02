//! OSC on the wire (the `rosc` crate): Face Cap's live mode in and out, and the VMC protocol's
//! blend-shape messages out, which VTuber apps (VSeeFace, VMagicMirror, Warudo, ...) read.
//!
//! Face Cap (bannaflak) sends, per frame, `/W index value` for each of its 52 blendshapes (its
//! own order, [`FACECAP_BLENDSHAPES`]), `/HR x y z` (head rotation, degrees), `/ELR x y` and
//! `/ERR x y` (eyes, degrees), usually in one bundle. A bundle holding `/W` messages is one
//! frame; outside a bundle, `/W 51 ...` (its last blendshape) ends one. The rotations are taken
//! back into Live Link Face's radians as PyLiveLinkFace's OSC redirect makes them (pitch = −x,
//! yaw = y, roll = z). A bundle's time tag orders the frames when it is not "immediately".
//!
//! VMC: one bundle per frame of `/VMC/Ext/T time`, `/VMC/Ext/Blend/Val NAME value` for each of
//! B's morph targets under its own name, then `/VMC/Ext/Blend/Apply`.

use faceret::io::livelink_udp::BLENDSHAPE_COUNT;
use faceret::names::canonical_name;
use faceret::output::curves::ARKIT_BLENDSHAPES;
use rosc::{OscBundle, OscMessage, OscPacket, OscTime, OscType};

/// Face Cap's 52 blendshapes in its `/W` index order.
pub const FACECAP_BLENDSHAPES: [&str; BLENDSHAPE_COUNT] = [
    "browInnerUp",
    "browDownLeft",
    "browDownRight",
    "browOuterUpLeft",
    "browOuterUpRight",
    "eyeLookUpLeft",
    "eyeLookUpRight",
    "eyeLookDownLeft",
    "eyeLookDownRight",
    "eyeLookInLeft",
    "eyeLookInRight",
    "eyeLookOutLeft",
    "eyeLookOutRight",
    "eyeBlinkLeft",
    "eyeBlinkRight",
    "eyeSquintLeft",
    "eyeSquintRight",
    "eyeWideLeft",
    "eyeWideRight",
    "cheekPuff",
    "cheekSquintLeft",
    "cheekSquintRight",
    "noseSneerLeft",
    "noseSneerRight",
    "jawOpen",
    "jawForward",
    "jawLeft",
    "jawRight",
    "mouthFunnel",
    "mouthPucker",
    "mouthLeft",
    "mouthRight",
    "mouthRollUpper",
    "mouthRollLower",
    "mouthShrugUpper",
    "mouthShrugLower",
    "mouthClose",
    "mouthSmileLeft",
    "mouthSmileRight",
    "mouthFrownLeft",
    "mouthFrownRight",
    "mouthDimpleLeft",
    "mouthDimpleRight",
    "mouthUpperUpLeft",
    "mouthUpperUpRight",
    "mouthLowerDownLeft",
    "mouthLowerDownRight",
    "mouthPressLeft",
    "mouthPressRight",
    "mouthStretchLeft",
    "mouthStretchRight",
    "tongueOut",
];

/// The largest OSC datagram read (a Face Cap frame is about 1.3 kB): bounds the decoder's work
/// and the nesting of bundles.
pub const MAX_OSC_BYTES: usize = 16 << 10;

/// The Live Link Face (ARKit) index of each Face Cap index.
pub fn facecap_to_arkit() -> [usize; BLENDSHAPE_COUNT] {
    std::array::from_fn(|i| {
        let key = canonical_name(FACECAP_BLENDSHAPES[i]);
        ARKIT_BLENDSHAPES
            .iter()
            .position(|a| canonical_name(a) == key)
            .unwrap_or(i)
    })
}

/// What a Face Cap datagram held.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum FaceCapEvent {
    /// A frame ended: [`FaceCapState::curves`] holds it; `seconds` is its bundle's time tag.
    Frame { seconds: Option<f64> },
    /// Values that do not end a frame yet (or none of Face Cap's messages).
    Partial,
}

/// The values Face Cap has sent so far, in Live Link Face's order.
pub struct FaceCapState {
    /// 52 ARKit blendshapes then the 9 rotations, as a Live Link Face packet has them.
    pub curves: [f32; 61],
    to_arkit: [usize; BLENDSHAPE_COUNT],
}

impl Default for FaceCapState {
    fn default() -> Self {
        FaceCapState {
            curves: [0.0; 61],
            to_arkit: facecap_to_arkit(),
        }
    }
}

impl FaceCapState {
    /// Reads one datagram; an error says why it is not OSC.
    pub fn read(&mut self, bytes: &[u8]) -> Result<FaceCapEvent, String> {
        if bytes.len() > MAX_OSC_BYTES {
            return Err(format!(
                "an OSC datagram of {} bytes (at most {MAX_OSC_BYTES} read)",
                bytes.len()
            ));
        }
        let (_, packet) = rosc::decoder::decode_udp(bytes).map_err(|e| format!("OSC: {e}"))?;
        Ok(match &packet {
            OscPacket::Message(m) => match self.message(m) {
                Some(51) => FaceCapEvent::Frame { seconds: None },
                _ => FaceCapEvent::Partial,
            },
            OscPacket::Bundle(b) => {
                let mut any = false;
                self.bundle(b, &mut any);
                if any {
                    FaceCapEvent::Frame {
                        seconds: seconds_of(b.timetag),
                    }
                } else {
                    FaceCapEvent::Partial
                }
            }
        })
    }

    fn bundle(&mut self, b: &OscBundle, any: &mut bool) {
        for p in &b.content {
            match p {
                OscPacket::Message(m) => *any |= self.message(m).is_some(),
                OscPacket::Bundle(inner) => self.bundle(inner, any),
            }
        }
    }

    /// Applies one message; the Face Cap index of a `/W`.
    fn message(&mut self, m: &OscMessage) -> Option<usize> {
        let floats: Vec<f32> = m.args.iter().filter_map(number).collect();
        let radians = |d: f32| d.to_radians();
        match (m.addr.as_str(), floats.as_slice()) {
            ("/W", [index, value]) => {
                let i = *index as usize;
                if index.fract() != 0.0 || *index < 0.0 || i >= BLENDSHAPE_COUNT {
                    return None;
                }
                self.curves[self.to_arkit[i]] = *value;
                Some(i)
            }
            ("/HR", [x, y, z]) => {
                // Live Link Face: yaw, pitch, roll at 52..55.
                self.curves[52] = radians(*y);
                self.curves[53] = radians(-*x);
                self.curves[54] = radians(*z);
                None
            }
            ("/ELR" | "/ERR", [x, y, ..]) => {
                let at = if m.addr == "/ELR" { 55 } else { 58 };
                self.curves[at] = radians(*y);
                self.curves[at + 1] = radians(-*x);
                None
            }
            _ => None,
        }
    }
}

/// An int or float argument as f32 (Face Cap's index is an int; some senders send floats).
fn number(a: &OscType) -> Option<f32> {
    match a {
        OscType::Float(f) => Some(*f),
        OscType::Int(i) => Some(*i as f32),
        OscType::Double(d) => Some(*d as f32),
        _ => None,
    }
}

/// A time tag in seconds (of the NTP epoch); None for "immediately".
fn seconds_of(t: OscTime) -> Option<f64> {
    (!(t.seconds == 0 && t.fractional == 1))
        .then(|| f64::from(t.seconds) + f64::from(t.fractional) / 4_294_967_296.0)
}

/// A time tag for `seconds` (≥ 0).
pub fn time_tag(seconds: f64) -> OscTime {
    let s = seconds.max(0.0);
    OscTime {
        seconds: s.floor().min(f64::from(u32::MAX)) as u32,
        fractional: ((s - s.floor()) * 4_294_967_296.0).min(f64::from(u32::MAX)) as u32,
    }
}

/// A Face Cap frame: `/W` for every blendshape (from Live Link Face's order) and the rotations,
/// in one bundle time-tagged `seconds`.
pub fn facecap_bundle(curves: &[f32; 61], seconds: f64) -> OscPacket {
    let to_arkit = facecap_to_arkit();
    let degrees = |r: f32| r.to_degrees();
    let message = |addr: &str, args: Vec<OscType>| {
        OscPacket::Message(OscMessage {
            addr: addr.to_string(),
            args,
        })
    };
    let mut content: Vec<OscPacket> = (0..BLENDSHAPE_COUNT)
        .map(|i| {
            message(
                "/W",
                vec![OscType::Int(i as i32), OscType::Float(curves[to_arkit[i]])],
            )
        })
        .collect();
    let f = OscType::Float;
    content.push(message(
        "/HR",
        vec![
            f(degrees(-curves[53])),
            f(degrees(curves[52])),
            f(degrees(curves[54])),
        ],
    ));
    content.push(message(
        "/ELR",
        vec![f(degrees(-curves[56])), f(degrees(curves[55]))],
    ));
    content.push(message(
        "/ERR",
        vec![f(degrees(-curves[59])), f(degrees(curves[58]))],
    ));
    OscPacket::Bundle(OscBundle {
        timetag: time_tag(seconds),
        content,
    })
}

/// A VMC frame built once and refilled: the names stay, the values change.
pub struct VmcFrame {
    packet: OscPacket,
}

impl VmcFrame {
    /// The bundle for B's morph targets `names`.
    pub fn new(names: &[String]) -> VmcFrame {
        let message = |addr: &str, args: Vec<OscType>| {
            OscPacket::Message(OscMessage {
                addr: addr.to_string(),
                args,
            })
        };
        let mut content = vec![message("/VMC/Ext/T", vec![OscType::Float(0.0)])];
        content.extend(names.iter().map(|n| {
            message(
                "/VMC/Ext/Blend/Val",
                vec![OscType::String(n.clone()), OscType::Float(0.0)],
            )
        }));
        content.push(message("/VMC/Ext/Blend/Apply", Vec::new()));
        VmcFrame {
            packet: OscPacket::Bundle(OscBundle {
                timetag: OscTime {
                    seconds: 0,
                    fractional: 1,
                },
                content,
            }),
        }
    }

    /// Encodes a frame of `weights` (one per name) at `seconds` into `out` (cleared first).
    pub fn encode(
        &mut self,
        seconds: f32,
        weights: &[f32],
        out: &mut Vec<u8>,
    ) -> Result<(), String> {
        if let OscPacket::Bundle(b) = &mut self.packet {
            let n = b.content.len();
            for (k, p) in b.content.iter_mut().enumerate() {
                if let OscPacket::Message(m) = p {
                    let value = match k {
                        0 => Some(seconds),
                        _ if k + 1 < n => weights.get(k - 1).copied(),
                        _ => None,
                    };
                    if let (Some(v), Some(OscType::Float(slot))) = (value, m.args.last_mut()) {
                        *slot = v;
                    }
                }
            }
        }
        out.clear();
        rosc::encoder::encode_into(&self.packet, out)
            .map(|_| ())
            .map_err(|e| format!("OSC: {e}"))
    }
}

/// A VMC bundle's `(time, [(name, value)])`.
#[cfg(test)]
pub fn read_vmc(bytes: &[u8]) -> Option<(f32, Vec<(String, f32)>)> {
    let (_, OscPacket::Bundle(b)) = rosc::decoder::decode_udp(bytes).ok()? else {
        return None;
    };
    let mut time = None;
    let mut values = Vec::new();
    for p in &b.content {
        let OscPacket::Message(m) = p else { continue };
        match (m.addr.as_str(), m.args.as_slice()) {
            ("/VMC/Ext/T", [OscType::Float(t)]) => time = Some(*t),
            ("/VMC/Ext/Blend/Val", [OscType::String(n), OscType::Float(v)]) => {
                values.push((n.clone(), *v))
            }
            _ => {}
        }
    }
    Some((time?, values))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn facecap_names_are_the_arkit_ones_in_another_order() {
        let map = facecap_to_arkit();
        let mut seen = map.to_vec();
        seen.sort_unstable();
        assert_eq!(seen, (0..52).collect::<Vec<_>>());
        assert_eq!(ARKIT_BLENDSHAPES[map[24]], "JawOpen");
        assert_eq!(ARKIT_BLENDSHAPES[map[0]], "BrowInnerUp");
    }

    #[test]
    fn facecap_frames_round_trip() {
        let mut curves = [0.0f32; 61];
        for (i, c) in curves.iter_mut().enumerate().take(52) {
            *c = i as f32 / 100.0;
        }
        curves[52] = 0.1;
        curves[53] = -0.2;
        curves[57] = 0.0;
        curves[59] = 0.05;
        let bytes = rosc::encoder::encode(&facecap_bundle(&curves, 12.5)).unwrap();
        let mut state = FaceCapState::default();
        assert_eq!(
            state.read(&bytes).unwrap(),
            FaceCapEvent::Frame {
                seconds: Some(12.5)
            }
        );
        for (i, (got, sent)) in state.curves.iter().zip(&curves).enumerate() {
            assert!((got - sent).abs() < 1e-6, "{i}");
        }
        // Bare messages: the last blendshape ends a frame.
        let one = |i: i32| {
            rosc::encoder::encode(&OscPacket::Message(OscMessage {
                addr: "/W".into(),
                args: vec![OscType::Int(i), OscType::Float(0.75)],
            }))
            .unwrap()
        };
        assert_eq!(state.read(&one(24)).unwrap(), FaceCapEvent::Partial);
        assert_eq!(
            state.read(&one(51)).unwrap(),
            FaceCapEvent::Frame { seconds: None }
        );
        assert_eq!(state.curves[17], 0.75);
    }

    #[test]
    fn garbage_and_odd_messages_are_refused_or_ignored() {
        let mut state = FaceCapState::default();
        for bytes in [&b""[..], b"/W\0\0", b"#bundle\0\xff\xff", &[b'/'; 7]] {
            let _ = state.read(bytes);
        }
        assert!(state.read(&vec![b'/'; MAX_OSC_BYTES + 1]).is_err());
        let odd = rosc::encoder::encode(&OscPacket::Message(OscMessage {
            addr: "/W".into(),
            args: vec![OscType::Int(99), OscType::Float(1.0)],
        }))
        .unwrap();
        assert_eq!(state.read(&odd).unwrap(), FaceCapEvent::Partial);
        assert_eq!(state.curves, [0.0; 61]);
    }

    #[test]
    fn vmc_frames_carry_b_names_and_values() {
        let names = vec!["jawOpen".to_string(), "mouthSmile_L".to_string()];
        let mut frame = VmcFrame::new(&names);
        let mut bytes = Vec::new();
        frame.encode(1.5, &[0.25, 0.75], &mut bytes).unwrap();
        let (t, values) = read_vmc(&bytes).unwrap();
        assert_eq!(t, 1.5);
        assert_eq!(
            values,
            vec![
                ("jawOpen".to_string(), 0.25),
                ("mouthSmile_L".to_string(), 0.75)
            ]
        );
        frame.encode(2.0, &[1.0, 0.0], &mut bytes).unwrap();
        assert_eq!(read_vmc(&bytes).unwrap().1[0].1, 1.0);
    }
}
