//! Live Link Face CSV bytes → a weights animation.
#![no_main]

use std::path::Path;

use faceret::AnimationData;
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let Ok(anim) = faceret::io::livelink::parse_livelink_bytes(data, Path::new("fuzz.csv")) else {
        return;
    };
    assert!(anim.fps.is_finite() && anim.fps > 0.0, "fps {}", anim.fps);
    let AnimationData::Weights { names, values } = &anim.data else {
        panic!("a CSV gives weights");
    };
    assert!(!names.is_empty() && values.len() % names.len() == 0);
    assert!(values.iter().all(|v| (0.0..=1.0).contains(v)));
});
