//! Live Link Face's UDP packets: what Epic's iPhone app streams (port 11111 by default, one
//! datagram per ARKit frame, about 60 a second) and Unreal's Live Link plugin reads.
//!
//! # The packet
//!
//! Unreal's `AppleARKitLiveLinkSource.cpp` (packet version 6) writes it with
//! `FNboSerializeToBuffer`: network byte order (big-endian) throughout. Open readers agree on
//! the same layout (PyLiveLinkFace's `decode`, Animoji's `livelink.py`, the LiveLinkFace
//! ARKit receiver for Blender):
//!
//! | bytes | field |
//! |---|---|
//! | 1 | packet version, 6 |
//! | 4 + n | device id: an `i32` length, then that many UTF-8 bytes (a UUID from the app) |
//! | 4 + n | subject name: an `i32` length, then UTF-8 bytes (the phone's name) |
//! | 16 | frame time (`FQualifiedFrameTime`): `i32` frame, `f32` subframe, `i32` rate numerator, `i32` rate denominator |
//! | 1 | curve count, 61 |
//! | 61 × 4 | `f32` values: the 52 ARKit blendshapes in the app's order, then head yaw, pitch, roll and each eye's yaw, pitch, roll |
//!
//! A packet that ends after the frame time is the app's "no face" packet (tracking lost):
//! [`Packet::curves`] is `None`. (PyLiveLinkFace's encoder writes the version as four
//! little-endian bytes and a 37-byte `$`-prefixed UUID: the same bytes, since the UUID's
//! length 36 is `0x24`, `$`.)
//!
//! # Bounds
//!
//! [`decode`] reads a byte slice and never allocates: the names are borrowed from it and the
//! values land in a fixed array. Every length is checked before it is used; a negative or
//! longer-than-[`MAX_NAME_BYTES`] name, a wrong version or count, a value that is not finite,
//! bytes left over or missing are a [`PacketError`] saying which, never a panic.
//! `fuzz/fuzz_targets/livelink_udp.rs` fuzzes it with a round-trip check.

/// The app's default port.
pub const DEFAULT_PORT: u16 = 11111;
/// The packet version this module reads and writes.
pub const PACKET_VERSION: u8 = 6;
/// Values in a packet: 52 blendshapes, then the head's and both eyes' rotations.
pub const CURVE_COUNT: usize = 61;
/// Of those, the ARKit blendshapes (in `output::curves::ARKIT_BLENDSHAPES` order).
pub const BLENDSHAPE_COUNT: usize = 52;
/// The longest device id or subject name accepted (Unreal's buffer holds 256 characters).
pub const MAX_NAME_BYTES: usize = 1024;
/// The largest packet [`decode`] accepts; a receive buffer of this size holds any.
pub const MAX_PACKET_BYTES: usize = 1 + 2 * (4 + MAX_NAME_BYTES) + 16 + 1 + 4 * CURVE_COUNT;

/// When a frame was captured: a frame number at a rate (`rate_numerator / rate_denominator`
/// frames a second), plus a fraction of a frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FrameTime {
    pub frame: i32,
    pub subframe: f32,
    pub rate_numerator: i32,
    pub rate_denominator: i32,
}

impl FrameTime {
    /// Frame `frame` at a whole or fractional `fps` (stored as thousandths when not whole).
    pub fn at(frame: i32, fps: f64) -> FrameTime {
        let (numerator, denominator) = if fps.fract() == 0.0 && (1.0..=1e6).contains(&fps) {
            (fps as i32, 1)
        } else {
            ((fps * 1000.0).round().clamp(1.0, 1e9) as i32, 1000)
        };
        FrameTime {
            frame,
            subframe: 0.0,
            rate_numerator: numerator,
            rate_denominator: denominator,
        }
    }

    /// Frames a second, when the rate is valid (both parts positive).
    pub fn rate(&self) -> Option<f64> {
        (self.rate_numerator > 0 && self.rate_denominator > 0)
            .then(|| f64::from(self.rate_numerator) / f64::from(self.rate_denominator))
    }

    /// The position in frames (frame plus subframe): what orders a stream.
    pub fn frames(&self) -> f64 {
        f64::from(self.frame) + f64::from(self.subframe)
    }

