//! The native backend's ONNX reader and compiler on arbitrary bytes: read, decode every
//! node, compile both directions with synthetic tables and run a frame
//! (`faceret::runtime::native::check_model_bytes`). Any outcome but a panic, an abort or a
//! memory blow-up is fine: bad models are errors.

#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let _ = faceret::runtime::native::check_model_bytes(data);
});
