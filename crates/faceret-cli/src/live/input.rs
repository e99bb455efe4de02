//! Datagrams in: a Live Link Face packet (its first byte is the version, 6) or a Face Cap OSC
//! message or bundle (`/` or `#bundle`), told apart by their first byte, so one port takes
//! either. Every datagram ends as a frame, or as a reason it is not one (counted, ignored).

use faceret::io::livelink_udp::{self, FrameTime, BLENDSHAPE_COUNT, CURVE_COUNT};

use super::osc::{FaceCapEvent, FaceCapState};

/// One frame of curves from the stream.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Frame {
    /// The 52 ARKit blendshapes then the head and eye rotations (Live Link Face's order).
    pub curves: [f32; CURVE_COUNT],
    /// When it was captured, on the sender's clock (None: it has no time; arrival orders it).
    pub seconds: Option<f64>,
    /// The Live Link Face frame time (passed on to Live Link Face receivers).
    pub time: Option<FrameTime>,
}

impl Frame {
    pub fn blendshapes(&self) -> &[f32] {
        &self.curves[..BLENDSHAPE_COUNT]
    }
}

/// What a datagram was.
// A frame moves by value once per datagram: boxing it would allocate for every frame.
#[allow(clippy::large_enum_variant)]
#[derive(Debug, Clone, PartialEq)]
pub enum Datagram {
    Frame(Frame),
    /// Live Link Face's packet without a face (tracking lost).
    NoFace,
    /// Face Cap values that do not end a frame yet.
    Partial,
    /// A packet of another subject than the one followed.
    OtherSubject,
    /// Not a packet: why.
    Malformed(String),
}

/// Where the stream comes from, for the first line about it.
#[derive(Debug, Clone, PartialEq)]
pub enum Origin {
    LiveLink {
        subject: String,
        device: String,
        rate: Option<f64>,
    },
    FaceCap,
}

/// Turns datagrams into frames, following one subject.
pub struct Decoder {
    /// The subject followed: the one asked for, else the first heard.
    subject: Option<String>,
    facecap: FaceCapState,
    /// Set once, on the first frame: where the stream comes from.
    pub origin: Option<Origin>,
}

impl Decoder {
    pub fn new(subject: Option<String>) -> Decoder {
        Decoder {
            subject,
            facecap: FaceCapState::default(),
            origin: None,
        }
    }

    pub fn read(&mut self, bytes: &[u8]) -> Datagram {
        match bytes.first() {
            Some(&livelink_udp::PACKET_VERSION) => self.livelink(bytes),
            Some(b'/' | b'#') => self.facecap(bytes),
            Some(&b) => Datagram::Malformed(format!(
                "a datagram starting with byte {b:#04x}: neither a Live Link Face packet \
                 (version {}) nor OSC",
                livelink_udp::PACKET_VERSION
            )),
            None => Datagram::Malformed("an empty datagram".into()),
        }
    }

    fn livelink(&mut self, bytes: &[u8]) -> Datagram {
        let packet = match livelink_udp::decode(bytes) {
            Ok(p) => p,
            Err(e) => return Datagram::Malformed(format!("Live Link Face packet: {e}")),
        };
        match &self.subject {
            Some(s) if s != packet.subject => return Datagram::OtherSubject,
            Some(_) => {}
            None => self.subject = Some(packet.subject.to_string()),
        }
        let Some(curves) = packet.curves else {
            return Datagram::NoFace;
        };
        if self.origin.is_none() {
            self.origin = Some(Origin::LiveLink {
                subject: packet.subject.to_string(),
                device: packet.device_id.to_string(),
                rate: packet.time.rate(),
            });
        }
        Datagram::Frame(Frame {
            curves,
            seconds: Some(packet.time.seconds().unwrap_or(packet.time.frames() / 60.0)),
            time: Some(packet.time),
        })
    }

    fn facecap(&mut self, bytes: &[u8]) -> Datagram {
        match self.facecap.read(bytes) {
            Err(e) => Datagram::Malformed(e),
            Ok(FaceCapEvent::Partial) => Datagram::Partial,
            Ok(FaceCapEvent::Frame { seconds }) => {
                if self.origin.is_none() {
                    self.origin = Some(Origin::FaceCap);
                }
                if let Some(i) = self.facecap.curves.iter().position(|v| !v.is_finite()) {
                    // Not kept: the next frame starts from zeros there.
                    self.facecap.curves[i] = 0.0;
                    return Datagram::Malformed(format!("Face Cap: value {i} is not finite"));
                }
                Datagram::Frame(Frame {
                    curves: self.facecap.curves,
                    seconds,
                    time: None,
                })
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use faceret::io::livelink_udp::Packet;

    fn packet(subject: &str, frame: i32, face: bool) -> Vec<u8> {
        let mut bytes = Vec::new();
        livelink_udp::encode(
            &Packet {
                device_id: "dev",
                subject,
                time: FrameTime::at(frame, 60.0),
                curves: face.then_some([0.5; CURVE_COUNT]),
            },
            &mut bytes,
        )
        .unwrap();
        bytes
    }

    #[test]
    fn the_first_subject_is_followed() {
        let mut d = Decoder::new(None);
        let Datagram::Frame(f) = d.read(&packet("phone", 60, true)) else {
            panic!("a frame")
        };
        assert_eq!((f.seconds, f.curves[3]), (Some(1.0), 0.5));
        assert_eq!(d.read(&packet("other", 61, true)), Datagram::OtherSubject);
        assert_eq!(d.read(&packet("phone", 62, false)), Datagram::NoFace);
        assert!(matches!(
            d.origin,
            Some(Origin::LiveLink { ref subject, rate: Some(60.0), .. }) if subject == "phone"
        ));
        let mut named = Decoder::new(Some("other".into()));
        assert_eq!(
            named.read(&packet("phone", 1, true)),
            Datagram::OtherSubject
        );
    }

    #[test]
    fn garbage_is_malformed_with_a_reason() {
        let mut d = Decoder::new(None);
        for bytes in [&b""[..], b"\x00\x01", b"\x06\x00", b"/nothing", b"#bundle"] {
            match d.read(bytes) {
                Datagram::Malformed(why) => assert!(!why.is_empty()),
                Datagram::Partial => {}
                other => panic!("{bytes:?}: {other:?}"),
            }
        }
    }
}