    /// Seconds, when the rate is valid.
    pub fn seconds(&self) -> Option<f64> {
        self.rate().map(|r| self.frames() / r)
    }
}

/// One decoded packet; the names are borrowed from the bytes.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Packet<'a> {
    pub device_id: &'a str,
    pub subject: &'a str,
    pub time: FrameTime,
    /// The 61 values, or `None` for a packet without a face (tracking lost).
    pub curves: Option<[f32; CURVE_COUNT]>,
}

/// Why bytes are not a Live Link Face packet.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PacketError {
    #[error("an empty packet")]
    Empty,
    #[error("packet version {0}, not {PACKET_VERSION}")]
    Version(u8),
    #[error("the packet ends inside the {field} ({len} bytes, {needed} needed)")]
    Truncated {
        field: &'static str,
        needed: usize,
        len: usize,
    },
    #[error("the {field}'s length is {length} (0 to {MAX_NAME_BYTES} bytes expected)")]
    NameLength { field: &'static str, length: i64 },
    #[error("the {field} is not UTF-8")]
    NotUtf8 { field: &'static str },
    #[error("the frame time's subframe is not a finite number ({0})")]
    Subframe(f32),
    #[error("{0} curves, not {CURVE_COUNT}")]
    CurveCount(u8),
    #[error("curve {index} is not a finite number ({value})")]
    NotFinite { index: usize, value: f32 },
    #[error("{extra} bytes after the last curve")]
    Trailing { extra: usize },
}

/// Reads fields off the front of a packet, checking each length first.
struct Reader<'a> {
    bytes: &'a [u8],
    at: usize,
}

