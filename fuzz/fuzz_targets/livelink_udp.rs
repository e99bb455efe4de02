//! Live Link Face UDP datagrams → packets: never a panic; a packet that decodes has finite
//! values, names within the limit, and encodes back to the very bytes it came from.
#![no_main]

use faceret::io::livelink_udp::{decode, encode, MAX_NAME_BYTES};
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let Ok(packet) = decode(data) else {
        return;
    };
    assert!(packet.device_id.len() <= MAX_NAME_BYTES && packet.subject.len() <= MAX_NAME_BYTES);
    assert!(packet.time.subframe.is_finite());
    if let Some(curves) = &packet.curves {
        assert!(curves.iter().all(|v| v.is_finite()));
    }
    let mut again = Vec::new();
    encode(&packet, &mut again).expect("a decoded packet encodes");
    assert_eq!(again, data, "the round trip changed the bytes");
});
