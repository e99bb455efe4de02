//! `faceret.json` text → a checked manifest (no other bundle file is read).
#![no_main]

use std::path::{Component, Path};

use faceret::bundle::Manifest;
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else {
        return; // `Bundle::load` refuses what is not UTF-8 before parsing
    };
    let Ok(m) = Manifest::parse(text, Path::new("faceret.json")) else {
        return;
    };
    // every name it accepts stays inside the bundle folder
    for name in [
        &m.model,
        &m.a.rest,
        &m.a.landmarks,
        &m.b.rest,
        &m.b.landmarks,
    ] {
        let p = Path::new(name);
        assert!(!name.is_empty() && !p.is_absolute(), "{name:?}");
        assert!(
            p.components()
                .all(|c| matches!(c, Component::Normal(_) | Component::CurDir)),
            "{name:?}"
        );
    }
});