impl<'a> Reader<'a> {
    fn take(&mut self, n: usize, field: &'static str) -> Result<&'a [u8], PacketError> {
        let end = self.at.saturating_add(n);
        let piece = self.bytes.get(self.at..end).ok_or(PacketError::Truncated {
            field,
            needed: end,
            len: self.bytes.len(),
        })?;
        self.at = end;
        Ok(piece)
    }

    fn four(&mut self, field: &'static str) -> Result<[u8; 4], PacketError> {
        let b = self.take(4, field)?;
        Ok([b[0], b[1], b[2], b[3]])
    }

    fn i32(&mut self, field: &'static str) -> Result<i32, PacketError> {
        self.four(field).map(i32::from_be_bytes)
    }

    fn f32(&mut self, field: &'static str) -> Result<f32, PacketError> {
        self.four(field).map(f32::from_be_bytes)
    }

    fn name(&mut self, field: &'static str) -> Result<&'a str, PacketError> {
        let length = self.i32(field)?;
        let n = usize::try_from(length)
            .ok()
            .filter(|&n| n <= MAX_NAME_BYTES)
            .ok_or(PacketError::NameLength {
                field,
                length: i64::from(length),
            })?;
        std::str::from_utf8(self.take(n, field)?).map_err(|_| PacketError::NotUtf8 { field })
    }

    fn left(&self) -> usize {
        self.bytes.len() - self.at
    }
}

/// Decodes one datagram.
pub fn decode(bytes: &[u8]) -> Result<Packet<'_>, PacketError> {
    let version = *bytes.first().ok_or(PacketError::Empty)?;
    if version != PACKET_VERSION {
        return Err(PacketError::Version(version));
    }
    let mut r = Reader { bytes, at: 1 };
    let device_id = r.name("device id")?;
    let subject = r.name("subject name")?;
    let time = FrameTime {
        frame: r.i32("frame time")?,
        subframe: r.f32("frame time")?,
        rate_numerator: r.i32("frame time")?,
        rate_denominator: r.i32("frame time")?,
    };
    if !time.subframe.is_finite() {
        return Err(PacketError::Subframe(time.subframe));
    }
    let mut packet = Packet {
        device_id,
        subject,
        time,
        curves: None,
    };
    if r.left() == 0 {
        return Ok(packet);
    }
    let count = r.take(1, "curve count")?[0];
    if usize::from(count) != CURVE_COUNT {
        return Err(PacketError::CurveCount(count));
    }
    let mut curves = [0.0f32; CURVE_COUNT];
    for (index, c) in curves.iter_mut().enumerate() {
        let value = r.f32("curves")?;
        if !value.is_finite() {
            return Err(PacketError::NotFinite { index, value });
        }
        *c = value;
    }
    if r.left() > 0 {
        return Err(PacketError::Trailing { extra: r.left() });
    }
    packet.curves = Some(curves);
    Ok(packet)
}

/// Writes the bytes of `packet` into `out` (cleared first). Names longer than
/// [`MAX_NAME_BYTES`] and values that are not finite are refused: [`decode`] would refuse them.
pub fn encode(packet: &Packet, out: &mut Vec<u8>) -> Result<(), PacketError> {
    out.clear();
    out.push(PACKET_VERSION);
    for (field, name) in [
        ("device id", packet.device_id),
        ("subject name", packet.subject),
    ] {
        if name.len() > MAX_NAME_BYTES {
            return Err(PacketError::NameLength {
                field,
                length: name.len() as i64,
            });
        }
        // Fits: at most MAX_NAME_BYTES.
        out.extend_from_slice(&(name.len() as i32).to_be_bytes());
        out.extend_from_slice(name.as_bytes());
    }
    let t = &packet.time;
    if !t.subframe.is_finite() {
        return Err(PacketError::Subframe(t.subframe));
    }
    out.extend_from_slice(&t.frame.to_be_bytes());
    out.extend_from_slice(&t.subframe.to_be_bytes());
    out.extend_from_slice(&t.rate_numerator.to_be_bytes());
    out.extend_from_slice(&t.rate_denominator.to_be_bytes());
    if let Some(curves) = &packet.curves {
        if let Some((index, &value)) = curves.iter().enumerate().find(|(_, v)| !v.is_finite()) {
            return Err(PacketError::NotFinite { index, value });
        }
        out.push(CURVE_COUNT as u8);
        for v in curves {
            out.extend_from_slice(&v.to_be_bytes());
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn packet(curves: Option<[f32; CURVE_COUNT]>) -> Packet<'static> {
        Packet {
            device_id: "0E2A5B5C-11D3-4B8E-9F0A-6C1D2E3F4A5B",
            subject: "Ahmeds_iPhone",
            time: FrameTime {
                frame: 2_890_123,
                subframe: 0.25,
                rate_numerator: 60,
                rate_denominator: 1,
            },
            curves,
        }
    }

    fn values() -> [f32; CURVE_COUNT] {
        std::array::from_fn(|i| i as f32 / 64.0 - 0.1)
    }

    #[test]
    fn packets_round_trip_with_the_apps_sizes() {
        let mut bytes = Vec::new();
        let full = packet(Some(values()));
        encode(&full, &mut bytes).unwrap();
        // The app's packets of a 13-letter phone name: 319 bytes with a face, 74 without.
        assert_eq!(bytes.len(), 319);
        assert_eq!(decode(&bytes).unwrap(), full);
        let lost = packet(None);
        encode(&lost, &mut bytes).unwrap();
        assert_eq!(bytes.len(), 74);
        assert_eq!(decode(&bytes).unwrap(), lost);
        assert!(bytes.len() <= MAX_PACKET_BYTES);
    }

    #[test]
    fn the_layout_is_big_endian_as_the_readers_decode_it() {
        // PyLiveLinkFace's encoder: '<I' version, '$' + 36-char uuid, '!i' name length, the
        // name, '!II' frame and subframe bits, '!II' fps and denominator, '!B61f' values.
        let mut b = vec![6, 0, 0, 0, b'$'];
        b.extend_from_slice(b"0E2A5B5C-11D3-4B8E-9F0A-6C1D2E3F4A5B");
        b.extend_from_slice(&4i32.to_be_bytes());
        b.extend_from_slice(b"demo");
        b.extend_from_slice(&77u32.to_be_bytes());
        b.extend_from_slice(&0.5f32.to_bits().to_be_bytes());
        b.extend_from_slice(&30u32.to_be_bytes());
        b.extend_from_slice(&1u32.to_be_bytes());
        b.push(61);
        for i in 0..CURVE_COUNT {
            b.extend_from_slice(&(i as f32 * 0.01).to_be_bytes());
        }
        let p = decode(&b).unwrap();
        assert_eq!(p.device_id, "0E2A5B5C-11D3-4B8E-9F0A-6C1D2E3F4A5B");
        assert_eq!(p.subject, "demo");
        assert_eq!(p.time.frames(), 77.5);
        assert_eq!(p.time.seconds(), Some(77.5 / 30.0));
        assert_eq!(p.curves.unwrap()[17], 0.17);
    }

    #[test]
    fn every_truncation_is_an_error_or_the_face_less_packet() {
        let mut bytes = Vec::new();
        encode(&packet(Some(values())), &mut bytes).unwrap();
        for n in 0..bytes.len() {
            match decode(&bytes[..n]) {
                Ok(p) => assert!(n == 74 && p.curves.is_none(), "{n} bytes decoded"),
                Err(e) => assert!(!e.to_string().is_empty()),
            }
        }
        let mut longer = bytes.clone();
        longer.push(0);
        assert_eq!(decode(&longer), Err(PacketError::Trailing { extra: 1 }));
    }

    #[test]
    fn bad_fields_say_which() {
        let mut bytes = Vec::new();
        encode(&packet(Some(values())), &mut bytes).unwrap();
        let mut v = bytes.clone();
        v[0] = 5;
        assert_eq!(decode(&v), Err(PacketError::Version(5)));
        let mut v = bytes.clone();
        v[1..5].copy_from_slice(&(-1i32).to_be_bytes());
        assert_eq!(
            decode(&v),
            Err(PacketError::NameLength {
                field: "device id",
                length: -1
            })
        );
        let mut v = bytes.clone();
        v[1..5].copy_from_slice(&i32::MAX.to_be_bytes());
        assert!(matches!(decode(&v), Err(PacketError::NameLength { .. })));
        let mut v = bytes.clone();
        v[5] = 0xff;
        assert_eq!(decode(&v), Err(PacketError::NotUtf8 { field: "device id" }));
        let mut v = bytes.clone();
        v[74] = 52;
        assert_eq!(decode(&v), Err(PacketError::CurveCount(52)));
        let mut v = bytes.clone();
        v[75..79].copy_from_slice(&f32::NAN.to_be_bytes());
        assert!(matches!(
            decode(&v),
            Err(PacketError::NotFinite { index: 0, .. })
        ));
        assert_eq!(decode(&[]), Err(PacketError::Empty));
        let mut nan = values();
        nan[3] = f32::INFINITY;
        assert!(encode(&packet(Some(nan)), &mut v).is_err());
        let long = "x".repeat(MAX_NAME_BYTES + 1);
        let p = Packet {
            subject: &long,
            ..packet(None)
        };
        assert!(encode(&p, &mut v).is_err());
    }

    #[test]
    fn frame_times_convert_and_refuse_bad_rates() {
        let t = FrameTime::at(120, 60.0);
        assert_eq!((t.rate(), t.seconds()), (Some(60.0), Some(2.0)));
        let t = FrameTime::at(2997, 29.97);
        assert_eq!((t.rate_numerator, t.rate_denominator), (29970, 1000));
        assert!((t.seconds().unwrap() - 100.0).abs() < 1e-9);
        let bad = FrameTime {
            rate_denominator: 0,
            ..FrameTime::at(5, 30.0)
        };
        assert_eq!((bad.rate(), bad.seconds(), bad.frames()), (None, None, 5.0));
    }

    proptest::proptest! {
        #[test]
        fn arbitrary_bytes_never_panic_and_decoded_packets_reencode_to_themselves(
            bytes in proptest::collection::vec(proptest::num::u8::ANY, 0..400)
        ) {
            let mut again = Vec::new();
            if let Ok(p) = decode(&bytes) {
                encode(&p, &mut again).unwrap();
                proptest::prop_assert_eq!(&again, &bytes);
            }
        }

        #[test]
        fn mutated_packets_never_panic(at in 0usize..319, byte in proptest::num::u8::ANY) {
            let mut bytes = Vec::new();
            encode(&packet(Some(values())), &mut bytes).unwrap();
            bytes[at] = byte;
            let _ = decode(&bytes);
        }
    }
}
