//! The native backend's executor (the crate `faceret-native`: its ONNX reader, decoder and
//! compiler) on arbitrary bytes, as a bundle's model reaches it: read, decode every node,
//! compile both directions with synthetic tables and run a frame
//! (`faceret::runtime::native::check_model_bytes`). Any outcome but a panic, an abort or a
//! memory blow-up is fine: bad models are errors.

#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let _ = faceret::runtime::native::check_model_bytes(data);
});
